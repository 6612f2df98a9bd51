"""Sensor calibration, sec. 2.2.1: targets every 10 mm over the range, 5 repeats each, outliers
dropped, the means fitted by least squares: ``d_cm = slope * raw + intercept`` (formulas (1) and
(2)). Runs on the simulated sensor (through the same EM AE04 model the PLC reads) or on a CSV of
real (raw, distance) measurements.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass

import numpy as np

from host.infile import MiB, read_limited
from plc.analog import RAW_OVERFLOW, RAW_STEP, ma_to_raw
from sim.ranging import AnalogChannel, LaserSpec, RangingSensor, UltrasonicSpec

__all__ = ["SENSORS", "CalibrationResult", "simulate_readings", "fit", "read_csv",
           "CalibrationError"]

#: a calibration CSV is some lines a distance; one larger than this is refused, not read into
#: memory (/dev/zero, an endless pipe)
MAX_CSV_BYTES = 256 * MiB

#: sensor -> (spec, first target mm, last target mm), sec. 2.2.1
SENSORS = {"laser": (LaserSpec(), 120, 280), "ultrasonic": (UltrasonicSpec(), 30, 400)}


#: readings above 20.5 mA are the sensors' "out of range" code (21 mA), not a distance
OUT_OF_RANGE_RAW = ma_to_raw(20.5)


class CalibrationError(ValueError):
    """Bad calibration input (a malformed CSV, too few points, no valid reading)."""


@dataclass
class CalibrationResult:
    sensor: str
    slope_cm_per_count: float
    intercept_cm: float
    r2: float
    points: list[tuple[float, float]]     # (mean raw, distance cm) that were fitted
    dropped: int                           # readings dropped as outliers
    residuals_cm: list[float]

    def as_json(self) -> dict:
        return {"sensor": self.sensor, "slope_cm_per_count": self.slope_cm_per_count,
                "intercept_cm": self.intercept_cm, "r2": self.r2,
                "points": len(self.points), "dropped": self.dropped,
                "max_abs_residual_cm": round(max((abs(r) for r in self.residuals_cm),
                                                 default=0.0), 4)}


def simulate_readings(sensor: str, seed: int, repeats: int = 5, step_mm: int = 10,
                      records: int = 10) -> list[tuple[float, float]]:
    """(raw, distance_mm) pairs: for every target distance, ``repeats`` repeats, each the mean
    of ``records`` 10 ms PLC records of a flat target; a repeat is spoiled (target misplaced by
    the spec's outlier_mm) with the spec's outlier_share."""
    if sensor not in SENSORS:
        raise CalibrationError(f"unknown sensor {sensor!r}; use laser or ultrasonic")
    spec, lo, hi = SENSORS[sensor]
    rng = np.random.default_rng(seed)
    s = RangingSensor(spec, 0.0, [], lambda t: 0.0, rng)
    ch = AnalogChannel(s, rng)
    out = []
    t = 1000.0
    for d in range(lo, hi + 1, step_mm):
        for _ in range(repeats):
            placed = float(d)
            if rng.random() < spec.outlier_share:
                placed += spec.outlier_mm * (1.0 if rng.random() < 0.5 else -1.0)
            s.target_mm = placed
            t += 200.0  # let the sensor settle on the new target
            raws = []
            for _ in range(records):
                r = ch.raw(t)
                if r <= OUT_OF_RANGE_RAW:  # the sensor signals "out of range" at 21 mA
                    raws.append(r)
                t += 10.0
            out.append((float(np.mean(raws)) if raws else float(RAW_OVERFLOW), float(d)))
    return out


def read_csv(path: str) -> list[tuple[float, float]]:
    """(raw, distance_mm) from a CSV with a header naming ``raw`` and ``distance_mm`` (or
    ``distance_cm``), as a spreadsheet or a PLC export writes it: comma, semicolon or tab
    between the fields (with a semicolon or a tab, a decimal comma is read as well), a UTF-8
    byte-order mark, blank lines and ``#`` comment lines anywhere."""
    data = read_limited(path, MAX_CSV_BYTES, "a calibration CSV", CalibrationError)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise CalibrationError(f"{path}: not a text file (CSV in UTF-8 or ASCII)") from None
    lines = [(n, ln) for n, ln in enumerate(text.splitlines(), start=1)
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise CalibrationError(f"{path}: empty file")
    first = lines[0][1]
    # the delimiter that makes a field of the header 'raw'
    delim = next((d for d in (",", ";", "\t") if "raw" in
                  [h.strip().lower() for h in next(csv.reader([first], delimiter=d))]), ",")
    rows = [(n, next(csv.reader([ln], delimiter=delim))) for n, ln in lines]
    header = [h.strip().lower() for h in rows[0][1]]
    if "raw" not in header or not ({"distance_mm", "distance_cm"} & set(header)):
        raise CalibrationError(f"{path}: the header must name 'raw' and 'distance_mm' or "
                               f"'distance_cm', got {rows[0][1]}")
    ir = header.index("raw")
    if "distance_mm" in header:
        idist, scale = header.index("distance_mm"), 1.0
    else:
        idist, scale = header.index("distance_cm"), 10.0

    def number(text: str) -> float:
        t = text.strip()
        return float(t.replace(",", ".") if delim != "," else t)

    out = []
    for n, row in rows[1:]:
        if all(not c.strip() for c in row):
            continue
        try:
            raw, dist = number(row[ir]), number(row[idist]) * scale
        except (ValueError, IndexError):
            raise CalibrationError(f"{path} line {n}: expected numbers in columns raw and "
                                   f"distance, got {row}") from None
        if not np.isfinite(raw) or not np.isfinite(dist):
            raise CalibrationError(f"{path} line {n}: not a finite number: {row}")
        if not -32768 <= raw <= 32767:
            raise CalibrationError(f"{path} line {n}: raw {row[ir].strip()} is not a value the "
                                   f"EM AE04 reports (an INT, -32768..32767)")
        if dist <= 0.0:
            raise CalibrationError(f"{path} line {n}: distance {row[idist].strip()} is not a "
                                   f"distance (it must be above 0)")
        out.append((raw, dist))
    return out


def fit(readings: list[tuple[float, float]], sensor: str = "csv") -> CalibrationResult:
    """Group by target distance, drop the readings that carry no distance (overflow or a
    broken wire, the sensor's out-of-range code) and the outliers (more than 3 robust
    deviations, at least three 11-bit steps, from the group's median), fit the group means by
    least squares."""
    groups: dict[float, list[float]] = {}
    dropped = 0
    for raw, dist in readings:
        if raw >= RAW_OVERFLOW or raw > OUT_OF_RANGE_RAW:
            dropped += 1  # overflow / wire break / out of range: no distance
            continue
        groups.setdefault(dist, []).append(raw)
    pts = []
    for dist in sorted(groups):
        v = np.asarray(groups[dist])
        med = float(np.median(v))
        mad = float(np.median(np.abs(v - med))) * 1.4826
        keep = v[np.abs(v - med) <= max(3.0 * mad, 3.0 * RAW_STEP)]
        dropped += len(v) - len(keep)
        pts.append((float(keep.mean()), dist / 10.0))
    if len(pts) < 2:
        why = (f" ({dropped} of {len(readings)} readings dropped: overflow or a broken wire, "
               f"the sensor's out-of-range code, outliers)" if dropped else "")
        raise CalibrationError(f"need readings at two distances at least, got {len(pts)}{why}")
    x = np.array([p[0] for p in pts])
    y = np.array([p[1] for p in pts])
    if np.ptp(x) == 0:
        raise CalibrationError("all readings have the same raw value: nothing to fit")
    slope, intercept = np.polyfit(x, y, 1)
    pred = slope * x + intercept
    ss_res = float(np.sum((y - pred) ** 2))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0
    return CalibrationResult(sensor, round(float(slope), 9), round(float(intercept), 5),
                             round(r2, 6), pts, dropped, [float(r) for r in y - pred])


def residual_plot(result: CalibrationResult, path: str) -> str:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [p[0] for p in result.points]
    y = [p[1] for p in result.points]
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    a.plot(x, y, "o", ms=4, label="means")
    xs = np.linspace(min(x), max(x), 50)
    a.plot(xs, result.slope_cm_per_count * xs + result.intercept_cm, "-",
           label=f"d = {result.slope_cm_per_count:.7f} raw + {result.intercept_cm:.3f}  "
                 f"(R² = {result.r2:.5f})")
    a.set_ylabel("distance / cm")
    a.legend(fontsize=8)
    a.set_title(f"{result.sensor} calibration")
    b.axhline(0, color="grey", lw=0.5)
    b.plot(x, [r * 10 for r in result.residuals_cm], "o", ms=4)
    b.set_xlabel("raw (EM AE04, 0-20 mA)")
    b.set_ylabel("residual / mm")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

"""A plot of a soybean session from its data log: both distances and the comb over time."""

from __future__ import annotations

import csv
import os

from host.datalog import COLUMNS


def plot_log(files: list[str], path: str) -> str:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, lo, up, comb = [], [], [], []
    for f in files:
        with open(f, newline="") as fh:
            reader = csv.reader(ln for ln in fh if not ln.startswith("#"))
            header = next(reader)
            assert tuple(header) == COLUMNS
            for row in reader:
                if len(row) != len(COLUMNS):
                    break
                r = dict(zip(COLUMNS, row))
                t.append(int(r["t_ms"]) / 1000.0)
                d1, d2 = float(r["lower_d_mm"]), float(r["upper_d_mm"])
                lo.append(d1 if d1 <= 285 else float("nan"))
                up.append(d2 if d2 <= 285 else float("nan"))
                comb.append(int(r["Q0"]) & 1)
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig, (a, b) = plt.subplots(2, 1, figsize=(10, 5), sharex=True,
                               gridspec_kw={"height_ratios": [3, 1]})
    a.plot(t, lo, ".", ms=2, label="lower sensor (70 mm)")
    a.plot(t, up, ".", ms=2, label="upper sensor (170 mm)")
    a.set_ylabel("distance / mm")
    a.legend(loc="lower right", fontsize=8)
    a.set_title("soybean session: 10 ms record")
    b.step(t, comb, where="post")
    b.set_ylabel("comb open")
    b.set_xlabel("time / s")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path

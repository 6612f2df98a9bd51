"""Distance traces like the paper's Figures 18, 19, 23 and 24, from full program runs.

Figure 18/19: rods of 10, 8, 5 and 3 mm at 0.2 m/s, raw distance of the lower sensor and the
same after the preprocessing (records with f(x) = 1). Figure 23/24: plants at 0.2, 0.3 and
0.4 m/s, raw distances of both sensors and the processed lower trace.
"""

from __future__ import annotations

import os

import numpy as np

from host.experiments.soybean import run_pass
from plc.analog import RAW_OVERFLOW
from sim.plants import PlantStats, draw_plant_population, draw_plants, lay_out_row, rod

__all__ = ["TraceTap", "write_figures"]


class TraceTap:
    """Records, after every scan, the time, both distances (mm, None out of range) and the
    lower record counter's x and c."""

    name = "trace-tap"

    def __init__(self, program) -> None:
        self.program = program
        self.rows: list[tuple] = []

    def open(self, image) -> None:
        pass

    def read_inputs(self, image, now_ms) -> None:
        pass

    def write_outputs(self, image, now_ms) -> None:
        p = self.program

        def mm(raw):
            return None if raw >= RAW_OVERFLOW else p.slope * raw + p.intercept

        self.rows.append((now_ms, mm(image.AIW[8]), mm(image.AIW[9]), p.lower.x, p.lower.c))

    def close(self) -> None:
        pass


def _trace(objects, speed, seed):
    holder = {}

    def attach(program, drivers):
        holder["tap"] = TraceTap(program)
        drivers.append(holder["tap"])

    run_pass(objects, speed, "paper-optimized", seed, attach=attach)
    return holder["tap"].rows


def _plot_raw(ax, rows, which, label, d_max):
    t = np.array([r[0] for r in rows]) / 1000.0
    d = np.array([np.nan if r[which] is None or r[which] > d_max + 20 else r[which]
                  for r in rows], dtype=float)
    ax.plot(t, d, ".-", ms=2, lw=0.6, label=label)


def write_figures(out_dir: str, seed: int = 1) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    paths = []
    # Figures 18 and 19: rods at 0.2 m/s
    fig18, axes18 = plt.subplots(4, 1, figsize=(8, 8), sharex=False)
    fig19, axes19 = plt.subplots(4, 1, figsize=(8, 8), sharex=False)
    for ax18, ax19, d in zip(axes18, axes19, (10, 8, 5, 3)):
        rows = _trace([rod(float(d), 150.0)], 0.2, seed + d)
        rows = [r for r in rows if 0.55 <= r[0] / 1000.0 <= 0.95]
        _plot_raw(ax18, rows, 1, f"{d} mm", 280)
        ax18.set_ylabel("mm")
        ax18.legend(loc="lower right", fontsize=8)
        t = [r[0] / 1000.0 for r in rows]
        ax19.step(t, [1 if r[3] else 0 for r in rows], where="post", lw=0.8)
        ax19.plot([ti for ti, r in zip(t, rows) if r[3]], [1] * sum(1 for r in rows if r[3]),
                  "o", ms=4, label=f"{d} mm: {max((r[4] for r in rows), default=0)} points")
        ax19.set_ylim(-0.2, 1.4)
        ax19.legend(loc="upper right", fontsize=8)
    axes18[0].set_title("Figure 18: lower-sensor distance, rods at 0.2 m/s (simulated bench)")
    axes19[0].set_title("Figure 19: after preprocessing f(x) (1 = counted record)")
    axes18[-1].set_xlabel("time / s")
    axes19[-1].set_xlabel("time / s")
    for fig, name in ((fig18, "figure18_rods_raw.png"), (fig19, "figure19_rods_processed.png")):
        fig.tight_layout()
        p = os.path.join(out_dir, name)
        fig.savefig(p, dpi=100)
        plt.close(fig)
        paths.append(p)
    # Figures 23 and 24: plants at 0.2, 0.3, 0.4 m/s
    rng = np.random.default_rng(seed)
    plants = draw_plants(rng, draw_plant_population(rng, 30, PlantStats()), 8)
    layout = lay_out_row(rng, plants)
    fig23, axes23 = plt.subplots(3, 1, figsize=(9, 8))
    fig24, axes24 = plt.subplots(3, 1, figsize=(9, 8))
    for ax23, ax24, v in zip(axes23, axes24, (0.2, 0.3, 0.4)):
        rows = _trace(layout, v, seed)
        _plot_raw(ax23, rows, 1, "lower (70 mm)", 280)
        _plot_raw(ax23, rows, 2, "upper (170 mm)", 280)
        ax23.set_title(f"{v} m/s", fontsize=9)
        ax23.set_ylabel("mm")
        ax23.legend(loc="lower right", fontsize=7)
        t = [r[0] / 1000.0 for r in rows]
        ax24.step(t, [r[4] for r in rows], where="post", lw=0.8)
        ax24.set_title(f"{v} m/s: record value c of the lower sensor", fontsize=9)
        ax24.set_ylabel("c")
    axes23[0].set_title("Figure 23: raw distances of both sensors, 8 plants\n0.2 m/s", fontsize=9)
    axes23[-1].set_xlabel("time / s")
    axes24[-1].set_xlabel("time / s")
    for fig, name in ((fig23, "figure23_plants_raw.png"), (fig24, "figure24_plants_processed.png")):
        fig.tight_layout()
        p = os.path.join(out_dir, name)
        fig.savefig(p, dpi=100)
        plt.close(fig)
        paths.append(p)
    return paths

"""Figures of the spray deposition test: heatmaps like the paper's Figure 20 (the 98 papers'
normalised deposition, row-oriented and full coverage), the deposit on the ground across the
test strip, and the savings by controller and speed."""

from __future__ import annotations

import os

import numpy as np

__all__ = ["write_figures"]


def _grid(readings: dict) -> np.ndarray:
    from host.experiments.spray import COLUMNS, PLANTS
    g = np.full((2 * PLANTS - 1, len(COLUMNS)), np.nan)
    for j, c in enumerate(COLUMNS):
        vals = readings[c]
        # A, C, E beside the plants (even half-steps), B and D in the gaps (odd)
        start = 1 if c in ("B", "D") else 0
        for k, v in enumerate(vals):
            g[start + 2 * k, j] = v
    return g


def write_figures(res: dict, keep: dict, directory: str) -> list[str]:
    """Writes spray-heatmaps.png, spray-ground.png and spray-savings.png into ``directory``;
    returns their paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from host.experiments.spray import COLUMNS, LAYOUTS, PLANT_SPACING_M

    os.makedirs(directory, exist_ok=True)
    paths = []
    row, full = _grid(keep["row"]), _grid(keep["full"])
    lo = np.nanmin([np.nanmin(row), np.nanmin(full)])
    hi = np.nanmax([np.nanmax(row), np.nanmax(full)])
    fig, axes = plt.subplots(1, 2, figsize=(7.5, 6.0), sharey=True)
    ext = (-0.5, len(COLUMNS) - 0.5, (row.shape[0] - 0.5) * PLANT_SPACING_M / 2,
           -0.5 * PLANT_SPACING_M / 2)
    for ax, g, title in ((axes[0], row, "(a) row-oriented spraying"),
                         (axes[1], full, "(b) full-coverage spraying")):
        im = ax.imshow((g - lo) / (hi - lo), cmap="viridis", vmin=0, vmax=1, aspect="auto",
                       extent=ext, interpolation="nearest")
        ax.set_xticks(range(len(COLUMNS)), COLUMNS)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("column (B, D on the rows)")
    axes[0].set_ylabel("along the rows / m")
    fig.colorbar(im, ax=axes, shrink=0.8, label="normalised deposition")
    fig.suptitle("Droplet deposition on the 98 papers (like Figure 20)", fontsize=11)
    path = os.path.join(directory, "spray-heatmaps.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)

    fig, ax = plt.subplots(figsize=(8, 3.4))
    for name, dep, style in (("full coverage", keep["full_dep"], "tab:gray"),
                             ("row-oriented", keep["row_dep"], "tab:blue")):
        ax.plot(dep.u_m * 100, dep.ml_m2.mean(axis=0), color=style, label=name)
    for u in (-30, 30):
        ax.axvspan(u - 15, u + 15, color="tab:green", alpha=0.12)
    ax.set_xlabel("across the rows / cm (rows at -30 and +30, plant band shaded)")
    ax.set_ylabel("deposit / mL/m^2")
    ax.set_title("Deposit across the test strip, mean along the travel (first pass)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = os.path.join(directory, "spray-ground.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)

    by = res["by_controller"]
    fig, axes = plt.subplots(1, len(LAYOUTS), figsize=(12, 3.4), sharey=True)
    for ax, layout in zip(axes, LAYOUTS):
        for ctl, style in (("paper", "tab:red"), ("improved", "tab:blue")):
            speeds = sorted(by[ctl], key=float)
            ax.plot([float(v) for v in speeds],
                    [100 * by[ctl][v][layout]["saving_inter_row"] for v in speeds], "o-",
                    color=style, label=f"{ctl} controller")
        ax.set_title(layout, fontsize=10)
        ax.set_xlabel("speed / m/s")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("inter-row saving / %")
    axes[0].legend(fontsize=8)
    fig.suptitle("What alignment error costs: inter-row saving on the boom's track")
    fig.tight_layout()
    path = os.path.join(directory, "spray-savings.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)
    return paths

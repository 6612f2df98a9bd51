"""Plots like the paper's Figure 19: the boom's track (the sand funnel on the nozzle) against the
row's plants, for the parallel, oblique and S-shaped layouts, both controllers."""

from __future__ import annotations

import os

__all__ = ["write_tracks"]


def write_tracks(tracks: dict, directory: str) -> list[str]:
    """``tracks`` maps (layout, controller) to a BoomBench after its run; writes one PNG per
    layout (both controllers on it) and returns their paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(directory, exist_ok=True)
    paths = []
    layouts = sorted({k[0] for k in tracks}, key=("parallel", "oblique", "s-shape").index)
    for layout in layouts:
        fig, ax = plt.subplots(figsize=(9, 3.6))
        first = True
        for ctl, style in (("paper", "tab:red"), ("improved", "tab:blue")):
            bench = tracks.get((layout, ctl))
            if bench is None:
                continue
            if first:
                xs = [p[0] / 1000 for p in bench.plants_passed]
                ax.scatter(xs, [p[1] / 10 for p in bench.plants_passed], s=14, c="tab:green",
                           label="plants", zorder=3)
                ax.plot([t[0] / 1000 for t in bench.track], [t[1] / 10 for t in bench.track],
                        color="tab:green", lw=0.8, ls=":", label="row line")
                first = False
            ax.plot([t[0] / 1000 for t in bench.track], [t[2] / 10 for t in bench.track],
                    color=style, lw=1.2, label=f"boom track ({ctl})")
        ax.set_xlabel("travel / m")
        ax.set_ylabel("lateral / cm")
        ax.set_title(f"Row alignment, {layout} rows at 0.5 m/s (like Figure 19)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        fig.tight_layout()
        path = os.path.join(directory, f"boom-track-{layout}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths

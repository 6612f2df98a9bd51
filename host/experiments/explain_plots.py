"""Plots of ``--explain`` records: both sensors' distances and the comb around one object."""

from __future__ import annotations

import os

__all__ = ["plot_record", "write_plots", "MAX_PLOTS"]

#: at most this many plots a run (the JSON keeps every record; the count is reported)
MAX_PLOTS = 200


def _name(rec: dict) -> str:
    o = rec["object"]
    return (f"explain-s{rec['seed']}-{rec['model']}-{rec['speed']}-{rec['row']}-p{rec['pass']}-"
            f"{o['kind']}{o['id']}.png").replace("+", "_")


def plot_record(rec: dict, path: str) -> str:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = rec["trace"]
    o = rec["object"]
    fig, (ax, axc) = plt.subplots(2, 1, figsize=(9, 6), sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1]})
    xs = tr["x_mm"]
    for key, label, colour, beam in (("lower_mm", "lower sensor (70 mm)", "tab:blue", "lower"),
                                     ("upper_mm", "upper sensor (170 mm)", "tab:orange",
                                      "upper")):
        ys = [float("nan") if v is None else v for v in tr[key]]
        ax.step(xs, ys, where="post", color=colour, label=label, lw=1.2)
        c = o[f"{beam}_centre_mm"]
        r = o[f"d_{beam}_mm"] / 2
        if r > 0:
            ax.axvspan(c - r, c + r, color=colour, alpha=0.15)
    for lf in o["leaves"]:
        ax.axvspan(lf["from_mm"], lf["to_mm"], color="tab:green", alpha=0.12,
                   label="leaf in a beam" if lf["in_lower_beam"] or lf["in_upper_beam"]
                   else "leaf")
    for d in rec["decisions"]:
        colour = "tab:green" if d["conditions"]["plant"] else "tab:red"
        ax.axvline(d["at_mm"], color=colour, ls="--", lw=1)
        held = [k for k, v in d["conditions"].items() if v]
        ax.annotate(f"c={d['c']} " + ",".join(held), (d["at_mm"], 1.0),
                    xycoords=("data", "axes fraction"), rotation=90, va="top", ha="right",
                    fontsize=7, color=colour)
    ax.set_ylabel("distance / mm (gaps: out of range)")
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(f"seed {rec['seed']} pass {rec['pass']} ({rec['row']}), {rec['model']} at "
                 f"{rec['speed']} m/s, {rec['ai']}: {o['kind']} {o['id']} "
                 f"(Ø {o['d_lower_mm']}/{o['d_upper_mm']} mm, {o['height_mm']} mm tall)\n"
                 f"{rec['verdict']}", fontsize=9)
    axc.plot(xs, tr["comb_open"], color="k", lw=1.2)
    c = o["lower_centre_mm"]
    z = tr["zone_mm"] + o["d_lower_mm"] / 2
    axc.axvspan(c - z, c + z, color="tab:blue", alpha=0.15, label="stem in the comb zone")
    axc.set_ylim(-0.05, 1.1)
    axc.set_ylabel("comb open")
    axc.set_xlabel("belt position at the sensor line / mm")
    axc.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_plots(records: list[dict], out_dir: str, limit: int = MAX_PLOTS) -> list[str]:
    """One plot per record that has a trace, at most ``limit``."""
    paths = []
    for rec in records:
        if "trace" not in rec:
            continue
        if len(paths) >= limit:
            break
        paths.append(plot_record(rec, os.path.join(out_dir, _name(rec))))
    return paths

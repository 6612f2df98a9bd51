"""``fieldplc experiment spray-deposition`` on the command line (host.experiments.spray)."""

from __future__ import annotations


NAMES = ("spray-deposition",)

__all__ = ["NAMES", "add_arguments", "run"]


def add_arguments(s) -> None:
    """The spray experiment's own options on ``fieldplc experiment``."""
    s.add_argument("--wind", type=float, default=None, metavar="M_S",
                   help="spray-deposition: crosswind in m/s, positive blowing to the right, "
                        "-10..10 (default 0.3)")
    s.add_argument("--nozzle-height", type=float, default=None, metavar="M",
                   help="spray-deposition: nozzle height above the ground in m (default 1.2)")


def run(args) -> int:
    from host.console import refusing
    return refusing(_run, args)


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def _run(args) -> int:
    from dataclasses import replace

    from host.console import emit_json, progress, table
    from host.experiments import spray as P
    from sim.spray import SprayConditions

    seed = P.DEFAULT_SEED if args.seed_default else args.seed
    passes = 12 if args.passes is None else args.passes
    if not 1 <= passes <= 50:
        raise ValueError(f"--passes must be in 1..50, got {passes}")
    cond = SprayConditions()
    if args.wind is not None:
        cond = replace(cond, wind_m_s=args.wind)
    if args.nozzle_height is not None:
        cond = replace(cond, height_m=args.nozzle_height)
    keep: dict = {}
    with progress(P.total_runs(passes), "spray runs", not args.quiet) as step:
        res = P.spray_experiment(seed=seed, passes=passes, cond=cond, progress=step, keep=keep)
    res["bars_missed"] = P.spray_bars(res)
    if args.plots:
        from host.experiments.spray_plots import write_figures
        from host.plots_index import figures
        figures(args.name, res, lambda: write_figures(res, keep, args.plots))
    if args.json:
        emit_json(res)
        return 0
    t, p = res["table4"], P.PAPER_TABLE4
    table(f"Table 4: deposition mL/m^2, ours (paper), {passes} passes",
          ["method", *P.COLUMNS],
          [[m, *(f"{t[m][c]:.2f} ({p[m][c]})" for c in P.COLUMNS)] for m in ("full", "row")])
    pt = P.PAPER_TOTALS_ML
    table("Totals over the 98 sampling squares", ["", "full / mL", "row / mL", "saving",
                                                  "paper saving"],
          [["total", f"{res['total_ml']['full']:.1f}", f"{res['total_ml']['row']:.1f}",
            _pct(res["saving"]["overall"]), f"11.4 % ({pt['total']['full']:.0f} vs "
                                            f"{pt['total']['row']:.0f} mL)"],
           ["inter-row", f"{res['inter_row_ml']['full']:.1f}",
            f"{res['inter_row_ml']['row']:.1f}", _pct(res["saving"]["inter_row"]),
            f"20.4 % ({pt['inter_row']['full']:.0f} vs {pt['inter_row']['row']:.0f} mL)"]])
    rows = []
    for ctl, speeds in res["by_controller"].items():
        for v, cells in speeds.items():
            for layout, c in cells.items():
                rows.append([ctl, v, layout, _pct(c["saving_overall"]),
                             _pct(c["saving_inter_row"]), _pct(c["on_band"]),
                             f"{c['mean_abs_cm']:.2f}"])
    table("Row-oriented spraying on the boom's track: savings against full coverage",
          ["controller", "m/s", "layout", "overall", "inter-row", "on the plant band",
           "boom error cm"], rows)
    print("gap ours - paper's controller, inter-row saving: " +
          ", ".join(f"{v} m/s {100 * g:+.2f} pt" for v, g in res["gap_inter_row"].items()))
    print("bars missed: " + ("none" if not res["bars_missed"] else "; ".join(res["bars_missed"])))
    for path in res.get("plots", []):
        print(f"plot: {path}")
    return 0

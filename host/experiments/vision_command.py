"""The vision experiments on the command line: ``fieldplc experiment vision-accuracy |
vision-robustness | vision-kalman | closed-loop`` (host.experiments.vision, .closed_loop)."""

from __future__ import annotations

import os

NAMES = ("vision-accuracy", "vision-robustness", "vision-kalman", "closed-loop")

__all__ = ["NAMES", "add_arguments", "run"]


class _Usage(Exception):
    pass


def add_arguments(s) -> None:
    """The vision experiments' own options on ``fieldplc experiment``."""
    s.add_argument("--frames", type=int, default=None,
                   help="vision-accuracy frames (default 60), vision-robustness frames a cell "
                        "(20), vision-kalman frames (50)")
    s.add_argument("--pipeline", choices=("ours", "paper"), default="ours",
                   help="vision-kalman and closed-loop: the vision pipeline (default ours)")
    s.add_argument("--size", default="640x360",
                   help="closed-loop: the rendered frame size (default 640x360)")


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise _Usage(f"--size must be WIDTHxHEIGHT, got {text!r}") from None
    if not (64 <= w <= 3840 and 36 <= h <= 2160):
        raise _Usage(f"--size {w}x{h} is outside 64x36..3840x2160")
    return w, h


def run(args) -> int:
    from host.console import refusing
    return refusing(_run, args, (_Usage, ValueError))


def _run(args) -> int:
    from host.console import emit_json, progress, table
    from host.experiments import vision as V
    from host.plots_index import figures

    seed = V.DEFAULT_SEED if args.seed_default else args.seed
    if args.name == "vision-accuracy":
        n = 60 if args.frames is None else args.frames
        kept: list = []
        with progress(n, "frames", not args.quiet) as step:
            res = V.vision_accuracy(seed=seed, frames=n, progress=step,
                                    keep=kept if args.plots else None)
        res["bars_missed"] = V.accuracy_bars(res)
        if args.plots:
            from host.experiments.vision_plots import detect_figure
            figures(args.name, res, lambda: [detect_figure(kept, os.path.join(
                args.plots, "vision-detect.jpg"))])
        if args.json:
            emit_json(res)
            return 0
        rows = []
        for t, e in res["paper"]["thresholds"].items():
            p = V.PAPER_TABLE2[int(t)]
            rows.append([f"paper, thr {t}", *_err_cells(e), f"{p[1]} / {p[3]} / {p[4]}"])
        rows.append(["ours", *_err_cells(res["ours"]), ""])
        table(f"Table 2 on {n} synthetic frames", ["pipeline", "accuracy", "angle err deg "
              "(mean, sd)", "offset err cm (mean, sd)", "found", "ms", "paper (angle / offset "
              "/ accuracy %)"], rows)
        _bars(res)
        for p in res.get("plots", []):
            print(f"plot: {p}")
        return 0
    if args.name == "vision-robustness":
        n = 20 if args.frames is None else args.frames
        with progress(9 * n, "frames", not args.quiet) as step:
            res = V.vision_robustness(seed=seed, frames=n, progress=step)
        res["bars_missed"] = V.robustness_bars(res)
        if args.json:
            emit_json(res)
            return 0
        rows = []
        for h, bands in res["paper"].items():
            for b, c in bands.items():
                o = res["ours"][h][b]
                p = V.PAPER_TABLE1[(int(h), b)]
                rows.append([h, b, f"{c['target_pixel_ratio'] * 100:.1f} ({p[0]}-{p[1]})",
                             f"{c['success'] * 100:.0f} ({p[4]})", f"{c['ms']:.0f}",
                             f"{o['success'] * 100:.0f}", f"{o['ms']:.1f}"])
        table(f"Table 1 on {n} synthetic frames a cell", ["height cm", "light",
              "target pixels % (paper)", "paper pipeline success % (paper)", "paper ms",
              "ours success %", "ours ms"], rows)
        _bars(res)
        return 0
    if args.name == "vision-kalman":
        n = 50 if args.frames is None else args.frames
        with progress(n, "frames", not args.quiet) as step:
            res = V.vision_kalman(seed=seed, frames=n, pipeline=args.pipeline, progress=step)
        if args.plots:
            from host.experiments.vision_plots import kalman_figure
            figures(args.name, res, lambda: [kalman_figure(res, os.path.join(
                args.plots, "vision-kalman.png"))])
        if args.json:
            emit_json(res)
            return 0
        table(f"Kalman filter over {n} frames at {res['speed_m_s']} m/s ({args.pipeline})",
              ["", "value"],
              [["mean |raw - filtered| offset cm (paper 2.26)", res["raw_vs_filtered_offset_cm"]],
               ["raw offset error cm", res["raw_offset_err_cm"]],
               ["filtered offset error cm", res["filtered_offset_err_cm"]],
               ["raw / filtered offset jitter cm", f"{res['raw_offset_jitter_cm']} / "
                                                   f"{res['filtered_offset_jitter_cm']}"],
               ["distorted frames", res["distorted_frames"]]])
        for p in res.get("plots", []):
            print(f"plot: {p}")
        return 0
    if args.name == "closed-loop":
        from host.experiments import closed_loop as C

        size = _size(args.size)
        passes = C.DEFAULT_PASSES if args.passes is None else args.passes
        from host.experiments.seeds import default_jobs
        jobs = default_jobs() if args.jobs is None else args.jobs
        try:                           # before the progress bar, in the options' names
            C.check_run(passes, jobs)
        except ValueError as exc:
            raise _Usage(f"--{exc}") from None
        tracks: dict = {}
        with progress(C.total_cells(), "closed-loop cells", not args.quiet) as step:
            res = C.closed_loop(seed=seed, passes=passes, pipeline=args.pipeline, size=size,
                                progress=step, engine=args.engine,
                                tracks=tracks if args.plots else None, jobs=jobs)
        res["bars_missed"] = C.closed_loop_bars(res)
        if args.plots:
            from host.experiments.vision_plots import closed_loop_figures
            figures(args.name, res, lambda: closed_loop_figures(tracks, args.plots))
        if args.json:
            emit_json(res)
            return 0
        rows = []
        for ctl, speeds in res["vision"].items():
            for speed, cells in speeds.items():
                for name, m in cells.items():
                    s = res["statistical"][ctl][speed][name]
                    rows.append([ctl, speed, name, f"{m['mean_abs_cm']:.2f}",
                                 f"{m['within_15cm'] * 100:.1f}", f"{s['mean_abs_cm']:.2f}",
                                 f"{s['within_15cm'] * 100:.1f}"])
        table(f"Closed loop ({args.pipeline} vision) beside the statistical camera: mean "
              f"|deviation| cm, within +-15 cm %", ["controller", "m/s", "layout",
              "vision mean", "vision within", "statistical mean", "statistical within"], rows)
        _bars(res)
        for p in res.get("plots", []):
            print(f"plot: {p}")
        return 0
    raise _Usage(f"unknown experiment {args.name!r}")


def _err_cells(e: dict) -> list:
    def f(x):
        return "-" if x is None else f"{x:.2f}"
    return [f"{e['accuracy'] * 100:.1f} %",
            f"{f(e['angle_err_deg_mean'])}, {f(e['angle_err_deg_std'])}",
            f"{f(e['offset_err_cm_mean'])}, {f(e['offset_err_cm_std'])}",
            f"{e['found'] * 100:.0f} %", f"{e['ms_median']:.1f}"]


def _bars(res: dict) -> None:
    print("bars missed: " + ("none" if not res["bars_missed"] else "; ".join(res["bars_missed"])))

"""``fieldplc vision detect|video|crbd``: the guidance line of images, of a frame sequence
published on CAN, and the CRDA on a Crop Row Benchmark Dataset folder."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import cv2
import numpy as np

from host.vision.localize import camera_for
from host.vision.pipelines import (IMAGE_SUFFIXES, PIPELINES, detect, load_image,
                                   sequence_params)
from host.vision.ours import ROW_MODELS
from host.vision.result import Detection, VisionError

__all__ = ["add_parser", "run", "image_paths"]

DEFAULT_SEED = 20230691


class _Usage(Exception):
    pass


def _emit(obj: dict) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def image_paths(args: list[str]) -> list[Path]:
    """Every IMAGE argument, and the images of every folder argument (sorted by name)."""
    out: list[Path] = []
    for a in args:
        p = Path(a)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() in IMAGE_SUFFIXES)
            if not found:
                raise _Usage(f"{p}: no images in this folder ({', '.join(IMAGE_SUFFIXES)})")
            out += found
        elif p.exists():
            out.append(p)
        else:
            raise _Usage(f"{p}: no such file or folder")
    return out


def _params(args) -> dict:
    if args.pipeline == "paper":
        if getattr(args, "rows", None) is not None:
            raise _Usage("--rows is our pipeline's row model; the paper's fits straight lines")
        if args.threshold is not None and not 1 <= args.threshold <= 10000:
            raise _Usage(f"--threshold must be in 1..10000, got {args.threshold}")
        return {"thr": 35 if args.threshold is None else args.threshold}
    if args.threshold is not None:
        raise _Usage("--threshold is the paper's pipeline's accumulated threshold; ours has none")
    rows = getattr(args, "rows", None)
    return {} if rows is None else {"rows": rows}


def _synthetic(n: int, seed: int, size=(1920, 1080)):
    from host.experiments.vision import draw_frame

    rng = np.random.default_rng(seed)
    for k in range(n):
        frame, truth, cam = draw_frame(rng, size=size)
        yield f"synthetic-{k:03d}", frame, truth, cam


def _draw(r: dict, folder: str, name: str, frame, det: Detection, truth=None) -> None:
    """The frame with its lines drawn, as ``r["drawn"]``; a drawing that cannot be written (a
    full disk) is ``r["draw_error"]``, and the results of every image are kept."""
    import cv2

    from host.vision.draw import draw_detection

    path = os.path.join(folder, Path(name).stem + "-guidance.png")
    try:
        os.makedirs(folder, exist_ok=True)
        ok = cv2.imwrite(path, draw_detection(frame, det, truth))
    except (OSError, cv2.error):
        ok = False
    if ok:
        r["drawn"] = path
        return
    r["draw_error"] = f"--draw: cannot write {path}"
    if os.path.isfile(path) and not os.path.islink(path):
        try:
            os.unlink(path)            # what a failed write left of it
        except OSError:
            pass


def _say_draw_errors(results: list) -> None:
    """Drawings that could not be written, said after the results (the CLI exits 1)."""
    bad = [r["draw_error"] for r in results if r.get("draw_error")]
    if bad:
        from host.plots_index import PLOT_ERRORS
        PLOT_ERRORS.append(f"{len(bad)} of {len(results)} drawings not written; the first: "
                           f"{bad[0].split(': ', 1)[1]}")


def cmd_detect(args) -> int:
    params = _params(args)
    results = []
    if args.synthetic is not None:
        if not 1 <= args.synthetic <= 1000:
            raise _Usage(f"--synthetic must be in 1..1000, got {args.synthetic}")
        if args.images:
            raise _Usage("give images or --synthetic N, not both")
        for name, frame, truth, cam in _synthetic(args.synthetic, args.seed):
            det = detect(frame, args.pipeline, geometry=cam.geometry, **params)
            r = {"image": name, **det.as_json(),
                 "truth": {"heading_deg": round(truth.heading_deg, 3),
                           "offset_cm": round(truth.offset_cm, 3)}}
            if args.draw:
                _draw(r, args.draw, name, frame, det, truth.guidance_px)
            results.append(r)
    else:
        if not args.images:
            raise _Usage("give one or more images or folders (or --synthetic N)")
        paths = image_paths(args.images)
        for p in paths:
            try:
                frame = load_image(p)
            except VisionError as exc:
                if len(paths) == 1:
                    raise _Usage(str(exc)) from None
                results.append({"image": str(p), "error": str(exc)})
                continue
            det = detect(frame, args.pipeline, **params)
            r = {"image": str(p), **det.as_json()}
            if args.draw:
                _draw(r, args.draw, p.name, frame, det)
            results.append(r)
    single = len(results) == 1 and not args.synthetic and len(args.images) == 1 and \
        not Path(args.images[0]).is_dir()
    _say_draw_errors(results)
    if args.json:
        _emit({k: v for k, v in results[0].items() if k != "image"} if single else
              {"results": results})
        return 0
    for r in results:
        if "error" in r:
            print(f"{r['image']}: error: {r['error']}")
        elif r["guidance"] is None:
            print(f"{r['image']}: {r['width']}x{r['height']}, {len(r['rows'])} rows, no "
                  f"guidance ({r.get('reason', '')}), {r['ms']:.1f} ms")
        else:
            t = r.get("truth")
            print(f"{r['image']}: {r['width']}x{r['height']}, {len(r['rows'])} rows, heading "
                  f"{r['heading_deg']:+.2f} deg, offset {r['offset_cm']:+.2f} cm, confidence "
                  f"{r['confidence']:.2f}, {r['ms']:.1f} ms" +
                  (f" (truth {t['heading_deg']:+.2f} deg, {t['offset_cm']:+.2f} cm)" if t
                   else ""))
        if r.get("drawn"):
            print(f"  drawn: {r['drawn']}")
        elif r.get("draw_error"):
            print(f"  not drawn: {r['draw_error']}")
    return 0


def _frames_of(args):
    """(name, frame, truth or None, geometry or None) of the sequence: a video file, a folder
    of images (by name) or synthetic frames of a vehicle driving along a row."""
    import cv2

    if args.synthetic:
        from sim.camera import SceneSpec, SyntheticCamera, curved_rows

        rng = np.random.default_rng(args.seed)
        line = curved_rows(0.0, 0.0, float(rng.choice([-1, 1]) * rng.uniform(20.0, 50.0)),
                           start_mm=3000.0)
        cam = SyntheticCamera(line, SceneSpec(growth_cm=30.0), seed=int(rng.integers(2**31)))
        x, step = 3000.0, args.speed * 1000.0 / args.fps
        for k in range(args.synthetic):
            frame, truth = cam.render(x, line(x), 0.0, frame_seed=k)
            yield f"synthetic-{k:04d}", frame, truth, cam.geometry
            x += step
        return
    src = Path(args.source)
    if src.is_dir():
        for p in image_paths([str(src)]):
            try:
                yield p.name, load_image(p), None, None
            except VisionError as exc:
                print(f"fieldplc vision video: {exc}", file=sys.stderr)
                yield p.name, None, None, None
        return
    if not src.exists():
        raise _Usage(f"{src}: no such file or folder")
    cap = cv2.VideoCapture(str(src))
    if not cap.isOpened():
        raise _Usage(f"{src}: not a video OpenCV can open (nor a folder of images)")
    k = 0
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            yield f"{src.name}#{k}", frame, None, None
            k += 1
    finally:
        cap.release()
    if k == 0:
        raise _Usage(f"{src}: no frame could be decoded")


def cmd_video(args) -> int:
    import can

    from host.can_link import FrameError, GuidanceSender, bus_from_args
    from host.vision.kalman import GuidanceTracker

    params = {**sequence_params(args.pipeline), **_params(args)}
    if not 1.0 <= args.fps <= 240.0:
        raise _Usage(f"--fps must be in 1..240, got {args.fps}")
    if not 0.0 <= args.aim_distance_cm <= 1000.0:
        raise _Usage(f"--aim-distance-cm must be in 0..1000, got {args.aim_distance_cm}")
    if args.synthetic is not None and not 1 <= args.synthetic <= 10000:
        raise _Usage(f"--synthetic must be in 1..10000, got {args.synthetic}")
    if args.synthetic is not None and args.source:
        raise _Usage("give a video file or folder, or --synthetic N, not both")
    if args.synthetic is None and not args.source:
        raise _Usage("give a video file or a folder of frames (or --synthetic N)")
    if args.synthetic is None and "--speed" in getattr(args, "given_flags", set()):
        raise _Usage("--speed is the --synthetic vehicle's; a video has its own")
    from host.boom_session import check_vehicle_speed
    try:
        check_vehicle_speed(args.speed)
    except ValueError as exc:
        raise _Usage(str(exc)) from None
    try:
        bus = bus_from_args(args)
    except ValueError as exc:
        raise _Usage(str(exc)) from None
    tracker = GuidanceTracker()
    sender = GuidanceSender(bus)
    frames, valid, sent, errors = [], 0, 0, 0
    send_errors, last_send_error = 0, ""
    try:
        for name, frame, truth, geo in _frames_of(args):
            if frame is None:
                det = None
                errors += 1
            else:
                det = detect(frame, args.pipeline, geometry=geo, **params)
            # the offset at the camera's aiming point: the top edge of its view on the ground
            # (CameraGeometry.d_max_m), a fixed distance ahead whatever the crop's height
            o_aim = None
            if det is not None and det.valid:
                o_aim = det.offset_ahead(camera_for(geo, frame.shape[1], frame.shape[0]).d_max_m)
            f = tracker.update(det.heading_deg if det else None, o_aim)
            ok = f.valid and f.fresh
            try:
                if ok:
                    h = max(-90.0, min(90.0, f.heading_deg))
                    o = max(-100.0, min(100.0, f.offset_cm))
                    sender.send(h, o, args.aim_distance_cm, valid=True,
                                quality_pct=int(round(100 * (det.confidence if det else 0))))
                else:
                    # nothing fresh: the ECU is told so (valid = 0) and never sees a stale line
                    sender.send(0.0, 0.0, args.aim_distance_cm, valid=False, quality_pct=0)
                sent += 1
            except FrameError as exc:
                raise _Usage(str(exc)) from None
            except can.CanError as exc:
                # a real bus refuses a frame at times (no node acknowledges it, the adapter's
                # queue is full, bus-off): counted and said, the next frames still go out
                send_errors += 1
                last_send_error = str(exc) or type(exc).__name__
            valid += ok
            rec = {"frame": name, "valid": bool(ok),
                   "raw_heading_deg": None if not det or not det.valid else
                   round(det.heading_deg, 3),
                   "raw_offset_cm": None if o_aim is None else round(o_aim, 3),
                   "heading_deg": round(f.heading_deg, 3) if ok else None,
                   "offset_cm": round(f.offset_cm, 3) if ok else None,
                   "distorted": f.distorted}
            if truth is not None:
                rec["true_offset_cm"] = round(truth.offset_cm, 3)
            frames.append(rec)
    finally:
        bus.shutdown()
    res = {"frames": len(frames), "valid": valid, "sent": sent, "unreadable": errors,
           "distorted": tracker.distorted, "interface": args.can_interface,
           "channel": args.can_channel, "pipeline": args.pipeline, "sequence": frames,
           **({"send_errors": send_errors, "last_send_error": last_send_error}
              if send_errors else {})}
    if args.json:
        _emit(res)
    else:
        print(f"{len(frames)} frames, {valid} with guidance, {sent} GUIDANCE frames sent on "
              f"{args.can_interface}:{args.can_channel} ({tracker.distorted} distorted, "
              f"{errors} unreadable)")
    if send_errors:
        print(f"fieldplc vision video: error: {send_errors} of {len(frames)} GUIDANCE frames "
              f"not sent; the last: {last_send_error}", file=sys.stderr)
        return 1
    return 0


def _perturb(frame: np.ndarray, gt: np.ndarray, args) -> tuple[np.ndarray, np.ndarray]:
    """The photograph and its ground truth as ``vision crbd``'s perturbations change them:
    mirrored left to right (a row at u moves to w - u: c_v to -c_v, pixel i spanning
    [i, i + 1)), recompressed as JPEG at a quality, its brightness times a gain (the ground
    truth unchanged by the last two)."""
    if args.mirror:
        frame = np.ascontiguousarray(frame[:, ::-1])
        gt = np.column_stack([-gt[:, 0], gt[:, 1]])
    if args.jpeg_quality is not None:
        _, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, args.jpeg_quality])
        frame = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    if args.gain is not None:
        frame = cv2.convertScaleAbs(frame, alpha=args.gain)
    return frame, gt


def cmd_crbd(args) -> int:
    from host.vision.crda import crda, read_crp, read_tmg, rows_u_from_polylines

    root = Path(args.folder)
    img_dir, gt_dir = root / "images", root / "gt"
    if not img_dir.is_dir() or not gt_dir.is_dir():
        raise _Usage(f"{root}: a CRBD folder holds images/ and gt/ (and tmgem/)")
    params = _params(args)
    per, ours, tm, ms = [], [], [], []
    for p in image_paths([str(img_dir)]):
        gt_path = gt_dir / (p.stem + ".crp")
        if not gt_path.exists():
            continue
        try:
            frame = load_image(p)
            gt = read_crp(gt_path)
        except (VisionError, ValueError) as exc:
            raise _Usage(str(exc)) from None
        h, w = frame.shape[:2]
        frame, gt = _perturb(frame, gt, args)
        det = detect(frame, args.pipeline, **params)
        try:
            score = crda(rows_u_from_polylines(det.row_polylines or
                                               [[[r[0], r[1]], [r[2], r[3]]] for r in det.rows],
                                               w, h), gt, w, h)
        except ValueError as exc:           # a ground truth longer than the image is high
            raise _Usage(f"{gt_path}: {exc}") from None
        rec = {"image": p.name, "crda": round(score, 4), "ms": round(det.ms, 2)}
        tmg = root / "tmgem" / (p.stem + ".tmg")
        if tmg.exists():
            # a TMGEM file that cannot be read (read_tmg's error names it) or does not fit
            # its image: named, not a traceback
            try:
                tmg_rows = read_tmg(tmg)
            except ValueError as exc:
                raise _Usage(str(exc)) from None
            if args.mirror:
                tmg_rows = w - tmg_rows[:, ::-1]
            try:
                rec["tmgem"] = round(crda(tmg_rows, gt, w, h), 4)
            except ValueError as exc:
                raise _Usage(f"{tmg}: {exc}") from None
            tm.append(rec["tmgem"])
        per.append(rec)
        ours.append(score)
        ms.append(det.ms)
    if not per:
        raise _Usage(f"{root}: no image with ground truth")
    res = {"images": len(per), "pipeline": args.pipeline,
           "perturbation": {"mirror": bool(args.mirror), "jpeg_quality": args.jpeg_quality,
                            "gain": args.gain},
           "crda_mean": round(float(np.mean(ours)), 4),
           "crda_median": round(float(np.median(ours)), 4),
           "tmgem_mean": round(float(np.mean(tm)), 4) if tm else None,
           "tmgem_median": round(float(np.median(tm)), 4) if tm else None,
           "ms_median": round(float(np.median(ms)), 2), "per_image": per}
    if args.json:
        _emit(res)
    else:
        changed = ", ".join(x for x in (
            "mirrored" if args.mirror else "",
            f"JPEG quality {args.jpeg_quality}" if args.jpeg_quality is not None else "",
            f"gain {args.gain:g}" if args.gain is not None else "") if x)
        print(f"{len(per)} images{' (' + changed + ')' if changed else ''}: CRDA (m = 3) mean "
              f"{res['crda_mean']:.4f}, median "
              f"{res['crda_median']:.4f}" + (f"; TMGEM mean {res['tmgem_mean']:.4f}, median "
                                             f"{res['tmgem_median']:.4f}" if tm else ""))
    return 0


def _quality(text: str) -> int:
    try:
        q = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"JPEG quality {text!r} is not a whole number") from None
    if not 1 <= q <= 100:
        raise argparse.ArgumentTypeError(f"JPEG quality {q} is outside 1..100")
    return q


def _gain(text: str) -> float:
    try:
        g = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"gain {text!r} is not a number") from None
    if not 0.1 <= g <= 10.0:        # (NaN fails this too)
        raise argparse.ArgumentTypeError(f"gain {g} is outside 0.1..10")
    return g


def add_parser(sub) -> None:
    from host.can_link import add_can_arguments

    s = sub.add_parser("vision", help="the crop-row guidance line from camera frames")
    vs = s.add_subparsers(dest="vision_command", metavar="detect|video|crbd")
    vs.required = True

    def common(p):
        p.add_argument("--pipeline", choices=PIPELINES, default="ours",
                       help="ours (default) or the paper's (sec. 2.2)")
        p.add_argument("--threshold", type=int, default=None,
                       help="the paper's accumulated Hough threshold (default 35)")
        p.add_argument("--seed", type=int, default=DEFAULT_SEED,
                       help="seed of the --synthetic frames (default fixed)")
        p.add_argument("--json", action="store_true", help="print one JSON object")

    d = vs.add_parser("detect", help="rows, auxiliary lines, guidance line, heading and offset "
                                     "of images (any size)")
    d.add_argument("images", nargs="*", metavar="IMAGE|DIR")
    d.add_argument("--draw", metavar="DIR", help="write each image with the lines drawn")
    d.add_argument("--synthetic", type=int, default=None, metavar="N",
                   help="instead of images: N frames of the synthetic camera, with the truth")
    d.add_argument("--rows", choices=ROW_MODELS, default=None,
                   help="ours: the rows' centre straight (default for single images) or "
                        "curved")
    common(d)
    d.set_defaults(func=run, vision_func=cmd_detect)

    v = vs.add_parser("video", help="a frame sequence through the Kalman filter, the guidance "
                                    "published on CAN (the DBC's GUIDANCE)")
    v.add_argument("source", nargs="?", metavar="FILE|DIR",
                   help="a video file or a folder of frames (sorted by name)")
    v.add_argument("--synthetic", type=int, default=None, metavar="N",
                   help="instead: N frames of the synthetic camera driving along a row")
    v.add_argument("--fps", type=float, default=30.0, help="frame rate (default 30)")
    v.add_argument("--speed", type=float, default=0.5,
                   help="--synthetic: the vehicle's speed in m/s (default 0.5)")
    v.add_argument("--aim-distance-cm", type=float, default=200.0,
                   help="the aiming point's distance to the nozzle, l1 (default 200 cm)")
    v.add_argument("--rows", choices=ROW_MODELS, default=None,
                   help="ours: the rows' centre curved (default for a sequence: the Kalman "
                        "filter takes the scatter) or straight")
    add_can_arguments(v)
    common(v)
    v.set_defaults(func=run, vision_func=cmd_video)

    c = vs.add_parser("crbd", help="CRDA (m = 3) on a Crop Row Benchmark Dataset folder, "
                                   "beside TMGEM's")
    c.add_argument("folder", metavar="DIR", help="holding images/, gt/ and tmgem/")
    c.add_argument("--rows", choices=ROW_MODELS, default=None,
                   help="ours: the rows' centre straight (default, as for single images) or "
                        "curved")
    c.add_argument("--mirror", action="store_true",
                   help="mirror every photograph left to right (and its ground truth and "
                        "TMGEM's rows)")
    c.add_argument("--jpeg-quality", type=_quality, default=None, metavar="Q",
                   help="recompress every photograph as JPEG at quality Q (1-100) first")
    c.add_argument("--gain", type=_gain, default=None, metavar="G",
                   help="multiply every photograph's brightness by G (0.1-10, saturating)")
    common(c)
    c.set_defaults(func=run, vision_func=cmd_crbd)


def run(args) -> int:
    try:
        if getattr(args, "seed", None) is None:
            args.seed = DEFAULT_SEED
        return args.vision_func(args)
    except (_Usage, VisionError) as exc:
        print(f"fieldplc vision {args.vision_command}: error: {exc}", file=sys.stderr)
        return 2

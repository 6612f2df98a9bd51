"""``fieldplc vision`` and the vision experiments end to end: JSON shapes, drawings, CAN, CRDA
on a CRBD-like folder, and the closed loop on a short track."""

import json

import cv2
import numpy as np
import pytest

from host.can_link import decode_guidance, open_bus
from host.cli import main
from sim.camera import SceneSpec, SyntheticCamera, straight_rows

KEYS = {"width", "height", "rows", "left", "right", "guidance", "heading_deg", "offset_cm",
        "confidence", "ms"}


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    d = tmp_path_factory.mktemp("frames")
    cam = SyntheticCamera(straight_rows(), SceneSpec(vibration_deg=0.0), seed=4, size=(640, 360))
    truths = []
    for k in range(4):
        f, t = cam.render(5000.0 + 17.0 * k, 40.0, 0.0, frame_seed=k)
        cv2.imwrite(str(d / f"f{k:02d}.png"), f)
        truths.append(t)
    return d, truths


def test_detect_one_image_prints_the_design_json(capsys, frames):
    d, truths = frames
    code, out, _ = _run(capsys, "vision", "detect", str(d / "f00.png"), "--json")
    assert code == 0
    j = json.loads(out)
    assert KEYS <= set(j) and j["width"] == 640 and j["height"] == 360
    assert j["guidance"] is not None and len(j["rows"]) >= 3
    assert abs(j["offset_cm"] - truths[0].offset_cm) < 5.0
    assert all(len(r) == 4 for r in j["rows"]) and "row_polylines" in j


def test_detect_takes_our_row_model_and_the_paper_pipeline_refuses_it(capsys, frames):
    d, truths = frames
    code, out, _ = _run(capsys, "vision", "detect", str(d / "f00.png"), "--rows", "curved",
                        "--json")
    assert code == 0 and abs(json.loads(out)["offset_cm"] - truths[0].offset_cm) < 5.0
    code, _, err = _run(capsys, "vision", "detect", str(d / "f00.png"), "--rows", "curved",
                        "--pipeline", "paper")
    assert code == 2 and "--rows is our pipeline's row model" in err
    with pytest.raises(SystemExit):
        main(["vision", "detect", str(d / "f00.png"), "--rows", "bent"])
    assert "invalid choice: 'bent'" in capsys.readouterr().err


def test_detect_a_folder_with_a_bad_file_reports_each(capsys, frames, tmp_path):
    d, _ = frames
    for k in range(2):
        (tmp_path / f"a{k}.png").write_bytes((d / f"f{k:02d}.png").read_bytes())
    (tmp_path / "b.png").write_bytes(b"not a png")
    cv2.imwrite(str(tmp_path / "c.png"), np.zeros((50, 50, 3), np.uint8))
    code, out, _ = _run(capsys, "vision", "detect", str(tmp_path), "--json", "--draw",
                        str(tmp_path / "drawn"))
    assert code == 0
    res = json.loads(out)["results"]
    assert [r["image"].rsplit("/", 1)[-1] for r in res] == ["a0.png", "a1.png", "b.png", "c.png"]
    assert "not an image" in res[2]["error"]
    assert res[3]["guidance"] is None and res[3]["reason"]
    assert (tmp_path / "drawn" / "a0-guidance.png").exists()
    assert cv2.imread(str(tmp_path / "drawn" / "a0-guidance.png")).shape == (360, 640, 3)


def test_detect_a_single_bad_file_is_an_error_with_the_reason(capsys, tmp_path):
    p = tmp_path / "x.jpg"
    p.write_bytes(b"")
    code, out, err = _run(capsys, "vision", "detect", str(p), "--json")
    assert code == 2 and out == "" and "empty file" in err
    code, _, err = _run(capsys, "vision", "detect", str(tmp_path / "none.png"))
    assert code == 2 and "no such file" in err
    code, _, err = _run(capsys, "vision", "detect", str(p), "--threshold", "30")
    assert code == 2 and "threshold" in err


def test_detect_synthetic_frames_carry_their_truth(capsys):
    code, out, _ = _run(capsys, "vision", "detect", "--synthetic", "1", "--seed", "5", "--json")
    assert code == 0
    r = json.loads(out)["results"][0]
    assert r["guidance"] is not None and abs(r["offset_cm"] - r["truth"]["offset_cm"]) < 5.0


def test_video_publishes_guidance_on_can(capsys, frames, tmp_path):
    d, _ = frames
    for p in sorted(d.iterdir()):
        (tmp_path / p.name).write_bytes(p.read_bytes())
    cv2.imwrite(str(tmp_path / "f99.png"), np.zeros((360, 640, 3), np.uint8))   # no rows
    listener = open_bus("virtual", "vision-video-test")
    try:
        code, out, _ = _run(capsys, "vision", "video", str(tmp_path), "--json",
                            "--can-channel", "vision-video-test")
        assert code == 0
        res = json.loads(out)
        got = []
        while True:
            m = listener.recv(timeout=0.2)
            if m is None:
                break
            got.append(decode_guidance(m))
    finally:
        listener.shutdown()
    assert res["frames"] == 5 and res["sent"] == 5 and len(got) == 5
    assert [g.valid for g in got] == [True] * 4 + [False]
    assert [g.frame_counter for g in got] == [0, 1, 2, 3, 4]
    assert abs(got[3].offset_cm - res["sequence"][3]["offset_cm"]) < 0.01


def test_video_goes_on_when_the_bus_refuses_a_frame(capsys, monkeypatch):
    # a real bus refuses a frame at times (no node acknowledges it, a full queue, bus-off):
    # can's error ended the whole run in a traceback, the frames after it never sent
    import can
    from host.can_link import open_bus as real_open

    class Flaky:
        def __init__(self, bus):
            self.bus, self.n = bus, 0

        def send(self, msg, timeout=None):
            self.n += 1
            if self.n in (2, 3):
                raise can.CanOperationError("Transmit buffer full")
            self.bus.send(msg)

        def shutdown(self):
            self.bus.shutdown()

    monkeypatch.setattr("host.can_link.bus_from_args",
                        lambda args: Flaky(real_open("virtual", "flaky-video-test")))
    listener = open_bus("virtual", "flaky-video-test")
    try:
        code, out, err = _run(capsys, "vision", "video", "--synthetic", "5", "--json")
        got = []
        while (m := listener.recv(timeout=0.2)) is not None:
            got.append(decode_guidance(m))
    finally:
        listener.shutdown()
    res = json.loads(out)
    assert code == 1 and res["frames"] == 5 and res["sent"] == 3 and len(got) == 3
    assert res["send_errors"] == 2 and res["last_send_error"] == "Transmit buffer full"
    assert "error: 2 of 5 GUIDANCE frames not sent; the last: Transmit buffer full" in err


def test_video_refuses_the_multicast_interface(capsys, frames):
    d, _ = frames
    code, _, err = _run(capsys, "vision", "video", str(d), "--can-interface", "udp_multicast")
    assert code == 2 and "udp_multicast" in err


def _crbd_like(folder, n=2):
    """A folder laid out as CRBD's, from frames of drawn rows with their ground truth."""
    (folder / "images").mkdir()
    (folder / "gt").mkdir()
    for k in range(n):
        cam = SyntheticCamera(straight_rows(0.0, 1.0 * k), SceneSpec(vibration_deg=0.0),
                              seed=7 + k, size=(320, 240))
        _, t = cam.render(5000.0, 30.0, 0.0, frame_seed=k)
        img = np.full((240, 320, 3), (110, 120, 135), np.uint8)
        for r in t.rows_px:
            cv2.polylines(img, [np.asarray(r).round().astype(np.int32)], False, (40, 160, 60), 6)
        cv2.imwrite(str(folder / "images" / f"crop_row_{k:03d}.JPG"), img)
        rows = [np.asarray(r) for r in t.rows_px]
        lines = []
        for v in range(240):
            us = sorted(float(np.interp(v + 0.5, r[:, 1], r[:, 0])) for r in rows)
            centre = min(us, key=lambda u: abs(u - 160))
            spacing = float(np.median(np.diff(us)))
            lines.append(f"{centre - 160:.3f}\t{spacing:.3f}")
        (folder / "gt" / f"crop_row_{k:03d}.crp").write_text("\n".join(lines) + "\n")


def test_crbd_scores_a_folder(capsys, tmp_path):
    _crbd_like(tmp_path)
    code, out, _ = _run(capsys, "vision", "crbd", str(tmp_path), "--json")
    assert code == 0
    res = json.loads(out)
    assert res["images"] == 2 and res["crda_mean"] > 0.8 and res["tmgem_mean"] is None
    code, _, err = _run(capsys, "vision", "crbd", str(tmp_path / "images"))
    assert code == 2 and "gt/" in err
    # ours' row model is chosen as for detect; the paper's pipeline has none
    code, out, _ = _run(capsys, "vision", "crbd", str(tmp_path), "--rows", "curved", "--json")
    assert code == 0 and json.loads(out)["crda_mean"] > 0.8
    code, _, err = _run(capsys, "vision", "crbd", str(tmp_path), "--rows", "curved",
                        "--pipeline", "paper")
    assert code == 2 and "row model" in err


def test_crbd_perturbations_mirror_the_truth_with_the_photograph(capsys, tmp_path):
    """--mirror mirrors the photograph, its ground truth and TMGEM's rows alike: a TMGEM file
    that is the truth scores 1 either way; --jpeg-quality and --gain change the photograph
    only."""
    from host.vision.crda import read_crp
    _crbd_like(tmp_path)
    (tmp_path / "tmgem").mkdir()
    for gt_path in (tmp_path / "gt").glob("*.crp"):
        gt = read_crp(gt_path)
        full = np.full((240 - len(gt), 3), np.nan)
        rows = gt[:, :1] + np.array([-1.0, 0.0, 1.0])[None, :] * gt[:, 1:] + 160.0
        np.savetxt(tmp_path / "tmgem" / (gt_path.stem + ".tmg"), np.vstack([full, rows]))
    code, out, _ = _run(capsys, "vision", "crbd", str(tmp_path), "--json")
    plain = json.loads(out)
    assert code == 0 and plain["tmgem_mean"] == 1.0
    assert plain["perturbation"] == {"mirror": False, "jpeg_quality": None, "gain": None}
    code, out, _ = _run(capsys, "vision", "crbd", str(tmp_path), "--mirror", "--json")
    mirrored = json.loads(out)
    assert code == 0 and mirrored["tmgem_mean"] == 1.0 and mirrored["perturbation"]["mirror"]
    assert abs(mirrored["crda_mean"] - plain["crda_mean"]) < 0.05
    code, out, _ = _run(capsys, "vision", "crbd", str(tmp_path), "--jpeg-quality", "60",
                        "--gain", "0.8", "--json")
    res = json.loads(out)
    assert code == 0 and res["tmgem_mean"] == 1.0 and res["crda_mean"] > 0.8
    assert res["perturbation"] == {"mirror": False, "jpeg_quality": 60, "gain": 0.8}
    code, out, _ = _run(capsys, "vision", "crbd", str(tmp_path), "--mirror", "--gain", "0.8")
    assert code == 0 and out.startswith("2 images (mirrored, gain 0.8): CRDA (m = 3) mean")
    for bad, says in ((["--jpeg-quality", "0"], "JPEG quality 0 is outside 1..100"),
                      (["--jpeg-quality", "x"], "JPEG quality 'x' is not a whole number"),
                      (["--gain", "nan"], "gain nan is outside 0.1..10"),
                      (["--gain", "20"], "gain 20.0 is outside 0.1..10")):
        with pytest.raises(SystemExit) as e:
            _run(capsys, "vision", "crbd", str(tmp_path), *bad)
        assert e.value.code == 2 and says in capsys.readouterr().err


@pytest.mark.parametrize("k", [0, 37, 160, 319])
def test_a_mirrored_row_lies_where_the_mirrored_photograph_shows_it(k):
    """Pixel k spans [k, k + 1): a row through its middle (u = k + 0.5, c_v = u - w/2) lies,
    mirrored, through the middle of pixel w - 1 - k, at u = w - (k + 0.5): c_v becomes -c_v
    (a mirror about w - 1, c_v to -c_v - 1, is a pixel off)."""
    import argparse
    from host.vision.command import _perturb
    frame = np.zeros((4, 320, 3), np.uint8)
    frame[:, k] = 255
    gt = np.array([[k + 0.5 - 160.0, 50.0]] * 4)
    args = argparse.Namespace(mirror=True, jpeg_quality=None, gain=None)
    img, mgt = _perturb(frame, gt, args)
    col = int(np.flatnonzero(img[0, :, 0])[0])
    assert col == 319 - k
    assert mgt[:, 0] + 160.0 == pytest.approx([col + 0.5] * 4)
    assert mgt[:, 1] == pytest.approx([50.0] * 4)


@pytest.mark.parametrize("what, content, says", [
    ("tmgem", b"\xe2\x28\xa1 not text", "not a CRBD TMGEM result file"),
    ("tmgem", b"1 2 3\n", "detection must have one line per image row (240)"),
    ("gt", b"0 50\n" * 300, "ground truth has 300 lines for an image 240 rows high"),
    # a NaN or a spacing of 0 scored as rows not found: a lower CRDA, silently
    ("gt", b"0 50\n" * 100 + b"nan 50\n" + b"0 50\n" * 19, "line 101: c_v nan, d_v 50.0"),
    ("gt", b"0 50\n" * 10 + b"3 0\n" * 110, "line 11: c_v 3.0, d_v 0.0: the ground truth"),
])
def test_a_crbd_file_that_does_not_fit_is_named(capsys, tmp_path, what, content, says):
    # a TMGEM file that could not be read, or did not fit its image, ended in a traceback,
    # as did a ground truth longer than the image
    _crbd_like(tmp_path)
    (tmp_path / "tmgem").mkdir(exist_ok=True)
    name = "crop_row_001.tmg" if what == "tmgem" else "crop_row_001.crp"
    path = tmp_path / what / name
    path.write_bytes(content)
    code, _, err = _run(capsys, "vision", "crbd", str(tmp_path))
    assert code == 2 and str(path) in err and says in err and "Traceback" not in err


def test_vision_experiments_print_their_json(capsys, tmp_path):
    code, out, _ = _run(capsys, "experiment", "vision-accuracy", "--frames", "2", "--json",
                        "--quiet", "--seed", "3", "--plots", str(tmp_path))
    assert code == 0
    r = json.loads(out)
    # both pipelines drawn on the two frames: a 2 x 2 grid of 640x360 tiles
    fig = cv2.imread(str(tmp_path / "vision-detect.jpg"))
    assert r["plots"] == [str(tmp_path / "vision-detect.jpg")] and fig.shape == (720, 1280, 3)
    assert set(r["paper"]["thresholds"]) == {"25", "35", "45"}
    for e in [r["ours"], *r["paper"]["thresholds"].values()]:
        assert {"accuracy", "angle_err_deg_mean", "angle_err_deg_std", "offset_err_cm_mean",
                "offset_err_cm_std", "frames"} <= set(e) and e["frames"] == 2
    code, out, _ = _run(capsys, "experiment", "vision-kalman", "--frames", "6", "--json",
                        "--quiet", "--plots", str(tmp_path))
    assert code == 0
    k = json.loads(out)
    assert len(k["series"]) == 6 and (tmp_path / "vision-kalman.png").exists()
    code, _, err = _run(capsys, "experiment", "vision-accuracy", "--frames", "0", "--quiet")
    assert code == 2 and "frames" in err


def test_the_robustness_table_has_every_cell(capsys):
    code, out, _ = _run(capsys, "experiment", "vision-robustness", "--frames", "1", "--json",
                        "--quiet")
    assert code == 0
    r = json.loads(out)
    for p in ("paper", "ours"):
        assert set(r[p]) == {"30", "40", "80"}
        for bands in r[p].values():
            assert set(bands) == {"low", "mid", "high"}
            for c in bands.values():
                assert {"success", "target_pixel_ratio", "ms"} <= set(c)


def test_the_closed_loop_drives_the_boom_onto_the_row():
    from host.experiments.closed_loop import closed_loop

    kw = dict(record_m=1.5, field_runs=False, layouts=("parallel",), speeds=(1.0,),
              size=(320, 180))
    a = closed_loop(**kw)
    for ctl in ("paper", "improved"):
        m = a["vision"][ctl]["1"]["parallel"]
        assert m["points"] >= 5 and m["within_15cm"] == 1.0 and m["mean_abs_cm"] < 6.0
        assert m["both_commanded"] == 0
    assert closed_loop(**kw) == a                     # same seed, same run


def test_the_closed_loop_cells_in_worker_processes_give_the_same_run():
    # each cell draws from its own seed: two workers, the same figures and the same tracks
    from host.experiments.closed_loop import closed_loop

    kw = dict(record_m=1.0, field_runs=False, layouts=("parallel", "oblique"), speeds=(1.5,),
              size=(160, 90), passes=2)
    t1: dict = {}
    t2: dict = {}
    calls = []
    a = closed_loop(tracks=t1, **kw)
    b = closed_loop(tracks=t2, jobs=2, progress=lambda: calls.append(1), **kw)
    assert a == b and a["passes"] == 2
    assert set(t1) == {(n, 1.5, c) for n in ("parallel", "oblique")
                       for c in ("paper", "improved")}
    assert t1 == t2 and all(len(t) > 10 for t in t1.values())
    assert len(calls) == 2                            # once a cell
    with pytest.raises(ValueError, match="jobs must be in 1..64, got 0"):
        closed_loop(jobs=0, **kw)


def test_a_drawing_that_cannot_be_written_costs_only_itself(tmp_path):
    # one drawing on a full disk (/dev/full refuses every write with ENOSPC) ended vision
    # detect with a usage error and no results: a folder of a thousand images lost them all
    import os
    import subprocess
    import sys
    draw = tmp_path / "d"
    draw.mkdir()
    os.symlink("/dev/full", draw / "synthetic-000-guidance.png")
    p = subprocess.run([sys.executable, "-m", "host.cli", "vision", "detect", "--synthetic", "2",
                        "--draw", str(draw), "--json"], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 1, p.stderr[-800:]
    first, second = json.loads(p.stdout)["results"]
    assert first["draw_error"] == f"--draw: cannot write {draw}/synthetic-000-guidance.png"
    assert "drawn" not in first and first["guidance"] is not None
    assert second["drawn"] == f"{draw}/synthetic-001-guidance.png"
    assert os.path.getsize(second["drawn"]) > 0
    assert ("error: 1 of 2 drawings not written; the first: cannot write "
            f"{draw}/synthetic-000-guidance.png") in p.stderr
    assert "Traceback" not in p.stderr

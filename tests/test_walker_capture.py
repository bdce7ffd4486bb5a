"""The whole walker capture (walker.capture) and its evaluation (walker.evaluate)."""

import json
from dataclasses import replace

import cv2
import helpers
import numpy as np
import pytest

from walker.body import ANGLE_NAMES
from walker.capture import STAGES, CaptureError, WalkCapture, analyze_walk, capture, read_video
from walker.cli import main
from walker.evaluate import SceneScore, event_error, format_table
from walker.gait import available_models
from walker.synth import (
    STANDARD_WALKER_SCENES,
    generate_truth,
    render_frames,
    render_panorama,
    write_scene,
)

REAL_CLIP = helpers.SHARED_DATA / "footage" / "walker" / "sports2d_demo" / "demo.mp4"

#: meta.json fields of the DESIGN.md contract, and whether they are per frame.
CONTRACT = {
    "fps": False,
    "frames": False,
    "period_frames": False,
    "phase": False,
    "pose": True,
    "anchor_frames": False,
    "complement_anchor_frames": False,
    "torso": True,
    "angles_deg": True,
    "recognition_angles_deg": True,
}


def rmse(a, b):
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def angle_array(record):
    return np.stack([np.asarray(record[n], dtype=float) for n in ANGLE_NAMES], axis=1)


@pytest.fixture(scope="module")
def static_capture(tmp_path_factory):
    """The static_cam scene (150 frames), written as mp4 and captured from the file.

    The capture reports its progress to a callback; the calls are kept in
    ``PROGRESS_EVENTS``.
    """
    tmp = tmp_path_factory.mktemp("capture")
    PROGRESS_EVENTS.clear()
    return _capture_scene(
        STANDARD_WALKER_SCENES["static_cam"],
        tmp,
        progress=lambda *event: PROGRESS_EVENTS.append(event),
    )


#: ``(stage, frames_done, frames_total)`` calls of the static_capture fixture's callback.
PROGRESS_EVENTS: list[tuple[str, int, int]] = []


def _capture_scene(spec, tmp, **kwargs):
    video = write_scene(spec, tmp / "scene")
    scene = json.loads((tmp / "scene" / f"{spec.name}.scene.json").read_text("utf-8"))
    lines = (tmp / "scene" / f"{spec.name}.truth.jsonl").read_text("utf-8").splitlines()
    truth = [json.loads(line) for line in lines]
    kwargs.setdefault("progress", False)
    res = capture(video, tmp / "out", **kwargs)
    return res, scene, truth, tmp / "out"


def _check_accuracy(res, scene, truth, period_rel=0.03, phase_tol=0.05):
    assert res.period_frames == pytest.approx(scene["period_frames"], rel=period_rel)
    phase_err = (res.phase - scene["phase"] + 0.5) % 1.0 - 0.5
    assert abs(phase_err) <= phase_tol
    want = np.array([[rec["angles_deg"][k] for k in ANGLE_NAMES] for rec in truth])
    rec = rmse(angle_array(res.meta["recognition_angles_deg"]), want)
    tracked = rmse(angle_array(res.meta["angles_deg"]), want)
    assert tracked < rec, (tracked, rec)
    assert tracked <= 5.0
    assert event_error(res.anchor_frames, scene["anchor_frames"]) <= 1
    assert event_error(res.complement_anchor_frames, scene["complement_anchor_frames"]) <= 1


def test_meta_json_contract(static_capture):
    res, scene, _, out = static_capture
    meta = json.loads((out / "meta.json").read_text("utf-8"))
    n = scene["n_frames"]
    for key, per_frame in CONTRACT.items():
        assert key in meta, key
        if per_frame and key.endswith("_deg"):
            assert set(meta[key]) == set(ANGLE_NAMES)
            assert all(len(v) == n for v in meta[key].values())
            assert all(isinstance(x, float) for v in meta[key].values() for x in v)
        elif per_frame:
            assert len(meta[key]) == n, key
    assert meta["frames"] == n and isinstance(meta["frames"], int)
    assert meta["fps"] == pytest.approx(30.0)
    assert isinstance(meta["period_frames"], float) and isinstance(meta["phase"], float)
    assert 0.0 <= meta["phase"] < 1.0
    assert all(0.0 <= p < 1.0 for p in meta["pose"])
    assert all(len(t) == 2 and all(isinstance(x, float) for x in t) for t in meta["torso"])
    for key in ("anchor_frames", "complement_anchor_frames"):
        assert meta[key] and all(isinstance(a, int) and 0 <= a < n for a in meta[key])
    assert meta["pose"][0] == pytest.approx(meta["phase"], abs=1e-4)
    assert meta["walker_span"] == [0, n - 1] and all(meta["walker_detected"])
    assert meta["direction"] == scene["direction"]
    # the prior chosen by recognition score (model="auto", the default)
    choice = meta["model_choice"]
    assert choice["requested"] == "auto" and choice["chosen"] == meta["model"]
    assert set(choice["scores"]) == set(available_models())
    assert meta["model"] == max(choice["scores"], key=choice["scores"].get)
    assert meta["model"] == STANDARD_WALKER_SCENES["static_cam"].model == "cgm23"
    assert meta["timings_s"]["model choice"] > 0.0
    # CPU time per stage, and in all (the stages inside the whole capture's)
    cpu = meta["timings_cpu_s"]
    assert set(cpu) == {*STAGES, "total"} and cpu["recognition"] > 0.0
    assert sum(v for k, v in cpu.items() if k != "total") <= cpu["total"] + 1e-3
    # the artefacts (meta.json renamed into place, no temporary file left)
    assert not list(out.glob(".meta.json*"))
    for name in ("angles.png", "overlay.mp4", "overlay_frames.png", "resynth.mp4"):
        assert (out / name).stat().st_size > 0, name
    for part in ("torso", "thigh_near", "foot_far"):
        assert cv2.imread(str(out / "textures" / f"{part}.png")) is not None
    cap = cv2.VideoCapture(str(out / "overlay.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == n
    cap.release()


def test_progress_callback(static_capture):
    """Every stage is reported in order: begun at 0, ended at the frame count, and
    the stages that loop over the frames report about 20 times in between (the
    limb tracking once per pass)."""
    _, scene, _, _ = static_capture
    n = scene["n_frames"]
    events = PROGRESS_EVENTS
    assert events and all(isinstance(x, int) for e in events for x in e[1:])
    assert [e[0] for e in events if e[1] == 0] == list(STAGES)
    ends = [e for e in events if e[1] == e[2] and e[1] > 0]
    assert [e[0] for e in ends] == list(STAGES)
    assert all(e[2] == n for e in events if e[0] != "read")
    for stage in STAGES:
        done = [e[1] for e in events if e[0] == stage]
        assert done == sorted(done) and done[0] == 0 and done[-1] == n
    inner = {s: [e for e in events if e[0] == s and 0 < e[1] < e[2]] for s in STAGES}
    per_frame = ("read", "stabilisation", "detection", "model choice", "recognition")
    for stage in (*per_frame, "overlay", "resynthesis"):
        assert 12 <= len(inner[stage]) <= 25, (stage, len(inner[stage]))
    assert 2 <= len(inner["tracking"]) <= 25  # one per filter pass
    # stages are contiguous: no stage is reported again after the next began
    order = [e[0] for e in events]
    assert [s for k, s in enumerate(order) if k == 0 or s != order[k - 1]] == list(STAGES)


def test_progress_callback_error_aborts(tmp_path):
    """An exception raised by the callback stops the capture (a cancelled job)."""

    class Cancelled(Exception):
        pass

    def cancel(stage, done, total):
        if stage == "stabilisation":
            raise Cancelled(stage)

    frames = [np.zeros((48, 64, 3), np.uint8)] * 20
    with pytest.raises(Cancelled):
        capture(frames, tmp_path / "out", progress=cancel)
    assert not (tmp_path / "out" / "meta.json").exists()


def test_capture_accuracy_on_static_cam(static_capture):
    res, scene, truth, _ = static_capture
    _check_accuracy(res, scene, truth)
    torso = np.array([rec["torso"] for rec in truth])
    assert np.median(np.hypot(*(res.torso - torso).T)) < 3.0


def test_capture_with_a_panning_zooming_camera(tmp_path):
    """The camera follows the walker (pan_zoom cut to 90 frames): the walker stays
    nearly still in the frame, yet is detected (walking test on the reference-frame
    travel, walker.detect), pursued and tracked in every frame."""
    spec = replace(STANDARD_WALKER_SCENES["pan_zoom"], n_frames=90)
    res, scene, truth, _ = _capture_scene(spec, tmp_path, resynth=False, overlay=False)
    assert res.detected.all() and res.meta["camera_moves"]
    assert res.meta["walking_test"] == "detector"
    assert res.meta["walker_travel_heights"] > 1.0
    _check_accuracy(res, scene, truth)
    # homographies in the meta follow the camera: frame -> frame 0
    want = np.array([rec["homography_to_ref"] for rec in truth])
    got = np.array(res.meta["homographies"])
    corners = np.array([[0, 0, 1], [319, 0, 1], [0, 239, 1], [319, 239, 1]], float).T
    a, b = got @ corners, want @ corners
    assert np.abs(a[:, :2] / a[:, 2:] - b[:, :2] / b[:, 2:]).max() < 2.0


def test_frames_without_walker_are_filled_and_marked(tmp_path, monkeypatch):
    """The first frames show only the background: no crash, marked, values filled."""
    spec = replace(STANDARD_WALKER_SCENES["static_cam"], n_frames=60)
    truth = generate_truth(spec)
    frames = list(render_frames(spec, truth))
    pano = render_panorama(spec, truth)
    rng = np.random.default_rng(3)
    for i in range(10):  # the scene's background alone, with the same noise level
        h = truth.arrays["H"][i]
        bg = cv2.warpAffine(pano, h[:2] / h[2, 2], (spec.width, spec.height))
        noisy = bg.astype(np.float32) + rng.normal(0.0, spec.noise_sigma, bg.shape)
        frames[i] = np.clip(noisy + 0.5, 0, 255).astype(np.uint8)
    res = capture(frames, tmp_path, progress=False, resynth=False, overlay=False)
    meta = json.loads((tmp_path / "meta.json").read_text("utf-8"))
    assert not any(meta["walker_detected"][:10])
    assert set(range(10)) <= set(meta["filled_frames"])
    assert meta["walker_span"][0] >= 10
    assert len(meta["pose"]) == len(meta["torso"]) == 60
    assert np.all(np.isfinite(res.angles)) and np.all(np.isfinite(res.torso))
    assert meta["fps"] == pytest.approx(30.0)
    # the pure pipeline on the same frames: the same numbers, no file written
    events = []
    empty = tmp_path / "cwd"
    empty.mkdir()
    monkeypatch.chdir(empty)
    pure = analyze_walk(frames, 30.0, progress=lambda *e: events.append(e))
    assert isinstance(pure, WalkCapture) and pure.span == res.span
    for name in ("angles", "recognition_angles", "pose", "detected", "body_height"):
        assert np.array_equal(getattr(pure, name), getattr(res.analysis, name)), name
    assert np.array_equal(pure.torso, res.torso)  # frames at the working size: same pixels
    assert pure.reported_events()[0] == res.anchor_frames and pure.model == meta["model"]
    assert [e[0] for e in events if e[1] == 0] == list(STAGES[1:8])
    assert all(e[1] <= e[2] == len(frames) for e in events)
    assert not any(empty.iterdir())


def test_cli_missing_file(tmp_path, capsys):
    code = main(["capture", str(tmp_path / "nowhere.mp4"), "--out", str(tmp_path / "out")])
    assert code != 0
    err = capsys.readouterr().err
    assert "not found" in err and "nowhere.mp4" in err
    assert not (tmp_path / "out" / "meta.json").exists()


def test_cli_corrupt_file(tmp_path, capsys):
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    code = main(["capture", str(bad), "--out", str(tmp_path / "out")])
    assert code != 0
    err = capsys.readouterr().err
    assert "bad.mp4" in err and ("corrupt" in err or "cannot open" in err)
    with pytest.raises(CaptureError):
        read_video(bad)


def _tiny_video(path, side, fourcc, n=20):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 30.0, (side, side))
    assert writer.isOpened()
    for i in range(n):
        writer.write(np.full((side, side, 3), 10 * i, np.uint8))
    writer.release()
    return path


@pytest.mark.parametrize(
    ("side", "name", "fourcc"), [(1, "one.avi", "MJPG"), (8, "eight.mp4", "mp4v")]
)
def test_cli_tiny_video_is_a_clear_error(tmp_path, capsys, side, name, fourcc):
    """Issue 15: a 1x1 or 8x8 video ends in one line, exit 1, no traceback, nothing written."""
    video = _tiny_video(tmp_path / name, side, fourcc)
    code = main(["capture", str(video), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"{side}x{side} pixels" in err and "too small" in err
    assert not (tmp_path / "out").exists()
    with pytest.raises(CaptureError, match="too small"):
        capture([np.zeros((side, side, 3), np.uint8)] * 20, tmp_path / "out2", progress=False)
    assert not (tmp_path / "out2").exists()


@pytest.mark.parametrize("target", ["overlay.mp4", "resynth.mp4", "meta.json", "textures/x.mp4"])
def test_cli_never_overwrites_its_input(tmp_path, capsys, target):
    """Issue 15: the input at an output's place (e.g. --out DIR with DIR/overlay.mp4 as the
    video) is refused before anything is written; the input is untouched."""
    video = tmp_path / "out" / target
    video.parent.mkdir(parents=True)
    video.write_bytes(_tiny_video(tmp_path / "src.mp4", 32, "mp4v").read_bytes())
    before = video.read_bytes()
    code = main(["capture", str(video), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1 and "overwritten" in err
    assert video.read_bytes() == before
    assert sorted(p.name for p in (tmp_path / "out").rglob("*")) == sorted(
        {video.name, *([] if video.parent == tmp_path / "out" else [video.parent.name])}
    )
    # the same through a symbolic link to the input, and through another spelling
    link = tmp_path / "link.mp4"
    link.symlink_to(video)
    other = tmp_path / "elsewhere"
    other.mkdir()
    (other / "overlay.mp4").symlink_to(video)
    runs = [
        [str(video), "--out", str(tmp_path / "x" / ".." / "out")],
        [str(link), "--out", str(tmp_path / "out")],
    ]
    if target == "overlay.mp4":
        runs.append([str(video), "--out", str(other)])
    for args in runs:
        assert main(["capture", *args, "--quiet"]) == 1
        assert "overwritten" in capsys.readouterr().err, args
    assert video.read_bytes() == before


def test_cli_bad_max_height(tmp_path, capsys):
    video = _tiny_video(tmp_path / "v.mp4", 32, "mp4v")
    assert main(["capture", str(video), "--out", str(tmp_path / "o"), "--max-height", "8"]) == 2
    assert "--max-height must be >= 16" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_cli_out_is_a_file(tmp_path, capsys):
    video = _tiny_video(tmp_path / "v.mp4", 32, "mp4v")
    (tmp_path / "out").write_text("keep me")
    assert main(["capture", str(video), "--out", str(tmp_path / "out"), "--quiet"]) == 1
    assert "not a directory" in capsys.readouterr().err
    assert (tmp_path / "out").read_text() == "keep me"


def test_development_scenes_use_no_held_out_walk_or_seed():
    from walker.evaluate import _family, development_scenes
    from walker.synth import GENERALITY_SCENES, HELD_OUT_SOURCES, held_out_scenes

    dev = development_scenes()
    assert _family("development") == dev and len(dev) == len(GENERALITY_SCENES)
    held = {s.seed for s in held_out_scenes().values()}
    seen = {s.seed for s in GENERALITY_SCENES.values()}
    for (name, spec), base in zip(dev.items(), GENERALITY_SCENES.values(), strict=True):
        assert name == spec.name and name.startswith(base.name + "_d")
        assert spec.seed not in held | seen
        assert spec.motion != base.motion
        assert spec.motion.split(":", 1)[1] not in HELD_OUT_SOURCES


def test_event_error_and_table():
    assert event_error([10, 46, 80], [11, 46, 80]) == 1
    assert event_error([10, 46], [10, 46, 80]) == 34  # a missed anchor counts
    assert event_error([], []) == 0
    score = SceneScore(
        "static_cam", (320, 240), 150, "cgm23", 35.5, 35.6, -0.3, 0.09, 0.1, -0.01,
        1.2, 1.1, 1, 40.0, 45.0, {},
    )  # fmt: skip
    table = format_table([score])
    row = "| static_cam | 320x240 | 150 | cgm23 | -0.30 | -0.010 | 1.20 | 1.10 | 1 | 40.0 | 45.0 |"
    assert row in table


def test_cli_warns_of_a_truncated_video_and_captures_what_it_could_read(tmp_path, capsys):
    """A file cut short (an interrupted copy) declares more frames than it has:
    the capture covers those it could read, says so on stderr, and meta.json
    records the count the file declared (``fingermouse track`` warns alike)."""
    spec = STANDARD_WALKER_SCENES["static_cam"]
    cap = cv2.VideoCapture(str(write_scene(spec, tmp_path / "scene")))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    avi = tmp_path / "walk.avi"
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(avi), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (w, h))
    for frame in frames:
        writer.write(frame)
    writer.release()
    data = avi.read_bytes()
    avi.write_bytes(data[: len(data) * 3 // 4])
    code = main(
        [
            "capture",
            str(avi),
            "--out",
            str(tmp_path / "out"),
            "--quiet",
            "--no-resynth",
            "--no-overlay",
        ]
    )
    err = capsys.readouterr().err
    meta = json.loads((tmp_path / "out" / "meta.json").read_text("utf-8"))
    assert code == 0
    assert meta["frames_declared"] == len(frames) and meta["frames"] < len(frames) - 1
    assert f"read {meta['frames']} of the {len(frames)} frames" in err and "truncated" in err
    # the whole file: no warning
    avi.write_bytes(data)
    assert (
        main(
            [
                "capture",
                str(avi),
                "--out",
                str(tmp_path / "whole"),
                "--quiet",
                "--no-resynth",
                "--no-overlay",
            ]
        )
        == 0
    )
    assert "truncated" not in capsys.readouterr().err


@pytest.mark.skipif(not REAL_CLIP.exists(), reason=f"real clip not available ({REAL_CLIP})")
def test_real_clip_first_frames(tmp_path):
    """The sports2d demo clip (first 80 frames; the walker enters at about frame 36)."""
    cap = cv2.VideoCapture(str(REAL_CLIP))
    ok, _ = cap.read()
    cap.release()
    if not ok:
        pytest.skip("this OpenCV build cannot decode the VP9 clip")
    res = capture(REAL_CLIP, tmp_path, max_frames=80, progress=False, resynth=False)
    meta = json.loads((tmp_path / "meta.json").read_text("utf-8"))
    assert meta["walking_test"] == "reference"  # less than one height of walking in view
    assert meta["frames"] == 80 and meta["width"] == 1768 and meta["height"] == 994
    assert meta["direction"] == -1  # right to left
    s0, s1 = meta["walker_span"]
    assert 25 <= s0 <= 45 and s1 == 79
    assert not any(meta["walker_detected"][:20])
    assert 20 <= meta["period_frames"] <= 50
    assert len(meta["angles_deg"]["knee_near"]) == 80
    # the torso is in original pixels: the walker is about 440 px tall there
    assert 300 < np.median(res.body_height[s0:]) < 600
    assert (tmp_path / "overlay.mp4").exists() and (tmp_path / "angles.png").exists()

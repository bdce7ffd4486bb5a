"""Static cameras (issue 17): the still-camera test and the capture on a plain room."""

from dataclasses import replace

import helpers
import numpy as np
import pytest

from walker.body import ANGLE_NAMES
from walker.capture import analyze_walk
from walker.gait import WalkingModel
from walker.stabilize import identity_stabilization, static_camera_test
from walker.synth import GENERALITY_SCENES, generate_truth, measured_cycle, render_frames

GAIT = helpers.SHARED_DATA / "gait" / "derived"


def _texture(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    import cv2

    noise = rng.normal(128, 80, (shape[0], shape[1] + 120)).astype(np.float32)
    return np.clip(cv2.GaussianBlur(noise, (0, 0), 1.5), 0, 255).astype(np.uint8)


def test_static_camera_test_still_and_panning():
    rng = np.random.default_rng(0)
    tex = _texture(rng, (120, 160))
    still, pan = [], []
    for k in range(30):
        f = tex[:, 40:200].copy()
        f[40:100, 10 + 4 * k : 25 + 4 * k] = 20  # a mover, ~5 % of the pixels
        still.append(f)
        pan.append(tex[:, 40 + 2 * k : 200 + 2 * k].copy())
    assert static_camera_test(still).static
    assert static_camera_test(still).changed < 0.1
    res = static_camera_test(pan)
    assert not res.static and res.changed > 0.3


def test_identity_stabilization():
    st = identity_stabilization(5, (40, 60))
    assert st.homographies.shape == (5, 3, 3)
    assert np.allclose(st.homographies, np.eye(3))
    assert st.canvas.shape == (40, 60) and all(i.ok for i in st.infos)


def test_capture_plain_room_static_camera():
    """A plain wall: the stabiliser used to follow the walker (period -7 %, RMSE 11.7 deg
    on room_static); with the still-camera test the capture works."""
    spec = replace(GENERALITY_SCENES["room_static"], motion="model", n_frames=120)
    truth = generate_truth(spec)
    frames = list(render_frames(spec, truth))
    cap = analyze_walk(frames, fps=spec.fps)
    assert cap.detection_info["static_test"]["static"]
    assert not cap.detection_info["camera_moves"]
    assert cap.detected.mean() > 0.9
    period = truth.scene["period_frames"]
    assert abs(cap.period_frames / period - 1) < 0.02
    want = truth.arrays["angles"]
    rmse = float(np.sqrt(np.mean((cap.angles - want) ** 2)))
    assert rmse < 4.0


@pytest.mark.skipif(not GAIT.exists(), reason="needs ../shared/data/gait (development data)")
def test_measured_cycle_shapes():
    wm = WalkingModel.load("cgm23")
    table = measured_cycle("ktk_walk", wm, GAIT)
    assert table.shape == (101, len(ANGLE_NAMES))
    knee = table[:, ANGLE_NAMES.index("knee_near")]
    assert 50 < knee.max() < 80 and knee.min() < 15


def _det(x: float, h: float = 60.0):
    from walker.detect import Detection

    return Detection(
        bbox=(int(x - 10), 50, 20, int(h)), mask=None, centroid=(x, 80.0), area=1, motion=1.0
    )


def test_passes_there_and_back():
    from walker.capture.steps import _passes

    rng = np.random.default_rng(3)
    t = np.arange(200)
    x = np.where(t < 90, 20 + 2.0 * t, 200 - 2.0 * (t - 90)) + rng.normal(0, 2, t.size)
    dets = [None] * 5 + [_det(v) for v in x[5:190]] + [None] * 10
    hs = np.repeat(np.eye(3)[None], 200, axis=0)
    got = _passes(dets, hs)
    assert [p[2] for p in got] == [1, -1]
    assert got[0][0] == 5 and got[-1][1] == 189
    assert abs(got[1][0] - 90) <= 3
    one = _passes([_det(v) for v in 20 + 1.5 * t], hs)
    assert one == [(0, 199, 1)]


@pytest.mark.skipif(not GAIT.exists(), reason="needs ../shared/data/gait (development data)")
@pytest.mark.slow
def test_capture_turn_two_passes():
    """room_turn: the walker enters, turns at frame 130 and leaves; each pass captured."""
    spec = GENERALITY_SCENES["room_turn"]
    truth = generate_truth(spec)
    cap = analyze_walk(list(render_frames(spec, truth)), fps=spec.fps)
    assert [p["direction"] for p in cap.passes] == [1, -1]
    assert abs(cap.passes[1]["start"] - 130) <= 5
    for p in cap.passes:
        assert abs(p["period_frames"] / truth.scene["period_frames"] - 1) < 0.02
    want = truth.arrays["angles"]
    s0, s1 = cap.passes[0]["start"], cap.passes[-1]["end"]
    rmse = float(np.sqrt(np.mean((cap.angles[s0:s1] - want[s0:s1]) ** 2)))
    assert rmse < 4.5


def test_capture_underexposed_room():
    """A video at 15 % of the exposure: with fixed grey-level thresholds no walker
    was found; brightened by one gain (steps.brighten_underexposed) it is captured."""
    spec = replace(GENERALITY_SCENES["room_static"], motion="model", n_frames=120)
    truth = generate_truth(spec)
    frames = [(f * 0.15).astype(np.uint8) for f in render_frames(spec, truth)]
    cap = analyze_walk(frames, fps=spec.fps)
    assert 4.0 < cap.detection_info["input_gain"] <= 6.0
    assert cap.detected.mean() > 0.9
    assert abs(cap.period_frames / truth.scene["period_frames"] - 1) < 0.02
    rmse = float(np.sqrt(np.mean((cap.angles - truth.arrays["angles"]) ** 2)))
    assert rmse < 4.0


def test_brighten_underexposed_leaves_a_normal_video_alone():
    from walker.capture.steps import MAX_INPUT_GAIN, brighten_underexposed

    rng = np.random.default_rng(0)
    normal = [rng.integers(0, 220, (30, 40, 3), dtype=np.uint8) for _ in range(5)]
    out, gain = brighten_underexposed(normal)
    assert gain == 1.0
    assert all(np.array_equal(a, b) for a, b in zip(out, normal, strict=True))
    dark = [f // 4 for f in normal]
    out, gain = brighten_underexposed(dark)
    assert 3.0 < gain < 3.5
    assert np.percentile(np.stack(out).max(axis=-1), 98) == pytest.approx(170, abs=4)
    black = [np.zeros((30, 40), np.uint8)]
    out, gain = brighten_underexposed(black)
    assert gain == MAX_INPUT_GAIN and not out[0].any()


def test_passes_split_where_she_is_out_of_view():
    """Out of view for more than PASS_GAP_FRAMES (she turned off screen): two passes,
    each over the frames that show her; a short stretch in view is dropped."""
    from walker.capture.steps import PASS_GAP_FRAMES, _passes

    t = np.arange(320)
    gap = PASS_GAP_FRAMES + 10
    dets: list = [None] * 320
    for k in range(10, 100):
        dets[k] = _det(20 + 2.0 * k)
    for k in range(100 + gap, 240):
        dets[k] = _det(200 - 2.0 * (k - 100 - gap))
    hs = np.repeat(np.eye(3)[None], t.size, axis=0)
    assert _passes(dets, hs) == [(10, 99, 1), (100 + gap, 239, -1)]
    for k in range(300, 305):  # a glimpse of her at the end: too short to be a pass
        dets[k] = _det(60.0 + k - 300)
    assert _passes(dets, hs) == [(10, 99, 1), (100 + gap, 239, -1)]
    dets[300:305] = [None] * 5
    for k in range(100, 100 + gap):  # she stays in view and turns: the zigzag splits
        dets[k] = _det(218.0 - 0.1 * (k - 100))
    got = _passes(dets, hs)
    assert [p[2] for p in got] == [1, -1] and got[0][0] == 10 and got[-1][1] == 239

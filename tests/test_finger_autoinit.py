"""Finding the pointing finger by itself (fingermouse.autoinit).

Synthetic scenes give exact truth (fingermouse.synth); the real clips in
../shared/data/footage/finger give a hand-placed pose (cam1) and MediaPipe
keypoints (ASL clip) and are skipped where that folder is absent.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import cv2
import numpy as np
import pytest

from fingermouse import autoinit, synth
from fingermouse.geometry import JOINT_NAMES
from fingermouse.tracker import FingerTracker

SCENES = tuple(synth.STANDARD_SCENES)
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "footage" / "finger"
needs_data = pytest.mark.skipif(
    not DATA.is_dir(), reason=f"real footage not available ({DATA} is absent)"
)


def _points(row: dict) -> np.ndarray:
    return np.array([row[n] for n in JOINT_NAMES], float)


@cache
def _first_visible(name: str) -> tuple[np.ndarray, dict]:
    """The first frame of a short version of a standard scene whose four points
    are all in view, and its truth row."""
    spec = synth.quick_scene(name, n_frames=5)
    truth = synth.generate_truth(spec)
    for frame, row in zip(synth.render_frames(spec, truth), truth, strict=True):
        if row["visible"]:
            return frame, row
    raise AssertionError(f"{name}: no visible frame")


@pytest.mark.parametrize("name", SCENES)
def test_finds_the_finger_on_the_first_frame_of_each_standard_scene(name):
    frame, row = _first_visible(name)
    det = autoinit.find_finger(frame)
    assert det is not None, f"{name}: no finger found"
    err = np.linalg.norm(det.points - _points(row), axis=1) / row["lengths"][0]
    # errors measured when this was written: PIP <= 0.04, tip <= 0.05 proximal lengths
    assert err[1] < 0.35 and err[3] < 0.35, f"{name}: PIP/tip errors {err[1]:.3f}/{err[3]:.3f}"
    assert err.max() < 0.15, f"{name}: errors {np.round(err, 3)} (proximal lengths)"
    assert det.flex_sign == row["flex_sign"]
    assert det.score >= autoinit.CONFIDENT_SCORE


def test_errors_are_small_on_average():
    errs = []
    for name in SCENES:
        frame, row = _first_visible(name)
        det = autoinit.find_finger(frame)
        errs.append(np.linalg.norm(det.points - _points(row), axis=1) / row["lengths"][0])
    assert np.mean(errs) < 0.06


@pytest.mark.parametrize("name", ["plain", "cluttered", "distractor", "lighting"])
def test_no_hand_no_finger(name):
    # the distractor scene keeps its second hand (strongly bent finger), a
    # skin-coloured blob and a moving skin-coloured object
    spec = synth.quick_scene(name, n_frames=2)
    frame = next(iter(synth.render_frames(spec, draw_hand=False)))
    assert autoinit.find_finger(frame) is None


@pytest.mark.parametrize("shape", ["ellipse", "capsule", "hand_without_finger"])
def test_a_skin_coloured_blob_is_not_a_finger(shape):
    rng = np.random.default_rng(3)
    img = np.full((480, 640, 3), (170, 120, 60), np.uint8)  # BGR: a blue-grey wall
    img = cv2.add(img, rng.integers(0, 6, img.shape, dtype=np.uint8))
    skin = (120, 150, 205)
    if shape == "ellipse":
        cv2.ellipse(img, (320, 240), (120, 70), 20, 0, 360, skin, -1)
    elif shape == "capsule":  # finger-shaped, but not attached to a hand
        cv2.line(img, (200, 240), (400, 200), skin, 30)
    else:  # a fist on an arm
        cv2.line(img, (-50, 300), (300, 260), skin, 90)
        cv2.circle(img, (320, 250), 70, skin, -1)
    img = cv2.GaussianBlur(img, (5, 5), 1.5)
    det = autoinit.find_finger(img)
    assert det is None or det.score < autoinit.CONFIDENT_SCORE


def _family_frame(family: str, seed: int, draw_hand: bool = True) -> tuple[np.ndarray, dict]:
    """The first frame of a randomised scene family's clip (tuning seed) and its truth row."""
    spec = synth.family_scene(family, seed)
    truth = synth.generate_truth(spec)
    frame = next(iter(synth.render_frames(spec, truth, draw_hand=draw_hand)))
    return frame, truth[0]


def test_finds_the_finger_over_a_skin_toned_background():
    # desk_0004: a light wood desk, 96% of the pixels inside the generic skin
    # box; the search again with the skin unlike the border's colour finds it
    frame, row = _family_frame("desk", 4)
    assert (autoinit.skin_mask(frame) > 0).mean() > 0.9
    det = autoinit.find_finger(frame)
    assert det is not None and det.score >= autoinit.CONFIDENT_SCORE
    err = np.linalg.norm(det.points - _points(row), axis=1) / row["lengths"][0]
    assert err[1] < 0.35 and err[3] < 0.35, f"PIP/tip errors {err[1]:.3f}/{err[3]:.3f}"


def test_unlike_background_keeps_what_differs_from_the_border():
    rng = np.random.default_rng(5)
    img = np.full((240, 320, 3), (120, 170, 210), np.uint8)  # BGR: a light wood
    img = cv2.add(img, rng.integers(0, 8, img.shape, dtype=np.uint8))
    cv2.rectangle(img, (100, 80), (220, 160), (40, 60, 110), -1)  # a dark brown patch
    cv2.rectangle(img, (0, 100), (20, 140), (40, 60, 110), -1)  # ... touching the border
    unlike = autoinit.unlike_background(cv2.cvtColor(img, cv2.COLOR_BGR2YCrCb)) > 0
    assert unlike[85:155, 105:215].all()
    assert unlike[105:135, 2:18].all()
    assert unlike[:60].mean() < 0.01 and unlike[200:].mean() < 0.01


@pytest.mark.parametrize("seed", [1, 3, 4])
def test_no_finger_on_a_skin_toned_desk_without_a_hand(seed):
    frame, _ = _family_frame("desk", seed, draw_hand=False)
    det = autoinit.find_finger(frame)
    assert det is None or det.score < autoinit.CONFIDENT_SCORE


def test_to_init_starts_the_tracker():
    spec = synth.quick_scene("plain", n_frames=6)
    truth = synth.generate_truth(spec)
    frames = list(synth.render_frames(spec, truth))
    det = autoinit.find_finger(frames[0])
    init = det.to_init()
    assert set(init) == {*JOINT_NAMES, "flex_sign"}
    assert json.loads(json.dumps(init)) == init
    tracker = FingerTracker()
    tracker.initialize(frames[0], init, init["flex_sign"])
    for frame in frames[1:]:
        state = tracker.update(frame)
    row = truth[-1]
    assert np.linalg.norm(state.points[1] - row["pip"]) < 0.15 * row["lengths"][0]


def test_search_box_restricts_the_search_and_keeps_frame_coordinates():
    frame, row = _first_visible("plain")
    full = autoinit.find_finger(frame)
    x0, y0 = (np.floor(full.points.min(axis=0)) - 60).astype(int)
    x1, y1 = (np.ceil(full.points.max(axis=0)) + 60).astype(int)
    boxed = autoinit.find_finger(frame, search_box=(x0, y0, x1, y1))
    assert boxed is not None
    assert np.abs(boxed.points - full.points).max() < 6.0
    h, w = frame.shape[:2]
    assert autoinit.find_finger(frame, search_box=(w - 150, h - 150, w, h)) is None
    assert autoinit.find_finger(frame, search_box=(0, 0, 10, 10)) is None


def test_min_length_rejects_small_fingers():
    frame, row = _first_visible("plain")
    total = float(np.sum(row["lengths"]))
    assert autoinit.find_finger(frame, min_length_px=0.5 * total) is not None
    assert autoinit.find_finger(frame, min_length_px=2.0 * total) is None


def test_find_finger_in_video_skips_frames_without_a_hand():
    spec = synth.quick_scene("plain", n_frames=3)
    truth = synth.generate_truth(spec)
    empty = list(synth.render_frames(spec, truth, draw_hand=False))
    hand = list(synth.render_frames(spec, truth))
    found = autoinit.find_finger_in_video(iter(empty + hand))
    assert found is not None
    index, det = found
    assert index == len(empty)
    assert np.linalg.norm(det.pip - truth[0]["pip"]) < 0.15 * truth[0]["lengths"][0]
    assert autoinit.find_finger_in_video(iter(empty), max_frames=2) is None


def test_refinds_the_finger_after_the_hand_comes_back():
    spec = synth.STANDARD_SCENES["leave_return"]
    truth = synth.generate_truth(spec)
    (gone, back), *_ = synth.scene_info(spec, truth)["invisible_frames"]
    frames = synth.render_frames(spec, truth)
    found_away = []
    after = []
    for i, frame in enumerate(frames):
        if i > back + 15:
            break
        if gone + 10 <= i <= back - 10 and i % 4 == 0:
            det = autoinit.find_finger(frame)
            found_away.append(det is not None and det.score >= autoinit.CONFIDENT_SCORE)
        elif i > back:
            after.append((i, frame))
    assert not any(found_away)
    found = autoinit.find_finger_in_video(f for _, f in after)
    assert found is not None
    index, det = found
    row = truth[after[index][0]]
    err = np.linalg.norm(det.points - _points(row), axis=1) / row["lengths"][0]
    assert err[1] < 0.35 and err[3] < 0.35
    assert det.flex_sign == row["flex_sign"]


def test_proportion_cue_is_a_wide_prior_on_length_over_width():
    """The ``proportion`` cue: 0 for a "finger" much shorter or longer than
    a finger's length over width (a bent finger read up to its PIP, a stripe
    along a hand), 1 over the wide range real and synthetic fingers are
    detected in (cam1: 3.2-5.3 where confident; synthetic 5.8-7.5)."""
    from fingermouse import autoinit_measure
    from fingermouse.autoinit_measure import _proportion

    assert _proportion(2.0) == 0.0 and _proportion(20.0) == 0.0
    assert all(_proportion(r) == 1.0 for r in (3.6, 5.0, 7.5, 10.5))
    assert 0.0 < _proportion(3.0) < 1.0 and 0.0 < _proportion(12.5) < 1.0
    frame, _ = _first_visible("plain")
    det = autoinit.find_finger(frame)
    assert det is not None and "proportion" not in det.cues  # off by default
    # on, it only ever lowers a score (it multiplies, autoinit.PENALTIES)
    cues = dict(det.cues)
    assert autoinit._combine(cues | {"proportion": 1.0}) == pytest.approx(det.score)
    assert autoinit._combine(cues | {"proportion": 0.5}) == pytest.approx(0.5 * det.score)
    monkey = pytest.MonkeyPatch()
    try:
        monkey.setattr(autoinit_measure, "PROPORTION", autoinit_measure.PROPORTION_TRIED)
        on = autoinit.find_finger(frame)
    finally:
        monkey.undo()
    assert on is not None and on.cues["proportion"] == 1.0
    assert on.score == pytest.approx(det.score)


def test_rejects_bad_frames():
    with pytest.raises(ValueError):
        autoinit.find_finger(np.zeros((48, 64), np.uint8))
    with pytest.raises(ValueError):
        autoinit.find_finger(np.zeros((48, 64, 3), np.float32))
    assert autoinit.find_finger(np.zeros((20, 20, 3), np.uint8)) is None
    assert autoinit.find_finger(np.zeros((480, 640, 3), np.uint8)) is None


# ---------------------------------------------------------------------------
# real footage
# ---------------------------------------------------------------------------


def _read(path: Path, wanted: set[int]) -> dict[int, np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    out: dict[int, np.ndarray] = {}
    try:
        i = 0
        while len(out) < len(wanted):
            ok, frame = cap.read()
            if not ok:
                break
            if i in wanted:
                out[i] = frame
            i += 1
    finally:
        cap.release()
    return out


@needs_data
def test_real_desk_clip_cam1():
    # frame 20: the finger over the desk points down-right; hand-placed pose
    # (tools/real_footage.py): mcp (415, 332), pip (445.4, 354.9), tip (480, 381)
    frame = _read(DATA / "handpose3d_stereo" / "cam1_test.mp4", {20})[20]
    det = autoinit.find_finger(frame)
    assert det is not None
    proximal = np.hypot(445.4 - 415.0, 354.9 - 332.0)
    assert np.linalg.norm(det.tip - (480.0, 381.0)) < 0.35 * proximal
    assert np.linalg.norm(det.pip - (445.4, 354.9)) < 0.35 * proximal
    assert det.flex_sign == 1
    assert det.score >= autoinit.CONFIDENT_SCORE


@needs_data
def test_real_asl_clip_index_straight_up():
    # frames 136-161: the index straight up, the other fingers curled; the
    # truth is MediaPipe's keypoints 5-8 (asl_hand.full.json)
    asl = DATA / "tfjs_asl_hand"
    keys = json.loads((asl / "asl_hand.full.json").read_text())
    wanted = set(range(136, 162, 3))
    frames = _read(asl / "asl_hand.25fps.mp4", wanted)
    found = confident = 0
    for i, frame in sorted(frames.items()):
        det = autoinit.find_finger(frame)
        found += det is not None
        if det is None or det.score < autoinit.CONFIDENT_SCORE:
            continue
        confident += 1
        k = np.asarray(keys[i], float)[5:9, :2]
        proximal = np.linalg.norm(k[1] - k[0])
        err = np.linalg.norm(det.points - k, axis=1) / proximal
        assert err[1] < 0.35 and err[3] < 0.35, f"frame {i}: errors {np.round(err, 2)}"
    # a front view (the detector is made for side views): the thumb and the
    # curled fingers touch the index, so some frames score below "confident"
    assert found >= 0.8 * len(frames)
    assert confident >= 0.4 * len(frames)

"""The motion cue of the model-based finder (fingermouse.motion_cue) and its use
in fingermouse.autoinit: a hand the background's colour found because it moves."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from fingermouse import autoinit, synth
from fingermouse.geometry import JOINT_NAMES
from fingermouse.hand_detector import StableFinder
from fingermouse.motion_cue import MotionCue, work_factor


def _textured(h: int = 240, w: int = 320, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = rng.integers(60, 200, size=(h // 8, w // 8, 3)).astype(np.uint8)
    return np.kron(base, np.ones((8, 8, 1), np.uint8))


def test_no_mask_until_enough_frames_then_the_moving_square():
    bg = _textured()
    cue = MotionCue(side=320, history=7, min_frames=4)
    out = None
    for k in range(6):
        frame = bg.copy()
        x = 40 + 25 * k
        frame[100:140, x : x + 40] = (30, 30, 30)
        out = cue(frame)
        if k < 3:
            assert out is None
    assert out is not None and out.shape == (240, 320)
    x = 40 + 25 * 5
    assert out[110:130, x + 5 : x + 35].mean() > 250  # the square where it is now
    assert out[:80].mean() < 5 and out[170:].mean() < 5  # the still background


def test_a_still_frame_gives_nothing_and_a_light_change_resets():
    bg = _textured()
    cue = MotionCue(side=320, history=5, min_frames=3)
    for _ in range(4):
        assert cue(bg) is None  # nothing moved
    assert len(cue) == 4
    assert cue((bg // 3).astype(np.uint8)) is None  # the whole frame changed
    assert len(cue) == 1
    cue(np.zeros((120, 160, 3), np.uint8))  # another size: start again
    assert len(cue) == 1


def test_work_factor_matches_the_coarse_search():
    assert work_factor((480, 640, 3), autoinit.WORK_SIDE) == 2
    assert work_factor((40, 20, 3), 288) == 1
    with pytest.raises(ValueError):
        MotionCue(history=2)


@cache
def _desk_0003(n: int = 14) -> tuple[list[np.ndarray], list[dict]]:
    # tuning clip desk_0003: an olive hand on wood of its own colour (the
    # finger's mean YCrCb (128, 148, 105), the border's (129, 147, 104))
    # (the whole clip's motion; only its first frames rendered)
    spec = synth.family_scene("desk", 3)
    truth = synth.generate_truth(spec)
    frames = []
    for frame in synth.render_frames(spec, truth):
        frames.append(frame)
        if len(frames) == n:
            break
    return frames, truth[:n]


def _errors(det, row) -> np.ndarray:
    p = np.array([row[n] for n in JOINT_NAMES], float)
    return np.linalg.norm(det.points - p, axis=1) / row["lengths"][0]


def test_a_hand_the_colour_of_the_wood_is_found_once_it_moves():
    frames, truth = _desk_0003()
    frames = frames[:10]
    # by colour alone nothing confident (the whole frame is skin-coloured)
    det = autoinit.find_finger(frames[8])
    assert det is None or det.score < autoinit.CONFIDENT_SCORE
    finder = autoinit.ModelFinder()
    found = [(i, finder(f)) for i, f in enumerate(frames)]
    hits = [(i, d) for i, d in found if d is not None]
    # measured when written: confident and right on frames 6, 8 and 9 (PIP
    # <= 0.16, tip <= 0.05 proximal lengths); nothing before the third frame
    # (no history yet)
    assert all(i >= 2 for i, _ in hits)
    good = [i for i, d in hits if np.all(_errors(d, truth[i])[[1, 3]] < 0.35)]
    assert len(good) >= 2, [(i, np.round(_errors(d, truth[i]), 2)) for i, d in hits]


def test_stable_finder_forgets_the_motion_frames_when_a_track_starts():
    frames, _ = _desk_0003()
    fallback = autoinit.ModelFinder()
    finder = StableFinder(fallback=fallback)
    finder.learned = False  # the model-based search alone (no networks)
    started = None
    for i, f in enumerate(frames):
        if finder(f) is not None:
            started = i
            break
    assert started is not None, "no start in 14 frames"
    assert len(fallback.motion) == 0  # the start's frames are forgotten
    assert fallback.started  # and the colour search unlike the background is left out


def test_edge_support_tells_the_hand_where_it_is_from_where_it_was():
    bg = _textured(seed=1)
    cue = MotionCue(side=320, history=7, min_frames=3)
    out = None
    for k in range(7):
        frame = bg.copy()
        x = 100 if k < 6 else 200  # still at x=100 for six frames, then at 200
        frame[60:180, x : x + 16] = (235, 235, 235)
        out = cue(frame)
    assert out is not None
    # both the bar and its "ghost" (the median still holds it at 100) moved
    assert out[100:140, 204:212].mean() > 250 and out[100:140, 104:112].mean() > 250

    def finger(x: float) -> np.ndarray:  # mcp, pip, dip, tip down the bar's middle
        return np.array([[x + 8, 175], [x + 8, 130], [x + 8, 95], [x + 8, 62]], float)

    assert cue.edge_support(finger(200), 16.0) > 0.7  # (0.80 when written)
    assert cue.edge_support(finger(100), 16.0) < 0.3


def test_model_finder_wants_more_of_a_finger_found_by_its_motion_before_a_start(monkeypatch):
    """Before a track has started, a detection of the search on the skin
    that moved (an ``outline`` cue) is returned only from
    ``motion_start_score`` on (what moves at start-up is often a press);
    a colour detection, and any after a start, from ``min_score`` on."""
    pts = np.array([[0.0, 0], [20, 0], [32, 0], [42, 0]])
    answers = iter(
        [autoinit.Detection(pts, 1, 0.7, 8.0, {"outline": 1.0}),
         autoinit.Detection(pts, 1, 0.7, 8.0, {"hand": 1.0}),
         autoinit.Detection(pts, 1, 0.8, 8.0, {"outline": 1.0}),
         autoinit.Detection(pts, 1, 0.7, 8.0, {"outline": 1.0})]
    )  # fmt: skip
    monkeypatch.setattr(autoinit, "find_finger", lambda frame, **kw: next(answers))
    finder = autoinit.ModelFinder(motion=False)
    assert finder.motion_start_score == autoinit.MOTION_START_SCORE == 0.75
    frame = np.zeros((8, 8, 3), np.uint8)
    assert finder(frame) is None  # found by its motion, 0.7 < 0.75
    assert finder(frame).score == 0.7  # by colour
    assert finder(frame).score == 0.8  # by motion, above the bar
    finder.reset()
    assert finder(frame).score == 0.7  # after a start: min_score

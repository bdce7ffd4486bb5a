"""fingermouse.finder_watch: the finder's "nothing" with what moved (a track on
nothing), and a start that moved placed on the previous call's frame."""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
import pytest

from fingermouse import finder_watch as fw
from fingermouse import hand_detector as hd

PTS = np.array([[40.0, 60], [70, 60], [88, 60], [103, 60]])  # proximal length 30


@dataclass(frozen=True)
class _Found:
    points: np.ndarray
    score: float = 0.9
    flex_sign: int = 1


def _textured(shift: int = 0, size=(120, 160)) -> np.ndarray:
    rng = np.random.default_rng(3)
    img = rng.integers(0, 255, (size[0], size[1] + 40), dtype=np.uint8)
    img = cv2.GaussianBlur(img, (0, 0), 1.5)
    img = np.ascontiguousarray(img[:, 20 - shift : 20 - shift + size[1]])
    return np.dstack([img] * 3)


def test_no_hand_is_falsy_and_tells_where_something_moved():
    moved = np.zeros((12, 16), np.uint8)
    moved[0:3, 12:16] = 1  # top right moved, at 1/10 of the frame
    nothing = fw.NoHand(moved, 10)
    assert not nothing and nothing.score == 0.0
    assert nothing.still_at(PTS, 30.0)  # the finger's box (about x 17-125, y 37-83)
    assert nothing.moved_at(np.array([[130.0, 5], [150, 10]]), 5.0) > 0.5
    assert not nothing.still_at(np.array([[130.0, 5], [150, 10]]), 10.0)


def test_stillness_gives_what_moved_since_the_previous_frame():
    still = fw.Stillness(side=160)
    a = np.full((120, 160, 3), 100, np.uint8)
    assert still(a) is None  # no previous frame
    assert still(a.copy()).moved.sum() == 0
    b = a.copy()
    b[10:40, 100:140] = 200  # a bright patch appears top right
    nothing = still(b)
    assert nothing.factor == 1
    assert nothing.moved_at(np.array([[110.0, 20], [130, 30]]), 0.0) > 0.9
    assert nothing.still_at(np.array([[20.0, 90], [60, 100]]), 5.0)
    assert still(np.zeros((60, 80, 3), np.uint8)) is None  # another size: start again


def test_watching_finder_answers_nothing_after_a_start_only():
    seq = iter([_Found(PTS), _Found(PTS), None, None])
    finder = fw.WatchingFinder(fallback=lambda frame: next(seq), no_hand=True, start_speed=0)
    finder.learned = False
    frame = np.full((120, 160, 3), 90, np.uint8)
    assert finder(frame) is None  # before a start: None, as StableFinder
    assert finder(frame) is not None and finder.started
    out = finder(frame)
    assert out is not None and not out and isinstance(out, fw.NoHand)
    assert out.still_at(PTS, 30.0)
    seq = iter([_Found(PTS), _Found(PTS), None])
    off = fw.WatchingFinder(fallback=lambda frame: next(seq), no_hand=False, start_speed=0)
    off.learned = False
    off(frame), off(frame)
    assert off(frame) is None


@pytest.mark.parametrize("shift", [0, 6])
def test_a_start_that_moved_is_placed_on_the_previous_frame(shift):
    """Two fallback detections found by their motion (same shape, moved):
    StableFinder starts on the confirming frame; the watching finder places
    the start on the previous call's frame, moved back by the image motion,
    so the tracker learns there and tracks the confirming frame. A still
    start is StableFinder's (the earlier detection as it is)."""
    frames = [_textured(0), _textured(shift)]
    cues = {"outline": 1.0}  # found by its motion: may move between the two
    found = [
        hd.HandDetection(PTS, 1, 0.9, cues=cues),
        hd.HandDetection(PTS + [shift, 0], 1, 0.9, cues=cues),
    ]
    seq = iter(found)
    finder = fw.WatchingFinder(fallback=lambda frame: next(seq), no_hand=False, start_speed=0.1)
    finder.learned = False
    assert finder(frames[0]) is None
    start = finder(frames[1])
    assert start is found[1]
    before, earlier = finder.take_start(start.points)
    assert np.array_equal(before, frames[0])
    assert np.allclose(earlier.points, PTS, atol=0.5)
    assert finder.take_start(start.points) is None  # given once


def _turned(points: np.ndarray, deg: float, move=(0.0, 0.0)) -> np.ndarray:
    c = points.mean(0)
    a = np.radians(deg)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return (points - c) @ rot.T + c + np.asarray(move)


@pytest.mark.parametrize(("deg", "agrees"), [(10, True), (-15, True), (30, False)])
def test_detections_of_a_finger_that_turned_agree_at_start_up(deg, agrees):
    """Two consecutive colour detections of the same finger turned by ``deg``
    (its ends 0.2-0.5 L apart once centred): StableFinder's centred shapes
    disagree, the watching finder compares them turned, up to TURN_DEG."""
    seq = iter([_Found(PTS), _Found(_turned(PTS, deg, (2.0, 1.0)))])
    finder = fw.WatchingFinder(fallback=lambda frame: next(seq), no_hand=False, start_speed=0)
    finder.learned = False
    frame = np.full((120, 160, 3), 90, np.uint8)
    assert not hd.StableFinder()._agree(_turned(PTS, deg), PTS)
    assert finder(frame) is None
    assert (finder(frame) is not None) == agrees
    off = fw.WatchingFinder(no_hand=False, start_speed=0, turn_deg=0)
    assert not off._agree(_turned(PTS, deg), PTS)


def test_fallback_detections_two_calls_apart_agree_at_start_up():
    """The same finger found on calls 1 and 3 (the second hand on call 2):
    a start on call 3 with fallback_gap=4; with 1 (FALLBACK_GAP, off) none."""
    other = _Found(PTS + [0.0, 40.0])
    for gap, started in ((4, True), (1, False)):
        seq = iter([_Found(PTS), other, _Found(PTS + [1.0, 0.0])])
        finder = fw.WatchingFinder(
            fallback=lambda frame, seq=seq: next(seq), no_hand=False, start_speed=0,
            fallback_gap=gap,
        )  # fmt: skip
        finder.learned = False
        frame = np.full((120, 160, 3), 90, np.uint8)
        assert finder(frame) is None and finder(frame) is None
        assert (finder(frame) is not None) == started


def test_a_track_on_nothing_is_lost_at_the_doubt_check():
    """The tracker's doubt check gets a NoHand: nothing moved at the track,
    so the finger counts as lost (and the finder is asked on the next
    frame); where the track's box moved it is left as it is."""
    from fingermouse.synth import quick_scene, render_frames
    from fingermouse.synth.truth import generate_truth
    from fingermouse.tracker import FingerTracker, TrackerParams

    spec = quick_scene("plain", n_frames=4)
    truth = generate_truth(spec)
    frames = list(render_frames(spec, truth))
    for moved, lost in ((0, True), (1, False)):
        asked = []

        def detector(frame, moved=moved, asked=asked):
            asked.append(1)
            return fw.NoHand(np.full((10, 10), moved, np.uint8), 64)

        params = TrackerParams(seed=0)
        rec = replace(params.recovery, doubt_confidence=1.01, doubt_frames=1, doubt_every=1)
        tracker = FingerTracker(replace(params, recovery=rec), detector=detector)
        pose = {k: truth[0][k] for k in ("mcp", "pip", "dip", "tip")}
        tracker.initialize(frames[0], pose, truth[0].get("flex_sign"))
        state = tracker.update(frames[1], truth[1]["t"])
        assert len(asked) == 1 and tracker.lost is lost
        assert state.key == "up" or not lost
        tracker.update(frames[2], truth[2]["t"])
        assert len(asked) == 2  # lost: asked again; not lost: the next doubt check


def test_the_palm_veto_keeps_a_track_where_the_palm_model_sees_a_hand(monkeypatch):
    """With PALM_VETO a NoHand carries whether the palm model found a palm
    (still_at is then False); no palm on a still frame is kept, a palm is not."""
    monkeypatch.setattr(fw, "PALM_VETO", True)
    answers = iter([[1], [], [1]])
    asked = []

    def palms(frame):
        asked.append(1)
        return next(answers)

    monkeypatch.setattr(hd, "detect_palms", palms)
    seq = iter([_Found(PTS), _Found(PTS)] + [None] * 4)
    finder = fw.WatchingFinder(fallback=lambda frame: next(seq), no_hand=True, start_speed=0)
    finder.learned = True
    monkeypatch.setattr(finder, "_ask_learned", lambda frame: None)  # (not asked on these calls)
    frame = np.full((120, 160, 3), 90, np.uint8)
    finder(frame), finder(frame)
    assert finder.started
    out = finder(frame)
    assert out.palm and not out.still_at(PTS, 30.0)  # a palm: the track is kept
    out = finder(frame)
    assert not out.palm and out.still_at(PTS, 30.0) and len(asked) == 2
    out = finder(frame)  # no palm last time and the frame still: not asked again
    assert not out.palm and len(asked) == 2
    moved = frame.copy()
    moved[:30] = 200
    out = finder(moved)  # the frame moved: asked again
    assert out.palm and len(asked) == 3


@pytest.mark.parametrize(("palms", "still"), [([], True), (["a palm"], False)])
def test_a_still_track_with_the_key_down_is_on_nothing_without_a_palm(monkeypatch, palms, still):
    """A still track with the key down (a press held still, or a track left on
    the background after the hand went with its key down): on nothing only
    where the palm model finds no palm in the frame (KEY_DOWN_PALM); off, or
    without the frame, never; with the key up the palm model is not asked."""
    asked = []

    def detect(frame):
        asked.append(frame.shape)
        return palms

    monkeypatch.setattr(hd, "detect_palms", detect)
    monkeypatch.setattr(hd, "available", lambda: True)
    moved = np.zeros((12, 16), np.uint8)
    nothing = fw.NoHand(moved, 10, frame=np.zeros((12, 16, 3), np.uint8))

    class _Tracker:
        _reported_key = "down"

    assert nothing.still_at(PTS, 30.0, _Tracker()) is still and asked == [(12, 16, 3)]
    assert not fw.NoHand(moved, 10).still_at(PTS, 30.0, _Tracker())  # no frame
    monkeypatch.setattr(fw, "KEY_DOWN_PALM", False)
    assert not nothing.still_at(PTS, 30.0, _Tracker())
    _Tracker._reported_key = "up"
    assert nothing.still_at(PTS, 30.0, _Tracker()) and len(asked) == 1


@pytest.mark.parametrize(
    ("at_track", "in_frame", "palms", "gone"),
    [
        (False, False, [], True),  # camera_0018's check at 79: the hand left before 64
        (False, False, ["a palm"], False),  # a hand held still shows its palm
        (True, False, [], False),  # something moved at the track since the previous call
        (False, True, [], False),  # or elsewhere in the frame (the previous call a frame back)
    ],
)
def test_a_track_still_since_the_last_call_with_no_palm_is_on_nothing(
    monkeypatch, at_track, in_frame, palms, gone
):
    """LEFT_NO_PALM: what moved over the last two calls was the hand leaving;
    since the previous call alone nothing moved at the track or in the frame,
    and the palm model finds no palm: the track is on nothing."""
    asked = []

    def detect(frame):
        asked.append(1)
        return palms

    monkeypatch.setattr(hd, "detect_palms", detect)
    monkeypatch.setattr(hd, "available", lambda: True)
    moved = np.ones((12, 16), np.uint8)  # over the two calls: all of it (the hand leaving)
    last = np.zeros((12, 16), np.uint8)  # since the previous call
    if at_track:
        last[4:8, 2:12] = 1
    if in_frame:
        last[0, 15] = 1  # 0.5% of the frame, away from the track
    frame = np.zeros((12, 16, 3), np.uint8)
    nothing = fw.NoHand(moved, 10, frame=frame, moved_last=last)
    assert nothing.still_at(PTS, 30.0) is gone
    assert len(asked) == (0 if at_track or in_frame else 1)
    monkeypatch.setattr(fw, "LEFT_NO_PALM", False)
    assert not nothing.still_at(PTS, 30.0)
    assert not fw.NoHand(moved, 10, frame=frame).still_at(PTS, 30.0)  # not known: moved
    monkeypatch.setattr(fw, "LEFT_NO_PALM", True)

    class _Pressed:
        _reported_key = "down"  # a press held still since the call that saw it go down

    assert not nothing.still_at(PTS, 30.0, _Pressed())


class _Model:
    """A ModelFinder stand-in: ``found`` is its best detection whatever the
    score; found by motion it is returned from 0.75 only (MOTION_START_SCORE)."""

    def __init__(self, found):
        self._found = iter(found)
        self.found = None

    def __call__(self, frame):
        self.found = next(self._found)
        return self.found if self.found.score >= 0.75 else None


def _palm(side: float, at=(40.0, 75.0)) -> hd.Palm:
    kps = np.asarray(at, float) + np.zeros((7, 2))
    return hd.Palm(0.9, np.array([at[0] - side / 2, at[1] - side / 2, side, side]), kps)


@pytest.mark.parametrize(
    ("score", "palms", "width", "starts"),
    [
        (0.9, [], 10.0, True),  # no palm seen: as before
        (0.9, [_palm(100.0)], 10.0, False),  # 0.63 boxes long (PALM_SCALE 0.65): a short read
        (0.9, [_palm(70.0)], 10.0, True),  # 0.9 boxes long: kept
        (0.65, [_palm(70.0)], 10.0, False),  # but not at the finder's bar (PALM_BAR_SCALE 1.2)
        (0.9, [_palm(100.0, at=(400.0, 75.0))], 10.0, True),  # none near (PALM_AWAY off)
        (0.65, [], 10.0, False),  # under the motion search's start bar, no palm
        (0.65, [_palm(45.0)], 10.0, True),  # 1.4 palm boxes long: the finder's bar 0.6
        (0.65, [_palm(45.0)], 5.0, False),  # but 12.6 widths long (PALM_BAR_SLENDER 9)
    ],
)
def test_motion_answers_before_a_start_are_measured_against_the_palm(
    monkeypatch, score, palms, width, starts
):
    """Two agreeing detections found by their motion (63 px from mcp to tip)
    with the palm model's palms on the same frames."""
    det = hd.HandDetection(PTS, 1, score, width, cues={"outline": 1.0})
    finder = fw.WatchingFinder(fallback=_Model([det, det]), no_hand=False, start_speed=0)

    def learned(frame):
        finder._palms = (finder._calls, palms)

    monkeypatch.setattr(finder, "_ask_learned", learned)
    frame = np.full((120, 160, 3), 90, np.uint8)
    assert finder(frame) is None
    assert (finder(frame) is not None) == starts
    monkeypatch.setattr(fw, "PALM_SCALE", 0.0)  # off: the model's own answers
    off = fw.WatchingFinder(fallback=_Model([det, det]), no_hand=False, start_speed=0)
    monkeypatch.setattr(off, "_ask_learned", lambda frame: None)
    off(frame)
    assert (off(frame) is not None) == (score >= 0.75)

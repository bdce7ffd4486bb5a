"""Starts from a detection: no press from a pose no finger takes, the start
checked on fixed frames after it, and the finder's learned detector asked
first there (issue 14, session 12)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fingermouse import hand_detector as hd
from fingermouse.geometry import JOINT_NAMES
from fingermouse.tracker import FingerState, FingerTracker, TrackerParams

BASE = np.array([[0.0, 0], [20, 0], [32, 0], [42, 0]])


def _armed(params: TrackerParams) -> FingerTracker:
    tracker = FingerTracker(params)
    tracker._key_armed = True
    return tracker


@pytest.mark.parametrize(
    ("theta1", "theta2", "key"),
    [
        (10.0, 40.0, "down"),  # a press: flexion at both joints
        (45.0, -8.0, "down"),  # a little hyperextension at PIP, the DIP bent
        (-40.0, 55.0, "down"),  # desk_0001: a fast press, the distal part left behind
        (16.0, -33.0, "up"),  # desk_0008 with the hand gone: PIP -33 deg
        (-4.0, -114.7, "up"),  # camera_0004's wrong start
        (-40.0, 11.7, "up"),  # camera_0018's wrong start, confidence 0.83
    ],
)
def test_a_key_down_read_from_a_backward_bend_is_no_press(theta1, theta2, key):
    tracker = _armed(TrackerParams())
    state = FingerState(5, 0.2, BASE.copy(), theta1, theta2, "down", 0.83)
    assert tracker._gate_key(state).key == key


def test_the_flexion_only_key_can_be_turned_off():
    params = TrackerParams()
    params = replace(params, recovery=replace(params.recovery, key_flexion_only=False))
    state = FingerState(5, 0.2, BASE.copy(), -4.0, -114.7, "down", 0.83)
    assert _armed(params)._gate_key(state).key == "down"


def test_a_press_bent_backwards_ends_and_begins_again_only_when_bent_forwards():
    """The check is on every frame: a press whose pose goes backwards (a track
    left on the background as the hand leaves) is released at once."""
    tracker = _armed(TrackerParams())
    keys = []
    for t1, t2 in [(5.0, 2.0), (20.0, 40.0), (10.0, -35.0), (15.0, -60.0), (20.0, 40.0)]:
        raw = "down" if np.cos(np.radians(t1)) * np.cos(np.radians(t2)) <= 0.9 else "up"
        keys.append(tracker._gate_key(FingerState(0, 0.0, BASE, t1, t2, raw, 0.9)).key)
    assert keys == ["up", "down", "up", "up", "down"]


class _Counting:
    """A detector that counts its calls and finds nothing."""

    def __init__(self) -> None:
        self.calls: list[int] = []
        self.frame = 0

    def __call__(self, frame: np.ndarray) -> None:
        self.calls.append(self.frame)
        return None


def _track_plain(params: TrackerParams, key_armed: bool) -> list[int]:
    from fingermouse import synth

    spec = synth.quick_scene("plain", n_frames=12)
    truth = synth.generate_truth(spec)
    detector = _Counting()
    tracker = FingerTracker(params, detector=detector)
    for i, frame in enumerate(synth.render_frames(spec, truth)):
        detector.frame = i
        if i == 0:
            pose = {k: truth[0][k] for k in JOINT_NAMES}
            tracker.initialize(frame, pose, truth[0]["flex_sign"], key_armed=key_armed)
        else:
            state = tracker.update(frame, truth[i]["t"])
            assert state.confidence > 0.8  # (no doubt check would be due)
    return detector.calls


def test_a_start_from_a_detection_is_checked_on_fixed_frames_after_it():
    params = TrackerParams()
    assert params.recovery.start_checks == (15, 30, 45, 60, 90, 120)  # the default
    params = replace(params, recovery=replace(params.recovery, start_checks=()))
    assert _track_plain(params, key_armed=False) == []
    params = replace(params, recovery=replace(params.recovery, start_checks=(6,)))
    assert _track_plain(params, key_armed=False) == [6]
    # a given start (INIT.json, the truth) is not checked
    assert _track_plain(params, key_armed=True) == []
    two = replace(params, recovery=replace(params.recovery, start_checks=(3, 9)))
    assert _track_plain(two, key_armed=False) == [3, 9]


def test_after_a_fallback_start_the_learned_detector_is_asked_first_with_the_wider_crop(
    monkeypatch,
):
    """Before a start, while the learned detector finds a palm, it is asked on
    every call (not one in ``learned_every``); after a start from the fallback
    while it sees a palm, on the next ``probation`` calls it is asked first and
    with the wider crop, and a confident answer of it is returned."""
    asked = []
    answers = iter([None] * 3 + [hd.HandDetection(BASE + [30, 0], 1, 0.9)] * 2)

    def learned(frame, **kw):
        asked.append(kw["wide"])
        kw["palms"].append("a palm")
        return next(answers)

    monkeypatch.setattr(hd, "find_finger", learned)

    class _Fallback:
        def __call__(self, frame):
            class F:
                points, score, flex_sign, cues = BASE.copy(), 0.9, 1, {}

            return F()

    finder = hd.StableFinder(fallback=_Fallback(), learned_every=4, probation=2)
    finder.learned = True
    frame = np.zeros((8, 8, 3), np.uint8)
    assert finder(frame) is None  # learned: a palm, no finger; the fallback: first
    found = finder(frame)  # learned asked again (a palm); the fallback agrees: started
    assert found is not None and finder.started and not isinstance(found, hd.HandDetection)
    assert finder(frame) is not None  # probation 1: learned first (None), the fallback
    later = finder(frame)  # probation 2: learned first, confident
    assert isinstance(later, hd.HandDetection) and np.allclose(later.points, BASE + [30, 0])
    assert asked == [True, True, True, True]
    finder(frame)  # off probation, the learned detector hot: asked without the wider crop
    assert len(asked) == 5 and asked[-1] is False


def test_without_a_palm_the_learned_detector_keeps_its_rate_before_a_start(monkeypatch):
    asked = []

    def learned(frame, **kw):
        asked.append(1)
        return None

    monkeypatch.setattr(hd, "find_finger", learned)
    finder = hd.StableFinder(fallback=lambda frame: None, learned_every=4)
    finder.learned = True
    frame = np.zeros((8, 8, 3), np.uint8)
    for _ in range(8):
        finder(frame)
    assert len(asked) == 2


def test_a_press_begins_only_on_a_confident_frame_and_carries_on_below_it():
    """``press_confidence`` (0.5): desk_0017's track on the empty desk, after
    the hand had gone, pressed at confidence 0.39."""
    tracker = _armed(TrackerParams())
    assert tracker.params.recovery.press_confidence == 0.5
    keys = []
    for key, conf in [("up", 0.9), ("down", 0.39), ("down", 0.49), ("down", 0.7), ("down", 0.4)]:
        keys.append(tracker._gate_key(FingerState(0, 0.0, BASE, 30.0, 20.0, key, conf)).key)
    assert keys == ["up", "up", "up", "down", "down"]


def test_a_learned_answer_asked_only_for_its_palm_does_not_hold_up_the_fallback(monkeypatch):
    """Before a start, a confident learned answer on a call it was asked on
    only because it saw a palm waits for a second one, as any; the fallback
    is asked on that call too, and its agreeing start is returned (the
    standard scene distractor: else a learned start at 0.66 a frame later,
    tracked 0.997 -> 0.913)."""
    answers = iter([None, hd.HandDetection(BASE + [30, 0], 1, 0.66)])
    asked = []

    def learned(frame, **kw):
        kw["palms"].append("a palm")
        return next(answers)

    monkeypatch.setattr(hd, "find_finger", learned)

    def fallback(frame):
        asked.append(1)

        class F:
            points, score, flex_sign, cues = BASE.copy(), 0.95, 1, {}

        return F()

    finder = hd.StableFinder(fallback=fallback, learned_every=4)
    finder.learned = True
    frame = np.zeros((8, 8, 3), np.uint8)
    assert finder(frame) is None  # the learned: a palm only; the fallback: first
    found = finder(frame)  # the learned: confident (remembered); the fallback agrees
    assert found is not None and found.score == 0.95 and finder.started
    assert len(asked) == 2

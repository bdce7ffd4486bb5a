"""No press from a track pinned at the image's edge; a weak re-find taken
back at a start check by a far better detection elsewhere (issue 14,
session 17: ``RecoveryParams.press_inside``, ``check_override_score``)."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np

from fingermouse.doubt import check_overrides, inside_image
from fingermouse.tracker import FingerState, FingerTracker, TrackerParams

#: a finger pointing up, its MCP near the bottom of a 640 x 480 image
INSIDE = np.array([[600.0, 470], [580, 400], [565, 360], [550, 320]])
#: the same 13 px lower: the MCP below the image (clutter_0005's track as the hand left)
PINNED = INSIDE + [0.0, 13.0]


def _armed(params: TrackerParams) -> FingerTracker:
    tracker = FingerTracker(params)
    tracker.image_shape = (480, 640)
    tracker._key_armed = True
    return tracker


def _keys(tracker: FingerTracker, poses: list[tuple[np.ndarray, str]]) -> list[str]:
    return [
        tracker._gate_key(FingerState(i, 0.0, p, 30.0, 20.0, k, 0.9)).key
        for i, (p, k) in enumerate(poses)
    ]


def test_inside_image():
    assert inside_image(INSIDE, (480, 640))
    assert not inside_image(PINNED, (480, 640))
    assert not inside_image(INSIDE - [601.0, 0.0], (480, 640))  # left of it
    assert inside_image(PINNED, None)  # no image yet: nothing to say


def test_a_press_begins_only_with_every_joint_inside_the_image():
    tracker = _armed(TrackerParams())
    assert tracker.params.recovery.press_inside
    keys = _keys(tracker, [(INSIDE, "up"), (PINNED, "down"), (INSIDE, "down")])
    assert keys == ["up", "up", "down"]


def test_a_press_under_way_carries_on_over_the_edge():
    tracker = _armed(TrackerParams())
    keys = _keys(tracker, [(INSIDE, "up"), (INSIDE, "down"), (PINNED, "down"), (PINNED, "up")])
    assert keys == ["up", "down", "down", "up"]


def test_the_inside_rule_can_be_turned_off():
    params = TrackerParams()
    params = replace(params, recovery=replace(params.recovery, press_inside=False))
    assert _keys(_armed(params), [(INSIDE, "up"), (PINNED, "down")]) == ["up", "down"]


def _tracker(start_score: float | None, since: int, **recovery) -> SimpleNamespace:
    params = TrackerParams()
    params = replace(params, recovery=replace(params.recovery, **recovery))
    return SimpleNamespace(
        params=params, _detected_at=100, _start_score=start_score,
        frame_index=100 + since, finger_length=50.0,
    )  # fmt: skip


def test_a_far_better_detection_elsewhere_at_a_start_check_overrides():
    """camera_0015: re-found at 0.70 on the finger coming back over the edge;
    the start checks found it at 1.0, 3-5 proximal lengths from the track."""
    found = SimpleNamespace(score=1.0)
    far = np.array([250.0, 160.0])  # PIP and tip off, px (5 and 3.2 proximal lengths)
    assert check_overrides(_tracker(0.70, 15), found, far, None)
    # not off a start check's frame, nor after a start with no score (the
    # first start, a doubt check's restart)
    assert not check_overrides(_tracker(0.70, 16), found, far, None)
    assert not check_overrides(_tracker(None, 15), found, far, None)
    # not a detection near the track, nor one scored little above the re-find's
    assert not check_overrides(_tracker(0.70, 15), found, np.array([250.0, 40.0]), None)
    assert not check_overrides(_tracker(0.85, 15), found, far, None)
    assert not check_overrides(_tracker(0.5, 15), SimpleNamespace(score=0.85), far, None)
    # off
    assert not check_overrides(_tracker(0.70, 15, check_override_score=0.0), found, far, None)
    # a question asked on the start check's frame and answered later
    question = SimpleNamespace(frame_index=130)
    assert check_overrides(_tracker(0.70, 34), found, far, question)


def test_a_re_find_remembers_its_score_and_a_start_forgets_it():
    from fingermouse import synth
    from fingermouse.geometry import JOINT_NAMES

    spec = synth.quick_scene("plain", n_frames=2)
    truth = synth.generate_truth(spec)
    frame = next(iter(synth.render_frames(spec, truth)))
    tracker = FingerTracker(TrackerParams())
    pose = {k: truth[0][k] for k in JOINT_NAMES}
    tracker.initialize(frame, pose, truth[0]["flex_sign"], key_armed=False)
    assert tracker._start_score is None
    points = np.array([truth[0][k] for k in JOINT_NAMES], float)
    found = SimpleNamespace(points=points, flex_sign=truth[0]["flex_sign"], score=0.7)
    tracker._restart(frame, found, 0.0)
    assert tracker._start_score == 0.7
    tracker.initialize(frame, pose, truth[0]["flex_sign"], key_armed=False)
    assert tracker._start_score is None

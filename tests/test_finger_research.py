"""The re-search of a low-confidence frame over the hand's scale (``fingermouse.research``)."""

import cv2
import numpy as np
import pytest

from fingermouse import research, synth
from fingermouse.geometry import JOINT_NAMES
from fingermouse.tracker import FingerState, FingerTracker, TrackerParams


def test_scaled_states_keep_the_centre_and_scale_lengths():
    states = np.array([[40.0, 0, 0, 40, 100, 50], [25.0, 0, 0, 25, 140, 50]])
    centre = np.array([120.0, 50.0])
    out = research.scaled(states, centre, 1.1)
    assert np.allclose(out[:, 0:4], 1.1 * states[:, 0:4])
    assert np.allclose(out[:, 4:6] - centre, 1.1 * (states[:, 4:6] - centre))
    assert np.allclose(research.scaled(states, centre, 1.0), states)


@pytest.fixture(scope="module")
def grown():
    """A tracker started on ``plain``'s frame 0, and frame 0 enlarged 1.1x
    about the finger's middle (a hand come nearer), with its true joints."""
    spec = synth.STANDARD_SCENES["plain"]
    truth = synth.generate_truth(spec)
    frame = next(iter(synth.render_frames(spec, truth)))
    pose = {k: truth[0][k] for k in JOINT_NAMES}
    tracker = FingerTracker(TrackerParams())
    tracker.initialize(frame, pose, truth[0]["flex_sign"])
    joints = np.array([pose[k] for k in JOINT_NAMES], dtype=float)
    centre = joints.mean(axis=0)
    warp = cv2.getRotationMatrix2D((float(centre[0]), float(centre[1])), 0.0, 1.1)
    bigger = cv2.warpAffine(frame, warp, (frame.shape[1], frame.shape[0]))
    return tracker, bigger, centre + 1.1 * (joints - centre)


def test_the_re_search_finds_a_hand_grown_bigger_at_its_scale(grown, monkeypatch):
    """The finger 1.1x as big as learned: the search over scales restarts at
    scale 1.1 with every joint within 0.05 proximal lengths; the old shape
    alone (one scale) fits the middle and leaves an end joint 0.1 or more off."""
    tracker, bigger, true_joints = grown
    state = FingerState(1, 1 / 30, tracker.model.joint_points(list(tracker.states)), 0.0, 0.0,
                        "up", 0.0)  # fmt: skip
    errors = {}
    for scales in ((0.9, 1.0, 1.1), (1.0,)):
        monkeypatch.setattr(research, "SCALES", scales)
        found = research.research(tracker, bigger, state)
        assert found is not None
        joints = tracker.model.joint_points(list(found.states))
        errors[scales] = np.linalg.norm(joints - true_joints, axis=1) / tracker.finger_length
        if len(scales) > 1:
            assert found.scale == 1.1
    assert errors[(0.9, 1.0, 1.1)].max() < 0.05
    assert errors[(1.0,)].max() > 0.1

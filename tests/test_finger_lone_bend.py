"""The prior against a lone DIP bend (``fingermouse.lone_bend``)."""

from __future__ import annotations

import numpy as np
import pytest

from fingermouse import lone_bend
from fingermouse.geometry import pose_angles_deg

# a straight finger along +x: proximal, middle and distal parts (a, b, c, d, x, y)
STRAIGHT = np.array([[40.0, 0, 0, 40, 0, 0], [25.0, 0, 0, 25, 40, 0], [20.0, 0, 0, 20, 65, 0]])


def _joints(states: np.ndarray) -> np.ndarray:
    s = np.asarray(states)
    return np.array([s[0, 4:6], s[1, 4:6], s[2, 4:6], s[2, 4:6] + s[2, [0, 2]]])


@pytest.mark.parametrize("flex_sign", [1, -1])
def test_bent_turns_the_pip_and_then_the_dip(flex_sign):
    """A PIP turn of 30 deg and a DIP turn of 20 deg give those flexion angles,
    the proximal part stays and the distal part's base stays on the middle
    part's end."""
    k = np.radians([30.0, 20.0]) * flex_sign
    out = lone_bend.bent(STRAIGHT, STRAIGHT[1, 4:6], k[1:], k[:1])[0]
    assert np.array_equal(out[0], STRAIGHT[0])
    assert np.allclose(out[2, 4:6], out[1, 4:6] + out[1, [0, 2]])
    theta1, theta2 = pose_angles_deg(_joints(out), flex_sign)
    assert theta2 == pytest.approx(30.0, abs=1e-6)
    assert theta1 == pytest.approx(20.0, abs=1e-6)


def test_candidates_lie_in_the_band():
    """A straight finger whose DIP is bent 50 deg alone: every candidate's DIP
    lies in the band of its own PIP angle."""
    ratios, margin = (0.3, 1.2), 15.0
    k = np.radians([50.0])
    lone = lone_bend.bent(STRAIGHT, STRAIGHT[1, 4:6], k, np.zeros(1))[0]
    theta1, theta2 = pose_angles_deg(_joints(lone), 1)
    assert (theta1, theta2) == pytest.approx((50.0, 0.0), abs=1e-6)
    cand = lone_bend.candidates(lone, lone[1, 4:6], theta1, theta2, 1, ratios, margin)
    assert len(cand) == 2 * len(lone_bend.PIP_TURNS_DEG)
    for c in cand:
        t1, t2 = pose_angles_deg(_joints(c), 1)
        lo, hi = lone_bend.band(t2, ratios, margin)
        assert lo - 1e-6 <= t1 <= hi + 1e-6


def test_band():
    assert lone_bend.band(-20.0, (0.3, 1.2), 15.0) == (-15.0, 15.0)
    assert lone_bend.band(50.0, (0.3, 1.2), 15.0) == pytest.approx((0.0, 75.0))


def test_off_by_default_and_then_the_tracker_is_untouched():
    """Margin 0 (the default): :func:`lone_bend.check` returns the state it is given."""
    from fingermouse.params import LikelihoodParams

    assert LikelihoodParams().dip_coupling_margin_deg == 0.0

    class _Tracker:
        params = type("P", (), {"likelihood": LikelihoodParams()})()
        _pending = None

    state = object()
    assert lone_bend.check(_Tracker(), state) is state  # type: ignore[arg-type]


def test_a_false_dip_bend_on_a_still_finger_is_undone():
    """``desk_0001`` of the scene families (tuning seed), from the true start,
    tracker seed 0: at frames 31-32, after a press, the track's DIP bends
    42-48 deg onto the desk beside the tip (PIP 18-19 deg; the true finger
    is straight, DIP 4.5 deg) at confidence 0.97-1.0, the tip 0.58-0.60 L
    off. With the prior (margin 15 deg, tolerance 0.3) the DIP is moved back
    on frame 31 and the tip is tracked (0.09-0.10 L)."""
    from dataclasses import replace

    from fingermouse import synth
    from fingermouse.geometry import JOINT_NAMES
    from fingermouse.tracker import FingerTracker, TrackerParams

    spec = synth.family_scene("desk", 1, n_frames=90)
    truth = synth.generate_truth(spec)
    frames = []
    for frame in synth.render_frames(spec, truth):
        frames.append(frame)
        if len(frames) == 33:
            break
    pose = {k: truth[0][k] for k in JOINT_NAMES}
    true_tip = np.asarray(truth[32]["tip"], float)
    length = float(np.linalg.norm(np.subtract(truth[32]["pip"], truth[32]["mcp"])))
    errors = {}
    for margin in (0.0, 15.0):
        params = TrackerParams()
        lp = replace(params.likelihood, dip_coupling_margin_deg=margin, dip_coupling_tolerance=0.3)
        tracker = FingerTracker(replace(params, likelihood=lp))
        tracker.initialize(frames[0], pose, truth[0]["flex_sign"])
        for i in range(1, 33):
            state = tracker.update(frames[i], truth[i]["t"])
        errors[margin] = float(np.linalg.norm(state.points[3] - true_tip)) / length
    assert errors[0.0] > 0.5
    assert errors[15.0] < 0.35

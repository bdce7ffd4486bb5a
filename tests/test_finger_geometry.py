"""Joint angles from points and the key rule (paper Eq. 14) at its boundary."""

import numpy as np
import pytest

from fingermouse.geometry import (
    KEY_THRESHOLD_COS,
    joint_angles_deg,
    key_is_down,
    pose_angles_deg,
    signed_angle_deg,
)
from fingermouse.model import FingerModel, apply_state


def chain(theta2, theta1, flex_sign=1, lengths=(40.0, 25.0, 20.0), start=(100.0, 200.0)):
    """Points of a finger pointing right, bending clockwise on screen for flex_sign +1."""
    pts = [np.array(start)]
    heading = 0.0
    for length, turn in zip(lengths, (0.0, theta2, theta1), strict=True):
        heading += flex_sign * np.radians(turn)
        pts.append(pts[-1] + length * np.array([np.cos(heading), np.sin(heading)]))
    return pts


@pytest.mark.parametrize("flex_sign", [1, -1])
def test_angles_recover_planted_flexion(flex_sign):
    mcp, pip, dip, tip = chain(35.0, 20.0, flex_sign)
    t1, t2 = joint_angles_deg(mcp, pip, dip, tip, flex_sign)
    assert t2 == pytest.approx(35.0)
    assert t1 == pytest.approx(20.0)
    # the wrong flexion side reads the same bend as negative
    t1w, t2w = joint_angles_deg(mcp, pip, dip, tip, -flex_sign)
    assert (t1w, t2w) == (pytest.approx(-20.0), pytest.approx(-35.0))


@pytest.mark.parametrize("flex_sign", [1, -1])
def test_the_scalar_form_gives_the_same_angles(flex_sign):
    rng = np.random.default_rng(0)
    for _ in range(50):
        joints = np.array(chain(*rng.uniform(-170, 170, 2), flex_sign)) + rng.normal(size=(4, 2))
        want = joint_angles_deg(*joints, flex_sign=flex_sign)
        assert pose_angles_deg(joints, flex_sign) == pytest.approx(want, abs=1e-9)


def test_straight_finger_is_zero_and_positive_is_clockwise_on_screen():
    assert signed_angle_deg([1, 0], [0, 1]) == pytest.approx(90.0)  # y down: clockwise
    t1, t2 = joint_angles_deg(*chain(0.0, 0.0))
    assert t1 == pytest.approx(0.0, abs=1e-9)
    assert t2 == pytest.approx(0.0, abs=1e-9)


def test_key_rule_at_its_boundary():
    # cos(t1) cos(t2) = 0.9 exactly is "down" (<=)
    t = np.degrees(np.arccos(np.sqrt(KEY_THRESHOLD_COS)))
    assert key_is_down(t, t - 1e-9) or key_is_down(t, t)
    assert bool(key_is_down(t + 1e-6, t + 1e-6))
    assert not bool(key_is_down(t - 1e-3, t - 1e-3))
    assert not bool(key_is_down(0.0, 25.0))  # cos 25 = 0.906
    assert bool(key_is_down(0.0, 26.0))  # cos 26 = 0.899
    assert bool(key_is_down(-30.0, 0.0))  # the rule is even in each angle


def test_model_states_round_trip_joint_points():
    pts = chain(30.0, 15.0)
    names = ("mcp", "pip", "dip", "tip")
    model = FingerModel.from_points(dict(zip(names, pts, strict=True)))
    assert model.flex_sign == 1
    states = model.states_from_points(dict(zip(names, pts, strict=True)))
    np.testing.assert_allclose(model.joint_points(states), np.array(pts), atol=1e-9)
    t1, t2 = model.angles_deg(model.joint_points(states))
    assert (t1, t2) == (pytest.approx(15.0), pytest.approx(30.0))
    # template corners of the proximal part have its width
    q = apply_state(states[0], model.parts[0].corners())
    assert np.linalg.norm(q[0] - q[3]) == pytest.approx(model.parts[0].base_width)
    mirrored = FingerModel.from_points(dict(zip(names, chain(30.0, 15.0, -1), strict=True)))
    assert mirrored.flex_sign == -1


def test_bad_points_are_clear_errors():
    with pytest.raises(ValueError, match="need"):
        FingerModel.from_points({"mcp": [0, 0], "pip": [1, 1]})
    with pytest.raises(ValueError, match="too close"):
        FingerModel.from_points({"mcp": [0, 0], "pip": [1, 0], "dip": [20, 0], "tip": [30, 0]})

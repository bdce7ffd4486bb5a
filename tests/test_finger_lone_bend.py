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


def test_off_at_margin_0_and_then_the_tracker_is_untouched():
    """Margin 0: :func:`lone_bend.check` returns the state it is given (on by
    default since session 14: margin 15, with the doubt check at 0.3 L)."""
    from fingermouse.params import LikelihoodParams, RecoveryParams

    assert LikelihoodParams().dip_coupling_margin_deg == 15.0
    assert RecoveryParams().doubt_distance == 0.3
    off = LikelihoodParams(dip_coupling_margin_deg=0.0)

    class _Tracker:
        params = type("P", (), {"likelihood": off})()
        _pending = None

    state = object()
    assert lone_bend.check(_Tracker(), state) is state  # type: ignore[arg-type]


# No end-to-end test on a rendered clip here: the one written for desk_0001
# (the default's DIP bending onto the desk at frames 31-32, undone by the
# prior) passed on one machine's numba cache and failed on a fresh clone's.
# The kernels use fastmath, and cached and freshly compiled code differ in
# the last bits; over 30 annealed frames that decides whether the default
# track fails at all (tip 0.60 L off in one, 0.04 L in the other). The
# prior's effect is measured over many clips and seeds instead
# (docs/benchmarks.md, "Session 13: a prior against a lone DIP bend").

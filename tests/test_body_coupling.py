"""The far limb's coupled motion (``RefindParams.couple_within``, session 15)."""

from __future__ import annotations

import numpy as np
import pytest

from walker.body_tracking.refind import (
    RefindParams,
    chain_states,
    coupled_states,
    hang_angles,
    is_coupled,
    limb_chains,
)
from walker.body_tracking.scenes import ClipSpec, generate_clip, render_clip
from walker.body_tracking.tracker import BodyTracker, TrackerParams


@pytest.fixture(scope="module")
def tracker():
    spec = ClipSpec(
        "short", seed=5, width=320, height=240, body_height=110, walk_frames=4, segments=("walk",)
    )
    truth = generate_clip(spec)
    frame = next(iter(render_clip(truth)))
    trk = BodyTracker(TrackerParams(), np.random.default_rng(0))
    trk.initialize(frame, truth.joints_at(0), 1, float(truth.shape(0).height))
    return trk


def _arms(trk):
    chains = {trk.model.names[c.upper]: c for c in limb_chains(trk.model)}
    return chains["upper_arm_far"], chains["upper_arm_near"]


def _posed(trk, states, chain, upper_deg, lower_deg):
    """``states`` with ``chain`` hanging from its joint at the given hang angles."""
    m = trk.model
    st = states.copy()
    joint = st[chain.upper, 4:6]
    lengths = tuple(float(np.hypot(st[k, 0], st[k, 2])) for k in (chain.upper, chain.lower))
    hu, hl = np.radians(upper_deg), np.radians(lower_deg)
    up, lo = chain_states(joint, np.array([hu]), np.array([hl - hu]), lengths, m.direction, "arm")
    st[chain.upper], st[chain.lower] = up[0], lo[0]
    return st


def _hangs(trk, states, chain):
    return np.degrees(hang_angles(trk.model, states, [chain.upper, chain.lower]))


def test_coupled_states_move_the_far_arm_by_its_partners_change(tracker):
    far, near = _arms(tracker)
    s0 = tracker.model.states0
    prev = _posed(tracker, _posed(tracker, s0, near, 105.0, 110.0), far, 98.0, 104.0)
    # this frame: the near arm came down 15 deg; the far arm's step put it overhead
    now = _posed(tracker, _posed(tracker, prev, near, 90.0, 95.0), far, 165.0, -178.0)
    out = coupled_states(tracker.model, far, near, now, prev)
    np.testing.assert_allclose(_hangs(tracker, out, far), [83.0, 89.0], atol=1e-6)
    # it hangs from its shoulder where the torso puts it, its lengths kept
    np.testing.assert_allclose(out[far.upper, 4:6], now[far.upper, 4:6])
    for k in (far.upper, far.lower):
        assert np.hypot(out[k, 0], out[k, 2]) == pytest.approx(np.hypot(now[k, 0], now[k, 2]))
    untouched = [i for i in range(len(out)) if i not in (far.upper, far.lower)]
    np.testing.assert_array_equal(out[untouched], now[untouched])
    assert is_coupled(prev, far, near, tracker.model.direction, 20.0)
    assert not is_coupled(prev, far, near, tracker.model.direction, 5.0)
    assert not is_coupled(now, far, near, tracker.model.direction, 20.0)


def test_a_coupling_starts_on_a_raised_swinging_partner_and_is_held_a_while(tracker):
    """A coupling starts only while the partner is raised (``partner_raise``)
    and swinging (``couple_speed``) with the far arm within ``couple_within``;
    it is then held while the two stay close, for at most ``couple_hold``
    frames after the start rule last held; an arm held up couples nothing."""
    prm = RefindParams(couple_hold=3)
    trk = tracker
    trk.params = TrackerParams(refind=prm)
    far, near = _arms(trk)
    k = trk._chains.index(far)
    s0 = trk.model.states0
    names = [trk.model.names[c.upper].endswith("_far") for c in trk._chains]
    partners = {c.kind: c for c, f in zip(trk._chains, names, strict=True) if not f}

    def frame(near_deg, far_deg):
        st = _posed(trk, _posed(trk, s0, near, near_deg, near_deg), far, far_deg, far_deg)
        trk._update_coupling(st, names, partners)
        return trk._coupled.get(k, False)

    trk._coupled, trk._couple_age = {}, {}
    trk._couple_prev = s0.copy()
    assert not frame(100.0, 60.0)  # raised and swinging, but apart
    assert frame(110.0, 104.0)  # close, raised and swinging: coupled
    assert not frame(110.0, 60.0)  # apart: not coupled
    # an arm held up (no swing) starts nothing
    assert not frame(110.0, 105.0)
    assert not frame(110.0, 105.0)
    # held through the bottom of a swing, for couple_hold frames at most
    assert frame(95.0, 90.0)
    assert frame(40.0, 35.0) and frame(20.0, 15.0)  # under partner_raise: held
    assert frame(19.0, 14.0)
    assert not frame(18.0, 13.0)  # the fourth frame after the start rule held
    trk.params = TrackerParams()

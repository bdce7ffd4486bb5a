"""A prior against a lone DIP bend (``LikelihoodParams.dip_coupling_*``).

A finger's DIP flexes with its PIP (the two share the flexor tendons): a
DIP bent by 40-60 deg on a straight finger, or bent backwards while the
PIP flexes, is not a pose a pointing finger takes, but it is how the track
is lost in session 12's failures (false bends on a still or fast-moving
finger, the distal part left behind in a fast press). :func:`check` runs
after a frame's inference. When the tracked DIP angle lies outside the band
``[r_lo * PIP - margin, r_hi * PIP + margin]`` (PIP counted from 0), it
scores the finger with the DIP moved into the band, at the tracked PIP and
at PIP angles around it, by the tracker's own likelihood on the frame's
features, and keeps the best of those unless the lone bend scores more
than ``dip_coupling_tolerance`` (in parts' reference scores) above it.

Nothing here keeps state; the tracker's beliefs are moved in place.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # (the tracker imports this module)
    from fingermouse.tracker import FingerState, FingerTracker

#: PIP changes tried with the DIP moved into the band (degrees of flexion);
#: up to 90: a finger curled into a fist (ASL, MediaPipe's PIP 92-99 degrees)
#: is tracked as a lone DIP bend, and with turns up to 30 only the check made
#: it straight (the segment's key agreement 0.953 -> 0.797; with 45, 60, 90
#: 0.922; tests/test_finger_real.py)
PIP_TURNS_DEG = (-10.0, 0.0, 10.0, 20.0, 30.0, 45.0, 60.0, 90.0)


def band(theta2_deg: float, ratios: tuple[float, float], margin_deg: float) -> tuple[float, float]:
    """The DIP angles (degrees of flexion) that go with a PIP angle ``theta2_deg``."""
    p = max(float(theta2_deg), 0.0)
    return ratios[0] * p - margin_deg, ratios[1] * p + margin_deg


def bent(
    states: np.ndarray, pip: np.ndarray, dip_turns: np.ndarray, pip_turns: np.ndarray
) -> np.ndarray:
    """(K, 3, 6) part states (3, 6) with the middle and distal parts turned
    about the PIP point ``pip`` (2,) by ``pip_turns`` (K,) rad and the distal
    part then about its own base (the DIP) by ``dip_turns`` (K,) rad."""
    st = np.asarray(states, dtype=float)
    out = np.repeat(st[None], len(pip_turns), axis=0)
    c, s = np.cos(pip_turns)[:, None], np.sin(pip_turns)[:, None]
    for i in (1, 2):
        m = st[i, 0:4]
        out[:, i, 0:2] = c * m[0:2] - s * m[2:4]
        out[:, i, 2:4] = s * m[0:2] + c * m[2:4]
        r = st[i, 4:6] - pip
        out[:, i, 4] = pip[0] + c[:, 0] * r[0] - s[:, 0] * r[1]
        out[:, i, 5] = pip[1] + s[:, 0] * r[0] + c[:, 0] * r[1]
    c, s = np.cos(dip_turns)[:, None], np.sin(dip_turns)[:, None]
    m = out[:, 2, 0:4].copy()
    out[:, 2, 0:2] = c * m[:, 0:2] - s * m[:, 2:4]
    out[:, 2, 2:4] = s * m[:, 0:2] + c * m[:, 2:4]
    return out


def candidates(
    states: np.ndarray, pip: np.ndarray, theta1: float, theta2: float, flex_sign: int,
    ratios: tuple[float, float], margin_deg: float,
) -> np.ndarray:  # fmt: skip
    """(K, 3, 6) the tracked finger ``states`` with its DIP in the band: at
    each PIP change of :data:`PIP_TURNS_DEG`, the DIP at the band's nearest
    edge and at the band's middle."""
    pip_d, dip_d = [], []
    for b in PIP_TURNS_DEG:
        lo, hi = band(theta2 + b, ratios, margin_deg)
        for target in (min(max(theta1, lo), hi), (lo + hi) / 2):
            pip_d.append(b)
            dip_d.append(target - theta1)
    k = np.radians(np.array([pip_d, dip_d])) * flex_sign
    return bent(states, pip, k[1], k[0])


def check(tracker: FingerTracker, state: FingerState) -> FingerState:
    """``state``, or the finger with its DIP moved into the band when that
    scores within ``dip_coupling_tolerance`` of the tracked lone bend (the
    tracker's estimates, particles and pending frame moved along)."""
    lp = tracker.params.likelihood
    if lp.dip_coupling_margin_deg <= 0 or tracker._pending is None:
        return state
    lo, hi = band(state.theta2_deg, lp.dip_coupling_ratios, lp.dip_coupling_margin_deg)
    excess = lp.dip_coupling_excess_deg
    if lo - excess <= state.theta1_deg <= hi + excess:
        return state
    assert tracker.model is not None and tracker.engine is not None
    frame, patch, feats, states, _ = tracker._pending
    st = np.array(states)
    cand = candidates(
        st, state.points[1], state.theta1_deg, state.theta2_deg, tracker.model.flex_sign,
        lp.dip_coupling_ratios, lp.dip_coupling_margin_deg,
    )  # fmt: skip
    ref = np.maximum(np.asarray(tracker.ref_score, dtype=float), 1e-6)
    cb = [tracker._likelihood_callback(i) for i in range(3)]
    base = float(cb[0](st[0:1], feats)[0]) / ref[0]
    mine = [float(cb[i](st[i : i + 1], feats)[0]) / ref[i] for i in (1, 2)]
    s1 = cb[1](np.ascontiguousarray(cand[:, 1]), feats) / ref[1]
    s2 = cb[2](np.ascontiguousarray(cand[:, 2]), feats) / ref[2]
    total = np.where(np.isfinite(s1 + s2), s1 + s2, -np.inf)
    k = int(np.argmax(total))
    if not total[k] >= sum(mine) - lp.dip_coupling_tolerance:
        return state
    moved = [st[0].copy(), cand[k, 1].copy(), cand[k, 2].copy()]
    for b, new in zip(tracker.engine.beliefs, moved, strict=True):
        delta = new - b.estimate
        b.estimate = new
        b.previous_estimate = b.previous_estimate + delta  # (the velocity kept)
        b.particles = b.particles + delta
    confidence = min(max(min(base, float(s1[k]), float(s2[k])), 0.0), 1.0)
    tracker._pending = (frame, patch, feats, moved, confidence)
    return tracker._state(moved, state.t, confidence)

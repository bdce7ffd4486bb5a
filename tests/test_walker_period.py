"""The reported period from the refined events and the recognised line
(walker.capture.period, issue 17 session 17)."""

from __future__ import annotations

import numpy as np
import pytest

from walker.capture.period import (
    EVENTS_REL_SD,
    LINE_REL_SD,
    SCATTER_FLOOR,
    PeriodEstimate,
    period_estimate,
)


def _events(period: float, n: int, t0: float = 10.0, jitter=None):
    """Alternating anchors and complements every half period (the first an anchor)."""
    t = t0 + 0.5 * period * np.arange(n)
    if jitter is not None:
        t = t + jitter
    return t[0::2], t[1::2]


def test_events_on_a_line_and_the_line_agree():
    a, c = _events(36.0, 9)
    e = period_estimate(a, c, 36.0)
    assert e.events_frames == pytest.approx(36.0)
    assert e.period_frames == pytest.approx(36.0)
    assert e.scatter_frames == SCATTER_FLOOR and e.dropped == 0


def test_the_fusion_is_the_inverse_variance_mean():
    a, c = _events(36.0, 9)  # 4 cycles, no scatter: the events' SD is sqrt(2) 0.35 / 4
    e = period_estimate(a, c, 37.0)
    sd_e = np.hypot(np.sqrt(2.0) * SCATTER_FLOOR / 4.0, EVENTS_REL_SD * 36.0)
    sd_l = LINE_REL_SD * 37.0
    w = sd_e**2 / (sd_e**2 + sd_l**2)
    assert e.line_weight == pytest.approx(w)
    assert e.period_frames == pytest.approx((1 - w) * 36.0 + w * 37.0)
    assert 36.0 < e.period_frames < 37.0


def test_events_alone_are_the_mean_cycle_from_first_to_last():
    rng = np.random.default_rng(3)
    a, c = _events(34.0, 10, jitter=rng.normal(0.0, 0.3, 10))
    t = np.sort(np.concatenate([a, c]))
    e = period_estimate(a, c, 40.0, line_rel_sd=float("inf"))
    assert e.line_weight == 0.0
    assert e.period_frames == pytest.approx((t[-1] - t[0]) / 4.5)
    assert period_estimate(a, c, 40.0, line_rel_sd=0.0).period_frames == 40.0


def test_events_that_scatter_weigh_less():
    rng = np.random.default_rng(0)
    jit = rng.normal(0.0, 1.0, 9)
    a0, c0 = _events(36.0, 9)
    a1, c1 = _events(36.0, 9, jitter=jit)
    tight = period_estimate(a0, c0, 37.0)
    loose = period_estimate(a1, c1, 37.0)
    assert loose.scatter_frames > 0.5
    assert loose.line_weight > tight.line_weight


def test_an_end_event_far_off_the_others_is_left_out():
    jit = np.zeros(9)
    jit[-1] = -5.0  # the walker leaves: the last event 5 frames early
    a, c = _events(36.0, 9, jitter=jit)
    e = period_estimate(a, c, 36.0, line_rel_sd=float("inf"))
    assert e.dropped == 1
    assert e.events_frames == pytest.approx(36.0)


def test_cycles_that_vary_as_a_walk_does_drop_nothing():
    # AR(1) cycle durations, 3 % innovation: the end events stray up to ~1.5 frames
    rng = np.random.default_rng(7)
    for _ in range(20):
        d = [36.0]
        for _k in range(4):
            d.append(36.0 + 0.5 * (d[-1] - 36.0) + rng.normal(0.0, 0.03 * 36.0))
        anchors = 5.0 + np.concatenate([[0.0], np.cumsum(d[1:])])
        comps = 0.5 * (anchors[:-1] + anchors[1:])
        e = period_estimate(anchors, comps, 36.0)
        assert e.dropped == 0


def test_too_few_events_give_the_line():
    assert period_estimate([10.0], [], 35.0).period_frames == 35.0
    assert period_estimate([10.0], [28.0], 35.0).period_frames == 35.0  # half a cycle
    assert period_estimate([], [], 35.0).line_weight == 1.0
    e = period_estimate([10.0, 46.0], [], 35.0)
    assert isinstance(e, PeriodEstimate) and 35.0 < e.period_frames < 36.0
    assert set(e.as_dict()) >= {"events_frames", "line_weight", "dropped_events"}
    one = period_estimate([10.0], [], 35.0).as_dict()  # meta.json: no nan or inf
    assert one["events_frames"] is None and one["events_sd_frames"] is None

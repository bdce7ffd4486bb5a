"""Per-event SDs in the anchor fusion: an event that matches worse counts less (issue 17)."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from walker.hwta.anchors import AnchorSettings, _event_sds, fuse_events


def test_scalar_and_equal_per_event_sds_agree():
    a, c = [10.0, 40.5, 70.0], [25.5, 55.0]
    one = fuse_events(a, c, 30.0, 0.5, 1.0, 0.35)
    each = fuse_events(a, c, 30.0, 0.5, 1.0, np.full(5, 0.35))
    assert_allclose(one[0], each[0], atol=1e-12)
    assert_allclose(one[1], each[1], atol=1e-12)


def test_an_unsure_event_follows_its_neighbours():
    # the middle anchor found 3 frames early: with its SD large it moves back to
    # the AR(1)-consistent time; the others barely move
    a, c = [10.0, 37.0, 70.0], [25.0, 55.0]
    sure = fuse_events(a, c, 30.0, 0.5, 1.0, 0.35)[0]
    sds = np.array([0.35, 3.0, 0.35, 0.35, 0.35])
    unsure = fuse_events(a, c, 30.0, 0.5, 1.0, sds)[0]
    assert abs(unsure[2] - 40.0) < abs(sure[2] - 40.0) - 1.0
    assert abs(unsure[1] - 10.0) < 0.3 and abs(unsure[3] - 70.0) < 0.3
    # the per-event SDs follow the anchors when they are given out of order
    shuffled = fuse_events([70.0, 10.0, 37.0], c, 30.0, 0.5, 1.0, sds[[2, 0, 1, 3, 4]])[0]
    assert_allclose(shuffled, unsure, atol=1e-12)


def test_event_sds_from_costs():
    st = AnchorSettings(cost_sd_power=4.0)
    sd = _event_sds(st, np.array([0.5, 0.5, 0.6]), np.array([0.45, 0.5]))
    assert_allclose(sd, [0.35, 0.35, 0.35 * 1.2**4, 0.35, 0.35])  # below the median: 0.35
    off = AnchorSettings(cost_sd_power=0.0)
    assert _event_sds(off, np.array([0.5, 0.9, 0.5]), None) == 0.35
    assert _event_sds(st, np.array([0.5, 0.9]), None) == 0.35  # too few to compare

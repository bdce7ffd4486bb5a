"""Scoring of the real-time service on real clips (services.realtime_eval)."""

from __future__ import annotations

import numpy as np

from services.realtime_eval import Published, score


def _hand(shift: float = 0.0) -> dict:
    lm = np.zeros((21, 2))
    lm[5], lm[6], lm[7], lm[8] = [100, 100], [100, 60], [100, 40], [100, 20]  # L = 40 px
    return {"image": (lm + shift).tolist()}


def test_a_frame_not_published_is_a_miss_and_published_ones_are_scored_apart():
    ref = {16: [_hand()], 17: [_hand()], 18: [_hand()], 19: []}  # 19: no MediaPipe hand
    on = np.array([[100, 100], [100, 62], [100, 41], [100, 22]], float)  # within 0.35 L
    off = on + [0, 30]  # 0.75 L off
    published = [Published(16, on), Published(17, off), Published(19, on)]
    s = score("cam0_test", published, ref)
    assert s.frames == 3 and s.events == 3 and s.first == 16
    assert np.isclose(s.agree, 1 / 3)  # 18 was never published: a miss
    assert np.isclose(s.agree_published, 1 / 2)  # of 16 and 17 (19 has no reference hand)
    event = {"frame": 5, "mcp": [1, 2], "pip": None, "dip": [3, 4], "tip": [5, 6]}
    got = Published.from_event(event)
    assert got.frame == 5 and np.isnan(got.points[1]).all() and got.points[3].tolist() == [5, 6]

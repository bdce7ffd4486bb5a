"""The depth map's occluders at their template width (TrackerParams.occluder_width)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from walker.body_tracking.likelihood import compute_features
from walker.body_tracking.scenes import ClipSpec, generate_clip, render_clip
from walker.body_tracking.tracker import BodyTracker, TrackerParams


@pytest.fixture(scope="module")
def start():
    spec = ClipSpec("t", width=320, height=240, body_height=110, walk_frames=4, segments=("walk",))
    truth = generate_clip(spec)
    return truth, next(render_clip(truth))


def _tracker(start, width: float | None) -> BodyTracker:
    truth, frame = start
    tracker = BodyTracker(TrackerParams(occluder_width=width), np.random.default_rng(0))
    tracker.initialize(frame, truth.joints_at(0), 1, float(truth.shape(0).height))
    return tracker


def _depth(tracker: BodyTracker, frame: np.ndarray, states: np.ndarray) -> np.ndarray:
    feats = compute_features(frame)
    tracker._set_depth(feats, states)
    return feats.depth.copy()


def test_a_widened_part_hides_only_its_template_width(start):
    _, frame = start
    loose, rigid = _tracker(start, None), _tracker(start, 1.0)
    x0 = loose.model.states0
    i = loose.model.index["torso"]
    wide = x0.copy()
    wide[i, [1, 3]] *= 1.4  # the inference widened the torso by 40 %
    wide[i, 1] += 0.2 * wide[i, 0]  # and sheared it
    rank = int(loose.ranks[i])
    # a similarity state is drawn as estimated either way
    np.testing.assert_array_equal(_depth(loose, frame, x0), _depth(rigid, frame, x0))
    # the widened torso hides more as estimated, only its own width at occluder_width 1
    hidden_wide = (_depth(loose, frame, wide) == rank).sum()
    assert hidden_wide > 1.2 * (_depth(loose, frame, x0) == rank).sum()
    np.testing.assert_array_equal(_depth(rigid, frame, wide), _depth(rigid, frame, x0))
    # the states given are not changed
    assert wide[i, 1] != x0[i, 1]


def test_occluder_width_scales_the_drawn_width(start):
    _, frame = start
    full, narrow = _tracker(start, 1.0), _tracker(start, 0.5)
    x0 = full.model.states0
    i = full.model.index["torso"]
    rank = int(full.ranks[i])
    a = (_depth(full, frame, x0) == rank).sum()
    b = (_depth(narrow, frame, x0) == rank).sum()
    assert 0.35 * a < b < 0.75 * a  # (the torso's near parts drawn over it take some)
    # None keeps session 16's map; the capture's parameters keep it
    assert TrackerParams().occluder_width == 1.0
    assert replace(TrackerParams(), occluder_width=None).occluder_width is None

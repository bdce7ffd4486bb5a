"""The far side's light measured at its borrowed colours (likelihood.FarShade)."""

from __future__ import annotations

import numpy as np

from walker.body_tracking import _kernels
from walker.body_tracking.likelihood import (
    FarShade,
    Features,
    LikelihoodParams,
    PartCue,
    shade_colours,
)
from walker.body_tracking.scenes import ClipSpec, generate_clip, render_clip
from walker.body_tracking.tracker import BodyTracker, TrackerParams


def _map(bgr: np.ndarray, prm: LikelihoodParams) -> np.ndarray:
    return _kernels.appearance_map_ref(
        bgr.astype(np.float32),
        1.0 / prm.chroma_sigma,
        prm.brightness_floor,
        1.0 / prm.brightness_sigma,
    )


def test_shade_colours_is_the_map_of_the_scaled_colours():
    prm = LikelihoodParams()
    bgr = np.random.default_rng(0).uniform(5, 250, (1, 40, 3))
    ref = _map(bgr, prm)[0]
    np.testing.assert_allclose(shade_colours(ref, 1.0, prm), ref, atol=1e-4)
    np.testing.assert_allclose(shade_colours(ref, 0.7, prm), _map(0.7 * bgr, prm)[0], atol=1e-3)
    assert not np.allclose(_map(0.7 * bgr, prm)[0], ref, atol=0.1)


def test_far_shade_measures_the_darker_side_and_shades_what_was_borrowed():
    prm = LikelihoodParams()
    rng = np.random.default_rng(1)
    near_bgr = np.array([60.0, 110.0, 170.0])
    img = np.tile(near_bgr, (40, 60, 1))
    img[:, 30:] *= 0.6  # the far part stands in the right half, in shade
    img[5:8, 40:44] = [200.0, 20.0, 20.0]  # a blue patch: not its colour, gated out
    feats = Features(np.zeros((40, 60, 2), np.float32), _map(img, prm))
    app_q = rng.uniform(0.0, 1.0, (12, 2))
    near = PartCue(np.zeros((1, 2)), np.ones((1, 2)), app_q, prm.vector(20.0))
    far = PartCue(np.zeros((1, 2)), np.ones((1, 2)), app_q, prm.vector(20.0))
    near.app_ref = np.tile(_map(near_bgr[None, None], prm)[0], (12, 1)).astype(np.float32)
    near.app_w = np.ones(12)
    far.app_ref, far.app_w = np.zeros((12, 3), np.float32), np.zeros(12)
    far.app_w[:2] = 1.0  # its own two points stay as learned
    shade = FarShade(prm, points=30, frames=3)
    shade.add(1, far, far.borrow(near))
    states = np.zeros((2, 6))
    states[1] = [20.0, 0.0, 0.0, 25.0, 35.0, 3.0]  # part 1 over x 35..55, y 3..28
    seen = [np.ones(12, bool), np.ones(12, bool)]
    before = far.app_ref.copy()
    for _ in range(2):
        shade.measure(states, feats, seen)
    assert shade.shade is None  # two frames: not yet
    np.testing.assert_array_equal(far.app_ref, before)
    shade.measure(states, feats, seen)
    assert shade.shade is not None and abs(shade.shade - 0.6) < 0.02
    dark = _map(0.6 * near_bgr[None, None], prm)[0]
    np.testing.assert_allclose(far.app_ref[2:], np.tile(dark, (10, 1)), atol=0.05)
    np.testing.assert_array_equal(far.app_ref[:2], before[:2])  # learned points untouched
    shade.measure(states, feats, [np.zeros(12, bool)] * 2)  # measured once, then left
    assert len(shade.ratios) == 3


def test_tracker_measures_the_far_side_on_a_rendered_walk():
    spec = ClipSpec(
        "short", seed=5, width=320, height=240, body_height=110, walk_frames=16, segments=("walk",)
    )
    truth = generate_clip(spec)
    frames = list(render_clip(truth))
    prm = TrackerParams(n_samples=20, far_shade=(30, 3, 1.0))
    tracker = BodyTracker(prm, np.random.default_rng(0))
    tracker.initialize(frames[0], truth.joints_at(0), 1, float(truth.shape(0).height))
    assert tracker.far_shade is not None and tracker.far_shade.parts
    for f in frames[1:]:
        tracker.update(f)
    assert tracker.far_shade.shade is not None
    assert 0.6 < tracker.far_shade.shade < 0.85  # the renderer's far limbs: x0.72
    off = BodyTracker(TrackerParams(n_samples=20, far_shade=None), np.random.default_rng(0))
    off.initialize(frames[0], truth.joints_at(0), 1, float(truth.shape(0).height))
    assert off.far_shade is None
    assert TrackerParams().far_shade is not None  # on by default


def test_the_capture_does_not_measure_the_far_side():
    import inspect

    from walker.body_tracking import capture_hook

    assert "far_shade=None" in inspect.getsource(capture_hook)

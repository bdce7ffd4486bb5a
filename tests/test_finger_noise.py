"""The fingertip cue's weight on noisy footage (``fingermouse.noise``)."""

import numpy as np
import pytest

from fingermouse import noise, synth
from fingermouse.geometry import JOINT_NAMES
from fingermouse.params import LikelihoodParams, TrackerParams
from fingermouse.tracker import FingerTracker


def _noisy(frame: np.ndarray, sigma: float, seed: int = 0) -> np.ndarray:
    """``frame`` with grey-level noise of std ``sigma`` (the same in B, G and R)."""
    rng = np.random.default_rng(seed)
    grey = rng.normal(0.0, sigma, frame.shape[:2])[:, :, None]
    return np.clip(frame + grey, 0, 255).astype(np.uint8)


def test_noise_sigma_measures_gaussian_noise_and_not_a_smooth_image():
    yy, xx = np.mgrid[0:240, 0:320]
    smooth = np.repeat((60 + 0.3 * xx + 0.2 * yy)[:, :, None], 3, axis=2).astype(np.uint8)
    assert noise.noise_sigma(smooth) < 0.5
    for sigma in (3.0, 10.0):
        assert noise.noise_sigma(_noisy(smooth, sigma)) == pytest.approx(sigma, rel=0.15)


def test_for_noise_lowers_the_tip_weight_only_from_the_threshold():
    p = TrackerParams()
    lp = p.likelihood
    assert noise.for_noise(p, lp.noisy_above - 0.01) is p
    noisy = noise.for_noise(p, lp.noisy_above)
    assert noisy.likelihood.w_tip == lp.w_tip_noisy != lp.w_tip
    assert noisy.likelihood.w_edge == lp.w_edge and noisy.recovery == p.recovery
    off = TrackerParams(likelihood=LikelihoodParams(noisy_above=0.0))
    assert noise.for_noise(off, 50.0) is off


def test_the_tracker_learns_the_weight_from_each_start_frame():
    spec = synth.quick_scene("plain", n_frames=2)
    truth = synth.generate_truth(spec)
    frame = next(iter(synth.render_frames(spec, truth)))
    pose = {k: truth[0][k] for k in JOINT_NAMES}
    given = TrackerParams()
    tracker = FingerTracker(given)
    tracker.initialize(_noisy(frame, 10.0), pose, truth[0]["flex_sign"])
    assert tracker.noise_sigma > given.likelihood.noisy_above
    assert tracker.params.likelihood.w_tip == given.likelihood.w_tip_noisy
    # a later start on a clean frame goes back to the given settings
    tracker.initialize(frame, pose, truth[0]["flex_sign"])
    assert tracker.noise_sigma < given.likelihood.noisy_above
    assert tracker.params is given

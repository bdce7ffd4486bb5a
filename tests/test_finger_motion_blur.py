"""The finger's look blurred by its own motion (fingermouse.motion_blur)."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fingermouse import likelihood as lk
from fingermouse import motion_blur as mb
from fingermouse.geometry import JOINT_NAMES
from fingermouse.model import PartTemplate, state_from_segment
from fingermouse.params import LikelihoodParams
from fingermouse.tracker import FingerTracker, TrackerParams

LENGTH = 60.0


def _bar(shift: float = 0.0, blur: float = 0.0, h: int = 100, w: int = 160) -> np.ndarray:
    """A bright horizontal bar (rows 40-55 + shift), box-blurred over ``blur`` px down."""
    rows = np.arange(h, dtype=float)[:, None]
    taps = np.linspace(-0.5, 0.5, 41) * blur if blur > 0 else np.zeros(1)
    col = np.mean([(rows >= 40 + shift + d) & (rows < 56 + shift + d) for d in taps], axis=0)
    img = np.zeros((h, w))
    img[:, 40:100] = col
    return img * 200.0


def _maps(lum: np.ndarray) -> np.ndarray:
    gy, gx = np.gradient(lum)
    skin = lum / 200.0
    return np.stack([gx, gy, skin, lum], axis=-1).astype(np.float32)


def _setup():
    part = PartTemplate("proximal", LENGTH, 16.0, 16.0)
    pts = lk.PartSamplePoints.for_part(part, is_tip=False)
    state = state_from_segment(np.array([40.0, 47.5]), np.array([100.0, 47.5]))
    still = _maps(_bar())
    ref = lk.appearance_reference(still[:, :, 3], state, pts.app_q, 0.0, 0.0)
    sharp = mb.Look.sharp([pts], [ref], 10.0)
    source = mb.Source(still[:, :, 3].copy(), 0.0, 0.0, state[None, :])
    return pts, state, sharp, source


def test_a_still_or_slow_finger_keeps_the_sharp_look():
    pts, state, sharp, source = _setup()
    for motion, exposure in ((np.zeros(6), 0.5), (np.r_[0, 0, 0, 0, 0, 3.0], 0.5),
                             (np.r_[0, 0, 0, 0, 0, 40.0], 0.0)):  # fmt: skip
        look = mb.look_for(sharp, 10.0, source, state[None], motion[None], exposure, 2.0)
        assert look is sharp
    assert_allclose(sharp.packed_g_half, [10.0])


def test_the_blurred_look_spreads_edges_along_the_motion_only():
    """A part moving 12 px a frame across its axis, exposure 0.5: its sides
    blur by 6 px (the part's edge half-saturation falls to 2/sqrt(40) of the
    sharp one), the outside points move out by 3 px, a faster one no lower
    than MIN_EDGE_FACTOR, and a motion along the axis leaves the sides sharp."""
    pts, state, sharp, source = _setup()
    across = np.r_[0, 0, 0, 0, 0, 12.0]
    look = mb.look_for(sharp, 10.0, source, state[None], across[None], 0.5, 2.0)
    assert look is not sharp and look.blur_px == pytest.approx(6.0)
    assert look.g_half[0] == pytest.approx(10.0 * 2.0 / np.sqrt(4.0 + 36.0))
    moved = (look.points[0].out_q - pts.out_q)[:, 1] * LENGTH
    assert_allclose(np.abs(moved), 3.0)
    fast, _ = mb.edge_factors(state, 4 * across, pts, 0.5)
    assert_allclose(fast, mb.MIN_EDGE_FACTOR)
    assert np.all(np.sign(moved) == np.sign(pts.out_q[:, 1]))
    along = np.r_[0, 0, 0, 0, 20.0, 0]
    factor, blur = mb.edge_factors(state, along, pts, 0.5)
    assert_allclose(blur, 0.0, atol=1e-9) and assert_allclose(factor, 1.0)


def test_the_blurred_reference_is_the_learned_one_when_still_and_smoother_when_moving():
    pts, state, sharp, source = _setup()
    still = mb.blurred_reference(source, 0, state, np.zeros(6), pts.app_q, 0.5)
    assert_allclose(still, sharp.app_ref[0], atol=1e-12)
    moving = mb.blurred_reference(source, 0, state, np.r_[0, 0, 0, 0, 0, 30.0], pts.app_q, 0.5)
    assert np.linalg.norm(moving) == pytest.approx(1.0)
    assert not np.allclose(moving, still)


def test_a_blurred_bar_scores_higher_against_the_blurred_look():
    """The true state of a bar smeared over 12 px by its motion scores closer
    to the still bar's score against the blurred look than against the sharp one."""
    pts, state, sharp, source = _setup()
    prm = LikelihoodParams()
    feats = lk.Features(_maps(_bar(blur=12.0)), np.zeros((1, 1, 3), np.uint8), 0, 0)
    look = mb.look_for(sharp, 10.0, source, state[None], np.r_[0, 0, 0, 0, 0, 24.0][None],
                       0.5, 2.0)  # fmt: skip

    def score(lk_: mb.Look, f: lk.Features) -> float:
        return float(lk.part_log_likelihood(state[None], lk_.points[0], lk_.app_ref[0], f,
                                            lk_.g_half[0], LENGTH, prm)[0])  # fmt: skip

    still = score(sharp, lk.Features(_maps(_bar()), feats.ycrcb, 0, 0))
    assert score(sharp, feats) < 0.85 * still
    assert score(look, feats) > score(sharp, feats) + 0.1 * still


def test_the_tracker_with_blur_off_scores_with_the_sharp_look_and_with_it_on_runs():
    from fingermouse import synth

    spec = synth.quick_scene("fast_blur", n_frames=20)  # (it moves from frame 10)
    truth = synth.generate_truth(spec)
    frames = list(synth.render_frames(spec, truth))
    for exposure in (0.0, 0.5):
        tr = FingerTracker(TrackerParams.from_flat({"blur_exposure": exposure}))
        tr.initialize(frames[0], {k: truth[0][k] for k in JOINT_NAMES}, truth[0]["flex_sign"])
        blurred = []
        for f, t in zip(frames[1:], truth[1:], strict=True):
            state = tr.update(f, t["t"])
            tr.settle()
            blurred.append(tr._look is not tr._sharp)
            assert np.all(np.isfinite(state.points))
        assert any(blurred) == (exposure > 0)

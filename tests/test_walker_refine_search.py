"""The edge refinement's grid search in one kernel (walker.hwta._kernels.chain_grid_search)
against its NumPy twin, and the outline cost on turns beyond one period."""

from __future__ import annotations

import numpy as np
import pytest

from walker.hwta import _kernels as k


def _chain(seed: int, n_pts: int = 40):
    rng = np.random.default_rng(seed)
    h, w = 60, 50
    dist = rng.uniform(0, 6, (h, w)).astype(np.float32)
    phase = rng.uniform(0, np.pi, (h, w)).astype(np.float32)
    xy = rng.uniform(5, 45, (n_pts, 2))
    orient = rng.uniform(0, np.pi, n_pts)
    seg = rng.integers(0, 3, n_pts).astype(np.int64)
    pivots = np.array([[25.0, 20.0], [27.0, 32.0], [26.0, 44.0]])
    signs = np.array([1.0, -1.0, 1.0])
    return xy, orient, seg, pivots, signs, dist, phase


@pytest.mark.parametrize("turn_sign", [1.0, -1.0])
@pytest.mark.parametrize("fine_step", [0.0, 2.0])
def test_chain_grid_search_matches_numpy_twin(turn_sign, fine_step):
    for seed in range(4):
        xy, orient, seg, pivots, signs, dist, phase = _chain(seed)
        counts = np.array([7, 7, 5], dtype=np.int64)
        axes = np.zeros((3, 7))
        for j, c in enumerate(counts):
            axes[j, :c] = 4.0 * np.arange(-(c // 2), c // 2 + 1, dtype=float)
        args = (xy, orient, seg, pivots, signs, turn_sign, axes, counts, fine_step, dist, phase)
        best, cost = k.chain_grid_search(*args, 4.0, 0.5)
        best_ref, cost_ref = k.chain_grid_search_ref(*args, 4.0, 0.5)
        np.testing.assert_array_equal(best, best_ref)
        assert cost == pytest.approx(cost_ref, abs=1e-9)


def test_chain_grid_search_one_angle_and_ties():
    # the trunk's one angle; a flat cost map: every point ties, the first wins (np.argmin)
    xy, orient, seg, pivots, signs, dist, phase = _chain(9)
    flat = np.full_like(dist, 10.0)
    axes = np.array([[-4.0, -2.0, 0.0, 2.0, 4.0]])
    counts = np.array([5], dtype=np.int64)
    args = (xy, orient, np.zeros_like(seg), pivots[:1], signs[:1], 1.0, axes, counts, 2.0)
    best, cost = k.chain_grid_search(*args, flat, phase, 4.0, 0.5)
    best_ref, cost_ref = k.chain_grid_search_ref(*args, flat, phase, 4.0, 0.5)
    np.testing.assert_array_equal(best, [-6.0])
    np.testing.assert_array_equal(best_ref, [-6.0])
    assert cost == cost_ref == pytest.approx(16.0)


def test_chain_grid_cost_beyond_one_period():
    # turns of up to 400 degrees: the orientations leave [-pi, 2 pi) (the kernel's % branch)
    xy, orient, seg, pivots, signs, dist, phase = _chain(3)
    counts = np.array([5, 3, 3], dtype=np.int64)
    axes = np.zeros((3, 5))
    axes[0] = np.deg2rad([-400.0, -190.0, 0.0, 185.0, 400.0])
    axes[1, :3] = np.deg2rad([-200.0, 0.0, 200.0])
    axes[2, :3] = np.deg2rad([-90.0, 0.0, 90.0])
    for turn_sign in (1.0, -1.0):
        args = (xy, orient, seg, pivots, signs, turn_sign, axes, counts, dist, phase, 4.0, 0.5)
        np.testing.assert_allclose(
            k.chain_grid_cost(*args), k.chain_grid_cost_ref(*args), atol=1e-9
        )


def test_limb_median_is_numpys():
    from walker.hwta.limbs import _median

    rng = np.random.default_rng(2)
    for n in [*range(1, 40), 1499, 1500]:
        a = np.abs(rng.standard_t(3, n))
        if n % 3 == 0:
            a = np.round(a, 1)  # ties
        assert _median(a) == float(np.median(a))
    assert np.isnan(_median(np.array([1.0, np.nan, 2.0])))

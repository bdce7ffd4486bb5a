"""walker._series: the shared running statistics of the capture stages."""

import numpy as np
import pytest

from walker._series import interp_missing, running_median, shifted_running_mean


def _naive_shifted_mean(x, window):
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    half = max(int(round(window / 2)), 0)
    if n == 0 or half == 0:
        return x.copy()
    width = min(2 * half + 1, n)
    out = np.empty_like(x)
    for i in range(n):
        lo = min(max(i - half, 0), n - width)
        out[i] = x[lo : lo + width].mean(axis=0)
    return out


@pytest.mark.parametrize("window", [0.4, 1.0, 3.0, 7.2, 36.0, 500.0])
@pytest.mark.parametrize("shape", [(0,), (1,), (40,), (40, 2)])
def test_shifted_running_mean_against_a_loop(window, shape):
    x = np.random.default_rng(4).normal(size=shape)
    got = shifted_running_mean(x, window)
    assert got.shape == x.shape
    np.testing.assert_allclose(got, _naive_shifted_mean(x, window), rtol=0, atol=1e-12)


def test_shifted_running_mean_keeps_whole_windows():
    # a period-5 wave over 5-frame windows averages to its mean everywhere, ends included
    x = np.tile([1.0, 3.0, 1.0, -1.0, 1.0], 8)
    np.testing.assert_allclose(shifted_running_mean(x, 4.0), 1.0)


def test_shifted_running_mean_is_the_old_scale_and_offset_formulas():
    """Bit-exact with the two copies it replaced (capture.scale_correction on (N,),
    hwta.placement_correction on (N, 2))."""
    rng = np.random.default_rng(5)
    sc, off, half = rng.normal(1.0, 0.02, 90), rng.normal(0.0, 1.0, (90, 2)), 18
    n, width = 90, 37
    lo = np.clip(np.arange(n) - half, 0, n - width)
    c1 = np.concatenate([[0.0], np.cumsum(sc)])
    c2 = np.cumsum(np.vstack([np.zeros((1, 2)), off]), axis=0)
    assert np.array_equal(shifted_running_mean(sc, 36.0), (c1[lo + width] - c1[lo]) / width)
    assert np.array_equal(shifted_running_mean(off, 36.0), (c2[lo + width] - c2[lo]) / width)


def test_running_median_and_interp_missing():
    np.testing.assert_array_equal(running_median(np.array([1.0, 9.0, 2.0, 3.0]), 3), [5, 2, 3, 2.5])
    known = np.array([False, True, False, True, False])
    vals = np.array([0.0, 2.0, 0.0, 4.0, 0.0])
    np.testing.assert_array_equal(interp_missing(vals, known), [2, 2, 3, 4, 4])
    np.testing.assert_array_equal(interp_missing(vals, np.zeros(5, bool)), vals)

"""The DIP-PIP coupling inside the annealing (``fingermouse._kernels.dip_band_log``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fingermouse import _kernels as k
from fingermouse import likelihood as lk
from fingermouse import lone_bend
from fingermouse.params import LikelihoodParams

# a straight finger along +x: proximal, middle and distal parts (a, b, c, d, x, y)
STRAIGHT = np.array([[40.0, 0, 0, 40, 0, 0], [25.0, 0, 0, 25, 40, 0], [20.0, 0, 0, 20, 65, 0]])


def _prm(flex_sign: int = 1, sigma: float = 4.0, first: int = 1) -> np.ndarray:
    lp = dataclasses.replace(
        LikelihoodParams(), dip_band_sigma_deg=sigma, dip_band_margin_deg=15.0,
        dip_band_first=first,
    )  # fmt: skip
    return lk.dip_band_prm(lp, flex_sign)


@pytest.mark.parametrize("flex_sign", [1, -1])
@pytest.mark.parametrize("first", [0, 1])
def test_kernel_matches_its_numpy_twin(flex_sign, first):
    rng = np.random.default_rng(4)
    mu = lone_bend.bent(STRAIGHT, STRAIGHT[1, 4:6], np.radians([35.0]), np.radians([10.0]))[0]
    for i in range(3):
        x = mu[i] + rng.normal(0.0, 8.0, (40, 6))
        got = k.dip_band_log(i, x, mu, _prm(flex_sign, first=first))
        want = k.dip_band_log_ref(i, x, mu, _prm(flex_sign, first=first))
        assert_allclose(got, want, atol=1e-9)
        if i < first:
            assert np.all(got == 0.0)
        else:
            assert np.any(got < 0.0)


@pytest.mark.parametrize("flex_sign", [1, -1])
def test_the_band_is_lone_bends_band(flex_sign):
    """Distal samples of a finger with its PIP at 20 deg: a DIP inside
    ``lone_bend.band`` costs nothing, 10 deg beyond its ends 0.5 (10 / 4)^2."""
    pip = np.radians([20.0]) * flex_sign
    lo, hi = lone_bend.band(20.0, (0.3, 1.2), 15.0)
    dips = np.array([lo + 0.5, (lo + hi) / 2, hi - 0.5, lo - 10.0, hi + 10.0])
    fingers = np.concatenate([
        lone_bend.bent(STRAIGHT, STRAIGHT[1, 4:6], np.radians([d]) * flex_sign, pip)
        for d in dips
    ])  # fmt: skip
    mu = fingers[1]
    got = k.dip_band_log(2, fingers[:, 2], mu, _prm(flex_sign))
    assert_allclose(got, [0.0, 0.0, 0.0, -0.5 * 2.5**2, -0.5 * 2.5**2], atol=1e-9)
    # the middle part's samples are judged with the distal part at its mean:
    # turning the middle part by the DIP's excess puts the DIP back in the band
    lone = fingers[4]
    turned = lone_bend.bent(lone, lone[1, 4:6], np.zeros(1), np.radians([10.0]) * flex_sign)[0]
    assert k.dip_band_log(1, turned[1:2], lone, _prm(flex_sign))[0] == pytest.approx(0.0)
    assert k.dip_band_log(1, lone[1:2], lone, _prm(flex_sign))[0] < -3.0


def test_off_by_default():
    assert LikelihoodParams().dip_band_sigma_deg == 0.0
    off = lk.dip_band_prm(LikelihoodParams(), 1)
    x = STRAIGHT + 5.0
    assert np.all(k.dip_band_log(2, x, STRAIGHT, off) == 0.0)

"""The finger likelihood kernel against its NumPy twin."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fingermouse import _kernels as k
from fingermouse.likelihood import PartSamplePoints
from fingermouse.model import PartTemplate, state_from_segment


def test_lookups_match_twin_and_are_zero_outside():
    """The kernels' bilinear lookups (a template point in K states at once)
    against the twin, with points outside the maps and NaN states."""
    rng = np.random.default_rng(0)
    img = rng.random((20, 30)).astype(np.float32)
    maps = np.stack([img, 2 * img, 3 * img, 4 * img], axis=-1)
    xs = np.concatenate([rng.uniform(-2, 32, 200), [3.0, -0.5, 28.999, 29.0, np.nan]])
    ys = np.concatenate([rng.uniform(-2, 22, 200), [4.0, 4.0, 18.5, 10.0, 3.0]])
    n = len(xs)
    st = np.zeros((6, n))
    st[0] = st[3] = 1.0
    st[4], st[5] = xs, ys  # template point (0, 0) lands on (x, y)
    fx, fy, ins = np.empty(n), np.empty(n), np.empty(n)
    idx = np.empty(n, np.uint64)
    row = np.uint64(4 * 30)
    k._project(st, 0.0, 0.0, n, 29.0, 19.0, row, fx, fy, ins, idx)
    flat = maps.reshape(-1)
    for c in range(4):
        got = [
            k._lerp(flat, idx[i] + np.uint64(c), row, np.uint64(4), fx[i], fy[i]) * ins[i]
            for i in range(n)
        ]
        assert_allclose(got, (c + 1) * k._bilinear_ref(img, xs, ys), rtol=1e-5, atol=1e-5)
    assert ins[-5] == 1.0 and ins[-4] == 0.0 and ins[-1] == 0.0
    assert np.all(idx[ins == 0] == 0)  # outside (or NaN): a safe cell, value 0


@pytest.mark.parametrize("is_tip", [False, True])
def test_part_likelihood_matches_twin(is_tip):
    rng = np.random.default_rng(1)
    h, w = 80, 120
    gx, gy, skin, lum = (rng.random((h, w)).astype(np.float32) * s for s in (20, 20, 1, 255))
    part = PartTemplate("middle", 40.0, 16.0, 14.0)
    pts = PartSamplePoints.for_part(part, is_tip)
    base = state_from_segment(np.array([30.0, 40.0]), np.array([70.0, 45.0]))
    samples = base + rng.normal(size=(64, 6)) * np.array([3, 3, 3, 3, 4, 4])
    samples[0, :4] = [1, 0, 0, -1]  # a reflection: impossible
    app_ref = rng.normal(size=len(pts.app_q))
    app_ref = (app_ref - app_ref.mean()) / np.linalg.norm(app_ref - app_ref.mean())
    maps = np.stack([gx, gy, skin, lum], axis=-1)
    args = (
        samples,
        pts.edge_q,
        pts.edge_side,
        pts.side_t,
        pts.in_q,
        pts.out_q,
        pts.app_q,
        app_ref,
        maps,
        10.0,
        5.0,
        8.0,
        12.0,
        12.0,
        8.0,
        8.0,
        pts.n_beyond,
        40.0,
        np.array([0.06, 0.08, 0.05]),
    )
    got = k.part_log_likelihood(*args)
    ref = k.part_log_likelihood_ref(*args)
    assert got[0] == -np.inf and ref[0] == -np.inf
    assert_allclose(got[1:], ref[1:], rtol=1e-5, atol=1e-5)


def test_likelihood_peaks_on_a_planted_bar():
    """A bright skin bar on a dark background: the true state scores higher
    than shifted and rotated ones."""
    h, w = 100, 160
    lum = np.zeros((h, w), np.float32)
    lum[40:56, 40:100] = 200.0
    skin = (lum > 0).astype(np.float32)
    gy, gx = np.gradient(lum.astype(np.float64))
    part = PartTemplate("proximal", 60.0, 16.0, 16.0)
    pts = PartSamplePoints.for_part(part, is_tip=False)
    truth = state_from_segment(np.array([40.0, 47.5]), np.array([100.0, 47.5]))
    shifted = truth + np.array([0, 0, 0, 0, 0, 6.0])
    rotated = state_from_segment(np.array([40.0, 47.5]), np.array([99.0, 58.0]))
    ref = np.zeros(len(pts.app_q))
    maps = np.stack([gx, gy, skin, lum], axis=-1).astype(np.float32)
    args = (
        pts.edge_q,
        pts.edge_side,
        pts.side_t,
        pts.in_q,
        pts.out_q,
        pts.app_q,
        ref,
        maps,
        0.0,
        0.0,
        10.0,
        12.0,
        12.0,
        0.0,
        0.0,
        0,
        60.0,
        np.array([0.06, 0.08, 0.05]),
    )
    scores = k.part_log_likelihood(np.array([truth, shifted, rotated]), *args)
    assert scores[0] > scores[1] + 2
    assert scores[0] > scores[2] + 2


@pytest.mark.parametrize("shape", [(2, 2), (3, 7), (61, 83)])
def test_feature_maps_match_twin(shape):
    rng = np.random.default_rng(4)
    ycrcb = rng.integers(0, 256, size=shape + (3,), dtype=np.uint8)
    lut = rng.random((256, 256)).astype(np.float32)
    got, want = k.feature_maps(ycrcb, lut), k.feature_maps_ref(ycrcb, lut)
    assert got.dtype == np.float32 and got.shape == shape + (4,)
    assert_allclose(got, want, rtol=0, atol=1e-4)


def test_shaped_covs_match_twin_and_are_positive_definite():
    rng = np.random.default_rng(7)
    states = np.concatenate([rng.normal(size=(4, 4)) * 30, rng.uniform(0, 600, (4, 2))], axis=1)
    args = (states, rng.uniform(0.05, 0.3, 4), 0.03, 0.015, rng.uniform(10, 40, 4))
    got = k.shaped_covs(*args)
    assert_allclose(got, k.shaped_covs_ref(*args), rtol=1e-12, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(got) > 0)
    assert_allclose(got, np.transpose(got, (0, 2, 1)))


def test_skin_lut_matches_twin():
    inv = np.linalg.inv(np.array([[30.0, 6.0], [6.0, 18.0]]))
    got = k.skin_lut(150.2, 110.7, inv, 0.125)
    want = k.skin_lut_ref(150.2, 110.7, inv, 0.125)
    assert got.dtype == np.float32 and got.shape == (256, 256)
    assert_allclose(got, want, rtol=1e-6, atol=1e-7)
    assert got[150, 111] > 0.99 and got[0, 255] == 0.0


def test_joint_limits_match_twin_and_penalise_only_beyond_the_limits():
    """The joint-limit prior against its twin: zero within [lo, hi], a
    half-Gaussian beyond, on either side of a part (parent, child) and for
    either flexion side."""
    rng = np.random.default_rng(1)
    phi = rng.uniform(-np.pi, np.pi, 64)
    s = np.zeros((64, 6))
    s[:, 0], s[:, 2] = 50 * np.cos(phi), 50 * np.sin(phi)  # the part's axis (a11, a21)
    s[:, 1], s[:, 3] = -s[:, 2], s[:, 0]
    ref = np.array([[1.0, 0.0], [1.0, 0.0]])
    lo, hi = np.radians(-15.0), np.radians(110.0)
    for sign in (1.0, -1.0):
        for on in ([1.0, 0.0], [0.0, 1.0], [1.0, 1.0]):
            prm = np.array([sign, lo, hi, 1.0 / np.radians(4.0)])
            got = k.joint_limits_log(s, ref, np.array(on), prm)
            assert_allclose(got, k.joint_limits_log_ref(s, ref, np.array(on), prm), atol=1e-9)
    # from the parent's axis (x) to the part's: flexion sign * phi
    prm = np.array([1.0, lo, hi, 1.0 / np.radians(4.0)])
    got = k.joint_limits_log(s, ref, np.array([1.0, 0.0]), prm)
    inside = (phi >= lo) & (phi <= hi)
    assert np.all(got[inside] == 0.0)
    beyond = np.where(phi < lo, lo - phi, phi - hi)[~inside]
    assert_allclose(got[~inside], -0.5 * (beyond / np.radians(4.0)) ** 2, rtol=1e-9)


def test_joint_limits_on_the_dip_only_leave_the_pip_free():
    """``JointLimits.of_states(..., first_joint=1)``: the middle part is
    limited only towards its child (the DIP), the distal part from its
    parent; the proximal part, whose only joint is the PIP, not at all.
    ``first_joint=0`` limits both joints, as before."""
    from fingermouse.likelihood import JointLimits

    states = np.array([[40.0, 0, 0, 40, 0, 0], [25.0, 0, 0, 25, 40, 0], [20.0, 0, 0, 20, 65, 0]])
    both = JointLimits.of_states(states, 1, (-15.0, 110.0), 4.0)
    dip = JointLimits.of_states(states, 1, (-15.0, 110.0), 4.0, first_joint=1)
    assert np.array_equal(both.on, [[0, 1], [1, 1], [1, 0]])
    assert np.array_equal(dip.on, [[0, 0], [0, 1], [1, 0]])
    assert np.array_equal(both.ref, dip.ref) and np.array_equal(both.prm, dip.prm)


def test_flow_steps_match_twin_bit_for_bit():
    """The tracker's flow glue (``flow_steps``) against its NumPy twin: random
    starts, forward and backward results with some points lost or off by
    more than 2 px; too few points passing gives False."""
    rng = np.random.default_rng(3)
    for trial in range(200):
        n_parts, per = 3, 5
        n = n_parts * per
        local = rng.uniform(0, 200, (n, 2)).astype(np.float32)
        new = (local + rng.normal(0, 3, (n, 2)).astype(np.float32))[:, None, :]
        back = (local + rng.normal(0, 1.5, (n, 2)).astype(np.float32))[:, None, :]
        status = (rng.uniform(size=(n, 1)) > 0.2 * (trial % 5)).astype(np.uint8)
        status_b = (rng.uniform(size=(n, 1)) > 0.1).astype(np.uint8)
        got, want = np.full((n_parts, 6), 7.0), np.full((n_parts, 6), 7.0)
        ok = k.flow_steps(local, new, status, back, status_b, n_parts, got)
        ok_ref = k.flow_steps_ref(local, new, status, back, status_b, n_parts, want)
        assert ok == ok_ref
        assert np.array_equal(got, want)
    lost = np.zeros((15, 1), np.uint8)
    out = np.full((3, 6), 7.0)
    assert not k.flow_steps(local, new, lost, back, status_b, 3, out)
    assert np.all(out == 7.0)


def test_keep_in_bounds_and_ends_roi_match_twins_bit_for_bit():
    rng = np.random.default_rng(4)
    lengths = np.array([40.0, 25.0, 20.0])
    for trial in range(300):
        est = rng.standard_normal((3, 6)) * rng.uniform(1, 400)
        est[:, 4:] += rng.uniform(-100, 700, 2)
        if trial % 7 == 0:
            est[rng.integers(3), rng.integers(6)] = np.nan if trial % 2 else np.inf
        prev = rng.standard_normal((3, 6)) * 30
        got, want = est.copy(), est.copy()
        k.keep_in_bounds(got, prev, 640.0, 480.0, 50.0, lengths)
        k.keep_in_bounds_ref(want, prev, 640.0, 480.0, 50.0, lengths)
        assert np.array_equal(got, want, equal_nan=True)
        for predict in (False, True):
            roi = k.ends_roi(got, prev, predict, 30.5, 480, 640)
            assert roi == k.ends_roi_ref(got, prev, predict, 30.5, 480, 640)
            assert all(type(v) is int for v in roi)

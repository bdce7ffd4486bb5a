"""Each numba kernel against its NumPy twin, plus the resampling registry."""

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from svmap import _kernels as k
from svmap.resampling import resample, schemes


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def _log_w(rng, n):
    return k.normalize_log_weights_ref(rng.normal(size=n) * 3)


@pytest.mark.parametrize("d", [1, 2, 6])
def test_kde_logpdf(rng, d):
    x = rng.normal(size=(40, d))
    c = rng.normal(size=(30, d))
    v = rng.uniform(0.2, 2.0, size=d)
    lw = _log_w(rng, 30)
    # exp_neg's polynomial is good to 3e-10 relative
    assert_allclose(k.kde_logpdf(x, c, lw, v), k.kde_logpdf_ref(x, c, lw, v), rtol=1e-9)


def test_exp_neg_matches_exp_on_its_range():
    x = np.concatenate([-np.linspace(0.0, 40.0, 40001), [-1e-300, -39.999999]])
    got = np.array([k.exp_neg(v) for v in x])
    assert_allclose(got, np.exp(x), rtol=5e-10)
    assert k.exp_neg(-40.0000001) == 0.0
    assert k.exp_neg(-np.inf) == 0.0


def test_kde_logpdf_is_a_normalised_density(rng):
    c = rng.normal(size=(5, 1))
    lw = _log_w(rng, 5)
    grid = np.linspace(-12, 12, 20001)[:, None]
    dens = np.exp(k.kde_logpdf(grid, c, lw, np.array([0.7])))
    assert np.sum(dens) * (grid[1, 0] - grid[0, 0]) == pytest.approx(1.0, abs=1e-6)


def test_normalize_log_weights(rng):
    lw = rng.normal(size=50) * 10 - 500
    out = k.normalize_log_weights(lw)
    assert_allclose(out, k.normalize_log_weights_ref(lw), rtol=1e-12)
    assert np.exp(out).sum() == pytest.approx(1.0)
    all_impossible = np.full(4, -np.inf)
    assert_allclose(k.normalize_log_weights(all_impossible), np.log(np.full(4, 0.25)))
    assert_allclose(k.normalize_log_weights_ref(all_impossible), np.log(np.full(4, 0.25)))


def test_weighted_moments(rng):
    x = rng.normal(size=(50, 3))
    lw = _log_w(rng, 50)
    assert_allclose(k.weighted_mean(x, lw), k.weighted_mean_ref(x, lw), rtol=1e-12)
    m, c = k.weighted_mean_cov(x, lw)
    m_ref, c_ref = k.weighted_mean_cov_ref(x, lw)
    assert_allclose(m, m_ref, rtol=1e-12)
    assert_allclose(c, c_ref, rtol=1e-10, atol=1e-14)
    w = np.exp(lw)
    assert_allclose(c, np.cov(x.T, aweights=w, bias=True), rtol=1e-10)
    assert k.effective_sample_size(lw) == pytest.approx(k.effective_sample_size_ref(lw))


def test_inverse_cdf_matches_twin(rng):
    lw = _log_w(rng, 30)
    u = np.sort(rng.random(100))
    assert_array_equal(k.inverse_cdf(u, lw), k.inverse_cdf_ref(u, lw))


def test_joint_points_and_rbf(rng):
    x = rng.normal(size=(20, 6))
    a = rng.normal(size=(2, 6))
    b = rng.normal(size=2)
    assert_allclose(k.joint_points(x, a, b), k.joint_points_ref(x, a, b), rtol=1e-12)
    mean = rng.normal(size=2)
    args = (x, a, b, mean, 0.37, 0.8)
    assert_allclose(
        k.gaussian_rbf_expected_log(*args), k.gaussian_rbf_expected_log_ref(*args), rtol=1e-12
    )
    args = (
        x,
        a,
        b,
        rng.normal(size=(2, 4)),
        rng.normal(size=2),
        rng.normal(size=4),
        rng.uniform(0.1, 1, size=4),
        0.8,
    )
    assert_allclose(
        k.gaussian_rbf_expected_log_gaussian(*args),
        k.gaussian_rbf_expected_log_gaussian_ref(*args),
        rtol=1e-12,
    )
    x1 = rng.normal(size=(15, 4))
    a1 = rng.normal(size=(2, 4))
    b1 = rng.normal(size=2)
    args = (x, a, b, x1, a1, b1, 0.8)
    assert_allclose(
        k.gaussian_rbf_log_matrix(*args), k.gaussian_rbf_log_matrix_ref(*args), rtol=1e-12
    )


@pytest.mark.parametrize("scheme", schemes())
def test_resampling_schemes_are_unbiased_and_reproducible(scheme):
    lw = np.log(np.array([0.1, 0.2, 0.3, 0.4]))
    counts = np.zeros(4)
    rng = np.random.default_rng(5)
    for _ in range(2000):
        counts += np.bincount(resample(scheme, lw, 10, rng), minlength=4)
    assert_allclose(counts / counts.sum(), np.exp(lw), atol=0.01)
    a = resample(scheme, lw, 10, np.random.default_rng(9))
    b = resample(scheme, lw, 10, np.random.default_rng(9))
    assert_array_equal(a, b)


def test_unknown_scheme_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown resampling scheme"):
        resample("nope", np.zeros(2), 2, np.random.default_rng(0))


def _gaussian_forest(rng, d=3, r=2):
    """Five nodes in two trees (1 joined to 0, 2 and 3; 4 alone) with random
    Gaussian joint potentials, particle sets and log-likelihoods."""
    from svmap.model import GaussianJointPotential, MarkovNetwork, Node, RandomWalk

    def flat(x, z):
        return np.zeros(len(x))

    nodes = [Node(f"n{i}", d, flat, RandomWalk([1.0] * d)) for i in range(5)]
    net = MarkovNetwork(nodes)
    for i, j in ((1, 0), (1, 2), (3, 1)):  # edges in both orientations
        pot = GaussianJointPotential(
            rng.normal(size=(r, d)), rng.normal(size=r), rng.normal(size=(r, d)),
            rng.normal(size=r), float(rng.uniform(0.5, 2.0)),
        )  # fmt: skip
        net.add_edge(i, j, pot)
    particles = rng.normal(size=(5, 20, d))
    log_lik = rng.normal(size=(5, 20)) * 2
    log_lik[2, 3] = -np.inf
    return net, particles, log_lik


def test_gaussian_mean_field_matches_twin_and_svmap(rng):
    from svmap.inference import MFMC

    net, particles, log_lik = _gaussian_forest(rng)
    edges = net.gaussian_edge_arrays()
    start = np.array([_log_w(rng, 20) for _ in range(5)])
    got, want = start.copy(), start.copy()
    k.gaussian_mean_field(particles, log_lik, got, *edges, 3)
    k.gaussian_mean_field_ref(particles, log_lik, want, *edges, 3)
    assert_allclose(got, want, atol=1e-10)
    # svmap's own sweep over the potentials' methods
    mf = MFMC(net, np.random.default_rng(0), n_samples=20)
    log_w = [w.copy() for w in start]
    for _ in range(3):
        mf._mean_field_sweep(list(particles), log_w, list(log_lik))
    assert_allclose(got, np.array(log_w), atol=1e-10)
    assert not np.allclose(got, start)


def test_forest_max_product_matches_twin_and_svmap(rng):
    from svmap.inference import particle_max_product

    net, particles, unary = _gaussian_forest(rng)
    unary[0, 5] = np.nan
    forest = net.forest_order()
    assert sorted(forest[0]) == list(range(5)) and forest[1][0] == -1 and forest[1][4] == -1
    edges = net.gaussian_edge_arrays()[1:]
    got = k.forest_max_product(particles, unary, forest, *edges)
    want = k.forest_max_product_ref(particles, unary, forest, *edges)
    assert_array_equal(got, want)
    assert_array_equal(got, particle_max_product(net, list(particles), list(unary)))

    # it is the joint optimum: no single node's change improves the objective
    clean = np.where(np.isnan(unary), -np.inf, unary)

    def objective(best):
        total = sum(clean[i, b] for i, b in enumerate(best))
        for e in net.edges:
            total += e.potential.log_psi(particles[e.i, best[e.i]], particles[e.j, best[e.j]])[0]
        return total

    base = objective(got)
    for i in range(5):
        for kk in range(20):
            alt = got.copy()
            alt[i] = kk
            assert objective(alt) <= base + 1e-12


def test_triangular_flags(rng):
    low = np.tril(rng.normal(size=(5, 5))) + 5 * np.eye(5)
    cases = [
        low,
        low.T,
        np.diag([1.0, 2.0]),
        np.diag([1.0, 0.0]),
        np.array([[1.0, 0], [np.nan, 1]]),
    ]
    for f in cases:
        assert k.triangular_flags(f) == k.triangular_flags_ref(f)
    assert k.triangular_flags(low) == (True, True, False)
    assert k.triangular_flags(low.T)[0] is False
    assert k.triangular_flags(np.diag([1.0, 2.0])) == (True, True, True)


def test_kde_pair_log_sums_equal_two_kde_sums(rng):
    d, n_c = 6, 40
    centres = rng.normal(size=(n_c, d)) * 2
    lw = _log_w(rng, n_c)
    lw[3] = -np.inf
    c0, g = rng.normal(size=d), rng.normal(size=d) * 0.7
    offsets_t = np.ascontiguousarray((c0 - centres).T)
    base = lw - 0.5 * np.sum((c0 - centres) ** 2, axis=1)
    got = k.kde_pair_log_sums(offsets_t, base, g, np.empty(n_c), np.empty(n_c))
    terms = np.empty(n_c)
    ct = np.ascontiguousarray(centres.T)
    want = [k.kde_log_sum(z, ct, lw, np.ones(d), terms) for z in (c0 + g, c0 - g)]
    assert_allclose(got, want, rtol=1e-12)
    assert_allclose(k.kde_pair_log_sums_ref(offsets_t, base, g), want, rtol=1e-12)
    # no centre with weight: both sums are log 0, not NaN
    none = np.full(n_c, -np.inf)
    assert k.kde_pair_log_sums(offsets_t, none, g, np.empty(n_c), np.empty(n_c)) == (
        -np.inf,
        -np.inf,
    )

"""SV-MAP's annealing sweep as svmap kernels: each against its NumPy twin and
against svmap's own objects, the schedule defined once, and the sharing of the
same kernels by ``svmap.SVMAP`` and the finger's fused step."""

import inspect

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from svmap import _kernels as k
from svmap import schedules
from svmap.model import GaussianJointPotential, MarkovNetwork, Node, RandomWalk


@pytest.fixture
def rng():
    return np.random.default_rng(2024)


def test_the_schedule_is_defined_once():
    t_max = np.array([4.0, 0.3, 7.0])
    temps = schedules.hyperbolic_temperatures(t_max, 6)
    assert len(temps) == 6
    for m, t in enumerate(temps, start=1):
        assert_array_equal(t, t_max / m)
        assert k.hyperbolic_temperature(7.0, m) == 7.0 / m
        # a factor of T_max scaled by the kernels' factor scale is one of T_m
        assert_allclose((np.sqrt(t_max) * k.hyperbolic_factor_scale(m)) ** 2, t, rtol=1e-15)
    with pytest.raises(ValueError):
        schedules.hyperbolic_temperatures(t_max, 0)


@pytest.mark.parametrize("antithetic", [True, False])
def test_annealing_samples_match_twin(rng, antithetic):
    d, h = 6, 25
    mu = rng.normal(size=d)
    f = np.tril(rng.normal(size=(d, d))) + 3 * np.eye(d)
    e = rng.standard_normal((h, d))
    k_n = 2 * h if antithetic else h
    x, step, factor = np.empty((k_n, d)), np.empty((h, d)), np.empty((d, d))
    k.annealing_samples(mu, f, 3, e, antithetic, x, step, factor)
    want_x, want_step = k.annealing_samples_ref(mu, f, 3, e, antithetic)
    assert_allclose(x, want_x, atol=1e-12)
    assert_allclose(step, want_step, atol=1e-12)
    assert_allclose(factor @ factor.T, f @ f.T / 3, rtol=1e-12)
    if antithetic:  # mirrored pairs about mu
        assert_allclose(x[:h] + x[h:], np.broadcast_to(2 * mu, (h, d)), atol=1e-12)


def _prior(rng, n=3, d=6, n_centres=40):
    centres = rng.normal(size=(n, n_centres, d))
    log_w = np.array([k.normalize_log_weights_ref(rng.normal(size=n_centres)) for _ in range(n)])
    whiten = np.array(
        [np.linalg.inv(np.tril(rng.normal(size=(d, d))) + 3 * np.eye(d)) for _ in range(n)]
    )
    log_norm = rng.normal(size=n)
    return np.ascontiguousarray(centres.transpose(0, 2, 1)), log_w, whiten, log_norm


def _scratch(d, n_centres):
    return (
        np.empty(d), np.empty(d), np.ones(d), np.empty((d, n_centres)), np.empty(n_centres),
        np.empty(n_centres), np.empty(n_centres),
    )  # fmt: skip


@pytest.mark.parametrize("antithetic", [True, False])
def test_add_kde_prior_matches_twin_and_kde_logpdf(rng, antithetic):
    centres_t, log_w, whiten, log_norm = _prior(rng)
    n, d, n_centres = centres_t.shape
    h = 10
    mu = rng.normal(size=(n, d))
    step = 0.5 * rng.normal(size=(h, d))
    i = 1
    x = np.concatenate([mu[i] + step, mu[i] - step]) if antithetic else mu[i] + step
    k_n = x.shape[0]
    ll = rng.normal(size=k_n)
    lw = np.empty(k_n)
    args = (i, ll, x, k_n, mu, step, antithetic, whiten, centres_t, log_w, log_norm)
    k.add_kde_prior(*args, lw, _scratch(d, n_centres))
    want = k.add_kde_prior_ref(*args)
    assert_allclose(lw, want, atol=1e-9)
    # the whitened prior is the kernel density with covariance B B^T, B = W^-1
    b = np.linalg.inv(whiten[i])
    direct = k.kde_logpdf_ref(x @ whiten[i].T, centres_t[i].T, log_w[i], np.ones(d))
    assert_allclose(lw, ll + direct + 0.5 * d * np.log(2 * np.pi) + log_norm[i], atol=1e-9)
    assert np.isfinite(b).all()


def test_gaussian_edges_expected_log_matches_twin_and_the_potentials(rng):
    d = 6
    nodes = [
        Node(f"n{i}", d, lambda x, z: np.zeros(len(x)), RandomWalk(np.ones(d))) for i in range(3)
    ]
    net = MarkovNetwork(nodes)
    for i, j in ((0, 1), (2, 1)):
        a0, a1 = rng.normal(size=(2, d)), rng.normal(size=(2, d))
        net.add_edge(i, j, GaussianJointPotential(a0, rng.normal(size=2), a1, np.zeros(2), 1.3))
    edges = net.gaussian_edge_arrays()
    mu = rng.normal(size=(3, d))
    t_diag = rng.uniform(0.1, 2.0, size=(3, d))
    x = rng.normal(size=(30, d))
    m = 4
    for i in range(3):
        lw = rng.normal(size=30)
        got, want = lw.copy(), lw.copy()
        k.gaussian_edges_expected_log(i, x, 30, mu, t_diag, m, *edges, got, np.empty(2))
        k.gaussian_edges_expected_log_ref(i, x, 30, mu, t_diag, m, *edges, want)
        assert_allclose(got, want, atol=1e-10)
        sigma2 = [t[m - 1] for t in (schedules.hyperbolic_temperatures(v, 6) for v in t_diag)]
        objects = lw.copy()
        for j, side, pot in net.neighbours(i):
            objects += pot.expected_log_gaussian(side, x, mu[j], sigma2[j])
        assert_allclose(got, objects, atol=1e-10)


def test_annealed_mean_matches_twin_and_keeps_mu_without_support(rng):
    d, k_n = 6, 40
    x = rng.normal(size=(k_n, d))
    lw = rng.normal(size=k_n) * 3
    lw[5] = -np.inf
    got_mu, want_mu = np.zeros(d), np.zeros(d)
    got_x, want_x = np.zeros((k_n, d)), np.zeros((k_n, d))
    got_lw, want_lw = np.zeros(k_n), np.zeros(k_n)
    a, b = lw.copy(), lw.copy()
    assert k.annealed_mean(a, x, k_n, got_mu, got_x, got_lw, np.empty(k_n))
    assert k.annealed_mean_ref(b, x, k_n, want_mu, want_x, want_lw)
    assert_allclose(got_mu, want_mu, atol=1e-12)
    assert_allclose(got_lw, want_lw, atol=1e-12)
    assert_array_equal(got_x, x)
    assert_allclose(got_mu, k.weighted_mean_ref(x, k.normalize_log_weights_ref(lw)), atol=1e-12)
    # no support: nothing changes
    mu = rng.normal(size=d)
    keep = mu.copy()
    dead = np.full(k_n, -np.inf)
    assert not k.annealed_mean(dead, x, k_n, mu, got_x, got_lw, np.empty(k_n))
    assert not k.annealed_mean_ref(dead.copy(), x, k_n, keep.copy(), want_x, want_lw)
    assert_array_equal(mu, keep)


def test_max_product_start_matches_twin(rng):
    from svmap.inference import particle_max_product

    d, n, k_p = 6, 3, 20
    nodes = [
        Node(f"n{i}", d, lambda x, z: np.zeros(len(x)), RandomWalk(np.ones(d))) for i in range(n)
    ]
    net = MarkovNetwork(nodes)
    for i in range(n - 1):
        a = rng.normal(size=(2, d))
        net.add_edge(i, i + 1, GaussianJointPotential(a, np.zeros(2), a, np.zeros(2), 2.0))
    particles = rng.normal(size=(n, k_p, d))
    log_lik = rng.normal(size=(n, k_p))
    unary = log_lik + rng.normal(size=(n, k_p))
    edges, forest = net.gaussian_edge_arrays(), net.forest_order()
    got_mu, want_mu = np.zeros((n, d)), np.zeros((n, d))
    got_w, want_w = np.zeros((n, k_p)), np.zeros((n, k_p))
    k.max_product_start(particles, log_lik, unary, edges, forest, 3, got_mu, got_w)
    k.max_product_start_ref(particles, log_lik, unary, edges, forest, 3, want_mu, want_w)
    assert_allclose(got_w, want_w, atol=1e-10)
    assert_array_equal(got_mu, want_mu)
    best = particle_max_product(net, list(particles), list(unary))
    assert_array_equal(got_mu, [particles[i, b] for i, b in enumerate(best)])


def test_svmap_and_the_fused_finger_step_use_the_same_sweep_and_schedule(monkeypatch):
    """The finger's fused kernel is composed of svmap's sweep kernels (the very
    same objects, inlined) and its NumPy twin of their twins; SVMAP's own loop
    takes its temperatures from the one schedule (spied on here). That the
    loop and the fused kernel give the same frame is tests/test_finger_fused.py."""
    import fingermouse._kernels as fk
    from svmap.inference import SVMAP

    shared = ("annealing_samples", "add_kde_prior", "gaussian_edges_expected_log",
              "annealed_mean", "max_product_start", "kde_prior_log")  # fmt: skip
    source = inspect.getsource(fk.anneal_parts.py_func)
    twin = inspect.getsource(k.fused_anneal_ref)
    assert "sk.fused_anneal_ref(" in inspect.getsource(fk.anneal_parts_ref)
    for name in shared:
        assert getattr(fk, name) is getattr(k, name)
        assert f"{name}(" in source and f"{name}_ref(" in twin
    assert "hyperbolic_temperature(" in inspect.getsource(k.gaussian_edges_expected_log.py_func)
    assert "hyperbolic_factor_scale(" in inspect.getsource(k.annealing_samples.py_func)
    calls = []
    real = schedules.hyperbolic_temperatures

    def spy(t_max, steps):
        calls.append(steps)
        return real(t_max, steps)

    monkeypatch.setattr(schedules, "hyperbolic_temperatures", spy)

    def bowl(i):
        return lambda x, z: -0.5 * np.sum((x - z[i]) ** 2, axis=1)

    nodes = [Node(f"n{i}", 2, bowl(i), RandomWalk([1.0, 1.0])) for i in range(2)]
    net = MarkovNetwork(nodes)
    net.add_edge(0, 1, GaussianJointPotential(np.eye(2), np.zeros(2), np.eye(2), np.zeros(2), 1.0))
    eng = SVMAP(net, np.random.default_rng(0), t_max=[[1.0, 1.0]] * 2, n_samples=10, steps=3)
    eng.initialize([np.zeros(2), np.zeros(2)])
    eng.step([np.ones(2), -np.ones(2)])
    assert calls == [3, 3]  # one schedule per node

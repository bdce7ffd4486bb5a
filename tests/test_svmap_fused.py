"""SVMAP's fused-annealer hook: an annealer given the whole of steps 2 and 3
as arrays (``AnnealingProblem``) gives what SVMAP's own loops give."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from svmap import _kernels as k
from svmap.inference import SVMAP, AnnealingResult
from svmap.model import GaussianJointPotential, MarkovNetwork, Node, RandomWalk


def _network():
    rng = np.random.default_rng(5)

    def log_likelihood(i):
        return lambda x, z: -0.5 * np.sum((x - z[i]) ** 2, axis=1)

    nodes = [Node(f"n{i}", 2, log_likelihood(i), RandomWalk([2.0, 1.5])) for i in range(3)]
    net = MarkovNetwork(nodes)
    for i, j in ((0, 1), (2, 1)):
        net.add_edge(
            i, j, GaussianJointPotential(np.eye(2), rng.normal(size=2), np.eye(2), np.zeros(2), 0.8)
        )
    return net


def numpy_annealer(net):
    """Steps 2 and 3 of SVMAP written out with the kernels' NumPy twins."""
    edges = net.gaussian_edge_arrays()
    forest = net.forest_order()

    def anneal(p, z):
        n, d = p.mu.shape

        def prior(i, x):
            z_white = x @ p.prior_whiten[i].T
            white = k.kde_logpdf_ref(z_white, p.prior_centres[i], p.prior_log_w[i], np.ones(d))
            return white + p.prior_log_norm[i] + 0.5 * d * np.log(2 * np.pi)

        x_p = p.particles
        ll = np.array([net.nodes[i].log_likelihood(x_p[i], z) for i in range(n)])
        log_w = np.array([k.normalize_log_weights_ref(v) for v in ll])
        k.gaussian_mean_field_ref(x_p, ll, log_w, *edges, p.unconstrained_iterations)
        unary = np.array([ll[i] + prior(i, x_p[i]) for i in range(n)])
        best = k.forest_max_product_ref(x_p, unary, forest, *edges[1:])
        mu = np.array([x_p[i, best[i]] for i in range(n)])
        trace, s = [mu.copy()], 0
        k_n = 2 * p.draws.shape[2]
        samples, weights = np.zeros((n, k_n, d)), np.zeros((n, k_n))
        for m, n_sw in enumerate(p.sweeps, start=1):
            for _ in range(n_sw):
                for i in range(n):
                    e = np.concatenate([p.draws[s, i], -p.draws[s, i]])
                    x = mu[i] + e @ (p.t_factor[i] / np.sqrt(m)).T
                    lw = net.nodes[i].log_likelihood(x, z) + prior(i, x)
                    for j, side, pot in net.neighbours(i):
                        lw = lw + pot.expected_log_gaussian(side, x, mu[j], p.t_diag[j] / m)
                    lw = k.normalize_log_weights_ref(lw)
                    mu[i] = np.exp(lw) @ x
                    samples[i], weights[i] = x, lw
                trace.append(mu.copy())
                s += 1
        ll_mu = np.array([net.nodes[i].log_likelihood(mu[i : i + 1], z)[0] for i in range(n)])
        updated = np.ones(n, bool)
        return AnnealingResult(mu, samples, weights, updated, np.array(trace), log_w, ll_mu)

    return anneal


@pytest.mark.parametrize("carry", ["annealed", "unconstrained", "mixed"])
def test_fused_annealer_equals_svmap_loops(carry):
    net = _network()
    plain = SVMAP(net, np.random.default_rng(3), t_max=[[1.0, 1.0]] * 3, carry=carry)
    fused = SVMAP(
        net,
        np.random.default_rng(3),
        t_max=[[1.0, 1.0]] * 3,
        carry=carry,
        annealer=numpy_annealer(net),
        fused_unconstrained=True,
    )
    for engine in (plain, fused):
        engine.initialize([np.zeros(2)] * 3, [np.ones(2)] * 3)
    for t in range(8):
        z = [np.array([np.cos(t / 3) + i, np.sin(t / 4) - i]) for i in range(3)]
        a, b = plain.step(z), fused.step(z)
        assert_allclose(np.array(b.estimates), np.array(a.estimates), atol=1e-9)
        assert_allclose(b.log_likelihoods, a.log_likelihoods, atol=1e-9)
        assert_allclose(np.array(fused.trace), np.array(plain.trace), atol=1e-9)
        for pb, fb in zip(plain.beliefs, fused.beliefs, strict=True):
            assert_allclose(fb.particles, pb.particles, atol=1e-9)
            assert_allclose(fb.log_weights, pb.log_weights, atol=1e-9)


def test_fused_unconstrained_needs_an_annealer_that_runs_step_2():
    net = _network()
    with pytest.raises(ValueError, match="annealer"):
        SVMAP(net, np.random.default_rng(0), t_max=[[1.0, 1.0]] * 3, fused_unconstrained=True)
    with pytest.raises(ValueError, match="max_product"):
        SVMAP(
            net,
            np.random.default_rng(0),
            t_max=[[1.0, 1.0]] * 3,
            init="mean",
            annealer=numpy_annealer(net),
            fused_unconstrained=True,
        )

    def annealing_only(p, z):
        out = numpy_annealer(net)(p, z)
        return AnnealingResult(out.mu, out.samples, out.log_w, out.updated, out.trace)

    engine = SVMAP(
        net,
        np.random.default_rng(0),
        t_max=[[1.0, 1.0]] * 3,
        annealer=annealing_only,
        fused_unconstrained=True,
    )
    engine.initialize([np.zeros(2)] * 3)
    with pytest.raises(TypeError, match="step 2"):
        engine.step([np.zeros(2)] * 3)


@pytest.mark.parametrize("fused", [False, True])
def test_drawing_ahead_changes_no_step(fused):
    """``draw_ahead()`` between steps (what a service does while it waits for
    a frame) takes the next step's random numbers in the order the step
    would: the steps are exactly those of an engine that never draws ahead."""
    net = _network()
    kw = dict(annealer=numpy_annealer(net), fused_unconstrained=True) if fused else {}
    lazy, eager = (SVMAP(net, np.random.default_rng(4), t_max=[[1.0, 1.0]] * 3, **kw) for _ in "ab")
    for engine in (lazy, eager):
        engine.initialize([np.zeros(2)] * 3, [np.ones(2)] * 3)
    for t in range(5):
        z = [np.array([np.cos(t / 3) + i, np.sin(t / 4) - i]) for i in range(3)]
        eager.draw_ahead()
        eager.draw_ahead()  # a second call draws nothing more
        a, b = lazy.step(z), eager.step(z)
        assert np.array_equal(np.array(a.estimates), np.array(b.estimates))
    assert lazy.rng.bit_generator.state == eager.rng.bit_generator.state


def test_set_t_max_all_equals_setting_each_node():
    """One batched call sets what a call per node sets, and refuses a stack of
    the wrong shape or a matrix that is not positive definite."""
    net = _network()
    each, batch = (SVMAP(net, np.random.default_rng(1), t_max=[[1.0, 1.0]] * 3) for _ in "ab")
    rng = np.random.default_rng(2)
    a = rng.normal(size=(3, 2, 2))
    stack = a @ a.transpose(0, 2, 1) + 0.5 * np.eye(2)
    for i in range(3):
        each.set_t_max(i, stack[i])
    batch.set_t_max_all(stack)
    for i in range(3):
        assert np.array_equal(each.t_max[i], batch.t_max[i])
        assert np.array_equal(each._t_factor[i], batch._t_factor[i])
    with pytest.raises(ValueError, match="must be"):
        batch.set_t_max_all(stack[:2])
    bad = stack.copy()
    bad[1] = -np.eye(2)
    with pytest.raises(ValueError, match="positive definite"):
        batch.set_t_max_all(bad)


@pytest.mark.parametrize("carry", ["annealed", "unconstrained", "mixed"])
def test_stacked_fused_step_equals_the_general_path(carry):
    """The fused step's stacked arrays (all nodes with as many prior centres)
    give, bit for bit, what the general per-node path gives."""
    net = _network()
    kw = dict(t_max=[[1.0, 1.0]] * 3, carry=carry, fused_unconstrained=True)
    stacked = SVMAP(net, np.random.default_rng(6), annealer=numpy_annealer(net), **kw)
    general = SVMAP(net, np.random.default_rng(6), annealer=numpy_annealer(net), **kw)
    general._stacked = False
    for engine in (stacked, general):
        engine.initialize([np.zeros(2)] * 3, [np.ones(2)] * 3)
    for t in range(6):
        z = [np.array([np.cos(t / 3) + i, np.sin(t / 4) - i]) for i in range(3)]
        a, b = stacked.step(z), general.step(z)
        assert np.array_equal(np.array(a.estimates), np.array(b.estimates))
        assert np.array_equal(a.log_likelihoods, b.log_likelihoods)
        for pa, pb in zip(stacked.beliefs, general.beliefs, strict=True):
            assert np.array_equal(pa.particles, pb.particles)
            assert np.array_equal(pa.log_weights, pb.log_weights)

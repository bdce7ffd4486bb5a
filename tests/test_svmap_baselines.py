"""Each engine does what its paper says; reproducibility; clear errors."""

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from svmap.inference import MFMC, SVMAP, MiCT, particle_max_product
from svmap.model import (
    CallablePotential,
    ConstantVelocity,
    GaussianJointPotential,
    MarkovNetwork,
    MixtureDynamics,
    Node,
    RandomWalk,
    unscented_points,
)


def gaussian_ll(i):
    return lambda x, z: -0.5 * np.sum((x - z[i]) ** 2, axis=1)


def chain(n=3, potential_sigma=1.0, with_edges=True, dynamics=None):
    nodes = [Node(f"n{i}", 2, gaussian_ll(i), dynamics or RandomWalk([1.0, 1.0])) for i in range(n)]
    net = MarkovNetwork(nodes)
    if with_edges:
        for i in range(n - 1):
            net.add_edge(
                i,
                i + 1,
                GaussianJointPotential(
                    np.eye(2), [1.0, 0.0], np.eye(2), [0.0, 0.0], potential_sigma
                ),
            )
    return net


def obs(t, n=3):
    return [np.array([i + 0.1 * t, 0.05 * t]) for i in range(n)]


@pytest.mark.parametrize("cls", [SVMAP, MFMC, MiCT])
def test_runs_are_reproducible_from_a_seed(cls):
    def run(seed):
        kw = {"t_max": [[1.0, 1.0]] * 3} if cls is SVMAP else {}
        engine = cls(chain(), np.random.default_rng(seed), **kw)
        engine.initialize([np.zeros(2)] * 3)
        return np.array([r.estimates for r in engine.run(obs(t) for t in range(5))])

    assert_array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


def test_mict_ignores_potentials():
    """Same seed, with and without (strong) potentials: identical estimates."""
    results = []
    for with_edges in (True, False):
        engine = MiCT(chain(potential_sigma=0.1, with_edges=with_edges), np.random.default_rng(2))
        engine.initialize([np.zeros(2)] * 3)
        results.append([r.estimates for r in engine.run(obs(t) for t in range(8))])
    assert_array_equal(np.array(results[0]), np.array(results[1]))


def test_potentials_do_change_mfmc_and_svmap():
    for cls in (MFMC, SVMAP):
        out = []
        for with_edges in (True, False):
            kw = {"t_max": [[1.0, 1.0]] * 3} if cls is SVMAP else {}
            engine = cls(
                chain(potential_sigma=0.3, with_edges=with_edges), np.random.default_rng(2), **kw
            )
            engine.initialize([np.zeros(2)] * 3)
            out.append(np.array(engine.step(obs(0)).estimates))
        assert np.max(np.abs(out[0] - out[1])) > 0.1


def test_mfmc_weights_satisfy_the_mean_field_fixed_point():
    engine = MFMC(chain(potential_sigma=0.8), np.random.default_rng(0), iterations=30)
    engine.initialize([np.zeros(2)] * 3)
    engine.step(obs(0))
    assert engine.fixed_point_residual(obs(0)) < 1e-9
    short = MFMC(chain(potential_sigma=0.8), np.random.default_rng(0), iterations=1)
    short.initialize([np.zeros(2)] * 3)
    short.step(obs(0))
    assert short.fixed_point_residual(obs(0)) > 1e-4


def test_svmap_annealing_schedule_follows_the_paper():
    engine = SVMAP(chain(), np.random.default_rng(0), t_max=[[8.0, 0.6]] * 3)
    assert engine.iterations == [6, 3, 3, 3, 3, 3]
    engine.initialize([np.zeros(2)] * 3)
    engine.step(obs(0))
    assert len(engine.trace) == 1 + 6 + 5 * 3
    assert engine.n_samples == 50


def test_constant_velocity_follows_a_moving_target():
    """A target moving 2 px/frame with weak observations: constant velocity
    dynamics lag less than a random walk of the same noise."""

    def track(dynamics):
        net = MarkovNetwork([Node("a", 1, lambda x, z: -0.5 * (x[:, 0] - z) ** 2 / 4.0, dynamics)])
        engine = SVMAP(net, np.random.default_rng(1), t_max=[[1.0]])
        engine.initialize([np.zeros(1)], [np.ones(1) * 0.1])
        est = [engine.step(2.0 * t).estimates[0][0] for t in range(1, 40)]
        return np.mean(np.abs(np.array(est[-10:]) - 2.0 * np.arange(30, 40)))

    lag_cv = track(ConstantVelocity([0.5]))
    lag_rw = track(RandomWalk([0.5]))
    assert lag_cv < 0.5 * lag_rw


def test_callable_potential_matches_gaussian_potential():
    """The generic path (O(K L) particle expectation, unscented Gaussian
    expectation) agrees with the closed form of the joint-point potential."""
    rng = np.random.default_rng(0)
    gp = GaussianJointPotential(np.eye(2), [1.0, 0.0], np.eye(2), [0.0, 0.0], 0.7)
    cp = CallablePotential(lambda a, b: gp.log_psi_matrix(0, a, b))
    x = rng.normal(size=(10, 2))
    other = rng.normal(size=(20, 2))
    lw = np.log(np.full(20, 1 / 20))
    for side in (0, 1):
        assert_allclose(
            cp.expected_log_particles(side, x, other, lw),
            gp.expected_log_particles(side, x, other, lw),
            rtol=1e-10,
        )
        assert_allclose(
            cp.expected_log_gaussian(side, x, np.ones(2), np.array([0.3, 0.2])),
            gp.expected_log_gaussian(side, x, np.ones(2), np.array([0.3, 0.2])),
            rtol=1e-10,
        )


def test_unscented_points_match_moments():
    mean, var = np.array([1.0, -2.0, 0.5]), np.array([0.5, 2.0, 1.0])
    p, w = unscented_points(mean, var)
    assert w.sum() == pytest.approx(1.0)
    assert_allclose(w @ p, mean)
    assert_allclose(((p - mean) ** 2).T @ w, var)


def test_particle_max_product_is_exact_on_a_tree():
    """Brute force over all particle combinations of a 4-node star."""
    rng = np.random.default_rng(3)
    net = MarkovNetwork([Node(f"n{i}", 1, gaussian_ll(i), RandomWalk([1.0])) for i in range(4)])
    for j in (1, 2, 3):
        net.add_edge(0, j, GaussianJointPotential([[1.0]], [0.0], [[1.0]], [0.0], 0.8))
    parts = [rng.normal(size=(6, 1)) * 2 for _ in range(4)]
    unary = [rng.normal(size=6) for _ in range(4)]
    best = particle_max_product(net, parts, unary)

    def score(ks):
        s = sum(unary[i][k] for i, k in enumerate(ks))
        return s + sum(
            -((parts[0][ks[0], 0] - parts[j][ks[j], 0]) ** 2) / (2 * 0.64) for j in (1, 2, 3)
        )

    grid = np.stack(np.meshgrid(*[range(6)] * 4, indexing="ij"), -1).reshape(-1, 4)
    brute = max(grid, key=lambda ks: score(ks))
    assert score(best) == pytest.approx(score(brute))


def test_loopy_network_uses_icm_and_still_runs():
    net = chain(3)
    net.add_edge(2, 0, GaussianJointPotential(np.eye(2), [-2.0, 0.0], np.eye(2), [0.0, 0.0], 1.0))
    assert not net.is_forest()
    engine = SVMAP(net, np.random.default_rng(0), t_max=[[1.0, 1.0]] * 3)
    engine.initialize([np.zeros(2)] * 3)
    est = engine.step(obs(0)).estimates
    assert all(np.all(np.isfinite(e)) for e in est)


def test_clear_errors():
    with pytest.raises(RuntimeError, match="initialize"):
        MiCT(chain(), np.random.default_rng(0)).step(obs(0))
    with pytest.raises(TypeError, match="Generator"):
        MiCT(chain(), np.random.RandomState(0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="t_max"):
        SVMAP(chain(), np.random.default_rng(0), t_max=[[1.0, 1.0]])
    bad = MarkovNetwork([Node("a", 2, lambda x, z: np.zeros(3), RandomWalk([1.0, 1.0]))])
    engine = MiCT(bad, np.random.default_rng(0))
    engine.initialize([np.zeros(2)])
    with pytest.raises(ValueError, match="log-likelihood returned shape"):
        engine.step(None)
    with pytest.raises(ValueError, match="wrong dimension"):
        Node("a", 3, gaussian_ll(0), RandomWalk([1.0, 1.0]))
    with pytest.raises(ValueError, match="bad edge"):
        MarkovNetwork([Node("a", 1, gaussian_ll(0), RandomWalk([1.0]))]).add_edge(
            0, 0, GaussianJointPotential([[1.0]], [0.0], [[1.0]], [0.0], 1.0)
        )


def test_impossible_states_do_not_poison_the_estimate():
    """A likelihood that is -inf (or NaN) on half the space: estimates stay finite
    and inside the allowed half."""

    def half(x, z):
        out = -0.5 * (x[:, 0] - 1.0) ** 2
        out[x[:, 0] < 0] = -np.inf
        out[x[:, 0] > 5] = np.nan
        return out

    net = MarkovNetwork([Node("a", 1, half, RandomWalk([1.0]))])
    for cls in (SVMAP, MFMC, MiCT):
        kw = {"t_max": [[1.0]]} if cls is SVMAP else {}
        engine = cls(net, np.random.default_rng(0), **kw)
        engine.initialize([np.array([1.0])])
        est = engine.step(None).estimates[0][0]
        assert 0.0 <= est <= 5.0


def test_full_covariance_dynamics_prior_density_matches_direct_formula():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(3, 3))
    cov = a @ a.T + np.eye(3)
    net = MarkovNetwork([Node("a", 3, lambda x, z: np.zeros(len(x)), RandomWalk(cov=cov))])
    engine = SVMAP(net, rng, t_max=[[1.0, 1.0, 1.0]])
    engine.initialize([np.zeros(3)], [np.ones(3)])
    centres, lw = engine.beliefs[0].particles, engine.beliefs[0].log_weights
    x = rng.normal(size=(5, 3))
    d = x[:, None, :] - centres[None]
    maha = np.einsum("kli,ij,klj->kl", d, np.linalg.inv(cov), d)
    direct = np.log(np.sum(np.exp(lw)[None] * np.exp(-0.5 * maha), axis=1)) - 0.5 * np.log(
        np.linalg.det(2 * np.pi * cov)
    )
    assert_allclose(engine._prior_log_density(0, centres, lw)(x), direct, rtol=1e-10)
    # and its draws have that covariance
    draws = np.concatenate([engine._sample_prior(0, np.zeros_like(centres)) for _ in range(400)])
    assert_allclose(np.cov(draws.T), cov, atol=0.25 * np.max(np.abs(cov)))


def test_dynamics_need_exactly_one_noise_description():
    with pytest.raises(ValueError, match="exactly one"):
        RandomWalk()
    with pytest.raises(ValueError, match="positive definite"):
        RandomWalk(cov=-np.eye(2))


@pytest.mark.parametrize("carry", ["unconstrained", "annealed", "mixed"])
def test_svmap_carry_options(carry):
    engine = SVMAP(chain(), np.random.default_rng(0), t_max=[[1.0, 1.0]] * 3, carry=carry)
    engine.initialize([np.zeros(2)] * 3)
    est = engine.step(obs(0)).estimates
    for b, e in zip(engine.beliefs, est, strict=True):
        assert b.particles.shape[0] == (100 if carry == "mixed" else 50)
        assert np.exp(b.log_weights).sum() == pytest.approx(1.0)
        if carry == "annealed":  # the kept set is the last sweep around the MAP
            assert np.linalg.norm(np.exp(b.log_weights) @ b.particles - e) < 0.3
    with pytest.raises(ValueError, match="carry"):
        SVMAP(chain(), np.random.default_rng(0), t_max=[[1.0, 1.0]] * 3, carry="nope")


def test_random_walk_offset_and_mixture_dynamics():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(5, 2))
    drift = RandomWalk([1.0, 1.0], offset=np.array([3.0, -1.0]))
    assert_allclose(drift.predict(x, np.zeros(2)), x + [3.0, -1.0])
    with pytest.raises(ValueError, match="dimension"):
        RandomWalk([1.0, 1.0], offset=np.zeros(3))
    alt = MixtureDynamics([drift, ConstantVelocity([1.0, 1.0], damping=1.0)])
    assert_allclose(alt.predict(x, np.array([0.5, 0.5]))[0::2], x[0::2] + [3.0, -1.0])
    assert_allclose(alt.predict(x, np.array([0.5, 0.5]))[1::2], x[1::2] + 0.5)
    mix = MixtureDynamics([drift, ConstantVelocity([1.0, 1.0], damping=1.0)], alternate=False)
    centres = mix.predict(x, np.array([0.5, 0.5]))
    assert centres.shape == (10, 2)
    assert_allclose(centres[5:], x + 0.5)
    # the engine shares each particle's weight among its predictions
    net = MarkovNetwork([Node("a", 2, lambda s, z: -0.5 * np.sum(s**2, axis=1), mix)])
    engine = SVMAP(net, rng, t_max=[[1.0, 1.0]])
    engine.initialize([np.zeros(2)])
    lw = engine._centre_log_weights(0, mix.predict(engine.beliefs[0].particles, np.zeros(2)))
    assert lw.shape == (100,)
    assert np.exp(lw).sum() == pytest.approx(1.0)
    assert np.all(np.isfinite(engine.step(None).estimates[0]))


def test_dynamics_take_a_cholesky_factor_instead_of_a_covariance():
    cov = np.array([[4.0, 1.0], [1.0, 3.0]])
    from_cov = RandomWalk(cov=cov)
    from_factor = RandomWalk(factor=from_cov.noise_factor, offset=np.array([1.0, 2.0]))
    np.testing.assert_allclose(from_factor.noise_factor @ from_factor.noise_factor.T, cov)
    assert not from_factor.is_diagonal
    assert RandomWalk(factor=np.diag([1.0, 2.0])).is_diagonal
    for bad in (np.array([[1.0, 1.0], [0.0, 1.0]]), np.array([[-1.0, 0.0], [0.0, 1.0]])):
        with pytest.raises(ValueError):
            RandomWalk(factor=bad)
    with pytest.raises(ValueError):
        RandomWalk(cov=cov, factor=from_cov.noise_factor)
    with pytest.raises(ValueError):
        RandomWalk(cov=np.array([[1.0, 0.5], [0.0, 1.0]]))  # not symmetric


def test_mixture_shares_split_particles_and_weights():
    x = np.arange(12, dtype=float).reshape(6, 2)
    a = RandomWalk([1.0, 1.0], offset=np.array([100.0, 0.0]))
    b = RandomWalk([1.0, 1.0])
    # alternate: 2 of every 3 particles through a, 1 through b, in that pattern
    alt = MixtureDynamics([a, b], shares=[2, 1])
    out = alt.predict(x, np.zeros(2))
    assert_allclose(out[[0, 1, 3, 4]], x[[0, 1, 3, 4]] + [100.0, 0.0])
    assert_allclose(out[[2, 5]], x[[2, 5]])
    lw = np.log(np.full(6, 1 / 6))
    assert_allclose(alt.centre_log_weights(lw), lw)
    # every particle through both: copies weighted 2/3 and 1/3
    mix = MixtureDynamics([a, b], alternate=False, shares=[2, 1])
    assert mix.predict(x, np.zeros(2)).shape == (12, 2)
    w = np.exp(mix.centre_log_weights(lw))
    assert_allclose(w[:6].sum(), 2 / 3)
    assert_allclose(w[6:].sum(), 1 / 3)
    for bad in ([1], [1, 0], [2, -1]):
        with pytest.raises(ValueError, match="shares"):
            MixtureDynamics([a, b], shares=bad)

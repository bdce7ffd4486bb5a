"""Sequential inference on a Markov network of parts: SV-MAP, MFMC and MiCT.

All three share the network, the likelihood callbacks, the number of samples
per node and the prediction step, so that comparisons are fair. Each is a
small object: :meth:`initialize` once, then :meth:`step` per frame (or
:meth:`run` over a sequence). Every random draw comes from the
``numpy.random.Generator`` handed to the constructor.

State kept per node (:class:`NodeBelief`): a weighted particle set (the
unconstrained Q_i, log weights), the current estimate and the previous one
(whose difference is the velocity used by constant-velocity dynamics).

See ``docs/svmap.md`` for the mapping to the paper's equations.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from svmap import _kernels, resampling, schedules
from svmap.model import Dynamics, MarkovNetwork


@dataclass
class NodeBelief:
    """Per-node state carried from frame to frame.

    Attributes
    ----------
    particles : (K, d) ndarray
        Samples of the node's (unconstrained) distribution Q_i.
    log_weights : (K,) ndarray
        Their normalised log weights.
    estimate : (d,) ndarray
        The node's estimate (MAP for SV-MAP, weighted mean for MFMC/MiCT).
    previous_estimate : (d,) ndarray
        The estimate of the frame before (velocity = estimate - previous).
    """

    particles: np.ndarray
    log_weights: np.ndarray
    estimate: np.ndarray
    previous_estimate: np.ndarray


@dataclass
class FrameResult:
    """What :meth:`step` returns for one frame.

    Attributes
    ----------
    estimates : list of (d_i,) ndarray
        Per-node estimate.
    log_likelihoods : (n_nodes,) ndarray
        Each node's log-likelihood at its estimate (useful for confidence).
    ess : (n_nodes,) ndarray
        Effective sample size of each node's particle set after the frame.
    """

    estimates: list[np.ndarray]
    log_likelihoods: np.ndarray
    ess: np.ndarray


@dataclass(frozen=True)
class AnnealingProblem:
    """The annealing stage of one SV-MAP frame as plain arrays, for a fused
    kernel that runs all its sweeps in one call (see ``SVMAP(annealer=...)``).

    n nodes of equal dimension d, L prior centres each, S sweeps in all.

    Attributes
    ----------
    mu : (n, d) ndarray
        Where the annealing starts.
    prior_centres : (n, L, d) ndarray
        Kernel-density prior centres, whitened by ``prior_whiten``.
    prior_log_w : (n, L) ndarray
        Their normalised log weights.
    prior_whiten : (n, d, d) ndarray
        Inverse of each node's process-noise factor B (z = W x).
    prior_log_norm : (n,) ndarray
        ``-0.5 d log(2 pi) - log|det B|``: log p(x) = this + logsumexp(...).
    t_factor : (n, d, d) ndarray
        Factor F of T_max (Sigma_m = F F^T / m); draws are x = mu + F e / sqrt(m).
    t_diag : (n, d) ndarray
        diag(T_max): the variances the potentials' expectations use.
    sweeps : (M,) int ndarray
        Sweeps at annealing steps m = 1..M (S = sweeps.sum()).
    draws : (S, n, H, d) ndarray
        Standard normal draws per sweep and node; with ``antithetic`` the
        samples are mu +/- F e (K = 2H), else mu + F e (K = H).
    antithetic : bool
    particles : (n, K, d) ndarray or None
        With ``SVMAP(fused_unconstrained=True)``: the samples of the predicted
        priors; the annealer then also runs step 2 on them (their likelihoods,
        ``unconstrained_iterations`` mean-field sweeps) and starts the
        annealing at their max-product joint MAP, ignoring ``mu``.
    unconstrained_iterations : int
    """

    mu: np.ndarray
    prior_centres: np.ndarray
    prior_log_w: np.ndarray
    prior_whiten: np.ndarray
    prior_log_norm: np.ndarray
    t_factor: np.ndarray
    t_diag: np.ndarray
    sweeps: np.ndarray
    draws: np.ndarray
    antithetic: bool
    particles: np.ndarray | None = None
    unconstrained_iterations: int = 0


@dataclass(frozen=True)
class AnnealingResult:
    """What an annealer returns: final means (n, d), each node's last weighted
    samples (n, K, d) and log weights (n, K), whether each node was updated at
    all (n,) (a node whose samples all had zero weight keeps its start), and the
    means after every sweep (S + 1, n, d) (the first row is the start). When
    the annealer also ran step 2 (``AnnealingProblem.particles``), the
    particles' mean-field log weights (n, K); it may also give each node's
    log-likelihood at its final mean (n,), which saves evaluating it again."""

    mu: np.ndarray
    samples: np.ndarray
    log_w: np.ndarray
    updated: np.ndarray
    trace: np.ndarray
    particle_log_w: np.ndarray | None = None
    log_likelihood: np.ndarray | None = None


#: ``annealer(problem, observation) -> AnnealingResult``
Annealer = Any


class _SequentialInference:
    """Shared machinery: initialisation, prediction, likelihoods, mean field."""

    def __init__(
        self,
        network: MarkovNetwork,
        rng: np.random.Generator,
        n_samples: int = 50,
        resampling: str = "systematic",
    ) -> None:
        if n_samples < 2:
            raise ValueError("n_samples must be >= 2")
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator")
        self.network = network
        self.rng = rng
        self.n_samples = int(n_samples)
        self.resampling = resampling
        self.beliefs: list[NodeBelief] = []
        self.frame = -1
        #: the dynamics of the frame being stepped: the nodes' own, or those
        #: handed to :meth:`step` for that frame (:meth:`_begin_step`)
        self._frame_dynamics: list[Dynamics] = [node.dynamics for node in network.nodes]

    # -- set-up -------------------------------------------------------------

    def initialize(
        self, means: Sequence[np.ndarray], spreads: Sequence[np.ndarray] | None = None
    ) -> None:
        """Start from per-node Gaussians N(means[i], diag(spreads[i]^2)).

        ``spreads`` defaults to each node's process-noise std. A zero spread
        is allowed (all particles at the mean).
        """
        net = self.network
        if len(means) != len(net):
            raise ValueError(f"need {len(net)} means, got {len(means)}")
        self.beliefs = []
        for i, node in enumerate(net.nodes):
            mean = np.asarray(means[i], dtype=float).reshape(-1)
            if mean.shape != (node.dim,):
                raise ValueError(f"node {node.name!r}: mean must have shape ({node.dim},)")
            spread = (
                np.sqrt(node.dynamics.variances)
                if spreads is None
                else np.asarray(spreads[i], dtype=float).reshape(node.dim)
            )
            particles = mean + self.rng.standard_normal((self.n_samples, node.dim)) * spread
            log_w = np.full(self.n_samples, -np.log(self.n_samples))
            self.beliefs.append(NodeBelief(particles, log_w, mean.copy(), mean.copy()))
        self.frame = -1

    @property
    def estimates(self) -> list[np.ndarray]:
        """Current per-node estimates."""
        return [b.estimate for b in self.beliefs]

    def run(self, observations: Iterable[Any]) -> list[FrameResult]:
        """:meth:`step` over a sequence of observations."""
        return [self.step(z) for z in observations]

    def step(
        self, observation: Any, dynamics: Sequence[Dynamics] | None = None
    ) -> FrameResult:  # pragma: no cover - abstract
        """Track one frame.

        Parameters
        ----------
        observation : any
            Handed to the nodes' likelihoods.
        dynamics : sequence of Dynamics, optional
            This frame's prediction, one motion model per node (e.g. mixed
            with a measured image motion), used instead of the nodes' own
            for this frame only; each is checked like ``Node.dynamics``
            (``noise_factor`` of shape (d_i, d_i)). The network is not changed.
        """
        raise NotImplementedError

    # -- building blocks ------------------------------------------------------

    def _check_ready(self) -> None:
        if not self.beliefs:
            raise RuntimeError("call initialize() before step()")

    def _begin_step(self, dynamics: Sequence[Dynamics] | None) -> None:
        """Check that the engine is initialised and set this frame's dynamics
        (the nodes' own when ``dynamics`` is None)."""
        self._check_ready()
        nodes = self.network.nodes
        if dynamics is None:
            self._frame_dynamics = [node.dynamics for node in nodes]
            return
        dynamics = list(dynamics)
        if len(dynamics) != len(nodes):
            raise ValueError(f"need {len(nodes)} dynamics, one per node, got {len(dynamics)}")
        for node, dyn in zip(nodes, dynamics, strict=True):
            if not callable(getattr(dyn, "predict", None)):
                raise TypeError(f"node {node.name!r}: dynamics has no predict()")
            if np.shape(dyn.noise_factor) != (node.dim, node.dim):
                raise ValueError(f"node {node.name!r}: dynamics has wrong dimension")
        self._frame_dynamics = dynamics

    def _prior_centres(self, i: int) -> np.ndarray:
        """Last frame's particles of node i pushed through its dynamics (L, d)."""
        b = self.beliefs[i]
        velocity = b.estimate - b.previous_estimate
        return np.ascontiguousarray(self._frame_dynamics[i].predict(b.particles, velocity))

    def _centre_log_weights(self, i: int, centres: np.ndarray) -> np.ndarray:
        """Log weights of the prior's centres: the particles' own, shared among
        the predictions per particle of a mixture of dynamics."""
        log_w = self.beliefs[i].log_weights
        share = getattr(self._frame_dynamics[i], "centre_log_weights", None)
        out = log_w if share is None else share(log_w)
        if out.shape[0] != centres.shape[0]:
            raise ValueError(f"node {i}: {centres.shape[0]} centres for {out.shape[0]} weights")
        return out

    def _sample_prior(
        self, i: int, centres: np.ndarray, draws: tuple[np.ndarray, np.ndarray] | None = None
    ) -> np.ndarray:
        """K draws from the kernel-density prior sum_l w_l N(centres_l, B B^T);
        ``draws``: the resampling uniforms and standard normals to use
        (:meth:`_prior_draws`), drawn now when None."""
        factor = self._frame_dynamics[i].noise_factor
        log_w = self._centre_log_weights(i, centres)
        uniforms, normals = self._prior_draws(i) if draws is None else draws
        noise = normals @ factor.T
        return centres[resampling.ancestors(uniforms, log_w)] + noise

    def _prior_draws(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """The random numbers of one :meth:`_sample_prior` of node i."""
        uniforms = resampling.draw_uniforms(self.resampling, self.n_samples, self.rng)
        return uniforms, self.rng.standard_normal((self.n_samples, self.network.nodes[i].dim))

    def draw_ahead(self) -> None:
        """Draw the random numbers of the next :meth:`step` now, in the order
        it would: the step then uses them, and gives the result it would have
        given if nothing else draws from ``rng`` in between. A service calls
        this while it waits for the next frame, to take the drawing off the
        way from frame to result. A no-op here; SVMAP draws ahead."""

    def _whitened_prior(self, i: int, centres: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Node i's kernel-density prior in whitened coordinates z = W x, W = B^-1:
        (white centres (L, d), W (d, d), log|det B|)."""
        factor = self._frame_dynamics[i].noise_factor
        inv = np.linalg.inv(factor)
        log_det = float(np.sum(np.log(np.abs(np.diag(factor)))))
        return np.ascontiguousarray(centres @ inv.T), inv, log_det

    def _whitened_priors(
        self, centres: list[np.ndarray]
    ) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """:meth:`_whitened_prior` of every node, the inverses in one call when
        the nodes have one dimension."""
        factors = [dyn.noise_factor for dyn in self._frame_dynamics]
        if len({f.shape for f in factors}) != 1:
            return [self._whitened_prior(i, c) for i, c in enumerate(centres)]
        inv, log_det = _whitening(np.stack(factors))
        return [
            (np.ascontiguousarray(c @ w.T), w, float(ld))
            for c, w, ld in zip(centres, inv, log_det, strict=True)
        ]

    def _prior_log_density(
        self,
        i: int,
        centres: np.ndarray,
        log_w: np.ndarray,
        whitened: tuple[np.ndarray, np.ndarray, float] | None = None,
    ):
        """log p_i(x) of the kernel-density prior, as a function of x (K, d);
        ``whitened`` is :meth:`_whitened_prior`'s result when already made."""
        dyn = self._frame_dynamics[i]
        if getattr(dyn, "is_diagonal", True):
            variances = dyn.variances
            return lambda x: _kernels.kde_logpdf(x, centres, log_w, variances)
        # full covariance: whiten by the Cholesky factor, then a unit-variance KDE
        white_centres, inv, log_det = whitened or self._whitened_prior(i, centres)
        ones = np.ones(inv.shape[0])
        return lambda x: (
            _kernels.kde_logpdf(np.ascontiguousarray(x @ inv.T), white_centres, log_w, ones)
            - log_det
        )

    def _log_likelihood(self, i: int, x: np.ndarray, observation: Any) -> np.ndarray:
        node = self.network.nodes[i]
        out = np.asarray(node.log_likelihood(x, observation), dtype=float).reshape(-1)
        if out.shape != (x.shape[0],):
            raise ValueError(
                f"node {node.name!r}: log-likelihood returned shape {out.shape}, "
                f"expected ({x.shape[0]},)"
            )
        return np.where(np.isnan(out), -np.inf, out)

    def _mean_field_sweep(
        self, particles: list[np.ndarray], log_w: list[np.ndarray], log_lik: list[np.ndarray]
    ) -> None:
        """One Gauss-Seidel sweep of the mean-field fixed point (in place):
        log w_i = log phi_i + sum_j E_{Q_j}[log psi_ij]   (samples drawn from the prior,
        so the prior cancels from the importance weight)."""
        for i in range(len(particles)):
            total = log_lik[i].copy()
            for j, side, pot in self.network.neighbours(i):
                total += pot.expected_log_particles(side, particles[i], particles[j], log_w[j])
            log_w[i] = _kernels.normalize_log_weights(total)

    def _finish(
        self,
        particles: list[np.ndarray],
        log_w: list[np.ndarray],
        estimates: list[np.ndarray],
        observation: Any,
        log_likelihoods: np.ndarray | None = None,
    ) -> FrameResult:
        for i, b in enumerate(self.beliefs):
            b.previous_estimate = b.estimate
            b.estimate = estimates[i]
            b.particles = particles[i]
            b.log_weights = log_w[i]
        self.frame += 1
        if log_likelihoods is not None:  # already known (a fused annealer's)
            ll = np.asarray(log_likelihoods, dtype=float)
        else:
            ll = np.array(
                [
                    self._log_likelihood(i, e[None, :], observation)[0]
                    for i, e in enumerate(estimates)
                ]
            )
        ess = np.array([_kernels.effective_sample_size(w) for w in log_w])
        return FrameResult([e.copy() for e in estimates], ll, ess)


class MiCT(_SequentialInference):
    """Multiple independent CONDENSATION trackers (the paper's MiCT baseline).

    Each node runs its own particle filter: resample, predict, weight by its
    own likelihood. Potentials are ignored by construction. Estimate: the
    weighted mean.
    """

    def step(self, observation: Any, dynamics: Sequence[Dynamics] | None = None) -> FrameResult:
        self._begin_step(dynamics)
        particles, log_w, estimates = [], [], []
        for i in range(len(self.network)):
            x = self._sample_prior(i, self._prior_centres(i))
            w = _kernels.normalize_log_weights(self._log_likelihood(i, x, observation))
            particles.append(x)
            log_w.append(w)
            estimates.append(_kernels.weighted_mean(x, w))
        return self._finish(particles, log_w, estimates, observation)


class MFMC(_SequentialInference):
    """Sequential mean-field Monte Carlo (Wu, Hua & Yu, ICCV 2003).

    Collaborative particle filters: each node's particles are drawn from its
    predicted prior, then the weights are iterated to the mean-field fixed
    point ``w_i ∝ phi_i(z_i | x_i) exp(sum_j E_{Q_j}[log psi_ij(x_i, x_j)])``.
    Estimate: the weighted mean of each node.
    """

    def __init__(self, network, rng, n_samples=50, iterations=6, resampling="systematic"):
        super().__init__(network, rng, n_samples, resampling)
        if iterations < 1:
            raise ValueError("iterations must be >= 1")
        self.iterations = int(iterations)

    def step(self, observation: Any, dynamics: Sequence[Dynamics] | None = None) -> FrameResult:
        self._begin_step(dynamics)
        n = len(self.network)
        particles = [self._sample_prior(i, self._prior_centres(i)) for i in range(n)]
        log_lik = [self._log_likelihood(i, particles[i], observation) for i in range(n)]
        log_w = [_kernels.normalize_log_weights(ll) for ll in log_lik]
        for _ in range(self.iterations):
            self._mean_field_sweep(particles, log_w, log_lik)
        estimates = [_kernels.weighted_mean(x, w) for x, w in zip(particles, log_w, strict=True)]
        return self._finish(particles, log_w, estimates, observation)

    def fixed_point_residual(self, observation: Any) -> float:
        """Max |w - update(w)| of the current particle sets: how far the stored
        weights are from the mean-field fixed point (0 at convergence)."""
        n = len(self.network)
        particles = [b.particles for b in self.beliefs]
        log_w = [b.log_weights.copy() for b in self.beliefs]
        log_lik = [self._log_likelihood(i, particles[i], observation) for i in range(n)]
        before = [np.exp(w) for w in log_w]
        self._mean_field_sweep(particles, log_w, log_lik)
        return float(max(np.max(np.abs(np.exp(w) - b)) for w, b in zip(log_w, before, strict=True)))


class SVMAP(_SequentialInference):
    """Sequential variational MAP (Hua & Wu 2005, Fig. 3), Monte Carlo form.

    Per frame:

    1. predict: node i's prior is the kernel density of last frame's particles
       pushed through its dynamics;
    2. unconstrained mean field: ``unconstrained_iterations`` sweeps of the
       mean-field fixed point on particle sets drawn from the priors (as MFMC);
    3. anneal m = 1..M with Sigma_m = diag(T_max / m): each node draws
       ``n_samples`` around its mean mu_i, weights them by
       likelihood x predicted prior x exp(sum_j E_{N(x_j|mu_j, Sigma_m)} log psi),
       and moves mu_i to the weighted mean; ``first_iterations`` sweeps at
       m = 1 and ``later_iterations`` after;
    4. mu_i is the MAP estimate; the unconstrained particle sets are carried
       to the next frame.

    Where the annealing starts (``init``), the paper is loose; see docs/svmap.md:

    * ``"max_product"`` (default): the joint MAP over the unconstrained
      particles, i.e. the combination of one particle per node maximising
      sum_i [log phi_i + log prior_i] + sum_ij log psi_ij, found exactly by
      max-product on trees (iterated conditional modes on loopy networks);
    * ``"map_particle"``: each node's particle of highest mean-field posterior
      density, chosen node by node;
    * ``"mean"``: the weighted mean of Q_i. On a multi-modal posterior the mean
      sits between the modes, and annealing from there finds the wider mode.

    ``carry`` chooses the particle sets kept for the next frame: the
    unconstrained Q_i of step 2 (``"unconstrained"``, the paper's reading),
    the weighted samples of the last annealing sweep around the MAP
    (``"annealed"``), or both with half the mass each (``"mixed"``).

    ``annealer`` (optional) runs the whole annealing stage in one fused call
    (:class:`AnnealingProblem` in, :class:`AnnealingResult` out), e.g. a numba
    kernel that knows the likelihood; it must give what the loop here gives
    for the same draws. With ``fused_unconstrained=True`` it runs step 2 and
    the max-product start too (``AnnealingProblem.particles``).

    ``antithetic=True`` (default) draws the annealing samples in mirrored pairs
    mu +/- e. The weighted mean then has no first-order Monte Carlo error, which
    cuts the estimate's error on a Gaussian posterior about 75-fold at the same
    number of samples (tests/test_svmap_exact.py).
    """

    def __init__(
        self,
        network: MarkovNetwork,
        rng: np.random.Generator,
        t_max: Sequence[np.ndarray | Sequence[float]],
        n_samples: int = 50,
        steps: int = 6,
        first_iterations: int = 6,
        later_iterations: int = 3,
        unconstrained_iterations: int = 3,
        init: str = "max_product",
        antithetic: bool = True,
        carry: str = "unconstrained",
        resampling: str = "systematic",
        annealer: Annealer | None = None,
        fused_unconstrained: bool = False,
    ) -> None:
        super().__init__(network, rng, n_samples, resampling)
        #: optional fused kernel for the annealing stage (same result as the
        #: loop below for the same draws; tests compare them)
        self.annealer = annealer
        if annealer is not None and len({node.dim for node in network.nodes}) != 1:
            raise ValueError("a fused annealer needs nodes of equal dimension")
        #: the annealer also runs step 2 and the max-product start
        self.fused_unconstrained = bool(fused_unconstrained)
        if self.fused_unconstrained and (annealer is None or init != "max_product"):
            raise ValueError("fused_unconstrained needs an annealer and init='max_product'")
        if len(t_max) != len(network):
            raise ValueError("t_max needs one (d_i,) vector per node")
        self.t_max: list[np.ndarray] = []
        self._t_factor: list[np.ndarray] = []
        for i, t in enumerate(t_max):
            self.set_t_max(i, t, _append=True)
        if init not in ("max_product", "map_particle", "mean"):
            raise ValueError("init must be 'max_product', 'map_particle' or 'mean'")
        if carry not in ("unconstrained", "annealed", "mixed"):
            raise ValueError("carry must be 'unconstrained', 'annealed' or 'mixed'")
        self.carry = carry
        if antithetic and n_samples % 2:
            raise ValueError("antithetic sampling needs an even n_samples")
        self.steps = int(steps)
        self.iterations = schedules.iterations_per_step(steps, first_iterations, later_iterations)
        self.unconstrained_iterations = int(unconstrained_iterations)
        self.init = init
        self.antithetic = antithetic
        #: the annealing trajectory of the last frame: the start and the means
        #: after every sweep, one row of per-node means each (with a fused
        #: annealer the (S + 1, n, d) array it returned)
        self.trace: list[list[np.ndarray]] | np.ndarray = []
        #: the next step's random numbers when drawn ahead (:meth:`draw_ahead`)
        self._ahead: tuple[list[tuple[np.ndarray, np.ndarray]], Any] | None = None
        #: take :meth:`_step_stacked` when it applies (False: the general path)
        self._stacked = True

    def draw_ahead(self) -> None:
        if self._ahead is None:
            self._ahead = self._step_draws()

    def _step_draws(self) -> tuple[list[tuple[np.ndarray, np.ndarray]], Any]:
        """Every random number of one step, in the order the step uses them:
        each node's prior sample, then the annealing draws."""
        prior = [self._prior_draws(i) for i in range(len(self.network))]
        return prior, self._annealing_draws()

    def set_t_max(self, i: int, t_max: np.ndarray | Sequence[float], _append: bool = False) -> None:
        """Set node i's T_max: a (d,) vector (Sigma = diag(T / m), the paper's
        form) or a (d, d) positive-definite matrix C (Sigma = C / m), which
        shapes the annealing like the posterior, e.g. wide in rotation and
        narrow in shear. It may change between frames."""
        d = self.network.nodes[i].dim
        t = np.asarray(t_max, dtype=float)
        if t.ndim == 2:
            if t.shape != (d, d):
                raise ValueError(f"t_max matrix of node {i} must be ({d}, {d})")
            try:
                factor = np.linalg.cholesky(t)
            except np.linalg.LinAlgError:
                raise ValueError("t_max matrix must be positive definite") from None
            diag = np.diag(t).copy()
        else:
            diag = np.broadcast_to(t, (d,)).copy()
            if np.any(diag <= 0):
                raise ValueError("t_max must be positive")
            factor = np.diag(np.sqrt(diag))
        if _append:
            self.t_max.append(diag)
            self._t_factor.append(factor)
        else:
            self.t_max[i] = diag
            self._t_factor[i] = factor

    def set_t_max_all(self, t_max: np.ndarray) -> None:
        """:meth:`set_t_max` of every node at once from an (n, d, d) stack of
        positive-definite matrices (all nodes of one dimension d), with one
        batched Cholesky factorisation."""
        t = np.asarray(t_max, dtype=float)
        n = len(self.network)
        d = self.network.nodes[0].dim
        if t.shape != (n, d, d) or any(node.dim != d for node in self.network.nodes):
            raise ValueError(f"t_max stack must be ({n}, {d}, {d}) for {n} nodes of dimension {d}")
        try:
            factors = np.linalg.cholesky(t)
        except np.linalg.LinAlgError:
            raise ValueError("t_max matrix must be positive definite") from None
        diags = np.diagonal(t, axis1=1, axis2=2).copy()
        self.t_max = list(diags)
        self._t_factor = list(factors)

    def _annealing_draws(self) -> list[list[np.ndarray]] | np.ndarray:
        """Standard normal draws of every sweep and node, (H, d_i) each (H = K/2
        with antithetic pairs): one (S, n, H, d) array when all nodes have the
        same dimension."""
        h = self.n_samples // 2 if self.antithetic else self.n_samples
        n_sweeps = int(sum(self.iterations))
        dims = [node.dim for node in self.network.nodes]
        if len(set(dims)) == 1:
            return self.rng.standard_normal((n_sweeps, len(dims), h, dims[0]))
        return [[self.rng.standard_normal((h, d)) for d in dims] for _ in range(n_sweeps)]

    def _samples(self, e: np.ndarray, mu: np.ndarray, factor: np.ndarray) -> np.ndarray:
        """Annealing samples around mu from standard normal draws e (H, d)."""
        if self.antithetic:
            e = np.concatenate([e, -e])
        return mu + e @ factor.T

    def step(self, observation: Any, dynamics: Sequence[Dynamics] | None = None) -> FrameResult:
        self._begin_step(dynamics)
        n = len(self.network)
        # 1. predict
        centres = [self._prior_centres(i) for i in range(n)]
        if self.fused_unconstrained and self._stacked and len({c.shape for c in centres}) == 1:
            return self._step_stacked(centres, observation)
        # the whitened priors, made once: the fused annealer needs them all, the
        # prior densities those of full-covariance dynamics
        if self.annealer is not None:
            whitened: list[tuple[np.ndarray, np.ndarray, float] | None] = list(
                self._whitened_priors(centres)
            )
        else:
            whitened = [
                None if getattr(dyn, "is_diagonal", True) else self._whitened_prior(i, centres[i])
                for i, dyn in enumerate(self._frame_dynamics)
            ]
        # 2. unconstrained mean field on samples of the predicted priors
        (prior_draws, draws), self._ahead = self._ahead or self._step_draws(), None
        particles = [self._sample_prior(i, centres[i], prior_draws[i]) for i in range(n)]
        if self.fused_unconstrained:  # steps 2 and 3 in the annealer's one call
            mu, last, log_w, ll = self._anneal_fused(
                None, centres, whitened, draws, particles, None, observation
            )
            return self._finish(*self._carried(particles, log_w, last), mu, observation, ll)
        prior_density = [
            self._prior_log_density(
                i, centres[i], self._centre_log_weights(i, centres[i]), whitened[i]
            )
            for i in range(n)
        ]

        def log_prior(i: int, x: np.ndarray) -> np.ndarray:
            return prior_density[i](x)

        log_lik = [self._log_likelihood(i, particles[i], observation) for i in range(n)]
        log_w = [_kernels.normalize_log_weights(ll) for ll in log_lik]
        for _ in range(self.unconstrained_iterations):
            self._mean_field_sweep(particles, log_w, log_lik)

        # 3. starting means for the annealing
        if self.init == "mean":
            mu = [_kernels.weighted_mean(x, w) for x, w in zip(particles, log_w, strict=True)]
        elif self.init == "max_product":
            unary = [log_lik[i] + log_prior(i, particles[i]) for i in range(n)]
            best = particle_max_product(self.network, particles, unary)
            mu = [particles[i][k].copy() for i, k in enumerate(best)]
        else:
            # posterior density at a particle ∝ its MF weight x its prior density
            mu = [
                particles[i][int(np.argmax(log_w[i] + log_prior(i, particles[i])))].copy()
                for i in range(n)
            ]
        self.trace = [[m.copy() for m in mu]]

        # 3. anneal: Sigma_m = T_max / m
        ll = None
        if self.annealer is not None:
            mu, last, _, ll = self._anneal_fused(
                mu, centres, whitened, draws, particles, log_w, observation
            )
        else:
            mu, last = self._anneal(mu, log_prior, draws, particles, log_w, observation)

        # 4. MAP estimates; the unconstrained sets (or the annealed ones) go on
        return self._finish(*self._carried(particles, log_w, last), mu, observation, ll)

    def _carried(
        self,
        particles: list[np.ndarray],
        log_w: list[np.ndarray],
        last: list[tuple[np.ndarray, np.ndarray]],
    ) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """The particle sets carried to the next frame (``carry``)."""
        if self.carry == "annealed":
            return [x for x, _ in last], [w for _, w in last]
        if self.carry == "mixed":
            # half the mass on each: the unconstrained spread and the annealed mode
            return (
                [np.concatenate([p, x]) for p, (x, _) in zip(particles, last, strict=True)],
                [
                    np.concatenate([w, lw]) - np.log(2.0)
                    for w, (_, lw) in zip(log_w, last, strict=True)
                ],
            )
        return particles, log_w

    def _anneal(self, mu, log_prior, draws, particles, log_w, observation):
        """The annealing loop: means per node and last weighted samples per node;
        the temperatures are ``schedules.hyperbolic_temperatures``. (The same
        sweep as svmap's numba sweep kernels, which a fused annealer inlines,
        e.g. ``fingermouse._kernels.anneal_parts``; this loop stays in NumPy:
        called from here, the kernels' fast-math code rounded differently from
        call to call by an ulp, depending on where the arrays lay in memory.)"""
        n = len(self.network)
        last = [(particles[i], log_w[i]) for i in range(n)]  # last weighted samples per node
        trace = self.trace
        assert isinstance(trace, list)
        temperatures = [
            schedules.hyperbolic_temperatures(t, len(self.iterations)) for t in self.t_max
        ]
        s = 0
        for m, sweeps in enumerate(self.iterations, start=1):
            sigma2 = [t[m - 1] for t in temperatures]  # diagonals, for the potentials
            factors = [f / np.sqrt(m) for f in self._t_factor]
            for _ in range(sweeps):
                for i in range(n):
                    x = self._samples(draws[s][i], mu[i], factors[i])
                    lw = self._log_likelihood(i, x, observation) + log_prior(i, x)
                    for j, side, pot in self.network.neighbours(i):
                        lw = lw + pot.expected_log_gaussian(side, x, mu[j], sigma2[j])
                    if np.all(np.isneginf(lw)):
                        continue  # no support around mu_i: keep it
                    lw = _kernels.normalize_log_weights(lw)
                    mu[i] = _kernels.weighted_mean(x, lw)
                    last[i] = (x, lw)
                trace.append([v.copy() for v in mu])
                s += 1
        return mu, last

    def _step_stacked(self, centres: list[np.ndarray], observation: Any) -> FrameResult:
        """The fused step (steps 2 and 3 in the annealer's one call) when every
        node has as many prior centres of one dimension: the same arithmetic
        as the general path, node by node, with the per-node arrays stacked
        (fewer NumPy calls per frame; tests/test_svmap_fused.py compares both)."""
        n = len(self.network)
        (prior_draws, draws), self._ahead = self._ahead or self._step_draws(), None
        factors = np.stack([dyn.noise_factor for dyn in self._frame_dynamics])
        whiten, log_det = _whitening(factors)
        stacked = np.stack(centres)
        log_w = [self._centre_log_weights(i, centres[i]) for i in range(n)]
        # the priors' samples (:meth:`_sample_prior`)
        noise = np.matmul(
            np.stack([normals for _, normals in prior_draws]), factors.transpose(0, 2, 1)
        )
        picked = [centres[i][resampling.ancestors(prior_draws[i][0], log_w[i])] for i in range(n)]
        particles = list(np.stack(picked) + noise)
        prior = (
            np.matmul(stacked, whiten.transpose(0, 2, 1)),
            np.stack(log_w),
            whiten,
            -0.5 * stacked.shape[2] * np.log(2.0 * np.pi) - log_det,
        )
        mu, last, log_w, ll = self._run_annealer(None, prior, draws, particles, None, observation)
        return self._finish(*self._carried(particles, log_w, last), mu, observation, ll)

    def _anneal_fused(self, mu, centres, whitened, draws, particles, log_w, observation):
        """The annealing loop through ``self.annealer`` (one call); with
        ``mu=None`` the annealer also runs step 2 on ``particles``. Returns the
        means, the last weighted samples per node, the particles' log weights
        and the log-likelihoods at the means (None if the annealer gave none)."""
        n = len(self.network)
        n_centres = max(c.shape[0] for c in centres)
        white = np.zeros((n, n_centres, centres[0].shape[1]))
        centre_log_w = np.full((n, n_centres), -np.inf)  # nodes with fewer: padded
        whiten, log_norm = [], []
        for i in range(n):
            c, w, log_det = whitened[i]
            white[i, : c.shape[0]] = c
            centre_log_w[i, : c.shape[0]] = self._centre_log_weights(i, centres[i])
            whiten.append(w)
            log_norm.append(-0.5 * c.shape[1] * np.log(2.0 * np.pi) - log_det)
        prior = (white, centre_log_w, np.stack(whiten), np.array(log_norm))
        return self._run_annealer(mu, prior, draws, particles, log_w, observation)

    def _run_annealer(self, mu, prior, draws, particles, log_w, observation):
        """Call ``self.annealer`` on the problem of these means (None: it runs
        step 2 on ``particles`` too), whitened prior arrays ``prior`` (centres,
        log weights, W, log norms; see :class:`AnnealingProblem`) and draws;
        the returns of :meth:`_anneal_fused`."""
        n = len(self.network)
        fused = mu is None
        problem = AnnealingProblem(
            mu=np.zeros((n, prior[0].shape[2])) if fused else np.array(mu, dtype=float),
            prior_centres=prior[0],
            prior_log_w=prior[1],
            prior_whiten=np.ascontiguousarray(prior[2]),
            prior_log_norm=prior[3],
            t_factor=np.ascontiguousarray(np.stack(self._t_factor)),
            t_diag=np.ascontiguousarray(np.stack(self.t_max)),
            sweeps=np.asarray(self.iterations, dtype=np.int64),
            draws=np.ascontiguousarray(draws),
            antithetic=self.antithetic,
            particles=np.ascontiguousarray(np.stack(particles)) if fused else None,
            unconstrained_iterations=self.unconstrained_iterations,
        )
        result = self.annealer(problem, observation)  # type: ignore[misc]
        if fused:
            if result.particle_log_w is None:
                raise TypeError("the annealer did not run step 2 (no particle_log_w)")
            log_w = list(result.particle_log_w)
        self.trace = result.trace
        last = [
            (result.samples[i], result.log_w[i]) if result.updated[i] else (particles[i], log_w[i])
            for i in range(n)
        ]
        return [result.mu[i].copy() for i in range(n)], last, log_w, result.log_likelihood


def _whitening(factors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """W = B^-1 and log|det B| of a stack (n, d, d) of lower Cholesky factors B."""
    inv = np.linalg.inv(factors)
    return inv, np.sum(np.log(np.abs(np.diagonal(factors, axis1=1, axis2=2))), axis=1)


def particle_max_product(
    network: MarkovNetwork, particles: Sequence[np.ndarray], log_unary: Sequence[np.ndarray]
) -> list[int]:
    """Joint MAP over discrete candidates: one particle index per node.

    Maximises ``sum_i log_unary[i][k_i] + sum_(i,j) log psi_ij(x_i^{k_i}, x_j^{k_j})``.
    Exact on a forest (max-product, leaves to root and back, O(n K^2));
    on a loopy network, iterated conditional modes from the best unary.

    Parameters
    ----------
    network : MarkovNetwork
    particles : sequence of (K_i, d_i) ndarray
    log_unary : sequence of (K_i,) ndarray
    """
    n = len(network)
    unary = [np.where(np.isnan(u), -np.inf, u) for u in log_unary]
    if not network.is_forest():
        return _particle_icm(network, particles, unary)
    best = [-1] * n
    for root in range(n):
        if best[root] >= 0:
            continue
        # breadth-first order from the root; parent edge per node
        order, parent = [root], {root: None}
        for a in order:
            for b, side, pot in network.neighbours(a):
                if b not in parent:
                    parent[b] = (a, side, pot)  # side of a on this edge
                    order.append(b)
        belief = {a: unary[a].copy() for a in order}
        argmax_to_child: dict[int, np.ndarray] = {}
        for c in reversed(order[1:]):
            p, side_p, pot = parent[c]
            table = pot.log_psi_matrix(side_p, particles[p], particles[c])  # (K_p, K_c)
            total = table + belief[c][None, :]
            argmax_to_child[c] = np.argmax(total, axis=1)
            belief[p] = belief[p] + np.max(total, axis=1)
        best[root] = int(np.argmax(belief[root]))
        for c in order[1:]:
            best[c] = int(argmax_to_child[c][best[parent[c][0]]])
    return best


def _particle_icm(network, particles, unary, max_sweeps: int = 20) -> list[int]:
    best = [int(np.argmax(u)) for u in unary]
    for _ in range(max_sweeps):
        changed = False
        for i in range(len(network)):
            score = unary[i].copy()
            for j, side, pot in network.neighbours(i):
                score += pot.log_psi_matrix(side, particles[i], particles[j][best[j]][None, :])[
                    :, 0
                ]
            k = int(np.argmax(score))
            changed |= k != best[i]
            best[i] = k
        if not changed:
            break
    return best

"""Markov networks of parts: nodes, dynamics and pairwise log-potentials.

A node ``i`` has a state ``x_i`` in R^{d_i}, a batched log-likelihood
callback and its own dynamics. Undirected edges carry pairwise
log-potentials ``log psi_ij(x_i, x_j)``. Nothing here knows about images: the
likelihood callback receives the frame's observation object untouched.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from svmap import _kernels

#: ``log_likelihood(samples (K, d), observation) -> (K,)`` float log values.
LogLikelihood = Callable[[np.ndarray, Any], np.ndarray]


# ---------------------------------------------------------------------------
# Dynamics
# ---------------------------------------------------------------------------


class Dynamics(Protocol):
    """Per-node motion model ``x_t = f(x_{t-1}) + w``, ``w ~ N(0, B B^T)``."""

    def predict(self, particles: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Deterministic part f applied to particles (L, d)."""
        ...

    @property
    def noise_factor(self) -> np.ndarray:
        """(d, d) factor B of the process-noise covariance Q = B B^T (invertible)."""
        ...

    @property
    def variances(self) -> np.ndarray:
        """Diagonal of Q, shape (d,)."""
        ...


def _noise_factor(
    sigma: np.ndarray | None, cov: np.ndarray | None, factor: np.ndarray | None = None
) -> tuple[np.ndarray, bool]:
    """Cholesky factor of the process noise, and whether it is diagonal."""
    if sum(v is not None for v in (sigma, cov, factor)) != 1:
        raise ValueError(
            "give exactly one of sigma (diagonal std), cov (full covariance) and "
            "factor (its lower Cholesky factor)"
        )
    if factor is not None:
        f = np.asarray(factor, dtype=float)
        if f.ndim != 2 or f.shape[0] != f.shape[1]:
            raise ValueError("factor must be a lower-triangular (d, d) matrix")
        lower, positive, diagonal = _kernels.triangular_flags(f)
        if not lower:
            raise ValueError("factor must be a lower-triangular (d, d) matrix")
        if not positive:
            raise ValueError("factor must have a positive diagonal")
        return f, bool(diagonal)
    if sigma is not None:
        return np.diag(_positive_vector(sigma, "sigma")), True
    cov = np.asarray(cov, dtype=float)
    # (np.allclose costs more than the Cholesky factorisation itself)
    if (
        cov.ndim != 2
        or cov.shape[0] != cov.shape[1]
        or not np.max(np.abs(cov - cov.T), initial=0.0) <= 1e-8 * (1.0 + np.max(np.abs(cov)))
    ):
        raise ValueError("cov must be a symmetric (d, d) matrix")
    try:
        return np.linalg.cholesky(cov), False
    except np.linalg.LinAlgError:
        raise ValueError("cov must be positive definite") from None


class _GaussianNoise:
    """Shared process-noise handling: diagonal (``sigma``) or full (``cov``)."""

    def _init_noise(self, sigma, cov, factor=None) -> None:
        self._factor, self.is_diagonal = _noise_factor(sigma, cov, factor)

    @property
    def noise_factor(self) -> np.ndarray:
        return self._factor

    @property
    def variances(self) -> np.ndarray:
        return np.sum(self._factor**2, axis=1)


class RandomWalk(_GaussianNoise):
    """Random walk: f(x) = x + offset; noise std ``sigma`` (d,), covariance
    ``cov`` (d, d) or its lower Cholesky ``factor`` (d, d).

    ``offset`` (d,) is a known displacement for this frame (a control input,
    e.g. measured image motion); None means zero.
    """

    def __init__(
        self,
        sigma: Sequence[float] | np.ndarray | None = None,
        cov: np.ndarray | None = None,
        offset: np.ndarray | None = None,
        factor: np.ndarray | None = None,
    ) -> None:
        self._init_noise(sigma, cov, factor)
        self.offset = None if offset is None else np.asarray(offset, dtype=float)
        if self.offset is not None and self.offset.shape != (self._factor.shape[0],):
            raise ValueError("offset must have the state's dimension")

    @classmethod
    def like(cls, other: _GaussianNoise, offset: np.ndarray | None = None) -> RandomWalk:
        """A random walk with ``other``'s (already checked) process noise."""
        out = cls.__new__(cls)
        out._factor, out.is_diagonal = other._factor, other.is_diagonal
        out.offset = None if offset is None else np.asarray(offset, dtype=float)
        if out.offset is not None and out.offset.shape != (out._factor.shape[0],):
            raise ValueError("offset must have the state's dimension")
        return out

    def shift(self, velocity: np.ndarray) -> np.ndarray:
        """f(x) - x, the same for every particle."""
        return np.zeros(self._factor.shape[0]) if self.offset is None else self.offset

    def predict(self, particles: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        return particles if self.offset is None else particles + self.offset


class ConstantVelocity(_GaussianNoise):
    """Constant velocity: f(x) = x + damping * v, with v the node's last
    estimated velocity (difference of its last two MAP/mean estimates);
    noise std ``sigma`` (d,), covariance ``cov`` (d, d) or its lower
    Cholesky ``factor`` (d, d).

    Keeping the velocity in the estimate rather than in the state leaves the
    state dimension unchanged, so potentials and likelihoods see only the pose.
    """

    def __init__(
        self,
        sigma: Sequence[float] | np.ndarray | None = None,
        damping: float = 1.0,
        cov: np.ndarray | None = None,
        factor: np.ndarray | None = None,
    ) -> None:
        self._init_noise(sigma, cov, factor)
        if not 0.0 <= damping <= 1.0:
            raise ValueError(f"damping must be in [0, 1], got {damping}")
        self.damping = float(damping)

    def shift(self, velocity: np.ndarray) -> np.ndarray:
        """f(x) - x, the same for every particle."""
        return self.damping * np.asarray(velocity, dtype=float)

    def predict(self, particles: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        return particles + self.damping * velocity


class MixtureDynamics:
    """A mixture of motion predictions sharing one process noise.

    With ``alternate=False`` each particle is pushed through every component's
    mean prediction, so the kernel-density prior has m times as many centres
    (component k's copy carrying ``shares[k] / sum(shares)`` of the particle's
    weight). With ``alternate=True`` (default) each particle goes through one
    component only, ``shares[k]`` particles in every ``sum(shares)`` to
    component k: the same number of centres as particles, so the prior costs no
    more to evaluate. Useful when several predictors are each right at times,
    e.g. measured image motion and constant velocity. ``shares`` defaults to
    one each (an equal mixture).
    """

    def __init__(
        self,
        components: Sequence[RandomWalk | ConstantVelocity],
        alternate: bool = True,
        shares: Sequence[int] | None = None,
    ) -> None:
        if not components:
            raise ValueError("a mixture needs at least one component")
        self.components = list(components)
        self.alternate = alternate
        shares = [1] * len(self.components) if shares is None else [int(s) for s in shares]
        if len(shares) != len(self.components) or min(shares) < 1:
            raise ValueError("shares must be one positive integer per component")
        self.shares = shares
        #: component of particle l (alternate mode): pattern[l % len(pattern)]
        self._pattern = np.repeat(np.arange(len(shares)), shares)
        first = self.components[0]
        self.is_diagonal = first.is_diagonal
        self._factor = first.noise_factor

    def predict(self, particles: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        if not self.alternate:
            return np.concatenate([c.predict(particles, velocity) for c in self.components])
        which = self._pattern[np.arange(particles.shape[0]) % self._pattern.size]
        # every component here is x + shift: one table of shifts, one indexing
        shifts = np.array([c.shift(velocity) for c in self.components])
        return particles + shifts[which]

    def centre_log_weights(self, log_w: np.ndarray) -> np.ndarray:
        """Log weights of the centres :meth:`predict` makes from particles with
        normalised log weights ``log_w``."""
        if self.alternate:
            return log_w
        total = float(sum(self.shares))
        return np.concatenate([log_w + np.log(s / total) for s in self.shares])

    @property
    def noise_factor(self) -> np.ndarray:
        return self._factor

    @property
    def variances(self) -> np.ndarray:
        return np.sum(self._factor**2, axis=1)


# ---------------------------------------------------------------------------
# Potentials
# ---------------------------------------------------------------------------


class Potential(Protocol):
    """A pairwise log-potential between the two ends (side 0, side 1) of an edge.

    Mean-field inference needs only expectations of ``log psi`` over the other
    end's distribution, which is either a weighted particle set or a Gaussian.
    """

    def expected_log_particles(
        self, side: int, x: np.ndarray, other: np.ndarray, other_log_w: np.ndarray
    ) -> np.ndarray:
        """E_{Q_other}[log psi] at x (K, d_side); Q_other = particles (L, d), log weights (L,)."""
        ...

    def expected_log_gaussian(
        self, side: int, x: np.ndarray, other_mean: np.ndarray, other_var: np.ndarray
    ) -> np.ndarray:
        """E_{N(other_mean, diag(other_var))}[log psi] at x (K, d_side)."""
        ...

    def log_psi_matrix(self, side: int, x: np.ndarray, other: np.ndarray) -> np.ndarray:
        """Table log psi between every row of x (K, d_side) and of other (L, d) -> (K, L)."""
        ...


@dataclass(frozen=True)
class GaussianJointPotential:
    """Gaussian radial-basis potential on a shared joint point.

    ``log psi(x_0, x_1) = -|p_0(x_0) - p_1(x_1)|^2 / (2 sigma^2)`` where each
    side's joint point is affine in its node's state: ``p_s(x) = A_s x + b_s``.
    Because p is affine, its expectation under particles or a Gaussian is exact
    and costs O(K + L) instead of O(K L).
    """

    a0: np.ndarray
    b0: np.ndarray
    a1: np.ndarray
    b1: np.ndarray
    sigma: float

    def __post_init__(self) -> None:
        a0 = np.atleast_2d(np.asarray(self.a0, dtype=float))
        a1 = np.atleast_2d(np.asarray(self.a1, dtype=float))
        b0 = np.asarray(self.b0, dtype=float).reshape(-1)
        b1 = np.asarray(self.b1, dtype=float).reshape(-1)
        if a0.shape[0] != a1.shape[0] or b0.size != a0.shape[0] or b1.size != a1.shape[0]:
            raise ValueError("joint-point maps must have matching output dimension")
        if not self.sigma > 0:
            raise ValueError("sigma must be positive")
        for name, v in (("a0", a0), ("b0", b0), ("a1", a1), ("b1", b1)):
            object.__setattr__(self, name, np.ascontiguousarray(v))

    def _maps(self, side: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return (
            (self.a0, self.b0, self.a1, self.b1)
            if side == 0
            else (self.a1, self.b1, self.a0, self.b0)
        )

    def log_psi(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
        """Pointwise log psi for paired rows of x0 (K, d0) and x1 (K, d1)."""
        p0 = np.atleast_2d(x0) @ self.a0.T + self.b0
        p1 = np.atleast_2d(x1) @ self.a1.T + self.b1
        return -np.sum((p0 - p1) ** 2, axis=1) / (2.0 * self.sigma**2)

    def expected_log_particles(self, side, x, other, other_log_w):
        a, b, a_o, b_o = self._maps(side)
        p_other = _kernels.joint_points(other, a_o, b_o)
        mean, cov = _kernels.weighted_mean_cov(p_other, other_log_w)
        return _kernels.gaussian_rbf_expected_log(
            x, a, b, mean, float(np.trace(cov)), 0.5 / self.sigma**2
        )

    def log_psi_matrix(self, side, x, other):
        a, b, a_o, b_o = self._maps(side)
        return _kernels.gaussian_rbf_log_matrix(x, a, b, other, a_o, b_o, 0.5 / self.sigma**2)

    def expected_log_gaussian(self, side, x, other_mean, other_var):
        a, b, a_o, b_o = self._maps(side)
        return _kernels.gaussian_rbf_expected_log_gaussian(
            x, a, b, a_o, b_o, other_mean, other_var, 0.5 / self.sigma**2
        )


@dataclass(frozen=True)
class CallablePotential:
    """Any pairwise log-potential given as ``fn(x0 (K, d0), x1 (L, d1)) -> (K, L)``.

    Particle expectations cost O(K L). Gaussian expectations use the 2d+1
    unscented sigma points of the other end, which is exact for log-potentials
    quadratic in the other end's state and deterministic (no extra draws).
    """

    fn: Callable[[np.ndarray, np.ndarray], np.ndarray]

    def _matrix(self, side: int, x: np.ndarray, other: np.ndarray) -> np.ndarray:
        if side == 0:
            m = self.fn(x, other)
        else:
            m = self.fn(other, x).T
        m = np.asarray(m, dtype=float)
        if m.shape != (x.shape[0], other.shape[0]):
            raise ValueError(
                f"potential returned shape {m.shape}, expected {(x.shape[0], other.shape[0])}"
            )
        return m

    def log_psi(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
        x0, x1 = np.atleast_2d(x0), np.atleast_2d(x1)
        return np.array([self.fn(x0[k : k + 1], x1[k : k + 1])[0, 0] for k in range(x0.shape[0])])

    def log_psi_matrix(self, side, x, other):
        return self._matrix(side, x, other)

    def expected_log_particles(self, side, x, other, other_log_w):
        return self._matrix(side, x, other) @ np.exp(other_log_w)

    def expected_log_gaussian(self, side, x, other_mean, other_var):
        points, weights = unscented_points(other_mean, other_var)
        return self._matrix(side, x, points) @ weights


def unscented_points(mean: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """2d+1 sigma points and weights matching the first two moments of
    N(mean, diag(var)) (kappa chosen as 3 - d clipped at 0.5 for d > 2.5).

    Returns points (2d+1, d) and weights (2d+1,) summing to 1.
    """
    d = mean.size
    kappa = max(3.0 - d, 0.5)
    spread = np.sqrt((d + kappa) * var)
    points = np.tile(mean, (2 * d + 1, 1))
    points[1 : d + 1] += np.diag(spread)
    points[d + 1 :] -= np.diag(spread)
    weights = np.full(2 * d + 1, 0.5 / (d + kappa))
    weights[0] = kappa / (d + kappa)
    return points, weights


# ---------------------------------------------------------------------------
# The network
# ---------------------------------------------------------------------------


@dataclass
class Node:
    """One part: state dimension, likelihood callback, dynamics.

    ``log_likelihood(samples (K, dim), observation) -> (K,)``; it may be a
    Python function wrapping a numba kernel. ``-inf`` marks impossible states.
    """

    name: str
    dim: int
    log_likelihood: LogLikelihood
    dynamics: Dynamics

    def __post_init__(self) -> None:
        if self.dim < 1:
            raise ValueError(f"node {self.name!r}: dim must be >= 1")
        if self.dynamics.noise_factor.shape != (self.dim, self.dim):
            raise ValueError(f"node {self.name!r}: dynamics has wrong dimension")


@dataclass(frozen=True)
class Edge:
    """Undirected edge between node indices ``i`` (side 0) and ``j`` (side 1)."""

    i: int
    j: int
    potential: Potential


@dataclass
class MarkovNetwork:
    """Nodes plus undirected edges with pairwise potentials."""

    nodes: list[Node]
    edges: list[Edge] = field(default_factory=list)

    def __post_init__(self) -> None:
        names = [n.name for n in self.nodes]
        if len(set(names)) != len(names):
            raise ValueError("node names must be unique")
        self._neighbours: list[list[tuple[int, int, Potential]]] = [[] for _ in self.nodes]
        for e in self.edges:
            self._register(e)

    def _register(self, e: Edge) -> None:
        n = len(self.nodes)
        if not (0 <= e.i < n and 0 <= e.j < n) or e.i == e.j:
            raise ValueError(f"bad edge ({e.i}, {e.j}) for {n} nodes")
        self._neighbours[e.i].append((e.j, 0, e.potential))
        self._neighbours[e.j].append((e.i, 1, e.potential))

    def add_edge(self, i: int, j: int, potential: Potential) -> None:
        e = Edge(i, j, potential)
        self.edges.append(e)
        self._register(e)

    def neighbours(self, i: int) -> list[tuple[int, int, Potential]]:
        """``(j, side_of_i, potential)`` for each edge at node i."""
        return self._neighbours[i]

    def is_forest(self) -> bool:
        """True when the undirected graph has no cycle (a tree or a forest)."""
        parent = list(range(len(self.nodes)))

        def root(a: int) -> int:
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            return a

        for e in self.edges:
            ri, rj = root(e.i), root(e.j)
            if ri == rj:
                return False
            parent[ri] = rj
        return True

    def index(self, name: str) -> int:
        return [n.name for n in self.nodes].index(name)

    @property
    def dims(self) -> list[int]:
        return [n.dim for n in self.nodes]

    def gaussian_edge_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The edges as arrays, for fused kernels, when every potential is a
        :class:`GaussianJointPotential` with joint points of one dimension r and
        all nodes have one dimension d: nodes (E, 2) int, maps A (E, 2, r, d),
        offsets b (E, 2, r) and 1 / (2 sigma^2) (E,); index 1 is the side."""
        if len(set(self.dims)) > 1:
            raise TypeError("nodes of unequal dimension")
        pots = [e.potential for e in self.edges]
        if not all(isinstance(p, GaussianJointPotential) for p in pots):
            raise TypeError("every potential must be a GaussianJointPotential")
        d = self.nodes[0].dim if self.nodes else 0
        r = pots[0].a0.shape[0] if pots else 2
        nodes = np.array([(e.i, e.j) for e in self.edges], dtype=np.int64).reshape(-1, 2)
        a = np.zeros((len(pots), 2, r, d))
        b = np.zeros((len(pots), 2, r))
        for k, p in enumerate(pots):
            if p.a0.shape != (r, d) or p.a1.shape != (r, d):
                raise TypeError("joint-point maps of unequal shape")
            a[k] = p.a0, p.a1
            b[k] = p.b0, p.b1
        c = np.array([0.5 / p.sigma**2 for p in pots])
        return nodes, a, b, c

    def forest_order(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Breadth-first order of a forest, tree after tree (roots first), for
        kernels that pass max-product messages: order (n,) and, per node, its
        parent (-1 at a root), the edge to it and the parent's side on that edge
        (-1 at a root). Raises TypeError when the network has a cycle."""
        if not self.is_forest():
            raise TypeError("the network has a cycle")
        n = len(self.nodes)
        parent = np.full(n, -1, dtype=np.int64)
        edge = np.full(n, -1, dtype=np.int64)
        side = np.full(n, -1, dtype=np.int64)
        adjacent: list[list[tuple[int, int, int]]] = [[] for _ in range(n)]
        for k, e in enumerate(self.edges):  # (neighbour, edge, this node's side)
            adjacent[e.i].append((e.j, k, 0))
            adjacent[e.j].append((e.i, k, 1))
        order: list[int] = []
        seen = [False] * n
        for root in range(n):
            if seen[root]:
                continue
            seen[root] = True
            order.append(root)
            walked = len(order) - 1
            while walked < len(order):  # breadth first from the root
                a = order[walked]
                walked += 1
                for b, k, side_a in adjacent[a]:
                    if not seen[b]:
                        seen[b] = True
                        parent[b], edge[b], side[b] = a, k, side_a
                        order.append(b)
        return np.array(order, dtype=np.int64), parent, edge, side

    def __len__(self) -> int:
        return len(self.nodes)


def _positive_vector(v: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(v, dtype=float))
    if arr.ndim != 1 or np.any(arr <= 0) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a 1-D vector of positive finite values")
    return arr

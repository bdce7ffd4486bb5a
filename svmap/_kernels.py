"""Numba kernels for the inference hot loops, each with a plain NumPy twin.

Every kernel is deterministic: random draws are passed in by the caller
(Numba's RNG is separate from NumPy's, so drawing inside a kernel would break
reproducibility from a ``numpy.random.Generator``). The ``*_ref`` functions are
the readable NumPy definitions; tests assert both agree to ~1e-12.

Shapes: K samples, L kernel centres / particles, d state dimensions.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numba import types
from numba.extending import intrinsic

_LOG_2PI = math.log(2.0 * math.pi)

# ---------------------------------------------------------------------------
# Kernel-density prior: log sum_l w_l N(x_k; c_l, diag(q))
# ---------------------------------------------------------------------------


# fast-math without the no-inf/no-nan assumptions: -inf log weights stay exact
_FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}


_LOG2E = 1.4426950408889634
_LN2 = 0.6931471805599453


@intrinsic
def _bits_as_float64(typingctx, bits):
    """The float64 whose IEEE-754 bits are the int64 ``bits`` (a bitcast)."""

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.float64))

    return types.float64(types.int64), codegen


@nb.njit(cache=True, inline="always", fastmath=_FAST)
def exp_neg(x):
    """exp(x) for x in [-40, 0] to 3e-10 relative (0 below -40): range
    reduction to 2^-k exp(r), |r| <= ln2 / 2, and a degree-8 Taylor
    polynomial. Unlike ``math.exp`` it vectorises, which makes the
    kernel-density sums below several times faster; 2^-k is made from its
    exponent bits (a table lookup would be a gather in the vector loop)."""
    xc = max(x, -40.0)
    k = int(0.5 - xc * _LOG2E)
    r = xc + k * _LN2
    p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (
        1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0 + r * (1.0 / 40320.0))))))))  # fmt: skip
    return p * _bits_as_float64((1023 - k) << 52) if x >= -40.0 else 0.0


@nb.njit(cache=True, inline="always", boundscheck=False, fastmath=_FAST)
def kde_log_sum(x, centres_t, log_weights, inv_var, terms):
    """log sum_l w_l exp(-0.5 sum_j (x_j - c_jl)^2 inv_var_j) at one point x (d,),
    without the normalising constant. ``centres_t`` is (d, L), centres as
    columns (so that the loops over centres vectorise); ``terms`` (L,) is
    scratch space."""
    d, l_n = centres_t.shape
    for m in range(l_n):
        terms[m] = log_weights[m]
    for j in range(d):
        xj = x[j]
        h = 0.5 * inv_var[j]
        for m in range(l_n):
            diff = xj - centres_t[j, m]
            terms[m] -= h * diff * diff
    top = -np.inf
    for m in range(l_n):
        top = max(top, terms[m])
    if top == -np.inf:
        return -np.inf
    acc = 0.0
    for m in range(l_n):
        acc += exp_neg(terms[m] - top)  # terms below top - 40 change the sum < 1e-17
    return top + math.log(acc)


@nb.njit(cache=True, inline="always", boundscheck=False, fastmath=_FAST)
def _log_sum_exp_pair(a, b):
    """log sum exp of each of two arrays of one length, in the same loops (two
    independent dependency chains overlap)."""
    top_a = -np.inf
    top_b = -np.inf
    for m in range(a.shape[0]):
        top_a = max(top_a, a[m])
        top_b = max(top_b, b[m])
    acc_a = 0.0
    acc_b = 0.0
    for m in range(a.shape[0]):
        acc_a += exp_neg(a[m] - top_a)
        acc_b += exp_neg(b[m] - top_b)
    lse_a = -np.inf if top_a == -np.inf else top_a + math.log(acc_a)
    lse_b = -np.inf if top_b == -np.inf else top_b + math.log(acc_b)
    return lse_a, lse_b


@nb.njit(cache=True, boundscheck=False, fastmath=_FAST)
def kde_pair_log_sums(offsets_t, base, g, terms_plus, terms_minus):
    """:func:`kde_log_sum` (unit variances) at a mirrored pair of points
    ``z = c0 + g`` and ``z = c0 - g`` at once: with ``offsets_t[:, l] = c0 - c_l``
    (d, L) and ``base[l] = log w_l - |c0 - c_l|^2 / 2`` made once for c0,
    ``|c0 +/- g - c_l|^2 = |c0 - c_l|^2 +/- 2 (c0 - c_l) . g + |g|^2``, so the
    pair costs one dot product per centre instead of two distances."""
    d, l_n = offsets_t.shape
    half_gg = 0.0
    for j in range(d):
        half_gg += 0.5 * g[j] * g[j]
    for m in range(l_n):
        terms_plus[m] = 0.0
    for j in range(d):
        gj = g[j]
        for m in range(l_n):
            terms_plus[m] += offsets_t[j, m] * gj
    for m in range(l_n):
        dot = terms_plus[m]
        terms_plus[m] = base[m] - half_gg - dot
        terms_minus[m] = base[m] - half_gg + dot
    return _log_sum_exp_pair(terms_plus, terms_minus)


def kde_pair_log_sums_ref(offsets_t, base, g, terms_plus=None, terms_minus=None):
    """NumPy twin of :func:`kde_pair_log_sums`."""
    dot = g @ offsets_t
    half_gg = 0.5 * g @ g
    out = []
    for terms in (base - half_gg - dot, base - half_gg + dot):
        top = np.max(terms)
        out.append(-np.inf if top == -np.inf else top + np.log(np.sum(np.exp(terms - top))))
    return tuple(out)


@nb.njit(cache=True, fastmath=_FAST)
def kde_logpdf(x, centres, log_weights, variances):
    """Log density at x (K, d) of the Gaussian mixture with centres (L, d),
    normalised log weights (L,) and shared diagonal variances (d,)."""
    k_n, d = x.shape
    inv_var = np.empty(d)
    log_norm = 0.0
    for j in range(d):
        inv_var[j] = 1.0 / variances[j]
        log_norm += _LOG_2PI + math.log(variances[j])
    log_norm *= -0.5
    centres_t = np.ascontiguousarray(centres.T)
    out = np.empty(k_n)
    terms = np.empty(centres.shape[0])
    for k in range(k_n):
        out[k] = kde_log_sum(x[k], centres_t, log_weights, inv_var, terms) + log_norm
    return out


def kde_logpdf_ref(x, centres, log_weights, variances):
    """NumPy twin of :func:`kde_logpdf`."""
    diff = x[:, None, :] - centres[None, :, :]
    terms = log_weights[None, :] - 0.5 * np.sum(diff**2 / variances, axis=2)
    top = np.max(terms, axis=1, keepdims=True)
    lse = top[:, 0] + np.log(np.sum(np.exp(terms - top), axis=1))
    return lse - 0.5 * np.sum(np.log(2.0 * np.pi * variances))


# ---------------------------------------------------------------------------
# Weights and weighted moments
# ---------------------------------------------------------------------------


@nb.njit(cache=True)
def normalize_log_weights(log_w):
    """Return log weights shifted so that sum(exp) == 1 (all -inf -> uniform)."""
    top = -np.inf
    for v in log_w:
        if v > top:
            top = v
    n = log_w.shape[0]
    out = np.empty(n)
    if top == -np.inf or math.isnan(top):
        out[:] = -math.log(n)
        return out
    acc = 0.0
    for v in log_w:
        acc += math.exp(v - top)
    shift = top + math.log(acc)
    for i in range(n):
        out[i] = log_w[i] - shift
    return out


def normalize_log_weights_ref(log_w):
    """NumPy twin of :func:`normalize_log_weights`."""
    top = np.max(log_w)
    if not np.isfinite(top):
        return np.full(log_w.shape, -np.log(log_w.size))
    return log_w - (top + np.log(np.sum(np.exp(log_w - top))))


@nb.njit(cache=True)
def weighted_mean(x, log_w):
    """Weighted mean (d,) of samples x (K, d) under normalised log weights."""
    k_n, d = x.shape
    out = np.zeros(d)
    for k in range(k_n):
        w = math.exp(log_w[k])
        for j in range(d):
            out[j] += w * x[k, j]
    return out


def weighted_mean_ref(x, log_w):
    """NumPy twin of :func:`weighted_mean`."""
    return np.exp(log_w) @ x


@nb.njit(cache=True)
def weighted_mean_cov(x, log_w):
    """Weighted mean (d,) and covariance (d, d) of samples x (K, d)."""
    k_n, d = x.shape
    mean = weighted_mean(x, log_w)
    cov = np.zeros((d, d))
    for k in range(k_n):
        w = math.exp(log_w[k])
        for a in range(d):
            da = x[k, a] - mean[a]
            for b in range(a, d):
                cov[a, b] += w * da * (x[k, b] - mean[b])
    for a in range(d):
        for b in range(a):
            cov[a, b] = cov[b, a]
    return mean, cov


def weighted_mean_cov_ref(x, log_w):
    """NumPy twin of :func:`weighted_mean_cov`."""
    w = np.exp(log_w)
    mean = w @ x
    dev = x - mean
    return mean, (dev * w[:, None]).T @ dev


@nb.njit(cache=True)
def effective_sample_size(log_w):
    """1 / sum(w^2) of normalised log weights."""
    acc = 0.0
    for v in log_w:
        acc += math.exp(2.0 * v)
    return 1.0 / acc


def effective_sample_size_ref(log_w):
    """NumPy twin of :func:`effective_sample_size`."""
    return 1.0 / np.sum(np.exp(2.0 * log_w))


# ---------------------------------------------------------------------------
# Resampling (uniform draws passed in)
# ---------------------------------------------------------------------------


@nb.njit(cache=True)
def inverse_cdf(sorted_uniforms, log_w):
    """Indices a_n with CDF(a_n - 1) <= u_n < CDF(a_n); u sorted ascending."""
    n = sorted_uniforms.shape[0]
    m = log_w.shape[0]
    out = np.empty(n, dtype=np.int64)
    j = 0
    cum = math.exp(log_w[0])
    for i in range(n):
        while sorted_uniforms[i] > cum and j < m - 1:
            j += 1
            cum += math.exp(log_w[j])
        out[i] = j
    return out


def inverse_cdf_ref(sorted_uniforms, log_w):
    """NumPy twin of :func:`inverse_cdf`."""
    cdf = np.cumsum(np.exp(log_w))
    idx = np.searchsorted(cdf, sorted_uniforms, side="left")
    return np.minimum(idx, log_w.size - 1).astype(np.int64)


# ---------------------------------------------------------------------------
# Gaussian radial-basis potential on affine joint points
# ---------------------------------------------------------------------------


@nb.njit(cache=True)
def joint_points(x, a, b):
    """Joint points p_k = A x_k + b: x (K, d), A (2, d), b (2,) -> (K, 2)."""
    k_n, d = x.shape
    r = a.shape[0]
    out = np.empty((k_n, r))
    for k in range(k_n):
        for i in range(r):
            s = b[i]
            for j in range(d):
                s += a[i, j] * x[k, j]
            out[k, i] = s
    return out


def joint_points_ref(x, a, b):
    """NumPy twin of :func:`joint_points`."""
    return x @ a.T + b


@nb.njit(cache=True)
def gaussian_rbf_expected_log(x, a, b, other_mean, other_trace, inv_two_sigma2):
    """E[log psi] for psi = exp(-|A x + b - p|^2 / (2 sigma^2)), p random with
    mean ``other_mean`` (r,) and trace of covariance ``other_trace``:
    -(|A x + b - mean|^2 + trace) / (2 sigma^2), for each row of x (K, d)."""
    p = joint_points(x, a, b)
    k_n, r = p.shape
    out = np.empty(k_n)
    for k in range(k_n):
        s = other_trace
        for i in range(r):
            diff = p[k, i] - other_mean[i]
            s += diff * diff
        out[k] = -s * inv_two_sigma2
    return out


def gaussian_rbf_expected_log_ref(x, a, b, other_mean, other_trace, inv_two_sigma2):
    """NumPy twin of :func:`gaussian_rbf_expected_log`."""
    p = x @ a.T + b
    return -(np.sum((p - other_mean) ** 2, axis=1) + other_trace) * inv_two_sigma2


@nb.njit(cache=True)
def gaussian_rbf_log_matrix(x0, a0, b0, x1, a1, b1, inv_two_sigma2):
    """Pairwise table log psi(x0_k, x1_l) = -|A0 x0_k + b0 - A1 x1_l - b1|^2 / (2 sigma^2),
    x0 (K, d0), x1 (L, d1) -> (K, L)."""
    p0 = joint_points(x0, a0, b0)
    p1 = joint_points(x1, a1, b1)
    k_n, r = p0.shape
    l_n = p1.shape[0]
    out = np.empty((k_n, l_n))
    for k in range(k_n):
        for m in range(l_n):
            s = 0.0
            for i in range(r):
                diff = p0[k, i] - p1[m, i]
                s += diff * diff
            out[k, m] = -s * inv_two_sigma2
    return out


def gaussian_rbf_log_matrix_ref(x0, a0, b0, x1, a1, b1, inv_two_sigma2):
    """NumPy twin of :func:`gaussian_rbf_log_matrix`."""
    p0 = x0 @ a0.T + b0
    p1 = x1 @ a1.T + b1
    return -np.sum((p0[:, None, :] - p1[None, :, :]) ** 2, axis=2) * inv_two_sigma2


@nb.njit(cache=True)
def gaussian_rbf_expected_log_gaussian(
    x, a, b, a_other, b_other, other_mean, other_var, inv_two_sigma2
):
    """E[log psi] when the other end's state is N(other_mean, diag(other_var)):
    its joint point has mean A_o m + b_o and covariance trace tr(A_o diag(v) A_o^T)."""
    r, d_o = a_other.shape
    mean = np.empty(r)
    trace = 0.0
    for i in range(r):
        s = b_other[i]
        for j in range(d_o):
            s += a_other[i, j] * other_mean[j]
            trace += a_other[i, j] * a_other[i, j] * other_var[j]
        mean[i] = s
    return gaussian_rbf_expected_log(x, a, b, mean, trace, inv_two_sigma2)


def gaussian_rbf_expected_log_gaussian_ref(
    x, a, b, a_other, b_other, other_mean, other_var, inv_two_sigma2
):
    """NumPy twin of :func:`gaussian_rbf_expected_log_gaussian`."""
    mean = a_other @ other_mean + b_other
    trace = np.sum(a_other**2 * other_var[None, :])
    return gaussian_rbf_expected_log_ref(x, a, b, mean, trace, inv_two_sigma2)


# ---------------------------------------------------------------------------
# Mean field and max-product on networks of Gaussian joint potentials
# (edges as arrays: svmap.model.MarkovNetwork.gaussian_edge_arrays)
# ---------------------------------------------------------------------------


@nb.njit(cache=True)
def _edge_end(edge_nodes, e, i):
    """(side of node i on edge e, the other node), or (-1, -1) if i is not on it."""
    if edge_nodes[e, 0] == i:
        return 0, edge_nodes[e, 1]
    if edge_nodes[e, 1] == i:
        return 1, edge_nodes[e, 0]
    return -1, -1


@nb.njit(cache=True, inline="always")
def _joint_point(edge_a, edge_b, e, side, r, x):
    """Row r of the joint point ``A x + b`` of side ``side`` of edge e, state x (d,)."""
    p = edge_b[e, side, r]
    for b in range(x.shape[0]):
        p += edge_a[e, side, r, b] * x[b]
    return p


@nb.njit(cache=True)
def gaussian_mean_field(particles, log_lik, log_w, edge_nodes, edge_a, edge_b, edge_c, sweeps):
    """``sweeps`` Gauss-Seidel sweeps of the mean-field fixed point on weighted
    particle sets, in place on ``log_w`` (n, K):
    ``log w_i = normalise(log_lik_i + sum_j E_{Q_j}[log psi_ij])``, where for a
    Gaussian joint potential ``E_{Q_j}[log psi] = -c (|A x_i + b - m_j|^2 + tr C_j)``
    with m_j, C_j the weighted mean and covariance of node j's joint points
    (what ``svmap.SVMAP`` does with GaussianJointPotential edges).
    particles (n, K, d); edges as in :func:`forest_max_product`."""
    n, k_n, d = particles.shape
    r_n = edge_b.shape[2]
    total = np.empty(k_n)
    mean = np.empty(r_n)
    for _ in range(sweeps):
        for i in range(n):
            for k in range(k_n):
                total[k] = log_lik[i, k]
            for e in range(edge_nodes.shape[0]):
                side, j = _edge_end(edge_nodes, e, i)
                if side < 0:
                    continue
                o = 1 - side
                mean[:] = 0.0
                for m in range(k_n):
                    w = math.exp(log_w[j, m])
                    for r in range(r_n):
                        mean[r] += w * _joint_point(edge_a, edge_b, e, o, r, particles[j, m])
                trace = 0.0
                for m in range(k_n):
                    w = math.exp(log_w[j, m])
                    for r in range(r_n):
                        p = _joint_point(edge_a, edge_b, e, o, r, particles[j, m])
                        trace += w * (p - mean[r]) ** 2
                for k in range(k_n):
                    s = trace
                    for r in range(r_n):
                        p = _joint_point(edge_a, edge_b, e, side, r, particles[i, k])
                        s += (p - mean[r]) ** 2
                    total[k] -= edge_c[e] * s
            log_w[i] = normalize_log_weights(total)


def gaussian_mean_field_ref(particles, log_lik, log_w, edge_nodes, edge_a, edge_b, edge_c, sweeps):
    """NumPy twin of :func:`gaussian_mean_field` (in place on log_w)."""
    for _ in range(sweeps):
        for i in range(particles.shape[0]):
            total = log_lik[i].copy()
            for e, (a, b) in enumerate(edge_nodes):
                if i not in (a, b):
                    continue
                side, j = (0, b) if a == i else (1, a)
                p_j = particles[j] @ edge_a[e, 1 - side].T + edge_b[e, 1 - side]
                w = np.exp(log_w[j])
                mean = w @ p_j
                trace = np.sum(w[:, None] * (p_j - mean) ** 2)
                p_i = particles[i] @ edge_a[e, side].T + edge_b[e, side]
                total -= edge_c[e] * (np.sum((p_i - mean) ** 2, axis=1) + trace)
            log_w[i] = normalize_log_weights_ref(total)


@nb.njit(cache=True)
def forest_max_product(particles, unary, forest, edge_a, edge_b, edge_c):
    """Joint MAP over discrete candidates on a forest: one particle index per
    node (n,) maximising ``sum_i unary_i[k_i] + sum_edges log psi`` for Gaussian
    joint potentials ``log psi = -c |A_0 x_0 + b_0 - A_1 x_1 - b_1|^2``.
    particles (n, K, d); unary (n, K) (NaN counts as -inf); ``forest`` the
    tuple of ``MarkovNetwork.forest_order()``; edge maps ``edge_a`` (E, 2, r, d),
    ``edge_b`` (E, 2, r), ``edge_c`` (E,) with index 1 the side. Exact:
    max-product from the leaves to the roots and back; ties go to the lowest
    index (as ``svmap.inference.particle_max_product``)."""
    order, parent, parent_edge, parent_side = forest
    n, k_n, d = particles.shape
    r_n = edge_b.shape[2]
    belief = np.empty((n, k_n))
    for i in range(n):
        for k in range(k_n):
            v = unary[i, k]
            belief[i, k] = -np.inf if math.isnan(v) else v
    choice = np.zeros((n, k_n), np.int64)  # child's best index per parent index
    p_par = np.empty((k_n, r_n))
    p_chi = np.empty((k_n, r_n))
    for idx in range(n - 1, -1, -1):
        c = order[idx]
        p = parent[c]
        if p < 0:
            continue
        e, sp = parent_edge[c], parent_side[c]
        for k in range(k_n):
            for r in range(r_n):
                p_par[k, r] = _joint_point(edge_a, edge_b, e, sp, r, particles[p, k])
                p_chi[k, r] = _joint_point(edge_a, edge_b, e, 1 - sp, r, particles[c, k])
        for kp in range(k_n):
            best = -np.inf
            arg = 0
            for kc in range(k_n):
                s = 0.0
                for r in range(r_n):
                    s += (p_par[kp, r] - p_chi[kc, r]) ** 2
                v = belief[c, kc] - edge_c[e] * s
                if v > best:
                    best = v
                    arg = kc
            choice[c, kp] = arg
            belief[p, kp] += best
    out = np.zeros(n, np.int64)
    for idx in range(n):
        c = order[idx]
        if parent[c] < 0:
            best = -np.inf
            for k in range(k_n):
                if belief[c, k] > best:
                    best = belief[c, k]
                    out[c] = k
        else:
            out[c] = choice[c, out[parent[c]]]
    return out


def forest_max_product_ref(particles, unary, forest, edge_a, edge_b, edge_c):
    """NumPy twin of :func:`forest_max_product`."""
    order, parent, parent_edge, parent_side = forest
    belief = np.where(np.isnan(unary), -np.inf, unary).astype(float)
    choice = {}
    for c in order[::-1]:
        p = parent[c]
        if p < 0:
            continue
        e, sp = parent_edge[c], parent_side[c]
        p_par = particles[p] @ edge_a[e, sp].T + edge_b[e, sp]
        p_chi = particles[c] @ edge_a[e, 1 - sp].T + edge_b[e, 1 - sp]
        table = -edge_c[e] * np.sum((p_par[:, None] - p_chi[None]) ** 2, axis=2) + belief[c]
        choice[c] = np.argmax(table, axis=1)
        belief[p] = belief[p] + np.max(table, axis=1)
    out = np.zeros(len(order), np.int64)
    for c in order:
        out[c] = np.argmax(belief[c]) if parent[c] < 0 else choice[c][out[parent[c]]]
    return out


# ---------------------------------------------------------------------------
# Checks
# ---------------------------------------------------------------------------


@nb.njit(cache=True)
def triangular_flags(f):
    """For a square matrix f: (lower triangular, positive diagonal, diagonal)."""
    d = f.shape[0]
    lower = True
    diagonal = True
    positive = True
    for a in range(d):
        if not f[a, a] > 0.0:
            positive = False
        for b in range(d):
            if b > a and f[a, b] != 0.0:
                lower = False
            if b < a and f[a, b] != 0.0:
                diagonal = False
    return lower, positive, diagonal and lower


def triangular_flags_ref(f):
    """NumPy twin of :func:`triangular_flags`."""
    lower = not np.any(np.triu(f, 1))
    return lower, bool(np.all(np.diag(f) > 0)), lower and not np.any(np.tril(f, -1))

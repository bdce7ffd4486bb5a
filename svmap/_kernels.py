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
# SV-MAP's annealing (step 3), one node's update at a time, and its start
# (step 2's max-product joint MAP). svmap.SVMAP and the finger's fused step
# (fingermouse._kernels.anneal_parts) both call these; a fused kernel inlines
# them around its own likelihood.
# ---------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def hyperbolic_temperature(t_max, m):
    """T_m = T_max / m at annealing step m = 1, 2, ... (the paper's schedule,
    a scalar or an array; :func:`svmap.schedules.hyperbolic_temperatures`
    is the list of them over m)."""
    return t_max / m


@nb.njit(cache=True, inline="always")
def hyperbolic_factor_scale(m):
    """1 / sqrt(m): a factor F of T_max (F F^T = T_max) times this is a factor
    of the temperature T_max / m of step m."""
    return 1.0 / math.sqrt(m)


@nb.njit(cache=True, inline="always", boundscheck=False, fastmath=_FAST)
def annealing_samples(mu, t_factor, m, e, antithetic, x, step, factor):
    """One node's annealing samples at step m: with F the factor ``t_factor``
    (d, d) of its T_max scaled to step m (``factor`` (d, d) receives it),
    ``x[h] = mu + F e[h]`` for the standard normal draws e (H, d) and, when
    ``antithetic``, ``x[H + h] = mu - F e[h]``; ``step[h] = F e[h]`` (H, d).
    x is (K, d), K = 2H or H."""
    h_n, d = e.shape
    scale = hyperbolic_factor_scale(m)
    for a in range(d):
        for b in range(d):
            factor[a, b] = t_factor[a, b] * scale
    for hh in range(h_n):
        for a in range(d):
            acc = 0.0
            for b in range(d):
                acc += e[hh, b] * factor[a, b]
            step[hh, a] = acc
            x[hh, a] = mu[a] + acc
            if antithetic:
                x[h_n + hh, a] = mu[a] - acc


def annealing_samples_ref(mu, t_factor, m, e, antithetic, x=None, step=None, factor=None):
    """NumPy twin of :func:`annealing_samples`; returns (x, step) (and fills
    the arrays given)."""
    f = t_factor * (1.0 / np.sqrt(m))
    st = e @ f.T
    out = np.concatenate([mu + st, mu - st]) if antithetic else mu + st
    for dst, src in ((x, out), (step, st), (factor, f)):
        if dst is not None:
            dst[: src.shape[0]] = src
    return out, st


@nb.njit(cache=True, inline="always", boundscheck=False, fastmath=_FAST)
def kde_prior_log(x, whiten, centres_t, log_w, log_norm, z, ones, terms):
    """log p(x) at one state x (d,) of a kernel-density prior given in
    whitened coordinates z = W x (``whiten`` W (d, d), centres as columns
    ``centres_t`` (d, L), log weights (L,), ``log_norm`` as in
    ``svmap.AnnealingProblem``); z (d,), ones (d,) and terms (L,) are scratch."""
    d = x.shape[0]
    for a in range(d):
        acc = 0.0
        for b in range(d):
            acc += whiten[a, b] * x[b]
        z[a] = acc
    return log_norm + kde_log_sum(z, centres_t, log_w, ones, terms)


def kde_prior_log_ref(x, whiten, centres_t, log_w, log_norm, *scratch):
    """NumPy twin of :func:`kde_prior_log` (x (d,) or (K, d))."""
    x2 = np.atleast_2d(x)
    d = x2.shape[1]
    white = kde_logpdf_ref(x2 @ whiten.T, np.asarray(centres_t).T, log_w, np.ones(d))
    out = white + log_norm + 0.5 * d * np.log(2 * np.pi)
    return out if np.ndim(x) == 2 else float(out[0])


@nb.njit(cache=True, inline="always", boundscheck=False, fastmath=_FAST)
def add_kde_prior(
    i, ll, x, k_n, mu, step, antithetic, whiten, centres_t, log_w, log_norm, lw, scratch
):
    """``lw[k] = ll[k] + log p_i(x[k])`` for node i's K annealing samples x
    (K, d) under its whitened kernel-density prior (as :func:`kde_prior_log`),
    from the stacked arrays of all nodes: mu (n, d), ``whiten`` (n, d, d),
    ``centres_t`` (n, d, L), ``log_w`` (n, L), ``log_norm`` (n,). With
    ``antithetic`` pairs ``x = mu_i +/- step`` (:func:`annealing_samples`,
    step (H, d)) each pair costs one pass over the centres
    (:func:`kde_pair_log_sums`). ``scratch``: (z (d,), g (d,), ones (d,),
    offsets (d, L), base (L,), terms (L,), terms2 (L,)).

    (Node i of stacked arrays rather than views of node i: numba compiles
    this form to the same floating-point operations as the kernel it was
    taken from, bit for bit.)"""
    z, g, ones, pair_offsets, pair_base, terms, terms2 = scratch
    d = x.shape[1]
    n_centres = centres_t.shape[2]
    h_n = step.shape[0]
    if antithetic:
        white = whiten[i]
        for a in range(d):
            acc = 0.0
            for b in range(d):
                acc += white[a, b] * mu[i, b]
            z[a] = acc
        for c in range(n_centres):
            sq = 0.0
            for a in range(d):
                off = z[a] - centres_t[i, a, c]
                pair_offsets[a, c] = off
                sq += off * off
            pair_base[c] = log_w[i, c] - 0.5 * sq
        for hh in range(h_n):
            for a in range(d):
                acc = 0.0
                for b in range(d):
                    acc += white[a, b] * step[hh, b]
                g[a] = acc
            plus, minus = kde_pair_log_sums(pair_offsets, pair_base, g, terms, terms2)
            lw[hh] = ll[hh] + log_norm[i] + plus
            lw[h_n + hh] = ll[h_n + hh] + log_norm[i] + minus
    else:
        for k in range(k_n):
            lw[k] = ll[k] + kde_prior_log(
                x[k], whiten[i], centres_t[i], log_w[i], log_norm[i], z, ones, terms
            )


def add_kde_prior_ref(
    i, ll, x, k_n, mu, step, antithetic, whiten, centres_t, log_w, log_norm, lw=None, scratch=None
):
    """NumPy twin of :func:`add_kde_prior`; returns lw[:k_n] (and fills the lw given)."""
    out = ll[:k_n] + kde_prior_log_ref(x[:k_n], whiten[i], centres_t[i], log_w[i], log_norm[i])
    if lw is not None:
        lw[:k_n] = out
    return out


@nb.njit(cache=True, inline="always", boundscheck=False, fastmath=_FAST)
def gaussian_edges_expected_log(
    i, x, k_n, mu, t_diag, m, edge_nodes, edge_a, edge_b, edge_c, lw, other_p
):
    """``lw[k] += sum_j E log psi_ij(x[k], x_j)`` over node i's Gaussian joint
    potentials (edges as in :func:`forest_max_product`), each neighbour j
    distributed N(mu[j], diag(T_m)) with ``T_m`` its annealing temperature
    ``hyperbolic_temperature(t_diag[j], m)``:
    ``E log psi = -c (|A x + b - A_j mu_j - b_j|^2 + tr(A_j T_m A_j^T))``.
    x (K, d), mu (n, d), t_diag (n, d); other_p (r,) is scratch."""
    d = x.shape[1]
    r_n = edge_b.shape[2]
    for e in range(edge_nodes.shape[0]):
        if edge_nodes[e, 0] == i:
            side, j = 0, edge_nodes[e, 1]
        elif edge_nodes[e, 1] == i:
            side, j = 1, edge_nodes[e, 0]
        else:
            continue
        tr = 0.0
        for r in range(r_n):
            acc = edge_b[e, 1 - side, r]
            for b in range(d):
                coef = edge_a[e, 1 - side, r, b]
                acc += coef * mu[j, b]
                tr += coef * coef * hyperbolic_temperature(t_diag[j, b], m)
            other_p[r] = acc
        for k in range(k_n):
            sq = tr
            for r in range(r_n):
                acc = edge_b[e, side, r] - other_p[r]
                for b in range(d):
                    acc += edge_a[e, side, r, b] * x[k, b]
                sq += acc * acc
            lw[k] -= edge_c[e] * sq


def gaussian_edges_expected_log_ref(
    i, x, k_n, mu, t_diag, m, edge_nodes, edge_a, edge_b, edge_c, lw, other_p=None
):
    """NumPy twin of :func:`gaussian_edges_expected_log` (in place on lw)."""
    for e, (a, b) in enumerate(edge_nodes):
        if i not in (a, b):
            continue
        side, j = (0, b) if a == i else (1, a)
        a_o, b_o = edge_a[e, 1 - side], edge_b[e, 1 - side]
        tr = np.sum(a_o**2 * (t_diag[j] / m))
        p = x[:k_n] @ edge_a[e, side].T + edge_b[e, side]
        lw[:k_n] -= edge_c[e] * (np.sum((p - (a_o @ mu[j] + b_o)) ** 2, axis=1) + tr)
    return lw


@nb.njit(cache=True, inline="always", boundscheck=False, fastmath=_FAST)
def annealed_mean(lw, x, k_n, mu, last_x, last_lw, weight):
    """The move of one annealing update: normalise the log weights ``lw[:k_n]``
    of the samples x (K, d) in place, set mu (d,) to their weighted mean and
    keep them (``last_x`` (K, d), ``last_lw`` (K,)). Returns False, changing
    nothing, when every weight is zero (no support around mu: it stays).
    ``weight`` (K,) is scratch."""
    d = x.shape[1]
    top = -np.inf
    for k in range(k_n):
        if lw[k] > top:
            top = lw[k]
    if top == -np.inf:
        return False
    tot = 0.0
    for k in range(k_n):
        wk = math.exp(lw[k] - top)
        weight[k] = wk
        tot += wk
    shift = top + math.log(tot)
    for a in range(d):
        mu[a] = 0.0
    for k in range(k_n):
        lw[k] -= shift
        w = weight[k] / tot
        for a in range(d):
            mu[a] += w * x[k, a]
        last_lw[k] = lw[k]
        for a in range(d):
            last_x[k, a] = x[k, a]
    return True


def annealed_mean_ref(lw, x, k_n, mu, last_x, last_lw, weight=None):
    """NumPy twin of :func:`annealed_mean`."""
    v = lw[:k_n]
    if not np.any(v > -np.inf):
        return False
    v -= np.logaddexp.reduce(v)
    mu[:] = np.exp(v) @ x[:k_n]
    last_x[:k_n], last_lw[:k_n] = x[:k_n], v
    return True


@nb.njit(cache=True, inline="always", boundscheck=False, fastmath=_FAST)
def max_product_start(particles, log_lik, unary, edges, forest, sweeps, mu, log_w):
    """SV-MAP's step 2 on particle sets (n, K, d) whose log-likelihoods
    ``log_lik`` (n, K) are known: their mean-field log weights ``log_w``
    (n, K) after ``sweeps`` sweeps (:func:`gaussian_mean_field`), and the
    annealing's start mu (n, d), the max-product joint MAP of ``unary``
    (n, K) (likelihood x prior; :func:`forest_max_product`). ``edges`` is
    ``MarkovNetwork.gaussian_edge_arrays()``, ``forest`` its ``forest_order()``."""
    edge_nodes, edge_a, edge_b, edge_c = edges
    for i in range(particles.shape[0]):
        log_w[i] = normalize_log_weights(log_lik[i])
    gaussian_mean_field(particles, log_lik, log_w, edge_nodes, edge_a, edge_b, edge_c, sweeps)
    best = forest_max_product(particles, unary, forest, edge_a, edge_b, edge_c)
    for i in range(particles.shape[0]):
        mu[i] = particles[i, best[i]]


def max_product_start_ref(particles, log_lik, unary, edges, forest, sweeps, mu, log_w):
    """NumPy twin of :func:`max_product_start`."""
    edge_nodes, edge_a, edge_b, edge_c = edges
    log_w[:] = [normalize_log_weights_ref(v) for v in log_lik]
    gaussian_mean_field_ref(particles, log_lik, log_w, edge_nodes, edge_a, edge_b, edge_c, sweeps)
    best = forest_max_product_ref(particles, unary, forest, edge_a, edge_b, edge_c)
    mu[:] = [particles[i, best[i]] for i in range(particles.shape[0])]


def fused_anneal_ref(score, problem, edges, forest, coupling=None):
    """NumPy twin of a package's fused annealing stage (the finger's
    ``anneal_parts``, the body's ``anneal_body``), made of the twins of the sweep
    kernels above: the max-product start from the particles, then the sweeps of
    annealed samples, KDE prior, expected edge potentials and weighted mean.
    ``score(i, x)`` is part ``i``'s log-likelihood of the states ``x`` (k, d),
    -inf where undefined; ``coupling(i, x, mu)``, if given, a log prior (k,)
    of part ``i``'s states given every part's current mean ``mu`` (n, d),
    added in the annealing sweeps only. Returns (mu, last_x, last_lw, updated,
    trace, particle_lw, final_ll) as the fused kernels do."""
    mu0, prior_centres, prior_log_w, prior_whiten, prior_log_norm = problem[:5]
    t_factor, t_diag, sweeps, draws, antithetic, particles, unconstrained_sweeps = problem[5:]
    n, d = mu0.shape
    centres_t = np.ascontiguousarray(prior_centres.transpose(0, 2, 1))
    mu = mu0.copy()
    particle_lw = np.empty(particles.shape[:2])
    if particles.shape[1] > 0:
        ll_p = np.array([score(i, particles[i]) for i in range(n)])
        unary = np.array([
            ll_p[i] + kde_prior_log_ref(
                particles[i], prior_whiten[i], centres_t[i], prior_log_w[i], prior_log_norm[i]
            )
            for i in range(n)
        ])  # fmt: skip
        max_product_start_ref(
            particles, ll_p, unary, edges, forest, unconstrained_sweeps, mu, particle_lw
        )
    k_n = draws.shape[2] * (2 if antithetic else 1)
    last_x = np.zeros((n, k_n, d))
    last_lw = np.full((n, k_n), -np.log(k_n))
    updated = np.zeros(n, bool)
    trace = [mu.copy()]
    s = 0
    for m, n_sw in enumerate(sweeps, start=1):
        for _ in range(n_sw):
            for i in range(n):
                x, step = annealing_samples_ref(mu[i], t_factor[i], m, draws[s, i], antithetic)
                ll = score(i, x)
                if coupling is not None:
                    ll = ll + coupling(i, x, mu)
                lw = add_kde_prior_ref(
                    i, ll, x, k_n, mu, step, antithetic, prior_whiten, centres_t,
                    prior_log_w, prior_log_norm,
                )  # fmt: skip
                gaussian_edges_expected_log_ref(i, x, k_n, mu, t_diag, m, *edges, lw)
                if annealed_mean_ref(lw, x, k_n, mu[i], last_x[i], last_lw[i]):
                    updated[i] = True
            trace.append(mu.copy())
            s += 1
    final_ll = np.array([score(i, mu[i : i + 1])[0] for i in range(n)])
    return mu, last_x, last_lw, updated, np.array(trace), particle_lw, final_ll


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

"""Numba kernels of the body tracker, each with a plain NumPy ``*_ref`` twin.

The likelihood of one part at K states in one call: the edge cue at points
along the quadrangle's two long sides, the appearance cue at points inside
it, and a soft shape term on the affine matrix. Deterministic; the tests
compare every kernel with its twin.

Images are indexed ``[row, col]``; template and image points are ``(x, y)``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from svmap import _kernels as sk
from svmap._kernels import (
    add_kde_prior,
    annealed_mean,
    annealing_samples,
    gaussian_edges_expected_log,
    kde_prior_log,
    max_product_start,
)

#: layout of the ``params`` vector of :func:`part_log_likelihood`
(
    P_W_EDGE,
    P_EDGE_C,
    P_W_APP,
    P_INV_APP2,
    P_APP_CAP,
    P_INV_ANISO2,
    P_INV_SCALE2,
    P_LENGTH,
    P_EDGE_OCC,
    P_APP_OCC,
) = range(10)
N_PARAMS = 10

#: fast math without the assumptions that break inf/NaN handling
_FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}


@nb.njit(cache=True, inline="always", boundscheck=False)
def _occluded(depth, rank, x, y):
    """Whether a part of depth ``rank`` is behind another at (x, y): the
    nearest pixel of ``depth`` (H, W) uint8 holds a larger rank."""
    xi = int(np.floor(x + 0.5))
    yi = int(np.floor(y + 0.5))
    if xi < 0 or yi < 0 or xi >= depth.shape[1] or yi >= depth.shape[0]:
        return False
    return depth[yi, xi] > rank


@nb.njit(cache=True, inline="always", boundscheck=False, fastmath=_FAST)
def _sample(img, x, y, out):
    """Bilinear sample of ``img`` (H, W, C) at (x, y) into ``out`` (C,);
    False (and ``out`` untouched) outside the image."""
    h, w, c = img.shape
    if not (x >= 0.0 and y >= 0.0 and x <= w - 1.0 and y <= h - 1.0):
        return False
    x0 = min(int(x), w - 2)
    y0 = min(int(y), h - 2)
    fx = x - x0
    fy = y - y0
    w00 = (1.0 - fx) * (1.0 - fy)
    w01 = fx * (1.0 - fy)
    w10 = (1.0 - fx) * fy
    w11 = fx * fy
    for k in range(c):
        out[k] = (
            w00 * img[y0, x0, k]
            + w01 * img[y0, x0 + 1, k]
            + w10 * img[y0 + 1, x0, k]
            + w11 * img[y0 + 1, x0 + 1, k]
        )
    return True


@nb.njit(cache=True, boundscheck=False, fastmath=_FAST, error_model="numpy")
def part_log_likelihood(
    states, edge_q, edge_t, app_q, app_ref, app_w, grad, colour, depth, rank, params
):
    """log phi of one part at K affine states.

    Parameters
    ----------
    states : (K, 6) float64
        ``(a11, a12, a21, a22, tx, ty)``: template (u, v) -> M q + t pixels.
    edge_q, edge_t : (Ne, 2) float64
        Template points on the sides and the side's template direction there.
    app_q : (Na, 2) float64
        Template points inside the quadrangle.
    app_ref : (Na, C) float32
        Their colours learned from the first frame.
    app_w : (Na,) float64
        Their weights; 0 for a point never seen (another part was in front
        in the first frame), which then scores as an occluded point. The
        appearance term is the weighted sum over the Na points divided by Na.
    grad : (H, W, 2) float32
        Image gradient (d/dx, d/dy) of the smoothed grey image.
    colour : (H, W, C) float32
        Smoothed colour image.
    depth : (H, W) uint8
        Depth rank of the part in front at each pixel (0: none), from the
        predicted positions of the other parts; a point where it exceeds
        ``rank`` is occluded and scores the fixed ``P_EDGE_OCC`` /
        ``P_APP_OCC`` instead of what the image shows.
    rank : int
        This part's depth rank (1 = furthest back).
    params : (10,) float64
        See ``P_*``: edge weight, edge saturation, appearance weight,
        1/sigma^2 of the colour distance, its cap, 1/sigma^2 of the
        anisotropy and of the log scale, the part's initial length, the
        scores of occluded edge and inside points.

    Returns
    -------
    (K,) float64
        ``w_e mean_e s/(s+c) - w_a mean_a min(d^2/sigma^2, cap) - shape``,
        s = |gradient . side normal|; ``-inf`` for a mirrored quadrangle.
    """
    k_n = states.shape[0]
    out = np.empty(k_n)
    g = np.empty(2)
    col = np.empty(colour.shape[2])
    for k in range(k_n):
        out[k] = _state_log_likelihood(
            states[k], 0.0, 0.0, edge_q, edge_t, app_q, app_ref, app_w, grad, colour, depth,
            rank, params, g, col,
        )  # fmt: skip
    return out


@nb.njit(cache=True, inline="always", boundscheck=False, fastmath=_FAST, error_model="numpy")
def _state_log_likelihood(
    state, ox, oy, edge_q, edge_t, app_q, app_ref, app_w, grad, colour, depth, rank, params, g, col
):
    """log phi of one part at one state (6,) whose translation is moved by
    (-ox, -oy) into the maps' pixels (:func:`part_log_likelihood`); g (2,)
    and col (C,) are scratch."""
    edge, app, shape = _state_terms(
        state, ox, oy, edge_q, edge_t, app_q, app_ref, app_w, grad, colour, depth, rank, params,
        g, col,
    )  # fmt: skip
    return edge - app - shape


@nb.njit(cache=True, inline="always", boundscheck=False, fastmath=_FAST, error_model="numpy")
def _state_terms(
    state, ox, oy, edge_q, edge_t, app_q, app_ref, app_w, grad, colour, depth, rank, params, g, col
):
    """The three terms of :func:`_state_log_likelihood` (log phi = edge -
    appearance - shape): (w_e mean_e s/(s+c), w_a mean_a rho, shape / 2);
    (-inf, 0, 0) for a mirrored quadrangle."""
    n_e = edge_q.shape[0]
    n_a = app_q.shape[0]
    inv_w = 1.0 / n_a if n_a > 0 else 0.0
    length = params[P_LENGTH]
    a11 = state[0]
    a12 = state[1]
    a21 = state[2]
    a22 = state[3]
    tx = state[4] - ox
    ty = state[5] - oy
    det = a11 * a22 - a12 * a21
    if not det > 0.0:
        return -np.inf, 0.0, 0.0
    # edge cue
    e_sum = 0.0
    for p in range(n_e):
        u = edge_q[p, 0]
        v = edge_q[p, 1]
        x = a11 * u + a12 * v + tx
        y = a21 * u + a22 * v + ty
        if _occluded(depth, rank, x, y):
            e_sum += params[P_EDGE_OCC]
        elif _sample(grad, x, y, g):
            dx = a11 * edge_t[p, 0] + a12 * edge_t[p, 1]
            dy = a21 * edge_t[p, 0] + a22 * edge_t[p, 1]
            nrm = np.sqrt(dx * dx + dy * dy)
            if nrm > 0.0:
                s = abs(g[0] * dy - g[1] * dx) / nrm
                e_sum += s / (s + params[P_EDGE_C])
    # appearance cue
    a_sum = 0.0
    for p in range(n_a):
        if app_w[p] == 0.0:  # never seen: scores as a hidden point
            a_sum += params[P_APP_OCC]
            continue
        u = app_q[p, 0]
        v = app_q[p, 1]
        x = a11 * u + a12 * v + tx
        y = a21 * u + a22 * v + ty
        rho = params[P_APP_CAP]
        if _occluded(depth, rank, x, y):
            rho = params[P_APP_OCC]
        elif _sample(colour, x, y, col):
            d2 = 0.0
            for c in range(col.shape[0]):
                diff = col[c] - app_ref[p, c]
                d2 += diff * diff
            rho = min(d2 * params[P_INV_APP2], params[P_APP_CAP])
        a_sum += app_w[p] * rho
    # shape: columns of M of equal length, orthogonal, length near the start's
    n1 = np.sqrt(a11 * a11 + a21 * a21)
    n2 = np.sqrt(a12 * a12 + a22 * a22)
    cos = (a11 * a12 + a21 * a22) / (n1 * n2)
    aniso = np.log(n1 / n2)
    scale = 0.5 * np.log(n1 * n2 / (length * length))
    shape = (aniso * aniso + cos * cos) * params[P_INV_ANISO2] + scale * scale * params[
        P_INV_SCALE2
    ]
    return params[P_W_EDGE] * e_sum / n_e, params[P_W_APP] * a_sum * inv_w, 0.5 * shape


@nb.njit(cache=True, boundscheck=False, fastmath=_FAST, error_model="numpy")
def part_log_likelihood_looks(
    states, edge_q, edge_t, app_q, app_ref, app_w, grad, colour, depth, rank, params
):
    """:func:`part_log_likelihood` and, from the same pass over the points,
    its appearance and shape terms alone (log phi with a zero edge weight:
    ``- w_a mean_a rho - shape``, ``-inf`` for a mirrored quadrangle) ->
    two (K,) arrays (the limb search's gate on a candidate's colours)."""
    k_n = states.shape[0]
    out = np.empty(k_n)
    looks = np.empty(k_n)
    g = np.empty(2)
    col = np.empty(colour.shape[2])
    for k in range(k_n):
        edge, app, shape = _state_terms(
            states[k], 0.0, 0.0, edge_q, edge_t, app_q, app_ref, app_w, grad, colour, depth,
            rank, params, g, col,
        )  # fmt: skip
        out[k] = edge - app - shape
        looks[k] = -app - shape if edge > -np.inf else -np.inf
    return out, looks


def part_log_likelihood_looks_ref(
    states, edge_q, edge_t, app_q, app_ref, app_w, grad, colour, depth, rank, params
):
    """NumPy twin of :func:`part_log_likelihood_looks`."""
    args = (states, edge_q, edge_t, app_q, app_ref, app_w, grad, colour, depth, rank)
    no_edge = np.array(params, dtype=float, copy=True)
    no_edge[P_W_EDGE] = 0.0
    return part_log_likelihood_ref(*args, params), part_log_likelihood_ref(*args, no_edge)


def _sample_ref(img: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear samples (P, C) of img (H, W, C) at pts (P, 2) and an inside mask."""
    h, w, _ = img.shape
    x, y = pts[:, 0], pts[:, 1]
    inside = (x >= 0) & (y >= 0) & (x <= w - 1) & (y <= h - 1)
    xc = np.where(inside, x, 0.0)
    yc = np.where(inside, y, 0.0)
    x0 = np.minimum(xc.astype(int), w - 2)
    y0 = np.minimum(yc.astype(int), h - 2)
    fx = (xc - x0)[:, None]
    fy = (yc - y0)[:, None]
    img = img.astype(np.float64)
    val = (
        (1 - fx) * (1 - fy) * img[y0, x0]
        + fx * (1 - fy) * img[y0, x0 + 1]
        + (1 - fx) * fy * img[y0 + 1, x0]
        + fx * fy * img[y0 + 1, x0 + 1]
    )
    return val, inside


def _occluded_ref(depth: np.ndarray, rank: int, pts: np.ndarray) -> np.ndarray:
    xi = np.floor(pts[:, 0] + 0.5).astype(int)
    yi = np.floor(pts[:, 1] + 0.5).astype(int)
    ok = (xi >= 0) & (yi >= 0) & (xi < depth.shape[1]) & (yi < depth.shape[0])
    out = np.zeros(pts.shape[0], dtype=bool)
    out[ok] = depth[yi[ok], xi[ok]] > rank
    return out


def part_log_likelihood_ref(
    states, edge_q, edge_t, app_q, app_ref, app_w, grad, colour, depth, rank, params
):
    """NumPy twin of :func:`part_log_likelihood`."""
    out = np.empty(states.shape[0])
    for k, x in enumerate(np.asarray(states, float)):
        m = np.array([[x[0], x[1]], [x[2], x[3]]])
        if not np.linalg.det(m) > 0:
            out[k] = -np.inf
            continue
        pe = edge_q @ m.T + x[4:6]
        d = edge_t @ m.T
        g, inside = _sample_ref(grad, pe)
        nrm = np.hypot(d[:, 0], d[:, 1])
        s = np.abs(g[:, 0] * d[:, 1] - g[:, 1] * d[:, 0]) / np.where(nrm > 0, nrm, 1.0)
        e = np.where(inside & (nrm > 0), s / (s + params[P_EDGE_C]), 0.0)
        e = np.where(_occluded_ref(depth, rank, pe), params[P_EDGE_OCC], e)
        pa = app_q @ m.T + x[4:6]
        c, inside_a = _sample_ref(colour, pa)
        d2 = np.sum((c - app_ref.astype(np.float64)) ** 2, axis=1) * params[P_INV_APP2]
        rho = np.where(inside_a, np.minimum(d2, params[P_APP_CAP]), params[P_APP_CAP])
        rho = np.where(_occluded_ref(depth, rank, pa), params[P_APP_OCC], rho)
        rho = np.where(app_w == 0, params[P_APP_OCC], rho)
        a_term = np.sum(np.where(app_w == 0, 1.0, app_w) * rho) / max(len(rho), 1)
        n1, n2 = np.hypot(m[0, 0], m[1, 0]), np.hypot(m[0, 1], m[1, 1])
        cos = (m[0, 0] * m[0, 1] + m[1, 0] * m[1, 1]) / (n1 * n2)
        scale = 0.5 * np.log(n1 * n2 / params[P_LENGTH] ** 2)
        shape = (np.log(n1 / n2) ** 2 + cos**2) * params[P_INV_ANISO2] + scale**2 * params[
            P_INV_SCALE2
        ]
        out[k] = params[P_W_EDGE] * np.mean(e) - params[P_W_APP] * a_term - 0.5 * shape
    return out


def appearance_map(blurred, inv_chroma, floor, inv_brightness):
    """The appearance map of a smoothed BGR image ``blurred`` (H, W, 3)
    float32: per pixel, with s = b + g + r + ``floor``, (b / s, g / s) times
    ``inv_chroma`` and log s times ``inv_brightness`` -> (H, W, 3) float32
    (``likelihood.compute_features``; float32 throughout). The sums and the
    map in numba (:func:`_brightness_sum`, :func:`_chroma_map`), the log by
    NumPy: numba's float32 log rounds differently by an ulp on about 1 % of
    the pixels, and the tracker amplifies such differences."""
    total = _brightness_sum(blurred, floor)
    log_s = np.log(total)
    log_s *= np.float32(inv_brightness)
    return _chroma_map(blurred, total, log_s, inv_chroma)


@nb.njit(cache=True, boundscheck=False)
def _brightness_sum(blurred, floor):
    """b + g + r + ``floor`` per pixel of ``blurred`` (H, W, 3) float32."""
    h, w, _ = blurred.shape
    out = np.empty((h, w), dtype=np.float32)
    fl = np.float32(floor)
    for y in range(h):
        for x in range(w):
            out[y, x] = blurred[y, x, 0] + blurred[y, x, 1] + blurred[y, x, 2] + fl
    return out


@nb.njit(cache=True, boundscheck=False)
def _chroma_map(blurred, total, log_s, inv_chroma):
    """(b / s, g / s) times ``inv_chroma`` and ``log_s`` per pixel -> (H, W, 3)."""
    h, w, _ = blurred.shape
    out = np.empty((h, w, 3), dtype=np.float32)
    k = np.float32(inv_chroma)
    for y in range(h):
        for x in range(w):
            q = k / total[y, x]
            out[y, x, 0] = blurred[y, x, 0] * q
            out[y, x, 1] = blurred[y, x, 1] * q
            out[y, x, 2] = log_s[y, x]
    return out


def appearance_map_ref(blurred, inv_chroma, floor, inv_brightness):
    """NumPy twin of :func:`appearance_map`."""
    c = np.asarray(blurred, dtype=np.float32)
    total = c[..., 0] + c[..., 1] + c[..., 2] + np.float32(floor)
    k = np.float32(inv_chroma)
    return np.dstack(
        [
            c[..., 0] * (k / total),
            c[..., 1] * (k / total),
            np.log(total) * np.float32(inv_brightness),
        ]
    )


@nb.njit(cache=True, boundscheck=False)
def sample_colours(states, app_q, colour):
    """Colours (Na, C) float32 at template points ``app_q`` under one state (6,)
    (zeros outside the image) and an inside mask (Na,)."""
    n_a = app_q.shape[0]
    out = np.zeros((n_a, colour.shape[2]), dtype=np.float32)
    inside = np.zeros(n_a, dtype=np.bool_)
    col = np.empty(colour.shape[2])
    for p in range(n_a):
        x = states[0] * app_q[p, 0] + states[1] * app_q[p, 1] + states[4]
        y = states[2] * app_q[p, 0] + states[3] * app_q[p, 1] + states[5]
        if _sample(colour, x, y, col):
            inside[p] = True
            for c in range(col.shape[0]):
                out[p, c] = col[c]
    return out, inside


def sample_colours_ref(states, app_q, colour):
    """NumPy twin of :func:`sample_colours`."""
    m = np.array([[states[0], states[1]], [states[2], states[3]]])
    val, inside = _sample_ref(colour, app_q @ m.T + states[4:6])
    return np.where(inside[:, None], val, 0.0).astype(np.float32), inside


# ---------------------------------------------------------------------------
# SV-MAP's steps 2 and 3 of one frame in one call (svmap.SVMAP(annealer=))
# ---------------------------------------------------------------------------


@nb.njit(cache=True, inline="always", boundscheck=False, fastmath=_FAST)
def _score_part(i, x, k_n, parts, image, g, col, out):
    """log phi of part i at its states ``x[:k_n]`` into ``out[:k_n]``
    (:func:`part_log_likelihood`); ``parts`` (edge_q, edge_t, app_q,
    app_ref, app_w, ranks, params) stacked per part, ``image`` (grad,
    colour, depth, ox, oy) with (ox, oy) the maps' origin in the frame."""
    edge_q, edge_t, app_q, app_ref, app_w, ranks, params = parts
    grad, colour, depth, ox, oy = image
    for k in range(k_n):
        out[k] = _state_log_likelihood(
            x[k], ox, oy, edge_q[i], edge_t[i], app_q[i], app_ref[i], app_w[i], grad, colour,
            depth, ranks[i], params[i], g, col,
        )  # fmt: skip


@nb.njit(cache=True, boundscheck=False, fastmath=_FAST)
def anneal_body(problem, edges, forest, parts, image):
    """SV-MAP's steps 2 and 3 (``svmap.SVMAP``) for the body's n parts in one
    call: svmap's sweep kernels (``svmap._kernels``: :func:`max_product_start`,
    :func:`annealing_samples`, :func:`add_kde_prior`,
    :func:`gaussian_edges_expected_log`, :func:`annealed_mean`) around the
    parts' likelihood (:func:`_score_part`), the same loop as the finger's
    ``fingermouse._kernels.anneal_parts``.

    problem : tuple
        The fields of ``svmap.AnnealingProblem`` in order (mu, prior_centres,
        prior_log_w, prior_whiten, prior_log_norm, t_factor, t_diag, sweeps,
        draws, antithetic, particles (n, K, d), unconstrained_iterations).
        With K > 0 step 2 runs on the particles and the annealing starts at
        their max-product joint MAP; with K = 0 it starts at mu.
    edges, forest : tuple
        ``MarkovNetwork.gaussian_edge_arrays()`` and ``forest_order()``.
    parts, image : tuple
        As :func:`_score_part`.

    Returns mu (n, d), last samples (n, K, d), their log weights (n, K),
    updated (n,), the means after every sweep (S + 1, n, d), the particles'
    log weights (n, K) and the log-likelihood at each final mean (n,).
    """
    mu0, prior_centres, prior_log_w, prior_whiten, prior_log_norm = problem[:5]
    t_factor, t_diag, sweeps, draws, antithetic, particles, unconstrained_sweeps = problem[5:]
    n, d = mu0.shape
    n_sweeps, _, h_n, _ = draws.shape
    k_n = 2 * h_n if antithetic else h_n
    k_p = particles.shape[1]
    n_centres = prior_centres.shape[1]
    centres_t = np.empty((n, d, n_centres))
    for i in range(n):
        centres_t[i] = prior_centres[i].T
    g = np.empty(2)
    col = np.empty(image[1].shape[2])
    ll = np.empty(max(k_n, k_p, 1))
    prior_scratch = (
        np.empty(d), np.empty(d), np.ones(d), np.empty((d, n_centres)), np.empty(n_centres),
        np.empty(n_centres), np.empty(n_centres),
    )  # fmt: skip
    z, ones, terms = prior_scratch[0], prior_scratch[2], prior_scratch[5]
    mu = mu0.copy()
    particle_lw = np.empty((n, k_p))
    if k_p > 0:
        ll_p = np.empty((n, k_p))
        unary = np.empty((n, k_p))
        for i in range(n):
            _score_part(i, particles[i], k_p, parts, image, g, col, ll)
            for k in range(k_p):
                v = ll[k] if not math.isnan(ll[k]) else -np.inf
                ll_p[i, k] = v
                unary[i, k] = v + kde_prior_log(
                    particles[i, k], prior_whiten[i], centres_t[i], prior_log_w[i],
                    prior_log_norm[i], z, ones, terms,
                )  # fmt: skip
        max_product_start(
            particles, ll_p, unary, edges, forest, unconstrained_sweeps, mu, particle_lw
        )
    edge_nodes, edge_a, edge_b, edge_c = edges
    last_x = np.zeros((n, k_n, d))
    last_lw = np.full((n, k_n), -math.log(k_n))
    updated = np.zeros(n, np.bool_)
    trace = np.empty((n_sweeps + 1, n, d))
    trace[0] = mu
    x, step, factor = np.empty((k_n, d)), np.empty((h_n, d)), np.empty((d, d))
    lw, weight, other_p = np.empty(k_n), np.empty(k_n), np.empty(edge_b.shape[2])
    s = 0
    for m in range(1, sweeps.shape[0] + 1):
        for _ in range(sweeps[m - 1]):
            for i in range(n):
                annealing_samples(mu[i], t_factor[i], m, draws[s, i], antithetic, x, step, factor)
                _score_part(i, x, k_n, parts, image, g, col, ll)
                for k in range(k_n):
                    if math.isnan(ll[k]):
                        ll[k] = -np.inf
                add_kde_prior(
                    i, ll, x, k_n, mu, step, antithetic, prior_whiten, centres_t,
                    prior_log_w, prior_log_norm, lw, prior_scratch,
                )  # fmt: skip
                gaussian_edges_expected_log(
                    i, x, k_n, mu, t_diag, m, edge_nodes, edge_a, edge_b, edge_c, lw, other_p
                )
                if annealed_mean(lw, x, k_n, mu[i], last_x[i], last_lw[i], weight):
                    updated[i] = True
            trace[s + 1] = mu
            s += 1
    final_ll = np.empty(n)
    for i in range(n):
        _score_part(i, mu[i : i + 1], 1, parts, image, g, col, ll)
        final_ll[i] = ll[0]
    return mu, last_x, last_lw, updated, trace, particle_lw, final_ll


def anneal_body_ref(problem, edges, forest, parts, image):
    """NumPy twin of :func:`anneal_body`: svmap's twin of the same sweep
    (:func:`svmap._kernels.fused_anneal_ref`) around the body's part likelihood."""
    edge_q, edge_t, app_q, app_ref, app_w, ranks, params = parts
    grad, colour, depth, ox, oy = image

    def score(i, x):
        local = np.array(x, dtype=float, ndmin=2)
        local[:, 4] -= ox
        local[:, 5] -= oy
        out = part_log_likelihood_ref(
            local, edge_q[i], edge_t[i], app_q[i], app_ref[i], app_w[i], grad, colour, depth,
            int(ranks[i]), params[i],
        )  # fmt: skip
        return np.where(np.isnan(out), -np.inf, out)

    return sk.fused_anneal_ref(score, problem, edges, forest)


# ---------------------------------------------------------------------------
# The limb search's grid (walker.body_tracking.refind.refind_chain)
# ---------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def _wrap(a):
    """Angle (rad) in [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@nb.njit(cache=True, inline="always")
def _segment(x, start_x, start_y, hang, length, sgn):
    """``refind._segment_states`` of one part into ``x`` (6,)."""
    dx = sgn * math.sin(hang) * length
    dy = math.cos(hang) * length
    x[0] = dx
    x[1] = -dy
    x[2] = dy
    x[3] = dx
    x[4] = start_x
    x[5] = start_y


@nb.njit(cache=True, boundscheck=False, fastmath=_FAST, error_model="numpy")
def chain_grid_best(
    joint, hang, bend, lengths, sgn, arm, angles, inv2, floor, looks_offset, chain, states,
    parts, image,
):  # fmt: skip
    """The best configuration of a limb on a grid of its two angles.

    The upper part ``chain[0]`` hangs from ``joint`` (2,) at each angle of
    ``hang`` (rad, 0 straight down, positive forward for ``sgn`` = +1), the
    lower part ``chain[1]`` from its end, bent by each of ``bend`` (rad:
    forward for an ``arm``, back for a leg); ``lengths`` (2,) px. A
    configuration competes when its lower part's log phi is finite and >=
    ``floor``, and (unless ``looks_offset`` is NaN) its appearance and shape
    terms plus ``looks_offset`` are >= 0. Its score is log phi_upper + log
    phi_lower - inv2 min_k (wrap(hang - angles[k, 0])^2 + wrap(hang_lower -
    angles[k, 1])^2) (``angles`` (m, 2): the prior's centres, the nearest
    counts) plus the log phi of every further part ``chain[2:]`` (a
    hand, a foot) moved rigidly with the lower part from its state in
    ``states`` (n, 6). ``parts``, ``image``: as :func:`_score_part`.

    Returns (best score, its hang, its bend): the first best in the order
    hang-major; (-inf, hang[0], bend[0]) when none competes.
    """
    edge_q, edge_t, app_q, app_ref, app_w, ranks, params = parts
    grad, colour, depth, ox, oy = image
    g = np.empty(2)
    col = np.empty(colour.shape[2])
    up = np.empty(6)
    lo = np.empty(6)
    xd = np.empty(6)
    gate_looks = not math.isnan(looks_offset)
    iu, il = chain[0], chain[1]
    old = states[il]
    det = old[0] * old[3] - old[1] * old[2]
    best, best_h, best_b = -np.inf, hang[0], bend[0]
    for a in range(hang.shape[0]):
        h = hang[a]
        _segment(up, joint[0], joint[1], h, lengths[0], sgn)
        s_up = np.nan  # scored when a configuration at this angle first competes
        for b in range(bend.shape[0]):
            hl = h + bend[b] if arm else h - bend[b]
            _segment(lo, joint[0] + up[0], joint[1] + up[2], hl, lengths[1], sgn)
            edge, app, shape = _state_terms(
                lo, ox, oy, edge_q[il], edge_t[il], app_q[il], app_ref[il], app_w[il], grad,
                colour, depth, ranks[il], params[il], g, col,
            )  # fmt: skip
            s_lo = edge - app - shape
            if not (s_lo > -np.inf and s_lo < np.inf and s_lo >= floor):
                continue
            if gate_looks and not (-app - shape + looks_offset >= 0.0):
                continue
            if math.isnan(s_up):
                s_up = _state_log_likelihood(
                    up, ox, oy, edge_q[iu], edge_t[iu], app_q[iu], app_ref[iu], app_w[iu], grad,
                    colour, depth, ranks[iu], params[iu], g, col,
                )  # fmt: skip
            d2 = np.inf
            for k in range(angles.shape[0]):
                du = _wrap(h - angles[k, 0])
                dl = _wrap(hl - angles[k, 1])
                d2 = min(d2, du * du + dl * dl)
            total = s_up + s_lo - inv2 * d2
            if chain.shape[0] > 2:
                # r = M_lo M_old^-1 carries a part below rigidly with the lower part
                r00 = (lo[0] * old[3] - lo[1] * old[2]) / det
                r01 = (lo[1] * old[0] - lo[0] * old[1]) / det
                r10 = (lo[2] * old[3] - lo[3] * old[2]) / det
                r11 = (lo[3] * old[0] - lo[2] * old[1]) / det
                for c in range(2, chain.shape[0]):
                    x = states[chain[c]]
                    xd[0] = r00 * x[0] + r01 * x[2]
                    xd[1] = r00 * x[1] + r01 * x[3]
                    xd[2] = r10 * x[0] + r11 * x[2]
                    xd[3] = r10 * x[1] + r11 * x[3]
                    tx, ty = x[4] - old[4], x[5] - old[5]
                    xd[4] = r00 * tx + r01 * ty + lo[4]
                    xd[5] = r10 * tx + r11 * ty + lo[5]
                    d = chain[c]
                    total += _state_log_likelihood(
                        xd, ox, oy, edge_q[d], edge_t[d], app_q[d], app_ref[d], app_w[d], grad,
                        colour, depth, ranks[d], params[d], g, col,
                    )  # fmt: skip
            if total > best:
                best, best_h, best_b = total, h, bend[b]
    return best, best_h, best_b


def chain_grid_best_ref(
    joint, hang, bend, lengths, sgn, arm, angles, inv2, floor, looks_offset, chain, states,
    parts, image,
):  # fmt: skip
    """NumPy twin of :func:`chain_grid_best`."""
    edge_q, edge_t, app_q, app_ref, app_w, ranks, params = parts
    grad, colour, depth, ox, oy = image

    def scores(i, x):
        local = np.array(x, dtype=float, ndmin=2)
        local[:, 4] -= ox
        local[:, 5] -= oy
        args = (local, edge_q[i], edge_t[i], app_q[i], app_ref[i], app_w[i], grad, colour, depth)
        return part_log_likelihood_looks_ref(*args, int(ranks[i]), params[i])

    def segment(start, h, length):
        dx, dy = sgn * np.sin(h) * length, np.cos(h) * length
        return np.stack([dx, -dy, dy, dx, start[:, 0], start[:, 1]], axis=1)

    hh, bb = (a.ravel() for a in np.meshgrid(hang, bend, indexing="ij"))
    hl = hh + bb if arm else hh - bb
    up = segment(np.broadcast_to(joint, (hh.size, 2)), hh, lengths[0])
    lo = segment(up[:, 4:6] + up[:, [0, 2]], hl, lengths[1])
    s_lo, look = scores(chain[1], lo)
    ok = np.isfinite(s_lo) & (s_lo >= floor)
    if not np.isnan(looks_offset):
        ok &= look + looks_offset >= 0.0
    centres = np.asarray(angles, dtype=float).reshape(-1, 2)
    d2 = np.min(_wrap_ref(hh[None] - centres[:, :1]) ** 2
                + _wrap_ref(hl[None] - centres[:, 1:]) ** 2, axis=0)  # fmt: skip
    total = scores(chain[0], up)[0] + s_lo - inv2 * d2
    old = states[chain[1]]
    r = lo[:, :4].reshape(-1, 2, 2) @ np.linalg.inv(old[:4].reshape(2, 2))
    for c in chain[2:]:
        x = states[c]
        moved = np.empty((hh.size, 6))
        moved[:, :4] = (r @ x[:4].reshape(2, 2)).reshape(-1, 4)
        moved[:, 4:6] = r @ (x[4:6] - old[4:6]) + lo[:, 4:6]
        total = total + scores(c, moved)[0]
    total = np.where(ok & np.isfinite(total), total, -np.inf)
    k = int(np.argmax(total))
    return float(total[k]), float(hh[k]), float(bb[k])


def _wrap_ref(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi

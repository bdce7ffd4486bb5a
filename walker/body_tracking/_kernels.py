"""Numba kernels of the body tracker, each with a plain NumPy ``*_ref`` twin.

The likelihood of one part at K states in one call: the edge cue at points
along the quadrangle's two long sides, the appearance cue at points inside
it, and a soft shape term on the affine matrix. Deterministic; the tests
compare every kernel with its twin.

Images are indexed ``[row, col]``; template and image points are ``(x, y)``.
"""

from __future__ import annotations

import numba as nb
import numpy as np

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
    n_e = edge_q.shape[0]
    n_a = app_q.shape[0]
    inv_w = 1.0 / n_a if n_a > 0 else 0.0
    length = params[P_LENGTH]
    for k in range(k_n):
        a11 = states[k, 0]
        a12 = states[k, 1]
        a21 = states[k, 2]
        a22 = states[k, 3]
        tx = states[k, 4]
        ty = states[k, 5]
        det = a11 * a22 - a12 * a21
        if not det > 0.0:
            out[k] = -np.inf
            continue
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
        out[k] = params[P_W_EDGE] * e_sum / n_e - params[P_W_APP] * a_sum * inv_w - 0.5 * shape
    return out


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

"""Numba kernels of the tracking stage (:mod:`walker.hwta`), each with a plain NumPy twin.

The ``*_ref`` functions are the readable NumPy definitions; tests assert that
both agree. Kernels are deterministic and take no random draws: the chamfer
SSD of the anchor search, the flow residuals of the limb tracking and the
outline cost of the edge refinement.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__: list[str] = []


# ---------------------------------------------------------------------------
# Tracking stage (:mod:`walker.hwta`): anchor search by chamfer SSD
# ---------------------------------------------------------------------------
#
# The anchor search compares a data frame's edges with model edge images at
# a few poses near an anchor (pose 0) or complement anchor (pose 0.5). The
# cost is a phase-filtered, truncated *squared* chamfer distance -- an SSD of
# the distance images at the edge pixels (Cheng & Moura Eq. 10 applied to
# edges rather than grey levels)::
#
#     c(d, dtheta) = min(d, tau)^2 / tau^2  if dtheta <= tol  else 1
#     forward  = mean over data edge pixels i  of c(D_model(x_i - t), ...)
#     reverse  = mean over model edge pixels j of c(D_data(m_j + t), ...)
#     cost     = (1 - w_rev) * forward + w_rev * reverse
#
# minimised over the integer offsets ``|tx - tx0[p]|, |ty - ty0[p]| <= max_shift``
# around a search centre per candidate ``p``. Pixels
# falling outside the maps cost 1. ``n_data >= K`` is the forward
# denominator: data pixels left out by the caller (too far from every
# candidate to be matched) cost 1 each. Model maps are ``(P, h, w)`` (one
# per candidate) with edge pixels concatenated and ``offsets`` (P + 1,).


@nb.njit(cache=True, fastmath=False)
def _ssd_directed(xs, ys, os, tx, ty, dist, phase, tau, tol):
    """Sum of the truncated squared chamfer cost of points (xs + tx, ys + ty)."""
    n = xs.shape[0]
    h, w = dist.shape
    acc = 0.0
    for i in range(n):
        x = xs[i] + tx
        y = ys[i] + ty
        if x < 0 or y < 0 or x >= w or y >= h:
            acc += 1.0
            continue
        c = float(dist[y, x]) / tau
        c = c if c < 1.0 else 1.0
        dth = abs(float(os[i]) - float(phase[y, x]))
        dth = min(dth, math.pi - dth)
        acc += c * c if dth <= tol else 1.0
    return acc


@nb.njit(cache=True, fastmath=False)
def chamfer_ssd(
    xs,
    ys,
    os,
    n_data,
    data_dist,
    data_phase,
    model_dist,
    model_phase,
    mx,
    my,
    mo,
    offsets,
    tx0,
    ty0,
    max_shift,
    tau,
    tol,
    w_rev,
):
    """Symmetric chamfer SSD of one frame against P model candidates.

    Returns
    -------
    cost : (P,) float64
        Smallest cost over the offsets within ``max_shift`` of ``(tx0[p],
        ty0[p])`` (ties: the first in row-major ``(ty, tx)`` order).
    tx, ty : (P,) int64
        The minimising offset (model pixel ``m`` lies on data pixel ``m + t``).
    """
    n_pose = model_dist.shape[0]
    r = max_shift
    cost = np.empty(n_pose)
    btx = np.zeros(n_pose, dtype=np.int64)
    bty = np.zeros(n_pose, dtype=np.int64)
    n_far = float(n_data - xs.shape[0])
    for p in range(n_pose):
        a, b = offsets[p], offsets[p + 1]
        best = np.inf
        for ty in range(ty0[p] - r, ty0[p] + r + 1):
            for tx in range(tx0[p] - r, tx0[p] + r + 1):
                fwd = 1.0
                if n_data > 0:
                    s = _ssd_directed(xs, ys, os, -tx, -ty, model_dist[p], model_phase[p], tau, tol)
                    fwd = (s + n_far) / n_data
                rev = 1.0
                if b > a:
                    s = _ssd_directed(
                        mx[a:b], my[a:b], mo[a:b], tx, ty, data_dist, data_phase, tau, tol
                    )
                    rev = s / (b - a)
                v = (1.0 - w_rev) * fwd + w_rev * rev
                if v < best:
                    best = v
                    btx[p] = tx
                    bty[p] = ty
        cost[p] = best
    return cost, btx, bty


def _ssd_directed_ref(xs, ys, os, tx, ty, dist, phase, tau, tol):
    """NumPy twin of the directed squared chamfer sum."""
    h, w = dist.shape
    x = xs.astype(np.int64) + tx
    y = ys.astype(np.int64) + ty
    ok = (x >= 0) & (y >= 0) & (x < w) & (y < h)
    c = np.minimum(dist[y[ok], x[ok]].astype(np.float64) / tau, 1.0)
    dth = np.abs(os[ok].astype(np.float64) - phase[y[ok], x[ok]].astype(np.float64))
    dth = np.minimum(dth, np.pi - dth)
    return float(np.sum(np.where(dth <= tol, c * c, 1.0)) + np.count_nonzero(~ok))


def chamfer_ssd_ref(
    xs,
    ys,
    os,
    n_data,
    data_dist,
    data_phase,
    model_dist,
    model_phase,
    mx,
    my,
    mo,
    offsets,
    tx0,
    ty0,
    max_shift,
    tau,
    tol,
    w_rev,
):
    """NumPy twin of :func:`chamfer_ssd` (same search order and tie-breaking)."""
    n_pose = model_dist.shape[0]
    cost = np.empty(n_pose)
    btx = np.zeros(n_pose, dtype=np.int64)
    bty = np.zeros(n_pose, dtype=np.int64)
    n_far = float(n_data - xs.shape[0])
    for p in range(n_pose):
        a, b = offsets[p], offsets[p + 1]
        best = np.inf
        for ty in range(ty0[p] - max_shift, ty0[p] + max_shift + 1):
            for tx in range(tx0[p] - max_shift, tx0[p] + max_shift + 1):
                fwd = 1.0
                if n_data > 0:
                    s = _ssd_directed_ref(
                        xs, ys, os, -tx, -ty, model_dist[p], model_phase[p], tau, tol
                    )
                    fwd = (s + n_far) / n_data
                rev = 1.0
                if b > a:
                    s = _ssd_directed_ref(
                        mx[a:b], my[a:b], mo[a:b], tx, ty, data_dist, data_phase, tau, tol
                    )
                    rev = s / (b - a)
                v = (1.0 - w_rev) * fwd + w_rev * rev
                if v < best:
                    best, btx[p], bty[p] = v, tx, ty
        cost[p] = best
    return cost, btx, bty


__all__ += ["chamfer_ssd", "chamfer_ssd_ref"]


# ---------------------------------------------------------------------------
# Tracking stage (:mod:`walker.hwta`): flow constraint of the limb manipulators
# ---------------------------------------------------------------------------
#
# Template pixels ``xy0`` (M, 2) of frame t-1, each on part ``part[i]``, move
# rigidly with their part from the pose of frame t-1 (part frames ``o0``
# (12, 2) origins and ``a0`` (12,) axis angles, radians) to the current
# estimate for frame t (``o1``, ``a1``): ``x' = R(a1 - a0)(x - o0) + o1``.
# The kernel samples frame t and its gradient at ``x'`` (bilinear, border
# replicated), and returns the residual ``r = I_t(x') - templ``, the
# Jacobian row ``dI_t(x')/dq = grad I . dx'/dq`` of the 14 DOF (torso offset,
# then the 12 angles: ``sgn[part, j] * ((x'_y - pv_y[j]) gx - (x'_x - pv_x[j]) gy)``,
# ``sgn`` already scaled by direction and degrees -> radians), and whether
# ``x'`` shows the same part (labels ``lab``, and ``ok`` True) in frame t.


@nb.njit(cache=True, fastmath=False)
def _bilinear(img, x, y):
    h, w = img.shape
    x = min(max(x, 0.0), w - 1.0)
    y = min(max(y, 0.0), h - 1.0)
    x0 = int(math.floor(x))
    y0 = int(math.floor(y))
    x1 = min(x0 + 1, w - 1)
    y1 = min(y0 + 1, h - 1)
    fx = x - x0
    fy = y - y0
    top = (1.0 - fx) * img[y0, x0] + fx * img[y0, x1]
    bot = (1.0 - fx) * img[y1, x0] + fx * img[y1, x1]
    return (1.0 - fy) * top + fy * bot


@nb.njit(cache=True, fastmath=False)
def flow_residuals(xy0, part, templ, o0, a0, o1, a1, pv, sgn, img, gx, gy, lab, ok):
    """Residuals, Jacobian rows and visibility of the warped template pixels.

    Returns
    -------
    r : (M,) float64
    jac : (M, 14) float64
    vis : (M,) bool
    """
    m = xy0.shape[0]
    n_ang = sgn.shape[1]
    h, w = lab.shape
    r = np.empty(m)
    jac = np.empty((m, 2 + n_ang))
    vis = np.empty(m, dtype=np.bool_)
    for i in range(m):
        k = part[i]
        da = a1[k] - a0[k]
        c = math.cos(da)
        s = math.sin(da)
        dx = xy0[i, 0] - o0[k, 0]
        dy = xy0[i, 1] - o0[k, 1]
        x = c * dx - s * dy + o1[k, 0]
        y = s * dx + c * dy + o1[k, 1]
        r[i] = _bilinear(img, x, y) - templ[i]
        g_x = _bilinear(gx, x, y)
        g_y = _bilinear(gy, x, y)
        jac[i, 0] = g_x
        jac[i, 1] = g_y
        for j in range(n_ang):
            sj = sgn[k, j]
            if sj == 0.0:
                jac[i, 2 + j] = 0.0
            else:
                jac[i, 2 + j] = sj * ((y - pv[j, 1]) * g_x - (x - pv[j, 0]) * g_y)
        xi = int(math.floor(x + 0.5))
        yi = int(math.floor(y + 0.5))
        if xi < 0 or yi < 0 or xi >= w or yi >= h:
            vis[i] = False
        else:
            vis[i] = lab[yi, xi] == k + 1 and ok[yi, xi]
    return r, jac, vis


def _bilinear_ref(img, x, y):
    """NumPy twin of the bilinear sampler (vectorised, border replicated)."""
    h, w = img.shape
    x = np.clip(x, 0.0, w - 1.0)
    y = np.clip(y, 0.0, h - 1.0)
    x0 = np.floor(x).astype(np.int64)
    y0 = np.floor(y).astype(np.int64)
    x1 = np.minimum(x0 + 1, w - 1)
    y1 = np.minimum(y0 + 1, h - 1)
    fx = x - x0
    fy = y - y0
    im = img.astype(np.float64)
    top = (1.0 - fx) * im[y0, x0] + fx * im[y0, x1]
    bot = (1.0 - fx) * im[y1, x0] + fx * im[y1, x1]
    return (1.0 - fy) * top + fy * bot


def flow_residuals_ref(xy0, part, templ, o0, a0, o1, a1, pv, sgn, img, gx, gy, lab, ok):
    """NumPy twin of :func:`flow_residuals`."""
    h, w = lab.shape
    da = (a1 - a0)[part]
    c, s = np.cos(da), np.sin(da)
    d = xy0 - o0[part]
    x = c * d[:, 0] - s * d[:, 1] + o1[part, 0]
    y = s * d[:, 0] + c * d[:, 1] + o1[part, 1]
    r = _bilinear_ref(img, x, y) - templ
    g_x = _bilinear_ref(gx, x, y)
    g_y = _bilinear_ref(gy, x, y)
    sg = sgn[part]  # (M, 12)
    ang = sg * (
        (y[:, None] - pv[None, :, 1]) * g_x[:, None] - (x[:, None] - pv[None, :, 0]) * g_y[:, None]
    )
    jac = np.concatenate([g_x[:, None], g_y[:, None], np.where(sg == 0.0, 0.0, ang)], axis=1)
    xi = np.floor(x + 0.5).astype(np.int64)
    yi = np.floor(y + 0.5).astype(np.int64)
    inside = (xi >= 0) & (yi >= 0) & (xi < w) & (yi < h)
    xc, yc = np.clip(xi, 0, w - 1), np.clip(yi, 0, h - 1)
    vis = inside & (lab[yc, xc] == part + 1) & ok[yc, xc]
    return r, jac, vis


__all__ += ["flow_residuals", "flow_residuals_ref"]


# --------------------------------------------------------------------------- edge refinement
# (walker.hwta.refine): the cost of one chain's outline on a grid of angle departures.
# Segment k of the chain (a part) turns by turn_k = turn_sign * direction * sum_{i <= k}
# signs_i * d_i (radians) and hangs from joint_k, with joint_0 = pivots_0 and joint_{k+1} =
# joint_k + R(turn_k) (pivots_{k+1} - pivots_k); an outline point x of segment k goes to
# joint_k + R(turn_k) (x - pivots_k), its normal orientation to (o + turn_k) mod pi. Each
# point costs min(dist, truncate)^2 at its nearest pixel when the nearest edge's orientation
# is within tol of its own, else truncate^2 (also off the map); the cost is the mean.


@nb.njit(cache=True, fastmath=False)
def chain_grid_cost(
    xy, orient, seg, pivots, signs, turn_sign, axes, counts, dist, phase, truncate, tol
):
    """Mean outline cost at every point of the grid ``axes[0][:counts[0]] x ...`` (row-major).

    ``xy`` (P, 2) and ``orient`` (P,) float64 base outline points, ``seg`` (P,) int64
    segment index, ``pivots`` (K, 2), ``signs`` (K,), ``axes`` (K, G) float64 radians
    padded, ``counts`` (K,) int64, ``dist``/``phase`` (h, w) float32. Returns a flat (prod
    counts,) float64 array.

    Segment k moves with the first k + 1 angles only, so its points' summed cost is
    computed once per value of that prefix of the grid (``prod(counts[:k + 1])``
    times, not once per grid point) and the grid's costs are sums of those.
    """
    n_ang = counts.shape[0]
    total = 1
    for k in range(n_ang):
        total *= counts[k]
    h, w = dist.shape
    out = np.zeros(total)
    n_pts = xy.shape[0]
    t2 = truncate * truncate
    # the points of each segment, in order
    order = np.argsort(seg, kind="mergesort")
    start = np.zeros(n_ang + 1, np.int64)
    for p in range(n_pts):
        start[seg[p] + 1] += 1
    for k in range(n_ang):
        start[k + 1] += start[k]
    # each point relative to its segment's pivot, and its orientation, in segment order
    rx = np.empty(n_pts)
    ry = np.empty(n_pts)
    ro = np.empty(n_pts)
    for r in range(n_pts):
        p = order[r]
        rx[r] = xy[p, 0] - pivots[seg[p], 0]
        ry[r] = xy[p, 1] - pivots[seg[p], 1]
        ro[r] = orient[p]
    pi = math.pi
    idx = np.zeros(n_ang, np.int64)
    turn = np.zeros(n_ang)
    jx = np.zeros(n_ang)
    jy = np.zeros(n_ang)
    cs = np.zeros(n_ang)
    sn = np.zeros(n_ang)
    n_prefix = 1
    for k in range(n_ang):
        n_prefix *= counts[k]
        below = total // n_prefix  # grid points per value of this prefix
        for q in range(n_prefix):
            rem = q
            for i in range(k, -1, -1):
                idx[i] = rem % counts[i]
                rem //= counts[i]
            acc = 0.0
            for i in range(k + 1):
                acc += signs[i] * axes[i, idx[i]]
                turn[i] = turn_sign * acc
                cs[i] = math.cos(turn[i])
                sn[i] = math.sin(turn[i])
                if i == 0:
                    jx[0] = pivots[0, 0]
                    jy[0] = pivots[0, 1]
                else:
                    dx = pivots[i, 0] - pivots[i - 1, 0]
                    dy = pivots[i, 1] - pivots[i - 1, 1]
                    jx[i] = jx[i - 1] + cs[i - 1] * dx - sn[i - 1] * dy
                    jy[i] = jy[i - 1] + sn[i - 1] * dx + cs[i - 1] * dy
            c = 0.0
            ck, sk, jxk, jyk, tk = cs[k], sn[k], jx[k], jy[k], turn[k]
            for r in range(start[k], start[k + 1]):
                x = jxk + ck * rx[r] - sk * ry[r]
                y = jyk + sk * rx[r] + ck * ry[r]
                xi = int(np.rint(x))
                yi = int(np.rint(y))
                if xi < 0 or xi >= w or yi < 0 or yi >= h:
                    c += t2
                    continue
                # (orient + turn) mod pi: within one period of [0, pi) one subtraction or
                # addition gives it exactly (as fmod and Python's sign rule do)
                o = ro[r] + tk
                if o >= pi:
                    o = o - pi if o < 2.0 * pi else o % pi
                elif o < 0.0:
                    o = o + pi if o > -pi else o % pi
                dphi = abs(float(phase[yi, xi]) - o)
                dphi = min(dphi, pi - dphi)
                if dphi > tol:
                    c += t2
                else:
                    d = min(float(dist[yi, xi]), truncate)
                    c += d * d
            if start[k + 1] > start[k]:
                for g in range(q * below, (q + 1) * below):
                    out[g] += c
    for g in range(total):
        out[g] /= max(n_pts, 1)
    return out


def chain_grid_cost_ref(
    xy, orient, seg, pivots, signs, turn_sign, axes, counts, dist, phase, truncate, tol
):
    """NumPy twin of :func:`chain_grid_cost` (the whole grid at once)."""
    n_ang = counts.shape[0]
    grids = np.meshgrid(*[axes[k, : counts[k]] for k in range(n_ang)], indexing="ij")
    d = np.stack([g.ravel() for g in grids], axis=1)  # (G, K)
    turn = turn_sign * np.cumsum(d * signs[None, :], axis=1)  # (G, K)
    joints = np.zeros((d.shape[0], n_ang, 2))
    joints[:, 0] = pivots[0]
    for k in range(1, n_ang):
        v = pivots[k] - pivots[k - 1]
        c, s = np.cos(turn[:, k - 1]), np.sin(turn[:, k - 1])
        joints[:, k, 0] = joints[:, k - 1, 0] + c * v[0] - s * v[1]
        joints[:, k, 1] = joints[:, k - 1, 1] + s * v[0] + c * v[1]
    tk = turn[:, seg]  # (G, P)
    c, s = np.cos(tk), np.sin(tk)
    dx = (xy[:, 0] - pivots[seg, 0])[None, :]
    dy = (xy[:, 1] - pivots[seg, 1])[None, :]
    x = joints[:, seg, 0] + c * dx - s * dy
    y = joints[:, seg, 1] + s * dx + c * dy
    h, w = dist.shape
    xi = np.rint(x).astype(np.int64)
    yi = np.rint(y).astype(np.int64)
    inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    xi, yi = np.clip(xi, 0, w - 1), np.clip(yi, 0, h - 1)
    o = np.mod(orient[None, :] + tk, np.pi)
    dphi = np.abs(phase[yi, xi].astype(np.float64) - o)
    dphi = np.minimum(dphi, np.pi - dphi)
    dd = np.minimum(dist[yi, xi].astype(np.float64), truncate)
    cost = np.where(inside & (dphi <= tol), dd * dd, truncate * truncate)
    return cost.mean(axis=1) if xy.shape[0] else np.zeros(d.shape[0])


__all__ += ["chain_grid_cost", "chain_grid_cost_ref"]


@nb.njit(cache=True, fastmath=False)
def _deg_grid(axes_deg, counts):
    """Radians of a padded (K, G) grid of degrees, zeros past each row's count."""
    g = np.zeros(axes_deg.shape)
    for k in range(counts.shape[0]):
        for j in range(counts[k]):
            g[k, j] = axes_deg[k, j] * (math.pi / 180.0)  # as np.deg2rad
    return g


@nb.njit(cache=True, fastmath=False)
def _grid_argmin(c, axes_deg, counts, best):
    """The first smallest of the flat grid costs ``c``: its cost, its angles into ``best``."""
    i = 0
    for g in range(1, c.shape[0]):
        if c[g] < c[i]:
            i = g
    rem = i
    for k in range(counts.shape[0] - 1, -1, -1):
        best[k] = axes_deg[k, rem % counts[k]]
        rem //= counts[k]
    return c[i]


@nb.njit(cache=True, fastmath=False)
def chain_grid_search(
    xy, orient, seg, pivots, signs, turn_sign, axes_deg, counts, fine_step, dist, phase,
    truncate, tol,
):  # fmt: skip
    """The best point of a chain's grid of departures, then of ``(-1, 0, 1) * fine_step``
    around it on every angle (``fine_step`` 0: none): its angles (K,) in degrees and cost.

    ``axes_deg`` (K, G) degrees padded, the rest as :func:`chain_grid_cost`; ties go to
    the first point in row-major order (as ``np.argmin``).
    """
    n_ang = counts.shape[0]
    best = np.zeros(n_ang)
    c = chain_grid_cost(
        xy, orient, seg, pivots, signs, turn_sign, _deg_grid(axes_deg, counts), counts,
        dist, phase, truncate, tol,
    )  # fmt: skip
    cbest = _grid_argmin(c, axes_deg, counts, best)
    if fine_step > 0:
        fine = np.zeros((n_ang, 3))
        for k in range(n_ang):
            for j in range(3):
                fine[k, j] = best[k] + fine_step * (j - 1.0)
        three = np.full(n_ang, 3, np.int64)
        c = chain_grid_cost(
            xy, orient, seg, pivots, signs, turn_sign, _deg_grid(fine, three), three,
            dist, phase, truncate, tol,
        )  # fmt: skip
        cbest = _grid_argmin(c, fine, three, best)
    return best, cbest


def chain_grid_search_ref(
    xy, orient, seg, pivots, signs, turn_sign, axes_deg, counts, fine_step, dist, phase,
    truncate, tol,
):  # fmt: skip
    """NumPy twin of :func:`chain_grid_search` (on :func:`chain_grid_cost_ref`)."""
    axes = [axes_deg[k, : counts[k]] for k in range(counts.shape[0])]

    def best_of(axes):
        cnt = np.array([a.size for a in axes], dtype=np.int64)
        grid = np.zeros((len(axes), int(cnt.max())))
        for k, a in enumerate(axes):
            grid[k, : a.size] = np.deg2rad(a)
        c = chain_grid_cost_ref(
            xy, orient, seg, pivots, signs, turn_sign, grid, cnt, dist, phase, truncate, tol
        ).reshape([int(x) for x in cnt])
        i = np.unravel_index(int(np.argmin(c)), c.shape)
        return np.array([a[k] for a, k in zip(axes, i, strict=True)]), float(c[i])

    best, cbest = best_of(axes)
    if fine_step > 0:
        best, cbest = best_of([b + fine_step * np.arange(-1.0, 2.0) for b in best])
    return best, cbest


__all__ += ["chain_grid_search", "chain_grid_search_ref"]

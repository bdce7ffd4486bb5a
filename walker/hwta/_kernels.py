"""Numba kernels of the tracking stage (:mod:`walker.hwta`), each with a plain NumPy twin.

The ``*_ref`` functions are the readable NumPy definitions; tests assert that
both agree. Kernels are deterministic and take no random draws. (The tracking
stage's other kernels, the chamfer SSD of the anchor search and the flow
residuals of the limb tracking, are in :mod:`walker._kernels`.)
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__: list[str] = []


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
            for r in range(start[k], start[k + 1]):
                p = order[r]
                dx = xy[p, 0] - pivots[k, 0]
                dy = xy[p, 1] - pivots[k, 1]
                x = jx[k] + cs[k] * dx - sn[k] * dy
                y = jy[k] + sn[k] * dx + cs[k] * dy
                xi = int(np.rint(x))
                yi = int(np.rint(y))
                if xi < 0 or xi >= w or yi < 0 or yi >= h:
                    c += t2
                    continue
                o = (orient[p] + turn[k]) % math.pi
                dphi = abs(float(phase[yi, xi]) - o)
                dphi = min(dphi, math.pi - dphi)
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

"""Posture recognition's pose alignment on padded, interleaved maps (:mod:`walker.recognize`).

:func:`align_poses_packed` is :func:`walker._kernels.align_poses` (the same hill
climbing, the same scores bit for bit) on maps laid out for the lookups:

* every map is padded by ``pad >= max_shift`` pixels on each side, so that an edge
  pixel of the map shifted by any offset the search visits stays on the padded grid
  and no lookup needs a bounds test (a padded pixel scores 0, as a pixel outside
  the map did: see below);
* a pixel's distance and phase sit side by side (one cache line for both);
* an edge pixel is its flat index ``(y + pad) * width + x + pad`` on the padded grid
  (``width`` the padded width), an offset ``(tx, ty)`` the flat step ``tx + ty * width``;
* the data maps hold ``g = max(0, 1 - d / tau)`` in float64 instead of the distance
  ``d``: the value :func:`walker._kernels.align_poses` computes at each lookup, computed
  once per pixel by the same float64 operations (:func:`pack_data_maps`).

Padding: the model maps' distance is ``+inf`` there (``1 - inf * inv_tau`` is
``-inf``, or NaN when ``inv_tau == 0``: ``g`` is 0 either way), the data maps' ``g``
is 0. A term of 0 added to the non-negative sum leaves it unchanged, so skipping a
pixel outside the map and adding its 0 give the same float. The NumPy twin is
:func:`walker._kernels.align_poses_ref` on the unpacked arrays (tested).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = [
    "align_poses_packed",
    "flat_index",
    "pack_data_maps",
    "pack_model_maps",
]

#: Hill-climbing moves (d_scale_index, d_tx, d_ty): those of walker._kernels.align_poses.
_MOVES = np.array(
    [[0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1], [-1, 0, 0], [1, 0, 0]], dtype=np.int64
)


def pack_model_maps(dist: np.ndarray, phase: np.ndarray, pad: int) -> np.ndarray:
    """Model maps ``(S, P, h, w)`` float32 as ``(S * P, (h + 2 pad) * (w + 2 pad) * 2)``
    float32: distance and phase interleaved, distance ``+inf`` on the padding."""
    s, p, h, w = dist.shape
    out = np.zeros((s, p, h + 2 * pad, w + 2 * pad, 2), np.float32)
    out[..., 0] = np.inf
    out[:, :, pad : pad + h, pad : pad + w, 0] = dist
    out[:, :, pad : pad + h, pad : pad + w, 1] = phase
    return out.reshape(s * p, -1)


def pack_data_maps(dist: np.ndarray, phase: np.ndarray, pad: int, inv_tau: float) -> np.ndarray:
    """Data maps ``(h, w)`` float32 as ``((h + 2 pad) * (w + 2 pad) * 2,)`` float64:
    ``g = max(0, 1 - float64(d) * inv_tau)`` and the phase interleaved, 0 on the padding."""
    h, w = dist.shape
    out = np.zeros((h + 2 * pad, w + 2 * pad, 2), np.float64)
    g = 1.0 - dist.astype(np.float64) * float(inv_tau)
    out[pad : pad + h, pad : pad + w, 0] = np.where(g > 0.0, g, 0.0)
    out[pad : pad + h, pad : pad + w, 1] = phase
    return out.reshape(-1)


def flat_index(xs: np.ndarray, ys: np.ndarray, pad: int, width: int) -> np.ndarray:
    """Flat indices ``(ys + pad) * width + xs + pad`` (int64) of pixels on the padded grid
    (``width`` the padded width)."""
    return (ys.astype(np.int64) + pad) * width + (xs.astype(np.int64) + pad)


@nb.njit(cache=True, fastmath=False)
def _forward(base, os, off, maps, inv_tau, tol, norm):
    """The data -> model term on packed model maps (distance, phase float32)."""
    if norm <= 0:
        return 0.0
    acc = 0.0
    for i in range(base.shape[0]):
        j = 2 * (base[i] + off)
        g = 1.0 - float(maps[j]) * inv_tau
        g = g if g > 0.0 else 0.0
        dth = abs(float(os[i]) - float(maps[j + 1]))
        dth = min(dth, math.pi - dth)
        acc += g if dth <= tol else 0.0  # branch-free select
    return acc / norm


@nb.njit(cache=True, fastmath=False)
def _reverse(base, os, off, maps, tol, norm):
    """The model -> data term on packed data maps (``g`` and phase float64)."""
    if norm <= 0:
        return 0.0
    acc = 0.0
    for i in range(base.shape[0]):
        j = 2 * (base[i] + off)
        g = maps[j]
        dth = abs(float(os[i]) - maps[j + 1])
        dth = min(dth, math.pi - dth)
        acc += g if dth <= tol else 0.0
    return acc / norm


@nb.njit(cache=True, fastmath=False)
def _score(dbase, dos, n_data, dmaps, mmaps, mbase, mo, offsets, n_pose, width, s, p, tx, ty,
           inv_tau, tol, w_rev):  # fmt: skip
    k = s * n_pose + p
    a, b = offsets[k], offsets[k + 1]
    fwd = _forward(dbase, dos, -tx - ty * width, mmaps[k], inv_tau, tol, n_data)
    rev = _reverse(mbase[a:b], mo[a:b], tx + ty * width, dmaps, tol, b - a)
    return (1.0 - w_rev) * fwd + w_rev * rev


@nb.njit(cache=True, fastmath=False)
def align_poses_packed(
    dbase,
    dos,
    n_data,
    dmaps,
    mmaps,
    mbase,
    mo,
    offsets,
    n_scale,
    n_pose,
    width,
    s0,
    max_shift,
    inv_tau,
    tol,
    w_rev,
):
    """:func:`walker._kernels.align_poses` on packed maps (module docstring).

    Parameters: ``dbase`` (K,) int64 flat indices of the data edge pixels, ``dos``
    (K,) float32 their orientations, ``n_data`` the forward mean's denominator,
    ``dmaps`` from :func:`pack_data_maps`, ``mmaps`` from :func:`pack_model_maps`,
    ``mbase`` (E,) int64 flat indices of the model edge pixels, ``mo`` (E,) float32,
    ``offsets`` (S*P + 1,) int64, ``width`` the padded width; the rest as
    :func:`walker._kernels.align_poses`, with ``max_shift`` at most the padding.

    Returns
    -------
    score : (P,) float64
    scale_index, tx, ty : (P,) int64
    """
    r = max_shift
    side = 2 * r + 1
    best = np.empty(n_pose)
    bs = np.empty(n_pose, dtype=np.int64)
    btx = np.empty(n_pose, dtype=np.int64)
    bty = np.empty(n_pose, dtype=np.int64)
    seen = np.empty((n_scale, side, side))
    for p in range(n_pose):
        seen[:] = np.nan
        s, tx, ty = s0, 0, 0
        cur = _score(dbase, dos, n_data, dmaps, mmaps, mbase, mo, offsets, n_pose, width,
                     s, p, tx, ty, inv_tau, tol, w_rev)  # fmt: skip
        seen[s, r, r] = cur
        if p > 0 and (bs[p - 1] != s0 or btx[p - 1] != 0 or bty[p - 1] != 0):
            s1, tx1, ty1 = bs[p - 1], btx[p - 1], bty[p - 1]
            v = _score(dbase, dos, n_data, dmaps, mmaps, mbase, mo, offsets, n_pose, width,
                       s1, p, tx1, ty1, inv_tau, tol, w_rev)  # fmt: skip
            seen[s1, ty1 + r, tx1 + r] = v
            if v > cur:
                s, tx, ty, cur = s1, tx1, ty1, v
        while True:
            move = -1
            top = cur
            for k in range(_MOVES.shape[0]):
                s2 = s + _MOVES[k, 0]
                tx2 = tx + _MOVES[k, 1]
                ty2 = ty + _MOVES[k, 2]
                if s2 < 0 or s2 >= n_scale or abs(tx2) > r or abs(ty2) > r:
                    continue
                v = seen[s2, ty2 + r, tx2 + r]
                if math.isnan(v):
                    v = _score(dbase, dos, n_data, dmaps, mmaps, mbase, mo, offsets, n_pose,
                               width, s2, p, tx2, ty2, inv_tau, tol, w_rev)  # fmt: skip
                    seen[s2, ty2 + r, tx2 + r] = v
                if v > top:
                    top = v
                    move = k
            if move < 0:
                break
            s += _MOVES[move, 0]
            tx += _MOVES[move, 1]
            ty += _MOVES[move, 2]
            cur = top
        best[p] = cur
        bs[p] = s
        btx[p] = tx
        bty[p] = ty
    return best, bs, btx, bty

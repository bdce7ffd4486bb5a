"""Numba kernels of the head+torso pursuit (:mod:`walker.pursuit`), each with its
NumPy twin; part of :mod:`walker._kernels`, which re-exports them."""

from __future__ import annotations

import numba as nb
import numpy as np

__all__: list[str] = []


# --------------------------------------------------------------------------- pursuit
# (:meth:`walker.pursuit._Template.register`) One inverse-compositional iteration's
# statistics of the similarity fit: the patch normalised to the template's mean and
# contrast, its Huber weights, and the Gauss-Newton system ``hess @ step = rhs``.


@nb.njit(cache=True, fastmath=False)
def lk_normal_equations(warped, w, tvec, sd, huber, hess, rhs):
    """The patch ``warped`` (P,) against the template ``tvec`` (P,) with weights ``w``
    (P,) and steepest-descent images ``sd`` (P, 4): fills ``hess`` (4, 4) and ``rhs``
    (4,) and returns ``(status, wsum, ncc, var_t, var_e)``.

    ``status`` 1: the weights sum to less than 12; 2: the patch or the template is
    flat (variance below 1e-6); nothing else is meaningful then (0: all is). With
    ``wsum = sum w``, means and variances weighted by ``w``, ``err = (warped - mu_i)
    sqrt(var_t / var_i) - (tvec - mu_t)``, ``sigma = 1.2533 mean_w |err| + 1e-6`` and
    Huber weights ``wr = w min(1, huber sigma / |err|)``: ``hess = sd' diag(wr) sd``,
    ``rhs = sd' diag(wr) err``, ``var_e = sum wr err^2 / max(sum wr, 1e-12)``.
    """
    n = warped.shape[0]
    wsum = 0.0
    si = 0.0
    st = 0.0
    for k in range(n):
        wsum += w[k]
        si += w[k] * float(warped[k])
        st += w[k] * tvec[k]
    if wsum < 12:
        return 1, wsum, -1.0, 0.0, 0.0
    mu_i = si / wsum
    mu_t = st / wsum
    vi = 0.0
    vt = 0.0
    cr = 0.0
    for k in range(n):
        di = float(warped[k]) - mu_i
        dt = tvec[k] - mu_t
        vi += w[k] * (di * di)
        vt += w[k] * (dt * dt)
        cr += w[k] * (di * dt)
    var_i = vi / wsum
    var_t = vt / wsum
    if var_i < 1e-6 or var_t < 1e-6:
        return 2, wsum, -1.0, var_t, 0.0
    ncc = cr / wsum / np.sqrt(var_i * var_t)
    gain = np.sqrt(var_t / var_i)
    sa = 0.0
    for k in range(n):
        e = (float(warped[k]) - mu_i) * gain - (tvec[k] - mu_t)
        sa += w[k] * abs(e)
    sigma = 1.2533 * sa / wsum + 1e-6
    hess[:] = 0.0
    rhs[:] = 0.0
    wrs = 0.0
    we2 = 0.0
    for k in range(n):
        if w[k] == 0.0:
            continue
        e = (float(warped[k]) - mu_i) * gain - (tvec[k] - mu_t)
        wr = w[k] * min(1.0, huber * sigma / max(abs(e), 1e-12))
        wrs += wr
        we2 += wr * (e * e)
        for a in range(4):
            sa_k = sd[k, a] * wr
            rhs[a] += sa_k * e
            for b in range(4):
                hess[a, b] += sa_k * sd[k, b]
    return 0, wsum, ncc, var_t, we2 / max(wrs, 1e-12)


def lk_normal_equations_ref(warped, w, tvec, sd, huber, hess, rhs):
    """NumPy twin of :func:`lk_normal_equations` (the expressions of ``register``)."""
    wsum = float(w.sum())
    if wsum < 12:
        return 1, wsum, -1.0, 0.0, 0.0
    mu_i = np.dot(w, warped) / wsum
    mu_t = np.dot(w, tvec) / wsum
    di = warped - mu_i
    dtv = tvec - mu_t
    var_i = np.dot(w, di * di) / wsum
    var_t = np.dot(w, dtv * dtv) / wsum
    if var_i < 1e-6 or var_t < 1e-6:
        return 2, wsum, -1.0, var_t, 0.0
    ncc = float(np.dot(w, di * dtv) / wsum / np.sqrt(var_i * var_t))
    err = di * np.sqrt(var_t / var_i) - dtv
    abs_err = np.abs(err)
    sigma = 1.2533 * np.dot(w, abs_err) / wsum + 1e-6
    wr = w * np.minimum(1.0, huber * sigma / np.maximum(abs_err, 1e-12))
    sdw = sd * wr[:, None]
    hess[:] = sdw.T @ sd
    rhs[:] = sdw.T @ err
    wrs = max(float(wr.sum()), 1e-12)
    return 0, wsum, ncc, var_t, float(np.dot(wr, err * err)) / wrs


__all__ += ["lk_normal_equations", "lk_normal_equations_ref"]


@nb.njit(cache=True, fastmath=False)
def _solve4(m, v, out):
    """``out = m^-1 v`` for a small system by Gaussian elimination with partial pivoting
    (``m``, ``v`` unchanged); False when a pivot is exactly 0 (singular, as LAPACK's)."""
    n = v.shape[0]
    a = m.copy()
    b = v.copy()
    for col in range(n):
        piv = col
        for r in range(col + 1, n):
            if abs(a[r, col]) > abs(a[piv, col]):
                piv = r
        if a[piv, col] == 0.0:
            return False
        if piv != col:
            for c in range(n):
                a[col, c], a[piv, c] = a[piv, c], a[col, c]
            b[col], b[piv] = b[piv], b[col]
        for r in range(col + 1, n):
            f = a[r, col] / a[col, col]
            for c in range(col, n):
                a[r, c] -= f * a[col, c]
            b[r] -= f * b[col]
    for r in range(n - 1, -1, -1):
        s = b[r]
        for c in range(r + 1, n):
            s -= a[r, c] * out[c]
        out[r] = s / a[r, r]
    return True


@nb.njit(cache=True, fastmath=False)
def lk_iteration(warped, a, weight, coords, corners, tvec, sd, huber, size, prior, geom, work):
    """One inverse-compositional iteration of the similarity fit after the warp.

    ``warped`` (P,) is the frame under ``a`` (3, 3), which the step updates in place:
    the template pixels ``coords`` (P, 3) mapped outside the frame ``size = (cols,
    rows)`` lose their ``weight`` (P,) (checked on the template ``corners`` (4, 3)
    first); :func:`lk_normal_equations` against ``tvec`` and ``sd``; the Gaussian
    prior ``prior = (use, lam_a, lam_b, a0, b0, floor^2, area)`` on the linear part
    (its precision in units of the residual variance ``max(var_e, floor^2 var_t)``
    per ``area`` pixels); the step ``(da, db, tx, ty)`` solved;
    ``a <- a (C inc C^-1)^-1`` with ``C`` the shift to the template centre ``geom[:2]``.
    ``work``: scratch, ``(P + 24,)``.

    Returns ``(status, wsum, ncc)``: 0 a step, 1 a step below ``geom[3]`` (converged;
    the step is measured as ``|tx| + |ty| + geom[2] (|da| + |db|)``), 2 a singular
    system (``a`` unchanged), 3 weights summing to less than 12, 4 a flat patch or
    template (``ncc`` is meaningless for 3 and 4).
    """
    n = warped.shape[0]
    cols, rows = size[0], size[1]
    inside = True
    for k in range(4):
        x = corners[k, 0] * a[0, 0] + corners[k, 1] * a[0, 1] + corners[k, 2] * a[0, 2]
        y = corners[k, 0] * a[1, 0] + corners[k, 1] * a[1, 1] + corners[k, 2] * a[1, 2]
        if not (x >= 0 and y >= 0 and x <= cols - 1 and y <= rows - 1):
            inside = False
    w = weight
    if not inside:  # the patch leaves the frame: drop the pixels outside
        w = work[:n]
        for k in range(n):
            x = coords[k, 0] * a[0, 0] + coords[k, 1] * a[0, 1] + coords[k, 2] * a[0, 2]
            y = coords[k, 0] * a[1, 0] + coords[k, 1] * a[1, 1] + coords[k, 2] * a[1, 2]
            ok = x >= 0 and x <= cols - 1 and y >= 0 and y <= rows - 1
            w[k] = weight[k] if ok else 0.0
    hess = work[n : n + 16].reshape(4, 4)
    rhs = work[n + 16 : n + 20]
    status, wsum, ncc, var_t, var_e = lk_normal_equations(warped, w, tvec, sd, huber, hess, rhs)
    if status != 0:
        return status + 2, wsum, ncc
    if prior[0] != 0.0:
        # after a <- a inc^-1 the linear part (a, b) moves by -m (da, db)
        ca = 0.5 * (a[0, 0] + a[1, 1]) - 1.0
        cb = 0.5 * (a[1, 0] - a[0, 1])
        m00, m01, m10, m11 = 1.0 + ca, -cb, cb, 1.0 + ca
        var_e = max(var_e, prior[5] * var_t)
        l0 = prior[1] * var_e * prior[6]
        l1 = prior[2] * var_e * prior[6]
        # mtl = m' diag(l): mtl[i, j] = m[j, i] l_j
        t00, t01, t10, t11 = m00 * l0, m10 * l1, m01 * l0, m11 * l1
        hess[0, 0] += t00 * m00 + t01 * m10
        hess[0, 1] += t00 * m01 + t01 * m11
        hess[1, 0] += t10 * m00 + t11 * m10
        hess[1, 1] += t10 * m01 + t11 * m11
        ea, eb = ca - prior[3], cb - prior[4]
        rhs[0] += t00 * ea + t01 * eb
        rhs[1] += t10 * ea + t11 * eb
    step = work[n + 20 : n + 24]
    if not _solve4(hess, rhs, step):
        return 2, wsum, ncc
    da, db, dtx, dty = step[0], step[1], step[2], step[3]
    # (C inc C^-1)^-1 = C inc^-1 C^-1, inc^-1 = [lin, -lin t]: lin = [[p, q], [-q, p]] / det
    p, q = 1.0 + da, db
    det = p * p + q * q
    l00, l01, l10, l11 = p / det, q / det, -q / det, p / det
    ux, uy = geom[0], geom[1]
    tx = -(l00 * dtx + l01 * dty) + ux - (l00 * ux + l01 * uy)
    ty = -(l10 * dtx + l11 * dty) + uy - (l10 * ux + l11 * uy)
    for r in range(2):
        r0, r1 = a[r, 0], a[r, 1]
        a[r, 0] = r0 * l00 + r1 * l10
        a[r, 1] = r0 * l01 + r1 * l11
        a[r, 2] = r0 * tx + r1 * ty + a[r, 2]
    converged = abs(dtx) + abs(dty) + geom[2] * (abs(da) + abs(db)) < geom[3]
    return (1 if converged else 0), wsum, ncc


def lk_iteration_ref(warped, a, weight, coords, corners, tvec, sd, huber, size, prior, geom, work):
    """NumPy twin of :func:`lk_iteration` (the expressions of ``register``)."""
    cols, rows = size
    cq = corners @ a[:2].T
    if cq[:, 0].min() >= 0 and cq[:, 1].min() >= 0 and cq[:, 0].max() <= cols - 1:
        inside_all = cq[:, 1].max() <= rows - 1
    else:
        inside_all = False
    if inside_all:
        w = weight
    else:
        pts = coords @ a[:2].T
        inside = (pts[:, 0] >= 0) & (pts[:, 0] <= cols - 1) & (pts[:, 1] >= 0)
        w = weight * (inside & (pts[:, 1] <= rows - 1))
    hess, rhs = np.empty((4, 4)), np.empty(4)
    status, wsum, ncc, var_t, var_e = lk_normal_equations_ref(warped, w, tvec, sd, huber, hess, rhs)
    if status != 0:
        return status + 2, wsum, ncc
    if prior[0] != 0.0:
        ca = 0.5 * (a[0, 0] + a[1, 1]) - 1.0
        cb = 0.5 * (a[1, 0] - a[0, 1])
        m = np.array([[1.0 + ca, -cb], [cb, 1.0 + ca]])
        var_e = max(var_e, prior[5] * var_t)
        mtl = m.T * (prior[1:3] * var_e * prior[6])[None, :]
        hess[:2, :2] += mtl @ m
        rhs[:2] += mtl @ np.array([ca - prior[3], cb - prior[4]])
    try:
        da, db, dtx, dty = np.linalg.solve(hess, rhs)
    except np.linalg.LinAlgError:
        return 2, wsum, ncc
    inc = np.array([[1.0 + da, -db, dtx], [db, 1.0 + da, dty], [0.0, 0.0, 1.0]])
    cen, uncen = np.eye(3), np.eye(3)
    cen[:2, 2], uncen[:2, 2] = geom[:2], -geom[:2]
    a[...] = a @ cen @ np.linalg.inv(inc) @ uncen
    converged = abs(dtx) + abs(dty) + geom[2] * (abs(da) + abs(db)) < geom[3]
    return (1 if converged else 0), wsum, ncc


__all__ += ["lk_iteration", "lk_iteration_ref"]

"""Numba kernels of the walker pipeline, each with a plain NumPy twin.

The ``*_ref`` functions are the readable NumPy definitions; tests assert that
both agree. Kernels are deterministic and take no random draws.

Posture recognition (:mod:`walker.recognize`)
---------------------------------------------
The score of a model pose against a data frame is the symmetric, phase
filtered, truncated chamfer similarity of Cheng & Moura (1999), Eq. 8 (see
``docs/walker_recognition.md``)::

    g(d, dtheta) = max(0, 1 - d / tau)  if dtheta <= tol  else 0
    forward  = mean over data edge pixels i  of g(D_model(x_i - t), |theta_i - Phi_model(x_i - t)|)
    reverse  = mean over model edge pixels j of g(D_data(m_j + t),  |phi_j   - Phi_data(m_j + t)|)
    score    = (1 - w_rev) * forward + w_rev * reverse

with ``D`` a distance map (Eq. 5), ``Phi`` a phase map (Eq. 6: the edge
orientation at the nearest edge pixel), orientations compared modulo pi, and
``t = (tx, ty)`` the offset of the model in the canonical region of interest
(model pixel ``m`` lies on data pixel ``m + t``). Pixels that fall outside
the maps count as unmatched.

Array layout: data edge pixels ``xs, ys`` (K,) int32 and orientations
``os`` (K,) float32, with ``n_data >= K`` the count the forward mean divides
by (the caller may leave out data pixels that score 0 for every candidate);
data maps ``(h, w)`` float32; model maps
``(S, P, h, w)`` float32 (S scales, P poses); model edge pixels concatenated
over the ``S * P`` (scale, pose) pairs, row-major, with ``offsets`` (S*P + 1,)
int64 so that pair ``(s, p)`` owns ``[offsets[s*P + p], offsets[s*P + p + 1])``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = [
    "candidate_score",
    "candidate_score_ref",
    "align_poses",
    "align_poses_ref",
]

#: Hill-climbing moves (d_scale_index, d_tx, d_ty), tried in this order.
_MOVES = np.array(
    [[0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1], [-1, 0, 0], [1, 0, 0]], dtype=np.int64
)


@nb.njit(cache=True, fastmath=False)
def _directed(xs, ys, os, tx, ty, dist, phase, inv_tau, tol, norm):
    """Sum of g over points (xs + tx, ys + ty) looked up in (dist, phase), over ``norm``."""
    if norm <= 0:
        return 0.0
    n = xs.shape[0]
    h, w = dist.shape
    acc = 0.0
    for i in range(n):
        x = xs[i] + tx
        y = ys[i] + ty
        if x < 0 or y < 0 or x >= w or y >= h:
            continue
        g = 1.0 - float(dist[y, x]) * inv_tau
        g = g if g > 0.0 else 0.0
        dth = abs(float(os[i]) - float(phase[y, x]))
        dth = min(dth, math.pi - dth)
        acc += g if dth <= tol else 0.0  # branch-free select
    return acc / norm


@nb.njit(cache=True, fastmath=False)
def candidate_score(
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
    s,
    p,
    tx,
    ty,
    inv_tau,
    tol,
    w_rev,
):
    """Symmetric phase-filtered chamfer score of one candidate (scale s, pose p, offset t).

    The forward mean divides by ``n_data`` (>= ``xs.size``): data edge
    pixels known to score 0 for every candidate may be left out of ``xs``.
    """
    n_pose = model_dist.shape[1]
    k = s * n_pose + p
    a, b = offsets[k], offsets[k + 1]
    fwd = _directed(xs, ys, os, -tx, -ty, model_dist[s, p], model_phase[s, p], inv_tau, tol, n_data)
    rev = _directed(mx[a:b], my[a:b], mo[a:b], tx, ty, data_dist, data_phase, inv_tau, tol, b - a)
    return (1.0 - w_rev) * fwd + w_rev * rev


@nb.njit(cache=True, fastmath=False)
def align_poses(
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
    s0,
    max_shift,
    inv_tau,
    tol,
    w_rev,
):
    """Best score of every pose over scale and offset, by steepest-ascent hill climbing.

    Poses are visited in order. Pose ``p`` starts from the better of the
    nominal alignment (scale index ``s0``, offset 0) and the optimum of pose
    ``p - 1`` (ties: nominal), then repeatedly moves to the best of the six
    neighbours (offset +-1 px in x or y, next scale up or down; ties: the
    first in ``_MOVES`` order) while that strictly improves the score,
    within ``|tx|, |ty| <= max_shift`` and the scale range. Scores already
    computed for the pose are reused.

    Returns
    -------
    score : (P,) float64
    scale_index, tx, ty : (P,) int64
    """
    n_scale, n_pose = model_dist.shape[0], model_dist.shape[1]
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
        cur = candidate_score(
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
            s,
            p,
            tx,
            ty,
            inv_tau,
            tol,
            w_rev,
        )
        seen[s, r, r] = cur
        if p > 0 and (bs[p - 1] != s0 or btx[p - 1] != 0 or bty[p - 1] != 0):
            s1, tx1, ty1 = bs[p - 1], btx[p - 1], bty[p - 1]
            v = candidate_score(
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
                s1,
                p,
                tx1,
                ty1,
                inv_tau,
                tol,
                w_rev,
            )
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
                    v = candidate_score(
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
                        s2,
                        p,
                        tx2,
                        ty2,
                        inv_tau,
                        tol,
                        w_rev,
                    )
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


# ---------------------------------------------------------------------------
# NumPy twins
# ---------------------------------------------------------------------------


def _directed_ref(xs, ys, os, tx, ty, dist, phase, inv_tau, tol, norm):
    """NumPy twin of the directed term."""
    if norm <= 0:
        return 0.0
    h, w = dist.shape
    x = xs.astype(np.int64) + tx
    y = ys.astype(np.int64) + ty
    ok = (x >= 0) & (y >= 0) & (x < w) & (y < h)
    d = dist[y[ok], x[ok]].astype(np.float64)
    g = 1.0 - d * inv_tau  # truncated linear: 1 on the model edge, 0 at tau
    dth = np.abs(os[ok].astype(np.float64) - phase[y[ok], x[ok]].astype(np.float64))
    dth = np.minimum(dth, np.pi - dth)  # orientations modulo pi
    keep = (g > 0.0) & (dth <= tol)
    return float(np.sum(g[keep])) / norm


def candidate_score_ref(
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
    s,
    p,
    tx,
    ty,
    inv_tau,
    tol,
    w_rev,
):
    """NumPy twin of :func:`candidate_score`."""
    k = s * model_dist.shape[1] + p
    a, b = offsets[k], offsets[k + 1]
    fwd = _directed_ref(
        xs, ys, os, -tx, -ty, model_dist[s, p], model_phase[s, p], inv_tau, tol, n_data
    )
    rev = _directed_ref(
        mx[a:b], my[a:b], mo[a:b], tx, ty, data_dist, data_phase, inv_tau, tol, b - a
    )
    return (1.0 - w_rev) * fwd + w_rev * rev


def align_poses_ref(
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
    s0,
    max_shift,
    inv_tau,
    tol,
    w_rev,
):
    """NumPy twin of :func:`align_poses` (same search, same tie-breaking)."""
    n_scale, n_pose = model_dist.shape[:2]
    args = (xs, ys, os, n_data, data_dist, data_phase, model_dist, model_phase, mx, my, mo, offsets)
    best = np.empty(n_pose)
    align = np.empty((3, n_pose), dtype=np.int64)
    for p in range(n_pose):
        seen: dict[tuple[int, int, int], float] = {}

        def score(state, p=p, seen=seen):
            if state not in seen:
                seen[state] = candidate_score_ref(
                    *args, *state[:1], p, *state[1:], inv_tau, tol, w_rev
                )
            return seen[state]

        state = (s0, 0, 0)
        cur = score(state)
        prev = tuple(int(v) for v in align[:, p - 1]) if p > 0 else state
        if prev != state and score(prev) > cur:
            state, cur = prev, score(prev)
        while True:
            top, nxt = cur, None
            for ds, dtx, dty in _MOVES:
                s2, tx2, ty2 = state[0] + ds, state[1] + dtx, state[2] + dty
                if not (0 <= s2 < n_scale) or max(abs(tx2), abs(ty2)) > max_shift:
                    continue
                v = score((int(s2), int(tx2), int(ty2)))
                if v > top:
                    top, nxt = v, (int(s2), int(tx2), int(ty2))
            if nxt is None:
                break
            state, cur = nxt, top
        best[p] = cur
        align[:, p] = state
    return best, align[0], align[1], align[2]


# --------------------------------------------------------------------------- detection
# (:mod:`walker.detect`) The background mosaic is the per-pixel temporal median of a
# uint8 stack ``(K, R, C, ch)`` of which ``observed`` ``(K, R, C)`` says which samples
# saw the pixel; with ``n`` observed samples sorted, the median is the mean of the
# samples at ranks ``(n - 1) // 2`` and ``n // 2`` (float32), the spread 1.4826 times
# the median absolute deviation from it, largest over the channels. Pixels no sample
# saw give 255 and 0 (the caller marks them invalid). The robust gain fit of
# ``_compensate_gain`` needs medians and percentiles of a few thousand values.


@nb.njit(cache=True, fastmath=False)
def background_median(stack, observed):
    """Per-pixel median ``(R, C, ch)`` uint8 (rounded half to even) and spread ``(R, C)`` float32.

    A 256-bin histogram per pixel and channel: the median from its cumulative
    counts, the median absolute deviation by walking outwards from the median.
    """
    k, rows, cols, ch = stack.shape
    image = np.empty((rows, cols, ch), np.uint8)
    spread = np.zeros((rows, cols), np.float32)
    hist = np.zeros(256, np.int64)
    sigma = np.float32(1.4826)
    for r in range(rows):
        for c in range(cols):
            n = 0
            for j in range(k):
                if observed[j, r, c]:
                    n += 1
            if n == 0:
                for q in range(ch):
                    image[r, c, q] = 255
                continue
            lo_rank = (n - 1) // 2
            hi_rank = n // 2
            worst = np.float32(0.0)
            for q in range(ch):
                v_min = 255
                for j in range(k):
                    if observed[j, r, c]:
                        v = stack[j, r, c, q]
                        hist[v] += 1
                        v_min = min(v_min, v)
                # the values at ranks lo_rank and hi_rank
                acc = 0
                v_lo = -1
                v_hi = -1
                for v in range(v_min, 256):
                    acc += hist[v]
                    if v_lo < 0 and acc > lo_rank:
                        v_lo = v
                    if acc > hi_rank:
                        v_hi = v
                        break
                med = np.float32(0.5) * (np.float32(v_lo) + np.float32(v_hi))
                image[r, c, q] = np.uint8(np.rint(med))
                # deviations |v - med| in increasing order: from the median outwards
                acc = 0
                d_lo = np.float32(-1.0)
                d_hi = np.float32(-1.0)
                m = (v_lo + v_hi) // 2
                half = (v_lo + v_hi) % 2  # med = m + 1/2: bins m - t, m + 1 + t at t + 1/2
                for t in range(256):
                    cnt = 0
                    if m - t >= 0:
                        cnt += hist[m - t]
                    if (t > 0 or half == 1) and m + half + t < 256:
                        cnt += hist[m + half + t]
                    acc += cnt
                    if d_lo < 0 and acc > lo_rank:
                        d_lo = np.float32(t + 0.5 * half)
                    if acc > hi_rank:
                        d_hi = np.float32(t + 0.5 * half)
                        break
                mad = np.float32(0.5) * (d_lo + d_hi)
                worst = max(worst, mad)
                for j in range(k):
                    if observed[j, r, c]:
                        hist[stack[j, r, c, q]] = 0
            spread[r, c] = sigma * worst
    return image, spread


def _sorted_median_ref(stack, count):
    """Median along axis 0 of a stack sorted there, with ``count`` valid entries first."""
    k = stack.shape[0]
    lo = np.clip((count - 1) // 2, 0, k - 1)
    hi = np.clip(count // 2, 0, k - 1)
    a = np.take_along_axis(stack, lo[None], axis=0)[0].astype(np.float32)
    b = np.take_along_axis(stack, hi[None], axis=0)[0].astype(np.float32)
    return 0.5 * (a + b)


def background_median_ref(stack, observed):
    """NumPy twin of :func:`background_median`: sorts of the stack, in row blocks."""
    k, rows, cols, ch = stack.shape
    count = observed.sum(axis=0)
    image = np.zeros((rows, cols, ch), np.uint8)
    spread = np.zeros((rows, cols), np.float32)
    chunk = max(1, 2_000_000 // max(1, k * cols * ch))
    for r0 in range(0, rows, chunk):
        r1 = min(rows, r0 + chunk)
        obs = observed[:, r0:r1, :, None]
        cnt = count[r0:r1, :, None]
        # 256 marks "not observed" so that missing samples sort last
        block = np.where(obs, stack[:, r0:r1], np.uint16(256)).astype(np.uint16)
        block.sort(axis=0)
        med = _sorted_median_ref(block, cnt)
        dev = np.where(obs, np.abs(stack[:, r0:r1].astype(np.float32) - med[None]), np.inf)
        dev.sort(axis=0)
        mad = _sorted_median_ref(dev, cnt)
        image[r0:r1] = np.rint(med).clip(0, 255).astype(np.uint8)
        spread[r0:r1] = 1.4826 * np.nan_to_num(mad.max(axis=2), posinf=0.0)
    return image, spread


@nb.njit(cache=True, fastmath=False)
def _select(a, k):
    """Partially sort ``a`` in place so that ``a[k]`` is its k-th smallest (Hoare)."""
    lo = 0
    hi = a.shape[0] - 1
    while hi > lo:
        mid = (lo + hi) // 2
        # median of three as the pivot
        x, y, z = a[lo], a[mid], a[hi]
        if x > y:
            x, y = y, x
        if y > z:
            y = z
            if x > y:
                y = x
        pivot = y
        i = lo
        j = hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return


@nb.njit(cache=True, fastmath=False)
def _median_inplace(a):
    n = a.shape[0]
    h = n // 2
    _select(a, h)
    top = a[h]
    if n % 2 == 1:
        return top
    low = a[0]
    for i in range(1, h):  # the largest of the lower half
        if a[i] > low:
            low = a[i]
    return (low + top) / 2.0


@nb.njit(cache=True, fastmath=False)
def median_mad(res):
    """``(median(res), median(|res - median(res)|))`` of a float64 array, as ``np.median``."""
    a = res.copy()
    med = _median_inplace(a)
    for i in range(a.shape[0]):
        a[i] = abs(res[i] - med)
    return med, _median_inplace(a)


def median_mad_ref(res):
    """NumPy twin of :func:`median_mad`."""
    med = np.median(res)
    return med, np.median(np.abs(res - med))


@nb.njit(cache=True, fastmath=False)
def percentiles(x, qs):
    """``np.percentile(x, qs)`` (method "linear") of a float64 array, ``qs`` in [0, 100]."""
    a = x.copy()
    n = a.shape[0]
    out = np.empty(qs.shape[0])
    for i in range(qs.shape[0]):
        idx = qs[i] / 100.0 * (n - 1)
        lo = int(math.floor(idx))
        t = idx - lo
        _select(a, lo)
        v_lo = a[lo]
        v_hi = v_lo
        for j in range(lo + 1, n):  # the next order statistic: the least above rank lo
            if j == lo + 1 or a[j] < v_hi:
                v_hi = a[j]
        d = v_hi - v_lo
        # numpy's _lerp: from the nearer end
        out[i] = v_hi - d * (1.0 - t) if t >= 0.5 else v_lo + d * t
    return out


def percentiles_ref(x, qs):
    """NumPy twin of :func:`percentiles`."""
    return np.percentile(x, qs)


@nb.njit(cache=True, fastmath=False)
def _int_median_mad(res, lo_val):
    """:func:`median_mad` of integer-valued ``res`` in ``[lo_val, lo_val + 511]`` from a
    histogram (the same order statistics, so the same values)."""
    n = res.shape[0]
    hist = np.zeros(512, np.int64)
    for i in range(n):
        hist[int(res[i] - lo_val)] += 1
    r_lo = (n - 1) // 2  # np.median: the mean of the order statistics r_lo and r_hi
    r_hi = n // 2
    acc = 0
    v_lo = -1
    v_hi = -1
    for v in range(512):
        acc += hist[v]
        if v_lo < 0 and acc > r_lo:
            v_lo = v
        if acc > r_hi:
            v_hi = v
            break
    med = (float(v_lo + lo_val) + float(v_hi + lo_val)) / 2.0
    # the deviations |v - med| in increasing order, twice over (integers): from the median out
    m2 = v_lo + v_hi  # 2 (med - lo_val)
    dev = np.zeros(1024, np.int64)
    for v in range(512):
        if hist[v]:
            dev[abs(2 * v - m2)] += hist[v]
    acc = 0
    d_lo = -1
    d_hi = -1
    for d in range(1024):
        acc += dev[d]
        if d_lo < 0 and acc > r_lo:
            d_lo = d
        if acc > r_hi:
            d_hi = d
            break
    return med, (d_lo / 2.0 + d_hi / 2.0) / 2.0


@nb.njit(cache=True, fastmath=False)
def gain_fit(x, y):
    """Robust line ``y ~ gain x + offset``: 3 rounds of least squares on the points within
    3 robust sigmas (1.4826 MAD, at least 2) of the median residual, from the identity;
    stops early when fewer than 50 points are kept or their x spans less than 10."""
    n = x.shape[0]
    gain = 1.0
    offset = 0.0
    res = np.empty(n)
    keep = np.empty(n, np.bool_)
    for it in range(3):
        whole = True  # 8-bit samples: the first residuals are integers in [-255, 255]
        for i in range(n):
            res[i] = y[i] - (gain * x[i] + offset)
            whole = whole and res[i] == math.floor(res[i]) and abs(res[i]) <= 255.0
        if it == 0 and whole:
            med, mad = _int_median_mad(res, -256.0)
        else:
            med, mad = median_mad(res)
        scale = max(1.4826 * mad, 2.0)
        m = 0
        sx = 0.0
        sy = 0.0
        x_lo = np.inf
        x_hi = -np.inf
        for i in range(n):
            keep[i] = abs(res[i] - med) < 3.0 * scale
            if keep[i]:
                m += 1
                sx += x[i]
                sy += y[i]
                x_lo = min(x_lo, x[i])
                x_hi = max(x_hi, x[i])
        if m < 50 or x_hi - x_lo < 10:
            break
        mx = sx / m
        my = sy / m
        sxy = 0.0
        sxx = 0.0
        for i in range(n):
            if keep[i]:
                dx = x[i] - mx
                sxy += dx * (y[i] - my)
                sxx += dx * dx
        gain = sxy / sxx
        offset = my - gain * mx
    return gain, offset


def gain_fit_ref(x, y):
    """NumPy twin of :func:`gain_fit`."""
    gain, offset = 1.0, 0.0
    for _ in range(3):
        res = y - (gain * x + offset)
        med = np.median(res)
        scale = max(1.4826 * np.median(np.abs(res - med)), 2.0)
        keep = np.abs(res - med) < 3.0 * scale
        xk, yk = x[keep], y[keep]
        if len(xk) < 50 or np.ptp(xk) < 10:
            break
        mx, my = xk.mean(), yk.mean()
        gain = float(np.dot(xk - mx, yk - my) / np.dot(xk - mx, xk - mx))
        offset = float(my - gain * mx)
    return gain, offset


__all__ += [
    "gain_fit",
    "gain_fit_ref",
    "background_median",
    "background_median_ref",
    "median_mad",
    "median_mad_ref",
    "percentiles",
    "percentiles_ref",
]


# --------------------------------------------------------------------------- area resize
# (:mod:`walker.capture.video`) OpenCV's ``INTER_AREA`` shrink by a non-integer factor,
# bit for bit, where every output pixel takes 2 source pixels along each axis (a 4:3
# shrink such as 640x480 -> 480x360): each source row's horizontal sums
# ``h = s0 * a0 + s1 * a1`` and then ``rint(b0 * h(row0) + b1 * h(row1))`` in float32,
# the order of OpenCV's ``resizeArea_``. The tables (:func:`walker.capture.video.area_table`) are
# OpenCV's ``computeResizeAreaTab`` in double, the weights cast to float32.


@nb.njit(cache=True, fastmath=False)
def _area_row(s, i0, i1, w0, w1, h):
    """One source row's horizontal 2-tap sums (flat ``(W * ch,)``) into ``h``."""
    for k in range(h.shape[0]):
        h[k] = np.float32(s[i0[k]]) * w0[k] + np.float32(s[i1[k]]) * w1[k]


@nb.njit(cache=True, fastmath=False)
def area_resize_2tap(src, xi, xw, yi, yw, out):
    """Area shrink of ``src`` ``(H, W, ch)`` uint8 into ``out`` ``(h, w, ch)`` with 2-tap
    tables (:func:`walker.capture.video.area_table`, ``k == 2``); a source row's horizontal sums
    are kept for the next output row that reads it."""
    oh, ow, ch = out.shape
    n = ow * ch
    i0 = np.empty(n, np.int64)
    i1 = np.empty(n, np.int64)
    w0 = np.empty(n, np.float32)
    w1 = np.empty(n, np.float32)
    for dx in range(ow):
        for q in range(ch):
            i0[dx * ch + q] = xi[dx, 0] * ch + q
            i1[dx * ch + q] = xi[dx, 1] * ch + q
            w0[dx * ch + q] = xw[dx, 0]
            w1[dx * ch + q] = xw[dx, 1]
    flat = src.reshape(src.shape[0], src.shape[1] * ch)
    res = out.reshape(oh, n)
    ha = np.empty(n, np.float32)
    hb = np.empty(n, np.float32)
    ra = -1  # the source rows whose sums ha and hb hold
    rb = -1
    zero = np.float32(0.0)
    top = np.float32(255.0)
    for dy in range(oh):
        r0 = yi[dy, 0]
        r1 = yi[dy, 1]
        if ra != r0:
            if rb == r0:
                ha, hb = hb, ha
                ra, rb = rb, ra
            else:
                _area_row(flat[r0], i0, i1, w0, w1, ha)
                ra = r0
        if rb != r1:
            _area_row(flat[r1], i0, i1, w0, w1, hb)
            rb = r1
        b0 = yw[dy, 0]
        b1 = yw[dy, 1]
        o = res[dy]
        for k in range(n):
            v = np.rint(b0 * ha[k] + b1 * hb[k])
            o[k] = np.uint8(min(max(v, zero), top))
    return out


def area_resize_2tap_ref(src, xi, xw, yi, yw, out):
    """NumPy twin of :func:`area_resize_2tap` (float32 throughout, the same order)."""
    s = src.astype(np.float32)

    def horizontal(rows):
        return (
            s[rows][:, xi[:, 0]] * xw[None, :, 0, None]
            + s[rows][:, xi[:, 1]] * xw[None, :, 1, None]
        )

    v = yw[:, 0, None, None] * horizontal(yi[:, 0]) + yw[:, 1, None, None] * horizontal(yi[:, 1])
    out[...] = np.clip(np.rint(v), 0, 255).astype(np.uint8)
    return out


__all__ += ["area_resize_2tap", "area_resize_2tap_ref"]


# --------------------------------------------------------------------------- overlay
# (:mod:`walker.figures`) The model's occluding contours drawn over a frame: a pixel of
# part ``c`` is an edge pixel when a 4-neighbour shows a part (or the background, label
# 0, also beyond the frame) ranked behind it, ``rank[n] < rank[c]``, and, unless
# ``seams``, not the other part of a joint in one limb chain (``seam[c, n]``); the
# rules of :func:`walker.render.edges_from_labels`.


@nb.njit(cache=True, fastmath=False)
def draw_edges(labels, rank, seam, seams, out, colour):
    """Set the edge pixels of a part label image ``(H, W)`` to ``colour`` in ``out``
    ``(H, W, ch)`` in place; returns the number of edge pixels."""
    h, w = labels.shape
    count = 0
    for r in range(h):
        for c in range(w):
            a = labels[r, c]
            if a == 0:
                continue
            ra = rank[a]
            edge = False
            for k in range(4):
                rr = r + (0, 0, 1, -1)[k]
                cc = c + (1, -1, 0, 0)[k]
                b = labels[rr, cc] if 0 <= rr < h and 0 <= cc < w else 0
                if b != a and rank[b] < ra and (seams or not seam[a, b]):
                    edge = True
                    break
            if edge:
                count += 1
                for q in range(out.shape[2]):
                    out[r, c, q] = colour[q]
    return count


def draw_edges_ref(labels, rank, seam, seams, out, colour):
    """NumPy twin of :func:`draw_edges` (by :func:`walker.render.edges_from_labels`)."""
    from walker.render import edges_from_labels

    e = edges_from_labels(labels, seams=bool(seams)) > 0
    out[e] = colour
    return int(e.sum())


__all__ += ["draw_edges", "draw_edges_ref"]


@nb.njit(cache=True, fastmath=False)
def gain_fit_channels(frame, bg, valid, step, qs):
    """:func:`gain_fit` and :func:`percentiles` of every channel on the pixels
    ``[::step, ::step]`` where ``valid`` (row-major), background as x, frame as y.

    Returns ``(n, gains, offsets, pct)``: the number of samples, ``(ch,)`` gains
    and offsets, ``(ch, len(qs))`` percentiles of the background samples; with
    fewer than 200 samples only ``n`` is meaningful (nothing is fitted).
    """
    rows, cols, ch = frame.shape
    n = 0
    for r in range(0, rows, step):
        for c in range(0, cols, step):
            if valid[r, c]:
                n += 1
    gains = np.ones(ch)
    offsets = np.zeros(ch)
    pct = np.zeros((ch, qs.shape[0]))
    if n < 200:
        return n, gains, offsets, pct
    x = np.empty(n)
    y = np.empty(n)
    for q in range(ch):
        k = 0
        hist = np.zeros(256, np.int64)
        for r in range(0, rows, step):
            for c in range(0, cols, step):
                if valid[r, c]:
                    x[k] = bg[r, c, q]
                    y[k] = frame[r, c, q]
                    hist[bg[r, c, q]] += 1
                    k += 1
        gains[q], offsets[q] = gain_fit(x, y)
        pct[q] = _hist_percentiles(hist, n, qs)  # = percentiles(x, qs): x is 8-bit
    return n, gains, offsets, pct


@nb.njit(cache=True, fastmath=False)
def _hist_percentiles(hist, n, qs):
    """:func:`percentiles` of ``n`` integers from their histogram (the same statistics)."""
    cum = np.cumsum(hist)
    out = np.empty(qs.shape[0])
    for i in range(qs.shape[0]):
        idx = qs[i] / 100.0 * (n - 1)
        lo = int(math.floor(idx))
        t = idx - lo
        v_lo = float(np.searchsorted(cum, lo, side="right"))
        v_hi = float(np.searchsorted(cum, min(lo + 1, n - 1), side="right"))
        d = v_hi - v_lo
        out[i] = v_hi - d * (1.0 - t) if t >= 0.5 else v_lo + d * t
    return out


def gain_fit_channels_ref(frame, bg, valid, step, qs):
    """NumPy twin of :func:`gain_fit_channels`."""
    ch = frame.shape[2]
    f = frame[::step, ::step].reshape(-1, ch)
    b = bg[::step, ::step].reshape(-1, ch)
    v = valid[::step, ::step].ravel()
    n = int(v.sum())
    gains, offsets, pct = np.ones(ch), np.zeros(ch), np.zeros((ch, len(qs)))
    if n < 200:
        return n, gains, offsets, pct
    f, b = f[v].astype(np.float64), b[v].astype(np.float64)
    for q in range(ch):
        gains[q], offsets[q] = gain_fit_ref(b[:, q].copy(), f[:, q].copy())
        pct[q] = percentiles_ref(b[:, q], qs)
    return n, gains, offsets, pct


__all__ += ["gain_fit_channels", "gain_fit_channels_ref"]

# the kernels of the model's rendering and of the pursuit live in submodules
from walker._kernels.pursuit import (  # noqa: E402
    lk_iteration,
    lk_iteration_ref,
    lk_normal_equations,
    lk_normal_equations_ref,
)
from walker._kernels.render import blend_part, body_points, capsule_arcs, part_shading  # noqa: E402

__all__ += ["body_points", "capsule_arcs", "part_shading", "blend_part"]
__all__ += ["lk_normal_equations", "lk_normal_equations_ref", "lk_iteration", "lk_iteration_ref"]

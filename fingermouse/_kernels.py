"""Numba kernels of the finger likelihood, each with a plain NumPy twin.

A part's log-likelihood for K affine states (K, 6) reads the per-frame
feature maps of a region of interest (ROI), interleaved as one (H, W, 4)
float32 array indexed ``[row, col, channel]`` so that one lookup fetches all
four: the image gradient ``gx, gy``, a skin-probability map and the
luminance. Template points q = (u, v) map to image points
``p = M q + t``; ROI pixel coordinates are ``p - (x0, y0)``.

Terms, for the sample points of one part (see ``fingermouse.likelihood``):

* edge: along the quadrangle's sides, the gradient component normal to the
  side, ``e = |g . n|``, saturated as ``e / (e + g_half)``, averaged;
* colour: mean skin probability inside minus mean just outside;
* appearance: normalised cross-correlation of the luminance at a grid of
  template points with the part's reference luminance (creases, nail,
  shading), learned at initialisation; insensitive to gain and offset;
* shape: a Gaussian prior keeping the affine map close to a similarity of the
  reference length (aspect, shear, log-scale); reflections are impossible.

* tip (distal part only): the fingertip's end, edge strength across it
  plus the absence of skin just beyond it, in [0, 2];

``log L = w_edge * edge + w_colour * colour + w_app * ncc + w_tip * tip - shape``.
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
    exp_neg,
    gaussian_edges_expected_log,
    kde_prior_log,
    max_product_start,
)

# fast-math without the no-inf/no-nan assumptions (impossible states are -inf)
_FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}


def _bilinear_ref(img, x, y):
    """Bilinear lookup of img (H, W) at arrays of (x, y) pixels (col, row), 0
    outside (the last row and column count as outside): the NumPy twin of one
    channel of the kernels' lookups (:func:`_project` and :func:`_lerp`)."""
    h, w = img.shape
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    inside = (x >= 0) & (x < w - 1) & (y >= 0) & (y < h - 1)
    xc = np.where(inside, x, 0.0)  # outside (or NaN): any cell, the value is 0
    yc = np.where(inside, y, 0.0)
    c0 = np.minimum(xc.astype(int), max(w - 2, 0))
    r0 = np.minimum(yc.astype(int), max(h - 2, 0))
    fx, fy = xc - c0, yc - r0
    c1, r1 = np.minimum(c0 + 1, w - 1), np.minimum(r0 + 1, h - 1)
    img = img.astype(float)
    top = img[r0, c0] * (1 - fx) + img[r0, c1] * fx
    bot = img[r1, c0] * (1 - fx) + img[r1, c1] * fx
    return np.where(inside, top * (1 - fy) + bot * fy, 0.0)


#: rows of the per-call workspace of :func:`_likelihood_batch` (plus two per side)
_WS_ROWS = 17


@nb.njit(cache=True, boundscheck=False, fastmath=_FAST)
def _project(st, u, v, k_n, wm1, hm1, row, fx, fy, ins, idx):
    """Template point (u, v) in each of K states ``st`` (6, K) (rows a11, a12,
    a21, a22 and the ROI-relative translation): its bilinear cell as a flat
    index of channel 0 of the (H, W, 4) maps, the fractions within the cell,
    and 1 inside / 0 outside the maps (then the cell is (0, 0), never out of
    bounds, also for NaN coordinates)."""
    for k in range(k_n):
        x = st[0, k] * u + st[1, k] * v + st[4, k]
        y = st[2, k] * u + st[3, k] * v + st[5, k]
        inside = (x >= 0.0) & (y >= 0.0) & (x < wm1) & (y < hm1)
        xc = x if inside else 0.0
        yc = y if inside else 0.0
        c0 = int(xc)
        r0 = int(yc)
        fx[k] = xc - c0
        fy[k] = yc - r0
        ins[k] = 1.0 if inside else 0.0
        idx[k] = np.uint64(r0 * row + 4 * c0)


@nb.njit(cache=True, inline="always", boundscheck=False, fastmath=_FAST)
def _lerp(mf, i, row, four, fx, fy):
    """Bilinear value of the flat maps ``mf`` in the cell at flat index i."""
    a = mf[i]
    top = a + (mf[i + four] - a) * fx
    b = mf[i + row]
    bot = b + (mf[i + row + four] - b) * fx
    return top + (bot - top) * fy


@nb.njit(cache=True, boundscheck=False, fastmath=_FAST)
def _likelihood_batch(
    st,
    k_n,
    edge_q,
    edge_side,
    side_t,
    in_q,
    out_q,
    app_q,
    app_ref,
    maps,
    g_half,
    w_edge,
    w_colour,
    w_app,
    w_tip,
    n_beyond,
    ref_length,
    shape_sigma,
    ws,
    idx,
    out,
):
    """Log-likelihood ``out[:k_n]`` of the K part states ``st`` (6, K), rows
    a11, a12, a21, a22, tx, ty with the translation relative to the ROI; see
    :func:`part_log_likelihood`. One template point at a time for all states,
    so that the coordinate arithmetic vectorises. ``ws`` (_WS_ROWS + 2 S, K)
    float64 and ``idx`` (K,) uint64 are scratch space."""
    h = maps.shape[0]
    w = maps.shape[1]
    mf = maps.reshape(-1)
    row = np.uint64(4 * w)
    four = np.uint64(4)
    wm1 = w - 1.0
    hm1 = h - 1.0
    fx, fy, ins = ws[0], ws[1], ws[2]
    edge, cap, inside, outside, beyond = ws[3], ws[4], ws[5], ws[6], ws[7]
    sv, sv2, svr = ws[8], ws[9], ws[10]
    n_side = side_t.shape[0]
    for r in range(3, 11):
        for k in range(k_n):
            ws[r, k] = 0.0
    for j in range(n_side):  # unit normal of each side in the image
        nx, ny = ws[_WS_ROWS + 2 * j], ws[_WS_ROWS + 2 * j + 1]
        tu = side_t[j, 0]
        tv = side_t[j, 1]
        for k in range(k_n):
            a = -(st[2, k] * tu + st[3, k] * tv)
            b = st[0, k] * tu + st[1, k] * tv
            inv = 1.0 / math.sqrt(a * a + b * b)
            nx[k] = a * inv
            ny[k] = b * inv
    n_cap = 0
    for j in range(edge_q.shape[0]):
        _project(st, edge_q[j, 0], edge_q[j, 1], k_n, wm1, hm1, row, fx, fy, ins, idx)
        side = edge_side[j]
        nx, ny = ws[_WS_ROWS + 2 * side], ws[_WS_ROWS + 2 * side + 1]
        is_cap = 1.0 if side == 2 else 0.0
        n_cap += side == 2
        for k in range(k_n):
            i = idx[k]
            gx = _lerp(mf, i, row, four, fx[k], fy[k])
            gy = _lerp(mf, i + np.uint64(1), row, four, fx[k], fy[k])
            e = abs(gx * nx[k] + gy * ny[k]) * ins[k]
            sat = e / (e + g_half)
            edge[k] += sat
            cap[k] += sat * is_cap
    for j in range(in_q.shape[0]):
        _project(st, in_q[j, 0], in_q[j, 1], k_n, wm1, hm1, row, fx, fy, ins, idx)
        for k in range(k_n):
            inside[k] += _lerp(mf, idx[k] + np.uint64(2), row, four, fx[k], fy[k]) * ins[k]
    n_out = out_q.shape[0]
    for j in range(n_out):
        _project(st, out_q[j, 0], out_q[j, 1], k_n, wm1, hm1, row, fx, fy, ins, idx)
        is_beyond = 1.0 if j >= n_out - n_beyond else 0.0
        for k in range(k_n):
            val = _lerp(mf, idx[k] + np.uint64(2), row, four, fx[k], fy[k]) * ins[k]
            outside[k] += val
            beyond[k] += val * is_beyond
    n_app = app_q.shape[0]
    for j in range(n_app):
        _project(st, app_q[j, 0], app_q[j, 1], k_n, wm1, hm1, row, fx, fy, ins, idx)
        ref = app_ref[j]
        for k in range(k_n):
            val = _lerp(mf, idx[k] + np.uint64(3), row, four, fx[k], fy[k]) * ins[k]
            sv[k] += val
            sv2[k] += val * val
            svr[k] += val * ref
    for k in range(k_n):
        a11, a12, a21, a22 = st[0, k], st[1, k], st[2, k], st[3, k]
        det = a11 * a22 - a12 * a21
        c1 = math.sqrt(a11 * a11 + a21 * a21)
        c2 = math.sqrt(a12 * a12 + a22 * a22)
        if not (det > 0.0 and c1 > 1e-9 and c2 > 1e-9):
            out[k] = -np.inf  # degenerate or reflected (or NaN)
            continue
        aspect = (c1 - c2) / (c1 + c2)
        shear = (a11 * a12 + a21 * a22) / (c1 * c2)
        log_scale = 0.5 * math.log(det) - math.log(ref_length)
        shape = 0.5 * (
            (aspect / shape_sigma[0]) ** 2
            + (shear / shape_sigma[1]) ** 2
            + (log_scale / shape_sigma[2]) ** 2
        )
        colour = inside[k] / in_q.shape[0] - outside[k] / n_out
        tip = 0.0
        if n_beyond > 0 and n_cap > 0:
            tip = cap[k] / n_cap + 1.0 - beyond[k] / n_beyond
        # NCC against the zero-mean reference: sum (v - mean) r = sum v r
        sq = sv2[k] - sv[k] * sv[k] / n_app
        ncc = svr[k] / math.sqrt(sq) if sq > 1e-6 else 0.0
        out[k] = (
            w_edge * edge[k] / edge_q.shape[0]
            + w_colour * colour
            + w_app * ncc
            + w_tip * tip
            - shape
        )


@nb.njit(cache=True, boundscheck=False, fastmath=_FAST)
def part_log_likelihood(
    samples,
    edge_q,
    edge_side,
    side_t,
    in_q,
    out_q,
    app_q,
    app_ref,
    maps,
    x0,
    y0,
    g_half,
    w_edge,
    w_colour,
    w_app,
    w_tip,
    n_beyond,
    ref_length,
    shape_sigma,
):
    """Log-likelihood (K,) of affine part states ``samples`` (K, 6).

    maps : (H, W, 4) float32 channels gx, gy, skin, luminance of the ROI.
    edge_q : (Ne, 2) template points on the sides; edge_side (Ne,) int the
        index of each point's side in side_t (S, 2), the sides' template tangents.
    in_q, out_q : (Ni, 2), (No, 2) template points inside / just outside.
    app_q, app_ref : (Na, 2) template points and their reference luminance,
        zero-mean and unit-norm.
    shape_sigma : (3,) std of aspect, shear and log-scale deviations.
    """
    k_n = samples.shape[0]
    st = np.empty((6, k_n))
    for k in range(k_n):
        for a in range(6):
            st[a, k] = samples[k, a]
        st[4, k] -= x0
        st[5, k] -= y0
    ws = np.empty((_WS_ROWS + 2 * side_t.shape[0], k_n))
    idx = np.empty(k_n, np.uint64)
    out = np.empty(k_n)
    _likelihood_batch(
        st, k_n, edge_q, edge_side, side_t, in_q, out_q, app_q, app_ref, maps, g_half,
        w_edge, w_colour, w_app, w_tip, n_beyond, ref_length, shape_sigma, ws, idx, out,
    )  # fmt: skip
    return out


def part_log_likelihood_ref(
    samples,
    edge_q,
    edge_side,
    side_t,
    in_q,
    out_q,
    app_q,
    app_ref,
    maps,
    x0,
    y0,
    g_half,
    w_edge,
    w_colour,
    w_app,
    w_tip,
    n_beyond,
    ref_length,
    shape_sigma,
):
    """NumPy twin of :func:`part_log_likelihood`."""
    gx, gy, skin, lum = (maps[:, :, c] for c in range(4))
    edge_t = side_t[edge_side]
    s = np.asarray(samples, float)
    m = s[:, :4].reshape(-1, 2, 2)  # [[a11, a12], [a21, a22]]
    t = s[:, 4:6] - np.array([x0, y0])

    def project(q):
        return np.einsum("kij,nj->kni", m, q) + t[:, None, :]

    det = np.linalg.det(m)
    c1 = np.linalg.norm(m[:, :, 0], axis=1)
    c2 = np.linalg.norm(m[:, :, 1], axis=1)
    valid = (det > 0) & (c1 > 1e-9) & (c2 > 1e-9)
    with np.errstate(divide="ignore", invalid="ignore"):
        aspect = (c1 - c2) / (c1 + c2)
        shear = np.sum(m[:, :, 0] * m[:, :, 1], axis=1) / (c1 * c2)
        log_scale = 0.5 * np.log(np.where(valid, det, 1.0)) - np.log(ref_length)
    shape = 0.5 * (
        (aspect / shape_sigma[0]) ** 2
        + (shear / shape_sigma[1]) ** 2
        + (log_scale / shape_sigma[2]) ** 2
    )
    pe = project(edge_q)
    tang = np.einsum("kij,nj->kni", m, edge_t)
    normal = np.stack([-tang[..., 1], tang[..., 0]], axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    g = np.stack(
        [_bilinear_ref(gx, pe[..., 0], pe[..., 1]), _bilinear_ref(gy, pe[..., 0], pe[..., 1])],
        axis=-1,
    )
    e = np.abs(np.sum(g * normal, axis=-1))
    sat = e / (e + g_half)
    edge = np.mean(sat, axis=1)
    pi, po = project(in_q), project(out_q)
    out_skin = _bilinear_ref(skin, po[..., 0], po[..., 1])
    colour = np.mean(_bilinear_ref(skin, pi[..., 0], pi[..., 1]), axis=1) - np.mean(out_skin, 1)
    cap = edge_side == 2
    if n_beyond > 0 and np.any(cap):
        tip = np.mean(sat[:, cap], axis=1) + 1.0 - np.mean(out_skin[:, -n_beyond:], axis=1)
    else:
        tip = 0.0
    pa = project(app_q)
    vals = _bilinear_ref(lum, pa[..., 0], pa[..., 1])
    dev = vals - vals.mean(axis=1, keepdims=True)
    sq = np.sum(dev**2, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ncc = np.where(sq > 1e-6, dev @ app_ref / np.sqrt(sq), 0.0)
    out = w_edge * edge + w_colour * colour + w_app * ncc + w_tip * tip - shape
    return np.where(valid, out, -np.inf)


# ---------------------------------------------------------------------------
# Per-frame feature maps
# ---------------------------------------------------------------------------


@nb.njit(cache=True, boundscheck=False, fastmath=_FAST)
def _sobel_row(up, mid, dn, gx, gy, w):
    """3x3 Sobel gradients / 8 of the interior of row ``mid`` (rows ``up`` and
    ``dn`` around it) into gx, gy: plain rows, so that the loop vectorises."""
    two = np.float32(2.0)
    eighth = np.float32(0.125)
    for c in range(1, w - 1):
        left, right = c - 1, c + 1
        gx[c] = (
            (up[right] - up[left]) + two * (mid[right] - mid[left]) + (dn[right] - dn[left])
        ) * eighth
        gy[c] = ((dn[left] - up[left]) + two * (dn[c] - up[c]) + (dn[right] - up[right])) * eighth


@nb.njit(cache=True, boundscheck=False, fastmath=_FAST)
def feature_maps(ycrcb, lut):
    """The interleaved (H, W, 4) float32 maps gx, gy, skin, luminance of a
    YCrCb uint8 patch (H, W, 3), H, W >= 2: the 3x3 Sobel gradients of the
    luminance scaled by 1/8 (borders reflected as OpenCV's BORDER_REFLECT_101)
    and the skin probability ``lut[Cr, Cb]``, a row at a time."""
    h, w = ycrcb.shape[0], ycrcb.shape[1]
    lum = np.empty((h, w), np.float32)
    for r in range(h):
        for c in range(w):
            lum[r, c] = ycrcb[r, c, 0]
    out = np.empty((h, w, 4), np.float32)
    gx = np.empty(w, np.float32)
    gy = np.empty(w, np.float32)
    two = np.float32(2.0)
    eighth = np.float32(0.125)
    for r in range(h):
        up = lum[r - 1 if r > 0 else 1]
        mid = lum[r]
        dn = lum[r + 1 if r < h - 1 else h - 2]
        _sobel_row(up, mid, dn, gx, gy, w)
        for c in (0, w - 1):  # the border columns, reflected
            cl = c - 1 if c > 0 else 1
            cr = c + 1 if c < w - 1 else w - 2
            gx[c] = ((up[cr] - up[cl]) + two * (mid[cr] - mid[cl]) + (dn[cr] - dn[cl])) * eighth
            gy[c] = ((dn[cl] - up[cl]) + two * (dn[c] - up[c]) + (dn[cr] - up[cr])) * eighth
        row = out[r]
        for c in range(w):
            row[c, 0] = gx[c]
            row[c, 1] = gy[c]
            row[c, 2] = lut[ycrcb[r, c, 1], ycrcb[r, c, 2]]
            row[c, 3] = mid[c]
    return out


def feature_maps_ref(ycrcb, lut):
    """NumPy twin of :func:`feature_maps` (the gradients written out as the
    Sobel stencil with reflected borders)."""
    lum = ycrcb[:, :, 0].astype(np.float32)
    h, w = lum.shape
    rows = np.r_[1, np.arange(h), h - 2][: h + 2] if h > 1 else np.zeros(3, int)
    cols = np.r_[1, np.arange(w), w - 2][: w + 2] if w > 1 else np.zeros(3, int)
    p = lum[np.ix_(rows, cols)]  # padded by reflection (101)
    dx = p[:, 2:] - p[:, :-2]  # (h + 2, w)
    dy = p[2:, :] - p[:-2, :]  # (h, w + 2)
    out = np.empty((h, w, 4), np.float32)
    out[:, :, 0] = (dx[:-2] + 2 * dx[1:-1] + dx[2:]) * 0.125
    out[:, :, 1] = (dy[:, :-2] + 2 * dy[:, 1:-1] + dy[:, 2:]) * 0.125
    out[:, :, 2] = lut[ycrcb[:, :, 1], ycrcb[:, :, 2]]
    out[:, :, 3] = lum
    return out


# ---------------------------------------------------------------------------
# The whole SV-MAP annealing stage of one frame in one call
# ---------------------------------------------------------------------------


@nb.njit(cache=True, inline="always", boundscheck=False, fastmath=_FAST)
def _score_part(i, x, k_n, parts, image, scratch, out):
    """Log-likelihood ``out[:k_n]`` of part i's states ``x`` (>= k_n, 6); NaN
    counts as impossible. ``parts`` is the packed template (offsets, edge_q,
    edge_side, side_t, in_q, out_q, app_q, app_ref, n_beyond); ``image`` the
    frame's side of the likelihood (:func:`anneal_parts`); ``scratch``
    (st, ws, idx) from :func:`_score_scratch`."""
    offsets, edge_q, edge_side, side_t, in_q, out_q, app_q, app_ref, n_beyond = parts
    maps, x0, y0, g_half, weights, shape_sigma, ref_length = image[:7]
    st, ws, idx = scratch
    e0, e1 = offsets[i, 0], offsets[i + 1, 0]
    s0, s1 = offsets[i, 1], offsets[i + 1, 1]
    i0, i1 = offsets[i, 2], offsets[i + 1, 2]
    o0, o1 = offsets[i, 3], offsets[i + 1, 3]
    a0, a1 = offsets[i, 4], offsets[i + 1, 4]
    for k in range(k_n):
        for a in range(6):
            st[a, k] = x[k, a]
        st[4, k] -= x0
        st[5, k] -= y0
    _likelihood_batch(
        st, k_n, edge_q[e0:e1], edge_side[e0:e1], side_t[s0:s1], in_q[i0:i1], out_q[o0:o1],
        app_q[a0:a1], app_ref[a0:a1], maps, g_half[i], weights[0], weights[1], weights[2],
        weights[3], n_beyond[i], ref_length[i], shape_sigma, ws, idx, out,
    )  # fmt: skip
    lim_ref, lim_on, lim_prm = image[7], image[8], image[9]
    _joint_limits(x, k_n, lim_ref[i], lim_on[i], lim_prm, out)
    for k in range(k_n):
        if math.isnan(out[k]):
            out[k] = -np.inf


@nb.njit(cache=True, inline="always", boundscheck=False, fastmath=_FAST)
def _joint_limits(x, k_n, ref, on, prm, out):
    """Add to ``out[:k_n]`` the log prior of the finger's joint limits for a
    part's states ``x`` (>= k_n, 6): the flexion from the parent's axis
    ``ref[0]`` to the part's axis (when ``on[0]``) and from the part's axis to
    the child's ``ref[1]`` (when ``on[1]``), each in [lo, hi] rad, a
    half-Gaussian of std 1 / inv beyond (``prm``: flex_sign, lo, hi, inv).
    A part's axis is the first column of its map, (a11, a21)."""
    sign, lo, hi, inv = prm[0], prm[1], prm[2], prm[3]
    if inv == 0.0:
        return
    # within the limits (hi - lo < pi) when sin(a - lo) >= 0 and sin(hi - a) >= 0:
    # the angle itself only beyond them
    clo, slo, chi, shi = math.cos(lo), math.sin(lo), math.cos(hi), math.sin(hi)
    for side in range(2):
        if on[side] == 0.0:
            continue
        rx, ry = ref[side, 0], ref[side, 1]
        for k in range(k_n):
            ax, ay = x[k, 0], x[k, 2]
            if side == 0:
                cr, dt = sign * (rx * ay - ry * ax), rx * ax + ry * ay
            else:
                cr, dt = sign * (ax * ry - ay * rx), ax * rx + ay * ry
            if cr * clo - dt * slo >= 0.0 and dt * shi - cr * chi >= 0.0:
                continue
            a = math.atan2(cr, dt)
            if a < lo:
                out[k] -= 0.5 * ((lo - a) * inv) ** 2
            elif a > hi:
                out[k] -= 0.5 * ((a - hi) * inv) ** 2


@nb.njit(cache=True, inline="always", boundscheck=False, fastmath=_FAST)
def _flexion(sign, rx, ry, ax, ay):
    """The signed flexion (rad) from the axis (rx, ry) to the axis (ax, ay)."""
    return math.atan2(sign * (rx * ay - ry * ax), rx * ax + ry * ay)


@nb.njit(cache=True, inline="always", boundscheck=False, fastmath=_FAST)
def _dip_band(i, x, k_n, mu, prm, out):
    """Add to ``out[:k_n]`` the soft prior of the DIP-PIP coupling for part i's
    states ``x`` (>= k_n, 6) with the other parts at their current means
    ``mu`` (n >= 3, 6): the DIP flexion q (middle to distal axis) outside the
    band [r_lo * max(p, 0) - margin, r_hi * max(p, 0) + margin] about the PIP
    flexion p (proximal to middle axis) costs a half-Gaussian of std 1 / inv
    (``prm``: flex_sign, r_lo, r_hi, margin rad, inv, first part it applies
    to; inv 0: off). Each sample is judged with its own neighbours' axes."""
    sign, r_lo, r_hi, margin, inv = prm[0], prm[1], prm[2], prm[3], prm[4]
    if inv == 0.0 or i < prm[5] or i > 2 or mu.shape[0] < 3:
        return
    for k in range(k_n):
        a0x, a0y = mu[0, 0], mu[0, 2]
        a1x, a1y = mu[1, 0], mu[1, 2]
        a2x, a2y = mu[2, 0], mu[2, 2]
        if i == 0:
            a0x, a0y = x[k, 0], x[k, 2]
        elif i == 1:
            a1x, a1y = x[k, 0], x[k, 2]
        else:
            a2x, a2y = x[k, 0], x[k, 2]
        p = max(_flexion(sign, a0x, a0y, a1x, a1y), 0.0)
        q = _flexion(sign, a1x, a1y, a2x, a2y)
        lo, hi = r_lo * p - margin, r_hi * p + margin
        if q < lo:
            out[k] -= 0.5 * ((lo - q) * inv) ** 2
        elif q > hi:
            out[k] -= 0.5 * ((q - hi) * inv) ** 2


@nb.njit(cache=True)
def dip_band_log(i, samples, mu, prm):
    """The DIP-PIP coupling's log prior (K,) of part i's states ``samples``
    (K, 6) with the parts at ``mu`` (n, 6) (:func:`_dip_band`)."""
    out = np.zeros(samples.shape[0])
    _dip_band(i, samples, samples.shape[0], mu, prm, out)
    return out


def dip_band_log_ref(i, samples, mu, prm):
    """NumPy twin of :func:`dip_band_log`."""
    sign, r_lo, r_hi, margin, inv, first = prm
    s = np.asarray(samples, float)
    if inv == 0.0 or i < first or i > 2 or len(mu) < 3:
        return np.zeros(len(s))
    axes = [np.broadcast_to(np.asarray(mu[j], float)[[0, 2]], (len(s), 2)) for j in range(3)]
    axes[i] = s[:, [0, 2]]

    def flexion(r, a):
        return np.arctan2(sign * (r[:, 0] * a[:, 1] - r[:, 1] * a[:, 0]), np.sum(r * a, axis=1))

    p = np.maximum(flexion(axes[0], axes[1]), 0.0)
    q = flexion(axes[1], axes[2])
    lo, hi = r_lo * p - margin, r_hi * p + margin
    below, above = np.maximum(lo - q, 0.0), np.maximum(q - hi, 0.0)
    return -0.5 * (below * inv) ** 2 - 0.5 * (above * inv) ** 2


@nb.njit(cache=True)
def joint_limits_log(samples, ref, on, prm):
    """The joint-limit log prior (K,) of one part's states ``samples`` (K, 6)
    (:func:`_joint_limits`; ``ref`` (2, 2), ``on`` (2,), ``prm`` (4,))."""
    out = np.zeros(samples.shape[0])
    _joint_limits(samples, samples.shape[0], ref, on, prm, out)
    return out


def joint_limits_log_ref(samples, ref, on, prm):
    """NumPy twin of :func:`joint_limits_log`."""
    sign, lo, hi, inv = prm
    s = np.asarray(samples, float)
    ax, ay = s[:, 0], s[:, 2]
    out = np.zeros(len(s))
    for side in range(2):
        if on[side] == 0.0:
            continue
        rx, ry = ref[side]
        if side == 0:
            a = sign * np.arctan2(rx * ay - ry * ax, rx * ax + ry * ay)
        else:
            a = sign * np.arctan2(ax * ry - ay * rx, ax * rx + ay * ry)
        below, above = np.maximum(lo - a, 0.0), np.maximum(a - hi, 0.0)
        out -= 0.5 * (below * inv) ** 2 + 0.5 * (above * inv) ** 2
    return out


@nb.njit(cache=True, inline="always")
def _score_scratch(parts, n_parts, k_max):
    """Scratch space of :func:`_score_part` for up to ``k_max`` states."""
    offsets = parts[0]
    max_sides = 0
    for i in range(n_parts):
        max_sides = max(max_sides, offsets[i + 1, 1] - offsets[i, 1])
    st = np.empty((6, k_max))  # states as rows, translation relative to the ROI
    return st, np.empty((_WS_ROWS + 2 * max_sides, k_max)), np.empty(k_max, np.uint64)


@nb.njit(cache=True, boundscheck=False, fastmath=_FAST)
def anneal_parts(problem, edges, forest, parts, image):
    """SV-MAP's steps 2 and 3 (``svmap.SVMAP``) for n finger parts in one call:
    svmap's sweep kernels (``svmap._kernels``: :func:`max_product_start`,
    :func:`annealing_samples`, :func:`add_kde_prior`,
    :func:`gaussian_edges_expected_log`, :func:`annealed_mean`) around the
    finger's likelihood (:func:`_score_part`), inlined.

    problem : tuple
        The fields of ``svmap.AnnealingProblem`` in order (mu, prior_centres,
        prior_log_w, prior_whiten, prior_log_norm, t_factor, t_diag, sweeps,
        draws, antithetic, particles, unconstrained_iterations), particles
        (n, K, d). With K > 0 the particles' likelihoods are evaluated,
        mean-field sweeps weight them and the annealing starts at their
        max-product joint MAP; with K = 0 it starts at mu.
    edges, forest : tuple
        ``MarkovNetwork.gaussian_edge_arrays()`` and ``forest_order()``.
    parts : tuple
        The packed templates (``fingermouse.likelihood.PackedParts.as_tuple()``).
    image : tuple
        (maps (H, W, 4) float32, x0, y0, g_half (n,) per part, (w_edge, w_colour, w_app,
        w_tip), shape_sigma (3,), ref_length (n,), lim_ref (n, 2, 2), lim_on
        (n, 2), lim_prm (4,), dip_prm (6,)): the frame's features, the
        likelihood's settings, the joint limits (:func:`_joint_limits`, per
        part) and the DIP-PIP coupling (:func:`_dip_band`, in the annealing
        sweeps only: about the other parts' current means).

    Returns mu (n, d), last samples (n, K, d), their log weights (n, K),
    updated (n,), the means after every sweep (S + 1, n, d) (the first row is
    the start), the particles' log weights (n, K) and the log-likelihood at
    each final mean (n,).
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
    like = _score_scratch(parts, n, max(k_n, k_p, 1))
    ll = np.empty(max(k_n, k_p, 1))
    dip_prm = image[10]
    prior_scratch = (
        np.empty(d), np.empty(d), np.ones(d), np.empty((d, n_centres)), np.empty(n_centres),
        np.empty(n_centres), np.empty(n_centres),
    )  # fmt: skip
    z, ones, terms = prior_scratch[0], prior_scratch[2], prior_scratch[5]
    # step 2 and the start: the unconstrained particle sets
    mu = mu0.copy()
    particle_lw = np.empty((n, k_p))
    if k_p > 0:
        ll_p = np.empty((n, k_p))
        unary = np.empty((n, k_p))
        for i in range(n):
            _score_part(i, particles[i], k_p, parts, image, like, ll)
            for k in range(k_p):
                ll_p[i, k] = ll[k]
                unary[i, k] = ll[k] + kde_prior_log(
                    particles[i, k], prior_whiten[i], centres_t[i], prior_log_w[i],
                    prior_log_norm[i], z, ones, terms,
                )  # fmt: skip
        max_product_start(
            particles, ll_p, unary, edges, forest, unconstrained_sweeps, mu, particle_lw
        )
    # step 3: anneal, m = 1..M, T_m = T_max / m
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
                _score_part(i, x, k_n, parts, image, like, ll)
                _dip_band(i, x, k_n, mu, dip_prm, ll)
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
        _score_part(i, mu[i : i + 1], 1, parts, image, like, ll)
        final_ll[i] = ll[0]
    return mu, last_x, last_lw, updated, trace, particle_lw, final_ll


def anneal_parts_ref(problem, edges, forest, parts, image):
    """NumPy twin of :func:`anneal_parts`: svmap's twin of the same sweep
    (:func:`svmap._kernels.fused_anneal_ref`) around the finger's part likelihood."""
    offsets, edge_q, edge_side, side_t, in_q, out_q, app_q, app_ref, n_beyond = parts
    maps, x0, y0, g_half, weights, shape_sigma, ref_length = image[:7]
    lim_ref, lim_on, lim_prm, dip_prm = image[7:]

    def score(i, x):
        rows = [slice(offsets[i, c], offsets[i + 1, c]) for c in range(5)]
        out = part_log_likelihood_ref(
            x, edge_q[rows[0]], edge_side[rows[0]], side_t[rows[1]], in_q[rows[2]],
            out_q[rows[3]], app_q[rows[4]], app_ref[rows[4]], maps, x0, y0, g_half[i],
            *weights, n_beyond[i], ref_length[i], shape_sigma,
        )  # fmt: skip
        out = out + joint_limits_log_ref(x, lim_ref[i], lim_on[i], lim_prm)
        return np.where(np.isnan(out), -np.inf, out)

    def coupling(i, x, mu):
        return dip_band_log_ref(i, x, mu, dip_prm)

    return sk.fused_anneal_ref(score, problem, edges, forest, coupling=coupling)


# ---------------------------------------------------------------------------
# Process noise shaped like finger motion
# ---------------------------------------------------------------------------


@nb.njit(cache=True)
def shaped_covs(states, rotation_std, log_scale_std, shape_fraction, translation_var):
    """(n, 6, 6) covariances of part states (n, 6) shaped like finger motion:
    rotation about each part's base joint (std per part, rad), log-scale,
    shape jitter (fraction of the part's length) and translation (variance
    per part, px^2). Affine map M: d/dphi of R(phi) M is (-m21, -m22, m11,
    m12), d/dlog(s) of s M is M itself."""
    n = states.shape[0]
    out = np.zeros((n, 6, 6))
    rot = np.zeros(6)
    scale = np.zeros(6)
    for i in range(n):
        m11, m12, m21, m22 = states[i, 0], states[i, 1], states[i, 2], states[i, 3]
        rot[0], rot[1], rot[2], rot[3] = -m21, -m22, m11, m12
        scale[0], scale[1], scale[2], scale[3] = m11, m12, m21, m22
        r2 = rotation_std[i] ** 2
        s2 = log_scale_std**2
        for a in range(4):
            for b in range(4):
                out[i, a, b] = r2 * rot[a] * rot[b] + s2 * scale[a] * scale[b]
        shape_var = (shape_fraction * math.hypot(m11, m21)) ** 2
        for a in range(4):
            out[i, a, a] += shape_var
        out[i, 4, 4] = translation_var[i]
        out[i, 5, 5] = translation_var[i]
    return out


def shaped_covs_ref(
    states: np.ndarray,
    rotation_std: np.ndarray,
    log_scale_std: float,
    shape_fraction: float,
    translation_var: np.ndarray,
) -> np.ndarray:
    """NumPy twin of :func:`shaped_covs`."""
    m = states[:, :4]
    zero = np.zeros(len(states))
    # d/dphi of R(phi) M, and d/dlog(s) of s M
    rot = np.stack([-m[:, 2], -m[:, 3], m[:, 0], m[:, 1], zero, zero], axis=1)
    scale = np.concatenate([m, np.zeros((len(states), 2))], axis=1)
    shape_var = (shape_fraction * np.hypot(m[:, 0], m[:, 2])) ** 2
    diag = np.concatenate(
        [np.repeat(shape_var[:, None], 4, 1), np.repeat(translation_var[:, None], 2, 1)], 1
    )
    return (
        (rotation_std**2)[:, None, None] * rot[:, :, None] * rot[:, None, :]
        + log_scale_std**2 * scale[:, :, None] * scale[:, None, :]
        + diag[:, :, None] * np.eye(6)
    )


# ---------------------------------------------------------------------------
# The skin-colour table
# ---------------------------------------------------------------------------


@nb.njit(cache=True, fastmath=_FAST)
def skin_lut(mean_cr, mean_cb, inv_cov, inv_two_spread2):
    """(256, 256) float32 table ``lut[Cr, Cb] = exp(-d^2 inv_two_spread2)`` of
    the Mahalanobis distance d under a Gaussian chroma model (mean, inverse
    covariance (2, 2)); rebuilt whenever the model adapts."""
    out = np.empty((256, 256), np.float32)
    i00, i01, i11 = inv_cov[0, 0], inv_cov[0, 1], inv_cov[1, 1]
    for c in range(256):
        dc = c - mean_cr
        for b in range(256):
            db = b - mean_cb
            d2 = i00 * dc * dc + 2.0 * i01 * dc * db + i11 * db * db
            out[c, b] = exp_neg(-d2 * inv_two_spread2)
    return out


def skin_lut_ref(mean_cr, mean_cb, inv_cov, inv_two_spread2):
    """NumPy twin of :func:`skin_lut`."""
    dc = np.arange(256.0)[:, None] - mean_cr
    db = np.arange(256.0)[None, :] - mean_cb
    d2 = inv_cov[0, 0] * dc**2 + 2 * inv_cov[0, 1] * dc * db + inv_cov[1, 1] * db**2
    return np.exp(-d2 * inv_two_spread2).astype(np.float32)


# ---------------------------------------------------------------------------
# The tracker's per-frame glue: the flow's part motion, the estimates' bounds
# ---------------------------------------------------------------------------


@nb.njit(cache=True, boundscheck=False)
def flow_steps(local, new, status, back, status_b, n_parts, out):
    """Each part's state change (``out`` (n_parts, 6)) from the forward-backward
    checked Lucas-Kanade flow of points along the parts' axes (``local``
    (n_parts * P, 2) float32 starts, P per part from base to end; ``new`` and
    ``back`` (N, 1, 2) float32 the forward and backward results, ``status``
    and ``status_b`` (N, 1) uint8). A point passes when both calls found it
    and it came back within 2 px; the points that did not move with the
    median of those that did. Each part's base moves with the mean of its
    first two points, its axis with the mean of its last two (the change of
    ``model.state_from_segment``). Returns False, ``out`` untouched, when
    fewer than 4 points pass. (No fast-math: the same rounding as
    :func:`flow_steps_ref`.)"""
    n = local.shape[0]
    p_n = n // n_parts
    good = np.empty(n, np.bool_)
    count = 0
    for i in range(n):
        ex = back[i, 0, 0] - local[i, 0]  # (float32, as NumPy's)
        ey = back[i, 0, 1] - local[i, 1]
        fb2 = ex * ex + ey * ey
        good[i] = status[i, 0] == 1 and status_b[i, 0] == 1 and fb2 < np.float32(4.0)
        count += good[i]
    if count < 4:
        return False
    flow = np.empty((n, 2))
    col = np.empty(count)
    for c in range(2):
        m = 0
        for i in range(n):
            flow[i, c] = np.float64(new[i, 0, c]) - np.float64(local[i, c])
            if good[i]:
                col[m] = flow[i, c]
                m += 1
        col.sort()
        median = (col[(count - 1) // 2] + col[count // 2]) / 2.0
        for i in range(n):
            if not good[i]:
                flow[i, c] = median
    for p in range(n_parts):
        first, last = p * p_n, (p + 1) * p_n
        bx = (flow[first, 0] + flow[first + 1, 0]) / 2
        by = (flow[first, 1] + flow[first + 1, 1]) / 2
        ax = (flow[last - 2, 0] + flow[last - 1, 0]) / 2 - bx
        ay = (flow[last - 2, 1] + flow[last - 1, 1]) / 2 - by
        out[p, 0] = ax
        out[p, 3] = ax
        out[p, 1] = -ay
        out[p, 2] = ay
        out[p, 4] = bx
        out[p, 5] = by
    return True


def median_rows_ref(a):
    """``np.median(a, axis=0)`` of a small (n, d) array, at a tenth of its cost."""
    s = np.sort(a, axis=0)
    n = s.shape[0]
    return (s[(n - 1) // 2] + s[n // 2]) / 2.0


def similarity_step_ref(d_base, d_axis):
    """(n, 6) state change of parts whose base moves by ``d_base`` (n, 2) and
    whose axis vector (base to end) changes by ``d_axis`` (n, 2): the change of
    ``state_from_segment``, which is linear in the segment."""
    out = np.empty((len(d_base), 6))
    out[:, 0] = out[:, 3] = d_axis[:, 0]
    out[:, 1] = -d_axis[:, 1]
    out[:, 2] = d_axis[:, 1]
    out[:, 4:] = d_base
    return out


def flow_steps_ref(local, new, status, back, status_b, n_parts, out):
    """NumPy twin of :func:`flow_steps`."""
    good = status[:, 0] == 1
    err = back[:, 0] - local
    fb2 = err[:, 0] ** 2 + err[:, 1] ** 2
    good = good & (status_b[:, 0] == 1) & (fb2 < 4.0)
    if good.sum() < 4:
        return False
    flow = new[:, 0, :].astype(float) - local
    flow[~good] = median_rows_ref(flow[good])  # unreliable points move with the finger
    flow = flow.reshape(n_parts, -1, 2)
    # each part's axis moves with the mean flow of its two end points at
    # either end (the sum over two and a halving: what .mean(axis=1) does)
    d_base = (flow[:, 0] + flow[:, 1]) / 2
    d_axis = (flow[:, -2] + flow[:, -1]) / 2 - d_base
    out[:] = similarity_step_ref(d_base, d_axis)
    return True


@nb.njit(cache=True, boundscheck=False)
def keep_in_bounds(est, previous, width, height, margin, lengths):
    """Clamp part states ``est`` (n, 6) in place: a non-finite entry takes
    ``previous``'s, the translation stays within ``margin`` px of the image
    (width, height), and each part's matrix scale (its RMS entry over sqrt 2,
    per part length ``lengths`` (n,)) within [0.25, 4]. NaN stays NaN, as
    with NumPy's minimum and maximum. (No fast-math: the rounding of
    :func:`keep_in_bounds_ref`.)"""
    n = est.shape[0]
    for i in range(n):
        for a in range(6):
            if not math.isfinite(est[i, a]):
                est[i, a] = previous[i, a]
        for a in range(4, 6):
            hi = width + margin if a == 4 else height + margin
            v = est[i, a]
            v = v if (v != v or v > -margin) else -margin
            est[i, a] = v if (v != v or v < hi) else hi
        s = est[i, 0] * est[i, 0]
        for a in range(1, 4):
            s = s + est[i, a] * est[i, a]
        norm = math.sqrt(s / 2.0) / lengths[i]
        lo = norm if (norm != norm or norm > 0.25) else 0.25
        lo = lo if (lo != lo or lo < 4.0) else 4.0
        den = norm if (norm != norm or norm > 1e-9) else 1e-9
        f = lo / den
        for a in range(4):
            est[i, a] *= f


def keep_in_bounds_ref(est, previous, width, height, margin, lengths):
    """NumPy twin of :func:`keep_in_bounds`."""
    finite = np.isfinite(est)
    if not finite.all():
        est[:] = np.where(finite, est, previous)
    # (np.minimum/np.maximum: np.clip costs several times more on 3 rows)
    est[:, 4:6] = np.minimum(np.maximum(est[:, 4:6], -margin), [width + margin, height + margin])
    norm = np.sqrt(np.sum(est[:, :4] ** 2, axis=1) / 2.0) / lengths
    est[:, :4] *= (np.minimum(np.maximum(norm, 0.25), 4.0) / np.maximum(norm, 1e-9))[:, None]


@nb.njit(cache=True, boundscheck=False)
def ends_roi(states, previous, predict, margin, height, width):
    """``likelihood.roi_around`` of the parts' end points (``model.part_ends``)
    of states (n, 6), or with ``predict`` of the states moved on by their
    velocity, ``2 states - previous`` (as ``s + (s - p)``): (x0, y0, x1, y1)."""
    lo_x = lo_y = np.inf
    hi_x = hi_y = -np.inf
    for i in range(states.shape[0]):
        s = states[i]
        if predict:
            p = previous[i]
            a11, a21 = s[0] + (s[0] - p[0]), s[2] + (s[2] - p[2])
            tx, ty = s[4] + (s[4] - p[4]), s[5] + (s[5] - p[5])
        else:
            a11, a21, tx, ty = s[0], s[2], s[4], s[5]
        for x, y in ((tx, ty), (tx + a11, ty + a21)):
            lo_x, lo_y = min(lo_x, x), min(lo_y, y)
            hi_x, hi_y = max(hi_x, x), max(hi_y, y)
    x0 = max(int(np.floor(lo_x - margin)), 0)
    y0 = max(int(np.floor(lo_y - margin)), 0)
    x1 = min(int(np.ceil(hi_x + margin)), width)
    y1 = min(int(np.ceil(hi_y + margin)), height)
    if x1 - x0 < 8 or y1 - y0 < 8:
        # the finger left the image: keep a small valid ROI at the nearest border
        x0, y0 = min(max(x0, 0), width - 8), min(max(y0, 0), height - 8)
        x1, y1 = x0 + 8, y0 + 8
    return x0, y0, x1, y1


def ends_roi_ref(states, previous, predict, margin, height, width):
    """NumPy twin of :func:`ends_roi`."""
    from fingermouse.likelihood import roi_around
    from fingermouse.model import part_ends

    s = np.asarray(states, float)
    if predict:
        s = s + (s - np.asarray(previous, float))
    return roi_around(part_ends(s).reshape(-1, 2), margin, (height, width))

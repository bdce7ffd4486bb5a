"""Tapered capsules as signed distance fields, their shading and coverage,
premultiplied layers and their compositing, and finger-like chains and blobs
rendered from them."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fingermouse._render.skin import F32, Light, Skin, perp, smoothstep, unit

# ---------------------------------------------------------------------------
# Capsule fields
# ---------------------------------------------------------------------------


@dataclass
class Field:
    """Per-pixel geometry of a union of capsules on a grid.

    ``sdf`` is the signed distance (px, negative inside), and for the nearest
    capsule ``k`` (index), ``t`` (clipped parameter along it), ``nx, ny``
    (unit direction from its axis to the pixel), ``rho`` (distance to the axis
    over the local radius) and ``v`` (signed across-coordinate toward the
    capsule's "palm" side, in local radii).
    """

    sdf: np.ndarray
    k: np.ndarray
    t: np.ndarray
    nx: np.ndarray
    ny: np.ndarray
    rho: np.ndarray
    v: np.ndarray


def capsule_field(
    xs: np.ndarray, ys: np.ndarray, caps: np.ndarray, sides: np.ndarray, margin: float = 3.0
) -> Field:
    """Evaluate a union of tapered capsules on the grid ``xs`` x ``ys``.

    Parameters
    ----------
    xs, ys : (w,), (h,) float32
        Pixel centre coordinates of the grid columns and rows.
    caps : (n, 6) array
        Rows ``ax, ay, bx, by, ra, rb``.
    sides : (n, 2) array
        Unit normal per capsule that defines the positive side of ``v``.
    margin : float
        Pixels beyond each capsule's radius still evaluated (antialiasing and
        contact shadows need a little of the outside).
    """
    h, w = len(ys), len(xs)
    sdf = np.full((h, w), 1e4, F32)
    kk = np.zeros((h, w), np.int8)
    tt = np.zeros((h, w), F32)
    nx = np.zeros((h, w), F32)
    ny = np.zeros((h, w), F32)
    rho = np.full((h, w), 10.0, F32)
    vv = np.zeros((h, w), F32)
    x0, y0 = float(xs[0]), float(ys[0])
    for k, (ax, ay, bx, by, ra, rb) in enumerate(np.asarray(caps, dtype=float)):
        rmax = max(ra, rb) + margin
        c0 = max(0, int(np.floor(min(ax, bx) - rmax - x0)))
        c1 = min(w, int(np.ceil(max(ax, bx) + rmax - x0)) + 1)
        r0 = max(0, int(np.floor(min(ay, by) - rmax - y0)))
        r1 = min(h, int(np.ceil(max(ay, by) + rmax - y0)) + 1)
        if c0 >= c1 or r0 >= r1:
            continue
        X = xs[c0:c1][None, :] - F32(ax)
        Y = ys[r0:r1][:, None] - F32(ay)
        ex, ey = bx - ax, by - ay
        len2 = max(ex * ex + ey * ey, 1e-9)
        t = np.clip((X * F32(ex / len2) + Y * F32(ey / len2)), 0.0, 1.0)
        dx = X - t * F32(ex)
        dy = Y - t * F32(ey)
        dist = np.sqrt(dx * dx + dy * dy)
        r = F32(ra) + t * F32(rb - ra)
        s = dist - r
        view = (slice(r0, r1), slice(c0, c1))
        better = s < sdf[view]
        if not better.any():
            continue
        inv = 1.0 / np.maximum(dist, F32(1e-6))
        np.copyto(sdf[view], s, where=better)
        np.copyto(kk[view], np.int8(k), where=better)
        np.copyto(tt[view], t, where=better)
        np.copyto(nx[view], dx * inv, where=better)
        np.copyto(ny[view], dy * inv, where=better)
        np.copyto(rho[view], dist / r, where=better)
        sx, sy = sides[k]
        np.copyto(vv[view], (dx * F32(sx) + dy * F32(sy)) / r, where=better)
    return Field(sdf, kk, tt, nx, ny, rho, vv)


def shade(
    fld: Field,
    base: np.ndarray,
    light: Light,
    ks: np.ndarray | float,
    shininess: float,
    gammas: tuple[float, float, float] = (1.28, 1.12, 0.9),
) -> np.ndarray:
    """Shade a capsule field as rounded cylinders; returns BGR float32 (h, w, 3).

    ``base`` is (3,) or (h, w, 3). Shadows are warmer than lit parts (the red
    channel darkens least), which is what skin does.
    """
    rho = np.minimum(fld.rho, F32(1.0))
    nz = np.sqrt(np.maximum(F32(1.0) - rho * rho, F32(0.0)))
    gx = fld.nx * rho
    gy = fld.ny * rho
    lv = light.vec().astype(F32)
    ndl = gx * lv[0] + gy * lv[1] + nz * lv[2]
    diff = np.clip((ndl + F32(light.wrap)) / F32(1.0 + light.wrap), 0.0, 1.0)
    sh = F32(light.ambient) + F32(1.0 - light.ambient) * diff
    hv = lv + np.array([0, 0, 1], F32)
    hv = hv / np.linalg.norm(hv)
    ndh = np.clip(gx * hv[0] + gy * hv[1] + nz * hv[2], 0.0, 1.0)
    spec = (np.asarray(ks, dtype=F32) * 255.0) * ndh**shininess
    out = np.empty(fld.sdf.shape + (3,), F32)
    base = np.asarray(base, dtype=F32)
    logsh = np.log(np.maximum(sh, F32(1e-3)))
    for c in range(3):
        bc = base[..., c] if base.ndim == 3 else base[c]
        out[..., c] = bc * np.exp(F32(gammas[c]) * logsh) + spec
    return out


def coverage(sdf: np.ndarray) -> np.ndarray:
    """Antialiased coverage (alpha) from a signed distance in pixels."""
    return np.clip(F32(0.5) - sdf, 0.0, 1.0)


# ---------------------------------------------------------------------------
# Layers (premultiplied BGR + alpha over a rectangle)
# ---------------------------------------------------------------------------


@dataclass
class Layer:
    """Premultiplied BGR (h, w, 3) + alpha (h, w) float32 over ``[x0, x0+w) x [y0, y0+h)``."""

    x0: int
    y0: int
    col: np.ndarray
    alpha: np.ndarray

    @staticmethod
    def empty(x0: int, y0: int, w: int, h: int) -> Layer:
        return Layer(x0, y0, np.zeros((h, w, 3), F32), np.zeros((h, w), F32))

    @property
    def shape(self) -> tuple[int, int]:
        return self.alpha.shape

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        h, w = self.alpha.shape
        return (
            np.arange(self.x0, self.x0 + w, dtype=F32),
            np.arange(self.y0, self.y0 + h, dtype=F32),
        )

    def over_premult(self, col: np.ndarray, alpha: np.ndarray) -> None:
        """Composite premultiplied ``col`` with ``alpha`` over this layer."""
        inv = F32(1.0) - alpha
        np.multiply(self.col, _three(inv), out=self.col)
        self.col += col
        self.alpha *= inv
        self.alpha += alpha

    def over(
        self,
        col: np.ndarray,
        alpha: np.ndarray,
        sdf: np.ndarray | None = None,
        shadow: float | np.ndarray = 0.0,
        shadow_px: float = 4.0,
    ) -> None:
        """Composite straight-colour ``col`` with ``alpha`` over this layer.

        With ``sdf`` and ``shadow`` > 0 (a number or a per-pixel weight), what
        lies underneath is first darkened just outside the new shape's outline
        (a soft contact shadow).
        """
        inv = F32(1.0) - alpha
        if sdf is not None and np.any(np.asarray(shadow) > 0):
            occ = F32(1.0) - F32(shadow) * np.exp(-np.maximum(sdf, F32(0.0)) / F32(shadow_px))
            inv3 = _three(inv * occ)
        else:
            inv3 = _three(inv)
        np.multiply(self.col, inv3, out=self.col)
        self.col += col * _three(alpha)
        self.alpha *= inv
        self.alpha += alpha


def _three(a: np.ndarray) -> np.ndarray:
    """(h, w) -> (h, w, 3) copy (cv2.merge; faster than numpy broadcasting here)."""
    a = np.ascontiguousarray(a, dtype=F32)
    return cv2.merge([a, a, a])


def composite(frame: np.ndarray, layer: Layer) -> None:
    """Composite a premultiplied layer over a float32 BGR frame, in place (clipped)."""
    H, W = frame.shape[:2]
    h, w = layer.shape
    x0, y0 = max(layer.x0, 0), max(layer.y0, 0)
    x1, y1 = min(layer.x0 + w, W), min(layer.y0 + h, H)
    if x0 >= x1 or y0 >= y1:
        return
    ls = (slice(y0 - layer.y0, y1 - layer.y0), slice(x0 - layer.x0, x1 - layer.x0))
    fv = frame[y0:y1, x0:x1]
    np.multiply(fv, _three(F32(1.0) - layer.alpha[ls]), out=fv)
    fv += layer.col[ls]


# ---------------------------------------------------------------------------
# Finger-like chains
# ---------------------------------------------------------------------------


@dataclass
class Chain:
    """A finger-like chain of tapered capsules.

    ``points`` are the joints base to tip, the last one being the extreme of
    the rounded tip; ``radii`` the half-thickness at each of them (the last
    one is the tip cap radius). ``palm_sign`` picks the palm side:
    ``palm_sign * perp(direction)``.
    """

    points: np.ndarray
    radii: np.ndarray
    palm_sign: float = 1.0
    base_ext: float = 0.0
    nail: bool = False
    pulp: bool = False
    crease: float = 1.0
    wrinkles: float = 1.0
    tone: float = 1.0
    unit_len: float = 80.0

    def capsules(self) -> tuple[np.ndarray, np.ndarray, list[float]]:
        """Capsule rows, palm-side normals and the along-length offset of each capsule."""
        P = np.asarray(self.points, dtype=float)
        R = np.asarray(self.radii, dtype=float)
        n = len(P) - 1
        caps, sides, offs = [], [], []
        s_acc = 0.0
        for i in range(n):
            a, b = P[i].copy(), P[i + 1].copy()
            d = unit(b - a)
            ra, rb = R[i], R[i + 1]
            off = s_acc
            if i == 0 and self.base_ext > 0:
                a = a - d * self.base_ext
                off -= self.base_ext
            if i == n - 1:
                b = b - d * rb  # the cap's extreme lands on the tip point
            caps.append([a[0], a[1], b[0], b[1], ra, rb])
            sides.append(self.palm_sign * perp(d))
            offs.append(off)
            s_acc += float(np.hypot(*(P[i + 1] - P[i])))
        if self.pulp and n >= 1:
            a, b = np.array(caps[-1][:2]), np.array(caps[-1][2:4])
            nrm = sides[-1]
            ra, rb = R[n - 1], R[n]
            pa = a + 0.30 * (b - a) + nrm * 0.10 * ra
            pb = a + 0.88 * (b - a) + nrm * 0.14 * rb
            caps.append([pa[0], pa[1], pb[0], pb[1], 0.86 * ra, 0.90 * rb])
            sides.append(nrm)
            offs.append(offs[-1] + 0.3 * float(np.hypot(*(b - a))))
        return np.array(caps), np.array(sides), offs

    def bbox(self, pad: float = 4.0) -> tuple[float, float, float, float]:
        caps, _, _ = self.capsules()
        r = caps[:, 4:6].max() + pad
        xs = np.concatenate([caps[:, 0], caps[:, 2]])
        ys = np.concatenate([caps[:, 1], caps[:, 3]])
        return xs.min() - r, ys.min() - r, xs.max() + r, ys.max() + r


def _sub(
    xs: np.ndarray, ys: np.ndarray, x0: float, y0: float, x1: float, y1: float
) -> tuple[slice, slice] | None:
    """Row and column slices of the grid inside the box ``[x0, x1] x [y0, y1]``."""
    c0 = max(0, int(np.floor(x0 - xs[0])))
    c1 = min(len(xs), int(np.ceil(x1 - xs[0])) + 1)
    r0 = max(0, int(np.floor(y0 - ys[0])))
    r1 = min(len(ys), int(np.ceil(y1 - ys[0])) + 1)
    if c0 >= c1 or r0 >= r1:
        return None
    return slice(r0, r1), slice(c0, c1)


def _draw_nail(chain, caps, xs, ys, fld, skin, base, ks, darken, Lf) -> None:
    """The nail on the dorsal side of the chain's last segment, into the colour
    ``base``, specular strength ``ks`` and ``darken`` of :func:`render_chain`
    (in place)."""
    n = len(chain.points) - 1
    a = np.asarray(caps[n - 1][:2])
    bq = np.asarray(caps[n - 1][2:4])
    rt = float(chain.radii[n])
    ra = float(chain.radii[n - 1])
    pad = max(ra, rt) + 2
    sl = _sub(
        xs,
        ys,
        min(a[0], bq[0]) - pad,
        min(a[1], bq[1]) - pad,
        max(a[0], bq[0]) + pad,
        max(a[1], bq[1]) + pad,
    )
    if sl is not None:
        X = xs[sl[1]][None, :] - F32(a[0])
        Y = ys[sl[0]][:, None] - F32(a[1])
        ln = float(np.hypot(*(bq - a)))
        dd = unit(bq - a)
        nrm = chain.palm_sign * perp(dd)
        traw = (X * F32(dd[0]) + Y * F32(dd[1])) / F32(ln)
        tcl = np.clip(traw, 0.0, 1.0)
        rloc = F32(ra) + tcl * F32(rt - ra)
        vd = -(X * F32(nrm[0]) + Y * F32(nrm[1])) / rloc
        t_start = 0.3
        t_end = 1.0 + 0.55 * rt / ln
        q = np.clip((traw - t_start) / (t_end - t_start), 0.0, 1.0)
        bump = np.maximum(np.sin(F32(np.pi) * q), F32(0.0)) ** F32(0.7)
        vb = F32(0.5) + F32(0.16) * (F32(1.0) - bump)
        m_len = smoothstep(t_start, t_start + 0.07, traw) * (
            F32(1.0) - smoothstep(t_end - 0.04, t_end, traw)
        )
        m_band = smoothstep(0.0, 0.07, vd - vb)
        nail = (m_len * m_band * (fld.sdf[sl] < 1.0)).astype(F32)
        tip_edge = smoothstep(t_end - 0.16, t_end - 0.08, traw)[..., None]
        ncol = skin.nail[None, None, :] * (F32(1.0) - F32(0.35) * tip_edge)
        ncol = ncol + F32(0.35) * tip_edge * np.array([236, 240, 246], F32)
        bs = base[sl]
        bs *= (F32(1.0) - nail)[..., None]
        bs += ncol * nail[..., None]
        ks[sl] += F32(0.28) * nail
        # cuticle and the fold along the nail's inner edge
        cut = np.exp(-(((traw - F32(t_start + 0.04)) * F32(ln) / F32(max(0.8, 0.01 * Lf))) ** 2))
        fold = np.exp(-(((vd - vb) * rloc / F32(max(0.7, 0.009 * Lf))) ** 2)) * m_len
        darken[sl] += F32(0.22) * cut * m_band * (traw < t_end) + F32(0.16) * fold


def render_chain(
    layer: Layer,
    chain: Chain,
    skin: Skin,
    light: Light,
    shadow: float = 0.3,
) -> None:
    """Draw ``chain`` over ``layer`` (in place).

    Adds body-attached skin variation, redder joints and tip, palmar creases
    and dorsal wrinkles at the inner joints (creases deepen and wrinkles fade
    with flexion) and, if asked, a nail on the dorsal side of the last
    segment.
    """
    bx0, by0, bx1, by1 = chain.bbox()
    h, w = layer.shape
    c0 = max(0, int(np.floor(bx0)) - layer.x0)
    r0 = max(0, int(np.floor(by0)) - layer.y0)
    c1 = min(w, int(np.ceil(bx1)) - layer.x0 + 1)
    r1 = min(h, int(np.ceil(by1)) - layer.y0 + 1)
    if c0 >= c1 or r0 >= r1:
        return
    xs = np.arange(layer.x0 + c0, layer.x0 + c1, dtype=F32)
    ys = np.arange(layer.y0 + r0, layer.y0 + r1, dtype=F32)
    caps, sides, offs = chain.capsules()
    fld = capsule_field(xs, ys, caps, sides, margin=max(4.0, 0.12 * chain.unit_len))
    L = F32(chain.unit_len)
    Lf = float(L)
    P = np.asarray(chain.points, dtype=float)
    n = len(P) - 1

    # along-length coordinate (px) for body-attached skin variation
    lens = np.array([np.hypot(*(c[2:4] - c[0:2])) for c in caps], dtype=F32)
    offs_a = np.array(offs, dtype=F32)
    kk = fld.k.astype(np.intp)
    s_along = offs_a[kk] + fld.t * lens[kk]
    if chain.pulp:
        s_along = np.where(kk == len(caps) - 1, offs_a[-1] + fld.t * lens[-1] * 0.58, s_along)

    var = np.zeros_like(fld.t)
    su = s_along / L
    for fa, fc, ph, amp in skin.mottle:
        var += F32(amp) * np.sin(F32(2 * np.pi * fa) * su + F32(2 * np.pi * fc) * fld.v + F32(ph))
    # redder tip and joints
    seg_len = np.hypot(*np.diff(P, axis=0).T)
    total = float(seg_len.sum())
    red = F32(0.10) * smoothstep(total - 0.45 * Lf, total, s_along)
    for js in np.cumsum(seg_len)[:-1]:
        red += F32(0.05) * np.exp(-(((s_along - F32(js)) / (F32(0.12) * L)) ** 2))
    base = np.empty(fld.sdf.shape + (3,), F32)
    shift = (F32(-0.9), F32(-0.55), F32(0.25))
    var += F32(1.0)
    var *= F32(chain.tone)
    for c in range(3):
        base[..., c] = (skin.base[c] * var) * (F32(1.0) + shift[c] * red)
    ks = np.full(fld.sdf.shape, F32(skin.ks), F32)
    darken = np.zeros_like(fld.t)

    # creases and wrinkles at the inner joints
    for j in range(1, n):
        rj = float(chain.radii[j])
        half = rj + 0.25 * Lf
        sl = _sub(xs, ys, P[j, 0] - half, P[j, 1] - half, P[j, 0] + half, P[j, 1] + half)
        if sl is None:
            continue
        X = xs[sl[1]][None, :] - F32(P[j, 0])
        Y = ys[sl[0]][:, None] - F32(P[j, 1])
        d_in = unit(P[j] - P[j - 1])
        d_out = unit(P[j + 1] - P[j])
        b = unit(d_in + d_out)
        nb = chain.palm_sign * perp(b)
        bend = abs(
            float(
                np.degrees(np.arctan2(d_in[0] * d_out[1] - d_in[1] * d_out[0], np.dot(d_in, d_out)))
            )
        )
        u = X * F32(b[0]) + Y * F32(b[1])
        vp = (X * F32(nb[0]) + Y * F32(nb[1])) / F32(rj)
        sig = F32(max(1.0, 0.02 * Lf))
        palm = smoothstep(0.25, 0.7, vp) * (vp < 1.05)
        depth = chain.crease * (0.14 + 0.3 * min(bend, 60.0) / 60.0) * (1.0 if j == 1 else 0.8)
        off = 0.035 * Lf
        lines = np.exp(-(((u - F32(off)) / sig) ** 2)) + np.exp(-(((u + F32(off)) / sig) ** 2))
        if j == 1:
            lines += F32(0.6) * np.exp(-(((u - F32(3 * off)) / sig) ** 2))
        dk = F32(depth) * palm * lines
        # dorsal knuckle wrinkles, fading as the skin is stretched by flexion
        wr = chain.wrinkles * (0.10 if j == 1 else 0.06) * max(0.0, 1.0 - bend / 75.0)
        if wr > 0:
            dors = smoothstep(0.35, 0.8, -vp) * (vp > -1.05)
            period = F32(0.03 * Lf)
            uc = u - F32(0.12) * L * (vp + F32(0.6)) ** 2
            pat = np.maximum(np.sin(F32(2 * np.pi) * uc / period), F32(0.0)) ** 2
            win = np.exp(-((u / (F32(0.10) * L)) ** 2))
            dk += F32(wr) * dors * pat * win
        darken[sl] += dk

    if chain.nail:
        _draw_nail(chain, caps, xs, ys, fld, skin, base, ks, darken, Lf)

    col = shade(fld, base, light, ks, skin.shininess)
    col *= (F32(1.0) - np.clip(darken, 0.0, 0.8))[..., None]
    alpha = coverage(fld.sdf)
    shadow_w: float | np.ndarray = shadow
    if chain.base_ext > 0:
        # the part behind the first joint fades into whatever it grows out of
        ext = F32(chain.base_ext)
        alpha = alpha * smoothstep(-ext, F32(0.1) * ext, s_along)
        if shadow > 0:
            shadow_w = F32(shadow) * smoothstep(0.0, 0.5 * Lf, s_along)
    sub = Layer(layer.x0 + c0, layer.y0 + r0, layer.col[r0:r1, c0:c1], layer.alpha[r0:r1, c0:c1])
    sub.over(col, alpha, fld.sdf, shadow=shadow_w, shadow_px=max(2.0, 0.05 * Lf))


def render_blob(
    layer: Layer,
    caps: np.ndarray,
    skin: Skin,
    light: Light,
    tone: float = 1.0,
    shadow: float = 0.25,
    unit_len: float = 80.0,
) -> None:
    """Draw a smooth skin body (union of capsules, no joints) over ``layer``."""
    caps = np.asarray(caps, dtype=float)
    r = caps[:, 4:6].max() + 4
    h, w = layer.shape
    c0 = max(0, int(np.floor(min(caps[:, 0].min(), caps[:, 2].min()) - r)) - layer.x0)
    c1 = min(w, int(np.ceil(max(caps[:, 0].max(), caps[:, 2].max()) + r)) - layer.x0 + 1)
    r0 = max(0, int(np.floor(min(caps[:, 1].min(), caps[:, 3].min()) - r)) - layer.y0)
    r1 = min(h, int(np.ceil(max(caps[:, 1].max(), caps[:, 3].max()) + r)) - layer.y0 + 1)
    if c0 >= c1 or r0 >= r1:
        return
    xs = np.arange(layer.x0 + c0, layer.x0 + c1, dtype=F32)
    ys = np.arange(layer.y0 + r0, layer.y0 + r1, dtype=F32)
    sides = np.array([perp(unit(c[2:4] - c[0:2])) for c in caps])
    sig = max(1.5, 0.12 * unit_len)
    fld = capsule_field(xs, ys, caps, sides, margin=max(4.0, 3 * sig))
    if len(caps) > 1:
        # smooth the seams between capsules: blur the 2-D normal and the sdf
        rho = np.minimum(fld.rho, F32(1.0))
        gx = cv2.GaussianBlur(fld.nx * rho, (0, 0), sig)
        gy = cv2.GaussianBlur(fld.ny * rho, (0, 0), sig)
        mag = np.sqrt(gx * gx + gy * gy)
        inv = F32(1.0) / np.maximum(mag, F32(1e-6))
        fld.nx, fld.ny = gx * inv, gy * inv
        fld.rho = np.where(fld.rho >= 1.0, fld.rho, np.minimum(mag * F32(1.15), F32(0.999)))
        fld.sdf = cv2.GaussianBlur(fld.sdf, (0, 0), 0.5 * sig)
    L = F32(unit_len)
    var = np.zeros_like(fld.t)
    X = xs[None, :] / L
    Y = ys[:, None] / L
    for fa, fc, ph, amp in skin.mottle:
        var += F32(0.8 * amp) * np.sin(F32(fa) * X + F32(fc * 3.0) * Y + F32(ph))
    base = skin.base[None, None, :] * F32(tone) * (F32(1.0) + var)[..., None]
    col = shade(fld, base, light, skin.ks * 0.8, skin.shininess * 0.7)
    alpha = coverage(fld.sdf)
    sub = Layer(layer.x0 + c0, layer.y0 + r0, layer.col[r0:r1, c0:c1], layer.alpha[r0:r1, c0:c1])
    sub.over(col, alpha, fld.sdf, shadow=shadow, shadow_px=max(2.0, 0.06 * unit_len))

"""Rendering helpers for :mod:`fingermouse.synth` (private module).

Everything here is vectorised numpy / OpenCV; nothing loops over pixels in
Python. Shapes are built from tapered capsules (a segment with a radius at
each end) evaluated as a signed distance field on a pixel grid, shaded as
rounded cylinders with a Lambert + Blinn model and composited back to front
as premultiplied BGR + alpha layers.

Coordinates are ``(x, y)`` pixels, x right, y down, pixel centres at integer
coordinates.
"""

from __future__ import annotations

import string
from dataclasses import dataclass
from statistics import NormalDist

import cv2
import numpy as np

F32 = np.float32

#: Skin tones, RGB (as one would read them off a photo), light to dark. They
#: are the colour of lit skin facing the light; shading darkens them.
SKIN_TONES_RGB: dict[str, tuple[int, int, int]] = {
    "porcelain": (241, 200, 178),
    "light": (228, 178, 150),
    "medium": (204, 146, 114),
    "olive": (192, 148, 108),
    "tan": (176, 120, 84),
    "brown": (138, 90, 62),
    "dark": (98, 64, 46),
}


def skin_bgr(name: str) -> np.ndarray:
    """BGR float32 colour of a named skin tone from :data:`SKIN_TONES_RGB`."""
    r, g, b = SKIN_TONES_RGB[name]
    return np.array([b, g, r], dtype=F32)


def is_skin_like(bgr: np.ndarray) -> bool:
    """Whether a BGR colour falls in the common YCrCb skin box.

    The box (Cr 133..173, Cb 77..127) is the usual one of skin detectors; it is
    used to keep background and clutter colours *out* of skin range (except
    where a scene wants skin-coloured distractors).
    """
    px = np.clip(np.asarray(bgr, dtype=float), 0, 255).astype(np.uint8).reshape(1, 1, 3)
    _, cr, cb = cv2.cvtColor(px, cv2.COLOR_BGR2YCrCb)[0, 0]
    return bool(128 <= cr <= 178 and 72 <= cb <= 132)


def skin_mask(frame: np.ndarray) -> np.ndarray:
    """Boolean mask of skin-coloured pixels (YCrCb box) of a BGR uint8 image."""
    ycc = cv2.cvtColor(frame, cv2.COLOR_BGR2YCrCb)
    cr = ycc[..., 1]
    cb = ycc[..., 2]
    return (cr >= 133) & (cr <= 173) & (cb >= 77) & (cb <= 127)


def smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    """Cubic Hermite step from 0 at ``e0`` to 1 at ``e1``."""
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def perp(d: np.ndarray) -> np.ndarray:
    """``d`` turned 90 degrees clockwise on screen (y down): ``(-dy, dx)``."""
    return np.array([-d[1], d[0]], dtype=float)


def unit(v: np.ndarray) -> np.ndarray:
    """``v`` scaled to unit length (``v`` itself when it is ~0)."""
    n = float(np.hypot(v[0], v[1]))
    return np.asarray(v, dtype=float) / n if n > 1e-12 else np.asarray(v, dtype=float)


# ---------------------------------------------------------------------------
# Light, material, skin appearance
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Light:
    """Directional light in screen space: ``(lx, ly, lz)``, z toward the camera."""

    direction: tuple[float, float, float]
    ambient: float = 0.36
    wrap: float = 0.35

    def vec(self) -> np.ndarray:
        v = np.asarray(self.direction, dtype=float)
        return v / np.linalg.norm(v)

    def to_local(self, d0: np.ndarray, n0: np.ndarray) -> Light:
        """The same light expressed in a frame with axes ``d0`` (x) and ``n0`` (y)."""
        v = self.vec()
        loc = (float(v[0] * d0[0] + v[1] * d0[1]), float(v[0] * n0[0] + v[1] * n0[1]), float(v[2]))
        return Light(loc, self.ambient, self.wrap)


@dataclass
class Skin:
    """Skin appearance of one hand.

    ``base`` is the BGR colour of lit skin, ``mottle`` low-amplitude
    sinusoidal colour variation attached to the body (rows of
    ``(f_along, f_across, phase, amplitude)``, frequencies per proximal
    length), ``nail`` the nail-plate colour.
    """

    base: np.ndarray
    mottle: np.ndarray
    nail: np.ndarray
    ks: float = 0.10
    shininess: float = 18.0

    @staticmethod
    def make(rng: np.random.Generator, base_bgr: np.ndarray) -> Skin:
        jitter = 1.0 + rng.uniform(-0.04, 0.04, size=3)
        base = np.clip(base_bgr * jitter, 0, 255).astype(F32)
        m = np.stack(
            [
                rng.uniform(1.0, 4.0, 3) * rng.choice([-1.0, 1.0], 3),
                rng.uniform(0.05, 0.35, 3),
                rng.uniform(0, 2 * np.pi, 3),
                rng.uniform(0.008, 0.02, 3),
            ],
            axis=1,
        ).astype(F32)
        nail = (0.5 * base + 0.5 * np.array([212, 205, 238], dtype=F32)).astype(F32)
        return Skin(base=base, mottle=m, nail=nail, ks=float(rng.uniform(0.07, 0.14)))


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
            cut = np.exp(
                -(((traw - F32(t_start + 0.04)) * F32(ln) / F32(max(0.8, 0.01 * Lf))) ** 2)
            )
            fold = np.exp(-(((vd - vb) * rloc / F32(max(0.7, 0.009 * Lf))) ** 2)) * m_len
            darken[sl] += F32(0.22) * cut * m_band * (traw < t_end) + F32(0.16) * fold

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


# ---------------------------------------------------------------------------
# The hand behind the index finger, as a sprite in the hand's own frame
# ---------------------------------------------------------------------------

#: Local hand frame, in proximal lengths: x along the pointing direction, y
#: toward the palm (the side the finger flexes to); the index MCP is (0, 0).
SPRITE_BOX = (-11.5, -0.6, 1.0, 1.8)  # xmin, ymin, xmax, ymax


def _chain_from_angles(
    start: tuple[float, float], angles_deg: list[float], lengths: list[float]
) -> np.ndarray:
    pts = [np.asarray(start, dtype=float)]
    for a, ln in zip(angles_deg, lengths, strict=True):
        r = np.radians(a)
        pts.append(pts[-1] + ln * np.array([np.cos(r), np.sin(r)]))
    return np.array(pts)


@dataclass
class Sprite:
    """Premultiplied BGR + alpha image of the hand in its local frame.

    ``scale`` pixels per proximal length; local point ``(x, y)`` (proximal
    lengths) is at sprite pixel ``((x - xmin) * scale, (y - ymin) * scale)``.
    """

    col: np.ndarray
    alpha: np.ndarray
    scale: float
    box: tuple[float, float, float, float] = SPRITE_BOX


def hand_outline_local() -> np.ndarray:
    """A rough polygon (proximal lengths, local frame) around palm, fist and thumb."""
    return np.array(
        [
            [-11.5, -0.3],
            [-0.1, -0.3],
            [0.45, 0.2],
            [0.55, 1.3],
            [0.2, 1.55],
            [-0.9, 1.55],
            [-2.2, 1.05],
            [-11.5, 1.25],
        ]
    )


def build_hand_sprite(
    skin: Skin, light_local: Light, scale: float, rng: np.random.Generator
) -> Sprite:
    """Render palm, wrist, curled middle/ring/little fingers and thumb once.

    The index finger is not part of the sprite (it is drawn per frame).
    """
    xmin, ymin, xmax, ymax = SPRITE_BOX
    w = int(np.ceil((xmax - xmin) * scale))
    h = int(np.ceil((ymax - ymin) * scale))
    layer = Layer.empty(0, 0, w, h)

    def px(p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, dtype=float)
        return np.stack([(p[..., 0] - xmin) * scale, (p[..., 1] - ymin) * scale], axis=-1)

    def caps(rows: list[tuple[float, float, float, float, float, float]]) -> np.ndarray:
        out = []
        for ax, ay, bx, by, ra, rb in rows:
            a = px(np.array([ax, ay]))
            b = px(np.array([bx, by]))
            out.append([a[0], a[1], b[0], b[1], ra * scale, rb * scale])
        return np.array(out)

    jit = rng.uniform(-0.03, 0.03, size=8)
    # forearm, wrist, back of the hand and the index metacarpal / knuckle
    palm = caps(
        [
            (-11.5, 0.5, -2.1, 0.38 + jit[0], 0.72, 0.57),
            (-2.1, 0.38 + jit[0], -0.75, 0.42, 0.57, 0.53 + jit[1]),
            (-1.9, 0.03, -0.08, 0.0, 0.22, 0.235),
            (-1.55, 0.78, -0.8, 0.86 + jit[2], 0.36, 0.33),
            (-1.2, 0.84, -0.5, 0.92 + jit[2], 0.31, 0.26),
        ]
    )
    render_blob(layer, palm, skin, light_local, tone=0.97, shadow=0.0, unit_len=scale)

    def finger(start, angles, lengths, radii, tone, nail=False, crease=0.45):
        pts = px(_chain_from_angles(start, angles, lengths))
        ch = Chain(
            points=pts,
            radii=np.asarray(radii) * scale,
            palm_sign=1.0,
            nail=nail,
            crease=crease,
            wrinkles=0.6,
            tone=tone,
            unit_len=scale,
        )
        render_chain(layer, ch, skin, light_local, shadow=0.35)

    a = jit[3:6] * 60
    finger((-0.48, 0.46), [68 + a[0], 160, 228], [0.74, 0.48, 0.38], [0.17, 0.16, 0.15, 0.13], 0.8)
    finger((-0.3, 0.36), [71 + a[1], 166, 233], [0.86, 0.54, 0.41], [0.19, 0.18, 0.16, 0.14], 0.87)
    finger((-0.1, 0.25), [74 + a[2], 171, 238], [0.97, 0.60, 0.45], [0.205, 0.19, 0.17, 0.15], 0.94)
    # thumb along the side of the fist, nail on its upper (dorsal) side
    tpts = px(np.array([[-0.55, 0.92 + jit[2]], [-0.05, 0.87 + jit[6]], [0.37, 0.77 + jit[7]]]))
    thumb = Chain(
        points=tpts,
        radii=np.array([0.25, 0.22, 0.185]) * scale,
        palm_sign=1.0,  # creases below, nail on the upper (dorsal) side
        base_ext=0.45 * scale,
        nail=True,
        pulp=True,
        crease=0.5,
        wrinkles=0.5,
        tone=1.0,
        unit_len=scale,
    )
    render_chain(layer, thumb, skin, light_local, shadow=0.35)
    return Sprite(layer.col, layer.alpha, float(scale))


def warp_sprite(
    sprite: Sprite,
    rect: tuple[int, int, int, int],
    origin: np.ndarray,
    d: np.ndarray,
    n: np.ndarray,
    px_per_unit: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The hand sprite placed at ``origin`` (index MCP), over the screen rectangle ``rect``.

    ``rect`` is ``(x0, y0, w, h)``; ``d`` and ``n`` are the screen directions
    of the local x (pointing) and y (palm) axes; ``px_per_unit`` the proximal
    length on screen. Returns premultiplied BGR (h, w, 3) and alpha (h, w), float32.
    """
    x0, y0, w, h = rect
    xmin, ymin, _, _ = sprite.box
    k = px_per_unit / sprite.scale
    A = np.array([[d[0], n[0]], [d[1], n[1]]]) * k
    # sprite pixel (u, v) -> local (u / s + xmin, v / s + ymin) -> screen
    off = np.asarray(origin, dtype=float) + A @ (np.array([xmin, ymin]) * sprite.scale)
    M = np.hstack([A, (off - np.array([x0, y0]))[:, None]])
    kw = {"flags": cv2.INTER_LINEAR, "borderMode": cv2.BORDER_CONSTANT, "borderValue": 0}
    return (
        cv2.warpAffine(sprite.col, M, (w, h), **kw),
        cv2.warpAffine(sprite.alpha, M, (w, h), **kw),
    )


def draw_sprite(
    sprite: Sprite, layer: Layer, origin: np.ndarray, d: np.ndarray, n: np.ndarray, px: float
) -> None:
    """Composite the hand sprite over ``layer`` (see :func:`warp_sprite`)."""
    h, w = layer.shape
    col, alpha = warp_sprite(sprite, (layer.x0, layer.y0, w, h), origin, d, n, px)
    layer.over_premult(col, alpha)


def sprite_screen_bbox(
    origin: np.ndarray, d: np.ndarray, n: np.ndarray, px_per_unit: float
) -> tuple[float, float, float, float]:
    """Screen bounding box of the sprite rectangle."""
    xmin, ymin, xmax, ymax = SPRITE_BOX
    corners = np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]])
    pts = origin[None, :] + px_per_unit * (
        corners[:, :1] * d[None, :] + corners[:, 1:] * n[None, :]
    )
    return pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()


# ---------------------------------------------------------------------------
# Backgrounds
# ---------------------------------------------------------------------------


def _non_skin_colour(rng: np.random.Generator, lo: float = 40, hi: float = 215) -> np.ndarray:
    for _ in range(200):
        c = rng.uniform(lo, hi, size=3)
        if not is_skin_like(c):
            return c.astype(F32)
    return np.array([120, 120, 120], F32)


def fractal_noise(
    rng: np.random.Generator, h: int, w: int, cells: tuple[int, ...], persistence: float = 0.55
) -> np.ndarray:
    """Sum of bicubically upsampled random grids, normalised to [0, 1]."""
    out = np.zeros((h, w), F32)
    amp = 1.0
    short = min(h, w)
    for c in cells:
        gh = max(2, int(round(c * h / short))) + 2
        gw = max(2, int(round(c * w / short))) + 2
        g = rng.random((gh, gw), dtype=F32)
        out += F32(amp) * cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC)
        amp *= persistence
    out -= out.min()
    out /= max(float(out.max()), 1e-6)
    return out


def _gradient(h: int, w: int, rng: np.random.Generator, amount: float) -> np.ndarray:
    ang = rng.uniform(0, 2 * np.pi)
    ys, xs = np.mgrid[0:h, 0:w].astype(F32)
    g = ((xs - w / 2) * np.cos(ang) + (ys - h / 2) * np.sin(ang)) / F32(0.5 * np.hypot(w, h))
    vig = F32(1.0) - F32(0.08) * (((xs - w / 2) / w) ** 2 + ((ys - h / 2) / h) ** 2) * 4
    return (F32(1.0) + F32(amount) * g) * vig


def background_plain(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Uniform non-skin colour with a slight gradient and vignette."""
    c = _non_skin_colour(rng, 70, 200)
    g = _gradient(h, w, rng, rng.uniform(0.06, 0.12))
    img = g[..., None] * c[None, None, :]
    img += F32(3.0) * (fractal_noise(rng, h, w, (3, 6)) - F32(0.5))[..., None]
    return img.astype(F32)


def background_noise(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Filtered (fractal) noise between two non-skin colours, e.g. a stone wall."""
    n = fractal_noise(rng, h, w, (3, 7, 15, 31, 63, 127), persistence=0.62)
    c0 = _non_skin_colour(rng, 40, 140)
    c1 = _non_skin_colour(rng, 110, 220)
    img = c0[None, None, :] + (c1 - c0)[None, None, :] * n[..., None]
    return (img * _gradient(h, w, rng, 0.08)[..., None]).astype(F32)


def background_wood(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Dark wood panelling: rings warped by noise, grain, plank seams."""
    ang = rng.uniform(-0.25, 0.25) + (np.pi / 2 if rng.random() < 0.5 else 0.0)
    ys, xs = np.mgrid[0:h, 0:w].astype(F32)
    u = xs * F32(np.cos(ang)) + ys * F32(np.sin(ang))
    v = -xs * F32(np.sin(ang)) + ys * F32(np.cos(ang))
    warp = fractal_noise(rng, h, w, (1, 3, 7))
    period = rng.uniform(9, 18)
    rings = np.sin(F32(2 * np.pi) * (u / F32(period) + F32(3.0) * warp + v / F32(400.0))) * F32(
        0.5
    ) + F32(0.5)
    rings = rings**3
    grain = cv2.resize(rng.random((h // 2 + 2, max(4, w // 40)), dtype=F32), (w, h))
    grain = cv2.warpAffine(
        grain,
        cv2.getRotationMatrix2D((w / 2, h / 2), float(np.degrees(ang)) - 90, 1.4),
        (w, h),
        borderMode=cv2.BORDER_REFLECT,
    )
    plank_w = rng.uniform(90, 170)
    plank = np.floor(u / F32(plank_w))
    plank_shade = (np.sin(plank * F32(12.9898)) * F32(43758.5453)) % 1.0
    seam = np.exp(-((((u % F32(plank_w)) - F32(1.0)) / F32(1.2)) ** 2))
    val = F32(0.55) + F32(0.22) * rings + F32(0.25) * (grain - F32(0.5)) + F32(0.12) * plank_shade
    dark = np.array(rng.choice([[28, 36, 48], [34, 40, 44], [30, 44, 60]]), F32)
    light = dark * F32(rng.uniform(2.0, 2.6))
    # keep the wood out of the skin colour range (weathered, greyish wood)
    for _ in range(20):
        if not any(is_skin_like(dark + (light - dark) * f) for f in (0.0, 0.3, 0.6, 1.0)):
            break
        dark = F32(0.75) * dark + F32(0.25) * dark.mean()
        light = F32(0.75) * light + F32(0.25) * light.mean()
    img = dark[None, None, :] + (light - dark)[None, None, :] * np.clip(val, 0, 1)[..., None]
    img *= (F32(1.0) - F32(0.55) * seam)[..., None]
    return img.astype(F32)


def background_fabric(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Woven fabric: alternating warp/weft threads with per-thread variation."""
    p = rng.uniform(5.0, 8.0)
    ang = rng.uniform(-0.15, 0.15)
    ys, xs = np.mgrid[0:h, 0:w].astype(F32)
    u = (xs * F32(np.cos(ang)) + ys * F32(np.sin(ang))) / F32(p)
    v = (-xs * F32(np.sin(ang)) + ys * F32(np.cos(ang))) / F32(p)
    iu = np.floor(u).astype(np.int32)
    iv = np.floor(v).astype(np.int32)
    nthreads = int(np.hypot(w, h) / p) + 8
    warp_b = rng.normal(0, 0.08, 2 * nthreads + 1).astype(F32)
    weft_b = rng.normal(0, 0.08, 2 * nthreads + 1).astype(F32)
    top = ((iu + iv) & 1) == 0
    fu = u - iu
    fv = v - iv
    prof_u = np.sin(F32(np.pi) * fu) ** F32(0.6)
    prof_v = np.sin(F32(np.pi) * fv) ** F32(0.6)
    val = np.where(
        top,
        F32(0.75) + F32(0.25) * prof_u + warp_b[np.clip(iu + nthreads, 0, 2 * nthreads)],
        F32(0.62) + F32(0.25) * prof_v + weft_b[np.clip(iv + nthreads, 0, 2 * nthreads)],
    )
    val = val * (F32(0.85) + F32(0.3) * fractal_noise(rng, h, w, (4, 9, 20)))
    c = np.array(
        rng.choice([[120, 80, 40], [100, 100, 100], [70, 110, 60], [130, 90, 110], [90, 60, 40]]),
        F32,
    ) * F32(rng.uniform(0.85, 1.3))
    img = c[None, None, :] * val[..., None]
    img = cv2.GaussianBlur(img.astype(F32), (0, 0), 0.6)
    return (img * _gradient(h, w, rng, 0.1)[..., None]).astype(F32)


def background_cluttered(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Random rectangles, discs, lines, stripes, checkerboards and text-like blobs.

    Several long high-contrast edges run across the middle of the image, where
    the finger moves. Colours are kept out of the skin range.
    """
    img = np.clip(background_noise(rng, h, w), 0, 255).astype(np.uint8)
    sc = min(h, w) / 480.0
    n_items = int(rng.integers(28, 40))
    fonts = [
        cv2.FONT_HERSHEY_SIMPLEX,
        cv2.FONT_HERSHEY_DUPLEX,
        cv2.FONT_HERSHEY_COMPLEX,
        cv2.FONT_HERSHEY_PLAIN,
    ]
    letters = string.ascii_letters + string.digits
    for _ in range(n_items):
        col = tuple(float(x) for x in _non_skin_colour(rng, 0, 255))
        kind = rng.choice(
            ["rect", "rot", "disc", "line", "poly", "text", "text", "stripes", "check"]
        )
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        size = rng.uniform(20, 130) * sc
        if kind == "rect":
            p0 = (int(cx), int(cy))
            p1 = (int(cx + size * rng.uniform(0.5, 2)), int(cy + size * rng.uniform(0.3, 1.5)))
            cv2.rectangle(img, p0, p1, col, -1 if rng.random() < 0.7 else int(rng.integers(2, 6)))
        elif kind == "rot":
            box = cv2.boxPoints(((cx, cy), (size * 1.5, size * 0.6), rng.uniform(0, 180)))
            cv2.fillPoly(img, [box.astype(np.int32)], col, lineType=cv2.LINE_AA)
        elif kind == "disc":
            cv2.ellipse(
                img,
                (int(cx), int(cy)),
                (int(size / 2), int(size * rng.uniform(0.2, 0.5))),
                rng.uniform(0, 180),
                0,
                360,
                col,
                -1 if rng.random() < 0.6 else int(rng.integers(2, 5)),
                cv2.LINE_AA,
            )
        elif kind == "line":
            a = rng.uniform(0, np.pi)
            dx, dy = np.cos(a) * size * 2, np.sin(a) * size * 2
            cv2.line(
                img,
                (int(cx - dx), int(cy - dy)),
                (int(cx + dx), int(cy + dy)),
                col,
                int(rng.integers(1, 6)),
                cv2.LINE_AA,
            )
        elif kind == "poly":
            k = int(rng.integers(3, 7))
            pts = np.stack(
                [cx + rng.uniform(-size, size, k), cy + rng.uniform(-size, size, k)], axis=1
            )
            cv2.polylines(
                img, [pts.astype(np.int32)], bool(rng.random() < 0.5), col, 2, cv2.LINE_AA
            )
        elif kind == "text":
            txt = "".join(rng.choice(list(letters), int(rng.integers(3, 10))))
            font = fonts[int(rng.integers(len(fonts)))]
            cv2.putText(
                img,
                txt,
                (int(cx - size), int(cy)),
                font,
                float(rng.uniform(0.5, 1.6) * sc),
                col,
                int(rng.integers(1, 4)),
                cv2.LINE_AA,
            )
        elif kind == "stripes":
            x0, y0 = int(cx), int(cy)
            step = int(rng.integers(4, 12))
            col2 = tuple(float(x) for x in _non_skin_colour(rng, 0, 255))
            for i in range(0, int(size), step):
                cv2.line(img, (x0 + i, y0), (x0 + i, y0 + int(size)), col2, max(1, step // 2))
        else:  # checkerboard patch
            cell = int(rng.integers(6, 16))
            n_c = max(2, int(size / cell))
            col2 = tuple(float(x) for x in _non_skin_colour(rng, 0, 255))
            for i in range(n_c):
                for j in range(n_c):
                    if (i + j) % 2 == 0:
                        p0 = (int(cx) + i * cell, int(cy) + j * cell)
                        cv2.rectangle(img, p0, (p0[0] + cell, p0[1] + cell), col2, -1)
    # long high-contrast edges across the middle of the frame
    for _ in range(int(rng.integers(3, 6))):
        a = rng.uniform(0, np.pi)
        cx, cy = rng.uniform(0.3 * w, 0.7 * w), rng.uniform(0.3 * h, 0.7 * h)
        L = 2 * max(w, h)
        p0 = (int(cx - L * np.cos(a)), int(cy - L * np.sin(a)))
        p1 = (int(cx + L * np.cos(a)), int(cy + L * np.sin(a)))
        c = (15.0, 15.0, 15.0) if rng.random() < 0.5 else (240.0, 240.0, 240.0)
        cv2.line(img, p0, p1, c, int(rng.integers(2, 8)), cv2.LINE_AA)
    if rng.random() < 0.8:  # a big dark half-plane (table edge, door frame...)
        a = rng.uniform(0, 2 * np.pi)
        cx, cy = rng.uniform(0.35 * w, 0.65 * w), rng.uniform(0.35 * h, 0.65 * h)
        L = 2 * max(w, h)
        dx, dy = np.cos(a), np.sin(a)
        poly = np.array(
            [
                [cx - L * dy, cy + L * dx],
                [cx + L * dy, cy - L * dx],
                [cx + L * dy + L * dx, cy - L * dx + L * dy],
                [cx - L * dy + L * dx, cy + L * dx + L * dy],
            ]
        )
        over = img.copy()
        cv2.fillPoly(
            over, [poly.astype(np.int32)], tuple(float(x) for x in _non_skin_colour(rng, 10, 80))
        )
        img = cv2.addWeighted(img, 0.35, over, 0.65, 0)
    out = img.astype(F32)
    return cv2.GaussianBlur(out, (0, 0), 0.6)


BACKGROUNDS = {
    "plain": background_plain,
    "noise": background_noise,
    "wood": background_wood,
    "fabric": background_fabric,
    "cluttered": background_cluttered,
}


# ---------------------------------------------------------------------------
# Imaging: lighting drift and sensor noise
# ---------------------------------------------------------------------------


class SmoothSignal:
    """Smooth random signal in [-1, 1]: a few sines with random periods and phases."""

    def __init__(self, rng: np.random.Generator, periods: tuple[float, float] = (2.0, 9.0)):
        k = 3
        self.freq = 1.0 / rng.uniform(periods[0], periods[1], k)
        self.phase = rng.uniform(0, 2 * np.pi, k)
        self.amp = rng.uniform(0.5, 1.0, k)
        self.amp /= self.amp.sum()

    def __call__(self, t: float) -> float:
        return float(np.sum(self.amp * np.sin(2 * np.pi * self.freq * t + self.phase)))


class Lighting:
    """Global gain/offset drift, white-balance drift and a slowly moving gradient.

    ``strength`` 0 means constant lighting (``apply`` does nothing).
    """

    def __init__(self, rng: np.random.Generator, strength: float, w: int, h: int, duration: float):
        self.strength = float(strength)
        self.gain = SmoothSignal(rng)
        self.offset = SmoothSignal(rng)
        self.chan = [SmoothSignal(rng, (3.0, 12.0)) for _ in range(3)]
        self.grad_amp = SmoothSignal(rng, (4.0, 12.0))
        self.grad_dir0 = rng.uniform(0, 2 * np.pi)
        self.grad_rate = rng.uniform(0.15, 0.4) * rng.choice([-1.0, 1.0])
        self.step_t = rng.uniform(0.3, 0.7) * duration
        self.step_amp = rng.uniform(0.1, 0.2) * rng.choice([-1.0, 1.0])
        self.xs = (np.arange(w, dtype=F32) - w / 2) / F32(0.5 * np.hypot(w, h))
        self.ys = (np.arange(h, dtype=F32) - h / 2) / F32(0.5 * np.hypot(w, h))

    def params(self, t: float) -> dict[str, float | list[float]]:
        s = self.strength
        step = self.step_amp * float(smoothstep(0.0, 1.0, np.asarray((t - self.step_t) / 0.6)))
        gain = 1.0 + s * (0.28 * self.gain(t) + step)
        return {
            "gain": gain,
            "offset": s * 10.0 * self.offset(t),
            "chan": [1.0 + s * 0.05 * c(t) for c in self.chan],
            "grad": s * 0.3 * (0.6 + 0.4 * self.grad_amp(t)),
            "grad_dir": self.grad_dir0 + self.grad_rate * t,
        }

    def apply(self, frame: np.ndarray, t: float) -> None:
        if self.strength <= 0:
            return
        p = self.params(t)
        g = F32(p["grad"])
        ang = float(p["grad_dir"])
        fieldv = (
            F32(1.0)
            + g * F32(np.cos(ang)) * self.xs[None, :]
            + g * F32(np.sin(ang)) * self.ys[:, None]
        )
        fieldv *= F32(p["gain"])
        ch = p["chan"]
        g3 = cv2.merge([fieldv * F32(ch[0]), fieldv * F32(ch[1]), fieldv * F32(ch[2])])
        np.multiply(frame, g3, out=frame)
        frame += F32(p["offset"])


class SensorNoise:
    """Per-pixel Gaussian noise with a given sigma (grey levels).

    Drawn as random bytes mapped through the Gaussian quantile table (256
    levels, +-2.9 sigma), which is ~4x faster than ``standard_normal`` and
    indistinguishable after 8-bit quantisation.
    """

    def __init__(self, rng: np.random.Generator, sigma: float):
        self.rng = rng
        self.sigma = float(sigma)
        nd = NormalDist()
        self.lut = np.array(
            [self.sigma * nd.inv_cdf((i + 0.5) / 256.0) + 0.5 for i in range(256)], dtype=F32
        )

    def apply(self, frame: np.ndarray) -> None:
        if self.sigma <= 0:
            frame += F32(0.5)
            return
        h, w, c = frame.shape
        b = np.frombuffer(self.rng.bytes(h * w * c), dtype=np.uint8).reshape(h, w, c)
        frame += cv2.LUT(b, self.lut)


def to_uint8(frame: np.ndarray) -> np.ndarray:
    """Clip a float frame to [0, 255] and truncate to uint8 (noise adds the +0.5)."""
    np.clip(frame, 0.0, 255.0, out=frame)
    return frame.astype(np.uint8)

"""Backgrounds: plain, noise, wood, fabric and cluttered desks."""

from __future__ import annotations

import string

import cv2
import numpy as np

from fingermouse._render.skin import F32, is_skin_like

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

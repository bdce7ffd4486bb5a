"""Photo-like procedural backgrounds: a desk with things on it, printed paper,
skin-toned wood, a face behind the hand, bare forearms.

Unlike :mod:`fingermouse._render.backgrounds`, these do *not* keep their
colours out of the skin range: real desks, faces and arms are skin-coloured,
and the scene families of :mod:`fingermouse.synth.families` exist to test the
tracker on exactly that. Everything is drawn here (no photographs, nothing
downloaded), from the generator passed in.
"""

from __future__ import annotations

import string

import cv2
import numpy as np

from fingermouse._render.backgrounds import _gradient, background_fabric, fractal_noise
from fingermouse._render.capsules import Layer, render_blob
from fingermouse._render.skin import F32, SKIN_TONES_RGB, Light, Skin

#: Wood colours, BGR (dark, light): pine, oak, cherry, teak, walnut, grey ash.
_WOODS: dict[str, tuple[tuple[int, int, int], tuple[int, int, int]]] = {
    "pine": ((70, 120, 170), (150, 200, 235)),
    "oak": ((60, 100, 140), (130, 175, 215)),
    "cherry": ((40, 70, 120), (95, 140, 200)),
    "teak": ((35, 70, 105), (90, 140, 185)),
    "walnut": ((25, 40, 60), (70, 95, 125)),
    "ash": ((95, 100, 105), (175, 180, 185)),
}
_SKIN_WOODS = ("pine", "oak", "cherry", "teak")
_LETTERS = string.ascii_lowercase + "     "


def _wood(rng: np.random.Generator, h: int, w: int, kinds: tuple[str, ...]) -> np.ndarray:
    """Wood grain: growth rings warped by noise, fine fibres, plank seams."""
    dark, light = (np.array(c, F32) for c in _WOODS[str(rng.choice(list(kinds)))])
    jitter = F32(rng.uniform(0.9, 1.1))
    ang = rng.uniform(-0.3, 0.3) + (np.pi / 2 if rng.random() < 0.5 else 0.0)
    ys, xs = np.mgrid[0:h, 0:w].astype(F32)
    u = xs * F32(np.cos(ang)) + ys * F32(np.sin(ang))
    v = -xs * F32(np.sin(ang)) + ys * F32(np.cos(ang))
    warp = fractal_noise(rng, h, w, (1, 2, 5))
    period = rng.uniform(14, 40) * min(h, w) / 480
    phase = v / F32(period) + F32(rng.uniform(2.0, 5.0)) * warp + u / F32(rng.uniform(300, 900))
    rings = (np.sin(F32(2 * np.pi) * phase) * F32(0.5) + F32(0.5)) ** F32(2.5)
    fib = cv2.resize(rng.random((max(4, h // 30), w // 2 + 2), dtype=F32), (w, h))
    fib = cv2.warpAffine(
        fib,
        cv2.getRotationMatrix2D((w / 2, h / 2), float(np.degrees(ang)), 1.4),
        (w, h),
        borderMode=cv2.BORDER_REFLECT,
    )
    val = F32(0.5) + F32(0.3) * rings + F32(0.3) * (fib - F32(0.5))
    val += F32(0.15) * (fractal_noise(rng, h, w, (2, 4)) - F32(0.5))
    plank_w = rng.uniform(0.3, 0.7) * max(h, w)
    seam = np.exp(-((((v % F32(plank_w)) - F32(1.0)) / F32(1.3)) ** 2))
    plank = np.floor(v / F32(plank_w))
    val += F32(0.08) * ((np.sin(plank * F32(12.9898)) * F32(43758.5453)) % F32(1.0))
    img = dark[None, None, :] + (light - dark)[None, None, :] * np.clip(val, 0, 1)[..., None]
    img *= jitter * (F32(1.0) - F32(0.5) * seam)[..., None]
    img *= _gradient(h, w, rng, rng.uniform(0.05, 0.15))[..., None]
    return img.astype(F32)


def _print_lines(
    rng: np.random.Generator, img: np.ndarray, box: tuple[int, int, int, int], scale: float
) -> None:
    """Lines of printed text (and now and then a heading, a table or a figure) in ``box``."""
    x0, y0, x1, y1 = box
    ink = (int(rng.uniform(10, 60)),) * 3
    y = y0 + int(14 * scale)
    font = cv2.FONT_HERSHEY_SIMPLEX if rng.random() < 0.5 else cv2.FONT_HERSHEY_COMPLEX
    fs = float(rng.uniform(0.32, 0.55) * scale)
    step = max(6, int(rng.uniform(13, 20) * scale * fs / 0.42))
    while y < y1 - 4:
        r = rng.random()
        if r < 0.07:  # heading
            txt = "".join(rng.choice(list(string.ascii_uppercase), int(rng.integers(4, 12))))
            cv2.putText(img, txt, (x0, y), font, 1.5 * fs, ink, 2, cv2.LINE_AA)
            y += int(1.6 * step)
        elif r < 0.11:  # table grid or figure frame
            hh = int(rng.uniform(3, 7) * step)
            cv2.rectangle(img, (x0, y - step // 2), (x1, min(y1, y + hh)), ink, 1, cv2.LINE_AA)
            for k in range(1, int(rng.integers(2, 5))):
                yy = y - step // 2 + k * hh // 4
                cv2.line(img, (x0, yy), (x1, yy), ink, 1, cv2.LINE_AA)
            y += hh + step
        else:
            n = int(rng.integers(20, 70))
            txt = "".join(rng.choice(list(_LETTERS), n))
            cv2.putText(img, txt, (x0, y), font, fs, ink, 1, cv2.LINE_AA)
            y += step


def _paste_rotated(
    img: np.ndarray, patch: np.ndarray, centre: tuple[float, float], angle: float
) -> None:
    """Lay ``patch`` (uint8 BGR) over ``img`` rotated by ``angle`` degrees about ``centre``."""
    h, w = img.shape[:2]
    ph, pw = patch.shape[:2]
    M = cv2.getRotationMatrix2D((pw / 2, ph / 2), angle, 1.0)
    M[:, 2] += np.array(centre) - np.array([pw / 2, ph / 2])
    warped = cv2.warpAffine(patch, M, (w, h), flags=cv2.INTER_LINEAR)
    mask = cv2.warpAffine(np.full((ph, pw), 255, np.uint8), M, (w, h), flags=cv2.INTER_LINEAR)
    a = (mask.astype(F32) / F32(255.0))[..., None]
    # a soft shadow below the sheet
    sh = cv2.GaussianBlur(a, (0, 0), 3.0)
    sh = np.roll(sh, (3, 3), axis=(0, 1))
    sh = sh if sh.ndim == 3 else sh[..., None]
    img[...] = img * (F32(1.0) - F32(0.35) * sh * (F32(1.0) - a)) * (F32(1.0) - a) + warped * a


def _sheet(rng: np.random.Generator, ph: int, pw: int, scale: float) -> np.ndarray:
    white = float(rng.uniform(215, 250))
    tint = rng.uniform(-8, 8, 3)
    page = np.empty((ph, pw, 3), np.uint8)
    page[...] = np.clip(white + tint, 0, 255).astype(np.uint8)
    m = int(0.08 * pw)
    _print_lines(rng, page, (m, m, pw - m, ph - m), scale)
    return page


def _desk_objects(rng: np.random.Generator, img: np.ndarray, n: int) -> None:
    """Paper, a mug, pens, a keyboard, sticky notes and a phone, over ``img`` (float32)."""
    h, w = img.shape[:2]
    sc = min(h, w) / 480.0
    kinds = ["paper", "mug", "pen", "pen", "keyboard", "note", "phone"]
    for _ in range(n):
        kind = str(rng.choice(kinds))
        cx, cy = float(rng.uniform(0, w)), float(rng.uniform(0, h))
        if kind == "paper":
            pw = int(rng.uniform(180, 320) * sc)
            _paste_rotated(img, _sheet(rng, int(pw * 1.41), pw, sc), (cx, cy), rng.uniform(-40, 40))
            continue
        canvas = np.clip(img, 0, 255).astype(np.uint8)
        if kind == "mug":
            r = int(rng.uniform(30, 55) * sc)
            col = tuple(float(c) for c in rng.uniform(20, 235, 3))
            cv2.circle(canvas, (int(cx) + 4, int(cy) + 5), r + 2, (20, 20, 20), -1, cv2.LINE_AA)
            cv2.circle(canvas, (int(cx), int(cy)), r, col, -1, cv2.LINE_AA)
            inner = tuple(0.45 * c for c in col)
            cv2.circle(canvas, (int(cx), int(cy)), int(0.8 * r), inner, -1, cv2.LINE_AA)
            cv2.ellipse(
                canvas, (int(cx + r), int(cy)), (int(0.5 * r), int(0.35 * r)), 0, -90, 90,
                col, max(2, int(0.18 * r)), cv2.LINE_AA,
            )  # fmt: skip
        elif kind == "pen":
            a = rng.uniform(0, np.pi)
            ln = rng.uniform(100, 170) * sc
            d = np.array([np.cos(a), np.sin(a)]) * ln / 2
            p0 = (int(cx - d[0]), int(cy - d[1]))
            p1 = (int(cx + d[0]), int(cy + d[1]))
            col = tuple(float(c) for c in rng.uniform(0, 255, 3))
            cv2.line(canvas, p0, p1, col, max(3, int(rng.uniform(5, 9) * sc)), cv2.LINE_AA)
            cv2.line(canvas, p0, p1, (235, 235, 235), 1, cv2.LINE_AA)  # highlight
        elif kind == "keyboard":
            kw, kh = int(rng.uniform(300, 420) * sc), int(rng.uniform(100, 140) * sc)
            body = np.full((kh, kw, 3), rng.uniform(20, 60), np.uint8)
            key = max(6, kw // 16)
            keyc = (rng.uniform(30, 230),) * 3
            for yy in range(4, kh - key, key + 2):
                for xx in range(4, kw - key, key + 2):
                    cv2.rectangle(body, (xx, yy), (xx + key - 2, yy + key - 2), keyc, -1)
            work = canvas.astype(F32)
            _paste_rotated(work, body, (cx, cy), rng.uniform(-25, 25))
            canvas = np.clip(work, 0, 255).astype(np.uint8)
        elif kind == "note":
            s = int(rng.uniform(50, 80) * sc)
            col = [(90, 240, 250), (180, 240, 120), (230, 170, 250), (250, 210, 120)]
            note = np.empty((s, s, 3), np.uint8)
            note[...] = np.array(col[int(rng.integers(len(col)))], np.uint8)
            _print_lines(rng, note, (4, 4, s - 4, s - 4), 1.4 * sc)
            work = canvas.astype(F32)
            _paste_rotated(work, note, (cx, cy), rng.uniform(-30, 30))
            canvas = np.clip(work, 0, 255).astype(np.uint8)
        else:  # phone
            pw, ph = int(rng.uniform(55, 75) * sc), int(rng.uniform(110, 150) * sc)
            phone = np.full((ph, pw, 3), 18, np.uint8)
            cv2.rectangle(phone, (4, 10), (pw - 5, ph - 11), (70, 45, 30), -1)
            work = canvas.astype(F32)
            _paste_rotated(work, phone, (cx, cy), rng.uniform(-60, 60))
            canvas = np.clip(work, 0, 255).astype(np.uint8)
        img[...] = canvas.astype(F32)


def background_desk(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """A wooden desk (any wood, often skin-toned) with several things on it."""
    img = _wood(rng, h, w, tuple(_WOODS))
    _desk_objects(rng, img, int(rng.integers(3, 7)))
    return cv2.GaussianBlur(img, (0, 0), 0.7)


def background_paper(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Printed pages filling most of the view, over a desk: dense thin dark strokes."""
    img = _wood(rng, h, w, tuple(_WOODS)) if rng.random() < 0.6 else background_fabric(rng, h, w)
    sc = min(h, w) / 480.0
    for _ in range(int(rng.integers(1, 3))):
        pw = int(rng.uniform(0.7, 1.1) * w)
        sheet = _sheet(rng, int(pw * 1.2), pw, 1.5 * sc)
        c = (float(rng.uniform(0.3, 0.7) * w), float(rng.uniform(0.3, 0.7) * h))
        _paste_rotated(img, sheet, c, rng.uniform(-20, 20))
    return cv2.GaussianBlur(img, (0, 0), 0.6)


def background_skin_wood(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Bare wood in skin-like colours (pine, oak, cherry, teak), now and then a sheet on it."""
    img = _wood(rng, h, w, _SKIN_WOODS)
    if rng.random() < 0.4:
        _desk_objects(rng, img, 1)
    return cv2.GaussianBlur(img, (0, 0), 0.7)


def _skin(rng: np.random.Generator) -> Skin:
    r, g, b = SKIN_TONES_RGB[str(rng.choice(list(SKIN_TONES_RGB)))]
    return Skin.make(rng, np.array([b, g, r], F32) * F32(rng.uniform(0.85, 1.05)))


def _light(rng: np.random.Generator) -> Light:
    return Light((float(rng.uniform(-0.5, 0.5)), float(rng.uniform(-0.8, -0.3)), 0.7))


def background_face(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """A person behind the hand: wall, shoulders in clothing, neck, a face with hair,
    eyes, brows and mouth, all at a scale where the face fills much of the view."""
    wall = np.array(rng.uniform(60, 220, 3), F32)
    img = wall[None, None, :] * _gradient(h, w, rng, 0.15)[..., None]
    img += F32(6.0) * (fractal_noise(rng, h, w, (3, 8, 20)) - F32(0.5))[..., None]
    img = img.astype(F32)
    sc = rng.uniform(0.55, 1.0) * h
    cx = rng.uniform(0.25, 0.75) * w
    cy = rng.uniform(0.3, 0.6) * h
    skin, light = _skin(rng), _light(rng)
    cloth = tuple(float(c) for c in rng.uniform(10, 200, 3))
    canvas = np.clip(img, 0, 255).astype(np.uint8)
    sh_y = int(cy + 0.75 * sc)
    cv2.ellipse(canvas, (int(cx), sh_y + int(0.5 * sc)), (int(1.2 * sc), int(0.6 * sc)), 0, 180,
                360, cloth, -1, cv2.LINE_AA)  # fmt: skip
    hair = tuple(float(c) for c in rng.uniform(10, 90, 3))
    cv2.ellipse(canvas, (int(cx), int(cy - 0.08 * sc)), (int(0.4 * sc), int(0.5 * sc)), 0, 0,
                360, hair, -1, cv2.LINE_AA)  # fmt: skip
    img = canvas.astype(F32)
    full = Layer(0, 0, img, np.zeros(img.shape[:2], np.float32))
    neck = np.array([[cx, cy + 0.35 * sc, cx, cy + 0.8 * sc, 0.17 * sc, 0.19 * sc]])
    render_blob(full, neck, skin, light, tone=0.8, unit_len=float(sc) / 3)
    face = np.array([[cx, cy - 0.12 * sc, cx, cy + 0.15 * sc, 0.32 * sc, 0.27 * sc]])
    render_blob(full, face, skin, light, unit_len=float(sc) / 3)
    canvas = np.clip(img, 0, 255).astype(np.uint8)
    eye_y = int(cy - 0.05 * sc)
    brow = tuple(0.5 * c for c in hair)
    for side in (-1, 1):
        ex = int(cx + side * 0.13 * sc)
        cv2.ellipse(canvas, (ex, eye_y), (int(0.06 * sc), int(0.025 * sc)), 0, 0, 360,
                    (235, 235, 240), -1, cv2.LINE_AA)  # fmt: skip
        cv2.circle(canvas, (ex, eye_y), max(2, int(0.022 * sc)), (40, 50, 70), -1, cv2.LINE_AA)
        cv2.line(canvas, (ex - int(0.07 * sc), eye_y - int(0.06 * sc)),
                 (ex + int(0.07 * sc), eye_y - int(0.07 * sc)), brow,
                 max(2, int(0.015 * sc)), cv2.LINE_AA)  # fmt: skip
    mouth = (int(cx), int(cy + 0.2 * sc))
    lip = tuple(float(c) for c in 0.75 * skin.base * np.array([0.8, 0.7, 1.1]))
    cv2.ellipse(canvas, mouth, (int(0.1 * sc), int(0.03 * sc)), 0, 0, 180, lip,
                max(2, int(0.02 * sc)), cv2.LINE_AA)  # fmt: skip
    return cv2.GaussianBlur(canvas.astype(F32), (0, 0), 1.0)


def background_arm(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """One or two bare forearms lying across a desk or cloth (large skin-toned surfaces)."""
    img = _wood(rng, h, w, tuple(_WOODS)) if rng.random() < 0.5 else background_fabric(rng, h, w)
    full = Layer(0, 0, img, np.zeros(img.shape[:2], np.float32))
    light = _light(rng)
    skin = _skin(rng)
    for _ in range(int(rng.integers(1, 3))):
        a = rng.uniform(0, np.pi)
        c = np.array([rng.uniform(0.1, 0.9) * w, rng.uniform(0.1, 0.9) * h])
        ln = rng.uniform(0.6, 1.2) * max(w, h)
        d = np.array([np.cos(a), np.sin(a)]) * ln / 2
        r0, r1 = rng.uniform(0.08, 0.14) * h, rng.uniform(0.06, 0.1) * h
        caps = np.array([[c[0] - d[0], c[1] - d[1], c[0] + d[0], c[1] + d[1], r0, r1]])
        render_blob(full, caps, skin, light, unit_len=float(2.5 * r0))
    return img


#: The photo-like background kinds, by name.
PHOTO_LIKE_BACKGROUNDS = {
    "desk": background_desk,
    "paper": background_paper,
    "skin_wood": background_skin_wood,
    "face": background_face,
    "arm": background_arm,
}

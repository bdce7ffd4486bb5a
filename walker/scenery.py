"""Backgrounds and clothing of the synthetic walking scenes (:mod:`walker.synth`).

:func:`make_room` (a painted wall over a floor, plain or furnished),
:func:`make_panorama` (a procedural street) and :func:`clothing` (the walker's
textures). Each takes its random generator; :mod:`walker.synth` re-exports
all three under their old names.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["make_room", "make_panorama", "clothing"]


# --------------------------------------------------------------------------- room backdrop


def make_room(
    size: tuple[int, int],
    origin: tuple[float, float],
    body_height: float,
    rng: np.random.Generator,
    textured: bool = False,
) -> NDArray[np.uint8]:
    """A room: a painted wall over a floor, lit from one side (another look than
    :func:`make_panorama`).

    Plain (``textured=False``): one wall colour with a soft light gradient and
    faint sensor-like grain, a skirting board, a plain floor a little darker;
    there is little for a stabiliser to lock on to. ``textured=True`` adds
    wallpaper stripes, framed posters, a radiator and chairs standing in front
    of the wall, and floor boards.
    """
    pw, ph = int(size[0]), int(size[1])
    ox, oy = float(origin[0]), float(origin[1])
    bh = float(body_height)
    img = np.zeros((ph, pw, 3), dtype=np.float32)
    wall = rng.uniform(150, 225, 3).astype(np.float32)
    floor = (rng.uniform(70, 140, 3)).astype(np.float32)
    base_row = int(round(-0.25 * bh - oy))
    img[:] = wall
    cols = np.arange(pw, dtype=np.float32)[None, :, None]
    light = 1.0 + 0.12 * np.cos(2 * np.pi * (cols + ox) / (6.0 * bh) + rng.uniform(0, 6.3))
    img *= light
    if textured:
        period = max(4, int(rng.uniform(0.08, 0.14) * bh))
        stripes = ((np.arange(pw) + int(ox)) // period) % 2 == 0
        img[:, stripes] *= 0.9
        x = ox + rng.uniform(0, bh)
        while x < ox + pw:
            x0 = int(round(x - ox))
            kind = rng.uniform()
            if kind < 0.4:  # poster
                w_, h_ = rng.uniform(0.3, 0.6) * bh, rng.uniform(0.3, 0.6) * bh
                y0 = int(round(-rng.uniform(0.9, 1.5) * bh - oy))
                col = rng.uniform(30, 230, 3).tolist()
                cv2.rectangle(img, (x0, y0), (int(x0 + w_), int(y0 + h_)), col, -1)
                cv2.rectangle(img, (x0, y0), (int(x0 + w_), int(y0 + h_)), (40, 40, 40), 2)
                for _ in range(3):
                    c = (int(x0 + rng.uniform(0, w_)), int(y0 + rng.uniform(0, h_)))
                    cv2.circle(
                        img,
                        c,
                        int(rng.uniform(0.03, 0.1) * bh),
                        rng.uniform(0, 255, 3).tolist(),
                        -1,
                    )
            elif kind < 0.6:  # radiator
                w_ = rng.uniform(0.4, 0.8) * bh
                y0 = int(round(-0.6 * bh - oy))
                cv2.rectangle(img, (x0, y0), (int(x0 + w_), base_row - 4), (235, 235, 235), -1)
                for xx in range(x0, int(x0 + w_), max(3, int(0.04 * bh))):
                    cv2.line(img, (xx, y0), (xx, base_row - 4), (180, 180, 180), 1)
            else:  # a chair in front of the wall
                w_ = 0.3 * bh
                seat = int(round(-0.3 * bh - oy))
                col = rng.uniform(20, 120, 3).tolist()
                cv2.rectangle(img, (x0, seat - int(0.35 * bh)), (x0 + 4, base_row + 6), col, -1)
                cv2.rectangle(img, (x0, seat), (int(x0 + w_), seat + 4), col, -1)
                cv2.rectangle(img, (int(x0 + w_) - 4, seat), (int(x0 + w_), base_row + 6), col, -1)
            x += rng.uniform(0.7, 1.8) * bh
    img[max(base_row, 0) :] = floor
    if textured:
        for r in range(max(base_row, 0), ph, max(3, int(0.05 * bh))):
            img[r] *= 0.85
    skirting = (wall * 0.8).tolist()
    cv2.rectangle(img, (0, base_row - max(2, int(0.04 * bh))), (pw, base_row), skirting, -1)
    grain = cv2.GaussianBlur(rng.normal(0.0, 3.0, (ph, pw, 3)).astype(np.float32), (0, 0), 1.0)
    img += grain
    return np.clip(img, 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------- panorama


def make_panorama(
    size: tuple[int, int],
    origin: tuple[float, float],
    body_height: float,
    rng: np.random.Generator,
) -> NDArray[np.uint8]:
    """Procedural street panorama: sky, buildings and trees, pavement.

    Parameters
    ----------
    size : (width, height)
        Panorama size in pixels.
    origin : (x, y)
        World coordinates of panorama pixel (0, 0); the ground line is world
        y = 0 (the walker's soles), the wall base a little above it.
    body_height : float
        Walker height (pixels), sets the scale of the scenery.
    rng : numpy.random.Generator

    Returns
    -------
    (height, width, 3) ndarray of uint8
        BGR image.
    """
    pw, ph = int(size[0]), int(size[1])
    ox, oy = float(origin[0]), float(origin[1])
    bh = float(body_height)
    rows = np.arange(ph, dtype=np.float32)[:, None] + np.float32(oy)  # world y per row
    img = np.zeros((ph, pw, 3), dtype=np.float32)

    # sky gradient
    top, bot = np.array([230, 190, 150], np.float32), np.array([250, 230, 215], np.float32)
    f = np.clip((rows + 3.0 * bh) / (3.0 * bh), 0, 1)[:, :, None]
    img[:] = top * (1 - f) + bot * f
    base_row = int(round(-0.3 * bh - oy))  # wall base (far edge of the pavement)

    # buildings and trees along the street
    x = ox - rng.uniform(0, bh)
    while x < ox + pw:
        wdt = rng.uniform(0.6, 1.6) * bh
        x0, x1 = int(round(x - ox)), int(round(x + wdt - ox))
        if rng.uniform() < 0.7:
            top_row = int(round(-rng.uniform(1.0, 2.6) * bh - oy))
            col = rng.uniform(70, 200, 3)
            cv2.rectangle(img, (x0, top_row), (x1, base_row), col.tolist(), -1)
            win = rng.uniform(0.10, 0.16) * bh
            gap = win * rng.uniform(0.5, 0.9)
            wcol = (col * rng.uniform(0.35, 0.6)).tolist()
            yy = top_row + gap
            while yy + win < base_row - gap:
                xx = x0 + gap
                while xx + win < x1 - gap:
                    lit = rng.uniform() < 0.25
                    c = [220.0, 235.0, 240.0] if lit else wcol
                    cv2.rectangle(img, (int(xx), int(yy)), (int(xx + win), int(yy + win)), c, -1)
                    xx += win + gap
                yy += win + gap
            cv2.rectangle(img, (x0, top_row), (x1, base_row), (col * 0.6).tolist(), 1)
        else:  # a tree in front of a hedge
            cv2.rectangle(img, (x0, int(round(-0.5 * bh - oy))), (x1, base_row), (40, 110, 50), -1)
            trunk_x = int(round(x + wdt / 2 - ox))
            trunk_top = int(round(-1.2 * bh - oy))
            cv2.rectangle(
                img,
                (trunk_x - max(2, int(0.04 * bh)), trunk_top),
                (trunk_x + max(2, int(0.04 * bh)), base_row),
                (40, 60, 90),
                -1,
            )
            for _ in range(9):
                cxy = (
                    int(trunk_x + rng.normal(0, 0.25 * wdt)),
                    int(round(-1.5 * bh - oy + rng.normal(0, 0.2 * bh))),
                )
                ax = (int(rng.uniform(0.2, 0.4) * bh), int(rng.uniform(0.15, 0.3) * bh))
                green = [rng.uniform(20, 60), rng.uniform(100, 170), rng.uniform(30, 70)]
                cv2.ellipse(img, cxy, ax, rng.uniform(0, 180), 0, 360, green, -1)
        x += wdt + rng.uniform(0.0, 0.3) * bh

    # pavement: slabs with joints, larger towards the viewer
    ground = np.array([150, 160, 165], np.float32)
    img[max(base_row, 0) :] = ground
    y_w = -0.3 * bh
    step = 0.08 * bh
    while y_w - oy < ph:
        r = int(round(y_w - oy))
        if 0 <= r < ph:
            img[r] = ground * 0.7
        y_w += step
        step *= 1.25
    slab = 0.5 * bh
    for k in range(int(np.floor(ox / slab)) - 1, int(np.ceil((ox + pw) / slab)) + 2):
        xw = k * slab
        p_top = (int(round(xw - ox)), max(base_row, 0))
        p_bot = (int(round(xw - ox + 0.8 * (xw - ox - pw / 2))), ph)  # perspective fan
        cv2.line(img, p_top, p_bot, (ground * 0.72).tolist(), 1, cv2.LINE_AA)
    cv2.line(img, (0, base_row), (pw, base_row), (90, 90, 90), 2)

    # fine texture everywhere (helps registration): blurred noise, per channel
    noise = rng.normal(0.0, 10.0, (ph, pw, 3)).astype(np.float32)
    noise = cv2.GaussianBlur(noise, (0, 0), 1.2)
    shade = cv2.GaussianBlur(rng.normal(0.0, 25.0, (ph, pw, 1)).astype(np.float32), (0, 0), 6.0)
    img += noise + shade.reshape(ph, pw, 1)
    return np.clip(img, 0, 255).astype(np.uint8)


def clothing(rng: np.random.Generator) -> dict[str, NDArray[np.uint8]]:
    """Textures of the walker's clothes: striped shirt, denim, skin with hair, shoes.

    Returns
    -------
    dict part -> (th, tw, 3) uint8 texture
        In the part coordinates of :func:`walker.render.render_textured`.
    """
    shirts = [(60, 60, 190), (170, 90, 40), (60, 150, 60), (40, 140, 200), (140, 60, 140)]
    shirt = np.array(shirts[int(rng.integers(len(shirts)))], np.float32)
    stripe = np.array([235, 235, 235], np.float32)
    rows = np.arange(48)
    tex_shirt = np.where(((rows // 3) % 4 == 0)[:, None, None], stripe, shirt)
    tex_shirt = np.broadcast_to(tex_shirt, (48, 12, 3)).copy()
    tex_shirt += rng.normal(0, 8, tex_shirt.shape)

    denim = np.array([120, 75, 35], np.float32) * rng.uniform(0.8, 1.2)
    tex_trousers = denim + rng.normal(0, 14, (64, 16, 3))
    tex_trousers[:, 7:9] *= 0.8  # side seam

    skin = np.array([120, 160, 215], np.float32) * rng.uniform(0.75, 1.05)
    tex_arm = skin + rng.normal(0, 5, (32, 8, 3))
    tex_head = skin + rng.normal(0, 5, (32, 16, 3))
    hair = np.array([30, 40, 60], np.float32)
    tex_head[20:] = hair + rng.normal(0, 6, (12, 16, 3))

    shoe = np.array([35, 35, 40], np.float32)
    tex_shoe = shoe + rng.normal(0, 5, (16, 16, 3))
    tex_shoe[:, :4] = (200, 200, 200)  # light sole (first columns: the ground side)

    def u8(x: NDArray) -> NDArray[np.uint8]:
        return np.clip(x, 0, 255).astype(np.uint8)

    out: dict[str, NDArray[np.uint8]] = {"head": u8(tex_head), "torso": u8(tex_shirt)}
    for side in ("near", "far"):
        out[f"upper_arm_{side}"] = u8(tex_shirt[:24])
        out[f"forearm_{side}"] = u8(tex_arm)
        out[f"thigh_{side}"] = u8(tex_trousers)
        out[f"shank_{side}"] = u8(tex_trousers)
        out[f"foot_{side}"] = u8(tex_shoe)
    return out

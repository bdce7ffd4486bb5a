"""The hand behind the index finger, as a sprite in the hand's own frame."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fingermouse._render.capsules import Chain, Layer, render_blob, render_chain
from fingermouse._render.skin import Light, Skin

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

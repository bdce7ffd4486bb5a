"""The finger and hand of each frame as rendered layers: the truth as arrays,
the index chain, the appearance and the hand's layer."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from fingermouse import _render as R
from fingermouse.synth.scenes import SceneSpec

# ---------------------------------------------------------------------------
# Rendering
# ---------------------------------------------------------------------------


@dataclass
class _TruthArrays:
    """Truth as arrays of pose parameters, for sub-frame interpolation."""

    mcp: np.ndarray
    ang: np.ndarray  # (n, 3) unwrapped absolute phalanx angles, rad
    lengths: np.ndarray
    widths: np.ndarray
    phi: np.ndarray  # unwrapped hand angle, rad
    flex_sign: int

    @staticmethod
    def of(truth: Sequence[dict[str, Any]], flex_sign: int) -> _TruthArrays:
        P = np.array([[r["mcp"], r["pip"], r["dip"], r["tip"]] for r in truth], dtype=float)
        seg = np.diff(P, axis=1)
        ang = np.unwrap(np.arctan2(seg[..., 1], seg[..., 0]), axis=0)
        lengths = np.hypot(seg[..., 0], seg[..., 1])
        widths = np.array([r["widths"] for r in truth], dtype=float)
        phi = np.unwrap(np.radians([r["hand_angle_deg"] for r in truth]))
        return _TruthArrays(P[:, 0], ang, lengths, widths, phi, flex_sign)

    def at(self, f: float) -> dict[str, Any]:
        n = len(self.phi)
        f = min(max(f, 0.0), n - 1.0)
        i0 = int(math.floor(f))
        i1 = min(i0 + 1, n - 1)
        w = f - i0

        def lerp(a: np.ndarray) -> np.ndarray:
            return a[i0] * (1.0 - w) + a[i1] * w

        mcp = lerp(self.mcp)
        ang = lerp(self.ang)
        ln = lerp(self.lengths)
        pts = [mcp]
        for k in range(3):
            pts.append(pts[-1] + ln[k] * np.array([math.cos(ang[k]), math.sin(ang[k])]))
        return {"points": np.array(pts), "widths": lerp(self.widths), "phi": float(lerp(self.phi))}


def _index_chain(points: np.ndarray, widths: np.ndarray, flex_sign: int) -> R.Chain:
    w1, w2, w3 = (float(w) for w in widths)
    L = float(np.hypot(*(points[1] - points[0])))
    radii = np.array([0.52 * w1, 0.25 * (w1 + w2), 0.25 * (w2 + w3), 0.45 * w3])
    return R.Chain(
        points=np.asarray(points, dtype=float),
        radii=radii,
        palm_sign=float(flex_sign),
        base_ext=0.3 * L,
        nail=True,
        pulp=True,
        crease=1.0,
        wrinkles=1.0,
        tone=1.0,
        unit_len=L,
    )


@dataclass
class _Mover:
    anchor: np.ndarray
    amp: np.ndarray
    freq: np.ndarray
    phase: np.ndarray
    angle0: float
    length: float
    radius: float
    skin: R.Skin

    def caps(self, t: float) -> np.ndarray:
        c = self.anchor + self.amp * np.sin(2 * np.pi * self.freq * t + self.phase)
        a = math.radians(self.angle0 + 20.0 * math.sin(2 * np.pi * 0.13 * t + self.phase[0]))
        d = np.array([math.cos(a), math.sin(a)]) * self.length / 2
        r = self.radius
        return np.array([[c[0] - d[0], c[1] - d[1], c[0] + d[0], c[1] + d[1], r, 0.8 * r]])


@dataclass
class _Appearance:
    skin_name: str
    skin: R.Skin
    light: R.Light
    sprite: R.Sprite
    background: np.ndarray
    lighting: R.Lighting
    movers: list[_Mover] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)


def _hand_dirs(phi_rad: float, flex_sign: int) -> tuple[np.ndarray, np.ndarray]:
    d = np.array([math.cos(phi_rad), math.sin(phi_rad)])
    return d, flex_sign * R.perp(d)


def _hand_layer_bbox(
    pose: dict[str, Any], flex_sign: int, W: int, H: int
) -> tuple[float, float, float, float]:
    P = pose["points"]
    L = float(np.hypot(*(P[1] - P[0])))
    d, n = _hand_dirs(pose["phi"], flex_sign)
    sb = R.sprite_screen_bbox(P[0], d, n, L)
    cb = _index_chain(P, pose["widths"], flex_sign).bbox()
    return (min(sb[0], cb[0]), min(sb[1], cb[1]), max(sb[2], cb[2]), max(sb[3], cb[3]))


def _clip_box(
    box: tuple[float, float, float, float], W: int, H: int
) -> tuple[int, int, int, int] | None:
    x0 = max(0, int(math.floor(box[0])) - 2)
    y0 = max(0, int(math.floor(box[1])) - 2)
    x1 = min(W, int(math.ceil(box[2])) + 3)
    y1 = min(H, int(math.ceil(box[3])) + 3)
    if x0 >= x1 or y0 >= y1:
        return None
    return x0, y0, x1, y1


def _hand_frame_layer(
    spec: SceneSpec, app: _Appearance, ta: _TruthArrays, i: int
) -> R.Layer | None:
    """The hand for frame ``i`` as a premultiplied layer, motion-blurred if asked.

    With motion blur the exposure is sampled at ``k`` sub-frame poses (``k``
    grows with the largest displacement of joints and hand during the
    exposure); the hand sprite and the finger are averaged separately, then
    the averaged finger is laid over the averaged hand and the steps between
    samples are smoothed by a small Gaussian.
    """
    W, H = spec.width, spec.height
    offsets = [0.0]
    disp = disp_body = 0.0
    if spec.motion_blur and len(ta.phi) > 1:
        pa = ta.at(i - 0.5 * spec.exposure)
        pb = ta.at(i + 0.5 * spec.exposure)

        def keypts(p: dict[str, Any]) -> np.ndarray:
            P = p["points"]
            L = float(np.hypot(*(P[1] - P[0])))
            d, n = _hand_dirs(p["phi"], spec.flex_sign)
            body = P[0] + L * (np.array([[-1.0, 0.4], [0.35, 1.3]]) @ np.stack([d, n]))
            return np.concatenate([P, body])

        moved = np.hypot(*(keypts(pb) - keypts(pa)).T)
        disp = float(moved.max())
        disp_body = float(moved[[0, 4, 5]].max())
        k = int(min(6, max(1, math.ceil(disp / 4.0))))
        if k > 1:
            offsets = [((j + 0.5) / k - 0.5) * spec.exposure for j in range(k)]
    poses = [ta.at(i + o) for o in offsets]
    boxes = [_hand_layer_bbox(p, spec.flex_sign, W, H) for p in poses]
    box = (
        min(b[0] for b in boxes),
        min(b[1] for b in boxes),
        max(b[2] for b in boxes),
        max(b[3] for b in boxes),
    )
    pad = 3 if len(offsets) > 1 else 0
    cb = _clip_box((box[0] - pad, box[1] - pad, box[2] + pad, box[3] + pad), W, H)
    if cb is None:
        return None
    x0, y0, x1, y1 = cb
    rect = (x0, y0, x1 - x0, y1 - y0)
    wgt = np.float32(1.0 / len(poses))
    body = None
    chains = []
    for p in poses:
        P = p["points"]
        L = float(np.hypot(*(P[1] - P[0])))
        d, n = _hand_dirs(p["phi"], spec.flex_sign)
        col, alpha = R.warp_sprite(app.sprite, rect, P[0], d, n, L)
        if body is None:
            body = (col, alpha)
        else:
            body[0][...] += col
            body[1][...] += alpha
        chains.append(_index_chain(P, p["widths"], spec.flex_sign))
    assert body is not None
    body_col, body_alpha = body
    if len(poses) > 1:
        body_col *= wgt
        body_alpha *= wgt
        # smooth the steps between sub-frame samples
        sigma = 0.3 * disp_body / len(poses)
        if sigma > 0.3:
            body_col = cv2.GaussianBlur(body_col, (0, 0), sigma)
            body_alpha = cv2.GaussianBlur(body_alpha, (0, 0), sigma)
    layer = R.Layer(x0, y0, body_col, body_alpha)
    if len(poses) == 1:
        R.render_chain(layer, chains[0], app.skin, app.light)
        return layer
    fb = [c.bbox() for c in chains]
    fcb = _clip_box(
        (
            min(b[0] for b in fb),
            min(b[1] for b in fb),
            max(b[2] for b in fb),
            max(b[3] for b in fb),
        ),
        W,
        H,
    )
    if fcb is not None:
        fx0, fy0, fx1, fy1 = fcb
        facc = R.Layer.empty(fx0, fy0, fx1 - fx0, fy1 - fy0)
        for ch in chains:
            sub = R.Layer.empty(fx0, fy0, fx1 - fx0, fy1 - fy0)
            R.render_chain(sub, ch, app.skin, app.light, shadow=0.0)
            facc.col += sub.col * wgt
            facc.alpha += sub.alpha * wgt
        sigma = 0.3 * disp / len(poses)
        if sigma > 0.3:
            facc.col = cv2.GaussianBlur(facc.col, (0, 0), sigma)
            facc.alpha = cv2.GaussianBlur(facc.alpha, (0, 0), sigma)
        sl = (slice(fy0 - y0, fy1 - y0), slice(fx0 - x0, fx1 - x0))
        part = R.Layer(fx0, fy0, layer.col[sl], layer.alpha[sl])
        # a little contact shadow of the finger on the hand, from the mean alpha
        part.col *= (
            np.float32(1.0)
            - np.float32(0.25)
            * cv2.GaussianBlur(facc.alpha, (0, 0), 2.0)
            * (np.float32(1.0) - facc.alpha)
        )[..., None]
        part.over_premult(facc.col, facc.alpha)
    return layer

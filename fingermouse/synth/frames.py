"""Rendering a scene's frames (:func:`render_frames`) and the finger's mask."""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from typing import Any

import cv2
import numpy as np

from fingermouse import _render as R
from fingermouse.synth.distractors import _build_distractors
from fingermouse.synth.hand_layers import (
    _Appearance,
    _clip_box,
    _hand_dirs,
    _hand_frame_layer,
    _hand_layer_bbox,
    _index_chain,
    _TruthArrays,
)
from fingermouse.synth.motion import _rngs
from fingermouse.synth.scenes import SceneSpec
from fingermouse.synth.truth import generate_truth


def _appearance(spec: SceneSpec, truth: Sequence[dict[str, Any]]) -> _Appearance:
    rngs = _rngs(spec.seed)
    rng = rngs["appearance"]
    W, H = spec.width, spec.height
    skin_name = spec.skin or str(rng.choice(list(R.SKIN_TONES_RGB)))
    skin = R.Skin.make(rng, R.skin_bgr(skin_name))
    light = R.Light(
        (
            float(rng.uniform(-0.45, 0.45)),
            float(rng.uniform(-0.75, -0.35)),
            float(rng.uniform(0.55, 0.85)),
        )
    )
    ta = _TruthArrays.of(truth, spec.flex_sign)
    L_max = float(ta.lengths[:, 0].max()) if len(truth) else spec.finger_length_px
    d0, n0 = _hand_dirs(math.radians(spec.pointing_deg), spec.flex_sign)
    sprite = R.build_hand_sprite(skin, light.to_local(d0, n0), max(24.0, 1.05 * L_max), rng)
    background = R.BACKGROUNDS[spec.background](rng, H, W).astype(np.float32)
    lighting = R.Lighting(rng, spec.lighting_drift, W, H, spec.duration)
    app = _Appearance(skin_name, skin, light, sprite, background, lighting)
    dist_info = _build_distractors(spec, app, ta, rngs["distractors"]) if spec.distractors else []
    if spec.crossing_lines:
        _draw_crossing_lines(spec, app, ta, rngs["clutter"])
    app.info = {
        "skin_tone": skin_name,
        "skin_bgr": [round(float(c), 2) for c in skin.base],
        "light_direction": [round(v, 4) for v in light.direction],
        "background": spec.background,
        "distractors": dist_info,
    }
    return app


def _draw_crossing_lines(
    spec: SceneSpec, app: _Appearance, ta: _TruthArrays, rng: np.random.Generator
) -> None:
    """Bake ``spec.crossing_lines`` thin high-contrast strokes into the background,
    each through a point the finger covers in some frame (so the finger crosses
    it): straight lines, long segments, rectangle and polygon outlines."""
    img = np.clip(app.background, 0, 255).astype(np.uint8)
    n = len(ta.phi)
    for _ in range(spec.crossing_lines):
        P = ta.at(float(rng.integers(n)))["points"]
        k = int(rng.integers(3))
        c = P[k] + rng.uniform(0, 1) * (P[k + 1] - P[k])
        r = rng.random()
        if r < 0.4:
            col = (10.0, 10.0, 10.0) if rng.random() < 0.5 else (245.0, 245.0, 245.0)
        else:  # saturated colours (red, blue, green ink and tape)
            col = tuple(float(v) for v in rng.permutation([rng.uniform(0, 60), rng.uniform(0, 90),
                                                           rng.uniform(180, 255)]))  # fmt: skip
        thick = int(rng.integers(1, 4))
        a = rng.uniform(0, np.pi)
        kind = rng.random()
        if kind < 0.5:
            ln = rng.uniform(0.3, 1.5) * max(spec.width, spec.height)
            d = np.array([np.cos(a), np.sin(a)]) * ln / 2
            p0 = tuple(int(v) for v in np.round(c - d))
            p1 = tuple(int(v) for v in np.round(c + d))
            cv2.line(img, p0, p1, col, thick, cv2.LINE_AA)
        elif kind < 0.75:
            size = rng.uniform(0.5, 2.0) * spec.finger_length_px
            box = cv2.boxPoints(((c[0] + size / 2, c[1]), (size, size * rng.uniform(0.4, 1.2)),
                                 float(np.degrees(a))))  # fmt: skip
            cv2.polylines(img, [np.round(box).astype(np.int32)], True, col, thick, cv2.LINE_AA)
        else:
            m = int(rng.integers(3, 7))
            pts = c + rng.uniform(-1, 1, (m, 2)) * spec.finger_length_px
            pts[0] = c
            cv2.polylines(img, [np.round(pts).astype(np.int32)], False, col, thick, cv2.LINE_AA)
    app.background = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 0.5)


def _render(
    spec: SceneSpec, truth: Sequence[dict[str, Any]], app: _Appearance, draw_hand: bool
) -> Iterator[np.ndarray]:
    ta = _TruthArrays.of(truth, spec.flex_sign)
    noise = R.SensorNoise(_rngs(spec.seed)["noise"], spec.noise_sigma)
    for i, row in enumerate(truth):
        t = float(row["t"])
        frame = app.background.copy()
        if app.movers:
            full = R.Layer(0, 0, frame, np.zeros(frame.shape[:2], np.float32))
            for m in app.movers:
                R.render_blob(full, m.caps(t), m.skin, app.light, unit_len=spec.finger_length_px)
        if draw_hand:
            layer = _hand_frame_layer(spec, app, ta, i)
            if layer is not None:
                R.composite(frame, layer)
        if spec.gain != 1.0:
            frame *= np.float32(spec.gain)
        app.lighting.apply(frame, t)
        noise.apply(frame)
        out = R.to_uint8(frame)
        yield R.jpeg_roundtrip(out, spec.jpeg_quality) if spec.jpeg_quality else out


def render_frames(
    spec: SceneSpec,
    truth: Sequence[dict[str, Any]] | None = None,
    *,
    draw_hand: bool = True,
) -> Iterator[np.ndarray]:
    """Render the frames of a scene one by one.

    Parameters
    ----------
    spec : SceneSpec
        The scene (appearance, lighting and noise come from its seed).
    truth : list of dict, optional
        Ground truth from :func:`generate_truth` (computed when omitted). The
        finger is drawn exactly at the truth's joint points; with motion blur,
        sub-frame poses are interpolated between neighbouring rows.
    draw_hand : bool
        False renders the same frames (background, distractors, lighting,
        identical noise) without the hand, e.g. to compare against.

    Yields
    ------
    ndarray
        ``(height, width, 3)`` BGR uint8 frames.
    """
    if truth is None:
        truth = generate_truth(spec)
    app = _appearance(spec, truth)
    yield from _render(spec, truth, app, draw_hand)


def finger_mask(spec: SceneSpec, row: dict[str, Any], *, hand: bool = False) -> np.ndarray:
    """Boolean silhouette of the index finger (or the whole hand) for one truth row.

    No blur, lighting or noise: the exact geometric coverage (alpha >= 0.5).
    """
    W, H = spec.width, spec.height
    P = np.array([row["mcp"], row["pip"], row["dip"], row["tip"]], dtype=float)
    pose = {
        "points": P,
        "widths": np.asarray(row["widths"], float),
        "phi": math.radians(row["hand_angle_deg"]),
    }
    out = np.zeros((H, W), bool)
    chain = _index_chain(P, pose["widths"], spec.flex_sign)
    box = _hand_layer_bbox(pose, spec.flex_sign, W, H) if hand else chain.bbox()
    cb = _clip_box(box, W, H)
    if cb is None:
        return out
    x0, y0, x1, y1 = cb
    layer = R.Layer.empty(x0, y0, x1 - x0, y1 - y0)
    skin = R.Skin(
        np.full(3, 200, np.float32), np.zeros((0, 4), np.float32), np.full(3, 200, np.float32)
    )
    if hand:
        L = float(np.hypot(*(P[1] - P[0])))
        sprite = R.build_hand_sprite(
            skin, R.Light((0, 0, 1)), max(24.0, L), np.random.default_rng(0)
        )
        R.draw_sprite(sprite, layer, P[0], *_hand_dirs(pose["phi"], spec.flex_sign), L)
    R.render_chain(layer, chain, skin, R.Light((0, 0, 1)), shadow=0.0)
    out[y0:y1, x0:x1] = layer.alpha >= 0.5
    return out

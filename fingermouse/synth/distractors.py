"""Distractors: second hands, skin-coloured blobs and moving objects, placed
clear of everywhere the hand goes."""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from typing import Any

import cv2
import numpy as np

from fingermouse import _render as R
from fingermouse.synth.hand_layers import (
    _Appearance,
    _clip_box,
    _hand_dirs,
    _hand_layer_bbox,
    _index_chain,
    _Mover,
    _TruthArrays,
)
from fingermouse.synth.motion import _chain_points
from fingermouse.synth.scenes import SceneSpec


def _occupancy(spec: SceneSpec, ta: _TruthArrays, pad: float) -> np.ndarray:
    """uint8 mask of everything the moving hand ever covers (255), padded."""
    W, H = spec.width, spec.height
    occ = np.zeros((H, W), np.uint8)
    outline = R.hand_outline_local()
    for i in range(0, len(ta.phi)):
        P = ta.at(i)["points"]
        L = float(np.hypot(*(P[1] - P[0])))
        d, n = _hand_dirs(ta.phi[i], spec.flex_sign)
        poly = P[0] + L * (outline @ np.stack([d, n]))
        cv2.fillPoly(occ, [np.round(poly).astype(np.int32)], 255)
        th = int(round(ta.widths[i, 0] + 2 * pad))
        cv2.polylines(occ, [np.round(P).astype(np.int32)], False, 255, th)
    if pad > 0:
        k = int(2 * pad + 1)
        occ = cv2.dilate(occ, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    return occ


def _free_distance(occ: np.ndarray) -> np.ndarray:
    free = (occ == 0).astype(np.uint8)
    return cv2.distanceTransform(free, cv2.DIST_L2, 5)


def _place(
    rng: np.random.Generator,
    dist: np.ndarray,
    footprint: Callable[[np.random.Generator], dict[str, Any]],
    n_cand: int = 300,
    min_clearance: float | None = None,
) -> tuple[dict[str, Any] | None, float]:
    """Best of ``n_cand`` random candidates by clearance from the hand.

    ``footprint(rng)`` draws a candidate: a dict with sample points ``pts``
    (n, 2), their radii ``radii`` and optionally ``need_inside`` (which points
    must be in the frame). The clearance is the smallest free distance minus
    radius over the points in the frame. Without ``min_clearance`` the
    candidate with the largest clearance wins; with it, the most visible
    candidate (largest fraction of points in the frame) among those that
    have at least that clearance, falling back to the largest clearance.
    """
    H, W = dist.shape
    best, best_score = None, -1e9
    vis_best, vis_key = None, (-1.0, -1e9)
    for _ in range(n_cand):
        cand = footprint(rng)
        pts, radii = cand["pts"], cand["radii"]
        xi = np.round(pts[:, 0]).astype(int)
        yi = np.round(pts[:, 1]).astype(int)
        inside = (xi >= 0) & (xi < W) & (yi >= 0) & (yi < H)
        need = cand.get("need_inside", np.ones(len(pts), bool))
        if not inside[need].all() or not inside.any():
            continue
        score = float((dist[yi[inside], xi[inside]] - radii[inside]).min())
        if score > best_score:
            best, best_score = cand, score
        if min_clearance is not None and score >= min_clearance:
            key = (round(float(inside.mean()), 2), score)
            if key > vis_key:
                vis_best, vis_key = cand, key
    if vis_best is not None:
        return vis_best, vis_key[1]
    return best, best_score


def _hand_footprint(g: np.random.Generator, W: int, H: int, L0: float) -> dict[str, Any]:
    """A random second hand with a strongly bent index finger (candidate for :func:`_place`)."""
    L = L0 * g.uniform(0.7, 0.95)
    phi = g.uniform(-180, 180)
    fs = int(g.choice([-1, 1]))
    th2, th1 = g.uniform(55, 85), g.uniform(30, 60)
    one = np.ones(1)
    x, y = g.uniform(0, W), g.uniform(0, H)
    P = _chain_points(
        x * one, y * one, phi * one, L * one, th2 * one, th1 * one, 0.3 * th2 * one, fs,
        (1.0, 0.62, 0.52),
    )[0]  # fmt: skip
    d, n = _hand_dirs(math.radians(phi), fs)
    poly = P[0] + L * (R.hand_outline_local() @ np.stack([d, n]))
    seg = np.linspace(0, 1, 5)[:, None]
    edges = [poly[i] + seg * (poly[(i + 1) % len(poly)] - poly[i]) for i in range(len(poly))]
    body = np.concatenate(edges)
    palm = P[0] + L * np.array([-0.5, 0.6]) @ np.stack([d, n])
    pts = np.concatenate([P, body, palm[None]])
    radii = np.concatenate([np.full(4, 0.25 * L), np.zeros(len(body)), [0.5 * L]])
    need = np.zeros(len(pts), bool)
    need[:4] = True  # its finger must be in view
    return {
        "pts": pts,
        "radii": radii,
        "need_inside": need,
        "P": P,
        "phi": math.radians(phi),
        "fs": fs,
        "L": L,
        "poly": poly,
    }


def _blob_footprint(g: np.random.Generator, W: int, H: int, L0: float) -> dict[str, Any]:
    """A random skin-coloured elongated blob (candidate for :func:`_place`)."""
    r = g.uniform(0.3, 0.55) * L0
    ln = g.uniform(0.5, 1.6) * L0
    a = g.uniform(0, np.pi)
    c = np.array([g.uniform(0, W), g.uniform(0, H)])
    d = np.array([math.cos(a), math.sin(a)]) * ln / 2
    return {"pts": np.array([c - d, c, c + d]), "radii": np.full(3, r), "c": c, "d": d, "r": r}


def _point_footprint(g: np.random.Generator, W: int, H: int, reach: float) -> dict[str, Any]:
    """A random centre with a clearance radius (candidate for :func:`_place`)."""
    c = np.array([g.uniform(0, W), g.uniform(0, H)])
    a = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    ring = c + reach * np.stack([np.cos(a), np.sin(a)], axis=1)  # for the visible fraction
    need = np.zeros(9, bool)
    need[0] = True
    pts = np.concatenate([c[None, :], ring])
    return {"pts": pts, "radii": np.r_[reach, np.zeros(8)], "c": c, "need_inside": need}


def _build_distractors(
    spec: SceneSpec, app: _Appearance, ta: _TruthArrays, rng: np.random.Generator
) -> list[dict[str, Any]]:
    """Bake static distractors into the background and set up moving ones.

    Each one is placed where it keeps the largest clearance from everything
    the hand covers during the whole clip (and from the distractors placed
    before it), so they never overlap the finger.
    """
    W, H = spec.width, spec.height
    occ = _occupancy(spec, ta, pad=10.0)
    info: list[dict[str, Any]] = []
    L0 = spec.finger_length_px
    for kind in spec.distractors:
        dist = _free_distance(occ)
        tone = spec.skin or app.skin_name
        skin = R.Skin.make(rng, R.skin_bgr(tone) * rng.uniform(0.9, 1.08))
        if kind == "hand":
            fph = partial(_hand_footprint, W=W, H=H, L0=L0)
            cand, score = _place(rng, dist, fph, min_clearance=12.0)
            if cand is None:
                continue
            L = cand["L"]
            d, n = _hand_dirs(cand["phi"], cand["fs"])
            widths = np.array([0.38, 0.33, 0.29]) * L
            sprite = R.build_hand_sprite(skin, app.light.to_local(d, n), max(24.0, L), rng)
            pose = {"points": cand["P"], "widths": widths, "phi": cand["phi"]}
            cb = _clip_box(_hand_layer_bbox(pose, cand["fs"], W, H), W, H)
            if cb is not None:
                x0, y0, x1, y1 = cb
                layer = R.Layer.empty(x0, y0, x1 - x0, y1 - y0)
                R.draw_sprite(sprite, layer, cand["P"][0], d, n, L)
                R.render_chain(layer, _index_chain(cand["P"], widths, cand["fs"]), skin, app.light)
                R.composite(app.background, layer)
            cv2.fillPoly(occ, [np.round(cand["poly"]).astype(np.int32)], 255)
            cv2.polylines(occ, [np.round(cand["P"]).astype(np.int32)], False, 255, int(0.5 * L))
            info.append(
                {
                    "kind": kind,
                    "mcp": np.round(cand["P"][0], 2).tolist(),
                    "tip": np.round(cand["P"][3], 2).tolist(),
                    "clearance_px": round(score, 2),
                }
            )
        elif kind == "blob":
            fpb = partial(_blob_footprint, W=W, H=H, L0=L0)
            cand, score = _place(rng, dist, fpb, min_clearance=12.0)
            if cand is None:
                continue
            c, d, r = cand["c"], cand["d"], cand["r"]
            caps = np.array([[c[0] - d[0], c[1] - d[1], c[0] + d[0], c[1] + d[1], r, 0.85 * r]])
            ext = np.abs(d) + r
            cb = _clip_box((c[0] - ext[0], c[1] - ext[1], c[0] + ext[0], c[1] + ext[1]), W, H)
            if cb is not None:
                x0, y0, x1, y1 = cb
                layer = R.Layer.empty(x0, y0, x1 - x0, y1 - y0)
                R.render_blob(layer, caps, skin, app.light, unit_len=L0)
                R.composite(app.background, layer)
            cv2.circle(occ, tuple(int(v) for v in np.round(c)), int(np.hypot(*d) + r), 255, -1)
            info.append(
                {"kind": kind, "centre": np.round(c, 2).tolist(), "clearance_px": round(score, 2)}
            )
        elif kind == "moving":
            radius = float(rng.uniform(0.2, 0.3) * L0)
            length = float(rng.uniform(0.6, 1.1) * L0)
            fp = partial(_point_footprint, W=W, H=H, reach=length / 2 + radius)
            cand, score = _place(rng, dist, fp, min_clearance=max(20.0, 0.6 * L0))
            if cand is None:
                continue
            room = max(0.0, score - 4.0)  # how far the object may wander
            ang = rng.uniform(0, np.pi)
            amp = min(0.9 * L0, room) * np.array([abs(math.cos(ang)), abs(math.sin(ang))])
            mover = _Mover(
                anchor=cand["c"],
                amp=amp,
                freq=rng.uniform(0.08, 0.25, 2),
                phase=rng.uniform(0, 2 * np.pi, 2),
                angle0=float(rng.uniform(0, 180)),
                length=length,
                radius=radius,
                skin=skin,
            )
            app.movers.append(mover)
            reach = int(np.hypot(*amp) + length / 2 + radius)
            cv2.circle(occ, tuple(int(v) for v in np.round(cand["c"])), reach, 255, -1)
            info.append(
                {
                    "kind": kind,
                    "anchor": np.round(cand["c"], 2).tolist(),
                    "amplitude_px": np.round(amp, 2).tolist(),
                    "clearance_px": round(score, 2),
                }
            )
    return info

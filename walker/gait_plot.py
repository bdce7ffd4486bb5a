"""The gait-cycle figure: each joint angle over 0-100 % of the cycle on the normative band.

Drawn with OpenCV only (no plotting library). One panel per joint (hip,
knee, ankle, trunk, shoulder, elbow): the normative band of the chosen
Schwartz et al. (2008) speed class (mean +- 1 SD, grey, mean dashed), each
leg's mean over its strides (near blue, far orange) with a lighter +- 1 SD
band, and a vertical tick at each leg's mean foot off. The panel title
carries each leg's deviation score (GVS, degrees; see
:mod:`walker.gait_events`).
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from walker.figures import nice_ticks
from walker.gait_events import CYCLE_SAMPLES, SIDES, GaitFigures

__all__ = ["PANEL_JOINTS", "SIDE_COLOURS", "plot_gait_cycles"]

#: Panels in reading order.
PANEL_JOINTS: tuple[str, ...] = ("hip", "knee", "ankle", "torso", "shoulder", "elbow")
#: Leg colours (BGR): near blue, far orange.
SIDE_COLOURS: dict[str, tuple[int, int, int]] = {"near": (170, 90, 20), "far": (20, 120, 235)}
_BAND = (215, 215, 215)
_NORM_MEAN = (110, 110, 110)
_AXIS = (40, 40, 40)
_GRID = (235, 235, 235)
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_AA = cv2.LINE_AA
_TITLES = {"torso": "trunk lean", "hip": "hip", "knee": "knee", "ankle": "ankle"}


def _text(
    img: NDArray[np.uint8],
    s: str,
    org: tuple[float, float],
    scale: float,
    anchor: str = "l",
    colour: tuple[int, int, int] = _AXIS,
) -> None:
    (tw, th), _ = cv2.getTextSize(s, _FONT, scale, 1)
    x, y = org
    if anchor == "c":
        x -= tw / 2
    elif anchor == "r":
        x -= tw
    elif anchor == "mr":
        x -= tw
        y += th / 2
    cv2.putText(img, s, (int(round(x)), int(round(y))), _FONT, scale, colour, 1, _AA)


def _fill_band(
    img: NDArray[np.uint8],
    top: NDArray[np.float64],
    bottom: NDArray[np.float64],
    colour: tuple[int, int, int],
    alpha: float,
) -> None:
    """Fill between two curves, blended with ``alpha`` (only the band's bounding box is touched)."""
    ok = np.all(np.isfinite(top), axis=1) & np.all(np.isfinite(bottom), axis=1)
    if ok.sum() < 2:
        return
    poly = np.concatenate([top[ok], bottom[ok][::-1]])
    h, w = img.shape[:2]
    x0, y0 = (int(max(0, np.floor(v) - 1)) for v in poly.min(axis=0))
    x1 = int(min(w, np.ceil(poly[:, 0].max()) + 2))
    y1 = int(min(h, np.ceil(poly[:, 1].max()) + 2))
    if x1 <= x0 or y1 <= y0:
        return
    roi = img[y0:y1, x0:x1]
    if alpha >= 1.0:
        cv2.fillPoly(roi, [np.round((poly - (x0, y0)) * 16).astype(np.int32)], colour, _AA, shift=4)
        return
    layer = roi.copy()
    cv2.fillPoly(layer, [np.round((poly - (x0, y0)) * 16).astype(np.int32)], colour, _AA, shift=4)
    cv2.addWeighted(layer, alpha, roi, 1 - alpha, 0, dst=roi)


def _dashed(
    img: NDArray[np.uint8],
    pts: NDArray[np.float64],
    colour: tuple[int, int, int],
    dash: float = 7.0,
    gap: float = 5.0,
) -> None:
    """A dashed polyline through densely sampled points (dashes at sample resolution)."""
    ok = np.all(np.isfinite(pts), axis=1)
    q = pts[ok]
    if q.shape[0] < 2:
        return
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(q, axis=0).T))])
    on = (arc % (dash + gap)) < dash
    # runs of "on" samples, each drawn as one polyline (the next sample closes the dash)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(np.int8), [0]])))
    lines = [q[a : min(b + 1, q.shape[0])] for a, b in zip(edges[::2], edges[1::2], strict=True)]
    lines = [np.round(seg * 16).astype(np.int32).reshape(-1, 1, 2) for seg in lines if len(seg) > 1]
    if lines:
        cv2.polylines(img, lines, False, colour, 1, _AA, shift=4)


def _line(
    img: NDArray[np.uint8], pts: NDArray[np.float64], colour: tuple[int, int, int], thick: int
) -> None:
    ok = np.all(np.isfinite(pts), axis=1)
    if ok.sum() >= 2:
        q = np.round(pts[ok] * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(img, [q], False, colour, thick, _AA, shift=4)


def plot_gait_cycles(
    fig: GaitFigures,
    path: str | Path | None = None,
    *,
    size: tuple[int, int] = (1200, 820),
    title: str | None = None,
) -> NDArray[np.uint8]:
    """Draw (and optionally write as PNG) the gait-cycle figure.

    Parameters
    ----------
    fig : GaitFigures
        From :func:`walker.gait_events.gait_figures`.
    path : path, optional
        PNG to write.
    size : (width, height)
    title : str, optional
        Default: cadence, stride time, stance and the normative class.

    Returns
    -------
    (height, width, 3) ndarray of uint8
    """
    width, height = int(size[0]), int(size[1])
    img = np.full((height, width, 3), 255, np.uint8)
    k = min(width / 1200.0, height / 820.0)
    font = 0.45 * k
    s = fig.summary
    if title is None:
        stride = s["all"]["stride_s"]
        stance = s["all"]["stance_pct"]
        parts = []
        if s.get("cadence_steps_per_min") is not None:
            parts.append(f"cadence {s['cadence_steps_per_min']:.1f} steps/min")
        if stride["mean"] is not None:
            parts.append(f"stride {stride['mean']:.2f} +- {stride['sd']:.2f} s ({stride['n']})")
        if stance["mean"] is not None:
            parts.append(f"stance {stance['mean']:.1f} %")
        parts.append(f"band: {fig.speed.get('normative_model')} +- 1 SD")
        title = "Gait cycle: " + ", ".join(parts)
    _text(img, title, (width / 2, 26 * k), 0.6 * k, "c")
    top, legend_h = int(40 * k), int(30 * k)
    cols, rows = 3, 2
    cell_w, cell_h = width / cols, (height - top - legend_h) / rows
    left, right, ptop, bottom = int(58 * k), int(14 * k), int(26 * k), int(44 * k)
    u = np.linspace(0.0, 100.0, CYCLE_SAMPLES)
    for i, joint in enumerate(PANEL_JOINTS):
        r, c = divmod(i, cols)
        x0, x1 = int(c * cell_w + left), int((c + 1) * cell_w - right)
        y0, y1 = int(top + r * cell_h + ptop), int(top + (r + 1) * cell_h - bottom)
        band = fig.normative.get(joint)
        stats = {side: fig.curve_stats(side, joint) for side in SIDES}
        vals = [v for m, sd in stats.values() for v in (m - sd, m + sd)]
        if band is not None:
            vals += [band.mean - band.sd, band.mean + band.sd]
        allv = np.concatenate([np.ravel(v) for v in vals])
        allv = allv[np.isfinite(allv)]
        lo, hi = (float(allv.min()), float(allv.max())) if allv.size else (-10.0, 10.0)
        y_lo, y_hi, y_ticks = nice_ticks(lo - 0.04 * (hi - lo), hi + 0.04 * (hi - lo), 5)

        def to_px(
            xv: NDArray[np.float64],
            yv: NDArray[np.float64],
            b: tuple[int, int, int, int] = (x0, y0, x1, y1),
            yr: tuple[float, float] = (y_lo, y_hi),
        ) -> NDArray[np.float64]:
            px = b[0] + xv / 100.0 * (b[2] - b[0])
            py = b[3] - (yv - yr[0]) / max(yr[1] - yr[0], 1e-9) * (b[3] - b[1])
            return np.stack([px, py], axis=-1)

        for t in range(0, 101, 20):
            px = int(round(to_px(np.array([t]), np.array([y_lo]))[0, 0]))
            cv2.line(img, (px, y0), (px, y1), _GRID, 1)
            _text(img, str(t), (px, y1 + 16 * k), font, "c")
        for t in y_ticks:
            py = int(round(to_px(np.array([0.0]), np.array([t]))[0, 1]))
            cv2.line(img, (x0, py), (x1, py), _GRID, 1)
            _text(img, f"{t:g}", (x0 - 6, py), font, "mr")
        if band is not None:
            _fill_band(
                img, to_px(u, band.mean + band.sd), to_px(u, band.mean - band.sd), _BAND, 1.0
            )
            _dashed(img, to_px(u, band.mean), _NORM_MEAN)
        for side in SIDES:
            m, sd = stats[side]
            col = SIDE_COLOURS[side]
            light = tuple(int(255 - 0.35 * (255 - ch)) for ch in col)
            _fill_band(img, to_px(u, m + sd), to_px(u, m - sd), light, 0.45)  # type: ignore[arg-type]
        for side in SIDES:
            m, _ = stats[side]
            _line(img, to_px(u, m), SIDE_COLOURS[side], 2)
            stance = s[side]["stance_pct"]["mean"]
            if stance is not None and math.isfinite(stance):
                px = int(round(to_px(np.array([stance]), np.array([y_lo]))[0, 0]))
                cv2.line(img, (px, y1), (px, y1 - int(10 * k)), SIDE_COLOURS[side], 2)
        cv2.rectangle(img, (x0, y0), (x1, y1), _AXIS, 1)
        dev = [
            f"{side} {fig.deviation[side][joint]['gvs_deg']:.1f}"
            for side in SIDES
            if joint in fig.deviation.get(side, {})
        ]
        name = _TITLES.get(joint, joint)
        head = f"{name} (deg)" + (f"   GVS {', '.join(dev)} deg" if dev else "   (no band)")
        _text(img, head, ((x0 + x1) / 2, y0 - 8 * k), font * 1.05, "c")
        if r == rows - 1:
            _text(img, "% gait cycle", ((x0 + x1) / 2, y1 + 34 * k), font, "c")
    # legend
    ly = int(height - legend_h / 2)
    lx = width / 2 - 420 * k
    items = [
        ("near leg mean +- SD", SIDE_COLOURS["near"], "line"),
        ("far leg mean +- SD", SIDE_COLOURS["far"], "line"),
        ("normative mean (dashed) +- 1 SD", _BAND, "box"),
        ("| foot off", _AXIS, "none"),
    ]
    for label, colour, kind in items:
        if kind == "line":
            cv2.line(img, (int(lx), ly), (int(lx + 34 * k), ly), colour, 2, _AA)
        elif kind == "box":
            cv2.rectangle(img, (int(lx), ly - 6), (int(lx + 34 * k), ly + 6), colour, -1)
            _dashed(img, np.linspace([lx, ly], [lx + 34 * k, ly], 12), _NORM_MEAN)
        _text(img, label, (lx + 40 * k, ly + 5), font)
        lx += 230 * k
    if path is not None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(p), img):
            raise OSError(f"cannot write {p}")
    return img

"""Measuring the finger in an image: its widths on frame 0, the half-saturation
of its edge cue, and masks of its quadrangles (used by the tracker when it
learns its model, and by the demo)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fingermouse import likelihood as lk
from fingermouse._kernels import _bilinear_ref
from fingermouse.likelihood import is_colourless, to_ycrcb
from fingermouse.model import apply_state

__all__ = [
    "YCrCbPatch",
    "edge_scale",
    "is_colourless",
    "measure_widths",
    "quad_mask",
    "to_ycrcb",
]


def quad_mask(shape: tuple[int, int], quads: np.ndarray, shrink: float = 1.0) -> np.ndarray:
    """uint8 mask of the (n, 4, 2) quadrangles, each shrunk about its centre."""
    import cv2

    mask = np.zeros(shape, np.uint8)
    for q in quads:
        c = q.mean(axis=0)
        poly = c + (q - c) * shrink
        cv2.fillConvexPoly(mask, np.round(poly).astype(np.int32), 255)
    return mask


def measure_widths(frame: np.ndarray, p: np.ndarray) -> list[float]:
    """Finger widths (px) at mcp, pip, dip and tip, measured on frame 0.

    Across each part's axis, the skin profile of the axis pixels' chroma: the
    width is where the chroma distance from the axis colour crosses a
    threshold. Falls back to proportions of the proximal length when the
    profile is unclear (e.g. the finger over a skin-coloured background).
    """
    length = float(np.linalg.norm(p[1] - p[0]))
    defaults = [r * length for r in (0.40, 0.36, 0.33, 0.30)]
    ycrcb = to_ycrcb(frame).astype(np.float32)
    h, w = frame.shape[:2]
    axis_pts = [p[0] + 0.1 * (p[1] - p[0])] + [(p[i] + p[i + 1]) / 2 for i in range(3)]
    dirs = [p[1] - p[0]] + [p[i + 1] - p[i] for i in range(3)]
    # axis chroma: mean over the middle of each segment
    samples = []
    for i in range(3):
        for f in np.linspace(0.3, 0.7, 5):
            q = p[i] + f * (p[i + 1] - p[i])
            samples.append(ycrcb[int(np.clip(q[1], 0, h - 1)), int(np.clip(q[0], 0, w - 1)), 1:])
    ref = np.median(np.array(samples), axis=0)
    widths = []
    for c, d, default in zip(axis_pts, dirs, defaults, strict=True):
        n = np.array([-d[1], d[0]]) / (np.linalg.norm(d) + 1e-9)
        half = []
        for sgn in (-1, 1):
            r = np.arange(1, int(0.6 * length) + 1)
            q = c + sgn * r[:, None] * n
            inside = (q[:, 0] >= 0) & (q[:, 0] < w) & (q[:, 1] >= 0) & (q[:, 1] < h)
            q = q[inside].astype(int)
            dist = np.linalg.norm(ycrcb[q[:, 1], q[:, 0], 1:] - ref, axis=1)
            out = np.nonzero(dist > 12.0)[0]
            half.append(float(r[out[0]]) if out.size else np.nan)
        width = np.nansum(half) if np.all(np.isfinite(half)) else np.nan
        ok = np.isfinite(width) and 0.5 * default <= width <= 1.6 * default
        widths.append(float(width) if ok else default)
    return widths


def edge_scale(
    feats: lk.Features, states: Sequence[np.ndarray], sample_points: Sequence[lk.PartSamplePoints]
) -> float:
    """Half-saturation of the edge cue: half the median normal gradient on
    the initial quadrangles' sides (so a true edge scores about 2/3)."""
    values = []
    for s, sp in zip(states, sample_points, strict=True):
        pe = apply_state(s, sp.edge_q) - np.array([feats.x0, feats.y0])
        m = s[:4].reshape(2, 2)
        tang = sp.edge_t @ m.T
        nrm = np.stack([-tang[:, 1], tang[:, 0]], 1)
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        g = np.stack(
            [
                _bilinear_ref(feats.gx, pe[:, 0], pe[:, 1]),
                _bilinear_ref(feats.gy, pe[:, 0], pe[:, 1]),
            ],
            1,
        )
        values.append(np.abs(np.sum(g * nrm, axis=1)))
    return float(max(0.5 * np.median(np.concatenate(values)), 2.0))


#: extra border (px) of a frame's converted patch, so that it usually covers
#: the next frame's flow patch as well
_PATCH_SLACK = 16


@dataclass(frozen=True)
class YCrCbPatch:
    """One YCrCb conversion of the part of a frame that covers some rectangles
    (x0, y0, x1, y1), plus a little slack."""

    rect: tuple[int, int, int, int]
    ycrcb: np.ndarray

    @classmethod
    def convert(
        cls,
        frame: np.ndarray,
        rects: Sequence[tuple[int, int, int, int]],
        lum_as_chroma: bool = False,
    ) -> YCrCbPatch:
        h, w = frame.shape[:2]
        x0 = max(min(int(r[0]) for r in rects) - _PATCH_SLACK, 0)
        y0 = max(min(int(r[1]) for r in rects) - _PATCH_SLACK, 0)
        x1 = min(max(int(r[2]) for r in rects) + _PATCH_SLACK, w)
        y1 = min(max(int(r[3]) for r in rects) + _PATCH_SLACK, h)
        rect = (x0, y0, x1, y1)
        return cls(rect, to_ycrcb(frame[rect[1] : y1, rect[0] : x1], lum_as_chroma))

    def covers(self, rect: tuple[int, int, int, int]) -> bool:
        x0, y0, x1, y1 = self.rect
        return rect[0] >= x0 and rect[1] >= y0 and rect[2] <= x1 and rect[3] <= y1

    def crop(self, rect: tuple[int, int, int, int]) -> np.ndarray:
        """The YCrCb pixels of ``rect`` (inside this patch), a view."""
        ox, oy = self.rect[:2]
        return self.ycrcb[rect[1] - oy : rect[3] - oy, rect[0] - ox : rect[2] - ox]

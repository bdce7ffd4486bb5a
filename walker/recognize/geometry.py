"""Geometry of posture recognition: the canonical region of interest every frame
is resampled to, the matching settings, and the placement (torso centre and
standing height) from walker bounding boxes (:mod:`walker.recognize`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "CanonicalFrame",
    "MatchSettings",
    "placement_from_boxes",
]


#: ROI extent around the torso centre, in body heights: x in [-X, X], y in [Y0, Y1].
#: The model walker's extremes over a cycle are x in [-0.31, 0.30] (fastest prior)
#: and y in [-0.33, 0.67] (head top, soles).
ROI_HALF_WIDTH = 0.36
ROI_TOP = 0.37
ROI_BOTTOM = 0.71
#: Walker bounding box height over standing height, and head top to torso
#: centre over standing height, averaged over a cycle of the walking prior.
BOX_HEIGHT_RATIO = 0.984
TOP_TO_TORSO = 0.325


# --------------------------------------------------------------------------- geometry


@dataclass(frozen=True)
class CanonicalFrame:
    """The canonical region of interest that every frame is resampled to.

    Attributes
    ----------
    body_height : float
        Standing height ``H0`` of the walker in ROI pixels.
    width, height : int
        ROI size in pixels.
    centre : (float, float)
        Torso centre ``(x, y)`` in ROI pixels.
    """

    body_height: float
    width: int
    height: int
    centre: tuple[float, float]

    @classmethod
    def for_height(cls, body_height: float = 64.0, margin: int = 6) -> CanonicalFrame:
        """ROI for a canonical body height, with ``margin`` pixels on every side."""
        h0 = float(body_height)
        if not h0 > 8:
            raise ValueError(f"canonical body height must exceed 8 px, got {body_height}")
        w = int(np.ceil(2 * ROI_HALF_WIDTH * h0)) + 2 * margin
        h = int(np.ceil((ROI_TOP + ROI_BOTTOM) * h0)) + 2 * margin
        return cls(h0, w, h, (margin + ROI_HALF_WIDTH * h0, margin + ROI_TOP * h0))

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)``."""
        return (self.width, self.height)

    def affine(self, torso_xy: ArrayLike, body_height_px: float) -> NDArray[np.float64]:
        """``(2, 3)`` affine map frame pixels -> ROI pixels for one frame.

        ``x_roi = s (x - u) + cx`` with ``s = H0 / body_height_px`` and
        ``(u, v) = torso_xy``.
        """
        u, v = (float(c) for c in np.asarray(torso_xy, dtype=float).ravel()[:2])
        s = self.body_height / float(body_height_px)
        cx, cy = self.centre
        return np.array([[s, 0.0, cx - s * u], [0.0, s, cy - s * v]])


@dataclass(frozen=True)
class MatchSettings:
    """Parameters of the edge matching, in canonical ROI pixels where lengths.

    Attributes
    ----------
    truncate : float
        ``tau``: distance at which an edge pixel stops counting (chamfer
        truncation); ``g(d) = max(0, 1 - d / tau)``.
    orient_tol_deg : float
        Phase filter: largest orientation difference (modulo 180 degrees)
        for an edge pixel to count.
    reverse_weight : float
        Weight of the model -> data term in the symmetric score (the data ->
        model term gets ``1 - reverse_weight``).
    max_shift : int
        Translation search range, +- pixels in x and y.
    canny_low, canny_high : float
        Hysteresis thresholds on the Sobel (3x3) gradient magnitude of the
        resampled ROI (largest over colour channels); a sharp step of ``h``
        grey levels gives about ``4 h``.
    blur : float
        Gaussian blur before resampling, in canonical pixels (the frame is
        blurred by ``blur / s`` frame pixels, at least 0.5).
    mask_dilate : int
        When walker masks are given, data edges are kept within this many
        ROI pixels of the mask.
    min_cue_pixels : int
        Fewest disagreement pixels for the half-cycle depth cue to vote.
    min_cue : float
        Smallest ``|cue|`` (grey levels) that decides a frame's half cycle;
        below it the similarity's plain argmax decides.
    """

    truncate: float = 4.0
    orient_tol_deg: float = 20.0
    reverse_weight: float = 0.5
    max_shift: int = 3
    canny_low: float = 60.0
    canny_high: float = 150.0
    blur: float = 0.5
    mask_dilate: int = 3
    min_cue_pixels: int = 8
    min_cue: float = 1.0

    @property
    def orient_tol(self) -> float:
        """Orientation tolerance in radians."""
        return float(np.deg2rad(self.orient_tol_deg))


# --------------------------------------------------------------------------- placement


def placement_from_boxes(
    boxes: ArrayLike, masks: Sequence[NDArray[Any] | None] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Torso centres and body heights from walker bounding boxes.

    The box height is ``0.984 H`` on average over a cycle of the walking
    prior (the stride lowers the head a little) and the torso centre lies
    ``0.325 H`` below the box top. The torso's x is the median column of
    the mask in the torso band when a mask is given, else the box centre
    (arms and legs make that off by a few pixels; the translation search
    of the matching absorbs some of it).

    Parameters
    ----------
    boxes : (N, 4) array_like
        ``(x, y, w, h)`` per frame, frame pixels.
    masks : sequence of ((M, N) bool ndarray or None), optional

    Returns
    -------
    torso : (N, 2) ndarray
        ``(u, v)`` per frame.
    body_height : (N,) ndarray
    """
    b = np.asarray(boxes, dtype=float).reshape(-1, 4)
    heights = b[:, 3] / BOX_HEIGHT_RATIO
    v = b[:, 1] + TOP_TO_TORSO * heights
    u = b[:, 0] + 0.5 * (b[:, 2] - 1)
    if masks is not None:
        for i, m in enumerate(masks):
            if m is None:
                continue
            r0 = int(round(v[i] - 0.15 * heights[i]))
            r1 = int(round(v[i] + 0.10 * heights[i]))
            x0, x1 = int(b[i, 0]), int(b[i, 0] + b[i, 2])
            band = np.asarray(m, dtype=bool)[max(r0, 0) : max(r1, 0), max(x0, 0) : max(x1, 0)]
            cols = np.nonzero(band)[1]
            if cols.size:
                u[i] = max(x0, 0) + float(np.median(cols))
    return np.stack([u, v], axis=1), heights

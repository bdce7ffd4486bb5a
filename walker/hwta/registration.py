"""Frame registration of the HWTA: each frame's walker region resampled to the
canonical scale around the torso centre (:mod:`walker.hwta`)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from walker.recognize import (
    CanonicalFrame,
)

__all__ = [
    "canonical_gray",
]

# --------------------------------------------------------------------------- registration


def canonical_gray(
    frames: Sequence[NDArray[np.uint8]] | NDArray[np.uint8],
    torso: ArrayLike,
    body_height: ArrayLike,
    geometry: CanonicalFrame,
    *,
    blur: float = 0.7,
) -> NDArray[np.float32]:
    """Grey walker regions resampled to the canonical scale (frame registration).

    Frame pixel ``x`` maps to ``s (x - torso) + centre`` with ``s =
    geometry.body_height / body_height`` (:meth:`CanonicalFrame.affine`).

    Parameters
    ----------
    frames : sequence of (M, N) or (M, N, 3) ndarray of uint8
    torso : (N, 2) array_like
        Torso centre per frame, frame pixels.
    body_height : float or (N,) array_like
        Standing height per frame, frame pixels.
    geometry : CanonicalFrame
    blur : float
        Anti-alias Gaussian, canonical pixels (at least 0.5 frame pixels).

    Returns
    -------
    (N, h, w) ndarray of float32
        Grey levels; ROI pixels outside the frame repeat the border.
    """
    n = len(frames)
    tor = np.asarray(torso, dtype=float).reshape(-1, 2)
    hts = np.broadcast_to(np.asarray(body_height, dtype=float), (n,))
    if tor.shape[0] != n:
        raise ValueError(f"{tor.shape[0]} torso centres for {n} frames")
    w, h = geometry.size
    out = np.empty((n, h, w), np.float32)
    corners = np.array([[0, 0, 1], [w, 0, 1], [0, h, 1], [w, h, 1]], float)
    for i in range(n):
        img = np.asarray(frames[i])
        if img.dtype != np.uint8 or img.ndim not in (2, 3):
            raise ValueError(f"frames must be uint8 (M, N) or (M, N, 3), got {img.shape}")
        if not np.isfinite(hts[i]) or hts[i] <= 0:
            raise ValueError(f"body height must be positive, got {hts[i]}")
        a = geometry.affine(tor[i], float(hts[i]))
        sigma = max(blur / a[0, 0], 0.5)
        inv = cv2.invertAffineTransform(a)
        c = corners @ inv.T
        pad = int(np.ceil(3 * sigma)) + 2
        x0 = min(max(int(np.floor(c[:, 0].min())) - pad, 0), img.shape[1] - 1)
        y0 = min(max(int(np.floor(c[:, 1].min())) - pad, 0), img.shape[0] - 1)
        x1 = max(min(int(np.ceil(c[:, 0].max())) + pad, img.shape[1]), x0 + 1)
        y1 = max(min(int(np.ceil(c[:, 1].max())) + pad, img.shape[0]), y0 + 1)
        crop = img[y0:y1, x0:x1]
        if crop.ndim == 3:
            crop = cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY)
        crop = cv2.GaussianBlur(crop.astype(np.float32), (0, 0), sigma)
        a_crop = a.copy()
        a_crop[:, 2] += a[:, :2] @ np.array([x0, y0], float)
        out[i] = cv2.warpAffine(
            crop, a_crop, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
    return out

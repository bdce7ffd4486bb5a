"""The detections' mask images of the head-and-torso pursuit (:mod:`walker.pursuit`):
the blurred silhouettes it registers on low-resolution footage and the trunk mask
(arms and legs opened away) of its template."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from walker.detect import Detection

__all__ = ["silhouette_images", "trunk_mask"]


def silhouette_images(
    detections: Sequence[Detection | None], shape: tuple[int, int], sigma: float = 1.5
) -> list[np.ndarray]:
    """Registration images made of the detections' masks, blurred.

    Parameters
    ----------
    detections : sequence of (Detection or None)
        Per-frame detections.
    shape : (int, int)
        ``(rows, cols)`` of the frames.
    sigma : float
        Gaussian blur, pixels: it gives the outline a gradient to register.

    Returns
    -------
    list of (M, N) ndarray of uint8
        255 inside the walker, 0 outside (all 0 where there is no detection).
    """
    out = []
    # OpenCV's 8-bit Gaussian is bit-exact per pixel: blurring the mask's box with a
    # margin of twice the kernel radius (zeros all round, or the frame's own border)
    # gives the whole frame's blur; beyond the box it is 0
    ksize = int(round(sigma * 8 + 1)) | 1  # OpenCV's kernel size for 8-bit images
    pad = ksize + 1
    for d in detections:
        img = np.zeros(shape, np.uint8)
        out.append(img)
        if d is None:
            continue
        m = np.asarray(d.mask, dtype=bool).view(np.uint8)
        x, y, w, h = cv2.boundingRect(m)
        if w == 0 or h == 0:
            continue
        roi = (
            slice(max(y - pad, 0), min(y + h + pad, shape[0])),
            slice(max(x - pad, 0), min(x + w + pad, shape[1])),
        )
        img[roi] = cv2.GaussianBlur(m[roi] * np.uint8(255), (0, 0), sigma)
    return out


def trunk_mask(mask: np.ndarray, body_height: float, arm_fraction: float = 0.1) -> np.ndarray:
    """Head and trunk of a walker's silhouette: the mask opened to remove arms and legs.

    Parameters
    ----------
    mask : (M, N) ndarray of bool
        The walker's pixels.
    body_height : float
        Height of the walker, pixels.
    arm_fraction : float
        Width of the opening's structuring element as a fraction of
        ``body_height``; parts thinner than this (arms, about 0.06 of the body
        height, and lower legs) are removed, the trunk (about 0.15) and head
        (about 0.12) stay.

    Returns
    -------
    (M, N) ndarray of bool
    """
    k = max(3, int(round(arm_fraction * body_height)) | 1)
    se = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    opened = cv2.morphologyEx(np.asarray(mask, dtype=bool).view(np.uint8), cv2.MORPH_OPEN, se)
    return opened > 0

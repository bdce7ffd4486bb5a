"""Edge features of posture recognition: orientation, distance map (Eq. 5) and
phase map (Eq. 6) of edge images, and the data features of a frame's canonical
ROI (:mod:`walker.recognize`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from walker.recognize.geometry import CanonicalFrame, MatchSettings

__all__ = [
    "DataFeatures",
    "extract_roi",
    "data_features",
    "edge_orientation",
    "distance_phase_maps",
    "edge_features",
]


# --------------------------------------------------------------------------- maps


def edge_orientation(edges: NDArray[Any], sigma: float = 1.0) -> NDArray[np.float32]:
    """Normal orientation of the curves of a binary edge image (structure tensor).

    Parameters
    ----------
    edges : (M, N) ndarray
        Nonzero on edge pixels (e.g. a rendered model edge image).
    sigma : float
        Gaussian scale of the smoothing and of the tensor integration.

    Returns
    -------
    (M, N) ndarray of float32
        Angle in ``[0, pi)`` of the dominant gradient direction (the curve
        normal, as for an image gradient) at every pixel; meaningful on and
        near the edges.
    """
    f = cv2.GaussianBlur((np.asarray(edges) > 0).astype(np.float32), (0, 0), sigma)
    gx = cv2.Sobel(f, cv2.CV_32F, 1, 0)
    gy = cv2.Sobel(f, cv2.CV_32F, 0, 1)
    jxx = cv2.GaussianBlur(gx * gx, (0, 0), sigma)
    jyy = cv2.GaussianBlur(gy * gy, (0, 0), sigma)
    jxy = cv2.GaussianBlur(gx * gy, (0, 0), sigma)
    theta = 0.5 * np.arctan2(2.0 * jxy, jxx - jyy)  # principal eigenvector of J
    return np.mod(theta, np.pi).astype(np.float32)


def distance_phase_maps(
    edges: NDArray[Any], orient: NDArray[Any]
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Distance map (paper Eq. 5) and phase map (Eq. 6) of an edge image.

    Parameters
    ----------
    edges : (M, N) ndarray
        Nonzero on edge pixels.
    orient : (M, N) ndarray
        Edge orientation in radians (only read on edge pixels).

    Returns
    -------
    dist : (M, N) ndarray of float32
        Euclidean distance (``cv2.distanceTransform``, 5x5 mask) from each
        pixel to the nearest edge pixel; ``inf`` everywhere if there is none.
    phase : (M, N) ndarray of float32
        Orientation of that nearest edge pixel, in ``[0, pi)``.
    """
    e = np.asarray(edges) > 0
    if not e.any():
        return np.full(e.shape, np.inf, np.float32), np.zeros(e.shape, np.float32)
    inv = np.where(e, 0, 255).astype(np.uint8)
    dist, lab = cv2.distanceTransformWithLabels(
        inv, cv2.DIST_L2, cv2.DIST_MASK_5, labelType=cv2.DIST_LABEL_PIXEL
    )
    ys, xs = np.nonzero(e)
    lut = np.zeros(int(lab.max()) + 1, np.float32)
    lut[lab[ys, xs]] = np.mod(np.asarray(orient, dtype=np.float32)[ys, xs], np.float32(np.pi))
    return dist.astype(np.float32), lut[lab]


# --------------------------------------------------------------------------- data features


@dataclass(frozen=True)
class DataFeatures:
    """Edges of one data frame in the canonical ROI.

    Attributes
    ----------
    roi : (h, w, C) ndarray of uint8
        The resampled (blurred) frame, C = 1 or 3 channels.
    valid : (h, w) ndarray of bool
        ROI pixels that come from inside the frame.
    edges : (h, w) ndarray of bool
        Canny edges (inside ``valid`` and, if given, near the walker mask).
    orient : (h, w) ndarray of float32
        Gradient orientation in ``[0, pi)`` on the edge pixels (0 elsewhere).
    dist, phase : (h, w) ndarray of float32
        Distance and phase maps of ``edges`` (for the model -> data term).
    xs, ys : (K,) ndarray of int32
        Edge pixels (columns, rows).
    os : (K,) ndarray of float32
        Their orientation.
    affine : (2, 3) ndarray
        Frame -> ROI map.
    """

    roi: NDArray[np.uint8]
    valid: NDArray[np.bool_]
    edges: NDArray[np.bool_]
    orient: NDArray[np.float32]
    dist: NDArray[np.float32]
    phase: NDArray[np.float32]
    xs: NDArray[np.int32]
    ys: NDArray[np.int32]
    os: NDArray[np.float32]
    affine: NDArray[np.float64]


def extract_roi(
    frame: NDArray[np.uint8],
    torso_xy: ArrayLike,
    body_height_px: float,
    geometry: CanonicalFrame,
    *,
    blur: float = 0.5,
) -> tuple[NDArray[np.uint8], NDArray[np.bool_], NDArray[np.float64]]:
    """Resample the walker's ROI of a frame to the canonical scale.

    Parameters
    ----------
    frame : (M, N) or (M, N, C) ndarray of uint8
    torso_xy : (2,) array_like
        Torso centre ``(u, v)`` in frame pixels.
    body_height_px : float
        Walker standing height in frame pixels.
    geometry : CanonicalFrame
    blur : float
        Anti-alias Gaussian, canonical pixels.

    Returns
    -------
    roi : (h, w, C) ndarray of uint8
    valid : (h, w) ndarray of bool
        False where the ROI falls outside the frame.
    affine : (2, 3) ndarray
        Frame -> ROI.
    """
    img = np.asarray(frame)
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise ValueError(f"frame must be (M, N) or (M, N, C) uint8, got {img.shape} {img.dtype}")
    if not np.isfinite(body_height_px) or body_height_px <= 0:
        raise ValueError(f"body height must be positive, got {body_height_px}")
    a = geometry.affine(torso_xy, body_height_px)
    s = a[0, 0]
    sigma = max(blur / s, 0.5)
    # crop the frame region the ROI covers (plus the blur support) before blurring
    w, h = geometry.size
    inv = cv2.invertAffineTransform(a)
    corners = np.array([[0, 0, 1], [w, 0, 1], [0, h, 1], [w, h, 1]], float) @ inv.T
    pad = int(np.ceil(3 * sigma)) + 2
    x0 = max(int(np.floor(corners[:, 0].min())) - pad, 0)
    y0 = max(int(np.floor(corners[:, 1].min())) - pad, 0)
    x1 = min(int(np.ceil(corners[:, 0].max())) + pad, img.shape[1])
    y1 = min(int(np.ceil(corners[:, 1].max())) + pad, img.shape[0])
    n_ch = 1 if img.ndim == 2 else img.shape[2]
    if x1 <= x0 or y1 <= y0:
        return np.zeros((h, w, n_ch), np.uint8), np.zeros((h, w), bool), a
    crop = cv2.GaussianBlur(img[y0:y1, x0:x1], (0, 0), sigma)
    a_crop = a.copy()
    a_crop[:, 2] += a[:, :2] @ np.array([x0, y0], float)
    roi = cv2.warpAffine(crop, a_crop, (w, h), flags=cv2.INTER_LINEAR)
    ones = np.full(crop.shape[:2], 255, np.uint8)
    valid = cv2.warpAffine(ones, a_crop, (w, h), flags=cv2.INTER_NEAREST)
    # edges of the frame border are not walker edges: keep 2 px away from it
    valid = cv2.erode(valid, np.ones((5, 5), np.uint8), borderValue=0) > 0
    if x0 > 0 and y0 > 0 and x1 < img.shape[1] and y1 < img.shape[0]:
        valid[:] = True  # fully inside: the erosion only hit the ROI border
    return roi.reshape(h, w, n_ch), valid, a


def data_features(
    frame: NDArray[np.uint8],
    torso_xy: ArrayLike,
    body_height_px: float,
    geometry: CanonicalFrame,
    settings: MatchSettings | None = None,
    mask: NDArray[Any] | None = None,
) -> DataFeatures:
    """Canny edges, orientation, distance and phase maps of a frame's ROI.

    Parameters
    ----------
    frame : (M, N) or (M, N, C) ndarray of uint8
        Grey or BGR frame.
    torso_xy : (2,) array_like
        Torso centre ``(u, v)``, frame pixels.
    body_height_px : float
        Standing height of the walker in frame pixels.
    geometry : CanonicalFrame
    settings : MatchSettings, optional
    mask : (M, N) ndarray of bool, optional
        Walker pixels (e.g. :class:`walker.detect.Detection` ``mask``): data
        edges are kept only within ``settings.mask_dilate`` ROI pixels of it.

    Returns
    -------
    DataFeatures
    """
    st = settings or MatchSettings()
    roi, valid, a = extract_roi(frame, torso_xy, body_height_px, geometry, blur=st.blur)
    dx = cv2.Sobel(roi, cv2.CV_16S, 1, 0)
    dy = cv2.Sobel(roi, cv2.CV_16S, 0, 1)
    edges = cv2.Canny(dx, dy, st.canny_low, st.canny_high, L2gradient=True) > 0
    keep = valid
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        w, h = geometry.size
        mw = cv2.warpAffine(m.view(np.uint8) * 255, a, (w, h), flags=cv2.INTER_NEAREST)
        k = 2 * int(st.mask_dilate) + 1
        keep = keep & (cv2.dilate(mw, np.ones((k, k), np.uint8)) > 0)
    edges &= keep
    ys, xs = np.nonzero(edges)
    # gradient orientation at the edge pixels (colour: the strongest channel)
    gxs = dx.reshape(roi.shape)[ys, xs].astype(np.float32)
    gys = dy.reshape(roi.shape)[ys, xs].astype(np.float32)
    k = np.argmax(gxs * gxs + gys * gys, axis=1)[:, None]
    gx = np.take_along_axis(gxs, k, axis=1)[:, 0]
    gy = np.take_along_axis(gys, k, axis=1)[:, 0]
    orient = np.zeros(edges.shape, np.float32)
    orient[ys, xs] = np.mod(np.arctan2(gy, gx), np.float32(np.pi))
    dist, phase = distance_phase_maps(edges, orient)
    return DataFeatures(
        roi=roi,
        valid=valid,
        edges=edges,
        orient=orient,
        dist=dist,
        phase=phase,
        xs=xs.astype(np.int32),
        ys=ys.astype(np.int32),
        os=orient[ys, xs],
        affine=a,
    )


def edge_features(
    edges: NDArray[Any],
    orient: NDArray[Any] | None = None,
    roi: NDArray[Any] | None = None,
) -> DataFeatures:
    """Data features from an edge image already in the canonical ROI.

    For matching edge images that did not come from Canny on a frame (e.g.
    a rendered model edge image, or edges from another detector).

    Parameters
    ----------
    edges : (h, w) ndarray
        Nonzero on edge pixels, the size of the bank's ROI.
    orient : (h, w) ndarray, optional
        Edge normal orientation, radians; default :func:`edge_orientation`.
    roi : (h, w) or (h, w, C) ndarray of uint8, optional
        Image for the half-cycle depth cue; default the edge image itself.

    Returns
    -------
    DataFeatures
        With an identity ``affine``.
    """
    e = np.asarray(edges) > 0
    o = edge_orientation(e) if orient is None else np.asarray(orient, dtype=np.float32)
    o = np.where(e, np.mod(o, np.float32(np.pi)), 0).astype(np.float32)
    img = (e * 255).astype(np.uint8) if roi is None else np.asarray(roi, dtype=np.uint8)
    img = img.reshape(e.shape[0], e.shape[1], -1)
    dist, phase = distance_phase_maps(e, o)
    ys, xs = np.nonzero(e)
    return DataFeatures(
        roi=img,
        valid=np.ones(e.shape, bool),
        edges=e,
        orient=o,
        dist=dist,
        phase=phase,
        xs=xs.astype(np.int32),
        ys=ys.astype(np.int32),
        os=o[ys, xs],
        affine=np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    )

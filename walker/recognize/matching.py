"""Posture recognition of the Cheng & Moura (1999) walker capture.

For every frame the walker's edges are matched against edge images of the
synthesized model walker rendered at a set of candidate poses ``p`` in
``[0, 1)`` (one gait cycle of the walking prior, :mod:`walker.gait`):

1. The walker's region of interest (ROI) is resampled to a *canonical* scale
   (body height ``H0`` pixels, torso centre at a fixed ROI point) from the
   torso centre and body height of the pursuit stage; colour Canny edges and
   their gradient orientation are taken there (:func:`data_features`).
2. For each candidate pose the model's edge image, its distance map (paper
   Eq. 5: distance to the nearest model edge) and phase map (Eq. 6: edge
   orientation at the nearest model edge) are precomputed once per body
   shape and walking direction (:class:`ModelBank`).
3. The similarity (Eq. 8) is a symmetric, phase filtered, truncated chamfer
   score: data edges count only where their orientation agrees with the
   model's phase map (modulo pi), and model edges only where theirs agrees
   with the data's phase map (:func:`edge_similarity` is one direction).
   Each pose is aligned by a small local search over translation and scale
   (:func:`walker._kernels.align_poses`); the best pose of a frame is the
   argmax over poses (Eq. 7).
4. Pose is linear in frame number, ``p_n = (n - n0) / T mod 1`` (Eq. 9);
   :func:`fit_pose_line` fits it robustly with the wrap at 1 handled by a
   circular periodogram and inlier least squares.

Half-cycle ambiguity: in a side view the near and far limbs are alike, so
poses ``p`` and ``p + 0.5`` have (nearly) the same edges -- the silhouettes
are identical and only which limb occludes which differs. Edges decide the
pose modulo 0.5 well; the half cycle is decided by a depth cue
(:func:`half_cycle_cue`): where the two hypotheses disagree about which
limb is visible (a leg crossing the other, an arm over the torso), the data
should look like the part that hypothesis puts in front. See
``docs/walker_recognition.md``.

Conventions: images ``[row, col]``; points ``(x, y)`` pixels with the origin
at the centre of the top-left pixel; sizes ``(width, height)`` as in
:mod:`walker.render`; poses in cycles, ``p = 0`` near heel strike.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from walker import _kernels
from walker.body import PART_NAMES, WINTER, BodyShape, Pose, Proportions
from walker.gait import WalkingModel
from walker.render import edges_from_labels, render_part_masks

__all__ = [
    "CanonicalFrame",
    "MatchSettings",
    "ModelBank",
    "model_bank",
    "DataFeatures",
    "extract_roi",
    "data_features",
    "edge_orientation",
    "distance_phase_maps",
    "edge_similarity",
    "pose_similarity",
    "edge_features",
    "match_features",
    "half_cycle_cue",
    "placement_from_boxes",
    "RecognitionResult",
    "recognize_poses",
    "LineFit",
    "fit_pose_line",
    "resolve_half_cycle",
    "recognition_angles",
    "WalkRecognition",
    "recognize_walk",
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


# --------------------------------------------------------------------------- model bank


_PHYS_SWAP = np.arange(len(PART_NAMES) + 1, dtype=np.uint8)
for _i, _n in enumerate(PART_NAMES):
    if _n.endswith("_near"):
        _j = PART_NAMES.index(_n[: -len("near")] + "far")
        _PHYS_SWAP[_i + 1], _PHYS_SWAP[_j + 1] = _j + 1, _i + 1


@dataclass(frozen=True, eq=False)
class ModelBank:
    """Model walker edge images, distance and phase maps at the candidate poses.

    Everything is rendered in the canonical ROI (:class:`CanonicalFrame`),
    the model's torso centre at the ROI's ``centre``, for each scale in
    ``scales`` (relative to the canonical height) and each pose.

    Attributes
    ----------
    model_name : str
        Walking model the angles come from.
    direction : {+1, -1}
        Walking direction (+1: right).
    geometry : CanonicalFrame
    poses : (P,) ndarray
        Candidate poses ``k / P``, ``P`` even.
    scales : (S,) ndarray
        Scale factors of the model, ascending; one of them is 1.
    angles : (P, 12) ndarray
        Model angles at the candidate poses, degrees.
    dist, phase : (S, P, h, w) ndarray of float32
        Distance map (Eq. 5) and phase map (Eq. 6) of each model edge image.
    labels : (S, P, h, w) ndarray of uint8
        Part labels (:func:`walker.render.render_part_masks`).
    edge_x, edge_y : (E,) ndarray of int32
        Model edge pixels of all (scale, pose) pairs, concatenated row-major.
    edge_o : (E,) ndarray of float32
        Their orientation (structure tensor of the edge image), ``[0, pi)``.
    offsets : (S * P + 1,) ndarray of int64
        Pair ``(s, p)`` owns ``edge_*[offsets[s*P + p] : offsets[s*P + p + 1]]``.
    reach : (h, w) ndarray of float32
        Distance to the nearest edge of any candidate (data edges farther than
        the truncation plus the search range score 0 for every candidate and
        are skipped by the matching).
    """

    model_name: str
    direction: int
    geometry: CanonicalFrame
    poses: NDArray[np.float64]
    scales: NDArray[np.float64]
    angles: NDArray[np.float64]
    dist: NDArray[np.float32] = field(repr=False)
    phase: NDArray[np.float32] = field(repr=False)
    labels: NDArray[np.uint8] = field(repr=False)
    edge_x: NDArray[np.int32] = field(repr=False)
    edge_y: NDArray[np.int32] = field(repr=False)
    edge_o: NDArray[np.float32] = field(repr=False)
    offsets: NDArray[np.int64] = field(repr=False)
    reach: NDArray[np.float32] = field(repr=False)

    @property
    def n_poses(self) -> int:
        """P."""
        return int(self.poses.size)

    @property
    def unit_scale_index(self) -> int:
        """Index of scale 1 in :attr:`scales`."""
        return int(np.argmin(np.abs(self.scales - 1.0)))

    def edge_image(self, pose_index: int, scale_index: int | None = None) -> NDArray[np.uint8]:
        """Model edge image ``(h, w)`` uint8 (255 on edges) of one candidate."""
        s = self.unit_scale_index if scale_index is None else int(scale_index)
        k = s * self.n_poses + int(pose_index)
        a, b = self.offsets[k], self.offsets[k + 1]
        out = np.zeros((self.geometry.height, self.geometry.width), np.uint8)
        out[self.edge_y[a:b], self.edge_x[a:b]] = 255
        return out

    @classmethod
    def build(
        cls,
        model: WalkingModel,
        direction: int,
        *,
        n_poses: int = 48,
        scales: Sequence[float] = (0.95, 1.0, 1.05),
        canonical_height: float = 64.0,
        margin: int = 6,
        proportions: Proportions = WINTER,
    ) -> ModelBank:
        """Render the bank (about 0.1 s for 48 poses x 3 scales).

        Parameters
        ----------
        model : WalkingModel
            Source of the candidate postures (``model.angles(k / n_poses)``).
        direction : {+1, -1}
        n_poses : int
            Candidate poses per cycle; must be even (pose pairs ``p``,
            ``p + 0.5`` are compared for the half-cycle cue).
        scales : sequence of float
            Model scales relative to the canonical height; must include 1.
        canonical_height : float
            ``H0``, the body height the ROI is resampled to.
        margin : int
            ROI margin in pixels.
        proportions : Proportions
            Body proportions of the model walker.
        """
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {direction}")
        if n_poses < 4 or n_poses % 2:
            raise ValueError(f"n_poses must be an even number >= 4, got {n_poses}")
        sc = np.sort(np.asarray(scales, dtype=float).ravel())
        if sc.size == 0 or np.min(np.abs(sc - 1.0)) > 1e-9 or np.any(sc <= 0):
            raise ValueError(f"scales must be positive and include 1.0, got {scales}")
        geo = CanonicalFrame.for_height(canonical_height, margin)
        poses = np.arange(n_poses) / n_poses
        angles = model.angles(poses)
        n_s = sc.size
        shape_hw = (n_s, n_poses, geo.height, geo.width)
        dist = np.empty(shape_hw, np.float32)
        phase = np.empty(shape_hw, np.float32)
        labels = np.empty(shape_hw, np.uint8)
        xs, ys, os_, counts = [], [], [], [0]
        cx, cy = geo.centre
        for si, s in enumerate(sc):
            shape = BodyShape(geo.body_height * float(s), proportions)
            for j in range(n_poses):
                lab = render_part_masks(shape, Pose(cx, cy, angles[j]), direction, geo.size)
                edges = edges_from_labels(lab)
                orient = edge_orientation(edges)
                dist[si, j], phase[si, j] = distance_phase_maps(edges, orient)
                labels[si, j] = lab
                ey, ex = np.nonzero(edges)
                xs.append(ex.astype(np.int32))
                ys.append(ey.astype(np.int32))
                os_.append(orient[ey, ex])
                counts.append(ex.size)
        return cls(
            model_name=model.name,
            direction=int(direction),
            geometry=geo,
            poses=poses,
            scales=sc,
            angles=angles,
            dist=dist,
            phase=phase,
            labels=labels,
            edge_x=np.concatenate(xs),
            edge_y=np.concatenate(ys),
            edge_o=np.concatenate(os_).astype(np.float32),
            offsets=np.cumsum(counts).astype(np.int64),
            reach=dist.min(axis=(0, 1)),
        )


_BANK_CACHE: dict[tuple[Any, ...], ModelBank] = {}


def model_bank(
    model: WalkingModel | str = "cgm23",
    direction: int = 1,
    *,
    n_poses: int = 48,
    scales: Sequence[float] = (0.95, 1.0, 1.05),
    canonical_height: float = 64.0,
    margin: int = 6,
    proportions: Proportions = WINTER,
) -> ModelBank:
    """A cached :meth:`ModelBank.build` (one bank per model, direction and settings).

    ``model`` may be a :class:`WalkingModel` or a model name for
    :meth:`WalkingModel.load`. The cache key uses the model's name, so two
    different models must not share a name.
    """
    wm = WalkingModel.load(model) if isinstance(model, str) else model
    key = (
        wm.name,
        wm.far_offset,
        int(direction),
        int(n_poses),
        tuple(float(s) for s in scales),
        float(canonical_height),
        int(margin),
        proportions,
    )
    bank = _BANK_CACHE.get(key)
    if bank is None:
        bank = ModelBank.build(
            wm,
            direction,
            n_poses=n_poses,
            scales=scales,
            canonical_height=canonical_height,
            margin=margin,
            proportions=proportions,
        )
        _BANK_CACHE[key] = bank
    return bank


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


# --------------------------------------------------------------------------- similarity


def edge_similarity(
    data_edges: NDArray[Any],
    data_orient: NDArray[Any],
    dist_map: NDArray[Any],
    phase_map: NDArray[Any],
    *,
    offset: tuple[int, int] = (0, 0),
    truncate: float = 4.0,
    orient_tol: float = np.pi / 6,
) -> float:
    """Directed phase-filtered chamfer similarity (one direction of paper Eq. 8).

    ``mean_i g_i`` over the edge pixels ``i`` of ``data_edges``, with
    ``g_i = max(0, 1 - d_i / truncate)`` if the orientation of pixel ``i``
    agrees with ``phase_map`` there within ``orient_tol`` (modulo pi), else
    0; ``d_i = dist_map`` there. 1 when every edge pixel lies on an equally
    oriented edge of the map, 0 when none is within ``truncate``.

    Parameters
    ----------
    data_edges : (M, N) ndarray
        Nonzero on the edge pixels to score.
    data_orient : (M, N) ndarray
        Their orientation, radians.
    dist_map, phase_map : (M2, N2) ndarray
        Distance map (Eq. 5) and phase map (Eq. 6) of the other edge image,
        e.g. from :func:`distance_phase_maps`.
    offset : (int, int)
        ``(tx, ty)``: edge pixel ``(x, y)`` is looked up at ``(x + tx, y + ty)``
        in the maps; pixels that fall outside count 0.
    truncate : float
        ``tau``, pixels.
    orient_tol : float
        Radians.

    Returns
    -------
    float
        In ``[0, 1]``; 0 when there are no edge pixels.

    Examples
    --------
    >>> e = np.zeros((20, 20), np.uint8); e[5:15, 10] = 255
    >>> o = np.zeros((20, 20), np.float32)  # gradient along x: a vertical edge
    >>> d, ph = distance_phase_maps(e, o)
    >>> edge_similarity(e, o, d, ph)
    1.0
    >>> round(edge_similarity(e, o, d, ph, offset=(2, 0)), 3)  # 2 px off: 1 - 2/4
    0.5
    """
    ys, xs = np.nonzero(np.asarray(data_edges))
    os_ = np.asarray(data_orient, dtype=np.float32)[ys, xs]
    return _kernels._directed_ref(
        xs,
        ys,
        os_,
        int(offset[0]),
        int(offset[1]),
        np.asarray(dist_map, dtype=np.float32),
        np.asarray(phase_map, dtype=np.float32),
        1.0 / float(truncate),
        float(orient_tol),
        xs.size,
    )


def pose_similarity(
    features: DataFeatures,
    bank: ModelBank,
    pose_index: int,
    scale_index: int | None = None,
    offset: tuple[int, int] = (0, 0),
    settings: MatchSettings | None = None,
) -> float:
    """Symmetric similarity (Eq. 8) of one frame and one candidate.

    ``(1 - w) * edge_similarity(data -> model) + w * edge_similarity(model ->
    data)`` with ``w = settings.reverse_weight``, the model shifted by
    ``offset = (tx, ty)`` canonical pixels.
    """
    st = settings or MatchSettings()
    s = bank.unit_scale_index if scale_index is None else int(scale_index)
    return float(
        _kernels.candidate_score(
            *_kernel_args(features, bank, st),
            s,
            int(pose_index),
            int(offset[0]),
            int(offset[1]),
            1.0 / st.truncate,
            st.orient_tol,
            st.reverse_weight,
        )
    )


def _kernel_args(features: DataFeatures, bank: ModelBank, st: MatchSettings) -> tuple[Any, ...]:
    # data edges beyond every candidate's reach (truncation + largest shift,
    # 1.5 px slack for the 5x5 distance transform) score 0: skip them, but
    # keep them in the forward term's denominator
    lim = st.truncate + np.sqrt(2.0) * st.max_shift + 1.5
    near = bank.reach[features.ys, features.xs] <= lim
    return (
        features.xs[near],
        features.ys[near],
        features.os[near],
        int(features.xs.size),
        features.dist,
        features.phase,
        bank.dist,
        bank.phase,
        bank.edge_x,
        bank.edge_y,
        bank.edge_o,
        bank.offsets,
    )


# --------------------------------------------------------------------------- half-cycle cue


def _shifted(labels: NDArray[np.uint8], tx: int, ty: int) -> NDArray[np.uint8]:
    """``out[y, x] = labels[y - ty, x - tx]`` (model moved by ``(tx, ty)``), 0 outside."""
    out = np.zeros_like(labels)
    h, w = labels.shape
    ys, yd = (slice(0, h - ty), slice(ty, h)) if ty >= 0 else (slice(-ty, h), slice(0, h + ty))
    xs, xd = (slice(0, w - tx), slice(tx, w)) if tx >= 0 else (slice(-tx, w), slice(0, w + tx))
    out[yd, xd] = labels[ys, xs]
    return out


def half_cycle_cue(
    roi: NDArray[Any],
    labels_a: NDArray[np.uint8],
    labels_b: NDArray[np.uint8],
    valid: NDArray[np.bool_] | None = None,
    min_pixels: int = 8,
) -> tuple[float, int]:
    """Depth cue between two poses half a cycle apart: which limb is in front?

    Poses ``a`` and ``b = a + 0.5`` put the limbs at the same places but swap
    near and far, so they disagree only about *which* limb is visible where
    two overlap (a leg over the other leg, an arm over the torso). Each part
    at each place has a reference colour, the mean over the pixels where
    both hypotheses agree that this physical part is visible; on the pixels
    where they disagree, the data should look like the part the true
    hypothesis puts in front.

    Parameters
    ----------
    roi : (h, w) or (h, w, C) ndarray
        The data frame in the ROI.
    labels_a, labels_b : (h, w) ndarray of uint8
        Part labels of the two hypotheses, aligned with ``roi``.
    valid : (h, w) ndarray of bool, optional
        Pixels to use.
    min_pixels : int
        Fewest disagreement pixels (and reference pixels per part) to decide.

    Returns
    -------
    cue : float
        Mean over disagreement pixels of ``|c - ref_b| - |c - ref_a|`` (L1
        over channels divided by their number, grey levels): positive
        favours ``a``, negative ``b``; 0 when undecidable.
    n_pixels : int
        Disagreement pixels used.
    """
    c = np.asarray(roi, dtype=np.float32)
    c = c.reshape(c.shape[0] * c.shape[1], -1)
    a = labels_a.ravel()
    b = _PHYS_SWAP[labels_b].ravel()  # b's near limb stands where a's far limb is
    use = (a > 0) & (b > 0)
    if valid is not None:
        use &= np.asarray(valid, dtype=bool).ravel()
    n_lab = len(PART_NAMES) + 1
    agree = use & (a == b)
    cnt = np.bincount(a[agree], minlength=n_lab).astype(np.float64)
    ref = np.stack(
        [np.bincount(a[agree], weights=c[agree, k], minlength=n_lab) for k in range(c.shape[1])],
        axis=1,
    ).astype(np.float64)  # bincount gives int64 when no pixel agrees (issue 17 crash)
    ok_ref = cnt >= min_pixels
    ref /= np.maximum(cnt, 1.0)[:, None]
    dis = use & (a != b)
    dis &= ok_ref[a] & ok_ref[b]
    n = int(dis.sum())
    if n < min_pixels:
        return 0.0, n
    cd = c[dis]
    da = np.abs(cd - ref[a[dis]]).mean(axis=1)
    db = np.abs(cd - ref[b[dis]]).mean(axis=1)
    return float(np.mean(db - da)), n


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


# --------------------------------------------------------------------------- per-frame recognition


@dataclass(frozen=True)
class RecognitionResult:
    """Per-frame posture recognition (paper Eqs. 5-8).

    Attributes
    ----------
    poses : (P,) ndarray
        Candidate poses.
    similarity : (N, P) ndarray
        Eq. 8 score of every candidate pose, each at its best alignment.
    best_pose : (N,) ndarray
        Recognised pose per frame: the half-folded argmax ``pose_half`` or
        ``pose_half + 0.5``, as the depth cue says (the plain argmax of
        ``similarity`` where the cue cannot decide).
    best_pose_edges : (N,) ndarray
        Plain argmax of ``similarity`` over all poses (Eq. 7).
    pose_half : (N,) ndarray
        Argmax in ``[0, 0.5)`` of ``max(sim(p), sim(p + 0.5))``: the pose
        modulo half a cycle.
    half_cycle_cue : (N,) ndarray
        :func:`half_cycle_cue` of ``pose_half`` against ``pose_half + 0.5``
        (positive: ``pose_half``), grey levels; 0 if undecidable.
    half_peak : (N,) ndarray
        Best half-folded similarity of the frame.
    confidence : (N,) ndarray
        Peak prominence: ``(max - median) / max`` of the half-folded
        similarity, 0 for frames without edges (line-fit weights).
    scale, offset : (N,) and (N, 2) ndarrays
        Alignment of the best pose: model scale factor and offset
        ``(tx, ty)`` in frame pixels.
    n_edges : (N,) ndarray of int
        Data edge pixels used per frame.
    seconds : float
        Wall time of the matching, all frames (excluding the bank).
    """

    poses: NDArray[np.float64]
    similarity: NDArray[np.float64]
    best_pose: NDArray[np.float64]
    best_pose_edges: NDArray[np.float64]
    pose_half: NDArray[np.float64]
    half_cycle_cue: NDArray[np.float64]
    half_peak: NDArray[np.float64]
    confidence: NDArray[np.float64]
    scale: NDArray[np.float64]
    offset: NDArray[np.float64]
    n_edges: NDArray[np.int64]
    seconds: float

    @property
    def ms_per_frame(self) -> float:
        """Matching time per frame, milliseconds."""
        n = max(int(self.best_pose.size), 1)
        return 1000.0 * self.seconds / n


def _resolve_bank(
    model: WalkingModel | str | ModelBank, direction: int, bank: ModelBank | None
) -> ModelBank:
    if bank is not None:
        if bank.direction != direction:
            raise ValueError(f"bank is for direction {bank.direction}, not {direction}")
        return bank
    if isinstance(model, ModelBank):
        if model.direction != direction:
            raise ValueError(f"bank is for direction {model.direction}, not {direction}")
        return model
    return model_bank(model, direction)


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


def match_features(
    features: DataFeatures, bank: ModelBank, settings: MatchSettings | None = None
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Similarity of one frame to every candidate pose, each at its best alignment.

    Parameters
    ----------
    features : DataFeatures
    bank : ModelBank
    settings : MatchSettings, optional

    Returns
    -------
    similarity : (P,) ndarray
        Eq. 8 score per pose (:func:`pose_similarity` at the best alignment).
    scale_index, tx, ty : (P,) ndarrays of int64
        The alignment: index into ``bank.scales`` and model offset in
        canonical pixels (see :func:`walker._kernels.align_poses`).
    """
    st = settings or MatchSettings()
    if features.edges.shape != (bank.geometry.height, bank.geometry.width):
        raise ValueError(f"features of shape {features.edges.shape} do not fit the bank's ROI")
    return _kernels.align_poses(
        *_kernel_args(features, bank, st),
        bank.unit_scale_index,
        int(st.max_shift),
        1.0 / st.truncate,
        st.orient_tol,
        st.reverse_weight,
    )


def recognize_poses(
    frames: Sequence[NDArray[np.uint8]] | NDArray[np.uint8],
    torso: ArrayLike,
    body_height: ArrayLike,
    direction: int,
    model: WalkingModel | str | ModelBank = "cgm23",
    *,
    bank: ModelBank | None = None,
    masks: Sequence[NDArray[Any] | None] | None = None,
    settings: MatchSettings | None = None,
) -> RecognitionResult:
    """Best model pose of every frame by edge distance/phase map matching.

    Per frame: :func:`data_features` (Canny in the resampled ROI),
    :func:`match_features` (similarity curve), the half-folded argmax
    (pose modulo 0.5), and :func:`half_cycle_cue` between that pose and the
    pose half a cycle away. Where ``|cue| < settings.min_cue`` the plain
    argmax of the similarity decides the half cycle.

    Parameters
    ----------
    frames : sequence of (M, N) or (M, N, 3) ndarray of uint8
        Grey or BGR frames (colour gives better edges and depth cue); edge
        images (0/255) work too, but carry no depth cue.
    torso : (N, 2) array_like
        Torso centre ``(u, v)`` per frame, frame pixels (e.g. from
        :func:`walker.pursuit.track_head_torso`, or
        :func:`placement_from_boxes`).
    body_height : float or (N,) array_like
        Walker standing height per frame, frame pixels.
    direction : {+1, -1}
        Walking direction.
    model : WalkingModel, str or ModelBank
        The walking prior (or a prepared bank); banks are cached.
    bank : ModelBank, optional
        Overrides ``model``.
    masks : sequence of ((M, N) bool ndarray or None), optional
        Walker masks per frame: restrict the data edges to the walker.
    settings : MatchSettings, optional

    Returns
    -------
    RecognitionResult
    """
    st = settings or MatchSettings()
    bk = _resolve_bank(model, direction, bank)
    n = len(frames)
    tor = np.asarray(torso, dtype=float).reshape(-1, 2)
    hts = np.broadcast_to(np.asarray(body_height, dtype=float), (n,))
    if tor.shape[0] != n:
        raise ValueError(f"{tor.shape[0]} torso centres for {n} frames")
    if masks is not None and len(masks) != n:
        raise ValueError(f"{len(masks)} masks for {n} frames")
    acc = _Accumulator(n, bk)
    t0 = time.perf_counter()
    for i in range(n):
        m = None if masks is None else masks[i]
        feat = data_features(frames[i], tor[i], float(hts[i]), bk.geometry, st, m)
        acc.add(i, feat, bk, st)
    return acc.result(time.perf_counter() - t0)


class _Accumulator:
    """Per-frame decisions of :func:`recognize_poses`, collected into arrays."""

    def __init__(self, n: int, bank: ModelBank) -> None:
        p = bank.n_poses
        self.sim = np.zeros((n, p))
        self.best = np.zeros(n)
        self.best_e = np.zeros(n)
        self.p_half = np.zeros(n)
        self.cue = np.zeros(n)
        self.peak = np.zeros(n)
        self.conf = np.zeros(n)
        self.scale = np.ones(n)
        self.offset = np.zeros((n, 2))
        self.n_edges = np.zeros(n, dtype=np.int64)
        self.poses = bank.poses.copy()

    def add(self, i: int, feat: DataFeatures, bk: ModelBank, st: MatchSettings) -> None:
        half = bk.n_poses // 2
        sim, si, tx, ty = match_features(feat, bk, st)
        self.sim[i] = sim
        self.n_edges[i] = feat.xs.size
        folded = np.maximum(sim[:half], sim[half:])  # pose modulo half a cycle
        k = int(np.argmax(folded))
        j = int(np.argmax(sim))
        jk = k if sim[k] >= sim[k + half] else k + half
        self.p_half[i] = bk.poses[k]
        self.best_e[i] = bk.poses[j]
        self.peak[i] = folded[k]
        self.conf[i] = (folded[k] - np.median(folded)) / folded[k] if folded[k] > 0 else 0.0
        # depth cue between pose k and k + P/2, at the better one's alignment
        sj, tj = int(si[jk]), (int(tx[jk]), int(ty[jk]))
        la = _shifted(bk.labels[sj, k], *tj)
        lb = _shifted(bk.labels[sj, k + half], *tj)
        cue, _ = half_cycle_cue(feat.roi, la, lb, feat.valid, st.min_cue_pixels)
        self.cue[i] = cue
        if abs(cue) >= st.min_cue:
            self.best[i] = bk.poses[k] if cue > 0 else bk.poses[k + half]
        else:
            self.best[i] = bk.poses[jk]
        self.scale[i] = bk.scales[sj]
        self.offset[i] = np.array(tj, float) / feat.affine[0, 0]

    def result(self, seconds: float) -> RecognitionResult:
        return RecognitionResult(
            poses=self.poses,
            similarity=self.sim,
            best_pose=self.best,
            best_pose_edges=self.best_e,
            pose_half=self.p_half,
            half_cycle_cue=self.cue,
            half_peak=self.peak,
            confidence=self.conf,
            scale=self.scale,
            offset=self.offset,
            n_edges=self.n_edges,
            seconds=seconds,
        )


# --------------------------------------------------------------------------- line fit (Eq. 9)


def _wrap(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Wrap to ``[-0.5, 0.5)`` cycles."""
    return (np.asarray(x) + 0.5) % 1.0 - 0.5


@dataclass(frozen=True)
class LineFit:
    """Pose linear in frame number (paper Eq. 9): ``p_n = phase + n / period mod 1``.

    Equivalently ``p_n = (n - n0) / period mod 1`` with ``n0 = -phase *
    period``.

    Attributes
    ----------
    period_frames : float
        ``T``, frames per walking cycle.
    phase : float
        Pose at frame 0, in ``[0, 1)``.
    inliers : (N,) ndarray of bool
        Frames whose pose is within the inlier tolerance of the line
        (modulo half a cycle when fitted with ``half_cycle=True``).
    residuals : (N,) ndarray
        Pose minus line pose, wrapped to ``[-0.5, 0.5)`` (to ``[-0.25,
        0.25)`` when fitted with ``half_cycle=True``).
    support : float
        Weighted fraction of frames that are inliers.
    half_cycle : bool
        Fitted modulo half a cycle.
    half_cycle_margin : float
        Evidence for the chosen half cycle over the other, in ``[-1, 1]``
        (1: every piece of evidence agrees; about 0: undecided); ``nan`` if
        not applicable.
    half_cycle_source : str
        What chose the half cycle: ``""`` (not fitted modulo 0.5),
        ``"poses"`` (vote of the per-frame poses, :func:`fit_pose_line`),
        ``"depth cue"`` or ``"edges"`` (:func:`resolve_half_cycle`), or
        ``"none"`` (no evidence either way).
    """

    period_frames: float
    phase: float
    inliers: NDArray[np.bool_] = field(repr=False)
    residuals: NDArray[np.float64] = field(repr=False)
    support: float = 1.0
    half_cycle: bool = False
    half_cycle_margin: float = float("nan")
    half_cycle_source: str = ""

    @property
    def n0(self) -> float:
        """Frame (possibly negative) where the line pose is 0."""
        return -self.phase * self.period_frames

    def pose_at(self, frame_numbers: ArrayLike) -> NDArray[np.float64]:
        """Line pose ``(M,)`` in ``[0, 1)`` at frame numbers ``(M,)``."""
        n = np.asarray(frame_numbers, dtype=float)
        return np.mod(self.phase + n / self.period_frames, 1.0)

    def flipped(self) -> LineFit:
        """The same line half a cycle later (near and far swapped).

        ``inliers`` and ``residuals`` are kept: they are meant for fits
        modulo half a cycle, which the flip does not change.
        """
        return replace(
            self, phase=float((self.phase + 0.5) % 1.0), half_cycle_margin=-self.half_cycle_margin
        )

    def _events(self, offset: float, n_frames: int) -> list[int]:
        t = self.period_frames
        first = self.n0 + offset * t
        k0 = int(np.ceil((-0.5 - first) / t))
        out = []
        k = k0
        while first + k * t < n_frames - 0.5:
            out.append(int(np.rint(first + k * t)))
            k += 1
        return sorted(set(out))

    def anchor_frames(self, n_frames: int) -> list[int]:
        """Frames nearest to where the line pose wraps through 0 (near heel strike)."""
        return self._events(0.0, n_frames)

    def complement_anchor_frames(self, n_frames: int) -> list[int]:
        """Frames nearest to where the line pose passes 0.5."""
        return self._events(0.5, n_frames)


def _irls_line(
    n: NDArray[np.float64],
    q: NDArray[np.float64],
    w: NDArray[np.float64],
    freq: float,
    phi: float,
    tol: float,
    max_iter: int,
) -> tuple[float, float, NDArray[np.bool_], float]:
    """Least squares on the inliers of ``q ~ phi + freq * n (mod 1)``, iterated."""
    inl = np.zeros(n.size, dtype=bool)
    for _ in range(max_iter):
        r = _wrap(q - phi - freq * n)
        new = (np.abs(r) < tol) & (w > 0)
        if new.sum() < 2:
            break
        if np.array_equal(new, inl):
            break
        inl = new
        y = phi + freq * n[inl] + r[inl]  # unwrapped onto the current line
        sw = np.sqrt(w[inl])
        design = np.stack([np.ones(inl.sum()), n[inl]], axis=1) * sw[:, None]
        coef, *_ = np.linalg.lstsq(design, y * sw, rcond=None)
        phi, freq = float(coef[0]), float(coef[1])
    r = _wrap(q - phi - freq * n)
    inl = (np.abs(r) < tol) & (w > 0)
    # Tukey-like support: inlier weight, discounted by the residual
    score = float(np.sum(w[inl] * (1.0 - (r[inl] / tol) ** 2)))
    return freq, phi % 1.0, inl, score


def fit_pose_line(
    frame_numbers: ArrayLike,
    poses: ArrayLike,
    weights: ArrayLike | None = None,
    *,
    half_cycle: bool = False,
    period_range: tuple[float, float] = (8.0, 120.0),
    inlier_tol: float = 0.06,
    n_candidates: int = 5,
    max_iter: int = 20,
) -> LineFit:
    """Robust fit of ``p_n = phase + n / T (mod 1)`` to per-frame poses (Eq. 9).

    The wrap of the pose at 1 is handled by a circular periodogram: for
    frequencies ``f = 1 / T`` on a grid over ``period_range``,
    ``|sum_n w_n exp(2 pi i (p_n - f n))|`` measures how well a line of
    slope ``f`` explains the poses, and its argument gives the phase. The
    best few peaks are refined by iterated least squares on their inliers
    (frames within ``inlier_tol`` of the line, circularly), with the
    residuals unwrapped onto the line; the candidate with the largest
    weighted support wins.

    With ``half_cycle=True`` the poses are taken modulo 0.5 (the side-view
    ambiguity: ``p`` and ``p + 0.5`` look alike), i.e. the line is fitted to
    ``2 p mod 1``; the half cycle is then chosen by the weighted vote of the
    inliers' own poses (``half_cycle_margin``); refine it with
    :func:`resolve_half_cycle` when a depth cue is available.

    Parameters
    ----------
    frame_numbers : (N,) array_like
    poses : (N,) array_like
        Poses in cycles (any real values; taken modulo 1).
    weights : (N,) array_like, optional
        Non-negative confidence per frame (default 1); 0 drops a frame.
    half_cycle : bool
    period_range : (float, float)
        Smallest and largest period considered, frames (the smallest must
        exceed 2 frames, 4 with ``half_cycle``).
    inlier_tol : float
        Inlier tolerance, cycles.
    n_candidates : int
        Periodogram peaks refined.
    max_iter : int
        Least-squares iterations per candidate.

    Returns
    -------
    LineFit

    Examples
    --------
    >>> n = np.arange(100)
    >>> fit = fit_pose_line(n, (0.3 + n / 31.0) % 1)
    >>> round(fit.period_frames, 6), round(fit.phase, 6)
    (31.0, 0.3)
    """
    nn = np.asarray(frame_numbers, dtype=float).ravel()
    p = np.asarray(poses, dtype=float).ravel()
    if nn.shape != p.shape:
        raise ValueError("frame_numbers and poses must have the same length")
    w = np.ones_like(p) if weights is None else np.asarray(weights, dtype=float).ravel()
    if w.shape != p.shape or np.any(w < 0) or not np.all(np.isfinite(w)):
        raise ValueError("weights must be finite, non-negative, one per frame")
    good = np.isfinite(p) & np.isfinite(nn)
    w = np.where(good, w, 0.0)
    p = np.where(good, p, 0.0)
    if np.count_nonzero(w) < 3:
        raise ValueError("need at least 3 frames with positive weight")
    m = 2.0 if half_cycle else 1.0
    t_min, t_max = (float(x) for x in period_range)
    if not 2.0 * m < t_min < t_max:
        raise ValueError(f"period_range must satisfy {2 * m:g} < min < max, got {period_range}")
    q = np.mod(m * p, 1.0)
    tol = m * float(inlier_tol)

    # circular periodogram over the slope F = m / T of q
    span = max(float(nn[w > 0].max() - nn[w > 0].min()), 1.0)
    f_lo, f_hi = m / t_max, m / t_min
    step = 1.0 / (16.0 * span)
    grid = np.arange(f_lo, f_hi + step, step)
    zq = w * np.exp(2j * np.pi * q)
    power = np.empty(grid.size)
    angle = np.empty(grid.size)
    for c0 in range(0, grid.size, 1024):
        g = grid[c0 : c0 + 1024]
        z = np.exp(-2j * np.pi * g[:, None] * nn[None, :]) @ zq
        power[c0 : c0 + 1024] = np.abs(z)
        angle[c0 : c0 + 1024] = np.angle(z) / (2 * np.pi)
    is_peak = np.r_[True, power[1:] >= power[:-1]] & np.r_[power[:-1] >= power[1:], True]
    peaks = np.flatnonzero(is_peak)
    peaks = peaks[np.argsort(power[peaks])[::-1][: max(int(n_candidates), 1)]]

    best: tuple[float, float, NDArray[np.bool_], float] | None = None
    for k in peaks:
        cand = _irls_line(nn, q, w, float(grid[k]), float(angle[k] % 1.0), tol, max_iter)
        if cand[0] <= 0:
            continue
        if best is None or cand[3] > best[3]:
            best = cand
    if best is None:
        raise ValueError("no line fits these poses")
    freq, phi, inl, _ = best
    period = m / freq
    support = float(np.sum(w[inl]) / np.sum(w))
    if not half_cycle:
        resid = _wrap(p - phi - freq * nn)
        return LineFit(period, float(phi % 1.0), inl, resid, support, False, float("nan"))
    # q = 2p: the pose line is phi/2 + n/T, or that plus half a cycle
    f1 = freq / 2.0
    ph0 = (phi / 2.0) % 1.0
    d = _wrap(p - ph0 - f1 * nn)  # near 0 or near +-0.5 for inliers
    vote = np.where(np.abs(d) < 0.25, 1.0, -1.0)
    tot = float(np.sum(w[inl]))
    margin = float(np.sum(w[inl] * vote[inl]) / tot) if tot > 0 else 0.0
    if margin < 0:
        ph0, margin = (ph0 + 0.5) % 1.0, -margin
    resid = 0.5 * _wrap(2.0 * (p - ph0 - f1 * nn))
    return LineFit(period, float(ph0), inl, resid, support, True, margin, "poses")


def resolve_half_cycle(
    fit: LineFit,
    result: RecognitionResult,
    frame_numbers: ArrayLike | None = None,
    *,
    min_cue: float = 1.0,
) -> LineFit:
    """Choose the half cycle of a line by the per-frame depth cues (or edges).

    Each inlier frame votes with its :attr:`RecognitionResult.half_cycle_cue`
    for ``pose_half`` or ``pose_half + 0.5``, whichever the line is near.
    When the cues are too weak (mean ``|cue| < min_cue`` grey levels, e.g.
    near and far limbs that look exactly alike), the frames vote instead
    with their similarity at the line pose minus that half a cycle away.
    The line is moved by half a cycle if the votes say so.

    Parameters
    ----------
    fit : LineFit
        Usually from :func:`fit_pose_line` with ``half_cycle=True``.
    result : RecognitionResult
    frame_numbers : (N,) array_like, optional
        Frame numbers of the result's frames (default ``0..N-1``).
    min_cue : float
        See above.

    Returns
    -------
    LineFit
        With ``half_cycle_margin`` = summed signed vote / summed absolute
        vote (in ``[-1, 1]``, positive for the returned line) and
        ``half_cycle_source``.
    """
    n = result.best_pose.size
    nn = np.arange(n) if frame_numbers is None else np.asarray(frame_numbers, dtype=float)
    line = fit.pose_at(nn)
    use = fit.inliers if fit.inliers.shape == (n,) else np.ones(n, bool)
    if not use.any():
        use = np.ones(n, bool)
    near_half = np.abs(_wrap(line - result.pose_half)) < 0.25
    votes = np.where(near_half, 1.0, -1.0)[use] * result.half_cycle_cue[use]
    source = "depth cue"
    if np.mean(np.abs(votes)) < min_cue:
        p_n = result.poses.size
        k = np.rint(line * p_n).astype(np.int64) % p_n
        rows = np.flatnonzero(use)
        votes = (
            result.similarity[rows, k[rows]] - result.similarity[rows, (k[rows] + p_n // 2) % p_n]
        )
        source = "edges"
    total = float(np.sum(np.abs(votes)))
    if total <= 0:
        return replace(fit, half_cycle_margin=0.0, half_cycle_source="none")
    margin = float(np.sum(votes)) / total
    out = replace(fit, half_cycle_margin=margin, half_cycle_source=source)
    return out.flipped() if margin < 0 else out


def recognition_angles(
    model: WalkingModel | str, fit: LineFit, n_frames: int, *, first_frame: int = 0
) -> dict[str, NDArray[np.float64]]:
    """Recognised joint angles: the walking prior at the fitted line pose.

    Parameters
    ----------
    model : WalkingModel or str
    fit : LineFit
    n_frames : int
    first_frame : int
        Frame number of the first frame.

    Returns
    -------
    dict angle name -> (n_frames,) ndarray
        Degrees, :data:`walker.body.ANGLE_NAMES` (``recognition_angles_deg``
        of the ``meta.json`` contract).
    """
    wm = WalkingModel.load(model) if isinstance(model, str) else model
    return wm.angles_dict(fit.pose_at(np.arange(n_frames) + first_frame))


# --------------------------------------------------------------------------- whole stage


@dataclass(frozen=True)
class WalkRecognition:
    """Posture recognition of a whole sequence.

    Attributes
    ----------
    result : RecognitionResult
        Per-frame matching.
    fit : LineFit
        Eq. 9 line, half cycle resolved.
    pose : (N,) ndarray
        Line pose per frame.
    angles_deg : dict name -> (N,) ndarray
        Walking prior at the line pose.
    anchor_frames, complement_anchor_frames : list of int
        Frames where the line pose passes 0 and 0.5.
    """

    result: RecognitionResult
    fit: LineFit
    pose: NDArray[np.float64]
    angles_deg: dict[str, NDArray[np.float64]]
    anchor_frames: list[int]
    complement_anchor_frames: list[int]

    def to_meta(self) -> dict[str, Any]:
        """The recognition fields of ``meta.json`` (JSON-ready)."""
        return {
            "period_frames": float(self.fit.period_frames),
            "phase": float(self.fit.phase),
            "pose": [float(x) for x in self.pose],
            "anchor_frames": list(self.anchor_frames),
            "complement_anchor_frames": list(self.complement_anchor_frames),
            "recognition_angles_deg": {
                k: [float(x) for x in v] for k, v in self.angles_deg.items()
            },
        }


def recognize_walk(
    frames: Sequence[NDArray[np.uint8]] | NDArray[np.uint8],
    torso: ArrayLike,
    body_height: ArrayLike,
    direction: int,
    model: WalkingModel | str = "cgm23",
    *,
    masks: Sequence[NDArray[Any] | None] | None = None,
    settings: MatchSettings | None = None,
    bank_options: Mapping[str, Any] | None = None,
    period_range: tuple[float, float] = (8.0, 120.0),
    inlier_tol: float = 0.06,
) -> WalkRecognition:
    """Posture recognition stage: per-frame poses, line fit, angles, anchors.

    Runs :func:`recognize_poses`, fits the line modulo half a cycle
    (:func:`fit_pose_line` with ``half_cycle=True``, weights = peak
    prominence), resolves the half cycle with the depth cue
    (:func:`resolve_half_cycle`) and evaluates the walking prior on the line
    (:func:`recognition_angles`).

    Parameters
    ----------
    frames, torso, body_height, direction, masks, settings
        As :func:`recognize_poses`.
    model : WalkingModel or str
    bank_options : mapping, optional
        Keyword arguments of :func:`model_bank` (``n_poses``, ``scales``,
        ``canonical_height``, ...).
    period_range, inlier_tol
        As :func:`fit_pose_line`.

    Returns
    -------
    WalkRecognition

    Raises
    ------
    ValueError
        If fewer than 3 frames have a similarity peak (no edges near the
        walker), so that no line can be fitted.
    """
    wm = WalkingModel.load(model) if isinstance(model, str) else model
    bank = model_bank(wm, direction, **dict(bank_options or {}))
    res = recognize_poses(
        frames, torso, body_height, direction, bank=bank, masks=masks, settings=settings
    )
    n = res.best_pose.size
    frame_numbers = np.arange(n)
    fit = fit_pose_line(
        frame_numbers,
        res.best_pose,
        res.confidence,
        half_cycle=True,
        period_range=period_range,
        inlier_tol=inlier_tol,
    )
    fit = resolve_half_cycle(fit, res, frame_numbers, min_cue=(settings or MatchSettings()).min_cue)
    return WalkRecognition(
        result=res,
        fit=fit,
        pose=fit.pose_at(frame_numbers),
        angles_deg=recognition_angles(wm, fit, n),
        anchor_frames=fit.anchor_frames(n),
        complement_anchor_frames=fit.complement_anchor_frames(n),
    )

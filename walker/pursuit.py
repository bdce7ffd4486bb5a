"""Pursuit of head and torso with a 4-parameter (similarity) model.

Third preprocessing stage of the Cheng & Moura (1999) walker capture: the
head+torso region of the first frame is a template; each later frame is
registered to it by a similarity transform (rotation, scale, translation),
which gives the torso centre ``(u, v)`` per frame. Where the fit is poor the
walker detection (:mod:`walker.detect`) re-initialises it.

Conventions
-----------
* Images are indexed ``[row, col]``; frames are ``(M, N)`` grey or
  ``(M, N, 3)`` BGR ``uint8`` (colour is converted to grey).
* Points are ``(x, y)`` pixels (x = column, origin at the centre of the
  top-left pixel); boxes are ``(x, y, w, h)`` with ``(x, y)`` the top-left.
* The pose of frame ``k`` is ``(tx, ty, theta_deg, s)``: a point ``X`` of the
  template frame maps to ``s R(theta) (X - c) + c + (tx, ty)`` in frame
  ``k``, with ``c`` the template's torso point (so ``(u, v) = c + (tx, ty)``)
  and ``theta`` in degrees, positive turning +x toward +y (clockwise on
  screen, y down).

Method
------
Inverse-compositional Lucas-Kanade (Baker & Matthews 2004) on the linear
similarity parameters ``(a, b, tx, ty)`` with ``s cos(theta) = 1 + a``,
``s sin(theta) = b``, coarse to fine on an image pyramid, with Huber
reweighting of the residuals (arms swinging across the torso), the
template's walker mask as weights, and the warped patch normalised to the
template's mean and contrast (exposure changes). A weak Gaussian prior on
zoom and rotation (a walker seen side-on keeps its size and stays nearly
upright) keeps weakly textured fits from wandering; it is weighed against
the residual variance, so it does not bias well-textured images. The fit
quality is the weighted normalised cross-correlation (NCC) of patch and
template. The registered images are the grey frames or, on low-resolution
footage, the detections' blurred silhouettes (``appearance``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from walker._kernels import lk_iteration
from walker.detect import Detection
from walker.pursuit_images import silhouette_images, trunk_mask
from walker.stabilize import to_gray

__all__ = [
    "Pursuit",
    "SimilarityFit",
    "head_torso_box",
    "register_similarity",
    "similarity_matrix",
    "silhouette_images",
    "similarity_params",
    "track_head_torso",
    "trunk_mask",
]

#: Fraction of the walker's bounding box height, from the top, that is head + torso.
HEAD_TORSO_FRACTION = 0.45
#: Smallest residual standard deviation assumed by the prior, relative to the template's contrast.
NOISE_FLOOR = 0.1
#: Pixels per independent residual (residuals of neighbouring pixels are correlated):
#: the prior on zoom and rotation is weighed as this many pixels of data.
PRIOR_CORRELATION_AREA = 25.0
#: Torso centre inside the head+torso box, as fractions of (w, h).
TORSO_POINT_IN_BOX = (0.5, 0.72)


# --------------------------------------------------------------------------- geometry


def similarity_matrix(params: Sequence[float], centre: Sequence[float]) -> np.ndarray:
    """``(3, 3)`` matrix of a pose ``(tx, ty, theta_deg, s)`` about ``centre``.

    Parameters
    ----------
    params : (4,) array_like of float
        ``(tx, ty, theta_deg, s)``.
    centre : (2,) array_like of float
        ``(x, y)`` rotation centre ``c``.

    Returns
    -------
    (3, 3) ndarray of float64
        Maps template-frame ``(x, y, 1)`` to frame ``(x, y, 1)``:
        ``X -> s R (X - c) + c + t``.
    """
    tx, ty, theta_deg, s = (float(v) for v in params)
    cx, cy = (float(v) for v in centre)
    th = np.radians(theta_deg)
    a, b = s * np.cos(th), s * np.sin(th)
    lin = np.array([[a, -b], [b, a]])
    out = np.eye(3)
    out[:2, :2] = lin
    out[:2, 2] = np.array([cx + tx, cy + ty]) - lin @ np.array([cx, cy])
    return out


def similarity_params(matrix: np.ndarray, centre: Sequence[float]) -> np.ndarray:
    """Inverse of :func:`similarity_matrix`: ``(tx, ty, theta_deg, s)``.

    Parameters
    ----------
    matrix : (3, 3) or (2, 3) array_like
        A similarity (its linear part is projected onto ``s R``).
    centre : (2,) array_like of float
        ``(x, y)`` rotation centre.

    Returns
    -------
    (4,) ndarray of float64
    """
    m = np.asarray(matrix, dtype=float)
    a = 0.5 * (m[0, 0] + m[1, 1])
    b = 0.5 * (m[1, 0] - m[0, 1])
    c = np.asarray(centre, dtype=float)
    moved = m[:2, :2] @ c + m[:2, 2]
    t = moved - c
    return np.array([t[0], t[1], np.degrees(np.arctan2(b, a)), np.hypot(a, b)])


def head_torso_box(
    bbox: Sequence[int],
    fraction: float = HEAD_TORSO_FRACTION,
    *,
    mask: np.ndarray | None = None,
    min_column_fill: float = 0.35,
) -> tuple[int, int, int, int]:
    """The head+torso part of a walker's bounding box: its top ``fraction``.

    Parameters
    ----------
    bbox : (4,) sequence of int
        ``(x, y, w, h)`` of the whole walker.
    fraction : float
        Share of the height, from the top.
    mask : (M, N) ndarray of bool, optional
        The walker's pixels. When given, the box is narrowed to the columns
        where the upper part is filled by at least ``min_column_fill`` of its
        fullest column, which leaves out an arm stretched forward or back.
    min_column_fill : float
        See ``mask``.

    Returns
    -------
    (int, int, int, int)
        ``(x, y, w, h)``.
    """
    x, y, w, h = (int(v) for v in bbox)
    if w <= 0 or h <= 0:
        raise ValueError(f"empty box {bbox}")
    if not 0.0 < fraction <= 1.0:
        raise ValueError("fraction must be in (0, 1]")
    hh = max(1, round(fraction * h))
    if mask is not None:
        part = np.asarray(mask, dtype=bool)[y : y + hh, x : x + w]
        fill = part.sum(axis=0)
        if fill.size and fill.max() > 0:
            cols = np.flatnonzero(fill >= min_column_fill * fill.max())
            c0, c1 = max(0, cols[0] - 2), min(w - 1, cols[-1] + 2)
            if c1 - c0 + 1 >= 6:
                x, w = x + int(c0), int(c1 - c0 + 1)
    return x, y, w, hh


# --------------------------------------------------------------------------- registration


def _level_map(level: int) -> np.ndarray:
    """Full-resolution -> pyramid level ``level`` pixel map (``cv2.pyrDown`` centres)."""
    f = 0.5**level
    off = 0.5 * (f - 1.0)
    return np.array([[f, 0.0, off], [0.0, f, off], [0.0, 0.0, 1.0]])


def _pyramid(gray: np.ndarray, levels: int) -> list[np.ndarray]:
    pyr = [gray.astype(np.float32)]
    for _ in range(1, levels):
        pyr.append(cv2.pyrDown(pyr[-1]))
    return pyr


@dataclass
class _LevelTemplate:
    """Template data at one pyramid level (inverse-compositional precomputation)."""

    image: np.ndarray  # (h, w) float32
    origin: np.ndarray  # (2,) level-l (x, y) of template pixel [0, 0] in the init frame
    weight: np.ndarray  # (P,) base weights (mask, border)
    sd: np.ndarray  # (P, 4) steepest-descent images
    uq: np.ndarray  # (P, 2) pixel coords relative to the template centre
    ucentre: np.ndarray  # (2,)
    coords: np.ndarray  # (P, 3) homogeneous template pixel coords


def _make_level(
    image_l: np.ndarray, box: tuple[int, int, int, int], mask_l: np.ndarray | None, level: int
) -> _LevelTemplate | None:
    """Cut the template at one level; ``box`` is in full-resolution init-frame pixels."""
    d = _level_map(level)
    x, y, w, h = box
    p0 = d @ np.array([x, y, 1.0])
    p1 = d @ np.array([x + w - 1, y + h - 1, 1.0])
    c0, r0 = int(np.ceil(p0[0])), int(np.ceil(p0[1]))
    c1, r1 = int(np.floor(p1[0])), int(np.floor(p1[1]))
    rows, cols = image_l.shape
    c0, r0, c1, r1 = max(c0, 0), max(r0, 0), min(c1, cols - 1), min(r1, rows - 1)
    if c1 - c0 < 4 or r1 - r0 < 4:
        return None
    tmpl = np.ascontiguousarray(image_l[r0 : r1 + 1, c0 : c1 + 1])
    th, tw = tmpl.shape
    gx = cv2.Sobel(tmpl, cv2.CV_32F, 1, 0, ksize=3, scale=0.125).ravel()
    gy = cv2.Sobel(tmpl, cv2.CV_32F, 0, 1, ksize=3, scale=0.125).ravel()
    jj, ii = np.meshgrid(np.arange(tw, dtype=np.float32), np.arange(th, dtype=np.float32))
    ucentre = np.array([(tw - 1) / 2.0, (th - 1) / 2.0])
    qx = jj.ravel() - ucentre[0]
    qy = ii.ravel() - ucentre[1]
    # d(warp)/d(a, b, tx, ty) at the identity: (qx, qy), (-qy, qx), (1, 0), (0, 1)
    sd = np.stack([gx * qx + gy * qy, -gx * qy + gy * qx, gx, gy], axis=1).astype(np.float64)
    weight = np.ones((th, tw), np.float64)
    weight[0, :] = weight[-1, :] = weight[:, 0] = weight[:, -1] = 0.0  # Sobel border
    if mask_l is not None:
        weight *= mask_l[r0 : r1 + 1, c0 : c1 + 1]
    if weight.sum() < 12:
        return None
    coords = np.stack([jj.ravel(), ii.ravel(), np.ones(th * tw, np.float32)], axis=1)
    return _LevelTemplate(
        image=tmpl,
        origin=np.array([float(c0), float(r0)]),
        weight=weight.ravel(),
        sd=sd,
        uq=np.stack([qx, qy], axis=1),
        ucentre=ucentre,
        coords=coords.astype(np.float64),
    )


@dataclass(frozen=True)
class SimilarityFit:
    """Result of :func:`register_similarity`.

    Attributes
    ----------
    params : (4,) ndarray of float64
        ``(tx, ty, theta_deg, s)`` about the template's ``centre``.
    matrix : (3, 3) ndarray of float64
        The same pose as a matrix, template frame -> current frame.
    ncc : float
        Weighted normalised cross-correlation of the registered patch with the
        template, in [-1, 1].
    iterations : int
        Gauss-Newton iterations, all levels.
    coverage : float
        Fraction of the template's weight that landed inside the frame.
    """

    params: np.ndarray
    matrix: np.ndarray
    ncc: float
    iterations: int
    coverage: float


class _Template:
    """A head+torso template over a pyramid, ready for inverse-compositional LK."""

    def __init__(
        self,
        gray: np.ndarray,
        box: tuple[int, int, int, int],
        centre: tuple[float, float],
        mask: np.ndarray | None,
        levels: int,
    ) -> None:
        self.box = box
        self.centre = (float(centre[0]), float(centre[1]))
        self.shape = gray.shape
        pyr = _pyramid(gray, levels)
        mask_pyr = None
        if mask is not None:
            m = cv2.dilate(np.asarray(mask, dtype=bool).view(np.uint8), np.ones((3, 3), np.uint8))
            mask_pyr = _pyramid(m, levels)
        self.levels: list[_LevelTemplate] = []
        for lev in range(levels):
            t = _make_level(pyr[lev], box, None if mask_pyr is None else mask_pyr[lev], lev)
            if t is None:
                break
            self.levels.append(t)
        if not self.levels:
            raise ValueError(f"template box {box} is too small or outside the frame")

    def recut(self, gray: np.ndarray, matrix: np.ndarray) -> _Template:
        """This template's region cut from another frame, warped back by its pose.

        The weights stay the template's own, zeroed where the warped frame
        does not reach.
        """
        rows, cols = self.shape
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        back = cv2.warpAffine(gray, matrix[:2], (cols, rows), flags=flags)
        reach = cv2.warpAffine(
            np.full(gray.shape, 255, np.uint8), matrix[:2], (cols, rows), flags=flags
        )
        new = _Template.__new__(_Template)
        new.box, new.centre, new.shape = self.box, self.centre, self.shape
        pyr = _pyramid(back, len(self.levels))
        reach_pyr = _pyramid(reach, len(self.levels))
        new.levels = []
        for lev, old in enumerate(self.levels):
            t = _make_level(pyr[lev], self.box, None, lev)
            if t is None or t.weight.shape != old.weight.shape:
                break
            r0, c0 = int(old.origin[1]), int(old.origin[0])
            th, tw = old.image.shape
            inside = reach_pyr[lev][r0 : r0 + th, c0 : c0 + tw].ravel() > 254
            t.weight = old.weight * inside
            new.levels.append(t)
        if len(new.levels) != len(self.levels):
            return self
        return new

    def register(
        self,
        gray: np.ndarray,
        init: np.ndarray,
        *,
        max_iter: int = 20,
        tol: float = 0.03,
        huber: float = 1.345,
        pyramid: list[np.ndarray] | None = None,
        prior: np.ndarray | None = None,
        prior_sigma: tuple[float, float] = (np.inf, np.inf),
    ) -> SimilarityFit:
        """Inverse-compositional LK from ``init`` (template frame -> frame, ``3x3``).

        ``prior`` is a ``3x3`` similarity whose linear part ``s R`` the fit is
        pulled toward, with standard deviations ``prior_sigma`` on
        ``a = s cos(theta) - 1`` and ``b = s sin(theta)``: a Gaussian prior on
        zoom and rotation. Its weight is measured against the residual
        variance, counting one residual per :data:`PRIOR_CORRELATION_AREA`
        pixels. ``tol`` is the step, in pixels at the template's rim, below
        which the iteration stops.
        """
        pyr = pyramid if pyramid is not None else _pyramid(gray, len(self.levels))
        lam = np.array([1.0 / prior_sigma[0] ** 2, 1.0 / prior_sigma[1] ** 2])
        use_prior = prior is not None and bool(np.any(lam > 0))
        pa = pb = 0.0
        if use_prior:
            pa = 0.5 * (prior[0, 0] + prior[1, 1]) - 1.0
            pb = 0.5 * (prior[1, 0] - prior[0, 1])
        prior_terms = np.array(
            [float(use_prior), lam[0], lam[1], pa, pb, NOISE_FLOOR**2, PRIOR_CORRELATION_AREA]
        )
        g = np.asarray(init, dtype=float).copy()
        its = 0
        ncc, coverage = -1.0, 0.0
        for lev in range(len(self.levels) - 1, -1, -1):
            t = self.levels[lev]
            d = _level_map(lev)
            d_inv = _inv_similarity(d)
            shift = np.eye(3)
            shift[:2, 2] = t.origin
            unshift = np.eye(3)
            unshift[:2, 2] = -t.origin
            tvec, full_wsum, _, _, _, radius = _level_stats(t)
            work = np.empty(tvec.shape[0] + 24)
            # template pixel (this level) -> current-frame pixel (this level)
            a = d @ g @ d_inv @ shift
            img = pyr[lev]
            rows, cols = img.shape
            th, tw = t.image.shape
            corners = np.array([[0, 0, 1], [tw - 1, 0, 1], [tw - 1, th - 1, 1], [0, th - 1, 1.0]])
            wtot = max(full_wsum, 1e-12)
            # after the warp, the rest of each iteration in one kernel (NumPy twin:
            # walker._kernels.lk_iteration_ref): the pixels left outside the frame
            # dropped, the photometric normalisation of the patch to the template's
            # mean and contrast, Huber reweighting (residual scale from the mean
            # absolute residual), the prior, the step, a <- a (cen inc cen^-1)^-1
            geom = np.array([t.ucentre[0], t.ucentre[1], radius, tol])
            a = np.ascontiguousarray(a)
            for _ in range(max_iter):
                its += 1
                warped = cv2.warpAffine(
                    img,
                    a[:2],
                    (tw, th),
                    flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                    borderMode=cv2.BORDER_REPLICATE,
                ).ravel()
                status, wsum, fit_ncc = lk_iteration(
                    warped, a, t.weight, t.coords, corners, tvec, t.sd, huber, (cols, rows),
                    prior_terms, geom, work,
                )  # fmt: skip
                coverage = wsum / wtot
                if status <= 2:  # 3: too few pixels, 4: a flat patch or template
                    ncc = fit_ncc
                if status != 0:  # converged, or no step
                    break
            g = d_inv @ a @ unshift @ d
        params = similarity_params(g, self.centre)
        return SimilarityFit(
            params=params,
            matrix=similarity_matrix(params, self.centre),
            ncc=ncc,
            iterations=its,
            coverage=coverage,
        )


def _level_stats(t: _LevelTemplate) -> tuple[np.ndarray, float, Any, np.ndarray, Any, float]:
    """The template's pixels as float64, its weight sum, weighted mean, centred pixels
    and variance with its own weights, and its rim radius: what
    :meth:`_Template.register` computes per iteration, kept on ``t`` (until its
    weights are replaced)."""
    cached = t.__dict__.get("_stats")
    if cached is not None and cached[0] is t.weight:
        return cached[1]
    w = t.weight
    tvec = t.image.ravel().astype(np.float64)
    wsum = float(w.sum())
    mu_t = np.dot(w, tvec) / wsum if wsum > 0 else 0.0
    dtv = tvec - mu_t
    var_t = np.dot(w, dtv * dtv) / wsum if wsum > 0 else 0.0
    stats = (tvec, wsum, mu_t, dtv, var_t, float(np.abs(t.uq).max()))
    t.__dict__["_stats"] = (w, stats)
    return stats


def _inv_similarity(m: np.ndarray) -> np.ndarray:
    """Inverse of a ``3x3`` similarity (or uniform scale + shift) matrix."""
    p, q = m[0, 0], m[1, 0]
    det = p * p + q * q
    lin = np.array([[p, q], [-q, p]]) / det
    out = np.eye(3)
    out[:2, :2] = lin
    out[:2, 2] = -lin @ m[:2, 2]
    return out


def _check_box(box: Sequence[int], shape: tuple[int, ...]) -> tuple[int, int, int, int]:
    if len(box) != 4:
        raise ValueError(f"box must be (x, y, w, h), got {box}")
    x, y, w, h = (int(round(v)) for v in box)
    rows, cols = shape[:2]
    x0, y0 = max(x, 0), max(y, 0)
    x1, y1 = min(x + w, cols), min(y + h, rows)
    if x1 - x0 < 6 or y1 - y0 < 6:
        raise ValueError(f"box {box} is too small or outside the {cols}x{rows} frame")
    return x0, y0, x1 - x0, y1 - y0


def register_similarity(
    template_image: np.ndarray,
    image: np.ndarray,
    box: Sequence[int],
    *,
    centre: Sequence[float] | None = None,
    mask: np.ndarray | None = None,
    init: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
    levels: int = 3,
    max_iter: int = 30,
) -> SimilarityFit:
    """Register a template region to an image by a similarity transform.

    Parameters
    ----------
    template_image : (M, N) or (M, N, 3) ndarray of uint8
        Image that holds the template.
    image : (M, N) or (M, N, 3) ndarray of uint8
        Image to find it in (same shape).
    box : (4,) sequence of int
        ``(x, y, w, h)`` of the template in ``template_image``.
    centre : (2,) sequence of float, optional
        ``(x, y)`` rotation centre for the parameters; default the box centre.
    mask : (M, N) ndarray of bool, optional
        True on the template's pixels that belong to the object (the walker);
        others get no weight.
    init : (4,) sequence of float
        Initial ``(tx, ty, theta_deg, s)``.
    levels : int
        Pyramid levels (1 = full resolution only).
    max_iter : int
        Gauss-Newton iterations per level at most.

    Returns
    -------
    SimilarityFit
        Pose ``(tx, ty, theta_deg, s)``: template point ``X`` lies at
        ``s R (X - c) + c + t`` in ``image``.

    Examples
    --------
    >>> import numpy as np, cv2
    >>> rng = np.random.default_rng(0)
    >>> img = cv2.GaussianBlur(rng.integers(0, 256, (120, 160), dtype=np.uint8), (0, 0), 2)
    >>> img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)
    >>> moved = np.roll(img, (2, 3), axis=(0, 1))
    >>> fit = register_similarity(img, moved, (50, 30, 60, 60))
    >>> bool(np.allclose(fit.params, [3.0, 2.0, 0.0, 1.0], atol=0.01))  # (tx, ty, theta, s)
    True
    """
    t_gray = to_gray(np.asarray(template_image))
    i_gray = to_gray(np.asarray(image))
    if t_gray.shape != i_gray.shape:
        raise ValueError(f"image shapes differ: {t_gray.shape} vs {i_gray.shape}")
    b = _check_box(box, t_gray.shape)
    if centre is None:
        centre = (b[0] + (b[2] - 1) / 2.0, b[1] + (b[3] - 1) / 2.0)
    if levels < 1:
        raise ValueError("levels must be at least 1")
    tmpl = _Template(t_gray, b, (float(centre[0]), float(centre[1])), mask, levels)
    g0 = similarity_matrix(init, tmpl.centre)
    return tmpl.register(i_gray, g0, max_iter=max_iter)


# --------------------------------------------------------------------------- sequence


@dataclass(frozen=True)
class Pursuit:
    """Result of :func:`track_head_torso`.

    Attributes
    ----------
    params : (K, 4) ndarray of float64
        Per frame ``(tx, ty, theta_deg, s)`` about ``centre``, relative to the
        template frame.
    torso : (K, 2) ndarray of float64
        Per frame torso centre ``(u, v)``, frame pixels.
    ncc : (K,) ndarray of float64
        Fit quality per frame (1 on the template frame).
    status : list of str
        Per frame: ``"template"``, ``"tracked"``, ``"relative"`` (template
        update only: the frame-to-frame fit, which the template did not
        confirm), ``"reinit"`` (re-initialised from the detection, then
        registered), ``"detection"`` (the registration failed; pose from the
        detection box alone), or ``"predicted"`` (no good fit and no
        detection: pose extrapolated).
    box : (int, int, int, int)
        The template box ``(x, y, w, h)`` in the template frame.
    centre : (float, float)
        The torso point ``c`` ``(x, y)`` in the template frame.
    template_index : int
        The template frame.
    matrices : (K, 3, 3) ndarray of float64
        Per frame the pose as a matrix, template frame -> frame
        (:func:`similarity_matrix` of ``params``).
    """

    params: np.ndarray
    torso: np.ndarray
    ncc: np.ndarray
    status: list[str]
    box: tuple[int, int, int, int]
    centre: tuple[float, float]
    template_index: int
    matrices: np.ndarray = field(repr=False)


def _from_detection(
    det: Detection, ref_bbox: tuple[int, int, int, int], centre: tuple[float, float], theta: float
) -> np.ndarray:
    """Pose implied by a detection box relative to the template frame's walker box."""
    x, y, w, h = det.bbox
    rx, ry, rw, rh = ref_bbox
    s = h / max(rh, 1)
    # keep the torso point at the same place relative to the box top-centre
    fx = (centre[0] - (rx + rw / 2.0)) / rh
    fy = (centre[1] - ry) / rh
    u = x + w / 2.0 + fx * h
    v = y + fy * h
    return np.array([u - centre[0], v - centre[1], theta, s])


def _register_in_roi(
    tmpl: _Template, gray: np.ndarray, start: np.ndarray, **kwargs: object
) -> SimilarityFit:
    """:meth:`_Template.register` on a crop of ``gray`` around the template's start pose.

    Building the pyramid of a crop instead of the whole frame keeps the cost
    independent of the frame size. The crop's origin is a multiple of the
    coarsest level's step, so every level's pixel grid is the frame's.
    """
    rows, cols = gray.shape
    x, y, w, h = tmpl.box
    corners = np.array([[x, y, 1], [x + w, y, 1], [x + w, y + h, 1], [x, y + h, 1]], float)
    pts = corners @ start[:2].T
    step = 2 ** (len(tmpl.levels) - 1)
    margin = 8 * step + 0.5 * max(w, h)
    x0 = max(0, int(np.floor((pts[:, 0].min() - margin) / step)) * step)
    y0 = max(0, int(np.floor((pts[:, 1].min() - margin) / step)) * step)
    x1 = min(cols, int(np.ceil(pts[:, 0].max() + margin)))
    y1 = min(rows, int(np.ceil(pts[:, 1].max() + margin)))
    if x1 - x0 < 4 * step or y1 - y0 < 4 * step:
        return tmpl.register(gray, start, **kwargs)  # type: ignore[arg-type]
    shift = np.eye(3)
    shift[:2, 2] = (x0, y0)
    unshift = np.eye(3)
    unshift[:2, 2] = (-x0, -y0)
    sub = np.ascontiguousarray(gray[y0:y1, x0:x1])
    fit = tmpl.register(sub, unshift @ start, **kwargs)  # type: ignore[arg-type]
    matrix = shift @ fit.matrix
    return SimilarityFit(
        params=similarity_params(matrix, tmpl.centre),
        matrix=matrix,
        ncc=fit.ncc,
        iterations=fit.iterations,
        coverage=fit.coverage,
    )


def _pick_template_frame(detections: Sequence[Detection | None], shape: tuple[int, int]) -> int:
    """First detection of typical size that does not touch the frame border."""
    rows, cols = shape
    found = [(i, d) for i, d in enumerate(detections) if d is not None]
    if not found:
        raise ValueError("no detection to take the template from")
    h_med = float(np.median([d.bbox[3] for _, d in found]))
    a_med = float(np.median([d.area for _, d in found]))
    for i, d in found:
        x, y, w, h = d.bbox
        inside = x > 1 and y > 1 and x + w < cols - 1 and y + h < rows - 1
        if inside and abs(h - h_med) <= 0.1 * h_med and d.area >= 0.8 * a_med:
            return i
    return found[0][0]


def _corner_distance(m1: np.ndarray, m2: np.ndarray, box: tuple[int, int, int, int]) -> float:
    """Largest distance between the box corners mapped by two poses, pixels."""
    x, y, w, h = box
    pts = np.array([[x, y, 1], [x + w, y, 1], [x + w, y + h, 1], [x, y + h, 1]], float)
    return float(np.abs((pts @ m1.T)[:, :2] - (pts @ m2.T)[:, :2]).max())


def track_head_torso(
    frames: Sequence[np.ndarray] | np.ndarray,
    box: Sequence[int] | None = None,
    *,
    detections: Sequence[Detection | None] | None = None,
    homographies: np.ndarray | None = None,
    template_index: int | None = None,
    template_mask: np.ndarray | None = None,
    centre: Sequence[float] | None = None,
    levels: int = 3,
    max_iter: int = 20,
    appearance: str = "auto",
    min_ncc: float = 0.5,
    zoom_sigma: float = 0.02,
    rotation_sigma_deg: float = 3.0,
    update_template: bool = False,
    drift_tolerance: float = 1.5,
) -> Pursuit:
    """Track the walker's head and torso through a sequence.

    Parameters
    ----------
    frames : sequence of (M, N) or (M, N, 3) ndarray of uint8
        The video.
    box : (4,) sequence of int, optional
        Head+torso template ``(x, y, w, h)`` in the template frame. Default:
        :func:`head_torso_box` of the template frame's detection, narrowed to
        its :func:`trunk_mask`.
    detections : sequence of (Detection or None), optional
        Per-frame walker detections (:func:`walker.detect.detect_walker`).
        They supply the default box and mask and re-initialise the pursuit
        where the fit is poor.
    homographies : (K, 3, 3) array_like, optional
        Frame -> reference homographies (:func:`walker.stabilize.stabilize_sequence`).
        The camera's zoom and roll between the template frame and each frame
        then centre the prior on scale and rotation; without them the prior
        is centred on ``s = 1``, ``theta = 0``.
    template_index : int, optional
        Frame holding the template; default the first detection of typical
        size clear of the frame border (or 0 when ``box`` is given without
        detections). Frames before it are tracked backward.
    template_mask : (M, N) ndarray of bool, optional
        Walker pixels of the template frame (weights of the fit); default the
        :func:`trunk_mask` of the template frame's detection, else all pixels
        of the box.
    centre : (2,) sequence of float, optional
        Torso point ``(x, y)`` in the template frame; default
        :data:`TORSO_POINT_IN_BOX` of the box.
    levels, max_iter
        As in :func:`register_similarity`.
    appearance : {"auto", "gray", "silhouette"}
        What is registered. ``"gray"``: the grey frames. ``"silhouette"``: the
        detections' masks, blurred (needs ``detections``; frames without one
        are predicted) - on low-resolution footage a walker's shirt has too
        little texture for grey-level registration, and the background behind
        the torso changes as the walker moves, while the head+trunk outline
        stays. ``"auto"``: ``"silhouette"`` when detections are given, else
        ``"gray"``.
    min_ncc : float
        A fit with a smaller NCC is poor: the detection re-initialises it.
    zoom_sigma, rotation_sigma_deg : float
        Standard deviation of the Gaussian prior on scale (relative) and
        rotation (degrees) about the camera-implied values. A walker seen
        side-on keeps its size and stays nearly upright, and the prior keeps
        the fit on weakly textured torsos from wandering; it is weighed
        against the residual variance, so well-textured images are not
        biased. ``inf`` removes it.
    update_template : bool
        Template update with drift correction, see Notes.
    drift_tolerance : float
        Pixels; see Notes.

    Returns
    -------
    Pursuit
        Per-frame poses, torso centres ``(u, v)``, fit quality and status.

    Notes
    -----
    Each frame is registered to the template starting from a damped
    constant-velocity prediction (status ``"tracked"``). With
    ``update_template`` (Matthews, Ishikawa & Baker 2004) the frame is first
    registered to the previous frame's head+torso (cut from it with its pose,
    so poses keep their meaning), which follows the slow change of
    appearance, and then refined against the original template; when the two
    disagree by more than ``drift_tolerance`` pixels at the box corners, or
    the refinement fits poorly, the frame-to-frame result is kept
    (``"relative"``). A poor fit (NCC below ``min_ncc``) is re-initialised
    from the frame's detection (``"reinit"``; ``"detection"`` when even that
    does not fit, the pose then coming from the detection box alone), or
    extrapolated when there is no detection (``"predicted"``).
    """
    n = len(frames)
    if n == 0:
        raise ValueError("no frames")
    if detections is not None and len(detections) != n:
        raise ValueError(f"{len(detections)} detections for {n} frames")
    grays = _pursuit_images(frames, detections, appearance)
    shape = grays[0].shape
    hs = None
    if homographies is not None:
        hs = np.asarray(homographies, dtype=float)
        if hs.shape != (n, 3, 3):
            raise ValueError(f"homographies must have shape ({n}, 3, 3), got {hs.shape}")
    if template_index is None:
        template_index = 0 if detections is None else _pick_template_frame(detections, shape)
    if not 0 <= template_index < n:
        raise IndexError(f"template_index {template_index} out of range")
    b, c, template_mask, ref_bbox = _template_setup(
        detections, template_index, box, template_mask, centre, shape
    )
    loop = _PursuitLoop(
        base=_Template(grays[template_index], b, c, template_mask, levels),
        grays=grays,
        detections=detections,
        homographies=hs,
        template_index=template_index,
        box=b,
        centre=c,
        ref_bbox=ref_bbox,
        reg=dict(
            max_iter=max_iter, prior_sigma=(zoom_sigma, float(np.radians(rotation_sigma_deg)))
        ),
        min_ncc=min_ncc,
        update_template=update_template,
        drift_tolerance=drift_tolerance,
    )
    params, mats, ncc, status = loop.run()
    torso = params[:, :2] + np.asarray(c)
    return Pursuit(
        params=params,
        torso=torso,
        ncc=ncc,
        status=status,
        box=b,
        centre=c,
        template_index=template_index,
        matrices=mats,
    )


def _template_setup(
    detections: Sequence[Detection | None] | None,
    template_index: int,
    box: Sequence[int] | None,
    template_mask: np.ndarray | None,
    centre: Sequence[float] | None,
    shape: tuple[int, ...],
) -> tuple[tuple[int, int, int, int], tuple[float, float], np.ndarray | None, Any]:
    """Template box, torso point, mask and walker box (for detection fallbacks) of
    :func:`track_head_torso`, from its arguments or the template frame's detection."""
    det0 = detections[template_index] if detections is not None else None
    if template_mask is None and det0 is not None:
        template_mask = trunk_mask(det0.mask, det0.bbox[3])
    if box is None:
        if det0 is None:
            raise ValueError("give a box, or detections with one in the template frame")
        box = head_torso_box(det0.bbox, mask=template_mask)
    b = _check_box(box, shape)
    if centre is None:
        centre = (b[0] + TORSO_POINT_IN_BOX[0] * b[2], b[1] + TORSO_POINT_IN_BOX[1] * b[3])
    c = (float(centre[0]), float(centre[1]))
    # walker box of the template frame (for detection fallbacks)
    if det0 is not None:
        ref_bbox = det0.bbox
    else:
        ref_bbox = (b[0], b[1], b[2], max(1, round(b[3] / HEAD_TORSO_FRACTION)))
    return b, c, template_mask, ref_bbox


def _pursuit_images(
    frames: Sequence[np.ndarray] | np.ndarray,
    detections: Sequence[Detection | None] | None,
    appearance: str,
) -> list[np.ndarray]:
    """The images :func:`track_head_torso` registers: grey frames or silhouettes."""
    if appearance == "auto":
        appearance = "gray" if detections is None else "silhouette"
    if appearance not in ("gray", "silhouette"):
        raise ValueError(f"unknown appearance {appearance!r}")
    grays = [to_gray(np.asarray(f)) for f in frames]
    shape = grays[0].shape
    for i, g in enumerate(grays):
        if g.shape != shape:
            raise ValueError(f"frames[{i}] has shape {g.shape}, expected {shape}")
    if appearance == "silhouette":
        if detections is None:
            raise ValueError('appearance="silhouette" needs detections')
        grays = silhouette_images(detections, shape)
    return grays


@dataclass
class _PursuitLoop:
    """The frame-by-frame registration of :func:`track_head_torso` (see its Notes)."""

    base: _Template
    grays: list[np.ndarray]
    detections: Sequence[Detection | None] | None
    homographies: np.ndarray | None
    template_index: int
    box: tuple[int, int, int, int]
    centre: tuple[float, float]
    ref_bbox: Any
    reg: dict[str, Any]
    min_ncc: float
    update_template: bool
    drift_tolerance: float

    def good(self, fit: SimilarityFit) -> bool:
        return fit.ncc >= self.min_ncc and fit.coverage >= 0.5 and 0.5 < fit.params[3] < 2.0

    def prior_for(self, i: int) -> np.ndarray:
        """Similarity centred on the camera's zoom and roll from the template frame to ``i``."""
        hs = self.homographies
        if hs is None:
            return np.eye(3)
        cam = np.linalg.inv(hs[i]) @ hs[self.template_index]
        cam = cam / cam[2, 2]
        return similarity_matrix((0.0, 0.0, *similarity_params(cam, self.centre)[2:]), self.centre)

    def run(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
        """Params, matrices, NCC and status of every frame: forward from the template
        frame, then backward."""
        n, t0 = len(self.grays), self.template_index
        params = np.zeros((n, 4))
        mats = np.zeros((n, 3, 3))
        ncc = np.zeros(n)
        status = [""] * n
        params[t0] = (0.0, 0.0, 0.0, 1.0)
        mats[t0] = np.eye(3)
        ncc[t0] = 1.0
        status[t0] = "template"
        for order in (range(t0 + 1, n), range(t0 - 1, -1, -1)):
            prev_tmpl = self.base
            hist = [params[t0]]
            for i in order:
                # constant-velocity prediction (damped) of the pose
                pred = hist[-1].copy()
                if len(hist) >= 2:
                    pred[:2] += 0.8 * (hist[-1][:2] - hist[-2][:2])
                fit, st = self.fit_frame(i, pred, prev_tmpl)
                params[i] = fit.params
                mats[i] = fit.matrix
                ncc[i] = fit.ncc
                status[i] = st
                hist.append(fit.params)
                if self.update_template and st in ("tracked", "relative", "reinit"):
                    prev_tmpl = self.base.recut(self.grays[i], fit.matrix)
        return params, mats, ncc, status

    def fit_frame(
        self, i: int, pred: np.ndarray, prev_tmpl: _Template
    ) -> tuple[SimilarityFit, str]:
        """Frame ``i`` registered from the prediction ``pred``, and its status."""
        base, c, reg, good = self.base, self.centre, self.reg, self.good
        prior = self.prior_for(i)
        m_pred = similarity_matrix(pred, c)
        if self.update_template and prev_tmpl is not base:
            rel = _register_in_roi(prev_tmpl, self.grays[i], m_pred, prior=prior, **reg)
            start = rel.matrix if good(rel) else m_pred
        else:
            rel, start = None, m_pred
        fit = _register_in_roi(base, self.grays[i], start, prior=prior, **reg)
        st = "tracked"
        if rel is not None and good(rel):
            drift = _corner_distance(fit.matrix, rel.matrix, self.box)
            if not good(fit) or drift > self.drift_tolerance:
                fit, st = rel, "relative"
        if good(fit):
            return fit, st
        det = self.detections[i] if self.detections is not None else None
        if det is None:
            return SimilarityFit(pred, m_pred, fit.ncc, fit.iterations, fit.coverage), "predicted"
        m_det = similarity_matrix(_from_detection(det, self.ref_bbox, c, pred[2]), c)
        fit = _register_in_roi(base, self.grays[i], m_det, prior=prior, **reg)
        if good(fit):
            return fit, "reinit"
        p_det = similarity_params(m_det, c)
        return SimilarityFit(p_det, m_det, fit.ncc, fit.iterations, fit.coverage), "detection"

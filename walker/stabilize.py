"""Camera stabilisation with an 8-parameter projective model (homography).

First preprocessing stage of the Cheng & Moura (1999) walker capture: every
frame is registered to a reference frame by a plane homography, so that the
static background lines up and the walker is the only thing that moves.

Conventions
-----------
* Images are indexed ``[row, col]``; a grey image is an ``(M, N)`` ``uint8``
  array, a colour frame ``(M, N, 3)`` ``uint8`` BGR (OpenCV order).
* Points are ``(x, y)`` pixels, x = column, y = row, origin at the centre of
  the top-left pixel (the OpenCV convention).
* A homography ``H`` is a ``(3, 3)`` float64 array acting on homogeneous
  points ``(x, y, 1)``. ``estimate_homography(ref, cur)`` returns the ``H``
  that maps *current-frame* coordinates to *reference* coordinates, so
  ``cv2.warpPerspective(cur, H, ref_size)`` lines ``cur`` up with ``ref``.
  ``H`` is normalised so that ``H[2, 2] == 1``.

Method
------
Sparse features (Shi-Tomasi corners) are detected on a downscaled grey copy
of the reference, tracked into the current frame with pyramidal Lucas-Kanade,
checked forward-backward, and fitted by RANSAC (``cv2.findHomography``), which
ends with a Levenberg-Marquardt polish on the inliers. An optional ECC
refinement (``cv2.findTransformECC`` with ``MOTION_HOMOGRAPHY``) follows. A
``mask`` keeps the walker's pixels out of the estimate.

:func:`stabilize_sequence` registers every frame to a *keyframe* (starting
with the reference frame), using the previous frame's homography to seed the
tracker, and composes ``H_i = H_key @ G_(i -> key)``. A new keyframe is taken
only when too few of the keyframe's features survive, so the error is chained
once per keyframe, not once per frame; for a fixed camera the reference stays
the keyframe and there is no drift at all. When registration to the keyframe
fails, the frame is registered to its predecessor (plain frame-to-frame
chaining) and becomes the new keyframe.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = [
    "Canvas",
    "HomographyInfo",
    "Stabilization",
    "StaticTest",
    "estimate_homography",
    "identity_stabilization",
    "static_camera_test",
    "stabilize_sequence",
    "to_gray",
    "transform_points",
]

# Lucas-Kanade and feature settings, in pixels of the downscaled work image.
_LK_WIN = (11, 11)
_LK_LEVELS = 3
_LK_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03)
_FB_MAX_ERR = 0.7  # forward-backward consistency, work pixels
_QUALITY = 0.005
_MIN_DISTANCE = 8


@dataclass(frozen=True)
class HomographyInfo:
    """Diagnostics of one homography estimate.

    Attributes
    ----------
    n_features : int
        Features detected in the reference (keyframe) image.
    n_tracked : int
        Features that were tracked and passed the forward-backward check and
        the masks.
    n_inliers : int
        RANSAC inliers among the tracked features.
    rms_px : float
        Root-mean-square reprojection error of the inliers, in full-resolution
        pixels (``nan`` when no fit was made).
    ecc : float or None
        Enhanced correlation coefficient after ECC refinement, or None when
        ECC was not run (or did not converge).
    ok : bool
        True when the estimate is trustworthy: enough inliers, and a
        well-conditioned ``H``.
    """

    n_features: int
    n_tracked: int
    n_inliers: int
    rms_px: float
    ecc: float | None
    ok: bool


@dataclass(frozen=True)
class Canvas:
    """A mosaic canvas in reference coordinates.

    Canvas pixel ``(col, row) = (x - x0, y - y0)`` shows reference point
    ``(x, y)``. For a fixed camera the canvas is the reference frame itself
    (``offset == (0, 0)``, ``shape`` = frame shape).

    Attributes
    ----------
    shape : (int, int)
        ``(rows, cols)`` of the canvas.
    offset : (float, float)
        ``(x0, y0)``: reference coordinates of canvas pixel ``[0, 0]``.
    """

    shape: tuple[int, int]
    offset: tuple[float, float]

    @property
    def transform(self) -> np.ndarray:
        """``(3, 3)`` translation mapping reference coordinates to canvas pixels."""
        x0, y0 = self.offset
        return np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])

    def frame_to_canvas(self, homography: np.ndarray) -> np.ndarray:
        """``(3, 3)`` map from frame pixels to canvas pixels for a frame->ref ``H``."""
        return self.transform @ np.asarray(homography, dtype=float)

    def warp(
        self,
        frame: np.ndarray,
        homography: np.ndarray,
        *,
        interpolation: int = cv2.INTER_LINEAR,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Warp one frame onto the canvas.

        Parameters
        ----------
        frame : (M, N) or (M, N, C) ndarray
            The frame.
        homography : (3, 3) array_like
            Frame -> reference homography.
        interpolation : int
            OpenCV interpolation flag.

        Returns
        -------
        image : (R, S) or (R, S, C) ndarray, same dtype as ``frame``
            The warped frame; 0 where the frame does not reach.
        valid : (R, S) ndarray of bool
            True on canvas pixels whose bilinear interpolation support lies
            wholly inside the frame.
        """
        rows, cols = self.shape
        m = self.frame_to_canvas(homography)
        if frame.shape[:2] == (rows, cols) and np.array_equal(m, np.eye(3)):
            # the identity (a still camera): what the warp gives, without warping
            return frame.copy(), np.ones((rows, cols), bool)
        image = cv2.warpPerspective(
            frame, m, (cols, rows), flags=interpolation, borderMode=cv2.BORDER_CONSTANT
        )
        # a canvas pixel is valid when its interpolation support lies inside the frame
        ones = np.full(frame.shape[:2], 255, np.uint8)
        reach = cv2.warpPerspective(
            ones, m, (cols, rows), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
        )
        return image, reach == 255

    def warp_into(
        self,
        frame: np.ndarray,
        homography: np.ndarray,
        image: np.ndarray,
        valid: np.ndarray,
        *,
        interpolation: int = cv2.INTER_LINEAR,
    ) -> None:
        """:meth:`warp` into arrays given (the same pixels, no new arrays).

        Parameters
        ----------
        frame : (M, N) or (M, N, C) ndarray
        homography : (3, 3) array_like
            Frame -> reference homography.
        image : (R, S), (R, S, 1) or (R, S, C) ndarray, C-contiguous, ``frame``'s dtype
            Receives the warped frame (an ``(R, S, 1)`` array for a grey frame).
        valid : (R, S) ndarray of bool
            Receives the valid canvas pixels.
        """
        rows, cols = self.shape
        dst = image.reshape(rows, cols) if frame.ndim == 2 else image  # a view
        if not (dst.flags.c_contiguous and dst.dtype == frame.dtype):
            raise ValueError("image must be C-contiguous, of the frame's dtype")
        m = self.frame_to_canvas(homography)
        if frame.shape[:2] == (rows, cols) and np.array_equal(m, np.eye(3)):
            dst[...] = frame
            valid[...] = True
            return
        out = cv2.warpPerspective(
            frame, m, (cols, rows), dst=dst, flags=interpolation, borderMode=cv2.BORDER_CONSTANT
        )
        if out is not dst and not np.shares_memory(out, dst):  # OpenCV reallocated it
            dst[...] = out.reshape(dst.shape)
        reach = cv2.warpPerspective(
            _full_255(frame.shape[:2]), m, (cols, rows), flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
        )  # fmt: skip
        np.equal(reach, 255, out=valid)

    @classmethod
    def covering(
        cls,
        homographies: np.ndarray,
        frame_shape: tuple[int, int],
        *,
        max_scale: float = 4.0,
    ) -> Canvas:
        """The smallest canvas that holds every frame warped into the reference.

        Parameters
        ----------
        homographies : (K, 3, 3) ndarray
            Frame -> reference homographies.
        frame_shape : (int, int)
            ``(rows, cols)`` of the frames.
        max_scale : float
            The canvas is clipped to ``max_scale`` times the frame size in each
            direction, centred on the reference frame, so that one bad
            homography cannot blow it up.
        """
        rows, cols = frame_shape
        corners = np.array(
            [[0, 0], [cols - 1, 0], [cols - 1, rows - 1], [0, rows - 1]], dtype=float
        )
        pts = np.concatenate([transform_points(h, corners) for h in homographies])
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        lo = np.minimum(pts.min(axis=0), 0.0)
        hi = np.maximum(pts.max(axis=0), [cols - 1, rows - 1])
        half = (max_scale - 1.0) / 2.0
        lo = np.maximum(lo, [-half * cols, -half * rows])
        hi = np.minimum(hi, [(1 + half) * cols - 1, (1 + half) * rows - 1])
        # canvas pixel j covers [j - 1/2, j + 1/2): round the extremes to pixels
        x0, y0 = np.floor(lo + 0.5)
        x1, y1 = np.ceil(hi - 0.5)
        return cls(shape=(int(y1 - y0) + 1, int(x1 - x0) + 1), offset=(float(x0), float(y0)))


_FULL: dict[tuple[int, int], np.ndarray] = {}


def _full_255(shape: tuple[int, int]) -> np.ndarray:
    """A read-only ``(M, N)`` uint8 image of 255s (the frame whose warp is the valid
    region of :meth:`Canvas.warp`), one per shape."""
    if shape not in _FULL:
        ones = np.full(shape, 255, np.uint8)
        ones.flags.writeable = False
        _FULL.clear()  # one frame size per clip
        _FULL[shape] = ones
    return _FULL[shape]


@dataclass(frozen=True)
class Stabilization:
    """Result of :func:`stabilize_sequence`.

    Attributes
    ----------
    homographies : (K, 3, 3) ndarray of float64
        Frame -> reference homographies, one per frame.
    canvas : Canvas
        A canvas in reference coordinates covering every frame.
    infos : list of HomographyInfo
        Diagnostics per frame (the reference frame gets a perfect entry).
    keyframes : list of int
        Frame indices used as keyframes, in the order they were taken.
    """

    homographies: np.ndarray
    canvas: Canvas
    infos: list[HomographyInfo]
    keyframes: list[int]

    def warp(self, frame: np.ndarray, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Warp frame ``index`` onto the canvas; see :meth:`Canvas.warp`."""
        return self.canvas.warp(frame, self.homographies[index])


# --------------------------------------------------------------------------- helpers


def to_gray(image: np.ndarray) -> np.ndarray:
    """Grey ``uint8`` copy (or view) of a frame.

    Parameters
    ----------
    image : (M, N) or (M, N, 3) ndarray of uint8
        Grey image or BGR colour frame.

    Returns
    -------
    (M, N) ndarray of uint8
    """
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise TypeError(f"expected a uint8 image, got dtype {image.dtype}")
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.ndim == 3 and image.shape[2] == 1:
        return image[:, :, 0]
    raise ValueError(f"expected an (M, N) or (M, N, 3) image, got shape {image.shape}")


def transform_points(homography: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a homography to ``(x, y)`` points.

    Parameters
    ----------
    homography : (3, 3) array_like
    points : (K, 2) array_like of float
        ``(x, y)`` pixels.

    Returns
    -------
    (K, 2) ndarray of float64
    """
    h = np.asarray(homography, dtype=float)
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    q = p @ h[:, :2].T + h[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return q[:, :2] / q[:, 2:3]


def _area_shrink(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``cv2.resize(image, size, interpolation=cv2.INTER_AREA)``, bit for bit
    (:func:`walker.capture.video.area_shrink`: a numba kernel for shrinks by a factor
    in (1, 2), such as the 480x360 -> 320x240 of a 640x480 video's work image)."""
    from walker.capture.video import area_shrink

    return area_shrink(image, size)


def _scale_matrix(f: float) -> np.ndarray:
    return np.diag([f, f, 1.0])


def _normalise(h: np.ndarray) -> np.ndarray:
    return h / h[2, 2]


def _work_factor(shape: tuple[int, ...], work_size: int | None) -> float:
    if work_size is None:
        return 1.0
    return min(1.0, float(work_size) / max(shape[0], shape[1]))


_NEXT = np.array([1, 2, 3, 0])


def _well_conditioned(h: np.ndarray, shape: tuple[int, int]) -> bool:
    """True when ``h`` maps the frame to a plausible (convex, not folded) quad."""
    if not np.isfinite(h).all():
        return False
    rows, cols = shape
    corners = np.array([[0, 0, 1], [cols, 0, 1], [cols, rows, 1], [0, rows, 1]], dtype=float)
    q = corners @ h.T
    if (q[:, 2] <= 1e-6 * np.abs(q[:, 2]).max()).any():
        return False
    p = q[:, :2] / q[:, 2:3]
    # x[_NEXT] is np.roll(x, -1) along the first axis (the next corner), without its overhead
    area = 0.5 * (np.dot(p[:, 0], p[_NEXT, 1]) - np.dot(p[:, 1], p[_NEXT, 0]))
    ratio = area / (rows * cols)
    if not 0.2 < ratio < 5.0:
        return False
    # convexity: all cross products of consecutive edges have the same sign
    e = p[_NEXT] - p
    cross = e[:, 0] * e[_NEXT, 1] - e[:, 1] * e[_NEXT, 0]
    return bool((cross > 0).all() or (cross < 0).all())


class _Prepared:
    """A frame's downscaled grey copy, its mask and (lazily) its features."""

    def __init__(
        self,
        gray: np.ndarray,
        factor: float,
        exclude: np.ndarray | None,
        max_features: int,
    ) -> None:
        self.shape = gray.shape
        rows, cols = gray.shape
        if factor < 1.0:
            size = (max(1, round(cols * factor)), max(1, round(rows * factor)))
            small = _area_shrink(gray, size)
        else:
            small = gray
        # full -> work pixel map; resize keeps pixel centres: x_s = sx (x + 1/2) - 1/2
        sx, sy = small.shape[1] / cols, small.shape[0] / rows
        self.to_small = np.array([[sx, 0, 0.5 * (sx - 1)], [0, sy, 0.5 * (sy - 1)], [0, 0, 1.0]])
        self.scale = 0.5 * (sx + sy)
        self.small = small
        self.gray = gray
        if exclude is not None:
            ex = np.asarray(exclude, dtype=bool)
            if ex.shape != gray.shape:
                raise ValueError(f"mask shape {ex.shape} does not match image {gray.shape}")
            ex8 = ex.view(np.uint8) * np.uint8(255)
            if factor < 1.0:
                ex8 = _area_shrink(ex8, small.shape[::-1])
            self.exclude_small: np.ndarray | None = ex8 > 0
        else:
            self.exclude_small = None
        self.max_features = max_features
        self._features: np.ndarray | None = None

    @property
    def features(self) -> np.ndarray:
        """``(K, 1, 2)`` float32 Shi-Tomasi corners, work-image ``(x, y)``."""
        if self._features is None:
            use = None
            if self.exclude_small is not None:
                use = np.where(self.exclude_small, 0, 255).astype(np.uint8)
            pts = cv2.goodFeaturesToTrack(
                self.small,
                maxCorners=self.max_features,
                qualityLevel=_QUALITY,
                minDistance=_MIN_DISTANCE,
                mask=use,
                blockSize=5,
            )
            if pts is None:
                pts = np.empty((0, 1, 2), np.float32)
            self._features = pts.astype(np.float32)
        return self._features

    def excluded(self, pts: np.ndarray) -> np.ndarray:
        """Bool per ``(K, 2)`` work-image point: inside this frame's mask (or outside)."""
        h, w = self.small.shape
        xi = np.rint(pts[:, 0]).astype(int)
        yi = np.rint(pts[:, 1]).astype(int)
        out = (xi < 0) | (yi < 0) | (xi >= w) | (yi >= h)
        if self.exclude_small is not None:
            inside = ~out
            out[inside] = self.exclude_small[yi[inside], xi[inside]]
        return out


def _register(
    ref: _Prepared,
    cur: _Prepared,
    init: np.ndarray | None,
    *,
    ransac_threshold: float,
    min_inliers: int,
    refine_ecc: bool,
) -> tuple[np.ndarray, HomographyInfo]:
    """Core of :func:`estimate_homography` on prepared frames (full-res ``H``)."""
    s = ref.to_small
    s_inv = np.linalg.inv(s)
    p_ref = ref.features
    n_feat = len(p_ref)
    fallback = np.eye(3) if init is None else init.copy()

    def failed(n_tracked: int) -> tuple[np.ndarray, HomographyInfo]:
        return fallback, HomographyInfo(n_feat, n_tracked, 0, float("nan"), None, False)

    if n_feat < 4:
        return failed(0)
    lk = dict(winSize=_LK_WIN, maxLevel=_LK_LEVELS, criteria=_LK_CRITERIA)
    if init is not None:
        # seed the tracker: reference point -> current frame through init^-1
        g = s @ np.linalg.inv(init) @ s_inv
        guess = transform_points(g, p_ref.reshape(-1, 2)).astype(np.float32).reshape(-1, 1, 2)
        p_cur, st, _ = cv2.calcOpticalFlowPyrLK(
            ref.small, cur.small, p_ref, guess.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk
        )
    else:
        p_cur, st, _ = cv2.calcOpticalFlowPyrLK(ref.small, cur.small, p_ref, None, **lk)
    p_back, st2, _ = cv2.calcOpticalFlowPyrLK(
        cur.small, ref.small, p_cur, p_ref.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk
    )
    a = p_ref.reshape(-1, 2)
    b = p_cur.reshape(-1, 2)
    fb = np.linalg.norm(p_back.reshape(-1, 2) - a, axis=1)
    good = (st.ravel() == 1) & (st2.ravel() == 1) & (fb < _FB_MAX_ERR) & ~cur.excluded(b)
    a, b = a[good], b[good]
    n_tracked = len(a)
    if n_tracked < max(4, min_inliers):
        return failed(n_tracked)
    h_small, inl = cv2.findHomography(b, a, cv2.RANSAC, ransac_threshold, maxIters=2000)
    if h_small is None:
        return failed(n_tracked)
    inl = inl.ravel().astype(bool)
    n_in = int(inl.sum())
    if n_in >= 8:
        # least-squares polish on the inliers only (method 0 = all points)
        h_ls, _ = cv2.findHomography(b[inl], a[inl], 0)
        if h_ls is not None:
            h_small = h_ls
    resid = transform_points(h_small, b[inl]) - a[inl]
    rms = float(np.sqrt(np.mean(np.sum(resid**2, axis=1)))) / ref.scale if n_in else float("nan")
    h = _normalise(s_inv @ h_small @ s)
    ecc_value: float | None = None
    if refine_ecc:
        h, ecc_value = _refine_ecc(ref, cur, h)
    ok = (
        n_in >= min_inliers
        and n_in >= 0.25 * n_tracked
        and _well_conditioned(h, ref.shape)
        and (ecc_value is None or ecc_value > 0.5)
    )
    return h, HomographyInfo(n_feat, n_tracked, n_in, rms, ecc_value, bool(ok))


def _refine_ecc(ref: _Prepared, cur: _Prepared, h: np.ndarray) -> tuple[np.ndarray, float | None]:
    """ECC (Evangelidis & Psarakis 2008) polish of a cur -> ref homography, full resolution.

    ECC finds ``W`` with ``cur(W x) ~ ref(x)``, i.e. ``W`` maps reference to
    current coordinates, ``W = H^-1``.
    """
    w = np.linalg.inv(h).astype(np.float32)
    w /= w[2, 2]
    mask = None
    if cur.exclude_small is not None or ref.exclude_small is not None:
        rows, cols = cur.shape
        bad = np.zeros((rows, cols), np.uint8)
        for prep, m in ((cur, None), (ref, h)):
            if prep.exclude_small is None:
                continue
            ex = prep.exclude_small.view(np.uint8) * np.uint8(255)
            ex = cv2.resize(ex, (cols, rows), interpolation=cv2.INTER_NEAREST)
            if m is not None:  # reference mask -> current coordinates
                ex = cv2.warpPerspective(
                    ex, np.linalg.inv(m), (cols, rows), flags=cv2.INTER_NEAREST
                )
            bad |= ex
        mask = np.where(bad > 0, 0, 255).astype(np.uint8)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-6)
    try:
        value, w = cv2.findTransformECC(
            ref.gray, cur.gray, w, cv2.MOTION_HOMOGRAPHY, criteria, mask, 5
        )
    except cv2.error:
        return h, None
    h_new = np.linalg.inv(w.astype(np.float64))
    return _normalise(h_new), float(value)


def _zoom_rotation(h: np.ndarray) -> float:
    """Largest of |log scale| and |rotation| (radians) of ``h``'s linear part."""
    a = h[:2, :2] / h[2, 2]
    scale = np.sqrt(abs(np.linalg.det(a)))
    angle = np.arctan2(a[1, 0] - a[0, 1], a[0, 0] + a[1, 1])
    return float(max(abs(np.log(max(scale, 1e-12))), abs(angle)))


def _check_gray(name: str, image: np.ndarray) -> np.ndarray:
    image = to_gray(np.asarray(image))
    if min(image.shape) < 16:
        raise ValueError(f"{name} is too small: {image.shape}")
    return np.ascontiguousarray(image)


# --------------------------------------------------------------------------- public API


def estimate_homography(
    ref_gray: np.ndarray,
    cur_gray: np.ndarray,
    mask: np.ndarray | None = None,
    *,
    ref_mask: np.ndarray | None = None,
    init: np.ndarray | None = None,
    max_features: int = 120,
    work_size: int | None = 320,
    ransac_threshold: float = 1.0,
    min_inliers: int = 15,
    refine_ecc: bool = False,
) -> tuple[np.ndarray, HomographyInfo]:
    """Homography mapping current-frame pixels onto reference pixels.

    Parameters
    ----------
    ref_gray, cur_gray : (M, N) ndarray of uint8
        Reference and current images (grey; a ``(M, N, 3)`` BGR frame is
        converted).
    mask : (M, N) ndarray of bool, optional
        True on *current-frame* pixels to leave out of the estimate (the
        moving walker's region).
    ref_mask : (M, N) ndarray of bool, optional
        The same for the reference image.
    init : (3, 3) array_like, optional
        Initial guess of the current -> reference homography; it seeds the
        feature tracker, so large known motions are recovered.
    max_features : int
        Number of Shi-Tomasi corners to track.
    work_size : int or None
        Features are tracked on a copy downscaled so that its longer side is
        at most ``work_size`` pixels (None: full resolution). The returned
        ``H`` is in full-resolution pixels.
    ransac_threshold : float
        RANSAC inlier threshold in work-image pixels.
    min_inliers : int
        Fewer inliers than this make ``info.ok`` False.
    refine_ecc : bool
        Polish the estimate by ECC (``cv2.findTransformECC``,
        ``MOTION_HOMOGRAPHY``) at full resolution. Slower (tens of ms at
        320x240) and more precise on well-textured scenes.

    Returns
    -------
    H : (3, 3) ndarray of float64
        Maps current ``(x, y)`` to reference ``(x, y)``; ``H[2, 2] == 1``.
        When the estimate fails it is ``init`` (or the identity) and
        ``info.ok`` is False.
    info : HomographyInfo
        Diagnostics.

    Examples
    --------
    >>> import numpy as np, cv2
    >>> rng = np.random.default_rng(0)
    >>> ref = cv2.GaussianBlur(rng.integers(0, 256, (240, 320), dtype=np.uint8), (0, 0), 2)
    >>> ref = cv2.normalize(ref, None, 0, 255, cv2.NORM_MINMAX)
    >>> shift = np.array([[1, 0, 3.0], [0, 1, -2.0], [0, 0, 1]])
    >>> cur = cv2.warpPerspective(ref, np.linalg.inv(shift), (320, 240))
    >>> H, info = estimate_homography(ref, cur)
    >>> bool(info.ok), np.round(H[:2, 2], 1).tolist()
    (True, [3.0, -2.0])
    """
    ref = _check_gray("ref_gray", ref_gray)
    cur = _check_gray("cur_gray", cur_gray)
    if ref.shape != cur.shape:
        raise ValueError(f"image shapes differ: {ref.shape} vs {cur.shape}")
    if max_features < 8:
        raise ValueError("max_features must be at least 8")
    h0 = None
    if init is not None:
        h0 = np.asarray(init, dtype=float)
        if h0.shape != (3, 3):
            raise ValueError(f"init must be (3, 3), got {h0.shape}")
        h0 = _normalise(h0)
    f = _work_factor(ref.shape, work_size)
    p_ref = _Prepared(ref, f, ref_mask, max_features)
    p_cur = _Prepared(cur, f, mask, max_features)
    return _register(
        p_ref,
        p_cur,
        h0,
        ransac_threshold=ransac_threshold,
        min_inliers=min_inliers,
        refine_ecc=refine_ecc,
    )


def stabilize_sequence(
    frames: Sequence[np.ndarray] | np.ndarray,
    ref_index: int = 0,
    walker_masks: Sequence[np.ndarray | None] | None = None,
    *,
    max_features: int = 120,
    work_size: int | None = 320,
    renew_fraction: float = 0.5,
    max_key_change: float = 0.08,
    ransac_threshold: float = 1.0,
    min_inliers: int = 15,
    refine_ecc: bool = False,
    max_canvas_scale: float = 4.0,
    progress: Callable[[int, int], None] | None = None,
) -> Stabilization:
    """Register every frame of a sequence to a reference frame.

    Parameters
    ----------
    frames : sequence of (M, N) or (M, N, 3) ndarray of uint8, or (K, M, N[, 3]) ndarray
        The video, grey or BGR.
    ref_index : int
        Index of the reference frame (its homography is the identity).
    walker_masks : sequence of ((M, N) ndarray of bool or None), optional
        Per frame, True on pixels to leave out (the walker, other movers).
    max_features, work_size, ransac_threshold, min_inliers, refine_ecc
        As in :func:`estimate_homography`.
    renew_fraction : float
        A frame becomes the new keyframe when fewer than this fraction of the
        keyframe's features are still inliers.
    max_key_change : float
        A frame also becomes the new keyframe when its zoom (``|log scale|``)
        or rotation (radians) relative to the keyframe exceeds this: the
        tracker's square windows do not follow large zooms and rotations.
    max_canvas_scale : float
        See :meth:`Canvas.covering`.
    progress : callable, optional
        ``progress(done, total)``: called before each frame is registered
        (``done`` of the ``total`` frames other than the reference done).

    Returns
    -------
    Stabilization
        ``homographies`` ``(K, 3, 3)`` frame -> reference, the covering
        ``canvas``, per-frame ``infos`` and the ``keyframes`` used.

    Notes
    -----
    Frames after ``ref_index`` are processed forward, frames before it
    backward, both starting from the reference as keyframe. Frame ``i`` is
    registered to the current keyframe ``k`` with the tracker seeded by
    ``H_k^-1 @ H_(i-1)`` (the previous frame's pose), giving
    ``H_i = H_k @ G``; when that fails, ``i`` is registered to frame ``i-1``
    and ``H_i = H_(i-1) @ G``. When both fail, ``H_i = H_(i-1)`` and
    ``infos[i].ok`` is False.
    """
    n = len(frames)
    if n == 0:
        raise ValueError("no frames")
    if not -n <= ref_index < n:
        raise IndexError(f"ref_index {ref_index} out of range for {n} frames")
    ref_index %= n
    if walker_masks is not None and len(walker_masks) != n:
        raise ValueError(f"{len(walker_masks)} walker masks for {n} frames")
    if not 0.0 < renew_fraction < 1.0:
        raise ValueError("renew_fraction must be in (0, 1)")
    shape = to_gray(np.asarray(frames[0])).shape
    f = _work_factor(shape, work_size)
    cache: dict[int, _Prepared] = {}

    def prep(i: int) -> _Prepared:
        if i not in cache:
            gray = _check_gray(f"frames[{i}]", frames[i])
            if gray.shape != shape:
                raise ValueError(f"frames[{i}] has shape {gray.shape}, expected {shape}")
            m = None if walker_masks is None else walker_masks[i]
            cache[i] = _Prepared(gray, f, m, max_features)
        return cache[i]

    kw = dict(ransac_threshold=ransac_threshold, min_inliers=min_inliers, refine_ecc=refine_ecc)
    hs = np.zeros((n, 3, 3))
    hs[ref_index] = np.eye(3)
    perfect = HomographyInfo(0, 0, 0, 0.0, None, True)
    infos: list[HomographyInfo | None] = [None] * n
    infos[ref_index] = perfect
    keyframes = [ref_index]
    done = 0
    for order in (range(ref_index + 1, n), range(ref_index - 1, -1, -1)):
        key, prev = ref_index, ref_index
        for i in order:
            if progress is not None:
                progress(done, n - 1)
            done += 1
            k_prep, c_prep = prep(key), prep(i)
            init = np.linalg.inv(hs[key]) @ hs[prev]
            g, info = _register(k_prep, c_prep, init, **kw)
            if info.ok:
                hs[i] = _normalise(hs[key] @ g)
                renew = info.n_inliers < renew_fraction * max(info.n_features, 1) or (
                    _zoom_rotation(g) > max_key_change
                )
            else:
                # fall back to frame-to-frame chaining from the predecessor
                g, info = _register(prep(prev), c_prep, np.eye(3), **kw)
                hs[i] = _normalise(hs[prev] @ g) if info.ok else hs[prev]
                renew = True
            infos[i] = info
            if renew:
                key = i
                keyframes.append(i)
            prev = i
            for j in [j for j in cache if j not in (key, prev, ref_index)]:
                del cache[j]
        cache = {ref_index: cache[ref_index]} if ref_index in cache else {}
    canvas = Canvas.covering(hs, shape, max_scale=max_canvas_scale)
    return Stabilization(
        homographies=hs,
        canvas=canvas,
        infos=[i if i is not None else perfect for i in infos],
        keyframes=keyframes,
    )


# --------------------------------------------------------------------------- static cameras


@dataclass(frozen=True)
class StaticTest:
    """Result of :func:`static_camera_test`.

    Attributes
    ----------
    static : bool
        True when the frames are explained by a still camera.
    changed : float
        The 90th percentile over the sampled frames of the fraction of
        pixels that differ from the per-pixel median of the samples by more
        than the threshold (the walker alone covers a few per cent).
    samples : int
        Frames compared.
    """

    static: bool
    changed: float
    samples: int


def static_camera_test(
    frames: Sequence[np.ndarray] | np.ndarray,
    *,
    samples: int = 24,
    work_width: int = 160,
    threshold: float = 12.0,
    max_changed: float = 0.15,
) -> StaticTest:
    """Whether a camera is still, from the frames alone (no registration).

    With a still camera every background pixel keeps its value, so the
    per-pixel median of a few frames spread over the clip is the background
    and each frame differs from it only where the walker (or another mover)
    is. ``samples`` frames, grey, downscaled to ``work_width`` columns and
    blurred (sigma 1 px, against noise), are compared with their median; the
    camera is still when, in 90 % of them, at most ``max_changed`` of the
    pixels differ by more than ``threshold`` grey levels. A camera that pans
    or zooms over any texture changes most pixels; a shake of a pixel over a
    textured scene changes the edges, which are more than 15 % of the pixels
    of a textured scene (the moving cameras of the standard scenes: 0.37–0.56;
    their static camera 0.017, the room scenes of :mod:`walker.synth`
    0.012–0.037; the street with a 0.8 px shake 0.07, still counted as still:
    the background's spread absorbs the shake).

    Why: on a plain wall the stabiliser's features sit on the walker, and the
    homographies follow her: a still camera seems to move, and detection
    against the misregistered background fails.
    """
    n = len(frames)
    if n == 0:
        raise ValueError("no frames")
    idx = np.unique(np.linspace(0, n - 1, min(samples, n)).round().astype(int))
    g0 = to_gray(np.asarray(frames[0]))
    f = min(1.0, work_width / g0.shape[1])
    size = (max(1, round(g0.shape[1] * f)), max(1, round(g0.shape[0] * f)))
    stack = []
    for i in idx:
        g = to_gray(np.asarray(frames[int(i)]))
        g = cv2.resize(g, size, interpolation=cv2.INTER_AREA) if f < 1.0 else g
        stack.append(cv2.GaussianBlur(g, (0, 0), 1.0))
    arr = np.stack(stack).astype(np.int16)
    med = np.median(arr, axis=0)
    changed = (np.abs(arr - med[None]) > threshold).mean(axis=(1, 2))
    c90 = float(np.percentile(changed, 90)) if changed.size > 1 else 1.0
    return StaticTest(
        static=bool(idx.size >= 3 and c90 <= max_changed), changed=c90, samples=int(idx.size)
    )


def identity_stabilization(n: int, frame_shape: tuple[int, int]) -> Stabilization:
    """The :class:`Stabilization` of a still camera: every homography the identity."""
    hs = np.repeat(np.eye(3)[None], n, axis=0)
    info = HomographyInfo(0, 0, 0, 0.0, None, True)
    return Stabilization(
        homographies=hs,
        canvas=Canvas.covering(hs, frame_shape),
        infos=[info] * n,
        keyframes=[0],
    )

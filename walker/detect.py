"""Walker detection by background registration and motion.

Second preprocessing stage of the Cheng & Moura (1999) walker capture. The
stabilised frames (see :mod:`walker.stabilize`) are stacked on a mosaic canvas
and their per-pixel temporal median is the background; the walker is what
differs from the background warped back into each frame, confirmed by
frame-difference motion, cleaned by morphology, and picked among the
connected components by a Viterbi search for the track that is tall, large,
moving, continuous over time, and walks (travels sideways).

Conventions
-----------
* Images are indexed ``[row, col]``: a frame is ``(M, N)`` grey or
  ``(M, N, 3)`` BGR ``uint8``; masks are ``(M, N)`` bool.
* Points are ``(x, y)`` pixels (x = column); a bounding box is
  ``(x, y, w, h)`` in integer pixels, ``x, y`` the top-left pixel, as
  returned by ``cv2.connectedComponentsWithStats``.
* Homographies map frame pixels to reference pixels (``walker.stabilize``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from walker._kernels import background_median, gain_fit, gain_fit_channels, percentiles
from walker.stabilize import Canvas

__all__ = [
    "Background",
    "Candidate",
    "Detection",
    "build_background",
    "detect_walker",
    "foreground_mask",
    "motion_mask",
    "walker_candidates",
]

_MAD_TO_SIGMA = 1.4826
_GAIN_PERCENTILES = np.array([2.0, 98.0])


@dataclass(frozen=True)
class Background:
    """A background mosaic on a canvas in reference coordinates.

    Attributes
    ----------
    image : (R, S) or (R, S, C) ndarray of uint8
        Per-pixel temporal median of the stabilised frames.
    spread : (R, S) ndarray of float32
        Robust temporal standard deviation (1.4826 x median absolute
        deviation, largest over channels); large where the scene itself moves
        (foliage, flicker).
    valid : (R, S) ndarray of bool
        True where enough frames observed the pixel.
    canvas : Canvas
        The canvas the mosaic lives on.
    """

    image: np.ndarray
    spread: np.ndarray
    valid: np.ndarray
    canvas: Canvas

    def in_frame(
        self, homography: np.ndarray, frame_shape: tuple[int, int]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The background seen by a frame.

        Parameters
        ----------
        homography : (3, 3) array_like
            The frame's frame -> reference homography.
        frame_shape : (int, int)
            ``(rows, cols)`` of the frame.

        Returns
        -------
        image : (M, N) or (M, N, C) ndarray of uint8
        spread : (M, N) ndarray of float32
        valid : (M, N) ndarray of bool
        """
        rows, cols = frame_shape
        m = self.canvas.frame_to_canvas(homography)
        size = (cols, rows)
        if _is_identity(m) and self.image.shape[:2] == (rows, cols):
            return self.image, self.spread, self.valid
        inv = cv2.WARP_INVERSE_MAP
        image = self.image_in_frame(homography, frame_shape)
        spread = cv2.warpPerspective(self.spread, m, size, flags=cv2.INTER_LINEAR | inv)
        valid = cv2.warpPerspective(
            self.valid.view(np.uint8), m, size, flags=cv2.INTER_NEAREST | inv
        ).astype(bool)
        return image, spread, valid

    def image_in_frame(self, homography: np.ndarray, frame_shape: tuple[int, int]) -> np.ndarray:
        """The background image seen by a frame: the ``image`` of :meth:`in_frame`
        alone (the resynthesis needs no spread or validity)."""
        rows, cols = frame_shape
        m = self.canvas.frame_to_canvas(homography)
        if _is_identity(m) and self.image.shape[:2] == (rows, cols):
            return self.image
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        return cv2.warpPerspective(self.image, m, (cols, rows), flags=flags)


@dataclass(frozen=True)
class Candidate:
    """A connected foreground component, a possible walker.

    Attributes
    ----------
    label : int
        Its label in the label image it came from.
    bbox : (int, int, int, int)
        ``(x, y, w, h)``.
    centroid : (float, float)
        ``(x, y)``.
    area : int
        Pixel count.
    motion : float
        Fraction of its pixels that moved between neighbouring frames.
    """

    label: int
    bbox: tuple[int, int, int, int]
    centroid: tuple[float, float]
    area: int
    motion: float


@dataclass(frozen=True)
class Detection:
    """The walker in one frame.

    Attributes
    ----------
    bbox : (int, int, int, int)
        ``(x, y, w, h)`` of the walker's blob, frame pixels.
    mask : (M, N) ndarray of bool
        The walker's pixels.
    centroid : (float, float)
        ``(x, y)`` centre of mass of ``mask``.
    area : int
        ``mask.sum()``.
    motion : float
        Fraction of the blob that moved between neighbouring frames.
    """

    bbox: tuple[int, int, int, int]
    mask: np.ndarray
    centroid: tuple[float, float]
    area: int
    motion: float


# --------------------------------------------------------------------------- helpers


_EYE3 = np.eye(3)


def _is_identity(m: np.ndarray, tol: float = 1e-9) -> bool:
    # np.allclose(m / m[2, 2], eye, atol=tol, rtol=0) without its overhead (NaN: False)
    return bool((np.abs(m / m[2, 2] - _EYE3) <= tol).all())


def _check_frames(frames: Sequence[np.ndarray] | np.ndarray) -> tuple[int, tuple[int, ...]]:
    n = len(frames)
    if n == 0:
        raise ValueError("no frames")
    first = np.asarray(frames[0])
    if first.dtype != np.uint8:
        raise TypeError(f"frames must be uint8, got {first.dtype}")
    if first.ndim not in (2, 3) or (first.ndim == 3 and first.shape[2] not in (1, 3)):
        raise ValueError(f"frames must be (M, N) or (M, N, 3), got {first.shape}")
    return n, first.shape


def _check_homographies(homographies: np.ndarray, n: int) -> np.ndarray:
    hs = np.asarray(homographies, dtype=float)
    if hs.shape != (n, 3, 3):
        raise ValueError(f"homographies must have shape ({n}, 3, 3), got {hs.shape}")
    return hs


def _absdiff_max(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-pixel largest absolute difference over channels, ``(M, N)`` uint8."""
    d = cv2.absdiff(a, b)
    if d.ndim == 3:
        chans = cv2.split(d)  # cv2.max is much faster than ndarray.max(axis=2)
        d = chans[0]
        for c in chans[1:]:
            d = cv2.max(d, c)
    return d


def _ellipse(w: int, h: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (max(1, w), max(1, h)))


def _fill_holes(mask8: np.ndarray) -> np.ndarray:
    """Fill holes of a 0/255 mask (pixels not reachable from the border)."""
    rows, cols = mask8.shape
    padded = np.zeros((rows + 2, cols + 2), np.uint8)
    padded[1:-1, 1:-1] = mask8
    ff_mask = np.zeros((rows + 4, cols + 4), np.uint8)
    cv2.floodFill(padded, ff_mask, (0, 0), 255)
    holes = padded[1:-1, 1:-1] == 0
    out = mask8.copy()
    out[holes] = 255
    return out


def _compensate_gain(frame: np.ndarray, bg: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Background with its tones mapped to the frame's: a robust gain and offset per channel.

    ``frame ~ gain * background + offset`` is fitted by iteratively trimmed
    least squares on a subsample of the observed pixels, starting from the
    identity: pixels that disagree (the walker, other movers) are dropped as
    outliers, while an exposure or flare change of the whole frame is
    followed.
    """
    channels = 1 if frame.ndim == 2 else frame.shape[2]
    step = max(2, int(np.sqrt(frame.shape[0] * frame.shape[1] / 4000.0)))  # ~4000 samples
    fits: list[tuple[float, float, float, float]] = []  # gain, offset, 2 and 98 % of bg
    if frame.ndim == 3 and frame.dtype == np.uint8 and bg.dtype == np.uint8:
        # the subsample and every channel's fit in one kernel (NumPy twin:
        # gain_fit_channels_ref, the expressions of the branch below)
        n, gains, offsets, pct = gain_fit_channels(
            np.ascontiguousarray(frame),
            np.ascontiguousarray(bg),
            np.ascontiguousarray(valid, dtype=bool),
            step,
            _GAIN_PERCENTILES,
        )
        if n < 200:
            return bg
        fits = [(gains[c], offsets[c], pct[c, 0], pct[c, 1]) for c in range(channels)]
    else:
        f = frame[::step, ::step].reshape(-1, channels)
        b = bg[::step, ::step].reshape(-1, channels)
        v = valid[::step, ::step].ravel()
        if v.sum() < 200:
            return bg
        f = f[v].astype(np.float64)
        b = b[v].astype(np.float64)
        for c in range(channels):
            x, y = np.ascontiguousarray(b[:, c]), np.ascontiguousarray(f[:, c])
            # trimmed least squares, 3 rounds from the identity (NumPy twin: gain_fit_ref)
            gain, offset = gain_fit(x, y)
            lo, hi = percentiles(x, _GAIN_PERCENTILES)  # np.percentile(x, [2, 98])
            fits.append((gain, offset, lo, hi))
    luts = []
    changed = False
    levels = np.arange(256, dtype=np.float64)
    for gain, offset, lo, hi in fits:
        ends = gain * np.array([lo, hi]) + offset - np.array([lo, hi])
        changed |= bool(np.abs(ends).max() >= 2.0)
        luts.append(np.clip(gain * levels + offset, 0, 255).round().astype(np.uint8))
    if not changed:
        return bg
    if bg.ndim == 2:
        return cv2.LUT(bg, luts[0])
    # one call with a table per channel (the same as a LUT per channel, merged)
    return cv2.LUT(bg, np.stack(luts, axis=-1).reshape(256, 1, channels))


# --------------------------------------------------------------------------- background


def build_background(
    frames: Sequence[np.ndarray] | np.ndarray,
    homographies: np.ndarray,
    canvas: Canvas,
    *,
    max_samples: int = 60,
    min_observations: int = 3,
    exclude_masks: Sequence[np.ndarray | None] | None = None,
) -> Background:
    """Temporal-median background mosaic of stabilised frames.

    Parameters
    ----------
    frames : sequence of (M, N) or (M, N, 3) ndarray of uint8
        The video.
    homographies : (K, 3, 3) array_like
        Frame -> reference homographies (``Stabilization.homographies``).
    canvas : Canvas
        Canvas to build the mosaic on (``Stabilization.canvas``).
    max_samples : int
        At most this many frames, evenly spaced, enter the median.
    min_observations : int
        Canvas pixels seen by fewer sampled frames are marked invalid.
    exclude_masks : sequence of ((M, N) ndarray of bool or None), optional
        Per frame, True on pixels that must not enter the median (e.g. a
        previous pass's walker detections).

    Returns
    -------
    Background
        Median image, robust spread and validity on ``canvas``. Unobserved
        pixels are 0 in ``image`` and False in ``valid``.

    Notes
    -----
    The median ignores unobserved pixels: each pixel's samples are sorted with
    the missing ones last and the middle of the observed ones is taken. A
    walker that covers a pixel in fewer than half of the sampled frames does
    not show in the background.
    """
    n, shape = _check_frames(frames)
    hs = _check_homographies(homographies, n)
    if max_samples < 1 or min_observations < 1:
        raise ValueError("max_samples and min_observations must be positive")
    if exclude_masks is not None and len(exclude_masks) != n:
        raise ValueError(f"{len(exclude_masks)} exclude masks for {n} frames")
    idx = np.unique(np.linspace(0, n - 1, min(n, max_samples)).round().astype(int))
    rows, cols = canvas.shape
    channels = 1 if len(shape) == 2 else shape[2]
    stack = np.zeros((len(idx), rows, cols, channels), np.uint8)
    observed = np.zeros((len(idx), rows, cols), bool)
    for j, i in enumerate(idx):
        frame = np.asarray(frames[i])
        if frame.shape != shape:
            raise ValueError(f"frames[{i}] has shape {frame.shape}, expected {shape}")
        image, valid = canvas.warp(frame, hs[i])
        if exclude_masks is not None and exclude_masks[i] is not None:
            ex = np.asarray(exclude_masks[i], dtype=bool).view(np.uint8)
            ex_c, _ = canvas.warp(ex, hs[i], interpolation=cv2.INTER_NEAREST)
            valid &= ex_c == 0
        stack[j] = image.reshape(rows, cols, channels)
        observed[j] = valid
    count = observed.sum(axis=0)
    # per pixel: median, and 1.4826 x median absolute deviation (largest over channels)
    image, spread = background_median(stack, observed)
    valid = count >= min_observations
    image[~valid] = 0
    spread[~valid] = 0.0
    if channels == 1 and len(shape) == 2:
        image = image[:, :, 0]
    return Background(image=image, spread=spread, valid=valid, canvas=canvas)


# --------------------------------------------------------------------------- per-frame masks


def motion_mask(
    frame: np.ndarray,
    neighbours: Sequence[tuple[np.ndarray, np.ndarray]],
    *,
    threshold: float = 15.0,
) -> np.ndarray:
    """Pixels of ``frame`` that changed against registered neighbouring frames.

    Parameters
    ----------
    frame : (M, N) or (M, N, 3) ndarray of uint8
    neighbours : sequence of (frame, G)
        Other frames with ``G`` the ``(3, 3)`` homography mapping *this*
        frame's pixels to the neighbour's pixels.
    threshold : float
        Grey-level change (largest over channels) counted as motion.

    Returns
    -------
    (M, N) ndarray of bool
        True where the frame differs from at least one neighbour.
    """
    rows, cols = frame.shape[:2]
    return _motion_in(frame, neighbours, threshold, (0, 0, cols, rows))


def _motion_in(
    frame: np.ndarray,
    neighbours: Sequence[tuple[np.ndarray, np.ndarray]],
    threshold: float,
    rect: tuple[int, int, int, int],
) -> np.ndarray:
    """:func:`motion_mask` on the rectangle ``(x, y, w, h)`` of the frame only, ``(h, w)``.

    A neighbour is warped onto the rectangle alone (its homography composed
    with the rectangle's offset): the pixels of the whole frame's warp, but
    for a coordinate rounded the other way where it falls within float noise
    of OpenCV's 1/32-pixel grid. A still camera's are the whole frame's.
    """
    x, y, w, h = rect
    out = np.zeros((h, w), bool)
    if w <= 0 or h <= 0:
        return out
    patch = frame[y : y + h, x : x + w]
    offset = np.array([[1.0, 0.0, x], [0.0, 1.0, y], [0.0, 0.0, 1.0]])
    for other, g in neighbours:
        g = np.asarray(g, dtype=float)
        if _is_identity(g, 1e-6):
            warped = other[y : y + h, x : x + w]
        else:
            warped = cv2.warpPerspective(
                other, g @ offset, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
            )
        out |= _absdiff_max(patch, warped) > threshold
    return out


class _LazyMotion:
    """A frame's motion mask (:func:`motion_mask`), computed only on the rectangles asked
    for: where the background is unobserved and on the candidates' boxes (all that
    :func:`foreground_mask` and :func:`walker_candidates` read of it)."""

    def __init__(
        self,
        frame: np.ndarray,
        neighbours: Sequence[tuple[np.ndarray, np.ndarray]],
        threshold: float,
    ) -> None:
        self.frame, self.neighbours, self.threshold = frame, neighbours, threshold
        self.mask = np.zeros(frame.shape[:2], bool)  # False outside the rectangles done
        self.done: list[tuple[int, int, int, int]] = []

    def cover(self, rect: Sequence[int]) -> np.ndarray:
        """Compute the mask on ``rect`` ``(x, y, w, h)``, unless a rectangle done before
        holds it; the whole-frame mask, False outside the rectangles done."""
        x, y, w, h = (int(v) for v in rect)
        if w <= 0 or h <= 0:
            return self.mask
        for a, b, c, d in self.done:
            if a <= x and b <= y and x + w <= a + c and y + h <= b + d:
                return self.mask
        motion = _motion_in(self.frame, self.neighbours, self.threshold, (x, y, w, h))
        self.mask[y : y + h, x : x + w] = motion
        self.done.append((x, y, w, h))
        return self.mask


def _bands(mask: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Rectangles ``(x, y, w, h)`` covering every True pixel of ``mask``: one per run of
    columns holding some (each as tall as its pixels), or per run of rows if fewer
    pixels; an unobserved strip at each side of a panned frame is two thin rectangles,
    not the whole frame."""
    best: list[tuple[int, int, int, int]] = []
    best_area = -1
    for axis in (0, 1):  # runs of columns, then of rows
        used = mask.any(axis=axis)
        edges = np.flatnonzero(np.diff(np.concatenate(([0], used.view(np.int8), [0]))))
        rects = []
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            strip = mask[:, a:b] if axis == 0 else mask[a:b]
            x, y, w, h = cv2.boundingRect(np.ascontiguousarray(strip).view(np.uint8))
            rects.append((a + x, y, w, h) if axis == 0 else (x, a + y, w, h))
        area = sum(r[2] * r[3] for r in rects)
        if best_area < 0 or area < best_area:
            best, best_area = rects, area
    return best


def foreground_mask(
    frame: np.ndarray,
    homography: np.ndarray,
    background: Background,
    *,
    threshold: float = 30.0,
    k_sigma: float = 4.0,
    hysteresis: float = 0.5,
    gain_compensation: bool = True,
    motion: np.ndarray | None = None,
    open_size: int = 3,
    close_size: tuple[int, int] | None = None,
) -> np.ndarray:
    """Foreground pixels of one frame by background registration.

    Parameters
    ----------
    frame : (M, N) or (M, N, 3) ndarray of uint8
        The frame (same channels as the background).
    homography : (3, 3) array_like
        Frame -> reference homography.
    background : Background
        From :func:`build_background`.
    threshold : float
        Grey-level difference (largest over channels) that makes a pixel
        surely foreground.
    k_sigma : float
        Per pixel the threshold rises to ``k_sigma`` times the background's
        robust temporal spread (swaying foliage, flicker).
    hysteresis : float
        Pixels above ``hysteresis`` times the threshold are foreground too
        when they connect to a sure one (0: no hysteresis).
    gain_compensation : bool
        Map the background's tones to the frame's per channel (a gain and
        offset fitted robustly), against automatic exposure changes and
        flare.
    motion : (M, N) ndarray of bool, optional
        Motion mask (:func:`motion_mask`); used where the background was never
        observed.
    open_size : int
        Side of the square opening that removes speckle (0 or 1: none).
    close_size : (int, int), optional
        ``(width, height)`` of the elliptic closing, applied before the
        opening, that joins the body's pieces (e.g. a torso striped by a
        louvred background); default ``(max(3, M // 80), max(5, M // 30))``
        rounded up to odd.

    Returns
    -------
    (M, N) ndarray of bool
        Cleaned foreground, with holes filled.
    """
    lazy = None if motion is None else _Given(np.asarray(motion, dtype=bool))
    return _foreground(
        frame, homography, background, threshold, k_sigma, hysteresis, gain_compensation,
        lazy, open_size, close_size,
    )  # fmt: skip


class _Given:
    """A motion mask given whole, with the interface of :class:`_LazyMotion`."""

    def __init__(self, mask: np.ndarray) -> None:
        self.mask = mask

    def cover(self, rect: Sequence[int]) -> np.ndarray:
        return self.mask


def _union(a: Sequence[int], b: Sequence[int]) -> tuple[int, int, int, int]:
    """Bounding rectangle ``(x, y, w, h)`` of two (an empty one, w or h 0, is ignored)."""
    if a[2] <= 0 or a[3] <= 0:
        return (b[0], b[1], b[2], b[3])
    if b[2] <= 0 or b[3] <= 0:
        return (a[0], a[1], a[2], a[3])
    x0, y0 = min(a[0], b[0]), min(a[1], b[1])
    x1, y1 = max(a[0] + a[2], b[0] + b[2]), max(a[1] + a[3], b[1] + b[3])
    return (x0, y0, x1 - x0, y1 - y0)


def _foreground(
    frame: np.ndarray,
    homography: np.ndarray,
    background: Background,
    threshold: float,
    k_sigma: float,
    hysteresis: float,
    gain_compensation: bool,
    motion: _LazyMotion | _Given | None,
    open_size: int,
    close_size: tuple[int, int] | None,
) -> np.ndarray:
    """:func:`foreground_mask`, reading the motion mask only where the background is
    unobserved (a :class:`_LazyMotion` computes it there alone)."""
    rows, cols = frame.shape[:2]
    bg, spread, valid = background.in_frame(homography, (rows, cols))
    if bg.shape != frame.shape:
        raise ValueError(f"frame shape {frame.shape} does not match background {bg.shape}")
    if gain_compensation:
        bg = _compensate_gain(frame, bg, valid)
    diff = _absdiff_max(frame, bg).astype(np.float32)
    thr = np.maximum(np.float32(threshold), np.float32(k_sigma) * spread)
    fg = valid & (diff > thr)
    weak = valid & (diff > np.float32(hysteresis) * thr) if hysteresis > 0 else fg
    extra = None  # where the background is unobserved, the motion counts
    if motion is not None:
        unseen = ~valid
        rects = _bands(unseen) if unseen.any() else []
        for rect in rects:
            moving = motion.cover(rect)
        if rects:  # else no pixel: as an all-False extra
            extra = unseen & moving
    if close_size is None:
        close_size = (max(3, rows // 80) | 1, max(5, rows // 30) | 1)
    # the rest runs on the box around the candidate pixels, with a margin that the
    # closing and opening cannot cross: the same result as on the whole frame
    x, y, w, h = cv2.boundingRect(weak.view(np.uint8))
    if extra is not None:
        x, y, w, h = _union((x, y, w, h), cv2.boundingRect(extra.view(np.uint8)))
    out = np.zeros((rows, cols), bool)
    if w == 0 or h == 0:
        return out
    pad = 2 * (max(close_size) + max(open_size, 1)) + 2
    roi = (
        slice(max(y - pad, 0), min(y + h + pad, rows)),
        slice(max(x - pad, 0), min(x + w + pad, cols)),
    )
    fg_roi = fg[roi]
    if hysteresis > 0:
        n, labels = cv2.connectedComponents(
            np.ascontiguousarray(weak[roi]).view(np.uint8), connectivity=8
        )
        keep = np.zeros(n, bool)
        keep[labels[fg_roi]] = True
        keep[0] = False
        fg_roi = keep[labels]
    if extra is not None:
        fg_roi = fg_roi | extra[roi]
    fg8 = np.ascontiguousarray(fg_roi).view(np.uint8) * np.uint8(255)
    fg8 = cv2.morphologyEx(fg8, cv2.MORPH_CLOSE, _ellipse(*close_size))
    if open_size > 1:
        fg8 = cv2.morphologyEx(fg8, cv2.MORPH_OPEN, np.ones((open_size, open_size), np.uint8))
    out[roi] = _fill_holes(fg8) > 0
    return out


def walker_candidates(
    mask: np.ndarray,
    *,
    motion: np.ndarray | None = None,
    min_area: int = 100,
    min_aspect: float = 1.0,
    max_candidates: int = 6,
) -> tuple[list[Candidate], np.ndarray]:
    """Tall connected components of a foreground mask.

    Parameters
    ----------
    mask : (M, N) ndarray of bool
        Foreground.
    motion : (M, N) ndarray of bool, optional
        Motion mask; gives each candidate its ``motion`` fraction (1 if None).
    min_area : int
        Smallest component, pixels.
    min_aspect : float
        Smallest ``h / w`` of the bounding box (a walker is a tall blob).
    max_candidates : int
        Keep only this many, largest first.

    Returns
    -------
    candidates : list of Candidate
        Largest first.
    labels : (M, N) ndarray of int32
        Label image (``Candidate.label`` indexes it).
    """
    given = None if motion is None else _Given(np.asarray(motion, dtype=bool))
    return _candidates(mask, given, min_area, min_aspect, max_candidates)


def _candidates(
    mask: np.ndarray,
    motion: _LazyMotion | _Given | None,
    min_area: int,
    min_aspect: float,
    max_candidates: int,
) -> tuple[list[Candidate], np.ndarray]:
    """:func:`walker_candidates`, reading the motion mask only on the boxes of the
    candidates kept (a :class:`_LazyMotion` computes it there alone)."""
    mask = np.asarray(mask, dtype=bool)
    mask8 = mask.view(np.uint8)
    # label only the box around the foreground (its origin on even pixels: OpenCV
    # labels 2x2 blocks, so the labels come out in the same order as on the whole frame)
    x0, y0, bw, bh = cv2.boundingRect(mask8)
    if bw == 0 or bh == 0:
        return [], np.zeros(mask.shape, np.int32)
    x1, y1 = x0 + bw, y0 + bh
    x0, y0 = x0 - x0 % 2, y0 - y0 % 2
    # Grana's BBDT: the labels, stats and centroids of the default algorithm
    # (Spaghetti, also on 2x2 blocks), about 3x faster with one thread
    n, crop, stats, cents = cv2.connectedComponentsWithStatsWithAlgorithm(
        mask8[y0:y1, x0:x1], 8, cv2.CV_32S, cv2.CCL_BBDT
    )
    labels = np.zeros(mask.shape, np.int32)
    labels[y0:y1, x0:x1] = crop
    if n <= 1:
        return [], labels
    kept = []
    for lab in range(1, n):
        x, y, w, h, area = (int(v) for v in stats[lab])
        if area < min_area or h < min_aspect * w:
            continue
        # the centroid as OpenCV computes it on the whole frame: integer sums / area
        sx, sy = (round(float(v) * area) for v in cents[lab])
        cx, cy = (sx + x0 * area) / area, (sy + y0 * area) / area
        kept.append((lab, (x + x0, y + y0, w, h), (cx, cy), area))
    kept.sort(key=lambda c: -c[3])
    out = []
    for lab, (x, y, w, h), centroid, area in kept[:max_candidates]:
        frac = 1.0  # the moving fraction of its pixels
        if motion is not None:
            moving = motion.cover((x, y, w, h))[y : y + h, x : x + w]
            frac = float(np.count_nonzero(moving & (labels[y : y + h, x : x + w] == lab))) / area
        out.append(Candidate(lab, (x, y, w, h), centroid, area, frac))
    return out, labels


# --------------------------------------------------------------------------- track selection

#: Track selection's continuity with the path's past (:func:`_select_track`): the
#: horizontal velocity change (blob heights per frame) and log height change, from
#: the path's smoothed velocity and height, that cost 1, and the cap of each term.
TRACK_VELOCITY_SIGMA = 0.08
TRACK_HEIGHT_SIGMA = 0.05
TRACK_MEMORY_CAP = 3.0
#: Smoothing weights (per frame) of the path's velocity and log-height memories.
_VELOCITY_MEMORY = 0.3
_HEIGHT_MEMORY = 0.1


def _select_track(
    cands: list[list[Candidate] | None],
    *,
    min_motion: float,
    max_step: float,
    miss_cost: float,
    banned: set[tuple[int, int]] | None = None,
    velocity_sigma: float = TRACK_VELOCITY_SIGMA,
    height_sigma: float = TRACK_HEIGHT_SIGMA,
    memory_cap: float = TRACK_MEMORY_CAP,
) -> list[int | None]:
    """Viterbi over per-frame candidates (plus a 'no walker' state).

    The log-score of a path is the sum of each chosen candidate's emission
    ``log(area) + log(motion)`` minus, between consecutive frames, a quadratic
    penalty on the centroid step per frame in units of the blob height (with
    ``max_step`` the step that costs 1) and on the log size change. Entering
    or leaving the 'no walker' state costs ``miss_cost``; staying in it is
    free but earns nothing, so a real walker is always preferred.
    Frames whose entry is None (unreliable) are skipped: the path links across
    them. ``banned`` holds ``(frame, candidate index)`` pairs that may not be
    used.

    Continuity with the path's recent past: each state carries the
    exponentially smoothed horizontal velocity (blob heights per frame,
    :data:`_VELOCITY_MEMORY`) and log blob height (:data:`_HEIGHT_MEMORY`)
    of the best path into it, and a step also pays
    ``((vx - v) / velocity_sigma) ** 2`` and ``((log h - m) / height_sigma) ** 2``,
    each capped at ``memory_cap``. So where two people meet, the path stays
    on the one with the height and direction it has been following instead
    of continuing on someone walking the other way at another height; the
    caps keep a lone candidate always worth following (a walker who turns
    round reverses her velocity within a few frames but keeps her height).
    ``memory_cap=0`` switches the two terms off (first-order Viterbi). The
    memory is that of the best path into each state, not a full second-order
    search.
    """
    banned = banned or set()
    frames = [t for t, c in enumerate(cands) if c is not None]
    path: list[int | None] = [None] * len(cands)
    if not frames:
        return path
    lists: list[list[Candidate]] = [cands[t] or [] for t in frames]
    # state 0 = no walker, state j+1 = lists[k][j]
    score = [np.zeros(len(c) + 1) for c in lists]
    back = [np.zeros(len(c) + 1, int) for c in lists]
    # the best path's smoothed x velocity (NaN: not yet known) and log height, per state
    vmem = [np.full(len(c) + 1, np.nan) for c in lists]
    hmem = [np.array([np.nan] + [np.log(q.bbox[3]) for q in c]) for c in lists]

    def emission(k: int, j: int) -> float:
        c = lists[k][j]
        if c.motion < min_motion or (frames[k], j) in banned:
            return -np.inf
        return float(np.log(c.area) + np.log(max(c.motion, 1e-3)))

    for j in range(len(lists[0])):
        score[0][j + 1] = emission(0, j)
    for k in range(1, len(lists)):
        prev, cur = lists[k - 1], lists[k]
        dt = frames[k] - frames[k - 1]
        for j in range(len(cur) + 1):
            options = np.empty(len(prev) + 1)
            if j == 0:
                options[0] = score[k - 1][0]
                options[1:] = score[k - 1][1:] - miss_cost
                e = 0.0
            else:
                c = cur[j - 1]
                e = emission(k, j - 1)
                options[0] = score[k - 1][0] - miss_cost
                logh = np.log(c.bbox[3])
                vx = np.zeros(len(prev) + 1)
                for i, p in enumerate(prev):
                    h = 0.5 * (p.bbox[3] + c.bbox[3]) * dt
                    dx = (c.centroid[0] - p.centroid[0]) / h
                    dy = (c.centroid[1] - p.centroid[1]) / h
                    dsize = np.log(c.bbox[3] / p.bbox[3])
                    step = (dx * dx + dy * dy) / max_step**2 + (dsize / 0.25) ** 2
                    vx[i + 1] = dx
                    if memory_cap > 0:
                        v = vmem[k - 1][i + 1]
                        if not np.isnan(v):
                            step += min(((dx - v) / velocity_sigma) ** 2, memory_cap)
                        dh = logh - hmem[k - 1][i + 1]
                        step += min((dh / height_sigma) ** 2, memory_cap)
                    options[i + 1] = score[k - 1][i + 1] - step
            best = int(np.argmax(options))
            back[k][j] = best
            score[k][j] = options[best] + e
            if j > 0 and best > 0:  # carry the memory on along the best path
                v, m = vmem[k - 1][best], hmem[k - 1][best]
                a_v = 1.0 - (1.0 - _VELOCITY_MEMORY) ** dt
                a_h = 1.0 - (1.0 - _HEIGHT_MEMORY) ** dt
                vmem[k][j] = vx[best] if np.isnan(v) else v + a_v * (vx[best] - v)
                hmem[k][j] = m + a_h * (hmem[k][j] - m)
    state = int(np.argmax(score[-1]))
    for k in range(len(lists) - 1, -1, -1):
        path[frames[k]] = state - 1 if state > 0 else None
        state = int(back[k][state])
    return path


def _segments(
    path: list[int | None], cands: list[list[Candidate] | None], jump: float, max_gap: int
) -> list[list[int]]:
    """Pieces of a path: detections whose steps stay below ``jump`` blob heights per frame.

    Up to ``max_gap`` frames without a detection may separate two detections
    of one piece.
    """
    segs: list[list[int]] = []
    last: Candidate | None = None
    last_t = -1
    for t, j in enumerate(path):
        if j is None:
            continue
        c = cands[t][j]  # type: ignore[index]
        gap = t - last_t
        if last is not None and gap <= max_gap + 1:
            h = 0.5 * (c.bbox[3] + last.bbox[3])
            step = np.hypot(c.centroid[0] - last.centroid[0], c.centroid[1] - last.centroid[1])
            if step <= jump * h * gap:
                segs[-1].append(t)
                last, last_t = c, t
                continue
        segs.append([t])
        last, last_t = c, t
    return segs


def _travel(
    seg: list[int],
    path: list[int | None],
    cands: list[list[Candidate] | None],
    homographies: np.ndarray | None = None,
) -> float:
    """Horizontal extent of a segment's centroids, in median blob heights.

    The extent (largest minus smallest x), not the first-to-last
    displacement: a walker who turns round and walks back ends near where
    she started. With ``homographies`` (frame -> reference), the centroids
    are mapped into the reference frame first, so that the travel is the
    walker's in the scene, not in the frame: a camera panning after a walker
    keeps her nearly still in the frame while she walks. The blob height is
    measured in frame pixels.
    """
    pts = [cands[t][path[t]] for t in seg]  # type: ignore[index]
    h = float(np.median([c.bbox[3] for c in pts]))
    if homographies is not None:
        xs = [_to_reference(homographies[t], c.centroid)[0] for t, c in zip(seg, pts, strict=True)]
    else:
        xs = [c.centroid[0] for c in pts]
    return float(max(xs) - min(xs)) / max(h, 1.0)


def _to_reference(h: np.ndarray, point: tuple[float, float]) -> tuple[float, float]:
    """One point ``(x, y)`` mapped by the homography ``h``."""
    x, y = float(point[0]), float(point[1])
    w = h[2, 0] * x + h[2, 1] * y + h[2, 2]
    return (
        float((h[0, 0] * x + h[0, 1] * y + h[0, 2]) / w),
        float((h[1, 0] * x + h[1, 1] * y + h[1, 2]) / w),
    )


def _piece_ends(
    seg: list[int], path: list[int | None], cands: list[list[Candidate] | None]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Start/end centroids and start/end velocities (px per frame) of a piece, and its height."""
    t = np.array(seg, dtype=float)
    c = [cands[i][path[i]] for i in seg]  # type: ignore[index]
    xy = np.array([q.centroid for q in c])
    h = float(np.median([q.bbox[3] for q in c]))

    def velocity(sl: slice) -> np.ndarray:
        tt, pp = t[sl], xy[sl]
        if len(tt) < 3:
            return np.zeros(2)
        tc = tt - tt.mean()
        return (tc[:, None] * (pp - pp.mean(axis=0))).sum(axis=0) / (tc * tc).sum()

    return xy[0], xy[-1], velocity(slice(0, 10)), velocity(slice(-10, None)), h


def _link_pieces(
    segs: list[list[int]],
    path: list[int | None],
    cands: list[list[Candidate] | None],
    max_gap: int,
) -> list[list[int]]:
    """Chain pieces of track across gaps where constant-velocity extrapolation meets."""
    ends = [_piece_ends(seg, path, cands) for seg in segs]
    chains: list[list[int]] = []
    for k, seg in enumerate(segs):
        p0, _, v0, _, h = ends[k]
        best, best_err = None, np.inf
        for chain in chains:
            last = chain[-1]
            gap = seg[0] - segs[last][-1]
            if not 0 < gap <= max_gap + 1:
                continue
            _, q1, _, u1, hq = ends[last]
            # meet in the middle of the gap: both pieces extrapolated half way
            pred_a = q1 + u1 * gap / 2.0
            pred_b = p0 - v0 * gap / 2.0
            err = float(np.hypot(*(pred_a - pred_b))) / (0.5 * (h + hq))
            if err <= 0.3 + 0.03 * gap and err < best_err:
                best, best_err = chain, err
        if best is not None:
            best.append(k)
        else:
            chains.append([k])
    return [[t for k in chain for t in segs[k]] for chain in chains]


def _walking_track(
    cands: list[list[Candidate] | None],
    *,
    min_travel: float,
    min_motion: float,
    max_step: float,
    miss_cost: float,
    max_gap: int,
    max_rounds: int = 4,
    homographies: np.ndarray | None = None,
) -> list[int | None]:
    """The one track that walks: pieces of the Viterbi path, chained, that travel furthest.

    The Viterbi path is cut into pieces where it jumps; pieces are chained
    across gaps by constant-velocity extrapolation, and the chain with the
    largest net horizontal travel (at least ``min_travel`` blob heights) is
    the walker. The travel is measured in the reference frame when
    ``homographies`` (frame -> reference) are given (:func:`_travel`).
    Candidates of every other piece are banned and the search is repeated,
    so that frames where the path had followed someone else are searched
    again for the walker.
    """
    banned: set[tuple[int, int]] = set()
    path: list[int | None] = [None] * len(cands)
    walker: list[int] = []
    for _ in range(max_rounds):
        path = _select_track(
            cands, min_motion=min_motion, max_step=max_step, miss_cost=miss_cost, banned=banned
        )
        segs = _segments(path, cands, jump=max_step, max_gap=2)
        chains = _link_pieces(segs, path, cands, max_gap)
        travels = [_travel(ch, path, cands, homographies) for ch in chains]
        walker = []
        if travels and max(travels) >= min_travel:
            walker = chains[int(np.argmax(travels))]
        keep = set(walker)
        new = {(t, path[t]) for t in range(len(path)) if path[t] is not None and t not in keep}
        if not new - banned:
            break
        banned |= new  # type: ignore[arg-type]
    keep = set(walker)
    return [j if t in keep else None for t, j in enumerate(path)]


def detect_walker(
    frames: Sequence[np.ndarray] | np.ndarray,
    homographies: np.ndarray,
    background: Background,
    *,
    threshold: float = 30.0,
    k_sigma: float = 4.0,
    motion_threshold: float = 15.0,
    min_area: int | None = None,
    min_aspect: float = 1.0,
    min_motion: float = 0.05,
    max_step: float = 0.25,
    miss_cost: float = 20.0,
    min_travel: float = 1.0,
    max_gap: int = 30,
    max_foreground: float = 0.3,
    progress: Callable[[int, int], None] | None = None,
) -> list[Detection | None]:
    """Detect the walker in every frame.

    Parameters
    ----------
    frames : sequence of (M, N) or (M, N, 3) ndarray of uint8
        The video (same channels as ``background``).
    homographies : (K, 3, 3) array_like
        Frame -> reference homographies; identities for a fixed camera.
    background : Background
        From :func:`build_background`.
    threshold, k_sigma : float
        Background-difference thresholds, see :func:`foreground_mask`.
    motion_threshold : float
        Frame-difference threshold, see :func:`motion_mask`.
    min_area : int, optional
        Smallest walker blob in pixels; default ``M * N / 400``.
    min_aspect : float
        Smallest ``h / w`` of the walker's bounding box.
    min_motion : float
        A blob with a smaller moving fraction is a static change of the scene,
        not the walker.
    max_step : float
        Typical centroid step between frames, in blob heights; larger steps
        are penalised quadratically when linking blobs over time.
    miss_cost : float
        Log-score cost of switching between 'walker' and 'no walker'.
    min_travel : float
        A walker walks: the chosen track must span at least this many blob
        heights horizontally (its centroids' extent, so that walking there
        and back counts), measured in
        the reference frame (its centroids mapped by ``homographies``), so
        that a walker followed by a panning camera still walks; a person
        jumping on the spot does not. 0 accepts any track.
    max_gap : int
        Longest run of frames without a detection across which two pieces of
        track may be chained (when their constant-velocity extrapolations
        meet).
    max_foreground : float
        A frame whose foreground covers more than this fraction of it is
        taken as a failure of the background model (a sudden exposure or
        flare change) and gets no detection.
    progress : callable, optional
        ``progress(done, total)``: called before each frame's candidates
        are searched (``done`` frames of ``total`` done).

    Returns
    -------
    list of (Detection or None)
        One entry per frame; None where no walker was found.

    Notes
    -----
    Per frame: the foreground is the difference from the background warped
    into the frame (after a robust gain/offset correction), with hysteresis,
    OR-ed with the frame-difference motion against the registered
    neighbouring frames where the background was never observed; a closing,
    an opening and hole filling clean it; every large, tall connected
    component is a candidate, scored by its area and moving fraction.

    Over the sequence: a Viterbi search picks one candidate (or none) per
    frame, penalising jumps and size changes between consecutive frames and
    departures from the path's smoothed horizontal velocity and height (so
    that where two people meet it stays on the one it followed). The
    path is cut where it jumps, the pieces are chained across gaps by
    constant-velocity extrapolation, and the chain that travels furthest
    horizontally in the reference frame (at least ``min_travel`` heights) is
    the walker; the other
    pieces' candidates are banned and the search repeated, so frames where
    the path had followed someone else are searched again. A second person
    who does not walk (jumping on the spot) is never reported; one who walks
    further than the walker would be.
    """
    n, shape = _check_frames(frames)
    hs = _check_homographies(homographies, n)
    rows, cols = shape[:2]
    if min_area is None:
        min_area = max(20, rows * cols // 400)
    inv = [np.linalg.inv(h) for h in hs]
    cand_lists: list[list[Candidate] | None] = []
    crops: list[list[np.ndarray]] = []  # each candidate's mask inside its bbox
    for i in range(n):
        if progress is not None:
            progress(i, n)
        frame = np.asarray(frames[i])
        if frame.shape != shape:
            raise ValueError(f"frames[{i}] has shape {frame.shape}, expected {shape}")
        nbrs = [(np.asarray(frames[j]), inv[j] @ hs[i]) for j in (i - 1, i + 1) if 0 <= j < n]
        # the motion mask only where it is read: the unobserved background, the candidates
        lazy = _LazyMotion(frame, nbrs, motion_threshold)
        fg = _foreground(
            frame, hs[i], background, threshold, k_sigma, hysteresis=0.5,
            gain_compensation=True, motion=lazy, open_size=3, close_size=None,
        )  # fmt: skip
        if np.count_nonzero(fg) > max_foreground * fg.size:
            cand_lists.append(None)  # the background model failed on this frame
            crops.append([])
            continue
        cands, labels = _candidates(fg, lazy, min_area, min_aspect, max_candidates=6)
        cand_lists.append(cands)
        crops.append(
            [
                labels[c.bbox[1] : c.bbox[1] + c.bbox[3], c.bbox[0] : c.bbox[0] + c.bbox[2]]
                == c.label
                for c in cands
            ]
        )
    path = _walking_track(
        cand_lists,
        min_travel=min_travel,
        min_motion=min_motion,
        max_step=max_step,
        miss_cost=miss_cost,
        max_gap=max_gap,
        homographies=hs,
    )
    out: list[Detection | None] = []
    for cands, crop, j in zip(cand_lists, crops, path, strict=True):
        if j is None or cands is None:
            out.append(None)
            continue
        c = cands[j]
        x, y, w, h = c.bbox
        mask = np.zeros((rows, cols), bool)
        mask[y : y + h, x : x + w] = crop[j]
        out.append(
            Detection(bbox=c.bbox, mask=mask, centroid=c.centroid, area=c.area, motion=c.motion)
        )
    return out

"""The per-frame masks of walker detection (:mod:`walker.detect`): the background
seen by a frame, the gain compensation, the motion and foreground masks and the
connected components that are the walker's candidates.

Conventions as in :mod:`walker.detect`: images ``[row, col]``, points and boxes
``(x, y)`` pixels, homographies frame -> reference pixels.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from walker._kernels import gain_fit, gain_fit_channels, percentiles
from walker._kernels.detection import hysteresis_keep
from walker.stabilize import Canvas

__all__ = [
    "Background",
    "Candidate",
    "foreground_mask",
    "motion_mask",
    "walker_candidates",
]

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


# --------------------------------------------------------------------------- helpers


_EYE3 = np.eye(3)


def _is_identity(m: np.ndarray, tol: float = 1e-9) -> bool:
    # np.allclose(m / m[2, 2], eye, atol=tol, rtol=0) without its overhead (NaN: False)
    return bool((np.abs(m / m[2, 2] - _EYE3) <= tol).all())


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
    padded = cv2.copyMakeBorder(mask8, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    ff_mask = np.zeros((rows + 4, cols + 4), np.uint8)
    cv2.floodFill(padded, ff_mask, (0, 0), 255)
    # the holes are 0 after the fill (not reached), the mask's pixels 255: set both
    return cv2.bitwise_or(mask8, cv2.bitwise_not(padded[1:-1, 1:-1]))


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
        # the components holding a sure pixel, or the moving unobserved pixels, as 0/255
        # (NumPy twin: hysteresis_keep_ref, the expressions it replaced)
        fg8 = np.empty(labels.shape, np.uint8)
        sure = np.ascontiguousarray(fg_roi)  # C arrays: one kernel signature
        ex = sure if extra is None else np.ascontiguousarray(extra[roi])
        hysteresis_keep(labels, n, sure, ex, extra is not None, fg8)
    else:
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

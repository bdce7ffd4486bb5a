"""Walker detection by background registration and motion.

Second preprocessing stage of the Cheng & Moura (1999) walker capture. The
stabilised frames (see :mod:`walker.stabilize`) are stacked on a mosaic canvas
and their per-pixel temporal median is the background; the walker is what
differs from the background warped back into each frame, confirmed by
frame-difference motion, cleaned by morphology, and picked among the
connected components by a Viterbi search for the track that is tall, large,
moving, continuous over time, and walks (travels sideways). The per-frame masks
and candidates are in :mod:`walker.detect_masks` (re-exported here); the
background mosaic, the track selection and :func:`detect_walker` are here.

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

from walker._kernels import background_median
from walker.detect_masks import (  # the per-frame masks, re-exported
    Background,
    Candidate,
    _candidates,
    _foreground,
    _LazyMotion,
    foreground_mask,
    motion_mask,
    walker_candidates,
)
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
    stack = np.empty((len(idx), rows, cols, channels), np.uint8)
    observed = np.empty((len(idx), rows, cols), bool)
    for j, i in enumerate(idx):
        frame = np.asarray(frames[i])
        if frame.shape != shape:
            raise ValueError(f"frames[{i}] has shape {frame.shape}, expected {shape}")
        # each sample warped straight into its slot of the stack (Canvas.warp's pixels)
        canvas.warp_into(frame, hs[i], stack[j], observed[j])
        if exclude_masks is not None and exclude_masks[i] is not None:
            ex = np.asarray(exclude_masks[i], dtype=bool).view(np.uint8)
            ex_c, _ = canvas.warp(ex, hs[i], interpolation=cv2.INTER_NEAREST)
            observed[j] &= ex_c == 0
    # observed samples per pixel (at most max_samples: 8 bits do when it is < 256)
    count = observed.view(np.uint8).sum(axis=0, dtype=np.uint16 if len(idx) < 256 else np.int64)
    # per pixel: median, and 1.4826 x median absolute deviation (largest over channels)
    image, spread = background_median(stack, observed)
    valid = count >= min_observations
    image[~valid] = 0
    spread[~valid] = 0.0
    if channels == 1 and len(shape) == 2:
        image = image[:, :, 0]
    return Background(image=image, spread=spread, valid=valid, canvas=canvas)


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


#: Another chain is the same walker back in view (she left and turned off screen)
#: when it walks too, at no time shared with hers, at least this many frames
#: long, with a median blob height within this factor of hers.
PASS_MIN_FRAMES = 12
PASS_HEIGHT_RATIO = 1.35


def _walker_chains(
    chains: list[list[int]],
    travels: list[float],
    path: list[int | None],
    cands: list[list[Candidate] | None],
    min_travel: float,
) -> list[int]:
    """The frames of the walker: the chain that travels furthest (at least
    ``min_travel``), and each other walking chain that lies wholly before or
    after every chain taken, of her height (:data:`PASS_MIN_FRAMES`,
    :data:`PASS_HEIGHT_RATIO`): a walker who leaves the view and comes back
    is two chains. A person who walks while she does is never taken."""
    order = [k for k in np.argsort(travels)[::-1] if travels[k] >= min_travel]
    if not order:
        return []

    def height(chain: list[int]) -> float:
        return float(np.median([cands[t][path[t]].bbox[3] for t in chain]))  # type: ignore[index]

    taken = [chains[order[0]]]
    h0 = height(taken[0])
    for k in order[1:]:
        ch = chains[k]
        if (
            len(ch) < PASS_MIN_FRAMES
            or not 1 / PASS_HEIGHT_RATIO <= height(ch) / h0 <= PASS_HEIGHT_RATIO
        ):
            continue
        if all(ch[-1] < t[0] or ch[0] > t[-1] for t in taken):
            taken.append(ch)
    return sorted(t for ch in taken for t in ch)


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
    """The track that walks: pieces of the Viterbi path, chained, that travel furthest.

    The Viterbi path is cut into pieces where it jumps; pieces are chained
    across gaps by constant-velocity extrapolation, and the chain with the
    largest net horizontal travel (at least ``min_travel`` blob heights) is
    the walker, with her other passes (:func:`_walker_chains`: she may leave
    the view and come back). The travel is measured in the reference frame when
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
        walker = _walker_chains(chains, travels, path, cands, min_travel)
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
    the walker, with any other walking chain of her height that shares no
    frame with hers (she left the view and came back); the other
    pieces' candidates are banned and the search repeated, so frames where
    the path had followed someone else are searched again. A second person
    who does not walk (jumping on the spot) is never reported; one who walks
    further than the walker would be, and so would one of her height who
    walks only while she is out of view.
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

"""The steps of the walker capture between the stage modules: detection with the
walking test in reference coordinates, the walking direction, the choice of the
walking prior, the placement over the span and its scale correction, and the
continuation of the span's results over the whole clip (:mod:`walker.capture`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from walker._series import interp_missing, running_median, shifted_running_mean
from walker.capture.video import CaptureError
from walker.detect import Background, Detection, build_background, detect_walker
from walker.gait import available_models
from walker.pursuit import Pursuit
from walker.recognize import (
    DataFeatures,
    MatchSettings,
    ModelBank,
    WalkRecognition,
    data_features,
    match_features,
    model_bank,
    placement_from_boxes,
)
from walker.stabilize import Stabilization, transform_points

__all__ = ["AUTO_MODEL", "DEFAULT_MODEL", "scale_correction"]

#: Gaussian smoothing (working pixels) of the copy the preprocessing sees.
PREPROCESS_BLUR = 1.0
#: Running median window (frames) of the standing heights from the boxes.
HEIGHT_WINDOW = 15
#: Net sideways travel (blob heights, reference frame) of a walker track accepted when
#: the detector's own walking test (1 height, frame pixels) found none.
MIN_TRAVEL_HEIGHTS = 0.5
#: Fewest frames in the walker span that recognition and tracking can use.
MIN_SPAN_FRAMES = 12
#: Brightness (98th percentile of the brightest channel) a well-exposed video
#: reaches; an underexposed one is brightened to it (:func:`brighten_underexposed`).
FULL_EXPOSURE_LEVEL = 170.0
#: Smallest gain applied (a video nearly at full exposure is left as it is) and largest.
MIN_INPUT_GAIN = 1.25
MAX_INPUT_GAIN = 6.0
#: Pursuit statuses whose torso comes from a successful registration.
REGISTERED_STATUS = frozenset({"template", "tracked", "relative", "reinit"})
#: Registered frames fitted for the constant-velocity torso at the span ends.
END_FIT_FRAMES = 15
#: A registered torso centre nearer than this many body heights to the left or right
#: border is not trusted (:func:`_placement`): the torso's side-view radius is 0.066,
#: the arm in front of it about 0.035 more.
TORSO_CUT_HEIGHTS = 0.1
#: A registration fitting worse than this times the span's 90th-percentile NCC is
#: doubtful, and dropped (interpolated over) when its torso also jumps more than
#: :data:`PURSUIT_JUMP_HEIGHTS` standing heights from the interpolation across the
#: doubtful frames (a silhouette fit locked 12 px low on spread-leg frames, NCC
#: 0.62-0.80 against 0.93-0.99: ``room_turn_d44``).
PURSUIT_DOUBT_NCC = 0.9
PURSUIT_JUMP_HEIGHTS = 0.05
#: ``model`` value of :func:`capture` that chooses the walking prior by recognition score.
AUTO_MODEL = "auto"
#: Prior used when no choice is asked for, and for frames outside any choice.
DEFAULT_MODEL = "cgm23"
#: Every how many span frames the candidate priors are scored by ``model="auto"``.
AUTO_FRAME_STEP = 3
#: Candidate poses per cycle of the banks that score the priors (recognition uses 48).
AUTO_BANK_POSES = 24


def _camera_moves(hs: NDArray[np.float64], shape: tuple[int, int], tol: float = 0.02) -> bool:
    """Whether the frame corners move by more than ``tol`` of the frame size.

    Judged on the 90th percentile over the frames, so that a single poor
    registration of a fixed camera does not count as camera motion.
    """
    rows, cols = shape
    corners = np.array([[0, 0], [cols - 1, 0], [cols - 1, rows - 1], [0, rows - 1]], float)
    moved = [float(np.abs(transform_points(h, corners) - corners).max()) for h in hs]
    return bool(np.percentile(moved, 90) > tol * max(rows, cols))


def _reference_track(
    dets: Sequence[Detection | None], hs: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.float64], float]:
    """Detected frames, their centroids in reference coordinates, median blob height."""
    idx = np.array([i for i, d in enumerate(dets) if d is not None], dtype=np.int64)
    if idx.size == 0:
        return idx, np.zeros((0, 2)), 0.0
    ref = np.array(
        [transform_points(hs[i], np.array([dets[i].centroid]))[0] for i in idx]  # type: ignore[union-attr]
    )
    height = float(np.median([dets[i].bbox[3] for i in idx]))  # type: ignore[union-attr]
    return idx, ref, height


def _detect(
    frames: Sequence[NDArray[np.uint8]],
    prep: Sequence[NDArray[np.uint8]],
    stab: Stabilization,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[list[Detection | None], Background, dict[str, Any]]:
    """Walker detections, with the walking test done in reference coordinates.

    The background mosaic is the median of the original frames (it is also
    the background of the metarepresentation); detection compares the
    smoothed frames with the equally smoothed mosaic.

    :func:`walker.detect.detect_walker` asks the walker's track to travel at
    least one blob height sideways in the reference frame (its centroids
    mapped by the homographies, so a camera panning after the walker does
    not hide her walking). A short clip may show less than one height of
    walking, so no track passes: then the test is switched off
    (``min_travel=0``) and the travel of the track it returns, in the
    reference frame, must be at least :data:`MIN_TRAVEL_HEIGHTS`.
    """
    hs = stab.homographies
    moving = _camera_moves(hs, prep[0].shape[:2])
    mosaic = build_background(frames, hs, stab.canvas)
    smooth = cv2.GaussianBlur(mosaic.image, (0, 0), PREPROCESS_BLUR)
    bg = Background(image=smooth, spread=mosaic.spread, valid=mosaic.valid, canvas=mosaic.canvas)
    dets = detect_walker(prep, hs, bg, progress=progress)
    relaxed = not any(d is not None for d in dets)
    if relaxed:
        dets = detect_walker(prep, hs, bg, min_travel=0.0, progress=progress)
    idx, ref, height = _reference_track(dets, hs)
    # the extent, not first-to-last: a walker may walk there and back
    travel = float(np.ptp(ref[:, 0]) / max(height, 1.0)) if idx.size else 0.0
    info = {
        "camera_moves": moving,
        "walking_test": "reference" if relaxed else "detector",
        "travel_heights": travel,
    }
    if relaxed and travel < MIN_TRAVEL_HEIGHTS:
        dets = [None] * len(dets)
    return dets, mosaic, info


def brighten_underexposed(
    frames: Sequence[NDArray[np.uint8]],
) -> tuple[list[NDArray[np.uint8]], float]:
    """The frames of an underexposed video brightened by one gain, and the gain.

    Detection, recognition and the edge cues use grey-level thresholds (30
    and 15 levels for the foreground, edge strengths) that suit a normally
    exposed video; in a dark one every contrast shrinks with the brightness,
    and at a quarter of it no walker was found in the real Sports2D clip. A
    camera's automatic gain would have brightened it: so does this, once for
    the whole clip (``gain = FULL_EXPOSURE_LEVEL / level``, at most
    ``MAX_INPUT_GAIN``; 1, the frames untouched, when the gain would be
    under ``MIN_INPUT_GAIN``). Every output is of the brightened video.
    """
    if not frames:
        return list(frames), 1.0
    step = max(1, len(frames) // 20)
    sample = np.stack([np.asarray(f)[::4, ::4] for f in frames[::step]])
    bright = sample.max(axis=-1) if sample.ndim == 4 else sample
    level = float(np.percentile(bright, 98))
    gain = min(FULL_EXPOSURE_LEVEL / max(level, 1.0), MAX_INPUT_GAIN)
    if gain < MIN_INPUT_GAIN:
        return list(frames), 1.0
    lut = np.clip(np.arange(256) * gain + 0.5, 0, 255).astype(np.uint8)
    return [cv2.LUT(np.asarray(f), lut) for f in frames], float(gain)


def _direction(dets: Sequence[Detection | None], hs: NDArray[np.float64]) -> tuple[int, float]:
    """Walking direction from the detections' reference-frame centroids, and the speed."""
    idx, ref, _ = _reference_track(dets, hs)
    if idx.size < 2:
        raise CaptureError("the walker was detected in fewer than 2 frames")
    t = idx.astype(float)
    slope = float(np.polyfit(t, ref[:, 0], 1)[0])
    return (1 if slope >= 0 else -1), slope


def _choose_model(
    frames: Sequence[NDArray[np.uint8]],
    torso: NDArray[np.float64],
    heights: NDArray[np.float64],
    direction: int,
    masks: Sequence[NDArray[Any] | None],
    candidates: Sequence[str] | None = None,
    step: int = AUTO_FRAME_STEP,
    progress: Callable[[int, int], None] | None = None,
    features: dict[int, DataFeatures] | None = None,
) -> tuple[str, dict[str, float]]:
    """The walking prior whose poses match the walker best, and every candidate's score.

    Each candidate prior (default every shipped one,
    :func:`walker.gait.available_models`) is matched
    (:func:`walker.recognize.match_features`, the per-frame matching of
    recognition) to every ``step``-th frame of the span, with a cached bank of
    :data:`AUTO_BANK_POSES` poses per cycle at the recognition's three scales;
    the frames' edge features are computed once for all candidates. A
    prior's score is the mean over those frames of the best similarity
    (paper Eq. 8) over its poses. No ground truth is used. Ties go to the
    earlier candidate; the default prior is tried first. ``progress(done,
    total)`` hears each bank, frame and score. ``features``, if given, receives
    the frames' features by frame index (with the banks' geometry and the
    default :class:`~walker.recognize.MatchSettings`: recognition's own).
    """
    names = list(candidates) if candidates is not None else available_models()
    if DEFAULT_MODEL in names:
        names.remove(DEFAULT_MODEL)
        names.insert(0, DEFAULT_MODEL)
    picks = range(0, len(frames), max(int(step), 1))
    total = 2 * len(names) + len(picks)  # banks, frames' features, scores
    report = progress or (lambda done, total: None)
    banks: dict[str, ModelBank] = {}
    for name in names:
        report(len(banks), total)
        banks[name] = model_bank(name, direction, n_poses=AUTO_BANK_POSES)
    geometry = banks[names[0]].geometry
    st = MatchSettings()
    feats = []
    for k, i in enumerate(picks):
        report(len(names) + k, total)
        feats.append(data_features(frames[i], torso[i], float(heights[i]), geometry, st, masks[i]))
        if features is not None:
            features[i] = feats[-1]
    feats = [f for f in feats if f.xs.size > 0]
    scores: dict[str, float] = {}
    for name, bank in banks.items():
        report(len(names) + len(picks) + len(scores), total)
        peaks = [float(np.max(match_features(f, bank, st)[0])) for f in feats]
        scores[name] = float(np.mean(peaks)) if peaks else 0.0
    best = max(names, key=lambda k: scores[k])
    return best, scores


def _placement(
    dets: Sequence[Detection | None],
    pursuit: Pursuit,
    shape: tuple[int, int],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Torso centres (pursuit) and standing heights (boxes, smoothed) over the span.

    The pursuit's torso is kept where its registration succeeded; where it
    fell back to the detection box or to a prediction (a blob merged with
    something, a frame without detection) it is interpolated between the
    registered frames on either side, and at the ends of the span (a walker
    coming out from behind something, or half out of the frame) continued at
    the velocity of the first or last :data:`END_FIT_FRAMES` registered
    frames. A registration that fits poorly and jumps away from its neighbours
    counts as failed (:func:`_pursuit_jumps`), and so does one whose torso centre
    is within :data:`TORSO_CUT_HEIGHTS` body heights of the left or right border
    (the torso partly out of the frame), when at least :data:`END_FIT_FRAMES`
    others remain. Heights come from the boxes that do
    not touch the frame border, as a running median over
    :data:`HEIGHT_WINDOW` frames, interpolated elsewhere.
    """
    n = len(dets)
    rows, cols = shape
    boxes = np.zeros((n, 4))
    ok = np.zeros(n, bool)
    for i, d in enumerate(dets):
        if d is None:
            continue
        x, y, w, h = d.bbox
        boxes[i] = d.bbox
        # a box cut by the frame border underestimates the height
        ok[i] = y > 1 and y + h < rows - 1 and x > 1 and x + w < cols - 1
    if not ok.any():
        ok = np.array([d is not None for d in dets])
    _, heights = placement_from_boxes(boxes)
    heights = heights.astype(float)
    known = np.flatnonzero(ok)
    smooth = heights.copy()
    smooth[known] = running_median(heights[known], HEIGHT_WINDOW)
    heights = interp_missing(smooth, ok)
    torso = np.asarray(pursuit.torso, dtype=float).copy()
    registered = np.array([st in REGISTERED_STATUS for st in pursuit.status])
    t = np.arange(n)
    registered &= ~_pursuit_jumps(torso, np.asarray(pursuit.ncc, float), registered, heights)
    # a torso cut off by the left or right border (the walker entering or leaving the
    # frame): the registration follows the part in view (room_turn_d44, entering: 10 px
    # and 25 px off), so those frames are placed from the frames that show the torso
    margin = TORSO_CUT_HEIGHTS * heights
    inside = (torso[:, 0] >= margin) & (torso[:, 0] <= cols - 1 - margin)
    if np.count_nonzero(registered & inside) >= END_FIT_FRAMES:
        registered &= inside
    reg = np.flatnonzero(registered)
    if reg.size >= 2:
        inner = ~registered & (t > reg[0]) & (t < reg[-1])
        for j in range(2):
            torso[inner, j] = interp_missing(torso[:, j], registered)[inner]
    if reg.size >= END_FIT_FRAMES:
        # before the first / after the last registration (a walker entering from
        # behind something or leaving the frame): constant velocity
        ends = ((t < reg[0], reg[:END_FIT_FRAMES]), (t > reg[-1], reg[-END_FIT_FRAMES:]))
        for outside, fitted in ends:
            if outside.any():
                for j in range(2):
                    slope, icpt = np.polyfit(fitted.astype(float), torso[fitted, j], 1)
                    torso[outside, j] = icpt + slope * t[outside]
    return torso, heights


def _pursuit_jumps(
    torso: NDArray[np.float64],
    ncc: NDArray[np.float64],
    registered: NDArray[np.bool_],
    heights: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """Registered frames whose fit is doubtful and whose torso jumps away from the
    interpolation across the doubtful frames (:data:`PURSUIT_DOUBT_NCC`), between
    the first and the last good registration (the span's ends are left as they are)."""
    out = np.zeros(torso.shape[0], dtype=bool)
    if not registered.any():
        return out
    doubt = registered & (ncc < PURSUIT_DOUBT_NCC * float(np.percentile(ncc[registered], 90)))
    good = np.flatnonzero(registered & ~doubt)
    if not doubt.any() or good.size < 2:
        return out
    across = np.stack([interp_missing(torso[:, j], registered & ~doubt) for j in range(2)], 1)
    t = np.arange(torso.shape[0])
    jump = np.hypot(*(torso - across).T) > PURSUIT_JUMP_HEIGHTS * heights
    return np.asarray(doubt & jump & (t > good[0]) & (t < good[-1]), dtype=bool)


def scale_correction(walk: WalkRecognition, window: float | None = None) -> NDArray[np.float64]:
    """Height correction from the recognition's model scale, smoothed over a period.

    Recognition aligns the model walker to each frame's edges at one of a few
    scales around the given height (:attr:`walker.recognize.RecognitionResult.scale`);
    their running mean over ``window`` frames (default: one recognised period,
    the window shifted inwards at the clip ends) estimates the slowly varying
    bias of the heights from the detection boxes. It is the scale counterpart
    of :func:`walker.hwta.placement_correction`, which does the same for the
    torso offset; the tracker's flow constraint cannot see either bias.

    Returns
    -------
    (N,) ndarray
        Factor for the standing heights.
    """
    sc = np.asarray(walk.result.scale, dtype=float).ravel()
    return shifted_running_mean(sc, walk.fit.period_frames if window is None else window)


def _extrapolate_torso(
    torso: NDArray[np.float64], s0: int, s1: int, n: int, period: float
) -> NDArray[np.float64]:
    """Whole-clip torso track: the span's, continued at the mean velocity of its
    first and last ``period`` frames."""
    out = np.zeros((n, 2))
    out[s0 : s1 + 1] = torso
    w = int(max(1, min(round(period), s1 - s0)))
    v0 = (torso[w] - torso[0]) / w if s1 > s0 else np.zeros(2)
    v1 = (torso[-1] - torso[-1 - w]) / w if s1 > s0 else np.zeros(2)
    before, after = np.arange(s0), np.arange(s1 + 1, n)
    out[:s0] = torso[0] + (before - s0)[:, None] * v0
    out[s1 + 1 :] = torso[-1] + (after - s1)[:, None] * v1
    return out


#: Frames without the walker that end a pass (she left the view; the detector
#: chains pieces of her track across shorter gaps, walker.detect.detect_walker).
PASS_GAP_FRAMES = 30
#: A turn is where the walker's reference-frame x, smoothed, retreats from its last
#: extreme by at least this many blob heights (walking back).
TURN_HEIGHTS = 1.0
#: Running-mean window (frames) of the x used to find the turns (averages the sway
#: of the blob's centroid within a step).
TURN_SMOOTH_FRAMES = 15


def _passes(
    dets: Sequence[Detection | None], hs: NDArray[np.float64], min_frames: int = MIN_SPAN_FRAMES
) -> list[tuple[int, int, int]]:
    """The walker's passes: ``(first, last, direction)`` frames, in order.

    The detections' centroids are mapped into the reference frame, filled in
    over gaps, smoothed by a running mean of :data:`TURN_SMOOTH_FRAMES`, and
    followed by a zigzag: a turn is the extreme (a running maximum while
    walking right, minimum while walking left) from which the walker then
    retreats by :data:`TURN_HEIGHTS` median blob heights. The turn frame
    starts the next pass. Passes shorter than ``min_frames`` are merged into
    the neighbouring one. One pass (the detected span, the direction of the
    overall slope) when the walker never turns. A run of more than
    :data:`PASS_GAP_FRAMES` frames without her (she left the view) also ends a
    pass: the stretches in view are split on their own, and those shorter than
    ``min_frames`` are dropped.
    """
    idx, ref, height = _reference_track(dets, hs)
    if idx.size < 2:
        raise CaptureError("the walker was detected in fewer than 2 frames")
    cuts = np.flatnonzero(np.diff(idx) > PASS_GAP_FRAMES + 1)
    if cuts.size:  # she left the view and came back: each stretch in view on its own
        out = []
        for group in np.split(idx, cuts + 1):
            if group[-1] - group[0] + 1 >= min_frames:
                alone = [dets[i] if group[0] <= i <= group[-1] else None for i in range(len(dets))]
                out += _passes(alone, hs, min_frames)
        if out:
            return out
    s0, s1 = int(idx[0]), int(idx[-1])
    t = np.arange(s0, s1 + 1)
    x = np.interp(t, idx, ref[:, 0])
    w = min(TURN_SMOOTH_FRAMES, x.size)
    pad = np.pad(x, (w // 2, w - 1 - w // 2), mode="edge")
    xs = np.convolve(pad, np.ones(w) / w, mode="valid")
    thr = TURN_HEIGHTS * max(height, 1.0)
    turns: list[int] = []
    hi_k = lo_k = ext = 0
    state = 0  # +1 walking right, -1 left, 0 not yet known
    for k in range(1, xs.size):
        if state == 0:
            hi_k = k if xs[k] > xs[hi_k] else hi_k
            lo_k = k if xs[k] < xs[lo_k] else lo_k
            if xs[hi_k] - xs[lo_k] >= thr:
                state = 1 if hi_k > lo_k else -1
                ext = hi_k if state == 1 else lo_k
        elif state * (xs[k] - xs[ext]) > 0:
            ext = k  # further in the walking direction
        elif state * (xs[ext] - xs[k]) >= thr:
            turns.append(ext)  # walking back
            seg = xs[ext : k + 1]
            ext = ext + int(np.argmin(seg) if state == 1 else np.argmax(seg))
            state = -state
    edges = [0, *sorted(set(turns)), xs.size]
    spans = [(a, b - 1) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]
    merged: list[list[int]] = []
    for a, b in spans:
        if merged and (b - a + 1 < min_frames or merged[-1][1] - merged[-1][0] + 1 < min_frames):
            merged[-1][1] = b
        else:
            merged.append([a, b])
    out = []
    for a, b in merged:
        d = 1 if xs[b] >= xs[a] else -1
        out.append((s0 + a, s0 + b, d))
    if len(out) == 1:
        out = [(s0, s1, _direction(dets, hs)[0])]
    return out

"""The whole walker capture of Cheng & Moura (1999): ``walker capture VIDEO --out DIR``.

One call runs every stage on a side-view walking video and writes the
metarepresentation and its figures:

1. read the video (:func:`read_video`), downscaled to a working size of at
   most ``max_height`` rows (results are reported in the original video's
   pixels);
2. preprocessing (:mod:`walker.stabilize`, :mod:`walker.detect`,
   :mod:`walker.pursuit`): camera stabilisation, walker detection, pursuit of
   head and torso, on a lightly smoothed copy of the frames;
3. placement: torso centre from the pursuit, standing height from the
   detection boxes (:func:`walker.recognize.placement_from_boxes`, smoothed),
   rescaled after recognition by its model scale (:func:`scale_correction`);
4. posture recognition (:func:`walker.recognize.recognize_walk`): period,
   phase, recognised angles;
5. tracking (:func:`walker.hwta.track_walk`): refined anchors and tracked
   angles;
6. texture recovery (:mod:`walker.texture`) and the background mosaic;
7. outputs: ``meta.json``, ``textures/``, ``background.png``, ``angles.png``
   (Fig. 7), ``overlay.mp4`` and ``overlay_frames.png`` (Fig. 8) and
   ``resynth.mp4`` (video synthesised from the metarepresentation).

Recognition and tracking run over the *walker span*: the frames from the first
to the last detection. Frames inside the span without a detection are bridged
(the torso interpolated between registered frames, the height interpolated);
frames outside it get the pose continued at the recognised period, the
walking prior at that pose and the torso continued at constant velocity.
Both kinds are listed in ``meta.json`` (``walker_detected``,
``filled_frames``, ``walker_span``).

Conventions: points ``(x, y)`` pixels of the original video (x right, y
down, origin at the centre of the top-left pixel); angles in degrees in the
image plane (DESIGN.md, "Walker conventions"); poses in cycles, 0 at the near
heel strike. See ``docs/walker_capture.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from walker.body import ANGLE_NAMES, BodyShape, Pose
from walker.detect import Background, Detection, build_background, detect_walker
from walker.figures import (
    OverlayVideoWriter,
    ProgressBar,
    draw_model_contour,
    montage,
    plot_angles,
)
from walker.gait import WalkingModel, available_models
from walker.hwta import TrackingResult, placement_correction, pose_from_events, track_walk
from walker.pursuit import Pursuit, track_head_torso
from walker.recognize import (
    MatchSettings,
    WalkRecognition,
    data_features,
    match_features,
    model_bank,
    placement_from_boxes,
    recognize_walk,
)
from walker.resynth import Metarep, synthesize
from walker.stabilize import Stabilization, stabilize_sequence, transform_points
from walker.texture import recover_textures

__all__ = [
    "SCHEMA",
    "STAGES",
    "ProgressCallback",
    "CaptureError",
    "CaptureResult",
    "read_video",
    "scale_correction",
    "capture",
    "add_cli_arguments",
    "run_cli",
]

#: ``schema`` field of ``meta.json``.
SCHEMA = "walker capture meta v1"
#: Default working height: larger videos are downscaled to it.
DEFAULT_MAX_HEIGHT = 360
#: Gaussian smoothing (working pixels) of the copy the preprocessing sees.
PREPROCESS_BLUR = 1.0
#: Running median window (frames) of the standing heights from the boxes.
HEIGHT_WINDOW = 15
#: Net sideways travel (blob heights, reference frame) of a walker track accepted when
#: the detector's own walking test (1 height, frame pixels) found none.
MIN_TRAVEL_HEIGHTS = 0.5
#: Fewest frames in the walker span that recognition and tracking can use.
MIN_SPAN_FRAMES = 12
#: Pursuit statuses whose torso comes from a successful registration.
REGISTERED_STATUS = frozenset({"template", "tracked", "relative", "reinit"})
#: Registered frames fitted for the constant-velocity torso at the span ends.
END_FIT_FRAMES = 15
#: ``model`` value of :func:`capture` that chooses the walking prior by recognition score.
AUTO_MODEL = "auto"
#: Prior used when no choice is asked for, and for frames outside any choice.
DEFAULT_MODEL = "cgm23"
#: Every how many span frames the candidate priors are scored by ``model="auto"``.
AUTO_FRAME_STEP = 3
#: Candidate poses per cycle of the banks that score the priors (recognition uses 48).
AUTO_BANK_POSES = 24
#: The capture's stages, in order: the ``stage_name`` values given to a progress callback.
STAGES = (
    "read",
    "stabilisation",
    "detection",
    "pursuit",
    "model choice",
    "recognition",
    "tracking",
    "textures",
    "figures",
    "overlay",
    "resynthesis",
)
#: ``progress(stage_name, frames_done, frames_total)``: see :func:`capture`.
ProgressCallback = Callable[[str, int, int], None]
#: A callback hears from a stage that loops over the frames about this many times.
PROGRESS_REPORTS_PER_STAGE = 20
#: Overlay contour colours (BGR): detected frames, frames bridged without a detection.
DETECTED_COLOUR = (0, 255, 0)
BRIDGED_COLOUR = (0, 220, 255)


class CaptureError(RuntimeError):
    """The capture cannot run: unreadable video, no walker found, too short a walk."""


@dataclass
class CaptureResult:
    """What :func:`capture` found and wrote.

    Coordinates are pixels of the original video; arrays have one row per
    frame of the whole clip.

    Attributes
    ----------
    out_dir : Path
        The output directory.
    meta : dict
        The content of ``meta.json``.
    fps : float
    n_frames : int
    period_frames, phase : float
        Recognised walking period (frames) and pose at frame 0 (paper Eq. 9).
    direction : {+1, -1}
    pose : (N,) ndarray
        Pose per frame, in [0, 1).
    torso : (N, 2) ndarray
        Torso centre ``(u, v)`` per frame.
    body_height : (N,) ndarray
        Standing height per frame, pixels.
    angles : (N, 12) ndarray
        Tracked angles, degrees, :data:`walker.body.ANGLE_NAMES` order.
    recognition_angles : (N, 12) ndarray
        Recognised angles (the walking prior at the line pose), degrees.
    anchor_frames, complement_anchor_frames : list of int
        Refined anchor (pose 0) and complement anchor (pose 0.5) frames.
    detected : (N,) ndarray of bool
        Frames where the walker was detected.
    span : (int, int)
        First and last frame of the walker span (inclusive).
    seconds : dict
        Wall time per stage, ``"total"`` (wall time of the whole capture) and
        ``"cpu"`` (CPU time of the process during the capture).
    files : dict
        Name -> path of every file written.
    recognition, tracking, pursuit, stabilization
        The stage results (working coordinates, span frames only for the
        recognition, tracking and pursuit).
    """

    out_dir: Path
    meta: dict[str, Any] = field(repr=False)
    fps: float
    n_frames: int
    period_frames: float
    phase: float
    direction: int
    pose: NDArray[np.float64] = field(repr=False)
    torso: NDArray[np.float64] = field(repr=False)
    body_height: NDArray[np.float64] = field(repr=False)
    angles: NDArray[np.float64] = field(repr=False)
    recognition_angles: NDArray[np.float64] = field(repr=False)
    anchor_frames: list[int]
    complement_anchor_frames: list[int]
    detected: NDArray[np.bool_] = field(repr=False)
    span: tuple[int, int]
    seconds: dict[str, float] = field(repr=False)
    files: dict[str, Path] = field(repr=False)
    recognition: WalkRecognition = field(repr=False)
    tracking: TrackingResult = field(repr=False)
    pursuit: Pursuit = field(repr=False)
    stabilization: Stabilization = field(repr=False)

    @property
    def ms_per_frame(self) -> float:
        """Whole capture wall time per frame, milliseconds."""
        return 1000.0 * self.seconds.get("total", float("nan")) / max(self.n_frames, 1)


# --------------------------------------------------------------------------- video input


def _work_size(width: int, height: int, max_height: int | None) -> tuple[int, int]:
    if max_height is None or height <= max_height:
        return width, height
    return max(16, int(round(width * max_height / height))), int(max_height)


def _to_bgr(frame: NDArray[Any]) -> NDArray[np.uint8]:
    img = np.asarray(frame)
    if img.dtype != np.uint8:
        raise CaptureError(f"frames must be uint8, got {img.dtype}")
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.ndim == 3 and img.shape[2] == 3:
        return img
    if img.ndim == 3 and img.shape[2] == 1:
        return cv2.cvtColor(img[:, :, 0], cv2.COLOR_GRAY2BGR)
    raise CaptureError(f"frames must be (M, N) or (M, N, 3), got {img.shape}")


def _iter_video(
    path: Path, max_frames: int | None
) -> tuple[Iterator[NDArray[np.uint8]], float, int]:
    if not path.exists():
        raise CaptureError(f"video not found: {path}")
    if not path.is_file():
        raise CaptureError(f"not a video file: {path}")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        cap.release()
        raise CaptureError(f"cannot open {path} as a video (unknown format or corrupt file)")
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    count = int(max(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0, 0))
    if max_frames is not None:
        count = min(count, max_frames) if count > 0 else max_frames

    def frames() -> Iterator[NDArray[np.uint8]]:
        try:
            k = 0
            while max_frames is None or k < max_frames:
                ok, frame = cap.read()
                if not ok or frame is None:
                    break
                k += 1
                yield frame
        finally:
            cap.release()

    return frames(), fps, count


def read_video(
    path: str | Path,
    *,
    max_frames: int | None = None,
    max_height: int | None = DEFAULT_MAX_HEIGHT,
) -> tuple[list[NDArray[np.uint8]], float, tuple[int, int]]:
    """Read a video, downscaled to at most ``max_height`` rows.

    Parameters
    ----------
    path : path
        Any video OpenCV can decode.
    max_frames : int, optional
        Read at most this many frames from the start.
    max_height : int or None
        Frames taller than this are resized (``cv2.INTER_AREA``) to this
        height, keeping the aspect ratio; None keeps the original size.

    Returns
    -------
    frames : list of (h, w, 3) ndarray of uint8
        BGR frames at the working size.
    fps : float
        Frame rate stored in the file (0 if unknown).
    size : (int, int)
        Original ``(width, height)``.

    Raises
    ------
    CaptureError
        Missing file, a file OpenCV cannot open, or one without a decodable
        frame.
    """
    it, fps, _ = _iter_video(Path(path), max_frames)
    out: list[NDArray[np.uint8]] = []
    size = (0, 0)
    work = (0, 0)
    for frame in it:
        if not out:
            size = (int(frame.shape[1]), int(frame.shape[0]))
            work = _work_size(*size, max_height)
        out.append(_resize(frame, work))
    if not out:
        raise CaptureError(f"no frame could be decoded from {path} (corrupt or empty video)")
    return out, fps, size


def _resize(frame: NDArray[np.uint8], work: tuple[int, int]) -> NDArray[np.uint8]:
    img = _to_bgr(frame)
    if (img.shape[1], img.shape[0]) == work:
        return img
    return cv2.resize(img, work, interpolation=cv2.INTER_AREA)


# --------------------------------------------------------------------------- helpers


def _work_to_original(size: tuple[int, int], work: tuple[int, int]) -> NDArray[np.float64]:
    """``(3, 3)`` map of working pixels to original pixels (``cv2.resize`` pixel centres)."""
    sx, sy = size[0] / work[0], size[1] / work[1]
    return np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])


def _interp_missing(values: NDArray[np.float64], known: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Linear interpolation of ``values`` over the frames where ``known`` is False."""
    t = np.arange(values.shape[0], dtype=float)
    if not known.any():
        return values.copy()
    return np.interp(t, t[known], values[known])


def _running_median(x: NDArray[np.float64], window: int) -> NDArray[np.float64]:
    n = x.shape[0]
    half = max(window // 2, 0)
    out = np.empty(n)
    for i in range(n):
        out[i] = float(np.median(x[max(0, i - half) : i + half + 1]))
    return out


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
    dets = detect_walker(prep, hs, bg)
    relaxed = not any(d is not None for d in dets)
    if relaxed:
        dets = detect_walker(prep, hs, bg, min_travel=0.0)
    idx, ref, height = _reference_track(dets, hs)
    travel = float(abs(ref[-1, 0] - ref[0, 0]) / max(height, 1.0)) if idx.size else 0.0
    info = {
        "camera_moves": moving,
        "walking_test": "reference" if relaxed else "detector",
        "travel_heights": travel,
    }
    if relaxed and travel < MIN_TRAVEL_HEIGHTS:
        dets = [None] * len(dets)
    return dets, mosaic, info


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
    earlier candidate; the default prior is tried first.
    """
    names = list(candidates) if candidates is not None else available_models()
    if DEFAULT_MODEL in names:
        names.remove(DEFAULT_MODEL)
        names.insert(0, DEFAULT_MODEL)
    banks = {name: model_bank(name, direction, n_poses=AUTO_BANK_POSES) for name in names}
    geometry = banks[names[0]].geometry
    st = MatchSettings()
    feats = [
        data_features(frames[i], torso[i], float(heights[i]), geometry, st, masks[i])
        for i in range(0, len(frames), max(int(step), 1))
    ]
    feats = [f for f in feats if f.xs.size > 0]
    scores: dict[str, float] = {}
    for name, bank in banks.items():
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
    frames. Heights come from the boxes that do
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
    smooth[known] = _running_median(heights[known], HEIGHT_WINDOW)
    heights = _interp_missing(smooth, ok)
    torso = np.asarray(pursuit.torso, dtype=float).copy()
    registered = np.array([st in REGISTERED_STATUS for st in pursuit.status])
    reg = np.flatnonzero(registered)
    t = np.arange(n)
    if reg.size >= 2:
        inner = ~registered & (t > reg[0]) & (t < reg[-1])
        for j in range(2):
            torso[inner, j] = _interp_missing(torso[:, j], registered)[inner]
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
    n = sc.size
    win = float(walk.fit.period_frames if window is None else window)
    half = max(int(round(win / 2)), 0)
    if n == 0 or half == 0:
        return sc.copy()
    width = min(2 * half + 1, n)
    c = np.concatenate([[0.0], np.cumsum(sc)])
    lo = np.clip(np.arange(n) - half, 0, n - width)
    return (c[lo + width] - c[lo]) / width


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


def _event_period(
    anchor_times: NDArray[np.float64], complement_times: NDArray[np.float64]
) -> float | None:
    """Mean cycle duration (frames) between the first and the last refined event, or None.

    Anchors are at pose 0 and complement anchors at pose 0.5; the events are
    put in time order and their poses unwrapped, as in
    :func:`walker.hwta.pose_from_events`.
    """
    ev = sorted(
        [(float(t), 0.0) for t in anchor_times] + [(float(t), 0.5) for t in complement_times]
    )
    if len(ev) < 2:
        return None
    phi = np.array([e[1] for e in ev])
    steps = np.mod(np.diff(phi), 1.0)
    steps = np.where(steps == 0.0, 1.0, steps)
    cycles = float(steps.sum())
    return (ev[-1][0] - ev[0][0]) / cycles if cycles > 0 else None


def _round_list(x: NDArray[Any], digits: int = 4) -> list[Any]:
    arr = np.asarray(x, dtype=float)
    out = np.round(arr, digits).tolist()
    if not np.all(np.isfinite(arr)):

        def clean(v: Any) -> Any:
            if isinstance(v, list):
                return [clean(u) for u in v]
            return v if math.isfinite(v) else None

        out = clean(out)
    return out


def _angles_dict(a: NDArray[np.float64]) -> dict[str, list[float]]:
    return {name: _round_list(a[:, j]) for j, name in enumerate(ANGLE_NAMES)}


def _video_writer(path: Path, fps: float, size: tuple[int, int]) -> cv2.VideoWriter:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), size)
    if not writer.isOpened():
        raise OSError(f"cannot open an mp4v video writer for {path}")
    return writer


class _Stages:
    """Wall time per stage, and progress: a bar (drawn only on a terminal) or a callback.

    The bar counts ``frames x stages`` steps: each stage is worth one pass over
    the frames, advanced per frame where a stage loops over frames itself. A
    callback hears ``(stage, 0, n)`` when a stage begins, ``(stage, k, n)``
    about :data:`PROGRESS_REPORTS_PER_STAGE` times while a stage loops over
    the frames, and ``(stage, n, n)`` when it ends.
    """

    NAMES = STAGES

    def __init__(self, n_frames: int, progress: bool | ProgressCallback) -> None:
        self.n = max(int(n_frames), 1)
        total = self.n * len(self.NAMES)
        self.callback: ProgressCallback | None = progress if callable(progress) else None
        self.bar = (
            ProgressBar(total, label="capture") if progress and self.callback is None else None
        )
        self.seconds: dict[str, float] = {}
        self.current: str | None = None
        self._ticks = 0
        self._reported = 0
        self._t = time.perf_counter()

    def set_frames(self, n_frames: int) -> None:
        """The number of frames, once known (the file's frame count is an estimate)."""
        self.n = max(int(n_frames), 1)
        if self.bar is not None:
            self.bar.total = self.n * len(self.NAMES)

    def _report(self, done: int) -> None:
        if self.callback is not None and self.current is not None:
            self._reported = done
            self.callback(self.current, int(done), int(self.n))

    def begin(self, name: str) -> None:
        """End the current stage and start ``name``."""
        self.end()
        self.current, self._ticks, self._t = name, 0, time.perf_counter()
        if self.bar is not None:
            self.bar.label = f"capture: {name}"
            self.bar.update(0)
        self._report(0)

    def tick(self, n: int = 1) -> None:
        """``n`` frames of the current stage done."""
        self._ticks += n
        if self.bar is not None:
            self.bar.update(n)
        step = max(self.n // PROGRESS_REPORTS_PER_STAGE, 1)
        if self._ticks - self._reported >= step and self._ticks < self.n:
            self._report(self._ticks)

    def end(self) -> None:
        if self.current is None:
            return
        self.seconds[self.current] = self.seconds.get(self.current, 0.0) + (
            time.perf_counter() - self._t
        )
        if self.bar is not None and self._ticks < self.n:
            self.bar.update(self.n - self._ticks)
        self._report(self.n)
        self.current = None

    def close(self) -> None:
        self.end()
        if self.bar is not None:
            self.bar.close()


# --------------------------------------------------------------------------- capture


def capture(
    video: str | Path | Sequence[NDArray[np.uint8]] | NDArray[np.uint8],
    out_dir: str | Path,
    *,
    fps: float | None = None,
    model: str = AUTO_MODEL,
    progress: bool | ProgressCallback = True,
    max_height: int | None = DEFAULT_MAX_HEIGHT,
    max_frames: int | None = None,
    direction: int | None = None,
    resynth: bool = True,
    overlay: bool = True,
) -> CaptureResult:
    """Capture a walker from a side-view video and write its metarepresentation.

    Parameters
    ----------
    video : path, or sequence of (M, N, 3) ndarray of uint8
        A video file, or the frames themselves (BGR or grey).
    out_dir : path
        Output directory (created); see the module docstring for its files.
    fps : float, optional
        Frame rate; default the file's (30 when the file does not say, or for
        frames given as arrays).
    model : str
        Walking prior (:func:`walker.gait.available_models`), or ``"auto"``
        (default): the prior whose per-frame pose matching scores best on
        the walker (mean best similarity on every :data:`AUTO_FRAME_STEP`-th
        span frame, :func:`_choose_model`); ``meta.json`` records the choice
        and every candidate's score (``model_choice``).
    progress : bool or callable
        True: show a progress bar on stderr when it is a terminal; False:
        nothing. A callable ``progress(stage_name, frames_done,
        frames_total)`` (:data:`ProgressCallback`) is called instead of any
        bar, from the calling thread: with ``frames_done = 0`` when each stage
        of :data:`STAGES` begins, with ``frames_done = frames_total`` when it
        ends (stages skipped by ``resynth=False`` or ``overlay=False`` still
        begin and end), and about :data:`PROGRESS_REPORTS_PER_STAGE` times in
        between during the stages that loop over the frames (``read``,
        ``overlay``, ``resynthesis``). ``frames_total`` is the number of
        frames of the clip: during ``read`` the file's frame count (an
        estimate, possibly 0 when the file does not say, reported as 1),
        afterwards the number of frames read. Stages reached before an error
        are reported; an exception raised by the callback aborts the capture.
    max_height : int or None
        Working height: taller videos are downscaled to it for the analysis.
    max_frames : int, optional
        Use only the first frames of the video.
    direction : {+1, -1}, optional
        Walking direction (+1 left to right); default estimated from the
        detections.
    resynth : bool
        Write ``resynth.mp4`` (the video synthesised from the
        metarepresentation).
    overlay : bool
        Write ``overlay.mp4`` (model contour over the frames).

    Returns
    -------
    CaptureResult

    Raises
    ------
    CaptureError
        Unreadable video, no walker detected, or a walk too short to analyse.
    """
    t_start = time.perf_counter()
    t_cpu = time.process_time()
    out = Path(out_dir)
    wm = None if model == AUTO_MODEL else WalkingModel.load(model)
    if direction is not None and direction not in (1, -1):
        raise ValueError("direction must be +1 or -1")

    # ---- input
    source: str | None
    if isinstance(video, (str, Path)):
        source = str(video)
        it, file_fps, count = _iter_video(Path(video), max_frames)
    else:
        source = None
        seq = list(video)[:max_frames]
        it, file_fps, count = iter(seq), 0.0, len(seq)
    stages = _Stages(count, progress)
    stages.begin("read")
    try:
        frames: list[NDArray[np.uint8]] = []
        size = work = (0, 0)
        for frame in it:
            if not frames:
                size = (int(frame.shape[1]), int(frame.shape[0]))
                work = _work_size(*size, max_height)
            frames.append(_resize(frame, work))
            stages.tick()
        if not frames:
            raise CaptureError(
                f"no frame could be decoded from {source} (corrupt or empty video)"
                if source
                else "no frames"
            )
        n = len(frames)
        stages.set_frames(n)
        rate = float(fps) if fps else (file_fps if file_fps and np.isfinite(file_fps) else 30.0)
        if not rate > 0:
            raise ValueError("fps must be positive")
        out.mkdir(parents=True, exist_ok=True)
        return _run(
            frames,
            out,
            source,
            size,
            work,
            rate,
            wm,
            model,
            direction,
            resynth,
            overlay,
            stages,
            (t_start, t_cpu),
        )
    finally:
        stages.close()


def _run(
    frames: list[NDArray[np.uint8]],
    out: Path,
    source: str | None,
    size: tuple[int, int],
    work: tuple[int, int],
    rate: float,
    wm: WalkingModel | None,
    model: str,
    direction: int | None,
    resynth: bool,
    overlay: bool,
    stages: _Stages,
    started: tuple[float, float],
) -> CaptureResult:
    n = len(frames)
    rows, cols = frames[0].shape[:2]
    t_start, t_cpu = started

    # ---- preprocessing on a lightly smoothed copy (sensor noise, compression)
    stages.begin("stabilisation")
    prep = [cv2.GaussianBlur(f, (0, 0), PREPROCESS_BLUR) for f in frames]
    stab = stabilize_sequence(prep)
    hs = stab.homographies
    stages.begin("detection")
    dets, background, det_info = _detect(frames, prep, stab)
    detected = np.array([d is not None for d in dets])
    if not detected.any():
        raise CaptureError("no walker detected in the video")
    found = np.flatnonzero(detected)
    s0, s1 = int(found[0]), int(found[-1])
    if s1 - s0 + 1 < MIN_SPAN_FRAMES:
        raise CaptureError(
            f"the walker is visible in frames {s0}..{s1} only; at least "
            f"{MIN_SPAN_FRAMES} frames are needed"
        )
    est_dir, speed = _direction(dets, hs)
    walk_dir = est_dir if direction is None else int(direction)

    stages.begin("pursuit")
    span = slice(s0, s1 + 1)
    sdets = dets[span]
    pursuit = track_head_torso(prep[span], detections=sdets, homographies=hs[span])
    torso, heights = _placement(sdets, pursuit, (rows, cols))

    # ---- choice of the walking prior, posture recognition and tracking over the span
    stages.begin("model choice")
    sframes = frames[span]
    masks = [None if d is None else d.mask for d in sdets]
    choice: dict[str, Any] = {"requested": model}
    if wm is None:
        model, scores = _choose_model(sframes, torso, heights, walk_dir, masks)
        wm = WalkingModel.load(model)
        choice.update(
            {
                "chosen": model,
                "score": "mean best pose similarity (Eq. 8)",
                "frame_step": AUTO_FRAME_STEP,
                "bank_poses": AUTO_BANK_POSES,
                "scores": {k: round(v, 5) for k, v in scores.items()},
            }
        )
    else:
        choice["chosen"] = model
    stages.begin("recognition")
    try:
        walk = recognize_walk(sframes, torso, heights, walk_dir, wm, masks=masks)
    except ValueError as exc:  # no edges near the placement, no line fits
        raise CaptureError(f"posture recognition failed on frames {s0}..{s1}: {exc}") from exc
    stages.begin("tracking")
    height_factor = scale_correction(walk)
    heights = heights * height_factor
    track = track_walk(sframes, walk, torso, heights, walk_dir, wm)

    stages.begin("textures")
    fit = walk.fit
    line_period = float(fit.period_frames)
    refined = _event_period(track.anchor_times, track.complement_times)
    period = line_period if refined is None else refined
    m = s1 - s0 + 1
    torso_span = torso + placement_correction(walk) + track.offset
    line_pose = fit.pose_at(np.arange(n) - s0)
    if track.anchor_times.size + track.complement_times.size > 0:
        # the pose through the refined events, continued at the line's slope outside them
        pose = pose_from_events(
            track.anchor_times + s0, track.complement_times + s0, n, line_period
        )
    else:
        pose = line_pose.copy()
    rec_angles = wm.angles(line_pose)
    angles = wm.angles(pose)
    angles[span] = track.angles
    torso_all = _extrapolate_torso(torso_span, s0, s1, n, line_period)
    heights_all = np.empty(n)
    heights_all[span] = heights
    heights_all[:s0] = heights[0]
    heights_all[s1 + 1 :] = heights[-1]
    anchors = [a + s0 for a in track.anchors]
    complements = [a + s0 for a in track.complement_anchors]

    # ---- textures and background
    use = sorted({j for a in track.anchors + track.complement_anchors for j in (a - 1, a, a + 1)})
    use = [j for j in use if 0 <= j < m]
    shapes = [BodyShape(float(h)) for h in heights]
    textures = recover_textures(sframes, (torso_span, track.angles), shapes, walk_dir, use or None)

    # ---- files
    stages.begin("figures")
    files: dict[str, Path] = {}
    files["textures"] = textures.save(out / "textures").parent
    files["background"] = out / "background.png"
    if not cv2.imwrite(str(files["background"]), background.image):
        raise OSError(f"cannot write {files['background']}")
    frame_numbers = np.arange(s0, s1 + 1)
    plot = plot_angles(
        {k: v[span] for k, v in _as_dict(angles).items()},
        {k: v[span] for k, v in _as_dict(rec_angles).items()},
        out / "angles.png",
        frames=frame_numbers,
        title="Joint angles: recognised (dashed) and tracked (solid)",
    )
    files["angles_plot"] = Path(plot.path) if plot.path else out / "angles.png"
    stages.begin("overlay")
    if overlay:
        files["overlay"], files["overlay_frames"] = _write_overlay(
            out, frames, torso_all, heights_all, angles, walk_dir, rate, s0, s1, detected, stages
        )
    stages.begin("resynthesis")
    if resynth:
        meta_rep = Metarep(
            fps=rate,
            size=(cols, rows),
            shape=BodyShape(float(np.median(heights))),
            direction=walk_dir,
            torso=torso_span,
            angles=track.angles,
            textures=textures,
            background=background,
            homographies=hs[span],
            heights=heights,
            period_frames=period,
            phase=float(pose[s0]),
        )
        files["resynth"] = _write_resynth(out, meta_rep, background, hs, s0, s1, n, rate, stages)
    stages.end()

    # ---- meta.json (original video pixels)
    a_o = _work_to_original(size, work)
    a_inv = np.linalg.inv(a_o)
    sx, sy = size[0] / work[0], size[1] / work[1]
    torso_o = transform_points(a_o, torso_all)
    heights_o = heights_all * sy
    hs_o = np.array([a_o @ h @ a_inv for h in hs])
    hs_o /= hs_o[:, 2:3, 2:3]
    boxes_o: list[list[float] | None] = []
    for d in dets:
        if d is None:
            boxes_o.append(None)
        else:
            x, y, w, h = d.bbox
            boxes_o.append([round(x * sx, 2), round(y * sy, 2), round(w * sx, 2), round(h * sy, 2)])
    status = ["outside span"] * n
    status[s0 : s1 + 1] = pursuit.status
    residual = np.full(n, np.nan)
    residual[span] = track.residual
    filled = [int(k) for k in np.flatnonzero(~detected)]
    seconds = dict(stages.seconds)
    seconds["total"] = time.perf_counter() - t_start
    seconds["cpu"] = time.process_time() - t_cpu
    meta: dict[str, Any] = {
        "schema": SCHEMA,
        "source": source,
        "fps": rate,
        "frames": n,
        "width": size[0],
        "height": size[1],
        "work_size": list(work),
        "work_scale": [sx, sy],
        "model": model,
        "model_choice": choice,
        "direction": walk_dir,
        "direction_estimated": est_dir,
        "period_frames": period,
        "period_s": period / rate,
        "cadence_steps_per_min": 120.0 * rate / period,
        "phase": float(pose[0]),
        "pose": _round_list(pose, 5),
        "anchor_frames": anchors,
        "complement_anchor_frames": complements,
        "anchor_times": _round_list(track.anchor_times + s0, 3),
        "complement_anchor_times": _round_list(track.complement_times + s0, 3),
        "cycle_durations_frames": _round_list(np.diff(track.anchor_times), 3),
        "recognition": {
            "period_frames": line_period,
            "phase": float(line_pose[0]),
            "anchor_frames": [a + s0 for a in walk.anchor_frames],
            "complement_anchor_frames": [a + s0 for a in walk.complement_anchor_frames],
            "line_support": float(fit.support),
            "half_cycle_source": fit.half_cycle_source,
            "half_cycle_margin": float(fit.half_cycle_margin),
        },
        "torso": _round_list(torso_o, 3),
        "body_height_px": _round_list(heights_o, 3),
        "height_correction": float(np.mean(height_factor)),
        "angle_names": list(ANGLE_NAMES),
        "angles_deg": _angles_dict(angles),
        "recognition_angles_deg": _angles_dict(rec_angles),
        "walker_span": [s0, s1],
        "walker_detected": [bool(x) for x in detected],
        "filled_frames": filled,
        "walker_boxes": boxes_o,
        "pursuit_status": status,
        "tracking_residual": _round_list(residual, 3),
        "homographies": _round_list(hs_o, 9),
        "stabilisation_ok": [bool(i.ok) for i in stab.infos],
        "camera_moves": bool(det_info["camera_moves"]),
        "walker_travel_heights": float(det_info["travel_heights"]),
        "walking_test": det_info["walking_test"],
        "walker_speed_px_per_frame": float(speed * sx),
        "timings_s": {k: round(v, 4) for k, v in seconds.items()},
        "files": {k: str(p.relative_to(out)) for k, p in files.items()},
        "conventions": (
            "points (x, y) in pixels of the original video, x right, y down, origin at the "
            "centre of the top-left pixel; torso = torso centre [u, v]; angles in degrees in "
            "the image plane (DESIGN.md, Walker conventions); pose in cycles, 0 = near heel "
            "strike; homographies map frame pixels to frame-0 pixels; frames outside "
            "walker_span and frames listed in filled_frames have no detection: their values "
            "are interpolated (inside the span) or continued from the span (outside it)"
        ),
    }
    files["meta"] = out / "meta.json"
    meta["files"]["meta"] = "meta.json"
    text = json.dumps(meta, allow_nan=False, separators=(",", ":"))
    files["meta"].write_text(text + "\n", encoding="utf-8")
    seconds["total"] = time.perf_counter() - t_start
    seconds["cpu"] = time.process_time() - t_cpu
    return CaptureResult(
        out_dir=out,
        meta=meta,
        fps=rate,
        n_frames=n,
        period_frames=period,
        phase=float(meta["phase"]),
        direction=walk_dir,
        pose=pose,
        torso=torso_o,
        body_height=heights_o,
        angles=angles,
        recognition_angles=rec_angles,
        anchor_frames=anchors,
        complement_anchor_frames=complements,
        detected=detected,
        span=(s0, s1),
        seconds=seconds,
        files=files,
        recognition=walk,
        tracking=track,
        pursuit=pursuit,
        stabilization=stab,
    )


def _as_dict(a: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
    return {name: a[:, j] for j, name in enumerate(ANGLE_NAMES)}


def _write_overlay(
    out: Path,
    frames: Sequence[NDArray[np.uint8]],
    torso: NDArray[np.float64],
    heights: NDArray[np.float64],
    angles: NDArray[np.float64],
    direction: int,
    rate: float,
    s0: int,
    s1: int,
    detected: NDArray[np.bool_],
    stages: _Stages,
) -> tuple[Path, Path]:
    """``overlay.mp4`` (contour writer where detected, yellow where bridged) and a montage."""
    rows, cols = frames[0].shape[:2]
    path = out / "overlay.mp4"
    picks = set(np.linspace(s0, s1, 8).round().astype(int).tolist())
    tiles, labels = [], []
    writer = OverlayVideoWriter(path, rate, (cols, rows), colour=DETECTED_COLOUR)
    try:
        for k, frame in enumerate(frames):
            if s0 <= k <= s1:
                pose = Pose(float(torso[k, 0]), float(torso[k, 1]), angles[k])
                shape = BodyShape(float(heights[k]))
                if detected[k]:
                    img = writer.write(frame, shape, pose, direction)
                else:
                    img = draw_model_contour(frame, shape, pose, direction, colour=BRIDGED_COLOUR)
                    writer.write(img)
            else:
                img = writer.write(frame)
            if k in picks:
                tiles.append(img)
                labels.append(f"frame {k}")
            stages.tick()
    finally:
        writer.close()
    mpath = out / "overlay_frames.png"
    montage(tiles, columns=4, labels=labels, path=mpath)
    return path, mpath


def _write_resynth(
    out: Path,
    meta: Metarep,
    background: Any,
    hs: NDArray[np.float64],
    s0: int,
    s1: int,
    n: int,
    rate: float,
    stages: _Stages,
) -> Path:
    """``resynth.mp4``: the walker re-rendered from the metarepresentation over the mosaic."""
    path = out / "resynth.mp4"
    writer = _video_writer(path, rate, meta.size)
    try:
        synth = synthesize(meta)
        for k in range(n):
            if s0 <= k <= s1:
                img = next(synth)
            else:
                img, _, _ = background.in_frame(hs[k], (meta.size[1], meta.size[0]))
            writer.write(np.ascontiguousarray(img))
            stages.tick()
    finally:
        writer.release()
    return path


# --------------------------------------------------------------------------- CLI


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``walker capture``."""
    parser.add_argument("video", metavar="VIDEO", type=Path, help="side-view walking video")
    parser.add_argument("--out", metavar="DIR", type=Path, required=True, help="output directory")
    parser.add_argument("--fps", type=float, default=None, help="frame rate (default: the file's)")
    parser.add_argument(
        "--model",
        default=AUTO_MODEL,
        help="walking prior (cgm23 or schwartz2008_<VerySlow|Slow|Free|Fast|VeryFast>), "
        "or auto (default): the best-matching one",
    )
    parser.add_argument(
        "--direction",
        type=int,
        choices=(1, -1),
        default=None,
        help="walking direction, 1 = left to right (default: estimated)",
    )
    parser.add_argument(
        "--max-height",
        type=int,
        default=DEFAULT_MAX_HEIGHT,
        help=f"working height; taller videos are downscaled (default {DEFAULT_MAX_HEIGHT})",
    )
    parser.add_argument("--max-frames", type=int, default=None, help="use only the first frames")
    parser.add_argument("--no-resynth", action="store_true", help="do not write resynth.mp4")
    parser.add_argument("--no-overlay", action="store_true", help="do not write overlay.mp4")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no summary")


def run_cli(args: argparse.Namespace) -> int:
    """Run ``walker capture``; returns the exit status."""
    if args.fps is not None and not args.fps > 0:
        print("walker capture: --fps must be positive", file=sys.stderr)
        return 2
    if args.max_frames is not None and args.max_frames < 1:
        print("walker capture: --max-frames must be >= 1", file=sys.stderr)
        return 2
    try:
        res = capture(
            args.video,
            args.out,
            fps=args.fps,
            model=args.model,
            progress=not args.quiet,
            max_height=args.max_height,
            max_frames=args.max_frames,
            direction=args.direction,
            resynth=not args.no_resynth,
            overlay=not args.no_overlay,
        )
    except (CaptureError, KeyError, OSError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"walker capture: error: {msg}", file=sys.stderr)
        return 1
    if not args.quiet:
        print(
            f"{res.n_frames} frames, walker in {res.span[0]}..{res.span[1]}, "
            f"period {res.period_frames:.2f} frames ({res.period_frames / res.fps:.2f} s), "
            f"phase {res.phase:.3f}, direction {res.direction:+d}, "
            f"{res.n_frames / res.seconds['total']:.1f} frames/s -> {res.out_dir / 'meta.json'}"
        )
    return 0

"""The walker capture as a pure computation: frames in, a :class:`WalkCapture` out.

No file is read or written here (:mod:`walker.capture.outputs` writes them;
:func:`walker.capture.capture` does both). Stages, in order (the names of
:data:`walker.capture.STAGES` after ``read``): stabilisation, detection,
pursuit, model choice, recognition, tracking, textures. Coordinates are
working pixels (the frames as given); :func:`walker.capture.outputs.build_meta`
maps them to the pixels of the original video when the frames were
downscaled.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from walker.body import BodyShape
from walker.capture.period import PeriodEstimate, period_estimate
from walker.capture.progress import ProgressCallback, _Stages
from walker.capture.steps import (
    AUTO_BANK_POSES,
    AUTO_FRAME_STEP,
    AUTO_MODEL,
    MIN_SPAN_FRAMES,
    PREPROCESS_BLUR,
    _choose_model,
    _detect,
    _direction,
    _extrapolate_torso,
    _passes,
    _placement,
    brighten_underexposed,
    scale_correction,
)
from walker.capture.video import CaptureError, _check_work_size, _to_bgr
from walker.detect import Background, Detection
from walker.gait import WalkingModel, contact_pose_shift
from walker.hwta import TrackingResult, placement_correction, pose_from_events, track_walk
from walker.pursuit import Pursuit, track_head_torso
from walker.recognize import DataFeatures, WalkRecognition, model_bank, recognize_walk
from walker.stabilize import (
    Stabilization,
    identity_stabilization,
    stabilize_sequence,
    static_camera_test,
)
from walker.texture import PartTextures, recover_textures

__all__ = ["WalkCapture", "analyze_walk", "walker_passes"]


@dataclass
class WalkCapture:
    """What the capture computes from the frames (working pixels), before any output.

    Per-frame arrays have one row per frame of the whole clip unless said
    otherwise; ``span`` arrays have one row per frame of the walker span.

    Attributes
    ----------
    fps : float
    n_frames : int
    frame_size : (int, int)
        ``(width, height)`` of the frames analysed.
    model : str
        The walking prior used; ``model_choice`` says how it was chosen.
    walking_model : WalkingModel
    direction, direction_estimated : {+1, -1}
        Walking direction used, and the one estimated from the detections.
    speed : float
        Sideways speed of the detections in the reference frame, px/frame.
    stabilization : Stabilization
    detections : list of Detection or None
    background : Background
        Median mosaic of the frames (unsmoothed).
    detection_info : dict
        ``camera_moves``, ``walking_test``, ``travel_heights``.
    detected : (N,) ndarray of bool
    span : (int, int)
        First and last frame of the walker span (inclusive).
    pursuit : Pursuit
        Over the span.
    recognition : WalkRecognition
        Over the span.
    tracking : TrackingResult
        Over the span.
    height_factor : (M,) ndarray
        :func:`scale_correction` applied to the span heights.
    span_heights : (M,) ndarray
        Standing heights over the span, corrected.
    span_torso : (M, 2) ndarray
        Torso centres over the span, with the placement and tracking
        corrections.
    line_period, period_frames : float
        Period of the recognised line, and the reported one: the mean cycle
        through the refined events fused with the line's
        (:func:`walker.capture.period.period_estimate`).
    line_pose, pose : (N,) ndarrays
        Pose of the line and through the refined events.
    recognition_angles, angles : (N, 12) ndarrays
        The prior at the line pose; tracked over the span, the prior at
        ``pose`` outside it.
    torso, body_height : (N, 2) and (N,) ndarrays
        Whole-clip torso (continued outside the span) and heights.
    anchor_frames, complement_anchor_frames : list of int
        Refined events, clip frames.
    textures : PartTextures
    passes : list of dict
        The walker's passes (she may turn round and walk back), clip frames:
        ``start``, ``end``, ``direction``, ``main`` (the longest, whose
        results the other fields give), ``model``, ``period_frames``,
        ``line_period_frames``, ``period_estimate`` (what the period was
        made of, :meth:`PeriodEstimate.as_dict`), the refined events (frames and times, at
        the reported poses 0 and 0.5), ``pose_shift``. One entry when she
        never turns.
    pose_shift : float
        The main pass's prior's :func:`walker.gait.contact_pose_shift`: the
        reported pose is the prior's pose (``pose``, ``line_pose``, on which
        the angles, anchors and tracking are computed) plus this, so that
        pose 0 is the contact for every prior.
    pose_origin : (N,) ndarray or None
        The shift per frame (each pass's prior's); None: 0.
    """

    fps: float
    n_frames: int
    frame_size: tuple[int, int]
    model: str
    model_choice: dict[str, Any]
    walking_model: WalkingModel = field(repr=False)
    direction: int
    direction_estimated: int
    speed: float
    stabilization: Stabilization = field(repr=False)
    detections: list[Detection | None] = field(repr=False)
    background: Background = field(repr=False)
    detection_info: dict[str, Any]
    detected: NDArray[np.bool_] = field(repr=False)
    span: tuple[int, int]
    pursuit: Pursuit = field(repr=False)
    recognition: WalkRecognition = field(repr=False)
    tracking: TrackingResult = field(repr=False)
    height_factor: NDArray[np.float64] = field(repr=False)
    span_heights: NDArray[np.float64] = field(repr=False)
    span_torso: NDArray[np.float64] = field(repr=False)
    line_period: float
    period_frames: float
    line_pose: NDArray[np.float64] = field(repr=False)
    pose: NDArray[np.float64] = field(repr=False)
    recognition_angles: NDArray[np.float64] = field(repr=False)
    angles: NDArray[np.float64] = field(repr=False)
    torso: NDArray[np.float64] = field(repr=False)
    body_height: NDArray[np.float64] = field(repr=False)
    anchor_frames: list[int]
    complement_anchor_frames: list[int]
    textures: PartTextures = field(repr=False)
    passes: list[dict[str, Any]] = field(default_factory=list)
    pose_shift: float = 0.0
    pose_origin: NDArray[np.float64] | None = field(default=None, repr=False)

    @property
    def span_slice(self) -> slice:
        """The walker span as a slice of the clip's frames."""
        return slice(self.span[0], self.span[1] + 1)

    @property
    def reported_pose(self) -> NDArray[np.float64]:
        """The pose as reported (``meta.json``): 0 at the near foot's contact."""
        if self.pose_origin is None:
            return self.pose
        return np.mod(self.pose + self.pose_origin, 1.0)

    @property
    def reported_line_pose(self) -> NDArray[np.float64]:
        """The recognised line's pose as reported (the main pass's prior's shift)."""
        return np.mod(self.line_pose + self.pose_shift, 1.0)

    def reported_events(self) -> tuple[list[int], list[int], NDArray, NDArray]:
        """The main pass's refined events at the reported poses 0 and 0.5:
        anchor frames, complement frames, anchor times, complement times (clip frames)."""
        s0, tr = self.span[0], self.tracking
        return reported_events(
            tr.anchor_times + s0, tr.complement_times + s0, self.pose_shift,
            self.period_frames, self.n_frames,
        )  # fmt: skip


def reported_events(
    anchor_times: NDArray[np.float64],
    complement_times: NDArray[np.float64],
    shift: float,
    period_frames: float,
    n_frames: int,
) -> tuple[list[int], list[int], NDArray[np.float64], NDArray[np.float64]]:
    """Events at the prior's poses 0 and 0.5 moved to the reported poses 0 and 0.5.

    The reported pose is the prior's plus ``shift`` cycles
    (:func:`walker.gait.contact_pose_shift`), so each event comes
    ``shift * period_frames`` frames earlier. Returns the anchor and complement
    frames (nearest frames within the clip, sorted, unique) and times.

    Examples
    --------
    >>> reported_events(np.array([10.0, 43.2]), np.array([26.5]), 0.015, 33.0, 60)[:2]
    ([10, 43], [26])
    """
    dt = float(shift) * float(period_frames)
    ta = np.asarray(anchor_times, dtype=float) - dt
    tc = np.asarray(complement_times, dtype=float) - dt

    def frames(t: NDArray[np.float64]) -> list[int]:
        return sorted({int(np.rint(x)) for x in t if -0.5 <= x < n_frames - 0.5})

    return frames(ta), frames(tc), ta, tc


@dataclass
class _Preprocessed:
    """Stabilisation and detection of the whole clip."""

    prep: list[NDArray[np.uint8]]
    stab: Stabilization
    dets: list[Detection | None]
    background: Background
    info: dict[str, Any]
    detected: NDArray[np.bool_]
    span: tuple[int, int]
    direction_estimated: int
    speed: float


def _preprocess(frames: list[NDArray[np.uint8]], stages: _Stages) -> _Preprocessed:
    """Stabilisation and detection on a lightly smoothed copy (sensor noise, compression)."""
    stages.begin("stabilisation")
    still = static_camera_test(frames)
    prep = []
    for i, f in enumerate(frames):
        if still.static:
            stages.within(i, len(frames))
        prep.append(cv2.GaussianBlur(f, (0, 0), PREPROCESS_BLUR))
    if still.static:
        # a still camera: no registration (on a plain wall the features would sit
        # on the walker and the homographies follow her)
        stab = identity_stabilization(len(prep), prep[0].shape[:2])
    else:
        stab = stabilize_sequence(prep, progress=stages.within)
    hs = stab.homographies
    stages.begin("detection")
    dets, background, det_info = _detect(frames, prep, stab, stages.within)
    det_info["static_test"] = {"static": still.static, "changed": round(still.changed, 4)}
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
    return _Preprocessed(prep, stab, dets, background, det_info, detected, (s0, s1), est_dir, speed)


def _prior(
    sframes: list[NDArray[np.uint8]],
    torso: NDArray[np.float64],
    heights: NDArray[np.float64],
    direction: int,
    masks: list[NDArray[Any] | None],
    model: str,
    wm: WalkingModel | None,
    progress: Callable[[int, int], None],
    features: dict[int, DataFeatures] | None = None,
) -> tuple[str, WalkingModel, dict[str, Any]]:
    """The walking prior: the one asked for, or the best-scoring one (``model="auto"``;
    ``features`` receives the frames' features that the choice computed)."""
    choice: dict[str, Any] = {"requested": model}
    if wm is None:
        model, scores = _choose_model(
            sframes, torso, heights, direction, masks, progress=progress, features=features
        )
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
    return model, wm, choice


@dataclass
class _Pass:
    """Pursuit, recognition and tracking of one pass (span coordinates of the clip)."""

    s0: int
    s1: int
    direction: int
    model: str
    wm: WalkingModel
    choice: dict[str, Any]
    pursuit: Pursuit
    walk: WalkRecognition
    track: TrackingResult
    height_factor: NDArray[np.float64]
    heights: NDArray[np.float64]
    torso: NDArray[np.float64]
    line_period: float
    period: float
    period_estimate: PeriodEstimate


def _run_pass(
    frames: list[NDArray[np.uint8]],
    pre: _Preprocessed,
    s0: int,
    s1: int,
    walk_dir: int,
    model: str,
    wm: WalkingModel | None,
    stages: _Stages,
    tracker: str = "hwta",
) -> _Pass:
    """Pursuit, choice of the prior, recognition and tracking over frames ``s0..s1``."""
    rows, cols = frames[0].shape[:2]
    stages.begin("pursuit")
    span = slice(s0, s1 + 1)
    sdets = pre.dets[span]
    hs = pre.stab.homographies
    pursuit = track_head_torso(pre.prep[span], detections=sdets, homographies=hs[span])
    torso, heights = _placement(sdets, pursuit, (rows, cols))

    stages.begin("model choice")
    sframes = frames[span]
    masks = [None if d is None else d.mask for d in sdets]
    feats: dict[int, DataFeatures] = {}
    model, wm, choice = _prior(
        sframes, torso, heights, walk_dir, masks, model, wm, stages.within, feats
    )
    stages.begin("recognition")
    if feats and (
        model_bank(wm, walk_dir).geometry
        != model_bank(wm, walk_dir, n_poses=AUTO_BANK_POSES).geometry
    ):
        feats = {}  # the choice's canonical frame is not recognition's: not its features
    try:
        walk = recognize_walk(
            sframes, torso, heights, walk_dir, wm, masks=masks, progress=stages.within,
            features=feats,
        )  # fmt: skip
    except ValueError as exc:  # no edges near the placement, no line fits
        raise CaptureError(f"posture recognition failed on frames {s0}..{s1}: {exc}") from exc
    stages.begin("tracking")
    height_factor = scale_correction(walk)
    heights = heights * height_factor
    track = track_walk(
        sframes, walk, torso, heights, walk_dir, wm, progress=stages.within, masks=masks
    )
    line_period = float(walk.fit.period_frames)
    estimate = period_estimate(track.anchor_times, track.complement_times, line_period)
    torso_span = torso + placement_correction(walk) + track.offset
    if tracker == "svmap":  # the limbs by SV-MAP instead (issue 18, walker.body_tracking)
        from walker.body_tracking.capture_hook import with_svmap_angles

        track = with_svmap_angles(track, sframes, walk, torso_span, heights, walk_dir)
    return _Pass(
        s0, s1, walk_dir, model, wm, choice, pursuit, walk, track, height_factor, heights,
        torso_span, line_period, estimate.period_frames, estimate,
    )  # fmt: skip


def _pass_summary(p: _Pass, main: bool, n: int) -> dict[str, Any]:
    """One entry of ``WalkCapture.passes`` (clip frames; the events at the reported poses)."""
    shift = contact_pose_shift(p.wm)
    fa, fc, ta, tc = reported_events(
        p.track.anchor_times + p.s0, p.track.complement_times + p.s0, shift, p.period, n
    )
    return {
        "start": p.s0,
        "end": p.s1,
        "direction": p.direction,
        "main": main,
        "model": p.model,
        "period_frames": p.period,
        "line_period_frames": p.line_period,
        "period_estimate": p.period_estimate.as_dict(),
        "pose_shift": shift,
        "anchor_frames": fa,
        "complement_anchor_frames": fc,
        "anchor_times": [float(t) for t in ta],
        "complement_anchor_times": [float(t) for t in tc],
    }


def _analyze(
    frames: list[NDArray[np.uint8]],
    rate: float,
    model: str,
    wm: WalkingModel | None,
    direction: int | None,
    stages: _Stages,
    tracker: str = "hwta",
    input_gain: float = 1.0,
) -> WalkCapture:
    """:func:`analyze_walk` on checked frames (``wm``: the prior loaded, None for
    ``"auto"``), reporting to ``stages``; ``input_gain`` is what
    :func:`brighten_underexposed` did to them (recorded only).

    Each pass of the walker (:func:`walker.capture.steps._passes`: she may turn
    round and walk back) gets its own pursuit, prior, recognition and
    tracking in its own walking direction; the longest pass is the capture's
    main result (``span``, ``direction``, the period, the events, the
    textures), and the per-frame angles, torso and heights of the others
    fill their frames.
    """
    n = len(frames)
    pre = _preprocess(frames, stages)
    pre.info["input_gain"] = float(input_gain)
    runs_at = _passes(pre.dets, pre.stab.homographies)
    if len(runs_at) == 1:
        s0, s1 = pre.span
        runs_at = [(s0, s1, pre.direction_estimated if direction is None else int(direction))]
    runs = [_run_pass(frames, pre, a, b, d, model, wm, stages, tracker) for a, b, d in runs_at]
    main = max(range(len(runs)), key=lambda k: runs[k].s1 - runs[k].s0)
    mp = runs[main]
    s0, s1, walk_dir = mp.s0, mp.s1, mp.direction
    span = slice(s0, s1 + 1)
    track, walk, wm_main = mp.track, mp.walk, mp.wm
    heights = mp.heights
    torso_span = mp.torso

    stages.begin("textures")
    fit = walk.fit
    line_period = mp.line_period
    m = s1 - s0 + 1
    line_pose = fit.pose_at(np.arange(n) - s0)
    if track.anchor_times.size + track.complement_times.size > 0:
        # the pose through the refined events, continued at the line's slope outside them
        pose = pose_from_events(
            track.anchor_times + s0, track.complement_times + s0, n, line_period
        )
    else:
        pose = line_pose.copy()
    rec_angles = wm_main.angles(line_pose)
    angles = wm_main.angles(pose) + track.departure_at(pose)  # the tracked gait, continued
    angles[span] = track.angles
    torso_all = _extrapolate_torso(torso_span, s0, s1, n, line_period)
    heights_all = np.empty(n)
    heights_all[span] = heights
    heights_all[:s0] = heights[0]
    heights_all[s1 + 1 :] = heights[-1]
    pose_shift = contact_pose_shift(wm_main)
    pose_origin = np.full(n, pose_shift)
    for k, r in enumerate(runs):
        if k == main:
            continue
        sl = slice(r.s0, r.s1 + 1)
        angles[sl] = r.track.angles
        rec_angles[sl] = r.wm.angles(r.walk.fit.pose_at(np.arange(r.s1 - r.s0 + 1)))
        pose[sl] = r.track.pose
        pose_origin[sl] = contact_pose_shift(r.wm)
        torso_all[sl] = r.torso
        heights_all[sl] = r.heights

    # ---- textures from the frames around the refined events
    use = sorted({j for a in track.anchors + track.complement_anchors for j in (a - 1, a, a + 1)})
    use = [j for j in use if 0 <= j < m]
    shapes = [BodyShape(float(h)) for h in heights]
    textures = recover_textures(
        frames[span], (torso_span, track.angles), shapes, walk_dir, use or None
    )
    return WalkCapture(
        fps=rate,
        n_frames=n,
        frame_size=(frames[0].shape[1], frames[0].shape[0]),
        model=mp.model,
        model_choice=mp.choice,
        walking_model=wm_main,
        direction=walk_dir,
        direction_estimated=pre.direction_estimated,
        speed=pre.speed,
        stabilization=pre.stab,
        detections=pre.dets,
        background=pre.background,
        detection_info=pre.info,
        detected=pre.detected,
        span=(s0, s1),
        pursuit=mp.pursuit,
        recognition=walk,
        tracking=track,
        height_factor=mp.height_factor,
        span_heights=heights,
        span_torso=torso_span,
        line_period=line_period,
        period_frames=mp.period,
        line_pose=line_pose,
        pose=pose,
        recognition_angles=rec_angles,
        angles=angles,
        torso=torso_all,
        body_height=heights_all,
        anchor_frames=[a + s0 for a in track.anchors],
        complement_anchor_frames=[a + s0 for a in track.complement_anchors],
        textures=textures,
        passes=[_pass_summary(r, k == main, n) for k, r in enumerate(runs)],
        pose_shift=pose_shift,
        pose_origin=pose_origin,
    )


def analyze_walk(
    frames: Sequence[NDArray[np.uint8]] | NDArray[np.uint8],
    fps: float = 30.0,
    *,
    model: str = AUTO_MODEL,
    direction: int | None = None,
    progress: bool | ProgressCallback = False,
    tracker: str = "hwta",
) -> WalkCapture:
    """Capture a walker from frames already in memory, writing nothing.

    The computation of :func:`walker.capture.capture` (which also reads the
    video and writes the files): stabilisation, detection, pursuit, choice
    of the walking prior, recognition, tracking and textures.

    Parameters
    ----------
    frames : sequence of (M, N, 3) or (M, N) ndarray of uint8
        BGR or grey frames, all of the first frame's size, at least
        :data:`walker.capture.MIN_FRAME_SIDE` pixels each way.
    fps : float
        Frame rate (only reported: the analysis works in frames).
    model : str
        Walking prior, or ``"auto"``: as :func:`walker.capture.capture`.
    direction : {+1, -1}, optional
        Walking direction; default estimated.
    progress : bool or callable
        As :func:`walker.capture.capture` (without the ``read`` stage and
        the output stages).
    tracker : {"hwta", "svmap"}
        As :func:`walker.capture.capture`.

    Returns
    -------
    WalkCapture

    Raises
    ------
    CaptureError
        Frames too small or of different sizes, no walker detected, a walk
        too short, or recognition failing.
    """
    seq = [_to_bgr(f) for f in frames]
    if not seq:
        raise CaptureError("no frames")
    size = (int(seq[0].shape[1]), int(seq[0].shape[0]))
    _check_work_size(size, size)
    if any(f.shape != seq[0].shape for f in seq):
        raise CaptureError(f"the frames differ in size (the first is {size[0]}x{size[1]})")
    if direction is not None and direction not in (1, -1):
        raise ValueError("direction must be +1 or -1")
    if not float(fps) > 0:
        raise ValueError("fps must be positive")
    wm = None if model == AUTO_MODEL else WalkingModel.load(model)
    seq, gain = brighten_underexposed(seq)
    stages = _Stages(len(seq), progress)
    try:
        return _analyze(seq, float(fps), model, wm, direction, stages, tracker, gain)
    finally:
        stages.close()


def walker_passes(
    frames: Sequence[NDArray[np.uint8]] | NDArray[np.uint8],
) -> list[tuple[int, int, int]]:
    """The walker's passes in a clip, ``(first, last, direction)`` frames, from
    stabilisation and detection alone (no recognition or tracking): the spans
    :func:`analyze_walk` captures one by one (she may turn, or leave the view
    and come back). Raises :class:`CaptureError` as :func:`analyze_walk` does
    when no walker is found."""
    seq = [_to_bgr(f) for f in frames]
    if not seq:
        raise CaptureError("no frames")
    seq, _ = brighten_underexposed(seq)
    stages = _Stages(len(seq), False)
    try:
        pre = _preprocess(seq, stages)
    finally:
        stages.close()
    runs = _passes(pre.dets, pre.stab.homographies)
    if len(runs) == 1:
        return [(pre.span[0], pre.span[1], pre.direction_estimated)]
    return runs

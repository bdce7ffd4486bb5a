"""``capture()``: read the video, run the pipeline, write the files; and the
``walker capture`` command (:mod:`walker.capture`)."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from walker.capture.outputs import (
    build_meta,
    check_outputs_spare,
    original_pixels,
    write_files,
    write_meta,
)
from walker.capture.pipeline import WalkCapture, _analyze
from walker.capture.progress import ProgressCallback, _Stages
from walker.capture.steps import AUTO_MODEL, brighten_underexposed
from walker.capture.video import (
    DEFAULT_MAX_HEIGHT,
    MIN_FRAME_SIDE,
    CaptureError,
    _check_work_size,
    _iter_video,
    _resize,
    _work_size,
)
from walker.gait import WalkingModel
from walker.hwta import TrackingResult
from walker.pursuit import Pursuit
from walker.recognize import WalkRecognition
from walker.stabilize import Stabilization

__all__ = ["CaptureResult", "capture", "add_cli_arguments", "run_cli"]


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
    cpu_seconds : dict
        CPU time of the process per stage (all its threads,
        ``time.process_time``), and ``"total"`` (= ``seconds["cpu"]``).
    files : dict
        Name -> path of every file written.
    recognition, tracking, pursuit, stabilization
        The stage results (working coordinates, span frames only for the
        recognition, tracking and pursuit).
    analysis : WalkCapture
        Everything the pipeline computed (:func:`walker.capture.analyze_walk`),
        working pixels.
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
    analysis: WalkCapture | None = field(default=None, repr=False)
    cpu_seconds: dict[str, float] = field(default_factory=dict, repr=False)

    @property
    def ms_per_frame(self) -> float:
        """Whole capture wall time per frame, milliseconds."""
        return 1000.0 * self.seconds.get("total", float("nan")) / max(self.n_frames, 1)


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
    tracker: str = "hwta",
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
        ``stabilisation``, ``detection``, ``model choice``, ``recognition``,
        ``overlay``, ``resynthesis``; ``tracking`` once per filter pass, as
        the fraction of its steps done, after the anchor search). ``frames_total`` is the number of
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
    tracker : {"hwta", "svmap"}
        Articulated tracking stage: the Cheng-Moura limb tracker, or SV-MAP
        (:mod:`walker.body_tracking.capture_hook`: the angles of each pass by
        the full-body tracker, hwta's events and period kept).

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

    # ---- input (nothing is written before it is read and checked)
    source: str | None
    if isinstance(video, (str, Path)):
        source = str(video)
        check_outputs_spare([video], out)
        it, file_fps, count = _iter_video(Path(video), max_frames)
    else:
        source = None
        check_outputs_spare([], out)
        seq = list(video)[:max_frames]
        it, file_fps, count = iter(seq), 0.0, len(seq)
    stages = _Stages(count, progress)
    stages.begin("read")
    try:
        frames, size = _read_frames(it, max_height, stages, source)
        n = len(frames)
        stages.set_frames(n)
        rate = float(fps) if fps else (file_fps if file_fps and np.isfinite(file_fps) else 30.0)
        if not rate > 0:
            raise ValueError("fps must be positive")
        out.mkdir(parents=True, exist_ok=True)
        frames, gain = brighten_underexposed(frames)  # a dark video, as auto-gain would
        cap = _analyze(frames, rate, model, wm, direction, stages, tracker, gain)
        files = write_files(cap, frames, out, stages, overlay=overlay, resynth=resynth)
        seconds = dict(stages.seconds)
        seconds["total"] = time.perf_counter() - t_start
        seconds["cpu"] = time.process_time() - t_cpu
        cpu = dict(stages.cpu_seconds)
        cpu["total"] = seconds["cpu"]
        meta = build_meta(cap, size, source, files, out, seconds, cpu)
        if source is not None and count > 0:  # (fewer read: a truncated file, run_cli warns)
            meta["frames_declared"] = int(count)
        write_meta(meta, out, files)
        seconds["total"] = time.perf_counter() - t_start
        seconds["cpu"] = time.process_time() - t_cpu
        cpu["total"] = seconds["cpu"]
        return _result(cap, meta, out, size, seconds, files, cpu)
    finally:
        stages.close()


def _read_frames(
    it: Iterator[NDArray[np.uint8]],
    max_height: int | None,
    stages: _Stages,
    source: str | None,
) -> tuple[list[NDArray[np.uint8]], tuple[int, int]]:
    """The frames at the working size, and the original size; the iterator is closed."""
    frames: list[NDArray[np.uint8]] = []
    size = work = (0, 0)
    try:
        for frame in it:
            if not frames:
                size = (int(frame.shape[1]), int(frame.shape[0]))
                work = _work_size(*size, max_height)
                _check_work_size(size, work)
            frames.append(_resize(frame, work))
            stages.tick()
    finally:
        close = getattr(it, "close", None)
        if close is not None:
            close()
    if not frames:
        raise CaptureError(
            f"no frame could be decoded from {source} (corrupt or empty video)"
            if source
            else "no frames"
        )
    return frames, size


def _result(
    cap: WalkCapture,
    meta: dict[str, Any],
    out: Path,
    size: tuple[int, int],
    seconds: dict[str, float],
    files: dict[str, Path],
    cpu: dict[str, float],
) -> CaptureResult:
    torso_o, heights_o, _, _ = original_pixels(cap, size)
    return CaptureResult(
        out_dir=out,
        meta=meta,
        fps=cap.fps,
        n_frames=cap.n_frames,
        period_frames=cap.period_frames,
        phase=float(meta["phase"]),
        direction=cap.direction,
        pose=cap.reported_pose,
        torso=torso_o,
        body_height=heights_o,
        angles=cap.angles,
        recognition_angles=cap.recognition_angles,
        anchor_frames=list(meta["anchor_frames"]),
        complement_anchor_frames=list(meta["complement_anchor_frames"]),
        detected=cap.detected,
        span=cap.span,
        seconds=seconds,
        files=files,
        recognition=cap.recognition,
        tracking=cap.tracking,
        pursuit=cap.pursuit,
        stabilization=cap.stabilization,
        analysis=cap,
        cpu_seconds=cpu,
    )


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
    parser.add_argument(
        "--tracker",
        choices=("hwta", "svmap"),
        default="hwta",
        help="articulated tracking: hwta (Cheng-Moura, default) or svmap (walker.body_tracking)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no summary")


def run_cli(args: argparse.Namespace) -> int:
    """Run ``walker capture``; returns the exit status."""
    if args.fps is not None and not args.fps > 0:
        print("walker capture: --fps must be positive", file=sys.stderr)
        return 2
    if args.max_frames is not None and args.max_frames < 1:
        print("walker capture: --max-frames must be >= 1", file=sys.stderr)
        return 2
    if args.max_height is not None and args.max_height < MIN_FRAME_SIDE:
        print(f"walker capture: --max-height must be >= {MIN_FRAME_SIDE}", file=sys.stderr)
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
            tracker=args.tracker,
        )
    except (CaptureError, KeyError, OSError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"walker capture: error: {msg}", file=sys.stderr)
        return 1
    declared = res.meta.get("frames_declared")
    if declared and res.n_frames < declared - 1:  # (a container's count may be one off)
        print(
            f"walker capture: warning: {args.video}: read {res.n_frames} of the {declared} "
            "frames the file declares; it is probably truncated (the capture covers those "
            "frames)",
            file=sys.stderr,
        )
    if not args.quiet:
        print(
            f"{res.n_frames} frames, walker in {res.span[0]}..{res.span[1]}, "
            f"period {res.period_frames:.2f} frames ({res.period_frames / res.fps:.2f} s), "
            f"phase {res.phase:.3f}, direction {res.direction:+d}, "
            f"{res.n_frames / res.seconds['total']:.1f} frames/s -> {res.out_dir / 'meta.json'}"
        )
    return 0

"""The files of the walker capture: ``meta.json`` (original video pixels), the
textures and background, the angle plot, ``overlay.mp4`` and ``resynth.mp4``
(:mod:`walker.capture`). Every function here takes a
:class:`~walker.capture.pipeline.WalkCapture`; none computes the capture.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from walker.body import ANGLE_NAMES, BodyShape, Pose
from walker.capture.pipeline import WalkCapture
from walker.capture.progress import _Stages
from walker.capture.video import CaptureError, _work_to_original
from walker.exports import EXPORT_FILES, add_capture_outputs
from walker.figures import OverlayVideoWriter, draw_model_contour, montage, plot_angles
from walker.resynth import Metarep, synthesize
from walker.stabilize import transform_points

__all__ = [
    "SCHEMA",
    "OUTPUT_FILES",
    "check_outputs_spare",
    "write_files",
    "build_meta",
    "write_meta",
]

#: ``schema`` field of ``meta.json``.
SCHEMA = "walker capture meta v1"
#: Files and folders the capture may write in its output directory.
OUTPUT_FILES = (
    "meta.json",
    "textures",
    "background.png",
    "angles.png",
    "overlay.mp4",
    "overlay_frames.png",
    "resynth.mp4",
    *EXPORT_FILES,
)
#: Overlay contour colours (BGR): detected frames, frames bridged without a detection.
DETECTED_COLOUR = (0, 255, 0)
BRIDGED_COLOUR = (0, 220, 255)


def check_outputs_spare(inputs: Sequence[str | Path], out_dir: str | Path) -> None:
    """:class:`CaptureError` if the output directory is unusable or an output would
    overwrite an input.

    Called before anything is written: ``out_dir`` must be a directory or
    not exist, and no input may be (or be inside) one of the
    :data:`OUTPUT_FILES` of ``out_dir`` (compared after resolving links, and
    as the same file for hard links).
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise CaptureError(f"the output directory {out} exists and is not a directory")
    targets = [(out / name).resolve() for name in OUTPUT_FILES]
    for item in inputs:
        src = Path(item).resolve()
        for target in targets:
            same = src == target or target in src.parents
            if not same and target.exists() and src.exists():
                same = os.path.samefile(src, target)
            if same:
                raise CaptureError(
                    f"the input {item} would be overwritten by the output {target}; "
                    "choose another --out directory"
                )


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


def _as_dict(a: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
    return {name: a[:, j] for j, name in enumerate(ANGLE_NAMES)}


def _write_overlay(
    out: Path, frames: Sequence[NDArray[np.uint8]], cap: WalkCapture, stages: _Stages
) -> tuple[Path, Path]:
    """``overlay.mp4`` (contour writer where detected, yellow where bridged) and a montage."""
    torso, heights, angles, direction = cap.torso, cap.body_height, cap.angles, cap.direction
    rate, (s0, s1), detected = cap.fps, cap.span, cap.detected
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
                img = background.image_in_frame(hs[k], (meta.size[1], meta.size[0]))
            writer.write(np.ascontiguousarray(img))
            stages.tick()
    finally:
        writer.release()
    return path


def write_files(
    cap: WalkCapture,
    frames: Sequence[NDArray[np.uint8]],
    out: Path,
    stages: _Stages,
    *,
    overlay: bool = True,
    resynth: bool = True,
) -> dict[str, Path]:
    """Write the textures, ``background.png``, ``angles.png`` and, if asked, the
    overlay and the resynthesised video; returns name -> path of each."""
    s0, s1 = cap.span
    span = cap.span_slice
    rows, cols = frames[0].shape[:2]
    stages.begin("figures")
    files: dict[str, Path] = {}
    files["textures"] = cap.textures.save(out / "textures").parent
    files["background"] = out / "background.png"
    if not cv2.imwrite(str(files["background"]), cap.background.image):
        raise OSError(f"cannot write {files['background']}")
    plot = plot_angles(
        {k: v[span] for k, v in _as_dict(cap.angles).items()},
        {k: v[span] for k, v in _as_dict(cap.recognition_angles).items()},
        out / "angles.png",
        frames=np.arange(s0, s1 + 1),
        title="Joint angles: recognised (dashed) and tracked (solid)",
    )
    files["angles_plot"] = Path(plot.path) if plot.path else out / "angles.png"
    stages.begin("overlay")
    if overlay:
        files["overlay"], files["overlay_frames"] = _write_overlay(out, frames, cap, stages)
    stages.begin("resynthesis")
    if resynth:
        hs = cap.stabilization.homographies
        meta_rep = Metarep(
            fps=cap.fps,
            size=(cols, rows),
            shape=BodyShape(float(np.median(cap.span_heights))),
            direction=cap.direction,
            torso=cap.span_torso,
            angles=cap.tracking.angles,
            textures=cap.textures,
            background=cap.background,
            homographies=hs[span],
            heights=cap.span_heights,
            period_frames=cap.period_frames,
            phase=float(cap.pose[s0]),
        )
        files["resynth"] = _write_resynth(
            out, meta_rep, cap.background, hs, s0, s1, cap.n_frames, cap.fps, stages
        )
    stages.end()
    return files


def original_pixels(
    cap: WalkCapture, size: tuple[int, int]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], list[Any]]:
    """Torso centres, standing heights, homographies and walker boxes in the pixels
    of the original video of ``size`` ``(width, height)`` (the frames analysed
    were ``cap.frame_size``)."""
    work = cap.frame_size
    a_o = _work_to_original(size, work)
    a_inv = np.linalg.inv(a_o)
    sx, sy = size[0] / work[0], size[1] / work[1]
    torso_o = transform_points(a_o, cap.torso)
    heights_o = cap.body_height * sy
    hs_o = np.array([a_o @ h @ a_inv for h in cap.stabilization.homographies])
    hs_o /= hs_o[:, 2:3, 2:3]
    boxes_o: list[list[float] | None] = []
    for d in cap.detections:
        if d is None:
            boxes_o.append(None)
        else:
            x, y, w, h = d.bbox
            boxes_o.append([round(x * sx, 2), round(y * sy, 2), round(w * sx, 2), round(h * sy, 2)])
    return torso_o, heights_o, hs_o, boxes_o


def _shift_frames(frames: Sequence[int], by: float, n: int) -> list[int]:
    """Frames moved by ``by`` (sub-frame) and rounded, those within the clip, sorted."""
    moved = (int(np.rint(a + by)) for a in frames)
    return sorted({a for a in moved if 0 <= a < n})


def build_meta(
    cap: WalkCapture,
    size: tuple[int, int],
    source: str | None,
    files: dict[str, Path],
    out: Path,
    seconds: dict[str, float],
    cpu_seconds: dict[str, float] | None = None,
) -> dict[str, Any]:
    """The content of ``meta.json`` (original video pixels; DESIGN.md, "Walker conventions").

    ``seconds``: wall time per stage (``timings_s``); ``cpu_seconds``: CPU time
    per stage (``timings_cpu_s``)."""
    n = cap.n_frames
    s0, s1 = cap.span
    work = cap.frame_size
    sx, sy = size[0] / work[0], size[1] / work[1]
    torso_o, heights_o, hs_o, boxes_o = original_pixels(cap, size)
    track, walk, rate, period = cap.tracking, cap.recognition, cap.fps, cap.period_frames
    status = ["outside span"] * n
    status[s0 : s1 + 1] = cap.pursuit.status
    residual = np.full(n, np.nan)
    residual[cap.span_slice] = track.residual
    fit = walk.fit
    pose = cap.reported_pose  # 0 at the contact (walker.gait.contact_pose_shift)
    ev_a, ev_c, t_a, t_c = cap.reported_events()
    dt_line = cap.pose_shift * cap.line_period
    return {
        "schema": SCHEMA,
        "source": source,
        "fps": rate,
        "frames": n,
        "width": size[0],
        "height": size[1],
        "work_size": list(work),
        "work_scale": [sx, sy],
        "model": cap.model,
        "model_choice": cap.model_choice,
        "direction": cap.direction,
        "direction_estimated": cap.direction_estimated,
        "period_frames": period,
        "period_s": period / rate,
        "cadence_steps_per_min": 120.0 * rate / period,
        "phase": float(pose[0]),
        "pose": _round_list(pose, 5),
        "pose_shift": cap.pose_shift,
        "anchor_frames": ev_a,
        "complement_anchor_frames": ev_c,
        "anchor_times": _round_list(t_a, 3),
        "complement_anchor_times": _round_list(t_c, 3),
        "cycle_durations_frames": _round_list(np.diff(track.anchor_times), 3),
        "recognition": {
            "period_frames": cap.line_period,
            "phase": float(cap.reported_line_pose[0]),
            "anchor_frames": _shift_frames(walk.anchor_frames, s0 - dt_line, n),
            "complement_anchor_frames": _shift_frames(
                walk.complement_anchor_frames, s0 - dt_line, n
            ),
            "line_support": float(fit.support),
            "half_cycle_source": fit.half_cycle_source,
            "half_cycle_margin": float(fit.half_cycle_margin),
        },
        "torso": _round_list(torso_o, 3),
        "body_height_px": _round_list(heights_o, 3),
        "height_correction": float(np.mean(cap.height_factor)),
        "angle_names": list(ANGLE_NAMES),
        "angles_deg": _angles_dict(cap.angles),
        "recognition_angles_deg": _angles_dict(cap.recognition_angles),
        "walker_span": [s0, s1],
        "walker_detected": [bool(x) for x in cap.detected],
        "filled_frames": [int(k) for k in np.flatnonzero(~cap.detected)],
        "walker_boxes": boxes_o,
        "pursuit_status": status,
        "tracking_residual": _round_list(residual, 3),
        "homographies": _round_list(hs_o, 9),
        "stabilisation_ok": [bool(i.ok) for i in cap.stabilization.infos],
        "camera_moves": bool(cap.detection_info["camera_moves"]),
        "walker_travel_heights": float(cap.detection_info["travel_heights"]),
        "walking_test": cap.detection_info["walking_test"],
        "input_gain": float(cap.detection_info.get("input_gain", 1.0)),
        "camera_static_test": cap.detection_info.get("static_test"),
        "passes": cap.passes,
        "walker_speed_px_per_frame": float(cap.speed * sx),
        "timings_s": {k: round(v, 4) for k, v in seconds.items()},
        "timings_cpu_s": {k: round(v, 4) for k, v in (cpu_seconds or {}).items()},
        "files": {k: str(p.relative_to(out)) for k, p in files.items()},
        "conventions": (
            "points (x, y) in pixels of the original video, x right, y down, origin at the "
            "centre of the top-left pixel; torso = torso centre [u, v]; angles in degrees in "
            "the image plane (DESIGN.md, Walker conventions); pose in cycles, 0 = near heel "
            "strike (the foot's contact: the prior's pose plus pose_shift); homographies map "
            "frame pixels to frame-0 pixels; frames outside "
            "walker_span and frames listed in filled_frames have no detection: their values "
            "are interpolated (inside the span) or continued from the span (outside it)"
        ),
    }


def write_meta(meta: dict[str, Any], out: Path, files: dict[str, Path]) -> None:
    """Write ``meta.json`` (listing itself among the files) and add it to ``files``.

    Written last, to a temporary file renamed into place: a ``meta.json``
    present is complete and says the capture finished.
    """
    add_capture_outputs(out, meta, files)  # gait figures and exports (walker.exports)
    files["meta"] = out / "meta.json"
    meta["files"]["meta"] = "meta.json"
    text = json.dumps(meta, allow_nan=False, separators=(",", ":"))
    tmp = out / f".meta.json.{os.getpid()}.tmp"
    try:
        tmp.write_text(text + "\n", encoding="utf-8")
        os.replace(tmp, files["meta"])
    finally:
        tmp.unlink(missing_ok=True)

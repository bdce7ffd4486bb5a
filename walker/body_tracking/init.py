"""Where the body is in the first frame: from the walker pipeline or an INIT.json.

* :func:`auto_init` runs the walker capture's analysis
  (:func:`walker.capture.analyze_walk`: stabilisation, detection, pursuit,
  posture recognition) on the first frames and takes, at the frame of the
  span's first ``search`` where the model silhouette at the recognised pose
  best overlaps the detected walker's mask (whole body inside the frame by
  ``margin`` body heights), the recognition stage's best-matching pose
  (the walking prior at the recognised pose), its torso centre, standing
  height and walking direction; the joint points are the walker model's
  forward kinematics there. No pose is written by hand.
* :func:`load_init` reads an INIT.json: ``{"joints": {name: [x, y], ...},
  "direction": 1, "frame": 0, "body_height": 180}`` (``direction``,
  ``frame`` and ``body_height`` optional), joint names as
  :func:`walker.body_tracking.model.part_specs` (``hip``, ``neck``,
  ``head``, ``shoulder``, ``elbow_near``, ``hand_near``, ``knee_near``,
  ``ankle_near``, ... and ``_far``). A flat ``{name: [x, y]}`` object works
  too.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from walker.body import BodyShape, Pose, forward_kinematics
from walker.body_tracking.model import truth_joints
from walker.render import render_silhouette

__all__ = ["BodyInit", "auto_init", "load_init", "joints_from_pose"]


@dataclass(frozen=True)
class BodyInit:
    """A start: frame index, joint points, direction, standing height (px)
    and where it came from."""

    frame: int
    joints: dict[str, NDArray[np.float64]]
    direction: int
    body_height: float | None
    source: str
    info: dict[str, Any]


def joints_from_pose(
    torso: NDArray[np.float64], angles: NDArray[np.float64], body_height: float, direction: int
) -> dict[str, NDArray[np.float64]]:
    """Joint points of the walker model at a pose (torso centre (2,), angles (12,))."""
    pts = forward_kinematics(
        BodyShape(float(body_height)), Pose(float(torso[0]), float(torso[1]), angles), direction
    )
    return truth_joints(pts)


def auto_init(
    frames: list[NDArray[np.uint8]],
    fps: float = 30.0,
    max_frames: int = 150,
    margin: float = 0.15,
    search: int = 60,
) -> BodyInit:
    """Start from the walker pipeline's detection and posture recognition.

    Parameters
    ----------
    frames : list of (H, W, 3) uint8
        The clip (only the first ``max_frames`` are analysed).
    fps : float
    max_frames : int
    margin : float
        Only frames whose model body is inside the frame by this many body
        heights left and right.
    search : int
        Frames of the walker span searched for the start: the one where the
        model silhouette best overlaps the detection mask (IoU).

    Raises
    ------
    walker.capture.CaptureError
        When the pipeline finds no walker (too short, no motion, ...).
    """
    from walker.capture import analyze_walk  # the capture is heavy; import on use

    head = frames[: max(int(max_frames), 2)]
    cap = analyze_walk(head, fps)
    h, w = frames[0].shape[:2]
    k = int(cap.span[0])
    joints: dict[str, NDArray[np.float64]] = {}
    # the detected frame (among the span's first ``search`` frames) where the
    # model body, inside the frame by a margin, best overlaps the detected
    # walker's mask (a walker entering at the border or behind a tree is
    # partly hidden)
    best = (-1.0, int(cap.span[0]))
    for k in range(int(cap.span[0]), min(int(cap.span[1]) + 1, int(cap.span[0]) + search)):
        det = cap.detections[k]
        if det is None or not cap.detected[k]:
            continue
        hk = float(cap.body_height[k])
        jk = joints_from_pose(cap.torso[k], cap.recognition_angles[k], hk, int(cap.direction))
        pts = np.array(list(jk.values()))
        m = margin * hk
        if pts[:, 0].min() < m or pts[:, 0].max() > w - 1 - m:
            continue
        sil = (
            render_silhouette(
                BodyShape(hk),
                Pose(float(cap.torso[k][0]), float(cap.torso[k][1]), cap.recognition_angles[k]),
                int(cap.direction),
                (w, h),
            )
            > 0
        )
        mask = np.asarray(det.mask, bool)
        iou = float(np.sum(sil & mask)) / max(float(np.sum(sil | mask)), 1.0)
        if iou > best[0]:
            best = (iou, k)
    k = best[1]
    joints = joints_from_pose(
        cap.torso[k], cap.recognition_angles[k], float(cap.body_height[k]), int(cap.direction)
    )
    return BodyInit(
        k,
        joints,
        int(cap.direction),
        float(cap.body_height[k]),
        "auto",
        {
            "span": [int(cap.span[0]), int(cap.span[1])],
            "pose": float(cap.line_pose[k]),
            "model": cap.model,
            "period_frames": float(cap.line_period),
            "overlap": round(best[0], 3),
        },
    )


def load_init(path: str | Path) -> BodyInit:
    """Read an INIT.json (see the module docstring)."""
    data = json.loads(Path(path).read_text())
    if not isinstance(data, dict):
        raise ValueError(f"{path}: INIT.json must be a JSON object")
    raw = data.get("joints", data)
    joints: dict[str, NDArray[np.float64]] = {}
    for k, v in raw.items():
        if k in ("direction", "frame", "body_height"):
            continue
        try:
            p = np.array([float(v[0]), float(v[1])])
        except (TypeError, ValueError, IndexError, KeyError):
            raise ValueError(f"{path}: joint {k!r} must be [x, y]") from None
        joints[k] = p
    direction = int(data.get("direction", 1))
    if direction not in (1, -1):
        raise ValueError(f"{path}: direction must be 1 or -1")
    bh = data.get("body_height")
    return BodyInit(
        int(data.get("frame", 0)),
        joints,
        direction,
        None if bh is None else float(bh),
        str(path),
        {},
    )

"""The posture-recognition stage as a whole: per-frame recognition, then the pose
line (:mod:`walker.recognize`)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from walker.gait import WalkingModel
from walker.recognize.features import DataFeatures
from walker.recognize.geometry import MatchSettings
from walker.recognize.linefit import LineFit, fit_pose_line, recognition_angles, resolve_half_cycle
from walker.recognize.matching import RecognitionResult, recognize_poses
from walker.recognize.templates import model_bank

__all__ = [
    "WalkRecognition",
    "recognize_walk",
]

# --------------------------------------------------------------------------- whole stage


@dataclass(frozen=True)
class WalkRecognition:
    """Posture recognition of a whole sequence.

    Attributes
    ----------
    result : RecognitionResult
        Per-frame matching.
    fit : LineFit
        Eq. 9 line, half cycle resolved.
    pose : (N,) ndarray
        Line pose per frame.
    angles_deg : dict name -> (N,) ndarray
        Walking prior at the line pose.
    anchor_frames, complement_anchor_frames : list of int
        Frames where the line pose passes 0 and 0.5.
    """

    result: RecognitionResult
    fit: LineFit
    pose: NDArray[np.float64]
    angles_deg: dict[str, NDArray[np.float64]]
    anchor_frames: list[int]
    complement_anchor_frames: list[int]

    def to_meta(self) -> dict[str, Any]:
        """The recognition fields of ``meta.json`` (JSON-ready)."""
        return {
            "period_frames": float(self.fit.period_frames),
            "phase": float(self.fit.phase),
            "pose": [float(x) for x in self.pose],
            "anchor_frames": list(self.anchor_frames),
            "complement_anchor_frames": list(self.complement_anchor_frames),
            "recognition_angles_deg": {
                k: [float(x) for x in v] for k, v in self.angles_deg.items()
            },
        }


def recognize_walk(
    frames: Sequence[NDArray[np.uint8]] | NDArray[np.uint8],
    torso: ArrayLike,
    body_height: ArrayLike,
    direction: int,
    model: WalkingModel | str = "cgm23",
    *,
    masks: Sequence[NDArray[Any] | None] | None = None,
    settings: MatchSettings | None = None,
    bank_options: Mapping[str, Any] | None = None,
    period_range: tuple[float, float] = (8.0, 120.0),
    inlier_tol: float = 0.06,
    progress: Callable[[int, int], None] | None = None,
    features: Mapping[int, DataFeatures] | None = None,
) -> WalkRecognition:
    """Posture recognition stage: per-frame poses, line fit, angles, anchors.

    Runs :func:`recognize_poses`, fits the line modulo half a cycle
    (:func:`fit_pose_line` with ``half_cycle=True``, weights = peak
    prominence), resolves the half cycle with the depth cue
    (:func:`resolve_half_cycle`) and evaluates the walking prior on the line
    (:func:`recognition_angles`).

    Parameters
    ----------
    frames, torso, body_height, direction, masks, settings, progress, features
        As :func:`recognize_poses`.
    model : WalkingModel or str
    bank_options : mapping, optional
        Keyword arguments of :func:`model_bank` (``n_poses``, ``scales``,
        ``canonical_height``, ...).
    period_range, inlier_tol
        As :func:`fit_pose_line`.

    Returns
    -------
    WalkRecognition

    Raises
    ------
    ValueError
        If fewer than 3 frames have a similarity peak (no edges near the
        walker), so that no line can be fitted.
    """
    wm = WalkingModel.load(model) if isinstance(model, str) else model
    bank = model_bank(wm, direction, **dict(bank_options or {}))
    res = recognize_poses(
        frames,
        torso,
        body_height,
        direction,
        bank=bank,
        masks=masks,
        settings=settings,
        progress=progress,
        features=features,
    )
    n = res.best_pose.size
    frame_numbers = np.arange(n)
    fit = fit_pose_line(
        frame_numbers,
        res.best_pose,
        res.confidence,
        half_cycle=True,
        period_range=period_range,
        inlier_tol=inlier_tol,
    )
    fit = resolve_half_cycle(fit, res, frame_numbers, min_cue=(settings or MatchSettings()).min_cue)
    return WalkRecognition(
        result=res,
        fit=fit,
        pose=fit.pose_at(frame_numbers),
        angles_deg=recognition_angles(wm, fit, n),
        anchor_frames=fit.anchor_frames(n),
        complement_anchor_frames=fit.complement_anchor_frames(n),
    )

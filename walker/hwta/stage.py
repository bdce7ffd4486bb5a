"""The tracking stage as a whole: refined anchors, then limb tracking from them,
with the placement corrected by the recognition's alignment (:mod:`walker.hwta`)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from walker._series import shifted_running_mean
from walker.body import (
    WINTER,
    Proportions,
)
from walker.gait import FourierCurve, WalkingModel, fit_fourier
from walker.hwta.anchors import AnchorSettings, locate_anchors
from walker.hwta.kinematics import joint_limits
from walker.hwta.limbs import TrackingResult, TrackSettings, track_limbs
from walker.hwta.refine import RefineSettings, refine_angles
from walker.recognize import (
    WalkRecognition,
)

__all__ = [
    "placement_correction",
    "periodic_departure",
    "track_walk",
]

#: Harmonics of :func:`periodic_departure`.
DEPARTURE_HARMONICS = 3


def placement_correction(walk: WalkRecognition, window: float | None = None) -> NDArray[np.float64]:
    """Torso correction from the recognition's model alignment, smoothed.

    Recognition aligns the model walker to each frame's edges by a small
    offset (:attr:`walker.recognize.RecognitionResult.offset`, frame pixels,
    quantised to canonical pixels and varying with the pose); its running
    mean over ``window`` frames (default: one recognised period; the
    window is shifted inwards at the ends of the clip rather than cut)
    (:func:`walker._series.shifted_running_mean`) estimates the slowly
    varying bias of the placement.

    Parameters
    ----------
    walk : WalkRecognition
    window : float, optional
        Frames.

    Returns
    -------
    (N, 2) ndarray
        ``(du, dv)`` to add to the torso centres, frame pixels.
    """
    off = np.asarray(walk.result.offset, dtype=float).reshape(-1, 2)
    return shifted_running_mean(off, walk.fit.period_frames if window is None else window)


def periodic_departure(
    pose: ArrayLike, departure: ArrayLike, harmonics: int = DEPARTURE_HARMONICS
) -> tuple[FourierCurve, ...] | None:
    """Per angle, the departure from the prior as a periodic curve in the pose.

    A least-squares Fourier series (:func:`walker.gait.fit_fourier`) through
    the tracked frames' departures. It is what the tracking learnt about how
    this walker's gait differs from the prior, and continues it to frames
    where the walker is not seen (:meth:`TrackingResult.departure_at`: she
    has left the frame, or not yet entered it). Without it those frames get
    the prior alone.

    Parameters
    ----------
    pose : (N,) array_like
        Pose per frame, cycles.
    departure : (N, 12) array_like
        Tracked angles minus the prior at ``pose``, degrees.
    harmonics : int

    Returns
    -------
    tuple of 12 FourierCurve, or None
        None unless every tenth of the cycle has a finite sample (the series
        would be unconstrained somewhere).
    """
    p = np.asarray(pose, dtype=float).ravel()
    d = np.asarray(departure, dtype=float).reshape(p.size, -1)
    ok = np.isfinite(p) & np.all(np.isfinite(d), axis=1)
    bins = np.floor(np.mod(p[ok], 1.0) * 10).astype(int)
    if np.unique(bins).size < 10 or ok.sum() < 2 * harmonics + 1:
        return None
    return tuple(fit_fourier(np.mod(p[ok], 1.0), d[ok, j], harmonics) for j in range(d.shape[1]))


def track_walk(
    frames: Sequence[NDArray[np.uint8]] | NDArray[np.uint8],
    walk: WalkRecognition,
    torso: ArrayLike,
    body_height: ArrayLike,
    direction: int,
    model: WalkingModel | str = "cgm23",
    *,
    durations_prior: tuple[float, float, float] | None = None,
    correct_placement: bool = True,
    anchor_settings: AnchorSettings | None = None,
    settings: TrackSettings | None = None,
    proportions: Proportions = WINTER,
    progress: Callable[[int, int], None] | None = None,
    masks: Sequence[NDArray[Any] | None] | None = None,
    refine: RefineSettings | None = RefineSettings(),  # noqa: B008 (frozen)
) -> TrackingResult:
    """The tracking stage: refined anchors, limb tracking from them, edge refinement.

    Parameters
    ----------
    frames : sequence of (M, N) or (M, N, 3) ndarray of uint8
        The frames given to :func:`walker.recognize.recognize_walk`.
    walk : WalkRecognition
        What :func:`walker.recognize.recognize_walk` returned.
    torso, body_height, direction
        The placement given to recognition (pursuit stage).
    model : WalkingModel or str
        The walking prior used by recognition.
    durations_prior : (mean, a, sigma), optional
        AR(1) cycle-duration parameters (:func:`locate_anchors`).
    correct_placement : bool
        Track with the torso centres moved by the recognition's model
        alignment, smoothed over a cycle (:func:`placement_correction`): the
        flow constraint measures increments only, so a constant placement
        bias (the pursuit's torso point is not exactly the model's torso
        centre) is not observable by the tracker itself. (The anchor search
        aligns the model by itself and gets the placement as given.)
    anchor_settings : AnchorSettings, optional
    settings : TrackSettings, optional
    proportions : Proportions
    progress : callable, optional
        ``progress(done, total)`` of the limb tracking (:func:`track_limbs`);
        the anchor search before it does not report.
    masks : sequence of (M, N) bool ndarray or None, optional
        Walker pixels per frame (detection), for the edge refinement.
    refine : RefineSettings or None
        After the tracking, move the angles towards the frames' edges by a
        correction periodic in the pose (:func:`walker.hwta.refine.refine_angles`):
        the flow constraint measures increments from the anchors, where the
        tracking restarts from the prior, so a departure from the prior that
        repeats every cycle is not observable by it. None: skip.

    Returns
    -------
    TrackingResult
        The walking prior at the pose through the refined anchors is the
        starting point and regulariser of the tracking; ``prior_angles`` is
        that prior, ``angles`` the result after the refinement, ``departure``
        their difference as a periodic curve in the pose
        (:func:`periodic_departure`).

    Examples
    --------
    >>> from walker.recognize import recognize_walk  # doctest: +SKIP
    >>> walk = recognize_walk(frames, torso, height, +1, "cgm23")  # doctest: +SKIP
    >>> track = track_walk(frames, walk, torso, height, +1, "cgm23")  # doctest: +SKIP
    >>> track.angles_deg["knee_near"], track.anchors  # doctest: +SKIP
    """
    wm = WalkingModel.load(model) if isinstance(model, str) else model
    n = len(frames)
    if walk.pose.shape != (n,) or np.shape(walk.result.offset)[0] != n:
        raise ValueError(f"recognition covers {walk.pose.shape[0]} frames, not {n}")
    tor = np.asarray(torso, dtype=float).reshape(-1, 2)
    if tor.shape[0] != n:
        raise ValueError(f"{tor.shape[0]} torso centres for {n} frames")
    t0 = time.perf_counter()
    anchors = locate_anchors(
        frames,
        torso,
        body_height,
        direction,
        walk.fit,
        wm,
        durations_prior=durations_prior,
        settings=anchor_settings,
        proportions=proportions,
    )
    t1 = time.perf_counter()
    if anchors.anchor_times.size + anchors.complement_times.size == 0:
        pose = walk.pose.copy()
    else:
        pose = anchors.pose(n)
    prior = wm.angles(pose)
    if correct_placement:
        tor = tor + placement_correction(walk)
    res = track_limbs(
        frames,
        tor,
        body_height,
        direction,
        prior,
        anchors,
        wm,
        pose=pose,
        settings=settings,
        proportions=proportions,
        progress=progress,
    )
    res.seconds["anchors"] = t1 - t0
    if refine is not None:
        t2 = time.perf_counter()
        ref = refine_angles(
            frames, tor, body_height, direction, res.angles, res.offset, res.pose,
            masks=masks, settings=refine, proportions=proportions,
        )  # fmt: skip
        lo, hi = joint_limits(wm, (settings or TrackSettings()).joint_margin_deg)
        res = replace(res, angles=np.clip(ref.angles, lo, hi))
        res.seconds["refine"] = time.perf_counter() - t2
    return replace(res, departure=periodic_departure(res.pose, res.angles - wm.angles(res.pose)))

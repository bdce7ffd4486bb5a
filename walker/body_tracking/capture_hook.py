"""SV-MAP as the capture's articulated tracking stage (``walker capture --tracker svmap``).

The capture (:mod:`walker.capture`) recognises the walk (period, phase, the
walking prior's pose per frame) and then tracks the limbs; with
``--tracker svmap`` the limbs' angles over the walker span come from
:class:`~walker.body_tracking.tracker.BodyTracker` (10 parts; the ankles
stay hwta's) started at the span's first frame from the
recognition's pose, torso centre and height, instead of from the
Cheng-Moura manipulator tracker (``hwta``). Anchors, period and phase stay
the recognition's and hwta's; only ``angles`` over the span change.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from walker.body import ANGLE_NAMES
from walker.body_tracking.evaluate import angle_parts
from walker.body_tracking.init import joints_from_pose
from walker.body_tracking.refind import RefindParams
from walker.body_tracking.tracker import BodyTracker, TrackerParams

__all__ = ["TRACKERS", "svmap_span_angles", "with_svmap_angles"]

TRACKERS = ("hwta", "svmap")
#: the largest enlargement of the frames (:func:`svmap_span_angles`)
MAX_UPSCALE = 4.0
#: in the capture, an angle one of whose parts shows less than this fraction
#: of its inside points (the rest behind nearer parts' estimates) is taken
#: from the recognised walking prior's pose of that frame instead of the
#: tracker's (:func:`with_svmap_angles`); None: always the tracker's
HIDDEN_FROM_PRIOR: float | None = 0.5
#: in the capture (a walk), the limb search's ``RefindParams.hang_limit`` (deg)
CAPTURE_HANG_LIMIT: float | None = 60.0


def svmap_span_angles(
    frames: Sequence[NDArray[np.uint8]],
    torso: NDArray[np.float64],
    heights: NDArray[np.float64],
    direction: int,
    start_angles: NDArray[np.float64],
    fallback: NDArray[np.float64] | None = None,
    seed: int = 0,
    params: TrackerParams | None = None,
    upscale_to: float | None = None,
    prior: NDArray[np.float64] | None = None,
    hidden_below: float | None = None,
) -> NDArray[np.float64]:
    """The 12 angles (m, 12) over the span's m frames by SV-MAP.

    The capture's walkers are small (72-95 px on the standard scenes, a
    forearm 2-3 px wide), while the tracker's pixel scales (the smoothing
    before the gradient and of the colours, the edge saturation) are those of
    a body of ``params.reference_height`` (200 px): the frames are enlarged
    (bilinear, at most 4 x) so that the body is ``upscale_to`` pixels tall
    (default the reference height; None or a body already that tall: no
    enlarging). The angles do not depend on the scale.

    Parameters
    ----------
    frames : sequence of (H, W, 3) uint8
        The span's frames.
    torso : (m, 2) ndarray
        Torso centres (only the first is used: the start).
    heights : (m,) ndarray
        Standing heights (the first is used).
    direction : {+1, -1}
    start_angles : (12,) ndarray
        The recognised pose at the first frame (degrees, ANGLE_NAMES order).
    fallback : (m, 12) ndarray, optional
        Angles for what the tracker does not give (None entries).
    seed : int
    params : TrackerParams, optional
        Default: 10 parts, no turning round, the limb search within
        :data:`CAPTURE_HANG_LIMIT` of straight down, the tracker's defaults.
    upscale_to : float, optional
        Body height (px) to enlarge the frames to (default: the reference
        height); 0 for none.
    prior : (m, 12) ndarray, optional
        Angles for the frames where a part is hidden (with ``hidden_below``).
    hidden_below : float, optional
        An angle whose parts (:func:`walker.body_tracking.evaluate.angle_parts`)
        include one with less than this fraction of its inside points visible
        at the estimates (``BodyState.part_visible``) is taken from ``prior``.
    """
    m = len(frames)
    # one pass walks one way: the capture knows the direction, no turning round
    # 10 parts: the feet of the capture's walkers are a few pixels thick
    # (static_cam: ankle_far RMSE 58.6 deg with 12 parts); hwta's ankles stay
    # a walk: the limb search keeps arms and thighs within 60 deg of straight
    # down (static_cam: the far arm was thrown round, shoulder_far 100 deg RMSE);
    # the torso searched whenever it is 6 below its first frame's log phi, as
    # before session 12 (with the running level's rule static_cam's joint RMSE
    # was 6.58 deg against 5.41, the far arm 10.7 against 6.3); the torso's
    # candidates are not scored with their legs searched again (session 14's
    # ``torso_refind_children``, measured on the long scenes only: the capture
    # stays as it was); nor is a far arm coupled to its partner (session 15's
    # ``couple_within``: arms swung overhead together, never in a walk); nor
    # is the far side's light measured (session 16's ``far_shade``, measured
    # on the long scenes only); nor are the occluders drawn at their template
    # width (session 17's ``occluder_width``, measured on the long scenes only)
    prm = params or TrackerParams(
        n_parts=10,
        direction_flip_deg=float("inf"),
        far_shade=None,
        occluder_width=None,
        refind=RefindParams(
            hang_limit=CAPTURE_HANG_LIMIT,
            torso_level_drop=None,
            torso_refind_children=0,
            couple_within=None,
        ),
    )
    tracker = BodyTracker(prm, np.random.default_rng(seed))
    target = prm.reference_height if upscale_to is None else float(upscale_to)
    k = float(np.clip(target / float(heights[0]), 1.0, MAX_UPSCALE)) if target > 0 else 1.0
    joints = joints_from_pose(
        k * np.asarray(torso[0], float),
        np.asarray(start_angles, float),
        k * float(heights[0]),
        direction,
    )
    out = np.full((m, len(ANGLE_NAMES)), np.nan)
    for i, f in enumerate(frames):
        if k > 1.0:
            f = cv2.resize(f, None, fx=k, fy=k, interpolation=cv2.INTER_LINEAR)
        st = (
            tracker.initialize(f, joints, direction, k * float(heights[0]))
            if i == 0
            else tracker.update(f)
        )
        if i == 0:
            hidden = _angle_parts_matrix(tracker.names)
        out[i] = [np.nan if st.angles_deg[n] is None else st.angles_deg[n] for n in ANGLE_NAMES]
        if prior is not None and hidden_below is not None and st.part_visible is not None:
            out[i] = np.where(hidden[st.part_visible < hidden_below].any(axis=0), prior[i], out[i])
    if fallback is not None:
        out = np.where(np.isfinite(out), out, np.asarray(fallback, float))
    return out


def _angle_parts_matrix(names: Sequence[str]) -> NDArray[np.bool_]:
    """(n_parts, 12): entry (p, a) is True when angle a is measured from part p."""
    return np.array([[p in angle_parts(a) for a in ANGLE_NAMES] for p in names])


def with_svmap_angles(track, sframes, walk, torso, heights, direction: int, seed: int = 0):
    """``track`` (a :class:`walker.hwta.TrackingResult` of one pass) with its
    ``angles`` tracked by SV-MAP instead, started from the pass's recognised
    pose at its first frame (``walk``: its :class:`walker.recognize.WalkRecognition`).
    An angle of a part hidden behind the others' estimates at a frame
    (:data:`HIDDEN_FROM_PRIOR`) is the recognised walking prior's of that
    frame, as SV-MAP has nothing but its dynamics there."""
    from dataclasses import replace

    prior = np.stack([np.asarray(walk.angles_deg[n], float) for n in ANGLE_NAMES], axis=1)
    angles = svmap_span_angles(
        sframes,
        torso,
        heights,
        direction,
        prior[0],
        track.angles,
        seed,
        prior=prior if len(prior) == len(sframes) else None,
        hidden_below=HIDDEN_FROM_PRIOR,
    )
    return replace(track, angles=angles)

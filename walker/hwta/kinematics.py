"""Kinematics of the tracked walker: the 14-DOF state, part frames, the manipulator
Jacobian and the joint limits (:mod:`walker.hwta`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from walker.body import (
    ANGLE_NAMES,
    PART_NAMES,
    BodyPoints,
)
from walker.gait import WalkingModel

__all__ = [
    "N_STATE",
    "PIVOT_JOINTS",
    "CHAIN_SIGNS",
    "part_frames",
    "warp_part_points",
    "manipulator_jacobian",
    "joint_limits",
]

#: State per frame: torso centre offset ``(du, dv)`` plus the 12 angles.
N_STATE = 2 + len(ANGLE_NAMES)

#: Joint point (a key of :attr:`walker.body.BodyPoints.joints`) each angle
#: rotates about: the trunk about the torso centre, the head about the neck,
#: each limb segment about its proximal joint.
PIVOT_JOINTS: dict[str, str] = {
    "torso": "centre",
    "head": "neck",
    **{f"hip_{s}": "hip" for s in ("near", "far")},
    **{f"knee_{s}": f"knee_{s}" for s in ("near", "far")},
    **{f"ankle_{s}": f"ankle_{s}" for s in ("near", "far")},
    **{f"shoulder_{s}": "shoulder" for s in ("near", "far")},
    **{f"elbow_{s}": f"elbow_{s}" for s in ("near", "far")},
}


def _chain_signs() -> NDArray[np.float64]:
    """(12 parts, 12 angles): +1/-1 if the angle turns the part (sign of the turn), else 0.

    With ``phi`` a limb segment's hanging angle (from the downward vertical,
    forward positive; :mod:`walker.body`), thigh ``phi = hip - torso``,
    shank ``- knee``, foot ``+ ankle``, upper arm ``shoulder - torso``,
    forearm ``+ elbow``; the torso and head lean forward with their angles,
    which turns them the other way round. A raised ``torso`` turns the whole
    body rigidly about the torso centre.
    """
    sign = np.zeros((len(PART_NAMES), len(ANGLE_NAMES)))
    col = {n: i for i, n in enumerate(ANGLE_NAMES)}
    for i, part in enumerate(PART_NAMES):
        sign[i, col["torso"]] = -1.0
        if part == "head":
            sign[i, col["head"]] = -1.0
        for side in ("near", "far"):
            if not part.endswith("_" + side):
                continue
            base = part[: -len(side) - 1]
            if base in ("thigh", "shank", "foot"):
                sign[i, col[f"hip_{side}"]] = 1.0
            if base in ("shank", "foot"):
                sign[i, col[f"knee_{side}"]] = -1.0
            if base == "foot":
                sign[i, col[f"ankle_{side}"]] = 1.0
            if base in ("upper_arm", "forearm"):
                sign[i, col[f"shoulder_{side}"]] = 1.0
            if base == "forearm":
                sign[i, col[f"elbow_{side}"]] = 1.0
    return sign


#: ``CHAIN_SIGNS[part, angle]``: how the angle turns the part (see
#: :func:`_chain_signs`); rows in PART_NAMES order, columns in ANGLE_NAMES order.
CHAIN_SIGNS: NDArray[np.float64] = _chain_signs()
_DEG = np.pi / 180.0


# --------------------------------------------------------------------------- kinematics


def part_frames(points: BodyPoints) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rigid frame of every part: origin and axis direction.

    Parameters
    ----------
    points : BodyPoints
        Forward kinematics of one pose.

    Returns
    -------
    origins : (12, 2) ndarray
        The part's ``start`` point ``(x, y)`` (PART_NAMES order).
    axis : (12,) ndarray
        Angle of the part axis (start -> end) in the image, radians,
        ``atan2(dy, dx)`` with y down.
    """
    s = np.stack([np.asarray(points.parts[n][0], dtype=float) for n in PART_NAMES])
    e = np.stack([np.asarray(points.parts[n][1], dtype=float) for n in PART_NAMES])
    if s.shape != (len(PART_NAMES), 2):
        raise ValueError("part_frames takes the forward kinematics of a single pose")
    return s, np.arctan2(e[:, 1] - s[:, 1], e[:, 0] - s[:, 0])


def warp_part_points(
    xy: ArrayLike,
    part: ArrayLike,
    frames_from: tuple[NDArray[np.float64], NDArray[np.float64]],
    frames_to: tuple[NDArray[np.float64], NDArray[np.float64]],
) -> NDArray[np.float64]:
    """Move points attached to parts from one pose to another.

    Each point moves rigidly with its part: ``x' = R(a_to - a_from) (x -
    o_from) + o_to`` with ``(o, a)`` the part's frame (:func:`part_frames`).

    Parameters
    ----------
    xy : (M, 2) array_like
        Points ``(x, y)`` in the first pose.
    part : (M,) array_like of int
        Index of each point's part in PART_NAMES.
    frames_from, frames_to : tuple
        :func:`part_frames` of the two poses.

    Returns
    -------
    (M, 2) ndarray
    """
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    k = np.asarray(part, dtype=np.int64).ravel()
    o0, a0 = frames_from
    o1, a1 = frames_to
    da = a1 - a0
    c, s = np.cos(da)[k], np.sin(da)[k]
    d = p - o0[k]
    return np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], axis=1) + o1[k]


def manipulator_jacobian(
    points: BodyPoints, xy: ArrayLike, part: ArrayLike, direction: int
) -> NDArray[np.float64]:
    """Image motion of points on parts per unit change of the 14 DOF.

    A point ``x`` rigidly attached to a part that turns by ``d phi`` about a
    pivot ``c`` moves by ``direction * (x_y - c_y, -(x_x - c_x)) d phi``
    (``phi`` a hanging angle, forward positive, radians); the angles of the
    kinematic chain above the part add up (:data:`CHAIN_SIGNS`), and the
    torso offset moves every point by itself.

    Parameters
    ----------
    points : BodyPoints
        Forward kinematics of the pose (single pose).
    xy : (M, 2) array_like
        Points ``(x, y)`` on the parts, in that pose.
    part : (M,) array_like of int
        Part index (PART_NAMES order) of each point.
    direction : {+1, -1}

    Returns
    -------
    (M, 2, 14) ndarray
        ``d(x, y) / d(u, v, angles)``: pixels per pixel for the torso offset
        ``(u, v)``, pixels per degree for the angles (ANGLE_NAMES order).

    Examples
    --------
    >>> shape = BodyShape(100.0)
    >>> pts = forward_kinematics(shape, Pose.from_angles(50.0, 50.0), 1)
    >>> knee = pts.joints["knee_near"]
    >>> j = manipulator_jacobian(pts, knee[None], [PART_NAMES.index("shank_near")], 1)
    >>> np.round(j[0, :, 2 + ANGLE_NAMES.index("hip_near")], 3).tolist()  # thigh forward
    [0.428, -0.0]
    """
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction}")
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    k = np.asarray(part, dtype=np.int64).ravel()
    if k.shape[0] != p.shape[0]:
        raise ValueError("one part index per point")
    jac = np.zeros((p.shape[0], 2, N_STATE))
    jac[:, 0, 0] = 1.0
    jac[:, 1, 1] = 1.0
    for j, name in enumerate(ANGLE_NAMES):
        pv = np.asarray(points.joints[PIVOT_JOINTS[name]], dtype=float)
        sg = CHAIN_SIGNS[k, j] * (direction * _DEG)
        jac[:, 0, 2 + j] = sg * (p[:, 1] - pv[1])
        jac[:, 1, 2 + j] = -sg * (p[:, 0] - pv[0])
    return jac


def joint_limits(
    model: WalkingModel | str | None = None,
    margin_deg: float = 10.0,
    angles: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Kinematic constraints: a range per angle.

    The range of the walking prior over one cycle (or of ``angles``), widened
    by ``margin_deg`` on each side; knee and elbow flexion are kept
    non-negative (no hyperextension).

    Parameters
    ----------
    model : WalkingModel or str, optional
    margin_deg : float
    angles : (N, 12) array_like, optional
        Used instead of ``model`` (e.g. the recognised angles).

    Returns
    -------
    lo, hi : (12,) ndarrays
        Degrees, ANGLE_NAMES order.
    """
    if angles is not None:
        a = np.asarray(angles, dtype=float).reshape(-1, len(ANGLE_NAMES))
    else:
        wm = WalkingModel.load(model or "cgm23") if not isinstance(model, WalkingModel) else model
        a = wm.angles(np.arange(200) / 200.0)
    lo = a.min(axis=0) - float(margin_deg)
    hi = a.max(axis=0) + float(margin_deg)
    for name in ("knee_near", "knee_far", "elbow_near", "elbow_far"):
        j = ANGLE_NAMES.index(name)
        lo[j] = max(lo[j], 0.0)
        hi[j] = max(hi[j], lo[j] + 1.0)
    return lo, hi

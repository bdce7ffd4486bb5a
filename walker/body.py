"""The articulated model walker of Cheng & Moura (1999): 12 parts, 14 DOF.

Each body part is a truncated cone with an elliptical cross-section and
rounded ends. Seen from the side under orthographic projection, a part
projects to a *tapered capsule*: the convex hull of two discs whose centres
are the part's ``start`` and ``end`` points and whose radii are the part's
sagittal half-depths at those ends. The frontal half-widths are kept for
completeness (a frontal view would need them) but do not enter the side-view
rendering.

The 14 degrees of freedom of fronto-parallel walking are the torso centre
``(u, v)`` in image pixels (x right, y down) and the 12 sagittal angles of
:data:`ANGLE_NAMES`, in degrees, with the sign conventions of DESIGN.md
("Walker conventions"):

============ ===============================================================
angle        meaning (positive)
============ ===============================================================
torso        torso axis (hip -> neck) from the upward vertical, forward lean
head         head axis relative to the torso axis, forward nod
hip_*        thigh relative to the torso axis, thigh forward
knee_*       shank relative to thigh, flexion (shank backward); 0 straight
ankle_*      foot relative to shank, dorsiflexion (toes up); 0 = foot at
             90 degrees to the shank
shoulder_*   upper arm relative to the torso axis, arm forward
elbow_*      forearm relative to upper arm, flexion (forearm forward)
============ ===============================================================

"Forward" is the walking direction, ``direction = +1`` (towards +x, walking
right) or ``-1`` (walking left). In the image plane a segment hanging from a
joint at *absolute* angle ``phi`` (from the downward vertical, forward
positive) points along ``(direction * sin(phi), cos(phi))``; the torso's
downward axis hangs at ``-torso``, so

* thigh:     ``phi = hip - torso``
* shank:     ``phi = hip - torso - knee``
* foot:      ``phi = hip - torso - knee + 90 + ankle`` (toe direction)
* upper arm: ``phi = shoulder - torso``
* forearm:   ``phi = shoulder - torso + elbow``

Both hip joints project to one point (the hip centre) and both shoulder
joints to one point (the shoulder centre). Drawing order (back to front) is
far arm, far leg, torso, head, near leg, near arm (:data:`DRAW_ORDER`).

Proportions follow Winter's anthropometric segment lengths (D. A. Winter,
*Biomechanics and Motor Control of Human Movement*, 4th ed., 2009, Fig. 4.1:
segment lengths as fractions of body height H: upper arm 0.186 H, forearm
0.146 H, thigh 0.245 H, shank 0.246 H, ankle height 0.039 H, foot 0.152 H,
shoulder 0.818 H, hip 0.530 H); the side-view depths are rough adult values.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "ANGLE_NAMES",
    "PART_NAMES",
    "DRAW_ORDER",
    "SIDES",
    "LIMB_CHAINS",
    "PartShape",
    "Proportions",
    "BodyShape",
    "Pose",
    "BodyPoints",
    "forward_kinematics",
    "angles_to_array",
    "angles_to_dict",
]

SIDES: tuple[str, str] = ("near", "far")

#: The 12 sagittal angles, in the order used by every array of angles.
ANGLE_NAMES: tuple[str, ...] = (
    "torso",
    "head",
    "hip_near",
    "hip_far",
    "knee_near",
    "knee_far",
    "ankle_near",
    "ankle_far",
    "shoulder_near",
    "shoulder_far",
    "elbow_near",
    "elbow_far",
)

#: The 12 body parts; a part's label in label images is its index here + 1.
PART_NAMES: tuple[str, ...] = (
    "head",
    "torso",
    "upper_arm_near",
    "forearm_near",
    "thigh_near",
    "shank_near",
    "foot_near",
    "upper_arm_far",
    "forearm_far",
    "thigh_far",
    "shank_far",
    "foot_far",
)

#: Back-to-front drawing order: far limbs behind the torso, near limbs in front.
DRAW_ORDER: tuple[str, ...] = (
    "upper_arm_far",
    "forearm_far",
    "thigh_far",
    "shank_far",
    "foot_far",
    "torso",
    "head",
    "thigh_near",
    "shank_near",
    "foot_near",
    "upper_arm_near",
    "forearm_near",
)

#: Pairs of parts joined at a joint inside one kinematic chain (neck, knee,
#: ankle, elbow). Their mutual outline is a seam, not a visible contour.
LIMB_CHAINS: tuple[tuple[str, str], ...] = (
    ("torso", "head"),
    ("thigh_near", "shank_near"),
    ("shank_near", "foot_near"),
    ("upper_arm_near", "forearm_near"),
    ("thigh_far", "shank_far"),
    ("shank_far", "foot_far"),
    ("upper_arm_far", "forearm_far"),
)

_ANGLE_INDEX = {name: i for i, name in enumerate(ANGLE_NAMES)}


@dataclass(frozen=True)
class PartShape:
    """Geometry of one part, in pixels.

    Parameters
    ----------
    length : float
        Distance between the part's ``start`` and ``end`` points (the axis of
        the capsule; the rounded ends extend beyond them by the radii).
    r_start, r_end : float
        Sagittal half-depth (side-view radius) at ``start`` and ``end``.
    w_start, w_end : float
        Frontal half-width of the elliptical cross-section (not used by the
        side-view renderer).
    """

    length: float
    r_start: float
    r_end: float
    w_start: float
    w_end: float


@dataclass(frozen=True)
class Proportions:
    """Body proportions as fractions of the standing height.

    Lengths follow Winter (2009); the joint layout puts the hip centre at
    0.530, the shoulder centre at 0.815, the top of the head at about 1.0 and
    the soles at 0 when standing straight with all angles 0.
    """

    torso_length: float = 0.270  # hip centre -> top of the torso axis
    shoulder_along_torso: float = 0.285  # hip centre -> shoulder centre
    neck_gap: float = 0.030  # top of torso axis -> neck (head start)
    head_length: float = 0.105  # neck -> head centre (end of head axis)
    upper_arm: float = 0.186  # shoulder -> elbow
    forearm: float = 0.146  # elbow -> wrist
    hand: float = 0.060  # wrist -> centre of the closed hand (forearm part end)
    thigh: float = 0.245  # hip -> knee
    shank: float = 0.246  # knee -> ankle
    ankle_height: float = 0.039  # ankle centre above the sole
    heel_back: float = 0.028  # heel disc centre behind the ankle
    toe_forward: float = 0.089  # toe disc centre in front of the ankle
    # sagittal radii (start, end)
    r_head: tuple[float, float] = (0.028, 0.060)
    r_torso: tuple[float, float] = (0.060, 0.066)
    r_upper_arm: tuple[float, float] = (0.030, 0.024)
    r_forearm: tuple[float, float] = (0.023, 0.021)
    r_thigh: tuple[float, float] = (0.052, 0.033)
    r_shank: tuple[float, float] = (0.034, 0.021)
    r_foot: tuple[float, float] = (0.022, 0.013)  # heel, toe
    # frontal half-widths (start, end)
    w_head: tuple[float, float] = (0.030, 0.045)
    w_torso: tuple[float, float] = (0.095, 0.120)
    w_upper_arm: tuple[float, float] = (0.028, 0.022)
    w_forearm: tuple[float, float] = (0.021, 0.025)
    w_thigh: tuple[float, float] = (0.050, 0.032)
    w_shank: tuple[float, float] = (0.030, 0.020)
    w_foot: tuple[float, float] = (0.025, 0.030)


WINTER = Proportions()


@dataclass(frozen=True)
class BodyShape:
    """Part lengths and radii of a walker of a given standing height.

    Parameters
    ----------
    height : float
        Standing height in pixels (sole to top of the head).
    proportions : Proportions
        Fractions of the height; defaults to Winter-style adult proportions.

    Examples
    --------
    >>> shape = BodyShape(height=120.0)
    >>> round(shape.parts["thigh_near"].length, 1)
    29.4
    """

    height: float
    proportions: Proportions = field(default=WINTER)

    def __post_init__(self) -> None:
        if not np.isfinite(self.height) or self.height <= 0:
            raise ValueError(f"height must be a positive number of pixels, got {self.height}")

    def scaled(self, factor: float) -> BodyShape:
        """Return the same body scaled by ``factor`` (e.g. a camera zoom)."""
        return replace(self, height=self.height * float(factor))

    def _px(self, frac: float) -> float:
        return float(frac) * float(self.height)

    @cached_property
    def parts(self) -> dict[str, PartShape]:
        """Part name -> :class:`PartShape` in pixels, for all 12 parts (computed once per
        shape: the forward kinematics reads it at every call; do not modify it)."""
        q = self.proportions
        h = float(self.height)

        def mk(length: float, r: tuple[float, float], w: tuple[float, float]) -> PartShape:
            return PartShape(length * h, r[0] * h, r[1] * h, w[0] * h, w[1] * h)

        foot_len = float(
            np.hypot(
                q.heel_back + q.toe_forward,
                (q.ankle_height - q.r_foot[0]) - (q.ankle_height - q.r_foot[1]),
            )
        )
        out = {
            "head": mk(q.head_length, q.r_head, q.w_head),
            "torso": mk(q.torso_length, q.r_torso, q.w_torso),
        }
        for side in SIDES:
            out[f"upper_arm_{side}"] = mk(q.upper_arm, q.r_upper_arm, q.w_upper_arm)
            out[f"forearm_{side}"] = mk(q.forearm + q.hand, q.r_forearm, q.w_forearm)
            out[f"thigh_{side}"] = mk(q.thigh, q.r_thigh, q.w_thigh)
            out[f"shank_{side}"] = mk(q.shank, q.r_shank, q.w_shank)
            out[f"foot_{side}"] = mk(foot_len, q.r_foot, q.w_foot)
        return {name: out[name] for name in PART_NAMES}

    def radii(self) -> NDArray[np.float64]:
        """Sagittal radii, ``(12, 2)`` array of ``(r_start, r_end)`` in PART_NAMES order."""
        parts = self.parts
        return np.array([[parts[n].r_start, parts[n].r_end] for n in PART_NAMES])


def angles_to_array(angles: Mapping[str, ArrayLike] | ArrayLike) -> NDArray[np.float64]:
    """Angles as an array ``(..., 12)`` in :data:`ANGLE_NAMES` order.

    Parameters
    ----------
    angles : mapping name -> float or (N,) array, or (..., 12) array_like
        A mapping must have all 12 names; an array is taken as already ordered.
    """
    if isinstance(angles, Mapping):
        missing = [n for n in ANGLE_NAMES if n not in angles]
        if missing:
            raise KeyError(f"missing angles: {missing}")
        cols = np.broadcast_arrays(*[np.asarray(angles[n], dtype=float) for n in ANGLE_NAMES])
        return np.stack(cols, axis=-1)
    arr = np.asarray(angles, dtype=float)
    if arr.shape[-1:] != (len(ANGLE_NAMES),):
        raise ValueError(f"angles must have last dimension 12, got shape {arr.shape}")
    return arr


def angles_to_dict(angles: ArrayLike) -> dict[str, NDArray[np.float64]]:
    """Inverse of :func:`angles_to_array`: ``(..., 12)`` -> name -> ``(...)`` array."""
    arr = angles_to_array(angles)
    return {name: arr[..., i] for i, name in enumerate(ANGLE_NAMES)}


@dataclass(frozen=True)
class Pose:
    """The 14 DOF of the walker: torso centre and the 12 sagittal angles.

    Parameters
    ----------
    u, v : float or (N,) array
        Torso centre (midpoint of the torso axis) in image pixels, x right,
        y down.
    angles : (12,) or (N, 12) array, or mapping name -> angle
        Degrees, in :data:`ANGLE_NAMES` order (a mapping must name all 12);
        stored as an array.
    """

    u: float | NDArray[np.float64]
    v: float | NDArray[np.float64]
    angles: NDArray[np.float64]

    def __post_init__(self) -> None:
        # accept a mapping name -> angle or any array_like; store an array
        object.__setattr__(self, "angles", angles_to_array(self.angles))

    @classmethod
    def from_angles(
        cls,
        u: ArrayLike,
        v: ArrayLike,
        angles: Mapping[str, ArrayLike] | ArrayLike | None = None,
    ) -> Pose:
        """Build a pose from a mapping or array of angles (missing -> all zero)."""
        arr = np.zeros(len(ANGLE_NAMES)) if angles is None else angles_to_array(angles)
        u_arr = np.asarray(u, dtype=float)
        v_arr = np.asarray(v, dtype=float)
        return cls(
            float(u_arr) if u_arr.ndim == 0 else u_arr,
            float(v_arr) if v_arr.ndim == 0 else v_arr,
            arr,
        )

    def angle(self, name: str) -> float | NDArray[np.float64]:
        """One angle by name (degrees)."""
        a = np.asarray(self.angles, dtype=float)[..., _ANGLE_INDEX[name]]
        return float(a) if a.ndim == 0 else a

    def angles_dict(self) -> dict[str, float]:
        """Name -> angle in degrees (for a single pose)."""
        arr = np.asarray(self.angles, dtype=float)
        if arr.ndim != 1:
            raise ValueError("angles_dict is for a single pose")
        return {n: float(arr[i]) for i, n in enumerate(ANGLE_NAMES)}


@dataclass(frozen=True)
class BodyPoints:
    """Result of :func:`forward_kinematics`.

    Attributes
    ----------
    parts : dict part name -> (start_xy, end_xy)
        Axis end points of each part, each ``(..., 2)`` arrays of (x, y)
        pixels. ``start`` is the proximal end (torso: hip centre, head: neck,
        foot: heel disc centre).
    joints : dict joint name -> (..., 2) array
        ``hip``, ``shoulder``, ``neck``, ``torso_top``, ``head_top``,
        ``centre`` (the torso centre) and per side (``_near``/``_far``)
        ``hip``, ``shoulder``, ``knee``, ``ankle``, ``heel``, ``toe`` (tip of
        the foot), ``sole_heel``, ``sole_toe`` (lowest points of the heel and
        toe discs in the foot frame), ``elbow``, ``wrist``, ``hand``.
    absolute_deg : dict part name -> (...) array
        Absolute part angle: for limbs the hanging angle from the downward
        vertical (forward positive; foot: toe direction); for torso and head
        the lean of the upward axis from the vertical (forward positive).
    """

    parts: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]
    joints: dict[str, NDArray[np.float64]]
    absolute_deg: dict[str, NDArray[np.float64]]
    #: ``(2, 12, 2)``: every part's start and end, PART_NAMES order (single poses from
    #: :func:`forward_kinematics`; None otherwise).
    part_ends: NDArray[np.float64] | None = field(default=None, repr=False, compare=False)


def _hanging(phi_deg: NDArray[np.float64], direction: int) -> NDArray[np.float64]:
    """Unit vectors ``(..., 2)`` of segments hanging at ``phi`` from the downward vertical."""
    r = np.deg2rad(phi_deg)
    return np.stack([direction * np.sin(r), np.cos(r)], axis=-1)


def _upward(lean_deg: NDArray[np.float64], direction: int) -> NDArray[np.float64]:
    """Unit vectors ``(..., 2)`` of upward segments leaning ``lean`` forward."""
    r = np.deg2rad(lean_deg)
    return np.stack([direction * np.sin(r), -np.cos(r)], axis=-1)


#: Point rows of the kernel :func:`walker._kernels.body_points` (``(29, N, 2)``).
_FK_POINTS: tuple[str, ...] = (
    "centre",
    "hip",
    "shoulder",
    "neck",
    "torso_top",
    "head_top",
    "head_end",
) + tuple(
    f"{j}_{side}"
    for side in SIDES
    for j in (
        "knee",
        "ankle",
        "heel_c",
        "toe_c",
        "elbow",
        "wrist",
        "hand",
        "heel",
        "toe",
        "sole_heel",
        "sole_toe",
    )
)
#: Rows of its absolute angles (``(12, N)``).
_FK_ABSOLUTE: tuple[str, ...] = ("torso", "head") + tuple(
    f"{p}_{side}" for side in SIDES for p in ("upper_arm", "forearm", "thigh", "shank", "foot")
)
_FK_ROW = {name: i for i, name in enumerate(_FK_POINTS)}
_FK_JOINTS = (
    ("centre", "centre"),
    ("hip", "hip"),
    ("shoulder", "shoulder"),
    ("neck", "neck"),
    ("torso_top", "torso_top"),
    ("head_top", "head_top"),
) + tuple(
    (f"{j}_{side}", src)
    for side in SIDES
    for j, src in (
        ("hip", "hip"),
        ("shoulder", "shoulder"),
        ("knee", f"knee_{side}"),
        ("ankle", f"ankle_{side}"),
        ("heel", f"heel_{side}"),
        ("toe", f"toe_{side}"),
        ("sole_heel", f"sole_heel_{side}"),
        ("sole_toe", f"sole_toe_{side}"),
        ("elbow", f"elbow_{side}"),
        ("wrist", f"wrist_{side}"),
        ("hand", f"hand_{side}"),
    )
)
_FK_PARTS = {
    "head": ("neck", "head_end"),
    "torso": ("hip", "torso_top"),
    **{
        f"{p}_{side}": (f"{a}_{side}" if a not in ("hip", "shoulder") else a, f"{b}_{side}")
        for side in SIDES
        for p, a, b in (
            ("upper_arm", "shoulder", "elbow"),
            ("forearm", "elbow", "hand"),
            ("thigh", "hip", "knee"),
            ("shank", "knee", "ankle"),
            ("foot", "heel_c", "toe_c"),
        )
    },
}

_FK_END_ROWS = np.array([[_FK_ROW[_FK_PARTS[n][k]] for n in PART_NAMES] for k in (0, 1)])


def _fk_constants(shape: BodyShape) -> NDArray[np.float64]:
    """The lengths of :func:`walker._kernels.body_points`, computed as the NumPy
    twin computes them (cached on the shape)."""
    cached = shape.__dict__.get("_fk_constants")
    if cached is not None:
        return cached
    q, h, ps = shape.proportions, float(shape.height), shape.parts
    lt = ps["torso"].length
    c = [lt / 2, q.shoulder_along_torso * h, lt + q.neck_gap * h]
    c += [ps["head"].length, ps["head"].r_end]
    r_heel, r_toe = q.r_foot[0] * h, q.r_foot[1] * h
    for side in SIDES:
        c += [ps[f"{p}_{side}"].length for p in ("thigh", "shank", "upper_arm", "forearm")]
        c += [q.ankle_height * h - r_heel, q.heel_back * h]
        c += [q.ankle_height * h - r_toe, q.toe_forward * h, r_heel, r_toe, q.forearm * h]
    arr = np.array(c, dtype=np.float64)
    shape.__dict__["_fk_constants"] = arr  # frozen dataclass: as cached_property does
    return arr


def forward_kinematics(shape: BodyShape, pose: Pose, direction: int = 1) -> BodyPoints:
    """Joint points and part axes of the walker at a pose.

    Parameters
    ----------
    shape : BodyShape
        Part lengths and radii in pixels.
    pose : Pose
        Torso centre ``(u, v)`` (scalars or ``(N,)``) and angles ``(12,)`` or
        ``(N, 12)`` in degrees, :data:`ANGLE_NAMES` order.
    direction : {+1, -1}
        Walking direction in the image: +1 walks right (+x), -1 walks left.

    Returns
    -------
    BodyPoints
        All points are ``(x, y)`` pixels, arrays of shape ``(2,)`` for a
        single pose or ``(N, 2)`` for a batch.

    Examples
    --------
    >>> shape = BodyShape(100.0)
    >>> pts = forward_kinematics(shape, Pose.from_angles(50.0, 50.0), direction=1)
    >>> pts.joints["knee_near"].round(1).tolist()  # straight below the hip
    [50.0, 88.0]
    """
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction}")
    from walker._kernels import body_points

    ang = angles_to_array(pose.angles)
    u, v = np.asarray(pose.u, dtype=float), np.asarray(pose.v, dtype=float)
    single = u.ndim == 0 and v.ndim == 0 and ang.ndim == 1
    batch = () if single else np.broadcast_shapes(u.shape, v.shape, ang.shape[:-1])
    n = 1 if single else int(np.prod(batch, dtype=np.int64))
    pts = np.empty((len(_FK_POINTS), n, 2))
    absd = np.empty((len(_FK_ABSOLUTE), n))
    if single:  # fresh, writable copies: one kernel signature
        uu, vv, aa = np.array([float(u)]), np.array([float(v)]), np.array(ang, np.float64)
    else:
        uu = np.array(np.broadcast_to(u, batch), dtype=np.float64).reshape(n)
        vv = np.array(np.broadcast_to(v, batch), dtype=np.float64).reshape(n)
        aa = np.array(np.broadcast_to(ang, (*batch, 12)), np.float64)
    body_points(uu, vv, aa.reshape(n, 12), float(direction), _fk_constants(shape), pts, absd)
    ends = None
    if single:  # (2,) views and float64 scalars
        rows, angles = list(pts[:, 0]), list(absd[:, 0])
        ends = pts[_FK_END_ROWS, 0]
    else:
        rows = [p.reshape(*batch, 2) for p in pts]
        angles = [a.reshape(batch) for a in absd]
    row = _FK_ROW
    parts = {
        name: (rows[row[_FK_PARTS[name][0]]], rows[row[_FK_PARTS[name][1]]]) for name in PART_NAMES
    }
    joints = {name: rows[row[src]] for name, src in _FK_JOINTS}
    absolute = dict(zip(_FK_ABSOLUTE, angles, strict=True))
    return BodyPoints(parts=parts, joints=joints, absolute_deg=absolute, part_ends=ends)


def forward_kinematics_ref(shape: BodyShape, pose: Pose, direction: int = 1) -> BodyPoints:
    """NumPy twin of :func:`forward_kinematics` (the kernel
    :func:`walker._kernels.body_points`); the same points bit for bit."""
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction}")
    s = int(direction)
    ang = angles_to_array(pose.angles)
    a = {name: ang[..., i] for i, name in enumerate(ANGLE_NAMES)}
    centre = np.stack(
        np.broadcast_arrays(np.asarray(pose.u, float), np.asarray(pose.v, float)), axis=-1
    )
    batch = np.broadcast_shapes(centre.shape[:-1], ang.shape[:-1])
    centre = np.broadcast_to(centre, (*batch, 2)).astype(float)
    q = shape.proportions
    h = float(shape.height)
    parts_shape = shape.parts

    torso = np.broadcast_to(a["torso"], batch)
    up_t = _upward(torso, s)
    lt = parts_shape["torso"].length
    hip = centre - up_t * (lt / 2)
    torso_top = centre + up_t * (lt / 2)
    shoulder = hip + up_t * (q.shoulder_along_torso * h)
    neck = hip + up_t * (lt + q.neck_gap * h)
    head_lean = torso + a["head"]
    up_h = _upward(head_lean, s)
    head_end = neck + up_h * parts_shape["head"].length
    head_top = head_end + up_h * parts_shape["head"].r_end

    parts: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]] = {
        "head": (neck, head_end),
        "torso": (hip, torso_top),
    }
    joints: dict[str, NDArray[np.float64]] = {
        "centre": centre,
        "hip": hip,
        "shoulder": shoulder,
        "neck": neck,
        "torso_top": torso_top,
        "head_top": head_top,
    }
    absolute: dict[str, NDArray[np.float64]] = {"torso": torso, "head": head_lean}
    for side in SIDES:
        thigh_phi = a[f"hip_{side}"] - torso
        shank_phi = thigh_phi - a[f"knee_{side}"]
        foot_phi = shank_phi + 90.0 + a[f"ankle_{side}"]
        arm_phi = a[f"shoulder_{side}"] - torso
        fore_phi = arm_phi + a[f"elbow_{side}"]

        knee = hip + _hanging(thigh_phi, s) * parts_shape[f"thigh_{side}"].length
        ankle = knee + _hanging(shank_phi, s) * parts_shape[f"shank_{side}"].length
        d_foot = _hanging(foot_phi, s)  # heel -> toe direction
        n_foot = _hanging(foot_phi - 90.0, s)  # towards the sole
        r_heel, r_toe = q.r_foot[0] * h, q.r_foot[1] * h
        heel_c = ankle + n_foot * (q.ankle_height * h - r_heel) - d_foot * (q.heel_back * h)
        toe_c = ankle + n_foot * (q.ankle_height * h - r_toe) + d_foot * (q.toe_forward * h)
        elbow = shoulder + _hanging(arm_phi, s) * parts_shape[f"upper_arm_{side}"].length
        d_fore = _hanging(fore_phi, s)
        wrist = elbow + d_fore * (q.forearm * h)
        hand = elbow + d_fore * parts_shape[f"forearm_{side}"].length

        parts[f"upper_arm_{side}"] = (shoulder, elbow)
        parts[f"forearm_{side}"] = (elbow, hand)
        parts[f"thigh_{side}"] = (hip, knee)
        parts[f"shank_{side}"] = (knee, ankle)
        parts[f"foot_{side}"] = (heel_c, toe_c)
        joints.update(
            {
                f"hip_{side}": hip,
                f"shoulder_{side}": shoulder,
                f"knee_{side}": knee,
                f"ankle_{side}": ankle,
                f"heel_{side}": heel_c - d_foot * r_heel,
                f"toe_{side}": toe_c + d_foot * r_toe,
                f"sole_heel_{side}": heel_c + n_foot * r_heel,
                f"sole_toe_{side}": toe_c + n_foot * r_toe,
                f"elbow_{side}": elbow,
                f"wrist_{side}": wrist,
                f"hand_{side}": hand,
            }
        )
        absolute.update(
            {
                f"upper_arm_{side}": arm_phi,
                f"forearm_{side}": fore_phi,
                f"thigh_{side}": thigh_phi,
                f"shank_{side}": shank_phi,
                f"foot_{side}": foot_phi,
            }
        )
    return BodyPoints(parts={n: parts[n] for n in PART_NAMES}, joints=joints, absolute_deg=absolute)


def planted_trajectory(shape: BodyShape, angles: ArrayLike, direction: int) -> NDArray[np.float64]:
    """Torso centre ``(N, 2)`` that keeps the supporting foot still.

    Per frame the torso height puts the lowest foot disc on ``y = 0`` (the
    ground line); the torso advances by minus the horizontal motion,
    relative to the torso, of the disc that is lowest in the later frame.
    :mod:`walker.synth` moves its walker this way and :mod:`walker.resynth`
    re-animates with it.

    Parameters
    ----------
    shape : BodyShape
    angles : (N, 12) array_like
        Degrees, world (not camera-rolled) angles.
    direction : {+1, -1}

    Returns
    -------
    (N, 2) ndarray
        [u, v] with ``u[0] = 0`` and ``v`` negative (the torso is above the
        ground).
    """
    ang = np.asarray(angles, dtype=float).reshape(-1, len(ANGLE_NAMES))
    n = ang.shape[0]
    pts = forward_kinematics(shape, Pose(np.zeros(n), np.zeros(n), ang), direction)
    centres, radii = [], []
    for side in ("near", "far"):
        p0, p1 = pts.parts[f"foot_{side}"]
        ps = shape.parts[f"foot_{side}"]
        centres += [p0, p1]
        radii += [ps.r_start, ps.r_end]
    c = np.stack(centres, axis=1)  # (N, 4, 2) relative to the torso centre
    bottom = c[:, :, 1] + np.asarray(radii)[None, :]
    support = np.argmax(bottom, axis=1)
    v = -bottom[np.arange(n), support]
    du = np.zeros(n)
    if n > 1:
        rows = np.arange(1, n)
        du[1:] = -(c[rows, support[1:], 0] - c[rows - 1, support[1:], 0])
    return np.stack([np.cumsum(du), v], axis=-1)

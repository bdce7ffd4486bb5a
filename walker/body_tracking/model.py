"""The body as quadrangle parts in a 6-D affine space (Hua & Wu 2005, Sec. 6.1).

Each part is a quadrangle template in normalised coordinates ``(u, v)``:
``u`` runs along the part's axis from its proximal joint (0) to its distal
joint (1), ``v`` across it, both in units of the part's length at
initialisation. A part's state is the affine map
``x = (a11, a12, a21, a22, tx, ty)`` taking template points to image pixels,
``p = [[a11, a12], [a21, a22]] q + (tx, ty)``; at initialisation the matrix
is the part's length times a rotation, so every state entry is in pixels.

Parts are named as :data:`walker.body.PART_NAMES` (``near`` / ``far`` limbs,
relative to the camera); the part sets have 6, 10, 12 or 14 parts
(:data:`PART_SETS`). Neighbouring parts share a joint point (neck, shoulder,
hip, elbow, knee, ankle, wrist); its template coordinates in each part are
computed from the initial joint points, so a joint need not lie on a part's
axis (the ankle is above the foot's heel-toe axis). Points are ``(x, y)``
image pixels throughout.

Joint angles follow the walker's conventions (``walker.body``): the hanging
angle of a limb segment ``d`` is ``atan2(direction * d_x, d_y)`` (from the
downward vertical, forward positive), the lean of an upward segment is
``atan2(direction * d_x, -d_y)``; ``hip = phi(thigh) + torso``,
``knee = phi(thigh) - phi(shank)``, ``ankle = phi(foot) - phi(shank) - 90``,
``shoulder = phi(upper arm) + torso``, ``elbow = phi(forearm) - phi(upper
arm)``, ``head = lean(head) - torso``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from walker.body import ANGLE_NAMES, SIDES, WINTER, BodyPoints, BodyShape

__all__ = [
    "STATE_DIM",
    "PART_SETS",
    "PartSpec",
    "PartTemplate",
    "BodyModel",
    "part_specs",
    "joint_map",
    "direction_vote",
    "apply_state",
    "state_from_segment",
    "truth_joints",
]

STATE_DIM = 6

#: the foot part's axis (heel disc centre -> toe disc centre) turns from the
#: foot's direction by this much (the discs differ in radius)
_FOOT_AXIS_DEG = float(
    np.degrees(
        np.arctan2(WINTER.r_foot[0] - WINTER.r_foot[1], WINTER.heel_back + WINTER.toe_forward)
    )
)


@dataclass(frozen=True)
class PartSpec:
    """Which joints a part spans and which walker part gives its widths.

    ``start`` / ``end`` are joint names of :func:`truth_joints`; ``u_range``
    is the quadrangle's extent along the axis in template units (a head or a
    hand extends beyond its end joint); ``parent`` is the part it is tied to
    and ``joint`` the name of the joint point they share.
    """

    name: str
    start: str
    end: str
    shape_part: str
    parent: str | None
    joint: str | None
    u_range: tuple[float, float] = (0.0, 1.0)


def part_specs(n_parts: int = 10) -> tuple[PartSpec, ...]:
    """The parts of a body of 6, 10, 12 or 14 parts, parents before children.

    6: head, torso, thighs, shanks; 10: plus upper arms and forearms (the
    paper's body); 12: plus feet; 14: plus hands (the forearm then ends at
    the wrist).
    """
    if n_parts not in _SIZES:
        raise ValueError(f"n_parts must be one of {_SIZES}, got {n_parts}")
    specs = [
        PartSpec("torso", "hip", "neck", "torso", None, None, (0.0, 0.9)),
        PartSpec("head", "neck", "head", "head", "torso", "neck", (0.0, 1.45)),
    ]
    for side in SIDES:
        if n_parts >= 10:
            specs.append(
                PartSpec(
                    f"upper_arm_{side}",
                    "shoulder",
                    f"elbow_{side}",
                    f"upper_arm_{side}",
                    "torso",
                    "shoulder",
                )
            )
            if n_parts >= 14:
                specs.append(
                    PartSpec(
                        f"forearm_{side}",
                        f"elbow_{side}",
                        f"wrist_{side}",
                        f"forearm_{side}",
                        f"upper_arm_{side}",
                        f"elbow_{side}",
                    )
                )
                specs.append(
                    PartSpec(
                        f"hand_{side}",
                        f"wrist_{side}",
                        f"hand_{side}",
                        f"forearm_{side}",
                        f"forearm_{side}",
                        f"wrist_{side}",
                        (0.0, 1.4),
                    )
                )
            else:
                specs.append(
                    PartSpec(
                        f"forearm_{side}",
                        f"elbow_{side}",
                        f"hand_{side}",
                        f"forearm_{side}",
                        f"upper_arm_{side}",
                        f"elbow_{side}",
                        (0.0, 1.12),
                    )
                )
        specs.append(
            PartSpec(f"thigh_{side}", "hip", f"knee_{side}", f"thigh_{side}", "torso", "hip")
        )
        specs.append(
            PartSpec(
                f"shank_{side}",
                f"knee_{side}",
                f"ankle_{side}",
                f"shank_{side}",
                f"thigh_{side}",
                f"knee_{side}",
            )
        )
        if n_parts >= 12:
            specs.append(
                PartSpec(
                    f"foot_{side}",
                    f"heel_{side}",
                    f"toe_{side}",
                    f"foot_{side}",
                    f"shank_{side}",
                    f"ankle_{side}",
                    (-0.15, 1.15),
                )
            )
    return tuple(specs)


_SIZES = (6, 10, 12, 14)


def split_torso_joints(
    specs: Sequence[PartSpec], joints: Mapping[str, ArrayLike2]
) -> tuple[PartSpec, ...]:
    """``specs`` with a limb's joint on the torso made per side where
    ``joints`` gives both sides' points (``shoulder_near`` and
    ``shoulder_far``, ``hip_near`` and ``hip_far``): a body seen from the front
    (a man doing jumping jacks facing the camera) has its shoulders and hips
    apart, the side view one point each. The torso still spans ``hip`` to
    ``neck``."""
    out = []
    for s in specs:
        if s.parent == "torso" and s.start in ("shoulder", "hip") and s.joint == s.start:
            side = s.name.rsplit("_", 1)[1]
            if all(f"{s.start}_{x}" in joints for x in SIDES):
                s = replace(s, start=f"{s.start}_{side}", joint=f"{s.start}_{side}")
        out.append(s)
    return tuple(out)


#: number of parts -> part names, in network order
PART_SETS: dict[int, tuple[str, ...]] = {n: tuple(s.name for s in part_specs(n)) for n in _SIZES}


def joint_map(q: Sequence[float]) -> NDArray[np.float64]:
    """(2, 6) matrix J with ``J x = M q + t`` for the template point ``q = (u, v)``."""
    u, v = float(q[0]), float(q[1])
    return np.array([[u, v, 0.0, 0.0, 1.0, 0.0], [0.0, 0.0, u, v, 0.0, 1.0]])


def apply_state(state: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Image points (..., 2) of template points ``q`` (..., 2) under ``state`` (6,)."""
    m = np.array([[state[0], state[1]], [state[2], state[3]]])
    return np.asarray(q, dtype=float) @ m.T + state[4:6]


def state_from_segment(start: ArrayLike2, end: ArrayLike2) -> NDArray[np.float64]:
    """The similarity state mapping (0, 0) to ``start`` and (1, 0) to ``end``."""
    d = np.asarray(end, float) - np.asarray(start, float)
    s = np.asarray(start, float)
    return np.array([d[0], -d[1], d[1], d[0], s[0], s[1]], dtype=float)


ArrayLike2 = Sequence[float] | NDArray[np.float64]


def truth_joints(points: BodyPoints) -> dict[str, NDArray[np.float64]]:
    """The named joint points the parts span, from the walker's forward kinematics.

    ``head`` is the end of the head's axis (the head centre); ``heel`` /
    ``toe`` are the centres of the foot's discs (the foot part's axis).
    """
    j = dict(points.joints)
    out = {k: np.asarray(j[k], float) for k in ("hip", "shoulder", "neck")}
    out["head"] = np.asarray(points.parts["head"][1], float)
    for side in SIDES:
        for k in ("elbow", "wrist", "hand", "knee", "ankle"):
            out[f"{k}_{side}"] = np.asarray(j[f"{k}_{side}"], float)
        heel_c, toe_c = points.parts[f"foot_{side}"]
        out[f"heel_{side}"] = np.asarray(heel_c, float)
        out[f"toe_{side}"] = np.asarray(toe_c, float)
    return out


@dataclass(frozen=True)
class PartTemplate:
    """One part's quadrangle: length at initialisation (px), half widths at
    ``u_range`` ends (template units), and the template points of the joints
    it shares (name -> (u, v))."""

    spec: PartSpec
    length: float
    half_widths: tuple[float, float]
    joints: dict[str, tuple[float, float]]

    @property
    def name(self) -> str:
        return self.spec.name

    def corners(self) -> NDArray[np.float64]:
        """(4, 2) template corners: start-left, end-left, end-right, start-right."""
        (u0, u1), (h0, h1) = self.spec.u_range, self.half_widths
        return np.array([[u0, -h0], [u1, -h1], [u1, h1], [u0, h0]])


class BodyModel:
    """The part templates of one body, built from its joint points at frame 0.

    Parameters
    ----------
    joints : mapping joint name -> (x, y)
        At least the joints the parts of ``n_parts`` span (:func:`part_specs`).
    direction : {+1, -1}
        Walking (facing) direction: +1 faces +x.
    body_height : float, optional
        Standing height in pixels, for the part widths (the walker's
        proportions); estimated from the torso and leg lengths if omitted.
    n_parts : int
    width_scale : float
        Factor on the proportions' half-depths (clothes, real people).
    """

    def __init__(
        self,
        joints: Mapping[str, ArrayLike2],
        direction: int = 1,
        body_height: float | None = None,
        n_parts: int = 10,
        width_scale: float = 1.0,
    ) -> None:
        if direction not in (1, -1):
            raise ValueError("direction must be +1 or -1")
        self.direction = int(direction)
        self.specs = split_torso_joints(part_specs(n_parts), joints)
        self.names = tuple(s.name for s in self.specs)
        self.index = {n: i for i, n in enumerate(self.names)}
        pts: dict[str, NDArray[np.float64]] = {}
        for s in self.specs:
            for k in (s.start, s.end):
                if k not in joints:
                    raise ValueError(f"missing joint point {k!r} (needed by part {s.name!r})")
                p = np.asarray(joints[k], dtype=float).reshape(-1)
                if p.shape != (2,) or not np.all(np.isfinite(p)):
                    raise ValueError(f"joint point {k!r} must be a finite [x, y]")
                pts[k] = p
        if body_height is None:
            torso = np.linalg.norm(pts["neck"] - pts["hip"])
            leg = np.mean(
                [
                    np.linalg.norm(pts[f"knee_{s}"] - pts["hip"])
                    + np.linalg.norm(pts[f"ankle_{s}"] - pts[f"knee_{s}"])
                    for s in SIDES
                ]
            )
            body_height = float(0.5 * (torso / 0.30 + leg / 0.491))
        self.body_height = float(body_height)
        shape = BodyShape(self.body_height).parts
        self.states0 = np.zeros((len(self.specs), STATE_DIM))
        templates = []
        for i, s in enumerate(self.specs):
            a, b = pts[s.start], pts[s.end]
            length = float(np.linalg.norm(b - a))
            if length < 3.0:
                raise ValueError(f"part {s.name!r} is shorter than 3 px ({length:.1f})")
            self.states0[i] = state_from_segment(a, b)
            ps = shape[s.shape_part] if s.shape_part in shape else None
            if s.name.startswith("hand_"):
                r0 = r1 = shape[f"forearm_{s.name[5:]}"].r_end
            else:
                assert ps is not None
                r0, r1 = ps.r_start, ps.r_end
            templates.append((s, length, (width_scale * r0 / length, width_scale * r1 / length)))
        # template points of the shared joints, from the initial geometry
        self.templates: tuple[PartTemplate, ...] = ()
        joint_q: list[dict[str, tuple[float, float]]] = [{} for _ in self.specs]
        for i, s in enumerate(self.specs):
            joint_q[i][s.start] = (0.0, 0.0)
            joint_q[i][s.end] = (1.0, 0.0)
        for i, s in enumerate(self.specs):
            if s.parent is None or s.joint is None:
                continue
            for k in (i, self.index[s.parent]):
                if s.joint not in joint_q[k]:
                    joint_q[k][s.joint] = self._template_point(k, pts[s.joint])
        self.templates = tuple(
            PartTemplate(s, length, hw, joint_q[i]) for i, (s, length, hw) in enumerate(templates)
        )
        #: (parent index, child index, joint name) per edge of the tree
        self.edges: tuple[tuple[int, int, str], ...] = tuple(
            (self.index[s.parent], i, s.joint)
            for i, s in enumerate(self.specs)
            if s.parent is not None and s.joint is not None
        )
        self.lengths = np.array([t.length for t in self.templates])
        #: (n, 4, 2) every part's template corners (:meth:`quads`)
        self._corners = np.stack([t.corners() for t in self.templates])

    def _template_point(self, i: int, p: NDArray[np.float64]) -> tuple[float, float]:
        x = self.states0[i]
        m = np.array([[x[0], x[1]], [x[2], x[3]]])
        q = np.linalg.solve(m, p - x[4:6])
        return float(q[0]), float(q[1])

    def __len__(self) -> int:
        return len(self.specs)

    # -- states -> points ---------------------------------------------------

    def quads(self, states: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 4, 2) image corners of every part's quadrangle."""
        s = np.asarray(states, dtype=float)
        c = self._corners
        out = np.empty(c.shape)
        out[..., 0] = c[..., 0] * s[:, 0, None] + c[..., 1] * s[:, 1, None] + s[:, 4, None]
        out[..., 1] = c[..., 0] * s[:, 2, None] + c[..., 1] * s[:, 3, None] + s[:, 5, None]
        return out

    def part_ends(self, states: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 2, 2) each part's own proximal and distal joint points."""
        s = np.asarray(states, dtype=float)
        start = s[:, 4:6]
        return np.stack([start, start + s[:, [0, 2]]], axis=1)

    def joint_points(self, states: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
        """Joint name -> (x, y): the mean of every part's version of it (shared
        joints differ between parts by the potentials' slack)."""
        acc: dict[str, list[NDArray[np.float64]]] = {}
        for x, t in zip(np.asarray(states, float), self.templates, strict=True):
            for name, q in t.joints.items():
                acc.setdefault(name, []).append(apply_state(x, np.asarray(q)))
        return {k: np.mean(v, axis=0) for k, v in acc.items()}

    def angles_deg(self, states: NDArray[np.float64]) -> dict[str, float | None]:
        """The 12 sagittal angles of ``walker.body.ANGLE_NAMES`` in degrees,
        from the parts' axes; None for an angle whose parts are not tracked."""
        s = np.asarray(states, float)
        axis = {n: s[i, [0, 2]] for i, n in enumerate(self.names)}
        sgn = self.direction

        def hang(d: NDArray[np.float64]) -> float:
            return float(np.degrees(np.arctan2(sgn * d[0], d[1])))

        def lean(d: NDArray[np.float64]) -> float:
            return float(np.degrees(np.arctan2(sgn * d[0], -d[1])))

        out: dict[str, float | None] = {n: None for n in ANGLE_NAMES}
        torso = lean(axis["torso"])
        out["torso"] = torso
        if "head" in axis:
            out["head"] = lean(axis["head"]) - torso
        for side in SIDES:
            th, sh = axis.get(f"thigh_{side}"), axis.get(f"shank_{side}")
            if th is not None:
                out[f"hip_{side}"] = hang(th) + torso
                if sh is not None:
                    out[f"knee_{side}"] = hang(th) - hang(sh)
            ft = axis.get(f"foot_{side}")
            if ft is not None and sh is not None:
                out[f"ankle_{side}"] = hang(ft) + _FOOT_AXIS_DEG - hang(sh) - 90.0
            ua, fa = axis.get(f"upper_arm_{side}"), axis.get(f"forearm_{side}")
            if ua is not None:
                out[f"shoulder_{side}"] = hang(ua) + torso
                if fa is not None:
                    out[f"elbow_{side}"] = hang(fa) - hang(ua)
        return {k: (None if v is None else _wrap_deg(v)) for k, v in out.items()}


#: angle -> the parts it is read from (:func:`direction_vote`; besides the torso)
_ANGLE_PARTS = {
    "torso": ("torso",),
    **{f"hip_{s}": (f"thigh_{s}",) for s in ("near", "far")},
    **{f"knee_{s}": (f"thigh_{s}", f"shank_{s}") for s in ("near", "far")},
    **{f"shoulder_{s}": (f"upper_arm_{s}",) for s in ("near", "far")},
    **{f"elbow_{s}": (f"upper_arm_{s}", f"forearm_{s}") for s in ("near", "far")},
}


def direction_vote(
    angles: Mapping[str, float | None],
    ranges: tuple[tuple[str, float, float], ...],
    index: Mapping[str, int],
    visible: NDArray[np.float64],
    slack: float,
    clip: float,
) -> float:
    """The frame's vote (deg) for turning the facing direction round
    (``TrackerParams.direction_rule`` "ranges"): over the angles of
    ``ranges`` read at the current direction (``angles``), the degrees by
    which they lie outside their ranges less those by which the mirrored
    angles (negated) would, each clipped to +-``clip`` and weighted by the
    least ``visible`` fraction of the parts it is read from."""
    total = 0.0
    for name, lo, hi in ranges:
        a = angles.get(name)
        parts = _ANGLE_PARTS.get(name, ())
        if a is None or not parts or any(p not in index for p in parts):
            continue
        w = min(float(visible[index[p]]) for p in parts)
        now = max(lo - slack - a, a - hi - slack, 0.0)
        turned = max(lo - slack + a, -a - hi - slack, 0.0)
        total += w * float(np.clip(now - turned, -clip, clip))
    return total


def _wrap_deg(a: float) -> float:
    """Angle in (-180, 180]."""
    w = (a + 180.0) % 360.0 - 180.0
    return 180.0 if w == -180.0 else float(w)

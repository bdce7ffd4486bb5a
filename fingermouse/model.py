"""The 3-node index-finger model: quadrangle parts in a 6-D affine space.

Each phalanx (proximal, middle, distal) is a quadrangle template in
normalised coordinates ``(u, v)``: ``u`` runs along the part's axis from its
base joint (0) to its end joint (1), ``v`` across it, both in units of the
part's length at initialisation. A part's state is the affine map
``x = (a11, a12, a21, a22, tx, ty)`` taking template points to image pixels,
``p = [[a11, a12], [a21, a22]] q + (tx, ty)``; at initialisation the matrix is
the part's length times a rotation, so every state entry is in pixels and a
change of 1 in any of them moves the part's end by at most about 1 px.

Neighbouring parts share a joint: the end (u = 1) of one is the base (u = 0)
of the next, tied by a Gaussian radial-basis potential (``svmap``).
Points are ``(x, y)`` image pixels throughout.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fingermouse.geometry import JOINT_NAMES, pose_angles_deg, signed_angle_deg

PART_NAMES = ("proximal", "middle", "distal")
STATE_DIM = 6

#: (u, v) of a part's base and end joints in template coordinates
BASE_JOINT = (0.0, 0.0)
END_JOINT = (1.0, 0.0)


def joint_map(q: Sequence[float]) -> np.ndarray:
    """(2, 6) matrix J with J x = M q + t for the template point q = (u, v)."""
    u, v = q
    return np.array([[u, v, 0.0, 0.0, 1.0, 0.0], [0.0, 0.0, u, v, 0.0, 1.0]])


def apply_state(state: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Image points (..., 2) of template points q (..., 2) under state (6,)."""
    m = np.array([[state[0], state[1]], [state[2], state[3]]])
    return np.asarray(q) @ m.T + state[4:6]


def part_ends(states: np.ndarray) -> np.ndarray:
    """(n, 2, 2) image points of BASE_JOINT (0, 0) and END_JOINT (1, 0) under
    states (n, 6): the translation, and the translation plus M's first column."""
    base = states[:, 4:6]
    return np.stack([base, base + states[:, [0, 2]]], axis=1)


def state_from_segment(base: np.ndarray, end: np.ndarray) -> np.ndarray:
    """The similarity state mapping (0, 0) to ``base`` and (1, 0) to ``end``."""
    d = np.asarray(end, float) - np.asarray(base, float)
    return np.array([d[0], -d[1], d[1], d[0], base[0], base[1]], dtype=float)


@dataclass(frozen=True)
class PartTemplate:
    """A phalanx: its length at initialisation and its widths (pixels).

    The quadrangle's corners in template coordinates are
    ``(0, ±w_base / 2L)`` and ``(1, ±w_end / 2L)``.
    """

    name: str
    length: float
    base_width: float
    end_width: float

    @property
    def half_widths(self) -> tuple[float, float]:
        """Half widths at u = 0 and u = 1 in template units."""
        return self.base_width / (2 * self.length), self.end_width / (2 * self.length)

    def corners(self) -> np.ndarray:
        """(4, 2) template corners: base-left, end-left, end-right, base-right."""
        hb, he = self.half_widths
        return np.array([[0.0, -hb], [1.0, -he], [1.0, he], [0.0, hb]])


#: widths as fractions of the proximal length (measured on adult index fingers)
DEFAULT_WIDTH_RATIOS = (0.40, 0.36, 0.33, 0.30)  # at mcp, pip, dip, tip


@dataclass(frozen=True)
class FingerModel:
    """Three part templates plus the finger's flexion side.

    ``flex_sign`` is +1 when flexion turns the finger clockwise on screen
    (y down) and -1 for the mirror image; joint angles are positive in
    flexion either way.
    """

    parts: tuple[PartTemplate, PartTemplate, PartTemplate]
    flex_sign: int = 1

    @classmethod
    def from_points(
        cls,
        points: Mapping[str, Sequence[float]],
        widths: Sequence[float] | None = None,
        flex_sign: int | None = None,
    ) -> FingerModel:
        """Build the templates from the four joint points of frame 0.

        Parameters
        ----------
        points : mapping
            ``{"mcp": (x, y), "pip": ..., "dip": ..., "tip": ...}`` pixels.
        widths : sequence of 4 float, optional
            Finger widths (pixels) at mcp, pip, dip and tip, e.g. measured
            from the image; defaults to ratios of the proximal length.
        flex_sign : {+1, -1}, optional
            Defaults to the sign of the bend in ``points`` (+1 if straight).
        """
        p = points_array(points)
        lengths = np.linalg.norm(np.diff(p, axis=0), axis=1)
        if np.any(lengths < 4.0):
            raise ValueError(f"joint points too close together: segment lengths {lengths}")
        if widths is None:
            widths = [r * lengths[0] for r in DEFAULT_WIDTH_RATIOS]
        widths = [float(w) for w in widths]
        if len(widths) != 4 or min(widths) <= 0:
            raise ValueError("widths must be 4 positive values (mcp, pip, dip, tip)")
        if flex_sign is None:
            bend = signed_angle_deg(p[1] - p[0], p[2] - p[1]) + signed_angle_deg(
                p[2] - p[1], p[3] - p[2]
            )
            flex_sign = -1 if bend < -3.0 else 1
        if flex_sign not in (1, -1):
            raise ValueError("flex_sign must be +1 or -1")
        parts = tuple(
            PartTemplate(name, float(lengths[i]), widths[i], widths[i + 1])
            for i, name in enumerate(PART_NAMES)
        )
        return cls(parts, int(flex_sign))  # type: ignore[arg-type]

    # -- states <-> points ------------------------------------------------

    def joint_points_from_lengths(self) -> np.ndarray:
        """(4, 2) a straight finger along +x with the template lengths (reference pose)."""
        x = np.concatenate([[0.0], np.cumsum([p.length for p in self.parts])])
        return np.stack([x, np.zeros(4)], axis=1)

    def states_from_points(self, points: Mapping[str, Sequence[float]]) -> list[np.ndarray]:
        """One similarity state per part with its joints on the given points."""
        p = points_array(points)
        return [state_from_segment(p[i], p[i + 1]) for i in range(3)]

    def joint_points(self, states: Sequence[np.ndarray]) -> np.ndarray:
        """(4, 2) mcp, pip, dip, tip. A shared joint is the midpoint of the two
        parts' versions of it (they differ by the potentials' slack)."""
        s = np.asarray(states, dtype=float)
        base = s[:, 4:6]
        end = base + s[:, 0:4:2]  # part_ends, without the stacking
        out = np.empty((4, 2))
        out[0] = base[0]
        out[1:3] = (end[:2] + base[1:]) / 2
        out[3] = end[2]
        return out

    def angles_deg(self, joints: np.ndarray) -> tuple[float, float]:
        """``(theta1_deg, theta2_deg)`` of (4, 2) joint points."""
        return pose_angles_deg(joints, self.flex_sign)

    def quads(self, states: Sequence[np.ndarray]) -> np.ndarray:
        """(3, 4, 2) image corners of the three quadrangles."""
        return np.array(
            [apply_state(s, t.corners()) for s, t in zip(states, self.parts, strict=True)]
        )


def points_array(points: Mapping[str, Sequence[float]]) -> np.ndarray:
    """(4, 2) float array of mcp, pip, dip, tip; a clear error if malformed."""
    try:
        p = np.array([[float(points[n][0]), float(points[n][1])] for n in JOINT_NAMES])
    except (KeyError, TypeError, IndexError, ValueError) as exc:
        raise ValueError(
            f"finger points need {JOINT_NAMES} as [x, y] pairs of numbers: {exc}"
        ) from None
    if not np.all(np.isfinite(p)):
        raise ValueError("finger points must be finite")
    return p

"""Finger geometry: joint angles from joint points and the paper's key rule.

Points are ``(x, y)`` image pixels, x right, y down (DESIGN.md, "Finger
conventions"). Base to tip: ``mcp``, ``pip``, ``dip``, ``tip``.
"""

from __future__ import annotations

import math

import numpy as np

#: Paper Eq. 14: the key is down when cos(theta1) * cos(theta2) <= C_T.
KEY_THRESHOLD_COS = 0.9

JOINT_NAMES = ("mcp", "pip", "dip", "tip")


def signed_angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Signed angle from direction ``a`` to direction ``b``, in degrees.

    Parameters
    ----------
    a, b : (..., 2) array_like of float
        Directions as ``(x, y)`` image vectors.

    Returns
    -------
    (...) ndarray of float
        Angle in (-180, 180]; positive is clockwise on screen (y points down).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    cross = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    dot = a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]
    return np.degrees(np.arctan2(cross, dot))


def joint_angles_deg(
    mcp: np.ndarray, pip: np.ndarray, dip: np.ndarray, tip: np.ndarray, flex_sign: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Flexion angles ``(theta1_deg, theta2_deg)`` from the four joint points.

    ``theta2`` is the flexion at PIP (proximal to middle phalanx), ``theta1``
    the flexion at DIP (middle to distal). Both are 0 for a straight finger.

    Parameters
    ----------
    mcp, pip, dip, tip : (..., 2) array_like of float
        Joint points, ``(x, y)`` pixels.
    flex_sign : {+1, -1}
        +1 when flexion turns the finger clockwise on screen, -1 when it turns
        it counter-clockwise (mirror image: the other hand, or a finger
        bending toward the other side of the image). Flexion is positive.
    """
    mcp, pip, dip, tip = (np.asarray(p, dtype=float) for p in (mcp, pip, dip, tip))
    theta2 = flex_sign * signed_angle_deg(pip - mcp, dip - pip)
    theta1 = flex_sign * signed_angle_deg(dip - pip, tip - dip)
    return theta1, theta2


def pose_angles_deg(joints: np.ndarray, flex_sign: float = 1.0) -> tuple[float, float]:
    """:func:`joint_angles_deg` of one pose, (4, 2) joint points mcp..tip, as
    floats: the same angles in scalar arithmetic, several times faster for a
    single pose (the tracker's case, twice a frame)."""
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = np.asarray(joints, dtype=float).tolist()

    def flexion(ax: float, ay: float, bx: float, by: float) -> float:
        return flex_sign * math.degrees(math.atan2(ax * by - ay * bx, ax * bx + ay * by))

    return flexion(x2 - x1, y2 - y1, x3 - x2, y3 - y2), flexion(x1 - x0, y1 - y0, x2 - x1, y2 - y1)


def key_is_down(theta1_deg: np.ndarray, theta2_deg: np.ndarray, c_t: float = KEY_THRESHOLD_COS):
    """Paper Eq. 14: key down when ``cos(theta1) * cos(theta2) <= c_t``."""
    return np.cos(np.radians(theta1_deg)) * np.cos(np.radians(theta2_deg)) <= c_t

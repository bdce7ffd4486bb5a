"""Draw the tracked quadrangles on a frame, as in the paper's Fig. 4."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["draw_body", "PART_COLOURS"]

#: BGR per part kind; far limbs are drawn darker
PART_COLOURS: dict[str, tuple[int, int, int]] = {
    "head": (0, 255, 255),
    "torso": (0, 200, 0),
    "upper_arm": (255, 128, 0),
    "forearm": (255, 0, 255),
    "hand": (128, 0, 255),
    "thigh": (0, 128, 255),
    "shank": (0, 0, 255),
    "foot": (255, 255, 0),
}


def _colour(name: str) -> tuple[int, int, int]:
    kind = name.rsplit("_", 1)[0] if name.endswith(("_near", "_far")) else name
    c = PART_COLOURS.get(kind, (255, 255, 255))
    if name.endswith("_far"):
        c = (c[0] // 2, c[1] // 2, c[2] // 2)
    return c


def draw_body(
    frame: NDArray[np.uint8],
    names: tuple[str, ...],
    quads: NDArray[np.float64],
    joints: dict[str, NDArray[np.float64]] | None = None,
    label: str | None = None,
    lost: NDArray[np.bool_] | None = None,
) -> NDArray[np.uint8]:
    """A copy of ``frame`` (H, W, 3) BGR with each part's quadrangle (n, 4, 2)
    outlined, the joint points dotted and an optional text label; parts in
    ``lost`` (n,) are drawn dashed-thin in white."""
    out = frame.copy()
    order = np.argsort([n.endswith("_near") for n in names], kind="stable")  # far first
    for i in order:
        q = quads[i]
        if not np.all(np.isfinite(q)):
            continue
        pts = np.round(q * 16).astype(np.int32).reshape(-1, 1, 2)
        bad = lost is not None and bool(lost[i])
        cv2.polylines(
            out,
            [pts],
            True,
            (255, 255, 255) if bad else _colour(names[i]),
            1 if bad else 2,
            cv2.LINE_AA,
            shift=4,
        )
    for p in (joints or {}).values():
        if np.all(np.isfinite(p)):
            cv2.circle(
                out,
                (int(round(p[0] * 16)), int(round(p[1] * 16))),
                3 * 16,
                (255, 255, 255),
                -1,
                cv2.LINE_AA,
                shift=4,
            )
    if label:
        cv2.putText(out, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(
            out, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA
        )
    return out

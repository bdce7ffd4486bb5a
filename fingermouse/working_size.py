"""The size frames are found and tracked at: small frames are enlarged first.

The finder and the tracker have settings in pixels (the model-based search's
smallest finger, its radii, the flow's window, the ROI's margins), tuned on
frames 480 rows or more. On smaller frames they fail although the picture
holds the finger: ``cam1_test`` (720x720) resized to 400, 360 or 200
pixels square agrees with MediaPipe on 0 % of frames 16-119 (``fingermouse
track --init auto``, 3 tracker seeds: the model-based search starts on the
background at frame 3, before the hand is in view, and the track holds it
confidently); enlarged to 480 first, on 98 %, 92 % and 75 % (720x720
itself: 98 %). ``cam0_test`` loses 0.045 on average at those sizes
(docs/benchmarks.md, "Session 14: small frames"; tools/small_frames_eval.py).

So a frame whose shorter side is below :data:`MIN_WORK_SIDE` is enlarged
(bilinear) to that size before the finder and the tracker see it, and the
results are given back in the input's pixels. Frames of 480 rows or more
(every generated scene, the real clips but one) are untouched.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import cv2
import numpy as np

from fingermouse.geometry import JOINT_NAMES

#: frames whose shorter side is below this are enlarged to it
MIN_WORK_SIDE = 480


@dataclasses.dataclass(frozen=True)
class WorkingSize:
    """The working size of a stream of frames ``(width, height)`` and back."""

    width: int
    height: int
    #: the working frame's width and height
    work_width: int
    work_height: int

    @classmethod
    def for_frame(cls, shape: tuple[int, ...]) -> WorkingSize:
        """The working size for frames of ``shape`` ``(height, width, ...)``."""
        height, width = int(shape[0]), int(shape[1])
        short = min(width, height)
        if short <= 0 or short >= MIN_WORK_SIDE:
            return cls(width, height, width, height)
        k = MIN_WORK_SIDE / short
        return cls(width, height, round(width * k), round(height * k))

    @property
    def enlarged(self) -> bool:
        return (self.work_width, self.work_height) != (self.width, self.height)

    @property
    def scale(self) -> np.ndarray:
        """Working pixels per input pixel, ``(x, y)``."""
        return np.array([self.work_width / self.width, self.work_height / self.height])

    def frame(self, frame: np.ndarray) -> np.ndarray:
        """``frame`` at the working size (itself when not enlarged)."""
        if not self.enlarged:
            return frame
        if frame.shape[:2] != (self.height, self.width):
            raise ValueError(
                f"frame is {frame.shape[1]}x{frame.shape[0]}, the stream's "
                f"{self.width}x{self.height}"
            )
        size = (self.work_width, self.work_height)
        return cv2.resize(frame, size, interpolation=cv2.INTER_LINEAR)

    def to_input(self, points: np.ndarray) -> np.ndarray:
        """Working pixels (..., 2) -> input pixels."""
        return np.asarray(points, float) / self.scale if self.enlarged else points

    def state(self, state: Any) -> Any:
        """A :class:`~fingermouse.tracker.FingerState` in input pixels."""
        if not self.enlarged:
            return state
        return dataclasses.replace(state, points=self.to_input(state.points))

    def pose(self, pose: Mapping[str, Any]) -> dict[str, Any]:
        """An initial pose (INIT.json's joints in input pixels) in working pixels."""
        out = dict(pose)
        if self.enlarged:
            for name in JOINT_NAMES:
                if name in out and out[name] is not None:
                    out[name] = (np.asarray(out[name], float) * self.scale).tolist()
        return out

"""Small finders for tests/test_finger_remote_finder.py, made in the child
process of a ``fingermouse.doubt.RemoteFinder`` (not a test module)."""

from __future__ import annotations

import os

import numpy as np


class Counter:
    """Answers (calls so far, the frame's mean); ``reset`` starts again."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, frame: np.ndarray) -> tuple[int, float]:
        self.calls += 1
        if frame.shape[0] == 13:
            raise ValueError("a frame 13 rows high")
        return self.calls, float(frame.mean())

    def reset(self) -> None:
        self.calls = 0


def broken() -> Counter:
    raise ImportError("this finder cannot be made")


class Policy:
    """Answers the scheduling policy of the thread it is called on."""

    def __call__(self, frame: np.ndarray) -> int:
        return os.sched_getscheduler(0)

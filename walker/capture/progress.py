"""Progress, wall and CPU time of the walker capture's stages: a bar on a terminal, or a
callback (:mod:`walker.capture`)."""

from __future__ import annotations

import time
from collections.abc import Callable

from walker.figures import ProgressBar

__all__ = ["STAGES", "ProgressCallback", "PROGRESS_REPORTS_PER_STAGE"]

#: The capture's stages, in order: the ``stage_name`` values given to a progress callback.
STAGES = (
    "read",
    "stabilisation",
    "detection",
    "pursuit",
    "model choice",
    "recognition",
    "tracking",
    "textures",
    "figures",
    "overlay",
    "resynthesis",
)
#: ``progress(stage_name, frames_done, frames_total)``: see :func:`capture`.
ProgressCallback = Callable[[str, int, int], None]
#: A callback hears from a stage that loops over the frames about this many times.
PROGRESS_REPORTS_PER_STAGE = 20


class _Stages:
    """Wall and CPU time per stage, and progress: a bar (drawn only on a terminal) or a callback.

    The bar counts ``frames x stages`` steps: each stage is worth one pass over
    the frames, advanced per frame where a stage loops over frames itself. A
    callback hears ``(stage, 0, n)`` when a stage begins, ``(stage, k, n)``
    about :data:`PROGRESS_REPORTS_PER_STAGE` times while a stage loops over
    the frames (:meth:`tick`, or :meth:`within` for work counted in other
    units), and ``(stage, n, n)`` when it ends.
    """

    NAMES = STAGES

    def __init__(self, n_frames: int, progress: bool | ProgressCallback) -> None:
        self.n = max(int(n_frames), 1)
        total = self.n * len(self.NAMES)
        self.callback: ProgressCallback | None = progress if callable(progress) else None
        self.bar = (
            ProgressBar(total, label="capture") if progress and self.callback is None else None
        )
        self.seconds: dict[str, float] = {}
        #: CPU time of the process per stage (``time.process_time``: all its threads).
        self.cpu_seconds: dict[str, float] = {}
        self.current: str | None = None
        self._ticks = 0
        self._reported = 0
        self._t = time.perf_counter()
        self._c = time.process_time()

    def set_frames(self, n_frames: int) -> None:
        """The number of frames, once known (the file's frame count is an estimate)."""
        self.n = max(int(n_frames), 1)
        if self.bar is not None:
            self.bar.total = self.n * len(self.NAMES)

    def _report(self, done: int) -> None:
        if self.callback is not None and self.current is not None:
            self._reported = done
            self.callback(self.current, int(done), int(self.n))

    def begin(self, name: str) -> None:
        """End the current stage and start ``name``."""
        self.end()
        self.current, self._ticks, self._t = name, 0, time.perf_counter()
        self._c = time.process_time()
        if self.bar is not None:
            self.bar.label = f"capture: {name}"
            self.bar.update(0)
        self._report(0)

    def tick(self, n: int = 1) -> None:
        """``n`` frames of the current stage done."""
        self._ticks += n
        if self.bar is not None:
            self.bar.update(n)
        step = max(self.n // PROGRESS_REPORTS_PER_STAGE, 1)
        if self._ticks - self._reported >= step and self._ticks < self.n:
            self._report(self._ticks)

    def within(self, done: int, total: int) -> None:
        """``done`` of ``total`` units of the current stage's work done (e.g. the
        passes of the limb tracker); reported as that fraction of the frames,
        never going back within a stage."""
        k = min(int(self.n * done / max(total, 1)), self.n)
        if k > self._ticks:
            self.tick(k - self._ticks)

    def end(self) -> None:
        if self.current is None:
            return
        self.seconds[self.current] = self.seconds.get(self.current, 0.0) + (
            time.perf_counter() - self._t
        )
        self.cpu_seconds[self.current] = self.cpu_seconds.get(self.current, 0.0) + (
            time.process_time() - self._c
        )
        if self.bar is not None and self._ticks < self.n:
            self.bar.update(self.n - self._ticks)
        self._report(self.n)
        self.current = None

    def close(self) -> None:
        self.end()
        if self.bar is not None:
            self.bar.close()

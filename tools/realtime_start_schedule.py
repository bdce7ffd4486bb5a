"""When does the real-time worker's start-up search find the finger, by the search's pace?

::

    python tools/realtime_start_schedule.py [--clip cam0_test cam1_test] [--lag 1 6] [--run 1 4]

A real-time worker (``services.worker_start.BackgroundStart``) calls the
finger finder while frames keep coming: a call that lasts ``lag`` frames
(about 175 ms of CPU on ``cam1_test``, 6 frames at 30 fps on an idle core)
sees one frame in ``lag``. This replays a clip through ``BackgroundStart``
with the worker's finder (``fingermouse.autoinit.auto_finder``: the learned
detector and its fallback) on a fixed schedule: after each call that finds
nothing, ``lag`` more frames arrive before the search goes on, whatever this
machine's speed. ``--run 1`` is the schedule before session 14 (every call on
the newest frame), ``--run 4`` the default (runs of 4 consecutive frames).
Prints the frame the start is made on, or ``-`` within the clip's first
``--frames`` frames.
"""

from __future__ import annotations

import argparse
import sys
import threading
from itertools import islice
from pathlib import Path
from types import SimpleNamespace

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fingermouse import real_eval  # noqa: E402
from fingermouse.autoinit import auto_finder  # noqa: E402
from fingermouse.video import read_frames, video_info  # noqa: E402
from services.worker_start import BackgroundStart  # noqa: E402


def first_start(frames: list, fps: float, lag: int, run: int) -> tuple[int | None, int]:
    """(frame of the start or None, calls made) on the fixed schedule."""
    finder = auto_finder()
    want, got = threading.Semaphore(0), threading.Semaphore(0)
    calls = [0]

    def search(frame, header):
        calls[0] += 1
        det = finder(frame)
        if det is not None:
            return ("started", det, header)
        for _ in range(lag):
            want.release()
            if not got.acquire(timeout=120):
                break
        return None

    def head(i: int) -> SimpleNamespace:
        return SimpleNamespace(seq=i, frame=i, t=i / fps)

    start = BackgroundStart(search, run=run)
    outcome, i = start.step(frames[0], head(0)), 1
    while outcome is None and i < len(frames):
        if want.acquire(timeout=0.05):
            start.step(frames[i], head(i))
            i += 1
            got.release()
        elif start._done:
            outcome = start.step(frames[i], head(i))
            i += 1
    if outcome is None:
        start.cancel()
        return None, calls[0]
    return int(outcome[2].frame), calls[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clip", nargs="+", default=["cam0_test", "cam1_test"])
    ap.add_argument("--lag", nargs="+", type=int, default=[1, 3, 6, 9, 12])
    ap.add_argument("--run", nargs="+", type=int, default=[1, 4])
    ap.add_argument("--frames", type=int, default=210)
    args = ap.parse_args(argv)
    for clip in args.clip:
        path = real_eval.FOOTAGE / real_eval.CLIPS[clip]
        fps = video_info(path)[0]
        frames = [frame for _, _, frame in islice(read_frames(path), args.frames)]
        for run in args.run:
            for lag in args.lag:
                at, calls = first_start(frames, fps, lag, run)
                print(
                    f"{clip} run {run} lag {lag:2d}: start at frame "
                    f"{'-' if at is None else at} ({calls} calls)",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())

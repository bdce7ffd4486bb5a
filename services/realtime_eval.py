"""The real-time service on the real desk clips, scored against MediaPipe.

::

    python -m services.realtime_eval [--clip cam0_test cam1_test] [--runs 2] [--code DIR]

What a user gets from ``fingermouse serve --source VIDEO`` with no INIT.json:
for every clip, the real processes ``python -m services.source VIDEO`` (the
file replayed at its recorded rate, ``newest`` frames) and ``python -m
services.tracker_worker --init auto``, and this process subscribed to the
``finger`` events. Offline (``fingermouse eval --real``) every frame is
tracked; here the start-up search is slower than the frames, frames come
while it runs, and only the finger events the worker publishes count.

Scores, per run, over the desk clips' frames 16-210 with a MediaPipe hand
(``fingermouse.real_eval``: PIP and tip within 0.35 proximal lengths of
MediaPipe's landmarks 6 and 8, a reference, not the truth):

* ``agree``: the fraction of those frames with a published finger that agrees
  (a frame skipped or published without a finger is a miss);
* ``agree_published``: the same over the frames published;
* ``first``: the frame of the first finger event, and ``events`` their number.

``--code DIR`` runs the processes of another checkout (``PYTHONPATH=DIR``,
e.g. a ``git worktree`` of an earlier commit) against this one's scoring, for
an A/B in the same minutes. The machine's load changes these figures (the
search's pace is the machine's): report it with them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import zmq

from fingermouse import real_eval
from services import bus
from services.serve import stop_children

#: the clips scored (the desk clips of fingermouse.real_eval)
DESK_CLIPS = ("cam0_test", "cam1_test")
#: seconds allowed for the processes to start before the clip, and after it
STARTUP_S, TAIL_S = 30.0, 5.0


@dataclass
class Published:
    """A finger event's frame and joint points (NaN where it has none)."""

    frame: int
    points: np.ndarray

    @classmethod
    def from_event(cls, event: dict[str, Any]) -> Published:
        joints = [event.get(k) for k in ("mcp", "pip", "dip", "tip")]
        points = np.array([p if p is not None else [np.nan, np.nan] for p in joints], float)
        return cls(int(event["frame"]), points)


@dataclass
class RunScore:
    clip: str
    events: int
    first: int | None
    agree: float
    agree_published: float
    frames: int

    def line(self) -> str:
        first = "-" if self.first is None else str(self.first)
        return (
            f"{self.clip}: {self.events} finger events, the first at frame {first}; "
            f"agree {self.agree:.3f} of {self.frames} frames "
            f"(over the frames published: {self.agree_published:.3f})"
        )


def score(clip: str, published: list[Published], ref: dict[int, Any]) -> RunScore:
    """Agreement with MediaPipe over frames 16-210 (see the module doc)."""
    lo, hi = real_eval.DESK_FRAMES
    frames = sum(1 for f in range(lo, hi + 1) if ref.get(f))
    desk = real_eval.score_desk(published, ref)  # type: ignore[arg-type]  # (frame, points)
    agreeing = desk.agree * desk.frames if desk.frames else 0.0
    return RunScore(
        clip,
        len(published),
        published[0].frame if published else None,
        agreeing / frames if frames else float("nan"),
        desk.agree,
        frames,
    )


def run_clip(video: Path, code: Path | None = None) -> list[Published]:
    """Replay ``video`` through a source and an ``--init auto`` worker; the finger events."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    if code is not None:
        env["PYTHONPATH"] = str(code)
    workdir = Path(tempfile.mkdtemp(prefix="fm-rt-"))
    frames_ep, events_ep = f"ipc://{workdir}/frames", f"ipc://{workdir}/events"
    run = [sys.executable, "-m"]
    ctx = zmq.Context()
    sub = bus.make_event_subscriber(ctx, events_ep, ["finger", "status"])
    procs: list[subprocess.Popen[bytes]] = []
    out: list[Published] = []
    try:
        log = (workdir / "procs.log").open("wb")
        cwd = str(code) if code is not None else None
        procs.append(subprocess.Popen(
            [*run, "services.tracker_worker", "--frames", frames_ep, "--events", events_ep,
             "--mode", "newest", "--init", "auto", "--wait-subscriber", "30",
             "--exit-with-parent"], stdout=log, stderr=log, env=env, cwd=cwd,
        ))  # fmt: skip
        procs.append(subprocess.Popen(
            [*run, "services.source", str(video), "--frames", frames_ep, "--mode", "newest",
             "--wait", str(STARTUP_S), "--exit-with-parent"],
            stdout=log, stderr=log, env=env, cwd=cwd,
        ))  # fmt: skip
        cap = cv2.VideoCapture(str(video))
        seconds = cap.get(cv2.CAP_PROP_FRAME_COUNT) / max(cap.get(cv2.CAP_PROP_FPS), 1.0)
        cap.release()
        deadline = time.monotonic() + STARTUP_S + seconds + TAIL_S
        while time.monotonic() < deadline:
            if not sub.poll(100, zmq.POLLIN):
                if procs[0].poll() is not None:
                    break
                continue
            topic, payload = sub.recv_multipart()
            event = json.loads(payload)
            if topic == b"finger":
                out.append(Published.from_event(event))
            elif event.get("state") == "ended":
                break
        log.close()
        if not out:  # say why: the processes' last words
            tail = (workdir / "procs.log").read_text(errors="replace").strip().splitlines()[-5:]
            print(f"{video.name}: no finger event; the processes said: {' | '.join(tail)}")
    finally:
        sub.close(linger=0)
        ctx.term()
        stop_children(procs, 3.0)
        for f in workdir.iterdir():
            f.unlink()
        workdir.rmdir()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m services.realtime_eval",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    ap.add_argument("--clip", nargs="+", default=list(DESK_CLIPS), choices=DESK_CLIPS)
    ap.add_argument("--runs", type=int, default=1, help="runs per clip (default 1)")
    ap.add_argument("--footage", type=Path, default=real_eval.FOOTAGE)
    ap.add_argument("--code", type=Path, help="run another checkout's processes (PYTHONPATH)")
    args = ap.parse_args(argv)
    measured = 0
    for clip in args.clip:
        video = args.footage / real_eval.CLIPS[clip]
        if not video.is_file():
            print(f"{clip}: skipped: {video} not found")
            continue
        ref = real_eval.load_reference(clip)
        for _ in range(max(1, args.runs)):
            load = os.getloadavg()[0]
            print(f"{score(clip, run_clip(video, args.code), ref).line()} (load {load:.1f})")
            measured += 1
    return 0 if measured else 1


if __name__ == "__main__":
    sys.exit(main())

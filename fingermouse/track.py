"""``fingermouse track VIDEO``: track the index finger through a video file.

Writes one JSON object per input frame (the TRACK.jsonl contract of
DESIGN.md) to ``--out`` (default: standard output) and optionally an overlay
video, and with ``--events EVENTS.jsonl`` the mouse events of the gesture
layer (``docs/gestures.md``: down, up, click, double_click, drag_start,
drag_end, cursor, lost, found), one JSON object per line in time order.
``--init auto`` (the default) finds the finger by itself
(``fingermouse.autoinit``); until it is found, rows carry ``null`` points and
angles and confidence 0. ``--init INIT.json`` gives frame 0's joint points
``{"mcp": [x, y], "pip": ..., "dip": ..., "tip": ...}`` (an optional
``"flex_sign": 1 | -1`` says which way the finger bends).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from fingermouse.autoinit import Detection, auto_finder, find_finger
from fingermouse.gestures import make_finger_mouse
from fingermouse.overlay import draw_overlay
from fingermouse.params import CONFIDENT_SCORE
from fingermouse.tracker import METHODS, FingerState, FingerTracker, TrackerParams
from fingermouse.video import VideoError, VideoWriter, read_frames, video_info
from fingermouse.working_size import WorkingSize

#: the former name of ``fingermouse.params.CONFIDENT_SCORE`` (the same constant)
AUTO_MIN_SCORE = CONFIDENT_SCORE


class InitError(ValueError):
    """An initial pose that cannot be used."""


def load_init(path: str | Path) -> dict[str, Any]:
    """Read INIT.json; a clear :class:`InitError` when it is missing or malformed."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InitError(f"{path}: no such init file") from None
    except json.JSONDecodeError as exc:
        raise InitError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InitError(f"{path}: expected an object with mcp, pip, dip, tip")
    return data


def confident_finder(frame: np.ndarray) -> Detection | None:
    """``find_finger`` keeping only confident detections (score >= ``CONFIDENT_SCORE``):
    below it a detection neither starts nor restarts tracking."""
    found = find_finger(frame)
    return found if found is not None and found.score >= CONFIDENT_SCORE else None


def track_video(
    video: str | Path,
    init: dict[str, Any] | None,
    params: TrackerParams | None = None,
    overlay: str | Path | None = None,
    refind: bool = True,
) -> Iterator[FingerState]:
    """Yield the finger state of every frame of ``video``.

    ``init`` is frame 0's pose, or None to find the finger by itself
    (``fingermouse.autoinit``): frames before it is found yield
    :meth:`FingerState.not_found`. With ``refind`` the detector also finds the
    finger again after the tracker has lost it.
    """
    fps, _, _, _ = video_info(video)
    finder = auto_finder()  # the learned detector first, find_finger as the fallback
    tracker = FingerTracker(params, detector=finder if refind else None)
    writer = VideoWriter(overlay, fps) if overlay else None
    started = False
    size: WorkingSize | None = None  # small frames are enlarged (fingermouse.working_size)
    try:
        for i, t, shown in read_frames(video):
            if size is None:
                size = WorkingSize.for_frame(shown.shape)
            frame = size.frame(shown)
            if not started:
                pose: dict[str, Any] | None = None if init is None else size.pose(init)
                if init is None:
                    found = finder(frame)
                    pose = found.to_init() if found is not None else None
                if pose is None:
                    state = FingerState.not_found(i, t)
                else:
                    try:
                        state = tracker.initialize(
                            frame,
                            pose,
                            pose.get("flex_sign"),
                            frame_index=i,
                            t=t,
                            key_armed=init is not None,
                        )
                    except ValueError as exc:
                        raise InitError(f"initial pose: {exc}") from None
                    started = True
            else:
                state = tracker.update(frame, t)
            state = size.state(state)
            if writer is not None:
                quads = size.to_input(tracker.model.quads(tracker.states)) if started else None
                writer.write(draw_overlay(shown, state, quads) if started else shown)
            yield state
    finally:
        if writer is not None:
            writer.close()


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("video", metavar="VIDEO", help="input video file")
    parser.add_argument(
        "--init",
        default="auto",
        metavar="auto|INIT.json",
        help="initial joint points of frame 0 (default: auto)",
    )
    parser.add_argument("--method", choices=METHODS, default="svmap")
    parser.add_argument("--samples", type=int, default=50, help="samples per part (default 50)")
    parser.add_argument("--out", metavar="TRACK.jsonl", help="output JSONL (default: stdout)")
    parser.add_argument("--overlay", metavar="OUT.mp4", help="write an overlay video")
    parser.add_argument(
        "--events",
        metavar="EVENTS.jsonl",
        help="also write the mouse events (clicks, drags, cursor, lost/found)",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")


def _temp_for(path: str) -> Path:
    """A temporary name beside ``path`` with its extension (the overlay's
    container is chosen by it), renamed into place at the end."""
    p = Path(path)
    return p.with_name(f".{p.stem}.partial-{os.getpid()}{p.suffix}")


def run_cli(args: argparse.Namespace) -> int:
    if args.samples < 2:
        print("fingermouse track: --samples must be at least 2", file=sys.stderr)
        return 2
    params = TrackerParams(method=args.method, n_samples=args.samples, seed=args.seed)
    # the inputs first, and never an output onto an input: results go to
    # temporary files renamed into place at the end (issue 15), so a failed run
    # leaves the previous results as they were
    named = {"--out": args.out, "--events": args.events, "--overlay": args.overlay}
    for flag, path in named.items():
        if path is not None and Path(path).resolve() == Path(args.video).resolve():
            print(f"fingermouse track: {flag} {path} is the input video", file=sys.stderr)
            return 2
    try:
        init = None if args.init == "auto" else load_init(args.init)
        declared = video_info(args.video)[1]
    except (VideoError, InitError) as exc:
        print(f"fingermouse track: {exc}", file=sys.stderr)
        return 1
    temps = {flag: _temp_for(path) for flag, path in named.items() if path is not None}
    out: TextIO = open(temps["--out"], "w") if args.out else sys.stdout  # noqa: SIM115
    events: TextIO | None = open(temps["--events"], "w") if args.events else None  # noqa: SIM115
    mouse = make_finger_mouse() if events is not None else None
    done = False
    n = 0
    try:
        overlay = str(temps["--overlay"]) if args.overlay else None
        for state in track_video(args.video, init, params, overlay):
            out.write(json.dumps(state.to_json()) + "\n")
            n += 1
            # no events before the finger has been found at all
            if mouse is not None and events is not None and np.isfinite(state.theta1_deg):
                for event in mouse.update(state):
                    events.write(json.dumps(event.to_json()) + "\n")
        done = True
    except (VideoError, InitError) as exc:
        print(f"fingermouse track: {exc}", file=sys.stderr)
        return 1
    finally:
        if out is not sys.stdout:
            out.close()
        if events is not None:
            events.close()
        for flag, tmp in temps.items():
            if done:
                os.replace(tmp, named[flag])
            else:
                tmp.unlink(missing_ok=True)
    if declared > 0 and n < declared - 1:
        print(
            f"fingermouse track: {args.video}: read {n} of the {declared} frames the file "
            "declares; it is probably truncated (the results cover those frames)",
            file=sys.stderr,
        )
        return 1
    return 0

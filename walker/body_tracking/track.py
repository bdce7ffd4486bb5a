"""``walker track-body VIDEO``: full-body tracking by SV-MAP (or MFMC, MiCT).

Writes one JSON object per input frame to ``--out`` (default: standard
output)::

    {"frame": 12, "t": 0.4,
     "parts": {"torso": {"corners": [[x, y] x 4], "joints": [[x, y], [x, y]],
                         "confidence": 0.9}, ...},
     "joints": {"hip": [x, y], "neck": [x, y], ...},
     "torso": [u, v],
     "angles_deg": {"torso": 3.1, "head": -2.0, "hip_near": 12.5, ...},
     "confidence": 0.87}

``torso`` (the torso centre) and the 12 sagittal ``angles_deg`` are the 14
degrees of freedom of the walker's conventions (DESIGN.md, "Walker
conventions"; ``ankle_*`` are null unless the feet are tracked, ``--parts
12``). Frames before the start (``--init auto`` starts at the first frame
where the walker pipeline detects the walker) have null ``parts``, ``joints``,
``torso`` and ``angles_deg`` and confidence 0, and so have, with ``--init
auto``, the frames outside the walker's passes (she has left the view; each
pass is started on its own, :func:`track_passes`). ``--overlay OUT.mp4`` draws
every part's quadrangle (the paper's Fig. 4).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, TextIO

import cv2
import numpy as np
from numpy.typing import NDArray

from walker.body_tracking.init import BodyInit, auto_init, load_init
from walker.body_tracking.overlay import draw_body
from walker.body_tracking.tracker import METHODS, BodyState, BodyTracker, TrackerParams

__all__ = [
    "AUTO_HANG_LIMIT",
    "read_video",
    "track_frames",
    "track_passes",
    "add_cli_arguments",
    "params_from_args",
    "run_cli",
]


def read_video(
    path: str | Path, max_height: int | None = None
) -> tuple[list[NDArray[np.uint8]], float, float]:
    """All frames (BGR uint8), the frame rate and the scale from the returned
    frames to the original (frames taller than ``max_height`` rows are
    downscaled to it)."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise OSError(f"{path}: cannot open the video")
    fps = float(cap.get(cv2.CAP_PROP_FPS)) or 30.0
    h0 = float(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        f = f if f.ndim == 3 else cv2.cvtColor(f, cv2.COLOR_GRAY2BGR)
        if max_height and f.shape[0] > max_height:
            s = max_height / f.shape[0]
            f = cv2.resize(f, (round(f.shape[1] * s), max_height), interpolation=cv2.INTER_AREA)
        frames.append(f)
    cap.release()
    if not frames:
        raise OSError(f"{path}: no frames")
    if not h0 > 0:
        h0 = float(frames[0].shape[0])
    return frames, fps, h0 / frames[0].shape[0]


def _null_record(i: int, t: float) -> dict[str, Any]:
    return {
        "frame": i,
        "t": round(t, 6),
        "parts": None,
        "joints": None,
        "torso": None,
        "angles_deg": None,
        "confidence": 0.0,
    }


def track_frames(
    frames: list[NDArray[np.uint8]],
    init: BodyInit,
    params: TrackerParams,
    rng: np.random.Generator,
    fps: float = 30.0,
    scale: float = 1.0,
) -> tuple[list[dict[str, Any]], list[BodyState | None], BodyTracker]:
    """Track from ``init.frame`` to the end; one record per frame (null before),
    points times ``scale``."""
    tracker = BodyTracker(params, rng)
    records: list[dict[str, Any]] = []
    states: list[BodyState | None] = []
    for i in range(min(init.frame, len(frames))):
        records.append(_null_record(i, i / fps))
        states.append(None)
    for i in range(init.frame, len(frames)):
        if i == init.frame:
            st = tracker.initialize(frames[i], init.joints, init.direction, init.body_height)
        else:
            st = tracker.update(frames[i])
        st.frame = i
        records.append(st.to_json(tracker.names, i / fps, scale))
        states.append(st)
    return records, states, tracker


def track_passes(
    frames: list[NDArray[np.uint8]],
    passes: list[tuple[int, int, int]],
    params: TrackerParams,
    rng: np.random.Generator,
    fps: float = 30.0,
    scale: float = 1.0,
    first: BodyInit | None = None,
) -> tuple[list[dict[str, Any]], list[BodyState | None], BodyTracker, list[BodyInit]]:
    """``--init auto`` over the walker's ``passes`` (``walker.capture.walker_passes``):
    each pass started on its own (:func:`auto_init`; the first as on the whole
    clip, a later one on its own frames, left null where the pipeline finds no
    start in them) and tracked to its last frame; frames outside every pass
    (nobody there: she has left the view) are null. ``first``: the first
    pass's start when it is already known (``auto_init(frames)``)."""
    n = len(frames)
    records = [_null_record(i, i / fps) for i in range(n)]
    states: list[BodyState | None] = [None] * n
    tracker = BodyTracker(params, rng)
    inits: list[BodyInit] = []
    for k, (a, b, _) in enumerate(passes):
        if k == 0:
            init = first if first is not None else auto_init(frames, fps)
        else:
            try:
                init = auto_init(frames[a : b + 1], fps)
            except (ValueError, RuntimeError):  # (CaptureError) no start in it: left null
                continue
            init = replace(init, frame=init.frame + a)
        if init.frame > b:
            continue
        recs, sts, tracker = track_frames(frames[: b + 1], init, params, rng, fps, scale)
        records[init.frame : b + 1] = recs[init.frame :]
        states[init.frame : b + 1] = sts[init.frame :]
        inits.append(init)
    return records, states, tracker, inits


#: ``--init auto``'s limb search keeps arms and thighs within this of straight
#: down (deg): the automatic start needs a walker (the pipeline's detection
#: requires travel), and a walk swings them within about 40 deg (the
#: capture's ``CAPTURE_HANG_LIMIT``). On the Sports2D walker the full circle
#: threw the far arm forward and the far leg onto the fence (docs/benchmarks.md)
AUTO_HANG_LIMIT = 60.0


def _hang_limit(text: str) -> float | str:
    if text.strip().lower() == "none":
        return "none"
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError("the hang limit must be > 0 degrees or 'none'")
    return value


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("video", help="input video file")
    parser.add_argument("--method", choices=METHODS, default="svmap")
    parser.add_argument(
        "--init",
        default="auto",
        help="'auto' (walker detection + posture recognition) or INIT.json",
    )
    parser.add_argument("--samples", type=int, default=50, help="samples per part (default 50)")
    parser.add_argument("--parts", type=int, choices=(6, 10, 12, 14), default=10)
    parser.add_argument("--out", default=None, help="TRACK.jsonl (default: standard output)")
    parser.add_argument("--overlay", default=None, help="write the quadrangles over the video")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the inference")
    parser.add_argument(
        "--no-refind",
        action="store_true",
        help="no wide search for a lost limb after each step (docs/body_tracking.md)",
    )
    parser.add_argument(
        "--hang-limit",
        type=_hang_limit,
        default=None,
        metavar="DEG",
        help="the limb search keeps arms and thighs within DEG of straight down; 'none': "
        f"the full circle (default: {AUTO_HANG_LIMIT:g} with --init auto, which starts only on "
        "a walker, else the full circle)",
    )
    parser.add_argument(
        "--max-height",
        type=int,
        default=540,
        help="track on frames downscaled to this height (output in original pixels; default 540)",
    )


def params_from_args(args: argparse.Namespace) -> TrackerParams:
    """The tracker's settings for the command's arguments (the hang limit:
    ``AUTO_HANG_LIMIT`` with ``--init auto`` unless ``--hang-limit`` says)."""
    params = TrackerParams(method=args.method, n_samples=args.samples, n_parts=args.parts)
    if args.no_refind:
        return replace(params, refind=None)
    limit = args.hang_limit
    if limit is None and args.init == "auto":
        limit = AUTO_HANG_LIMIT
    if limit is None or params.refind is None:
        return params
    limit = None if limit == "none" else float(limit)
    return replace(params, refind=replace(params.refind, hang_limit=limit))


def run_cli(args: argparse.Namespace) -> int:
    try:
        frames, fps, scale = read_video(args.video, args.max_height)
    except OSError as exc:
        print(f"walker track-body: {exc}", file=sys.stderr)
        return 2
    passes = None
    try:
        if args.init == "auto":
            from walker.capture import CaptureError, walker_passes

            try:
                passes = walker_passes(frames)
            except CaptureError as exc:
                raise ValueError(str(exc)) from exc
        init = auto_init(frames, fps) if args.init == "auto" else load_init(args.init)
        if args.init != "auto" and scale != 1.0:  # INIT.json is in original pixels
            init = replace(
                init,
                joints={k: v / scale for k, v in init.joints.items()},
                body_height=None if init.body_height is None else init.body_height / scale,
            )
    except (OSError, ValueError, RuntimeError) as exc:
        print(f"walker track-body: no start pose: {exc}", file=sys.stderr)
        return 2
    params = params_from_args(args)
    t0 = time.perf_counter()
    try:
        rng = np.random.default_rng(args.seed)
        if passes is None:
            records, states, tracker = track_frames(frames, init, params, rng, fps, scale)
        else:
            records, states, tracker, _ = track_passes(
                frames, passes, params, rng, fps, scale, first=init
            )
    except ValueError as exc:
        print(f"walker track-body: {exc}", file=sys.stderr)
        return 2
    seconds = time.perf_counter() - t0
    out: TextIO = open(args.out, "w") if args.out else sys.stdout  # noqa: SIM115
    try:
        for r in records:
            out.write(json.dumps(r) + "\n")
    finally:
        if args.out:
            out.close()
    if args.overlay:
        h, w = frames[0].shape[:2]
        writer = cv2.VideoWriter(args.overlay, cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        for i, f in enumerate(frames):
            st = states[i]
            if st is None:
                writer.write(f)
                continue
            label = f"{args.method} frame {i} conf {st.confidence:.2f}"
            writer.write(
                draw_body(f, tracker.names, st.quads, st.joints, label, st.part_confidence < 0.05)
            )
        writer.release()
    n = sum(st is not None for st in states)
    print(
        f"walker track-body: {n} frames tracked from frame {init.frame} ({init.source}) "
        f"in {seconds:.1f} s ({n / max(seconds, 1e-9):.1f} fps)",
        file=sys.stderr,
    )
    return 0

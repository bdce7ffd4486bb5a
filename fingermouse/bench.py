"""``fingermouse bench``: frames per second of the finger tracker.

Two figures on a generated 640x480 clip (50 samples, 6 annealing steps,
single thread): the tracker alone (feature maps + inference, frames already
in memory) and the tracker with video decoding (reading the mp4 through
OpenCV). Each is the median over the frames of the per-frame wall time,
after ``--warmup`` frames tracked untimed.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from fingermouse import synth
from fingermouse.geometry import JOINT_NAMES
from fingermouse.tracker import FingerTracker, TrackerParams
from fingermouse.video import read_frames


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frames", type=int, default=300, help="frames to time (default 300)")
    parser.add_argument("--scene", default="plain", choices=sorted(synth.STANDARD_SCENES))
    parser.add_argument("--samples", type=int, default=50)
    parser.add_argument(
        "--warmup",
        type=int,
        default=30,
        help="frames tracked untimed first (kernels loaded, caches warm; default 30)",
    )


def run_cli(args: argparse.Namespace) -> int:
    cv2.setNumThreads(1)
    spec = synth.quick_scene(args.scene, n_frames=args.frames + 1)
    truth = synth.generate_truth(spec)
    with tempfile.TemporaryDirectory() as tmp:
        video = synth.write_scene(spec, Path(tmp))
        frames = [f for _, _, f in read_frames(video)]
        first = truth[0]
        init = {k: first[k] for k in JOINT_NAMES}
        params = TrackerParams(n_samples=args.samples)

        # one-time costs (numba loading its cached kernels, cold caches) out of the figures
        warm = FingerTracker(params)
        warm.initialize(frames[0], init, first.get("flex_sign"))
        for i, frame in enumerate(frames[1 : 1 + max(args.warmup, 0)], start=1):
            warm.update(frame, i / spec.fps)

        tracker = FingerTracker(params)
        tracker.initialize(frames[0], init, first.get("flex_sign"))
        alone = []
        for i, frame in enumerate(frames[1:], start=1):
            t0 = time.perf_counter()
            tracker.update(frame, i / spec.fps)
            alone.append(time.perf_counter() - t0)

        tracker = FingerTracker(params)
        with_decode = []
        reader = read_frames(video)
        _, _, frame0 = next(reader)
        tracker.initialize(frame0, init, first.get("flex_sign"))
        while True:
            t0 = time.perf_counter()
            try:
                i, t, frame = next(reader)
            except StopIteration:
                break
            tracker.update(frame, t)
            with_decode.append(time.perf_counter() - t0)
    med_a, med_d = float(np.median(alone)), float(np.median(with_decode))
    print(
        f"frames={len(alone)} size={spec.width}x{spec.height} samples={args.samples} "
        f"steps={params.engine.steps}"
    )
    print(f"tracker_alone_fps={1 / med_a:.1f} (median {1e3 * med_a:.2f} ms/frame)")
    print(f"with_decoding_fps={1 / med_d:.1f} (median {1e3 * med_d:.2f} ms/frame)")
    return 0

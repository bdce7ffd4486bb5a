"""Speed of the body tracker: ``python -m walker.body_tracking.bench``.

Tracks a rendered 640x480 walking clip (from its true first-frame joints) on
one thread (OpenCV and numba pinned to one) and prints frames per second per
method for 10 parts, then the cost per part for 6, 10 and 14 parts (SV-MAP,
50 samples, 6 annealing steps) and its spread (largest / smallest). The time
is the whole :meth:`BodyTracker.update`: feature maps, depth map, inference,
outputs, the limb re-finding; rendering is not timed. ``--warmup`` frames
run first, untimed (numba compiles or loads its cache then). With
``--repeats R`` every configuration is timed R times, the configurations
interleaved, and the least CPU time per frame is kept (other processes on a
shared host inflate a process's CPU time through the caches and the memory
bus, never deflate it). Variants of a
method: ``svmap:general`` (svmap's general annealing loop calling the
likelihoods instead of the fused kernel) and ``METHOD:norefind`` (no limb
re-finding).
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

import numpy as np

__all__ = ["time_tracker", "main"]


def time_tracker(frames, truth, params, warmup: int = 5, seed: int = 0) -> tuple[float, int, float]:
    """(CPU seconds of this process per frame over the timed frames, number
    timed, CPU seconds per frame of the inference step alone). CPU time, not
    wall time: the machine may be shared, and with one thread the process's
    CPU time is the time the tracker needs."""
    from walker.body_tracking.tracker import BodyTracker

    tracker = BodyTracker(params, np.random.default_rng(seed))
    tracker.initialize(
        frames[0], truth.joints_at(0), int(truth.direction[0]), float(truth.shape(0).height)
    )
    for f in frames[1 : 1 + warmup]:
        tracker.update(f)
    timed = frames[1 + warmup :]
    t0 = time.process_time()
    step = 0.0
    for f in timed:
        tracker.update(f)
        step += tracker.step_cpu_seconds
    k = max(len(timed), 1)
    return (time.process_time() - t0) / k, len(timed), step / k


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m walker.body_tracking.bench", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--frames", type=int, default=60, help="frames tracked per run (default 60)")
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--samples", type=int, default=50)
    ap.add_argument(
        "--methods",
        nargs="*",
        default=["svmap", "svmap:norefind", "svmap:general", "mfmc", "mict"],
    )
    ap.add_argument("--parts", nargs="*", type=int, default=[6, 10, 14])
    ap.add_argument(
        "--repeats", type=int, default=1, help="time each configuration R times, keep the least"
    )
    args = ap.parse_args(argv)
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import cv2

    cv2.setNumThreads(1)
    from walker.body_tracking.scenes import ClipSpec, generate_clip, render_clip
    from walker.body_tracking.tracker import TrackerParams

    n = args.frames + args.warmup + 1
    spec = ClipSpec(
        "bench", seed=7, width=640, height=480, body_height=200.0, walk_frames=n, segments=("walk",)
    )
    truth = generate_clip(spec)
    frames = [f for f, _ in zip(render_clip(truth), range(n), strict=False)]
    print(
        f"640x480, {args.samples} samples per part, 6 annealing steps (6 + 5 x 3 sweeps), "
        "one thread, CPU time of the process"
    )
    head = f"{'method':15s} {'parts':>5s} {'ms/frame':>9s} {'fps':>7s} {'ms/part':>8s}"
    print(head + f" {'step ms/part':>13s}")
    for name in args.methods:
        method, _, variant = name.partition(":")
        prm = TrackerParams(method=method, n_samples=args.samples, n_parts=10)
        if variant == "general":
            prm = replace(prm, fused=False)
        elif variant == "norefind":
            prm = replace(prm, refind=None)
        elif variant:
            raise SystemExit(f"unknown variant {variant!r}")
        s, _, st = time_tracker(frames, truth, prm, args.warmup)
        print(
            f"{name:15s} {10:5d} {1e3 * s:9.2f} {1.0 / s:7.1f} {1e3 * s / 10:8.2f} "
            f"{1e3 * st / 10:13.2f}",
            flush=True,
        )
    per_part, per_part_step = [], []
    best: dict[int, tuple[float, float]] = {}
    for _ in range(max(args.repeats, 1)):  # interleaved: the host's load hits all alike
        for k in args.parts:
            prm = TrackerParams(method="svmap", n_samples=args.samples, n_parts=k)
            s, _, st = time_tracker(frames, truth, prm, args.warmup)
            old = best.get(k, (np.inf, np.inf))
            best[k] = (min(old[0], s), min(old[1], st))
    for k in args.parts:
        s, st = best[k]
        per_part.append(s / k)
        per_part_step.append(st / k)
        print(
            f"{'svmap':15s} {k:5d} {1e3 * s:9.2f} {1.0 / s:7.1f} {1e3 * s / k:8.2f} "
            f"{1e3 * st / k:13.2f}",
            flush=True,
        )
    print(
        f"cost per part over {args.parts} parts, spread (max/min): whole frame "
        f"{max(per_part) / min(per_part):.3f}, inference step "
        f"{max(per_part_step) / min(per_part_step):.3f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

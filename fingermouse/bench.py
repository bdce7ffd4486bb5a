"""``fingermouse bench``: frames per second of the finger tracker.

Two figures on a generated 640x480 clip (50 samples, 6 annealing steps,
single thread): the tracker alone (feature maps + inference, frames already
in memory) and the tracker with video decoding (reading the mp4 through
OpenCV). Each is the median over the frames of the per-frame wall time,
after ``--warmup`` frames tracked untimed; the tracker alone also as
process CPU time per frame (``tracker_alone_cpu_fps``: what a loaded machine
distorts least).

``--doubt FPS`` measures instead what the doubt check's detector does to a
frame's latency: frames replayed at FPS (the tracker waits for each frame's
time, as a service does), ``fingermouse.autoinit.auto_finder()`` as the
detector and the check forced at every chance (``doubt_confidence`` 1.01:
every ``doubt_every`` = 15 frames), once asked and answered on the frame
(``doubt_delay_s`` 0) and once on its thread (the default); per-frame wall
time of ``update`` p50 / p99 / max, and the CPU time of the tracker's own
thread (``time.thread_time``: the detector's thread not counted).

``--phases`` prints where a frame's time goes instead: the wall time of each
stage of ``update`` per call (the fused kernel, Lucas-Kanade, SV-MAP's step
around the kernel, the next frame's bookkeeping, ...), its median and its
10th percentile over the frames. The 10th percentile is a run of the stage
that nothing else interrupted, the figure to read on a loaded machine.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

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
    parser.add_argument(
        "--doubt",
        type=float,
        metavar="FPS",
        help="instead: per-frame latency at FPS with the doubt check's detector running "
        "every 15 frames, answered on the frame and on its thread",
    )
    parser.add_argument(
        "--phases",
        action="store_true",
        help="instead: where a frame's time goes (each stage's median and 10th percentile)",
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

        if args.doubt:
            return _doubt_bench(frames, init, first.get("flex_sign"), params, args.doubt)
        if args.phases:
            return _phases(frames, init, first.get("flex_sign"), params, spec.fps)

        tracker = FingerTracker(params)
        tracker.initialize(frames[0], init, first.get("flex_sign"))
        alone, alone_cpu = [], []
        for i, frame in enumerate(frames[1:], start=1):
            t0, c0 = time.perf_counter(), time.process_time()
            tracker.update(frame, i / spec.fps)
            alone.append(time.perf_counter() - t0)
            alone_cpu.append(time.process_time() - c0)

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
    cpu = float(np.sum(alone_cpu)) / len(alone_cpu)
    print(f"tracker_alone_cpu_fps={1 / cpu:.1f} (mean CPU {1e3 * cpu:.2f} ms/frame)")
    print(f"with_decoding_fps={1 / med_d:.1f} (median {1e3 * med_d:.2f} ms/frame)")
    return 0


def _doubt_bench(
    frames: list[np.ndarray],
    init: dict[str, Any],
    flex_sign: int | None,
    params: TrackerParams,
    fps: float,
) -> int:
    """``--doubt FPS`` (see the module's docstring)."""
    from dataclasses import replace

    from fingermouse.autoinit import auto_finder

    finder = auto_finder()
    finder(frames[0])  # (loads the networks)
    print(f"frames={len(frames) - 1} fps={fps:g} doubt check every 15 frames")
    for delay in (0.0, params.recovery.doubt_delay_s or 0.1):
        rec = replace(params.recovery, doubt_confidence=1.01, doubt_frames=1, doubt_delay_s=delay)
        tracker = FingerTracker(replace(params, recovery=rec), detector=finder)
        tracker.initialize(frames[0], init, flex_sign)
        times = []
        start = time.perf_counter()
        for i, frame in enumerate(frames[1:], start=1):
            due = start + i / fps
            while (now := time.perf_counter()) < due:
                time.sleep(min(due - now, 0.002))
            t0, c0 = time.perf_counter(), time.thread_time()
            tracker.update(frame, i / fps)
            times.append((time.perf_counter() - t0, time.thread_time() - c0))
            tracker.settle()  # (a service does it after publishing)
        ms = 1e3 * np.array(times)
        mode = "on the frame" if delay == 0 else f"on a thread, answered {delay:g} s later"
        print(
            f"doubt {mode}: update wall p50 {np.percentile(ms[:, 0], 50):.2f} ms, p99 "
            f"{np.percentile(ms[:, 0], 99):.2f} ms, max {ms[:, 0].max():.2f} ms, over 10 ms "
            f"{int((ms[:, 0] > 10).sum())}; CPU of the tracker's thread p50 "
            f"{np.percentile(ms[:, 1], 50):.2f} ms, p99 {np.percentile(ms[:, 1], 99):.2f} ms, "
            f"max {ms[:, 1].max():.2f} ms"
        )
    return 0


def _phases(
    frames: list[np.ndarray],
    init: dict[str, Any],
    flex_sign: int | None,
    params: TrackerParams,
    fps: float,
) -> int:
    """``--phases`` (see the module's docstring): each stage timed by a wrapper
    put on it for this run only (the wrappers' own cost, about a microsecond
    a call, is in the figures)."""
    import cv2 as cv

    from fingermouse import _kernels, measure
    from fingermouse import likelihood as lk
    from fingermouse import tracker as tr
    from svmap import inference

    stages = [
        (tr.FingerTracker, "update", "update (all)"),
        (inference.SVMAP, "step", "SV-MAP step (with the kernel)"),
        (_kernels, "anneal_parts", "  fused annealing kernel"),
        (tr.FingerTracker, "_flow_offsets", "flow (with Lucas-Kanade)"),
        (cv, "calcOpticalFlowPyrLK", "  Lucas-Kanade, per call"),
        (tr.FingerTracker, "settle", "settle: the next frame's bookkeeping"),
        (inference.SVMAP, "draw_ahead", "  the next step's random draws"),
        (tr.FingerTracker, "_prepare_next", "  next ROI, noise, annealing shapes"),
        (tr.FingerTracker, "_adapt_skin", "  skin model (every 8th frame)"),
        (measure.YCrCbPatch, "convert", "colour conversion of the patch"),
        (lk, "features_from_ycrcb", "feature maps"),
        (tr.FingerTracker, "_bend_offsets", "bend prediction"),
        (tr.FingerTracker, "_dynamics", "motion models, per part"),
        (tr.FingerTracker, "_state", "the frame's state"),
    ]
    times: dict[str, list[float]] = {label: [] for _, _, label in stages}
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in stages]

    def timed(f: Any, label: str) -> Any:
        def run(*a: Any, **kw: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return f(*a, **kw)
            finally:
                times[label].append(time.perf_counter() - t0)

        return run

    kernel_default = lk.anneal_parts.__defaults__  # (the kernel is bound at import)
    try:
        for (owner, name, label), (_, _, f) in zip(stages, saved, strict=True):
            setattr(owner, name, timed(f, label))
        lk.anneal_parts.__defaults__ = (_kernels.anneal_parts, *kernel_default[1:])
        tracker = FingerTracker(params)
        tracker.initialize(frames[0], init, flex_sign)
        for i, frame in enumerate(frames[1:], start=1):
            tracker.update(frame, i / fps)
    finally:
        for owner, name, f in saved:
            setattr(owner, name, f)
        lk.anneal_parts.__defaults__ = kernel_default
    n = len(frames) - 1
    print(f"frames={n} wall time per call: calls/frame, median, 10th percentile")
    for label, ts in times.items():
        if ts:
            ms = 1e3 * np.asarray(ts)
            print(
                f"{label:40s} {len(ts) / n:5.2f} {np.median(ms):7.3f} ms "
                f"{np.percentile(ms, 10):7.3f} ms"
            )
    return 0

"""Speed of the body tracker: ``python -m walker.body_tracking.bench``.

Tracks a rendered 640x480 walking clip (from its true first-frame joints) on
one thread (OpenCV and numba pinned to one) and prints frames per second per
method for 10 parts, then the cost per part for 6, 10 and 14 parts (SV-MAP,
50 samples, 6 annealing steps) and its spread (largest / smallest). The time
is the whole :meth:`BodyTracker.update`: feature maps, depth map, inference,
outputs, the limb re-finding; rendering is not timed. ``--warmup`` frames
run first, untimed (numba compiles or loads its cache then), and one untimed
pass of every configuration runs before the timed ones.

What is measured: the CPU time of this process (``time.process_time``), per
frame. With ``--repeats R`` (default 5) every configuration is run R times,
the configurations interleaved (6, 10, 14, 6, 10, 14, ...). A run is
deterministic (same clip, same random seed), so frame f does the same work
in every repeat; the figure kept for frame f is its least CPU time over the
R repeats, and a configuration's cost is the mean of these per-frame minima.
Other processes on a shared host only ever add to a frame's CPU time (cache
and memory-bus contention, a preempted frame's lost cache), and they hit
single frames at random: the per-frame minimum removes what the least
whole-run time of R runs (also printed) keeps whenever every run was hit
somewhere. The cost per part of a size is its whole frame's cost over its
number of parts, so a fixed per-frame cost (the feature maps, the depth map,
Python around the kernel call) weighs more on 6 parts than on 14: the bench
also prints a straight-line fit, fixed + slope x parts.

**The spread** is max / min over the sizes of (a size's whole-frame CPU cost
/ its number of parts), the cost being the mean over the timed frames of
each frame's least CPU time over the repeats; 1.0 is a cost proportional to
the parts, and a fixed per-frame cost a with a per-part cost b gives
(a/6 + b) / (a/14 + b) for 6 and 14 parts. The same is printed for the
inference step alone, for the least whole-run time, and for each round of
the sizes (6, 10, 14 run back to back within seconds, the order reversed
every other round): under a load that drifts over minutes, the rounds'
median is the steadier figure, since the sizes of one round share the
host's load of those seconds. The limb re-finding's cost depends on how
many limbs are searched in a frame (lost or weak ones: the count per frame
is printed per size); a search scores every part it moves (a hand or foot
with its limb), so its work grows with the parts of the limb, but a 6-part
body has 2 limbs and 10- and 14-part bodies 4. ``--sizes-norefind`` times
the sizes without it. ``--counts`` also prints, per size, the annealer's
image samples per part-state evaluation (:func:`sample_counts`, no timing):
a point behind a nearer part is not sampled, and the kernel's cost per part
follows this count. Variants of a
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
from numpy.typing import NDArray

__all__ = ["time_tracker", "main"]


def frame_cpu_times(
    frames, truth, params, warmup: int = 5, seed: int = 0, stats: dict[str, int] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """CPU seconds of this process for each timed frame (the whole update)
    and of its inference step alone, over ``frames[1 + warmup:]``. CPU time,
    not wall time: the machine may be shared, and with one thread the
    process's CPU time is the time the tracker needs. ``stats`` gets the
    timed frames' count of limb and torso searches (``limb_searches``,
    ``torso_searches``) and ``frames``."""
    from walker.body_tracking.tracker import BodyTracker

    tracker = BodyTracker(params, np.random.default_rng(seed))
    tracker.initialize(
        frames[0], truth.joints_at(0), int(truth.direction[0]), float(truth.shape(0).height)
    )
    for f in frames[1 : 1 + warmup]:
        tracker.update(f)
    tracker.search_stats.clear()
    timed = frames[1 + warmup :]
    whole, step = np.zeros(len(timed)), np.zeros(len(timed))
    for k, f in enumerate(timed):
        t0 = time.process_time()
        tracker.update(f)
        whole[k] = time.process_time() - t0
        step[k] = tracker.step_cpu_seconds
    if stats is not None:
        stats["limb_searches"] = tracker.search_stats.get("limb_searches", 0)
        stats["torso_searches"] = tracker.search_stats.get("torso_searches", 0)
        stats["frames"] = len(timed)
    return whole, step


def time_tracker(frames, truth, params, warmup: int = 5, seed: int = 0) -> tuple[float, int, float]:
    """(CPU seconds per frame over the timed frames, number timed, CPU
    seconds per frame of the inference step alone) of one run."""
    whole, step = frame_cpu_times(frames, truth, params, warmup, seed)
    k = max(len(whole), 1)
    return float(whole.sum()) / k, len(whole), float(step.sum()) / k


def sample_counts(frames, truth, params, warmup: int = 5, seed: int = 0) -> dict[str, float]:
    """Operation counts of the fused annealer over ``frames[1 + warmup:]``, no
    timing: the part-state evaluations per frame and, per evaluation, the
    image samples read (a bilinear read of the gradient at an edge point or
    of the colour at a learned inside point, neither behind a nearer part
    nor outside the maps), against the template's points per part. The
    tracker runs as timed; each frame's annealing problem is then replayed
    through the kernel's NumPy twin (``svmap._kernels.fused_anneal_ref``)
    with a score that counts. A hidden point costs the kernel one read of
    the depth map instead, so the kernel's cost per part follows these
    samples per evaluation (docs/benchmarks.md, session 14)."""
    from svmap import _kernels as sk
    from walker.body_tracking import _kernels
    from walker.body_tracking.tracker import BodyTracker

    tracker = BodyTracker(params, np.random.default_rng(seed))
    problems = []

    def kernel(*args):
        problems.append(args)
        return _kernels.anneal_body(*args)

    tracker.kernel = kernel
    tracker.initialize(
        frames[0], truth.joints_at(0), int(truth.direction[0]), float(truth.shape(0).height)
    )
    for f in frames[1:]:
        tracker.update(f)
    evaluations, samples = 0, 0
    for problem, edges, forest, parts, image in problems[warmup:]:
        edge_q, _, app_q, _, app_w, ranks, _ = parts
        _, _, depth, ox, oy = image
        h, w = depth.shape

        def score(i, x, parts=parts, image=image, edge_q=edge_q, app_q=app_q, app_w=app_w,
                  ranks=ranks, ox=ox, oy=oy, h=h, w=w, depth=depth):  # fmt: skip
            nonlocal evaluations, samples
            local = np.array(x, dtype=float, ndmin=2)
            local[:, 4] -= ox
            local[:, 5] -= oy
            evaluations += len(local)
            for s in local[local[:, 0] * local[:, 3] - local[:, 1] * local[:, 2] > 0]:
                m = np.array([[s[0], s[1]], [s[2], s[3]]])
                for q, use in ((edge_q[i], None), (app_q[i], app_w[i] > 0)):
                    p = q @ m.T + s[4:6]
                    inside = (
                        (p[:, 0] >= 0) & (p[:, 1] >= 0) & (p[:, 0] <= w - 1) & (p[:, 1] <= h - 1)
                    )
                    xi, yi = (
                        np.floor(p[:, 0] + 0.5).astype(int),
                        np.floor(p[:, 1] + 0.5).astype(int),
                    )
                    ok = (xi >= 0) & (yi >= 0) & (xi < w) & (yi < h)
                    hidden = np.zeros(len(p), bool)
                    hidden[ok] = depth[yi[ok], xi[ok]] > ranks[i]
                    seen = inside & ~hidden if use is None else inside & ~hidden & use
                    samples += int(np.sum(seen))
            out = _kernels.part_log_likelihood(local, *(a[i] for a in parts[:5]), *image[:3],
                                               ranks[i], parts[6][i])  # fmt: skip
            return np.where(np.isnan(out), -np.inf, out)

        sk.fused_anneal_ref(score, problem, edges, forest)
    n = max(len(problems) - warmup, 1)
    points = int(edge_q.shape[1] + app_q.shape[1])
    return {
        "evaluations": evaluations / n,
        "samples_per_evaluation": samples / max(evaluations, 1),
        "points": points,
    }


def least_per_frame(runs: list[NDArray[np.float64]]) -> float:
    """Mean over frames of each frame's least time over the repeated runs
    (each (n,), the same frames in the same order)."""
    return float(np.mean(np.min(np.stack(runs), axis=0)))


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
        "--repeats",
        type=int,
        default=5,
        help="time each configuration R times (interleaved), keep each frame's least CPU time",
    )
    ap.add_argument(
        "--sizes-norefind",
        action="store_true",
        help="time the 6/10/14-part sizes without the limb re-finding (its cost depends on "
        "how many limbs are searched, not on the number of parts)",
    )
    ap.add_argument(
        "--counts",
        action="store_true",
        help="also count the annealer's image samples per part-state evaluation per size "
        "(no timing; the kernel's NumPy twin replays each frame, about 20 s a size)",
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
        f"one thread, CPU time of the process: per frame the least of {args.repeats} runs"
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
        reps = [frame_cpu_times(frames, truth, prm, args.warmup) for _ in range(args.repeats)]
        s = least_per_frame([w for w, _ in reps])
        st = least_per_frame([p for _, p in reps])
        print(
            f"{name:15s} {10:5d} {1e3 * s:9.2f} {1.0 / s:7.1f} {1e3 * s / 10:8.2f} "
            f"{1e3 * st / 10:13.2f}",
            flush=True,
        )
    runs: dict[int, list[tuple[NDArray[np.float64], NDArray[np.float64]]]] = {
        k: [] for k in args.parts
    }
    searched: dict[int, dict[str, int]] = {k: {} for k in args.parts}
    for rep in range(max(args.repeats, 1) + 1):  # interleaved: the host's load hits all alike
        # the order reversed every other round, so that a load rising or
        # falling over a round does not always favour the same size
        for k in args.parts if rep % 2 == 0 else args.parts[::-1]:
            prm = TrackerParams(method="svmap", n_samples=args.samples, n_parts=k)
            if args.sizes_norefind:
                prm = replace(prm, refind=None)
            whole, step = frame_cpu_times(frames, truth, prm, args.warmup, stats=searched[k])
            if rep > 0:  # the first pass of each configuration is a warm-up
                runs[k].append((whole, step))
    per_part, per_part_step, per_part_run = [], [], []
    for k in args.parts:
        s = least_per_frame([w for w, _ in runs[k]])
        st = least_per_frame([p for _, p in runs[k]])
        run_min = min(float(np.mean(w)) for w, _ in runs[k])
        per_part.append(s / k)
        per_part_step.append(st / k)
        per_part_run.append(run_min / k)
        label = "svmap:norefind" if args.sizes_norefind else "svmap"
        n_frames = max(searched[k].get("frames", 1), 1)
        n_searched = searched[k].get("limb_searches", 0) / n_frames
        n_torso = searched[k].get("torso_searches", 0) / n_frames
        print(
            f"{label:15s} {k:5d} {1e3 * s:9.2f} {1.0 / s:7.1f} {1e3 * s / k:8.2f} "
            f"{1e3 * st / k:13.2f}  (searches per frame: limbs {n_searched:.2f}, "
            f"torso {n_torso:.2f})",
            flush=True,
        )

    def spread(v: list[float]) -> float:
        return max(v) / min(v)

    if len(args.parts) >= 2:  # cost = fixed + per part x parts, least squares
        ks = np.array(args.parts, float)
        costs = np.array(per_part) * ks
        slope, fixed = np.polyfit(ks, costs, 1)
        worst = float(np.max(np.abs(costs - (fixed + slope * ks)) / costs))
        print(
            f"linear fit of the whole frame: {1e3 * fixed:.2f} ms fixed + {1e3 * slope:.2f} ms "
            f"per part (largest residual {100 * worst:.1f} % of a size's cost)"
        )

    rounds = [
        spread([float(np.mean(runs[k][r][0])) / k for k in args.parts])
        for r in range(len(runs[args.parts[0]]))
    ]
    if len(args.parts) >= 2 and rounds:
        print(
            "spread of each round (the sizes' whole-frame costs run back to back, within "
            f"seconds): {', '.join(f'{x:.3f}' for x in rounds)}; median {np.median(rounds):.3f}"
        )
    for k in args.parts if args.counts else ():
        prm = TrackerParams(method="svmap", n_samples=args.samples, n_parts=k)
        c = sample_counts(frames, truth, prm, args.warmup)
        print(
            f"{k:2d} parts: {c['evaluations'] / k:.0f} part-state evaluations a part per frame, "
            f"{c['samples_per_evaluation']:.1f} image samples of {c['points']} points per "
            "evaluation (the rest hidden, unlearned or outside)"
        )
    print(
        f"cost per part over {args.parts} parts, spread (max/min), per-frame least CPU time of "
        f"{max(args.repeats, 1)} interleaved runs: whole frame {spread(per_part):.3f}, "
        f"inference step {spread(per_part_step):.3f}; least whole-run time: "
        f"{spread(per_part_run):.3f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Where the body tracker's cost per part goes (issue 18, the spread over 6, 10, 14 parts).

Two measurements on the bench clip of ``python -m walker.body_tracking.bench`` (640x480,
SV-MAP, 50 samples, tracker seed 0, one thread):

* **stages**: CPU time (``time.process_time``) of each stage of
  :meth:`BodyTracker.update` per frame (the fused kernel, svmap's Python around it,
  the limb and torso searches, the feature maps, the rest), the least of ``--rounds``
  runs per size, sizes interleaved, and a fit fixed + per part of each stage;
* **visibility** (``--visibility``): the fused kernel's arguments of the last 10
  frames of a run timed again as they were, with the depth map all 0 and every
  inside point learned (every point seen), and with the depth map all 255 (every
  point hidden): ms per part.

::

    python tools/body_cost_stages.py                 # stages at 6, 10, 14 parts
    python tools/body_cost_stages.py --visibility    # the kernel, visibility forced

The figures move by 20-30 % between runs on a loaded host: compare within one run.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

os.environ.setdefault("NUMBA_NUM_THREADS", "1")


def _clip(n: int):
    from walker.body_tracking.scenes import ClipSpec, generate_clip, render_clip

    spec = ClipSpec(
        "bench", seed=7, width=640, height=480, body_height=200.0, walk_frames=n, segments=("walk",)
    )
    truth = generate_clip(spec)
    return truth, [f for f, _ in zip(render_clip(truth), range(n), strict=False)]


def _tracker(k: int, truth, frames, kernel=None):
    from walker.body_tracking.tracker import BodyTracker, TrackerParams

    tr = BodyTracker(TrackerParams(n_parts=k), np.random.default_rng(0))
    if kernel is not None:
        tr.kernel = kernel
    h = float(truth.shape(0).height)
    tr.initialize(frames[0], truth.joints_at(0), int(truth.direction[0]), h)
    return tr


def stages(sizes: list[int], rounds: int, warmup: int = 5) -> None:
    import svmap.inference as inference
    from walker.body_tracking import _kernels
    from walker.body_tracking import tracker as tracker_mod

    acc: dict[str, float] = {}

    def timed(owner, name: str, label: str) -> None:
        f = getattr(owner, name)

        def w(*a, **kw):
            t = time.process_time()
            r = f(*a, **kw)
            acc[label] = acc.get(label, 0.0) + time.process_time() - t
            return r

        setattr(owner, name, w)

    timed(tracker_mod, "compute_features", "feature maps")
    timed(tracker_mod.BodyTracker, "_refind", "limb and torso searches")
    timed(inference.SVMAP, "step", "step")
    timed(tracker_mod.BodyTracker, "update", "whole frame")

    def kernel(*a):
        t = time.process_time()
        r = _kernels.anneal_body(*a)
        acc["fused kernel"] = acc.get("fused kernel", 0.0) + time.process_time() - t
        return r

    truth, frames = _clip(61 + warmup)
    res: dict[int, list[dict[str, float]]] = {k: [] for k in sizes}
    for rep in range(rounds + 1):  # the first round warms up (numba's cache)
        for k in sizes if rep % 2 == 0 else sizes[::-1]:
            tr = _tracker(k, truth, frames, kernel)
            for f in frames[1 : 1 + warmup]:
                tr.update(f)
            acc.clear()
            for f in frames[1 + warmup :]:
                tr.update(f)
            if rep > 0:
                res[k].append(dict(acc))
    n = len(frames) - 1 - warmup
    best = {k: {s: 1e3 * min(r[s] for r in res[k]) / n for s in res[k][0]} for k in sizes}
    for k in sizes:
        b = best[k]
        b["svmap's Python around it"] = b["step"] - b["fused kernel"]
        b["the rest"] = b["whole frame"] - sum(
            b[s]
            for s in ("step", "limb and torso searches", "feature maps")  # step: kernel + Python
        )
    rows = ["fused kernel", "svmap's Python around it", "limb and torso searches"]
    rows += ["feature maps", "the rest", "whole frame"]
    print(f"ms per frame (ms per part), least of {rounds} runs; fit fixed + per part")
    print(f"{'stage':28s}" + "".join(f"{k:>16d}" for k in sizes) + "   fit")
    for s in rows:
        v = [best[k][s] for k in sizes]
        slope, fixed = np.polyfit(sizes, v, 1) if len(sizes) > 1 else (0.0, 0.0)
        cells = "".join(f"{x:9.2f} ({x / k:4.2f})" for x, k in zip(v, sizes, strict=True))
        print(f"{s:28s}{cells}   {fixed:.2f} + {slope:.2f}")


def visibility(sizes: list[int], reps: int = 3) -> None:
    from walker.body_tracking import _kernels

    truth, frames = _clip(30)
    for k in sizes:
        got: list[tuple] = []

        def kernel(*a, got=got):
            got.append(a)
            return _kernels.anneal_body(*a)

        tr = _tracker(k, truth, frames, kernel)
        for f in frames[1:]:
            tr.update(f)
        calls = got[-10:]

        def forced(a, depth, learned=True):
            problem, edges, forest, parts, image = a
            parts, image = list(parts), list(image)
            image[2] = np.full_like(image[2], depth)
            if learned:
                parts[4] = np.ones_like(parts[4])
            return problem, edges, forest, tuple(parts), tuple(image)

        def ms(args) -> float:
            out = np.inf
            for _ in range(reps):
                t = time.process_time()
                for a in args:
                    _kernels.anneal_body(*a)
                out = min(out, (time.process_time() - t) / len(args))
            return 1e3 * out

        base = ms(calls)
        seen = ms([forced(a, 0) for a in calls])
        hidden = ms([forced(a, 255) for a in calls])
        print(
            f"{k:2d} parts, kernel ms per part: as run {base / k:.3f}, every point seen "
            f"{seen / k:.3f}, every point hidden {hidden / k:.3f}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="*", type=int, default=[6, 10, 14])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--visibility", action="store_true")
    args = ap.parse_args()
    import cv2

    cv2.setNumThreads(1)
    if args.visibility:
        visibility(args.sizes)
    else:
        stages(args.sizes, args.rounds)


if __name__ == "__main__":
    main()

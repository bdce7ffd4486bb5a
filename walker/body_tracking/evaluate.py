"""Score the body tracker on the long rendered clips (``python -m walker.body_tracking.evaluate``).

A frame is *tracked* when every visible part's two joint points lie within
``0.35 x`` that part's (true) length of the truth; a part is visible when at
least half of its area shows in the label image. The joint-angle error is the
mean absolute difference over the angles whose parts are all visible. Prints
one row per scene, seed and method: frames held, first failure, mean angle
error, frames per second (CPU time of the tracking only, rendering excluded:
the machine may be shared).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from walker.body import ANGLE_NAMES, PART_NAMES
from walker.body_tracking.scenes import LONG_SCENES, ClipSpec, ClipTruth, generate_clip, render_clip
from walker.body_tracking.tracker import METHODS, BodyTracker, TrackerParams

__all__ = ["ClipScore", "angle_parts", "score_frame", "track_clip", "main"]

VISIBLE_FRACTION = 0.5
TOLERANCE = 0.35

#: angle -> parts it is measured from
_ANGLE_PARTS: dict[str, tuple[str, ...]] = {
    "torso": ("torso",),
    "head": ("head", "torso"),
}
for _s in ("near", "far"):
    _ANGLE_PARTS[f"hip_{_s}"] = (f"thigh_{_s}", "torso")
    _ANGLE_PARTS[f"knee_{_s}"] = (f"thigh_{_s}", f"shank_{_s}")
    _ANGLE_PARTS[f"ankle_{_s}"] = (f"shank_{_s}", f"foot_{_s}")
    _ANGLE_PARTS[f"shoulder_{_s}"] = (f"upper_arm_{_s}", "torso")
    _ANGLE_PARTS[f"elbow_{_s}"] = (f"upper_arm_{_s}", f"forearm_{_s}")


def angle_parts(name: str) -> tuple[str, ...]:
    """The parts an angle is measured from."""
    return _ANGLE_PARTS[name]


@dataclass
class ClipScore:
    """Per-frame results of one run."""

    name: str
    method: str
    seed: int
    tracked: NDArray[np.bool_]
    angle_error: NDArray[np.float64]  # (N,) mean |error| over visible angles, NaN if none
    part_error: NDArray[np.float64]  # (N, n_parts) worst joint error / length
    seconds: float
    init_seconds: float = 0.0

    @property
    def held(self) -> float:
        return float(np.mean(self.tracked))

    @property
    def first_failure(self) -> int | None:
        bad = np.flatnonzero(~self.tracked)
        return int(bad[0]) if bad.size else None

    @property
    def mean_angle_error(self) -> float:
        return float(np.nanmean(self.angle_error))

    @property
    def fps(self) -> float:
        return (len(self.tracked) - 1) / self.seconds if self.seconds > 0 else float("nan")


def score_frame(
    tracker: BodyTracker, state, truth: ClipTruth, i: int
) -> tuple[bool, float, NDArray[np.float64]]:
    """(tracked, mean angle error over visible angles, per-part error / length)."""
    assert tracker.model is not None
    joints = truth.joints_at(i)
    vis = truth.visible[i]
    part_vis = {}
    errs = np.zeros(len(tracker.model.specs))
    ok = True
    for k, s in enumerate(tracker.model.specs):
        length = float(np.linalg.norm(joints[s.end] - joints[s.start]))
        e = max(
            np.linalg.norm(state.ends[k, 0] - joints[s.start]),
            np.linalg.norm(state.ends[k, 1] - joints[s.end]),
        )
        errs[k] = e / length
        visible = vis[PART_NAMES.index(s.name.replace("hand_", "forearm_"))] >= VISIBLE_FRACTION
        part_vis[s.name] = visible
        if visible and errs[k] > TOLERANCE:
            ok = False
    diffs = []
    for j, name in enumerate(ANGLE_NAMES):
        est = state.angles_deg.get(name)
        if est is None or not all(part_vis.get(p, False) for p in angle_parts(name)):
            continue
        d = (est - truth.angles[i, j] + 180.0) % 360.0 - 180.0
        diffs.append(abs(d))
    return ok, (float(np.mean(diffs)) if diffs else float("nan")), errs


def track_clip(
    spec: ClipSpec,
    params: TrackerParams,
    seed: int = 0,
    n_frames: int | None = None,
    frames: list[NDArray[np.uint8]] | None = None,
    truth: ClipTruth | None = None,
) -> ClipScore:
    """Track a clip from its true first-frame joints and score every frame."""
    truth = truth or generate_clip(spec)
    n = truth.n_frames if n_frames is None else min(n_frames, truth.n_frames)
    if frames is None:
        frames = []
        for i, f in enumerate(render_clip(truth)):
            if i >= n:
                break
            frames.append(f)
    tracker = BodyTracker(params, np.random.default_rng(seed))
    t0 = time.perf_counter()
    state = tracker.initialize(
        frames[0], truth.joints_at(0), int(truth.direction[0]), float(truth.shape(0).height)
    )
    t_init = time.perf_counter() - t0
    tracked = np.zeros(n, bool)
    ang = np.full(n, np.nan)
    perr = np.zeros((n, len(tracker.names)))
    tracked[0], ang[0], perr[0] = score_frame(tracker, state, truth, 0)
    elapsed = 0.0
    for i in range(1, n):
        t1 = time.process_time()
        state = tracker.update(frames[i])
        elapsed += time.process_time() - t1
        tracked[i], ang[i], perr[i] = score_frame(tracker, state, truth, i)
    return ClipScore(spec.name, params.method, spec.seed, tracked, ang, perr, elapsed, t_init)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m walker.body_tracking.evaluate", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--scenes", nargs="*", default=list(LONG_SCENES))
    ap.add_argument("--methods", nargs="*", default=list(METHODS))
    ap.add_argument(
        "--seeds", nargs="*", type=int, default=None, help="scene seeds (default: each scene's own)"
    )
    ap.add_argument("--frames", type=int, default=None, help="first N frames only")
    ap.add_argument("--samples", type=int, default=50)
    ap.add_argument("--parts", type=int, default=10)
    ap.add_argument("--tracker-seed", type=int, default=0)
    ap.add_argument(
        "--no-refind", action="store_true", help="no limb / torso search after each step"
    )
    args = ap.parse_args(argv)
    print(
        f"{'scene':24s} {'seed':>4s} {'method':6s} {'frames':>6s} {'held':>6s} "
        f"{'first fail':>10s} {'angle err':>9s} {'fps':>6s}"
    )
    for name in args.scenes:
        base = LONG_SCENES[name]
        for sd in args.seeds or [base.seed]:
            spec = base.with_seed(sd)
            truth = generate_clip(spec)
            n = truth.n_frames if args.frames is None else min(args.frames, truth.n_frames)
            frames = [f for f, _ in zip(render_clip(truth), range(n), strict=False)]
            for method in args.methods:
                prm = TrackerParams(method=method, n_samples=args.samples, n_parts=args.parts)
                if args.no_refind:
                    prm = replace(prm, refind=None)
                sc = track_clip(spec, prm, args.tracker_seed, n, frames, truth)
                ff = "-" if sc.first_failure is None else str(sc.first_failure)
                print(
                    f"{name:24s} {sd:4d} {method:6s} {n:6d} {sc.held:6.3f} {ff:>10s} "
                    f"{sc.mean_angle_error:8.2f}° {sc.fps:6.1f}",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``fingermouse eval``: every method on the standard generated scenes.

Each scene of :data:`fingermouse.synth.STANDARD_SCENES` is rendered, then
tracked by SV-MAP, MFMC and MiCT from the true initial pose. Printed per
scene and method:

* ``tracked``: fraction of visible frames with PIP and tip both within
  0.35 x the proximal-phalanx length of the truth;
* ``fail``: the first frame that is not tracked (``-`` if none);
* ``pip_med``: median PIP error (px); ``tip_p95``: 95th-percentile tip error;
* ``th1``/``th2``: mean absolute theta1/theta2 error (degrees);
* ``key``: fraction of frames with the right key state;
* ``click_f1``: F1 of key-down onsets matched one-to-one within +-3 frames;
* ``clk_f1``/``dbl_f1``: F1 of the gesture layer's click and double-click
  events on the track against the same layer run on the ground truth, matched
  within 0.1 s;
* ``fps``: frames per second of the tracker (process CPU time, no rendering).

With ``--family NAME`` it runs the randomised scene families instead
(:mod:`fingermouse.family_eval`), with ``--real`` the real clips
(:mod:`fingermouse.real_eval`).

Then one line of cursor steadiness (``fingermouse.steadiness``): jitter of the
filtered cursor (the default point filter, ``fingermouse.cursor.HoldFilter``)
against the raw PIP on a still finger, and its lag on a moving one.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from fingermouse import synth
from fingermouse.geometry import JOINT_NAMES
from fingermouse.tracker import METHODS, FingerState, FingerTracker, TrackerParams

ONSET_TOLERANCE = 3


def key_onsets(keys: Sequence[str]) -> list[int]:
    """Frames where the key goes from up to down."""
    return [i for i in range(1, len(keys)) if keys[i] == "down" and keys[i - 1] != "down"]


def onset_f1(found: Sequence[int], truth: Sequence[int], tolerance: int = ONSET_TOLERANCE) -> float:
    """F1 of onsets matched one-to-one (greedy by distance) within ``tolerance`` frames."""
    if not found and not truth:
        return 1.0
    pairs = sorted(
        (abs(f - t), i, j)
        for i, f in enumerate(found)
        for j, t in enumerate(truth)
        if abs(f - t) <= tolerance
    )
    used_f, used_t, matched = set(), set(), 0
    for _, i, j in pairs:
        if i not in used_f and j not in used_t:
            used_f.add(i)
            used_t.add(j)
            matched += 1
    if matched == 0:
        return 0.0
    precision, recall = matched / len(found), matched / len(truth)
    return 2 * precision * recall / (precision + recall)


def gesture_times(rows: Sequence[dict[str, Any]], kind: str) -> list[float]:
    """Times (s) of the gesture layer's ``kind`` events (click, double_click)
    over tracked rows; rows with no finger yet are skipped."""
    from fingermouse.gestures import events_from_track

    found = [r for r in rows if r.get("pip") is not None]
    return [e["t"] for e in events_from_track(found, cursor_events=False) if e["kind"] == kind]


def time_f1(found: Sequence[float], truth: Sequence[float], tolerance_s: float) -> float:
    """F1 of event times matched one-to-one within ``tolerance_s`` seconds."""
    scale = 1000.0  # ms resolution: reuse the integer matcher
    return onset_f1(
        [round(f * scale) for f in found],
        [round(t * scale) for t in truth],
        tolerance=int(tolerance_s * scale),
    )


def _p95(errors: Sequence[float]) -> float:
    """95th percentile; inf (not nan, no warning) when it falls among unfound frames."""
    with np.errstate(invalid="ignore"):
        v = float(np.percentile(errors, 95))
    return float("inf") if np.isnan(v) else v


def score_track(rows: Sequence[dict[str, Any]], truth: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Metrics of tracked rows (JSONL dicts) against ground-truth rows, frame by frame."""
    if len(rows) != len(truth):
        raise ValueError(f"{len(rows)} tracked rows for {len(truth)} truth rows")
    ok, pip_err, tip_err, th1, th2, key_ok = [], [], [], [], [], []
    first_fail = None
    for r, t in zip(rows, truth, strict=True):
        if not t.get("visible", True):
            continue
        length = float(np.linalg.norm(np.subtract(t["pip"], t["mcp"])))  # this frame's
        if r["pip"] is None:  # not found (yet): an untracked frame with unbounded error
            e_pip = e_tip = float("inf")
            r = r | {"theta1_deg": 0.0, "theta2_deg": 0.0}
        else:
            e_pip = float(np.linalg.norm(np.subtract(r["pip"], t["pip"])))
            e_tip = float(np.linalg.norm(np.subtract(r["tip"], t["tip"])))
        good = e_pip < 0.35 * length and e_tip < 0.35 * length
        if not good and first_fail is None:
            first_fail = int(t["frame"])
        ok.append(good)
        pip_err.append(e_pip)
        tip_err.append(e_tip)
        th1.append(abs(r["theta1_deg"] - t["theta1_deg"]))
        th2.append(abs(r["theta2_deg"] - t["theta2_deg"]))
        key_ok.append(r["key"] == t["key"])
    return {
        "tracked": float(np.mean(ok)),
        "fail": first_fail,
        "pip_med": float(np.median(pip_err)),
        "tip_p95": _p95(tip_err),
        "th1": float(np.mean(th1)),
        "th2": float(np.mean(th2)),
        "key": float(np.mean(key_ok)),
        "click_f1": onset_f1(
            key_onsets([r["key"] for r in rows]), key_onsets([t["key"] for t in truth])
        ),
        # gesture layer on the track against the gesture layer on the truth
        "clk_f1": time_f1(gesture_times(rows, "click"), gesture_times(truth, "click"), 0.1),
        "dbl_f1": time_f1(
            gesture_times(rows, "double_click"), gesture_times(truth, "double_click"), 0.1
        ),
    }


def run_scene(
    frames: Sequence[np.ndarray],
    truth: Sequence[dict[str, Any]],
    params: TrackerParams,
    init: str = "true",
) -> tuple[list[dict[str, Any]], float]:
    """Track pre-rendered frames; returns rows and fps.

    ``init="true"`` (or ``"truth"``) starts from the true pose of frame 0 (no re-detection);
    ``init="auto"`` finds the finger by itself and again after losing it
    (``fingermouse.autoinit``), as ``fingermouse track`` does by default.
    """
    if init == "auto":
        from fingermouse.autoinit import auto_finder

        confident_finder = auto_finder()  # the learned detector first, then find_finger

        tracker = FingerTracker(params, detector=confident_finder)
    else:
        tracker = FingerTracker(params)
    rows: list[dict[str, Any]] = []
    started = False
    t0 = time.process_time()
    for i, (frame, t) in enumerate(zip(frames, truth, strict=True)):
        if started:
            rows.append(tracker.update(frame, t["t"]).to_json())
            continue
        if init == "auto":
            found = confident_finder(frame)
            pose = found.to_init() if found is not None else None
        else:
            pose = {k: t[k] for k in JOINT_NAMES} | {"flex_sign": t.get("flex_sign")}
        if pose is None:
            rows.append(FingerState.not_found(i, t["t"]).to_json())
            continue
        state = tracker.initialize(
            frame, pose, pose.get("flex_sign"), frame_index=i, t=t["t"], key_armed=init != "auto"
        )
        rows.append(state.to_json() | {"t": t["t"]})  # (the first row's t unrounded)
        started = True
    elapsed = time.process_time() - t0
    return rows, len(frames) / max(elapsed, 1e-9)


COLUMNS = ("tracked", "fail", "pip_med", "tip_p95", "th1", "th2", "key", "click_f1", "fps")


def format_row(scene: str, method: str, m: dict[str, Any]) -> str:
    fail = "-" if m["fail"] is None else str(m["fail"])
    return (
        f"{scene:12s} {method:6s} {m['tracked']:7.3f} {fail:>5s} {m['pip_med']:7.2f} "
        f"{m['tip_p95']:7.1f} {m['th1']:5.1f} {m['th2']:5.1f} {m['key']:5.3f} "
        f"{m['click_f1']:8.3f} {m['clk_f1']:6.3f} {m['dbl_f1']:6.3f} {m['fps']:6.0f}"
    )


HEADER = (
    f"{'scene':12s} {'method':6s} {'tracked':>7s} {'fail':>5s} {'pip_med':>7s} "
    f"{'tip_p95':>7s} {'th1':>5s} {'th2':>5s} {'key':>5s} {'click_f1':>8s} {'clk_f1':>6s} "
    f"{'dbl_f1':>6s} {'fps':>6s}"
)


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scene",
        action="append",
        choices=sorted(synth.STANDARD_SCENES),
        help="scene to run (repeatable; default: all)",
    )
    parser.add_argument(
        "--method",
        action="append",
        choices=METHODS,
        help="method to run (repeatable; default: all)",
    )
    parser.add_argument("--frames", type=int, help="shorten every scene to this many frames")
    parser.add_argument("--samples", type=int, default=50)
    parser.add_argument(
        "--seed",
        type=int,
        nargs="+",
        default=[0],
        help="tracker seed(s); with several, rows are labelled scene/sSEED and a "
        "worst-case line per scene and method follows",
    )
    parser.add_argument(
        "--scene-seed",
        type=int,
        help="render every scene with this seed instead of its own (another clip of the same kind)",
    )
    parser.add_argument(
        "--fps",
        type=float,
        help="render every scene at this frame rate, keeping its duration (default: 30)",
    )
    parser.add_argument(
        "--no-steadiness", action="store_true", help="skip the cursor jitter/lag measurement"
    )
    parser.add_argument(
        "--init",
        default="true",
        choices=["true", "truth", "auto", "both", "refind"],
        help="initial pose: the true one, or found by the detector (which also re-finds "
        "the finger after loss); 'both' (with --family only) tracks each clip both ways; "
        "'refind' (with --family only) starts from the true pose with the detector there "
        "to re-find the finger and for the doubt check",
    )
    parser.add_argument(
        "--real",
        action="store_true",
        help="instead: track the real clips in ../shared/data with --init auto and score "
        "them against MediaPipe Hands (fingermouse.real_eval); skipped where absent",
    )
    parser.add_argument(
        "--family",
        action="append",
        choices=[*synth.FAMILIES, "all"],
        help="instead: the randomised scene family NAME (fingermouse.synth.families; "
        "repeatable, 'all' for every one), one clip per seed of --seeds, scored per clip "
        "and per family (fingermouse.family_eval); --method defaults to svmap here",
    )
    parser.add_argument(
        "--seeds",
        default="tuning",
        help="with --family: 'tuning' (seeds 0-19, default), 'held-out' (1000-1019, never "
        "tuned on), A-B or a comma list",
    )
    parser.add_argument(
        "--overlays",
        metavar="DIR",
        help="with --family: save a small PNG of each clip tracked below 0.98, a few frames "
        "after its first loss or mid-clip if never found (truth green, track red)",
    )


def scene_spec(
    name: str, frames: int | None = None, scene_seed: int | None = None, fps: float | None = None
) -> synth.SceneSpec:
    """The standard scene ``name``, shortened to ``frames``, rendered from
    ``scene_seed`` and at ``fps`` (keeping its duration unless ``frames`` is
    given, as ``fingermouse synth --fps`` does)."""
    spec = synth.STANDARD_SCENES[name]
    if frames:
        spec = synth.quick_scene(name, n_frames=frames)
    if scene_seed is not None:
        spec = dataclasses.replace(spec, seed=scene_seed)
    if fps is not None:
        n = spec.n_frames if frames else max(1, round(spec.duration * fps))
        spec = dataclasses.replace(spec, fps=fps, n_frames=n)
    return spec


def run_cli(args: argparse.Namespace) -> int:
    if getattr(args, "real", False):
        from fingermouse.real_eval import run_from_eval

        return run_from_eval(args)
    if getattr(args, "family", None):
        from fingermouse.family_eval import run_families

        return run_families(args)
    if args.init in ("both", "refind"):
        raise SystemExit(f"fingermouse eval: --init {args.init} needs --family")
    if args.fps is not None and not args.fps > 0:
        raise SystemExit("fingermouse eval: --fps must be positive")
    scenes = args.scene or list(synth.STANDARD_SCENES)
    methods = args.method or list(METHODS)
    seeds = list(args.seed)
    several = len(seeds) > 1
    worst: list[str] = []
    print(HEADER, flush=True)
    for name in scenes:
        spec = scene_spec(name, args.frames, args.scene_seed, args.fps)
        truth = synth.generate_truth(spec)
        frames = list(synth.render_frames(spec, truth))
        runs: dict[str, list[dict[str, Any]]] = {m: [] for m in methods}
        for seed in seeds:
            for method in methods:
                params = TrackerParams(method=method, n_samples=args.samples, seed=seed)
                rows, fps = run_scene(frames, truth, params, args.init)
                metrics = score_track(rows, truth) | {"fps": fps}
                runs[method].append(metrics)
                label = f"{name}/s{seed}" if several else name
                print(format_row(label, method, metrics), flush=True)
        if several:
            for method, ms in runs.items():
                worst.append(
                    f"worst over seeds {seeds}: {name} {method} tracked "
                    f"{min(m['tracked'] for m in ms):.3f}, pip_med "
                    f"{max(m['pip_med'] for m in ms):.2f}, click_f1 "
                    f"{min(m['click_f1'] for m in ms):.3f}, dbl_f1 "
                    f"{min(m['dbl_f1'] for m in ms):.3f}"
                )
    for line in worst:
        print(line)
    if not args.no_steadiness:
        from fingermouse.steadiness import measure_steadiness

        for seed in seeds:
            line = measure_steadiness(params=TrackerParams(n_samples=args.samples, seed=seed))
            print((f"seed {seed}: " if several else "") + line.line(), flush=True)
    return 0

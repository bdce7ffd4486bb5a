"""``fingermouse eval --family NAME``: the tracker on the randomised scene families.

Every clip of :func:`fingermouse.synth.family_scene` for the chosen seeds is
rendered (frame by frame, never held whole in memory) and tracked, from the
true first pose (``--init truth``, as ``fingermouse eval --init true``: no
detector, so after a loss or a leave only the tracker's own search can find
the finger again) or finding the finger by itself and again after losing it
(``--init auto``, as ``fingermouse track`` does); ``--init both`` renders
each clip once and does both. ``--init refind`` starts from the true first
pose as ``truth`` does, but with ``--init auto``'s detector there to re-find
the finger after a loss or a leave and for the doubt check: it separates
what the tracker loses from what the finder gets wrong at the start.
Printed per clip:

* ``lost``: the first visible untracked frame after the first tracked one
  (``-`` if none; with ``--init auto`` ``fail`` is the first frame, on which
  nothing is output yet, so ``lost`` tells more);
* ``tracked``, ``fail``, ``click_f1``, ``clk_f1``, ``dbl_f1``, ``pip_med``:
  as in ``fingermouse eval`` (:func:`fingermouse.evaluate.score_track`);
  ``click_f1`` is the F1 of key-down onsets within +-3 frames, ``dbl_f1`` that
  of the gesture layer's double clicks within 0.1 s;
* ``down_out``: frames with the key down while the finger is out of view (no
  joint inside the image), which should be 0;
* ``refind``: frames from the finger's return (the first frame after it was
  out of view with all joints inside again) to the first tracked frame
  (``-`` when the clip does not leave, ``never`` when it is not found again);
* ``fps``: frames per CPU second of the tracker alone (rendering excluded).

Then per family and seed set (tuning and held-out are never pooled): the
number of clips, mean and worst tracked (and which clip), mean and worst
click F1, mean double-click F1, the clips with a key down out of view, the
slowest re-find, and whether the issue-14 targets are met: with ``--init
auto``, mean tracked >= 0.97, worst >= 0.90, mean click F1 >= 0.95, no key
down out of view and every re-find within 10 frames; with ``--init truth``,
every clip >= 0.98 tracked; with ``--init refind``, both the latter and
``auto``'s key-down and re-find targets.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fingermouse import synth
from fingermouse.synth.families import seed_set

REFIND_TARGET = 10
AUTO_MEAN, AUTO_WORST, F1_TARGET, TRUTH_EVERY = 0.97, 0.90, 0.95, 0.98


class _TimedFrames:
    """Iterate over frames, adding the CPU time spent producing them to ``seconds``."""

    def __init__(self, frames: Iterable[np.ndarray], n: int):
        self._it = iter(frames)
        self._n = n
        self.seconds = 0.0

    def __len__(self) -> int:
        return self._n

    def __iter__(self) -> Iterator[np.ndarray]:
        return self

    def __next__(self) -> np.ndarray:
        t0 = time.process_time()
        try:
            return next(self._it)
        finally:
            self.seconds += time.process_time() - t0


def _joints(row: dict[str, Any]) -> np.ndarray:
    return np.array([row["mcp"], row["pip"], row["dip"], row["tip"]], dtype=float)


def out_of_view(truth: Sequence[dict[str, Any]], width: int, height: int) -> list[bool]:
    """Per frame: no joint of the true finger is inside the image."""
    out = []
    for r in truth:
        P = _joints(r)
        inside = (P[:, 0] >= 0) & (P[:, 0] <= width - 1) & (P[:, 1] >= 0) & (P[:, 1] <= height - 1)
        out.append(not bool(inside.any()))
    return out


def _good(row: dict[str, Any], t: dict[str, Any]) -> bool:
    if row.get("pip") is None:
        return False
    length = float(np.linalg.norm(np.subtract(t["pip"], t["mcp"])))
    e_pip = float(np.linalg.norm(np.subtract(row["pip"], t["pip"])))
    e_tip = float(np.linalg.norm(np.subtract(row["tip"], t["tip"])))
    return e_pip < 0.35 * length and e_tip < 0.35 * length


def leave_metrics(
    rows: Sequence[dict[str, Any]], truth: Sequence[dict[str, Any]], width: int, height: int
) -> dict[str, Any]:
    """``lost`` (the first visible untracked frame after the first tracked one, or
    None), ``down_out`` (key-down frames while out of view), ``refind`` (frames
    from the return to the first tracked frame; None without a leave, -1 if
    never) and ``returns`` (the frame of the return, or None)."""
    lost = None  # the first visible untracked frame after the first tracked one
    started = False
    for r, t in zip(rows, truth, strict=True):
        if not t["visible"]:
            continue
        good = _good(r, t)
        if good:
            started = True
        elif started:
            lost = int(t["frame"])
            break
    return {"lost": lost} | _leave(rows, truth, width, height)


def _leave(
    rows: Sequence[dict[str, Any]], truth: Sequence[dict[str, Any]], width: int, height: int
) -> dict[str, Any]:
    away = out_of_view(truth, width, height)
    down_out = sum(1 for r, a in zip(rows, away, strict=True) if a and r.get("key") == "down")
    if not any(away):
        return {"down_out": down_out, "refind": None, "returns": None}
    last_away = max(i for i, a in enumerate(away) if a)
    ret = next((i for i in range(last_away + 1, len(truth)) if truth[i]["visible"]), None)
    if ret is None:
        return {"down_out": down_out, "refind": None, "returns": None}
    found = next((i for i in range(ret, len(truth)) if _good(rows[i], truth[i])), None)
    return {"down_out": down_out, "refind": -1 if found is None else found - ret, "returns": ret}


def evaluate_clip(
    spec: synth.SceneSpec, init: str, method: str = "svmap", tracker_seed: int = 0,
    samples: int = 50, frames: Sequence[np.ndarray] | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Track and score one clip (rendered here, frame by frame, unless ``frames``
    are given); the metrics of the module docstring plus ``rows``."""
    from fingermouse.evaluate import run_scene, score_track
    from fingermouse.tracker import TrackerParams

    truth = synth.generate_truth(spec)
    timed = _TimedFrames(synth.render_frames(spec, truth) if frames is None else frames, len(truth))
    params = TrackerParams(method=method, n_samples=samples, seed=tracker_seed)
    t0 = time.process_time()
    if init == "refind":
        rows = run_true_refind(timed, truth, params)
    else:
        rows, _ = run_scene(timed, truth, params, "auto" if init == "auto" else "true")
    cpu = time.process_time() - t0 - timed.seconds
    m = score_track(rows, truth)
    m |= leave_metrics(rows, truth, spec.width, spec.height)
    m["fps"] = len(truth) / max(cpu, 1e-9)
    m["rows"] = rows
    return m


def run_true_refind(
    frames: Iterable[np.ndarray], truth: Sequence[dict[str, Any]], params: Any
) -> list[dict[str, Any]]:
    """Track from the true pose of frame 0 (the key armed, as any given
    start), with ``--init auto``'s finder (:func:`fingermouse.autoinit.auto_finder`)
    as the tracker's detector: it re-finds the finger after a loss and
    answers the doubt check. The finder is told a track has started, as
    after a start of its own (the motion frames forgotten, the colour search
    unlike the background left out)."""
    from fingermouse.autoinit import auto_finder
    from fingermouse.geometry import JOINT_NAMES
    from fingermouse.tracker import FingerTracker

    finder = auto_finder()
    finder.started = True
    reset = getattr(finder.fallback, "reset", None)
    if reset is not None:
        reset()
    tracker = FingerTracker(params, detector=finder)
    rows: list[dict[str, Any]] = []
    for i, (frame, t) in enumerate(zip(frames, truth, strict=True)):
        if i:
            rows.append(tracker.update(frame, t["t"]).to_json())
            continue
        pose = {k: t[k] for k in JOINT_NAMES}
        state = tracker.initialize(
            frame, pose, t.get("flex_sign"), frame_index=0, t=t["t"], key_armed=True
        )
        rows.append(state.to_json() | {"t": t["t"]})
    return rows


HEADER = (
    f"{'clip':20s} {'set':8s} {'init':6s} {'tracked':>7s} {'fail':>5s} {'lost':>5s} "
    f"{'click_f1':>8s} "
    f"{'clk_f1':>6s} {'dbl_f1':>6s} {'down_out':>8s} {'refind':>6s} {'pip_med':>7s} {'fps':>5s}"
)


def format_clip(name: str, sset: str, init: str, m: dict[str, Any]) -> str:
    fail = "-" if m["fail"] is None else str(m["fail"])
    lost = "-" if m["lost"] is None else str(m["lost"])
    refind = {None: "-", -1: "never"}.get(m["refind"], str(m["refind"]))
    return (
        f"{name:20s} {sset:8s} {init:6s} {m['tracked']:7.3f} {fail:>5s} {lost:>5s} "
        f"{m['click_f1']:8.3f} "
        f"{m['clk_f1']:6.3f} {m['dbl_f1']:6.3f} {m['down_out']:8d} {refind:>6s} "
        f"{m['pip_med']:7.2f} {m['fps']:5.0f}"
    )


def summarise(family: str, sset: str, init: str, clips: list[tuple[str, dict[str, Any]]]) -> str:
    """The per-family line(s): means, worst cases and the target check."""
    tr = np.array([m["tracked"] for _, m in clips])
    f1 = np.array([m["click_f1"] for _, m in clips])
    dbl = np.array([m["dbl_f1"] for _, m in clips])
    worst = clips[int(np.argmin(tr))][0]
    worst_f1 = clips[int(np.argmin(f1))][0]
    down = [n for n, m in clips if m["down_out"] > 0]
    refinds = [(n, m["refind"]) for n, m in clips if m["refind"] is not None]
    never = [n for n, r in refinds if r < 0]
    slow = max((r for _, r in refinds if r >= 0), default=None)
    if init == "auto":
        checks = {
            f"mean tracked >= {AUTO_MEAN}": tr.mean() >= AUTO_MEAN,
            f"worst >= {AUTO_WORST}": tr.min() >= AUTO_WORST,
            f"click F1 >= {F1_TARGET}": f1.mean() >= F1_TARGET,
            "no key down out of view": not down,
            f"re-found within {REFIND_TARGET}": not never and (slow or 0) <= REFIND_TARGET,
        }
    else:
        checks = {f"every clip >= {TRUTH_EVERY}": tr.min() >= TRUTH_EVERY}
    if init == "refind":
        checks["no key down out of view"] = not down
        checks[f"re-found within {REFIND_TARGET}"] = not never and (slow or 0) <= REFIND_TARGET
    failed = [k for k, ok in checks.items() if not ok]
    lines = [
        f"family {family} {sset} --init {init}: {len(clips)} clips, tracked mean "
        f"{tr.mean():.3f} worst {tr.min():.3f} ({worst}), click_f1 mean {f1.mean():.3f} "
        f"worst {f1.min():.3f} ({worst_f1}), dbl_f1 mean {dbl.mean():.3f}",
        f"  key down out of view: {len(down)} clips {down or ''}; re-find after return: "
        f"{len(refinds)} clips, slowest {slow if slow is not None else '-'} frames, "
        f"never {never or 0}",
        "  targets: " + ("all met" if not failed else "NOT met: " + "; ".join(failed)),
    ]
    return "\n".join(lines)


def save_overlay(
    spec: synth.SceneSpec, rows: Sequence[dict[str, Any]], frame: int, path: Path
) -> None:
    """The clip's frame ``frame`` with the true finger (green) and the tracked one (red)."""
    import cv2

    truth = synth.generate_truth(spec)
    img = None
    for i, f in enumerate(synth.render_frames(spec, truth)):
        if i == frame:
            img = f.copy()
            break
    if img is None:
        return
    P = np.round(_joints(truth[frame])).astype(np.int32)
    cv2.polylines(img, [P], False, (0, 220, 0), 2, cv2.LINE_AA)
    r = rows[frame]
    if r.get("pip") is not None:
        Q = np.round(_joints(r)).astype(np.int32)
        cv2.polylines(img, [Q], False, (0, 0, 255), 2, cv2.LINE_AA)
        for q in Q:
            cv2.circle(img, tuple(int(v) for v in q), 3, (0, 0, 255), -1, cv2.LINE_AA)
    label = f"{spec.name} frame {frame}"
    cv2.putText(img, label, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, label, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    small = cv2.resize(img, (spec.width // 2, spec.height // 2), interpolation=cv2.INTER_AREA)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), small)


def run_families(args: argparse.Namespace) -> int:
    """``fingermouse eval --family``: every requested family and seed, then the summaries."""
    families = list(synth.FAMILIES) if "all" in args.family else list(dict.fromkeys(args.family))
    try:
        seeds = synth.parse_seeds(args.seeds)
    except ValueError as exc:
        raise SystemExit(f"fingermouse eval: {exc}") from None
    inits = {"auto": ["auto"], "both": ["auto", "truth"], "refind": ["refind"]}.get(
        args.init, ["truth"]
    )
    method = (args.method or ["svmap"])[0]
    tracker_seed = args.seed[0]
    overlays = Path(args.overlays) if getattr(args, "overlays", None) else None
    summaries: list[str] = []
    print(HEADER, flush=True)
    for family in families:
        by_set: dict[tuple[str, str], list[tuple[str, dict[str, Any]]]] = {}
        for seed in seeds:
            over: dict[str, Any] = {}
            if args.frames:
                over["n_frames"] = args.frames
            spec = synth.family_scene(family, seed, **over)
            sset = seed_set(seed)
            # with both starts, render once and track the same frames twice
            frames = list(synth.render_frames(spec)) if len(inits) > 1 else None
            for init in inits:
                m = evaluate_clip(spec, init, method, tracker_seed, args.samples, frames)
                print(format_clip(spec.name, sset, init, m), flush=True)
                if overlays is not None and m["tracked"] < TRUTH_EVERY:
                    # a little after the loss (mid-clip when it never started)
                    lost = m["lost"] if m["lost"] is not None else spec.n_frames // 2 - 5
                    frame = min(lost + 5, spec.n_frames - 1)
                    save_overlay(spec, m["rows"], frame, overlays / f"{spec.name}_{init}.png")
                m.pop("rows")
                by_set.setdefault((sset, init), []).append((spec.name, m))
            del frames
        for (sset, init), clips in sorted(by_set.items()):
            summaries.append(summarise(family, sset, init, clips))
    for s in summaries:
        print(s, flush=True)
    return 0

"""Start-up candidates of ``--init auto`` and their provisional tracks (issue 14, session 10).

For each family clip (tuning seeds only), the finder of ``--init auto``
(``hand_detector.StableFinder`` over ``autoinit.ModelFinder``; the learned
detector left out: it never gives a confident finger on the rendered hands)
is asked frame by frame over the first ``--search`` frames. Every start it
would give is recorded and then refused, so that the next one is seen too
(the motion cue's frames are kept, as before a start). Each candidate is
scored against the truth (right: PIP and tip within 0.35 proximal lengths
and the right flexion side) and tracked provisionally ``--track`` frames
forward and back by a fresh tracker. Then start rules are replayed on the
candidates: which clips would start right, wrong, or not at all::

    python tools/start_candidates.py --family desk --family skin_surfaces --frames 90 \
        --out /tmp/cands.json
    python tools/start_candidates.py --replay /tmp/cands.json

The replay also gives the AUC (right against wrong candidates) of each
provisional-track statistic: the minimum and mean confidence forward and
back, the drift of the proximal length, and the range of the joint angles
(theta1 + theta2) forward.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from typing import Any

import numpy as np


def _track(frames, i, order, det, truth) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    from fingermouse.family_eval import _good
    from fingermouse.tracker import FingerTracker, TrackerParams

    tr = FingerTracker(TrackerParams(method="svmap", n_samples=50, seed=0))
    tr.initialize(frames[i], det.to_init(), det.flex_sign, frame_index=i, key_armed=False)
    out: dict[str, list[Any]] = {"conf": [], "good": [], "lens": [], "th": []}
    for j in order:
        s = tr.update(frames[j])
        out["conf"].append(round(float(s.confidence), 3))
        out["good"].append(bool(_good(s.to_json(), truth[j])) if truth[j]["visible"] else None)
        out["lens"].append(round(float(np.linalg.norm(s.points[1] - s.points[0])), 1))
        out["th"].append([round(float(s.theta1_deg), 1), round(float(s.theta2_deg), 1)])
    return out


def collect(families: list[str], seeds: list[int], n_frames: int, search: int, k: int) -> list:
    from fingermouse import synth
    from fingermouse.autoinit import ModelFinder
    from fingermouse.family_eval import _good
    from fingermouse.hand_detector import StableFinder

    out = []
    for fam in families:
        for seed in seeds:
            spec = synth.family_scene(fam, seed, n_frames=n_frames)
            truth = synth.generate_truth(spec)
            frames = list(synth.render_frames(spec, truth))
            model = ModelFinder(0.6)
            model.reset = lambda: None  # type: ignore[method-assign]  # (no start is kept)
            finder = StableFinder(0.6, fallback=model)
            finder.learned = False
            for i in range(min(search, len(frames))):
                found = finder(frames[i])
                if found is None:
                    continue
                # refused: the finder looks for the next start from scratch
                finder.started = False
                finder._last_fallback, finder._run, finder._start = None, 0, None
                t = truth[i]
                right = bool(
                    t["visible"]
                    and _good(found.to_init(), t)
                    and found.flex_sign == t.get("flex_sign", found.flex_sign)
                )
                true_len = float(np.linalg.norm(np.subtract(t["pip"], t["mcp"])))
                ahead = range(i + 1, min(i + 1 + k, len(frames)))
                rec = {
                    "clip": spec.name, "i": i, "motion": "outline" in found.cues,
                    "score": round(float(found.score), 3), "right": right, "key": t["key"],
                    "true_proximal": round(true_len, 1),
                    "proximal": round(float(np.linalg.norm(found.points[1] - found.points[0])), 1),
                    "fwd": _track(frames, i, ahead, found, truth),
                }  # fmt: skip
                back = list(range(i - 1, max(i - 1 - k, -1), -1))
                if back:
                    rec["bwd"] = _track(frames, i, back, found, truth)
                out.append(rec)
            n = sum(1 for r in out if r["clip"] == spec.name)
            print(f"{spec.name}: {n} candidate starts", flush=True)
    return out


def _auc(pos: list[float], neg: list[float]) -> float:
    p, n = np.asarray(pos, float)[:, None], np.asarray(neg, float)[None, :]
    return float(np.mean((p > n) + 0.5 * (p == n)))


def _joint_range(r: dict[str, Any]) -> float:
    return float(np.ptp([a + b for a, b in r["fwd"]["th"]]))


STATS: dict[str, Callable[[dict[str, Any]], float | None]] = {
    "score": lambda r: r["score"],
    "fwd_min_conf": lambda r: min(r["fwd"]["conf"]),
    "fwd_mean_conf": lambda r: float(np.mean(r["fwd"]["conf"])),
    "bwd_min_conf": lambda r: min(r["bwd"]["conf"]) if "bwd" in r else None,
    "fwd_length_drift": lambda r: -abs(r["fwd"]["lens"][-1] / r["proximal"] - 1),
    "fwd_joint_range": _joint_range,
}

RULES: dict[str, Callable[[dict[str, Any]], bool]] = {
    "the first candidate (as now)": lambda r: True,
    "fwd min confidence >= 0.8": lambda r: min(r["fwd"]["conf"]) >= 0.8,
    "fwd min confidence >= 0.9": lambda r: min(r["fwd"]["conf"]) >= 0.9,
    "found by motion: joint range >= 20 deg": lambda r: not r["motion"] or _joint_range(r) >= 20,
    "found by motion: joint range >= 30 deg": lambda r: not r["motion"] or _joint_range(r) >= 30,
}


def replay(cands: list[dict[str, Any]], clips: list[str]) -> None:
    for name, f in STATS.items():
        for src in ("motion", "colour", "all"):
            s = [r for r in cands if src == "all" or r["motion"] == (src == "motion")]
            pos = [v for r in s if r["right"] and (v := f(r)) is not None]
            neg = [v for r in s if not r["right"] and (v := f(r)) is not None]
            if pos and neg:
                print(
                    f"{name:17s} {src:6s} AUC {_auc(pos, neg):.2f}  right median "
                    f"{np.median(pos):.2f}, wrong {np.median(neg):.2f} ({len(pos)} / {len(neg)})"
                )
    for name, rule in RULES.items():
        res = {"right": 0, "wrong": 0, "none": 0}
        for c in clips:
            acc = next((r for r in cands if r["clip"] == c and rule(r)), None)
            res["none" if acc is None else "right" if acc["right"] else "wrong"] += 1
        print(f"{name:40s} starts right {res['right']}, wrong {res['wrong']}, none {res['none']}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", action="append", default=[])
    ap.add_argument("--seeds", default="0-19", help="tuning seeds only (default 0-19)")
    ap.add_argument("--frames", type=int, default=90, help="clip length (a cut is another clip)")
    ap.add_argument("--search", type=int, default=45, help="frames searched for starts")
    ap.add_argument("--track", type=int, default=8, help="provisional frames forward and back")
    ap.add_argument("--out", default="start_candidates.json")
    ap.add_argument("--replay", help="replay rules on a file written by a run")
    args = ap.parse_args(argv)
    if args.replay:
        data = json.load(open(args.replay))
        replay(data["candidates"], data["clips"])
        return 0
    from fingermouse.synth import family_scene
    from fingermouse.synth.families import parse_seeds, seed_set

    seeds = parse_seeds(args.seeds)
    if any(seed_set(s) != "tuning" for s in seeds):
        raise SystemExit("tuning seeds only: held-out seeds are not looked at")
    fams = args.family or ["desk", "skin_surfaces"]
    cands = collect(fams, seeds, args.frames, args.search, args.track)
    clips = [family_scene(f, s, n_frames=args.frames).name for f in fams for s in seeds]
    with open(args.out, "w") as fh:
        json.dump({"clips": clips, "candidates": cands}, fh)
    replay(cands, clips)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

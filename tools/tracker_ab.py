"""Tracker settings A/B from the true start, frames rendered once (issue 14, session 17).

    python tools/tracker_ab.py family camera tuning '{"base": {}, "w": {"w_tip": 4}}'
    python tools/tracker_ab.py standard fast_blur 0,1,2,3,4 '{"wt4": {"w_tip": 4}}' --fps 15
    python tools/tracker_ab.py losses camera tuning          # the loss table

Variants are flat settings (``TrackerParams.from_flat``); ``family`` takes a
family and seeds (``tuning``, ``A-B``, a comma list; 90 frames as
``fingermouse eval --family F --frames 90``) and tracks with tracker seed 0;
``standard`` takes standard scenes (``all`` or a comma list) and tracker
seeds. ``losses`` tracks with the default settings and prints, per run of
untracked frames (PIP or tip 0.35 L or more off), what the hand does where
it starts: the largest change of its scale (|log| per frame) and its MCP's
move (proximal lengths per frame) over the frame before and the first, its
turn (degrees per frame), and a kind: a return after leaving the view, a zoom
(>= 0.04 a frame), a fast move (>= 0.45 L a frame), a press, or other.
"""

from __future__ import annotations

import argparse
import json
import math
from collections import defaultdict

import numpy as np

from fingermouse import synth
from fingermouse.evaluate import run_scene, scene_spec, score_track
from fingermouse.family_eval import _good
from fingermouse.tracker import TrackerParams


def _joints(row: dict) -> np.ndarray:
    return np.array([row[k] for k in ("mcp", "pip", "dip", "tip")], dtype=float)


def _runs(frames: list[int]) -> list[tuple[int, int]]:
    out: list[tuple[int, int]] = []
    for f in frames:
        if out and out[-1][1] == f - 1:
            out[-1] = (out[-1][0], f)
        else:
            out.append((f, f))
    return out


def _kind(truth: list[dict], a: int) -> tuple[str, float, float, float]:
    if a > 0 and not truth[a - 1]["visible"]:
        return "return after leaving", math.nan, math.nan, math.nan
    ks = range(max(a - 1, 1), a + 1)
    length = float(np.linalg.norm(_joints(truth[a])[1] - _joints(truth[a])[0]))
    zoom = max(abs(math.log(truth[k]["scale"] / truth[k - 1]["scale"])) for k in ks)
    move = max(
        float(np.linalg.norm(_joints(truth[k])[0] - _joints(truth[k - 1])[0])) / length for k in ks
    )
    turn = max(abs(truth[k]["hand_angle_deg"] - truth[k - 1]["hand_angle_deg"]) for k in ks)
    bend = abs(truth[a]["theta1_deg"] - truth[a - 1]["theta1_deg"]) > 5 if a else False
    if zoom >= 0.04:
        kind = "zoom"
    elif move >= 0.45:
        kind = "fast move"
    elif truth[a]["key"] == "down" or bend:
        kind = "press"
    else:
        kind = "other"
    return kind, zoom, move, turn


def losses(family: str, seeds: list[int]) -> None:
    frames_lost: dict[str, int] = defaultdict(int)
    for seed in seeds:
        spec = synth.family_scene(family, seed, n_frames=90)
        truth = synth.generate_truth(spec)
        rows, _ = run_scene(list(synth.render_frames(spec, truth)), truth, TrackerParams(), "true")
        bad = [i for i, (r, t) in enumerate(zip(rows, truth, strict=True))
               if t["visible"] and not _good(r, t)]  # fmt: skip
        tracked = score_track(rows, truth)["tracked"]
        for a, b in _runs(bad):
            kind, zoom, move, turn = _kind(truth, a)
            n = sum(1 for f in range(a, b + 1) if truth[f]["visible"])
            frames_lost[kind] += n
            print(
                f"{spec.name} {spec.fps:.0f} fps tracked {tracked:.3f} frames {a}-{b} ({n}): "
                f"zoom {zoom:.3f} move {move:.2f} L turn {turn:.1f} deg: {kind}",
                flush=True,
            )
    print("untracked frames by kind:", dict(frames_lost))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["family", "standard", "losses"])
    ap.add_argument("name", help="family, or standard scenes (all or a comma list)")
    ap.add_argument("seeds", help="family seeds, or tracker seeds (comma list)")
    ap.add_argument("variants", nargs="?", default='{"default": {}}', help="JSON name -> settings")
    ap.add_argument("--fps", type=float, default=None, help="standard scenes at this frame rate")
    args = ap.parse_args()
    if args.what == "losses":
        losses(args.name, synth.parse_seeds(args.seeds))
        return
    variants = json.loads(args.variants)
    means: dict[str, list[float]] = {k: [] for k in variants}
    if args.what == "family":
        clips = [(synth.family_scene(args.name, s, n_frames=90), [0]) for s in
                 synth.parse_seeds(args.seeds)]  # fmt: skip
    else:
        names = list(synth.STANDARD_SCENES) if args.name == "all" else args.name.split(",")
        seeds = [int(s) for s in args.seeds.split(",")]
        clips = [(scene_spec(n, None, None, args.fps), seeds) for n in names]
    for spec, seeds in clips:
        truth = synth.generate_truth(spec)
        frames = list(synth.render_frames(spec, truth))
        for name, flat in variants.items():
            tracked = []
            for s in seeds:
                rows, _ = run_scene(frames, truth, TrackerParams.from_flat({**flat, "seed": s}))
                tracked.append(score_track(rows, truth)["tracked"])
            means[name].append(float(np.mean(tracked)))
            each = " ".join(f"{t:.3f}" for t in tracked)
            print(f"{spec.name} {name}: {np.mean(tracked):.3f} ({each})", flush=True)
    for name, v in means.items():
        a = np.array(v)
        good = int((a >= 0.98).sum())
        print(f"{name}: mean {a.mean():.3f}, worst {a.min():.3f}, >= 0.98: {good}/{len(a)}")


if __name__ == "__main__":
    main()

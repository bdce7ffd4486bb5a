"""A/B of ``--init auto``'s start-up rules on the scene families, in one process.

    python tools/finder_start_ab.py --family desk --family skin_surfaces --seeds tuning --frames 90
    python tools/finder_start_ab.py --family clutter --seeds held-out --variant off:PALM_SCALE=0

Other work in the same tree (the tracker's) moves whole clips between runs
made an hour apart, so both variants run here on the same imported code and
the same rendered frames. For each clip, each variant's finder
(:func:`fingermouse.autoinit.auto_finder`) runs to its first start; the start-up
rules of :mod:`fingermouse.finder_watch` act only before a start, so clips whose
first starts (frame and points) are the same track the same, and each clip is
tracked (:func:`fingermouse.family_eval.evaluate_clip`) once per distinct first
start. A variant is ``NAME:CONST=VALUE,...`` of ``finder_watch``'s module
constants; ``on`` (the defaults) is always run. Prints a JSON line per clip and
per family: mean tracked, mean click F1, clips with a key down out of view,
clips never re-found.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np

from fingermouse import autoinit, synth
from fingermouse import finder_watch as fw
from fingermouse.family_eval import evaluate_clip


def parse_variant(text: str) -> tuple[str, dict[str, Any]]:
    name, _, sets = text.partition(":")
    out: dict[str, Any] = {}
    for item in filter(None, sets.split(",")):
        key, _, value = item.partition("=")
        if not hasattr(fw, key):
            raise SystemExit(f"finder_watch has no {key}")
        out[key] = type(getattr(fw, key))(json.loads(value.lower()))  # a number or true/false
    return name, out


def first_start(frames: list[np.ndarray]) -> tuple[int, tuple[float, ...]] | None:
    finder = autoinit.auto_finder()
    for i, frame in enumerate(frames):
        got = finder(frame)
        if got:
            return i, tuple(np.round(np.asarray(got.points, float), 2).ravel())
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--family", action="append", required=True)
    ap.add_argument("--seeds", default="tuning")
    ap.add_argument("--frames", type=int, help="cut every clip to this many frames")
    ap.add_argument("--variant", action="append", default=[], help="NAME:CONST=VALUE,...")
    args = ap.parse_args(argv)
    variants = dict(parse_variant(v) for v in args.variant or ["off:PALM_SCALE=0"])
    variants.setdefault("on", {})
    consts = {k for v in variants.values() for k in v}
    defaults = {k: getattr(fw, k) for k in consts}

    def use(name: str) -> None:
        for k, v in defaults.items():
            setattr(fw, k, v)
        for k, v in variants[name].items():
            setattr(fw, k, v)

    for family in args.family:
        rows: dict[str, list[dict[str, Any]]] = {v: [] for v in variants}
        for seed in synth.parse_seeds(args.seeds):
            over = {"n_frames": args.frames} if args.frames else {}
            spec = synth.family_scene(family, seed, **over)
            frames = list(synth.render_frames(spec))
            starts, cache, res = {}, {}, {}
            for v in variants:
                use(v)
                starts[v] = first_start(frames)
            for v in variants:
                if starts[v] not in cache:
                    use(v)
                    m = evaluate_clip(spec, "auto", frames=frames)
                    cache[starts[v]] = {
                        k: m[k] for k in ("tracked", "click_f1", "down_out", "refind")
                    }
                res[v] = cache[starts[v]]
                rows[v].append(res[v])
            first = {v: None if s is None else s[0] for v, s in starts.items()}
            print(json.dumps({"clip": spec.name, "first_start": first, "same": len(cache) == 1,
                              "res": res}), flush=True)  # fmt: skip
        use("on")
        summary = {
            v: {
                "tracked": round(float(np.mean([r["tracked"] for r in rs])), 3),
                "click_f1": round(float(np.mean([r["click_f1"] for r in rs])), 3),
                "key_down_out": sum(r["down_out"] > 0 for r in rs),
                "never_refound": sum(r["refind"] == -1 for r in rs),
            }
            for v, rs in rows.items()
        }
        print(json.dumps({"family": family, "seeds": args.seeds, "summary": summary}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

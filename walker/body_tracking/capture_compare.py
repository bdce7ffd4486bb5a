"""``walker capture --tracker hwta`` against ``--tracker svmap`` on the walker scenes.

``python -m walker.body_tracking.capture_compare [--scenes NAME...]`` renders
each standard walker scene (:data:`walker.synth.STANDARD_WALKER_SCENES`),
captures it with each tracker and prints the tracked joint-angle RMSE against
the truth over the clip (differences wrapped to +-180 deg), the period and
the phase. With ``--tracker svmap``
only the angles over the walker span change (anchors, period and phase come
from recognition and the hwta's events either way). ``--per-angle`` adds each
angle's RMSE; ``--hidden-from-prior none`` turns off the prior's angles for
hidden parts (:data:`walker.body_tracking.capture_hook.HIDDEN_FROM_PRIOR`).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from walker.body import ANGLE_NAMES

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    from walker.capture import capture
    from walker.synth import STANDARD_WALKER_SCENES, write_scene

    ap = argparse.ArgumentParser(
        prog="python -m walker.body_tracking.capture_compare", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--scenes", nargs="*", default=list(STANDARD_WALKER_SCENES))
    ap.add_argument("--trackers", nargs="*", default=["hwta", "svmap"])
    ap.add_argument("--per-angle", action="store_true", help="also print each angle's RMSE (deg)")
    ap.add_argument(
        "--hidden-from-prior",
        default=None,
        help="capture_hook.HIDDEN_FROM_PRIOR for the svmap runs (a fraction, or 'none')",
    )
    args = ap.parse_args(argv)
    if args.hidden_from_prior is not None:
        from walker.body_tracking import capture_hook

        v = args.hidden_from_prior
        capture_hook.HIDDEN_FROM_PRIOR = None if v.lower() == "none" else float(v)
    print(
        f"{'scene':20s} {'tracker':7s} {'rmse deg':>8s} {'period':>7s} {'true':>6s} "
        f"{'phase err':>9s}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for name in args.scenes:
            spec = STANDARD_WALKER_SCENES[name]
            video = write_scene(spec, work / "scenes")
            scene = json.loads((work / "scenes" / f"{name}.scene.json").read_text("utf-8"))
            truth = [
                json.loads(x)
                for x in (work / "scenes" / f"{name}.truth.jsonl").read_text("utf-8").splitlines()
                if x.strip()
            ]
            want = np.array([[r["angles_deg"][n] for n in ANGLE_NAMES] for r in truth])
            for tr in args.trackers:
                res = capture(
                    video,
                    work / tr / name,
                    model="cgm23",
                    progress=False,
                    tracker=tr,
                    resynth=False,
                    overlay=False,
                )
                meta = res.meta
                got = np.array([meta["angles_deg"][n] for n in ANGLE_NAMES]).T
                # the difference of two angles, wrapped to (-180, 180]
                diff = (got - want + 180.0) % 360.0 - 180.0
                rmse = float(np.sqrt(np.mean(diff**2)))
                ph = float((meta["phase"] - scene["phase"] + 0.5) % 1.0 - 0.5)
                print(
                    f"{name:20s} {tr:7s} {rmse:8.2f} {meta['period_frames']:7.2f} "
                    f"{scene['period_frames']:6.2f} {ph:9.3f}",
                    flush=True,
                )
                if args.per_angle:
                    per = np.sqrt(np.mean(diff**2, axis=0))
                    print(
                        "    "
                        + " ".join(f"{n} {v:.1f}" for n, v in zip(ANGLE_NAMES, per, strict=True)),
                        flush=True,
                    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

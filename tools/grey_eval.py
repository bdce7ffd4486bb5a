"""Colourless footage: the finger tracker and the walker capture on grey copies.

::

    python tools/grey_eval.py finger DIR        # grey copies of the real finger clips in DIR
    python -m fingermouse.real_eval --footage DIR
    python tools/grey_eval.py walker [--grey] SCENE ...  # walker eval's capture (video
                                                         # grey) and its half-cycle margin

A greyscale or infrared camera gives frames whose three channels are equal;
here the colour videos are converted (``COLOR_BGR2GRAY``, back to three
channels) and written again with mp4v (docs/fingermouse.md, "Colourless
frames"; docs/benchmarks.md, "Session 15, the lead: grey footage and the
half-cycle vote").
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import cv2

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def grey_copy(src: Path, dst: Path) -> int:
    """``src`` re-encoded grey at ``dst`` (mp4v, same rate and size); frames written."""
    cap = cv2.VideoCapture(str(src))
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    writer, n = None, 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        grey = cv2.cvtColor(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
        if writer is None:
            size = (frame.shape[1], frame.shape[0])
            writer = cv2.VideoWriter(str(dst), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
        writer.write(grey)
        n += 1
    cap.release()
    if writer is not None:
        writer.release()
    return n


def finger(out: Path) -> int:
    from fingermouse import real_eval

    for name, rel in real_eval.CLIPS.items():
        src = real_eval.FOOTAGE / rel
        if not src.is_file():
            print(f"{name}: skipped ({src} is absent)")
            continue
        dst = out / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        print(f"{name}: {grey_copy(src, dst)} frames -> {dst}")
    print(f"now: python -m fingermouse.real_eval --footage {out}")
    return 0


def walker(scenes: list[str], grey: bool) -> int:
    from walker import evaluate as ev

    if grey:
        write = ev.write_scene

        def write_grey(spec, outdir):  # type: ignore[no-untyped-def]
            video = Path(write(spec, outdir))
            tmp = video.with_suffix(".grey.mp4")
            grey_copy(video, tmp)
            tmp.replace(video)
            return video

        ev.write_scene = write_grey
    every = ev._every_scene()
    rows = []
    for name in scenes:
        score, res = ev.evaluate_scene(every[name], tempfile.mkdtemp(), model="auto")
        rows.append(score)
        rec = res.meta["recognition"]
        print(f"{name}: half cycle by {rec['half_cycle_source']}, margin "
              f"{rec['half_cycle_margin']:.2f}")  # fmt: skip
    print(("grey" if grey else "colour") + "\n" + ev.format_table(rows))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    f = sub.add_parser("finger", help="grey copies of the real finger clips")
    f.add_argument("out", type=Path)
    w = sub.add_parser("walker", help="walker eval's capture on (grey) scenes")
    w.add_argument("--grey", action="store_true")
    w.add_argument("scenes", nargs="+")
    args = ap.parse_args(argv)
    if args.what == "finger":
        return finger(args.out)
    return walker(args.scenes, args.grey)


if __name__ == "__main__":
    raise SystemExit(main())

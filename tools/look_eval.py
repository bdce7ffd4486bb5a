"""Footage that looks otherwise: the finger tracker and the walker capture on
copies of their videos made grey, dark, noisy, mirrored or larger.

::

    python tools/look_eval.py finger DIR [--look grey]     # copies of the real finger clips in DIR
    python -m fingermouse.real_eval --footage DIR
    python tools/look_eval.py walker [--look grey] SCENE ...  # walker eval's capture on the copy,
                                                              # and its half-cycle margin

Looks (each written again with mp4v, same rate):

* ``grey``: a greyscale or infrared camera, three equal channels
  (``COLOR_BGR2GRAY`` and back);
* ``dark``: a dim room, the linear light times 0.25 (gamma 2.2), then
  sensor noise of 4 grey levels;
* ``noisy``: Gaussian noise of 10 grey levels;
* ``mirror``: flipped left to right (the walker walks the other way);
* ``big``: enlarged (bilinear) to 1280 pixels on the longer side, as a 720p
  camera would see it (walker eval's 320x240 scenes: 4x).

docs/fingermouse.md, "Colourless frames"; docs/benchmarks.md, "Session 15,
the lead: grey footage and the half-cycle vote".
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


LOOKS = ("grey", "dark", "noisy", "mirror", "big")
#: the longer side of the ``big`` look (px)
BIG_SIDE = 1280


def looked(frame: np.ndarray, look: str, rng: np.random.Generator) -> np.ndarray:
    """``frame`` (BGR uint8) as it would look under ``look`` (see the module doc)."""
    if look == "grey":
        return cv2.cvtColor(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    if look == "mirror":
        return np.ascontiguousarray(frame[:, ::-1])
    if look == "big":
        k = max(1.0, BIG_SIDE / max(frame.shape[:2]))
        return cv2.resize(frame, None, fx=k, fy=k, interpolation=cv2.INTER_LINEAR)
    out = frame.astype(np.float32)
    if look == "dark":
        out = 255.0 * (0.25 * (out / 255.0) ** 2.2) ** (1 / 2.2)
        out += rng.normal(0.0, 4.0, out.shape)
    elif look == "noisy":
        out += rng.normal(0.0, 10.0, out.shape)
    else:
        raise ValueError(f"unknown look {look!r}: expected one of {', '.join(LOOKS)}")
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def copy_with_look(src: Path, dst: Path, look: str) -> int:
    """``src`` re-encoded at ``dst`` with ``look`` (mp4v, same rate); frames written."""
    cap = cv2.VideoCapture(str(src))
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    rng = np.random.default_rng(0)
    writer, n = None, 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        out = looked(frame, look, rng)
        if writer is None:
            size = (out.shape[1], out.shape[0])
            writer = cv2.VideoWriter(str(dst), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
        writer.write(out)
        n += 1
    cap.release()
    if writer is not None:
        writer.release()
    return n


def finger(out: Path, look: str) -> int:
    from fingermouse import real_eval

    for name, rel in real_eval.CLIPS.items():
        src = real_eval.FOOTAGE / rel
        if not src.is_file():
            print(f"{name}: skipped ({src} is absent)")
            continue
        dst = out / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        print(f"{name}: {copy_with_look(src, dst, look)} frames -> {dst}")
    print(f"now: python -m fingermouse.real_eval --footage {out}")
    return 0


def walker(scenes: list[str], look: str | None) -> int:
    from walker import evaluate as ev

    if look is not None:
        write = ev.write_scene

        def write_looked(spec, outdir):  # type: ignore[no-untyped-def]
            video = Path(write(spec, outdir))
            tmp = video.with_suffix(f".{look}.mp4")
            copy_with_look(video, tmp, look)
            tmp.replace(video)
            return video

        ev.write_scene = write_looked
    every = ev._every_scene()
    rows = []
    for name in scenes:
        score, res = ev.evaluate_scene(every[name], tempfile.mkdtemp(), model="auto")
        rows.append(score)
        rec = res.meta["recognition"]
        print(f"{name}: half cycle by {rec['half_cycle_source']}, margin "
              f"{rec['half_cycle_margin']:.2f}")  # fmt: skip
    print((look or "as rendered") + "\n" + ev.format_table(rows))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    f = sub.add_parser("finger", help="copies of the real finger clips")
    f.add_argument("out", type=Path)
    f.add_argument("--look", choices=LOOKS, default="grey")
    w = sub.add_parser("walker", help="walker eval's capture on copies of the scenes")
    w.add_argument("--look", choices=LOOKS, default=None, help="default: as rendered")
    w.add_argument("scenes", nargs="+")
    args = ap.parse_args(argv)
    if args.what == "finger":
        return finger(args.out, args.look)
    return walker(args.scenes, args.look)


if __name__ == "__main__":
    raise SystemExit(main())

"""CPU time of the walker capture's preprocessing (stabilisation and detection), per frame,
this checkout against another one, alternated in one process.

Runs what :func:`walker.capture.pipeline._preprocess` and
:func:`walker.capture.steps._detect` run (the still-camera test, the smoothing blur,
registration, the background mosaic, :func:`walker.detect.detect_walker`) on the
frames of one video, one OpenCV thread, with this checkout's ``walker.stabilize``,
``walker.detect`` and ``walker.detect_masks`` and, with ``--base ROOT``, with those
three modules of the checkout at ``ROOT`` (loaded from their files; everything else,
such as the kernels, from this checkout), alternating round by round. It prints the
best and median CPU ms a frame of the two stages for each, and whether their
outputs (homographies, the mosaic, every detection's box, mask and motion) are
identical::

    python tools/walker_preprocess_time.py VIDEO --base /work/base --rounds 6

On a shared machine only figures taken this way (the same frames, the same minutes,
alternating) resolve differences of a few per cent.
"""

from __future__ import annotations

import argparse
import resource
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import cv2
import numpy as np

_MODULES = ("stabilize", "detect_masks", "detect")  # in import order


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _load_base(root: Path) -> tuple[ModuleType, ...]:
    """The three modules of the checkout at ``root``, importing one another."""
    loaded: dict[str, ModuleType] = {}
    for name in _MODULES:
        text = (root / "walker" / f"{name}.py").read_text()
        for other in loaded:
            text = text.replace(f"from walker.{other} import", f"from _base_{other} import")
        mod = ModuleType(f"_base_{name}")
        mod.__file__ = str(root / "walker" / f"{name}.py")
        sys.modules[mod.__name__] = mod
        exec(compile(text, mod.__file__, "exec"), mod.__dict__)
        loaded[name] = mod
    return loaded["stabilize"], loaded["detect"], loaded["detect_masks"]


def _run(frames: list[np.ndarray], mods: tuple[ModuleType, ...], blur: float) -> tuple[Any, ...]:
    stab_mod, det_mod, mask_mod = mods
    n = len(frames)
    t0 = _cpu()
    still = stab_mod.static_camera_test(frames)
    prep = [cv2.GaussianBlur(f, (0, 0), blur) for f in frames]
    if still.static:
        stab = stab_mod.identity_stabilization(n, prep[0].shape[:2])
    else:
        stab = stab_mod.stabilize_sequence(prep)
    t1 = _cpu()
    mosaic = det_mod.build_background(frames, stab.homographies, stab.canvas)
    smooth = cv2.GaussianBlur(mosaic.image, (0, 0), blur)
    bg = mask_mod.Background(smooth, mosaic.spread, mosaic.valid, mosaic.canvas)
    dets = det_mod.detect_walker(prep, stab.homographies, bg)
    t2 = _cpu()
    return (t1 - t0) * 1e3 / n, (t2 - t1) * 1e3 / n, stab.homographies, mosaic, dets


def _same(a: tuple[Any, ...], b: tuple[Any, ...]) -> bool:
    if not np.array_equal(a[2], b[2]):
        return False
    if not all(
        np.array_equal(getattr(a[3], k), getattr(b[3], k)) for k in ("image", "spread", "valid")
    ):
        return False
    for p, q in zip(a[4], b[4], strict=True):
        if (p is None) != (q is None):
            return False
        if p is not None and (
            (p.bbox, p.centroid, p.area, p.motion) != (q.bbox, q.centroid, q.area, q.motion)
            or not np.array_equal(p.mask, q.mask)
        ):
            return False
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("video")
    parser.add_argument("--base", type=Path, help="root of the checkout to compare with")
    parser.add_argument("--rounds", type=int, default=4)
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    from walker import detect, detect_masks, stabilize
    from walker.capture.steps import PREPROCESS_BLUR
    from walker.capture.video import read_video

    frames, _, _ = read_video(args.video)
    codes = {"this": (stabilize, detect, detect_masks)}
    if args.base is not None:
        codes["base"] = _load_base(args.base)
    for mods in codes.values():
        _run(frames, mods, PREPROCESS_BLUR)  # kernels loaded, caches warm
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in codes}
    last: dict[str, tuple[Any, ...]] = {}
    for r in range(max(args.rounds, 1)):
        order = list(codes) if r % 2 == 0 else list(codes)[::-1]
        for name in order:
            last[name] = _run(frames, codes[name], PREPROCESS_BLUR)
            times[name].append(last[name][:2])
    video = Path(args.video).name
    for name, t in times.items():
        st = sorted(x[0] for x in t)
        de = sorted(x[1] for x in t)
        print(
            f"{video} {name}: stabilisation {st[0]:.2f} (median {np.median(st):.2f}), "
            f"detection {de[0]:.2f} (median {np.median(de):.2f}) ms CPU a frame, {len(t)} rounds"
        )
    if "base" in last:
        print(f"{video}: outputs identical: {_same(last['this'], last['base'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

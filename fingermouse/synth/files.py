"""Writing a scene to files and the ``fingermouse synth`` command line."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

import cv2

from fingermouse.synth.families import FAMILIES, family_scene, parse_seeds
from fingermouse.synth.frames import _appearance, _render
from fingermouse.synth.scenes import STANDARD_SCENES, SceneSpec
from fingermouse.synth.truth import generate_truth, scene_info

# ---------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------


def _write_files(spec: SceneSpec, outdir: Path | str) -> list[Path]:
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    truth = generate_truth(spec)
    app = _appearance(spec, truth)
    mp4 = outdir / f"{spec.name}.mp4"
    truth_path = outdir / f"{spec.name}.truth.jsonl"
    scene_path = outdir / f"{spec.name}.scene.json"
    fourcc = cv2.VideoWriter_fourcc(*"mp4v")
    writer = cv2.VideoWriter(str(mp4), fourcc, float(spec.fps), (spec.width, spec.height))
    if not writer.isOpened():
        raise RuntimeError(f"cannot open a video writer for {mp4}")
    try:
        for frame in _render(spec, truth, app, True):
            writer.write(frame)
    finally:
        writer.release()
    with truth_path.open("w", encoding="utf-8") as fh:
        for row in truth:
            fh.write(json.dumps(row, separators=(",", ":")) + "\n")
    info = scene_info(spec, truth)
    info["appearance"] = app.info
    info["files"] = {"video": mp4.name, "truth": truth_path.name}
    scene_path.write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    return [mp4, truth_path, scene_path]


def write_scene(spec: SceneSpec, outdir: Path | str) -> Path:
    """Render a scene to ``outdir``; returns the path of the ``.mp4``.

    Writes ``<name>.mp4`` (fourcc ``mp4v``), ``<name>.truth.jsonl`` (one row
    per frame, see :func:`generate_truth`) and ``<name>.scene.json`` (see
    :func:`scene_info`, plus the appearance: skin tone, light, distractors).
    """
    return _write_files(spec, outdir)[0]


# ---------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 640x480, not {text!r}") from None
    return w, h


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``fingermouse synth``."""
    parser.add_argument("outdir", metavar="OUTDIR", type=Path, help="output directory")
    parser.add_argument(
        "--scene",
        action="append",
        metavar="NAME",
        choices=list(STANDARD_SCENES),
        help=f"scene to write (repeatable; default: all of {', '.join(STANDARD_SCENES)})",
    )
    parser.add_argument("--seed", type=int, help="override every scene's seed")
    parser.add_argument("--frames", type=int, help="frames per scene (default 300)")
    parser.add_argument(
        "--fps", type=float, help="frame rate (default 30; keeps the duration unless --frames)"
    )
    parser.add_argument("--size", type=_parse_size, metavar="WxH", help="frame size, e.g. 640x480")
    parser.add_argument(
        "--family",
        action="append",
        choices=FAMILIES,
        help="instead of the standard scenes: clips of this randomised family "
        "(fingermouse.synth.families; repeatable), one per seed of --seeds",
    )
    parser.add_argument(
        "--seeds",
        default="0",
        help="with --family: family seeds, 'tuning' (0-19), 'held-out' (1000-1019), "
        "A-B or a comma list (default 0)",
    )


def run_cli(args: argparse.Namespace) -> int:
    """Write the requested scenes; print one line per written file."""
    if getattr(args, "family", None):
        try:
            seeds = [args.seed] if args.seed is not None else parse_seeds(args.seeds)
        except ValueError as exc:
            raise SystemExit(f"fingermouse synth: {exc}") from None
        specs = [family_scene(f, s) for f in args.family for s in seeds]
    else:
        specs = [STANDARD_SCENES[name] for name in (args.scene or list(STANDARD_SCENES))]
    for spec in specs:
        kw: dict[str, Any] = {}
        if args.seed is not None and not getattr(args, "family", None):
            kw["seed"] = args.seed
        if args.fps is not None:
            kw["fps"] = args.fps
            if args.frames is None:
                kw["n_frames"] = max(1, round(spec.duration * args.fps))
        if args.frames is not None:
            kw["n_frames"] = args.frames
        if args.size is not None:
            kw["width"], kw["height"] = args.size
        spec = dataclasses.replace(spec, **kw)
        for path in _write_files(spec, args.outdir):
            print(path)
    return 0

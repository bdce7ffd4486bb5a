"""Evaluation of the whole walker capture on the standard synthetic scenes (``walker eval``).

Each scene of :data:`walker.synth.STANDARD_WALKER_SCENES` is rendered to a
temporary directory as an mp4 video (:func:`walker.synth.write_scene`), read
back through :func:`walker.capture.capture` exactly as ``walker capture VIDEO
--out DIR`` would, and compared with the scene's ground truth:

* **period error**: the capture's ``period_frames`` (mean cycle duration
  through the refined anchors fused with the line's,
  :mod:`walker.capture.period`) over the scene's ``period_frames`` (the mean of
  the simulated cycle durations), minus 1, in percent;
* **phase error**: the capture's ``phase`` (pose at frame 0) minus the true
  one, wrapped to [-0.5, 0.5) cycles; the same two for the recognised line
  alone (paper Eq. 9) are in the JSON output (``*_line``);
* **over the span** (``period_error_span_pct``, ``phase_error_span``; the two
  last columns): the same two against the truth of the frames the capture
  covers. The true period is the mean of *every* simulated cycle, with those
  partly before or after the clip; the true mean over the stretch between the
  capture's first and last event (the cycles the truth's pose track counts
  there) differs from it by up to 1.2 % on the generated rooms (AR(1)
  durations, four or five cycles), and the pose at frame 0 is an extrapolation
  over up to half a cycle. ``period_error_span_pct`` is the capture's period over
  that stretch's true mean duration, minus 1; ``phase_error_span`` the circular
  mean of the pose error over the walker's frames. Per pass, the worst;
* **RMSE**: joint angles against the true image-plane angles, degrees, over
  the 12 angles and all frames, after recognition (``recognition_angles_deg``)
  and after tracking (``angles_deg``);
* **anchors**: the largest distance, in frames, from a true anchor or
  complement anchor to the nearest reported one of the same kind, and from a
  reported one to the nearest true one;
* a walker who turns (``meta.json`` lists several ``passes``): the period error
  of the worst pass, the phase error at each pass's first frame (the worst),
  the events of all passes against the true ones within the passes;
  true events are only those within a frame of the walker span (or of the
  passes): a walker who enters late or leaves early has none outside;
* **fps**: frames over the wall time of :func:`~walker.capture.capture` (all
  stages and all output files), and over its CPU time (``fps (CPU)``, which
  other jobs on a shared machine do not slow down).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from walker._args import frame_size
from walker.body import ANGLE_NAMES
from walker.capture import CaptureResult, capture
from walker.synth import (
    GENERALITY_SCENES,
    STANDARD_WALKER_SCENES,
    WalkerSceneSpec,
    held_out_scenes,
    write_scene,
)

__all__ = [
    "SceneScore",
    "event_error",
    "span_errors",
    "evaluate_scene",
    "format_table",
    "add_cli_arguments",
    "development_scenes",
    "run_cli",
]


@dataclass(frozen=True)
class SceneScore:
    """Scores of one scene (see the module docstring)."""

    name: str
    size: tuple[int, int]
    frames: int
    model: str
    period_frames: float
    period_true: float
    period_error_pct: float
    phase: float
    phase_true: float
    phase_error: float
    rmse_recognition_deg: float
    rmse_tracking_deg: float
    anchor_error_frames: int
    fps: float
    fps_cpu: float
    seconds: dict[str, float]
    period_error_line_pct: float = float("nan")
    phase_error_line: float = float("nan")
    period_error_span_pct: float = float("nan")
    phase_error_span: float = float("nan")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready copy."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def event_error(reported: Sequence[int], true: Sequence[int]) -> int:
    """Largest distance (frames) between a true event and the nearest reported one, and back.

    Parameters
    ----------
    reported, true : sequence of int
        Event frames (anchor or complement anchor frames).

    Returns
    -------
    int
        0 when both are empty; a large number (10**6) when only one is.

    Examples
    --------
    >>> event_error([10, 46], [11, 46])
    1
    """
    r = np.asarray(list(reported), dtype=int)
    t = np.asarray(list(true), dtype=int)
    if r.size == 0 and t.size == 0:
        return 0
    if r.size == 0 or t.size == 0:
        return 10**6
    d = np.abs(r[:, None] - t[None, :])
    return int(max(d.min(axis=0).max(), d.min(axis=1).max()))


def _wrap(x: np.ndarray | float) -> np.ndarray:
    return np.mod(np.asarray(x, dtype=float) + 0.5, 1.0) - 0.5


def span_errors(
    anchor_times: Sequence[float],
    complement_times: Sequence[float],
    pose: Sequence[float],
    true_unwrapped: Sequence[float],
    span: tuple[int, int],
) -> tuple[float, float]:
    """Period error (%) and phase error (cycles) against the truth of the frames covered.

    Parameters
    ----------
    anchor_times, complement_times : sequence of float
        The capture's events (pose 0 and 0.5), sub-frame, clip frames.
    pose : (N,) sequence of float
        The capture's pose per frame.
    true_unwrapped : (N,) sequence of float
        The true pose plus cycle index per frame (monotonic).
    span : (int, int)
        First and last frame scored.

    Returns
    -------
    float, float
        ``100 * (true cycles between the first and last event / the capture's - 1)``
        (nan with fewer than two events): the capture's period over the true
        mean duration of that stretch, minus 1; and the circular mean of the
        pose error over ``span``.

    Examples
    --------
    >>> u = np.arange(100) / 33.0
    >>> per, ph = span_errors([10.0, 43.0], [26.5], np.mod(u - 0.01, 1.0), u, (0, 99))
    >>> round(per, 3), round(ph, 3)
    (0.0, -0.01)
    """
    ev = sorted(
        [(float(t), 0.0) for t in anchor_times] + [(float(t), 0.5) for t in complement_times]
    )
    u_true = np.asarray(true_unwrapped, dtype=float)
    frames = np.arange(u_true.size, dtype=float)
    per = float("nan")
    if len(ev) >= 2:
        phi = np.array([e[1] for e in ev])
        steps = np.mod(np.diff(phi), 1.0)
        cycles = float(np.where(steps == 0.0, 1.0, steps).sum())
        elapsed = float(np.interp(ev[-1][0], frames, u_true) - np.interp(ev[0][0], frames, u_true))
        per = 100.0 * (elapsed / cycles - 1.0) if cycles > 0 else float("nan")
    lo, hi = int(span[0]), int(span[1]) + 1
    err = 2.0 * np.pi * _wrap(np.asarray(pose, dtype=float)[lo:hi] - np.mod(u_true[lo:hi], 1.0))
    ph = float(np.arctan2(np.sin(err).mean(), np.cos(err).mean()) / (2.0 * np.pi))
    return per, ph


def _angles(record: dict[str, Sequence[float]]) -> np.ndarray:
    return np.stack([np.asarray(record[n], dtype=float) for n in ANGLE_NAMES], axis=1)


def evaluate_scene(
    spec: WalkerSceneSpec,
    workdir: str | Path,
    *,
    model: str | None = "cgm23",
    repeat: int = 1,
) -> tuple[SceneScore, CaptureResult]:
    """Render one scene, capture it from its mp4 and score the result.

    Parameters
    ----------
    spec : WalkerSceneSpec
    workdir : path
        Scratch directory for the video and the capture outputs.
    model : str or None
        Walking prior given to the capture; None: the scene's own prior.
    repeat : int
        Run the capture this many times and keep the fastest run (the
        results are identical: the capture is deterministic); on a shared
        machine this measures the speed rather than the other jobs.

    Returns
    -------
    SceneScore, CaptureResult
    """
    work = Path(workdir)
    video = write_scene(spec, work / "scenes")
    scene = json.loads((work / "scenes" / f"{spec.name}.scene.json").read_text("utf-8"))
    lines = (work / "scenes" / f"{spec.name}.truth.jsonl").read_text("utf-8").splitlines()
    truth = [json.loads(line) for line in lines if line.strip()]
    want = np.array([[rec["angles_deg"][n] for n in ANGLE_NAMES] for rec in truth])
    prior = spec.model if model is None else model
    res = capture(video, work / "captures" / spec.name, model=prior, progress=False)
    for _ in range(1, max(int(repeat), 1)):
        again = capture(video, work / "captures" / spec.name, model=prior, progress=False)
        if again.seconds["total"] < res.seconds["total"]:
            res = again
    meta = res.meta
    rec = _angles(meta["recognition_angles_deg"])
    tracked = _angles(meta["angles_deg"])
    phase_err = float((meta["phase"] - scene["phase"] + 0.5) % 1.0 - 0.5)
    ours_a, ours_c = meta["anchor_frames"], meta["complement_anchor_frames"]
    period_ours = float(meta["period_frames"])
    passes = meta.get("passes") or []
    if len(passes) > 1:
        # a walker who turns: every pass scored; the phase at each pass's first
        # frame, the events of all passes, the period of the worst pass
        true_pose = [rec["pose"] for rec in truth]
        errs = [
            float((meta["pose"][p["start"]] - true_pose[p["start"]] + 0.5) % 1.0 - 0.5)
            for p in passes
        ]
        phase_err = max(errs, key=abs)
        ours_a = sorted(a for p in passes for a in p["anchor_frames"])
        ours_c = sorted(a for p in passes for a in p["complement_anchor_frames"])
        period_ours = max(
            (float(p["period_frames"]) for p in passes),
            key=lambda v: abs(v / scene["period_frames"] - 1.0),
        )
    lo, hi = int(meta["walker_span"][0]), int(meta["walker_span"][1])
    if len(passes) > 1:
        lo, hi = int(passes[0]["start"]), int(passes[-1]["end"])

    true_u = np.array([rec["pose"] + rec["cycle"] for rec in truth], dtype=float)
    scored = passes if len(passes) > 1 else []
    spans = [
        span_errors(p["anchor_times"], p["complement_anchor_times"], meta["pose"], true_u,
                    (int(p["start"]), int(p["end"])))
        for p in scored
    ] or [
        span_errors(meta["anchor_times"], meta["complement_anchor_times"], meta["pose"], true_u,
                    (int(meta["walker_span"][0]), int(meta["walker_span"][1])))
    ]  # fmt: skip
    per_span = max((p for p, _ in spans), key=lambda v: abs(v) if np.isfinite(v) else -1.0)
    ph_span = max((q for _, q in spans), key=abs)

    def inside(frames: Sequence[int]) -> list[int]:
        # true events while the walker is seen (she may enter late or leave early)
        return [f for f in frames if lo - 1 <= f <= hi + 1]

    anchors = max(
        event_error(ours_a, inside(scene["anchor_frames"])),
        event_error(ours_c, inside(scene["complement_anchor_frames"])),
    )
    score = SceneScore(
        name=spec.name,
        size=(spec.width, spec.height),
        frames=spec.n_frames,
        model=prior,
        period_frames=period_ours,
        period_true=float(scene["period_frames"]),
        period_error_pct=100.0 * (period_ours / scene["period_frames"] - 1.0),
        phase=float(meta["phase"]),
        phase_true=float(scene["phase"]),
        phase_error=phase_err,
        rmse_recognition_deg=float(np.sqrt(np.mean((rec - want) ** 2))),
        rmse_tracking_deg=float(np.sqrt(np.mean((tracked - want) ** 2))),
        anchor_error_frames=anchors,
        fps=spec.n_frames / res.seconds["total"],
        fps_cpu=spec.n_frames / res.seconds["cpu"],
        seconds=dict(res.seconds),
        period_error_line_pct=100.0
        * (meta["recognition"]["period_frames"] / scene["period_frames"] - 1.0),
        phase_error_line=float((meta["recognition"]["phase"] - scene["phase"] + 0.5) % 1.0 - 0.5),
        period_error_span_pct=per_span,
        phase_error_span=ph_span,
    )
    return score, res


def format_table(scores: Sequence[SceneScore]) -> str:
    """The evaluation table (Markdown), one row per scene."""
    head = (
        "| scene | size | frames | prior | period err % | phase err (cycles) | "
        "RMSE recognition (deg) | RMSE tracking (deg) | anchors (frames) | fps | fps (CPU) | "
        "period err over span % | phase err over span |"
    )
    rule = "|" + "---|" * 13
    rows = [head, rule]
    for s in scores:
        rows.append(
            f"| {s.name} | {s.size[0]}x{s.size[1]} | {s.frames} | {s.model} | "
            f"{s.period_error_pct:+.2f} | {s.phase_error:+.3f} | "
            f"{s.rmse_recognition_deg:.2f} | {s.rmse_tracking_deg:.2f} | "
            f"{s.anchor_error_frames} | {s.fps:.1f} | {s.fps_cpu:.1f} | "
            f"{s.period_error_span_pct:+.2f} | {s.phase_error_span:+.3f} |"
        )
    return "\n".join(rows)


# --------------------------------------------------------------------------- CLI


_parse_size = frame_size(64, 48)


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``walker eval``."""
    parser.add_argument(
        "--scene",
        action="append",
        choices=sorted(_every_scene()),
        default=None,
        help="scene to evaluate (repeatable; default: all scenes of --family)",
    )
    parser.add_argument("--size", type=_parse_size, default=None, help="frame size WxH")
    parser.add_argument(
        "--model",
        default="auto",
        help='walking prior given to the capture; "scene" = each scene\'s own prior '
        "(default: auto, the capture's default: the shipped prior that matches best)",
    )
    parser.add_argument("--frames", type=int, default=None, help="cut every scene to N frames")
    parser.add_argument(
        "--threads", type=int, default=1, help="OpenCV threads (default 1: one-core speed)"
    )
    parser.add_argument(
        "--repeat", type=int, default=1, help="captures per scene, the fastest is timed"
    )
    parser.add_argument("--keep", type=Path, default=None, help="keep videos and outputs here")
    parser.add_argument("--json", type=Path, default=None, help="also write the scores as JSON")
    parser.add_argument(
        "--family",
        choices=("standard", "generality", "development", "held-out"),
        default="standard",
        help="scene family: the standard scenes, walker.synth.GENERALITY_SCENES (rooms, "
        "measured gait; development seeds), development_scenes() (the same families with "
        "the other development walk, more development seeds) or "
        "walker.synth.held_out_scenes() (other seeds and measured walks, not tuned on); "
        "the last three need ../shared/data/gait",
    )
    parser.add_argument(
        "--real",
        action="store_true",
        help="instead: capture the real Sports2D clip and score it against the MediaPipe "
        "Pose reference in tools/reference (a reference with its own error, not the truth)",
    )
    parser.add_argument(
        "--real-capture",
        type=Path,
        default=None,
        help="with --real: score this existing capture directory (its meta.json) instead",
    )


def run_cli(args: argparse.Namespace) -> int:
    """Run ``walker eval``; prints the table, returns the exit status."""
    if args.frames is not None and args.frames < 30:
        print("walker eval: --frames must be >= 30")
        return 2
    cv2.setNumThreads(int(args.threads))
    if args.real:
        return _run_real(args)
    family = _family(args.family)
    names = args.scene or list(family)
    model = None if args.model == "scene" else args.model
    scores: list[SceneScore] = []
    with tempfile.TemporaryDirectory(prefix="walker_eval_") as tmp:
        work = Path(args.keep) if args.keep is not None else Path(tmp)
        for name in names:
            spec = family.get(name) or _every_scene()[name]
            if args.size is not None:
                spec = spec.resized(*args.size)
            if args.frames is not None:
                spec = replace(spec, n_frames=int(args.frames))
            score, _ = evaluate_scene(spec, work, model=model, repeat=args.repeat)
            scores.append(score)
            print(
                f"{name}: period {score.period_error_pct:+.2f} %, phase "
                f"{score.phase_error:+.3f} (over the span {score.period_error_span_pct:+.2f} %, "
                f"{score.phase_error_span:+.3f}), RMSE {score.rmse_recognition_deg:.2f} -> "
                f"{score.rmse_tracking_deg:.2f} deg, anchors {score.anchor_error_frames}, "
                f"{score.fps:.1f} fps ({score.fps_cpu:.1f} by CPU time)",
                flush=True,
            )
    print()
    print(format_table(scores))
    if args.json is not None:
        args.json.write_text(json.dumps([s.as_dict() for s in scores], indent=1) + "\n", "utf-8")
    return 0


#: The development walks, each family's walk swapped for the other one
#: (:func:`development_scenes`).
_OTHER_DEVELOPMENT_WALK = {
    "measured:ktk_walk": "measured:cmu_02_01",
    "measured:cmu_02_01": "measured:ktk_walk",
}


def development_scenes(seed: int = 41) -> dict[str, WalkerSceneSpec]:
    """More development scenes: the :data:`GENERALITY_SCENES` families with other seeds
    and the *other* development walk (``ktk_walk`` <-> ``cmu_02_01``).

    Four of the six generality scenes walk ``ktk_walk``, whose trunk and arms
    are the prior's; ``cmu_02_01`` departs from every shipped prior in the
    trunk, the arms and the knees, as the held-out walks do. Scene ``k`` gets
    seed ``seed + k`` and the name suffix ``_d<seed + k>``. Tuned on, like the
    generality scenes; no held-out walk or seed is used.
    """
    out = {}
    for k, spec in enumerate(GENERALITY_SCENES.values()):
        name = f"{spec.name}_d{seed + k}"
        motion = _OTHER_DEVELOPMENT_WALK.get(spec.motion, spec.motion)
        out[name] = replace(spec, name=name, seed=seed + k, motion=motion)
    return out


def _every_scene() -> dict[str, WalkerSceneSpec]:
    """Every named scene ``walker eval --scene`` accepts."""
    return {
        **STANDARD_WALKER_SCENES,
        **GENERALITY_SCENES,
        **development_scenes(),
        **held_out_scenes(),
    }


def _family(name: str) -> dict[str, WalkerSceneSpec]:
    """The scenes of ``walker eval --family``."""
    if name == "generality":
        return dict(GENERALITY_SCENES)
    if name == "development":
        return development_scenes()
    if name == "held-out":
        return held_out_scenes()
    return dict(STANDARD_WALKER_SCENES)


def _run_real(args: argparse.Namespace) -> int:
    """``walker eval --real``: prints the comparison with MediaPipe; 0, or 0 with a skip
    message when the clip or the reference is absent."""
    from walker.evaluate_real import (
        REAL_CLIP,
        REAL_REFERENCE,
        evaluate_real,
        format_real,
        load_reference,
    )

    if not REAL_REFERENCE.exists():
        print(f"walker eval --real: skipped: no MediaPipe reference at {REAL_REFERENCE}")
        return 0
    if args.real_capture is not None:
        meta = json.loads((Path(args.real_capture) / "meta.json").read_text("utf-8"))
    else:
        if not REAL_CLIP.exists():
            print(f"walker eval --real: skipped: the real clip {REAL_CLIP} is absent")
            return 0
        with tempfile.TemporaryDirectory(prefix="walker_eval_real_") as tmp:
            out = Path(args.keep) if args.keep is not None else Path(tmp)
            res = capture(REAL_CLIP, out, progress=False, resynth=False, overlay=False)
            meta = res.meta
    result = evaluate_real(meta, load_reference(REAL_REFERENCE))
    print(format_real(result))
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1) + "\n", "utf-8")
    return 0

"""Accuracy of the gait events and cadence on synthetic scenes (``python -m walker.gait_bench``).

The renderer (:mod:`walker.synth`) drives its walker by a pose track with
exact cycle starts, so the truth events are known exactly: the near heel
strike at pose 0, the far one at pose 0.5, the near toe off at the model's
foot-off fraction (``events["foot_off"]`` of the walking model: Schwartz
models only; the CGM2.3 prior ships no foot-off event, so toe offs are not
scored on its scenes) and the far one half a cycle later. Events are found
(:func:`walker.gait_events.gait_figures`) from

* the TRUE angles of the scene (``<name>.truth.jsonl``): the error of the
  kinematic event rule alone, and
* the CAPTURED angles (``meta.json`` of ``walker capture``): what a user gets.

Usage::

    walker synth SCENES                                  # render the scenes
    python -m walker.gait_bench SCENES [--captures DIR]  # captures in DIR/<name>/meta.json
    python -m walker.gait_bench SCENES --run-capture DIR # run the captures first
    python -m walker.gait_bench SCENES --generality --run-capture DIR
        # the generality families (static rooms, a turn, occluders, a second
        # person; walkers driven by measured cycles) and their held-out seeds

Scenes driven by a measured cycle (``motion="measured:SRC"``,
:data:`walker.synth.GENERALITY_SCENES`) take their truth from that walk's own
events (``SRC_strides.csv`` in ``../shared/data/gait/derived``): the near heel
strike at pose 0, the far heel strike, near and far toe offs at the walk's
mean fractions of the right stride (:func:`measured_event_fractions`; for a walk
whose heel strikes are kinematic estimates, pose 0 is the estimated contact,
:func:`walker.synth.contact_offset`, and the toe offs keep their times). Around
a turn (a scene with several passes) truth events within the capture's turn
margin (:data:`walker.exports.TURN_MARGIN` of a period) are not counted: the
figures leave those frames out. With several passes, the captured events are
also scored pass by pass (:func:`walker.exports.figures_by_pass`: each pass's
own cadence against the truth cadence of that pass).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from walker.body import ANGLE_NAMES
from walker.exports import (
    TURN_MARGIN,
    figures_by_pass,
    figures_from_meta,
    turns_between,
    turns_from_meta,
)
from walker.gait import WalkingModel
from walker.gait_events import SIDES, GaitFigures, cadence_from_heel_strikes, gait_figures

__all__ = [
    "truth_events",
    "measured_event_fractions",
    "score_events",
    "truth_cadence",
    "evaluate_scene",
    "main",
]

#: An estimated event further than this (frames) from every truth event is unmatched.
MATCH_FRAMES = 4.0
#: Target of issue 17: events within this many frames of the truth.
TOLERANCE_FRAMES = 2.0


def truth_events(scene: dict[str, Any]) -> dict[str, dict[str, NDArray[np.float64]]]:
    """Exact events of a synthetic scene from its cycle starts and durations.

    Returns
    -------
    dict kind -> side -> (K,) ndarray
        ``heel_strike`` always, ``toe_off`` when the model has a foot-off
        event; frames (fractional), possibly outside the clip.
    """
    if "gait_events_truth" in scene:  # scenes driven by measured motion carry their own events
        return {
            kind: {side: np.asarray(v, dtype=float) for side, v in per.items()}
            for kind, per in scene["gait_events_truth"].items()
        }
    starts = np.asarray(scene["cycle_start_frames"], dtype=float)[:-1]
    durs = np.asarray(scene["cycle_durations_frames"], dtype=float)
    motion = str(scene.get("walker", {}).get("motion", "model"))
    if motion.startswith("measured:"):
        from walker.synth import contact_offset

        src = motion.split(":", 1)[1]
        fr = measured_event_fractions(src)
        # pose 0 is the contact, contact_offset after the walk's own heel-strike label;
        # its far heel strike is the same kind of label (the same offset: its fraction
        # holds), its toe offs are taken as labelled (the same time: one offset earlier)
        d = contact_offset(src, WalkingModel.load(scene["walker"]["model"]))
        return {
            "heel_strike": {"near": starts, "far": starts + fr["heel_strike_far"] * durs},
            "toe_off": {
                "near": starts + (fr["toe_off_near"] - d) * durs,
                "far": starts + ((fr["toe_off_far"] - d) % 1.0) * durs,
            },
        }
    model = WalkingModel.load(scene["walker"]["model"])
    out: dict[str, dict[str, NDArray[np.float64]]] = {
        "heel_strike": {"near": starts, "far": starts + 0.5 * durs}
    }
    foot_off = model.meta.get("events", {}).get("foot_off")
    if foot_off is not None:
        fo = float(foot_off)
        out["toe_off"] = {"near": starts + fo * durs, "far": starts + ((fo - 0.5) % 1.0) * durs}
    return out


def measured_event_fractions(source: str, derived: Path | None = None) -> dict[str, float]:
    """Events of a measured walk as mean fractions of its right stride (0 = right heel strike).

    From ``SRC_strides.csv``: per right stride, the right toe off (its stance
    fraction) and the left heel strikes inside it; per left stride, its toe
    off (heel strike + stance x duration) on the time base of the right
    stride that holds its heel strike (or the toe off), modulo 1. Near =
    right, far = left, as :func:`walker.synth.measured_cycle`; means.
    """
    from walker.synth import GAIT_DERIVED

    st = _read_derived(Path(derived or GAIT_DERIVED) / f"{source}_strides.csv")
    st = np.atleast_1d(st)
    right, left = st[st["side"] == "right"], st[st["side"] == "left"]
    left_hs = np.unique(np.concatenate([left["hs_frame"], left["next_hs_frame"]]).astype(float))
    to_near, hs_far, to_far = [], [], []
    for r in right:
        a, b = float(r["hs_frame"]), float(r["next_hs_frame"])
        to_near.append(float(r["stance_pct"]) / 100.0)
        hs_far += [(t - a) / (b - a) for t in left_hs if a <= t < b]
    for lft in left:  # a left toe off on the time base of the right stride of its heel strike
        lh = float(lft["hs_frame"])
        lto = lh + float(lft["stance_pct"]) / 100.0 * float(lft["stride_frames"])
        for r in right:
            a, b = float(r["hs_frame"]), float(r["next_hs_frame"])
            if a <= lh < b or a <= lto < b:
                to_far.append(((lto - a) / (b - a)) % 1.0)
                break
    if not hs_far:  # no left heel strike inside a right stride: half a cycle
        hs_far = [0.5]
    if not to_far:
        to_far = [(float(np.mean(to_near)) + float(np.mean(hs_far))) % 1.0]
    return {
        "toe_off_near": float(np.mean(to_near)),
        "heel_strike_far": float(np.mean(hs_far)),
        "toe_off_far": float(np.mean(to_far)),
    }


def _drop_turns(
    truth: dict[str, dict[str, NDArray[np.float64]]],
    passes: list[tuple[int, int]],
    margin: float,
) -> dict[str, dict[str, NDArray[np.float64]]]:
    """Truth events outside ``margin`` frames (plus the extremum margin) of each turn."""
    if len(passes) < 2:
        return truth
    turns = [0.5 * (passes[k][1] + passes[k + 1][0]) for k in range(len(passes) - 1)]

    def keep(t: NDArray[np.float64]) -> NDArray[np.float64]:
        ok = np.ones(t.shape, bool)
        for c in turns:
            ok &= np.abs(t - c) > margin
        return t[ok]

    return {kind: {side: keep(v) for side, v in per.items()} for kind, per in truth.items()}


def score_events(
    estimated: NDArray[np.float64],
    truth: NDArray[np.float64],
    n_frames: int,
    margin: float = 0.0,
    span: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """Match estimated to truth events (nearest, within :data:`MATCH_FRAMES`).

    Truth events closer than ``margin`` frames to either end of the clip (or
    of the walker ``span``, first and last frame with the walker) are not
    counted as missed: an extremum needs frames on both sides.
    """
    lo, hi = (0, n_frames - 1) if span is None else span
    inside = truth[(truth >= lo + margin) & (truth <= hi - margin)]
    errors = []
    for t in inside:
        if estimated.size == 0:
            break
        j = int(np.argmin(np.abs(estimated - t)))
        if abs(estimated[j] - t) <= MATCH_FRAMES:
            errors.append(float(estimated[j] - t))
    near_any = [
        np.min(np.abs(truth - e)) <= MATCH_FRAMES if truth.size else False for e in estimated
    ]
    e = np.asarray(errors)
    return {
        "truth": int(inside.size),
        "found": int(e.size),
        "spurious": int(len(near_any) - int(np.sum(near_any))),
        "mean_error": float(e.mean()) if e.size else math.nan,
        "max_abs_error": float(np.abs(e).max()) if e.size else math.nan,
        "within_tolerance": int(np.sum(np.abs(e) <= TOLERANCE_FRAMES)),
        "errors": [round(x, 3) for x in errors],
    }


def truth_cadence(
    truth_hs: dict[str, NDArray[np.float64]],
    lo: float,
    hi: float,
    fps: float,
    period: float,
    breaks: Sequence[float] = (),
) -> float:
    """Cadence of the truth heel strikes inside ``[lo, hi]`` (both legs), by the same
    least-squares estimator as the estimate (:func:`cadence_from_heel_strikes`), with
    the same runs (``breaks``: the estimate's turns)."""
    t = np.concatenate([truth_hs[s] for s in SIDES])
    leg = np.concatenate([np.full(truth_hs[s].size, i) for i, s in enumerate(SIDES)])
    keep = (t >= lo - 0.15 * period) & (t <= hi + 0.15 * period)
    return cadence_from_heel_strikes(t[keep], leg[keep], fps, period, breaks)[0]


def _score(
    fig: GaitFigures,
    truth: dict[str, dict[str, NDArray[np.float64]]],
    n: int,
    fps: float,
    span: tuple[int, int] | None = None,
    breaks: Sequence[float] = (),
) -> dict[str, Any]:
    margin = 0.15 * fig.events.period_frames if math.isfinite(fig.events.period_frames) else 0.0
    out: dict[str, Any] = {}
    for kind, per_side in truth.items():
        est = getattr(fig.events, kind)
        for side in SIDES:
            out[f"{kind}_{side}"] = score_events(est[side], per_side[side], n, margin, span)
    t_all, _ = fig.events.all_heel_strikes()
    if t_all.size >= 2:
        out["cadence_truth"] = truth_cadence(
            truth["heel_strike"], t_all[0], t_all[-1], fps, fig.events.period_frames, breaks
        )
    else:
        out["cadence_truth"] = math.nan
    out["cadence"] = fig.cadence_steps_per_min
    out["cadence_error"] = out["cadence"] - out["cadence_truth"]
    out["stance_pct"] = fig.summary["all"]["stance_pct"]["mean"]
    out["speed_class"] = fig.speed.get("class")
    out["gps_deg"] = fig.gps_deg
    return out


def evaluate_scene(scene_json: Path, capture_dir: Path | None) -> dict[str, Any]:
    """Score the events from the true angles and (if present) from the capture of one scene."""
    scene = json.loads(scene_json.read_text(encoding="utf-8"))
    n, fps = int(scene["n_frames"]), float(scene["fps"])
    recs = [
        json.loads(line)
        for line in (scene_json.parent / scene["truth_file"]).read_text("utf-8").splitlines()
    ]
    angles = np.array([[r["angles_deg"][a] for a in ANGLE_NAMES] for r in recs])
    truth = truth_events(scene)
    res: dict[str, Any] = {"scene": scene["name"], "model": scene["walker"]["model"]}
    scene_passes = [(int(q["start"]), int(q["end"])) for q in scene.get("passes", [])]
    scene_turns = turns_between(scene_passes)
    fig_true = gait_figures(
        angles,
        fps,
        None,
        float(scene["period_frames"]),
        torso=np.array([r["torso"] for r in recs]),
        body_height=np.array([r["body_height_px"] for r in recs]),
        direction=int(scene["direction"]),
        homographies=np.array([r["homography_to_ref"] for r in recs]),
        breaks=scene_turns,
    )
    period = float(scene["period_frames"])
    margin = (TURN_MARGIN + 0.15) * period
    res["passes"] = len(scene_passes) or 1
    res["true_angles"] = _score(
        fig_true, _drop_turns(truth, scene_passes, margin), n, fps, breaks=scene_turns
    )
    meta_path = None if capture_dir is None else capture_dir / scene["name"] / "meta.json"
    if meta_path is not None and meta_path.exists():
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        fig_cap = figures_from_meta(meta)
        cap_passes = [(int(q["start"]), int(q["end"])) for q in meta.get("passes", [])]
        # every pass (walker_span is the main pass's)
        span = (int(meta["walker_span"][0]), int(meta["walker_span"][1]))
        if cap_passes:
            span = (min(q[0] for q in cap_passes), max(q[1] for q in cap_passes))
        cap_truth = _drop_turns(truth, cap_passes or scene_passes, margin)
        cap_turns = turns_from_meta(meta)  # the runs of the capture's own cadence fit
        res["captured"] = _score(fig_cap, cap_truth, n, fps, span, cap_turns)
        res["captured"]["prior"] = meta.get("model")
        res["captured"]["passes"] = len(cap_passes) or 1
        if len(cap_passes) > 1:
            res["captured_by_pass"] = [
                {"start": q["start"], "end": q["end"], "direction": q["direction"]}
                | _score(f, cap_truth, n, fps, (int(q["start"]), int(q["end"])))
                for q, f in figures_by_pass(meta)
            ]
        # the capture's events against those of the true angles (toe offs of every model)
        as_truth = {
            kind: {side: getattr(fig_true.events, kind)[side] for side in SIDES}
            for kind in ("heel_strike", "toe_off")
        }
        res["captured_vs_true_angles"] = _score(fig_cap, as_truth, n, fps, span, cap_turns)
    return res


def render_generality(outdir: Path, size: tuple[int, int] = (320, 240)) -> list[Path]:
    """Render the generality families (development seeds) and their held-out seeds at
    ``size``; held-out scenes are named ``*_h1NN`` (:func:`walker.synth.held_out_scenes`)."""
    from walker.synth import GENERALITY_SCENES, held_out_scenes, write_scene

    videos = []
    for spec in (*GENERALITY_SCENES.values(), *held_out_scenes().values()):
        if not (outdir / f"{spec.name}.scene.json").exists():
            videos.append(write_scene(spec.resized(*size), outdir))
    return videos


def _fmt(block: dict[str, Any]) -> str:
    parts = []
    for key in ("heel_strike", "toe_off"):
        found = truth_n = within = 0
        worst = 0.0
        means = []
        for side in SIDES:
            s = block.get(f"{key}_{side}")
            if s is None:
                continue
            found += s["found"]
            truth_n += s["truth"]
            within += s["within_tolerance"]
            if s["found"]:
                worst = max(worst, s["max_abs_error"])
                means.append(s["mean_error"])
        if truth_n:
            tag = "HS" if key == "heel_strike" else "TO"
            mean = float(np.mean(means)) if means else math.nan
            parts.append(
                f"{tag} {within}/{truth_n} within 2 fr (found {found}, bias {mean:+.2f}, "
                f"max {worst:.2f})"
            )
        else:
            parts.append("TO n/a")
    parts.append(
        f"cadence {block['cadence']:.2f} vs {block['cadence_truth']:.2f} "
        f"({block['cadence_error']:+.2f})"
    )
    parts.append(f"class {block['speed_class']}")
    return "; ".join(parts)


def _read_derived(path: Path) -> NDArray[Any]:
    lines = path.read_text(encoding="utf-8").splitlines()
    skip = sum(line.startswith("#") for line in lines)
    return np.genfromtxt(
        path, delimiter=",", names=True, skip_header=skip, dtype=None, encoding="utf-8"
    )


def subject01_walk(derived: Path) -> tuple[NDArray[np.float64], dict[str, Any], float]:
    """OpenSim subject01's treadmill walk (60 Hz) as walker angles, its force-plate events.

    Angles in the walker's conventions (near = right leg): ``hip`` = thigh angle
    from the vertical + trunk lean, knee, ankle, shoulder, elbow as derived in
    ``../shared/data/gait``. Events in 60 Hz frames.
    """
    ts = _read_derived(derived / "opensim_subject01_markers_timeseries.csv")
    st = _read_derived(derived / "opensim_subject01_markers_strides.csv")
    ang = np.zeros((ts.size, len(ANGLE_NAMES)))
    ang[:, ANGLE_NAMES.index("torso")] = ts["trunk_tilt"]
    ev: dict[str, Any] = {"heel_strike": {}, "toe_off": {}}
    for side, s, name in (("near", "r", "right"), ("far", "l", "left")):
        ang[:, ANGLE_NAMES.index(f"hip_{side}")] = ts[f"thigh_abs_{s}"] + ts["trunk_tilt"]
        for j in ("knee", "ankle", "shoulder", "elbow"):
            ang[:, ANGLE_NAMES.index(f"{j}_{side}")] = ts[f"{j}_{s}"]
        rows = st[st["side"] == name]
        ev["heel_strike"][side] = np.append(rows["hs_frame"], rows["next_hs_frame"][-1]) * 1.0
        ev["toe_off"][side] = rows["hs_frame"] + rows["stance_pct"] / 100 * rows["stride_frames"]
    period = float(np.mean(st["stride_frames"]))
    return ang, ev, period


#: Measured walks with events of their own: (CSV prefix in ../shared/data/gait/derived,
#: sampling rate, where the events come from).
MEASURED_WALKS: tuple[tuple[str, float, str], ...] = (
    ("opensim_subject01_markers", 60.0, "treadmill force plates"),
    ("qualisys", 200.0, "events stored in the c3d (origin not documented)"),
    ("ktk_walk", 100.0, "Vicon Nexus events stored in the c3d"),
)


def measured_walk_events(derived: Path, fps: float = 30.0) -> list[dict[str, Any]]:
    """The event rule on measured joint angles against each walk's own events.

    The angles (walker conventions: hip = thigh angle from the vertical, or
    hip flexion - pelvic tilt, + trunk lean) are resampled to ``fps`` by
    linear interpolation; errors in frames at ``fps``.
    """
    rows = []
    for prefix, rate, origin in MEASURED_WALKS:
        ts = _read_derived(derived / f"{prefix}_timeseries.csv")
        st = _read_derived(derived / f"{prefix}_strides.csv")
        names = ts.dtype.names or ()
        ang = np.zeros((ts.size, len(ANGLE_NAMES)))
        trunk = ts["trunk_tilt"] if "trunk_tilt" in names else np.zeros(ts.size)
        ang[:, ANGLE_NAMES.index("torso")] = trunk
        for side, s in (("near", "r"), ("far", "l")):
            thigh = (
                ts[f"thigh_abs_{s}"]
                if f"thigh_abs_{s}" in names
                else (ts[f"hip_{s}"] - ts["pelvis_tilt"])
            )
            ang[:, ANGLE_NAMES.index(f"hip_{side}")] = thigh + trunk
            for j in ("knee", "ankle", "shoulder", "elbow"):
                if f"{j}_{s}" in names:
                    ang[:, ANGLE_NAMES.index(f"{j}_{side}")] = ts[f"{j}_{s}"]
        t0 = np.arange(ts.size) / rate
        t1 = np.arange(0.0, t0[-1], 1.0 / fps)
        res = np.stack([np.interp(t1, t0, ang[:, j]) for j in range(ang.shape[1])], axis=1)
        period = float(np.mean(st["stride_frames"])) * fps / rate
        fig = gait_figures(res, fps, None, period)
        row: dict[str, Any] = {"walk": prefix, "rate_hz": rate, "events_from": origin}
        for side, name in (("near", "right"), ("far", "left")):
            sel = st[st["side"] == name]
            hs = np.append(sel["hs_frame"], sel["next_hs_frame"][-1]) * fps / rate
            to = (sel["hs_frame"] + sel["stance_pct"] / 100 * sel["stride_frames"]) * fps / rate
            row[f"heel_strike_{side}"] = score_events(fig.events.heel_strike[side], hs, t1.size)
            row[f"toe_off_{side}"] = score_events(fig.events.toe_off[side], to, t1.size)
        row["cadence"] = fig.cadence_steps_per_min
        row["cadence_truth"] = float(np.mean(st["cadence_steps_per_min"]))
        row["speed_class"] = fig.speed["class"]
        rows.append(row)
    return rows


def render_mocap_scenes(outdir: Path, derived: Path, n_frames: int = 240) -> list[Path]:
    """Scenes whose walker moves with measured joint angles (subject01), force-plate truth.

    The 60 Hz walk is taken every other frame (30 fps); the renderer's walk
    simulation is replaced by these angles (the pose track follows the right
    heel strikes). Two cameras: static, and panning with the walker.
    """
    from dataclasses import replace
    from unittest import mock

    from walker.gait import PoseTrack, WalkSimulation
    from walker.synth import STANDARD_WALKER_SCENES, write_scene

    ang60, ev60, period60 = subject01_walk(derived)
    ang = ang60[::2][:n_frames]
    n = ang.shape[0]
    events = {
        kind: {side: (np.asarray(v) / 2.0).tolist() for side, v in per.items()}
        for kind, per in ev60.items()
    }
    period = period60 / 2.0
    hs = np.asarray(events["heel_strike"]["near"])
    starts = np.concatenate([[hs[0] - period], hs[hs < n + period]])
    starts = starts[np.searchsorted(starts, 0.0, side="right") - 1 :]
    durs = np.diff(starts)
    frames = np.arange(n, dtype=float)
    k = np.searchsorted(starts, frames, side="right") - 1
    track = PoseTrack(
        pose=np.clip((frames - starts[k]) / durs[k], 0.0, np.nextafter(1.0, 0.0)),
        cycle=k.astype(np.int64),
        cycle_starts=starts[: int(k.max()) + 2],
        durations=durs[: int(k.max()) + 1],
    )

    def measured(*_args: Any, **_kw: Any) -> WalkSimulation:
        return WalkSimulation(track, ang.copy(), np.zeros_like(ang), ang.copy())

    base = STANDARD_WALKER_SCENES["static_cam"]
    specs = [
        replace(
            base,
            name="mocap_static",
            n_frames=n,
            seed=201,
            body_height=80.0,
            period_frames=period,
            phase=0.0,
            model="schwartz2008_Free",
            start_x_frac=0.05,
        ),
        replace(
            STANDARD_WALKER_SCENES["pan"],
            name="mocap_pan",
            n_frames=n,
            seed=202,
            period_frames=period,
            phase=0.0,
            model="schwartz2008_Free",
        ),
    ]
    videos = []
    for spec in specs:
        with mock.patch("walker.synth.simulate_walk", measured):
            video = write_scene(spec, outdir)
        sj = outdir / f"{spec.name}.scene.json"
        scene = json.loads(sj.read_text(encoding="utf-8"))
        scene["gait_events_truth"] = events
        scene["walker"]["motion"] = (
            "OpenSim subject01 treadmill walk (markers, 60 Hz, every other frame); events "
            "from the force plates (vertical GRF > 30 N)"
        )
        sj.write_text(json.dumps(scene, indent=1) + "\n", "utf-8")
        videos.append(video)
    return videos


def render_scenes(outdir: Path, seeds: list[int]) -> list[Path]:
    """Render the standard scenes with other seeds (held out: nothing was tuned on them)."""
    from dataclasses import replace

    from walker.synth import STANDARD_WALKER_SCENES, write_scene

    videos = []
    for seed in seeds:
        for name, spec in STANDARD_WALKER_SCENES.items():
            specs = [replace(spec, name=f"{name}_s{seed}", seed=seed)]
            if spec.model == "cgm23":
                specs.append(
                    replace(spec, name=f"{name}_free_s{seed}", seed=seed, model="schwartz2008_Free")
                )
            for sp in specs:
                if not (outdir / f"{sp.name}.scene.json").exists():
                    videos.append(write_scene(sp, outdir))
    return videos


def main(argv: list[str] | None = None) -> int:
    """Print the accuracy table; returns the exit status."""
    ap = argparse.ArgumentParser(prog="python -m walker.gait_bench", description=__doc__)
    ap.add_argument("scenes", type=Path, help="directory written by `walker synth`")
    ap.add_argument("--captures", type=Path, default=None, help="DIR/<scene>/meta.json")
    ap.add_argument(
        "--run-capture", type=Path, default=None, help="capture every scene into this DIR first"
    )
    ap.add_argument("--json", type=Path, default=None, help="also write the results as JSON")
    ap.add_argument(
        "--render",
        type=int,
        nargs="+",
        default=None,
        metavar="SEED",
        help="first render every standard scene with these seeds into SCENES (<name>_s<seed>), "
        "and the CGM2.3 ones once more with the Schwartz Free prior (<name>_free_s<seed>: "
        "toe offs have a truth)",
    )
    ap.add_argument(
        "--mocap",
        type=Path,
        default=None,
        metavar="DERIVED",
        help="first render scenes driven by OpenSim subject01's measured walk "
        "(../shared/data/gait/derived), truth events from its force plates",
    )
    ap.add_argument(
        "--generality",
        action="store_true",
        help="first render the generality families and their held-out seeds (320x240)",
    )
    ap.add_argument(
        "--measured",
        type=Path,
        default=None,
        metavar="DERIVED",
        help="also score the event rule on measured walks (../shared/data/gait/derived) "
        "against their own events, at 30 fps",
    )
    args = ap.parse_args(argv)
    cap_dir = args.captures
    if args.render:
        render_scenes(args.scenes, args.render)
    if args.mocap is not None:
        render_mocap_scenes(args.scenes, args.mocap)
    if args.generality:
        args.scenes.mkdir(parents=True, exist_ok=True)
        render_generality(args.scenes)
    scenes = sorted(args.scenes.glob("*.scene.json"))
    if args.run_capture is not None:
        from walker.capture import capture  # lazily: the heavy pipeline

        cap_dir = args.run_capture
        for sj in scenes:
            sc = json.loads(sj.read_text(encoding="utf-8"))
            out = cap_dir / sc["name"]
            if not (out / "meta.json").exists():
                capture(
                    sj.parent / sc["video_file"], out, progress=False, overlay=False, resynth=False
                )
    results = []
    for sj in scenes:
        r = evaluate_scene(sj, cap_dir)
        results.append(r)
        print(f"{r['scene']} ({r['model']})")
        print(f"  true angles: {_fmt(r['true_angles'])}")
        if "captured" in r:
            print(f"  captured:    {_fmt(r['captured'])}")
            print(f"  captured vs true-angle events: {_fmt(r['captured_vs_true_angles'])}")
            for k, q in enumerate(r.get("captured_by_pass", [])):
                frames = f"frames {q['start']}-{q['end']}, dir {q['direction']:+d}"
                print(f"  pass {k} ({frames}): {_fmt(q)}")
    if args.measured is not None:
        for row in measured_walk_events(args.measured):
            print(f"{row['walk']} ({row['rate_hz']:g} Hz, events: {row['events_from']}), at 30 fps")
            for key in ("heel_strike_near", "heel_strike_far", "toe_off_near", "toe_off_far"):
                s = row[key]
                errs = ", ".join(f"{e:+.2f}" for e in s["errors"])
                print(f"  {key}: {s['found']}/{s['truth']} found, errors (frames) {errs}")
            print(f"  cadence {row['cadence']:.2f} vs {row['cadence_truth']:.2f} per stride")
            results.append(row)
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1, default=float) + "\n", "utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Per-frame ground truth of a scene and what is read off it: key-down
onsets, press intervals and the scene's summary."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from fingermouse.geometry import KEY_THRESHOLD_COS, joint_angles_deg, key_is_down
from fingermouse.synth.motion import _inside, _points_of, _script_for
from fingermouse.synth.scenes import _JSON_ROUND, SceneSpec

# ---------------------------------------------------------------------------
# Ground truth
# ---------------------------------------------------------------------------


def generate_truth(spec: SceneSpec) -> list[dict[str, Any]]:
    """Per-frame ground truth of a scene (pure, no rendering).

    Parameters
    ----------
    spec : SceneSpec
        The scene.

    Returns
    -------
    list of dict
        One row per frame: ``frame``, ``t`` (s), ``mcp``, ``pip``, ``dip``,
        ``tip`` (``[x, y]`` px), ``theta1_deg``, ``theta2_deg`` (exactly
        :func:`fingermouse.geometry.joint_angles_deg` of the written points
        with the scene's ``flex_sign``), ``key`` (``"down"`` iff
        :func:`fingermouse.geometry.key_is_down`), ``confidence`` (1.0), and
        ``visible`` (all four joints inside the frame), ``flex_sign``,
        ``widths`` (nominal full width of each phalanx, px), ``lengths``
        (phalanx lengths, px), ``scale``, ``hand_angle_deg`` (screen angle of
        the hand axis), ``mcp_flex_deg``.
    """
    script = _script_for(spec)
    t = np.arange(spec.n_frames) / spec.fps
    ev = script.evaluate(t)
    L = script.L0 * ev["scale"]
    pts = np.round(_points_of(script, t), _JSON_ROUND)
    th1, th2 = joint_angles_deg(pts[:, 0], pts[:, 1], pts[:, 2], pts[:, 3], spec.flex_sign)
    down = key_is_down(th1, th2)
    visible = _inside(pts, spec.width, spec.height)
    rows = []
    for i in range(spec.n_frames):
        Li = float(L[i])
        rows.append(
            {
                "frame": i,
                "t": i / spec.fps,
                "mcp": pts[i, 0].tolist(),
                "pip": pts[i, 1].tolist(),
                "dip": pts[i, 2].tolist(),
                "tip": pts[i, 3].tolist(),
                "theta1_deg": float(th1[i]),
                "theta2_deg": float(th2[i]),
                "key": "down" if bool(down[i]) else "up",
                "confidence": 1.0,
                "visible": bool(visible[i]),
                "flex_sign": int(spec.flex_sign),
                "widths": [round(Li * w, _JSON_ROUND) for w in script.width_ratios],
                "lengths": [round(Li * r, _JSON_ROUND) for r in script.ratios],
                "scale": round(float(ev["scale"][i]), 6),
                "hand_angle_deg": round(float(ev["phi"][i]), 4),
                "mcp_flex_deg": round(float(ev["mcp_flex"][i]), 4),
            }
        )
    return rows


def key_down_onsets(truth: Sequence[dict[str, Any]]) -> list[int]:
    """Frames where the key goes from up (or the clip start) to down."""
    out = []
    prev = "up"
    for row in truth:
        if row["key"] == "down" and prev == "up":
            out.append(int(row["frame"]))
        prev = row["key"]
    return out


def press_intervals(truth: Sequence[dict[str, Any]]) -> list[list[int]]:
    """``[first_down_frame, last_down_frame]`` (inclusive) of every press."""
    out: list[list[int]] = []
    start = None
    for row in truth:
        if row["key"] == "down" and start is None:
            start = int(row["frame"])
        elif row["key"] == "up" and start is not None:
            out.append([start, int(row["frame"]) - 1])
            start = None
    if start is not None:
        out.append([start, int(truth[-1]["frame"])])
    return out


def _runs(flags: Sequence[bool]) -> list[list[int]]:
    out: list[list[int]] = []
    start = None
    for i, f in enumerate(flags):
        if f and start is None:
            start = i
        elif not f and start is not None:
            out.append([start, i - 1])
            start = None
    if start is not None:
        out.append([start, len(flags) - 1])
    return out


def scene_info(spec: SceneSpec, truth: Sequence[dict[str, Any]] | None = None) -> dict[str, Any]:
    """The content of ``<name>.scene.json`` (without the appearance block).

    Holds the spec, seed, fps, size, flex_sign, the key-down onset frames, the
    press intervals, the scripted presses (seconds), the leave/return times
    and invisible frame ranges.
    """
    if truth is None:
        truth = generate_truth(spec)
    script = _script_for(spec)
    return {
        "generator": "fingermouse.synth",
        "format_version": 1,
        "name": spec.name,
        "seed": spec.seed,
        "fps": spec.fps,
        "width": spec.width,
        "height": spec.height,
        "n_frames": spec.n_frames,
        "flex_sign": spec.flex_sign,
        "pointing_deg": spec.pointing_deg,
        "key_threshold_cos": KEY_THRESHOLD_COS,
        "key_down_onsets": key_down_onsets(truth),
        "press_intervals": press_intervals(truth),
        "scripted_presses": [p.to_json() for p in script.presses],
        "leave": None
        if script.leave is None
        else {k: round(v, 4) for k, v in script.leave.items()},
        "invisible_frames": _runs([not r["visible"] for r in truth]),
        "phalanx_ratios": list(script.ratios),
        "width_ratios": [round(w, 5) for w in script.width_ratios],
        "spec": spec.to_json(),
    }

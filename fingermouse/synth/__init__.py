"""Synthetic finger-mouse footage with exact per-frame ground truth.

A hand with a pointing index finger is seen from the side. The index finger
is a planar 3-link chain ``mcp -> pip -> dip -> tip`` (DESIGN.md, "Finger
conventions") that bends to press and release a virtual key while the hand
moves, turns and changes scale over a background. Every scene is fully
determined by its :class:`SceneSpec` (including the seed), so tests, demos and
tracker evaluations can regenerate exactly the same frames and truth.

Typical use::

    from fingermouse import synth

    spec = synth.STANDARD_SCENES["plain"]
    truth = synth.generate_truth(spec)            # cheap, pure
    for frame in synth.render_frames(spec, truth):  # BGR uint8, one by one
        ...
    synth.write_scene(spec, "out/")               # out/plain.mp4 + truth + scene.json

Command line: ``fingermouse synth OUTDIR [--scene NAME]... [--seed N]
[--frames N] [--fps F] [--size WxH]``, or ``fingermouse synth OUTDIR
--family NAME [--seeds tuning|held-out|A-B]`` for the randomised families
of :mod:`fingermouse.synth.families` (every seed a different clip).

Ground truth rows (``<name>.truth.jsonl``, one JSON object per frame) carry
the tracker-output fields ``frame, t, mcp, pip, dip, tip, theta1_deg,
theta2_deg, key, confidence`` plus ``visible, flex_sign, widths, lengths,
scale, hand_angle_deg, mcp_flex_deg``; see ``docs/synth.md``.

The package's modules: ``scenes`` (SceneSpec, the standard scenes),
``families`` (randomised scene families, tuning and held-out seeds),
``motion`` (the motion script), ``truth`` (ground truth), ``hand_layers``
and ``distractors`` (what is drawn), ``frames`` (rendering), ``files``
(files and the command line); the names above are importable from here.
"""

from __future__ import annotations

from fingermouse.synth.families import (
    FAMILIES,
    HELD_OUT_SEEDS,
    TUNING_SEEDS,
    family_scene,
    parse_seeds,
)
from fingermouse.synth.files import (
    add_cli_arguments,
    run_cli,
    write_scene,
)
from fingermouse.synth.frames import (
    finger_mask,
    render_frames,
)
from fingermouse.synth.scenes import (
    BACKGROUNDS,
    DISTRACTORS,
    POINTING_DEG,
    PRESS_KINDS,
    STANDARD_SCENES,
    SceneSpec,
    quick_scene,
)
from fingermouse.synth.truth import (
    generate_truth,
    key_down_onsets,
    press_intervals,
    scene_info,
)

__all__ = [
    "BACKGROUNDS",
    "DISTRACTORS",
    "FAMILIES",
    "HELD_OUT_SEEDS",
    "POINTING_DEG",
    "PRESS_KINDS",
    "STANDARD_SCENES",
    "SceneSpec",
    "TUNING_SEEDS",
    "add_cli_arguments",
    "family_scene",
    "finger_mask",
    "generate_truth",
    "key_down_onsets",
    "parse_seeds",
    "press_intervals",
    "quick_scene",
    "render_frames",
    "run_cli",
    "scene_info",
    "write_scene",
]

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
[--frames N] [--fps F] [--size WxH]``.

Ground truth rows (``<name>.truth.jsonl``, one JSON object per frame) carry
the tracker-output fields ``frame, t, mcp, pip, dip, tip, theta1_deg,
theta2_deg, key, confidence`` plus ``visible, flex_sign, widths, lengths,
scale, hand_angle_deg, mcp_flex_deg``; see ``docs/synth.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from fingermouse import _render as R
from fingermouse.geometry import KEY_THRESHOLD_COS, joint_angles_deg, key_is_down

__all__ = [
    "BACKGROUNDS",
    "DISTRACTORS",
    "POINTING_DEG",
    "PRESS_KINDS",
    "STANDARD_SCENES",
    "SceneSpec",
    "add_cli_arguments",
    "finger_mask",
    "generate_truth",
    "key_down_onsets",
    "press_intervals",
    "quick_scene",
    "render_frames",
    "run_cli",
    "scene_info",
    "write_scene",
]

#: Background kinds understood by :class:`SceneSpec`.
BACKGROUNDS: tuple[str, ...] = tuple(R.BACKGROUNDS)
#: Distractor kinds: a static second hand with a differently posed finger, a
#: static skin-coloured blob, a skin-coloured object moving near (not over) the finger.
DISTRACTORS: tuple[str, ...] = ("hand", "blob", "moving")
#: Press kinds of the motion script.
PRESS_KINDS: tuple[str, ...] = ("single", "double", "long")
#: Named pointing directions, screen angle of the hand axis in degrees (y down).
POINTING_DEG: dict[str, float] = {
    "right": 0.0,
    "left": 180.0,
    "up": -90.0,
    "up_right": -45.0,
    "up_left": -135.0,
}

# phalanx proportions (relative to the proximal length) and their jitter
_MIDDLE_RATIO = (0.60, 0.64)
_DISTAL_RATIO = (0.50, 0.54)
_WIDTH_RATIO = (0.36, 0.40)  # proximal width / proximal length
_MCP_FLEX_PER_PIP = 0.15  # the knuckle flexes a little along with the PIP
_FLEX_MAX = (62.0, 42.0)  # (theta2, theta1) used to check poses fit the frame
_JSON_ROUND = 3
_MOVE_SPEED = 0.4  # mean hand speed during a move, frame heights per second (x motion_speed)


@dataclass(frozen=True)
class SceneSpec:
    """Everything that defines one synthetic scene.

    Parameters
    ----------
    name : str
        Scene name, used for the output file names.
    seed : int
        Seed of every random choice (motion, appearance, noise).
    n_frames : int
        Number of frames.
    fps : float
        Frame rate; the motion script is defined in seconds.
    width, height : int
        Frame size in pixels.
    background : str
        One of :data:`BACKGROUNDS`: ``plain`` (uniform, slight gradient),
        ``noise`` (filtered noise), ``wood``, ``fabric`` (textures),
        ``cluttered`` (shapes, lines, text-like blobs, long high-contrast edges).
    flex_sign : {1, -1}
        +1 when flexion turns the finger clockwise on screen, -1 mirrored.
    pointing : str or float
        Base pointing direction: a key of :data:`POINTING_DEG` or a screen
        angle in degrees (0 right, 90 down).
    finger_length_px : float
        Proximal phalanx length at scale 1, pixels.
    skin : str or None
        Skin tone name (``fingermouse._render.SKIN_TONES_RGB``); None picks one
        from the seed.
    noise_sigma : float
        Sensor noise standard deviation, grey levels.
    motion_blur : bool
        Average sub-frame renders over the exposure (blur follows speed).
    exposure : float
        Exposure time as a fraction of the frame interval.
    lighting_drift : float
        0 for constant light; 1 for strong gain/offset/white-balance drift and
        a moving gradient.
    distractors : tuple of str
        Kinds from :data:`DISTRACTORS`.
    leaves_view : bool
        The hand leaves the view once and comes back.
    presses : tuple of str
        Press kinds from :data:`PRESS_KINDS`, cycled through the clip.
    motion_speed, press_speed : float
        Speed factors for hand moves and for the bend/release ramps.
    region : (x0, y0, x1, y1)
        Fractions of the frame where the knuckle (mcp) may go.
    rotation_deg : float
        Whole-hand rotation range, +-degrees about ``pointing``.
    scale_range : float
        Relative scale range, +-.
    """

    name: str = "plain"
    seed: int = 0
    n_frames: int = 300
    fps: float = 30.0
    width: int = 640
    height: int = 480
    background: str = "plain"
    flex_sign: int = 1
    pointing: str | float = "right"
    finger_length_px: float = 80.0
    skin: str | None = None
    noise_sigma: float = 2.0
    motion_blur: bool = False
    exposure: float = 0.5
    lighting_drift: float = 0.0
    distractors: tuple[str, ...] = ()
    leaves_view: bool = False
    presses: tuple[str, ...] = ("single", "double", "long", "single", "double")
    motion_speed: float = 1.0
    press_speed: float = 1.0
    region: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 1.0)
    rotation_deg: float = 25.0
    scale_range: float = 0.2

    def __post_init__(self) -> None:
        if self.flex_sign not in (1, -1):
            raise ValueError(f"flex_sign must be +1 or -1, not {self.flex_sign!r}")
        if self.background not in BACKGROUNDS:
            raise ValueError(f"unknown background {self.background!r}; use one of {BACKGROUNDS}")
        if isinstance(self.pointing, str) and self.pointing not in POINTING_DEG:
            raise ValueError(
                f"unknown pointing {self.pointing!r}; use one of {tuple(POINTING_DEG)}"
            )
        if self.skin is not None and self.skin not in R.SKIN_TONES_RGB:
            raise ValueError(f"unknown skin {self.skin!r}; use one of {tuple(R.SKIN_TONES_RGB)}")
        for d in self.distractors:
            if d not in DISTRACTORS:
                raise ValueError(f"unknown distractor {d!r}; use one of {DISTRACTORS}")
        for p in self.presses:
            if p not in PRESS_KINDS:
                raise ValueError(f"unknown press kind {p!r}; use one of {PRESS_KINDS}")
        if self.n_frames < 1 or self.fps <= 0 or self.width < 64 or self.height < 64:
            raise ValueError("need n_frames >= 1, fps > 0 and a frame of at least 64x64")

    @property
    def pointing_deg(self) -> float:
        """Base pointing direction as a screen angle in degrees."""
        if isinstance(self.pointing, str):
            return POINTING_DEG[self.pointing]
        return float(self.pointing)

    @property
    def duration(self) -> float:
        """Clip length in seconds."""
        return self.n_frames / self.fps

    def to_json(self) -> dict[str, Any]:
        """The spec as JSON-friendly values."""
        out = dataclasses.asdict(self)
        out["distractors"] = list(self.distractors)
        out["presses"] = list(self.presses)
        out["region"] = list(self.region)
        return out


def _std(name: str, seed: int, **kw: Any) -> SceneSpec:
    return SceneSpec(name=name, seed=seed, **kw)


#: The fixed set of scenes used by evaluation: 300 frames (10 s) at 30 fps,
#: 640x480, each with single presses, double presses and a long hold.
STANDARD_SCENES: dict[str, SceneSpec] = {
    s.name: s
    for s in (
        _std("plain", 101, background="plain", skin="light", noise_sigma=1.5),
        _std(
            "textured",
            102,
            background="fabric",
            pointing="up_right",
            finger_length_px=90.0,
            skin="medium",
            motion_blur=True,
            exposure=0.4,
            presses=("double", "single", "long", "single", "double"),
        ),
        _std(
            "cluttered",
            103,
            background="cluttered",
            finger_length_px=100.0,
            skin="tan",
            motion_blur=True,
            noise_sigma=2.5,
            presses=("single", "long", "double", "single", "double"),
        ),
        _std(
            "distractor",
            104,
            background="noise",
            finger_length_px=72.0,
            skin="olive",
            distractors=("hand", "blob", "moving"),
            region=(0.28, 0.38, 0.5, 0.62),
            rotation_deg=20.0,
        ),
        _std(
            "mirrored",
            105,
            background="plain",
            flex_sign=-1,
            pointing="left",
            finger_length_px=85.0,
            skin="brown",
            motion_blur=True,
            presses=("single", "double", "single", "long", "double"),
        ),
        _std(
            "lighting",
            106,
            background="wood",
            flex_sign=-1,
            pointing="up_left",
            finger_length_px=95.0,
            skin="porcelain",
            noise_sigma=3.5,
            lighting_drift=1.0,
            motion_blur=True,
        ),
        _std(
            "fast_blur",
            507,
            background="noise",
            finger_length_px=65.0,
            skin="dark",
            noise_sigma=2.5,
            motion_blur=True,
            exposure=0.8,
            motion_speed=2.5,
            press_speed=1.6,
            presses=("double", "single", "double", "single", "long", "double"),
        ),
        _std(
            "leave_return",
            108,
            background="plain",
            finger_length_px=80.0,
            skin="medium",
            motion_blur=True,
            leaves_view=True,
            presses=("single", "double", "long", "double"),
        ),
    )
}


def quick_scene(
    name: str = "plain", n_frames: int = 60, seed: int | None = None, **overrides: Any
) -> SceneSpec:
    """A short variant of a standard scene, for tests and demos.

    Parameters
    ----------
    name : str
        Key of :data:`STANDARD_SCENES`.
    n_frames : int
        Clip length in frames.
    seed : int or None
        Seed override (None keeps the standard scene's seed).
    **overrides
        Any other :class:`SceneSpec` field.
    """
    base = STANDARD_SCENES[name]
    kw: dict[str, Any] = {"n_frames": n_frames, **overrides}
    if seed is not None:
        kw["seed"] = seed
    return dataclasses.replace(base, **kw)


# ---------------------------------------------------------------------------
# Random streams
# ---------------------------------------------------------------------------


def _rngs(seed: int) -> dict[str, np.random.Generator]:
    """Independent generators per purpose, all derived from ``seed``."""
    names = ("motion", "appearance", "noise", "distractors")
    kids = np.random.SeedSequence(int(seed)).spawn(len(names))
    return {n: np.random.default_rng(k) for n, k in zip(names, kids, strict=True)}


# ---------------------------------------------------------------------------
# Motion script
# ---------------------------------------------------------------------------


def _minjerk(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u * u)


@dataclass
class _Press:
    kind: str
    t0: float
    rise: float
    hold: float
    fall: float
    theta2: float
    theta1: float
    group: int

    @property
    def t_end(self) -> float:
        return self.t0 + self.rise + self.hold + self.fall

    def activation(self, t: np.ndarray) -> np.ndarray:
        up = _minjerk((t - self.t0) / self.rise)
        down = _minjerk((t - (self.t0 + self.rise + self.hold)) / self.fall)
        return up * (1.0 - down)

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "group": self.group,
            "t_start": round(self.t0, 4),
            "rise_s": round(self.rise, 4),
            "hold_s": round(self.hold, 4),
            "fall_s": round(self.fall, 4),
            "t_end": round(self.t_end, 4),
            "peak_theta2_deg": round(self.theta2, 3),
            "peak_theta1_deg": round(self.theta1, 3),
        }


@dataclass
class _Move:
    t0: float
    t1: float
    a: np.ndarray  # pose (x, y, rot_deg, scale)
    b: np.ndarray


@dataclass
class _Script:
    phi0: float
    flex_sign: int
    L0: float
    ratios: tuple[float, float, float]
    width_ratios: tuple[float, float, float]
    pose0: np.ndarray
    moves: list[_Move]
    presses: list[_Press]
    rest: tuple[float, float]
    wobble: tuple[R.SmoothSignal, R.SmoothSignal]
    drift: tuple[R.SmoothSignal, R.SmoothSignal, R.SmoothSignal, R.SmoothSignal]
    tremor: tuple[float, float, float]
    leave: dict[str, float] | None = None
    lead: float = 0.0

    def hand_pose(self, t: np.ndarray) -> np.ndarray:
        """(n, 4) poses ``x, y, rot_deg, scale`` at times ``t`` (without drift)."""
        pose = np.repeat(self.pose0[None, :], len(t), axis=0)
        for m in self.moves:
            u = _minjerk((t - m.t0) / max(m.t1 - m.t0, 1e-6))[:, None]
            active = (t >= m.t0)[:, None]
            pose = np.where(active, m.a[None, :] + (m.b - m.a)[None, :] * u, pose)
        return pose

    def evaluate(self, t: np.ndarray) -> dict[str, np.ndarray]:
        t = np.asarray(t, dtype=float)
        pose = self.hand_pose(t)
        sc = self.L0 / 80.0
        dx = np.array([self.drift[0](x) for x in t]) * 2.5 * sc
        dy = np.array([self.drift[1](x) for x in t]) * 2.0 * sc
        drot = np.array([self.drift[2](x) for x in t]) * 1.0
        dscale = np.array([self.drift[3](x) for x in t]) * 0.012
        act = np.zeros_like(t)
        peak2 = np.zeros_like(t)
        peak1 = np.zeros_like(t)
        for p in self.presses:
            a = p.activation(t)
            act += a
            peak2 += p.theta2 * a
            peak1 += p.theta1 * a
        rest2 = self.rest[0] + 1.5 * np.array([self.wobble[0](x) for x in t])
        rest1 = self.rest[1] + 1.0 * np.array([self.wobble[1](x) for x in t])
        amp, freq, ph = self.tremor
        trem = amp * np.sin(2 * np.pi * freq * t + ph) * act**4
        theta2 = np.maximum(rest2, 0.3) * (1.0 - act) + peak2 + trem
        theta1 = np.maximum(rest1, 0.2) * (1.0 - act) + peak1 + 0.6 * trem
        return {
            "x": pose[:, 0] + dx,
            "y": pose[:, 1] + dy,
            "phi": self.phi0 + pose[:, 2] + drot,
            "scale": pose[:, 3] * (1.0 + dscale),
            "theta2": theta2,
            "theta1": theta1,
            "mcp_flex": _MCP_FLEX_PER_PIP * theta2,
            "activation": act,
        }


def _chain_points(
    x: np.ndarray,
    y: np.ndarray,
    phi: np.ndarray,
    L: np.ndarray,
    theta2: np.ndarray,
    theta1: np.ndarray,
    mcp_flex: np.ndarray,
    s: int,
    ratios: tuple[float, float, float],
) -> np.ndarray:
    """(n, 4, 2) joint points mcp, pip, dip, tip."""
    a1 = np.radians(phi + s * mcp_flex)
    a2 = a1 + np.radians(s * theta2)
    a3 = a2 + np.radians(s * theta1)
    mcp = np.stack([x, y], axis=-1)
    pip = mcp + (L * ratios[0])[:, None] * np.stack([np.cos(a1), np.sin(a1)], axis=-1)
    dip = pip + (L * ratios[1])[:, None] * np.stack([np.cos(a2), np.sin(a2)], axis=-1)
    tip = dip + (L * ratios[2])[:, None] * np.stack([np.cos(a3), np.sin(a3)], axis=-1)
    return np.stack([mcp, pip, dip, tip], axis=1)


def _hand_keypoints_local() -> np.ndarray:
    # fist front/bottom, thumb base, back of the hand: must stay in view
    return np.array([[0.45, 0.25], [0.35, 1.3], [-0.9, 1.15], [-1.0, -0.2]])


def _pose_fits(spec: SceneSpec, script_like: dict[str, Any], pose: np.ndarray) -> bool:
    x, y, rot, scale = pose
    W, H = spec.width, spec.height
    s = spec.flex_sign
    L = script_like["L0"] * scale
    phi = script_like["phi0"] + rot
    one = np.ones(1)
    pts = []
    for th2, th1 in ((0.0, 0.0), _FLEX_MAX):
        p = _chain_points(
            x * one,
            y * one,
            phi * one,
            L * one,
            th2 * one,
            th1 * one,
            _MCP_FLEX_PER_PIP * th2 * one,
            s,
            script_like["ratios"],
        )[0]
        pts.append(p)
    pts = np.concatenate(pts)
    m = 0.22 * L
    if not ((pts[:, 0] >= m).all() and (pts[:, 0] <= W - 1 - m).all()):
        return False
    if not ((pts[:, 1] >= m).all() and (pts[:, 1] <= H - 1 - m).all()):
        return False
    d = np.array([math.cos(math.radians(phi)), math.sin(math.radians(phi))])
    n = s * R.perp(d)
    kp = np.array([x, y]) + L * (_hand_keypoints_local() @ np.stack([d, n]))
    return bool(
        (kp[:, 0] >= 2).all()
        and (kp[:, 0] <= W - 3).all()
        and (kp[:, 1] >= 2).all()
        and (kp[:, 1] <= H - 3).all()
    )


def _sample_pose(
    rng: np.random.Generator,
    spec: SceneSpec,
    base: dict[str, Any],
    current: np.ndarray | None,
    max_move: float = math.inf,
) -> np.ndarray:
    """A random hand pose ``(x, y, rot_deg, scale)`` that keeps the finger in view.

    With ``current``, prefer poses whose knuckle moves between a minimum
    distance and ``max_move`` pixels.
    """
    W, H = spec.width, spec.height
    x0, y0, x1, y1 = spec.region
    min_move = min(0.12 * min(W, H), 0.5 * max_move)
    fallback, fallback_err = None, math.inf
    for _ in range(400):
        pose = np.array(
            [
                rng.uniform(x0 * W, x1 * W),
                rng.uniform(y0 * H, y1 * H),
                rng.uniform(-spec.rotation_deg, spec.rotation_deg),
                rng.uniform(1.0 - spec.scale_range, 1.0 + spec.scale_range),
            ]
        )
        if not _pose_fits(spec, base, pose):
            continue
        if current is None:
            return pose
        dist = float(np.hypot(*(pose[:2] - current[:2])))
        if min_move <= dist <= max_move:
            return pose
        err = max(min_move - dist, dist - max_move)
        if err < fallback_err:
            fallback, fallback_err = pose, err
    if fallback is not None:
        return fallback
    # nothing fits (tiny frame or huge finger): centre, straight, smallest scale
    return np.array([0.35 * W, 0.5 * H, 0.0, 1.0 - spec.scale_range])


def _exit_pose(
    rng: np.random.Generator, spec: SceneSpec, base: dict[str, Any], pose: np.ndarray
) -> np.ndarray:
    """A pose translated backwards (along -pointing) until the whole finger is out of view."""
    x, y, rot, scale = pose
    L = base["L0"] * scale
    phi = math.radians(base["phi0"] + rot)
    ang = phi + math.pi + math.radians(rng.uniform(-20, 20))
    u = np.array([math.cos(ang), math.sin(ang)])
    one = np.ones(1)
    pts = _chain_points(
        x * one,
        y * one,
        np.degrees(phi) * one,
        L * one,
        0 * one,
        0 * one,
        0 * one,
        1,
        base["ratios"],
    )[0]
    W, H = spec.width, spec.height
    margin = 0.35 * L + 15.0
    dist = 0.0
    for p in pts:
        cands = []
        for comp, lo, hi in ((0, 0.0, W - 1.0), (1, 0.0, H - 1.0)):
            if u[comp] > 1e-9:
                cands.append((hi - p[comp]) / u[comp])
            elif u[comp] < -1e-9:
                cands.append((lo - p[comp]) / u[comp])
        dist = max(dist, min(cands) + margin / max(abs(u[0]), abs(u[1])))
    return np.array([x + u[0] * dist, y + u[1] * dist, rot, scale])


def _build_script(spec: SceneSpec, rng: np.random.Generator) -> _Script:
    T = spec.duration
    L0 = float(spec.finger_length_px)
    ratios = (1.0, float(rng.uniform(*_MIDDLE_RATIO)), float(rng.uniform(*_DISTAL_RATIO)))
    w1 = float(rng.uniform(*_WIDTH_RATIO))
    width_ratios = (w1, w1 * float(rng.uniform(0.85, 0.89)), w1 * float(rng.uniform(0.76, 0.80)))
    base = {"L0": L0, "phi0": spec.pointing_deg, "ratios": ratios}
    pose = _sample_pose(rng, spec, base, None)
    pose0 = pose.copy()
    moves: list[_Move] = []
    presses: list[_Press] = []
    ps = spec.press_speed
    short = T < 3.0
    lead = float(rng.uniform(0.15, 0.3) if short else rng.uniform(0.35, 0.6))

    v_avg = _MOVE_SPEED * min(spec.width, spec.height) * spec.motion_speed

    def move_in_gap(a: float, b: float) -> None:
        nonlocal pose
        window = b - a - 0.12
        if window < 0.25:
            return
        new = _sample_pose(rng, spec, base, pose, max_move=v_avg * window)
        dist = float(np.hypot(*(new[:2] - pose[:2])))
        dur = min(window, max(0.25, dist / v_avg))
        start = a + 0.06 + float(rng.uniform(0, window - dur))
        moves.append(_Move(start, start + dur, pose.copy(), new))
        pose = new

    def ramp(quick: bool = False) -> float:
        lo, hi = (0.14, 0.19) if quick else (0.2, 0.28)
        return float(rng.uniform(lo, hi)) / ps

    def peaks() -> tuple[float, float]:
        return float(rng.uniform(35.0, 60.0)), float(rng.uniform(20.0, 40.0))

    def plan(kind: str, t0: float, group: int) -> list[_Press]:
        if kind == "single":
            th = peaks()
            return [_Press(kind, t0, ramp(), float(rng.uniform(0.15, 0.3)), ramp(), *th, group)]
        if kind == "long":
            th = peaks()
            return [_Press(kind, t0, ramp(), float(rng.uniform(0.9, 1.2)), ramp(), *th, group)]
        th = peaks()
        p1 = _Press(kind, t0, ramp(True), float(rng.uniform(0.1, 0.18)), ramp(True), *th, group)
        gap = float(rng.uniform(0.04, 0.1))
        th = peaks()
        t2 = p1.t_end + gap
        p2 = _Press(kind, t2, ramp(True), float(rng.uniform(0.1, 0.18)), ramp(True), *th, group)
        return [p1, p2]

    move_in_gap(0.0, lead)
    t = lead
    leave: dict[str, float] | None = None
    leave_after = 1 if T < 7.0 else 2
    group = 0
    kinds = spec.presses or ("single",)
    i = 0
    tail = 0.15 if short else 0.4
    while True:
        if spec.leaves_view and leave is None and group >= leave_after:
            t_exit = t + 0.1
            out_pose = _exit_pose(rng, spec, base, pose)
            d_exit = min(1.0, max(0.5, float(np.hypot(*(out_pose[:2] - pose[:2]))) / (3 * v_avg)))
            d_away = float(rng.uniform(0.8, 1.2))
            moves.append(_Move(t_exit, t_exit + d_exit, pose.copy(), out_pose))
            t_ret = t_exit + d_exit + d_away
            new = _sample_pose(rng, spec, base, None)
            d_back = min(1.0, max(0.5, float(np.hypot(*(out_pose[:2] - new[:2]))) / (3 * v_avg)))
            moves.append(_Move(t_ret, t_ret + d_back, out_pose, new))
            pose = new
            leave = {
                "t_exit_start": t_exit,
                "t_away": t_exit + d_exit,
                "t_return_start": t_ret,
                "t_back": t_ret + d_back,
            }
            t = t_ret + d_back + 0.35
            continue
        kind = kinds[i % len(kinds)]
        ev = plan(kind, t, group)
        if ev[-1].t_end + tail > T:
            if spec.leaves_view and leave is None and group < leave_after and group > 0:
                leave_after = group  # short clip: leave now so the scene still leaves
                continue
            break
        presses.extend(ev)
        group += 1
        i += 1
        t_end = ev[-1].t_end
        gap = float(rng.uniform(0.45, 0.7) if short else rng.uniform(0.6, 1.1))
        move_in_gap(t_end, min(t_end + gap, T))
        t = t_end + gap
    if t < T:
        move_in_gap(t, T)
    return _Script(
        phi0=spec.pointing_deg,
        flex_sign=spec.flex_sign,
        L0=L0,
        ratios=ratios,
        width_ratios=width_ratios,
        pose0=pose0,
        moves=moves,
        presses=presses,
        rest=(float(rng.uniform(2.0, 7.0)), float(rng.uniform(1.0, 5.0))),
        wobble=(R.SmoothSignal(rng, (1.5, 4.0)), R.SmoothSignal(rng, (1.5, 4.0))),
        drift=tuple(R.SmoothSignal(rng, (1.5, 5.0)) for _ in range(4)),  # type: ignore[arg-type]
        tremor=(
            float(rng.uniform(0.4, 0.9)),
            float(rng.uniform(6.0, 9.0)),
            float(rng.uniform(0, 6.3)),
        ),
        leave=leave,
        lead=lead,
    )


def _script_for(spec: SceneSpec) -> _Script:
    """Build the script; retry (same stream) until no visible frame leaves the image."""
    rng = _rngs(spec.seed)["motion"]
    t = np.arange(spec.n_frames) / spec.fps
    script = _build_script(spec, rng)
    for _ in range(12):
        pts = _points_of(script, t)
        inside = _inside(pts, spec.width, spec.height, margin=2.0)
        if script.leave is not None:
            lv = script.leave
            away = (t >= lv["t_exit_start"]) & (t <= lv["t_back"])
            inside |= away
        if inside.all():
            return script
        script = _build_script(spec, rng)
    return script


def _points_of(script: _Script, t: np.ndarray) -> np.ndarray:
    ev = script.evaluate(t)
    return _chain_points(
        ev["x"],
        ev["y"],
        ev["phi"],
        script.L0 * ev["scale"],
        ev["theta2"],
        ev["theta1"],
        ev["mcp_flex"],
        script.flex_sign,
        script.ratios,
    )


def _inside(pts: np.ndarray, W: int, H: int, margin: float = 0.0) -> np.ndarray:
    """(n,) whether all joints of each frame lie inside the image."""
    x, y = pts[..., 0], pts[..., 1]
    ok = (x >= margin) & (x <= W - 1 - margin) & (y >= margin) & (y <= H - 1 - margin)
    return ok.all(axis=-1)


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


# ---------------------------------------------------------------------------
# Rendering
# ---------------------------------------------------------------------------


@dataclass
class _TruthArrays:
    """Truth as arrays of pose parameters, for sub-frame interpolation."""

    mcp: np.ndarray
    ang: np.ndarray  # (n, 3) unwrapped absolute phalanx angles, rad
    lengths: np.ndarray
    widths: np.ndarray
    phi: np.ndarray  # unwrapped hand angle, rad
    flex_sign: int

    @staticmethod
    def of(truth: Sequence[dict[str, Any]], flex_sign: int) -> _TruthArrays:
        P = np.array([[r["mcp"], r["pip"], r["dip"], r["tip"]] for r in truth], dtype=float)
        seg = np.diff(P, axis=1)
        ang = np.unwrap(np.arctan2(seg[..., 1], seg[..., 0]), axis=0)
        lengths = np.hypot(seg[..., 0], seg[..., 1])
        widths = np.array([r["widths"] for r in truth], dtype=float)
        phi = np.unwrap(np.radians([r["hand_angle_deg"] for r in truth]))
        return _TruthArrays(P[:, 0], ang, lengths, widths, phi, flex_sign)

    def at(self, f: float) -> dict[str, Any]:
        n = len(self.phi)
        f = min(max(f, 0.0), n - 1.0)
        i0 = int(math.floor(f))
        i1 = min(i0 + 1, n - 1)
        w = f - i0

        def lerp(a: np.ndarray) -> np.ndarray:
            return a[i0] * (1.0 - w) + a[i1] * w

        mcp = lerp(self.mcp)
        ang = lerp(self.ang)
        ln = lerp(self.lengths)
        pts = [mcp]
        for k in range(3):
            pts.append(pts[-1] + ln[k] * np.array([math.cos(ang[k]), math.sin(ang[k])]))
        return {"points": np.array(pts), "widths": lerp(self.widths), "phi": float(lerp(self.phi))}


def _index_chain(points: np.ndarray, widths: np.ndarray, flex_sign: int) -> R.Chain:
    w1, w2, w3 = (float(w) for w in widths)
    L = float(np.hypot(*(points[1] - points[0])))
    radii = np.array([0.52 * w1, 0.25 * (w1 + w2), 0.25 * (w2 + w3), 0.45 * w3])
    return R.Chain(
        points=np.asarray(points, dtype=float),
        radii=radii,
        palm_sign=float(flex_sign),
        base_ext=0.3 * L,
        nail=True,
        pulp=True,
        crease=1.0,
        wrinkles=1.0,
        tone=1.0,
        unit_len=L,
    )


@dataclass
class _Mover:
    anchor: np.ndarray
    amp: np.ndarray
    freq: np.ndarray
    phase: np.ndarray
    angle0: float
    length: float
    radius: float
    skin: R.Skin

    def caps(self, t: float) -> np.ndarray:
        c = self.anchor + self.amp * np.sin(2 * np.pi * self.freq * t + self.phase)
        a = math.radians(self.angle0 + 20.0 * math.sin(2 * np.pi * 0.13 * t + self.phase[0]))
        d = np.array([math.cos(a), math.sin(a)]) * self.length / 2
        r = self.radius
        return np.array([[c[0] - d[0], c[1] - d[1], c[0] + d[0], c[1] + d[1], r, 0.8 * r]])


@dataclass
class _Appearance:
    skin_name: str
    skin: R.Skin
    light: R.Light
    sprite: R.Sprite
    background: np.ndarray
    lighting: R.Lighting
    movers: list[_Mover] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)


def _hand_dirs(phi_rad: float, flex_sign: int) -> tuple[np.ndarray, np.ndarray]:
    d = np.array([math.cos(phi_rad), math.sin(phi_rad)])
    return d, flex_sign * R.perp(d)


def _hand_layer_bbox(
    pose: dict[str, Any], flex_sign: int, W: int, H: int
) -> tuple[float, float, float, float]:
    P = pose["points"]
    L = float(np.hypot(*(P[1] - P[0])))
    d, n = _hand_dirs(pose["phi"], flex_sign)
    sb = R.sprite_screen_bbox(P[0], d, n, L)
    cb = _index_chain(P, pose["widths"], flex_sign).bbox()
    return (min(sb[0], cb[0]), min(sb[1], cb[1]), max(sb[2], cb[2]), max(sb[3], cb[3]))


def _clip_box(
    box: tuple[float, float, float, float], W: int, H: int
) -> tuple[int, int, int, int] | None:
    x0 = max(0, int(math.floor(box[0])) - 2)
    y0 = max(0, int(math.floor(box[1])) - 2)
    x1 = min(W, int(math.ceil(box[2])) + 3)
    y1 = min(H, int(math.ceil(box[3])) + 3)
    if x0 >= x1 or y0 >= y1:
        return None
    return x0, y0, x1, y1


def _hand_frame_layer(
    spec: SceneSpec, app: _Appearance, ta: _TruthArrays, i: int
) -> R.Layer | None:
    """The hand for frame ``i`` as a premultiplied layer, motion-blurred if asked.

    With motion blur the exposure is sampled at ``k`` sub-frame poses (``k``
    grows with the largest displacement of joints and hand during the
    exposure); the hand sprite and the finger are averaged separately, then
    the averaged finger is laid over the averaged hand and the steps between
    samples are smoothed by a small Gaussian.
    """
    W, H = spec.width, spec.height
    offsets = [0.0]
    disp = disp_body = 0.0
    if spec.motion_blur and len(ta.phi) > 1:
        pa = ta.at(i - 0.5 * spec.exposure)
        pb = ta.at(i + 0.5 * spec.exposure)

        def keypts(p: dict[str, Any]) -> np.ndarray:
            P = p["points"]
            L = float(np.hypot(*(P[1] - P[0])))
            d, n = _hand_dirs(p["phi"], spec.flex_sign)
            body = P[0] + L * (np.array([[-1.0, 0.4], [0.35, 1.3]]) @ np.stack([d, n]))
            return np.concatenate([P, body])

        moved = np.hypot(*(keypts(pb) - keypts(pa)).T)
        disp = float(moved.max())
        disp_body = float(moved[[0, 4, 5]].max())
        k = int(min(6, max(1, math.ceil(disp / 4.0))))
        if k > 1:
            offsets = [((j + 0.5) / k - 0.5) * spec.exposure for j in range(k)]
    poses = [ta.at(i + o) for o in offsets]
    boxes = [_hand_layer_bbox(p, spec.flex_sign, W, H) for p in poses]
    box = (
        min(b[0] for b in boxes),
        min(b[1] for b in boxes),
        max(b[2] for b in boxes),
        max(b[3] for b in boxes),
    )
    pad = 3 if len(offsets) > 1 else 0
    cb = _clip_box((box[0] - pad, box[1] - pad, box[2] + pad, box[3] + pad), W, H)
    if cb is None:
        return None
    x0, y0, x1, y1 = cb
    rect = (x0, y0, x1 - x0, y1 - y0)
    wgt = np.float32(1.0 / len(poses))
    body = None
    chains = []
    for p in poses:
        P = p["points"]
        L = float(np.hypot(*(P[1] - P[0])))
        d, n = _hand_dirs(p["phi"], spec.flex_sign)
        col, alpha = R.warp_sprite(app.sprite, rect, P[0], d, n, L)
        if body is None:
            body = (col, alpha)
        else:
            body[0][...] += col
            body[1][...] += alpha
        chains.append(_index_chain(P, p["widths"], spec.flex_sign))
    assert body is not None
    body_col, body_alpha = body
    if len(poses) > 1:
        body_col *= wgt
        body_alpha *= wgt
        # smooth the steps between sub-frame samples
        sigma = 0.3 * disp_body / len(poses)
        if sigma > 0.3:
            body_col = cv2.GaussianBlur(body_col, (0, 0), sigma)
            body_alpha = cv2.GaussianBlur(body_alpha, (0, 0), sigma)
    layer = R.Layer(x0, y0, body_col, body_alpha)
    if len(poses) == 1:
        R.render_chain(layer, chains[0], app.skin, app.light)
        return layer
    fb = [c.bbox() for c in chains]
    fcb = _clip_box(
        (
            min(b[0] for b in fb),
            min(b[1] for b in fb),
            max(b[2] for b in fb),
            max(b[3] for b in fb),
        ),
        W,
        H,
    )
    if fcb is not None:
        fx0, fy0, fx1, fy1 = fcb
        facc = R.Layer.empty(fx0, fy0, fx1 - fx0, fy1 - fy0)
        for ch in chains:
            sub = R.Layer.empty(fx0, fy0, fx1 - fx0, fy1 - fy0)
            R.render_chain(sub, ch, app.skin, app.light, shadow=0.0)
            facc.col += sub.col * wgt
            facc.alpha += sub.alpha * wgt
        sigma = 0.3 * disp / len(poses)
        if sigma > 0.3:
            facc.col = cv2.GaussianBlur(facc.col, (0, 0), sigma)
            facc.alpha = cv2.GaussianBlur(facc.alpha, (0, 0), sigma)
        sl = (slice(fy0 - y0, fy1 - y0), slice(fx0 - x0, fx1 - x0))
        part = R.Layer(fx0, fy0, layer.col[sl], layer.alpha[sl])
        # a little contact shadow of the finger on the hand, from the mean alpha
        part.col *= (
            np.float32(1.0)
            - np.float32(0.25)
            * cv2.GaussianBlur(facc.alpha, (0, 0), 2.0)
            * (np.float32(1.0) - facc.alpha)
        )[..., None]
        part.over_premult(facc.col, facc.alpha)
    return layer


def _occupancy(spec: SceneSpec, ta: _TruthArrays, pad: float) -> np.ndarray:
    """uint8 mask of everything the moving hand ever covers (255), padded."""
    W, H = spec.width, spec.height
    occ = np.zeros((H, W), np.uint8)
    outline = R.hand_outline_local()
    for i in range(0, len(ta.phi)):
        P = ta.at(i)["points"]
        L = float(np.hypot(*(P[1] - P[0])))
        d, n = _hand_dirs(ta.phi[i], spec.flex_sign)
        poly = P[0] + L * (outline @ np.stack([d, n]))
        cv2.fillPoly(occ, [np.round(poly).astype(np.int32)], 255)
        th = int(round(ta.widths[i, 0] + 2 * pad))
        cv2.polylines(occ, [np.round(P).astype(np.int32)], False, 255, th)
    if pad > 0:
        k = int(2 * pad + 1)
        occ = cv2.dilate(occ, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    return occ


def _free_distance(occ: np.ndarray) -> np.ndarray:
    free = (occ == 0).astype(np.uint8)
    return cv2.distanceTransform(free, cv2.DIST_L2, 5)


def _place(
    rng: np.random.Generator,
    dist: np.ndarray,
    footprint: Callable[[np.random.Generator], dict[str, Any]],
    n_cand: int = 300,
    min_clearance: float | None = None,
) -> tuple[dict[str, Any] | None, float]:
    """Best of ``n_cand`` random candidates by clearance from the hand.

    ``footprint(rng)`` draws a candidate: a dict with sample points ``pts``
    (n, 2), their radii ``radii`` and optionally ``need_inside`` (which points
    must be in the frame). The clearance is the smallest free distance minus
    radius over the points in the frame. Without ``min_clearance`` the
    candidate with the largest clearance wins; with it, the most visible
    candidate (largest fraction of points in the frame) among those that
    have at least that clearance, falling back to the largest clearance.
    """
    H, W = dist.shape
    best, best_score = None, -1e9
    vis_best, vis_key = None, (-1.0, -1e9)
    for _ in range(n_cand):
        cand = footprint(rng)
        pts, radii = cand["pts"], cand["radii"]
        xi = np.round(pts[:, 0]).astype(int)
        yi = np.round(pts[:, 1]).astype(int)
        inside = (xi >= 0) & (xi < W) & (yi >= 0) & (yi < H)
        need = cand.get("need_inside", np.ones(len(pts), bool))
        if not inside[need].all() or not inside.any():
            continue
        score = float((dist[yi[inside], xi[inside]] - radii[inside]).min())
        if score > best_score:
            best, best_score = cand, score
        if min_clearance is not None and score >= min_clearance:
            key = (round(float(inside.mean()), 2), score)
            if key > vis_key:
                vis_best, vis_key = cand, key
    if vis_best is not None:
        return vis_best, vis_key[1]
    return best, best_score


def _hand_footprint(g: np.random.Generator, W: int, H: int, L0: float) -> dict[str, Any]:
    """A random second hand with a strongly bent index finger (candidate for :func:`_place`)."""
    L = L0 * g.uniform(0.7, 0.95)
    phi = g.uniform(-180, 180)
    fs = int(g.choice([-1, 1]))
    th2, th1 = g.uniform(55, 85), g.uniform(30, 60)
    one = np.ones(1)
    x, y = g.uniform(0, W), g.uniform(0, H)
    P = _chain_points(
        x * one, y * one, phi * one, L * one, th2 * one, th1 * one, 0.3 * th2 * one, fs,
        (1.0, 0.62, 0.52),
    )[0]  # fmt: skip
    d, n = _hand_dirs(math.radians(phi), fs)
    poly = P[0] + L * (R.hand_outline_local() @ np.stack([d, n]))
    seg = np.linspace(0, 1, 5)[:, None]
    edges = [poly[i] + seg * (poly[(i + 1) % len(poly)] - poly[i]) for i in range(len(poly))]
    body = np.concatenate(edges)
    palm = P[0] + L * np.array([-0.5, 0.6]) @ np.stack([d, n])
    pts = np.concatenate([P, body, palm[None]])
    radii = np.concatenate([np.full(4, 0.25 * L), np.zeros(len(body)), [0.5 * L]])
    need = np.zeros(len(pts), bool)
    need[:4] = True  # its finger must be in view
    return {
        "pts": pts,
        "radii": radii,
        "need_inside": need,
        "P": P,
        "phi": math.radians(phi),
        "fs": fs,
        "L": L,
        "poly": poly,
    }


def _blob_footprint(g: np.random.Generator, W: int, H: int, L0: float) -> dict[str, Any]:
    """A random skin-coloured elongated blob (candidate for :func:`_place`)."""
    r = g.uniform(0.3, 0.55) * L0
    ln = g.uniform(0.5, 1.6) * L0
    a = g.uniform(0, np.pi)
    c = np.array([g.uniform(0, W), g.uniform(0, H)])
    d = np.array([math.cos(a), math.sin(a)]) * ln / 2
    return {"pts": np.array([c - d, c, c + d]), "radii": np.full(3, r), "c": c, "d": d, "r": r}


def _point_footprint(g: np.random.Generator, W: int, H: int, reach: float) -> dict[str, Any]:
    """A random centre with a clearance radius (candidate for :func:`_place`)."""
    c = np.array([g.uniform(0, W), g.uniform(0, H)])
    a = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    ring = c + reach * np.stack([np.cos(a), np.sin(a)], axis=1)  # for the visible fraction
    need = np.zeros(9, bool)
    need[0] = True
    pts = np.concatenate([c[None, :], ring])
    return {"pts": pts, "radii": np.r_[reach, np.zeros(8)], "c": c, "need_inside": need}


def _build_distractors(
    spec: SceneSpec, app: _Appearance, ta: _TruthArrays, rng: np.random.Generator
) -> list[dict[str, Any]]:
    """Bake static distractors into the background and set up moving ones.

    Each one is placed where it keeps the largest clearance from everything
    the hand covers during the whole clip (and from the distractors placed
    before it), so they never overlap the finger.
    """
    W, H = spec.width, spec.height
    occ = _occupancy(spec, ta, pad=10.0)
    info: list[dict[str, Any]] = []
    L0 = spec.finger_length_px
    for kind in spec.distractors:
        dist = _free_distance(occ)
        tone = spec.skin or app.skin_name
        skin = R.Skin.make(rng, R.skin_bgr(tone) * rng.uniform(0.9, 1.08))
        if kind == "hand":
            fph = partial(_hand_footprint, W=W, H=H, L0=L0)
            cand, score = _place(rng, dist, fph, min_clearance=12.0)
            if cand is None:
                continue
            L = cand["L"]
            d, n = _hand_dirs(cand["phi"], cand["fs"])
            widths = np.array([0.38, 0.33, 0.29]) * L
            sprite = R.build_hand_sprite(skin, app.light.to_local(d, n), max(24.0, L), rng)
            pose = {"points": cand["P"], "widths": widths, "phi": cand["phi"]}
            cb = _clip_box(_hand_layer_bbox(pose, cand["fs"], W, H), W, H)
            if cb is not None:
                x0, y0, x1, y1 = cb
                layer = R.Layer.empty(x0, y0, x1 - x0, y1 - y0)
                R.draw_sprite(sprite, layer, cand["P"][0], d, n, L)
                R.render_chain(layer, _index_chain(cand["P"], widths, cand["fs"]), skin, app.light)
                R.composite(app.background, layer)
            cv2.fillPoly(occ, [np.round(cand["poly"]).astype(np.int32)], 255)
            cv2.polylines(occ, [np.round(cand["P"]).astype(np.int32)], False, 255, int(0.5 * L))
            info.append(
                {
                    "kind": kind,
                    "mcp": np.round(cand["P"][0], 2).tolist(),
                    "tip": np.round(cand["P"][3], 2).tolist(),
                    "clearance_px": round(score, 2),
                }
            )
        elif kind == "blob":
            fpb = partial(_blob_footprint, W=W, H=H, L0=L0)
            cand, score = _place(rng, dist, fpb, min_clearance=12.0)
            if cand is None:
                continue
            c, d, r = cand["c"], cand["d"], cand["r"]
            caps = np.array([[c[0] - d[0], c[1] - d[1], c[0] + d[0], c[1] + d[1], r, 0.85 * r]])
            ext = np.abs(d) + r
            cb = _clip_box((c[0] - ext[0], c[1] - ext[1], c[0] + ext[0], c[1] + ext[1]), W, H)
            if cb is not None:
                x0, y0, x1, y1 = cb
                layer = R.Layer.empty(x0, y0, x1 - x0, y1 - y0)
                R.render_blob(layer, caps, skin, app.light, unit_len=L0)
                R.composite(app.background, layer)
            cv2.circle(occ, tuple(int(v) for v in np.round(c)), int(np.hypot(*d) + r), 255, -1)
            info.append(
                {"kind": kind, "centre": np.round(c, 2).tolist(), "clearance_px": round(score, 2)}
            )
        elif kind == "moving":
            radius = float(rng.uniform(0.2, 0.3) * L0)
            length = float(rng.uniform(0.6, 1.1) * L0)
            fp = partial(_point_footprint, W=W, H=H, reach=length / 2 + radius)
            cand, score = _place(rng, dist, fp, min_clearance=max(20.0, 0.6 * L0))
            if cand is None:
                continue
            room = max(0.0, score - 4.0)  # how far the object may wander
            ang = rng.uniform(0, np.pi)
            amp = min(0.9 * L0, room) * np.array([abs(math.cos(ang)), abs(math.sin(ang))])
            mover = _Mover(
                anchor=cand["c"],
                amp=amp,
                freq=rng.uniform(0.08, 0.25, 2),
                phase=rng.uniform(0, 2 * np.pi, 2),
                angle0=float(rng.uniform(0, 180)),
                length=length,
                radius=radius,
                skin=skin,
            )
            app.movers.append(mover)
            reach = int(np.hypot(*amp) + length / 2 + radius)
            cv2.circle(occ, tuple(int(v) for v in np.round(cand["c"])), reach, 255, -1)
            info.append(
                {
                    "kind": kind,
                    "anchor": np.round(cand["c"], 2).tolist(),
                    "amplitude_px": np.round(amp, 2).tolist(),
                    "clearance_px": round(score, 2),
                }
            )
    return info


def _appearance(spec: SceneSpec, truth: Sequence[dict[str, Any]]) -> _Appearance:
    rngs = _rngs(spec.seed)
    rng = rngs["appearance"]
    W, H = spec.width, spec.height
    skin_name = spec.skin or str(rng.choice(list(R.SKIN_TONES_RGB)))
    skin = R.Skin.make(rng, R.skin_bgr(skin_name))
    light = R.Light(
        (
            float(rng.uniform(-0.45, 0.45)),
            float(rng.uniform(-0.75, -0.35)),
            float(rng.uniform(0.55, 0.85)),
        )
    )
    ta = _TruthArrays.of(truth, spec.flex_sign)
    L_max = float(ta.lengths[:, 0].max()) if len(truth) else spec.finger_length_px
    d0, n0 = _hand_dirs(math.radians(spec.pointing_deg), spec.flex_sign)
    sprite = R.build_hand_sprite(skin, light.to_local(d0, n0), max(24.0, 1.05 * L_max), rng)
    background = R.BACKGROUNDS[spec.background](rng, H, W).astype(np.float32)
    lighting = R.Lighting(rng, spec.lighting_drift, W, H, spec.duration)
    app = _Appearance(skin_name, skin, light, sprite, background, lighting)
    dist_info = _build_distractors(spec, app, ta, rngs["distractors"]) if spec.distractors else []
    app.info = {
        "skin_tone": skin_name,
        "skin_bgr": [round(float(c), 2) for c in skin.base],
        "light_direction": [round(v, 4) for v in light.direction],
        "background": spec.background,
        "distractors": dist_info,
    }
    return app


def _render(
    spec: SceneSpec, truth: Sequence[dict[str, Any]], app: _Appearance, draw_hand: bool
) -> Iterator[np.ndarray]:
    ta = _TruthArrays.of(truth, spec.flex_sign)
    noise = R.SensorNoise(_rngs(spec.seed)["noise"], spec.noise_sigma)
    for i, row in enumerate(truth):
        t = float(row["t"])
        frame = app.background.copy()
        if app.movers:
            full = R.Layer(0, 0, frame, np.zeros(frame.shape[:2], np.float32))
            for m in app.movers:
                R.render_blob(full, m.caps(t), m.skin, app.light, unit_len=spec.finger_length_px)
        if draw_hand:
            layer = _hand_frame_layer(spec, app, ta, i)
            if layer is not None:
                R.composite(frame, layer)
        app.lighting.apply(frame, t)
        noise.apply(frame)
        yield R.to_uint8(frame)


def render_frames(
    spec: SceneSpec,
    truth: Sequence[dict[str, Any]] | None = None,
    *,
    draw_hand: bool = True,
) -> Iterator[np.ndarray]:
    """Render the frames of a scene one by one.

    Parameters
    ----------
    spec : SceneSpec
        The scene (appearance, lighting and noise come from its seed).
    truth : list of dict, optional
        Ground truth from :func:`generate_truth` (computed when omitted). The
        finger is drawn exactly at the truth's joint points; with motion blur,
        sub-frame poses are interpolated between neighbouring rows.
    draw_hand : bool
        False renders the same frames (background, distractors, lighting,
        identical noise) without the hand, e.g. to compare against.

    Yields
    ------
    ndarray
        ``(height, width, 3)`` BGR uint8 frames.
    """
    if truth is None:
        truth = generate_truth(spec)
    app = _appearance(spec, truth)
    yield from _render(spec, truth, app, draw_hand)


def finger_mask(spec: SceneSpec, row: dict[str, Any], *, hand: bool = False) -> np.ndarray:
    """Boolean silhouette of the index finger (or the whole hand) for one truth row.

    No blur, lighting or noise: the exact geometric coverage (alpha >= 0.5).
    """
    W, H = spec.width, spec.height
    P = np.array([row["mcp"], row["pip"], row["dip"], row["tip"]], dtype=float)
    pose = {
        "points": P,
        "widths": np.asarray(row["widths"], float),
        "phi": math.radians(row["hand_angle_deg"]),
    }
    out = np.zeros((H, W), bool)
    chain = _index_chain(P, pose["widths"], spec.flex_sign)
    box = _hand_layer_bbox(pose, spec.flex_sign, W, H) if hand else chain.bbox()
    cb = _clip_box(box, W, H)
    if cb is None:
        return out
    x0, y0, x1, y1 = cb
    layer = R.Layer.empty(x0, y0, x1 - x0, y1 - y0)
    skin = R.Skin(
        np.full(3, 200, np.float32), np.zeros((0, 4), np.float32), np.full(3, 200, np.float32)
    )
    if hand:
        L = float(np.hypot(*(P[1] - P[0])))
        sprite = R.build_hand_sprite(
            skin, R.Light((0, 0, 1)), max(24.0, L), np.random.default_rng(0)
        )
        R.draw_sprite(sprite, layer, P[0], *_hand_dirs(pose["phi"], spec.flex_sign), L)
    R.render_chain(layer, chain, skin, R.Light((0, 0, 1)), shadow=0.0)
    out[y0:y1, x0:x1] = layer.alpha >= 0.5
    return out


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


def run_cli(args: argparse.Namespace) -> int:
    """Write the requested scenes; print one line per written file."""
    names = args.scene or list(STANDARD_SCENES)
    for name in names:
        spec = STANDARD_SCENES[name]
        kw: dict[str, Any] = {}
        if args.seed is not None:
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

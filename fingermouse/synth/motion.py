"""The motion script of a scene: its random streams, presses, hand moves and
poses, and the joint points it puts the finger at over time."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fingermouse import _render as R
from fingermouse.synth.scenes import (
    _DISTAL_RATIO,
    _FLEX_MAX,
    _MCP_FLEX_PER_PIP,
    _MIDDLE_RATIO,
    _MOVE_SPEED,
    _WIDTH_RATIO,
    SceneSpec,
)

# ---------------------------------------------------------------------------
# Random streams
# ---------------------------------------------------------------------------


def _rngs(seed: int) -> dict[str, np.random.Generator]:
    """Independent generators per purpose, all derived from ``seed``."""
    # (appending a name keeps the earlier streams: spawn children go by index)
    names = ("motion", "appearance", "noise", "distractors", "clutter")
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
        k = spec.press_depth  # (x * 1.0 is exactly x: the standard scenes are unchanged)
        return float(rng.uniform(35.0, 60.0)) * k, float(rng.uniform(20.0, 40.0)) * k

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

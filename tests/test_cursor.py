"""Tests of fingermouse.cursor (1 euro filter, absolute / relative mapping,
freezing) and of the pointer freeze in FingerMouse."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from fingermouse.cursor import (
    CursorMapper,
    IdentityFilter,
    LowPassFilter,
    OneEuroFilter,
    smoothing_factor,
)
from fingermouse.events import Event
from fingermouse.gestures import FingerMouse, GestureRecognizer

# ---------------------------------------------------------------------------
# 1 euro filter
# ---------------------------------------------------------------------------


def test_one_euro_matches_hand_computed_reference() -> None:
    """Three steps of the paper's algorithm written out by hand:
    min_cutoff 1 Hz, beta 0.5, d_cutoff 1 Hz, samples 0, 1, 1.5 at 0, 0.1, 0.2 s."""
    te = 0.1

    def alpha(fc: float) -> float:  # 1 / (1 + tau / te), tau = 1 / (2 pi fc)
        return 1.0 / (1.0 + 1.0 / (2.0 * math.pi * fc * te))

    # step 0: the first sample passes, dx = 0
    x0, dx0 = 0.0, 0.0
    # step 1
    edx1 = alpha(1.0) * ((1.0 - x0) / te) + (1 - alpha(1.0)) * dx0
    a1 = alpha(1.0 + 0.5 * abs(edx1))
    x1 = a1 * 1.0 + (1 - a1) * x0
    # step 2 (the derivative uses the previous *filtered* value)
    edx2 = alpha(1.0) * ((1.5 - x1) / te) + (1 - alpha(1.0)) * edx1
    a2 = alpha(1.0 + 0.5 * abs(edx2))
    x2 = a2 * 1.5 + (1 - a2) * x1
    assert alpha(1.0) == pytest.approx(0.3858695, abs=1e-7)
    assert edx1 == pytest.approx(3.858695, abs=1e-6)
    assert x1 == pytest.approx(0.6479572, abs=1e-7)
    assert x2 == pytest.approx(1.2498171, abs=1e-7)

    f = OneEuroFilter(min_cutoff=1.0, beta=0.5, d_cutoff=1.0)
    got = [float(f.filter(x, t)) for t, x in ((0.0, 0.0), (0.1, 1.0), (0.2, 1.5))]
    assert got == pytest.approx([x0, x1, x2], abs=1e-12)


def test_one_euro_on_points_equals_two_scalar_filters() -> None:
    rng = np.random.default_rng(3)
    pts = np.cumsum(rng.normal(0, 2, (50, 2)), axis=0)
    t = np.cumsum(rng.uniform(0.01, 0.05, 50))
    f2, fx, fy = OneEuroFilter(), OneEuroFilter(), OneEuroFilter()
    for tk, p in zip(t, pts, strict=True):
        out = f2.filter(p, tk)
        assert out.shape == (2,)
        np.testing.assert_allclose(
            out, [fx.filter(p[0], tk), fy.filter(p[1], tk)], rtol=0, atol=1e-12
        )


def test_one_euro_first_sample_reset_and_time_checks() -> None:
    f = OneEuroFilter()
    assert f.filter([5.0, 6.0], 1.0).tolist() == [5.0, 6.0]
    f.filter([7.0, 6.0], 1.1)
    with pytest.raises(ValueError, match="increase"):
        f.filter([7.0, 6.0], 1.1)
    f.reset()
    assert f.filter([1.0, 2.0], 0.0).tolist() == [1.0, 2.0]
    with pytest.raises(ValueError):
        OneEuroFilter(min_cutoff=0.0)
    with pytest.raises(ValueError):
        OneEuroFilter(beta=-1.0)
    lp = LowPassFilter()
    assert float(lp.filter(np.array(4.0), 0.5)) == 4.0
    assert float(lp.filter(np.array(2.0), 0.5)) == 3.0
    assert smoothing_factor(1.0 / 30, 1e9) == pytest.approx(1.0)


def _filter_track(points: np.ndarray, t: np.ndarray, f: OneEuroFilter) -> np.ndarray:
    return np.array([f.filter(p, tk) for p, tk in zip(points, t, strict=True)])


def test_one_euro_jitter_reduction_and_lag() -> None:
    """Default parameters at 30 fps: a still point with 1 px white noise
    (per axis) has its jitter std cut >= 5x; a ramp at 200 px/s lags < 2
    frames. Prints the measurements (docs/gestures.md quotes them)."""
    fps = 30
    rng = np.random.default_rng(7)
    t = np.arange(60 * fps) / fps
    noise = rng.normal(0.0, 1.0, (t.size, 2))
    still = np.array([320.0, 240.0]) + noise
    out = _filter_track(still, t, OneEuroFilter())
    skip = fps  # the first second: the filter settles
    ratio = float(np.mean(noise[skip:].std(axis=0) / (out[skip:] - [320, 240]).std(axis=0)))
    print(f"\njitter std reduction (still point, 1 px noise, 30 fps): {ratio:.2f}x")
    assert ratio >= 5.0

    t = np.arange(10 * fps) / fps
    lags = {}
    for speed in (100.0, 200.0, 400.0):
        truth = np.stack([100.0 + speed * t, 240.0 + 0.0 * t], axis=1)
        for noisy in (False, True):
            x = truth + (noise[: t.size] if noisy else 0.0)
            f = _filter_track(x, t, OneEuroFilter())
            half = t.size // 2  # steady state
            lag_s = float(np.mean(truth[half:, 0] - f[half:, 0])) / speed
            lags[(speed, noisy)] = lag_s * fps
    for (speed, noisy), lag in lags.items():
        print(
            f"ramp {speed:.0f} px/s{' + 1 px noise' if noisy else ''}: lag {lag:.2f} frames "
            f"({lag / fps * 1000:.0f} ms)"
        )
    assert lags[(200.0, False)] < 2.0 and lags[(200.0, True)] < 2.0
    assert lags[(100.0, False)] < 2.0


# ---------------------------------------------------------------------------
# mapping
# ---------------------------------------------------------------------------


def _mapper(**kw: Any) -> CursorMapper:
    kw.setdefault("point_filter", IdentityFilter())
    return CursorMapper(**kw)


def test_absolute_zone_corners_map_to_screen_corners_and_clamp() -> None:
    m = _mapper(zone=(100, 50, 500, 350), screen=(1920, 1080))
    corners = {
        (100, 50): (0, 0),
        (500, 50): (1919, 0),
        (100, 350): (0, 1079),
        (500, 350): (1919, 1079),
        (300, 200): (959.5, 539.5),
    }
    for k, (p, want) in enumerate(corners.items()):
        np.testing.assert_allclose(m.update(k * 0.1, p), want, atol=1e-9)
    for p, want in (((0, 0), (0, 0)), ((1000, 1000), (1919, 1079)), ((300, -50), (959.5, 0))):
        np.testing.assert_allclose(m.map_absolute(p), want, atol=1e-9)
    mirrored = _mapper(zone=(100, 50, 500, 350), screen=(1920, 1080), mirror_x=True)
    np.testing.assert_allclose(mirrored.map_absolute((100, 50)), (1919, 0), atol=1e-9)
    np.testing.assert_allclose(mirrored.map_absolute((400, 350)), (479.75, 1079), atol=1e-9)
    # a zone given right-to-left is a mirror too
    flipped = _mapper(zone=(500, 50, 100, 350), screen=(1920, 1080))
    np.testing.assert_allclose(flipped.map_absolute((100, 50)), (1919, 0), atol=1e-9)
    for bad in ({"zone": (0, 0, 0, 10)}, {"screen": (0, 10)}, {"mode": "joystick"}, {"gain": 0.0}):
        with pytest.raises(ValueError):
            CursorMapper(**bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        m.update(1.0, (np.nan, 1.0))


def test_relative_mode_gain_clamp_mirror_and_acceleration() -> None:
    m = _mapper(mode="relative", screen=(1920, 1080), gain=3.0)
    np.testing.assert_allclose(m.update(0.0, (50, 50)), (959.5, 539.5))  # starts centred
    np.testing.assert_allclose(m.update(0.1, (60, 45)), (989.5, 524.5))  # 3 x (10, -5)
    np.testing.assert_allclose(m.update(0.2, (1060, 45)), (1919, 524.5))  # clamped
    mm = _mapper(mode="relative", gain=2.0, mirror_x=True)
    mm.update(0.0, (50, 50))
    np.testing.assert_allclose(mm.update(0.1, (60, 50)), (939.5, 539.5))
    acc = _mapper(mode="relative", gain=1.0, acceleration=0.5, accel_speed=100.0)
    acc.update(0.0, (0.0, 0.0))
    np.testing.assert_allclose(acc.update(0.1, (5.0, 0.0)), (964.5, 539.5))  # 50 px/s: x1
    # 600 px/s: gain sqrt(6)
    np.testing.assert_allclose(acc.update(0.2, (65.0, 0.0)), (964.5 + 60 * math.sqrt(6), 539.5))


def test_freeze_unfreeze_and_follow() -> None:
    m = _mapper(zone=(0, 0, 640, 480), screen=(1281, 961))  # 2 screen px per image px
    m.update(0.0, (100, 100))
    m.freeze()
    assert m.frozen
    for k in range(1, 5):
        np.testing.assert_allclose(m.update(k * 0.1, (100 + 10 * k, 100)), (200, 200))
    m.unfreeze()
    np.testing.assert_allclose(m.update(0.5, (150, 100)), (300, 200))  # follows the finger
    # follow=True: moves on from the held position, no jump, keeps the offset
    m.freeze(at=(300, 200))
    m.update(0.6, (170, 100))
    m.unfreeze(follow=True)
    np.testing.assert_allclose(m.update(0.7, (180, 100)), (300, 200))
    np.testing.assert_allclose(m.update(0.8, (185, 100)), (310, 200))
    # set_position (a drop): stays there at the next point, then glides back
    # onto the finger with time constant resync_s
    m.set_position((50, 60))
    np.testing.assert_allclose(m.position, (50, 60))
    np.testing.assert_allclose(m.update(0.9, (185, 100)), (50, 60))
    offset = np.array([50.0 - 370.0, 60.0 - 200.0])
    np.testing.assert_allclose(
        m.update(1.0, (185, 100)), np.array([370, 200]) + offset * math.exp(-0.1 / m.resync_s)
    )
    np.testing.assert_allclose(m.update(6.0, (185, 100)), (370, 200), atol=1e-6)
    # relative: the displacement while frozen is dropped
    r = _mapper(mode="relative", gain=1.0)
    r.update(0.0, (0, 0))
    r.freeze()
    r.update(0.1, (40, 0))
    r.unfreeze(follow=True)
    np.testing.assert_allclose(r.update(0.2, (40, 0)), (959.5, 539.5))
    np.testing.assert_allclose(r.update(0.3, (45, 0)), (964.5, 539.5))


def test_snapshot_restore_roundtrip() -> None:
    m = CursorMapper()
    for k in range(5):
        m.update(k / 30, (100 + k, 100))
    snap = m.snapshot()
    a = [m.update((5 + k) / 30, (110 + 3 * k, 100)).tolist() for k in range(5)]
    m.restore(snap)
    b = [m.update((5 + k) / 30, (110 + 3 * k, 100)).tolist() for k in range(5)]
    assert a == b


# ---------------------------------------------------------------------------
# freezing the pointer while a press is made (FingerMouse)
# ---------------------------------------------------------------------------


def _minjerk(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u * u)


def press_rows(
    fps: int,
    hold: float,
    hand_speed: float = 100.0,
    t0: float = 0.5,
    ramp: float = 0.15,
    duration: float = 3.0,
    px_per_deg: float = 0.2,
) -> list[dict[str, Any]]:
    """A press (theta2 0 -> 45 deg). Like a real finger (and fingermouse.synth),
    bending moves the PIP joint: down by ``px_per_deg`` image px per degree
    of flexion (9 px at 45 deg); the hand also moves down at ``hand_speed``
    image px/s while the key is held."""
    rows = []
    hand = 0.0
    for k in range(int(duration * fps)):
        t = k / fps
        a = _minjerk((t - t0) / ramp) * (1 - _minjerk((t - t0 - ramp - hold) / ramp))
        if t0 + ramp < t <= t0 + ramp + hold:
            hand += hand_speed / fps
        theta2 = 45.0 * a
        rows.append(
            {
                "frame": k,
                "t": t,
                "pip": [320.0, 240.0 + hand + px_per_deg * theta2],
                "theta1_deg": 0.0,
                "theta2_deg": theta2,
                "confidence": 0.95,
            }
        )
    return rows


def _events(mouse: FingerMouse, rows: list[dict[str, Any]]) -> list[Event]:
    return [e for r in rows for e in mouse.update(r)]


@pytest.mark.parametrize("fps", [30, 60, 120])
@pytest.mark.parametrize("smoothing", ["one_euro", "none"])
def test_cursor_frozen_between_down_and_up(fps: int, smoothing: str) -> None:
    cursor = CursorMapper() if smoothing == "one_euro" else _mapper()
    mouse = FingerMouse(cursor=cursor)
    events = _events(mouse, press_rows(fps, hold=0.15))
    kinds = [e.kind for e in events if e.kind != "cursor"]
    assert kinds == ["down", "up", "click"]
    down, up, click = (e for e in events if e.kind != "cursor")
    assert (down.x, down.y) == (up.x, up.y) == (click.x, click.y)
    moving = [e for e in events if e.kind == "cursor" and down.t <= e.t <= up.t]
    assert moving == []
    # the pointer held where the bend began (within the first 8 degrees of it,
    # 1.6 image px, 3.6 screen px), not where the key went down (28 degrees)
    start = cursor.map_absolute((320.0, 240.0))
    assert math.hypot(down.x - start[0], down.y - start[1]) < 4.0


def test_rewind_holds_where_the_bend_began() -> None:
    """Without rewinding, the pointer holds where the key went down, after the
    PIP has already moved with the bend."""
    rows = press_rows(30, hold=0.15)
    with_rewind = FingerMouse(cursor=_mapper())
    without = FingerMouse(cursor=_mapper(), rewind_s=0.0)
    d1 = next(e for e in _events(with_rewind, rows) if e.kind == "down")
    d0 = next(e for e in _events(without, rows) if e.kind == "down")
    start = with_rewind.cursor.map_absolute((320.0, 240.0))
    print(
        f"\nclick position error from the bend: {d1.y - start[1]:.1f} screen px with "
        f"rewind, {d0.y - start[1]:.1f} without"
    )
    assert d1.y - start[1] < 4.0
    assert d0.y - start[1] > 6.0


def test_drag_moves_from_the_held_position_and_drops_where_unbend_began() -> None:
    fps = 30
    rows = press_rows(fps, hold=1.2, duration=4.0)
    mouse = FingerMouse(cursor=_mapper(), recognizer=GestureRecognizer(hold_s=0.75))
    events = _events(mouse, rows)
    b = [e for e in events if e.kind != "cursor"]
    assert [e.kind for e in b] == ["down", "drag_start", "up", "drag_end"]
    down, drag, up, _ = b
    assert (drag.x, drag.y) == (down.x, down.y)
    during = [e for e in events if e.kind == "cursor" and drag.t < e.t < up.t]
    assert len(during) > 10
    # no jump when the drag starts: one frame of motion (100 / 30 px x 2.25)
    assert during[0].y - drag.y < 10.0
    t_unbend = 0.5 + 0.15 + 1.2
    holding = [e for e in during if e.t <= t_unbend + 1e-9]
    assert all(b2.y >= a2.y for a2, b2 in zip(holding, holding[1:], strict=False))
    # the pointer follows the hand's motion from the frame after drag_start
    # (the motion while frozen before it is not replayed: no jump)
    moved = (holding[-1].t - drag.t - 1 / fps) * 100.0 * (1079 / 480)
    assert holding[-1].y - drag.y == pytest.approx(moved, abs=0.5)
    # unbending moves the PIP back up before the release is decided; the drop
    # point is where the finger began to unbend (the cos-product minimum)
    assert up.y == pytest.approx(holding[-1].y, abs=1.0)
    # no jump after the drop; then the pointer glides back onto the finger
    # (here by the 76 image px the hand moved while frozen before drag_start)
    after = [up] + [e for e in events if e.kind == "cursor" and e.t > up.t]
    steps = [abs(b2.y - a2.y) for a2, b2 in zip(after, after[1:], strict=False)]
    assert max(steps) < 0.15 * abs(after[-1].y - up.y)
    final = mouse.cursor.map_absolute(rows[-1]["pip"])
    assert after[-1].y == pytest.approx(final[1], abs=1.0)
    still = FingerMouse(
        cursor=_mapper(), recognizer=GestureRecognizer(hold_s=0.75), move_while_dragging=False
    )
    ev2 = _events(still, rows)
    d2, u2 = (next(e for e in ev2 if e.kind == k) for k in ("down", "up"))
    assert not [e for e in ev2 if e.kind == "cursor" and d2.t <= e.t <= u2.t]
    assert (u2.x, u2.y) == (d2.x, d2.y)


def test_dip_without_press_unfreezes() -> None:
    """A one-frame dip below the press level freezes the pointer for that
    frame only; the pointer then follows the finger again."""
    rows = []
    for k in range(40):
        t = k / 30
        rows.append(
            {
                "t": t,
                "pip": [100.0 + 4 * k, 240.0],
                "theta1_deg": 0.0,
                "theta2_deg": 35.0 if k == 20 else 3.0,
                "confidence": 0.9,
            }
        )
    mouse = FingerMouse(cursor=_mapper())
    events = _events(mouse, rows)
    assert all(e.kind == "cursor" for e in events)
    assert not mouse.frozen
    xs = [e.x for e in events]
    assert xs[-1] == pytest.approx(mouse.cursor.map_absolute((100.0 + 4 * 39, 240.0))[0])


def test_deadband_holds_small_motion_and_follows_large_motion():
    from fingermouse.cursor import DeadbandFilter, IdentityFilter

    f = DeadbandFilter(IdentityFilter(), radius=1.0)
    assert f.filter([10.0, 10.0], 0.0).tolist() == [10.0, 10.0]
    # jitter inside the dead zone does not move the output
    for t, dx in enumerate([0.5, -0.7, 0.3, 0.9], start=1):
        assert f.filter([10.0 + dx, 10.0], float(t)).tolist() == [10.0, 10.0]
    # beyond it the output follows, trailing by the radius, without a jump
    out = f.filter([14.0, 10.0], 5.0)
    assert np.allclose(out, [13.0, 10.0])
    out = f.filter([14.0, 14.0], 6.0)
    assert np.linalg.norm(out - [14.0, 14.0]) == pytest.approx(1.0)
    f.reset()
    assert f.filter([0.0, 0.0], 7.0).tolist() == [0.0, 0.0]
    with pytest.raises(ValueError):
        DeadbandFilter(radius=-1.0)


def test_deadband_fades_with_speed():
    from fingermouse.cursor import DeadbandFilter, IdentityFilter

    still = DeadbandFilter(IdentityFilter(), radius=2.0, fade_speed=10.0)
    fixed = DeadbandFilter(IdentityFilter(), radius=2.0)
    # a point moving at 100 px/s for a second: the fading zone lets the output
    # catch up (trailing ~2/101 px), the fixed one trails by its radius
    for k in range(31):
        t = k / 30.0
        a = still.filter([100.0 * t, 0.0], t)
        b = fixed.filter([100.0 * t, 0.0], t)
    assert 100.0 - a[0] < 0.1
    assert 100.0 - b[0] == pytest.approx(2.0)

    # once the point rests, a slow wander (0.8 px at 0.5 Hz: the kind the One
    # Euro filter lets through) stays inside the regrown zone
    def wander(k: int) -> list[float]:
        return [100.0 + 0.8 * math.sin(math.pi * k / 30.0), 0.0]

    for k in range(31, 90):
        a = still.filter(wander(k), k / 30.0)
    held = a.copy()
    for k in range(90, 150):
        assert np.allclose(still.filter(wander(k), k / 30.0), held)


# ---------------------------------------------------------------------------
# HoldFilter (the default point filter)
# ---------------------------------------------------------------------------

#: direction of the tracker's wander on a still finger (along the finger) in
#: the steadiness clips
_AXIS = np.array([0.97, -0.24])
_ACROSS = np.array([0.24, 0.97])


def _tracker_like_jitter(
    n: int, fps: float, seed: int, along: float = 1.5, tau: float = 0.3, white: float = 0.2
) -> np.ndarray:
    """Jitter like the tracker's on a still finger (fingermouse.steadiness):
    a slow wander along the finger (Ornstein-Uhlenbeck, std ``along`` px,
    correlation time ``tau`` s), a little white noise, and a 10 px glitch of
    0.1 s."""
    rng = np.random.default_rng(seed)
    a = math.exp(-1.0 / (fps * tau))
    w = np.zeros(n)
    w[0] = rng.normal(0.0, along)
    for i in range(1, n):
        w[i] = a * w[i - 1] + rng.normal(0.0, along * math.sqrt(1.0 - a * a))
    jit = w[:, None] * _AXIS + rng.normal(0.0, white, (n, 2))
    g = int(6.0 * fps)
    jit[g : g + max(1, int(0.1 * fps))] += 10.0 * _AXIS
    return jit


def _run(f: Any, points: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.array([f.filter(p, tk) for p, tk in zip(points, t, strict=True)])


def test_default_point_filter_is_a_hold_filter() -> None:
    from fingermouse.cursor import HoldFilter, default_point_filter

    f = default_point_filter()
    assert isinstance(f, HoldFilter)
    assert isinstance(CursorMapper().point_filter, HoldFilter)


@pytest.mark.parametrize("fps", [30.0, 60.0, 120.0])
def test_hold_filter_holds_a_still_finger(fps: float) -> None:
    """Tracker-like jitter (slow wander of 1.5 px std with a 10 px glitch) on
    a still finger: after 2 s the pointer does not move at all (the target is
    a 5x lower std); plain One Euro only halves the jitter."""
    from fingermouse.cursor import default_point_filter

    t = np.arange(int(10.0 * fps)) / fps
    p0 = np.array([320.0, 240.0])
    for seed in range(3):
        raw = p0 + _tracker_like_jitter(t.size, fps, seed)
        f = default_point_filter()
        out = _run(f, raw, t)
        w = t >= 2.0
        raw_std = float(np.linalg.norm(raw[w].std(axis=0)))
        out_std = float(np.linalg.norm(out[w].std(axis=0)))
        one_euro = _run(OneEuroFilter(), raw, t)
        oe_std = float(np.linalg.norm(one_euro[w].std(axis=0)))
        print(
            f"\n{fps:.0f} fps seed {seed}: raw {raw_std:.2f} px, One Euro {oe_std:.2f}, "
            f"hold {out_std:.3f}"
        )
        assert out_std <= raw_std / 5.0
        assert oe_std > raw_std / 5.0  # the case the hold is for
        assert f.holding  # type: ignore[attr-defined]
        # and it rests on the finger, not where it was at the start
        assert np.linalg.norm(out[-1] - p0) < 2.0


@pytest.mark.parametrize("fps", [30.0, 60.0, 120.0])
def test_hold_filter_measures_the_jitter_shape(fps: float) -> None:
    """The zone takes the jitter's size and shape: the measured std along the
    finger is that of the wander, across it the jitter is ~0 (the zone is then
    k * sigma_min = 1.65 px wide there)."""
    from fingermouse.cursor import HoldFilter, jitter_covariance

    t = np.arange(int(10.0 * fps)) / fps
    jit = _tracker_like_jitter(t.size, fps, 0, along=1.5, tau=0.1, white=0.0)
    cov = jitter_covariance(t, jit)
    assert float(np.sqrt(_AXIS @ cov @ _AXIS)) == pytest.approx(1.5, rel=0.3)
    assert float(np.sqrt(_ACROSS @ cov @ _ACROSS)) < 0.1
    # a steady drift is not jitter
    drift = jitter_covariance(t, jit + 5.0 * t[:, None] * _ACROSS)
    assert float(np.sqrt(max(_ACROSS @ drift @ _ACROSS, 0.0))) < 0.1
    f = HoldFilter()
    _run(f, 100.0 + jit, t)
    assert f.holding
    zone = f.zone_cov()
    along = f.k * float(np.sqrt(_AXIS @ zone @ _AXIS))
    across = f.k * float(np.sqrt(_ACROSS @ zone @ _ACROSS))
    print(f"\nzone half-widths at {fps:.0f} fps: {along:.1f} px along, {across:.1f} px across")
    assert along > 5.0 and across < 3.5


@pytest.mark.parametrize("fps", [30.0, 60.0, 120.0])
def test_hold_filter_small_move_across_the_jitter_is_followed(fps: float) -> None:
    """After 6 s of a still finger, a 3 px move across the finger (where the
    tracker hardly jitters) moves the pointer; the same move along the finger,
    inside the wander, does not."""
    from fingermouse.cursor import default_point_filter

    n = int(12.0 * fps)
    t = np.arange(n) / fps
    jit = _tracker_like_jitter(n, fps, 1, white=0.05)
    for direction, followed in ((_ACROSS, True), (_AXIS, False)):
        move = np.where(t >= 8.0, 3.0, 0.0)[:, None] * direction
        out = _run(default_point_filter(), 200.0 + jit + move, t)
        before = out[t < 8.0][-1]
        shift = float((out[-1] - before) @ direction)
        if followed:
            assert shift > 2.0
        else:
            assert shift < 1.0


@pytest.mark.parametrize("fps", [30.0, 60.0, 120.0])
def test_hold_filter_follows_a_moving_finger(fps: float) -> None:
    """From rest to 90 px/s (3 px per 30 fps frame) with tracker-like jitter:
    the pointer starts within 0.3 s, lags < 2 frames of 30 fps (67 ms) once
    moving, and never jumps (no single-frame step more than 4 px beyond the
    finger's own)."""
    from fingermouse.cursor import default_point_filter

    t = np.arange(int(8.0 * fps)) / fps
    speed = 90.0
    s = speed * np.clip(t - 3.0, 0.0, None)
    for seed in range(3):
        jit = _tracker_like_jitter(t.size, fps, seed)
        jit[int(6.0 * fps) :] = 0.2 * jit[int(6.0 * fps) :]  # no glitch in the lag window
        truth = 200.0 + s[:, None] * np.array([1.0, 0.0])
        out = _run(default_point_filter(), truth + jit, t)
        along = out[:, 0] - 200.0
        i0 = int(np.searchsorted(t, 3.0))
        start = t[i0 + int(np.argmax(along[i0:] > along[:i0].max() + 1.0))] - 3.0
        last = t >= t[-1] - 1.5
        lag_s = float(np.mean(s[last] - along[last])) / speed
        steps = np.linalg.norm(np.diff(out[i0 - 1 :], axis=0), axis=1)
        excess = float(np.max(steps - speed / fps))
        print(
            f"\n{fps:.0f} fps seed {seed}: starts after {start * 1000:.0f} ms, lag "
            f"{lag_s * 1000:.0f} ms, largest extra step {excess:.2f} px"
        )
        assert start < 0.3
        assert lag_s < 2.0 / 30.0
        assert excess < 4.0


@pytest.mark.parametrize("fps", [30.0, 60.0, 120.0])
def test_hold_filter_follows_slow_motion(fps: float) -> None:
    """A finger creeping at 9 px/s (0.3 px per 30 fps frame) after rest, along
    and across the finger: the pointer starts within 1.5 s and keeps up,
    within 10 px (about the zone along the finger) over the last 2 s; 3 px/s
    is followed too, in steps, within 10 px."""
    from fingermouse.cursor import default_point_filter

    t = np.arange(int(14.0 * fps)) / fps
    for speed, start_max, lag_max in ((9.0, 1.5, 10.0), (3.0, 4.0, 10.0)):
        for direction in (_AXIS, _ACROSS):
            s = speed * np.clip(t - 3.0, 0.0, None)
            jit = _tracker_like_jitter(t.size, fps, 2, white=0.1)
            out = _run(default_point_filter(), 200.0 + jit + s[:, None] * direction, t)
            along = (out - 200.0) @ direction
            i0 = int(np.searchsorted(t, 3.0))
            moved = np.nonzero(along[i0:] > along[:i0].max() + 1.0)[0]
            assert moved.size, f"not followed at {speed} px/s"
            start = t[i0 + moved[0]] - 3.0
            last = t >= t[-1] - 2.0
            lag = float(np.max(s[last] - along[last]))
            print(f"\n{fps:.0f} fps {speed} px/s: starts after {start:.2f} s, lags <= {lag:.1f} px")
            assert start < start_max
            assert lag < lag_max


@pytest.mark.parametrize("fps", [30.0, 60.0, 120.0])
def test_hold_filter_white_noise_of_any_size_is_held(fps: float) -> None:
    """The zone adapts to the jitter's amplitude: white noise of 0.3, 1 or
    3 px std per axis is held (at least 5x steadier) and measured (after 8 s
    the 1.5 px prior weighs little), and a 20 px step after rest is followed
    without overshoot, in a glide rather than a jump."""
    from fingermouse.cursor import HoldFilter, default_point_filter

    t = np.arange(int(8.0 * fps)) / fps
    rng = np.random.default_rng(5)
    for sigma in (0.3, 1.0, 3.0):
        raw = np.array([100.0, 100.0]) + rng.normal(0.0, sigma, (t.size, 2))
        f = default_point_filter()
        out = _run(f, raw, t)
        w = t >= 2.0
        ratio = np.linalg.norm(raw[w].std(axis=0)) / max(np.linalg.norm(out[w].std(axis=0)), 1e-9)
        assert ratio >= 5.0
        assert isinstance(f, HoldFilter)
        measured = math.sqrt(float(np.trace(f.jitter_cov)) / 2.0)
        assert measured == pytest.approx(sigma, rel=0.35, abs=0.15)
    # a clean 20 px step after rest
    x = np.tile([100.0, 100.0], (t.size, 1))
    x[t >= 3.0, 0] += 20.0
    out = _run(default_point_filter(), x, t)
    assert out[:, 0].max() <= 120.0 + 1e-9
    assert out[-1, 0] == pytest.approx(120.0, abs=0.2)
    # 90% within 0.7 s: the glitch guard (median of 0.24 s) waits 0.12 s, then
    # the pointer glides (release_tau 0.2 s) rather than jumps
    reached = t[int(np.argmax(out[:, 0] >= 118.0))] - 3.0
    assert 0.1 < reached < 0.7
    assert np.max(np.abs(np.diff(out[:, 0]))) < 0.5 * 20.0


def test_hold_filter_checks_reset_and_copies() -> None:
    import copy

    from fingermouse.cursor import HoldFilter

    for bad in (
        {"k": 0.0},
        {"enter_k": 6.0},
        {"hold_after": 0.0},
        {"sigma_min": -1.0},
        {"max_radius": 0.0},
    ):
        with pytest.raises(ValueError):
            HoldFilter(**bad)  # type: ignore[arg-type]
    f = HoldFilter()
    with pytest.raises(ValueError, match="points"):
        f.filter(1.0, 0.0)
    assert f.filter([5.0, 6.0], 0.0).tolist() == [5.0, 6.0]  # the first sample passes
    with pytest.raises(ValueError, match="increase"):
        f.filter([5.0, 6.0], 0.0)
    rng = np.random.default_rng(1)
    for k in range(1, 90):
        f.filter([5.0, 6.0] + rng.normal(0, 1, 2), k / 30)
    assert f.holding
    g = copy.deepcopy(f)
    a = [f.filter([5.0 + k, 6.0], 3 + k / 30).tolist() for k in range(30)]
    b = [g.filter([5.0 + k, 6.0], 3 + k / 30).tolist() for k in range(30)]
    assert a == b
    f.reset()
    assert not f.holding
    assert f.filter([50.0, 60.0], 10.0).tolist() == [50.0, 60.0]

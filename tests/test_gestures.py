"""Tests of fingermouse.gestures: key filters, gestures, loss handling, FingerMouse.

The synthetic sequences are cos-products over time (s) sampled at 30, 60 and
120 fps: minimum-jerk presses between rest (0.99) and a firm press (0.75),
plus small Gaussian noise (sigma 0.003, about 0.3 degree), chatter windows and
confidence drops. Every gesture must give the same event kinds at every
frame rate, with times within one 30 fps frame.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from fingermouse import synth
from fingermouse.cursor import DEFAULT_HOLD_MOVING_BETA, CursorMapper, HoldFilter, IdentityFilter
from fingermouse.events import ButtonEvent, CursorEvent, Event, TrackingEvent
from fingermouse.gestures import (
    DEFAULT_MIN_DWELL_S,
    ConfidenceGate,
    FingerMouse,
    GestureRecognizer,
    HmmKeyFilter,
    HysteresisKeyFilter,
    cos_product,
    events_from_track,
    make_finger_mouse,
)
from fingermouse.tracker import FingerState

FPS = (30, 60, 120)
FILTERS = ("hysteresis", "hmm")
REST, DEEP = 0.99, 0.75
NOISE = 0.003
FRAME_30 = 1.0 / 30.0


# ---------------------------------------------------------------------------
# synthetic sequences
# ---------------------------------------------------------------------------


def _minjerk(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u * u)


@dataclass(frozen=True)
class Press:
    """A key press: ramp down over ``rise`` s, hold, ramp up over ``fall`` s."""

    t0: float
    rise: float
    hold: float
    fall: float
    depth: float = DEEP

    def activation(self, t: np.ndarray) -> np.ndarray:
        down = _minjerk((t - self.t0) / self.rise)
        up = _minjerk((t - self.t0 - self.rise - self.hold) / self.fall)
        return down * (1.0 - up)


@dataclass(frozen=True)
class Scenario:
    presses: tuple[Press, ...]
    expected: tuple[str, ...]
    duration: float = 3.0
    #: (t0, t1, centre, half-width, "uniform" | "gauss"): cos-product replaced by noise
    chatter: tuple[tuple[float, float, float, float, str], ...] = ()
    #: (t0, t1, confidence) windows; garbage angles and points inside when < 0.3
    confidence: tuple[tuple[float, float, float], ...] = ()
    #: (t0, t1) windows where the cos-product jumps to 0.8 (tracker glitch)
    glitches: tuple[tuple[float, float], ...] = ()
    #: image-pixel velocity of the PIP point (x, y) during presses
    pip_motion: tuple[float, float] = (0.0, 0.0)
    extra: dict[str, Any] = field(default_factory=dict)


def cos_signal(t: np.ndarray, presses: Sequence[Press]) -> np.ndarray:
    """Noise-free cos-product at times ``t``."""
    c = np.full_like(t, REST)
    for p in presses:
        c = np.minimum(c, REST - (REST - p.depth) * p.activation(t))
    return c


def make_rows(sc: Scenario, fps: int, seed: int = 0) -> list[dict[str, Any]]:
    """TRACK.jsonl-like rows for a scenario (theta1 = 0, theta2 = acos(c))."""
    rng = np.random.default_rng([seed, fps])
    t = np.arange(int(round(sc.duration * fps))) / fps
    c = cos_signal(t, sc.presses) + rng.normal(0.0, NOISE, t.size)
    for t0, t1, centre, half, kind in sc.chatter:
        m = (t >= t0) & (t < t1)
        noise = (
            rng.uniform(-half, half, m.sum())
            if kind == "uniform"
            else rng.normal(0.0, half, m.sum())
        )
        c[m] = centre + noise
    for t0, t1 in sc.glitches:
        c[(t >= t0) & (t < t1 - 1e-9)] = 0.8
    conf = np.full_like(t, 0.9)
    for t0, t1, value in sc.confidence:
        conf[(t >= t0) & (t < t1)] = value
    pressing = np.zeros_like(t)
    for p in sc.presses:
        pressing += p.activation(t) > 0
    pip = np.array([320.0, 240.0]) + np.cumsum(
        pressing[:, None] * np.asarray(sc.pip_motion) / fps, axis=0
    )
    rows = []
    for k in range(t.size):
        ck = float(np.clip(c[k], -1.0, 1.0))
        row = {
            "frame": k,
            "t": float(t[k]),
            "pip": pip[k].tolist(),
            "theta1_deg": 0.0,
            "theta2_deg": math.degrees(math.acos(ck)),
            "confidence": float(conf[k]),
        }
        if conf[k] < 0.3:  # the tracker lost the finger: garbage angles and points
            row["theta2_deg"] = float(rng.uniform(0.0, 70.0))
            row["pip"] = rng.uniform(0.0, 640.0, 2).tolist()
        rows.append(row)
    return rows


SINGLE = Press(0.5, 0.15, 0.10, 0.15)
DOUBLE_1 = Press(0.5, 0.12, 0.08, 0.12)
SCENARIOS: dict[str, Scenario] = {
    "single": Scenario((SINGLE,), ("down", "up", "click")),
    "double": Scenario(
        (DOUBLE_1, Press(0.5 + 0.32 + 0.08, 0.12, 0.08, 0.12)),
        ("down", "up", "click", "down", "up", "click", "double_click"),
    ),
    "slow_double": Scenario(
        (DOUBLE_1, Press(0.5 + 0.32 + 0.6, 0.12, 0.08, 0.12)),
        ("down", "up", "click", "down", "up", "click"),
    ),
    "long_hold": Scenario((Press(0.5, 0.2, 1.2, 0.2),), ("down", "drag_start", "up", "drag_end")),
    "lost_mid_press": Scenario(
        (Press(0.5, 0.15, 0.6, 0.15), Press(2.3, 0.15, 0.10, 0.15)),
        ("down", "up", "lost", "found", "down", "up", "click"),
        confidence=((0.8, 1.6, 0.05),),
    ),
    "lost_mid_drag": Scenario(
        (Press(0.5, 0.2, 1.5, 0.2),),
        ("down", "drag_start", "up", "drag_end", "lost", "found"),
        duration=3.5,
        confidence=((1.7, 2.5, 0.05),),
    ),
}


def run(
    rows: Sequence[dict[str, Any]], key_filter: str = "hysteresis", **options: Any
) -> list[Event]:
    """Run a default FingerMouse (with the named key filter) over rows."""
    mouse = make_finger_mouse(key_filter=key_filter, **options)
    return [e for row in rows for e in mouse.update(row)]


def buttons(events: Sequence[Event]) -> list[Event]:
    return [e for e in events if e.kind != "cursor"]


def kinds(events: Sequence[Event]) -> list[str]:
    return [e.kind for e in buttons(events)]


def crossing(presses: Sequence[Press], level: float, downward: bool, index: int = 0) -> float:
    """Time of the ``index``-th crossing of ``level`` by the noise-free signal."""
    t = np.linspace(0.0, 4.0, 400_001)
    c = cos_signal(t, presses)
    below = c <= level if downward else c >= level
    starts = np.flatnonzero(below[1:] & ~below[:-1]) + 1
    return float(t[starts[index]])


# ---------------------------------------------------------------------------
# gestures at every frame rate
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("fps", FPS)
@pytest.mark.parametrize("key_filter", FILTERS)
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_gesture_events(name: str, key_filter: str, fps: int) -> None:
    sc = SCENARIOS[name]
    events = run(make_rows(sc, fps), key_filter)
    assert kinds(events) == list(sc.expected)


@pytest.mark.parametrize("key_filter", FILTERS)
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_same_events_at_every_frame_rate(name: str, key_filter: str) -> None:
    sc = SCENARIOS[name]
    ref = buttons(run(make_rows(sc, 120), key_filter))
    for fps in (30, 60):
        got = buttons(run(make_rows(sc, fps), key_filter))
        assert [e.kind for e in got] == [e.kind for e in ref]
        dt = np.array([e.t for e in got]) - np.array([e.t for e in ref])
        assert np.all(np.abs(dt) < FRAME_30 + 1e-9), (fps, dt)


@pytest.mark.parametrize("fps", FPS)
def test_hysteresis_event_times(fps: int) -> None:
    """down = first frame at least min_dwell_s after the 0.88 crossing; up likewise
    after the 0.92 crossing; click duration = the time between the crossings."""
    sc = SCENARIOS["single"]
    down, up, click = buttons(run(make_rows(sc, fps)))
    t_press = crossing(sc.presses, 0.88, True)
    t_release = crossing(sc.presses, 0.92, False)
    tol = 1.0 / fps + 0.005  # one frame, plus the noise's shift of the crossing
    assert 0.0 - 0.005 <= down.t - (t_press + DEFAULT_MIN_DWELL_S) <= tol
    assert 0.0 - 0.005 <= up.t - (t_release + DEFAULT_MIN_DWELL_S) <= tol
    assert isinstance(click, ButtonEvent) and click.duration_s is not None
    assert click.duration_s == pytest.approx(t_release - t_press, abs=0.005)


@pytest.mark.parametrize("fps", FPS)
def test_long_hold_drag_start_time(fps: int) -> None:
    sc = SCENARIOS["long_hold"]
    mouse = make_finger_mouse()
    events = buttons([e for row in make_rows(sc, fps) for e in mouse.update(row)])
    drag = next(e for e in events if e.kind == "drag_start")
    t_press = crossing(sc.presses, 0.88, True)
    assert 0.0 <= drag.t - (t_press + mouse.recognizer.hold_s) <= 1.0 / fps + 0.005
    assert "click" not in [e.kind for e in events]


@pytest.mark.parametrize("key_filter", FILTERS)
def test_double_click_fields(key_filter: str) -> None:
    events = buttons(run(make_rows(SCENARIOS["double"], 60), key_filter))
    first_click, second_click, double = events[2], events[5], events[6]
    assert double.kind == "double_click"
    assert isinstance(double, ButtonEvent) and double.interval_s is not None
    assert 0.1 < double.interval_s <= 0.4
    assert (double.x, double.y) == (second_click.x, second_click.y)
    assert double.t == second_click.t
    assert math.hypot(first_click.x - second_click.x, first_click.y - second_click.y) <= 12.0


def test_double_click_needs_the_clicks_close_together() -> None:
    """The same timing as a double click, but the hand moved 40 px in between."""
    rows = make_rows(SCENARIOS["double"], 60)
    for row in rows:
        if row["t"] > 0.85:
            row["pip"] = [row["pip"][0] + 40.0, row["pip"][1]]
    # identity smoothing: the 40 image px jump maps to 120 screen px at once
    mouse = FingerMouse(cursor=CursorMapper(point_filter=IdentityFilter()))
    got = [e.kind for row in rows for e in mouse.update(row) if e.kind != "cursor"]
    assert got == ["down", "up", "click", "down", "up", "click"]


def test_triple_click_is_double_then_click() -> None:
    p = [Press(0.5 + 0.42 * i, 0.12, 0.08, 0.12) for i in range(3)]
    sc = Scenario(tuple(p), ())
    assert kinds(run(make_rows(sc, 60))) == [
        "down",
        "up",
        "click",
        "down",
        "up",
        "click",
        "double_click",
        "down",
        "up",
        "click",
    ]


# ---------------------------------------------------------------------------
# chatter and glitches
# ---------------------------------------------------------------------------


def _hover(kind: str) -> Scenario:
    """Rest, 0.5 s with the finger hovering at the threshold, rest."""
    return Scenario((), (), chatter=((1.0, 1.5, 0.9, 0.02, kind),))


def _click_then_hover() -> Scenario:
    """A firm click whose release stops at the threshold (0.9 +- 0.02) for 0.3 s."""
    press = Press(0.5, 0.12, 0.12, 0.10, depth=DEEP)
    t0 = 0.5 + 0.12 + 0.12 + 0.07
    return Scenario((press,), (), chatter=((t0, t0 + 0.3, 0.9, 0.02, "uniform"),))


def raw_transitions(rows: Sequence[dict[str, Any]]) -> int:
    raw = [cos_product(r["theta1_deg"], r["theta2_deg"]) <= 0.9 for r in rows]
    return int(np.sum(np.diff(np.array(raw, dtype=int)) != 0))


@pytest.mark.parametrize("fps", FPS)
@pytest.mark.parametrize("key_filter", FILTERS)
@pytest.mark.parametrize("noise", ["uniform", "gauss"])
def test_chatter_near_threshold_gives_no_extra_clicks(
    noise: str, key_filter: str, fps: int
) -> None:
    """0.9 +- 0.02 for 0.5 s: the raw key rule toggles many times; the filtered
    key gives at most one press (the finger is at the threshold, so one is
    fair), never a double click. Uniform noise stays inside the hysteresis
    band, so the hysteresis filter gives no press at all."""
    for seed in range(5):
        rows = make_rows(_hover(noise), fps, seed)
        assert raw_transitions(rows) >= 6
        got = kinds(run(rows, key_filter))
        assert got.count("down") <= 1 and got.count("click") <= 1, got
        assert "double_click" not in got
        if key_filter == "hysteresis" and noise == "uniform":
            assert got == []


@pytest.mark.parametrize("fps", FPS)
@pytest.mark.parametrize("key_filter", FILTERS)
def test_chatter_at_release_is_one_click(key_filter: str, fps: int) -> None:
    for seed in range(5):
        rows = make_rows(_click_then_hover(), fps, seed)
        assert raw_transitions(rows) >= 4
        assert kinds(run(rows, key_filter)) == ["down", "up", "click"]


@pytest.mark.parametrize("fps", FPS)
@pytest.mark.parametrize("key_filter", FILTERS)
def test_short_glitch_is_not_a_click(key_filter: str, fps: int) -> None:
    """A tracker glitch (cos-product 0.8) lasting one 30 fps frame (1, 2 or 4
    frames at 30, 60, 120 fps) never presses the key."""
    for t0 in (1.0, 1.01, 1.02):
        sc = Scenario((), (), glitches=((t0, t0 + FRAME_30),))
        assert kinds(run(make_rows(sc, fps), key_filter)) == []


def _dwell_table(dwells: tuple[float, ...]) -> dict[float, tuple[int, int, float]]:
    """Per min_dwell_s: one-frame glitch downs, extra downs while hovering near
    the threshold, and the mean press latency from the 0.9 crossing (s)."""
    table = {}
    for dwell in dwells:
        glitch_clicks = extra_downs = 0
        latency = []
        for fps in FPS:
            for seed in range(3):
                opts = {"min_dwell_s": dwell}
                sc = Scenario((), (), glitches=((1.0, 1.0 + FRAME_30),))
                glitch_clicks += kinds(run(make_rows(sc, fps, seed), **opts)).count("down")
                got = kinds(run(make_rows(_hover("gauss"), fps, seed), **opts))
                extra_downs += max(0, got.count("down") - 1)
                down = buttons(run(make_rows(SCENARIOS["single"], fps, seed), **opts))[0]
                latency.append(down.t - crossing(SCENARIOS["single"].presses, 0.9, True))
        table[dwell] = (glitch_clicks, extra_downs, float(np.mean(latency)))
    return table


def test_min_dwell_default_against_none() -> None:
    """The claim behind DEFAULT_MIN_DWELL_S (docs/gestures.md): without dwell a
    one-frame glitch clicks and hovering chatters; with the default neither
    happens and the press latency stays below 0.1 s."""
    by_dwell = _dwell_table((0.0, DEFAULT_MIN_DWELL_S))
    assert by_dwell[0.0][0] > 0 and by_dwell[0.0][1] > 0
    g, x, lat = by_dwell[DEFAULT_MIN_DWELL_S]
    assert g == 0 and x == 0 and lat < 0.1


@pytest.mark.slow
def test_min_dwell_measurement() -> None:
    """The whole table behind DEFAULT_MIN_DWELL_S (docs/gestures.md), printed."""
    table = _dwell_table((0.0, 1 / 60, 1 / 30, DEFAULT_MIN_DWELL_S, 0.1))
    print("\nmin_dwell_s  glitch_downs  extra_chatter_downs  latency_from_0.9_ms")
    for dwell, (g, x, lat) in table.items():
        print(f"{dwell:11.3f}  {g:12d}  {x:19d}  {lat * 1000:19.1f}")
    g, x, lat = table[DEFAULT_MIN_DWELL_S]
    assert g == 0 and x == 0 and lat < 0.1


# ---------------------------------------------------------------------------
# tracking loss
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("fps", FPS)
@pytest.mark.parametrize("key_filter", FILTERS)
def test_lost_mid_press_releases_without_click(key_filter: str, fps: int) -> None:
    events = run(make_rows(SCENARIOS["lost_mid_press"], fps), key_filter)
    b = buttons(events)
    up, lost, found = b[1], b[2], b[3]
    assert isinstance(up, ButtonEvent) and up.reason == "lost"
    assert (up.t, up.frame) == (lost.t, lost.frame)
    assert isinstance(lost, TrackingEvent) and isinstance(found, TrackingEvent)
    # the loss is declared lost_dwell_s after confidence fell (t = 0.8)
    assert 0.8 + 0.1 - 1e-9 <= lost.t <= 0.8 + 0.1 + 1.0 / fps + 1e-9
    # found found_dwell_s after it came back (t = 1.6)
    assert 1.6 + 0.2 - 1e-9 <= found.t <= 1.6 + 0.2 + 1.0 / fps + 1e-9
    # nothing at all while lost, nor while the confidence was low before the loss
    assert not [e for e in events if 0.8 <= e.t < found.t and e not in (up, lost)]
    # the click after the loss is a plain click, not a double click with anything
    assert [e.kind for e in b[4:]] == ["down", "up", "click"]


def test_lost_mid_drag_ends_the_drag() -> None:
    b = buttons(run(make_rows(SCENARIOS["lost_mid_drag"], 30)))
    up, drag_end = b[2], b[3]
    assert isinstance(up, ButtonEvent) and isinstance(drag_end, ButtonEvent)
    assert up.reason == drag_end.reason == "lost"


def test_finger_found_bent_does_not_click() -> None:
    """Lost during a press; the finger comes back still bent and is then
    released: no down/up/click from that, only from the next real press."""
    sc = Scenario(
        (Press(0.5, 0.15, 1.6, 0.15), Press(2.9, 0.15, 0.1, 0.15)),
        ("down", "up", "lost", "found", "down", "up", "click"),
        duration=3.6,
        confidence=((0.8, 1.4, 0.05),),
    )
    for key_filter in FILTERS:
        events = run(make_rows(sc, 60), key_filter)
        b = buttons(events)
        assert [e.kind for e in b] == list(sc.expected)
        assert b[3].t < 2.3 and b[4].t > 2.9  # found while bent; next down is the new press


def test_short_confidence_dip_is_ignored() -> None:
    """A dip shorter than lost_dwell_s neither loses the finger nor ends a drag."""
    sc = Scenario(
        (Press(0.5, 0.2, 1.2, 0.2),),
        ("down", "drag_start", "up", "drag_end"),
        confidence=((1.5, 1.55, 0.1),),
    )
    for fps in FPS:
        events = run(make_rows(sc, fps))
        assert kinds(events) == list(sc.expected)
        assert not [e for e in events if 1.5 <= e.t < 1.55]


def test_confidence_gate() -> None:
    gate = ConfidenceGate(
        lost_confidence=0.3, found_confidence=0.5, lost_dwell_s=0.1, found_dwell_s=0.2
    )
    seq = [
        (0.0, 0.9),
        (0.1, 0.2),
        (0.15, 0.2),
        (0.25, 0.2),
        (0.3, 0.4),
        (0.4, 0.6),
        (0.5, 0.6),
        (0.65, 0.6),
    ]
    got = [gate.update(t, c) for t, c in seq]
    # 0.1 s dwell from the interpolated crossing of 0.3 (t = 0.0857)
    assert got == ["tracked", "suspect", "suspect", "lost_now", "lost", "lost", "lost", "found_now"]
    assert gate.update(0.7, float("nan")) == "suspect"
    with pytest.raises(ValueError):
        ConfidenceGate(lost_confidence=0.6, found_confidence=0.5)


# ---------------------------------------------------------------------------
# key filters and recognizer on their own
# ---------------------------------------------------------------------------


def test_hysteresis_filter_levels_and_dwell() -> None:
    f = HysteresisKeyFilter(press_level=0.88, release_level=0.92, min_dwell_s=0.0)
    seq = [0.99, 0.89, 0.88, 0.91, 0.919, 0.92, 0.89]
    assert [f.update(k * 0.01, c) for k, c in enumerate(seq)] == [
        False,
        False,
        True,
        True,
        True,
        False,
        False,
    ]
    f = HysteresisKeyFilter(min_dwell_s=0.1)
    assert f.update(0.0, 0.99) is False
    assert f.update(0.1, 0.80) is False  # crossing of 0.88 at t = 0.0579
    assert f.pending
    assert f.update(0.15, 0.80) is False
    assert f.update(0.16, 0.80) is True
    assert f.onset_t == pytest.approx(0.1 * 0.11 / 0.19)
    f.reset()
    assert f.update(1.0, 0.8) is True  # the first frame sets the state directly
    with pytest.raises(ValueError):
        HysteresisKeyFilter(press_level=0.92, release_level=0.9)


def test_hmm_filter_probability_and_frame_rate_independence() -> None:
    """P(down) rises with evidence; the same signal at 30 and 120 fps gives
    the same decision time (the evidence per second is tempered by dt)."""
    times = {}
    for fps in (30, 120):
        f = HmmKeyFilter()
        t = np.arange(int(2 * fps)) / fps
        c = np.where((t >= 0.5) & (t < 1.2), 0.8, 0.99)
        pressed = np.array([f.update(tk, ck) for tk, ck in zip(t, c, strict=True)])
        on = t[np.argmax(pressed)]
        off = t[np.flatnonzero(pressed)[-1] + 1]
        times[fps] = (on, off)
        assert 0.5 < on < 0.65 and 1.2 < off < 1.35
    assert abs(times[30][0] - times[120][0]) < FRAME_30
    assert abs(times[30][1] - times[120][1]) < FRAME_30
    f = HmmKeyFilter()
    f.update(0.0, 0.99)
    assert f.probability_down < 0.2
    assert f.log_likelihood_ratio(0.0) == f.max_llr
    assert f.log_likelihood_ratio(float("nan")) == 0.0


def test_hmm_confidence_weighting() -> None:
    weighted = HmmKeyFilter(confidence_weighting=True)
    plain = HmmKeyFilter()
    for k in range(5):
        weighted.update(k / 30, 0.85, confidence=0.0)
        plain.update(k / 30, 0.85, confidence=0.0)
    assert weighted.probability_down == pytest.approx(0.5, abs=1e-9)
    assert plain.probability_down > 0.9


def test_recognizer_click_hold_and_cancel() -> None:
    g = GestureRecognizer(hold_s=0.5, double_click_s=0.4, double_click_px=12)
    assert [e.kind for e in g.update(0.0, 0, True, 1.0, 2.0)] == ["down"]
    assert g.update(0.49, 1, True, 1.0, 2.0) == []
    (drag,) = g.update(0.5, 2, True, 1.0, 2.0)
    assert drag.kind == "drag_start" and drag.duration_s == pytest.approx(0.5)
    up, end = g.update(0.8, 3, False, 9.0, 9.0, onset_t=0.75)
    assert (up.kind, end.kind) == ("up", "drag_end")
    assert up.duration_s == pytest.approx(0.75) and up.reason == "release"
    # a click then a press that is lost: up(lost), no click, and no double click later
    g.update(1.0, 4, True, 1.0, 1.0)
    g.update(1.1, 5, False, 1.0, 1.0)
    g.update(1.2, 6, True, 1.0, 1.0)
    (lost_up,) = g.cancel(1.3, 7, 1.0, 1.0)
    assert lost_up.kind == "up" and lost_up.reason == "lost"
    g.update(1.4, 8, True, 1.0, 1.0)
    assert [e.kind for e in g.update(1.5, 9, False, 1.0, 1.0)] == ["up", "click"]
    assert g.cancel(1.6, 10, 0.0, 0.0) == []


def test_recognizer_double_click_window_is_release_to_press() -> None:
    for gap, expect_double in ((0.4, True), (0.41, False)):
        g = GestureRecognizer()
        g.update(0.0, 0, True, 0.0, 0.0)
        g.update(0.2, 1, False, 0.0, 0.0)
        g.update(0.2 + gap, 2, True, 3.0, 4.0)
        got = [e.kind for e in g.update(0.5 + gap, 3, False, 3.0, 4.0)]
        assert ("double_click" in got) == expect_double
    g = GestureRecognizer(double_click_px=4.9)
    g.update(0.0, 0, True, 0.0, 0.0)
    g.update(0.2, 1, False, 0.0, 0.0)
    g.update(0.3, 2, True, 3.0, 4.0)  # 5 px away
    assert "double_click" not in [e.kind for e in g.update(0.4, 3, False, 3.0, 4.0)]


# ---------------------------------------------------------------------------
# FingerMouse inputs and outputs
# ---------------------------------------------------------------------------


def test_accepts_finger_state_dicts_and_points() -> None:
    rows = make_rows(SCENARIOS["single"], 30)
    ref = [e.to_json() for e in run(rows)]
    pts = np.array([[250.0, 250.0], [320.0, 240.0], [370.0, 235.0], [400.0, 233.0]])
    states, cursor_rows = [], []
    for r in rows:
        p = pts.copy()
        p[1] = r["pip"]
        states.append(
            FingerState(
                frame=r["frame"],
                t=r["t"],
                points=p,
                theta1_deg=r["theta1_deg"],
                theta2_deg=r["theta2_deg"],
                key="up",
                confidence=r["confidence"],
            )
        )
        cursor_rows.append({k: v for k, v in r.items() if k != "pip"} | {"cursor": r["pip"]})
    for variant in (states, cursor_rows):
        mouse = FingerMouse()
        assert [e.to_json() for s in variant for e in mouse.update(s)] == ref


def test_events_from_track_rows_are_flat_json() -> None:
    rows = make_rows(SCENARIOS["double"], 30)
    out = events_from_track(rows)
    assert json.loads(json.dumps(out)) == out
    for ev in out:
        assert {"kind", "t", "frame", "x", "y"} <= set(ev)
        assert all(not isinstance(v, (dict, list)) for v in ev.values())
    assert [e["kind"] for e in out if e["kind"] != "cursor"] == list(SCENARIOS["double"].expected)
    assert all("button" in e for e in out if e["kind"] not in ("cursor", "lost", "found"))
    hmm = events_from_track(rows, key_filter="hmm", cursor_events=False)
    assert [e["kind"] for e in hmm] == list(SCENARIOS["double"].expected)


def test_cursor_events_per_frame_while_tracked() -> None:
    rows = make_rows(Scenario((), (), duration=1.0), 30)
    for k, r in enumerate(rows):
        r["pip"] = [100.0 + 3.0 * k, 200.0]  # 90 image px/s
    mouse = FingerMouse(cursor=CursorMapper(point_filter=IdentityFilter()))
    events = [e for r in rows for e in mouse.update(r)]
    assert all(isinstance(e, CursorEvent) for e in events)
    assert [e.frame for e in events] == list(range(len(rows)))
    # a still finger: one event (the first), then nothing below the epsilon
    still = make_rows(Scenario((), (), duration=1.0), 30)
    mouse = FingerMouse(cursor=CursorMapper(point_filter=IdentityFilter()), cursor_epsilon_px=0.5)
    assert len([e for r in still for e in mouse.update(r)]) == 1


def test_bad_input() -> None:
    mouse = FingerMouse()
    with pytest.raises(ValueError, match="lacks"):
        mouse.update({"t": 0.0, "pip": [0, 0]})
    with pytest.raises(ValueError, match="pip"):
        mouse.update({"t": 0.0, "theta1_deg": 0, "theta2_deg": 0, "confidence": 1})
    mouse.update({"t": 1.0, "pip": [0, 0], "theta1_deg": 0, "theta2_deg": 0, "confidence": 1})
    with pytest.raises(ValueError, match="increase"):
        mouse.update({"t": 1.0, "pip": [0, 0], "theta1_deg": 0, "theta2_deg": 0, "confidence": 1})
    # non-finite angles count as confidence 0: dropped, then lost
    nan_row = {"pip": [0, 0], "theta1_deg": float("nan"), "theta2_deg": 0, "confidence": 1}
    assert mouse.update({"t": 1.05, **nan_row}) == []
    assert [e.kind for e in mouse.update({"t": 1.2, **nan_row})] == ["lost"]
    assert mouse.lost


def test_make_finger_mouse_routes_options() -> None:
    m = make_finger_mouse(
        key_filter="hmm",
        scale=0.05,
        hold_s=0.6,
        mode="relative",
        gain=2.0,
        beta=0.02,
        lost_confidence=0.2,
        rewind_s=0.0,
    )
    assert isinstance(m.key_filter, HmmKeyFilter) and m.key_filter.scale == 0.05
    assert m.recognizer.hold_s == 0.6
    assert m.cursor.mode == "relative" and m.cursor.gain == 2.0
    # One Euro options tune the default hold filter's One Euro filters; the
    # hold stays (a plain One Euro filter is point_filter=OneEuroFilter(...))
    hold = m.cursor.point_filter
    assert isinstance(hold, HoldFilter)
    assert hold.inner.beta == 0.02 and hold.moving.beta == 0.02  # type: ignore[attr-defined]
    slow = make_finger_mouse(min_cutoff=0.3).cursor.point_filter
    assert isinstance(slow, HoldFilter) and slow.inner.min_cutoff == 0.3  # type: ignore[attr-defined]
    assert slow.moving.min_cutoff == 0.3  # type: ignore[union-attr]
    assert slow.moving.beta == DEFAULT_HOLD_MOVING_BETA  # type: ignore[union-attr]
    assert m.gate.lost_confidence == 0.2 and m.rewind_s == 0.0
    with pytest.raises(TypeError, match="unknown option"):
        make_finger_mouse(bogus=1)
    with pytest.raises(TypeError, match="unknown option"):
        make_finger_mouse(min_dwell_s=0.1, key_filter="hmm")
    with pytest.raises(ValueError):
        make_finger_mouse(key_filter="kalman")
    custom = HysteresisKeyFilter(min_dwell_s=0.0)
    assert make_finger_mouse(key_filter=custom).key_filter is custom


def test_event_classes() -> None:
    e = ButtonEvent(kind="up", t=1.0, frame=3, x=1.5, y=2.5, reason="lost", duration_s=0.25)
    assert e.to_json() == {
        "kind": "up",
        "t": 1.0,
        "frame": 3,
        "x": 1.5,
        "y": 2.5,
        "button": "left",
        "reason": "lost",
        "duration_s": 0.25,
    }
    assert CursorEvent(t=0.0, frame=0, x=1.0, y=2.0).to_json() == {
        "kind": "cursor",
        "t": 0.0,
        "frame": 0,
        "x": 1.0,
        "y": 2.0,
    }
    assert (
        TrackingEvent(kind="found", t=0.0, frame=0, x=0, y=0, confidence=0.7).to_json()[
            "confidence"
        ]
        == 0.7
    )
    with pytest.raises(ValueError):
        ButtonEvent(kind="cursor", t=0, frame=0, x=0, y=0)
    with pytest.raises(ValueError):
        ButtonEvent(kind="up", t=0, frame=0, x=0, y=0, reason="because")
    with pytest.raises(ValueError):
        TrackingEvent(kind="down", t=0, frame=0, x=0, y=0)
    with pytest.raises(ValueError):
        Event(kind="scroll", t=0, frame=0, x=0, y=0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        e.t = 2.0  # type: ignore[misc]


# ---------------------------------------------------------------------------
# the synthetic footage's ground truth (fingermouse.synth)
# ---------------------------------------------------------------------------


def _expected_from_script(presses: Sequence[dict[str, Any]]) -> list[str]:
    out: list[str] = []
    i = 0
    while i < len(presses):
        p = presses[i]
        if p["kind"] == "long":
            out += ["down", "drag_start", "up", "drag_end"]
            i += 1
        elif (
            p["kind"] == "double" and i + 1 < len(presses) and presses[i + 1]["group"] == p["group"]
        ):
            out += ["down", "up", "click", "down", "up", "click", "double_click"]
            i += 2
        else:
            out += ["down", "up", "click"]
            i += 1
    return out


_SYNTH_CASES = [(name, fps) for name in synth.STANDARD_SCENES for fps in (30, 60)]


@pytest.mark.parametrize(("name", "fps"), _SYNTH_CASES)
def test_synth_scenes_give_their_scripted_gestures(name: str, fps: int) -> None:
    """Each standard scene's truth (single, double and long presses, the
    hand moving between them) gives exactly the scripted gestures with the
    default settings and both filters; the two clicks of a double are within
    double_click_px because the pointer holds where the bend began."""
    spec = synth.STANDARD_SCENES[name]
    spec = dataclasses.replace(spec, fps=fps, n_frames=int(round(spec.duration * fps)))
    truth = synth.generate_truth(spec)
    expected = _expected_from_script(synth.scene_info(spec, truth)["scripted_presses"])
    for key_filter in FILTERS:
        events = events_from_track(truth, key_filter=key_filter, cursor_events=False)
        assert [e["kind"] for e in events] == expected, key_filter

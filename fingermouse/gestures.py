"""From per-frame finger states to mouse events a person can rely on.

The paper stops at the key state (down when ``cos θ1 · cos θ2 <= 0.9``).
This module adds the layer between that raw key and a pointer:

* **Key filters** (:class:`HysteresisKeyFilter`, :class:`HmmKeyFilter`)
  turn the noisy cos-product into a clean pressed / released state.
  Both share the small :class:`KeyFilter` interface:
  ``update(t, cos_product, confidence) -> pressed``.
* :class:`GestureRecognizer` is a timed state machine over the filtered key:
  ``down``, ``up``, ``click``, ``double_click``, ``drag_start``, ``drag_end``.
* :class:`ConfidenceGate` decides when the finger is lost and found again.
* :class:`FingerMouse` wires a key filter, a recognizer, a
  :class:`~fingermouse.cursor.CursorMapper` and a gate together:
  ``update(state) -> list[Event]``. It freezes the pointer while a press is
  made, so clicking does not move it.
* :func:`events_from_track` runs it over ``TRACK.jsonl`` rows.

All times are seconds from the frames' timestamps, never frame counts, so the
same gesture gives the same events at any frame rate. Nothing here does I/O.
Every event, field, default and the measurements behind the defaults are
documented in ``docs/gestures.md``.
"""

from __future__ import annotations

import inspect
import math
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from typing import Any, Protocol

import numpy as np

from fingermouse.cursor import DEFAULT_HOLD_MOVING_BETA, CursorMapper, HoldFilter, OneEuroFilter
from fingermouse.events import ButtonEvent, CursorEvent, Event, TrackingEvent
from fingermouse.geometry import KEY_THRESHOLD_COS

__all__ = [
    "ConfidenceGate",
    "FingerMouse",
    "GestureRecognizer",
    "HmmKeyFilter",
    "HysteresisKeyFilter",
    "KeyFilter",
    "cos_product",
    "events_from_track",
    "make_finger_mouse",
]

# Defaults; docs/gestures.md gives the measurement behind each one.
DEFAULT_PRESS_LEVEL = 0.88
DEFAULT_RELEASE_LEVEL = 0.92
DEFAULT_MIN_DWELL_S = 0.05
DEFAULT_HOLD_S = 0.75
DEFAULT_DOUBLE_CLICK_S = 0.4
DEFAULT_DOUBLE_CLICK_PX = 32.0
DEFAULT_LOST_CONFIDENCE = 0.3
DEFAULT_FOUND_CONFIDENCE = 0.5
DEFAULT_LOST_DWELL_S = 0.1
DEFAULT_FOUND_DWELL_S = 0.2

_EPS_T = 1e-9  # slack for comparing times computed in floating point


def cos_product(theta1_deg: float, theta2_deg: float) -> float:
    """``cos θ1 · cos θ2`` of two flexion angles in degrees (paper Eq. 14)."""
    return math.cos(math.radians(theta1_deg)) * math.cos(math.radians(theta2_deg))


def _crossing_time(t0: float, v0: float, t1: float, v1: float, level: float) -> float:
    """Time in ``[t0, t1]`` where the line from ``(t0, v0)`` to ``(t1, v1)``
    reaches ``level``; ``t1`` when that is undefined."""
    if not (math.isfinite(v0) and math.isfinite(v1)) or v1 == v0:
        return t1
    frac = (level - v0) / (v1 - v0)
    return t0 + min(max(frac, 0.0), 1.0) * (t1 - t0)


# ---------------------------------------------------------------------------
# key filters
# ---------------------------------------------------------------------------


class KeyFilter(Protocol):
    """What :class:`FingerMouse` needs from a key filter.

    Attributes
    ----------
    press_level : float
        Cos-product at or below which a press may be starting; the pointer
        freezes from the first frame at or below it.
    onset_t : float or None
        Estimated time (s) at which the current key state began; the
        recognizer measures press durations and double-click intervals from
        it (so they do not depend on the frame rate or the filter's delay).
    """

    @property
    def press_level(self) -> float: ...

    @property
    def onset_t(self) -> float | None: ...

    def update(self, t: float, cos_product: float, confidence: float = 1.0) -> bool:
        """Feed one frame; return True while the key is pressed."""
        ...

    def reset(self) -> None:
        """Forget all state; the next frame initialises the filter."""
        ...


class HysteresisKeyFilter:
    """Schmitt trigger with a minimum dwell, on the cos-product.

    A press starts when ``cos_product <= press_level``, a release when
    ``cos_product >= release_level``. A change is accepted only once the
    signal has stayed beyond its level for ``min_dwell_s`` seconds, measured
    from the interpolated time of the crossing; one frame back on the other
    side of the level cancels it.

    Parameters
    ----------
    press_level, release_level : float
        Levels of the cos-product, ``press_level < release_level``; the paper's
        single threshold is ``C_T = 0.9``.
    min_dwell_s : float
        How long (s) a change must persist before it is accepted, >= 0.

    Notes
    -----
    ``confidence`` is ignored: low-confidence frames are kept away from the
    filter by :class:`ConfidenceGate`. The very first frame (and the first after
    :meth:`reset`) sets the state directly: pressed when
    ``cos_product <= press_level``.

    Examples
    --------
    >>> f = HysteresisKeyFilter(min_dwell_s=0.05)
    >>> [f.update(k / 30, c) for k, c in enumerate([0.99, 0.85, 0.85, 0.85, 0.95, 0.95, 0.95])]
    [False, False, False, True, True, True, False]
    """

    def __init__(
        self,
        press_level: float = DEFAULT_PRESS_LEVEL,
        release_level: float = DEFAULT_RELEASE_LEVEL,
        min_dwell_s: float = DEFAULT_MIN_DWELL_S,
    ) -> None:
        if not press_level < release_level:
            raise ValueError(f"press_level {press_level} must be < release_level {release_level}")
        if min_dwell_s < 0:
            raise ValueError("min_dwell_s must be >= 0")
        self._press_level = float(press_level)
        self.release_level = float(release_level)
        self.min_dwell_s = float(min_dwell_s)
        self.reset()

    @property
    def press_level(self) -> float:
        """Cos-product at or below which a press starts."""
        return self._press_level

    @property
    def onset_t(self) -> float | None:
        """Interpolated crossing time of the level that began the current state."""
        return self._onset_t

    @property
    def pending(self) -> bool:
        """True while a change is waiting for its dwell."""
        return self._candidate_t is not None

    def reset(self) -> None:
        """Forget all state."""
        self.pressed = False
        self._onset_t: float | None = None
        self._candidate_t: float | None = None
        self._prev: tuple[float, float] | None = None

    def update(self, t: float, cos_product: float, confidence: float = 1.0) -> bool:
        """Feed one frame.

        Parameters
        ----------
        t : float
            Timestamp (s), increasing.
        cos_product : float
            ``cos θ1 · cos θ2``.
        confidence : float
            Ignored (see Notes of the class).

        Returns
        -------
        bool
            True while the key is pressed.
        """
        t, c = float(t), float(cos_product)
        if self._prev is None:
            self.pressed = c <= self._press_level
            self._onset_t = t
            self._prev = (t, c)
            return self.pressed
        t_prev, c_prev = self._prev
        if t < t_prev:
            raise ValueError(f"timestamps must increase: {t} after {t_prev}")
        level = self.release_level if self.pressed else self._press_level
        beyond = c >= level if self.pressed else c <= level
        if beyond:
            if self._candidate_t is None:
                self._candidate_t = _crossing_time(t_prev, c_prev, t, c, level)
            if t - self._candidate_t >= self.min_dwell_s - _EPS_T:
                self.pressed = not self.pressed
                self._onset_t = self._candidate_t
                self._candidate_t = None
        else:
            self._candidate_t = None
        self._prev = (t, c)
        return self.pressed


def _sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x)) if x >= 0 else math.exp(x) / (1.0 + math.exp(x))


def _logit(p: float) -> float:
    p = min(max(p, 1e-12), 1.0 - 1e-12)
    return math.log(p / (1.0 - p))


class HmmKeyFilter:
    """Two-state (up / down) hidden Markov model, forward-filtered.

    Hidden state: the key, up or down. Switching: in continuous time at
    ``switch_rate_hz`` per second, so between frames ``dt`` apart
    ``p_switch = 1 - exp(-switch_rate_hz * dt)`` (frame-rate independent).
    Emissions: logistic in the cos-product, i.e. the log likelihood ratio of
    down against up is ``(level - c) / scale`` (what two Gaussians of equal
    variance give), clipped to ``±max_llr``. The filter keeps the log-odds
    of ``P(down)``; the key goes down when ``P(down) > press_probability``
    and up when ``P(down) < release_probability``.

    Parameters
    ----------
    level : float
        Cos-product where both states are equally likely (paper C_T = 0.9).
    scale : float
        Logistic scale of the emission (cos-product units), > 0.
    switch_rate_hz : float
        Prior rate of key changes (per second), > 0.
    press_probability, release_probability : float
        Decision levels on ``P(down)``; 0.5 / 0.5 is the plain MAP decision.
    max_llr : float
        Clip of a frame's log likelihood ratio, so one wild frame cannot flip
        the state on its own.
    ref_dt : float
        Frame interval (s) at which one frame carries its full evidence. At
        other rates the evidence of a frame is scaled by ``dt / ref_dt``
        (capped at ``max_dt``), so the evidence per *second* is the same at
        30, 60 or 120 fps: consecutive frames of a fast camera are not
        independent looks at the finger.
    max_dt : float
        Longest gap (s) counted as evidence time.
    confidence_weighting : bool
        Scale each frame's evidence by its confidence (clipped to [0, 1]).

    Examples
    --------
    >>> f = HmmKeyFilter()
    >>> [f.update(k / 30, c) for k, c in enumerate([0.99] * 3 + [0.8] * 4 + [0.99] * 3)]
    [False, False, False, False, False, True, True, True, False, False]
    """

    def __init__(
        self,
        level: float = KEY_THRESHOLD_COS,
        scale: float = 0.03,
        switch_rate_hz: float = 0.5,
        press_probability: float = 0.6,
        release_probability: float = 0.4,
        max_llr: float = 2.0,
        ref_dt: float = 1.0 / 30.0,
        max_dt: float = 0.2,
        confidence_weighting: bool = False,
    ) -> None:
        if scale <= 0 or switch_rate_hz <= 0 or max_llr <= 0 or ref_dt <= 0 or max_dt <= 0:
            raise ValueError("scale, switch_rate_hz, max_llr, ref_dt and max_dt must be > 0")
        if not 0.0 < release_probability <= press_probability < 1.0:
            raise ValueError("need 0 < release_probability <= press_probability < 1")
        self.level = float(level)
        self.scale = float(scale)
        self.switch_rate_hz = float(switch_rate_hz)
        self.press_probability = float(press_probability)
        self.release_probability = float(release_probability)
        self.max_llr = float(max_llr)
        self.ref_dt = float(ref_dt)
        self.max_dt = float(max_dt)
        self.confidence_weighting = bool(confidence_weighting)
        self.reset()

    @property
    def press_level(self) -> float:
        """The emission's equal-likelihood level (where a press may start)."""
        return self.level

    @property
    def onset_t(self) -> float | None:
        """Interpolated time at which ``P(down)`` crossed the decision level."""
        return self._onset_t

    @property
    def probability_down(self) -> float:
        """Filtered ``P(down)`` after the last frame (0.5 before the first)."""
        return _sigmoid(self._log_odds)

    def reset(self) -> None:
        """Forget all state; the prior is ``P(down) = 0.5``."""
        self.pressed = False
        self._log_odds = 0.0
        self._t: float | None = None
        self._onset_t: float | None = None

    def log_likelihood_ratio(self, cos_product: float) -> float:
        """``log p(c | down) - log p(c | up)`` of one full-weight frame."""
        c = float(cos_product)
        if not math.isfinite(c):
            return 0.0
        return min(max((self.level - c) / self.scale, -self.max_llr), self.max_llr)

    def update(self, t: float, cos_product: float, confidence: float = 1.0) -> bool:
        """Feed one frame (predict, then update); see :meth:`HysteresisKeyFilter.update`."""
        t = float(t)
        llr = self.log_likelihood_ratio(cos_product)
        if self.confidence_weighting:
            conf = float(confidence) if math.isfinite(confidence) else 0.0
            llr *= min(max(conf, 0.0), 1.0)
        prev_lo = self._log_odds
        if self._t is None:
            self._log_odds = llr  # prior P(down) = 0.5
            self.pressed = self.probability_down > self.press_probability
            self._onset_t = t
            self._t = t
            return self.pressed
        dt = t - self._t
        if dt < 0:
            raise ValueError(f"timestamps must increase: {t} after {self._t}")
        # predict: P(down)' = P(down) (1 - p) + (1 - P(down)) p, p = 1 - exp(-rate dt)
        p_switch = -math.expm1(-self.switch_rate_hz * dt)
        p_down = self.probability_down
        p_down = p_down * (1.0 - p_switch) + (1.0 - p_down) * p_switch
        # update: log-odds += w * LLR, w = evidence time / ref_dt
        weight = min(dt, self.max_dt) / self.ref_dt
        self._log_odds = _logit(p_down) + weight * llr
        p = self.probability_down
        if not self.pressed and p > self.press_probability:
            self.pressed = True
            thr = _logit(self.press_probability)
            self._onset_t = _crossing_time(self._t, prev_lo, t, self._log_odds, thr)
        elif self.pressed and p < self.release_probability:
            self.pressed = False
            thr = _logit(self.release_probability)
            self._onset_t = _crossing_time(self._t, prev_lo, t, self._log_odds, thr)
        self._t = t
        return self.pressed


# ---------------------------------------------------------------------------
# gestures
# ---------------------------------------------------------------------------


class GestureRecognizer:
    """Timed state machine from the filtered key to button events.

    States: idle, pressed, dragging. Times are from the key filter's onset
    estimates (``onset_t``) when given, else from the frame times.

    * ``down`` when the key goes down, ``up`` (``reason="release"``) when it
      comes back up; always.
    * ``drag_start`` once a press has lasted ``hold_s``; ``drag_end``
      (after the ``up``) at its release. A drag is never a click.
    * ``click`` (after the ``up``) at the release of a press that did not
      become a drag.
    * ``double_click``: a click whose press began at most ``double_click_s``
      after the previous click's release, with both presses' positions within
      ``double_click_px`` of each other. It comes right after that click's
      own ``click`` event, like the DOM's ``click, click, dblclick``. It ends
      the sequence: a third quick click is a plain ``click`` again.

    Parameters
    ----------
    hold_s : float
        Press duration (s) from which a press is a drag.
    double_click_s : float
        Longest gap (s) from a click's release to the next press's onset.
    double_click_px : float
        Largest distance (screen px) between the two presses' positions.

    Examples
    --------
    >>> g = GestureRecognizer()
    >>> [e.kind for t, p in [(0.0, False), (0.1, True), (0.3, False)]
    ...  for e in g.update(t, int(t * 10), p, 5.0, 5.0)]
    ['down', 'up', 'click']
    """

    def __init__(
        self,
        hold_s: float = DEFAULT_HOLD_S,
        double_click_s: float = DEFAULT_DOUBLE_CLICK_S,
        double_click_px: float = DEFAULT_DOUBLE_CLICK_PX,
    ) -> None:
        if hold_s <= 0 or double_click_s < 0 or double_click_px < 0:
            raise ValueError("hold_s must be > 0, double_click_s and double_click_px >= 0")
        self.hold_s = float(hold_s)
        self.double_click_s = float(double_click_s)
        self.double_click_px = float(double_click_px)
        self.reset()

    def reset(self) -> None:
        """Back to idle; forget the last click."""
        self.pressed = False
        self.dragging = False
        self.press_onset: float | None = None
        self._press_pos = (0.0, 0.0)
        self._double_interval: float | None = None
        self._last_click: tuple[float, tuple[float, float]] | None = None

    def _button(
        self, kind: str, t: float, frame: int, x: float, y: float, **kw: Any
    ) -> ButtonEvent:
        return ButtonEvent(kind=kind, t=t, frame=frame, x=float(x), y=float(y), **kw)

    def update(
        self,
        t: float,
        frame: int,
        pressed: bool,
        x: float,
        y: float,
        onset_t: float | None = None,
    ) -> list[ButtonEvent]:
        """Feed one frame's filtered key state.

        Parameters
        ----------
        t : float
            Frame timestamp (s).
        frame : int
            Frame index (copied into the events).
        pressed : bool
            Filtered key state of this frame.
        x, y : float
            Pointer position (screen px) for the events of this frame.
        onset_t : float, optional
            When the current key state began (the filter's ``onset_t``); used
            at transitions. Defaults to ``t``.

        Returns
        -------
        list of ButtonEvent
        """
        events: list[ButtonEvent] = []
        onset = float(t if onset_t is None else min(onset_t, t))
        if pressed and not self.pressed:
            self.pressed, self.dragging = True, False
            self.press_onset = onset
            self._press_pos = (float(x), float(y))
            self._double_interval = None
            if self._last_click is not None:
                release_t, (cx, cy) = self._last_click
                gap = onset - release_t
                near = math.hypot(x - cx, y - cy) <= self.double_click_px
                if gap <= self.double_click_s + _EPS_T and near:
                    self._double_interval = gap
            events.append(self._button("down", t, frame, x, y))
        elif pressed and self.pressed:
            assert self.press_onset is not None
            if not self.dragging and t - self.press_onset >= self.hold_s - _EPS_T:
                self.dragging = True
                self._last_click = None
                events.append(
                    self._button("drag_start", t, frame, x, y, duration_s=t - self.press_onset)
                )
        elif not pressed and self.pressed:
            assert self.press_onset is not None
            duration = max(onset - self.press_onset, 0.0)
            events.append(self._button("up", t, frame, x, y, reason="release", duration_s=duration))
            if self.dragging:
                events.append(
                    self._button("drag_end", t, frame, x, y, reason="release", duration_s=duration)
                )
                self._last_click = None
            else:
                px, py = self._press_pos
                events.append(self._button("click", t, frame, px, py, duration_s=duration))
                if self._double_interval is not None:
                    events.append(
                        self._button(
                            "double_click", t, frame, px, py, interval_s=self._double_interval
                        )
                    )
                    self._last_click = None
                else:
                    self._last_click = (onset, self._press_pos)
            self.pressed = self.dragging = False
            self.press_onset = None
        return events

    def cancel(
        self, t: float, frame: int, x: float, y: float, reason: str = "lost"
    ) -> list[ButtonEvent]:
        """End a press without a click (the finger was lost).

        Returns the ``up`` (and ``drag_end``) events with ``reason``, or nothing
        when the key is up, and forgets the last click.
        """
        events: list[ButtonEvent] = []
        if self.pressed:
            assert self.press_onset is not None
            duration = max(t - self.press_onset, 0.0)
            events.append(self._button("up", t, frame, x, y, reason=reason, duration_s=duration))
            if self.dragging:
                events.append(
                    self._button("drag_end", t, frame, x, y, reason=reason, duration_s=duration)
                )
        self.reset()
        return events


# ---------------------------------------------------------------------------
# tracking loss
# ---------------------------------------------------------------------------


class ConfidenceGate:
    """Lost / found decisions from the tracker confidence, with hysteresis.

    While tracked, a frame with ``confidence < lost_confidence`` is *suspect*:
    it is not used (no key update, no pointer motion). When confidence stays
    below ``lost_confidence`` for ``lost_dwell_s`` the finger is *lost*. While
    lost, it is *found* again once confidence has stayed at or above
    ``found_confidence`` for ``found_dwell_s``. Dwell times start at the
    interpolated crossing of the level.

    Parameters
    ----------
    lost_confidence, found_confidence : float
        Levels, ``lost_confidence <= found_confidence``.
    lost_dwell_s, found_dwell_s : float
        Dwell times (s), >= 0.

    Notes
    -----
    :meth:`update` returns one of ``"tracked"`` (use the frame), ``"suspect"``
    (drop it), ``"lost_now"`` (emit ``lost``), ``"lost"`` (drop it) or
    ``"found_now"`` (emit ``found`` and use the frame). The gate starts tracked.
    """

    def __init__(
        self,
        lost_confidence: float = DEFAULT_LOST_CONFIDENCE,
        found_confidence: float = DEFAULT_FOUND_CONFIDENCE,
        lost_dwell_s: float = DEFAULT_LOST_DWELL_S,
        found_dwell_s: float = DEFAULT_FOUND_DWELL_S,
    ) -> None:
        if lost_confidence > found_confidence:
            raise ValueError("lost_confidence must be <= found_confidence")
        if lost_dwell_s < 0 or found_dwell_s < 0:
            raise ValueError("dwell times must be >= 0")
        self.lost_confidence = float(lost_confidence)
        self.found_confidence = float(found_confidence)
        self.lost_dwell_s = float(lost_dwell_s)
        self.found_dwell_s = float(found_dwell_s)
        self.reset()

    def reset(self) -> None:
        """Back to tracked."""
        self.lost = False
        self._since: float | None = None
        self._prev: tuple[float, float] | None = None

    def update(self, t: float, confidence: float) -> str:
        """Feed one frame's confidence; return the frame's status (see Notes)."""
        t = float(t)
        conf = float(confidence) if math.isfinite(confidence) else 0.0
        prev, self._prev = self._prev, (t, conf)
        level = self.found_confidence if self.lost else self.lost_confidence
        beyond = conf >= level if self.lost else conf < level
        if not beyond:
            self._since = None
            return "lost" if self.lost else "tracked"
        if self._since is None:
            self._since = t if prev is None else _crossing_time(prev[0], prev[1], t, conf, level)
        dwell = self.found_dwell_s if self.lost else self.lost_dwell_s
        if t - self._since >= dwell - _EPS_T:
            self._since = None
            self.lost = not self.lost
            return "lost_now" if self.lost else "found_now"
        return "lost" if self.lost else "suspect"


# ---------------------------------------------------------------------------
# the mouse
# ---------------------------------------------------------------------------


def _read_state(state: Any) -> tuple[float, int | None, float, float, float, np.ndarray]:
    """``(t, frame, theta1_deg, theta2_deg, confidence, point)`` of a state-like."""
    if isinstance(state, Mapping):
        get: Callable[[str], Any] = state.get
    else:

        def get(name: str) -> Any:
            return getattr(state, name, None)

    missing = [k for k in ("t", "theta1_deg", "theta2_deg") if get(k) is None]
    if missing:
        raise ValueError(f"finger state lacks {missing}")
    point = None
    for name in ("pip", "cursor"):
        if get(name) is not None:
            point = get(name)
            break
    if point is None and get("points") is not None:
        point = np.asarray(get("points"), dtype=float)[1]
    if point is None:
        raise ValueError("finger state needs 'pip', 'cursor' or 'points'")
    p = np.asarray(point, dtype=float).reshape(-1)
    if p.shape != (2,):
        raise ValueError(f"cursor point must be (x, y), got {point!r}")
    frame = get("frame")
    conf = get("confidence")
    return (
        float(get("t")),
        None if frame is None else int(frame),
        float(get("theta1_deg")),
        float(get("theta2_deg")),
        1.0 if conf is None else float(conf),
        p,
    )


class FingerMouse:
    """Finger states in, mouse events out.

    Parameters
    ----------
    key_filter : KeyFilter, optional
        Default :class:`HysteresisKeyFilter` with its defaults.
    recognizer : GestureRecognizer, optional
        Default :class:`GestureRecognizer` with its defaults.
    cursor : CursorMapper, optional
        Default :class:`~fingermouse.cursor.CursorMapper` (absolute, the
        640x480 image onto a 1920x1080 screen, 1 euro smoothing).
    gate : ConfidenceGate, optional
        Default :class:`ConfidenceGate` with its defaults.
    freeze_level : float, optional
        The pointer freezes from the first frame whose cos-product is at or
        below this level, and stays frozen while the key is down, up to and
        including the frame of the release (or of ``drag_start``, see
        ``move_while_dragging``); a dip below the level that never becomes a
        press unfreezes it at once. Default: the key filter's ``press_level``.
    rewind_s : float
        Bending the finger moves the PIP joint (the cursor point) before the
        key goes down. So when a freeze begins, the pointer (and its filter)
        goes back to where it was when the finger began to bend: the latest
        of the last ``rewind_s`` seconds' frames whose cos-product was within
        ``rewind_tol`` of their maximum. Likewise a drag is dropped where the
        finger began to unbend (the latest frame within ``rewind_tol`` of the
        minimum). 0 switches rewinding off: hold at the previous frame's
        position, drop where the release is decided.
    rewind_tol : float
        See ``rewind_s`` (cos-product units).
    move_while_dragging : bool
        Let the pointer move again from the frame after ``drag_start``, so a
        long press drags (it moves on from the held position, without a
        jump); with False it stays frozen until the release.
    cursor_epsilon_px : float
        A ``cursor`` event is emitted when the pointer has moved at least this
        far (screen px) from the last emitted position, and on the first
        tracked frame (at the start and after ``found``).
    cursor_events : bool
        Emit ``cursor`` events at all.

    Notes
    -----
    Order of events within a frame: ``found``, button events, ``cursor``; on
    loss: ``up`` / ``drag_end`` with ``reason="lost"``, then ``lost``. After the
    start and after ``found`` the key must be seen up once before a press
    counts, so a finger that comes back bent does not click.

    Examples
    --------
    >>> fm = FingerMouse()
    >>> rows = [{"t": k / 30, "pip": [320.0, 240.0], "theta1_deg": a, "theta2_deg": a,
    ...          "confidence": 0.9} for k, a in enumerate([3] * 5 + [35] * 6 + [3] * 5)]
    >>> [e.kind for r in rows for e in fm.update(r) if e.kind != "cursor"]
    ['down', 'up', 'click']
    """

    def __init__(
        self,
        key_filter: KeyFilter | None = None,
        recognizer: GestureRecognizer | None = None,
        cursor: CursorMapper | None = None,
        gate: ConfidenceGate | None = None,
        *,
        freeze_level: float | None = None,
        rewind_s: float = 0.3,
        rewind_tol: float = 0.01,
        move_while_dragging: bool = True,
        cursor_epsilon_px: float = 0.5,
        cursor_events: bool = True,
    ) -> None:
        self.key_filter: KeyFilter = key_filter if key_filter is not None else HysteresisKeyFilter()
        self.recognizer = recognizer if recognizer is not None else GestureRecognizer()
        self.cursor = cursor if cursor is not None else CursorMapper()
        self.gate = gate if gate is not None else ConfidenceGate()
        self.freeze_level = (
            float(self.key_filter.press_level) if freeze_level is None else float(freeze_level)
        )
        if rewind_s < 0 or rewind_tol < 0 or cursor_epsilon_px < 0:
            raise ValueError("rewind_s, rewind_tol and cursor_epsilon_px must be >= 0")
        self.rewind_s = float(rewind_s)
        self.rewind_tol = float(rewind_tol)
        self.move_while_dragging = bool(move_while_dragging)
        self.cursor_epsilon_px = float(cursor_epsilon_px)
        self.cursor_events = bool(cursor_events)
        self._t: float | None = None
        self._n = 0
        self._start()

    def _start(self) -> None:
        self._armed = False
        self._last_cursor: np.ndarray | None = None
        #: (t, cos_product, position, cursor snapshot) of recent used frames
        self._history: deque[tuple[float, float, np.ndarray, object]] = deque()

    def reset(self) -> None:
        """Forget everything (a new sequence starts)."""
        self.key_filter.reset()
        self.recognizer.reset()
        self.cursor.reset(keep_position=False)
        self.gate.reset()
        self._t = None
        self._n = 0
        self._start()

    @property
    def lost(self) -> bool:
        """True while the finger is lost."""
        return self.gate.lost

    @property
    def frozen(self) -> bool:
        """True while the pointer is held still."""
        return self.cursor.frozen

    def _position(self) -> tuple[float, float]:
        pos = self.cursor.position
        if pos is None:
            pos = (self.cursor.screen - 1.0) / 2.0
        return float(pos[0]), float(pos[1])

    def _rewind(self, t: float, lowest: bool) -> tuple[np.ndarray, object] | None:
        """Position and cursor state at the start of the current bend
        (``lowest=False``: the latest recent frame with the cos-product within
        ``rewind_tol`` of its maximum) or unbend (``lowest=True``: of its
        minimum), over the last ``rewind_s`` seconds."""
        while self._history and self._history[0][0] < t - self.rewind_s - _EPS_T:
            self._history.popleft()
        if self.rewind_s <= 0 or not self._history:
            return None
        cs = [c for _, c, _, _ in self._history]
        if lowest:
            c_min = min(cs)
            ok = [c <= c_min + self.rewind_tol for c in cs]
        else:
            c_max = max(cs)
            ok = [c >= c_max - self.rewind_tol for c in cs]
        k = max(i for i, good in enumerate(ok) if good)
        _, _, pos, snap = self._history[k]
        return pos, snap

    def _remember(self, t: float, c: float, pos: np.ndarray) -> None:
        """Append this frame to the history and drop what no rewind can use
        any more: only the last ``rewind_s`` seconds are ever looked at (and
        nothing with rewinding off), so the history stays a few frames long
        however long nobody clicks (it grew by ~10 KB a frame before)."""
        history = self._history
        if self.rewind_s <= 0:
            history.clear()
            return
        history.append((t, c, pos, self.cursor.snapshot()))
        while history and history[0][0] < t - self.rewind_s - _EPS_T:
            history.popleft()

    def update(self, state: Any) -> list[Event]:
        """Process one frame.

        Parameters
        ----------
        state : FingerState or mapping
            Anything with ``t`` (s), ``theta1_deg``, ``theta2_deg``,
            ``confidence`` (1.0 when absent), optionally ``frame`` (default:
            a running count), and the cursor point as
            ``pip`` / ``cursor`` / ``points[1]`` (image px): a
            :class:`fingermouse.tracker.FingerState` or a ``TRACK.jsonl`` row.
            ``key`` is ignored (the filter decides). Non-finite angles or
            points count as confidence 0.

        Returns
        -------
        list of Event
            This frame's events, in order (see Notes of the class).
        """
        t, frame, th1, th2, conf, point = _read_state(state)
        if frame is None:
            frame = self._n
        self._n += 1
        if self._t is not None and not t > self._t:
            raise ValueError(f"timestamps must increase: {t} after {self._t}")
        self._t = t
        c = cos_product(th1, th2) if math.isfinite(th1) and math.isfinite(th2) else math.nan
        if not (math.isfinite(c) and np.all(np.isfinite(point))):
            conf = 0.0
        status = self.gate.update(t, conf)
        if status == "lost_now":
            x, y = self._position()
            events: list[Event] = list(self.recognizer.cancel(t, frame, x, y, reason="lost"))
            events.append(TrackingEvent(kind="lost", t=t, frame=frame, x=x, y=y, confidence=conf))
            self.key_filter.reset()
            self.cursor.reset(keep_position=True)
            self._start()
            return events
        if status in ("suspect", "lost"):
            return []
        events = []
        pressed = self.key_filter.update(t, c, conf)
        if not self._armed:
            self._armed = not pressed
            pressed = False
        rec, cur = self.recognizer, self.cursor
        if rec.dragging and not pressed and self.move_while_dragging:
            # drag released: drop where the finger began to unbend
            drop = self._rewind(t, lowest=True)
            if drop is not None:
                cur.set_position(drop[0])
                pos = drop[0].copy()
            else:
                pos = cur.update(t, point)
        else:
            freeze = self._armed and (pressed or rec.pressed or c <= self.freeze_level)
            if freeze and self.move_while_dragging and rec.dragging:
                freeze = False
            if freeze and not cur.frozen:
                bend = self._rewind(t, lowest=False)
                if bend is not None:
                    cur.restore(bend[1])
                cur.freeze()
            elif not freeze and cur.frozen:
                cur.unfreeze(follow=rec.dragging)
            pos = cur.update(t, point)
        self._remember(t, c, pos)
        x, y = float(pos[0]), float(pos[1])
        if status == "found_now":
            events.append(TrackingEvent(kind="found", t=t, frame=frame, x=x, y=y, confidence=conf))
        events.extend(rec.update(t, frame, pressed, x, y, onset_t=self.key_filter.onset_t))
        if self.cursor_events and (
            self._last_cursor is None
            or math.hypot(*(pos - self._last_cursor)) >= self.cursor_epsilon_px
        ):
            self._last_cursor = pos.copy()
            events.append(CursorEvent(t=t, frame=frame, x=x, y=y))
        return events


# ---------------------------------------------------------------------------
# factory and batch
# ---------------------------------------------------------------------------

KEY_FILTERS: dict[str, type] = {"hysteresis": HysteresisKeyFilter, "hmm": HmmKeyFilter}


def _params(cls: Callable[..., Any]) -> set[str]:
    return {
        name
        for name, p in inspect.signature(cls).parameters.items()
        if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
    }


def make_finger_mouse(key_filter: str | KeyFilter = "hysteresis", **options: Any) -> FingerMouse:
    """Build a :class:`FingerMouse` from flat keyword options.

    Parameters
    ----------
    key_filter : {"hysteresis", "hmm"} or KeyFilter
        The key filter, by name or as an object.
    **options
        Any parameter of the named key filter class, of
        :class:`GestureRecognizer`, :class:`~fingermouse.cursor.CursorMapper`,
        :class:`~fingermouse.cursor.OneEuroFilter` (``min_cutoff``, ``beta``,
        ``d_cutoff``), :class:`ConfidenceGate` or :class:`FingerMouse`
        (keyword options), e.g. ``hold_s=0.6, mode="relative", gain=2``.

    Returns
    -------
    FingerMouse

    Raises
    ------
    TypeError
        For an option no component takes.
    """
    groups: dict[str, Callable[..., Any]] = {
        "recognizer": GestureRecognizer,
        "cursor": CursorMapper,
        "one_euro": OneEuroFilter,
        "gate": ConfidenceGate,
        "mouse": FingerMouse,
    }
    if isinstance(key_filter, str):
        if key_filter not in KEY_FILTERS:
            raise ValueError(f"key_filter must be one of {sorted(KEY_FILTERS)}, got {key_filter!r}")
        groups = {"key_filter": KEY_FILTERS[key_filter], **groups}
    kwargs: dict[str, dict[str, Any]] = {name: {} for name in groups}
    components = {"key_filter", "recognizer", "cursor", "gate"}
    for key, value in options.items():
        for name, cls in groups.items():
            if key in _params(cls) and not (name == "mouse" and key in components):
                kwargs[name][key] = value
                break
        else:
            raise TypeError(f"unknown option {key!r}")
    if kwargs["one_euro"]:
        if "point_filter" in kwargs["cursor"]:
            raise TypeError("give either point_filter or 1 euro parameters, not both")
        # they tune the One Euro filters inside the default hold filter (the
        # one that is tested against the hold zone and the one followed while
        # moving, whose beta stays the default's unless given): they do not
        # replace the hold (pass point_filter=OneEuroFilter(...) for that)
        one_euro = kwargs["one_euro"]
        kwargs["cursor"]["point_filter"] = HoldFilter(
            OneEuroFilter(**one_euro),
            moving=OneEuroFilter(**{"beta": DEFAULT_HOLD_MOVING_BETA, **one_euro}),
        )
    kf: KeyFilter = (
        KEY_FILTERS[key_filter](**kwargs["key_filter"])
        if isinstance(key_filter, str)
        else key_filter
    )
    return FingerMouse(
        kf,
        GestureRecognizer(**kwargs["recognizer"]),
        CursorMapper(**kwargs["cursor"]),
        ConfidenceGate(**kwargs["gate"]),
        **kwargs["mouse"],
    )


def events_from_track(rows: Iterable[Mapping[str, Any]], **options: Any) -> list[dict[str, Any]]:
    """Run a :class:`FingerMouse` over ``TRACK.jsonl`` rows.

    Parameters
    ----------
    rows : iterable of dict
        One dict per frame with at least ``"t"``, ``"pip"``, ``"theta1_deg"``,
        ``"theta2_deg"`` and ``"confidence"`` (DESIGN.md, JSONL contract).
    **options
        Passed to :func:`make_finger_mouse` (e.g. ``key_filter="hmm"``,
        ``screen=(2560, 1440)``, ``cursor_events=False``).

    Returns
    -------
    list of dict
        The events' ``to_json()`` dicts, in order.
    """
    mouse = make_finger_mouse(**options)
    return [event.to_json() for row in rows for event in mouse.update(row)]

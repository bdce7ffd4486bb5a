"""Mouse events produced by :class:`fingermouse.gestures.FingerMouse`.

Every event is a frozen dataclass with ``kind``, ``t`` (seconds, the
timestamp of the frame that produced it), ``frame`` (that frame's index) and
``x, y`` (screen pixels: the pointer position for ``cursor`` events, the
position at which a button event happened, the last known pointer position for
``lost``). ``to_json()`` gives a flat dict with only JSON types. The fields of
each kind, their units and why they exist are listed in ``docs/gestures.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Literal, get_args

# The event kinds are declared here and only here: ``services.schemas`` types
# the ``kind`` of its bus events with these aliases (``tests/test_layers.py``
# checks that the two agree).

#: kind of a button event (bus topic ``gesture``)
ButtonKind = Literal["down", "up", "click", "double_click", "drag_start", "drag_end"]
#: kind of a tracking event (bus topic ``tracking``)
TrackingKind = Literal["lost", "found"]
#: kind of a cursor event (bus topic ``cursor``)
CursorKind = Literal["cursor"]
#: ``reason`` of an ``up`` / ``drag_end`` event: the key was released, or the
#: finger was lost while the key was down.
ReleaseReason = Literal["release", "lost"]

BUTTON_KINDS: tuple[str, ...] = get_args(ButtonKind)
TRACKING_KINDS: tuple[str, ...] = get_args(TrackingKind)
RELEASE_REASONS: tuple[str, ...] = get_args(ReleaseReason)
#: Every event kind, in the order they are documented.
EVENT_KINDS: tuple[str, ...] = (*BUTTON_KINDS, *get_args(CursorKind), *TRACKING_KINDS)


def _json_value(value: Any) -> Any:
    if isinstance(value, float):
        return round(value, 6)
    return value


@dataclass(frozen=True, kw_only=True)
class Event:
    """Base of all events.

    Parameters
    ----------
    kind : str
        One of :data:`EVENT_KINDS`.
    t : float
        Timestamp (s) of the frame at which the event was decided.
    frame : int
        Index of that frame.
    x, y : float
        Screen position (px, x right, y down).
    """

    kind: str
    t: float
    frame: int
    x: float
    y: float

    def __post_init__(self) -> None:
        if self.kind not in EVENT_KINDS:
            raise ValueError(f"kind must be one of {EVENT_KINDS}, got {self.kind!r}")

    def to_json(self) -> dict[str, Any]:
        """Flat dict of the event's fields; ``None`` fields are left out.

        Returns
        -------
        dict
            ``{"kind": ..., "t": ..., "frame": ..., "x": ..., "y": ..., ...}``
            with floats rounded to 1e-6.
        """
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if value is not None:
                out[f.name] = _json_value(value)
        return out


@dataclass(frozen=True, kw_only=True)
class CursorEvent(Event):
    """The pointer moved to ``(x, y)`` (screen px)."""

    kind: str = "cursor"

    def __post_init__(self) -> None:
        if self.kind != "cursor":
            raise ValueError(f"a CursorEvent has kind 'cursor', got {self.kind!r}")


@dataclass(frozen=True, kw_only=True)
class ButtonEvent(Event):
    """A button event: ``down``, ``up``, ``click``, ``double_click``,
    ``drag_start`` or ``drag_end``.

    Parameters
    ----------
    button : str
        Always ``"left"`` (the finger is one key).
    reason : str or None
        For ``up`` and ``drag_end``: ``"release"`` (the key was released) or
        ``"lost"`` (the finger was lost while the key was down). ``None``
        for the other kinds.
    duration_s : float or None
        For ``up``, ``click``, ``drag_start`` and ``drag_end``: time (s) from
        the press onset to the release onset (to this frame for
        ``drag_start`` and for a release by loss).
    interval_s : float or None
        For ``double_click``: time (s) from the first click's release onset
        to the second click's press onset.
    """

    button: str = "left"
    reason: str | None = None
    duration_s: float | None = None
    interval_s: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in BUTTON_KINDS:
            raise ValueError(f"a ButtonEvent kind is one of {BUTTON_KINDS}, got {self.kind!r}")
        if self.reason is not None and self.reason not in RELEASE_REASONS:
            raise ValueError(f"reason must be one of {RELEASE_REASONS}, got {self.reason!r}")


@dataclass(frozen=True, kw_only=True)
class TrackingEvent(Event):
    """The finger was ``lost`` or ``found`` again.

    Parameters
    ----------
    confidence : float
        The tracker confidence of the frame that decided the change.
    """

    confidence: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in TRACKING_KINDS:
            raise ValueError(f"a TrackingEvent kind is one of {TRACKING_KINDS}, got {self.kind!r}")

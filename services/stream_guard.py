"""Checks the tracker worker applies before it trusts its input (issue 15,
``docs/reliability.md``): the settings' intervals, an INIT.json's points, and
each frame against the stream it claims to belong to.

Kept apart from :mod:`services.tracker_worker` so that the rules are in one
short place and can be tested without sockets."""

from __future__ import annotations

import math
from typing import Any

from services import schemas

__all__ = ["CONFIRM_FRAMES", "MAX_T_JUMP_S", "GuardError", "Suspect", "check_init_points",
           "check_interval",
           "judge_frame"]  # fmt: skip

#: a frame whose media time jumps forward more than this past the stream's
#: last frame is suspect (a single ``t = 1e9`` made every later frame "go
#: back in time" for the gesture layer), s
MAX_T_JUMP_S = 60.0
#: consecutive frames that agree on a new size or time line before the
#: stream is taken to have really changed (and restarts on it); fewer are
#: dropped as ``bad_frame``, so one bad frame cannot poison the stream
CONFIRM_FRAMES = 3

#: (kind, key, count) of a change seen in the last frames: ``("size", (w, h), n)``
#: or ``("time", t, n)``
Suspect = tuple[str, Any, int]


class GuardError(ValueError):
    """A setting or an INIT file that cannot be used."""


def check_interval(name: str, value: Any, minimum: float) -> float:
    """``value`` as seconds, or :class:`GuardError` unless it is a finite
    number of at least ``minimum`` (> 0 when ``minimum`` is 0):
    ``--heartbeat nan|inf|-1|0`` are refused with one line."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise GuardError(f"{name} must be a number of seconds, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < minimum or (minimum == 0.0 and v <= 0.0):
        bound = f">= {minimum:g}" if minimum > 0 else "> 0"
        raise GuardError(f"{name} must be a finite number of seconds {bound}, got {value!r}")
    return v


def check_init_points(origin: Any, data: dict[str, Any]) -> None:
    """:class:`GuardError` unless ``mcp``, ``pip``, ``dip`` and ``tip`` are
    each ``[x, y]`` of finite numbers within :data:`schemas.MAX_COORD`."""
    for name in ("mcp", "pip", "dip", "tip"):
        point = data[name]
        ok = (
            isinstance(point, list | tuple)
            and len(point) == 2
            and all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                and abs(v) <= schemas.MAX_COORD
                for v in point
            )
        )  # fmt: skip
        if not ok:
            raise GuardError(
                f"{origin}: {name} must be [x, y] of finite numbers, got {point!r:.80}"
            )


def judge_frame(
    h: schemas.FrameHeader,
    stream: str,
    last_seq: int | None,
    last_t: float | None,
    shape: tuple[int, int] | None,
    suspect: Suspect | None,
) -> tuple[str | None, Suspect | None, bool]:
    """``(problem, suspect, restart)`` for frame ``h`` of a worker whose
    stream is ``stream`` (last seq, last media time, image ``(h, w)`` once
    tracking has started).

    ``problem`` is why to drop the frame (``bad_frame``), None to take it.
    A frame of another stream, or a frame 0 whose seq went back (the source
    restarted), is taken. Within the stream, a size other than ``shape``, or a
    media time that does not increase or jumps ahead by more than
    :data:`MAX_T_JUMP_S`, is dropped -- unless :data:`CONFIRM_FRAMES` frames in
    a row agree on the change: then ``restart`` is True and the frame is taken
    (the stream restarts on it: a camera that changed its mode, a clock
    reset), so neither one bad frame nor a bad first frame poisons it."""
    if h.dtype != "uint8" or h.channels not in (1, 3):
        return (
            f"frame seq {h.seq}: {h.channels} channels of {h.dtype} cannot be tracked "
            "(need 3 channels (BGR) or 1 (gray) of uint8)",
            suspect,
            False,
        )
    restarted = h.frame == 0 and last_seq is not None and h.seq <= last_seq
    if h.stream != stream or restarted:
        return None, None, False
    problem: str | None = None
    change: tuple[str, Any] | None = None
    if shape is not None and (h.height, h.width) != tuple(shape):
        problem = (
            f"frame seq {h.seq}: size {h.width}x{h.height} differs from the stream's "
            f"{shape[1]}x{shape[0]}; dropped"
        )
        change = ("size", (h.width, h.height))
    elif last_t is not None and not h.t > last_t:
        problem = (
            f"frame seq {h.seq}: t = {h.t:.6g} s does not increase (last {last_t:.6g} s); dropped"
        )
        change = ("time", h.t)
    elif last_t is not None and h.t - last_t > MAX_T_JUMP_S:
        problem = (
            f"frame seq {h.seq}: t = {h.t:.6g} s jumps {h.t - last_t:.6g} s ahead of "
            f"the stream's last frame (more than {MAX_T_JUMP_S:g} s); dropped"
        )
        change = ("time", h.t)
    if change is None:
        return None, None, False
    kind, key = change
    agrees = (
        suspect is not None
        and suspect[0] == kind
        and (suspect[1] == key if kind == "size" else key > suspect[1])
    )
    count = suspect[2] + 1 if agrees and suspect is not None else 1
    if count >= CONFIRM_FRAMES:
        return None, None, True
    return problem, (kind, key, count), False

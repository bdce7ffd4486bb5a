"""The tracker worker's settings (:class:`WorkerConfig`), read from a
``--config`` object or file and written back as JSON for a restarted worker
(``fingermouse serve``); split from :mod:`services.tracker_worker`, which
re-exports every name."""

from __future__ import annotations

import json
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from services import bus


class WorkerError(RuntimeError):
    """A configuration the worker cannot start with (exit code 2)."""


#: default interval of the ``status`` heartbeat, s
HEARTBEAT_S = 1.0
#: default silence (s) after which the source is taken for gone
IDLE_TIMEOUT_S = 5.0


@dataclass(frozen=True)
class WorkerConfig:
    """Settings of a :class:`TrackerWorker`; each field name is also its
    ``--config`` key and, with ``-`` for ``_``, its flag (module doc).

    Parameters
    ----------
    frames : str
        The source's frame endpoint (connected to).
    events : str
        Events endpoint to bind; non-local only with ``curve_secret``.
    mode : {"newest", "lossless"}
        Must match the source's.
    init : str or mapping
        ``"auto"`` (needs ``fingermouse.autoinit.find_finger``), a path to
        INIT.json, or the INIT mapping itself (frame 0's joint points).
    method, samples, seed :
        Tracker settings (``fingermouse track --method --samples --seed``).
    mouse : mapping
        Options of :func:`fingermouse.gestures.make_finger_mouse`.
    heartbeat : float
        Interval of ``status`` events, s.
    idle_timeout : float or None
        Once frames have arrived, this long without any message means the
        source is gone (None: wait forever).
    start_timeout : float or None
        Give up when no message arrives this long after the start (None: never).
    keep_waiting : bool
        After an end of stream or an idle timeout, wait for a new stream
        instead of exiting.
    max_messages : int or None
        Exit after this many frame-socket messages (tests).
    curve_secret, curve_clients : str or None
        CURVE server secret certificate and directory of allowed client
        certificates for the events socket (``services.bus.load_curve_server``).
    name : str
        Stream id of status events before the first frame.
    events_hwm : int
        Events queued per subscriber before the PUB drops that subscriber's
        events (the worker never waits for a subscriber).
    wait_subscriber : float
        Before connecting to the frame endpoint, wait up to this long for a
        first subscriber, so that it sees the first frame's events (0: do
        not wait; a lossless source then waits too).
    warm_up : bool
        Before binding the events endpoint, track a tiny generated clip so
        that the numba kernels are loaded (or compiled, on a fresh install)
        and the first real frames are not late.
    detector_process : bool
        With ``init`` ``"auto"``, the finder in a child process (the doubt
        check's, off the frame path, then holds no lock the tracker needs):
        :class:`fingermouse.doubt.RemoteFinder`. Same finder, same answers.
    """

    frames: str
    events: str
    mode: bus.FrameMode = "newest"
    init: str | Mapping[str, Any] = "auto"
    method: str = "svmap"
    samples: int = 50
    seed: int = 0
    mouse: Mapping[str, Any] = field(default_factory=dict)
    heartbeat: float = HEARTBEAT_S
    idle_timeout: float | None = IDLE_TIMEOUT_S
    start_timeout: float | None = None
    keep_waiting: bool = False
    max_messages: int | None = None
    curve_secret: str | None = None
    curve_clients: str | None = None
    name: str = "fingermouse"
    events_hwm: int = bus.EVENTS_SNDHWM
    wait_subscriber: float = 0.0
    warm_up: bool = True
    detector_process: bool = True


#: Python types a value of each kind of field may have (``int`` for a float
#: field is fine; ``bool`` is never a number), by the field's annotation
_TYPES: dict[str, tuple[type, ...]] = {
    "str": (str,),
    "int": (int,),
    "float": (int, float),
    "bool": (bool,),
    "None": (type(None),),
    "bus.FrameMode": (str,),
    "Mapping[str, Any]": (Mapping,),
}


def _accepts(annotation: str, value: Any) -> bool:
    for part in annotation.split(" | "):
        types = _TYPES[part.strip()]
        if isinstance(value, bool) and bool not in types:
            continue
        if isinstance(value, types):
            return True
    return False


def config_from_mapping(data: Mapping[str, Any], origin: str = "--config") -> WorkerConfig:
    """A :class:`WorkerConfig` from its fields by name (a ``--config`` object,
    flags); :class:`WorkerError` for an unknown key, a missing endpoint or a
    value of the wrong type. An ``idle_timeout`` of 0 or less (or None) means
    "wait forever"; ``init`` other than ``auto`` is a path."""
    known = {f.name: str(f.type) for f in fields(WorkerConfig)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise WorkerError(f"{origin}: unknown settings {unknown} (known: {sorted(known)})")
    missing = [k for k in ("frames", "events") if not data.get(k)]
    if missing:
        flags = ", ".join(f"--{k}" for k in missing)
        raise WorkerError(f"{origin}: the {' and '.join(missing)} endpoints are required ({flags})")
    values = dict(data)
    for name, value in values.items():
        if not _accepts(known[name], value):
            raise WorkerError(f"{origin}: bad value {value!r} for {name} ({known[name]})")
    timeout = values.get("idle_timeout", IDLE_TIMEOUT_S)
    values["idle_timeout"] = timeout if timeout is not None and timeout > 0 else None
    init = values.get("init", "auto")
    if isinstance(init, str) and init != "auto":
        values["init"] = str(Path(init))
    return WorkerConfig(**values)


def config_to_json(config: WorkerConfig) -> str:
    """``config`` as the JSON object :func:`config_from_mapping` reads back."""
    data = {f.name: getattr(config, f.name) for f in fields(config)}
    data["mouse"] = dict(config.mouse)
    if isinstance(config.init, Mapping):
        data["init"] = dict(config.init)
    return json.dumps(data)


def _read_config(text: str) -> dict[str, Any]:
    """``--config``: a JSON object, or a ``.json`` / ``.toml`` file of one."""
    try:
        if text.lstrip().startswith("{"):
            data = json.loads(text)
        elif text.endswith(".toml"):
            data = tomllib.loads(Path(text).read_text())
        else:
            data = json.loads(Path(text).read_text())
    except OSError as exc:
        raise WorkerError(f"--config {text}: {exc.strerror or exc}") from None
    except (ValueError, tomllib.TOMLDecodeError) as exc:  # JSONDecodeError is a ValueError
        raise WorkerError(f"--config: not valid JSON/TOML ({exc})") from None
    if not isinstance(data, dict):
        raise WorkerError("--config must be a JSON object")
    return data

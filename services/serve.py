"""``fingermouse serve``: frame source and tracker worker as two processes.

::

    fingermouse serve --source VIDEO|/dev/videoN [--events ENDPOINT]
                      [--init auto|INIT.json] [--fast] [--loop] [--mode newest|lossless]
                      [--config serve.toml]

Starts ``python -m services.tracker_worker`` and ``python -m services.source``
as child processes joined by a local frame endpoint, and publishes the
worker's events on ``--events`` (default ``ipc://<runtime dir>/events``;
``docs/protocol.md``). Settings come from, lowest priority first: the
defaults, the TOML file (``--config`` or ``$FINGERMOUSE_CONFIG``), environment
variables ``FINGERMOUSE_<NAME>`` and the flags, each setting under one name
(the :class:`ServeConfig` field, TOML key, ``FINGERMOUSE_<FIELD>`` and
``--<field>``); the settings of the worker are
:class:`services.tracker_worker.WorkerConfig` fields of the same names, and
the worker gets them as one JSON object (``--config``), not re-spelled as
flags (:func:`worker_config`). SIGINT/SIGTERM stop both
children (SIGKILL after ``shutdown_timeout`` s) and reap them; at the end of a
non-looping clip both exit and so does ``serve``, with 0 when all went well.

``serve`` supervises its children (``docs/reliability.md``): a worker or
source that dies (killed, crashed) is reported in one line and started again,
up to ``restarts`` times each; a restarted worker skips the kernels' warm-up
so that events resume within about a second, and finds the finger on whatever
frame comes first (INIT.json describes frame 0 only).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import signal
import stat
import subprocess
import sys
import threading
import time
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from types import FrameType
from typing import Any

from services import bus
from services.worker_config import IDLE_TIMEOUT_S, WorkerConfig, config_to_json

__all__ = [
    "ConfigError",
    "ServeConfig",
    "add_cli_arguments",
    "child_commands",
    "load_config",
    "run_cli",
    "worker_config",
]


class ConfigError(ValueError):
    """Settings that cannot be used."""


@dataclass(frozen=True)
class ServeConfig:
    """Everything ``serve`` needs; each field is also a TOML key, an
    environment variable ``FINGERMOUSE_<FIELD>`` and a flag ``--<field>``.
    A field that is also a :class:`~services.tracker_worker.WorkerConfig`
    field is a setting of the worker, handed over under the same name and
    with the worker's default (:func:`worker_config`)."""

    source: str
    events: str = ""
    frames: str = ""
    init: str = "auto"
    mode: str = WorkerConfig.mode
    fast: bool = False
    loop: bool = False
    stream: str | None = None
    method: str = WorkerConfig.method
    samples: int = WorkerConfig.samples
    seed: int = WorkerConfig.seed
    heartbeat: float = WorkerConfig.heartbeat
    #: also how long serve waits for the worker after the clip ended
    idle_timeout: float = IDLE_TIMEOUT_S
    #: the worker waits up to this long for a first subscriber (0: no wait)
    wait_subscriber: float = WorkerConfig.wait_subscriber
    curve_secret: str | None = None
    curve_clients: str | None = None
    shutdown_timeout: float = 5.0
    #: how many times a dead worker (or source) is started again (0: never)
    restarts: int = 3
    #: keep a hot spare worker (imported, waiting) so that a restart takes
    #: milliseconds (costs the memory of one more idle Python process)
    spare: bool = True
    verbose: bool = False
    #: options of fingermouse.gestures.make_finger_mouse (TOML table [mouse],
    #: or FINGERMOUSE_MOUSE / --mouse as a JSON object)
    mouse: Mapping[str, Any] = field(default_factory=dict)


_BOOL = {"1": True, "true": True, "yes": True, "on": True,
         "0": False, "false": False, "no": False, "off": False, "": False}  # fmt: skip


def _convert(name: str, value: Any, origin: str) -> Any:
    """Coerce ``value`` (from TOML or an environment string) to the field's type."""
    default = {f.name: f for f in fields(ServeConfig)}[name]
    kind = default.type if isinstance(default.type, str) else str(default.type)
    try:
        if name == "mouse":
            value = json.loads(value) if isinstance(value, str) else value
            if not isinstance(value, dict):
                raise ValueError("expected an object of make_finger_mouse options")
            return dict(value)
        if kind == "bool":
            if isinstance(value, bool):
                return value
            return _BOOL[str(value).strip().lower()]
        if kind == "int":
            if isinstance(value, bool):
                raise ValueError("expected an integer")
            return int(value)
        if kind == "float":
            if isinstance(value, bool):
                raise ValueError("expected a number")
            return float(value)
        if not isinstance(value, str):
            raise ValueError("expected a string")
        return value
    except (KeyError, ValueError, TypeError) as exc:
        raise ConfigError(f"{origin}: bad value {value!r} for {name} ({exc})") from None


def load_config(
    flags: Mapping[str, Any],
    environ: Mapping[str, str] | None = None,
    toml_path: str | Path | None = None,
) -> ServeConfig:
    """Merge defaults < TOML < ``FINGERMOUSE_*`` environment < flags.

    Parameters
    ----------
    flags : mapping
        Flag values by field name; ``None`` means "not given".
    environ : mapping, optional
        Default ``os.environ``.
    toml_path : str or Path, optional
        TOML file (default: ``$FINGERMOUSE_CONFIG`` when set). Keys are the
        field names (``idle_timeout``, not ``idle-timeout``); ``[mouse]`` is
        a table.
    """
    env = os.environ if environ is None else environ
    names = [f.name for f in fields(ServeConfig)]
    values: dict[str, Any] = {}
    path = toml_path or env.get("FINGERMOUSE_CONFIG")
    if path:
        try:
            data = tomllib.loads(Path(path).read_text())
        except FileNotFoundError:
            raise ConfigError(f"{path}: no such config file") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML ({exc})") from None
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise ConfigError(f"{path}: unknown settings {unknown} (known: {names})")
        values.update({k: _convert(k, v, str(path)) for k, v in data.items()})
    for name in names:
        key = f"FINGERMOUSE_{name.upper()}"
        if key in env:
            values[name] = _convert(name, env[key], key)
    for name, value in flags.items():
        if value is not None and name in names:
            values[name] = _convert(name, value, f"--{name.replace('_', '-')}")
    if not values.get("source"):
        raise ConfigError("no source: give --source VIDEO|/dev/videoN (or FINGERMOUSE_SOURCE)")
    if values.get("mode", "newest") not in bus.FRAME_MODES:
        raise ConfigError(f"mode must be one of {bus.FRAME_MODES}, got {values['mode']!r}")
    return ServeConfig(**values)


def _check(cfg: ServeConfig) -> tuple[str, str]:
    """Fail before starting anything; returns (events, frames) endpoints."""
    from services.source import is_device
    from services.tracker_worker import WorkerError, load_auto_detector, resolve_init

    if not is_device(cfg.source) and not Path(cfg.source).is_file():
        raise ConfigError(f"{cfg.source}: no such video file")
    if is_device(cfg.source) and not Path(cfg.source).exists():
        raise ConfigError(f"{cfg.source}: no such video device (is the camera plugged in?)")
    try:
        if resolve_init(cfg.init) is None:
            load_auto_detector()
    except WorkerError as exc:
        raise ConfigError(str(exc)) from None
    events = cfg.events or bus.default_endpoint("events")
    frames = cfg.frames or bus.default_endpoint(f"frames-{os.getpid()}")
    curve = bus.load_curve_server(cfg.curve_secret, cfg.curve_clients) if cfg.curve_secret else None
    bus.check_bind(events, curve)
    bus.check_bind(frames, None)  # frames stay on this machine
    if frames.endswith(":*"):
        raise ConfigError(f"--frames {frames}: give a fixed port (both processes need it)")
    from services.tracker_worker import check_interval

    try:
        check_interval("heartbeat", cfg.heartbeat, 0.001)
        check_interval("shutdown_timeout", cfg.shutdown_timeout, 0.0)
    except WorkerError as exc:
        raise ConfigError(str(exc)) from None
    if cfg.restarts < 0:
        raise ConfigError(f"restarts must be >= 0, got {cfg.restarts}")
    # before starting anything: no user file under an ipc path, and no other
    # serve already on it (the second one refuses instead of taking over)
    bus.check_ipc_path(events)
    bus.check_ipc_path(frames)
    return events, frames


#: the settings serve hands to its worker: the fields the two configs share
#: (the endpoints are the resolved ones, see :func:`worker_config`)
WORKER_SETTINGS: tuple[str, ...] = tuple(
    f.name
    for f in fields(ServeConfig)
    if f.name in WorkerConfig.__dataclass_fields__ and f.name not in ("events", "frames")
)


def worker_config(cfg: ServeConfig, events: str, frames: str) -> WorkerConfig:
    """The worker's settings: every field of ``cfg`` the worker has, by the
    same name, with the resolved endpoints (an ``idle_timeout`` of 0 or less
    is the worker's None, "wait forever")."""
    shared = {name: getattr(cfg, name) for name in WORKER_SETTINGS}
    shared["idle_timeout"] = cfg.idle_timeout if cfg.idle_timeout > 0 else None
    return WorkerConfig(events=events, frames=frames, **shared)


def child_commands(cfg: ServeConfig, events: str, frames: str) -> tuple[list[str], list[str]]:
    """Command lines of the worker (its settings as one JSON object) and the source."""
    py = [sys.executable, "-m"]
    worker = [*py, "services.tracker_worker",
              "--config", config_to_json(worker_config(cfg, events, frames)),
              "--exit-with-parent"]  # fmt: skip
    source = [*py, "services.source", cfg.source, "--frames", frames, "--mode", cfg.mode,
              "--exit-with-parent"]  # fmt: skip
    if cfg.fast:
        source.append("--fast")
    if cfg.loop:
        source.append("--loop")
    if cfg.stream:
        source += ["--stream", cfg.stream]
    if cfg.verbose:
        worker.append("-v")
        source.append("-v")
    return worker, source


def stop_children(procs: list[subprocess.Popen[bytes]], timeout: float) -> None:
    """SIGTERM, wait, SIGKILL what is left, and reap everything."""
    for p in procs:
        if p.poll() is None:
            try:
                p.send_signal(signal.SIGTERM)
            except ProcessLookupError:  # ended between poll() and the signal
                pass
    deadline = time.monotonic() + timeout
    for p in procs:
        try:
            p.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _how(name: str, p: subprocess.Popen[bytes]) -> str:
    rc = p.returncode
    if rc is not None and rc < 0:
        try:
            sig = signal.Signals(-rc).name
        except ValueError:
            sig = f"signal {-rc}"
        return f"the {name} (pid {p.pid}) was killed by {sig}"
    return f"the {name} (pid {p.pid}) exited with code {rc}"


def _died(rc: int | None) -> bool:
    """A child's end that is a failure to restart from (not the end of a clip
    and not a configuration error): killed by a signal, or exit 1."""
    return rc is not None and (rc < 0 or rc == 1)


def _say(message: str) -> None:
    print(f"fingermouse serve: {message}", file=sys.stderr, flush=True)


def _remove_socket(endpoint: str) -> None:
    """Remove an ipc socket file left behind, never anything else."""
    if not endpoint.startswith("ipc://") or bus.is_abstract_ipc(endpoint):
        return
    path = endpoint[len("ipc://") :]
    try:
        if stat.S_ISSOCK(os.lstat(path).st_mode):
            os.unlink(path)
    except OSError:
        pass


def _exit_code(rc: int | None) -> int:
    """A child's return code as an exit status (killed by signal N: 128 + N)."""
    if rc is None:
        return 0
    return rc if rc >= 0 else 128 - rc


def serve(cfg: ServeConfig, stop: threading.Event | None = None) -> int:
    """Run both children until the clip ends, one fails, or ``stop`` is set."""
    stop = stop if stop is not None else threading.Event()
    events, frames = _check(cfg)
    worker_cmd, source_cmd = child_commands(cfg, events, frames)
    # a restarted worker: no warm-up (the kernels are in numba's cache by now),
    # so that its events resume within about a second
    restart_cmd = [
        *worker_cmd[: worker_cmd.index("--config") + 1],
        config_to_json(dataclasses.replace(worker_config(cfg, events, frames), warm_up=False)),
        *worker_cmd[worker_cmd.index("--config") + 2 :],
    ]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs: list[subprocess.Popen[bytes]] = []
    restarts = {"worker": 0, "source": 0}
    spare: subprocess.Popen[bytes] | None = None

    def new_spare() -> subprocess.Popen[bytes] | None:
        if not cfg.spare or restarts["worker"] >= cfg.restarts:
            return None
        return subprocess.Popen([*restart_cmd, "--standby"], env=env, stdin=subprocess.PIPE)

    def take_spare() -> subprocess.Popen[bytes]:
        nonlocal spare
        if spare is not None and spare.poll() is None and spare.stdin is not None:
            try:
                spare.stdin.write(b"go\n")
                spare.stdin.close()
                taken, spare = spare, None
                return taken
            except OSError:
                pass
        return subprocess.Popen(restart_cmd, env=env)

    try:
        worker = subprocess.Popen(worker_cmd, env=env)
        procs.append(worker)
        source = subprocess.Popen(source_cmd, env=env)
        procs.append(source)
        spare = new_spare()
        print(f"fingermouse serve: events on {events}", file=sys.stderr, flush=True)
        clip_ended_at: float | None = None
        while not stop.wait(0.05):
            src_rc, wrk_rc = source.poll(), worker.poll()
            if _died(wrk_rc) and src_rc is None and not stop.is_set():
                if restarts["worker"] < cfg.restarts:
                    restarts["worker"] += 1
                    _say(f"{_how('tracker worker', worker)}; restarting it "
                         f"({restarts['worker']} of {cfg.restarts})")  # fmt: skip
                    _remove_socket(events)  # its stale socket (a live one is refused)
                    worker = take_spare()
                    procs[0] = worker
                    spare = new_spare()
                    continue
                _say(f"{_how('tracker worker', worker)}; not restarting it again "
                     f"(--restarts {cfg.restarts}); stopping")  # fmt: skip
            if _died(src_rc) and wrk_rc is None and not stop.is_set():
                if restarts["source"] < cfg.restarts:
                    restarts["source"] += 1
                    _say(f"{_how('frame source', source)}; restarting it "
                         f"({restarts['source']} of {cfg.restarts})")  # fmt: skip
                    _remove_socket(frames)
                    source = subprocess.Popen(source_cmd, env=env)
                    procs[1] = source
                    continue
                _say(f"{_how('frame source', source)}; not restarting it again "
                     f"(--restarts {cfg.restarts}); stopping")  # fmt: skip
            if wrk_rc is not None:  # the worker ended (end of stream, failure): done
                stop_children(procs, cfg.shutdown_timeout)
                # a source still sending its end-of-stream when the worker has
                # finished is stopped here: that is no failure of it
                src_rc = source.returncode
                return _exit_code(wrk_rc) or (
                    0 if src_rc == -signal.SIGTERM else _exit_code(src_rc)
                )
            if src_rc:  # the source failed (it may not have sent its EOS): stop
                stop_children(procs, cfg.shutdown_timeout)
                return _exit_code(src_rc)
            if src_rc is not None:  # the clip ended: the worker follows its EOS
                if clip_ended_at is None:
                    clip_ended_at = time.monotonic()
                elif time.monotonic() - clip_ended_at > cfg.idle_timeout + cfg.shutdown_timeout:
                    print(
                        "fingermouse serve: the worker did not stop; terminating it",
                        file=sys.stderr,
                    )
                    stop_children(procs, cfg.shutdown_timeout)
                    return 1
        stop_children(procs, cfg.shutdown_timeout)  # asked to stop (SIGINT/SIGTERM)
        bad = [p.returncode for p in procs if p.returncode not in (0, -signal.SIGTERM)]
        return _exit_code(bad[0]) if bad else 0
    finally:
        if spare is not None:
            if spare.stdin is not None:
                try:
                    spare.stdin.close()  # EOF: the spare exits
                except OSError:
                    pass
            procs.append(spare)
        stop_children(procs, cfg.shutdown_timeout)
        _remove_socket(frames)  # only a socket: never a user's file


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    from fingermouse.params import METHODS  # (not the tracker: --help stays cheap)

    b = argparse.BooleanOptionalAction
    parser.add_argument("--source", metavar="VIDEO|/dev/videoN", help="video file or V4L2 device")
    parser.add_argument(
        "--events",
        metavar="ENDPOINT",
        help="events endpoint to bind (default ipc://<runtime dir>/events)",
    )
    parser.add_argument(
        "--frames",
        metavar="ENDPOINT",
        help="local frame endpoint between the processes (default: ipc)",
    )
    parser.add_argument("--init", metavar="auto|INIT.json", help="initial pose (default auto)")
    parser.add_argument(
        "--mode",
        choices=bus.FRAME_MODES,
        default=None,
        help="newest (default): track the newest frame, drop the rest; "
        "lossless: the source waits for the tracker",
    )
    parser.add_argument("--fast", action=b, default=None, help="files: no real-time pacing")
    parser.add_argument("--loop", action=b, default=None, help="files: loop forever")
    parser.add_argument("--stream", help="stream id (default: file stem / device name)")
    parser.add_argument("--method", choices=METHODS, default=None)
    parser.add_argument("--samples", type=int, default=None)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--heartbeat", type=float, default=None, metavar="S")
    parser.add_argument("--idle-timeout", type=float, default=None, metavar="S")
    parser.add_argument(
        "--wait-subscriber",
        type=float,
        default=None,
        metavar="S",
        help="start tracking only when a subscriber is there (up to S s)",
    )
    parser.add_argument(
        "--curve-secret",
        metavar="SERVER.key_secret",
        help="CURVE secret certificate (required to bind a non-local address)",
    )
    parser.add_argument(
        "--curve-clients", metavar="DIR", help="directory of allowed client public certificates"
    )
    parser.add_argument("--mouse", metavar="JSON", help="make_finger_mouse options (JSON object)")
    parser.add_argument(
        "--spare",
        action=b,
        default=None,
        help="keep a hot spare worker for fast restarts (default: yes)",
    )
    parser.add_argument(
        "--restarts",
        type=int,
        default=None,
        metavar="N",
        help="start a dead worker or source again up to N times each (default 3)",
    )
    parser.add_argument("--config", metavar="FILE.toml", help="settings file")
    parser.add_argument("-v", "--verbose", action=b, default=None)


def run_cli(args: argparse.Namespace) -> int:
    flags = {k: v for k, v in vars(args).items() if not k.startswith("_") and k != "command"}
    try:
        cfg = load_config(flags, toml_path=flags.pop("config", None))
    except ConfigError as exc:
        print(f"fingermouse serve: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return serve(cfg, stop)
    except (ConfigError, bus.BusError) as exc:
        print(f"fingermouse serve: {exc}", file=sys.stderr)
        return 2
    finally:
        for s, h in old.items():
            signal.signal(s, h)

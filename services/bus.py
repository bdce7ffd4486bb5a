"""The bus: endpoints, socket set-up, framing, and the local-only / CURVE rule.

Everything that knows how a message is laid out on a ZeroMQ socket lives
here, so the processes (``source``, ``tracker_worker``) and the client stay
short loops. ``docs/protocol.md`` describes the same thing for other
languages.

Frame socket (source binds, worker connects)::

    [b"frame", FrameHeader JSON, pixel buffer]      # buffer sent zero-copy
    [b"eos",   EndOfStream JSON]

Events socket (worker binds PUB, subscribers connect SUB)::

    [topic, event JSON]        # topic in schemas.EVENT_TOPICS
"""

from __future__ import annotations

import ipaddress
import os
import re
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import zmq
import zmq.auth

from services import schemas

__all__ = [
    "FRAME_MODES",
    "TOPIC_EOS",
    "TOPIC_FRAME",
    "BusError",
    "CurveServer",
    "Frame",
    "default_endpoint",
    "decode_event_message",
    "decode_frame_message",
    "encode_event",
    "is_local_endpoint",
    "load_curve_server",
    "drain_subscriptions",
    "make_event_publisher",
    "make_frame_receiver",
    "make_frame_sender",
    "runtime_dir",
    "send_end_of_stream",
    "send_event",
    "send_frame",
]

#: topic (first part) of a frame message
TOPIC_FRAME = b"frame"
#: topic of the end-of-stream marker on the frame socket
TOPIC_EOS = b"eos"

#: ``newest``: XPUB → SUB, the source never blocks, frames may be dropped and
#: the worker always tracks the newest one. ``lossless``: PUSH → PULL, the
#: source blocks while the worker is busy; no frame is ever dropped.
FRAME_MODES = ("newest", "lossless")
FrameMode = Literal["newest", "lossless"]

#: high-water marks (messages) of the frame sockets: a couple of frames, so
#: that a slow tracker never makes anybody's memory grow
FRAME_SNDHWM = 2
FRAME_RCVHWM = 2
#: high-water mark of the events PUB per subscriber (small JSON messages);
#: a subscriber that falls this far behind loses events, the worker never waits
EVENTS_SNDHWM = 1000
#: a subscriber retries a failed connect every 100 ms, backing off to 500 ms
#: (longer gaps would lose the first events of a worker that starts late)
RECONNECT_IVL_MS = 100
RECONNECT_IVL_MAX_MS = 500


class BusError(RuntimeError):
    """An endpoint or key configuration that cannot be used."""


# ---------------------------------------------------------------------------
# endpoints
# ---------------------------------------------------------------------------

#: longest ipc path libzmq accepts on Linux (sizeof(sun_path) - 1)
_IPC_MAX = 107


def runtime_dir() -> Path:
    """Directory for ipc:// sockets, created with mode 0700:
    ``$FINGERMOUSE_RUNTIME_DIR``, else ``$XDG_RUNTIME_DIR/fingermouse``, else
    ``<tmp>/fingermouse-<uid>``."""
    explicit = os.environ.get("FINGERMOUSE_RUNTIME_DIR")
    base = os.environ.get("XDG_RUNTIME_DIR")
    if explicit:
        path = Path(explicit)
    elif base and Path(base).is_dir():
        path = Path(base) / "fingermouse"
    else:
        path = Path(tempfile.gettempdir()) / f"fingermouse-{os.getuid()}"
    path.mkdir(mode=0o700, parents=True, exist_ok=True)
    return path


def default_endpoint(name: str) -> str:
    """``ipc://<runtime_dir>/<name>``, e.g. ``default_endpoint("events")``."""
    endpoint = f"ipc://{runtime_dir() / name}"
    if len(endpoint) - len("ipc://") > _IPC_MAX:
        raise BusError(f"ipc path too long for the OS ({endpoint}); set FINGERMOUSE_RUNTIME_DIR")
    return endpoint


_TCP = re.compile(r"^tcp://(?P<host>\[[^\]]*\]|[^:]*):(?P<port>\*|\d+)$")


def is_local_endpoint(endpoint: str) -> bool:
    """True when binding ``endpoint`` listens on this machine only.

    ``ipc://`` and ``inproc://`` are local; ``tcp://`` is local for a
    loopback address (127.0.0.0/8, ::1) or ``localhost``. Wildcards
    (``*``, ``0.0.0.0``), interface names and any other address are not.
    """
    if endpoint.startswith(("ipc://", "inproc://")):
        return True
    m = _TCP.match(endpoint)
    if m is None:
        return False
    host = m.group("host").strip("[]")
    if host in ("localhost", "lo"):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _check_endpoint(endpoint: str) -> None:
    if not endpoint.startswith(("ipc://", "inproc://", "tcp://")):
        raise BusError(f"unsupported endpoint {endpoint!r} (use ipc://PATH or tcp://HOST:PORT)")
    if endpoint.startswith("tcp://") and _TCP.match(endpoint) is None:
        raise BusError(f"bad tcp endpoint {endpoint!r} (expected tcp://HOST:PORT)")


# ---------------------------------------------------------------------------
# CURVE
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class CurveServer:
    """A server's CURVE key pair (Z85 bytes) and, optionally, allowed clients.

    ``clients_dir`` holds the public certificates (``zmq.auth`` format) of the
    clients allowed to connect; without it any client that knows the server's
    public key may connect (traffic is still encrypted).
    """

    public_key: bytes
    secret_key: bytes
    clients_dir: Path | None = None


def load_curve_server(
    secret_key_file: str | Path, clients_dir: str | Path | None = None
) -> CurveServer:
    """Read a ``zmq.auth`` secret certificate (``*.key_secret``).

    Create one with ``python -c "import zmq.auth; zmq.auth.create_certificates('.', 'server')"``.
    """
    path = Path(secret_key_file)
    if not path.is_file():
        raise BusError(f"{path}: no such CURVE secret key file")
    try:
        public, secret = zmq.auth.load_certificate(path)
    except (ValueError, OSError) as exc:
        raise BusError(f"{path}: not a zmq.auth certificate ({exc})") from None
    if secret is None:
        raise BusError(f"{path}: holds no secret key (pass the .key_secret file)")
    cdir = Path(clients_dir) if clients_dir is not None else None
    if cdir is not None and not cdir.is_dir():
        raise BusError(f"{cdir}: no such directory of client certificates")
    return CurveServer(public, secret, cdir)


def load_public_key(path: str | Path) -> bytes:
    """The public key (Z85) of a ``zmq.auth`` certificate file."""
    try:
        public, _ = zmq.auth.load_certificate(Path(path))
    except (ValueError, OSError) as exc:
        raise BusError(f"{path}: not a zmq.auth certificate ({exc})") from None
    return public


def load_key_pair(secret_key_file: str | Path) -> tuple[bytes, bytes]:
    """``(public, secret)`` of a ``zmq.auth`` secret certificate (a client's)."""
    curve = load_curve_server(secret_key_file)
    return curve.public_key, curve.secret_key


def apply_curve_server(sock: zmq.Socket[Any], curve: CurveServer) -> None:
    """Make ``sock`` a CURVE server (before bind)."""
    sock.curve_secretkey = curve.secret_key
    sock.curve_publickey = curve.public_key
    sock.curve_server = True


def apply_curve_client(
    sock: zmq.Socket[Any],
    server_public_key: bytes,
    client_keys: tuple[bytes, bytes] | None = None,
) -> None:
    """Make ``sock`` a CURVE client of a server (before connect); without
    ``client_keys`` (public, secret) an ephemeral pair is generated."""
    public, secret = client_keys if client_keys is not None else zmq.curve_keypair()
    sock.curve_serverkey = server_public_key
    sock.curve_publickey = public
    sock.curve_secretkey = secret


def check_bind(endpoint: str, curve: CurveServer | None) -> None:
    """Refuse a non-local bind without CURVE keys (DESIGN.md)."""
    _check_endpoint(endpoint)
    if not is_local_endpoint(endpoint) and curve is None:
        raise BusError(
            f"refusing to listen on non-local {endpoint}: give CURVE keys "
            "(--curve-secret SERVER.key_secret) or bind ipc:// or tcp://127.0.0.1"
        )


def _bind(sock: zmq.Socket[Any], endpoint: str, curve: CurveServer | None) -> str:
    check_bind(endpoint, curve)
    if curve is not None:
        apply_curve_server(sock, curve)
    if endpoint.startswith("ipc://"):
        Path(endpoint[len("ipc://") :]).parent.mkdir(parents=True, exist_ok=True)
    try:
        sock.bind(endpoint)
    except zmq.ZMQError as exc:
        raise BusError(f"cannot bind {endpoint}: {exc}") from None
    last = sock.last_endpoint
    return last.decode() if isinstance(last, bytes) else str(last)


# ---------------------------------------------------------------------------
# sockets
# ---------------------------------------------------------------------------


def make_frame_sender(
    ctx: zmq.Context[Any], endpoint: str, mode: FrameMode, curve: CurveServer | None = None
) -> tuple[zmq.Socket[Any], str]:
    """The source's frame socket, bound; returns ``(socket, bound endpoint)``.

    ``newest``: XPUB with SNDHWM 2 (drops for a slow worker, never blocks;
    XPUB lets the source see when the first worker has subscribed).
    ``lossless``: PUSH with SNDHWM 1 (a send waits for the worker).
    """
    sock = ctx.socket(zmq.XPUB if mode == "newest" else zmq.PUSH)
    sock.linger = 0
    sock.sndhwm = FRAME_SNDHWM if mode == "newest" else 1
    try:
        return sock, _bind(sock, endpoint, curve)
    except BaseException:
        sock.close()
        raise


def make_frame_receiver(
    ctx: zmq.Context[Any],
    endpoint: str,
    mode: FrameMode,
    server_public_key: bytes | None = None,
) -> zmq.Socket[Any]:
    """The worker's frame socket, connected: SUB (``newest``) or PULL
    (``lossless``), RCVHWM 2 / 1."""
    _check_endpoint(endpoint)
    sock: zmq.Socket[Any] = ctx.socket(zmq.SUB if mode == "newest" else zmq.PULL)
    sock.linger = 0
    sock.rcvhwm = FRAME_RCVHWM if mode == "newest" else 1
    if server_public_key is not None:
        apply_curve_client(sock, server_public_key)
    if mode == "newest":
        sock.setsockopt(zmq.SUBSCRIBE, TOPIC_FRAME)
        sock.setsockopt(zmq.SUBSCRIBE, TOPIC_EOS)
    sock.connect(endpoint)
    return sock


def make_event_publisher(
    ctx: zmq.Context[Any],
    endpoint: str,
    curve: CurveServer | None = None,
    hwm: int = EVENTS_SNDHWM,
) -> tuple[zmq.Socket[Any], str]:
    """The worker's events socket, bound; returns ``(socket, bound endpoint)``.

    An XPUB: to subscribers exactly a PUB, and it lets the worker see
    subscriptions arrive (``--wait-subscriber``); read them with
    :func:`drain_subscriptions`. ``hwm`` messages are queued per subscriber;
    beyond that the socket drops that subscriber's messages (it never blocks
    the worker)."""
    sock = ctx.socket(zmq.XPUB)
    sock.linger = 0
    sock.sndhwm = hwm
    try:
        return sock, _bind(sock, endpoint, curve)
    except BaseException:
        sock.close()
        raise


def drain_subscriptions(sock: zmq.Socket[Any]) -> int:
    """Read the pending (un)subscription messages of an XPUB; the number of
    subscriptions (not unsubscriptions) among them."""
    n = 0
    while True:
        try:
            msg = sock.recv(zmq.NOBLOCK)
        except zmq.Again:
            return n
        n += msg[:1] == b"\x01"


def make_event_subscriber(
    ctx: zmq.Context[Any],
    endpoint: str,
    topics: Sequence[str],
    server_public_key: bytes | None = None,
    rcvhwm: int = EVENTS_SNDHWM,
    client_keys: tuple[bytes, bytes] | None = None,
) -> zmq.Socket[Any]:
    """A SUB on the events endpoint, subscribed to ``topics`` (prefix match);
    a CURVE client when ``server_public_key`` is given (with ``client_keys``
    (public, secret), or an ephemeral pair)."""
    _check_endpoint(endpoint)
    sock: zmq.Socket[Any] = ctx.socket(zmq.SUB)
    sock.linger = 0
    sock.rcvhwm = rcvhwm
    sock.reconnect_ivl = RECONNECT_IVL_MS
    sock.reconnect_ivl_max = RECONNECT_IVL_MAX_MS
    if server_public_key is not None:
        apply_curve_client(sock, server_public_key, client_keys)
    for topic in topics:
        sock.setsockopt(zmq.SUBSCRIBE, topic.encode())
    sock.connect(endpoint)
    return sock


# ---------------------------------------------------------------------------
# framing
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Frame:
    """A decoded frame message: its header and a read-only view of the pixels
    ``(height, width, channels)`` (no copy of the received buffer)."""

    header: schemas.FrameHeader
    pixels: np.ndarray


Part = bytes | zmq.Frame | memoryview


def _bytes(part: Part) -> bytes:
    if isinstance(part, zmq.Frame):
        return part.bytes
    return bytes(part)


def _buffer(part: Part) -> memoryview:
    if isinstance(part, zmq.Frame):
        return part.buffer
    return memoryview(part)


def send_frame(
    sock: zmq.Socket[Any], header: schemas.FrameHeader, pixels: np.ndarray, flags: int = 0
) -> None:
    """Send ``[b"frame", header, pixels]``; the pixels go zero-copy.

    ``pixels`` must be C-contiguous and match the header, and must not be
    modified afterwards (libzmq may still be reading it).
    """
    if not pixels.flags.c_contiguous:
        raise ValueError("pixels must be C-contiguous")
    header.check_buffer(pixels.nbytes)
    sock.send_multipart([TOPIC_FRAME, header.to_bytes(), pixels.data], flags=flags, copy=False)


def send_end_of_stream(sock: zmq.Socket[Any], eos: schemas.EndOfStream, flags: int = 0) -> None:
    """Send ``[b"eos", EndOfStream JSON]``."""
    sock.send_multipart([TOPIC_EOS, eos.to_bytes()], flags=flags)


def decode_frame_message(parts: Sequence[Part]) -> Frame | schemas.EndOfStream:
    """Decode a frame-socket message.

    Raises
    ------
    schemas.SchemaError
        Wrong number of parts, unknown topic, bad header, or a buffer whose
        size does not match the header.
    """
    if not parts:
        raise schemas.SchemaError("empty message")
    topic = _bytes(parts[0])
    if topic == TOPIC_EOS:
        if len(parts) != 2:
            raise schemas.SchemaError(f"eos message has {len(parts)} parts, expected 2")
        return schemas.decode_end_of_stream(_bytes(parts[1]))
    if topic != TOPIC_FRAME:
        raise schemas.SchemaError(
            f"unknown frame-socket topic {topic[:40]!r} (expected b'frame' or b'eos')"
        )
    if len(parts) != 3:
        raise schemas.SchemaError(f"frame message has {len(parts)} parts, expected 3")
    buf = _buffer(parts[2])
    header = schemas.decode_frame_header(_bytes(parts[1]), buf.nbytes)
    pixels = np.frombuffer(buf, dtype=header.dtype).reshape(header.shape)
    return Frame(header, pixels)


def encode_event(event: schemas.BusEvent) -> list[bytes]:
    """``[topic, JSON]`` of an event; the topic is the event's ``type``."""
    return [event.type.encode(), event.to_bytes()]


def send_event(sock: zmq.Socket[Any], event: schemas.BusEvent) -> None:
    """Publish an event; never blocks (a PUB drops for slow subscribers)."""
    sock.send_multipart(encode_event(event), flags=zmq.NOBLOCK)


def decode_event_message(parts: Sequence[Part]) -> schemas.BusEvent:
    """Decode ``[topic, JSON]``; :class:`schemas.SchemaError` on any failure."""
    if len(parts) != 2:
        raise schemas.SchemaError(f"event message has {len(parts)} parts, expected 2")
    return schemas.decode_event(_bytes(parts[0]), _bytes(parts[1]))


def drain(sock: zmq.Socket[Any], limit: int = 64) -> list[list[zmq.Frame]]:
    """Every message already queued on ``sock`` (at most ``limit``), oldest
    first, without waiting."""
    out: list[list[zmq.Frame]] = []
    while len(out) < limit:
        try:
            out.append(sock.recv_multipart(flags=zmq.NOBLOCK, copy=False))
        except zmq.Again:
            break
    return out

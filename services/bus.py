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

import contextlib
import errno
import ipaddress
import os
import re
import socket
import stat
import tempfile
import time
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
    "check_ipc_path",
    "check_private_dir",
    "is_abstract_ipc",
    "is_local_endpoint",
    "limit_inbound",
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
#: largest message part a frame receiver accepts (ZMQ_MAXMSGSIZE), bytes: a
#: 4K BGR frame is 24.9 MB. A peer sending more is disconnected by libzmq
#: before anything is allocated for it.
MAX_FRAME_BYTES = 1 << 25
#: largest message part an events subscriber accepts (ZMQ_MAXMSGSIZE): the
#: JSON limit of the schemas (events are a few hundred bytes)
MAX_EVENT_BYTES = schemas.MAX_JSON_BYTES
#: largest (un)subscription message an XPUB accepts (ZMQ_MAXMSGSIZE); topics
#: are a few bytes (the limit also covers the CURVE handshake's INITIATE, a few
#: hundred bytes). Without it a 4 MB SUBSCRIBE cost the worker +230 MB.
MAX_SUBSCRIPTION_BYTES = 4096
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


def check_private_dir(path: Path) -> Path:
    """Raise :class:`BusError` unless ``path`` is a real directory (not a
    symlink) owned by this user with no permission for group or others (0700).

    Another local user who created the directory first (or a symlink to one
    of theirs) could otherwise replace the sockets in it and read or inject
    events."""
    try:
        st = os.lstat(path)
    except OSError as exc:
        raise BusError(f"runtime directory {path}: {exc.strerror or exc}") from None
    if stat.S_ISLNK(st.st_mode) or not stat.S_ISDIR(st.st_mode):
        raise BusError(
            f"runtime directory {path} is not a directory (a symlink or a file); refusing to "
            "use it: remove it or set FINGERMOUSE_RUNTIME_DIR to a private directory"
        )
    if st.st_uid != os.getuid():
        raise BusError(
            f"runtime directory {path} belongs to uid {st.st_uid}, not to this user "
            f"(uid {os.getuid()}); refusing to use it (another user may have created it): "
            "set XDG_RUNTIME_DIR or FINGERMOUSE_RUNTIME_DIR to a private directory"
        )
    if st.st_mode & 0o077:
        raise BusError(
            f"runtime directory {path} has mode {stat.S_IMODE(st.st_mode):04o}; it must be 0700 "
            f"(chmod 700 {path}) so that no other user can reach the sockets in it"
        )
    return path


def runtime_dir() -> Path:
    """Directory for ipc:// sockets, created with mode 0700:
    ``$FINGERMOUSE_RUNTIME_DIR``, else ``$XDG_RUNTIME_DIR/fingermouse``, else
    ``<tmp>/fingermouse-<uid>``.

    Whichever it is, it must be a directory owned by this user with mode 0700
    (:func:`check_private_dir`); :class:`BusError` otherwise."""
    explicit = os.environ.get("FINGERMOUSE_RUNTIME_DIR")
    base = os.environ.get("XDG_RUNTIME_DIR")
    if explicit:
        path = Path(explicit)
    elif base and Path(base).is_dir():
        path = Path(base) / "fingermouse"
    else:
        path = Path(tempfile.gettempdir()) / f"fingermouse-{os.getuid()}"
    if explicit:
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    try:
        path.mkdir(mode=0o700)  # exactly 0700 whatever the umask: see below
        os.chmod(path, 0o700)
    except FileExistsError:
        pass
    except OSError as exc:
        raise BusError(f"cannot create runtime directory {path}: {exc.strerror or exc}") from None
    return check_private_dir(path)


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
    (An abstract ``ipc://@name`` is local too, but has no permissions at
    all: :func:`check_bind` refuses it unless asked for, see
    :data:`ALLOW_ABSTRACT_ENV`.)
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


#: set to 1 to allow binding an abstract ``ipc://@name`` socket (Linux), which
#: has no file permissions: any local user can connect to it
ALLOW_ABSTRACT_ENV = "FINGERMOUSE_ALLOW_ABSTRACT_IPC"


def is_abstract_ipc(endpoint: str) -> bool:
    """True for ``ipc://@name`` (a Linux abstract socket: no permissions)."""
    return endpoint.startswith("ipc://@")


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


def check_bind(
    endpoint: str, curve: CurveServer | None, allow_abstract: bool | None = None
) -> None:
    """Refuse a non-local bind without CURVE keys (DESIGN.md), and an abstract
    ``ipc://@name`` unless ``allow_abstract`` (default: the environment
    variable :data:`ALLOW_ABSTRACT_ENV` set to 1) or CURVE keys are given."""
    _check_endpoint(endpoint)
    if not is_local_endpoint(endpoint) and curve is None:
        raise BusError(
            f"refusing to listen on non-local {endpoint}: give CURVE keys "
            "(--curve-secret SERVER.key_secret) or bind ipc:// or tcp://127.0.0.1"
        )
    if allow_abstract is None:
        allow_abstract = os.environ.get(ALLOW_ABSTRACT_ENV, "") == "1"
    if is_abstract_ipc(endpoint) and curve is None and not allow_abstract:
        raise BusError(
            f"refusing to listen on {endpoint}: an abstract ipc socket has no permissions, "
            "so any local user could connect; use an ipc path (the default) or set "
            f"{ALLOW_ABSTRACT_ENV}=1 to allow it"
        )


def _socket_in_use(path: str) -> bool:
    """True when a process accepts connections on the unix socket ``path``."""
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    probe.settimeout(1.0)
    try:
        probe.connect(path)
    except OSError as exc:
        if exc.errno in (errno.ECONNREFUSED, errno.ENOENT):
            return False
        return True  # EACCES, a timeout, ...: somebody else's or busy; do not take it
    finally:
        probe.close()
    return True


def check_ipc_path(endpoint: str) -> None:
    """Before binding ``ipc://PATH``: refuse when ``PATH`` exists and is not a
    socket (libzmq would delete it: a user's file), and when another process
    is listening on it (a second ``serve`` must not take over the first's
    endpoint); a stale socket left by a killed process is fine (libzmq
    replaces it)."""
    if not endpoint.startswith("ipc://") or is_abstract_ipc(endpoint):
        return
    path = endpoint[len("ipc://") :]
    if path == "*":
        return
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise BusError(f"cannot bind {endpoint}: {exc.strerror or exc}") from None
    if not stat.S_ISSOCK(st.st_mode):
        raise BusError(
            f"refusing to bind {endpoint}: {path} exists and is not a socket "
            "(binding would delete it); choose another path"
        )
    # a socket this process (or a process just killed) is closing may take a
    # moment to stop accepting: look again before calling it taken
    in_use = _socket_in_use(path)
    for _ in range(3):
        if not in_use:
            break
        time.sleep(0.1)
        in_use = _socket_in_use(path)
    if in_use:
        raise BusError(
            f"cannot bind {endpoint}: another process is already listening there "
            "(is another fingermouse serve running?)"
        )


#: mode of every ipc socket file, whatever the umask (owner read/write only)
IPC_SOCKET_MODE = 0o600


@contextlib.contextmanager
def _umask(mask: int) -> Any:
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


def _bind(
    sock: zmq.Socket[Any],
    endpoint: str,
    curve: CurveServer | None,
    allow_abstract: bool | None = None,
) -> str:
    check_bind(endpoint, curve, allow_abstract)
    if curve is not None:
        apply_curve_server(sock, curve)
    ipc_path = endpoint.startswith("ipc://") and not is_abstract_ipc(endpoint)
    if ipc_path:
        Path(endpoint[len("ipc://") :]).parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        check_ipc_path(endpoint)
    try:
        if ipc_path:
            # libzmq creates the socket file with the process's umask: 0600 from
            # the start (no moment where another user could connect), and chmod
            # after in case the file system ignores the umask
            with _umask(0o177):
                sock.bind(endpoint)
        else:
            sock.bind(endpoint)
    except zmq.ZMQError as exc:
        raise BusError(f"cannot bind {endpoint}: {exc}") from None
    last = sock.last_endpoint
    bound = last.decode() if isinstance(last, bytes) else str(last)
    if ipc_path:
        try:
            os.chmod(bound[len("ipc://") :], IPC_SOCKET_MODE)
        except OSError as exc:
            sock.unbind(bound)
            raise BusError(f"cannot restrict {bound} to this user: {exc}") from None
    return bound


def limit_inbound(sock: zmq.Socket[Any], max_bytes: int) -> None:
    """ZMQ_MAXMSGSIZE: a peer that sends a message part larger than
    ``max_bytes`` is disconnected by libzmq before anything is allocated for
    the message."""
    sock.setsockopt(zmq.MAXMSGSIZE, int(max_bytes))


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
    limit_inbound(sock, MAX_SUBSCRIPTION_BYTES)  # XPUB: subscriptions; PUSH: nothing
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
    max_bytes: int = MAX_FRAME_BYTES,
) -> zmq.Socket[Any]:
    """The worker's frame socket, connected: SUB (``newest``) or PULL
    (``lossless``), RCVHWM 2 / 1, message parts of at most ``max_bytes``
    (:data:`MAX_FRAME_BYTES`; a larger one disconnects the sender)."""
    _check_endpoint(endpoint)
    sock: zmq.Socket[Any] = ctx.socket(zmq.SUB if mode == "newest" else zmq.PULL)
    sock.linger = 0
    sock.rcvhwm = FRAME_RCVHWM if mode == "newest" else 1
    limit_inbound(sock, max_bytes)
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
    # a subscription is a topic of a few bytes; a huge one would be kept in the
    # XPUB's trie (and copied again on unsubscribe) for as long as it lives
    limit_inbound(sock, MAX_SUBSCRIPTION_BYTES)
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
    limit_inbound(sock, MAX_EVENT_BYTES)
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

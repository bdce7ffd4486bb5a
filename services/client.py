"""Typed client of the finger-mouse events bus (``fingermouse serve``).

::

    from services.client import Subscriber

    with Subscriber("ipc:///run/user/1000/fingermouse/events", topics=["gesture"]) as sub:
        for event in sub:                       # schemas.GestureEvent, ...
            if event.type == "gesture" and event.kind == "click":
                print("click at", event.x, event.y)

    async with Subscriber(endpoint) as sub:     # zmq.asyncio underneath
        async for event in sub:
            ...

Events are the pydantic models of :mod:`services.schemas` (``event.type`` is
the topic: ``finger``, ``cursor``, ``gesture``, ``tracking``, ``status``,
``error``). The subscriber reconnects by itself: ZeroMQ re-establishes a
dropped connection, and when no message at all (not even the worker's
once-a-second ``status`` heartbeat, which is always subscribed to) arrives for
``heartbeat_timeout`` seconds the socket is closed and opened again, with an
exponential back-off, so a half-open connection or a restarted worker is
picked up. This module is the client side of ``docs/protocol.md``; it does
no tracking.
"""

from __future__ import annotations

import logging
import time
from collections.abc import AsyncIterator, Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import zmq
import zmq.asyncio

from services import bus
from services.schemas import EVENT_TOPICS, BusEvent, SchemaError

__all__ = ["DEFAULT_TOPICS", "Subscriber"]

log = logging.getLogger("fingermouse.client")

#: every event topic
DEFAULT_TOPICS: tuple[str, ...] = EVENT_TOPICS


class Subscriber:
    """Subscribe to the worker's events; iterate (or ``async for``) over them.

    Parameters
    ----------
    endpoint : str
        The events endpoint (``ipc://...`` or ``tcp://HOST:PORT``).
    topics : sequence of str
        Topics to yield (ZeroMQ prefix match; ``""`` means all). ``status``
        heartbeats are always received for liveness but only yielded when
        asked for.
    heartbeat_timeout : float
        Seconds without any message after which the socket is re-opened.
    idle_timeout : float or None
        Iteration stops after this many seconds without a yielded event
        (None: never).
    until_end : bool
        Iteration stops after the worker's final ``status`` (state ``ended``).
    server_key : bytes, str or Path, optional
        The server's CURVE public key (Z85) or its ``zmq.auth`` certificate
        file, for an endpoint that uses CURVE.
    client_secret : str or Path, optional
        This client's ``zmq.auth`` secret certificate, for a server that only
        admits known clients (``--curve-clients``); default: an ephemeral
        key pair.
    strict : bool
        Raise :class:`services.schemas.SchemaError` on a malformed message
        instead of logging and skipping it.
    rcvhwm : int
        Receive high-water mark (messages); a client that falls further
        behind loses events (the worker never waits for it).
    context : zmq.Context, optional
        Default: a new one, terminated by :meth:`close`.

    Attributes
    ----------
    reconnects : int
        How many times the socket was re-opened after a heartbeat timeout.
    invalid : int
        Malformed messages skipped.
    """

    def __init__(
        self,
        endpoint: str,
        topics: Sequence[str] = DEFAULT_TOPICS,
        *,
        heartbeat_timeout: float = 3.0,
        idle_timeout: float | None = None,
        until_end: bool = False,
        server_key: bytes | str | Path | None = None,
        client_secret: str | Path | None = None,
        strict: bool = False,
        rcvhwm: int = bus.EVENTS_SNDHWM,
        max_backoff: float = 5.0,
        context: zmq.Context[Any] | None = None,
    ) -> None:
        if isinstance(topics, str):
            topics = [topics]
        self.endpoint = endpoint
        self.topics = tuple(topics)
        self._all = not self.topics or "" in self.topics
        self.heartbeat_timeout = float(heartbeat_timeout)
        self.idle_timeout = idle_timeout
        self.until_end = until_end
        self.strict = strict
        self.rcvhwm = rcvhwm
        self.max_backoff = max_backoff
        # a Path is always a certificate file (a missing one is a BusError); a
        # str is one when such a file exists, else the Z85 key itself
        if isinstance(server_key, Path) or (
            isinstance(server_key, str) and Path(server_key).is_file()
        ):
            server_key = bus.load_public_key(server_key)
        elif isinstance(server_key, str):
            server_key = server_key.encode()
        self.server_key: bytes | None = server_key
        self.client_keys = bus.load_key_pair(client_secret) if client_secret else None
        self._own_context = context is None
        self.context: zmq.Context[Any] = context if context is not None else zmq.Context()
        self._sock: zmq.Socket[Any] | None = None
        self._asock: zmq.asyncio.Socket | None = None
        self._actx: zmq.asyncio.Context | None = None
        self.reconnects = 0
        self.invalid = 0
        self.ended = False
        self._last_message = time.monotonic()
        self._heard = False
        self._backoff = 0.1
        self._closed = False

    # -- common --------------------------------------------------------------

    def _subscriptions(self) -> list[str]:
        if self._all:
            return [""]
        return sorted(set(self.topics) | {"status"})

    def _wanted(self, event: BusEvent) -> bool:
        return self._all or any(event.type.startswith(t) for t in self.topics)

    def _decode(self, parts: Sequence[bytes]) -> BusEvent | None:
        self._heard = True
        self._last_message = time.monotonic()
        self._backoff = 0.1
        try:
            event = bus.decode_event_message(parts)
        except SchemaError as exc:
            if self.strict:
                raise
            self.invalid += 1
            # a flood of bad messages must not become a flood of log lines
            if self.invalid <= 10 or self.invalid % 1000 == 0:
                log.warning("skipping a malformed event (%d so far): %s", self.invalid, exc)
            return None
        if event.type == "status" and event.state == "ended":
            self.ended = True
        return event if self._wanted(event) else None

    def _stale(self) -> bool:
        """True when a connection that delivered messages has gone silent
        (before the first message ZeroMQ itself keeps retrying the connect)."""
        return self._heard and time.monotonic() - self._last_message > self.heartbeat_timeout

    def _note_reconnect(self) -> None:
        self.reconnects += 1
        log.info("no message for %.1f s; reconnecting to %s", self.heartbeat_timeout, self.endpoint)
        self._last_message = time.monotonic()
        self._heard = False  # the new socket: ZeroMQ retries until a message comes
        self._backoff = min(self._backoff * 2, self.max_backoff)

    @property
    def connected(self) -> bool:
        """True when a message arrived within the last ``heartbeat_timeout``."""
        return self._heard and not self._stale()

    # -- blocking ----------------------------------------------------------------

    def _socket(self) -> zmq.Socket[Any]:
        if self._closed:
            raise RuntimeError("subscriber is closed")
        if self._sock is None:
            self._sock = bus.make_event_subscriber(
                self.context,
                self.endpoint,
                self._subscriptions(),
                self.server_key,
                self.rcvhwm,
                self.client_keys,
            )
        return self._sock

    def recv(self, timeout: float | None = None) -> BusEvent | None:
        """The next wanted event, or None after ``timeout`` seconds (None: wait)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            sock = self._socket()
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return None
            step = self.heartbeat_timeout if left is None else min(left, self.heartbeat_timeout)
            if sock.poll(max(1, int(step * 1000)), zmq.POLLIN):
                event = self._decode(sock.recv_multipart())
                if event is not None:
                    return event
                if self.ended and self.until_end:
                    return None
            elif self._stale():
                sock.close(linger=0)
                self._sock = None
                time.sleep(self._backoff)
                self._note_reconnect()

    def __iter__(self) -> Iterator[BusEvent]:
        while not (self.until_end and self.ended):
            event = self.recv(self.idle_timeout)
            if event is None:
                return
            yield event

    # -- asyncio ---------------------------------------------------------------

    def _async_socket(self) -> zmq.asyncio.Socket:
        if self._closed:
            raise RuntimeError("subscriber is closed")
        if self._actx is None:
            self._actx = zmq.asyncio.Context.shadow(self.context.underlying)
        if self._asock is None:
            sock = self._actx.socket(zmq.SUB)
            sock.linger = 0
            sock.rcvhwm = self.rcvhwm
            bus.limit_inbound(sock, bus.MAX_EVENT_BYTES)  # as bus.make_event_subscriber
            sock.reconnect_ivl = bus.RECONNECT_IVL_MS
            sock.reconnect_ivl_max = bus.RECONNECT_IVL_MAX_MS
            if self.server_key is not None:
                bus.apply_curve_client(sock, self.server_key, self.client_keys)
            for topic in self._subscriptions():
                sock.setsockopt(zmq.SUBSCRIBE, topic.encode())
            sock.connect(self.endpoint)
            self._asock = sock
        return self._asock

    async def arecv(self, timeout: float | None = None) -> BusEvent | None:
        """Coroutine form of :meth:`recv`."""
        import asyncio

        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            sock = self._async_socket()
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return None
            step = self.heartbeat_timeout if left is None else min(left, self.heartbeat_timeout)
            if await sock.poll(max(1, int(step * 1000))):  # POLLIN, the default flags
                event = self._decode(await sock.recv_multipart())
                if event is not None:
                    return event
                if self.ended and self.until_end:
                    return None
            elif self._stale():
                sock.close(linger=0)
                self._asock = None
                await asyncio.sleep(self._backoff)
                self._note_reconnect()

    async def _aiter(self) -> AsyncIterator[BusEvent]:
        while not (self.until_end and self.ended):
            event = await self.arecv(self.idle_timeout)
            if event is None:
                return
            yield event

    def __aiter__(self) -> AsyncIterator[BusEvent]:
        return self._aiter()

    # -- life cycle --------------------------------------------------------------

    def close(self) -> None:
        """Close the sockets (and the context when it is ours)."""
        if self._closed:
            return
        self._closed = True
        for sock in (self._sock, self._asock):
            if sock is not None:
                sock.close(linger=0)
        self._sock = self._asock = None
        if self._own_context:
            self.context.term()

    def __enter__(self) -> Subscriber:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    async def __aenter__(self) -> Subscriber:
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        if not getattr(self, "_closed", True):
            try:
                self.close()
            except Exception:
                pass

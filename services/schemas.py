"""Wire schemas of the finger-mouse bus (pydantic v2), and their one error.

Every message on the bus is described here and nowhere else; ``docs/protocol.md``
is the same contract in prose. Two kinds of message exist:

* **frames** (frame socket): ``[b"frame", FrameHeader JSON, pixel buffer]`` and
  the end-of-stream marker ``[b"eos", EndOfStream JSON]``;
* **events** (events socket): ``[topic, JSON]`` with topic one of
  :data:`EVENT_TOPICS`; the JSON object's ``type`` field equals the topic.

Headers are small JSON objects; arrays never go into them (the pixels travel
as their own raw frame). Nothing is pickled. Every object carries
``schema_version`` (:data:`SCHEMA_VERSION`); a decoder refuses any other
version. Unknown fields are ignored, so a later minor revision may add
optional fields without a version bump.

Every decoding failure (not JSON, not an object, wrong version, missing or
ill-typed fields, unknown topic, a pixel buffer whose size does not match its
header, a JSON text longer than :data:`MAX_JSON_BYTES` or nested deeper than
the parser's limit, a number out of its bounds) raises :class:`SchemaError`,
and only that: :func:`_parse` is the one decoding path, and it turns any
exception at all into one (``docs/reliability.md``).

Every number has bounds (:data:`MAX_COUNT` for counters and indices,
:data:`MAX_MEDIA_T` for media times, :data:`MAX_UNIX_T` for wall-clock
times, :data:`MAX_COORD` for coordinates), so that no arithmetic on a decoded
message (rates, gaps, means) can overflow.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, TypeAlias

import pydantic_core
from pydantic import BaseModel, ConfigDict, Field

from fingermouse.events import BUTTON_KINDS, ButtonKind, CursorKind, ReleaseReason, TrackingKind

__all__ = [
    "BUTTON_KINDS",
    "BufferSizeError",
    "DTYPES",
    "EVENT_MODELS",
    "EVENT_TOPICS",
    "MAX_COORD",
    "MAX_COUNT",
    "MAX_JSON_BYTES",
    "MAX_MEDIA_T",
    "MAX_UNIX_T",
    "SCHEMA_VERSION",
    "BusEvent",
    "CursorEvent",
    "EndOfStream",
    "ErrorEvent",
    "FingerStateEvent",
    "FrameHeader",
    "GestureEvent",
    "SchemaError",
    "StatusEvent",
    "TrackingEvent",
    "decode_end_of_stream",
    "decode_event",
    "decode_frame_header",
    "encode",
]

#: Version of every schema in this module. Bumped on any incompatible change.
SCHEMA_VERSION: Literal[1] = 1

#: Pixel dtypes a frame header may name, with their item sizes in bytes.
DTYPES: dict[str, int] = {"uint8": 1, "uint16": 2, "float32": 4}

#: longest JSON text a decoder accepts (headers and events are a few hundred
#: bytes; an error message is cut at 2,000 characters)
MAX_JSON_BYTES = 1 << 16
#: bound of every counter, seq and frame index: 2**53, the largest integer a
#: JSON number holds exactly in every language (and a float in Python)
MAX_COUNT = 1 << 53
#: bound of media times and durations, s (about 31 years)
MAX_MEDIA_T = 1e9
#: bound of wall-clock (Unix) times, s (the year 2286)
MAX_UNIX_T = 1e10
#: bound of |x|, |y| of points and screen coordinates, px
MAX_COORD = 1e7
#: longest ``message`` of an error or end of stream, characters
MAX_MESSAGE = 4000


class SchemaError(ValueError):
    """A message that does not follow the protocol (any decoding failure)."""


class BufferSizeError(SchemaError):
    """A pixel buffer whose size does not match its frame header."""


Finite = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_MEDIA_T, le=MAX_MEDIA_T)]
NonNegFinite = Annotated[float, Field(ge=0.0, le=MAX_MEDIA_T, allow_inf_nan=False)]
Coord = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_COORD, le=MAX_COORD)]
UnixTime = Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=MAX_UNIX_T)]
Count = Annotated[int, Field(ge=0, le=MAX_COUNT)]
Rate = Annotated[float, Field(ge=0.0, le=1e12, allow_inf_nan=False)]
Message = Annotated[str, Field(max_length=MAX_MESSAGE)]
StreamId = Annotated[str, Field(min_length=1, max_length=200)]
WorkerId = Annotated[str, Field(min_length=1, max_length=200)]
Point = tuple[Coord, Coord]


class _Message(BaseModel):
    """Common base: frozen, tolerant of unknown fields.

    Construction in Python coerces (a list for a point is fine); decoding from
    the wire is strict (JSON types must match exactly, see :func:`_parse`).
    """

    model_config = ConfigDict(frozen=True, extra="ignore")

    schema_version: Literal[1] = SCHEMA_VERSION

    def to_bytes(self) -> bytes:
        """Compact UTF-8 JSON of the message."""
        return self.model_dump_json(exclude_none=False).encode()


# ---------------------------------------------------------------------------
# frame socket
# ---------------------------------------------------------------------------


class FrameHeader(_Message):
    """Header of one frame; the pixels follow as the next message part.

    The buffer is C-contiguous, row-major ``(height, width, channels)`` of
    ``dtype``, exactly ``height * width * channels * itemsize`` bytes.
    Colour frames are BGR (OpenCV order).
    """

    stream: StreamId
    #: message counter of the source, from 0, +1 per frame sent (gaps = drops)
    seq: Count
    #: index of the frame within its clip (restarts at 0 when a clip loops);
    #: for a camera, the same as seq
    frame: Count
    #: media time of the frame, seconds from the start of the stream;
    #: strictly increasing within a stream, loops included
    t: NonNegFinite
    #: wall-clock time at capture (``time.time()``, s since the Unix epoch)
    capture_time: UnixTime
    width: int = Field(gt=0, le=1 << 15)
    height: int = Field(gt=0, le=1 << 15)
    channels: int = Field(ge=1, le=4)
    dtype: Literal["uint8", "uint16", "float32"] = "uint8"
    encoding: Literal["raw"] = "raw"

    @property
    def nbytes(self) -> int:
        """Size in bytes the pixel buffer must have."""
        return self.width * self.height * self.channels * DTYPES[self.dtype]

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(height, width, channels)``."""
        return (self.height, self.width, self.channels)

    def check_buffer(self, nbytes: int) -> None:
        """Raise :class:`SchemaError` unless ``nbytes`` matches the header."""
        if nbytes != self.nbytes:
            raise BufferSizeError(
                f"frame seq {self.seq}: pixel buffer has {nbytes} bytes, header "
                f"{self.width}x{self.height}x{self.channels} {self.dtype} needs {self.nbytes}"
            )


class EndOfStream(_Message):
    """The source has stopped sending frames (topic ``eos`` on the frame socket)."""

    type: Literal["eos"] = "eos"
    stream: StreamId
    #: frames sent in total (the last seq + 1)
    frames_sent: Count
    #: ``end``: the clip ended; ``stopped``: the source was asked to stop;
    #: ``error``: the source failed (see ``message``)
    reason: Literal["end", "stopped", "error"] = "end"
    message: Message = ""
    capture_time: UnixTime


# ---------------------------------------------------------------------------
# events socket
# ---------------------------------------------------------------------------


class _Event(_Message):
    stream: StreamId
    #: id of the worker process that published the event (host:pid:start);
    #: a new id means a new worker, which holds none of the old one's presses
    worker: WorkerId | None = None


class _FrameEvent(_Event):
    """An event caused by one processed frame."""

    #: seq of the frame (FrameHeader.seq)
    seq: Count
    #: index of the frame in its clip (FrameHeader.frame)
    frame: Count
    #: media time of the frame (FrameHeader.t), s
    t: Finite
    #: capture time of the frame (FrameHeader.capture_time), Unix s
    capture_time: UnixTime


class FingerStateEvent(_FrameEvent):
    """Finger state of one processed frame: the TRACK.jsonl row plus bus fields."""

    type: Literal["finger"] = "finger"
    mcp: Point
    pip: Point
    dip: Point
    tip: Point
    theta1_deg: Finite
    theta2_deg: Finite
    key: Literal["up", "down"]
    confidence: Annotated[float, Field(ge=0.0, le=1.0)]
    #: tracker compute time for this frame, s
    processing_s: NonNegFinite
    #: publish time minus capture time, s (includes transport and queueing)
    latency_s: Finite
    #: frames the worker skipped since the previous processed frame
    skipped: Count = 0

    def track_row(self) -> dict[str, Any]:
        """The TRACK.jsonl fields only (DESIGN.md, stable contract)."""
        return {
            "frame": self.frame,
            "t": self.t,
            "mcp": list(self.mcp),
            "pip": list(self.pip),
            "dip": list(self.dip),
            "tip": list(self.tip),
            "theta1_deg": self.theta1_deg,
            "theta2_deg": self.theta2_deg,
            "key": self.key,
            "confidence": self.confidence,
        }


class CursorEvent(_FrameEvent):
    """The pointer moved to ``(x, y)`` screen px."""

    type: Literal["cursor"] = "cursor"
    kind: CursorKind = "cursor"
    x: Coord
    y: Coord


class GestureEvent(_FrameEvent):
    """A button event of the gesture layer (docs/gestures.md)."""

    type: Literal["gesture"] = "gesture"
    kind: ButtonKind
    x: Coord
    y: Coord
    button: Literal["left"] = "left"
    #: for ``up`` / ``drag_end``: ``release`` or ``lost``
    reason: ReleaseReason | None = None
    duration_s: NonNegFinite | None = None
    interval_s: NonNegFinite | None = None


class TrackingEvent(_FrameEvent):
    """The finger was ``lost`` or ``found`` again."""

    type: Literal["tracking"] = "tracking"
    kind: TrackingKind
    x: Coord
    y: Coord
    confidence: Annotated[float, Field(ge=0.0, le=1.0)]


class StatusEvent(_Event):
    """Heartbeat of the tracker worker, every ``interval_s`` and at the end."""

    type: Literal["status"] = "status"
    #: ``waiting``: no frame yet (or searching for the finger);
    #: ``tracking``; ``lost``: the finger is lost; ``ended``: the worker stops
    state: Literal["waiting", "tracking", "lost", "ended"]
    #: wall-clock time of the heartbeat, Unix s
    time: UnixTime
    uptime_s: NonNegFinite
    interval_s: NonNegFinite
    #: counts since the worker started
    frames_received: Count
    frames_processed: Count
    frames_skipped: Count
    #: messages dropped as malformed (the ``bad_message`` / ``bad_frame`` errors)
    messages_invalid: Count
    #: rates over the last interval, frames/s
    fps_received: Rate
    fps_processed: Rate
    fps_skipped: Rate
    #: mean of FingerStateEvent.latency_s / processing_s over the last
    #: interval (None when no frame was processed in it), s
    latency_s: Finite | None = None
    processing_s: NonNegFinite | None = None
    last_seq: Count | None = None


class ErrorEvent(_Event):
    """Something went wrong; the worker keeps running unless ``fatal``."""

    type: Literal["error"] = "error"
    #: ``bad_message`` (not a frame message), ``bad_frame`` (size, dtype,
    #: shape), ``init`` (cannot initialise), ``tracker``, ``source`` (source
    #: failed or timed out), ``internal``
    code: Literal["bad_message", "bad_frame", "init", "tracker", "source", "internal"]
    message: Message
    time: UnixTime
    seq: Count | None = None
    fatal: bool = False


BusEvent: TypeAlias = (
    FingerStateEvent | CursorEvent | GestureEvent | TrackingEvent | StatusEvent | ErrorEvent
)

#: topic -> model of the events socket
EVENT_MODELS: dict[str, type[_Event]] = {
    "finger": FingerStateEvent,
    "cursor": CursorEvent,
    "gesture": GestureEvent,
    "tracking": TrackingEvent,
    "status": StatusEvent,
    "error": ErrorEvent,
}
#: every topic of the events socket
EVENT_TOPICS: tuple[str, ...] = tuple(EVENT_MODELS)


# ---------------------------------------------------------------------------
# encode / decode
# ---------------------------------------------------------------------------


def encode(message: _Message) -> bytes:
    """Compact UTF-8 JSON of any message of this module."""
    return message.to_bytes()


def _short(value: Any) -> str:
    """``repr`` of a decoded JSON value, cut to 40 characters (a huge number's
    repr is itself slow and long)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > MAX_COUNT:
        return "(an integer out of range)"
    if isinstance(value, str | int | float | bool) or value is None:
        text = repr(value)
    else:
        text = f"(a JSON {type(value).__name__})"
    return text if len(text) <= 40 else text[:37] + "..."


def _describe(exc: BaseException) -> str:
    errors = getattr(exc, "errors", None)
    if callable(errors):
        try:
            return "; ".join(
                f"{'.'.join(str(p) for p in e['loc']) or '(root)'}: {e['msg']}" for e in errors()
            )[:1000]
        except Exception:  # noqa: BLE001 - the description must not fail either
            pass
    try:
        text = str(exc)
    except Exception:  # noqa: BLE001
        text = ""
    return f"{type(exc).__name__}: {text[:300]}"


def _parse(model: type[_Message], data: bytes | bytearray | memoryview | str, what: str) -> Any:
    """The one decoding path: size, JSON, object, version and type field, then
    strict validation against ``model``. Any failure at all -- including a
    ``RecursionError``, ``OverflowError``, ``MemoryError`` or an encoding
    error -- comes out as :class:`SchemaError`."""
    try:
        return _parse_unchecked(model, data, what)
    except SchemaError:
        raise
    except Exception as exc:  # noqa: BLE001 - every failure is a SchemaError
        raise SchemaError(f"{what}: {_describe(exc)}") from None


def _parse_unchecked(
    model: type[_Message], data: bytes | bytearray | memoryview | str, what: str
) -> Any:
    if isinstance(data, str):
        raw: bytes = data.encode("utf-8", "strict")
    elif isinstance(data, bytes | bytearray | memoryview):
        raw = bytes(data)
    else:
        raise SchemaError(f"{what}: expected bytes or str, got {type(data).__name__}")
    if len(raw) > MAX_JSON_BYTES:
        raise SchemaError(f"{what}: {len(raw)} bytes, more than the limit of {MAX_JSON_BYTES}")
    try:
        # pydantic's parser (jiter): a depth limit instead of Python's recursion,
        # and it refuses invalid UTF-8 and lone surrogates
        obj = pydantic_core.from_json(raw)
    except ValueError as exc:
        raise SchemaError(f"{what}: not valid JSON ({str(exc)[:200]})") from None
    if not isinstance(obj, dict):
        raise SchemaError(f"{what}: expected a JSON object, got {type(obj).__name__}")
    version = obj.get("schema_version")
    if version != SCHEMA_VERSION or isinstance(version, bool):
        raise SchemaError(
            f"{what}: schema_version {_short(version)} is not supported "
            f"(expected {SCHEMA_VERSION})"
        )
    expected_type = model.model_fields.get("type")
    if expected_type is not None and "type" in obj and obj["type"] != expected_type.default:
        raise SchemaError(
            f"{what}: type field {_short(obj['type'])} differs from {expected_type.default!r}"
        )
    try:
        return model.model_validate_json(raw, strict=True)
    except ValueError as exc:  # pydantic's ValidationError
        raise SchemaError(f"{what}: {_describe(exc)}") from None


def decode_frame_header(
    data: bytes | bytearray | memoryview | str, nbytes: int | None = None
) -> FrameHeader:
    """Parse a frame header; with ``nbytes``, also check the buffer size.

    Raises
    ------
    SchemaError
        On any failure.
    """
    header: FrameHeader = _parse(FrameHeader, data, "frame header")
    if nbytes is not None:
        header.check_buffer(nbytes)
    return header


def decode_end_of_stream(data: bytes | bytearray | memoryview | str) -> EndOfStream:
    """Parse an end-of-stream marker; :class:`SchemaError` on any failure."""
    eos: EndOfStream = _parse(EndOfStream, data, "end of stream")
    return eos


def decode_event(topic: bytes | str, data: bytes | bytearray | memoryview | str) -> BusEvent:
    """Parse one events-socket message ``[topic, JSON]`` into its model.

    Raises
    ------
    SchemaError
        Unknown topic, bad JSON, wrong version, missing or bad fields, or a
        ``type`` field that differs from the topic.
    """
    if isinstance(topic, bytes | bytearray | memoryview):
        name = bytes(topic[:64]).decode("ascii", "replace")
    elif isinstance(topic, str):
        name = topic[:64]
    else:
        raise SchemaError(f"event topic must be bytes or str, got {type(topic).__name__}")
    model = EVENT_MODELS.get(name) if len(topic) <= 64 else None
    if model is None:
        raise SchemaError(f"unknown event topic {name!r} (expected one of {EVENT_TOPICS})")
    event: BusEvent = _parse(model, data, f"{name} event")
    return event


# ---------------------------------------------------------------------------
# walker service (issue 16; docs/protocol.md section 9, docs/walker_service.md)
#
# Jobs socket (the service binds ROUTER, clients connect REQ):
#     request [b"submit", WalkerSubmit JSON] or [b"jobs", WalkerJobsQuery JSON]
#     reply   [b"reply",  WalkerReply JSON]
# Events socket (the service binds XPUB, subscribers connect SUB):
#     [topic, JSON] with topic one of WALKER_EVENT_TOPICS ("walker.accepted",
#     "walker.started", "walker.progress", "walker.result", "walker.failed",
#     "walker.status"); the JSON object's ``type`` equals the topic.
# Self-contained: its bounds are its own, decoding goes through _parse.
# ---------------------------------------------------------------------------

#: most jobs in one submit request or one reply
WALKER_MAX_JOBS = 1000
#: longest path (video, output directory), characters
WALKER_MAX_PATH = 4096

_WCount = Annotated[int, Field(ge=0, le=1 << 53)]
_WAttempt = Annotated[int, Field(ge=0, le=1 << 20)]
_WUnixTime = Annotated[float, Field(ge=0.0, le=1e10, allow_inf_nan=False)]
_WSeconds = Annotated[float, Field(ge=0.0, le=1e9, allow_inf_nan=False)]
_WPath = Annotated[str, Field(min_length=1, max_length=WALKER_MAX_PATH)]
_WText = Annotated[str, Field(max_length=4000)]
_WName = Annotated[str, Field(min_length=1, max_length=200)]
#: a job id: 16 lowercase hex digits
WalkerJobId = Annotated[str, Field(pattern=r"^[0-9a-f]{16}$")]
#: a job's content key: sha256 (hex) of the video bytes and the settings
WalkerKey = Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]

#: ``accepted``: journaled, not started (or started and to be rerun);
#: ``running``: a worker has started it; ``done``; ``failed``
WalkerJobState = Literal["accepted", "running", "done", "failed"]
WALKER_JOB_STATES: tuple[str, ...] = ("accepted", "running", "done", "failed")
#: why a job failed: ``unreadable`` (missing, unreadable or undecodable
#: video), ``capture`` (the capture refused the video: no walker, too short),
#: ``worker`` (Dask gave up: workers kept dying on it), ``internal``
WalkerFailureCode = Literal["unreadable", "capture", "worker", "internal"]


class _WalkerPart(BaseModel):
    """A nested object (no ``schema_version`` of its own)."""

    model_config = ConfigDict(frozen=True, extra="ignore")


class CaptureSettings(_WalkerPart):
    """The ``walker.capture.capture`` keyword arguments a job may set.

    Part of the job's content key: the same video with the same settings is
    the same job.
    """

    fps: Annotated[float, Field(gt=0.0, le=1e4, allow_inf_nan=False)] | None = None
    model: Annotated[str, Field(min_length=1, max_length=64)] = "auto"
    #: walker.capture.DEFAULT_MAX_HEIGHT (checked by a test)
    max_height: Annotated[int, Field(ge=16, le=1 << 15)] | None = 360
    max_frames: Annotated[int, Field(ge=1, le=1 << 31)] | None = None
    direction: Literal[1, -1] | None = None
    resynth: bool = True
    overlay: bool = True


class WalkerJobSpec(_WalkerPart):
    """One job of a submit request."""

    #: the video, an absolute path valid on the service and on the workers
    video: _WPath
    #: directory under which the result directory is made (default: the
    #: service's results directory)
    out: _WPath | None = None
    settings: CaptureSettings = CaptureSettings()


class WalkerSubmit(_Message):
    """Queue capture jobs (jobs socket, topic ``submit``)."""

    type: Literal["submit"] = "submit"
    jobs: list[WalkerJobSpec] = Field(min_length=1, max_length=WALKER_MAX_JOBS)


class WalkerJobsQuery(_Message):
    """Ask for jobs (jobs socket, topic ``jobs``): the given ids, or the
    ``limit`` most recent."""

    type: Literal["jobs"] = "jobs"
    ids: list[WalkerJobId] | None = Field(default=None, max_length=WALKER_MAX_JOBS)
    limit: Annotated[int, Field(ge=1, le=WALKER_MAX_JOBS)] = 100


class WalkerJobInfo(_WalkerPart):
    """A job as the journal holds it."""

    job_id: WalkerJobId
    state: WalkerJobState
    video: _WPath
    #: the result directory (final location; complete only when ``done``)
    out: _WPath
    key: WalkerKey
    created: _WUnixTime
    updated: _WUnixTime
    #: times a worker started it
    attempts: _WAttempt = 0
    #: ``done`` from the stored result of an earlier job with the same key
    cached: bool = False
    code: WalkerFailureCode | None = None
    error: _WText | None = None
    #: for a submit reply: the job already existed (same key, not failed)
    existing: bool = False


class WalkerReply(_Message):
    """The service's reply to a ``submit`` or ``jobs`` request."""

    type: Literal["reply"] = "reply"
    ok: bool = True
    #: when not ``ok``: why the request was refused (nothing was accepted)
    error: _WText | None = None
    jobs: list[WalkerJobInfo] = Field(default_factory=list, max_length=WALKER_MAX_JOBS)
    #: jobs in the journal per state
    counts: dict[WalkerJobState, _WCount] = Field(default_factory=dict)


class _WalkerJobEvent(_Message):
    job_id: WalkerJobId
    #: per job, from 1, +1 for each event of that job (journaled, so it keeps
    #: counting across restarts of the service)
    seq: Annotated[int, Field(ge=1, le=1 << 53)]
    #: when it was published, Unix s
    time: _WUnixTime


class WalkerAccepted(_WalkerJobEvent):
    """A job is in the journal."""

    type: Literal["walker.accepted"] = "walker.accepted"
    video: _WPath
    out: _WPath
    key: WalkerKey


class WalkerStarted(_WalkerJobEvent):
    """A worker started an attempt of the job."""

    type: Literal["walker.started"] = "walker.started"
    attempt: Annotated[int, Field(ge=1, le=1 << 20)]
    #: the Dask worker's address, and the process id on its host
    worker: _WName
    host: _WName
    pid: Annotated[int, Field(ge=0, le=1 << 31)]


class WalkerProgress(_WalkerJobEvent):
    """Progress of the running attempt: a stage of walker.capture.STAGES."""

    type: Literal["walker.progress"] = "walker.progress"
    attempt: Annotated[int, Field(ge=1, le=1 << 20)]
    stage: Annotated[str, Field(min_length=1, max_length=64)]
    #: 0-based index of ``stage`` in the stages, and their number
    stage_index: Annotated[int, Field(ge=0, le=1000)]
    stages: Annotated[int, Field(ge=1, le=1000)]
    frames_done: _WCount
    frames_total: _WCount
    #: whole capture done, 0..1 (each stage one equal share)
    fraction: Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
    #: since the attempt started, s; estimated time left (None before any share is done)
    elapsed_s: _WSeconds
    eta_s: _WSeconds | None = None


class WalkerResult(_WalkerJobEvent):
    """The job is done: its result directory is complete."""

    type: Literal["walker.result"] = "walker.result"
    out: _WPath
    #: ``out``/meta.json
    meta: _WPath
    cached: bool = False
    attempts: _WAttempt = 0
    frames: _WCount
    fps: Annotated[float, Field(ge=0.0, le=1e4, allow_inf_nan=False)]
    period_frames: Annotated[float, Field(ge=0.0, le=1e9, allow_inf_nan=False)]
    phase: Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
    #: wall time of the successful attempt (None for a cached result), s
    seconds: _WSeconds | None = None


class WalkerFailed(_WalkerJobEvent):
    """The job failed; the service goes on with the others."""

    type: Literal["walker.failed"] = "walker.failed"
    code: WalkerFailureCode
    error: _WText
    attempts: _WAttempt = 0


class WalkerStatus(_Message):
    """Heartbeat of the walker service, every ``interval_s`` and at the end."""

    type: Literal["walker.status"] = "walker.status"
    state: Literal["running", "ended"]
    time: _WUnixTime
    uptime_s: _WSeconds
    interval_s: _WSeconds
    #: the Dask scheduler's address and its number of workers
    scheduler: _WText
    workers: _WCount
    #: jobs in the journal per state, and jobs handed to Dask now
    accepted: _WCount
    running: _WCount
    done: _WCount
    failed: _WCount
    in_flight: _WCount


WalkerEvent: TypeAlias = (
    WalkerAccepted | WalkerStarted | WalkerProgress | WalkerResult | WalkerFailed | WalkerStatus
)

#: topic -> model of the walker service's events socket
WALKER_EVENT_MODELS: dict[str, type[_Message]] = {
    "walker.accepted": WalkerAccepted,
    "walker.started": WalkerStarted,
    "walker.progress": WalkerProgress,
    "walker.result": WalkerResult,
    "walker.failed": WalkerFailed,
    "walker.status": WalkerStatus,
}
#: every topic of the walker events socket
WALKER_EVENT_TOPICS: tuple[str, ...] = tuple(WALKER_EVENT_MODELS)
#: topic -> model of the jobs socket's requests
WALKER_REQUEST_MODELS: dict[str, type[_Message]] = {
    "submit": WalkerSubmit,
    "jobs": WalkerJobsQuery,
}


def _walker_topic(topic: bytes | str) -> str:
    if isinstance(topic, bytes | bytearray | memoryview):
        raw = bytes(topic)
        if len(raw) > 64:
            raise SchemaError(f"topic of {len(raw)} bytes is too long")
        return raw.decode("ascii", "replace")
    if isinstance(topic, str) and len(topic) <= 64:
        return topic
    raise SchemaError("topic must be bytes or str of at most 64 characters")


def decode_walker_event(
    topic: bytes | str, data: bytes | bytearray | memoryview | str
) -> WalkerEvent:
    """Parse one walker events message ``[topic, JSON]``; :class:`SchemaError`
    on any failure (unknown topic included)."""
    name = _walker_topic(topic)
    model = WALKER_EVENT_MODELS.get(name)
    if model is None:
        raise SchemaError(f"unknown walker topic {name!r} (expected one of {WALKER_EVENT_TOPICS})")
    event: WalkerEvent = _parse(model, data, f"{name} event")
    return event


def decode_walker_request(
    topic: bytes | str, data: bytes | bytearray | memoryview | str
) -> WalkerSubmit | WalkerJobsQuery:
    """Parse one jobs-socket request; :class:`SchemaError` on any failure."""
    name = _walker_topic(topic)
    model = WALKER_REQUEST_MODELS.get(name)
    if model is None:
        known = tuple(WALKER_REQUEST_MODELS)
        raise SchemaError(f"unknown request {name!r} (expected one of {known})")
    request: WalkerSubmit | WalkerJobsQuery = _parse(model, data, f"{name} request")
    return request


def decode_walker_reply(data: bytes | bytearray | memoryview | str) -> WalkerReply:
    """Parse the service's reply; :class:`SchemaError` on any failure."""
    reply: WalkerReply = _parse(WalkerReply, data, "reply")
    return reply


__all__ += [
    "CaptureSettings",
    "WALKER_EVENT_MODELS",
    "WALKER_EVENT_TOPICS",
    "WALKER_JOB_STATES",
    "WALKER_MAX_JOBS",
    "WALKER_REQUEST_MODELS",
    "WalkerAccepted",
    "WalkerEvent",
    "WalkerFailed",
    "WalkerJobInfo",
    "WalkerJobSpec",
    "WalkerJobsQuery",
    "WalkerProgress",
    "WalkerReply",
    "WalkerResult",
    "WalkerStarted",
    "WalkerStatus",
    "WalkerSubmit",
    "decode_walker_event",
    "decode_walker_reply",
    "decode_walker_request",
]
# ---------------------------------------------------------------------------
# end of the walker service section
# ---------------------------------------------------------------------------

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
header) raises :class:`SchemaError`, and only that.
"""

from __future__ import annotations

import json
from typing import Annotated, Any, Literal, TypeAlias

from pydantic import BaseModel, ConfigDict, Field, ValidationError

__all__ = [
    "BUTTON_KINDS",
    "BufferSizeError",
    "DTYPES",
    "EVENT_MODELS",
    "EVENT_TOPICS",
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

#: Button event kinds (topic ``gesture``), as in ``fingermouse.events``.
BUTTON_KINDS = ("down", "up", "click", "double_click", "drag_start", "drag_end")


class SchemaError(ValueError):
    """A message that does not follow the protocol (any decoding failure)."""


class BufferSizeError(SchemaError):
    """A pixel buffer whose size does not match its frame header."""


Finite = Annotated[float, Field(allow_inf_nan=False)]
NonNegFinite = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Point = tuple[Finite, Finite]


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

    stream: str = Field(min_length=1, max_length=200)
    #: message counter of the source, from 0, +1 per frame sent (gaps = drops)
    seq: int = Field(ge=0)
    #: index of the frame within its clip (restarts at 0 when a clip loops);
    #: for a camera, the same as seq
    frame: int = Field(ge=0)
    #: media time of the frame, seconds from the start of the stream;
    #: strictly increasing within a stream, loops included
    t: NonNegFinite
    #: wall-clock time at capture (``time.time()``, s since the Unix epoch)
    capture_time: Finite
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
    stream: str = Field(min_length=1, max_length=200)
    #: frames sent in total (the last seq + 1)
    frames_sent: int = Field(ge=0)
    #: ``end``: the clip ended; ``stopped``: the source was asked to stop;
    #: ``error``: the source failed (see ``message``)
    reason: Literal["end", "stopped", "error"] = "end"
    message: str = ""
    capture_time: Finite


# ---------------------------------------------------------------------------
# events socket
# ---------------------------------------------------------------------------


class _Event(_Message):
    stream: str = Field(min_length=1, max_length=200)


class _FrameEvent(_Event):
    """An event caused by one processed frame."""

    #: seq of the frame (FrameHeader.seq)
    seq: int = Field(ge=0)
    #: index of the frame in its clip (FrameHeader.frame)
    frame: int = Field(ge=0)
    #: media time of the frame (FrameHeader.t), s
    t: Finite
    #: capture time of the frame (FrameHeader.capture_time), Unix s
    capture_time: Finite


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
    skipped: int = Field(ge=0, default=0)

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
    kind: Literal["cursor"] = "cursor"
    x: Finite
    y: Finite


class GestureEvent(_FrameEvent):
    """A button event of the gesture layer (docs/gestures.md)."""

    type: Literal["gesture"] = "gesture"
    kind: Literal["down", "up", "click", "double_click", "drag_start", "drag_end"]
    x: Finite
    y: Finite
    button: Literal["left"] = "left"
    #: for ``up`` / ``drag_end``: ``release`` or ``lost``
    reason: Literal["release", "lost"] | None = None
    duration_s: NonNegFinite | None = None
    interval_s: NonNegFinite | None = None


class TrackingEvent(_FrameEvent):
    """The finger was ``lost`` or ``found`` again."""

    type: Literal["tracking"] = "tracking"
    kind: Literal["lost", "found"]
    x: Finite
    y: Finite
    confidence: Annotated[float, Field(ge=0.0, le=1.0)]


class StatusEvent(_Event):
    """Heartbeat of the tracker worker, every ``interval_s`` and at the end."""

    type: Literal["status"] = "status"
    #: ``waiting``: no frame yet (or searching for the finger);
    #: ``tracking``; ``lost``: the finger is lost; ``ended``: the worker stops
    state: Literal["waiting", "tracking", "lost", "ended"]
    #: wall-clock time of the heartbeat, Unix s
    time: Finite
    uptime_s: NonNegFinite
    interval_s: NonNegFinite
    #: counts since the worker started
    frames_received: int = Field(ge=0)
    frames_processed: int = Field(ge=0)
    frames_skipped: int = Field(ge=0)
    #: messages dropped as malformed (the ``bad_message`` / ``bad_frame`` errors)
    messages_invalid: int = Field(ge=0)
    #: rates over the last interval, frames/s
    fps_received: NonNegFinite
    fps_processed: NonNegFinite
    fps_skipped: NonNegFinite
    #: mean of FingerStateEvent.latency_s / processing_s over the last
    #: interval (None when no frame was processed in it), s
    latency_s: Finite | None = None
    processing_s: NonNegFinite | None = None
    last_seq: int | None = None


class ErrorEvent(_Event):
    """Something went wrong; the worker keeps running unless ``fatal``."""

    type: Literal["error"] = "error"
    #: ``bad_message`` (not a frame message), ``bad_frame`` (size, dtype,
    #: shape), ``init`` (cannot initialise), ``tracker``, ``source`` (source
    #: failed or timed out), ``internal``
    code: Literal["bad_message", "bad_frame", "init", "tracker", "source", "internal"]
    message: str
    time: Finite
    seq: int | None = None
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


def _parse(model: type[_Message], data: bytes | bytearray | memoryview | str, what: str) -> Any:
    """Check JSON, object and version, then validate strictly against ``model``."""
    raw = data if isinstance(data, str) else bytes(data)
    try:
        obj = json.loads(raw)
    except (UnicodeDecodeError, ValueError) as exc:
        raise SchemaError(f"{what}: not valid JSON ({exc})") from None
    if not isinstance(obj, dict):
        raise SchemaError(f"{what}: expected a JSON object, got {type(obj).__name__}")
    version = obj.get("schema_version")
    if version != SCHEMA_VERSION or isinstance(version, bool):
        raise SchemaError(
            f"{what}: schema_version {version!r} is not supported (expected {SCHEMA_VERSION})"
        )
    expected_type = model.model_fields.get("type")
    if expected_type is not None and "type" in obj and obj["type"] != expected_type.default:
        raise SchemaError(
            f"{what}: type field {obj['type']!r} differs from {expected_type.default!r}"
        )
    try:
        return model.model_validate_json(raw, strict=True)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '(root)'}: {e['msg']}" for e in exc.errors()
        )
        raise SchemaError(f"{what}: {problems}") from None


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
    name = topic.decode("ascii", "replace") if isinstance(topic, bytes | bytearray) else topic
    model = EVENT_MODELS.get(name)
    if model is None:
        raise SchemaError(f"unknown event topic {name!r} (expected one of {EVENT_TOPICS})")
    event: BusEvent = _parse(model, data, f"{name} event")
    return event

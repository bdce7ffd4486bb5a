"""``fingermouse pointer`` (services/pointer.py): the pure driver with a fake
backend, the uinput struct packing and errors, and the x11 backend end to end
under a real Xvfb, checked by querying the X server itself."""

from __future__ import annotations

import errno
import math
import os
import random
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pytest
import zmq

from services import bus, pointer, schemas
from services.pointer import PointerDriver, PointerError

REPO = Path(__file__).resolve().parents[1]
XVFB = shutil.which("Xvfb")
SCREEN = (1024, 768)

# -- helpers ---------------------------------------------------------------------

_SEQ = iter(range(1 << 30))


def _frame_fields() -> dict[str, Any]:
    seq = next(_SEQ)
    return {"stream": "test", "seq": seq, "frame": seq, "t": seq / 30, "capture_time": time.time()}


def cursor(x: float, y: float, **kw: Any) -> schemas.CursorEvent:
    return schemas.CursorEvent(x=x, y=y, **kw, **_frame_fields())


def gesture(kind: str, x: float, y: float, **kw: Any) -> schemas.GestureEvent:
    return schemas.GestureEvent(kind=kind, x=x, y=y, **kw, **_frame_fields())  # type: ignore[arg-type]


def tracking(kind: str, x: float = 0.0, y: float = 0.0) -> schemas.TrackingEvent:
    return schemas.TrackingEvent(kind=kind, x=x, y=y, confidence=0.5, **_frame_fields())  # type: ignore[arg-type]


def status(state: str) -> schemas.StatusEvent:
    return schemas.StatusEvent(
        stream="test",
        state=state,  # type: ignore[arg-type]
        time=time.time(),
        uptime_s=1.0,
        interval_s=1.0,
        frames_received=0,
        frames_processed=0,
        frames_skipped=0,
        messages_invalid=0,
        fps_received=0.0,
        fps_processed=0.0,
        fps_skipped=0.0,
    )


def click(x: float, y: float) -> list[schemas.BusEvent]:
    """What the worker publishes for a click: down, then up, click."""
    return [
        gesture("down", x, y, button="left"),
        gesture("up", x, y, reason="release", duration_s=0.1),
        gesture("click", x, y, duration_s=0.1),
    ]


def double_click(x: float, y: float) -> list[schemas.BusEvent]:
    return [*click(x, y), *click(x, y), gesture("double_click", x, y, interval_s=0.1)]


def drag(start: tuple[float, float], drop: tuple[float, float]) -> list[schemas.BusEvent]:
    return [
        gesture("down", *start),
        gesture("drag_start", *start, duration_s=0.3),
        cursor((start[0] + drop[0]) / 2, (start[1] + drop[1]) / 2),
        cursor(*drop),
        gesture("up", *drop, reason="release", duration_s=0.6),
        gesture("drag_end", *drop, reason="release", duration_s=0.6),
    ]


class FakeBackend:
    """Records the calls of the driver."""

    def __init__(self, screen: tuple[int, int] = (1920, 1080)) -> None:
        self.screen_size = screen
        self.calls: list[tuple[Any, ...]] = []
        self.closed = False

    def move(self, x: int, y: int) -> None:
        assert isinstance(x, int) and isinstance(y, int)
        self.calls.append(("move", x, y))

    def press(self, button: int) -> None:
        self.calls.append(("press", button))

    def release(self, button: int) -> None:
        self.calls.append(("release", button))

    def close(self) -> None:
        self.closed = True

    def buttons(self) -> list[tuple[Any, ...]]:
        return [c for c in self.calls if c[0] != "move"]


def drive(events: list[Any], **kw: Any) -> tuple[PointerDriver, FakeBackend]:
    backend = FakeBackend(kw.pop("screen", (1920, 1080)))
    driver = PointerDriver(backend, **kw)
    for e in events:
        driver.handle(e)
    return driver, backend


# -- PointerDriver ---------------------------------------------------------------


def test_click_is_exactly_one_press_and_release_at_its_position():
    driver, be = drive([cursor(100.4, 200.6), *click(100.4, 200.6), cursor(101, 201)])
    assert be.calls == [
        ("move", 100, 201),
        ("move", 100, 201),
        ("press", 1),
        ("move", 100, 201),
        ("release", 1),
        ("move", 101, 201),
    ]
    assert (driver.presses, driver.releases, driver.held) == (1, 1, set())


def test_double_click_is_two_presses_and_two_releases():
    driver, be = drive(double_click(50, 60))
    assert be.buttons() == [("press", 1), ("release", 1)] * 2
    assert (driver.presses, driver.releases) == (2, 2)


def test_drag_presses_at_start_moves_while_held_and_releases_at_the_drop_point():
    _, be = drive(drag((10, 20), (300, 400)))
    assert be.calls == [
        ("move", 10, 20),
        ("press", 1),
        ("move", 155, 210),
        ("move", 300, 400),
        ("move", 300, 400),
        ("release", 1),
    ]


def test_lost_releases_a_held_button_once():
    # a worker that lost the finger sends up (reason lost), drag_end, then lost
    _, be = drive(
        [
            gesture("down", 5, 5),
            gesture("up", 5, 5, reason="lost"),
            gesture("drag_end", 5, 5, reason="lost"),
            tracking("lost", 5, 5),
        ]
    )
    assert be.buttons() == [("press", 1), ("release", 1)]
    # the up was lost on the way: the tracking event alone releases
    driver, be = drive([gesture("down", 5, 5), tracking("lost", 5, 5), tracking("found", 9, 9)])
    assert be.buttons() == [("press", 1), ("release", 1)]
    assert driver.held == set()
    # nothing held: lost does nothing
    _, be = drive([cursor(1, 1), tracking("lost", 1, 1)])
    assert be.buttons() == []


def test_worker_end_and_close_release_a_held_button():
    _, be = drive([gesture("down", 5, 5), status("tracking"), status("ended")])
    assert be.buttons() == [("press", 1), ("release", 1)]
    driver, be = drive([gesture("down", 5, 5)])
    driver.close()
    driver.close()
    assert be.buttons() == [("press", 1), ("release", 1)]


def test_an_event_of_another_worker_releases_the_dead_workers_press():
    # a worker killed with the button down is replaced by one that may be
    # tracking (not "waiting") by its first event: its worker id is new
    old, new = {"worker": "host:100:a"}, {"worker": "host:200:b"}
    driver, be = drive(
        [gesture("down", 5, 5, **old), cursor(6, 6, **old), cursor(7, 7, **new), status("tracking")]
    )
    assert be.buttons() == [("press", 1), ("release", 1)]
    assert driver.held == set()
    # the same worker's events keep the press; the new worker's own press is its own
    driver, be = drive([gesture("down", 5, 5, **old), cursor(6, 6, **old)])
    assert driver.held == {1}
    driver, be = drive([gesture("down", 5, 5, **old), gesture("down", 5, 5, **new)])
    assert be.buttons() == [("press", 1), ("release", 1), ("press", 1)]


def test_repeated_down_and_stray_up_are_not_sent_twice():
    driver, be = drive(
        [
            gesture("up", 1, 1),
            gesture("down", 1, 1),
            gesture("down", 1, 1),
            gesture("up", 1, 1),
            gesture("up", 1, 1),
            gesture("click", 1, 1),
            gesture("double_click", 1, 1),
        ]
    )
    assert be.buttons() == [("press", 1), ("release", 1)]


def test_malformed_and_unknown_events_are_ignored():
    bad: list[Any] = [
        None,
        42,
        "cursor",
        b"\x00",
        {},
        {"type": "cursor"},
        {"type": "cursor", "x": "1", "y": 2},
        {"type": "cursor", "x": math.nan, "y": 2},
        {"type": "cursor", "x": math.inf, "y": 2},
        {"type": "cursor", "x": True, "y": 2},
        {"type": "cursor", "x": [1], "y": 2},
        {"type": "cursor", "x": 10**400, "y": 2},
        {"type": "gesture", "kind": "down", "x": 1, "y": 2, "button": "thumb"},
        {"type": "gesture", "kind": "down", "x": 1, "y": 2, "button": 1},
        {"type": "gesture", "kind": "down", "x": None, "y": 2},
        {"type": "gesture", "kind": "wiggle", "x": 1, "y": 2},
        {"type": "gesture", "x": 1, "y": 2},
        {"type": "tracking", "kind": "teleported"},
        {"type": "nonsense", "x": 1, "y": 2},
        object(),
    ]
    driver, be = drive(bad)
    assert be.calls == []
    assert driver.ignored == len(bad)
    # events the pointer does not act on are not errors
    finger = schemas.FingerStateEvent(
        mcp=(0, 0),
        pip=(1, 1),
        dip=(2, 2),
        tip=(3, 3),
        theta1_deg=0,
        theta2_deg=0,
        key="up",
        confidence=1,
        processing_s=0,
        latency_s=0,
        **_frame_fields(),
    )
    driver, be = drive([finger, status("waiting"), tracking("found", 3, 3)])
    assert be.calls == [] and driver.ignored == 0


def test_mappings_decoded_from_json_work_like_models():
    lines = [bus.encode_event(e) for e in [cursor(7, 8), *click(7, 8)]]
    events = [schemas.decode_event(t, j).model_dump() for t, j in lines]
    _, be = drive(events)
    assert be.buttons() == [("press", 1), ("release", 1)]
    assert be.calls[0] == ("move", 7, 8)


def test_mapping_rounds_clamps_and_scales():
    driver = PointerDriver(FakeBackend((1024, 768)))
    assert driver.screen == (1024, 768)
    assert driver.map_point(-5, -0.4) == (0, 0)
    assert driver.map_point(1023.4, 767.6) == (1023, 767)
    assert driver.map_point(5000, 5000) == (1023, 767)
    assert driver.map_point(10.5, 11.5) == (10, 12)  # round half to even
    scaled = PointerDriver(FakeBackend((1024, 768)), input_screen=(1920, 1080))
    assert scaled.map_point(0, 0) == (0, 0)
    assert scaled.map_point(1919, 1079) == (1023, 767)
    assert scaled.map_point(959.5, 539.5) == (512, 384)  # the centre
    own = PointerDriver(FakeBackend((1024, 768)), screen=(800, 600))
    assert own.map_point(900, 900) == (799, 599)
    with pytest.raises(ValueError):
        PointerDriver(FakeBackend((0, 768)))
    with pytest.raises(ValueError):
        PointerDriver(FakeBackend(), input_screen=(0, 1))


def test_parse_size_and_cli_registration():
    import argparse

    from fingermouse.cli import SUBCOMMANDS, make_argument_parser

    assert pointer.parse_size("1920x1080") == (1920, 1080)
    assert pointer.parse_size("640X480") == (640, 480)
    for bad in ("1920", "x", "0x10", "axb", "1x2x3"):
        with pytest.raises(argparse.ArgumentTypeError):
            pointer.parse_size(bad)
    assert SUBCOMMANDS["pointer"][0] == "services.pointer"
    args = make_argument_parser().parse_args(
        ["pointer", "--events", "ipc:///x", "--backend", "uinput", "--screen", "800x600"]
    )
    assert (args.backend, args.screen, args.display, args.input_screen) == (
        "uinput",
        (800, 600),
        None,
        None,
    )


# -- uinput: ioctl numbers and struct layouts ------------------------------------


def test_ioctl_numbers_match_linux_uinput_h():
    # values of the kernel's _IO/_IOW/_IOR macros (asm-generic, e.g. x86-64)
    assert pointer.UI_DEV_CREATE == 0x5501
    assert pointer.UI_DEV_DESTROY == 0x5502
    assert pointer.UI_DEV_SETUP == 0x405C5503  # _IOW('U', 3, struct uinput_setup)
    assert pointer.UI_ABS_SETUP == 0x401C5504  # _IOW('U', 4, struct uinput_abs_setup)
    assert pointer.UI_GET_VERSION == 0x8004552D
    assert pointer.UI_SET_EVBIT == 0x40045564
    assert pointer.UI_SET_KEYBIT == 0x40045565
    assert pointer.UI_SET_ABSBIT == 0x40045567
    assert pointer.ioc(3, 0xFF, 0xFF, 0x3FFF) == 0xFFFFFFFF
    with pytest.raises(ValueError):
        pointer.iow("U", 1, 1 << 14)
    # input-event-codes.h
    assert (pointer.EV_SYN, pointer.EV_KEY, pointer.EV_ABS) == (0, 1, 3)
    assert (pointer.ABS_X, pointer.ABS_Y, pointer.SYN_REPORT) == (0, 1, 0)
    assert (pointer.BTN_LEFT, pointer.BTN_RIGHT, pointer.BTN_MIDDLE) == (0x110, 0x111, 0x112)


def _u16(v: int) -> bytes:
    return v.to_bytes(2, sys.byteorder)


def _s32(v: int) -> bytes:
    return v.to_bytes(4, sys.byteorder, signed=True)


def test_input_event_layout():
    # struct input_event { struct timeval time; __u16 type; __u16 code; __s32 value; }
    # timeval = two native longs (16 bytes on LP64, 8 on ILP32)
    long_size = struct.calcsize("@l")
    raw = pointer.pack_input_event(pointer.EV_KEY, pointer.BTN_LEFT, 1)
    assert len(raw) == 2 * long_size + 8
    assert raw == bytes(2 * long_size) + _u16(1) + _u16(0x110) + _s32(1)
    if long_size == 8:
        assert len(raw) == 24
    raw = pointer.pack_input_event(pointer.EV_ABS, pointer.ABS_Y, -3)
    assert raw[2 * long_size :] == _u16(3) + _u16(1) + _s32(-3)


def test_uinput_setup_layout():
    # struct uinput_setup { struct input_id id; char name[80]; __u32 ff_effects_max; }
    raw = pointer.pack_uinput_setup("fm", vendor=0x1234, product=0x5678, version=2)
    assert len(raw) == 92
    assert raw[0:8] == _u16(0x06) + _u16(0x1234) + _u16(0x5678) + _u16(2)  # BUS_VIRTUAL
    assert raw[8:88] == b"fm" + bytes(78)
    assert raw[88:92] == bytes(4)
    long_name = pointer.pack_uinput_setup("é" * 60)  # 120 bytes of UTF-8
    assert long_name[8:87].decode("utf-8", "ignore").startswith("é" * 39)
    assert long_name[87] == 0  # always NUL-terminated


def test_uinput_abs_setup_layout():
    # struct uinput_abs_setup { __u16 code; (2 pad) struct input_absinfo absinfo; }
    # input_absinfo: __s32 value, minimum, maximum, fuzz, flat, resolution
    raw = pointer.pack_uinput_abs_setup(pointer.ABS_Y, 0, 1079, value=5, fuzz=1, flat=2)
    assert len(raw) == 28
    assert raw[0:2] == _u16(1) and raw[2:4] == bytes(2)
    assert raw[4:] == b"".join(_s32(v) for v in (5, 0, 1079, 1, 2, 0))


def test_uinput_user_dev_layout():
    # struct uinput_user_dev { char name[80]; struct input_id id; __u32 ff_effects_max;
    #   __s32 absmax[64]; __s32 absmin[64]; __s32 absfuzz[64]; __s32 absflat[64]; }
    raw = pointer.pack_uinput_user_dev("fm", {0: -1, 1: 0}, {0: 1919, 1: 1079})
    assert len(raw) == 80 + 8 + 4 + 4 * 64 * 4 == 1116
    assert raw[0:80] == b"fm" + bytes(78)
    assert raw[80:88] == _u16(0x06) + _u16(0) + _u16(0) + _u16(1)
    assert raw[88:92] == bytes(4)
    absmax, absmin = 92, 92 + 256
    assert raw[absmax : absmax + 8] == _s32(1919) + _s32(1079)
    assert raw[absmin : absmin + 8] == _s32(-1) + _s32(0)
    assert raw[absmax + 8 : absmin] == bytes(256 - 8)
    assert raw[absmin + 8 :] == bytes(1116 - absmin - 8)


# -- uinput backend ----------------------------------------------------------------


def test_uinput_absent_gives_a_clear_error(tmp_path, monkeypatch):
    missing = tmp_path / "uinput"
    monkeypatch.setattr(pointer, "UINPUT_PATH", str(missing))
    with pytest.raises(PointerError, match=rf"{missing} does not exist.*modprobe uinput"):
        pointer.UinputBackend()
    with pytest.raises(PointerError, match="does not exist"):
        pointer.make_backend("uinput", screen=(800, 600))


def test_uinput_not_writable_gives_the_permission_hint(tmp_path, monkeypatch):
    dev = tmp_path / "uinput"
    dev.write_bytes(b"")
    real_open = os.open

    def deny(path: Any, *args: Any, **kw: Any) -> int:
        if os.fspath(path) == str(dev):
            raise PermissionError(errno.EACCES, "Permission denied", str(dev))
        return real_open(path, *args, **kw)

    monkeypatch.setattr(pointer.os, "open", deny)
    with pytest.raises(PointerError, match=rf"{dev} is not writable.*udev.*input"):
        pointer.UinputBackend(path=str(dev))


def test_uinput_on_a_file_that_is_not_a_device(tmp_path):
    dev = tmp_path / "uinput"
    dev.write_bytes(b"")
    with pytest.raises(PointerError, match=rf"{dev} is not a usable uinput device"):
        pointer.UinputBackend(path=str(dev))


class FakeFcntl:
    """Stands in for fcntl: records the ioctls; optionally no UI_DEV_SETUP."""

    def __init__(self, legacy: bool = False) -> None:
        self.legacy = legacy
        self.calls: list[tuple[int, Any]] = []

    def ioctl(self, fd: int, request: int, arg: Any = 0) -> int:
        if self.legacy and request in (pointer.UI_DEV_SETUP, pointer.UI_ABS_SETUP):
            raise OSError(errno.EINVAL, "Invalid argument")
        self.calls.append((request, arg))
        return 0


@pytest.mark.parametrize("legacy", [False, True])
def test_uinput_setup_sequence_and_written_events(tmp_path, monkeypatch, legacy):
    fake = FakeFcntl(legacy)
    monkeypatch.setitem(sys.modules, "fcntl", fake)
    dev = tmp_path / "uinput"
    dev.write_bytes(b"")
    be = pointer.UinputBackend(screen=(800, 600), path=str(dev))
    assert be.screen_size == (800, 600)
    setup = [
        (pointer.UI_SET_EVBIT, pointer.EV_KEY),
        (pointer.UI_SET_KEYBIT, pointer.BTN_LEFT),
        (pointer.UI_SET_KEYBIT, pointer.BTN_MIDDLE),
        (pointer.UI_SET_KEYBIT, pointer.BTN_RIGHT),
        (pointer.UI_SET_EVBIT, pointer.EV_ABS),
        (pointer.UI_SET_ABSBIT, pointer.ABS_X),
        (pointer.UI_SET_ABSBIT, pointer.ABS_Y),
    ]
    if not legacy:
        setup += [
            (pointer.UI_DEV_SETUP, pointer.pack_uinput_setup("fingermouse virtual pointer")),
            (pointer.UI_ABS_SETUP, pointer.pack_uinput_abs_setup(pointer.ABS_X, 0, 799)),
            (pointer.UI_ABS_SETUP, pointer.pack_uinput_abs_setup(pointer.ABS_Y, 0, 599)),
        ]
    assert fake.calls == [*setup, (pointer.UI_DEV_CREATE, 0)]
    driver = PointerDriver(be)
    for e in [cursor(5, 7), *click(5, 7)]:
        driver.handle(e)
    driver.close()
    be.close()
    be.close()
    assert fake.calls[-1] == (pointer.UI_DEV_DESTROY, 0)
    data = dev.read_bytes()
    if legacy:
        head = pointer.pack_uinput_user_dev(
            "fingermouse virtual pointer", {0: 0, 1: 0}, {0: 799, 1: 599}
        )
        assert data[: len(head)] == head
        data = data[len(head) :]
    size = pointer.INPUT_EVENT.size
    events = [pointer.INPUT_EVENT.unpack(data[i : i + size])[2:] for i in range(0, len(data), size)]
    move = [(3, 0, 5), (3, 1, 7), (0, 0, 0)]
    assert events == [
        *move,  # cursor
        *move,  # down: move, then press
        (1, 0x110, 1),
        (0, 0, 0),
        *move,  # up: move, then release
        (1, 0x110, 0),
        (0, 0, 0),
    ]


@pytest.mark.skipif(
    not (os.path.exists("/dev/uinput") and os.access("/dev/uinput", os.W_OK)),
    reason="/dev/uinput is absent or not writable here (optional real-device test)",
)
def test_uinput_real_device():
    be = pointer.UinputBackend(screen=(800, 600), name="fingermouse pointer test")
    try:
        be.move(10, 20)
        be.press(1)
        be.release(1)
        devices = Path("/proc/bus/input/devices")
        if devices.exists():
            assert "fingermouse pointer test" in devices.read_text()
    finally:
        be.close()


# -- x11 backend: errors ---------------------------------------------------------


def test_x11_without_python_xlib_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "Xlib", None)
    with pytest.raises(PointerError, match=r"pip install 'fingermouse\[x11\]'"):
        pointer.X11Backend(":0")


def test_x11_without_display_names_the_variable(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(PointerError, match=r"\$DISPLAY is not set"):
        pointer.X11Backend()


def _unused_display() -> int:
    for n in random.Random().sample(range(200, 1000), 800):
        if not (Path(f"/tmp/.X{n}-lock").exists() or Path(f"/tmp/.X11-unix/X{n}").exists()):
            return n
    raise RuntimeError("no free X display number")


def test_x11_no_server_gives_a_clear_error(monkeypatch):
    n = _unused_display()
    monkeypatch.setenv("DISPLAY", f":{n}")
    with pytest.raises(PointerError, match=rf"cannot open the X display ':{n}' \(\$DISPLAY\)"):
        pointer.X11Backend()
    # the command line: exit status 1 and the message on stderr
    done = subprocess.run(
        [sys.executable, "-m", "services.pointer", "--events", "ipc:///nonexistent/ev"],
        env={**os.environ, "DISPLAY": f":{n}"},
        capture_output=True,
        text=True,
        timeout=30,
        cwd=REPO,
    )
    assert done.returncode == 1, done.stderr
    assert f"cannot open the X display ':{n}'" in done.stderr
    assert "$DISPLAY" in done.stderr


# -- x11 backend under a real Xvfb -------------------------------------------------


def _read_display_number(fd: int, timeout: float) -> str:
    """The line Xvfb writes to ``-displayfd`` once it accepts clients ("" on
    EOF or timeout). Read it to its newline: Xvfb dies if the pipe closes
    before it has written everything."""
    data = b""
    deadline = time.monotonic() + timeout
    while not data.endswith(b"\n"):
        left = deadline - time.monotonic()
        if left <= 0 or not select.select([fd], [], [], left)[0]:
            return ""
        chunk = os.read(fd, 32)
        if not chunk:
            return ""
        data += chunk
    return data.decode().strip()


@pytest.fixture(scope="module")
def xserver():
    """A private Xvfb 1024x768 on a free display, and a connection to it with
    a window over the whole screen that receives the button events."""
    if XVFB is None:
        pytest.skip("the Xvfb binary is not installed (apt-get install xvfb)")
    from Xlib import X, display

    proc = None
    for _ in range(5):
        n = _unused_display()
        r, w = os.pipe()
        proc = subprocess.Popen(
            [XVFB, f":{n}", "-screen", "0", f"{SCREEN[0]}x{SCREEN[1]}x24"]
            + ["-nolisten", "tcp", "-noreset", "-displayfd", str(w)],
            pass_fds=(w,),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.close(w)
        try:
            ready = _read_display_number(r, timeout=10) == str(n)
        finally:
            os.close(r)
        if ready:
            break
        proc.kill()  # display taken meanwhile (EOF) or not up within 10 s
        proc.wait(5)
        proc = None
    assert proc is not None, "Xvfb did not start"
    name = f":{n}"
    d = display.Display(name)
    try:
        screen = d.screen()
        assert (screen.width_in_pixels, screen.height_in_pixels) == SCREEN
        win = screen.root.create_window(
            0,
            0,
            SCREEN[0],
            SCREEN[1],
            0,
            0,
            X.InputOnly,
            X.CopyFromParent,
            event_mask=X.ButtonPressMask | X.ButtonReleaseMask,
            override_redirect=True,
        )
        win.map()
        d.sync()
        yield XServer(name, d, screen.root)
    finally:
        d.close()
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


class XServer:
    def __init__(self, name: str, d: Any, root: Any) -> None:
        self.name = name
        self.d = d
        self.root = root

    def pointer(self) -> tuple[int, int, bool]:
        """Position and whether button 1 is down, from the server."""
        from Xlib import X

        p = self.root.query_pointer()
        return p.root_x, p.root_y, bool(p.mask & X.Button1Mask)

    def button_events(self) -> list[tuple[str, int, int, int]]:
        """The ButtonPress/ButtonRelease events received so far."""
        from Xlib import X

        self.d.sync()
        out = []
        while self.d.pending_events():
            ev = self.d.next_event()
            if ev.type in (X.ButtonPress, X.ButtonRelease):
                kind = "press" if ev.type == X.ButtonPress else "release"
                out.append((kind, ev.detail, ev.root_x, ev.root_y))
        return out


def _short_dir(tmp_path: Path) -> tuple[Path, bool]:
    if len(str(tmp_path)) < 70:
        return tmp_path, False
    return Path(tempfile.mkdtemp(prefix="fm-ptr-")), True


class PointerProcess:
    """A ``fingermouse pointer`` subprocess fed by a real events XPUB."""

    def __init__(self, xs: XServer, tmp_path: Path, *extra: str) -> None:
        self.xs = xs
        self.dir, self._own_dir = _short_dir(tmp_path)
        self.ctx = zmq.Context()
        self.sock, self.endpoint = bus.make_event_publisher(
            self.ctx, f"ipc://{self.dir}/events-{os.getpid()}"
        )
        self.log = open(tmp_path / "pointer.log", "w+")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "fingermouse.cli", "pointer", "--events", self.endpoint]
            + ["--backend", "x11", "-v", *extra],
            env={**os.environ, "DISPLAY": xs.name},
            stdout=subprocess.DEVNULL,
            stderr=self.log,
            cwd=REPO,
        )
        self._wait_subscribed()

    def stderr(self) -> str:
        self.log.seek(0)
        return self.log.read()

    def _wait_subscribed(self) -> None:
        """Until the subscriber's subscriptions (one per topic) reached the XPUB."""
        n = 0
        deadline = time.monotonic() + 15
        while n < len(pointer.TOPICS):
            assert self.proc.poll() is None, f"pointer exited early:\n{self.stderr()}"
            assert time.monotonic() < deadline, f"pointer never subscribed:\n{self.stderr()}"
            if self.sock.poll(50, zmq.POLLIN):
                n += bus.drain_subscriptions(self.sock)

    def send(self, *events: schemas.BusEvent) -> None:
        bus.drain_subscriptions(self.sock)  # (re)subscriptions; not needed here
        for e in events:
            bus.send_event(self.sock, e)

    def wait_for(self, what: str, check: Any, resend: Any = None, timeout: float = 5.0) -> Any:
        """Poll the X server until ``check(state)``; optionally resend events."""
        deadline = time.monotonic() + timeout
        while True:
            state = self.xs.pointer()
            if check(state):
                return state
            assert self.proc.poll() is None, f"pointer exited:\n{self.stderr()}"
            assert time.monotonic() < deadline, f"{what}: X pointer is {state}\n{self.stderr()}"
            if resend is not None:
                self.send(*resend)
            time.sleep(0.02)

    def settle(self, x: int, y: int) -> None:
        """A marker: move to (x, y) and wait until the X server shows it. The
        process handles events in order, so everything sent before is done."""
        self.send(cursor(x, y))
        self.wait_for(f"move to {(x, y)}", lambda s: s[:2] == (x, y), resend=[cursor(x, y)])

    def stop(self, sig: int = signal.SIGINT) -> int:
        try:
            if self.proc.poll() is None:
                self.proc.send_signal(sig)
            return self.proc.wait(10)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait(5)
            self.sock.close(linger=0)
            self.ctx.term()
            self.log.close()
            if self._own_dir:
                shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture(scope="module")
def running(xserver, tmp_path_factory):
    """One pointer process for the button tests (they leave no button held).
    Their presses come faster than the default press-rate limit allows when
    the tests run back to back, so the limit is off here; it has tests of its
    own (tests/test_reliability_pointer.py)."""
    proc = PointerProcess(xserver, tmp_path_factory.mktemp("pointer"), "--max-press-rate", "0")
    proc.settle(3, 4)
    xserver.button_events()
    try:
        yield proc
    finally:
        code = proc.stop(signal.SIGINT)
        assert code == 0, "pointer did not exit cleanly on SIGINT"


def test_x11_pointer_follows_cursor_events(running, xserver):
    for x, y in [(0, 0), (1023, 767), (100, 200), (512.4, 383.6)]:
        running.send(cursor(x, y))
        want = (round(x), round(y))
        assert running.wait_for(f"cursor {want}", lambda s, w=want: s[:2] == w)[2] is False
    running.send(cursor(-50, 5000))  # clamped to the screen
    running.wait_for("clamped", lambda s: s[:2] == (0, 767))
    assert xserver.button_events() == []


def test_x11_click_is_one_press_and_one_release(running, xserver):
    running.settle(300, 400)
    # garbage on the bus does not stop the process
    running.sock.send_multipart([b"gesture", b"{not json"])
    running.sock.send_multipart([b"bogus", b"{}"])
    running.send(gesture("down", 300, 400))
    running.wait_for("button held", lambda s: s == (300, 400, True))
    running.send(*click(300, 400)[1:])
    running.settle(310, 410)
    assert xserver.pointer() == (310, 410, False)
    assert xserver.button_events() == [("press", 1, 300, 400), ("release", 1, 300, 400)]


def test_x11_double_click_is_two_presses_and_two_releases(running, xserver):
    running.settle(500, 300)
    running.send(*double_click(500, 300))
    running.settle(501, 301)
    assert xserver.button_events() == [("press", 1, 500, 300), ("release", 1, 500, 300)] * 2


def test_x11_drag_holds_the_button_while_moving(running, xserver):
    running.settle(100, 100)
    events = drag((100, 100), (610, 510))
    running.send(*events[:2])
    running.wait_for("drag held", lambda s: s == (100, 100, True))
    running.send(*events[2:4])
    running.wait_for("dragging", lambda s: s == (610, 510, True))
    running.send(*events[4:], cursor(610, 510))
    running.wait_for("dropped", lambda s: s == (610, 510, False))
    running.settle(611, 511)
    assert xserver.button_events() == [("press", 1, 100, 100), ("release", 1, 610, 510)]


def test_x11_lost_releases_the_held_button(running, xserver):
    running.settle(200, 250)
    running.send(gesture("down", 200, 250))
    running.wait_for("held", lambda s: s == (200, 250, True))
    running.send(tracking("lost", 200, 250))  # no up: the lost event must release
    running.wait_for("released", lambda s: s == (200, 250, False))
    running.send(tracking("found", 200, 250), gesture("up", 200, 250), gesture("click", 200, 250))
    running.settle(201, 251)
    assert xserver.button_events() == [("press", 1, 200, 250), ("release", 1, 200, 250)]


def test_x11_sigterm_exits_cleanly_and_releases(xserver, tmp_path):
    proc = PointerProcess(xserver, tmp_path)
    try:
        proc.settle(700, 600)
        xserver.button_events()
        proc.send(gesture("down", 700, 600))
        proc.wait_for("held", lambda s: s == (700, 600, True))
    finally:
        code = proc.stop(signal.SIGTERM)
    assert code == 0
    assert xserver.pointer() == (700, 600, False)
    assert xserver.button_events() == [("press", 1, 700, 600), ("release", 1, 700, 600)]

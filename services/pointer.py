"""Pointer output: bus events onto the desktop pointer (``fingermouse pointer``).

::

    fingermouse pointer --events ENDPOINT [--backend x11|uinput]
        [--display :N] [--screen WxH] [--input-screen WxH]

Subscribes to the ``cursor``, ``gesture``, ``tracking`` and ``status``
events of a tracker worker (``docs/protocol.md``) and turns them into real
pointer actions (``docs/pointer.md``):

* ``cursor`` moves the pointer to ``(x, y)`` (screen px);
* ``gesture`` ``down`` moves to ``(x, y)`` and presses the button, ``up``
  moves to ``(x, y)`` (a drag's drop point) and releases it. ``click``,
  ``double_click``, ``drag_start`` and ``drag_end`` are derived from those
  downs and ups and are ignored, so a click is exactly one press and one
  release and a double click exactly two;
* ``tracking`` ``lost``, the worker's final ``status`` (``ended``) or a
  ``waiting`` one (a restarted worker), a fatal ``error``, an event of
  another stream than the press's, a silent connection and the end of this
  process release a held button;
* safety limits (``docs/reliability.md``): a button held longer than
  ``max_hold_s`` without the pointer moving is released (a stuck ``down``,
  heartbeats still coming), and presses beyond ``max_press_rate`` per second
  (after a burst of ``press_burst``) are ignored, so a flood of ``down`` /
  ``up`` events cannot click hundreds of times.

Three parts: :class:`PointerDriver` (pure: events in, ``move`` / ``press`` /
``release`` calls on a backend out), the backends :class:`X11Backend` (XTEST
through python-xlib, an optional dependency: ``pip install
'fingermouse[x11]'``) and :class:`UinputBackend` (a virtual absolute pointer
on ``/dev/uinput``, standard library only), and :func:`run_cli`.
"""

from __future__ import annotations

import argparse
import errno
import logging
import math
import os
import struct
import sys
import threading
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

log = logging.getLogger("fingermouse.pointer")

__all__ = [
    "BACKENDS",
    "BUTTONS",
    "TOPICS",
    "UINPUT_PATH",
    "Backend",
    "PointerDriver",
    "PointerError",
    "UinputBackend",
    "X11Backend",
    "add_cli_arguments",
    "main",
    "make_backend",
    "parse_size",
    "run_cli",
]

#: backend names of ``--backend``
BACKENDS = ("x11", "uinput")
#: topics the pointer subscribes to
TOPICS = ("cursor", "gesture", "tracking", "status")
#: gesture ``button`` field -> X button number (1 left, 2 middle, 3 right)
BUTTONS: dict[str, int] = {"left": 1, "middle": 2, "right": 3}
#: default ``--screen`` of the uinput backend: the tracker's default screen
DEFAULT_UINPUT_SCREEN = (1920, 1080)
#: default ``--max-hold``: a press longer than this without the pointer moving
#: is released, s (the gesture layer's hold_s of 0.75 s plus 4 s)
DEFAULT_MAX_HOLD_S = 4.75
#: default ``--max-press-rate``: sustained presses per second at most
DEFAULT_MAX_PRESS_RATE = 4.0
#: default burst of presses allowed above the sustained rate (a double click is 2)
DEFAULT_PRESS_BURST = 4


class PointerError(RuntimeError):
    """A backend that cannot be used (missing library, no X server, no
    ``/dev/uinput``, ...); the message says what to do."""


class Backend(Protocol):
    """What :class:`PointerDriver` drives: integer screen pixels, X button
    numbers (1 left, 2 middle, 3 right)."""

    #: ``(width, height)`` of the output screen, px
    screen_size: tuple[int, int]

    def move(self, x: int, y: int) -> None: ...

    def press(self, button: int) -> None: ...

    def release(self, button: int) -> None: ...

    def close(self) -> None: ...


# ---------------------------------------------------------------------------
# the driver (pure)
# ---------------------------------------------------------------------------


def _field(event: Any, name: str) -> Any:
    if isinstance(event, Mapping):
        return event.get(name)
    return getattr(event, name, None)


def _finite(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        v = float(value)
    except OverflowError:  # an int beyond float range
        return None
    return v if math.isfinite(v) else None


class PointerDriver:
    """Turns bus events into ``move`` / ``press`` / ``release`` calls.

    Parameters
    ----------
    backend : Backend
        Gets integer screen pixels in ``[0, W-1] x [0, H-1]`` of ``screen``.
    screen : (int, int), optional
        Output screen ``(width, height)``; default ``backend.screen_size``.
    input_screen : (int, int), optional
        The screen the tracker maps to (its ``screen`` mouse option). When
        given, event coordinates are scaled from ``[0, Wi-1] x [0, Hi-1]`` to
        the output screen; otherwise they are used as they are. Either way
        they are rounded and clamped to the output screen.
    max_hold_s : float or None
        A button held this long without the pointer moving is released
        (None: never). A drag that keeps moving is not cut.
    max_press_rate : float or None
        Presses per second allowed on average (None: no limit); a ``down``
        beyond it is ignored (counted in :attr:`limited`).
    press_burst : int
        Presses allowed at once above the average rate.
    clock : callable, optional
        Monotonic seconds (default ``time.monotonic``).

    Events are the models of :mod:`services.schemas` (or mappings with the
    same fields). Anything else -- other topics, unknown kinds or buttons,
    missing or non-finite coordinates -- is ignored and counted in
    :attr:`ignored`. A ``down`` while that button is already held and an
    ``up`` while it is not are ignored too, so no press or release is ever
    sent twice.
    """

    def __init__(
        self,
        backend: Backend,
        screen: Sequence[int] | None = None,
        input_screen: Sequence[int] | None = None,
        *,
        max_hold_s: float | None = DEFAULT_MAX_HOLD_S,
        max_press_rate: float | None = DEFAULT_MAX_PRESS_RATE,
        press_burst: int = DEFAULT_PRESS_BURST,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if max_hold_s is not None and not (math.isfinite(max_hold_s) and max_hold_s > 0):
            raise ValueError(f"max_hold_s must be a positive number or None: {max_hold_s}")
        if max_press_rate is not None and not (
            math.isfinite(max_press_rate) and max_press_rate > 0
        ):
            raise ValueError(f"max_press_rate must be a positive number or None: {max_press_rate}")
        if press_burst < 1:
            raise ValueError(f"press_burst must be >= 1: {press_burst}")
        self.max_hold_s = None if max_hold_s is None else float(max_hold_s)
        self.max_press_rate = None if max_press_rate is None else float(max_press_rate)
        self.press_burst = int(press_burst)
        self.clock = clock
        self._tokens = float(self.press_burst)
        self._tokens_t = clock()
        #: when the held button(s) last pressed or moved (monotonic s)
        self._active_t = 0.0
        #: (stream, worker) of the event that pressed the held button(s)
        self.press_origin: Any = None
        #: presses refused by the rate limit, and releases forced by max_hold_s
        self.limited = 0
        self.timeouts = 0
        size = tuple(screen) if screen is not None else tuple(backend.screen_size)
        if len(size) != 2 or min(size) < 1:
            raise ValueError(f"screen must be (width, height) >= 1: {size}")
        if input_screen is not None and (len(input_screen) != 2 or min(input_screen) < 1):
            raise ValueError(f"input_screen must be (width, height) >= 1: {input_screen}")
        self.backend = backend
        self.screen = (int(size[0]), int(size[1]))
        self.input_screen = (
            (int(input_screen[0]), int(input_screen[1])) if input_screen is not None else None
        )
        #: buttons currently pressed by this driver
        self.held: set[int] = set()
        self.presses = 0
        self.releases = 0
        self.moves = 0
        self.ignored = 0
        #: last position sent to the backend
        self.position: tuple[int, int] | None = None

    # -- mapping ---------------------------------------------------------------

    def map_point(self, x: float, y: float) -> tuple[int, int]:
        """Screen pixel of an event's ``(x, y)``: scaled (with
        ``input_screen``), rounded, clamped to the output screen."""
        w, h = self.screen
        if self.input_screen is not None:
            wi, hi = self.input_screen
            x = x * (w - 1) / (wi - 1) if wi > 1 else 0.0
            y = y * (h - 1) / (hi - 1) if hi > 1 else 0.0
        return (min(max(round(x), 0), w - 1), min(max(round(y), 0), h - 1))

    def _point(self, event: Any) -> tuple[int, int] | None:
        x, y = _finite(_field(event, "x")), _finite(_field(event, "y"))
        if x is None or y is None:
            return None
        return self.map_point(x, y)

    # -- actions ---------------------------------------------------------------

    def _move(self, point: tuple[int, int]) -> None:
        if self.held and point != self.position:
            self._active_t = self.clock()  # a moving drag is not a stuck button
        self.backend.move(*point)
        self.position = point
        self.moves += 1

    def _allow_press(self) -> bool:
        if self.max_press_rate is None:
            return True
        now = self.clock()
        self._tokens = min(
            float(self.press_burst), self._tokens + (now - self._tokens_t) * self.max_press_rate
        )
        self._tokens_t = now
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True

    def _press(self, button: int, origin: Any = None) -> None:
        if button in self.held:
            log.debug("button %d already held; down ignored", button)
            return
        if not self._allow_press():
            self.limited += 1
            if self.limited == 1 or self.limited % 100 == 0:
                log.warning(
                    "more than %.1f presses per second: down ignored (%d so far)",
                    self.max_press_rate,
                    self.limited,
                )
            return
        self.backend.press(button)
        self.held.add(button)
        self.presses += 1
        self._active_t = self.clock()
        self.press_origin = origin

    def _release(self, button: int) -> None:
        if button not in self.held:
            log.debug("button %d not held; up ignored", button)
            return
        self.held.discard(button)  # first: never released twice, even if release fails
        self.releases += 1
        self.backend.release(button)

    def release_all(self, why: str = "") -> None:
        """Release every held button (finger lost, worker ended, shutdown)."""
        for button in sorted(self.held):
            log.info("releasing button %d%s", button, f" ({why})" if why else "")
            self._release(button)

    def tick(self) -> None:
        """Release a button held longer than ``max_hold_s`` without the pointer
        moving; call it regularly (:func:`run_cli` does, every 0.2 s, and
        :meth:`handle` on every event)."""
        if (
            self.held
            and self.max_hold_s is not None
            and self.clock() - self._active_t > self.max_hold_s
        ):
            self.timeouts += 1
            log.warning("a button was held %.1f s without moving: released", self.max_hold_s)
            self.release_all(f"held longer than {self.max_hold_s:g} s")

    def _ignore(self, event: Any, why: str) -> None:
        self.ignored += 1
        log.debug("ignored event (%s): %.200r", why, event)

    def handle(self, event: Any) -> None:
        """Apply one event (see the class doc); never raises for a bad event."""
        topic = _field(event, "type")
        kind = _field(event, "kind")
        self.tick()
        origin = (_field(event, "stream"), _field(event, "worker"))
        if self.held and origin != self.press_origin:
            # another stream (a restarted source) or another worker (one
            # restarted after a crash): what pressed the button never sends its up
            self.release_all("the stream or the worker changed")
        if topic == "cursor":
            point = self._point(event)
            if point is None:
                return self._ignore(event, "no finite x, y")
            self._move(point)
        elif topic == "gesture":
            if kind not in ("down", "up"):
                if kind in ("click", "double_click", "drag_start", "drag_end"):
                    return None  # derived from down / up: no button action of their own
                return self._ignore(event, f"unknown gesture kind {kind!r}")
            name = _field(event, "button")
            if name is None:
                name = "left"
            button = BUTTONS.get(name) if isinstance(name, str) else None
            point = self._point(event)
            if button is None or point is None:
                return self._ignore(event, "bad button or position")
            self._move(point)
            if kind == "down":
                self._press(button, origin)
            else:
                self._release(button)
        elif topic == "tracking":
            if kind == "lost":
                self.release_all("finger lost")
            elif kind != "found":
                self._ignore(event, f"unknown tracking kind {kind!r}")
        elif topic == "status":
            state = _field(event, "state")
            if state == "ended":
                self.release_all("worker ended")
            elif state == "waiting":  # a worker (re)started: it holds no press
                self.release_all("worker waiting")
        elif topic == "error":
            if _field(event, "fatal") is True:
                self.release_all("fatal worker error")
        elif topic != "finger":
            self._ignore(event, f"unknown topic {topic!r}")
        return None

    def close(self) -> None:
        """Release held buttons (the backend stays open; close it yourself)."""
        self.release_all("shutdown")


# ---------------------------------------------------------------------------
# X11 backend (XTEST through python-xlib)
# ---------------------------------------------------------------------------


class X11Backend:
    """The real X pointer, through the XTEST extension (python-xlib).

    Parameters
    ----------
    display : str, optional
        X display name (``:0``); default ``$DISPLAY``.

    Raises
    ------
    PointerError
        python-xlib is not installed, the display cannot be opened, or it has
        no XTEST extension.
    """

    def __init__(self, display: str | None = None) -> None:
        try:
            from Xlib import X
            from Xlib import display as xdisplay
            from Xlib import error as xerror
            from Xlib.ext import xtest
        except ImportError:
            raise PointerError(
                "the x11 backend needs python-xlib: pip install 'fingermouse[x11]'"
            ) from None
        name = display or os.environ.get("DISPLAY") or None
        if name is None:
            raise PointerError("no X display: $DISPLAY is not set (or pass --display :N)")
        problem = None
        # a failed connect leaves python-xlib's socket to the garbage collector
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ResourceWarning)
            try:
                self._d = xdisplay.Display(name)
            except (xerror.DisplayError, OSError) as exc:
                problem = str(exc)
        if problem is not None:
            src = "--display" if display else "$DISPLAY"
            raise PointerError(
                f"cannot open the X display {name!r} ({src}): {problem}; "
                "is an X server running there? (set $DISPLAY or pass --display :N)"
            )
        if not self._d.has_extension("XTEST"):
            self._d.close()
            raise PointerError(f"the X server {name!r} has no XTEST extension")
        self._X = X
        self._xtest = xtest
        self.display_name = name
        screen = self._d.screen()
        self.root = screen.root
        self.screen_size = (int(screen.width_in_pixels), int(screen.height_in_pixels))
        self._closed = False

    def move(self, x: int, y: int) -> None:
        self._xtest.fake_input(self._d, self._X.MotionNotify, x=x, y=y, root=self.root)
        self._d.sync()

    def press(self, button: int) -> None:
        self._xtest.fake_input(self._d, self._X.ButtonPress, button)
        self._d.sync()

    def release(self, button: int) -> None:
        self._xtest.fake_input(self._d, self._X.ButtonRelease, button)
        self._d.sync()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._d.close()


# ---------------------------------------------------------------------------
# uinput backend (standard library only)
# ---------------------------------------------------------------------------

#: the uinput device node (module attribute so that tests can point it elsewhere)
UINPUT_PATH = "/dev/uinput"

# linux/input-event-codes.h
EV_SYN = 0x00
EV_KEY = 0x01
EV_ABS = 0x03
SYN_REPORT = 0
ABS_X = 0x00
ABS_Y = 0x01
BTN_LEFT = 0x110
BTN_RIGHT = 0x111
BTN_MIDDLE = 0x112
BUS_VIRTUAL = 0x06
#: X button number -> evdev key code
EVDEV_BUTTONS = {1: BTN_LEFT, 2: BTN_MIDDLE, 3: BTN_RIGHT}

UINPUT_MAX_NAME_SIZE = 80
ABS_CNT = 0x40

# asm-generic/ioctl.h (x86, arm, arm64, riscv, ...; not alpha/mips/powerpc/sparc)
_IOC_NRBITS, _IOC_TYPEBITS, _IOC_SIZEBITS = 8, 8, 14
_IOC_NRSHIFT = 0
_IOC_TYPESHIFT = _IOC_NRSHIFT + _IOC_NRBITS
_IOC_SIZESHIFT = _IOC_TYPESHIFT + _IOC_TYPEBITS
_IOC_DIRSHIFT = _IOC_SIZESHIFT + _IOC_SIZEBITS
IOC_NONE, IOC_WRITE, IOC_READ = 0, 1, 2

#: struct input_event {struct timeval time; __u16 type; __u16 code; __s32 value;}
#: (native longs: 24 bytes on 64-bit, 16 on 32-bit)
INPUT_EVENT = struct.Struct("@llHHi")
#: struct input_id {__u16 bustype, vendor, product, version;}
INPUT_ID = struct.Struct("=HHHH")
#: struct uinput_setup {struct input_id id; char name[80]; __u32 ff_effects_max;}
UINPUT_SETUP = struct.Struct(f"=HHHH{UINPUT_MAX_NAME_SIZE}sI")
#: struct uinput_abs_setup {__u16 code; struct input_absinfo absinfo;}
#: (absinfo: __s32 value, minimum, maximum, fuzz, flat, resolution; 2 pad bytes before it)
UINPUT_ABS_SETUP = struct.Struct("=H2x6i")
#: struct uinput_user_dev {char name[80]; struct input_id id; __u32 ff_effects_max;
#: __s32 absmax[64], absmin[64], absfuzz[64], absflat[64];} (the legacy setup)
UINPUT_USER_DEV = struct.Struct(f"={UINPUT_MAX_NAME_SIZE}sHHHHI{4 * ABS_CNT}i")


def ioc(direction: int, type_: int | str, nr: int, size: int) -> int:
    """An ioctl request number, as the kernel's ``_IOC`` (asm-generic)."""
    t = ord(type_) if isinstance(type_, str) else type_
    if not (0 <= nr < 1 << _IOC_NRBITS and 0 <= t < 1 << _IOC_TYPEBITS):
        raise ValueError("ioctl type and nr are 8-bit")
    if not 0 <= size < 1 << _IOC_SIZEBITS:
        raise ValueError(f"ioctl size {size} does not fit {_IOC_SIZEBITS} bits")
    return (
        (direction << _IOC_DIRSHIFT)
        | (t << _IOC_TYPESHIFT)
        | (nr << _IOC_NRSHIFT)
        | (size << _IOC_SIZESHIFT)
    )


def io(type_: int | str, nr: int) -> int:
    """``_IO(type, nr)``."""
    return ioc(IOC_NONE, type_, nr, 0)


def iow(type_: int | str, nr: int, size: int) -> int:
    """``_IOW(type, nr, size)`` (``size`` in bytes, i.e. ``sizeof``)."""
    return ioc(IOC_WRITE, type_, nr, size)


def ior(type_: int | str, nr: int, size: int) -> int:
    """``_IOR(type, nr, size)``."""
    return ioc(IOC_READ, type_, nr, size)


_C_INT = struct.calcsize("i")
# linux/uinput.h
UI_DEV_CREATE = io("U", 1)
UI_DEV_DESTROY = io("U", 2)
UI_DEV_SETUP = iow("U", 3, UINPUT_SETUP.size)
UI_ABS_SETUP = iow("U", 4, UINPUT_ABS_SETUP.size)
UI_GET_VERSION = ior("U", 45, _C_INT)
UI_SET_EVBIT = iow("U", 100, _C_INT)
UI_SET_KEYBIT = iow("U", 101, _C_INT)
UI_SET_ABSBIT = iow("U", 103, _C_INT)


def _name_bytes(name: str) -> bytes:
    raw = name.encode("utf-8")[: UINPUT_MAX_NAME_SIZE - 1]
    return raw  # struct pads with NULs to 80 bytes (NUL-terminated)


def pack_input_event(type_: int, code: int, value: int) -> bytes:
    """A ``struct input_event`` with a zero timestamp (the kernel stamps it)."""
    return INPUT_EVENT.pack(0, 0, type_, code, value)


def pack_uinput_setup(
    name: str, vendor: int = 0, product: int = 0, version: int = 1, bustype: int = BUS_VIRTUAL
) -> bytes:
    """A ``struct uinput_setup`` (for ``UI_DEV_SETUP``, kernel >= 4.5)."""
    return UINPUT_SETUP.pack(bustype, vendor, product, version, _name_bytes(name), 0)


def pack_uinput_abs_setup(
    code: int,
    minimum: int,
    maximum: int,
    value: int = 0,
    fuzz: int = 0,
    flat: int = 0,
    resolution: int = 0,
) -> bytes:
    """A ``struct uinput_abs_setup`` (for ``UI_ABS_SETUP``)."""
    return UINPUT_ABS_SETUP.pack(code, value, minimum, maximum, fuzz, flat, resolution)


def pack_uinput_user_dev(
    name: str,
    absmin: Mapping[int, int],
    absmax: Mapping[int, int],
    vendor: int = 0,
    product: int = 0,
    version: int = 1,
    bustype: int = BUS_VIRTUAL,
) -> bytes:
    """A legacy ``struct uinput_user_dev`` (written to the device before
    ``UI_DEV_CREATE`` on kernels without ``UI_DEV_SETUP``)."""
    arrays = [[0] * ABS_CNT for _ in range(4)]  # absmax, absmin, absfuzz, absflat
    for code, v in absmax.items():
        arrays[0][code] = v
    for code, v in absmin.items():
        arrays[1][code] = v
    flat = [v for a in arrays for v in a]
    return UINPUT_USER_DEV.pack(_name_bytes(name), bustype, vendor, product, version, 0, *flat)


class UinputBackend:
    """A virtual absolute pointer device (``/dev/uinput``): ``ABS_X`` in
    ``[0, W-1]``, ``ABS_Y`` in ``[0, H-1]``, left/middle/right buttons. The
    compositor (libinput, X or Wayland) maps the axes onto the whole desktop.

    Raises
    ------
    PointerError
        ``/dev/uinput`` does not exist (module not loaded), is not writable
        (permissions: udev rule / ``input`` group), or is not a uinput device.
    """

    def __init__(
        self,
        screen: Sequence[int] = DEFAULT_UINPUT_SCREEN,
        path: str | None = None,
        name: str = "fingermouse virtual pointer",
    ) -> None:
        import fcntl

        self._fcntl = fcntl
        self.path = path if path is not None else UINPUT_PATH
        self.screen_size = (int(screen[0]), int(screen[1]))
        if min(self.screen_size) < 1:
            raise ValueError(f"screen must be (width, height) >= 1: {screen}")
        if not os.path.exists(self.path):
            raise PointerError(
                f"{self.path} does not exist: load the uinput kernel module "
                "('sudo modprobe uinput'; to load it at boot, add 'uinput' to "
                "/etc/modules-load.d/uinput.conf), or use --backend x11"
            )
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_NONBLOCK | os.O_CLOEXEC)
        except PermissionError:
            raise PointerError(
                f"{self.path} is not writable by this user (uid {os.getuid()}): add a udev "
                'rule such as KERNEL=="uinput", GROUP="input", MODE="0660" '
                "(/etc/udev/rules.d/99-uinput.rules, then 'sudo udevadm trigger') and "
                "join the input group, or use --backend x11"
            ) from None
        except OSError as exc:
            raise PointerError(f"cannot open {self.path}: {exc.strerror or exc}") from None
        self._created = False
        try:
            self._setup(name)
        except OSError as exc:
            os.close(self._fd)
            raise PointerError(
                f"{self.path} is not a usable uinput device: {exc.strerror or exc}"
            ) from None

    def _ioctl(self, request: int, arg: int | bytes) -> None:
        self._fcntl.ioctl(self._fd, request, arg)

    def _setup(self, name: str) -> None:
        w, h = self.screen_size
        self._ioctl(UI_SET_EVBIT, EV_KEY)
        for key in EVDEV_BUTTONS.values():
            self._ioctl(UI_SET_KEYBIT, key)
        self._ioctl(UI_SET_EVBIT, EV_ABS)
        self._ioctl(UI_SET_ABSBIT, ABS_X)
        self._ioctl(UI_SET_ABSBIT, ABS_Y)
        try:
            self._ioctl(UI_DEV_SETUP, pack_uinput_setup(name))
            self._ioctl(UI_ABS_SETUP, pack_uinput_abs_setup(ABS_X, 0, w - 1))
            self._ioctl(UI_ABS_SETUP, pack_uinput_abs_setup(ABS_Y, 0, h - 1))
        except OSError as exc:
            if exc.errno not in (errno.EINVAL, errno.ENOTTY):
                raise
            # kernel < 4.5: the legacy setup, written to the device
            os.write(
                self._fd,
                pack_uinput_user_dev(name, {ABS_X: 0, ABS_Y: 0}, {ABS_X: w - 1, ABS_Y: h - 1}),
            )
        self._ioctl(UI_DEV_CREATE, 0)
        self._created = True

    def _emit(self, *events: tuple[int, int, int]) -> None:
        data = b"".join(pack_input_event(*e) for e in events)
        os.write(self._fd, data + pack_input_event(EV_SYN, SYN_REPORT, 0))

    def move(self, x: int, y: int) -> None:
        self._emit((EV_ABS, ABS_X, x), (EV_ABS, ABS_Y, y))

    def press(self, button: int) -> None:
        self._emit((EV_KEY, EVDEV_BUTTONS[button], 1))

    def release(self, button: int) -> None:
        self._emit((EV_KEY, EVDEV_BUTTONS[button], 0))

    def close(self) -> None:
        if self._fd < 0:
            return
        try:
            if self._created:
                self._ioctl(UI_DEV_DESTROY, 0)
        except OSError:
            pass
        finally:
            os.close(self._fd)
            self._fd = -1


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------


def parse_size(text: str) -> tuple[int, int]:
    """``"1920x1080"`` -> ``(1920, 1080)`` (argparse type)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None
    if w < 1 or h < 1:
        raise argparse.ArgumentTypeError(f"screen size must be positive: {text!r}")
    return w, h


def _positive_or_off(text: str) -> float | None:
    """argparse type: a positive finite number, or 0 for "off" (None)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return value if value > 0 else None


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--events", required=True, metavar="ENDPOINT", help="events endpoint of the worker"
    )
    parser.add_argument("--backend", choices=BACKENDS, default="x11")
    parser.add_argument("--display", metavar=":N", help="x11: X display (default: $DISPLAY)")
    parser.add_argument(
        "--screen",
        type=parse_size,
        metavar="WxH",
        help="uinput: range of the virtual device's axes (default 1920x1080); "
        "x11: the X screen's size is used and this is ignored",
    )
    parser.add_argument(
        "--input-screen",
        type=parse_size,
        metavar="WxH",
        help="screen size the tracker maps to (its 'screen' mouse option); event "
        "coordinates are scaled from it (default: used as they are, clamped)",
    )
    parser.add_argument(
        "--server-key", metavar="CERT", help="the server's CURVE public certificate (zmq.auth)"
    )
    parser.add_argument(
        "--client-secret", metavar="CERT", help="this client's CURVE secret certificate"
    )
    parser.add_argument(
        "--max-hold",
        type=_positive_or_off,
        default=DEFAULT_MAX_HOLD_S,
        metavar="S",
        help="release a button held this long without the pointer moving "
        "(default %(default)s; 0: never)",
    )
    parser.add_argument(
        "--max-press-rate",
        type=_positive_or_off,
        default=DEFAULT_MAX_PRESS_RATE,
        metavar="N",
        help="at most N presses per second on average, after a burst of "
        f"{DEFAULT_PRESS_BURST} (default %(default)s; 0: no limit)",
    )
    parser.add_argument("-v", "--verbose", action="store_true")


def make_backend(
    name: str, display: str | None = None, screen: Sequence[int] | None = None
) -> Backend:
    """An opened backend; :class:`PointerError` when it cannot be used."""
    if name == "x11":
        if screen is not None:
            log.warning("--screen is ignored by the x11 backend (it uses the X screen's size)")
        return X11Backend(display)
    if name == "uinput":
        return UinputBackend(screen if screen is not None else DEFAULT_UINPUT_SCREEN)
    raise PointerError(f"unknown backend {name!r} (expected one of {BACKENDS})")


#: seconds between checks of the stop flag while waiting for events
_POLL_S = 0.2


def run_cli(args: argparse.Namespace) -> int:
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="fingermouse pointer: %(message)s",
    )
    import zmq

    from services.bus import BusError
    from services.client import Subscriber
    from services.source import install_stop_handlers

    stop = threading.Event()
    install_stop_handlers(stop)
    try:
        backend = make_backend(args.backend, args.display, args.screen)
    except PointerError as exc:
        print(f"fingermouse pointer: {exc}", file=sys.stderr)
        return 1
    driver = PointerDriver(
        backend,
        input_screen=args.input_screen,
        max_hold_s=getattr(args, "max_hold", DEFAULT_MAX_HOLD_S),
        max_press_rate=getattr(args, "max_press_rate", DEFAULT_MAX_PRESS_RATE),
    )
    log.info(
        "%s backend, screen %dx%d, events from %s",
        args.backend,
        *driver.screen,
        args.events,
    )
    code = 0
    try:
        with Subscriber(
            args.events,
            topics=TOPICS,
            server_key=args.server_key,
            client_secret=args.client_secret,
        ) as sub:
            while not stop.is_set():
                event = sub.recv(timeout=_POLL_S)
                if event is not None:
                    driver.handle(event)
                elif driver.held and not sub.connected:
                    driver.release_all("no message from the worker")
                driver.tick()
    except (BusError, zmq.ZMQError) as exc:
        print(f"fingermouse pointer: {exc}", file=sys.stderr)
        code = 2
    except Exception as exc:  # a backend that failed mid-way (X server gone, ...)
        print(f"fingermouse pointer: {type(exc).__name__}: {exc}", file=sys.stderr)
        code = 1
    finally:
        try:
            driver.close()
        except Exception as exc:
            log.warning("could not release the buttons: %s", exc)
        backend.close()
    log.info("%d presses, %d releases, %d moves", driver.presses, driver.releases, driver.moves)
    return code


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.pointer", description=__doc__)
    add_cli_arguments(parser)
    return run_cli(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

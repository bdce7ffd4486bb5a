"""Issue 15, pointer safety: no button stays held, no click flood.

Each test failed on the code before the fix (b42809b): the pointer had no
maximum hold time and no rate limit (500 clicks in one burst were executed, a
``down`` plus heartbeats held the button 22 s), and a new stream or a
restarted worker left the button down."""

from __future__ import annotations

from typing import Any

import pytest
from test_services_pointer import FakeBackend, cursor, gesture, status

from services import pointer, schemas
from services.pointer import PointerDriver


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def _driver(**kw: Any) -> tuple[PointerDriver, FakeBackend, Clock]:
    clock = Clock()
    backend = FakeBackend((1920, 1080))
    return PointerDriver(backend, clock=clock, **kw), backend, clock


def _with_stream(event: schemas.BusEvent, stream: str) -> schemas.BusEvent:
    return event.model_copy(update={"stream": stream})


def test_a_stuck_down_is_released_after_max_hold_despite_heartbeats():
    driver, be, clock = _driver(max_hold_s=5.0)
    driver.handle(gesture("down", 10, 10))
    for _ in range(22):  # 22 s of heartbeats, as in the issue
        clock.t += 1.0
        driver.handle(status("tracking"))
        driver.tick()
    assert be.buttons() == [("press", 1), ("release", 1)]
    assert driver.timeouts == 1 and not driver.held


def test_a_moving_drag_is_not_cut_but_a_still_one_is():
    driver, be, clock = _driver(max_hold_s=2.0)
    driver.handle(gesture("down", 10, 10))
    for k in range(40):  # 8 s of a drag that keeps moving
        clock.t += 0.2
        driver.handle(cursor(10 + k, 10))
    assert driver.held == {1}
    clock.t += 2.5  # then held still
    driver.tick()
    assert not driver.held


def test_a_burst_of_500_clicks_is_rate_limited():
    driver, be, clock = _driver(max_press_rate=4.0, press_burst=4)
    for _ in range(500):
        driver.handle(gesture("down", 5, 5))
        driver.handle(gesture("up", 5, 5))
    assert driver.presses == 4 and driver.limited == 496
    assert be.buttons().count(("release", 1)) == 4
    clock.t += 1.0  # a second later, four more
    for _ in range(10):
        driver.handle(gesture("down", 5, 5))
        driver.handle(gesture("up", 5, 5))
    assert driver.presses == 8


def test_ordinary_double_clicks_pass_the_rate_limit():
    driver, be, clock = _driver()
    for _ in range(20):  # a double click every 0.6 s for 12 s
        for _ in range(2):
            driver.handle(gesture("down", 5, 5))
            clock.t += 0.08
            driver.handle(gesture("up", 5, 5))
            clock.t += 0.1
        clock.t += 0.24
    assert driver.presses == 40 and driver.limited == 0


def test_a_new_stream_releases_the_held_button():
    driver, be, clock = _driver()
    driver.handle(_with_stream(gesture("down", 5, 5), "a"))
    driver.handle(_with_stream(cursor(6, 6), "b"))
    assert not driver.held and be.buttons() == [("press", 1), ("release", 1)]


@pytest.mark.parametrize(
    "event",
    [
        status("waiting"),
        schemas.ErrorEvent(stream="test", code="internal", message="x", time=1e9, fatal=True),
    ],
    ids=["restarted worker", "fatal error"],
)
def test_a_restarted_worker_or_a_fatal_error_releases(event):
    driver, be, clock = _driver()
    driver.handle(gesture("down", 5, 5))
    driver.handle(event)
    assert not driver.held


def test_cli_flags_for_the_limits():
    import argparse

    parser = argparse.ArgumentParser()
    pointer.add_cli_arguments(parser)
    args = parser.parse_args(["--events", "ipc:///x"])
    assert args.max_hold == pointer.DEFAULT_MAX_HOLD_S
    assert args.max_press_rate == pointer.DEFAULT_MAX_PRESS_RATE
    args = parser.parse_args(["--events", "ipc:///x", "--max-hold", "0", "--max-press-rate", "2"])
    assert args.max_hold is None and args.max_press_rate == 2.0
    for bad in ("nan", "inf", "-1", "x"):
        with pytest.raises(SystemExit):
            parser.parse_args(["--events", "ipc:///x", "--max-hold", bad])

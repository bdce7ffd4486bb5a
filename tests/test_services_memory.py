"""A slow subscriber grows no process's memory (``services.memory_bench``).

The real processes of ``fingermouse serve`` (looping replay source, tracker
worker) run with a subscriber process that sleeps after every event it reads.
The fast test checks the mechanism: the worker never waits for that
subscriber and its events PUB drops for it at the high-water mark instead of
queuing. The slow test is the 60-second requirement: resident memory of
source and worker stays within ±10 %.
"""

from __future__ import annotations

import os

import pytest

from services import bus
from services.memory_bench import LIMIT, Series, rss_kib, run_bench

FPS = 30
SLEEP_S = 0.5


def test_rss_and_change_from_the_baseline():
    assert rss_kib(os.getpid()) > 1000  # this interpreter: well above 1 MiB
    s = Series("p", [(0.0, 50), (1.0, 100), (2.0, 104), (3.0, 98), (4.0, 100)], warm_end=1.0)
    assert (s.start, s.window) == (100, [100, 104, 98, 100])
    assert s.change == pytest.approx(0.04)  # the largest deviation, signed
    s.samples.append((5.0, 90))
    assert s.change == pytest.approx(-0.10)
    assert Series("q", [(0.0, 1)]).change is None  # warm-up never ended


def test_slow_subscriber_neither_blocks_the_worker_nor_queues():
    """Small HWMs so that dropping shows within seconds (the default
    bus.EVENTS_SNDHWM of 1000 per side takes ~30 s of events to fill)."""
    hwm = 20
    assert hwm < bus.EVENTS_SNDHWM
    res = run_bench(
        seconds=5.0,
        warmup=2.0,
        fps=FPS,
        sleep_s=SLEEP_S,
        events_hwm=hwm,
        sub_rcvhwm=hwm,
        sub_rcvbuf=4096,
    )
    report = "\n".join(res.lines())
    assert not res.failure, report
    rates = res.window_rates()
    assert rates is not None, report
    received, processed = rates
    # the worker does not block on the sleeping subscriber: it takes frames at
    # the replay rate and tracks (nearly) all of them, newest first
    assert received > 0.8 * FPS, report
    assert processed > 0.5 * FPS, report
    assert res.status_end is not None
    published = res.status_end["frames_processed"]  # one finger event per frame, at least
    # the subscriber read ~1 message per SLEEP_S ...
    elapsed = 2.0 + 5.0 + 10.0  # warm-up + window + start-up allowance
    assert 0 < res.slow["read"] <= elapsed / SLEEP_S + 2, report
    # ... and all that was queued for it at the end (its RCVHWM, the worker's
    # SNDHWM for it, kernel buffers) is a small, bounded part of the events:
    # the PUB dropped the rest instead of queuing them
    got = res.slow["read"] + res.slow["backlog"]
    assert got < published / 2, report
    assert res.slow["backlog"] <= 2 * hwm + 60, report


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_memory_is_flat_over_a_60_second_replay():
    res = run_bench(seconds=60.0, warmup=10.0, fps=FPS, sleep_s=SLEEP_S)
    report = "\n".join(res.lines())
    print(report)
    assert not res.failure, report
    for series in (res.source, res.tracker):
        assert len(series.window) >= 55, report
        assert series.change is not None and abs(series.change) <= LIMIT, report
    assert res.flat, report
    # the slow subscriber stayed connected and fell behind (events were dropped for it)
    assert res.status_end is not None
    assert res.slow["read"] + res.slow["backlog"] < res.status_end["frames_processed"], report

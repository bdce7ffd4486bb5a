"""Memory of the finger-mouse processes with a slow subscriber on the bus.

::

    python -m services.memory_bench [--seconds 60] [--fps 30] [--sleep 0.5]
                                    [--transport ipc|tcp] [--warmup 10]

Renders a short clip with ``fingermouse.synth`` (``services.latency_bench``'s
:func:`~services.latency_bench.make_clip`: ``quick_scene("plain")`` at
``--fps``, frame 0's true pose as ``--init``), then runs the real processes
that ``fingermouse serve`` starts (:func:`services.serve.child_commands`):
the frame source replaying the clip in a loop at its recorded rate
(``--loop``, ``newest`` mode) and the tracker worker. A third process, the
*slow subscriber*, connects a SUB (``services.bus.make_event_subscriber``) to
the events endpoint, subscribes to every topic and sleeps ``--sleep`` s after
every message it reads, so it falls further and further behind. The
benchmark itself also subscribes to ``status`` (the worker's counters).

Every second it samples the resident memory (``VmRSS`` of
``/proc/PID/status``) of the source, the worker and the slow subscriber. The
first ``--warmup`` s after the first processed frame (imports, numba cache
load or JIT compilation, the tracker's first frames, the events queues
filling) are not judged; then ``--seconds`` s are measured. Per process it
prints the RSS at the end of the warm-up (the baseline), min / max / final
over the measured window and the change: the largest deviation from the
baseline, in %. The verdict is ``flat=yes`` when source and worker stay within
±10 % (the slow subscriber is reported, not judged: its own queue is its own
business). The slow subscriber's count is the messages it read while
sleeping; ``backlog`` is what was still queued for it (its SUB queue, the
worker's PUB queue for it, the kernel buffers) and read without sleeping at
the end: read + backlog is everything it ever got.

Exit status 0 whatever the verdict; 1 when a process died or the worker never
processed a frame.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import zmq

from services import bus
from services.latency_bench import _endpoints, _tail, make_clip
from services.serve import ServeConfig, child_commands, stop_children

#: allowed relative change of the RSS of source and worker after the warm-up
LIMIT = 0.10
#: length of the looped clip (s): frame 0 comes back (and re-initialises the
#: tracker) every CLIP_S seconds
CLIP_S = 4.0
#: time allowed from the start until the worker has processed a frame
STARTUP_S = 90.0
#: the slow subscriber gives up reading its backlog after this long
BACKLOG_S = 10.0


# ---------------------------------------------------------------------------
# measurement
# ---------------------------------------------------------------------------


def rss_kib(pid: int) -> int | None:
    """Resident memory (``VmRSS``, KiB) of a process; None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return None  # a zombie has no VmRSS line


@dataclass
class Series:
    """RSS samples of one process: ``(s since the start, KiB)``."""

    name: str
    samples: list[tuple[float, int]] = field(default_factory=list)
    #: measured window starts here (s since the start); None: not reached
    warm_end: float | None = None

    @property
    def window(self) -> list[int]:
        if self.warm_end is None:
            return []
        return [kib for t, kib in self.samples if t >= self.warm_end]

    @property
    def start(self) -> int | None:
        """RSS at the end of the warm-up: the baseline."""
        w = self.window
        return w[0] if w else None

    @property
    def change(self) -> float | None:
        """Largest deviation from the baseline over the window, relative (signed)."""
        w, b = self.window, self.start
        if not w or not b:
            return None
        hi, lo = max(w) - b, min(w) - b
        return (hi if abs(hi) >= abs(lo) else lo) / b

    def line(self) -> str:
        w, b, c = self.window, self.start, self.change
        if not w or b is None or c is None:
            return f"{self.name} no samples after the warm-up ({len(self.samples)} in all)"
        mib = 1.0 / 1024.0
        return (
            f"{self.name} rss_start={b * mib:.1f}MiB rss_min={min(w) * mib:.1f}MiB "
            f"rss_max={max(w) * mib:.1f}MiB rss_end={w[-1] * mib:.1f}MiB "
            f"change={c * 100:+.1f}% samples={len(w)}"
        )


@dataclass
class Result:
    transport: str
    fps: int
    seconds: float
    warmup: float
    sleep_s: float
    events_hwm: int
    source: Series = field(default_factory=lambda: Series("source"))
    tracker: Series = field(default_factory=lambda: Series("tracker"))
    subscriber: Series = field(default_factory=lambda: Series("slow-subscriber"))
    #: worker status at the end of the warm-up and the last one seen
    status_start: dict[str, Any] | None = None
    status_end: dict[str, Any] | None = None
    #: what the slow subscriber printed (read, backlog, topics, ...)
    slow: dict[str, Any] = field(default_factory=dict)
    #: a process that died, the worker that never started, ...
    failure: str = ""

    @property
    def judged(self) -> list[Series]:
        return [self.source, self.tracker]

    @property
    def flat(self) -> bool:
        changes = [s.change for s in self.judged]
        return all(c is not None and abs(c) <= LIMIT for c in changes)

    def window_rates(self) -> tuple[float, float] | None:
        """(received, processed) frames/s of the worker over the measured window."""
        a, b = self.status_start, self.status_end
        if a is None or b is None or b["time"] <= a["time"]:
            return None
        dt = b["time"] - a["time"]
        return (
            (b["frames_received"] - a["frames_received"]) / dt,
            (b["frames_processed"] - a["frames_processed"]) / dt,
        )

    def lines(self) -> list[str]:
        out = [
            f"transport={self.transport} fps={self.fps} warmup={self.warmup:g}s "
            f"measured={self.seconds:g}s sleep={self.sleep_s:g}s events_hwm={self.events_hwm}",
            self.source.line(),
            self.tracker.line(),
            self.subscriber.line() + " (not judged)",
        ]
        if self.slow:
            out.append(
                f"slow-subscriber read={self.slow.get('read')} "
                f"backlog={self.slow.get('backlog')} topics={self.slow.get('topics')}"
            )
        st = self.status_end
        if st is not None:
            rates = self.window_rates()
            r = (
                ""
                if rates is None
                else f" window_fps_received={rates[0]:.1f} window_fps_processed={rates[1]:.1f}"
            )
            out.append(
                f"tracker frames_received={st['frames_received']} "
                f"frames_processed={st['frames_processed']} "
                f"frames_skipped={st['frames_skipped']}" + (r if rates else "")
            )
        if self.failure:
            out.append(f"FAILED: {self.failure}")
        out.append(f"flat={'yes' if self.flat else 'no'} (limit ±{LIMIT * 100:g}%)")
        return out


# ---------------------------------------------------------------------------
# the slow subscriber (its own process)
# ---------------------------------------------------------------------------


def slow_subscriber(
    endpoint: str, sleep_s: float, rcvhwm: int = bus.EVENTS_SNDHWM, rcvbuf: int = -1
) -> int:
    """Read every topic of ``endpoint``, sleeping ``sleep_s`` after each
    message, until SIGTERM/SIGINT; then read what is still queued without
    sleeping and print one JSON line: ``read`` (while sleeping), ``backlog``
    (at the end), ``topics`` (counts by topic, both phases)."""
    stop = threading.Event()

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    ctx: zmq.Context[Any] = zmq.Context()
    if rcvbuf > 0:
        ctx.setsockopt(zmq.RCVBUF, rcvbuf)  # default of the sockets made below
    sock = bus.make_event_subscriber(ctx, endpoint, [""], rcvhwm=rcvhwm)
    read = backlog = 0
    topics: dict[str, int] = {}
    print("ready", flush=True)
    try:
        while not stop.is_set():
            if not sock.poll(100, zmq.POLLIN):
                continue
            topic = sock.recv_multipart()[0].decode(errors="replace")
            topics[topic] = topics.get(topic, 0) + 1
            read += 1
            stop.wait(sleep_s)
        deadline = time.monotonic() + BACKLOG_S
        while time.monotonic() < deadline and sock.poll(500, zmq.POLLIN):
            topic = sock.recv_multipart()[0].decode(errors="replace")
            topics[topic] = topics.get(topic, 0) + 1
            backlog += 1
    finally:
        sock.close(linger=0)
        ctx.term()
    print(json.dumps({"read": read, "backlog": backlog, "topics": topics}), flush=True)
    return 0


def slow_subscriber_command(
    endpoint: str, sleep_s: float, rcvhwm: int, rcvbuf: int = -1
) -> list[str]:
    """``python -c`` running :func:`slow_subscriber` in a process of its own."""
    code = (
        "import sys; from services.memory_bench import slow_subscriber; "
        "sys.exit(slow_subscriber(sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), "
        "int(sys.argv[4])))"
    )
    return [sys.executable, "-c", code, endpoint, str(sleep_s), str(rcvhwm), str(rcvbuf)]


# ---------------------------------------------------------------------------
# one run
# ---------------------------------------------------------------------------


def _progress(t: float, series: dict[str, Series], status: dict[str, Any] | None) -> str:
    """One ``--verbose`` line: the latest sample of every process."""
    rss = [f"{n}={s.samples[-1][1] / 1024:.1f}MiB" for n, s in series.items() if s.samples]
    done = f" processed={status['frames_processed']}" if status else ""
    return f"t={t:5.1f}s " + " ".join(rss) + done


def run_bench(
    *,
    seconds: float = 60.0,
    fps: int = 30,
    sleep_s: float = 0.5,
    transport: str = "ipc",
    warmup: float = 10.0,
    events_hwm: int = bus.EVENTS_SNDHWM,
    sub_rcvhwm: int = bus.EVENTS_SNDHWM,
    sub_rcvbuf: int = -1,
    workdir: Path | None = None,
    verbose: bool = False,
) -> Result:
    """Run source, worker and slow subscriber; sample their RSS (see the module doc).

    ``events_hwm`` is the worker's ``--events-hwm`` (SNDHWM of the events PUB
    per subscriber), ``sub_rcvhwm`` / ``sub_rcvbuf`` the slow subscriber's
    RCVHWM and SO_RCVBUF (-1: the OS default). ``workdir`` (default: a
    temporary directory, removed at the end) holds the clip, the sockets and
    the processes' logs.
    """
    res = Result(transport, fps, seconds, warmup, sleep_s, events_hwm)
    own_dir = workdir is None
    top = Path(tempfile.mkdtemp(prefix="fm-mem-")) if workdir is None else workdir
    cache, run = top / "clips", top / "run"
    logs = {name: run / f"{name}.log" for name in ("tracker", "source", "subscriber")}
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    endpoints: tuple[str, ...] = ()
    ctx: zmq.Context[Any] = zmq.Context()
    status_sub: zmq.Socket[Any] | None = None
    procs: dict[str, subprocess.Popen[bytes]] = {}
    try:
        cache.mkdir(exist_ok=True)
        run.mkdir(mode=0o700, exist_ok=True)
        video, init, _ = make_clip(cache, fps, CLIP_S)
        endpoints = frames_ep, events_ep = _endpoints(transport, run, f"mem{transport}{fps}")
        cfg = ServeConfig(
            source=str(video), init=str(init), loop=True, mode="newest", wait_subscriber=30.0
        )
        worker_cmd, source_cmd = child_commands(cfg, events_ep, frames_ep)
        worker_cmd += ["--events-hwm", str(events_hwm)]
        with logs["subscriber"].open("wb") as lf:
            # first, so that it is the subscription the worker waits for
            procs["subscriber"] = subprocess.Popen(
                slow_subscriber_command(events_ep, sleep_s, sub_rcvhwm, sub_rcvbuf),
                env=env,
                stdout=subprocess.PIPE,
                stderr=lf,
            )
        assert procs["subscriber"].stdout is not None
        procs["subscriber"].stdout.readline()  # "ready": its SUB is connecting
        with logs["tracker"].open("wb") as wf, logs["source"].open("wb") as sf:
            procs["tracker"] = subprocess.Popen(worker_cmd, env=env, stdout=wf, stderr=wf)
            procs["source"] = subprocess.Popen(source_cmd, env=env, stdout=sf, stderr=sf)
        status_sub = bus.make_event_subscriber(ctx, events_ep, ["status"])
        series = {"source": res.source, "tracker": res.tracker, "subscriber": res.subscriber}
        t0 = time.monotonic()
        next_sample = t0
        end: float | None = None
        last: dict[str, Any] | None = None
        while True:
            now = time.monotonic()
            dead = [n for n, p in procs.items() if p.poll() is not None]
            if dead:
                res.failure = ", ".join(
                    f"{n} exited with {procs[n].returncode}: {_tail(logs[n])}" for n in dead
                )
                break
            if end is None and now - t0 > STARTUP_S:
                res.failure = (
                    f"the worker processed no frame within {STARTUP_S:g} s: "
                    f"tracker: {_tail(logs['tracker'])}; source: {_tail(logs['source'])}"
                )
                break
            if now >= next_sample:
                for name, p in procs.items():
                    kib = rss_kib(p.pid)
                    if kib is not None:
                        series[name].samples.append((now - t0, kib))
                next_sample += 1.0
                if verbose:
                    print(_progress(now - t0, series, last), file=sys.stderr, flush=True)
            if end is not None and now >= end:
                break
            while True:
                try:
                    _, payload = status_sub.recv_multipart(zmq.NOBLOCK)
                except zmq.Again:
                    break
                last = json.loads(payload)
                if end is None and last["frames_processed"] > 0:
                    # the replay runs: warm up, then measure
                    warm_end = time.monotonic() - t0 + warmup
                    for s in series.values():
                        s.warm_end = warm_end
                    end = t0 + warm_end + seconds
                if end is not None and res.status_start is None:
                    assert res.source.warm_end is not None
                    if time.monotonic() - t0 >= res.source.warm_end:
                        res.status_start = last
            res.status_end = last if res.status_start is not None else None
            timeout = max(0.0, min(next_sample, end or next_sample) - time.monotonic())
            status_sub.poll(int(min(timeout, 0.2) * 1000) + 1, zmq.POLLIN)
    finally:
        if status_sub is not None:
            status_sub.close(linger=0)
        stop_children([p for n, p in procs.items() if n != "subscriber"], 5.0)
        if "subscriber" in procs:  # now that nothing is published: read its backlog, report
            sub = procs["subscriber"]
            stop_children([sub], BACKLOG_S + 5.0)
            assert sub.stdout is not None
            out = sub.stdout.read().decode(errors="replace").strip().splitlines()
            sub.stdout.close()
            if out:
                try:
                    res.slow = json.loads(out[-1])
                except json.JSONDecodeError:
                    res.failure = res.failure or f"slow subscriber said {out[-1]!r}"
        ctx.term()
        for ep in endpoints:
            if ep.startswith("ipc://"):
                Path(ep[len("ipc://") :]).unlink(missing_ok=True)
        if own_dir:
            shutil.rmtree(top, ignore_errors=True)
    for name in ("tracker", "source"):
        rc = procs[name].returncode if name in procs else None
        if rc not in (0, -signal.SIGTERM, None) and not res.failure:
            res.failure = f"{name} exited with {rc}"
    if not res.slow and not res.failure:
        res.failure = "the slow subscriber reported nothing"
    return res


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m services.memory_bench",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--seconds", type=float, default=60.0, help="measured time after warm-up")
    parser.add_argument("--fps", type=int, default=30, help="replay rate of the clip")
    parser.add_argument("--sleep", type=float, default=0.5, help="slow subscriber: s per message")
    parser.add_argument("--transport", choices=("ipc", "tcp"), default="ipc")
    parser.add_argument("--warmup", type=float, default=10.0, help="s not judged (default 10)")
    parser.add_argument(
        "--events-hwm",
        type=int,
        default=bus.EVENTS_SNDHWM,
        help="worker's events SNDHWM per subscriber (default %(default)s)",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="print every sample")
    args = parser.parse_args(argv)
    if args.seconds <= 0 or args.fps <= 0 or args.sleep < 0 or args.warmup < 0:
        parser.error("--seconds and --fps must be positive, --sleep and --warmup not negative")
    res = run_bench(
        seconds=args.seconds,
        fps=args.fps,
        sleep_s=args.sleep,
        transport=args.transport,
        warmup=args.warmup,
        events_hwm=args.events_hwm,
        verbose=args.verbose,
    )
    for line in res.lines():
        print(line, flush=True)
    return 1 if res.failure else 0


if __name__ == "__main__":
    sys.exit(main())

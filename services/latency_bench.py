"""End-to-end latency of the finger-mouse bus: source -> worker -> subscriber.

::

    python -m services.latency_bench [--seconds 8] [--fps 30 60 120] [--transport ipc tcp]

For every transport (``ipc://`` in a temporary directory, ``tcp://127.0.0.1``
on free ports) and every replay rate, this runs the real processes
``python -m services.source`` and ``python -m services.tracker_worker`` in the
default ``newest`` frame mode, subscribes to the ``finger`` (and ``status``)
topics here, and measures for every finger event

    latency = time.time() at receipt - the event's capture_time

(``capture_time`` is the source's wall clock when it read the frame, so the
figure covers decoding-side queueing, transport, tracking and publishing).

The source has no pacing override: a file replays at its recorded rate. So
the clip for each rate is rendered with ``fingermouse.synth`` at that rate
(``quick_scene("plain", n_frames=seconds*fps, fps=rate)``), once per rate, and
cached in a temporary directory shared by the transports. By default the
worker is given frame 0's true pose (``--init init.json`` from the scene's
truth), so that start-up does not depend on the detector and no detector
runs. ``--init auto`` starts the worker with ``--init auto`` instead: the
detector (``fingermouse.autoinit.auto_finder``) finds the finger at start-up
on the frame path (the frames of that search are dropped, and counted), and
the doubt check runs it now and then while tracking, answered 0.25 s
later (the worker's ``TrackerParams.realtime()``), in the worker's finder
process (``fingermouse.doubt.RemoteFinder``; ``--detector-in-thread``
runs it on a thread of the worker instead, as before session 10).

``worker_cpu_ms`` is the worker process's CPU time (user + system, from
``/proc``, in clock ticks of 10 ms) from its first finger event to its last
sample, per finger event after the first: the figure a loaded machine
distorts least (the finder's process included, the start-up not).

Dropped frames are the worker's ``frames_skipped`` from its final ``status``
(``ended``) event; when that event is not seen, the sum of the finger events'
``skipped`` fields plus the frames after the last received ``seq``.

One line per configuration, then a verdict line against the target (p99 <= 10
ms and no dropped frame at 60 fps).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zmq

from services import bus
from services.serve import stop_children

TARGET_FPS = 60
TARGET_P99_MS = 10.0
#: time allowed for the processes to start (imports, numba cache load)
STARTUP_S = 6.0
#: time allowed after the clip for the final status / process exit
TAIL_S = 3.0


@dataclass
class Result:
    transport: str
    fps: int
    frames: int
    #: the worker's start: "truth" (INIT.json) or "auto" (the detector)
    init: str = "truth"
    #: with --init auto, where the worker's finder runs: "process" or "thread"
    detector: str = ""
    latencies: list[float] = field(default_factory=list)
    #: the worker's own figures per finger event: tracking time, and capture
    #: to the moment the event is built (so transport = total - this)
    processing: list[float] = field(default_factory=list)
    at_worker: list[float] = field(default_factory=list)
    seqs: list[int] = field(default_factory=list)
    skipped_sum: int = 0
    last_seq: int | None = None
    #: the first finger event's seq: with --init auto, the frames before it
    #: are the start-up search's (no event is published until the finger is found)
    first_seq: int | None = None
    final_status: dict[str, Any] | None = None
    note: str = ""
    #: the worker's CPU seconds at its first finger event and at the last sample
    cpu_first: float | None = None
    cpu_last: float | None = None
    #: finger events received from the first one to the last CPU sample
    cpu_events: int = 0

    @property
    def received(self) -> int:
        return len(self.latencies)

    @property
    def dropped(self) -> int:
        if self.final_status is not None:
            return int(self.final_status["frames_skipped"])
        tail = self.frames - (-1 if self.last_seq is None else self.last_seq) - 1
        return self.skipped_sum + max(0, tail)

    @property
    def dropped_tracking(self) -> int:
        """Frames dropped from the first finger event on (the seq gaps among
        them and the frames after the last)."""
        if self.first_seq is None or self.last_seq is None:
            return self.dropped
        tail = self.frames - self.last_seq - 1
        return self.last_seq - self.first_seq + 1 - self.received + max(0, tail)

    def pct_ms(self, q: float) -> float:
        if not self.latencies:
            return math.nan
        return float(np.percentile(np.asarray(self.latencies), q)) * 1000.0

    def dump(self, path: Path) -> None:
        """Every finger event's seq, latency, time to the worker and tracking
        time (ms), a JSON line each: where the slow frames are."""
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w") as f:
            for seq, lat, at, proc in zip(
                self.seqs, self.latencies, self.at_worker, self.processing, strict=True
            ):
                row = {"seq": seq, "latency_ms": 1e3 * lat, "to_worker_ms": 1e3 * (at - proc),
                       "tracking_ms": 1e3 * proc}  # fmt: skip
                f.write(json.dumps({k: round(v, 3) for k, v in row.items()}) + "\n")

    def line(self) -> str:
        lat = np.asarray(self.latencies) if self.latencies else None
        mx = float(lat.max()) * 1000.0 if lat is not None else math.nan
        s = (
            f"transport={self.transport} fps={self.fps} frames={self.frames} "
            + (f"detector={self.detector} " if self.detector else "")
            + f"received={self.received} dropped={self.dropped} "
            f"first_seq={self.first_seq} dropped_tracking={self.dropped_tracking} "
            f"p50_ms={self.pct_ms(50):.2f} p99_ms={self.pct_ms(99):.2f} max_ms={mx:.2f}"
        )
        if self.processing:
            s += (
                f" track_p50_ms={1e3 * float(np.median(self.processing)):.2f}"
                f" track_p99_ms={1e3 * float(np.percentile(self.processing, 99)):.2f}"
                f" at_worker_p50_ms={1e3 * float(np.median(self.at_worker)):.2f}"
                f" at_worker_p99_ms={1e3 * float(np.percentile(self.at_worker, 99)):.2f}"
            )
            # the three legs of each frame's way: capture -> tracking starts,
            # tracking, the event built -> received here
            at_worker, proc = np.asarray(self.at_worker), np.asarray(self.processing)
            legs = {"to_worker": at_worker - proc}
            if len(self.latencies) == len(at_worker):
                legs["to_subscriber"] = np.asarray(self.latencies) - at_worker
            for name, v in legs.items():
                s += (
                    f" {name}_p50_ms={1e3 * float(np.median(v)):.2f}"
                    f" {name}_p99_ms={1e3 * float(np.percentile(v, 99)):.2f}"
                )
        if self.cpu_first is not None and self.cpu_last is not None and self.cpu_events > 0:
            s += f" worker_cpu_ms={1e3 * (self.cpu_last - self.cpu_first) / self.cpu_events:.2f}"
        if self.note:
            s += f"  ({self.note})"
        return s


def _cpu_seconds(pid: int) -> float | None:
    """User + system CPU time (s) of process ``pid`` and its live children
    so far (the worker's finder process, ``fingermouse.doubt.RemoteFinder``);
    None when ``pid`` is gone."""
    try:
        fields_ = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except (OSError, IndexError):
        return None
    own = (int(fields_[11]) + int(fields_[12])) / os.sysconf("SC_CLK_TCK")
    return own + sum(_cpu_seconds(int(c)) or 0.0 for c in children)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _endpoints(transport: str, workdir: Path, tag: str) -> tuple[str, str]:
    """(frames, events) endpoints for one configuration."""
    if transport == "ipc":
        return f"ipc://{workdir / f'frames-{tag}'}", f"ipc://{workdir / f'events-{tag}'}"
    if transport == "tcp":
        p1 = _free_port()
        p2 = _free_port()
        while p2 == p1:
            p2 = _free_port()
        return f"tcp://127.0.0.1:{p1}", f"tcp://127.0.0.1:{p2}"
    raise ValueError(f"unknown transport {transport!r}")


def make_clip(cache: Path, fps: int, seconds: float) -> tuple[Path, Path, int]:
    """Render (once) the clip for ``fps``; returns (video, init.json, n_frames)."""
    from fingermouse.synth import generate_truth, quick_scene, write_scene

    n_frames = max(1, round(seconds * fps))
    outdir = cache / f"fps{fps}"
    video = outdir / "plain.mp4"
    init = outdir / "init.json"
    if not (video.is_file() and init.is_file()):
        spec = quick_scene("plain", n_frames=n_frames, fps=float(fps))
        video = write_scene(spec, outdir)
        row0 = generate_truth(spec)[0]
        init.write_text(
            json.dumps({k: row0[k] for k in ("mcp", "pip", "dip", "tip", "flex_sign")}),
            encoding="utf-8",
        )
    return video, init, n_frames


def _tail(path: Path, n: int = 5) -> str:
    try:
        lines = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return " | ".join(lines[-n:])


def run_one(
    transport: str,
    fps: int,
    seconds: float,
    cache: Path,
    workdir: Path,
    ctx: zmq.Context[Any],
    init_mode: str = "truth",
    detector_in_thread: bool = False,
) -> Result:
    video, init, n_frames = make_clip(cache, fps, seconds)
    tag = f"{transport}{fps}"
    frames_ep, events_ep = _endpoints(transport, workdir, tag)
    res = Result(transport, fps, n_frames, init_mode)
    if init_mode == "auto":
        res.detector = "thread" if detector_in_thread else "process"
    py = [sys.executable, "-m"]
    worker_cmd = [
        *py, "services.tracker_worker", "--frames", frames_ep, "--events", events_ep,
        "--mode", "newest", "--init", "auto" if init_mode == "auto" else str(init),
        "--wait-subscriber", "10", "--exit-with-parent",
    ]  # fmt: skip
    if detector_in_thread:
        worker_cmd.append("--no-detector-process")
    source_cmd = [
        *py, "services.source", str(video), "--frames", frames_ep, "--mode", "newest",
        "--wait", "15", "--exit-with-parent",
    ]  # fmt: skip
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    wlog, slog = workdir / f"worker-{tag}.log", workdir / f"source-{tag}.log"
    procs: list[subprocess.Popen[bytes]] = []
    sub = bus.make_event_subscriber(ctx, events_ep, ["finger", "status"])
    try:
        with wlog.open("wb") as wf, slog.open("wb") as sf:
            procs.append(subprocess.Popen(worker_cmd, env=env, stdout=wf, stderr=wf))
            procs.append(subprocess.Popen(source_cmd, env=env, stdout=sf, stderr=sf))
        deadline = time.monotonic() + STARTUP_S + n_frames / fps + TAIL_S
        first_frame_at: float | None = None
        worker = procs[0]
        exited_at: float | None = None
        while True:
            now = time.monotonic()
            if now >= deadline:
                res.note = "timed out"
                break
            if worker.poll() is not None:
                if exited_at is None:
                    exited_at = now
                elif now - exited_at > 0.3:  # drained what was left
                    if res.final_status is None:
                        res.note = f"worker exited {worker.returncode} without final status"
                    break
            if res.cpu_first is not None and (cpu := _cpu_seconds(worker.pid)) is not None:
                res.cpu_last, res.cpu_events = cpu, len(res.latencies) - 1  # (after the first)
            if not sub.poll(50, zmq.POLLIN):
                continue
            while True:
                try:
                    topic, payload = sub.recv_multipart(zmq.NOBLOCK)
                except zmq.Again:
                    break
                t_recv = time.time()
                ev = json.loads(payload)
                if topic == b"finger":
                    res.latencies.append(t_recv - float(ev["capture_time"]))
                    res.processing.append(float(ev.get("processing_s") or 0.0))
                    res.at_worker.append(float(ev.get("latency_s") or 0.0))
                    res.skipped_sum += int(ev.get("skipped", 0))
                    res.last_seq = int(ev["seq"])
                    res.seqs.append(res.last_seq)
                    if first_frame_at is None:
                        first_frame_at = time.monotonic()
                        res.first_seq = int(ev["seq"])
                        res.cpu_first = _cpu_seconds(worker.pid)
                        # the clip has started: bound the rest by its duration
                        deadline = min(deadline, first_frame_at + n_frames / fps + TAIL_S)
                elif topic == b"status" and ev.get("state") == "ended":
                    res.final_status = ev
            if res.final_status is not None:
                break
        if not res.latencies:
            res.note = (res.note + "; " if res.note else "") + (
                f"no finger events; worker: {_tail(wlog)}; source: {_tail(slog)}"
            )
        return res
    finally:
        sub.close(linger=0)
        stop_children(procs, 3.0)
        for ep in (frames_ep, events_ep):
            if ep.startswith("ipc://"):
                Path(ep[len("ipc://") :]).unlink(missing_ok=True)


def verdict(results: list[Result]) -> str:
    at = [r for r in results if r.fps == TARGET_FPS]
    if not at:
        return f"target ({TARGET_FPS} fps: p99 <= {TARGET_P99_MS:g} ms, no drops): not measured"
    parts = []
    for r in at:
        p99 = r.pct_ms(99)
        # (with --init auto, the frames of the start-up search are not tracked by design)
        dropped = r.dropped_tracking if r.init == "auto" else r.dropped
        ok = r.received > 0 and p99 <= TARGET_P99_MS and dropped == 0
        name = "dropped_tracking" if r.init == "auto" else "dropped"
        parts.append(f"{r.transport}: p99_ms={p99:.2f} {name}={dropped} {'PASS' if ok else 'FAIL'}")
    return f"target @{TARGET_FPS}fps (p99 <= {TARGET_P99_MS:g} ms, no drops): " + "; ".join(parts)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m services.latency_bench",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--seconds", type=float, default=8.0, help="clip length (s)")
    parser.add_argument("--fps", type=int, nargs="+", default=[30, 60, 120])
    parser.add_argument("--transport", nargs="+", choices=("ipc", "tcp"), default=["ipc", "tcp"])
    parser.add_argument(
        "--init",
        choices=("truth", "auto"),
        default="truth",
        help="the worker's start: frame 0's true pose (default; no detector runs) or "
        "--init auto (the detector at start-up and in the doubt check)",
    )
    parser.add_argument(
        "--detector-in-thread",
        action="store_true",
        help="with --init auto: the worker's finder on a thread of the worker "
        "(--no-detector-process) instead of its own process",
    )
    parser.add_argument(
        "--dump",
        type=Path,
        metavar="DIR",
        help="write every finger event's seq and times (ms) to DIR/TRANSPORT_FPS.jsonl",
    )
    args = parser.parse_args(argv)
    if args.seconds <= 0 or any(f <= 0 for f in args.fps):
        parser.error("--seconds and --fps must be positive")

    top = Path(tempfile.mkdtemp(prefix="fm-lat-"))
    cache, workdir = top / "clips", top / "run"
    cache.mkdir()
    workdir.mkdir(mode=0o700)
    ctx: zmq.Context[Any] = zmq.Context()
    results: list[Result] = []
    try:
        for fps in args.fps:  # render the clips first, outside the timed runs
            make_clip(cache, fps, args.seconds)
        for transport in args.transport:
            for fps in args.fps:
                r = run_one(
                    transport, fps, args.seconds, cache, workdir, ctx, args.init,
                    args.detector_in_thread,
                )  # fmt: skip
                results.append(r)
                print(r.line(), flush=True)
                if args.dump is not None:
                    r.dump(args.dump / f"{transport}_{fps}.jsonl")
        print(verdict(results), flush=True)
    finally:
        ctx.term()
        shutil.rmtree(top, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Soak benchmark of the finger-mouse service: memory of every process over a
long run (issue 15, ``docs/reliability.md``).

::

    python -m services.soak_bench --minutes 20            # both variants, 20 min each
    python -m services.soak_bench --minutes 1 --variants noclicks
    python -m services.soak_bench --oversize              # the 200 MB message probe

A generated clip with single, double and long presses is looped by
``fingermouse serve --loop`` at its recorded rate (``--fast``: as fast as the
source can send) and watched by a ``fingermouse subscribe`` process: once with
the gesture layer's defaults (``clicks``), once with a press level no finger
reaches (``noclicks``: the key never goes down, the case where the gesture
history used to grow without bound). The resident set size (VmRSS) of every
process -- serve, its tracker worker and source, and the subscriber -- is
sampled every ``--sample`` seconds from ``/proc``; each gets a line with its
size at the start (the first sample after the first finger event, so start-up
and kernel warm-up are not counted as growth), its peak and its size at the
end.

``--oversize`` starts a tracker worker and sends it one frame message whose
header part is 200 MB: the worker's peak RSS (VmHWM) must stay near its
resting size (the frame socket's ZMQ_MAXMSGSIZE refuses the message before
anything is allocated for it).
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
from typing import Any

__all__ = ["ProcessSamples", "main", "oversize_probe", "rss_mb", "soak"]

VARIANTS = ("noclicks", "clicks")
#: mouse options of the ``noclicks`` variant: a cos-product level below -1,
#: which no pose reaches, so nothing is ever pressed (nor frozen)
NO_CLICKS_MOUSE = {"press_level": -1.5, "release_level": -1.2}


def _status_kb(pid: int, key: str) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return float(line.split()[1])
    except OSError:
        return None
    return None


def rss_mb(pid: int) -> float | None:
    """Resident set size of ``pid`` in MB (VmRSS), None when it is gone."""
    kb = _status_kb(pid, "VmRSS")
    return None if kb is None else kb / 1024


def peak_rss_mb(pid: int) -> float | None:
    """Peak resident set size of ``pid`` in MB (VmHWM)."""
    kb = _status_kb(pid, "VmHWM")
    return None if kb is None else kb / 1024


def _children(pid: int) -> list[int]:
    out: list[int] = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                out += [int(x) for x in f.read().split()]
    except OSError:
        pass
    return out


def _name(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            argv = f.read().split(b"\0")
    except OSError:
        return str(pid)
    text = " ".join(a.decode(errors="replace") for a in argv)
    for mod, name in (
        ("services.tracker_worker", "worker"),
        ("services.source", "source"),
        (" serve", "serve"),
        (" subscribe", "subscribe"),
    ):
        if mod in text:
            return name
    return text[:40]


@dataclass
class ProcessSamples:
    """RSS samples (MB) of one process."""

    name: str
    pid: int
    samples: list[tuple[float, float]] = field(default_factory=list)

    def add(self, t: float) -> None:
        v = rss_mb(self.pid)
        if v is not None:
            self.samples.append((t, v))

    def summary(self, start_t: float) -> dict[str, Any]:
        kept = [v for t, v in self.samples if t >= start_t] or [v for _, v in self.samples]
        if not kept:
            return {"process": self.name, "pid": self.pid, "samples": 0}
        return {
            "process": self.name,
            "pid": self.pid,
            "samples": len(kept),
            "start_mb": round(kept[0], 1),
            "peak_mb": round(max(kept), 1),
            "end_mb": round(kept[-1], 1),
            "growth_mb": round(kept[-1] - kept[0], 1),
        }


def _write_clip(out: Path, n_frames: int) -> tuple[Path, Path]:
    from fingermouse import synth

    spec = synth.quick_scene("plain", n_frames=n_frames)
    mp4 = synth.write_scene(spec, out)
    row = synth.generate_truth(spec)[0]
    init = {k: row[k] for k in ("mcp", "pip", "dip", "tip")}
    init["flex_sign"] = row["flex_sign"]
    init_path = out / "init.json"
    init_path.write_text(json.dumps(init))
    return Path(mp4), init_path


def _exe(name: str) -> list[str]:
    script = Path(sys.executable).with_name(name)
    if script.exists():
        return [str(script)]
    return [sys.executable, "-m", "fingermouse.cli"]


def soak(
    minutes: float,
    clicks: bool,
    fast: bool = False,
    sample_s: float = 5.0,
    n_frames: int = 300,
    log: Any = sys.stderr,
) -> dict[str, Any]:
    """One variant: ``serve --loop`` on a generated clip and a subscriber for
    ``minutes`` from the first finger event; RSS start/peak/end of every process."""
    tmp = Path(tempfile.mkdtemp(prefix="fm-soak-"))
    procs: list[subprocess.Popen[bytes]] = []
    counts = {"finger": 0, "gesture": 0, "click": 0, "error": 0}
    serve_log = None
    reader: threading.Thread | None = None
    try:
        mp4, init = _write_clip(tmp, n_frames)
        events = f"ipc://{tmp}/events"
        serve_cmd = [
            *_exe("fingermouse"), "serve", "--source", str(mp4), "--loop", "--init", str(init),
            "--events", events, "--frames", f"ipc://{tmp}/frames",
        ]  # fmt: skip
        if fast:
            serve_cmd.append("--fast")
        if not clicks:
            serve_cmd += ["--mouse", json.dumps(NO_CLICKS_MOUSE)]
        serve_log = open(tmp / "serve.log", "wb")  # noqa: SIM115
        serve = subprocess.Popen(serve_cmd, stdout=serve_log, stderr=serve_log)
        procs.append(serve)
        sub = subprocess.Popen(
            [*_exe("fingermouse"), "subscribe", events, "--topic", "finger", "--topic",
             "gesture", "--topic", "error"],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        procs.append(sub)
        first_finger = threading.Event()

        def read() -> None:
            assert sub.stdout is not None
            for line in sub.stdout:
                try:
                    ev = json.loads(line)
                except ValueError:
                    continue
                kind = ev.get("type")
                if kind in counts:
                    counts[kind] += 1
                if kind == "finger":
                    first_finger.set()
                if kind == "gesture" and ev.get("kind") == "click":
                    counts["click"] += 1

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        watched: dict[int, ProcessSamples] = {}
        t0 = time.monotonic()
        # the measured time starts at the first finger event (start-up and the
        # kernels' warm-up are not part of it), at most start_timeout_s after the start
        start_timeout_s = 300.0
        start_t: float | None = None
        while True:
            now = time.monotonic() - t0
            if start_t is not None and now >= start_t + 60 * minutes:
                break
            if start_t is None and now > start_timeout_s:
                break
            for pid in [serve.pid, *_children(serve.pid), sub.pid]:
                if pid not in watched:
                    watched[pid] = ProcessSamples(_name(pid), pid)
                watched[pid].add(now)
            if start_t is None and first_finger.is_set():
                start_t = now
            if serve.poll() is not None:
                raise RuntimeError(
                    f"serve exited with {serve.returncode}: "
                    + (tmp / "serve.log").read_text(errors="replace")[-2000:]
                )
            time.sleep(sample_s if start_t is not None else min(sample_s, 0.5))
        if start_t is None:
            raise RuntimeError("no finger event during the run")
        rows = [w.summary(start_t) for w in watched.values() if w.samples]
        return {
            "variant": "clicks" if clicks else "noclicks",
            "minutes": minutes,
            "fast": fast,
            "events": dict(counts),
            "processes": rows,
        }
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if reader is not None:
            reader.join(10)
        for p in procs:
            if p.stdout is not None:
                p.stdout.close()
        if serve_log is not None:
            serve_log.close()
        shutil.rmtree(tmp, ignore_errors=True)


def oversize_probe(size_mb: int = 200) -> dict[str, Any]:
    """A tracker worker receives one frame message with a ``size_mb`` MB header
    part: its resting and peak RSS (VmHWM), and whether it still tracks."""
    import numpy as np
    import zmq

    from services import bus

    tmp = Path(tempfile.mkdtemp(prefix="fm-oversize-"))
    ctx = zmq.Context()
    push = ctx.socket(zmq.PUSH)
    push.linger = 0
    worker = None
    sub = None
    try:
        frames = f"ipc://{tmp}/frames"
        push.bind(frames)
        init = tmp / "init.json"
        init.write_text(json.dumps({"mcp": [300, 300], "pip": [330, 260], "dip": [350, 235],
                                    "tip": [365, 215]}))  # fmt: skip
        worker = subprocess.Popen(
            [sys.executable, "-m", "services.tracker_worker", "--frames", frames, "--events",
             f"ipc://{tmp}/events", "--mode", "lossless", "--init", str(init)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        sub = bus.make_event_subscriber(ctx, f"ipc://{tmp}/events", ["status", "error"])
        deadline = time.monotonic() + 120
        while not sub.poll(200) and time.monotonic() < deadline:
            pass
        time.sleep(1.0)
        resting = rss_mb(worker.pid)
        big = np.zeros(size_mb << 20, dtype=np.uint8)  # the sender's memory, not the worker's
        push.send_multipart([bus.TOPIC_FRAME, big.data, b""], copy=False)
        time.sleep(3.0)
        del big
        # still alive and still publishing its heartbeat
        while sub.poll(0):
            sub.recv_multipart()
        heartbeat = sub.poll(5000) > 0
        alive = worker.poll() is None
        peak = peak_rss_mb(worker.pid)
        return {
            "message_mb": size_mb,
            "worker_resting_mb": None if resting is None else round(resting, 1),
            "worker_peak_mb": None if peak is None else round(peak, 1),
            "worker_alive": alive and heartbeat,
        }
    finally:
        if worker is not None:
            if worker.poll() is None:
                worker.send_signal(signal.SIGTERM)
            try:
                worker.wait(15)
            except subprocess.TimeoutExpired:
                worker.kill()
                worker.wait()
        push.close()
        if sub is not None:
            sub.close()
        ctx.term()
        shutil.rmtree(tmp, ignore_errors=True)


def _print_table(result: dict[str, Any], out: Any = sys.stdout) -> None:
    ev = result["events"]
    print(
        f"\n{result['variant']}: {result['minutes']:g} min{' (fast)' if result['fast'] else ''}, "
        f"{ev['finger']} finger events, {ev['click']} clicks, {ev['error']} errors",
        file=out,
    )
    print(f"{'process':<10} {'start MB':>9} {'peak MB':>9} {'end MB':>9} {'growth':>8}", file=out)
    for r in result["processes"]:
        if not r.get("samples"):
            continue
        print(
            f"{r['process']:<10} {r['start_mb']:>9.1f} {r['peak_mb']:>9.1f} {r['end_mb']:>9.1f} "
            f"{r['growth_mb']:>+8.1f}",
            file=out,
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m services.soak_bench",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--minutes", type=float, default=20.0, help="per variant (default 20)")
    parser.add_argument("--variants", default=",".join(VARIANTS),
                        help="comma-separated: noclicks, clicks (default both)")  # fmt: skip
    parser.add_argument("--fast", action="store_true", help="source without real-time pacing")
    parser.add_argument("--sample", type=float, default=5.0, metavar="S", help="sampling interval")
    parser.add_argument("--frames", type=int, default=300, help="clip length (looped)")
    parser.add_argument("--oversize", action="store_true", help="run the 200 MB message probe")
    parser.add_argument("--json", action="store_true", help="one JSON object per result")
    args = parser.parse_args(argv)
    results: list[dict[str, Any]] = []
    if args.oversize:
        r = oversize_probe()
        results.append(r)
        if not args.json:
            print(
                f"200 MB frame header: worker resting {r['worker_resting_mb']} MB, peak "
                f"{r['worker_peak_mb']} MB, still running: {r['worker_alive']}"
            )
    else:
        for variant in args.variants.split(","):
            variant = variant.strip()
            if variant not in VARIANTS:
                parser.error(f"unknown variant {variant!r} (expected {VARIANTS})")
            r = soak(args.minutes, variant == "clicks", args.fast, args.sample, args.frames)
            results.append(r)
            if not args.json:
                _print_table(r)
    if args.json:
        for r in results:
            print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())

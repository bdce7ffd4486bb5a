"""Throughput of the walker service: jobs per minute with 1 and 2 Dask workers.

``python -m services.walker_bench [--jobs 8] [--workers 1 2] [--frames 40] [--size 160x120]``

Renders ``--jobs`` short walking clips (``walker synth``, static camera, one
seed each, so no two share a content key), then for each worker count starts
the real service (``python -m services.walker_service --workers W``, a fresh
state directory, so nothing is a stored result), waits until its workers are
up, submits every clip at once through the jobs socket and times from the
submission to the last ``walker.result`` on the events socket. Prints one
line per worker count and the speed-up of the last over the first.

``--cluster sessions`` runs the same service with ``--scheduler`` on a
``dask scheduler`` and one ``dask worker`` process per worker, each started
in its own session. On a Linux machine with ``sched_autogroup`` (this one)
the kernel shares the CPU between sessions, not processes: while other
sessions keep the cores busy, a LocalCluster's workers, all in the
service's session, share one session's slice however many they are, as
they would not across machines.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import psutil  # type: ignore[import-untyped]
import zmq

from services import bus, schemas
from services.walker_client import submit

SETTINGS = schemas.CaptureSettings(model="cgm23", resynth=False, overlay=False)


def make_clips(outdir: Path, n: int, frames: int, size: str) -> list[Path]:
    """``n`` static-camera walking clips, seeds 1..n."""
    from walker.cli import main as walker_main

    clips = []
    for seed in range(1, n + 1):
        d = outdir / f"seed{seed}"
        args = ["synth", str(d), "--scene", "static_cam", "--frames", str(frames)]
        with contextlib.redirect_stdout(io.StringIO()):
            status = walker_main([*args, "--size", size, "--seed", str(seed)])
        if status != 0:
            raise RuntimeError("walker synth failed")
        clip = outdir / f"walk{seed}.mp4"
        (d / "static_cam.mp4").rename(clip)
        clips.append(clip)
    return clips


def _start_cluster(run: Path, workers: int) -> tuple[str, list[subprocess.Popen[bytes]]]:
    """A ``dask scheduler`` and ``workers`` ``dask worker`` processes, each in
    its own session; returns the scheduler's address and the processes."""
    sched_file = run / "scheduler.json"
    dask = [sys.executable, "-m"]
    quiet: dict[str, Any] = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [
        subprocess.Popen(
            [*dask, "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0"]
            + ["--no-dashboard", "--scheduler-file", str(sched_file)],
            start_new_session=True,
            **quiet,
        )
    ]
    deadline = time.monotonic() + 60
    while not sched_file.exists():
        if time.monotonic() > deadline:
            raise RuntimeError("the dask scheduler did not start")
        time.sleep(0.1)
    time.sleep(0.2)
    address = str(json.loads(sched_file.read_text())["address"])
    for _ in range(workers):
        procs.append(
            subprocess.Popen(
                [*dask, "distributed.cli.dask_worker", address, "--nthreads", "1"]
                + ["--nworkers", "1", "--no-dashboard"],
                start_new_session=True,
                **quiet,
            )
        )
    return address, procs


def run_once(
    clips: list[Path],
    workers: int,
    tmp: Path,
    timeout_s: float,
    name: str = "",
    sessions: bool = False,
) -> dict[str, Any]:
    """Start a service with ``workers`` workers and time all ``clips`` through
    it. ``sessions``: the workers are ``dask worker`` processes, each in its
    own session, and the service is given their scheduler (``--scheduler``)."""
    run = tmp / (name or f"w{workers}")
    runtime = run / "rt"
    runtime.mkdir(parents=True, mode=0o700)
    jobs_ep, events_ep = f"ipc://{runtime}/jobs", f"ipc://{runtime}/events"
    cluster: list[subprocess.Popen[bytes]] = []
    cmd = [sys.executable, "-m", "services.walker_service", "--workers", str(workers)]
    if sessions:
        address, cluster = _start_cluster(run, workers)
        cmd += ["--scheduler", address]
    cmd += ["--state-dir", str(run / "state"), "--jobs", jobs_ep, "--events", events_ep]
    cmd += ["--heartbeat", "0.25"]
    with open(run / "service.log", "w") as log:
        service = subprocess.Popen(
            cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=sessions
        )
    ctx: zmq.Context[Any] = zmq.Context()
    sub = bus.make_event_subscriber(ctx, events_ep, ["walker."], rcvhwm=100_000)
    try:
        deadline = time.monotonic() + 120
        while True:  # the service is up when its heartbeat counts all workers
            if time.monotonic() > deadline or service.poll() is not None:
                raise RuntimeError(f"the service did not start (see {run / 'service.log'})")
            if sub.poll(200):
                topic, data = sub.recv_multipart()
                event = schemas.decode_walker_event(topic, data)
                if isinstance(event, schemas.WalkerStatus) and event.workers >= workers:
                    break
        rss_ready = _rss(service.pid)
        specs = [
            schemas.WalkerJobSpec(video=str(c), out=str(run / "res"), settings=SETTINGS)
            for c in clips
        ]
        t0 = time.monotonic()
        infos = submit(ctx, jobs_ep, specs, timeout_s=30)
        ids = {i.job_id for i in infos}
        ended: dict[str, schemas.WalkerEvent] = {}
        while len(ended) < len(ids):
            if time.monotonic() - t0 > timeout_s:
                raise RuntimeError(f"timed out with {len(ended)} of {len(ids)} jobs done")
            if not sub.poll(500):
                continue
            topic, data = sub.recv_multipart()
            event = schemas.decode_walker_event(topic, data)
            job_id = getattr(event, "job_id", None)
            if job_id in ids and isinstance(event, schemas.WalkerResult | schemas.WalkerFailed):
                ended[job_id] = event
        seconds = time.monotonic() - t0
        rss_end = _rss(service.pid)
        workers_rss = _children_rss(service.pid)
        for proc in cluster[1:]:
            workers_rss += [_rss(proc.pid), *_children_rss(proc.pid)]
    finally:
        sub.close()
        ctx.destroy(linger=0)
        service.send_signal(signal.SIGTERM)
        try:
            service.wait(60)
        except subprocess.TimeoutExpired:
            service.kill()
            service.wait()
        for proc in reversed(cluster):
            try:
                os.killpg(proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()

    failed = [e for e in ended.values() if isinstance(e, schemas.WalkerFailed)]
    cpu = 0.0
    busy = sum(float(getattr(e, "seconds", None) or 0.0) for e in ended.values())
    for e in ended.values():
        if isinstance(e, schemas.WalkerResult):
            meta = json.loads(Path(e.meta).read_text())
            cpu += float(meta.get("timings_s", {}).get("cpu", 0.0))
    return {
        "workers": workers,
        "cluster": "sessions" if sessions else "local",
        "jobs": len(ids),
        "failed": len(failed),
        "seconds": seconds,
        "jobs_per_minute": 60.0 * len(ids) / seconds,
        "load_average": os.getloadavg()[0],
        "capture_cpu_s": cpu,
        # the jobs' own wall times over the run's: how many ran at once on average
        "concurrency": busy / seconds,
        "service_rss_mb_ready": rss_ready / 2**20,
        "service_rss_mb_end": rss_end / 2**20,
        "worker_rss_mb_max": max(workers_rss, default=0) / 2**20,
    }


def _rss(pid: int) -> int:
    return int(psutil.Process(pid).memory_info().rss)


def _children_rss(pid: int) -> list[int]:
    """RSS of the worker processes (the children that are not the resource
    tracker)."""
    out = []
    for child in psutil.Process(pid).children(recursive=True):
        try:
            if "resource_tracker" not in " ".join(child.cmdline()):
                out.append(int(child.memory_info().rss))
        except psutil.NoSuchProcess:
            continue
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.walker_bench", description=__doc__)
    parser.add_argument("--jobs", type=int, default=8, help="clips per run (default 8)")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts")
    parser.add_argument("--frames", type=int, default=40, help="frames per clip (default 40)")
    parser.add_argument("--size", default="160x120", help="clip size WxH (default 160x120)")
    parser.add_argument("--timeout", type=float, default=900.0, help="per run, s")
    parser.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="rounds, the worker counts alternating in each; the medians are compared",
    )
    parser.add_argument(
        "--cluster",
        choices=("local", "sessions"),
        default="local",
        help="local: the service's own LocalCluster (default); sessions: a dask scheduler "
        "and one dask worker process per worker, each in its own session (--scheduler)",
    )
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="wkb-"))
    try:
        clips = make_clips(tmp / "clips", args.jobs, args.frames, args.size)
        print(
            f"walker service throughput: {args.jobs} jobs of {args.frames} frames "
            f"{args.size}, {args.cluster} cluster, {os.cpu_count()} cores, load average "
            f"{os.getloadavg()[0]:.1f} at the start"
        )
        results = []
        for round_ in range(max(1, args.repeat)):
            for w in args.workers:
                r = run_once(
                    clips, w, tmp, args.timeout, f"w{w}-r{round_}", args.cluster == "sessions"
                )
                results.append(r)
                _print_run(r)
        medians = {
            w: statistics.median(r["jobs_per_minute"] for r in results if r["workers"] == w)
            for w in args.workers
        }
        if len(medians) > 1:
            first, last = args.workers[0], args.workers[-1]
            speedup = medians[last] / medians[first]
            print(
                "  median jobs/min: "
                + ", ".join(f"{w} worker(s) {m:.1f}" for w, m in medians.items())
                + f"; speed-up {last} vs {first} workers: {speedup:.2f}x "
                f"(load average {os.getloadavg()[0]:.1f} at the end)"
            )
        if args.json is not None:
            args.json.write_text(json.dumps(results, indent=1) + "\n")
        return 0 if all(r["failed"] == 0 for r in results) else 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _print_run(r: dict[str, Any]) -> None:
    w = r["workers"]
    print(
        f"  {w} worker{'s' if w > 1 else ' '}: {r['jobs']} jobs in {r['seconds']:.1f} s = "
        f"{r['jobs_per_minute']:.1f} jobs/min ({r['failed']} failed, capture CPU "
        f"{r['capture_cpu_s'] / max(r['jobs'], 1):.2f} s/job, {r['concurrency']:.2f} jobs "
        f"running on average; service RSS "
        f"{r['service_rss_mb_ready']:.0f} -> {r['service_rss_mb_end']:.0f} MB, "
        f"largest worker {r['worker_rss_mb_max']:.0f} MB; load average "
        f"{r['load_average']:.1f})",
        flush=True,
    )


if __name__ == "__main__":
    sys.exit(main())

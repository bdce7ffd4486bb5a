"""The walker service with real processes (issue 16).

A local Dask cluster of two worker processes started by the service, the
service, a subscriber process (and the C subscriber of docs/examples when a
C compiler and libzmq's headers are there), and ``walker submit`` /
``walker jobs`` as commands. Six jobs, one of them a corrupt file; one Dask
worker is killed with SIGKILL in the middle of a job; the service is killed
with SIGKILL while jobs are pending and started again on the same journal.
At the end: five complete, valid results, one failed job with its error, no
duplicate or half-written output, and every job's events in order.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from services import schemas

ROOT = Path(__file__).resolve().parents[1]
C_EXAMPLE = ROOT / "docs" / "examples" / "walker_follow.c"

#: the clips: static camera, CLIP_FRAMES frames of 160x120, five seeds (different
#: content); long enough that jobs are still pending when the service is killed
#: (40 frames were not, once the capture got faster)
SEEDS = (1, 2, 3, 4, 5)
CLIP_FRAMES = 90
SETTINGS = ["--model", "cgm23", "--no-resynth", "--no-overlay"]

#: meta.json fields of the contract (../shared/DESIGN.md, "Walker conventions")
META_FIELDS = (
    "fps",
    "frames",
    "period_frames",
    "phase",
    "pose",
    "anchor_frames",
    "complement_anchor_frames",
    "torso",
    "angles_deg",
    "recognition_angles_deg",
)

SUBSCRIBER = r"""
import sys, zmq
ctx = zmq.Context()
sub = ctx.socket(zmq.SUB)
sub.setsockopt(zmq.LINGER, 0)
sub.setsockopt(zmq.RCVHWM, 100000)
sub.setsockopt(zmq.RECONNECT_IVL, 100)
sub.setsockopt(zmq.RECONNECT_IVL_MAX, 200)
sub.setsockopt(zmq.SUBSCRIBE, b"walker.")
sub.connect(sys.argv[1])
with open(sys.argv[2], "w") as out:
    while True:
        topic, payload = sub.recv_multipart()
        out.write(topic.decode() + "\t" + payload.decode() + "\n")
        out.flush()
"""


def _env(runtime: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["FINGERMOUSE_RUNTIME_DIR"] = str(runtime)
    env["PYTHONUNBUFFERED"] = "1"
    return env


class _Events:
    """The subscriber's file, read as it grows."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.events: list[schemas.WalkerEvent] = []
        self._offset = 0

    def poll(self) -> list[schemas.WalkerEvent]:
        if not self.path.exists():
            return self.events
        with open(self.path, encoding="utf-8") as f:
            f.seek(self._offset)
            text = f.read()
        complete = text[: text.rfind("\n") + 1]
        self._offset += len(complete.encode())
        for line in complete.splitlines():
            topic, payload = line.split("\t", 1)
            self.events.append(schemas.decode_walker_event(topic, payload))
        return self.events

    def wait_for(self, predicate, timeout: float, what: str):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for event in self.poll():
                if predicate(event):
                    return event
            time.sleep(0.05)
        raise AssertionError(f"timed out waiting for {what}; events: {len(self.events)}")

    def of(self, job_id: str) -> list[schemas.WalkerEvent]:
        return [e for e in self.poll() if getattr(e, "job_id", None) == job_id]


def _start_service(state: Path, jobs_ep: str, events_ep: str, env, log: Path) -> subprocess.Popen:
    with open(log, "a") as stdout:
        return _popen(stdout, state, jobs_ep, events_ep, env)


def _popen(stdout, state: Path, jobs_ep: str, events_ep: str, env) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.walker_service",
            "--workers",
            "2",
            "--state-dir",
            str(state),
            "--jobs",
            jobs_ep,
            "--events",
            events_ep,
            "--wait-subscriber",
            "10",
            "--heartbeat",
            "0.5",
        ],
        env=env,
        stdout=stdout,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )


def _children(pid: int) -> list[int]:
    import psutil

    try:
        return [p.pid for p in psutil.Process(pid).children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def _alive(pid: int) -> bool:
    import psutil

    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _c_follower(tmp: Path) -> Path | None:
    if shutil.which("cc") is None or not Path("/usr/include/zmq.h").exists():
        return None
    exe = tmp / "walker_follow"
    subprocess.run(
        ["cc", "-O2", "-Wall", "-o", str(exe), str(C_EXAMPLE), "-lzmq"], check=True, timeout=60
    )
    return exe


def _check_order(events: list[schemas.WalkerEvent], complete: bool = True) -> int:
    """Events of one job, in the order seen: seq strictly increasing, accepted
    first, at most one terminal event and it is last (and there, when
    ``complete``), attempts never go back, progress never goes back within an
    attempt. Returns the number of seq gaps."""
    assert events, "no event"
    assert isinstance(events[0], schemas.WalkerAccepted), events[0]
    assert events[0].seq == 1
    seqs = [e.seq for e in events]
    assert seqs == sorted(set(seqs)), f"seq not strictly increasing: {seqs}"
    terminal = [e for e in events if isinstance(e, schemas.WalkerResult | schemas.WalkerFailed)]
    assert len(terminal) <= 1 and (not terminal or events[-1] is terminal[0]), [
        e.type for e in events
    ]
    assert terminal or not complete, [e.type for e in events]
    attempt, position = 0, (-1, -1)
    for e in events:
        if isinstance(e, schemas.WalkerStarted):
            assert e.attempt > attempt, (e.attempt, attempt)
            attempt, position = e.attempt, (-1, -1)
        elif isinstance(e, schemas.WalkerProgress):
            assert e.attempt == attempt
            now = (e.stage_index, e.frames_done)
            assert now >= position, (now, position)
            position = now
    return sum(b - a - 1 for a, b in zip(seqs, seqs[1:], strict=False))


def _check_across_the_kill(events: list[schemas.WalkerEvent], restarted_at: float) -> bool:
    """A job pending when the service was killed, as one subscriber saw it.

    The SIGKILL drops what the service had counted and not yet sent (docs/
    protocol.md section 9: "a gap in seq means ..."), each subscriber's queue
    on its own, so the first run's events it saw are seq 1..k, a prefix; and
    the restarted service's events, once the subscriber is back, come without
    a gap and end in the job's terminal event. A job whose terminal event was
    lost at the kill has none from the restarted service: the journal holds
    its end (checked through ``walker jobs``). True when the restarted
    service's events of the job were seen."""
    before = [e.seq for e in events if e.time < restarted_at]
    after = [e for e in events if e.time >= restarted_at]
    assert before == list(range(1, len(before) + 1)), before
    if after:
        seqs = [e.seq for e in after]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), seqs
        assert isinstance(after[-1], schemas.WalkerResult | schemas.WalkerFailed), after[-1]
    _check_order(events, complete=bool(after))
    return bool(after)


@pytest.mark.timeout(300)
def test_six_jobs_a_killed_worker_and_a_restarted_service():
    tmp = Path(tempfile.mkdtemp(prefix="wks-"))  # short: ipc paths are limited to 107 bytes
    procs: list[subprocess.Popen] = []
    try:
        _run_scenario(tmp, procs)
    finally:
        for p in procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(10)
        shutil.rmtree(tmp, ignore_errors=True)


def _run_scenario(tmp: Path, procs: list[subprocess.Popen]) -> None:
    t_start = time.monotonic()
    phases: list[str] = []

    def mark(what: str) -> None:
        phases.append(f"{time.monotonic() - t_start:6.1f} s  {what}")

    runtime, state, res = tmp / "rt", tmp / "state", tmp / "res"
    runtime.mkdir(mode=0o700)
    env = _env(runtime)
    jobs_ep, events_ep = f"ipc://{runtime}/jobs", f"ipc://{runtime}/events"

    # ---- the clips: five walking videos from `walker synth`, one corrupt file
    from walker.cli import main as walker_main

    videos = []
    for seed in SEEDS:
        out = tmp / f"clips{seed}"
        args = ["synth", str(out), "--scene", "static_cam", "--frames", str(CLIP_FRAMES)]
        args += ["--size", "160x120"]
        assert walker_main([*args, "--seed", str(seed)]) == 0
        video = tmp / f"walk{seed}.mp4"
        (out / "static_cam.mp4").rename(video)
        videos.append(video)
    corrupt = tmp / "corrupt.mp4"
    good = videos[0].read_bytes()
    corrupt.write_bytes(good[:64] + bytes(range(256)) * 40)  # an mp4 header, then garbage
    videos.insert(3, corrupt)
    mark("clips rendered")

    # ---- subscribers, then the service
    events_file = tmp / "events.tsv"
    procs.append(
        subprocess.Popen(
            [sys.executable, "-c", SUBSCRIBER, events_ep, str(events_file)],
            env=env,
            start_new_session=True,
        )
    )
    follower = _c_follower(tmp)
    c_out = tmp / "c_follow.txt"
    if follower is not None:
        with open(c_out, "w") as stdout:
            procs.append(
                subprocess.Popen(
                    [str(follower), events_ep, "", "240"], stdout=stdout, start_new_session=True
                )
            )
    log = tmp / "service.log"
    service = _start_service(state, jobs_ep, events_ep, env, log)
    procs.append(service)
    events = _Events(events_file)
    events.wait_for(lambda e: e.type == "walker.status", 60, "the first heartbeat")
    mark("service up")

    # ---- six jobs
    out = subprocess.run(
        [sys.executable, "-m", "walker.cli", "submit", *map(str, videos), "--out", str(res)]
        + SETTINGS
        + ["--json", "--jobs", jobs_ep, "--timeout", "30"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    infos = [schemas.WalkerJobInfo.model_validate_json(line) for line in out.stdout.splitlines()]
    assert len(infos) == 6 and len({i.job_id for i in infos}) == 6
    ids = [i.job_id for i in infos]
    corrupt_id = ids[3]

    # ---- SIGKILL the worker of a job in the middle of it
    def mid_job(e):
        return (
            isinstance(e, schemas.WalkerProgress)
            and e.job_id != corrupt_id
            and e.attempt == 1
            and e.stage_index >= 1
        )

    mark("six jobs accepted")
    victim = events.wait_for(mid_job, 120, "a job in its second stage")
    started = [
        e
        for e in events.of(victim.job_id)
        if isinstance(e, schemas.WalkerStarted) and e.attempt == 1
    ][0]
    os.kill(started.pid, signal.SIGKILL)
    mark("worker killed")
    events.wait_for(
        lambda e: (
            isinstance(e, schemas.WalkerStarted) and e.job_id == victim.job_id and e.attempt == 2
        ),
        120,
        "Dask to run the killed worker's job again",
    )

    # ---- SIGKILL the service while jobs are pending, then start it again
    events.wait_for(
        lambda e: isinstance(e, schemas.WalkerResult), 120, "a first result before the kill"
    )
    terminal = (schemas.WalkerResult, schemas.WalkerFailed)
    ended = {e.job_id for e in events.poll() if isinstance(e, terminal)}
    pending_at_kill = [j for j in ids if j not in ended]
    mark(f"service killed with {len(pending_at_kill)} jobs pending")
    # the killed worker's job has just started again: it at least is pending
    # (on an idle machine the other worker had finished all the rest: 1 pending)
    assert len(pending_at_kill) >= 1, "the jobs ended too early to test a restart"
    workers = _children(service.pid)
    os.kill(service.pid, signal.SIGKILL)
    service.wait(10)
    deadline = time.monotonic() + 30
    while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in workers), "the local cluster outlived its service"
    restarted_at = time.time()  # the events' clock: every later one is the new service's
    service = _start_service(state, jobs_ep, events_ep, env, log)
    procs.append(service)
    mark("service restarted")

    # ---- the same six videos again, with --wait: the same jobs come back
    out = subprocess.run(
        [sys.executable, "-m", "walker.cli", "submit", *map(str, videos), "--out", str(res)]
        + SETTINGS
        + ["--wait", "--wait-timeout", "200", "--jobs", jobs_ep, "--events", events_ep]
        + ["--timeout", "60"],
        env=env,
        capture_output=True,
        text=True,
        timeout=260,
    )
    assert out.returncode == 1, out.stdout + out.stderr  # one job failed
    assert "6 jobs: 5 done, 1 failed" in out.stdout, out.stdout
    mark("all jobs ended")
    for job_id in ids:
        assert job_id in out.stdout  # the same jobs, not new ones

    # ---- the journal, through `walker jobs`
    out = subprocess.run(
        [sys.executable, "-m", "walker.cli", "jobs", "--json", "--jobs", jobs_ep],
        env=env,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 0, out.stderr
    jobs = {
        i.job_id: i
        for i in (schemas.WalkerJobInfo.model_validate_json(x) for x in out.stdout.splitlines())
    }
    assert set(jobs) == set(ids)
    assert [jobs[j].state for j in ids] == ["done"] * 3 + ["failed"] + ["done"] * 2
    failed = jobs[corrupt_id]
    assert failed.code == "unreadable"
    assert "corrupt.mp4" in failed.error, failed.error
    assert "corrupt file" in failed.error or "corrupt or empty" in failed.error, failed.error
    assert jobs[victim.job_id].attempts >= 2

    # ---- the results: five complete directories, nothing else
    entries = sorted(p.name for p in res.iterdir())
    assert len(entries) == 5, entries
    assert not [n for n in entries if n.startswith(".")], entries  # no temporary left
    outs = {jobs[j].out for j in ids if j != corrupt_id}
    assert outs == {str(res / n) for n in entries}
    for j in ids:
        if j == corrupt_id:
            continue
        out_dir = Path(jobs[j].out)
        meta = json.loads((out_dir / "meta.json").read_text())
        for name in META_FIELDS:
            assert name in meta, name
        n = meta["frames"]
        assert n == CLIP_FRAMES and len(meta["pose"]) == n and len(meta["torso"]) == n
        assert all(len(p) == 2 for p in meta["torso"])
        assert all(len(v) == n for v in meta["angles_deg"].values())
        assert all(len(v) == n for v in meta["recognition_angles_deg"].values())
        assert meta["period_frames"] > 0 and 0 <= meta["phase"] < 1
        for rel in meta["files"].values():
            assert (out_dir / rel).exists(), rel  # every file it names is there
        marker = json.loads((out_dir / "walker_job.json").read_text())
        assert marker["key"] == jobs[j].key and marker["job_id"] == j

    # ---- every job's events, in order (both service runs, one subscriber)
    service.send_signal(signal.SIGTERM)
    assert service.wait(30) == 0
    events.wait_for(
        lambda e: isinstance(e, schemas.WalkerStatus) and e.state == "ended", 10, "the last status"
    )
    seen_after_restart = []
    for j in ids:
        mine = events.of(j)
        if j in pending_at_kill:
            seen_after_restart.append(_check_across_the_kill(mine, restarted_at))
        else:
            # ended before the kill: every event, in order, none missing
            assert _check_order(mine) == 0, [e.seq for e in mine]
        assert any(isinstance(e, schemas.WalkerStarted) for e in mine)
        if mine[-1].type in ("walker.result", "walker.failed"):
            assert mine[-1].type == ("walker.failed" if j == corrupt_id else "walker.result")
        if j == corrupt_id and isinstance(mine[-1], schemas.WalkerFailed):
            assert mine[-1].code == "unreadable"
        if j != corrupt_id:
            assert any(isinstance(e, schemas.WalkerProgress) for e in mine)
    # the killed worker's job was running again at the kill: the restarted
    # service ran it, and this subscriber saw that run to its end
    assert any(seen_after_restart), pending_at_kill

    if follower is not None:
        time.sleep(0.3)
        lines = c_out.read_text().splitlines()
        for j in ids:
            mine = [ln.split() for ln in lines if ln.split()[1:2] == [j]]
            python_side = [e.seq for e in events.of(j)]
            c_side = [int(x[2]) for x in mine]
            if j in pending_at_kill:
                # what the kill dropped differs between subscribers (each its own
                # queue): the C side's seqs still only grow, and end in the
                # terminal event if it has one
                assert c_side == sorted(set(c_side)), j
                ends = [x[0] for x in mine if x[0] in ("walker.result", "walker.failed")]
                assert len(ends) <= 1 and (not ends or mine[-1][0] == ends[0]), j
            else:
                assert c_side == python_side, j
                assert mine[-1][0] == ("walker.failed" if j == corrupt_id else "walker.result")
    mark(f"checked (load average {os.getloadavg()[0]:.1f})")
    print("\n".join(phases), file=sys.stderr)


@pytest.mark.timeout(240)
def test_the_same_service_on_an_existing_cluster():
    """--scheduler: the service uses a cluster someone else started (a
    `dask scheduler` and a `dask worker` process), and leaves it running."""
    tmp = Path(tempfile.mkdtemp(prefix="wkc-"))
    procs: list[subprocess.Popen] = []
    try:
        runtime = tmp / "rt"
        runtime.mkdir(mode=0o700)
        env = _env(runtime)
        jobs_ep, events_ep = f"ipc://{runtime}/jobs", f"ipc://{runtime}/events"
        from walker.cli import main as walker_main

        args = ["synth", str(tmp / "c"), "--scene", "static_cam", "--frames", "40"]
        assert walker_main([*args, "--size", "160x120", "--seed", "7"]) == 0
        clip = tmp / "c" / "static_cam.mp4"
        sched_file = tmp / "scheduler.json"
        dask = [sys.executable, "-m"]
        procs.append(
            subprocess.Popen(
                [*dask, "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0"]
                + ["--no-dashboard", "--scheduler-file", str(sched_file)],
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
            )
        )
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        worker = subprocess.Popen(
            [*dask, "distributed.cli.dask_worker", address, "--nthreads", "1", "--nworkers", "1"]
            + ["--no-dashboard"],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        procs.append(worker)
        cmd = [sys.executable, "-m", "services.walker_service", "--scheduler", address]
        cmd += ["--state-dir", str(tmp / "state"), "--jobs", jobs_ep, "--events", events_ep]
        with open(tmp / "service.log", "w") as log:
            service = subprocess.Popen(
                cmd, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
            )
        procs.append(service)
        events_file = tmp / "events.tsv"
        procs.append(
            subprocess.Popen(
                [sys.executable, "-c", SUBSCRIBER, events_ep, str(events_file)],
                env=env,
                start_new_session=True,
            )
        )
        events = _Events(events_file)
        events.wait_for(
            lambda e: isinstance(e, schemas.WalkerStatus) and e.workers >= 1,
            90,
            "the service to see the cluster's worker",
        )
        out = subprocess.run(
            [sys.executable, "-m", "walker.cli", "submit", str(clip), "--out", str(tmp / "res")]
            + SETTINGS
            + ["--wait", "--wait-timeout", "150", "--jobs", jobs_ep, "--events", events_ep],
            env=env,
            capture_output=True,
            text=True,
            timeout=180,
        )
        assert out.returncode == 0, out.stdout + out.stderr + (tmp / "service.log").read_text()
        assert "1 jobs: 1 done, 0 failed" in out.stdout
        meta = json.loads((tmp / "res" / "static_cam" / "meta.json").read_text())
        assert meta["frames"] == 40
        (status,) = [e for e in events.poll() if isinstance(e, schemas.WalkerStatus)][:1]
        assert status.scheduler == address
        service.send_signal(signal.SIGTERM)
        assert service.wait(30) == 0
        assert worker.poll() is None  # the cluster is not the service's to stop
    finally:
        for p in procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(10)
        shutil.rmtree(tmp, ignore_errors=True)

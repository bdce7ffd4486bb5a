"""The walker service's parts, one at a time (issue 16): the wire schemas,
the SQLite journal, content keys, the task's output protocol, the request
handling, the commands and the C subscriber. The whole service with real
processes is ``tests/test_walker_service_integration.py``."""

from __future__ import annotations

import inspect
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import zmq

from services import bus, schemas
from services.walker_jobs import (
    RESULT_MARKER,
    Journal,
    content_key,
    result_is_complete,
)

ROOT = Path(__file__).resolve().parents[1]
JOB = "0123456789abcdef"
KEY = "ab" * 32


# --------------------------------------------------------------------------- schemas


def _events() -> list[Any]:
    now = time.time()
    return [
        schemas.WalkerAccepted(job_id=JOB, seq=1, time=now, video="/v.mp4", out="/o", key=KEY),
        schemas.WalkerStarted(
            job_id=JOB, seq=2, time=now, attempt=1, worker="tcp://127.0.0.1:1", host="h", pid=7
        ),
        schemas.WalkerProgress(
            job_id=JOB,
            seq=3,
            time=now,
            attempt=1,
            stage="read",
            stage_index=0,
            stages=11,
            frames_done=4,
            frames_total=40,
            fraction=0.01,
            elapsed_s=0.5,
            eta_s=49.5,
        ),
        schemas.WalkerResult(
            job_id=JOB,
            seq=4,
            time=now,
            out="/o",
            meta="/o/meta.json",
            frames=40,
            fps=30.0,
            period_frames=36.1,
            phase=0.25,
            attempts=1,
            seconds=5.0,
        ),
        schemas.WalkerFailed(job_id=JOB, seq=5, time=now, code="capture", error="no walker"),
        schemas.WalkerStatus(
            state="running",
            time=now,
            uptime_s=1.0,
            interval_s=1.0,
            scheduler="tcp://127.0.0.1:8786",
            workers=2,
            accepted=1,
            running=0,
            done=3,
            failed=1,
            in_flight=1,
        ),
    ]


@pytest.mark.parametrize("event", _events(), ids=lambda e: e.type)
def test_walker_events_round_trip(event):
    data = event.to_bytes()
    assert json.loads(data)["type"] == event.type
    assert json.loads(data)["schema_version"] == 1
    assert schemas.decode_walker_event(event.type.encode(), data) == event


def test_walker_topics_are_no_prefix_of_each_other_nor_of_the_finger_topics():
    topics = list(schemas.WALKER_EVENT_TOPICS) + list(schemas.EVENT_TOPICS)
    for a in topics:
        for b in topics:
            assert a == b or not b.startswith(a), (a, b)


@pytest.mark.parametrize(
    ("topic", "data", "why"),
    [
        (b"walker.nothing", b"{}", "unknown walker topic"),
        (b"walker.result", b"[1]", "expected a JSON object"),
        (b"walker.result", b'{"schema_version": 2}', "schema_version"),
        (b"walker.failed", b'{"schema_version": 1, "type": "walker.result"}', "type field"),
        (b"walker.failed", b'{"schema_version": 1, "job_id": "XYZ", "seq": 1}', "job_id"),
        (b"x" * 100, b"{}", "too long"),
    ],
)
def test_walker_decode_refuses(topic, data, why):
    with pytest.raises(schemas.SchemaError, match=why):
        schemas.decode_walker_event(topic, data)


def test_requests_round_trip_and_refuse():
    submit = schemas.WalkerSubmit(jobs=[schemas.WalkerJobSpec(video="/a.mp4", out="/res")])
    assert schemas.decode_walker_request(b"submit", submit.to_bytes()) == submit
    query = schemas.WalkerJobsQuery(ids=[JOB], limit=5)
    assert schemas.decode_walker_request("jobs", query.to_bytes()) == query
    with pytest.raises(schemas.SchemaError, match="unknown request"):
        schemas.decode_walker_request(b"delete", b"{}")
    with pytest.raises(schemas.SchemaError):
        schemas.decode_walker_request(b"submit", b'{"schema_version": 1, "jobs": []}')


def test_capture_settings_are_capture_keywords():
    """Every setting is a keyword of walker.capture.capture, with its default."""
    from walker.capture import DEFAULT_MAX_HEIGHT, capture

    params = inspect.signature(capture).parameters
    defaults = schemas.CaptureSettings().model_dump()
    for name, value in defaults.items():
        assert name in params, name
        assert params[name].default == value, name
    assert defaults["max_height"] == DEFAULT_MAX_HEIGHT


# --------------------------------------------------------------------------- journal


def test_journal_is_durable_and_counts_events(tmp_path):
    path = tmp_path / "jobs.sqlite3"
    settings = schemas.CaptureSettings(model="cgm23")
    with Journal(path) as journal:
        a = journal.insert(key=KEY, video="/a.mp4", out="/res/a", settings=settings)
        b = journal.insert(key="cd" * 32, video="/b.mp4", out="/res/b", settings=settings)
        assert journal.next_seq(a.job_id, state="running", attempts_plus=1) == 2
    # a new connection (a restarted service) sees everything committed
    with Journal(path) as journal:
        row = journal.get(a.job_id)
        assert row is not None and row.state == "running" and row.attempts == 1
        assert row.event_seq == 2 and row.settings == settings
        assert [r.job_id for r in journal.pending(10)] == [a.job_id, b.job_id]
        assert [r.job_id for r in journal.pending(10, exclude={a.job_id})] == [b.job_id]
        assert journal.next_seq(b.job_id, state="failed", code="capture", error="x") == 2
        assert journal.counts() == {"accepted": 0, "running": 1, "done": 0, "failed": 1}
        assert journal.out_taken("/res/a") == KEY and journal.out_taken("/res/z") is None
    with Journal(path, readonly=True) as journal:
        assert [r.job_id for r in journal.recent(1)] == [b.job_id]


def test_journal_reuses_what_a_new_submission_should_get(tmp_path):
    settings = schemas.CaptureSettings()
    out = tmp_path / "res"
    with Journal(tmp_path / "j.sqlite3") as journal:
        row = journal.insert(key=KEY, video="/a.mp4", out=str(out), settings=settings)
        assert journal.reusable(KEY).job_id == row.job_id  # pending: the same job
        journal.next_seq(row.job_id, state="done")
        assert journal.reusable(KEY) is None  # done, but the result is not on disk
        out.mkdir()
        (out / "meta.json").write_text("{}")
        (out / RESULT_MARKER).write_text(json.dumps({"key": KEY}))
        assert journal.reusable(KEY).job_id == row.job_id  # the stored result
        other = "ef" * 32
        bad = journal.insert(key=other, video="/c.mp4", out="/x", settings=settings)
        journal.next_seq(bad.job_id, state="failed", code="unreadable", error="corrupt")
        assert journal.reusable(other).job_id == bad.job_id  # the video is what it is
        journal.next_seq(bad.job_id, code="worker")
        assert journal.reusable(other) is None  # workers died: try again


def test_content_key(tmp_path):
    video = tmp_path / "v.mp4"
    video.write_bytes(b"x" * 3000)
    s = schemas.CaptureSettings()
    key = content_key(video, s, chunk=1000)
    assert len(key) == 64 and key == content_key(video, s)
    assert content_key(video, schemas.CaptureSettings(model="cgm23")) != key
    copy = tmp_path / "copy.mp4"
    shutil.copy(video, copy)
    assert content_key(copy, s) == key  # the content counts, not the name
    copy.write_bytes(b"x" * 2999 + b"y")
    assert content_key(copy, s) != key
    with pytest.raises(OSError):
        content_key(tmp_path / "missing.mp4", s)


def test_result_is_complete(tmp_path):
    out = tmp_path / "r"
    assert not result_is_complete(out, KEY)
    out.mkdir()
    (out / RESULT_MARKER).write_text(json.dumps({"key": KEY}))
    assert not result_is_complete(out, KEY)  # no meta.json
    (out / "meta.json").write_text('{"frames": ')
    assert not result_is_complete(out, KEY)  # truncated
    (out / "meta.json").write_text('{"frames": 3}')
    assert result_is_complete(out, KEY)
    assert not result_is_complete(out, "cd" * 32)  # another job's


# --------------------------------------------------------------------------- the task


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    from walker.cli import main

    out = tmp_path_factory.mktemp("clip")
    args = ["synth", str(out), "--scene", "static_cam", "--frames", "40", "--size", "160x120"]
    assert main(args) == 0
    return out / "static_cam.mp4"


SETTINGS = {"model": "cgm23", "resynth": False, "overlay": False}


def _proc_state(pid: int) -> str:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return ""
    return stat[stat.rfind(")") + 2 :].split(" ", 1)[0]


def test_run_capture_writes_then_renames_and_reuses(clip, tmp_path):
    from services.walker_task import run_capture

    final = tmp_path / "res" / "walk"
    final.parent.mkdir()
    # a dead attempt's temporary directory (a worker killed mid-job) is cleaned up
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = final.parent / f".walk.part-{socket.gethostname()}-{dead.pid}-0000"
    (stale / "textures").mkdir(parents=True)
    outcome = run_capture(JOB, KEY, str(clip), str(final), SETTINGS)
    assert outcome["status"] == "done" and not outcome["reused"]
    assert outcome["frames"] == 40 and outcome["period_frames"] > 0
    assert sorted(p.name for p in final.parent.iterdir()) == ["walk"]  # nothing else
    meta = json.loads((final / "meta.json").read_text())
    assert meta["frames"] == 40
    marker = json.loads((final / RESULT_MARKER).read_text())
    assert marker["key"] == KEY and marker["job_id"] == JOB and marker["settings"] == SETTINGS
    # a rerun (Dask retried a job whose result was already in place) runs
    # nothing, and still removes what a dead attempt left: here a zombie's
    # (killed, not yet reaped: a killed worker, or one whose parent died too)
    zombie = subprocess.Popen([sys.executable, "-c", "pass"])
    while Path(f"/proc/{zombie.pid}").exists() and "Z" not in _proc_state(zombie.pid):
        time.sleep(0.01)
    stale = final.parent / f".walk.part-{socket.gethostname()}-{zombie.pid}-0001"
    stale.mkdir()
    t = time.perf_counter()
    again = run_capture(JOB, KEY, str(clip), str(final), SETTINGS)
    assert again["reused"] and again["frames"] == 40 and time.perf_counter() - t < 1.0
    assert sorted(p.name for p in final.parent.iterdir()) == ["walk"]
    zombie.wait()
    # a directory in the way that is not this job's result is never overwritten
    other = run_capture("fedcba9876543210", "cd" * 32, str(clip), str(final), SETTINGS)
    assert other["status"] == "failed" and other["code"] == "internal"
    assert json.loads((final / RESULT_MARKER).read_text())["key"] == KEY


def test_run_capture_corrupt_video_is_a_failed_result(tmp_path):
    from services.walker_task import run_capture

    bad = tmp_path / "bad.mp4"
    bad.write_bytes(os.urandom(5000))
    outcome = run_capture(JOB, KEY, str(bad), str(tmp_path / "res" / "bad"), SETTINGS)
    assert outcome["status"] == "failed" and outcome["code"] == "unreadable"
    assert "bad.mp4" in outcome["error"]
    assert list((tmp_path / "res").iterdir()) == []  # no output at all


# ------------------------------------------------------------------ request handling


@pytest.fixture
def service(tmp_path):
    """A WalkerService with its journal and events socket, without Dask
    (jobs are accepted and answered; nothing runs)."""
    from services.walker_jobs import JOURNAL_NAME
    from services.walker_service import ServiceConfig, WalkerService

    cfg = ServiceConfig(
        state_dir=tmp_path,
        results_dir=tmp_path / "results",
        jobs_endpoint="inproc://jobs",
        events_endpoint="inproc://events",
    )
    svc = WalkerService(cfg)
    ctx = zmq.Context()
    svc.journal = Journal(tmp_path / JOURNAL_NAME)
    svc.pub = ctx.socket(zmq.XPUB)
    svc.pub.bind("inproc://events")
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.SUBSCRIBE, b"walker.")
    sub.connect("inproc://events")
    assert svc.pub.poll(2000)
    svc.pub.recv()  # the subscription
    yield svc, sub
    sub.close()
    svc.pub.close()
    svc.journal.close()
    ctx.term()


def _received(sub) -> list[Any]:
    out = []
    while sub.poll(100):
        topic, data = sub.recv_multipart()
        out.append(schemas.decode_walker_event(topic, data))
    return out


def test_submit_journals_dedupes_and_fails_unreadable_at_once(service, tmp_path):
    svc, sub = service
    video = tmp_path / "walk.mp4"
    video.write_bytes(b"not really a video")
    other = tmp_path / "sub" / "walk.mp4"
    other.parent.mkdir()
    other.write_bytes(b"another video, the same name")
    spec = schemas.WalkerJobSpec(video=str(video))
    reply = svc._handle(schemas.WalkerSubmit(jobs=[spec, spec]))
    first, second = reply.jobs
    assert first.state == "accepted" and not first.existing
    assert second.job_id == first.job_id and second.existing  # same video, same settings
    assert first.out == str(tmp_path / "results" / "walk")
    # the same name, another content: another directory
    third = svc._handle(schemas.WalkerSubmit(jobs=[schemas.WalkerJobSpec(video=str(other))]))
    assert third.jobs[0].out == str(tmp_path / "results" / f"walk-{third.jobs[0].key[:10]}")
    # other settings: another job
    s2 = schemas.WalkerJobSpec(video=str(video), settings=schemas.CaptureSettings(fps=25.0))
    assert svc._handle(schemas.WalkerSubmit(jobs=[s2])).jobs[0].job_id != first.job_id
    missing = schemas.WalkerJobSpec(video=str(tmp_path / "nope.mp4"))
    gone = svc._handle(schemas.WalkerSubmit(jobs=[missing])).jobs[0]
    assert gone.state == "failed" and gone.code == "unreadable" and "nope.mp4" in gone.error
    events = _received(sub)
    assert [e.type for e in events] == ["walker.accepted"] * 4 + ["walker.failed"]
    assert events[-1].job_id == gone.job_id and events[-1].seq == 2
    reply = svc._handle(schemas.WalkerJobsQuery(ids=[first.job_id, gone.job_id]))
    assert [j.state for j in reply.jobs] == ["accepted", "failed"]
    assert reply.counts == {"accepted": 3, "running": 0, "done": 0, "failed": 1}


def test_worker_messages_become_ordered_events(service, tmp_path):
    """Progress of an old attempt, or going backwards, is never published."""
    from services.walker_service import _Active

    svc, sub = service
    video = tmp_path / "walk.mp4"
    video.write_bytes(b"frames")
    info = svc._handle(schemas.WalkerSubmit(jobs=[schemas.WalkerJobSpec(video=str(video))])).jobs[0]
    svc._active[info.job_id] = _Active(row=svc.journal.get(info.job_id), future=None)
    base = {"job_id": info.job_id, "stages": 11, "frames_total": 40, "elapsed_s": 1.0}

    def progress(run, stage, done):
        return {**base, "kind": "progress", "run_id": run, "stage": "s", "stage_index": stage,
                "frames_done": done, "fraction": (stage + done / 40) / 11}  # fmt: skip

    def started(run):
        return {"kind": "started", "job_id": info.job_id, "run_id": run, "worker": "w",
                "host": "h", "pid": 1}  # fmt: skip

    for msg in [
        started("r1"),
        progress("r1", 1, 10),
        progress("r1", 1, 5),  # backwards: dropped
        started("r2"),  # Dask reran it
        progress("r1", 2, 0),  # the old attempt: dropped
        progress("r2", 0, 0),
        {"job_id": "ffffffffffffffff", "run_id": "x", "kind": "started"},  # not ours
    ]:
        svc._worker_event(msg)
    events = _received(sub)
    assert [(e.type, e.seq) for e in events] == [
        ("walker.accepted", 1),
        ("walker.started", 2),
        ("walker.progress", 3),
        ("walker.started", 4),
        ("walker.progress", 5),
    ]
    assert events[3].attempt == 2 and events[4].attempt == 2
    assert events[2].eta_s == pytest.approx(1.0 * (1 - events[2].fraction) / events[2].fraction)
    row = svc.journal.get(info.job_id)
    assert row.state == "running" and row.attempts == 2 and row.event_seq == 5


# ------------------------------------------------------------------------ commands


def test_walker_help_imports_no_subcommand_module():
    code = (
        "import sys, contextlib, io\n"
        "import walker.cli as c\n"
        "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
        "    try:\n"
        "        c.main(['--help'])\n"
        "    except SystemExit:\n"
        "        pass\n"
        "heavy = [m for m in ('walker.capture', 'walker.synth', 'services.walker_service',\n"
        "         'distributed', 'cv2', 'numba', 'zmq') if m in sys.modules]\n"
        "print(heavy, 'submit' in out.getvalue() and 'service' in out.getvalue())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "[] True", out.stdout + out.stderr


def test_submit_without_a_service_says_so(tmp_path):
    video = tmp_path / "v.mp4"
    video.write_bytes(b"x")
    env = {**os.environ, "FINGERMOUSE_RUNTIME_DIR": str(tmp_path)}
    out = subprocess.run(
        [sys.executable, "-m", "walker.cli", "submit", str(video), "--timeout", "0.5"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert out.returncode == 2
    assert "no walker service answered" in out.stderr


def test_jobs_reads_the_journal_when_the_service_is_down(tmp_path):
    with Journal(tmp_path / "jobs.sqlite3") as journal:
        row = journal.insert(
            key=KEY, video="/a/walk.mp4", out="/res/walk", settings=schemas.CaptureSettings()
        )
    env = {**os.environ, "FINGERMOUSE_RUNTIME_DIR": str(tmp_path)}
    out = subprocess.run(
        [sys.executable, "-m", "walker.cli", "jobs", "--state-dir", str(tmp_path), "--timeout"]
        + ["0.3", "--json"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert "read from its journal" in out.stderr
    (info,) = [schemas.WalkerJobInfo.model_validate_json(x) for x in out.stdout.splitlines()]
    assert info.job_id == row.job_id and info.state == "accepted"


def test_summary_table_and_progress_lines():
    from services.walker_client import _JobView, _line, summary_table

    now = time.time()
    info = schemas.WalkerJobInfo(
        job_id=JOB, state="running", video="/a/walk.mp4", out="/r/walk", key=KEY,
        created=now, updated=now,
    )  # fmt: skip
    view = _JobView(info=info, state="running", stage="tracking", frames_done=20,
                    frames_total=40, fraction=0.5, eta_s=65.0, attempt=2)  # fmt: skip
    line = _line(view)
    assert "50%" in line and "tracking try 2 20/40" in line and "ETA 1:05" in line
    failed = _JobView(info=info, state="failed", error="no walker detected", attempt=1)
    table = summary_table([view, failed])
    assert "no walker detected" in table and table.endswith("2 jobs: 0 done, 1 failed")


# ---------------------------------------------------------------------- C client


def _compile_c(tmp_path: Path) -> Path:
    if shutil.which("cc") is None:
        pytest.skip("no C compiler (cc) on this machine")
    if not Path("/usr/include/zmq.h").exists():
        pytest.skip("libzmq's C headers are not installed (apt-get install libzmq3-dev)")
    exe = tmp_path / "walker_follow"
    src = ROOT / "docs" / "examples" / "walker_follow.c"
    subprocess.run(
        ["cc", "-O2", "-Wall", "-Wextra", "-Werror", "-o", str(exe), str(src), "-lzmq"],
        check=True,
        timeout=60,
    )
    return exe


def test_c_subscriber_follows_a_job(tmp_path):
    """docs/examples/walker_follow.c, written from docs/protocol.md alone,
    follows one job's events to its result and ignores the rest."""
    exe = _compile_c(tmp_path)
    endpoint = f"ipc://{tmp_path}/ev"
    ctx = zmq.Context()
    pub = ctx.socket(zmq.XPUB)
    pub.bind(endpoint)
    proc = subprocess.Popen([str(exe), endpoint, JOB, "10"], stdout=subprocess.PIPE, text=True)
    try:
        assert pub.poll(10_000), "the C client did not subscribe"
        assert pub.recv() == b"\x01walker."
        other = _events()[0].model_copy(update={"job_id": "ffffffffffffffff"})
        for event in [_events()[5], other, *_events()[:4]]:
            pub.send_multipart([event.type.encode(), event.to_bytes()])
        stdout, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
        pub.close()
        ctx.term()
    assert proc.returncode == 0, stdout
    lines = [ln.split() for ln in stdout.splitlines()]
    assert [ln[:3] for ln in lines] == [
        ["walker.accepted", JOB, "1"],
        ["walker.started", JOB, "2"],
        ["walker.progress", JOB, "3"],
        ["walker.result", JOB, "4"],
    ]
    assert lines[2][3:] == ["read", "4/40", "0.01"] and lines[3][3] == "/o"


def test_c_follower_reads_an_end_it_missed_from_the_journal(tmp_path):
    """A follower started after its job ended (or whose walker.result a killed
    service never sent) gets no event of the job: with the jobs endpoint it
    asks the journal, and ends as the event would have ended it."""
    from services.walker_service import ServiceConfig, WalkerService

    exe = _compile_c(tmp_path)
    jobs_ep, events_ep = f"ipc://{tmp_path}/jobs", f"ipc://{tmp_path}/ev"
    cfg = ServiceConfig(
        state_dir=tmp_path,
        results_dir=tmp_path / "results",
        jobs_endpoint=jobs_ep,
        events_endpoint=events_ep,
    )
    svc = WalkerService(cfg)
    ctx = zmq.Context()
    svc.journal = Journal(tmp_path / "jobs.sqlite3")
    svc._open_sockets(ctx)
    settings = schemas.CaptureSettings()
    done = svc.journal.insert(key=KEY, video="/v.mp4", out="/res/v", settings=settings)
    summary = {"frames": 40, "fps": 30.0, "period_frames": 37.0, "phase": 0.25}
    svc._mark_done(done, {"status": "done", **summary}, 1)  # published to nobody
    failed = svc.journal.insert(
        key="cd" * 32, video="/w.mp4", out="/res/w", settings=settings, state="failed",
        code="capture", error="no walker detected in the video", events=2,
    )  # fmt: skip

    def follow(job: str) -> tuple[int, str, str]:
        proc = subprocess.Popen(
            [str(exe), events_ep, job, "10", jobs_ep],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline, beat = time.monotonic() + 20, 0.0
        try:
            while proc.poll() is None and time.monotonic() < deadline:
                if svc.router.poll(20):
                    svc._requests()
                if time.monotonic() > beat:  # the heartbeat: the follower's sign it is subscribed
                    svc._publish(svc._status("running"))
                    beat = time.monotonic() + 0.2
            out, err = proc.communicate(timeout=5)
        finally:
            if proc.poll() is None:
                proc.kill()
        return proc.returncode, out, err

    try:
        rc, out, err = follow(done.job_id)
        assert rc == 0, (out, err)
        assert out.split() == ["walker.result", done.job_id, "-", "/res/v", "(journal)"]
        rc, out, err = follow(failed.job_id)
        assert rc == 1, (out, err)
        assert out.startswith(f"walker.failed {failed.job_id} - no walker detected")
        rc, out, err = follow("fedcba9876543210")
        assert rc == 2 and out == "" and "does not know" in err, (out, err)
    finally:
        svc.router.close()
        svc.pub.close()
        svc.journal.close()
        ctx.term()


class _FinishedFuture:
    """What the service reads of a finished Dask future."""

    status = "finished"

    def __init__(self, outcome: dict[str, Any]) -> None:
        self._outcome = outcome

    def result(self) -> dict[str, Any]:
        return self._outcome

    def release(self) -> None:
        pass


def test_a_start_only_the_result_told_of_comes_before_the_result(service, tmp_path):
    """Dask's events and a task's result travel separately: when the result
    arrives first, its copy of the start message is published before it."""
    from services.walker_service import _Active

    svc, sub = service
    video = tmp_path / "walk.mp4"
    video.write_bytes(b"frames")
    info = svc._handle(schemas.WalkerSubmit(jobs=[schemas.WalkerJobSpec(video=str(video))])).jobs[0]
    started = {"kind": "started", "job_id": info.job_id, "run_id": "r9", "worker": "w",
               "host": "h", "pid": 3}  # fmt: skip
    outcome = {"status": "done", "out": info.out, "reused": False, "seconds": 1.5, "frames": 40,
               "fps": 30.0, "period_frames": 36.0, "phase": 0.5, "started": started}  # fmt: skip
    svc._active[info.job_id] = _Active(
        row=svc.journal.get(info.job_id), future=_FinishedFuture(outcome)
    )
    svc._done.put(info.job_id)
    svc._finished()
    svc._worker_event(started)  # Dask's copy, late: the job is no longer running
    events = _received(sub)
    assert [(e.type, e.seq) for e in events] == [
        ("walker.accepted", 1),
        ("walker.started", 2),
        ("walker.result", 3),
    ]
    assert events[2].attempts == 1 and events[2].frames == 40
    row = svc.journal.get(info.job_id)
    assert row.state == "done" and row.attempts == 1 and row.result["seconds"] == 1.5
    assert info.job_id not in svc._active


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_bench_runs():
    out = subprocess.run(
        [sys.executable, "-m", "services.walker_bench", "--jobs", "2", "--workers", "1", "2"],
        capture_output=True,
        text=True,
        timeout=580,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert "1 worker : 2 jobs in" in out.stdout and "speed-up 2 vs 1 workers" in out.stdout


def test_the_service_keeps_nothing_per_finished_job(service, tmp_path):
    """Bounded memory: jobs accepted, run and done leave nothing in the
    service's memory (the journal on disk holds them).

    Measured in a pytest process of its own, as a long-running service would
    be: inside the whole suite some earlier test leaves state behind that
    allocates 3.9 MB over these 400 jobs (seen twice; never with this file
    alone or beside the reliability tests; not yet traced)."""
    import gc
    import os
    import tracemalloc

    if os.environ.get("FM_MEMORY_TEST_ISOLATED") != "1":
        test_id = f"{__file__}::test_the_service_keeps_nothing_per_finished_job"
        run = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", test_id],
            env={**os.environ, "FM_MEMORY_TEST_ISOLATED": "1"},
            capture_output=True,
            text=True,
            timeout=240,
        )
        assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
        assert "1 passed" in run.stdout
        return

    from services.walker_service import _Active

    svc, sub = service
    video = tmp_path / "walk.mp4"

    def one_job(i: int) -> None:
        video.write_bytes(b"frames %d" % i)  # a new content key each time
        info = svc._handle(schemas.WalkerSubmit(jobs=[schemas.WalkerJobSpec(video=str(video))]))
        job = info.jobs[0]
        outcome = {"status": "done", "out": job.out, "reused": False, "seconds": 1.0,
                   "frames": 40, "fps": 30.0, "period_frames": 36.0, "phase": 0.5}  # fmt: skip
        svc._active[job.job_id] = _Active(row=svc.journal.get(job.job_id), future=None)
        svc._worker_event({"kind": "started", "job_id": job.job_id, "run_id": f"r{i}",
                           "worker": "w", "host": "h", "pid": 1})  # fmt: skip
        svc._active[job.job_id].future = _FinishedFuture(outcome)
        svc._done.put(job.job_id)
        svc._finished()
        while sub.poll(0):  # the subscriber's side is not measured: no decoding
            sub.recv_multipart()

    for i in range(100):  # warm up (caches of pydantic, sqlite statements)
        one_job(i)
    gc.collect()
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for i in range(100, 500):
        one_job(i)
    gc.collect()
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    assert svc._active == {} and svc.journal.counts()["done"] == 500
    assert grown < 400 * 50, f"{grown} bytes for 400 jobs"  # < 50 B a job


def test_curve_service_answers_and_publishes_to_admitted_clients_only(tmp_path):
    """``walker service --curve-secret S --curve-clients DIR``: a listed client
    gets replies and events; a client that knows the service's key but is not
    listed, and a plain client, get nothing. Without keys a non-local endpoint
    is refused."""
    import threading

    import zmq.auth

    from services.walker_client import ClientCurve, NoService, request
    from services.walker_jobs import JOURNAL_NAME
    from services.walker_service import ServiceConfig, WalkerService

    keys, clients = tmp_path / "keys", tmp_path / "clients"
    keys.mkdir()
    clients.mkdir()
    server_public, server_secret = zmq.auth.create_certificates(keys, "server")
    known_public, known_secret = zmq.auth.create_certificates(keys, "known")
    _, stranger_secret = zmq.auth.create_certificates(keys, "stranger")
    (clients / "known.key").write_bytes(Path(known_public).read_bytes())

    def config(**kw: Any) -> ServiceConfig:
        return ServiceConfig(state_dir=tmp_path, results_dir=tmp_path / "results", **kw)

    ctx = zmq.Context()
    plain = WalkerService(config(jobs_endpoint="tcp://0.0.0.0:*", events_endpoint="inproc://e"))
    with pytest.raises(bus.BusError, match="non-local"):
        plain._open_sockets(ctx)
    svc = WalkerService(
        config(
            jobs_endpoint="tcp://127.0.0.1:*",
            events_endpoint="tcp://127.0.0.1:*",
            curve_secret=str(server_secret),
            curve_clients=str(clients),
        )
    )
    jobs, events = svc._open_sockets(ctx)
    stop = threading.Event()

    def serve() -> None:  # the service's loop: its sockets and journal in one thread
        svc.journal = Journal(tmp_path / JOURNAL_NAME)
        while not stop.is_set():
            if svc.router.poll(20):
                svc._requests()
            svc._publish(svc._status("running"))
        svc.journal.close()

    thread = threading.Thread(target=serve)
    thread.start()
    known = ClientCurve.from_files(server_public, known_secret)
    stranger = ClientCurve.from_files(server_public, stranger_secret)
    query = schemas.WalkerJobsQuery(limit=5)
    subs = []
    try:
        assert request(ctx, jobs, query, 10.0, 2.0, curve=known).ok
        for curve in (stranger, None):
            with pytest.raises(NoService):
                request(ctx, jobs, query, 1.0, 1.0, curve=curve)
        for curve in (known, stranger):
            subs.append(
                bus.make_event_subscriber(
                    ctx, events, ["walker."], curve.server_key, client_keys=curve.client_keys
                )
            )
        heard = [False, False]
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not heard[0]:
            for i, sub in enumerate(subs):
                if sub.poll(100):
                    topic, data = sub.recv_multipart()
                    heard[i] = schemas.decode_walker_event(topic, data).type == "walker.status"
        assert heard[0] and not heard[1] and not subs[1].poll(500)
    finally:
        stop.set()
        thread.join()
        for sub in subs:
            sub.close()
        svc._auth.stop()
        svc.router.close()
        svc.pub.close()
        ctx.destroy(linger=0)

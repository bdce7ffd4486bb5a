"""Issue 15, ``fingermouse serve`` under faults: kill -9 of the worker (one
clear line, a restart, events again), a second serve on the same endpoint
(refused), user files under ipc paths (never replaced or deleted), unusable
INIT files (one line, no traceback; never exit 0).

Each test failed on the code before the fix (b42809b): serve exited 137
without a word when its worker was killed, the second serve silently took
over, ``--events ipc://FILE`` replaced the file, INIT files gave tracebacks
or exit 0."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from test_services_pointer import FakeBackend

from services.client import Subscriber
from services.pointer import PointerDriver

FM = [os.path.join(os.path.dirname(sys.executable), "fingermouse")]


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    from fingermouse import synth

    out = tmp_path_factory.mktemp("serveclip")
    spec = synth.quick_scene("plain", n_frames=90)
    mp4 = synth.write_scene(spec, out)
    row = synth.generate_truth(spec)[0]
    init = {k: row[k] for k in ("mcp", "pip", "dip", "tip")}
    init["flex_sign"] = row["flex_sign"]
    path = out / "init.json"
    path.write_text(json.dumps(init))
    return str(mp4), str(path)


@pytest.fixture
def short_dir():
    d = Path(tempfile.mkdtemp(prefix="fms-"))
    yield d
    for p in d.iterdir():
        p.unlink()
    d.rmdir()


def _children(pid: int) -> list[int]:
    out = []
    for task in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{task}/children") as f:
            out += [int(x) for x in f.read().split()]
    return out


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _worker_pid(serve_pid: int) -> int | None:
    for pid in _children(serve_pid):
        if "services.tracker_worker" in _cmdline(pid):
            return pid
    return None


def _serve(clip, events: str, *extra: str, log: Path) -> subprocess.Popen[bytes]:
    mp4, init = clip
    with open(log, "wb") as f:
        return subprocess.Popen(
            [*FM, "serve", "--source", mp4, "--init", init, "--events", events, *extra],
            stdout=f, stderr=f,
        )  # fmt: skip


def _stop(p: subprocess.Popen[bytes]) -> None:
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def test_kill_9_of_the_worker_is_reported_restarted_and_events_resume(clip, short_dir):
    events = f"ipc://{short_dir}/events"
    log = short_dir / "serve.log"
    serve = _serve(clip, events, "--loop", log=log)
    driver = PointerDriver(FakeBackend((1920, 1080)))
    try:
        with Subscriber(events, topics=[""], heartbeat_timeout=30) as sub:
            deadline = time.monotonic() + 180
            while time.monotonic() < deadline:
                ev = sub.recv(timeout=1.0)
                if ev is not None:
                    driver.handle(ev)
                    if ev.type == "finger":
                        old_worker = ev.worker
                        break
            else:
                raise AssertionError("no finger event: " + log.read_text(errors="replace"))
            old = _worker_pid(serve.pid)
            assert old is not None
            os.kill(old, signal.SIGKILL)
            killed = time.monotonic()
            first_status = first_finger = None
            while time.monotonic() - killed < 60 and first_finger is None:
                ev = sub.recv(timeout=0.5)
                if ev is None:
                    continue
                driver.handle(ev)
                since = time.monotonic() - killed
                # the new worker's first heartbeat: an uptime shorter than the time since the kill
                if first_status is None and ev.type == "status" and ev.uptime_s < since:
                    first_status = since
                if first_status is not None and ev.type == "finger":
                    first_finger = since
        assert serve.poll() is None, log.read_text(errors="replace")
    finally:
        _stop(serve)
    text = log.read_text(errors="replace")
    assert f"the tracker worker (pid {old}) was killed by SIGKILL; restarting it (1 of 3)" in text
    assert "Traceback" not in text
    assert first_status is not None and first_finger is not None
    print(f"events again {first_status:.2f} s after the kill, finger events {first_finger:.2f} s")
    assert first_status < 10  # ~1 s on an idle machine (docs/reliability.md)
    # nothing the killed worker pressed is still held (the new one may be
    # pressing already: its first status can say "tracking")
    assert old_worker is not None and str(old) in old_worker
    assert not driver.held or driver.press_origin[1] != old_worker


def test_a_second_serve_on_the_same_events_path_refuses(clip, short_dir):
    events = f"ipc://{short_dir}/events"
    first = _serve(clip, events, "--loop", log=short_dir / "a.log")
    try:
        deadline = time.monotonic() + 120
        while not (short_dir / "events").exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(0.5)
        second = subprocess.run(
            [*FM, "serve", "--source", clip[0], "--init", clip[1], "--events", events],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert second.returncode == 2
        assert "another process is already listening" in second.stderr
        assert first.poll() is None
        with Subscriber(events, topics=["status"]) as sub:
            assert sub.recv(timeout=30) is not None  # the first still serves
    finally:
        _stop(first)


@pytest.mark.parametrize("which", ["--events", "--frames"])
def test_an_ipc_path_on_a_user_file_is_refused_and_the_file_kept(clip, short_dir, which):
    victim = short_dir / "notes.txt"
    victim.write_text("keep me")
    args = {"--events": f"ipc://{short_dir}/events", "--frames": f"ipc://{short_dir}/frames"}
    args[which] = f"ipc://{victim}"
    out = subprocess.run(
        [*FM, "serve", "--source", clip[0], "--init", clip[1], *sum(args.items(), ())],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 2 and "is not a socket" in out.stderr
    assert victim.read_text() == "keep me"


@pytest.mark.parametrize(
    "content,why",
    [
        (b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe", "not a readable INIT.json"),
        (b'{"mcp": [NaN, 1], "pip": [1, 1], "dip": [2, 2], "tip": [3, 3]}', "finite"),
        (None, "is a directory"),
    ],
    ids=["binary", "nan", "directory"],
)
def test_unusable_init_files_are_one_line(clip, short_dir, content, why):
    init = short_dir / "init"
    if content is None:
        init.mkdir()
    else:
        init.write_bytes(content)
    try:
        out = subprocess.run(
            [*FM, "serve", "--source", clip[0], "--init", str(init), "--events",
             f"ipc://{short_dir}/events"],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    finally:
        if content is None:
            init.rmdir()
    assert out.returncode == 2 and why in out.stderr
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_an_init_outside_the_image_is_reported(clip, short_dir):
    """Was: exit 0 and nothing said. Now an ``init`` error event, and the finger
    is found by autoinit on a later frame (INIT.json is frame 0's pose only;
    without autoinit the worker ends with exit 3: test_reliability_worker)."""
    init = short_dir / "init.json"
    init.write_text(json.dumps({"mcp": [5000, 5000], "pip": [5040, 5000], "dip": [5070, 5000],
                                "tip": [5090, 5000]}))  # fmt: skip
    events = f"ipc://{short_dir}/events"
    p = _serve((clip[0], str(init)), events, "--fast", "--mode", "lossless",
               "--wait-subscriber", "60", log=short_dir / "s.log")  # fmt: skip
    try:
        with Subscriber(events, topics=["error", "finger"], until_end=True,
                        idle_timeout=120) as sub:  # fmt: skip
            seen = list(sub)
        rc = p.wait(120)
    finally:
        _stop(p)
    errors = [e for e in seen if e.type == "error"]
    assert errors and errors[0].code == "init" and "initial pose" in errors[0].message
    tracked = [e for e in seen if e.type == "finger"]
    assert (rc == 0 and tracked and tracked[0].frame > 0) or rc == 3


def _source_pid(serve_pid: int) -> int | None:
    for pid in _children(serve_pid):
        if "services.source" in _cmdline(pid):
            return pid
    return None


def test_kill_9_of_the_source_is_reported_restarted_and_frames_flow_again(clip, short_dir):
    """The source's restart (serve.py) had no test: a killed source is named in
    one line, started again, and the same worker tracks its frames (the clip
    from its first frame again) with no key left down."""
    events = f"ipc://{short_dir}/events"
    log = short_dir / "serve.log"
    serve = _serve(clip, events, "--loop", log=log)
    driver = PointerDriver(FakeBackend((1920, 1080)))
    try:
        with Subscriber(events, topics=[""], heartbeat_timeout=30) as sub:
            deadline = time.monotonic() + 180
            last_frame = -1
            while time.monotonic() < deadline and last_frame < 20:
                ev = sub.recv(timeout=1.0)
                if ev is not None:
                    driver.handle(ev)
                    if ev.type == "finger":
                        last_frame = ev.frame
            assert last_frame >= 20, "no finger events: " + log.read_text(errors="replace")
            worker, old = _worker_pid(serve.pid), _source_pid(serve.pid)
            assert worker is not None and old is not None
            os.kill(old, signal.SIGKILL)
            killed = time.monotonic()
            restarted_frames = []
            while time.monotonic() - killed < 60 and len(restarted_frames) < 10:
                ev = sub.recv(timeout=0.5)
                if ev is None:
                    continue
                driver.handle(ev)
                # the new source replays the clip from its start: frame numbers fall back
                if ev.type == "finger" and (restarted_frames or ev.frame < last_frame - 5):
                    restarted_frames.append(ev.frame)
                elif ev.type == "finger":
                    last_frame = ev.frame
            new = _source_pid(serve.pid)
            same_worker = _worker_pid(serve.pid) == worker
        assert serve.poll() is None, log.read_text(errors="replace")
    finally:
        _stop(serve)
    text = log.read_text(errors="replace")
    assert f"the frame source (pid {old}) was killed by SIGKILL; restarting it (1 of 3)" in text
    assert "Traceback" not in text
    assert new is not None and new != old and same_worker
    assert len(restarted_frames) == 10 and restarted_frames == sorted(restarted_frames)
    assert not driver.held

"""The service end to end: source and tracker worker as real processes, the
client library, and ``fingermouse serve`` / ``subscribe`` (docs/protocol.md)."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zmq
from helpers import gone

from fingermouse import synth
from fingermouse.gestures import make_finger_mouse
from fingermouse.tracker import FingerTracker, TrackerParams
from fingermouse.video import read_frames
from services import bus, schemas
from services.client import Subscriber
from services.serve import ConfigError, load_config
from services.source import FrameSource, SourceConfig, SourceError, open_device
from services.tracker_worker import TrackerWorker, WorkerConfig, WorkerError, load_auto_detector

N_FRAMES = 45


# -- fixtures --------------------------------------------------------------------


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """A 45-frame generated clip, its INIT.json (truth row 0) and decoded frames."""
    out = tmp_path_factory.mktemp("clip")
    spec = synth.quick_scene("plain", n_frames=N_FRAMES)
    mp4 = synth.write_scene(spec, out)
    row = synth.generate_truth(spec)[0]
    init = {k: row[k] for k in ("mcp", "pip", "dip", "tip")}
    init["flex_sign"] = row["flex_sign"]
    init_path = out / "init.json"
    init_path.write_text(json.dumps(init))
    frames = [(t, f) for _, t, f in read_frames(mp4)]
    assert len(frames) == N_FRAMES
    return {"mp4": str(mp4), "init": init, "init_path": str(init_path), "frames": frames}


@pytest.fixture(scope="module")
def offline(clip):
    """FingerTracker + FingerMouse run offline on the same decoded frames
    (what ``fingermouse track --events`` computes)."""
    tracker = FingerTracker(TrackerParams())
    mouse = make_finger_mouse()
    states, events = [], []
    for i, (t, frame) in enumerate(clip["frames"]):
        s = (
            tracker.initialize(frame, clip["init"], clip["init"]["flex_sign"])
            if i == 0
            else (tracker.update(frame, t))
        )
        states.append(s.to_json())
        events.extend(e.to_json() for e in mouse.update(s))
    return states, events


@pytest.fixture
def sockdir(tmp_path):
    """A directory for ipc sockets whose paths fit the OS limit."""
    if len(str(tmp_path)) < 70:
        yield tmp_path
        return
    short = tempfile.mkdtemp(prefix="fm-")
    try:
        yield Path(short)
    finally:
        for p in Path(short).iterdir():
            p.unlink()
        os.rmdir(short)


@pytest.fixture
def procs(tmp_path):
    """Start child processes; every one is killed and reaped at the end."""
    started: list[subprocess.Popen[bytes]] = []

    def spawn(*args: str) -> subprocess.Popen[bytes]:
        log = open(tmp_path / f"proc{len(started)}.log", "wb")  # noqa: SIM115
        try:
            p = subprocess.Popen([sys.executable, "-m", *args], stdout=log, stderr=log)
        finally:
            log.close()
        started.append(p)
        return p

    spawn.logs = lambda: "\n".join(  # type: ignore[attr-defined]
        (tmp_path / f"proc{i}.log").read_text(errors="replace") for i in range(len(started))
    )
    yield spawn
    for p in started:
        if p.poll() is None:
            p.kill()
        p.wait(10)


def _worker_args(frames, events, *extra):
    return ("services.tracker_worker", "--frames", frames, "--events", events, *extra)


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(x) for x in path.read_text().split()] if path.exists() else []


def _wait_for(sub: Subscriber, kind: str, timeout: float) -> schemas.BusEvent:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ev = sub.recv(timeout=max(0.05, deadline - time.monotonic()))
        if ev is not None and ev.type == kind:
            return ev
    raise AssertionError(f"no {kind} event within {timeout} s")


def _assert_same_as_offline(fingers, offline_states):
    assert [f.frame for f in fingers] == list(range(N_FRAMES))
    for f, o in zip(fingers, offline_states, strict=True):
        row = f.track_row()
        assert row["key"] == o["key"], f"frame {o['frame']}"
        for name in ("mcp", "pip", "dip", "tip"):
            np.testing.assert_allclose(row[name], o[name], atol=1e-3, err_msg=f"frame {f.frame}")
        for name in ("t", "theta1_deg", "theta2_deg", "confidence"):
            assert row[name] == pytest.approx(o[name], abs=1e-3), (name, f.frame)


# -- lossless: the bus gives exactly the offline result ---------------------------


def test_lossless_processes_match_offline_tracking(clip, offline, sockdir, procs):
    frames_ep, events_ep = f"ipc://{sockdir}/frames", f"ipc://{sockdir}/events"
    worker = procs(
        *_worker_args(frames_ep, events_ep, "--mode", "lossless", "--init", clip["init_path"]),
        "--heartbeat", "0.2",
    )  # fmt: skip
    with Subscriber(events_ep, topics=[""], until_end=True, idle_timeout=30) as sub:
        first = _wait_for(sub, "status", 30)  # our subscription is live
        source = procs(
            "services.source", clip["mp4"], "--frames", frames_ep, "--mode", "lossless", "--fast"
        )
        events = [first, *sub]
    assert source.wait(20) == 0, procs.logs()
    assert worker.wait(20) == 0, procs.logs()
    states, mouse_events = offline
    fingers = [e for e in events if e.type == "finger"]
    _assert_same_as_offline(fingers, states)
    assert all(f.skipped == 0 and f.stream == "plain" for f in fingers)
    assert [f.seq for f in fingers] == list(range(N_FRAMES))
    # the same clicks, drags, lost/found and cursor moves as offline
    bus_mouse = [e for e in events if e.type in ("cursor", "gesture", "tracking")]
    assert [(e.kind, e.frame) for e in bus_mouse] == [(e["kind"], e["frame"]) for e in mouse_events]
    for b, o in zip(bus_mouse, mouse_events, strict=True):
        assert (b.x, b.y) == pytest.approx((o["x"], o["y"]), abs=1e-3)
    assert any(e["kind"] == "click" for e in mouse_events)  # the clip has a press
    final = events[-1]
    assert final.type == "status" and final.state == "ended"
    assert (final.frames_received, final.frames_processed, final.frames_skipped) == (45, 45, 0)
    assert not [e for e in events if e.type == "error"]


# -- malformed messages: error events, the worker goes on --------------------------


def test_malformed_frames_become_error_events_and_the_worker_goes_on(clip, offline):
    """In-process worker over inproc, bounded by max_messages."""
    frames = clip["frames"]

    def frame_msg(seq, t, px, **kw):
        h = schemas.FrameHeader(
            stream="plain", seq=seq, frame=seq, t=t, capture_time=time.time(),
            width=px.shape[1], height=px.shape[0], channels=px.shape[2], **kw,
        )  # fmt: skip
        return [bus.TOPIC_FRAME, h.to_bytes(), px.tobytes()]

    good = [frame_msg(i, t, px) for i, (t, px) in enumerate(frames[:3])]
    wrong_size = list(good[1])
    wrong_size[2] = wrong_size[2][:-7]
    smaller = frame_msg(1, frames[1][0], np.ascontiguousarray(frames[1][1][:240, :320]))
    v2 = json.loads(good[1][1])
    v2["schema_version"] = 2
    messages = [
        [b"garbage"],
        [b"frame", b"{not json", b"xx"],
        good[0],
        wrong_size,
        smaller,
        [b"frame", json.dumps(v2).encode(), good[1][2]],
        good[1],
        good[2],
    ]
    ctx = zmq.Context()
    push = ctx.socket(zmq.PUSH)
    push.linger = 0
    sub = None
    stop = threading.Event()
    result: list[int] = []
    thread = None
    try:
        push.bind("inproc://frames")
        cfg = WorkerConfig(
            frames="inproc://frames",
            events="inproc://events",
            mode="lossless",
            init=clip["init"],
            heartbeat=0.1,
            max_messages=len(messages),
        )
        worker = TrackerWorker(cfg, context=ctx, stop=stop)
        thread = threading.Thread(target=lambda: result.append(worker.run()))
        thread.start()
        sub = bus.make_event_subscriber(ctx, "inproc://events", [""])
        assert sub.poll(20_000), "no heartbeat from the worker"
        events = [bus.decode_event_message(sub.recv_multipart())]
        for m in messages:
            push.send_multipart(m)
        while sub.poll(20_000):
            events.append(bus.decode_event_message(sub.recv_multipart()))
            if events[-1].type == "status" and events[-1].state == "ended":
                break
        thread.join(30)
        assert result == [0]
    finally:
        stop.set()
        if thread is not None:
            thread.join(30)
        push.close()
        if sub is not None:
            sub.close()
        ctx.term()
    errors = [e for e in events if e.type == "error"]
    assert [e.code for e in errors] == [
        "bad_message",
        "bad_message",
        "bad_frame",
        "bad_frame",
        "bad_message",
    ]
    assert "unknown frame-socket topic" in errors[0].message
    assert "pixel buffer has" in errors[2].message
    assert "320x240 differs" in errors[3].message and errors[3].seq == 1
    assert "schema_version 2" in errors[4].message
    assert not any(e.fatal for e in errors)
    fingers = [e for e in events if e.type == "finger"]
    assert [f.frame for f in fingers] == [0, 1, 2]
    for f, o in zip(fingers, offline[0][:3], strict=True):
        assert f.key == o["key"]
        np.testing.assert_allclose(f.pip, o["pip"], atol=1e-3)
    final = events[-1]
    assert final.state == "ended" and final.messages_invalid == 5


# -- a stalled subscriber neither blocks the worker nor makes it queue -------------


RUN_S = 5.0


def test_slow_subscriber_does_not_block_or_grow_the_worker(clip, sockdir, procs):
    frames_ep, events_ep = f"ipc://{sockdir}/frames", f"ipc://{sockdir}/events"
    hwm = 50
    # heartbeats every 2 ms while idle: a flood of small events
    worker = procs(
        *_worker_args(frames_ep, events_ep, "--mode", "lossless", "--init", clip["init_path"]),
        "--heartbeat", "0.002", "--events-hwm", str(hwm),
    )  # fmt: skip
    ctx = zmq.Context()
    slow = ctx.socket(zmq.SUB)
    slow.linger = 0
    slow.rcvhwm = 20
    slow.rcvbuf = 4096
    slow.setsockopt(zmq.SUBSCRIBE, b"")
    slow.connect(events_ep)
    got: list[schemas.BusEvent] = []
    done = threading.Event()
    try:
        with Subscriber(events_ep, topics=[""], heartbeat_timeout=30) as fast:
            _wait_for(fast, "status", 30)

            def read() -> None:
                while not done.is_set():
                    ev = fast.recv(timeout=0.2)
                    if ev is not None:
                        got.append(ev)

            reader = threading.Thread(target=read)
            reader.start()
            try:
                source = procs(
                    "services.source", clip["mp4"], "--frames", frames_ep, "--mode", "lossless",
                    "--loop",
                )  # fmt: skip
                time.sleep(RUN_S)  # replay at 30 fps while `slow` reads nothing
                t_stop = time.monotonic()
                for p in (source, worker):
                    p.send_signal(signal.SIGTERM)
                assert source.wait(10) == 0, procs.logs()
                assert worker.wait(10) == 0, procs.logs()
                assert time.monotonic() - t_stop < 5
                time.sleep(0.3)
            finally:
                done.set()
                reader.join(10)
        n_slow = 0
        while slow.poll(200):
            slow.recv_multipart()
            n_slow += 1
    finally:
        slow.close()
        ctx.term()
    fingers = [e for e in got if e.type == "finger"]
    statuses = [e for e in got if e.type == "status"]
    # the worker kept up with the replay (30 fps) although `slow` never read
    assert len(fingers) > 0.5 * 30 * RUN_S, len(fingers)
    seqs = [f.seq for f in fingers]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # the reader lost nothing
    assert statuses[-1].frames_skipped == 0
    # ...and did not queue for `slow`: it holds at most the HWMs plus socket
    # buffers (measured: 21 of ~1300 events), the rest was dropped for it
    assert len(got) > 600, len(got)
    assert n_slow < len(got) / 3, (n_slow, len(got))


# -- the source goes away ----------------------------------------------------------


def test_worker_notices_a_dead_source_and_exits(clip, sockdir, procs):
    frames_ep, events_ep = f"ipc://{sockdir}/frames", f"ipc://{sockdir}/events"
    worker = procs(
        *_worker_args(frames_ep, events_ep, "--init", clip["init_path"]),
        "--heartbeat", "0.2", "--idle-timeout", "1.0",
    )  # fmt: skip
    with Subscriber(events_ep, topics=["finger", "error", "status"], idle_timeout=15) as sub:
        _wait_for(sub, "status", 30)
        source = procs("services.source", clip["mp4"], "--frames", frames_ep, "--loop")
        _wait_for(sub, "finger", 30)
        source.kill()  # no end-of-stream marker
        source.wait(10)
        error = _wait_for(sub, "error", 10)
    assert error.code == "source" and error.fatal and "source has gone" in error.message
    assert worker.wait(10) == 1


# -- fingermouse serve ---------------------------------------------------------------


def test_serve_runs_both_processes_to_the_end_of_the_clip(clip, sockdir, procs):
    events_ep = f"ipc://{sockdir}/events"
    serve = procs(
        "fingermouse.cli", "serve", "--source", clip["mp4"], "--events", events_ep,
        "--frames", f"ipc://{sockdir}/frames", "--init", clip["init_path"],
        "--fast", "--mode", "lossless", "--heartbeat", "0.2", "--wait-subscriber", "30",
    )  # fmt: skip
    with Subscriber(events_ep, topics=["finger"], until_end=True, idle_timeout=30) as sub:
        first = _wait_for(sub, "finger", 30)
        children = _children(serve.pid)
        events = [first, *sub]
    assert serve.wait(30) == 0, procs.logs()
    assert len(children) == 3  # worker, source and the worker's hot spare (--spare)
    assert all(gone(pid) for pid in children)
    assert [e.frame for e in events] == list(range(N_FRAMES))


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_serve_stops_both_children_on_a_signal(clip, sockdir, procs, sig):
    events_ep = f"ipc://{sockdir}/events"
    serve = procs(
        "fingermouse.cli", "serve", "--source", clip["mp4"], "--events", events_ep,
        "--frames", f"ipc://{sockdir}/frames", "--init", clip["init_path"], "--loop",
    )  # fmt: skip
    with Subscriber(events_ep, topics=["finger"], idle_timeout=30) as sub:
        _wait_for(sub, "finger", 30)
    children = _children(serve.pid)
    assert len(children) == 3  # worker, source and the worker's hot spare (--spare)
    serve.send_signal(sig)
    assert serve.wait(15) == 0, procs.logs()
    assert all(gone(pid) for pid in children)


def test_subscribe_cli_prints_json_lines(clip, sockdir, procs, tmp_path):
    events_ep = f"ipc://{sockdir}/events"
    out = tmp_path / "sub.jsonl"
    with out.open("wb") as fh:
        sub = subprocess.Popen(
            [sys.executable, "-m", "fingermouse.cli", "subscribe", events_ep,
             "--topic", "finger", "--topic", "status", "--until-end", "--timeout", "30"],
            stdout=fh,
        )  # fmt: skip
    try:
        serve = procs(
            "fingermouse.cli", "serve", "--source", clip["mp4"], "--events", events_ep,
            "--frames", f"ipc://{sockdir}/frames", "--init", clip["init_path"],
            "--fast", "--mode", "lossless", "--heartbeat", "0.2", "--wait-subscriber", "30",
        )  # fmt: skip
        assert serve.wait(30) == 0, procs.logs()
        assert sub.wait(30) == 0
    finally:
        if sub.poll() is None:
            sub.kill()
        sub.wait(10)
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    fingers = [d for d in lines if d["type"] == "finger"]
    assert [d["frame"] for d in fingers] == list(range(N_FRAMES))
    assert lines[-1]["type"] == "status" and lines[-1]["state"] == "ended"
    assert all(schemas.decode_event(d["type"], json.dumps(d)) for d in lines)


def test_serve_refuses_bad_settings(clip, capsys):
    from fingermouse.cli import main

    assert main(["serve", "--source", "/nonexistent/clip.mp4"]) == 2
    assert "no such video file" in capsys.readouterr().err
    assert main(["serve", "--source", "/dev/video97"]) == 2
    assert "/dev/video97" in capsys.readouterr().err
    assert main(["serve", "--source", clip["mp4"], "--events", "tcp://0.0.0.0:5599",
                 "--init", clip["init_path"]]) == 2  # fmt: skip
    assert "CURVE" in capsys.readouterr().err


def test_config_precedence_defaults_toml_env_flags(tmp_path):
    toml = tmp_path / "serve.toml"
    toml.write_text(
        'source = "a.mp4"\nmethod = "mfmc"\nsamples = 10\nfast = true\n[mouse]\nhold_s = 0.6\n'
    )
    env = {"FINGERMOUSE_SAMPLES": "20", "FINGERMOUSE_FAST": "0", "FINGERMOUSE_SEED": "3"}
    cfg = load_config({"samples": 30, "fast": None, "source": None}, env, toml)
    assert (cfg.source, cfg.method, cfg.samples, cfg.fast, cfg.seed) == (
        "a.mp4",
        "mfmc",
        30,
        False,
        3,
    )
    assert cfg.mouse == {"hold_s": 0.6} and cfg.loop is False and cfg.mode == "newest"
    cfg = load_config({}, {"FINGERMOUSE_CONFIG": str(toml), "FINGERMOUSE_MOUSE": '{"gain": 2}'})
    assert cfg.samples == 10 and cfg.mouse == {"gain": 2}
    toml.write_text('source = "a.mp4"\nsampels = 10\n')
    with pytest.raises(ConfigError, match="unknown settings"):
        load_config({}, {}, toml)
    with pytest.raises(ConfigError, match="FINGERMOUSE_SAMPLES"):
        load_config({"source": "a.mp4"}, {"FINGERMOUSE_SAMPLES": "many"})
    with pytest.raises(ConfigError, match="no source"):
        load_config({}, {})


# -- sources and init errors -----------------------------------------------------------


def test_missing_v4l2_device_is_named(sockdir):
    with pytest.raises(SourceError, match="/dev/video98: no such video device"):
        open_device("/dev/video98")
    src = FrameSource(SourceConfig(source="/dev/video98", frames=f"ipc://{sockdir}/f"))
    assert src.run() == 1


def test_init_auto_without_autoinit_is_a_clear_error(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == "fingermouse.autoinit" else real(name, *a),
    )
    with pytest.raises(WorkerError, match="--init INIT.json"):
        load_auto_detector()
    with pytest.raises(WorkerError, match="no such init file"):
        TrackerWorker(WorkerConfig(frames="inproc://f", events="inproc://e", init="/nope.json"))


# -- the client: asyncio and reconnection -------------------------------------------------


def _status(n: int) -> schemas.StatusEvent:
    return schemas.StatusEvent(
        stream="t", state="waiting", time=time.time(), uptime_s=float(n), interval_s=0.05,
        frames_received=n, frames_processed=0, frames_skipped=0, messages_invalid=0,
        fps_received=0.0, fps_processed=0.0, fps_skipped=0.0,
    )  # fmt: skip


def test_async_subscriber_yields_typed_events(sockdir):
    endpoint = f"ipc://{sockdir}/events"
    ctx = zmq.Context()
    pub, _ = bus.make_event_publisher(ctx, endpoint)
    stop = threading.Event()

    def publish() -> None:
        n = 0
        while not stop.wait(0.02):
            bus.send_event(pub, _status(n))
            bus.send_event(pub, schemas.ErrorEvent(stream="t", code="internal", message="x",
                                                   time=time.time()))  # fmt: skip
            n += 1

    async def collect() -> list[schemas.BusEvent]:
        out = []
        async with Subscriber(endpoint, topics=["error"], idle_timeout=10) as sub:
            async for ev in sub:
                out.append(ev)
                if len(out) == 3:
                    break
        return out

    thread = threading.Thread(target=publish)
    thread.start()
    try:
        got = asyncio.run(collect())
    finally:
        stop.set()
        thread.join(10)
        pub.close()
        ctx.term()
    assert [type(e) for e in got] == [schemas.ErrorEvent] * 3  # status only for liveness


def test_subscriber_reconnects_after_heartbeat_timeout(sockdir):
    endpoint = f"ipc://{sockdir}/events"
    ctx = zmq.Context()
    try:
        with Subscriber(endpoint, topics=["status"], heartbeat_timeout=0.5, context=ctx) as sub:
            for generation in range(2):
                pub, _ = bus.make_event_publisher(ctx, endpoint)
                try:
                    deadline = time.monotonic() + 15
                    got = None
                    while got is None and time.monotonic() < deadline:
                        bus.send_event(pub, _status(generation))
                        got = sub.recv(timeout=0.1)
                    assert got is not None and got.frames_received == generation
                finally:
                    pub.close()
                if generation == 0:
                    # silence, longer than the heartbeat timeout: the socket is re-opened
                    assert sub.recv(timeout=1.5) is None
                    assert sub.reconnects >= 1 and not sub.connected
            assert sub.connected
    finally:
        ctx.term()


def test_curve_worker_admits_only_known_clients(tmp_path):
    """Events over CURVE with ``--curve-clients``: a listed client hears the
    heartbeat, an unknown one (even knowing the server key) does not."""
    import zmq.auth

    keys = tmp_path / "keys"
    clients = tmp_path / "clients"
    keys.mkdir()
    clients.mkdir()
    server_public, server_secret = zmq.auth.create_certificates(keys, "server")
    known_public, known_secret = zmq.auth.create_certificates(keys, "known")
    _, stranger_secret = zmq.auth.create_certificates(keys, "stranger")
    (clients / "known.key").write_bytes(Path(known_public).read_bytes())
    init = {"mcp": [0, 0], "pip": [1, 0], "dip": [2, 0], "tip": [3, 0]}
    common = dict(
        frames="inproc://frames",
        init=init,
        curve_secret=str(server_secret),
        curve_clients=str(clients),
    )
    TrackerWorker(WorkerConfig(events="tcp://0.0.0.0:5561", **common))  # allowed with keys
    ctx = zmq.Context()
    stop = threading.Event()
    worker = TrackerWorker(
        WorkerConfig(events="tcp://127.0.0.1:*", heartbeat=0.1, **common), context=ctx, stop=stop
    )
    thread = threading.Thread(target=worker.run)
    thread.start()
    try:
        deadline = time.monotonic() + 20
        while worker.events_endpoint is None and time.monotonic() < deadline:
            time.sleep(0.02)
        endpoint = worker.events_endpoint
        assert endpoint is not None
        subs = [
            Subscriber(
                endpoint, topics=["status"], server_key=server_public, client_secret=s, context=ctx
            )  # fmt: skip
            for s in (known_secret, stranger_secret)
        ]
        try:
            assert subs[0].recv(timeout=10) is not None
            assert subs[1].recv(timeout=1.0) is None
        finally:
            for sub in subs:
                sub.close()
    finally:
        stop.set()
        thread.join(20)
        ctx.term()

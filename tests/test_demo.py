"""``fingermouse demo``: generated clip -> frame source, tracker worker and
subscriber as separate processes -> live events, overlay, events and summary."""

from __future__ import annotations

import io
import json
import re
import signal
import subprocess
import sys
import threading
import time

import pytest
from helpers import gone

from fingermouse.video import read_frames
from services import demo

N_FRAMES = 40
PIDS = re.compile(r"frame source pid (\d+) -> tracker worker pid (\d+) -> subscriber pid (\d+)")


def _demo(*args: str, **kw) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "fingermouse.cli", "demo", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


# The first demo of a fresh install compiles every numba kernel (the worker's
# warm-up) before it tracks a frame: about a minute on a loaded 2-core machine.
# These are tests of what the demo does, not of how fast it starts.
COLD_START_S = 300


@pytest.mark.timeout(COLD_START_S + 60)
def test_demo_runs_the_service_to_the_end_of_the_clip(tmp_path):
    out = tmp_path / "out"
    proc = _demo("--frames", str(N_FRAMES), "--out", str(out))
    try:
        stdout, stderr = proc.communicate(timeout=COLD_START_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 0, stdout + stderr
    # three separate child processes, all gone at the end
    pids = [int(p) for p in PIDS.search(stdout).groups()]
    assert len(set(pids)) == 3 and proc.pid not in pids
    assert all(gone(pid) for pid in pids)
    # every frame's finger event arrived, in order, over the bus
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    fingers = [e for e in events if e["type"] == "finger"]
    assert [e["frame"] for e in fingers] == list(range(N_FRAMES))
    assert all(e["skipped"] == 0 for e in fingers)
    assert events[-1]["type"] == "status" and events[-1]["state"] == "ended"
    # the gesture events were printed live, one line each
    gestures = [e for e in events if e["type"] == "gesture"]
    assert gestures, "the clip has a press"
    printed = [line for line in stdout.splitlines() if " gesture " in line]
    assert len(printed) == len(gestures)
    for line, e in zip(printed, gestures, strict=True):
        assert f"frame {e['frame']:4d}" in line and e["kind"] in line
    # the summary
    clicks = sum(e["kind"] == "click" for e in gestures)
    assert f"demo: {N_FRAMES} of {N_FRAMES} frames tracked by the worker (lossless, 0 skipped)" in (
        stdout
    )
    assert re.search(rf"found {clicks} clicks and \d+ double clicks .*click F1 \d\.\d\d", stdout)
    assert re.search(r"key state accuracy \d+\.\d%", stdout)
    # the overlay: a readable video with one frame per clip frame
    overlay = list(read_frames(out / "overlay.mp4"))
    assert len(overlay) == N_FRAMES
    assert overlay[0][2].shape == (480, 640, 3)
    track = (out / "track.jsonl").read_text().splitlines()
    assert [json.loads(r)["frame"] for r in track] == list(range(N_FRAMES))


@pytest.mark.timeout(COLD_START_S + 60)
def test_demo_stops_every_child_on_ctrl_c(tmp_path):
    proc = _demo("--frames", "90", "--realtime", "--out", str(tmp_path))
    lines: list[str] = []
    started = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if " gesture " in line or "[live]" in line:  # tracking is under way
                started.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert started.wait(COLD_START_S), "".join(lines)
        pids = [int(p) for p in PIDS.search("".join(lines)).groups()]
        proc.send_signal(signal.SIGINT)
        assert proc.wait(20) == 130
        assert proc.stderr is not None and "interrupted" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        reader.join(10)
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()
    time.sleep(0.2)
    assert all(gone(pid) for pid in pids)


def test_demo_reports_a_failing_child_and_stops_the_others(tmp_path, monkeypatch, capsys):
    import services.serve

    started: list[subprocess.Popen[bytes]] = []
    real_popen = subprocess.Popen

    def popen(*args, **kw):
        p = real_popen(*args, **kw)
        started.append(p)
        return p

    def commands(cfg, events, frames):
        py = sys.executable
        return [py, "-c", "import sys; sys.exit(3)"], [py, "-c", "import time; time.sleep(60)"]

    monkeypatch.setattr(services.serve, "child_commands", commands)
    monkeypatch.setattr(subprocess, "Popen", popen)
    from fingermouse.cli import main

    t0 = time.monotonic()
    assert main(["demo", "--frames", "3", "--out", str(tmp_path)]) == 1
    assert time.monotonic() - t0 < 30
    assert "the tracker worker exited with status 3" in capsys.readouterr().err
    assert len(started) == 3 and all(p.returncode is not None for p in started)


def test_live_summary_and_event_lines(monkeypatch, capsys):
    run = demo._Run(150, io.StringIO())
    status = {
        "type": "status", "state": "tracking", "frames_received": 31, "frames_processed": 30,
        "frames_skipped": 0, "fps_processed": 29.5, "latency_s": 0.012,
    }  # fmt: skip
    click = {"type": "gesture", "kind": "click", "frame": 30, "t": 1.0, "x": 10.0, "y": 20.0,
             "duration_s": 0.4}  # fmt: skip
    for ev in (click, status):
        run.handle(json.dumps(ev).encode() + b"\n")
    out = capsys.readouterr().out.splitlines()
    assert "frame   30" in out[0] and "click" in out[0] and "held 0.40 s" in out[0]
    assert out[1].strip() == (
        "[live] 30/150 frames tracked, 29.5 fps, latency 12 ms, 0 skipped; "
        "1 clicks, 0 double clicks; finger tracking"
    )
    assert run.n_events == 2 and not run.ended


@pytest.mark.parametrize("bad", ["--frames=1", "--init=/nonexistent/init.json"])
def test_demo_refuses_bad_arguments(bad, tmp_path, capsys):
    from fingermouse.cli import main

    assert main(["demo", bad, "--out", str(tmp_path)]) == 2
    assert "fingermouse demo:" in capsys.readouterr().err

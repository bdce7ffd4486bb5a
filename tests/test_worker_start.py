"""The real-time worker's start-up search off the frame path (services.worker_start)."""

from __future__ import annotations

import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fingermouse import synth
from services.client import Subscriber
from services.worker_start import BackgroundStart, search_start

FRAME = np.zeros((4, 6, 3), np.uint8)


class GatedSearch:
    """A search that answers ``answers`` in turn, each once its gate is set."""

    def __init__(self, answers):
        self.answers = list(answers)
        self.gates = [threading.Event() for _ in self.answers]
        self.asked: list[int] = []

    def __call__(self, frame, header):
        i = len(self.asked)
        self.asked.append(header)
        assert self.gates[i].wait(20.0)
        answer = self.answers[i]
        if isinstance(answer, BaseException):
            raise answer
        return answer


def _finish(start: BackgroundStart) -> None:
    start._thread.join()


def test_frames_are_skipped_while_a_search_runs_and_its_outcome_is_given_once():
    search = GatedSearch([None, ("started", "state", 3)])
    start = BackgroundStart(search)
    assert start.step(FRAME, 0) is None  # the first search starts on frame 0
    assert start.step(FRAME, 1) is None  # running: frame 1 skipped, no second search
    assert search.asked == [0]
    search.gates[0].set()
    _finish(start)
    assert start.step(FRAME, 2) is None  # found nothing: a new search on frame 2
    assert search.asked == [0, 2]
    search.gates[1].set()
    _finish(start)
    assert start.step(FRAME, 3) == ("started", "state", 3)
    assert start._thread is None  # given once; no search runs after a start


def test_an_error_in_the_search_reaches_the_frame_thread():
    search = GatedSearch([RuntimeError("finder broke")])
    start = BackgroundStart(search)
    start.step(FRAME, 0)
    search.gates[0].set()
    _finish(start)
    with pytest.raises(RuntimeError, match="finder broke"):
        start.step(FRAME, 1)


def test_cancel_waits_for_the_running_search_and_forgets_it():
    search = GatedSearch([("started", "state", 0)])
    start = BackgroundStart(search)
    start.step(FRAME, 0)
    threading.Timer(0.05, search.gates[0].set).start()
    start.cancel()
    assert start._thread is None and start._outcome is None


class _Tracker:
    def __init__(self, refuse=False):
        self.refuse, self.calls = refuse, []

    def initialize(self, frame, points, flex, **kw):
        self.calls.append((points, flex, kw))
        if self.refuse:
            raise ValueError("the pose is outside the image")
        return "state"


def test_search_start_initialises_the_tracker_on_a_usable_detection_with_its_frame_time():
    header = SimpleNamespace(frame=7, t=0.25, seq=7)
    found = SimpleNamespace(points=np.arange(8.0).reshape(4, 2), flex_sign=1, score=0.9)
    tracker = _Tracker()
    got = search_start(lambda f: found, tracker, 0.6, FRAME, header)
    assert got == ("started", "state", header)
    points, flex, kw = tracker.calls[0]
    assert list(points) == ["mcp", "pip", "dip", "tip"] and flex == 1
    assert kw == {"frame_index": 7, "t": 0.25, "key_armed": False}
    weak = SimpleNamespace(points=found.points, flex_sign=1, score=0.3)
    assert search_start(lambda f: weak, tracker, 0.6, FRAME, header) is None
    assert search_start(lambda f: None, tracker, 0.6, FRAME, header) is None
    kind, err, at = search_start(lambda f: found, _Tracker(refuse=True), 0.6, FRAME, header)
    assert kind == "bad" and "outside" in str(err) and at is header


def test_a_real_time_worker_finds_the_finger_off_the_frame_path_and_tracks_it(tmp_path):
    """Real processes, ``newest`` frames at the recorded rate, ``--init auto``:
    the worker's first finger event comes from the search on an earlier
    frame, and from then on its finger is on the true one, with no error."""
    # 4 s at the recorded rate: 2 s were too few for the search at load 7
    spec = synth.quick_scene("plain", n_frames=120)
    mp4 = synth.write_scene(spec, tmp_path)
    truth = synth.generate_truth(spec)
    sock = Path(tempfile.mkdtemp(prefix="fm-"))
    frames_ep, events_ep = f"ipc://{sock}/frames", f"ipc://{sock}/events"
    log = open(tmp_path / "procs.log", "wb")  # noqa: SIM115
    run = [sys.executable, "-m"]
    worker = subprocess.Popen(
        [*run, "services.tracker_worker", "--frames", frames_ep, "--events", events_ep,
         "--init", "auto", "--wait-subscriber", "60", "--heartbeat", "0.2"],
        stdout=log, stderr=log,
    )  # fmt: skip
    source = None
    try:
        with Subscriber(events_ep, topics=[""], until_end=True, idle_timeout=60) as sub:
            first = sub.recv(timeout=60)  # our subscription is live
            assert first is not None
            source = subprocess.Popen(
                [*run, "services.source", str(mp4), "--frames", frames_ep], stdout=log, stderr=log
            )
            events = [first, *sub]
        assert source.wait(30) == 0 and worker.wait(30) == 0
    finally:
        for p in (worker, source):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(10)
        log.close()
        for f in sock.iterdir():
            f.unlink()
        sock.rmdir()
    assert not [e for e in events if e.type == "error"], (tmp_path / "procs.log").read_text()
    fingers = [e for e in events if e.type == "finger"]
    assert len(fingers) >= 20, (tmp_path / "procs.log").read_text()
    for f in fingers:  # tracked: PIP and tip within 0.35 proximal lengths (docs/benchmarks.md)
        row, true = f.track_row(), truth[f.frame]
        for joint in ("pip", "tip"):
            off = np.linalg.norm(np.array(row[joint]) - np.array(true[joint]))
            assert off < 0.35 * true["lengths"][0], (f.frame, joint, off)

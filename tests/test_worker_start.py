"""The real-time worker's start-up search off the frame path (services.worker_start)."""

from __future__ import annotations

import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fingermouse import synth
from services.client import Subscriber
from services.worker_start import BackgroundStart, search_start

FRAME = np.zeros((4, 6, 3), np.uint8)


def H(seq: int, dt: float = 0.05) -> SimpleNamespace:
    """A frame header: ``seq``, ``frame`` and media time ``t`` (``dt`` s apart)."""
    return SimpleNamespace(seq=seq, frame=seq, t=seq * dt)


class GatedSearch:
    """A search that answers ``answers`` in turn, each once its gate is set."""

    def __init__(self, answers):
        self.answers = list(answers)
        self.gates = [threading.Event() for _ in self.answers]
        self.asked: list[int] = []

    def __call__(self, frame, header):
        i = len(self.asked)
        self.asked.append(header.seq)
        assert self.gates[i].wait(20.0)
        answer = self.answers[i]
        if isinstance(answer, BaseException):
            raise answer
        return answer


def _finish(start: BackgroundStart) -> None:
    start._thread.join(20.0)
    assert not start._thread.is_alive()


def _asked(search: GatedSearch, n: int) -> None:
    """Wait until ``search`` has been called ``n`` times."""
    deadline = time.monotonic() + 20.0
    while len(search.asked) < n:
        assert time.monotonic() < deadline, search.asked
        time.sleep(0.001)


def test_searches_come_in_runs_of_consecutive_frames_and_frames_meanwhile_are_skipped():
    search = GatedSearch([None, None, None, None, ("started", "state", 6)])
    start = BackgroundStart(search, run=3, max_gap=0)  # (always runs)
    assert start.step(FRAME, H(0)) is None  # the first search starts on frame 0
    for seq in (1, 2, 3):
        assert start.step(FRAME, H(seq)) is None  # running: skipped, and kept
    assert search.asked == [0]
    search.gates[0].set()
    _asked(search, 2)
    assert search.asked == [0, 1]  # then the frame right after it
    for seq in (4, 5):
        start.step(FRAME, H(seq))
    search.gates[1].set()
    _asked(search, 3)
    assert search.asked == [0, 1, 2]  # and the next: a run of 3
    search.gates[2].set()
    _asked(search, 4)
    assert search.asked == [0, 1, 2, 5]  # then the newest (3 and 4 never searched)
    start.step(FRAME, H(6))
    start.step(FRAME, H(7))
    search.gates[3].set()
    _asked(search, 5)
    assert search.asked == [0, 1, 2, 5, 6]  # a new run from there
    search.gates[4].set()
    _finish(start)
    assert start.step(FRAME, H(8)) == ("started", "state", 6)
    assert start._thread is None  # given once; no search runs after a start
    assert start.dropped == 2  # frames 3 and 4 (7 was kept, not searched: no catch-up given)
    assert BackgroundStart(search).run == 4  # the default: the finder's start-up window


def test_a_search_goes_on_from_the_newest_frame_while_it_is_at_most_max_gap_frames_on():
    search = GatedSearch([None, None, None, ("started", "state", 11)])
    start = BackgroundStart(search, max_gap=4)
    start.step(FRAME, H(0))
    for seq in (1, 2, 3):
        start.step(FRAME, H(seq))
    search.gates[0].set()
    _asked(search, 2)
    assert search.asked == [0, 3]  # 3 frames on: the newest
    for seq in range(4, 10):
        start.step(FRAME, H(seq))
    search.gates[1].set()
    _asked(search, 3)
    assert search.asked == [0, 3, 4]  # the newest 6 frames on: the next one, a run
    start.step(FRAME, H(10))
    start.step(FRAME, H(11))
    search.gates[2].set()
    _asked(search, 4)
    assert search.asked == [0, 3, 4, 5]  # the run goes on while the newest is far
    search.gates[3].set()
    _finish(start)
    assert start.step(FRAME, H(12)) == ("started", "state", 11)


def test_after_a_start_the_frames_kept_since_are_caught_up_in_order_before_it_is_given():
    search = GatedSearch([("started", "state", 0)])
    caught: list[int] = []
    gate = threading.Event()

    def catch_up(frame, header):
        assert gate.wait(20.0)
        caught.append(header.seq)

    start = BackgroundStart(search, catch_up)
    start.step(FRAME, H(0))
    for seq in (1, 2, 3):
        assert start.step(FRAME, H(seq)) is None
    search.gates[0].set()
    assert start.step(FRAME, H(4)) is None  # catching up: kept, and caught up too
    gate.set()
    _finish(start)
    assert caught == [1, 2, 3, 4]
    assert start.step(FRAME, H(5)) == ("started", "state", 0)  # the worker tracks frame 5
    assert start.caught_up == 4 and start.dropped == 0


def test_a_catch_up_behind_tracks_frames_at_most_a_fifteenth_of_a_second_apart():
    search = GatedSearch([("started", "state", 0)])
    caught: list[int] = []
    start = BackgroundStart(search, lambda f, h: caught.append(h.seq))
    start.step(FRAME, H(0, 0.02))
    for seq in range(1, 11):  # 50 fps
        start.step(FRAME, H(seq, 0.02))
    search.gates[0].set()
    _finish(start)
    assert caught == [3, 6, 9, 10]  # 0.06 s apart, and the last
    assert start.dropped == 6


def test_the_frames_kept_are_bounded_and_the_oldest_stays_for_its_pair():
    search = GatedSearch([None, ("started", "state", 1)])
    caught: list[int] = []
    start = BackgroundStart(search, lambda f, h: caught.append(h.seq), max_frames=4)
    start.step(FRAME, H(0))
    for seq in range(1, 11):
        start.step(FRAME, H(seq))
    assert len(start._kept) == 4
    assert [h.seq for _, h in start._kept] == [1, 8, 9, 10]
    big = BackgroundStart(search, max_bytes=3 * FRAME.nbytes)
    big._thread = start._thread  # (only _keep is exercised)
    for seq in range(5):
        with big._lock:
            big._keep(FRAME, H(seq))
    assert [h.seq for _, h in big._kept] == [0, 3, 4] and big._kept_bytes == 3 * FRAME.nbytes
    search.gates[0].set()
    search.gates[1].set()
    _finish(start)
    assert search.asked == [0, 1] and caught == [8, 9, 10]
    assert start.step(FRAME, H(11)) == ("started", "state", 1)


def test_a_search_with_no_frame_to_go_on_ends_and_the_next_frame_starts_another(monkeypatch):
    monkeypatch.setattr("services.worker_start.WAIT_FOR_FRAME_S", 0.05)
    search = GatedSearch([None, ("started", "state", 3)])
    start = BackgroundStart(search)
    start.step(FRAME, H(0))
    search.gates[0].set()
    _finish(start)  # no frame came for its pair within WAIT_FOR_FRAME_S
    assert start.step(FRAME, H(3)) is None
    search.gates[1].set()
    _finish(start)
    assert search.asked == [0, 3]
    assert start.step(FRAME, H(4)) == ("started", "state", 3)


def test_an_error_in_the_search_or_the_catch_up_reaches_the_frame_thread():
    search = GatedSearch([RuntimeError("finder broke")])
    start = BackgroundStart(search)
    start.step(FRAME, H(0))
    search.gates[0].set()
    _finish(start)
    with pytest.raises(RuntimeError, match="finder broke"):
        start.step(FRAME, H(1))

    def broken(frame, header):
        raise ValueError("tracker broke")

    search = GatedSearch([("started", "state", 0)])
    start = BackgroundStart(search, broken)
    start.step(FRAME, H(0))
    start.step(FRAME, H(1))
    search.gates[0].set()
    _finish(start)
    with pytest.raises(ValueError, match="tracker broke"):
        start.step(FRAME, H(2))


def test_cancel_stops_the_running_search_and_forgets_it():
    search = GatedSearch([None, ("started", "state", 0)])
    start = BackgroundStart(search)
    start.step(FRAME, H(0))
    threading.Timer(0.05, search.gates[0].set).start()
    start.cancel()  # the thread waits for a frame for its pair: cancelled, it ends
    assert start._thread is None and start._outcome is None and not start._kept
    assert search.asked == [0]


FOOTAGE = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "footage"
CAM1 = FOOTAGE / "finger" / "handpose3d_stereo" / "cam1_test.mp4"


def _search_lasting(search, frames_per_call: int):
    """``search`` made to last ``frames_per_call`` frames of the stream: after
    each call that finds nothing, the caller is let push that many frames
    (``want`` / ``got``), so the schedule is the one of a real-time worker
    whose finder takes that long, whatever this machine's speed."""
    want, got = threading.Semaphore(0), threading.Semaphore(0)

    def lasting(frame, header):
        out = search(frame, header)
        if out is None:
            for _ in range(frames_per_call):
                want.release()
                assert got.acquire(timeout=60)
        return out

    return lasting, want, got


@pytest.mark.skipif(not CAM1.is_file(), reason=f"real footage not available ({CAM1})")
def test_on_real_footage_a_search_lasting_six_frames_still_finds_the_moving_hand():
    """cam1_test at 30 fps with the worker's finder (learned detector and its
    fallback) taking 6 frames a call, as a 200 ms call does: calls one search
    apart never agreed on its moving hand (docs/benchmarks.md, session 14);
    runs of consecutive frames start a track, soon after the hand comes in
    (offline, calling on every frame: frame 18)."""
    import cv2

    from fingermouse.autoinit import auto_finder

    finder = auto_finder()
    frames, cap = [], cv2.VideoCapture(str(CAM1))
    while len(frames) < 150:
        ok, frame = cap.read()
        assert ok
        frames.append(frame)
    cap.release()
    searched: list[int] = []

    def found_or_none(frame, header):
        searched.append(header.frame)
        det = finder(frame)
        return None if det is None else ("started", det, header)

    lasting, want, got = _search_lasting(found_or_none, 6)
    start = BackgroundStart(lasting)
    outcome, i = start.step(frames[0], H(0, 1 / 30)), 1
    while outcome is None and i < len(frames):
        if want.acquire(timeout=0.05):
            assert start.step(frames[i], H(i, 1 / 30)) is None
            i += 1
            got.release()
        elif start._done:
            outcome = start.step(frames[i], H(i, 1 / 30))
            i += 1
    assert outcome is not None, searched
    kind, det, header = outcome
    assert kind == "started" and header.frame <= 60, searched
    assert det.score >= 0.6
    steps = np.diff(searched)  # runs of 4 consecutive frames, then the newest
    assert all(d == 1 for k, d in enumerate(steps) if (k + 1) % 4), searched
    assert all(d > 1 for k, d in enumerate(steps) if (k + 1) % 4 == 0), searched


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

"""Issue 15, the tracker worker: one bad frame does not poison the stream, a
reset publishes the ``up`` it owes, a foreign end of stream is ignored,
rejected frames move no counter, INIT.json is applied to frame 0 only, and
bad heartbeat settings are refused clearly.

In-process workers over inproc (lossless), as in test_fuzz_bus. Each test
failed on the code before the fix (b42809b)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest
from test_fuzz_bus import _run_worker

from services import bus, schemas
from services.tracker_worker import TrackerWorker, WorkerConfig, WorkerError

N = 45


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    from fingermouse import synth
    from fingermouse.video import read_frames

    spec = synth.quick_scene("plain", n_frames=N)
    mp4 = synth.write_scene(spec, tmp_path_factory.mktemp("relclip"))
    frames = [np.ascontiguousarray(f) for _, _, f in read_frames(mp4)]
    truth = synth.generate_truth(spec)
    init = {k: truth[0][k] for k in ("mcp", "pip", "dip", "tip")}
    init["flex_sign"] = truth[0]["flex_sign"]
    return frames, init, truth


def msg(px: np.ndarray, seq: int, frame: int, t: float, stream: str = "plain") -> list[bytes]:
    h = schemas.FrameHeader(
        stream=stream, seq=seq, frame=frame, t=t, capture_time=time.time(),
        width=px.shape[1], height=px.shape[0], channels=px.shape[2],
    )  # fmt: skip
    return [bus.TOPIC_FRAME, h.to_bytes(), px.tobytes()]


def eos(stream: str, frames_sent: int) -> list[bytes]:
    e = schemas.EndOfStream(stream=stream, frames_sent=frames_sent, capture_time=time.time())
    return [bus.TOPIC_EOS, e.to_bytes()]


def clean(frames, seq0: int = 0, stream: str = "plain", first: int = 0):
    return [msg(px, seq0 + k, first + k, (first + k) / 30, stream)
            for k, px in enumerate(frames)]  # fmt: skip


def fingers(events):
    return [e.track_row() for e in events if e.type == "finger"]


def of(events, kind):
    return [e for e in events if e.type == kind]


@pytest.fixture(scope="module")
def clean_run(clip):
    frames, init, _ = clip
    return _run_worker(clean(frames), init)


def test_one_frame_with_a_huge_t_does_not_poison_the_stream(clip, clean_run):
    frames, init, _ = clip
    messages = clean(frames[:10])
    messages.append(msg(frames[10], 10, 10, 1e9))
    messages += clean(frames[10:], seq0=11, first=10)
    events = _run_worker(messages, init)
    errors = of(events, "error")
    assert [e.code for e in errors] == ["bad_frame"] and "jumps" in errors[0].message
    assert fingers(events) == fingers(clean_run)  # and no 'timestamps must increase'
    mouse = [(e.type, e.kind, e.frame) for e in events if e.type in ("gesture", "cursor")]
    kinds = ("gesture", "cursor")
    assert mouse == [(e.type, e.kind, e.frame) for e in clean_run if e.type in kinds]


def test_a_bad_first_frame_size_does_not_lock_the_stream(clip):
    frames, init, _ = clip
    big = np.zeros((1000, 1000, 3), np.uint8)
    messages = [msg(big, 0, 0, 0.0), *clean(frames[1:], seq0=1, first=1)]
    events = _run_worker(messages, init)
    bad = [e for e in of(events, "error") if e.code == "bad_frame"]
    assert len(bad) == 2  # then the stream restarts on the new size (was: every frame)
    got = fingers(events)
    assert len(got) >= N - 4 and got[-1]["frame"] == N - 1


def _press_frames(clean_events) -> tuple[int, int]:
    downs = [e.frame for e in clean_events if e.type == "gesture" and e.kind == "down"]
    ups = [e.frame for e in clean_events if e.type == "gesture" and e.kind == "up"]
    assert downs and ups
    return downs[0], ups[0]


def test_a_new_stream_mid_press_publishes_the_up_it_owes(clip, clean_run):
    frames, init, _ = clip
    down, up = _press_frames(clean_run)
    assert up > down + 1
    messages = clean(frames[: down + 1]) + clean(frames, seq0=0, stream="other")
    events = _run_worker(messages, init)
    gestures = [(e.stream, e.kind, e.reason) for e in of(events, "gesture")]
    i = gestures.index(("plain", "down", None))
    assert gestures[i + 1] == ("plain", "up", "lost")
    assert not [g for g in gestures if g[0] == "plain" and g[1] == "click"]


def test_a_loop_restart_mid_press_publishes_the_up_it_owes(clip, clean_run):
    frames, init, _ = clip
    down, _ = _press_frames(clean_run)
    first = clean(frames[: down + 1])
    again = [msg(px, down + 1 + k, k, (down + 1 + k) / 30) for k, px in enumerate(frames)]
    events = _run_worker(first + again, init)
    kinds = [(e.kind, e.frame) for e in of(events, "gesture")]
    assert kinds[0][0] == "down" and kinds[1] == ("up", down)  # owed, at the last frame before


def test_a_foreign_end_of_stream_does_not_end_the_worker(clip, clean_run):
    frames, init, _ = clip
    messages = clean(frames[:10]) + [eos("somebody-else", 3)] + clean(frames[10:], 10, first=10)
    events = _run_worker(messages, init)
    assert fingers(events) == fingers(clean_run)
    errors = of(events, "error")
    assert [e.code for e in errors] == ["bad_message"] and "ignored" in errors[0].message


def test_a_rejected_frame_of_a_new_stream_moves_nothing(clip, clean_run):
    frames, init, _ = clip
    four = np.zeros((480, 640, 4), np.uint8)
    messages = clean(frames[:10]) + [msg(four, 0, 0, 0.0, stream="evil")]
    messages += clean(frames[10:], 10, first=10)
    events = _run_worker(messages, init)
    assert fingers(events) == fingers(clean_run)  # no reset by the rejected frame
    final = events[-1]
    assert final.type == "status" and final.state == "ended"
    assert final.frames_received == N and final.messages_invalid == 1
    assert final.stream == "plain"


def test_init_json_is_applied_to_frame_0_only(clip):
    """A worker that starts mid-clip (restarted) used to put frame 0's pose
    on a later frame (the PIP 90-125 px off); now autoinit finds the finger."""
    frames, init, truth = clip
    p0 = np.asarray(init["pip"])
    start = max(range(N - 8), key=lambda k: float(np.hypot(*(np.asarray(truth[k]["pip"]) - p0))))
    events = _run_worker(clean(frames[start:], seq0=start, first=start), init)
    got = fingers(events)
    assert got, "no finger found"
    first = got[0]
    true_pip = np.asarray(truth[first["frame"]]["pip"])
    init_err = float(np.hypot(*(np.asarray(init["pip"]) - true_pip)))
    err = float(np.hypot(*(np.asarray(first["pip"]) - true_pip)))
    assert err < 20 and err < init_err / 2, (err, init_err)


@pytest.mark.parametrize("value", [math.nan, math.inf, -1.0, 0.0, "1"])
def test_bad_heartbeat_is_refused_clearly(value):
    cfg = WorkerConfig(frames="inproc://x", events="inproc://y", init={"mcp": [0, 0],
                       "pip": [1, 1], "dip": [2, 2], "tip": [3, 3]}, heartbeat=value)  # fmt: skip
    with pytest.raises(WorkerError, match="heartbeat"):
        TrackerWorker(cfg)


@pytest.mark.parametrize("flag", ["nan", "inf", "-1", "0"])
def test_bad_heartbeat_flag_is_one_line_not_a_traceback(flag, tmp_path):
    init = tmp_path / "init.json"
    init.write_text(json.dumps({"mcp": [0, 0], "pip": [1, 1], "dip": [2, 2], "tip": [3, 3]}))
    out = subprocess.run(
        [sys.executable, "-m", "services.tracker_worker", "--frames", "ipc:///tmp/fm-x",
         "--events", "ipc:///tmp/fm-y", "--init", str(init), "--heartbeat", flag],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 2
    assert "Traceback" not in out.stderr and "heartbeat" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1



def test_an_unusable_init_without_autoinit_ends_with_a_fatal_error(clip, monkeypatch):
    """INIT outside the image and no autoinit: a fatal ``init`` error and exit
    code 3 at the end of the clip (was: exit 0, and a camera waited forever)."""
    import services.tracker_worker as tw

    def unavailable():
        raise WorkerError("no autoinit")

    monkeypatch.setattr(tw, "load_auto_detector", unavailable)
    frames, _, _ = clip
    far = {"mcp": [5000, 5000], "pip": [5040, 5000], "dip": [5070, 5000], "tip": [5090, 5000]}
    messages = clean(frames[:5]) + [eos("plain", 5)]
    ctx_events = _run_worker(messages, far, expect=tw.EXIT_NEVER_TRACKED)
    errors = of(ctx_events, "error")
    assert errors[-1].code == "init" and errors[-1].fatal
    assert not fingers(ctx_events)


def test_a_crash_publishes_a_fatal_error_before_ended(clip, monkeypatch):
    """Was: only ``status: ended``, so a subscriber could not tell a crash
    from the end of a clip."""
    frames, init, _ = clip

    def boom(self, batch):
        raise RuntimeError("simulated bug")

    monkeypatch.setattr(TrackerWorker, "_handle_batch", boom)
    events = _run_worker(clean(frames[:2]), init, expect=1)
    assert events[-1].type == "status" and events[-1].state == "ended"
    fatal = events[-2]
    assert fatal.type == "error" and fatal.fatal and fatal.code == "internal"
    assert "simulated bug" in fatal.message

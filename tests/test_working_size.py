"""Small frames are found and tracked enlarged (fingermouse.working_size)."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest
import zmq

from fingermouse import real_eval
from fingermouse.tracker import FingerState
from fingermouse.working_size import MIN_WORK_SIDE, WorkingSize

CAM1 = real_eval.FOOTAGE / real_eval.CLIPS["cam1_test"]


def test_the_working_size_enlarges_only_frames_below_the_minimum_side():
    assert not WorkingSize.for_frame((480, 640, 3)).enlarged
    assert not WorkingSize.for_frame((1080, 1920)).enlarged
    small = WorkingSize.for_frame((240, 320, 3))
    assert (small.work_width, small.work_height) == (640, 480) and small.enlarged
    wide = WorkingSize.for_frame((360, 640, 3))
    assert (wide.work_width, wide.work_height) == (853, MIN_WORK_SIDE)
    frame = np.zeros((360, 640, 3), np.uint8)
    assert wide.frame(frame).shape == (480, 853, 3)
    with pytest.raises(ValueError, match="the stream's 640x360"):
        wide.frame(np.zeros((240, 320, 3), np.uint8))
    untouched = WorkingSize.for_frame((480, 640, 3))
    assert untouched.frame(frame) is frame


def test_points_states_and_poses_go_between_input_and_working_pixels():
    size = WorkingSize.for_frame((240, 320, 3))
    points = np.array([[10.0, 20.0], [30.0, 40.0], [50.0, 60.0], [70.0, np.nan]])
    state = FingerState(3, 0.1, points * size.scale, 10.0, 20.0, "up", 0.9)
    back = size.state(state)
    np.testing.assert_allclose(back.points, points)
    assert back.frame == 3 and back.confidence == 0.9 and back.theta1_deg == 10.0
    pose = {"mcp": [10, 20], "pip": [30, 40], "dip": [50, 60], "tip": [70, 80], "flex_sign": -1}
    work = size.pose(pose)
    assert work["mcp"] == [20.0, 40.0] and work["tip"] == [140.0, 160.0]
    assert work["flex_sign"] == -1 and pose["mcp"] == [10, 20]  # (a copy)


def _small_cam1(n: int, side: int) -> list[np.ndarray]:
    cap, frames = cv2.VideoCapture(str(CAM1)), []
    while len(frames) < n:
        ok, frame = cap.read()
        assert ok
        frames.append(cv2.resize(frame, (side, side), interpolation=cv2.INTER_AREA))
    cap.release()
    return frames


def _agreement(states, side: int) -> float:
    """Frames 16.. of ``states`` against MediaPipe's landmarks scaled to ``side``."""
    k = side / 720.0
    ref = {
        f: [{"image": (np.asarray(h["image"], float)[:, :2] * k).tolist()} for h in hands]
        for f, hands in real_eval.load_reference("cam1_test").items()
    }
    return real_eval.score_desk([s for s in states if s.frame >= 16], ref).agree


@pytest.mark.skipif(not CAM1.is_file(), reason=f"real footage not available ({CAM1})")
def test_track_finds_and_follows_the_finger_in_small_frames(tmp_path):
    """cam1_test at 360x360 (first 60 frames): 0 % agreement with MediaPipe
    before the frames were enlarged (a start on the background at frame 3)."""
    from fingermouse.track import track_video
    from fingermouse.video import VideoWriter

    video = tmp_path / "cam1_360.mp4"
    writer = VideoWriter(video, 30.0)
    for frame in _small_cam1(60, 360):
        writer.write(frame)
    writer.close()
    states = list(track_video(video, None))
    assert len(states) == 60
    assert _agreement(states, 360) >= 0.9


@pytest.mark.skipif(not CAM1.is_file(), reason=f"real footage not available ({CAM1})")
def test_the_worker_publishes_input_pixels_for_an_enlarged_stream():
    """The tracker worker (lossless, --init auto) on cam1_test at 360x360: its
    finger events are in the stream's pixels and agree with MediaPipe."""
    from services import bus, schemas
    from services.tracker_worker import TrackerWorker
    from services.worker_config import WorkerConfig

    ctx = zmq.Context()
    cfg = WorkerConfig(frames="inproc://unused", events="inproc://unused", init="auto",
                       mode="lossless", warm_up=False, detector_process=False)  # fmt: skip
    worker = TrackerWorker(cfg, context=ctx)
    worker._pub = ctx.socket(zmq.PUB)
    worker._pub.bind("inproc://events")
    sub = ctx.socket(zmq.SUB)
    sub.connect("inproc://events")
    sub.setsockopt(zmq.SUBSCRIBE, b"finger")
    time.sleep(0.05)
    states = []
    try:
        for i, frame in enumerate(_small_cam1(45, 360)):
            header = schemas.FrameHeader(stream="s", seq=i, frame=i, t=i / 30.0,
                                         capture_time=time.time(), width=360, height=360,
                                         channels=3)  # fmt: skip
            worker._process(bus.Frame(header, frame))
            while sub.poll(0):
                _, payload = sub.recv_multipart()
                event = schemas.decode_event(b"finger", payload)
                states.append(real_eval_state(event))
    finally:
        close = getattr(worker.detector, "close", None)
        if close is not None:
            close()
        sub.close(0)
        worker._pub.close(0)
        ctx.term()
    assert states and all(np.nanmax(s.points) < 360 for s in states)
    assert _agreement(states, 360) >= 0.9


def real_eval_state(event):
    """A published finger event as (frame, points) for real_eval.score_desk."""
    from types import SimpleNamespace

    row = event.track_row()
    points = [
        row[k] if row[k] is not None else [np.nan, np.nan] for k in ("mcp", "pip", "dip", "tip")
    ]
    return SimpleNamespace(frame=event.frame, points=np.asarray(points, float))

"""``walker track-body --init auto`` over several passes: nobody is tracked where the
walker has left the view, and each pass is started on its own."""

from __future__ import annotations

import numpy as np
from test_body_tracking import short_clip  # noqa: F401 (the fixture: a short walk)

from walker.body_tracking import track
from walker.body_tracking.init import BodyInit
from walker.body_tracking.tracker import TrackerParams


def test_frames_outside_the_passes_are_null_and_each_pass_starts_again(short_clip, monkeypatch):  # noqa: F811
    truth, frames = short_clip
    # two passes of the same walk, 8 grey frames between (the empty view)
    empty = [np.full_like(frames[0], 128)] * 8
    video = frames + empty + frames
    second = len(frames) + len(empty)
    asked: list[int] = []

    def start_from_truth(part, fps):  # auto_init's job, from the truth (no pipeline)
        asked.append(len(part))
        return BodyInit(1, truth.joints_at(1), 1, float(truth.shape(1).height), "truth", {})

    monkeypatch.setattr(track, "auto_init", start_from_truth)
    passes = [(0, len(frames) - 1, 1), (second, len(video) - 1, 1)]
    records, states, _, inits = track.track_passes(
        video, passes, TrackerParams(n_samples=20), np.random.default_rng(0)
    )
    assert len(records) == len(video) and [r["frame"] for r in records] == list(range(len(video)))
    assert asked == [len(video), len(frames)]  # the first pass on the whole clip
    assert [i.frame for i in inits] == [1, second + 1]
    tracked = [s is not None for s in states]
    want = [1 <= i < len(frames) or second + 1 <= i for i in range(len(video))]
    assert tracked == want
    for i in range(len(video)):
        assert (records[i]["parts"] is None) == (not want[i])
    assert records[len(frames) + 3]["confidence"] == 0.0


def test_a_later_pass_without_a_start_is_left_null(short_clip, monkeypatch):  # noqa: F811
    truth, frames = short_clip
    video = frames + frames

    def start(part, fps):
        if len(part) < len(video):
            raise RuntimeError("no walker detected in the video")  # (a CaptureError)
        return BodyInit(1, truth.joints_at(1), 1, float(truth.shape(1).height), "truth", {})

    monkeypatch.setattr(track, "auto_init", start)
    passes = [(0, len(frames) - 1, 1), (len(frames), len(video) - 1, 1)]
    _, states, _, inits = track.track_passes(
        video, passes, TrackerParams(n_samples=20), np.random.default_rng(0)
    )
    assert [i.frame for i in inits] == [1]
    assert all(s is None for s in states[len(frames) :])

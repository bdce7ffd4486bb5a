"""tools/robustness_sweep.py: its copies of a clip and how it reads a run's end."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def sweep():
    spec = importlib.util.spec_from_file_location(
        "robustness_sweep", ROOT / "tools" / "robustness_sweep.py"
    )
    assert spec is not None and spec.loader is not None
    tool = importlib.util.module_from_spec(spec)
    sys.modules["robustness_sweep"] = tool  # (dataclasses look their module up)
    spec.loader.exec_module(tool)
    return tool


def _clip(n: int = 8, w: int = 96, h: int = 64) -> list[np.ndarray]:
    """A still scene with a bright block moving right along its lower half."""
    frames = []
    for i in range(n):
        f = np.full((h, w, 3), 90, np.uint8)
        f[40:56, 8 + 6 * i : 20 + 6 * i] = (40, 200, 230)
        frames.append(f)
    return frames


def test_every_copy_has_frames_of_one_size(sweep) -> None:
    frames = _clip()
    for v in sweep.variants():
        made = list(v.frames(frames))
        assert made, v.name
        assert {f.shape for f in made} == {made[0].shape}, v.name
        assert made[0].dtype == np.uint8 and made[0].shape[2] == 3, v.name
    by_name = {v.name: v for v in sweep.variants()}
    assert len(list(by_name["15 fps"].frames(frames))) == 4
    assert by_name["15 fps"].fps(30.0) == 15.0
    assert len(list(by_name["60 fps"].frames(frames))) == 16
    h, w = list(by_name["portrait 9:16"].frames(frames))[0].shape[:2]
    assert abs(w / h - 9 / 16) < 0.02


def test_walking_back_mirrors_the_mover_not_the_scene(sweep) -> None:
    ramp = np.broadcast_to(np.linspace(60, 120, 96).astype(np.uint8)[None, :, None], (64, 96, 3))
    frames = []
    for f in _clip():
        still = (f == 90).all(axis=2)
        f[still] = ramp[still]  # a scene unlike its mirror image
        frames.append(f)
    walk_back = next(v for v in sweep.variants() if v.name.startswith("walks back"))
    back = list(walk_back.frames(frames))
    assert len(back) == 2 * len(frames)
    second = back[len(frames) + 1]
    mover = (second == (40, 200, 230)).all(axis=2)
    cols = np.argwhere(mover)[:, 1]
    # the block of frame 1 (columns 14-25) mirrored: columns 70-81 of 96, all of it
    assert cols.min() == 96 - 26 and cols.max() == 96 - 15 and mover.sum() == 16 * 12
    # everywhere else the scene, unmirrored (the block's old place cleared to it)
    np.testing.assert_array_equal(second[~mover], ramp[~mover])


def test_a_cut_off_file_and_the_run_ends(sweep, tmp_path) -> None:
    frames = _clip(n=20)
    v = next(v for v in sweep.variants() if v.truncate)
    path = sweep.write_copy(frames, 30.0, v, tmp_path / "cut.mp4")
    whole = sweep.write_copy(frames, 30.0, sweep.variants()[0], tmp_path / "whole.mp4")
    assert path.stat().st_size < whole.stat().st_size
    cap = cv2.VideoCapture(str(whole))
    assert cap.read()[0]
    cap.release()
    assert sweep.judge(0, "", 1.0, "ok").ended == "finished"
    crash = "Traceback (most recent call last):\n  File x\nValueError: bad\n"
    assert sweep.judge(1, crash, 1.0, "").ended == "CRASH"
    assert sweep.judge(1, crash, 1.0, "").detail == "ValueError: bad"
    assert sweep.judge(2, "tool: error: no walker\n", 1.0, "").ended == "clear error"
    assert sweep.judge(None, "", 9.0, "").ended == "TIMEOUT"

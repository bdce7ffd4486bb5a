"""The frame source's file reader (services.source._file_frames) on a truncated file."""

from __future__ import annotations

import logging

import cv2
import numpy as np

from services.source import _file_frames


def _avi(path, n=40):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    rng = np.random.default_rng(0)
    for _ in range(n):
        writer.write(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
    writer.release()
    return path


def test_a_truncated_file_is_streamed_as_far_as_it_reads_and_logged(tmp_path, caplog):
    whole = _avi(tmp_path / "whole.avi")
    cut = tmp_path / "cut.avi"
    data = whole.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with caplog.at_level(logging.WARNING, logger="fingermouse.source"):
        assert len(list(_file_frames(str(whole), False))) == 40
        assert not caplog.records
        got = list(_file_frames(str(cut), False))
    assert 5 < len(got) < 39
    assert [i for i, _, _ in got] == list(range(len(got)))
    (record,) = caplog.records
    assert f"read {len(got)} of the 40 frames" in record.getMessage()
    assert "truncated" in record.getMessage()

"""Issue 15, ``fingermouse track`` outputs: written to a temporary file and
renamed into place (a failed run leaves the previous results), never onto the
input, and a truncated video is said to be one (exit 1). Each test failed on
the code before the fix (b42809b): ``--out`` was truncated before the inputs
were checked, and a truncated video exited 0 with a fraction of the rows."""

from __future__ import annotations

import argparse

import cv2
import numpy as np
import pytest

from fingermouse import track


def _run(*argv: str) -> int:
    parser = argparse.ArgumentParser()
    track.add_cli_arguments(parser)
    return track.run_cli(parser.parse_args(list(argv)))


@pytest.fixture
def avi(tmp_path):
    path = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (64, 48))
    for i in range(60):
        w.write(np.full((48, 64, 3), 40 + i, np.uint8))
    w.release()
    return path


def test_previous_results_survive_a_failed_run(tmp_path, avi, capsys):
    out = tmp_path / "track.jsonl"
    events = tmp_path / "events.jsonl"
    out.write_text("previous results\n")
    events.write_text("previous events\n")
    rc = _run(str(avi), "--init", str(tmp_path / "missing.json"), "--out", str(out),
              "--events", str(events))  # fmt: skip
    assert rc == 1 and "no such init file" in capsys.readouterr().err
    assert out.read_text() == "previous results\n"
    assert events.read_text() == "previous events\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip.avi", "events.jsonl", "track.jsonl"]


def test_an_output_onto_the_input_is_refused(tmp_path, avi, capsys):
    before = avi.read_bytes()
    assert _run(str(avi), "--overlay", str(avi)) == 2
    assert "is the input video" in capsys.readouterr().err
    assert avi.read_bytes() == before


def test_a_complete_run_renames_into_place(tmp_path, avi):
    out = tmp_path / "track.jsonl"
    out.write_text("old\n")
    assert _run(str(avi), "--out", str(out)) == 0
    rows = out.read_text().splitlines()
    assert len(rows) == 60
    assert not [p for p in tmp_path.iterdir() if ".partial-" in p.name]


def test_a_truncated_video_is_reported(tmp_path, avi, capsys):
    cut = tmp_path / "cut.avi"
    data = avi.read_bytes()
    cut.write_bytes(data[: len(data) // 3])
    out = tmp_path / "track.jsonl"
    assert _run(str(cut), "--out", str(out)) == 1
    err = capsys.readouterr().err
    assert "of the 60 frames the file declares" in err and "truncated" in err
    assert 0 < len(out.read_text().splitlines()) < 60

"""The tracker worker's finder in a child process (``fingermouse.doubt.RemoteFinder``)."""

from __future__ import annotations

import logging
import os

import numpy as np
import pytest
from helpers import gone

from fingermouse.autoinit import auto_finder
from fingermouse.doubt import FinderStartError, Question, RemoteFinder
from fingermouse.synth import quick_scene, render_frames

COUNTER = "tests.remote_finders:Counter"


def test_it_answers_as_the_finder_in_this_process_does():
    """The same finder, the same calls in the same order: the same answers,
    the start confirmed by agreeing frames (``take_start``) included."""
    frames = [
        f for f, _ in zip(render_frames(quick_scene("plain", n_frames=5)), range(5), strict=False)
    ]
    local = auto_finder()
    found = 0
    with RemoteFinder() as remote:
        for frame in frames:
            mine, theirs = local(frame), remote(frame)
            assert (mine is None) == (theirs is None)
            if mine is not None:
                found += 1
                np.testing.assert_array_equal(mine.points, theirs.points)
                assert mine.score == theirs.score and mine.flex_sign == theirs.flex_sign
                here, there = local.take_start(mine.points), remote.take_start(theirs.points)
                assert (here is None) == (there is None)
                if here is not None:
                    np.testing.assert_array_equal(here[0], there[0])  # the earlier frame
    assert found >= 3  # (found from the second frame on: two must agree)


def test_methods_are_forwarded_and_errors_reported():
    with RemoteFinder(COUNTER) as finder:
        frame = np.full((4, 4, 3), 10, np.uint8)
        assert finder(frame) == (1, 10.0)
        assert finder(frame) == (2, 10.0)
        finder.reset()
        assert finder(frame) == (1, 10.0)
        assert getattr(finder, "take_start", None) is None  # Counter has none
        with pytest.raises(RuntimeError, match="13 rows"):
            finder(np.zeros((13, 2, 3), np.uint8))
        assert finder(frame) == (3, 10.0)  # the child went on (the failed call counted)


def test_a_killed_child_answers_none_once_then_a_new_one_serves(caplog):
    finder = RemoteFinder(COUNTER)
    frame = np.zeros((2, 2, 3), np.uint8)
    assert finder(frame) == (1, 0.0)
    first = finder._proc
    first.kill()
    first.wait()
    with caplog.at_level(logging.WARNING, logger="fingermouse.doubt"):
        assert finder(frame) is None
    assert "finder process failed" in caplog.text
    assert finder(frame) == (1, 0.0)  # a new child, a new finder
    second = finder._proc
    assert second.pid != first.pid
    finder.close()
    assert gone(second.pid) and finder._proc is None
    finder.close()  # (again: nothing to do)


def test_a_finder_that_cannot_be_made_is_a_clear_error():
    finder = RemoteFinder("tests.remote_finders:broken")
    with pytest.raises(FinderStartError, match="ended before it was ready"):
        finder(np.zeros((2, 2, 3), np.uint8))
    finder.close()


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="SCHED_IDLE is Linux's")
def test_the_doubt_check_is_answered_at_the_lowest_cpu_priority():
    """A :class:`Question` (the doubt check) asks the child at SCHED_IDLE,
    so that the finder never takes a core the tracker wants; the start-up and
    re-finding calls keep the child's normal policy."""
    frame = np.zeros((2, 2, 3), np.uint8)
    with RemoteFinder("tests.remote_finders:Policy") as finder:
        assert finder(frame) == os.SCHED_OTHER
        assert finder.call_in_background(frame) == os.SCHED_IDLE
        question = Question(finder, frame, 3, 0.1, np.zeros((4, 2)), [])
        assert question.answer() == os.SCHED_IDLE
        assert finder(frame) == os.SCHED_OTHER  # (the idle thread's policy stays its own)

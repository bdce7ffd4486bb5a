"""The torso placement drops pursuit fits that are poor and jump (walker.capture.steps)."""

import numpy as np
from numpy.testing import assert_allclose

from walker.capture.steps import _placement, _pursuit_jumps
from walker.detect import Detection
from walker.pursuit import Pursuit


def _track(n=40):
    t = np.arange(n, dtype=float)
    torso = np.stack([20.0 + 1.5 * t, 100.0 + np.sin(t / 3.0)], axis=1)
    ncc = np.full(n, 0.96)
    return t, torso, ncc


def test_poor_fits_that_jump_are_dropped():
    t, torso, ncc = _track()
    true = torso.copy()
    bad = np.arange(10, 16)
    torso[bad, 1] += 12.0  # locked low on spread-leg frames
    ncc[bad] = 0.65
    ncc[25] = 0.7  # poor but in place: kept
    reg = np.ones(t.size, bool)
    jumps = _pursuit_jumps(torso, ncc, reg, np.full(t.size, 80.0))
    assert set(np.flatnonzero(jumps)) == set(bad)
    # a poor jump at the span's ends is not interpolated (nothing to interpolate from)
    ncc2, torso2 = ncc.copy(), torso.copy()
    torso2[-3:, 1] += 12.0
    ncc2[-3:] = 0.6
    assert not _pursuit_jumps(torso2, ncc2, reg, np.full(t.size, 80.0))[-3:].any()
    # through _placement: the dropped frames are interpolated between good ones
    placed = _placed(true[:, 0], torso, ncc, lambda x: (int(x) - 10, 60, 20, 80))
    assert np.abs(placed[bad, 1] - true[bad, 1]).max() < 1.0
    assert_allclose(placed[25], torso[25])


def _placed(xs, torso, ncc, bbox):
    """``_placement`` of detections centred at ``xs`` (boxes ``bbox(x)``) and a
    pursuit that registered ``torso`` with ``ncc`` on every frame."""
    dets = [
        Detection(bbox=bbox(x), mask=np.zeros((1, 1), bool), centroid=(x, 100.0), area=900,
                  motion=1.0)
        for x in xs
    ]  # fmt: skip
    n = len(xs)
    p = Pursuit(
        params=np.zeros((n, 4)), torso=torso, ncc=ncc, status=["tracked"] * n,
        box=(0, 0, 1, 1), centre=(0.0, 0.0), template_index=0, matrices=np.zeros((n, 3, 3)),
    )  # fmt: skip
    return _placement(dets, p, (240, 320))[0]


def test_no_doubt_no_change():
    t, torso, ncc = _track()
    reg = np.ones(t.size, bool)
    assert not _pursuit_jumps(torso, ncc, reg, np.full(t.size, 80.0)).any()
    assert not _pursuit_jumps(torso, ncc, np.zeros(t.size, bool), np.full(t.size, 80.0)).any()


def test_torso_cut_off_by_the_border_is_extrapolated():
    """A walker entering at the left border: the registration followed the part in
    view (torso low and inside); those frames are placed from the frames in view."""
    t, torso, ncc = _track()
    true = torso.copy()
    true[:, 0] = -6.0 + 2.0 * t  # the torso centre enters at frame 3
    torso = true.copy()
    cut = true[:, 0] < 8.0  # within 0.1 of the 80 px height of the border
    torso[cut, 0] = 0.5 * np.maximum(true[cut, 0], 0.0) + 3.0  # held near the border
    torso[cut, 1] += 20.0
    placed = _placed(true[:, 0], torso, ncc, lambda x: (max(int(x) - 24, 0), 60, 48, 80))
    assert cut.sum() >= 5
    assert np.abs(placed[cut, 0] - true[cut, 0]).max() < 0.5
    assert np.abs(placed[cut, 1] - true[cut, 1]).max() < 2.5  # the sway, continued linearly
    far = true[:, 0] >= 12.0  # well inside: as registered
    assert_allclose(placed[far], torso[far])

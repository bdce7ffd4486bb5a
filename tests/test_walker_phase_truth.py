"""Pose 0 of the measured walks is the foot's contact (walker.synth.contact_offset), and the
evaluation's figures over the frames the capture covers (walker.evaluate.span_errors)."""

import numpy as np
import pytest

from walker.body import ANGLE_NAMES
from walker.evaluate import span_errors
from walker.gait import WalkingModel
from walker.gait_events import _raw_events, calibration_offsets
from walker.synth import GAIT_DERIVED, contact_offset, measured_angles, measured_cycle

GAIT = GAIT_DERIVED
needs_gait = pytest.mark.skipif(
    not GAIT.exists(), reason="needs ../shared/data/gait (development data)"
)


def _zeni_heel_strike(table: np.ndarray) -> float:
    """Median pose (cycles, wrapped) of the near heel's furthest forward position."""
    n = 200
    p = np.arange(3 * n) / n
    hs, _ = _raw_events(measured_angles(table, p), np.ones(p.size, bool), float(n), 0.0)
    return float(np.median((hs["near"] / n + 0.5) % 1.0 - 0.5))


@needs_gait
def test_contact_offset_only_for_kinematic_heel_strikes():
    free = WalkingModel.load("schwartz2008_Free")
    want = -calibration_offsets(free)["heel_strike"]
    assert 0.015 < want < 0.045
    for src in ("cmu_02_01", "rajagopal_walk"):  # events: Zeni et al. 2008
        assert contact_offset(src, free, GAIT) == pytest.approx(want)
    for src in ("ktk_walk", "qualisys", "opensim_subject01_markers"):  # contacts
        assert contact_offset(src, free, GAIT) == 0.0


@needs_gait
def test_kinematic_heel_strike_moves_before_pose_zero():
    """CMU's label is the heel's forward extreme; re-based, that extreme comes the
    normative offset before pose 0, as it does on the priors and on the walks
    whose heel strikes are measured contacts."""
    free = WalkingModel.load("schwartz2008_Free")
    d = contact_offset("cmu_02_01", free, GAIT)
    cmu = measured_cycle("cmu_02_01", free, GAIT)
    assert _zeni_heel_strike(cmu) == pytest.approx(-d, abs=0.006)
    # the label itself was the extreme (within a sample of the 101)
    raw = np.roll(cmu[:-1], int(round(100 * d)), axis=0)  # row j: the file at j %
    assert abs(_zeni_heel_strike(np.vstack([raw, raw[:1]]))) < 0.012
    for src in ("ktk_walk", "qualisys", "opensim_subject01_markers"):
        assert -0.045 < _zeni_heel_strike(measured_cycle(src, free, GAIT)) < -0.01


@needs_gait
def test_walks_with_contacts_are_read_as_before():
    """No offset: the table is the file's columns at 0..100 % as they were."""
    wm = WalkingModel.load("cgm23")
    path = GAIT / "ktk_walk_cycle_rightHS.csv"
    lines = path.read_text(encoding="utf-8").splitlines()
    skip = sum(line.startswith("#") for line in lines)
    ts = np.genfromtxt(path, delimiter=",", names=True, skip_header=skip, encoding="utf-8")
    knee = np.interp(np.linspace(0, 100, 101), ts["gait_cycle_percent"], ts["knee_r"])
    table = measured_cycle("ktk_walk", wm, GAIT)
    np.testing.assert_array_equal(table[:, ANGLE_NAMES.index("knee_near")], knee)


def test_span_errors_planted():
    period = 33.0
    u = np.arange(120) / period + 0.2  # true unwrapped pose, frame 0 at pose 0.2
    starts = (np.arange(1, 4) - 0.2) * period  # true anchors 26.4, 59.4, 92.4
    # a capture 0.01 cycles late everywhere, exact events: no period error
    pose = np.mod(u - 0.01, 1.0)
    per, ph = span_errors(starts + 0.33, starts[:-1] + 0.5 * period + 0.33, pose, u, (0, 119))
    assert per == pytest.approx(0.0, abs=1e-9)
    assert ph == pytest.approx(-0.01, abs=1e-9)
    # the first event 3 frames late: the stretch holds 3/33 cycles fewer than counted
    a = starts.copy()
    a[0] += 3.0
    per, _ = span_errors(a, [], pose, u, (0, 119))
    assert per == pytest.approx(100.0 * ((2.0 - 3.0 / period) / 2.0 - 1.0))
    assert np.isnan(span_errors([50.0], [], pose, u, (0, 119))[0])

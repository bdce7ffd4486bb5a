"""The reported pose's origin: pose 0 is the foot's contact for every prior (issue 17).

``cgm23``'s pose 0 lies later after its kinematic heel extreme than the
force-plate contacts of the Schwartz classes; the capture reports the prior's
pose plus :func:`walker.gait.contact_pose_shift`, and the scenes that prior
drives are labelled the same way.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from walker.capture.pipeline import reported_events
from walker.gait import WalkingModel, contact_pose_shift
from walker.gait_events import calibration_offsets
from walker.synth import GAIT_DERIVED, GENERALITY_SCENES, STANDARD_WALKER_SCENES, generate_truth


def circ(x, c):
    d = np.abs((np.asarray(x, dtype=float) - c) % 1.0)
    return np.minimum(d, 1.0 - d)


def test_shift_is_cgm23s_heel_extreme_against_the_force_plate_priors():
    cgm = calibration_offsets(WalkingModel.load("cgm23"))["heel_strike"]
    classes = ("VerySlow", "Slow", "Free", "Fast", "VeryFast")
    plates = [
        calibration_offsets(WalkingModel.load(f"schwartz2008_{c}"))["heel_strike"] for c in classes
    ]
    shift = contact_pose_shift("cgm23")
    assert shift == pytest.approx(np.mean(plates) - cgm)
    assert 0.010 < shift < 0.018  # cgm23's pose 0 comes after the contact
    assert contact_pose_shift(WalkingModel.load("cgm23")) == shift
    for c in classes:
        assert contact_pose_shift(f"schwartz2008_{c}") == 0.0


def test_reported_events_come_shift_times_period_earlier():
    fa, fc, ta, tc = reported_events(np.array([0.3, 33.4]), np.array([16.9]), 0.02, 35.0, 40)
    np.testing.assert_allclose(ta, [0.3 - 0.7, 33.4 - 0.7])
    np.testing.assert_allclose(tc, [16.2])
    assert fa == [0, 33] and fc == [16]  # -0.4 is frame 0
    fa, _, _, _ = reported_events(np.array([0.3, 33.4]), np.array([16.9]), 0.03, 35.0, 40)
    assert fa == [32]  # -0.75 is before the clip
    fa0, fc0, ta0, _ = reported_events(np.array([0.3, 33.4]), np.array([16.9]), 0.0, 35.0, 40)
    assert fa0 == [0, 33] and fc0 == [17] and np.array_equal(ta0, [0.3, 33.4])


def test_cgm23_scene_truth_is_labelled_at_the_contact():
    spec = STANDARD_WALKER_SCENES["static_cam"]
    assert spec.model == "cgm23" and spec.motion == "model"
    truth = generate_truth(spec)
    sc, pose, model_pose = truth.scene, truth.arrays["pose"], truth.arrays["model_pose"]
    shift = contact_pose_shift("cgm23")
    assert sc["pose_shift"] == shift
    assert np.all(circ(model_pose + shift, pose) < 1e-9)
    assert sc["phase"] == pytest.approx(spec.phase + shift)
    # the labelled cycle starts: the prior's pose 1 - shift, i.e. shift x T earlier
    starts = np.asarray(sc["cycle_start_frames"])
    u = np.array([f["pose"] + f["cycle"] for f in truth.frames])
    k = np.arange(spec.n_frames, dtype=float)
    inside = starts[(starts > 0) & (starts < spec.n_frames - 1)]
    assert np.all(circ(np.interp(inside, k, u), 0.0) < 0.02)  # linear between frames
    # the period is the simulated cycles' mean, unchanged by the label
    assert sc["period_frames"] == pytest.approx(np.mean(np.diff(starts)), rel=0.01)
    # the frames rendered are those of the prior's pose (the angles are unchanged)
    want = WalkingModel.load("cgm23").angles(model_pose)
    dep = truth.arrays["angles"] - want
    dep[:, 0] -= spec.direction * truth.arrays["roll_deg"]
    assert np.max(np.abs(dep)) < 6 * spec.posture_sigma_deg * 1.2


def test_other_priors_and_measured_walks_keep_their_labels():
    if not GAIT_DERIVED.is_dir():
        pytest.skip("no ../shared/data/gait")
    spec = replace(STANDARD_WALKER_SCENES["static_cam"], model="schwartz2008_Free", n_frames=60)
    truth = generate_truth(spec)
    assert truth.scene["pose_shift"] == 0.0
    assert np.array_equal(truth.arrays["pose"], truth.arrays["model_pose"])
    assert truth.scene["phase"] == pytest.approx(spec.phase)
    measured = next(s for s in GENERALITY_SCENES.values() if s.motion.startswith("measured:"))
    truth = generate_truth(replace(measured, n_frames=60, model="cgm23"))
    assert truth.scene["pose_shift"] == 0.0  # measured walks are read from the contact on
    assert np.array_equal(truth.arrays["pose"], truth.arrays["model_pose"])

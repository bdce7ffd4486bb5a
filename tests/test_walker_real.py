"""walker eval --real: the comparison with a MediaPipe Pose reference (walker.evaluate_real)."""

import json

import helpers
import numpy as np
import pytest

from walker.body import ANGLE_NAMES
from walker.cli import main
from walker.evaluate_real import (
    REAL_REFERENCE,
    REFERENCE_FRAMES,
    continuous_labels,
    evaluate_real,
    in_view_frames,
    load_reference,
    reference_angles,
    reference_period,
)

REAL_CLIP = helpers.SHARED_DATA / "footage" / "walker" / "sports2d_demo" / "demo.mp4"


def _landmarks(n: int, period: float, rng: np.random.Generator) -> np.ndarray:
    """A side-view walker walking left (direction -1): hips fixed, legs swinging."""
    lm = np.zeros((n, 33, 3))
    lm[..., 2] = 1.0
    t = np.arange(n)
    swing = 25.0 * np.sin(2 * np.pi * t / period)
    for i, sign in ((0, 1.0), (1, -1.0)):  # left, right
        th = np.radians(sign * swing)
        lm[:, 23 + i, :2] = (500.0, 500.0)
        lm[:, 11 + i, :2] = (500.0, 300.0)
        knee = np.stack([500.0 - 100 * np.sin(th), 500.0 + 100 * np.cos(th)], axis=1)
        lm[:, 25 + i, :2] = knee
        lm[:, 27 + i, :2] = knee + np.stack([-100 * np.sin(th), 100 * np.cos(th)], axis=1)
    lm[..., :2] += rng.normal(0, 1.0, lm[..., :2].shape)
    return lm


def test_reference_period_and_angles():
    lm = _landmarks(230, 36.0, np.random.default_rng(0))
    per = reference_period(lm)
    for v in per.values():
        assert abs(v - 36.0) < 0.5
    ang = reference_angles(lm, -1)
    t = np.arange(230)
    want = 25.0 * np.sin(2 * np.pi * t / 36.0)
    assert np.sqrt(np.mean((ang["thigh_left"] - want) ** 2)) < 1.5
    assert np.abs(ang["knee_left"]).mean() < 1.5  # straight legs
    assert np.abs(ang["trunk"]).mean() < 1.0


def test_evaluate_real_on_a_perfect_capture():
    lm = _landmarks(230, 36.0, np.random.default_rng(1))
    ref = reference_angles(lm, -1)
    angles = {n: [0.0] * 230 for n in ANGLE_NAMES}
    angles["hip_near"] = list(ref["thigh_left"])
    angles["hip_far"] = list(ref["thigh_right"])
    angles["knee_near"] = list(ref["knee_left"])
    angles["knee_far"] = list(ref["knee_right"])
    meta = {
        "direction": -1,
        "period_frames": 36.0,
        "recognition": {"period_frames": 36.5},
        "angles_deg": angles,
        "recognition_angles_deg": angles,
    }
    res = evaluate_real(meta, lm)
    assert res["near_leg_is_mediapipe"] == "left"
    # (these landmarks' two legs coincide where they cross: the relabelling cannot tell there)
    assert set(res["checks"]["tracking_clean"]) == {
        f"{j}_{s}" for j in ("knee", "thigh", "hip") for s in ("near", "far")
    }
    assert res["joints"]["tracking"]["thigh_near"]["rmse_deg"] < 1.0
    assert "not the truth" in res["reference"]
    lo, hi = res["period_error_pct_range"]
    assert -2 < lo <= hi < 2


def test_continuous_labels_undo_a_left_right_swap():
    """Two frames whose leg labels are swapped (as MediaPipe does where the legs cross)
    are relabelled; the others are left alone."""
    lm = _landmarks(230, 36.0, np.random.default_rng(2))
    lm[:, [24, 26, 28, 30, 32], 0] += 40.0  # the far leg's landmarks beside the near one's
    bad = lm.copy()
    left, right = [23, 25, 27, 29, 31], [24, 26, 28, 30, 32]
    for t in (80, 81):
        bad[t, left], bad[t, right] = lm[t, right], lm[t, left]
    fixed, swapped = continuous_labels(bad)
    assert swapped == [80, 81]
    assert np.allclose(fixed, lm)
    assert continuous_labels(lm)[1] == []


def test_in_view_frames_leave_out_a_walker_leaving_the_frame():
    n = 230
    x = np.linspace(1500.0, -300.0, n)  # walking left out of a 1600 px wide frame
    meta = {"torso": np.stack([x, np.full(n, 500.0)], 1).tolist(), "body_height_px": [400.0] * n}
    meta["width"] = 1600
    t = in_view_frames(meta, (46, 200))
    assert t[0] == 46 and np.all(x[t] >= 160.0) and np.all(x[t] + 160.0 <= 1600.0)
    assert t[-1] == int(np.flatnonzero(x >= 160.0)[-1])
    assert in_view_frames({}, (46, 200)).size == 155  # no placement: every frame


@pytest.mark.skipif(not REAL_REFERENCE.exists(), reason="no MediaPipe reference file")
def test_reference_file_covers_the_walker():
    lm = load_reference()
    lo, hi = REFERENCE_FRAMES
    assert np.isfinite(lm[lo : hi + 1, 27, 0]).mean() > 0.95
    per = reference_period(lm)
    assert all(34.0 < v < 38.5 for v in per.values())


def test_eval_real_skips_without_clip(tmp_path, capsys, monkeypatch):
    import walker.evaluate_real as er

    monkeypatch.setattr(er, "REAL_CLIP", tmp_path / "absent.mp4")
    assert main(["eval", "--real"]) == 0
    out = capsys.readouterr().out
    assert "skipped" in out


@pytest.mark.slow
@pytest.mark.skipif(not REAL_CLIP.exists(), reason=f"real clip not available ({REAL_CLIP})")
def test_eval_real_period_within_2pct(tmp_path, capsys):
    """The whole capture of the real clip (about 30 s): period within 2 % of MediaPipe's
    on the frames where the walker is in view. Over frames 46-200 MediaPipe's own
    estimators give 35.60-36.15 frames, counting events where she leaves the view (its
    last zero crossing 12.7 frames after the one before); on the frames in view
    36.63-37.24. Session 17's period (36.70, fused with the recognised line's) is
    -1.5 to +0.2 % of the latter and +1.5 to +3.1 % of the former; session 16's 36.18
    was -2.9 to -1.2 % and +0.1 to +1.6 % (docs/benchmarks.md, session 17)."""
    out = tmp_path / "res.json"
    assert main(["eval", "--real", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    lo, hi = res["checks"]["period_error_pct_range_in_view"]
    assert -2.0 < lo and hi < 2.0

"""Gait events and figures (walker.gait_events, walker.gait_plot, walker.gait_bench)."""

from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from walker.body import ANGLE_NAMES
from walker.gait import WalkingModel, pose_from_durations
from walker.gait_bench import score_events, truth_cadence, truth_events
from walker.gait_events import (
    CYCLE_SAMPLES,
    GaitEvents,
    NormativeBand,
    calibration_offsets,
    cycle_curves,
    detect_events,
    deviation_scores,
    estimate_period,
    gait_figures,
    match_speed_class,
    step_lengths,
    stride_table,
)
from walker.gait_plot import plot_gait_cycles
from walker.synth import STANDARD_WALKER_SCENES, generate_truth

GAIT = Path(__file__).resolve().parents[2] / "shared" / "data" / "gait" / "derived"


def model_walk(name: str, period: float, n: int, phase: float = 0.0):
    """The model's mean cycle played at a constant period: exact events are known."""
    model = WalkingModel.load(name)
    pose = (phase + np.arange(n) / period) % 1.0
    return model, model.angles(pose)


def exact_events(model, period, n, phase=0.0):
    k = np.arange(-2, int(n / period) + 3)
    hs_near = (k - phase) * period
    fo = model.meta["events"]["foot_off"]
    return {
        "heel_strike": {"near": hs_near, "far": hs_near + 0.5 * period},
        "toe_off": {"near": hs_near + fo * period, "far": hs_near + ((fo - 0.5) % 1) * period},
    }


def inside(t, n, margin=3.0):
    return t[(t >= margin) & (t <= n - 1 - margin)]


@pytest.mark.parametrize("name", ["schwartz2008_Slow", "schwartz2008_Free", "schwartz2008_Fast"])
def test_calibrated_events_on_the_normative_cycle_are_exact(name):
    period, n = 33.0, 200
    model, ang = model_walk(name, period, n, phase=0.3)
    ev = detect_events(ang, None, period, calibration=calibration_offsets(model))
    truth = exact_events(model, period, n, phase=0.3)
    for kind in ("heel_strike", "toe_off"):
        for side in ("near", "far"):
            t = inside(truth[kind][side], n)
            est = getattr(ev, kind)[side]
            err = np.array([est[np.argmin(np.abs(est - x))] - x for x in t])
            assert t.size >= 5
            assert np.abs(err).max() < 0.15, (kind, side, err)


def test_raw_kinematic_events_lead_heel_strike_and_lag_toe_off():
    """Zeni's rule without calibration: heel strike a little early, toe off a little late."""
    model = WalkingModel.load("schwartz2008_Free")
    cal = calibration_offsets(model)
    assert -0.05 < cal["heel_strike"] < 0.0
    assert 0.0 < cal["toe_off"] < 0.06
    assert cal["toe_off_reference"] == pytest.approx(0.59)


def test_events_move_with_a_planted_time_shift():
    period, n = 30.0, 180
    model, a0 = model_walk("cgm23", period, n, phase=0.0)
    _, a1 = model_walk("cgm23", period, n, phase=-7.3 / period)  # 7.3 frames later
    e0 = detect_events(a0, None, period)
    e1 = detect_events(a1, None, period)
    for side in ("near", "far"):
        h0 = e0.heel_strike[side]
        h1 = e1.heel_strike[side]
        d = np.array([h1[np.argmin(np.abs(h1 - (x + 7.3)))] - x for x in h0[h0 < n - 12]])
        assert_allclose(d, 7.3, atol=0.1)


def test_no_events_where_frames_are_invalid():
    period, n = 32.0, 200
    _, ang = model_walk("schwartz2008_Free", period, n)
    valid = np.ones(n, bool)
    valid[80:130] = False
    ev = detect_events(ang, valid, period)
    for side in ("near", "far"):
        for t in (ev.heel_strike[side], ev.toe_off[side]):
            assert not np.any((t > 79) & (t < 131))
            assert np.any(t < 79) and np.any(t > 131)


def test_a_frame_or_two_without_evidence_does_not_lose_events():
    period, n = 32.0, 200
    _, ang = model_walk("schwartz2008_Free", period, n)
    full = detect_events(ang, None, period)
    valid = np.ones(n, bool)
    valid[[60, 101, 102, 140]] = False  # bridged frames, as a capture's filled_frames
    gappy = detect_events(ang, valid, period)
    for side in ("near", "far"):
        assert_allclose(gappy.heel_strike[side], full.heel_strike[side])
        assert_allclose(gappy.toe_off[side], full.toe_off[side])


def test_period_estimated_when_not_given():
    _, ang = model_walk("cgm23", 31.0, 240)
    ev = detect_events(ang)
    assert ev.period_frames == pytest.approx(31.0, abs=0.3)
    x = np.sin(2 * np.pi * np.arange(300) / 27.5)
    assert estimate_period(x) == pytest.approx(27.5, abs=0.2)


def test_stride_table_percentages():
    ev = GaitEvents(
        heel_strike={"near": np.array([10.0, 40.0, 70.0]), "far": np.array([25.0, 55.0])},
        toe_off={"near": np.array([28.0, 58.0]), "far": np.array([13.0, 43.0])},
        period_frames=30.0,
    )
    strides = stride_table(ev, fps=30.0)
    near = [s for s in strides if s.side == "near"]
    assert len(near) == 2 and len([s for s in strides if s.side == "far"]) == 1
    s = near[0]
    assert s.seconds == pytest.approx(1.0)
    assert s.cadence == pytest.approx(120.0)
    assert s.stance_pct == pytest.approx(60.0)
    assert s.swing_pct == pytest.approx(40.0)
    assert s.opposite_foot_off_pct == pytest.approx(10.0)
    assert s.opposite_foot_contact_pct == pytest.approx(50.0)
    assert s.double_support_pct == pytest.approx(20.0)


def test_cycle_curves_resample_each_stride():
    n, period = 200, 40.0
    t = np.arange(n, dtype=float)
    ang = np.zeros((n, len(ANGLE_NAMES)))
    ang[:, ANGLE_NAMES.index("knee_near")] = 30 + 20 * np.cos(2 * np.pi * (t - 10) / period)
    ev = GaitEvents(
        heel_strike={"near": 10 + period * np.arange(4), "far": 30 + period * np.arange(4)},
        toe_off={"near": np.zeros(0), "far": np.zeros(0)},
        period_frames=period,
    )
    curves = cycle_curves(ang, stride_table(ev, 30.0))
    knee = curves["near"]["knee"]
    assert knee.shape == (3, CYCLE_SAMPLES)
    u = np.linspace(0, 1, CYCLE_SAMPLES)
    assert_allclose(knee, np.broadcast_to(30 + 20 * np.cos(2 * np.pi * u), knee.shape), atol=0.2)


def test_deviation_scores_are_rms_differences():
    u = np.linspace(0, 1, CYCLE_SAMPLES)
    band = NormativeBand(10 * np.sin(2 * np.pi * u), np.full(CYCLE_SAMPLES, 5.0), "test")
    same = {"near": {"knee": np.stack([band.mean, band.mean])}}
    assert deviation_scores(same, {"knee": band})["near"]["knee"]["gvs_deg"] == pytest.approx(0.0)
    shifted = {"near": {"knee": np.stack([band.mean + 2.0, band.mean + 4.0])}}
    d = deviation_scores(shifted, {"knee": band})["near"]["knee"]
    assert d["gvs_deg"] == pytest.approx(3.0)
    assert d["z_rms"] == pytest.approx(0.6)
    assert d["mean_offset_deg"] == pytest.approx(3.0)


def test_speed_class_matching():
    # Free class means: f* 0.565, SL* 0.76 -> v* 0.429; leg 0.53 * 1.70 m
    leg = 0.53 * 1.70
    cad = 0.5648 * np.sqrt(9.81 / leg) * 60
    assert match_speed_class(cad, 0.7596)["class"] == "Free"
    assert match_speed_class(cad)["matched_on"] == "dimensionless_cadence"
    assert match_speed_class(cad * 0.6)["class"] == "VerySlow"
    assert match_speed_class(cad, 0.92 * 1.2)["class"] == "Fast"  # v* 0.62 rounds to Fast


def test_step_lengths_from_a_known_travel():
    n = 100
    torso = np.c_[2.0 * np.arange(n), np.full(n, 50.0)]
    ev = GaitEvents(
        heel_strike={"near": np.array([10.0, 42.0, 74.0]), "far": np.array([26.0, 58.0, 90.0])},
        toe_off={"near": np.zeros(0), "far": np.zeros(0)},
        period_frames=32.0,
    )
    sl = step_lengths(ev, torso, np.full(n, 100.0), direction=1)
    assert sl.size == 5
    assert_allclose(sl, 32.0 / 53.0)
    # a camera that doubles the image keeps the dimensionless step length
    h = np.tile(np.diag([2.0, 2.0, 1.0]), (n, 1, 1))
    assert_allclose(step_lengths(ev, torso, np.full(n, 100.0), 1, h), 32.0 / 53.0)
    assert_allclose(step_lengths(ev, -torso, np.full(n, 100.0), -1), 32.0 / 53.0)


@pytest.mark.parametrize("scene", ["slow_walker", "fast_walker_noisy", "static_cam"])
def test_events_from_the_true_angles_of_synthetic_scenes(scene):
    spec = STANDARD_WALKER_SCENES[scene]
    truth = generate_truth(spec)
    sc = dict(truth.scene)
    fig = gait_figures(truth.arrays["angles"], spec.fps, None, sc["period_frames"])
    tev = truth_events(sc)
    margin = 0.15 * sc["period_frames"]
    for kind, per_side in tev.items():
        for side in ("near", "far"):
            s = score_events(getattr(fig.events, kind)[side], per_side[side], spec.n_frames, margin)
            assert s["truth"] >= 3
            assert s["found"] == s["truth"] and s["spurious"] == 0, (kind, side, s)
            # toe offs are not calibrated (CALIBRATE_TOE_OFF): on a walker that walks the
            # Schwartz mean cycle they keep its offset of up to 0.04 cycle (about 1.3 frames)
            limit = 1.0 if kind == "heel_strike" else 2.0
            assert s["max_abs_error"] <= limit, (kind, side, s)
    t_all, _ = fig.events.all_heel_strikes()
    cad_truth = truth_cadence(
        tev["heel_strike"], t_all[0], t_all[-1], spec.fps, sc["period_frames"]
    )
    assert abs(fig.cadence_steps_per_min - cad_truth) < 1.0
    assert fig.speed["class"] == {"slow_walker": "Slow", "fast_walker_noisy": "Fast"}.get(
        scene, "Free"
    )


def test_gait_figures_summary_and_plot(tmp_path):
    period, n = 33.0, 200
    model, ang = model_walk("schwartz2008_Free", period, n)
    fig = gait_figures(
        ang,
        30.0,
        None,
        period,
        calibration_model="schwartz2008_Free",
        normative_model="schwartz2008_Free",
        calibrate_toe_off=True,
    )
    s = fig.summary
    # by default the toe offs are raw: the mean cycle's own toe-off offset (0.035 cycle)
    raw = gait_figures(ang, 30.0, None, period, calibration_model="schwartz2008_Free")
    d_to = calibration_offsets(model)["toe_off"]
    assert raw.summary["all"]["stance_pct"]["mean"] == pytest.approx(59.0 + 100 * d_to, abs=0.5)
    assert "toe offs raw" in raw.summary["event_method"]
    assert s["cadence_steps_per_min"] == pytest.approx(120 * 30 / period, rel=1e-3)
    assert s["all"]["stance_pct"]["mean"] == pytest.approx(59.0, abs=0.5)
    assert s["all"]["swing_pct"]["mean"] == pytest.approx(41.0, abs=0.5)
    # the model's legs are the same curve half a cycle apart: 2 x (59 - 50) %
    assert s["all"]["double_support_pct"]["mean"] == pytest.approx(18.0, abs=1.0)
    # the walker walks the normative mean: every deviation is (almost) zero
    for side in ("near", "far"):
        for joint in ("hip", "knee", "ankle", "torso"):
            assert fig.deviation[side][joint]["gvs_deg"] < 0.6
    img = plot_gait_cycles(fig, tmp_path / "cycles.png", size=(900, 600))
    assert img.shape == (600, 900, 3)
    assert (tmp_path / "cycles.png").stat().st_size > 10_000
    assert (img < 250).any(axis=2).mean() > 0.05  # something is drawn


def _read_derived(path):
    lines = path.read_text(encoding="utf-8").splitlines()
    skip = sum(line.startswith("#") for line in lines)
    return np.genfromtxt(
        path, delimiter=",", names=True, skip_header=skip, dtype=None, encoding="utf-8"
    )


@pytest.mark.skipif(not GAIT.exists(), reason="needs ../shared/data/gait (development data)")
def test_events_against_force_plates_on_real_treadmill_walking():
    """OpenSim subject01: 11 + 11 strides, heel strikes and toe offs from force plates (60 Hz)."""
    ts = _read_derived(GAIT / "opensim_subject01_markers_timeseries.csv")
    st = _read_derived(GAIT / "opensim_subject01_markers_strides.csv")
    ang = np.zeros((ts.size, len(ANGLE_NAMES)))
    ang[:, 0] = ts["trunk_tilt"]
    for side, s in (("near", "r"), ("far", "l")):
        ang[:, ANGLE_NAMES.index(f"hip_{side}")] = ts[f"thigh_abs_{s}"] + ts["trunk_tilt"]
        for j in ("knee", "ankle", "shoulder", "elbow"):
            ang[:, ANGLE_NAMES.index(f"{j}_{side}")] = ts[f"{j}_{s}"]
    step = 2  # 30 fps
    fig = gait_figures(ang[::step], 30.0, None, 73.6 / step)  # calibrated on the speed class
    for side, s in (("near", "right"), ("far", "left")):
        rows = st[st["side"] == s]
        hs = rows["hs_frame"] / step
        to = (rows["hs_frame"] + rows["stance_pct"] / 100 * rows["stride_frames"]) / step
        for est, tru in ((fig.events.heel_strike[side], hs), (fig.events.toe_off[side], to)):
            err = np.array([est[np.argmin(np.abs(est - t))] - t for t in tru])
            assert np.abs(err).max() <= 2.0, (side, err)
    assert fig.cadence_steps_per_min == pytest.approx(97.9, abs=1.0)


def test_pose_from_durations_truth_helper_consistency():
    """truth_events follows the scene's cycle starts (pose 0 near, 0.5 far)."""
    track = pose_from_durations([30.0, 32.0, 31.0, 30.0], 100, phase=0.25)
    scene = {
        "cycle_start_frames": list(track.cycle_starts),
        "cycle_durations_frames": list(track.durations),
        "walker": {"model": "schwartz2008_Free"},
    }
    ev = truth_events(scene)
    starts = np.asarray(track.cycle_starts[:-1])
    assert_allclose(ev["heel_strike"]["near"], starts)
    assert_allclose(ev["heel_strike"]["far"] - starts, 0.5 * track.durations)
    assert_allclose(ev["toe_off"]["near"] - starts, 0.59 * track.durations)


def test_normative_band_has_the_per_sample_sd_of_the_study():
    from walker.gait_events import normative_bands

    bands = normative_bands(WalkingModel.load("schwartz2008_Free"))
    # Schwartz 2008, Free: ankle SD 5.5613 at 0 %, 5.1812 at 2 %; knee 5.6551 at 0 %
    assert bands["ankle"].sd[0] == pytest.approx(5.5613, abs=1e-3)
    assert bands["ankle"].sd[2] == pytest.approx(5.1812, abs=1e-3)
    assert bands["ankle"].sd[1] == pytest.approx((5.5613 + 5.1812) / 2, abs=1e-3)
    assert bands["knee"].sd[0] == pytest.approx(5.6551, abs=1e-3)
    assert np.ptp(bands["ankle"].sd) > 4.0  # 3.7 to 9.5 degrees over the cycle
    assert "cgm23 SD" in bands["shoulder"].source  # the arms are CGM2.3 curves


@pytest.mark.skipif(not GAIT.exists(), reason="needs ../shared/data/gait (development data)")
def test_shipped_normative_sd_is_what_the_tool_builds():
    import json
    import sys

    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root))
    from tools.build_normative_sd import build

    shipped = json.loads((root / "walker/data/normative_sd.json").read_text(encoding="utf-8"))
    assert shipped == json.loads(json.dumps(build(GAIT.parent)))


@pytest.mark.skipif(not GAIT.exists(), reason="needs ../shared/data/gait (development data)")
def test_events_of_a_measured_walker_who_turns():
    """room_turn: a walker driven by a measured cycle (ktk_walk) turns round at frame 130.

    Truth from the walk's own events (measured_event_fractions); events within the
    turn margin are left out; the rest within 2 frames, cadence within 1 step/min."""
    from walker.gait_bench import _drop_turns, measured_event_fractions
    from walker.synth import GENERALITY_SCENES

    fr = measured_event_fractions("ktk_walk")
    assert fr["toe_off_near"] == pytest.approx(0.648, abs=1e-3)  # its right stance, 64.8 %
    assert 0.45 < fr["heel_strike_far"] < 0.55 and 0.05 < fr["toe_off_far"] < 0.25
    spec = GENERALITY_SCENES["room_turn"]
    truth = generate_truth(spec)
    sc = dict(truth.scene)
    period = sc["period_frames"]
    passes = [(int(q["start"]), int(q["end"])) for q in sc["passes"]]
    assert len(passes) == 2
    valid = np.ones(spec.n_frames, bool)
    valid[int(130 - 0.25 * period) : int(130 + 0.25 * period) + 1] = False
    fig = gait_figures(truth.arrays["angles"], spec.fps, valid, period)
    tev = _drop_turns(truth_events(sc), passes, 0.4 * period)
    for kind, per_side in tev.items():
        for side in ("near", "far"):
            s = score_events(
                getattr(fig.events, kind)[side], per_side[side], spec.n_frames, 0.15 * period
            )
            assert s["truth"] >= 4
            assert s["found"] == s["truth"], (kind, side, s)
            assert s["max_abs_error"] <= 2.0, (kind, side, s)
    t_all, _ = fig.events.all_heel_strikes()
    cad_truth = truth_cadence(tev["heel_strike"], t_all[0], t_all[-1], spec.fps, period)
    assert abs(fig.cadence_steps_per_min - cad_truth) < 1.0


def test_cadence_runs_split_at_a_turn():
    # two passes of heel strikes 16 frames apart (112.5 steps/min at 30 fps) with a
    # turn of 47.5 frames between them: under 1.5 periods, so without the turn
    # the gap counts as 3 steps (48 frames) and biases the slope
    from walker.gait_events import cadence_from_heel_strikes

    first = 10.0 + 16.0 * np.arange(7)
    second = first[-1] + 47.5 + 16.0 * np.arange(7)
    t = np.r_[first, second]
    leg = np.arange(t.size) % 2
    joined, _ = cadence_from_heel_strikes(t, leg, 30.0, 32.0)
    assert abs(joined - 112.5) > 0.05
    split, steps = cadence_from_heel_strikes(t, leg, 30.0, 32.0, breaks=[first[-1] + 20.0])
    assert split == pytest.approx(112.5, abs=1e-9)
    assert steps == 12
    # a break outside the events changes nothing
    same, _ = cadence_from_heel_strikes(t, leg, 30.0, 32.0, breaks=[500.0])
    assert same == joined

"""Exports (walker.exports): CSV read by numpy, OpenSim .mot against its documented header."""

from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from walker.body import ANGLE_NAMES
from walker.exports import (
    opensim_coordinates,
    read_mot,
    write_angles_csv,
    write_exports,
    write_mot,
)
from walker.gait import WalkingModel
from walker.gait_events import CYCLE_SAMPLES, gait_figures

OPENSIM_IK = (
    Path(__file__).resolve().parents[2]
    / "shared/data/gait/raw/opensim_models/gait2392_subject01_walk1_ik.mot"
)


@pytest.fixture(scope="module")
def walk():
    period, n = 32.0, 160
    model = WalkingModel.load("schwartz2008_Free")
    pose = (0.2 + np.arange(n) / period) % 1.0
    angles = model.angles(pose)
    fig = gait_figures(angles, 30.0, None, period, calibration_model="schwartz2008_Free")
    return angles, pose, fig


def test_angles_csv_loads_with_numpy(tmp_path, walk):
    angles, pose, _ = walk
    valid = np.ones(len(pose), bool)
    valid[:5] = False
    p = write_angles_csv(tmp_path / "angles.csv", angles, 30.0, valid=valid, pose=pose)
    t = np.genfromtxt(p, delimiter=",", names=True)
    assert t.dtype.names == ("frame", "time_s", "valid", "pose", *ANGLE_NAMES)
    assert t.size == len(pose)
    assert_allclose(t["frame"], np.arange(len(pose)))
    assert_allclose(t["time_s"], np.arange(len(pose)) / 30.0, atol=1e-6)
    assert_allclose(t["valid"], valid.astype(float))
    assert_allclose(t["pose"], pose, atol=1e-5)
    for j, name in enumerate(ANGLE_NAMES):
        assert_allclose(t[name], angles[:, j], rtol=1e-5, atol=1e-4)


def test_opensim_mapping_and_signs():
    a = np.zeros((1, len(ANGLE_NAMES)))
    values = {
        "torso": 5.0,
        "hip_near": 20.0,
        "hip_far": -10.0,
        "knee_near": 30.0,
        "knee_far": 60.0,
        "ankle_near": 4.0,
        "ankle_far": -8.0,
        "shoulder_near": 12.0,
        "elbow_far": 40.0,
    }
    for k, v in values.items():
        a[0, ANGLE_NAMES.index(k)] = v
    names, vals = opensim_coordinates(a, near_side="r")
    got = dict(zip(names, vals[0], strict=True))
    assert got["pelvis_tilt"] == -5.0  # forward lean = anterior = negative in gait2392
    assert got["lumbar_extension"] == 0.0
    assert got["hip_flexion_r"] == 20.0 and got["hip_flexion_l"] == -10.0
    assert got["knee_angle_r"] == -30.0 and got["knee_angle_l"] == -60.0
    assert got["ankle_angle_r"] == 4.0 and got["ankle_angle_l"] == -8.0
    assert got["arm_flex_r"] == 12.0 and got["elbow_flex_l"] == 40.0
    names_l, vals_l = opensim_coordinates(a, near_side="l")
    got_l = dict(zip(names_l, vals_l[0], strict=True))
    assert got_l["hip_flexion_l"] == 20.0 and got_l["knee_angle_r"] == -60.0
    with pytest.raises(ValueError):
        opensim_coordinates(a, near_side="x")


def check_documented_header(path: Path) -> tuple[list[str], list[str]]:
    """OpenSim Storage v1: name, version=1, nRows, nColumns, inDegrees, ..., endheader, labels."""
    lines = path.read_text(encoding="utf-8").splitlines()
    end = lines.index("endheader")
    head = lines[:end]
    assert head[0].strip() and "=" not in head[0]  # the name
    keys = dict(line.split("=", 1) for line in head[1:] if "=" in line)
    assert keys["version"] == "1"
    assert keys["inDegrees"] == "yes"
    labels = lines[end + 1].split("\t")
    assert labels[0] == "time"
    rows = [line for line in lines[end + 2 :] if line.strip()]
    assert int(keys["nRows"]) == len(rows)
    assert int(keys["nColumns"]) == len(labels)
    assert all(len(r.split("\t")) == len(labels) for r in rows)
    return labels, rows


def test_mot_header_follows_the_documented_format(tmp_path, walk):
    angles, _, _ = walk
    names, vals = opensim_coordinates(angles)
    t = np.arange(len(angles)) / 30.0
    p = write_mot(tmp_path / "a.mot", t, names, vals, notes=["", "made by a test", ""])
    labels, rows = check_documented_header(p)
    assert labels[1:] == names
    header, cols, data = read_mot(p)
    assert header["name"] == "walker capture" and header["nRows"] == str(len(t))
    assert cols == labels
    assert_allclose(data[:, 0], t, atol=1e-6)
    assert_allclose(data[:, 1:], vals, atol=1e-5)
    assert np.all(np.diff(data[:, 0]) > 0)


def test_mot_rejects_nan_and_bad_header_lines(tmp_path):
    with pytest.raises(ValueError):
        write_mot(tmp_path / "x.mot", [0.0, 0.1], ["a"], [[1.0], [np.nan]])
    with pytest.raises(ValueError):
        write_mot(tmp_path / "x.mot", [0.0], ["a"], [[1.0]], notes=["endheader"])


@pytest.mark.skipif(not OPENSIM_IK.exists(), reason="needs ../shared/data (an OpenSim IK file)")
def test_reader_and_header_check_accept_a_file_written_by_opensim():
    """The same checks pass on OpenSim's own IK output (gait2392 subject01)."""
    labels, _ = check_documented_header(OPENSIM_IK)
    header, cols, data = read_mot(OPENSIM_IK)
    assert header["name"] == "Coordinates"
    assert "knee_angle_r" in cols and data.shape == (211, 24)
    # our column names are OpenSim's gait2392 coordinate names
    names, _ = opensim_coordinates(np.zeros((1, len(ANGLE_NAMES))))
    legs = [n for n in names if not n.startswith(("arm_", "elbow_"))]
    assert set(legs) <= set(labels)


def test_write_exports_all_files_load(tmp_path, walk):
    angles, pose, fig = walk
    files = write_exports(tmp_path, angles, 30.0, fig, pose=pose, span=(10, 149), source="test.mp4")
    assert set(files) == {
        "angles_csv",
        "angles_mot",
        "gait_events_csv",
        "gait_strides_csv",
        "gait_cycles_csv",
    }
    labels, rows = check_documented_header(files["angles_mot"])
    assert len(rows) == 140
    _, _, data = read_mot(files["angles_mot"])
    assert data[0, 0] == pytest.approx(10 / 30.0, abs=1e-6)

    strides = np.genfromtxt(
        files["gait_strides_csv"], delimiter=",", names=True, dtype=None, encoding="utf-8"
    )
    assert strides.size == len(fig.strides) >= 6
    assert set(strides["side"]) == {"near", "far"}
    assert_allclose(strides["stance_pct"], [s.stance_pct for s in fig.strides], rtol=1e-5)
    assert_allclose(strides["cadence_steps_per_min"], 120 * 30 / 32.0, rtol=0.02)

    events = np.genfromtxt(
        files["gait_events_csv"], delimiter=",", names=True, dtype=None, encoding="utf-8"
    )
    assert set(events["event"]) == {"heel_strike", "toe_off"}
    assert np.all(np.diff(events["frame"]) >= 0)
    n_events = sum(
        fig.events.heel_strike[s].size + fig.events.toe_off[s].size for s in ("near", "far")
    )
    assert events.size == n_events

    cycles = np.genfromtxt(files["gait_cycles_csv"], delimiter=",", names=True)
    assert cycles.size == CYCLE_SAMPLES
    assert_allclose(cycles["percent"], np.linspace(0, 100, CYCLE_SAMPLES))
    m, sd = fig.curve_stats("near", "knee")
    assert_allclose(cycles["knee_near_mean"], m, rtol=1e-5, atol=1e-4)
    assert_allclose(cycles["knee_norm_mean"], fig.normative["knee"].mean, rtol=1e-5, atol=1e-4)
    assert np.all(cycles["knee_norm_sd"] > 0)


def _meta(angles, fps=30.0, period=32.0, model="schwartz2008_Free"):
    n = len(angles)
    return {
        "frames": n,
        "fps": fps,
        "period_frames": period,
        "angles_deg": {a: angles[:, j].tolist() for j, a in enumerate(ANGLE_NAMES)},
        "walker_detected": [True] * n,
        "walker_span": [0, n - 1],
        "torso": [[2.0 * i, 100.0] for i in range(n)],
        "body_height_px": [100.0] * n,
        "direction": 1,
        "homographies": [np.eye(3).tolist()] * n,
        "model": model,
        "pose": [0.0] * n,
        "source": "test",
    }


def test_capture_outputs_from_meta(tmp_path, walk):
    import json

    from walker.exports import write_capture_outputs

    angles, _, _ = walk
    files, gait = write_capture_outputs(tmp_path, _meta(angles))
    assert set(files) == {
        "angles_csv",
        "angles_mot",
        "gait_events_csv",
        "gait_strides_csv",
        "gait_cycles_csv",
        "gait_cycles_plot",
        "gait_passes_csv",
        "gait_cycles_by_pass_csv",
    }
    assert all(p.exists() for p in files.values())
    text = json.dumps(gait, allow_nan=False)  # meta.json is written without NaN
    assert gait["cadence_steps_per_min"] == pytest.approx(112.5, abs=0.5)
    assert gait["all"]["stance_pct"]["n"] >= 6 and "deviation" in text


def test_capture_outputs_without_a_single_stride(tmp_path):
    """A walker standing still: no events, every figure null, every file still written."""
    import json

    from walker.exports import write_capture_outputs

    files, gait = write_capture_outputs(tmp_path, _meta(np.zeros((20, len(ANGLE_NAMES)))))
    json.dumps(gait, allow_nan=False)
    assert gait["strides"] == 0 and gait["cadence_steps_per_min"] is None
    assert np.genfromtxt(files["angles_csv"], delimiter=",", names=True).size == 20


def test_cli_rewrites_a_capture_and_lists_the_exports(tmp_path, walk, capsys):
    import json

    from walker.exports import main

    angles, _, _ = walk
    (tmp_path / "meta.json").write_text(json.dumps(_meta(angles)), encoding="utf-8")
    assert main([str(tmp_path), "--near-side", "l"]) == 0
    meta = json.loads((tmp_path / "meta.json").read_text(encoding="utf-8"))
    assert meta["exports"]["angles_mot"] == "angles.mot"
    assert meta["files"]["gait_cycles_plot"] == "gait_cycles.png"
    assert meta["gait"]["strides"] >= 6
    labels, _ = check_documented_header(tmp_path / "angles.mot")
    assert "knee_angle_l" in labels
    assert "strides, cadence" in capsys.readouterr().out
    assert main([str(tmp_path / "missing")]) == 1


def test_export_file_names_are_the_files_written(tmp_path, walk):
    from walker.exports import EXPORT_FILES, write_capture_outputs

    angles, _, _ = walk
    files, _ = write_capture_outputs(tmp_path, _meta(angles))
    assert sorted(p.name for p in files.values()) == sorted(EXPORT_FILES)


def test_passes_keep_their_events_apart(tmp_path):
    """A walker who turns round: no event within a quarter period of the turn."""
    from walker.exports import figures_from_meta

    period, n = 32.0, 200
    model = WalkingModel.load("schwartz2008_Free")
    angles = model.angles(np.arange(n) / period % 1.0)
    meta = _meta(angles, period=period)
    meta["passes"] = [
        {"start": 0, "end": 99, "direction": 1},
        {"start": 100, "end": 199, "direction": -1},
    ]
    fig = figures_from_meta(meta)
    for side in ("near", "far"):
        for t in (fig.events.heel_strike[side], fig.events.toe_off[side]):
            assert not np.any((t > 92) & (t < 107)), t
    assert all(s.end <= 100 or s.start >= 100 for s in fig.strides)
    assert len(fig.strides) >= 6


def _two_pass_meta():
    """Out at 32 frames a cycle, a turn, back at 26 (faster): two passes."""
    model = WalkingModel.load("schwartz2008_Free")
    pose = np.concatenate([np.arange(110) / 32.0, 110 / 32.0 + np.arange(120) / 26.0]) % 1.0
    meta = _meta(model.angles(pose), period=29.0)
    meta["passes"] = [
        {"start": 0, "end": 109, "direction": 1, "main": False, "period_frames": 32.0},
        {"start": 110, "end": 229, "direction": -1, "main": True, "period_frames": 26.0},
    ]
    meta["torso"] = [[2.0 * i if i < 110 else 440.0 - 2.0 * i, 100.0] for i in range(230)]
    return meta


def test_figures_of_each_pass_on_its_own(tmp_path):
    """Each pass gets its own cadence, strides, curves and deviation, in meta and CSV."""
    import json

    from walker.exports import figures_by_pass, write_capture_outputs

    meta = _two_pass_meta()
    by_pass = figures_by_pass(meta)
    assert [p["direction"] for p, _ in by_pass] == [1, -1]
    for (p, fig), period in zip(by_pass, (32.0, 26.0), strict=True):
        assert fig.cadence_steps_per_min == pytest.approx(120 * 30.0 / period, abs=0.5)
        assert len(fig.strides) >= 4
        assert all(p["start"] <= s.start and s.end <= p["end"] for s in fig.strides)
        for side in ("near", "far"):
            for t in fig.events.heel_strike[side]:
                assert p["start"] <= t <= p["end"]
    files, gait = write_capture_outputs(tmp_path, meta)
    json.dumps(gait, allow_nan=False)
    assert [g["pass"] for g in gait["by_pass"]] == [0, 1]
    for g, (p, fig) in zip(gait["by_pass"], by_pass, strict=True):
        assert (g["start"], g["end"], g["main"]) == (p["start"], p["end"], p["main"])
        assert g["cadence_steps_per_min"] == pytest.approx(fig.cadence_steps_per_min)
        assert g["strides"] == len(fig.strides)
        m, sd = fig.curve_stats("near", "knee")
        assert_allclose(g["cycles"]["near"]["knee"]["mean"], m, atol=1e-3)
        assert_allclose(g["cycles"]["near"]["knee"]["sd"], sd, atol=1e-3)
        gvs = fig.deviation["near"]["knee"]["gvs_deg"]
        assert g["deviation"]["near"]["knee"]["gvs_deg"] == pytest.approx(gvs)
        assert g["speed_matching"]["class"] == fig.speed["class"]
    # the whole capture's figures (one period for both passes): about both passes' strides
    assert abs(gait["strides"] - sum(len(f.strides) for _, f in by_pass)) <= 1

    rows = np.genfromtxt(
        files["gait_passes_csv"], delimiter=",", names=True, dtype=None, encoding="utf-8"
    )
    assert rows.size == 6 and list(rows["pass"]) == [0, 0, 0, 1, 1, 1]
    assert list(rows["scope"]) == ["all", "near", "far"] * 2
    assert list(rows["direction"]) == [1, 1, 1, -1, -1, -1]
    for k, (_, fig) in enumerate(by_pass):
        r = rows[(rows["pass"] == k) & (rows["scope"] == "all")][0]
        assert r["cadence_steps_per_min"] == pytest.approx(fig.cadence_steps_per_min)
        assert r["strides"] == len(fig.strides)
        r = rows[(rows["pass"] == k) & (rows["scope"] == "near")][0]
        assert r["gvs_knee_deg"] == pytest.approx(fig.deviation["near"]["knee"]["gvs_deg"])
        assert r["stance_pct_mean"] == pytest.approx(fig.summary["near"]["stance_pct"]["mean"])
    cyc = np.genfromtxt(files["gait_cycles_by_pass_csv"], delimiter=",", names=True)
    assert cyc.size == 2 * CYCLE_SAMPLES
    for k, (_, fig) in enumerate(by_pass):
        part = cyc[cyc["pass"] == k]
        assert_allclose(part["percent"], np.linspace(0, 100, CYCLE_SAMPLES))
        assert_allclose(part["hip_far_mean"], fig.curve_stats("far", "hip")[0], atol=1e-4)
    strides = np.genfromtxt(
        files["gait_strides_csv"], delimiter=",", names=True, dtype=None, encoding="utf-8"
    )
    assert set(strides["pass"]) == {0, 1}
    assert np.all((strides["start_frame"] < 110) == (strides["pass"] == 0))
    events = np.genfromtxt(
        files["gait_events_csv"], delimiter=",", names=True, dtype=None, encoding="utf-8"
    )
    assert np.all((events["frame"] < 110) == (events["pass"] == 0))


def test_one_pass_is_the_walker_span(tmp_path, walk):
    """Without passes in meta.json: one pass, the walker span, whose figures are the whole's."""
    from walker.exports import write_capture_outputs

    angles, _, _ = walk
    _, gait = write_capture_outputs(tmp_path, _meta(angles))
    (only,) = gait["by_pass"]
    assert (only["start"], only["end"], only["main"]) == (0, len(angles) - 1, True)
    assert only["cadence_steps_per_min"] == pytest.approx(gait["cadence_steps_per_min"])
    assert only["strides"] == gait["strides"]


@pytest.fixture(scope="module")
def captured(tmp_path_factory):
    """A short synthetic walk through the whole `walker capture` (no overlay, no resynthesis)."""
    import dataclasses

    from walker import synth
    from walker.capture import capture

    tmp = tmp_path_factory.mktemp("capture")
    spec = dataclasses.replace(synth.STANDARD_WALKER_SCENES["static_cam"], n_frames=120)
    video = synth.write_scene(spec, tmp)
    res = capture(video, tmp / "out", resynth=False, overlay=False, progress=False)
    return spec, tmp, res


@pytest.mark.timeout(300)  # a whole capture of 120 frames, on a loaded machine
def test_capture_lists_and_writes_the_exports(captured):
    import json

    spec, tmp, res = captured
    meta = json.loads((res.out_dir / "meta.json").read_text(encoding="utf-8"))
    assert set(meta["exports"]) == {
        "angles_csv",
        "angles_mot",
        "gait_events_csv",
        "gait_strides_csv",
        "gait_cycles_csv",
        "gait_cycles_plot",
        "gait_passes_csv",
        "gait_cycles_by_pass_csv",
    }
    assert len(meta["gait"]["by_pass"]) == len(meta["passes"]) >= 1
    for name, rel in meta["exports"].items():
        assert meta["files"][name] == rel
        assert (res.out_dir / rel).is_file()
    angles = np.genfromtxt(res.out_dir / "angles.csv", delimiter=",", names=True)
    assert angles.size == spec.n_frames
    assert_allclose(angles["knee_near"], meta["angles_deg"]["knee_near"], atol=1e-3)
    labels, rows = check_documented_header(res.out_dir / "angles.mot")
    s0, s1 = meta["walker_span"]
    assert len(rows) == s1 - s0 + 1
    strides = np.genfromtxt(
        res.out_dir / "gait_strides.csv", delimiter=",", names=True, dtype=None, encoding="utf-8"
    )
    assert strides.size == meta["gait"]["strides"] >= 3
    # the walk's own cadence: 120 * fps / its mean cycle (about 36 frames)
    scene = json.loads((tmp / f"{spec.name}.scene.json").read_text(encoding="utf-8"))
    truth_cad = 120 * spec.fps / scene["period_frames"]
    assert meta["gait"]["cadence_steps_per_min"] == pytest.approx(truth_cad, abs=2.0)
    assert 55 < meta["gait"]["all"]["stance_pct"]["mean"] < 68

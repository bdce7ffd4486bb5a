"""Tracking generated clips, the ``fingermouse track`` command, and bad input."""

import json
from dataclasses import replace

import numpy as np
import pytest

from fingermouse import synth
from fingermouse.cli import main
from fingermouse.evaluate import key_onsets, onset_f1, run_scene, score_track
from fingermouse.geometry import JOINT_NAMES
from fingermouse.params import RecoveryParams
from fingermouse.tracker import FingerState, FingerTracker, TrackerParams


@pytest.fixture(scope="module")
def clip():
    spec = synth.quick_scene("plain", n_frames=60)
    truth = synth.generate_truth(spec)
    return spec, truth, list(synth.render_frames(spec, truth))


@pytest.mark.parametrize("name", ["plain", "mirrored"])
def test_svmap_tracks_a_short_clip(name):
    spec = synth.quick_scene(name, n_frames=60)
    truth = synth.generate_truth(spec)
    rows, _ = run_scene(list(synth.render_frames(spec, truth)), truth, TrackerParams())
    m = score_track(rows, truth)
    assert m["tracked"] >= 0.98
    assert m["pip_med"] < 6.0
    assert m["th2"] < 5.0
    assert m["key"] >= 0.95
    assert m["click_f1"] >= 0.95


def test_runs_are_deterministic(clip):
    _, truth, frames = clip
    a, _ = run_scene(frames[:15], truth[:15], TrackerParams(seed=3))
    b, _ = run_scene(frames[:15], truth[:15], TrackerParams(seed=3))
    assert a == b


def test_settling_early_changes_nothing(clip):
    """A service calls ``settle()`` right after each frame (to take the skin
    update off the latency path); ``update()`` would do it first anyway, so the
    track is the same, and a second ``settle()`` does nothing."""
    _, truth, frames = clip
    pose = {k: truth[0][k] for k in JOINT_NAMES}
    lazy, eager = FingerTracker(TrackerParams(seed=2)), FingerTracker(TrackerParams(seed=2))
    for tr in (lazy, eager):
        tr.initialize(frames[0], pose, truth[0]["flex_sign"])
    skin_before = eager.skin.mean.copy()
    for i, frame in enumerate(frames[1:20], start=1):
        a, b = lazy.update(frame, truth[i]["t"]), eager.update(frame, truth[i]["t"])
        eager.settle()
        eager.settle()
        assert np.array_equal(a.points, b.points) and a.confidence == b.confidence
    lazy.settle()
    assert lazy.hand_scale == eager.hand_scale
    assert np.array_equal(lazy.skin.mean, eager.skin.mean)
    assert not np.array_equal(eager.skin.mean, skin_before)  # the skin model did adapt


def test_onset_f1():
    assert onset_f1([10, 50], [11, 52]) == 1.0
    assert onset_f1([10], [20]) == 0.0
    assert onset_f1([10, 30], [10]) == pytest.approx(2 / 3)
    assert key_onsets(["up", "down", "down", "up", "down"]) == [1, 4]


def test_track_command_writes_the_contract(tmp_path, clip):
    spec, truth, _ = clip
    short = synth.quick_scene("plain", n_frames=20)
    video = synth.write_scene(short, tmp_path)
    rows_truth = [json.loads(x) for x in (tmp_path / "plain.truth.jsonl").read_text().splitlines()]
    init = tmp_path / "init.json"
    init.write_text(json.dumps({k: rows_truth[0][k] for k in JOINT_NAMES}))
    out = tmp_path / "track.jsonl"
    overlay = tmp_path / "overlay.mp4"
    assert (
        main(
            ["track", str(video), "--init", str(init), "--out", str(out), "--overlay", str(overlay)]
        )
        == 0
    )
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    assert [r["frame"] for r in rows] == list(range(20))
    assert set(rows[0]) == {
        "frame",
        "t",
        "mcp",
        "pip",
        "dip",
        "tip",
        "theta1_deg",
        "theta2_deg",
        "key",
        "confidence",
    }
    assert rows[1]["t"] == pytest.approx(1 / 30, abs=1e-6)
    assert all(r["key"] in ("up", "down") for r in rows)
    assert overlay.stat().st_size > 1000
    events = tmp_path / "events.jsonl"
    assert (
        main(["track", str(video), "--init", str(init), "--out", str(out), "--events", str(events)])
        == 0
    )
    kinds = [json.loads(x)["kind"] for x in events.read_text().splitlines()]
    assert "cursor" in kinds
    assert all(
        k
        in {
            "down",
            "up",
            "click",
            "double_click",
            "drag_start",
            "drag_end",
            "cursor",
            "lost",
            "found",
        }
        for k in kinds
    )
    for method in ("mfmc", "mict"):
        assert (
            main(
                [
                    "track",
                    str(video),
                    "--init",
                    str(init),
                    "--method",
                    method,
                    "--samples",
                    "20",
                    "--out",
                    str(out),
                ]
            )
            == 0
        )
        assert len(out.read_text().splitlines()) == 20


def test_track_command_errors_are_clear(tmp_path, capsys):
    corrupt = tmp_path / "bad.mp4"
    corrupt.write_bytes(b"\x00\x01 not a video" * 100)
    init = tmp_path / "init.json"
    init.write_text(json.dumps({"mcp": [1, 2]}))
    assert main(["track", str(corrupt), "--init", str(init)]) == 1
    assert "bad.mp4" in capsys.readouterr().err
    assert main(["track", str(tmp_path / "missing.mp4"), "--init", str(init)]) == 1
    assert "no such video" in capsys.readouterr().err
    video = synth.write_scene(synth.quick_scene("plain", n_frames=3), tmp_path)
    assert main(["track", str(video), "--init", str(init)]) == 1
    assert "initial pose" in capsys.readouterr().err
    (tmp_path / "broken.json").write_text("{not json")
    assert main(["track", str(video), "--init", str(tmp_path / "broken.json")]) == 1
    assert "not valid JSON" in capsys.readouterr().err


def test_frames_of_the_wrong_size_are_refused(clip):
    _, truth, frames = clip
    tracker = FingerTracker()
    tracker.initialize(frames[0], {k: truth[0][k] for k in JOINT_NAMES})
    with pytest.raises(ValueError, match="differs from the initial"):
        tracker.update(frames[1][:100])
    with pytest.raises(ValueError, match="uint8"):
        tracker.update(frames[1].astype(np.float32))
    # the tracker is still usable after a refused frame
    assert tracker.update(frames[1], truth[1]["t"]).frame == 1


def test_track_finds_the_finger_by_itself(tmp_path):
    video = synth.write_scene(synth.quick_scene("plain", n_frames=30), tmp_path)
    truth = [json.loads(x) for x in (tmp_path / "plain.truth.jsonl").read_text().splitlines()]
    out = tmp_path / "track.jsonl"
    assert main(["track", str(video), "--out", str(out)]) == 0  # --init auto is the default
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    assert len(rows) == 30
    found = [r for r in rows if r["pip"] is not None]
    assert found and found[0]["frame"] <= 2
    m = score_track(found, [truth[r["frame"]] for r in found])
    assert m["tracked"] >= 0.95


@pytest.mark.parametrize("flex_sign", [1, -1])
def test_bend_hypothesis_flexes_when_up_and_extends_when_down(flex_sign):
    """The bend prior component turns the PIP and DIP joints by the configured
    speeds x dt: flexion from a straight finger, extension from a bent one."""
    from fingermouse.model import state_from_segment
    from fingermouse.tracker import FingerTracker, TrackerParams

    rng = np.random.default_rng(0)
    frame = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
    straight = {"mcp": [60.0, 120.0], "pip": [110.0, 120.0], "dip": [140.0, 120.0],
                "tip": [165.0, 120.0]}  # fmt: skip
    tr = FingerTracker(TrackerParams.from_flat({"bend_speed_deg_s": (300.0, 600.0)}))
    tr.initialize(frame, straight, flex_sign)
    tr._last_t = 0.0
    model = tr.model
    states = [b.estimate for b in tr.engine.beliefs]
    t1, t2 = model.angles_deg(model.joint_points(states))
    offsets = tr._bend_offsets(1 / 30)
    assert offsets[0] is None
    bent = [states[0]] + [s + o for s, o in zip(states[1:], offsets[1:], strict=True)]
    b1, b2 = model.angles_deg(model.joint_points(bent))
    assert b1 - t1 == pytest.approx(10.0, abs=0.5) and b2 - t2 == pytest.approx(20.0, abs=0.5)
    # the distal part stays attached: its base moved with the middle part's end
    end_mid = bent[1][4:] + bent[1][:4].reshape(2, 2) @ [1.0, 0.0]
    assert np.linalg.norm(end_mid - bent[2][4:]) < 1.0
    # from a pressed finger (key down) the hypothesis is a release
    pressed_pip = np.array(straight["pip"])
    d = np.radians(50.0) * flex_sign
    rot = np.array([[np.cos(d), -np.sin(d)], [np.sin(d), np.cos(d)]])
    dip = pressed_pip + rot @ [30.0, 0.0]
    tip = dip + rot @ rot @ [25.0, 0.0]
    pressed = [states[0], state_from_segment(pressed_pip, dip), state_from_segment(dip, tip)]
    for belief, st in zip(tr.engine.beliefs, pressed, strict=True):
        belief.estimate = st
    p1, p2 = model.angles_deg(model.joint_points([b.estimate for b in tr.engine.beliefs]))
    assert np.cos(np.radians(p1)) * np.cos(np.radians(p2)) <= 0.9  # key down
    offsets = tr._bend_offsets(1 / 30)
    rel = [tr.engine.beliefs[0].estimate] + [
        b.estimate + o for b, o in zip(tr.engine.beliefs[1:], offsets[1:], strict=True)
    ]
    r1, r2 = model.angles_deg(model.joint_points(rel))
    assert r1 < p1 and r2 < p2


def test_eval_command_over_several_seeds(capsys):
    args = ["eval", "--scene", "plain", "--method", "svmap", "--frames", "20", "--no-steadiness"]
    assert main(args + ["--seed", "0", "1", "--scene-seed", "5"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:3] == ["scene", "method", "tracked"]
    rows = [line.split() for line in out[1:3]]
    assert [r[0] for r in rows] == ["plain/s0", "plain/s1"] and all(r[1] == "svmap" for r in rows)
    tracked = [float(r[2]) for r in rows]
    assert out[3].startswith("worst over seeds [0, 1]: plain svmap tracked ")
    assert float(out[3].split("tracked ")[1].split(",")[0]) == min(tracked)
    assert main(args) == 0
    single = capsys.readouterr().out.splitlines()
    assert len(single) == 2 and single[1].split()[0] == "plain"


def test_bench_command_prints_both_figures(capsys):
    """``fingermouse bench`` runs end to end on a short clip and prints the
    two frame rates it promises (the figures themselves are not judged here)."""
    assert main(["bench", "--frames", "12", "--warmup", "3"]) == 0
    out = capsys.readouterr().out
    assert "frames=12 size=640x480 samples=50 steps=6" in out
    for name in ("tracker_alone_fps", "with_decoding_fps"):
        line = next(x for x in out.splitlines() if x.startswith(name + "="))
        assert float(line.split("=")[1].split()[0]) > 0


def test_bench_phases_times_every_stage_and_puts_the_stages_back(capsys):
    """``fingermouse bench --phases`` times each stage of a frame by wrappers
    and removes them after: the fused kernel and Lucas-Kanade are seen once
    and twice a frame, and the tracker's functions are its own again."""
    import cv2

    from fingermouse import _kernels
    from fingermouse import likelihood as lk
    from fingermouse.tracker import FingerTracker

    before = (FingerTracker.update, _kernels.anneal_parts, cv2.calcOpticalFlowPyrLK)
    assert main(["bench", "--frames", "8", "--warmup", "2", "--phases"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("frames=8 ")
    rows = {x[:40].strip(): x[40:].split() for x in out[1:]}
    assert float(rows["update (all)"][0]) == 1.0
    assert float(rows["fused annealing kernel"][0]) == 1.0
    assert float(rows["Lucas-Kanade, per call"][0]) == 2.0
    assert (FingerTracker.update, _kernels.anneal_parts, cv2.calcOpticalFlowPyrLK) == before
    assert lk.anneal_parts.__defaults__[0] is _kernels.anneal_parts


def test_state_json_rounds_and_nulls_what_is_unknown():
    from fingermouse.tracker import FingerState

    pts = [[1, 2], [3.14159, float("nan")], [5, 6], [7, float("inf")]]
    row = FingerState(3, 0.1234567, pts, float("nan"), 2.00049, "up", 0.123456).to_json()
    assert row == {
        "frame": 3,
        "t": 0.123457,
        "mcp": [1.0, 2.0],
        "pip": None,
        "dip": [5.0, 6.0],
        "tip": None,
        "theta1_deg": None,
        "theta2_deg": 2.0,
        "key": "up",
        "confidence": 0.1235,
    }
    assert all(isinstance(v, float) for v in row["mcp"])


def test_eval_scenes_at_another_frame_rate(capsys):
    from fingermouse.evaluate import scene_spec

    std = synth.STANDARD_SCENES["fast_blur"]
    slow = scene_spec("fast_blur", fps=15)
    assert slow.fps == 15 and slow.n_frames == round(std.duration * 15)  # same duration
    assert slow.seed == std.seed and scene_spec("fast_blur", 12, 7, 60).n_frames == 12
    assert scene_spec("plain", scene_seed=5).seed == 5
    args = ["eval", "--scene", "plain", "--method", "svmap", "--no-steadiness"]
    assert main(args + ["--frames", "10", "--fps", "15"]) == 0
    assert capsys.readouterr().out.splitlines()[1].split()[:2] == ["plain", "svmap"]
    with pytest.raises(SystemExit, match="positive"):
        main(args + ["--fps", "0"])


def test_the_tracker_hands_each_frame_its_prediction_and_counts_frames(clip):
    """The engine's network is built once (no ``node.dynamics = ...`` per
    frame: the prediction goes in ``engine.step(..., dynamics=)``); a first
    frame that is not frame 0 is given to ``initialize``, not set by hand."""
    _, truth, frames = clip
    tr = FingerTracker(TrackerParams())
    pose = {k: truth[0][k] for k in JOINT_NAMES}
    first = tr.initialize(frames[0], pose, truth[0]["flex_sign"], frame_index=10, t=0.5)
    assert (first.frame, first.t, tr.frame_index) == (10, 0.5, 10)
    built = [node.dynamics for node in tr.engine.network.nodes]
    for frame in frames[1:4]:
        state = tr.update(frame)
    assert state.frame == tr.frame_index == 13
    assert all(n.dynamics is d for n, d in zip(tr.engine.network.nodes, built, strict=True))
    assert all(d not in built for d in tr.engine._frame_dynamics)  # this frame's own
    with pytest.raises(AttributeError):
        tr.frame_index = 3  # type: ignore[misc]


def test_key_stays_up_while_lost_and_until_a_straight_confident_frame():
    """The key as reported (``FingerTracker._gate_key``): after a (re)start or
    a loss it may only go down once a frame has shown the finger straight
    with confidence; while lost it is up."""
    tr = FingerTracker(TrackerParams())
    pts = np.zeros((4, 2))

    def state(key: str, confidence: float) -> FingerState:
        return FingerState(0, 0.0, pts, 0.0, 0.0, key, confidence)

    tr._key_armed, tr.lost = False, False
    assert tr._gate_key(state("down", 0.9)).key == "up"  # started on a bent finger
    assert tr._gate_key(state("up", 0.4)).key == "up"  # straight but not confident
    assert tr._gate_key(state("down", 0.9)).key == "up"
    assert tr._gate_key(state("up", 0.7)).key == "up"  # armed now
    assert tr._gate_key(state("down", 0.5)).key == "down"
    tr.lost = True
    assert tr._gate_key(state("down", 0.1)).key == "up"
    tr.lost = False
    assert tr._gate_key(state("down", 0.9)).key == "up"  # not again until straight
    assert tr._gate_key(state("up", 0.9)).key == "up"
    assert tr._gate_key(state("down", 0.9)).key == "down"
    # the gate off: the tracked pose's key, lost or not
    off = FingerTracker(replace(TrackerParams(), recovery=RecoveryParams(key_gate=False)))
    off.lost = True
    assert off._gate_key(state("down", 0.1)).key == "down"


def test_a_given_start_may_press_at_once_a_start_from_a_detection_may_not(clip):
    """A pose the caller gives (INIT.json) arms the key; a start from a
    detection (``key_armed=False``, as a re-find) holds a bent finger's key up."""
    _, truth, frames = clip
    bent = next(i for i, t in enumerate(truth) if t["key"] == "down")
    pose = {k: truth[bent][k] for k in JOINT_NAMES}
    given = FingerTracker(TrackerParams()).initialize(frames[bent], pose, truth[bent]["flex_sign"])
    found = FingerTracker(TrackerParams()).initialize(
        frames[bent], pose, truth[bent]["flex_sign"], key_armed=False
    )
    assert given.key == "down" and found.key == "up"


def test_a_start_from_a_detection_arms_the_key_on_a_tracked_frame_not_its_own(clip):
    """The detection's own pose shows nothing of the track: a start on a
    straight finger arms the key only when the next, tracked, frame is
    straight too (the open hand, hand_landmarker_test_video: a start on the
    thumb, straight, then tracked bent, pressed on 0.178 of the frames)."""
    _, truth, frames = clip
    i = next(k for k in range(len(truth) - 1) if truth[k]["key"] == truth[k + 1]["key"] == "up")
    pose = {k: truth[i][k] for k in JOINT_NAMES}
    tr = FingerTracker(TrackerParams())
    start = tr.initialize(
        frames[i], pose, truth[i]["flex_sign"], frame_index=i, t=truth[i]["t"], key_armed=False
    )
    assert start.key == "up" and not tr._key_armed
    tr.update(frames[i + 1], truth[i + 1]["t"])
    assert tr._key_armed

"""Tests of the randomised scene families (fingermouse.synth.families) and
their evaluation (fingermouse.family_eval)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from fingermouse import synth
from fingermouse.cli import main as cli_main
from fingermouse.family_eval import leave_metrics, out_of_view
from fingermouse.geometry import key_is_down

SMALL = {"width": 320, "height": 240}


def _frames(spec: synth.SceneSpec, n: int, **kw) -> list[np.ndarray]:
    out = []
    for i, frame in enumerate(synth.render_frames(spec, **kw)):
        if i >= n:
            break
        out.append(frame)
    return out


def test_seed_sets_are_fixed_and_apart() -> None:
    assert synth.TUNING_SEEDS == tuple(range(0, 20))
    assert synth.HELD_OUT_SEEDS == tuple(range(1000, 1020))
    assert not set(synth.TUNING_SEEDS) & set(synth.HELD_OUT_SEEDS)
    assert synth.parse_seeds("tuning") == list(range(20))
    assert synth.parse_seeds("held-out") == list(range(1000, 1020))
    assert synth.parse_seeds("3-5,9") == [3, 4, 5, 9]
    for bad in ("x", "5-3", "a-b"):
        with pytest.raises(ValueError):
            synth.parse_seeds(bad)


def test_specs_are_deterministic_and_differ_by_seed_and_family() -> None:
    for family in synth.FAMILIES:
        specs = [synth.family_scene(family, s) for s in (0, 1, 2, 1000)]
        assert specs[0] == synth.family_scene(family, 0)
        drawn = [dataclasses.replace(s, name="", seed=0).to_json() for s in specs]
        assert len({json.dumps(d, sort_keys=True) for d in drawn}) == 4, family
        assert len({s.seed for s in specs}) == 4
        assert specs[3].name == f"{family}_1000"
    scene_seeds = {synth.family_scene(f, 0).seed for f in synth.FAMILIES}
    assert len(scene_seeds) == len(synth.FAMILIES)
    with pytest.raises(ValueError):
        synth.family_scene("nope", 0)


def test_families_cover_the_variety() -> None:
    specs = [synth.family_scene(f, s) for f in synth.FAMILIES for s in synth.TUNING_SEEDS]
    assert {s.flex_sign for s in specs} == {1, -1}
    assert len({s.skin for s in specs}) == 7
    assert {"desk", "paper", "skin_wood", "face", "arm", "cluttered"} <= {
        s.background for s in specs
    }
    cam = [s for s in specs if s.name.startswith("camera")]
    assert min(s.fps for s in cam) == 15.0 and max(s.fps for s in cam) == 60.0
    assert all(s.jpeg_quality > 0 for s in cam)
    assert any(s.leaves_view for s in specs)
    assert any("hand" in s.distractors for s in specs)
    assert all(s.crossing_lines >= 4 for s in specs if s.name.startswith("clutter"))
    lengths = [s.finger_length_px for s in specs]
    assert min(lengths) < 65 and max(lengths) > 105
    depths = [s.press_depth for s in specs]
    assert min(depths) < 0.9 and max(depths) > 1.1


def test_frames_are_deterministic_and_differ_by_seed() -> None:
    spec = synth.family_scene("clutter", 1, n_frames=3, **SMALL)
    a, b = _frames(spec, 3), _frames(spec, 3)
    assert all(x.shape == (240, 320, 3) and x.dtype == np.uint8 for x in a)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    other = _frames(synth.family_scene("clutter", 2, n_frames=1, **SMALL), 1)
    assert not np.array_equal(a[0], other[0])


@pytest.mark.parametrize("family", synth.FAMILIES)
def test_finger_drawn_where_truth_says(family: str) -> None:
    spec = synth.family_scene(family, 0, jpeg_quality=0)
    truth = synth.generate_truth(spec)
    k = next(i for i, r in enumerate(truth) if r["visible"] and i >= 2)
    with_hand = _frames(spec, k + 1)[k]
    without = _frames(spec, k + 1, draw_hand=False)[k]
    diff = np.abs(with_hand.astype(int) - without.astype(int)).sum(axis=2)
    finger = synth.finger_mask(spec, truth[k])
    hand = synth.finger_mask(spec, truth[k], hand=True) | finger
    near = cv2.dilate(hand.astype(np.uint8), np.ones((15, 15), np.uint8)).astype(bool)
    # the same noise and lighting in both: nothing changes away from the hand ...
    assert diff[~near].max() == 0, family
    # ... and the finger is drawn over (most of) its true silhouette
    assert (diff[finger] > 6).mean() > 0.8, family
    # the truth's key state is the paper's rule on its angles
    th1 = np.array([r["theta1_deg"] for r in truth])
    th2 = np.array([r["theta2_deg"] for r in truth])
    assert np.array_equal(key_is_down(th1, th2), np.array([r["key"] == "down" for r in truth]))
    assert any(r["key"] == "down" for r in truth)


def test_crossing_lines_cross_the_finger() -> None:
    base = synth.family_scene("clutter", 0, n_frames=30, noise_sigma=0.0, **SMALL)
    plain = dataclasses.replace(base, crossing_lines=0)
    a = _frames(base, 1, draw_hand=False)[0].astype(int)
    b = _frames(plain, 1, draw_hand=False)[0].astype(int)
    changed = np.abs(a - b).sum(axis=2) > 30
    truth = synth.generate_truth(base)
    path = np.zeros(changed.shape, bool)
    for r in truth:
        path |= synth.finger_mask(base, r)
    assert changed.any()
    assert (changed & path).sum() > 20  # strokes where the finger goes


def test_jpeg_and_gain_change_the_frames() -> None:
    spec = synth.family_scene("desk", 0, n_frames=1, jpeg_quality=0, gain=1.0, **SMALL)
    raw = _frames(spec, 1)[0].astype(int)
    jpeg = _frames(dataclasses.replace(spec, jpeg_quality=30), 1)[0].astype(int)
    dark = _frames(dataclasses.replace(spec, gain=0.5), 1)[0].astype(int)
    assert 0.5 < np.abs(jpeg - raw).mean() < 12
    assert dark.mean() < 0.6 * raw.mean()
    with pytest.raises(ValueError):
        dataclasses.replace(spec, jpeg_quality=101)
    with pytest.raises(ValueError):
        dataclasses.replace(spec, gain=0.0)


def test_leave_metrics() -> None:
    W, H = 100, 80
    inside = {"mcp": [10, 10], "pip": [20, 10], "dip": [30, 10], "tip": [40, 10]}
    outside = {"mcp": [-50, 10], "pip": [-40, 10], "dip": [-30, 10], "tip": [-20, 10]}
    truth = []
    for i in range(10):
        pos = outside if 3 <= i <= 5 else inside
        truth.append({"frame": i, "visible": pos is inside, **pos})
    assert out_of_view(truth, W, H) == [3 <= i <= 5 for i in range(10)]
    rows = []
    for i in range(10):
        found = i < 3 or i >= 8
        rows.append((dict(inside) if found else {"pip": None}) | {"key": "up"})
    rows[4]["key"] = "down"
    m = leave_metrics(rows, truth, W, H)
    assert m == {"lost": 6, "down_out": 1, "refind": 2, "returns": 6}
    never = [dict(r) for r in rows[:3]] + [{"pip": None, "key": "up"}] * 7
    assert leave_metrics(never, truth, W, H)["refind"] == -1


def test_synth_cli_writes_a_family_clip(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli_main(
        ["synth", str(tmp_path), "--family", "camera", "--seeds", "1000", "--frames", "3"]
    )  # fmt: skip
    assert rc == 0
    info = json.loads((tmp_path / "camera_1000.scene.json").read_text())
    assert info["spec"] == synth.family_scene("camera", 1000, n_frames=3).to_json()
    assert len((tmp_path / "camera_1000.truth.jsonl").read_text().splitlines()) == 3
    assert "camera_1000.mp4" in capsys.readouterr().out


def test_eval_family_runs_on_a_tiny_clip(capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli_main(
        ["eval", "--family", "desk", "--seeds", "1000", "--frames", "6", "--init", "both",
         "--no-steadiness"]
    )  # fmt: skip
    assert rc == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:5] == ["clip", "set", "init", "tracked", "fail"]
    rows = [line.split() for line in out[1:3]]
    assert [r[:3] for r in rows] == [["desk_1000", "held-out", i] for i in ("auto", "truth")]
    assert all(0.0 <= float(r[3]) <= 1.0 for r in rows)
    for init in ("auto", "truth"):
        assert any(line.startswith(f"family desk held-out --init {init}: 1 clips") for line in out)
    assert sum("targets:" in line for line in out) == 2
    with pytest.raises(SystemExit):
        cli_main(["eval", "--init", "both", "--scene", "plain", "--frames", "2"])
    with pytest.raises(SystemExit):
        cli_main(["eval", "--init", "refind", "--scene", "plain", "--frames", "2"])
    rc = cli_main(
        ["eval", "--family", "desk", "--seeds", "1000", "--frames", "4", "--init", "refind",
         "--no-steadiness"]
    )  # fmt: skip
    out = capsys.readouterr().out.splitlines()
    assert rc == 0 and out[1].split()[:3] == ["desk_1000", "held-out", "refind"]
    assert any(line.startswith("family desk held-out --init refind: 1 clips") for line in out)


def test_true_start_with_the_detector_refinds_after_the_hand_is_gone() -> None:
    """``--init refind``: the true first pose, and the finder as the tracker's
    detector; frames without the hand lose the finger (key up), and the
    finder puts the track back on it when the hand is there again."""
    from fingermouse.family_eval import run_true_refind
    from fingermouse.tracker import TrackerParams

    spec = synth.quick_scene("plain", n_frames=24)
    truth = synth.generate_truth(spec)
    frames = list(synth.render_frames(spec, truth))
    empty = list(synth.render_frames(spec, truth, draw_hand=False))
    gone = range(6, 14)
    shown = [empty[i] if i in gone else f for i, f in enumerate(frames)]
    rows = run_true_refind(shown, truth, TrackerParams(n_samples=30, seed=0))
    assert len(rows) == len(truth)
    assert np.allclose(rows[0]["pip"], truth[0]["pip"])
    length = np.linalg.norm(np.subtract(truth[0]["pip"], truth[0]["mcp"]))

    def good(i: int) -> bool:
        r, t = rows[i], truth[i]
        return r.get("pip") is not None and all(
            np.linalg.norm(np.subtract(r[k], t[k])) < 0.35 * length for k in ("pip", "tip")
        )

    assert all(good(i) for i in range(6))
    # lost after ``lost_frames`` frames of low confidence: from then on the key
    # is up and the finder searches every frame (on the first frames of the
    # gap the tracker may still report the key down: measured when written,
    # frames 6-7 of this clip)
    lost_after = gone[0] + TrackerParams().recovery.lost_frames
    assert all(rows[i]["key"] == "up" for i in range(lost_after, gone[-1] + 1))
    # nothing is tracked with any confidence while the hand is gone (the
    # lone-bend check may re-score a pose there: 0.016 at frame 7)
    assert all(rows[i]["confidence"] <= 0.05 for i in gone)
    back = [i for i in range(14, 24) if good(i)]
    assert back and back[0] <= 17 and all(good(i) for i in range(back[0], 24)), back

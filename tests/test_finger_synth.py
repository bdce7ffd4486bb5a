"""Tests of the synthetic finger footage generator (fingermouse.synth)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from fingermouse import _render as R
from fingermouse import synth
from fingermouse.cli import main as cli_main
from fingermouse.geometry import joint_angles_deg, key_is_down, signed_angle_deg

REQUIRED_FIELDS = {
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


def _points(truth: list[dict]) -> np.ndarray:
    return np.array([[r["mcp"], r["pip"], r["dip"], r["tip"]] for r in truth], dtype=float)


def _frames(spec: synth.SceneSpec, truth: list[dict], n: int, **kw) -> list[np.ndarray]:
    out = []
    for i, frame in enumerate(synth.render_frames(spec, truth, **kw)):
        if i >= n:
            break
        out.append(frame)
    return out


@pytest.fixture(scope="module")
def standard_truths() -> dict[str, list[dict]]:
    return {name: synth.generate_truth(spec) for name, spec in synth.STANDARD_SCENES.items()}


# --------------------------------------------------------------------------- spec


def test_standard_scenes_cover_the_requirements() -> None:
    scenes = synth.STANDARD_SCENES
    assert 8 <= len(scenes) <= 12
    for name, spec in scenes.items():
        assert spec.name == name
        assert (spec.n_frames, spec.fps, spec.width, spec.height) == (300, 30.0, 640, 480)
    assert {s.flex_sign for s in scenes.values()} == {1, -1}
    assert len({s.pointing for s in scenes.values()}) >= 3
    assert {"plain", "cluttered"} <= {s.background for s in scenes.values()}
    assert {"noise", "wood", "fabric"} & {s.background for s in scenes.values()}
    assert any(s.distractors for s in scenes.values())
    assert any(s.leaves_view for s in scenes.values())
    assert any(s.lighting_drift > 0 for s in scenes.values())
    assert any(s.motion_blur for s in scenes.values())
    assert len({s.skin for s in scenes.values()}) >= 5


def test_spec_rejects_bad_values() -> None:
    with pytest.raises(ValueError):
        synth.SceneSpec(flex_sign=0)
    with pytest.raises(ValueError):
        synth.SceneSpec(background="marble")
    with pytest.raises(ValueError):
        synth.SceneSpec(presses=("triple",))
    with pytest.raises(ValueError):
        synth.SceneSpec(distractors=("cat",))


# --------------------------------------------------------------------------- truth


def test_truth_is_deterministic_and_depends_on_seed() -> None:
    spec = synth.quick_scene("plain", n_frames=90)
    a = synth.generate_truth(spec)
    b = synth.generate_truth(spec)
    assert a == b
    c = synth.generate_truth(dataclasses.replace(spec, seed=spec.seed + 1))
    assert _points(a).shape == _points(c).shape
    assert not np.allclose(_points(a), _points(c))


@pytest.mark.parametrize("name", list(synth.STANDARD_SCENES))
def test_truth_consistency(name: str, standard_truths: dict[str, list[dict]]) -> None:
    spec = synth.STANDARD_SCENES[name]
    truth = standard_truths[name]
    assert len(truth) == spec.n_frames
    # JSON round trip changes nothing (what is written is what is checked)
    truth = json.loads(json.dumps(truth))
    for i, row in enumerate(truth):
        assert REQUIRED_FIELDS <= row.keys()
        assert row["frame"] == i
        assert row["t"] == pytest.approx(i / spec.fps)
        assert row["confidence"] == 1.0
        assert row["flex_sign"] == spec.flex_sign
        assert row["key"] in ("up", "down")
    P = _points(truth)
    th1, th2 = joint_angles_deg(P[:, 0], P[:, 1], P[:, 2], P[:, 3], spec.flex_sign)
    np.testing.assert_allclose([r["theta1_deg"] for r in truth], th1, rtol=0, atol=1e-9)
    np.testing.assert_allclose([r["theta2_deg"] for r in truth], th2, rtol=0, atol=1e-9)
    down = key_is_down(th1, th2)
    assert [r["key"] == "down" for r in truth] == down.tolist()
    # flexion is positive (the finger bends toward the palm, never backwards)
    assert th1.min() > 0 and th2.min() > 0
    assert th2.max() < 65 and th1.max() < 45
    # phalanx lengths are constant up to the scale
    seg = np.linalg.norm(np.diff(P, axis=1), axis=-1)
    ratios = seg / seg[:, :1]
    np.testing.assert_allclose(ratios, ratios[:1].repeat(len(ratios), 0), atol=2e-4)
    assert 0.58 < ratios[0, 1] < 0.66 and 0.48 < ratios[0, 2] < 0.56
    scale = np.array([r["scale"] for r in truth])
    np.testing.assert_allclose(seg[:, 0] / scale, seg[0, 0] / scale[0], rtol=1e-4)
    np.testing.assert_allclose(seg, [r["lengths"] for r in truth], atol=2e-3)
    assert 60 * 0.75 < seg[:, 0].min() and seg[:, 0].max() < 110 * 1.25
    widths = np.array([r["widths"] for r in truth])
    np.testing.assert_allclose(widths[:, 0] / seg[:, 0], widths[0, 0] / seg[0, 0], atol=1e-3)
    assert 0.34 < widths[0, 0] / seg[0, 0] < 0.42
    assert (widths[:, 0] > widths[:, 1]).all() and (widths[:, 1] > widths[:, 2]).all()
    # smooth: no teleports while the finger is in view
    vis = np.array([r["visible"] for r in truth])
    step = np.linalg.norm(np.diff(P, axis=0), axis=-1).max(axis=1)
    both = vis[1:] & vis[:-1]
    assert step[both].max() < 0.9 * seg[:, 0].mean()
    if not spec.leaves_view:
        assert vis.all()


@pytest.mark.parametrize("name", list(synth.STANDARD_SCENES))
def test_presses_present_and_separated(name: str, standard_truths: dict[str, list[dict]]) -> None:
    spec = synth.STANDARD_SCENES[name]
    truth = standard_truths[name]
    info = synth.scene_info(spec, truth)
    keys = [r["key"] for r in truth]
    onsets = [i for i in range(len(keys)) if keys[i] == "down" and (i == 0 or keys[i - 1] == "up")]
    assert info["key_down_onsets"] == onsets
    assert [iv[0] for iv in info["press_intervals"]] == onsets
    for s, e in info["press_intervals"]:
        assert all(k == "down" for k in keys[s : e + 1])
        assert e + 1 == len(keys) or keys[e + 1] == "up"
        assert e - s + 1 >= 4  # at least ~0.13 s down
    assert keys[0] == "up" and keys[-1] == "up"
    ivs = info["press_intervals"]
    gaps = [ivs[k + 1][0] - ivs[k][1] - 1 for k in range(len(ivs) - 1)]
    assert min(gaps) >= 4  # clearly separated, even within a double press
    kinds = [p["kind"] for p in info["scripted_presses"]]
    assert len(onsets) == len(kinds) >= 4
    assert "double" in kinds and "single" in kinds
    # double presses: key up for ~0.15-0.3 s between the two
    for k in range(len(kinds) - 1):
        p, q = info["scripted_presses"][k], info["scripted_presses"][k + 1]
        if p["kind"] == "double" and p["group"] == q["group"]:
            assert 0.1 <= gaps[k] / spec.fps <= 0.35
    # between presses the finger is straight-ish: far from any press, theta < 12 deg
    down = np.array([k == "down" for k in keys])
    near = np.convolve(down.astype(float), np.ones(int(0.5 * spec.fps) * 2 + 1), "same") > 0
    th = np.array([[r["theta1_deg"], r["theta2_deg"]] for r in truth])
    assert th[~near].max() < 12.0


def test_long_hold_somewhere(standard_truths: dict[str, list[dict]]) -> None:
    longest = 0.0
    for name, truth in standard_truths.items():
        spec = synth.STANDARD_SCENES[name]
        for s, e in synth.press_intervals(truth):
            longest = max(longest, (e - s + 1) / spec.fps)
    assert longest >= 1.0


def test_mirrored_scene_bends_the_other_way(standard_truths: dict[str, list[dict]]) -> None:
    for name, sign in (("plain", 1), ("mirrored", -1)):
        truth = standard_truths[name]
        P = _points(truth)
        raw = signed_angle_deg(P[:, 1] - P[:, 0], P[:, 2] - P[:, 1])  # screen-clockwise positive
        down = np.array([r["key"] == "down" for r in truth])
        assert np.sign(raw[down]).tolist() == [sign] * int(down.sum())
        th2 = np.array([r["theta2_deg"] for r in truth])
        assert (th2[down] > 20).all()
    # and the rendering follows: the bent finger is drawn where the truth says
    spec = synth.quick_scene("mirrored", n_frames=40, noise_sigma=0.0)
    truth = synth.generate_truth(spec)
    i = next(k for k, r in enumerate(truth) if r["key"] == "down")
    mask = synth.finger_mask(spec, truth[i])
    P = _points(truth)[i]
    for a, b in zip(P[:-1], P[1:], strict=True):
        for t in np.linspace(0.15, 0.85, 5):
            x, y = a + t * (b - a)
            assert mask[int(round(y)), int(round(x))]


# --------------------------------------------------------------------------- frames


def test_frames_deterministic_and_depend_on_seed() -> None:
    spec = synth.quick_scene("cluttered", n_frames=6)
    truth = synth.generate_truth(spec)
    a = _frames(spec, truth, 6)
    b = _frames(spec, truth, 6)
    assert len(a) == 6
    assert all(x.shape == (480, 640, 3) and x.dtype == np.uint8 for x in a)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    other = dataclasses.replace(spec, seed=spec.seed + 1)
    c = _frames(other, synth.generate_truth(other), 2)
    assert not np.array_equal(a[0], c[0])
    # noise differs from frame to frame
    assert not np.array_equal(a[0], a[1])


@pytest.mark.parametrize("name", ["plain", "mirrored", "lighting", "textured"])
def test_finger_drawn_where_truth_says(name: str) -> None:
    spec = synth.quick_scene(name, n_frames=45)
    truth = synth.generate_truth(spec)
    picks = [0, next(k for k, r in enumerate(truth) if r["key"] == "down") + 2]
    with_hand = _frames(spec, truth, max(picks) + 1)
    without = _frames(spec, truth, max(picks) + 1, draw_hand=False)
    for i in picks:
        frame, bg, row = with_hand[i], without[i], truth[i]
        skin = R.skin_mask(frame)
        P = np.array([row["mcp"], row["pip"], row["dip"], row["tip"]])
        mask = synth.finger_mask(spec, row)
        axis_hits = []
        for a, b in zip(P[:-1], P[1:], strict=True):
            mx, my = np.round((a + b) / 2).astype(int)
            diff = np.abs(frame[my, mx].astype(int) - bg[my, mx].astype(int)).sum()
            assert diff > 40, (name, i, diff)
            assert skin[my, mx], (name, i, frame[my, mx])
            for t in np.linspace(0.1, 0.9, 9):
                x, y = np.round(a + t * (b - a)).astype(int)
                assert mask[y, x]
                axis_hits.append(skin[y, x])
        assert np.mean(axis_hits) >= 0.95
        # the silhouette is finger-sized: about the phalanx widths along its length
        area = mask.sum()
        lengths, widths = np.array(row["lengths"]), np.array(row["widths"])
        nominal = float((lengths * widths).sum())
        assert 0.7 * nominal < area < 1.5 * nominal
        # the background is not skin where the finger is not
        assert R.skin_mask(bg)[mask].mean() < 0.05


def test_distractors_stay_off_the_finger() -> None:
    spec = synth.quick_scene("distractor", n_frames=30, noise_sigma=0.0)
    truth = synth.generate_truth(spec)
    bgs = _frames(spec, truth, 30, draw_hand=False)
    skin_bg = [R.skin_mask(f) for f in bgs]
    assert np.mean([m.mean() for m in skin_bg]) > 0.01  # there are skin-coloured things
    for i in range(0, 30, 5):
        mask = synth.finger_mask(spec, truth[i], hand=True)
        assert skin_bg[i][mask].mean() < 0.01
    info_app = synth.frames._appearance(spec, truth).info
    assert {d["kind"] for d in info_app["distractors"]} == {"hand", "blob", "moving"}


def test_leave_return(standard_truths: dict[str, list[dict]]) -> None:
    spec = synth.STANDARD_SCENES["leave_return"]
    truth = standard_truths["leave_return"]
    vis = np.array([r["visible"] for r in truth])
    down = np.array([r["key"] == "down" for r in truth])
    assert (~vis).sum() >= spec.fps  # away for a while
    assert vis[0] and vis[-1]
    assert not (down & ~vis).any()
    first_away = int(np.argmin(vis))
    assert down[:first_away].any() and down[first_away:].any()  # presses before and after
    info = synth.scene_info(spec, truth)
    assert info["leave"] is not None and info["invisible_frames"]
    # while fully away, the frame is exactly the hand-free frame
    short = synth.quick_scene("leave_return", n_frames=120)
    st = synth.generate_truth(short)
    lv = synth.scene_info(short, st)["leave"]
    away = [r["frame"] for r in st if lv["t_away"] + 0.05 < r["t"] < lv["t_return_start"]]
    assert away
    k = away[len(away) // 2]
    assert not st[k]["visible"]
    a = _frames(short, st, k + 1)[k]
    b = _frames(short, st, k + 1, draw_hand=False)[k]
    assert np.array_equal(a, b)


def test_write_scene_and_read_back(tmp_path: Path) -> None:
    spec = synth.quick_scene("plain", n_frames=30)
    mp4 = synth.write_scene(spec, tmp_path)
    assert mp4 == tmp_path / "plain.mp4" and mp4.exists()
    cap = cv2.VideoCapture(str(mp4))
    n = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        assert frame.shape == (480, 640, 3)
        n += 1
    cap.release()
    assert n == 30
    lines = (tmp_path / "plain.truth.jsonl").read_text().splitlines()
    truth = [json.loads(line) for line in lines]
    assert truth == json.loads(json.dumps(synth.generate_truth(spec)))
    scene = json.loads((tmp_path / "plain.scene.json").read_text())
    for key in (
        "seed",
        "fps",
        "width",
        "height",
        "flex_sign",
        "key_down_onsets",
        "press_intervals",
    ):
        assert key in scene
    assert scene["seed"] == spec.seed and scene["fps"] == spec.fps
    assert scene["key_down_onsets"] == synth.key_down_onsets(truth)
    assert scene["key_down_onsets"]  # the 1 s clip still has a press
    assert scene["spec"]["name"] == "plain"
    assert scene["appearance"]["skin_tone"] == "light"


def test_cli_writes_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli_main(["synth", str(tmp_path), "--scene", "fast_blur", "--frames", "8", "--seed", "3"])
    assert rc == 0
    printed = capsys.readouterr().out.split()
    assert printed == [
        str(tmp_path / "fast_blur.mp4"),
        str(tmp_path / "fast_blur.truth.jsonl"),
        str(tmp_path / "fast_blur.scene.json"),
    ]
    scene = json.loads((tmp_path / "fast_blur.scene.json").read_text())
    assert scene["seed"] == 3 and scene["n_frames"] == 8
    assert len((tmp_path / "fast_blur.truth.jsonl").read_text().splitlines()) == 8


def test_other_sizes_and_rates() -> None:
    spec = synth.quick_scene(
        "plain", n_frames=20, width=320, height=240, finger_length_px=40, fps=15
    )
    truth = synth.generate_truth(spec)
    assert truth[3]["t"] == pytest.approx(3 / 15)
    P = _points(truth)
    assert (P[..., 0] >= 0).all() and (P[..., 0] < 320).all()
    assert (P[..., 1] >= 0).all() and (P[..., 1] < 240).all()
    frame = next(iter(synth.render_frames(spec, truth)))
    assert frame.shape == (240, 320, 3)

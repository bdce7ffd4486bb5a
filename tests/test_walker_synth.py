"""Tests of the synthetic walking videos (walker.synth) and their ground truth."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from walker.body import ANGLE_NAMES, BodyShape, Pose, forward_kinematics
from walker.gait import WalkingModel, contact_pose_shift
from walker.render import render_silhouette
from walker.synth import (
    STANDARD_WALKER_SCENES,
    WalkerSceneSpec,
    generate_truth,
    render_frames,
    render_panorama,
    write_scene,
)

SMALL = replace(STANDARD_WALKER_SCENES["pan_zoom"], n_frames=40, noise_sigma=0.0)


def walker_mask(spec: WalkerSceneSpec, rec: dict, grow: int = 3) -> np.ndarray:
    shape = BodyShape(spec.body_height).scaled(rec["zoom"])
    angles = [rec["angles_deg"][n] for n in ANGLE_NAMES]
    pose = Pose.from_angles(rec["torso"][0], rec["torso"][1], angles)
    sil = render_silhouette(shape, pose, spec.direction, (spec.width, spec.height))
    k = np.ones((2 * grow + 1, 2 * grow + 1), np.uint8)
    return cv2.dilate(sil, k) > 0


def circ(x: np.ndarray, c: float) -> np.ndarray:
    d = np.abs((np.asarray(x) - c) % 1.0)
    return np.minimum(d, 1.0 - d)


# --------------------------------------------------------------------------- scenes


def test_standard_scenes() -> None:
    assert len(STANDARD_WALKER_SCENES) >= 5
    assert {"static_cam", "pan", "pan_zoom", "slow_walker", "fast_walker_noisy"} <= set(
        STANDARD_WALKER_SCENES
    )
    assert {s.direction for s in STANDARD_WALKER_SCENES.values()} == {1, -1}
    assert any(s.pan_follow == 0 for s in STANDARD_WALKER_SCENES.values())
    assert any(s.zoom_end != s.zoom_start for s in STANDARD_WALKER_SCENES.values())
    for name, spec in STANDARD_WALKER_SCENES.items():
        assert spec.name == name
        assert (spec.width, spec.height, spec.fps) == (320, 240, 30.0)
        assert 150 <= spec.n_frames <= 240
        truth = generate_truth(spec)
        assert len(truth.scene["anchor_frames"]) >= 4, name  # >= 3 full cycles
        # the whole walker stays in the frame (a few pixels of tolerance)
        a = truth.arrays
        shape = BodyShape(spec.body_height)
        pts = forward_kinematics(
            shape, Pose(a["torso"][:, 0], a["torso"][:, 1], a["angles"]), spec.direction
        )
        xy = np.stack([pts.joints[k] for k in pts.joints], axis=1)
        assert np.all(xy[..., 0] > -0.02 * spec.width), name
        assert np.all(xy[..., 0] < 1.02 * spec.width), name
        assert np.all((xy[..., 1] > 0) & (xy[..., 1] < spec.height)), name


def test_truth_is_deterministic_and_seeded() -> None:
    a, b = generate_truth(SMALL), generate_truth(SMALL)
    assert a.frames == b.frames and a.scene == b.scene
    c = generate_truth(replace(SMALL, seed=SMALL.seed + 1))
    assert c.frames[10]["angles_deg"] != a.frames[10]["angles_deg"]
    fa = [f for _, f in zip(range(3), render_frames(SMALL, a), strict=False)]
    fb = [f for _, f in zip(range(3), render_frames(SMALL, b), strict=False)]
    for x, y in zip(fa, fb, strict=True):
        np.testing.assert_array_equal(x, y)
        assert x.shape == (240, 320, 3) and x.dtype == np.uint8


@pytest.mark.parametrize("name", list(STANDARD_WALKER_SCENES))
def test_anchor_frames_are_pose_wraps(name: str) -> None:
    spec = STANDARD_WALKER_SCENES[name]
    truth = generate_truth(spec)
    pose = truth.arrays["pose"]
    sc = truth.scene
    tol = 0.5 / min(sc["cycle_durations_frames"]) + 1e-6
    anchors, comps = sc["anchor_frames"], sc["complement_anchor_frames"]
    assert np.all(circ(pose[anchors], 0.0) <= tol)
    assert np.all(circ(pose[comps], 0.5) <= tol)
    wraps = np.flatnonzero(np.diff(pose) < 0) + 1  # first frame of each new cycle
    for w in wraps:
        assert min(abs(w - a) for a in anchors) <= 1
    assert len(anchors) in (len(wraps), len(wraps) + 1)
    # pose 0 is the contact: the prior's pose plus its shift (cgm23's label is re-based)
    assert sc["pose_shift"] == pytest.approx(contact_pose_shift(spec.model))
    assert sc["phase"] == pytest.approx((spec.phase + sc["pose_shift"]) % 1.0)
    assert np.all(circ(truth.arrays["model_pose"] + sc["pose_shift"], pose) < 1e-9)
    # period and phase agree with a line fit of the unwrapped pose against the frame number
    cyc = np.array([f["cycle"] for f in truth.frames])
    slope, intercept = np.polyfit(np.arange(spec.n_frames), pose + cyc, 1)
    assert 1.0 / slope == pytest.approx(sc["period_frames"], rel=0.05)
    assert sc["period_frames"] == pytest.approx(spec.period_frames, rel=0.1)
    # per-frame angles are the model posture plus small departures
    model = WalkingModel.load(spec.model).angles(truth.arrays["model_pose"])
    dep = truth.arrays["angles"] - model
    dep[:, 0] -= spec.direction * truth.arrays["roll_deg"]
    assert np.max(np.abs(dep)) < 6 * max(spec.posture_sigma_deg, 0.1) * 1.2


# --------------------------------------------------------------------------- files and video


def test_write_scene_files_and_video(tmp_path: Path) -> None:
    spec = replace(STANDARD_WALKER_SCENES["pan"], n_frames=24).resized(160, 120)
    video = write_scene(spec, tmp_path)
    assert video == tmp_path / "pan.mp4" and video.exists()
    cap = cv2.VideoCapture(str(video))
    count, shape = 0, None
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        count += 1
        shape = frame.shape
    cap.release()
    assert count == 24 and shape == (120, 160, 3)
    lines = (tmp_path / "pan.truth.jsonl").read_text("utf-8").splitlines()
    assert len(lines) == 24
    rec = json.loads(lines[5])
    assert rec["frame"] == 5 and rec["t"] == pytest.approx(5 / 30, abs=1e-6)
    assert set(rec["angles_deg"]) == set(ANGLE_NAMES)
    assert 0 <= rec["pose"] < 1 and len(rec["torso"]) == 2
    assert np.asarray(rec["homography"]).shape == (3, 3)
    scene = json.loads((tmp_path / "pan.scene.json").read_text("utf-8"))
    for key in (
        "fps",
        "n_frames",
        "period_frames",
        "phase",
        "anchor_frames",
        "complement_anchor_frames",
        "direction",
        "seed",
        "camera",
    ):
        assert key in scene
    assert scene["n_frames"] == 24 and scene["width"] == 160 and scene["direction"] == -1
    assert scene["camera"]["homography"] == "panorama pixels -> frame pixels"


def test_cli_synth(tmp_path: Path) -> None:
    from walker.cli import main

    rc = main(
        [
            "synth",
            str(tmp_path),
            "--scene",
            "static_cam",
            "--scene",
            "slow_walker",
            "--frames",
            "8",
            "--size",
            "128x96",
            "--seed",
            "7",
        ]
    )
    assert rc == 0
    for name in ("static_cam", "slow_walker"):
        scene = json.loads((tmp_path / f"{name}.scene.json").read_text("utf-8"))
        assert (scene["width"], scene["height"], scene["n_frames"], scene["seed"]) == (
            128,
            96,
            8,
            7,
        )
        assert (tmp_path / f"{name}.mp4").exists()
    with pytest.raises(SystemExit):
        main(["synth", str(tmp_path), "--size", "big"])


# --------------------------------------------------------------------------- truth vs pixels


def test_homography_maps_panorama_onto_rendered_background(tmp_path: Path) -> None:
    write_scene(SMALL, tmp_path)
    records = [
        json.loads(s) for s in (tmp_path / f"{SMALL.name}.truth.jsonl").read_text().splitlines()
    ]
    truth = generate_truth(SMALL)
    frames = list(render_frames(SMALL, truth))
    pano = render_panorama(SMALL, truth)
    size = (SMALL.width, SMALL.height)
    for t in (0, 19, 39):
        rec = records[t]
        hom = np.asarray(rec["homography"])
        bg = walker_mask(SMALL, rec) == 0
        warped = cv2.warpPerspective(pano, hom, size, flags=cv2.INTER_LINEAR)
        err = np.abs(warped.astype(float) - frames[t].astype(float))[bg].mean()
        assert err < 1.5, t
        # a homography off by 2 pixels is clearly worse: the check has power
        shifted = np.array([[1, 0, 2.0], [0, 1, 0], [0, 0, 1]]) @ hom
        wrong = cv2.warpPerspective(pano, shifted, size, flags=cv2.INTER_LINEAR)
        assert np.abs(wrong.astype(float) - frames[t].astype(float))[bg].mean() > 3 * err + 2
        # background patches by hand: frame pixels -> panorama pixels through H^-1
        inv = np.linalg.inv(hom)
        errs = []
        for x0 in range(10, SMALL.width - 26, 24):
            for y0 in range(10, SMALL.height - 26, 24):
                if not bg[y0 : y0 + 16, x0 : x0 + 16].all():
                    continue
                gx, gy = np.meshgrid(np.arange(x0, x0 + 16.0), np.arange(y0, y0 + 16.0))
                src_pts = inv @ np.stack([gx.ravel(), gy.ravel(), np.ones(gx.size)])
                mx = (src_pts[0] / src_pts[2]).reshape(gx.shape).astype(np.float32)
                my = (src_pts[1] / src_pts[2]).reshape(gx.shape).astype(np.float32)
                patch = cv2.remap(pano, mx, my, cv2.INTER_LINEAR)
                got = frames[t][y0 : y0 + 16, x0 : x0 + 16]
                errs.append(np.abs(patch.astype(float) - got.astype(float)).mean())
        assert len(errs) > 20 and np.median(errs) < 1.5 and max(errs) < 4.0

    # homography_to_ref: frame t pixel -> frame 0 pixel shows the same scenery
    t = 30
    to_ref = np.asarray(records[t]["homography_to_ref"])
    np.testing.assert_allclose(
        to_ref,
        np.asarray(records[0]["homography"]) @ np.linalg.inv(records[t]["homography"]),
        atol=1e-9,
    )
    back = cv2.warpPerspective(
        frames[0], to_ref, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    )
    valid = cv2.warpPerspective(
        np.full(size[::-1], 255, np.uint8),
        to_ref,
        size,
        flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
    )
    walker0 = cv2.warpPerspective(
        walker_mask(SMALL, records[0]).astype(np.uint8),
        to_ref,
        size,
        flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
    )
    ok = (valid > 0) & (walker0 == 0) & ~walker_mask(SMALL, records[t])
    ok = cv2.erode(ok.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert ok.sum() > 0.3 * ok.size
    err = np.abs(back.astype(float) - frames[t].astype(float))[ok].mean()
    assert err < 3.0


def test_truth_torso_and_angles_match_the_drawn_walker() -> None:
    spec = replace(STANDARD_WALKER_SCENES["static_cam"], n_frames=30, noise_sigma=0.0)
    truth = generate_truth(spec)
    frames = list(render_frames(spec, truth))
    pano = render_panorama(spec, truth)
    size = (spec.width, spec.height)
    for t in (0, 17, 29):
        rec = truth.frames[t]
        bg = cv2.warpPerspective(pano, np.asarray(rec["homography"]), size)
        changed = np.abs(frames[t].astype(int) - bg.astype(int)).max(axis=2) > 40
        inside = walker_mask(spec, rec, grow=2)  # anti-aliased rim: up to ~1.5 px
        tight = walker_mask(spec, rec, grow=0)
        assert changed.sum() > 0.6 * tight.sum()
        assert np.all(~changed | inside)  # every drawn pixel is inside the truth silhouette


def test_occluders_and_a_second_person_change_the_frames_not_the_truth():
    from dataclasses import replace

    from walker.synth import GENERALITY_SCENES, generate_truth, render_frames

    base = replace(GENERALITY_SCENES["room_occluded"], n_frames=3, occluders=(), second_walker=0.0)
    plain = list(render_frames(base, generate_truth(base)))
    occ = replace(base, occluders=((0.5, 0.1, 0.5),))
    two = replace(base, second_walker=0.85)
    for spec in (occ, two):
        truth = generate_truth(spec)
        np.testing.assert_array_equal(truth.arrays["angles"], generate_truth(base).arrays["angles"])
        frames = list(render_frames(spec, truth))
        changed = np.any(frames[0] != plain[0], axis=2)
        assert 50 < changed.sum() < 0.2 * changed.size
    # the object stands where it was asked for: the middle column, on the ground
    changed = np.any(list(render_frames(occ, generate_truth(occ)))[0] != plain[0], axis=2)
    cols = np.flatnonzero(changed.any(axis=0))
    assert abs(cols.mean() - 0.5 * base.width) < 0.05 * base.width
    assert GENERALITY_SCENES["room_two_people"].second_walker > 0

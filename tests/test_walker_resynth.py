"""Video synthesis from the metarepresentation (walker.resynth) and figures (walker.figures)."""

from __future__ import annotations

import io
from dataclasses import replace

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from walker.body import ANGLE_NAMES, BodyShape, Pose, angles_to_dict, forward_kinematics
from walker.figures import (
    RECOGNISED_COLOUR,
    TRACKED_COLOUR,
    OverlayVideoWriter,
    ProgressBar,
    draw_model_contour,
    montage,
    nice_ticks,
    plot_angles,
    write_overlay_video,
)
from walker.gait import WalkingModel
from walker.render import render_edges
from walker.resynth import (
    Metarep,
    build_metarep,
    dominant_period,
    motion_from_model,
    planted_trajectory,
    psnr,
    retimed_motion,
    synthesize,
    walker_mask,
)
from walker.synth import STANDARD_WALKER_SCENES, generate_truth, render_frames

SPEC = replace(STANDARD_WALKER_SCENES["static_cam"], n_frames=60)
HIP = ANGLE_NAMES.index("hip_near")


def _anchor_neighbourhood(scene: dict, n: int) -> list[int]:
    base = scene["anchor_frames"] + scene["complement_anchor_frames"]
    return sorted({j for i in base for j in (i - 1, i, i + 1) if 0 <= j < n})


@pytest.fixture(scope="module")
def static():
    truth = generate_truth(SPEC)
    frames = list(render_frames(SPEC, truth))
    sc = truth.scene
    meta = build_metarep(
        frames,
        (truth.arrays["torso"], truth.arrays["angles"]),
        SPEC.body_height,
        SPEC.direction,
        _anchor_neighbourhood(sc, SPEC.n_frames),
        fps=SPEC.fps,
        period_frames=sc["period_frames"],
        phase=sc["phase"],
    )
    return truth, frames, meta


def _sole_y(shape: BodyShape, torso: np.ndarray, angles: np.ndarray, direction: int) -> float:
    pts = forward_kinematics(shape, Pose(float(torso[0]), float(torso[1]), angles), direction)
    lows = []
    for side in ("near", "far"):
        p0, p1 = pts.parts[f"foot_{side}"]
        ps = shape.parts[f"foot_{side}"]
        lows += [p0[1] + ps.r_start, p1[1] + ps.r_end]
    return max(lows)


# --------------------------------------------------------------------------- resynthesis


def test_resynthesis_psnr_in_the_walker(static):
    truth, frames, meta = static
    out = list(synthesize(meta))
    assert len(out) == SPEC.n_frames
    assert out[0].shape == frames[0].shape and out[0].dtype == np.uint8
    motion = meta.motion()
    inside = [
        psnr(o, f, walker_mask(meta, motion, k))
        for k, (o, f) in enumerate(zip(out, frames, strict=True))
    ]
    whole = [psnr(o, f) for o, f in zip(out, frames, strict=True)]
    assert min(inside) > 20.0, min(inside)  # the walker is clearly recognisable
    assert np.mean(inside) > 22.0
    assert min(whole) > 32.0  # background + walker


def test_background_replacement_keeps_the_walker(static):
    truth, frames, meta = static
    rng = np.random.default_rng(0)
    other = rng.integers(0, 256, (SPEC.height, SPEC.width, 3), dtype=np.uint8)
    motion = meta.motion()
    for k, (orig, new) in enumerate(
        zip(synthesize(meta), synthesize(meta, background=other), strict=True)
    ):
        if k % 15:
            continue
        sil = walker_mask(meta, motion, k).astype(np.uint8)
        inner = cv2.erode(sil, np.ones((3, 3), np.uint8)) > 0
        outer = cv2.dilate(sil, np.ones((5, 5), np.uint8)) == 0
        assert_array_equal(new[inner], orig[inner])  # walker pixels unchanged
        assert_array_equal(new[outer], other[outer])  # the rest is the new background
        assert np.mean(np.any(new[outer] != orig[outer], axis=-1)) > 0.9


def test_background_of_another_size_and_per_frame(static):
    _, _, meta = static
    small = np.full((60, 80, 3), 200, np.uint8)
    frame = next(synthesize(meta, background=small))
    assert frame.shape == (SPEC.height, SPEC.width, 3)
    assert (frame[0, 0] == 200).all()
    frame = next(synthesize(meta, background=lambda k: np.full((240, 320), 7, np.uint8)))
    assert (frame[0, 0] == 7).all()


def test_planted_trajectory_reproduces_the_synthetic_walk(static):
    truth, _, _ = static
    torso = truth.arrays["torso"]
    rel = planted_trajectory(BodyShape(SPEC.body_height), truth.arrays["angles"], SPEC.direction)
    assert rel[0, 0] == 0.0 and np.all(rel[:, 1] < 0)
    assert_allclose(rel - rel[0], torso - torso[0], atol=1e-6)  # static camera: same walk


def test_faster_walk_has_a_shorter_period(static):
    truth, _, meta = static
    faster = retimed_motion(meta, 1.5, n_frames=120)
    assert len(faster) == 120
    period = truth.scene["period_frames"]
    got = dominant_period(faster.angles[:, HIP])
    assert got == pytest.approx(period / 1.5, rel=0.03)
    assert dominant_period(truth.arrays["angles"][:, HIP]) == pytest.approx(period, rel=0.05)
    # feet planted: same stride, so the walker covers ground 1.5x faster
    v0 = (truth.arrays["torso"][-1, 0] - truth.arrays["torso"][0, 0]) / (SPEC.n_frames - 1)
    v1 = (faster.torso[-1, 0] - faster.torso[0, 0]) / (len(faster) - 1)
    assert v1 / v0 == pytest.approx(1.5, rel=0.1)
    # the retimed gait is the walker's own: hip range as in the original
    assert np.ptp(faster.angles[:, HIP]) == pytest.approx(np.ptp(meta.angles[:, HIP]), rel=0.1)
    frames = list(synthesize(meta, motion=faster))
    assert len(frames) == 120
    # the rendered walker moves on: its silhouette's centre follows the torso
    for k in (0, 60, 119):
        ys, xs = np.nonzero(walker_mask(meta, faster, k))
        assert abs(xs.mean() - faster.torso[k, 0]) < 6


def test_another_gait_keeps_the_textures_and_the_ground(static):
    truth, frames, meta = static
    model = WalkingModel.load("schwartz2008_Fast")
    motion = motion_from_model(meta, model, period_frames=26.0, phase=0.0)
    assert len(motion) == meta.n_frames
    assert_allclose(motion.pose, (np.arange(meta.n_frames) / 26.0) % 1.0)
    assert_allclose(motion.angles, model.angles(motion.pose), atol=1e-9)  # static camera
    ground = [_sole_y(meta.shape, meta.torso[k], meta.angles[k], 1) for k in range(meta.n_frames)]
    for k in range(0, len(motion), 7):
        sole = _sole_y(meta.shape, motion.torso[k], motion.angles[k], 1)
        assert sole == pytest.approx(np.median(ground), abs=0.5)
    out = list(synthesize(meta, motion=motion))
    # the clothes are the same: mean colour inside the walker close to the original's
    mask0 = walker_mask(meta, meta.motion(), 0)
    mask1 = walker_mask(meta, motion, 0)
    assert_allclose(out[0][mask1].mean(axis=0), frames[0][mask0].mean(axis=0), atol=20)
    # by default the new gait keeps the original period and phase
    default = motion_from_model(meta, "cgm23")
    assert_allclose(default.pose[:3], (meta.phase + np.arange(3) / meta.period_frames) % 1.0)


def test_metarep_save_and_load(static, tmp_path):
    _, _, meta = static
    meta.save(tmp_path / "meta")
    back = Metarep.load(tmp_path / "meta")
    assert back.size == meta.size and back.direction == meta.direction
    assert back.period_frames == pytest.approx(meta.period_frames)
    assert_allclose(back.angles, meta.angles, atol=1e-4)
    a = next(synthesize(meta))
    b = next(synthesize(back))
    assert np.abs(a.astype(int) - b).max() <= 1


def test_moving_camera_resynthesis():
    spec = replace(STANDARD_WALKER_SCENES["pan_zoom"], n_frames=40)
    truth = generate_truth(spec)
    frames = list(render_frames(spec, truth))
    h_ref = np.array([rec["homography_to_ref"] for rec in truth.frames])
    meta = build_metarep(
        frames,
        (truth.arrays["torso"], truth.arrays["angles"]),
        spec.body_height,
        spec.direction,
        _anchor_neighbourhood(truth.scene, spec.n_frames),
        h_ref,
        heights=spec.body_height * truth.arrays["zoom"],
        period_frames=truth.scene["period_frames"],
        phase=truth.scene["phase"],
    )
    assert meta.background is not None and meta.background.image.shape[1] > spec.width
    motion = meta.motion()
    out = list(synthesize(meta))
    inside = [
        psnr(o, f, walker_mask(meta, motion, k))
        for k, (o, f) in enumerate(zip(out, frames, strict=True))
    ]
    whole = [psnr(o, f) for o, f in zip(out, frames, strict=True)]
    assert min(inside) > 20.0
    assert min(whole) > 26.0
    # a re-animated walker stands on the ground of every frame, camera and zoom included
    new = retimed_motion(meta, 1.2)
    sole_new = [
        _sole_y(BodyShape(new.heights[k]), new.torso[k], new.angles[k], spec.direction)
        for k in range(len(new))
    ]
    sole_old = [
        _sole_y(BodyShape(meta.heights[k]), meta.torso[k], meta.angles[k], spec.direction)
        for k in range(len(new))
    ]
    assert_allclose(sole_new, sole_old, atol=1.5)


# --------------------------------------------------------------------------- measures


def test_psnr_and_period():
    a = np.zeros((4, 4), np.uint8)
    b = a.copy()
    assert psnr(a, b) == float("inf")
    b[0, 0] = 16
    assert psnr(a, b) == pytest.approx(10 * np.log10(255**2 / (256 / 16)))
    mask = np.zeros((4, 4), bool)
    mask[1:] = True
    assert psnr(a, b, mask) == float("inf")
    t = np.arange(150)
    x = np.sin(2 * np.pi * t / 23.3) + 0.3 * np.sin(4 * np.pi * t / 23.3 + 1)
    assert dominant_period(x) == pytest.approx(23.3, rel=0.01)


# --------------------------------------------------------------------------- figures


def test_angle_plot(tmp_path):
    n = 90
    t = np.arange(n)
    tracked = {name: 20 * np.sin(2 * np.pi * t / 30 + i) for i, name in enumerate(ANGLE_NAMES)}
    recognised = {name: np.full(n, 5.0) for name in ANGLE_NAMES}
    path = tmp_path / "fig7.png"
    plot = plot_angles(tracked, recognised, path, size=(900, 1000))
    assert path.stat().st_size > 10_000
    img = cv2.imread(str(path))
    assert img.shape == (1000, 900, 3)
    assert set(plot.panels) == {
        f"{j}_{s}" for j in ("hip", "knee", "ankle", "shoulder", "elbow") for s in ("near", "far")
    }

    def near(image, colour):
        return np.all(np.abs(image.astype(int) - colour) < 40, axis=-1)

    for name, (x0, y0, x1, y1) in plot.panels.items():
        area = img[y0 + 1 : y1, x0 + 1 : x1]
        solid = near(area, TRACKED_COLOUR)
        dashed = near(area, RECOGNISED_COLOUR)
        assert solid.sum() > 200, name  # the curve is drawn inside the plot area
        assert dashed.sum() > 50, name
        # the recognised (constant) curve is dashed: its row has several runs with gaps
        y_lo, y_hi = plot.y_ranges[name]
        row = int(round(y1 - (5.0 - y_lo) / (y_hi - y_lo) * (y1 - y0))) - (y0 + 1)
        line = dashed[row - 1 : row + 2].any(axis=0).astype(int)
        runs = np.count_nonzero(np.diff(line) == 1)
        assert runs >= 8, (name, runs)
        assert 0.3 < line.mean() < 0.85, name
    assert nice_ticks(0, 89)[:2] == (0.0, 100.0)
    lo, hi, ticks = nice_ticks(0, 89, outward=False)
    assert (lo, hi) == (0.0, 89.0) and ticks.tolist() == [0, 20, 40, 60, 80]
    assert plot.x_range == (0.0, 89.0)
    # nothing is drawn outside the panels except text, axes and the legend (no curve colours)
    outside = img.copy()
    for x0, y0, x1, y1 in plot.panels.values():
        outside[y0 : y1 + 1, x0 : x1 + 1] = 255
    outside[-40:] = 255  # legend
    assert near(outside, TRACKED_COLOUR).sum() == 0


def test_angle_plot_with_truth_and_selected_panels(tmp_path):
    n = 40
    data = angles_to_dict(np.random.default_rng(1).normal(0, 10, (n, 12)))
    plot = plot_angles(data, None, tmp_path / "a.png", names=["knee_near"], truth=data)
    assert list(plot.panels) == ["knee_near"]
    with pytest.raises(KeyError):
        plot_angles(data, None, names=["nose"])


@pytest.mark.parametrize("seams", [False, True])
def test_edge_kernel_equals_its_twin(static, seams):
    """draw_edges against render.edges_from_labels, the walker also cut by the frame edge."""
    from walker._kernels import draw_edges, draw_edges_ref
    from walker.render import _LABEL_RANK, _SEAM, render_part_masks

    truth, frames, meta = static
    motion = meta.motion()
    colour = np.array([7, 8, 9], np.uint8)
    w = meta.size[0]
    for k, u in ((5, None), (20, None), (30, 3.0), (40, w - 3.0)):  # the last two: cut
        pose = motion.pose_at(k)
        pose = Pose(pose.u if u is None else u, pose.v, pose.angles)
        labels = render_part_masks(meta.shape, pose, 1, meta.size)
        a, b = frames[k].copy(), frames[k].copy()
        n = draw_edges(labels, _LABEL_RANK, _SEAM, seams, a, colour)
        assert n == draw_edges_ref(labels, _LABEL_RANK, _SEAM, seams, b, colour) > 0
        assert_array_equal(a, b)
        # draw_model_contour draws on the walker's box only: the same frame
        got = draw_model_contour(frames[k], meta.shape, pose, 1, colour=(7, 8, 9), seams=seams)
        assert_array_equal(got, a)


def test_model_contour_overlay_and_video(static, tmp_path):
    truth, frames, meta = static
    motion = meta.motion()
    over = draw_model_contour(frames[10], meta.shape, motion.pose_at(10), 1, colour=(0, 255, 0))
    edges = render_edges(meta.shape, motion.pose_at(10), 1, meta.size) > 0
    assert edges.sum() > 100
    assert (over[edges] == (0, 255, 0)).all()
    assert_array_equal(over[~edges], frames[10][~edges])

    path = tmp_path / "overlay.mp4"
    poses = [motion.pose_at(k) for k in range(12)]
    n = write_overlay_video(path, frames[:12], poses, meta.shape, 1, fps=30.0)
    assert n == 12 and path.stat().st_size > 0
    cap = cv2.VideoCapture(str(path))
    count = 0
    while True:
        ok, img = cap.read()
        if not ok:
            break
        assert img.shape == frames[0].shape
        count += 1
    cap.release()
    assert count == 12
    with OverlayVideoWriter(tmp_path / "b.mp4", 30.0, meta.size) as writer:
        writer.write(frames[0])
        with pytest.raises(ValueError):
            writer.write(frames[0][:100])
    tiles = montage([over, over, over], 2, labels=["a", "b", "c"], path=tmp_path / "m.png")
    assert tiles.shape == (2 * 240 + 3 * 4, 2 * 320 + 3 * 4, 3)
    assert cv2.imread(str(tmp_path / "m.png")).shape == tiles.shape


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar():
    buf = io.StringIO()
    with ProgressBar(5, stream=buf) as bar:
        for _ in range(5):
            bar.update()
    assert buf.getvalue() == ""  # not a terminal: silent

    buf = io.StringIO()
    with ProgressBar(3, stream=buf, label="frames", final_line=True) as bar:
        bar.update(3)
    assert buf.getvalue().startswith("frames: 3/3 in ") and buf.getvalue().count("\n") == 1

    tty = _Tty()
    with ProgressBar(4, stream=tty, label="x", min_interval=0.0) as bar:
        for _ in range(4):
            bar.update()
    text = tty.getvalue()
    assert text.startswith("\rx [") and "4/4" in text and "100%" in text and text.endswith("\n")

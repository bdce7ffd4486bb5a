"""Tracking stage (walker.hwta): planted rotations, planted anchors, synthetic scenes."""

from dataclasses import replace

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from walker import hwta
from walker.body import ANGLE_NAMES, PART_NAMES, BodyShape, Pose, forward_kinematics
from walker.gait import WalkingModel
from walker.hwta import _kernels as k
from walker.hwta.limbs import _Kinematics
from walker.hwta.refine import RefineSettings, refine_angles
from walker.recognize import CanonicalFrame, recognize_walk
from walker.render import render_textured
from walker.stabilize import stabilize_sequence, transform_points
from walker.synth import STANDARD_WALKER_SCENES, clothing, generate_truth, render_frames


def rmse(a, b):
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def angle_array(walk):
    return np.stack([walk.angles_deg[n] for n in ANGLE_NAMES], axis=1)


def frame_errors(got, want):
    """For each true event frame, distance to the nearest reported one."""
    got = np.asarray(got)
    return [int(np.min(np.abs(got - w))) for w in want]


@pytest.fixture(scope="module")
def cgm23():
    return WalkingModel.load("cgm23")


# --------------------------------------------------------------------------- kinematics


@pytest.mark.parametrize("direction", [1, -1])
def test_manipulator_jacobian_matches_finite_differences(cgm23, direction):
    """Points moved rigidly with their parts: d(x, y)/d(state) against central differences."""
    shape = BodyShape(96.0)
    rng = np.random.default_rng(1)
    q = np.r_[40.0, 50.0, cgm23.angles([0.37])[0] + rng.normal(0.0, 3.0, 12)]

    def frames_at(state):
        pose = Pose(state[0], state[1], state[2:])
        return hwta.part_frames(forward_kinematics(shape, pose, direction))

    pts = forward_kinematics(shape, Pose(q[0], q[1], q[2:]), direction)
    part = np.repeat(np.arange(len(PART_NAMES)), 5)
    o, a = frames_at(q)
    local = rng.uniform(-3.0, 12.0, (part.size, 2))  # offsets in each part's frame
    c, s = np.cos(a[part]), np.sin(a[part])
    xy = o[part] + np.stack(
        [c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1]], 1
    )
    jac = hwta.manipulator_jacobian(pts, xy, part, direction)
    eps = 1e-5
    for j in range(hwta.N_STATE):
        dq = np.zeros(hwta.N_STATE)
        dq[j] = eps
        plus = hwta.warp_part_points(xy, part, (o, a), frames_at(q + dq))
        minus = hwta.warp_part_points(xy, part, (o, a), frames_at(q - dq))
        assert_allclose(jac[:, :, j], (plus - minus) / (2 * eps), atol=1e-6)
    # a knee turns only the shank and the foot of its own side
    j_knee = 2 + ANGLE_NAMES.index("knee_near")
    moved = np.abs(jac[:, :, j_knee]).sum(axis=1) > 0
    names = {PART_NAMES[i] for i in part[moved]}
    assert names == {"shank_near", "foot_near"}


@pytest.mark.parametrize("direction", [1, -1])
def test_fast_part_frames_match_forward_kinematics(cgm23, direction):
    geo = CanonicalFrame.for_height(96.0)
    kin = _Kinematics(geo, direction, hwta.joint_limits(cgm23), hwta.TrackSettings())
    rng = np.random.default_rng(2)
    for p in (0.0, 0.3, 0.71):
        q = np.r_[rng.normal(0, 2, 2), cgm23.angles([p])[0] + rng.normal(0.0, 4.0, 12)]
        o, a, pv = kin.frames(q)
        pts = kin.points(q)
        o2, a2 = hwta.part_frames(pts)
        pv2 = np.stack([pts.joints[hwta.PIVOT_JOINTS[n]] for n in ANGLE_NAMES])
        assert_allclose(o, o2, atol=1e-9)
        assert_allclose(np.angle(np.exp(1j * (a - a2))), 0.0, atol=1e-12)
        assert_allclose(pv, pv2, atol=1e-9)


def test_joint_limits(cgm23):
    lo, hi = hwta.joint_limits(cgm23, margin_deg=10.0)
    cycle = cgm23.angles(np.linspace(0, 1, 101))
    assert np.all(cycle >= lo) and np.all(cycle <= hi)
    for name in ("knee_near", "knee_far", "elbow_near", "elbow_far"):
        assert lo[ANGLE_NAMES.index(name)] >= 0.0  # no hyperextension
    assert lo[ANGLE_NAMES.index("knee_near")] == 0.0  # the prior's knee nearly straightens
    lo2, hi2 = hwta.joint_limits(None, 5.0, angles=cycle)
    assert_allclose(hi2, cycle.max(axis=0) + 5.0)


# --------------------------------------------------------------------------- kernels vs NumPy twins


def test_chamfer_ssd_matches_numpy_twin():
    rng = np.random.default_rng(5)
    n_pose, h, w = 4, 20, 24
    md = rng.uniform(0.0, 8.0, (n_pose, h, w)).astype(np.float32)
    mp = rng.uniform(0.0, np.pi, (n_pose, h, w)).astype(np.float32)
    counts = rng.integers(5, 30, n_pose)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    mx = rng.integers(0, w, offsets[-1]).astype(np.int32)
    my = rng.integers(0, h, offsets[-1]).astype(np.int32)
    mo = rng.uniform(0, np.pi, offsets[-1]).astype(np.float32)
    xs = rng.integers(0, w, 50).astype(np.int32)
    ys = rng.integers(0, h, 50).astype(np.int32)
    os_ = rng.uniform(0, np.pi, 50).astype(np.float32)
    dd = rng.uniform(0.0, 8.0, (h, w)).astype(np.float32)
    dp = rng.uniform(0.0, np.pi, (h, w)).astype(np.float32)
    tx0 = np.array([0, 1, -2, 0], np.int64)
    ty0 = np.array([0, 0, 1, -1], np.int64)
    args = (xs, ys, os_, 57, dd, dp, md, mp, mx, my, mo, offsets, tx0, ty0, 2, 4.0, 0.4, 0.3)
    got = k.chamfer_ssd(*args)
    ref = k.chamfer_ssd_ref(*args)
    assert_allclose(got[0], ref[0], rtol=1e-12)
    assert_array_equal(got[1], ref[1])
    assert_array_equal(got[2], ref[2])
    assert np.all((got[0] >= 0) & (got[0] <= 1))


def test_chamfer_ssd_finds_planted_offset():
    """Data edges = model edges moved by (2, -1): matched exactly there."""
    from walker.recognize import distance_phase_maps

    model = np.zeros((30, 30), np.uint8)
    model[8:20, 10] = 255  # a vertical stroke (gradient along x: orientation 0)
    model[14, 11:22] = 255  # a horizontal one (orientation pi / 2)
    orient = np.where(np.arange(30)[None, :] == 10, 0.0, np.pi / 2).astype(np.float32)
    orient = orient * (model > 0)
    data = np.roll(model, (-1, 2), axis=(0, 1))
    data_orient = np.roll(orient, (-1, 2), axis=(0, 1))
    m_dist, m_phase = distance_phase_maps(model, orient)
    d_dist, d_phase = distance_phase_maps(data, data_orient)
    ys, xs = np.nonzero(data)
    my, mx = np.nonzero(model)
    zero = np.zeros(1, np.int64)
    cost, tx, ty = k.chamfer_ssd(
        xs.astype(np.int32),
        ys.astype(np.int32),
        data_orient[ys, xs],
        xs.size,
        d_dist,
        d_phase,
        m_dist[None],
        m_phase[None],
        mx.astype(np.int32),
        my.astype(np.int32),
        orient[my, mx],
        np.array([0, mx.size], np.int64),
        zero,
        zero,
        3,
        4.0,
        0.35,
        0.5,
    )
    assert (tx[0], ty[0]) == (2, -1)
    assert cost[0] == pytest.approx(0.0, abs=1e-12)


def test_flow_residuals_match_numpy_twin():
    rng = np.random.default_rng(3)
    h, w, m = 30, 26, 200
    img = rng.uniform(0, 255, (h, w)).astype(np.float32)
    gx = rng.normal(0, 5, (h, w)).astype(np.float32)
    gy = rng.normal(0, 5, (h, w)).astype(np.float32)
    lab = rng.integers(0, 13, (h, w)).astype(np.uint8)
    ok = rng.random((h, w)) < 0.8
    xy0 = rng.uniform(-2, 28, (m, 2))
    part = rng.integers(0, 12, m).astype(np.int64)
    templ = rng.uniform(0, 255, m)
    o0, o1 = rng.uniform(0, 25, (12, 2)), rng.uniform(0, 25, (12, 2))
    a0, a1 = rng.uniform(-3, 3, 12), rng.uniform(-3, 3, 12)
    pv = rng.uniform(0, 25, (12, 2))
    sgn = hwta.CHAIN_SIGNS * (np.pi / 180)
    args = (xy0, part, templ, o0, a0, o1, a1, pv, sgn, img, gx, gy, lab, ok)
    r, jac, vis = k.flow_residuals(*args)
    r2, jac2, vis2 = k.flow_residuals_ref(*args)
    assert_allclose(r, r2, rtol=1e-9, atol=1e-6)
    assert_allclose(jac, jac2, rtol=1e-9, atol=1e-9)
    assert_array_equal(vis, vis2)


# --------------------------------------------------------------------------- planted rotation

_SS = 4  # supersampling of the planted renderings (a camera integrates over its pixels)


def _render_supersampled(angles, bg_big, textures, height, centre):
    big = render_textured(
        BodyShape(height * _SS),
        Pose(centre[0] * _SS + (_SS - 1) / 2, centre[1] * _SS + (_SS - 1) / 2, angles),
        1,
        bg_big,
        textures,
    )
    size = (bg_big.shape[1] // _SS, bg_big.shape[0] // _SS)
    return cv2.resize(big, size, interpolation=cv2.INTER_AREA)


@pytest.mark.parametrize(
    ("pose", "name", "chain"),
    [
        (0.0, "knee_near", ("hip_near", "knee_near", "ankle_near")),
        (0.5, "knee_near", ("hip_near", "knee_near", "ankle_near")),
        (0.4, "hip_near", ("hip_near", "knee_near", "ankle_near")),
        (0.5, "elbow_near", ("shoulder_near", "elbow_near")),
    ],
)
def test_planted_joint_rotation_is_recovered(cgm23, pose, name, chain):
    """Render the walker at angles a and a + 4 deg on one joint; the manipulator
    least squares over that limb's chain recovers the increment within 0.5 deg."""
    rng = np.random.default_rng(0)
    noise = rng.normal(128, 20, (200 * _SS, 200 * _SS, 3))
    bg = cv2.GaussianBlur(np.clip(noise, 0, 255).astype(np.uint8), (0, 0), 2 * _SS)
    textures = clothing(np.random.default_rng(3))
    a = cgm23.angles([pose])[0]
    b = a.copy()
    j = ANGLE_NAMES.index(name)
    b[j] += 4.0
    f0 = _render_supersampled(a, bg, textures, 90.0, (100.0, 80.0))
    f1 = _render_supersampled(b, bg, textures, 90.0, (100.0, 80.0))
    st = hwta.TrackSettings(blur=(2.0, 1.0), iterations=(4, 4))
    geo = CanonicalFrame.for_height(st.canonical_height, st.margin)
    imgs = hwta.canonical_gray([f0, f1], [[100.0, 80.0]] * 2, 90.0, geo)
    q0 = np.r_[0.0, 0.0, a]
    sd = np.full(hwta.N_STATE, 0.01)  # the rest of the body held where it is
    for n in chain:
        sd[2 + ANGLE_NAMES.index(n)] = 30.0
    step = hwta.limb_step(
        imgs[0],
        q0,
        imgs[1],
        q0,
        1,
        geometry=geo,
        prior_centre=q0,
        prior_information=np.diag(1.0 / sd**2),
        settings=st,
    )
    assert step.state[2 + j] - a[j] == pytest.approx(4.0, abs=0.5)
    assert step.n_pixels > 300
    assert step.residual < 10.0


def test_limb_step_checks_shapes():
    with pytest.raises(ValueError):
        hwta.limb_step(np.zeros((10, 10)), np.zeros(14), np.zeros((10, 10)), np.zeros(14), 1)


# --------------------------------------------------------------------------- events


def test_pose_from_events_and_fusion():
    pose = hwta.pose_from_events([10.0, 40.0], [25.0], 60, 30.0)
    truth = np.mod((np.arange(60) - 10.0) / 30.0, 1.0)
    assert_allclose(pose, truth, atol=1e-12)
    # a cycle of 30 then 34 frames: piecewise linear, complements at the middles
    pose = hwta.pose_from_events([0.0, 30.0, 64.0], [15.0, 47.0], 64, 32.0)
    assert pose[15] == pytest.approx(0.5)
    assert pose[47] == pytest.approx(0.5)
    assert pose[30] == pytest.approx(0.0)
    # fusion: noisy events of AR(1) walks come closer to the truth on average
    from walker.gait import simulate_cycle_durations

    rng = np.random.default_rng(4)
    raw, fused = [], []
    for _ in range(200):
        durs = simulate_cycle_durations(32.5, 0.5, 1.0, 4, rng)
        starts = 5.0 + np.concatenate([[0.0], np.cumsum(durs)])
        mids = starts[:-1] + 0.5 * durs
        obs_a = starts + rng.normal(0, 0.35, starts.size)
        obs_c = mids + rng.normal(0, 0.35, mids.size)
        fa, fc = hwta.fuse_events(obs_a, obs_c, 32.5, 0.5, 1.0, 0.35)
        assert fa.size == starts.size + 2 and fc.size == starts.size + 1
        assert_allclose(fc, 0.5 * (fa[:-1] + fa[1:]))
        raw.append(rmse(obs_a, starts))
        fused.append(rmse(fa[1:-1], starts))
    assert np.mean(fused) < 0.8 * np.mean(raw)
    with pytest.raises(ValueError):
        hwta.pose_from_events([], [], 10, 30.0)


# --------------------------------------------------------------------------- synthetic scenes


@pytest.fixture(scope="module")
def static_cam_90():
    spec = replace(STANDARD_WALKER_SCENES["static_cam"], n_frames=90)
    truth = generate_truth(spec)
    frames = list(render_frames(spec, truth))
    torso = truth.arrays["torso"]
    height = spec.body_height * truth.arrays["zoom"]
    walk = recognize_walk(frames, torso, height, spec.direction, spec.model)
    return spec, truth, frames, torso, height, walk


def test_anchors_located_within_one_frame(static_cam_90, cgm23):
    spec, truth, frames, torso, height, walk = static_cam_90
    anchors = hwta.locate_anchors(frames, torso, height, spec.direction, walk.fit, cgm23)
    assert max(frame_errors(anchors.anchor_frames, truth.scene["anchor_frames"])) <= 1
    want_c = truth.scene["complement_anchor_frames"]
    assert max(frame_errors(anchors.complement_anchor_frames, want_c)) <= 1
    assert len(anchors.anchor_frames) == len(truth.scene["anchor_frames"])
    # sub-frame times: within half a frame of the simulated cycle starts (the labelled
    # contacts, contact_pose_shift cycles before the prior's pose 0 the search finds)
    starts = np.array(truth.scene["cycle_start_frames"])
    starts = starts[(starts > -0.5) & (starts < spec.n_frames - 0.5)]
    shift = truth.scene["pose_shift"] * anchors.period_frames
    assert_allclose(anchors.anchor_times - shift, starts, atol=0.5)
    assert np.all(np.abs(anchors.durations - spec.period_frames) < 3.0)
    pose = anchors.pose(spec.n_frames)  # the prior's pose
    err = (pose - truth.arrays["model_pose"] + 0.5) % 1.0 - 0.5
    assert np.max(np.abs(err)) < 0.02


@pytest.fixture(scope="module")
def static_cam_track(static_cam_90, cgm23):
    spec, truth, frames, torso, height, walk = static_cam_90
    return hwta.track_walk(frames, walk, torso, height, spec.direction, cgm23, refine=None)


def test_tracking_beats_recognition_on_static_cam(static_cam_90, static_cam_track, cgm23):
    """The limb tracker itself (no edge refinement: see the next test)."""
    spec, truth, frames, torso, height, walk = static_cam_90
    res = static_cam_track
    n = spec.n_frames
    assert res.angles.shape == (n, 12) and res.residual.shape == (n,)
    want = truth.arrays["angles"]
    rec, tracked = rmse(angle_array(walk), want), rmse(res.angles, want)
    assert tracked <= 5.0
    assert tracked < rec, (tracked, rec)
    assert max(frame_errors(res.anchors, truth.scene["anchor_frames"])) <= 1
    assert np.mean(np.isfinite(res.residual)) > 0.95
    assert np.nanmax(res.residual) < 30.0
    lo, hi = hwta.joint_limits(cgm23)
    assert np.all(res.angles >= lo - 1e-9) and np.all(res.angles <= hi + 1e-9)
    meta = res.to_meta()
    assert set(meta["angles_deg"]) == set(ANGLE_NAMES)
    assert len(meta["angles_deg"]["knee_near"]) == n
    assert meta["anchor_frames"] == res.anchors
    assert res.ms_per_frame > 0


def test_periodic_departure_continues_the_tracked_gait():
    """The departure from the prior, fitted over the tracked frames, is given at other
    poses (frames where the walker is not seen); too little of the cycle: none."""
    rng = np.random.default_rng(3)
    amp, lag, mean = rng.normal(size=(3, 12))

    def curve(p):
        p = np.asarray(p, dtype=float)[:, None]
        return amp * np.cos(2 * np.pi * (p + lag)) + mean + 0.5 * np.sin(6 * np.pi * p)

    pose = np.arange(70) / 33.0 + 0.2
    fit = hwta.periodic_departure(pose, curve(pose) + 0.01 * rng.normal(size=(70, 12)))
    assert fit is not None and len(fit) == 12
    res = hwta.TrackingResult(
        np.zeros((1, 12)), [], [], np.zeros(1), np.zeros(1), np.zeros((1, 12)), np.zeros((1, 2)),
        departure=fit,
    )  # fmt: skip
    later = np.array([3.1, 3.55, np.nan])
    got = res.departure_at(later)
    assert got.shape == (3, 12)
    assert_allclose(got[:2], curve(later[:2]), atol=0.02)
    assert np.all(got[2] == 0.0)
    assert hwta.periodic_departure(pose[:20], curve(pose[:20])) is None  # 0.6 of a cycle
    assert_array_equal(replace(res, departure=None).departure_at(later), np.zeros((3, 12)))


def test_edge_refinement_on_static_cam_with_exact_heights(static_cam_90, static_cam_track):
    """With the true heights (the capture's run about 2 % high) the refinement's scale
    search picks legs about 2 % too long on this street scene and costs up to a degree
    (measured 0.95 -> 2.14 deg); the correction stays bounded. (``track_walk`` runs it by
    default and clips to the joint limits.)"""
    spec, truth, frames, torso, height, walk = static_cam_90
    res = static_cam_track
    tor = torso + hwta.placement_correction(walk)
    ref = refine_angles(frames, tor, height, spec.direction, res.angles, res.offset, res.pose)
    assert rmse(ref.angles, truth.arrays["angles"]) <= 2.5
    assert 0.96 <= ref.scale <= 1.02
    assert np.all(np.abs(ref.correction) <= RefineSettings().max_correction_deg + 1e-9)


def test_tracking_options_and_given_anchors(static_cam_90, cgm23):
    """Anchors given as frames, one forward pass without resets: still a sane result."""
    spec, truth, frames, torso, height, walk = static_cam_90
    sl = slice(0, 40)
    prior = angle_array(walk)[sl]
    st = hwta.TrackSettings(reset_at_anchors=False, bidirectional=False)
    res = hwta.track_limbs(
        frames[sl], torso[sl], height[sl], spec.direction, prior, [32], settings=st
    )
    assert res.anchors == [32] and res.complement_anchors == []
    assert np.all(np.isnan(res.pose))
    assert_allclose(res.angles[0], prior[0])  # first frame: only a reset point
    assert rmse(res.angles, truth.arrays["angles"][sl]) < 3.0
    with pytest.raises(ValueError):
        hwta.track_limbs(frames[sl], torso[sl], height[sl], spec.direction, prior[:-1], [32])


def test_tracking_beats_recognition_on_stabilised_pan(cgm23):
    """Moving camera: frames registered onto the mosaic canvas (walker.stabilize),
    the true placement carried there by the estimated homographies."""
    spec = replace(STANDARD_WALKER_SCENES["pan"], n_frames=90)
    truth = generate_truth(spec)
    raw = list(render_frames(spec, truth))
    stab = stabilize_sequence(raw)
    frames = [stab.canvas.warp(f, h)[0] for f, h in zip(raw, stab.homographies, strict=True)]
    to_canvas = [stab.canvas.frame_to_canvas(h) for h in stab.homographies]
    torso = np.array(
        [
            transform_points(m, p[None])[0]
            for m, p in zip(to_canvas, truth.arrays["torso"], strict=True)
        ]
    )
    zoom = np.sqrt(np.abs(np.linalg.det(stab.homographies[:, :2, :2])))
    height = spec.body_height * truth.arrays["zoom"] * zoom
    walk = recognize_walk(frames, torso, height, spec.direction, spec.model)
    res = hwta.track_walk(frames, walk, torso, height, spec.direction, cgm23)
    want = truth.arrays["angles"]
    rec, tracked = rmse(angle_array(walk), want), rmse(res.angles, want)
    assert tracked <= 5.0
    assert tracked < rec, (tracked, rec)
    assert max(frame_errors(res.anchors, truth.scene["anchor_frames"])) <= 1
    assert max(frame_errors(res.complement_anchors, truth.scene["complement_anchor_frames"])) <= 1

"""Tests of the articulated walker body (walker.body) and its renderer (walker.render)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from walker.body import (
    ANGLE_NAMES,
    DRAW_ORDER,
    PART_NAMES,
    BodyShape,
    Pose,
    angles_to_array,
    angles_to_dict,
    forward_kinematics,
    forward_kinematics_ref,
)
from walker.render import (
    capsule_polygon,
    capsule_polygons,
    capsule_polygons_ref,
    render_edges,
    render_part_masks,
    render_silhouette,
    render_textured,
    render_textured_ref,
)

SIZE = (320, 240)  # (width, height)


def pose_with(u: float = 160.0, v: float = 100.0, **angles: float) -> Pose:
    a = dict.fromkeys(ANGLE_NAMES, 0.0)
    a.update(angles)
    return Pose.from_angles(u, v, a)


def walking_pose(u: float = 160.0, v: float = 110.0) -> Pose:
    return pose_with(
        u,
        v,
        torso=3,
        hip_near=25,
        hip_far=-12,
        knee_near=5,
        knee_far=20,
        ankle_near=2,
        ankle_far=10,
        shoulder_near=-20,
        shoulder_far=10,
        elbow_near=25,
        elbow_far=45,
    )


# --------------------------------------------------------------------------- names


def test_names_and_orders() -> None:
    assert ANGLE_NAMES == (
        "torso",
        "head",
        "hip_near",
        "hip_far",
        "knee_near",
        "knee_far",
        "ankle_near",
        "ankle_far",
        "shoulder_near",
        "shoulder_far",
        "elbow_near",
        "elbow_far",
    )
    assert len(PART_NAMES) == 12 and sorted(DRAW_ORDER) == sorted(PART_NAMES)
    back, front = DRAW_ORDER.index("torso"), DRAW_ORDER.index("thigh_near")
    assert all(DRAW_ORDER.index(p) < back for p in PART_NAMES if p.endswith("_far"))
    assert all(DRAW_ORDER.index(p) >= front for p in PART_NAMES if p.endswith("_near"))


def test_angle_conversions_round_trip() -> None:
    arr = np.arange(24.0).reshape(2, 12)
    d = angles_to_dict(arr)
    assert list(d) == list(ANGLE_NAMES)
    np.testing.assert_array_equal(angles_to_array(d), arr)
    with pytest.raises(KeyError):
        angles_to_array({"torso": 1.0})
    with pytest.raises(ValueError):
        angles_to_array(np.zeros(11))


# --------------------------------------------------------------------------- kinematics


@pytest.mark.parametrize("direction", [1, -1])
def test_zero_angles_stand_straight(direction: int) -> None:
    shape = BodyShape(100.0)
    pts = forward_kinematics(shape, pose_with(50.0, 40.0), direction)
    j = pts.joints
    chain = ["head_top", "neck", "shoulder", "hip", "knee_near", "ankle_near"]
    for name in chain + ["elbow_near", "wrist_near", "knee_far", "ankle_far", "elbow_far"]:
        assert j[name][0] == pytest.approx(50.0), name
    ys = [j[n][1] for n in chain]
    assert all(a < b for a, b in zip(ys, ys[1:], strict=False))
    # soles at the floor, head top at about one body height above them
    sole = max(j["sole_heel_near"][1], j["sole_toe_near"][1])
    assert sole - j["head_top"][1] == pytest.approx(100.0, abs=1.0)
    # feet point forward, horizontally
    toe, heel = j["toe_near"], j["heel_near"]
    assert np.sign(toe[0] - heel[0]) == direction
    assert abs(toe[1] - heel[1]) < 2.0
    # near and far limbs coincide
    np.testing.assert_allclose(j["ankle_near"], j["ankle_far"])


@pytest.mark.parametrize("direction", [1, -1])
def test_positive_hip_moves_thigh_forward(direction: int) -> None:
    shape = BodyShape(120.0)
    pts = forward_kinematics(shape, pose_with(hip_near=30.0, hip_far=-20.0), direction)
    hip = pts.joints["hip"]
    kn, kf = pts.joints["knee_near"], pts.joints["knee_far"]
    assert np.sign(kn[0] - hip[0]) == direction  # near thigh forward
    assert np.sign(kf[0] - hip[0]) == -direction  # far thigh back
    assert kn[1] > hip[1] and kf[1] > hip[1]
    thigh = shape.parts["thigh_near"].length
    assert kn[0] - hip[0] == pytest.approx(direction * thigh * np.sin(np.deg2rad(30.0)))


@pytest.mark.parametrize("direction", [1, -1])
def test_knee_flexion_bends_shank_backward(direction: int) -> None:
    pts = forward_kinematics(BodyShape(120.0), pose_with(knee_near=40.0), direction)
    knee, ankle = pts.joints["knee_near"], pts.joints["ankle_near"]
    assert np.sign(ankle[0] - knee[0]) == -direction
    assert ankle[1] > knee[1]


@pytest.mark.parametrize("direction", [1, -1])
def test_trunk_arm_and_ankle_signs(direction: int) -> None:
    shape = BodyShape(120.0)
    j = forward_kinematics(shape, pose_with(torso=10.0), direction).joints
    assert np.sign(j["neck"][0] - j["hip"][0]) == direction  # forward lean
    j = forward_kinematics(shape, pose_with(shoulder_near=30.0), direction).joints
    assert np.sign(j["elbow_near"][0] - j["shoulder"][0]) == direction  # arm forward
    j = forward_kinematics(shape, pose_with(elbow_near=90.0), direction).joints
    assert np.sign(j["wrist_near"][0] - j["elbow_near"][0]) == direction  # forearm forward
    assert j["wrist_near"][1] == pytest.approx(j["elbow_near"][1])
    flat = forward_kinematics(shape, pose_with(), direction)
    up = forward_kinematics(shape, pose_with(ankle_near=20.0), direction)
    assert up.joints["toe_near"][1] < flat.joints["toe_near"][1]  # dorsiflexion lifts the toes
    rel = up.absolute_deg["foot_near"] - up.absolute_deg["shank_near"]
    assert rel == pytest.approx(110.0)
    j = forward_kinematics(shape, pose_with(head=20.0), direction).joints
    assert np.sign(j["head_top"][0] - j["neck"][0]) == direction


def test_lengths_preserved_and_batch_matches_single() -> None:
    rng = np.random.default_rng(0)
    shape = BodyShape(150.0)
    n = 50
    angles = rng.uniform(-60, 60, (n, 12))
    u, v = rng.uniform(0, 300, n), rng.uniform(0, 200, n)
    for direction in (1, -1):
        pts = forward_kinematics(shape, Pose(u, v, angles), direction)
        for name in PART_NAMES:
            p0, p1 = pts.parts[name]
            assert p0.shape == (n, 2)
            np.testing.assert_allclose(
                np.linalg.norm(p1 - p0, axis=1), shape.parts[name].length, rtol=1e-12
            )
        np.testing.assert_allclose(pts.joints["centre"], np.c_[u, v])
        single = forward_kinematics(shape, Pose(float(u[7]), float(v[7]), angles[7]), direction)
        for name in PART_NAMES:
            np.testing.assert_allclose(single.parts[name][1], pts.parts[name][1][7])


@pytest.mark.parametrize("batch", [(), (9,), (3, 4)])
def test_forward_kinematics_kernel_equals_numpy_twin(batch: tuple[int, ...]) -> None:
    # walker._kernels.body_points against the NumPy definition: equal bit for bit,
    # the same names, order, shapes (a single pose: (2,) points, scalar angles)
    rng = np.random.default_rng(3)
    shape = BodyShape(137.3)
    angles = rng.uniform(-80, 80, (*batch, 12))
    u, v = rng.uniform(-50, 400, batch), rng.uniform(-50, 300, batch)
    for direction in (1, -1):
        pose = Pose(u, v, angles) if batch else Pose(float(u), float(v), angles)
        got = forward_kinematics(shape, pose, direction)
        ref = forward_kinematics_ref(shape, pose, direction)
        for attr in ("parts", "joints", "absolute_deg"):
            a, b = getattr(got, attr), getattr(ref, attr)
            assert list(a) == list(b)
            for name in b:
                xa, xb = np.asarray(a[name]), np.asarray(b[name])
                assert xa.shape == xb.shape and np.array_equal(xa, xb), (attr, name)
        if not batch:
            p0 = np.stack([ref.parts[n][0] for n in PART_NAMES])
            p1 = np.stack([ref.parts[n][1] for n in PART_NAMES])
            assert np.array_equal(got.part_ends, np.stack([p0, p1]))
    # a scalar centre with a batch of angles broadcasts like the twin
    pose = Pose(5.0, 7.0, angles.reshape(-1, 12))
    a, b = forward_kinematics(shape, pose, 1), forward_kinematics_ref(shape, pose, 1)
    assert np.array_equal(a.joints["toe_far"], b.joints["toe_far"])


def test_capsule_polygons_kernel_equals_numpy_twin() -> None:
    rng = np.random.default_rng(4)
    p0 = rng.uniform(0, 200, (12, 2))
    p1 = p0 + rng.normal(0, 25, (12, 2))
    p1[3] = p0[3]  # coinciding centres
    p1[5] = p0[5] + 0.5  # one disc inside the other
    r0, r1 = rng.uniform(0.25, 12, 12), rng.uniform(0.25, 12, 12)
    for n_arc in (8, 31, 64):
        got = capsule_polygons(p0, p1, r0, r1, n_arc)
        assert np.array_equal(got, capsule_polygons_ref(p0, p1, r0, r1, n_arc))


def test_shape_proportions_and_scaling() -> None:
    shape = BodyShape(200.0)
    p = shape.parts
    assert p["thigh_near"].length == pytest.approx(0.245 * 200)
    assert p["upper_arm_far"].length == pytest.approx(0.186 * 200)
    assert shape.scaled(0.5).parts["shank_near"].length == pytest.approx(0.246 * 100)
    assert shape.radii().shape == (12, 2)
    with pytest.raises(ValueError):
        BodyShape(-1.0)


# --------------------------------------------------------------------------- rendering


def test_capsule_polygon_is_hull_of_two_discs() -> None:
    poly = capsule_polygon((10.0, 10.0), (40.0, 10.0), 6.0, 3.0, n_arc=64)
    area = cv2.contourArea(poly.astype(np.float32))
    # exact hull area: two tangent segments + circular sectors
    length, r0, r1 = 30.0, 6.0, 3.0
    beta = np.arccos((r0 - r1) / length)
    exact = (r0 + r1) * length * np.sin(beta) + r1**2 * beta + r0**2 * (np.pi - beta)
    assert area == pytest.approx(exact, rel=0.01)
    contained = capsule_polygon((0.0, 0.0), (1.0, 0.0), 5.0, 2.0)
    assert np.max(np.hypot(*contained.T)) == pytest.approx(5.0)


def test_silhouette_area_scales_with_height_squared() -> None:
    pose_small = walking_pose(160.0, 110.0)
    a1 = (render_silhouette(BodyShape(60.0), pose_small, 1, SIZE) > 0).sum()
    a2 = (render_silhouette(BodyShape(120.0), pose_small, 1, SIZE) > 0).sum()
    assert a2 / a1 == pytest.approx(4.0, rel=0.05)


@pytest.mark.parametrize("direction", [1, -1])
def test_part_masks_union_is_silhouette_and_depth_order(direction: int) -> None:
    shape = BodyShape(120.0)
    pose = walking_pose()
    labels = render_part_masks(shape, pose, direction, SIZE)
    sil = render_silhouette(shape, pose, direction, SIZE)
    assert labels.dtype == np.uint8 and labels.shape == (240, 320)
    np.testing.assert_array_equal(labels > 0, sil > 0)
    assert set(np.unique(labels)) <= set(range(13))
    # the near upper arm hangs over the torso: it is in front there
    pts = forward_kinematics(shape, pose_with(160.0, 110.0), direction)
    mid = (pts.parts["upper_arm_near"][0] + pts.parts["upper_arm_near"][1]) / 2
    straight = render_part_masks(shape, pose_with(160.0, 110.0), direction, SIZE)
    assert PART_NAMES[straight[int(round(mid[1])), int(round(mid[0]))] - 1] == "upper_arm_near"
    # the far arm is entirely hidden by torso and near arm when both hang straight
    assert PART_NAMES.index("upper_arm_far") + 1 not in np.unique(straight)


def test_edges_lie_on_silhouette_boundary_plus_internal_contours() -> None:
    shape = BodyShape(120.0)
    pose = walking_pose()
    sil = render_silhouette(shape, pose, 1, SIZE) > 0
    edges = render_edges(shape, pose, 1, SIZE) > 0
    boundary = sil & ~cv2.erode(sil.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    boundary4 = sil & ~cv2.erode(
        sil.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    ).astype(bool)
    assert np.all(edges <= sil)  # edges are inside the silhouette
    np.testing.assert_array_equal(edges & boundary4, boundary4)  # the whole outline
    internal = edges & ~boundary
    assert internal.sum() > 50  # limbs in front of the torso / other limbs
    with_seams = render_edges(shape, pose, 1, SIZE, seams=True) > 0
    assert with_seams.sum() > edges.sum()
    assert np.all(edges <= with_seams)


def test_render_textured_draws_parts_on_a_copy() -> None:
    shape = BodyShape(120.0)
    pose = walking_pose()
    frame = np.full((240, 320, 3), 17, np.uint8)
    tex = np.zeros((10, 4, 3), np.uint8)
    tex[5:] = (0, 0, 255)  # end half of the shank red
    appearance = {"torso": (0, 200, 0), "shank_near": tex}
    out = render_textured(shape, pose, 1, frame, appearance, shade=None, ambient=1.0)
    assert np.all(frame == 17) and out.shape == frame.shape and out.dtype == np.uint8
    sil = render_silhouette(shape, pose, 1, SIZE) > 0
    ring = cv2.dilate(sil.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    assert np.all(out[~ring] == 17)  # background untouched
    labels = render_part_masks(shape, pose, 1, SIZE)
    torso = labels == PART_NAMES.index("torso") + 1
    inner = cv2.erode(torso.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    np.testing.assert_allclose(out[inner].mean(axis=0), (0, 200, 0), atol=1.0)
    pts = forward_kinematics(shape, pose, 1)
    knee, ankle = pts.parts["shank_near"]
    x, y = np.round(0.8 * ankle + 0.2 * knee).astype(int)
    assert tuple(out[y, x]) == (0, 0, 255)
    x, y = np.round(0.2 * ankle + 0.8 * knee).astype(int)
    assert tuple(out[y, x]) == (0, 0, 0)


def test_render_textured_kernels_equal_numpy_twin() -> None:
    # walker._kernels.part_shading / blend_part against the NumPy definition: colours,
    # textures, shading, both outlines, both directions, parts cut by the border
    rng = np.random.default_rng(5)
    shape = BodyShape(90.0)
    frame = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    textures = {n: rng.integers(0, 256, (30, 12, 3), dtype=np.uint8) for n in PART_NAMES[::2]}
    for k in range(6):
        pose = Pose(rng.uniform(-10, 170), rng.uniform(-10, 130), rng.uniform(-50, 50, 12))
        for direction, antialias in ((1, True), (-1, False)):
            kw = {"shade": {"thigh_far": 0.75}, "antialias": antialias, "ambient": 0.4}
            app = textures if k % 2 else {"torso": (10, 200, 30)}
            got = render_textured(shape, pose, direction, frame, app, **kw)
            assert np.array_equal(
                got, render_textured_ref(shape, pose, direction, frame, app, **kw)
            )


def test_pose_accepts_mapping_or_array() -> None:
    d = {n: float(i) for i, n in enumerate(ANGLE_NAMES)}
    p = Pose(1.0, 2.0, d)
    np.testing.assert_array_equal(p.angles, np.arange(12.0))
    assert p.angle("knee_far") == 5.0 and p.angles_dict() == d
    assert Pose.from_angles(0, 0).angles.shape == (12,)

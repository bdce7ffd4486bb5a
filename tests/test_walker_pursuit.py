"""Head+torso pursuit: a planted similarity is recovered (walker.pursuit)."""

from __future__ import annotations

import cv2
import helpers
import numpy as np
import pytest

from walker.detect import Detection
from walker.pursuit import (
    HEAD_TORSO_FRACTION,
    head_torso_box,
    register_similarity,
    silhouette_images,
    similarity_matrix,
    similarity_params,
    track_head_torso,
    trunk_mask,
)

SHAPE = (240, 320)
BOX = (130, 70, 60, 90)  # (x, y, w, h) of the template
CENTRE = (160.0, 125.0)  # torso point (x, y)


def texture(rng: np.random.Generator, shape: tuple[int, int], lo: int = 20, hi: int = 235):
    return helpers.texture(rng, shape, lo, hi, discs=8, max_radius=16)


def warp(img: np.ndarray, params, centre=CENTRE) -> np.ndarray:
    """The image moved by pose ``params``: template point X appears at s R (X - c) + c + t."""
    rows, cols = img.shape[:2]
    return cv2.warpAffine(img, similarity_matrix(params, centre)[:2], (cols, rows))


def assert_pose(found, planted) -> None:
    found = np.asarray(found)
    tx, ty, theta, s = planted
    assert abs(found[0] - tx) < 0.5 and abs(found[1] - ty) < 0.5, (found, planted)
    assert abs(found[2] - theta) < 0.5, (found, planted)
    assert abs(found[3] / s - 1.0) < 0.01, (found, planted)


@pytest.fixture(scope="module")
def image() -> np.ndarray:
    return texture(np.random.default_rng(0), SHAPE)


# ----------------------------------------------------------------------------- geometry


def test_similarity_matrix_round_trip():
    for p in [(3.0, -2.0, 10.0, 1.1), (-7.5, 4.0, -10.0, 0.9), (0.0, 0.0, 0.0, 1.0)]:
        m = similarity_matrix(p, CENTRE)
        np.testing.assert_allclose(similarity_params(m, CENTRE), p, atol=1e-12)
        # the centre moves by t
        moved = m @ np.array([*CENTRE, 1.0])
        np.testing.assert_allclose(moved[:2], np.array(CENTRE) + p[:2], atol=1e-12)


def test_positive_theta_turns_x_toward_y():
    m = similarity_matrix((0, 0, 90.0, 1.0), (0.0, 0.0))
    np.testing.assert_allclose(m @ [1.0, 0.0, 1.0], [0.0, 1.0, 1.0], atol=1e-12)


def test_head_torso_box():
    top = round(100 * HEAD_TORSO_FRACTION)
    assert head_torso_box((10, 20, 40, 100)) == (10, 20, 40, top)
    assert head_torso_box((10, 20, 40, 100), 0.55) == (10, 20, 40, 55)
    mask = np.zeros((200, 200), bool)
    mask[20:120, 25:45] = True  # trunk + legs, 20 wide
    mask[40:44, 10:25] = True  # an arm stretched forward
    assert head_torso_box((10, 20, 35, 100), mask=mask) == (23, 20, 22, top)
    with pytest.raises(ValueError):
        head_torso_box((0, 0, 0, 10))


def test_trunk_mask_removes_thin_limbs():
    mask = np.zeros((200, 120), bool)
    mask[20:110, 50:70] = True  # trunk, 20 wide
    mask[40:45, 10:50] = True  # arm, 5 wide
    trunk = trunk_mask(mask, body_height=180)
    assert trunk[60, 60] and not trunk[42, 20]


# ----------------------------------------------------------------------------- one registration


@pytest.mark.parametrize(
    "planted",
    [
        (5.3, -3.2, 10.0, 1.1),
        (-4.1, 2.7, -10.0, 0.9),
        (0.4, 0.2, 2.0, 1.0),
        (12.0, 9.0, -6.0, 1.06),
    ],
)
def test_register_similarity_recovers_planted_pose(image, planted):
    moved = warp(image, planted)
    fit = register_similarity(image, moved, BOX, centre=CENTRE)
    assert_pose(fit.params, planted)
    assert fit.ncc > 0.98
    assert fit.coverage == pytest.approx(1.0)
    np.testing.assert_allclose(fit.matrix, similarity_matrix(fit.params, CENTRE))


def test_register_similarity_with_colour_and_default_centre(image):
    colour = cv2.merge([image, image, image])
    planted = (2.0, -1.5, 4.0, 1.03)
    box_centre = (BOX[0] + (BOX[2] - 1) / 2, BOX[1] + (BOX[3] - 1) / 2)
    moved = warp(colour, planted, centre=box_centre)
    fit = register_similarity(colour, moved, BOX)
    assert_pose(fit.params, planted)


def test_register_similarity_input_validation(image):
    with pytest.raises(ValueError, match="shapes differ"):
        register_similarity(image, image[:-1], BOX)
    with pytest.raises(ValueError, match="too small"):
        register_similarity(image, image, (0, 0, 3, 3))
    with pytest.raises(ValueError, match="levels"):
        register_similarity(image, image, BOX, levels=0)


# ----------------------------------------------------------------------------- sequences


def planted_path(n: int) -> list[tuple[float, float, float, float]]:
    """Pan 40 px right and 10 px up, turn to +10 degrees and back, grow 10%."""
    return [
        (40.0 * f, -10.0 * f, 10.0 * np.sin(np.pi * f), 1.0 + 0.1 * f)
        for f in np.linspace(0.0, 1.0, n)
    ]


@pytest.mark.parametrize("update_template", [False, True])
@pytest.mark.parametrize("camera", [False, True])
def test_track_recovers_planted_similarity_sequence(image, update_template, camera):
    path = planted_path(30)
    frames = [warp(image, p) for p in path]
    # with ``camera`` the motion is told as a camera zoom/roll (frame -> reference)
    homs = np.array([np.linalg.inv(similarity_matrix(p, CENTRE)) for p in path])
    pur = track_head_torso(
        frames,
        BOX,
        centre=CENTRE,
        update_template=update_template,
        homographies=homs if camera else None,
    )
    assert pur.template_index == 0
    assert pur.status[0] == "template"
    assert set(pur.status[1:]) == {"tracked"}
    for found, planted in zip(pur.params, path, strict=True):
        assert_pose(found, planted)
    # the torso centre is c + t
    np.testing.assert_allclose(pur.torso, pur.params[:, :2] + np.array(CENTRE))
    assert pur.matrices.shape == (30, 3, 3)
    assert (pur.ncc > 0.95).all()


def test_track_backward_from_a_middle_template(image):
    path = planted_path(21)
    frames = [warp(image, p) for p in path]
    ref = similarity_matrix(path[10], CENTRE)
    box_10 = (160, 62, 60, 90)  # roughly where the template went in frame 10
    centre_10 = tuple((ref @ np.array([*CENTRE, 1.0]))[:2])
    pur = track_head_torso(frames, box_10, centre=centre_10, template_index=10)
    for i in (0, 5, 15, 20):
        rel = similarity_matrix(path[i], CENTRE) @ np.linalg.inv(ref)
        assert_pose(pur.params[i], similarity_params(rel, centre_10))


def test_track_object_over_a_different_background():
    """The template mask keeps the static background out of the fit."""
    rng = np.random.default_rng(1)
    background = texture(rng, SHAPE)
    skin = texture(np.random.default_rng(2), SHAPE, 60, 200)
    body = np.zeros(SHAPE, np.uint8)
    cv2.ellipse(body, (160, 85), (13, 16), 0, 0, 360, 255, -1)  # head
    cv2.rectangle(body, (140, 100), (180, 170), 255, -1)  # trunk
    path = planted_path(25)
    frames, masks = [], []
    for p in path:
        m = warp(body, p) > 127
        f = background.copy()
        f[m] = warp(skin, p)[m]
        frames.append(f)
        masks.append(m)
    box = (128, 64, 64, 110)  # includes plenty of background around the body
    pur = track_head_torso(frames, box, centre=CENTRE, template_mask=masks[0])
    for found, planted in zip(pur.params, path, strict=True):
        assert_pose(found, planted)


def make_detection(mask: np.ndarray) -> Detection:
    rows, cols = np.nonzero(mask)
    bbox = (int(cols.min()), int(rows.min()), int(np.ptp(cols) + 1), int(np.ptp(rows) + 1))
    return Detection(bbox, mask, (float(cols.mean()), float(rows.mean())), int(mask.sum()), 1.0)


def test_detection_reinitialises_after_an_occlusion(image):
    """A frame of noise and a jump: the detection puts the pursuit back on track."""
    path = planted_path(16)
    path[9:] = [(p[0] + 25.0, p[1] + 12.0, p[2], p[3]) for p in path[9:]]  # sudden jump
    body = np.zeros(SHAPE, np.uint8)
    cv2.rectangle(body, (125, 60), (195, 230), 255, -1)  # the whole "walker"
    frames, dets = [], []
    for p in path:
        frames.append(warp(image, p))
        dets.append(make_detection(warp(body, p) > 127))
    frames[8] = texture(np.random.default_rng(5), SHAPE)  # occluded: nothing matches
    pur = track_head_torso(frames, BOX, centre=CENTRE, detections=dets, appearance="gray")
    assert pur.status[8] in ("detection", "reinit")
    assert pur.status[9] in ("reinit", "tracked")
    for i in [*range(1, 8), *range(10, 16)]:
        assert pur.status[i] == "tracked", (i, pur.status[i])
        assert_pose(pur.params[i], path[i])


def test_prediction_without_detections(image):
    path = planted_path(10)
    frames = [warp(image, p) for p in path]
    frames[5] = np.full(SHAPE, 128, np.uint8)  # a blank frame, no detection to help
    pur = track_head_torso(frames, BOX, centre=CENTRE)
    assert pur.status[5] == "predicted"
    assert np.abs(pur.params[5, :2] - np.array(path[5][:2])).max() < 3.0  # extrapolated
    for i in (6, 7, 8, 9):
        assert_pose(pur.params[i], path[i])


def test_silhouette_appearance_tracks_a_textureless_walker():
    """A uniform walker on a changing background: only its outline can be registered."""
    rng = np.random.default_rng(6)
    body = np.zeros(SHAPE, np.uint8)
    cv2.ellipse(body, (160, 80), (12, 15), 0, 0, 360, 255, -1)
    cv2.rectangle(body, (142, 95), (178, 165), 255, -1)
    cv2.rectangle(body, (144, 165), (156, 225), 255, -1)
    cv2.rectangle(body, (164, 165), (176, 225), 255, -1)
    # whole-pixel steps: the planted outline is a binary mask
    path = [(-3.0 * i, float(i % 3), 0.0, 1.0) for i in range(20)]
    frames, dets = [], []
    for p in path:
        m = warp(body, p) > 127
        f = texture(rng, SHAPE)  # the background changes from frame to frame
        f[m] = 128
        frames.append(f)
        dets.append(make_detection(m))
    images = silhouette_images(dets, SHAPE)
    assert images[0].dtype == np.uint8 and images[0].max() == 255
    pur = track_head_torso(frames, detections=dets)  # auto: silhouette
    assert pur.box[1] == dets[0].bbox[1]
    for found, planted in zip(pur.params, path, strict=True):
        assert abs(found[0] - planted[0]) < 0.5 and abs(found[1] - planted[1]) < 0.5
    gray = track_head_torso(frames, detections=dets, appearance="gray")
    assert sum(s != "tracked" for s in gray.status[1:]) > 0  # grey levels do not do it


def test_track_input_validation(image):
    frames = [image, image]
    with pytest.raises(ValueError, match="no frames"):
        track_head_torso([], BOX)
    with pytest.raises(ValueError, match="detections"):
        track_head_torso(frames, BOX, detections=[None])
    with pytest.raises(ValueError, match="give a box"):
        track_head_torso(frames)
    with pytest.raises(ValueError, match="appearance"):
        track_head_torso(frames, BOX, appearance="colour")
    with pytest.raises(ValueError, match="needs detections"):
        track_head_torso(frames, BOX, appearance="silhouette")
    with pytest.raises(IndexError):
        track_head_torso(frames, BOX, template_index=2)


def test_silhouette_images_equal_the_whole_frame_blur():
    # silhouette_images blurs each mask's box only: the same image as the whole
    # frame's blur, for masks inside the frame and cut by every border
    rng = np.random.default_rng(0)
    shape = (90, 120)
    dets = [None]
    for x0, y0, w, h in ((40, 30, 20, 40), (-5, 10, 30, 50), (100, -8, 30, 40), (0, 60, 120, 40)):
        m = np.zeros(shape, bool)
        ys, xs = slice(max(y0, 0), y0 + h), slice(max(x0, 0), x0 + w)
        m[ys, xs] = rng.random(m[ys, xs].shape) > 0.3
        dets.append(Detection((0, 0, 1, 1), m, (0.0, 0.0), 1, 1.0))
    dets.append(Detection((0, 0, 1, 1), np.zeros(shape, bool), (0.0, 0.0), 0, 0.0))
    for sigma in (0.8, 1.5, 2.5):
        for d, img in zip(dets, silhouette_images(dets, shape, sigma), strict=True):
            full = np.zeros(shape, np.uint8) if d is None else d.mask.view(np.uint8) * np.uint8(255)
            assert np.array_equal(img, cv2.GaussianBlur(full, (0, 0), sigma))


@pytest.mark.parametrize("case", ["plain", "masked", "few", "flat"])
def test_lk_normal_equations_kernel_matches_numpy(case):
    """register's per-iteration statistics: the kernel against its NumPy twin."""
    from walker._kernels import lk_normal_equations, lk_normal_equations_ref

    rng = np.random.default_rng(37)
    n = 600
    warped = rng.integers(0, 256, n).astype(np.uint8)
    tvec = 0.6 * warped + rng.normal(0.0, 9.0, n) + 20.0
    w = np.ones(n)
    if case == "masked":
        w[rng.random(n) < 0.4] = 0.0
    elif case == "few":
        w[11:] = 0.0
    elif case == "flat":
        warped[:] = 77
    sd = rng.normal(0.0, 3.0, (n, 4))
    got = lk_normal_equations(warped, w, tvec, sd, 1.345, h1 := np.empty((4, 4)), r1 := np.empty(4))
    want = lk_normal_equations_ref(
        warped, w, tvec, sd, 1.345, h2 := np.empty((4, 4)), r2 := np.empty(4)
    )
    assert got[0] == want[0] == {"plain": 0, "masked": 0, "few": 1, "flat": 2}[case]
    np.testing.assert_allclose(got[1:], want[1:], rtol=1e-12, atol=1e-12)
    if got[0] == 0:
        np.testing.assert_allclose(h1, h2, rtol=1e-11)
        np.testing.assert_allclose(r1, r2, rtol=1e-11, atol=1e-9)


@pytest.mark.parametrize("case", ["inside", "leaving", "no_prior", "flat"])
def test_lk_iteration_kernel_matches_numpy(case):
    """register's iteration after the warp: the kernel against its NumPy twin."""
    from walker._kernels import lk_iteration, lk_iteration_ref

    rng = np.random.default_rng(41)
    th, tw = 20, 14
    n = th * tw
    jj, ii = np.meshgrid(np.arange(tw, dtype=float), np.arange(th, dtype=float))
    coords = np.stack([jj.ravel(), ii.ravel(), np.ones(n)], axis=1)
    corners = np.array([[0, 0, 1], [tw - 1, 0, 1], [tw - 1, th - 1, 1], [0, th - 1, 1.0]])
    warped = rng.integers(0, 256, n).astype(np.uint8)
    if case == "flat":
        warped[:] = 9
    tvec = 0.8 * warped + rng.normal(0.0, 6.0, n)
    weight = (rng.random(n) < 0.9).astype(float)
    sd = rng.normal(0.0, 4.0, (n, 4))
    ang, s = 0.03, 1.02
    a0 = np.array(
        [
            [s * np.cos(ang), -s * np.sin(ang), 5.3],
            [s * np.sin(ang), s * np.cos(ang), 2.1],
            [0, 0, 1.0],
        ]
    )
    if case == "leaving":
        a0[0, 2] = -4.0  # the patch's left columns fall outside the frame
    use = 0.0 if case == "no_prior" else 1.0
    prior = np.array([use, 1 / 0.02**2, 1 / 0.05**2, 0.01, -0.02, 0.01, 25.0])
    geom = np.array([(tw - 1) / 2, (th - 1) / 2, 12.0, 0.03])
    a1, a2 = a0.copy(), a0.copy()
    got = lk_iteration(
        warped,
        a1,
        weight,
        coords,
        corners,
        tvec,
        sd,
        1.345,
        (60, 40),
        prior,
        geom,
        np.empty(n + 24),
    )
    want = lk_iteration_ref(
        warped, a2, weight, coords, corners, tvec, sd, 1.345, (60, 40), prior, geom, None
    )
    assert got[0] == want[0] == (4 if case == "flat" else 0)
    np.testing.assert_allclose(got[1], want[1], rtol=1e-12)
    if got[0] <= 2:
        np.testing.assert_allclose(got[2], want[2], rtol=1e-12)
        np.testing.assert_allclose(a1, a2, rtol=1e-10, atol=1e-12)
        assert not np.array_equal(a1, a0)
    if case == "leaving":
        assert got[1] < weight.sum()

"""Camera stabilisation: planted homographies are recovered (walker.stabilize)."""

from __future__ import annotations

from pathlib import Path

import cv2
import helpers
import numpy as np
import pytest

from walker.stabilize import (
    Canvas,
    estimate_homography,
    stabilize_sequence,
    to_gray,
    transform_points,
)

CLIP = helpers.SHARED_DATA / "footage" / "walker" / "sports2d_demo" / "demo.mp4"


def texture(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    radius = max(5, min(shape) // 10)
    return helpers.texture(rng, shape, 30, 225, discs=12, max_radius=radius, disc_range=(0, 255))


def corners(shape: tuple[int, int]) -> np.ndarray:
    rows, cols = shape
    return np.array([[0, 0], [cols - 1, 0], [cols - 1, rows - 1], [0, rows - 1]], float)


def corner_error(h_est: np.ndarray, h_true: np.ndarray, shape: tuple[int, int]) -> float:
    """Largest distance between frame corners mapped by two homographies, pixels."""
    c = corners(shape)
    return float(np.abs(transform_points(h_est, c) - transform_points(h_true, c)).max())


def similarity_about(
    centre: tuple[float, float], angle_deg: float, scale: float, shift: tuple[float, float]
) -> np.ndarray:
    cx, cy = centre
    th = np.radians(angle_deg)
    lin = scale * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    h = np.eye(3)
    h[:2, :2] = lin
    h[:2, 2] = np.array([cx + shift[0], cy + shift[1]]) - lin @ np.array([cx, cy])
    return h


def camera_frames(
    world: np.ndarray, cameras: list[np.ndarray], shape: tuple[int, int]
) -> list[np.ndarray]:
    """Frame ``i`` shows world point ``cameras[i] @ (x, y, 1)`` at its pixel ``(x, y)``."""
    rows, cols = shape
    return [
        cv2.warpPerspective(world, c, (cols, rows), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        for c in cameras
    ]


@pytest.fixture(scope="module")
def world() -> np.ndarray:
    return texture(np.random.default_rng(7), (720, 960))


# ----------------------------------------------------------------------------- single pairs


@pytest.mark.parametrize("work_size", [320, None])
@pytest.mark.parametrize("refine_ecc", [False, True])
def test_known_homography_recovered(world, work_size, refine_ecc):
    shape = (240, 320)
    offset = np.array([[1.0, 0, 300], [0, 1.0, 200], [0, 0, 1]])
    ref_cam = offset
    # planted cur -> ref map: rotation, zoom, shift and a little perspective
    h_true = similarity_about((160, 120), 3.0, 1.04, (5.3, -3.7))
    h_true[2, :2] = [2e-5, -3e-5]
    cur_cam = ref_cam @ h_true
    ref, cur = camera_frames(world, [ref_cam, cur_cam], shape)
    h, info = estimate_homography(ref, cur, work_size=work_size, refine_ecc=refine_ecc)
    assert info.ok
    assert info.n_inliers >= 40
    assert h[2, 2] == pytest.approx(1.0)
    assert corner_error(h, h_true, shape) < 0.5
    if refine_ecc:
        assert info.ecc is not None and info.ecc > 0.95


def test_known_homography_at_640x480_downscaled(world):
    shape = (480, 640)
    ref_cam = np.array([[1.0, 0, 150], [0, 1.0, 100], [0, 0, 1]])
    h_true = similarity_about((320, 240), -2.0, 0.97, (-8.0, 6.5))
    h_true[2, :2] = [-1e-5, 1.5e-5]
    ref, cur = camera_frames(world, [ref_cam, ref_cam @ h_true], shape)
    h, info = estimate_homography(ref, cur, work_size=320)
    assert info.ok
    assert corner_error(h, h_true, shape) < 0.5


def test_identity_for_identical_frames(world):
    frame = world[100:340, 200:520].copy()
    h, info = estimate_homography(frame, frame.copy())
    assert info.ok
    assert corner_error(h, np.eye(3), frame.shape) < 0.05
    assert info.rms_px < 0.05


def test_colour_frames_are_accepted(world):
    grey = world[100:340, 200:520]
    colour = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    shifted = np.ascontiguousarray(np.roll(colour, (2, -3), axis=(0, 1)))
    h, info = estimate_homography(colour, shifted)
    assert info.ok
    # cur pixel (x, y) shows ref pixel (x + 3, y - 2)
    assert corner_error(h, np.array([[1, 0, 3.0], [0, 1, -2.0], [0, 0, 1]]), grey.shape) < 0.1


def test_mask_selects_which_motion_is_estimated():
    """``mask`` (True = ignore) decides between the background's and a mover's motion."""
    rng = np.random.default_rng(3)
    shape = (240, 320)
    background = texture(rng, (300, 400))
    mover = texture(np.random.default_rng(4), (300, 400))
    region = np.zeros(shape, bool)
    region[40:200, 90:230] = True  # a big "walker", 29% of the frame
    ref = background[20:260, 20:340].copy()
    ref[region] = mover[20:260, 20:340][region]
    # the camera pans by (+4, -2); the mover also travels by (-7, +3) in the frame
    cur = background[18:258, 24:344].copy()
    cur_region = np.roll(region, (3, -7), axis=(0, 1))
    cur[cur_region] = mover[17:257, 27:347][cur_region]
    h_bg, info_bg = estimate_homography(ref, cur, mask=cur_region, ref_mask=region)
    assert info_bg.ok
    pan = np.array([[1, 0, 4.0], [0, 1, -2.0], [0, 0, 1]])  # cur (x, y) = ref (x + 4, y - 2)
    assert corner_error(h_bg, pan, shape) < 0.3
    h_mv, info_mv = estimate_homography(ref, cur, mask=~cur_region, ref_mask=~region)
    assert info_mv.ok
    follow = np.array([[1, 0, 7.0], [0, 1, -3.0], [0, 0, 1]])
    assert corner_error(h_mv, follow, shape) < 0.3


def test_init_guess_recovers_large_motion(world):
    shape = (240, 320)
    ref_cam = np.array([[1.0, 0, 300], [0, 1.0, 200], [0, 0, 1]])
    h_true = similarity_about((160, 120), 1.0, 1.0, (70.0, -45.0))  # beyond the LK pyramid
    ref, cur = camera_frames(world, [ref_cam, ref_cam @ h_true], shape)
    guess = similarity_about((160, 120), 0.0, 1.0, (66.0, -41.0))
    h, info = estimate_homography(ref, cur, init=guess)
    assert info.ok
    assert corner_error(h, h_true, shape) < 0.5


def test_featureless_images_fail_cleanly():
    flat = np.full((120, 160), 128, np.uint8)
    h, info = estimate_homography(flat, flat)
    assert not info.ok
    np.testing.assert_array_equal(h, np.eye(3))


def test_input_validation():
    a = np.zeros((64, 64), np.uint8)
    with pytest.raises(ValueError, match="shapes differ"):
        estimate_homography(a, np.zeros((64, 65), np.uint8))
    with pytest.raises(TypeError, match="uint8"):
        estimate_homography(a.astype(np.float32), a)
    with pytest.raises(ValueError, match="mask shape"):
        estimate_homography(a, a, mask=np.zeros((10, 10), bool))
    with pytest.raises(ValueError, match="init"):
        estimate_homography(a, a, init=np.eye(2))
    with pytest.raises(ValueError, match="no frames"):
        stabilize_sequence([])
    with pytest.raises(IndexError):
        stabilize_sequence([a, a], ref_index=5)
    with pytest.raises(ValueError, match="walker masks"):
        stabilize_sequence([a, a], walker_masks=[None])


def test_to_gray():
    colour = np.zeros((4, 5, 3), np.uint8)
    colour[..., 2] = 255  # pure red in BGR
    assert to_gray(colour).shape == (4, 5)
    assert to_gray(colour)[0, 0] == 76  # 0.299 * 255
    with pytest.raises(ValueError):
        to_gray(np.zeros((4, 5, 2), np.uint8))


# ----------------------------------------------------------------------------- sequences


def pan_zoom_cameras(n: int, shape: tuple[int, int]) -> list[np.ndarray]:
    """A pan of 220 px with a 20% zoom in and out and a 4 degree roll."""
    rows, cols = shape
    cams = []
    for i in range(n):
        f = i / (n - 1)
        zoom = 1.0 + 0.2 * np.sin(np.pi * f)
        roll = 4.0 * np.sin(2 * np.pi * f)
        centre = (cols + 220.0 * f, rows + 40.0 * np.sin(2 * np.pi * f))
        cam = np.array([[1, 0, centre[0]], [0, 1, centre[1]], [0, 0, 1.0]])
        cam = cam @ similarity_about((0, 0), roll, 1.0 / zoom, (0, 0))
        cam = cam @ np.array([[1, 0, -cols / 2], [0, 1, -rows / 2], [0, 0, 1.0]])
        cams.append(cam)
    return cams


def test_sequence_of_pans_and_zooms_with_bounded_drift(world):
    shape = (240, 320)
    cams = pan_zoom_cameras(60, shape)
    frames = camera_frames(world, cams, shape)
    result = stabilize_sequence(frames)
    assert result.homographies.shape == (60, 3, 3)
    np.testing.assert_allclose(result.homographies[0], np.eye(3))
    errors = [
        corner_error(result.homographies[i], np.linalg.inv(cams[0]) @ cams[i], shape)
        for i in range(60)
    ]
    assert all(info.ok for info in result.infos)
    assert max(errors) < 1.0, errors
    assert len(result.keyframes) > 1  # the zoom forced new keyframes
    # the canvas holds every frame
    c = corners(shape)
    for h in result.homographies:
        p = transform_points(result.canvas.frame_to_canvas(h), c)
        assert p.min() >= -1.0
        assert np.all(p.max(axis=0) <= np.array(result.canvas.shape[::-1]))


def test_reference_in_the_middle(world):
    shape = (240, 320)
    cams = pan_zoom_cameras(21, shape)
    frames = camera_frames(world, cams, shape)
    result = stabilize_sequence(frames, ref_index=10)
    np.testing.assert_allclose(result.homographies[10], np.eye(3))
    for i in (0, 5, 15, 20):
        truth = np.linalg.inv(cams[10]) @ cams[i]
        assert corner_error(result.homographies[i], truth, shape) < 1.0


def test_fixed_camera_gives_identity_despite_a_mover(world):
    rng = np.random.default_rng(11)
    shape = (240, 320)
    base = world[200:440, 300:620]
    blob = texture(np.random.default_rng(12), (80, 40))
    frames = []
    for i in range(30):
        f = base.astype(np.int16) + rng.integers(-3, 4, base.shape)
        x = 250 - 6 * i
        f[120:200, x : x + 40] = blob
        frames.append(np.clip(f, 0, 255).astype(np.uint8))
    result = stabilize_sequence(frames)
    assert result.keyframes == [0]
    assert max(corner_error(h, np.eye(3), shape) for h in result.homographies) < 0.3
    assert result.canvas == Canvas(shape=shape, offset=(0.0, 0.0))


def test_stabilised_frames_line_up_on_the_canvas(world):
    shape = (240, 320)
    cams = pan_zoom_cameras(12, shape)
    frames = camera_frames(world, cams, shape)
    result = stabilize_sequence(frames)
    ref_img, ref_valid = result.warp(frames[0], 0)
    img, valid = result.warp(frames[5], 5)
    both = ref_valid & valid
    both = cv2.erode(both.view(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert both.sum() > 0.3 * frames[0].size
    diff = np.abs(ref_img.astype(int) - img.astype(int))[both]
    assert np.median(diff) < 6


def test_walker_masks_are_used(world):
    """A large mover covering half the frame is ignored when masked."""
    shape = (240, 320)
    mover = texture(np.random.default_rng(5), (240, 200))
    cams = [np.array([[1.0, 0, 300 + 3 * i], [0, 1.0, 200], [0, 0, 1]]) for i in range(10)]
    frames = camera_frames(world, cams, shape)
    masks = []
    for i, f in enumerate(frames):
        m = np.zeros(shape, bool)
        x = 20 + 8 * i
        m[:, x : x + 170] = True
        f[m] = mover[:, :170][:, : m.sum(axis=1)[0]].ravel()
        masks.append(m)
    result = stabilize_sequence(frames, walker_masks=masks)
    for i in range(10):
        truth = np.linalg.inv(cams[0]) @ cams[i]
        assert corner_error(result.homographies[i], truth, shape) < 0.5


# ----------------------------------------------------------------------------- real footage


def read_clip(path: Path, n: int, size: tuple[int, int]) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    frames = []
    try:
        while len(frames) < n:
            ok, frame = cap.read()
            if not ok:
                break
            frames.append(cv2.resize(frame, size, interpolation=cv2.INTER_AREA))
    finally:
        cap.release()
    return frames


def test_real_clip_fixed_camera_is_near_identity():
    if not CLIP.is_file():
        pytest.skip(f"real walking clip not found at {CLIP} (../shared/data is absent)")
    frames = read_clip(CLIP, 60, (442, 248))
    if len(frames) < 60:
        pytest.skip(f"could not decode 60 frames of {CLIP.name} (VP9 decoder missing?)")
    result = stabilize_sequence(frames)
    shape = frames[0].shape[:2]
    dev = [corner_error(h, np.eye(3), shape) for h in result.homographies]
    assert all(info.ok for info in result.infos)
    # the tripod does not move: every frame maps onto the reference within ~1 px
    assert max(dev) < 1.5, max(dev)
    assert np.median(dev) < 0.5
    assert result.keyframes == [0]


def test_canvas_warp_by_the_identity_is_the_frame():
    from walker.stabilize import Canvas

    rng = np.random.default_rng(3)
    canvas = Canvas(shape=(37, 53), offset=(0.0, 0.0))
    for frame in (
        rng.integers(0, 256, (37, 53, 3), dtype=np.uint8),
        rng.integers(0, 256, (37, 53), dtype=np.uint8),
    ):
        image, valid = canvas.warp(frame, np.eye(3))
        m = canvas.frame_to_canvas(np.eye(3)) + 0.0
        warped = cv2.warpPerspective(frame, m, (53, 37), flags=cv2.INTER_LINEAR)
        reach = cv2.warpPerspective(np.full((37, 53), 255, np.uint8), m, (53, 37))
        assert np.array_equal(image, warped) and np.array_equal(valid, reach == 255)
        assert image is not frame

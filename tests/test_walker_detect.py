"""Walker detection: a planted walker is found by background registration (walker.detect)."""

from __future__ import annotations

import cv2
import helpers
import numpy as np
import pytest

from walker.detect import (
    Background,
    Candidate,
    _select_track,
    _walking_track,
    build_background,
    detect_walker,
    foreground_mask,
    motion_mask,
    walker_candidates,
)
from walker.stabilize import Canvas, stabilize_sequence

SHAPE = (240, 320)


def texture(rng: np.random.Generator, shape: tuple[int, int], lo: int = 30, hi: int = 225):
    return helpers.texture(rng, shape, lo, hi, discs=10, max_radius=20)


def walker_mask(shape: tuple[int, int], x: float, y_feet: float, height: float, phase: float):
    """A stick-and-blob walker silhouette: head, trunk, swinging arms and legs.

    ``x`` is the hip's column, ``y_feet`` the row of the feet, ``phase`` in
    radians drives the swing.
    """
    m = np.zeros(shape, np.uint8)
    h = height
    hip = np.array([x, y_feet - 0.47 * h])
    neck = np.array([x, y_feet - 0.84 * h])
    head = (int(round(x)), int(round(y_feet - 0.91 * h)))
    cv2.ellipse(m, head, (int(0.055 * h), int(0.075 * h)), 0, 0, 360, 255, -1)
    trunk = np.array(
        [neck + (-0.08 * h, 0), neck + (0.08 * h, 0), hip + (0.07 * h, 0), hip + (-0.07 * h, 0)]
    )
    cv2.fillConvexPoly(m, np.round(trunk).astype(np.int32), 255)
    swing = 0.45 * np.sin(phase)
    for sign in (1, -1):
        foot = hip + 0.47 * h * np.array([np.sin(sign * swing), np.cos(swing)])
        cv2.line(m, tuple(np.round(hip).astype(int)), tuple(np.round(foot).astype(int)), 255, 9)
        hand = neck + (0, 0.03 * h) + 0.35 * h * np.array([np.sin(-sign * swing), np.cos(swing)])
        cv2.line(m, tuple(np.round(neck).astype(int)), tuple(np.round(hand).astype(int)), 255, 5)
    return m > 0


def render_walk(
    n: int,
    pan: float,
    rng: np.random.Generator,
    *,
    jumper: bool = False,
    follow: bool = False,
    left_to_right: bool = False,
):
    """Frames of a textured walker crossing right to left under a horizontal camera pan.

    With ``left_to_right`` she crosses the frame the other way. With
    ``follow`` she stays at the frame centre instead: the camera pans after
    her, and she walks in the world at the pan's speed.

    Returns frames (BGR), the true frame -> reference homographies and the
    planted walker masks (frame coordinates).
    """
    rows, cols = SHAPE
    world = texture(rng, (rows + 40, cols + int(abs(pan) * n) + 40))
    world = cv2.merge([world, cv2.GaussianBlur(world, (0, 0), 2), np.flipud(world)])
    skin = texture(np.random.default_rng(99), SHAPE, 0, 90)  # dark, differently textured
    skin = cv2.merge([skin // 3, skin + 100, skin // 3])  # saturated green
    frames, homs, masks = [], [], []
    for i in range(n):
        cam_x = 20 + pan * i  # world column of frame column 0
        frame = world[20 : 20 + rows, int(round(cam_x)) : int(round(cam_x)) + cols].copy()
        shift = round(cam_x) - 20
        homs.append(np.array([[1.0, 0, shift], [0, 1.0, 0], [0, 0, 1]]))
        # the walker crosses the frame right to left (and the world, against the pan)
        x = cols - 50 - (cols - 100) * i / max(n - 1, 1)
        if left_to_right:
            x = cols - x
        if follow:
            x = cols / 2
        m = walker_mask(SHAPE, x, 225, 150, 0.5 * i)
        if jumper:  # a second mover that stays put: it jumps on the spot
            jm = walker_mask(SHAPE, 60, 120 - 6 * abs(np.sin(0.6 * i)), 70, 0.0)
            frame[jm] = (230, 230, 230)
        frame[m] = skin[m]
        frames.append(frame)
        masks.append(m)
    return frames, np.array(homs), masks


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


# ----------------------------------------------------------------------------- background


def test_background_is_the_scene_without_the_walker():
    rng = np.random.default_rng(1)
    frames, homs, masks = render_walk(30, 3.0, rng)
    canvas = Canvas.covering(homs, SHAPE)
    assert canvas.shape == (240, 320 + 87)
    bg = build_background(frames, homs, canvas)
    assert isinstance(bg, Background)
    assert bg.image.shape == (*canvas.shape, 3)
    # the frames step 3 px: the canvas ends are seen by fewer than 3 frames
    assert bg.valid[:, 6:-6].all()
    assert not bg.valid[:, :6].any() and not bg.valid[:, -6:].any()
    # compare with an empty frame: frame 0 where the walker is absent
    img0, valid0 = canvas.warp(frames[0], homs[0])
    clean = valid0 & ~canvas.warp(masks[0].view(np.uint8), homs[0])[0].astype(bool)
    clean &= bg.valid
    err = np.abs(bg.image.astype(int) - img0.astype(int)).max(axis=2)[clean]
    assert np.percentile(err, 99) <= 2


def test_background_ignores_unobserved_pixels():
    rng = np.random.default_rng(2)
    frames, homs, _ = render_walk(10, 8.0, rng)
    canvas = Canvas.covering(homs, SHAPE)
    bg = build_background(frames, homs, canvas, min_observations=1)
    assert bg.valid[:, 5].all() and bg.valid[:, -5].all()
    bg3 = build_background(frames, homs, canvas, min_observations=6)
    # the canvas ends were seen by fewer than 6 frames
    assert not bg3.valid[:, 2].any() and not bg3.valid[:, -3].any()
    assert (bg3.image[~bg3.valid] == 0).all()
    assert bg3.valid[:, canvas.shape[1] // 2].all()


# ----------------------------------------------------------------------------- detection


@pytest.mark.parametrize("pan", [0.0, 3.0])
def test_planted_walker_found_with_known_camera(pan):
    # left to right, with the pan: 2.2 heights of walking in the world (right to
    # left, against the pan, she would walk only 0.77 heights there)
    rng = np.random.default_rng(3)
    frames, homs, masks = render_walk(36, pan, rng, left_to_right=True)
    canvas = Canvas.covering(homs, SHAPE)
    bg = build_background(frames, homs, canvas)
    dets = detect_walker(frames, homs, bg)
    assert len(dets) == len(frames)
    scores = [iou(d.mask, m) for d, m in zip(dets, masks, strict=True) if d is not None]
    assert len(scores) == len(frames)
    assert min(scores) > 0.8, min(scores)


def test_planted_walker_found_under_estimated_pan():
    """End to end: homographies estimated by stabilisation, not given."""
    rng = np.random.default_rng(4)
    frames, homs, masks = render_walk(36, 3.0, rng, left_to_right=True)
    stab = stabilize_sequence(frames)
    assert np.abs(stab.homographies[:, :2, 2] - homs[:, :2, 2]).max() < 0.5
    bg = build_background(frames, stab.homographies, stab.canvas)
    dets = detect_walker(frames, stab.homographies, bg)
    scores = [iou(d.mask, m) if d is not None else 0.0 for d, m in zip(dets, masks, strict=True)]
    assert min(scores) > 0.8, min(scores)


def test_walker_followed_by_a_panning_camera_is_found():
    """The camera pans after the walker: she stays still in the frame, yet walks
    1.5 heights in the reference frame, and the walking test sees that."""
    rng = np.random.default_rng(9)
    frames, homs, masks = render_walk(40, 6.0, rng, follow=True)
    centroids = [np.argwhere(m)[:, 1].mean() for m in masks]
    assert np.ptp(centroids) < 2.0  # no travel in the frame
    canvas = Canvas.covering(homs, SHAPE)
    bg = build_background(frames, homs, canvas)
    dets = detect_walker(frames, homs, bg)
    scores = [iou(d.mask, m) if d is not None else 0.0 for d, m in zip(dets, masks, strict=True)]
    assert min(scores) > 0.8, min(scores)
    # the travel is the reference-frame one: 6 px x 39 frames / ~150 px, short of 2 heights
    assert all(d is None for d in detect_walker(frames, homs, bg, min_travel=2.0))


def test_detection_fields_are_consistent():
    rng = np.random.default_rng(5)
    frames, homs, _ = render_walk(20, 0.0, rng)
    bg = build_background(frames, homs, Canvas.covering(homs, SHAPE))
    for d in detect_walker(frames, homs, bg):
        assert d is not None
        x, y, w, h = d.bbox
        rows, cols = np.nonzero(d.mask)
        assert (x, y, w, h) == (cols.min(), rows.min(), np.ptp(cols) + 1, np.ptp(rows) + 1)
        assert d.area == d.mask.sum()
        assert d.centroid == pytest.approx((cols.mean(), rows.mean()))
        assert h > w  # a tall blob
        assert d.motion > 0.1


def test_jumper_on_the_spot_is_not_the_walker():
    """A second mover that does not travel is never taken for the walker."""
    rng = np.random.default_rng(6)
    frames, homs, masks = render_walk(36, 0.0, rng, jumper=True)
    bg = build_background(frames, homs, Canvas.covering(homs, SHAPE))
    dets = detect_walker(frames, homs, bg)
    for d, m in zip(dets, masks, strict=True):
        assert d is not None
        assert iou(d.mask, m) > 0.8


def test_only_a_jumper_gives_no_walker():
    rng = np.random.default_rng(7)
    scene = texture(rng, SHAPE)
    scene = cv2.merge([scene, scene, scene])
    frames = []
    for i in range(24):
        f = scene.copy()
        jm = walker_mask(SHAPE, 160, 200 - 8 * abs(np.sin(0.6 * i)), 120, 0.3 * i)
        f[jm] = (20, 200, 20)
        frames.append(f)
    homs = np.repeat(np.eye(3)[None], len(frames), axis=0)
    bg = build_background(frames, homs, Canvas(SHAPE, (0.0, 0.0)))
    assert all(d is None for d in detect_walker(frames, homs, bg))


def test_static_scene_gives_no_walker():
    rng = np.random.default_rng(8)
    scene = texture(rng, SHAPE)
    frames = [
        np.clip(scene.astype(int) + rng.integers(-4, 5, SHAPE), 0, 255).astype(np.uint8)
        for _ in range(12)
    ]
    homs = np.repeat(np.eye(3)[None], len(frames), axis=0)
    bg = build_background(frames, homs, Canvas(SHAPE, (0.0, 0.0)))
    assert bg.image.ndim == 2
    assert all(d is None for d in detect_walker(frames, homs, bg))


def test_exposure_change_is_compensated():
    """A global tone change of one frame does not turn the whole frame into foreground."""
    rng = np.random.default_rng(9)
    frames, homs, masks = render_walk(20, 0.0, rng)
    bg = build_background(frames, homs, Canvas.covering(homs, SHAPE))
    darker = np.clip(frames[10].astype(np.float32) * 0.8 + 5, 0, 255).astype(np.uint8)
    fg = foreground_mask(darker, homs[10], bg)
    assert iou(fg, masks[10]) > 0.8
    raw = foreground_mask(darker, homs[10], bg, gain_compensation=False)
    assert raw.mean() > 0.3  # without it, most of the frame would differ


def test_motion_mask_and_candidates():
    rng = np.random.default_rng(10)
    frames, homs, masks = render_walk(3, 0.0, rng)
    g = np.eye(3)
    moving = motion_mask(frames[1], [(frames[0], g), (frames[2], g)])
    assert moving[masks[1]].mean() > 0.3
    assert moving[~(masks[0] | masks[1] | masks[2])].mean() < 0.01
    cands, labels = walker_candidates(masks[1], motion=moving, min_area=50)
    assert len(cands) == 1
    c = cands[0]
    assert labels[masks[1]].min() == c.label
    assert c.area == masks[1].sum()
    wide = np.zeros(SHAPE, bool)
    wide[100:120, 50:200] = True
    assert walker_candidates(wide, min_area=50)[0] == []  # not tall: not a walker


def test_input_validation():
    frames = [np.zeros(SHAPE, np.uint8)] * 3
    homs = np.repeat(np.eye(3)[None], 3, axis=0)
    canvas = Canvas(SHAPE, (0.0, 0.0))
    with pytest.raises(ValueError, match="homographies"):
        build_background(frames, homs[:2], canvas)
    with pytest.raises(TypeError, match="uint8"):
        build_background([f.astype(float) for f in frames], homs, canvas)
    with pytest.raises(ValueError, match="no frames"):
        detect_walker([], homs[:0], build_background(frames, homs, canvas))


# --------------------------------------------------------------------------- kernels vs NumPy twins


@pytest.mark.parametrize("channels", [1, 3])
def test_background_median_kernel_matches_numpy(channels):
    from walker import _kernels as k

    rng = np.random.default_rng(7)
    for samples in (1, 2, 5, 24, 60):
        base = rng.integers(0, 256, (1, 19, 23, channels))
        stack = np.clip(base + rng.integers(-20, 21, (samples, 19, 23, channels)), 0, 255)
        stack[:, :3] = rng.integers(0, 256, (samples, 3, 23, channels))  # wide spreads
        stack[:, 3:5] = rng.integers(0, 3, (samples, 2, 23, channels)) * 127  # ties, extremes
        stack = stack.astype(np.uint8)
        observed = rng.random((samples, 19, 23)) < rng.uniform(0.3, 1.0)
        image, spread = k.background_median(stack, observed)
        image_ref, spread_ref = k.background_median_ref(stack, observed)
        seen = observed.any(axis=0)
        assert np.array_equal(image[seen], image_ref[seen])
        assert np.array_equal(spread, spread_ref)


def test_hysteresis_keep_kernel_matches_numpy():
    from walker._kernels.detection import hysteresis_keep, hysteresis_keep_ref

    rng = np.random.default_rng(9)
    for shape in ((1, 1), (7, 5), (40, 57)):
        weak = rng.random(shape) < 0.45
        sure = weak & (rng.random(shape) < 0.1)
        extra = rng.random(shape) < 0.05
        n, labels = cv2.connectedComponents(weak.view(np.uint8), connectivity=8)
        for ex in (None, extra):
            out = np.full(shape, 7, np.uint8)
            got = hysteresis_keep(labels, n, sure, extra if ex is None else ex, ex is not None, out)
            assert got is out
            np.testing.assert_array_equal(out, hysteresis_keep_ref(labels, n, sure, ex))
        assert set(np.unique(out)) <= {0, 255}


def test_fill_holes_and_warp_into_give_the_old_pixels():
    """The cheaper hole filling and Canvas.warp_into: the pixels of the expressions
    they replaced (a ring with a hole, a mask at the border; colour and grey warps)."""
    from walker.detect_masks import _fill_holes

    rng = np.random.default_rng(10)
    mask = np.zeros((30, 40), np.uint8)
    cv2.circle(mask, (20, 15), 9, 255, 2)
    mask[:3, :6] = 255
    mask[rng.random(mask.shape) < 0.05] = 255
    padded = np.zeros((32, 42), np.uint8)
    padded[1:-1, 1:-1] = mask
    cv2.floodFill(padded, np.zeros((34, 44), np.uint8), (0, 0), 255)
    old = mask.copy()
    old[padded[1:-1, 1:-1] == 0] = 255
    np.testing.assert_array_equal(_fill_holes(mask), old)

    canvas = Canvas((50, 90), (-10.0, -5.0))
    h = np.array([[1.02, 0.01, 3.2], [0.0, 0.98, -1.5], [1e-4, 0.0, 1.0]])
    for frame in (
        rng.integers(0, 256, (40, 60, 3), np.uint8),
        rng.integers(0, 256, (40, 60), np.uint8),
        rng.integers(0, 256, (40, 60, 1), np.uint8),
    ):
        image, valid = canvas.warp(frame, h)
        stack = np.zeros((2, 50, 90, 1 if frame.ndim == 2 else frame.shape[2]), np.uint8)
        observed = np.zeros((2, 50, 90), bool)
        canvas.warp_into(frame, h, stack[1], observed[1])
        np.testing.assert_array_equal(stack[1].reshape(image.shape), image)
        np.testing.assert_array_equal(observed[1], valid)
        assert not stack[0].any() and not observed[0].any()


def test_robust_statistics_kernels_match_numpy():
    from walker import _kernels as k

    rng = np.random.default_rng(8)
    qs = np.array([0.0, 2.0, 37.3, 50.0, 98.0, 100.0])
    for n in (1, 2, 3, 4, 101, 4000, 4001):
        x = rng.normal(size=n)
        x[: n // 3] = np.round(x[: n // 3])  # ties
        assert k.median_mad(x) == k.median_mad_ref(x)
        assert np.array_equal(k.percentiles(x, qs), k.percentiles_ref(x, qs))
        grey = rng.integers(0, 256, n).astype(float)
        assert np.array_equal(k.percentiles(grey, qs), k.percentiles_ref(grey, qs))
        # gain_fit_channels' percentiles of 8-bit samples from their histogram
        narrow = rng.integers(100, 104, n).astype(float)  # many ties
        for v in (grey, narrow):
            hist = np.bincount(v.astype(int), minlength=256).astype(np.int64)
            assert np.array_equal(k._hist_percentiles(hist, n, qs), k.percentiles_ref(v, qs))


def test_gain_fit_of_all_channels_matches_numpy_and_the_per_channel_kernels():
    """gain_fit_channels: the subsample and the fits of _compensate_gain in one kernel."""
    from walker import _kernels as k

    rng = np.random.default_rng(9)
    bg = rng.integers(20, 230, (90, 120, 3)).astype(np.uint8)
    frame = np.clip(1.1 * bg - 6.0 + rng.normal(0, 2, bg.shape), 0, 255).astype(np.uint8)
    frame[30:60, 40:70] = 255  # a mover, an outlier block
    valid = rng.random((90, 120)) > 0.2
    qs = np.array([2.0, 98.0])
    n, gains, offsets, pct = k.gain_fit_channels(frame, bg, valid, 2, qs)
    n_ref, gains_ref, offsets_ref, pct_ref = k.gain_fit_channels_ref(frame, bg, valid, 2, qs)
    assert n == n_ref == int(valid[::2, ::2].sum())
    np.testing.assert_allclose(gains, gains_ref, rtol=1e-10)
    np.testing.assert_allclose(offsets, offsets_ref, rtol=1e-10, atol=1e-9)
    assert np.array_equal(pct, pct_ref)
    np.testing.assert_allclose(gains, 1.1, atol=0.02)
    # bit for bit the per-channel kernels on the same samples
    f = frame[::2, ::2].reshape(-1, 3)[valid[::2, ::2].ravel()].astype(float)
    b = bg[::2, ::2].reshape(-1, 3)[valid[::2, ::2].ravel()].astype(float)
    for c in range(3):
        g, o = k.gain_fit(np.ascontiguousarray(b[:, c]), np.ascontiguousarray(f[:, c]))
        assert (gains[c], offsets[c]) == (g, o)
    few = np.zeros_like(valid)
    few[:10, :10] = True
    assert k.gain_fit_channels(frame, bg, few, 2, qs)[0] < 200


def _candidates_whole_frame(mask, motion, min_area):
    """walker_candidates as it was: connected components of the whole frame."""
    n, labels, stats, cents = cv2.connectedComponentsWithStats(
        mask.view(np.uint8), connectivity=8, ltype=cv2.CV_32S
    )
    moving = np.bincount(labels[motion], minlength=n)
    out = []
    for lab in range(1, n):
        x, y, w, h, area = (int(v) for v in stats[lab])
        if area >= min_area and h >= w:
            c = (float(cents[lab][0]), float(cents[lab][1]))
            out.append((lab, (x, y, w, h), c, area, float(moving[lab]) / area))
    out.sort(key=lambda c: -c[3])
    return out[:6], labels


def _foreground_whole_frame(frame, bg, thr_img, motion, valid, close_size, open_size=3):
    """foreground_mask's cleaning as it was: hysteresis, closing, opening, filling, whole frame."""
    from walker.detect_masks import _ellipse

    diff = cv2.absdiff(frame, bg).astype(np.float32)
    fg = valid & (diff > thr_img)
    weak = valid & (diff > 0.5 * thr_img)
    n, labels = cv2.connectedComponents(weak.view(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    keep[labels[fg]] = True
    keep[0] = False
    fg = keep[labels] | (~valid & motion)
    fg8 = cv2.morphologyEx(
        fg.view(np.uint8) * np.uint8(255), cv2.MORPH_CLOSE, _ellipse(*close_size)
    )
    fg8 = cv2.morphologyEx(fg8, cv2.MORPH_OPEN, np.ones((open_size, open_size), np.uint8))
    rows, cols = fg8.shape
    padded = np.zeros((rows + 2, cols + 2), np.uint8)
    padded[1:-1, 1:-1] = fg8
    cv2.floodFill(padded, np.zeros((rows + 4, cols + 4), np.uint8), (0, 0), 255)
    return (fg8 > 0) | (padded[1:-1, 1:-1] == 0)


def test_candidates_and_foreground_on_a_box_equal_the_whole_frame():
    """Both work on the box around the foreground only; the results are the whole frame's."""
    rng = np.random.default_rng(11)
    shape = (240, 120)  # a closing element of 3 x 9
    for trial in range(12):
        mask = np.zeros(shape, np.uint8)
        for _ in range(rng.integers(1, 5)):  # blobs, some at the border, odd offsets
            x, y = int(rng.integers(-5, shape[1])), int(rng.integers(-5, shape[0]))
            cv2.ellipse(
                mask, (x, y), (int(rng.integers(2, 9)), int(rng.integers(4, 20))), 0, 0, 360, 1, -1
            )
        x, y = int(rng.integers(0, 100)), int(rng.integers(0, 220))
        mask[y : y + 12, x : x + 20] = 1  # flat sides: the closing must not be cut at the box
        motion = rng.random(shape) < 0.5
        got, labels = walker_candidates(mask.astype(bool), motion=motion, min_area=10)
        want, want_labels = _candidates_whole_frame(mask.astype(bool), motion, 10)
        assert [(c.label, c.bbox, c.centroid, c.area, c.motion) for c in got] == want
        assert np.array_equal(labels, want_labels)
        # foreground: a grey scene with a planted walker-like blob, speckle and a ring
        bg = np.full(shape, 100, np.uint8)
        frame = bg.copy()
        frame[mask > 0] = 180
        cv2.circle(frame, (int(rng.integers(10, 110)), int(rng.integers(10, 80))), 6, 200, 2)
        frame[40:120, 30:90][rng.random((80, 60)) < 0.01] = 150  # speckle
        valid = np.ones(shape, bool)
        if trial % 3 == 0:
            valid[:, : int(rng.integers(1, 30))] = False  # unobserved: the motion counts there
        canvas = Canvas(shape=shape, offset=(0.0, 0.0))
        background = Background(bg, np.zeros(shape, np.float32), valid, canvas)
        got_fg = foreground_mask(
            frame, np.eye(3), background, gain_compensation=False, motion=motion
        )
        close = (max(3, shape[0] // 80) | 1, max(5, shape[0] // 30) | 1)
        want_fg = _foreground_whole_frame(frame, bg, np.float32(30.0), motion, valid, close)
        assert np.array_equal(got_fg, want_fg)


def test_candidates_labels_equal_the_default_algorithm_on_speckled_masks():
    """walker_candidates labels with BBDT: the default algorithm's labels, stats, centroids."""
    rng = np.random.default_rng(23)
    for _ in range(20):
        shape = (int(rng.integers(30, 130)), int(rng.integers(30, 170)))  # odd sizes too
        mask = rng.random(shape) < rng.choice([0.02, 0.2, 0.5])
        mask[rng.integers(0, shape[0]) :, rng.integers(0, shape[1]) :][::3] = True
        motion = rng.random(shape) < 0.5
        got, labels = walker_candidates(mask, motion=motion, min_area=3)
        want, want_labels = _candidates_whole_frame(mask, motion, 3)
        assert [(c.label, c.bbox, c.centroid, c.area, c.motion) for c in got] == want
        assert np.array_equal(labels, want_labels)


def test_motion_on_a_rectangle_is_the_whole_frames_there():
    """detect_walker computes the motion mask only on the rectangles it reads."""
    from walker.detect_masks import _LazyMotion, _motion_in

    rng = np.random.default_rng(29)
    frames = [texture(rng, (90, 130)) for _ in range(3)]
    frames = [np.dstack([f, f[::-1], f[:, ::-1]]) for f in frames]
    pan = np.array([[1.01, 0.004, -3.3], [-0.002, 0.995, 1.7], [2e-5, -1e-5, 1.0]])
    for g in (np.eye(3), pan):
        nbrs = [(frames[0], g), (frames[2], np.linalg.inv(g))]
        whole = motion_mask(frames[1], nbrs)
        lazy = _LazyMotion(frames[1], nbrs, 15.0)
        for _ in range(6):
            x, y = int(rng.integers(0, 120)), int(rng.integers(0, 80))
            rect = (x, y, int(rng.integers(1, 131 - x)), int(rng.integers(1, 91 - y)))
            got = _motion_in(frames[1], nbrs, 15.0, rect)
            assert np.array_equal(got, whole[y : y + rect[3], x : x + rect[2]])
            mask = lazy.cover(rect)
            outside = np.ones(mask.shape, bool)
            for x0, y0, w, h in lazy.done:
                assert np.array_equal(
                    mask[y0 : y0 + h, x0 : x0 + w], whole[y0 : y0 + h, x0 : x0 + w]
                )
                outside[y0 : y0 + h, x0 : x0 + w] = False
            assert not mask[outside].any()


def test_bands_cover_the_pixels():
    from walker.detect_masks import _bands

    rng = np.random.default_rng(31)
    for _ in range(30):
        mask = np.zeros((int(rng.integers(5, 60)), int(rng.integers(5, 60))), bool)
        for _ in range(int(rng.integers(1, 4))):
            x, y = int(rng.integers(0, mask.shape[1])), int(rng.integers(0, mask.shape[0]))
            mask[y : y + int(rng.integers(1, 20)), x : x + int(rng.integers(1, 20))] = True
        covered = np.zeros(mask.shape, bool)
        for x, y, w, h in _bands(mask):
            covered[y : y + h, x : x + w] = True
        assert covered[mask].all()
    strips = np.zeros((40, 60), bool)
    strips[:, :3] = strips[5:, -4:] = True  # a panned frame's unobserved sides
    assert sorted(_bands(strips)) == [(0, 0, 3, 40), (56, 5, 4, 35)]


def test_background_image_in_frame_is_in_frames_image():
    rng = np.random.default_rng(5)
    image = rng.integers(0, 256, (50, 70, 3), dtype=np.uint8)
    canvas = Canvas(shape=(50, 70), offset=(-3.0, 2.0))
    bg = Background(image, np.zeros((50, 70), np.float32), np.ones((50, 70), bool), canvas)
    h = np.array([[1.02, 0.01, -4.0], [-0.01, 0.99, 1.5], [1e-5, 0.0, 1.0]])
    for hom in (h, np.eye(3)):
        assert np.array_equal(bg.image_in_frame(hom, (40, 60)), bg.in_frame(hom, (40, 60))[0])


# --------------------------------------------------------------------------- track selection


def _person(x: float, height: int, area: int) -> Candidate:
    w = height // 3
    return Candidate(
        0, (int(x) - w // 2, 200 - height, w, height), (x, 200 - height / 2), area, 0.8
    )


TRACK_KW = dict(min_travel=1.0, min_motion=0.05, max_step=0.25, miss_cost=20.0, max_gap=30)


def _crossing(n: int = 100) -> tuple[list[list[Candidate] | None], list[float]]:
    """A walker (100 px) walking right meets a shorter person (85 px) walking left.

    Where they overlap the second person is in front: the walker's blob
    shrinks to its uncovered part. After they meet the walker's blob is
    fainter (1300 pixels, against the other's 1500): on the area alone the
    other person is the better blob from there on.
    """
    rng = np.random.default_rng(17)
    cands: list[list[Candidate] | None] = []
    xs = []
    for t in range(n):
        xa = 40.0 + 2.0 * t + rng.normal(0.0, 1.0)  # the centroid jitters with the gait
        xb = 240.0 - 2.0 * t + rng.normal(0.0, 1.0)
        xs.append(xa)
        near = abs(xa - xb) < 40.0
        a = _person(xa, 100, 600 if near else (2000 if xa < xb else 1300))
        cands.append([_person(xb, 85, 1500), a])
    return cands, xs


def test_track_stays_on_the_walker_where_a_person_walking_the_other_way_meets_her():
    cands, _ = _crossing()
    new = _walking_track(cands, **TRACK_KW)
    heights = [cands[t][j].bbox[3] for t, j in enumerate(new) if j is not None]  # type: ignore[index]
    assert len(heights) == len(cands)
    assert set(heights) == {100}
    # without the velocity/height memory, the path continues on the other person
    first_order = _select_track(
        cands, min_motion=0.05, max_step=0.25, miss_cost=20.0, memory_cap=0.0
    )
    assert {cands[t][j].bbox[3] for t, j in enumerate(first_order) if t > 60} == {85}  # type: ignore[index]


def test_track_follows_a_walker_who_turns_round_beside_someone_walking_on():
    rng = np.random.default_rng(18)
    cands: list[list[Candidate] | None] = []
    for t in range(100):
        xa = 60.0 + 2.0 * min(t, 40) - 2.0 * max(t - 40, 0) + rng.normal(0.0, 1.0)
        xb = 60.0 + 2.0 * t + rng.normal(0.0, 1.0)  # level with her when she turns
        cands.append([_person(xb, 85, 1500), _person(xa, 100, 2000)])
    path = _walking_track(cands, **TRACK_KW)
    assert all(j == 1 for j in path)


def test_integer_median_mad_equals_the_selection():
    """gain_fit's first round (8-bit samples: integer residuals) takes the median and MAD
    from a histogram: the values of median_mad and np.median."""
    from walker import _kernels as k

    rng = np.random.default_rng(43)
    for t in range(60):
        n = int(rng.integers(1, 400))
        res = rng.integers(-255, 256, n).astype(float)
        if t % 2:
            res = np.round(rng.normal(0.0, rng.uniform(0.5, 30.0), n)).clip(-255, 255)
        got = k._int_median_mad(res, -256.0)
        assert got == k.median_mad(res) == tuple(k.median_mad_ref(res))


def _leaves_and_comes_back(
    other_height: int = 100, until: int = 170
) -> list[list[Candidate] | None]:
    """A walker (100 px) walks right and out of view at frame 60, then, 50
    frames later, comes back in walking left (she turned off screen) until
    frame ``until``; ``other_height`` is the height of the one who comes back."""
    rng = np.random.default_rng(19)
    cands: list[list[Candidate] | None] = []
    for t in range(170):
        if t < 60:
            cands.append([_person(40.0 + 3.0 * t + rng.normal(0.0, 1.0), 100, 2000)])
        elif t < 110 or t >= until:
            cands.append([])
        else:
            x = 220.0 - 3.0 * (t - 110) + rng.normal(0.0, 1.0)
            cands.append([_person(x, other_height, 2000)])
    return cands


def test_a_walker_who_leaves_and_comes_back_is_kept_in_both_passes():
    path = _walking_track(_leaves_and_comes_back(), **TRACK_KW)
    seen = [j is not None for j in path]
    assert all(seen[:60]) and not any(seen[60:110]) and all(seen[110:])


def test_someone_else_walking_later_is_not_taken_for_her():
    # 30 frames of 3 px for one 60 px tall: 1.5 heights, against her 1.77
    path = _walking_track(_leaves_and_comes_back(other_height=60, until=140), **TRACK_KW)
    seen = [j is not None for j in path]
    assert all(seen[:60]) and not any(seen[60:])
    path = _walking_track(_leaves_and_comes_back(until=150), **TRACK_KW)  # her height: hers
    assert [j is not None for j in path] == [t < 60 or 110 <= t < 150 for t in range(170)]


def test_a_person_walking_while_she_does_is_never_taken():
    from walker.detect import _walker_chains

    cands = [
        [_person(40.0 + 3.0 * t, 100, 2000), _person(300.0 - 2.0 * t, 100, 1500)] for t in range(80)
    ]
    path = [0] * 40 + [1] * 40  # two chains that share no frame ...
    chains = [list(range(40)), list(range(40, 80))]
    assert _walker_chains(chains, [3.0, 2.0], path, cands, 1.0) == list(range(80))
    # ... and the same second chain over her frames: not hers
    chains = [list(range(60)), list(range(40, 80))]
    assert _walker_chains(chains, [3.0, 2.0], [0] * 80, cands, 1.0) == list(range(60))

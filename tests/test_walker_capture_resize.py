"""The working-size shrink: the 2-tap area kernel is cv2.resize(INTER_AREA) bit for bit."""

import cv2
import numpy as np
import pytest

from walker._kernels import area_resize_2tap, area_resize_2tap_ref
from walker.capture.video import _area_tables, _resize, area_table


def _image(rng, w, h):
    """Random pixels over a smooth ramp (rounding ties and saturation both occur)."""
    ramp = np.linspace(0, 255, w)[None, :, None] * np.linspace(0.2, 1.0, h)[:, None, None]
    noise = rng.integers(-40, 41, (h, w, 3))
    return np.clip(ramp + noise, 0, 255).astype(np.uint8)


@pytest.mark.parametrize(("size", "work"), [((64, 48), (48, 36)), ((160, 120), (120, 90))])
def test_area_kernel_equals_its_twin_and_opencv(size, work):
    rng = np.random.default_rng(3)
    img = _image(rng, *size)
    img[:4, :4] = 255  # saturated corner
    tables = _area_tables(size, work)
    assert tables is not None
    out = area_resize_2tap(img, *tables, np.empty((work[1], work[0], 3), np.uint8))
    ref = area_resize_2tap_ref(img, *tables, np.empty((work[1], work[0], 3), np.uint8))
    cv = cv2.resize(img, work, interpolation=cv2.INTER_AREA)
    np.testing.assert_array_equal(out, ref)
    np.testing.assert_array_equal(out, cv)
    np.testing.assert_array_equal(_resize(img, work), cv)


@pytest.mark.parametrize(
    ("size", "work"),
    [((96, 48), (48, 24)), ((50, 40), (36, 27)), ((40, 30), (60, 45)), ((64, 48), (64, 36))],
)
def test_other_factors_take_opencv(size, work):
    """Integer factors (OpenCV's fast path), 3-tap shrinks and enlargements: cv2.resize."""
    rng = np.random.default_rng(4)
    img = _image(rng, *size)
    np.testing.assert_array_equal(
        _resize(img, work), cv2.resize(img, work, interpolation=cv2.INTER_AREA)
    )


def test_area_table_weights_sum_to_one():
    idx, w = area_table(640, 480)
    assert idx.shape == (480, 2)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-6)
    assert idx.min() == 0 and idx.max() == 639
    assert _area_tables((640, 480), (480, 360)) is not None
    assert _area_tables((1280, 720), (640, 360)) is None  # 2x: OpenCV's integer path


@pytest.mark.parametrize(
    ("size", "work"), [((480, 360), (320, 240)), ((64, 48), (48, 36)), ((96, 48), (48, 24))]
)
def test_area_shrink_grey_and_colour_equal_opencv(size, work):
    """area_shrink (the stabiliser's grey work image too) is cv2.resize(INTER_AREA)."""
    from walker.capture.video import area_shrink

    rng = np.random.default_rng(5)
    img = _image(rng, *size)
    for im in (img, np.ascontiguousarray(img[:, :, 1]), img[:, :, 0]):  # colour, grey, a view
        out = area_shrink(im, work)
        cv = cv2.resize(im, work, interpolation=cv2.INTER_AREA)
        assert out.shape == cv.shape
        np.testing.assert_array_equal(out, cv)


def test_decoder_keeps_to_one_thread_with_the_same_frames(tmp_path):
    """With OpenCV at one thread the decoder gets one (the one-core figures), and the
    frames are those of the default decoder."""
    from walker.capture.video import _open_capture, read_video

    path = tmp_path / "clip.mp4"
    rng = np.random.default_rng(6)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (96, 64))
    for _ in range(12):
        writer.write(_image(rng, 96, 64))
    writer.release()
    before = cv2.getNumThreads()
    try:
        cv2.setNumThreads(2)
        many, _, _ = read_video(path)
        cv2.setNumThreads(1)
        cap = _open_capture(path)
        assert cap.isOpened()
        assert cap.get(cv2.CAP_PROP_N_THREADS) == 1
        cap.release()
        one, _, _ = read_video(path)
    finally:
        cv2.setNumThreads(before)
    assert len(one) == len(many) == 12
    for a, b in zip(one, many, strict=True):
        np.testing.assert_array_equal(a, b)

"""Video input of the walker capture: decoding, the working size, the checks on a clip."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "DEFAULT_MAX_HEIGHT",
    "MIN_FRAME_SIDE",
    "CaptureError",
    "area_shrink",
    "read_video",
]

#: Default working height: larger videos are downscaled to it.
DEFAULT_MAX_HEIGHT = 360
#: Smallest working frame side (pixels) the capture accepts: the camera
#: stabilisation needs at least this (:mod:`walker.stabilize`).
MIN_FRAME_SIDE = 16


class CaptureError(RuntimeError):
    """The capture cannot run: unreadable video, no walker found, too short a walk."""


def _work_size(width: int, height: int, max_height: int | None) -> tuple[int, int]:
    if max_height is None or height <= max_height:
        return width, height
    return max(16, int(round(width * max_height / height))), int(max_height)


def _check_work_size(size: tuple[int, int], work: tuple[int, int]) -> None:
    """:class:`CaptureError` for frames too small to analyse (e.g. a 1x1 or 8x8 video)."""
    if min(work) >= MIN_FRAME_SIDE:
        return
    where = f"{size[0]}x{size[1]} pixels"
    if work != size:
        where += f", {work[0]}x{work[1]} at the working height"
    raise CaptureError(
        f"the frames are too small to capture a walker ({where}); "
        f"at least {MIN_FRAME_SIDE}x{MIN_FRAME_SIDE} are needed"
    )


def _to_bgr(frame: NDArray[Any]) -> NDArray[np.uint8]:
    img = np.asarray(frame)
    if img.dtype != np.uint8:
        raise CaptureError(f"frames must be uint8, got {img.dtype}")
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.ndim == 3 and img.shape[2] == 3:
        return img
    if img.ndim == 3 and img.shape[2] == 1:
        return cv2.cvtColor(img[:, :, 0], cv2.COLOR_GRAY2BGR)
    raise CaptureError(f"frames must be (M, N) or (M, N, 3), got {img.shape}")


def _open_capture(path: Path) -> cv2.VideoCapture:
    """A ``cv2.VideoCapture`` whose decoder keeps to OpenCV's thread setting.

    FFmpeg's decoder starts threads of its own (two on this 2-core machine), which
    ``cv2.setNumThreads`` does not reach. With OpenCV set to one thread (the one-core
    figures of :mod:`walker.capture_bench`, ``walker eval --threads 1``) the decoder
    gets one too: the same frames, and 640x480 mp4 decoding 1.5 -> 1.1 ms of CPU a
    frame (the threads' hand-overs cost CPU). A backend that does not take the
    property opens the file as before.
    """
    if cv2.getNumThreads() == 1:
        cap = cv2.VideoCapture(str(path), cv2.CAP_ANY, [cv2.CAP_PROP_N_THREADS, 1])
        if cap.isOpened():
            return cap
        cap.release()
    return cv2.VideoCapture(str(path))


def _iter_video(
    path: Path, max_frames: int | None
) -> tuple[Iterator[NDArray[np.uint8]], float, int]:
    if not path.exists():
        raise CaptureError(f"video not found: {path}")
    if not path.is_file():
        raise CaptureError(f"not a video file: {path}")
    cap = _open_capture(path)
    if not cap.isOpened():
        cap.release()
        raise CaptureError(f"cannot open {path} as a video (unknown format or corrupt file)")
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    count = int(max(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0, 0))
    if max_frames is not None:
        count = min(count, max_frames) if count > 0 else max_frames

    def frames() -> Iterator[NDArray[np.uint8]]:
        try:
            k = 0
            while max_frames is None or k < max_frames:
                ok, frame = cap.read()
                if not ok or frame is None:
                    break
                k += 1
                yield frame
        finally:
            cap.release()

    return frames(), fps, count


def read_video(
    path: str | Path,
    *,
    max_frames: int | None = None,
    max_height: int | None = DEFAULT_MAX_HEIGHT,
) -> tuple[list[NDArray[np.uint8]], float, tuple[int, int]]:
    """Read a video, downscaled to at most ``max_height`` rows.

    Parameters
    ----------
    path : path
        Any video OpenCV can decode.
    max_frames : int, optional
        Read at most this many frames from the start.
    max_height : int or None
        Frames taller than this are resized (``cv2.INTER_AREA``) to this
        height, keeping the aspect ratio; None keeps the original size.

    Returns
    -------
    frames : list of (h, w, 3) ndarray of uint8
        BGR frames at the working size.
    fps : float
        Frame rate stored in the file (0 if unknown).
    size : (int, int)
        Original ``(width, height)``.

    Raises
    ------
    CaptureError
        Missing file, a file OpenCV cannot open, or one without a decodable
        frame.
    """
    it, fps, _ = _iter_video(Path(path), max_frames)
    out: list[NDArray[np.uint8]] = []
    size = (0, 0)
    work = (0, 0)
    for frame in it:
        if not out:
            size = (int(frame.shape[1]), int(frame.shape[0]))
            work = _work_size(*size, max_height)
        out.append(_resize(frame, work))
    if not out:
        raise CaptureError(f"no frame could be decoded from {path} (corrupt or empty video)")
    return out, fps, size


def _resize(frame: NDArray[np.uint8], work: tuple[int, int]) -> NDArray[np.uint8]:
    img = _to_bgr(frame)
    if (img.shape[1], img.shape[0]) == work:
        return img
    return area_shrink(img, work)


def area_shrink(img: NDArray[np.uint8], size: tuple[int, int]) -> NDArray[np.uint8]:
    """``cv2.resize(img, size, interpolation=cv2.INTER_AREA)``, bit for bit.

    Parameters
    ----------
    img : (M, N) or (M, N, C) ndarray of uint8
    size : (int, int)
        ``(width, height)`` of the result.

    Returns
    -------
    (height, width) or (height, width, C) ndarray of uint8

    Notes
    -----
    A shrink by a factor in (1, 2) on both axes runs in
    :func:`walker._kernels.area_resize_2tap` (OpenCV's area tables and float32
    sums in its order, tested equal); any other size goes to ``cv2.resize``.
    """
    tables = _area_tables((img.shape[1], img.shape[0]), size)
    if tables is None or img.dtype != np.uint8 or img.ndim not in (2, 3):
        return cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    from walker._kernels import area_resize_2tap

    kernel: Any = area_resize_2tap
    src = np.ascontiguousarray(img if img.ndim == 3 else img[:, :, None])
    out: NDArray[np.uint8] = np.empty((size[1], size[0], src.shape[2]), np.uint8)
    kernel(src, *tables, out)
    return out if img.ndim == 3 else out[:, :, 0]


_AREA_TABLES: dict[tuple[int, int, int, int], Any] = {}


def area_table(src_size: int, dst_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Source indices ``(dst, k)`` int64 and weights ``(dst, k)`` float32 of an area shrink
    (``k`` the most taps of one output pixel; shorter rows padded with weight 0 on their
    last index)."""
    scale = src_size / dst_size
    rows: list[list[tuple[int, float]]] = []
    for dx in range(dst_size):
        fsx1 = dx * scale
        fsx2 = fsx1 + scale
        cell = min(scale, src_size - fsx1)
        sx1 = min(math.ceil(fsx1), min(math.floor(fsx2), src_size - 1))
        sx2 = min(math.floor(fsx2), src_size - 1)
        taps = []
        if sx1 - fsx1 > 1e-3:
            taps.append((sx1 - 1, (sx1 - fsx1) / cell))
        for sx in range(sx1, sx2):
            taps.append((sx, 1.0 / cell))
        if fsx2 - sx2 > 1e-3:
            taps.append((sx2, min(min(fsx2 - sx2, 1.0), cell) / cell))
        rows.append(taps)
    k = max(len(t) for t in rows)
    idx = np.zeros((dst_size, k), np.int64)
    w = np.zeros((dst_size, k), np.float32)
    for i, taps in enumerate(rows):
        for j, (s, a) in enumerate(taps):
            idx[i, j], w[i, j] = s, a
        idx[i, len(taps) :] = taps[-1][0]
    return idx, w


def _area_tables(size: tuple[int, int], work: tuple[int, int]) -> Any:
    """The 2-tap tables of :func:`walker._kernels.area_resize_2tap` when it gives
    ``cv2.resize(..., INTER_AREA)`` bit for bit: a shrink by a factor in (1, 2) on both
    axes (e.g. 640x480 -> 480x360; OpenCV takes another path for integer factors and
    enlargements); None otherwise."""
    key = (*size, *work)
    if key not in _AREA_TABLES:
        tables = None
        sx, sy = size[0] / work[0], size[1] / work[1]
        if 1.0 < sx < 2.0 and 1.0 < sy < 2.0:
            xi, xw = area_table(size[0], work[0])
            yi, yw = area_table(size[1], work[1])
            if xi.shape[1] == 2 and yi.shape[1] == 2:
                tables = (xi, xw, yi, yw)
        _AREA_TABLES[key] = tables
    return _AREA_TABLES[key]


def _work_to_original(size: tuple[int, int], work: tuple[int, int]) -> NDArray[np.float64]:
    """``(3, 3)`` map of working pixels to original pixels (``cv2.resize`` pixel centres)."""
    sx, sy = size[0] / work[0], size[1] / work[1]
    return np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])

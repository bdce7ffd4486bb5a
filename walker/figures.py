"""Figures of the walker capture, drawn with OpenCV (no plotting library).

* :func:`plot_angles` -- joint angles over frames, one panel per angle, the
  recognised angles dashed against the tracked ones solid (as Fig. 7 of
  Cheng & Moura 1999), with axes, ticks, labels and a legend; saved as PNG.
* :class:`OverlayVideoWriter`, :func:`write_overlay_video`,
  :func:`draw_model_contour` -- the model walker's contour
  (:func:`walker.render.render_edges` at the estimated pose) drawn over each
  data frame (as Fig. 8); :func:`montage` tiles a few such frames into one
  PNG.
* :class:`ProgressBar` -- a terminal progress bar that draws only on a TTY.

Images are BGR ``uint8`` arrays indexed ``[row, col]``; sizes are
``(width, height)``; points are (x, y) pixels.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, TextIO

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from walker.body import ANGLE_NAMES, BodyShape, Pose
from walker.render import _LABEL_RANK, _SEAM, render_edges, render_part_masks

__all__ = [
    "DEFAULT_PANELS",
    "AnglePlot",
    "nice_ticks",
    "draw_dashed_polyline",
    "plot_angles",
    "draw_model_contour",
    "OverlayVideoWriter",
    "write_overlay_video",
    "montage",
    "ProgressBar",
]

#: Panels of the angle plot: one row per joint, near side left, far side right (the
#: joint angles of :data:`walker.body.ANGLE_NAMES`, whose order is that already).
DEFAULT_PANELS: tuple[str, ...] = tuple(n for n in ANGLE_NAMES if n not in ("torso", "head"))

#: Curve colours (BGR).
TRACKED_COLOUR = (160, 80, 20)  # blue, solid
RECOGNISED_COLOUR = (30, 30, 210)  # red, dashed
TRUTH_COLOUR = (150, 150, 150)  # grey, thin solid
_AXIS_COLOUR = (40, 40, 40)
_GRID_COLOUR = (225, 225, 225)
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_LINE = cv2.LINE_AA


@dataclass
class AnglePlot:
    """Result of :func:`plot_angles`.

    Attributes
    ----------
    image : (height, width, 3) ndarray of uint8
        The figure.
    panels : dict angle name -> (x0, y0, x1, y1)
        Plot area of each panel in image pixels (inclusive corners).
    x_range : (float, float)
        Frame range of the horizontal axes.
    y_ranges : dict angle name -> (float, float)
        Degrees range of each panel's vertical axis.
    path : Path or None
        Where the PNG was written.
    """

    image: NDArray[np.uint8]
    panels: dict[str, tuple[int, int, int, int]]
    x_range: tuple[float, float]
    y_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    path: Path | None = None


def nice_ticks(
    lo: float, hi: float, n: int = 5, *, outward: bool = True
) -> tuple[float, float, NDArray[np.float64]]:
    """Round axis limits and tick positions covering ``[lo, hi]``.

    Parameters
    ----------
    lo, hi : float
        Data range.
    n : int
        About this many intervals.
    outward : bool
        Round the limits out to multiples of the tick step; otherwise keep
        ``lo, hi`` and put the ticks inside.

    Returns
    -------
    lo, hi : float
        Axis limits.
    ticks : ndarray
        Tick positions (multiples of a 1, 2, 2.5 or 5 step) within the limits.

    Examples
    --------
    >>> nice_ticks(-13.3, 24.6)[2].tolist()
    [-20.0, -10.0, 0.0, 10.0, 20.0, 30.0]
    """
    lo, hi = float(lo), float(hi)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        lo, hi = 0.0, 1.0
    if hi - lo < 1e-9:
        lo, hi = lo - 1.0, hi + 1.0
    raw = (hi - lo) / max(n, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * mag >= raw - 1e-12)
    if outward:
        t0 = math.floor(lo / step + 1e-9) * step
        t1 = math.ceil(hi / step - 1e-9) * step
    else:
        t0 = math.ceil(lo / step - 1e-9) * step
        t1 = math.floor(hi / step + 1e-9) * step
    ticks = np.round(np.arange(round((t1 - t0) / step) + 1) * step + t0, 10)
    return (t0, t1, ticks) if outward else (lo, hi, ticks)


def _label(x: float) -> str:
    return f"{x:g}" if abs(x - round(x)) > 1e-9 else str(int(round(x)))


def draw_dashed_polyline(
    image: NDArray[np.uint8],
    points: ArrayLike,
    colour: tuple[int, int, int],
    thickness: int = 1,
    dash: float = 7.0,
    gap: float = 5.0,
) -> None:
    """Draw a dashed polyline in place; dashes follow the arc length.

    Parameters
    ----------
    image : (H, W, 3) ndarray of uint8
        Modified in place.
    points : (K, 2) array_like
        Vertices (x, y) pixels; non-finite vertices break the line.
    colour : (b, g, r)
    thickness : int
    dash, gap : float
        Lengths in pixels of the drawn and skipped pieces.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2).tolist()  # Python floats: fast
    period = dash + gap
    s = 0.0
    for (ax, ay), (bx, by) in zip(pts[:-1], pts[1:], strict=True):
        if not (math.isfinite(ax) and math.isfinite(ay) and math.isfinite(bx)):
            continue
        if not math.isfinite(by):
            continue
        dx, dy = bx - ax, by - ay
        seg = float(np.hypot(dx, dy))
        if seg < 1e-9:
            continue
        pos = 0.0
        while pos < seg:
            phase = (s + pos) % period
            if phase < dash:
                end = min(seg, pos + dash - phase)
                u, v = pos / seg, end / seg
                p = (round((ax + dx * u) * 16), round((ay + dy * u) * 16))
                q = (round((ax + dx * v) * 16), round((ay + dy * v) * 16))
                cv2.line(image, p, q, colour, thickness, _LINE, shift=4)
            else:
                end = min(seg, pos + period - phase)
            pos = end
        s += seg


def _px(p: NDArray[np.float64]) -> tuple[int, int]:
    return int(round(p[0] * 16)), int(round(p[1] * 16))


def _polyline(
    image: NDArray[np.uint8], pts: NDArray[np.float64], colour: tuple[int, int, int], thick: int
) -> None:
    ok = np.all(np.isfinite(pts), axis=1)
    # split at missing values
    runs = np.split(np.arange(len(pts)), np.flatnonzero(~ok))
    for run in runs:
        run = run[ok[run]]
        if run.size >= 2:
            q = np.round(pts[run] * 16).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(image, [q], False, colour, thick, _LINE, shift=4)


def _text(
    image: NDArray[np.uint8],
    text: str,
    org: tuple[float, float],
    scale: float,
    colour: tuple[int, int, int] = _AXIS_COLOUR,
    anchor: str = "left",
    thickness: int = 1,
) -> None:
    """Text with its baseline at ``org``; ``anchor`` left, centre or right, or 'middle-right'."""
    (tw, th), _ = cv2.getTextSize(text, _FONT, scale, thickness)
    x, y = org
    if anchor.endswith("right"):
        x -= tw
    elif anchor.endswith("centre"):
        x -= tw / 2
    if anchor.startswith("middle"):
        y += th / 2
    cv2.putText(image, text, (int(round(x)), int(round(y))), _FONT, scale, colour, thickness, _LINE)


def _draw_rank(series: tuple[object, ...]) -> int:
    return {"truth": 0, "tracked": 1, "recognised": 2}.get(str(series[2]), 3)


def _pretty(name: str) -> str:
    if "_" in name:
        joint, side = name.rsplit("_", 1)
        return f"{joint}, {side}"
    return name


def plot_angles(
    tracked: Mapping[str, ArrayLike] | None,
    recognised: Mapping[str, ArrayLike] | None,
    path: str | Path | None = None,
    *,
    names: Sequence[str] | None = None,
    truth: Mapping[str, ArrayLike] | None = None,
    size: tuple[int, int] = (1000, 1100),
    columns: int = 2,
    title: str | None = "Joint angles: recognised (dashed) and tracked (solid)",
    frames: ArrayLike | None = None,
) -> AnglePlot:
    """Plot joint angles over frames, one panel per angle (Fig. 7 of the paper).

    Parameters
    ----------
    tracked : mapping name -> (N,) array_like, or None
        Angles after tracking (degrees), drawn solid.
    recognised : mapping name -> (N,) array_like, or None
        Angles from posture recognition (degrees), drawn dashed.
    path : path, optional
        Write the figure there as PNG.
    names : sequence of str, optional
        Panels, in reading order; default :data:`DEFAULT_PANELS` (those
        present in the data).
    truth : mapping name -> (N,) array_like, optional
        Ground truth, drawn as a thin grey line (synthetic scenes).
    size : (width, height)
        Figure size in pixels.
    columns : int
        Panels per row.
    title : str or None
        Figure title.
    frames : (N,) array_like, optional
        Frame numbers of the samples; default ``0..N-1``.

    Returns
    -------
    AnglePlot
        Image, panel rectangles and axis ranges.
    """
    series = [
        (tracked, TRACKED_COLOUR, "tracked", "solid", 2),
        (recognised, RECOGNISED_COLOUR, "recognised", "dashed", 2),
        (truth, TRUTH_COLOUR, "truth", "solid", 1),
    ]
    present = [s for s in series if s[0] is not None]
    if not present:
        raise ValueError("nothing to plot")
    available = set().union(*[set(s[0]) for s in present])  # type: ignore[arg-type]
    panel_names = [n for n in (names or DEFAULT_PANELS) if names is not None or n in available]
    if not panel_names:
        raise ValueError("no angle to plot")
    missing = [n for n in panel_names if n not in available]
    if missing:
        raise KeyError(f"no data for angles {missing}")
    lengths = {len(np.ravel(s[0][n])) for s in present for n in panel_names if n in s[0]}  # type: ignore[index]
    n_max = max(lengths)
    xs = np.arange(n_max, dtype=float) if frames is None else np.asarray(frames, dtype=float)
    if xs.size != n_max:
        raise ValueError(f"frames has {xs.size} entries, the data {n_max}")
    x_lo, x_hi, x_ticks = nice_ticks(float(xs.min()), float(xs.max()), 6, outward=False)

    width, height = int(size[0]), int(size[1])
    img = np.full((height, width, 3), 255, np.uint8)
    k = max(0.6, min(width, height) / 1000.0)  # text and margin scale
    top = 0
    if title:
        _text(img, title, (width / 2, 28 * k), 0.62 * k, anchor="centre")
        top = int(40 * k)
    legend_h = int(34 * k)
    cols = max(1, int(columns))
    rows = int(math.ceil(len(panel_names) / cols))
    cell_w = width / cols
    cell_h = (height - top - legend_h) / rows
    left, right = int(62 * k), int(14 * k)
    ptop, bottom = int(24 * k), int(46 * k)
    font = 0.42 * k

    panels: dict[str, tuple[int, int, int, int]] = {}
    y_ranges: dict[str, tuple[float, float]] = {}
    for i, name in enumerate(panel_names):
        r, c = divmod(i, cols)
        cx0, cy0 = c * cell_w, top + r * cell_h
        x0, x1 = int(cx0 + left), int(cx0 + cell_w - right)
        y0, y1 = int(cy0 + ptop), int(cy0 + cell_h - bottom)
        panels[name] = (x0, y0, x1, y1)
        vals = [np.asarray(s[0][name], float).ravel() for s in present if name in s[0]]  # type: ignore[index]
        allv = np.concatenate([v[np.isfinite(v)] for v in vals]) if vals else np.zeros(0)
        lo, hi = (float(allv.min()), float(allv.max())) if allv.size else (0.0, 1.0)
        pad = 0.05 * max(hi - lo, 1.0)
        y_lo, y_hi, y_ticks = nice_ticks(lo - pad, hi + pad, 4)
        y_ranges[name] = (y_lo, y_hi)

        def to_px(
            xv: NDArray[np.float64],
            yv: NDArray[np.float64],
            b: tuple[float, float, float, float] = (x0, y0, x1, y1),
            yr: tuple[float, float] = (y_lo, y_hi),
        ) -> NDArray[np.float64]:
            px = b[0] + (xv - x_lo) / max(x_hi - x_lo, 1e-12) * (b[2] - b[0])
            py = b[3] - (yv - yr[0]) / max(yr[1] - yr[0], 1e-12) * (b[3] - b[1])
            return np.stack([px, py], axis=-1)

        # grid, ticks and tick labels
        for t in x_ticks:
            px = to_px(np.array([t]), np.array([y_lo]))[0, 0]
            cv2.line(img, (int(round(px)), y0), (int(round(px)), y1), _GRID_COLOUR, 1)
            cv2.line(img, (int(round(px)), y1), (int(round(px)), y1 + 5), _AXIS_COLOUR, 1)
            _text(img, _label(t), (px, y1 + 8 + 14 * font / 0.42), font, anchor="centre")
        for t in y_ticks:
            py = to_px(np.array([x_lo]), np.array([t]))[0, 1]
            cv2.line(img, (x0, int(round(py))), (x1, int(round(py))), _GRID_COLOUR, 1)
            cv2.line(img, (x0 - 5, int(round(py))), (x0, int(round(py))), _AXIS_COLOUR, 1)
            _text(img, _label(t), (x0 - 8, py), font, anchor="middle-right")
        if y_lo < 0 < y_hi:
            pz = int(round(to_px(np.array([x_lo]), np.array([0.0]))[0, 1]))
            cv2.line(img, (x0, pz), (x1, pz), (200, 200, 200), 1)
        cv2.rectangle(img, (x0, y0), (x1, y1), _AXIS_COLOUR, 1)
        _text(img, f"{_pretty(name)} (deg)", ((x0 + x1) / 2, y0 - 7), font * 1.1, anchor="centre")
        if r == rows - 1 or i + cols >= len(panel_names):
            _text(img, "frame", ((x0 + x1) / 2, y1 + 12 + 30 * font / 0.42), font, anchor="centre")

        # curves, clipped to the plot area: truth, then tracked (solid), recognised (dashed) on top
        area = img[y0 + 1 : y1, x0 + 1 : x1]
        sub = np.ascontiguousarray(area)
        for data, colour, _, style, thick in sorted(present, key=_draw_rank):
            if name not in data:  # type: ignore[operator]
                continue
            yv = np.asarray(data[name], float).ravel()  # type: ignore[index]
            pts = to_px(xs[: yv.size], yv) - np.array([x0 + 1, y0 + 1])
            if style == "dashed":
                draw_dashed_polyline(sub, pts, colour, thick)
            else:
                _polyline(sub, pts, colour, thick)
        area[:] = sub

    _draw_legend(img, present, height - legend_h // 2, k, font)
    out = AnglePlot(img, panels, (x_lo, x_hi), y_ranges)
    if path is not None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(p), img):
            raise OSError(f"cannot write {p}")
        out.path = p
    return out


def _draw_legend(
    img: NDArray[np.uint8], present: Sequence[tuple[Any, ...]], ly: int, k: float, font: float
) -> None:
    """The legend of :func:`plot_angles`: one sample line and label per series, centred."""
    lx = img.shape[1] / 2 - 260 * k
    for _, colour, label, style, thick in present:
        seg = np.array([[lx, ly], [lx + 40 * k, ly]])
        if style == "dashed":
            draw_dashed_polyline(img, seg, colour, thick)
        else:
            _polyline(img, seg, colour, thick)
        _text(img, f"{label} ({style})", (lx + 48 * k, ly), font, anchor="middle-left")
        lx += 190 * k


# --------------------------------------------------------------------------- overlays


def draw_model_contour(
    frame: NDArray[np.uint8],
    shape: BodyShape,
    pose: Pose,
    direction: int,
    *,
    colour: tuple[int, int, int] = (0, 255, 0),
    thickness: int = 1,
    seams: bool = False,
) -> NDArray[np.uint8]:
    """The model walker's contour at a pose drawn over a frame (Fig. 8).

    Parameters
    ----------
    frame : (H, W, 3) or (H, W) ndarray of uint8
        Data frame (grey is converted to BGR); not modified.
    shape : BodyShape
    pose : Pose
        Estimated pose (frame pixels).
    direction : {+1, -1}
    colour : (b, g, r)
    thickness : int
        Contour thickness in pixels (1: the 1-pixel occluding contours of
        :func:`walker.render.render_edges`).
    seams : bool
        Also draw the seams between joined parts.

    Returns
    -------
    (H, W, 3) ndarray of uint8
    """
    img = np.asarray(frame)
    out = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()
    h, w = out.shape[:2]
    if thickness <= 1 and out.dtype == np.uint8:
        # the contours of render_edges drawn in one pass (NumPy twin: draw_edges_ref)
        from walker._kernels import draw_edges

        labels = render_part_masks(shape, pose, direction, (w, h))
        # on the walker's box only: beyond it every label is 0, as beyond the frame
        x, y, bw, bh = cv2.boundingRect(labels)
        if bw > 0 and bh > 0:
            box = (slice(y, y + bh), slice(x, x + bw))
            draw_edges(
                np.ascontiguousarray(labels[box]),
                _LABEL_RANK,
                _SEAM,
                bool(seams),
                out[box],
                np.asarray(colour, np.uint8),
            )
        return out
    edges = render_edges(shape, pose, direction, (w, h), seams=seams)
    if thickness > 1:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (thickness, thickness))
        edges = cv2.dilate(edges, k)
    out[edges > 0] = colour
    return out


class OverlayVideoWriter:
    """Write a video of data frames with the model contour drawn over them.

    Parameters
    ----------
    path : path
        Output video (e.g. ``overlay.mp4``).
    fps : float
    size : (width, height)
    fourcc : str
        Four-character codec code; ``"mp4v"`` works with the headless OpenCV
        wheels.
    colour : (b, g, r)
        Contour colour.
    thickness : int

    Examples
    --------
    ::

        with OverlayVideoWriter("overlay.mp4", 30.0, (320, 240)) as out:
            for frame, pose in zip(frames, poses):
                out.write(frame, shape, pose, direction=1)
    """

    def __init__(
        self,
        path: str | Path,
        fps: float,
        size: tuple[int, int],
        *,
        fourcc: str = "mp4v",
        colour: tuple[int, int, int] = (0, 255, 0),
        thickness: int = 1,
    ) -> None:
        self.path = Path(path)
        self.size = (int(size[0]), int(size[1]))
        self.colour = colour
        self.thickness = int(thickness)
        self.n_frames = 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = cv2.VideoWriter(
            str(self.path), cv2.VideoWriter_fourcc(*fourcc), float(fps), self.size
        )
        if not self._writer.isOpened():
            raise OSError(f"cannot open a {fourcc} video writer for {self.path}")

    def write(
        self,
        frame: NDArray[np.uint8],
        shape: BodyShape | None = None,
        pose: Pose | None = None,
        direction: int = 1,
    ) -> NDArray[np.uint8]:
        """Draw the contour (when a pose is given) and append the frame.

        Returns
        -------
        (H, W, 3) ndarray of uint8
            The frame as written.
        """
        img = np.asarray(frame)
        if (img.shape[1], img.shape[0]) != self.size:
            raise ValueError(f"frame is {img.shape[1]}x{img.shape[0]}, the video {self.size}")
        if shape is not None and pose is not None:
            out = draw_model_contour(
                img, shape, pose, direction, colour=self.colour, thickness=self.thickness
            )
        else:
            out = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img
        self._writer.write(np.ascontiguousarray(out))
        self.n_frames += 1
        return out

    def close(self) -> None:
        """Finish the file."""
        self._writer.release()

    def __enter__(self) -> OverlayVideoWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def write_overlay_video(
    path: str | Path,
    frames: Iterable[NDArray[np.uint8]],
    poses: Sequence[Pose],
    shapes: BodyShape | Sequence[BodyShape],
    direction: int,
    *,
    fps: float = 30.0,
    colour: tuple[int, int, int] = (0, 255, 0),
    thickness: int = 1,
    progress: ProgressBar | None = None,
) -> int:
    """Write a whole overlay video (model contour over each frame).

    Parameters
    ----------
    path : path
    frames : iterable of (H, W, 3) ndarray of uint8
    poses : sequence of Pose
        One estimated pose per frame.
    shapes : BodyShape or sequence of BodyShape
        The body, or one per frame.
    direction : {+1, -1}
    fps : float
    colour, thickness
        Contour style.
    progress : ProgressBar, optional
        Updated once per frame.

    Returns
    -------
    int
        Frames written.
    """
    writer: OverlayVideoWriter | None = None
    try:
        for k, frame in enumerate(frames):
            if k >= len(poses):
                break
            if writer is None:
                h, w = np.asarray(frame).shape[:2]
                writer = OverlayVideoWriter(path, fps, (w, h), colour=colour, thickness=thickness)
            shape = shapes if isinstance(shapes, BodyShape) else shapes[k]
            writer.write(frame, shape, poses[k], direction)
            if progress is not None:
                progress.update()
    finally:
        if writer is not None:
            writer.close()
    return 0 if writer is None else writer.n_frames


def montage(
    images: Sequence[NDArray[np.uint8]],
    columns: int = 4,
    *,
    labels: Sequence[str] | None = None,
    gap: int = 4,
    path: str | Path | None = None,
) -> NDArray[np.uint8]:
    """Tile images of one size into a grid (e.g. a few overlay frames, Fig. 8).

    Parameters
    ----------
    images : sequence of (H, W, 3) ndarray of uint8
    columns : int
    labels : sequence of str, optional
        Drawn in the top-left corner of each tile (e.g. ``"frame 32"``).
    gap : int
        White space between tiles, pixels.
    path : path, optional
        Write the montage there as PNG.

    Returns
    -------
    ndarray of uint8
    """
    if not images:
        raise ValueError("no images")
    h, w = images[0].shape[:2]
    cols = max(1, min(int(columns), len(images)))
    rows = int(math.ceil(len(images) / cols))
    out = np.full((rows * h + (rows + 1) * gap, cols * w + (cols + 1) * gap, 3), 255, np.uint8)
    for i, im in enumerate(images):
        r, c = divmod(i, cols)
        tile = np.asarray(im)
        if tile.ndim == 2:
            tile = cv2.cvtColor(tile, cv2.COLOR_GRAY2BGR)
        if tile.shape[:2] != (h, w):
            raise ValueError("montage images must all have the same size")
        y, x = gap + r * (h + gap), gap + c * (w + gap)
        out[y : y + h, x : x + w] = tile
        if labels is not None and i < len(labels) and labels[i]:
            (tw, th), base = cv2.getTextSize(labels[i], _FONT, 0.45, 1)
            cv2.rectangle(out, (x, y), (x + tw + 8, y + th + base + 6), (255, 255, 255), -1)
            cv2.putText(out, labels[i], (x + 4, y + th + 3), _FONT, 0.45, (0, 0, 0), 1, _LINE)
    if path is not None:
        if not cv2.imwrite(str(path), out):
            raise OSError(f"cannot write {path}")
    return out


# --------------------------------------------------------------------------- progress


class ProgressBar:
    """A terminal progress bar that draws only when its stream is a TTY.

    On a terminal it redraws one line (``\\r``) at most every
    ``min_interval`` seconds; on anything else (a file, a pipe, a test's
    captured stream) it writes nothing, or one final summary line when
    ``final_line`` is True.

    Parameters
    ----------
    total : int
        Number of steps (0 or less: unknown, no percentage).
    stream : text stream, optional
        Default ``sys.stderr`` (looked up when the bar is made).
    label : str
        Shown before the bar.
    width : int
        Bar width in characters.
    min_interval : float
        Seconds between redraws.
    final_line : bool
        On a non-TTY stream, write ``"<label>: <n>/<total> in <t> s"`` on close.

    Examples
    --------
    >>> import io
    >>> buf = io.StringIO()
    >>> with ProgressBar(10, stream=buf, label="frames") as bar:
    ...     for _ in range(10):
    ...         bar.update()
    >>> buf.getvalue()
    ''
    """

    def __init__(
        self,
        total: int,
        stream: TextIO | None = None,
        *,
        label: str = "",
        width: int = 30,
        min_interval: float = 0.1,
        final_line: bool = False,
    ) -> None:
        self.total = int(total)
        self.stream = sys.stderr if stream is None else stream
        self.label = label
        self.width = max(5, int(width))
        self.min_interval = float(min_interval)
        self.final_line = bool(final_line)
        self.count = 0
        self._start = time.monotonic()
        self._last = -math.inf
        self._closed = False
        isatty = getattr(self.stream, "isatty", None)
        try:
            self.enabled = bool(isatty()) if callable(isatty) else False
        except (ValueError, OSError):  # closed or detached stream
            self.enabled = False

    def update(self, n: int = 1) -> None:
        """Advance by ``n`` steps."""
        self.count += int(n)
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last >= self.min_interval or (0 < self.total <= self.count):
            self._last = now
            self._draw(now)

    def _line(self, now: float) -> str:
        elapsed = max(now - self._start, 1e-9)
        rate = self.count / elapsed
        head = f"{self.label} " if self.label else ""
        if self.total > 0:
            frac = min(self.count / self.total, 1.0)
            filled = int(round(frac * self.width))
            bar = "#" * filled + "-" * (self.width - filled)
            eta = (self.total - self.count) / rate if rate > 0 else math.inf
            eta_s = f"{eta:4.0f}s" if math.isfinite(eta) else "   ?s"
            return (
                f"{head}[{bar}] {self.count}/{self.total} {100 * frac:3.0f}% "
                f"{rate:6.1f}/s eta {eta_s}"
            )
        return f"{head}{self.count} {rate:6.1f}/s"

    def _draw(self, now: float) -> None:
        self.stream.write("\r" + self._line(now))
        self.stream.flush()

    def close(self) -> None:
        """Finish the bar: a last redraw and a newline (TTY), or the final line."""
        if self._closed:
            return
        self._closed = True
        now = time.monotonic()
        if self.enabled:
            self._draw(now)
            self.stream.write("\n")
            self.stream.flush()
        elif self.final_line:
            head = f"{self.label}: " if self.label else ""
            total = f"/{self.total}" if self.total > 0 else ""
            self.stream.write(f"{head}{self.count}{total} in {now - self._start:.1f} s\n")
            self.stream.flush()

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

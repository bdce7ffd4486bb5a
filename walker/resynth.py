"""Video synthesis from the walker metarepresentation (Cheng & Moura 1999).

The metarepresentation of a walking video is small: the background (a
mosaic), the walker's body shape, its per-frame motion (torso centre and the
12 sagittal angles), one texture per body part and the camera's homographies.
From it this module

* resynthesizes the original video: each part's texture is warped onto its
  placement and the parts are drawn back to front (far limbs, torso and head,
  near limbs) over the background seen by that frame;
* replaces the background with another image;
* re-animates the walker with another motion: the same gait at another speed
  (:func:`retimed_motion`, a new period) or another gait altogether
  (:func:`motion_from_model`, any :class:`walker.gait.WalkingModel`), keeping
  the textures. The new walk keeps its feet planted (the supporting foot does
  not slide) on the original ground line.

Frame coordinates: points are (x, y) pixels; homographies map frame pixels
to reference pixels (:mod:`walker.stabilize`).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeAlias

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from walker.body import ANGLE_NAMES, BodyShape, Pose, forward_kinematics, planted_trajectory
from walker.detect import Background
from walker.gait import FourierCurve, WalkingModel, fit_fourier
from walker.render import render_silhouette, render_textured
from walker.stabilize import Canvas
from walker.texture import PartTextures, pose_track, recover_background, recover_textures

__all__ = [
    "Motion",
    "Metarep",
    "build_metarep",
    "synthesize",
    "walker_mask",
    "planted_trajectory",
    "place_motion",
    "motion_from_model",
    "own_gait",
    "retimed_motion",
    "dominant_period",
    "psnr",
]

_TORSO = ANGLE_NAMES.index("torso")
_META_FILE = "metarep.json"

#: What :func:`synthesize` accepts as a background: a mosaic, a fixed image, a
#: per-frame callable, or None (the recovered mosaic).
BackgroundSource: TypeAlias = (
    Background | NDArray[np.uint8] | Callable[[int], NDArray[np.uint8]] | None
)


@dataclass(frozen=True)
class Motion:
    """A walker's motion in frame coordinates.

    Attributes
    ----------
    torso : (N, 2) ndarray
        Torso centre [u, v] per frame, frame pixels.
    angles : (N, 12) ndarray
        Degrees, :data:`walker.body.ANGLE_NAMES` order, image plane.
    heights : (N,) ndarray or None
        Standing height per frame in pixels (a zooming camera changes it);
        None: the body shape of the metarepresentation throughout.
    pose : (N,) ndarray or None
        Pose in the walking cycle per frame, when known.
    """

    torso: NDArray[np.float64]
    angles: NDArray[np.float64]
    heights: NDArray[np.float64] | None = None
    pose: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        torso = np.asarray(self.torso, dtype=float).reshape(-1, 2)
        angles = np.asarray(self.angles, dtype=float).reshape(-1, len(ANGLE_NAMES))
        if torso.shape[0] != angles.shape[0]:
            raise ValueError("torso and angles must have the same number of frames")
        object.__setattr__(self, "torso", torso)
        object.__setattr__(self, "angles", angles)
        for name in ("heights", "pose"):
            val = getattr(self, name)
            if val is not None:
                arr = np.asarray(val, dtype=float).ravel()
                if arr.shape[0] != torso.shape[0]:
                    raise ValueError(f"{name} must have one value per frame")
                object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return int(self.torso.shape[0])

    def pose_at(self, k: int) -> Pose:
        """The single :class:`~walker.body.Pose` of frame ``k``."""
        return Pose(float(self.torso[k, 0]), float(self.torso[k, 1]), self.angles[k])


@dataclass
class Metarep:
    """The metarepresentation of a walking video.

    Attributes
    ----------
    fps : float
        Frame rate.
    size : (int, int)
        Frame ``(width, height)``.
    shape : BodyShape
        The walker's body (at the reference scale; ``heights`` rescale it per
        frame).
    direction : {+1, -1}
        Walking direction.
    torso : (N, 2) ndarray
        Torso centre per frame, frame pixels.
    angles : (N, 12) ndarray
        Angles per frame, degrees, image plane.
    textures : PartTextures
        One texture per part.
    background : walker.detect.Background or None
        Background mosaic on its canvas (reference coordinates).
    homographies : (N, 3, 3) ndarray or None
        Frame -> reference; None for a fixed camera.
    heights : (N,) ndarray or None
        Standing height per frame (pixels); None means ``shape.height``.
    period_frames, phase : float or None
        Walking period (frames) and pose at frame 0, when known (recognition
        line); used by :func:`retimed_motion`.
    """

    fps: float
    size: tuple[int, int]
    shape: BodyShape
    direction: int
    torso: NDArray[np.float64]
    angles: NDArray[np.float64]
    textures: PartTextures
    background: Background | None = None
    homographies: NDArray[np.float64] | None = None
    heights: NDArray[np.float64] | None = None
    period_frames: float | None = None
    phase: float | None = None

    def __post_init__(self) -> None:
        self.torso = np.asarray(self.torso, dtype=float).reshape(-1, 2)
        self.angles = np.asarray(self.angles, dtype=float).reshape(-1, len(ANGLE_NAMES))
        n = self.torso.shape[0]
        if self.angles.shape[0] != n:
            raise ValueError("torso and angles must have the same number of frames")
        if self.direction not in (1, -1):
            raise ValueError("direction must be +1 or -1")
        self.size = (int(self.size[0]), int(self.size[1]))
        if self.homographies is not None:
            self.homographies = np.asarray(self.homographies, dtype=float).reshape(-1, 3, 3)
        if self.heights is not None:
            self.heights = np.asarray(self.heights, dtype=float).ravel()
            if self.heights.shape[0] != n:
                raise ValueError("heights must have one value per frame")

    @property
    def n_frames(self) -> int:
        """Number of frames of the original motion."""
        return int(self.torso.shape[0])

    def motion(self) -> Motion:
        """The original motion."""
        return Motion(self.torso, self.angles, self.heights)

    def homography(self, k: int) -> NDArray[np.float64]:
        """Frame -> reference homography of output frame ``k`` (the last one past the end)."""
        if self.homographies is None or len(self.homographies) == 0:
            return np.eye(3)
        return self.homographies[min(max(k, 0), len(self.homographies) - 1)]

    # ------------------------------------------------------------------ persistence

    def save(self, directory: str | Path) -> Path:
        """Write the metarepresentation: ``metarep.json``, textures and background PNGs.

        Returns
        -------
        Path
            The JSON file.
        """
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        self.textures.save(out / "textures")
        rec: dict[str, Any] = {
            "format": "walker metarep v1",
            "fps": float(self.fps),
            "size": list(self.size),
            "body_height_px": float(self.shape.height),
            "direction": int(self.direction),
            "torso": self.torso.round(4).tolist(),
            "angles_deg": {
                name: self.angles[:, j].round(4).tolist() for j, name in enumerate(ANGLE_NAMES)
            },
            "heights": None if self.heights is None else self.heights.round(4).tolist(),
            "homographies": None if self.homographies is None else self.homographies.tolist(),
            "period_frames": self.period_frames,
            "phase": self.phase,
            "textures": "textures/textures.json",
            "background": None,
        }
        if self.background is not None:
            bg = self.background
            _imwrite(out / "background.png", bg.image)
            _imwrite(out / "background_valid.png", bg.valid.astype(np.uint8) * 255)
            rec["background"] = {
                "image": "background.png",
                "valid": "background_valid.png",
                "canvas_offset": [float(x) for x in bg.canvas.offset],
            }
        path = out / _META_FILE
        path.write_text(json.dumps(rec) + "\n", encoding="utf-8")
        return path

    @classmethod
    def load(cls, directory: str | Path) -> Metarep:
        """Read a metarepresentation written by :meth:`save`."""
        src = Path(directory)
        rec = json.loads((src / _META_FILE).read_text(encoding="utf-8"))
        textures = PartTextures.load(src / Path(rec["textures"]).parent)
        background = None
        if rec.get("background"):
            b = rec["background"]
            image = cv2.imread(str(src / b["image"]), cv2.IMREAD_COLOR)
            valid = cv2.imread(str(src / b["valid"]), cv2.IMREAD_GRAYSCALE)
            if image is None or valid is None:
                raise OSError(f"cannot read the background in {src}")
            canvas = Canvas(shape=image.shape[:2], offset=tuple(b["canvas_offset"]))
            spread = np.zeros(image.shape[:2], np.float32)
            background = Background(image=image, spread=spread, valid=valid > 0, canvas=canvas)
        angles = np.stack([np.asarray(rec["angles_deg"][n], float) for n in ANGLE_NAMES], axis=-1)
        return cls(
            fps=float(rec["fps"]),
            size=tuple(rec["size"]),
            shape=BodyShape(float(rec["body_height_px"])),
            direction=int(rec["direction"]),
            torso=np.asarray(rec["torso"], float),
            angles=angles,
            textures=textures,
            background=background,
            homographies=None if rec["homographies"] is None else np.asarray(rec["homographies"]),
            heights=None if rec["heights"] is None else np.asarray(rec["heights"], float),
            period_frames=rec.get("period_frames"),
            phase=rec.get("phase"),
        )


def _imwrite(path: Path, image: NDArray[Any]) -> None:
    if not cv2.imwrite(str(path), image):
        raise OSError(f"cannot write {path}")


def build_metarep(
    frames: Sequence[NDArray[np.uint8]] | NDArray[np.uint8],
    poses: Pose | Sequence[Pose] | tuple[ArrayLike, ArrayLike],
    shape: BodyShape | float,
    direction: int,
    frame_indices: Sequence[int] | None = None,
    homographies: ArrayLike | None = None,
    *,
    heights: ArrayLike | None = None,
    fps: float = 30.0,
    period_frames: float | None = None,
    phase: float | None = None,
    background: Background | None = None,
    texels_per_px: float = 2.0,
) -> Metarep:
    """Recover textures and background and bundle them with the motion.

    Parameters
    ----------
    frames : sequence of (M, N, 3) ndarray of uint8
    poses
        Per-frame pose, see :func:`walker.texture.pose_track`.
    shape : BodyShape or float
        Body (or standing height) at the reference scale.
    direction : {+1, -1}
    frame_indices : sequence of int, optional
        Frames for the textures (anchor and complement-anchor frames).
    homographies : (N, 3, 3) array_like, optional
        Frame -> reference.
    heights : (N,) array_like, optional
        Standing height per frame, pixels (zoom); default ``shape.height``.
    fps, period_frames, phase
        Stored in the result.
    background : walker.detect.Background, optional
        A ready mosaic (e.g. ``walker.detect.build_background``); recovered
        with :func:`walker.texture.recover_background` if omitted.
    texels_per_px : float
        Texture resolution.

    Returns
    -------
    Metarep
    """
    body = shape if isinstance(shape, BodyShape) else BodyShape(float(shape))
    torso, angles = pose_track(poses)
    n = len(frames)
    hts = None if heights is None else np.asarray(heights, dtype=float).ravel()
    per_frame = [body] * n if hts is None else [BodyShape(float(h), body.proportions) for h in hts]
    textures = recover_textures(
        frames, (torso, angles), per_frame, direction, frame_indices, texels_per_px=texels_per_px
    )
    if background is None:
        background = recover_background(frames, (torso, angles), per_frame, direction, homographies)
    fh, fw = np.asarray(frames[0]).shape[:2]
    return Metarep(
        fps=float(fps),
        size=(fw, fh),
        shape=body,
        direction=direction,
        torso=torso,
        angles=angles,
        textures=textures,
        background=background,
        homographies=None if homographies is None else np.asarray(homographies, dtype=float),
        heights=hts,
        period_frames=period_frames,
        phase=phase,
    )


# --------------------------------------------------------------------------- synthesis


def _background_frame(meta: Metarep, source: BackgroundSource, k: int) -> NDArray[np.uint8]:
    w, h = meta.size
    if source is None:
        source = meta.background
    if source is None:
        return np.zeros((h, w, 3), np.uint8)
    if isinstance(source, Background):
        out = np.asarray(source.image_in_frame(meta.homography(k), (h, w)))
    elif callable(source):
        out = np.asarray(source(k))
    else:
        out = np.asarray(source)
    if out.ndim == 2:
        out = cv2.cvtColor(out, cv2.COLOR_GRAY2BGR)
    if out.shape[:2] != (h, w):
        out = cv2.resize(out, (w, h), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(out, dtype=np.uint8)


def synthesize(
    meta: Metarep,
    background: BackgroundSource = None,
    motion: Motion | None = None,
    *,
    antialias: bool = True,
) -> Iterator[NDArray[np.uint8]]:
    """Render video frames from a metarepresentation.

    Parameters
    ----------
    meta : Metarep
    background : Background, image, callable or None
        None: the recovered background, warped into each frame by its
        homography. A :class:`walker.detect.Background`: that mosaic instead.
        An ``(M, N, 3)`` image: a fixed backdrop in every frame (resized to the
        frame size if it differs). A callable ``k -> image``: a backdrop per
        frame (e.g. another video).
    motion : Motion, optional
        The walker's motion; default the original one (``meta.motion()``).
        Output frame ``k`` uses homography ``k`` (the last one past the end)
        for the background.
    antialias : bool
        Anti-aliased part outlines.

    Yields
    ------
    (height, width, 3) ndarray of uint8
        BGR frames, one per frame of ``motion``.
    """
    mot = meta.motion() if motion is None else motion
    textures = meta.textures.textures
    for k in range(len(mot)):
        bg = _background_frame(meta, background, k)
        h = mot.heights[k] if mot.heights is not None else meta.shape.height
        shape = BodyShape(float(h), meta.shape.proportions)
        yield render_textured(
            shape, mot.pose_at(k), meta.direction, bg, textures, ambient=1.0, antialias=antialias
        )


def walker_mask(meta: Metarep, motion: Motion, k: int) -> NDArray[np.bool_]:
    """The model silhouette of frame ``k`` of a motion, ``(height, width)`` bool."""
    h = motion.heights[k] if motion.heights is not None else meta.shape.height
    shape = BodyShape(float(h), meta.shape.proportions)
    return render_silhouette(shape, motion.pose_at(k), meta.direction, meta.size) > 0


# --------------------------------------------------------------------------- new motions


def _apply(h: NDArray[np.float64], xy: NDArray[np.float64]) -> NDArray[np.float64]:
    p = h @ np.array([xy[0], xy[1], 1.0])
    return p[:2] / p[2]


def _local_similarity(h: NDArray[np.float64], xy: NDArray[np.float64]) -> tuple[float, float]:
    """Scale and rotation (degrees, +x toward +y) of homography ``h`` near point ``xy``."""
    eps = 1.0
    o = _apply(h, xy)
    ex = _apply(h, xy + np.array([eps, 0.0])) - o
    ey = _apply(h, xy + np.array([0.0, eps])) - o
    jac = np.stack([ex, ey], axis=1) / eps
    scale = float(np.sqrt(abs(np.linalg.det(jac))))
    rot = float(np.degrees(np.arctan2(jac[1, 0] - jac[0, 1], jac[0, 0] + jac[1, 1])))
    return scale, rot


def _ground_reference(meta: Metarep) -> tuple[NDArray[np.float64], float, float]:
    """Torso at frame 0, ground line and body height, in reference coordinates."""
    n = meta.n_frames
    hts = meta.heights if meta.heights is not None else np.full(n, meta.shape.height)
    soles = np.empty(n)
    scales = np.empty(n)
    for k in range(n):
        shape = BodyShape(float(hts[k]), meta.shape.proportions)
        pts = forward_kinematics(
            shape, Pose(meta.torso[k, 0], meta.torso[k, 1], meta.angles[k]), meta.direction
        )
        lows = []
        for side in ("near", "far"):
            p0, p1 = pts.parts[f"foot_{side}"]
            ps = shape.parts[f"foot_{side}"]
            lows += [p0 + [0.0, ps.r_start], p1 + [0.0, ps.r_end]]
        low = max(lows, key=lambda q: q[1])
        hk = meta.homography(k)
        soles[k] = _apply(hk, np.asarray(low))[1]
        scales[k] = _local_similarity(hk, meta.torso[k])[0]
    start = _apply(meta.homography(0), meta.torso[0])
    height = float(np.median(hts * scales))
    return start, float(np.median(soles)), height


def place_motion(
    meta: Metarep,
    angles: ArrayLike,
    *,
    pose: ArrayLike | None = None,
    start: ArrayLike | None = None,
    ground_y: float | None = None,
) -> Motion:
    """Put a sequence of angles on the original ground line, feet planted.

    The trajectory (:func:`planted_trajectory`) is built in reference
    coordinates, starting at the original torso of frame 0 and with the soles
    on the original ground line; each frame's torso, body height and torso
    lean are then mapped into output frame ``k`` by the inverse of homography
    ``k`` (the last one past the end).

    Parameters
    ----------
    meta : Metarep
    angles : (N, 12) array_like
        World angles (degrees) per output frame.
    pose : (N,) array_like, optional
        Stored in the motion.
    start : (2,) array_like, optional
        Torso x at frame 0 (reference coordinates; only x is used); default
        the original one.
    ground_y : float, optional
        Ground line (reference y); default the median of the original soles.

    Returns
    -------
    Motion
    """
    ang = np.asarray(angles, dtype=float).reshape(-1, len(ANGLE_NAMES))
    start0, ground0, height = _ground_reference(meta)
    x0 = float(np.asarray(start, dtype=float)[0]) if start is not None else float(start0[0])
    gy = float(ground0 if ground_y is None else ground_y)
    shape = BodyShape(height, meta.shape.proportions)
    rel = planted_trajectory(shape, ang, meta.direction)
    ref = rel + np.array([x0, gy])
    n = ang.shape[0]
    torso = np.empty((n, 2))
    heights = np.empty(n)
    out_angles = ang.copy()
    for k in range(n):
        inv = np.linalg.inv(meta.homography(k))
        torso[k] = _apply(inv, ref[k])
        scale, rot = _local_similarity(inv, ref[k])
        heights[k] = height * scale
        out_angles[k, _TORSO] += meta.direction * rot
    static = meta.homographies is None and meta.heights is None
    return Motion(
        torso=torso,
        angles=out_angles,
        heights=None if static and np.allclose(heights, meta.shape.height) else heights,
        pose=None if pose is None else np.asarray(pose, dtype=float),
    )


def motion_from_model(
    meta: Metarep,
    model: WalkingModel | str,
    *,
    period_frames: float | None = None,
    phase: float | None = None,
    n_frames: int | None = None,
    speed: float = 1.0,
) -> Motion:
    """A new walk of the same walker with another walking model (gait).

    Parameters
    ----------
    meta : Metarep
    model : WalkingModel or str
        The gait, e.g. ``"schwartz2008_Fast"`` (see
        :func:`walker.gait.available_models`).
    period_frames : float, optional
        Cycle duration of the new walk; default the original period
        (``meta.period_frames``, else measured from the angles) divided by
        ``speed``.
    phase : float, optional
        Pose at frame 0; default the original phase (0 if unknown).
    n_frames : int, optional
        Output length; default the original length.
    speed : float
        Cadence factor applied to the default period.

    Returns
    -------
    Motion
        Pose ``p_n = phase + n / period_frames (mod 1)``, angles from the
        model, feet planted (:func:`place_motion`).
    """
    wm = WalkingModel.load(model) if isinstance(model, str) else model
    period, ph = _period_phase(meta)
    t_new = float(period_frames) if period_frames is not None else period / float(speed)
    if not t_new > 0:
        raise ValueError("the period must be positive")
    n = meta.n_frames if n_frames is None else int(n_frames)
    p0 = ph if phase is None else float(phase)
    pose = (p0 + np.arange(n) / t_new) % 1.0
    return place_motion(meta, wm.angles(pose), pose=pose)


def _period_phase(meta: Metarep) -> tuple[float, float]:
    period = meta.period_frames
    if period is None:
        period = dominant_period(meta.angles[:, ANGLE_NAMES.index("hip_near")])
    return float(period), float(meta.phase or 0.0)


def own_gait(meta: Metarep, n_harmonics: int = 6) -> Callable[[ArrayLike], NDArray[np.float64]]:
    """The walker's own gait: a Fourier series per angle fitted to its motion.

    Each frame's pose is the line ``phase + k / period_frames``; the
    original per-frame angles (with the camera roll removed) are fitted
    against it. Needs at least one full cycle.

    Returns
    -------
    callable
        ``pose (N,) -> angles (N, 12)`` in degrees (world angles).
    """
    period, ph = _period_phase(meta)
    n = meta.n_frames
    pose = (ph + np.arange(n) / period) % 1.0
    world = meta.angles.copy()
    for k in range(n):
        _, rot = _local_similarity(meta.homography(k), meta.torso[k])
        world[k, _TORSO] += meta.direction * rot  # frame -> reference lean
    harmonics = int(min(n_harmonics, max(1, (n - 1) // 2)))
    curves: list[FourierCurve] = [fit_fourier(pose, world[:, j], harmonics) for j in range(12)]

    def angles(p: ArrayLike) -> NDArray[np.float64]:
        q = np.atleast_1d(np.asarray(p, dtype=float))
        return np.stack([c(q) for c in curves], axis=-1)

    return angles


def retimed_motion(
    meta: Metarep,
    speed: float,
    *,
    n_frames: int | None = None,
    phase: float | None = None,
) -> Motion:
    """The same walker and gait, walking ``speed`` times faster (new period).

    The pose track is resampled: ``p_n = phase + speed * n / period_frames``;
    the angles come from the walker's own gait (:func:`own_gait`), the feet
    stay planted (:func:`place_motion`), so stride length is kept and the
    walking speed scales with the cadence.

    Parameters
    ----------
    meta : Metarep
    speed : float
        > 1 faster, < 1 slower.
    n_frames : int, optional
        Output length; default the original length.
    phase : float, optional
        Pose at frame 0; default the original phase.

    Returns
    -------
    Motion
    """
    if not speed > 0:
        raise ValueError("speed must be positive")
    gait = own_gait(meta)
    period, ph = _period_phase(meta)
    n = meta.n_frames if n_frames is None else int(n_frames)
    p0 = ph if phase is None else float(phase)
    pose = (p0 + float(speed) * np.arange(n) / period) % 1.0
    return place_motion(meta, gait(pose), pose=pose)


# --------------------------------------------------------------------------- measures


def dominant_period(x: ArrayLike, min_period: float = 4.0) -> float:
    """Period (samples) of the strongest oscillation of a signal.

    The first peak of the (unbiased, normalised) autocorrelation after its
    first zero crossing that reaches 70 % of the highest peak (later peaks
    sit at multiples of the period) gives a coarse period, searched up to
    three quarters of the signal length; it is refined to the period (within
    15 %) whose first three harmonics, fitted by least squares, explain the
    most variance.

    Parameters
    ----------
    x : (N,) array_like
        E.g. a hip angle over frames; needs more than one period.
    min_period : float
        Smallest period considered (samples).

    Returns
    -------
    float

    Examples
    --------
    >>> t = np.arange(120)
    >>> round(dominant_period(np.sin(2 * np.pi * t / 24.0)), 1)
    24.0
    """
    s = np.asarray(x, dtype=float).ravel()
    s = s - s.mean()
    n = s.size
    if n < 2 * min_period:
        raise ValueError("signal too short for a period")
    ac = np.correlate(s, s, mode="full")[n - 1 :]
    ac = ac / (np.arange(n, 0, -1) * max(float(np.dot(s, s)) / n, 1e-12))
    top = int(n * 3 // 4)
    lag = int(np.ceil(min_period))
    while lag < top - 1 and ac[lag] > 0:  # skip the central lobe
        lag += 1
    peaks = [
        i for i in range(max(lag, 1), top) if ac[i] >= ac[i - 1] and ac[i] > ac[i + 1] and ac[i] > 0
    ]
    if not peaks:
        raise ValueError("no oscillation found")
    best = max(ac[i] for i in peaks)
    cand = next(i for i in peaks if ac[i] >= 0.7 * best)
    # refine: the period whose first three harmonics explain the most variance
    grid = np.linspace(max(min_period, 0.85 * cand), 1.15 * cand, 301)
    t = np.arange(n, dtype=float)
    k = np.arange(1, 4, dtype=float)
    explained = np.empty(grid.size)
    for j, period in enumerate(grid):
        w = 2.0 * np.pi * t[:, None] * k[None, :] / period
        design = np.hstack([np.ones((n, 1)), np.cos(w), np.sin(w)])
        coef, *_ = np.linalg.lstsq(design, s, rcond=None)
        explained[j] = float(np.sum((design @ coef) ** 2))
    return float(grid[int(np.argmax(explained))])


def psnr(a: ArrayLike, b: ArrayLike, mask: ArrayLike | None = None, peak: float = 255.0) -> float:
    """Peak signal-to-noise ratio (dB) between two images, optionally in a mask.

    Parameters
    ----------
    a, b : (M, N) or (M, N, C) array_like
    mask : (M, N) array_like of bool, optional
    peak : float

    Returns
    -------
    float
        ``10 log10(peak^2 / MSE)``; ``inf`` for identical images.
    """
    x = np.asarray(a, dtype=np.float64)
    y = np.asarray(b, dtype=np.float64)
    if x.shape != y.shape:
        raise ValueError(f"shapes differ: {x.shape} vs {y.shape}")
    d = x - y
    if mask is not None:
        d = d[np.asarray(mask, dtype=bool)]
    if d.size == 0:
        raise ValueError("empty mask")
    mse = float(np.mean(d * d))
    return float("inf") if mse == 0 else float(10.0 * np.log10(peak * peak / mse))

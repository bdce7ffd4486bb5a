"""Texture recovery per body part, and the background mosaic (Cheng & Moura 1999).

The metarepresentation of a walking video keeps, besides the walker's shape
and motion, one texture per body part and the background. Textures are taken
from the *least-occluded* frames: the anchor and complement-anchor frames,
where the limbs are most spread (pose about 0 and 0.5).

Texture coordinates
-------------------
Each part has its own canonical rectangle of texels, the coordinates that
:func:`walker.render.render_textured` uses to draw a textured part:

* rows run along the part axis, from the rounded start cap (row 0, at
  ``-r_start`` before the ``start`` point) to the rounded end cap (last row,
  ``r_end`` beyond the ``end`` point);
* columns run across the part, ``-1`` (col 0) to ``+1`` (last col) of the
  local radius; for a part hanging downward the last column is on the
  walking-direction side.

A texel ``(row, col)`` of part ``P`` in frame ``k`` lies at the image point
``start + along * axis + across * normal`` with ``along = row / (th - 1) *
(r_start + length + r_end) - r_start`` and ``across = sig * radius(along)``,
``sig = 2 col / (tw - 1) - 1``. This is the inverse of the part's placement;
:func:`recover_textures` samples every chosen frame there.

Only pixels where the part is the front-most one count (the label image of
:func:`walker.render.render_part_masks`, whose occlusion follows the depth
order). Sampling is a normalised bilinear interpolation, so that a texel next
to another part or to the background averages only the part's own pixels;
pixels on a part's outline (anti-aliased, mixed with what lies behind) get a
small weight. The samples of all chosen frames are averaged with their
weights; the summed weight is the texel's *coverage* (in frames). Texels no
frame saw are filled from their neighbours (normalised convolution with
growing Gaussians) and, failing that, with the part's mean colour (or the
texture of the same part on the other side of the body).

Shading is not removed: the recovered texture holds the part's appearance,
including the cylinder shading across its width (which depends only on the
column) and any darkening of the far limbs. Drawing it back with
``render_textured(..., ambient=1.0)`` reproduces that appearance.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from walker.body import PART_NAMES, BodyPoints, BodyShape, PartShape, Pose, forward_kinematics
from walker.detect import Background, build_background
from walker.render import render_part_masks, render_silhouette
from walker.stabilize import Canvas

__all__ = [
    "PartTextures",
    "texture_size",
    "texel_positions",
    "recover_textures",
    "recover_background",
    "pose_track",
    "shapes_per_frame",
    "least_occluded_frames",
    "walker_masks",
]

#: Weight of a pixel on the outline of its part (anti-aliased, mixed colours).
OUTLINE_WEIGHT = 0.3
#: Texels whose summed weight is below this are holes.
MIN_COVERAGE = 1e-3
#: Coverage PNGs store round(coverage * COVERAGE_SCALE) as 16-bit integers.
COVERAGE_SCALE = 256.0
_INDEX_FILE = "textures.json"


def _other_side(part: str) -> str | None:
    if part.endswith("_near"):
        return part[: -len("near")] + "far"
    if part.endswith("_far"):
        return part[: -len("far")] + "near"
    return None


@dataclass
class PartTextures:
    """Recovered part textures.

    Attributes
    ----------
    textures : dict part -> (th, tw, 3) ndarray of uint8
        BGR texture of each of the 12 parts in its canonical coordinates (see
        the module docstring); usable directly as the ``appearance`` of
        :func:`walker.render.render_textured`.
    coverage : dict part -> (th, tw) ndarray of float32
        Summed sampling weight per texel, in frames (0 where the texel was
        never seen and was filled in).
    frame_indices : list of int
        The frames the textures were taken from.
    """

    textures: dict[str, NDArray[np.uint8]]
    coverage: dict[str, NDArray[np.float32]]
    frame_indices: list[int] = field(default_factory=list)

    def __getitem__(self, part: str) -> NDArray[np.uint8]:
        return self.textures[part]

    def __iter__(self) -> Iterator[str]:
        return iter(self.textures)

    def __len__(self) -> int:
        return len(self.textures)

    def mean_colour(self, part: str, *, observed_only: bool = True) -> NDArray[np.float64]:
        """Mean BGR colour of a part's texture.

        Parameters
        ----------
        part : str
        observed_only : bool
            Weight texels by their coverage (filled-in texels do not count),
            falling back to the plain mean for a part that was never seen.

        Returns
        -------
        (3,) ndarray of float
        """
        tex = self.textures[part].reshape(-1, 3).astype(np.float64)
        w = self.coverage[part].ravel().astype(np.float64)
        if observed_only and w.sum() > 0:
            return (tex * w[:, None]).sum(axis=0) / w.sum()
        return tex.mean(axis=0)

    def observed_fraction(self, part: str) -> float:
        """Fraction of a part's texels seen in at least one frame."""
        return float(np.mean(self.coverage[part] >= MIN_COVERAGE))

    def save(self, directory: str | Path) -> Path:
        """Write the textures as PNGs.

        Writes ``<part>.png`` (BGR, 8-bit), ``<part>.coverage.png`` (16-bit,
        ``round(coverage * 256)``) and an index ``textures.json``.

        Parameters
        ----------
        directory : path
            Created if needed.

        Returns
        -------
        Path
            The index file.
        """
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        parts: dict[str, Any] = {}
        for name, tex in self.textures.items():
            _imwrite(out / f"{name}.png", tex)
            cov = np.clip(np.rint(self.coverage[name] * COVERAGE_SCALE), 0, 65535)
            _imwrite(out / f"{name}.coverage.png", cov.astype(np.uint16))
            parts[name] = {
                "texture": f"{name}.png",
                "coverage": f"{name}.coverage.png",
                "size": [int(tex.shape[1]), int(tex.shape[0])],
            }
        index = {
            "format": "walker part textures v1",
            "coverage_scale": COVERAGE_SCALE,
            "frame_indices": [int(i) for i in self.frame_indices],
            "conventions": "rows along the part axis from the start cap, columns across "
            "it (-1..+1 of the local radius); see walker.texture",
            "parts": parts,
        }
        path = out / _INDEX_FILE
        path.write_text(json.dumps(index, indent=1) + "\n", encoding="utf-8")
        return path

    @classmethod
    def load(cls, directory: str | Path) -> PartTextures:
        """Read textures written by :meth:`save`."""
        src = Path(directory)
        index = json.loads((src / _INDEX_FILE).read_text(encoding="utf-8"))
        scale = float(index.get("coverage_scale", COVERAGE_SCALE))
        textures: dict[str, NDArray[np.uint8]] = {}
        coverage: dict[str, NDArray[np.float32]] = {}
        for name, rec in index["parts"].items():
            tex = cv2.imread(str(src / rec["texture"]), cv2.IMREAD_COLOR)
            if tex is None:
                raise OSError(f"cannot read texture {src / rec['texture']}")
            cov = cv2.imread(str(src / rec["coverage"]), cv2.IMREAD_UNCHANGED)
            if cov is None:
                raise OSError(f"cannot read coverage {src / rec['coverage']}")
            textures[name] = tex
            coverage[name] = (cov.astype(np.float32) / np.float32(scale)).reshape(tex.shape[:2])
        return cls(textures, coverage, [int(i) for i in index.get("frame_indices", [])])


def _imwrite(path: Path, image: NDArray[Any]) -> None:
    if not cv2.imwrite(str(path), image):
        raise OSError(f"cannot write {path}")


# --------------------------------------------------------------------------- geometry


def texture_size(part: PartShape, texels_per_px: float = 2.0) -> tuple[int, int]:
    """Texture size ``(rows, cols)`` of a part at a given texel density.

    Parameters
    ----------
    part : PartShape
        The part in pixels (e.g. ``BodyShape(h).parts["thigh_near"]``).
    texels_per_px : float
        Texels per image pixel along and across the part.

    Returns
    -------
    (int, int)
        ``rows`` along the axis (cap to cap), ``cols`` across (the widest
        diameter); at least 8 x 4.
    """
    along = part.r_start + part.length + part.r_end
    across = 2.0 * max(part.r_start, part.r_end)
    rows = max(8, int(np.ceil(along * texels_per_px)))
    cols = max(4, int(np.ceil(across * texels_per_px)))
    return rows, cols


def texel_positions(
    p0: ArrayLike,
    p1: ArrayLike,
    part: PartShape,
    size: tuple[int, int],
    direction: int,
) -> NDArray[np.float32]:
    """Image position of every texel of a placed part (the inverse placement).

    Parameters
    ----------
    p0, p1 : (2,) array_like
        The part's ``start`` and ``end`` points, (x, y) pixels.
    part : PartShape
        Radii (pixels) at ``start`` and ``end``.
    size : (rows, cols)
        Texture size.
    direction : {+1, -1}
        Walking direction (decides which side the last column is on).

    Returns
    -------
    (rows, cols, 2) ndarray of float32
        (x, y) pixel of each texel; the exact inverse of the texture lookup of
        :func:`walker.render.render_textured` inside the part's outline.
    """
    th, tw = int(size[0]), int(size[1])
    a = np.asarray(p0, dtype=float)
    d = np.asarray(p1, dtype=float) - a
    length = float(np.hypot(d[0], d[1]))
    dn = d / length if length > 1e-9 else np.array([0.0, 1.0])
    nrm = int(direction) * np.array([dn[1], -dn[0]])
    r0, r1 = float(part.r_start), float(part.r_end)
    total = r0 + length + r1
    along = np.arange(th, dtype=float) / max(th - 1, 1) * total - r0
    frac = np.clip(along / max(length, 1e-6), 0.0, 1.0)
    rad = r0 + (r1 - r0) * frac
    sig = 2.0 * np.arange(tw, dtype=float) / max(tw - 1, 1) - 1.0
    across = rad[:, None] * sig[None, :]
    pos = a + along[:, None, None] * dn + across[:, :, None] * nrm
    return pos.astype(np.float32)


def pose_track(
    poses: Pose | Sequence[Pose] | tuple[ArrayLike, ArrayLike],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-frame torso centres and angles from the accepted pose forms.

    Parameters
    ----------
    poses : Pose, sequence of Pose, or (torso, angles)
        A batch :class:`~walker.body.Pose` (``u, v`` of shape ``(N,)``,
        angles ``(N, 12)``), a list of single poses, or a pair of arrays
        ``torso (N, 2)`` [u, v] and ``angles (N, 12)`` degrees.

    Returns
    -------
    torso : (N, 2) ndarray
        [u, v] frame pixels.
    angles : (N, 12) ndarray
        Degrees, ANGLE_NAMES order.
    """
    if isinstance(poses, Pose):
        ang = np.atleast_2d(np.asarray(poses.angles, dtype=float))
        u = np.broadcast_to(np.asarray(poses.u, dtype=float), ang.shape[:1])
        v = np.broadcast_to(np.asarray(poses.v, dtype=float), ang.shape[:1])
        return np.stack([u, v], axis=-1).astype(float), ang
    if isinstance(poses, tuple) and len(poses) == 2 and not isinstance(poses[0], Pose):
        torso = np.asarray(poses[0], dtype=float).reshape(-1, 2)
        ang = np.asarray(poses[1], dtype=float).reshape(-1, 12)
        if torso.shape[0] != ang.shape[0]:
            raise ValueError("torso and angles must have the same number of frames")
        return torso, ang
    seq = list(poses)  # type: ignore[arg-type]
    torso = np.array([[float(p.u), float(p.v)] for p in seq], dtype=float).reshape(-1, 2)
    ang = np.array([np.asarray(p.angles, dtype=float) for p in seq]).reshape(-1, 12)
    return torso, ang


def shapes_per_frame(
    shape: BodyShape | float | Sequence[BodyShape | float], n: int
) -> list[BodyShape]:
    """A :class:`~walker.body.BodyShape` for each of ``n`` frames.

    ``shape`` is one body (or standing height in pixels) for every frame, or
    one per frame (a zooming camera changes the size).
    """
    if isinstance(shape, BodyShape):
        return [shape] * n
    if np.ndim(shape) == 0:
        return [BodyShape(float(shape))] * n  # type: ignore[arg-type]
    seq = list(shape)  # type: ignore[arg-type]
    if len(seq) != n:
        raise ValueError(f"{len(seq)} body shapes for {n} frames")
    return [s if isinstance(s, BodyShape) else BodyShape(float(s)) for s in seq]


def least_occluded_frames(
    pose: ArrayLike, *, tol: float = 0.06, around: Sequence[float] = (0.0, 0.5)
) -> list[int]:
    """Frames whose pose lies near an anchor (0) or complement anchor (0.5).

    Parameters
    ----------
    pose : (N,) array_like
        Pose per frame in ``[0, 1)`` (e.g. the recognition line pose).
    tol : float
        Circular distance in cycles.
    around : sequence of float
        Poses to look around.

    Returns
    -------
    list of int
        Sorted frame indices.
    """
    p = np.asarray(pose, dtype=float).ravel()
    keep = np.zeros(p.shape, bool)
    for c in around:
        d = np.abs((p - c + 0.5) % 1.0 - 0.5)
        keep |= d <= tol
    return [int(i) for i in np.flatnonzero(keep)]


# --------------------------------------------------------------------------- textures


def _outline_weights(labels: NDArray[np.uint8], label: int) -> NDArray[np.float32]:
    """1 inside the part, OUTLINE_WEIGHT on its outline pixels, 0 elsewhere."""
    m = (labels == label).astype(np.uint8)
    inner = cv2.erode(m, np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8))
    w = m.astype(np.float32) * np.float32(OUTLINE_WEIGHT)
    w[inner > 0] = 1.0
    return w


def _sample_part(
    frame: NDArray[np.float32] | NDArray[np.uint8],
    weights: NDArray[np.float32],
    pos: NDArray[np.float32],
    origin: tuple[int, int] = (0, 0),
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Weighted colour sum and weight sum of the bilinear samples at ``pos``.

    ``weights`` may be a crop of the frame's weights whose first pixel is frame
    pixel ``origin`` = ``(x, y)``; the weights are 0 outside it.
    """
    fh, fw = frame.shape[:2]
    x0 = max(int(np.floor(pos[..., 0].min())) - 1, 0)
    y0 = max(int(np.floor(pos[..., 1].min())) - 1, 0)
    x1 = min(int(np.ceil(pos[..., 0].max())) + 2, fw)
    y1 = min(int(np.ceil(pos[..., 1].max())) + 2, fh)
    th, tw = pos.shape[:2]
    if x1 <= x0 or y1 <= y0:
        return np.zeros((th, tw, 3), np.float32), np.zeros((th, tw), np.float32)
    ox, oy = origin
    wh, ww = weights.shape
    if (ox, oy) == (0, 0) and (wh, ww) == (fh, fw):
        w = weights[y0:y1, x0:x1]
    else:  # the crop's part of the window, zeros around it
        w = np.zeros((y1 - y0, x1 - x0), np.float32)
        a0, a1 = max(x0, ox), min(x1, ox + ww)
        b0, b1 = max(y0, oy), min(y1, oy + wh)
        if a1 > a0 and b1 > b0:
            w[b0 - y0 : b1 - y0, a0 - x0 : a1 - x0] = weights[b0 - oy : b1 - oy, a0 - ox : a1 - ox]
    src = np.empty((y1 - y0, x1 - x0, 4), np.float32)
    src[..., :3] = frame[y0:y1, x0:x1] * w[..., None]
    src[..., 3] = w
    mx = np.ascontiguousarray(pos[..., 0] - np.float32(x0))
    my = np.ascontiguousarray(pos[..., 1] - np.float32(y0))
    out = cv2.remap(src, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out[..., :3], out[..., 3]


def _fill_holes(
    num: NDArray[np.float64], den: NDArray[np.float64], fallback: NDArray[np.float64] | None
) -> NDArray[np.float64]:
    """Colour per texel: observed mean where seen, neighbours' mean in the holes."""
    colour = np.zeros(num.shape, np.float64)
    seen = den >= MIN_COVERAGE
    colour[seen] = num[seen] / den[seen, None]
    if seen.all():
        return colour
    if not seen.any():
        base = fallback if fallback is not None else np.full(3, 128.0)
        colour[:] = base
        return colour
    hole = ~seen
    n32 = num.astype(np.float32)
    d32 = den.astype(np.float32)
    for sigma in (1.0, 2.0, 4.0, 8.0, 16.0, 32.0):
        bn = cv2.GaussianBlur(n32, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
        bd = cv2.GaussianBlur(d32, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
        ok = hole & (bd >= 0.05 * max(float(d32.max()), MIN_COVERAGE))
        colour[ok] = bn[ok] / bd[ok, None]
        hole &= ~ok
        if not hole.any():
            return colour
    colour[hole] = num[seen].sum(axis=0) / den[seen].sum()
    return colour


def recover_textures(
    frames: Sequence[NDArray[np.uint8]] | NDArray[np.uint8],
    poses: Pose | Sequence[Pose] | tuple[ArrayLike, ArrayLike],
    shape: BodyShape | float | Sequence[BodyShape | float],
    direction: int,
    frame_indices: Sequence[int] | None = None,
    homographies: ArrayLike | None = None,
    *,
    texels_per_px: float = 2.0,
    sizes: Mapping[str, tuple[int, int]] | None = None,
) -> PartTextures:
    """Recover one texture per body part from the least-occluded frames.

    Parameters
    ----------
    frames : sequence of (M, N, 3) ndarray of uint8
        The BGR video (all frames; only ``frame_indices`` are read).
    poses : Pose, sequence of Pose, or (torso (K, 2), angles (K, 12))
        Per-frame walker pose in frame pixels (see :func:`pose_track`).
    shape : BodyShape, float, or sequence of them
        The walker's body (or standing height in pixels), one for all frames
        or one per frame.
    direction : {+1, -1}
        Walking direction.
    frame_indices : sequence of int, optional
        Frames to take the textures from, typically the anchor and
        complement-anchor frames (and their neighbours). Default: all frames.
    homographies : (K, 3, 3) array_like, optional
        Frame -> reference homographies. Poses are given in frame pixels, so
        textures do not need them; accepted for symmetry with
        :func:`recover_background`.
    texels_per_px : float
        Texture resolution (see :func:`texture_size`) at the body size of the
        chosen frames (their mean height).
    sizes : mapping part -> (rows, cols), optional
        Explicit texture sizes, overriding ``texels_per_px``.

    Returns
    -------
    PartTextures
        Textures and per-texel coverage of all 12 parts.

    Notes
    -----
    Each texel of each part is mapped into the frame through the part's
    placement (:func:`texel_positions`) and sampled there by normalised
    bilinear interpolation over the pixels where the part is front-most in
    :func:`walker.render.render_part_masks`; outline pixels weigh
    ``OUTLINE_WEIGHT``. The weighted samples of all chosen frames are
    averaged; holes are filled from neighbouring texels, then from the other
    side's texture of the same part, then from the part's mean colour.

    Examples
    --------
    >>> import numpy as np
    >>> from walker.body import PART_NAMES, BodyShape, Pose
    >>> from walker.render import render_textured
    >>> shape = BodyShape(80.0)
    >>> pose = Pose.from_angles(60.0, 50.0, np.zeros(12))
    >>> red = {part: (0, 0, 200) for part in PART_NAMES}
    >>> frame = render_textured(shape, pose, 1, np.zeros((110, 120, 3), np.uint8), red,
    ...                         ambient=1.0)
    >>> tex = recover_textures([frame], [pose], shape, 1)
    >>> np.round(tex.mean_colour("torso")).astype(int).tolist()
    [0, 0, 200]
    """
    del homographies  # poses are in frame pixels: the texture does not depend on the camera
    n = len(frames)
    torso, angles = pose_track(poses)
    if torso.shape[0] != n:
        raise ValueError(f"{torso.shape[0]} poses for {n} frames")
    shapes = shapes_per_frame(shape, n)
    idx = list(range(n)) if frame_indices is None else [int(i) for i in frame_indices]
    if not idx:
        raise ValueError("no frames to take the textures from")
    for i in idx:
        if not 0 <= i < n:
            raise IndexError(f"frame index {i} outside 0..{n - 1}")
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction}")

    ref = BodyShape(float(np.mean([shapes[i].height for i in idx])), shapes[idx[0]].proportions)
    ref_parts = ref.parts
    tex_sizes = {
        p: tuple(int(x) for x in (sizes or {}).get(p, texture_size(ref_parts[p], texels_per_px)))
        for p in PART_NAMES
    }
    num = {p: np.zeros((*tex_sizes[p], 3), np.float64) for p in PART_NAMES}
    den = {p: np.zeros(tex_sizes[p], np.float64) for p in PART_NAMES}

    for i in idx:
        frame = np.asarray(frames[i])
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(f"frames must be (M, N, 3) uint8, got {frame.shape} {frame.dtype}")
        fh, fw = frame.shape[:2]
        sh = shapes[i]
        pose = Pose(float(torso[i, 0]), float(torso[i, 1]), angles[i])
        pts: BodyPoints = forward_kinematics(sh, pose, direction)
        labels = render_part_masks(sh, pts, direction, (fw, fh))
        # the weights on the box around the walker with a 1-pixel margin (the erosion of
        # the outline sees the same neighbours as on the whole frame); 0 outside it
        rows = np.flatnonzero(labels.any(axis=1))
        if rows.size == 0:
            continue
        cols = np.flatnonzero(labels.any(axis=0))
        cy0, cy1 = max(int(rows[0]) - 1, 0), min(int(rows[-1]) + 2, fh)
        cx0, cx1 = max(int(cols[0]) - 1, 0), min(int(cols[-1]) + 2, fw)
        crop = labels[cy0:cy1, cx0:cx1]
        present = np.bincount(crop.ravel(), minlength=len(PART_NAMES) + 1) > 0
        parts = sh.parts
        for label, p in enumerate(PART_NAMES, start=1):
            if not present[label]:
                continue
            p0, p1 = pts.parts[p]
            pos = texel_positions(p0, p1, parts[p], tex_sizes[p], direction)
            s_num, s_den = _sample_part(frame, _outline_weights(crop, label), pos, (cx0, cy0))
            num[p] += s_num
            den[p] += s_den

    textures: dict[str, NDArray[np.uint8]] = {}
    coverage: dict[str, NDArray[np.float32]] = {}
    # parts seen somewhere first, so that an unseen part can borrow from its other side
    order = sorted(PART_NAMES, key=lambda q: -float(den[q].sum()))
    for p in order:
        fallback: NDArray[np.float64] | None = None
        other = _other_side(p)
        if den[p].sum() < MIN_COVERAGE and other is not None and other in textures:
            if den[other].sum() >= MIN_COVERAGE:
                tex_o = cv2.resize(
                    textures[other], tex_sizes[p][::-1], interpolation=cv2.INTER_LINEAR
                )
                textures[p] = tex_o
                coverage[p] = np.zeros(tex_sizes[p], np.float32)
                continue
        if den[p].sum() < MIN_COVERAGE:
            seen = [q for q in textures if den[q].sum() >= MIN_COVERAGE]
            if seen:
                fallback = np.mean([num[q].sum((0, 1)) / den[q].sum() for q in seen], axis=0)
        colour = _fill_holes(num[p], den[p], fallback)
        textures[p] = np.clip(np.rint(colour), 0, 255).astype(np.uint8)
        coverage[p] = den[p].astype(np.float32)
    return PartTextures(
        textures={p: textures[p] for p in PART_NAMES},
        coverage={p: coverage[p] for p in PART_NAMES},
        frame_indices=idx,
    )


# --------------------------------------------------------------------------- background


def walker_masks(
    poses: Pose | Sequence[Pose] | tuple[ArrayLike, ArrayLike],
    shape: BodyShape | float | Sequence[BodyShape | float],
    direction: int,
    size: tuple[int, int],
    *,
    grow: int = 2,
) -> list[NDArray[np.bool_]]:
    """Per-frame walker masks (model silhouette dilated by ``grow`` pixels).

    Parameters
    ----------
    poses, shape, direction
        As :func:`recover_textures`.
    size : (width, height)
        Frame size.
    grow : int
        Dilation radius in pixels (covers anti-aliasing and small pose errors).

    Returns
    -------
    list of (height, width) ndarray of bool
    """
    torso, angles = pose_track(poses)
    n = torso.shape[0]
    shapes = shapes_per_frame(shape, n)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow + 1, 2 * grow + 1))
    out = []
    for i in range(n):
        pose = Pose(float(torso[i, 0]), float(torso[i, 1]), angles[i])
        sil = render_silhouette(shapes[i], pose, direction, size)
        out.append((cv2.dilate(sil, k) if grow > 0 else sil) > 0)
    return out


def recover_background(
    frames: Sequence[NDArray[np.uint8]] | NDArray[np.uint8],
    poses: Pose | Sequence[Pose] | tuple[ArrayLike, ArrayLike] | None,
    shape: BodyShape | float | Sequence[BodyShape | float] | None,
    direction: int,
    homographies: ArrayLike | None = None,
    *,
    masks: Sequence[NDArray[Any] | None] | None = None,
    grow: int = 2,
    max_samples: int = 60,
    fill_holes: bool = True,
) -> Background:
    """Background mosaic: per-pixel median over the frames, walker excluded.

    Parameters
    ----------
    frames : sequence of (M, N, 3) ndarray of uint8
    poses, shape, direction
        As :func:`recover_textures`; the walker's model silhouette (dilated
        by ``grow`` px) is left out of the median. May be None when ``masks``
        is given.
    homographies : (K, 3, 3) array_like, optional
        Frame -> reference homographies (``walker.stabilize``); None for a
        fixed camera (the canvas is then the frame itself).
    masks : sequence of (M, N) bool or None, optional
        Walker masks to exclude instead of (or, with poses, in addition to)
        the model silhouettes, e.g. ``walker.detect`` detections.
    grow : int
        Dilation of the model silhouettes, pixels.
    max_samples : int
        At most this many evenly spaced frames enter the median.
    fill_holes : bool
        Inpaint canvas pixels that some frame covers but no sampled frame saw
        free of the walker (``cv2.inpaint``, Telea).

    Returns
    -------
    walker.detect.Background
        The mosaic on its canvas; ``valid`` also includes the inpainted
        pixels. ``Background.in_frame(H, shape)`` warps it into a frame.
    """
    n = len(frames)
    if n == 0:
        raise ValueError("no frames")
    fh, fw = np.asarray(frames[0]).shape[:2]
    if homographies is None:
        hs = np.repeat(np.eye(3)[None], n, axis=0)
        canvas = Canvas(shape=(fh, fw), offset=(0.0, 0.0))
    else:
        hs = np.asarray(homographies, dtype=float)
        canvas = Canvas.covering(hs, (fh, fw))
    exclude: list[NDArray[np.bool_] | None] = [None] * n
    if poses is not None:
        if shape is None:
            raise ValueError("poses need a body shape")
        exclude = list(walker_masks(poses, shape, direction, (fw, fh), grow=grow))
    if masks is not None:
        if len(masks) != n:
            raise ValueError(f"{len(masks)} masks for {n} frames")
        for i, m in enumerate(masks):
            if m is None:
                continue
            mb = np.asarray(m, dtype=bool)
            exclude[i] = mb if exclude[i] is None else (exclude[i] | mb)
    bg = build_background(
        frames, hs, canvas, max_samples=max_samples, min_observations=1, exclude_masks=exclude
    )
    if not fill_holes or bg.valid.all():
        return bg
    # canvas pixels inside some frame's footprint that were never seen free
    footprint = np.zeros(canvas.shape, bool)
    ones = np.full((fh, fw), 255, np.uint8)
    step = max(1, n // 30)
    for i in list(range(0, n, step)) + [n - 1]:
        cover, _ = canvas.warp(ones, hs[i], interpolation=cv2.INTER_NEAREST)
        footprint |= cover > 0
    holes = footprint & ~bg.valid
    if not holes.any():
        return bg
    image = cv2.inpaint(bg.image, holes.astype(np.uint8), 3, cv2.INPAINT_TELEA)
    return Background(image=image, spread=bg.spread, valid=bg.valid | holes, canvas=canvas)

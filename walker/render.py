"""Orthographic side-view rendering of the model walker.

Every part of :mod:`walker.body` projects to a tapered capsule (the convex
hull of two discs). This module turns a pose into capsule polygons and draws
them with OpenCV, back to front in :data:`walker.body.DRAW_ORDER`:

* :func:`render_part_masks` -- label image (part index + 1, 0 background),
  with occlusion resolved by the drawing order;
* :func:`render_silhouette` -- binary mask of the whole walker;
* :func:`render_edges` -- the visible outlines (what an edge detector would
  find on a walker whose parts differ in appearance), including the outlines
  of near limbs over the torso;
* :func:`render_textured` -- each part drawn with a colour or texture and
  cylinder shading onto a given frame, anti-aliased.

Image sizes are given as ``size = (width, height)`` in pixels (the OpenCV and
``--size WxH`` convention); returned arrays are indexed ``[row, col]`` and
have shape ``(height, width)`` or ``(height, width, 3)``. Points are (x, y)
pixels with y down. Polygons are drawn with 4 fractional bits (sub-pixel
accuracy).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from walker.body import (
    DRAW_ORDER,
    LIMB_CHAINS,
    PART_NAMES,
    BodyPoints,
    BodyShape,
    Pose,
    forward_kinematics,
)

__all__ = [
    "capsule_polygon",
    "capsule_polygons",
    "edges_from_labels",
    "part_polygons",
    "render_part_masks",
    "render_silhouette",
    "render_edges",
    "render_textured",
    "render_textured_ref",
    "DEFAULT_COLOURS",
    "Colour",
]

Colour = tuple[int, int, int]

_SHIFT = 4
_SCALE = float(1 << _SHIFT)
#: cv2.fillPoly also fills the pixels the outline passes through, which adds
#: about half a pixel all round; binary masks are drawn from outlines inset by
#: that much so that their area is unbiased.
_RASTER_INSET = 0.5

#: Part label (index + 1) -> depth rank (0 = drawn first, furthest back).
_LABEL_RANK = np.full(len(PART_NAMES) + 1, -1, dtype=np.int16)
for _rank, _name in enumerate(DRAW_ORDER):
    _LABEL_RANK[PART_NAMES.index(_name) + 1] = _rank

_SEAM = np.zeros((len(PART_NAMES) + 1, len(PART_NAMES) + 1), dtype=bool)
for _a, _b in LIMB_CHAINS:
    _ia, _ib = PART_NAMES.index(_a) + 1, PART_NAMES.index(_b) + 1
    _SEAM[_ia, _ib] = _SEAM[_ib, _ia] = True

#: Default BGR colours: shirt, trousers, skin, shoes.
DEFAULT_COLOURS: dict[str, Colour] = {
    "head": (120, 160, 215),
    "torso": (60, 60, 190),
    "upper_arm_near": (60, 60, 190),
    "upper_arm_far": (60, 60, 190),
    "forearm_near": (120, 160, 215),
    "forearm_far": (120, 160, 215),
    "thigh_near": (140, 90, 40),
    "thigh_far": (140, 90, 40),
    "shank_near": (140, 90, 40),
    "shank_far": (140, 90, 40),
    "foot_near": (40, 40, 40),
    "foot_far": (40, 40, 40),
}


def capsule_polygons(
    p0: ArrayLike, p1: ArrayLike, r0: ArrayLike, r1: ArrayLike, n_arc: int = 24
) -> NDArray[np.float64]:
    """Outlines of a batch of tapered capsules (convex hulls of two discs).

    Parameters
    ----------
    p0, p1 : (K, 2) array_like
        Disc centres (x, y) of the K capsules.
    r0, r1 : (K,) array_like
        Disc radii (pixels).
    n_arc : int
        Points per arc (each outline has ``2 * n_arc`` vertices).

    Returns
    -------
    (K, 2 * n_arc, 2) ndarray
        Polygon vertices (x, y): the arc around ``p1`` then the arc around
        ``p0``. Where one disc contains the other, the outline is that disc
        (the other arc collapses to a point inside it).
    """
    p0, p1, r0, r1, theta, beta = _tangents(p0, p1, r0, r1)
    u = _arc_steps(n_arc)
    from walker._kernels import capsule_arcs  # the twin's arcs, bit for bit

    out = np.empty((p0.shape[0], 2 * n_arc, 2))
    capsule_arcs(  # fresh, writable copies: one kernel signature
        np.array(p0, order="C"),
        np.array(p1, order="C"),
        np.array(r0, order="C"),
        np.array(r1, order="C"),
        theta - beta,
        2 * beta,
        theta + beta,
        2 * np.pi - 2 * beta,
        u,
        out,
    )
    return out


def _tangents(p0: ArrayLike, p1: ArrayLike, r0: ArrayLike, r1: ArrayLike) -> tuple[Any, ...]:
    """The capsules as float arrays, each axis's angle and that of its external tangent
    points (from the axis)."""
    p0, p1 = _as_float(p0, 2), _as_float(p1, 2)
    r0, r1 = _as_float(r0, 1), _as_float(r1, 1)
    d = p1 - p0
    length = np.hypot(d[:, 0], d[:, 1])
    theta = np.arctan2(d[:, 1], d[:, 0])
    dr = r0 - r1
    # dr / length, or +-1 where the discs coincide
    ratio = np.divide(dr, length, out=np.where(dr >= 0, 1.0, -1.0), where=length > 1e-9)
    beta = np.arccos(np.minimum(np.maximum(ratio, -1.0), 1.0))  # np.clip's values, faster
    return p0, p1, r0, r1, theta, beta


def _as_float(x: ArrayLike, ndim: int) -> NDArray[np.float64]:
    """``x`` as a float64 array of at least ``ndim`` (1 or 2) dimensions (as is if it is one)."""
    if isinstance(x, np.ndarray) and x.dtype == np.float64 and x.ndim >= ndim:
        return x
    a = np.asarray(x, dtype=float)
    return np.atleast_2d(a) if ndim == 2 else np.atleast_1d(a)


@functools.lru_cache(maxsize=64)
def _arc_steps(n_arc: int) -> NDArray[np.float64]:
    u = np.linspace(0.0, 1.0, n_arc)
    u.flags.writeable = False
    return u


def capsule_polygons_ref(
    p0: ArrayLike, p1: ArrayLike, r0: ArrayLike, r1: ArrayLike, n_arc: int = 24
) -> NDArray[np.float64]:
    """NumPy twin of :func:`capsule_polygons` (its arcs are the kernel
    :func:`walker._kernels.capsule_arcs`)."""
    p0, p1, r0, r1, theta, beta = _tangents(p0, p1, r0, r1)
    u = np.linspace(0.0, 1.0, n_arc)
    t1 = (theta - beta)[:, None] + (2 * beta)[:, None] * u  # front arc around p1
    t0 = (theta + beta)[:, None] + (2 * np.pi - 2 * beta)[:, None] * u  # back arc around p0
    arc1 = p1[:, None, :] + r1[:, None, None] * np.stack([np.cos(t1), np.sin(t1)], axis=-1)
    arc0 = p0[:, None, :] + r0[:, None, None] * np.stack([np.cos(t0), np.sin(t0)], axis=-1)
    return np.concatenate([arc1, arc0], axis=1)


def capsule_polygon(
    p0: ArrayLike, p1: ArrayLike, r0: float, r1: float, n_arc: int = 24
) -> NDArray[np.float64]:
    """Outline ``(2 * n_arc, 2)`` of one tapered capsule; see :func:`capsule_polygons`."""
    return capsule_polygons(np.reshape(p0, (1, 2)), np.reshape(p1, (1, 2)), [r0], [r1], n_arc)[0]


def _n_arc(shape: BodyShape) -> int:
    # about 1.5 px between outline points on the largest disc
    rmax = float(np.max(shape.radii()))
    return int(np.clip(np.ceil(np.pi * rmax / 1.5), 8, 64))


def _points_for(shape: BodyShape, pose: Pose | BodyPoints, direction: int) -> BodyPoints:
    if isinstance(pose, BodyPoints):
        return pose
    pts = forward_kinematics(shape, pose, direction)
    if np.ndim(pts.joints["hip"]) != 1:
        raise ValueError("rendering takes a single pose, not a batch")
    return pts


def part_polygons(
    shape: BodyShape, pose: Pose | BodyPoints, direction: int = 1, inset: float = 0.0
) -> dict[str, NDArray[np.float64]]:
    """Capsule outline of each part, ``part -> (M, 2)`` (x, y) pixels, PART_NAMES order.

    ``inset`` shrinks every radius by that many pixels (at least to 0.25 px).
    """
    polys = _polygon_array(shape, pose, direction, inset)
    return {n: polys[i] for i, n in enumerate(PART_NAMES)}


def _polygon_array(
    shape: BodyShape, pose: Pose | BodyPoints, direction: int, inset: float
) -> NDArray[np.float64]:
    """The outlines of :func:`part_polygons` as one ``(12, M, 2)`` array."""
    pts = _points_for(shape, pose, direction)
    if pts.part_ends is not None:
        p0, p1 = pts.part_ends
    else:
        p0 = np.stack([pts.parts[n][0] for n in PART_NAMES])
        p1 = np.stack([pts.parts[n][1] for n in PART_NAMES])
    radii = shape.__dict__.get("_render_radii")
    if radii is None:  # cached on the (frozen) shape, as a cached_property is
        radii = shape.__dict__["_render_radii"] = (shape.radii(), _n_arc(shape))
    r = np.maximum(radii[0] - inset, 0.25)
    return capsule_polygons(p0, p1, r[:, 0], r[:, 1], radii[1])


def _fixed(poly: NDArray[np.float64], offset: tuple[float, float] = (0.0, 0.0)) -> NDArray:
    q = (poly - np.asarray(offset, dtype=float)) * _SCALE
    return np.rint(q).astype(np.int32)  # np.round's values (rint), (M, 2) for fillPoly


def _fixed_parts(polys: NDArray[np.float64]) -> NDArray[np.int32]:
    """:func:`_fixed` of each part of a ``(12, M, 2)`` outline array, PART_NAMES order
    (index it by part: ``(M, 2)`` each)."""
    return np.rint(polys * _SCALE).astype(np.int32)


#: Part indices in drawing order, and their labels.
_DRAW_INDEX = [PART_NAMES.index(n) for n in DRAW_ORDER]


def _check_size(size: tuple[int, int]) -> tuple[int, int]:
    w, h = int(size[0]), int(size[1])
    if w <= 0 or h <= 0:
        raise ValueError(f"size must be (width, height) > 0, got {size}")
    return w, h


def render_part_masks(
    shape: BodyShape, pose: Pose | BodyPoints, direction: int, size: tuple[int, int]
) -> NDArray[np.uint8]:
    """Per-part label image with occlusion by depth order.

    Parameters
    ----------
    shape : BodyShape
    pose : Pose or BodyPoints
        A single pose (or its precomputed forward kinematics).
    direction : {+1, -1}
        Walking direction (+1 right).
    size : (width, height)

    Returns
    -------
    (height, width) ndarray of uint8
        ``PART_NAMES.index(part) + 1`` where a part is visible, 0 elsewhere.
    """
    w, h = _check_size(size)
    fixed = _fixed_parts(_polygon_array(shape, pose, direction, _RASTER_INSET))
    labels = np.zeros((h, w), dtype=np.uint8)
    for i in _DRAW_INDEX:
        cv2.fillPoly(labels, [fixed[i]], i + 1, cv2.LINE_8, shift=_SHIFT)
    return labels


def render_silhouette(
    shape: BodyShape, pose: Pose | BodyPoints, direction: int, size: tuple[int, int]
) -> NDArray[np.uint8]:
    """Binary silhouette (255 inside the walker, 0 outside), ``(height, width)`` uint8."""
    w, h = _check_size(size)
    mask = np.zeros((h, w), dtype=np.uint8)
    # one call per part: fillPoly XORs overlapping contours
    for p in _fixed_parts(_polygon_array(shape, pose, direction, _RASTER_INSET)):
        cv2.fillPoly(mask, [p], 255, cv2.LINE_8, shift=_SHIFT)
    return mask


def edges_from_labels(labels: NDArray[np.uint8], seams: bool = False) -> NDArray[np.uint8]:
    """Occluding contours of a part label image.

    A pixel is an edge pixel when one of its 4-neighbours shows a different
    part (or background) that lies *behind* it; each contour is therefore 1
    pixel thick and lies on the occluding part (the outer outline lies just
    inside the silhouette).

    Parameters
    ----------
    labels : (H, W) ndarray of uint8
        From :func:`render_part_masks`.
    seams : bool
        Also mark the outlines between parts joined in one limb chain
        (torso-head, thigh-shank, shank-foot, upper arm-forearm). Off by
        default: clothing hides those.

    Returns
    -------
    (H, W) ndarray of uint8
        255 on edges, 0 elsewhere.
    """
    h, w = labels.shape
    edge = np.zeros((h, w), dtype=np.uint8)
    rows_any = np.flatnonzero(labels.any(axis=1))
    if rows_any.size == 0:
        return edge
    cols_any = np.flatnonzero(labels.any(axis=0))
    r0, r1 = rows_any[0], rows_any[-1] + 1
    c0, c1 = cols_any[0], cols_any[-1] + 1
    crop = labels[r0:r1, c0:c1]
    ch, cw = crop.shape
    lp = np.pad(crop, 1)
    rank = _LABEL_RANK[lp]
    c = lp[1:-1, 1:-1]
    rc = rank[1:-1, 1:-1]
    out = np.zeros((ch, cw), dtype=bool)
    for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        n = lp[1 + dy : ch + 1 + dy, 1 + dx : cw + 1 + dx]
        rows, cols = np.nonzero(n != c)
        if rows.size == 0:
            continue
        keep = rank[1 + dy + rows, 1 + dx + cols] < rc[rows, cols]
        if not seams:
            keep &= ~_SEAM[c[rows, cols], n[rows, cols]]
        out[rows[keep], cols[keep]] = True
    edge[r0:r1, c0:c1] = out.astype(np.uint8) * 255
    return edge


def render_edges(
    shape: BodyShape,
    pose: Pose | BodyPoints,
    direction: int,
    size: tuple[int, int],
    seams: bool = False,
) -> NDArray[np.uint8]:
    """Edge image of the walker: outer outline plus internal occluding contours.

    Parameters
    ----------
    shape, pose, direction, size
        As :func:`render_part_masks`.
    seams : bool
        See :func:`edges_from_labels`.

    Returns
    -------
    (height, width) ndarray of uint8
        255 on edges (1 pixel thick), 0 elsewhere.
    """
    return edges_from_labels(render_part_masks(shape, pose, direction, size), seams=seams)


def _as_colour(c: object) -> NDArray[np.float32] | None:
    arr = np.asarray(c)
    if arr.ndim == 1 and arr.size == 3:
        return arr.astype(np.float32)
    return None


def render_textured(
    shape: BodyShape,
    pose: Pose | BodyPoints,
    direction: int,
    frame: NDArray[np.uint8],
    appearance: Mapping[str, ArrayLike] | None = None,
    *,
    shade: Mapping[str, float] | None = None,
    ambient: float = 0.55,
    antialias: bool = True,
) -> NDArray[np.uint8]:
    """Draw the walker with colours or textures and cylinder shading onto a frame.

    Parameters
    ----------
    shape, pose, direction
        As :func:`render_part_masks`.
    frame : (H, W, 3) ndarray of uint8
        Background; not modified.
    appearance : mapping part -> BGR colour (3,) or texture (th, tw, 3) uint8
        Missing parts use :data:`DEFAULT_COLOURS`. A texture is mapped in
        part coordinates: rows run along the axis from the rounded start cap
        (row 0) to the rounded end cap (last row); columns run across the part
        from one side (col 0) to the other (last col); for a part hanging
        downward the last column is on the walking-direction side.
    shade : mapping part -> float, optional
        Brightness factor per part (e.g. 0.75 for the far limbs).
    ambient : float
        Brightness at the part's silhouette edge relative to its axis
        (``ambient + (1 - ambient) * sqrt(1 - s^2)`` across the width).
    antialias : bool
        Anti-aliased part outlines.

    Returns
    -------
    (H, W, 3) ndarray of uint8
        A new image, equal to :func:`render_textured_ref`'s (the per-pixel work is
        the kernels :func:`walker._kernels.part_shading` and ``blend_part``).
    """
    from walker._kernels import blend_part, part_shading

    if frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"frame must be (H, W, 3), got {frame.shape}")
    pts = _points_for(shape, pose, direction)
    out = frame.copy()
    fh, fw = frame.shape[:2]
    ps = shape.parts
    appearance = appearance or {}
    shade = shade or {}
    line = cv2.LINE_AA if antialias else cv2.LINE_8
    s = int(direction)
    polys = _polygon_array(shape, pts, direction, 0.0)
    lo, hi = np.floor(polys.min(axis=1)), np.ceil(polys.max(axis=1))
    no_sample, no_maps = np.zeros((1, 1, 3), np.uint8), np.zeros((2, 1, 1), np.float32)
    for i in _DRAW_INDEX:
        name = PART_NAMES[i]
        x0, y0 = max(int(lo[i, 0]) - 1, 0), max(int(lo[i, 1]) - 1, 0)
        x1, y1 = min(int(hi[i, 0]) + 2, fw), min(int(hi[i, 1]) + 2, fh)
        if x1 <= x0 or y1 <= y0:
            continue
        p0, p1 = (np.asarray(x, dtype=float) for x in pts.parts[name])
        r0, r1 = ps[name].r_start, ps[name].r_end
        alpha = np.zeros((y1 - y0, x1 - x0), dtype=np.uint8)
        cv2.fillPoly(alpha, [_fixed(polys[i], (x0, y0))], 255, line, shift=_SHIFT)
        d = p1 - p0
        length = float(np.hypot(d[0], d[1]))
        dn = d / length if length > 1e-9 else np.array([0.0, 1.0])
        src = appearance.get(name, DEFAULT_COLOURS.get(name, (128, 128, 128)))
        colour = _as_colour(src)
        tex = None if colour is not None else np.ascontiguousarray(np.asarray(src, np.uint8))
        th, tw = (1, 1) if tex is None else tex.shape[:2]
        g = [p0[0], p0[1], dn[0], dn[1], s * dn[1], -s * dn[0], max(length, 1e-6), r0, r1 - r0]
        g += [1e-3, ambient, 1.0 - ambient, shade.get(name, 1.0), r0 + length + r1, th - 1]
        g += [0.5 * (tw - 1)]
        light = np.empty(alpha.shape, np.float32)
        # texture coordinates (x, y) where textured, else unused placeholders
        maps = np.zeros((2, *alpha.shape), np.float32) if tex is not None else no_maps
        part_shading(x0, y0, np.array(g, np.float32), alpha, tex is not None, light, *maps)
        if tex is not None:
            sample = cv2.remap(tex, *maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        blend_part(
            out,
            x0,
            y0,
            alpha,
            light,
            colour if colour is not None else np.zeros(3, np.float32),
            sample if tex is not None else no_sample,
            tex is not None,
        )
    return out


def render_textured_ref(
    shape: BodyShape,
    pose: Pose | BodyPoints,
    direction: int,
    frame: NDArray[np.uint8],
    appearance: Mapping[str, ArrayLike] | None = None,
    *,
    shade: Mapping[str, float] | None = None,
    ambient: float = 0.55,
    antialias: bool = True,
) -> NDArray[np.uint8]:
    """NumPy twin of :func:`render_textured` (the same parameters and image)."""
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"frame must be (H, W, 3), got {frame.shape}")
    pts = _points_for(shape, pose, direction)
    out = frame.copy()
    fh, fw = frame.shape[:2]
    ps = shape.parts
    appearance = appearance or {}
    shade = shade or {}
    line = cv2.LINE_AA if antialias else cv2.LINE_8
    s = int(direction)
    polys = part_polygons(shape, pts, direction)
    for name in DRAW_ORDER:
        p0, p1 = (np.asarray(x, dtype=float) for x in pts.parts[name])
        r0, r1 = ps[name].r_start, ps[name].r_end
        poly = polys[name]
        x0 = max(int(np.floor(poly[:, 0].min())) - 1, 0)
        y0 = max(int(np.floor(poly[:, 1].min())) - 1, 0)
        x1 = min(int(np.ceil(poly[:, 0].max())) + 2, fw)
        y1 = min(int(np.ceil(poly[:, 1].max())) + 2, fh)
        if x1 <= x0 or y1 <= y0:
            continue
        bw, bh = x1 - x0, y1 - y0
        alpha = np.zeros((bh, bw), dtype=np.uint8)
        cv2.fillPoly(alpha, [_fixed(poly, (x0, y0))], 255, line, shift=_SHIFT)
        a = alpha.astype(np.float32) * (1.0 / 255.0)

        # part coordinates of the bbox pixels: along the axis and across it
        d = p1 - p0
        length = float(np.hypot(d[0], d[1]))
        dn = d / length if length > 1e-9 else np.array([0.0, 1.0])
        nrm = s * np.array([dn[1], -dn[0]])
        xs = np.arange(x0, x1, dtype=np.float32) - np.float32(p0[0])
        ys = np.arange(y0, y1, dtype=np.float32) - np.float32(p0[1])
        along = xs[None, :] * np.float32(dn[0]) + ys[:, None] * np.float32(dn[1])
        across = xs[None, :] * np.float32(nrm[0]) + ys[:, None] * np.float32(nrm[1])
        frac = np.clip(along / np.float32(max(length, 1e-6)), 0.0, 1.0)
        rad = np.float32(r0) + np.float32(r1 - r0) * frac
        sig = np.clip(across / np.maximum(rad, np.float32(1e-3)), -1.0, 1.0)
        light = np.float32(ambient) + np.float32(1.0 - ambient) * np.sqrt(1.0 - sig * sig)
        light *= np.float32(shade.get(name, 1.0))

        src = appearance.get(name, DEFAULT_COLOURS.get(name, (128, 128, 128)))
        colour = _as_colour(src)
        if colour is not None:
            col = light[..., None] * colour[None, None, :]
        else:
            tex = np.ascontiguousarray(np.asarray(src, dtype=np.uint8))
            th, tw = tex.shape[:2]
            total = np.float32(r0 + length + r1)
            map_y = (along + np.float32(r0)) / total * np.float32(th - 1)
            map_x = (sig + 1.0) * np.float32(0.5 * (tw - 1))
            sample = cv2.remap(
                tex,
                map_x.astype(np.float32),
                map_y.astype(np.float32),
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REPLICATE,
            )
            col = light[..., None] * sample.astype(np.float32)
        region = out[y0:y1, x0:x1].astype(np.float32)
        region += a[..., None] * (col - region)
        out[y0:y1, x0:x1] = np.clip(region + 0.5, 0, 255).astype(np.uint8)
    return out

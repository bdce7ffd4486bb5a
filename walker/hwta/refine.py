"""Absolute refinement of the tracked angles against the frame's edges (:mod:`walker.hwta`).

The limb tracker (:mod:`walker.hwta.limbs`) measures *increments* (optical
flow between consecutive frames) and restarts at the anchors from the walking
prior, so a walker whose gait departs from the prior in a way that repeats
every cycle (a knee that never straightens, a higher swing peak, a trunk that
leans back) keeps most of that departure out of the output: the flow cannot
observe a constant offset. This step looks at each frame by itself:

1. **Per frame, per chain** (each leg: hip, knee, ankle; each arm:
   shoulder, elbow, the far one by its outline clear of the other parts;
   the trunk: its lean, the limbs keeping their absolute angles), on every
   few frames, a grid search around the tracked
   angles for the pose whose visible model outline lies on the frame's
   edges: the mean truncated squared distance (paper Eq. 5) from the model's
   outline points to the nearest data edge of similar orientation (the phase
   filter of Eq. 6), from the distance and phase maps of
   :func:`walker.recognize.data_features`. Outline points hidden behind a part
   drawn in front of them at the tracked pose, or on a seam inside one limb,
   do not count. The searches use the model walker at the body height that
   fits the edges best (a few scales tried on the legs first): near a
   straight knee the leg's length is the knee angle's most sensitive cue
   (1 % too long a leg reads as about 10 degrees of flexion), and the
   detected heights are a few per cent off.
2. **Pooled over the cycles**: the per-frame departures from the tracked
   angles are noisy (the grid step, edges of the other leg and of the
   clothes), but the departure of a walker from the prior repeats every
   cycle. Per angle a low-order Fourier series in the pose (the refined pose
   of the anchors) is fitted to them by iteratively reweighted least squares
   (Huber weights, ridge towards zero), and the tracked angles are moved by
   it.
3. **Again** (``RefineSettings.iterations``): the searches and the pooling
   are repeated around the corrected angles, on the same edge maps.

The outline of each part is its capsule's two end arcs and points along its
two straight sides (``RefineSettings.side_spacing``): the arcs alone sample
where a part ends, i.e. mostly its length, while the sides carry its
direction.

Conventions: as :mod:`walker.hwta` (images ``[row, col]``, points ``(x, y)``,
angles in degrees).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from walker.body import (
    ANGLE_NAMES,
    LIMB_CHAINS,
    PART_NAMES,
    WINTER,
    BodyShape,
    Pose,
    Proportions,
    forward_kinematics,
)
from walker.hwta import _kernels
from walker.recognize import CanonicalFrame, MatchSettings, data_features
from walker.render import _LABEL_RANK, _n_arc, capsule_polygons, render_part_masks

__all__ = ["RefineSettings", "EdgeRefinement", "refine_angles", "outline_cost"]

_IDX = {n: i for i, n in enumerate(ANGLE_NAMES)}
_SEAM = np.zeros((len(PART_NAMES) + 1, len(PART_NAMES) + 1), dtype=bool)
for _a, _b in LIMB_CHAINS:
    _ia, _ib = PART_NAMES.index(_a) + 1, PART_NAMES.index(_b) + 1
    _SEAM[_ia, _ib] = _SEAM[_ib, _ia] = True

#: The chains searched: name -> (angles searched, parts whose outline is scored,
#: the joints the parts turn about, the sign of each angle in the parts' absolute
#: hanging angles: thigh = hip, shank = hip - knee, foot = hip - knee + ankle,
#: upper arm = shoulder, forearm = shoulder + elbow, all minus the trunk lean).
CHAINS: dict[str, tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...], tuple[float, ...]]] = {
    f"leg_{side}": (
        (f"hip_{side}", f"knee_{side}", f"ankle_{side}"),
        (f"thigh_{side}", f"shank_{side}", f"foot_{side}"),
        ("hip", f"knee_{side}", f"ankle_{side}"),
        (1.0, -1.0, 1.0),
    )
    for side in ("near", "far")
}
CHAINS.update(
    {
        f"arm_{side}": (
            (f"shoulder_{side}", f"elbow_{side}"),
            (f"upper_arm_{side}", f"forearm_{side}"),
            ("shoulder", f"elbow_{side}"),
            (1.0, 1.0),
        )
        for side in ("near", "far")
    }
)
CHAINS["trunk"] = (("torso",), ("torso", "head"), ("centre",), (1.0,))
#: Angles relative to the trunk axis whose chain keeps its absolute angles when
#: the trunk lean is corrected.
_ON_TRUNK = ("hip_near", "hip_far", "shoulder_near", "shoulder_far")


@dataclass(frozen=True)
class RefineSettings:
    """Parameters of :func:`refine_angles`.

    Attributes
    ----------
    canonical_height : float
        Body height of the canonical ROI the edges are taken in, pixels.
    margin : int
        ROI margin, pixels.
    leg_steps : tuple of (float, int)
        Grid of each leg angle (hip, knee, ankle): ``(step_deg, half_count)``
        each, i.e. ``step * (-half..half)`` around the tracked angle.
    trunk_step : (float, int)
        The same for the trunk lean.
    fine_step : float
        Second, finer grid around the best coarse point (``(-1, 0, 1) *
        fine_step`` on every angle of the chain); 0 skips it.
    truncate : float
        Distance (pixels) beyond which an outline point costs the same.
    orient_tol_deg : float
        Phase filter: an edge whose orientation differs more than this from
        the outline's normal does not count.
    min_points : int
        Fewest visible outline points for a frame's chain to be used.
    harmonics : int
        Harmonics of the pooled departure per angle (0: a constant).
    ridge : float
        Ridge weight on the Fourier coefficients, in units of frames' weights.
    huber_deg : float
        Huber threshold of the pooled fit, degrees.
    max_correction_deg : float
        Largest correction applied to any angle at any frame.
    shrink : float
        James-Stein shrinkage of each angle's pooled correction towards zero,
        by ``shrink * n_coef / chi2`` (``chi2``: the coefficients' squared
        size over their scatter); 0: none. ``chi2`` grows with the number of
        searched frames, so this goes with ``frame_step``: 8 on every frame
        shrinks a correction the samples cannot tell from zero as 4 did on
        every second frame.
    frame_step : int
        Search every this many frames (the correction is pooled over the
        cycles, so a subsample suffices). Measured in session 13: every frame
        (1, with ``shrink`` 8 and ``far_arm_shrink`` 12) instead of every
        second one (2, with 4 and 8) doubles the refinement's cost (the whole
        capture about 2.7 fps slower at 640x480: static_cam 30.6 -> 28.0, pan
        23.6 -> 21.0) for mean joint RMSE standard 1.29 -> 1.25 deg,
        generality 2.63 -> 2.57, development 3.66 -> 3.53; held-out h100-h105
        five of six 0.04-0.20 deg better, h102 4.57 -> 4.79. Not the default:
        the speed target (30 fps) outweighs those gains.
    scales : tuple of float
        Model scales (body height over the given one) tried first on the
        legs, every ``scale_frame_stride``-th searched frame; the best (a
        parabola through the best three) is used for the searches. Empty:
        the given heights.
    scale_frame_stride : int
    grid_extend : int
        While the best scale is at an end of ``scales`` (or the best shift at
        an end of ``vertical_shifts``), one more value beyond it is tried (the
        ends' spacing), up to this many times, so that the parabola has a
        point on each side. On the real Sports2D clip the best of the three
        scales was the lowest, 0.96, and was used as it was; with 0.93 tried
        too the parabola puts it at 0.973. Of the 17 generated scenes it moved
        two (``room_textured_d43``, ``room_turn_d44``, whose second pass had
        its shift at 2.0, the grid's end, and now 1.19).
    side_spacing : float
        Outline points along each capsule's two straight sides, about this many
        canonical pixels apart (0: the end arcs only). The arcs sample a part's
        ends, i.e. mostly its length; the sides carry its direction, which is
        what the angles are (with the arcs alone a leg 2 % too long pulled the
        knee about 5 degrees towards flexion).
    iterations : int
        Passes of search and pooling, each around the angles the passes before
        it corrected (the grids are centred there and the shrinkage takes what
        is left again); the edge maps and the model scale are found once.
    later_leg_steps : tuple of (float, int)
        The leg grid of the passes after the first (empty: ``leg_steps``).
    far_arm_clearance : float
        The far arm's outline points count only this many canonical pixels or
        more from every other part at the tracked pose: it hangs behind the
        torso and the near arm, and its points next to them found *their*
        edges (on the standard scenes, whose arms keep to the prior, the far
        elbow was pulled about 3 degrees towards extension).
    far_arm_shrink : float
        ``shrink`` of the far arm's pooled corrections (few frames show it;
        see ``frame_step``).
    vertical_shifts : tuple of float
        Downward shifts of the whole model (canonical pixels) tried after the
        scales, on the same frames, scored by the legs and the trunk; the best
        (a parabola through the best three) moves every frame's model, and the
        scales are searched again there. Empty: none. The placed torso sits
        0.5-2 px too high on the generated scenes (measured against their
        truth) and the scales alone make up for part of it with a taller
        model; this finds about half of the shift (tried: searched jointly
        with the scales, on a 3 x 3 grid; the standard scenes got worse).
    """

    canonical_height: float = 96.0
    margin: int = 6
    leg_steps: tuple[tuple[float, int], ...] = ((4.0, 3), (4.0, 3), (4.0, 2))
    trunk_step: tuple[float, int] = (2.0, 4)
    fine_step: float = 2.0
    truncate: float = 4.0
    orient_tol_deg: float = 30.0
    min_points: int = 12
    harmonics: int = 2
    ridge: float = 1.0
    huber_deg: float = 4.0
    max_correction_deg: float = 15.0
    frame_step: int = 2
    shrink: float = 4.0
    scales: tuple[float, ...] = (0.96, 0.99, 1.02)
    scale_frame_stride: int = 3
    grid_extend: int = 2
    side_spacing: float = 1.5
    iterations: int = 3
    later_leg_steps: tuple[tuple[float, int], ...] = ()
    far_arm_clearance: float = 3.0
    far_arm_shrink: float = 8.0
    vertical_shifts: tuple[float, ...] = (-2.0, 0.0, 2.0)


@dataclass(frozen=True)
class EdgeRefinement:
    """Result of :func:`refine_angles`.

    Attributes
    ----------
    angles : (N, 12) ndarray
        Refined angles, degrees.
    frame_departure : (N, 12) ndarray
        Per-frame best grid departure from the input angles (``nan`` where a
        chain was not searched or had too few visible points).
    correction : (N, 12) ndarray
        The pooled correction added to the input angles.
    scale : float
        Model scale the searches used: the body height that fits the edges
        best over the given heights (1: as given).
    scale_costs : tuple of float
        The summed leg cost at each scale tried: ``RefineSettings.scales``, and
        the ones beyond its ends (``RefineSettings.grid_extend``), in order.
    vertical_shift : float
        The downward shift of the model the searches used, canonical pixels
        (``RefineSettings.vertical_shifts``).
    """

    angles: NDArray[np.float64]
    frame_departure: NDArray[np.float64]
    correction: NDArray[np.float64]
    scale: float = 1.0
    scale_costs: tuple[float, ...] = ()
    vertical_shift: float = 0.0


class _Outline:
    """Outline points of some parts for a batch of poses (capsule vertices)."""

    def __init__(
        self,
        shape: BodyShape,
        direction: int,
        n_arc: int | None = None,
        side_spacing: float = 0.0,
        side_counts: NDArray[np.int64] | None = None,
    ) -> None:
        self.shape = shape
        self.direction = int(direction)
        self.radii = shape.radii()
        self.n_arc = _n_arc(shape) if n_arc is None else int(n_arc)
        # points on each capsule's two straight sides (their tangents), per part;
        # the arcs alone sample the parts' ends, i.e. mostly their lengths
        if side_counts is not None:
            self.side_counts = np.asarray(side_counts, dtype=np.int64)
        elif side_spacing > 0:
            parts = shape.parts
            lengths = np.array([parts[p].length for p in PART_NAMES], dtype=float)
            self.side_counts = np.maximum(np.floor(lengths / side_spacing), 0).astype(np.int64)
        else:
            self.side_counts = np.zeros(len(PART_NAMES), dtype=np.int64)

    def _layout(self, parts: tuple[str, ...]) -> tuple[Any, ...]:
        """Per ``parts``: their indices, each arc point's part, the side point counts, each
        side point's position in ``parts`` and along its side, and its part (cached)."""
        cache = self.__dict__.setdefault("_layouts", {})
        if parts not in cache:
            idx = [PART_NAMES.index(p) for p in parts]
            part = np.repeat(np.asarray(idx, dtype=np.int64), 2 * self.n_arc)
            counts = self.side_counts[idx]
            # the straight sides: from the arc around p0's end to the arc around p1's
            # start (side A) and from p1's arc end to p0's arc start (side B), ``counts``
            # points each
            j = np.repeat(np.arange(len(idx)), counts)  # each side point's position in parts
            first = np.cumsum(counts) - counts
            u = (np.arange(j.size) - first[j] + 0.5) / counts[j]
            cache[parts] = (idx, part, counts, j, u, np.asarray(idx, dtype=np.int64)[j])
            for a in cache[parts][1:]:
                a.flags.writeable = False
        return tuple(cache[parts])

    def points_of(
        self, pts: Any, parts: Sequence[str]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
        """Vertices ``(B, P, 2)``, their normal orientation ``(B, P)`` in [0, pi) and part
        index (P,), from the forward kinematics ``pts`` (:class:`walker.body.BodyPoints`)."""
        idx, part, counts, j, u, side_part = self._layout(tuple(parts))
        if pts.part_ends is not None and tuple(parts) == PART_NAMES:  # one pose, every part
            p0, p1 = pts.part_ends[0][None], pts.part_ends[1][None]  # (1, K, 2)
        else:
            p0 = np.stack([np.atleast_2d(pts.parts[p][0]) for p in parts], axis=1)  # (B, K, 2)
            p1 = np.stack([np.atleast_2d(pts.parts[p][1]) for p in parts], axis=1)
        b, k = p0.shape[:2]
        r0 = np.broadcast_to(self.radii[idx, 0], (b, k)).ravel()
        r1 = np.broadcast_to(self.radii[idx, 1], (b, k)).ravel()
        poly = capsule_polygons(p0.reshape(-1, 2), p1.reshape(-1, 2), r0, r1, self.n_arc)
        m = poly.shape[1]
        centres = np.concatenate(
            [
                np.repeat(p1.reshape(-1, 1, 2), self.n_arc, axis=1),
                np.repeat(p0.reshape(-1, 1, 2), m - self.n_arc, axis=1),
            ],
            axis=1,
        )
        nrm = poly - centres
        orient = np.mod(np.arctan2(nrm[..., 1], nrm[..., 0]), np.pi)
        xy_all = poly.reshape(b, k, m, 2)
        if not counts.any():
            return poly.reshape(b, k * m, 2), orient.reshape(b, k * m), part
        sides = []
        for s0, s1 in ((m - 1, 0), (self.n_arc - 1, self.n_arc)):
            a, z = xy_all[:, j, s0], xy_all[:, j, s1]  # (B, S, 2)
            d = z - a
            nrm = np.mod(np.arctan2(d[..., 1], d[..., 0]) + 0.5 * np.pi, np.pi)
            sides.append((a + d * u[None, :, None], nrm))
        return (
            np.concatenate([poly.reshape(b, k * m, 2), sides[0][0], sides[1][0]], axis=1),
            np.concatenate([orient.reshape(b, k * m), sides[0][1], sides[1][1]], axis=1),
            np.concatenate([part, side_part, side_part]),
        )


def _visible(
    xy: NDArray[np.float64], part: NDArray[np.int64], labels: NDArray[np.uint8]
) -> NDArray[np.bool_]:
    """Outline points (of the base pose) not covered by a part in front, nor on a seam."""
    h, w = labels.shape
    xi = np.rint(xy[:, 0]).astype(np.int64)
    yi = np.rint(xy[:, 1]).astype(np.int64)
    inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    lab = np.zeros(xy.shape[0], dtype=np.int64)
    lab[inside] = labels[yi[inside], xi[inside]]
    own = part + 1
    rank_own = _LABEL_RANK[own]
    rank_lab = _LABEL_RANK[lab]
    ok = (lab == 0) | (lab == own) | ((rank_lab < rank_own) & ~_SEAM[own, lab])
    return np.asarray(ok & inside, dtype=bool)


class _FrameOutline:
    """One frame's base pose: joints, every part's outline points and which are visible."""

    def __init__(self, out: _Outline, base: Pose, size: tuple[int, int]) -> None:
        self.out = out
        self.pts = forward_kinematics(out.shape, base, out.direction)
        xy, orient, part = out.points_of(self.pts, PART_NAMES)
        self.xy, self.orient, self.part = xy[0], orient[0], part
        labels = render_part_masks(out.shape, self.pts, out.direction, size)
        self.visible = _visible(self.xy, part, labels)  # not hidden by a part in front
        self.labels = labels

    def clear_of_others(self, parts: Sequence[str], clearance: float) -> NDArray[np.bool_]:
        """Outline points at least ``clearance`` pixels from every part not in ``parts``."""
        free_label = np.zeros(256, dtype=np.uint8)  # the background and ``parts``
        free_label[[0] + [PART_NAMES.index(p) + 1 for p in parts]] = 1
        free = free_label[self.labels]
        dist = cv2.distanceTransform(free, cv2.DIST_L2, 3)
        h, w = dist.shape
        xi = np.clip(np.rint(self.xy[:, 0]).astype(np.int64), 0, w - 1)
        yi = np.clip(np.rint(self.xy[:, 1]).astype(np.int64), 0, h - 1)
        return np.asarray(dist[yi, xi] >= clearance, dtype=bool)

    def joint(self, name: str) -> NDArray[np.float64]:
        return np.asarray(self.pts.joints[name], dtype=float).reshape(2)


def outline_cost(
    xy: NDArray[np.float64],
    orient: NDArray[np.float64],
    dist: NDArray[np.float32],
    phase: NDArray[np.float32],
    truncate: float,
    orient_tol: float,
) -> NDArray[np.float64]:
    """Mean truncated squared edge distance of outline points, per pose of a batch.

    Parameters
    ----------
    xy : (B, P, 2) ndarray
        Outline points, ROI pixels.
    orient : (B, P) ndarray
        Their normal orientation, radians in [0, pi).
    dist, phase : (h, w) ndarray
        Distance and phase maps of the data edges
        (:func:`walker.recognize.distance_phase_maps`).
    truncate : float
        Pixels.
    orient_tol : float
        Radians.

    Returns
    -------
    (B,) ndarray
        In ``[0, truncate**2]``; a point off the ROI or whose nearest edge's
        orientation differs by more than ``orient_tol`` costs ``truncate**2``.
    """
    h, w = dist.shape
    xi = np.rint(xy[..., 0]).astype(np.int64)
    yi = np.rint(xy[..., 1]).astype(np.int64)
    inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    xi = np.clip(xi, 0, w - 1)
    yi = np.clip(yi, 0, h - 1)
    d = np.minimum(dist[yi, xi].astype(np.float64), truncate)
    dphi = np.abs(phase[yi, xi] - orient)
    dphi = np.minimum(dphi, np.pi - dphi)
    c = np.where(inside & (dphi <= orient_tol), d * d, truncate * truncate)
    return np.asarray(c.mean(axis=-1), dtype=np.float64)


def _grid(steps: Sequence[tuple[float, int]]) -> NDArray[np.float64]:
    axes = [step * np.arange(-half, half + 1, dtype=float) for step, half in steps]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def _rotate(
    xy: NDArray[np.float64], pivot: NDArray[np.float64], ang: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Points ``(P, 2)`` turned about ``pivot`` by each of ``ang`` (B,), radians: ``(B, P, 2)``."""
    c, s = np.cos(ang)[:, None], np.sin(ang)[:, None]
    dx, dy = xy[None, :, 0] - pivot[0], xy[None, :, 1] - pivot[1]
    return np.stack([pivot[0] + c * dx - s * dy, pivot[1] + s * dx + c * dy], axis=-1)


@functools.lru_cache(maxsize=64)
def _coarse_grid(steps: tuple[tuple[float, int], ...]) -> tuple[Any, Any]:
    """The grid ``step * (-half..half)`` of each angle (degrees), padded to (K, G), and
    the counts (K,) (:func:`walker.hwta._kernels.chain_grid_search`)."""
    axes = [step * np.arange(-half, half + 1, dtype=float) for step, half in steps]
    counts = np.array([a.size for a in axes], dtype=np.int64)
    grid = np.zeros((len(axes), int(counts.max())))
    for k, a in enumerate(axes):
        grid[k, : a.size] = a
    grid.flags.writeable = False
    counts.flags.writeable = False
    return grid, counts


@functools.lru_cache(maxsize=64)
def _chain_consts(chain: str, n_segments: int | None) -> tuple[Any, ...]:
    """One chain's parts and pivots, its angle count, which parts it scores (a bool per
    part index), each part's segment and the angles' signs (:func:`_chain_departure`)."""
    spec = CHAINS[chain]
    names, parts, pivots = spec[0][:n_segments], spec[1][:n_segments], spec[2][:n_segments]
    n_ang = len(names)
    pidx = [PART_NAMES.index(p) for p in parts]
    sel = np.zeros(len(PART_NAMES), dtype=bool)
    sel[pidx] = True
    lut = np.full(len(PART_NAMES), -1, dtype=np.int64)
    # each part is a segment; parts past the last angle (the trunk's head) turn with it
    lut[pidx] = np.minimum(np.arange(len(pidx)), n_ang - 1)
    sg = np.asarray(spec[3][:n_segments], dtype=np.float64)
    for a in (sel, lut, sg):
        a.flags.writeable = False
    return parts, pivots, n_ang, sel, lut, sg


def _chain_departure(
    fo: _FrameOutline,
    chain: str,
    feats: Any,
    st: RefineSettings,
    shift: NDArray[np.float64] | None = None,
    n_segments: int | None = None,
) -> tuple[NDArray[np.float64], float] | None:
    """Best grid departure of one chain's angles at one frame, and its cost (None: too few points).

    The outline of each part moves rigidly with the part: the candidates
    rotate the base pose's visible outline points about the chain's joints.
    ``shift`` translates a leg first (the hip moved by a trunk departure found
    before, the leg keeping its absolute angles). ``n_segments`` keeps only
    the chain's first segments (and their angles).
    """
    parts, pivots, n_ang, sel, lut, sg = _chain_consts(chain, n_segments)
    steps = [st.trunk_step] if chain == "trunk" else list(st.leg_steps[:n_ang])
    keep = fo.visible & sel[fo.part]
    if chain == "arm_far" and st.far_arm_clearance > 0:
        keep &= fo.clear_of_others(parts, st.far_arm_clearance)
    if int(keep.sum()) < st.min_points:
        return None
    d0 = np.zeros(2) if shift is None else np.asarray(shift, dtype=float)
    xy0, or0, part = fo.xy[keep] + d0, fo.orient[keep], fo.part[keep]
    tol = np.deg2rad(st.orient_tol_deg)
    sgn = float(fo.out.direction)
    piv0 = [fo.joint(j) + (0.0 if chain == "trunk" else d0) for j in pivots]

    seg = np.ascontiguousarray(lut[part])  # each point's segment in the chain
    piv_xy = np.ascontiguousarray(np.stack(piv0), dtype=np.float64)
    turn_sign = sgn if chain == "trunk" else -sgn  # the trunk turns the other way round
    xy_c = np.ascontiguousarray(xy0, dtype=np.float64)
    or_c = np.ascontiguousarray(or0, dtype=np.float64)

    # segment k's absolute angle changes by ``sum_{i <= k} sign_i * d_i``; a change
    # ``dphi`` turns it by ``-direction * dphi`` in the image (the trunk's lean by
    # ``+direction * dphi``); the coarse grid, then the fine one around its best
    # (:func:`walker.hwta._kernels.chain_grid_search`)
    axes, counts = _coarse_grid(tuple(steps))
    best, cbest = _kernels.chain_grid_search(
        xy_c, or_c, seg, piv_xy, sg, float(turn_sign), axes, counts, float(st.fine_step),
        feats.dist, feats.phase, float(st.truncate), float(tol),
    )  # fmt: skip
    return best, float(cbest)


def _parabola_min(x: NDArray[np.float64], c: NDArray[np.float64]) -> NDArray[np.float64]:
    """Minimiser of each column of ``c`` (len(x), K) over the grid ``x``: the best grid
    point, moved to the vertex of the parabola through it and its neighbours."""
    k = np.argmin(c, axis=0)
    cols = np.arange(c.shape[1])
    best: NDArray[np.float64] = np.asarray(x[k], dtype=float)
    inner = (k > 0) & (k < x.size - 1)
    if x.size < 3 or not inner.any():
        return best
    ki, ci = k[inner], cols[inner]
    cm, c0, cp = c[ki - 1, ci], c[ki, ci], c[ki + 1, ci]
    den = cm - 2 * c0 + cp
    h = np.where(den > 0, 0.5 * (cm - cp) / np.where(den > 0, den, 1.0), 0.0)
    step = 0.5 * (x[ki + 1] - x[ki - 1])
    best[inner] = x[ki] + np.clip(h, -0.5, 0.5) * step
    return best


def _fourier(pose: NDArray[np.float64], k: int) -> NDArray[np.float64]:
    cols = [np.ones_like(pose)]
    for h in range(1, k + 1):
        cols += [np.cos(2 * np.pi * h * pose), np.sin(2 * np.pi * h * pose)]
    return np.stack(cols, axis=1)


def _pooled_fit(
    pose: NDArray[np.float64], dep: NDArray[np.float64], st: RefineSettings
) -> NDArray[np.float64]:
    """Huber-IRLS ridge fit of a Fourier series in ``pose`` to ``dep`` (nan: missing), (N,)."""
    ok = np.isfinite(dep) & np.isfinite(pose)
    n = pose.shape[0]
    if ok.sum() < 2 * (2 * st.harmonics + 1):
        return np.zeros(n)
    f_all = _fourier(np.where(np.isfinite(pose), pose, 0.0), st.harmonics)
    f, y = f_all[ok], dep[ok]
    w = np.ones(y.shape[0])
    ridge = st.ridge * np.eye(f.shape[1])
    coef: NDArray[np.float64] = np.zeros(f.shape[1])
    for _ in range(6):
        fw = f * w[:, None]
        coef = np.asarray(np.linalg.solve(f.T @ fw + ridge, fw.T @ y), dtype=float)
        r = np.abs(y - f @ coef)
        w = np.where(r <= st.huber_deg, 1.0, st.huber_deg / np.maximum(r, 1e-9))
    if st.shrink > 0:
        # James-Stein shrinkage towards no correction: a correction the samples'
        # scatter cannot tell from zero is mostly noise (the tracking already
        # follows a walker who keeps to the prior)
        a = f.T @ (f * w[:, None]) + ridge
        dof = max(float(w.sum()) - f.shape[1], 1.0)
        sigma2 = float(np.sum(w * (y - f @ coef) ** 2)) / dof
        chi2 = float(coef @ a @ coef) / max(sigma2, 1e-9)
        coef = coef * max(0.0, 1.0 - st.shrink * f.shape[1] / max(chi2, 1e-9))
    out = f_all @ coef
    return np.asarray(np.clip(out, -st.max_correction_deg, st.max_correction_deg), dtype=float)


def _grid_best(
    grid: Sequence[float], run: Any, at: float, extend: int = 0
) -> tuple[float, NDArray[np.float64]]:
    """The value of ``grid`` whose ``run(value)`` costs (a dict of chain costs) sum
    least, moved to the parabola through the best three, and the sums; ``at`` and no
    sums when no chain was seen at every value.

    While the least sum is at an end of the grid (the minimum may lie beyond it),
    the grid grows by one more value at that end, spaced as the end's neighbours,
    up to ``extend`` times; the sums returned are those of the grown grid, in order.
    """
    xs = [float(g) for g in grid]
    per = [run(g) for g in xs]

    def sums() -> NDArray[np.float64] | None:
        # only the chains seen well enough at every grid value (one hidden at one
        # value would add a jump to that value's sum)
        common = sorted(set.intersection(*(set(p) for p in per)) if per else set())
        if not common:
            return None
        return np.array([sum(p[key] for key in common) for p in per])

    cost = sums()
    for _ in range(max(int(extend), 0) if len(xs) >= 2 else 0):
        if cost is None:
            break
        k = int(np.argmin(cost))
        if k == 0:
            xs.insert(0, 2 * xs[0] - xs[1])
            per.insert(0, run(xs[0]))
        elif k == len(xs) - 1:
            xs.append(2 * xs[-1] - xs[-2])
            per.append(run(xs[-1]))
        else:
            break
        cost = sums()
    if cost is None:
        return at, np.zeros(0)
    return float(_parabola_min(np.asarray(xs, dtype=float), cost[:, None])[0]), cost


def _pooled_step(
    pose: NDArray[np.float64],
    dep: NDArray[np.float64],
    searched: Sequence[int],
    trunk: bool,
    st: RefineSettings,
    st_far: RefineSettings,
) -> NDArray[np.float64]:
    """One pass's pooled correction of the searched angles (:func:`_pooled_fit`)."""
    step = np.zeros((pose.shape[0], dep.shape[1]))
    for j in searched:
        # the far arm's few visible points: a correction must be surer to count
        st_j = st_far if ANGLE_NAMES[j] in CHAINS["arm_far"][0] else st
        step[:, j] = _pooled_fit(pose, dep[:, j], st_j)
    if trunk:  # the limbs keep their absolute angles
        for name in _ON_TRUNK:
            step[:, _IDX[name]] += step[:, _IDX["torso"]]
    return step


def refine_angles(
    frames: Sequence[NDArray[np.uint8]] | NDArray[np.uint8],
    torso: ArrayLike,
    body_height: ArrayLike,
    direction: int,
    angles: ArrayLike,
    offset: ArrayLike,
    pose: ArrayLike,
    *,
    masks: Sequence[NDArray[Any] | None] | None = None,
    chains: Sequence[str] = ("trunk", "leg_near", "leg_far", "arm_near", "arm_far"),
    settings: RefineSettings | None = None,
    proportions: Proportions = WINTER,
) -> EdgeRefinement:
    """Move the tracked angles towards the frames' edges (see the module docstring).

    Parameters
    ----------
    frames : sequence of (M, N) or (M, N, 3) ndarray of uint8
    torso : (N, 2) array_like
        Torso centres the tracking worked around, frame pixels.
    body_height : float or (N,) array_like
        Standing height per frame, frame pixels.
    direction : {+1, -1}
    angles : (N, 12) array_like
        Tracked angles, degrees.
    offset : (N, 2) array_like
        The tracker's torso offset from ``torso``, frame pixels.
    pose : (N,) array_like
        Pose per frame (cycles); the pooled correction is periodic in it.
    masks : sequence of (M, N) bool ndarray or None, optional
        Walker pixels per frame: data edges count only near them.
    chains : sequence of str
        Which of :data:`CHAINS` to refine. The trunk, when listed, is searched
        first and the limbs hang from the hip and shoulder it moved (keeping
        their absolute angles). The far arm is behind the torso for most of
        the cycle (the limb tracking leaves it out): only its outline points
        clear of the other parts count (``RefineSettings.far_arm_clearance``),
        and its corrections are shrunk harder (``far_arm_shrink``).
    settings : RefineSettings, optional
    proportions : Proportions

    Returns
    -------
    EdgeRefinement
    """
    st = settings or RefineSettings()
    n = len(frames)
    tor = np.asarray(torso, dtype=float).reshape(-1, 2)
    hts = np.broadcast_to(np.asarray(body_height, dtype=float), (n,))
    ang = np.asarray(angles, dtype=float)
    off = np.asarray(offset, dtype=float).reshape(-1, 2)
    ps = np.asarray(pose, dtype=float)
    if tor.shape[0] != n or ang.shape != (n, len(ANGLE_NAMES)) or off.shape[0] != n:
        raise ValueError("need (N, 2) torso and offset and (N, 12) angles for N frames")
    unknown = [c for c in chains if c not in CHAINS]
    if unknown:
        raise ValueError(f"unknown chains {unknown}")
    geo = CanonicalFrame.for_height(st.canonical_height, st.margin)
    match = MatchSettings(truncate=st.truncate)
    sampled = [
        t
        for t in range(0, n, max(int(st.frame_step), 1))
        if np.isfinite(hts[t]) and hts[t] > 0 and np.all(np.isfinite(tor[t]))
    ]
    feats: dict[int, Any] = {}
    for t in sampled:
        f = data_features(
            frames[t], tor[t], float(hts[t]), geo, match, mask=None if masks is None else masks[t]
        )
        if f.xs.size:
            feats[t] = f
    states = {t: np.r_[off[t] * geo.body_height / float(hts[t]), ang[t]] for t in feats}

    st_search = st  # the later passes' grids may differ

    def search(
        scale: float, ts: Sequence[int], record: bool, dy: float = 0.0, trunk: bool = False
    ) -> dict[tuple[int, str], float]:
        """Per-frame chain searches with the model scaled by ``scale`` and lowered by ``dy``
        canonical pixels; (frame, leg) -> cost (and (frame, "trunk") with ``trunk``)."""
        shape = BodyShape(geo.body_height * scale, proportions)
        # the same outline points at every scale (a smooth cost over the scales)
        base_shape = BodyShape(geo.body_height, proportions)
        base = _Outline(base_shape, direction, side_spacing=st.side_spacing)
        out = _Outline(shape, direction, base.n_arc, side_counts=base.side_counts)
        total: dict[tuple[int, str], float] = {}
        for t in ts:
            q = states[t]
            fo = _FrameOutline(
                out, Pose(geo.centre[0] + q[0], geo.centre[1] + q[1] + dy, q[2:]), geo.size
            )
            shift = np.zeros(2)
            shift_arm = np.zeros(2)
            scored = [c for c in chains if c.startswith("leg") or (trunk and c == "trunk")]
            for chain in chains if record else scored:
                moved = shift_arm if chain.startswith("arm") else shift
                # the scales are scored by the whole legs searched at once
                found = _chain_departure(fo, chain, feats[t], st_search, moved)
                if found is None:
                    continue
                best, cost = found
                if chain == "trunk":  # the legs hang from the moved hip (the arms: shoulder)
                    rot = np.deg2rad(best[:1]) * float(direction)
                    hip = fo.joint("hip")
                    shift = _rotate(hip[None], fo.joint("centre"), rot)[0, 0] - hip
                    sh = fo.joint("shoulder")
                    shift_arm = _rotate(sh[None], fo.joint("centre"), rot)[0, 0] - sh
                if chain in scored:
                    total[(t, chain)] = cost
                if record:
                    dep[t, [_IDX[nm] for nm in CHAINS[chain][0]]] = best
        return total

    dep = np.full((n, len(ANGLE_NAMES)), np.nan)
    ts_all = sorted(feats)
    scale, c = 1.0, np.zeros(0)
    ts_scale = ts_all[:: max(int(st.scale_frame_stride), 1)]

    dy, ext = 0.0, st.grid_extend
    if st.scales and ts_all:
        scale, c = _grid_best(st.scales, lambda f: search(f, ts_scale, False), scale, ext)
    if st.vertical_shifts and ts_all:
        # the placed torso's height bias (the flow cannot see it), with the
        # trunk's outline scored too (the legs alone trade it for the scale),
        # then the scale again at that height
        at = scale
        dy, _ = _grid_best(
            st.vertical_shifts, lambda v: search(at, ts_scale, False, v, True), dy, ext
        )
        if st.scales:
            low = dy
            scale, c = _grid_best(st.scales, lambda f: search(f, ts_scale, False, low), scale, ext)
        states = {t: q + np.r_[0.0, dy, np.zeros(q.size - 2)] for t, q in states.items()}
    corr = np.zeros_like(ang)
    st_far = replace(st, shrink=st.far_arm_shrink)
    searched = sorted({_IDX[nm] for c in chains for nm in CHAINS[c][0]})
    for it in range(max(int(st.iterations), 1)):
        # each pass searches around the angles the passes before it corrected: the
        # grids are centred on them, and the shrinkage takes what is left again
        if it:
            states = {t: np.r_[states[t][:2], ang[t] + corr[t]] for t in feats}
            dep = np.full((n, len(ANGLE_NAMES)), np.nan)
            if st.later_leg_steps:
                st_search = replace(st, leg_steps=st.later_leg_steps)
        search(scale, ts_all, True)
        step = _pooled_step(ps, dep, searched, "trunk" in chains, st, st_far)
        dep = dep + corr  # departures from the input angles
        corr = np.clip(corr + step, -st.max_correction_deg, st.max_correction_deg)
    return EdgeRefinement(ang + corr, dep, corr, scale, tuple(float(x) for x in c), dy)

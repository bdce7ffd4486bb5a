"""Limb tracking of the HWTA: each limb a planar manipulator, increments solved by
Gauss-Newton on the optical-flow constraint, fused with an AR(1) prior by an
information filter in passes between the anchors (:mod:`walker.hwta`)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from walker.body import (
    ANGLE_NAMES,
    PART_NAMES,
    WINTER,
    BodyPoints,
    BodyShape,
    Pose,
    Proportions,
    forward_kinematics,
)
from walker.gait import DEPARTURE_WEIGHTS, FourierCurve, WalkingModel
from walker.hwta import _kernels
from walker.hwta.anchors import Anchors
from walker.hwta.kinematics import _DEG, CHAIN_SIGNS, N_STATE, joint_limits
from walker.hwta.registration import canonical_gray
from walker.recognize import (
    CanonicalFrame,
)

# the renderer's depth ranks: label (part index + 1) -> rank (0 drawn first), background -1
from walker.render import _LABEL_RANK, render_part_masks

__all__ = [
    "TrackSettings",
    "LimbStep",
    "limb_step",
    "TrackingResult",
    "track_limbs",
]

# --------------------------------------------------------------------------- limb tracking


_FAR_ARM = ("upper_arm_far", "forearm_far")


@dataclass(frozen=True)
class TrackSettings:
    """Parameters of the limb tracker (canonical ROI pixels where lengths).

    Attributes
    ----------
    canonical_height : float
        Body height of the canonical walker region the tracking works in.
    margin : int
        ROI margin, pixels.
    blur : tuple of float
        Gaussian scale of each level of the coarse-to-fine iteration,
        canonical pixels, coarse first. Between consecutive frames the
        prediction is within a fraction of a pixel, so one level is enough;
        use e.g. ``(2.0, 1.0)`` for motions of a few pixels.
    iterations : tuple of int
        Gauss-Newton iterations at each level.
    data_parts : tuple of str
        Parts whose pixels enter the flow constraint. The far arm is left out
        by default: it is behind the torso for most of the cycle, and its few
        visible pixels lie along the outlines of the torso and the near arm,
        so its measured increments are mostly noise (the far shoulder and
        elbow then follow the prior).
    outline_margin : int
        Leave out part pixels within this many pixels of the silhouette's
        outline (0: keep the outline, which carries most of the information
        when the placement is right).
    noise_floor : float
        Smallest residual scale (grey levels) of the robust (Huber) weights.
    huber : float
        Huber threshold in residual scales.
    pixels_per_sample : float
        Neighbouring pixels are not independent (blur, interpolation): the
        information of the flow constraint is divided by this.
    departure_sd_deg : float
        Stationary SD of the departures from the walking prior (paper Eq. 3),
        scaled per angle by :data:`walker.gait.DEPARTURE_WEIGHTS`.
    departure_rho : float
        Frame-to-frame correlation of the departures (AR(1)).
    offset_sd : float
        Stationary SD of the torso offset from the given placement, canonical
        pixels.
    offset_rho : float
        Frame-to-frame correlation of the torso offset.
    joint_margin_deg : float
        Joint limits: the prior's range widened by this (:func:`joint_limits`).
        15 since session 17 (was 10): a walk whose arms swing wider than the
        prior's (``cmu_02_01``: elbows 9-70° against the prior's 26-52°) was
        held at the limits (the near elbow on 441 of 3120 frames of the 18
        development scenes); elbow near 3.06 -> 2.66° RMSE there (torso 0.94 ->
        1.04°), mean 3.121 -> 3.089° (11 clips better, none worse), the
        standard scenes unchanged.
    reset_at_anchors : bool
        Restart the passes at every anchor (paper Fig. 5); otherwise one
        forward and one backward pass over the whole clip.
    bidirectional : bool
        Also track backward and blend.
    """

    canonical_height: float = 96.0
    margin: int = 6
    blur: tuple[float, ...] = (1.0,)
    iterations: tuple[int, ...] = (3,)
    data_parts: tuple[str, ...] = tuple(p for p in PART_NAMES if p not in _FAR_ARM)
    outline_margin: int = 0
    noise_floor: float = 3.0
    huber: float = 1.345
    pixels_per_sample: float = 16.0
    departure_sd_deg: float = 1.5
    departure_rho: float = 0.9
    offset_sd: float = 2.0
    offset_rho: float = 0.95
    joint_margin_deg: float = 15.0
    reset_at_anchors: bool = True
    bidirectional: bool = True

    def __post_init__(self) -> None:
        if len(self.blur) != len(self.iterations) or not self.blur:
            raise ValueError("blur and iterations need one entry per level")
        unknown = [p for p in self.data_parts if p not in PART_NAMES]
        if unknown:
            raise ValueError(f"unknown parts {unknown}")

    def stationary_sd(self) -> NDArray[np.float64]:
        """(14,) stationary SD of the state departures: offset (px), angles (deg)."""
        return np.r_[self.offset_sd, self.offset_sd, self.departure_sd_deg * DEPARTURE_WEIGHTS]

    def correlation(self) -> NDArray[np.float64]:
        """(14,) frame-to-frame correlation of the state departures."""
        rho = np.full(len(ANGLE_NAMES), self.departure_rho)
        return np.r_[self.offset_rho, self.offset_rho, rho]


@dataclass(frozen=True)
class LimbStep:
    """One frame-to-frame limb-tracking solve (:func:`limb_step`).

    Attributes
    ----------
    state : (14,) ndarray
        Regularised estimate of the frame's state ``(du, dv, angles)``.
    information : (14, 14) ndarray
        Information (inverse covariance) of the flow constraint alone, at the
        estimate: ``J^T W J / (sigma^2 c)``.
    gradient : (14,) ndarray
        Gradient of the flow term at the estimate (``J^T W r / (sigma^2 c)``);
        ``information @ state - gradient`` is the information vector of the
        data-only optimum.
    residual : float
        RMS brightness residual over the visible part pixels, grey levels.
    scale : float
        Robust residual scale ``sigma``, grey levels.
    n_pixels : int
        Pixels that entered the last iteration.
    """

    state: NDArray[np.float64]
    information: NDArray[np.float64]
    gradient: NDArray[np.float64]
    residual: float
    scale: float
    n_pixels: int


class _Kinematics:
    """The canonical walker: body shape, ROI, direction, limits, data parts."""

    def __init__(
        self,
        geometry: CanonicalFrame,
        direction: int,
        limits: tuple[NDArray[np.float64], NDArray[np.float64]],
        st: TrackSettings,
        proportions: Proportions = WINTER,
    ) -> None:
        self.geometry = geometry
        self.shape = BodyShape(geometry.body_height, proportions)
        self.direction = int(direction)
        self.lo = np.r_[-np.inf, -np.inf, limits[0]]
        self.hi = np.r_[np.inf, np.inf, limits[1]]
        self.data_label = np.zeros(len(PART_NAMES) + 1, bool)
        for p in st.data_parts:
            self.data_label[PART_NAMES.index(p) + 1] = True
        ps = self.shape.parts
        pr = self.shape.proportions
        hh = float(self.shape.height)
        lt = ps["torso"].length
        self._len = (
            lt,
            pr.shoulder_along_torso * hh,
            lt + pr.neck_gap * hh,
            ps["head"].length,
            ps["thigh_near"].length,
            ps["shank_near"].length,
            ps["upper_arm_near"].length,
            ps["forearm_near"].length,
            pr.ankle_height * hh - pr.r_foot[0] * hh,
            pr.ankle_height * hh - pr.r_foot[1] * hh,
            pr.heel_back * hh,
            pr.toe_forward * hh,
        )

    def frames(
        self, q: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Part frames (:func:`part_frames`) and the pivot of every angle, fast.

        The same geometry as :func:`walker.body.forward_kinematics` for one
        pose, without building :class:`BodyPoints`.

        Returns
        -------
        origins : (12, 2), axis : (12,), pivots : (12, 2)
        """
        s = float(self.direction)
        lt, l_sh, l_neck, l_head, l_th, l_sk, l_ua, l_fa, h_heel, h_toe, hb, tf = self._len
        cx, cy = self.geometry.centre
        ux, uy = cx + float(q[0]), cy + float(q[1])
        t = math.radians(float(q[2]))
        upx, upy = s * math.sin(t), -math.cos(t)
        hip = (ux - upx * lt / 2, uy - upy * lt / 2)
        top = (ux + upx * lt / 2, uy + upy * lt / 2)
        shoulder = (hip[0] + upx * l_sh, hip[1] + upy * l_sh)
        neck = (hip[0] + upx * l_neck, hip[1] + upy * l_neck)
        hl = t + math.radians(float(q[3]))
        head_end = (neck[0] + s * math.sin(hl) * l_head, neck[1] - math.cos(hl) * l_head)
        origins = np.empty((len(PART_NAMES), 2))
        ends = np.empty((len(PART_NAMES), 2))
        pivots = np.empty((len(ANGLE_NAMES), 2))
        origins[0], ends[0] = neck, head_end
        origins[1], ends[1] = hip, top
        pivots[0] = (ux, uy)
        pivots[1] = neck
        a = np.deg2rad(np.asarray(q[2:], dtype=float))
        for side, (ua, fa, th, sk, ft) in enumerate(((2, 3, 4, 5, 6), (7, 8, 9, 10, 11))):
            thigh = a[2 + side] - t
            shank = thigh - a[4 + side]
            foot = shank + np.pi / 2 + a[6 + side]
            arm = a[8 + side] - t
            fore = arm + a[10 + side]
            knee = (hip[0] + s * math.sin(thigh) * l_th, hip[1] + math.cos(thigh) * l_th)
            ankle = (knee[0] + s * math.sin(shank) * l_sk, knee[1] + math.cos(shank) * l_sk)
            dfx, dfy = s * math.sin(foot), math.cos(foot)
            nfx, nfy = s * math.sin(foot - np.pi / 2), math.cos(foot - np.pi / 2)
            heel = (ankle[0] + nfx * h_heel - dfx * hb, ankle[1] + nfy * h_heel - dfy * hb)
            toe = (ankle[0] + nfx * h_toe + dfx * tf, ankle[1] + nfy * h_toe + dfy * tf)
            elbow = (shoulder[0] + s * math.sin(arm) * l_ua, shoulder[1] + math.cos(arm) * l_ua)
            hand = (elbow[0] + s * math.sin(fore) * l_fa, elbow[1] + math.cos(fore) * l_fa)
            origins[ua], ends[ua] = shoulder, elbow
            origins[fa], ends[fa] = elbow, hand
            origins[th], ends[th] = hip, knee
            origins[sk], ends[sk] = knee, ankle
            origins[ft], ends[ft] = heel, toe
            pivots[2 + side] = hip
            pivots[4 + side] = knee
            pivots[6 + side] = ankle
            pivots[8 + side] = shoulder
            pivots[10 + side] = elbow
        axis = np.arctan2(ends[:, 1] - origins[:, 1], ends[:, 0] - origins[:, 0])
        return origins, axis, pivots

    def points(self, q: NDArray[np.float64]) -> BodyPoints:
        cx, cy = self.geometry.centre
        return forward_kinematics(self.shape, Pose(cx + q[0], cy + q[1], q[2:]), self.direction)

    def labels(self, pts: BodyPoints) -> NDArray[np.uint8]:
        return render_part_masks(self.shape, pts, self.direction, self.geometry.size)


_NEIGHBOURS = np.ones((3, 3), np.uint8)


def _unoccluded(labels: NDArray[np.uint8]) -> NDArray[np.bool_]:
    """Part pixels none of whose 8 neighbours shows a part drawn in front of them.

    Such pixels stay on their part when the parts move a little; a pixel next
    to a part in front of it may be covered in the next frame. Pixels on the
    occluding side of a contour (next to the background or to a part behind)
    are kept: the contours carry most of the information.
    """
    rank = _LABEL_RANK[labels]
    front = cv2.dilate(rank, _NEIGHBOURS, borderType=cv2.BORDER_CONSTANT, borderValue=-1)
    return (labels > 0) & (front <= rank)


def _sample(img: NDArray[np.float32], mx: NDArray[np.float32], my: NDArray[np.float32]) -> Any:
    return cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]


def _levels(img: NDArray[np.float32], st: TrackSettings, base_blur: float) -> list[Any]:
    out = []
    for s in st.blur:
        extra = float(np.sqrt(max(s * s - base_blur * base_blur, 0.0)))
        out.append(cv2.GaussianBlur(img, (0, 0), extra) if extra > 0.05 else img)
    return out


def _gradients(img: NDArray[np.float32]) -> tuple[Any, Any]:
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
    return gx, gy


def _median(a: NDArray[np.float64]) -> float:
    """``np.median`` of a non-empty 1-D array, the same value, from one partition."""
    n = a.size
    h = n // 2
    p = np.partition(a, (h - 1, h, n - 1) if n % 2 == 0 else (h, n - 1))
    if np.isnan(p[-1]):  # as np.median: nan (the largest after the partition)
        return float(np.median(a))
    return float(p[h] if n % 2 else (p[h - 1] + p[h]) / 2.0)


def _solve_step(
    kin: _Kinematics,
    levels0: Sequence[NDArray[np.float32]],
    q0: NDArray[np.float64],
    levels1: Sequence[NDArray[np.float32]],
    q_init: NDArray[np.float64],
    reg_centre: NDArray[np.float64],
    reg_info: NDArray[np.float64],
    st: TrackSettings,
    lab0: NDArray[np.uint8] | None = None,
) -> tuple[LimbStep, NDArray[np.uint8]]:
    """Gauss-Newton on the flow constraint between two frames (see :func:`limb_step`).

    ``lab0`` are the part labels of frame 0 (rendered at ``q0`` if not
    given). Returns the step and the labels rendered at ``q_init`` for frame 1.
    """
    if lab0 is None:
        lab0 = kin.labels(kin.points(q0))
    use = kin.data_label[lab0] & _unoccluded(lab0)
    if st.outline_margin > 0:
        k = 2 * int(st.outline_margin) + 1
        use &= cv2.erode((lab0 > 0).view(np.uint8), np.ones((k, k), np.uint8)) > 0
    ys, xs = np.nonzero(use)
    part = lab0[ys, xs].astype(np.int64) - 1
    xy0 = np.ascontiguousarray(np.stack([xs, ys], axis=1), dtype=np.float64)
    templates = [np.ascontiguousarray(lv[ys, xs], dtype=np.float64) for lv in levels0]
    o0, a0, _ = kin.frames(q0)
    q = np.clip(np.asarray(q_init, dtype=float).copy(), kin.lo, kin.hi)
    q_lab = q.copy()
    lab1 = kin.labels(kin.points(q))
    ok1 = _unoccluded(lab1)
    sgn = CHAIN_SIGNS * (kin.direction * _DEG)
    c = float(st.pixels_per_sample)
    info = np.zeros((N_STATE, N_STATE))
    grad = np.zeros(N_STATE)
    res, scale, n_vis = float("nan"), float("nan"), 0
    if part.size == 0:
        return LimbStep(q, info, grad, res, scale, 0), lab1
    dq = np.zeros(N_STATE)
    for level, n_iter in enumerate(st.iterations):
        img = levels1[level]
        gx, gy = _gradients(img)
        for _ in range(int(n_iter)):
            if np.max(np.abs(q - q_lab)) > 1.0:  # moved by about a pixel: relabel frame 1
                q_lab = q.copy()
                lab1 = kin.labels(kin.points(q))
                ok1 = _unoccluded(lab1)
            o1, a1, pv = kin.frames(q)
            r, jac, vis = _kernels.flow_residuals(
                xy0, part, templates[level], o0, a0, o1, a1, pv, sgn, img, gx, gy, lab1, ok1
            )
            n_vis = int(vis.sum())
            if n_vis < 8:
                info, grad, dq = np.zeros((N_STATE, N_STATE)), np.zeros(N_STATE), np.zeros(N_STATE)
                break
            rv = r[vis]
            scale = max(1.4826 * _median(np.abs(rv)), float(st.noise_floor))
            res = float(np.sqrt(np.mean(rv * rv)))
            thr = st.huber * scale
            ar = np.abs(r)
            wt = np.where(ar <= thr, 1.0, thr / np.maximum(ar, 1e-12)) * vis
            jw = jac * (wt / (scale * scale * c))[:, None]
            info = jw.T @ jac
            grad = jw.T @ r
            lhs = info + reg_info
            rhs = grad + reg_info @ (q - reg_centre)
            try:
                dq = -np.linalg.solve(lhs, rhs)
            except np.linalg.LinAlgError:
                dq = -np.linalg.lstsq(lhs, rhs, rcond=None)[0]
            q_new = np.clip(q + dq, kin.lo, kin.hi)
            dq = q_new - q
            q = q_new
    # flow term at the final estimate, from the last linearisation
    grad = grad + info @ dq
    return LimbStep(q, info, grad, res, scale, n_vis), lab1


def limb_step(
    image0: NDArray[Any],
    state0: ArrayLike,
    image1: NDArray[Any],
    state_init: ArrayLike,
    direction: int,
    *,
    geometry: CanonicalFrame | None = None,
    prior_centre: ArrayLike | None = None,
    prior_information: ArrayLike | None = None,
    limits: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    settings: TrackSettings | None = None,
    proportions: Proportions = WINTER,
) -> LimbStep:
    """Solve for the joint-angle increments between two registered frames.

    The pixels of the parts (``settings.data_parts``, visible in frame 0 at
    ``state0`` and not next to a part drawn in front of them) move rigidly
    with their parts
    to frame 1 (:func:`warp_part_points`); Gauss-Newton on ``I1(W(x; q)) -
    I0(x)`` with the manipulator Jacobian (:func:`manipulator_jacobian`)
    times the image gradient, Huber weights, a Gaussian prior on ``q``
    (``prior_centre``, ``prior_information``) and the joint limits, coarse to
    fine over ``settings.blur``.

    Parameters
    ----------
    image0, image1 : (h, w) ndarray
        Grey walker regions in the canonical ROI (:func:`canonical_gray`).
    state0 : (14,) array_like
        ``(du, dv, 12 angles)`` of frame 0: torso offset from the ROI's torso
        point (canonical pixels) and angles in degrees.
    state_init : (14,) array_like
        Starting estimate for frame 1.
    direction : {+1, -1}
    geometry : CanonicalFrame, optional
        Default ``CanonicalFrame.for_height(settings.canonical_height,
        settings.margin)``.
    prior_centre, prior_information : optional
        ``(14,)`` and ``(14, 14)``; default: ``state_init`` with a weak prior
        (SD 30 px and 30 degrees).
    limits : (lo, hi), optional
        Joint limits in degrees (``(12,)`` each); default: none.
    settings : TrackSettings, optional
    proportions : Proportions

    Returns
    -------
    LimbStep
    """
    st = settings or TrackSettings()
    geo = geometry or CanonicalFrame.for_height(st.canonical_height, st.margin)
    i0 = np.asarray(image0, dtype=np.float32)
    i1 = np.asarray(image1, dtype=np.float32)
    if i0.shape != (geo.height, geo.width) or i1.shape != i0.shape:
        raise ValueError(f"images must be {(geo.height, geo.width)}, got {i0.shape}, {i1.shape}")
    lim = limits or (np.full(len(ANGLE_NAMES), -np.inf), np.full(len(ANGLE_NAMES), np.inf))
    kin = _Kinematics(geo, direction, lim, st, proportions)
    q1 = np.asarray(state_init, dtype=float).ravel()
    centre = q1 if prior_centre is None else np.asarray(prior_centre, dtype=float).ravel()
    info = (
        np.eye(N_STATE) / 900.0
        if prior_information is None
        else np.asarray(prior_information, dtype=float)
    )
    step, _ = _solve_step(
        kin,
        _levels(i0, st, 0.0),
        np.asarray(state0, dtype=float).ravel(),
        _levels(i1, st, 0.0),
        q1,
        centre,
        info,
        st,
    )
    return step


@dataclass(frozen=True)
class TrackingResult:
    """Output of the tracking stage.

    Attributes
    ----------
    angles : (N, 12) ndarray
        Tracked angles, degrees, ANGLE_NAMES order (``angles_deg`` of
        ``meta.json``).
    anchors : list of int
        Refined anchor frames (pose 0).
    complement_anchors : list of int
        Refined complement anchor frames (pose 0.5).
    residual : (N,) ndarray
        RMS brightness residual of the flow constraint into each frame, grey
        levels (mean over the passes; ``nan`` where no pass ended, e.g. a
        frame that was only a reset point).
    pose : (N,) ndarray
        Pose through the refined anchors (:func:`pose_from_events`).
    prior_angles : (N, 12) ndarray
        The angles the tracker started from and was regularised towards
        (the walking prior at ``pose`` in :func:`track_walk`).
    offset : (N, 2) ndarray
        Torso centre correction found by the tracker, frame pixels (add it to
        the placement's torso centre).
    anchor_times, complement_times : ndarrays
        Sub-frame event times (empty when anchors were given as frames).
    seconds : dict
        Wall time per stage (``"anchors"``, ``"registration"``, ``"tracking"``).
    departure : tuple of 12 FourierCurve, or None
        The tracked angles' departure from the prior (``angles - prior_angles``)
        per angle as a periodic curve in the pose, fitted over the frames
        tracked (:func:`walker.hwta.stage.periodic_departure`);
        :meth:`departure_at` gives it at other poses (frames where the walker
        is not seen). None: no departure known.
    """

    angles: NDArray[np.float64]
    anchors: list[int]
    complement_anchors: list[int]
    residual: NDArray[np.float64]
    pose: NDArray[np.float64]
    prior_angles: NDArray[np.float64] = field(repr=False)
    offset: NDArray[np.float64] = field(repr=False)
    anchor_times: NDArray[np.float64] = field(repr=False, default_factory=lambda: np.zeros(0))
    complement_times: NDArray[np.float64] = field(repr=False, default_factory=lambda: np.zeros(0))
    seconds: dict[str, float] = field(default_factory=dict)
    departure: tuple[FourierCurve, ...] | None = field(repr=False, default=None)

    def departure_at(self, pose: ArrayLike) -> NDArray[np.float64]:
        """The walker's periodic departure from the prior at ``pose`` (M,), ``(M, 12)`` degrees.

        Zero where it is not known (``departure`` None, or a pose not finite).
        Added to the prior at the same poses it continues the tracked gait
        outside the frames tracked.
        """
        p = np.asarray(pose, dtype=float).ravel()
        out = np.zeros((p.size, len(ANGLE_NAMES)))
        if self.departure is None:
            return out
        ok = np.isfinite(p)
        out[ok] = np.stack([c(p[ok]) for c in self.departure], axis=1)
        return out

    @property
    def angles_deg(self) -> dict[str, NDArray[np.float64]]:
        """Name -> ``(N,)`` tracked angles, degrees."""
        return {name: self.angles[:, j] for j, name in enumerate(ANGLE_NAMES)}

    @property
    def ms_per_frame(self) -> float:
        """Total wall time per frame, milliseconds."""
        n = max(int(self.angles.shape[0]), 1)
        return 1000.0 * sum(self.seconds.values()) / n

    def to_meta(self) -> dict[str, Any]:
        """The tracking fields of ``meta.json`` (JSON-ready)."""
        return {
            "anchor_frames": list(self.anchors),
            "complement_anchor_frames": list(self.complement_anchors),
            "pose": [float(x) for x in self.pose],
            "angles_deg": {k: [float(x) for x in v] for k, v in self.angles_deg.items()},
            "tracking_residual": [float(x) for x in self.residual],
        }


class _Passes:
    """The filter passes of :func:`track_limbs` over the canonical images."""

    def __init__(
        self,
        kin: _Kinematics,
        images: NDArray[np.float32],
        prior_q: NDArray[np.float64],
        st: TrackSettings,
        base_blur: float,
    ) -> None:
        self.kin = kin
        self.images = images
        self.prior_q = prior_q
        self.st = st
        self.base_blur = base_blur
        sd = st.stationary_sd()
        self.rho = st.correlation()
        self.sigma_inv = np.diag(1.0 / sd**2)
        self.q_inv = np.diag(1.0 / ((1.0 - self.rho**2) * sd**2))
        self.p0 = np.diag(sd**2)
        self._levels: dict[int, list[Any]] = {}
        # the filter's constant terms, once (the same values as per frame)
        f = np.diag(self.rho)
        self._q = np.linalg.inv(self.q_inv)
        self._fqf = f @ self.q_inv @ f
        self._fq = -f @ self.q_inv

    def levels(self, t: int) -> list[Any]:
        lv = self._levels.get(t)
        if lv is None:
            lv = _levels(self.images[t], self.st, self.base_blur)
            self._levels[t] = lv
        return lv

    def run(self, order: Sequence[int]) -> list[tuple[int, Any, Any, float]]:
        """Filter along ``order`` (reset at its first frame); (frame, x, P, residual) each."""
        f = np.diag(self.rho)
        x = np.zeros(N_STATE)
        p = self.p0.copy()
        out: list[tuple[int, Any, Any, float]] = []
        lab: NDArray[np.uint8] | None = None
        for t_prev, t in zip(order[:-1], order[1:], strict=True):
            q_prev = self.prior_q[t_prev] + x
            # prediction of x_t from the past alone (regularises the solve)
            m = self.rho * x
            p_pred = f @ p @ f + self._q
            reg = np.linalg.inv(p_pred)
            q_pred = self.prior_q[t] + m
            step, lab = _solve_step(
                self.kin,
                self.levels(t_prev),
                q_prev,
                self.levels(t),
                q_pred,
                q_pred,
                reg,
                self.st,
                lab,
            )
            a = step.information
            # the flow measures the increment: z = x_t - x_{t-1} + noise, info A
            az = a @ step.state - step.gradient - a @ (self.prior_q[t] + x)
            p_inv = np.linalg.inv(p)
            l11 = p_inv + self._fqf + a
            l12 = self._fq - a
            l22 = self.q_inv + a
            eta1 = p_inv @ x - az
            gain = np.linalg.solve(l11, l12).T  # L21 L11^-1
            lam = l22 - gain @ l12
            eta = az - gain @ eta1
            lam = 0.5 * (lam + lam.T)
            p = np.linalg.inv(lam)
            x = p @ eta
            # keep the state inside the joint limits
            x = np.clip(self.prior_q[t] + x, self.kin.lo, self.kin.hi) - self.prior_q[t]
            out.append((t, x.copy(), p.copy(), step.residual))
        return out


def track_limbs(
    frames: Sequence[NDArray[np.uint8]] | NDArray[np.uint8],
    torso: ArrayLike,
    body_height: ArrayLike,
    direction: int,
    initial_angles: ArrayLike,
    anchors: Anchors | Sequence[int],
    model: WalkingModel | str | None = None,
    *,
    pose: ArrayLike | None = None,
    settings: TrackSettings | None = None,
    proportions: Proportions = WINTER,
    progress: Callable[[int, int], None] | None = None,
) -> TrackingResult:
    """Track the limbs as planar manipulators between the anchor frames (HWTA).

    Every frame's state is the walking prior ``initial_angles`` plus a
    departure (and a torso offset), AR(1) in time (``settings``). Passes run
    forward from each anchor to the next and backward from each anchor to the
    previous one (and from/to the first and last frame); each pass starts at
    the prior (reset) and goes frame by frame: predict, solve the flow
    constraint between the previous and the current frame (:func:`limb_step`
    with the prediction as prior), and fuse the measured increment with the
    prediction (information filter on the pair of frames). Where a forward
    and a backward pass meet, the estimates are combined by their
    information (two-filter smoothing, the stationary prior counted once).

    Parameters
    ----------
    frames : sequence of (M, N) or (M, N, 3) ndarray of uint8
    torso : (N, 2) array_like
        Torso centre per frame, frame pixels (pursuit stage).
    body_height : float or (N,) array_like
        Standing height per frame, frame pixels.
    direction : {+1, -1}
    initial_angles : (N, 12) array_like
        Walking-prior angles per frame to start from and regularise towards
        (the recognition angles, or the prior at the refined pose), degrees.
    anchors : Anchors or sequence of int
        Anchor frames (reset points).
    model : WalkingModel or str, optional
        For the joint limits (the prior's range); default: the range of
        ``initial_angles``.
    pose : (N,) array_like, optional
        Per-frame pose to report (default: from ``anchors`` when it is an
        :class:`Anchors`, else ``nan``).
    settings : TrackSettings, optional
    proportions : Proportions
    progress : callable, optional
        ``progress(done, total)``: called after each filter pass (``done``
        of ``total`` frame-to-frame steps of all passes done).

    Returns
    -------
    TrackingResult
    """
    st = settings or TrackSettings()
    n = len(frames)
    tor = np.asarray(torso, dtype=float).reshape(-1, 2)
    hts = np.broadcast_to(np.asarray(body_height, dtype=float), (n,)).copy()
    ini = np.asarray(initial_angles, dtype=float)
    if tor.shape[0] != n or ini.shape != (n, len(ANGLE_NAMES)):
        raise ValueError(
            f"need (N, 2) torso and (N, 12) angles for N = {n} frames, "
            f"got {tor.shape} and {ini.shape}"
        )
    if isinstance(anchors, Anchors):
        anchor_frames = anchors.anchor_frames
        comp_frames = anchors.complement_anchor_frames
        a_times, c_times = anchors.anchor_times, anchors.complement_times
        pose_arr = anchors.pose(n) if pose is None else np.asarray(pose, dtype=float)
    else:
        anchor_frames = sorted({int(a) for a in anchors})
        comp_frames = []
        a_times = np.asarray(anchor_frames, dtype=float)
        c_times = np.zeros(0)
        pose_arr = np.full(n, np.nan) if pose is None else np.asarray(pose, dtype=float)
    if model is None:
        limits = joint_limits(None, st.joint_margin_deg, angles=ini)
    else:
        limits = joint_limits(model, st.joint_margin_deg)
    geo = CanonicalFrame.for_height(st.canonical_height, st.margin)
    kin = _Kinematics(geo, direction, limits, st, proportions)

    t0 = time.perf_counter()
    base_blur = 0.7
    images = canonical_gray(frames, tor, hts, geo, blur=base_blur)
    t1 = time.perf_counter()

    prior_q = np.concatenate([np.zeros((n, 2)), ini], axis=1)
    passes = _Passes(kin, images, prior_q, st, base_blur)
    inner = [a for a in anchor_frames if 0 < a < n - 1] if st.reset_at_anchors else []
    bounds = [0, *inner, n - 1]
    info_sum = np.zeros((n, N_STATE, N_STATE))
    vec_sum = np.zeros((n, N_STATE))
    count = np.zeros(n)
    res_sum = np.zeros(n)
    res_cnt = np.zeros(n)
    segments = [(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]
    steps_total = sum(b - a for a, b in segments) * (2 if st.bidirectional else 1)
    steps_done = 0
    for a, b in segments:
        orders = [list(range(a, b + 1))]
        if st.bidirectional:
            orders.append(list(range(b, a - 1, -1)))
        for order in orders:
            if progress is not None:
                progress(steps_done, steps_total)
            steps_done += len(order) - 1
            for t, x, p, res in passes.run(order):
                p_inv = np.linalg.inv(p)
                info_sum[t] += p_inv
                vec_sum[t] += p_inv @ x
                count[t] += 1
                if np.isfinite(res):
                    res_sum[t] += res
                    res_cnt[t] += 1
    q = prior_q.copy()
    for t in range(n):
        if count[t] == 0:
            continue
        lam = info_sum[t] - (count[t] - 1.0) * passes.sigma_inv
        q[t] = prior_q[t] + np.linalg.solve(lam, vec_sum[t])
    q = np.clip(q, kin.lo, kin.hi)
    t2 = time.perf_counter()
    scale = hts / geo.body_height  # canonical px -> frame px
    residual = np.where(res_cnt > 0, res_sum / np.maximum(res_cnt, 1), np.nan)
    return TrackingResult(
        angles=q[:, 2:],
        anchors=list(anchor_frames),
        complement_anchors=list(comp_frames),
        residual=residual,
        pose=pose_arr,
        prior_angles=ini.copy(),
        offset=q[:, :2] * scale[:, None],
        anchor_times=np.asarray(a_times, dtype=float),
        complement_times=np.asarray(c_times, dtype=float),
        seconds={"registration": t1 - t0, "tracking": t2 - t1},
    )

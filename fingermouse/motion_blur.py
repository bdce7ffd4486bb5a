"""The finger's look in a frame blurred by its own motion.

A camera integrates the image over its exposure, so a finger that moves d
pixels a frame is smeared over about ``exposure * d`` along its motion
(``exposure``: the fraction of the frame interval the shutter is open),
centred where the finger is at the frame's time. The tracker knows how fast
each part moves (its last estimate minus the one before), so it can score a
frame against the finger as it should look there, not as it looked still:

* **edges**: an edge spread over b pixels along its normal has its gradient
  spread too, about ``S / sqrt(S^2 + b^2)`` of a sharp edge's peak (``S``:
  the sharp edge's own width under the 3x3 Sobel, :data:`SHARP_WIDTH_PX`);
  the part's edge cue's half-saturation is lowered by the mean of that
  factor over its sides' points, so a blurred edge in the right place scores
  about as a sharp one did (not below :data:`MIN_EDGE_FACTOR` of it: noise
  is not blurred). One value per part, not per point: the kernels' edge
  loop stays as it is, and a sharp frame is scored bit for bit as before;
* **colour outside**: the smear reaches ``b / 2`` beyond the outline, so the
  points that sample the background just outside move out by that much;
* **appearance**: the reference luminance is sampled again from the frame
  the model was learned on, averaged along the part's motion over the
  exposure (:data:`APPEARANCE_TAPS` taps), as the camera would have seen it.

A frame whose parts all blur less than ``blur_min_px`` is scored with the
sharp look itself (the same arrays), so still and slow frames are scored
exactly as without this module, and pay only for the check.

Off by default (``LikelihoodParams.blur_exposure`` 0): it tracks more of
the generated blurred clips, but an exposure assumed, not measured, made the
real webcam clips worse (docs/benchmarks.md, issue 14, session 11).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from fingermouse import likelihood as lk
from fingermouse._kernels import _bilinear_ref

#: the width (px) over which the 3x3 Sobel spreads a sharp step's gradient
SHARP_WIDTH_PX = 2.0
#: the edge cue's half-saturation is never lowered below this share of the
#: sharp one (sensor noise keeps its gradients however the finger moves)
MIN_EDGE_FACTOR = 0.25
#: samples along the motion over the exposure for the blurred appearance
APPEARANCE_TAPS = 7


@dataclass(frozen=True)
class Look:
    """The part templates a frame is scored with: per part its sample
    points, appearance reference and edge half-saturation, and all of them
    packed for the fused kernel."""

    points: tuple[lk.PartSamplePoints, ...]
    app_ref: tuple[np.ndarray, ...]
    g_half: tuple[float, ...]
    packed: lk.PackedParts
    packed_g_half: np.ndarray  # (n,)
    #: the largest blur (px) along any edge's normal it was made for (0: sharp)
    blur_px: float = 0.0

    @classmethod
    def make(
        cls,
        points: Sequence[lk.PartSamplePoints],
        app_ref: Sequence[np.ndarray],
        g_half: Sequence[float],
        blur_px: float = 0.0,
    ) -> Look:
        g = tuple(float(v) for v in g_half)
        return cls(
            tuple(points), tuple(app_ref), g, lk.PackedParts.pack(list(points), list(app_ref)),
            np.array(g, dtype=float), float(blur_px),
        )  # fmt: skip

    @classmethod
    def sharp(
        cls, points: Sequence[lk.PartSamplePoints], app_ref: Sequence[np.ndarray], g_half: float
    ) -> Look:
        """The look of a still finger: one half-saturation for every part."""
        return cls.make(points, app_ref, [float(g_half)] * len(points))


@dataclass(frozen=True)
class Source:
    """What the blurred appearance is sampled from: the luminance of the
    frame the model was learned on (an ROI with top-left ``x0, y0``) and the
    parts' states there."""

    lum: np.ndarray
    x0: float
    y0: float
    states: np.ndarray  # (n, 6)


def _matrix(state: np.ndarray) -> np.ndarray:
    return np.array([[state[0], state[1]], [state[2], state[3]]])


def point_motion(state: np.ndarray, motion: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(N, 2) image motion a frame of template points q (N, 2) of a part at
    ``state`` (6,) whose state changes by ``motion`` (6,) a frame."""
    return np.asarray(q) @ _matrix(motion).T + motion[4:6]


def _unit_normals(state: np.ndarray, tangents: np.ndarray) -> np.ndarray:
    tang = tangents @ _matrix(state).T
    nrm = np.stack([-tang[:, 1], tang[:, 0]], axis=1)
    return nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)


def edge_factors(state: np.ndarray, motion: np.ndarray, pts: lk.PartSamplePoints,
                 exposure: float) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Per edge point of a part: the factor (Ne,) of the sharp edge's peak
    gradient left by the blur, and the blur (Ne,) px along its normal."""
    d = point_motion(state, motion, pts.edge_q)
    n = _unit_normals(state, pts.edge_t)
    blur = exposure * np.abs(np.sum(d * n, axis=1))
    factor = SHARP_WIDTH_PX / np.sqrt(SHARP_WIDTH_PX**2 + blur**2)
    return np.maximum(factor, MIN_EDGE_FACTOR), blur


def outside_points(state: np.ndarray, motion: np.ndarray, pts: lk.PartSamplePoints,
                   exposure: float) -> np.ndarray:  # fmt: skip
    """The part's outside points (No, 2) moved out by half the blur along
    their side's normal (the beyond-the-tip points along the axis)."""
    q = np.array(pts.out_q, dtype=float)
    d = point_motion(state, motion, q)
    m = _matrix(state)
    axis, across = m[:, 0], m[:, 1]
    n_beyond = pts.n_beyond
    side = len(q) - n_beyond
    # the sides' points: along the normal of the outline (across the axis)
    nrm = np.array([-axis[1], axis[0]]) / max(float(np.linalg.norm(axis)), 1e-12)
    half = 0.5 * exposure * np.abs(d[:side] @ nrm)
    q[:side, 1] += np.sign(q[:side, 1]) * half / max(float(np.linalg.norm(across)), 1e-12)
    if n_beyond:
        unit = axis / max(float(np.linalg.norm(axis)), 1e-12)
        half_b = 0.5 * exposure * np.abs(d[side:] @ unit)
        q[side:, 0] += half_b / max(float(np.linalg.norm(axis)), 1e-12)
    return np.ascontiguousarray(q)


def blurred_reference(source: Source, i: int, state: np.ndarray, motion: np.ndarray,
                      app_q: np.ndarray, exposure: float) -> np.ndarray:  # fmt: skip
    """Part i's appearance reference (Na,), zero-mean and unit-norm, as the
    learned frame would look with the part moving by ``motion`` a frame at
    ``state``: the template's own motion (its image motion taken back through
    the part's map) averaged over the exposure on the learned frame."""
    d = point_motion(state, motion, app_q)
    try:
        dq = np.linalg.solve(_matrix(state), d.T).T  # (Na, 2) template units a frame
    except np.linalg.LinAlgError:
        dq = np.zeros_like(d)
    s0 = source.states[i]
    m0 = _matrix(s0)
    acc = np.zeros(len(app_q))
    for tau in np.linspace(-0.5, 0.5, APPEARANCE_TAPS) * exposure:
        p = (app_q + tau * dq) @ m0.T + s0[4:6] - np.array([source.x0, source.y0])
        acc += _bilinear_ref(source.lum, p[:, 0], p[:, 1])
    dev = acc / APPEARANCE_TAPS
    dev = dev - dev.mean()
    norm = float(np.linalg.norm(dev))
    return dev / norm if norm > 1e-6 else np.zeros_like(dev)


def look_for(sharp: Look, g_half: float, source: Source | None, states: np.ndarray,
             motion: np.ndarray, exposure: float, min_px: float) -> Look:  # fmt: skip
    """The look of a frame where the parts at ``states`` (n, 6) move by
    ``motion`` (n, 6) a frame with the shutter open ``exposure`` of it: the
    ``sharp`` look itself when no edge blurs ``min_px`` or more (or
    ``exposure`` is 0)."""
    if exposure <= 0:
        return sharp
    states = np.asarray(states, dtype=float)
    motion = np.asarray(motion, dtype=float)
    per_part = [edge_factors(s, v, p, exposure) for s, v, p in zip(states, motion, sharp.points,
                                                                     strict=True)]  # fmt: skip
    blur_px = max(float(b.max()) for _, b in per_part)
    if not np.isfinite(blur_px) or blur_px < min_px:
        return sharp
    points, refs = [], []
    for i, (s, v, p) in enumerate(zip(states, motion, sharp.points, strict=True)):
        points.append(replace(p, out_q=outside_points(s, v, p, exposure)))
        refs.append(
            sharp.app_ref[i] if source is None
            else blurred_reference(source, i, s, v, p.app_q, exposure)
        )  # fmt: skip
    # the sides' points (a tip's cap, across the axis, blurs otherwise)
    g = [g_half * float(np.mean(f[p.edge_side != 2])) for (f, _), p in zip(per_part, sharp.points,
                                                                          strict=True)]  # fmt: skip
    return Look.make(points, refs, g, blur_px)

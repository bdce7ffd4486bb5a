"""Image likelihoods of the body parts: edge and appearance cues.

Per frame, :func:`compute_features` makes two maps once: the gradient of the
smoothed grey image (for the edge cue) and the smoothed colour image (for the
appearance cue). Per part, a :class:`PartCue` holds template points along the
quadrangle's two long sides and inside it, and the colours of the inside
points learned from the first frame (points that another part covered in the
first frame are filled in the first time the tracker sees them uncovered).
:meth:`PartCue.log_likelihood` evaluates K states in one numba call
(``_kernels.part_log_likelihood``, NumPy twin ``part_log_likelihood_ref``):

    log phi(z | x) = w_e mean_sides s/(s + c) - w_a mean_inside min(|I - I_0|^2 / s_a^2, cap)
                     - (log^2(|m1|/|m2|) + cos^2(m1, m2)) / 2 s_shape^2
                     - log^2(sqrt(|m1||m2|) / L_0) / 2 s_scale^2

with s = |grad I . n| at a side point (n: the side's unit normal under the
state) and m1, m2 the columns of the affine matrix. The last two terms keep a
part a rigid-ish quadrangle in the 6-D affine space (see docs/body_tracking.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from walker.body_tracking import _kernels
from walker.body_tracking.model import PartTemplate

__all__ = [
    "LikelihoodParams",
    "Features",
    "compute_features",
    "PartCue",
    "FarShade",
    "shade_colours",
]


@dataclass(frozen=True)
class LikelihoodParams:
    """Weights and scales of the cues (grey levels, template units)."""

    edge_weight: float = 12.0
    edge_saturation: float = 6.0  # |gradient| (grey levels / px) at half score
    appearance_weight: float = 8.0
    chroma_sigma: float = 0.035  # chromaticity (b, g, r) / (b + g + r) distance scale
    brightness_sigma: float = 0.45  # log-brightness distance scale
    brightness_floor: float = 30.0  # added to b + g + r (dark pixels have no hue)
    appearance_cap: float = 4.0
    shape_sigma: float = 0.08  # anisotropy / shear of the affine matrix
    scale_sigma: float = 0.2  # log scale against the first frame
    occluded_edge: float = 0.1  # score of a side point behind another part
    occluded_appearance: float = 2.0  # cost of an inside point behind another part
    edge_blur: float = 1.6  # Gaussian sigma (px) before the gradient
    colour_blur: float = 1.2
    edge_points: int = 9  # per side
    inside_along: int = 7
    inside_across: int = 3

    def vector(self, length: float, weight: float = 1.0) -> NDArray[np.float64]:
        """The kernel's parameter vector for a part of ``length`` px whose cues
        weigh ``weight`` times the defaults."""
        p = np.zeros(_kernels.N_PARAMS)
        p[_kernels.P_W_EDGE] = self.edge_weight * weight
        p[_kernels.P_EDGE_C] = self.edge_saturation
        p[_kernels.P_W_APP] = self.appearance_weight * weight
        p[_kernels.P_INV_APP2] = 1.0  # the appearance map is already scaled
        p[_kernels.P_APP_CAP] = self.appearance_cap
        p[_kernels.P_INV_ANISO2] = 1.0 / self.shape_sigma**2
        p[_kernels.P_INV_SCALE2] = 1.0 / self.scale_sigma**2
        p[_kernels.P_LENGTH] = float(length)
        p[_kernels.P_EDGE_OCC] = self.occluded_edge
        p[_kernels.P_APP_OCC] = self.occluded_appearance
        return p


@dataclass
class Features:
    """The maps of one frame: ``grad`` (H, W, 2) float32 (d/dx, d/dy of the
    smoothed grey image), ``colour`` (H, W, 3) float32 (the appearance map of
    the smoothed BGR image: chromaticities b/s and g/s divided by
    ``chroma_sigma`` and log s divided by ``brightness_sigma``, s = b + g + r
    + floor, so that a squared distance of 1 is one sigma; shading changes
    mostly the last channel) and
    ``depth`` (H, W) uint8, the depth rank of the part predicted in front at
    each pixel (0: none; set by the tracker before each step). The maps may
    cover only a region of the frame: ``origin`` is the frame pixel (x, y) of
    their pixel [0, 0]."""

    grad: NDArray[np.float32]
    colour: NDArray[np.float32]
    depth: NDArray[np.uint8] = field(default_factory=lambda: np.zeros((1, 1), np.uint8))
    origin: tuple[int, int] = (0, 0)

    def local(self, states: NDArray[np.float64]) -> NDArray[np.float64]:
        """States (K, 6) moved into the maps' pixel coordinates (a copy)."""
        out = np.array(states, dtype=np.float64, ndmin=2)
        out[:, 4] -= self.origin[0]
        out[:, 5] -= self.origin[1]
        return out

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.grad.shape[0]), int(self.grad.shape[1])


def compute_features(
    frame: NDArray[np.uint8],
    params: LikelihoodParams | None = None,
    roi: tuple[int, int, int, int] | None = None,
) -> Features:
    """Gradient and smoothed colour maps of a BGR (H, W, 3) or grey (H, W)
    frame, of the region ``roi = (x0, y0, x1, y1)`` (frame pixels, end
    exclusive; default the whole frame)."""
    prm = params or LikelihoodParams()
    img = np.asarray(frame)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"frame must be (H, W, 3) BGR or (H, W) grey, got {img.shape}")
    origin = (0, 0)
    if roi is not None:
        h, w = img.shape[:2]
        x0, y0 = max(int(roi[0]), 0), max(int(roi[1]), 0)
        x1, y1 = min(int(roi[2]), w), min(int(roi[3]), h)
        if x1 - x0 >= 8 and y1 - y0 >= 8:
            img = img[y0:y1, x0:x1]
            origin = (x0, y0)
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32)
    grey = cv2.GaussianBlur(grey, (0, 0), prm.edge_blur)
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
    colour = cv2.GaussianBlur(img.astype(np.float32), (0, 0), prm.colour_blur)
    colour = _kernels.appearance_map(
        colour, 1.0 / prm.chroma_sigma, prm.brightness_floor, 1.0 / prm.brightness_sigma
    )
    return Features(
        np.ascontiguousarray(cv2.merge([gx, gy])),
        colour,
        np.zeros(grey.shape, np.uint8),
        origin,
    )


def _half_width(t: PartTemplate, u: NDArray[np.float64]) -> NDArray[np.float64]:
    (u0, u1), (h0, h1) = t.spec.u_range, t.half_widths
    return h0 + (h1 - h0) * (u - u0) / (u1 - u0)


@dataclass
class PartCue:
    """One part's likelihood: template points, learned colours, parameters.

    Build with :meth:`from_template`, then :meth:`learn` the colours from the
    first frame.
    """

    edge_q: NDArray[np.float64]
    edge_t: NDArray[np.float64]
    app_q: NDArray[np.float64]
    params: NDArray[np.float64]
    rank: int = 0
    app_ref: NDArray[np.float32] = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    app_w: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    @classmethod
    def from_template(
        cls, t: PartTemplate, params: LikelihoodParams, rank: int = 0, weight: float = 1.0
    ) -> PartCue:
        u0, u1 = t.spec.u_range
        span = u1 - u0
        (h0, h1) = t.half_widths
        u = np.linspace(u0 + 0.08 * span, u1 - 0.08 * span, params.edge_points)
        hw = _half_width(t, u)
        slope = (h1 - h0) / span
        edge_q = np.concatenate([np.c_[u, -hw], np.c_[u, hw]])
        edge_t = np.concatenate(
            [
                np.c_[np.ones_like(u), -slope * np.ones_like(u)],
                np.c_[np.ones_like(u), slope + 0 * u],
            ]
        )
        ua = np.linspace(u0 + 0.12 * span, u1 - 0.12 * span, params.inside_along)
        across = np.linspace(-0.55, 0.55, params.inside_across)
        uu, aa = np.meshgrid(ua, across, indexing="ij")
        app_q = np.c_[uu.ravel(), (aa * _half_width(t, uu)).ravel()]
        return cls(
            np.ascontiguousarray(edge_q),
            np.ascontiguousarray(edge_t),
            np.ascontiguousarray(app_q),
            params.vector(t.length, weight),
            int(rank),
            np.zeros((app_q.shape[0], 3), np.float32),
            np.zeros(app_q.shape[0]),
        )

    def learn(
        self, state: NDArray[np.float64], feats: Features, visible: NDArray[np.bool_] | None = None
    ) -> None:
        """Take the colours at the state's inside points where ``visible``
        (default all) and not yet learned."""
        col, inside = _kernels.sample_colours(feats.local(state)[0], self.app_q, feats.colour)
        take = inside & (self.app_w == 0)
        if visible is not None:
            take &= visible
        self.app_ref[take] = col[take]
        self.app_w[take] = 1.0

    def borrow(self, other: PartCue) -> NDArray[np.bool_]:
        """Take ``other``'s learned colours at the points not learned here (the
        same part kind on the other side: clothes are the same on both sides);
        returns which points were taken."""
        if other.app_q.shape != self.app_q.shape:
            return np.zeros(self.app_q.shape[0], bool)
        take = (self.app_w == 0) & (other.app_w > 0)
        self.app_ref[take] = other.app_ref[take]
        self.app_w[take] = other.app_w[take]
        return take

    @property
    def learned_fraction(self) -> float:
        return float(np.mean(self.app_w > 0))

    def inside_points(self, state: NDArray[np.float64]) -> NDArray[np.float64]:
        """(Na, 2) image points of the inside template points under ``state``."""
        m = np.array([[state[0], state[1]], [state[2], state[3]]])
        return self.app_q @ m.T + state[4:6]

    def log_likelihood(self, states: NDArray[np.float64], feats: Features) -> NDArray[np.float64]:
        """log phi at K states (K, 6) -> (K,)."""
        return _kernels.part_log_likelihood(*self._args(states, feats))

    def log_likelihood_looks(
        self, states: NDArray[np.float64], feats: Features
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(log phi, its appearance and shape terms alone: log phi with a
        zero edge weight) at K states (K, 6), from one pass over the points."""
        return _kernels.part_log_likelihood_looks(*self._args(states, feats))

    def _args(self, states: NDArray[np.float64], feats: Features) -> tuple:
        return (
            feats.local(states), self.edge_q, self.edge_t, self.app_q, self.app_ref, self.app_w,
            feats.grad, feats.colour, feats.depth, self.rank, self.params,
        )  # fmt: skip


def _bgr(ref: NDArray[np.float32], prm: LikelihoodParams) -> tuple[NDArray[np.float64], ...]:
    """(b, g, b + g + r) of appearance-map colours (N, 3) (the map's inverse)."""
    c = np.asarray(ref, np.float64)
    s = np.exp(c[:, 2] * prm.brightness_sigma)
    return c[:, 0] * s * prm.chroma_sigma, c[:, 1] * s * prm.chroma_sigma, s - prm.brightness_floor


def shade_colours(
    ref: NDArray[np.float32], shade: float, prm: LikelihoodParams
) -> NDArray[np.float32]:
    """Appearance-map colours (N, 3) of the same surfaces lit ``shade`` times
    as brightly (b, g and r scaled; the floor is not)."""
    b, g, total = _bgr(ref, prm)
    s = shade * np.maximum(total, 0.0) + prm.brightness_floor
    return np.c_[
        shade * b / (s * prm.chroma_sigma),
        shade * g / (s * prm.chroma_sigma),
        np.log(s) / prm.brightness_sigma,
    ].astype(np.float32)


@dataclass
class FarShade:
    """The far side's light against the near side's, measured where the far
    parts' borrowed colours are seen, then put into them once.

    A far part hidden in the first frame borrows the near part's colours
    (:meth:`PartCue.borrow`), but the far side may be lit less (or more). Per
    frame, :meth:`measure` takes the image colours at the estimates' visible
    borrowed points whose chromaticity lies within ``gate`` (squared, in the
    map's sigmas) of the borrowed one, and the ratio of their b + g + r to the
    borrowed point's. Once ``points`` ratios from ``frames`` frames are in,
    every borrowed colour is shaded by their median (clipped to [0.4, 2.5])
    and the measuring stops.
    """

    params: LikelihoodParams
    points: int = 60
    frames: int = 5
    gate: float = 1.0
    parts: list[tuple[int, PartCue, NDArray[np.bool_], NDArray[np.float32]]] = field(
        default_factory=list
    )
    ratios: list[NDArray[np.float64]] = field(default_factory=list)
    shade: float | None = None

    def add(self, i: int, cue: PartCue, borrowed: NDArray[np.bool_]) -> None:
        """Part i's cue, with the points it borrowed from the other side."""
        if np.any(borrowed):
            self.parts.append((i, cue, borrowed.copy(), cue.app_ref.copy()))

    def measure(
        self, states: NDArray[np.float64], feats: Features, seen: list[NDArray[np.bool_]]
    ) -> None:
        """One frame's ratios at the estimates ``states`` (n, 6); ``seen[i]``:
        part i's inside points no nearer part covers."""
        if self.shade is not None or not self.parts:
            return
        got = []
        for i, cue, borrowed, src in self.parts:
            use = borrowed & seen[i]
            if not np.any(use):
                continue
            col, inside = _kernels.sample_colours(
                feats.local(states[i])[0], cue.app_q, feats.colour
            )
            use &= inside
            near = np.sum((col[:, :2] - src[:, :2]) ** 2, axis=1) < self.gate
            use &= near
            if np.any(use):
                t_img = _bgr(col[use], self.params)[2]
                t_ref = _bgr(src[use], self.params)[2]
                got.append(np.maximum(t_img, 1.0) / np.maximum(t_ref, 1.0))
        if got:
            self.ratios.append(np.concatenate(got))
        n = sum(r.size for r in self.ratios)
        if n >= self.points and len(self.ratios) >= self.frames:
            self.shade = float(np.clip(np.median(np.concatenate(self.ratios)), 0.4, 2.5))
            for _, cue, borrowed, src in self.parts:
                cue.app_ref[borrowed] = shade_colours(src[borrowed], self.shade, self.params)

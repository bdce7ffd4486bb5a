"""Image likelihood of a finger part: edge and skin-colour cues.

Per frame, :func:`compute_features` builds three maps once, only inside a
region of interest (ROI) around the predicted finger: the gradient of the
luminance (``gx``, ``gy``) and a skin-probability map from a colour model.
Each part then scores its K sampled states with one numba kernel call
(``fingermouse._kernels.part_log_likelihood``).

The skin model is a Gaussian in the (Cr, Cb) chroma plane, learned from the
pixels inside the initial quadrangles and adapted slowly while tracking is
confident; luminance is left out so that lighting changes do not move it.
On a colourless frame (a greyscale or infrared camera: :func:`is_colourless`)
the chroma is flat and says nothing, so the tracker copies the luminance into
both chroma channels (:func:`to_ycrcb`) and the same model learns and scores
the finger's brightness instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from fingermouse import _kernels
from fingermouse.model import PartTemplate
from fingermouse.params import LikelihoodParams  # (defined there, light to import)

#: a pixel whose |Cr - 128| + |Cb - 128| exceeds this has colour (a grey video
#: decodes to 2 everywhere; skin and most scenes give 10-60)
COLOUR_DEVIATION = 8
#: a frame is colourless when fewer than this fraction of its pixels have colour
COLOURED_FRACTION = 0.001


def to_ycrcb(frame: np.ndarray, lum_as_chroma: bool = False) -> np.ndarray:
    """``frame`` (H, W, 3) BGR in YCrCb; with ``lum_as_chroma`` the luminance
    is copied into both chroma channels, so that the skin model (a Gaussian
    over the last two channels) learns and scores the finger's brightness:
    on a colourless frame the chroma says nothing."""
    ycrcb = cv2.cvtColor(frame, cv2.COLOR_BGR2YCrCb)
    if lum_as_chroma:
        ycrcb[:, :, 1] = ycrcb[:, :, 0]
        ycrcb[:, :, 2] = ycrcb[:, :, 0]
    return ycrcb


def is_colourless(frame: np.ndarray) -> bool:
    """Whether a BGR frame has no colour to speak of (a greyscale or infrared
    camera, or a grey video): fewer than ``COLOURED_FRACTION`` of its pixels
    (every second row and column) deviate from grey by ``COLOUR_DEVIATION``."""
    if frame.ndim < 3 or frame.shape[2] == 1:
        return True
    ycrcb = cv2.cvtColor(np.ascontiguousarray(frame[::2, ::2]), cv2.COLOR_BGR2YCrCb)
    chroma = ycrcb[:, :, 1:3].astype(np.int16) - 128
    coloured = np.count_nonzero(np.abs(chroma).sum(axis=2) > COLOUR_DEVIATION)
    return coloured < COLOURED_FRACTION * chroma.shape[0] * chroma.shape[1]


#: chroma covariance floor (Cr/Cb units^2): keeps the model from collapsing
CHROMA_VAR_FLOOR = 9.0
#: Mahalanobis distance scale of the skin map: skin = exp(-d^2 / (2 * SKIN_SPREAD^2))
SKIN_SPREAD = 2.0


@dataclass
class SkinModel:
    """Gaussian chroma model; ``lut[cr, cb]`` is the skin probability."""

    mean: np.ndarray  # (2,) Cr, Cb
    cov: np.ndarray  # (2, 2)
    lut: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._rebuild()

    def _rebuild(self) -> None:
        cov = self.cov + np.eye(2) * 1e-6
        inv = np.linalg.inv(cov)
        self.lut = _kernels.skin_lut(
            float(self.mean[0]), float(self.mean[1]), inv, 0.5 / SKIN_SPREAD**2
        )

    @classmethod
    def fit(cls, chroma: np.ndarray) -> SkinModel:
        """Fit to (N, 2) Cr, Cb samples of skin."""
        chroma = np.asarray(chroma, dtype=float).reshape(-1, 2)
        if chroma.shape[0] < 10:
            raise ValueError("too few skin pixels to learn the colour model")
        return cls(chroma.mean(axis=0), _floored_cov(chroma))

    def adapt(self, chroma: np.ndarray, rate: float) -> None:
        """Move the model toward the chroma samples (N, 2) by ``rate`` in [0, 1]."""
        chroma = np.asarray(chroma, dtype=float).reshape(-1, 2)
        if chroma.shape[0] < 10 or rate <= 0:
            return
        self.mean = (1 - rate) * self.mean + rate * chroma.mean(axis=0)
        self.cov = (1 - rate) * self.cov + rate * _floored_cov(chroma)
        self._rebuild()


def _floored_cov(chroma: np.ndarray) -> np.ndarray:
    cov = np.cov(chroma.T)
    w, v = np.linalg.eigh(cov)
    return (v * np.maximum(w, CHROMA_VAR_FLOOR)) @ v.T


@dataclass
class Features:
    """Per-frame maps of one ROI (all (H, W) float32, ``[row, col]``).

    ``x0, y0`` is the ROI's top-left corner in image pixels.
    """

    maps: np.ndarray  # (H, W, 4): gx, gy, skin, lum
    ycrcb: np.ndarray
    x0: int
    y0: int

    @property
    def gx(self) -> np.ndarray:
        return self.maps[:, :, 0]

    @property
    def gy(self) -> np.ndarray:
        return self.maps[:, :, 1]

    @property
    def skin(self) -> np.ndarray:
        return self.maps[:, :, 2]

    @property
    def lum(self) -> np.ndarray:
        return self.maps[:, :, 3]


def roi_around(
    points: np.ndarray, margin: float, shape: tuple[int, int]
) -> tuple[int, int, int, int]:
    """Integer ROI (x0, y0, x1, y1) covering (N, 2) points plus margin, clipped to the image."""
    h, w = shape
    lo = np.floor(points.min(axis=0) - margin).astype(int)
    hi = np.ceil(points.max(axis=0) + margin).astype(int)
    x0, y0 = max(lo[0], 0), max(lo[1], 0)
    x1, y1 = min(hi[0], w), min(hi[1], h)
    if x1 - x0 < 8 or y1 - y0 < 8:
        # the finger left the image: keep a small valid ROI at the nearest border
        x0, y0 = min(max(x0, 0), w - 8), min(max(y0, 0), h - 8)
        x1, y1 = x0 + 8, y0 + 8
    return int(x0), int(y0), int(x1), int(y1)


def compute_features(
    frame: np.ndarray,
    roi: tuple[int, int, int, int],
    skin: SkinModel,
    lum_as_chroma: bool = False,
) -> Features:
    """Gradient and skin maps of ``frame`` (H, W, 3) BGR uint8 inside ``roi``
    (``lum_as_chroma``: see :func:`fingermouse.measure.to_ycrcb`)."""
    x0, y0, x1, y1 = roi
    return features_from_ycrcb(to_ycrcb(frame[y0:y1, x0:x1], lum_as_chroma), roi, skin)


def features_from_ycrcb(
    ycrcb: np.ndarray, roi: tuple[int, int, int, int], skin: SkinModel
) -> Features:
    """:func:`compute_features` from the ROI's pixels already in YCrCb."""
    return Features(_kernels.feature_maps(ycrcb, skin.lut), ycrcb, roi[0], roi[1])


@dataclass(frozen=True)
class PartSamplePoints:
    """Template points (u, v) at which a part is scored."""

    edge_q: np.ndarray  # (Ne, 2)
    edge_side: np.ndarray  # (Ne,) index into side_t
    side_t: np.ndarray  # (S, 2) tangents of the sides
    in_q: np.ndarray  # (Ni, 2)
    out_q: np.ndarray  # (No, 2)
    app_q: np.ndarray  # (Na, 2) appearance grid
    n_beyond: int = 0  # the last n_beyond out_q points lie beyond the fingertip

    @classmethod
    def for_part(cls, part: PartTemplate, is_tip: bool, margin_px: float = 4.0) -> PartSamplePoints:
        hb, he = part.half_widths
        dh = he - hb

        def half(u):
            return hb + dh * u

        u_edge = np.linspace(0.12, 0.88 if not is_tip else 0.8, 7)
        edge_q = np.concatenate(
            [np.stack([u_edge, -half(u_edge)], 1), np.stack([u_edge, half(u_edge)], 1)]
        )
        edge_side = np.repeat([0, 1], 7)
        side_t = np.array([[1.0, -dh], [1.0, dh], [0.0, 1.0]])
        u_in = (
            np.array([0.15, 0.38, 0.62, 0.85]) if not is_tip else np.array([0.12, 0.32, 0.52, 0.72])
        )
        in_q = np.array([[u, f * half(u)] for u in u_in for f in (-0.5, 0.0, 0.5)])
        m = max(0.5 * half(0.5), margin_px / part.length)
        u_out = np.array([0.2, 0.5, 0.8])
        out_q = np.array([[u, s * (half(u) + m)] for u in u_out for s in (-1.0, 1.0)])
        if is_tip:
            # the fingertip's end: an edge across the axis and background beyond it
            edge_q = np.concatenate([edge_q, [[1.0, -0.4 * he], [1.0, 0.0], [1.0, 0.4 * he]]])
            edge_side = np.concatenate([edge_side, [2, 2, 2]])
            beyond = 1.0 + m
            out_q = np.concatenate(
                [out_q, [[beyond, -0.5 * he], [beyond, 0.0], [beyond, 0.5 * he]]]
            )
        u_app = np.linspace(0.0, 1.0, 9) if not is_tip else np.linspace(0.0, 0.95, 9)
        app_q = np.array([[u, f * half(u)] for u in u_app for f in (-0.45, 0.0, 0.45)])
        f = np.ascontiguousarray
        return cls(
            f(edge_q, float),
            f(edge_side, np.int64),
            f(side_t, float),
            f(in_q, float),
            f(out_q, float),
            f(app_q, float),
            3 if is_tip else 0,
        )

    @property
    def edge_t(self) -> np.ndarray:
        """(Ne, 2) tangent of the side of each edge point."""
        return self.side_t[self.edge_side]

    def all_points(self) -> np.ndarray:
        return np.concatenate([self.edge_q, self.in_q, self.out_q, self.app_q])


def appearance_reference(
    lum: np.ndarray, state: np.ndarray, app_q: np.ndarray, x0: float, y0: float
) -> np.ndarray:
    """Zero-mean, unit-norm luminance (Na,) of the part at ``state``: the
    reference its appearance cue correlates against."""
    from fingermouse.model import apply_state

    p = apply_state(state, app_q) - np.array([x0, y0])
    vals = _kernels._bilinear_ref(lum, p[:, 0], p[:, 1])
    dev = vals - vals.mean()
    norm = np.linalg.norm(dev)
    return dev / norm if norm > 1e-6 else np.zeros_like(dev)


def part_log_likelihood(
    samples: np.ndarray,
    points: PartSamplePoints,
    app_ref: np.ndarray,
    features: Features,
    g_half: float,
    ref_length: float,
    params: LikelihoodParams,
    limits: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Log-likelihood (K,) of part states ``samples`` (K, 6) in this frame;
    with ``limits`` (this part's ``ref`` (2, 2), ``on`` (2,) and ``prm`` (4,)
    of :class:`JointLimits`), plus the joint limits' log prior."""
    samples = np.ascontiguousarray(samples, dtype=float)
    out = _kernels.part_log_likelihood(
        samples,
        points.edge_q,
        points.edge_side,
        points.side_t,
        points.in_q,
        points.out_q,
        points.app_q,
        app_ref,
        features.maps,
        float(features.x0),
        float(features.y0),
        float(g_half),
        params.w_edge,
        params.w_colour,
        params.w_app,
        params.w_tip,
        points.n_beyond,
        float(ref_length),
        np.asarray(params.shape_sigma, dtype=float),
    )
    if limits is not None:
        out = out + _kernels.joint_limits_log(samples, *limits)
    return out


def edge_half_saturation(g_half: float | np.ndarray, n: int) -> np.ndarray:
    """The edge cue's half-saturation of each of ``n`` parts, (n,) float64,
    from one value for all or one each."""
    if np.ndim(g_half) == 0:
        return np.full(n, float(g_half))
    out = np.ascontiguousarray(g_half, dtype=float)
    if out.shape != (n,):
        raise ValueError(f"g_half has shape {out.shape}, not one per part ({n})")
    return out


@dataclass
class JointLimits:
    """The finger's joint limits for one frame: each part's flexion from its
    parent's axis and to its child's stays in ``[lo, hi]`` (degrees), with a
    half-Gaussian prior of std ``sigma`` beyond; the neighbours' axes are
    those predicted for the frame (``ref`` (n, 2, 2), ``on`` (n, 2): which
    neighbour a part has). ``sigma`` 0 turns them off."""

    ref: np.ndarray
    on: np.ndarray
    prm: np.ndarray

    @classmethod
    def off(cls, n: int) -> JointLimits:
        return cls(np.zeros((n, 2, 2)), np.zeros((n, 2)), np.array([1.0, -np.pi, np.pi, 0.0]))

    @classmethod
    def of_states(
        cls, states: np.ndarray, flex_sign: int, lo_hi_deg: tuple[float, float], sigma_deg: float,
        first_joint: int = 0,
    ) -> JointLimits:  # fmt: skip
        """Limits about the parts' states ``states`` (n, 6) (their axes), on the
        joints from ``first_joint`` on (joint j lies between parts j and j + 1:
        0 limits the PIP and the DIP, 1 the DIP only)."""
        n = len(states)
        if sigma_deg <= 0:
            return cls.off(n)
        axes = np.asarray(states, dtype=float)[:, [0, 2]]
        ref = np.zeros((n, 2, 2))
        on = np.zeros((n, 2))
        ref[1:, 0], on[1:, 0] = axes[:-1], 1.0
        ref[:-1, 1], on[:-1, 1] = axes[1:], 1.0
        on[1 : first_joint + 1, 0] = 0.0
        on[:first_joint, 1] = 0.0
        lo, hi = np.radians(lo_hi_deg)
        return cls(ref, on, np.array([float(flex_sign), lo, hi, 1.0 / np.radians(sigma_deg)]))

    def part(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.ref[i], self.on[i], self.prm


#: the DIP-PIP coupling's settings when it is off (:func:`dip_band_prm`)
DIP_BAND_OFF = np.zeros(6)


def dip_band_prm(params: LikelihoodParams, flex_sign: int) -> np.ndarray:
    """The DIP-PIP coupling's settings for the fused kernel (6,):
    (flex_sign, r_lo, r_hi, margin rad, 1 / std rad, first part), from
    ``params.dip_band_*`` and ``dip_coupling_ratios``; all 0 (off) when
    ``dip_band_sigma_deg`` is 0 (``fingermouse._kernels.dip_band_log``)."""
    if params.dip_band_sigma_deg <= 0:
        return DIP_BAND_OFF
    r_lo, r_hi = params.dip_coupling_ratios
    return np.array([
        float(flex_sign), r_lo, r_hi, math.radians(params.dip_band_margin_deg),
        1.0 / math.radians(params.dip_band_sigma_deg), float(params.dip_band_first),
    ])  # fmt: skip


@dataclass(frozen=True)
class PackedParts:
    """The template points of all parts concatenated, for one fused kernel
    call (``fingermouse._kernels.anneal_parts``): part p's rows of each array
    are ``offsets[p, c] : offsets[p + 1, c]`` (c: edge, side, in, out, app)."""

    offsets: np.ndarray  # (n + 1, 5) int64
    edge_q: np.ndarray
    edge_side: np.ndarray
    side_t: np.ndarray
    in_q: np.ndarray
    out_q: np.ndarray
    app_q: np.ndarray
    app_ref: np.ndarray
    n_beyond: np.ndarray  # (n,) int64

    def as_tuple(self) -> tuple:
        """The fields in the order the kernels take them."""
        return (
            self.offsets, self.edge_q, self.edge_side, self.side_t, self.in_q, self.out_q,
            self.app_q, self.app_ref, self.n_beyond,
        )  # fmt: skip

    @classmethod
    def pack(cls, points: list[PartSamplePoints], app_refs: list[np.ndarray]) -> PackedParts:
        fields_ = [(p.edge_q, p.side_t, p.in_q, p.out_q, p.app_q) for p in points]
        counts = np.array([[a.shape[0] for a in f] for f in fields_], dtype=np.int64)
        offsets = np.zeros((len(points) + 1, 5), dtype=np.int64)
        offsets[1:] = np.cumsum(counts, axis=0)
        f = np.ascontiguousarray

        def cat(k: int) -> np.ndarray:
            return f(np.concatenate([fl[k] for fl in fields_]), dtype=float)

        return cls(
            offsets,
            cat(0),
            f(np.concatenate([p.edge_side for p in points]), dtype=np.int64),
            cat(1),
            cat(2),
            cat(3),
            cat(4),
            f(np.concatenate(app_refs), dtype=float),
            np.array([p.n_beyond for p in points], dtype=np.int64),
        )


def anneal_parts(
    problem,
    features: Features,
    parts: PackedParts,
    network_arrays: tuple,
    g_half: float | np.ndarray,
    ref_lengths: np.ndarray,
    params: LikelihoodParams,
    kernel=_kernels.anneal_parts,
    limits: JointLimits | None = None,
    dip_band: np.ndarray | None = None,
):
    """Run SV-MAP's annealing stage (``svmap.AnnealingProblem``) for the finger's
    parts in one kernel call, and step 2 too when the problem carries the
    particles; returns an ``svmap.AnnealingResult``. ``network_arrays`` is
    ``(edges, forest)``: ``MarkovNetwork.gaussian_edge_arrays()`` and
    ``MarkovNetwork.forest_order()``. ``g_half``: the edge cue's
    half-saturation, one value or one per part.
    ``kernel=fingermouse._kernels.anneal_parts_ref`` runs the NumPy twin;
    ``limits`` (:class:`JointLimits`, default off) adds the joint limits,
    ``dip_band`` (:func:`dip_band_prm`, default off) the DIP-PIP coupling."""
    from svmap.inference import AnnealingResult

    p = problem
    edges, forest = network_arrays
    particles = p.particles
    if particles is None:
        particles = np.zeros((p.mu.shape[0], 0, p.mu.shape[1]))
    problem_arrays = (
        p.mu, p.prior_centres, p.prior_log_w, p.prior_whiten, p.prior_log_norm,
        p.t_factor, p.t_diag, p.sweeps, p.draws, p.antithetic,
        particles, int(p.unconstrained_iterations),
    )  # fmt: skip
    image = (
        features.maps, float(features.x0), float(features.y0),
        edge_half_saturation(g_half, len(parts.n_beyond)),
        (params.w_edge, params.w_colour, params.w_app, params.w_tip),
        np.asarray(params.shape_sigma, dtype=float), np.asarray(ref_lengths, dtype=float),
    )  # fmt: skip
    if limits is None:
        limits = JointLimits.off(p.mu.shape[0])
    if dip_band is None:
        dip_band = DIP_BAND_OFF
    image = image + (limits.ref, limits.on, limits.prm, dip_band)
    out = kernel(problem_arrays, tuple(edges), forest, parts.as_tuple(), image)
    mu, samples, log_w, updated, trace, particle_log_w, final_ll = out
    return AnnealingResult(
        mu, samples, log_w, updated, trace,
        particle_log_w if p.particles is not None else None, final_ll,
    )  # fmt: skip


def turned_shifted(
    states: np.ndarray, centre: np.ndarray, phi: np.ndarray, dx: np.ndarray, dy: np.ndarray
) -> np.ndarray:
    """(K, n, 6) part states (n, 6) turned by ``phi`` (K,) rad about ``centre``
    (2,) and then shifted by (dx, dy) (K,) px each: M -> R M, t -> c + R (t - c) + d."""
    c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]
    out = np.empty((len(phi), len(states), 6))
    for i, st in enumerate(np.asarray(states, dtype=float)):
        out[:, i, 0:2] = c * st[0:2] - s * st[2:4]
        out[:, i, 2:4] = s * st[0:2] + c * st[2:4]
        rx, ry = st[4] - centre[0], st[5] - centre[1]
        out[:, i, 4] = centre[0] + c[:, 0] * rx - s[:, 0] * ry + dx
        out[:, i, 5] = centre[1] + s[:, 0] * rx + c[:, 0] * ry + dy
    return out


def search_turned_shifted(
    scorers: list, states: np.ndarray, centre: np.ndarray, ref_scores: np.ndarray,
    step: float, n: int, starts: int = 1,
) -> tuple[np.ndarray, float]:  # fmt: skip
    """The best of a finger's part states (n_parts, 6) turned about ``centre``
    by -45..45 deg (15 deg steps) and shifted over a (2n + 1)^2 grid of
    ``step`` px, then around each of the ``starts`` best by +-5 deg and a
    grid a third as fine, and around the best of those by +-2.5 deg and a
    grid a ninth as fine (with ``starts`` > 1; 1: the two first passes around
    the one best): the highest summed score (``scorers[i](states (K, 6)) ->
    (K,)``). Returns those states and their confidence, each part's score
    over its ``ref_scores`` at the lowest."""
    states = np.asarray(states, dtype=float)
    coarse = (np.radians(np.arange(-45.0, 46.0, 15.0)), np.arange(-n, n + 1) * step)
    fine = (np.radians([-5.0, 0.0, 5.0]), np.arange(-3, 4) * step / 3)
    finer = (np.radians([-2.5, 0.0, 2.5]), np.arange(-1, 2) * step / 9)

    def grid(turns, shifts, at):
        phi, dx, dy = (
            a.ravel() for a in np.meshgrid(turns + at[0], shifts + at[1], shifts + at[2])
        )
        cand = turned_shifted(states, centre, phi, dx, dy)
        conf = np.full(len(phi), np.inf)
        total = np.zeros(len(phi))
        for i, score_of in enumerate(scorers):
            score = score_of(np.ascontiguousarray(cand[:, i]))
            total += score
            conf = np.minimum(conf, score / max(float(ref_scores[i]), 1e-6))
        total = np.where(np.isfinite(total), total, -np.inf)
        return np.stack([phi, dx, dy], axis=1), cand, conf, total

    at, cand, conf, total = grid(*coarse, (0.0, 0.0, 0.0))
    # the coarse grid's best few (a wrong place can win it by a hair)
    tops = np.argsort(-total, kind="stable")[: max(int(starts), 1)]
    best: tuple = (-np.inf, None, None, None)
    for k in tops:
        at_f, cand_f, conf_f, total_f = grid(*fine, at[k])
        j = int(np.argmax(total_f))
        if best[1] is None or total_f[j] > best[0]:
            best = (total_f[j], at_f[j], cand_f[j], float(conf_f[j]))
    if starts > 1:
        at_f, cand_f, conf_f, total_f = grid(*finer, best[1])
        j = int(np.argmax(total_f))
        if total_f[j] > best[0]:
            best = (total_f[j], at_f[j], cand_f[j], float(conf_f[j]))
    return best[2], best[3]


def search_bends(
    scorers: list, states: np.ndarray, ref_scores: np.ndarray, step_deg: float = 10.0,
    reach_deg: float = 60.0,
) -> tuple[np.ndarray, float]:  # fmt: skip
    """The best of a finger's tracked part states (3, 6) with the middle and
    distal parts turned about the PIP joint (the middle part's base) by b1
    and the distal part then about the DIP joint by b2, each over
    -reach..reach deg in ``step_deg`` steps (the proximal part stays): the
    highest summed score of the two parts. Returns those states and their
    confidence (every part's score over its ``ref_scores``, the lowest; the
    proximal part's as it is)."""
    st = np.asarray(states, dtype=float)
    turns = np.radians(np.arange(-reach_deg, reach_deg + 1e-9, step_deg))
    b1, b2 = (a.ravel() for a in np.meshgrid(turns, turns))
    zeros = np.zeros(len(b1))
    pip = st[1, 4:6]
    mid = turned_shifted(st[1:2], pip, b1, zeros, zeros)[:, 0]
    # the distal part turned with the middle one, then about the DIP joint,
    # its own base: a turn about a part's base changes its matrix only (the
    # arithmetic of turned_shifted, for all the turns at once)
    dist = turned_shifted(st[2:3], pip, b1, zeros, zeros)[:, 0]
    c, s = np.cos(b2)[:, None], np.sin(b2)[:, None]
    m = dist[:, 0:4].copy()
    dist[:, 0:2] = c * m[:, 0:2] - s * m[:, 2:4]
    dist[:, 2:4] = s * m[:, 0:2] + c * m[:, 2:4]
    base = scorers[0](st[0:1])[0]
    s1, s2 = scorers[1](np.ascontiguousarray(mid)), scorers[2](np.ascontiguousarray(dist))
    total = np.where(np.isfinite(s1 + s2), s1 + s2, -np.inf)
    k = int(np.argmax(total))
    conf = min(
        base / max(float(ref_scores[0]), 1e-6),
        s1[k] / max(float(ref_scores[1]), 1e-6),
        s2[k] / max(float(ref_scores[2]), 1e-6),
    )
    return np.stack([st[0], mid[k], dist[k]]), float(conf)

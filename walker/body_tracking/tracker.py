"""The body tracker: a Markov network of quadrangle parts on :mod:`svmap`.

One node per part (6-D affine state, :mod:`walker.body_tracking.model`),
one Gaussian radial-basis potential per shared joint point
(``svmap.model.GaussianJointPotential``: each side's joint point is affine
in its part's state), one likelihood per part
(:class:`~walker.body_tracking.likelihood.PartCue`), constant-velocity
dynamics. SV-MAP, MFMC and MiCT (``svmap.inference``) run on the same
network, likelihoods and number of samples per part.

Per frame (:meth:`BodyTracker.update`): the feature maps, a depth map of the
parts' predicted quadrangles (a part's points under a nearer part score as
occluded), one inference step, the estimates; inside points of a part that
were covered in the first frame are learned the first time they are seen.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from svmap.inference import MFMC, SVMAP, MiCT
from svmap.model import ConstantVelocity, GaussianJointPotential, MarkovNetwork, Node
from walker.body import DRAW_ORDER
from walker.body_tracking import _kernels
from walker.body_tracking.likelihood import (
    FarShade,
    Features,
    LikelihoodParams,
    PartCue,
    compute_features,
)
from walker.body_tracking.model import ArrayLike2, BodyModel, direction_vote, joint_map
from walker.body_tracking.refind import (
    RefindParams,
    coupled_states,
    hang_angles,
    is_coupled,
    limb_chains,
    refind_chain,
    refind_torso,
)

__all__ = ["TrackerParams", "BodyState", "BodyTracker", "METHODS", "depth_ranks"]

METHODS = ("svmap", "mfmc", "mict")


@dataclass(frozen=True)
class TrackerParams:
    """Settings of :class:`BodyTracker`.

    Lengths are in pixels for a body of ``reference_height`` pixels and scale
    with the tracked body's height; matrix entries are fractions of the
    part's length (the matrix is the part's length times a rotation at the
    start).
    """

    method: str = "svmap"
    n_samples: int = 50
    steps: int = 6
    first_iterations: int = 6
    later_iterations: int = 3
    unconstrained_iterations: int = 3
    mfmc_iterations: int = 6
    carry: str = "annealed"
    #: SV-MAP's steps 2 and 3 in one numba call (``_kernels.anneal_body``,
    #: svmap's sweep kernels around the parts' likelihood); False: svmap's
    #: general loop calling the likelihoods (the same arithmetic)
    fused: bool = True
    n_parts: int = 10
    reference_height: float = 200.0
    joint_sigma: float = 1.5  # px, RBF potential on the joint points
    #: per joint kind (elbow, knee, ...) where it differs from ``joint_sigma``
    joint_sigmas: tuple[tuple[str, float], ...] = ()
    noise_translation: float = 2.0  # px std per frame
    #: rotation std per frame (rad) about the part's proximal joint, by part kind
    noise_rotation: tuple[tuple[str, float], ...] = (
        ("torso", 0.04),
        ("head", 0.06),
        ("upper_arm", 0.10),
        ("forearm", 0.14),
        ("hand", 0.14),
        ("thigh", 0.08),
        ("shank", 0.12),
        ("foot", 0.12),
    )
    #: cue weight per part (a larger part shows more evidence)
    cue_weights: tuple[tuple[str, float], ...] = (("torso", 3.0), ("head", 1.5))
    pivot_factor: float = 1.0  # swing with the parent: x the parent's rotation noise
    noise_scale: float = 0.02  # log-scale std per frame
    noise_matrix: float = 0.02  # isotropic std of the matrix entries, fraction of the length
    damping: float = 0.7
    t_max_translation: float = 8.0  # px^2 (the paper's)
    t_max_rotation_factor: float = 1.5  # T_max rotation std = this x the process noise's
    t_max_scale: float = 0.05**2  # log-scale variance
    t_max_matrix: float = 0.03**2  # isotropic matrix variance, (fraction of the length)^2
    width_scale: float = 1.0
    #: the scale term of every part but the torso measured against its
    #: first-frame length times the torso's scale change (the predicted
    #: torso's length over its first), with this sigma (log scale): a hidden
    #: limb cannot stretch towards evidence elsewhere while the torso follows
    #: a zoom; None: against the first-frame length with the likelihood's
    #: ``scale_sigma``, as the torso
    limb_scale_sigma: float | None = 0.15
    likelihood: LikelihoodParams = field(default_factory=LikelihoodParams)
    occlusion: bool = True
    occlusion_border: float = 0.0  # px (at 200 px) around a part also hides what is behind
    #: the depth map draws each part at its template's width times this
    #: (its axis as estimated: the affine state's width column is made
    #: perpendicular to the axis, of the template's proportion), so a part
    #: the inference widened or sheared hides no more than its own width
    #: (session 17); None: the quadrangles as estimated
    occluder_width: float | None = 1.0
    roi_margin: float | None = 0.3  # feature maps only around the body (None: whole frame)
    hidden_boost: float = 0.0  # rotation noise x (1 + this x hidden fraction)
    #: how the facing direction is turned round (:meth:`BodyTracker._check_direction`):
    #: "ranges" (session 14) weighs both directions by how far the angles they
    #: give fall outside the joints' ranges of motion; "flexion" (sessions
    #: 7-13) turns when the mean knee / elbow flexion goes negative
    direction_rule: str = "ranges"
    direction_smoothing: float = 0.15  # "flexion": EMA weight of the mean knee/elbow flexion
    #: "flexion": flip when that mean is below minus this (deg); inf: never
    #: turn round, whatever the rule (the capture: one pass walks one way)
    direction_flip_deg: float = 6.0
    #: "ranges": angle -> (lo, hi) deg, its range of motion (the walker's
    #: conventions; the limb search's knee / elbow, shoulder and hip ranges,
    #: the torso's lean from 30 back to 95 forward)
    direction_ranges: tuple[tuple[str, float, float], ...] = (
        ("torso", -30.0, 95.0),
        ("hip_near", -30.0, 120.0),
        ("hip_far", -30.0, 120.0),
        ("knee_near", 0.0, 140.0),
        ("knee_far", 0.0, 140.0),
        ("shoulder_near", -60.0, 180.0),
        ("shoulder_far", -60.0, 180.0),
        ("elbow_near", 0.0, 140.0),
        ("elbow_far", 0.0, 140.0),
    )
    direction_range_slack: float = 5.0  # "ranges": deg outside a range counted as inside
    direction_vote_clip: float = 30.0  # "ranges": one angle's vote at most this (deg)
    direction_rate: float = 0.3  # "ranges": EMA weight of the frame's vote
    direction_votes: float = 20.0  # "ranges": turn round when that average exceeds this (deg)
    learn_unseen: bool = False
    borrow_appearance: bool = True  # a hidden point's colour from the other side's part
    #: (points, frames, gate) of the far side's light measured at its borrowed
    #: colours and put into them (``likelihood.FarShade``, session 16: the
    #: renderer draws far limbs 0.72 times as bright); None: not measured
    far_shade: tuple[int, int, float] | None = (60, 5, 1.0)
    #: after each step, search every limb's two angles widely and replace a
    #: limb the search fits better (:mod:`walker.body_tracking.refind`); None: off
    refind: RefindParams | None = field(default_factory=RefindParams)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.direction_rule not in ("ranges", "flexion"):
            raise ValueError(
                f"direction_rule must be 'ranges' or 'flexion', got {self.direction_rule!r}"
            )
        if self.n_samples < 2:
            raise ValueError("n_samples must be >= 2")


def depth_ranks(names: tuple[str, ...]) -> NDArray[np.int64]:
    """Depth rank per part (1 = furthest back) from ``walker.body.DRAW_ORDER``;
    a hand shares its forearm's rank."""
    order = {n: i + 1 for i, n in enumerate(DRAW_ORDER)}
    return np.array([order[n.replace("hand_", "forearm_")] for n in names], dtype=np.int64)


@dataclass
class BodyState:
    """The tracker's output for one frame.

    ``states`` (n, 6) affine states; ``quads`` (n, 4, 2) corners; ``ends``
    (n, 2, 2) each part's proximal and distal joint points; ``joints`` name
    -> (x, y); ``angles_deg`` the 12 sagittal angles (None where a part is
    not tracked); ``torso_centre`` (u, v); ``confidence`` in [0, 1] and per
    part; ``seconds`` spent on the frame.
    """

    frame: int
    states: NDArray[np.float64]
    quads: NDArray[np.float64]
    ends: NDArray[np.float64]
    joints: dict[str, NDArray[np.float64]]
    angles_deg: dict[str, float | None]
    torso_centre: NDArray[np.float64]
    confidence: float
    part_confidence: NDArray[np.float64]
    seconds: float = 0.0
    #: per part, the fraction of its inside points no nearer part covers at
    #: the estimates (1 where not computed)
    part_visible: NDArray[np.float64] | None = None

    def to_json(self, names: tuple[str, ...], t: float, scale: float = 1.0) -> dict[str, Any]:
        """The ``TRACK.jsonl`` record of this frame (see docs/body_tracking.md);
        points multiplied by ``scale`` (tracking on downscaled frames)."""

        def pt(p: ArrayLike2) -> list[float]:
            return [round(float(p[0]) * scale, 2), round(float(p[1]) * scale, 2)]

        return {
            "frame": self.frame,
            "t": round(float(t), 6),
            "parts": {
                n: {
                    "corners": [pt(c) for c in self.quads[i]],
                    "joints": [pt(self.ends[i, 0]), pt(self.ends[i, 1])],
                    "confidence": round(float(self.part_confidence[i]), 3),
                }
                for i, n in enumerate(names)
            },
            "joints": {k: pt(v) for k, v in self.joints.items()},
            "torso": pt(self.torso_centre),
            "angles_deg": {
                k: (None if v is None else round(float(v), 2)) for k, v in self.angles_deg.items()
            },
            "confidence": round(float(self.confidence), 3),
        }


class BodyTracker:
    """Full-body tracker on :mod:`svmap`.

    Parameters
    ----------
    params : TrackerParams
    rng : numpy.random.Generator
        Every random draw of the inference.

    Examples
    --------
    >>> tracker = BodyTracker(TrackerParams(), np.random.default_rng(0))  # doctest: +SKIP
    >>> tracker.initialize(frame0, joints, direction=1)                    # doctest: +SKIP
    >>> state = tracker.update(frame1)                                      # doctest: +SKIP
    """

    def __init__(self, params: TrackerParams | None = None, rng: np.random.Generator | None = None):
        self.params = params or TrackerParams()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.model: BodyModel | None = None
        self.cues: list[PartCue] = []
        self.network: MarkovNetwork | None = None
        self.engine: SVMAP | MFMC | MiCT | None = None
        self.frame_index = -1
        self.step_cpu_seconds = 0.0
        self.ranks = np.zeros(0, np.int64)
        self._ll0 = np.zeros(0)
        self._packed_cues: tuple[Any, ...] = ()
        self.far_shade: FarShade | None = None
        #: the fused annealer's kernel (``_kernels.anneal_body_ref`` for the twin)
        self.kernel = _kernels.anneal_body
        #: the limb search's grid kernel (``_kernels.chain_grid_best_ref``: the twin)
        self.grid_kernel = _kernels.chain_grid_best

    @property
    def names(self) -> tuple[str, ...]:
        assert self.model is not None
        return self.model.names

    # -- set-up -------------------------------------------------------------

    def initialize(
        self,
        frame: NDArray[np.uint8],
        joints: Mapping[str, ArrayLike2],
        direction: int = 1,
        body_height: float | None = None,
    ) -> BodyState:
        """Start on ``frame`` with the body at ``joints`` (name -> (x, y),
        :func:`walker.body_tracking.model.part_specs` names)."""
        prm = self.params
        model = BodyModel(joints, direction, body_height, prm.n_parts, prm.width_scale)
        self.model = model
        self.ranks = depth_ranks(model.names)
        self._back_to_front = [int(i) for i in np.argsort(self.ranks, kind="stable")]
        scale = model.body_height / prm.reference_height
        self._scale = scale
        feats = compute_features(frame, prm.likelihood)
        self.cues = [
            PartCue.from_template(t, prm.likelihood, int(r), dict(prm.cue_weights).get(t.name, 1.0))
            for t, r in zip(model.templates, self.ranks, strict=True)
        ]
        if prm.limb_scale_sigma is not None:
            for t, cue in zip(model.templates, self.cues, strict=True):
                if t.name != "torso":
                    cue.params[_kernels.P_INV_SCALE2] = 1.0 / prm.limb_scale_sigma**2
        states = model.states0
        self._set_depth(feats, states)
        for i, cue in enumerate(self.cues):
            cue.learn(states[i], feats, self._visible(i, cue, states, feats))
        shade = prm.far_shade
        self.far_shade = FarShade(prm.likelihood, *shade) if shade is not None else None
        for i, name in enumerate(model.names if prm.borrow_appearance else ()):
            # what one side hid, the other shows
            for a, b in (("_far", "_near"), ("_near", "_far")):
                if name.endswith(a) and name.replace(a, b) in model.index:
                    took = self.cues[i].borrow(self.cues[model.index[name.replace(a, b)]])
                    if self.far_shade is not None and a == "_far":
                        self.far_shade.add(i, self.cues[i], took)
        self._pack_cues()
        kinds = dict(prm.noise_rotation)
        self._rot = np.array(
            [
                kinds[n.rsplit("_", 1)[0] if n.endswith(("_near", "_far")) else n]
                for n in model.names
            ]
        )
        self._scale = scale
        self._boost = np.ones(len(model))
        self._parent = np.array(
            [-1 if s.parent is None else model.index[s.parent] for s in model.specs]
        )
        nodes = []
        for i, name in enumerate(model.names):
            nodes.append(Node(name, 6, self._callback(i), self._dynamics(i, states[i], states)))
        net = MarkovNetwork(nodes)
        for a, b, joint in model.edges:
            qa, qb = model.templates[a].joints[joint], model.templates[b].joints[joint]
            net.add_edge(
                a,
                b,
                GaussianJointPotential(
                    joint_map(qa),
                    np.zeros(2),
                    joint_map(qb),
                    np.zeros(2),
                    dict(prm.joint_sigmas).get(joint.split("_")[0], prm.joint_sigma) * scale,
                ),
            )
        self.network = net
        if prm.method == "svmap":
            t_max = [self._t_max(i, states[i], states) for i in range(len(model))]
            self.engine = SVMAP(
                net,
                self.rng,
                t_max,
                n_samples=prm.n_samples,
                steps=prm.steps,
                first_iterations=prm.first_iterations,
                later_iterations=prm.later_iterations,
                unconstrained_iterations=prm.unconstrained_iterations,
                carry=prm.carry,
                annealer=self._annealer(net) if prm.fused else None,
                fused_unconstrained=prm.fused,
            )
        elif prm.method == "mfmc":
            self.engine = MFMC(
                net, self.rng, n_samples=prm.n_samples, iterations=prm.mfmc_iterations
            )
        else:
            self.engine = MiCT(net, self.rng, n_samples=prm.n_samples)
        self.engine.initialize(list(states), [np.zeros(6) for _ in states])
        self._ll0 = np.array(
            [cue.log_likelihood(states[i][None], feats)[0] for i, cue in enumerate(self.cues)]
        )
        self.frame_index = 0
        #: the torso's running level of log phi (``RefindParams.torso_level_drop``)
        self._torso_level = float(self._ll0[model.index["torso"]])
        self._flexion = 0.0
        #: frames where the facing direction was turned round
        self.direction_flips: list[int] = []
        self._chains = limb_chains(model)
        #: far limbs (index into the chains) moving with their near partner
        #: (``RefindParams.couple_within``), and the estimates they move from
        self._coupled: dict[int, bool] = {}
        self._couple_age: dict[int, int] = {}  # frames since a coupling could start
        self._couple_prev = np.array(states, dtype=float, copy=True)
        lk = prm.likelihood
        #: each part's log phi when all of it is hidden (the search's floor)
        self._hidden = np.array(
            [
                c.params[0] * lk.occluded_edge - c.params[2] * lk.occluded_appearance
                for c in self.cues
            ]
        )
        #: limbs replaced by the search: (frame, upper part, log-likelihood gain)
        self.refound: list[tuple[int, str, float]] = []
        #: how many limb searches were made (``limb_searches``; the bench)
        self.search_stats: dict[str, int] = {}
        return self._state(states, self._ll0, 0.0)

    def _shaped(
        self,
        i: int,
        state: NDArray[np.float64],
        rot: float,
        log_scale: float,
        trans: float,
        iso: float,
        pivot: NDArray[np.float64] | None = None,
        rot_pivot: float = 0.0,
    ) -> NDArray[np.float64]:
        """(6, 6) covariance: rotation about the part's proximal joint (std
        ``rot`` rad), rigid rotation about ``pivot`` (its parent's proximal
        joint, std ``rot_pivot``: a limb swinging with its parent), uniform
        scale (``log_scale``), translation (``trans`` px) and an isotropic
        ``iso`` (fraction of the length) on the matrix."""
        assert self.model is not None
        a11, a12, a21, a22 = state[:4]
        r = np.array([-a21, -a22, a11, a12, 0.0, 0.0])  # d/dtheta of R(theta) M
        m = np.array([a11, a12, a21, a22, 0.0, 0.0])  # d/ds of (1 + s) M
        cov = rot**2 * np.outer(r, r) + log_scale**2 * np.outer(m, m)
        if pivot is not None and rot_pivot > 0:
            d = state[4:6] - pivot
            rp = r.copy()
            rp[4:6] = [-d[1], d[0]]  # d/dtheta of R (t - c) + c
            cov += rot_pivot**2 * np.outer(rp, rp)
        cov[:4, :4] += np.eye(4) * (iso * self.model.lengths[i]) ** 2
        cov[4:, 4:] += np.eye(2) * trans**2
        return cov

    def _pivot(
        self, i: int, states: NDArray[np.float64] | None
    ) -> tuple[NDArray[np.float64] | None, float]:
        p = int(self._parent[i])
        if p < 0 or states is None:
            return None, 0.0
        return states[p, 4:6], float(self._rot[p] * self._boost[i])

    def _dynamics(
        self, i: int, state: NDArray[np.float64], states: NDArray[np.float64] | None = None
    ) -> ConstantVelocity:
        cov = self._noise_cov(i, state, states)
        return ConstantVelocity(cov=cov, damping=self.params.damping)

    def _noise_cov(
        self, i: int, state: NDArray[np.float64], states: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        """Part i's process-noise covariance (6, 6) at ``state``."""
        prm = self.params
        pivot, rp = self._pivot(i, states)
        return self._shaped(
            i,
            state,
            self._rot[i] * self._boost[i],
            prm.noise_scale,
            prm.noise_translation * self._scale,
            prm.noise_matrix,
            pivot,
            prm.pivot_factor * rp,
        )

    def _t_max(
        self, i: int, state: NDArray[np.float64], states: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        prm = self.params
        pivot, rp = self._pivot(i, states)
        f = prm.t_max_rotation_factor
        return self._shaped(
            i,
            state,
            f * self._rot[i] * self._boost[i],
            np.sqrt(prm.t_max_scale),
            np.sqrt(prm.t_max_translation * self._scale),
            np.sqrt(prm.t_max_matrix),
            pivot,
            f * prm.pivot_factor * rp,
        )

    def _annealer(self, net: MarkovNetwork):
        """SV-MAP's annealing stage in one kernel call (``svmap.SVMAP(annealer=)``)."""
        from svmap.inference import AnnealingResult

        edges, forest = tuple(net.gaussian_edge_arrays()), net.forest_order()

        def anneal(problem, feats: Features) -> AnnealingResult:
            p = problem
            particles = p.particles
            if particles is None:
                particles = np.zeros((p.mu.shape[0], 0, p.mu.shape[1]))
            arrays = (
                p.mu, p.prior_centres, p.prior_log_w, p.prior_whiten, p.prior_log_norm,
                p.t_factor, p.t_diag, p.sweeps, p.draws, p.antithetic, particles,
                int(p.unconstrained_iterations),
            )  # fmt: skip
            image = (
                feats.grad, feats.colour, feats.depth,
                float(feats.origin[0]), float(feats.origin[1]),
            )  # fmt: skip
            out = self.kernel(arrays, edges, forest, self._packed(), image)
            mu, samples, log_w, updated, trace, particle_lw, final_ll = out
            return AnnealingResult(
                mu, samples, log_w, updated, trace,
                particle_lw if p.particles is not None else None, final_ll,
            )  # fmt: skip

        return anneal

    def _pack_cues(self) -> None:
        """Stack the parts' likelihood arrays once (``_kernels.anneal_body``'s
        layout) and make every cue's arrays views of their rows: what a cue
        learns or a frame sets in its parameters (its expected length) is in
        the stack at once, and :meth:`_packed` builds nothing per frame."""
        c = self.cues
        packed = (
            np.ascontiguousarray(np.stack([x.edge_q for x in c])),
            np.ascontiguousarray(np.stack([x.edge_t for x in c])),
            np.ascontiguousarray(np.stack([x.app_q for x in c])),
            np.ascontiguousarray(np.stack([x.app_ref for x in c])),
            np.ascontiguousarray(np.stack([x.app_w for x in c])),
            np.array([x.rank for x in c], dtype=np.int64),
            np.ascontiguousarray(np.stack([x.params for x in c])),
        )
        for i, x in enumerate(c):
            x.edge_q, x.edge_t, x.app_q = packed[0][i], packed[1][i], packed[2][i]
            x.app_ref, x.app_w, x.params = packed[3][i], packed[4][i], packed[6][i]
        self._packed_cues = packed

    def _packed(self) -> tuple[Any, ...]:
        """The parts' likelihood arrays stacked for ``_kernels.anneal_body``
        (:meth:`_pack_cues`)."""
        return self._packed_cues

    def _callback(self, i: int):
        def log_likelihood(x: NDArray[np.float64], feats: Features) -> NDArray[np.float64]:
            return self.cues[i].log_likelihood(x, feats)

        return log_likelihood

    # -- occlusion ------------------------------------------------------------

    def _set_depth(
        self, feats: Features, states: NDArray[np.float64], exclude: tuple[int, ...] = ()
    ) -> None:
        """Draw every part's quadrangle at ``states`` (but those in ``exclude``)
        with its depth rank, back to front, into ``feats.depth``."""
        assert self.model is not None
        depth = np.zeros(feats.shape, np.uint8)
        border = 2 * int(round(self.params.occlusion_border * self._scale)) + 1
        if self.params.occlusion:
            f = self.params.occluder_width
            if f is not None:  # the width column: the axis turned by 90 deg, times f
                states = np.array(states, dtype=float, copy=True)
                states[:, 1], states[:, 3] = -f * states[:, 2], f * states[:, 0]
            quads = self.model.quads(states) - np.asarray(feats.origin, float)
            finite = np.all(np.isfinite(quads), axis=(1, 2))
            pts = np.round(np.where(finite[:, None, None], quads, 0.0) * 16).astype(np.int32)
            for i in self._back_to_front:
                if i in exclude or not finite[i]:
                    continue
                rank = int(self.ranks[i])
                cv2.fillConvexPoly(depth, pts[i], rank, cv2.LINE_8, 4)
                if border > 0:  # the part's outline (its edges) is its own too
                    cv2.polylines(depth, [pts[i]], True, rank, border, cv2.LINE_8, 4)
        feats.depth = depth

    def _visible(
        self, i: int, cue: PartCue, states: NDArray[np.float64], feats: Features
    ) -> NDArray[np.bool_]:
        """Which inside points of part i no nearer part covers at ``states``."""
        p = cue.inside_points(states[i]) - np.asarray(feats.origin, float)
        xi = np.floor(p[:, 0] + 0.5).astype(int)
        yi = np.floor(p[:, 1] + 0.5).astype(int)
        h, w = feats.shape
        ok = (xi >= 0) & (yi >= 0) & (xi < w) & (yi < h)
        vis = np.zeros(len(p), bool)
        vis[ok] = feats.depth[yi[ok], xi[ok]] <= self.ranks[i]
        return vis

    # -- per frame ------------------------------------------------------------

    def predicted_states(self) -> NDArray[np.float64]:
        """Each part's estimate moved on by its damped velocity."""
        assert self.engine is not None
        d = self.params.damping
        return np.array(
            [b.estimate + d * (b.estimate - b.previous_estimate) for b in self.engine.beliefs]
        )

    def update(self, frame: NDArray[np.uint8]) -> BodyState:
        """Track one frame (H, W, 3) BGR uint8."""
        if self.engine is None or self.model is None:
            raise RuntimeError("call initialize() first")
        t0 = time.perf_counter()
        predicted = self.predicted_states()
        self._follow_torso_scale(predicted)
        feats = compute_features(frame, self.params.likelihood, self._roi(predicted))
        self._set_depth(feats, predicted)
        if self.params.hidden_boost != 0.0:
            # a part hidden behind others explores wider (nothing in the image holds it)
            self._boost = 1.0 + self.params.hidden_boost * np.array(
                [
                    1.0 - float(np.mean(self._visible(i, c, predicted, feats)))
                    for i, c in enumerate(self.cues)
                ]
            )
        # noise and annealing shaped along each part's rotation about its joint
        # (one batched Cholesky factorisation of the process noises)
        noise = np.linalg.cholesky(
            np.stack([self._noise_cov(i, predicted[i], predicted) for i in range(len(predicted))])
        )
        dynamics = [ConstantVelocity(factor=f, damping=self.params.damping) for f in noise]
        if isinstance(self.engine, SVMAP):
            self.engine.set_t_max_all(
                np.stack([self._t_max(i, predicted[i], predicted) for i in range(len(predicted))])
            )
        c0 = time.process_time()
        result = self.engine.step(feats, dynamics)
        #: CPU seconds of the last inference step alone (no feature maps)
        self.step_cpu_seconds = time.process_time() - c0
        states = np.array(result.estimates)
        ll = np.asarray(result.log_likelihoods, dtype=float).copy()
        if self.params.refind is not None:
            states = self._refind(states, feats, ll)
        self.frame_index += 1
        self._set_depth(feats, states)
        seen = [self._visible(i, cue, states, feats) for i, cue in enumerate(self.cues)]
        if self.far_shade is not None:
            self.far_shade.measure(states, feats, seen)
        if self.params.learn_unseen:  # colours of inside points first seen now
            for i, cue in enumerate(self.cues):
                if cue.learned_fraction < 1.0:
                    cue.learn(states[i], feats, seen[i])
        visible = np.array([float(np.mean(v)) for v in seen])
        self._check_direction(states, visible)
        out = self._state(states, ll, time.perf_counter() - t0)
        out.part_visible = visible
        return out

    def torso_scale(self, states: NDArray[np.float64]) -> float:
        """The torso's length at ``states`` over its first frame's."""
        assert self.model is not None
        i = self.model.index["torso"]
        x = states[i]
        return float(np.sqrt(np.hypot(x[0], x[2]) * np.hypot(x[1], x[3])) / self.model.lengths[i])

    def _follow_torso_scale(self, states: NDArray[np.float64]) -> None:
        """Every part's expected length (the scale term's) is its first-frame
        length times the torso's scale change at ``states``."""
        assert self.model is not None
        if self.params.limb_scale_sigma is None:
            return
        r = self.torso_scale(states)
        if not (np.isfinite(r) and r > 0):
            return
        for i, cue in enumerate(self.cues):
            if self.model.names[i] != "torso":
                cue.params[_kernels.P_LENGTH] = self.model.lengths[i] * r

    def _looks(self, i: int, states: NDArray[np.float64], feats: Features) -> NDArray[np.float64]:
        """Part i's appearance term (and shape term) at ``states``, minus that
        of a wholly hidden part: >= 0 where its colours match better than a
        hidden point's fixed cost."""
        return self._terms(i, states, feats)[1]

    def _terms(
        self, i: int, states: NDArray[np.float64], feats: Features
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(Part i's log phi, :meth:`_looks`) at ``states`` in one pass."""
        cue = self.cues[i]
        ll, app = cue.log_likelihood_looks(states, feats)
        return ll, app + cue.params[_kernels.P_W_APP] * self.params.likelihood.occluded_appearance

    def _move_beliefs(self, new, old, parts, feats: Features, ll) -> None:
        """Move the beliefs of ``parts`` onto their ``new`` estimates: particles
        shifted by the change, no velocity; ``ll`` updated."""
        assert self.engine is not None
        for i in parts:
            b = self.engine.beliefs[i]
            b.particles = b.particles + (new[i] - b.estimate)
            b.estimate = new[i].copy()
            b.previous_estimate = new[i].copy()
            ll[i] = self.cues[i].log_likelihood(new[i][None], feats)[0]

    def _refind(
        self, states: NDArray[np.float64], feats: Features, ll: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The limb search after the step (:func:`refind.refind_chain`), near
        limbs first; a replaced limb's beliefs are moved onto it (particles
        shifted by the change of estimate, no velocity). ``ll`` is updated."""
        assert self.model is not None and self.engine is not None
        prm = self.params.refind
        assert prm is not None
        if prm.torso_margin < np.inf and "torso" in self.model.index:
            i = self.model.index["torso"]
            self._set_depth(feats, states, (i,))
            level = self._torso_level
            if prm.torso_level_drop is not None:  # the running level goes on
                now = float(self.cues[i].log_likelihood(states[i][None], feats)[0])
                if np.isfinite(now):
                    a = prm.torso_level_rate
                    self._torso_level = (1.0 - a) * level + a * now
            keep: list[Any] | None = [] if prm.torso_refind_children > 0 else None
            new, gain = refind_torso(
                self.model,
                states,
                lambda k, x: self.cues[k].log_likelihood(x, feats),
                prm,
                self._scale,
                float(self._ll0[i]),
                level if prm.torso_level_drop is not None else None,
                self.search_stats,
                keep,
            )
            if new is None and keep:
                new, gain = self._torso_with_legs(states, feats, keep)
            if new is not None:
                self._move_beliefs(
                    new, states, np.flatnonzero(np.any(new != states, axis=1)), feats, ll
                )
                states = new
                self.refound.append((self.frame_index + 1, "torso", gain))
        # a far limb's partner: the near limb of its kind (searched before it)
        far = [self.model.names[c.upper].endswith("_far") for c in self._chains]
        near = {c.kind: c for c, f in zip(self._chains, far, strict=True) if not f}
        for k, (chain, is_far) in enumerate(zip(self._chains, far, strict=True)):
            partner = near.get(chain.kind) if is_far else None
            moved = (chain.upper, chain.lower, *chain.descendants)
            chain_prm = prm
            if partner is not None and self._coupled.get(k, False):
                states = self._couple(chain, partner, states, feats, ll)
                if not prm.couple_search:
                    continue
                chain_prm = replace(prm, margin=prm.couple_margin, angle_sigma=prm.couple_sigma)
            new, gain = self._chain_search(chain, states, feats, chain_prm, partner)
            if new is None:
                continue
            self._move_beliefs(new, states, moved, feats, ll)
            states = new
            self.refound.append((self.frame_index + 1, self.model.names[chain.upper], gain))
        if prm.couple_within is not None:
            self._update_coupling(states, far, near)
        return states

    def _couple(self, chain, partner, states, feats: Features, ll) -> NDArray[np.float64]:
        """A coupled far limb put where its partner's change of angles since
        the last frame takes it (:func:`refind.coupled_states`) when that
        scores at least the step's estimate less
        ``RefindParams.couple_tolerance``; its beliefs are moved there."""
        assert self.model is not None and self.params.refind is not None
        moved = (chain.upper, chain.lower, *chain.descendants)
        cand = coupled_states(self.model, chain, partner, states, self._couple_prev)
        self._set_depth(feats, states, moved)

        def total(st: NDArray[np.float64]) -> float:
            return sum(float(self.cues[i].log_likelihood(st[i][None], feats)[0]) for i in moved)

        if not total(cand) >= total(states) - self.params.refind.couple_tolerance:
            return states
        self._move_beliefs(cand, states, moved, feats, ll)
        self.search_stats["coupled"] = self.search_stats.get("coupled", 0) + 1
        return cand

    def _update_coupling(self, states: NDArray[np.float64], far: list[bool], near) -> None:
        """Which far limbs are coupled to their partner for the next frame
        (``RefindParams.couple_within``), and the estimates it starts from."""
        assert self.model is not None and self.params.refind is not None
        prm = self.params.refind
        assert prm.couple_within is not None
        sgn = self.model.direction
        raise_deg = 60.0 if prm.partner_raise is None else prm.partner_raise
        for k, (chain, is_far) in enumerate(zip(self._chains, far, strict=True)):
            partner = near.get(chain.kind) if is_far else None
            if partner is None:
                continue
            now, before = (
                float(np.degrees(hang_angles(self.model, st, (partner.upper,))[0]))
                for st in (states, self._couple_prev)
            )
            swing = abs((now - before + 180.0) % 360.0 - 180.0)
            start = abs(now) >= raise_deg and swing >= prm.couple_speed
            age = 0 if start else self._couple_age.get(k, prm.couple_hold) + 1
            within = is_coupled(states, chain, partner, sgn, prm.couple_within)
            held = self._coupled.get(k, False) and age <= prm.couple_hold
            self._coupled[k] = within and (start or held)
            self._couple_age[k] = age
        self._couple_prev = np.array(states, dtype=float, copy=True)

    def _chain_search(self, chain, states, feats: Features, prm: RefindParams, partner=None):
        """:func:`refind.refind_chain` of ``chain`` at ``states`` with a depth
        map of the other parts there: (new states or None, gain)."""
        assert self.model is not None
        self._set_depth(feats, states, (chain.upper, chain.lower, *chain.descendants))
        return refind_chain(
            self.model,
            chain,
            states,
            lambda i, x: self.cues[i].log_likelihood(x, feats),
            prm,
            self._hidden,
            lambda i, x: self._looks(i, x, feats),
            self._chain_lengths(chain),
            self._seen_reference(chain.lower),
            self.search_stats,
            lambda i, x: self._terms(i, x, feats),
            self._grid_search(self._packed(), feats, chain.kind == "arm"),
            partner,
        )

    def _torso_with_legs(
        self, states: NDArray[np.float64], feats: Features, keep: list[Any]
    ) -> tuple[NDArray[np.float64] | None, float]:
        """The torso's search's own best candidates (``keep``: gain of the
        torso's log phi, torso state, parts moved with it) scored again with
        both legs re-found from their new hips by the limb search's grid
        (forced: lost or not, any gain), against the estimate with its legs
        searched the same way; the head and arms count as moved. The best
        replaces the estimate (legs as found) when it wins by
        ``RefindParams.torso_margin``: (new states, gain) or (None, gain)."""
        assert self.model is not None
        prm = self.params.refind
        assert prm is not None
        m = self.model
        i = m.index["torso"]
        legs = [c for c in self._chains if c.kind == "leg" and c.parent == i]
        forced = replace(prm, only_lost=False, weak_drop=None, margin=-np.inf)

        def ll(k: int, st: NDArray[np.float64]) -> float:
            return float(self.cues[k].log_likelihood(st[k][None], feats)[0])

        def with_legs(st: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
            total = 0.0
            for c in legs:
                parts = (c.upper, c.lower, *c.descendants)
                self._set_depth(feats, st, parts)
                now = sum(ll(k, st) for k in parts)
                new, g = self._chain_search(c, st, feats, forced)
                if new is not None and g > 0:
                    st, now = new, now + g
                total += now
            return st, total

        base, base_legs = with_legs(states)
        self._set_depth(feats, states, (i,))
        others = [j for j, s in enumerate(m.specs) if s.parent == "torso"]
        others = [j for j in others if not any(j == c.upper for c in legs)]
        best: tuple[float, NDArray[np.float64] | None] = (-np.inf, None)
        for g_torso, cand, moved in keep:
            st = np.array(states, dtype=float, copy=True)
            st[i] = cand
            for j, x in moved.items():
                st[j] = x
            self._set_depth(feats, states, (i,))
            g = g_torso + sum(ll(j, st) - ll(j, states) for j in others)
            st, legs_now = with_legs(st)
            g += legs_now - base_legs
            if g > best[0]:
                best = (g, st)
        self.search_stats["torso_leg_searches"] = self.search_stats.get(
            "torso_leg_searches", 0
        ) + len(keep)
        if best[1] is None or not best[0] > prm.torso_margin:
            return None, best[0]
        del base
        return best[1], best[0]

    def _grid_search(self, packed: tuple[Any, ...], feats: Features, arm: bool):
        """The limb search's grid scored by ``_kernels.chain_grid_best`` on
        ``feats`` (its depth map as it is now) with the colour gate of
        :meth:`_looks` (``refind.GridSearch``)."""
        assert self.model is not None
        image = (feats.grad, feats.colour, feats.depth, float(feats.origin[0]),
                 float(feats.origin[1]))  # fmt: skip
        sgn, occ = float(self.model.direction), self.params.likelihood.occluded_appearance

        def grid(hang, bend, lengths, joint, angles, inv2, floor, parts, states):
            offset = float(self.cues[parts[1]].params[_kernels.P_W_APP]) * occ
            return self.grid_kernel(
                np.asarray(joint, float), np.ascontiguousarray(hang, dtype=float),
                np.ascontiguousarray(bend, dtype=float), np.asarray(lengths, float), sgn, arm,
                np.asarray(angles, float).reshape(-1, 2), float(inv2), float(floor), offset,
                np.array(parts, dtype=np.int64), np.ascontiguousarray(states, dtype=float),
                packed, image,
            )  # fmt: skip

        return grid

    def _seen_reference(self, i: int) -> float:
        """How well part i scores where it is well seen: the better of its
        first-frame log phi and that of the other side's part of its kind."""
        assert self.model is not None
        name = self.model.names[i]
        ref = float(self._ll0[i])
        for a, b in (("_far", "_near"), ("_near", "_far")):
            other = name.replace(a, b)
            if name.endswith(a) and other in self.model.index:
                ref = max(ref, float(self._ll0[self.model.index[other]]))
        return ref

    def _chain_lengths(self, chain) -> list[tuple[float, float]] | None:
        """The lengths the limb search gives a chain's parts: their expected
        lengths (first frame's times the torso's scale change) when limbs are
        held to them, and their first-frame lengths too when these differ by
        more than ``RefindParams.first_lengths``; else None (their estimates')."""
        if self.params.limb_scale_sigma is None:
            return None
        assert self.model is not None and self.params.refind is not None
        out = [
            (
                float(self.cues[chain.upper].params[_kernels.P_LENGTH]),
                float(self.cues[chain.lower].params[_kernels.P_LENGTH]),
            )
        ]
        tol = self.params.refind.first_lengths
        first = (float(self.model.lengths[chain.upper]), float(self.model.lengths[chain.lower]))
        if tol is not None and abs(out[0][0] / first[0] - 1.0) > tol:
            out.append(first)
        return out

    def _roi(self, states: NDArray[np.float64]) -> tuple[int, int, int, int] | None:
        """The region the likelihoods can look at: the parts' bounding box
        plus a margin (``roi_margin`` body heights); None for the whole frame."""
        assert self.model is not None
        if self.params.roi_margin is None:
            return None
        q = self.model.quads(states).reshape(-1, 2)
        if not np.all(np.isfinite(q)):
            return None
        m = self.params.roi_margin * self.model.body_height + 8.0
        lo, hi = q.min(axis=0) - m, q.max(axis=0) + m
        return int(lo[0]), int(lo[1]), int(np.ceil(hi[0])), int(np.ceil(hi[1]))

    def _check_direction(
        self, states: NDArray[np.float64], visible: NDArray[np.float64] | None = None
    ) -> None:
        """Turn the facing direction round when the body has turned.

        The parts' states are the same picture for either direction; the
        direction only signs the angles read from them (turning it round
        negates every angle). "ranges": each direction is weighed by how far
        its angles lie outside the joints' ranges of motion
        (``direction_ranges``, with ``direction_range_slack``): angle j's vote
        for turning round is ``pen_j(a) - pen_j(-a)`` (pen: the degrees outside
        the range), clipped to +-``direction_vote_clip`` and weighted by the
        least visible fraction of its parts (``visible``: the tracker's own
        depth map; a far arm hidden behind the torso has no say); the votes'
        sum, averaged over frames (``direction_rate``), turns the direction
        round when it exceeds ``direction_votes``. "flexion": knees and elbows
        bend one way only, so their mean angle, averaged over frames, goes
        negative when the direction is wrong.
        """
        assert self.model is not None
        prm = self.params
        if not np.isfinite(prm.direction_flip_deg):
            return
        ang = self.model.angles_deg(states)
        if prm.direction_rule == "ranges":
            vis = np.ones(len(self.model)) if visible is None else np.asarray(visible, float)
            vote = direction_vote(
                ang, prm.direction_ranges, self.model.index, vis,
                prm.direction_range_slack, prm.direction_vote_clip,
            )  # fmt: skip
            a = prm.direction_rate
            self._flexion = (1 - a) * self._flexion + a * vote
            if self._flexion > prm.direction_votes:
                self._turn_round()
            return
        flex = [ang[k] for k in ("knee_near", "knee_far", "elbow_near", "elbow_far")]
        vals = [v for v in flex if v is not None]
        if not vals:
            return
        a = prm.direction_smoothing
        self._flexion = (1 - a) * self._flexion + a * float(np.mean(vals))
        if self._flexion < -prm.direction_flip_deg:
            self._turn_round()

    def _turn_round(self) -> None:
        assert self.model is not None
        self.model.direction = -self.model.direction
        self._flexion = -self._flexion
        self.direction_flips.append(self.frame_index)

    def _state(
        self, states: NDArray[np.float64], ll: NDArray[np.float64], seconds: float
    ) -> BodyState:
        assert self.model is not None
        m = self.model
        joints = m.joint_points(states)
        # confidence: each part's log-likelihood against its first frame's
        w_e = self.params.likelihood.edge_weight
        part_conf = np.clip(np.exp(np.minimum(ll - self._ll0, 0.0) / (0.25 * w_e)), 0.0, 1.0)
        part_conf = np.where(np.isfinite(part_conf), part_conf, 0.0)
        torso = states[m.index["torso"]]
        centre = torso[4:6] + 0.45 * torso[[0, 2]]  # the walker's torso centre (hip + 0.135 H)
        return BodyState(
            self.frame_index,
            states.copy(),
            m.quads(states),
            m.part_ends(states),
            joints,
            m.angles_deg(states),
            centre,
            float(np.mean(part_conf)),
            part_conf,
            seconds,
        )

    def with_params(self, **changes: Any) -> TrackerParams:
        """A copy of the parameters with some changed (convenience for benches)."""
        return replace(self.params, **changes)

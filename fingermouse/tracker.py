"""The finger tracker: a 3-node Markov network of phalanges tracked by SV-MAP.

``FingerTracker.initialize(frame, points)`` learns the part widths, the skin
model and the edge scale from frame 0; ``update(frame, t)`` returns a
:class:`FingerState` per frame. The inference engine (SV-MAP, MFMC or MiCT)
comes from ``svmap`` and is chosen by name; nothing here does I/O.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Protocol

import cv2
import numpy as np

from fingermouse import _kernels, lone_bend, motion_blur
from fingermouse import likelihood as lk
from fingermouse.doubt import Question, check_overrides, inside_image
from fingermouse.geometry import JOINT_NAMES, key_is_down
from fingermouse.measure import YCrCbPatch, edge_scale, measure_widths, quad_mask
from fingermouse.model import (
    BASE_JOINT,
    END_JOINT,
    STATE_DIM,
    FingerModel,
    joint_map,
    points_array,
)
from fingermouse.noise import settings_for_start
from fingermouse.params import METHODS as METHODS  # (re-exported)
from fingermouse.params import TrackerParams as TrackerParams  # (re-exported)
from fingermouse.research import restart
from svmap.inference import MFMC, SVMAP, MiCT
from svmap.model import (
    ConstantVelocity,
    GaussianJointPotential,
    MarkovNetwork,
    MixtureDynamics,
    Node,
    RandomWalk,
)

#: the frame interval (s) the motion model's widths are set for (30 fps)
REFERENCE_DT = 1.0 / 30.0


class FingerDetection(Protocol):
    """What a detector returns: joint points, flexion side and a score in [0, 1]."""

    points: np.ndarray
    flex_sign: int
    score: float


#: ``detector(frame) -> FingerDetection | None``
Detector = Callable[[np.ndarray], "FingerDetection | None"]


@dataclass(frozen=True)
class FingerState:
    """One frame's result: the fields of the ``track`` JSONL and the bus event."""

    frame: int
    t: float
    points: np.ndarray  # (4, 2) mcp, pip, dip, tip
    theta1_deg: float
    theta2_deg: float
    key: str
    confidence: float

    def to_json(self) -> dict[str, Any]:
        """The JSONL/bus fields; a point or angle not known yet (no finger found
        so far) is ``null``."""

        def num(v: float, nd: int) -> float | None:
            v = float(v)
            return round(v, nd) if math.isfinite(v) else None

        out: dict[str, Any] = {"frame": self.frame, "t": round(self.t, 6)}
        # (plain floats: NumPy's scalar isfinite costs a microsecond a call)
        points = np.asarray(self.points, dtype=float).tolist()
        for name, (x, y) in zip(JOINT_NAMES, points, strict=True):
            finite = math.isfinite(x) and math.isfinite(y)
            out[name] = [round(x, 3), round(y, 3)] if finite else None
        out.update(
            theta1_deg=num(self.theta1_deg, 3),
            theta2_deg=num(self.theta2_deg, 3),
            key=self.key,
            confidence=round(self.confidence, 4),
        )
        return out

    @classmethod
    def not_found(cls, frame: int, t: float) -> FingerState:
        """The state of a frame before the finger has been found at all."""
        nan = float("nan")
        return cls(frame, t, np.full((4, 2), nan), nan, nan, "up", 0.0)

    @property
    def cursor(self) -> np.ndarray:
        """The cursor point: the PIP joint, (x, y) pixels."""
        return self.points[1]


class FingerTracker:
    """Track one index finger seen from the side.

    Parameters
    ----------
    params : TrackerParams
    rng : numpy.random.Generator, optional
        Defaults to ``default_rng(params.seed)``.
    detector : callable, optional
        ``detector(frame) -> detection | None`` (e.g. ``fingermouse.autoinit``);
        when set, it re-finds the finger after the tracker has lost it.
    """

    def __init__(
        self,
        params: TrackerParams | None = None,
        rng: np.random.Generator | None = None,
        detector: Detector | None = None,
    ) -> None:
        #: ``params`` as given; each (re)start tracks with them adjusted to its frame's noise
        self.params = self.given_params = params or TrackerParams()
        #: finds the finger in a frame by itself; used to re-find it after loss
        self.detector = detector
        self.lost = False
        self._low_frames = 0
        #: the frame of the last start from a detection (``start_checks``)
        self._detected_at: int | None = None
        self._start_score: float | None = None
        #: whether the key may go down: not until a (re)started or recovered
        #: track has shown the finger straight with confidence (_gate_key)
        self._key_armed = False
        #: the key as last reported (a press begins only on a confident frame)
        self._reported_key = "up"
        #: the last frame interval (s): the next one's process noise and
        #: annealing widths scale with it (kept across restarts)
        self._frame_dt = REFERENCE_DT
        self._doubt_frames = 0
        self._checked = -(10**9)
        self._checked_t = -math.inf
        self._pending: tuple | None = None
        self._question: Question | None = None
        #: a doubt check given up on while its detector call still runs
        self._dropped: Question | None = None
        self._lost_gray: np.ndarray | None = None
        self._last_pose: tuple[list[np.ndarray], np.ndarray, float, float] | None = None
        if self.params.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.params.method!r}")
        self.rng = rng if rng is not None else np.random.default_rng(self.params.seed)
        self.model: FingerModel | None = None
        self.engine: SVMAP | MFMC | MiCT | None = None
        self._frame_index = -1
        self.image_shape: tuple[int, int] | None = None
        self.colourless = False  # no colour in the frames: the skin model learns luminance

    # -- set-up -------------------------------------------------------------

    @property
    def frame_index(self) -> int:
        """The index of the last frame tracked (set by :meth:`initialize`,
        counted on by :meth:`update`); -1 before the first."""
        return self._frame_index

    def initialize(
        self,
        frame: np.ndarray,
        points: Mapping[str, Sequence[float]],
        flex_sign: int | None = None,
        *,
        frame_index: int = 0,
        t: float = 0.0,
        key_armed: bool = True,
    ) -> FingerState:
        """Learn the model from a first frame and its joint points; returns its state.

        ``frame_index`` and ``t`` (s) are that frame's index in its stream and
        its time (a finger found only at frame 40 starts there); the next
        :meth:`update` is frame ``frame_index + 1``. They only label the states.

        ``key_armed``: a key-down may be reported from this frame on. True for
        a pose the caller gives (INIT.json, the truth); a start from a
        detection passes False, and the key then stays up until the finger
        has been seen straight (:meth:`_gate_key`), as after a re-find.

        When ``points`` are a start the detector has just confirmed from an
        agreeing detection on the frame before (``detector.take_start``,
        :class:`fingermouse.hand_detector.StableFinder`), the model is learned
        there, on that earlier frame and detection, and this frame is tracked:
        the state returned is this frame's tracked one.
        """
        take = getattr(self.detector, "take_start", None)
        earlier = take(points_array(points)) if take is not None else None
        if earlier is not None:
            before, found = earlier
            pose = (  # (rounded as every start from a detection is)
                found.to_init()
                if hasattr(found, "to_init")
                else dict(zip(JOINT_NAMES, np.asarray(found.points, float), strict=True))
                | {"flex_sign": found.flex_sign}
            )
            self._learn(
                before,
                pose,
                pose.get("flex_sign"),
                frame_index - 1,
                t - 1.0 / 30.0,  # (a label only: nothing is output for that frame)
                key_armed,
            )
            return self.update(frame, t)
        return self._learn(frame, points, flex_sign, frame_index, t, key_armed)

    def _learn(
        self,
        frame: np.ndarray,
        points: Mapping[str, Sequence[float]],
        flex_sign: int | None,
        frame_index: int,
        t: float,
        key_armed: bool = False,
    ) -> FingerState:
        frame = _check_frame(frame)
        self.params = settings_for_start(self, frame)  # (the given ones, for its noise)
        p = points_array(points)
        self._drop_question()
        self.image_shape = frame.shape[:2]
        length = float(np.linalg.norm(p[1] - p[0]))
        widths = measure_widths(frame, p)
        model = FingerModel.from_points(dict(zip(JOINT_NAMES, p, strict=True)), widths, flex_sign)
        self.model = model
        self._dip_band = lk.dip_band_prm(self.params.likelihood, model.flex_sign)
        self._part_lengths = np.array([part.length for part in model.parts])
        states = model.states_from_points(dict(zip(JOINT_NAMES, p, strict=True)))
        self.sample_points = [
            lk.PartSamplePoints.for_part(part, is_tip=(i == 2))
            for i, part in enumerate(model.parts)
        ]
        # skin model from the pixels inside the quadrangles
        mask = quad_mask(frame.shape[:2], model.quads(states), shrink=0.8)
        self.colourless = lk.is_colourless(frame)
        ycrcb = lk.to_ycrcb(frame, self.colourless)
        self.skin = lk.SkinModel.fit(ycrcb[mask > 0][:, 1:3])
        self.finger_length = length
        #: common scale of all parts relative to frame 0; the shape prior keeps
        #: each part's scale near it, so parts cannot trade length along the axis
        self.hand_scale = 1.0
        self._scale_velocity = 0.0
        roi = lk.roi_around(p, self.params.likelihood.roi_margin * length, self.image_shape)
        feats = lk.compute_features(frame, roi, self.skin, self.colourless)
        self.g_half = edge_scale(feats, states, self.sample_points)
        self.app_ref = [
            lk.appearance_reference(
                feats.lum, states[i], self.sample_points[i].app_q, feats.x0, feats.y0
            )
            for i in range(3)
        ]
        #: the templates a frame is scored with: these, or blurred by the motion
        self._sharp = self._look = motion_blur.Look.sharp(
            self.sample_points, self.app_ref, self.g_half
        )
        self._blur_source = motion_blur.Source(
            feats.lum.copy(), feats.x0, feats.y0, np.array(states)
        )
        self.engine = self._make_engine()
        self._lk = self._lk_args()
        self._good_states = list(states)
        self._confident_frames = 0
        self._pending = None  # nothing left from a frame before this one
        self._lost_gray = None  # no frame of a loss before this start
        self._last_t: float | None = None
        self.prev_gray: tuple[tuple[int, int, int, int], np.ndarray] | None = (
            self._flow_crop(frame, states) if self.params.flow.enabled else None
        )
        self.engine.initialize(states, [self._initial_spread(part.length) for part in model.parts])
        self._prepare_next()
        self.ref_score = np.array([self._score(i, states[i], feats) for i in range(3)])
        self._frame_index = int(frame_index)
        self.lost = False
        self._low_frames = 0
        self._key_armed = key_armed
        self._reported_key = "up"
        self._doubt_frames = 0
        #: the frame of a start from a detection (``start_checks``), else None
        self._detected_at = None if key_armed else int(frame_index)
        #: the re-find's detection score (``_restart``; None: another start)
        self._start_score: float | None = None
        return self._gate_key(self._state(states, float(t), 1.0))

    def _initial_spread(self, length: float) -> np.ndarray:
        return np.array([0.01 * length] * 4 + [0.5, 0.5])

    def _make_engine(self) -> SVMAP | MFMC | MiCT:
        prm, model = self.params, self.model
        assert model is not None
        states = model.states_from_points(
            dict(zip(JOINT_NAMES, model.joint_points_from_lengths(), strict=True))
        )
        factors = self._noise_factors(np.array(states))
        nodes = [
            Node(part.name, STATE_DIM, self._likelihood_callback(i), self._dynamics(factors[i]))
            for i, part in enumerate(model.parts)
        ]
        net = MarkovNetwork(nodes)
        for i in range(2):
            net.add_edge(
                i,
                i + 1,
                GaussianJointPotential(
                    joint_map(END_JOINT),
                    np.zeros(2),
                    joint_map(BASE_JOINT),
                    np.zeros(2),
                    prm.engine.potential_sigma,
                ),
            )
        if prm.method == "svmap":
            t_max = [
                np.array(
                    [(prm.engine.t_max_matrix_fraction * p.length) ** 2] * 4
                    + [prm.engine.t_max_translation] * 2
                )
                for p in model.parts
            ]
            return SVMAP(
                net,
                self.rng,
                t_max=t_max,
                n_samples=prm.n_samples,
                steps=prm.engine.steps,
                first_iterations=prm.engine.first_sweeps,
                later_iterations=prm.engine.later_sweeps,
                unconstrained_iterations=prm.engine.unconstrained_sweeps,
                carry=prm.engine.carry,
                annealer=self._fused_annealer(net) if prm.engine.fused else None,
                fused_unconstrained=prm.engine.fused,
            )
        if prm.method == "mfmc":
            return MFMC(net, self.rng, n_samples=prm.n_samples)
        return MiCT(net, self.rng, n_samples=prm.n_samples)

    def _t_max(self, states: np.ndarray) -> np.ndarray:
        """(n, 6, 6) annealing shapes of the parts at ``states`` (n, 6): rotation
        about each part's base, scale, translation and a little shape jitter."""
        prm = self.params
        r = self._dt_ratio(prm.engine.t_max_dt_exponent)
        return _kernels.shaped_covs(
            states,
            np.asarray(prm.engine.t_max_rotation) * r,
            prm.engine.t_max_log_scale * r,
            prm.engine.t_max_shape_fraction,
            np.full(len(states), prm.engine.t_max_translation * r * r),
        )

    def _dt_ratio(self, exponent: float | None = None) -> float:
        """How much wider than at 30 fps the next frame's motion may be: the
        last frame interval over :data:`REFERENCE_DT`, to the power
        ``noise_dt_exponent`` (or ``exponent``; 1 at 30 fps or with exponent 0)."""
        e = self.params.dynamics.noise_dt_exponent if exponent is None else exponent
        if e == 0:
            return 1.0
        return float((self._frame_dt / REFERENCE_DT) ** e)

    def _noise_factors(self, states: np.ndarray) -> np.ndarray:
        """(n, 6, 6) Cholesky factors of the process noise at ``states`` (n, 6),
        shaped like finger motion: rotation about each part's base joint,
        scale, translation (the base of a part also moves when its parents
        rotate), and a little shape jitter."""
        assert self.model is not None
        prm = self.params
        lengths = self._part_lengths
        r = self._dt_ratio()
        rotation = np.asarray(prm.dynamics.sigma_rotation) * r
        # a part's base moves with every parent's rotation
        parents_var = np.concatenate([[0.0], np.cumsum((lengths * rotation) ** 2)[:-1]])
        covs = _kernels.shaped_covs(
            states, rotation, prm.dynamics.sigma_log_scale * r, prm.dynamics.sigma_shape,
            (prm.dynamics.sigma_translation * r) ** 2 + parents_var,
        )  # fmt: skip
        return np.linalg.cholesky(covs)

    def _bend_offsets(self, t: float) -> list[np.ndarray | None]:
        """Per-part state change if the finger bends from its last estimate at
        ``bend_speed_deg_s`` until ``t``: flexion when the key is up, extension
        when it is down; the middle part turns about the PIP joint, the distal
        part about the DIP joint, which the middle part's turn carries along."""
        assert self.engine is not None and self.model is not None
        states = [b.estimate for b in self.engine.beliefs]
        joints, t1, t2 = self._pose(states)
        dt = min(max(t - self._last_t, 1e-3), 0.1) if self._last_t is not None else 1 / 30
        extend = -1.0 if key_is_down(t1, t2) else 1.0
        d1, d2 = (
            np.radians(v) * dt * extend * self.model.flex_sign
            for v in self.params.dynamics.bend_speed_deg_s
        )

        def rot(phi: float) -> np.ndarray:
            c, s_ = math.cos(phi), math.sin(phi)
            return np.array([[c, -s_], [s_, c]])

        pip = joints[1]
        mid, dist = states[1].copy(), states[2].copy()
        mid[:4] = (rot(d2) @ states[1][:4].reshape(2, 2)).ravel()
        dist[:4] = (rot(d1 + d2) @ states[2][:4].reshape(2, 2)).ravel()
        dist[4:] = pip + rot(d2) @ (states[2][4:] - pip)
        return [None, mid - states[1], dist - states[2]]

    def _dynamics(
        self, factor: np.ndarray, offset: np.ndarray | None = None, bend: np.ndarray | None = None
    ) -> ConstantVelocity | MixtureDynamics:
        """A part's motion model with process-noise factor ``factor``
        (:meth:`_noise_factors`): the mean moves by the last estimated velocity,
        mixed with the measured image motion ``offset`` (when there is one)
        and the ``bend`` hypothesis (``bend_prediction``; None: no motion for
        this part)."""
        prm = self.params
        velocity = ConstantVelocity(factor=factor, damping=prm.dynamics.velocity_damping)
        # any predictor can be the right one: flow fails on textureless or
        # blurred parts, constant velocity at sudden starts and stops, and the
        # bend hypothesis covers the fast start of a press or release
        components: list[RandomWalk | ConstantVelocity] = [velocity]
        shares = [prm.dynamics.prediction_shares[1]]
        if offset is not None:
            components.insert(0, RandomWalk.like(velocity, offset))
            shares.insert(0, prm.dynamics.prediction_shares[0])
        if prm.dynamics.bend_prediction:
            step = np.zeros(STATE_DIM) if bend is None else bend
            components.append(RandomWalk.like(velocity, step))
            shares.append(prm.dynamics.prediction_shares[2])
        if len(components) == 1:
            return velocity
        return MixtureDynamics(components, shares=shares)

    def _likelihood_callback(self, i: int):
        def log_likelihood(
            samples: np.ndarray, feats: lk.Features, limits: lk.JointLimits | None = None
        ) -> np.ndarray:
            assert self.model is not None
            limits = self._limits if limits is None else limits
            return lk.part_log_likelihood(
                samples,
                self._look.points[i],
                self._look.app_ref[i],
                feats,
                self._look.g_half[i],
                self.model.parts[i].length * self._prior_scale(),
                self.params.likelihood,
                limits.part(i),
            )

        return log_likelihood

    def _fused_annealer(self, net: MarkovNetwork):
        """SV-MAP's annealing stage in one kernel call (``svmap.SVMAP(annealer=)``)."""
        arrays = (net.gaussian_edge_arrays(), net.forest_order())

        def anneal(problem, feats: lk.Features):
            assert self.model is not None
            lengths = self._part_lengths * self._prior_scale()
            look = self._look
            return lk.anneal_parts(
                problem, feats, look.packed, arrays, look.packed_g_half, lengths,
                self.params.likelihood,
                limits=self._limits,
                dip_band=self._dip_band,
            )  # fmt: skip

        return anneal

    def _score(
        self, i: int, state: np.ndarray, feats: lk.Features, limits: lk.JointLimits | None = None
    ) -> float:
        return float(self._likelihood_callback(i)(state[None, :], feats, limits)[0])

    # -- per frame ------------------------------------------------------------

    def update(self, frame: np.ndarray, t: float | None = None) -> FingerState:
        """Track one frame (H, W, 3) BGR uint8; ``t`` in seconds (default: frame / 30).

        While the finger is lost and a detector is set, each frame is searched
        for the finger instead, and tracking restarts where it is found.
        """
        if self.engine is None or self.model is None:
            raise RuntimeError("call initialize() first")
        frame = _check_frame(frame, self.image_shape)
        self.settle()
        self._frame_index += 1
        t = self.frame_index / 30.0 if t is None else float(t)
        if self.lost and self.detector is not None:
            self._drop_question()  # (the detector answers one call at a time)
            found = self.detector(frame)
            gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            if not self._usable(found):
                self._lost_gray = gray  # to measure the motion of a finger found next
                last, t1, t2 = self._pose(self.states)
                return FingerState(self.frame_index, t, last.copy(), t1, t2, "up", 0.0)
            before, self._lost_gray = self._lost_gray, None
            state = self._restart(frame, found, t)
            if before is not None:
                self._start_moving(before, gray)
            return state
        state = lone_bend.check(self, self._track(frame, t))
        if state.confidence < self.params.recovery.research_confidence:
            state = self._research(frame, state)
        self._low_frames = (
            self._low_frames + 1 if state.confidence < self.params.recovery.lost_confidence else 0
        )
        self.lost = self._low_frames >= self.params.recovery.lost_frames
        if self.detector is not None and not self.lost:
            state = self._check_against_detector(frame, state)
        return self._gate_key(state)

    def _research(self, frame: np.ndarray, state: FingerState) -> FingerState:
        """Search a low-confidence frame again (:func:`fingermouse.research.restart`)."""
        return restart(self, frame, state)

    def _gate_key(self, state: FingerState) -> FingerState:
        """The key as reported: up while the finger is lost, and after a loss
        or a start from a detection (a re-find, ``initialize(key_armed=False)``)
        until the track has shown the finger straight (key up) with confidence
        ``key_arm_confidence``: a detection can be made on a bent finger, or
        land on one wrongly, and a track that was lost on a bent finger may
        come back on the background; a key-down then would be a click nobody
        made."""
        if not self.params.recovery.key_gate:
            return state
        if self.lost:
            self._key_armed = False
        elif not self._key_armed:
            self._key_armed = (  # (not by a detection's own pose: its start frame)
                state.key == "up" and state.confidence >= self.params.recovery.key_arm_confidence
                and state.frame != self._detected_at
            )  # fmt: skip
        # a press begins only on a confident frame (``press_confidence``): a
        # finger fading out (the hand leaving) bends in the model before the
        # loss is declared, and that down and the loss's up would be a click
        starts_low = (
            self._reported_key == "up" and state.confidence < self.params.recovery.press_confidence
        )
        if state.key == "down" and self._reported_key == "up" and self.params.recovery.press_inside:
            starts_low = starts_low or not inside_image(state.points, self.image_shape)
        if state.key == "down" and (not self._key_armed or starts_low or self._backward(state)):
            state = replace(state, key="up")
        self._reported_key = state.key
        return state

    def _backward(self, state: FingerState) -> bool:
        """Whether ``state``'s key reads down only because a joint is bent
        backwards, against the flexion side (``key_flexion_only``): Eq. 14
        with the backward bends counted as straight reads up. No finger
        presses by bending backwards; a track on something else does: the
        background after the hand left (desk_0008 of the scene families: PIP
        -33 to -81 deg on the empty desk), a wrong start (camera_0004: PIP
        -114 deg; camera_0018: DIP -40 deg at confidence 0.8). A backward DIP
        with the PIP bent forward stays a press: in a fast press the track
        often leaves the distal part behind (DIP -40, PIP +55 deg)."""
        t1, t2 = state.theta1_deg, state.theta2_deg
        if not self.params.recovery.key_flexion_only or min(t1, t2) >= 0.0:
            return False
        return not key_is_down(max(t1, 0.0), max(t2, 0.0))

    def _check_against_detector(self, frame: np.ndarray, state: FingerState) -> FingerState:
        """A finger tracked with middling confidence for a while may be partly
        wrong (a part left behind by a fast move) without counting as lost:
        then ask the detector, and restart where it finds the finger when it
        disagrees with the track (:meth:`_judge`). The detector runs on a
        thread (``fingermouse.doubt``) and is answered ``doubt_delay_s``
        later, unless that is 0."""
        prm = self.params
        self._doubt_frames = (
            self._doubt_frames + 1 if state.confidence < prm.recovery.doubt_confidence else 0
        )
        question = self._question
        if question is not None:
            due = question.t + prm.recovery.doubt_delay_s - 1e-9
            patience = prm.recovery.doubt_patience_s
            if state.t < due or (patience > 0 and not question.done()):
                if state.t >= due + patience:  # too slow: go on without it
                    self._question, self._dropped = None, question
                    return state
                question.keep(frame, state.t)
                return state
            self._question = None
            return self._judge(frame, state, question.answer(), question)
        # a start from a detection is checked on fixed frames after it, however
        # confident the track (a wrong start tracks itself confidently)
        since = None if self._detected_at is None else self.frame_index - self._detected_at
        start_check = since in prm.recovery.start_checks
        if (self._dropped is not None and not self._dropped.done()) or (
            not start_check
            and (
                self._doubt_frames < prm.recovery.doubt_frames
                or self.frame_index - self._checked < prm.recovery.doubt_every
                or state.t - self._checked_t < prm.recovery.doubt_every_s - 1e-9
            )
        ):
            return state
        self._dropped = None
        if not start_check:  # (a start check leaves the doubt checks' schedule as it is)
            self._checked, self._checked_t = self.frame_index, state.t
        assert self.detector is not None
        if prm.recovery.doubt_delay_s > 0:
            self._question = Question(
                self.detector, frame, self.frame_index, state.t, state.points, self.states
            )
            return state
        return self._judge(frame, state, self.detector(frame), None)

    def _judge(
        self, frame: np.ndarray, state: FingerState, found: Any, question: Question | None
    ) -> FingerState:
        """Restart from ``found`` (the detector's answer on ``question``'s
        frame, or on ``frame`` when None) when it disagrees with the track
        there: a learned detection (MediaPipe's landmarks, with a ``hand``)
        whose PIP or tip is ``doubt_distance`` proximal lengths off, as it is;
        another one whose tip is that far off, only if it explains the image
        better than the track. An answer from an earlier frame restarts it on
        the frame it was made on, and the frames since are tracked again."""
        tracked = state.points if question is None else question.tracked
        if getattr(found, "still_at", None) and found.still_at(tracked, self.finger_length, self):
            self.lost = True  # nothing found, nothing moved at the track (fingermouse.finder_watch)
        if not self._usable(found):
            return state
        prm = self.params
        points = np.asarray(found.points, float)
        far = prm.recovery.doubt_distance * self.finger_length
        off = np.linalg.norm(points[[1, 3]] - tracked[[1, 3]], axis=1)
        if prm.recovery.trust_learned and getattr(found, "hand", None) is not None:
            # MediaPipe's landmarks on a real hand: right on 0.96-0.97 of the
            # real desk clips' frames, where the track drifts in fast moves
            # and its own likelihood prefers the drifted pose
            if off.max() < far:
                return state  # it agrees with the track
        else:
            if off[1] < far:
                return state  # it agrees with the track
            at, states = (frame, self.states) if question is None else (
                question.frame, question.states
            )  # fmt: skip
            if not check_overrides(self, found, off, question) and not self._explains_better(
                at, points, states
            ):
                return state  # a worse pose (a blurred frame, a distractor): keep the track
        if question is None:
            return self._restart(frame, found, state.t)
        # restart on the asked frame, then track the frames since up to this one
        joints = dict(zip(JOINT_NAMES, np.asarray(found.points, float), strict=True))
        self._learn(question.frame, joints, found.flex_sign, question.frame_index, question.t)
        for kept, t in question.kept:
            self.update(kept, t)
        return self.update(frame, state.t)

    def _drop_question(self) -> None:
        """Forget an unanswered doubt check (waiting for its detector call)."""
        question, self._question = self._question, None
        if question is not None:
            question.answer()

    def _explains_better(
        self, frame: np.ndarray, points: np.ndarray, tracked: Sequence[np.ndarray]
    ) -> bool:
        """Whether a finger at the joint points ``points`` scores higher under
        the current model (likelihood and shape prior, summed over parts) than
        the tracked finger (part states ``tracked``), on features of ``frame``
        around both."""
        assert self.model is not None and self.image_shape is not None
        detected = self.model.states_from_points(dict(zip(JOINT_NAMES, points, strict=True)))
        around = np.concatenate([points, self.model.joint_points(tracked)])
        roi = lk.roi_around(around, 0.3 * self.finger_length, self.image_shape)
        feats = lk.compute_features(frame, roi, self.skin, self.colourless)

        lp = self.params.likelihood

        def score(states: Sequence[np.ndarray]) -> float:
            # (the joint limits about the pose's own parts)
            limits = lk.JointLimits.of_states(
                np.array(states), self.model.flex_sign, lp.joint_limits_deg,
                lp.joint_limit_sigma_deg, lp.joint_limit_first,
            )  # fmt: skip
            return sum(self._score(i, s, feats, limits) for i, s in enumerate(states))

        return score(detected) > score(tracked)

    def _usable(self, found: FingerDetection | None) -> bool:
        """A detection to restart from: scored ``refind_score`` or more, and
        the whole finger inside the image, ``refind_margin`` proximal lengths
        from the border (a model learned from a finger cut off at the border,
        as it comes back in, has the wrong widths and appearance)."""
        if found is None or found.score < self.params.recovery.refind_score:
            return False
        assert self.image_shape is not None
        p = np.asarray(found.points, float)
        margin = self.params.recovery.refind_margin * float(np.linalg.norm(p[1] - p[0]))
        h, w = self.image_shape
        return bool(
            np.all(p >= margin) and np.all(p[:, 0] <= w - 1 - margin)
            and np.all(p[:, 1] <= h - 1 - margin)
        )  # fmt: skip

    def _start_moving(self, before: np.ndarray, gray: np.ndarray) -> None:
        """Give a finger found again after a loss the velocity it comes in
        with: the image motion of its joints from the frame before (grey
        ``before``) to this one (``gray``), by Lucas-Kanade from here back
        (a finger re-entering the image moves tens of pixels a frame, and
        constant velocity would otherwise predict it standing still)."""
        assert self.engine is not None and self.model is not None
        now = self.model.joint_points(self.states).astype(np.float32)[:, None, :]
        back, status, _ = cv2.calcOpticalFlowPyrLK(gray, before, now, None, **self._lk)
        good = status[:, 0] == 1
        if good.sum() < 2:
            return
        moved = (now - back)[:, 0, :].astype(float)  # (4, 2) joints, this frame minus the last
        # a joint that was still outside the image moves with the others
        moved[~good] = _median_rows(moved[good])
        steps = _similarity_step(moved[:3], moved[1:] - moved[:3])
        for b, step in zip(self.engine.beliefs, steps, strict=True):
            b.previous_estimate = b.estimate - step
        self._prepare_next()

    def _restart(self, frame: np.ndarray, found: FingerDetection, t: float) -> FingerState:
        """Initialise again on ``frame`` at a detection, keeping the frame count."""
        points = dict(zip(JOINT_NAMES, np.asarray(found.points, float), strict=True))
        state = self.initialize(
            frame, points, found.flex_sign, frame_index=self.frame_index, t=t, key_armed=False
        )
        self._start_score = float(found.score)  # (after initialize, which forgets it)
        return replace(state, confidence=float(found.score))

    def _prepare_next(self) -> None:
        """What the next frame's tracking needs from the estimates alone: the
        ROI around the predicted finger, the parts' process-noise factors and
        SV-MAP's annealing shapes (made by :meth:`settle` and
        :meth:`initialize`, so that they are off the way from frame to result)."""
        assert self.engine is not None and self.model is not None
        estimates = np.array([b.estimate for b in self.engine.beliefs])
        lp = self.params.likelihood
        # the joint limits about the neighbours' predicted axes (this frame's
        # estimate moved on by its velocity)
        previous = np.array([b.previous_estimate for b in self.engine.beliefs])
        self._limits = lk.JointLimits.of_states(
            2 * estimates - previous, self.model.flex_sign, lp.joint_limits_deg,
            lp.joint_limit_sigma_deg, lp.joint_limit_first,
        )  # fmt: skip
        assert self.image_shape is not None
        # the predicted finger: the estimates moved on by their velocity
        margin = self.params.likelihood.roi_margin * self.finger_length
        self._next_roi = _kernels.ends_roi(estimates, previous, True, margin, *self.image_shape)
        self._next_noise = self._noise_factors(estimates)
        if self.params.engine.structured_t_max and isinstance(self.engine, SVMAP):
            self.engine.set_t_max_all(self._t_max(estimates))
        self._look = motion_blur.look_for(
            self._sharp, self.g_half, self._blur_source, estimates, estimates - previous,
            lp.blur_exposure, lp.blur_min_px,
        )  # fmt: skip

    def _track(self, frame: np.ndarray, t: float) -> FingerState:
        roi = self._next_roi
        # one colour conversion for every patch of this frame: the features'
        # ROI, the flow's patch and (most often) the next frame's flow patch
        flow_rect = self.prev_gray[0] if self.params.flow.enabled and self.prev_gray else None
        rects = [roi] if flow_rect is None else [roi, flow_rect]
        patch = YCrCbPatch.convert(frame, rects, self.colourless)
        feats = lk.features_from_ycrcb(patch.crop(roi), roi, self.skin)
        offsets = [None] * 3
        if flow_rect is not None:
            offsets = self._flow_offsets(np.ascontiguousarray(patch.crop(flow_rect)[:, :, 0]))
        bends = self._bend_offsets(t) if self.params.dynamics.bend_prediction else [None] * 3
        # this frame's prediction, handed to the engine (its network stays as built)
        dynamics = [self._dynamics(self._next_noise[i], offsets[i], bends[i]) for i in range(3)]
        result = self.engine.step(feats, dynamics=dynamics)
        if self._last_t is not None:
            self._frame_dt = min(max(t - self._last_t, 1e-3), 0.1)
        self._last_t = t
        states = self._keep_in_bounds(result.estimates)
        scores = result.log_likelihoods
        confidence = min(max(float(np.min(scores / np.maximum(self.ref_score, 1e-6))), 0.0), 1.0)
        self._pending = (frame, patch, feats, states, confidence)
        return self._state(states, t, confidence)

    def settle(self) -> None:
        """Do what the last frame left for the next one: cut the flow's patch,
        adapt the skin model (every ``skin_adapt_every`` confident frames, the
        slowest step of a frame) and the hand scale, draw the next step's
        random numbers (``engine.draw_ahead``) and make the next frame's ROI,
        noise and annealing shapes. :meth:`update` does it first when it is
        still to do, so calling this changes no result; a service calls it
        after publishing a frame's events, to keep it off the way from
        capture to event."""
        if self._pending is None:
            return
        frame, patch, feats, states, confidence = self._pending
        self._pending = None
        assert self.model is not None and self.engine is not None
        if self.params.flow.enabled:
            self.prev_gray = self._flow_crop(frame, states, patch)
        if confidence >= self.params.adaptation.confidence:
            self._confident_frames += 1
            self._good_states = states  # (the shape a re-search moves, _research)
            every = max(self.params.adaptation.skin_every, 1)
            if self.params.adaptation.skin_rate > 0 and self._confident_frames % every == 0:
                rate = 1.0 - (1.0 - self.params.adaptation.skin_rate) ** every
                self._adapt_skin(feats, states, rate)
            scales = [
                np.sqrt(max(s[0] * s[3] - s[1] * s[2], 1e-9)) / p.length
                for s, p in zip(states, self.model.parts, strict=True)
            ]
            rate = self.params.adaptation.scale_rate
            before = self.hand_scale
            self.hand_scale = float(
                np.exp((1 - rate) * np.log(self.hand_scale) + rate * np.mean(np.log(scales)))
            )
            self._scale_velocity = float(np.log(self.hand_scale / before))
        self.engine.draw_ahead()
        self._prepare_next()

    def _prior_scale(self) -> float:
        """The hand scale the shape prior expects in the next frame: the
        adapted scale plus ``scale_lead`` of its last steps (an average of
        past frames lags a steady zoom by (1 - rate) / rate frames)."""
        return self.hand_scale * float(
            np.exp(self.params.adaptation.scale_lead * self._scale_velocity)
        )

    def _keep_in_bounds(self, states: list[np.ndarray]) -> list[np.ndarray]:
        """Clamp estimates to the image (plus one finger length) and to sane part
        sizes, so that a lost tracker cannot run away numerically."""
        assert self.engine is not None and self.model is not None and self.image_shape
        h, w = self.image_shape
        beliefs = self.engine.beliefs
        est = np.array(states, dtype=float)
        previous = np.array([b.previous_estimate for b in beliefs])
        _kernels.keep_in_bounds(
            est, previous, float(w), float(h), float(self.finger_length), self._part_lengths
        )
        out = list(est)
        for b, s in zip(beliefs, out, strict=True):
            b.estimate = s
        return out

    def _flow_crop(
        self,
        frame: np.ndarray,
        states: Sequence[np.ndarray] | None = None,
        patch: YCrCbPatch | None = None,
    ) -> tuple[tuple[int, int, int, int], np.ndarray]:
        """The grey patch around the finger that the next frame's flow starts
        from: the finger's box plus ``flow_margin`` (farther than it moves);
        taken from this frame's converted ``patch`` when it covers it (the
        luminance Y is the grey level, to 1 in 400 pixels off by one)."""
        assert self.model is not None and self.image_shape is not None
        states = np.asarray(self.states if states is None else states, dtype=float)
        margin = self.params.flow.margin * self.finger_length + 24
        rect = _kernels.ends_roi(states, states, False, margin, *self.image_shape)
        if patch is not None and patch.covers(rect):
            return rect, np.ascontiguousarray(patch.crop(rect)[:, :, 0])
        x0, y0, x1, y1 = rect
        return rect, cv2.cvtColor(frame[y0:y1, x0:x1], cv2.COLOR_BGR2GRAY)

    def _lk_args(self) -> dict[str, Any]:
        """The Lucas-Kanade settings of ``TrackerParams`` (window, levels, iterations)."""
        prm = self.params
        return dict(
            winSize=(prm.flow.window, prm.flow.window),
            maxLevel=prm.flow.levels,
            criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, prm.flow.iterations, 0.03),
        )

    def _flow_offsets(self, gray: np.ndarray) -> list[np.ndarray | None]:
        """Per-part state displacement predicted from the image motion of points
        along the finger (pyramidal Lucas-Kanade from the previous frame's patch
        to ``gray``, this frame's grey patch on the same rectangle)."""
        if self.prev_gray is None:
            return [None] * 3
        assert self.engine is not None
        (x0, y0, x1, y1), prev = self.prev_gray
        states = np.array([b.estimate for b in self.engine.beliefs])
        # _FLOW_POINTS along each part's axis: p = t + u (a11, a21)
        pts = states[:, None, 4:6] + _FLOW_POINTS[None, :, None] * states[:, None, [0, 2]]
        local = (pts.reshape(-1, 2) - np.array([x0, y0], dtype=float)).astype(np.float32)
        prm = self.params
        lk_args = self._lk
        new, status, _ = cv2.calcOpticalFlowPyrLK(prev, gray, local[:, None, :], None, **lk_args)
        if prm.flow.check and prm.flow.fallback_fraction <= 0:
            back, status_b, _ = cv2.calcOpticalFlowPyrLK(gray, prev, new, None, **lk_args)
            steps = np.empty((len(states), 6))
            if not _kernels.flow_steps(local, new, status, back, status_b, len(states), steps):
                return [None] * 3
            return list(steps)
        good = status[:, 0] == 1
        if prm.flow.check:
            # forward-backward check: keep points that come back to where they started
            back, status_b, _ = cv2.calcOpticalFlowPyrLK(gray, prev, new, None, **lk_args)
            err = back[:, 0] - local
            fb2 = err[:, 0] ** 2 + err[:, 1] ** 2
            ok = good & (status_b[:, 0] == 1)
            good = ok & (fb2 < 4.0)
            if good.sum() < 4 and prm.flow.fallback_fraction > 0:
                # a fast move: the checked points are too few, but the flow
                # may still be right to a fraction of its length; then the
                # finger moves rigidly by their median (one more hypothesis)
                move = new[:, 0, :].astype(float) - local
                size2 = move[:, 0] ** 2 + move[:, 1] ** 2
                loose = ok & (fb2 < np.maximum(4.0, prm.flow.fallback_fraction**2 * size2))
                if loose.sum() >= 4:
                    d = _median_rows(move[loose])
                    step = np.zeros((len(states), 6))
                    step[:, 4:] = d
                    return list(step)
        if good.sum() < 4:
            return [None] * 3
        flow = new[:, 0, :].astype(float) - local
        flow[~good] = _median_rows(flow[good])  # unreliable points move with the finger
        flow = flow.reshape(len(states), len(_FLOW_POINTS), 2)
        # each part's axis moves with the mean flow of its two end points at
        # either end (the sum over two and a halving: what .mean(axis=1) does)
        d_base = (flow[:, 0] + flow[:, 1]) / 2
        d_axis = (flow[:, -2] + flow[:, -1]) / 2 - d_base
        return list(_similarity_step(d_base, d_axis))

    def _adapt_skin(self, feats: lk.Features, states: list[np.ndarray], rate: float) -> None:
        assert self.model is not None
        quads = self.model.quads(states) - np.array([feats.x0, feats.y0])
        mask = quad_mask(feats.skin.shape, quads, shrink=0.7)
        chroma = feats.ycrcb[mask > 0][:, 1:3]
        self.skin.adapt(chroma, rate)

    def _pose(self, states: Sequence[np.ndarray]) -> tuple[np.ndarray, float, float]:
        """Joint points and angles of part states; those of the last call
        again when ``states`` are the same arrays (the estimates a frame
        ended with are where the next frame's bend prediction starts)."""
        assert self.model is not None
        last = self._last_pose
        if last is not None and len(last[0]) == len(states):
            if all(a is b for a, b in zip(last[0], states, strict=True)):
                return last[1], last[2], last[3]
        joints = self.model.joint_points(states)
        t1, t2 = self.model.angles_deg(joints)
        self._last_pose = (list(states), joints, t1, t2)
        return joints, t1, t2

    def _state(self, states: Sequence[np.ndarray], t: float, confidence: float) -> FingerState:
        joints, t1, t2 = self._pose(states)
        key = "down" if key_is_down(t1, t2) else "up"
        return FingerState(self.frame_index, t, joints.copy(), t1, t2, key, confidence)

    @property
    def states(self) -> list[np.ndarray]:
        assert self.engine is not None
        return self.engine.estimates


def warm_up(params: TrackerParams | None = None) -> float:
    """Track a tiny generated clip and throw the result away, so that the numba
    kernels are compiled (or loaded from their cache) before real frames come;
    a service calls it at start-up so that its first frames are not late.
    Returns the seconds it took."""
    import time

    from fingermouse import synth

    t0 = time.perf_counter()
    spec = synth.quick_scene("plain", n_frames=3)
    truth = synth.generate_truth(spec)
    tracker = FingerTracker(params or TrackerParams())
    for i, frame in enumerate(synth.render_frames(spec, truth)):
        if i == 0:
            pose = {k: truth[0][k] for k in JOINT_NAMES}
            tracker.initialize(frame, pose, truth[0]["flex_sign"])
        else:
            tracker.update(frame, truth[i]["t"])
    return time.perf_counter() - t0


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------


#: template points along a part's axis whose image motion predicts the part's
_FLOW_POINTS = np.linspace(0.0, 1.0, 5)
#: ``np.median(a, axis=0)`` of a small (n, d) array; the (n, 6) state change of
#: parts whose base and axis move by (n, 2) each (``fingermouse._kernels``)
_median_rows = _kernels.median_rows_ref
_similarity_step = _kernels.similarity_step_ref


def _check_frame(frame: np.ndarray, shape: tuple[int, int] | None = None) -> np.ndarray:
    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"frame must be (H, W, 3) uint8 BGR, got {frame.shape} {frame.dtype}")
    if shape is not None and frame.shape[:2] != tuple(shape):
        raise ValueError(
            f"frame size {frame.shape[1]}x{frame.shape[0]} differs from the "
            f"initial {shape[1]}x{shape[0]}"
        )
    return frame

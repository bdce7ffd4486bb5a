"""The finger tracker's settings, grouped by concern, and its named thresholds.

:class:`TrackerParams` holds the choices a caller makes most (``method``,
``n_samples``, ``seed``) and one frozen group per concern:

* ``engine`` (:class:`EngineParams`): SV-MAP's schedule and annealing shapes;
* ``dynamics`` (:class:`DynamicsParams`): the process noise and the predictors;
* ``flow`` (:class:`FlowParams`): the Lucas-Kanade image motion;
* ``adaptation`` (:class:`AdaptationParams`): the skin model and hand scale;
* ``recovery`` (:class:`RecoveryParams`): loss, re-finding and doubt;
* ``likelihood`` (``fingermouse.likelihood.LikelihoodParams``): the cues.

Defaults were chosen by measurement (docs/fingermouse.md). Change one with
:func:`dataclasses.replace`, e.g.
``replace(p, recovery=replace(p.recovery, lost_frames=5))``, or build the
whole from the flat names of a settings file with :meth:`TrackerParams.from_flat`
(``{"lost_frames": 5}``; :data:`FLAT_NAMES` lists them).

Translations are pixels; matrix entries of a part's affine map are in
pixels too (template units are the part's length), so a rotation of phi
radians changes them by about ``length * phi``.

No heavy imports here (no numba, no OpenCV): a command line or a service can
build settings cheaply.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

#: a detection (``fingermouse.autoinit.find_finger``) scoring this or more is
#: confident: it may start the tracker, or restart it after a loss
#: the inference methods a tracker can run: SV-MAP and the paper's two baselines
METHODS = ("svmap", "mfmc", "mict")
CONFIDENT_SCORE = 0.6


@dataclass(frozen=True)
class LikelihoodParams:
    """Weights of the cues and of the shape prior (log-likelihood units), and
    where the features are computed."""

    w_edge: float = 12.0
    w_colour: float = 12.0
    w_app: float = 8.0
    w_tip: float = 8.0
    #: from a start frame this noisy (grey levels, ``fingermouse.noise``; 0:
    #: never) the fingertip cue weighs ``w_tip_noisy``: the noisy copy of real
    #: cam0 (seeds 0-9) 0.935 -> 0.948; 4 everywhere cost fast_blur at 15 fps
    #: 0.908 -> 0.824; no generated or clean real clip is that noisy (session 17)
    noisy_above: float = 4.0
    w_tip_noisy: float = 4.0
    #: std of aspect (|c1|-|c2|)/(|c1|+|c2|), shear cos and log-scale of a part's map
    shape_sigma: tuple[float, float, float] = (0.06, 0.08, 0.05)
    #: the features' region: the predicted finger plus this many proximal lengths
    roi_margin: float = 0.6
    #: joint limits (degrees of flexion at PIP and DIP, a half-Gaussian of std
    #: ``joint_limit_sigma_deg`` beyond; 0 turns them off), about the
    #: neighbouring parts' predicted axes: a finger does not bend backwards.
    #: Off by default: (-15, 110) with std 4 raised the scene families'
    #: tracked mean (tuning, from the true start) by 0.02-0.08 but lowered
    #: real cam0 (seeds 0/1/2) from 0.923/0.969/0.959 to 0.744/0.703/0.944
    joint_limits_deg: tuple[float, float] = (-15.0, 110.0)
    joint_limit_sigma_deg: float = 0.0
    #: the limits on the joints from this one on: 0 the PIP and the DIP, 1 the
    #: DIP only. The DIP alone (std 4, session 12) is not better: tuning
    #: families over tracker seeds 0-2 skin_surfaces 0.921 -> 0.962, clutter
    #: 0.924 -> 0.928, desk 0.879 -> 0.866, camera 0.799 -> 0.766, and real
    #: cam0 0.923/0.969/0.959 -> 0.851/0.708/0.897, cam1 0.990 -> 0.954
    joint_limit_first: int = 0
    #: motion blur (``fingermouse.motion_blur``): the share of a frame the
    #: shutter is taken to be open (0 turns it off); a frame is scored
    #: against the finger blurred by the parts' own last motion when some
    #: edge of it blurs ``blur_min_px`` or more. Off: 0.5 raised the tuning
    #: families (true start, 3 tracker seeds) camera 0.799 -> 0.826 and desk
    #: 0.878 -> 0.915, but real cam0 fell 0.923/0.969/0.959 -> 0.600/0.846/0.713
    #: and 15 fps fast_blur 0.792 -> 0.726 (docs/benchmarks.md, session 11)
    blur_exposure: float = 0.0
    blur_min_px: float = 2.0
    #: a prior against a lone DIP bend (``fingermouse.lone_bend``): a frame
    #: whose DIP lies outside [r_lo * PIP - margin, r_hi * PIP + margin]
    #: (degrees of flexion, PIP from 0; ``dip_coupling_ratios`` r_lo, r_hi)
    #: by more than ``dip_coupling_excess_deg`` has its DIP moved into that
    #: band unless the lone bend scores more than ``dip_coupling_tolerance``
    #: (parts' reference scores) above; margin 0: off. Margin 15 raised the
    #: tuning families (true start, tracker seeds 0-2) camera 0.799 -> 0.833,
    #: desk 0.879 -> 0.933, skin_surfaces 0.921 -> 0.954, clutter 0.924 ->
    #: 0.956 and 15 fps leave_return 0.785 -> 0.963, but alone it lost real
    #: cam0 (seeds 0-9, --init auto) 0.927 -> 0.878 (session 13): the lagging
    #: track it straightens sat just inside the doubt check's distance. On
    #: by default since session 14, with ``RecoveryParams.doubt_distance`` 0.3
    #: and PIP turns up to 90 degrees (``lone_bend.PIP_TURNS_DEG``): cam0
    #: seeds 0-4 0.935 -> 0.945, cam1 0.990 -> 0.985, ASL key agreement 0.681
    #: -> 0.789, the tuning families (true start, seed 0) camera 0.807 ->
    #: 0.824, desk 0.948 -> 0.939, skin_surfaces 0.958 -> 0.973, clutter 0.936
    #: -> 0.941, click F1 up in all four (docs/benchmarks.md, session 14)
    dip_coupling_margin_deg: float = 15.0
    dip_coupling_ratios: tuple[float, float] = (0.3, 1.2)
    dip_coupling_tolerance: float = 0.3
    dip_coupling_excess_deg: float = 0.0
    #: the same band as a soft prior inside the annealing (the fused kernel
    #: only, ``fingermouse._kernels.dip_band_log``): each sample of the parts
    #: from ``dip_band_first`` on (1: middle and distal) is judged with its
    #: own neighbours' current means; a DIP ``dip_band_margin_deg`` outside
    #: the band costs a half-Gaussian of std ``dip_band_sigma_deg`` (0: off).
    #: Off: std 8 raised the tuning families (true start, tracker seeds 0-2)
    #: camera 0.799 -> 0.816, desk 0.878 -> 0.930, skin_surfaces 0.921 ->
    #: 0.925, clutter 0.923 -> 0.931, but real cam0 (10 seeds) fell 0.927 ->
    #: 0.904 (std 4: 0.865) and cam1 (seeds 0-2) 0.983 -> 0.974 (session 14)
    dip_band_sigma_deg: float = 0.0
    dip_band_margin_deg: float = 15.0
    dip_band_first: int = 1


@dataclass(frozen=True)
class EngineParams:
    """SV-MAP's settings (``svmap.SVMAP``)."""

    #: annealing steps M (T_m = T_max / m)
    steps: int = 6
    #: mean-field sweeps at the first annealing step, at each later one, and
    #: on the unconstrained particle sets before annealing
    first_sweeps: int = 6
    later_sweeps: int = 3
    unconstrained_sweeps: int = 3
    #: which particle sets SV-MAP carries to the next frame (see svmap.SVMAP)
    carry: str = "annealed"
    #: run SV-MAP's steps 2 and 3 (unconstrained mean field, max-product start,
    #: annealing) in one numba kernel (the same result as svmap's loops for
    #: the same draws, several times faster)
    fused: bool = True
    #: T_max (variances): translation px^2, matrix entries as (fraction of length)^2
    t_max_translation: float = 8.0
    t_max_matrix_fraction: float = 0.06
    #: shape the annealing like finger motion instead (Sigma = C / m, see
    #: svmap.SVMAP.set_t_max): rotation about the base joint (rad, per part),
    #: log-scale, shape jitter (fraction of length); translation as above
    structured_t_max: bool = True
    t_max_rotation: tuple[float, float, float] = (0.08, 0.15, 0.2)
    t_max_log_scale: float = 0.04
    t_max_shape_fraction: float = 0.02
    #: std (px) of the Gaussian joint potential between neighbouring parts
    potential_sigma: float = 1.5
    #: the annealing widths (stds) scale with (frame interval / 1/30 s) to
    #: this power, as the process noise does (``DynamicsParams.noise_dt_exponent``)
    t_max_dt_exponent: float = 0.0


@dataclass(frozen=True)
class DynamicsParams:
    """Each part's motion model: process noise and the predictors mixed in it."""

    #: process noise std: translation (px), rotation about each part's base
    #: joint (radians), log-scale, and shape jitter (fraction of part length)
    sigma_translation: float = 5.0
    sigma_rotation: tuple[float, float, float] = (0.08, 0.2, 0.3)
    sigma_log_scale: float = 0.03
    sigma_shape: float = 0.015
    velocity_damping: float = 0.8
    #: the noise stds scale with (frame interval / 1/30 s) to this power (0:
    #: not at all): at 15 fps a hand moves twice as far between frames
    noise_dt_exponent: float = 0.0
    #: add a "bend" hypothesis to each part's prior: the finger starting (or
    #: continuing) a press from where it is, flexing the PIP and DIP joints
    #: at these speeds (deg/s, theta1 then theta2); it extends instead when
    #: the key is down. Fast presses move the fingertip by most of a finger
    #: length between two frames, beyond what random-walk noise covers.
    bend_prediction: bool = True
    bend_speed_deg_s: tuple[float, float] = (400.0, 600.0)
    #: particles per predictor in each block: flow, constant velocity, bend
    #: (measured: giving any one fewer or more loses fast presses or fast moves)
    prediction_shares: tuple[int, int, int] = (1, 1, 1)


@dataclass(frozen=True)
class FlowParams:
    """Predicting each part's motion from the image motion of points along it."""

    enabled: bool = True
    #: pyramidal Lucas-Kanade window (px), pyramid levels and iterations
    window: int = 19
    levels: int = 3
    iterations: int = 20
    #: drop flow points that do not track back to where they started
    check: bool = True
    #: the flow's patch: the finger's box plus this many proximal lengths
    #: (and 24 px) on every side
    margin: float = 0.8
    #: when fewer than 4 points pass the check (a fast, blurred move), the
    #: median motion of the points that track back to this fraction of their
    #: move moves the whole finger rigidly (0: no flow then)
    fallback_fraction: float = 0.0


@dataclass(frozen=True)
class AdaptationParams:
    """What the tracker learns as it goes: the skin model and the hand scale."""

    skin_rate: float = 0.02
    #: adapt the skin model every this many confident frames (at the rate
    #: that compounds to skin_rate per frame): rebuilding its lookup
    #: table costs more than a frame's inference
    skin_every: int = 8
    scale_rate: float = 0.3
    #: the shape prior's scale runs ahead of the adapted one by this many of
    #: its last changes (measured: 2 keeps up with zooms; 0 lags them by 10%)
    scale_lead: float = 2.0
    #: tracking confidence from which the skin model and the scale adapt
    confidence: float = 0.6


@dataclass(frozen=True)
class RecoveryParams:
    """Losing the finger, finding it again, and doubting a middling track."""

    #: below this confidence for ``lost_frames`` frames the finger is lost; a
    #: detector (if any) then looks for it in every frame and re-initialises
    lost_confidence: float = 0.3
    lost_frames: int = 3
    #: the key stays up while lost, and after a start from a detection and
    #: after a loss until a frame tracked with the finger straight and this
    #: confidence or more (``key_gate`` False reports the tracked pose's key)
    key_arm_confidence: float = 0.6
    key_gate: bool = True
    #: and the key is down only where Eq. 14 reads down with the joints bent
    #: backwards counted as straight (``FingerTracker._backward``): no finger
    #: presses by bending backwards, a track on something else does
    key_flexion_only: bool = True
    #: a press (the reported key going down) begins only on a frame tracked
    #: with this confidence or more; a press already down carries on below
    #: it. At 0.3 (``lost_confidence``, sessions 9-11) a track left on the
    #: background after the hand had gone pressed at 0.39 (desk_0017)
    press_confidence: float = 0.5
    #: and only with every tracked joint inside the image (False: off). A
    #: hand leaving over the image's edge leaves the track pinned there,
    #: its parts squeezed into a bend at 0.6 confidence before the loss
    #: (clutter_0005 of the scene families, full length: MCP 4 px outside,
    #: 3 key-down frames with the hand out of view); the true presses of the
    #: standard scenes and the families' tuning seeds begin 0.09 proximal
    #: lengths or more inside (session 17)
    press_inside: bool = True
    #: a detection re-initialises the tracker only from this score, and only
    #: with every joint this many proximal lengths inside the image
    refind_score: float = CONFIDENT_SCORE
    refind_margin: float = 0.25
    #: with a detector: below this confidence for ``doubt_frames`` frames the
    #: detector is asked (at most every ``doubt_every`` frames) whether the
    #: finger is where the tracker has it (0 turns the check off)
    doubt_confidence: float = 0.8
    doubt_frames: int = 4
    doubt_every: int = 15
    #: and at most every this many seconds (0: frames only, the offline
    #: default); :meth:`TrackerParams.realtime` sets
    #: :data:`REALTIME_DOUBT_EVERY_S`, so that a faster camera is not asked
    #: about more often
    doubt_every_s: float = 0.0
    #: after a start from a detection, the detector is also asked on these
    #: frames after it (counted from the start), whatever the confidence (a
    #: wrong start tracks itself confidently), without moving the doubt
    #: checks' schedule; with ``hand_detector.StableFinder(probation=2)`` its
    #: learned detector is asked first there. (6,) with probation 2 took no
    #: wrong tuning start back (scene families, 90 frames) and cost the
    #: standard scene fast_blur 0.977 -> 0.963 (the wide crop's answers
    #: restarting a right track). Without probation, these six (session 15:
    #: 0.25-2 s at 60 fps): the real cam1_test made dark (light x 0.25), where
    #: the fallback starts on the background at frame 3 before the hand comes
    #: in, 0.000 -> 0.836; cam0/cam1 seeds 0-1 the same or better (cam1 seed
    #: 1 0.954 -> 0.979), the standard scenes and the desk and skin_surfaces
    #: tuning cuts identical (docs/benchmarks.md, "Session 15, the lead")
    start_checks: tuple[int, ...] = (15, 30, 45, 60, 90, 120)
    #: at such a start check after a re-find, a model-based detection scoring
    #: ``check_override_score`` or more, ``check_override_gain`` above the
    #: re-find's own score, with PIP and tip both ``check_override_distance``
    #: proximal lengths or more from the track's, restarts the track without
    #: the "explains the image better" test (0: off). That test scores both
    #: under the model learned on the re-find, which favours a wrong re-find:
    #: camera_0015 of the scene families (full length) was re-found at 0.70 on
    #: the finger coming back over the edge, 1.1 L off, and tracked the wrong
    #: place to the end while four checks found the finger at 1.0, 0.02 L
    #: from the truth and 3-5 L from the track (session 17)
    check_override_score: float = 0.9
    check_override_gain: float = 0.2
    check_override_distance: float = 1.0
    #: at a doubt check, a learned detection (MediaPipe's landmarks, with a
    #: ``hand``) whose PIP or tip is ``doubt_distance`` proximal lengths or
    #: more from the track's restarts it as it is; a model-based one only when
    #: its tip is that far and it explains the image better than the track
    #: (0.35 until session 14; 0.3 with the lone-bend prior on, whose
    #: straightened lagging tracks sat 0.33-0.38 L off on cam0, unrestarted)
    trust_learned: bool = True
    doubt_distance: float = 0.3
    #: 0: the doubt check's detector is asked and answered on the frame (the
    #: offline default: ``fingermouse track``, ``eval``); more: it runs on a
    #: thread and is answered at the first frame this many seconds after the
    #: asked one (``fingermouse.doubt``: off the frame path, deterministic;
    #: :meth:`TrackerParams.realtime` sets :data:`REALTIME_DOUBT_DELAY_S`)
    doubt_delay_s: float = 0.0
    #: 0: a frame due to take the answer waits for the detector if it is
    #: not done (deterministic). More (a real-time service): the answer is
    #: taken at the first frame on which the detector is done, at most this
    #: many seconds past ``doubt_delay_s``, and dropped after that; no frame
    #: waits for the detector, and none is asked while a dropped call runs
    doubt_patience_s: float = 0.0
    #: a frame tracked below this confidence is searched again (0 turns it
    #: off): the finger's shape of the last confident frame, centred on the
    #: track, turned by -45..45 deg in 15 deg steps and shifted over a grid of
    #: ``research_step`` proximal lengths within ``research_range``, then a
    #: grid a third as fine (and +-5 deg) around the best, scored by the
    #: likelihood on this frame. The track restarts at the best pose when
    #: every part there scores ``research_accept`` of its first frame's score
    #: or more (a finger that looks like the one learned) and better than the
    #: track. The key gate is left as it is. At 15 fps a
    #: fast move with a turn leaves the track a finger length behind in the
    #: blur; the frames after it, sharp again, show where the finger went.
    #: Measured (standard scenes, 15 fps, with the bends below): from the
    #: true start fast_blur 0.060 -> 0.867, cluttered 0.907 -> 0.993; with
    #: --init auto fast_blur 0.873 -> 0.940; 30 and 60 fps and real cam0/cam1
    #: unchanged (docs/benchmarks.md). 0.6 since session 15: a fast move
    #: along the finger left the track 0.6-1 proximal lengths behind at
    #: confidence 0.5-0.6 for up to 45 frames (fast_blur at 15 fps, tracker
    #: seeds 0-4: 0.771 -> 0.867; at 30 fps 0.980 -> 0.999)
    research_confidence: float = 0.6
    research_accept: float = 0.7
    #: failing that, the tracked finger with its middle and distal parts
    #: turned about the PIP joint and the distal part about the DIP joint
    #: (-60..60 deg each, 10 deg steps): a fast press or release that left
    #: the distal parts behind. Accepted from this confidence (at 0.7, on
    #: 15 fps ``textured`` it took a bend onto the texture: 0.967 -> 0.813)
    research_bend_accept: float = 0.8
    research_range: float = 1.5
    research_step: float = 0.25
    #: the turned and shifted search refines this many of its coarse grid's
    #: best (1: the best only), then the best of them once more, finer: the
    #: coarse grid's best is often a wrong place that wins it by a hair (a
    #: finger sliding away at 25-45 px a frame). Measured (session 10, scene
    #: families' tuning seeds, 90 frames, true start; 1 -> 6): desk 0.905 ->
    #: 0.948, skin_surfaces 0.957 -> 0.958, clutter 0.931 -> 0.936, camera
    #: 0.749 -> 0.807; 4, 8 or 12 give the same but for desk_0003, which flips.
    #: Held-out seeds: unchanged on average (0.930 =, 0.829 -> 0.814, 0.957 ->
    #: 0.960, 0.743 -> 0.742; 7 clips better, 3 worse), click F1 up on three
    research_starts: int = 6


#: the doubt check's delay in a real-time service (s): the detector takes
#: 75-190 ms of wall time a call on the idle 2-core machine (its CPU, and a
#: core shared with the frame source), and a frame whose answer is not ready
#: waits for it; at 60 fps it is answered 15 frames after it is asked
REALTIME_DOUBT_DELAY_S = 0.25
#: how much later than that a real-time service still takes the answer (s):
#: waiting for a detector slowed by a busy machine held up the frame that was
#: due to take it, and the frames behind it (latency bench: 81-156 ms)
REALTIME_DOUBT_PATIENCE_S = 0.5
#: a real-time service's least time between two doubt checks (s): 15 frames
#: at 30 fps, as offline; at 60 fps the checks counted in frames came twice
#: as often, and the frames tracked while the finder ran were the slowest
#: (latency bench, 60 fps, --init auto: p99 11.8-16.5 ms with checks every
#: 15 frames, 9.5-10.0 ms every 30)
REALTIME_DOUBT_EVERY_S = 0.5

#: the groups of :class:`TrackerParams`, by field name
GROUPS: dict[str, type] = {
    "engine": EngineParams,
    "dynamics": DynamicsParams,
    "flow": FlowParams,
    "adaptation": AdaptationParams,
    "recovery": RecoveryParams,
    "likelihood": LikelihoodParams,
}

#: a flat settings name -> (group, field): the groups' own field names, plus
#: the spellings whose group makes a prefix redundant (``flow_window`` is
#: ``flow.window``); the top-level ``method``, ``n_samples``, ``seed`` as they are
FLAT_NAMES: dict[str, tuple[str, str]] = {
    **{f.name: (g, f.name) for g, cls in GROUPS.items() for f in fields(cls)},
    "use_flow": ("flow", "enabled"),
    "flow_window": ("flow", "window"),
    "flow_levels": ("flow", "levels"),
    "flow_iterations": ("flow", "iterations"),
    "flow_check": ("flow", "check"),
    "flow_margin": ("flow", "margin"),
    "skin_adapt_rate": ("adaptation", "skin_rate"),
    "skin_adapt_every": ("adaptation", "skin_every"),
    "scale_adapt_rate": ("adaptation", "scale_rate"),
    "adapt_confidence": ("adaptation", "confidence"),
}
assert len({(g, f.name) for g, c in GROUPS.items() for f in fields(c)}) == len(
    {f.name for c in GROUPS.values() for f in fields(c)}
), "a field name in two groups"
for _bare in ("enabled", "window", "levels", "iterations", "check", "margin", "confidence"):
    del FLAT_NAMES[_bare]  # ambiguous without their group: spelled with it above
del _bare


@dataclass(frozen=True)
class TrackerParams:
    """The finger tracker's settings (see the module's docstring)."""

    method: str = "svmap"
    n_samples: int = 50
    seed: int = 0
    engine: EngineParams = field(default_factory=EngineParams)
    dynamics: DynamicsParams = field(default_factory=DynamicsParams)
    flow: FlowParams = field(default_factory=FlowParams)
    adaptation: AdaptationParams = field(default_factory=AdaptationParams)
    recovery: RecoveryParams = field(default_factory=RecoveryParams)
    likelihood: LikelihoodParams = field(default_factory=LikelihoodParams)

    @classmethod
    def from_flat(cls, settings: Mapping[str, Any]) -> TrackerParams:
        """Settings from one flat mapping, e.g. a TOML table or command-line
        options: ``method``, ``n_samples``, ``seed`` and the names of
        :data:`FLAT_NAMES` (``{"lost_frames": 5, "use_flow": False}``); a
        group's name may also map to a mapping of its fields
        (``{"flow": {"window": 15}}``). Lists become tuples. Unknown names
        raise ``ValueError``."""
        top: dict[str, Any] = {}
        groups: dict[str, dict[str, Any]] = {g: {} for g in GROUPS}
        for key, value in settings.items():
            if key in ("method", "n_samples", "seed"):
                top[key] = value
            elif key in GROUPS and isinstance(value, Mapping):
                known = {f.name for f in fields(GROUPS[key])}
                unknown = sorted(set(value) - known)
                if unknown:
                    raise ValueError(f"unknown {key} settings {unknown}; known: {sorted(known)}")
                groups[key].update({k: _plain(v) for k, v in value.items()})
            elif key in FLAT_NAMES:
                group, name = FLAT_NAMES[key]
                groups[group][name] = _plain(value)
            else:
                names = set(FLAT_NAMES) | {"method", "n_samples", "seed"}
                raise ValueError(f"unknown tracker setting {key!r}; known: {sorted(names)}")
        base = cls()
        return replace(
            base, **top, **{g: replace(getattr(base, g), **kw) for g, kw in groups.items() if kw}
        )

    def realtime(self) -> TrackerParams:
        """These settings for a real-time service: the doubt check's detector
        off the frame path (``doubt_delay_s`` :data:`REALTIME_DOUBT_DELAY_S`
        and ``doubt_patience_s`` :data:`REALTIME_DOUBT_PATIENCE_S`, unless
        set already), so that a frame never waits for it, and asked at most
        every :data:`REALTIME_DOUBT_EVERY_S` (``doubt_every_s``)."""
        rec = self.recovery
        return replace(
            self,
            recovery=replace(
                rec,
                doubt_delay_s=rec.doubt_delay_s or REALTIME_DOUBT_DELAY_S,
                doubt_patience_s=rec.doubt_patience_s or REALTIME_DOUBT_PATIENCE_S,
                doubt_every_s=rec.doubt_every_s or REALTIME_DOUBT_EVERY_S,
            ),
        )

    def to_flat(self) -> dict[str, Any]:
        """The settings as one flat mapping that :meth:`from_flat` reads back."""
        out: dict[str, Any] = {
            "method": self.method,
            "n_samples": self.n_samples,
            "seed": self.seed,
        }
        for flat, (group, name) in FLAT_NAMES.items():
            out[flat] = getattr(getattr(self, group), name)
        return out


def _plain(value: Any) -> Any:
    """A settings value as the dataclasses hold it (lists from TOML as tuples)."""
    return tuple(value) if isinstance(value, list) else value

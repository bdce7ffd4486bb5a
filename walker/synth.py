"""Synthetic walking videos with exact ground truth (``walker synth``).

A model walker (:mod:`walker.body`) driven by the stochastic walking model
(:mod:`walker.gait`: the shipped real-gait prior, AR(1) cycle durations and
smooth posture departures) walks across a procedurally textured panorama
while a camera pans, zooms and (optionally) rolls slightly; the frames get
Gaussian noise. Everything is deterministic given the scene's seed.

Coordinates
-----------
*World* coordinates are panorama pixels before the camera: x along the
panorama, y down, the ground line (where the soles touch) at world y = 0.
*Panorama* pixel (col, row) = world (x, y) - ``camera.panorama_origin``.
Per frame the camera is a similarity (pan, zoom about the frame centre, roll),
written as a 3x3 homography ``homography`` that maps **panorama pixels to
frame pixels**: ``[x_f, y_f, 1]^T ~ H [x_p, y_p, 1]^T``. ``homography_to_ref``
maps **frame pixels to frame-0 pixels** (``H_0 H_t^{-1}``), which is what a
stabiliser registering each frame to the first should recover.

The walker is drawn in frame coordinates with the body scaled by the zoom
and the torso lean rotated by the roll, which is the same as drawing it on
the panorama and warping; truth ``torso`` and ``angles_deg`` are therefore
image-plane values of that frame (only ``torso`` differs from the world lean,
by ``direction * roll_deg``).

The walker's feet do not slide: per frame the torso height puts the lowest
foot disc on the ground line, and the torso advances by minus the horizontal
motion of the supporting foot disc (the lowest one) relative to the torso.

Outputs of :func:`write_scene`: ``<name>.mp4`` (mp4v), ``<name>.truth.jsonl``
(one JSON object per frame) and ``<name>.scene.json`` (fps, n_frames,
period_frames, phase, anchor_frames, complement_anchor_frames, direction,
seed, camera description, ...).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from walker._args import frame_size
from walker.body import (
    ANGLE_NAMES,
    PART_NAMES,
    BodyShape,
    Pose,
    planted_trajectory,
)
from walker.gait import PoseTrack, WalkingModel, contact_pose_shift, simulate_walk
from walker.render import render_textured
from walker.scenery import clothing, make_panorama, make_room

__all__ = [
    "WalkerSceneSpec",
    "SceneTruth",
    "STANDARD_WALKER_SCENES",
    "GENERALITY_SCENES",
    "HELD_OUT_SOURCES",
    "held_out_scenes",
    "contact_offset",
    "measured_cycle",
    "measured_angles",
    "make_room",
    "generate_truth",
    "make_panorama",
    "render_panorama",
    "clothing",
    "render_frames",
    "write_scene",
    "add_cli_arguments",
    "run_cli",
]

FAR_SHADE = 0.72
#: Backgrounds of :class:`WalkerSceneSpec` (``backdrop``).
BACKDROPS: tuple[str, ...] = ("street", "plain", "textured")
#: Where ``motion="measured:SRC"`` reads ``SRC_cycle_rightHS.csv`` (the development data).
GAIT_DERIVED = Path(__file__).resolve().parents[2] / "shared" / "data" / "gait" / "derived"


@dataclass(frozen=True)
class WalkerSceneSpec:
    """Description of one synthetic walking scene.

    Parameters
    ----------
    name : str
        Scene name (file stem of the outputs).
    width, height : int
        Frame size in pixels.
    fps : float
        Frame rate.
    n_frames : int
        Number of frames.
    seed : int
        Seed of every random choice (walk, camera wobble, panorama, clothing,
        noise).
    direction : {+1, -1}
        Walking direction in the image (+1: left to right).
    model : str
        Walking model name, see :func:`walker.gait.available_models`.
    body_height : float
        Walker height in pixels at zoom 1.
    period_frames : float
        Mean cycle duration T_mean (frames).
    ar_a, ar_sigma_frames : float
        AR(1) coefficient and innovation SD (frames) of the cycle durations.
    phase : float
        Pose at frame 0, in [0, 1).
    posture_sigma_deg, posture_rho : float
        Posture departures: SD scale (degrees) and frame-to-frame correlation.
    start_x_frac : float
        Torso x at frame 0 as a fraction of the width, measured from the side
        the walker comes from.
    ground_y_frac : float
        Ground line at frame 0 as a fraction of the height.
    pan_follow : float
        Camera pan speed as a fraction of the walker's mean speed (0: static,
        1: keeps the walker at the same place in the frame).
    pan_wobble_px : float
        SD of a smooth random camera shake (pixels at zoom 1).
    zoom_start, zoom_end : float
        Zoom at the first and last frame (smooth ramp in between).
    roll_deg : float
        Amplitude of a slow sinusoidal camera roll (one period per clip).
    noise_sigma : float
        SD of the additive Gaussian pixel noise (grey levels).
    backdrop : {"street", "plain", "textured"}
        Background: the procedural street (:func:`make_panorama`), a plain
        painted wall over a plain floor (:func:`make_room`, little texture),
        or the same room with wallpaper, posters and furniture in front of
        the wall (``"textured"``).
    motion : str
        ``"model"``: the walking model drives the angles; ``"measured:SRC"``:
        the mean right-heel-strike cycle of a measured walk in
        ``../shared/data/gait/derived/SRC_cycle_rightHS.csv`` (both legs on
        one time base, :func:`measured_cycle`) drives them at the scene's
        pose track (AR(1) cycle durations as for the model); ``model`` then
        only supplies the angles the source lacks (head, arms where absent).
    turn_frames : tuple of int
        Frames at which the walker turns round and walks back (the walking
        direction flips from that frame on; the turn itself is instant and
        the gait cycle runs on through it). Each stretch between turns is a
        *pass*, listed in ``scene.json`` (``passes``). Meant for still
        cameras (``pan_follow`` follows the mean speed of the whole clip).
    occluders : tuple of (float, float, float)
        Scene objects in front of the walker, fixed in the world: each a box
        standing on the frame-0 ground line, ``(x_frac, width_frac,
        height_frac)`` (centre x and width as fractions of the frame width,
        height as a fraction of the walker's height), drawn over the walker
        wherever they overlap. Their truth is the walker's as usual: the
        angles behind an occluder are still scored.
    second_walker : float
        0: none; otherwise a second person of this height (a fraction of the
        walker's) walks the other way behind the walker, farther back (ground
        line higher by a tenth of the walker's height), with the model's gait
        at 1.1 times the period, from the opposite side of the frame. Not
        part of the truth.
    """

    name: str
    width: int = 320
    height: int = 240
    fps: float = 30.0
    n_frames: int = 180
    seed: int = 0
    direction: int = 1
    model: str = "cgm23"
    body_height: float = 90.0
    period_frames: float = 33.0
    ar_a: float = 0.5
    ar_sigma_frames: float = 0.7
    phase: float = 0.0
    posture_sigma_deg: float = 1.0
    posture_rho: float = 0.9
    start_x_frac: float = 0.15
    ground_y_frac: float = 0.9
    pan_follow: float = 0.0
    pan_wobble_px: float = 0.0
    zoom_start: float = 1.0
    zoom_end: float = 1.0
    roll_deg: float = 0.0
    noise_sigma: float = 2.0
    backdrop: str = "street"
    motion: str = "model"
    turn_frames: tuple[int, ...] = ()
    occluders: tuple[tuple[float, float, float], ...] = ()
    second_walker: float = 0.0

    def __post_init__(self) -> None:
        if self.direction not in (1, -1):
            raise ValueError("direction must be +1 or -1")
        if self.backdrop not in BACKDROPS:
            raise ValueError(f"backdrop must be one of {BACKDROPS}")
        if self.motion != "model" and not self.motion.startswith("measured:"):
            raise ValueError('motion must be "model" or "measured:SOURCE"')
        if self.n_frames < 1 or self.width < 16 or self.height < 16:
            raise ValueError("need n_frames >= 1 and a frame of at least 16x16")
        if not 0 <= self.phase < 1:
            raise ValueError("phase must be in [0, 1)")

    def resized(self, width: int, height: int) -> WalkerSceneSpec:
        """Same scene at another frame size (walker scaled with the height)."""
        return replace(
            self, width=width, height=height, body_height=self.body_height * height / self.height
        )


#: The standard test scenes, all 320x240 at 30 fps, >= 4 full cycles each.
STANDARD_WALKER_SCENES: dict[str, WalkerSceneSpec] = {
    s.name: s
    for s in (
        WalkerSceneSpec(
            "static_cam",
            n_frames=150,
            seed=11,
            direction=1,
            body_height=72.0,
            period_frames=36.0,
            phase=0.1,
            start_x_frac=0.1,
        ),
        WalkerSceneSpec(
            "pan",
            n_frames=180,
            seed=12,
            direction=-1,
            body_height=95.0,
            period_frames=33.0,
            phase=0.6,
            start_x_frac=0.25,
            pan_follow=0.85,
            pan_wobble_px=0.8,
        ),
        WalkerSceneSpec(
            "pan_zoom",
            n_frames=200,
            seed=13,
            direction=1,
            body_height=85.0,
            period_frames=32.0,
            phase=0.35,
            start_x_frac=0.35,
            pan_follow=1.0,
            pan_wobble_px=0.8,
            zoom_start=1.0,
            zoom_end=1.3,
            roll_deg=1.0,
        ),
        WalkerSceneSpec(
            "slow_walker",
            n_frames=240,
            seed=14,
            direction=-1,
            model="schwartz2008_Slow",
            body_height=90.0,
            period_frames=44.0,
            ar_sigma_frames=1.0,
            phase=0.8,
            start_x_frac=0.3,
            pan_follow=0.6,
        ),
        WalkerSceneSpec(
            "fast_walker_noisy",
            n_frames=150,
            seed=15,
            direction=1,
            model="schwartz2008_Fast",
            body_height=95.0,
            period_frames=26.0,
            ar_sigma_frames=1.2,
            phase=0.5,
            posture_sigma_deg=2.5,
            start_x_frac=0.3,
            pan_follow=0.9,
            pan_wobble_px=1.5,
            noise_sigma=8.0,
        ),
    )
}


#: Scenes of other looks than the standard ones (issue 17): static cameras in a room with a
#: plain or textured wall, walkers of other sizes and speeds, either direction, a turn,
#: scene objects in front of the walker, a second person behind, driven
#: by measured gait cycles (``motion="measured:SRC"``). These seeds and sources
#: (``ktk_walk``, ``cmu_02_01``) were used while developing; :func:`held_out_scenes`
#: gives the same families with other seeds and other measured walks.
GENERALITY_SCENES: dict[str, WalkerSceneSpec] = {
    s.name: s
    for s in (
        WalkerSceneSpec(
            "room_static",
            n_frames=150,
            seed=31,
            direction=-1,
            model="schwartz2008_Free",
            body_height=110.0,
            period_frames=34.0,
            phase=0.3,
            start_x_frac=0.08,
            ground_y_frac=0.92,
            noise_sigma=3.0,
            backdrop="plain",
            motion="measured:ktk_walk",
        ),
        WalkerSceneSpec(
            "room_static_far",
            n_frames=180,
            seed=32,
            direction=1,
            model="schwartz2008_Slow",
            body_height=60.0,
            period_frames=40.0,
            phase=0.7,
            start_x_frac=0.1,
            ground_y_frac=0.8,
            noise_sigma=2.0,
            backdrop="plain",
            motion="measured:cmu_02_01",
        ),
        WalkerSceneSpec(
            "room_textured",
            n_frames=150,
            seed=33,
            direction=1,
            model="schwartz2008_Fast",
            body_height=90.0,
            period_frames=28.0,
            phase=0.0,
            start_x_frac=0.05,
            noise_sigma=4.0,
            backdrop="textured",
            motion="measured:ktk_walk",
        ),
        WalkerSceneSpec(
            "room_turn",
            n_frames=260,
            seed=34,
            direction=1,
            model="schwartz2008_Free",
            body_height=80.0,
            period_frames=32.0,
            phase=0.2,
            start_x_frac=-0.05,
            noise_sigma=3.0,
            backdrop="plain",
            motion="measured:ktk_walk",
            turn_frames=(130,),
        ),
        WalkerSceneSpec(
            "room_occluded",
            n_frames=150,
            seed=35,
            direction=-1,
            model="schwartz2008_Free",
            body_height=100.0,
            period_frames=33.0,
            phase=0.5,
            start_x_frac=0.05,
            ground_y_frac=0.9,
            noise_sigma=3.0,
            backdrop="plain",
            motion="measured:ktk_walk",
            occluders=((0.4, 0.07, 0.5), (0.75, 0.1, 0.3)),
        ),
        WalkerSceneSpec(
            "room_two_people",
            n_frames=150,
            seed=36,
            direction=1,
            model="schwartz2008_Free",
            body_height=100.0,
            period_frames=32.0,
            phase=0.1,
            start_x_frac=0.05,
            ground_y_frac=0.9,
            noise_sigma=3.0,
            backdrop="plain",
            motion="measured:ktk_walk",
            second_walker=0.85,
        ),
    )
}

#: Measured walks kept out of development; :func:`held_out_scenes` drives its walkers with them.
HELD_OUT_SOURCES: tuple[str, ...] = ("qualisys", "rajagopal_walk", "opensim_subject01_markers")


def held_out_scenes(seed: int = 100) -> dict[str, WalkerSceneSpec]:
    """The :data:`GENERALITY_SCENES` families with seeds and measured walks not tuned on.

    Scene ``k`` gets seed ``seed + k`` and source ``HELD_OUT_SOURCES[k % 3]``.
    """
    out = {}
    for k, spec in enumerate(GENERALITY_SCENES.values()):
        name = f"{spec.name}_h{seed + k}"
        src = HELD_OUT_SOURCES[k % len(HELD_OUT_SOURCES)]
        out[name] = replace(spec, name=name, seed=seed + k, motion=f"measured:{src}")
    return out


@dataclass
class SceneTruth:
    """Ground truth of a scene.

    Attributes
    ----------
    scene : dict
        The content of ``<name>.scene.json``.
    frames : list of dict
        One record per frame (the lines of ``<name>.truth.jsonl``): ``frame``,
        ``t``, ``pose``, ``cycle``, ``torso`` [u, v], ``angles_deg`` (12 names),
        ``homography`` (panorama -> frame), ``homography_to_ref`` (frame ->
        frame 0), ``zoom``, ``roll_deg``, ``body_height_px``.
    arrays : dict of ndarray
        The same per-frame data as arrays (``pose`` (N,), ``torso`` (N, 2),
        ``angles`` (N, 12), ``H`` (N, 3, 3), ``zoom`` (N,), ``roll_deg`` (N,)),
        and ``model_pose`` (N,): the prior's pose the walk was simulated at
        (``pose`` minus the scene's ``pose_shift``, modulo 1).
    """

    scene: dict[str, Any]
    frames: list[dict[str, Any]]
    arrays: dict[str, NDArray[np.float64]] = field(repr=False)


def _rngs(seed: int) -> dict[str, np.random.Generator]:
    names = ("walk", "camera", "panorama", "clothing", "noise")
    seqs = np.random.SeedSequence(seed).spawn(len(names))
    return {n: np.random.default_rng(s) for n, s in zip(names, seqs, strict=True)}


def _smooth_noise(n: int, sigma: float, rho: float, rng: np.random.Generator) -> NDArray:
    out = np.zeros(n)
    if sigma <= 0 or n == 0:
        return out
    z = rng.standard_normal(n)
    out[0] = sigma * z[0]
    c = np.sqrt(1 - rho * rho) * sigma
    for t in range(1, n):
        out[t] = rho * out[t - 1] + c * z[t]
    return out


def _similarity(cx: float, cy: float, zoom: float, roll_deg: float, w: int, h: int) -> NDArray:
    """World -> frame: ``T(w/2, h/2) R(roll) S(zoom) T(-cx, -cy)``."""
    th = np.deg2rad(roll_deg)
    c, s = np.cos(th), np.sin(th)
    t1 = np.array([[1.0, 0, -cx], [0, 1.0, -cy], [0, 0, 1.0]])
    sr = np.array([[zoom * c, -zoom * s, 0], [zoom * s, zoom * c, 0], [0, 0, 1.0]])
    t2 = np.array([[1.0, 0, w / 2], [0, 1.0, h / 2], [0, 0, 1.0]])
    return t2 @ sr @ t1


def _pass_bounds(spec: WalkerSceneSpec) -> list[tuple[int, int]]:
    """``[start, stop)`` frames of each pass (stretches between turns)."""
    cuts = sorted({int(t) for t in spec.turn_frames if 0 < int(t) < spec.n_frames})
    edges = [0, *cuts, spec.n_frames]
    return list(zip(edges[:-1], edges[1:], strict=True))


def _pass_directions(spec: WalkerSceneSpec) -> NDArray[np.float64]:
    """Walking direction per frame: ``spec.direction``, flipped at each turn."""
    dirs = np.full(spec.n_frames, float(spec.direction))
    for k, (a, b) in enumerate(_pass_bounds(spec)):
        dirs[a:b] = spec.direction * (-1) ** k
    return dirs


def _panorama_frame(
    h_world: NDArray[np.float64], w: int, h: int
) -> tuple[NDArray[np.float64], tuple[int, int], NDArray[np.float64], NDArray[np.float64]]:
    """The panorama covering every frame (plus a margin): its origin in world
    coordinates, its size, the homographies panorama -> frame pixels and
    frame t -> frame 0 pixels."""
    corners = np.array([[0, 0, 1], [w, 0, 1], [0, h, 1], [w, h, 1]], dtype=float).T
    back = np.einsum("nij,jk->nik", np.linalg.inv(h_world), corners)
    back = back[:, :2] / back[:, 2:3]
    margin = 16.0
    x_min, y_min = np.floor(back[:, 0].min() - margin), np.floor(back[:, 1].min() - margin)
    x_max, y_max = np.ceil(back[:, 0].max() + margin), np.ceil(back[:, 1].max() + margin)
    origin = np.array([x_min, y_min])
    pano_size = (int(x_max - x_min), int(y_max - y_min))
    t_origin = np.array([[1.0, 0, origin[0]], [0, 1.0, origin[1]], [0, 0, 1.0]])
    h_pano = h_world @ t_origin  # panorama pixels -> frame pixels
    h_ref = h_pano[0] @ np.linalg.inv(h_pano)  # frame t -> frame 0
    h_ref /= h_ref[:, 2:3, 2:3]
    return origin, pano_size, h_pano, h_ref


def _contact_labels(track: PoseTrack, shift: float) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Pose, cycle index, cycle starts and durations labelled ``shift`` cycles after the
    prior's pose (:func:`walker.gait.contact_pose_shift`); ``track``'s own when 0.

    The labelled pose 0 is the prior's pose ``1 - shift`` of each cycle: ``shift`` times
    the cycle's duration before the prior's cycle start.
    """
    durs = track.durations
    if not shift:
        return track.pose.copy(), track.cycle, track.cycle_starts, durs
    u = track.unwrapped + shift
    prev = np.concatenate([durs[:1], durs])  # the duration before each start
    starts = track.cycle_starts - shift * prev
    return np.mod(u, 1.0), np.floor(u).astype(np.int64), starts, durs - shift * (durs - prev[:-1])


def generate_truth(spec: WalkerSceneSpec) -> SceneTruth:
    """Simulate the walk and the camera of a scene (no rendering).

    Parameters
    ----------
    spec : WalkerSceneSpec

    Returns
    -------
    SceneTruth
    """
    rng = _rngs(spec.seed)
    n, w, h, s = spec.n_frames, spec.width, spec.height, spec.direction
    model = WalkingModel.load(spec.model)
    sim = simulate_walk(
        model,
        n,
        spec.period_frames,
        rng["walk"],
        ar_a=spec.ar_a,
        ar_sigma=spec.ar_sigma_frames,
        phase=spec.phase,
        posture_sigma_deg=spec.posture_sigma_deg,
        posture_rho=spec.posture_rho,
    )
    if spec.motion.startswith("measured:"):
        table = measured_cycle(spec.motion.split(":", 1)[1], model)
        sim.angles[:] = measured_angles(table, sim.track.pose) + sim.departures
    shape = BodyShape(spec.body_height)
    dirs = _pass_directions(spec)
    world = np.zeros((n, 2))
    bounds = _pass_bounds(spec)
    for a, b in bounds:
        seg = planted_trajectory(shape, sim.angles[a:b], int(dirs[a]))  # starts at u = 0
        if a > 0:  # the turn: on the spot, the new pass starts where the last ended
            seg = seg + np.array([world[a - 1, 0], 0.0])
        world[a:b] = seg
    speed = (world[-1, 0] - world[0, 0]) / max(n - 1, 1)  # signed px / frame

    # camera path (world coordinates of the frame centre), zoom and roll
    t = np.arange(n, dtype=float)
    ramp = 0.5 - 0.5 * np.cos(np.pi * t / max(n - 1, 1))  # smooth 0 -> 1
    zoom = spec.zoom_start + (spec.zoom_end - spec.zoom_start) * ramp
    roll = spec.roll_deg * np.sin(2 * np.pi * t / max(n, 1))
    x_start = spec.start_x_frac * w if s > 0 else (1.0 - spec.start_x_frac) * w
    cx0 = world[0, 0] - (x_start - w / 2) / zoom[0]
    cy0 = 0.0 - (spec.ground_y_frac * h - h / 2) / zoom[0]
    wobble_x = _smooth_noise(n, spec.pan_wobble_px, 0.9, rng["camera"])
    cx = cx0 + spec.pan_follow * speed * t + wobble_x
    cy = cy0 + _smooth_noise(n, 0.5 * spec.pan_wobble_px, 0.9, rng["camera"])
    h_world = np.stack([_similarity(cx[i], cy[i], zoom[i], roll[i], w, h) for i in range(n)])

    origin, pano_size, h_pano, h_ref = _panorama_frame(h_world, w, h)

    # image-plane walker
    torso_h = np.einsum("nij,nj->ni", h_world, np.c_[world, np.ones(n)])
    torso = torso_h[:, :2] / torso_h[:, 2:3]
    angles = sim.angles.copy()
    angles[:, ANGLE_NAMES.index("torso")] += dirs * roll

    track = sim.track
    # pose 0 is the contact for every prior: a model-driven scene of a re-based prior
    # (cgm23) is labelled at the prior's pose plus its shift, as the capture reports
    shift = contact_pose_shift(model) if spec.motion == "model" else 0.0
    model_pose, durs = track.pose, track.durations
    pose, cycle, starts, label_durs = _contact_labels(track, shift)
    mids = track.cycle_starts[:-1] + (0.5 - shift) * durs
    anchors = sorted({int(np.rint(x)) for x in starts if -0.5 <= x < n - 0.5})
    complements = sorted({int(np.rint(x)) for x in mids if -0.5 <= x < n - 0.5})
    scene: dict[str, Any] = {
        "name": spec.name,
        "fps": spec.fps,
        "n_frames": n,
        "width": w,
        "height": h,
        "direction": s,
        "passes": [
            {"start": int(a), "end": int(b - 1), "direction": int(dirs[a])} for a, b in bounds
        ],
        "seed": spec.seed,
        "period_frames": float(np.mean(durs)),
        "period_frames_nominal": spec.period_frames,
        "phase": float(pose[0]),
        "pose_shift": shift,
        "anchor_frames": anchors,
        "complement_anchor_frames": complements,
        "cycle_start_frames": [round(float(x), 4) for x in starts],
        "cycle_durations_frames": [round(float(x), 4) for x in label_durs],
        "walker": {
            "model": spec.model,
            "body_height_px": spec.body_height,
            "ar1": {"mean": spec.period_frames, "a": spec.ar_a, "sigma": spec.ar_sigma_frames},
            "posture_departures": {"sigma_deg": spec.posture_sigma_deg, "rho": spec.posture_rho},
            "mean_speed_px_per_frame": float(abs(speed)),
            "motion": spec.motion,
            "clothing": "shirt (torso, upper arms), skin (forearms+hands, head), trousers "
            f"(thighs, shanks), shoes (feet); far limbs shaded x{FAR_SHADE:.2f}",
        },
        "camera": {
            "model": "similarity per frame (pan, zoom about the frame centre, roll), "
            "given as a 3x3 homography",
            "homography": "panorama pixels -> frame pixels",
            "homography_to_ref": "frame pixels -> frame 0 pixels",
            "panorama_size": list(pano_size),
            "panorama_origin": [float(origin[0]), float(origin[1])],
            "ground_y_world": 0.0,
            "pan_follow": spec.pan_follow,
            "pan_wobble_px": spec.pan_wobble_px,
            "zoom": [spec.zoom_start, spec.zoom_end],
            "roll_deg_amplitude": spec.roll_deg,
        },
        "noise_sigma": spec.noise_sigma,
        "backdrop": spec.backdrop,
        "spec": asdict(spec),
        "conventions": "pose in [0,1), 0 = near heel strike (the contact: the prior's pose "
        "plus pose_shift, walker.gait.contact_pose_shift); period_frames = the mean of the "
        "simulated cycles; angles in degrees in the image plane (walker.body); torso = torso "
        "centre [u, v] in frame pixels; see walker.synth",
    }
    frames = []
    for i in range(n):
        frames.append(
            {
                "frame": i,
                "t": round(i / spec.fps, 6),
                "pose": round(float(pose[i]), 6),
                "cycle": int(cycle[i]),
                "torso": [round(float(torso[i, 0]), 4), round(float(torso[i, 1]), 4)],
                "angles_deg": {
                    name: round(float(angles[i, j]), 4) for j, name in enumerate(ANGLE_NAMES)
                },
                "homography": [[float(x) for x in row] for row in h_pano[i]],
                "homography_to_ref": [[float(x) for x in row] for row in h_ref[i]],
                "zoom": round(float(zoom[i]), 6),
                "roll_deg": round(float(roll[i]), 6),
                "direction": int(dirs[i]),
                "body_height_px": round(float(spec.body_height * zoom[i]), 4),
            }
        )
    arrays = {
        "pose": pose,
        "model_pose": model_pose.copy(),
        "torso": torso,
        "angles": angles,
        "H": h_pano,
        "zoom": zoom,
        "roll_deg": roll,
        "direction": dirs.astype(float),
    }
    return SceneTruth(scene=scene, frames=frames, arrays=arrays)


# --------------------------------------------------------------------------- measured motion


def contact_offset(source: str, model: WalkingModel, derived: str | Path | None = None) -> float:
    """Cycles from a measured walk's heel-strike label (0 % of its cycle) to the foot's contact.

    The derived files of ``../shared/data/gait`` take their heel strikes from
    force plates or from events stored with the capture, except two whose
    header says ``# events: Zeni et al. 2008 ...`` (``cmu_02_01``,
    ``rajagopal_walk``): there the label is the heel's furthest forward
    position relative to the pelvis, which comes *before* the contact. The
    offset of that kinematic event from the contact is the one the same rule
    shows on ``model``'s normative cycle, whose heel strike is a force-plate
    contact (:func:`walker.gait_events.calibration_offsets`: 0.022-0.030
    cycles on the Schwartz classes; the three sources with measured contacts
    show 0.020-0.032 on their own cycles). 0.0 for a source with contacts.
    No capture result enters.
    """
    path = Path(derived or GAIT_DERIVED) / f"{source}_cycle_rightHS.csv"
    header = [
        line for line in path.read_text(encoding="utf-8").splitlines() if line.startswith("#")
    ]
    if not any("events" in line and "Zeni" in line for line in header):
        return 0.0
    from walker.gait_events import calibration_offsets

    return -float(calibration_offsets(model)["heel_strike"])


def measured_cycle(
    source: str, model: WalkingModel, derived: str | Path | None = None
) -> NDArray[np.float64]:
    """One measured gait cycle as walker angles: ``(101, 12)``, 0..100 % of the cycle.

    Read from ``SRC_cycle_rightHS.csv`` (:data:`GAIT_DERIVED` unless
    ``derived`` is given): near = right leg, far = left leg, both on the
    right heel strike's time base. Walker conventions as in
    :mod:`walker.gait_bench`: ``hip`` = thigh angle from the vertical
    (``thigh_abs``, else hip flexion - pelvic tilt) + trunk lean; knee,
    ankle, shoulder, elbow as measured. Angles the source lacks (the head,
    the trunk or the arms of a lower-body trial) are ``model``'s at the same
    pose. 0 % is the right foot's contact: a walk whose heel strikes are
    kinematic estimates is read from its :func:`contact_offset` on, so that
    pose 0 means the same event for every source and for the priors.
    """
    path = Path(derived or GAIT_DERIVED) / f"{source}_cycle_rightHS.csv"
    if not path.exists():
        raise FileNotFoundError(f"measured walk {source!r}: {path} not found")
    lines = path.read_text(encoding="utf-8").splitlines()
    skip = sum(line.startswith("#") for line in lines)
    ts = np.genfromtxt(path, delimiter=",", names=True, skip_header=skip, encoding="utf-8")
    names = ts.dtype.names or ()
    pct = np.asarray(ts["gait_cycle_percent"], float)
    grid = np.linspace(0.0, 100.0, 101)
    shift = 100.0 * contact_offset(source, model, derived)
    keep = pct < 100.0  # 100 % is the next heel strike: periodic when shifted

    def col(name: str) -> NDArray[np.float64]:
        if shift == 0.0:
            return np.interp(grid, pct, np.asarray(ts[name], float))
        v = np.asarray(ts[name], float)[keep]
        return np.interp(np.mod(grid + shift, 100.0), pct[keep], v, period=100.0)

    out = model.angles(grid / 100.0)
    trunk = col("trunk_tilt") if "trunk_tilt" in names else out[:, ANGLE_NAMES.index("torso")]
    out[:, ANGLE_NAMES.index("torso")] = trunk
    for side, s in (("near", "r"), ("far", "l")):
        if f"thigh_abs_{s}" in names:
            thigh = col(f"thigh_abs_{s}")
        else:
            thigh = col(f"hip_{s}") - col("pelvis_tilt")
        out[:, ANGLE_NAMES.index(f"hip_{side}")] = thigh + trunk
        for j in ("knee", "ankle", "shoulder", "elbow"):
            if f"{j}_{s}" in names:
                out[:, ANGLE_NAMES.index(f"{j}_{side}")] = col(f"{j}_{s}")
    return out


def measured_angles(table: NDArray[np.float64], pose: NDArray[np.float64]) -> NDArray[np.float64]:
    """A :func:`measured_cycle` table at poses (periodic linear interpolation), ``(N, 12)``."""
    grid = np.linspace(0.0, 1.0, table.shape[0])
    p = np.mod(np.asarray(pose, float), 1.0)
    return np.stack([np.interp(p, grid, table[:, j]) for j in range(table.shape[1])], axis=1)


def render_panorama(spec: WalkerSceneSpec, truth: SceneTruth) -> NDArray[np.uint8]:
    """The scene's background panorama, exactly as :func:`render_frames` uses it.

    Returns
    -------
    (panorama_height, panorama_width, 3) ndarray of uint8
        Frame ``t``'s background is this image warped by the truth
        ``homography`` of frame ``t`` (panorama -> frame).
    """
    cam = truth.scene["camera"]
    w, h = (int(x) for x in cam["panorama_size"])
    ox, oy = (float(x) for x in cam["panorama_origin"])
    rng = _rngs(spec.seed)["panorama"]
    if spec.backdrop != "street":
        textured = spec.backdrop == "textured"
        return make_room((w, h), (ox, oy), spec.body_height, rng, textured=textured)
    return make_panorama((w, h), (ox, oy), spec.body_height, rng)


def _occluder_layer(
    spec: WalkerSceneSpec, a0: NDArray[np.float64], pano_shape: tuple[int, ...]
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The scene objects of ``spec.occluders`` in panorama coordinates: BGR and alpha."""
    ph, pw = int(pano_shape[0]), int(pano_shape[1])
    img = np.zeros((ph, pw, 3), np.float32)
    alpha = np.zeros((ph, pw), np.float32)
    inv = cv2.invertAffineTransform(a0)  # frame 0 -> panorama
    ground = spec.ground_y_frac * spec.height
    for k, (xf, wf, hf) in enumerate(spec.occluders):
        x0, x1 = (xf - wf / 2) * spec.width, (xf + wf / 2) * spec.width
        y0, y1 = ground - hf * spec.body_height, ground + 0.02 * spec.height
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        poly = corners @ inv[:, :2].T + inv[:, 2]
        pts = np.round(poly * 16).astype(np.int32).reshape(-1, 1, 2)
        colour = (40.0 + 30 * k, 70.0 + 20 * k, 110.0)  # dark wood, one shade per object
        cv2.fillPoly(img, [pts], colour, cv2.LINE_AA, shift=4)
        cv2.fillPoly(alpha, [pts], 1.0, cv2.LINE_AA, shift=4)
        # a few horizontal slats: the object has edges of its own
        for f in (0.25, 0.5, 0.75):
            yy = y0 + f * (y1 - y0)
            seg = np.array([[x0, yy], [x1, yy]]) @ inv[:, :2].T + inv[:, 2]
            p0, p1 = (tuple(int(round(c)) for c in q) for q in seg)
            cv2.line(img, p0, p1, (20.0, 35.0, 60.0), 2, cv2.LINE_AA)
    return img, alpha


def _second_walker(
    spec: WalkerSceneSpec, a0: NDArray[np.float64]
) -> Callable[[int, NDArray[np.float64], NDArray[np.uint8], Any], NDArray[np.uint8]]:
    """A drawer of the second person of ``spec.second_walker`` onto a frame's background."""
    wm = WalkingModel.load("cgm23")
    height = spec.body_height * spec.second_walker
    shape = BodyShape(height)
    d2 = -spec.direction
    period = 1.1 * spec.period_frames
    speed = 0.42 * height * 2.0 / period  # about the speed of a walker of that size
    ground = (spec.ground_y_frac * spec.height) - 0.1 * spec.body_height
    x_start = (0.9 if d2 < 0 else 0.1) * spec.width
    torso_y = ground - 0.67 * height  # the torso centre stands about 0.67 H above the feet
    inv = cv2.invertAffineTransform(a0)
    start = inv[:, :2] @ np.array([x_start, torso_y]) + inv[:, 2]  # panorama
    step = inv[:, :2] @ np.array([d2 * speed, 0.0])
    shade = {n: FAR_SHADE for n in PART_NAMES if n.endswith("_far")}
    dress = clothing(np.random.default_rng(spec.seed + 1000))  # other clothes (own stream)

    def draw(i: int, a: NDArray[np.float64], bg: NDArray[np.uint8], textures: Any) -> Any:
        p = a[:, :2] @ (start + i * step) + a[:, 2]  # panorama -> frame i
        zoom = float(np.sqrt(abs(np.linalg.det(a[:, :2] @ a0[:, :2].T))))  # relative scale
        ang = wm.angles(np.array([(0.3 + i / period) % 1.0]))[0]
        return render_textured(
            shape.scaled(zoom), Pose(float(p[0]), float(p[1]), ang), d2, bg, dress, shade=shade
        )

    return draw


def render_frames(spec: WalkerSceneSpec, truth: SceneTruth | None = None) -> Iterator[NDArray]:
    """Render the frames of a scene.

    Parameters
    ----------
    spec : WalkerSceneSpec
    truth : SceneTruth, optional
        From :func:`generate_truth` (computed if omitted).

    Yields
    ------
    (height, width, 3) ndarray of uint8
        BGR frames, in order.
    """
    if truth is None:
        truth = generate_truth(spec)
    rng = _rngs(spec.seed)
    pano = render_panorama(spec, truth)
    textures = clothing(rng["clothing"])
    shade = {n: FAR_SHADE for n in PART_NAMES if n.endswith("_far")}
    arr = truth.arrays
    base = BodyShape(spec.body_height)
    w, h = spec.width, spec.height
    a0 = arr["H"][0][:2] / arr["H"][0][2, 2]
    layer = _occluder_layer(spec, a0, pano.shape[:2]) if spec.occluders else None
    other = _second_walker(spec, a0) if spec.second_walker > 0 else None
    for i in range(spec.n_frames):
        a = arr["H"][i][:2] / arr["H"][i][2, 2]
        bg = cv2.warpAffine(pano, a, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        if other is not None:  # behind the walker: drawn into the background
            bg = other(i, a, bg, textures)
        pose = Pose(float(arr["torso"][i, 0]), float(arr["torso"][i, 1]), arr["angles"][i])
        img = render_textured(
            base.scaled(float(arr["zoom"][i])),
            pose,
            int(arr["direction"][i]) if "direction" in arr else spec.direction,
            bg,
            textures,
            shade=shade,
        )
        if layer is not None:  # in front of the walker
            obj = cv2.warpAffine(layer[0], a, (w, h), flags=cv2.INTER_LINEAR)
            alpha = cv2.warpAffine(layer[1], a, (w, h), flags=cv2.INTER_LINEAR)[..., None]
            img = (img * (1.0 - alpha) + obj * alpha + 0.5).astype(np.uint8)
        if spec.noise_sigma > 0:
            noisy = img.astype(np.float32) + rng["noise"].normal(
                0.0, spec.noise_sigma, img.shape
            ).astype(np.float32)
            img = np.clip(noisy + 0.5, 0, 255).astype(np.uint8)
        yield img


def write_scene(spec: WalkerSceneSpec, outdir: str | Path) -> Path:
    """Render a scene to ``outdir``: video, per-frame truth and scene description.

    Parameters
    ----------
    spec : WalkerSceneSpec
    outdir : path
        Created if needed.

    Returns
    -------
    Path
        The video ``<outdir>/<name>.mp4``; beside it ``<name>.truth.jsonl`` and
        ``<name>.scene.json``.
    """
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    truth = generate_truth(spec)
    video = out / f"{spec.name}.mp4"
    writer = cv2.VideoWriter(
        str(video), cv2.VideoWriter_fourcc(*"mp4v"), float(spec.fps), (spec.width, spec.height)
    )
    if not writer.isOpened():
        raise RuntimeError(f"cannot open an mp4v video writer for {video}")
    try:
        for frame in render_frames(spec, truth):
            writer.write(frame)
    finally:
        writer.release()
    scene = dict(truth.scene)
    scene["video_file"] = video.name
    scene["truth_file"] = f"{spec.name}.truth.jsonl"
    with (out / f"{spec.name}.truth.jsonl").open("w", encoding="utf-8") as fh:
        for rec in truth.frames:
            fh.write(json.dumps(rec, separators=(",", ":")) + "\n")
    (out / f"{spec.name}.scene.json").write_text(json.dumps(scene, indent=1) + "\n", "utf-8")
    return video


# --------------------------------------------------------------------------- CLI


_parse_size = frame_size(16, 16)


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``walker synth``."""
    parser.add_argument("outdir", metavar="OUTDIR", type=Path, help="output directory")
    parser.add_argument(
        "--scene",
        action="append",
        choices=sorted(STANDARD_WALKER_SCENES),
        default=None,
        help="scene to render (repeatable; default: all standard scenes)",
    )
    parser.add_argument("--seed", type=int, default=None, help="override the scenes' seeds")
    parser.add_argument("--frames", type=int, default=None, help="override the number of frames")
    parser.add_argument("--size", type=_parse_size, default=None, help="frame size WxH")


def run_cli(args: argparse.Namespace) -> int:
    """Run ``walker synth``; returns the exit status."""
    names = args.scene or list(STANDARD_WALKER_SCENES)
    for name in names:
        spec = STANDARD_WALKER_SCENES[name]
        if args.seed is not None:
            spec = replace(spec, seed=int(args.seed))
        if args.frames is not None:
            if args.frames < 1:
                print("--frames must be >= 1")
                return 2
            spec = replace(spec, n_frames=int(args.frames))
        if args.size is not None:
            spec = spec.resized(*args.size)
        video = write_scene(spec, args.outdir)
        print(f"{name}: {video} ({spec.n_frames} frames, {spec.width}x{spec.height})")
    return 0

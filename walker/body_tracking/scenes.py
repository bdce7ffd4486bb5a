"""Long rendered clips beyond walking, with exact truth, for the body tracker.

A clip is a script of segments (:func:`motion_script`): walking (the
walker's real-gait prior, :func:`walker.gait.simulate_walk`), stopping,
turning to walk back (the walking direction flips while the body stands
straight, where a side view of the turned body is the same picture), arm
raising and waving, bending forward, jumping jacks (a side view: arms swung
overhead, legs parted, small hops). The body is the walker's 12-part model
(:mod:`walker.body`) drawn by :func:`walker.render.render_textured` with the
clothing of :func:`walker.synth.clothing` (far limbs shaded), on a plain,
textured or cluttered (:func:`walker.synth.make_panorama`) background seen by
a static or a moving (panning, wobbling, zooming) camera, plus Gaussian
noise. The far limbs are occluded by the torso and the near limbs wherever
the drawing order puts them behind.

Truth per frame (:class:`ClipTruth`): torso centre, the 12 angles, the walking
direction, the zoom, every tracked joint point, and each part's visible
fraction (visible pixels of the label image over the part's own area).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from walker.body import (
    ANGLE_NAMES,
    PART_NAMES,
    BodyShape,
    Pose,
    forward_kinematics,
    planted_trajectory,
)
from walker.body_tracking.model import truth_joints
from walker.gait import WalkingModel, simulate_walk
from walker.render import part_polygons, render_part_masks, render_textured
from walker.synth import FAR_SHADE, clothing, make_panorama

__all__ = ["ClipSpec", "ClipTruth", "LONG_SCENES", "motion_script", "generate_clip", "render_clip"]

_A = {n: i for i, n in enumerate(ANGLE_NAMES)}


@dataclass(frozen=True)
class ClipSpec:
    """One long clip.

    ``walk_frames`` per walking segment; ``camera`` "static" or "moving";
    ``background`` "plain", "textured" or "cluttered"; ``segments`` the
    script (names of :func:`motion_script`).
    """

    name: str
    seed: int = 0
    width: int = 640
    height: int = 480
    fps: float = 30.0
    body_height: float = 170.0
    camera: str = "static"
    background: str = "plain"
    walk_frames: int = 100
    period_frames: float = 34.0
    noise_sigma: float = 3.0
    zoom_end: float = 1.0
    segments: tuple[str, ...] = (
        "walk",
        "stop",
        "turn",
        "walk",
        "stop",
        "arms",
        "bend",
        "turn",
        "walk",
        "stop",
        "jacks",
        "arms",
    )

    def __post_init__(self) -> None:
        if self.camera not in ("static", "moving"):
            raise ValueError("camera must be 'static' or 'moving'")
        if self.background not in ("plain", "textured", "cluttered"):
            raise ValueError("background must be 'plain', 'textured' or 'cluttered'")

    def with_seed(self, seed: int) -> ClipSpec:
        from dataclasses import replace

        return replace(self, seed=int(seed))


#: The long scenes of the benchmark (>= 760 frames each); their seeds are the
#: tuning seeds, held-out runs use other seeds.
LONG_SCENES: dict[str, ClipSpec] = {
    s.name: s
    for s in (
        ClipSpec("long_static_plain", seed=1, camera="static", background="plain"),
        ClipSpec("long_static_cluttered", seed=2, camera="static", background="cluttered"),
        ClipSpec(
            "long_moving_textured",
            seed=3,
            camera="moving",
            background="textured",
            walk_frames=130,
            body_height=190.0,
            zoom_end=1.12,
        ),
        ClipSpec(
            "long_moving_cluttered",
            seed=4,
            camera="moving",
            background="cluttered",
            walk_frames=130,
            body_height=190.0,
            zoom_end=0.9,
        ),
    )
}


def _smooth(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """0 -> 1 smoothstep of t in [0, 1]."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _blend(a: NDArray[np.float64], b: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    f = _smooth(np.arange(1, n + 1) / n)[:, None]
    return a[None, :] * (1 - f) + b[None, :] * f


def motion_script(
    spec: ClipSpec, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64], list[tuple[str, int, int]]]:
    """Angles (N, 12), direction (N,), hop height (N,) in body heights, and
    the segments as (name, first frame, end frame)."""
    model = WalkingModel.load("cgm23")
    neutral = np.zeros(len(ANGLE_NAMES))
    angles: list[NDArray[np.float64]] = []
    dirs: list[int] = []
    hops: list[float] = []
    segs: list[tuple[str, int, int]] = []
    direction = 1
    cur = neutral.copy()

    def add(block: NDArray[np.float64], hop: NDArray[np.float64] | None = None) -> None:
        nonlocal cur
        angles.extend(list(block))
        dirs.extend([direction] * len(block))
        hops.extend(list(np.zeros(len(block)) if hop is None else hop))
        cur = block[-1].copy()

    for name in spec.segments:
        start = len(angles)
        if name == "walk":
            n = spec.walk_frames
            sim = simulate_walk(
                model,
                n,
                spec.period_frames,
                rng,
                ar_a=0.5,
                ar_sigma=0.7,
                phase=float(rng.uniform(0, 1)),
                posture_sigma_deg=1.0,
            )
            w = sim.angles.copy()
            ramp = _smooth(np.arange(n) / 15.0)[:, None]
            add(cur[None, :] * (1 - ramp) + w * ramp)
        elif name == "stop":
            add(_blend(cur, neutral, 20))
        elif name == "turn":
            add(np.repeat(neutral[None], 6, axis=0))
            direction = -direction
            add(np.repeat(neutral[None], 6, axis=0))
        elif name == "arms":
            up = neutral.copy()
            up[_A["shoulder_near"]], up[_A["shoulder_far"]] = 165.0, 90.0
            up[_A["elbow_near"]], up[_A["elbow_far"]] = 30.0, 20.0
            add(_blend(cur, up, 30))
            t = np.arange(60)
            wave = np.repeat(up[None], 60, axis=0)
            wave[:, _A["elbow_near"]] = 45.0 + 35.0 * np.sin(2 * np.pi * t / 15.0)
            wave[:, _A["shoulder_far"]] = 90.0 * (1 - _smooth(t / 40.0))
            wave[:, _A["elbow_far"]] = 20.0 * (1 - _smooth(t / 40.0))
            add(wave)
            add(_blend(cur, neutral, 30))
        elif name == "bend":
            f = np.r_[
                _smooth(np.arange(1, 31) / 30), np.ones(20), 1 - _smooth(np.arange(1, 31) / 30)
            ]
            b = np.repeat(neutral[None], f.size, axis=0)
            b[:, _A["torso"]] = 70.0 * f
            b[:, _A["hip_near"]] = b[:, _A["hip_far"]] = 62.0 * f
            b[:, _A["knee_near"]] = b[:, _A["knee_far"]] = 12.0 * f
            b[:, _A["shoulder_near"]] = 78.0 * f
            b[:, _A["shoulder_far"]] = 64.0 * f
            b[:, _A["head"]] = -25.0 * f
            b[:, _A["ankle_near"]] = b[:, _A["ankle_far"]] = -8.0 * f
            add(b)
        elif name == "jacks":
            n = 140
            ph = (np.arange(n) / 35.0) % 1.0
            s = np.sin(np.pi * ph) ** 2
            j = np.repeat(neutral[None], n, axis=0)
            j[:, _A["shoulder_near"]] = 170.0 * s
            j[:, _A["shoulder_far"]] = 160.0 * s
            j[:, _A["elbow_near"]] = j[:, _A["elbow_far"]] = 10.0 * s
            j[:, _A["hip_near"]] = 14.0 * s
            j[:, _A["hip_far"]] = -14.0 * s
            j[:, _A["knee_near"]] = j[:, _A["knee_far"]] = 18.0 * np.cos(np.pi * ph) ** 2
            hop = 0.05 * np.abs(np.sin(2 * np.pi * ph))
            add(j, hop)
        else:
            raise ValueError(f"unknown segment {name!r}")
        segs.append((name, start, len(angles)))
    return np.array(angles), np.array(dirs, dtype=np.int64), np.array(hops), segs


@dataclass
class ClipTruth:
    """Truth of a clip: per frame ``torso`` (N, 2) frame pixels, ``angles``
    (N, 12) degrees, ``direction`` (N,), ``zoom`` (N,), ``joints`` name ->
    (N, 2), ``visible`` (N, 12) visible fraction per walker part
    (PART_NAMES order), ``world_to_frame`` (N, 3, 3), and the segments."""

    spec: ClipSpec
    torso: NDArray[np.float64]
    angles: NDArray[np.float64]
    direction: NDArray[np.int64]
    zoom: NDArray[np.float64]
    world_to_frame: NDArray[np.float64]
    segments: list[tuple[str, int, int]]
    joints: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    visible: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 12)))

    @property
    def n_frames(self) -> int:
        return int(self.angles.shape[0])

    def shape(self, i: int) -> BodyShape:
        return BodyShape(self.spec.body_height).scaled(float(self.zoom[i]))

    def pose(self, i: int) -> Pose:
        return Pose(float(self.torso[i, 0]), float(self.torso[i, 1]), self.angles[i])

    def joints_at(self, i: int) -> dict[str, NDArray[np.float64]]:
        return {k: v[i] for k, v in self.joints.items()}

    def segment_of(self, i: int) -> str:
        for name, a, b in self.segments:
            if a <= i < b:
                return name
        return ""


def generate_clip(spec: ClipSpec) -> ClipTruth:
    """Simulate a clip's motion and camera (no pixels); joints and visibility included."""
    seqs = np.random.SeedSequence(spec.seed).spawn(4)
    rng_motion, rng_cam = np.random.default_rng(seqs[0]), np.random.default_rng(seqs[1])
    angles, dirs, hops, segs = motion_script(spec, rng_motion)
    n = angles.shape[0]
    shape = BodyShape(spec.body_height)
    # world torso: planted feet per run of one direction, no slide while standing
    world = np.zeros((n, 2))
    x0 = 0.0
    k = 0
    while k < n:
        e = k
        while e < n and dirs[e] == dirs[k]:
            e += 1
        traj = planted_trajectory(shape, angles[k:e], int(dirs[k]))
        world[k:e, 0] = x0 + traj[:, 0] - traj[0, 0]
        world[k:e, 1] = traj[:, 1]
        x0 = world[e - 1, 0]
        k = e
    world[:, 1] -= hops * spec.body_height
    # camera: world -> frame similarity per frame
    t = np.arange(n, dtype=float)
    ramp = 0.5 - 0.5 * np.cos(np.pi * t / max(n - 1, 1))
    zoom = 1.0 + (spec.zoom_end - 1.0) * ramp
    w, h = spec.width, spec.height
    if spec.camera == "static":
        span = world[:, 0].max() - world[:, 0].min()
        cx = np.full(n, 0.5 * (world[:, 0].max() + world[:, 0].min()))
        if span + 0.5 * spec.body_height > w:
            raise ValueError(f"{spec.name}: the walk ({span:.0f} px) does not fit a static camera")
    else:
        # follow the torso smoothly (lagging), plus a wobble
        follow = np.copy(world[:, 0])
        for i in range(1, n):
            follow[i] = follow[i - 1] + 0.12 * (world[i, 0] - follow[i - 1])
        wob = np.cumsum(rng_cam.normal(0, 0.4, n))
        wob -= np.convolve(wob, np.ones(31) / 31, mode="same")
        cx = follow + 2.0 * wob
    cy = np.full(n, -0.42 * spec.body_height)
    if spec.camera == "moving":
        cy = cy + np.convolve(rng_cam.normal(0, 1.0, n), np.ones(9) / 9, mode="same")
    mats = np.zeros((n, 3, 3))
    for i in range(n):
        z = zoom[i]
        mats[i] = [[z, 0, w / 2 - z * cx[i]], [0, z, h / 2 - z * cy[i]], [0, 0, 1]]
    torso = np.c_[world, np.ones(n)] @ np.transpose(mats, (0, 2, 1))
    torso = np.einsum("nij,nj->ni", mats, np.c_[world, np.ones(n)])[:, :2]
    truth = ClipTruth(spec, torso, angles, dirs, zoom, mats, segs)
    # joints and visibility
    names = None
    joints: dict[str, list[NDArray[np.float64]]] = {}
    vis = np.zeros((n, len(PART_NAMES)))
    for i in range(n):
        sh, pose = truth.shape(i), truth.pose(i)
        pts = forward_kinematics(sh, pose, int(dirs[i]))
        for key, p in truth_joints(pts).items():
            joints.setdefault(key, []).append(p)
        labels = render_part_masks(sh, pts, int(dirs[i]), (w, h))
        counts = np.bincount(labels.ravel(), minlength=len(PART_NAMES) + 1)[1:]
        polys = part_polygons(sh, pts, int(dirs[i]))
        for j, nm in enumerate(PART_NAMES):
            area = abs(cv2.contourArea(polys[nm].astype(np.float32)))
            vis[i, j] = min(counts[j] / area, 1.0) if area > 0 else 0.0
        names = names or list(pts.parts)
    truth.joints = {k: np.array(v) for k, v in joints.items()}
    truth.visible = vis
    return truth


def _background(spec: ClipSpec, truth: ClipTruth, rng: np.random.Generator):
    """(panorama, world origin) covering every frame."""
    inv = np.linalg.inv(truth.world_to_frame)
    corners = np.array(
        [[0, 0, 1], [spec.width, 0, 1], [0, spec.height, 1], [spec.width, spec.height, 1]], float
    )
    back = np.einsum("nij,kj->nki", inv, corners)[..., :2].reshape(-1, 2)
    x0, y0 = np.floor(back.min(axis=0)) - 16
    x1, y1 = np.ceil(back.max(axis=0)) + 16
    size = (int(x1 - x0), int(y1 - y0))
    bh = spec.body_height
    if spec.background == "cluttered":
        pano = make_panorama(size, (x0, y0), bh, rng)
    elif spec.background == "textured":
        noise = rng.normal(0, 1, (size[1], size[0], 3)).astype(np.float32)
        fine = cv2.GaussianBlur(noise, (0, 0), 2.0) * 40.0
        coarse = cv2.GaussianBlur(
            rng.normal(0, 1, (size[1], size[0], 1)).astype(np.float32), (0, 0), 12.0
        )
        base = np.array([150, 165, 170], np.float32)
        pano = np.clip(base + fine + 300.0 * coarse.reshape(size[1], size[0], 1), 0, 255).astype(
            np.uint8
        )
    else:
        rows = np.linspace(0, 1, size[1], dtype=np.float32)[:, None, None]
        top, bot = np.array([200, 200, 195], np.float32), np.array([170, 175, 180], np.float32)
        pano = np.broadcast_to(top * (1 - rows) + bot * rows, (size[1], size[0], 3))
        pano = np.clip(pano, 0, 255).astype(np.uint8)
    return pano, (x0, y0)


def render_clip(truth: ClipTruth) -> Iterator[NDArray[np.uint8]]:
    """The clip's BGR frames (H, W, 3) uint8, in order."""
    spec = truth.spec
    seqs = np.random.SeedSequence(spec.seed).spawn(4)
    rng_bg, rng_px = np.random.default_rng(seqs[2]), np.random.default_rng(seqs[3])
    textures = clothing(rng_bg)
    pano, (ox, oy) = _background(spec, truth, rng_bg)
    shift = np.array([[1.0, 0, ox], [0, 1.0, oy], [0, 0, 1.0]])
    shade = {n: FAR_SHADE for n in PART_NAMES if n.endswith("_far")}
    for i in range(truth.n_frames):
        a = (truth.world_to_frame[i] @ shift)[:2]
        bg = cv2.warpAffine(
            pano,
            a,
            (spec.width, spec.height),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REFLECT,
        )
        img = render_textured(
            truth.shape(i), truth.pose(i), int(truth.direction[i]), bg, textures, shade=shade
        )
        if spec.noise_sigma > 0:
            noisy = img.astype(np.float32) + rng_px.normal(0, spec.noise_sigma, img.shape).astype(
                np.float32
            )
            img = np.clip(noisy + 0.5, 0, 255).astype(np.uint8)
        yield img

"""Scene specifications: :class:`SceneSpec`, the standard scenes and
:func:`quick_scene`, and the kinds they are made of."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from fingermouse import _render as R

#: Background kinds understood by :class:`SceneSpec`.
BACKGROUNDS: tuple[str, ...] = tuple(R.BACKGROUNDS)
#: Distractor kinds: a static second hand with a differently posed finger, a
#: static skin-coloured blob, a skin-coloured object moving near (not over) the finger.
DISTRACTORS: tuple[str, ...] = ("hand", "blob", "moving")
#: Press kinds of the motion script.
PRESS_KINDS: tuple[str, ...] = ("single", "double", "long")
#: Named pointing directions, screen angle of the hand axis in degrees (y down).
POINTING_DEG: dict[str, float] = {
    "right": 0.0,
    "left": 180.0,
    "up": -90.0,
    "up_right": -45.0,
    "up_left": -135.0,
}

# phalanx proportions (relative to the proximal length) and their jitter
_MIDDLE_RATIO = (0.60, 0.64)
_DISTAL_RATIO = (0.50, 0.54)
_WIDTH_RATIO = (0.36, 0.40)  # proximal width / proximal length
_MCP_FLEX_PER_PIP = 0.15  # the knuckle flexes a little along with the PIP
_FLEX_MAX = (62.0, 42.0)  # (theta2, theta1) used to check poses fit the frame
_JSON_ROUND = 3
_MOVE_SPEED = 0.4  # mean hand speed during a move, frame heights per second (x motion_speed)


@dataclass(frozen=True)
class SceneSpec:
    """Everything that defines one synthetic scene.

    Parameters
    ----------
    name : str
        Scene name, used for the output file names.
    seed : int
        Seed of every random choice (motion, appearance, noise).
    n_frames : int
        Number of frames.
    fps : float
        Frame rate; the motion script is defined in seconds.
    width, height : int
        Frame size in pixels.
    background : str
        One of :data:`BACKGROUNDS`: ``plain`` (uniform, slight gradient),
        ``noise`` (filtered noise), ``wood``, ``fabric`` (textures),
        ``cluttered`` (shapes, lines, text-like blobs, long high-contrast edges),
        and the photo-like ones of :mod:`fingermouse._render.photo_like`:
        ``desk`` (wood with paper, mug, pens, keyboard), ``paper`` (printed
        pages), ``skin_wood`` (skin-toned wood), ``face`` (a face and
        shoulders), ``arm`` (bare forearms on a desk).
    flex_sign : {1, -1}
        +1 when flexion turns the finger clockwise on screen, -1 mirrored.
    pointing : str or float
        Base pointing direction: a key of :data:`POINTING_DEG` or a screen
        angle in degrees (0 right, 90 down).
    finger_length_px : float
        Proximal phalanx length at scale 1, pixels.
    skin : str or None
        Skin tone name (``fingermouse._render.SKIN_TONES_RGB``); None picks one
        from the seed.
    noise_sigma : float
        Sensor noise standard deviation, grey levels.
    motion_blur : bool
        Average sub-frame renders over the exposure (blur follows speed).
    exposure : float
        Exposure time as a fraction of the frame interval.
    lighting_drift : float
        0 for constant light; 1 for strong gain/offset/white-balance drift and
        a moving gradient.
    distractors : tuple of str
        Kinds from :data:`DISTRACTORS`.
    leaves_view : bool
        The hand leaves the view once and comes back.
    presses : tuple of str
        Press kinds from :data:`PRESS_KINDS`, cycled through the clip.
    motion_speed, press_speed : float
        Speed factors for hand moves and for the bend/release ramps.
    region : (x0, y0, x1, y1)
        Fractions of the frame where the knuckle (mcp) may go.
    rotation_deg : float
        Whole-hand rotation range, +-degrees about ``pointing``.
    scale_range : float
        Relative scale range, +-.
    crossing_lines : int
        Thin high-contrast lines and outlines drawn into the background
        through places the finger passes (so they cross it), 0 for none.
    jpeg_quality : int
        0 for none, else every frame goes through JPEG at this quality (1-100)
        after the sensor noise, as a webcam's codec would.
    gain : float
        Exposure gain applied to the whole image before noise (< 1 for low light).
    press_depth : float
        Factor on every press's peak joint angles (< 1 shallower, > 1 deeper).
    """

    name: str = "plain"
    seed: int = 0
    n_frames: int = 300
    fps: float = 30.0
    width: int = 640
    height: int = 480
    background: str = "plain"
    flex_sign: int = 1
    pointing: str | float = "right"
    finger_length_px: float = 80.0
    skin: str | None = None
    noise_sigma: float = 2.0
    motion_blur: bool = False
    exposure: float = 0.5
    lighting_drift: float = 0.0
    distractors: tuple[str, ...] = ()
    leaves_view: bool = False
    presses: tuple[str, ...] = ("single", "double", "long", "single", "double")
    motion_speed: float = 1.0
    press_speed: float = 1.0
    region: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 1.0)
    rotation_deg: float = 25.0
    scale_range: float = 0.2
    crossing_lines: int = 0
    jpeg_quality: int = 0
    gain: float = 1.0
    press_depth: float = 1.0

    def __post_init__(self) -> None:
        if self.flex_sign not in (1, -1):
            raise ValueError(f"flex_sign must be +1 or -1, not {self.flex_sign!r}")
        if self.background not in BACKGROUNDS:
            raise ValueError(f"unknown background {self.background!r}; use one of {BACKGROUNDS}")
        if isinstance(self.pointing, str) and self.pointing not in POINTING_DEG:
            raise ValueError(
                f"unknown pointing {self.pointing!r}; use one of {tuple(POINTING_DEG)}"
            )
        if self.skin is not None and self.skin not in R.SKIN_TONES_RGB:
            raise ValueError(f"unknown skin {self.skin!r}; use one of {tuple(R.SKIN_TONES_RGB)}")
        for d in self.distractors:
            if d not in DISTRACTORS:
                raise ValueError(f"unknown distractor {d!r}; use one of {DISTRACTORS}")
        for p in self.presses:
            if p not in PRESS_KINDS:
                raise ValueError(f"unknown press kind {p!r}; use one of {PRESS_KINDS}")
        if self.crossing_lines < 0 or not 0 <= self.jpeg_quality <= 100:
            raise ValueError("need crossing_lines >= 0 and 0 <= jpeg_quality <= 100")
        if not self.gain > 0 or not self.press_depth > 0:
            raise ValueError("need gain > 0 and press_depth > 0")
        if self.n_frames < 1 or self.fps <= 0 or self.width < 64 or self.height < 64:
            raise ValueError("need n_frames >= 1, fps > 0 and a frame of at least 64x64")

    @property
    def pointing_deg(self) -> float:
        """Base pointing direction as a screen angle in degrees."""
        if isinstance(self.pointing, str):
            return POINTING_DEG[self.pointing]
        return float(self.pointing)

    @property
    def duration(self) -> float:
        """Clip length in seconds."""
        return self.n_frames / self.fps

    def to_json(self) -> dict[str, Any]:
        """The spec as JSON-friendly values."""
        out = dataclasses.asdict(self)
        out["distractors"] = list(self.distractors)
        out["presses"] = list(self.presses)
        out["region"] = list(self.region)
        return out


def _std(name: str, seed: int, **kw: Any) -> SceneSpec:
    return SceneSpec(name=name, seed=seed, **kw)


#: The fixed set of scenes used by evaluation: 300 frames (10 s) at 30 fps,
#: 640x480, each with single presses, double presses and a long hold.
STANDARD_SCENES: dict[str, SceneSpec] = {
    s.name: s
    for s in (
        _std("plain", 101, background="plain", skin="light", noise_sigma=1.5),
        _std(
            "textured",
            102,
            background="fabric",
            pointing="up_right",
            finger_length_px=90.0,
            skin="medium",
            motion_blur=True,
            exposure=0.4,
            presses=("double", "single", "long", "single", "double"),
        ),
        _std(
            "cluttered",
            103,
            background="cluttered",
            finger_length_px=100.0,
            skin="tan",
            motion_blur=True,
            noise_sigma=2.5,
            presses=("single", "long", "double", "single", "double"),
        ),
        _std(
            "distractor",
            104,
            background="noise",
            finger_length_px=72.0,
            skin="olive",
            distractors=("hand", "blob", "moving"),
            region=(0.28, 0.38, 0.5, 0.62),
            rotation_deg=20.0,
        ),
        _std(
            "mirrored",
            105,
            background="plain",
            flex_sign=-1,
            pointing="left",
            finger_length_px=85.0,
            skin="brown",
            motion_blur=True,
            presses=("single", "double", "single", "long", "double"),
        ),
        _std(
            "lighting",
            106,
            background="wood",
            flex_sign=-1,
            pointing="up_left",
            finger_length_px=95.0,
            skin="porcelain",
            noise_sigma=3.5,
            lighting_drift=1.0,
            motion_blur=True,
        ),
        _std(
            "fast_blur",
            507,
            background="noise",
            finger_length_px=65.0,
            skin="dark",
            noise_sigma=2.5,
            motion_blur=True,
            exposure=0.8,
            motion_speed=2.5,
            press_speed=1.6,
            presses=("double", "single", "double", "single", "long", "double"),
        ),
        _std(
            "leave_return",
            108,
            background="plain",
            finger_length_px=80.0,
            skin="medium",
            motion_blur=True,
            leaves_view=True,
            presses=("single", "double", "long", "double"),
        ),
    )
}


def quick_scene(
    name: str = "plain", n_frames: int = 60, seed: int | None = None, **overrides: Any
) -> SceneSpec:
    """A short variant of a standard scene, for tests and demos.

    Parameters
    ----------
    name : str
        Key of :data:`STANDARD_SCENES`.
    n_frames : int
        Clip length in frames.
    seed : int or None
        Seed override (None keeps the standard scene's seed).
    **overrides
        Any other :class:`SceneSpec` field.
    """
    base = STANDARD_SCENES[name]
    kw: dict[str, Any] = {"n_frames": n_frames, **overrides}
    if seed is not None:
        kw["seed"] = seed
    return dataclasses.replace(base, **kw)

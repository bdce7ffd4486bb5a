"""Randomised scene families: every seed a different clip (issue 14).

The standard scenes (:data:`fingermouse.synth.STANDARD_SCENES`) are eight
fixed clips the tracker was built on. A *family* is instead a distribution
over :class:`~fingermouse.synth.SceneSpec`: :func:`family_scene` draws every
scene parameter (background, hand size and skin, which hand, pointing
direction, rotation and zoom range, presses and their depth and speed, speed
of the hand, leaving the view, noise, JPEG, frame rate, ...) from the
family's distribution with a generator seeded by the family and the seed, and
the scene itself is then rendered from its own seed as any scene is. The
ground truth is exact, as for every scene.

Families (all 640x480, 6 s):

* ``desk``: photo-like desks: wood of any colour (often skin-toned) with
  paper, mugs, pens, a keyboard, sticky notes, a phone; printed pages; a
  few thin strokes crossing the finger.
* ``skin_surfaces``: skin-coloured surroundings: skin-toned wood, a face
  behind the hand, bare forearms, and often a second hand, skin-coloured
  blobs or a moving skin-coloured object.
* ``clutter``: the cluttered, desk and paper backgrounds with 4-10 thin
  high-contrast lines and outlines drawn through the finger's path.
* ``camera``: what a webcam does: 15-60 fps, strong zoom (hand scale +-30-45%)
  and rotation (+-35-60 degrees), faster moves, long exposure blur, sensor
  noise, JPEG at quality 25-75, low light (gain 0.45-1), lighting drift.

In every family: finger length 55-115 px, any of the seven skin tones, the
right hand (flex_sign +1) or the left (-1, mirrored), a pointing direction
anywhere in a 105-degree fan, six presses (single, double, long) of depth
x0.8-1.2 and speed x0.7-1.6, and the hand leaving the view and coming back
in a third of the clips (half in ``camera``).

Seeds: :data:`TUNING_SEEDS` (0-19) are for looking at and tuning;
:data:`HELD_OUT_SEEDS` (1000-1019) are never to be tuned on and are
reported apart (``fingermouse eval --family NAME --seeds held-out``).
"""

from __future__ import annotations

import zlib
from typing import Any

import numpy as np

from fingermouse.synth.scenes import PRESS_KINDS, SceneSpec

#: The family names.
FAMILIES: tuple[str, ...] = ("desk", "skin_surfaces", "clutter", "camera")
#: Seeds for tuning and inspection.
TUNING_SEEDS: tuple[int, ...] = tuple(range(0, 20))
#: Seeds nobody tunes on: evaluated and reported apart from the tuning seeds.
HELD_OUT_SEEDS: tuple[int, ...] = tuple(range(1000, 1020))

_DURATION_S = 6.0
_SIZE = (640, 480)
_SKINS = ("porcelain", "light", "medium", "olive", "tan", "brown", "dark")


def _family_rng(family: str, seed: int) -> np.random.Generator:
    # crc32 rather than hash(): stable across processes and Python versions
    return np.random.default_rng([zlib.crc32(family.encode()), int(seed)])


def _common(rng: np.random.Generator) -> dict[str, Any]:
    """What every family draws: the hand, its moves and its presses."""
    flex_sign = int(rng.choice([1, -1]))
    right_deg = float(rng.uniform(-100.0, 5.0))  # right hand: right .. straight up
    pointing = right_deg if flex_sign == 1 else 180.0 - right_deg  # the mirror image
    n_presses = 6
    presses = tuple(str(rng.choice(PRESS_KINDS, p=[0.45, 0.35, 0.2])) for _ in range(n_presses))
    return {
        "flex_sign": flex_sign,
        "pointing": round(pointing if pointing <= 180.0 else pointing - 360.0, 2),
        "finger_length_px": round(float(rng.uniform(55.0, 115.0)), 1),
        "skin": str(rng.choice(_SKINS)),
        "presses": presses,
        "press_speed": round(float(rng.uniform(0.7, 1.6)), 3),
        "press_depth": round(float(rng.uniform(0.8, 1.2)), 3),
        "motion_speed": round(float(rng.uniform(0.7, 1.6)), 3),
        "motion_blur": bool(rng.random() < 0.8),
        "exposure": round(float(rng.uniform(0.3, 0.7)), 3),
        "noise_sigma": round(float(rng.uniform(1.0, 3.5)), 2),
        "rotation_deg": round(float(rng.uniform(15.0, 40.0)), 1),
        "scale_range": round(float(rng.uniform(0.1, 0.3)), 3),
        "leaves_view": bool(rng.random() < 1.0 / 3.0),
        "lighting_drift": round(float(rng.uniform(0.0, 0.4)), 3),
    }


def _desk(rng: np.random.Generator) -> dict[str, Any]:
    return {
        "background": str(rng.choice(["desk", "desk", "paper"])),
        "crossing_lines": int(rng.integers(0, 3)),
    }


def _skin_surfaces(rng: np.random.Generator) -> dict[str, Any]:
    kinds = [k for k in ("hand", "blob", "moving") if rng.random() < 0.45]
    return {
        "background": str(rng.choice(["skin_wood", "face", "arm"])),
        "distractors": tuple(kinds),
    }


def _clutter(rng: np.random.Generator) -> dict[str, Any]:
    return {
        "background": str(rng.choice(["cluttered", "cluttered", "desk", "paper"])),
        "crossing_lines": int(rng.integers(4, 11)),
    }


def _camera(rng: np.random.Generator) -> dict[str, Any]:
    return {
        "background": str(rng.choice(["plain", "noise", "wood", "fabric", "desk"])),
        "fps": float(rng.choice([15.0, 20.0, 24.0, 30.0, 48.0, 60.0])),
        "jpeg_quality": int(rng.integers(25, 76)),
        "noise_sigma": round(float(rng.uniform(2.0, 6.0)), 2),
        "gain": round(float(rng.uniform(0.45, 1.0)), 3),
        "lighting_drift": round(float(rng.uniform(0.0, 1.0)), 3),
        "scale_range": round(float(rng.uniform(0.3, 0.45)), 3),
        "rotation_deg": round(float(rng.uniform(35.0, 60.0)), 1),
        "motion_speed": round(float(rng.uniform(0.8, 1.5)), 3),
        "motion_blur": True,
        "exposure": round(float(rng.uniform(0.5, 0.9)), 3),
        "leaves_view": bool(rng.random() < 0.5),
    }


_DRAWS = {"desk": _desk, "skin_surfaces": _skin_surfaces, "clutter": _clutter, "camera": _camera}


def family_scene(
    family: str, seed: int, *, n_frames: int | None = None, **overrides: Any
) -> SceneSpec:
    """The scene of ``family`` for ``seed``: the same spec every time, a different one per seed.

    Parameters
    ----------
    family : str
        One of :data:`FAMILIES`.
    seed : int
        The family seed (:data:`TUNING_SEEDS`, :data:`HELD_OUT_SEEDS` or any other).
    n_frames : int, optional
        Clip length in frames (default 6 s at the drawn frame rate).
    **overrides
        Any :class:`SceneSpec` field, applied after the draw (e.g. a smaller
        ``width``/``height`` for tests).
    """
    if family not in _DRAWS:
        raise ValueError(f"unknown family {family!r}; use one of {FAMILIES}")
    rng = _family_rng(family, seed)
    kw = _common(rng) | _DRAWS[family](rng)
    fps = float(kw.pop("fps", 30.0))
    width, height = _SIZE
    kw |= {
        "name": f"{family}_{int(seed):04d}",
        # the scene's own seed (motion, appearance, noise): distinct per family and seed
        "seed": int(zlib.crc32(f"{family}/{int(seed)}".encode()) & 0x7FFFFFFF),
        "fps": fps,
        "n_frames": n_frames or max(1, round(_DURATION_S * fps)),
        "width": width,
        "height": height,
    }
    kw |= overrides
    return SceneSpec(**kw)


def parse_seeds(text: str) -> list[int]:
    """``tuning``, ``held-out``, ``A-B`` (inclusive), ``N`` or a comma list of those."""
    out: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        if part == "tuning":
            out += TUNING_SEEDS
        elif part in ("held-out", "heldout", "held_out"):
            out += HELD_OUT_SEEDS
        elif "-" in part:
            a, b = part.split("-", 1)
            try:
                lo, hi = int(a), int(b)
            except ValueError:
                raise ValueError(f"bad seed range {part!r}") from None
            if hi < lo:
                raise ValueError(f"empty seed range {part!r}")
            out += range(lo, hi + 1)
        else:
            try:
                out.append(int(part))
            except ValueError:
                raise ValueError(
                    f"seeds must be 'tuning', 'held-out', 'A-B', N or a comma list, not {part!r}"
                ) from None
    return out


def seed_set(seed: int) -> str:
    """``tuning``, ``held-out`` or ``other`` for a family seed."""
    if seed in TUNING_SEEDS:
        return "tuning"
    if seed in HELD_OUT_SEEDS:
        return "held-out"
    return "other"

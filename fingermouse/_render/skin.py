"""Skin tones and the skin test, light and the skin material, and the small
vector helpers the shapes use."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

F32 = np.float32

#: Skin tones, RGB (as one would read them off a photo), light to dark. They
#: are the colour of lit skin facing the light; shading darkens them.
SKIN_TONES_RGB: dict[str, tuple[int, int, int]] = {
    "porcelain": (241, 200, 178),
    "light": (228, 178, 150),
    "medium": (204, 146, 114),
    "olive": (192, 148, 108),
    "tan": (176, 120, 84),
    "brown": (138, 90, 62),
    "dark": (98, 64, 46),
}


def skin_bgr(name: str) -> np.ndarray:
    """BGR float32 colour of a named skin tone from :data:`SKIN_TONES_RGB`."""
    r, g, b = SKIN_TONES_RGB[name]
    return np.array([b, g, r], dtype=F32)


def is_skin_like(bgr: np.ndarray) -> bool:
    """Whether a BGR colour falls in the common YCrCb skin box.

    The box (Cr 133..173, Cb 77..127) is the usual one of skin detectors; it is
    used to keep background and clutter colours *out* of skin range (except
    where a scene wants skin-coloured distractors).
    """
    px = np.clip(np.asarray(bgr, dtype=float), 0, 255).astype(np.uint8).reshape(1, 1, 3)
    _, cr, cb = cv2.cvtColor(px, cv2.COLOR_BGR2YCrCb)[0, 0]
    return bool(128 <= cr <= 178 and 72 <= cb <= 132)


def skin_mask(frame: np.ndarray) -> np.ndarray:
    """Boolean mask of skin-coloured pixels (YCrCb box) of a BGR uint8 image."""
    ycc = cv2.cvtColor(frame, cv2.COLOR_BGR2YCrCb)
    cr = ycc[..., 1]
    cb = ycc[..., 2]
    return (cr >= 133) & (cr <= 173) & (cb >= 77) & (cb <= 127)


def smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    """Cubic Hermite step from 0 at ``e0`` to 1 at ``e1``."""
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def perp(d: np.ndarray) -> np.ndarray:
    """``d`` turned 90 degrees clockwise on screen (y down): ``(-dy, dx)``."""
    return np.array([-d[1], d[0]], dtype=float)


def unit(v: np.ndarray) -> np.ndarray:
    """``v`` scaled to unit length (``v`` itself when it is ~0)."""
    n = float(np.hypot(v[0], v[1]))
    return np.asarray(v, dtype=float) / n if n > 1e-12 else np.asarray(v, dtype=float)


# ---------------------------------------------------------------------------
# Light, material, skin appearance
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Light:
    """Directional light in screen space: ``(lx, ly, lz)``, z toward the camera."""

    direction: tuple[float, float, float]
    ambient: float = 0.36
    wrap: float = 0.35

    def vec(self) -> np.ndarray:
        v = np.asarray(self.direction, dtype=float)
        return v / np.linalg.norm(v)

    def to_local(self, d0: np.ndarray, n0: np.ndarray) -> Light:
        """The same light expressed in a frame with axes ``d0`` (x) and ``n0`` (y)."""
        v = self.vec()
        loc = (float(v[0] * d0[0] + v[1] * d0[1]), float(v[0] * n0[0] + v[1] * n0[1]), float(v[2]))
        return Light(loc, self.ambient, self.wrap)


@dataclass
class Skin:
    """Skin appearance of one hand.

    ``base`` is the BGR colour of lit skin, ``mottle`` low-amplitude
    sinusoidal colour variation attached to the body (rows of
    ``(f_along, f_across, phase, amplitude)``, frequencies per proximal
    length), ``nail`` the nail-plate colour.
    """

    base: np.ndarray
    mottle: np.ndarray
    nail: np.ndarray
    ks: float = 0.10
    shininess: float = 18.0

    @staticmethod
    def make(rng: np.random.Generator, base_bgr: np.ndarray) -> Skin:
        jitter = 1.0 + rng.uniform(-0.04, 0.04, size=3)
        base = np.clip(base_bgr * jitter, 0, 255).astype(F32)
        m = np.stack(
            [
                rng.uniform(1.0, 4.0, 3) * rng.choice([-1.0, 1.0], 3),
                rng.uniform(0.05, 0.35, 3),
                rng.uniform(0, 2 * np.pi, 3),
                rng.uniform(0.008, 0.02, 3),
            ],
            axis=1,
        ).astype(F32)
        nail = (0.5 * base + 0.5 * np.array([212, 205, 238], dtype=F32)).astype(F32)
        return Skin(base=base, mottle=m, nail=nail, ks=float(rng.uniform(0.07, 0.14)))

"""Imaging: lighting drift, sensor noise and the conversion to uint8 frames."""

from __future__ import annotations

from statistics import NormalDist

import cv2
import numpy as np

from fingermouse._render.skin import F32, smoothstep

# ---------------------------------------------------------------------------
# Imaging: lighting drift and sensor noise
# ---------------------------------------------------------------------------


class SmoothSignal:
    """Smooth random signal in [-1, 1]: a few sines with random periods and phases."""

    def __init__(self, rng: np.random.Generator, periods: tuple[float, float] = (2.0, 9.0)):
        k = 3
        self.freq = 1.0 / rng.uniform(periods[0], periods[1], k)
        self.phase = rng.uniform(0, 2 * np.pi, k)
        self.amp = rng.uniform(0.5, 1.0, k)
        self.amp /= self.amp.sum()

    def __call__(self, t: float) -> float:
        return float(np.sum(self.amp * np.sin(2 * np.pi * self.freq * t + self.phase)))


class Lighting:
    """Global gain/offset drift, white-balance drift and a slowly moving gradient.

    ``strength`` 0 means constant lighting (``apply`` does nothing).
    """

    def __init__(self, rng: np.random.Generator, strength: float, w: int, h: int, duration: float):
        self.strength = float(strength)
        self.gain = SmoothSignal(rng)
        self.offset = SmoothSignal(rng)
        self.chan = [SmoothSignal(rng, (3.0, 12.0)) for _ in range(3)]
        self.grad_amp = SmoothSignal(rng, (4.0, 12.0))
        self.grad_dir0 = rng.uniform(0, 2 * np.pi)
        self.grad_rate = rng.uniform(0.15, 0.4) * rng.choice([-1.0, 1.0])
        self.step_t = rng.uniform(0.3, 0.7) * duration
        self.step_amp = rng.uniform(0.1, 0.2) * rng.choice([-1.0, 1.0])
        self.xs = (np.arange(w, dtype=F32) - w / 2) / F32(0.5 * np.hypot(w, h))
        self.ys = (np.arange(h, dtype=F32) - h / 2) / F32(0.5 * np.hypot(w, h))

    def params(self, t: float) -> dict[str, float | list[float]]:
        s = self.strength
        step = self.step_amp * float(smoothstep(0.0, 1.0, np.asarray((t - self.step_t) / 0.6)))
        gain = 1.0 + s * (0.28 * self.gain(t) + step)
        return {
            "gain": gain,
            "offset": s * 10.0 * self.offset(t),
            "chan": [1.0 + s * 0.05 * c(t) for c in self.chan],
            "grad": s * 0.3 * (0.6 + 0.4 * self.grad_amp(t)),
            "grad_dir": self.grad_dir0 + self.grad_rate * t,
        }

    def apply(self, frame: np.ndarray, t: float) -> None:
        if self.strength <= 0:
            return
        p = self.params(t)
        g = F32(p["grad"])
        ang = float(p["grad_dir"])
        fieldv = (
            F32(1.0)
            + g * F32(np.cos(ang)) * self.xs[None, :]
            + g * F32(np.sin(ang)) * self.ys[:, None]
        )
        fieldv *= F32(p["gain"])
        ch = p["chan"]
        g3 = cv2.merge([fieldv * F32(ch[0]), fieldv * F32(ch[1]), fieldv * F32(ch[2])])
        np.multiply(frame, g3, out=frame)
        frame += F32(p["offset"])


class SensorNoise:
    """Per-pixel Gaussian noise with a given sigma (grey levels).

    Drawn as random bytes mapped through the Gaussian quantile table (256
    levels, +-2.9 sigma), which is ~4x faster than ``standard_normal`` and
    indistinguishable after 8-bit quantisation.
    """

    def __init__(self, rng: np.random.Generator, sigma: float):
        self.rng = rng
        self.sigma = float(sigma)
        nd = NormalDist()
        self.lut = np.array(
            [self.sigma * nd.inv_cdf((i + 0.5) / 256.0) + 0.5 for i in range(256)], dtype=F32
        )

    def apply(self, frame: np.ndarray) -> None:
        if self.sigma <= 0:
            frame += F32(0.5)
            return
        h, w, c = frame.shape
        b = np.frombuffer(self.rng.bytes(h * w * c), dtype=np.uint8).reshape(h, w, c)
        frame += cv2.LUT(b, self.lut)


def to_uint8(frame: np.ndarray) -> np.ndarray:
    """Clip a float frame to [0, 255] and truncate to uint8 (noise adds the +0.5)."""
    np.clip(frame, 0.0, 255.0, out=frame)
    return frame.astype(np.uint8)


def jpeg_roundtrip(frame: np.ndarray, quality: int) -> np.ndarray:
    """``frame`` (uint8 BGR) encoded as JPEG at ``quality`` and decoded again."""
    ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)

"""Helpers several test modules share (not a test module)."""

from pathlib import Path

import cv2
import numpy as np

#: the real footage and gait data beside the project (absent on some machines)
SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def gone(pid: int) -> bool:
    """True when process ``pid`` has exited (or is a zombie of someone else)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return True
    return stat.rsplit(")", 1)[1].split()[0] not in "RSDT"


def texture(
    rng: np.random.Generator,
    shape: tuple[int, int],
    lo: float,
    hi: float,
    discs: int,
    max_radius: int,
    disc_range: tuple[float, float] | None = None,
) -> np.ndarray:
    """Procedural texture, uint8: band-pass noise at three scales scaled to
    [lo, hi], plus ``discs`` discs of radius 4 to ``max_radius`` (exclusive)
    whose grey levels are drawn from ``disc_range`` (default [lo, hi])."""
    img = np.zeros(shape, np.float32)
    for sigma, weight in ((1.0, 0.3), (3.0, 0.5), (8.0, 1.0)):
        noise = rng.standard_normal(shape).astype(np.float32)
        img += weight * sigma * cv2.GaussianBlur(noise, (0, 0), sigma)
    img = cv2.normalize(img, None, lo, hi, cv2.NORM_MINMAX)
    rows, cols = shape
    a, b = disc_range if disc_range is not None else (lo, hi)
    for _ in range(discs):
        centre = (int(rng.integers(0, cols)), int(rng.integers(0, rows)))
        cv2.circle(img, centre, int(rng.integers(4, max_radius)), float(rng.uniform(a, b)), -1)
    return np.clip(img, 0, 255).astype(np.uint8)

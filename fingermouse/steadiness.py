"""Cursor steadiness: jitter of the filtered cursor against the raw PIP, and lag.

Two clips are made from frame 0 of a generated scene rendered without sensor
noise, so that the truth is known exactly:

* **still** — the same frame every time with fresh Gaussian sensor noise
  (270 frames, the first 60 left out while the filters settle): any motion
  of the tracked PIP is jitter;
* **moving** — the same 60 still frames, then the frame translated by a
  constant velocity (px/frame), with noise, until the finger has moved 150 px
  (it stays in view): in steady state the cursor's smoothing trails the raw
  PIP by a constant offset, and lag = offset / velocity (frames), averaged
  over the second half of the motion (after the start of the move).

``fingermouse eval`` prints both figures (target: jitter reduced at least 5×,
lag under 2 frames).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from fingermouse import synth
from fingermouse.cursor import PointFilter, default_point_filter
from fingermouse.geometry import JOINT_NAMES
from fingermouse.tracker import FingerTracker, TrackerParams


@dataclass(frozen=True)
class Steadiness:
    raw_std_px: float
    filtered_std_px: float
    lag_frames: float

    @property
    def ratio(self) -> float:
        return self.raw_std_px / max(self.filtered_std_px, 1e-9)

    def line(self) -> str:
        ratio = f"x{self.ratio:.1f}" if self.ratio < 100 else "over x100"
        return (
            f"cursor steadiness: raw PIP std {self.raw_std_px:.2f} px, filtered "
            f"{self.filtered_std_px:.2f} px ({ratio} steadier); lag on a moving "
            f"finger {self.lag_frames:.2f} frames"
        )


def measure_steadiness(
    scene: str = "plain",
    frames: int = 270,
    noise_sigma: float = 3.0,
    speed_px: float = 3.0,
    fps: float = 30.0,
    seed: int = 0,
    params: TrackerParams | None = None,
    point_filter: Callable[[], PointFilter] = default_point_filter,
) -> Steadiness:
    """Jitter (still clip) and lag (moving clip) of the cursor's smoothing
    (``point_filter()``, default the cursor's own:
    :class:`~fingermouse.cursor.HoldFilter`, a hold while the finger is still
    and One Euro while it moves)."""
    spec = synth.quick_scene(scene, n_frames=2, noise_sigma=0.0)
    truth = synth.generate_truth(spec)
    base = next(iter(synth.render_frames(spec, truth)))
    init = {k: truth[0][k] for k in JOINT_NAMES}
    rng = np.random.default_rng(seed)
    warm = 60  # 2 s: the One Euro filter (time constant 1.6 s at rest) settles first

    def run(shift_per_frame: float, n_frames: int) -> tuple[np.ndarray, np.ndarray]:
        tracker = FingerTracker(params)
        tracker.initialize(base, init, truth[0]["flex_sign"])
        smoother = point_filter()
        raw, filtered = [], []
        for k in range(1, n_frames):
            # still while the filters settle, then moving
            m = np.float32([[1, 0, shift_per_frame * max(0, k - warm)], [0, 1, 0]])
            frame = cv2.warpAffine(base, m, base.shape[1::-1], borderMode=cv2.BORDER_REPLICATE)
            noisy = np.clip(frame + rng.normal(0, noise_sigma, frame.shape), 0, 255)
            state = tracker.update(noisy.astype(np.uint8), k / fps)
            raw.append(state.cursor)
            filtered.append(smoother.filter(state.cursor, k / fps))
        return np.array(raw)[warm:], np.array(filtered)[warm:]

    raw, filtered = run(0.0, frames)
    raw_std = float(np.linalg.norm(raw.std(axis=0)))
    filt_std = float(np.linalg.norm(filtered.std(axis=0)))
    # the moving clip stops when the finger has moved 150 px (it stays in view);
    # the lag is the steady state's, over the second half of the motion
    moving = int(150 / max(speed_px, 1e-9))
    raw_m, filt_m = run(speed_px, warm + 1 + moving)
    steady = slice(moving // 2, None)
    offset = raw_m[steady, 0] - filt_m[steady, 0]
    lag = float(np.mean(offset) / speed_px) if speed_px else 0.0
    return Steadiness(raw_std, filt_std, lag)

"""A noisy frame takes the fingertip cue's weight down (``LikelihoodParams.noisy_above``).

The fingertip cue is the luminance gradient at three single pixels across
the tip; sensor noise raises the gradient everywhere and takes half of the
cue's margin on a noisy copy of the real ``cam0_test`` clip (the side edges
lose 29 %, the skin colour 11 %; docs/benchmarks.md, "Session 16: the
re-search over the hand's scale; which cue noise takes"). Halving its
weight everywhere helped that copy (cam0, seeds 0-4: 0.923 -> 0.959) and
cost ``fast_blur`` at 15 fps 0.908 -> 0.824 (session 17), where the tip
anchors the chain in fast blurred moves. So the weight falls only on footage
measured noisy: :func:`noise_sigma` of the first frame (and of a restart's)
``noisy_above`` grey levels or more. Measured: the real clips 0.1-0.6, their
noisy copies (``tools/look_eval.py finger DIR --look noisy``) 5.7, the
standard scenes 1.1-2.5, the scene families 0.0-2.6 (the camera family's
noise is smoothed by its JPEG).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:  # (the tracker imports this module)
    from fingermouse.params import TrackerParams
    from fingermouse.tracker import FingerTracker

#: the Laplacian difference of Immerkaer (1996): zero on any plane of grey
#: levels, 36 sigma^2 in variance on Gaussian noise of std sigma
_KERNEL = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], dtype=np.float32)


def noise_sigma(frame: np.ndarray) -> float:
    """The std (grey levels) of Gaussian noise in a BGR uint8 ``frame``:
    Immerkaer's estimate, the mean absolute response to :data:`_KERNEL`
    times sqrt(pi/2) / 6 (edges add a little)."""
    gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).astype(np.float32)
    response = np.abs(cv2.filter2D(gray, -1, _KERNEL))[1:-1, 1:-1]
    return float(math.sqrt(math.pi / 2.0) * response.mean() / 6.0)


def for_noise(params: TrackerParams, sigma: float) -> TrackerParams:
    """``params`` for a frame of noise ``sigma``: the fingertip weight
    ``w_tip_noisy`` from ``noisy_above`` grey levels (0: never), else as given."""
    lp = params.likelihood
    if lp.noisy_above <= 0 or sigma < lp.noisy_above:
        return params
    return replace(params, likelihood=replace(lp, w_tip=lp.w_tip_noisy))


def settings_for_start(tracker: FingerTracker, frame: np.ndarray) -> TrackerParams:
    """The settings ``tracker`` tracks with from ``frame`` on (a start or a
    restart): its given settings (``tracker.given_params``) for this frame's
    noise, which it keeps as ``tracker.noise_sigma``."""
    tracker.noise_sigma = noise_sigma(frame)
    return for_noise(tracker.given_params, tracker.noise_sigma)

"""Per-frame series helpers shared by the capture stages: running statistics, gap filling.

Conventions: a series has one row per frame (axis 0); windows are in frames.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["shifted_running_mean", "running_median", "interp_missing"]


def shifted_running_mean(x: ArrayLike, window: float) -> NDArray[np.float64]:
    """Running mean over whole windows, shifted inwards at the ends of the series.

    Frame ``i`` gets the mean of the ``w = 2 h + 1`` frames starting at
    ``clip(i - h, 0, N - w)`` with ``h = round(window / 2)`` (and ``w`` at
    most ``N``): near the ends the window is moved inwards rather than cut,
    so that every value averages the same number of frames (a cut window
    would keep part of a periodic variation, e.g. the pose-dependent part of
    the recognition's alignment).

    Parameters
    ----------
    x : (N,) or (N, K) array_like
        The series.
    window : float
        Window length, frames; ``h = 0`` (a window under 1 frame) returns a
        copy of ``x``.

    Returns
    -------
    ndarray of float64, the shape of ``x``

    Examples
    --------
    >>> shifted_running_mean([0.0, 3.0, 6.0, 9.0], 2)
    array([3., 3., 6., 6.])
    """
    a = np.asarray(x, dtype=float)
    n = a.shape[0]
    half = max(int(round(float(window) / 2)), 0)
    if n == 0 or half == 0:
        return a.copy()
    width = min(2 * half + 1, n)
    c = np.cumsum(np.concatenate([np.zeros((1, *a.shape[1:])), a]), axis=0)
    lo = np.clip(np.arange(n) - half, 0, n - width)
    out: NDArray[np.float64] = (c[lo + width] - c[lo]) / width
    return out


def running_median(x: NDArray[np.float64], window: int) -> NDArray[np.float64]:
    """Median over ``window`` frames centred on each frame (cut at the ends).

    Examples
    --------
    >>> running_median(np.array([1.0, 9.0, 2.0, 3.0]), 3)
    array([5. , 2. , 3. , 2.5])
    """
    n = x.shape[0]
    half = max(window // 2, 0)
    out = np.empty(n)
    for i in range(n):
        out[i] = float(np.median(x[max(0, i - half) : i + half + 1]))
    return out


def interp_missing(values: NDArray[np.float64], known: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Linear interpolation of ``values`` over the frames where ``known`` is False.

    Before the first and after the last known frame the nearest known value
    is kept; with no known frame, a copy of ``values``.

    Examples
    --------
    >>> interp_missing(np.array([1.0, 0.0, 3.0, 0.0]), np.array([True, False, True, False]))
    array([1., 2., 3., 3.])
    """
    t = np.arange(values.shape[0], dtype=float)
    if not known.any():
        return values.copy()
    out: NDArray[np.float64] = np.interp(t, t[known], values[known])
    return out

"""Annealing schedules as pure functions."""

from __future__ import annotations

import numpy as np

from svmap import _kernels


def hyperbolic_temperatures(t_max: np.ndarray, steps: int) -> list[np.ndarray]:
    """Paper's schedule: T_m = T_max / m for m = 1..steps (per dimension).

    Each is :func:`svmap._kernels.hyperbolic_temperature`, which the fused
    kernels inline (``SVMAP`` uses this list in its own loop), so there is one
    definition of the schedule.

    Parameters
    ----------
    t_max : (d,) array_like of float
        Temperatures (variances of the Gaussian, Sigma = diag(T)) at m = 1.
    steps : int
        Number M of annealing steps.
    """
    t_max = np.asarray(t_max, dtype=float)
    if steps < 1:
        raise ValueError("steps must be >= 1")
    return [_kernels.hyperbolic_temperature(t_max, m) for m in range(1, steps + 1)]


def iterations_per_step(steps: int, first: int, later: int) -> list[int]:
    """Gaussian mean-field iterations at each step: ``first`` at m = 1, then ``later``."""
    return [first] + [later] * (steps - 1)

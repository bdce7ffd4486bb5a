"""Resampling schemes, registered by name: ``resample(scheme, log_w, n, rng)``.

Each scheme draws its uniforms from the ``numpy.random.Generator`` passed in
and hands them to the deterministic inverse-CDF kernel.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from svmap import _kernels

_SCHEMES: dict[str, Callable[[int, np.random.Generator], np.ndarray]] = {
    # one uniform, evenly spaced: lowest variance, the default
    "systematic": lambda n, rng: (rng.random() + np.arange(n)) / n,
    # one uniform per stratum
    "stratified": lambda n, rng: (rng.random(n) + np.arange(n)) / n,
    # independent uniforms, sorted
    "multinomial": lambda n, rng: np.sort(rng.random(n)),
}


def schemes() -> tuple[str, ...]:
    """Names of the registered schemes."""
    return tuple(_SCHEMES)


def resample(scheme: str, log_w: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Ancestor indices (n,) drawn in proportion to ``exp(log_w)``.

    Parameters
    ----------
    scheme : str
        One of :func:`schemes`.
    log_w : (L,) ndarray of float
        Normalised log weights.
    n : int
        Number of indices to draw.
    rng : numpy.random.Generator
    """
    return ancestors(draw_uniforms(scheme, n, rng), log_w)


def draw_uniforms(scheme: str, n: int, rng: np.random.Generator) -> np.ndarray:
    """The sorted uniforms (n,) in [0, 1) with which ``scheme`` picks n ancestors."""
    try:
        return _SCHEMES[scheme](n, rng)
    except KeyError:
        raise ValueError(f"unknown resampling scheme {scheme!r}; known: {schemes()}") from None


def ancestors(uniforms: np.ndarray, log_w: np.ndarray) -> np.ndarray:
    """Ancestor indices picked by sorted ``uniforms`` under normalised ``log_w``."""
    return _kernels.inverse_cdf(uniforms, np.ascontiguousarray(log_w, dtype=float))

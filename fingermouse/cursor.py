"""From the tracked cursor point (the PIP joint, image pixels) to the screen.

Two parts, both pure (no I/O):

* :class:`OneEuroFilter` -- the 1 euro filter of Casiez, Roussel & Vogel
  (CHI 2012), exactly as in the paper's pseudo-code, on arrays (each
  coordinate filtered on its own, as in the paper), with timestamps in
  seconds.
* :class:`HoldFilter` -- the default point filter: One Euro while the finger
  moves, and a *hold* while it is still. The pointer is frozen until the
  finger leaves a zone shaped like the tracker's own measured jitter (an
  ellipse of ``k`` robust standard deviations), so the slow wander of the
  tracked point on a still finger does not reach the pointer.
* :class:`CursorMapper` -- filters the point and maps it to screen pixels,
  either *absolute* (an active zone of the camera image is stretched over the
  screen, clamped, optionally mirrored in x) or *relative* (gain times the
  filtered displacement, with optional acceleration, like a mouse). It
  *freezes* the output on request (:meth:`CursorMapper.freeze` /
  :meth:`CursorMapper.unfreeze`): while frozen the returned position does not
  change and the filter is paused, so bending the finger to click does not
  move the pointer. :class:`fingermouse.gestures.FingerMouse` decides when.

Defaults and the measurements behind them are in ``docs/gestures.md``.

References
----------
.. [1] G. Casiez, N. Roussel, D. Vogel, "1 euro filter: a simple speed-based
   low-pass filter for noisy input in interactive systems", CHI 2012,
   pp. 2527-2530.
"""

from __future__ import annotations

import copy
import math
from collections import deque
from collections.abc import Sequence
from typing import Protocol

import numpy as np

__all__ = [
    "CursorMapper",
    "IdentityFilter",
    "LowPassFilter",
    "OneEuroFilter",
    "DeadbandFilter",
    "HoldFilter",
    "default_point_filter",
    "jitter_covariance",
    "PointFilter",
    "smoothing_factor",
]

#: 1 euro defaults, for points in *image pixels* at camera frame rates; chosen
#: by measurement (docs/gestures.md, "Cursor filter"): on a still point with
#: 1 px white noise at 30 fps the jitter std drops 6.6x, and a 200 px/s ramp
#: lags 1.1 frames (37 ms).
DEFAULT_MIN_CUTOFF_HZ = 0.1
DEFAULT_BETA = 0.01
DEFAULT_D_CUTOFF_HZ = 0.5
#: dead zone (image px) after the One Euro filter, and the speed (image px/s)
#: at which it is halved; measured with ``fingermouse.steadiness``
#: (docs/gestures.md)
DEFAULT_DEADBAND_PX = 1.5
DEFAULT_DEADBAND_FADE_PX_S = 20.0
#: :class:`HoldFilter` (the default point filter): size of the hold zone in
#: robust standard deviations of the measured jitter, the zone (in those
#: units) that a point must stay in for ``DEFAULT_HOLD_AFTER_S`` to start a
#: hold, the jitter assumed before any has been measured (image px), the
#: floor added to the measured jitter (image px) and the cap on the zone's
#: semi-axes (image px). Chosen with ``fingermouse.steadiness``'s clips and
#: synthetic jitter (docs/gestures.md, "HoldFilter").
DEFAULT_HOLD_K = 5.5
DEFAULT_HOLD_ENTER_K = 2.0
DEFAULT_HOLD_AFTER_S = 0.5
DEFAULT_HOLD_SIGMA0_PX = 1.5
DEFAULT_HOLD_SIGMA_MIN_PX = 0.3
DEFAULT_HOLD_MAX_RADIUS_PX = 15.0
#: beta of the One Euro filter that gives the pointer while it moves (the
#: hold takes care of the jitter at rest, so it can lag less than the
#: default's 0.01: 0.9 frames instead of 1.8 at 90 px/s)
DEFAULT_HOLD_MOVING_BETA = 0.03


def smoothing_factor(te: float, cutoff: float | np.ndarray) -> float | np.ndarray:
    """Smoothing factor of a first-order low-pass filter (paper, ``alpha``).

    Parameters
    ----------
    te : float
        Sampling period (s).
    cutoff : float or ndarray
        Cutoff frequency (Hz), > 0.

    Returns
    -------
    float or ndarray
        ``alpha = 1 / (1 + tau / te)`` with ``tau = 1 / (2 pi cutoff)``.
    """
    tau = 1.0 / (2.0 * math.pi * cutoff)  # tau = 1 / (2 pi f_c)
    return 1.0 / (1.0 + tau / te)  # alpha = 1 / (1 + tau / T_e)


class LowPassFilter:
    """Exponential smoothing ``x_hat = alpha x + (1 - alpha) x_hat_prev``.

    The first sample passes through unchanged (paper, ``LowPassFilter``).
    """

    def __init__(self) -> None:
        self.hat_x_prev: np.ndarray | None = None

    def filter(self, x: np.ndarray, alpha: float | np.ndarray) -> np.ndarray:
        """Filter one sample ``x`` with smoothing factor ``alpha`` in (0, 1]."""
        if self.hat_x_prev is None:
            hat_x = np.array(x, dtype=float)
        else:
            hat_x = alpha * x + (1.0 - alpha) * self.hat_x_prev  # x^ = a x + (1 - a) x^_prev
        self.hat_x_prev = hat_x
        return hat_x

    def reset(self) -> None:
        """Forget the state: the next sample passes through."""
        self.hat_x_prev = None


class PointFilter(Protocol):
    """What :class:`CursorMapper` needs from a point filter."""

    def filter(self, x: np.ndarray, t: float) -> np.ndarray:
        """Filtered value of sample ``x`` taken at time ``t`` (s)."""
        ...

    def reset(self) -> None:
        """Forget all state."""
        ...


class IdentityFilter:
    """A point filter that does nothing (to switch smoothing off)."""

    def filter(self, x: np.ndarray, t: float) -> np.ndarray:
        """Return ``x`` as a float array."""
        return np.array(x, dtype=float)

    def reset(self) -> None:
        """Nothing to forget."""


class OneEuroFilter:
    """The 1 euro filter [1]_ for scalars or arrays (each element on its own).

    The cutoff of a first-order low-pass filter rises with speed:
    ``f_c = min_cutoff + beta * |dx_hat|``, where ``dx_hat`` is the
    derivative of the signal, itself low-passed at ``d_cutoff``. Slow motion
    is smoothed hard (no jitter), fast motion lightly (little lag).

    Parameters
    ----------
    min_cutoff : float
        Minimum cutoff frequency (Hz), > 0.
    beta : float
        Speed coefficient (1 / signal unit), >= 0. The default is for image
        pixels; multiply it by the inverse scale if you filter other units.
    d_cutoff : float
        Cutoff frequency (Hz) of the derivative's low-pass filter, > 0.

    Notes
    -----
    The algorithm of the paper, line by line: on the first sample
    ``dx = 0``; afterwards ``rate = 1 / (t - t_prev)`` and
    ``dx = (x - x_hat_prev) * rate``, where ``x_hat_prev`` is the previous
    *filtered* value; ``edx = LPF_d(dx, alpha(rate, d_cutoff))``;
    ``cutoff = min_cutoff + beta * |edx|``; return
    ``LPF_x(x, alpha(rate, cutoff))``.

    Examples
    --------
    >>> f = OneEuroFilter(min_cutoff=1.0, beta=0.0)
    >>> float(f.filter(0.0, 0.0)), round(float(f.filter(1.0, 0.1)), 4)
    (0.0, 0.3859)
    """

    def __init__(
        self,
        min_cutoff: float = DEFAULT_MIN_CUTOFF_HZ,
        beta: float = DEFAULT_BETA,
        d_cutoff: float = DEFAULT_D_CUTOFF_HZ,
    ) -> None:
        if min_cutoff <= 0 or d_cutoff <= 0:
            raise ValueError("min_cutoff and d_cutoff must be > 0 (Hz)")
        if beta < 0:
            raise ValueError("beta must be >= 0")
        self.min_cutoff = float(min_cutoff)
        self.beta = float(beta)
        self.d_cutoff = float(d_cutoff)
        self._x = LowPassFilter()
        self._dx = LowPassFilter()
        self._t_prev: float | None = None

    def filter(self, x: float | np.ndarray, t: float) -> np.ndarray:
        """Filter the sample ``x`` taken at time ``t``.

        Parameters
        ----------
        x : float or ndarray
            The sample; its shape must not change between calls.
        t : float
            Timestamp (s), strictly increasing.

        Returns
        -------
        ndarray of float
            The filtered value, same shape as ``x``.
        """
        x = np.array(x, dtype=float)
        t = float(t)
        if self._t_prev is None or self._x.hat_x_prev is None:
            dx = np.zeros_like(x)  # first sample: dx = 0
            te = 1.0  # unused: both low-pass filters pass their first sample
        else:
            te = t - self._t_prev
            if not te > 0:
                raise ValueError(f"timestamps must increase: {t} after {self._t_prev}")
            dx = (x - self._x.hat_x_prev) / te  # dx = (x - x^_prev) * rate
        self._t_prev = t
        edx = self._dx.filter(dx, smoothing_factor(te, self.d_cutoff))
        cutoff = self.min_cutoff + self.beta * np.abs(edx)  # f_c = f_c,min + beta |dx^|
        return self._x.filter(x, smoothing_factor(te, cutoff))

    def reset(self) -> None:
        """Forget the state: the next sample passes through."""
        self._x.reset()
        self._dx.reset()
        self._t_prev = None


class DeadbandFilter:
    """A dead zone after another point filter.

    The output stays where it is while the inner filter's output moves within
    ``radius`` of it; beyond, it follows at that distance. The tracker's
    residual jitter on a still finger (a slow wander along the finger, below
    what a low-pass filter can remove without lag) then does not reach the
    pointer. With ``fade_speed`` the zone shrinks as the point moves,
    ``radius / (1 + (speed / fade_speed)^2)`` (speed: of the inner output,
    smoothed over ``speed_tau`` s), so a moving pointer does not trail by the
    radius; without, it trails by up to ``radius``.

    Parameters
    ----------
    inner : PointFilter, optional
        Default :class:`OneEuroFilter` with its defaults.
    radius : float
        Dead-zone radius in the units of the points (image px), >= 0.
    fade_speed : float or None
        Speed (units/s) at which the radius is halved; None: a fixed radius.
    speed_tau : float
        Time constant (s) of the speed estimate, > 0.

    Examples
    --------
    >>> f = DeadbandFilter(IdentityFilter(), radius=1.0)
    >>> [f.filter([x, 0.0], t).tolist() for t, x in enumerate([0.0, 0.5, 3.0])]
    [[0.0, 0.0], [0.0, 0.0], [2.0, 0.0]]
    """

    def __init__(
        self,
        inner: PointFilter | None = None,
        radius: float = DEFAULT_DEADBAND_PX,
        fade_speed: float | None = None,
        speed_tau: float = 0.1,
    ) -> None:
        if not radius >= 0:
            raise ValueError("radius must be >= 0")
        if fade_speed is not None and not fade_speed > 0:
            raise ValueError("fade_speed must be > 0 (or None)")
        if not speed_tau > 0:
            raise ValueError("speed_tau must be > 0")
        self.inner: PointFilter = inner if inner is not None else OneEuroFilter()
        self.radius = float(radius)
        self.fade_speed = None if fade_speed is None else float(fade_speed)
        self.speed_tau = float(speed_tau)
        self._out: np.ndarray | None = None
        self._last: tuple[float, np.ndarray] | None = None  # (t, inner output)
        self._speed = 0.0

    def filter(self, x: float | np.ndarray, t: float) -> np.ndarray:
        """The held (or newly moved) output for sample ``x`` at time ``t`` (s)."""
        y = np.asarray(self.inner.filter(x, t), dtype=float)
        radius = self.radius
        if self.fade_speed is not None:
            if self._last is not None and t > self._last[0] and self._last[1].shape == y.shape:
                dt = t - self._last[0]
                speed = float(np.linalg.norm(y - self._last[1])) / dt
                a = dt / (self.speed_tau + dt)
                self._speed += a * (speed - self._speed)
            self._last = (float(t), y.copy())
            radius /= 1.0 + (self._speed / self.fade_speed) ** 2
        if self._out is None or self._out.shape != y.shape:
            self._out = y.copy()
        else:
            gap = y - self._out
            dist = float(np.linalg.norm(gap))
            if dist > radius:
                self._out = self._out + gap * (1.0 - radius / dist)
        return self._out.copy()

    def reset(self) -> None:
        """Forget the state: the next sample passes through."""
        self.inner.reset()
        self._out = None
        self._last = None
        self._speed = 0.0


#: HoldFilter measures the jitter at most this often (s)
_EST_PERIOD_S = 0.1


def _spd_log(m: np.ndarray) -> np.ndarray:
    """Matrix logarithm of a symmetric positive definite matrix."""
    w, v = np.linalg.eigh(m)
    return np.asarray((v * np.log(np.maximum(w, 1e-300))) @ v.T)


def _spd_exp(m: np.ndarray) -> np.ndarray:
    """Matrix exponential of a symmetric matrix."""
    w, v = np.linalg.eigh((m + m.T) / 2.0)
    return np.asarray((v * np.exp(w)) @ v.T)


def jitter_covariance(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Robust 2x2 covariance of the jitter of points ``p`` taken at times ``t``.

    A steady drift is removed first (slope: the median of the slopes between
    points half the window apart), so a finger creeping slowly does not pass
    for jitter. Then the residuals' spread is measured along their principal
    axes with the median absolute deviation (x 1.4826, the standard deviation
    for Gaussian jitter), so that rare tracker glitches and a minority of
    samples that are really motion do not count.

    Parameters
    ----------
    t : (n,) ndarray
        Timestamps (s), increasing.
    p : (n, 2) ndarray
        Points.

    Returns
    -------
    (2, 2) ndarray
        Symmetric, positive semi-definite.
    """
    p = np.asarray(p, dtype=float)
    t = np.asarray(t, dtype=float)
    n = len(p)
    if n >= 4:
        h = n // 2
        slope = np.median((p[h:] - p[: n - h]) / (t[h:] - t[: n - h])[:, None], axis=0)
        p = p - slope * (t - t.mean())[:, None]
    q = p - np.median(p, axis=0)
    # principal axes of the residuals, clipped at 3 MADs so glitches do not tilt them
    s = 1.4826 * np.median(np.abs(q), axis=0) + 1e-12
    qc = np.clip(q, -3.0 * s, 3.0 * s)
    _, axes = np.linalg.eigh(qc.T @ qc)
    proj = q @ axes
    sig = 1.4826 * np.median(np.abs(proj - np.median(proj, axis=0)), axis=0)
    return np.asarray((axes * sig**2) @ axes.T)


class HoldFilter:
    """Hold the pointer still while the finger is still; One Euro while it moves.

    Why: the tracked point of a finger held still does not jitter like white
    noise. It wanders slowly along the finger (std 1-2 px, excursions of 3-5 px
    that last up to a second, the odd tracker glitch), i.e. at the
    frequencies of deliberate motion, so any low-pass filter (the One Euro
    filter, a dead zone of fixed size after it) either lets it through or
    lags. A still finger is told from a moving one instead, with hysteresis:

    * **moving**: the output is the ``moving`` filter's (default: the
      ``inner`` filter's; :func:`default_point_filter` uses a One Euro filter
      with a larger beta, which lags less). Once the ``inner`` output (One
      Euro, smoothed hard at rest) has stayed, for ``hold_after`` s, within
      ``enter_k`` jitter standard deviations of where it is now, the filter
      **holds**.
    * **holding**: the output does not move (during the first ``settle_s``
      of a hold it glides, time constant ``settle_tau``, onto the median of
      the raw points since the hold began, so it rests on the finger rather
      than where the motion stopped). It stays held until the inner output
      leaves the *hold zone* around it: the ellipse of ``k`` jitter standard
      deviations, i.e. ``g^T Z^-1 g > k^2`` for the offset ``g``, with
      ``Z = C + sigma_min^2 I`` (semi-axes capped at ``max_radius``), and the
      median of the raw points of the last ``2 glitch_s`` is out too. Then it
      moves again, catching up with the moving output without a jump: it
      trails it by at most a distance that starts at the offset at release
      and decays with time constant ``release_tau``.

    ``C`` is the *measured* jitter covariance (:func:`jitter_covariance`) of
    the raw points of the current hold that are at least ``lag_s`` old (so a
    motion that has just begun cannot widen the zone it has to leave), over
    at most ``window_s``, pooled with what earlier holds measured (weight
    ``prior_s`` at the start, then their hold durations up to ``pool_s``; a
    duration-weighted mean of the matrix logarithms, so each direction of
    the zone shrinks to its measured size within seconds). Before any
    measurement it is ``sigma0^2 I``. The zone therefore takes
    the jitter's own size and shape: long along the finger, where the
    tracker wanders, and tight across it, so a small move across the
    finger still moves the pointer.

    Costs: a deliberate move smaller than the zone (``k`` jitter standard
    deviations in that direction) does not move the pointer; a motion
    slower than about ``2 enter_k`` standard deviations per ``hold_after``
    can start a hold and is then followed in steps of about the zone's size.

    Parameters
    ----------
    inner : PointFilter, optional
        The signal that is tested against the zone (and the output while
        moving, unless ``moving`` is given); default :class:`OneEuroFilter`
        with its defaults.
    moving : PointFilter, optional
        The output while moving; default: ``inner``'s. Both are fed every
        sample.
    k : float
        Size of the hold zone, in jitter standard deviations, > 0.
    enter_k : float
        The inner output must stay within this many standard deviations of
        its latest value for ``hold_after`` s to start a hold, in (0, k].
    hold_after : float
        Time (s) the finger must look still before a hold starts, > 0.
    sigma0 : float
        Jitter standard deviation (units of the points, image px) assumed
        before any has been measured, > 0.
    sigma_min : float
        Added in quadrature to the measured jitter (units of the points),
        >= 0: the zone is at least ``k * sigma_min`` in every direction.
    max_radius : float
        Cap on the zone's semi-axes (units of the points), > 0: beyond
        ``max_radius / k`` of measured jitter the pointer is no longer held
        completely, but never sticks further than this from the finger.
    release_tau : float
        Time constant (s) of the catch-up after a hold, > 0.
    settle_s, settle_tau : float
        Duration (s, >= 0) and time constant (s, > 0) of the glide onto the
        median of the points at the start of a hold.
    window_s, lag_s, min_est_s : float
        The jitter is measured over at most ``window_s`` s of a hold, from
        points at least ``lag_s`` s old, once there are ``min_est_s`` s of
        them (all > 0 except ``lag_s`` >= 0).
    prior_s, pool_s : float
        Weight (s of data) of ``sigma0`` against the first measurement, and
        the most that earlier holds' measurements weigh (s), both > 0.
    glitch_s : float
        A hold is released only when the median of the raw points of the
        last ``2 * glitch_s`` s is outside the zone too, so a tracker glitch
        shorter than ``glitch_s`` (s, >= 0; 0 turns this off) does not move
        the pointer.

    Attributes
    ----------
    holding : bool
        True while the output is held.
    jitter_cov : (2, 2) ndarray
        The current estimate ``C`` of the jitter covariance.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> f = HoldFilter()
    >>> out = [f.filter([100 + rng.normal(0, 1.0), 50.0], k / 30) for k in range(150)]
    >>> f.holding, bool(np.ptp([o[0] for o in out[60:]]) == 0.0)
    (True, True)
    """

    def __init__(
        self,
        inner: PointFilter | None = None,
        moving: PointFilter | None = None,
        k: float = DEFAULT_HOLD_K,
        enter_k: float = DEFAULT_HOLD_ENTER_K,
        hold_after: float = DEFAULT_HOLD_AFTER_S,
        sigma0: float = DEFAULT_HOLD_SIGMA0_PX,
        sigma_min: float = DEFAULT_HOLD_SIGMA_MIN_PX,
        max_radius: float = DEFAULT_HOLD_MAX_RADIUS_PX,
        release_tau: float = 0.1,
        settle_s: float = 1.0,
        settle_tau: float = 0.3,
        window_s: float = 8.0,
        lag_s: float = 1.0,
        min_est_s: float = 1.0,
        prior_s: float = 1.0,
        pool_s: float = 10.0,
        glitch_s: float = 0.1,
    ) -> None:
        if not (k > 0 and 0 < enter_k <= k):
            raise ValueError("need k > 0 and 0 < enter_k <= k")
        positive = {
            "hold_after": hold_after,
            "sigma0": sigma0,
            "max_radius": max_radius,
            "release_tau": release_tau,
            "settle_tau": settle_tau,
            "window_s": window_s,
            "min_est_s": min_est_s,
            "prior_s": prior_s,
            "pool_s": pool_s,
        }
        for name, value in positive.items():
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
        if not (sigma_min >= 0 and settle_s >= 0 and lag_s >= 0 and glitch_s >= 0):
            raise ValueError("sigma_min, settle_s, lag_s and glitch_s must be >= 0")
        self.inner: PointFilter = inner if inner is not None else OneEuroFilter()
        self.moving: PointFilter | None = moving
        self.k = float(k)
        self.enter_k = float(enter_k)
        self.hold_after = float(hold_after)
        self.sigma0 = float(sigma0)
        self.sigma_min = float(sigma_min)
        self.max_radius = float(max_radius)
        self.release_tau = float(release_tau)
        self.settle_s = float(settle_s)
        self.settle_tau = float(settle_tau)
        self.window_s = float(window_s)
        self.lag_s = float(lag_s)
        self.min_est_s = float(min_est_s)
        self.prior_s = float(prior_s)
        self.pool_s = float(pool_s)
        self.glitch_s = float(glitch_s)
        self.reset()

    def reset(self) -> None:
        """Forget all state (the measured jitter too): the next sample passes."""
        self.inner.reset()
        if self.moving is not None:
            self.moving.reset()
        self.holding = False
        self.jitter_cov = self.sigma0**2 * np.eye(2)
        self._out: np.ndarray | None = None
        self._t = 0.0
        self._recent: deque[tuple[float, np.ndarray]] = deque()  # (t, inner output), moving
        self._hold = np.empty((64, 3))  # rows (t, x, y): raw points of this hold
        self._h0 = 0  # first row in use
        self._hn = 0  # rows written
        self._est_t = -math.inf  # time of the last jitter measurement
        self._hold_t0 = 0.0
        self._hold_w = 0.0  # s of data behind this hold's own measurement
        self._pooled = self.jitter_cov.copy()  # what earlier holds measured
        self._pooled_w = self.prior_s
        self._release = 0.0

    def zone_cov(self) -> np.ndarray:
        """The hold zone ``Z`` (2x2): the zone is ``g^T Z^-1 g <= k^2``."""
        w, v = np.linalg.eigh(self.jitter_cov + self.sigma_min**2 * np.eye(2))
        w = np.clip(w, 1e-12, (self.max_radius / self.k) ** 2)
        return np.asarray((v * w) @ v.T)

    def _blend(self, own: np.ndarray, weight: float) -> np.ndarray:
        """This hold's measurement pooled with the earlier ones (or the prior).

        The mean is taken of the matrix logarithms of the zone covariances
        (measured jitter + ``sigma_min^2 I``), weighted by their durations, so
        that the prior ``sigma0`` (or a wide earlier estimate) gives way to a
        much narrower measurement in a few seconds, direction by direction,
        rather than dominating it like an arithmetic mean would.
        """
        floor = self.sigma_min**2 * np.eye(2) + 1e-6 * np.eye(2)
        w0 = self._pooled_w
        log_z = (w0 * _spd_log(self._pooled + floor) + weight * _spd_log(own + floor)) / (
            w0 + weight
        )
        return np.asarray(_spd_exp(log_z) - floor)

    def _sigmas(self, g: np.ndarray) -> float:
        """The offset ``g`` in jitter standard deviations (Mahalanobis)."""
        return float(np.sqrt(max(float(g @ np.linalg.solve(self.zone_cov(), g)), 0.0)))

    def filter(self, x: float | np.ndarray, t: float) -> np.ndarray:
        """The output for the point ``x`` (shape (2,)) taken at time ``t`` (s)."""
        x = np.asarray(x, dtype=float)
        if x.shape != (2,):
            raise ValueError(f"HoldFilter filters (x, y) points, got shape {x.shape}")
        t = float(t)
        if self._out is not None and not t > self._t:
            raise ValueError(f"timestamps must increase: {t} after {self._t}")
        y = np.asarray(self.inner.filter(x, t), dtype=float)
        z = y if self.moving is None else np.asarray(self.moving.filter(x, t), dtype=float)
        if self._out is None:
            self._out = z.copy()
            self._t = t
            self._recent.append((t, y.copy()))
            return self._out.copy()
        dt = t - self._t
        self._t = t
        if self.holding:
            self._step_holding(x, y, z, t, dt)
        else:
            self._step_moving(x, y, z, t, dt)
        return self._out.copy()

    def _step_holding(
        self, x: np.ndarray, y: np.ndarray, z: np.ndarray, t: float, dt: float
    ) -> None:
        assert self._out is not None
        self._append_hold(t, x)
        a = self._hold[self._h0 : self._hn]
        # measure the jitter (at most every _EST_PERIOD_S: the cost, not the
        # result, depends on the frame rate)
        old = a[a[:, 0] <= t - self.lag_s]
        if (
            len(old) >= 2
            and old[-1, 0] - old[0, 0] >= self.min_est_s
            and t - self._est_t >= _EST_PERIOD_S
        ):
            self._est_t = t
            self._hold_w = float(old[-1, 0] - old[0, 0])
            own = jitter_covariance(old[:, 0], old[:, 1:])
            self.jitter_cov = self._blend(own, self._hold_w)
        if t - self._hold_t0 <= self.settle_s:
            centre = np.median(a[:, 1:], axis=0)
            self._out = self._out + dt / (self.settle_tau + dt) * (centre - self._out)
        # the finger left the zone: the inner output is out, and so is the
        # median of the last 2 glitch_s of raw points (a tracker glitch shorter
        # than glitch_s cannot pull that median out, a real move does)
        recent = a[a[:, 0] >= t - 2.0 * self.glitch_s, 1:]
        if self._sigmas(y - self._out) > self.k and (
            self.glitch_s == 0.0 or self._sigmas(np.median(recent, axis=0) - self._out) > self.k
        ):
            self.holding = False
            self._pooled = self.jitter_cov.copy()
            self._pooled_w = min(self._pooled_w + self._hold_w, self.pool_s)
            self._release = float(np.linalg.norm(z - self._out))
            self._recent.clear()
            self._recent.append((t, y.copy()))

    def _step_moving(
        self, x: np.ndarray, y: np.ndarray, z: np.ndarray, t: float, dt: float
    ) -> None:
        assert self._out is not None
        # catch up with the moving output, trailing by a distance that decays
        self._release *= math.exp(-dt / self.release_tau)
        g = z - self._out
        dist = float(np.linalg.norm(g))
        if dist > self._release:
            self._out = self._out + g * (1.0 - self._release / dist)
        recent = self._recent
        recent.append((t, y.copy()))
        while recent[1][0] <= t - self.hold_after:
            recent.popleft()
        if recent[0][0] > t - self.hold_after:
            return  # not looked still for long enough yet
        zi = np.linalg.inv(self.zone_cov())
        q = np.array([p for _, p in recent]) - y
        if float(np.max(np.einsum("ij,jk,ik->i", q, zi, q))) <= self.enter_k**2:
            self.holding = True
            self._hold_t0 = t
            self._hold_w = 0.0
            self._h0 = self._hn = 0
            self._est_t = -math.inf
            self._append_hold(t, x)

    def _append_hold(self, t: float, x: np.ndarray) -> None:
        """Add a raw point to this hold's buffer; drop what is too old."""
        if self._hn == len(self._hold):
            keep = self._hold[self._h0 : self._hn]
            if self._h0 < len(self._hold) // 2:  # mostly in use: grow
                self._hold = np.empty((2 * len(self._hold), 3))
            self._hold[: len(keep)] = keep
            self._h0, self._hn = 0, len(keep)
        self._hold[self._hn] = (t, x[0], x[1])
        self._hn += 1
        first = t - self.window_s - self.lag_s
        self._h0 += int(np.searchsorted(self._hold[self._h0 : self._hn, 0], first))


def default_point_filter() -> PointFilter:
    """The cursor's default smoothing: a :class:`HoldFilter` (the pointer is
    held while the finger is still) around the default :class:`OneEuroFilter`,
    with a One Euro filter of beta ``DEFAULT_HOLD_MOVING_BETA`` while it moves."""
    return HoldFilter(OneEuroFilter(), moving=OneEuroFilter(beta=DEFAULT_HOLD_MOVING_BETA))


class CursorMapper:
    """Filter the cursor point and map it to screen pixels.

    Parameters
    ----------
    mode : {"absolute", "relative"}
        ``"absolute"``: the active ``zone`` of the image maps linearly onto the
        screen (zone corners to screen corners), clamped to the screen.
        ``"relative"``: the pointer moves by ``gain`` times the filtered
        displacement (screen px per image px), optionally accelerated,
        clamped to the screen; it starts at the screen centre.
    zone : (4,) sequence of float
        Active zone ``(x0, y0, x1, y1)`` in image pixels (absolute mode);
        ``x0 != x1`` and ``y0 != y1``.
    screen : (2,) sequence of int
        Screen size ``(width, height)`` in pixels; positions are in
        ``[0, width - 1] x [0, height - 1]``.
    mirror_x : bool
        Mirror in x (a camera facing the user shows a mirror image): in
        absolute mode the zone's left edge maps to the screen's right edge;
        in relative mode a motion to the image's right moves the pointer left.
    gain : float
        Relative mode: screen px per (filtered) image px.
    acceleration : float
        Relative mode: exponent of the speed-dependent gain,
        ``gain * max(1, speed / accel_speed) ** acceleration``; 0 (the
        default) is a constant gain.
    accel_speed : float
        Relative mode: image speed (px/s) above which acceleration starts.
    point_filter : PointFilter, optional
        Smoothing of the image point; default :func:`default_point_filter`
        (:class:`HoldFilter` around :class:`OneEuroFilter`). Pass
        :class:`IdentityFilter` to switch smoothing off.
    resync_s : float
        Absolute mode: time constant (s) with which the pointer glides back
        onto the finger after a drag (see Notes), > 0.

    Notes
    -----
    **Freezing.** :meth:`freeze` holds the output still (at a given position
    or where it is); while frozen, :meth:`update` returns the held position
    and the filter is *paused* (not fed), so the motion of the cursor point
    while the finger bends does not leak into the pointer afterwards.
    :meth:`unfreeze` ends the hold: by default the pointer goes back to
    following the finger (absolute) or moves on from the held position
    (relative). With ``follow=True`` (a drag) the filter restarts at the
    current point and the pointer moves on from the held position without a
    jump; in absolute mode that is an offset between pointer and finger,
    kept while dragging. :meth:`set_position` (the drop) puts the pointer at
    a given position, again without a jump at the next point; afterwards an
    absolute pointer glides back onto the finger: the offset decays as
    ``exp(-dt / resync_s)``.

    Examples
    --------
    >>> m = CursorMapper(zone=(100, 50, 500, 350), screen=(1920, 1080),
    ...                  point_filter=IdentityFilter())
    >>> m.update(0.0, (100, 50)).tolist(), m.update(0.1, (500, 350)).tolist()
    ([0.0, 0.0], [1919.0, 1079.0])
    """

    def __init__(
        self,
        mode: str = "absolute",
        zone: Sequence[float] = (0.0, 0.0, 640.0, 480.0),
        screen: Sequence[int] = (1920, 1080),
        mirror_x: bool = False,
        gain: float = 3.0,
        acceleration: float = 0.0,
        accel_speed: float = 100.0,
        point_filter: PointFilter | None = None,
        resync_s: float = 0.25,
    ) -> None:
        if mode not in ("absolute", "relative"):
            raise ValueError(f"mode must be 'absolute' or 'relative', got {mode!r}")
        zone_arr = np.asarray(zone, dtype=float)
        if zone_arr.shape != (4,) or zone_arr[0] == zone_arr[2] or zone_arr[1] == zone_arr[3]:
            raise ValueError(f"zone must be (x0, y0, x1, y1) with x0 != x1, y0 != y1: {zone}")
        screen_arr = np.asarray(screen, dtype=float)
        if screen_arr.shape != (2,) or np.any(screen_arr < 1):
            raise ValueError(f"screen must be (width, height) >= 1: {screen}")
        if gain <= 0 or acceleration < 0 or accel_speed <= 0 or resync_s <= 0:
            raise ValueError("gain, accel_speed, resync_s must be > 0, acceleration >= 0")
        self.mode = mode
        self.zone = zone_arr
        self.screen = screen_arr
        self.mirror_x = bool(mirror_x)
        self.gain = float(gain)
        self.acceleration = float(acceleration)
        self.accel_speed = float(accel_speed)
        self.resync_s = float(resync_s)
        self.point_filter: PointFilter = (
            point_filter if point_filter is not None else default_point_filter()
        )
        self._max = self.screen - 1.0
        self._output: np.ndarray | None = None  # last returned screen position
        self._ref: np.ndarray | None = None  # relative: filtered point of the last update
        self._t_prev: float | None = None  # time of the last filtered point
        self._offset = np.zeros(2)  # absolute: added to the mapped point (drags)
        self._keep_offset = False  # True while dragging; else the offset decays
        self._frozen = False
        self._rebase = False  # restart the filter and keep the position at the next update

    @property
    def position(self) -> np.ndarray | None:
        """The last returned screen position ``(x, y)``, or None before the first."""
        return None if self._output is None else self._output.copy()

    @property
    def frozen(self) -> bool:
        """True while the output is held."""
        return self._frozen

    def map_absolute(self, point: Sequence[float] | np.ndarray) -> np.ndarray:
        """Absolute mapping of an image point (no filtering, no state).

        Parameters
        ----------
        point : (2,) array_like
            ``(x, y)`` image pixels.

        Returns
        -------
        (2,) ndarray
            ``(x, y)`` screen pixels, clamped to the screen.
        """
        p = np.asarray(point, dtype=float)
        x0, y0, x1, y1 = self.zone
        u = np.clip(np.array([(p[0] - x0) / (x1 - x0), (p[1] - y0) / (y1 - y0)]), 0.0, 1.0)
        if self.mirror_x:
            u[0] = 1.0 - u[0]
        return u * self._max

    def _clamp(self, pos: np.ndarray) -> np.ndarray:
        return np.clip(pos, 0.0, self._max)

    def update(self, t: float, point: Sequence[float] | np.ndarray) -> np.ndarray:
        """Filter one image point and return the screen position.

        Parameters
        ----------
        t : float
            Timestamp (s), strictly increasing.
        point : (2,) array_like
            Raw cursor point ``(x, y)``, image pixels.

        Returns
        -------
        (2,) ndarray
            ``(x, y)`` screen pixels (the held position while frozen).
        """
        p = np.asarray(point, dtype=float)
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise ValueError(f"point must be a finite (x, y) pair, got {point!r}")
        if self._frozen and self._output is not None:
            return self._output.copy()
        if self._rebase:
            self.point_filter.reset()
        smooth = np.asarray(self.point_filter.filter(p, t), dtype=float)
        dt = None if self._t_prev is None else t - self._t_prev
        self._t_prev = t
        if self._rebase and self._output is not None:
            self._rebase = False
            if self.mode == "absolute":
                self._offset = self._output - self.map_absolute(smooth)
            self._ref = smooth
            return self._output.copy()
        self._rebase = False
        if self.mode == "absolute":
            if not self._keep_offset and dt is not None and self._offset.any():
                self._offset = self._offset * math.exp(-dt / self.resync_s)
                if float(np.hypot(*self._offset)) < 1e-3:
                    self._offset = np.zeros(2)
            target = self._clamp(self.map_absolute(smooth) + self._offset)
        else:
            target = self._relative(smooth, dt)
        self._output = target
        return target.copy()

    def _relative(self, smooth: np.ndarray, dt: float | None) -> np.ndarray:
        prev = self._output if self._output is not None else self._max / 2.0
        ref, self._ref = self._ref, smooth
        if ref is None or dt is None or dt <= 0:
            return prev.copy()
        d = smooth - ref
        if self.mirror_x:
            d[0] = -d[0]
        gain = self.gain
        if self.acceleration > 0:
            speed = float(np.hypot(*d)) / dt  # image px/s
            gain *= max(1.0, speed / self.accel_speed) ** self.acceleration
        return self._clamp(prev + gain * d)

    def freeze(self, at: Sequence[float] | np.ndarray | None = None) -> None:
        """Hold the output still, at ``at`` (screen px, clamped) or where it is.

        Parameters
        ----------
        at : (2,) array_like, optional
            Screen position to hold; default the last returned position.
        """
        if at is not None:
            self._output = self._clamp(np.asarray(at, dtype=float))
        self._frozen = True

    def unfreeze(self, follow: bool = False) -> None:
        """End a hold.

        Parameters
        ----------
        follow : bool
            False: the filter resumes where it was paused; the pointer
            follows the finger again (absolute) or moves on from the held
            position (relative). True (a drag): the filter restarts at the
            next point and the pointer moves on from the held position
            without a jump, in both modes.
        """
        if not self._frozen:
            return
        self._frozen = False
        self._rebase = follow
        self._keep_offset = follow

    def set_position(self, pos: Sequence[float] | np.ndarray) -> None:
        """Put the pointer at ``pos`` (screen px), e.g. a drag's drop point.

        The filter restarts at the next point, which leaves the pointer at
        ``pos``; from there a relative pointer moves on, an absolute one
        glides back onto the finger (time constant ``resync_s``).
        """
        self._output = self._clamp(np.asarray(pos, dtype=float))
        self._frozen = False
        self._rebase = True
        self._keep_offset = False

    def snapshot(self) -> object:
        """An opaque copy of the state, for :meth:`restore`."""
        return copy.deepcopy(
            (
                self.point_filter,
                self._output,
                self._ref,
                self._t_prev,
                self._offset,
                self._keep_offset,
                self._frozen,
                self._rebase,
            )
        )

    def restore(self, snapshot: object) -> None:
        """Go back to a state taken by :meth:`snapshot`."""
        (
            self.point_filter,
            self._output,
            self._ref,
            self._t_prev,
            self._offset,
            self._keep_offset,
            self._frozen,
            self._rebase,
        ) = copy.deepcopy(snapshot)  # type: ignore[misc]

    def reset(self, keep_position: bool = True) -> None:
        """Forget the filter state (e.g. when the finger is found again).

        Parameters
        ----------
        keep_position : bool
            Relative mode: keep the pointer where it is and measure motion
            from the next point (no jump). With False the pointer restarts at
            the screen centre. Absolute mode always follows the finger.
        """
        self.point_filter.reset()
        self._ref = None
        self._t_prev = None
        self._offset = np.zeros(2)
        self._keep_offset = False
        self._frozen = False
        self._rebase = False
        if not keep_position:
            self._output = None

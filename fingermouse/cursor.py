"""From the tracked cursor point (the PIP joint, image pixels) to the screen.

Two parts, both pure (no I/O):

* :class:`OneEuroFilter` -- the 1 euro filter of Casiez, Roussel & Vogel
  (CHI 2012), exactly as in the paper's pseudo-code, on arrays (each
  coordinate filtered on its own, as in the paper), with timestamps in
  seconds.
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
from collections.abc import Sequence
from typing import Protocol

import numpy as np

__all__ = [
    "CursorMapper",
    "IdentityFilter",
    "LowPassFilter",
    "OneEuroFilter",
    "DeadbandFilter",
    "default_point_filter",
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


def default_point_filter() -> PointFilter:
    """The cursor's default smoothing: One Euro, then a dead zone that fades
    with speed."""
    return DeadbandFilter(OneEuroFilter(), DEFAULT_DEADBAND_PX, DEFAULT_DEADBAND_FADE_PX_S)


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
        (:class:`OneEuroFilter` then :class:`DeadbandFilter`). Pass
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

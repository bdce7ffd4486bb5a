"""The walking period from all the evidence: the refined events and the recognised line.

The refined events (anchors at pose 0, complement anchors at pose 0.5, the
pass's gait events) give the mean cycle duration between the first and the
last of them; the recognised pose line (paper Eq. 9) gives its own slope.
On the generated scenes the two are about as good (mean |error| 0.67 % and
0.65 %); on the real Sports2D clip's odd copies (grey, noisy, resized) the
events' estimate moved by ±2.6 % while the line moved by ±0.6 %
(docs/benchmarks.md, "the real clips in odd copies"). :func:`period_estimate`
combines them:

1. **Outliers.** The events' cycle coordinate (0, 0.5, 1, ...) is unwrapped
   from their kinds; a Theil–Sen line (the median of the slopes between
   events at least a cycle apart) is fitted through time against that
   coordinate, and an event off it by more than ``OUTLIER_MADS`` MADs and
   ``OUTLIER_FLOOR`` cycles is left out (at least three events spanning a
   cycle are kept). Real cycles vary (a 3 % AR(1) innovation on the
   generated walks): a floor of 0.02 cycles dropped three true end events of
   the 23 standard and development scenes and made their periods worse.
2. **The events' period** is the mean cycle between the first and the last
   event kept. Its SD is ``√2 s / cycles``, where ``s`` is the kept events'
   scatter about their own least-squares line (at least
   :data:`SCATTER_FLOOR` frames), and :data:`EVENTS_REL_SD` of the period
   beside it: events that scatter, as on real footage, weigh less. (A
   least-squares slope through all the events instead was worse on the
   generated scenes: their cycles vary, AR(1), and the mean from first to
   last event is the mean over the span.)
3. **The fusion.** The line's period gets the SD ``LINE_REL_SD × period``;
   the reported period is the inverse-variance mean of the two. (On the
   generated scenes the line's SD from 0.3 to 1 % and the events' extra SD
   from 0 to 0.8 % all give a mean |error| of 0.63-0.65 %, against 0.67 %
   for the events alone; the real clip's copies need the line's weight.)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["EVENTS_REL_SD", "LINE_REL_SD", "PeriodEstimate", "period_estimate"]

#: SD of the recognised line's period as a fraction of it (the line's mean |error| over
#: the span on the 18 development and generality scenes was 0.37 %, the events' 0.40 %).
LINE_REL_SD = 0.005
#: Least scatter (frames) of the events about their line: the anchor search's SD of
#: one event (walker.hwta.AnchorSettings.event_sd).
SCATTER_FLOOR = 0.35
#: An event off the Theil–Sen line by more than OUTLIER_MADS × MAD and OUTLIER_FLOOR
#: cycles is not used.
OUTLIER_MADS = 3.0
#: The events' SD that their scatter does not show, as a fraction of their period: on
#: the real clip the events drift against MediaPipe's steps by -2.5 % over the middle
#: three cycles, smoothly (docs/benchmarks.md, session 17). As much as the line's.
EVENTS_REL_SD = 0.005
OUTLIER_FLOOR = 0.05


@dataclass(frozen=True)
class PeriodEstimate:
    """The reported period and what it was made of (frames).

    Attributes
    ----------
    period_frames : float
        The fused period.
    line_frames : float
        The recognised line's period.
    events_frames : float
        Mean cycle from the first to the last event kept (nan with fewer than
        two events a cycle apart or more).
    events_sd_frames : float
        The SD given to ``events_frames`` (inf when it is nan).
    scatter_frames : float
        The kept events' residual SD about their least-squares line (floored).
    line_weight : float
        The line's share of the fused period, in [0, 1].
    dropped : int
        Events left out as outliers.
    """

    period_frames: float
    line_frames: float
    events_frames: float
    events_sd_frames: float
    scatter_frames: float
    line_weight: float
    dropped: int

    def as_dict(self) -> dict[str, float | int | None]:
        """The fields for ``meta.json`` (each pass's ``period_estimate``; None where the
        events gave no period)."""

        def num(v: float) -> float | None:
            return float(v) if np.isfinite(v) else None

        return {
            "line_frames": self.line_frames,
            "events_frames": num(self.events_frames),
            "events_sd_frames": num(self.events_sd_frames),
            "scatter_frames": num(self.scatter_frames),
            "line_weight": self.line_weight,
            "dropped_events": self.dropped,
        }


def _unwrapped(
    anchor_times: Sequence[float] | NDArray[np.float64],
    complement_times: Sequence[float] | NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Event times in order and their cycle coordinate (two of a kind in a row: a cycle)."""
    ev = sorted(
        [(float(t), 0.0) for t in np.ravel(anchor_times)]
        + [(float(t), 0.5) for t in np.ravel(complement_times)]
    )
    t = np.array([e[0] for e in ev], dtype=float)
    if t.size == 0:
        return t, t.copy()
    phi = np.array([e[1] for e in ev])
    steps = np.mod(np.diff(phi), 1.0)
    steps = np.where(steps == 0.0, 1.0, steps)
    return t, np.concatenate([[0.0], np.cumsum(steps)])


def _theil_sen(t: NDArray[np.float64], u: NDArray[np.float64]) -> tuple[float, float]:
    """Median slope over event pairs at least a cycle apart, and the median intercept."""
    i, j = np.triu_indices(t.size, 1)
    du = u[j] - u[i]
    ok = du >= 1.0 - 1e-9
    slope = float(np.median((t[j] - t[i])[ok] / du[ok]))
    return slope, float(np.median(t - slope * u))


def period_estimate(
    anchor_times: Sequence[float] | NDArray[np.float64],
    complement_times: Sequence[float] | NDArray[np.float64],
    line_period: float,
    *,
    line_rel_sd: float = LINE_REL_SD,
    events_rel_sd: float = EVENTS_REL_SD,
) -> PeriodEstimate:
    """The period from the events and the line (module docstring).

    Parameters
    ----------
    anchor_times, complement_times : sequence of float
        Refined event times (pose 0 and pose 0.5), frames.
    line_period : float
        The recognised line's period, frames.
    line_rel_sd : float
        The line's SD as a fraction of its period (inf: the events alone, as
        before session 17; 0: the line alone).
    events_rel_sd : float
        A further SD of the events' period, as a fraction of it, that their
        scatter does not show (a drift of the events against the walk).

    Returns
    -------
    PeriodEstimate

    Examples
    --------
    >>> e = period_estimate([10.0, 46.0, 82.0], [28.0, 64.0], 37.0)
    >>> round(e.events_frames, 2), round(e.period_frames, 3), round(e.line_weight, 3)
    (36.0, 36.732, 0.732)
    >>> period_estimate([10.0], [], 37.0).period_frames  # one event: the line
    37.0
    """
    line = float(line_period)
    t, u = _unwrapped(anchor_times, complement_times)
    nan = float("nan")
    if t.size < 2 or u[-1] - u[0] < 1.0 - 1e-9:
        return PeriodEstimate(line, line, nan, float("inf"), nan, 1.0, 0)
    keep = np.ones(t.size, dtype=bool)
    if t.size >= 4:
        slope, icpt = _theil_sen(t, u)
        r = t - (icpt + slope * u)
        dev = np.abs(r - np.median(r))
        mad = 1.4826 * float(np.median(dev))
        trial = dev <= max(OUTLIER_MADS * mad, OUTLIER_FLOOR * abs(slope))
        if trial.sum() >= 3 and np.ptp(u[trial]) >= 1.0 - 1e-9:
            keep = trial
    tk, uk = t[keep], u[keep]
    cycles = float(uk[-1] - uk[0])
    events = float(tk[-1] - tk[0]) / cycles
    scatter = SCATTER_FLOOR
    if tk.size >= 3:
        fit = np.polyfit(uk, tk, 1)
        res = tk - np.polyval(fit, uk)
        scatter = max(float(np.sqrt(np.sum(res * res) / (tk.size - 2))), SCATTER_FLOOR)
    sd_events = float(np.hypot(np.sqrt(2.0) * scatter / cycles, events_rel_sd * events))
    sd_line = float(line_rel_sd) * line
    if not np.isfinite(sd_line):
        w_line = 0.0
    elif sd_line <= 0.0:
        w_line = 1.0
    else:
        w_line = sd_events**2 / (sd_events**2 + sd_line**2)
    fused = float((1.0 - w_line) * events + w_line * line)
    return PeriodEstimate(
        fused, line, events, float(sd_events), scatter, float(w_line), int((~keep).sum())
    )

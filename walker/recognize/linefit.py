"""The pose line of posture recognition (Eq. 9): pose linear in the frame number,
fitted robustly with the wrap at one cycle, and the half-cycle resolution
(:mod:`walker.recognize`)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from walker.gait import WalkingModel
from walker.recognize.matching import RecognitionResult

__all__ = [
    "LineFit",
    "fit_pose_line",
    "resolve_half_cycle",
    "recognition_angles",
]

# --------------------------------------------------------------------------- line fit (Eq. 9)


def _wrap(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Wrap to ``[-0.5, 0.5)`` cycles."""
    return (np.asarray(x) + 0.5) % 1.0 - 0.5


@dataclass(frozen=True)
class LineFit:
    """Pose linear in frame number (paper Eq. 9): ``p_n = phase + n / period mod 1``.

    Equivalently ``p_n = (n - n0) / period mod 1`` with ``n0 = -phase *
    period``.

    Attributes
    ----------
    period_frames : float
        ``T``, frames per walking cycle.
    phase : float
        Pose at frame 0, in ``[0, 1)``.
    inliers : (N,) ndarray of bool
        Frames whose pose is within the inlier tolerance of the line
        (modulo half a cycle when fitted with ``half_cycle=True``).
    residuals : (N,) ndarray
        Pose minus line pose, wrapped to ``[-0.5, 0.5)`` (to ``[-0.25,
        0.25)`` when fitted with ``half_cycle=True``).
    support : float
        Weighted fraction of frames that are inliers.
    half_cycle : bool
        Fitted modulo half a cycle.
    half_cycle_margin : float
        Evidence for the chosen half cycle over the other, in ``[-1, 1]``
        (1: every piece of evidence agrees; about 0: undecided); ``nan`` if
        not applicable.
    half_cycle_source : str
        What chose the half cycle: ``""`` (not fitted modulo 0.5),
        ``"poses"`` (vote of the per-frame poses, :func:`fit_pose_line`),
        ``"depth cue and edges"``, ``"depth cue"`` or ``"edges"``
        (:func:`resolve_half_cycle`), or ``"none"`` (no evidence either way).
    """

    period_frames: float
    phase: float
    inliers: NDArray[np.bool_] = field(repr=False)
    residuals: NDArray[np.float64] = field(repr=False)
    support: float = 1.0
    half_cycle: bool = False
    half_cycle_margin: float = float("nan")
    half_cycle_source: str = ""

    @property
    def n0(self) -> float:
        """Frame (possibly negative) where the line pose is 0."""
        return -self.phase * self.period_frames

    def pose_at(self, frame_numbers: ArrayLike) -> NDArray[np.float64]:
        """Line pose ``(M,)`` in ``[0, 1)`` at frame numbers ``(M,)``."""
        n = np.asarray(frame_numbers, dtype=float)
        return np.mod(self.phase + n / self.period_frames, 1.0)

    def flipped(self) -> LineFit:
        """The same line half a cycle later (near and far swapped).

        ``inliers`` and ``residuals`` are kept: they are meant for fits
        modulo half a cycle, which the flip does not change.
        """
        return replace(
            self, phase=float((self.phase + 0.5) % 1.0), half_cycle_margin=-self.half_cycle_margin
        )

    def _events(self, offset: float, n_frames: int) -> list[int]:
        t = self.period_frames
        first = self.n0 + offset * t
        k0 = int(np.ceil((-0.5 - first) / t))
        out = []
        k = k0
        while first + k * t < n_frames - 0.5:
            out.append(int(np.rint(first + k * t)))
            k += 1
        return sorted(set(out))

    def anchor_frames(self, n_frames: int) -> list[int]:
        """Frames nearest to where the line pose wraps through 0 (near heel strike)."""
        return self._events(0.0, n_frames)

    def complement_anchor_frames(self, n_frames: int) -> list[int]:
        """Frames nearest to where the line pose passes 0.5."""
        return self._events(0.5, n_frames)


def _irls_line(
    n: NDArray[np.float64],
    q: NDArray[np.float64],
    w: NDArray[np.float64],
    freq: float,
    phi: float,
    tol: float,
    max_iter: int,
) -> tuple[float, float, NDArray[np.bool_], float]:
    """Least squares on the inliers of ``q ~ phi + freq * n (mod 1)``, iterated."""
    inl = np.zeros(n.size, dtype=bool)
    for _ in range(max_iter):
        r = _wrap(q - phi - freq * n)
        new = (np.abs(r) < tol) & (w > 0)
        if new.sum() < 2:
            break
        if np.array_equal(new, inl):
            break
        inl = new
        y = phi + freq * n[inl] + r[inl]  # unwrapped onto the current line
        sw = np.sqrt(w[inl])
        design = np.stack([np.ones(inl.sum()), n[inl]], axis=1) * sw[:, None]
        coef, *_ = np.linalg.lstsq(design, y * sw, rcond=None)
        phi, freq = float(coef[0]), float(coef[1])
    r = _wrap(q - phi - freq * n)
    inl = (np.abs(r) < tol) & (w > 0)
    # Tukey-like support: inlier weight, discounted by the residual
    score = float(np.sum(w[inl] * (1.0 - (r[inl] / tol) ** 2)))
    return freq, phi % 1.0, inl, score


def fit_pose_line(
    frame_numbers: ArrayLike,
    poses: ArrayLike,
    weights: ArrayLike | None = None,
    *,
    half_cycle: bool = False,
    period_range: tuple[float, float] = (8.0, 120.0),
    inlier_tol: float = 0.06,
    n_candidates: int = 5,
    max_iter: int = 20,
) -> LineFit:
    """Robust fit of ``p_n = phase + n / T (mod 1)`` to per-frame poses (Eq. 9).

    The wrap of the pose at 1 is handled by a circular periodogram: for
    frequencies ``f = 1 / T`` on a grid over ``period_range``,
    ``|sum_n w_n exp(2 pi i (p_n - f n))|`` measures how well a line of
    slope ``f`` explains the poses, and its argument gives the phase. The
    best few peaks are refined by iterated least squares on their inliers
    (frames within ``inlier_tol`` of the line, circularly), with the
    residuals unwrapped onto the line; the candidate with the largest
    weighted support wins.

    With ``half_cycle=True`` the poses are taken modulo 0.5 (the side-view
    ambiguity: ``p`` and ``p + 0.5`` look alike), i.e. the line is fitted to
    ``2 p mod 1``; the half cycle is then chosen by the weighted vote of the
    inliers' own poses (``half_cycle_margin``); refine it with
    :func:`resolve_half_cycle` when a depth cue is available.

    Parameters
    ----------
    frame_numbers : (N,) array_like
    poses : (N,) array_like
        Poses in cycles (any real values; taken modulo 1).
    weights : (N,) array_like, optional
        Non-negative confidence per frame (default 1); 0 drops a frame.
    half_cycle : bool
    period_range : (float, float)
        Smallest and largest period considered, frames (the smallest must
        exceed 2 frames, 4 with ``half_cycle``).
    inlier_tol : float
        Inlier tolerance, cycles.
    n_candidates : int
        Periodogram peaks refined.
    max_iter : int
        Least-squares iterations per candidate.

    Returns
    -------
    LineFit

    Examples
    --------
    >>> n = np.arange(100)
    >>> fit = fit_pose_line(n, (0.3 + n / 31.0) % 1)
    >>> round(fit.period_frames, 6), round(fit.phase, 6)
    (31.0, 0.3)
    """
    nn = np.asarray(frame_numbers, dtype=float).ravel()
    p = np.asarray(poses, dtype=float).ravel()
    if nn.shape != p.shape:
        raise ValueError("frame_numbers and poses must have the same length")
    w = np.ones_like(p) if weights is None else np.asarray(weights, dtype=float).ravel()
    if w.shape != p.shape or np.any(w < 0) or not np.all(np.isfinite(w)):
        raise ValueError("weights must be finite, non-negative, one per frame")
    good = np.isfinite(p) & np.isfinite(nn)
    w = np.where(good, w, 0.0)
    p = np.where(good, p, 0.0)
    if np.count_nonzero(w) < 3:
        raise ValueError("need at least 3 frames with positive weight")
    m = 2.0 if half_cycle else 1.0
    t_min, t_max = (float(x) for x in period_range)
    if not 2.0 * m < t_min < t_max:
        raise ValueError(f"period_range must satisfy {2 * m:g} < min < max, got {period_range}")
    q = np.mod(m * p, 1.0)
    tol = m * float(inlier_tol)

    # circular periodogram over the slope F = m / T of q
    span = max(float(nn[w > 0].max() - nn[w > 0].min()), 1.0)
    f_lo, f_hi = m / t_max, m / t_min
    step = 1.0 / (16.0 * span)
    grid = np.arange(f_lo, f_hi + step, step)
    zq = w * np.exp(2j * np.pi * q)
    power = np.empty(grid.size)
    angle = np.empty(grid.size)
    for c0 in range(0, grid.size, 1024):
        g = grid[c0 : c0 + 1024]
        z = np.exp(-2j * np.pi * g[:, None] * nn[None, :]) @ zq
        power[c0 : c0 + 1024] = np.abs(z)
        angle[c0 : c0 + 1024] = np.angle(z) / (2 * np.pi)
    is_peak = np.r_[True, power[1:] >= power[:-1]] & np.r_[power[:-1] >= power[1:], True]
    peaks = np.flatnonzero(is_peak)
    peaks = peaks[np.argsort(power[peaks])[::-1][: max(int(n_candidates), 1)]]

    best: tuple[float, float, NDArray[np.bool_], float] | None = None
    for k in peaks:
        cand = _irls_line(nn, q, w, float(grid[k]), float(angle[k] % 1.0), tol, max_iter)
        if cand[0] <= 0:
            continue
        if best is None or cand[3] > best[3]:
            best = cand
    if best is None:
        raise ValueError("no line fits these poses")
    freq, phi, inl, _ = best
    period = m / freq
    support = float(np.sum(w[inl]) / np.sum(w))
    if not half_cycle:
        resid = _wrap(p - phi - freq * nn)
        return LineFit(period, float(phi % 1.0), inl, resid, support, False, float("nan"))
    # q = 2p: the pose line is phi/2 + n/T, or that plus half a cycle
    f1 = freq / 2.0
    ph0 = (phi / 2.0) % 1.0
    d = _wrap(p - ph0 - f1 * nn)  # near 0 or near +-0.5 for inliers
    vote = np.where(np.abs(d) < 0.25, 1.0, -1.0)
    tot = float(np.sum(w[inl]))
    margin = float(np.sum(w[inl] * vote[inl]) / tot) if tot > 0 else 0.0
    if margin < 0:
        ph0, margin = (ph0 + 0.5) % 1.0, -margin
    resid = 0.5 * _wrap(2.0 * (p - ph0 - f1 * nn))
    return LineFit(period, float(ph0), inl, resid, support, True, margin, "poses")


#: a frame's depth-cue vote is capped at this many grey levels (see resolve_half_cycle)
HALF_CYCLE_VOTE_CAP = 5.0


def resolve_half_cycle(
    fit: LineFit,
    result: RecognitionResult,
    frame_numbers: ArrayLike | None = None,
    *,
    min_cue: float = 1.0,
    vote_cap: float = HALF_CYCLE_VOTE_CAP,
) -> LineFit:
    """Choose the half cycle of a line by the per-frame depth cues and edges.

    Two cues vote, and each gives a margin in ``[-1, 1]`` (summed signed
    vote / summed absolute vote, positive for the line as it is); the line
    is moved by half a cycle when their mean is negative.

    * **Depth cue.** Each inlier frame votes with its
      :attr:`RecognitionResult.half_cycle_cue` for ``pose_half`` or
      ``pose_half + 0.5``, whichever the line is near, capped at
      ``vote_cap`` grey levels: one frame, at most one full vote. Uncapped,
      a few frames decided the room scenes: most frames favour the true half
      by 2-15 levels, but runs of 3-6 frames at one phase of each half cycle
      favour the other by 20-55 (labels off the data there). Left out when
      it is too weak (mean ``|cue| < min_cue`` grey levels, e.g. near and
      far limbs that look exactly alike).
    * **Edges.** Each inlier frame votes with its similarity at the line
      pose minus that half a cycle away.

    Either cue alone chose wrong on some scene (docs/benchmarks.md,
    "Session 15, the lead: grey footage and the half-cycle vote"): the
    capped depth cue on a grey copy of ``room_occluded_d45`` (margin
    -0.01), the edges on it in colour (-0.07) and on a grey
    ``room_textured_d43`` (-0.03); their mean chose right on every scene
    tried, in colour and in grey.

    Parameters
    ----------
    fit : LineFit
        Usually from :func:`fit_pose_line` with ``half_cycle=True``.
    result : RecognitionResult
    frame_numbers : (N,) array_like, optional
        Frame numbers of the result's frames (default ``0..N-1``).
    min_cue, vote_cap : float
        See above (grey levels).

    Returns
    -------
    LineFit
        With ``half_cycle_margin`` = the mean of the cues' margins (positive
        for the returned line) and ``half_cycle_source``: ``"depth cue and
        edges"``, ``"depth cue"`` or ``"edges"`` (the cues that gave
        evidence), or ``"none"``.
    """
    n = result.best_pose.size
    nn = np.arange(n) if frame_numbers is None else np.asarray(frame_numbers, dtype=float)
    line = fit.pose_at(nn)
    use = fit.inliers if fit.inliers.shape == (n,) else np.ones(n, bool)
    if not use.any():
        use = np.ones(n, bool)
    margins: dict[str, float] = {}
    near_half = np.abs(_wrap(line - result.pose_half)) < 0.25
    depth = np.where(near_half, 1.0, -1.0)[use] * result.half_cycle_cue[use]
    if np.mean(np.abs(depth)) >= min_cue:
        margins["depth cue"] = _margin(np.clip(depth, -vote_cap, vote_cap))
    p_n = result.poses.size
    k = np.rint(line * p_n).astype(np.int64) % p_n
    rows = np.flatnonzero(use)
    edges = result.similarity[rows, k[rows]] - result.similarity[rows, (k[rows] + p_n // 2) % p_n]
    margins["edges"] = _margin(edges)
    margins = {name: m for name, m in margins.items() if np.isfinite(m)}
    if not margins:
        return replace(fit, half_cycle_margin=0.0, half_cycle_source="none")
    margin = float(np.mean(list(margins.values())))
    out = replace(fit, half_cycle_margin=margin, half_cycle_source=" and ".join(margins))
    return out.flipped() if margin < 0 else out


def _margin(votes: NDArray[np.float64]) -> float:
    """Summed signed vote / summed absolute vote; NaN when no vote is cast."""
    total = float(np.sum(np.abs(votes)))
    return float(np.sum(votes)) / total if total > 0 else float("nan")


def recognition_angles(
    model: WalkingModel | str, fit: LineFit, n_frames: int, *, first_frame: int = 0
) -> dict[str, NDArray[np.float64]]:
    """Recognised joint angles: the walking prior at the fitted line pose.

    Parameters
    ----------
    model : WalkingModel or str
    fit : LineFit
    n_frames : int
    first_frame : int
        Frame number of the first frame.

    Returns
    -------
    dict angle name -> (n_frames,) ndarray
        Degrees, :data:`walker.body.ANGLE_NAMES` (``recognition_angles_deg``
        of the ``meta.json`` contract).
    """
    wm = WalkingModel.load(model) if isinstance(model, str) else model
    return wm.angles_dict(fit.pose_at(np.arange(n_frames) + first_frame))

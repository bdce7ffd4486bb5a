"""Anchor frames of the HWTA (paper Fig. 5, Eq. 2 and Eq. 10): AR(1) prediction of
the cycle durations, chamfer SSD search against local model banks, least-squares
fusion of the events, and the pose through them (:mod:`walker.hwta`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from walker._lru import LRUCache
from walker.body import (
    WINTER,
    BodyShape,
    Pose,
    Proportions,
)
from walker.gait import WalkingModel
from walker.hwta import _kernels
from walker.recognize import (
    CanonicalFrame,
    DataFeatures,
    LineFit,
    MatchSettings,
    data_features,
    distance_phase_maps,
    edge_orientation,
)
from walker.render import edges_from_labels, render_part_masks

__all__ = [
    "LOCAL_BANK_CACHE_SIZE",
    "AnchorSettings",
    "Anchors",
    "fuse_events",
    "locate_anchors",
    "pose_from_events",
]

# --------------------------------------------------------------------------- anchors


@dataclass(frozen=True)
class AnchorSettings:
    """Parameters of the anchor search (canonical ROI pixels where lengths).

    Attributes
    ----------
    canonical_height : float
        Body height the walker region is resampled to for the edge matching.
    pose_step, pose_span : float
        Model poses ``e + k * pose_step`` for ``|k * pose_step| <= pose_span``
        around the event pose ``e`` (0 or 0.5), cycles.
    search : float
        Half width of the search window around the predicted anchor time,
        frames.
    time_step : float
        Grid step of the sub-frame anchor time, frames.
    min_frames : int
        Fewest frames that must see a candidate anchor time.
    max_shift : int
        Model offsets ``|tx|, |ty| <= max_shift`` searched per frame at the
        central pose.
    pose_shift : int
        The other poses are aligned within this many pixels of that offset.
    scales : tuple of float
        Model scales tried (with the offsets) at the central pose; the other
        poses use the best one.
    truncate : float
        ``tau`` of the chamfer SSD.
    orient_tol_deg : float
        Phase filter (edge orientations that differ more cost as unmatched).
    reverse_weight : float
        Weight of the model -> data term.
    ar_coefficient : float
        AR(1) coefficient ``a`` of the cycle durations when no
        ``durations_prior`` is given.
    event_sd : float
        SD of a searched event time, frames (weight of the SSD evidence in the
        fusion).
    duration_sd : float
        AR(1) innovation SD of the cycle durations as a fraction of the mean
        duration, when no ``durations_prior`` is given.
    line_sd : float or None
        SD (frames) of the recognised line's anchors as a further observation
        of each anchor in the fusion (None: not used). The line is robust to
        a biased placement, which can pull the edge matching of single frames.
    fuse : bool
        Fuse the searched anchors and complement anchors with the AR(1) model
        of durations (:func:`fuse_events`); otherwise report them as found.
    cost_sd_power : float
        In the fusion, an event whose mean chamfer cost ``c`` exceeds the
        median ``c_m`` of the clip's searched events gets the SD ``event_sd *
        (c / c_m) ** cost_sd_power`` (0: every event ``event_sd``). A leg
        hidden behind an object, or a frame the walker leaves, matches worse
        and its time is less sure. 6: chosen on the 18 development scenes
        (3, 6 and 10 tried; docs/benchmarks.md, session 16).
    """

    canonical_height: float = 64.0
    pose_step: float = 1.0 / 144.0
    pose_span: float = 0.1
    search: float = 3.0
    time_step: float = 0.05
    min_frames: int = 3
    max_shift: int = 2
    pose_shift: int = 1
    scales: tuple[float, ...] = (0.97, 1.0, 1.03)
    truncate: float = 4.0
    orient_tol_deg: float = 20.0
    reverse_weight: float = 0.5
    ar_coefficient: float = 0.5
    event_sd: float = 0.35
    duration_sd: float = 0.03
    line_sd: float | None = None
    fuse: bool = True
    cost_sd_power: float = 6.0


@dataclass(frozen=True)
class Anchors:
    """Anchor frames located by :func:`locate_anchors`.

    Attributes
    ----------
    anchor_times : (K,) ndarray
        Sub-frame times where the pose passes 0 (near heel strike), ascending.
    complement_times : (M,) ndarray
        Sub-frame times where the pose passes 0.5.
    predicted_times : (K,) ndarray
        Where each anchor was predicted (the line for the first, AR(1) for the
        others).
    costs : (K,) ndarray
        Chamfer SSD at each anchor (mean over the frames of the window).
    period_frames : float
        Mean cycle duration used for the predictions (the recognised period,
        or the prior's mean).
    observed_anchor_times, observed_complement_times : ndarrays
        The event times as the SSD search found them, before the fusion.
    """

    anchor_times: NDArray[np.float64]
    complement_times: NDArray[np.float64]
    predicted_times: NDArray[np.float64] = field(repr=False)
    costs: NDArray[np.float64] = field(repr=False)
    period_frames: float = float("nan")
    observed_anchor_times: NDArray[np.float64] = field(
        repr=False, default_factory=lambda: np.zeros(0)
    )
    observed_complement_times: NDArray[np.float64] = field(
        repr=False, default_factory=lambda: np.zeros(0)
    )

    @property
    def anchor_frames(self) -> list[int]:
        """Frames nearest to the anchor times."""
        return sorted({int(np.rint(t)) for t in self.anchor_times})

    @property
    def complement_anchor_frames(self) -> list[int]:
        """Frames nearest to the complement anchor times."""
        return sorted({int(np.rint(t)) for t in self.complement_times})

    @property
    def durations(self) -> NDArray[np.float64]:
        """Cycle durations between consecutive anchors, frames."""
        return np.diff(self.anchor_times)

    def pose(self, n_frames: int) -> NDArray[np.float64]:
        """Per-frame pose through the events (:func:`pose_from_events`)."""
        return pose_from_events(
            self.anchor_times, self.complement_times, n_frames, self.period_frames
        )


def pose_from_events(
    anchor_times: ArrayLike,
    complement_times: ArrayLike,
    n_frames: int,
    period_frames: float,
) -> NDArray[np.float64]:
    """Pose per frame, piecewise linear through anchors (0) and complements (0.5).

    Between consecutive events the pose rises linearly; before the first and
    after the last event it continues with slope ``1 / period_frames``.

    Parameters
    ----------
    anchor_times, complement_times : array_like
        Event times, frames (sub-frame).
    n_frames : int
    period_frames : float

    Returns
    -------
    (n_frames,) ndarray
        Pose in ``[0, 1)``.

    Examples
    --------
    >>> pose_from_events([10.0, 40.0], [25.0], 5, 30.0).round(4).tolist()
    [0.6667, 0.7, 0.7333, 0.7667, 0.8]
    """
    ev = [(float(t), 0.0) for t in np.ravel(anchor_times)]
    ev += [(float(t), 0.5) for t in np.ravel(complement_times)]
    if not ev:
        raise ValueError("need at least one anchor or complement anchor")
    if not period_frames > 0:
        raise ValueError(f"period must be positive, got {period_frames}")
    ev.sort()
    t = np.array([e[0] for e in ev])
    phi = np.array([e[1] for e in ev])
    steps = np.mod(np.diff(phi), 1.0)
    steps = np.where(steps == 0.0, 1.0, steps)  # two events of one kind: a whole cycle
    unwrapped = phi[0] + np.concatenate([[0.0], np.cumsum(steps)])
    n = np.arange(int(n_frames), dtype=float)
    slope = 1.0 / float(period_frames)
    out = np.interp(n, t, unwrapped)
    out = np.where(n < t[0], unwrapped[0] + (n - t[0]) * slope, out)
    out = np.where(n > t[-1], unwrapped[-1] + (n - t[-1]) * slope, out)
    return np.mod(out, 1.0)


@dataclass(frozen=True, eq=False)
class _LocalBank:
    """Model edge images at poses near one event pose, in the canonical ROI."""

    offsets_pose: NDArray[np.float64]  # (P,) pose offsets from the event pose
    dist: NDArray[np.float32]  # (P, h, w)
    phase: NDArray[np.float32]
    mx: NDArray[np.int32]
    my: NDArray[np.int32]
    mo: NDArray[np.float32]
    offsets: NDArray[np.int64]  # (P + 1,)
    reach: NDArray[np.float32]  # (h, w)


#: Most local banks kept (one capture uses six per walking direction: the anchor and
#: complement poses at three scales; about 1.2 MB each).
LOCAL_BANK_CACHE_SIZE = 24
_LOCAL_BANKS: LRUCache[_LocalBank] = LRUCache(LOCAL_BANK_CACHE_SIZE, disk="anchor_banks")


def _local_bank(
    model: WalkingModel,
    direction: int,
    event_pose: float,
    geometry: CanonicalFrame,
    st: AnchorSettings,
    proportions: Proportions,
    scale: float = 1.0,
) -> _LocalBank:
    key = (
        model.name,
        model.far_offset,
        int(direction),
        float(event_pose),
        geometry,
        st.pose_step,
        st.pose_span,
        proportions,
        float(scale),
    )
    bank = _LOCAL_BANKS.get(key)
    if bank is not None:
        return bank
    k = int(np.floor(st.pose_span / st.pose_step + 1e-9))
    offs = np.arange(-k, k + 1) * st.pose_step
    angles = model.angles(np.mod(event_pose + offs, 1.0))
    shape = BodyShape(geometry.body_height * float(scale), proportions)
    cx, cy = geometry.centre
    dist = np.empty((offs.size, geometry.height, geometry.width), np.float32)
    phase = np.empty_like(dist)
    xs, ys, os_, counts = [], [], [], [0]
    for j in range(offs.size):
        lab = render_part_masks(shape, Pose(cx, cy, angles[j]), direction, geometry.size)
        edges = edges_from_labels(lab)
        orient = edge_orientation(edges)
        dist[j], phase[j] = distance_phase_maps(edges, orient)
        ey, ex = np.nonzero(edges)
        xs.append(ex.astype(np.int32))
        ys.append(ey.astype(np.int32))
        os_.append(orient[ey, ex].astype(np.float32))
        counts.append(ex.size)
    bank = _LocalBank(
        offsets_pose=offs,
        dist=dist,
        phase=phase,
        mx=np.concatenate(xs),
        my=np.concatenate(ys),
        mo=np.concatenate(os_),
        offsets=np.cumsum(counts).astype(np.int64),
        reach=dist.min(axis=0),
    )
    _LOCAL_BANKS.put(key, bank)
    return bank


class _AnchorSearch:
    """Per-frame chamfer SSD against the local banks, cached, and the 1-D search."""

    def __init__(
        self,
        frames: Sequence[NDArray[np.uint8]] | NDArray[np.uint8],
        torso: NDArray[np.float64],
        heights: NDArray[np.float64],
        banks: dict[float, list[_LocalBank]],
        geometry: CanonicalFrame,
        st: AnchorSettings,
    ) -> None:
        self.frames = frames
        self.torso = torso
        self.heights = heights
        self.banks = banks
        self.geometry = geometry
        self.st = st
        self.n = len(frames)
        self._features: dict[int, DataFeatures] = {}
        self._costs: dict[tuple[float, int], NDArray[np.float64]] = {}
        self._match = MatchSettings(truncate=st.truncate, orient_tol_deg=st.orient_tol_deg)

    def cost(self, event: float, m: int) -> NDArray[np.float64]:
        key = (event, m)
        c = self._costs.get(key)
        if c is not None:
            return c
        f = self._features.get(m)
        if f is None:
            f = data_features(
                self.frames[m], self.torso[m], float(self.heights[m]), self.geometry, self._match
            )
            self._features[m] = f
        banks = self.banks[event]
        st = self.st
        lim = st.truncate + np.sqrt(2.0) * (st.max_shift + 1) + 1.5
        reach = np.minimum.reduce([b.reach for b in banks])
        near = reach[f.ys, f.xs] <= lim
        args = (
            f.xs[near],
            f.ys[near],
            f.os[near],
            int(f.xs.size),
            f.dist,
            f.phase,
        )
        tail = (float(st.truncate), float(np.deg2rad(st.orient_tol_deg)), float(st.reverse_weight))
        # scale and offset at the central pose over the whole range, then every
        # pose at that scale near that offset
        p_mid = banks[0].offsets_pose.size // 2
        zero = np.zeros(1, np.int64)
        best = (np.inf, 0, 0, 0)
        for si, bank in enumerate(banks):
            c1, tx, ty = _kernels.chamfer_ssd(
                *args,
                bank.dist[p_mid : p_mid + 1],
                bank.phase[p_mid : p_mid + 1],
                bank.mx,
                bank.my,
                bank.mo,
                bank.offsets[p_mid : p_mid + 2],
                zero,
                zero,
                int(st.max_shift),
                *tail,
            )
            if c1[0] < best[0]:
                best = (float(c1[0]), si, int(tx[0]), int(ty[0]))
        bank = banks[best[1]]
        n_p = bank.offsets_pose.size
        c, _, _ = _kernels.chamfer_ssd(
            *args,
            bank.dist,
            bank.phase,
            bank.mx,
            bank.my,
            bank.mo,
            bank.offsets,
            np.full(n_p, best[2], np.int64),
            np.full(n_p, best[3], np.int64),
            int(st.pose_shift),
            *tail,
        )
        self._costs[key] = c
        return c

    def search(self, event: float, predicted: float, period: float) -> tuple[float, float]:
        """Sub-frame event time near ``predicted`` and its mean cost (``nan`` if unseen)."""
        st = self.st
        offs = self.banks[event][0].offsets_pose
        span = float(offs[-1]) * period  # frames covered by the bank on each side
        taus = predicted + np.arange(-st.search, st.search + 1e-9, st.time_step)
        m_lo = max(int(np.floor(taus[0] - span)), 0)
        m_hi = min(int(np.ceil(taus[-1] + span)), self.n - 1)
        if m_hi < m_lo:
            return float("nan"), float("nan")
        ms = np.arange(m_lo, m_hi + 1)
        costs = np.stack([self.cost(event, int(m)) for m in ms])  # (F, P)
        # pose offset of frame m if the event is at tau: (m - tau) / period
        dp = (ms[None, :] - taus[:, None]) / period  # (G, F)
        idx = (dp - offs[0]) / st.pose_step
        inside = (idx >= 0) & (idx <= offs.size - 1)
        i0 = np.clip(np.floor(idx).astype(np.int64), 0, offs.size - 2)
        frac = np.clip(idx - i0, 0.0, 1.0)
        cols = np.arange(ms.size)[None, :]
        val = (1.0 - frac) * costs[cols, i0] + frac * costs[cols, i0 + 1]
        count = inside.sum(axis=1)
        total = np.where(inside, val, 0.0).sum(axis=1)
        mean = np.where(count >= st.min_frames, total / np.maximum(count, 1), np.inf)
        if not np.isfinite(mean).any():
            return float("nan"), float("nan")
        g = int(np.argmin(mean))
        return float(taus[g]), float(mean[g])


def fuse_events(
    anchor_times: ArrayLike,
    complement_times: ArrayLike,
    mean_duration: float,
    ar_coefficient: float,
    duration_sd: float,
    event_sd: float | ArrayLike,
    line: tuple[float, float] | None = None,
    line_sd: float = 1.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares anchor times from searched anchors, complements and AR(1) durations.

    The unknowns are the anchor times ``a_{-1} .. a_K`` (the ``K`` searched
    anchors, consecutive cycles, plus one before and one after). Each
    searched anchor observes ``a_k``, each complement anchor the middle
    ``(a_j + a_{j+1}) / 2`` of its cycle, both with SD ``event_sd``; the
    durations ``d_j = a_{j+1} - a_j`` follow the AR(1) model of paper Eq. 2,
    ``(d_j - T) - a (d_{j-1} - T) ~ N(0, sd^2)`` (the first from the
    stationary law).

    Parameters
    ----------
    anchor_times : (K,) array_like
        Searched anchor times, one per consecutive cycle, K >= 1.
    complement_times : (M,) array_like
    mean_duration, ar_coefficient, duration_sd : float
        ``T``, ``a`` and the innovation SD (frames).
    event_sd : float or (K + M,) array_like
        Frames; per event: the anchors' (in ``anchor_times`` order), then the
        complements'.
    line : (n0, period), optional
        A pose line (:class:`walker.recognize.LineFit`: anchors at ``n0 + k *
        period``); each anchor is also observed as the line's anchor nearest
        to it, with SD ``line_sd`` frames.
    line_sd : float

    Returns
    -------
    anchors : (K + 2,) ndarray
        Fused ``a_{-1} .. a_K``.
    complements : (K + 1,) ndarray
        The middles of those cycles.

    Examples
    --------
    >>> a, c = fuse_events([10.0, 40.0], [25.0], 30.0, 0.5, 1.0, 0.3)
    >>> a.round(3).tolist(), c.round(3).tolist()
    ([-20.0, 10.0, 40.0, 70.0], [-5.0, 25.0, 55.0])
    """
    raw = np.asarray(anchor_times, dtype=float).ravel()
    comp = np.asarray(complement_times, dtype=float).ravel()
    k = raw.size
    if k == 0:
        raise ValueError("need at least one anchor")
    sds = np.broadcast_to(np.asarray(event_sd, dtype=float).ravel(), (k + comp.size,))
    order = np.argsort(raw, kind="stable")
    obs, sd_a, sd_c = raw[order], sds[:k][order], sds[k:]
    t_mean, alpha = float(mean_duration), float(ar_coefficient)
    n_u = k + 2
    rows: list[NDArray[np.float64]] = []
    rhs: list[float] = []
    wts: list[float] = []
    for i, t in enumerate(obs):
        r = np.zeros(n_u)
        r[i + 1] = 1.0
        rows.append(r)
        rhs.append(float(t))
        wts.append(1.0 / float(sd_a[i]) ** 2)
    # complement j lies in cycle [a_j, a_{j+1}], j = -1..K-1 (unknown index j + 1)
    first = obs[0] - 0.5 * t_mean
    for t, sd_t in zip(comp, sd_c, strict=True):
        j = int(np.clip(np.floor((t - first) / t_mean + 0.5), 0, k))
        if 1 <= j <= k - 1:
            j = int(np.argmin(np.abs(0.5 * (obs[:-1] + obs[1:]) - t))) + 1
        r = np.zeros(n_u)
        r[j] = r[j + 1] = 0.5
        rows.append(r)
        rhs.append(float(t))
        wts.append(1.0 / float(sd_t) ** 2)
    if line is not None:
        n0, per = float(line[0]), float(line[1])
        ks = np.rint((obs - n0) / per)
        for i, kk in enumerate(np.concatenate([[ks[0] - 1], ks, [ks[-1] + 1]])):
            r = np.zeros(n_u)
            r[i] = 1.0
            rows.append(r)
            rhs.append(n0 + kk * per)
            wts.append(1.0 / line_sd**2)
    # durations d_j = a_{j+1} - a_j: AR(1) around the mean
    sd = float(duration_sd)
    r = np.zeros(n_u)
    r[0], r[1] = -1.0, 1.0
    rows.append(r)
    rhs.append(t_mean)
    wts.append((1.0 - alpha * alpha) / sd**2)
    for j in range(1, k + 1):
        r = np.zeros(n_u)
        r[j], r[j + 1] = -1.0, 1.0  # d_j
        r[j - 1] += alpha  # - a * d_{j-1} = -a (a_j - a_{j-1})
        r[j] -= alpha
        rows.append(r)
        rhs.append(t_mean * (1.0 - alpha))
        wts.append(1.0 / sd**2)
    m = np.stack(rows)
    w = np.asarray(wts)
    y = np.asarray(rhs)
    a = np.linalg.solve((m * w[:, None]).T @ m, (m * w[:, None]).T @ y)
    return a, 0.5 * (a[:-1] + a[1:])


def _event_sds(
    st: AnchorSettings, anchor_costs: NDArray[np.float64], comp_costs: NDArray[np.float64] | None
) -> float | NDArray[np.float64]:
    """The SD of each searched event in the fusion (:attr:`AnchorSettings.cost_sd_power`)."""
    costs = np.concatenate([anchor_costs, np.zeros(0) if comp_costs is None else comp_costs])
    if st.cost_sd_power == 0.0 or costs.size < 3 or not np.all(np.isfinite(costs)):
        return st.event_sd
    ratio = np.maximum(costs / max(float(np.median(costs)), 1e-9), 1.0)
    return st.event_sd * ratio**st.cost_sd_power


def locate_anchors(
    frames: Sequence[NDArray[np.uint8]] | NDArray[np.uint8],
    torso: ArrayLike,
    body_height: ArrayLike,
    direction: int,
    fit: LineFit,
    model: WalkingModel | str = "cgm23",
    *,
    durations_prior: tuple[float, float, float] | None = None,
    settings: AnchorSettings | None = None,
    proportions: Proportions = WINTER,
) -> Anchors:
    """Anchor and complement anchor frames by AR(1) prediction and SSD search.

    The first anchor is searched for around the first anchor of the
    recognised line ``fit``. Each next anchor is predicted from the previous
    ones with the AR(1) model of cycle durations (paper Eq. 2),
    ``T_k - T = a (T_{k-1} - T)`` (``T_1 = T``), and searched for within
    ``settings.search`` frames of the prediction. Complement anchors are
    searched for around the middle of each cycle (and half a predicted cycle
    before the first and after the last anchor).

    The search: frame ``m`` is compared with the model walker at poses
    ``e + d`` near the event pose ``e`` by the chamfer SSD
    (:func:`walker.hwta._kernels.chamfer_ssd`, best over small offsets); an event
    at (sub-frame) time ``tau`` puts frame ``m`` at pose ``e + (m - tau) /
    T_k``, and the event time minimises the mean cost along that line over
    the frames of the window.

    Parameters
    ----------
    frames : sequence of (M, N) or (M, N, 3) ndarray of uint8
        Grey or BGR frames (colour gives better edges).
    torso : (N, 2) array_like
        Torso centre ``(u, v)`` per frame, frame pixels.
    body_height : float or (N,) array_like
        Standing height per frame, frame pixels.
    direction : {+1, -1}
    fit : LineFit
        The recognised pose line (``WalkRecognition.fit``).
    model : WalkingModel or str
        Walking prior of the model walker.
    durations_prior : (mean, a, sigma), optional
        AR(1) parameters of the cycle durations (e.g. from
        :func:`walker.gait.fit_ar1` on earlier walks); default: the
        recognised period and ``settings.ar_coefficient``.
    settings : AnchorSettings, optional
    proportions : Proportions
        Body proportions of the model walker.

    Returns
    -------
    Anchors
    """
    st = settings or AnchorSettings()
    wm = WalkingModel.load(model) if isinstance(model, str) else model
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction}")
    n = len(frames)
    tor = np.asarray(torso, dtype=float).reshape(-1, 2)
    hts = np.broadcast_to(np.asarray(body_height, dtype=float), (n,)).copy()
    if tor.shape[0] != n:
        raise ValueError(f"{tor.shape[0]} torso centres for {n} frames")
    if durations_prior is not None:
        t_mean, a_ar = float(durations_prior[0]), float(durations_prior[1])
    else:
        t_mean, a_ar = float(fit.period_frames), float(st.ar_coefficient)
    if not t_mean > 0:
        raise ValueError(f"mean cycle duration must be positive, got {t_mean}")
    geo = CanonicalFrame.for_height(st.canonical_height)
    banks = {
        e: [_local_bank(wm, direction, e, geo, st, proportions, sc) for sc in st.scales]
        for e in (0.0, 0.5)
    }
    search = _AnchorSearch(frames, tor, hts, banks, geo, st)

    # first anchor: the line's first anchor in the clip (or just before it)
    k0 = int(np.ceil((-0.5 - fit.n0) / fit.period_frames))
    pred = fit.n0 + k0 * fit.period_frames
    anchors: list[float] = []
    predicted: list[float] = []
    costs: list[float] = []
    prev_dur = t_mean
    while pred < n - 0.5 + st.search:
        tau, c = search.search(0.0, pred, prev_dur if anchors else t_mean)
        if np.isfinite(tau) and -0.5 <= tau < n - 0.5:
            anchors.append(tau)
            predicted.append(pred)
            costs.append(c)
        base = tau if np.isfinite(tau) else pred
        if len(anchors) >= 2:
            last = anchors[-1] - anchors[-2]
            prev_dur = t_mean + a_ar * (last - t_mean)  # Eq. 2 prediction of T_k
        else:
            prev_dur = t_mean
        pred = base + prev_dur
    a_times = np.array(anchors)

    # complement anchors: around the middle of each cycle, and at the ends
    comp: list[float] = []
    comp_costs: list[float] = []
    if a_times.size:
        durs = np.diff(a_times)
        first_dur = float(durs[0]) if durs.size else t_mean
        last_dur = t_mean + a_ar * (float(durs[-1]) - t_mean) if durs.size else t_mean
        mids = [(a_times[0] - 0.5 * first_dur, first_dur)]
        mids += [
            (0.5 * (a_times[i] + a_times[i + 1]), float(durs[i])) for i in range(a_times.size - 1)
        ]
        mids.append((a_times[-1] + 0.5 * last_dur, last_dur))
    else:  # no anchor seen: the line's complement anchors
        kc = int(np.ceil((-0.5 - fit.n0 - 0.5 * fit.period_frames) / fit.period_frames))
        first = fit.n0 + (kc + 0.5) * fit.period_frames
        mids = [(first + i * t_mean, t_mean) for i in range(int(n / t_mean) + 2)]
    for mid, dur in mids:
        if mid < -0.5 - st.search or mid >= n - 0.5 + st.search:
            continue
        tau, c = search.search(0.5, mid, dur)
        if np.isfinite(tau) and -0.5 <= tau < n - 0.5:
            comp.append(tau)
            comp_costs.append(c)
    c_order = np.argsort(comp, kind="stable")
    c_times = np.array(comp)[c_order] if comp else np.zeros(0)
    obs_a, obs_c = a_times.copy(), c_times.copy()
    if st.fuse and a_times.size:
        sd = float(durations_prior[2]) if durations_prior is not None else st.duration_sd * t_mean
        line = None if st.line_sd is None else (fit.n0, fit.period_frames)
        fa, fc = fuse_events(
            a_times,
            c_times,
            t_mean,
            a_ar,
            max(sd, 1e-3),
            _event_sds(st, np.array(costs), np.array(comp_costs)[c_order] if comp else None),
            line,
            st.line_sd if st.line_sd is not None else 1.0,
        )
        a_times = fa[(fa >= -0.5) & (fa < n - 0.5)]
        c_times = fc[(fc >= -0.5) & (fc < n - 0.5)]
    return Anchors(
        anchor_times=a_times,
        complement_times=c_times,
        predicted_times=np.array(predicted),
        costs=np.array(costs),
        period_frames=t_mean,
        observed_anchor_times=obs_a,
        observed_complement_times=obs_c,
    )

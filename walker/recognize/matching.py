"""Matching of frames against the model bank: the phase-filtered chamfer similarity
(Eq. 8), the half-cycle depth cue, and the per-frame recognition (Eq. 7)
(:mod:`walker.recognize`)."""

from __future__ import annotations

import time
import weakref
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from walker import _kernels
from walker._kernels import matching as _packed
from walker.body import PART_NAMES
from walker.gait import WalkingModel
from walker.recognize.features import DataFeatures, data_features
from walker.recognize.geometry import MatchSettings
from walker.recognize.templates import _PHYS_SWAP, ModelBank, model_bank

__all__ = [
    "edge_similarity",
    "pose_similarity",
    "match_features",
    "half_cycle_cue",
    "RecognitionResult",
    "recognize_poses",
]

# --------------------------------------------------------------------------- similarity


def edge_similarity(
    data_edges: NDArray[Any],
    data_orient: NDArray[Any],
    dist_map: NDArray[Any],
    phase_map: NDArray[Any],
    *,
    offset: tuple[int, int] = (0, 0),
    truncate: float = 4.0,
    orient_tol: float = np.pi / 6,
) -> float:
    """Directed phase-filtered chamfer similarity (one direction of paper Eq. 8).

    ``mean_i g_i`` over the edge pixels ``i`` of ``data_edges``, with
    ``g_i = max(0, 1 - d_i / truncate)`` if the orientation of pixel ``i``
    agrees with ``phase_map`` there within ``orient_tol`` (modulo pi), else
    0; ``d_i = dist_map`` there. 1 when every edge pixel lies on an equally
    oriented edge of the map, 0 when none is within ``truncate``.

    Parameters
    ----------
    data_edges : (M, N) ndarray
        Nonzero on the edge pixels to score.
    data_orient : (M, N) ndarray
        Their orientation, radians.
    dist_map, phase_map : (M2, N2) ndarray
        Distance map (Eq. 5) and phase map (Eq. 6) of the other edge image,
        e.g. from :func:`distance_phase_maps`.
    offset : (int, int)
        ``(tx, ty)``: edge pixel ``(x, y)`` is looked up at ``(x + tx, y + ty)``
        in the maps; pixels that fall outside count 0.
    truncate : float
        ``tau``, pixels.
    orient_tol : float
        Radians.

    Returns
    -------
    float
        In ``[0, 1]``; 0 when there are no edge pixels.

    Examples
    --------
    >>> e = np.zeros((20, 20), np.uint8); e[5:15, 10] = 255
    >>> o = np.zeros((20, 20), np.float32)  # gradient along x: a vertical edge
    >>> d, ph = distance_phase_maps(e, o)
    >>> edge_similarity(e, o, d, ph)
    1.0
    >>> round(edge_similarity(e, o, d, ph, offset=(2, 0)), 3)  # 2 px off: 1 - 2/4
    0.5
    """
    ys, xs = np.nonzero(np.asarray(data_edges))
    os_ = np.asarray(data_orient, dtype=np.float32)[ys, xs]
    return _kernels._directed_ref(
        xs,
        ys,
        os_,
        int(offset[0]),
        int(offset[1]),
        np.asarray(dist_map, dtype=np.float32),
        np.asarray(phase_map, dtype=np.float32),
        1.0 / float(truncate),
        float(orient_tol),
        xs.size,
    )


def pose_similarity(
    features: DataFeatures,
    bank: ModelBank,
    pose_index: int,
    scale_index: int | None = None,
    offset: tuple[int, int] = (0, 0),
    settings: MatchSettings | None = None,
) -> float:
    """Symmetric similarity (Eq. 8) of one frame and one candidate.

    ``(1 - w) * edge_similarity(data -> model) + w * edge_similarity(model ->
    data)`` with ``w = settings.reverse_weight``, the model shifted by
    ``offset = (tx, ty)`` canonical pixels.
    """
    st = settings or MatchSettings()
    s = bank.unit_scale_index if scale_index is None else int(scale_index)
    return float(
        _kernels.candidate_score(
            *_kernel_args(features, bank, st),
            s,
            int(pose_index),
            int(offset[0]),
            int(offset[1]),
            1.0 / st.truncate,
            st.orient_tol,
            st.reverse_weight,
        )
    )


def _kernel_args(features: DataFeatures, bank: ModelBank, st: MatchSettings) -> tuple[Any, ...]:
    # data edges beyond every candidate's reach (truncation + largest shift,
    # 1.5 px slack for the 5x5 distance transform) score 0: skip them, but
    # keep them in the forward term's denominator
    lim = st.truncate + np.sqrt(2.0) * st.max_shift + 1.5
    near = bank.reach[features.ys, features.xs] <= lim
    return (
        features.xs[near],
        features.ys[near],
        features.os[near],
        int(features.xs.size),
        features.dist,
        features.phase,
        bank.dist,
        bank.phase,
        bank.edge_x,
        bank.edge_y,
        bank.edge_o,
        bank.offsets,
    )


# --------------------------------------------------------------------------- half-cycle cue


def _shifted(labels: NDArray[np.uint8], tx: int, ty: int) -> NDArray[np.uint8]:
    """``out[y, x] = labels[y - ty, x - tx]`` (model moved by ``(tx, ty)``), 0 outside."""
    out = np.zeros_like(labels)
    h, w = labels.shape
    ys, yd = (slice(0, h - ty), slice(ty, h)) if ty >= 0 else (slice(-ty, h), slice(0, h + ty))
    xs, xd = (slice(0, w - tx), slice(tx, w)) if tx >= 0 else (slice(-tx, w), slice(0, w + tx))
    out[yd, xd] = labels[ys, xs]
    return out


def half_cycle_cue(
    roi: NDArray[Any],
    labels_a: NDArray[np.uint8],
    labels_b: NDArray[np.uint8],
    valid: NDArray[np.bool_] | None = None,
    min_pixels: int = 8,
) -> tuple[float, int]:
    """Depth cue between two poses half a cycle apart: which limb is in front?

    Poses ``a`` and ``b = a + 0.5`` put the limbs at the same places but swap
    near and far, so they disagree only about *which* limb is visible where
    two overlap (a leg over the other leg, an arm over the torso). Each part
    at each place has a reference colour, the mean over the pixels where
    both hypotheses agree that this physical part is visible; on the pixels
    where they disagree, the data should look like the part the true
    hypothesis puts in front.

    Parameters
    ----------
    roi : (h, w) or (h, w, C) ndarray
        The data frame in the ROI.
    labels_a, labels_b : (h, w) ndarray of uint8
        Part labels of the two hypotheses, aligned with ``roi``.
    valid : (h, w) ndarray of bool, optional
        Pixels to use.
    min_pixels : int
        Fewest disagreement pixels (and reference pixels per part) to decide.

    Returns
    -------
    cue : float
        Mean over disagreement pixels of ``|c - ref_b| - |c - ref_a|`` (L1
        over channels divided by their number, grey levels): positive
        favours ``a``, negative ``b``; 0 when undecidable.
    n_pixels : int
        Disagreement pixels used.
    """
    c = np.asarray(roi, dtype=np.float32)
    c = c.reshape(c.shape[0] * c.shape[1], -1)
    a = labels_a.ravel()
    b = _PHYS_SWAP[labels_b].ravel()  # b's near limb stands where a's far limb is
    use = (a > 0) & (b > 0)
    if valid is not None:
        use &= np.asarray(valid, dtype=bool).ravel()
    n_lab = len(PART_NAMES) + 1
    agree = use & (a == b)
    cnt = np.bincount(a[agree], minlength=n_lab).astype(np.float64)
    ref = np.stack(
        [np.bincount(a[agree], weights=c[agree, k], minlength=n_lab) for k in range(c.shape[1])],
        axis=1,
    ).astype(np.float64)  # bincount gives int64 when no pixel agrees (issue 17 crash)
    ok_ref = cnt >= min_pixels
    ref /= np.maximum(cnt, 1.0)[:, None]
    dis = use & (a != b)
    dis &= ok_ref[a] & ok_ref[b]
    n = int(dis.sum())
    if n < min_pixels:
        return 0.0, n
    cd = c[dis]
    da = np.abs(cd - ref[a[dis]]).mean(axis=1)
    db = np.abs(cd - ref[b[dis]]).mean(axis=1)
    return float(np.mean(db - da)), n


# --------------------------------------------------------------------------- per-frame recognition


@dataclass(frozen=True)
class RecognitionResult:
    """Per-frame posture recognition (paper Eqs. 5-8).

    Attributes
    ----------
    poses : (P,) ndarray
        Candidate poses.
    similarity : (N, P) ndarray
        Eq. 8 score of every candidate pose, each at its best alignment.
    best_pose : (N,) ndarray
        Recognised pose per frame: the half-folded argmax ``pose_half`` or
        ``pose_half + 0.5``, as the depth cue says (the plain argmax of
        ``similarity`` where the cue cannot decide).
    best_pose_edges : (N,) ndarray
        Plain argmax of ``similarity`` over all poses (Eq. 7).
    pose_half : (N,) ndarray
        Argmax in ``[0, 0.5)`` of ``max(sim(p), sim(p + 0.5))``: the pose
        modulo half a cycle.
    half_cycle_cue : (N,) ndarray
        :func:`half_cycle_cue` of ``pose_half`` against ``pose_half + 0.5``
        (positive: ``pose_half``), grey levels; 0 if undecidable.
    half_peak : (N,) ndarray
        Best half-folded similarity of the frame.
    confidence : (N,) ndarray
        Peak prominence: ``(max - median) / max`` of the half-folded
        similarity, 0 for frames without edges (line-fit weights).
    scale, offset : (N,) and (N, 2) ndarrays
        Alignment of the best pose: model scale factor and offset
        ``(tx, ty)`` in frame pixels.
    n_edges : (N,) ndarray of int
        Data edge pixels used per frame.
    seconds : float
        Wall time of the matching, all frames (excluding the bank).
    """

    poses: NDArray[np.float64]
    similarity: NDArray[np.float64]
    best_pose: NDArray[np.float64]
    best_pose_edges: NDArray[np.float64]
    pose_half: NDArray[np.float64]
    half_cycle_cue: NDArray[np.float64]
    half_peak: NDArray[np.float64]
    confidence: NDArray[np.float64]
    scale: NDArray[np.float64]
    offset: NDArray[np.float64]
    n_edges: NDArray[np.int64]
    seconds: float

    @property
    def ms_per_frame(self) -> float:
        """Matching time per frame, milliseconds."""
        n = max(int(self.best_pose.size), 1)
        return 1000.0 * self.seconds / n


def _resolve_bank(
    model: WalkingModel | str | ModelBank, direction: int, bank: ModelBank | None
) -> ModelBank:
    if bank is not None:
        if bank.direction != direction:
            raise ValueError(f"bank is for direction {bank.direction}, not {direction}")
        return bank
    if isinstance(model, ModelBank):
        if model.direction != direction:
            raise ValueError(f"bank is for direction {model.direction}, not {direction}")
        return model
    return model_bank(model, direction)


def match_features(
    features: DataFeatures, bank: ModelBank, settings: MatchSettings | None = None
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Similarity of one frame to every candidate pose, each at its best alignment.

    Parameters
    ----------
    features : DataFeatures
    bank : ModelBank
    settings : MatchSettings, optional

    Returns
    -------
    similarity : (P,) ndarray
        Eq. 8 score per pose (:func:`pose_similarity` at the best alignment).
    scale_index, tx, ty : (P,) ndarrays of int64
        The alignment: index into ``bank.scales`` and model offset in
        canonical pixels (see :func:`walker._kernels.align_poses`).
    """
    st = settings or MatchSettings()
    if features.edges.shape != (bank.geometry.height, bank.geometry.width):
        raise ValueError(f"features of shape {features.edges.shape} do not fit the bank's ROI")
    xs, ys, os_, n_data, dist, phase, *_ = _kernel_args(features, bank, st)
    # walker._kernels.align_poses on padded, interleaved maps (walker._kernels.matching):
    # the same scores bit for bit, about a third less time
    pad = max(int(st.max_shift), 0)
    inv_tau = 1.0 / st.truncate
    mmaps, mbase = _packed_bank(bank, pad)
    width = bank.geometry.width + 2 * pad
    return _packed.align_poses_packed(
        _packed.flat_index(xs, ys, pad, width),
        os_,
        n_data,
        _packed.pack_data_maps(dist, phase, pad, inv_tau),
        mmaps,
        mbase,
        bank.edge_o,
        bank.offsets,
        int(bank.scales.size),
        bank.n_poses,
        width,
        bank.unit_scale_index,
        pad,
        inv_tau,
        st.orient_tol,
        st.reverse_weight,
    )


# the banks' packed model maps (walker._kernels.matching), per padding; they go with the bank
_PACKED: weakref.WeakKeyDictionary[ModelBank, dict[int, tuple[Any, Any]]] = (
    weakref.WeakKeyDictionary()
)


def _packed_bank(bank: ModelBank, pad: int) -> tuple[Any, Any]:
    """``bank``'s model maps and edge pixels packed for ``align_poses_packed``, kept."""
    per = _PACKED.setdefault(bank, {})
    if pad not in per:
        width = bank.geometry.width + 2 * pad
        per[pad] = (
            _packed.pack_model_maps(bank.dist, bank.phase, pad),
            _packed.flat_index(bank.edge_x, bank.edge_y, pad, width),
        )
    return per[pad]


def recognize_poses(
    frames: Sequence[NDArray[np.uint8]] | NDArray[np.uint8],
    torso: ArrayLike,
    body_height: ArrayLike,
    direction: int,
    model: WalkingModel | str | ModelBank = "cgm23",
    *,
    bank: ModelBank | None = None,
    masks: Sequence[NDArray[Any] | None] | None = None,
    settings: MatchSettings | None = None,
    progress: Callable[[int, int], None] | None = None,
    features: Mapping[int, DataFeatures] | None = None,
) -> RecognitionResult:
    """Best model pose of every frame by edge distance/phase map matching.

    Per frame: :func:`data_features` (Canny in the resampled ROI),
    :func:`match_features` (similarity curve), the half-folded argmax
    (pose modulo 0.5), and :func:`half_cycle_cue` between that pose and the
    pose half a cycle away. Where ``|cue| < settings.min_cue`` the plain
    argmax of the similarity decides the half cycle.

    Parameters
    ----------
    frames : sequence of (M, N) or (M, N, 3) ndarray of uint8
        Grey or BGR frames (colour gives better edges and depth cue); edge
        images (0/255) work too, but carry no depth cue.
    torso : (N, 2) array_like
        Torso centre ``(u, v)`` per frame, frame pixels (e.g. from
        :func:`walker.pursuit.track_head_torso`, or
        :func:`placement_from_boxes`).
    body_height : float or (N,) array_like
        Walker standing height per frame, frame pixels.
    direction : {+1, -1}
        Walking direction.
    model : WalkingModel, str or ModelBank
        The walking prior (or a prepared bank); banks are cached.
    bank : ModelBank, optional
        Overrides ``model``.
    masks : sequence of ((M, N) bool ndarray or None), optional
        Walker masks per frame: restrict the data edges to the walker.
    settings : MatchSettings, optional
    progress : callable, optional
        ``progress(done, total)``: called before each frame is matched
        (``done`` of ``total`` frames done).
    features : mapping frame index -> DataFeatures, optional
        Features already computed for some frames by :func:`data_features` with
        these frames, torso centres, heights, masks and settings and the bank's
        geometry (the capture's choice of the prior computes them for every
        third frame): used instead of computing them again.

    Returns
    -------
    RecognitionResult
    """
    st = settings or MatchSettings()
    bk = _resolve_bank(model, direction, bank)
    n = len(frames)
    tor = np.asarray(torso, dtype=float).reshape(-1, 2)
    hts = np.broadcast_to(np.asarray(body_height, dtype=float), (n,))
    if tor.shape[0] != n:
        raise ValueError(f"{tor.shape[0]} torso centres for {n} frames")
    if masks is not None and len(masks) != n:
        raise ValueError(f"{len(masks)} masks for {n} frames")
    acc = _Accumulator(n, bk)
    t0 = time.perf_counter()
    for i in range(n):
        if progress is not None:
            progress(i, n)
        feat = None if features is None else features.get(i)
        if feat is None:
            m = None if masks is None else masks[i]
            feat = data_features(frames[i], tor[i], float(hts[i]), bk.geometry, st, m)
        acc.add(i, feat, bk, st)
    return acc.result(time.perf_counter() - t0)


class _Accumulator:
    """Per-frame decisions of :func:`recognize_poses`, collected into arrays."""

    def __init__(self, n: int, bank: ModelBank) -> None:
        p = bank.n_poses
        self.sim = np.zeros((n, p))
        self.best = np.zeros(n)
        self.best_e = np.zeros(n)
        self.p_half = np.zeros(n)
        self.cue = np.zeros(n)
        self.peak = np.zeros(n)
        self.conf = np.zeros(n)
        self.scale = np.ones(n)
        self.offset = np.zeros((n, 2))
        self.n_edges = np.zeros(n, dtype=np.int64)
        self.poses = bank.poses.copy()

    def add(self, i: int, feat: DataFeatures, bk: ModelBank, st: MatchSettings) -> None:
        half = bk.n_poses // 2
        sim, si, tx, ty = match_features(feat, bk, st)
        self.sim[i] = sim
        self.n_edges[i] = feat.xs.size
        folded = np.maximum(sim[:half], sim[half:])  # pose modulo half a cycle
        k = int(np.argmax(folded))
        j = int(np.argmax(sim))
        jk = k if sim[k] >= sim[k + half] else k + half
        self.p_half[i] = bk.poses[k]
        self.best_e[i] = bk.poses[j]
        self.peak[i] = folded[k]
        self.conf[i] = (folded[k] - np.median(folded)) / folded[k] if folded[k] > 0 else 0.0
        # depth cue between pose k and k + P/2, at the better one's alignment
        sj, tj = int(si[jk]), (int(tx[jk]), int(ty[jk]))
        la = _shifted(bk.labels[sj, k], *tj)
        lb = _shifted(bk.labels[sj, k + half], *tj)
        cue, _ = half_cycle_cue(feat.roi, la, lb, feat.valid, st.min_cue_pixels)
        self.cue[i] = cue
        if abs(cue) >= st.min_cue:
            self.best[i] = bk.poses[k] if cue > 0 else bk.poses[k + half]
        else:
            self.best[i] = bk.poses[jk]
        self.scale[i] = bk.scales[sj]
        self.offset[i] = np.array(tj, float) / feat.affine[0, 0]

    def result(self, seconds: float) -> RecognitionResult:
        return RecognitionResult(
            poses=self.poses,
            similarity=self.sim,
            best_pose=self.best,
            best_pose_edges=self.best_e,
            pose_half=self.p_half,
            half_cycle_cue=self.cue,
            half_peak=self.peak,
            confidence=self.conf,
            scale=self.scale,
            offset=self.offset,
            n_edges=self.n_edges,
            seconds=seconds,
        )

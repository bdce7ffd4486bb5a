"""The model walker's templates: edge, distance and phase maps of the walking prior
rendered at every candidate pose and scale (:class:`ModelBank`), built once and
kept in a bounded cache (:func:`model_bank`) (:mod:`walker.recognize`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from walker._lru import LRUCache
from walker.body import PART_NAMES, WINTER, BodyShape, Pose, Proportions
from walker.gait import WalkingModel
from walker.recognize.features import distance_phase_maps, edge_orientation
from walker.recognize.geometry import CanonicalFrame
from walker.render import edges_from_labels, render_part_masks

__all__ = [
    "BANK_CACHE_SIZE",
    "ModelBank",
    "model_bank",
]

# --------------------------------------------------------------------------- model bank


_PHYS_SWAP = np.arange(len(PART_NAMES) + 1, dtype=np.uint8)
for _i, _n in enumerate(PART_NAMES):
    if _n.endswith("_near"):
        _j = PART_NAMES.index(_n[: -len("near")] + "far")
        _PHYS_SWAP[_i + 1], _PHYS_SWAP[_j + 1] = _j + 1, _i + 1


@dataclass(frozen=True, eq=False)
class ModelBank:
    """Model walker edge images, distance and phase maps at the candidate poses.

    Everything is rendered in the canonical ROI (:class:`CanonicalFrame`),
    the model's torso centre at the ROI's ``centre``, for each scale in
    ``scales`` (relative to the canonical height) and each pose.

    Attributes
    ----------
    model_name : str
        Walking model the angles come from.
    direction : {+1, -1}
        Walking direction (+1: right).
    geometry : CanonicalFrame
    poses : (P,) ndarray
        Candidate poses ``k / P``, ``P`` even.
    scales : (S,) ndarray
        Scale factors of the model, ascending; one of them is 1.
    angles : (P, 12) ndarray
        Model angles at the candidate poses, degrees.
    dist, phase : (S, P, h, w) ndarray of float32
        Distance map (Eq. 5) and phase map (Eq. 6) of each model edge image.
    labels : (S, P, h, w) ndarray of uint8
        Part labels (:func:`walker.render.render_part_masks`).
    edge_x, edge_y : (E,) ndarray of int32
        Model edge pixels of all (scale, pose) pairs, concatenated row-major.
    edge_o : (E,) ndarray of float32
        Their orientation (structure tensor of the edge image), ``[0, pi)``.
    offsets : (S * P + 1,) ndarray of int64
        Pair ``(s, p)`` owns ``edge_*[offsets[s*P + p] : offsets[s*P + p + 1]]``.
    reach : (h, w) ndarray of float32
        Distance to the nearest edge of any candidate (data edges farther than
        the truncation plus the search range score 0 for every candidate and
        are skipped by the matching).
    """

    model_name: str
    direction: int
    geometry: CanonicalFrame
    poses: NDArray[np.float64]
    scales: NDArray[np.float64]
    angles: NDArray[np.float64]
    dist: NDArray[np.float32] = field(repr=False)
    phase: NDArray[np.float32] = field(repr=False)
    labels: NDArray[np.uint8] = field(repr=False)
    edge_x: NDArray[np.int32] = field(repr=False)
    edge_y: NDArray[np.int32] = field(repr=False)
    edge_o: NDArray[np.float32] = field(repr=False)
    offsets: NDArray[np.int64] = field(repr=False)
    reach: NDArray[np.float32] = field(repr=False)

    @property
    def n_poses(self) -> int:
        """P."""
        return int(self.poses.size)

    @property
    def unit_scale_index(self) -> int:
        """Index of scale 1 in :attr:`scales`."""
        return int(np.argmin(np.abs(self.scales - 1.0)))

    def edge_image(self, pose_index: int, scale_index: int | None = None) -> NDArray[np.uint8]:
        """Model edge image ``(h, w)`` uint8 (255 on edges) of one candidate."""
        s = self.unit_scale_index if scale_index is None else int(scale_index)
        k = s * self.n_poses + int(pose_index)
        a, b = self.offsets[k], self.offsets[k + 1]
        out = np.zeros((self.geometry.height, self.geometry.width), np.uint8)
        out[self.edge_y[a:b], self.edge_x[a:b]] = 255
        return out

    @classmethod
    def build(
        cls,
        model: WalkingModel,
        direction: int,
        *,
        n_poses: int = 48,
        scales: Sequence[float] = (0.95, 1.0, 1.05),
        canonical_height: float = 64.0,
        margin: int = 6,
        proportions: Proportions = WINTER,
    ) -> ModelBank:
        """Render the bank (about 0.1 s for 48 poses x 3 scales).

        Parameters
        ----------
        model : WalkingModel
            Source of the candidate postures (``model.angles(k / n_poses)``).
        direction : {+1, -1}
        n_poses : int
            Candidate poses per cycle; must be even (pose pairs ``p``,
            ``p + 0.5`` are compared for the half-cycle cue).
        scales : sequence of float
            Model scales relative to the canonical height; must include 1.
        canonical_height : float
            ``H0``, the body height the ROI is resampled to.
        margin : int
            ROI margin in pixels.
        proportions : Proportions
            Body proportions of the model walker.
        """
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {direction}")
        if n_poses < 4 or n_poses % 2:
            raise ValueError(f"n_poses must be an even number >= 4, got {n_poses}")
        sc = np.sort(np.asarray(scales, dtype=float).ravel())
        if sc.size == 0 or np.min(np.abs(sc - 1.0)) > 1e-9 or np.any(sc <= 0):
            raise ValueError(f"scales must be positive and include 1.0, got {scales}")
        geo = CanonicalFrame.for_height(canonical_height, margin)
        poses = np.arange(n_poses) / n_poses
        angles = model.angles(poses)
        n_s = sc.size
        shape_hw = (n_s, n_poses, geo.height, geo.width)
        dist = np.empty(shape_hw, np.float32)
        phase = np.empty(shape_hw, np.float32)
        labels = np.empty(shape_hw, np.uint8)
        xs, ys, os_, counts = [], [], [], [0]
        cx, cy = geo.centre
        for si, s in enumerate(sc):
            shape = BodyShape(geo.body_height * float(s), proportions)
            for j in range(n_poses):
                lab = render_part_masks(shape, Pose(cx, cy, angles[j]), direction, geo.size)
                edges = edges_from_labels(lab)
                orient = edge_orientation(edges)
                dist[si, j], phase[si, j] = distance_phase_maps(edges, orient)
                labels[si, j] = lab
                ey, ex = np.nonzero(edges)
                xs.append(ex.astype(np.int32))
                ys.append(ey.astype(np.int32))
                os_.append(orient[ey, ex])
                counts.append(ex.size)
        return cls(
            model_name=model.name,
            direction=int(direction),
            geometry=geo,
            poses=poses,
            scales=sc,
            angles=angles,
            dist=dist,
            phase=phase,
            labels=labels,
            edge_x=np.concatenate(xs),
            edge_y=np.concatenate(ys),
            edge_o=np.concatenate(os_).astype(np.float32),
            offsets=np.cumsum(counts).astype(np.int64),
            reach=dist.min(axis=(0, 1)),
        )


#: Most model banks kept by :func:`model_bank` (one capture with ``model="auto"`` uses
#: seven per walking direction: six priors at 24 poses, the chosen one at 48;
#: a 48-pose bank is about 7 MB).
BANK_CACHE_SIZE = 16
_BANK_CACHE: LRUCache[ModelBank] = LRUCache(BANK_CACHE_SIZE, disk="model_banks")


def model_bank(
    model: WalkingModel | str = "cgm23",
    direction: int = 1,
    *,
    n_poses: int = 48,
    scales: Sequence[float] = (0.95, 1.0, 1.05),
    canonical_height: float = 64.0,
    margin: int = 6,
    proportions: Proportions = WINTER,
) -> ModelBank:
    """A cached :meth:`ModelBank.build` (one bank per model, direction and settings).

    ``model`` may be a :class:`WalkingModel` or a model name for
    :meth:`WalkingModel.load`. The cache key uses the model's name, so two
    different models must not share a name. The cache keeps the
    :data:`BANK_CACHE_SIZE` most recently used banks.
    """
    wm = WalkingModel.load(model) if isinstance(model, str) else model
    key = (
        wm.name,
        wm.far_offset,
        int(direction),
        int(n_poses),
        tuple(float(s) for s in scales),
        float(canonical_height),
        int(margin),
        proportions,
    )
    return _BANK_CACHE.get_or_build(
        key,
        lambda: ModelBank.build(
            wm,
            direction,
            n_poses=n_poses,
            scales=scales,
            canonical_height=canonical_height,
            margin=margin,
            proportions=proportions,
        ),
    )

"""Find a pointing index finger in one frame, without a known skin colour.

``fingermouse track VIDEO --init auto`` and the tracker's re-acquisition
after a loss use :func:`find_finger`. It returns the four joint points
(``mcp``, ``pip``, ``dip``, ``tip``, image pixels, x right, y down), the
flexion side ``flex_sign`` (DESIGN.md, "Finger conventions") and a score in
[0, 1], or None when no pointing finger is in view.

How (details and measurements in ``docs/autoinit.md``):

1. **Coarse search** on the frame shrunk by an integer factor to about
   288 px. The usual generic YCrCb skin box (Cr 133-173, Cb 77-127) gives
   candidate skin. Morphological openings with discs of growing radius
   (two distance transforms each; large radii on a halved mask) remove
   everything thinner than the disc: what an opening takes away from a skin
   region and that still touches what it keeps is a *protrusion* (a finger
   on a hand, a hand on an arm). A protrusion is kept if its far end does
   not touch the image border and it is attached to something bigger; of
   the protrusions that end at the same fingertip, up to the radius where
   the protrusion's width jumps (the opening starts to eat the hand), the
   best scoring one (long, thin, of even width, straight, a hand at its
   base) gives the finger's axis.
2. **Measurement at full resolution** along that axis. A skin model (the
   tracker's own :class:`~fingermouse.likelihood.SkinModel`, a Gaussian in
   the Cr-Cb plane) is learned from the middle of the candidate finger, so no
   skin colour needs to be known in advance; its probability map is sampled on
   a grid aligned with the axis. Per row: the finger's cross-section (edges,
   width, centre). The tip is where the finger's span empties; the *web* is
   where, going back from the middle, skin first appears right beside the
   finger (the curled fingers, the thumb or the palm); the mcp lies a little
   behind the web on the finger's centre line, and pip and dip sit at the
   anatomical fractions 0.467 and 0.757 of the mcp -> tip arc length.
3. **flex_sign**: the rest of the hand (curled fingers, palm) lies on the
   palm side of the finger, and flexion turns the finger toward the palm. The
   palm side is ``flex_sign * (-dy, dx)`` of the finger direction (dx, dy):
   the side where skin first appears beside the finger at the web, else the
   side of the axis where most of the hand's skin lies.
4. **Score**: sqrt(geometric mean x minimum) of cue scores in [0, 1]: a
   hand attached at the base and going on behind the web along the axis and
   across it, the length of the free part, an even width, skin contrast
   across the finger's sides, straightness. 0.6 and more is confident.
5. **Where the background is skin-coloured too** (a wood desk, a face):
   when the box gives no confident finger, the search runs again on the box
   pixels that *moved* (``moving``, from
   :class:`fingermouse.motion_cue.MotionCue`: a hand of the background's
   colour still moves against it), with the skin map of step 2 kept to
   them and an ``outline`` cue (the finger's outline an edge of this frame,
   not of the background it moved against); then, where most of the frame
   is inside the box, on the box pixels unlike the border's colour
   (:func:`unlike_background`). :class:`ModelFinder` keeps the motion
   cue's frames for one video; after a track has started it leaves the
   search unlike the border's colour out (a hand coming back into view
   moves, and the motion cue finds it).

A full frame takes about 6-10 ms for 640x480 (one core, OpenCV and NumPy).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from fingermouse.autoinit_measure import BBox, _measure, _ramp
from fingermouse.geometry import JOINT_NAMES
from fingermouse.motion_cue import MotionCue, shrink, work_factor
from fingermouse.params import CONFIDENT_SCORE  # a confident detection scores this or more

#: the longer image side of the coarse search, about (pixels)
WORK_SIDE = 288
#: generic YCrCb skin box (Y, Cr, Cb lower and upper bounds): the usual
#: Cr 133-173, Cb 77-127 (Chai & Ngan 1999), minus the darkest pixels
SKIN_BOX_LO = (20, 133, 77)
SKIN_BOX_HI = (255, 173, 127)
#: the background's colour (:func:`unlike_background`): the border strip
#: (fraction of the shorter side), refits, inliers kept per refit, a variance
#: floor (per channel, levels^2) and the squared Mahalanobis distance above
#: which a pixel is unlike it
BORDER_FRACTION = 0.08
BG_FIT_ROUNDS = 3
BG_INLIER_FRACTION = 0.7
BG_MIN_VAR = 4.0
BG_MIN_DIST2 = 16.0
#: where more of the frame than this is inside the skin box and no confident
#: finger is found, the box is searched again without the background's colour
#: (the standard scenes: 9-25% inside the box; wood desks: 85-96%)
MAX_BOX_FRACTION = 0.5
#: the outline cue of a finger found on the skin that moved: 0 at this share
#: of its outline's edge strength in the newest frame, 1 at this (measured on
#: desk_0003 and skin_surfaces_0005: fingers where they are 0.60-0.78, where
#: the hand had been 0.13-0.31)
OUTLINE_LO, OUTLINE_HI = 0.4, 0.6
#: below this score find_finger returns None
MIN_SCORE = 0.3
#: before a track has started, a finger found by its motion (the search on
#: the skin that moved) must score this much, not just CONFIDENT_SCORE. At
#: start-up what moves is often a press: on 60-frame cuts of the desk and
#: skin_surfaces tuning seeds the motion search's confident detections
#: scored 0.98 in the median where right (10th percentile 0.71), 0.73 where
#: wrong (90th 0.94), mostly a bent finger read as a short straight one;
#: replayed on those cuts, wrong starts 16 -> 11 of 40 clips at 0.75 (6 at
#: 0.85). Tracked on the tuning seeds cut to 90 frames (--init auto):
#: skin_surfaces 0.476 -> 0.516, desk 0.809 -> 0.786 (desk_0012's right
#: start scored 0.65; 0.85 left desk_0001 and _0012 without any start: 0.745)
MOTION_START_SCORE = 0.75
#: at most this many coarse candidates are measured at full resolution
MAX_REFINED = 3


@dataclass(frozen=True, eq=False)
class Detection:
    """A pointing finger found in one frame.

    Attributes
    ----------
    points : (4, 2) ndarray of float
        ``mcp``, ``pip``, ``dip``, ``tip`` as ``(x, y)`` pixels of the full frame.
    flex_sign : {+1, -1}
        +1 when flexion turns the finger clockwise on screen (y down), -1 for
        the mirror image.
    score : float
        Confidence in [0, 1]; 0.6 and more is a confident detection.
    width : float
        Median width of the finger's free part, pixels.
    cues : dict of str to float
        The cue scores (each in [0, 1]); ``score`` is the square root of their
        geometric mean times their minimum.
    """

    points: np.ndarray
    flex_sign: int
    score: float
    width: float = 0.0
    cues: dict[str, float] = field(default_factory=dict)

    @property
    def mcp(self) -> np.ndarray:
        """The knuckle, ``(x, y)`` pixels."""
        return self.points[0]

    @property
    def pip(self) -> np.ndarray:
        """The PIP joint (the cursor), ``(x, y)`` pixels."""
        return self.points[1]

    @property
    def dip(self) -> np.ndarray:
        """The DIP joint, ``(x, y)`` pixels."""
        return self.points[2]

    @property
    def tip(self) -> np.ndarray:
        """The far end of the fingertip, ``(x, y)`` pixels."""
        return self.points[3]

    @property
    def length(self) -> float:
        """The finger's length mcp -> pip -> dip -> tip, pixels."""
        return float(np.sum(np.linalg.norm(np.diff(self.points, axis=0), axis=1)))

    def to_init(self) -> dict[str, Any]:
        """The INIT.json form, also what ``FingerTracker.initialize`` takes.

        Returns
        -------
        dict
            ``{"mcp": [x, y], "pip": [x, y], "dip": [x, y], "tip": [x, y],
            "flex_sign": 1 | -1}``.
        """
        out: dict[str, Any] = {
            n: [round(float(p[0]), 3), round(float(p[1]), 3)]
            for n, p in zip(JOINT_NAMES, self.points, strict=True)
        }
        out["flex_sign"] = int(self.flex_sign)
        return out


@dataclass(frozen=True)
class _Candidate:
    """A protrusion found by the coarse search (coordinates of the small image)."""

    radius: float
    base: np.ndarray
    tip: np.ndarray
    half_width: float
    flex_sign: int
    cues: dict[str, float]

    @property
    def score(self) -> float:
        return _combine(self.cues)


#: cues that only ever lower a score: it is multiplied by them, not combined
#: with them (a cue of 1 in the geometric mean would raise every score; with
#: ``proportion`` combined, cam1_test's fallback found a confident "finger"
#: at frame 3 where it had found none before frame 18: 0.979 -> 0.918)
PENALTIES = ("proportion",)


def _combine(cues: dict[str, float]) -> float:
    """sqrt(geometric mean x minimum) of the cue scores: one bad cue weighs
    more than in a plain mean, but several good ones still count; times
    the :data:`PENALTIES` cues."""
    factor = float(np.prod([np.clip(cues[k], 0.0, 1.0) for k in PENALTIES if k in cues]))
    vals = np.clip(np.array([v for k, v in cues.items() if k not in PENALTIES], float), 0, 1)
    if vals.size == 0 or np.any(vals <= 0):
        return 0.0
    return factor * float(np.sqrt(np.exp(np.mean(np.log(vals))) * vals.min()))


# ---------------------------------------------------------------------------
# coarse search
# ---------------------------------------------------------------------------


def skin_mask(frame: np.ndarray) -> np.ndarray:
    """The generic skin box of a BGR frame.

    Parameters
    ----------
    frame : (H, W, 3) ndarray of uint8
        BGR image.

    Returns
    -------
    (H, W) ndarray of uint8
        255 where ``SKIN_BOX_LO <= (Y, Cr, Cb) <= SKIN_BOX_HI``, else 0.
    """
    ycrcb = cv2.cvtColor(frame, cv2.COLOR_BGR2YCrCb)
    return cv2.inRange(ycrcb, SKIN_BOX_LO, SKIN_BOX_HI)


def unlike_background(ycrcb: np.ndarray) -> np.ndarray:
    """Pixels whose colour is unlike the frame's background.

    The background's colour is learned on line from the frame's border (a
    strip of :data:`BORDER_FRACTION` of the shorter side, where the hand
    covers little): a Gaussian in (Y, Cr, Cb), fitted robustly (refitted
    :data:`BG_FIT_ROUNDS` times to the :data:`BG_INLIER_FRACTION` of the
    border pixels closest to it, so the arm crossing the border and small
    objects do not count).

    Parameters
    ----------
    ycrcb : (H, W, 3) ndarray of uint8
        The frame in YCrCb.

    Returns
    -------
    (H, W) ndarray of uint8
        255 where the squared Mahalanobis distance to the background's
        colour exceeds :data:`BG_MIN_DIST2`, else 0.
    """
    h, w = ycrcb.shape[:2]
    b = max(2, int(BORDER_FRACTION * min(h, w)))
    x = np.concatenate(
        [
            ycrcb[:b].reshape(-1, 3),
            ycrcb[-b:].reshape(-1, 3),
            ycrcb[b:-b, :b].reshape(-1, 3),
            ycrcb[b:-b, -b:].reshape(-1, 3),
        ]
    ).astype(np.float64)
    keep = np.ones(len(x), bool)
    for _ in range(BG_FIT_ROUNDS):
        mu = x[keep].mean(0)
        icov = np.linalg.inv(np.cov(x[keep].T) + np.eye(3) * BG_MIN_VAR)
        d = x - mu
        d2 = ((d @ icov) * d).sum(1)
        keep = d2 <= np.quantile(d2, BG_INLIER_FRACTION)
    # the whole frame: with the Cholesky factor, |(p - mu) L|^2 per pixel
    chol = np.linalg.cholesky(icov).astype(np.float32)
    z = cv2.transform(ycrcb.astype(np.float32) - mu.astype(np.float32), chol.T)
    d2 = cv2.multiply(z, z).sum(2)
    return (d2 > BG_MIN_DIST2).astype(np.uint8) * 255


#: opening radii (pixels of the coarse image); radii above MAX_LEVEL_RADIUS are
#: applied to the mask halved (again) in size, which is 4x cheaper each time
RADIUS_STEP = 1.4
MAX_LEVEL_RADIUS = 4.2


def _radii(shape: tuple[int, int]) -> list[float]:
    r_max = min(shape) / 6.0
    out, r = [], 1.5
    while r <= r_max:
        out.append(r)
        r *= RADIUS_STEP
    return out


def _coarse_candidates(mask: np.ndarray, min_len: float) -> list[_Candidate]:
    """Protrusions of the skin mask at every opening radius.

    Coordinates, radii and widths of the candidates are pixels of ``mask``.
    """
    # radii by pyramid level: a radius above MAX_LEVEL_RADIUS goes to a coarser level
    by_level: dict[int, list[float]] = {}
    for r in _radii(mask.shape):
        level = max(0, int(np.ceil(np.log2(r / MAX_LEVEL_RADIUS))))
        by_level.setdefault(level, []).append(r)
    out: list[_Candidate] = []
    level, m = 0, mask
    for lv in sorted(by_level):
        while level < lv and min(m.shape) >= 32:
            h, w = m.shape
            m = cv2.resize(
                m[: h - h % 2, : w - w % 2], (w // 2, h // 2), interpolation=cv2.INTER_AREA
            )
            m = np.where(m >= 128, 255, 0).astype(np.uint8)
            level += 1
        k = 2.0**level
        for c in _level_candidates(m, min_len / k, [r / k for r in by_level[lv]]):
            out.append(
                _Candidate(
                    c.radius * k,
                    (c.base + 0.5) * k - 0.5,
                    (c.tip + 0.5) * k - 0.5,
                    c.half_width * k,
                    c.flex_sign,
                    c.cues,
                )
            )
    return out


def _level_candidates(mask: np.ndarray, min_len: float, radii: list[float]) -> list[_Candidate]:
    """The protrusions that openings with discs of the given radii remove."""
    h, w = mask.shape
    pts = cv2.findNonZero(mask)
    if pts is None:
        return []
    # work inside the skin's bounding box (plus a background margin): same result
    bx, by, bw, bh = cv2.boundingRect(pts)
    cx0, cy0 = max(bx - 2, 0), max(by - 2, 0)
    cx1, cy1 = min(bx + bw + 2, w), min(by + bh + 2, h)
    crop = mask[cy0:cy1, cx0:cx1]
    on = crop > 0
    dt = cv2.distanceTransform(crop, cv2.DIST_L2, 5)
    # the crop keeps the image border where the skin reaches it
    border = (cx0 == 0, cy0 == 0, cx1 == w, cy1 == h)
    off = np.array([cx0, cy0], float)
    out = []
    for r in radii:
        core = dt > r
        if not core.any():
            break
        # opening = the pixels within r of a pixel farther than r from the background
        reach = cv2.distanceTransform(np.where(core, 0, 255).astype(np.uint8), cv2.DIST_L2, 5)
        body = (reach <= r) & on
        resid = (on & ~body).astype(np.uint8)
        rp = cv2.findNonZero(resid)
        if rp is None:
            continue
        rx, ry, rw, rh = cv2.boundingRect(rp)
        if max(rw, rh) < 0.6 * min_len:
            continue
        n, labels, stats, _ = cv2.connectedComponentsWithStats(
            resid[ry : ry + rh, rx : rx + rw], connectivity=8
        )
        body_near = cv2.dilate(body.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        for k in range(1, n):
            x0, y0, bw_, bh_, area = (int(v) for v in stats[k])
            if area < max(6.0, 0.5 * min_len * r) or max(bw_, bh_) < 0.6 * min_len:
                continue
            c = _protrusion(
                labels[y0 : y0 + bh_, x0 : x0 + bw_] == k,
                (x0 + rx, y0 + ry, area),
                dt,
                on,
                body_near,
                r,
                min_len,
                border,
            )
            if c is not None:
                out.append(
                    _Candidate(
                        c.radius, c.base + off, c.tip + off, c.half_width, c.flex_sign, c.cues
                    )
                )
    return out


def _protrusion(
    comp: np.ndarray,
    where: tuple[int, int, int],
    dt: np.ndarray,
    on: np.ndarray,
    body_near: np.ndarray,
    r: float,
    min_len: float,
    border: tuple[bool, bool, bool, bool],
) -> _Candidate | None:
    """Axis, width and cues of one protrusion; None if it cannot be a finger.

    ``comp`` is the protrusion's mask inside its bounding box, whose top-left
    corner and pixel count are ``where``; the other arrays cover the search
    region. ``border`` says which sides of the search region are image borders
    (left, top, right, bottom).
    """
    h, w = on.shape
    x0, y0, area = where
    bh, bw = comp.shape
    sl = (slice(y0, y0 + bh), slice(x0, x0 + bw))
    if float(dt[sl][comp].max()) < 0.45 * r:
        return None  # a sliver along the body's outline
    cy, cx = np.nonzero(comp & body_near[sl])
    if cx.size < 2:
        return None  # not attached to anything bigger: a blob, not a finger
    ys, xs = np.nonzero(comp)
    pts = np.stack([xs + x0, ys + y0], 1).astype(float)
    base = np.array([cx.mean() + x0, cy.mean() + y0])
    rel = pts - base
    dist = np.hypot(rel[:, 0], rel[:, 1])
    j = int(np.argmax(dist))
    tip, length = pts[j], float(dist[j])
    if length < 0.6 * min_len:
        return None
    at_border = (
        (border[0] and tip[0] <= 1)
        or (border[1] and tip[1] <= 1)
        or (border[2] and tip[0] >= w - 2)
        or (border[3] and tip[1] >= h - 2)
    )
    if at_border:
        return None  # ends at the image border (an arm leaving the frame)
    axis = (tip - base) / length
    nrm = np.array([-axis[1], axis[0]])
    s = rel @ axis
    v = rel @ nrm
    # half-width profile: the largest distance-to-background per axial bin
    nb = max(4, int(length / max(r, 1.0)))
    bins = np.clip((s / length * nb).astype(int), 0, nb - 1)
    prof = np.zeros(nb)
    np.maximum.at(prof, bins, dt[ys + y0, xs + x0])
    mid = prof[int(0.15 * nb) : max(int(0.85 * nb), int(0.15 * nb) + 1)]
    if float(np.median(mid)) <= 0.5:
        return None
    # mean half-width from the area: finer than the distance-transform steps
    hw = 0.5 * area / length
    elong = length / (2 * hw)
    cv_w = float(np.std(mid) / max(float(np.mean(mid)), 1e-6))
    spread = float(np.sqrt(12.0) * np.std(v)) / (2 * hw)  # 1 for a straight bar
    # the rest of the hand near the base: how much of it, and on which side
    rho = length
    bx0, by0 = int(max(base[0] - rho, 0)), int(max(base[1] - rho, 0))
    bx1, by1 = int(min(base[0] + rho + 1, w)), int(min(base[1] + rho + 1, h))
    other = on[by0:by1, bx0:bx1].copy()
    ix0, iy0 = max(x0 - bx0, 0), max(y0 - by0, 0)
    ix1, iy1 = min(x0 + bw - bx0, bx1 - bx0), min(y0 + bh - by0, by1 - by0)
    other[iy0:iy1, ix0:ix1] &= ~comp[
        iy0 + by0 - y0 : iy1 + by0 - y0, ix0 + bx0 - x0 : ix1 + bx0 - x0
    ]
    oy, ox = np.nonzero(other)
    od = np.stack([ox + bx0, oy + by0], 1) - base
    od = od[np.hypot(od[:, 0], od[:, 1]) <= rho]
    side = float(np.mean(od @ nrm)) if od.shape[0] else 0.0
    cues = {
        "elongation": _ramp(elong, 1.2, 3.0),
        "constant_width": _ramp(cv_w, 0.45, 0.12),
        "straight": _ramp(spread, 2.2, 1.3),
        "hand": _ramp(od.shape[0] / area, 0.3, 2.5),
    }
    return _Candidate(r, base, tip, hw, 1 if side >= 0 else -1, cues)


def _group_candidates(cands: list[_Candidate]) -> list[_Candidate]:
    """One candidate per distinct fingertip.

    Of the protrusions that end at the same tip, up to the opening radius
    where the protrusion's width jumps (a larger disc eats the hand, or takes
    the whole forearm as the "finger"), take the best scoring, the smaller
    radius of near ties (a larger one means a coarser pyramid level).
    """
    groups: list[list[_Candidate]] = []
    for c in sorted(cands, key=lambda c: c.radius):
        for g in groups:
            if np.hypot(*(g[-1].tip - c.tip)) <= max(3.0, 1.5 * g[-1].half_width):
                g.append(c)
                break
        else:
            groups.append([c])
    out = []
    for g in groups:
        # the radii up to the first jump of the protrusion's width
        upto = [g[0]]
        hw_min = g[0].half_width
        for c in g[1:]:
            if c.half_width > 1.35 * hw_min:
                break
            upto.append(c)
            hw_min = min(hw_min, c.half_width)
        top = max(c.score for c in upto)
        out.append(next(c for c in upto if c.score >= top - 0.05))
    return out


# ---------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------


def find_finger(
    frame: np.ndarray,
    *,
    min_length_px: float = 30.0,
    search_box: BBox | None = None,
    moving: np.ndarray | None = None,
    outline: Callable[[np.ndarray, float], float | None] | None = None,
    unlike: bool = True,
) -> Detection | None:
    """Find a pointing index finger seen from the side in one frame.

    Parameters
    ----------
    frame : (H, W, 3) ndarray of uint8
        BGR image.
    min_length_px : float
        Shortest finger (mcp -> tip along the finger, full-resolution pixels)
        that is reported.
    search_box : (x0, y0, x1, y1), optional
        Search only inside this box (pixels of ``frame``, clipped to it), e.g.
        around the last known position; the finger's tip must lie inside it.
        The returned points are still in ``frame``'s coordinates.
    moving : (h, w) ndarray of uint8, optional
        The pixels of ``frame`` that moved (255), at any resolution of the
        whole frame (:class:`fingermouse.motion_cue.MotionCue` gives it at the
        coarse search's). Where the skin box gives no confident finger, the
        search runs again on the skin that moved (a hand the colour of the
        background still moves against it).
    outline : callable, optional
        ``outline(points, width) -> float in [0, 1] | None`` for a finger of
        the search on ``moving`` (full-frame pixels): how much its outline is
        an edge of this frame rather than of the background the motion was
        measured against (:meth:`fingermouse.motion_cue.MotionCue.edge_support`),
        a cue of that search's score (``outline``).
    unlike : bool
        Where most of the frame is inside the skin box and no confident
        finger is found, search the skin unlike the background's colour
        (:func:`unlike_background`).

    Returns
    -------
    Detection or None
        The best finger with score at least :data:`MIN_SCORE`, else None.
    """
    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"frame must be (H, W, 3) uint8 BGR, got {frame.shape} {frame.dtype}")
    offset = np.zeros(2)
    moved_full: np.ndarray | None = None
    if moving is not None:
        moved_full = np.asarray(moving, np.uint8)
        if moved_full.shape[:2] != frame.shape[:2]:
            moved_full = cv2.resize(
                moved_full, (frame.shape[1], frame.shape[0]), interpolation=cv2.INTER_LINEAR
            )
    if search_box is not None:
        x0, y0, x1, y1 = (int(round(float(c))) for c in search_box)
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, frame.shape[1]), min(y1, frame.shape[0])
        if x1 - x0 < 16 or y1 - y0 < 16:
            return None
        frame = frame[y0:y1, x0:x1]
        if moved_full is not None:
            moved_full = moved_full[y0:y1, x0:x1]
        offset = np.array([x0, y0], float)
    h, w = frame.shape[:2]
    # an integer factor (and a frame cropped to a multiple of it) keeps the
    # area-averaging resize on OpenCV's fast path
    f = work_factor(frame.shape, WORK_SIDE)
    small = shrink(frame, f)
    ycrcb = cv2.cvtColor(small, cv2.COLOR_BGR2YCrCb)
    box = cv2.inRange(ycrcb, SKIN_BOX_LO, SKIN_BOX_HI)
    best = _search(frame, _clean(box), f, min_length_px)
    if (best is None or best.score < CONFIDENT_SCORE) and moved_full is not None:
        # the skin that moved (a hand of the background's colour moves against it)
        moved_small = cv2.inRange(shrink(moved_full, f), 128, 255)
        extra = None
        if outline is not None:

            def extra(points: np.ndarray, width: float) -> dict[str, float]:
                e = outline(points + offset, width)
                return {} if e is None else {"outline": _ramp(e, OUTLINE_LO, OUTLINE_HI)}

        other = _search(
            frame, _clean(cv2.bitwise_and(box, moved_small)), f, min_length_px, moved_full, extra
        )
        if other is not None and (best is None or other.score > best.score):
            best = other
    if (
        unlike
        and (best is None or best.score < CONFIDENT_SCORE)
        and np.mean(box) > 255 * MAX_BOX_FRACTION
    ):
        # a skin-toned background (wood, a wall) puts much of the frame inside
        # the box: search again with the skin that is unlike the background
        unlike_mask = cv2.bitwise_and(box, unlike_background(ycrcb))
        other = _search(frame, _clean(unlike_mask), f, min_length_px)
        if other is not None and (best is None or other.score > best.score):
            best = other
    if best is None or best.score < MIN_SCORE:
        return None
    if offset.any():
        best = replace(best, points=best.points + offset)
    return best


def _clean(mask: np.ndarray) -> np.ndarray:
    kernel = np.ones((3, 3), np.uint8)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
    return cv2.morphologyEx(mask, cv2.MORPH_CLOSE, kernel)


def _search(
    frame: np.ndarray,
    mask: np.ndarray,
    f: int,
    min_length_px: float,
    moving: np.ndarray | None = None,
    extra: Callable[[np.ndarray, float], dict[str, float]] | None = None,
) -> Detection | None:
    """Coarse candidates in ``mask`` (the frame shrunk by ``f``), measured at
    full resolution (on the skin that moved, when ``moving`` is given, with
    the cues ``extra(points, width)`` added); the best detection (any score)
    or None."""
    cands = _group_candidates(_coarse_candidates(mask, min_length_px / f))
    cands = sorted((c for c in cands if c.score > 0), key=lambda c: -c.score)[:MAX_REFINED]
    best: Detection | None = None
    for c in cands:
        m = _measure(
            frame,
            (c.base + 0.5) * f - 0.5,
            (c.tip + 0.5) * f - 0.5,
            c.half_width * f,
            c.flex_sign,
            min_length_px,
            moving,
        )
        if m is None:
            continue
        cues = {"hand": c.cues["hand"], **m.cues}
        if extra is not None:
            cues |= extra(m.points, m.width)
        det = Detection(m.points, m.flex_sign, _combine(cues), m.width, cues)
        if best is None or det.score > best.score:
            best = det
        if best.score >= 0.9:
            break  # good enough: the other candidates score lower coarsely
    return best


def find_finger_in_video(
    frames: Iterable[np.ndarray],
    max_frames: int = 30,
    *,
    min_score: float = CONFIDENT_SCORE,
    min_length_px: float = 30.0,
) -> tuple[int, Detection] | None:
    """The first frame where a finger is found confidently.

    Parameters
    ----------
    frames : iterable of (H, W, 3) uint8 ndarray
        BGR frames, in order (e.g. ``frame for _, _, frame in read_frames(path)``).
    max_frames : int
        Give up after this many frames.
    min_score : float
        Smallest accepted :attr:`Detection.score`.
    min_length_px : float
        Passed to :func:`find_finger`.

    Returns
    -------
    (int, Detection) or None
        The frame's index (0-based, counted in ``frames``) and the detection.
    """
    for i, frame in enumerate(frames):
        if i >= max_frames:
            break
        det = find_finger(frame, min_length_px=min_length_px)
        if det is not None and det.score >= min_score:
            return i, det
    return None


def auto_finder(min_score: float = CONFIDENT_SCORE) -> Callable[[np.ndarray], Any]:
    """The finger finder of ``--init auto``: one per video, it keeps state.

    The learned hand detector comes first
    (:class:`fingermouse.hand_detector.StableFinder`: MediaPipe's palm and
    hand-landmark models in OpenCV's DNN; at start-up two consecutive
    detections must agree). :func:`find_finger`, the model-based search of
    this module, is the fallback where the learned one finds no confident
    pointing finger or cannot run (often so on our rendered hands). Only
    detections scoring at least ``min_score`` are returned, else None.
    It also watches its frames (:class:`fingermouse.finder_watch.WatchingFinder`):
    after a start it answers "nothing" with what moved since its previous
    call, for the tracker's check of a track on nothing, and it gives a start
    that moved the finger's speed. Measured in docs/hand_detector.md,
    docs/autoinit.md and docs/benchmarks.md.
    """
    from fingermouse.finder_watch import WatchingFinder

    return WatchingFinder(min_score, fallback=ModelFinder(min_score))


def warm_up_finder(n_frames: int = 3) -> float:
    """Run a spare :func:`auto_finder` on the first frames of a generated
    clip, so that numba's cache of the search's kernels and the learned
    detector's networks are loaded: a service's first search (frames queue
    behind it) is then not late by 0.3 s. No finder's state is touched.
    Returns the seconds it took."""
    import time

    from fingermouse.synth import quick_scene, render_frames

    started = time.perf_counter()
    spare = auto_finder()
    for frame in render_frames(quick_scene("plain", n_frames=n_frames)):
        spare(frame)
    return time.perf_counter() - started


class ModelFinder:
    """The model-based search for one video: :func:`find_finger` with the
    motion cue (:class:`fingermouse.motion_cue.MotionCue`) of the frames it
    is given, in order.

    Parameters
    ----------
    min_score : float
        Detections below this are not returned.
    motion : bool
        Use the motion cue (else each frame is searched by colour alone).
    unlike_after_start : bool
        Keep the search unlike the background's colour after a start.
    motion_start_score : float
        Before a start (:meth:`reset`), a detection of the search on the skin
        that moved is returned only from this score on
        (:data:`MOTION_START_SCORE`).
    """

    def __init__(
        self,
        min_score: float = CONFIDENT_SCORE,
        motion: bool = True,
        unlike_after_start: bool = False,
        motion_start_score: float = MOTION_START_SCORE,
    ) -> None:
        self.min_score = min_score
        self.motion = MotionCue(WORK_SIDE) if motion else None
        self.unlike_after_start = unlike_after_start
        self.motion_start_score = motion_start_score
        #: a track has started from one of this finder's answers (:meth:`reset`)
        self.started = False
        #: the last call's best detection, whatever its score
        self.found: Detection | None = None

    def __call__(self, frame: np.ndarray) -> Detection | None:
        moving = self.motion(frame) if self.motion is not None else None
        outline = self.motion.edge_support if self.motion is not None else None
        unlike = self.unlike_after_start or not self.started
        found = find_finger(frame, moving=moving, outline=outline, unlike=unlike)
        self.found = found  # (any score: WatchingFinder's palm check reads it)
        if found is None:
            return None
        bar = self.min_score
        if not self.started and "outline" in found.cues:
            bar = max(bar, self.motion_start_score)  # found by its motion, at start-up
        return found if found.score >= bar else None

    def reset(self) -> None:
        """A track starts from a detection: forget the frames kept for the
        motion cue (a later re-find must not compare with the hand where it
        was found), and from now on leave out the search unlike the
        background's colour (unless ``unlike_after_start``): a hand that
        comes back into view moves, and the motion cue finds it; the colour
        search is kept for the start, where the hand may have been still."""
        self.started = True
        if self.motion is not None:
            self.motion.reset()


__all__ = [
    "CONFIDENT_SCORE",
    "Detection",
    "MIN_SCORE",
    "ModelFinder",
    "auto_finder",
    "warm_up_finder",
    "find_finger",
    "find_finger_in_video",
    "skin_mask",
]

"""Step 2 of the self-initialisation (:mod:`fingermouse.autoinit`): a candidate
finger measured at full resolution along its coarse axis.

A skin model learned from the middle of the candidate (the tracker's own
:class:`~fingermouse.likelihood.SkinModel`) is sampled on a grid aligned with
the axis; per row, the finger's cross-section (edges, width, centre) gives
the tip (where the span empties), the web (where skin first appears beside
the finger), the mcp a little behind the web, pip and dip at the anatomical
fractions of the mcp -> tip arc, the flexion side and the shape cues that
score the candidate.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fingermouse.likelihood import SkinModel

BBox = tuple[int, int, int, int]

#: PIP and DIP along mcp -> tip (phalanges 1 : 0.62 : 0.52 of the proximal length)
PIP_FRACTION = 1.0 / 2.14
DIP_FRACTION = 1.62 / 2.14
#: the mcp lies this many finger widths behind the web (measured on the synth scenes)
MCP_SETBACK = 0.4
#: the proportion cue (:func:`_proportion`): length over width 0 below the
#: first, 1 from the second to the third, 0 above the fourth; None (the
#: default): no such cue. (2.5, 3.5, 11, 14) took desk_0019 of the tuning
#: seeds (90 frames) from 0.000 to 0.078 tracked and changed no other desk
#: clip, but on cam1_test it turned down a wrong colour detection at frame 2,
#: so that the search on motion ran and started the track at frame 3 from a
#: right but model-based detection (its mcp too close to the web on a real
#: hand) instead of MediaPipe's at frame 18: 0.979 -> 0.918
PROPORTION: tuple[float, float, float, float] | None = None
#: the bounds measured (see :func:`_proportion`), for ``PROPORTION``
PROPORTION_TRIED = (2.5, 3.5, 11.0, 14.0)


def _ramp(x: float, lo: float, hi: float) -> float:
    """0 at ``lo``, 1 at ``hi``, linear between (either order)."""
    return float(np.clip((x - lo) / (hi - lo), 0.0, 1.0))


def _robust_line(x: np.ndarray, y: np.ndarray, deg: int = 1) -> np.ndarray:
    """Polynomial fit of y(x), refitted once without the worst quarter of the points."""
    coef = np.polyfit(x, y, deg)
    res = np.abs(y - np.polyval(coef, x))
    keep = res <= np.percentile(res, 75) + 1e-9
    if keep.sum() > deg + 2:
        coef = np.polyfit(x[keep], y[keep], deg)
    return coef


def _runs(prob: np.ndarray, col: int, level: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Subpixel left and right edges (column units) of the run of
    ``prob >= level`` that contains column ``col``, per row; NaN where the
    column itself is below ``level`` or the run reaches the grid's side."""
    n_s, n_v = prob.shape
    rows = np.arange(n_s)
    on = prob >= level
    cols = np.arange(n_v)[None, :]
    left = np.where(~on & (cols < col), cols, -1).max(axis=1)
    right = np.where(~on & (cols > col), cols, n_v).min(axis=1)
    valid = on[:, col] & (left >= 0) & (right < n_v)
    li = np.clip(left, 0, n_v - 2)
    ri = np.clip(right, 1, n_v - 1)
    pl0, pl1 = prob[rows, li], prob[rows, li + 1]
    pr0, pr1 = prob[rows, ri - 1], prob[rows, ri]
    lf = li + np.clip((level - pl0) / np.maximum(pl1 - pl0, 1e-6), 0, 1)
    rf = ri - 1 + np.clip((pr0 - level) / np.maximum(pr0 - pr1, 1e-6), 0, 1)
    return np.where(valid, lf, np.nan), np.where(valid, rf, np.nan)


@dataclass(frozen=True)
class _Measured:
    points: np.ndarray
    width: float
    flex_sign: int
    cues: dict[str, float]


class _SkinMap:
    """Skin probability of a region of the frame from the tracker's chroma
    model (:class:`SkinModel`) learned on the candidate finger, so that no
    skin colour needs to be known in advance; lightly blurred."""

    def __init__(
        self,
        frame: np.ndarray,
        box: BBox,
        samples: np.ndarray,
        blur: float,
        moving: np.ndarray | None = None,
    ) -> None:
        x0, y0, x1, y1 = box
        self.x0, self.y0 = x0, y0
        self.shape = frame.shape[:2]
        ycrcb = cv2.cvtColor(frame[y0:y1, x0:x1], cv2.COLOR_BGR2YCrCb)
        px = np.round(samples[:, 0] - x0).astype(int)
        py = np.round(samples[:, 1] - y0).astype(int)
        ok = (px >= 0) & (py >= 0) & (px < x1 - x0) & (py < y1 - y0)
        chroma = ycrcb[py[ok], px[ok], 1:3]
        if chroma.shape[0] < 10:
            raise ValueError("candidate finger outside the frame")
        prob = SkinModel.fit(chroma).lut[ycrcb[:, :, 1], ycrcb[:, :, 2]]
        if moving is not None:
            # skin that moved: where the background is skin-coloured too
            prob = prob * (moving[y0:y1, x0:x1].astype(np.float32) / 255.0)
        self.prob = cv2.GaussianBlur(prob, (0, 0), blur)

    def sample(self, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
        """Probability at image points (bilinear); 0 outside the frame."""
        h, w = self.shape
        grid = cv2.remap(
            self.prob,
            (gx - self.x0).astype(np.float32),
            (gy - self.y0).astype(np.float32),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        grid[(gx < 0) | (gy < 0) | (gx > w - 1) | (gy > h - 1)] = 0.0
        return grid


def _axis_grid(
    base: np.ndarray, d: np.ndarray, length: float, hw: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, float]:
    """Sample positions along (s) and across (v) the axis ``base + s d``."""
    n = np.array([-d[1], d[0]])
    ds = max(0.5, hw / 8.0, (1.6 * length + 5.5 * hw) / 160.0)
    dv = max(0.35, hw / 16.0, 8.0 * hw / 96.0)
    s = np.arange(-0.6 * length - 3.0 * hw, length + 2.5 * hw, ds)
    v = np.arange(-4.0 * hw, 4.0 * hw + dv / 2, dv)
    gx = base[0] + s[:, None] * d[0] + v[None, :] * n[0]
    gy = base[1] + s[:, None] * d[1] + v[None, :] * n[1]
    return s, v, gx, gy, ds, dv


def _hand_behind(
    on: np.ndarray, s: np.ndarray, v: np.ndarray, vc: float, s_web: float, w_ref: float
) -> tuple[float, float]:
    """Skin behind the web along the finger's axis (the hand goes on there,
    behind a bent finger's PIP it does not), and across +-2 finger widths
    (the hand is wide)."""

    def share(rows: np.ndarray, cols: np.ndarray) -> float:
        return float(on[rows][:, cols].mean()) if rows.any() and cols.any() else 0.0

    behind = share((s >= s_web - 1.5 * w_ref) & (s <= s_web), np.abs(v - vc) <= 0.5 * w_ref)
    mass = share(
        (s >= s_web - 1.0 * w_ref) & (s <= s_web - 0.25 * w_ref), np.abs(v - vc) <= 2.0 * w_ref
    )
    return behind, mass


def _measure(
    frame: np.ndarray,
    base: np.ndarray,
    tip: np.ndarray,
    hw: float,
    flex: int,
    min_len: float,
    moving: np.ndarray | None = None,
) -> _Measured | None:
    """Measure a candidate finger at full resolution along its coarse axis.

    ``base``, ``tip`` and the half-width ``hw`` are full-resolution pixels;
    ``moving`` (the frame's size, uint8), when given, keeps only the skin
    that moved.
    """
    h, w = frame.shape[:2]
    length = float(np.hypot(*(tip - base)))
    if length < 4 or hw < 0.5:
        return None
    d = (tip - base) / length
    n = np.array([-d[1], d[0]])
    s, v, gx, gy, ds, dv = _axis_grid(base, d, length, hw)
    pad = 2.0 * hw + 2.0  # room for the axis correction below
    box = (
        int(max(np.floor(gx.min() - pad), 0)),
        int(max(np.floor(gy.min() - pad), 0)),
        int(min(np.ceil(gx.max() + pad) + 1, w)),
        int(min(np.ceil(gy.max() + pad) + 1, h)),
    )
    if box[2] - box[0] < 4 or box[3] - box[1] < 4:
        return None
    # the skin model: the middle of the candidate finger
    ss = np.linspace(0.45, 0.9, 10) * length
    vs = np.linspace(-0.35, 0.35, 5) * hw
    samples = (base + ss[:, None, None] * d + vs[None, :, None] * n).reshape(-1, 2)
    try:
        skin = _SkinMap(frame, box, samples, max(0.8, hw / 10.0), moving)
    except ValueError:
        return None
    grid = skin.sample(gx, gy)
    # correct the coarse axis: the centre of the skin across the finger's middle
    mid = (s >= 0.3 * length) & (s <= 0.75 * length)
    near = np.abs(v) <= 2.0 * hw
    g = np.where(grid[mid][:, near] >= 0.5, 1.0, 0.0)
    mass = g.sum(1)
    if np.mean(mass > 0) < 0.8:
        return None
    rows = mass > 0
    cen = (g[rows] @ v[near]) / mass[rows]
    coef = _robust_line(s[mid][rows], cen)
    if abs(coef[0]) > 0.02 or abs(coef[1]) > 0.1 * hw:
        b2 = base + np.polyval(coef, 0.0) * n
        t2 = base + length * d + np.polyval(coef, length) * n
        length = float(np.hypot(*(t2 - b2)))
        base, d = b2, (t2 - b2) / length
        n = np.array([-d[1], d[0]])
        s, v, gx, gy, ds, dv = _axis_grid(base, d, length, hw)
        grid = skin.sample(gx, gy)
    lf, rf = _runs(grid, int(np.argmin(np.abs(v))), 0.5)
    valid = np.isfinite(lf)
    left = v[0] + lf * dv
    right = v[0] + rf * dv
    # the free middle of the finger must be skin all along
    mid = (s >= 0.3 * length) & (s <= 0.7 * length)
    if valid[mid].mean() < 0.8:
        return None
    mv = mid & valid
    w_ref = float(np.median((right - left)[mv]))
    if w_ref < 2.0:
        return None
    lfit = np.polyval(_robust_line(s[mv], left[mv]), s)
    rfit = np.polyval(_robust_line(s[mv], right[mv]), s)
    on = grid >= 0.5
    vv = v[None, :]

    def cover(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        band = (vv >= lo[:, None]) & (vv <= hi[:, None])
        return (on & band).sum(1) / np.maximum(band.sum(1), 1)

    inner = cover(lfit, rfit)
    i_mid = int(np.searchsorted(s, 0.5 * length))
    # tip: the first row past the middle where the finger's span is (nearly) empty
    after = np.nonzero(inner[i_mid:] < 0.15)[0]
    if after.size == 0:
        return None
    i_end = i_mid + int(after[0])
    c1, c0 = inner[i_end - 1], inner[i_end]
    s_tip = s[i_end - 1] + ds * float(np.clip((c1 - 0.15) / max(c1 - c0, 1e-6), 0, 1))
    # web: going back from the middle, the first row with skin right beside the finger
    cov_l = cover(lfit - 0.8 * w_ref, lfit - 0.3 * w_ref)
    cov_r = cover(rfit + 0.3 * w_ref, rfit + 0.8 * w_ref)
    beside = np.maximum(cov_l, cov_r)
    back = np.nonzero(beside[: i_mid + 1][::-1] > 0.5)[0]
    if back.size == 0:
        return None  # nothing attached: a finger-shaped blob, not a hand
    i_web = i_mid - int(back[0])
    s_web = float(s[i_web])
    free = s_tip - s_web
    if free < 1.5 * w_ref:
        return None
    # the centre line over the free part (quadratic: a slight, even bend)
    sel = valid & (s >= s_web + 0.3 * w_ref) & (s <= s_tip - 0.6 * w_ref)
    if sel.sum() < 6:
        return None
    centre = 0.5 * (left + right)
    deg = 2 if free > 3 * w_ref else 1
    ccoef = _robust_line(s[sel], centre[sel], deg)
    s_mcp = s_web - MCP_SETBACK * w_ref
    pts = _chain_points(ccoef, s_web, s_mcp, s_tip, base, d, n)
    # flexion side: where skin appears first beside the finger, else the coarse side
    near = (s >= s_web - 0.5 * w_ref) & (s <= s_web)
    side_r = float(cov_r[near].mean()) if near.any() else 0.0
    side_l = float(cov_l[near].mean()) if near.any() else 0.0
    flex_web = 1 if side_r > side_l else -1
    flex_sign = flex if abs(side_r - side_l) < 0.25 else flex_web
    # behind the web the hand goes on along the finger's axis; behind a
    # bent finger's "web" (its PIP seen as a straight finger's base) it does not
    behind, mass = _hand_behind(on, s, v, float(np.polyval(ccoef, s_web)), s_web, w_ref)
    # cues
    free_rows = valid & (s >= s_web + 0.5 * w_ref) & (s <= s_tip - w_ref)
    if free_rows.sum() < 3:
        return None
    widths = (right - left)[free_rows]
    wcoef = np.polyfit(s[free_rows], widths, 1)
    w_res = float(np.std(widths - np.polyval(wcoef, s[free_rows]))) / w_ref
    rows = (s >= s_web + 0.5 * w_ref) & (s <= s_tip - w_ref)
    contrast = float(inner[rows].mean() - 0.5 * (cov_l[rows].mean() + cov_r[rows].mean()))
    # bend: the turn between straight fits to the two halves of the centre line
    si, ci = s[sel], centre[sel]
    half = len(si) // 2
    a1 = np.polyfit(si[:half], ci[:half], 1)[0]
    a2 = np.polyfit(si[half:], ci[half:], 1)[0]
    bend = abs(float(np.degrees(np.arctan(a2) - np.arctan(a1))))
    total = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    if total < min_len:
        return None
    cues = {
        "hand_behind": _ramp(behind, 0.45, 0.85),
        "hand_wide": _ramp(mass, 0.25, 0.5),
        "free_length": _ramp(free / w_ref, 1.8, 3.8),
        "width_fit": _ramp(w_res, 0.25, 0.06),
        "contrast": _ramp(contrast, 0.35, 0.8),
        "bend": _ramp(bend, 45.0, 15.0),
    }
    if PROPORTION is not None:
        cues["proportion"] = _proportion(total / float(np.median(widths)))
    return _Measured(pts, float(np.median(widths)), flex_sign, cues)


def _proportion(ratio: float) -> float:
    """The finger's length (mcp -> pip -> dip -> tip) over its width: 1
    within :data:`PROPORTION`'s inner bounds, 0 outside its outer ones.

    A weak prior: what the search takes for a pointing finger when it is
    not (a bent finger read up to its PIP, or its distal part alone; a
    wrist's edge; a stripe along a finger and its hand) is often too short
    or too long for one. The synthetic hands' right detections are 5.8-7.5
    widths long (95 %), the wrong ones on the families' tuning seeds 4.9 in
    the median, a quarter under 3.7 and a tenth over 9. Real fingers are
    detected shorter (the knuckle lies further behind the web than
    :data:`MCP_SETBACK`): 2.6-5.3 on ``cam1_test``'s frames 0-210, 3.2 and
    more where confident. So the bounds are wide; even so the cue is off by
    default (:data:`PROPORTION`, which says why): it only ever lowers a
    score (:data:`fingermouse.autoinit.PENALTIES`), and what it turns down
    lets another search start the track."""
    lo0, lo1, hi1, hi0 = PROPORTION or PROPORTION_TRIED
    return min(_ramp(ratio, lo0, lo1), _ramp(ratio, hi0, hi1))


def _chain_points(
    ccoef: np.ndarray,
    s_web: float,
    s_mcp: float,
    s_tip: float,
    base: np.ndarray,
    d: np.ndarray,
    n: np.ndarray,
) -> np.ndarray:
    """mcp, pip, dip, tip on the centre line, at the anatomical arc-length fractions.

    The centre line is ``v = ccoef(s)`` over the free part and its tangent at
    the web behind it (into the hand, where it is not measured).
    """
    slope = np.polyder(ccoef)
    ss = np.linspace(s_mcp, s_tip, 200)
    v_web = np.polyval(ccoef, s_web)
    vs = np.where(
        ss >= s_web, np.polyval(ccoef, ss), v_web + np.polyval(slope, s_web) * (ss - s_web)
    )
    curve = base + ss[:, None] * d + vs[:, None] * n
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))])
    at = np.array([0.0, PIP_FRACTION, DIP_FRACTION, 1.0]) * arc[-1]
    return np.stack([np.interp(at, arc, curve[:, 0]), np.interp(at, arc, curve[:, 1])], 1)

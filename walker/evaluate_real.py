"""``walker eval --real``: the capture of a real clip scored against a MediaPipe Pose reference.

The reference (``tools/reference/pose_sports2d_demo.jsonl``, made once by
``tools/mediapipe_reference.py``, see ``tools/reference/README.md``) holds
MediaPipe Pose's 33 image landmarks per frame of the Sports2D demo clip
(``../shared/data/footage/walker/sports2d_demo/demo.mp4``), on the walker in
frames 46 to about 200. **MediaPipe is a reference with its own error, not
the truth**: a learned model whose knee angle in gait differs from
marker-based motion capture by about 5-6 degrees in the literature, and
whose landmarks jitter from frame to frame (the period it gives depends on
the estimator by about 2 %, see :func:`reference_period`). The figures
measure agreement with MediaPipe.

Compared (frames 46-200, image-plane angles, degrees, the walker's
conventions of :mod:`walker.body`):

* **period** (frames): ours (``meta.json`` ``period_frames``; the line's
  too) against MediaPipe's from the ankle separation (x of the left minus
  the right ankle): its extrema (one per step), its zero crossings and its
  autocorrelation peak;
* **knee** flexion: thigh minus shank angle from the downward vertical;
* **thigh** angle from the downward vertical (knee in front of the hip
  positive), ours ``hip - torso``;
* **hip**: thigh + trunk lean (mid-hip to mid-shoulder from the vertical),
  ours ``hip``;
* RMSE, RMSE after removing each curve's mean difference (the offset of
  differently placed joint centres), and Pearson r. Which MediaPipe leg is
  our near leg is decided once for the clip by the smaller knee RMSE.

**What the reference can and cannot tell** (``checks`` in the result, the
second table of ``walker eval --real``). The figures above are kept as they
are; beside them the same comparison is made on a reference cleaned of two
faults that are MediaPipe's or the clip's, not ours:

* **left/right label swaps**: MediaPipe labels each frame by itself, and in a
  side view it sometimes gives the left leg's landmarks the right leg's label
  for a frame or two where the legs cross (the leg landmarks jump across
  the body and back). :func:`continuous_labels` relabels each frame the way
  that moves the leg landmarks less from the frame before. This uses
  MediaPipe's own landmarks only, never our capture.
* **the walker partly out of view**: at the end of the clip she walks out
  of the frame's left edge (her front foot leaves it first); neither
  MediaPipe nor we see her legs whole there. :func:`in_view_frames` keeps the
  frames where our torso centre is at least 0.4 body heights (about half a
  stride) from both image borders. MediaPipe's period is also given over
  those frames (``checks["period_mediapipe_in_view_frames"]``): on the
  Sports2D clip its last zero crossing of frames 46-200 (194.4) comes 12.7
  frames after the one before (its half cycles are 17.8-19.7) and its last
  extremum (188.2) 15.9 after, as she leaves; frames 46-200 give 35.60-36.15,
  the frames in view (46-183) 36.63-37.24 (docs/benchmarks.md, session 17).

Which of the two legs is the near one is the same by MediaPipe's visibility
scores (the near leg's landmarks are the more visible) and by ours; per
frame, where the legs cross, the reference cannot tell them apart any better
than we can (the two knees are within a few degrees there).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from walker.body import ANGLE_NAMES

__all__ = [
    "REAL_CLIP",
    "REAL_REFERENCE",
    "REFERENCE_FRAMES",
    "continuous_labels",
    "evaluate_real",
    "format_real",
    "in_view_frames",
    "load_reference",
    "reference_angles",
    "reference_period",
]

_ROOT = Path(__file__).resolve().parents[1]
#: The real clip (development data beside the project).
REAL_CLIP = _ROOT.parent / "shared" / "data" / "footage" / "walker" / "sports2d_demo" / "demo.mp4"
#: MediaPipe Pose's landmarks on it.
REAL_REFERENCE = _ROOT / "tools" / "reference" / "pose_sports2d_demo.jsonl"
#: Frames where MediaPipe follows the walker (inclusive).
REFERENCE_FRAMES = (46, 200)

# MediaPipe Pose landmark indices (left, right)
_SHOULDER, _HIP, _KNEE, _ANKLE = (11, 12), (23, 24), (25, 26), (27, 28)


def load_reference(path: str | Path = REAL_REFERENCE) -> NDArray[np.float64]:
    """MediaPipe's image landmarks, ``(n_frames, 33, 3)`` (x, y, visibility), NaN where none."""
    lines = [json.loads(line) for line in Path(path).read_text("utf-8").splitlines() if line]
    recs = [r for r in lines if "frame" in r]
    n = max(int(r["frame"]) for r in recs) + 1
    out = np.full((n, 33, 3), np.nan)
    for r in recs:
        if r.get("image"):
            out[int(r["frame"])] = np.asarray(r["image"], dtype=float)[:, :3]
    return out


def _smooth(x: NDArray[np.float64], sigma: float) -> NDArray[np.float64]:
    k = np.arange(-int(4 * sigma), int(4 * sigma) + 1)
    w = np.exp(-0.5 * (k / sigma) ** 2)
    return np.convolve(np.pad(x, k.size // 2, mode="edge"), w / w.sum(), mode="valid")


def _from_vertical(
    p: NDArray[np.float64], q: NDArray[np.float64], direction: int
) -> NDArray[np.float64]:
    """Angle of p->q from the downward vertical, positive toward the walking direction."""
    d = q - p
    return np.degrees(np.arctan2(direction * d[:, 0], d[:, 1]))


def reference_angles(lm: NDArray[np.float64], direction: int) -> dict[str, NDArray[np.float64]]:
    """MediaPipe's thigh, knee and hip angles per leg (``*_left``, ``*_right``) and trunk."""
    hip_mid = 0.5 * (lm[:, _HIP[0], :2] + lm[:, _HIP[1], :2])
    sh_mid = 0.5 * (lm[:, _SHOULDER[0], :2] + lm[:, _SHOULDER[1], :2])
    # lean forward positive: the shoulders ahead of the hips
    trunk = np.degrees(np.arctan2(direction * (sh_mid - hip_mid)[:, 0], -(sh_mid - hip_mid)[:, 1]))
    out = {"trunk": trunk}
    for side, i in (("left", 0), ("right", 1)):
        h, k, a = lm[:, _HIP[i], :2], lm[:, _KNEE[i], :2], lm[:, _ANKLE[i], :2]
        thigh = _from_vertical(h, k, direction)
        shank = _from_vertical(k, a, direction)
        out[f"thigh_{side}"] = thigh
        out[f"knee_{side}"] = thigh - shank
        out[f"hip_{side}"] = thigh + trunk
    return out


def reference_period(
    lm: NDArray[np.float64], frames: tuple[int, int] = REFERENCE_FRAMES, sigma: float = 2.0
) -> dict[str, float]:
    """MediaPipe's gait period (frames) from the ankle separation, by three estimators.

    The separation (x of the left minus the right ankle), smoothed by a
    Gaussian of ``sigma`` frames, changes sign twice per cycle and has one
    extremum per step: ``extrema`` and ``zero_crossings`` are the mean full
    cycle between the first and the last of those events; ``autocorrelation``
    is the lag of the autocorrelation's peak near one cycle (unsmoothed
    signal, parabolic interpolation).
    """
    lo, hi = frames
    s = lm[lo : hi + 1, _ANKLE[0], 0] - lm[lo : hi + 1, _ANKLE[1], 0]
    ok = np.isfinite(s)
    t = np.arange(lo, hi + 1, dtype=float)
    s = np.interp(t, t[ok], s[ok])
    g = _smooth(s, sigma)
    z = [
        t[i] + g[i] / (g[i] - g[i + 1])
        for i in range(g.size - 1)
        if np.sign(g[i]) != np.sign(g[i + 1])
    ]
    ext = []
    for a, b in zip(z[:-1], z[1:], strict=True):
        i0, i1 = int(np.ceil(a)) - lo, int(np.floor(b)) - lo
        if i1 <= i0:
            continue
        m = i0 + int(np.argmax(np.abs(g[i0 : i1 + 1])))
        if 0 < m < g.size - 1:
            y0, y1, y2 = np.abs(g[m - 1 : m + 2])
            den = y0 - 2 * y1 + y2
            ext.append(t[m] + (0.5 * (y0 - y2) / den if den else 0.0))
    c = s - s.mean()
    lags = np.arange(c.size // 2)
    ac = np.array([np.mean(c[: c.size - k] * c[k:]) for k in lags])
    # the full-cycle peak: the highest after the first minimum (the half cycle)
    first_min = int(np.argmin(ac[: max(3, c.size // 3)]))
    k = first_min + int(np.argmax(ac[first_min : 2 * first_min + 2]))
    y0, y1, y2 = ac[k - 1 : k + 2]
    den = y0 - 2 * y1 + y2
    out = {
        "extrema": 2 * (ext[-1] - ext[0]) / (len(ext) - 1) if len(ext) > 1 else float("nan"),
        "zero_crossings": 2 * (z[-1] - z[0]) / (len(z) - 1) if len(z) > 1 else float("nan"),
        "autocorrelation": float(k + (0.5 * (y0 - y2) / den if den else 0.0)),
    }
    return {key: float(v) for key, v in out.items()}


#: MediaPipe's leg landmarks: hip, knee, ankle, heel, foot index (left, right)
_LEG_LEFT = (23, 25, 27, 29, 31)
_LEG_RIGHT = (24, 26, 28, 30, 32)


def continuous_labels(
    lm: NDArray[np.float64], frames: tuple[int, int] = REFERENCE_FRAMES
) -> tuple[NDArray[np.float64], list[int]]:
    """MediaPipe's landmarks with the left/right leg labels made continuous over ``frames``.

    Going forward from the first frame, a frame's two legs are swapped when the
    swapped labels move the leg landmarks (hip, knee, ankle, heel, toe) less
    from the (relabelled) frame before than the given ones do. Where the two
    legs' landmarks coincide this cannot tell a swap (either labelling moves
    them as much); a side view's hips, knees and feet do not all coincide at
    once. (Predicting each landmark at constant velocity instead was tried:
    on the real clip one wrong frame then turned every later frame over.)

    Returns
    -------
    (n_frames, 33, 3) ndarray, list of int
        The relabelled landmarks (a copy) and the frames that were swapped.
    """
    out = np.array(lm, dtype=float, copy=True)
    left, right = list(_LEG_LEFT), list(_LEG_RIGHT)
    swapped: list[int] = []
    lo, hi = frames
    for t in range(lo + 1, min(hi, out.shape[0] - 1) + 1):
        p, q = out[t - 1, :, :2], out[t, :, :2]

        def moved(a: list[int], b: list[int]) -> float:
            d = np.hypot(*(q[a] - p[left]).T) + np.hypot(*(q[b] - p[right]).T)  # noqa: B023
            return float(np.nansum(d))

        if np.isfinite(q[left + right]).all() and moved(right, left) < moved(left, right):
            row = out[t].copy()
            out[t, left], out[t, right] = row[right], row[left]
            swapped.append(t)
    return out, swapped


def in_view_frames(
    meta: dict[str, Any], frames: tuple[int, int] = REFERENCE_FRAMES, margin: float = 0.4
) -> NDArray[np.int64]:
    """Frames of ``frames`` where the walker is in view: our torso centre at least
    ``margin`` body heights from the left and right image borders (all frames when the
    capture's ``meta`` has no torso, heights or width)."""
    lo, hi = frames
    t = np.arange(lo, hi + 1)
    if not all(k in meta for k in ("torso", "body_height_px", "width")):
        return t
    x = np.asarray(meta["torso"], dtype=float)[t, 0]
    h = np.asarray(meta["body_height_px"], dtype=float)[t]
    ok = (x - margin * h >= 0) & (x + margin * h <= float(meta["width"]))
    return np.asarray(t[ok], dtype=np.int64)


def _compare(ours: NDArray[np.float64], ref: NDArray[np.float64]) -> dict[str, float]:
    ok = np.isfinite(ours) & np.isfinite(ref)
    d = ours[ok] - ref[ok]
    return {
        "rmse_deg": float(np.sqrt(np.mean(d**2))),
        "rmse_offset_removed_deg": float(np.std(d)),
        "offset_deg": float(np.mean(d)),
        "r": float(np.corrcoef(ours[ok], ref[ok])[0, 1])
        if np.std(ours[ok]) > 0 and np.std(ref[ok]) > 0
        else float("nan"),
        "frames": int(ok.sum()),
    }


def evaluate_real(meta: dict[str, Any], reference: NDArray[np.float64]) -> dict[str, Any]:
    """Our capture (``meta.json`` content) against the MediaPipe reference landmarks."""
    lo, hi = REFERENCE_FRAMES
    direction = int(meta["direction"])
    sl = slice(lo, hi + 1)
    ours = {n: np.asarray(meta["angles_deg"][n], dtype=float)[sl] for n in ANGLE_NAMES}
    rec = {n: np.asarray(meta["recognition_angles_deg"][n], dtype=float)[sl] for n in ANGLE_NAMES}
    ref = {k: v[sl] for k, v in reference_angles(reference, direction).items()}
    period = reference_period(reference)
    mp_values = [v for v in period.values() if np.isfinite(v)]

    def knee_rmse(near: str) -> float:
        return _compare(ours["knee_near"], ref[f"knee_{near}"])["rmse_deg"]

    near = "left" if knee_rmse("left") <= knee_rmse("right") else "right"
    far = "right" if near == "left" else "left"
    joints: dict[str, Any] = {}
    for name, src in (("tracking", ours), ("recognition", rec)):
        per: dict[str, Any] = {}
        for side, leg in (("near", near), ("far", far)):
            per[f"knee_{side}"] = _compare(src[f"knee_{side}"], ref[f"knee_{leg}"])
            per[f"thigh_{side}"] = _compare(src[f"hip_{side}"] - src["torso"], ref[f"thigh_{leg}"])
            per[f"hip_{side}"] = _compare(src[f"hip_{side}"], ref[f"hip_{leg}"])
        per["trunk"] = _compare(src["torso"], ref["trunk"])
        joints[name] = per
    # the same on a reference cleaned of MediaPipe's label swaps and the frames where
    # the walker is partly out of view (see the module docstring)
    fixed, swapped = continuous_labels(reference)
    keep = in_view_frames(meta) - lo
    ref_c = {k: v[sl][keep] for k, v in reference_angles(fixed, direction).items()}
    vis = {
        leg: float(np.nanmean(reference[sl][:, list(idx), 2]))
        for leg, idx in (("left", _LEG_LEFT), ("right", _LEG_RIGHT))
    }
    clean: dict[str, Any] = {}
    for side, leg in (("near", near), ("far", far)):
        clean[f"knee_{side}"] = _compare(ours[f"knee_{side}"][keep], ref_c[f"knee_{leg}"])
        thigh = (ours[f"hip_{side}"] - ours["torso"])[keep]
        clean[f"thigh_{side}"] = _compare(thigh, ref_c[f"thigh_{leg}"])
        clean[f"hip_{side}"] = _compare(ours[f"hip_{side}"][keep], ref_c[f"hip_{leg}"])
    checks: dict[str, Any] = {
        "mediapipe_label_swaps": swapped,
        "in_view_frames": [int(keep.size), int(hi - lo + 1)],
        "last_in_view_frame": int(keep[-1] + lo) if keep.size else None,
        "mediapipe_leg_visibility": vis,
        "near_leg_by_visibility": max(vis, key=lambda k: vis[k]),
        "tracking_clean": clean,
    }
    if keep.size > 1:
        in_view = reference_period(reference, (int(keep[0] + lo), int(keep[-1] + lo)))
        checks["period_mediapipe_in_view_frames"] = in_view
        iv = [v for v in in_view.values() if np.isfinite(v)]
        if iv:
            checks["period_error_pct_range_in_view"] = [
                100.0 * (float(meta["period_frames"]) / max(iv) - 1.0),
                100.0 * (float(meta["period_frames"]) / min(iv) - 1.0),
            ]
    ours_p = float(meta["period_frames"])
    return {
        "checks": checks,
        "reference": "MediaPipe Pose 0.10.21 (legacy API, model complexity 1): a reference "
        "with its own error (about 5-6 deg at the knee in gait), not the truth",
        "frames": [lo, hi],
        "near_leg_is_mediapipe": near,
        "period_frames": ours_p,
        "period_line_frames": float(meta["recognition"]["period_frames"]),
        "period_mediapipe_frames": period,
        "period_error_pct_range": [
            100.0 * (ours_p / max(mp_values) - 1.0),
            100.0 * (ours_p / min(mp_values) - 1.0),
        ],
        "joints": joints,
    }


def format_real(res: dict[str, Any]) -> str:
    """Lines of text for ``walker eval --real``."""
    mp = res["period_mediapipe_frames"]
    lo, hi = res["period_error_pct_range"]
    lines = [
        f"real clip, frames {res['frames'][0]}-{res['frames'][1]}, against {res['reference']}",
        f"period: ours {res['period_frames']:.2f} frames (line {res['period_line_frames']:.2f}); "
        "MediaPipe ankle separation: "
        + ", ".join(f"{k} {v:.2f}" for k, v in mp.items())
        + f"; ours {lo:+.1f} to {hi:+.1f} %",
        f"our near leg = MediaPipe's {res['near_leg_is_mediapipe']} leg",
        "| joint | RMSE tracking | offset removed | r | RMSE recognition | offset removed | r |",
        "|---|---|---|---|---|---|---|",
    ]
    tr, rc = res["joints"]["tracking"], res["joints"]["recognition"]
    for j in tr:
        a, b = tr[j], rc[j]
        lines.append(
            f"| {j} | {a['rmse_deg']:.1f} | {a['rmse_offset_removed_deg']:.1f} | {a['r']:.2f} | "
            f"{b['rmse_deg']:.1f} | {b['rmse_offset_removed_deg']:.1f} | {b['r']:.2f} |"
        )
    ck = res.get("checks")
    if ck:
        n_in, n_all = ck["in_view_frames"]
        lines += [
            "",
            "the reference cleaned of MediaPipe's left/right label swaps (frames "
            + (", ".join(str(t) for t in ck["mediapipe_label_swaps"]) or "none")
            + f") and of the frames where the walker is partly out of view ({n_in} of "
            f"{n_all} frames kept, to frame {ck['last_in_view_frame']}); near leg by "
            f"MediaPipe's visibility: {ck['near_leg_by_visibility']}",
        ]
        if "period_error_pct_range_in_view" in ck:
            lo_v, hi_v = ck["period_error_pct_range_in_view"]
            lines.append(
                "MediaPipe's period on the frames in view: "
                + ", ".join(
                    f"{k} {v:.2f}" for k, v in ck["period_mediapipe_in_view_frames"].items()
                )
                + f"; ours {lo_v:+.1f} to {hi_v:+.1f} %"
            )
        lines += ["| joint | RMSE tracking | offset removed | r |", "|---|---|---|---|"]
        for j, a in ck["tracking_clean"].items():
            lines.append(
                f"| {j} | {a['rmse_deg']:.1f} | {a['rmse_offset_removed_deg']:.1f} | {a['r']:.2f} |"
            )
    return "\n".join(lines)

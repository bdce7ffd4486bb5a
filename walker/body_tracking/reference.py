"""Tracked joints against MediaPipe Pose (a reference, not the truth).

``python -m walker.body_tracking.reference TRACK.jsonl tools/reference/pose_sports2d_demo.jsonl``
prints, per joint, the median distance between the tracked joint point and
MediaPipe's landmark (pixels of the original frames and as a fraction of the
standing height), over the frames where both exist. Left/right landmarks are
matched to near/far per frame by the assignment with the smaller total
distance (a side view does not say which is which). The standing height
is MediaPipe's (its landmarks' extent, median over the frames compared). A
frame *fails* when the median of its joint errors exceeds 0.25 of that
height; the failing frames are printed as ranges.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

__all__ = ["compare", "failing_ranges", "main"]

#: our joint -> MediaPipe Pose landmark indices (a pair: left, right)
_SINGLE = {"hip": (23, 24), "shoulder": (11, 12)}
_PAIRED = {"knee": (25, 26), "ankle": (27, 28), "elbow": (13, 14), "hand": (15, 16)}


def _load(path: str | Path) -> list[dict]:
    return [json.loads(x) for x in Path(path).read_text().splitlines() if x.strip()]


def compare(track: str | Path, reference: str | Path, body_height: float | None = None):
    """{joint: (median px, median / height, frames)} and the frames compared."""
    rows = {r["frame"]: r for r in _load(track)}
    ref = {r["frame"]: r for r in _load(reference) if "frame" in r and r.get("image")}
    errs: dict[str, list[float]] = {k: [] for k in (*_SINGLE, *_PAIRED)}
    heights: list[float] = []
    frames = []
    #: per frame compared, the median of its joint errors
    self_err: list[float] = []
    for f, r in sorted(rows.items()):
        m = ref.get(f)
        if m is None or not r.get("joints"):
            continue
        lm = np.array([p[:2] for p in m["image"]], float)
        j = {k: np.array(v, float) for k, v in r["joints"].items()}
        frames.append(f)
        frame_errs = []
        for k, (a, b) in _SINGLE.items():
            if k in j:
                errs[k].append(float(np.linalg.norm(j[k] - 0.5 * (lm[a] + lm[b]))))
                frame_errs.append(errs[k][-1])
        for k, (a, b) in _PAIRED.items():
            n, fa = j.get(f"{k}_near"), j.get(f"{k}_far")
            if n is None or fa is None:
                continue
            d1 = np.linalg.norm(n - lm[a]) + np.linalg.norm(fa - lm[b])
            d2 = np.linalg.norm(n - lm[b]) + np.linalg.norm(fa - lm[a])
            errs[k].append(float(min(d1, d2) / 2))
            frame_errs.append(errs[k][-1])
        self_err.append(float(np.median(frame_errs)) if frame_errs else float("nan"))
        # MediaPipe's standing height: its landmarks' vertical extent (head top ~ eyes + a bit)
        heights.append(float((lm[:, 1].max() - lm[:, 1].min()) * 1.08))
    h = body_height or (float(np.median(heights)) if heights else 1.0)
    out = {k: (float(np.median(v)), float(np.median(v)) / h, len(v)) for k, v in errs.items() if v}
    compare.frame_errors = dict(zip(frames, self_err, strict=True))  # type: ignore[attr-defined]
    return out, frames, h


def failing_ranges(frame_errors: dict[int, float], height: float, limit: float = 0.25) -> str:
    """The frames whose median joint error exceeds ``limit`` x height, as ranges."""
    bad = [f for f, e in sorted(frame_errors.items()) if not e <= limit * height]
    out: list[str] = []
    for f in bad:
        if out and int(out[-1].split("-")[-1]) == f - 1:
            out[-1] = f"{out[-1].split('-')[0]}-{f}"
        else:
            out.append(str(f))
    return ", ".join(out) if out else "none"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m walker.body_tracking.reference", description=__doc__.splitlines()[0]
    )
    ap.add_argument("track")
    ap.add_argument("reference")
    ap.add_argument("--first", type=int, default=None, help="first frame compared")
    ap.add_argument("--last", type=int, default=None, help="last frame compared")
    args = ap.parse_args(argv)
    track = args.track
    if args.first is not None or args.last is not None:
        lo, hi = args.first or 0, args.last if args.last is not None else 10**9
        rows = [r for r in _load(track) if lo <= r["frame"] <= hi]
        tmp = Path(track).with_suffix(".window.jsonl")
        tmp.write_text("".join(json.dumps(r) + "\n" for r in rows))
        track = str(tmp)
    res, frames, h = compare(track, args.reference)
    if not frames:
        print("no frame where both the track and the reference have the body")
        return 1
    print(f"frames compared: {len(frames)} ({frames[0]}..{frames[-1]}), body height ~{h:.0f} px")
    for k, (px, frac, n) in res.items():
        print(f"  {k:9s} median {px:7.1f} px  {frac:6.3f} H  ({n} frames)")
    fe = compare.frame_errors  # type: ignore[attr-defined]
    print(f"frames failing (median joint error > 0.25 H): {failing_ranges(fe, h)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

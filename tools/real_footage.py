"""Run the finger tracker on the real clips in ../shared/data/footage/finger.

    python tools/real_footage.py [--out DIR]

1. handpose3d_stereo/cam1_test.mp4 (MIT, TemugeB/handpose3d): frames 20-210,
   where the index finger is extended over a desk, from a hand-placed initial
   pose (below). No ground truth: we report confidence and write an overlay.
2. tfjs_asl_hand/asl_hand.25fps.mp4 (Apache-2.0, tensorflow/tfjs-models):
   frames 135-200 (index finger straight up, then curling), initialised from
   the shipped MediaPipe keypoints of frame 135; the key state per frame is
   compared with the state implied by the MediaPipe 3-D keypoints (PIP and
   DIP flexion from the 3-D joint positions, the same key rule).

Prints one summary line per clip; the data is read in place, never copied.
The cam1 run is also scored against MediaPipe Hands' landmarks
(tools/reference/, frames 20-210 as they are tracked here); the automatic
start on all the real clips is ``fingermouse eval --real``
(fingermouse/real_eval.py).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from fingermouse.geometry import key_is_down
from fingermouse.overlay import draw_overlay
from fingermouse.tracker import FingerTracker, TrackerParams
from fingermouse.video import VideoWriter, read_frames

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "footage" / "finger"

#: hand-placed on frame 20 of cam1_test.mp4 (pixels, from a 5x zoomed crop)
CAM1_INIT = {
    "mcp": [415.0, 332.0],
    "pip": [445.4, 354.9],
    "dip": [464.2, 369.1],
    "tip": [480.0, 381.0],
    "flex_sign": 1,
}


def track_clip(path: Path, first: int, last: int, init: dict, overlay: Path | None, params=None):
    tracker = FingerTracker(params or TrackerParams())
    writer = VideoWriter(overlay, 25.0) if overlay else None
    states = []
    for i, t, frame in read_frames(path):
        if i < first:
            continue
        if i > last:
            break
        if i == first:
            state = tracker.initialize(frame, init, init.get("flex_sign"))
        else:
            state = tracker.update(frame, t)
        states.append((i, state))
        if writer:
            writer.write(draw_overlay(frame, state, tracker.model.quads(tracker.states)))
    if writer:
        writer.close()
    return states


def mediapipe_angles(path: Path) -> np.ndarray:
    """(N, 2) theta1 (DIP), theta2 (PIP) in degrees from the MediaPipe 3-D
    index keypoints 5-8 of each frame."""
    out = []
    for frame in json.loads(path.read_text()):
        k = np.asarray(frame, dtype=float).reshape(-1, 3)[5:9]
        seg = np.diff(k, axis=0)
        cos = [
            np.dot(seg[i], seg[i + 1]) / (np.linalg.norm(seg[i]) * np.linalg.norm(seg[i + 1]))
            for i in (0, 1)
        ]
        theta2, theta1 = (np.degrees(np.arccos(np.clip(c, -1, 1))) for c in cos)
        out.append((theta1, theta2))
    return np.array(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("out/real"))
    args = parser.parse_args(argv)
    if not DATA.is_dir():
        print(f"real footage not found at {DATA}", file=sys.stderr)
        return 1
    args.out.mkdir(parents=True, exist_ok=True)

    cam1 = DATA / "handpose3d_stereo" / "cam1_test.mp4"
    states = track_clip(cam1, 20, 210, CAM1_INIT, args.out / "cam1_overlay.mp4")
    conf = np.array([s.confidence for _, s in states])
    down = np.mean([s.key == "down" for _, s in states])
    print(
        f"cam1_test frames 20-210: {len(states)} frames, confidence median {np.median(conf):.2f}, "
        f"fraction >= 0.5: {np.mean(conf >= 0.5):.2f}, key down in {down:.2f} of frames; "
        f"overlay {args.out / 'cam1_overlay.mp4'}"
    )
    # against MediaPipe Hands (tools/reference, made by tools/mediapipe_reference.py)
    from fingermouse.real_eval import REFERENCE, load_reference, score_desk

    if (REFERENCE / "hands_cam1_test.jsonl").is_file():
        score = score_desk([s for _, s in states], load_reference("cam1_test"))
        print("  from the hand-placed pose, " + score.line("cam1_test"))
    print(
        "  (from the automatic start, against MediaPipe on all real clips: fingermouse eval --real)"
    )

    asl = DATA / "tfjs_asl_hand"
    kp2d = json.loads((asl / "asl_hand.full.json").read_text())
    first, last = 135, 200
    k = np.asarray(kp2d[first], dtype=float).reshape(-1, 3)
    init = {
        name: list(k[j, :2])
        for name, j in zip(("mcp", "pip", "dip", "tip"), (5, 6, 7, 8), strict=True)
    }
    states = track_clip(asl / "asl_hand.25fps.mp4", first, last, init, args.out / "asl_overlay.mp4")
    angles = mediapipe_angles(asl / "asl_hand_3d.full.json")
    idx = np.array([i for i, _ in states])
    ours = np.array([s.key == "down" for _, s in states])
    rule = key_is_down(angles[idx, 0], angles[idx, 1])
    # straight / curled from MediaPipe's PIP flexion, ambiguous frames left out
    pip = angles[idx, 1]
    labelled = (pip < 25) | (pip > 45)
    curled = pip > 45
    print(
        f"asl_hand frames {first}-{last}: agreement with the key rule on MediaPipe 3-D angles "
        f"{np.mean(ours == rule):.2f} (rule says down in {np.mean(rule):.2f}: MediaPipe's DIP "
        f"reads 26-30 deg on the straight finger); agreement with straight/curled labels "
        f"(PIP < 25 / > 45 deg, {labelled.sum()} frames) "
        f"{np.mean(ours[labelled] == curled[labelled]):.2f}; "
        f"overlay {args.out / 'asl_overlay.mp4'}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Make the MediaPipe reference files in tools/reference/ (run once, by hand).

MediaPipe is *not* a dependency of the project. This script runs in its own
throw-away virtual environment::

    python3.11 -m venv /tmp/mpvenv
    /tmp/mpvenv/bin/pip install mediapipe==0.10.21
    /tmp/mpvenv/bin/python tools/mediapipe_reference.py [hands] [pose] [crops]

It reads the real clips in ../shared/data/footage (never copies them) and
writes small JSONL files next to it, in tools/reference/:

* ``hands_<clip>.jsonl`` -- MediaPipe Hands (legacy ``mp.solutions.hands``,
  video mode, ``model_complexity=1``, at most 2 hands, confidences 0.5) on
  every frame of cam0_test, cam1_test, asl_hand.25fps and
  hand_landmarker_test_video: per hand its handedness label and score, the 21
  image landmarks ``(x, y)`` in pixels of the full frame, and the world
  landmarks (metres in MediaPipe's hand frame, written as millimetres) of the
  wrist and of the index finger (5 MCP, 6 PIP, 7 DIP, 8 TIP).
* ``pose_sports2d_demo.jsonl`` -- MediaPipe Pose (legacy ``mp.solutions.pose``,
  video mode, ``model_complexity=1``, smoothing on) on the Sports2D walker
  clip, run on the part of each frame below the top of the grey box
  (rows ``POSE_TOP`` and down), so that it follows the walker and not the man
  doing jumping jacks on the box; the 33 landmarks as ``(x, y)`` pixels of the
  full frame, visibility, and the world landmarks (millimetres).
* ``hand_crops.jsonl`` -- for the learned detector's test
  (``tests/test_hand_detector.py``): square crops of a few frames, each given
  by its clip, frame and box and a SHA-256 of its BGR pixels (so a test can
  tell a different decoder from a wrong detector), and what MediaPipe's own
  graph (``model_complexity=0``: ``palm_detection_lite`` and
  ``hand_landmark_lite``, the models shipped in fingermouse/models/, image
  mode) gives on the crop: the palm detections (score, box, 7 keypoints), the
  hand rectangles made from them, and the 21 landmarks (pixels of the crop,
  z in the same scale as x).

MediaPipe is a reference with its own error, not the truth (see
tools/reference/README.md).
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FOOTAGE = ROOT.parent / "shared" / "data" / "footage"
OUT = ROOT / "tools" / "reference"

HAND_CLIPS = {
    "cam0_test": "finger/handpose3d_stereo/cam0_test.mp4",
    "cam1_test": "finger/handpose3d_stereo/cam1_test.mp4",
    "asl_hand": "finger/tfjs_asl_hand/asl_hand.25fps.mp4",
    "hand_landmarker_test_video": "finger/mediapipe_samples_hand/hand_landmarker_test_video.mp4",
}
POSE_CLIP = "walker/sports2d_demo/demo.mp4"
#: first row of the part of the Sports2D frame given to MediaPipe Pose: just
#: below the top of the grey box (at about row 450-460 of 994), so the man on the
#: box is out of it and the walker, whose head stays below row ~510, is in it
POSE_TOP = 470
#: (clip, frame) of the crops for the detector test, and the crop's side as a
#: multiple of the hand's landmark extent in the clip reference
CROPS = [
    ("cam0_test", 40),
    ("cam0_test", 150),
    ("cam1_test", 30),
    ("cam1_test", 160),
    ("cam1_test", 300),
    ("asl_hand", 140),
    ("asl_hand", 60),
    ("asl_hand", 250),
    ("hand_landmarker_test_video", 100),
]
CROP_SCALE = 2.2


def frames(path: Path):
    cap = cv2.VideoCapture(str(path))
    i = 0
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                return
            yield i, frame
            i += 1
    finally:
        cap.release()


def r1(x: float) -> float:
    return round(float(x), 1)


def write_jsonl(path: Path, rows) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w") as fh:
        for row in rows:
            fh.write(json.dumps(row, separators=(",", ":")) + "\n")
    print(f"wrote {path} ({path.stat().st_size} bytes)")


def run_hands() -> None:
    import mediapipe as mp

    for name, rel in HAND_CLIPS.items():
        rows = [
            {
                "meta": {
                    "clip": rel,
                    "mediapipe": mp.__version__,
                    "solution": "mp.solutions.hands, static_image_mode=False, "
                    "model_complexity=1, max_num_hands=2, min_detection_confidence=0.5, "
                    "min_tracking_confidence=0.5",
                    "image": "x, y pixels of the full frame",
                    "world": "millimetres, MediaPipe hand frame; points 0 (wrist), 5-8 (index)",
                }
            }
        ]
        with mp.solutions.hands.Hands(
            static_image_mode=False,
            max_num_hands=2,
            model_complexity=1,
            min_detection_confidence=0.5,
            min_tracking_confidence=0.5,
        ) as hands:
            for i, frame in frames(FOOTAGE / rel):
                h, w = frame.shape[:2]
                res = hands.process(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
                out = []
                for lm, wl, hd in zip(
                    res.multi_hand_landmarks or [],
                    res.multi_hand_world_landmarks or [],
                    res.multi_handedness or [],
                    strict=True,
                ):
                    c = hd.classification[0]
                    out.append(
                        {
                            "label": c.label,
                            "score": round(c.score, 3),
                            "image": [[r1(p.x * w), r1(p.y * h)] for p in lm.landmark],
                            "world": [
                                [r1(1000 * p.x), r1(1000 * p.y), r1(1000 * p.z)]
                                for j, p in enumerate(wl.landmark)
                                if j in (0, 5, 6, 7, 8)
                            ],
                        }
                    )
                rows.append({"frame": i, "hands": out})
        write_jsonl(OUT / f"hands_{name}.jsonl", rows)


def run_pose() -> None:
    import mediapipe as mp

    rows = [
        {
            "meta": {
                "clip": POSE_CLIP,
                "mediapipe": mp.__version__,
                "solution": "mp.solutions.pose, static_image_mode=False, model_complexity=1, "
                "smooth_landmarks=True, enable_segmentation=False, "
                "min_detection_confidence=0.5, min_tracking_confidence=0.5",
                "crop": f"rows {POSE_TOP} to the bottom, full width (below the box top)",
                "image": "x, y pixels of the full frame, visibility",
                "world": "millimetres, MediaPipe pose frame (origin between the hips)",
            }
        }
    ]
    with mp.solutions.pose.Pose(
        static_image_mode=False,
        model_complexity=1,
        smooth_landmarks=True,
        enable_segmentation=False,
        min_detection_confidence=0.5,
        min_tracking_confidence=0.5,
    ) as pose:
        for i, frame in frames(FOOTAGE / POSE_CLIP):
            crop = np.ascontiguousarray(frame[POSE_TOP:])
            h, w = crop.shape[:2]
            res = pose.process(cv2.cvtColor(crop, cv2.COLOR_BGR2RGB))
            row: dict = {"frame": i, "image": None, "world": None}
            if res.pose_landmarks is not None:
                row["image"] = [
                    [r1(p.x * w), r1(p.y * h + POSE_TOP), round(p.visibility, 2)]
                    for p in res.pose_landmarks.landmark
                ]
                row["world"] = [
                    [r1(1000 * p.x), r1(1000 * p.y), r1(1000 * p.z)]
                    for p in res.pose_world_landmarks.landmark
                ]
            rows.append(row)
    write_jsonl(OUT / "pose_sports2d_demo.jsonl", rows)


def load_hands(name: str) -> dict[int, list]:
    lines = (OUT / f"hands_{name}.jsonl").read_text().splitlines()
    return {r["frame"]: r["hands"] for r in map(json.loads, lines[1:])}


def crop_box(hand: dict, shape: tuple[int, ...]) -> tuple[int, int, int]:
    """Square box (x0, y0, side) around a hand's landmarks, inside the frame."""
    pts = np.asarray(hand["image"], float)
    lo, hi = pts.min(0), pts.max(0)
    side = int(min(CROP_SCALE * float(np.max(hi - lo)), shape[0], shape[1]))
    c = 0.5 * (lo + hi)
    x0 = int(np.clip(round(c[0] - side / 2), 0, shape[1] - side))
    y0 = int(np.clip(round(c[1] - side / 2), 0, shape[0] - side))
    return x0, y0, side


def run_crops() -> None:
    import mediapipe as mp
    from mediapipe.python.solution_base import SolutionBase

    graph = "mediapipe/modules/hand_landmark/hand_landmark_tracking_cpu.binarypb"
    rows: list[dict] = [
        {
            "meta": {
                "mediapipe": mp.__version__,
                "graph": graph + ", model_complexity=0 (palm_detection_lite, "
                "hand_landmark_lite), num_hands=2, use_prev_landmarks=False",
                "crop": "frame[y0:y0+side, x0:x0+side] (BGR), given to MediaPipe as RGB",
                "sha256": "of the crop's BGR bytes as OpenCV decodes them",
                "palms": "score, box [xmin, ymin, w, h] and 7 keypoints, relative to the crop",
                "rects": "hand rectangles from the palms: x, y, w, h relative, rotation rad",
                "landmarks": "21 x, y, z in pixels of the crop (z scaled as x)",
            }
        }
    ]
    wanted: dict[str, list[int]] = {}
    for clip, f in CROPS:
        wanted.setdefault(clip, []).append(f)
    for clip, idx in wanted.items():
        ref = load_hands(clip)
        for i, frame in frames(FOOTAGE / HAND_CLIPS[clip]):
            if i not in idx:
                continue
            if not ref.get(i):
                print(f"{clip} frame {i}: no hand in the clip reference, skipped")
                continue
            x0, y0, side = crop_box(ref[i][0], frame.shape)
            crop = np.ascontiguousarray(frame[y0 : y0 + side, x0 : x0 + side])
            sb = SolutionBase(
                binary_graph_path=graph,
                side_inputs={"model_complexity": 0, "num_hands": 2, "use_prev_landmarks": False},
                outputs=[
                    "multi_hand_landmarks",
                    "multi_handedness",
                    "palm_detections",
                    "hand_rects_from_palm_detections",
                ],
            )
            res = sb.process({"image": cv2.cvtColor(crop, cv2.COLOR_BGR2RGB)})
            sb.close()
            palms = []
            for d in res.palm_detections or []:
                bb = d.location_data.relative_bounding_box
                palms.append(
                    {
                        "score": round(d.score[0], 4),
                        "box": [round(v, 5) for v in (bb.xmin, bb.ymin, bb.width, bb.height)],
                        "keypoints": [
                            [round(k.x, 5), round(k.y, 5)]
                            for k in d.location_data.relative_keypoints
                        ],
                    }
                )
            rects = [
                [round(v, 5) for v in (r.x_center, r.y_center, r.width, r.height, r.rotation)]
                for r in res.hand_rects_from_palm_detections or []
            ]
            lms = [
                [
                    [round(p.x * side, 2), round(p.y * side, 2), round(p.z * side, 2)]
                    for p in h.landmark
                ]
                for h in res.multi_hand_landmarks or []
            ]
            labels = [h.classification[0].label for h in res.multi_handedness or []]
            rows.append(
                {
                    "clip": clip,
                    "frame": i,
                    "box": [x0, y0, side],
                    "sha256": hashlib.sha256(crop.tobytes()).hexdigest(),
                    "palms": palms,
                    "rects": rects,
                    "landmarks": lms,
                    "labels": labels,
                }
            )
            print(f"{clip} frame {i}: box {x0},{y0},{side}: {len(palms)} palms, {len(lms)} hands")
    write_jsonl(OUT / "hand_crops.jsonl", rows)


def main(argv: list[str]) -> int:
    if not FOOTAGE.is_dir():
        print(f"footage not found at {FOOTAGE}", file=sys.stderr)
        return 1
    todo = argv or ["hands", "pose", "crops"]
    for what in todo:
        {"hands": run_hands, "pose": run_pose, "crops": run_crops}[what]()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

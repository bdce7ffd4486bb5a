"""``fingermouse track --init auto`` on a real desk clip resized, against MediaPipe.

::

    python tools/small_frames_eval.py [--clip cam1_test] [--frames 120] [--size 720x720 360x360 ...]

Each size: the clip's first ``--frames`` frames resized (``cv2.INTER_AREA``)
and written to an mp4 in a temporary directory, tracked by
``fingermouse.track.track_video`` from the automatic start, and scored as
``fingermouse.real_eval`` scores the desk clips (PIP and tip within 0.35
proximal lengths of MediaPipe's landmarks, scaled with the frame), over
frames 16 to the last. ``--min-side 1`` turns the enlargement of small frames
off (``fingermouse.working_size.MIN_WORK_SIDE``) for a before/after.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from itertools import islice
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import fingermouse.working_size as working_size  # noqa: E402
from fingermouse import real_eval  # noqa: E402
from fingermouse.track import track_video  # noqa: E402
from fingermouse.tracker import TrackerParams  # noqa: E402
from fingermouse.video import VideoWriter, read_frames, video_info  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clip", default="cam1_test", choices=["cam0_test", "cam1_test"])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--size", nargs="+", default=["720x720", "480x480", "360x360", "240x240",
                                                  "333x187", "160x120"])  # fmt: skip
    ap.add_argument("--min-side", type=int, default=working_size.MIN_WORK_SIDE)
    ap.add_argument("--seeds", nargs="+", type=int, default=[0], help="tracker seeds")
    args = ap.parse_args(argv)
    working_size.MIN_WORK_SIDE = args.min_side
    path = real_eval.FOOTAGE / real_eval.CLIPS[args.clip]
    fps = video_info(path)[0]
    frames = [frame for _, _, frame in islice(read_frames(path), args.frames)]
    h0, w0 = frames[0].shape[:2]
    ref0 = real_eval.load_reference(args.clip)
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.size:
            w, h = (int(v) for v in size.split("x"))
            video = Path(tmp) / f"{size}.mp4"
            writer = VideoWriter(video, fps)
            for frame in frames:
                writer.write(cv2.resize(frame, (w, h), interpolation=cv2.INTER_AREA))
            writer.close()
            k = np.array([w / w0, h / h0])
            ref = {
                f: [{"image": (np.asarray(hd["image"], float)[:, :2] * k).tolist()} for hd in v]
                for f, v in ref0.items()
                if f < len(frames)
            }
            agree = []
            for seed in args.seeds:
                params = TrackerParams(seed=seed)
                states = [s for s in track_video(video, None, params) if s.frame >= 16]
                agree.append(real_eval.score_desk(states, ref).agree)
            print(
                f"{args.clip} {size}: agree {np.mean(agree):.3f} (seeds {args.seeds}: "
                f"{' '.join(f'{a:.3f}' for a in agree)}; min side {args.min_side})",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())

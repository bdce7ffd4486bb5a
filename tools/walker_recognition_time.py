"""CPU time of the walker capture's choice of the prior and recognition, per frame:
the packed kernel with the choice's features reused against the plain kernel with
every feature computed again, alternated in one process.

Runs a capture of VIDEO up to the choice of the prior (one OpenCV thread), keeps
its inputs (the span's frames, torso, heights, direction, masks), then runs
:func:`walker.capture.steps._choose_model` and :func:`walker.recognize.recognize_walk`
on them in two ways, alternating round by round:

* **old**: ``match_features`` on :func:`walker._kernels.align_poses`, and
  recognition computing every frame's features (the code of 9498562);
* **new**: ``match_features`` as it is (:func:`walker._kernels.matching.align_poses_packed`),
  and recognition given the features the choice computed.

It checks that both choose the same prior and give the same similarities and period,
and prints the least and median CPU ms a frame of each stage::

    python tools/walker_recognition_time.py VIDEO --rounds 6

On a shared machine only figures taken this way (the same inputs, the same minutes,
alternating) resolve differences of a few per cent.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from typing import Any

import cv2
import numpy as np


class _Recorded(Exception):
    pass


def _record(video: str) -> tuple[Any, ...]:
    """The inputs of the first pass's choice of the prior in a capture of ``video``."""
    import walker.capture.pipeline as pipeline
    from walker.capture import capture

    got: list[tuple[Any, ...]] = []
    real = pipeline._prior

    def stop(sframes, torso, heights, direction, masks, *rest, **kw):  # type: ignore[no-untyped-def]
        got.append((sframes, torso, heights, direction, masks))
        raise _Recorded

    pipeline._prior = stop  # type: ignore[assignment]
    try:
        with tempfile.TemporaryDirectory() as tmp:
            capture(video, tmp)
    except _Recorded:
        pass
    finally:
        pipeline._prior = real  # type: ignore[assignment]
    if not got:
        raise SystemExit("the capture never reached the choice of the prior")
    return got[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("video")
    ap.add_argument("--rounds", type=int, default=6)
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    import walker.capture.steps as steps
    from walker import _kernels
    from walker.gait import WalkingModel
    from walker.recognize import MatchSettings, matching, recognize_walk

    sframes, torso, heights, direction, masks = _record(args.video)
    packed = matching.match_features

    def plain(features, bank, settings=None):  # type: ignore[no-untyped-def]
        st = settings or MatchSettings()
        return _kernels.align_poses(
            *matching._kernel_args(features, bank, st), bank.unit_scale_index,
            int(st.max_shift), 1.0 / st.truncate, st.orient_tol, st.reverse_weight,
        )  # fmt: skip

    def run(new: bool) -> tuple[tuple[float, float], tuple[Any, ...]]:
        matching.match_features = packed if new else plain  # type: ignore[assignment]
        steps.match_features = matching.match_features  # type: ignore[assignment]
        feats: dict[int, Any] | None = {} if new else None
        try:
            t0 = time.process_time()
            name, scores = steps._choose_model(
                sframes, torso, heights, direction, masks, features=feats
            )
            t1 = time.process_time()
            walk = recognize_walk(
                sframes, torso, heights, direction, WalkingModel.load(name), masks=masks,
                features=feats,
            )  # fmt: skip
            t2 = time.process_time()
        finally:
            matching.match_features = packed  # type: ignore[assignment]
            steps.match_features = packed  # type: ignore[assignment]
        return (t1 - t0, t2 - t1), (name, scores, walk.result.similarity, walk.fit.period_frames)

    _, a = run(False)  # warm: banks, kernels
    _, b = run(True)
    same = a[0] == b[0] and a[1] == b[1] and np.array_equal(a[2], b[2]) and a[3] == b[3]
    print(f"prior {a[0]}, period {a[3]:.4f}; outputs identical: {same}")
    times: dict[bool, list[tuple[float, float]]] = {False: [], True: []}
    for r in range(max(int(args.rounds), 1)):
        for new in (False, True) if r % 2 == 0 else (True, False):
            times[new].append(run(new)[0])
    n = len(sframes)
    for new in (False, True):
        c = np.array(times[new]) * 1e3 / n
        print(
            f"{'new' if new else 'old'}: model choice {c[:, 0].min():.2f} "
            f"(median {np.median(c[:, 0]):.2f}), recognition {c[:, 1].min():.2f} "
            f"(median {np.median(c[:, 1]):.2f}) ms of CPU a frame"
        )
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())

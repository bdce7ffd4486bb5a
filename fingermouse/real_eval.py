"""The tracker on real clips, scored against MediaPipe (``fingermouse eval --real``).

The clips are the real finger footage in ``../shared/data/footage/finger``
(read in place; licences in its MANIFEST.md), the reference is MediaPipe
Hands' landmarks of every frame, made once by ``tools/mediapipe_reference.py``
and stored in ``tools/reference/`` -- a reference with its own error, not the
truth. The tracker starts with ``--init auto`` (no INIT.json) and re-finds the
finger after a loss, as ``fingermouse track`` does by default.

Scores:

* **cam0_test, cam1_test** (a pointing finger moving over a desk), frames
  16-210: the fraction of frames whose PIP and tip both lie within 0.35
  proximal lengths (MediaPipe's MCP -> PIP in that frame, in the image) of
  MediaPipe's index PIP (landmark 6) and tip (8). A frame where the finger is
  not found counts as a miss.
* **asl_hand** (fingerspelling; the index straightens and curls): the
  agreement of the key state with MediaPipe's straight / curled label, over
  the labelled frames: PIP flexion from MediaPipe's world landmarks below
  25 degrees is straight (key up), above 45 curled (key down), between is
  left out. A frame where the finger is not found has key up.
* **hand_landmarker_test_video** (an open hand held still, no click): the
  fraction of frames with key down (should be 0) and where the finger is found.

Each line is printed as it is measured; clips whose footage or reference is
missing are skipped with the reason.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fingermouse.tracker import FingerState, FingerTracker, TrackerParams
from fingermouse.video import read_frames

ROOT = Path(__file__).resolve().parents[1]
#: where the real clips are looked for by default
FOOTAGE = ROOT.parent / "shared" / "data" / "footage"
#: the MediaPipe reference files
REFERENCE = ROOT / "tools" / "reference"

CLIPS = {
    "cam0_test": "finger/handpose3d_stereo/cam0_test.mp4",
    "cam1_test": "finger/handpose3d_stereo/cam1_test.mp4",
    "asl_hand": "finger/tfjs_asl_hand/asl_hand.25fps.mp4",
    "hand_landmarker_test_video": "finger/mediapipe_samples_hand/hand_landmarker_test_video.mp4",
}
#: frames scored on the desk clips (the index finger extended and pointing)
DESK_FRAMES = (16, 210)
#: PIP and tip within this many proximal lengths of MediaPipe's
TOLERANCE = 0.35
#: MediaPipe's PIP flexion (degrees) below which the finger is straight, above curled
STRAIGHT_BELOW, CURLED_ABOVE = 25.0, 45.0

Finder = Callable[[np.ndarray], Any]


def load_reference(name: str, reference: Path = REFERENCE) -> dict[int, list[dict[str, Any]]]:
    """``frame -> hands`` of ``hands_<name>.jsonl`` (each hand: ``label``,
    ``score``, ``image`` (21, 2) pixels, ``world`` (5, 3) mm of landmarks 0, 5-8)."""
    lines = (reference / f"hands_{name}.jsonl").read_text().splitlines()
    out = {}
    for line in lines:
        row = json.loads(line)
        if "frame" in row:
            out[int(row["frame"])] = row["hands"]
    return out


def finder_by_name(name: str) -> Finder:
    """A finger finder for :func:`track_clip`: ``default`` (the one ``--init
    auto`` uses at start-up and for re-finding; :func:`run_real` runs
    ``fingermouse track``'s own loop for it), ``model`` (the model-based
    ``autoinit`` search alone), ``learned`` (``hand_detector.find_finger``
    alone) or ``stable`` (``hand_detector.StableFinder`` without a fallback);
    each keeps only detections scoring >= 0.6."""
    from fingermouse import autoinit
    from fingermouse.track import AUTO_MIN_SCORE, confident_finder

    if name == "default":
        return confident_finder
    try:
        autoinit.find_finger(np.zeros((32, 32, 3), np.uint8), learned=False)  # type: ignore[call-arg]
        kwargs: dict[str, Any] = {"learned": False}
    except TypeError:
        kwargs = {}
    if name == "model":

        def model(frame: np.ndarray) -> Any:
            found = autoinit.find_finger(frame, **kwargs)
            return found if found is not None and found.score >= AUTO_MIN_SCORE else None

        return model
    if name == "learned":
        from fingermouse import hand_detector

        def learned(frame: np.ndarray) -> Any:
            found = hand_detector.find_finger(frame)
            return found if found is not None and found.score >= AUTO_MIN_SCORE else None

        return learned
    if name == "stable":
        from fingermouse import hand_detector

        return hand_detector.StableFinder(min_score=AUTO_MIN_SCORE)
    raise ValueError(f"unknown detector {name!r} (default, model, learned, stable)")


def track_clip(
    path: Path, finder: Finder, params: TrackerParams | None = None
) -> tuple[list[FingerState], float]:
    """Track a clip from the automatic start (``finder`` finds the finger and
    re-finds it after a loss); the state of every frame and the process time (s)."""
    tracker = FingerTracker(params, detector=finder)
    states: list[FingerState] = []
    started = False
    t0 = time.process_time()
    for i, t, frame in read_frames(path):
        if started:
            states.append(tracker.update(frame, t))
            continue
        found = finder(frame)
        if found is None:
            states.append(FingerState.not_found(i, t))
            continue
        pose = found.to_init()
        state = tracker.initialize(
            frame, pose, pose.get("flex_sign"), frame_index=i, t=t, key_armed=False
        )
        states.append(state)
        started = True
    return states, time.process_time() - t0


def track_auto(
    path: Path, params: TrackerParams | None = None, overlay: Path | None = None
) -> tuple[list[FingerState], float]:
    """``fingermouse track VIDEO --init auto`` itself (``fingermouse.track.track_video``,
    writing its overlay video to ``overlay`` if given): the state of every
    frame and the process time (s)."""
    from fingermouse.track import track_video

    t0 = time.process_time()
    states = list(track_video(path, None, params, overlay=overlay))
    return states, time.process_time() - t0


@dataclass(frozen=True)
class DeskScore:
    """Agreement with MediaPipe on a desk clip."""

    frames: int
    agree: float
    found: float
    pip_median: float
    tip_median: float
    first_found: int | None

    def line(self, name: str) -> str:
        first = "-" if self.first_found is None else str(self.first_found)
        return (
            f"{name}: frames {DESK_FRAMES[0]}-{DESK_FRAMES[1]} ({self.frames} with a MediaPipe "
            f"hand): PIP and tip within {TOLERANCE} L of MediaPipe's in {self.agree:.3f}; "
            f"found in {self.found:.3f}, first at frame {first}; median offset PIP "
            f"{self.pip_median:.2f} L, tip {self.tip_median:.2f} L"
        )


def score_desk(states: list[FingerState], ref: dict[int, list[dict[str, Any]]]) -> DeskScore:
    """PIP and tip against MediaPipe's landmarks 6 and 8 over :data:`DESK_FRAMES`
    (the MediaPipe hand nearest to our tip where it has two)."""
    lo, hi = DESK_FRAMES
    pip_err, tip_err = [], []
    for s in states:
        if not lo <= s.frame <= hi or not ref.get(s.frame):
            continue
        best = (np.inf, np.inf)
        for hand in ref[s.frame]:
            lm = np.asarray(hand["image"], float)
            length = float(np.linalg.norm(lm[6] - lm[5]))
            e = (
                float(np.linalg.norm(s.points[1] - lm[6])) / length,
                float(np.linalg.norm(s.points[3] - lm[8])) / length,
            )
            if np.isfinite(e[1]) and (not np.isfinite(best[1]) or e[1] < best[1]):
                best = e
        pip_err.append(best[0])
        tip_err.append(best[1])
    pe, te = np.array(pip_err), np.array(tip_err)
    ok = (pe <= TOLERANCE) & (te <= TOLERANCE)
    found = np.isfinite(pe)
    first = next((s.frame for s in states if np.all(np.isfinite(s.points))), None)
    return DeskScore(
        len(pe),
        float(ok.mean()) if len(pe) else float("nan"),
        float(found.mean()) if len(pe) else float("nan"),
        float(np.median(pe[found])) if found.any() else float("nan"),
        float(np.median(te[found])) if found.any() else float("nan"),
        first,
    )


def pip_flexion(world: np.ndarray) -> float:
    """PIP flexion (degrees) from MediaPipe's world landmarks 0, 5, 6, 7, 8 (rows)."""
    w = np.asarray(world, float)
    a, b = w[2] - w[1], w[3] - w[2]
    c = float(a @ b / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-9))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


@dataclass(frozen=True)
class KeyScore:
    """Key state against MediaPipe's straight / curled label."""

    labelled: int
    agree: float
    straight_agree: float
    curled_agree: float
    found: float

    def line(self, name: str) -> str:
        return (
            f"{name}: key state agrees with MediaPipe's straight/curled label (PIP < "
            f"{STRAIGHT_BELOW:.0f} / > {CURLED_ABOVE:.0f} deg) on {self.agree:.3f} of "
            f"{self.labelled} labelled frames (straight {self.straight_agree:.3f}, curled "
            f"{self.curled_agree:.3f}); finger found in {self.found:.3f} of them"
        )


def score_key(states: list[FingerState], ref: dict[int, list[dict[str, Any]]]) -> KeyScore:
    ours, curled, found = [], [], []
    for s in states:
        hands = ref.get(s.frame)
        if not hands:
            continue
        flex = pip_flexion(hands[0]["world"])
        if STRAIGHT_BELOW <= flex <= CURLED_ABOVE:
            continue
        ours.append(s.key == "down")
        curled.append(flex > CURLED_ABOVE)
        found.append(bool(np.all(np.isfinite(s.points))))
    o, c = np.array(ours, bool), np.array(curled, bool)
    agree = o == c
    return KeyScore(
        len(o),
        float(agree.mean()) if len(o) else float("nan"),
        float(agree[~c].mean()) if (~c).any() else float("nan"),
        float(agree[c].mean()) if c.any() else float("nan"),
        float(np.mean(found)) if found else float("nan"),
    )


def run_real(
    footage: Path = FOOTAGE,
    reference: Path = REFERENCE,
    detector: str = "default",
    clips: list[str] | None = None,
    params: TrackerParams | None = None,
    log: Callable[[str], None] = print,
    overlay_dir: Path | None = None,
) -> dict[str, Any]:
    """Track every real clip from the automatic start and score it; prints a line per clip.

    Returns the scores by clip name (a clip that could not be run maps to the
    reason, a string).
    """
    out: dict[str, Any] = {}
    for name in clips or list(CLIPS):
        path = footage / CLIPS[name]
        ref_file = reference / f"hands_{name}.jsonl"
        if not path.is_file():
            out[name] = f"skipped: footage not available ({path})"
            log(f"{name}: {out[name]}")
            continue
        if not ref_file.is_file():
            out[name] = f"skipped: no MediaPipe reference ({ref_file})"
            log(f"{name}: {out[name]}")
            continue
        ref = load_reference(name, reference)
        # a fresh finder per clip (one with memory must not carry it over)
        if detector == "default":
            overlay = None
            if overlay_dir is not None:
                overlay_dir.mkdir(parents=True, exist_ok=True)
                overlay = overlay_dir / f"{name}_auto.mp4"
            states, secs = track_auto(path, params, overlay)
        else:
            states, secs = track_clip(path, finder_by_name(detector), params)
        rate = f" [{len(states)} frames, {len(states) / max(secs, 1e-9):.0f} fps]"
        if name.startswith("cam"):
            score: Any = score_desk(states, ref)
            log(score.line(name) + rate)
        elif name == "asl_hand":
            score = score_key(states, ref)
            log(score.line(name) + rate)
        else:
            down = float(np.mean([s.key == "down" for s in states]))
            found = float(np.mean([np.all(np.isfinite(s.points)) for s in states]))
            score = {"key_down": down, "found": found}
            log(
                f"{name} (open hand, no click): key down in {down:.3f} of frames, "
                f"finger found in {found:.3f}" + rate
            )
        out[name] = score
    return out


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_cli_arguments(parser)
    args = parser.parse_args(argv)
    return run_cli(args)


def add_cli_arguments(parser: Any) -> None:
    parser.add_argument("--footage", type=Path, default=FOOTAGE, help="the footage directory")
    parser.add_argument(
        "--detector",
        default="default",
        choices=["default", "model", "learned", "stable"],
        help="the finger finder for the automatic start and re-finding (default: as --init auto)",
    )
    parser.add_argument(
        "--clip", action="append", choices=sorted(CLIPS), help="clip to run (default: all)"
    )
    parser.add_argument("--seed", type=int, default=0, help="the tracker's seed")
    parser.add_argument(
        "--overlay",
        type=Path,
        metavar="DIR",
        help="write each clip's overlay video (<clip>_auto.mp4) there (default detector only)",
    )


def run_cli(args: Any) -> int:
    if not Path(args.footage).is_dir():
        print(f"real footage not available ({args.footage} is absent): nothing to score")
        return 0
    run_real(
        Path(args.footage),
        detector=args.detector,
        clips=args.clip,
        params=TrackerParams(seed=args.seed),
        overlay_dir=args.overlay,
    )
    return 0


def run_from_eval(args: Any) -> int:
    """``fingermouse eval --real``: every real clip from ``--init auto``, with
    eval's first ``--seed``; skipped with the reason where the footage is absent."""
    seeds = getattr(args, "seed", None) or [0]
    if not FOOTAGE.is_dir():
        print(f"fingermouse eval --real: skipped, real footage not available ({FOOTAGE} is absent)")
        return 0
    run_real(FOOTAGE, params=TrackerParams(seed=int(seeds[0])))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

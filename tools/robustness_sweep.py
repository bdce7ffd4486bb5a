"""Run the command-line tools on odd copies of the real clips and report how
each run ended: finished, a clear error, a crash (a Python traceback) or a
timeout.

    python tools/robustness_sweep.py                     # walker capture, finger track, body track
    python tools/robustness_sweep.py --only walker --keep /tmp/sweep

The copies are what users bring: a walk in the other direction, a walk there
and back (the clip, then its mirror image: a cut; or the walker alone
mirrored onto the same scene), a phone's
letterboxed or portrait frame, 15, 25 and 60 fps, small and large frames, odd
sizes, grey, dark, noisy and heavily compressed video, clips of a few frames,
a still scene, a plain wall with nobody in it, and a file cut off mid-stream. A finished
run's headline figure is printed beside it (the walker's period, the share of
frames with a finger). The clips come from ``../shared/data/footage``; a
missing clip is skipped with a note.

A crash is a bug whatever the input: the tools must finish or say what is
wrong in one line. A clear error is right for some inputs (nobody in the
scene, a file with no frames) and wrong for others; read the table.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

FOOTAGE = Path(__file__).resolve().parents[2] / "shared" / "data" / "footage"
WALK = FOOTAGE / "walker" / "sports2d_demo" / "demo.mp4"
FINGER = FOOTAGE / "finger" / "handpose3d_stereo" / "cam1_test.mp4"

Frames = Callable[[list[np.ndarray]], Iterator[np.ndarray]]


@dataclass(frozen=True)
class Variant:
    name: str
    frames: Frames  # the copy's frames from the clip's
    fps: Callable[[float], float] = lambda fps: fps
    truncate: bool = False  # cut the written file off in the middle


def _each(fn: Callable[[np.ndarray], np.ndarray]) -> Frames:
    return lambda frames: (fn(f) for f in frames)


def _resize(w: int, h: int) -> Frames:
    return _each(lambda f: cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA))


def _scaled(factor: float) -> Frames:
    def run(frames: list[np.ndarray]) -> Iterator[np.ndarray]:
        h, w = frames[0].shape[:2]
        size = (max(2 * round(w * factor / 2), 2), max(2 * round(h * factor / 2), 2))
        return (cv2.resize(f, size, interpolation=cv2.INTER_AREA) for f in frames)

    return run


def _letterbox(aspect_w: int, aspect_h: int) -> Frames:
    """The clip inside a frame of another aspect, padded with black (a phone's
    portrait or a cinema letterbox)."""

    def pad(f: np.ndarray) -> np.ndarray:
        h, w = f.shape[:2]
        if w * aspect_h > h * aspect_w:  # pad the height
            nh = round(w * aspect_h / aspect_w / 2) * 2
            top = (nh - h) // 2
            return cv2.copyMakeBorder(f, top, nh - h - top, 0, 0, cv2.BORDER_CONSTANT)
        nw = round(h * aspect_w / aspect_h / 2) * 2
        left = (nw - w) // 2
        return cv2.copyMakeBorder(f, 0, 0, left, nw - w - left, cv2.BORDER_CONSTANT)

    return _each(pad)


def _grey(f: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)


def _dark(f: np.ndarray) -> np.ndarray:
    return np.clip(f.astype(np.float32) * 0.3, 0, 255).astype(np.uint8)


def _noisy(seed: int = 0) -> Frames:
    rng = np.random.default_rng(seed)
    return _each(lambda f: np.clip(f + rng.normal(0, 18, f.shape), 0, 255).astype(np.uint8))


def _jpeg(f: np.ndarray) -> np.ndarray:
    ok, buf = cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, 12])
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


def _small(frames: list[np.ndarray]) -> Iterator[np.ndarray]:
    h, w = frames[0].shape[:2]
    size = (320, max(2 * round(320 * h / w / 2), 2))
    return (cv2.resize(f, size, interpolation=cv2.INTER_AREA) for f in frames)


def _wall(frames: list[np.ndarray]) -> Iterator[np.ndarray]:
    rng = np.random.default_rng(1)
    wall = np.full_like(frames[0], 170)
    return (
        np.clip(wall + rng.normal(0, 3, wall.shape), 0, 255).astype(np.uint8) for _ in range(60)
    )


def _walk_back(frames: list[np.ndarray]) -> Iterator[np.ndarray]:
    """The clip, then the clip again with its moving person mirrored onto the
    unmirrored scene: she walks back the other way past the same background
    (a turn off-screen). The person is what differs from the clip's median
    frame below :data:`WALK_BAND` of the height (the Sports2D walker; the man
    jumping on the box above it is left alone)."""
    bg = np.median(np.stack(frames[::3]), axis=0).astype(np.uint8)
    top = int(WALK_BAND * bg.shape[0])
    k = max(3, bg.shape[1] // 60) | 1  # (31 px on the 1768-px clip)
    close, grow = np.ones((k, k), np.uint8), np.ones((5, 5), np.uint8)

    def person(f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Her pixels, and those grown by a margin (to clear her away)."""
        m = (np.abs(f.astype(np.int16) - bg).max(axis=2) > 20).astype(np.uint8)
        m[:top] = 0
        m = cv2.morphologyEx(cv2.morphologyEx(m, cv2.MORPH_OPEN, grow), cv2.MORPH_CLOSE, close)
        return m.astype(bool), cv2.dilate(m, close).astype(bool)

    yield from frames
    for f in frames:
        tight, grown = person(f)
        there = cv2.flip(tight.astype(np.uint8), 1).astype(bool)
        out = f.copy()
        out[grown] = bg[grown]
        out[there] = cv2.flip(f, 1)[there]
        yield out


#: the rows (a fraction of the height from the top) below which the walker walks
WALK_BAND = 0.48


def variants() -> list[Variant]:
    keep = lambda frames: iter(frames)  # noqa: E731
    return [
        Variant("as recorded", keep),
        Variant("mirrored", _each(lambda f: cv2.flip(f, 1))),
        Variant(
            "there and back (then mirrored)", lambda fr: iter(fr + [cv2.flip(f, 1) for f in fr])
        ),
        Variant("walks back (mirrored onto the scene)", _walk_back),
        Variant("portrait 9:16", _letterbox(9, 16)),
        Variant("letterbox 21:9", _letterbox(21, 9)),
        Variant("15 fps", lambda fr: iter(fr[::2]), fps=lambda x: x / 2),
        Variant("25 fps label", keep, fps=lambda x: 25.0),
        Variant("60 fps", lambda fr: (f for f in fr for _ in range(2)), fps=lambda x: 2 * x),
        Variant("small 320 wide", _small),
        Variant("large x1.5", _scaled(1.5)),
        Variant("odd size 641x361", _resize(641, 361)),
        Variant("grey", _each(_grey)),
        Variant("dark", _each(_dark)),
        Variant("noisy", _noisy()),
        Variant("jpeg q12", _each(_jpeg)),
        Variant("first 12 frames", lambda fr: iter(fr[:12])),
        Variant("first 45 frames", lambda fr: iter(fr[:45])),
        Variant("still (the middle frame held)", lambda fr: (fr[len(fr) // 2] for _ in range(60))),
        Variant("nobody (a plain wall)", _wall),
        Variant("cut off mid-file", keep, truncate=True),
    ]


def read_clip(path: Path, max_frames: int) -> tuple[list[np.ndarray], float]:
    cap = cv2.VideoCapture(str(path))
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    frames = []
    while len(frames) < max_frames:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    return frames, fps


def write_copy(frames: list[np.ndarray], fps: float, v: Variant, out: Path) -> Path:
    made = list(v.frames(frames))
    h, w = made[0].shape[:2]
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), v.fps(fps), (w, h))
    for f in made:
        writer.write(f)
    writer.release()
    if v.truncate:
        data = out.read_bytes()
        out.write_bytes(data[: len(data) // 2])
    return out


@dataclass
class Outcome:
    ended: str  # finished / clear error / CRASH / TIMEOUT
    seconds: float
    detail: str


def run(cmd: list[str], timeout: float) -> tuple[int | None, str, float]:
    t0 = time.monotonic()
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, "", time.monotonic() - t0
    return p.returncode, p.stderr, time.monotonic() - t0


def judge(rc: int | None, stderr: str, seconds: float, detail: str) -> Outcome:
    if rc is None:
        return Outcome("TIMEOUT", seconds, "")
    if "Traceback (most recent call last)" in stderr:
        last = [ln for ln in stderr.strip().splitlines() if ln.strip()][-1]
        return Outcome("CRASH", seconds, last[:160])
    if rc != 0:
        last = [ln for ln in stderr.strip().splitlines() if ln.strip()] or ["(no message)"]
        return Outcome("clear error", seconds, last[-1][:160])
    return Outcome("finished", seconds, detail)


def walker_capture(video: Path, work: Path, timeout: float) -> Outcome:
    out = work / (video.stem + "_capture")
    cmd = [sys.executable, "-m", "walker.cli", "capture", str(video), "--out", str(out)]
    rc, err, secs = run(cmd + ["--quiet", "--no-resynth"], timeout)
    detail = ""
    if rc == 0:
        meta = json.loads((out / "meta.json").read_text())
        passes = meta.get("passes") or []
        detail = f"period {meta['period_frames']:.2f} frames, {len(passes)} pass(es)"
    return judge(rc, err, secs, detail)


def _jsonl_tool(
    video: Path, work: Path, timeout: float, cmd: list[str], key: str, what: str
) -> Outcome:
    """A tool that writes one JSON object a frame to ``--out``; the detail is
    how many frames have ``key`` set (a body, a finger)."""
    out = work / f"{video.stem}_{what}.jsonl"
    rc, err, secs = run([sys.executable, "-m", *cmd, str(video), "--out", str(out)], timeout)
    detail = ""
    if rc == 0:
        rows = [json.loads(ln) for ln in out.read_text().splitlines() if ln.strip()]
        found = sum(1 for r in rows if r.get(key) is not None)
        detail = f"{what} on {found}/{len(rows)} frames"
    return judge(rc, err, secs, detail)


def body_track(video: Path, work: Path, timeout: float) -> Outcome:
    return _jsonl_tool(video, work, timeout, ["walker.cli", "track-body"], "parts", "body")


def finger_track(video: Path, work: Path, timeout: float) -> Outcome:
    cmd = ["fingermouse.cli", "track", "--init", "auto"]
    return _jsonl_tool(video, work, timeout, cmd, "pip", "finger")


TOOLS = {
    "walker": (WALK, 230, walker_capture),
    "body": (WALK, 230, body_track),
    "finger": (FINGER, 150, finger_track),
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", action="append", choices=sorted(TOOLS))
    ap.add_argument("--variant", action="append", help="only these variants (by name)")
    ap.add_argument("--keep", type=Path, help="keep the copies and outputs here")
    ap.add_argument("--clip", action="append", default=[], metavar="TOOL=VIDEO",
                    help="another clip for a tool (e.g. finger=cam0_test.mp4)")  # fmt: skip
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds a run (default 600)")
    args = ap.parse_args(argv)
    work = args.keep or Path(tempfile.mkdtemp(prefix="sweep_"))
    work.mkdir(parents=True, exist_ok=True)
    clips = dict(c.split("=", 1) for c in args.clip)
    crashes = 0
    for tool in args.only or sorted(TOOLS):
        clip, n, fn = TOOLS[tool]
        clip = Path(clips.get(tool, clip))
        if not clip.exists():
            print(f"{tool}: skipped, {clip} is absent")
            continue
        frames, fps = read_clip(clip, n)
        print(f"\n{tool}: {clip.name}, first {len(frames)} frames, {fps:g} fps")
        print("| copy | ended | s | detail |\n|---|---|---|---|")
        for v in variants():
            if args.variant and v.name not in args.variant:
                continue
            name = v.name.replace(" ", "_").replace(":", "x")
            video = write_copy(frames, fps, v, work / f"{tool}_{name}.mp4")
            o = fn(video, work, args.timeout)
            crashes += o.ended in ("CRASH", "TIMEOUT")
            print(f"| {v.name} | {o.ended} | {o.seconds:.0f} | {o.detail} |", flush=True)
    print(f"\ncrashes and timeouts: {crashes}; files in {work}")
    return 1 if crashes else 0


if __name__ == "__main__":
    raise SystemExit(main())

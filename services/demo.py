"""``fingermouse demo``: the main job on an embedded default, through the real service.

::

    fingermouse demo [--scene plain] [--frames 150] [--init truth|auto|INIT.json]
                     [--realtime] [--out DIR]

1. Generates a hand clip with exact ground truth (``fingermouse.synth``; the
   default, 150 frames of the ``plain`` scene, holds a single press and a
   double press), no camera and no download.
2. Runs the finger mouse as separate processes joined by ZeroMQ sockets on
   ipc endpoints in a private temporary directory: the **frame source**
   (``python -m services.source``) and the **tracker worker**
   (``python -m services.tracker_worker``), started exactly as ``fingermouse
   serve`` starts them (``services.serve.child_commands``), and a
   **subscriber**, ``fingermouse subscribe`` as a third child, whose JSON
   lines this process reads. The worker waits for the subscriber before it
   takes frame 0 (``wait_subscriber``), so no event is missed. By default the
   frames go ``lossless`` (every frame is tracked, as fast as the tracker
   runs, so the summary is exact); ``--realtime`` replays the clip at its
   recorded rate in ``newest`` mode, where the worker skips frames when it
   falls behind.
3. Prints the gesture and tracking events as they arrive and, on each of the
   worker's once-a-second heartbeats, a one-line live summary.
4. At the end of the clip every process exits; the demo writes, in the out
   directory, ``events.jsonl`` (every event received, one JSON object a
   line), ``track.jsonl`` (one TRACK row per frame, from the ``finger``
   events) and ``overlay.mp4`` (each clip frame with the quadrangles of its
   ``finger`` event, a green cross at the cursor and "key down"/"key up"),
   and prints a summary: frames tracked, the worker's frame rate, clicks and
   double clicks found, and, against the clip's ground truth, key-state
   accuracy and press / click / double-click F1.

``--init truth`` (the default) starts the tracker from the clip's first-frame
truth (written as ``init.json``); ``--init auto`` lets the worker find the
finger by itself. Exit status: 0 at the end of a clean run; 1 with a message
when a child process fails or the events are incomplete; 130 on Ctrl-C
(SIGINT) or SIGTERM, after all children have been stopped and reaped
(``services.serve.stop_children``).

Before starting the service the demo runs the tracker's warm-up once in this
process (``fingermouse.tracker.warm_up``: a tiny generated clip, tracked and
thrown away): that compiles the numba kernels into their on-disk cache on a
fresh install, so that the worker does not go silent for seconds on its
first frame (the subscriber would take the silence for a dead connection,
reconnect and could lose events). For the same reason
the lossless source waits up to 60 s, not 10, for the worker to take a frame.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import FrameType
from typing import IO, Any

import numpy as np

from fingermouse import synth
from fingermouse.evaluate import gesture_times, key_onsets, onset_f1, score_track, time_f1
from fingermouse.geometry import JOINT_NAMES

#: events the demo subscribes to (all of them) and prints as they arrive
SUBSCRIBED = ("finger", "cursor", "gesture", "tracking", "status", "error")
PRINTED = ("gesture", "tracking", "error")
# The demo's waits are handshakes, not guesses of how fast the machine is: the
# worker takes frame 0 once the subscriber's subscription has arrived, and the
# demo watches every child process (one that dies ends the run at once), so the
# limits below only bound a hang; a slow or busy machine (a fresh venv compiling
# everything, another job on the cores) just takes longer (issue 15).
#: how long the worker waits for the subscriber before tracking anyway, s
WAIT_SUBSCRIBER_S = 600.0
#: the subscriber gives up after this long without any event (heartbeats are 1 s), s
SUBSCRIBER_TIMEOUT_S = 600.0
#: the subscriber re-opens its connection after this long without a message, s
#: (a re-opened connection loses what is published meanwhile: not for a busy machine)
SUBSCRIBER_HEARTBEAT_TIMEOUT_S = 120.0
#: how long the lossless source waits for the worker to take a frame, s
SOURCE_SEND_TIMEOUT_S = 600.0
#: how long the processes may take to exit after the end of the stream, s
END_TIMEOUT_S = 60.0
#: click / double-click times match the truth within this, s (as ``fingermouse eval``)
CLICK_TOLERANCE_S = 0.1


class DemoError(RuntimeError):
    """A child process failed, or the run ended without all its events."""


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scene", default="plain", choices=sorted(synth.STANDARD_SCENES))
    parser.add_argument("--frames", type=int, default=150, help="clip length (default 150)")
    parser.add_argument(
        "--init",
        default="truth",
        metavar="truth|auto|INIT.json",
        help="initial pose: the clip's first-frame truth (default), auto (the worker "
        "finds the finger) or an INIT.json file",
    )
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="replay at the recorded rate, newest-frame mode (default: lossless, every "
        "frame tracked as fast as the tracker runs)",
    )
    parser.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="where to write the clip, events, track and overlay "
        "(default: a new directory in the temp dir, kept)",
    )


def _say(text: str) -> None:
    print(text, flush=True)


# ---------------------------------------------------------------------------
# the clip
# ---------------------------------------------------------------------------


def _make_clip(
    scene: str, n_frames: int, outdir: Path
) -> tuple[Path, list[dict[str, Any]], dict[str, Any], float]:
    """Render the clip; (video, truth rows, frame 0's INIT mapping, fps)."""
    spec = synth.quick_scene(scene, n_frames=n_frames)
    video = synth.write_scene(spec, outdir)
    truth = [
        json.loads(line) for line in (outdir / f"{spec.name}.truth.jsonl").read_text().splitlines()
    ]
    init = {k: truth[0][k] for k in JOINT_NAMES} | {"flex_sign": truth[0]["flex_sign"]}
    (outdir / "init.json").write_text(json.dumps(init))
    _say(
        f"demo: generated {video.name} ({spec.n_frames} frames, {spec.width}x{spec.height}, "
        f"{spec.fps:g} fps, scene '{spec.name}'; true presses at frames "
        f"{key_onsets([t['key'] for t in truth])})"
    )
    return video, truth, init, spec.fps


def _warm_up() -> None:
    """Compile (or load) the tracker's numba kernels in this process, with the
    tracker's own warm-up (:func:`fingermouse.tracker.warm_up`, as the worker
    does), so that they are in the on-disk cache before the worker needs them."""
    from fingermouse.tracker import warm_up

    elapsed = warm_up()
    if elapsed > 2.0:
        _say(f"demo: compiled the tracker's kernels in {elapsed:.1f} s (cached for next time)")


# ---------------------------------------------------------------------------
# the processes
# ---------------------------------------------------------------------------


def _socket_dir() -> str:
    """A private directory for the ipc endpoints, short enough for their path limit."""
    path = tempfile.mkdtemp(prefix="fm-demo-")
    if len(path) > 80 and Path("/tmp").is_dir():  # a long $TMPDIR: ipc paths max 107 bytes
        shutil.rmtree(path, ignore_errors=True)
        path = tempfile.mkdtemp(prefix="fm-demo-", dir="/tmp")
    return path


def _subscriber_command(events: str) -> list[str]:
    topics = [a for t in SUBSCRIBED for a in ("--topic", t)]
    return [
        sys.executable, "-m", "fingermouse.cli", "subscribe", events, *topics,
        "--until-end", "--timeout", str(SUBSCRIBER_TIMEOUT_S),
        "--heartbeat-timeout", str(SUBSCRIBER_HEARTBEAT_TIMEOUT_S),
    ]  # fmt: skip


def _read_lines(stream: IO[bytes], out: queue.Queue[bytes | None]) -> None:
    try:
        for line in stream:
            out.put(line)
    finally:
        out.put(None)


class _Run:
    """What arrived from the subscriber, and the live printing."""

    def __init__(self, n_frames: int, events_file: IO[str]) -> None:
        self.n_frames = n_frames
        self.events_file = events_file
        self.fingers: dict[int, dict[str, Any]] = {}
        self.gestures: list[dict[str, Any]] = []
        self.errors: list[dict[str, Any]] = []
        self.last_status: dict[str, Any] | None = None
        self.ended = False
        self.n_events = 0

    def count(self, kind: str) -> int:
        return sum(1 for g in self.gestures if g["kind"] == kind)

    def handle(self, line: bytes) -> None:
        text = line.decode("utf-8", "replace").strip()
        if not text:
            return
        try:
            ev = json.loads(text)
        except json.JSONDecodeError:
            _say(f"demo: subscriber: {text}")  # not an event: pass it on
            return
        self.events_file.write(text + "\n")
        self.n_events += 1
        kind = ev.get("type")
        if kind == "finger":
            self.fingers[int(ev["frame"])] = ev
        elif kind == "gesture":
            self.gestures.append(ev)
        elif kind == "error":
            self.errors.append(ev)
        elif kind == "status":
            self.last_status = ev
            if ev["state"] == "ended":
                self.ended = True
            elif ev["state"] != "waiting" or ev["frames_received"] > 0:
                self._live(ev)
        if kind in PRINTED:
            _say(_describe(ev))

    def _live(self, st: dict[str, Any]) -> None:
        latency = st.get("latency_s")
        lat = f", latency {latency * 1000:.0f} ms" if latency is not None else ""
        _say(
            f"  [live] {st['frames_processed']}/{self.n_frames} frames tracked, "
            f"{st['fps_processed']:.1f} fps{lat}, {st['frames_skipped']} skipped; "
            f"{self.count('click')} clicks, {self.count('double_click')} double clicks; "
            f"finger {st['state']}"
        )


def _describe(ev: dict[str, Any]) -> str:
    if ev["type"] == "error":
        fatal = " (fatal)" if ev.get("fatal") else ""
        return f"  error {ev['code']}{fatal}: {ev['message']}"
    head = f"  t={ev['t']:6.2f}s frame {ev['frame']:4d}  {ev['type']:8s} {ev['kind']:12s}"
    where = f"at ({ev['x']:.0f}, {ev['y']:.0f}) screen px"
    extra = ""
    if ev["type"] == "tracking":
        extra = f", confidence {ev['confidence']:.2f}"
    elif ev.get("duration_s") is not None:
        extra = f", held {ev['duration_s']:.2f} s"
    elif ev.get("interval_s") is not None:
        extra = f", {ev['interval_s']:.2f} s after the first"
    if ev.get("reason") == "lost":
        extra += " (finger lost)"
    return f"{head} {where}{extra}"


def _run_service(video: Path, init: str, realtime: bool, n_frames: int, events_path: Path) -> _Run:
    """Source, worker and subscriber as child processes, until the end of the clip.

    Raises :class:`DemoError` when a child fails, :class:`KeyboardInterrupt`
    on SIGINT/SIGTERM (both after every child has been stopped and reaped).
    """
    from services.serve import child_commands, load_config, stop_children

    sockdir = _socket_dir()
    events, frames = f"ipc://{sockdir}/events", f"ipc://{sockdir}/frames"
    flags = {
        "source": str(video),
        "events": events,
        "frames": frames,
        "init": init,
        "mode": "newest" if realtime else "lossless",
        "fast": not realtime,
        "wait_subscriber": WAIT_SUBSCRIBER_S,
    }
    # environ={}: the demo is self-contained; a FINGERMOUSE_CONFIG with loop = true
    # or another source must not change it
    cfg = load_config(flags, environ={})
    worker_cmd, source_cmd = child_commands(cfg, events, frames)
    # lossless: the source gives up on a worker that takes no frame for this long;
    # a worker that has to compile its kernels (a cold cache) can take longer than
    # the default 10 s on its first frames
    source_cmd += ["--send-timeout", str(SOURCE_SEND_TIMEOUT_S)]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}

    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    old: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    procs: list[subprocess.Popen[bytes]] = []
    reader: threading.Thread | None = None
    lines: queue.Queue[bytes | None] = queue.Queue()
    try:
        with events_path.open("w") as events_file:
            run = _Run(n_frames, events_file)
            worker = subprocess.Popen(worker_cmd, env=env)
            procs.append(worker)
            sub = subprocess.Popen(_subscriber_command(events), env=env, stdout=subprocess.PIPE)
            procs.append(sub)
            assert sub.stdout is not None
            reader = threading.Thread(target=_read_lines, args=(sub.stdout, lines), daemon=True)
            reader.start()
            source = subprocess.Popen(source_cmd, env=env)
            procs.append(source)
            mode = "newest frame, at the recorded rate" if realtime else "lossless"
            _say(
                f"demo: frame source pid {source.pid} -> tracker worker pid {worker.pid} -> "
                f"subscriber pid {sub.pid} ({mode}; events on {events})"
            )
            names = {worker.pid: "tracker worker", source.pid: "frame source",
                     sub.pid: "subscriber (fingermouse subscribe)"}  # fmt: skip
            eof = False
            worker_done: float | None = None  # when the worker ended (its last event is out)
            while True:
                if stop.is_set():
                    raise KeyboardInterrupt
                try:
                    line = lines.get(timeout=0.1)
                    while True:  # everything that is there
                        if line is None:
                            eof = True
                        else:
                            run.handle(line)
                        line = lines.get_nowait()
                except queue.Empty:
                    pass
                for p in procs:
                    rc = p.poll()
                    if rc and not stop.is_set():
                        raise DemoError(
                            f"the {names[p.pid]} exited with status {rc} (its messages are above)"
                        )
                if eof and sub.poll() is not None:
                    break
                if worker.poll() == 0 and worker_done is None:
                    worker_done = time.monotonic()
                if worker_done is not None and time.monotonic() - worker_done > END_TIMEOUT_S:
                    raise DemoError("the subscriber did not see the end of the stream")
            # the subscriber saw the worker's last status: the others are ending too
            for p in (worker, source):
                try:
                    rc = p.wait(END_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    raise DemoError(f"the {names[p.pid]} did not stop at the end") from None
                if rc:
                    raise DemoError(f"the {names[p.pid]} exited with status {rc}")
            if not run.ended:
                raise DemoError(
                    f"the subscriber stopped before the end of the stream "
                    f"(no event for {SUBSCRIBER_TIMEOUT_S:g} s)"
                )
            return run
    finally:
        stop_children(procs, cfg.shutdown_timeout)
        if reader is not None:
            reader.join(5)
        for p in procs:
            if p.stdout is not None:
                p.stdout.close()
        for s, h in old.items():
            signal.signal(s, h)
        shutil.rmtree(sockdir, ignore_errors=True)


# ---------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------


def _state_of(ev: dict[str, Any]) -> Any:
    from fingermouse.tracker import FingerState

    return FingerState(
        frame=int(ev["frame"]),
        t=float(ev["t"]),
        points=np.array([ev[k] for k in JOINT_NAMES], dtype=float),
        theta1_deg=float(ev["theta1_deg"]),
        theta2_deg=float(ev["theta2_deg"]),
        key=ev["key"],
        confidence=float(ev["confidence"]),
    )


def _track_rows(
    fingers: dict[int, dict[str, Any]], n_frames: int, fps: float
) -> list[dict[str, Any]]:
    """One TRACK row per clip frame: the frame's ``finger`` event; a frame the
    worker skipped (``--realtime``) holds the previous one, a frame before the
    finger was first found (``--init auto``) has null points."""
    from fingermouse.tracker import FingerState

    keys = ("frame", "t", *JOINT_NAMES, "theta1_deg", "theta2_deg", "key", "confidence")
    rows: list[dict[str, Any]] = []
    last: dict[str, Any] | None = None
    for i in range(n_frames):
        ev = fingers.get(i)
        if ev is not None:
            last = {k: ev[k] for k in keys}
            rows.append(last)
        elif last is not None:
            rows.append(last | {"frame": i, "t": round(i / fps, 6)})
        else:
            rows.append(FingerState.not_found(i, i / fps).to_json())
    return rows


def _frames_with_states(
    video: Path, fingers: dict[int, dict[str, Any]]
) -> Iterator[tuple[np.ndarray, Any, np.ndarray | None]]:
    """(frame, state or None, quads or None) for every frame of the clip. The
    quadrangles are rebuilt from the event's joint points with the part
    widths the worker measured on its first frame (``measure_widths``)."""
    from fingermouse.measure import measure_widths
    from fingermouse.model import FingerModel
    from fingermouse.video import read_frames

    model: FingerModel | None = None
    state, quads = None, None
    for i, _, frame in read_frames(video):
        ev = fingers.get(i)
        if ev is not None:
            state = _state_of(ev)
            points = dict(zip(JOINT_NAMES, state.points, strict=True))
            if model is None:
                try:
                    model = FingerModel.from_points(points, measure_widths(frame, state.points))
                except ValueError:
                    model = FingerModel.from_points(points)
            quads = model.quads(model.states_from_points(points))
        yield frame, state, quads


def _write_overlay(video: Path, fingers: dict[int, dict[str, Any]], path: Path, fps: float) -> int:
    from fingermouse.overlay import draw_overlay
    from fingermouse.video import VideoWriter

    n = 0
    with VideoWriter(path, fps) as writer:
        for frame, state, quads in _frames_with_states(video, fingers):
            writer.write(frame if state is None else draw_overlay(frame, state, quads))
            n += 1
    return n


def _worker_fps(fingers: Sequence[dict[str, Any]]) -> tuple[float, float]:
    """Frames/s of the worker after its first frame (which initialises the
    tracker): from the first to the last finger event by the worker's clock,
    and of the tracking up to each frame's events (``processing_s``: the
    tracker's bookkeeping for the next frame runs after them, see
    ``FingerTracker.settle``)."""
    if len(fingers) < 2:
        return float("nan"), float("nan")
    published = [f["capture_time"] + f["latency_s"] for f in fingers]
    span = max(published) - min(published)
    compute = sum(f["processing_s"] for f in fingers[1:])
    n = len(fingers) - 1
    return (n / span if span > 0 else float("nan")), (n / compute if compute > 0 else float("nan"))


def _summary(run: _Run, truth: list[dict[str, Any]], fps: float, realtime: bool) -> list[str]:
    n = len(truth)
    fingers = [run.fingers[i] for i in sorted(run.fingers)]
    rows = _track_rows(run.fingers, n, fps)
    m = score_track(rows, truth)
    wall, compute = _worker_fps(fingers)
    skipped = run.last_status["frames_skipped"] if run.last_status else 0
    true_presses = key_onsets([t["key"] for t in truth])
    presses = key_onsets([r["key"] for r in rows])
    clicks = [g["t"] for g in run.gestures if g["kind"] == "click"]
    doubles = [g["t"] for g in run.gestures if g["kind"] == "double_click"]
    true_clicks, true_doubles = gesture_times(truth, "click"), gesture_times(truth, "double_click")
    mode = "newest-frame mode, real time" if realtime else "lossless"
    return [
        f"demo: {len(fingers)} of {n} frames tracked by the worker ({mode}, {skipped} skipped) "
        f"at {wall:.1f} fps (tracking before the events {compute:.1f} fps; the bookkeeping "
        f"for the next frame follows them); {run.n_events} events",
        f"demo: found {len(clicks)} clicks and {len(doubles)} double clicks "
        f"(truth {len(true_clicks)} and {len(true_doubles)}): click F1 "
        f"{time_f1(clicks, true_clicks, CLICK_TOLERANCE_S):.2f}, double-click F1 "
        f"{time_f1(doubles, true_doubles, CLICK_TOLERANCE_S):.2f}; presses {len(presses)} "
        f"(truth {len(true_presses)}), press F1 {onset_f1(presses, true_presses):.2f}; "
        f"key state accuracy {m['key']:.1%}; finger tracked in {m['tracked']:.1%} of the "
        f"frames, median PIP error {m['pip_med']:.1f} px",
    ]


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------


def run_cli(args: argparse.Namespace) -> int:
    if args.frames < 2:
        print("fingermouse demo: --frames must be at least 2", file=sys.stderr)
        return 2
    if args.init not in ("truth", "auto"):
        from services.tracker_worker import WorkerError, resolve_init

        try:
            resolve_init(args.init)
        except WorkerError as exc:
            print(f"fingermouse demo: --init {exc}", file=sys.stderr)
            return 2
    outdir = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="fingermouse-demo-"))
    outdir.mkdir(parents=True, exist_ok=True)
    main_thread = threading.current_thread() is threading.main_thread()
    # SIGTERM stops the demo like Ctrl-C (the service part has its own handlers)
    old = signal.signal(signal.SIGTERM, signal.default_int_handler) if main_thread else None
    try:
        video, truth, init, fps = _make_clip(args.scene, args.frames, outdir)
        init_arg = {"truth": str(outdir / "init.json")}.get(args.init, args.init)
        _warm_up()
        run = _run_service(video, init_arg, args.realtime, len(truth), outdir / "events.jsonl")
    except DemoError as exc:
        print(f"fingermouse demo: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("fingermouse demo: interrupted; all processes stopped", file=sys.stderr)
        return 130
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
    if not run.fingers:
        print("fingermouse demo: no finger event arrived (the finger was never found)",
              file=sys.stderr)  # fmt: skip
        return 1
    with (outdir / "track.jsonl").open("w") as fh:
        for row in _track_rows(run.fingers, len(truth), fps):
            fh.write(json.dumps(row) + "\n")
    n_overlay = _write_overlay(video, run.fingers, outdir / "overlay.mp4", fps)
    for line in _summary(run, truth, fps, args.realtime):
        _say(line)
    _say(f"demo: wrote overlay.mp4 ({n_overlay} frames), events.jsonl, track.jsonl in {outdir}")
    if not args.realtime and sorted(run.fingers) != list(range(min(run.fingers), len(truth))):
        print("fingermouse demo: some frames have no finger event (events were lost)",
              file=sys.stderr)  # fmt: skip
        return 1
    return 0

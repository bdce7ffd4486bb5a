"""What runs on a Dask worker for one walker job: one call of
``walker.capture.capture`` into a temporary directory, renamed into place.

This module is imported by the workers (``fingermouse`` must be installed on
every worker machine); it imports nothing heavy at module level, and nothing
of Dask except inside functions, so the service's own process stays free of
the capture code.

The output protocol (``docs/walker_service.md``):

1. If the final directory already holds a complete result of the job's key
   (an earlier attempt got as far as the rename), return it: nothing runs.
2. Remove the temporary directories that dead attempts on this host left.
3. Capture into ``<parent>/.<name>.part-<host>-<pid>-<run>``; write every
   file, then the marker ``walker_job.json`` (job id and key), fsync them.
4. ``rename`` the temporary directory to the final name (atomic on one file
   system; it fails if the name exists) and fsync the parent. Two attempts
   that both finish (a worker thought dead, a service restarted while an
   orphaned worker still ran) race on that rename; the loser finds the
   winner's complete result and deletes its own copy. The result is never
   duplicated and never seen half-written.

A capture that refuses the video (``CaptureError``) is a *result* of the
task, ``{"status": "failed", ...}``, not an exception: Dask's ``retries``
are kept for exceptions, which a rerun may cure.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import time
import uuid
from pathlib import Path
from typing import Any

from services.walker_jobs import RESULT_MARKER, result_is_complete

__all__ = [
    "PROGRESS_TOPIC",
    "WalkerWorkerSetup",
    "run_capture",
]

#: Dask structured-event topic of the workers' progress messages
PROGRESS_TOPIC = "fingermouse-walker-progress"
#: least time between two progress messages of a stage, s (stage changes
#: always go out)
PROGRESS_INTERVAL_S = 0.2
_PART = ".part-"


def _emit(message: dict[str, Any]) -> None:
    """Send a progress message to the scheduler (and so to the service)."""
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return  # not on a Dask worker (a direct call, e.g. in a test)
    worker.log_event(PROGRESS_TOPIC, message)


def _worker_address() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return "local"


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` of this host still runs. A zombie does not:
    a killed worker stays one until its parent reaps it, and one whose
    parent died with it (a killed service's cluster) may stay one for good
    where PID 1 reaps nobody (a container)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True  # (no /proc: alive, as far as we can tell)
    return stat[stat.rfind(")") + 2 :].split(" ", 1)[0] != "Z"


def part_dir(final: Path, run_id: str) -> Path:
    """The temporary directory of one attempt, beside ``final``."""
    return final.parent / f".{final.name}{_PART}{socket.gethostname()}-{os.getpid()}-{run_id}"


def clean_dead_parts(final: Path) -> list[Path]:
    """Delete the temporary directories of ``final`` left by dead processes
    of this host (a worker killed mid-job); returns those removed."""
    host = socket.gethostname()
    prefix = f".{final.name}{_PART}{host}-"
    removed: list[Path] = []
    try:
        entries = list(final.parent.iterdir())
    except OSError:
        return removed
    for entry in entries:
        if not entry.name.startswith(prefix):
            continue
        pid_text = entry.name[len(prefix) :].split("-", 1)[0]
        if pid_text.isdigit() and not _pid_alive(int(pid_text)):
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
    return removed


def _fsync_tree(root: Path) -> None:
    for dirpath, _dirs, files in os.walk(root):
        for name in files:
            fd = os.open(os.path.join(dirpath, name), os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        _fsync_dir(Path(dirpath))


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def result_summary(out: Path) -> dict[str, Any]:
    meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
    return {
        "frames": int(meta.get("frames", 0)),
        "fps": float(meta.get("fps", 0.0)),
        "period_frames": float(meta.get("period_frames", 0.0)),
        "phase": float(meta.get("phase", 0.0)) % 1.0,
    }


class _Progress:
    """The capture's progress callback: throttled messages to the service."""

    def __init__(self, job_id: str, run_id: str, stages: tuple[str, ...]) -> None:
        self.job_id, self.run_id, self.stages = job_id, run_id, stages
        self.t0 = time.monotonic()
        self.stage: str | None = None
        self._last = -1.0

    def __call__(self, stage: str, frames_done: int, frames_total: int) -> None:
        now = time.monotonic()
        changed = stage != self.stage
        self.stage = stage
        if not changed and now - self._last < PROGRESS_INTERVAL_S and frames_done < frames_total:
            return
        self._last = now
        index = self.stages.index(stage) if stage in self.stages else 0
        share = frames_done / frames_total if frames_total > 0 else 0.0
        fraction = min(max((index + share) / len(self.stages), 0.0), 1.0)
        _emit(
            {
                "kind": "progress",
                "job_id": self.job_id,
                "run_id": self.run_id,
                "stage": stage,
                "stage_index": index,
                "stages": len(self.stages),
                "frames_done": int(frames_done),
                "frames_total": int(frames_total),
                "fraction": fraction,
                "elapsed_s": now - self.t0,
            }
        )


def run_capture(
    job_id: str, key: str, video: str, out: str, settings: dict[str, Any]
) -> dict[str, Any]:
    """Run one walker job (the Dask task); see the module docstring.

    Returns
    -------
    dict
        ``{"status": "done", "out", "frames", "fps", "period_frames",
        "phase", "seconds", "reused"}`` or ``{"status": "failed", "code",
        "error"}``, and in both ``"started"``: the message the task sent when
        it started (run id, worker, host, pid).

    Raises
    ------
    Exception
        Anything else that went wrong (Dask retries the task).
    """
    run_id = uuid.uuid4().hex[:12]
    started = {
        "kind": "started",
        "job_id": job_id,
        "run_id": run_id,
        "worker": _worker_address(),
        "host": socket.gethostname(),
        "pid": os.getpid(),
    }
    _emit(started)
    outcome = _run(job_id, key, video, out, settings, run_id)
    # the start again, for a service that has not heard of it yet (Dask's
    # events and the task's result travel on different ways)
    outcome["started"] = started
    return outcome


def _run(
    job_id: str, key: str, video: str, out: str, settings: dict[str, Any], run_id: str
) -> dict[str, Any]:
    from walker.capture import STAGES, CaptureError, capture

    t0 = time.monotonic()
    final = Path(out)
    if result_is_complete(final, key):
        clean_dead_parts(final)  # (an attempt killed after another one finished)
        return {"status": "done", "out": str(final), "reused": True, **result_summary(final)}
    if final.exists():
        return {
            "status": "failed",
            "code": "internal",
            "error": f"{final} exists and is not a result of this job; move it away and resubmit",
        }
    final.parent.mkdir(parents=True, exist_ok=True)
    clean_dead_parts(final)
    tmp = part_dir(final, run_id)
    progress = _Progress(job_id, run_id, tuple(STAGES))
    try:
        try:
            capture(video, tmp, progress=progress, **settings)
        except CaptureError as exc:
            stage = progress.stage
            code = "unreadable" if stage in (None, STAGES[0]) else "capture"
            return {"status": "failed", "code": code, "error": f"{video}: {exc}"}
        marker = {
            "job_id": job_id,
            "key": key,
            "video": video,
            "settings": settings,
            "run_id": run_id,
            "finished": time.time(),
        }
        (tmp / RESULT_MARKER).write_text(json.dumps(marker, indent=1) + "\n", encoding="utf-8")
        _fsync_tree(tmp)
        try:
            os.rename(tmp, final)
        except OSError:
            if not result_is_complete(final, key):
                raise
            reused = True  # another attempt renamed first: its result is the one
        else:
            reused = False
            _fsync_dir(final.parent)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    clean_dead_parts(final)  # (an attempt that died while this one ran)
    return {
        "status": "done",
        "out": str(final),
        "reused": reused,
        "seconds": time.monotonic() - t0,
        **result_summary(final),
    }


def _worker_plugin_base() -> type:
    from distributed import WorkerPlugin

    return WorkerPlugin


class WalkerWorkerSetup(_worker_plugin_base()):  # type: ignore[misc]
    """Dask worker plugin: load the capture code once per worker process
    (also on workers that join later or are restarted by their nanny), one
    OpenCV thread per worker (the cluster's workers share the cores)."""

    name = "fingermouse-walker-setup"

    def setup(self, worker: Any) -> None:
        import cv2

        import walker.capture  # noqa: F401 - the import is the warm-up

        cv2.setNumThreads(1)

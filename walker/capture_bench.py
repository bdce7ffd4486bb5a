"""Speed of the whole ``walker capture`` command, per stage, on one core
(``python -m walker.capture_bench``).

Each scene of :mod:`walker.synth` is rendered at the bench size (default
640x480, :meth:`~walker.synth.WalkerSceneSpec.resized`) to an mp4, and the
capture is run on that file in a process of its own, as ``walker capture
VIDEO --out DIR`` runs it: interpreter start, imports, reading and decoding
the video, every stage and every output file (overlay and resynthesis
included). One thread: ``NUMBA_NUM_THREADS=1``, ``OMP_NUM_THREADS=1`` and
``cv2.setNumThreads(1)``.

The machine is usually shared, so speed is measured as CPU time, not wall
time:

* **command**: the child process's CPU time (user + system, ``getrusage``)
  from its start to the end of the capture; ``fps`` = frames / that time. The fastest of
  ``--repeat`` runs is kept.
* **capture**: the CPU time of :func:`walker.capture.capture` alone inside
  that process (the command less interpreter start and imports).
* **warm**: a second capture of the same video in the same process (the
  walker service's case: the model banks and kernels are already loaded).
* per stage: CPU time of each of :data:`walker.capture.STAGES` in the
  command's capture, measured from the progress callback (a stage's begin to
  its end), in ms per frame; ``other`` is the rest of the capture (the
  ``meta.json``, gait figures and exports written after the last stage).

The process imports the package from its bytecode cache (``__pycache__``), as
an installed package does (``PYTHONDONTWRITEBYTECODE`` is dropped from the
child's environment; ``--no-bytecode`` keeps it set, and every module is
compiled from source in every process: about 0.2 s CPU more).

The process reads the numba cache and the walker's bank cache on disk
(:mod:`walker._lru`) like any second run of ``walker capture``; ``--cold``
gives every run an empty bank cache (what the first capture after an install
or a change of the renderer pays: the banks are built), ``--cold-numba`` an
empty numba cache as well (the kernels are compiled too: minutes).

Usage::

    python -m walker.capture_bench                       # the standard scenes and room_static
    python -m walker.capture_bench --scene pan --repeat 3
    python -m walker.capture_bench --size 320x240 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["DEFAULT_SCENES", "TARGET_FPS", "BenchRun", "run_scene", "format_table", "main"]

#: Scenes measured by default: the five standard ones and a still camera in a room.
DEFAULT_SCENES = (
    "static_cam",
    "pan",
    "pan_zoom",
    "slow_walker",
    "fast_walker_noisy",
    "room_static",
)
#: Issue 17: the whole command at 640x480 on one core.
TARGET_FPS = 30.0

# Run in the child: the capture with a progress callback that stamps the CPU time
# at each stage's begin; prints one JSON line.
_CHILD = r"""
import json, resource, sys, time
t_import = time.process_time()
import cv2
cv2.setNumThreads(1)
from walker.capture import capture
t_import = time.process_time() - t_import

def run(out):
    cpu, begun = {}, {}
    def progress(stage, done, total):
        if done == 0 and stage not in begun:
            begun[stage] = time.process_time()
        elif done == total and stage in begun:
            cpu[stage] = cpu.get(stage, 0.0) + time.process_time() - begun.pop(stage)
    c0 = time.process_time()
    res = capture(sys.argv[1], out, progress=progress)
    c1 = time.process_time()
    cpu["other"] = (c1 - c0) - sum(cpu.values())
    return res, c1 - c0, cpu

res, capture_cpu, stages = run(sys.argv[2])
ru = resource.getrusage(resource.RUSAGE_SELF)
command_cpu = ru.ru_utime + ru.ru_stime  # the process so far: start, imports, capture
warm = None
if sys.argv[3] == "1":
    _, warm, _ = run(sys.argv[2] + "_warm")
import walker
print(json.dumps({
    "code": str(walker.__file__),
    "frames": res.n_frames, "command_cpu": command_cpu, "import_cpu": t_import,
    "capture_cpu": capture_cpu,
    "warm_cpu": warm, "stages": stages, "period_frames": res.period_frames,
    "phase": res.phase, "work_size": res.meta["work_size"],
}))
"""


@dataclass
class BenchRun:
    """One scene's figures (CPU seconds)."""

    scene: str
    size: tuple[int, int]
    frames: int
    command_cpu: float
    capture_cpu: float
    import_cpu: float
    warm_cpu: float | None
    stages: dict[str, float] = field(default_factory=dict)
    period_frames: float = float("nan")
    phase: float = float("nan")
    work_size: tuple[int, int] = (0, 0)
    package: str = ""  # the walker package that ran

    @property
    def fps(self) -> float:
        """Frames per CPU second of the whole command."""
        return self.frames / self.command_cpu

    def as_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["fps"] = self.fps
        return d


def _env(
    cold_dir: Path | None,
    code: Path | None = None,
    cold_numba: bool = False,
    bytecode: bool = True,
) -> dict[str, str]:
    env = dict(os.environ)
    # an installed package imports from its bytecode cache (pip compiles it; a source
    # tree writes it at the first import): no recompiling of every module per process,
    # unless PYTHONDONTWRITEBYTECODE is kept (--no-bytecode; about 0.2 s CPU a process)
    if bytecode:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
    else:
        env["PYTHONDONTWRITEBYTECODE"] = "1"
    if code is not None:  # another checkout's walker package first on the path
        env["PYTHONPATH"] = os.pathsep.join([str(code), env.get("PYTHONPATH", "")]).rstrip(
            os.pathsep
        )
    env.update({"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"})
    env.update({"MKL_NUM_THREADS": "1", "OPENCV_FOR_THREADS_NUM": "1"})
    if cold_dir is not None:
        env["WALKER_CACHE_DIR"] = str(cold_dir / "walker")
        if cold_numba:
            env["NUMBA_CACHE_DIR"] = str(cold_dir / "numba")
    return env


def _child_run(
    video: Path,
    out: Path,
    warm: bool,
    cold_dir: Path | None,
    code: Path | None = None,
    cold_numba: bool = False,
    bytecode: bool = True,
) -> dict[str, Any]:
    """One capture in a fresh process (and a second one in it if ``warm``): its JSON
    report, with the process's CPU time up to the end of the first capture."""
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(video), str(out), "1" if warm else "0"],
        cwd=out.parent,  # not the caller's directory: "-c" puts it first on sys.path
        env=_env(cold_dir, code, cold_numba, bytecode),
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"capture of {video} failed:\n{proc.stderr[-3000:]}")
    report: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return report


def run_scene(
    name: str,
    work: Path,
    size: tuple[int, int] = (640, 480),
    *,
    repeat: int = 1,
    warm: bool = True,
    cold: bool = False,
    code: Path | None = None,
    cold_numba: bool = False,
    bytecode: bool = True,
) -> BenchRun:
    """Render ``name`` at ``size`` (once, kept in ``work``) and time its capture
    (``code``: the root of another checkout whose ``walker`` runs the capture)."""
    from walker.synth import GENERALITY_SCENES, STANDARD_WALKER_SCENES, write_scene

    scenes = {**STANDARD_WALKER_SCENES, **GENERALITY_SCENES}
    spec = scenes[name].resized(*size)
    folder = work / f"scenes_{size[0]}x{size[1]}"
    video = folder / f"{name}.mp4"
    if not video.exists():
        write_scene(spec, folder)
    best: BenchRun | None = None
    for k in range(max(int(repeat), 1)):
        with tempfile.TemporaryDirectory(prefix="walker_bench_") as tmp:
            cold_dir = Path(tmp) if cold else None
            rep = _child_run(
                video, Path(tmp) / "out", warm and k == 0, cold_dir, code, cold_numba, bytecode
            )
        run = BenchRun(
            scene=name,
            size=size,
            frames=int(rep["frames"]),
            command_cpu=float(rep["command_cpu"]),
            capture_cpu=float(rep["capture_cpu"]),
            import_cpu=float(rep["import_cpu"]),
            warm_cpu=rep["warm_cpu"],
            stages={k: float(v) for k, v in rep["stages"].items()},
            period_frames=float(rep["period_frames"]),
            phase=float(rep["phase"]),
            work_size=tuple(rep["work_size"]),
            package=str(Path(rep["code"]).parent),
        )
        if best is not None and best.warm_cpu is not None:
            run.warm_cpu = best.warm_cpu
        if best is None or run.command_cpu < best.command_cpu:
            best = run
    assert best is not None
    return best


def format_table(runs: list[BenchRun]) -> str:
    """Whole-command fps and the CPU per stage (ms per frame), one row per scene."""
    from walker.capture import STAGES

    head = ["scene", "size", "frames", "command CPU s", "fps", "capture fps", "warm fps"]
    head += [f"{s} ms" for s in (*STAGES, "other")]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in runs:
        warm = f"{r.frames / r.warm_cpu:.1f}" if r.warm_cpu else "-"
        row = [
            r.scene,
            f"{r.size[0]}x{r.size[1]}",
            str(r.frames),
            f"{r.command_cpu:.2f}",
            f"{r.fps:.1f}",
            f"{r.frames / r.capture_cpu:.1f}",
            warm,
        ]
        row += [f"{1000.0 * r.stages.get(s, 0.0) / r.frames:.2f}" for s in (*STAGES, "other")]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def _size(text: str) -> tuple[int, int]:
    w, h = text.lower().split("x")
    return int(w), int(h)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m walker.capture_bench", description=__doc__)
    parser.add_argument("--scene", action="append", help="scene (repeatable; default: %(default)s)")
    parser.add_argument("--size", type=_size, default=(640, 480), help="frame size WxH")
    parser.add_argument("--repeat", type=int, default=1, help="runs per scene, fastest kept")
    parser.add_argument("--no-warm", action="store_true", help="skip the in-process second run")
    parser.add_argument("--cold", action="store_true", help="an empty walker bank cache")
    parser.add_argument("--cold-numba", action="store_true", help="an empty numba cache too")
    parser.add_argument("--keep", type=Path, help="keep the rendered scenes here")
    parser.add_argument(
        "--no-bytecode",
        action="store_true",
        help="keep PYTHONDONTWRITEBYTECODE: every module compiled from source in each process",
    )
    parser.add_argument(
        "--code", type=Path, help="run the capture of the checkout at this root (before/after)"
    )
    parser.add_argument("--json", type=Path, help="also write the figures as JSON")
    args = parser.parse_args(argv)
    names = args.scene or list(DEFAULT_SCENES)
    runs = []
    with tempfile.TemporaryDirectory(prefix="walker_capture_bench_") as tmp:
        work = args.keep if args.keep is not None else Path(tmp)
        for name in names:
            r = run_scene(
                name,
                work,
                args.size,
                repeat=args.repeat,
                warm=not args.no_warm,
                cold=args.cold or args.cold_numba,
                code=args.code,
                cold_numba=args.cold_numba,
                bytecode=not args.no_bytecode,
            )
            runs.append(r)
            print(
                f"{name}: {r.frames} frames, whole command {r.command_cpu:.2f} s CPU = "
                f"{r.fps:.1f} fps (imports {r.import_cpu:.2f} s, capture {r.capture_cpu:.2f} s), "
                f"period {r.period_frames:.3f}, phase {r.phase:.4f} [{r.package}]",
                flush=True,
            )
    print()
    print(format_table(runs))
    worst = min(r.fps for r in runs)
    verdict = "met" if worst >= TARGET_FPS else "NOT met"
    print(f"\nslowest whole command: {worst:.1f} fps (target >= {TARGET_FPS:.0f}: {verdict})")
    if args.json is not None:
        args.json.write_text(json.dumps([r.as_dict() for r in runs], indent=1) + "\n", "utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())

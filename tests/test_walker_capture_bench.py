"""The capture speed bench's table and child environment (walker.capture_bench); the bench
itself renders and captures whole clips, so it is not run here."""

from pathlib import Path

from walker.capture import STAGES
from walker.capture_bench import BenchRun, _env, format_table


def test_table_gives_whole_command_fps_and_ms_per_frame_per_stage():
    run = BenchRun(
        scene="static_cam",
        size=(640, 480),
        frames=150,
        command_cpu=5.0,
        capture_cpu=4.0,
        import_cpu=0.5,
        warm_cpu=3.0,
        stages={"detection": 0.75, "other": 0.15},
    )
    assert run.fps == 30.0 and run.as_dict()["fps"] == 30.0
    lines = format_table([run]).splitlines()
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    row = [c.strip() for c in lines[2].strip("|").split("|")]
    assert len(head) == len(row) == 7 + len(STAGES) + 1
    assert row[:7] == ["static_cam", "640x480", "150", "5.00", "30.0", "37.5", "50.0"]
    assert row[head.index("detection ms")] == "5.00" and row[head.index("other ms")] == "1.00"


def test_child_runs_on_one_thread_with_the_asked_caches_and_code(tmp_path):
    env = _env(None)
    assert env["NUMBA_NUM_THREADS"] == env["OMP_NUM_THREADS"] == "1"
    cold = _env(tmp_path, Path("/other/checkout"))
    assert cold["WALKER_CACHE_DIR"] == str(tmp_path / "walker")
    assert cold["PYTHONPATH"].split(":")[0] == "/other/checkout"
    assert "NUMBA_CACHE_DIR" not in cold or cold["NUMBA_CACHE_DIR"] != str(tmp_path / "numba")
    assert _env(tmp_path, cold_numba=True)["NUMBA_CACHE_DIR"] == str(tmp_path / "numba")


def test_child_imports_from_the_bytecode_cache_unless_asked(monkeypatch):
    """As an installed package: no PYTHONDONTWRITEBYTECODE in the child, unless --no-bytecode."""
    monkeypatch.setenv("PYTHONDONTWRITEBYTECODE", "1")
    assert "PYTHONDONTWRITEBYTECODE" not in _env(None)
    assert _env(None, bytecode=False)["PYTHONDONTWRITEBYTECODE"] == "1"

"""The example scripts in docs/examples run and print what they promise."""

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples"

CASES = {
    "svmap_chain.py": "done: mean worst-part error",
    "track_finger.py": "'kind': 'click'",
    "subscribe_events.py": "done: serve exited with 0",
    "walker_capture.py": "walking period",
    "walker_gait_figures.py": "steps/min over",
}


@pytest.mark.timeout(180)
@pytest.mark.parametrize("script", sorted(CASES))
def test_example_runs(script):
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / script)],
        capture_output=True,
        text=True,
        timeout=170,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert CASES[script] in out.stdout, out.stdout


def test_every_example_is_tested():
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted(CASES)

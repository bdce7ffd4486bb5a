"""The command lines are cheap: their help imports neither numba nor OpenCV, and
only the module of the subcommand being run is imported (fingermouse/cli.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numba", "cv2")

PROBE = """
import json, sys
from {package}.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
print(json.dumps({"code": code, "loaded": sorted(m for m in sys.modules if "." not in m)}))
"""


def _run(*argv: str, package: str = "fingermouse") -> tuple[int, list[str], str]:
    out = subprocess.run(
        [sys.executable, "-c", PROBE.replace("{package}", package), *argv],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    result = json.loads(out.stdout.splitlines()[-1])
    return result["code"], result["loaded"], out.stdout + out.stderr


@pytest.mark.parametrize(
    "argv",
    [("--help",), ("-h",), ("subscribe", "--help"), ("subscribe", "-h"), ("serve", "--help")],
)
def test_help_imports_neither_numba_nor_opencv(argv):
    code, loaded, text = _run(*argv)
    assert code == 0, text
    assert [m for m in HEAVY if m in loaded] == [], text
    assert "usage: fingermouse" in text


def test_top_level_help_lists_every_subcommand_without_importing_them():
    from fingermouse.cli import SUBCOMMANDS

    code, loaded, text = _run("--help")
    assert code == 0
    flat = " ".join(text.split())  # argparse wraps long help lines
    for name, (_, help_text) in SUBCOMMANDS.items():
        assert f"{name} {help_text}" in flat
    assert "services" not in loaded  # no subcommand module was imported


def test_subscribe_help_keeps_its_flags():
    code, _, text = _run("subscribe", "--help")
    assert code == 0
    for flag in ("ENDPOINT", "--topic", "--count", "--until-end", "--timeout",
                 "--server-key", "--client-secret"):  # fmt: skip
        assert flag in text


@pytest.mark.parametrize(("argv", "code"), [((), 2), (("nope",), 2), (("subscribe",), 2)])
def test_usage_errors_keep_exit_status_2(argv, code):
    got, loaded, text = _run(*argv)
    assert got == code, text
    assert [m for m in HEAVY if m in loaded] == [], text


def test_the_full_parser_still_knows_every_subcommand():
    import argparse

    from fingermouse.cli import SUBCOMMANDS, make_argument_parser

    parser = make_argument_parser()  # no argv: every subcommand with its arguments
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert list(sub.choices) == list(SUBCOMMANDS)
    for name, (module_name, _) in SUBCOMMANDS.items():
        module = sub.choices[name].get_default("_module")
        assert module.__name__ == module_name and hasattr(module, "run_cli")


def test_walker_help_is_cheap_too():
    code, loaded, text = _run("--help", package="walker")
    assert code == 0 and "usage: walker" in text
    assert [m for m in (*HEAVY, "services", "dask") if m in loaded] == [], text

"""``walker`` command line: one subcommand per feature.

Each subcommand lives in its own module, which provides
``add_cli_arguments(parser)`` and ``run_cli(args) -> int``; this file only
wires them together. Only the module of the subcommand being run is
imported (``walker --help`` imports none of them), and the service's
subcommands name ``services`` modules only here, inside functions (the
layer rule: ``walker`` itself never imports ``services``).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence
from typing import Any

# subcommand -> (module, one-line help); the module has add_cli_arguments / run_cli
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "synth": ("walker.synth", "render walking test videos with exact ground truth"),
    "capture": ("walker.capture", "capture a walker from a side-view video (writes DIR/meta.json)"),
    "eval": ("walker.evaluate", "evaluate the whole capture on the standard synthetic scenes"),
    "track-body": (
        "walker.body_tracking.track",
        "track the whole body by SV-MAP (quadrangle parts)",
    ),
    "service": ("services.walker_service", "run the walker capture as a service on the bus (Dask)"),
    "submit": ("services.walker_client", "queue capture jobs on the walker service"),
    "jobs": ("services.walker_client", "list the walker service's jobs and their states"),
}
#: subcommands whose module names its functions differently
_ENTRY: dict[str, tuple[str, str]] = {
    "submit": ("add_submit_arguments", "run_submit"),
    "jobs": ("add_jobs_arguments", "run_jobs"),
}


def _functions(name: str) -> tuple[Callable[[argparse.ArgumentParser], None], Callable[..., Any]]:
    """``(add_arguments, run)`` of a subcommand (imports its module)."""
    module = importlib.import_module(SUBCOMMANDS[name][0])
    add, run = _ENTRY.get(name, ("add_cli_arguments", "run_cli"))
    return getattr(module, add), getattr(module, run)


def _chosen(argv: Sequence[str]) -> str | None:
    for arg in argv:
        if arg in SUBCOMMANDS:
            return arg
        if not arg.startswith("-"):
            return None
    return None


def make_argument_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with ``argv``, only the chosen subcommand's module is
    imported (all of them without)."""
    chosen = _chosen(argv) if argv is not None else None
    parser = argparse.ArgumentParser(prog="walker", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (_module, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if argv is None or name == chosen:
            add, run = _functions(name)
            add(p)
            p.set_defaults(_run=run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args_list = sys.argv[1:] if argv is None else argv
    args = make_argument_parser(args_list).parse_args(args_list)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

"""``fingermouse`` command line: one subcommand per feature.

Each subcommand lives in its own module, which provides
``add_cli_arguments(parser)`` and ``run_cli(args) -> int``. This file only
wires them together, and cheaply: the table below names each subcommand's
module and one-line help, and only the module of the subcommand being run is
imported (``fingermouse --help`` imports none of them, so neither numba nor
OpenCV). The commands that run the service (``demo``, ``serve``,
``subscribe``, ``pointer``) are modules of ``services``, named here as
strings: the command line is the one place above both packages
(``docs/architecture.md``).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "synth": ("fingermouse.synth", "render test footage with exact ground truth"),
    "track": ("fingermouse.track", "track the index finger through a video file"),
    "eval": ("fingermouse.evaluate", "run every method on the standard generated scenes"),
    "bench": ("fingermouse.bench", "frames per second of the tracker"),
    "demo": ("services.demo", "generate a hand clip, track it and summarise (no camera)"),
    "serve": ("services.serve", "frame source + tracker worker publishing events over ZeroMQ"),
    "subscribe": ("services.subscribe", "print the events of a running serve, one JSON a line"),
    "pointer": ("services.pointer", "drive the desktop pointer (X11 or uinput) from the events"),
}


def _command_of(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` names: its first word that is not an option (the
    top-level parser has no option taking a value)."""
    return next((a for a in argv if not a.startswith("-")), None)


def make_argument_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with ``argv``, only the subcommand it names gets its
    arguments (and its module imported), without it every subcommand does.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments that will be parsed (without the program name).
    """
    wanted = None if argv is None else _command_of(argv)
    parser = argparse.ArgumentParser(prog="fingermouse", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if argv is None or name == wanted:
            module = importlib.import_module(module_name)
            module.add_cli_arguments(p)
            p.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = make_argument_parser(argv).parse_args(argv)
    try:
        return int(args._module.run_cli(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

"""``fingermouse`` command line: one subcommand per feature.

Each subcommand lives in its own module, which provides
``add_cli_arguments(parser)`` and ``run_cli(args) -> int``; this file only
wires them together so that importing the CLI stays cheap.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "synth": ("fingermouse.synth", "render test footage with exact ground truth"),
    "track": ("fingermouse.track", "track the index finger through a video file"),
    "eval": ("fingermouse.evaluate", "run every method on the standard generated scenes"),
    "bench": ("fingermouse.bench", "frames per second of the tracker"),
    "demo": ("fingermouse.demo", "generate a hand clip, track it and summarise (no camera)"),
    "serve": ("services.serve", "frame source + tracker worker publishing events over ZeroMQ"),
    "subscribe": ("fingermouse.subscribe", "print the events of a running serve, one JSON a line"),
    "pointer": ("services.pointer", "drive the desktop pointer (X11 or uinput) from the events"),
}


def make_argument_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fingermouse", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_cli_arguments(p)
        p.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = make_argument_parser().parse_args(argv)
    try:
        return int(args._module.run_cli(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

"""Argument types shared by the ``walker`` subcommands."""

from __future__ import annotations

import argparse
from collections.abc import Callable

__all__ = ["frame_size"]


def frame_size(min_width: int, min_height: int) -> Callable[[str], tuple[int, int]]:
    """An ``argparse`` type for a frame size ``WxH`` of at least ``min_width x min_height``.

    Examples
    --------
    >>> frame_size(64, 48)("320x240")
    (320, 240)
    """

    def parse(text: str) -> tuple[int, int]:
        try:
            w, h = (int(x) for x in text.lower().split("x"))
        except ValueError as exc:
            raise argparse.ArgumentTypeError(
                f"size must be WxH, e.g. 320x240, got {text!r}"
            ) from exc
        if w < min_width or h < min_height:
            raise argparse.ArgumentTypeError(f"size must be at least {min_width}x{min_height}")
        return w, h

    return parse

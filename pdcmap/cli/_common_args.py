"""Command-line options and argument types shared by several ``pdcmap`` commands."""

from __future__ import annotations

import argparse
from typing import Callable

from pdcmap.errors import ConfigError


def split_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> ``(640, 480)``; ValueError unless two integers joined by ``x``."""
    w, h = (int(v) for v in text.lower().split("x"))
    return w, h


def size_type(example: str, minimum: int) -> Callable[[str], tuple[int, int]]:
    """An argparse ``type`` reading an image size ``WxH`` (pixels, each side >= ``minimum``)."""

    def size(text: str) -> tuple[int, int]:
        try:
            w, h = split_size(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"size must look like {example}, got {text!r}") from None
        if w < minimum or h < minimum:
            raise argparse.ArgumentTypeError(f"size must be at least {minimum}x{minimum}, got {text!r}")
        return w, h

    return size


def check_at_least(value: int, option: str, minimum: int) -> None:
    """Raise :class:`~pdcmap.errors.ConfigError` if option ``option``'s ``value`` < ``minimum``."""
    if value < minimum:
        raise ConfigError(f"{option} must be at least {minimum}, got {value}")


def add_progress_option(parser: argparse.ArgumentParser) -> None:
    """``--no-progress``: hide the progress bar(s)."""
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def add_checkpoint_option(parser: argparse.ArgumentParser) -> None:
    """``--checkpoint PATH``: the network checkpoint (default None: the shipped model)."""
    parser.add_argument("--checkpoint", default=None, metavar="PATH",
                        help="network checkpoint (default: the shipped model pdcmap/models/default.pt)")

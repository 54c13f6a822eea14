"""The ``pdcmap`` command line: a thin layer over the library.

Each sub-command lives in its own module of this package, exposing
``add_parser(subparsers)`` (which registers the command and sets ``func``) and calls
into the library. Errors pdcmap raises on purpose are printed as one line, without a
traceback, and exit with status 2; so are the operating system's errors about a file
(missing, permission denied, ...), naming it. Warnings are printed as one line each
too. Before a command runs, the outputs it declared
(:func:`~pdcmap.cli._common_args.declare_outputs`) are checked, and folders it creates
for them are removed again if it fails leaving them empty. Options and set-up shared by
several commands live in the private helper modules (``_common_args``,
``_mapping_args``, ``_tables``), never in another command's module.

Unlike the library, the command modules import the library inside their ``run``
functions (and the helpers they call), not at the top: building the parser imports
every command module, and importing the whole library (torch, the numba kernels,
trimesh, ...) would make ``pdcmap --help`` take several seconds instead of half a
second.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import sys
import warnings

from pdcmap import __version__
from pdcmap.cli._common_args import guarded_outputs
from pdcmap.errors import PdcmapError

# Sub-command modules, in the order ``pdcmap --help`` lists them.
COMMANDS = [
    "synth",
    "info",
    "show",
    "make-dataset",
    "train",
    "train-residual",
    "train-bound",
    "train-range",
    "adapt",
    "export-onnx",
    "calibrate",
    "complete",
    "eval-completion",
    "ablation",
    "map",
    "evaluate",
    "discover",
    "evaluate-real",
    "view",
    "demo",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pdcmap",
        description="Occupancy mapping with probabilistic depth completion.",
    )
    parser.add_argument("--version", action="version", version=f"pdcmap {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        module = importlib.import_module(f"pdcmap.cli.{name.replace('-', '_')}")
        module.add_parser(sub)
    return parser


def os_error_message(exc: OSError) -> str | None:
    """``"PATH: permission denied"`` for an operating-system error about a file, or None
    for one that names no file (then it is a bug to show with its traceback)."""
    if exc.filename is None:
        return None
    problem = (exc.strerror or errno.errorcode.get(exc.errno or 0, "error")).lower()
    target = f" -> {exc.filename2}" if exc.filename2 is not None else ""
    return f"{exc.filename}{target}: {problem}"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    prefix = f"pdcmap {args.command}"

    def show_warning(message, category, filename, lineno, file=None, line=None) -> None:
        print(f"{prefix}: warning: {message}", file=sys.stderr)

    try:
        with warnings.catch_warnings():
            warnings.showwarning = show_warning
            # numba falls back to another threading layer by itself; the notice is not ours.
            warnings.filterwarnings("ignore", message="The TBB threading layer requires")
            with guarded_outputs(args):
                result = args.func(args)
    except PdcmapError as exc:
        print(f"{prefix}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        message = os_error_message(exc)
        if message is None:
            raise
        print(f"{prefix}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prefix}: interrupted", file=sys.stderr)
        return 130
    return int(result or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

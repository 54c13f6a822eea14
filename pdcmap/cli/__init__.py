"""The ``pdcmap`` command line: a thin layer over the library.

Each sub-command lives in its own module of this package, exposing
``add_parser(subparsers)`` (which registers the command and sets ``func``) and calls
into the library. Errors pdcmap raises on purpose are printed as one line, without a
traceback, and exit with status 2. Options and set-up shared by several commands live
in the private helper modules (``_common_args``, ``_mapping_args``, ``_tables``), never
in another command's module.

Unlike the library, the command modules import the library inside their ``run``
functions (and the helpers they call), not at the top: building the parser imports
every command module, and importing the whole library (torch, the numba kernels,
trimesh, ...) would make ``pdcmap --help`` take several seconds instead of half a
second.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from pdcmap import __version__
from pdcmap.errors import PdcmapError

# Sub-command modules, in the order ``pdcmap --help`` lists them.
COMMANDS = [
    "synth",
    "info",
    "show",
    "make-dataset",
    "train",
    "export-onnx",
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


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    try:
        result = args.func(args)
    except PdcmapError as exc:
        print(f"pdcmap {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except FileNotFoundError as exc:
        print(f"pdcmap {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"pdcmap {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(result or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

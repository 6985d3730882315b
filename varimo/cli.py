"""The ``varimo`` command.

Each subcommand lives in its own module in ``varimo/commands/`` and defines
``register(subparsers)`` (adds its parser and sets ``func``). Errors varimo raises for user input
are printed as one message, never as a traceback (``--debug`` shows the traceback).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from . import __version__


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="varimo",
        description="Endless natural variants of a motion-capture action "
        "(SLFM motion variation synthesis, Zhou et al. 2014).",
    )
    parser.add_argument("--version", action="version", version=f"varimo {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    from . import commands

    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("varimo: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # the CLI boundary: one clear line, never a bare traceback
        if args.debug:
            raise
        from varimo.runtime.errors import VarimoError

        if isinstance(exc, (VarimoError, OSError)):
            print(f"varimo {args.command}: error: {exc}", file=sys.stderr)
            return 2
        if isinstance(exc, ImportError):
            print(f"varimo {args.command}: error: {exc}. Install the extra it needs, "
                  "for example `pip install varimo[all]`.", file=sys.stderr)
            return 2
        print(f"varimo {args.command}: internal error: {type(exc).__name__}: {exc} "
              "(run with --debug for the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

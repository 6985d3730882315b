"""The ``varimo`` command.

Each subcommand lives in its own module in ``varimo/commands/`` and defines
``register(subparsers)`` (adds its parser and sets ``func``). Errors varimo raises for user input
are printed as one message, never as a traceback (``--debug`` shows the traceback).
"""

from __future__ import annotations

import argparse
import difflib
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


def _subparser(parser: argparse.ArgumentParser, name: str | None) -> argparse.ArgumentParser:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) and name in action.choices:
            return action.choices[name]
    return parser


def _unknown(parser: argparse.ArgumentParser, command: str | None, extras: list[str]) -> None:
    """Reject unknown arguments with the subcommand's usage and the closest flag (exits 2)."""
    sub = _subparser(parser, command)
    flags = [o for a in sub._actions for o in a.option_strings if o.startswith("--")]
    hints = []
    for extra in extras:
        close = difflib.get_close_matches(extra.split("=")[0], flags, n=1, cutoff=0.6)
        if close:
            hints.append(f"{extra}: did you mean {close[0]}?")
    sub.error(f"unrecognized arguments: {' '.join(extras)}"
              + (f" ({'; '.join(hints)})" if hints else ""))


def _os_message(exc: OSError) -> str:
    # "[Errno 30] Read-only file system: 'x'" reads as a crash; say what and where instead
    if exc.strerror and exc.filename:
        return f"{exc.filename}: {exc.strerror.lower()}"
    return str(exc)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    # --debug is accepted anywhere before a lone "--", not only before the subcommand
    cut = argv.index("--") if "--" in argv else len(argv)
    debug = "--debug" in argv[:cut]
    argv = [a for i, a in enumerate(argv) if not (i < cut and a == "--debug")]
    args, extras = parser.parse_known_args(argv)
    args.debug = debug
    if extras:
        _unknown(parser, getattr(args, "command", None), extras)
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

        if isinstance(exc, VarimoError):
            print(f"varimo {args.command}: error: {exc}", file=sys.stderr)
            return 2
        if isinstance(exc, OSError):
            print(f"varimo {args.command}: error: {_os_message(exc)}", file=sys.stderr)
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

"""The ``tbtss`` command line.

Each command lives in a module of :mod:`service.commands` that defines ``add_commands(subparsers)``;
adding a command is one line in :data:`COMMAND_MODULES`. A command's handler returns the exit code
or raises :class:`~service.commands.CommandError`; errors become one-line messages, never
tracebacks (``TBTSS_DEBUG=1`` shows them).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# Nothing heavy is imported at module level: a spawned Dask worker re-imports the main module (this
# one, or the ``tbtss`` script that imports it) before its environment is in place.

#: The command modules, in the order ``tbtss --help`` lists them.
COMMAND_MODULES = (
    "service.commands.examples",
    "service.commands.validate",
    "service.commands.run",
    "service.commands.bench",
)


def build_parser() -> argparse.ArgumentParser:
    from tbtss_core import __version__

    parser = argparse.ArgumentParser(
        prog="tbtss", description="Probabilistic dynamics of a high-speed train on ballasted track-subgrade.")
    parser.add_argument("--version", action="version", version=f"tbtss {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).add_commands(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    from service.commands import EXIT_ERROR, EXIT_INTERRUPTED, CommandError
    from workers.study_spec import SpecError

    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(args.handler(args) or 0)
    except CommandError as error:
        print(f"tbtss {args.command}: {error}", file=sys.stderr)
        return error.exit_code
    except SpecError as error:
        print(f"tbtss {args.command}: the spec is not valid:", file=sys.stderr)
        for problem in error.problems:
            print(f"  {problem}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"tbtss {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as error:  # noqa: BLE001 - the CLI's promise: a message, not a traceback
        if os.environ.get("TBTSS_DEBUG"):
            raise
        print(f"tbtss {args.command}: {type(error).__name__}: {error}", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())

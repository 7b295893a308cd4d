"""Commands of the ``tbtss`` CLI, one module each (see ``service.cli.COMMAND_MODULES``).

A command module defines ``add_commands(subparsers)``, which adds its sub-parser(s) and sets
``handler`` to a function ``(args) -> exit code``. Shared options are added with the helpers here so
that every command spells them the same way.
"""

from __future__ import annotations

import argparse
import os

#: Exit codes: 0 success; 1 invalid spec, failed or cancelled study; 2 usage (argparse);
#: 3 any other error (cluster, store); 4 no such study or example; 130 interrupted.
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_ERROR, EXIT_NOT_FOUND, EXIT_INTERRUPTED = 0, 1, 2, 3, 4, 130


class CommandError(Exception):
    """A failure the CLI reports as one line with an exit code."""

    def __init__(self, message: str, exit_code: int = EXIT_ERROR):
        super().__init__(message)
        self.exit_code = exit_code


def default_store() -> str:
    """``TBTSS_STORE`` or ``./tbtss-studies``."""
    return os.environ.get("TBTSS_STORE") or "tbtss-studies"


def add_store_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--store", metavar="DIR|URL", default=None,
                        help="folder of the studies, or an fsspec URL of an object store (s3://bucket/prefix; "
                             "credentials from the environment, e.g. AWS_PROFILE) (default: $TBTSS_STORE or "
                             "./tbtss-studies)")


def add_scheduler_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scheduler", metavar="ADDR", default=None,
                        help="address of a running Dask scheduler (default: $TBTSS_SCHEDULER, else a local "
                             "cluster started for this command)")

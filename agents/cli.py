"""The ``scara-pdm`` command line: one sub-command per job.

Each module in :data:`COMMAND_MODULES` exposes ``register(subparsers)``, which adds its
sub-commands with ``parser.set_defaults(func=handler)``; a handler takes the parsed
``argparse.Namespace`` and returns an exit code. Modules import their heavy dependencies
inside the handlers so that ``scara-pdm --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

COMMAND_MODULES: tuple[str, ...] = (
    "predictors.cli",
    "agents.commands",
    "agents.record_cli",
)


def build_parser() -> argparse.ArgumentParser:
    """The parser with every registered sub-command."""
    parser = argparse.ArgumentParser(
        prog="scara-pdm",
        description="Current-based predictive maintenance of a simulated SCARA robot.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


#: The exit code of a command stopped by Ctrl-C (128 + SIGINT, as a shell reports it).
EXIT_INTERRUPTED = 130


def _ignore_unraisable(_unraisable: object) -> None:
    """After Ctrl-C, objects the interrupt left half-built (a JIT compiler's handles, say) can
    fail in their finalizers at shutdown, which Python would print as "Exception ignored"
    tracebacks under the one-line message."""


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``scara-pdm`` console script: bad input (a ``ValueError``) or a
    file that cannot be read or written (an ``OSError``, which names it) ends in one line on
    stderr and exit code 2; Ctrl-C in one line and exit code 130 (commands with more to say,
    ``train`` and ``record``, say it themselves)."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, OSError) as err:
        print(f"scara-pdm {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"scara-pdm {args.command}: interrupted", file=sys.stderr)
        sys.unraisablehook = _ignore_unraisable
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())

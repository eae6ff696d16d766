"""The ``scara-pdm`` command line: one sub-command per job.

Each module in :data:`COMMAND_MODULES` exposes ``register(subparsers)``, which adds its
sub-commands with ``parser.set_defaults(func=handler)``; a handler takes the parsed
``argparse.Namespace`` and returns an exit code. Modules import their heavy dependencies
inside the handlers so that ``scara-pdm --help`` stays fast.
"""

from __future__ import annotations

import _thread
import argparse
import importlib
import sys
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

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


#: How long after a dropped Ctrl-C it is raised again [s]: the callback that dropped it has
#: returned by then.
_REINTERRUPT_DELAY_S = 0.05


@contextmanager
def ctrl_c_not_swallowed() -> Iterator[None]:
    """Ctrl-C raised again where Python would drop it. A ``KeyboardInterrupt`` that arrives
    while a ctypes callback runs (Numba's JIT cache calls back into llvmlite through one the
    first time a compiled loop runs in a process) or a finalizer runs is printed as "Exception
    ignored" and lost, and the command would go on. In the block such a one is passed to the
    main thread again (``_thread.interrupt_main``) from a timer thread a moment later, so that
    it is raised once the main thread runs Python code of its own again, not in this hook or
    the callback (where it would be dropped once more: then the hook runs again)."""
    previous = sys.unraisablehook

    def hook(unraisable: Any) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            timer = threading.Timer(_REINTERRUPT_DELAY_S, _thread.interrupt_main)
            timer.daemon = True
            timer.start()
        else:
            previous(unraisable)

    sys.unraisablehook = hook
    try:
        yield
    finally:
        if sys.unraisablehook is hook:
            sys.unraisablehook = previous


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
        with ctrl_c_not_swallowed():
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

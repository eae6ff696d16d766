"""``scara-pdm dataset``: record or convert a labelled current data set."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``dataset`` to ``scara-pdm``."""

"""Sub-commands of the agents: ``demo`` (and, as they land, train, evaluate, record, replay)."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the agents' sub-commands to ``scara-pdm``."""

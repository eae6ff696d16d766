"""``scara-pdm tune`` and ``scara-pdm study``: Bayesian optimisation and the study's comparison."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``tune`` and ``study`` to ``scara-pdm``."""

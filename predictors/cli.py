"""Sub-commands of the predictors: ``dataset`` (data side), ``tune`` and ``study`` (model side)."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the predictors' sub-commands to ``scara-pdm``."""
    from predictors import dataset_cli, model_cli

    dataset_cli.register(subparsers)
    model_cli.register(subparsers)

"""The repository's scripts (``benchmarks/``, ``studies/``, ``examples/``) imported as
modules, so that tests can call their functions."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

REPO_ROOT = Path(__file__).resolve().parents[1]


def load_script(path: str | Path) -> ModuleType:
    """The script at ``path`` (relative to the repository root, or absolute) as a module named
    by its file's stem; it is registered in ``sys.modules``, where its dataclasses look up
    their module."""
    path = Path(path) if Path(path).is_absolute() else REPO_ROOT / path
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module

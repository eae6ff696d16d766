"""The Rerun SDK, imported on first use: it is an optional extra (``scara-pdm[rerun]``)."""

from __future__ import annotations

from typing import Any


def import_rerun() -> tuple[Any, Any]:
    """``rerun`` and ``rerun.blueprint``; raises ImportError saying how to install them."""
    try:
        import rerun as rr
        import rerun.blueprint as rrb
    except ImportError as err:
        raise ImportError(
            "recording needs the Rerun SDK: pip install 'scara-pdm[rerun]' (rerun-sdk 0.41)"
        ) from err
    return rr, rrb

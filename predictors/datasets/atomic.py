"""Atomic file writes: nothing half-written is ever left at the destination.

:func:`check_output_path` refuses, with one line naming the path, a destination that cannot
take a file (an empty name, a folder, a parent that is a file or cannot be made), so that a
command can check its output before long work and the writer fails cleanly, never mid-rename.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO


def check_output_path(path: str | os.PathLike) -> Path:
    """``path`` as a Path after checking a file can be written there: it names a file (not
    empty, not a folder), and its nearest existing parent is a folder this process may write
    in. Creates nothing; raises ValueError naming the path otherwise."""
    try:
        text = os.fspath(path)
    except TypeError:
        raise ValueError(
            f"output path must be a file path (str or os.PathLike), got {type(path).__name__}"
        ) from None
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"output path must name a file, got {text!r}")
    out = Path(text)
    if text.endswith(("/", os.sep)) or out.name in ("", ".", ".."):
        raise ValueError(f"output path must name a file, not a folder: {text!r}")
    if out.is_dir():
        raise ValueError(f"output path {text!r} is a folder; give a file name inside it")
    parent = out.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"output path {text!r}: {str(parent)!r} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"output path {text!r}: the folder {str(parent)!r} is not writable")
    return out


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike) -> Iterator[BinaryIO]:
    """Open a temporary file next to ``path`` for writing bytes; rename it onto ``path`` on success.

    The parent folder is created if needed. A destination that cannot take a file raises
    ValueError naming it (:func:`check_output_path`) before anything is written. On any
    exception the temporary file is removed and ``path`` is left as it was.
    """
    path = check_output_path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as err:
        raise ValueError(f"cannot write {str(path)!r}: {err.strerror or err}") from err
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise

"""Where a recording goes: a ``.rrd`` file, written under a name that says it is partial, or a viewer.

A recording to ``FILE.rrd`` is written to ``FILE.partial.rrd`` in the same folder (Rerun's
file sink writes straight to the path it is given) and renamed onto ``FILE.rrd`` only when
it is closed cleanly, so an existing complete recording is never replaced by a partial one.
An interrupted recording keeps its ``.partial.rrd`` name; so does one whose process was
killed outright (``kill -9``), where no clean-up can run. A later recording to the same
``FILE.rrd`` replaces a leftover ``FILE.partial.rrd``.
"""

from __future__ import annotations

import errno
import os
import socket
import urllib.parse
from pathlib import Path

DEFAULT_VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"
VIEWER_URL_SCHEMES = ("rerun", "rerun+http", "rerun+https")
DEFAULT_VIEWER_PORT = 9876
VIEWER_CONNECT_TIMEOUT_S = 1.0
RRD_SUFFIX = ".rrd"
PARTIAL_SUFFIX = ".partial.rrd"


def partial_path(path: str | os.PathLike) -> Path:
    """The name a recording to ``path`` (``FILE.rrd``) has until it is complete: ``FILE.partial.rrd``."""
    out = Path(path)
    return out.with_name(out.name.removesuffix(RRD_SUFFIX) + PARTIAL_SUFFIX)


class OutputFile:
    """A ``.rrd`` destination: checked writable now, written as :attr:`partial`, renamed on completion.

    Raises ValueError if ``path`` does not name a ``.rrd`` file in a folder that can be written to.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        out = Path(path)
        if out.suffix != RRD_SUFFIX:
            raise ValueError(f"path must name a .rrd file, got {str(out)!r}")
        if out.is_dir():
            raise ValueError(f"path must name a .rrd file, not a folder: {str(out)!r}")
        self.path = out
        self.partial = partial_path(out)
        self.started = False  # True once a sink writes to the partial file
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            self._created = self._probe()
        except (FileExistsError, NotADirectoryError) as err:
            raise ValueError(
                f"path {str(out)!r} is not writable (a part of its folder is a file): choose a .rrd file in a folder you can write to"
            ) from err
        except OSError as err:
            raise ValueError(
                f"path {str(out)!r} is not writable ({err.strerror or err}): choose a .rrd file in a folder you can write to"
            ) from err

    def _probe(self) -> bool:
        """Open the partial file for writing (a leftover one is kept as it is); True if created here."""
        try:
            fd = os.open(self.partial, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            created = True
        except FileExistsError:
            if self.partial.is_dir():
                raise IsADirectoryError(
                    errno.EISDIR, f"{str(self.partial)!r} is a folder"
                ) from None
            fd = os.open(self.partial, os.O_WRONLY)
            created = False
        os.close(fd)
        return created

    def complete(self) -> None:
        """Rename the finished recording onto :attr:`path` (replacing what was there)."""
        os.replace(self.partial, self.path)

    def abandon(self) -> None:
        """Nothing was recorded: remove the partial file if it was made here. Once written, it stays."""
        if not self.started and self._created:
            self.partial.unlink(missing_ok=True)
            self._created = False


def check_viewer_url(url: str) -> str:
    """``url`` if it names a Rerun viewer that accepts connections; raises ValueError otherwise."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme not in VIEWER_URL_SCHEMES or parts.path != "/proxy" or not parts.hostname:
        raise ValueError(
            f"connect must be a Rerun viewer URL with scheme {VIEWER_URL_SCHEMES} and path /proxy "
            f"(e.g. {DEFAULT_VIEWER_URL!r}), got {url!r}"
        )
    port = parts.port or DEFAULT_VIEWER_PORT
    try:
        socket.create_connection((parts.hostname, port), timeout=VIEWER_CONNECT_TIMEOUT_S).close()
    except OSError as err:
        raise ValueError(
            f"connect: no Rerun viewer accepts connections at {url!r} ({err.strerror or err}); start one with `rerun`"
        ) from err
    return url

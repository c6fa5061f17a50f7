"""Atomic file writes: a hidden temporary name beside the destination, then a rename.

A reader never sees half a file. The temporary file is created like any
other file (its mode follows the umask, so a part file or G-code written
for another account, a DNC server say, is readable by it), and its name is
unique per process and thread.
"""

from __future__ import annotations

import contextlib
import os
import threading
from pathlib import Path


def temp_beside(path: Path) -> Path:
    """A hidden temporary name in ``path``'s folder, unique to this process and thread."""
    return path.parent / f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp"


def write_atomic(path: str | Path, data: bytes | str) -> Path:
    """Write bytes (or ASCII text with LF line ends) to ``path`` atomically; return the path."""
    path = Path(path)
    tmp = temp_beside(path)
    try:
        if isinstance(data, str):
            with open(tmp, "w", encoding="ascii", newline="\n") as fh:
                fh.write(data)
        else:
            with open(tmp, "wb") as fh:
                fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return path

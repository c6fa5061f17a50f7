"""One ``tpath run`` per output folder, enforced with ``flock``.

The lock is ``OUT/.tpath.lock``: an exclusive, non-blocking
``fcntl.flock`` held for the whole run, and a line of text naming the holder
(pid, host, start time) for the message a second run gets. The kernel drops
an ``flock`` when its process dies, ``kill -9`` included, so a lock left by a
killed run never blocks the next one; the file itself stays and is reused.
The file descriptor is close-on-exec, so worker processes never inherit it.

``flock`` is advisory and per host: two runs on different hosts writing the
same folder over NFS are not guarded (NFSv4 emulates ``flock`` with POSIX
locks, which works for most servers, but nothing here relies on it).
"""

from __future__ import annotations

import datetime as _dt
import fcntl
import logging
import os
import socket
from pathlib import Path

from .errors import LockError

log = logging.getLogger(__name__)

LOCK_NAME = ".tpath.lock"


class RunLock:
    """Exclusive lock on an output folder; use as a context manager.

    Parameters
    ----------
    out : Path
        The output folder (created if missing).

    Raises
    ------
    LockError
        On :meth:`acquire` when another process holds the folder; the
        message names the holder's pid, host and start time.
    """

    def __init__(self, out: Path | str):
        self.out = Path(out)
        self.path = self.out / LOCK_NAME
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> RunLock:
        if self._fd is not None:
            return self
        self.out.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise LockError(f"{self.out} is in use by tpath run {holder}; wait for it to finish") from None
        except OSError as exc:
            os.close(fd)
            raise LockError(f"{self.path}: cannot lock ({exc.strerror})") from None
        started = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
        text = f"pid {os.getpid()} on {socket.gethostname()} since {started}\n"
        os.ftruncate(fd, 0)
        os.pwrite(fd, text.encode(), 0)
        self._fd = fd
        log.debug("locked %s (%s)", self.path, text.strip())
        return self

    def release(self) -> None:
        """Drop the lock (the file stays; its text is cleared)."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            os.ftruncate(fd, 0)
        except OSError:
            pass
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def _read_holder(fd: int) -> str:
    try:
        text = os.pread(fd, 512, 0).decode("utf-8", "replace").strip()
    except OSError:
        text = ""
    # the holder writes its line right after locking: an empty file means it
    # is between those two steps
    return text or "(holder starting up)"

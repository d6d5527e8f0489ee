"""One writer per sweep folder: `DIR/sweep.lock`, holding its owner's pid, host and start.

The exclusion itself is an exclusive `flock` on the lock file: the kernel releases it when
its owner ends in any way (exit, Ctrl-C, SIGTERM, SIGKILL), so a lock left by a dead
process is stale by construction and two processes can never both decide that it is (no
race between "is the pid alive?" and "remove the file"). The pid and host in the file are
what the refusal names, and what a take-over of a stale lock reports. (POSIX only; over NFS
the lock holds across hosts where the server supports locking.)
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ..errors import DiskFullError, VfError
from ..io import DISK_FULL, disk_full_message

LOCK_FILE = "sweep.lock"


class LockError(VfError, RuntimeError):
    """A sweep folder locked by a running process."""


def locked(out: str | Path, holder: str) -> LockError:
    """The refusal of a folder whose lock `holder` (described) holds."""
    return LockError(f"{out}: a sweep runs there ({holder}, lock {Path(out) / LOCK_FILE}); "
                     f"wait for it to end or stop it")


def _owner() -> dict:
    return {"pid": os.getpid(), "host": socket.gethostname(),
            "since": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def _read(fd: int) -> dict | None:
    os.lseek(fd, 0, os.SEEK_SET)
    raw = os.read(fd, 4096)
    try:
        doc = json.loads(raw)
        return doc if isinstance(doc, dict) else None
    except ValueError:
        return None


def describe(owner: dict | None) -> str:
    if owner is None:
        return "a process that has not written its name yet"
    return f"pid {owner.get('pid')} on {owner.get('host')} since {owner.get('since')}"


def _pid_alive(pid: object) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


@contextmanager
def folder_lock(out: str | Path) -> Iterator[str | None]:
    """Hold the lock of sweep folder `out` (which must exist) for the `with` block.

    Yields None, or a note naming the owner of a stale lock taken over. A lock held by a
    running process raises LockError naming its pid and host. The file is removed on exit.
    """
    path = Path(out) / LOCK_FILE
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise LockError(f"{path}: cannot open the lock file ({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read(fd)
            os.close(fd)
            raise locked(out, describe(holder)) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # locked a file its releasing owner just removed: take the new one
    try:
        previous = _read(fd)
        note = None
        if previous is not None:
            dead = (previous.get("host") == socket.gethostname()
                    and not _pid_alive(previous.get("pid")))
            gone = "no longer running" if dead else "no longer holding it"
            note = f"took over the stale lock of {describe(previous)} ({gone})"
        try:
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
            os.write(fd, (json.dumps(_owner()) + "\n").encode())
            os.fsync(fd)
        except OSError as exc:
            if exc.errno in DISK_FULL:
                raise DiskFullError(disk_full_message(path)) from None
            raise
        yield note
    finally:
        # Unlink while still holding the lock, so that no one else can hold this inode.
        try:
            path.unlink()
        except FileNotFoundError:
            pass
        os.close(fd)


def lock_holder(out: str | Path) -> str | None:
    """The owner of a live lock on `out` (described), None if no running process holds it."""
    path = Path(out) / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise LockError(f"{path}: cannot open the lock file ({exc.strerror})") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return describe(_read(fd))
    else:
        return None
    finally:
        os.close(fd)

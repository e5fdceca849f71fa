"""An exclusive lock on a directory, held by one process for a whole job.

``DirectoryLock(directory).acquire()`` takes ``fcntl.flock(LOCK_EX | LOCK_NB)`` on
``directory/.lock`` and writes the holder (host, pid, start time, command) into it. The kernel
releases a ``flock`` when its process dies, however it dies (``kill -9`` included), so a stale
lock cannot block anyone: the next ``acquire`` simply succeeds and overwrites the holder line.
A second process gets ``LockHeld`` naming the holder.

Network file systems: Linux implements ``flock`` on NFS (v3 with lockd, v4) as a POSIX byte-range
lock the server arbitrates, so it holds across nodes; Lustre does so when mounted with
``-o flock`` (``localflock`` only locks within one node). Where the file system refuses locks
(``ENOLCK``, ``EOPNOTSUPP``), the lock falls back to the holder line alone, created with
``O_EXCL``: a line naming this host and a dead pid is stale and taken over; a line from another
host is trusted (remove ``.lock`` by hand if that host is gone). docs/clusters.md says the same.
``.lock`` is opened without following a symbolic link (``store.atomic.open_no_follow``): a
planted link is refused, its target never truncated.
"""
import datetime
import errno
import fcntl
import os
import socket
import sys

from .atomic import open_no_follow

LOCK_NAME = ".lock"


class LockHeld(RuntimeError):
    """Another live process holds the directory."""


def _holder_line() -> str:
    started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    command = " ".join(["filsed_mpi"] + sys.argv[1:])
    return f"host={socket.gethostname()} pid={os.getpid()} since={started} command={command}\n"


def _parse(line: str) -> dict:
    fields = {}
    for word in line.split():
        key, _, value = word.partition("=")
        if key in ("host", "pid", "since") and value:
            fields[key] = value
    return fields


def _read_holder(path: str) -> dict:
    with os.fdopen(open_no_follow(path), encoding="utf-8", errors="replace") as handle:
        return _parse(handle.readline())


def _describe(path: str) -> str:
    try:
        fields = _read_holder(path)
    except (OSError, ValueError):
        fields = {}
    if not fields:
        return f"another process (lock {path})"
    return (f"pid {fields.get('pid', '?')} on host {fields.get('host', '?')} since "
            f"{fields.get('since', '?')} (lock {path})")


class DirectoryLock:
    """``with DirectoryLock(directory):`` holds ``directory/.lock`` exclusively."""

    def __init__(self, directory: str):
        self.directory = str(directory)
        self.path = os.path.join(self.directory, LOCK_NAME)
        self._descriptor = None
        self._pid_file = False

    def acquire(self) -> "DirectoryLock":
        """Take the lock or raise ``LockHeld`` naming the holder (host, pid, since)."""
        descriptor = open_no_follow(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(descriptor)
            raise LockHeld(f"{self.directory} is in use by {_describe(self.path)}") from None
        except OSError as error:
            os.close(descriptor)
            if error.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS):
                raise
            return self._acquire_pid_file()
        os.ftruncate(descriptor, 0)
        os.write(descriptor, _holder_line().encode())
        os.fsync(descriptor)
        self._descriptor = descriptor
        return self

    def _acquire_pid_file(self) -> "DirectoryLock":
        """No ``flock`` here: the holder line alone, stale when its pid is gone on this host."""
        fields = {}
        try:
            fields = _read_holder(self.path)
        except OSError:
            pass
        if fields.get("pid"):
            alive = fields.get("host") != socket.gethostname() or _alive(int(fields["pid"]))
            if alive and int(fields["pid"]) != os.getpid():
                raise LockHeld(f"{self.directory} is in use by {_describe(self.path)}")
        with os.fdopen(open_no_follow(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC),
                       "w") as handle:
            handle.write(_holder_line())
        self._pid_file = True
        return self

    def release(self) -> None:
        if self._descriptor is not None:
            os.ftruncate(self._descriptor, 0)  # an empty lock file names nobody
            fcntl.flock(self._descriptor, fcntl.LOCK_UN)
            os.close(self._descriptor)
            self._descriptor = None
        if self._pid_file:
            try:
                os.remove(self.path)
            except OSError:
                pass
            self._pid_file = False

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True

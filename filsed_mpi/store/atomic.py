"""The one atomic writer of the package: every file it writes appears whole or not at all.

``atomic_write(path, write)`` calls ``write(temporary_path)`` on a temporary name in the target's
own directory, fsyncs the file, renames it over ``path`` and fsyncs the directory (a rename is
durable only once its directory entry is on disk). A crash at any point leaves either the old
file or the new one under ``path``, never a part; the temporary file is removed on failure.
``keep_previous`` renames an existing ``path`` to that name first (GROMACS' ``_prev``
checkpoint rotation: at every instant one complete file exists under one of the two names).

Temporary names are ``.NAME.tmpPID``: ``SweepDirectory.clean`` removes those a killed run left.
"""
import os


def temporary_path(path: str) -> str:
    """Where ``atomic_write`` writes ``path`` before the rename."""
    directory = os.path.dirname(os.path.abspath(path))
    return os.path.join(directory, f".{os.path.basename(path)}.tmp{os.getpid()}")


def is_temporary(filename: str) -> bool:
    """True for a name ``temporary_path`` makes (any process id)."""
    if not filename.startswith("."):
        return False
    stem, _, pid = filename.rpartition(".tmp")
    return bool(stem) and pid.isdigit()


def atomic_write(path: str, write, keep_previous: str | None = None) -> None:
    """Write ``path`` through ``write(temporary)``, then fsync, rename and fsync the directory.

    Parameters
    ----------
    path : str
        The final name. Its directory is created if missing.
    write : callable
        ``write(temporary_path)`` creates the whole file at that path and closes it.
    keep_previous : str, optional
        If given and ``path`` exists, it is renamed to this name before the new file takes its
        place.
    """
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    temporary = temporary_path(path)
    try:
        write(temporary)
        with open(temporary, "rb+") as handle:
            os.fsync(handle.fileno())
        if keep_previous is not None and os.path.exists(path):
            os.replace(path, keep_previous)
        os.replace(temporary, path)
        fsync_directory(directory)
    finally:
        if os.path.exists(temporary):
            os.remove(temporary)


def write_text(path: str, text: str) -> None:
    """``text`` to ``path`` atomically (UTF-8, newlines as given)."""
    def write(temporary):
        with open(temporary, "w", newline="", encoding="utf-8") as handle:
            handle.write(text)

    atomic_write(path, write)


def write_hdf5(path: str, fill, keep_previous: str | None = None) -> None:
    """An HDF5 file at ``path`` atomically: ``fill(h5file)`` writes its content."""
    import h5py

    def write(temporary):
        with h5py.File(temporary, "w") as h5:
            fill(h5)
            h5.flush()

    atomic_write(path, write, keep_previous=keep_previous)


def fsync_directory(directory: str) -> None:
    """Make renames in ``directory`` durable (their directory entry is on disk only then)."""
    try:
        descriptor = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass
    finally:
        os.close(descriptor)

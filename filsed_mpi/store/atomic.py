"""The one atomic writer of the package: every file it writes appears whole or not at all.

``atomic_write(path, write)`` calls ``write(temporary_path)`` on a temporary name in the target's
own directory, fsyncs the file, renames it over ``path`` and fsyncs the directory (a rename is
durable only once its directory entry is on disk). A crash at any point leaves either the old
file or the new one under ``path``, never a part; the temporary file is removed on failure.
``keep_previous`` renames an existing ``path`` to that name first (GROMACS' ``_prev``
checkpoint rotation: at every instant one complete file exists under one of the two names).

Temporary names are ``.NAME.tmpPID``: ``SweepDirectory.clean`` removes those a killed run left.
A symbolic link is written through (the file it points to is replaced, the link stays); an
existing directory, device, FIFO or socket is never replaced (``OutputPathError``).
``check_output_file`` says so before any work, with the reason in one line.
"""
import errno
import io
import os
import stat


class OutputPathError(ValueError):
    """An output path that cannot or must not be written; the message says why, in one line."""


def check_output_file(path: str, create_parents: bool = True) -> str:
    """The real path a file will be written to, or ``OutputPathError`` (checked before work).

    Refused: an empty name, an existing directory or special file, a parent that is no
    directory or is not writable, and, unless ``create_parents``, a missing parent (a user's
    ``--out`` with a typo in its directory must not create that directory).
    """
    if not path:
        raise OutputPathError("must name a file (got an empty path)")
    real = os.path.realpath(path)
    if os.path.exists(real):
        mode = os.stat(real).st_mode
        if stat.S_ISDIR(mode):
            raise OutputPathError(f"{path} is a directory: name a file")
        if not stat.S_ISREG(mode):
            raise OutputPathError(f"{path} exists and is not a regular file (a device, FIFO or "
                                  f"socket): refusing to replace it")
    parent = os.path.dirname(real)
    if not create_parents and not os.path.exists(parent):
        raise OutputPathError(f"{path}: directory {parent} does not exist")
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        raise OutputPathError(f"{path}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputPathError(f"{path}: directory {parent} is not writable")
    return real


def file_kind(mode: int) -> str:
    """What a file of this ``st_mode`` is, in words ("a directory", "a FIFO" ...)."""
    for test, word in ((stat.S_ISDIR, "a directory"), (stat.S_ISREG, "a regular file"),
                       (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISLNK, "a symbolic link")):
        if test(mode):
            return word
    return "a special file"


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
    path = check_output_file(path)  # through symbolic links; never over a special file
    directory = os.path.dirname(path)
    os.makedirs(directory, exist_ok=True)
    temporary = temporary_path(path)
    try:
        try:
            write(temporary)
        except OSError as error:  # name the file the user knows, not the temporary one
            raise OSError(error.errno, error.strerror, path) from None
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


def write_bytes(path: str, data: bytes, keep_previous: str | None = None) -> None:
    """``data`` to ``path`` atomically."""
    def write(temporary):
        with open(temporary, "wb") as handle:
            handle.write(data)

    atomic_write(path, write, keep_previous=keep_previous)


def atomic_savefig(fig, path: str, **options) -> None:
    """``fig.savefig`` to ``path`` through ``atomic_write``: drawn under the temporary name
    beside it, renamed once whole (a figure that fails, or a process killed while drawing,
    leaves no part of it under ``path``). ``options`` go to ``savefig``; give ``format`` (the
    temporary name's suffix does not say it)."""
    if "format" not in options:
        options["format"] = os.path.splitext(str(path))[1].lstrip(".") or "png"
    atomic_write(str(path), lambda temporary: fig.savefig(temporary, **options))


def hdf5_image(fill, libver=None) -> bytes:
    """The bytes of an HDF5 file that ``fill(h5file)`` writes, built in memory (``libver``:
    h5py's bounds of the file format, default the earliest)."""
    import h5py

    buffer = io.BytesIO()
    with h5py.File(buffer, "w", libver=libver) as h5:
        fill(h5)
    return buffer.getvalue()


def write_hdf5(path: str, fill, keep_previous: str | None = None) -> bytes:
    """An HDF5 file at ``path`` atomically: ``fill(h5file)`` writes its content; returns the
    file's bytes (for a checksum).

    The file is built in memory and written with plain ``write`` calls: a full disk then
    raises one clean ``OSError`` (ENOSPC) instead of the HDF5 library's cascade of errors on a
    half-written file, which can end the process with a segmentation fault at exit.
    """
    image = hdf5_image(fill)
    write_bytes(path, image, keep_previous=keep_previous)
    return image


def describe_os_error(error: OSError) -> str:
    """One line for an ``OSError``: the path, what went wrong, and what it means here."""
    number = error.errno
    text = str(error)
    if number is None and ("errno = 28" in text or "No space left on device" in text):
        number = errno.ENOSPC  # h5py reports the C library's errno only in its message
    where = error.filename or ""
    if number in (errno.ENOSPC, errno.EDQUOT):
        what = "no space left on the device (disk full or quota exceeded)"
    elif number in (errno.EACCES, errno.EPERM, errno.EROFS):
        what = "permission denied (read-only file system or directory)"
    elif number == errno.ENOENT:
        what = "no such file or directory"
    elif number == errno.EISDIR:
        what = "is a directory"
    elif number == errno.ENOTDIR:
        what = "a component of the path is not a directory"
    else:
        what = error.strerror or text.splitlines()[0]
    code = f" [{errno.errorcode[number]}]" if number in errno.errorcode else ""
    return f"{where + ': ' if where else ''}{what}{code}"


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

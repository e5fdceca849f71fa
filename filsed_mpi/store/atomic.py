"""The one atomic writer of the package: every file it writes appears whole or not at all.

``atomic_write(path, write)`` calls ``write(temporary_path)`` on a temporary name in the target's
own directory, fsyncs the file, renames it over ``path`` and fsyncs the directory (a rename is
durable only once its directory entry is on disk). A crash at any point leaves either the old
file or the new one under ``path``, never a part; the temporary file is removed on failure.
``keep_previous`` renames an existing ``path`` to that name first (GROMACS' ``_prev``
checkpoint rotation: at every instant one complete file exists under one of the two names).

Temporary names are ``.NAME.tmpPID``, created afresh (``O_EXCL | O_NOFOLLOW``: a link planted
under that name is never written through) and written (text, bytes) and fsynced through
``O_NOFOLLOW`` descriptors (a link swapped in meanwhile is refused): ``SweepDirectory.clean`` removes those a killed run
left. A symbolic link is written through (the file it points to is replaced, the link stays);
an existing directory, device, FIFO or socket is never replaced (``OutputPathError``).
``check_output_file`` says so before any work, with the reason in one line.

Confined directories (a sweep directory: ``confine``). Below a confined root no link is ever
followed: a write whose target name is a link hands the link to the root's ``on_link`` (the
sweep directory moves it to its quarantine, unresolved) and then writes a new file under the
name; a directory between the root and the file that is a link is refused (``LinkRefused``).
``open_no_follow`` opens a file with ``O_NOFOLLOW``: locks, logs and every read of the store;
``open_regular`` is the reader's face of it (a regular file or a one-line refusal, a FIFO never
waited on). A confinement lasts while someone holds it: ``confine`` and ``release`` are counted
per root (``confined`` pairs them), so a process that works on many sweep directories in turn
keeps no table of them all. docs/clusters.md, "Links in a sweep directory", says the same.
"""
import contextlib
import errno
import io
import os
import stat


class OutputPathError(ValueError):
    """An output path that cannot or must not be written; the message says why, in one line."""


class LinkRefused(OutputPathError):
    """A symbolic link inside a confined directory where a file or directory must be."""


class FileKindError(ValueError):
    """Something at a path that is not a regular file (a directory, FIFO, device, socket);
    ``mode`` is its ``st_mode``, the message says what it is, in one line."""

    def __init__(self, path, mode):
        self.path, self.mode = path, mode
        super().__init__(f"{path} is {file_kind(mode)}, not a regular file")


#: Confined roots (absolute, lexical paths) -> ``[on_link, holders]``: what to do with a link
#: found at a target name, and how many ``confine`` calls have not been released yet.
_CONFINED = {}


def confine(root: str, on_link=None) -> None:
    """From now on, until as many ``release(root)`` as ``confine(root)`` calls, no write below
    ``root`` follows a symbolic link (module docstring).

    ``on_link(path)`` is called with a link found where a file is to be written (it must move
    the link away without following it); None refuses the write instead (``LinkRefused``).
    A root confined already keeps its first ``on_link``.
    """
    entry = _CONFINED.setdefault(os.path.abspath(root), [on_link, 0])
    entry[1] += 1


def release(root: str) -> None:
    """Undo one ``confine(root)``; the root is no longer confined once the last is undone (a
    root not confined: nothing happens)."""
    root = os.path.abspath(root)
    entry = _CONFINED.get(root)
    if entry is None:
        return
    entry[1] -= 1
    if entry[1] <= 0:
        del _CONFINED[root]


@contextlib.contextmanager
def confined(root: str, on_link=None):
    """``confine(root, on_link)`` for the ``with`` block, released at its end."""
    confine(root, on_link)
    try:
        yield
    finally:
        release(root)


def confinement(path: str):
    """``(root, on_link)`` of the innermost confined root holding ``path``, or None."""
    absolute = os.path.abspath(path)
    roots = [root for root in _CONFINED if absolute.startswith(root.rstrip(os.sep) + os.sep)]
    if not roots:
        return None
    root = max(roots, key=len)
    return root, _CONFINED[root][0]


def check_no_link_between(root: str, path: str) -> None:
    """``LinkRefused`` if a directory between ``root`` (excluded) and ``path``'s parent is a
    symbolic link (lexical: ``path`` itself is not looked at)."""
    here = os.path.abspath(root)
    parts = os.path.relpath(os.path.abspath(path), here).split(os.sep)[:-1]
    for part in parts:
        here = os.path.join(here, part)
        if os.path.islink(here):
            raise LinkRefused(f"{here} is a symbolic link inside {root}: refusing to follow it "
                              f"(make it a real directory)")


def open_no_follow(path: str, flags: int = os.O_RDONLY, mode: int = 0o644) -> int:
    """``os.open`` that never follows a link at ``path`` (``O_NOFOLLOW``) nor, below a
    confined root, one between the root and ``path``; a link is ``LinkRefused``. Opened for
    writing, a regular file that another name shares (a hard link, ``st_nlink > 1``: writing
    in place would write the other name's file too) is ``LinkRefused`` before a byte changes
    (``O_TRUNC`` is applied only after that check)."""
    confined = confinement(path)
    if confined is not None:
        check_no_link_between(confined[0], path)
    writing = flags & (os.O_WRONLY | os.O_RDWR)
    try:
        descriptor = os.open(path, (flags & ~os.O_TRUNC if writing else flags) | os.O_NOFOLLOW,
                             mode)
    except OSError as error:
        if error.errno == errno.ELOOP and os.path.islink(path):
            raise LinkRefused(f"{path} is a symbolic link: refusing to follow it") from None
        raise
    if writing:
        try:
            status = os.fstat(descriptor)
            if stat.S_ISREG(status.st_mode) and status.st_nlink > 1:
                raise LinkRefused(f"{path} has {status.st_nlink} hard links: refusing to write "
                                  f"to a file another name shares")
            if flags & os.O_TRUNC and stat.S_ISREG(status.st_mode):
                os.ftruncate(descriptor, 0)
        except BaseException:
            os.close(descriptor)
            raise
    return descriptor


def open_regular(path: str, follow_links: bool = False):
    """The regular file ``path`` opened for reading (a binary file object), never through a
    link unless ``follow_links`` (``open_no_follow``: ``LinkRefused``), never a FIFO waited on
    (``O_NONBLOCK``) nor a directory, device or socket read (``FileKindError``, from the opened
    descriptor: what is checked is what is read). ``FileNotFoundError`` for a missing file."""
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)
    if follow_links:
        descriptor = os.open(path, flags)
    else:
        descriptor = open_no_follow(path, flags)
    try:
        mode = os.fstat(descriptor).st_mode
        if not stat.S_ISREG(mode):
            raise FileKindError(path, mode)
        os.set_blocking(descriptor, True)
        return os.fdopen(descriptor, "rb")
    except BaseException:
        os.close(descriptor)
        raise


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
        _refuse_unless_file(path, os.stat(real).st_mode)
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
    confined = confinement(path)
    if confined is None:
        path = check_output_file(path)  # through symbolic links; never over a special file
    else:
        path = _check_confined(path, *confined)  # never through a link
    directory = os.path.dirname(path)
    os.makedirs(directory, exist_ok=True)
    temporary = temporary_path(path)
    try:
        _create_afresh(temporary)
        try:
            write(temporary)
        except OSError as error:  # name the file the user knows, not the temporary one
            raise OSError(error.errno, error.strerror, path) from None
        descriptor = open_no_follow(temporary, os.O_RDWR)  # (the file written, not a link)
        try:
            os.fsync(descriptor)
        finally:
            os.close(descriptor)
        if keep_previous is not None and os.path.exists(path):
            os.replace(path, keep_previous)
        os.replace(temporary, path)
        fsync_directory(directory)
    finally:
        if os.path.exists(temporary):
            os.remove(temporary)


def _check_confined(path, root, on_link):
    """``path`` (absolute, links not resolved) below a confined ``root``: a link among its
    directories is refused, a link at ``path`` goes to ``on_link``. (A link at
    ``keep_previous`` is harmless: the rename replaces the link itself.)"""
    path = os.path.abspath(path)
    check_no_link_between(root, path)
    if os.path.islink(path):
        if on_link is None:
            raise LinkRefused(f"{path} is a symbolic link: refusing to write through it")
        on_link(path)
        if os.path.lexists(path):
            raise LinkRefused(f"{path} is a symbolic link that could not be moved away")
    if os.path.lexists(path):
        _refuse_unless_file(path, os.lstat(path).st_mode)
    return path


def _refuse_unless_file(path, mode):
    """``OutputPathError`` unless ``mode`` (of what exists at ``path``) is a regular file's."""
    if stat.S_ISDIR(mode):
        raise OutputPathError(f"{path} is a directory: name a file")
    if not stat.S_ISREG(mode):
        raise OutputPathError(f"{path} exists and is not a regular file (a device, FIFO or "
                              f"socket): refusing to replace it")


def _create_afresh(temporary):
    """The temporary file, new and empty: whatever had its name (a stale temporary of a dead
    process with the same pid, or a planted link) is removed, never followed."""
    if os.path.lexists(temporary):
        os.remove(temporary)  # (removes a link itself, not what it points to)
    os.close(os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o666))


def write_text(path: str, text: str) -> None:
    """``text`` to ``path`` atomically (UTF-8, newlines as given)."""
    def write(temporary):
        with os.fdopen(open_no_follow(temporary, os.O_WRONLY | os.O_TRUNC), "w", newline="",
                       encoding="utf-8") as handle:
            handle.write(text)

    atomic_write(path, write)


def write_bytes(path: str, data: bytes, keep_previous: str | None = None) -> None:
    """``data`` to ``path`` atomically."""
    def write(temporary):
        with os.fdopen(open_no_follow(temporary, os.O_WRONLY | os.O_TRUNC), "wb") as handle:
            handle.write(data)

    atomic_write(path, write, keep_previous=keep_previous)


def atomic_savefig(fig, path: str, **options) -> None:
    """``fig.savefig`` to ``path`` through ``atomic_write``: drawn under the temporary name
    beside it, renamed once whole (a figure that fails, or a process killed while drawing,
    leaves no part of it under ``path``). ``options`` go to ``savefig``; give ``format`` (the
    temporary name's suffix does not say it)."""
    if "format" not in options:
        options["format"] = os.path.splitext(str(path))[1].lstrip(".") or "png"

    def write(temporary):
        # into a no-follow descriptor: a link swapped in for the temporary name is refused
        with os.fdopen(open_no_follow(temporary, os.O_WRONLY | os.O_TRUNC), "wb") as handle:
            fig.savefig(handle, **options)

    atomic_write(str(path), write)


def hdf5_image(fill, libver=None) -> bytes:
    """The bytes of an HDF5 file that ``fill(h5file)`` writes, built in memory (``libver``:
    h5py's bounds of the file format, default the earliest)."""
    import h5py

    buffer = io.BytesIO()
    with h5py.File(buffer, "w", libver=libver) as h5:
        fill(h5)
    return buffer.getvalue()


@contextlib.contextmanager
def read_hdf5(source):
    """An HDF5 file open for reading: ``source`` a path (``open_regular``: never through a
    link, never a FIFO, device or directory; the HDF5 library gets the opened file, not the
    name) or a file object holding the bytes (``io.BytesIO``) as it is."""
    import h5py

    if hasattr(source, "read"):
        with h5py.File(source, "r") as h5:
            yield h5
        return
    with open_regular(str(source)) as handle, h5py.File(handle, "r") as h5:
        yield h5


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


def one_line(message) -> str:
    """``message`` on one line: line breaks and other control characters (a path may hold
    them) written as Python escapes, the way ``repr`` shows them."""
    text = str(message)
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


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

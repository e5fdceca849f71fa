"""Atomic text files: written to a temporary name in the same directory, flushed, fsynced, then
renamed, so a crash leaves either the old file or the new one, never a part (HDF5 files use
``results.write_atomically``; checkpoints add a ``_prev`` rotation, ``checkpoint.py``)."""
import os


def write_text_atomically(path: str, text: str) -> None:
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    temporary = os.path.join(directory, f".{os.path.basename(path)}.tmp{os.getpid()}")
    try:
        with open(temporary, "w", newline="") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.remove(temporary)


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

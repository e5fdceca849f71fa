"""Checkpoint files: the full state of one running task in HDF5, written atomically, verified.

Layout (``CHECKPOINT_FORMAT`` 1)::

    /             attrs: format, code_version, created (UTC), task_id, parameters (JSON of the
                  SimulationConfig), scalars (JSON {key: [type, value]} of the non-array state),
                  sha256 (of the whole state, see ``state_digest``)
    /state/KEY    one dataset per array of ``Simulation.state()`` (KEY like "integrator/positions"),
                  Fletcher-32 checksummed by HDF5

Writing follows GROMACS: the new checkpoint goes to a temporary file in the same directory
(flushed and fsynced), the current one is renamed to ``*_prev.h5``, then the temporary file is
renamed to the current name. At every instant one complete checkpoint exists under one of the
two names. Loading verifies HDF5's Fletcher-32 sums, the SHA-256 of the state, the format and
the task identity; ``load_newest`` falls back to ``_prev`` when the newest is missing or bad.
"""
import datetime
import functools
import hashlib
import json
import logging
import os

import h5py
import numpy as np

from .. import code_version
from .atomic import read_hdf5, write_hdf5

logger = logging.getLogger(__name__)

CHECKPOINT_FORMAT = 1

# The code a process runs is the code it imported: ask git once (two subprocesses), not at
# every checkpoint.
_code_version = functools.cache(code_version)

_SCALAR_TYPES = {"int": int, "float": float, "bool": bool, "str": str}


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, unreadable, corrupt or belongs to another task."""


def previous_path(path: str) -> str:
    """``x.ckpt.h5`` -> ``x.ckpt_prev.h5``."""
    stem, extension = os.path.splitext(path)
    return f"{stem}_prev{extension}"


def _split(state: dict):
    """Arrays (ndim >= 1) and JSON-ready scalars ``{key: [type, value]}``."""
    arrays, scalars = {}, {}
    for key, value in state.items():
        if isinstance(value, np.ndarray) and value.ndim > 0:
            arrays[key] = value
        elif isinstance(value, (bool, np.bool_)):
            scalars[key] = ["bool", bool(value)]
        elif isinstance(value, (int, np.integer)):
            scalars[key] = ["int" if type(value) is int else np.dtype(type(value)).str,
                            int(value)]
        elif isinstance(value, (float, np.floating)) or (
                isinstance(value, np.ndarray) and value.ndim == 0):
            kind = "float" if type(value) is float else np.asarray(value).dtype.str
            scalars[key] = [kind, float(value)]  # repr of a float round-trips exactly in JSON
        elif isinstance(value, str):
            scalars[key] = ["str", value]
        else:
            raise TypeError(f"state entry {key!r} has unsupported type {type(value).__name__}")
    return arrays, scalars


def _restore_scalar(kind, value):
    if kind in _SCALAR_TYPES:
        return _SCALAR_TYPES[kind](value)
    return np.dtype(kind).type(value)


def state_digest(arrays: dict, scalars: dict) -> str:
    """SHA-256 over every key, dtype, shape and byte of the state, in sorted key order."""
    digest = hashlib.sha256()
    for key in sorted(arrays):
        array = np.ascontiguousarray(arrays[key])
        digest.update(f"{key}|{array.dtype.str}|{array.shape}|".encode())
        digest.update(array.tobytes())
    digest.update(json.dumps(scalars, sort_keys=True).encode())
    return digest.hexdigest()


def write_checkpoint(path: str, state: dict, task_id: str, parameters: dict) -> None:
    """Write ``state`` (a ``Simulation.state()`` dict) atomically, keeping the old one as _prev."""
    arrays, scalars = _split(state)

    def fill(h5):
        h5.attrs["format"] = CHECKPOINT_FORMAT
        h5.attrs["code_version"] = _code_version()
        h5.attrs["created"] = datetime.datetime.now(datetime.timezone.utc).isoformat()
        h5.attrs["task_id"] = task_id
        h5.attrs["parameters"] = json.dumps(parameters, sort_keys=True)
        h5.attrs["scalars"] = json.dumps(scalars, sort_keys=True)
        h5.attrs["sha256"] = state_digest(arrays, scalars)
        group = h5.create_group("state")
        for key, array in arrays.items():
            # Fletcher-32 needs chunked storage, which an empty array cannot have.
            group.create_dataset(key, data=array, fletcher32=array.size > 0)

    write_hdf5(path, fill, keep_previous=previous_path(path))


def load_checkpoint(path: str, task_id: str | None = None) -> dict:
    """Read and verify one checkpoint file; returns the state dict. ``CheckpointError`` if bad."""
    if os.path.islink(path):  # a planted link is never followed, not even to read
        raise CheckpointError(f"{path}: a symbolic link, not a checkpoint (not followed)")
    if not os.path.exists(path):
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        with read_hdf5(path) as h5:
            version = int(h5.attrs["format"])
            if version != CHECKPOINT_FORMAT:
                raise CheckpointError(f"{path}: format {version}, this code reads "
                                      f"{CHECKPOINT_FORMAT}")
            stored_task = str(h5.attrs["task_id"])
            if task_id is not None and stored_task != task_id:
                raise CheckpointError(f"{path}: belongs to task {stored_task}, not {task_id}")
            scalars = json.loads(h5.attrs["scalars"])
            expected = str(h5.attrs["sha256"])
            written_by = str(h5.attrs["code_version"])
            arrays = {}
            h5["state"].visititems(lambda key, item: arrays.__setitem__(key, item[()])
                                   if isinstance(item, h5py.Dataset) else None)
    except CheckpointError:
        raise
    except Exception as error:  # noqa: BLE001 (every failure to read means "unusable")
        # h5py raises OSError for truncated files and Fletcher-32 mismatches, RuntimeError for
        # damaged metadata ("bad local heap signature"), KeyError, ValueError, TypeError,
        # UnicodeDecodeError or json errors for damaged attributes: all mean "try _prev"
        raise CheckpointError(f"{path}: unreadable or corrupt "
                              f"({type(error).__name__}: {error})") from None
    try:
        intact = state_digest(arrays, scalars) == expected
        restored = {key: _restore_scalar(kind, value) for key, (kind, value) in scalars.items()}
    except Exception as error:  # noqa: BLE001 (damaged attributes of any shape)
        raise CheckpointError(f"{path}: corrupt state ({type(error).__name__}: {error})") \
            from None
    if not intact:
        raise CheckpointError(f"{path}: SHA-256 of the state does not match (corrupt)")
    if written_by != _code_version():
        logger.warning("%s was written by code %s, now running %s: continuing, but bitwise "
                       "identity with an uninterrupted run is only guaranteed for equal code",
                       path, written_by, _code_version())
    state = dict(arrays)
    state.update(restored)
    return state


def load_newest(path: str, task_id: str | None = None, apply=None):
    """The newest usable checkpoint: ``(state, path_used)``, or ``(None, None)`` if none is.

    A checkpoint is usable when it reads and verifies (``load_checkpoint``) and, if ``apply``
    is given, ``apply(state)`` succeeds on it (restoring a simulation from it, say): any
    exception there makes it unusable too. The newest is tried first, then ``_prev``; each one
    refused is logged with the reason. ``(None, None)`` means: start over.
    """
    errors = []
    for candidate in (path, previous_path(path)):
        if not os.path.exists(candidate):
            continue
        try:
            state = load_checkpoint(candidate, task_id)
            if apply is not None:
                try:
                    apply(state)
                except Exception as error:  # noqa: BLE001 (a state that does not restore)
                    raise CheckpointError(f"{candidate}: verified but does not restore "
                                          f"({type(error).__name__}: {error})") from None
            return state, candidate
        except CheckpointError as error:
            logger.warning("ignoring checkpoint: %s", error)
            errors.append(str(error))
    if errors:
        logger.warning("no valid checkpoint for %s; the task starts from t = 0", path)
    return None, None


def remove_checkpoints(path: str) -> None:
    """Delete a finished task's checkpoints (its result file now holds everything)."""
    for candidate in (path, previous_path(path)):
        try:
            os.remove(candidate)
        except FileNotFoundError:
            pass

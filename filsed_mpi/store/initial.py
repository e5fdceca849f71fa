"""Initial-positions files (``SimulationConfig.initial``): read here, handed to the config.

A cloud may start from the beads of a file instead of a random placement (docs/clouds.md): an
``.npy`` file, or an ``.h5`` file with the dataset ``/positions``, of bead positions
``(M, N, 3)`` in L; or a run file written by ``simulate --out`` (or a sweep's task), whose
``/final/positions`` ``(M N, 3)`` in L are its end, split into filaments by its
``/parameters/N`` (``RUN_DATASET``, ``RUN_BEADS``: read only where ``/positions`` is absent,
with the same checks, the scalar ``N`` checked before it shapes anything). ``simulation/`` reads no file: the faces that build a run (``simulate``,
``api.simulate``, the sweep's tasks) call :func:`with_initial`, which reads the file and gives
the config its beads (``SimulationConfig.with_initial_positions``); the config then checks
their content (``scenes.check_initial_positions``: shape, ``N``, bonds, overlaps) in
``validate()``.

The file is untrusted input (it may sit on a shared file system, come from a colleague or be
planted). It is read once, whole, into memory (once per process: ``read_initial_file``
keeps what it read by the file's identity), and only if it is a regular file of at most
``MAX_INITIAL_BYTES`` (a directory, FIFO, device or socket is named as such and never opened
for reading: a FIFO would block). Its shape, dtype and layout are read from its metadata (the
``.npy`` header, the HDF5 dataset's ``shape``, ``dtype``, links and storage) before any of its
data, and refused in one line unless they are a possible start: ``(M, N, 3)`` with
``1 <= M <= MAX_FILAMENTS``, ``N <= MAX_BEADS_PER_FILAMENT``, a real floating-point dtype of
at most 8 bytes, and (HDF5) a dataset stored in the file itself: no external link, no soft link
to one, no virtual dataset, no external raw storage. What is checked is what is read (the
bytes in memory), and the SHA-256 of those bytes becomes part of the task's identity
(``SimulationConfig.initial_sha256``, ``sweep.spec.canonical_json``): two different files at
the same path are two different tasks.
"""
import hashlib
import io
import os
import stat

import numpy as np

from ..simulation.scenes import MAX_FILAMENTS
from ..simulation.validation import MAX_BEADS_PER_FILAMENT, ConfigError
from .atomic import file_kind

#: Dataset of an ``.h5`` initial-positions file.
INITIAL_DATASET = "positions"
#: A run file's end (``store.runfile``: ``(n_beads, 3)`` in L) and its beads per filament,
#: the start taken from a run file that has no ``/positions``.
RUN_DATASET = "final/positions"
RUN_BEADS = "parameters/N"

#: Largest positions array a config may hold: ``MAX_FILAMENTS`` filaments of
#: ``MAX_BEADS_PER_FILAMENT`` beads, 3 float64 coordinates each (240 MB).
MAX_INITIAL_DATA_BYTES = MAX_FILAMENTS * MAX_BEADS_PER_FILAMENT * 3 * 8
#: Largest initial file read: the largest array plus 16 MiB for the ``.npy`` header or the HDF5
#: metadata (a file this large is refused from its size, before a byte of it is read).
MAX_INITIAL_BYTES = MAX_INITIAL_DATA_BYTES + 16 * 2 ** 20
#: Soft links followed from ``/positions`` to the dataset (each within the file).
MAX_SOFT_LINKS = 8
_CHUNK = 2 ** 20


class InitialFileError(ValueError):
    """An initial file refused before its data are used; the message says why, in one line."""


def read_bytes(path: str, limit: int = MAX_INITIAL_BYTES) -> bytes:
    """The bytes of the regular file ``path`` (links followed), at most ``limit`` of them;
    ``InitialFileError`` for a missing file, a directory, a FIFO, a device or a socket (none
    of them is opened for reading), and for a file larger than ``limit`` (from its size, and
    again while reading: a file that grows is cut off, not read without end)."""
    handle, _ = _open_checked(path, limit)
    with handle:
        return _read_all(handle, limit)


def _open_checked(path, limit):
    """``(handle, fstat)`` of the regular file ``path`` opened for reading (``read_bytes``'s
    refusals, all before a byte is read)."""
    try:
        info = os.stat(path)
    except FileNotFoundError:
        dangling = os.path.islink(path)
        raise InitialFileError("no such file" + (" (a symbolic link to a missing target)"
                                                 if dangling else "")) from None
    except OSError as error:
        raise InitialFileError(f"cannot be read ({error.strerror or error})") from None
    if stat.S_ISDIR(info.st_mode):
        raise InitialFileError("is a directory, not a positions file")
    if not stat.S_ISREG(info.st_mode):
        raise InitialFileError(f"is not a regular file ({file_kind(info.st_mode)})")
    if info.st_size > limit:
        raise InitialFileError(f"is {info.st_size} bytes, more than the {limit} bytes an "
                               f"initial file may have ({MAX_FILAMENTS} filaments of "
                               f"{MAX_BEADS_PER_FILAMENT} beads)")
    try:  # O_NONBLOCK: if the name became a FIFO since the stat, open does not wait for it
        descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as error:
        raise InitialFileError(f"cannot be read ({error.strerror or error})") from None
    handle = os.fdopen(descriptor, "rb", buffering=0)
    info = os.fstat(descriptor)
    if not stat.S_ISREG(info.st_mode):
        handle.close()
        raise InitialFileError(f"is not a regular file ({file_kind(info.st_mode)})")
    return handle, info


def _read_all(handle, limit) -> bytes:
    data = bytearray()
    while True:
        chunk = handle.read(_CHUNK)
        if not chunk:
            break
        data += chunk
        if len(data) > limit:
            raise InitialFileError(f"holds more than the {limit} bytes an initial file "
                                   f"may have")
    return bytes(data)


#: ``read_initial_file``'s results by file identity (``_identity``): the tasks of a sweep that
#: start from one file read, check and hash it once per process, not once per task. The newest
#: are kept, at most ``_KNOWN_BYTES`` of positions in all (one file at least).
_KNOWN = {}
_KNOWN_BYTES = 256 * 2 ** 20


def _identity(path, info) -> tuple:
    """What makes two reads one file with one content: its absolute name (which also says how
    it is parsed), device, inode, size, and modification and change times in ns (a write, a
    truncation or a rename over it changes one of them)."""
    return (os.path.abspath(path), info.st_dev, info.st_ino, info.st_size, info.st_mtime_ns,
            info.st_ctime_ns)


def _check_layout(shape, dtype) -> None:
    """``InitialFileError`` unless ``shape`` and ``dtype`` (metadata, nothing read yet) can
    be the positions of a start."""
    dtype = np.dtype(dtype)
    if dtype.fields is not None or dtype.subdtype is not None:
        raise InitialFileError(f"positions have the compound dtype {dtype}: must be real "
                               f"floating point")
    if dtype.kind == "c":
        raise InitialFileError(f"positions are complex ({dtype}): must be real floating point")
    if dtype.kind == "O":
        raise InitialFileError("positions are Python objects: must be real floating point")
    if dtype.kind != "f" or dtype.itemsize > 8:
        raise InitialFileError(f"positions have dtype {dtype}: must be real floating point "
                               f"(float16, float32 or float64)")
    shape = tuple(int(n) for n in shape)
    if len(shape) != 3 or shape[2] != 3:
        raise InitialFileError(f"positions must have shape (M, N, 3) (got {shape})")
    M, N = shape[0], shape[1]
    if not 1 <= M <= MAX_FILAMENTS:
        raise InitialFileError(f"positions have shape {shape}: M = {M} filaments, must be in "
                               f"[1, {MAX_FILAMENTS}]")
    if not 3 <= N <= MAX_BEADS_PER_FILAMENT:
        raise InitialFileError(f"positions have shape {shape}: N = {N} beads per filament, "
                               f"must be in [3, {MAX_BEADS_PER_FILAMENT}]")


def _from_npy(data: bytes) -> np.ndarray:
    stream = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(stream)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(stream)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(stream)
        else:
            raise ValueError(f"unknown .npy format version {version}")
    except ValueError as error:
        raise InitialFileError(f"not an .npy file ({error})".replace("\n", " ")) from None
    _check_layout(shape, dtype)
    count = int(np.prod(shape))
    offset = stream.tell()
    if len(data) - offset < count * dtype.itemsize:
        raise InitialFileError(f"truncated: its header declares {count * dtype.itemsize} bytes "
                               f"of positions, it holds {len(data) - offset}")
    beads = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
    return beads.reshape(shape, order="F" if fortran else "C")


def _resolve(h5, path: str):
    """The object at ``path`` of an open file, found link by link without following any link
    out of the file: a soft link (a path inside the file) is followed, at most
    ``MAX_SOFT_LINKS`` of them; an external or user-defined link is refused, unopened."""
    from h5py import h5l

    hops = 0
    parts = [part for part in path.split("/") if part]
    node, where = h5["/"], ""
    while parts:
        name = parts.pop(0)
        key = name.encode()
        if not node.id.links.exists(key):  # this link only: its target is not opened
            return None
        kind = node.id.links.get_info(key).type
        here = f"{where}/{name}"
        if kind == h5l.TYPE_EXTERNAL:
            filename, target = node.id.links.get_val(key)
            raise InitialFileError(f"'{here}' is an external link (to {filename.decode()}:"
                                   f"{target.decode()}): positions must be stored in the "
                                   f"file itself")
        if kind == h5l.TYPE_SOFT:
            hops += 1
            if hops > MAX_SOFT_LINKS:
                raise InitialFileError(f"'/{INITIAL_DATASET}' is a chain of more than "
                                       f"{MAX_SOFT_LINKS} soft links")
            target = node.id.links.get_val(key).decode()
            if not target.startswith("/"):
                target = f"{where}/{target}"
            parts = [part for part in target.split("/") if part] + parts
            node, where = h5["/"], ""
            continue
        if kind != h5l.TYPE_HARD:
            raise InitialFileError(f"'{here}' is a user-defined link: positions must be "
                                   f"stored in the file itself")
        if parts and not hasattr(node[name], "keys"):
            return None
        node, where = node[name], here
    return node


def _positions_dataset(h5, name=INITIAL_DATASET, missing_ok=False):
    """The dataset ``/name`` of an open file, refused unless it is a dataset stored in the
    file; ``None`` where there is none and ``missing_ok``."""
    import h5py

    dataset = _resolve(h5, "/" + name)
    if dataset is None:
        if missing_ok:
            return None
        raise InitialFileError(f"no dataset '/{name}'")
    if not isinstance(dataset, h5py.Dataset):
        raise InitialFileError(f"'/{name}' is not a dataset")
    if dataset.is_virtual:
        raise InitialFileError(f"'/{name}' is a virtual dataset (its data live in "
                               f"other files): positions must be stored in the file itself")
    if dataset.external:
        raise InitialFileError(f"'/{name}' has external raw storage (in "
                               f"{dataset.external[0][0]!r}): positions must be stored in the "
                               f"file itself")
    return dataset


def _read(dataset, name):
    try:
        return dataset[()]
    except (OSError, ValueError, RuntimeError) as error:
        raise InitialFileError(f"'/{name}' cannot be read (damaged: "
                               f"{error})".replace("\n", " ")) from None


def _beads_per_filament(h5) -> int:
    """A run file's ``/parameters/N``: a scalar integer in [3, MAX_BEADS_PER_FILAMENT]."""
    dataset = _positions_dataset(h5, RUN_BEADS, missing_ok=True)
    if dataset is None:
        raise InitialFileError(f"has '/{RUN_DATASET}' but no '/{RUN_BEADS}' to split it into "
                               f"filaments: not a run file of simulate")
    if dataset.shape != () or np.dtype(dataset.dtype).kind not in "iu":
        raise InitialFileError(f"'/{RUN_BEADS}' must be a scalar integer (got shape "
                               f"{dataset.shape}, dtype {dataset.dtype})")
    N = int(_read(dataset, RUN_BEADS))
    if not 3 <= N <= MAX_BEADS_PER_FILAMENT:
        raise InitialFileError(f"'/{RUN_BEADS}' = {N} beads per filament, must be in "
                               f"[3, {MAX_BEADS_PER_FILAMENT}]")
    return N


def _run_file_positions(h5, dataset) -> np.ndarray:
    """A run file's ``/final/positions`` ``(M N, 3)`` as ``(M, N, 3)``: its shape and
    ``/parameters/N`` checked before a byte of the positions is read."""
    if dataset.shape is None or len(dataset.shape) != 2 or dataset.shape[1] != 3:
        raise InitialFileError(f"'/{RUN_DATASET}' must have shape (M N, 3) (got "
                               f"{dataset.shape})")
    N = _beads_per_filament(h5)
    beads = int(dataset.shape[0])
    if beads % N:
        raise InitialFileError(f"'/{RUN_DATASET}' holds {beads} beads, not a whole number of "
                               f"filaments of N = {N} ('/{RUN_BEADS}')")
    shape = (beads // N, N, 3)
    _check_layout(shape, dataset.dtype)
    return _read(dataset, RUN_DATASET).reshape(shape)


def _from_h5(data: bytes) -> np.ndarray:
    import h5py

    try:
        h5 = h5py.File(io.BytesIO(data), "r")
    except OSError as error:
        raise InitialFileError(f"not an HDF5 file ({error})".replace("\n", " ")) from None
    with h5:
        dataset = _positions_dataset(h5, missing_ok=True)
        if dataset is None:  # a run file of simulate: its end
            final = _positions_dataset(h5, RUN_DATASET, missing_ok=True)
            if final is None:
                raise InitialFileError(f"no dataset '/{INITIAL_DATASET}' (positions (M, N, 3) "
                                       f"in L) nor '/{RUN_DATASET}' (a run file's end)")
            return _run_file_positions(h5, final)
        if dataset.shape is None:
            raise InitialFileError(f"'/{INITIAL_DATASET}' is empty (no shape)")
        _check_layout(dataset.shape, dataset.dtype)
        return _read(dataset, INITIAL_DATASET)


def read_initial_file(path: str) -> tuple:
    """``(positions, sha256)``: the bead positions ``(M, N, 3)`` in L (float64) of an ``.npy``
    file or of the dataset ``/positions`` of an ``.h5`` file (a run file without it: its
    ``/final/positions`` split by ``/parameters/N``), and the SHA-256 (hex) of the
    file's bytes. ``InitialFileError`` (module docstring) before any data for a file that
    cannot be a start.

    A file this process has read before, unchanged since (``_identity`` of the opened file),
    is not read, checked or hashed again: its positions (a copy) and hash are given back."""
    handle, info = _open_checked(path, MAX_INITIAL_BYTES)
    key = _identity(path, info)
    with handle:
        if key in _KNOWN:
            positions, digest = _KNOWN[key]
            return positions.copy(), digest
        data = _read_all(handle, MAX_INITIAL_BYTES)
    digest = hashlib.sha256(data).hexdigest()
    if str(path).lower().endswith((".h5", ".hdf5")):
        beads = _from_h5(data)
    else:
        beads = _from_npy(data)
    positions = np.array(beads, dtype=np.float64)
    _KNOWN[key] = (positions.copy(), digest)
    while len(_KNOWN) > 1 and sum(p.nbytes for p, _ in _KNOWN.values()) > _KNOWN_BYTES:
        del _KNOWN[next(iter(_KNOWN))]  # (the oldest first)
    return positions, digest


def read_initial(path: str) -> np.ndarray:
    """Bead positions ``(M, N, 3)`` in L from an ``.npy`` file or the dataset
    ``INITIAL_DATASET`` (``/positions``) of an ``.h5`` file (as float64); see
    ``read_initial_file``."""
    return read_initial_file(path)[0]


def with_initial(config):
    """``config`` holding the beads of its ``initial`` file and their file's SHA-256, or
    ``config`` itself when it has none (or holds them already, or has a scene that takes none,
    or a path that is not a string: ``validate()`` says why). ``ConfigError`` (field
    ``initial``), one line naming the file and the reason, for a file that cannot be read or
    cannot be a start (module docstring)."""
    path = config.initial
    if path is None or "initial" not in config.scene_type.fields or not isinstance(path, str) \
            or not path or config.initial_positions is not None:
        return config
    try:
        beads, digest = read_initial_file(path)
    except InitialFileError as error:
        raise ConfigError("initial", f"{path}: {error}".replace("\n", " ")) from None
    except Exception as error:  # noqa: BLE001 (any unreadable file is the user's input)
        raise ConfigError("initial", f"{path}: not readable as .npy or as .h5 with dataset "
                                     f"/{INITIAL_DATASET} or /{RUN_DATASET} "
                                     f"({type(error).__name__}: "
                                     f"{error})".replace("\n", " ")) from None
    return config.with_initial_positions(beads, sha256=digest)

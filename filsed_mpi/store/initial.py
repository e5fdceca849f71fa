"""Initial-positions files (``SimulationConfig.initial``): read here, handed to the config.

A cloud may start from the beads of a file instead of a random placement (docs/clouds.md): an
``.npy`` file, or an ``.h5`` file with the dataset ``/positions``, of bead positions
``(M, N, 3)`` in L. ``simulation/`` reads no file: the faces that build a run (``simulate``,
``api.simulate``, the sweep's tasks) call :func:`with_initial`, which reads the file and gives
the config its beads (``SimulationConfig.with_initial_positions``); the config then checks
their content (``scenes.check_initial_positions``: shape, ``N``, bonds, overlaps) in
``validate()``. The path, not the content, stays the config's field and part of a task's
identity.
"""
import os

import numpy as np

from ..simulation.validation import ConfigError

#: Dataset of an ``.h5`` initial-positions file.
INITIAL_DATASET = "positions"


def read_initial(path: str) -> np.ndarray:
    """Bead positions ``(M, N, 3)`` in L from an ``.npy`` file or the dataset
    ``INITIAL_DATASET`` (``/positions``) of an ``.h5`` file (as float64)."""
    if str(path).lower().endswith((".h5", ".hdf5")):
        import h5py

        with h5py.File(path, "r") as h5:
            if INITIAL_DATASET not in h5:
                raise KeyError(f"no dataset '/{INITIAL_DATASET}'")
            return np.asarray(h5[INITIAL_DATASET][()], dtype=float)
    return np.asarray(np.load(path, allow_pickle=False), dtype=float)


def with_initial(config):
    """``config`` holding the beads of its ``initial`` file, or ``config`` itself when it has
    none (or holds them already, or has a scene that takes none, or a path that is not a
    string: ``validate()`` says why). ``ConfigError`` (field ``initial``) for a missing or
    unreadable file."""
    path = config.initial
    if path is None or "initial" not in config.scene_type.fields or not isinstance(path, str) \
            or not path or config.initial_positions is not None:
        return config
    if not os.path.isfile(path):
        raise ConfigError("initial", f"{path}: no such file")
    try:
        beads = read_initial(path)
    except Exception as error:  # noqa: BLE001 (any unreadable file is the user's input)
        raise ConfigError("initial", f"{path}: not readable as .npy or as .h5 with dataset "
                                     f"/{INITIAL_DATASET} ({type(error).__name__}: "
                                     f"{error})".replace("\n", " ")) from None
    return config.with_initial_positions(beads)

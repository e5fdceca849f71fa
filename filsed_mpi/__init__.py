"""filsed_mpi: sedimentation of hydrodynamically interacting semiflexible filaments.

The physics is specified in ``docs/model.md``; module docstrings cite its sections (``§N``).
The folders read as the pipeline, and each may import only those before it:

- ``model/``: numba kernels on arrays (bending, constraints, mobility, contacts, the constrained
  velocity). Imports numpy and numba only.
- ``simulation/``: one run, no files, no MPI: config, the filament system and its units, scenes,
  observables, theory, integrators, the solver loop and its step control.
- ``store/``: files: the atomic writer, run files, checkpoints, the sweep directory.
- ``analysis/``: files -> tables -> fits, phases, figures, the report. Never imports ``sweep``.
- ``sweep/``: spec -> tasks -> ranks: sweep files, the job, the MPI runner, campaigns, the
  threshold rounds.
- ``tools/``: bench, convergence, stability.
- ``__main__``: the command line; ``api``: the Python API (``filsed_mpi.simulate``,
  ``filsed_mpi.mobility_product``,
  docs/api.md), loaded on first use so that ``import filsed_mpi`` stays cheap.

``tests/test_layout.py`` checks these directions.
"""
from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("filsed_mpi")
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"


def code_version() -> str:
    """Package version plus the git commit when run from a checkout (for result attributes)."""
    import os
    import subprocess

    here = os.path.dirname(os.path.abspath(__file__))
    try:
        commit = subprocess.run(
            ["git", "-C", here, "rev-parse", "--short", "HEAD"],
            capture_output=True, text=True, timeout=5, check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", here, "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=5, check=True,
        ).stdout.strip()
        return f"{__version__}+g{commit}" + (".dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return __version__


def __getattr__(name):
    """Lazy exports of ``api`` (``filsed_mpi.simulate``, ``filsed_mpi.mobility_product``):
    numba and h5py load on first use."""
    if name in ("simulate", "SimulationResult", "mobility_product"):
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'filsed_mpi' has no attribute {name!r}")

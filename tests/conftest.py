import os

# Same environment as the Makefile: one BLAS thread per process, Open MPI usable as root.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
os.environ.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
os.environ.setdefault("OMPI_MCA_rmaps_base_oversubscribe", "1")

import shutil  # noqa: E402

import pytest  # noqa: E402


def pytest_collection_modifyitems(config, items):
    """Tests marked ``mpi`` launch ``mpirun``: skip them, saying why, where it is missing."""
    if shutil.which("mpirun"):
        return
    skip = pytest.mark.skip(reason="mpirun not found (Debian: apt-get install openmpi-bin, or "
                                   "make mpi)")
    for item in items:
        if "mpi" in item.keywords:
            item.add_marker(skip)

"""MPI behaviour, from serial pytest through mpirun subprocesses (the sweep runner, including
the default sweep of ``python -m filsed_mpi``, is tested in test_runner_mpi.py)."""
import time

import pytest
from mpi_helpers import run_mpi

pytestmark = pytest.mark.mpi  # every test here launches mpirun

RAISE_ON_RANK_1 = """
from mpi4py import MPI
from filsed_mpi.__main__ import abort_on_exception

def job():
    if MPI.COMM_WORLD.Get_rank() == 1:
        raise RuntimeError("injected failure")
    MPI.COMM_WORLD.barrier()  # rank 0 would wait here forever without the abort

abort_on_exception(job)
"""


def test_an_exception_on_one_rank_aborts_the_job_quickly():
    start = time.monotonic()
    result = run_mpi(2, ["-c", RAISE_ON_RANK_1], timeout=60)
    elapsed = time.monotonic() - start
    assert result.returncode != 0
    assert "unhandled exception on rank 1" in result.stderr
    assert "injected failure" in result.stderr
    assert elapsed < 30

"""Checks that several test files share (imported as ``from run_helpers import ...``)."""
import numpy as np

from filsed_mpi.simulation.solver import Simulation


def assert_continuation_is_bitwise(config, stop_iteration: int = 3):
    """A run stopped after ``stop_iteration`` steps and continued from its state is bitwise
    the uninterrupted run: every sampled series. Returns the uninterrupted ``Simulation``."""
    whole = Simulation(config)
    whole.run()
    first = Simulation(config, stop_iteration=stop_iteration)
    first.run()
    second = Simulation(config)
    second.load_state(first.state())
    second.run()
    assert whole.report.outcome == second.report.outcome == "completed"
    for name, values in whole.series.arrays().items():
        np.testing.assert_array_equal(second.series.arrays()[name], values)
    return whole


class OneRank:
    """The communicator calls of ``sweep.campaign`` on one rank, without MPI."""

    def Get_rank(self):
        return 0

    def Get_size(self):
        return 1

    def bcast(self, value):
        return value

    def Ibarrier(self):
        class Done:
            def Test(self):
                return True
        return Done()

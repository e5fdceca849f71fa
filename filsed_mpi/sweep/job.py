"""One sweep task as a resumable job: a ``Simulation``, its checkpoints and its result files.

This is the only place where the runner (which knows no physics) meets the solver. Where the
files of a task live is ``store.sweepdir.SweepDirectory``'s business; what they hold is
``store.runfile`` (summary and run file) and ``store.checkpoint``.
"""
import logging

from ..simulation.solver import Simulation
from ..store.checkpoint import load_newest, remove_checkpoints, write_checkpoint
from ..store.initial import with_initial
from ..store.integrity import write_sealed_run
from ..store.runfile import run_file_image, run_summary
from ..store.sweepdir import SweepDirectory

logger = logging.getLogger(__name__)


class SimulationJob:
    """A task's simulation, continued from its newest valid checkpoint if there is one.

    Parameters
    ----------
    task : sweep.spec.Task
    directory : SweepDirectory or str
        The sweep directory.
    """

    def __init__(self, task, directory):
        self.task = task
        self.directory = (directory if isinstance(directory, SweepDirectory)
                          else SweepDirectory(directory))
        self._checkpoint = self.directory.checkpoint_path(task.name)
        self.simulation = None
        state, used = load_newest(self._checkpoint, task.task_id, apply=self._restore)
        self.resumed_from = used
        if state is None:  # none, or none that restores (a refused one may have half-loaded)
            self.simulation = Simulation(with_initial(task.config))
        else:
            logger.info("%s: continuing from %s at t = %.6g tau_c, step %d", task.name, used,
                        self.simulation.time, self.simulation.integrator.iteration)

    def _restore(self, state) -> None:
        self.simulation = Simulation(with_initial(self.task.config))
        self.simulation.load_state(state)

    @property
    def steps(self) -> int:
        return self.simulation.integrator.iteration

    @property
    def progress(self) -> float:
        """Fraction of ``t_end`` simulated."""
        return min(1.0, self.simulation.time / self.task.config.t_end)

    @property
    def outcome(self) -> str:
        return self.simulation.report.outcome

    @property
    def reason(self) -> str:
        return self.simulation.report.reason

    def advance(self, wall_seconds=None, until_step=None) -> bool:
        """Integrate for at most ``wall_seconds`` or up to step ``until_step``; True if done."""
        simulation = self.simulation
        simulation.stop_wall_time = wall_seconds
        simulation.stop_iteration = until_step
        if simulation.stop_requested:
            return False
        simulation.run()  # a budget stop is no part of the physics: run() continues it
        return simulation.finished

    def interrupt(self) -> None:
        """Stop after the current step (safe to call from a signal handler)."""
        self.simulation.request_stop()

    def checkpoint(self) -> None:
        write_checkpoint(self._checkpoint, self.simulation.state(), self.task.task_id,
                         self.task.config.as_dict())

    def finish(self) -> None:
        """Write the sealed summary, then the run file (the 'finished' mark), drop checkpoints.

        The summary carries the run file's SHA-256 (``store.integrity``), so either file
        damaged or missing later makes the task unfinished again, never silently different.
        """
        record = self.simulation.record()
        image = run_file_image(record)
        summary = dict(run_summary(record), task_id=self.task.task_id,
                       name=self.task.name)
        # tasks/NAME.json beside tasks/NAME.h5: the one sealing simulate --out also uses
        write_sealed_run(self.directory.result_path(self.task.name), image, summary)
        remove_checkpoints(self._checkpoint)



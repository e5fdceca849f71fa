"""One sweep task as a resumable job: a ``Simulation``, its checkpoints and its result files.

This is the only place where the runner (which knows no physics) meets the solver. Files of a
task ``NAME`` (``sweep.Task.name``, label plus identity) inside a sweep directory::

    tasks/NAME.json            run_summary() of the finished run (parameters, observables, cost,
                               outcome, and whatever fields results.run_summary adds)
    tasks/NAME.h5              results.write_run(): series, final state, attributes. Written
                               last: its existence marks the task as finished.
    checkpoints/NAME.ckpt.h5   newest checkpoint of an unfinished task (and ..._prev.h5)
"""
import json
import logging
import os

from ..store.atomic import write_text_atomically
from ..store.checkpoint import load_newest, previous_path, remove_checkpoints, write_checkpoint
from ..store.runfile import run_summary, write_run
from ..simulation.solver import Simulation

logger = logging.getLogger(__name__)


def result_path(directory: str, task) -> str:
    return os.path.join(directory, "tasks", f"{task.name}.h5")


def summary_path(directory: str, task) -> str:
    return os.path.join(directory, "tasks", f"{task.name}.json")


def checkpoint_path(directory: str, task) -> str:
    return os.path.join(directory, "checkpoints", f"{task.name}.ckpt.h5")


def is_finished(directory: str, task) -> bool:
    return os.path.exists(result_path(directory, task))


def clean_directory(directory: str, tasks) -> int:
    """Remove what a killed run can leave behind; returns how many files went.

    Temporary files of interrupted atomic writes (``.NAME.tmpPID``), and checkpoints of tasks
    that finished (a kill between writing the result and deleting both checkpoints). Call it
    before any rank starts writing.
    """
    removed = 0
    for sub in ("tasks", "checkpoints"):
        folder = os.path.join(directory, sub)
        for entry in os.listdir(folder) if os.path.isdir(folder) else ():
            if entry.startswith(".") and ".tmp" in entry:
                os.remove(os.path.join(folder, entry))
                removed += 1
    for task in tasks:
        if is_finished(directory, task):
            path = checkpoint_path(directory, task)
            for candidate in (path, previous_path(path)):
                if os.path.exists(candidate):
                    os.remove(candidate)
                    removed += 1
    if removed:
        logger.info("removed %d leftover file(s) of an interrupted run", removed)
    return removed


class SimulationJob:
    """A task's simulation, continued from its newest valid checkpoint if there is one.

    Parameters
    ----------
    task : sweep.Task
    directory : str
        The sweep directory.
    """

    def __init__(self, task, directory: str):
        self.task, self.directory = task, directory
        self.simulation = Simulation(task.config)
        self._interrupted = False
        self._checkpoint = checkpoint_path(directory, task)
        state, used = load_newest(self._checkpoint, task.task_id)
        self.resumed_from = used
        if state is not None:
            self.simulation.load_state(state)
            logger.info("%s: continuing from %s at t = %.6g tau_c, step %d", task.name, used,
                        self.simulation.time, self.simulation.integrator.iteration)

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
        if self._interrupted:
            return False
        simulation.run()  # a budget stop is no part of the physics: run() continues it
        return simulation.finished

    def interrupt(self) -> None:
        """Stop after the current step (safe to call from a signal handler)."""
        self._interrupted = True
        self.simulation.stop_iteration = 0

    def checkpoint(self) -> None:
        write_checkpoint(self._checkpoint, self.simulation.state(), self.task.task_id,
                         self.task.config.as_dict())

    def finish(self) -> None:
        """Write the summary, then the result file (the 'finished' mark), drop checkpoints."""
        summary = dict(run_summary(self.simulation), task_id=self.task.task_id,
                       name=self.task.name)
        write_text_atomically(summary_path(self.directory, self.task),
                               json.dumps(summary, indent=1, default=_jsonable) + "\n")
        write_run(result_path(self.directory, self.task), self.simulation)
        remove_checkpoints(self._checkpoint)


def _jsonable(value):
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")

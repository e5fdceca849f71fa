"""The runner without MPI (comm=None): step-interval checkpoints, a signal mid-task, restart."""
import json
import os
import signal

import h5py
import numpy as np

from filsed_mpi.sweep import runner
from filsed_mpi.sweep.spec import parse_sweep
from filsed_mpi.store.checkpoint import previous_path
from filsed_mpi.store.integrity import seal
from filsed_mpi.store.sweepdir import SweepDirectory
from filsed_mpi.sweep.job import SimulationJob

SWEEP = """
[sweep]
scenes = ["III"]
B = [10, 100]
d = [0.5]
t_end = 0.6
[run]
N = 10
dt = 0.02
[checkpoint]
every_steps = 7
"""


def _run(directory, make_job=None):
    sweep = parse_sweep(SWEEP)
    return sweep, runner.run_tasks(
        list(sweep.tasks), make_job or (lambda task: SimulationJob(task, directory)),
        is_done=lambda task: SweepDirectory(directory).is_finished(task.name), comm=None,
        checkpoint_steps=sweep.checkpoint_steps, progress_stream=open(os.devnull, "w"))


def test_every_steps_checkpoints_and_a_signal_stops_with_75_then_restart_is_identical(
        tmp_path):
    reference_dir, interrupted_dir = str(tmp_path / "ref"), str(tmp_path / "int")
    sweep, outcome = _run(reference_dir)
    assert outcome["status"] == 0 and len(outcome["computed"]) == 2

    class SignalAfterFirstCheckpoint(SimulationJob):
        def checkpoint(self):
            super().checkpoint()
            os.kill(os.getpid(), signal.SIGUSR1)  # as a batch system would, mid-task

    _, stopped = _run(interrupted_dir, lambda task: SignalAfterFirstCheckpoint(
        task, interrupted_dir))
    assert stopped["status"] == runner.EXIT_INTERRUPTED
    assert signal.getsignal(signal.SIGUSR1) is signal.SIG_DFL  # handlers restored
    first = sweep.tasks[0]
    folder = SweepDirectory(interrupted_dir)
    assert not folder.is_finished(first.name)
    assert os.path.exists(folder.checkpoint_path(first.name))
    _, resumed = _run(interrupted_dir)
    assert resumed["status"] == 0 and resumed["computed"] == [t.name for t in sweep.tasks]
    for task in sweep.tasks:
        with h5py.File(os.path.join(reference_dir, "tasks", f"{task.name}.h5")) as x, \
                h5py.File(os.path.join(interrupted_dir, "tasks", f"{task.name}.h5")) as y:
            for name in x["timeseries"]:
                np.testing.assert_array_equal(x["timeseries"][name][()],
                                              y["timeseries"][name][()])
            np.testing.assert_array_equal(x["final/positions"][()], y["final/positions"][()])
            assert x.attrs["steps"] == y.attrs["steps"] and x.attrs["reason"] == y.attrs["reason"]


def test_leftovers_of_a_killed_run_are_cleaned(tmp_path):
    folder = SweepDirectory(tmp_path)
    sweep = parse_sweep(SWEEP)
    done, running = sweep.tasks
    os.makedirs(folder.file("tasks"))
    image = b"the run file of a finished task"  # finished means: sealed and verified
    with open(folder.summary_path(done.name), "w") as handle:
        json.dump(seal({"name": done.name}, image), handle)
    with open(folder.result_path(done.name), "wb") as handle:
        handle.write(image)
    assert folder.is_finished(done.name)
    for path in (previous_path(folder.checkpoint_path(done.name)),
                 folder.checkpoint_path(running.name),
                 folder.file("checkpoints", ".x.ckpt.h5.tmp123")):
        os.makedirs(os.path.dirname(path), exist_ok=True)
        open(path, "w").close()
    assert folder.clean(task.name for task in sweep.tasks) == 2
    assert sorted(os.listdir(folder.file("checkpoints"))) == [
        os.path.basename(folder.checkpoint_path(running.name))]


def _gathered(directory):
    """``results.csv`` and ``results.h5`` of a directory that ``_run`` filled (its manifest
    written as ``run`` writes it), the run's wall-clock and seconds columns blanked (they are
    no result)."""
    import csv
    import io

    from filsed_mpi.analysis.table import gather
    from filsed_mpi.sweep.campaign import manifest

    folder = SweepDirectory(directory)
    folder.create(manifest(parse_sweep(SWEEP)), SWEEP)
    table = gather(directory)
    rows = list(csv.reader(io.StringIO(open(folder.table_csv).read())))
    # the wall clock and the seconds counters (mobility products, preconditioner, contacts):
    # what a run cost, not what it computed
    timing = [k for k, name in enumerate(rows[0]) if name == "wall_time_s" or "seconds" in name]
    assert len(timing) >= 4
    for row in rows[1:]:
        for k in timing:
            row[k] = ""
    return rows, table


def test_a_killed_and_resumed_sweep_gathers_the_uninterrupted_table(tmp_path):
    """Issue 22, item 8: the resumed run read its series back in the checkpoint's alphabetical
    order, so its summary (and the table's columns v_1, v_2, separation ...) came in another
    order than the uninterrupted run's."""
    reference_dir, interrupted_dir = str(tmp_path / "ref"), str(tmp_path / "int")
    _run(reference_dir)

    class SignalAfterFirstCheckpoint(SimulationJob):
        def checkpoint(self):
            super().checkpoint()
            os.kill(os.getpid(), signal.SIGUSR1)

    assert _run(interrupted_dir, lambda task: SignalAfterFirstCheckpoint(
        task, interrupted_dir))[1]["status"] == runner.EXIT_INTERRUPTED
    assert _run(interrupted_dir)[1]["status"] == 0
    reference, table = _gathered(reference_dir)
    resumed, _ = _gathered(interrupted_dir)
    assert "separation" in table.columns and "v_2" in table.columns
    assert resumed[0] == reference[0]  # the header: same columns in the same order
    assert resumed == reference
    for task in parse_sweep(SWEEP).tasks:  # the summaries too, key for key
        x, y = (SweepDirectory(d).read_summary(task.name) for d in (reference_dir,
                                                                     interrupted_dir))
        assert list(x["observables"]) == list(y["observables"])
        assert list(x["errors"]) == list(y["errors"])


def test_the_table_does_not_depend_on_the_order_of_a_summary(tmp_path):
    """A summary written by older code after a resume (keys in alphabetical order) gives the
    same results.csv and results.h5, byte for byte, as the uninterrupted run's."""
    directory = str(tmp_path / "ref")
    _run(directory)
    folder = SweepDirectory(directory)
    _gathered(directory)
    before = [open(path, "rb").read() for path in (folder.table_csv, folder.table_h5)]
    for task in parse_sweep(SWEEP).tasks:
        path = folder.summary_path(task.name)
        summary = json.load(open(path))
        for key in ("observables", "errors", "units"):  # as a resumed run wrote them
            summary[key] = dict(sorted(summary[key].items()))
        with open(path, "w") as handle:  # (the seal is over sorted keys: still valid)
            json.dump(summary, handle, indent=1)
        assert folder.verify(task.name) is None
    _gathered(directory)
    after = [open(path, "rb").read() for path in (folder.table_csv, folder.table_h5)]
    assert after[0] == before[0]
    assert after[1] == before[1]

"""The sweep runner under mpirun (launched from serial pytest): identical results on any number
of ranks, restarts after SIGKILL/SIGTERM/SIGUSR1 identical to an uninterrupted run, corrupt
checkpoints survived, failed tasks recorded, dead ranks ending the job."""
import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from mpi_helpers import kill_session, run_mpi

from filsed_mpi.sweep.spec import default_sweep

pytestmark = pytest.mark.mpi  # every test here launches mpirun

#: 9 tiny tasks; the single filament runs the inertial scheme at a step 10^4 too large, which
#: fails legitimately (SHAKE does not converge): the documented way to inject a failed task.
TINY = """
[sweep]
scenes = ["single", "I", "III"]
B = [10, 100]
d = [0.3, 0.6]
t_end = 1.0
[run]
N = 10
dt = 0.02
[scene.single]
B = [10]
integrator = "inertial"
dt = 0.01
"""

#: 8 tasks of about a second each, checkpointed 4 times a second: long enough to interrupt.
LONG = """
[sweep]
scenes = ["I", "II"]
B = [10, 1000]
d = [0.5, 1.0]
t_end = 10.0
[run]
N = 30
dt = 0.01
[checkpoint]
every = "0.25s"
"""

SECONDS = {"product_seconds", "preconditioner_seconds", "contact_seconds"}  # cost counters
IGNORED_ATTRIBUTES = {"wall_time_s", "created", "code_version"} | SECONDS
IGNORED_COLUMNS = {"wall_time_s", "code_version"} | SECONDS


def _sweep(tmp_path, name, text):
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def _physics(directory):
    """Every array and attribute of every task result, except wall times and versions."""
    out = {}
    for path in sorted(Path(directory, "tasks").glob("*.h5")):
        with h5py.File(path, "r") as h5:
            entry = {f"@{k}": str(v) for k, v in h5.attrs.items() if k not in IGNORED_ATTRIBUTES}
            h5.visititems(lambda key, item: entry.__setitem__(key, item[()])
                          if isinstance(item, h5py.Dataset) else None)
        out[path.name] = entry
    return out


def assert_identical(a, b):
    left, right = _physics(a), _physics(b)
    assert sorted(left) == sorted(right)
    for name in left:
        assert sorted(left[name]) == sorted(right[name]), name
        for key, value in left[name].items():
            if isinstance(value, np.ndarray):
                np.testing.assert_array_equal(value, right[name][key], err_msg=f"{name} {key}")
            else:
                assert value == right[name][key], (name, key)
    assert _table(a) == _table(b)


def _table(directory):
    with open(Path(directory, "results.csv")) as handle:
        return [{k: v for k, v in row.items() if k not in IGNORED_COLUMNS}
                for row in csv.DictReader(handle)]


def _start(ranks, arguments, tmp_path):
    command = ["mpirun", "-n", str(ranks), sys.executable, *arguments]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path, start_new_session=True)


def _wait_until(condition, process, timeout=90):
    start = time.monotonic()
    while not condition():
        assert process.poll() is None, "the sweep ended before it could be interrupted"
        assert time.monotonic() - start < timeout, "condition not reached"
        time.sleep(0.05)


def _mid_sweep(directory):
    """At least one task finished and at least one checkpoint of a running task written."""
    def condition():
        finished = list(Path(directory, "tasks").glob("*.h5")) if Path(directory).exists() else []
        checkpoints = (list(Path(directory, "checkpoints").glob("*.ckpt.h5"))
                       if Path(directory).exists() else [])
        return finished and checkpoints
    return condition


def _communicate(process, timeout=120):
    try:
        return process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        kill_session(process.pid)
        raise


def _logs(directory):
    return "".join(p.read_text() for p in sorted(Path(directory, "logs").glob("*.log")))


@pytest.fixture(scope="module")
def long_reference(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("reference")
    sweep = _sweep(tmp_path, "long", LONG)
    result = run_mpi(2, ["-m", "filsed_mpi", "run", str(sweep), "--out", "ref"], cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    return tmp_path / "ref"


def test_same_results_on_1_2_and_3_ranks_and_a_failed_task_is_recorded(tmp_path):
    sweep = _sweep(tmp_path, "tiny", TINY)
    serial = subprocess.run([sys.executable, "-m", "filsed_mpi", "run", str(sweep), "--out",
                             "r1"], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert serial.returncode == 0, serial.stderr
    for ranks in (2, 3):
        result = run_mpi(ranks, ["-m", "filsed_mpi", "run", str(sweep), "--out", f"r{ranks}"],
                         cwd=tmp_path)
        assert result.returncode == 0, result.stderr
        assert "9 tasks gathered" in result.stdout
        assert_identical(tmp_path / "r1", tmp_path / f"r{ranks}")
    rows = {row["name"]: row for row in _table(tmp_path / "r3")}
    assert len(rows) == 9
    failed = [row for row in rows.values() if row["outcome"] == "failed"]
    assert len(failed) == 1 and failed[0]["scene"] == "single"
    assert "SHAKE" in failed[0]["reason"]
    assert all(row["outcome"] in ("completed", "collide") for row in rows.values()
               if row["scene"] != "single")
    with h5py.File(tmp_path / "r3" / "results.h5", "r") as h5:
        assert h5["table/B"].shape == (9,)
        assert h5["table/A_1"].attrs["units"] == "L"
    assert sorted(p.name for p in (tmp_path / "r3" / "logs").iterdir()) == [
        "rank0.log", "rank1.log", "rank2.log"]
    # running the same sweep again resumes: nothing to do, same table
    again = run_mpi(2, ["-m", "filsed_mpi", "run", str(sweep), "--out", "r2"], cwd=tmp_path)
    assert again.returncode == 0 and "0 of them unfinished" in _logs(tmp_path / "r2")


def test_a_different_sweep_in_the_same_directory_is_refused(tmp_path):
    first = _sweep(tmp_path, "tiny", TINY)
    subprocess.run([sys.executable, "-m", "filsed_mpi", "run", str(first), "--out", "out"],
                   capture_output=True, cwd=tmp_path, timeout=120, check=True)
    before = sorted(p.name for p in (tmp_path / "out").rglob("*"))
    second = _sweep(tmp_path, "other", TINY.replace("B = [10, 100]", "B = [10, 200]"))
    result = run_mpi(2, ["-m", "filsed_mpi", "run", str(second), "--out", "out"], cwd=tmp_path)
    assert result.returncode == 2
    assert "holds a different sweep" in result.stderr and "B200" in result.stderr
    assert sorted(p.name for p in (tmp_path / "out").rglob("*")) == before


def test_a_bad_sweep_under_mpirun_is_refused_once_before_any_work(tmp_path):
    sweep = _sweep(tmp_path, "bad", TINY.replace("N = 10", "N = 10\nrtoll = 1e-8"))
    result = run_mpi(2, ["-m", "filsed_mpi", "run", str(sweep), "--out", "out"], cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.count("bad.toml: run.rtoll: unknown key") == 1  # rank 0 says it
    assert not (tmp_path / "out").exists()


def test_sigkill_mid_sweep_then_resume_on_3_ranks_is_identical(tmp_path, long_reference):
    sweep = _sweep(tmp_path, "long", LONG)
    process = _start(2, ["-m", "filsed_mpi", "run", str(sweep), "--out", "out"], tmp_path)
    _wait_until(_mid_sweep(tmp_path / "out"), process)
    kill_session(process.pid)  # mpirun and every rank at once: a node crash
    process.communicate()
    time.sleep(0.2)
    finished = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns)
                for p in (tmp_path / "out" / "tasks").glob("*.h5")}
    assert 0 < len(finished) < 8
    result = run_mpi(3, ["-m", "filsed_mpi", "resume", "out"], cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert_identical(long_reference, tmp_path / "out")
    for name, identity in finished.items():  # finished tasks are not computed again
        path = tmp_path / "out" / "tasks" / name
        assert (path.stat().st_ino, path.stat().st_mtime_ns) == identity
    logs = _logs(tmp_path / "out")
    assert f"{8 - len(finished)} of them unfinished" in logs
    assert "continuing from" in logs
    assert not list((tmp_path / "out" / "checkpoints").iterdir())  # leftovers cleaned too
    assert not [p for p in (tmp_path / "out" / "tasks").iterdir() if p.name.startswith(".")]


def test_sigterm_checkpoints_and_exits_then_resume_survives_a_corrupt_checkpoint(
        tmp_path, long_reference):
    sweep = _sweep(tmp_path, "long", LONG)
    process = _start(2, ["-m", "filsed_mpi", "run", str(sweep), "--out", "out"], tmp_path)
    _wait_until(lambda: _mid_sweep(tmp_path / "out")()
                and list((tmp_path / "out" / "checkpoints").glob("*.ckpt_prev.h5")), process)
    start = time.monotonic()
    process.send_signal(signal.SIGTERM)
    out, err = _communicate(process, timeout=60)
    assert time.monotonic() - start < 10
    # mpirun itself returns 1 on SIGTERM; the ranks exit 75 after checkpointing (docs/clusters.md)
    assert process.returncode != 0
    logs = _logs(tmp_path / "out")
    assert "stopping" in logs and "exit status 75" in logs
    status = subprocess.run([sys.executable, "-m", "filsed_mpi", "status", "out"],
                            capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert status.returncode == 75 and "unfinished" in status.stdout
    with_previous = [path for path in sorted((tmp_path / "out" / "checkpoints").glob("*.ckpt.h5"))
                     if Path(str(path).replace(".ckpt.h5", ".ckpt_prev.h5")).exists()]
    assert with_previous
    newest = with_previous[0]
    with open(newest, "r+b") as handle:  # truncate the newest: the _prev one must be used
        handle.truncate(os.path.getsize(newest) // 3)
    result = subprocess.run([sys.executable, "-m", "filsed_mpi", "resume", "out"],
                            capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "ignoring checkpoint" in result.stderr and "ckpt_prev.h5" in _logs(tmp_path / "out")
    assert_identical(long_reference, tmp_path / "out")


def test_default_sweep_stops_on_sigusr1_with_status_75(tmp_path):
    process = _start(2, ["-m", "filsed_mpi", "default"], tmp_path)
    directory = tmp_path / "filsed-default"
    _wait_until(lambda: (directory / "logs" / "rank1.log").exists()
                and "start" in (directory / "logs" / "rank1.log").read_text(), process)
    time.sleep(1.0)
    process.send_signal(signal.SIGUSR1)  # mpirun forwards SIGUSR1 to every rank
    out, err = _communicate(process, timeout=60)
    assert process.returncode == 75, err
    assert "resume" in err
    manifest = json.loads((directory / "sweep.json").read_text())
    assert sorted(manifest["tasks"]) == sorted(default_sweep().task_ids())
    assert len(list((directory / "checkpoints").glob("*.ckpt.h5"))) >= 1
    assert "tasks done" in out


KILL_RANK_1 = """
import os, signal, sys, threading
from mpi4py import MPI
from filsed_mpi.__main__ import abort_on_exception, main
if MPI.COMM_WORLD.Get_rank() == 1:
    threading.Timer(2.0, lambda: os.kill(os.getpid(), signal.SIGKILL)).start()
sys.exit(abort_on_exception(lambda: main(["run", sys.argv[1], "--out", "out"])))
"""

RAISE_ON_RANK_1 = """
import sys
from mpi4py import MPI
from filsed_mpi.sweep import job as task
from filsed_mpi.__main__ import abort_on_exception, main

if MPI.COMM_WORLD.Get_rank() == 1:
    def advance(self, **budget):
        raise RuntimeError("injected failure")
    task.SimulationJob.advance = advance
sys.exit(abort_on_exception(lambda: main(["run", sys.argv[1], "--out", "out"])))
"""


@pytest.mark.parametrize("script", [KILL_RANK_1, RAISE_ON_RANK_1], ids=["killed", "raises"])
def test_one_rank_dying_ends_the_job_within_seconds(tmp_path, script):
    sweep = _sweep(tmp_path, "long", LONG)
    start = time.monotonic()
    result = run_mpi(2, ["-c", script, str(sweep)], cwd=tmp_path, timeout=60)
    elapsed = time.monotonic() - start
    assert result.returncode != 0
    assert elapsed < 30
    if script is RAISE_ON_RANK_1:
        assert re.search(r"unhandled exception on rank 1 in task II?-B", result.stderr)
        assert "injected failure" in result.stderr

"""Fault injection: damaged files, hostile inputs and concurrent runs are detected and answered.

Random damage uses fixed seeds, so every run tries the same cases. Each class of damage is
applied to real files written by the package: bit flips anywhere in the file, truncation to
any length. A damaged file must be refused (and, for a checkpoint, ``_prev`` used) or read back
exactly as written; nothing may be read back changed, and no exception other than the
package's own may escape. The figures (tried / refused / read back intact per class) are in
docs/clusters.md, "Trust nothing on disk".
"""
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from filsed_mpi.simulation.config import SimulationConfig
from filsed_mpi.simulation.solver import Simulation
from filsed_mpi.store.checkpoint import CheckpointError, load_checkpoint, load_newest, \
    write_checkpoint

CONFIG = SimulationConfig(scene="III", d=0.3, B=50.0, N=10, dt=0.02, t_end=0.6)
#: Damaged copies tried per class and file kind (fast: files, not sweeps).
CASES = 150


def _damaged_copies(path, directory, seed, count=CASES):
    """``count`` damaged copies of ``path``: half bit flips (1-8 bits), half truncations."""
    data = open(path, "rb").read()
    rng = np.random.default_rng(seed)
    for k in range(count):
        damaged = bytearray(data)
        if k % 2 == 0:
            kind = "flip"
            for _ in range(int(rng.integers(1, 9))):
                position = int(rng.integers(len(damaged)))
                damaged[position] ^= 1 << int(rng.integers(8))
        else:
            kind = "truncate"
            damaged = damaged[:int(rng.integers(len(damaged)))]
        target = os.path.join(directory, f"damaged{k}.h5")
        with open(target, "wb") as handle:
            handle.write(bytes(damaged))
        yield kind, target, bytes(damaged) == data


def _stopped(iteration):
    simulation = Simulation(CONFIG, stop_iteration=iteration)
    simulation.run()
    return simulation


def _equal(x, y):
    x, y = np.asarray(x), np.asarray(y)
    if x.dtype.kind in "fc" and y.dtype.kind in "fc":
        return x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True)
    return x.dtype == y.dtype and np.array_equal(x, y)


def _same_state(a, b):
    """Bitwise the same state: keys, dtypes and values (NaN placeholders equal)."""
    return set(a) == set(b) and all(_equal(a[k], b[k]) for k in a)


def test_damaged_checkpoints_are_refused_or_read_back_exactly(tmp_path):
    path = str(tmp_path / "t.ckpt.h5")
    simulation = _stopped(11)
    write_checkpoint(path, simulation.state(), "abc123", CONFIG.as_dict())
    original = load_checkpoint(path, "abc123")
    tally = {}
    for kind, damaged, unchanged in _damaged_copies(path, tmp_path, seed=1):
        try:
            state = load_checkpoint(damaged, "abc123")
        except CheckpointError:
            verdict = "refused"
        else:
            # a flip in padding or in an unused byte leaves the state intact: it must be equal
            assert _same_state(state, original), f"{kind} read back changed"
            verdict = "intact"
        tally[kind, verdict] = tally.get((kind, verdict), 0) + 1
    assert sum(tally.values()) == CASES
    assert tally.get(("truncate", "refused"), 0) >= CASES // 2 - 2  # (a cut after the end)


def test_a_damaged_newest_checkpoint_falls_back_to_prev_whatever_the_damage(tmp_path):
    """Every damaged newest checkpoint: ``load_newest`` gives the intact ``_prev`` or the
    newest intact state, never an exception (72 of 1541 crashed before: RuntimeError)."""
    older, newer = _stopped(5), _stopped(11)
    good = str(tmp_path / "good.ckpt.h5")
    write_checkpoint(good, older.state(), "abc123", CONFIG.as_dict())
    write_checkpoint(good, newer.state(), "abc123", CONFIG.as_dict())
    newest = load_checkpoint(good, "abc123")
    previous = load_checkpoint(str(tmp_path / "good.ckpt_prev.h5"), "abc123")
    work = tmp_path / "work"
    work.mkdir()
    outcomes = {"prev": 0, "newest": 0}
    for kind, damaged, _ in _damaged_copies(good, tmp_path, seed=2):
        path = str(work / "t.ckpt.h5")
        shutil.copy(damaged, path)
        shutil.copy(str(tmp_path / "good.ckpt_prev.h5"), str(work / "t.ckpt_prev.h5"))
        restored = []
        state, used = load_newest(path, "abc123",
                                  apply=lambda s: restored.append(Simulation(CONFIG)
                                                                  .load_state(s)))
        assert state is not None and restored
        if used.endswith("_prev.h5"):
            assert _same_state(state, previous)
            outcomes["prev"] += 1
        else:
            assert _same_state(state, newest)
            outcomes["newest"] += 1
    assert outcomes["prev"] > CASES // 2


def test_a_checkpoint_that_verifies_but_does_not_restore_falls_back(tmp_path):
    path = str(tmp_path / "t.ckpt.h5")
    simulation = _stopped(5)
    write_checkpoint(path, simulation.state(), "abc123", CONFIG.as_dict())
    state = dict(simulation.state())
    del state["solver/next_output"]  # written by another code version, say
    write_checkpoint(path, state, "abc123", CONFIG.as_dict())

    def restore(s):
        Simulation(CONFIG).load_state(s)

    loaded, used = load_newest(path, "abc123", apply=restore)
    assert used.endswith("_prev.h5") and "solver/next_output" in loaded


# ---------------------------------------------------------------------------------------------
# the sweep directory: a lock, and what a killed run leaves

SLOW_SWEEP = """
[sweep]
scenes = ["single"]
B = [10, 100]
t_end = 2
[run]
N = 10
dt = 1e-4
"""


def _filsed(*arguments, cwd, timeout=120):
    return subprocess.run([sys.executable, "-m", "filsed_mpi", *arguments], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def test_a_second_run_on_a_live_directory_is_refused_naming_the_holder(tmp_path):
    (tmp_path / "s.toml").write_text(SLOW_SWEEP)
    first = subprocess.Popen([sys.executable, "-m", "filsed_mpi", "run", "s.toml", "--out",
                              "out"], cwd=tmp_path, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / "out" / "sweep.json").exists():
            assert time.monotonic() < deadline and first.poll() is None
            time.sleep(0.1)
        for command in (["run", "s.toml", "--out", "out"], ["resume", "out"]):
            second = _filsed(*command, cwd=tmp_path)
            assert second.returncode == 2, second.stderr
            lines = second.stderr.strip().splitlines()
            assert len(lines) == 1 and f"pid {first.pid}" in lines[0] and "host" in lines[0]
            assert lines[0].startswith(f"filsed_mpi {command[0]}: error:")
        logs = list((tmp_path / "out" / "logs").iterdir())
        assert [p.name for p in logs] == ["rank0.log"]
        first.kill()  # kill -9: the kernel drops the flock with the process
        first.wait()
        again = _filsed("resume", "out", cwd=tmp_path, timeout=300)
        assert again.returncode == 0, again.stderr
    finally:
        if first.poll() is None:
            first.kill()


def test_a_directory_killed_before_its_manifest_is_taken(tmp_path):
    (tmp_path / "s.toml").write_text(SLOW_SWEEP.replace("dt = 1e-4", "dt = 0.01"))
    out = tmp_path / "out"
    for sub in ("tasks", "checkpoints", "logs"):
        (out / sub).mkdir(parents=True)
    (out / ".lock").write_text("")
    (out / ".sweep.json.tmp4242").write_text("{")
    result = _filsed("run", "s.toml", "--out", "out", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert json.loads((out / "sweep.json").read_text())["tasks"]
    assert not (out / ".sweep.json.tmp4242").exists()


def test_a_directory_with_foreign_files_is_still_refused(tmp_path):
    (tmp_path / "s.toml").write_text(SLOW_SWEEP)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "thesis.tex").write_text("mine")
    result = _filsed("run", "s.toml", "--out", "out", cwd=tmp_path)
    assert result.returncode == 2 and "not empty" in result.stderr
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["thesis.tex"]


# ---------------------------------------------------------------------------------------------
# sweep files: limits checked before anything is built

@pytest.mark.parametrize("table,key,fragment", [
    ('B = { log_from = 0.1, log_to = 1e4, count = 1000000000000 }', "sweep.B.count",
     "<= 100000"),
    ('B = { log_from = 0.1, log_to = 1e4, count = 10000000 }', "sweep.B.count", "<= 100000"),
    ('B = { log_from = 0.1, log_to = 1e4, count = 400 }\nd = { from = 0.2, to = 2, count = 400 }',
     "sweep", "describes 160000 tasks"),
])
def test_huge_sweeps_are_refused_at_once(table, key, fragment):
    from filsed_mpi.sweep.spec import SweepError, parse_sweep

    text = f'[sweep]\nscenes = ["III"]\n{table}\n' + ("" if "d =" in table else "d = [0.5]\n")
    started = time.perf_counter()
    with pytest.raises(SweepError) as error:
        parse_sweep(text)
    assert time.perf_counter() - started < 1.0  # nothing was built (it took 10-30 s before)
    assert error.value.key == key and fragment in str(error.value)


@pytest.mark.parametrize("text,key", [
    ('[sweep]\nscenes = ["single"]\nB = [1]\n[checkpoint]\nevery = 1e-300\n', "checkpoint.every"),
    ('[sweep]\nscenes = ["single"]\nB = [1]\n[checkpoint]\nevery = "90d"\n', "checkpoint.every"),
    ('[sweep]\nscenes = ["single"]\nB = [1]\n[scene.single]\nd = [0.5]\n', "scene.single.d"),
    ('[sweep]\nscenes = ["single"]\nB = [1]\n[scene.single]\npin_separation = true\n',
     "scene.single.pin_separation"),
])
def test_sweep_values_that_would_hang_or_be_ignored_are_refused(text, key):
    from filsed_mpi.sweep.spec import SweepError, parse_sweep

    with pytest.raises(SweepError) as error:
        parse_sweep(text)
    assert error.value.key == key


# ---------------------------------------------------------------------------------------------
# signals outside the work loop

SIGNAL_DURING = """
import os, signal, sys
from filsed_mpi.__main__ import main
from filsed_mpi.sweep import campaign
from filsed_mpi.store.sweepdir import SweepDirectory
where = sys.argv[1]
if where == "gather":
    original = campaign._print_gathered
    def gathered(directory):
        os.kill(os.getpid(), signal.SIGUSR1)
        original(directory)
    campaign._print_gathered = gathered
else:
    original = SweepDirectory.create
    def create(self, *arguments):
        original(self, *arguments)
        os.kill(os.getpid(), signal.SIGUSR1)  # while the directory is being set up
    SweepDirectory.create = create
sys.exit(main(["run", "s.toml", "--out", "out"]))
"""


@pytest.mark.parametrize("where,status", [("gather", 0), ("start-up", 75)])
def test_a_stop_signal_outside_the_work_loop_leaves_a_consistent_directory(tmp_path, where,
                                                                          status):
    (tmp_path / "s.toml").write_text(SLOW_SWEEP.replace("dt = 1e-4", "dt = 0.01"))
    (tmp_path / "send_signal.py").write_text(SIGNAL_DURING)
    result = subprocess.run([sys.executable, "send_signal.py", where], cwd=tmp_path,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == status, result.stderr  # not 138, killed by SIGUSR1
    if where == "gather":
        assert (tmp_path / "out" / "results.csv").exists() and "nothing to resume" in \
            result.stderr
    else:
        assert "resume" in result.stderr
        again = _filsed("resume", "out", cwd=tmp_path)
        assert again.returncode == 0 and (tmp_path / "out" / "results.csv").exists()


# ---------------------------------------------------------------------------------------------
# finished results: sealed, verified, never trusted when damaged

def _finished_task(directory):
    """One finished task in a sweep directory through the real job: ``(folder, name)``."""
    from filsed_mpi.store.sweepdir import SweepDirectory
    from filsed_mpi.sweep.job import SimulationJob
    from filsed_mpi.sweep.spec import parse_sweep

    sweep = parse_sweep('[sweep]\nscenes = ["III"]\nB = [10]\nd = [0.5]\nt_end = 0.2\n'
                        '[run]\nN = 10\ndt = 0.02\n')
    task = sweep.tasks[0]
    folder = SweepDirectory(directory)
    job = SimulationJob(task, folder)
    assert job.advance()
    job.finish()
    assert folder.verify(task.name) is None and folder.is_finished(task.name)
    return folder, task.name


@pytest.mark.parametrize("which", ["result", "summary"])
def test_damaged_results_are_never_read_as_finished(tmp_path, which):
    """328 of 500 bit flips in a result file changed what was read back, unnoticed, before."""
    folder, name = _finished_task(tmp_path / "sweep")
    path = folder.result_path(name) if which == "result" else folder.summary_path(name)
    original = open(path, "rb").read()
    caught = 0
    for kind, damaged, unchanged in _damaged_copies(path, tmp_path, seed=3):
        shutil.copy(damaged, path)
        problem = folder.verify(name)
        assert (problem is None) == unchanged, (kind, problem)
        assert folder.is_finished(name) == unchanged
        caught += problem is not None
    open(path, "wb").write(original)
    assert folder.verify(name) is None and caught >= CASES - 2


def test_an_edited_outcome_a_deleted_or_a_truncated_file_is_caught(tmp_path):
    folder, name = _finished_task(tmp_path / "sweep")
    summary = open(folder.summary_path(name)).read()
    open(folder.summary_path(name), "w").write(summary.replace('"completed"', '"collide"'))
    assert "checksum mismatch" in folder.verify(name)
    open(folder.summary_path(name), "w").write(summary[:len(summary) // 2])
    assert "unreadable" in folder.verify(name)
    os.remove(folder.summary_path(name))
    assert "summary missing" in folder.verify(name) and not folder.is_finished(name)
    open(folder.summary_path(name), "w").write(summary)
    open(folder.result_path(name), "wb").truncate(0)
    assert "truncated" in folder.verify(name)
    os.remove(folder.result_path(name))
    assert folder.verify(name) == "run file missing"
    moved = folder.quarantine(name, "test")
    assert len(moved) == 1 and folder.verify(name) == "missing"


def test_summaries_are_strict_json(tmp_path):
    folder, name = _finished_task(tmp_path / "sweep")
    text = open(folder.summary_path(name)).read()
    assert "NaN" not in text and "Infinity" not in text
    summary = json.loads(text)
    assert summary["contact_time"] is None  # no contact: null, not NaN


@pytest.mark.parametrize("name", ["../../x/y", "/etc/passwd", ".hidden", "a/b", "", None, 7])
def test_unsafe_task_names_from_the_manifest_are_refused(tmp_path, name):
    from filsed_mpi.store.sweepdir import SweepDirectory, SweepDirectoryError

    folder = SweepDirectory(tmp_path)
    (tmp_path / "sweep.json").write_text(json.dumps(
        {"tasks": {"abc": {"name": name, "parameters": {}}}}))
    with pytest.raises(SweepDirectoryError):
        folder.read_manifest()
    with pytest.raises(SweepDirectoryError):
        folder.result_path(name)


@pytest.mark.parametrize("content", ["", "{", "{}", "[]", '{"tasks": {}}', '{"tasks": [1]}',
                                     '{"tasks": {"a": 1}}'])
def test_damaged_manifests_get_one_line_from_status_and_gather(tmp_path, content):
    (tmp_path / "sweep.json").write_text(content)
    for command in ("status", "gather"):
        result = _filsed(command, str(tmp_path), cwd=tmp_path)
        assert result.returncode == 2, result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and "sweep.json" in lines[0], result.stderr


# ---------------------------------------------------------------------------------------------
# numerics: exceptions become failed tasks, garbage is not "completed", absurd values refused

@pytest.mark.parametrize("arguments,option", [
    (["--B", "1e-15"], "--B"), (["--L", "1e-300"], "--L"), (["--L", "1e300"], "--L"),
    (["--t-end", "1e300"], "--t-end"), (["--dt", "1e-300"], "--dt"),
    (["--output-interval", "1e-300"], "--output-interval"),
    (["--t-end", "1000", "--dt", "1e-7"], "--dt"),
    (["--t-end", "1e5", "--output-interval", "1e-2"], "--output-interval"),
])
def test_values_that_crashed_or_hung_are_refused_in_one_line(arguments, option):
    started = time.perf_counter()
    result = _filsed("simulate", *arguments, cwd=".", timeout=60)
    assert result.returncode == 2 and time.perf_counter() - started < 30
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and option in lines[0] and "must be" in lines[0], result.stderr


def test_an_exception_inside_a_step_fails_the_run_not_the_process(monkeypatch):
    """A LinAlgError from the stiff filter used to abort the sweep forever. (The filter
    calls LAPACK's ``dpbsv`` itself: a banded matrix that is not positive definite comes back
    with ``info = 2``, which the filter raises as ``LinAlgError``.)"""
    from filsed_mpi.simulation.integrators import implicit

    def singular(banded, columns, **keywords):
        return banded, columns, 2

    monkeypatch.setattr(implicit, "dpbsv", singular)
    simulation = Simulation(SimulationConfig(scene="single", B=10.0, N=10, t_end=0.5))
    report = simulation.run()
    assert report.outcome == "failed" and "LinAlgError" in report.reason
    assert simulation.series.times  # the start is kept


def test_an_unexpected_exception_is_a_failed_run_with_its_place(monkeypatch):
    simulation = Simulation(SimulationConfig(scene="single", B=10.0, N=10, t_end=0.5))

    def broken(*arguments):
        raise KeyError("a bug")

    monkeypatch.setattr(simulation, "_step_toward_output", broken)
    report = simulation.run()
    assert report.outcome == "failed" and "KeyError" in report.reason and "test_faults" in \
        report.reason


def test_garbage_at_tiny_B_is_inaccurate_not_completed():
    """B = 1e-8 gave A = 7.5e-7 +- 7.7e-7 as 'completed' (A = 9.77e-4 B is 1e-11)."""
    good = Simulation(SimulationConfig(scene="single", B=1e-3, t_end=5.0)).run()
    bad = Simulation(SimulationConfig(scene="single", B=1e-6, t_end=5.0)).run()
    assert good.outcome == "completed"
    assert bad.outcome == "inaccurate" and "error estimate of A" in bad.reason


# ---------------------------------------------------------------------------------------------
# directory states and file-system errors, through the command line

FAST_SWEEP = SLOW_SWEEP.replace("dt = 1e-4", "dt = 0.01")


def test_a_deleted_summary_is_recomputed_not_looped_on(tmp_path):
    """With NAME.json deleted, status said 'work remains' forever while resume did nothing."""
    (tmp_path / "s.toml").write_text(FAST_SWEEP)
    assert _filsed("run", "s.toml", "--out", "out", cwd=tmp_path).returncode == 0
    summary = sorted((tmp_path / "out" / "tasks").glob("*.json"))[0]
    summary.unlink()
    status = _filsed("status", "out", cwd=tmp_path)
    assert status.returncode == 75 and "damaged" in status.stdout and summary.stem in status.stdout
    resumed = _filsed("resume", "out", cwd=tmp_path)
    assert resumed.returncode == 0 and summary.stem in resumed.stderr and summary.exists()
    assert _filsed("status", "out", cwd=tmp_path).returncode == 0
    assert list((tmp_path / "out" / "quarantine").glob(f"{summary.stem}.h5.*"))


def test_resume_refusals_are_labelled_resume(tmp_path):
    (tmp_path / "out").mkdir()
    result = _filsed("resume", "out", cwd=tmp_path)
    assert result.returncode == 2 and result.stderr.startswith("filsed_mpi resume: error:")


def test_run_into_an_existing_file_is_refused(tmp_path):
    (tmp_path / "s.toml").write_text(FAST_SWEEP)
    (tmp_path / "out").write_text("not a directory")
    result = _filsed("run", "s.toml", "--out", "out", cwd=tmp_path)
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
    assert "not a directory" in result.stderr


def _tmpfs(tmp_path, size):
    mount = tmp_path / "disk"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mount)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    return mount


@pytest.fixture
def small_disk(tmp_path):
    """A 64 kB tmpfs (root only); skipped where mounting is not allowed."""
    mount = _tmpfs(tmp_path, "64k")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], capture_output=True)


@pytest.fixture
def disk(tmp_path):
    """A 4 MB tmpfs that a test may remount read-only."""
    mount = _tmpfs(tmp_path, "4m")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def test_a_full_disk_is_one_line_naming_the_file(tmp_path, small_disk):
    (tmp_path / "s.toml").write_text(FAST_SWEEP.replace("B = [10, 100]",
                                                        "B = [10, 20, 30, 40, 50, 60]"))
    result = _filsed("run", "s.toml", "--out", str(small_disk / "out"), cwd=tmp_path)
    assert result.returncode == 1, result.stderr
    errors = [line for line in result.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and "no space left" in errors[0] and str(small_disk) in errors[0]
    assert "Traceback" not in result.stderr and "HDF5" not in result.stderr


def test_a_read_only_directory_is_one_line(tmp_path, disk):
    (tmp_path / "s.toml").write_text(FAST_SWEEP)
    out = disk / "out"
    assert _filsed("run", "s.toml", "--out", str(out), cwd=tmp_path).returncode == 0
    shutil.rmtree(out / "logs")
    subprocess.run(["mount", "-o", "remount,ro", str(disk)], check=True)
    result = _filsed("resume", str(out), cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "read-only" in lines[0], result.stderr


# ---------------------------------------------------------------------------------------------
# fuzz tables: mutated sweep files and command lines

BASE_SWEEP = """[sweep]
scenes = ["single", "III"]
B = { log_from = 1, log_to = 100, count = 3 }
d = [0.5, 1.0]
t_end = 1.0
pin_separation = [false, true]
[run]
N = 10
dt = 0.01
mobility = "rpy"
[checkpoint]
every = "30s"
[scene.III]
t_end = 2.0
"""
MUTANTS = ["0", "-1", "1e-300", "1e300", "nan", "inf", '"x"', "true", "[]", "{}", "[1, \"a\"]",
           "3.5", "100000000", '""', "[0.5, 0.5]", "{ from = 1 }"]


def test_mutated_sweep_files_are_accepted_or_refused_with_a_sweep_error():
    from filsed_mpi.sweep.spec import SweepError, parse_sweep

    rng = np.random.default_rng(5)
    lines = BASE_SWEEP.splitlines()
    tally = {"accepted": 0, "refused": 0}
    for _ in range(300):
        mutated = list(lines)
        for _ in range(int(rng.integers(1, 3))):
            k = int(rng.integers(len(mutated)))
            if "=" in mutated[k]:
                key = mutated[k].split("=", 1)[0]
                mutated[k] = f"{key}= {MUTANTS[int(rng.integers(len(MUTANTS)))]}"
            elif rng.random() < 0.5:
                mutated[k] = mutated[k].replace("]", "") if "]" in mutated[k] else "[bogus]"
        text = "\n".join(mutated) + "\n"
        try:
            sweep = parse_sweep(text)
        except SweepError as error:
            assert str(error).count("\n") == 0 and error.source
            tally["refused"] += 1
        else:
            assert sweep.tasks and all(t.config.validate() for t in sweep.tasks)
            tally["accepted"] += 1
    assert tally["refused"] > 100 and tally["accepted"] > 10


def test_mutated_command_lines_exit_0_or_2_without_a_traceback(capsys):
    from filsed_mpi.__main__ import main

    rng = np.random.default_rng(6)
    options = ["--B", "--N", "--d", "--t-end", "--dt", "--rtol", "--tilt", "--L", "--gamma0",
               "--output-interval", "--steric-strength", "--order", "--scene", "--mobility",
               "--integrator", "--contact", "--force", "--bead-mass"]
    values = ["0", "-1", "1e-300", "1e300", "nan", "inf", "x", "3", "0.5", "III", "rpy",
              "repel", "inertial", "2", ""]
    statuses = {}
    for _ in range(150):
        arguments = ["simulate", "--t-end", "0.02", "--N", "5"]
        for _ in range(int(rng.integers(1, 4))):
            arguments += [options[int(rng.integers(len(options)))],
                          values[int(rng.integers(len(values)))]]
        status = main(arguments)
        captured = capsys.readouterr()
        assert status in (0, 1, 2), arguments
        assert "Traceback" not in captured.err, arguments
        if status == 2:
            assert len(captured.err.strip().splitlines()) == 1, (arguments, captured.err)
        statuses[status] = statuses.get(status, 0) + 1
    assert statuses.get(2, 0) > 50


def test_out_through_a_symbolic_link_writes_the_target_and_keeps_the_link(tmp_path):
    """`os.replace` used to replace the link itself with the new file."""
    target = tmp_path / "results" / "run.h5"
    target.parent.mkdir()
    target.write_bytes(b"old")
    link = tmp_path / "latest.h5"
    link.symlink_to(target)
    result = _filsed("simulate", "--t-end", "0.02", "--N", "5", "--out", str(link), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert link.is_symlink() and target.read_bytes()[:4] == b"\x89HDF"


@pytest.mark.mpi
def test_a_usage_error_under_mpirun_is_one_line(tmp_path):
    """Every exit-2 message under mpirun came with ten lines of Open MPI boilerplate; the
    Makefile and job scripts run ``mpirun -q``."""
    (tmp_path / "bad.toml").write_text('[sweep]\nscenes = ["single"]\nB = [0]\n')
    result = subprocess.run(["mpirun", "-q", "-n", "2", sys.executable, "-m", "filsed_mpi",
                             "run", "bad.toml", "--out", "x"], cwd=tmp_path,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "filsed_mpi run: error: bad.toml: sweep.B: must be a finite number > 0 (got 0.0) "
        "(task single B=0)"]
    assert not (tmp_path / "x").exists()

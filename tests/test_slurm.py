"""The Slurm job scripts under a real one-node Slurm (``make test-slurm``, which runs
``jobs/slurm-setup.sh`` first): each script is submitted with a small sweep, preempted with
``scancel --signal=USR1 --batch`` once a checkpoint exists, requeues itself, resumes after
Slurm's requeue hold, and ends with results bitwise those of an uninterrupted run.

Skipped where Slurm does not answer; ``make test`` deselects these tests (``-m "not slurm"``).
Every wait is bounded; on a failure the job is cancelled and ``scontrol show job``, the job's
output, the rank logs and the tails of the slurmctld and slurmd logs are printed.
"""
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import pytest

from mpi_helpers import run_mpi
from test_runner_mpi import assert_identical

ROOT = Path(__file__).resolve().parent.parent

#: 8 tasks of 5-9 s each on this machine (about 50 s of work, 25 s on 2 ranks), checkpointed
#: every 2 s of wall time: long enough to preempt after the first checkpoint.
SWEEP = """
[sweep]
scenes = ["I", "II"]
B = [10, 100]
d = [0.5, 1.0]
t_end = 30.0
[run]
N = 30
dt = 0.01
[checkpoint]
every = "2s"
"""

RANKS = 2
#: Bounds of the waits, in seconds: the job starting and writing its first checkpoint; the
#: requeue (the checkpoint, plus mpirun's 2 x odls_base_sigkill_timeout); the whole job
#: (Slurm's requeue hold: 20 s on the cluster of jobs/slurm-setup.sh, 120 s by default).
START_TIMEOUT = 120
REQUEUE_TIMEOUT = 90
FINISH_TIMEOUT = 420
SLURM_LOGS = ("/var/log/slurm/slurmctld.log", "/var/log/slurm/slurmd.log")


def _slurm_answers():
    if not (shutil.which("sbatch") and shutil.which("sinfo")):
        return False
    try:
        return subprocess.run(["sinfo", "-h"], capture_output=True, timeout=20).returncode == 0
    except subprocess.TimeoutExpired:
        return False


pytestmark = [pytest.mark.slurm, pytest.mark.mpi]  # the reference and slurm.sh use mpirun


@pytest.fixture(scope="module", autouse=True)
def slurm():
    """Skip unless Slurm answers (asked only when these tests are selected, so a deselected
    collection, as in make test, never waits for a controller)."""
    if not _slurm_answers():
        pytest.skip("no Slurm answers here (make test-slurm sets one up as root)")


def _environment():
    """The job's environment: the sweep variables the scripts read, the interpreter of this
    test run, and this checkout on the import path (so a worktree's copy is the one tested)."""
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)
    return dict(os.environ, PY=sys.executable, PYTHONPATH=path, MAX_REQUEUES="3")


def _job(job_id):
    """``scontrol show job`` as a dict; empty once Slurm has forgotten the job."""
    result = subprocess.run(["scontrol", "-o", "show", "job", str(job_id)],
                            capture_output=True, text=True, timeout=30)
    if result.returncode != 0:
        return {}
    return dict(field.split("=", 1) for field in result.stdout.split() if "=" in field)


def _stamp(output, pattern):
    """The time of the first line of the job's output matching ``pattern`` (the scripts
    start their own lines with ``date -Is``)."""
    match = re.search(r"^(\S+) " + pattern, output, re.MULTILINE)
    return datetime.fromisoformat(match.group(1)) if match else None


class Job:
    """One submitted job: waits, diagnostics, cancellation."""

    def __init__(self, script, tmp_path, out):
        self.tmp_path, self.out = tmp_path, out
        self.output = tmp_path / "job.out"
        command = ["sbatch", "--parsable", f"--ntasks={RANKS}", "--time=10", "--requeue",
                   "--signal=B:USR1@60", f"--job-name=filsed-test-{script}",
                   f"--output={self.output}", f"--chdir={tmp_path}", "--export=ALL",
                   str(ROOT / "jobs" / script)]
        environment = dict(_environment(), SWEEP=str(tmp_path / "sweep.toml"), OUT=str(out))
        result = subprocess.run(command, capture_output=True, text=True, env=environment,
                                timeout=60)
        assert result.returncode == 0, f"sbatch failed: {result.stderr}"
        self.id = result.stdout.strip().split(";")[0]
        self.submitted = time.monotonic()

    def wait(self, condition, timeout, what):
        start = time.monotonic()
        while not condition():
            if time.monotonic() - start > timeout:
                raise AssertionError(f"job {self.id}: {what} not within {timeout} s")
            time.sleep(0.5)
        return time.monotonic()

    def state(self):
        return _job(self.id).get("JobState", "GONE")

    def text(self):
        return self.output.read_text() if self.output.exists() else ""

    def diagnostics(self):
        parts = [f"===== scontrol show job {self.id}",
                 subprocess.run(["scontrol", "show", "job", self.id], capture_output=True,
                                text=True, timeout=30).stdout,
                 f"===== {self.output}", self.text()]
        for log in sorted(Path(self.out, "logs").glob("*.log")):
            parts += [f"===== {log}", log.read_text()[-4000:]]
        for log in SLURM_LOGS:
            if os.path.exists(log):
                parts += [f"===== tail {log}", "".join(open(log).readlines()[-40:])]
        return "\n".join(parts)

    def cancel(self):
        subprocess.run(["scancel", self.id], capture_output=True, timeout=30)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The same sweep, uninterrupted, under plain mpirun (also warms the numba cache)."""
    tmp_path = tmp_path_factory.mktemp("reference")
    (tmp_path / "sweep.toml").write_text(SWEEP)
    result = run_mpi(RANKS, ["-m", "filsed_mpi", "run", "sweep.toml", "--out", "ref"],
                     timeout=300, cwd=tmp_path, env=_environment())
    assert result.returncode == 0, result.stderr
    return tmp_path / "ref"


def _checkpointed(out):
    return lambda: any(Path(out, "checkpoints").glob("*.ckpt.h5"))


SCRIPTS = ["slurm.sh", "slurm-srun.sh"]
FINAL_STATES = ("COMPLETED", "FAILED", "CANCELLED", "TIMEOUT", "GONE")


@pytest.mark.parametrize("script", SCRIPTS)
def test_preempted_job_requeues_itself_and_ends_bitwise_like_an_uninterrupted_run(
        script, tmp_path, reference):
    (tmp_path / "sweep.toml").write_text(SWEEP)
    out = tmp_path / "out"
    job = Job(script, tmp_path, out)
    try:
        running = job.wait(lambda: job.state() == "RUNNING" and _checkpointed(out)(),
                           START_TIMEOUT, "RUNNING with a checkpoint")
        finished_before = len(list((out / "tasks").glob("*.h5")))
        assert finished_before < 8, "the sweep ended before it could be preempted"
        subprocess.run(["scancel", "--signal=USR1", "--batch", job.id], check=True, timeout=30)
        signalled = time.monotonic()
        job.wait(lambda: int(_job(job.id).get("Restarts", 0)) >= 1, REQUEUE_TIMEOUT,
                 "requeued (Restarts=1)")
        requeued = time.monotonic()
        assert job.state() in ("PENDING", "REQUEUED", "RUNNING"), job.state()
        job.wait(lambda: job.state() in FINAL_STATES, FINISH_TIMEOUT,
                 "finished after the requeue")
        done = time.monotonic()
        info = _job(job.id)
        assert info.get("JobState") == "COMPLETED" and info.get("ExitCode") == "0:0", info
        assert info.get("Restarts") == "1", info
        text = job.text()
        assert "checkpointed; requeueing" in text
        assert re.search(r"restart 1: .*resume ", text), text
        # the resumed run continued checkpointed tasks instead of starting them over
        logs = "".join(p.read_text() for p in sorted((out / "logs").glob("*.log")))
        assert re.search(r"start \S+ \(.*\) at step [1-9]", logs), logs
        status = subprocess.run([sys.executable, "-m", "filsed_mpi", "status", str(out)],
                                capture_output=True, text=True, env=_environment(),
                                timeout=120)
        assert status.returncode == 0, status.stdout + status.stderr
        assert_identical(reference, out)
    except BaseException:
        print(job.diagnostics())
        job.cancel()
        raise
    hold = _stamp(text, "job .* restart 1:") - _stamp(text, "checkpointed; requeueing")
    print(f"{script}: job {job.id}: running with a checkpoint {running - job.submitted:.1f} s "
          f"after sbatch ({finished_before} of 8 tasks done); requeued "
          f"{requeued - signalled:.1f} s after the USR1; restarted "
          f"{hold.total_seconds():.0f} s after its requeue (Slurm's hold); "
          f"finished {done - job.submitted:.1f} s after sbatch")


@pytest.mark.parametrize("script", SCRIPTS)
def test_a_plain_scancel_checkpoints_and_is_not_requeued(script, tmp_path):
    """Slurm's SIGTERM reaches every process of the job: the ranks checkpoint, and the
    script sees the cancel (JobState=COMPLETING Reason=None) and does not requeue."""
    (tmp_path / "sweep.toml").write_text(SWEEP)
    out = tmp_path / "out"
    job = Job(script, tmp_path, out)
    try:
        job.wait(lambda: job.state() == "RUNNING" and _checkpointed(out)(), START_TIMEOUT,
                 "RUNNING with a checkpoint")
        subprocess.run(["scancel", job.id], check=True, timeout=30)
        cancelled = time.monotonic()
        ended = job.wait(lambda: job.state() in FINAL_STATES, REQUEUE_TIMEOUT, "ended")
        info = _job(job.id)
        assert info.get("Restarts", "0") == "0", info
        assert "cancelled: checkpointed, not requeueing" in job.text()
        logs = "".join(p.read_text() for p in sorted((out / "logs").glob("*.log")))
        # every rank stopped on a stop signal and checkpointed: Slurm's SIGTERM reaches the
        # ranks directly, and the batch shell turns its own copy into a SIGUSR1 that mpirun
        # forwards; which of the two a rank sees first is a race, both are stop signals
        stops = re.findall(r"rank (\d+): stopped \(signal (\d+)\)", logs)
        assert sorted(int(rank) for rank, _ in stops) == list(range(RANKS)), logs
        assert {int(number) for _, number in stops} <= {signal.SIGTERM.value,
                                                         signal.SIGUSR1.value}, logs
        assert _checkpointed(out)()
        status = subprocess.run([sys.executable, "-m", "filsed_mpi", "status", str(out)],
                                capture_output=True, text=True, env=_environment(),
                                timeout=120)
        assert status.returncode == 75, status.stdout + status.stderr
    except BaseException:
        print(job.diagnostics())
        job.cancel()
        raise
    print(f"{script}: job {job.id}: ended {ended - cancelled:.1f} s after a plain scancel, "
          f"every rank checkpointed, not requeued")

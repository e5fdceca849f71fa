"""Benchmarks of the sweep runner (``bench --mode runner``, ``make bench-runner``; results in
jobs/BENCHMARKS.md). It runs ``python -m filsed_mpi run`` in subprocesses (under ``mpirun`` for
2 ranks) and reads their logs and tables: it imports nothing of the runner.

1. Parallel efficiency: a sweep file (jobs/bench.toml, 20 tasks) on 1 and on 2 ranks, wall time
   of the whole ``mpirun`` (start-up and gather included): E = T1 / (2 T2).
2. Checkpoint overhead: the same sweep serially with a checkpoint every second; the per-rank
   logs give the time spent writing checkpoints, which scales to the default 60 s interval.
3. Per-task costs (from the results table), for the scaling estimates.
"""
import csv
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PYTHON = sys.executable


def run(ranks, sweep, out, cwd):
    command = (["mpirun", "-n", str(ranks)] if ranks > 1 else []) + [
        PYTHON, "-m", "filsed_mpi", "run", str(sweep), "--out", str(out)]
    start = time.perf_counter()
    subprocess.run(command, cwd=cwd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def logged(out):
    """Sum over ranks of (work seconds, checkpoint seconds, number of checkpoints), the longest
    work time of one rank, and the summed CPU seconds."""
    work = checkpoint = longest = cpu = 0.0
    count = 0
    for log in Path(out, "logs").glob("*.log"):
        text = log.read_text()
        for match in re.finditer(r"in ([\d.]+) s, ([\d.]+) s of it checkpointing, "
                                 r"([\d.]+) s CPU", text):
            work += float(match.group(1))
            checkpoint += float(match.group(2))
            longest = max(longest, float(match.group(1)))
            cpu += float(match.group(3))
        count += text.count(" INFO: checkpoint ")
    return work, checkpoint, count, longest, cpu


def task_seconds(out):
    with open(Path(out, "results.csv")) as handle:
        return [float(row["wall_time_s"]) for row in csv.DictReader(handle)]


def runner_benchmark(sweep, workdir=None, repeats=2) -> dict:
    """The three measurements of the module docstring for the sweep file ``sweep`` (the
    project's is ``jobs/bench.toml``), in ``workdir`` (None: a new temporary directory),
    best of ``repeats`` interleaved repeats."""
    workdir = Path(workdir or tempfile.mkdtemp(prefix="bench-"))
    workdir.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("OMPI_MCA_rmaps_base_oversubscribe", "1")
    sweep = Path(sweep).resolve()
    frequent = workdir / "bench-ckpt1s.toml"
    frequent.write_text(sweep.read_text().replace('every = "60s"', 'every = "1s"'))
    runs = {"r1": [], "r2": [], "c1": []}
    # Interleaved repeats, best of each: the machine may be shared, noise only slows down.
    for repeat in range(repeats):
        for key, ranks, spec in (("r1", 1, sweep), ("r2", 2, sweep), ("c1", 1, frequent)):
            out = workdir / f"{key}-{repeat}"
            runs[key].append((run(ranks, spec, out, workdir), out))
    (t1, r1), (t2, r2), (tc, c1) = (min(runs[key]) for key in ("r1", "r2", "c1"))
    work1, _, _, _, cpu1 = logged(r1)
    work2, _, _, longest2, cpu2 = logged(r2)
    work_c, checkpoint_c, n_checkpoints, _, _ = logged(c1)
    per_checkpoint = checkpoint_c / max(n_checkpoints, 1)
    costs1, costs2 = task_seconds(r1), task_seconds(r2)
    result = {
        "tasks": len(costs1), "repeats": repeats,
        "T1_s": round(t1, 2), "T2_s": round(t2, 2),
        "speedup": round(t1 / t2, 3), "efficiency": round(t1 / (2 * t2), 3),
        "sum_task_s_1_rank": round(sum(costs1), 2),
        "sum_task_s_2_ranks": round(sum(costs2), 2),
        "busiest_rank_loop_s_at_2": round(longest2, 2),
        "busy_fraction_at_2": round(sum(costs2) / (2 * longest2), 3),
        "cpu_s_1_rank": round(cpu1, 2), "cpu_s_2_ranks": round(cpu2, 2),
        # on 2 unshared cores: the CPU work of 1 rank over that of 2, times the busy fraction
        "efficiency_cpu_based": round(cpu1 / cpu2 * sum(costs2) / (2 * longest2), 3),
        "task_s": {"min": round(min(costs1), 3), "max": round(max(costs1), 3)},
        "checkpoints_at_1s": n_checkpoints,
        "seconds_per_checkpoint": round(per_checkpoint, 5),
        "overhead_at_1s": round(checkpoint_c / work_c, 5),
        "overhead_at_60s_estimate": round(per_checkpoint / 60.0, 7),
        "T_ckpt_every_1s_s": round(tc, 2),
        "all_runs_s": {key: [round(t, 2) for t, _ in value] for key, value in runs.items()},
    }
    return result

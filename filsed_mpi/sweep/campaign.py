"""Command line of sweeps: ``run``, ``resume``, ``status``, ``gather`` and the default sweep.

A sweep directory holds::

    sweep.toml       the sweep file as given (``resume`` reads it back)
    sweep.json       manifest: every task's identity, name, parameters and estimated cost
    tasks/           per task NAME.h5 (results.write_run) and NAME.json (run summary)
    checkpoints/     NAME.ckpt.h5 and NAME.ckpt_prev.h5 of unfinished tasks
    logs/rank<R>.log one log per rank
    results.csv, results.h5   the gathered table (gather.py)

Exit status: 0 all tasks finished (including tasks recorded as ``failed``), 2 bad sweep file
or a directory holding another sweep (nothing written), 75 stopped by a signal with every
running task checkpointed (``runner.EXIT_INTERRUPTED``: requeue and ``resume``), 1 anything
else (an unhandled exception aborts the whole MPI job, naming rank and task).
"""
import datetime
import json
import logging
import os
import sys

from .. import code_version
from ..store.atomic import write_text
from .runner import EXIT_INTERRUPTED, run_tasks
from .spec import SweepError, default_sweep, describe, load_sweep, parse_sweep

logger = logging.getLogger(__name__)

MANIFEST_FORMAT = 1
EXIT_USAGE = 2


def add_subcommands(subparsers):
    """Add ``run``, ``resume``, ``status``, ``gather``, ``threshold`` to the parser."""
    p = subparsers.add_parser(
        "run", help="run a sweep file under MPI (resumes an existing directory)",
        description="Run every task of a sweep file (see README 'Sweep files'), on all MPI "
                    "ranks, into DIR; then gather results.csv/results.h5. On an existing DIR "
                    "holding the same sweep it resumes. Exit status 0 done, 2 bad input, "
                    "75 stopped by a signal (resume later).")
    p.add_argument("sweep_file", help="TOML sweep file")
    p.add_argument("--out", required=True, metavar="DIR", help="sweep directory")
    p.set_defaults(handler=_run_command)
    p = subparsers.add_parser("resume", help="continue the sweep in DIR",
                              description="Continue the sweep stored in DIR (its sweep.toml): "
                                          "finished tasks are skipped, unfinished ones continue "
                                          "from their newest valid checkpoint.")
    p.add_argument("directory", metavar="DIR")
    p.set_defaults(handler=_resume_command)
    p = subparsers.add_parser("status", help="tasks done, unfinished, pending in DIR",
                              description="List the tasks of DIR and their outcomes. Exit "
                                          "status 0 when every task has finished, 75 when "
                                          "work remains (for requeue decisions in scripts).")
    p.add_argument("directory", metavar="DIR")
    p.set_defaults(handler=_status_command)
    p = subparsers.add_parser("gather", help="write DIR/results.csv, results.h5 and the "
                              "paper's report (report.md, exponents.csv, figures/)")
    p.add_argument("directory", metavar="DIR")
    p.add_argument("--table-only", action="store_true",
                   help="only results.csv and results.h5 (no fits, figures, report)")
    p.set_defaults(handler=_gather_command)
    from .threshold import add_subcommand  # threshold: B*(d) in rounds of sweeps

    add_subcommand(subparsers)


def dispatch(args):
    """Run the subcommand chosen by ``add_subcommands``, or None if it is not one of ours."""
    handler = getattr(args, "handler", None)
    return None if handler is None else handler(args)


def default_sweep_job(args) -> int:
    """``python -m filsed_mpi`` without a subcommand: the default sweep into ``--out-dir``."""
    return run_sweep(default_sweep(), args.out_dir, verbose=args.verbose)


def _comm():
    from mpi4py import MPI

    return MPI.COMM_WORLD


def _error(command, message):
    print(f"filsed_mpi {command}: error: {message}", file=sys.stderr)


def _refuse(comm, command, message) -> int:
    """Every rank ends with the usage status; rank 0 alone says why."""
    if comm.Get_rank() == 0:
        _error(command, message)
    return EXIT_USAGE


def _run_command(args) -> int:
    comm = _comm()
    try:
        sweep = load_sweep(args.sweep_file)
    except SweepError as error:
        return _refuse(comm, "run", error)
    return run_sweep(sweep, args.out, comm=comm, verbose=args.verbose)


def _resume_command(args) -> int:
    comm = _comm()
    path = os.path.join(args.directory, "sweep.toml")
    try:
        with open(path) as handle:
            sweep = parse_sweep(handle.read(), source=path)
    except OSError as error:
        return _refuse(comm, "resume", f"{args.directory}: not a sweep directory "
                                       f"({error.strerror})")
    except SweepError as error:
        return _refuse(comm, "resume", error)
    return run_sweep(sweep, args.directory, comm=comm, verbose=args.verbose)


def manifest(sweep) -> dict:
    return {
        "format": MANIFEST_FORMAT,
        "source": sweep.source,
        "code_version": code_version(),
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(),
        "checkpoint": {"seconds": sweep.checkpoint_seconds, "steps": sweep.checkpoint_steps},
        "tasks": {task.task_id: {"name": task.name, "label": task.label, "cost": task.cost,
                                 "parameters": task.config.as_dict()}
                  for task in sweep.tasks},
    }


def _compare_with_directory(sweep, directory):
    """None if ``directory`` is new or holds the same tasks, else the reason it does not."""
    path = os.path.join(directory, "sweep.json")
    if not os.path.exists(path):
        if os.path.isdir(directory) and os.listdir(directory):
            return (f"{directory} exists, is not empty and holds no sweep.json: "
                    f"choose another --out")
        return None
    try:
        with open(path) as handle:
            stored = json.load(handle)
    except (OSError, ValueError) as error:
        return f"{path} is unreadable ({error}); move it away or choose another --out"
    old, new = set(stored.get("tasks", {})), set(sweep.task_ids())
    if old == new:
        return None
    names_old = {k: v["name"] for k, v in stored["tasks"].items()}
    names_new = {task.task_id: task.name for task in sweep.tasks}
    added = sorted(names_new[k] for k in new - old)
    removed = sorted(names_old[k] for k in old - new)

    def few(names):
        return ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")

    parts = []
    if added:
        parts.append(f"{len(added)} task(s) not in it ({few(added)})")
    if removed:
        parts.append(f"{len(removed)} of its task(s) missing ({few(removed)})")
    return (f"{directory} holds a different sweep (from {stored.get('source')}): this sweep has "
            + "; ".join(parts) + ". Use another --out, or 'resume' to continue the stored one")


def _prepare_directory(sweep, directory):
    os.makedirs(os.path.join(directory, "tasks"), exist_ok=True)
    os.makedirs(os.path.join(directory, "checkpoints"), exist_ok=True)
    os.makedirs(os.path.join(directory, "logs"), exist_ok=True)
    if not os.path.exists(os.path.join(directory, "sweep.json")):
        # sweep.json last: its presence marks the directory as a sweep directory
        write_text(os.path.join(directory, "sweep.toml"), sweep.text)
        write_text(os.path.join(directory, "sweep.json"),
                              json.dumps(manifest(sweep), indent=1) + "\n")


def _log_to_file(directory, rank, verbose):
    """Per-rank log file at INFO; the console keeps WARNING unless ``--verbose``."""
    package = logging.getLogger("filsed_mpi")
    for handler in logging.getLogger().handlers:
        if handler.level == logging.NOTSET:
            handler.setLevel(logging.INFO if verbose else logging.WARNING)
    handler = logging.FileHandler(os.path.join(directory, "logs", f"rank{rank}.log"))
    handler.setFormatter(logging.Formatter(
        f"%(asctime)s rank {rank} %(name)s %(levelname)s: %(message)s"))
    package.addHandler(handler)
    package.setLevel(logging.INFO)
    return handler


def run_sweep(sweep, directory, comm=None, verbose=False) -> int:
    """Run ``sweep`` into ``directory`` on all ranks of ``comm``; gather at the end (rank 0)."""
    from ..analysis.table import format_table, gather
    from .job import SimulationJob, clean_directory, is_finished

    comm = comm if comm is not None else _comm()
    rank, size = comm.Get_rank(), comm.Get_size()
    problem = None
    if rank == 0:
        problem = _compare_with_directory(sweep, directory)
        if problem is None:
            _prepare_directory(sweep, directory)
            clean_directory(directory, sweep.tasks)
    problem = comm.bcast(problem)
    if problem is not None:
        return _refuse(comm, "run", problem)
    handler = _log_to_file(directory, rank, verbose)
    try:
        if rank == 0:
            print(f"filsed_mpi: {describe(sweep)} on {size} rank(s) into {directory}/",
                  flush=True)
        outcome = run_tasks(
            list(sweep.tasks), make_job=lambda task: SimulationJob(task, directory),
            is_done=lambda task: is_finished(directory, task), comm=comm,
            checkpoint_seconds=sweep.checkpoint_seconds or 60.0,
            checkpoint_steps=sweep.checkpoint_steps)
        logger.info("rank %d computed %d task(s) (%d failed) in %.2f s, %.3f s of it "
                    "checkpointing, %.2f s CPU: %s", rank, len(outcome["computed"]),
                    len(outcome["failed"]), outcome["work_seconds"],
                    outcome["checkpoint_seconds"], outcome["cpu_seconds"],
                    ", ".join(outcome["computed"]))
        if outcome["status"] == EXIT_INTERRUPTED:
            if rank == 0:
                print(f"filsed_mpi: stopped by a signal; unfinished tasks are checkpointed. "
                      f"Continue with: python -m filsed_mpi resume {directory}  "
                      f"(exit status {EXIT_INTERRUPTED})", file=sys.stderr, flush=True)
            return EXIT_INTERRUPTED
        if rank == 0:
            table = gather(directory)
            failed = [row["name"] for row in table.rows if row.get("outcome") == "failed"]
            print(format_table(table, limit=40))
            print(f"filsed_mpi: {len(table)} tasks gathered into "
                  f"{os.path.join(directory, 'results.csv')} and results.h5"
                  + (f"; {len(failed)} failed: {', '.join(failed)}" if failed else ""),
                  flush=True)
        return 0
    finally:
        logging.getLogger("filsed_mpi").removeHandler(handler)
        handler.close()


def _status_command(args) -> int:
    from ..analysis.table import format_table, gather

    if not os.path.exists(os.path.join(args.directory, "sweep.json")):
        _error("status", f"{args.directory}: not a sweep directory (no sweep.json)")
        return EXIT_USAGE
    table = gather(args.directory, write=False)
    counts = {}
    for row in table.rows:
        counts[row.get("outcome")] = counts.get(row.get("outcome"), 0) + 1
    print(f"{args.directory}: {len(table)} tasks: "
          + ", ".join(f"{n} {outcome}" for outcome, n in sorted(counts.items())))
    print(format_table(table))
    # Scripts decide on a requeue from this status: 0 every task finished, 75 work remains.
    finished = all(row.get("outcome") not in ("pending", "unfinished") for row in table.rows)
    return 0 if finished else EXIT_INTERRUPTED


def _gather_command(args) -> int:
    from ..analysis.table import gather

    if not os.path.exists(os.path.join(args.directory, "sweep.json")):
        _error("gather", f"{args.directory}: not a sweep directory (no sweep.json)")
        return EXIT_USAGE
    table = gather(args.directory)
    print(f"{len(table)} tasks -> {os.path.join(args.directory, 'results.csv')}, "
          f"{os.path.join(args.directory, 'results.h5')}")
    if not args.table_only:
        from ..analysis.report import print_summary, write_report

        print_summary(write_report(args.directory), args.directory)
    return 0

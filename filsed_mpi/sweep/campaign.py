"""A sweep directory's life: create or reopen it, run its tasks on every rank, gather, status.

The sweep directory's layout is ``store.sweepdir.SweepDirectory``'s; the claiming of tasks over
ranks is ``sweep.runner``'s; one task's simulation is ``sweep.job``'s. This module strings them
together for the command line (``__main__``) and for other controllers (``sweep.threshold``).

Exit statuses: ``EXIT_OK`` 0 all tasks finished (including tasks recorded as ``failed``),
``EXIT_USAGE`` 2 bad sweep file or a directory holding another sweep (nothing written),
``EXIT_INTERRUPTED`` 75 stopped by a signal with every running task checkpointed (requeue and
``resume``); an unhandled exception aborts the whole MPI job (``__main__``), status 1.
"""
import datetime
import logging
import os
import sys

from .. import code_version
from ..analysis.table import format_table, gather
from ..store.atomic import OutputPathError, describe_os_error, one_line
from ..store.lock import LockHeld
from ..store.sweepdir import SweepDirectory, SweepDirectoryError
from .job import SimulationJob
from .runner import EXIT_INTERRUPTED, StopSignals, run_tasks
from .spec import DEFAULT_CHECKPOINT_SECONDS, SweepError, describe, parse_sweep

logger = logging.getLogger(__name__)

MANIFEST_FORMAT = 1
EXIT_OK = 0
EXIT_USAGE = 2


class CampaignError(ValueError):
    """The sweep cannot be run into this directory; the message says why (exit 2)."""


def world():
    """``MPI.COMM_WORLD`` (imported here only: serial commands never initialise MPI)."""
    from mpi4py import MPI

    return MPI.COMM_WORLD


def manifest(sweep) -> dict:
    """The ``sweep.json`` of ``sweep``: every task's identity, name, parameters and cost."""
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


def stored_sweep(directory):
    """The sweep kept in ``directory`` (its ``sweep.toml``); ``CampaignError`` if none."""
    folder = SweepDirectory(directory)
    try:
        text = folder.read_spec()
    except OSError as error:
        raise CampaignError(f"{directory}: not a sweep directory ({error.strerror})") from None
    try:
        return parse_sweep(text, source=folder.spec_path)
    except SweepError as error:
        raise CampaignError(str(error)) from None


def _log_to_file(folder, rank, verbose):
    """Per-rank log file at INFO; the console keeps WARNING unless ``verbose``."""
    package = logging.getLogger("filsed_mpi")
    for handler in logging.getLogger().handlers:
        if handler.level == logging.NOTSET:
            handler.setLevel(logging.INFO if verbose else logging.WARNING)
    handler = logging.StreamHandler(folder.open_log(rank))  # (never through a link)
    handler.setFormatter(logging.Formatter(
        f"%(asctime)s rank {rank} %(name)s %(levelname)s: %(message)s"))
    package.addHandler(handler)
    package.setLevel(logging.INFO)
    return handler


def _open_directory(sweep, folder, comm, repair_manifest=False):
    """Rank 0 checks, locks and prepares ``folder``; every rank learns the verdict.

    Returns ``(problem, lock)``: ``problem`` is None when the run may go on, else one line
    saying why not (an ``OSError`` of rank 0 too: said to every rank, so none waits); ``lock``
    is the held ``DirectoryLock`` on rank 0 (None elsewhere, or when refused).
    """
    problem, lock = None, None
    if comm.Get_rank() == 0:
        try:
            problem, lock = _prepare(sweep, folder, repair_manifest)
        except OSError as error:
            problem = describe_os_error(error)
        except (SweepDirectoryError, OutputPathError) as error:  # a link where none may be
            problem = str(error)
    problem = comm.bcast(problem)
    if problem is None and comm.Get_rank() != 0:
        folder.guard(move_links=False)  # rank 0 moved the links; here: confine the writes
    return problem, lock


def _prepare(sweep, folder, repair_manifest=False):
    """Rank 0's half of ``_open_directory``: ``(problem, lock)``. ``repair_manifest``
    (``resume --repair-manifest``): a damaged or missing ``sweep.json`` is rebuilt from the
    sweep (its ``sweep.toml``) under the lock; the finished tasks keep verifying by their
    seals."""
    if os.path.exists(folder.path) and not os.path.isdir(folder.path):
        return f"{folder.path} exists and is not a directory: choose another --out", None
    wanted = manifest(sweep)
    problem = None if repair_manifest else folder.compare(wanted)
    if problem is not None:
        return problem, None
    os.makedirs(folder.path, exist_ok=True)
    folder.guard()  # before the lock: a planted .lock link goes to quarantine, unopened
    try:
        lock = folder.lock().acquire()
    except LockHeld as held:
        return f"{held}; wait for it, or stop it first", None
    try:
        if repair_manifest and _manifest_problem(folder):
            folder.rebuild_manifest(wanted)
            logger.warning("%s: rebuilt from %s", folder.manifest_path, folder.spec_path)
        problem = folder.compare(wanted)  # again, now that nobody else can change it
        if problem is None:
            folder.create(wanted, sweep.text)
            _quarantine_damaged(folder, sweep)
            removed = folder.clean(task.name for task in sweep.tasks)
            if removed:
                logger.info("removed %d leftover file(s) of an interrupted run", removed)
            return None, lock
    except BaseException:
        lock.release()
        raise
    lock.release()
    return problem, None


def _manifest_problem(folder) -> str | None:
    """Why ``folder``'s manifest cannot be read (missing or damaged), or None."""
    try:
        folder.read_manifest()
    except SweepDirectoryError as error:
        return str(error)
    return None


def _quarantine_damaged(folder, sweep):
    """Damaged or half-present results are moved aside, said by name, and recomputed."""
    for name, reason in folder.damaged(task.name for task in sweep.tasks).items():
        moved = folder.quarantine(name, reason)
        print(f"filsed_mpi: task {name}: {reason}; moved to "
              f"{os.path.dirname(moved[0]) if moved else 'quarantine/'}, it is computed again",
              file=sys.stderr, flush=True)


def run_sweep(sweep, directory, comm=None, verbose=False, command="run", threads=None,
              repair_manifest=False) -> int:
    """Run ``sweep`` into ``directory`` on all ranks of ``comm``; gather at the end (rank 0).

    Returns the exit status (module docstring). A directory holding another sweep is refused
    by every rank with ``EXIT_USAGE``; rank 0 says why on stderr. ``threads``: kernel threads
    per rank (None: cores / ranks, ``runner.threads_per_rank``). ``repair_manifest``: see
    ``_prepare`` (``resume --repair-manifest``).
    """
    comm = comm if comm is not None else world()
    rank = comm.Get_rank()
    folder = SweepDirectory(directory)
    # the stop signals are caught from here to the end: start-up, the runner and the gather
    with StopSignals():
        problem, lock = _open_directory(sweep, folder, comm, repair_manifest)
        if problem is not None:
            folder.release()
            if rank == 0:
                print(f"filsed_mpi {command}: error: {one_line(problem)}", file=sys.stderr)
            return EXIT_USAGE
        try:
            return _run_in(sweep, folder, comm, verbose, threads)
        finally:
            if lock is not None:
                lock.release()
            folder.release()  # the confinement of its writes (SweepDirectory.guard)


def _run_in(sweep, folder, comm, verbose, threads=None) -> int:
    rank, size = comm.Get_rank(), comm.Get_size()
    directory = folder.path
    handler = _log_to_file(folder, rank, verbose)
    try:
        if rank == 0:
            print(f"filsed_mpi: {describe(sweep)} on {size} rank(s) into {directory}/",
                  flush=True)
        outcome = run_tasks(
            list(sweep.tasks), make_job=lambda task: SimulationJob(task, folder),
            is_done=lambda task: folder.is_finished(task.name), comm=comm,
            checkpoint_seconds=sweep.checkpoint_seconds or DEFAULT_CHECKPOINT_SECONDS,
            checkpoint_steps=sweep.checkpoint_steps, threads=threads)
        logger.info("rank %d computed %d task(s) (%d failed or inaccurate) in %.2f s, %.3f s of it "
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
            _print_gathered(directory)  # a signal now waits for the gather (a second or so)
            if StopSignals.received() is not None:
                print(f"filsed_mpi: signal {StopSignals.received()} arrived after the last "
                      f"task; the gather was finished first: nothing to resume",
                      file=sys.stderr, flush=True)
        return EXIT_OK
    finally:
        logging.getLogger("filsed_mpi").removeHandler(handler)
        handler.close()
        handler.stream.close()


def _print_gathered(directory):
    table = gather(directory)
    failed = [f"{row['name']} ({row['outcome']})" for row in table.rows
              if row.get("outcome") in ("failed", "inaccurate")]
    print(format_table(table, limit=40))
    folder = SweepDirectory(directory)
    print(f"filsed_mpi: {len(table)} tasks gathered into {folder.table_csv} and results.h5"
          + (f"; {len(failed)} not completed: {', '.join(failed)}" if failed else ""),
          flush=True)
    _draw_shapes(directory)


def _draw_shapes(directory):
    """The figure that needs no fits, ``figures/shapes_single.png`` (a second or so; ``gather``
    draws the rest). A figure that cannot be drawn or written is said, never fatal: the
    results are in already."""
    try:
        from ..analysis.report import write_shape_figures

        written = [p for p in write_shape_figures(directory) if str(p).endswith(".png")]
    except Exception as error:  # noqa: BLE001 (a figure never fails a finished sweep)
        print(f"filsed_mpi: the shape figure was not drawn: {error}", file=sys.stderr,
              flush=True)
        return
    if written:
        print(f"filsed_mpi: steady shapes -> {written[0]}; the report, fits and figures: "
              f"python -m filsed_mpi gather {directory}", flush=True)


def sweep_status(directory):
    """``(summary line, table text, finished)`` of a sweep directory; ``CampaignError`` if it
    is none. ``finished`` is False while any task is pending or unfinished."""
    try:
        table = gather(directory, write=False)
    except SweepDirectoryError as error:
        raise CampaignError(str(error)) from None
    counts = {}
    for row in table.rows:
        counts[row.get("outcome")] = counts.get(row.get("outcome"), 0) + 1
    line = (f"{directory}: {len(table)} tasks: "
            + ", ".join(f"{n} {outcome}" for outcome, n in sorted(counts.items())))
    damaged = [f"damaged: {row['name']}: {row['reason']} (resume recomputes it)"
               for row in table.rows if row.get("outcome") == "damaged"]
    finished = all(row.get("outcome") not in ("pending", "unfinished", "damaged")
                   for row in table.rows)
    return line, "\n".join([format_table(table)] + damaged), finished

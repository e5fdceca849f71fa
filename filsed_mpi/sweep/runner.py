"""Who runs which task: dynamic claiming over MPI, periodic checkpoints, progress, signals.

The runner knows no physics. It is given an ordered list of tasks (objects with ``name``,
``label`` and ``cost``), a ``make_job(task)`` factory returning a job with ``advance(wall_seconds,
until_step) -> finished``, ``checkpoint()``, ``finish()``, ``interrupt()``, ``steps``,
``progress``, ``outcome`` and ``reason`` (``task.SimulationJob``), and ``is_done(task)``.

Claiming. Every rank computes; nobody manages. Rank 0 exposes four 64-bit counters in an MPI
window (``MPI.Win.Allocate``): the next unclaimed task, tasks done, their summed cost, and a stop
flag. A free rank claims the next task with one atomic ``Fetch_and_op(SUM)`` under a shared
passive-target lock, so tasks are handed out most expensive first, to whoever is free, without
waiting for rank 0. (On one node Open MPI's ``osc/sm`` does these atomics in shared memory; over
a network they need an RDMA transport such as UCX, or rank 0's MPI progress, which it makes at
every slice below.)

Slices. A task runs in slices of at most ``PROGRESS_SECONDS`` of wall time (or up to the next
``checkpoint_steps``); stopping and continuing a ``Simulation`` is bit for bit invisible. After
a slice: checkpoint if the interval has passed, report progress (rank 0), look at the stop flag.

Signals. SIGTERM, SIGINT, SIGUSR1 and SIGUSR2 make the rank stop its task after the current step,
checkpoint it, raise the shared stop flag (so ranks that did not get the signal stop at their
next slice too), wait for the others, and exit with ``EXIT_INTERRUPTED`` = 75 (``EX_TEMPFAIL``
of sysexits.h: "temporary failure, retry"). Open MPI 4.1's mpirun forwards SIGUSR1/SIGUSR2 to the
ranks and returns their exit status, 75; on SIGTERM/SIGINT it sends the ranks SIGCONT and
SIGTERM itself and kills them ``odls_base_sigkill_timeout`` (default 1 s) later: see docs/clusters.md
"Restarts and batch systems".
"""
import logging
import os
import signal
import sys
import time

logger = logging.getLogger(__name__)

#: Exit status of a run stopped by a signal, with every task checkpointed (sysexits EX_TEMPFAIL).
EXIT_INTERRUPTED = 75
#: Signals that checkpoint and stop.
STOP_SIGNALS = ("SIGTERM", "SIGINT", "SIGUSR1", "SIGUSR2")
#: Longest slice of work between looks at progress, checkpoint clock and stop flag (s).
PROGRESS_SECONDS = 5.0
#: How long an interrupted rank waits for the others before exiting anyway (s).
STOP_GRACE_SECONDS = 60.0
#: Wall-clock seconds between checkpoints of a running task when a sweep gives none.
DEFAULT_CHECKPOINT_SECONDS = 60.0
#: Integer resolution of the cost counter.
COST_UNITS = 10 ** 9

NEXT, DONE, DONE_COST, STOP = range(4)

_current = {"task": None, "job": None, "signal": None}


def threads_per_rank(comm=None, override=None) -> int:
    """Threads for this rank's numba-parallel kernels (model/summation.py): its cores over the
    ranks that share them, so the ranks of a node fill its cores without oversubscribing.

    The cores are ``os.sched_getaffinity(0)``; the ranks sharing them are those of this node
    (``COMM_TYPE_SHARED`` split) whose affinity sets meet this one: unbound ranks (Open MPI
    ``--bind-to none``, or one Slurm task with all the job's cores) split the cores, a rank
    bound to its own cores (``--bind-to core``, ``srun --cpus-per-task=k``) keeps them.
    ``override`` (``--threads``) wins. Collective over ``comm`` (all ranks call it)."""
    mine = os.sched_getaffinity(0)
    sharing = 1
    if comm is not None and comm.Get_size() > 1:
        from mpi4py import MPI

        node = comm.Split_type(MPI.COMM_TYPE_SHARED)
        sharing = sum(1 for cores in node.allgather(mine) if cores & mine)
        node.Free()
    if override is not None:
        return max(1, int(override))
    return max(1, len(mine) // sharing)


def set_kernel_threads(threads: int) -> int:
    """``numba.set_num_threads`` capped at numba's pool (``NUMBA_NUM_THREADS``); returns it."""
    import numba

    threads = max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS))
    numba.set_num_threads(threads)
    return threads


def current_task_label():
    """The task this rank is working on (for the abort message), or None."""
    task = _current["task"]
    return None if task is None else task.name


class Counters:
    """Four shared int64 counters on rank 0 (``NEXT``, ``DONE``, ``DONE_COST``, ``STOP``).

    With one rank (or ``comm=None``) they are plain integers.
    """

    def __init__(self, comm=None):
        self.comm = comm if comm is not None and comm.Get_size() > 1 else None
        self._local = [0, 0, 0, 0]
        if self.comm is not None:
            from mpi4py import MPI

            self._mpi = MPI
            size = 4 * 8 if self.comm.Get_rank() == 0 else 0
            self.window = MPI.Win.Allocate(size, disp_unit=8, comm=self.comm)
            if self.comm.Get_rank() == 0:
                import numpy as np

                memory = np.frombuffer(self.window.tomemory(), dtype="i8")
                self.window.Lock(0)
                memory[:] = 0
                self.window.Unlock(0)
            self.comm.Barrier()

    def add(self, slot: int, value: int = 1) -> int:
        """Atomically add ``value`` to counter ``slot``; returns the value before."""
        if self.comm is None:
            before = self._local[slot]
            self._local[slot] += value
            return before
        import numpy as np

        MPI = self._mpi
        operand = np.array([value], dtype="i8")
        result = np.zeros(1, dtype="i8")
        op = MPI.SUM if value else MPI.NO_OP
        self.window.Lock(0, MPI.LOCK_SHARED)
        self.window.Fetch_and_op([operand, MPI.INT64_T], [result, MPI.INT64_T], 0, slot, op)
        self.window.Unlock(0)
        return int(result[0])

    def read(self, slot: int) -> int:
        return self.add(slot, 0)

    def free(self):
        if self.comm is not None:
            self.window.Free()


def _handle_stop_signal(signum, frame):
    if _current["signal"] is None:
        _current["signal"] = signum
    job = _current["job"]
    if job is not None:
        job.interrupt()


class StopSignals:
    """``with StopSignals():`` routes the stop signals to checkpoint-and-stop while active.

    Nested uses share one installation: the outermost installs the handlers (and forgets any
    earlier signal), the inner ones only look, so a signal that arrives while a campaign starts
    up (before the runner) or gathers (after it) is kept, never lost, and never kills the
    process in the middle of a write. The outermost exit restores the previous handlers.
    """

    _depth = 0
    _previous = {}

    def __enter__(self):
        if StopSignals._depth == 0:
            _current["signal"] = None  # a new run (the module state outlives one call)
            StopSignals._previous = {}
            for name in STOP_SIGNALS:
                number = getattr(signal, name, None)
                if number is not None:
                    StopSignals._previous[number] = signal.signal(number, _handle_stop_signal)
        StopSignals._depth += 1
        return self

    def __exit__(self, *exc):
        StopSignals._depth -= 1
        if StopSignals._depth == 0:
            for number, handler in StopSignals._previous.items():
                signal.signal(number, handler)

    @staticmethod
    def received():
        """The stop signal received while active (its number), or None."""
        return _current["signal"]


def _duration(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    if seconds < 60:
        return f"{seconds}s"
    if seconds < 3600:
        return f"{seconds // 60}m{seconds % 60:02d}s"
    return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m"


class Progress:
    """Rank 0's progress line: tasks done, running, ETA from the cost of what is done."""

    def __init__(self, n_tasks, n_ranks, stream=sys.stdout, every=PROGRESS_SECONDS):
        self.n_tasks, self.n_ranks, self.stream, self.every = n_tasks, n_ranks, stream, every
        self.start = time.monotonic()
        self.last = -float("inf")

    def report(self, counters, force=False):
        now = time.monotonic()
        if not force and now - self.last < self.every:
            return
        self.last = now
        claimed = min(counters.read(NEXT), self.n_tasks)
        done = counters.read(DONE)
        done_cost = counters.read(DONE_COST)
        elapsed = now - self.start
        if done >= self.n_tasks:
            eta = "done"
        elif 0 < done_cost < COST_UNITS:
            eta = f"ETA {_duration(elapsed * (COST_UNITS - done_cost) / done_cost)}"
        else:
            eta = "ETA unknown"
        line = (f"[{time.strftime('%H:%M:%S')}] {done}/{self.n_tasks} tasks done, "
                f"{claimed - done} running on {self.n_ranks} ranks, "
                f"{_duration(elapsed)} elapsed, {eta}")
        print(line, file=self.stream, flush=True)
        logger.info(line)


def run_tasks(tasks, make_job, is_done, comm=None, checkpoint_seconds=DEFAULT_CHECKPOINT_SECONDS,
              checkpoint_steps=None, progress_stream=sys.stdout, threads=None):
    """Run every unfinished task of ``tasks`` (ordered) on the ranks of ``comm``.

    Parameters
    ----------
    tasks : sequence
        Ordered most expensive first; identical on every rank.
    make_job : callable
        ``make_job(task)`` -> job (see module docstring); continues from a checkpoint.
    is_done : callable
        ``is_done(task)`` -> bool; finished tasks are skipped.
    comm : mpi4py communicator, optional
        ``None`` runs serially.
    checkpoint_seconds, checkpoint_steps : float, int
        Checkpoint interval of a running task, wall clock or steps (one of them).
    threads : int, optional
        Kernel threads per rank; None: ``threads_per_rank`` (cores / ranks sharing them).

    Returns
    -------
    dict
        ``status`` (0, or ``EXIT_INTERRUPTED``), and this rank's ``computed`` task names,
        ``failed`` names, ``checkpoint_seconds``, ``work_seconds`` (wall clock in tasks) and
        ``cpu_seconds`` (this process's CPU time in the whole loop).
    """
    rank = comm.Get_rank() if comm is not None else 0
    n_ranks = comm.Get_size() if comm is not None else 1
    threads = set_kernel_threads(threads_per_rank(comm, threads))
    # Rank 0 alone looks at the files, so every rank works from the same list.
    indices = [i for i, task in enumerate(tasks) if not is_done(task)] if rank == 0 else None
    if comm is not None:
        indices = comm.bcast(indices)
    pending = [tasks[i] for i in indices]
    total_cost = sum(task.cost for task in pending) or 1.0
    weights = [max(1, round(task.cost / total_cost * COST_UNITS)) for task in pending]
    logger.info("rank %d of %d: %d tasks, %d of them unfinished, %d kernel thread(s)", rank,
                n_ranks, len(tasks), len(pending), threads)
    counters = Counters(comm)
    progress = Progress(len(pending), n_ranks, progress_stream) if rank == 0 else None
    signals = StopSignals().__enter__()
    _current["parent"] = os.getppid() if n_ranks > 1 else None
    mine = {"computed": [], "failed": [], "checkpoint_seconds": 0.0, "work_seconds": 0.0}
    cpu_start = time.process_time()
    if progress is not None:
        progress.report(counters, force=True)
    try:
        while _current["signal"] is None and not counters.read(STOP):
            index = counters.add(NEXT, 1)
            if index >= len(pending):
                break
            finished = _run_one(pending[index], make_job, counters, progress,
                                checkpoint_seconds, checkpoint_steps, mine)
            _current["task"] = None
            if progress is not None:
                progress.report(counters)
            if finished:
                counters.add(DONE, 1)
                counters.add(DONE_COST, weights[index])
        if _current["signal"] is not None:
            counters.add(STOP, 1)
        _wait_for_all(comm, counters, progress)
        stopped = counters.read(STOP) > 0
        if progress is not None:
            progress.report(counters, force=True)
    finally:
        signals.__exit__(None, None, None)
    counters.free()
    mine["cpu_seconds"] = time.process_time() - cpu_start
    mine["status"] = EXIT_INTERRUPTED if stopped else 0
    if stopped:
        logger.warning("rank %d: stopped (signal %s); unfinished tasks are checkpointed, "
                       "exit status %d", rank, _current["signal"], EXIT_INTERRUPTED)
    return mine


def _exit_if_orphaned():
    """A rank whose launcher died (mpirun killed) stops instead of computing on unseen."""
    parent = _current.get("parent")
    if parent is not None and os.getppid() != parent:
        logger.error("launcher (pid %d) is gone: exiting; 'resume' continues from the last "
                     "checkpoint", parent)
        os._exit(1)


def _run_one(task, make_job, counters, progress, checkpoint_seconds, checkpoint_steps, mine):
    """Run (or continue) one task; True when it finished, False when stopped and checkpointed."""
    _current["task"] = task
    job = make_job(task)
    _current["job"] = job
    if _current["signal"] is not None:
        job.interrupt()  # a signal arrived while the job was being built
    logger.info("start %s (%s) at step %d", task.name, task.label, job.steps)
    started = time.monotonic()
    last_checkpoint = started
    next_checkpoint_step = None
    try:
        while True:
            if checkpoint_steps is not None:
                next_checkpoint_step = (job.steps // checkpoint_steps + 1) * checkpoint_steps
                budget = PROGRESS_SECONDS
            else:
                budget = min(PROGRESS_SECONDS,
                             max(0.0, last_checkpoint + checkpoint_seconds - time.monotonic()))
            if job.advance(wall_seconds=budget, until_step=next_checkpoint_step):
                job.finish()
                mine["computed"].append(task.name)
                if job.outcome in ("failed", "inaccurate"):
                    mine["failed"].append(task.name)
                    logger.warning("%s %s: %s (recorded; the sweep goes on)", task.name, job.outcome,
                                   job.reason)
                logger.info("done %s: %s after %d steps, %.2f s", task.name, job.outcome,
                            job.steps, time.monotonic() - started)
                return True
            stop = _current["signal"] is not None or counters.read(STOP) > 0
            due = (job.steps >= next_checkpoint_step if checkpoint_steps is not None
                   else time.monotonic() - last_checkpoint >= checkpoint_seconds)
            if stop or due:
                before = time.monotonic()
                job.checkpoint()
                spent = time.monotonic() - before
                mine["checkpoint_seconds"] += spent
                last_checkpoint = time.monotonic()
                logger.info("checkpoint %s at step %d (%.0f%% of t_end) in %.3f s", task.name,
                            job.steps, 100 * job.progress, spent)
            if stop:
                logger.warning("stopping %s at step %d: checkpointed", task.name, job.steps)
                return False
            if progress is not None:
                progress.report(counters)
            _exit_if_orphaned()
    finally:
        mine["work_seconds"] += time.monotonic() - started
        _current["job"] = None  # (the task stays named until the caller is done: abort message)


def _wait_for_all(comm, counters, progress):
    """Barrier that neither spins a core nor hides progress; ends early only on a timeout
    after a stop (a rank that died is MPI's business: mpirun then ends the job)."""
    if comm is None:
        return
    request = comm.Ibarrier()
    waited_since_stop = None
    while not request.Test():
        time.sleep(0.05)
        _exit_if_orphaned()
        if progress is not None:
            progress.report(counters)
        if _current["signal"] is not None and not counters.read(STOP):
            counters.add(STOP, 1)  # a signal while idle: tell the ranks still computing
        if _current["signal"] is not None:
            waited_since_stop = waited_since_stop or time.monotonic()
            if time.monotonic() - waited_since_stop > STOP_GRACE_SECONDS:
                logger.error("ranks did not stop within %.0f s; exiting anyway",
                             STOP_GRACE_SECONDS)
                os._exit(EXIT_INTERRUPTED)

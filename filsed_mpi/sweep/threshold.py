"""Adaptive search of the scene-III threshold ``B*(d)`` (MODEL.md 7) in rounds of sweeps.

``python -m filsed_mpi threshold --d 0.5 1 2 --out DIR`` (under ``mpirun -n R``) bisects
``log B`` at each ``d`` until every bracket ``B_hi / B_lo <= 1 + tol``:

1. rank 0 plans a round: per ``d``, the starting points ``B_lo``, ``B_hi`` while a side of the
   bracket is unknown, then ``phases.next_points(known, tol, n=R)`` (an ``(R+1)``-section of
   the widest gap, or a geometric expansion while the bracket is open);
2. every rank runs the round through the ordinary runner (``runner_cli.run_sweep``): each
   ``d`` of the round is its own sweep directory ``DIR/d<d>/round<k>/`` holding a plain sweep
   file (scene III, the proposed ``B`` list, that ``d``);
3. rank 0 classifies the finished runs (``report.classify_run``: ``phases.classify_pair``, or
   ``failed``) and adds them to the known results; repeat.

Why a directory per round and ``d``: ``run`` refuses a directory whose sweep changed, and a
sweep is a product ``B x d``, so a growing task list or several ``d`` with different ``B`` in
one file are not expressible. A fresh directory per round keeps every round an ordinary,
resumable sweep (``resume DIR/d0.5/round02`` works), and the plan is a deterministic function
of the earlier rounds' results: running the same command again after an interruption
re-plans the same rounds, finds their directories, skips finished tasks and continues.
``gather`` finds the rounds (they are sweep directories nested in ``DIR``) and puts them into
the phase diagram. Results of an earlier sweep can seed the search (``--seed SWEEP_DIR``:
its free scene-III runs at the same ``d``, ``N``, ``t_end``).

Outcomes on neither side of the threshold (``unsteady``, ``undecided``, ``failed``) do not
close a bracket; ``next_points`` splits the gaps beside them. A ``d`` whose results have no
side at all after the starting points, or whose bracket cannot be narrowed, stops with a
message; ``--max-rounds`` bounds the work.
"""
import logging
import math
import os

from ..analysis import phases

logger = logging.getLogger(__name__)


def plan_round(known, *, B_lo, B_hi, tol, n, bounds):
    """``B`` values to run next at one ``d`` given ``known`` ``[(B, outcome)]``; [] when done."""
    bracket = phases.threshold_bracket(known, tol) if known else None
    evaluated = {float(B) for B, _ in known}
    if bracket is None or (not bracket.brackets and (bracket.lo is None or bracket.hi is None)):
        start = [B for B in (float(B_lo), float(B_hi))
                 if not any(math.isclose(B, e, rel_tol=1e-9) for e in evaluated)]
        if start:
            return start
    try:
        return phases.next_points(known, tol, n=n, bounds=bounds)
    except ValueError as error:  # no result on either side: nothing to bisect
        logger.warning("cannot plan: %s", error)
        return []


def locate_thresholds(d_values, evaluate_round, *, B_lo=5.0, B_hi=5000.0, tol=0.1, n=2,
                      max_rounds=10, bounds=(0.1, 1e5), known=None):
    """Rounds of ``evaluate_round(k, {d: [B, ...]}) -> {d: [(B, outcome), ...]}`` until
    every ``B*(d)`` is bracketed within ``1 + tol`` (or ``max_rounds``).

    Returns
    -------
    brackets : dict
        ``{d: phases.ThresholdBracket}``.
    known : dict
        ``{d: [(B, outcome), ...]}``, every result used.
    rounds : int
        Rounds run.
    """
    known = {d: list((known or {}).get(d, [])) for d in d_values}
    rounds = 0
    for k in range(max_rounds):
        plan = {d: plan_round(known[d], B_lo=B_lo, B_hi=B_hi, tol=tol, n=n, bounds=bounds)
                for d in d_values}
        plan = {d: B for d, B in plan.items() if B}
        if not plan:
            break
        logger.info("round %d: %s", k, plan)
        results = evaluate_round(k, plan)
        rounds += 1
        for d, pairs in results.items():
            known[d].extend(pairs)
    brackets = {d: phases.threshold_bracket(known[d], tol) for d in d_values if known[d]}
    return brackets, known, rounds


def round_sweep_text(d, B_values, *, t_end, N, output_interval, mobility):
    """A plain sweep file for one round at one ``d``."""
    B_list = ", ".join(repr(float(B)) for B in B_values)
    return (f"# threshold round (filsed_mpi.threshold): scene III at d = {d!r}\n"
            f"[sweep]\nscenes = [\"III\"]\nB = [{B_list}]\nd = [{float(d)!r}]\n"
            f"t_end = {float(t_end)!r}\n\n[run]\nN = {int(N)}\nintegrator = \"implicit\"\n"
            f"output_interval = {float(output_interval)!r}\nmobility = \"{mobility}\"\n")


def round_directory(out, d, k):
    return os.path.join(out, f"d{float(d):g}", f"round{k:02d}")


def add_subcommand(subparsers):
    p = subparsers.add_parser(
        "threshold", help="bisect the scene-III threshold B*(d) in rounds of sweeps",
        description="Locate B*(d) (MODEL.md 7) by bisection in log B, each round an ordinary "
                    "sweep run on all MPI ranks into DIR/d<d>/round<k>/ (see "
                    "filsed_mpi/threshold.py). Run again to continue an interrupted search.")
    p.add_argument("--d", type=float, nargs="+", required=True, help="gaps d, in L")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--B-lo", type=float, default=5.0, help="starting low guess of B*")
    p.add_argument("--B-hi", type=float, default=5000.0, help="starting high guess of B*")
    p.add_argument("--tol", type=float, default=0.1, help="stop when B_hi/B_lo <= 1 + tol")
    p.add_argument("--max-rounds", type=int, default=10)
    p.add_argument("--t-end", type=float, default=20.0, help="tau_c")
    p.add_argument("--N", type=int, default=30)
    p.add_argument("--output-interval", type=float, default=0.05, help="tau_c")
    p.add_argument("--mobility", default="oseen", choices=("oseen", "rpy", "none"))
    p.add_argument("--seed", metavar="SWEEP_DIR", default=None,
                   help="reuse the free scene-III runs of this sweep directory")
    p.set_defaults(handler=threshold_command)


def _seed_results(seed, d_values, args):
    from ..analysis.report import Runs, classify_run, collect

    # the seed directory alone, not the rounds nested in it: the plan of round k must not
    # depend on whether this command already ran once (its rounds would be refused then)
    runs = Runs(collect(seed, write_table=False, recursive=False))
    known = {d: [] for d in d_values}
    for row in runs.select("III", pinned=False, usable=False):
        if (row.get("N") != args.N or row.get("mobility") != args.mobility
                or not math.isclose(float(row.get("t_end")), args.t_end)):
            continue
        for d in d_values:
            if math.isclose(float(row["d"]), d, rel_tol=1e-9):
                known[d].append((float(row["B"]), classify_run(runs, row)[0]))
    return known


def threshold_command(args) -> int:
    from mpi4py import MPI

    from ..analysis.report import Runs, classify_run, collect

    comm = MPI.COMM_WORLD
    rank, size = comm.Get_rank(), comm.Get_size()
    d_values = [float(d) for d in args.d]

    def evaluate_round(k, plan):
        run_round(comm, comm.bcast(plan), k, args)
        results = {}
        if rank == 0:
            for d in plan:
                runs = Runs(collect(round_directory(args.out, d, k), write_table=False))
                results[d] = [(float(r["B"]), classify_run(runs, r)[0])
                              for r in runs.select("III", pinned=False, usable=False)]
                print(f"threshold: round {k}, d = {d:g}: "
                      + ", ".join(f"B={B:.4g} {o}" for B, o in sorted(results[d])), flush=True)
        return results

    if rank == 0:
        known = _seed_results(args.seed, d_values, args) if args.seed else None
        brackets, _, rounds = locate_thresholds(
            d_values, evaluate_round, B_lo=args.B_lo, B_hi=args.B_hi, tol=args.tol, n=size,
            max_rounds=args.max_rounds, known=known)
        comm.bcast({})  # the empty plan releases the other ranks
        for d in d_values:
            b = brackets.get(d)
            text = ("no result" if b is None else
                    f"B* in [{b.lo}, {b.hi}] ratio {b.ratio:.4g}"
                    + ("" if b.resolved else " (NOT resolved)"))
            print(f"threshold: d = {d:g}: {text}", flush=True)
        print(f"threshold: {rounds} round(s) into {args.out}/", flush=True)
    else:
        k = 0
        while True:
            plan = comm.bcast(None)
            if not plan:
                break
            run_round(comm, plan, k, args)
            k += 1
    return 0


def run_round(comm, plan, k, args):
    """Every rank: the sweeps of round ``k`` (one per ``d``, in order) through the runner."""
    from .campaign import run_sweep
    from .spec import parse_sweep

    for d, B_values in sorted(plan.items()):
        text = round_sweep_text(d, B_values, t_end=args.t_end, N=args.N,
                                output_interval=args.output_interval, mobility=args.mobility)
        status = run_sweep(parse_sweep(text, source=f"threshold d={d:g} round {k}"),
                           round_directory(args.out, d, k), comm=comm)
        if status != 0:
            raise SystemExit(status)

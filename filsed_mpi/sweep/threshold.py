"""Adaptive search of the scene-III threshold ``B*(d)`` (docs/model.md §7) in rounds of sweeps.

``python -m filsed_mpi threshold --d 0.5 1 2 --out DIR`` (under ``mpirun -n R``) bisects
``log B`` at each ``d`` until every bracket ``B_hi / B_lo <= 1 + tol``:

1. rank 0 plans a round: per ``d``, the starting points ``B_lo``, ``B_hi`` while a side of the
   bracket is unknown, then ``phases.next_points(known, tol, n=R)`` (an ``(R+1)``-section of
   the widest gap, or a geometric expansion while the bracket is open);
2. every rank runs the round through the ordinary campaign (``campaign.run_sweep``): each
   ``d`` of the round is its own sweep directory ``DIR/d<d>/round<k>/``, built from a mapping
   (``round_sweep``: scene III, the proposed ``B`` list, that ``d``) and kept as a plain sweep
   file, so ``resume`` works on it;
3. rank 0 classifies the finished runs (``analysis.measure.classify_run``:
   ``phases.classify_pair``, or ``failed``) and adds them to the known results; repeat.

Why a directory per round and ``d``: ``run`` refuses a directory whose sweep changed, and a
sweep is a product ``B x d``, so a growing task list or several ``d`` with different ``B`` in
one file are not expressible. A fresh directory per round keeps every round an ordinary,
resumable sweep (``resume DIR/d0.5/round02`` works), and the plan is a deterministic function
of the earlier rounds' results: running the same command again after an interruption
re-plans the same rounds, finds their directories, skips finished tasks and continues.
``gather`` finds the rounds (they are sweep directories nested in ``DIR``) and puts them into
the phase diagram. Results of an earlier sweep can seed the search (``--seed SWEEP_DIR``:
its free scene-III runs at the same ``d``, ``N``, ``t_end``).

Runs are classified with ``phases.CONVERGING`` (rule 4' of ``analysis.phases``: the sign of
the tail's fitted drift of the centre-of-mass distance, significant at 5 standard errors
corrected for the residuals' correlation). A run still ``undecided`` is extended: the round's
undecided ``B`` run again from the start with twice the ``t_end`` into
``DIR/d<d>/round<k>x1/`` (then ``x2``, four times, up to ``extensions``), and the longer run's
outcome replaces the shorter one's.

Outcomes on neither side of the threshold (``unsteady``, ``undecided``, ``failed``) do not
close a bracket; ``next_points`` splits the gaps beside them. A ``d`` whose results have no
side at all after the starting points, or whose bracket cannot be narrowed, stops with a
message; ``--max-rounds`` bounds the work.
"""
import logging
import math
import os
from dataclasses import dataclass, replace

from ..analysis import phases
from ..analysis.measure import Runs, classify_run, collect
from .campaign import EXIT_OK, run_sweep
from .spec import sweep_from_mapping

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


@dataclass(frozen=True)
class RoundSettings:
    """What every round's runs share: horizon and sampling in tau_c, beads, mobility."""

    t_end: float = 20.0
    N: int = 30
    output_interval: float = 0.05
    mobility: str = "oseen"


def round_sweep(d, B_values, settings: RoundSettings, k=0):
    """The sweep of one round at one ``d``: scene III, free pair, the given ``B``."""
    spec = {"sweep": {"scenes": ["III"], "B": [float(B) for B in B_values], "d": [float(d)],
                      "t_end": float(settings.t_end)},
            "run": {"N": int(settings.N), "integrator": "implicit",
                    "output_interval": float(settings.output_interval),
                    "mobility": settings.mobility}}
    return sweep_from_mapping(spec, source=f"threshold d={d:g} round {k}")


def round_directory(out, d, k):
    return os.path.join(out, f"d{float(d):g}", f"round{k:02d}")


def _seed_results(seed, d_values, settings):
    # the seed directory alone, not the rounds nested in it: the plan of round k must not
    # depend on whether this command already ran once (its rounds would be refused then)
    runs = Runs(collect(seed, write_table=False, recursive=False))
    known = {d: [] for d in d_values}
    for row in runs.select("III", pinned=False, usable=False):
        if (row.get("N") != settings.N or row.get("mobility") != settings.mobility
                or not math.isclose(float(row.get("t_end")), settings.t_end)):
            continue
        for d in d_values:
            if math.isclose(float(row["d"]), d, rel_tol=1e-9):
                outcome = classify_run(runs, row, phases.CONVERGING)[0]
                known[d].append((float(row["B"]), outcome))
    return known


def threshold_search(comm, out, d_values, settings: RoundSettings, *, B_lo=5.0, B_hi=5000.0,
                     tol=0.1, max_rounds=10, seed=None, extensions=2) -> int:
    """Every rank: locate ``B*(d)`` for each ``d`` into ``out`` (module docstring); rank 0
    plans and reports. ``extensions``: how many times a round's ``undecided`` runs are run
    again, each time with twice the ``t_end`` (``DIR/d<d>/round<k>x<j>/``). Returns the exit
    status."""
    rank, size = comm.Get_rank(), comm.Get_size()
    d_values = [float(d) for d in d_values]

    def classify_round(k, plan, suffix=""):
        results = {}
        for d in plan:
            runs = Runs(collect(round_directory(out, d, k) + suffix, write_table=False))
            results[d] = [(float(r["B"]), classify_run(runs, r, phases.CONVERGING)[0])
                          for r in runs.select("III", pinned=False, usable=False)]
        return results

    def evaluate_round(k, plan):
        comm.bcast((k, "", settings.t_end, plan))
        run_round(comm, plan, k, out, settings)
        results = classify_round(k, plan)
        t_end = settings.t_end
        for j in range(1, extensions + 1):
            # undecided runs (no significant late drift) again, from the start, twice as long
            again = {d: sorted(B for B, o in pairs if o == "undecided")
                     for d, pairs in results.items()}
            again = {d: B for d, B in again.items() if B}
            if not again:
                break
            t_end *= 2.0
            suffix = f"x{j}"
            longer = replace(settings, t_end=t_end)
            comm.bcast((k, suffix, t_end, again))
            run_round(comm, again, k, out, longer, suffix)
            extended = classify_round(k, again, suffix)
            for d, pairs in extended.items():
                new = dict(pairs)
                results[d] = [(B, new.get(B, o)) for B, o in results[d]]
                print(f"threshold: round {k} extended to t_end = {t_end:g}, d = {d:g}: "
                      + ", ".join(f"B={B:.4g} {o}" for B, o in sorted(pairs)), flush=True)
        for d in plan:
            print(f"threshold: round {k}, d = {d:g}: "
                  + ", ".join(f"B={B:.4g} {o}" for B, o in sorted(results[d])), flush=True)
        return results

    if rank != 0:
        while True:
            message = comm.bcast(None)
            if not message:
                return EXIT_OK
            k, suffix, t_end, plan = message
            run_round(comm, plan, k, out, replace(settings, t_end=t_end), suffix)
    known = _seed_results(seed, d_values, settings) if seed else None
    brackets, _, rounds = locate_thresholds(
        d_values, evaluate_round, B_lo=B_lo, B_hi=B_hi, tol=tol, n=size,
        max_rounds=max_rounds, known=known)
    comm.bcast({})  # the empty plan releases the other ranks
    for d in d_values:
        b = brackets.get(d)
        text = ("no result" if b is None else
                f"B* in [{b.lo}, {b.hi}] ratio {b.ratio:.4g}"
                + ("" if b.resolved else " (NOT resolved)"))
        print(f"threshold: d = {d:g}: {text}", flush=True)
    print(f"threshold: {rounds} round(s) into {out}/", flush=True)
    return EXIT_OK


def run_round(comm, plan, k, out, settings, suffix=""):
    """Every rank: the sweeps of round ``k`` (one per ``d``, in order) through the campaign;
    ``suffix`` names an extension of the round (``x1``: its undecided runs, longer)."""
    for d, B_values in sorted(plan.items()):
        status = run_sweep(round_sweep(d, B_values, settings, k),
                           round_directory(out, d, k) + suffix,
                           comm=comm, command="threshold")
        if status != EXIT_OK:
            raise SystemExit(status)

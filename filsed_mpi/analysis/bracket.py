"""The threshold ``B*(d)`` of scene III by bisection in ``log B`` (docs/model.md §7).

Known results are ``(B, outcome)`` pairs at one ``d``, the outcomes of
``phases.classify_pair`` (or anything with an ``outcome`` attribute); ``LOW_SIDE`` outcomes lie
below ``B*`` (the pair comes together), ``HIGH_SIDE`` above it. ``threshold_bracket`` brackets
``B*``, ``next_points`` proposes the ``B`` of the next round (``sweep.threshold`` runs them as
ordinary sweeps), ``bisect_threshold`` is the serial form. Pure: no files, no MPI; imported
and re-exported by ``analysis.phases``.
"""
import logging
import math
from collections import defaultdict
from dataclasses import dataclass

logger = logging.getLogger(__name__)

#: Outcomes below ``B*`` (the pair comes together) and above it, for ``threshold_bracket``.
LOW_SIDE = ("approach", "collide")
HIGH_SIDE = ("separate",)


class NonMonotoneError(ValueError):
    """Known results are not ordered low side < high side in ``B`` (``strict=True``)."""


@dataclass(frozen=True)
class ThresholdBracket:
    """Where ``B*`` lies, given known ``(B, outcome)`` results at one ``d``.

    Attributes
    ----------
    lo, hi : float or None
        Primary bracket: the largest low-side ``B`` (approach/collide) and the smallest
        high-side ``B`` (separate) above it; None when that side has no result yet. For
        non-monotone results, the lowest low-to-high transition.
    ratio : float
        ``hi / lo`` (inf while open).
    resolved : bool
        ``ratio <= 1 + tol``.
    brackets : tuple of (float, float)
        Every low-to-high transition of the ``B``-ordered results (one if monotone).
    monotone : bool
        No high-side result below a low-side one, and no ``B`` with contradictory results.
    inversions : tuple of (float, str, float, str)
        Adjacent pairs ``(B_a, outcome_a, B_b, outcome_b)``, ``B_a < B_b``, with a high-side
        outcome at ``B_a`` and a low-side one at ``B_b``.
    conflicts : tuple of float
        ``B`` evaluated more than once with outcomes on both sides.
    unclassified : tuple of (float, str)
        Results on neither side (``unsteady``, ``undecided``, ...), ignored by the bracket.
    n_results : int
        Distinct ``B`` known.
    """

    lo: float | None
    hi: float | None
    ratio: float
    resolved: bool
    brackets: tuple
    monotone: bool
    inversions: tuple
    conflicts: tuple
    unclassified: tuple
    n_results: int

    @property
    def estimate(self) -> float:
        """Geometric midpoint of the primary bracket (NaN while open)."""
        if self.lo is None or self.hi is None:
            return float("nan")
        return math.sqrt(self.lo * self.hi)


def _outcome_name(outcome) -> str:
    return getattr(outcome, "outcome", outcome)


def _known_pairs(known):
    items = known.items() if isinstance(known, dict) else known
    grouped = defaultdict(list)
    for B, outcome in items:
        B = float(B)
        if not B > 0.0 or not math.isfinite(B):
            raise ValueError(f"B must be positive and finite, got {B}")
        grouped[B].append(_outcome_name(outcome))
    return grouped


def threshold_bracket(known, tol=0.05, *, low=LOW_SIDE, high=HIGH_SIDE, strict=False):
    """Bracket ``B*`` from known results (see ``ThresholdBracket``).

    Parameters
    ----------
    known : dict or iterable of (B, outcome)
        Outcomes (strings or ``PhaseClassification``) at the evaluated ``B``.
    tol : float
        Resolved when ``B_hi / B_lo <= 1 + tol``.
    low, high : tuple of str
        Outcomes below and above the threshold.
    strict : bool
        Raise ``NonMonotoneError`` instead of reporting non-monotone results.
    """
    grouped = _known_pairs(known)
    sides, unclassified, conflicts = [], [], []
    for B in sorted(grouped):
        outcomes = grouped[B]
        labels = {"L" if o in low else "H" if o in high else "U" for o in outcomes}
        classified = labels - {"U"}
        if len(classified) > 1:
            conflicts.append(B)
            unclassified.append((B, "/".join(sorted(set(outcomes)))))
        elif classified:
            name = next(o for o in outcomes if o in low or o in high)
            sides.append((B, classified.pop(), name))
        else:
            unclassified.append((B, outcomes[0]))
    brackets, inversions = [], []
    for (B_a, side_a, name_a), (B_b, side_b, name_b) in zip(sides, sides[1:]):
        if side_a == "L" and side_b == "H":
            brackets.append((B_a, B_b))
        elif side_a == "H" and side_b == "L":
            inversions.append((B_a, name_a, B_b, name_b))
    monotone = not inversions and not conflicts
    if not monotone:
        message = (f"non-monotone threshold results: inversions {inversions}, "
                   f"conflicts {conflicts}")
        if strict:
            raise NonMonotoneError(message)
        logger.warning(message)
    lows = [B for B, side, _ in sides if side == "L"]
    highs = [B for B, side, _ in sides if side == "H"]
    if brackets:
        lo, hi = brackets[0]
    else:
        # open: only one side seen (or every high below every low: then both None)
        lo = max(lows) if lows and not highs else None
        hi = min(highs) if highs and not lows else None
    ratio = hi / lo if lo is not None and hi is not None else math.inf
    return ThresholdBracket(lo=lo, hi=hi, ratio=ratio, resolved=ratio <= 1.0 + tol,
                            brackets=tuple(brackets), monotone=monotone,
                            inversions=tuple(inversions), conflicts=tuple(conflicts),
                            unclassified=tuple(unclassified), n_results=len(grouped))


def next_points(known, tol=0.05, *, n=1, pending=(), low=LOW_SIDE, high=HIGH_SIDE,
                expand=4.0, bounds=(None, None)):
    """The next ``B`` to evaluate to narrow ``B*``: bisection in ``log B``.

    Every unresolved bracket (one if the results are monotone; each low-to-high transition
    otherwise) is cut into gaps by the ``B`` already known but on neither side and by the
    ``pending`` ones (handed out, not finished). The widest gap in ``log B`` is split at its
    geometric midpoint, ``n`` times; gaps narrower than ``1 + tol`` are not split. With only
    one side known, the search expands by factors of ``expand`` away from it, within
    ``bounds``.

    Parameters
    ----------
    known : dict or iterable of (B, outcome)
        Finished results.
    tol : float
        Target ``B_hi / B_lo <= 1 + tol``.
    n : int
        How many points to propose (free ranks); more than 1 gives an ``(n+1)``-section.
    pending : iterable of float
        ``B`` running now; no point is proposed within a factor ``1 + tol`` of them.
    low, high : tuple of str
        Outcomes below / above ``B*``.
    expand : float
        Factor for an open bracket.
    bounds : (float or None, float or None)
        Allowed range of ``B``.

    Returns
    -------
    list of float
        Empty when every bracket is resolved (or cannot be refined further: see
        ``threshold_bracket(known).unclassified``), or the search hit ``bounds``.

    Raises
    ------
    ValueError
        No result on either side (give a starting bracket, e.g. ``B = 10`` and ``1000``).
    """
    if n < 1:
        return []
    bracket = threshold_bracket(known, tol, low=low, high=high)
    grouped = _known_pairs(known)
    pending = sorted(float(B) for B in pending)
    step = math.log1p(tol)
    B_min, B_max = bounds
    if bracket.lo is None and bracket.hi is None and not bracket.brackets:
        raise ValueError("next_points needs at least one result on either side of B*; "
                         f"known: {dict(grouped)}")
    proposals = []
    if not bracket.brackets:
        # open bracket: expand geometrically from the known side
        occupied = pending + sorted(grouped)
        start, factor = ((bracket.lo, expand) if bracket.lo is not None
                         else (bracket.hi, 1.0 / expand))
        B = start
        while len(proposals) < n:
            B *= factor
            if (B_max is not None and B > B_max) or (B_min is not None and B < B_min):
                break
            if all(abs(math.log(B / other)) > step for other in occupied):
                proposals.append(B)
        return proposals
    # gaps of every unresolved bracket, cut by unclassified and pending points
    inner = sorted({B for B, _ in bracket.unclassified} | set(pending))
    gaps = []
    for lo, hi in bracket.brackets:
        cuts = [lo] + [B for B in inner if lo < B < hi] + [hi]
        gaps.extend(zip(cuts, cuts[1:]))
    while len(proposals) < n and gaps:
        widest = max(range(len(gaps)), key=lambda i: math.log(gaps[i][1] / gaps[i][0]))
        lo, hi = gaps.pop(widest)
        if math.log(hi / lo) <= step:
            break
        mid = math.sqrt(lo * hi)
        proposals.append(mid)
        gaps.extend([(lo, mid), (mid, hi)])
    return proposals


def bisect_threshold(classify, B_lo, B_hi, tol=0.05, *, known=(), max_evaluations=60,
                     low=LOW_SIDE, high=HIGH_SIDE, expand=4.0, bounds=(None, None)):
    """Serial driver of ``next_points``: evaluate ``classify(B)`` until ``B*`` is resolved.

    Parameters
    ----------
    classify : callable
        ``B -> outcome`` (string or ``PhaseClassification``), e.g. a run plus
        ``classify_pair``.
    B_lo, B_hi : float
        Starting guesses, evaluated first unless already in ``known``.
    tol : float
        Stop when ``B_hi / B_lo <= 1 + tol``.
    known : dict or iterable of (B, outcome)
        Results to reuse.
    max_evaluations : int
        Budget of new evaluations.

    Returns
    -------
    bracket : ThresholdBracket
    evaluations : list of (float, str)
        The new evaluations, in order.
    """
    results = dict((float(B), _outcome_name(o)) for B, o in
                   (known.items() if isinstance(known, dict) else known))
    evaluations = []

    def evaluate(B):
        outcome = _outcome_name(classify(B))
        results[B] = outcome
        evaluations.append((B, outcome))

    for B in (float(B_lo), float(B_hi)):
        if B not in results and len(evaluations) < max_evaluations:
            evaluate(B)
    while len(evaluations) < max_evaluations:
        proposals = next_points(results, tol, low=low, high=high, expand=expand,
                                bounds=bounds)
        if not proposals:
            break
        evaluate(proposals[0])
    return threshold_bracket(results, tol, low=low, high=high), evaluations

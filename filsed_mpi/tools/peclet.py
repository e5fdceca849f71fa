"""Cost and time-step figures of a noisy sweep, per (Pe, B) (docs/ensembles.md, "The Peclet sweep").

``python -m filsed_mpi peclet DIR``: the command reads the run summaries of a sweep directory
(``store.sweepdir.SweepDirectory.read_summaries``) and ``summarise`` prints, for every (Pe, B): members, failed members, the mean wall time per
task (s), the mean fraction of steps split on their Brownian bridge (``thermal/
subdivided_steps`` over ``steps``), and the seed means of the Richardson shadow's time-step bias (shadow at ``2 dt`` minus main, over the
second half of each run) of the tangent correlation and of ``R_ee`` (L), with the standard
error of those means over seeds. Then the total CPU time of the tasks.
"""
import math
from collections import defaultdict

from ..simulation.fields import peclet


def _mean_se(values):
    values = [v for v in values if v is not None and math.isfinite(v)]
    if not values:
        return math.nan, math.nan
    mean = sum(values) / len(values)
    if len(values) < 2:
        return mean, math.nan
    var = sum((v - mean) ** 2 for v in values) / (len(values) - 1)
    return mean, math.sqrt(var / len(values))


def summarise(summaries) -> str:
    """The table of the module docstring from a sweep's run summaries (dicts)."""
    groups = defaultdict(list)
    for summary in summaries:
        p = summary["parameters"]
        groups[(peclet(p.get("kT") or 0.0), p["B"])].append(summary)
    lines = ["Pe B members failed wall_s_per_task split_fraction "
             "tangent_correlation_bias (1) R_ee_bias (L)"]
    total = 0.0
    for (Pe, B), members in sorted(groups.items()):
        wall = [m["wall_time_s"] for m in members]
        total += sum(wall)
        failed = sum(m["outcome"] != "completed" for m in members)
        kT = members[0]["parameters"].get("kT") or 0.0
        thermal = [m.get("thermal", {}) for m in members]
        split = _mean_se([t.get("subdivided_steps", 0) / max(m["steps"], 1)
                          for t, m in zip(thermal, members)])[0] if kT > 0 else 0.0
        c_bias = _mean_se([t.get("tangent_correlation_bias") for t in thermal])
        r_bias = _mean_se([t.get("R_ee_bias") for t in thermal])
        lines.append(f"{Pe:g} {B:g} {len(members)} {failed} {sum(wall) / len(wall):.2f} "
                     f"{split:.3f} {c_bias[0]:+.4f} +- {c_bias[1]:.4f} "
                     f"{r_bias[0]:+.4f} +- {r_bias[1]:.4f}")
    lines.append(f"total task wall time {total:.0f} s over {sum(map(len, groups.values()))} tasks")
    return "\n".join(lines)

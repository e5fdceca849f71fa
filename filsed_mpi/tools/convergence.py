"""Work-precision report: error against wall time for each integrator (CLI ``convergence``).

For one scene and parameter set, every integrator runs over a ladder of step sizes (the
implicit one also over a ladder of ``rtol``), and its errors in ``A`` and ``v`` (relative, of
filament 1) and in the bead positions (in ``L``) are measured against a tight reference: the
adaptive implicit scheme at ``rtol = 1e-8``. All runs stop at the same time ``t_cmp``: the
requested ``t_end``, or, if the reference collides first, the last output time before its
contact.

A run predicted to exceed ``budget`` seconds (its per-step cost, measured over a short probe,
times the steps it needs) is run only over a short horizon instead; its error is measured there
against a reference over the same horizon, its wall time is the per-step cost times the steps
of the full run, and the row is marked ``extrapolated``. That is how the inertial (paper's)
scheme, at ``1e-6`` per step, and explicit overdamped stepping, limited by the stiffest
bending mode, enter the figure.
"""
import logging
import time as wallclock

import numpy as np

from ..simulation.config import SimulationConfig
from ..simulation.integrators import largest_bead_norm
from ..analysis.plots import new_figure, save_figure, save_table
from ..simulation.solver import Simulation

logger = logging.getLogger(__name__)

REFERENCE_RTOL = 1e-8
FIELDS = ("integrator", "control", "value", "steps", "wall_s", "error_A", "error_v",
          "error_position_L", "estimated_error_A", "extrapolated", "horizon_tau_c", "solver",
          "cpu_s")
#: The ``solver`` of the implicit scheme's rows at the config's default (the baselines'
#: rows have none: "").
DEFAULT_SOLVER = "auto"


def _run(options: dict, **overrides):
    """``(simulation, report, cost)``: ``cost`` the ``(wall, cpu)`` seconds of its ``run()``
    (CPU time of this process: on a shared machine less disturbed by the others' load)."""
    simulation = Simulation(SimulationConfig(**{**options, **overrides}))
    start, start_cpu = wallclock.perf_counter(), wallclock.process_time()
    report = simulation.run()
    return simulation, report, (wallclock.perf_counter() - start,
                                wallclock.process_time() - start_cpu)


def _errors(simulation, reference) -> dict:
    a, r = simulation.series.arrays(), reference.series.arrays()
    positions = (simulation.integrator.absolute_positions
                 - reference.integrator.absolute_positions)
    return {"error_A": abs(a["A"][-1, 0] / r["A"][-1, 0] - 1.0),
            "error_v": abs(a["v"][-1, 0] / r["v"][-1, 0] - 1.0),
            "error_position_L": largest_bead_norm(positions),
            "estimated_error_A": simulation.final_errors()["A_error"][0] / r["A"][-1, 0]}


def comparison_time(options: dict) -> float:
    """``t_end``, or the last output time before the reference's first contact."""
    reference, report, _ = _run(options, rtol=REFERENCE_RTOL)
    if report.outcome == "completed":
        return float(options["t_end"])
    interval = reference.config.sampling_interval
    return float(np.floor(report.t_final / interval - 1e-9) * interval)


def work_precision(options: dict, rtols=(1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7),
                   implicit_dts=(0.2, 0.1, 0.05, 0.02, 0.01),
                   inertial_dts=(2e-6, 1e-6), explicit_dts=None, budget=30.0, echo=print,
                   solvers=(DEFAULT_SOLVER,)):
    """Rows of ``FIELDS`` for the scene ``options`` (SimulationConfig keywords, with t_end).

    The adaptive implicit scheme runs its ``rtols`` with each of ``solvers`` (the config's
    ``solver``: ``"auto"``, ``"dense-reuse"``, ...), alternately at each ``rtol`` so that
    the curves see the same load of the machine; the fixed-step rows take the first."""
    t_cmp = comparison_time(options)
    options = dict(options, t_end=t_cmp, output_interval=t_cmp / 50)
    echo(f"comparison time {t_cmp:.4g} tau_c; reference: implicit, rtol {REFERENCE_RTOL:g}")
    reference, _, _ = _run(options, rtol=REFERENCE_RTOL)
    rows = []

    def add(integrator, control, value, simulation, steps, cost, errors_against,
            extrapolated, horizon, solver=""):
        wall, cpu = cost
        row = {"integrator": integrator, "control": control, "value": value, "steps": steps,
               "wall_s": wall, **_errors(simulation, errors_against),
               "extrapolated": extrapolated, "horizon_tau_c": horizon, "solver": solver,
               "cpu_s": cpu}
        rows.append(row)
        named = "" if solver in ("", DEFAULT_SOLVER) else f" [{solver}]"
        echo(f"{integrator:<9} {control}={value:<8g} steps={steps:<10d} wall={wall:<10.4g} s"
             f" cpu={cpu:<10.4g} s"
             f"{' (extrapolated)' if extrapolated else ''}  error A {row['error_A']:.2e}"
             f"  v {row['error_v']:.2e}  positions {row['error_position_L']:.2e} L"
             f"  (estimated A {row['estimated_error_A']:.2e}){named}")

    for rtol in rtols:
        for solver in solvers:
            simulation, report, cost = _run(options, rtol=rtol, solver=solver)
            add("implicit", "rtol", rtol, simulation, report.steps, cost, reference, False,
                t_cmp, solver)
    for dt in implicit_dts:
        if dt * 2 <= t_cmp / 50 * (1 + 1e-9):
            simulation, report, cost = _run(options, dt=dt, solver=solvers[0])
            add("implicit", "dt", dt, simulation, report.steps, cost, reference, False, t_cmp,
                solvers[0])
    explicit_dts = explicit_dts or _explicit_ladder(reference)
    for integrator, dts in (("inertial", inertial_dts), ("explicit", explicit_dts)):
        for dt in dts:
            add_fixed_step(add, options, integrator, dt, t_cmp, budget, reference)
    return rows


def explicit_stability_limit(simulation) -> float:
    """Largest stable forward-Euler step (tau_c) at the initial state: ``2 / lambda_max``.

    ``lambda_max`` is the largest decay rate of the linearised motion ``P M P K`` (``K`` the
    bending stiffness, ``P`` the projector onto motions that keep bond lengths).
    """
    from ..model.constraints import constraint_jacobian

    system = simulation.system
    r = simulation.integrator.positions
    n3 = 3 * system.n_beads
    M = system.hydrodynamics.matrix(r)
    G = constraint_jacobian(r, system.n_fil, system.N, system.pin_separation)
    P = np.eye(n3) - G.T @ np.linalg.solve(G @ G.T, G)
    K = np.kron(np.kron(np.eye(system.n_fil), system.stiffness), np.eye(3))
    rate = np.linalg.eigvals(P @ M @ P @ K).real.max()
    return 2.0 / rate / system.tau_c


def _explicit_ladder(simulation):
    limit = explicit_stability_limit(simulation)
    return (0.9 * limit, 0.45 * limit)


def add_fixed_step(add, options, integrator, dt, t_cmp, budget, reference):
    """One fixed-step row: the full run if affordable (against ``reference``), else a short
    horizon against a reference over that horizon, its cost extrapolated."""
    probe_steps = 200
    probe_time = probe_steps * dt
    # the baselines run without the shadow: only their raw cost per step is compared
    options = dict(options, error_estimate=False)
    probe, report, (wall, _) = _run(options, integrator=integrator, dt=dt, t_end=probe_time,
                                    output_interval=probe_time)
    per_step = wall / max(report.steps, 1)
    full_steps = int(round(t_cmp / dt))
    if per_step * full_steps <= budget:
        simulation, report, cost = _run(options, integrator=integrator, dt=dt)
        add(integrator, "dt", dt, simulation, report.steps, cost, reference, False, t_cmp)
        return
    affordable = max(probe_steps, int(budget / per_step))
    horizon = min(t_cmp, affordable * dt)
    simulation, report, cost = _run(options, integrator=integrator, dt=dt, t_end=horizon,
                                    output_interval=horizon)
    short_reference, _, _ = _run(options, rtol=REFERENCE_RTOL, t_end=horizon,
                                 output_interval=horizon, error_estimate=True)
    scale = full_steps / max(report.steps, 1)
    add(integrator, "dt", dt, simulation, full_steps, (cost[0] * scale, cost[1] * scale),
        short_reference, True, horizon)


def write_table(rows, path):
    """The rows as CSV at ``path``, whole or not at all (``analysis.plots.save_table``)."""
    save_table(rows, path, fieldnames=FIELDS)


def work_precision_figure(rows, title="", path=None):
    """Position error (L) against wall time, log-log, one curve per integrator.

    Positions, not A, because the error of the extrapolated rows is measured over a short
    horizon, where A is still small; the bead positions' error (for the inertial scheme, its
    lag behind the overdamped motion) is set within a few relaxation times and then stays.
    """
    fig, ax = new_figure(4.2, 3.2)
    styles = {("implicit", "rtol"): ("o-", "implicit, adaptive (rtol)"),
              ("implicit", "dt"): ("s--", "implicit, fixed dt"),
              ("inertial", "dt"): ("^-", "inertial (paper's scheme)"),
              ("explicit", "dt"): ("v-", "explicit overdamped")}
    curves = [(integrator, control, DEFAULT_SOLVER, style, label)
              for (integrator, control), (style, label) in styles.items()]
    # the implicit scheme's other solvers (``work_precision(solvers=...)``), one curve each
    curves[1:1] = [("implicit", "rtol", solver, "D-", f"implicit, adaptive, solver {solver}")
                   for solver in dict.fromkeys(_solver(r) for r in rows)
                   if solver != DEFAULT_SOLVER]
    for integrator, control, solver, style, label in curves:
        chosen = [r for r in rows if r["integrator"] == integrator and r["control"] == control
                  and (control == "dt" or _solver(r) == solver)]
        if not chosen:
            continue
        wall = np.array([r["wall_s"] for r in chosen])
        error = np.array([r["error_position_L"] for r in chosen])
        line, = ax.plot(wall, error, style, label=label, markersize=4)
        hollow = np.array([r["extrapolated"] for r in chosen])
        if hollow.any():
            ax.plot(wall[hollow], error[hollow], style[0], markerfacecolor="white",
                    color=line.get_color(), markersize=6, label="  (cost extrapolated)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wall time [s] (one core)")
    ax.set_ylabel(r"error of the bead positions [$L$]")
    if title:
        ax.set_title(title, fontsize=8)
    ax.legend(fontsize=6)
    if path:
        save_figure(fig, path)
    return fig


def _solver(row) -> str:
    return row.get("solver", DEFAULT_SOLVER)


def speedup_at_equal_error(rows, baseline: str, solver: str = DEFAULT_SOLVER,
                           clock: str = "wall_s") -> list:
    """For each ``baseline`` row: its time (``clock``: ``wall_s``, or ``cpu_s``) over the
    adaptive implicit scheme's (with ``solver``), at the same position error (the implicit
    curve interpolated in log-log; ``nan`` outside its range, or without that curve). The
    rows' keys: ``baseline_<clock>``, ``implicit_<clock>``, ``ratio``."""
    ours = sorted((r["error_position_L"], r[clock]) for r in rows
                  if r["integrator"] == "implicit" and r["control"] == "rtol"
                  and _solver(r) == solver)
    errors = np.log([e for e, _ in ours])
    times = np.log([w for _, w in ours])
    out = []
    for row in rows:
        if row["integrator"] != baseline:
            continue
        target = np.log(row["error_position_L"])
        ours_time = (float(np.exp(np.interp(target, errors, times)))
                     if ours and errors.min() <= target <= errors.max() else float("nan"))
        out.append({"dt": row["value"], "error_position_L": row["error_position_L"],
                    f"baseline_{clock}": row[clock], f"implicit_{clock}": ours_time,
                    "ratio": row[clock] / ours_time, "extrapolated": row["extrapolated"]})
    return out

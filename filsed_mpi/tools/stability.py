"""The stability suite of stiff and extreme cases (``make stability``, CLI ``stability``).

Every case must end with a classified outcome and no garbage: finite positions, bond error
below 1e-10, bounded bending energy, and a reason when it did not complete. The fast ones are
also in ``tests/test_stability.py``; this runs the whole list and writes a table.

Findings the cases document (docs/numerics.md, "Stiff and extreme cases"):

- with the paper's Oseen mobility, beads of different filaments (or of one folding filament)
  that come within about 1.4 b make the tension matrix ``G M G^T`` singular: tensions and bead
  speeds diverge in finite time, and the run fails with that diagnosis. RPY does not.
- with ``contact = "stop"`` the first contact ends the run as ``collide``; ``repel`` goes on.
"""
import logging
import time as wallclock

import numpy as np

from ..analysis.plots import save_table
from ..model.bending import bending_energy
from ..simulation.config import SimulationConfig
from ..simulation.solver import Simulation

logger = logging.getLogger(__name__)

#: (label, config options). Times in tau_c.
CASES = [
    ("stiff rod B=1e-3", dict(scene="single", B=1e-3, t_end=5.0)),
    ("stiff rod B=1e-3 N=200", dict(scene="single", B=1e-3, t_end=1.0, N=200)),
    ("N=200 B=1", dict(scene="single", B=1.0, t_end=1.0, N=200)),
    ("N=120 B=100", dict(scene="single", B=100.0, t_end=2.0, N=120)),
    ("floppy B=1e4", dict(scene="single", B=1e4, t_end=10.0)),
    ("floppy B=1e4 rpy", dict(scene="single", B=1e4, t_end=10.0, mobility="rpy")),
    ("floppy B=1e5", dict(scene="single", B=1e5, t_end=10.0)),
    ("floppy B=1e5 rpy repel", dict(scene="single", B=1e5, t_end=10.0, mobility="rpy",
                                    contact="repel")),
    ("I d=0.05", dict(scene="I", B=100.0, d=0.05, t_end=5.0)),
    ("I d=0.05 rpy", dict(scene="I", B=100.0, d=0.05, t_end=5.0, mobility="rpy")),
    ("II d=0.05", dict(scene="II", B=100.0, d=0.05, t_end=5.0)),
    ("II d=0.05 rpy", dict(scene="II", B=100.0, d=0.05, t_end=5.0, mobility="rpy")),
    ("III d=0.2 B=1 to contact", dict(scene="III", B=1.0, d=0.2, t_end=5.0)),
    ("III d=0.2 B=1 repel", dict(scene="III", B=1.0, d=0.2, t_end=3.0, contact="repel")),
    ("III d=0.5 B=1e4", dict(scene="III", B=1e4, d=0.5, t_end=5.0)),
    ("inertial B=1 dt=1e-6", dict(scene="single", B=1.0, t_end=0.002, integrator="inertial")),
]


def run_case(label: str, options: dict) -> dict:
    """Run one case; returns a row with the outcome and the checks of the module docstring."""
    config = SimulationConfig(**options)
    start = wallclock.perf_counter()
    simulation = Simulation(config)
    report = simulation.run()
    wall = wallclock.perf_counter() - start
    system, positions = simulation.system, simulation.integrator.positions
    energy = bending_energy(positions, system.n_fil, system.N, system.kappa, system.b)
    errors = simulation.final_errors()
    return {
        "case": label, "outcome": report.outcome, "t_final": report.t_final,
        "steps": report.steps, "rejected": report.rejected, "wall_s": wall,
        "max_bond_error": report.max_bond_error,
        "position_error_L": errors["position_error"],
        "finite": bool(np.all(np.isfinite(positions))),
        # bending energy against the work gravity does on one filament falling its length
        "bending_energy_over_FeL": energy / (system.total_force * system.L),
        "reason": report.reason,
    }


def run_suite(cases=CASES, out_path=None, echo=print):
    rows = []
    for label, options in cases:
        row = run_case(label, options)
        rows.append(row)
        echo(f"{row['case']:<28} {row['outcome']:<9} t={row['t_final']:<9.4g} "
             f"steps={row['steps']:<6} rejected={row['rejected']:<5} {row['wall_s']:7.2f} s  "
             f"bond {row['max_bond_error']:.1e}  position error {row['position_error_L']:.1e} L"
             f"  H_b/(F_e L) {row['bending_energy_over_FeL']:.3g}"
             + (f"\n{'':<28} reason: {row['reason']}" if row["reason"] else ""))
    if out_path:
        save_table(rows, out_path)  # (atomically: store.atomic, through analysis.plots)
    return rows

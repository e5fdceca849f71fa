"""The cost counters of every run (issue 20, item 1): mobility products, the wall time inside
them, GMRES iterations, the preconditioner's and the contacts' wall time, in the report, the
JSON summary, the printed summary and the run file, carried across a checkpoint."""
import io
import json

import h5py
import numpy as np
import pytest

from filsed_mpi.model.hydrodynamics import FreeSpace
from filsed_mpi.simulation.config import SimulationConfig
from filsed_mpi.simulation.counters import COUNTER_UNITS, SolveCounters
from filsed_mpi.simulation.record import RunReport
from filsed_mpi.simulation.solver import Simulation
from filsed_mpi.store.runfile import read_record, run_file_image, run_summary

#: A cloud small enough for the suite, forced onto the Krylov path; contacts repel.
CLOUD = dict(scene="cloud", filaments=4, N=8, radius=1.2, B=100.0, t_end=0.004, seed=2,
             solver="krylov")


def test_the_report_has_every_counter_with_a_unit():
    names = {field for field in SolveCounters.__dataclass_fields__}
    assert names == set(COUNTER_UNITS) == set(RunReport().counters)
    assert {COUNTER_UNITS[n] for n in names if n.endswith("_seconds")} == {"s"}


def test_every_product_of_a_krylov_run_is_counted(monkeypatch):
    """The counter equals the products that went through the hydrodynamics door."""
    calls = []
    product = FreeSpace.product

    def counted(self, positions, forces):
        calls.append(1)
        return product(self, positions, forces)

    monkeypatch.setattr(FreeSpace, "product", counted)
    simulation = Simulation(SimulationConfig(**CLOUD))
    report = simulation.run()
    assert report.outcome == "completed"
    simulation.record()  # the final velocity is cached: no further product
    assert report.mobility_products == len(calls) > report.solves
    assert report.gmres_iterations > 0 and report.mobility_matrices == 0
    assert report.product_seconds > 0 and report.preconditioner_seconds > 0
    assert report.contact_seconds > 0
    assert report.product_seconds + report.preconditioner_seconds < report.wall_time


def test_a_dense_run_counts_matrices_not_products():
    simulation = Simulation(SimulationConfig(**dict(CLOUD, solver="dense")))
    report = simulation.run()
    assert report.mobility_products == report.gmres_iterations == 0
    assert report.product_seconds == report.preconditioner_seconds == 0.0
    # one per step solve and one per sampled velocity (main and shadow)
    samples = len(simulation.series.times)
    assert report.mobility_matrices == report.solves + 2 * samples


def test_counters_reach_the_summary_and_the_run_file():
    simulation = Simulation(SimulationConfig(**CLOUD))
    simulation.run()
    record = simulation.record()
    summary = json.loads(json.dumps(run_summary(record)))
    image = run_file_image(record)
    with h5py.File(io.BytesIO(image), "r") as h5:
        attributes = {name: h5.attrs[name] for name in COUNTER_UNITS}
        assert json.loads(h5.attrs["counter_units"]) == COUNTER_UNITS
    for name, value in record.report.counters.items():
        assert summary[name] == value == attributes[name]
    assert read_record(io.BytesIO(image)).equals(record)


def test_counters_accumulate_across_a_checkpoint():
    """Stopped after a few steps, saved, restored in a new Simulation and run on: the same
    trajectory bit for bit, the same products and iterations as the uninterrupted run."""
    whole = Simulation(SimulationConfig(**CLOUD))
    whole.run()
    first = Simulation(SimulationConfig(**CLOUD), stop_iteration=4)
    first.run()
    assert first.report.outcome == "stopped" and first.report.mobility_products > 0
    state = first.state()
    second = Simulation(SimulationConfig(**CLOUD))
    second.load_state(state)
    assert second.report.mobility_products == first.report.mobility_products
    second.run()
    assert np.array_equal(second.integrator.positions, whole.integrator.positions)
    for name in ("mobility_products", "gmres_iterations", "mobility_matrices", "solves"):
        assert getattr(second.report, name) == getattr(whole.report, name), name
    assert second.report.product_seconds > first.report.product_seconds


def test_the_printed_summary_states_the_cost(capsys):
    from filsed_mpi.__main__ import main

    arguments = ["simulate", "--scene", "cloud", "--filaments", "4", "--N", "8", "--radius",
                 "1.2", "--t-end", "0.004", "--seed", "2", "--solver", "krylov"]
    assert main(arguments) == 0
    out = capsys.readouterr().out
    line = [x for x in out.splitlines() if x.startswith("cost:")]
    assert line and "mobility products" in line[0] and "GMRES iterations" in line[0]
    assert "preconditioner" in line[0] and "contacts" in line[0]


def test_a_krylov_solve_over_its_iteration_cap_fails_the_fixed_step_in_words(monkeypatch):
    """GMRES is bounded (``KRYLOV_MAX_ITERATIONS``): over it a fixed-step run ends ``failed``
    at once, saying which step and what to do, and the failed solve's products count."""
    from filsed_mpi.simulation.integrators import saddle

    simulation = Simulation(SimulationConfig(**dict(CLOUD, dt=0.0005)), stop_iteration=2)
    simulation.run()
    before = simulation.report.mobility_products
    monkeypatch.setattr(saddle, "KRYLOV_MAX_ITERATIONS", 0)  # any iteration is over it
    simulation.stop_iteration = None
    report = simulation.run()
    assert report.outcome == "failed"
    assert "GMRES did not converge in 0 iterations" in report.reason
    assert "effective step h = " in report.reason and "smaller" in report.reason
    assert report.mobility_products > before


def test_a_sample_velocity_starts_from_the_last_step_and_costs_fewer_products():
    """After a step the Krylov velocity solve starts from that step's solution: fewer
    products than a cold start, the same velocity to the solver's tolerance."""
    from filsed_mpi.model.krylov import krylov_instantaneous_velocity

    simulation = Simulation(SimulationConfig(**CLOUD), stop_iteration=4)
    simulation.run()
    main = simulation.integrator
    saddle_point, system = main.saddle_point, simulation.system
    positions = main.positions
    before = saddle_point.counters.mobility_products
    warm = saddle_point.velocities(positions)
    warm_products = saddle_point.counters.mobility_products - before
    cold, _, info = krylov_instantaneous_velocity(
        positions, system.forces_without_bending(positions), system.filaments,
        saddle_point.hydrodynamics, saddle_point.tol)
    assert warm_products < info["products"]
    scale = np.abs(cold).max()
    assert np.abs(warm - cold).max() <= 10 * saddle_point.tol * scale

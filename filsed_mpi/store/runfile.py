"""Self-describing HDF5 result files of one run, readable with plain h5py.

Layout (``FORMAT_VERSION`` 2; 2 adds the sealed summary beside the file, nothing inside)::

    /                 attrs: format_version, code_version, created (UTC), scene, outcome,
                      reason, steps, wall_time_s, max_bond_error, t_final_tau_c, contact_time,
                      every SimulationConfig field (prefix "param_"), derived units ("unit_")
    /timeseries/t     time in tau_c
    /timeseries/NAME  one dataset per observable of the scene; attrs: units; per-filament
                      observables have shape (n_times, n_fil)
    /errors/NAME_error  its Richardson error estimate, same shape and units (solver.py);
                      /errors/position_error: largest bead position error, in L
    /final/positions  (n_beads, 3) in L; /final/velocities in L/tau_c

Files are written through ``store.atomic.write_hdf5``: a crash never leaves a half-written
result under the final name.
"""
import datetime
import json

import h5py
import numpy as np

from .. import code_version
from .atomic import hdf5_image, write_bytes
from ..simulation.observables import UNITS

FORMAT_VERSION = 2
#: Run files from this format on have a sealed summary beside them (``store.integrity``).
SEALED_SINCE_FORMAT = 2


def derived_units(system) -> dict:
    """The derived constants a reader needs to convert back to simulation units."""
    return {"tau_c": system.tau_c, "F_e": system.total_force, "kappa": system.kappa,
            "b": system.b, "a": system.a, "eta": system.eta, "xi_perp": system.xi_perp,
            "bead_mass": system.mass, "velocity_unit": system.velocity_unit}


def write_run(path: str, simulation) -> bytes:
    """Write a finished (or stopped) ``solver.Simulation`` to ``path``; returns the bytes."""
    image = run_file_image(simulation)
    write_bytes(path, image)
    return image


def run_file_image(simulation) -> bytes:
    """The run file of ``simulation``, as bytes (built in memory, ``store.atomic``)."""
    config, system, report = simulation.config, simulation.system, simulation.report
    arrays = simulation.series.arrays()

    def write(h5):
        h5.attrs["format_version"] = FORMAT_VERSION
        h5.attrs["code_version"] = code_version()
        h5.attrs["created"] = datetime.datetime.now(datetime.timezone.utc).isoformat()
        h5.attrs["scene"] = config.scene
        for key, value in config.as_dict().items():
            h5.attrs[f"param_{key}"] = "none" if value is None else value
        for key, value in derived_units(system).items():
            h5.attrs[f"unit_{key}"] = value
        h5.attrs["outcome"] = report.outcome
        h5.attrs["reason"] = report.reason
        h5.attrs["steps"] = report.steps
        h5.attrs["rejected_steps"] = report.rejected
        h5.attrs["solves"] = report.solves
        h5.attrs["error_method"] = error_method(simulation)
        h5.attrs["wall_time_s"] = report.wall_time
        h5.attrs["max_bond_error"] = report.max_bond_error
        h5.attrs["t_final_tau_c"] = report.t_final
        h5.attrs["contact_time_tau_c"] = report.contact_time
        h5.attrs["units"] = json.dumps({"t": "tau_c", **UNITS})
        series = h5.create_group("timeseries")
        for name, values in arrays.items():
            dataset = series.create_dataset(name, data=values)
            dataset.attrs["units"] = "tau_c" if name == "t" else UNITS[name]
        errors = h5.create_group("errors")
        for name, values in simulation.errors().items():
            dataset = errors.create_dataset(name, data=values)
            dataset.attrs["units"] = UNITS.get(name[:-len("_error")], "L")
        final = h5.create_group("final")
        final.create_dataset("positions",
                             data=simulation.integrator.absolute_positions / system.L)
        final["positions"].attrs["units"] = "L"
        final.create_dataset("velocities",
                             data=simulation.integrator.velocities() / system.velocity_unit)
        final["velocities"].attrs["units"] = "L/tau_c"

    return hdf5_image(write)


def read_series(path: str) -> dict:
    """``{name: array}`` of a run file's ``/timeseries`` (``t`` and every observable) and
    ``/errors`` (``NAME_error``)."""
    out = {}
    with h5py.File(path, "r") as h5:
        for name in h5["timeseries"]:
            out[name] = h5["timeseries"][name][:]
        if "errors" in h5:
            for name in h5["errors"]:
                out[name] = h5["errors"][name][:]
    return out


def read_final_positions(path: str) -> np.ndarray:
    """``/final/positions`` of a run file: the bead positions ``(n_beads, 3)`` at the end, in L."""
    with h5py.File(path, "r") as h5:
        return h5["final/positions"][:]


def error_method(simulation) -> str:
    return (f"Richardson against a shadow run at twice the step, scheme order "
            f"{simulation.order}: error = |main - shadow| / {simulation.error_denominator:g}")


def run_summary(simulation) -> dict:
    """JSON-ready summary: parameters, final observables, cost and outcome (CLI ``--json``)."""
    report = simulation.report
    return {
        "parameters": simulation.config.as_dict(),
        "observables": simulation.final_observables(),
        "errors": simulation.final_errors(),
        "error_method": error_method(simulation),
        "units": {k: UNITS[k] for k in simulation.final_observables()},
        "t_final": report.t_final,
        "steps": report.steps,
        "rejected_steps": report.rejected,
        "solves": report.solves,
        "wall_time_s": report.wall_time,
        "max_bond_error": report.max_bond_error,
        "outcome": report.outcome,
        "reason": report.reason,
        "contact_time": None if np.isnan(report.contact_time) else report.contact_time,
        "code_version": code_version(),
    }

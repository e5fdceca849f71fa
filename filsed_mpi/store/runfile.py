"""Self-describing HDF5 result files of one run, readable with plain h5py.

Layout (``FORMAT_VERSION`` 3; 2 added the sealed summary beside the file, 3 the H5MD
groups below)::

    /                 attrs: format_version, code_version, created (UTC), scene, outcome,
                      reason, steps, wall_time_s, max_bond_error, t_final_tau_c, contact_time,
                      contact_beads, the cost counters (mobility_products, product_seconds,
                      gmres_iterations, preconditioner_seconds, contact_seconds,
                      mobility_matrices; their units in counter_units, JSON), every
                      SimulationConfig field (prefix "param_"), derived
                      units ("unit_"), the run's extras ("extra_": a cloud's v_single, L/tau_c)
    /timeseries/t     time in tau_c
    /timeseries/NAME  one dataset per observable of the scene; attrs: units; per-filament
                      observables have shape (n_times, n_fil)
    /errors/NAME_error  its Richardson error estimate, same shape and units (solver.py);
                      /errors/position_error: largest bead position error, in L
    /final/positions  (n_beads, 3) in L; /final/velocities in L/tau_c

Format 3 adds an H5MD 1.1 view of the same run (https://www.nongnu.org/h5md/h5md.html), with
a ``unit`` attribute on every dataset (``L``, ``tau_c``, ``L/tau_c``, ``rad``, ``1`` for
numbers without a unit, ``""`` for text); the groups above stay as they were (``gather`` and the
report read them) and the H5MD observables are *hard links* to them, so nothing is stored
twice::

    /h5md             attrs version = [1, 1]; author/ (name), creator/ (name = "filsed_mpi",
                      version): fixed-length strings
    /particles/filaments/
        box/          attrs dimension = 3, boundary = ["none", "none", "none"] (free space),
                      or ["periodic"] * 3 with edges/ (value (frames, 3) in L, step, time:
                      the time-dependent form MDAnalysis reads; scene suspension; positions
                      unwrapped)
        position/value  (frames, n_beads, 3) float64 in L, laboratory frame, gzip + shuffle
        position/step   (frames,) int64: accepted main steps at each frame (per frame, as
                        MDAnalysis needs); position/time (frames,) in tau_c
        position_error/{value, step, time}  the Richardson position error of each frame, in L
                        (its sample's ``/errors/position_error``)
        filament      (n_beads,) int32: the filament (0, 1) each bead belongs to
    /connectivity/bonds  (n_bonds, 2) int32 bead indices, attr particles_group (a reference
                      to /particles/filaments)
    /observables/NAME/{value, step, time}  every observable at every sample: value is
                      /timeseries/NAME, time is /timeseries/t (hard links)
    /parameters/NAME  every SimulationConfig field as a scalar dataset with its unit (a field
                      left unset, None, is an empty dataset)

The frames are the samples of the observables (the solver lands exactly on every output time,
so no interpolation is needed and a frame's error is its sample's ``position_error``).
``SimulationConfig.trajectory`` chooses them: ``every`` sample (default), the ``final`` sample
only, or ``none`` (no ``/particles``, no ``/connectivity``; ``/final`` still holds the last
positions). A scene-III pair of 30-bead filaments at 101 samples takes 142 kB (``every``),
61 kB (``final``), 54 kB (``none``). ``read_trajectory`` reads them back.

The filament index is a dataset of its own, ``filament``, not H5MD's ``species``: every bead is
the same kind of particle, and readers map a species to a particle type. Run files use HDF5
1.8's file format (``LIBVER``: compact groups, 13 kB less for the many small H5MD groups).

What is written is a ``simulation.record.RunRecord`` (``Simulation.record()``): ``write_run``,
``run_file_image`` and ``run_summary`` read nothing of a live simulation and solve nothing (the
final velocities are the record's); ``read_record(path)`` gives the record back. Files are
written through ``store.atomic``: a crash never leaves a half-written result under the final
name.
"""
import datetime
import json

import h5py
import numpy as np

from .. import code_version
from .atomic import hdf5_image, read_hdf5, write_bytes
from ..simulation.fields import FIELD_UNITS
from ..simulation.observables import THERMAL_UNITS, UNITS
from ..simulation.record import RunRecord, RunReport, derived_units  # noqa: F401 (derived_units: readers)
from ..simulation.counters import COUNTER_UNITS

#: The H5MD particles group of the filaments' beads.
PARTICLES = "particles/filaments"
#: Units of the SimulationConfig fields in /parameters, from the field registry ("sim": the
#: simulation units that L, gamma0, force and the bead mass are given in, docs/model.md §3;
#: "1" for numbers without a dimension, choices and flags).
PARAMETER_UNITS = FIELD_UNITS
#: HDF5 file format of run files: 1.8's compact groups take ~13 kB less than the earliest
#: format for the many small groups of H5MD (every HDF5 from 1.8, 2008, reads them).
LIBVER = ("v108", "v108")
#: gzip level of the trajectory (with the shuffle filter: float64 positions compress ~2x).
GZIP_LEVEL = 6

FORMAT_VERSION = 3
#: Run files from this format on have a sealed summary beside them (``store.integrity``).
SEALED_SINCE_FORMAT = 2


def write_run(path: str, record: RunRecord) -> bytes:
    """Write the run file of ``record`` (``Simulation.record()``) to ``path``; returns the bytes."""
    image = run_file_image(record)
    write_bytes(path, image)
    return image


def run_file_image(record: RunRecord) -> bytes:
    """The run file of ``record``, as bytes (built in memory, ``store.atomic``). Writes what
    the record holds: reads no live simulation, solves nothing."""
    config, report = record.config, record.report

    def write(h5):
        h5.attrs["format_version"] = FORMAT_VERSION
        h5.attrs["code_version"] = code_version()
        h5.attrs["created"] = datetime.datetime.now(datetime.timezone.utc).isoformat()
        h5.attrs["scene"] = config.scene
        for key, value in config.as_dict().items():
            h5.attrs[f"param_{key}"] = "none" if value is None else value
        for key, value in record.units.items():
            h5.attrs[f"unit_{key}"] = value
        h5.attrs["outcome"] = report.outcome
        h5.attrs["reason"] = report.reason
        h5.attrs["steps"] = report.steps
        h5.attrs["rejected_steps"] = report.rejected
        h5.attrs["solves"] = report.solves
        h5.attrs["error_method"] = record.error_method
        h5.attrs["wall_time_s"] = report.wall_time
        h5.attrs["max_bond_error"] = report.max_bond_error
        h5.attrs["t_final_tau_c"] = report.t_final
        h5.attrs["contact_time_tau_c"] = report.contact_time
        h5.attrs["contact_beads"] = np.asarray(report.contact_beads, dtype=np.int64)
        for key, value in report.counters.items():  # the cost counters, COUNTER_UNITS
            h5.attrs[key] = value
        h5.attrs["counter_units"] = json.dumps(COUNTER_UNITS)
        for key, value in record.extras.items():  # e.g. a cloud's v_single, L/tau_c
            h5.attrs[f"extra_{key}"] = value
        h5.attrs["units"] = json.dumps({"t": "tau_c", **UNITS})
        series = h5.create_group("timeseries")
        for name, values in record.series.items():
            _unit(series.create_dataset(name, data=values),
                  "tau_c" if name == "t" else UNITS[name], legacy=True)
        errors = h5.create_group("errors")
        for name, values in record.errors.items():
            _unit(errors.create_dataset(name, data=values),
                  UNITS.get(name[:-len("_error")], "L"), legacy=True)
        final = h5.create_group("final")
        _unit(final.create_dataset("positions", data=record.final_positions), "L", legacy=True)
        _unit(final.create_dataset("velocities", data=record.final_velocities), "L/tau_c",
              legacy=True)
        _write_h5md(h5, record)
        if record.is_thermal:
            _write_thermal(h5.create_group("thermal"), record.thermal)

    return hdf5_image(write, libver=LIBVER)


def _thermal_unit(name: str) -> str:
    for suffix in ("_error", "_bias"):
        if name.endswith(suffix):
            name = name[:-len(suffix)]
    return THERMAL_UNITS.get(name, "1")


def _write_thermal(group, summary: dict) -> None:
    """The equilibrium results of a thermal run (docs/thermal.md), each with its unit;
    ``NAME_error``: statistical (blocking), ``NAME_bias``: time step (shadow - main)."""
    group.attrs["averaging"] = ("time average over t >= t_final/2; _error: standard error by "
                                "blocking; _bias: shadow (2 dt) minus main (dt) average, the "
                                "weak time-step error of the first-order main run (value - bias: "
                                "extrapolated to dt = 0)")
    for name, value in summary.items():
        _unit(group.create_dataset(name, data=np.asarray(value)), _thermal_unit(name))


def _json_ready(value):
    value = np.asarray(value)
    return value.item() if value.ndim == 0 else value.tolist()


def _unit(dataset, unit: str, legacy: bool = False):
    """Give ``dataset`` its H5MD ``unit`` attribute (and the format-2 ``units`` one)."""
    dataset.attrs["unit"] = unit  # variable-length: MDAnalysis compares it with str keys
    if legacy:
        dataset.attrs["units"] = unit
    return dataset


def _fixed(text: str) -> np.bytes_:
    """A fixed-length string attribute (H5MD's h5md group; h5py writes variable-length)."""
    return np.bytes_(text.encode())


def bonds(n_fil: int, N: int) -> np.ndarray:
    """``(n_fil (N - 1), 2)`` bead indices of the bonds of ``n_fil`` chains of ``N`` beads."""
    first = (np.arange(n_fil)[:, None] * N + np.arange(N - 1)[None, :]).ravel()
    return np.stack([first, first + 1], axis=1).astype(np.int32)


def _write_h5md(h5, record: RunRecord) -> None:
    """The H5MD 1.1 groups of a run file (module docstring)."""
    import getpass

    config = record.config
    meta = h5.create_group("h5md")
    meta.attrs["version"] = np.array([1, 1], dtype=np.int32)
    try:
        author = getpass.getuser()
    except Exception:  # noqa: BLE001 (no login name in some containers)
        author = "unknown"
    meta.create_group("author").attrs["name"] = _fixed(author)
    creator = meta.create_group("creator")
    creator.attrs["name"] = _fixed("filsed_mpi")
    creator.attrs["version"] = _fixed(code_version())

    steps = np.asarray(record.sample_steps, dtype=np.int64)
    time = h5["timeseries/t"]
    observables = h5.create_group("observables")
    step = None
    for name in h5["timeseries"]:
        if name == "t":
            continue
        group = observables.create_group(name)
        group["value"] = h5["timeseries"][name]
        group["time"] = time
        if step is None:
            step = _unit(group.create_dataset("step", data=steps), "1")
        else:
            group["step"] = step

    if record.trajectory_mode != "none":
        particles = h5.create_group(PARTICLES)
        box = particles.create_group("box")
        box.attrs["dimension"] = np.int32(3)
        edges = getattr(config, "box", None)
        box.attrs["boundary"] = np.array([b"none" if edges is None else b"periodic"] * 3,
                                         dtype="S8" if edges is not None else "S4")
        position = particles.create_group("position")
        frames = record.frames
        _unit(position.create_dataset(
            "value", data=frames, chunks=(min(len(frames), 64) or 1,) + frames.shape[1:],
            compression="gzip", compression_opts=GZIP_LEVEL, shuffle=True), "L")
        if edges is not None:
            # a periodic box: its edges in L at every kept frame (the time-dependent form, the
            # one MDAnalysis' H5MDReader reads); positions stay unwrapped (no jumps)
            edge = box.create_group("edges")
            _unit(edge.create_dataset("value", data=np.tile(np.asarray(edges, dtype=float),
                                                            (len(frames), 1))), "L")
        error = particles.create_group("position_error")
        errors = h5["errors/position_error"]
        if record.trajectory_mode == "every":
            position["step"], position["time"] = step, time
            error["value"] = errors
        else:  # "final": the last sample
            last = slice(len(steps) - len(frames), len(steps))
            _unit(position.create_dataset("step", data=steps[last]), "1")
            _unit(position.create_dataset("time", data=time[last]), "tau_c")
            _unit(error.create_dataset("value", data=errors[last]), "L")
        error["step"], error["time"] = position["step"], position["time"]
        if edges is not None:
            edge["step"], edge["time"] = position["step"], position["time"]
        filament = np.repeat(np.arange(record.n_fil, dtype=np.int32), record.N)
        _unit(particles.create_dataset("filament", data=filament), "1")
        connectivity = h5.create_group("connectivity")
        bond = _unit(connectivity.create_dataset("bonds", data=bonds(record.n_fil, record.N)),
                     "1")
        bond.attrs["particles_group"] = particles.ref

    parameters = h5.create_group("parameters")
    for key, value in config.as_dict().items():
        if value is None:
            dataset = parameters.create_dataset(key, data=h5py.Empty("f8"))
        else:
            dataset = parameters.create_dataset(key, data=value)
        _unit(dataset, PARAMETER_UNITS.get(key, ""))


def read_trajectory(path: str) -> dict:
    """The trajectory of a run file, for movies and figures.

    Returns ``{"time": (frames,) tau_c, "positions": (frames, n_beads, 3) L (laboratory frame),
    "filament": (n_beads,) int (0, 1, ...), "n_filaments": int, "N": beads per filament,
    "scene": str, "parameters": {SimulationConfig field: value}, "position_error": (frames,)
    L, "step": (frames,) int}``. A run written with ``trajectory = "none"`` has no frames
    (shapes ``(0, ...)``); one with ``"final"`` has the last sample only.
    """
    with read_hdf5(path) as h5:
        parameters = {}
        for key, dataset in h5["parameters"].items():
            value = dataset[()]
            if isinstance(value, h5py.Empty):
                value = None
            elif isinstance(value, bytes):
                value = value.decode()
            elif isinstance(value, np.generic):
                value = value.item()
            parameters[key] = value
        N = int(parameters["N"])
        if PARTICLES in h5:
            particles = h5[PARTICLES]
            positions = particles["position/value"][:]
            time = particles["position/time"][:]
            step = particles["position/step"][:]
            error = particles["position_error/value"][:]
            filament = particles["filament"][:].astype(int)
        else:
            beads = h5["final/positions"].shape[0]
            positions, time = np.zeros((0, beads, 3)), np.zeros(0)
            step, error = np.zeros(0, dtype=np.int64), np.zeros(0)
            filament = np.repeat(np.arange(beads // N), N)
        n_fil = int(filament.max()) + 1 if filament.size else 0
        return {"time": time, "positions": positions, "filament": filament,
                "n_filaments": n_fil, "N": N, "scene": str(parameters["scene"]),
                "parameters": parameters, "position_error": error, "step": step}


def read_series(path: str) -> dict:
    """``{name: array}`` of a run file's ``/timeseries`` (``t`` and every observable) and
    ``/errors`` (``NAME_error``)."""
    out = {}
    with read_hdf5(path) as h5:
        for name in h5["timeseries"]:
            out[name] = h5["timeseries"][name][:]
        if "errors" in h5:
            for name in h5["errors"]:
                out[name] = h5["errors"][name][:]
    return out


def read_extras(path) -> dict:
    """The extras a run computed for its readers (``RunRecord.extras``: a cloud's
    ``v_single``, L/tau_c); empty for a file written before extras."""
    with read_hdf5(path) as h5:
        return {key[len("extra_"):]: _scalar(value) for key, value in h5.attrs.items()
                if key.startswith("extra_")}


def read_final_positions(path: str) -> np.ndarray:
    """``/final/positions`` of a run file: the bead positions ``(n_beads, 3)`` at the end, in L."""
    with read_hdf5(path) as h5:
        return h5["final/positions"][:]


def _scalar(value):
    """An HDF5 scalar as Python: text decoded, numpy scalars as Python numbers, None if empty."""
    if isinstance(value, h5py.Empty):
        return None
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value


def read_record(path) -> RunRecord:
    """The ``RunRecord`` a run file was written from (``write_run``): the same config, report,
    series, errors, sample steps, frames, final state, thermal summary and extras (format 3;
    a run file written before this reader has no ``contact_beads``: ``(-1, -1)``)."""
    from ..simulation.config import SimulationConfig

    with read_hdf5(path) as h5:
        names = SimulationConfig.field_names()
        parameters = {key: _scalar(h5["parameters"][key][()]) for key in h5["parameters"]
                      if key in names}
        config = SimulationConfig(**parameters)
        attrs = h5.attrs
        report = RunReport(
            outcome=_scalar(attrs["outcome"]), reason=_scalar(attrs["reason"]),
            t_final=float(attrs["t_final_tau_c"]), steps=int(attrs["steps"]),
            rejected=int(attrs["rejected_steps"]), solves=int(attrs["solves"]),
            wall_time=float(attrs["wall_time_s"]), max_bond_error=float(attrs["max_bond_error"]),
            contact_time=float(attrs["contact_time_tau_c"]),
            contact_beads=tuple(int(x) for x in attrs.get("contact_beads", (-1, -1))),
            **{key: _scalar(attrs[key]) for key in COUNTER_UNITS if key in attrs})
        units = {key[len("unit_"):]: _scalar(value) for key, value in attrs.items()
                 if key.startswith("unit_")}
        extras = {key[len("extra_"):]: _scalar(value) for key, value in attrs.items()
                  if key.startswith("extra_")}
        series = {name: h5["timeseries"][name][:] for name in h5["timeseries"]}
        errors = {name: h5["errors"][name][:] for name in h5["errors"]}
        observables = [name for name in h5["observables"]]
        steps = (h5["observables"][observables[0]]["step"][:] if observables
                 else np.zeros(0, dtype=np.int64))
        positions = h5["final/positions"][:]
        if PARTICLES in h5:
            frames = h5[PARTICLES]["position/value"][:]
        else:
            frames = np.zeros((0,) + positions.shape)
        thermal = {}
        if "thermal" in h5:
            thermal = {name: h5["thermal"][name][()] for name in h5["thermal"]}
        N = int(config.N)
        return RunRecord.make(
            config=config, units=units, report=report, series=series, errors=errors,
            sample_steps=steps, frames=frames, final_positions=positions,
            final_velocities=h5["final/velocities"][:], n_fil=positions.shape[0] // N, N=N,
            error_method=_scalar(attrs["error_method"]), thermal=thermal, extras=extras)


#: A summary lists per-filament values for at most this many filaments; beyond, their
#: statistics (``condensed``); the run file's series keep every filament.
SUMMARY_MAX_FILAMENTS = 10


def condensed(observables: dict, errors: dict, n_fil: int) -> tuple:
    """``(observables, errors)`` of a summary: with more than ``SUMMARY_MAX_FILAMENTS``
    filaments each per-filament value becomes ``{"mean", "std", "min", "max"}`` over the
    filaments and its error the largest of theirs; unchanged otherwise."""
    if n_fil <= SUMMARY_MAX_FILAMENTS:
        return observables, errors

    def per_filament(value):
        return isinstance(value, list) and len(value) == n_fil

    values, uncertainties = {}, {}
    for name, value in observables.items():
        if per_filament(value):
            x = np.asarray(value, dtype=float)
            values[name] = {"mean": float(x.mean()), "std": float(x.std()),
                            "min": float(x.min()), "max": float(x.max())}
        else:
            values[name] = value
    for name, value in errors.items():
        uncertainties[name] = (float(np.max(np.asarray(value, dtype=float)))
                               if per_filament(value) else value)
    return values, uncertainties


def run_summary(record: RunRecord) -> dict:
    """JSON-ready summary of a ``RunRecord``: parameters, final observables, cost and outcome
    (CLI ``--json``, a sweep task's ``tasks/NAME.json``).

    Per-filament values of more than ``SUMMARY_MAX_FILAMENTS`` filaments are condensed to
    their statistics (``condensed``; ``per_filament`` says which form it is)."""
    report = record.report
    n_fil = record.n_fil
    final = record.final_observables()
    observables, errors = condensed(final, record.final_errors(), n_fil)
    summary = {
        "parameters": record.config.as_dict(),
        "observables": observables,
        "errors": errors,
        "error_method": record.error_method,
        "units": {k: UNITS[k] for k in final},
        "t_final": report.t_final,
        "steps": report.steps,
        "rejected_steps": report.rejected,
        "solves": report.solves,
        "wall_time_s": report.wall_time,
        "max_bond_error": report.max_bond_error,
        "outcome": report.outcome,
        "reason": report.reason,
        "contact_time": None if np.isnan(report.contact_time) else report.contact_time,
        **report.counters,  # the cost counters (units: COUNTER_UNITS, count / s)
        "code_version": code_version(),
        **({"thermal": {name: _json_ready(value) for name, value in record.thermal.items()},
            "thermal_units": {name: _thermal_unit(name) for name in record.thermal}}
           if record.is_thermal else {}),
    }
    if n_fil > SUMMARY_MAX_FILAMENTS:
        summary["per_filament"] = (f"statistics over the {n_fil} filaments (mean, std, min, "
                                   f"max; errors: the largest); every filament is in the run "
                                   f"file's /timeseries")
    return summary

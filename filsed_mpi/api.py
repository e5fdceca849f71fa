"""The Python API for notebooks: ``filsed_mpi.simulate(**params)`` (docs/api.md).

``simulate`` runs one ``SimulationConfig`` (its fields are the keyword arguments, times in
``tau_c``, lengths in ``L``) and returns a ``SimulationResult``: the observable series, their
error estimates, the final state, the trajectory, the report, ``write(path)`` (the run file of
``store.runfile``) and ``to_xarray()``. A result wraps the run's frozen ``RunRecord``
(``Simulation.record()``; ``SimulationResult.read(path)`` wraps the one of a run file);
everything it returns is read back from the run file's own bytes, built in memory from that
record, so the API and ``simulate --out`` files cannot disagree.

``observer`` is ``Simulation``'s sampling hook: a callable ``observer(time, positions,
observables)`` called at every sample (time in ``tau_c``, read-only positions ``(n_beads, 3)``
in ``L``, lab frame, the dict of observables just measured).

``mobility_product(positions, forces, *, a, eta, box=None, tol=1e-6)``: the RPY velocities
``M F`` of beads of radius ``a`` in a fluid of viscosity ``eta``, in free space (``box=None``:
the direct or FMM sums, ``model.summation``'s ``auto``) or in a triply periodic box
(``model.hydrodynamics.PeriodicBox``, spectral Ewald to relative tolerance ``tol``).

Also here, for the command line: ``ProgressLine`` (an observer printing a line every few
seconds) and ``kernels_cached()`` (whether numba's on-disk cache holds the kernels), and
``mdanalysis_universe(path)`` for MDAnalysis users (optional dependency).
"""
import glob
import io
import os
import sys
import time as wallclock

import numpy as np

from .simulation.config import SimulationConfig
from .simulation.observables import UNITS
from .simulation.solver import Simulation
from .store.runfile import (read_final_positions, read_record, read_series, read_trajectory,
                            run_file_image, run_summary)
from .store.integrity import read_sealed, write_sealed_run
from .store.initial import with_initial

__all__ = ["simulate", "SimulationResult", "mobility_product", "ProgressLine",
           "kernels_cached", "mdanalysis_universe"]


def simulate(observer=None, **params) -> "SimulationResult":
    """Run one simulation of ``SimulationConfig(**params)``; ``observer`` (a callable or a list
    of them) is called at every sample. Raises ``ConfigError`` on bad parameters."""
    simulation = Simulation(with_initial(SimulationConfig(**params)))
    if observer is not None:
        simulation.observers.extend(observer if isinstance(observer, (list, tuple))
                                    else [observer])
    simulation.run()
    return SimulationResult(simulation.record(), simulation)


def _real_number(value) -> bool:
    """A real (not bool, not complex, not text) scalar."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_))


def _beads(name, value, shape=None):
    raw = np.asarray(value)
    if raw.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be real numbers, not {raw.dtype} values")
    array = raw.astype(float)
    if array.ndim != 2 or array.shape[1] != 3 or (shape is not None and array.shape != shape):
        raise ValueError(f"{name} must have shape (n, 3)"
                         + ("" if shape is None else f" = {shape}") + f", not {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite")
    return np.ascontiguousarray(array)


def mobility_product(positions, forces, *, a, eta, box=None, tol=1e-6) -> np.ndarray:
    """Velocities ``(n, 3)`` of RPY beads of radius ``a`` at ``positions`` ``(n, 3)`` under
    ``forces`` ``(n, 3)`` in a fluid of viscosity ``eta`` (any consistent units; self mobility
    ``1 / (6 pi eta a)``). ``box=None``: free space (direct sum, or the FMM at precision ``tol``
    for many beads where ``fmm3dpy`` imports); ``box=(Lx, Ly, Lz)``: triply periodic, zero mean
    flow, spectral Ewald to relative tolerance ``tol`` (needs ``finufft``). Raises ValueError
    on bad input (one line, naming the argument)."""
    from .model.hydrodynamics import FreeSpace, PeriodicBox
    from .model.mobility import RPY

    positions = _beads("positions", positions)
    forces = _beads("forces", forces, positions.shape)
    for name, value in (("a", a), ("eta", eta)):
        if not (_real_number(value) and np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, not {value!r}")
    if not (_real_number(tol) and 0 < tol < 1):
        raise ValueError(f"tol must lie in (0, 1), not {tol!r}")
    gamma0 = 6 * np.pi * float(eta) * float(a)
    if box is None:
        fluid = FreeSpace(RPY, gamma0, float(a), summation="auto", eps=float(max(tol, 1e-12)))
    else:
        raw = np.asarray(box)
        edges = raw.astype(float) if raw.dtype.kind in "iuf" else np.full(1, np.nan)
        if edges.shape != (3,) or not np.all(np.isfinite(edges)) or edges.min() <= 4 * a:
            raise ValueError(f"box must be three finite edges (Lx, Ly, Lz), each > 4a, "
                             f"not {box!r}")
        fluid = PeriodicBox(gamma0, float(a), tuple(edges), tol=float(tol))
    return fluid.product(positions, forces)


class SimulationResult:
    """What one run gives (units of docs/model.md §3).

    ``config``, ``report`` (``solver.RunReport``: outcome, steps, wall time ...),
    ``summary`` (the ``--json`` object), ``series`` (``{"t": (samples,) tau_c, NAME: (samples,)
    or (samples, n_filaments)}``), ``errors`` (``{NAME_error: ..., "position_error": ...}``),
    ``final`` (``{"positions": (n_beads, 3) L, "velocities": (n_beads, 3) L/tau_c}``),
    ``trajectory`` (``store.runfile.read_trajectory``'s dict), ``record`` (the frozen
    ``simulation.record.RunRecord`` all of this is read from), ``simulation`` (the
    ``Simulation`` itself, to continue or inspect; None for a result read from a file).
    """

    def __init__(self, record, simulation=None):
        self.record = record
        self.simulation = simulation
        self.config = record.config
        self.report = record.report
        self.summary = run_summary(record)
        self.image = run_file_image(record)
        everything = read_series(io.BytesIO(self.image))
        self.series = {k: v for k, v in everything.items() if not k.endswith("_error")}
        self.errors = {k: v for k, v in everything.items() if k.endswith("_error")}
        self.trajectory = read_trajectory(io.BytesIO(self.image))
        self.final = {"positions": read_final_positions(io.BytesIO(self.image)),
                      "velocities": np.array(record.final_velocities)}

    @classmethod
    def read(cls, path) -> "SimulationResult":
        """The result of a run file (``store.runfile.read_record``).

        A path is read only once its seal verifies (``store.integrity.read_sealed``: the
        summary ``NAME.json`` beside ``NAME.h5``; a file of a format before seals is read with
        a warning); a file object is the caller's bytes, read as they are. ``ValueError`` in
        one line naming the file for a damaged file, a file whose seal does not verify and a
        file that is not a run file.
        """
        if hasattr(path, "read"):
            source, name = path, "the file object"
        else:
            data, sealed = read_sealed(path)  # RunFileError, a ValueError, names the file
            source, name = io.BytesIO(data), str(path)
        try:
            record = read_record(source)
        except Exception as error:  # noqa: BLE001 (any content that is not a run file's)
            reason = f"{type(error).__name__}: {error}".splitlines()[0]
            raise ValueError(f"{name}: not a run file ({reason})") from None
        if not hasattr(path, "read") and not sealed:
            import warnings

            warnings.warn(f"{path}: written before run files were sealed: its content is not "
                          f"checked", stacklevel=2)
        return cls(record)

    def __repr__(self):
        return (f"<SimulationResult {self.config.scene} B={self.config.B:g}: "
                f"{self.report.outcome} at t={self.report.t_final:.4g} tau_c, "
                f"{len(self.series['t'])} samples, {len(self.trajectory['time'])} frames>")

    def write(self, path: str) -> str:
        """Write the run file (``store.runfile``, H5MD inside) to ``path`` and its sealed
        summary beside it (``NAME.json``, what ``read`` checks); returns ``path``."""
        write_sealed_run(path, self.image, self.summary)
        return path

    def to_xarray(self):
        """An ``xarray.Dataset`` (optional dependency ``xarray``) with dims ``time``
        (samples), ``filament``, ``bead``, ``xyz``; every variable's unit in its ``units``
        attribute; the parameters and the outcome in the dataset's attributes.

        ``positions`` is ``(time, filament, bead, xyz)`` with ``trajectory = "every"``; with
        ``"final"`` it is ``(frame, filament, bead, xyz)`` with the coordinate ``frame_time``.
        """
        import xarray as xr

        trajectory, n_fil, N = self.trajectory, self.trajectory["n_filaments"], self.trajectory["N"]
        coords = {"time": ("time", self.series["t"], {"units": "tau_c"}),
                  "filament": ("filament", np.arange(n_fil)),
                  "bead": ("bead", np.arange(N)), "xyz": ("xyz", ["x", "y", "z"])}
        variables = {}
        for name, values in {**self.series, **self.errors}.items():
            if name == "t":
                continue
            unit = UNITS.get(name.removesuffix("_error"), "L")
            base = name.removesuffix("_error")
            dims = (THERMAL_DIMS.get(base)
                    or (("time",) if np.ndim(values) == 1 else
                        ("time", "xyz") if base == "centre"  # a cloud's centre
                        else ("time", "filament")))
            variables[name] = (dims, values, {"units": unit})
        frames = trajectory["positions"].reshape(-1, n_fil, N, 3)
        if self.config.trajectory == "every":
            variables["positions"] = (("time", "filament", "bead", "xyz"), frames,
                                      {"units": "L", "frame": "laboratory"})
        elif self.config.trajectory == "final":
            coords["frame_time"] = ("frame", trajectory["time"], {"units": "tau_c"})
            variables["positions"] = (("frame", "filament", "bead", "xyz"), frames,
                                      {"units": "L", "frame": "laboratory"})
        variables["final_positions"] = (("filament", "bead", "xyz"),
                                        self.final["positions"].reshape(n_fil, N, 3),
                                        {"units": "L"})
        attrs = {k: ("none" if v is None else (int(v) if isinstance(v, bool) else v))
                 for k, v in self.config.as_dict().items()}
        attrs.update(outcome=self.report.outcome, reason=self.report.reason,
                     steps=self.report.steps)
        return xr.Dataset(variables, coords=coords, attrs=attrs)


#: Dimensions of the thermal runs' series that are not ``(time,)`` or ``(time, filament)``.
THERMAL_DIMS = {"tangent_correlation_k": ("time", "bond_separation"),
                "com": ("time", "filament", "xyz")}


class ProgressLine:
    """Prints ``t = ... / t_end tau_c (P%), N steps (R rejected), products per solve, ETA`` to
    ``stream`` at most every ``every`` seconds (wall clock).

    Call it as a sample observer (``simulation.observers``) and register ``after_step`` as a
    step observer (``simulation.step_observers``): then a line comes after the first macro
    step, and at most every ``every`` seconds of steps, whether or not the step reached a
    sample (a short run of a large cloud has seconds between samples). The line carries the
    cost counters (``RunReport``): mobility products per step solve and the last solve's
    GMRES iterations on the Krylov path, which say when a step is expensive and why."""

    def __init__(self, simulation, stream=None, every: float = 3.0):
        self.simulation = simulation
        self.stream = sys.stderr if stream is None else stream
        self.every = every
        self._start = wallclock.perf_counter()
        self._last = self._start
        self._stepped = False
        self._first = None  # (wall, simulated time) after the first macro step
        self.lines = 0

    def __call__(self, time, positions, observables) -> None:
        self._maybe_print()

    def after_step(self, simulation=None) -> None:
        """A macro step was tried (accepted or not): a line after the first, then every
        ``every`` seconds."""
        first = not self._stepped
        self._stepped = True
        self._maybe_print(force=first)

    def _maybe_print(self, force: bool = False) -> None:
        now = wallclock.perf_counter()
        if not force and now - self._last < self.every:
            return
        self._last = now
        simulation = self.simulation
        time, t_end = simulation.time, simulation.config.t_end
        elapsed = now - self._start
        # the rate since the first macro step: compilation, placement and the first step's
        # size search are not what the rest of the run costs
        if self._first is None and self._stepped:
            self._first = (now, time)
        eta = "after a few steps"
        if self._first is not None and time > self._first[1] and now > self._first[0]:
            rate = (time - self._first[1]) / (now - self._first[0])
            eta = f"{(t_end - time) / rate:.0f} s"
        report = simulation.report
        cost = ""
        if report.mobility_products and report.solves:
            info = getattr(simulation.integrator, "krylov_info", None)
            cost = (f", {report.mobility_products / max(report.solves, 1):.2g} products per "
                    f"solve" + (f" (last: {info['iterations']} GMRES iterations)"
                                if info else ""))
        print(f"t = {time:.4g} / {t_end:g} tau_c ({100 * time / t_end:.0f}%), "
              f"{simulation.integrator.iteration} steps ({report.rejected} rejected){cost}, "
              f"{elapsed:.0f} s, ETA {eta}", file=self.stream, flush=True)
        self.lines += 1


def _cache_folder(model: str) -> str:
    """Where numba keeps the index files of ``model``'s kernels: ``__pycache__`` beside them,
    or, with ``NUMBA_CACHE_DIR``, the folder's absolute path under it (numba's
    ``_UserProvidedCacheLocator``)."""
    root = os.environ.get("NUMBA_CACHE_DIR")
    if root:
        return os.path.join(root, os.path.abspath(model).lstrip(os.sep))
    return os.path.join(model, "__pycache__")


def kernels_cached(model=None, kernels=None) -> bool:
    """Whether numba's on-disk cache holds the package's kernels: every ``model/*.py`` with
    ``cache=True`` kernels has index files (``MODULE.*.nbi``) newer than itself, in
    ``__pycache__`` or under ``NUMBA_CACHE_DIR`` (``_cache_folder``). ``kernels``: names
    ``MODULE.FUNCTION`` whose own index files must be there too (``CLOUD_KERNELS``). A guess
    that costs a few ``stat`` calls. ``model``: the kernels' folder (tests)."""
    if model is None:
        model = os.path.join(os.path.dirname(os.path.abspath(__file__)), "model")
    folder = _cache_folder(model)
    for source in glob.glob(os.path.join(model, "*.py")):
        name = os.path.basename(source)[:-3]
        if name == "__init__":
            continue
        with open(source) as handle:
            if "cache=True" not in handle.read():
                continue
        index = glob.glob(os.path.join(folder, f"{name}.*.nbi"))
        if not index or max(os.path.getmtime(p) for p in index) < os.path.getmtime(source):
            return False
    for kernel in kernels or ():
        if not glob.glob(os.path.join(folder, f"{kernel}-*.nbi")):
            return False
    return True


#: The kernels a cloud on the Krylov path compiles beyond a pair scene's, the slowest first
#: (measured on a cold cache, 100 filaments of 30 beads, on the 2 shared cores: 83 s in all
#: at load 2, 146 s at load 7, these six about 70% of it; docs/clouds.md "A fresh checkout").
CLOUD_KERNELS = ("krylov.filament_parts", "krylov._factorise", "contacts.steric_force_cells",
                 "summation.direct_product", "contacts.closest_pair_cells",
                 "mobility.self_mobility_blocks")
#: What a cold cache costs, seconds (the range measured on the 2 shared cores, above; the
#: Brownian kernels 176 s under load 6, docs/thermal.md; ``make install`` compiles those too).
COMPILE_SECONDS = {"cloud": "80-150", "thermal": "60-180", "other": "30-60"}
#: ``simulate`` prints the compile notice only when, besides ``kernels_cached`` guessing a
#: cold cache (file times, which a checkout or a merge also moves), no step has come after
#: this many seconds.
NOTICE_AFTER_S = 5.0


def compile_notice(config) -> str:
    """The line to print before a run whose kernels numba has not compiled yet ("" when they
    are cached): what is compiled and about how long it takes."""
    from .simulation.integrators import choose_solver

    n_beads = int(config.N) * (int(config.filaments or 1) if config.scene == "cloud" else 2)
    krylov = (config.integrator == "implicit" and config.scene == "cloud"
              and choose_solver(config.solver, n_beads, int(config.filaments or 1)) == "krylov")
    if kernels_cached(kernels=CLOUD_KERNELS if krylov else None):
        return ""
    kind = "cloud" if krylov else "thermal" if config.kT else "other"
    seconds = COMPILE_SECONDS[kind]
    what = {"cloud": "the cloud kernels (Krylov step, cell lists)",
            "thermal": "the Brownian kernels", "other": "the numba kernels"}[kind]
    return (f"compiling {what} once, about {seconds} s on 2 cores (numba caches them for "
            f"later runs)")


def start_line(simulation, seconds: float) -> str:
    """What was built before the first step: the beads (a cloud's placement), the solver, and
    how long it took."""
    config, system = simulation.config, simulation.system
    integrator = simulation.integrator
    solver = getattr(integrator, "solver", integrator.name)
    beads = f"{system.n_fil} filaments of {system.N} beads"
    if config.scene == "cloud" and config.radius is not None:
        beads += f" placed in radius {config.radius:g} L"
    step = (f"fixed dt {config.time_step:g} tau_c" if not simulation.control.adaptive
            else f"adaptive, rtol {config.tolerance:g}")
    return (f"{config.scene}: {beads} ({system.n_fil * system.N} beads), {integrator.name} "
            f"{solver} solver, {step}; built in {seconds:.1f} s, first sample (velocity "
            f"solves) and steps follow")


def mdanalysis_universe(path: str):
    """An ``MDAnalysis.Universe`` of a run file (optional dependency ``MDAnalysis``): one atom
    per bead, one residue per filament, the bonds, every frame of the H5MD trajectory in the
    file's reduced units (``L``, ``tau_c``; no conversion).

    MDAnalysis's ``H5MDReader`` refuses units it does not know (``L``, ``tau_c``) even with
    ``convert_units=False``; the reader used here is a subclass that knows them. The run
    file's seal is checked first (``store.integrity.read_sealed``: a one-line ``ValueError``
    for a damaged file).
    """
    import MDAnalysis

    data = read_sealed(path)[0]
    info = read_trajectory(io.BytesIO(data))
    n_beads = len(info["filament"])
    universe = MDAnalysis.Universe.empty(n_beads, n_residues=info["n_filaments"],
                                         atom_resindex=info["filament"], trajectory=False)
    import h5py

    with h5py.File(io.BytesIO(data), "r") as h5:  # the bytes checked, not the name again
        universe.add_TopologyAttr("bonds", [tuple(b) for b in h5["connectivity/bonds"][:]])
    universe.load_new(path, format=reduced_units_h5md_reader(), convert_units=False)
    return universe


def reduced_units_h5md_reader():
    """MDAnalysis's ``H5MDReader`` with the reduced units of run files added to its unit table
    (a subclass: the registry of formats is left alone)."""
    from MDAnalysis.coordinates.H5MD import H5MDReader

    class ReducedUnitsH5MDReader(H5MDReader):
        _unit_translation = {kind: dict(table)
                             for kind, table in H5MDReader._unit_translation.items()}
        _unit_translation["length"]["L"] = "L"
        _unit_translation["time"]["tau_c"] = "tau_c"
        _unit_translation["velocity"]["L/tau_c"] = "L/tau_c"

    return ReducedUnitsH5MDReader

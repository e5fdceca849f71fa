"""The run record: everything one run gives, frozen, for everything that reads a run.

``Simulation.record()`` builds a ``RunRecord`` once, after ``run()``: the config, the derived
units, the report, the observable series and their error estimates, the step count of every
sample, the kept frames of the trajectory, the final positions and velocities (the one final
velocity solve of the run, a Krylov solve for a cloud), the thermal summary of a thermal run,
and extras a reader compares with (``extras["v_single"]``: for a cloud, the settling speed of
one isolated straight filament of the same ``N``, ``B`` and mobility, L/tau_c).

Readers never see a live ``Simulation``: ``store.runfile`` writes a record (``write_run``,
``run_file_image``, ``run_summary``) and reads it back (``read_record``), ``api.SimulationResult``
wraps one, ``analysis`` reads what the run file holds. Units: lengths in ``L``, times in
``tau_c``, velocities in ``L/tau_c`` (docs/model.md §3).
"""
import dataclasses
import functools
from dataclasses import asdict, dataclass

import numpy as np

from .config import SimulationConfig
from .integrators.base import overdamped_velocity
from .counters import COUNTER_UNITS, SolveCounters


def derived_units(system) -> dict:
    """The derived constants a reader needs to convert back to simulation units."""
    return {"tau_c": system.tau_c, "F_e": system.total_force, "kappa": system.kappa,
            "b": system.b, "a": system.a, "eta": system.eta, "xi_perp": system.xi_perp,
            "bead_mass": system.mass, "velocity_unit": system.velocity_unit}


def error_method(order: int, denominator: float) -> str:
    """How the error estimates were made (the run file's ``error_method``)."""
    return (f"Richardson against a shadow run at twice the step, scheme order "
            f"{order}: error = |main - shadow| / {denominator:g}")


@functools.lru_cache(maxsize=None)
def isolated_speed(N, B, mobility, L=1.0, gamma0=5.0, vertical=False):
    """Settling speed of one straight horizontal (or ``vertical``) filament in an unbounded
    fluid, L/tau_c (exact, instantaneous): what a cloud's or a suspension's speed is compared
    with (docs/clouds.md, docs/suspensions.md)."""
    config = SimulationConfig(scene="cloud", filaments=1, radius=1e-3, N=int(N), B=float(B),
                              mobility=mobility, L=float(L), gamma0=float(gamma0))
    system, _, positions = config.validate().build()
    if vertical:  # along z instead of in the horizontal plane
        positions = np.zeros_like(positions)
        positions[:, 2] = np.linspace(-0.5, 0.5, int(N)) * float(L)
    return float(-overdamped_velocity(system, positions)[:, 2].mean() / system.velocity_unit)


def cloud_extras(config) -> dict:
    """``{"v_single": ...}`` for a cloud or a suspension (``isolated_speed`` of its N, B,
    mobility, L, gamma0: one horizontal filament in an unbounded fluid), and ``v_vertical``
    (the same filament vertical) for a suspension; empty for any other scene."""
    if config.scene not in ("cloud", "suspension"):
        return {}
    key = (int(config.N), float(config.B), config.mobility, float(config.L),
           float(config.gamma0))
    extras = {"v_single": isolated_speed(*key)}
    if config.scene == "suspension":  # and one falling vertically (docs/suspensions.md)
        extras["v_vertical"] = isolated_speed(*key, vertical=True)
    return extras


@dataclass
class RunReport(SolveCounters):
    """How a run ended and what it cost. Times in ``tau_c``, wall time in seconds.

    ``steps`` counts accepted steps of the main integrator, ``rejected`` the macro steps that
    were retried, ``solves`` all integrator steps including the shadow's and rejected ones.

    The cost counters (the fields of ``counters.SolveCounters``, units
    ``COUNTER_UNITS``): ``mobility_products``, ``product_seconds``, ``gmres_iterations``,
    ``preconditioner_seconds``, ``contact_seconds``, ``mobility_matrices``, summed over every
    solve of main and shadow (rejected steps and the samples' velocities included). The
    implicit scheme's strategies count into the report itself (``Simulation``), so a
    checkpoint carries them and a continued run goes on counting. The dense path and the
    explicit, inertial and Brownian schemes make no products (0; the dense implicit path
    counts its dense mobilities in ``mobility_matrices``).
    """

    outcome: str = "running"
    reason: str = ""
    t_final: float = 0.0
    steps: int = 0
    rejected: int = 0
    solves: int = 0
    wall_time: float = 0.0
    max_bond_error: float = 0.0
    contact_time: float = float("nan")
    contact_beads: tuple = (-1, -1)

    @property
    def counters(self) -> dict:
        """The cost counters (``COUNTER_UNITS``) as a dict."""
        return {name: getattr(self, name) for name in COUNTER_UNITS}

    def as_dict(self) -> dict:
        return asdict(self)

    def state(self) -> dict:
        """``report_NAME`` entries of ``Simulation.state()`` (the bead pair as an array)."""
        return {f"report_{key}": (np.asarray(value) if key == "contact_beads" else value)
                for key, value in self.as_dict().items()}

    def load_state(self, state: dict) -> None:
        """Restore what ``state()`` gave, its keys without the ``report_`` prefix."""
        for key, value in state.items():
            if key == "contact_beads":
                value = tuple(int(x) for x in np.asarray(value))
            elif key in ("outcome", "reason"):
                value = value.decode() if isinstance(value, bytes) else str(value)
            elif key in ("steps", "rejected", "solves", "mobility_products",
                         "gmres_iterations", "mobility_matrices"):
                value = int(value)
            else:
                value = float(value)
            setattr(self, key, value)


def _frozen(array, dtype=None) -> np.ndarray:
    out = np.array(array, dtype=dtype)
    out.flags.writeable = False
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class RunRecord:
    """One run's results (module docstring). Arrays are read-only.

    ``series``: ``{"t": (samples,) tau_c, NAME: (samples,) or (samples, n_fil)}``;
    ``errors``: ``{NAME_error: same shape, "position_error": (samples,) L}``;
    ``sample_steps``: ``(samples,)`` accepted main steps at each sample; ``frames``:
    ``(frames, n_beads, 3)`` in L of the samples ``config.trajectory`` keeps;
    ``final_positions`` ``(n_beads, 3)`` L (laboratory frame), ``final_velocities`` L/tau_c;
    ``thermal``: ``observables.thermal_summary`` of a thermal run, else empty.
    """

    config: SimulationConfig
    units: dict
    report: RunReport  # a copy
    series: dict
    errors: dict
    sample_steps: np.ndarray
    frames: np.ndarray
    final_positions: np.ndarray
    final_velocities: np.ndarray
    n_fil: int
    N: int
    error_method: str
    thermal: dict = dataclasses.field(default_factory=dict)
    extras: dict = dataclasses.field(default_factory=dict)

    @classmethod
    def make(cls, **fields) -> "RunRecord":
        """A record with its arrays copied and frozen."""
        fields["series"] = {k: _frozen(v) for k, v in fields["series"].items()}
        fields["errors"] = {k: _frozen(v) for k, v in fields["errors"].items()}
        fields["sample_steps"] = _frozen(fields["sample_steps"], np.int64)
        for name in ("frames", "final_positions", "final_velocities"):
            fields[name] = _frozen(fields[name], float)
        fields["report"] = dataclasses.replace(fields["report"])
        return cls(**fields)

    @property
    def trajectory_mode(self) -> str:
        return self.config.trajectory

    @property
    def is_thermal(self) -> bool:
        return bool(self.thermal)

    def final_observables(self) -> dict:
        """The last sample of every observable (per-filament values as lists)."""
        return {name: np.asarray(values[-1]).tolist() for name, values in self.series.items()
                if name != "t"}

    def final_errors(self) -> dict:
        """The error estimate at the last output (and ``position_error``), like the values."""
        return {name: np.asarray(values[-1]).tolist() for name, values in self.errors.items()}

    def equals(self, other: "RunRecord") -> bool:
        """Same config, report, numbers (bitwise) and extras."""
        def same(a, b):
            if isinstance(a, dict):
                return (isinstance(b, dict) and a.keys() == b.keys()
                        and all(same(a[k], b[k]) for k in a))
            a, b = np.asarray(a), np.asarray(b)
            return a.shape == b.shape and a.dtype.kind == b.dtype.kind and bool(
                np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))
        return (self.config == other.config
                and same(self.report.as_dict(), other.report.as_dict())
                and self.n_fil == other.n_fil and self.N == other.N
                and self.error_method == other.error_method
                and same(self.units, other.units) and same(self.series, other.series)
                and same(self.errors, other.errors)
                and same(self.sample_steps, other.sample_steps)
                and same(self.frames, other.frames)
                and same(self.final_positions, other.final_positions)
                and same(self.final_velocities, other.final_velocities)
                and same(self.thermal, other.thermal) and same(self.extras, other.extras))

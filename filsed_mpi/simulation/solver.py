"""The time loop of one simulation: step, estimate the error, detect contact, sample, stop.

``Simulation`` follows Dedalus' ``InitialValueSolver``: ``step(dt)`` lives in the integrator,
``proceed`` is false once the simulated time, the wall time or the iteration budget is used,
and ``run()`` drives both. Output stays outside the loop (``results.write_run``).

Error estimate (every run): global Richardson extrapolation against a *shadow* trajectory.
The solver advances in macro steps of size ``H``: the main integrator takes two steps of
``H/2``, the shadow (an independent copy of the same scheme) one step of ``H`` over the same
interval. On the common grid the main solution's global error is, to leading order,
``(main - shadow) / (2^p - 1)`` for a scheme of order ``p`` (2 for BDF2, 1 for BDF1 and for
the inertial scheme). It is reported for every observable at every output time
(``NAME_error``) and for the bead positions (``position_error``). The shadow costs half the
main run again. ``tests/test_errors.py`` shows the estimate tracks the true error.

Step control (implicit scheme without a fixed ``dt``): each macro step's local error is the
largest Milne estimate of its two main steps (``integrators.implicit``), measured against the
share ``rtol L max(H / t_end, MIN_BUDGET_SHARE) / ACCUMULATION`` of the run's budget (error
per unit step, so the local errors summed over the run stay near ``rtol L / ACCUMULATION``); a
step is accepted when it is within that, otherwise retried smaller. Steps are
also retried (four times smaller) when a solve fails, and, to time a contact, when beads
overlap: the contact is located to ``contact_resolution`` before the run ends as ``collide``.
Below ``min_step`` the run stops as ``failed``, keeping its last good state.

Fixed steps: every output interval is split into equal macro steps of at most ``2 dt``, so the
main scheme takes steps of at most ``dt`` and lands exactly on output times.

Outcomes (``RunReport.outcome``): ``completed`` (reached ``t_end``), ``collide`` (first contact
of non-bonded beads, MODEL.md 2, with its time), ``failed`` (numerical failure, with the reason;
the last good state is kept), ``stopped`` (wall-time or iteration budget reached first).
"""
import logging
import math
import time as wallclock
from dataclasses import asdict, dataclass

import numpy as np

from .integrators import IntegrationFailure, build_integrator
from ..model.contacts import closest_nonbonded_pair
from .observables import ObservableSeries
from .config import SimulationConfig

logger = logging.getLogger(__name__)

OUTCOMES = ("completed", "collide", "failed", "stopped")


@dataclass
class RunReport:
    """How a run ended and what it cost. Times in ``tau_c``, wall time in seconds.

    ``steps`` counts accepted steps of the main integrator, ``rejected`` the macro steps that
    were retried, ``solves`` all integrator steps including the shadow's and rejected ones.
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

    def as_dict(self) -> dict:
        return asdict(self)


class Simulation:
    """One simulation of a ``SimulationConfig``.

    Parameters
    ----------
    config : SimulationConfig
        Validated here; ``ConfigError`` on bad input before any work.
    stop_wall_time : float, optional
        Wall-clock budget in seconds of each ``run()`` call (lets a batch job checkpoint).
    stop_iteration : int, optional
        Budget of accepted main steps.
    """

    #: Smallest macro step, in tau_c, before a run is declared failed. Smooth dynamics never
    #: comes near it; a finite-time singularity (diverging tensions) reaches it in ~100 steps.
    min_step = 1e-9
    #: Contacts are timed to this, in tau_c (adaptive steps).
    contact_resolution = 1e-6
    #: First macro step of an adaptive run, in tau_c; it grows at most 2x per step.
    initial_step = 1e-5
    #: Ratio of global relative errors of A and v to the summed local error budget, measured
    #: on scenes single, II and III (0.25 to 1.5 x rtol with this factor; tests/test_errors.py).
    ACCUMULATION = 4.0
    #: Every step may spend at least this share of the budget. Without it a fast initial
    #: relaxation (the straight start bending) gets a vanishing share and takes hundreds of
    #: tiny steps, though its errors decay with it; the overspend is bounded by the few steps
    #: that are shorter than this share of the run.
    MIN_BUDGET_SHARE = 1.0 / 64.0

    def __init__(self, config: SimulationConfig, stop_wall_time=None, stop_iteration=None):
        self.config = config.validate()
        self.system, self.scene, initial = config.build()
        self.integrator = build_integrator(config, self.system, initial)
        self.shadow = build_integrator(config, self.system, initial)
        self.estimate_errors = config.error_estimate
        self.order = getattr(self.integrator, "order", 1)
        self.series = ObservableSeries(self.scene, self.system)
        self.shadow_series = ObservableSeries(self.scene, self.system)
        self.position_errors = []
        self.stop_sim_time = self.system.from_tau_c(config.t_end)
        self.stop_wall_time = stop_wall_time
        self.stop_iteration = stop_iteration
        self.report = RunReport()
        self._stop_requested = False
        self._wall_start = None
        self._next_output = 0.0
        self._macro_step = self.system.from_tau_c(
            min(self.initial_step, config.sampling_interval) if config.adaptive
            else 2.0 * config.time_step)
        self._last_macro_step = self._macro_step

    # ------------------------------------------------------------------ state of the loop
    @property
    def time(self) -> float:
        """Simulated time in ``tau_c``."""
        return self.system.to_tau_c(self.integrator.time)

    @property
    def finished(self) -> bool:
        return self.report.outcome in ("completed", "collide", "failed")

    def request_stop(self) -> None:
        """Stop after the current step (safe from a signal handler); ``run()`` then returns
        ``stopped`` and every later ``run()`` returns at once."""
        self._stop_requested = True

    @property
    def stop_requested(self) -> bool:
        return self._stop_requested

    @property
    def proceed(self) -> bool:
        if self.finished or self._stop_requested:
            return False
        if self.integrator.time >= self.stop_sim_time * (1 - 1e-12):
            return False
        if self.stop_iteration is not None and self.integrator.iteration >= self.stop_iteration:
            return False
        if (self.stop_wall_time is not None and self._wall_start is not None
                and wallclock.perf_counter() - self._wall_start >= self.stop_wall_time):
            return False
        return True

    @property
    def error_denominator(self) -> float:
        """``2^p - 1``: Richardson's factor for a scheme of order ``p``."""
        return 2.0**self.order - 1.0

    # ------------------------------------------------------------------ pieces of a step
    def _sample(self) -> None:
        main, shadow = self.integrator, self.shadow
        self.series.sample(self.time, main.positions, main.velocities())
        if not self.estimate_errors:
            self.position_errors.append(float("nan"))
            return
        self.shadow_series.sample(self.time, shadow.positions, shadow.velocities())
        difference = main.absolute_positions - shadow.absolute_positions
        self.position_errors.append(
            float(np.sqrt((difference**2).sum(axis=1)).max()) / self.error_denominator
            / self.system.L)

    def _overlap(self, integrator):
        m = self.system
        distance, i, j = closest_nonbonded_pair(integrator.positions, m.n_fil, m.N)
        return (distance < 2.0 * m.a), (int(i), int(j))

    def _check_repulsion(self, integrator) -> None:
        """With steric repulsion, beads may touch but not pass through each other."""
        m = self.system
        distance, i, j = closest_nonbonded_pair(integrator.positions, m.n_fil, m.N)
        if distance < m.a:  # deeper than half a bead: the repulsion is too weak for the step
            raise IntegrationFailure(f"beads {i} and {j} overlap by more than a radius "
                                     f"({distance / m.a:.3g} a apart) despite the repulsion")

    def _macro_length(self, t_target: float) -> float:
        """The next macro step toward ``t_target`` (sim units), landing on it exactly."""
        remaining = t_target - self.integrator.time
        if not self.config.adaptive:
            # equal macro steps of at most 2 dt through the rest of the output interval
            longest = 2.0 * self.system.from_tau_c(self.config.time_step)
            count = max(1, math.ceil(remaining / longest - 1e-9))
            return remaining / count
        step = min(self._macro_step, 2.0 * self._last_macro_step)
        if remaining <= step * (1 + 1e-9):
            return remaining
        if remaining < 2.0 * step:
            return 0.5 * remaining
        return step

    def _try_macro_step(self, H: float):
        """Advance main (two steps of H/2) and shadow (one of H). Returns (accepted, error).

        On rejection both are restored to where they were. ``error`` is the local error
        relative to the tolerance (adaptive runs) or ``nan``.
        """
        main, shadow = self.integrator, self.shadow
        saved_main, saved_shadow = main.state(), shadow.state()
        adaptive = self.config.adaptive
        # error per unit step: local errors that add up over the run stay within a share of
        # rtol * L (ACCUMULATION: measured, global errors of A and v run ~4x that budget)
        share = max(H / self.stop_sim_time, self.MIN_BUDGET_SHARE)
        tolerance = self.config.tolerance * self.system.L * share / self.ACCUMULATION
        # floor: the Milne estimate cannot resolve below the bond projection's round-off noise
        tolerance = max(tolerance, 1e-11 * self.system.L)

        def restore():
            main.load_state(saved_main)
            shadow.load_state(saved_shadow)

        local_errors = []
        stop_at_contact = self.config.contact == "stop"
        try:
            for _ in range(2):
                main.step(0.5 * H)
                self.report.solves += 1
                local_errors.append(getattr(main, "local_error", float("nan")))
                touching, beads = self._overlap(main)
                if touching and not stop_at_contact:
                    touching = False
                    self._check_repulsion(main)
                if touching:
                    break
            if not touching and self.estimate_errors:
                shadow.step(H)
                self.report.solves += 1
        except IntegrationFailure as failure:
            restore()
            if not adaptive or H / 4 < self.system.from_tau_c(self.min_step):
                raise
            logger.info("retrying t = %.6g tau_c with a 4x smaller step: %s", self.time, failure)
            self._macro_step = H / 4
            self.report.rejected += 1
            return False, float("inf")

        if touching:
            if adaptive and H > self.system.from_tau_c(self.contact_resolution):
                restore()
                self._macro_step = H / 2
                self.report.rejected += 1
                return False, float("nan")
            self.report.outcome = "collide"
            self.report.contact_time = self.time
            self.report.contact_beads = beads
            self.report.reason = (f"beads {beads[0]} and {beads[1]} closer than 2a "
                                  f"at t = {self.time:.6g} tau_c")
            try:  # bring the shadow to the contact time too, for the last error estimate
                if self.estimate_errors:
                    shadow.step(main.time - saved_shadow["time"])
                    self.report.solves += 1
            except IntegrationFailure:
                shadow.load_state(saved_shadow)
            return True, float("nan")

        if not adaptive:
            return True, float("nan")
        estimates = [e for e in local_errors if not math.isnan(e)]
        if estimates:
            error = max(estimates) / tolerance
            exponent = 1.0 / (self.order + 1)
        else:
            # no history yet (first macro step): the shadow's own one-step error bounds it
            difference = main.positions - shadow.positions
            error = float(np.sqrt((difference**2).sum(axis=1)).max()) / tolerance
            exponent = 0.5
        factor = 0.9 * (1.0 / max(error, 1e-10)) ** exponent
        if error > 1.0:
            restore()
            self._macro_step = H * min(0.9, max(0.1, factor))
            self.report.rejected += 1
            if self._macro_step < self.system.from_tau_c(self.min_step):
                diagnosis = main.diagnose() if hasattr(main, "diagnose") else ""
                raise IntegrationFailure(
                    f"step size collapsed below {self.min_step:g} tau_c at t = "
                    f"{self.time:.6g} tau_c (local error {error:.3g} x tolerance); {diagnosis}")
            return False, error
        self._macro_step = H * min(2.0, max(0.2, factor))
        return True, error

    # ------------------------------------------------------------------ the loop
    def run(self) -> RunReport:
        """Integrate until ``proceed`` is false; returns (and keeps) the ``RunReport``."""
        integrator = self.integrator
        interval = self.system.from_tau_c(self.config.sampling_interval)
        if self.report.outcome == "stopped":  # continuing: the budget note no longer applies
            self.report.outcome, self.report.reason = "running", ""
        self._wall_start = wallclock.perf_counter()
        wall_before = self.report.wall_time
        try:
            if not self.series.times:
                self._sample()
                self._next_output = interval
            while self.proceed:
                target = min(self._next_output, self.stop_sim_time)
                H = self._macro_length(target)
                accepted, _ = self._try_macro_step(H)
                if not accepted:
                    continue
                self._last_macro_step = H
                if abs(integrator.time - target) <= 1e-9 * H:
                    integrator.time = self.shadow.time = target  # land exactly on outputs
                if self.report.outcome == "collide":
                    self._sample()
                    break
                if integrator.time >= self._next_output * (1 - 1e-12):
                    self._sample()
                    self._next_output += interval
        except IntegrationFailure as failure:
            self.report.outcome = "failed"
            self.report.reason = str(failure)
            logger.warning("run failed at t = %.6g tau_c: %s", self.time, failure)
        if not self.finished:
            if integrator.time >= self.stop_sim_time * (1 - 1e-12):
                self.report.outcome = "completed"
            else:
                self.report.outcome = "stopped"
                self.report.reason = ("stop requested" if self._stop_requested
                                      else "wall-time or iteration budget reached")
        if self.report.outcome == "failed" and self.series.times[-1] < self.time:
            self._sample()  # the last good state of a failed run is part of its result
        # (a "stopped" run adds no sample: continuing it must give the uninterrupted series)
        self.report.t_final = self.time
        self.report.steps = integrator.iteration
        self.report.wall_time = wall_before + wallclock.perf_counter() - self._wall_start
        self.report.max_bond_error = max(integrator.max_bond_error, self.shadow.max_bond_error)
        return self.report

    # ------------------------------------------------------------------ results
    def errors(self) -> dict:
        """Richardson error estimate of every observable at every output, ``NAME_error``."""
        main, shadow = self.series.arrays(), self.shadow_series.arrays()
        if not self.estimate_errors:
            shadow = {name: np.full_like(values, np.nan, dtype=float)
                      for name, values in main.items()}
        out = {f"{name}_error": np.abs(values - shadow[name]) / self.error_denominator
               for name, values in main.items() if name != "t"}
        out["position_error"] = np.array(self.position_errors)
        return out

    def final_observables(self) -> dict:
        """The last sample of every observable (per-filament values as lists)."""
        arrays = self.series.arrays()
        return {name: np.asarray(values[-1]).tolist() for name, values in arrays.items()
                if name != "t"}

    def final_errors(self) -> dict:
        """The error estimate at the last output (and ``position_error``), like the values."""
        return {name: np.asarray(values[-1]).tolist() for name, values in self.errors().items()}

    def state(self) -> dict:
        """Everything needed to continue this run bit for bit, as a flat dict.

        Keys are ``"integrator/NAME"``, ``"shadow/NAME"``, ``"series/NAME"``,
        ``"shadow_series/NAME"`` and ``"solver/NAME"``; values are numpy arrays or scalars
        (numbers, strings, bools), ready for any file format.
        """
        out = {f"integrator/{k}": v for k, v in self.integrator.state().items()}
        out.update({f"shadow/{k}": v for k, v in self.shadow.state().items()})
        out.update({f"series/{k}": v for k, v in self.series.arrays().items()})
        out.update({f"shadow_series/{k}": v for k, v in self.shadow_series.arrays().items()})
        out["solver/position_errors"] = np.array(self.position_errors)
        out["solver/next_output"] = self._next_output
        out["solver/macro_step"] = self._macro_step
        out["solver/last_macro_step"] = self._last_macro_step
        for key, value in self.report.as_dict().items():
            out[f"solver/report_{key}"] = (np.asarray(value) if key == "contact_beads"
                                           else value)
        return out

    def load_state(self, state: dict) -> None:
        """Restore what ``state()`` returned (the config must be the same)."""
        def section(prefix):
            return {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}

        self.integrator.load_state(section("integrator/"))
        self.shadow.load_state(section("shadow/"))
        self.series.load(section("series/"))
        self.shadow_series.load(section("shadow_series/"))
        self.position_errors = [float(x) for x in np.asarray(state["solver/position_errors"])]
        self._next_output = float(state["solver/next_output"])
        self._macro_step = float(state["solver/macro_step"])
        self._last_macro_step = float(state["solver/last_macro_step"])
        for key, value in section("solver/report_").items():
            if key == "contact_beads":
                value = tuple(int(x) for x in np.asarray(value))
            elif key in ("outcome", "reason"):
                value = value.decode() if isinstance(value, bytes) else str(value)
            elif key in ("steps", "rejected", "solves"):
                value = int(value)
            else:
                value = float(value)
            setattr(self.report, key, value)

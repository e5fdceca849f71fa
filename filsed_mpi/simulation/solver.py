"""The time loop of one simulation: step, estimate the error, detect contact, sample, stop.

``Simulation`` follows Dedalus' ``InitialValueSolver``: ``step(dt)`` lives in the integrator,
``proceed`` is false once the simulated time, the wall time or the iteration budget is used,
or a stop was requested (``request_stop``), and ``run()`` drives both. The loop advances in
macro steps; how long they are, whether one is accepted (``stepping.StepController``), the
error estimate (``stepping.RichardsonShadow``) and the contact checks are its collaborators in
``stepping``. What a run gives is handed out once, frozen: ``record()`` returns a
``record.RunRecord`` (series, errors, final state and velocities, the thermal summary, extras),
and every reader (the run file, ``api.SimulationResult``, the CLI) reads that, never the live
loop; output stays outside the loop (``store.runfile.write_run(path, record)``).

Outcomes (``RunReport.outcome``): ``completed`` (reached ``t_end``), ``collide`` (first contact
of non-bonded beads, docs/model.md §2, with its time), ``failed`` (numerical failure, with the
reason; the last good state is kept), ``inaccurate`` (reached ``t_end``, but the error estimate
of A or v is over ``INACCURATE_FACTOR`` x rtol), ``stopped`` (wall-time or iteration budget reached, or a
stop requested, first).
"""
import logging
import os
import time as wallclock
import traceback

import numpy as np

from .config import SimulationConfig
from .integrators import IntegrationFailure, build_integrator
from .observables import ObservableSeries
from .record import RunReport  # noqa: F401 (solver.RunReport: its historical home)
from .trajectory import Trajectory
from .stepping import (RichardsonShadow, StepController, check_repulsion, first_contact,
                       section)

logger = logging.getLogger(__name__)

OUTCOMES = ("completed", "collide", "failed", "inaccurate", "stopped")
#: Exceptions of a step that mean "this step cannot be taken": retried with a smaller step like
#: an ``IntegrationFailure``, and the run ends ``failed`` if they persist.
NUMERICAL_ERRORS = (np.linalg.LinAlgError, ArithmeticError, ValueError)
#: An adaptive run whose final error estimate of A or v exceeds this many times its tolerance
#: (relative) ends ``inaccurate``, not ``completed``: its numbers are not what was asked for.
INACCURATE_FACTOR = 100.0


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

    ``integrator`` is the main integrator, ``shadow`` the ``RichardsonShadow`` (its own
    integrator is ``shadow.integrator``), ``control`` the ``StepController``, ``series`` the
    observables sampled at every output time, ``sample_steps`` the main step count at each
    sample, ``trajectory`` the bead positions of the samples ``config.trajectory`` keeps.

    ``observers`` is the sampling hook: callables ``observer(time, positions, observables)``
    called at every sample (after the run's own records) with the time in ``tau_c``, the bead
    positions ``(n_beads, 3)`` in ``L`` in the laboratory frame (read-only) and the dict of
    observables just measured. They see the run, they are no part of its state: an exception
    in one ends the run ``failed``, like any other.
    """

    def __init__(self, config: SimulationConfig, stop_wall_time=None, stop_iteration=None):
        self.config = config.validate()
        self.system, self.scene, initial = config.build()
        self.integrator = build_integrator(config, self.system, initial)
        self.order = self.integrator.order
        self.shadow = RichardsonShadow(build_integrator(config, self.system, initial,
                                                        partner=self.integrator),
                                       self.scene, self.system, self.order,
                                       config.error_estimate)
        self.control = StepController(config, self.system, self.order)
        self.series = ObservableSeries(self.scene, self.system)
        self.sample_steps = []
        self.trajectory = Trajectory(config.trajectory, self.system.n_fil * self.system.N)
        self.observers = []
        #: callables ``hook(simulation)`` after every macro step tried (progress lines)
        self.step_observers = []
        self.stop_sim_time = self.system.from_tau_c(config.t_end)
        self.stop_wall_time = stop_wall_time
        self.stop_iteration = stop_iteration
        self.report = RunReport()
        # the solves of main and shadow count into the report (its cost counters): one
        # tally, carried by the checkpoint with the rest of the report
        for integrator in (self.integrator, self.shadow.integrator):
            if hasattr(integrator, "saddle_point"):
                integrator.saddle_point.counters = self.report
        self._stop_at_contact = config.contact == "stop"
        self._stop_requested = False
        self._wall_start = None
        self._next_output = 0.0

    # ------------------------------------------------------------------ state of the loop
    @property
    def time(self) -> float:
        """Simulated time in ``tau_c``."""
        return self.system.to_tau_c(self.integrator.time)

    @property
    def finished(self) -> bool:
        return self.report.outcome in ("completed", "collide", "failed", "inaccurate")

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
        return self.shadow.error_denominator

    # ------------------------------------------------------------------ one macro step
    def _sample(self) -> None:
        main, time = self.integrator, self.time
        values = self.series.sample(time, main.positions, main.velocities(), main.origin)
        self.shadow.sample(time, main)
        self.sample_steps.append(main.iteration)
        positions = main.absolute_positions / self.system.L
        positions.flags.writeable = False
        self.trajectory(time, positions, values)
        for observer in self.observers:
            observer(time, positions, values)

    def _advance(self, H: float):
        """Main: two steps of ``H/2``, stopping at a contact; then, without one, the shadow's
        step of ``H``. Returns the main steps' local error estimates and the touching beads
        (or ``None``)."""
        main, local_errors = self.integrator, []
        for _ in range(2):
            main.step(0.5 * H)
            self.report.solves += 1
            local_errors.append(main.local_error)
            start = wallclock.perf_counter()
            try:
                if self._stop_at_contact:
                    beads = first_contact(main, self.system)
                    if beads is not None:
                        return local_errors, beads
                elif self.config.contact == "repel":
                    check_repulsion(main, self.system)
            finally:
                self.report.contact_seconds += wallclock.perf_counter() - start
        if self.shadow.step(H):
            self.report.solves += 1
        return local_errors, None

    def _restore(self, saved_main: dict) -> None:
        """Put main and shadow back where the macro step started."""
        self.integrator.load_state(saved_main)
        self.shadow.restore()

    def _try_macro_step(self, H: float) -> bool:
        """Advance main (two steps of ``H/2``) and shadow (one of ``H``); True if accepted.

        A rejected step leaves both where they were and ``control`` proposing a smaller one.
        """
        saved_main = self.integrator.state()
        self.shadow.save()
        try:
            try:
                local_errors, beads = self._advance(H)
            except NUMERICAL_ERRORS as error:  # a singular banded solve, an overflow ...
                raise IntegrationFailure(f"{type(error).__name__} in a step: {error}") from error
        except IntegrationFailure as failure:
            self._restore(saved_main)
            if not self.control.retry_after_failure(H):
                raise
            logger.info("retrying t = %.6g tau_c with a 4x smaller step: %s", self.time, failure)
            self.report.rejected += 1
            return False
        if beads is not None:
            if not self.control.retry_for_contact(H):
                self._collide(beads)
                return True
            self._restore(saved_main)
            self.report.rejected += 1
            return False
        if not self.control.adaptive:
            return True
        accepted, error = self.control.judge(
            H, local_errors, lambda: self.shadow.one_step_error(self.integrator))
        if not accepted:
            self._restore(saved_main)
            self.report.rejected += 1
            if self.control.collapsed:
                raise self._collapse(error)
        return accepted

    def _collide(self, beads) -> None:
        """End the run as ``collide`` at this time, the shadow brought there too for the last
        error estimate."""
        report = self.report
        report.outcome, report.contact_time, report.contact_beads = "collide", self.time, beads
        report.reason = (f"beads {beads[0]} and {beads[1]} closer than 2a "
                         f"at t = {self.time:.6g} tau_c")
        if self.shadow.catch_up(self.integrator.time):
            report.solves += 1

    def _collapse(self, error: float) -> IntegrationFailure:
        main = self.integrator
        diagnosis = main.diagnose()
        return IntegrationFailure(
            f"step size collapsed below {self.control.min_step:g} tau_c at t = "
            f"{self.time:.6g} tau_c (local error {error:.3g} x tolerance); {diagnosis}")

    # ------------------------------------------------------------------ the loop
    def _step_toward_output(self, interval: float) -> None:
        """One macro step toward the next output time (or ``t_end``), and the sample it
        reaches."""
        integrator = self.integrator
        target = min(self._next_output, self.stop_sim_time)
        H = self.control.macro_length(target - integrator.time)
        if not self._try_macro_step(H):
            return
        self.control.taken(H)
        if abs(integrator.time - target) <= 1e-9 * H:  # land exactly on outputs
            integrator.time = self.shadow.integrator.time = target
        if self.report.outcome == "collide":
            self._sample()
        elif integrator.time >= self._next_output * (1 - 1e-12):
            self._sample()
            self._next_output += interval

    def run(self) -> RunReport:
        """Integrate until ``proceed`` is false; returns (and keeps) the ``RunReport``."""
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
                self._step_toward_output(interval)
                for hook in self.step_observers:
                    hook(self)
        except IntegrationFailure as failure:
            self.report.outcome = "failed"
            self.report.reason = str(failure)
            logger.warning("run failed at t = %.6g tau_c: %s", self.time, failure)
        except Exception as error:  # noqa: BLE001 (any other exception is this task's failure)
            self.report.outcome = "failed"
            where = traceback.extract_tb(error.__traceback__)[-1]
            self.report.reason = (f"{type(error).__name__}: {error} (at "
                                  f"{os.path.basename(where.filename)}:{where.lineno})")
            logger.warning("run failed at t = %.6g tau_c: %s", self.time, self.report.reason)
        self._conclude()
        self.report.wall_time = wall_before + wallclock.perf_counter() - self._wall_start
        return self.report

    def _conclude(self) -> None:
        """Classify how ``run()`` ended and fill in the report (but the wall time)."""
        integrator = self.integrator
        if not self.finished:
            if integrator.time >= self.stop_sim_time * (1 - 1e-12):
                self.report.outcome = "completed"
                self._judge_accuracy()
            else:
                self.report.outcome = "stopped"
                self.report.reason = ("stop requested" if self._stop_requested
                                      else "wall-time or iteration budget reached")
        if self.report.outcome == "failed" and self.series.times[-1] < self.time:
            try:
                self._sample()  # the last good state of a failed run is part of its result
            except Exception as error:  # noqa: BLE001 (its velocity may not be computable)
                logger.warning("no last sample of the failed run: %s", error)
        # (a "stopped" run adds no sample: continuing it must give the uninterrupted series)
        self.report.t_final = self.time
        self.report.steps = integrator.iteration
        self.report.max_bond_error = max(integrator.max_bond_error,
                                         self.shadow.integrator.max_bond_error)

    def _judge_accuracy(self) -> None:
        """An adaptive run whose final A or v is off by more than ``INACCURATE_FACTOR`` times
        its tolerance (relative, by its own error estimate) is ``inaccurate``: for B below
        about 1e-6 the bending modes are so stiff that the steps reach round-off first. A
        suspension long enough for time averages is judged by them instead
        (``_judge_statistics``)."""
        if not self.control.adaptive or not self.shadow.enabled:
            return
        if self.config.scene == "suspension" and self._judge_statistics():
            return
        values, errors = self.final_observables(), self.final_errors()
        limit = INACCURATE_FACTOR * self.config.tolerance
        for name in ("A", "v"):
            if name not in values:
                continue
            value, error = np.abs(values[name]), np.abs(errors[f"{name}_error"])
            relative = float(np.max(error / np.maximum(value, np.finfo(float).tiny)))
            if relative > limit:
                self.report.outcome = "inaccurate"
                self.report.reason = (f"error estimate of {name} is {relative:.2g} of its value, "
                                      f"{relative / self.config.tolerance:.3g} x rtol = "
                                      f"{self.config.tolerance:g}: the result is not what was "
                                      f"asked for (docs/clusters.md, 'Trust nothing on disk': Numerics)")
                return

    def _judge_statistics(self) -> bool:
        """A suspension's result is its time averages (docs/suspensions.md, "Chaos and what
        is judged"): ``inaccurate`` when one of them (the scalar series) differs from the
        shadow's by more than ``STATISTICS_SIGMAS`` combined statistical errors, where that
        error is reliable (``observables.statistics_against_shadow``). False when the run is
        too short for time averages (then its final values are judged as a trajectory's)."""
        from .observables import STATISTICS_SIGMAS, statistics_against_shadow
        main, shadow = self.series.arrays(), self.shadow.series.arrays()
        names = [name for name, values in main.items()
                 if name != "t" and np.ndim(values) == 1]
        verdict = statistics_against_shadow(main, shadow, names)
        if verdict is None:
            return False
        worst = verdict["worst"]
        if verdict["unreliable"]:
            logger.info("time averages of %s: the window is too short for a reliable "
                        "statistical error (blocking found no plateau), so they are not "
                        "judged against the shadow's", ", ".join(verdict["unreliable"]))
        if worst is not None and worst["ratio"] > STATISTICS_SIGMAS:
            self.report.outcome = "inaccurate"
            self.report.reason = (
                f"the time average of {worst['name']} over the second half differs from the "
                f"shadow's (steps of 2 dt) by {worst['difference']:.3g}, {worst['ratio']:.3g} "
                f"x sqrt(2) its statistical error {worst['error']:.3g} (limit "
                f"{STATISTICS_SIGMAS:g}): the step moves the statistics; lower --rtol")
        return True

    # ------------------------------------------------------------------ results
    def record(self):
        """The frozen ``RunRecord`` of the run so far (call after ``run()``). Computes the
        final velocities (the one velocity solve of the run's output; an integrator's cached
        velocity when it has one) and, for a cloud, the isolated filament's speed."""
        from .record import RunRecord, cloud_extras, derived_units, error_method

        system = self.system
        return RunRecord.make(
            config=self.config, units=derived_units(system), report=self.report,
            series=self.series.arrays(), errors=self.errors(),
            sample_steps=np.asarray(self.sample_steps, dtype=np.int64),
            frames=self.trajectory.frames(),
            final_positions=self.integrator.absolute_positions / system.L,
            final_velocities=self.integrator.velocities() / system.velocity_unit,
            n_fil=system.n_fil, N=system.N,
            error_method=error_method(self.order, self.error_denominator),
            thermal=self.thermal_summary(), extras=cloud_extras(self.config))

    def errors(self) -> dict:
        """Richardson error estimate of every observable at every output, ``NAME_error``."""
        return self.shadow.errors(self.series)

    def final_observables(self) -> dict:
        """The last sample of every observable (per-filament values as lists)."""
        arrays = self.series.arrays()
        return {name: np.asarray(values[-1]).tolist() for name, values in arrays.items()
                if name != "t"}

    @property
    def thermal(self) -> bool:
        """A thermal run (``kT > 0`` or ``no_field``): it has the equilibrium results of
        ``thermal_summary``."""
        return self.config.thermal or self.config.no_field

    def thermal_summary(self) -> dict:
        """Time averages over the second half with their statistical errors and time-step
        biases (``observables.thermal_summary``); empty for a deterministic run."""
        if not self.thermal:
            return {}
        from .observables import thermal_summary
        shadow = self.shadow.series.arrays() if self.shadow.enabled else None
        summary = thermal_summary(self.series.arrays(), shadow, self.config.sampling_interval)
        # steps whose bond projection needed increments (BrownianIntegrator; 0: none)
        summary["subdivided_steps"] = self.integrator.subdivided_steps
        # the noise's Lanczos square root (model.lanczos): mean and most iterations per root
        # of the main run (0: the dense Cholesky factor)
        summary["lanczos_iterations"] = float(self.integrator.mean_lanczos_iterations)
        summary["lanczos_iterations_max"] = int(self.integrator.lanczos_max)
        # the step taken (tau_c): --dt, or the one the noise set (config.thermal_time_step)
        summary["dt"] = float(self.config.time_step)
        return summary

    def final_errors(self) -> dict:
        """The error estimate at the last output (and ``position_error``), like the values."""
        return {name: np.asarray(values[-1]).tolist() for name, values in self.errors().items()}

    def state(self) -> dict:
        """Everything needed to continue this run bit for bit, as a flat dict.

        Keys are ``"integrator/NAME"``, ``"shadow/NAME"``, ``"series/NAME"``,
        ``"shadow_series/NAME"``, ``"solver/NAME"`` (``solver/sample_steps`` among them) and
        ``"trajectory/positions"`` (the kept frames); values are numpy arrays or scalars
        (numbers, strings, bools), ready for any file format.
        """
        out = {f"integrator/{k}": v for k, v in self.integrator.state().items()}
        out.update({f"series/{k}": v for k, v in self.series.arrays().items()})
        out.update(self.shadow.state())  # shadow/, shadow_series/, solver/position_errors
        out["solver/next_output"] = self._next_output
        out.update({f"solver/{k}": v for k, v in self.control.state().items()})
        out.update({f"solver/{k}": v for k, v in self.report.state().items()})
        out["solver/sample_steps"] = np.array(self.sample_steps, dtype=np.int64)
        out.update({f"trajectory/{k}": v for k, v in self.trajectory.state().items()})
        return out

    def load_state(self, state: dict) -> None:
        """Restore what ``state()`` returned (the config must be the same).

        A state without the sample steps or the frames (written before format 3 of the run
        file) raises ``KeyError``: a checkpoint that cannot give the uninterrupted run's file
        is not used (``store.checkpoint.load_newest`` then starts afresh).
        """
        for key in ("solver/sample_steps", "trajectory/positions"):
            if key not in state:
                raise KeyError(f"{key} missing from the state (written by older code)")
        self.integrator.load_state(section(state, "integrator/"))
        self.series.load(section(state, "series/"))
        self.shadow.load_state(state)
        self._next_output = float(state["solver/next_output"])
        self.control.load_state(section(state, "solver/"))
        self.report.load_state(section(state, "solver/report_"))
        self.sample_steps = [int(x) for x in np.asarray(state["solver/sample_steps"])]
        self.trajectory.load_state(section(state, "trajectory/"))

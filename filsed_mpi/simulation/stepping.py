"""The collaborators of ``Simulation``'s time loop: step control, the error-estimate shadow, and
the contact checks after each step.

The loop (``solver.Simulation``) advances in macro steps of size ``H``: the main integrator
takes two steps of ``H/2``, the shadow one step of ``H`` over the same interval. What decides
``H`` and what estimates the error live here, outside the loop, the way Dedalus keeps its CFL
condition outside ``InitialValueSolver`` and pySDC keeps adaptivity and error estimation as
separate convergence controllers.

Error estimate (``RichardsonShadow``, every run): global Richardson extrapolation against the
*shadow*, an independent copy of the main scheme. On the common grid the main solution's
global error is, to leading order, ``(main - shadow) / (2^p - 1)`` for a scheme of order ``p``
(2 for BDF2, 1 for BDF1 and for the inertial and explicit schemes). It is reported for every
observable at every output time (``NAME_error``) and for the bead positions
(``position_error``). The shadow costs half the main run again. ``tests/test_errors.py`` shows
the estimate tracks the true error.

Step control (``StepController``; the implicit scheme without a fixed ``dt``): each macro
step's local error is the largest Milne estimate of its two main steps
(``integrators.implicit``), measured against the share ``rtol L max(H / t_end,
MIN_BUDGET_SHARE) / ACCUMULATION`` of the run's budget (error per unit step, so the local
errors summed over the run stay near ``rtol L / ACCUMULATION``); a step is accepted when it is
within that, otherwise retried smaller. Steps are also retried (four times smaller) when a
solve fails, and, to time a contact, when beads overlap: the contact is located to
``contact_resolution`` before the run ends as ``collide``. Below ``min_step`` the run stops as
``failed``, keeping its last good state.

Fixed steps: every output interval is split into equal macro steps of at most ``2 dt``, so the
main scheme takes steps of at most ``dt`` and lands exactly on output times.

Contacts (``first_contact``, ``check_repulsion``): with ``contact = "stop"`` the first pair of
non-bonded beads closer than ``2a`` (docs/model.md §2) ends the run; with ``"repel"`` beads may
touch, but a step that pushes them deeper than a radius into each other fails.
"""
import math

import numpy as np

from .integrators import IntegrationFailure, largest_bead_norm
from .observables import ObservableSeries


def section(state: dict, prefix: str) -> dict:
    """The entries of a flat state dict under ``prefix``, with the prefix removed."""
    return {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}


class StepController:
    """The macro-step sizes of one run, and whether an adaptive macro step is accepted.

    Parameters
    ----------
    config : SimulationConfig
        A validated config: adaptive or fixed steps, ``rtol``, ``dt``, ``t_end``, sampling.
    system : FilamentSystem
        For the units (``tau_c``, ``L``).
    order : int
        Order of the main scheme (the exponent of the step update).

    ``macro_step`` (the step it proposes next) and ``last_macro_step`` (the last accepted one),
    in simulation units, are its state (``state()``, ``load_state()``).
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
    #: Smallest allowance, in L: the Milne estimate cannot resolve below the round-off noise
    #: of the bond projection.
    ALLOWANCE_FLOOR = 1e-11

    def __init__(self, config, system, order: int):
        self.system = system
        self.order = order
        self.adaptive = config.adaptive
        self.rtol = config.tolerance
        self.run_length = system.from_tau_c(config.t_end)
        self.fixed_step = system.from_tau_c(config.time_step)
        self.macro_step = system.from_tau_c(
            min(self.initial_step, config.sampling_interval) if self.adaptive
            else 2.0 * config.time_step)
        self.last_macro_step = self.macro_step

    def macro_length(self, remaining: float) -> float:
        """The next macro step through ``remaining`` (sim units, to the next output), landing
        on its end exactly."""
        if not self.adaptive:
            # equal macro steps of at most 2 dt through the rest of the output interval
            longest = 2.0 * self.fixed_step
            count = max(1, math.ceil(remaining / longest - 1e-9))
            return remaining / count
        step = min(self.macro_step, 2.0 * self.last_macro_step)
        if remaining <= step * (1 + 1e-9):
            return remaining
        if remaining < 2.0 * step:
            return 0.5 * remaining
        return step

    def taken(self, H: float) -> None:
        """A macro step of ``H`` was accepted: the next may grow to at most twice that."""
        self.last_macro_step = H

    def allowance(self, H: float) -> float:
        """The local error a macro step of ``H`` may make, in length units."""
        # error per unit step: local errors that add up over the run stay within a share of
        # rtol * L (ACCUMULATION: measured, global errors of A and v run ~4x that budget)
        share = max(H / self.run_length, self.MIN_BUDGET_SHARE)
        allowance = self.rtol * self.system.L * share / self.ACCUMULATION
        return max(allowance, self.ALLOWANCE_FLOOR * self.system.L)

    def judge(self, H: float, local_errors, shadow_error) -> tuple:
        """Accept or reject an adaptive macro step of ``H`` and propose the next step.

        ``local_errors`` are the Milne estimates of its main steps (``nan`` without history);
        ``shadow_error()``, the distance of main and shadow, stands in on the first macro step.
        Returns ``(accepted, error)``, ``error`` relative to the allowance.
        """
        allowance = self.allowance(H)
        estimates = [e for e in local_errors if not math.isnan(e)]
        if estimates:
            error, exponent = max(estimates) / allowance, 1.0 / (self.order + 1)
        else:
            # no history yet (first macro step): the shadow's own one-step error bounds it
            error, exponent = shadow_error() / allowance, 0.5
        factor = 0.9 * (1.0 / max(error, 1e-10)) ** exponent
        if error > 1.0:
            self.macro_step = H * min(0.9, max(0.1, factor))
            return False, error
        self.macro_step = H * min(2.0, max(0.2, factor))
        return True, error

    @property
    def collapsed(self) -> bool:
        """The proposed step is below ``min_step``: the run cannot go on."""
        return self.macro_step < self.system.from_tau_c(self.min_step)

    def retry_after_failure(self, H: float) -> bool:
        """A solve failed in a macro step of ``H``: retry 4x smaller if adaptive and still above
        ``min_step`` (True), else the run fails (False)."""
        if not self.adaptive or H / 4 < self.system.from_tau_c(self.min_step):
            return False
        self.macro_step = H / 4
        return True

    def retry_for_contact(self, H: float) -> bool:
        """Beads touch after a macro step of ``H``: retry at half the size (True) until the
        contact is timed to ``contact_resolution`` (adaptive steps only)."""
        if self.adaptive and H > self.system.from_tau_c(self.contact_resolution):
            self.macro_step = H / 2
            return True
        return False

    def state(self) -> dict:
        return {"macro_step": self.macro_step, "last_macro_step": self.last_macro_step}

    def load_state(self, state: dict) -> None:
        self.macro_step = float(state["macro_step"])
        self.last_macro_step = float(state["last_macro_step"])


class RichardsonShadow:
    """The error-estimate shadow: an independent copy of the main scheme that takes one step of
    ``H`` per macro step, its observable series, and the error estimates from both.

    Parameters
    ----------
    integrator : Integrator
        The shadow's own integrator, built like the main one from the same initial beads.
    scene, system
        For its ``ObservableSeries``.
    order : int
        Order ``p`` of the scheme: errors are ``|main - shadow| / (2^p - 1)``.
    enabled : bool
        ``config.error_estimate``; switched off, it never steps and every estimate is ``nan``.
    """

    def __init__(self, integrator, scene, system, order: int, enabled: bool):
        self.integrator = integrator
        self.series = ObservableSeries(scene, system)
        self.position_errors = []
        self.system = system
        self.order = order
        self.enabled = enabled
        self._saved = None

    @property
    def error_denominator(self) -> float:
        """``2^p - 1``: Richardson's factor for a scheme of order ``p``."""
        return 2.0**self.order - 1.0

    def save(self) -> None:
        """Remember the state before a macro step (``restore``, ``catch_up``)."""
        self._saved = self.integrator.state()

    def restore(self) -> None:
        self.integrator.load_state(self._saved)

    def step(self, H: float) -> bool:
        """One step of ``H``; True when it stepped (it does not when switched off)."""
        if not self.enabled:
            return False
        self.integrator.step(H)
        return True

    def catch_up(self, time: float) -> bool:
        """After a contact inside a macro step: from the saved state to ``time`` (sim units),
        for the last error estimate. True when it stepped; a failure leaves it where it was."""
        if not self.enabled:
            return False
        try:
            self.integrator.step(time - self._saved["time"])
        except IntegrationFailure:
            self.integrator.load_state(self._saved)
            return False
        return True

    def one_step_error(self, main) -> float:
        """Largest bead distance between ``main`` and the shadow (length units)."""
        return largest_bead_norm(main.positions - self.integrator.positions)

    def sample(self, time: float, main) -> None:
        """Sample the shadow's observables and the position error of ``main`` at ``time``."""
        if not self.enabled:
            self.position_errors.append(float("nan"))
            return
        shadow = self.integrator
        self.series.sample(time, shadow.positions, shadow.velocities(), shadow.origin)
        difference = main.absolute_positions - shadow.absolute_positions
        # plus the Krylov solver's bound (0 on the dense path), which main and shadow share
        self.position_errors.append(
            (largest_bead_norm(difference) / self.error_denominator
             + main.solver_error) / self.system.L)

    def errors(self, main_series: ObservableSeries) -> dict:
        """Richardson error estimate of every observable at every output, ``NAME_error``."""
        main, shadow = main_series.arrays(), self.series.arrays()
        if not self.enabled:
            shadow = {name: np.full_like(values, np.nan, dtype=float)
                      for name, values in main.items()}
        out = {f"{name}_error": np.abs(values - shadow[name]) / self.error_denominator
               for name, values in main.items() if name != "t"}
        out["position_error"] = np.array(self.position_errors)
        return out

    def state(self) -> dict:
        """Its part of ``Simulation.state()``: ``shadow/NAME``, ``shadow_series/NAME`` and
        ``solver/position_errors``."""
        out = {f"shadow/{k}": v for k, v in self.integrator.state().items()}
        out.update({f"shadow_series/{k}": v for k, v in self.series.arrays().items()})
        out["solver/position_errors"] = np.array(self.position_errors)
        return out

    def load_state(self, state: dict) -> None:
        """Restore its part of a ``Simulation.state()`` dict."""
        self.integrator.load_state(section(state, "shadow/"))
        self.series.load(section(state, "shadow_series/"))
        self.position_errors = [float(x) for x in np.asarray(state["solver/position_errors"])]


def first_contact(integrator, system):
    """The closest non-bonded beads ``(i, j)`` if they are closer than ``2a`` (they touch),
    else ``None``."""
    distance, i, j = system.closest_pair(integrator.positions, 2.0 * system.a)
    return (int(i), int(j)) if distance < 2.0 * system.a else None


def check_repulsion(integrator, system) -> None:
    """With steric repulsion, beads may touch but not pass through each other."""
    distance, i, j = system.closest_pair(integrator.positions, 2.0 * system.a)
    if distance < system.a:  # deeper than half a bead: the repulsion is too weak for the step
        raise IntegrationFailure(f"beads {i} and {j} overlap by more than a radius "
                                 f"({distance / system.a:.3g} a apart) despite the repulsion")

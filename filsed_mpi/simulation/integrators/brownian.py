"""Brownian dynamics of inextensible filaments: the ``kT > 0`` step (docs/thermal.md).

One step of ``dt`` from ``r`` (Ito, first weak order):

1. forces ``F = F_e + F_met(r) + f_B``: the external force (zero with ``no_field``), the metric
   pseudo-force of the rigid bonds and the Brownian force ``f_B = sqrt(2 kT/dt) L^-T xi``
   (``M(r) = L L^T``, ``xi ~ N(0, I_3n)``; ``model.brownian``);
2. the saddle point ``u = M (F - K r - theta dt A u + G^T lambda)``, ``G u = 0``,
   ``theta = 1/2`` (``model.brownian.brownian_velocity``), ``A`` the Hessian of the energy *on
   the manifold* (``K`` minus the constraint curvature times the tensions that hold the
   forces, ``model.brownian.manifold_hessian``), ``M``, ``G`` at ``r``. For a quadratic energy
   the trapezoidal (theta = 1/2) rule keeps the stationary covariance exact at any ``dt``
   (backward Euler shrinks a mode of rate ``lambda`` by ``1 / (1 + lambda dt / 2)``), so the
   step stays unbound by ``1 / kappa`` for stability and, to first order in the anharmonicity,
   for the statistics. With ``K`` alone in place of ``A`` (the Hessian of the quadratic form
   off the manifold) a bend of angle ``theta_b`` is mis-stiffened by ``1 - cos theta_b`` and
   the statistics are off by ``~ 0.27 lambda dt`` (measured, docs/thermal.md);
3. the stochastic drift ``kT div_s M~``: its tangential part by a random finite difference
   with its own ``W ~ N(0, I_3n)`` (``model.brownian.rfd_drift``, projected), its normal part
   exactly (``model.brownian.normal_drift``), added to the displacement:
   ``r~ = r + dt (u + kT d)``. For free draining ``div_s M~`` is normal to the manifold and
   the projection alone gets the drift right; the normal part still matters: it puts
   ``r~`` back on the manifold on average, so the projection does not shorten the tangential
   noise (an ``O(dt / tau_b)`` effective-temperature error with a large constant: +8 % in
   the bond correlation at ``dt = 0.0066 tau_b`` without it; docs/thermal.md);
4. the closest-point projection onto the bonds (whose mean correction equals the normal part
   of the Ito drift on its own, so the drift's normal part changes the step's diffusion, not
   its drift, at leading order).

Random numbers: one ``Generator`` (stream ``thermal`` of ``randomness.generator``), owned by
the main integrator and its state part of ``state()``. The Richardson shadow (one step of
``2 dt`` per two main steps) takes the *same* Brownian path, ``xi_H = (xi_1 + xi_2)/sqrt 2`` of
the main's last two steps, and its own RFD direction from the same generator: main minus shadow
per sample is a strong-error estimate, the difference of their time averages the weak
time-step bias of the main run. A step that is not accurate (a bond vector turning by more than a bond,
a singular saddle point, a projection without solution: large steps on stiff or nearly straight
chains) is split into half steps on the same Brownian path (``_bridged_step``); one that fails
even after ``max_split_depth`` halvings, or after ``max_tries_per_step`` tries in all (a
time-free bound on one step's work), ends the run ``failed``, saying how many ``tau_b`` the
step is and which step would pass unsplit.
"""
import numpy as np

from ...model.brownian import BrownianStep, brownian_trial
from ...model.brownian_products import products_brownian_displacement
from ...model.constraints import largest_bond_change
from ...model.lanczos import DEFAULT_TOL as LANCZOS_TOL
from ...model.lanczos import lanczos_sqrt_times
from .base import IntegrationFailure, Integrator
from .saddle import DenseSaddlePoint, KrylovSaddlePoint

#: Generator state words of ``state()`` (PCG64: 128-bit state and increment, as uint64 pairs).
_MASK = (1 << 64) - 1
#: Beads from which ``square_root = "auto"`` takes the Lanczos root instead of the dense
#: Cholesky factor (measured crossover, docs/thermal.md "Krylov square root").
LANCZOS_CROSSOVER = 200
#: Beads below which the matrix-free step (Lanczos root) of a free-space fluid takes its
#: products as mat-vecs of the dense ``M`` of each state (``FreeSpace.with_dense_products``:
#: built once per state, the same velocities to rounding) instead of direct sums
#: (measured crossover, docs/thermal.md "Noise in a box").
DENSE_PRODUCTS_BEADS = 200
#: Relative residual of the GMRES solves of the matrix-free step (saddle point, drift): far
#: below the Lanczos root's ``LANCZOS_TOL``, so the root's error is the step's
#: (docs/thermal.md "Noise in a box").
PRODUCTS_TOL = 1e-6
#: The square roots of the mobility the noise can use.
SQUARE_ROOTS = ("auto", "cholesky", "lanczos")


def choose_square_root(square_root: str, n_beads: int, dense_kernels: bool = True) -> str:
    """``cholesky`` or ``lanczos``: ``auto`` is Lanczos from ``LANCZOS_CROSSOVER`` beads, or
    at any size where the fluid has no dense kernels (``dense_kernels`` False: a periodic
    box, whose noise is the matrix-free step's); ``cholesky`` there is refused."""
    if square_root not in SQUARE_ROOTS:
        raise ValueError(f"square_root must be one of {', '.join(SQUARE_ROOTS)}")
    if square_root == "auto":
        return "lanczos" if n_beads >= LANCZOS_CROSSOVER or not dense_kernels else "cholesky"
    if square_root == "cholesky" and not dense_kernels:
        raise ValueError("square_root 'cholesky' needs the dense kernels of free space; this "
                         "fluid takes the matrix-free step (lanczos)")
    return square_root


def generator_state(rng) -> np.ndarray:
    """The PCG64 state of ``rng`` as six uint64 words (state hi, lo, inc hi, lo, has_uint32,
    uinteger)."""
    s = rng.bit_generator.state
    state, inc = int(s["state"]["state"]), int(s["state"]["inc"])
    return np.array([state >> 64, state & _MASK, inc >> 64, inc & _MASK,
                     int(s["has_uint32"]), int(s["uinteger"])], dtype=np.uint64)


def set_generator_state(rng, words) -> None:
    """Restore what ``generator_state`` gave."""
    w = [int(x) for x in np.asarray(words, dtype=np.uint64)]
    rng.bit_generator.state = {"bit_generator": "PCG64",
                               "state": {"state": (w[0] << 64) | w[1], "inc": (w[2] << 64) | w[3]},
                               "has_uint32": w[4], "uinteger": w[5]}


class BrownianIntegrator(Integrator):
    """The Brownian step of the module docstring.

    It composes what it needs. With the Cholesky root: the dense mobility and its factor
    through ``system.hydrodynamics`` (inside ``model.brownian``, by the mobility record) and
    the dense saddle point (``DenseSaddlePoint``) for the instantaneous velocities and
    ``diagnose``. With the Lanczos root: the matrix-free step
    (``model.brownian_products``: products and the filaments' own blocks only, any fluid, a
    periodic box included) and ``KrylovSaddlePoint`` for the velocities; its products and
    GMRES iterations count into the run's counters. The projection is ``Integrator``'s. Its ``state()`` keeps the keys of the implicit
    integrator's (no multistep history, no Krylov guesses), so older checkpoints load.

    Parameters
    ----------
    system, positions
        See ``Integrator``; ``system.thermal_energy`` is ``kT`` (simulation units).
    rng : numpy.random.Generator, optional
        The main integrator's generator (its state is saved with it).
    partner : BrownianIntegrator, optional
        For a shadow: the main integrator whose noise it reuses and whose generator it draws
        its RFD directions from.
    theta : float
        Implicitness of bending (1/2 trapezoidal, default; 1 backward Euler).
    drift, metric, hessian : bool
        Switch the stochastic drift / the metric force / the manifold Hessian (``K`` alone
        instead) off: only to show what they do (docs/thermal.md).
    square_root : {"auto", "cholesky", "lanczos"}
        The mobility's square root behind the noise: the dense Cholesky factor, or the
        Lanczos root ``model.lanczos`` from ``hydrodynamics.product`` (to relative tolerance
        ``lanczos_tol``); ``auto``: Lanczos from ``LANCZOS_CROSSOVER`` beads.
    hydrodynamics : optional
        The products the Lanczos root takes (default ``system.hydrodynamics``; ``build_integrator``
        gives the config's summation).
    """

    name = "brownian"
    order = 1
    #: RFD step, in bonds.
    rfd_delta = 1e-4
    #: A step changing a bond vector by more than this many bonds is split (``_bridged_step``).
    max_bond_change = 1.0
    #: Most halvings of one step (2^8 = 256 sub-steps).
    max_split_depth = 8
    #: Most tries of one step's saddle point on its Brownian bridge, all depths together: a
    #: time-free bound on the work of one step (the tree of ``max_split_depth`` could take 511;
    #: a step resolved to depth 6 everywhere takes 127). Beyond it the step fails with the
    #: ratio ``dt / tau_b`` and a step that would not split (``_budget_exhausted``).
    max_tries_per_step = 128
    #: ``dt / tau_b`` below which steps pass the bridge's test unsplit (module docstring).
    unsplit_ratio = 0.01

    def __init__(self, system, positions, rng=None, partner=None, theta=0.5, drift=True,
                 metric=True, hessian=True, square_root="auto", hydrodynamics=None,
                 lanczos_tol=LANCZOS_TOL):
        super().__init__(system, positions)
        if (rng is None) == (partner is None):
            raise ValueError("give either rng (main) or partner (shadow)")
        self.rng = rng
        self.partner = partner
        self.theta = float(theta)
        self.drift = drift
        self.metric = metric
        self.hessian = hessian
        self.kT = system.thermal_energy
        self.recent_noise = []  # the last two xi (main only), for the shadow
        self.subdivided_steps = 0  # steps split on a Brownian bridge (_bridged_step)
        self.hydrodynamics = system.hydrodynamics
        self.square_root = choose_square_root(
            square_root, system.n_beads, getattr(self.hydrodynamics, "dense_kernels", True))
        self.products = hydrodynamics if hydrodynamics is not None else self.hydrodynamics
        if (self.square_root == "lanczos" and system.n_beads < DENSE_PRODUCTS_BEADS
                and hasattr(self.products, "with_dense_products")):
            # the matrix-free step's products as mat-vecs of each state's dense M (free
            # space, small systems: the same velocities to rounding, docs/thermal.md)
            self.products = self.products.with_dense_products()
        # the Lanczos root goes with the matrix-free step (products only, any fluid); the
        # Cholesky factor with the dense fused kernel
        self.saddle_point = (KrylovSaddlePoint(system, self.products, PRODUCTS_TOL)
                             if self.square_root == "lanczos"
                             else DenseSaddlePoint(system, self.hydrodynamics))
        self.lanczos_tol = float(lanczos_tol)
        # Lanczos roots taken, their iterations in all, the most in one (0: Cholesky)
        self.lanczos_calls = self.lanczos_iterations = self.lanczos_max = 0
        self.local_error = float("nan")
        self._velocity_cache = None
        self._tries_left, self._whole_dt = self.max_tries_per_step, 0.0  # (per step: step())
        self._step_rtol = self.constraint_rtol
        self._step_records = {}
        self._record = self.hydrodynamics.record if self.square_root == "cholesky" else None

    @property
    def generator(self):
        return self.rng if self.partner is None else self.partner.rng

    def _noise(self, size):
        if self.partner is None:
            xi = self.generator.standard_normal(size)
            self.recent_noise = (self.recent_noise + [xi])[-2:]
            return xi
        recent = self.partner.recent_noise
        if len(recent) == 2:
            return (recent[0] + recent[1]) / np.sqrt(2.0)
        return self.generator.standard_normal(size)  # (no pair yet: an independent draw)

    def step(self, dt: float) -> None:
        n3 = 3 * self.system.n_beads
        xi = self._noise(n3)
        self._tries_left, self._whole_dt = self.max_tries_per_step, dt
        self._step_rtol = self.constraint_rtol  # (of the step's start, as ``_project``'s)
        new_positions = self._bridged_step(self.positions, dt, xi, 0)
        self.local_error = float("nan")
        self._accept(new_positions, dt)
        self._velocity_cache = None

    def _bridged_step(self, r, dt, xi, depth):
        """One step of ``dt`` from ``r`` with the standard normal ``xi`` (the step's Wiener
        increment is ``sqrt(dt) xi``); returns the projected positions.

        A step that is not accurate, i.e. whose displacement changes a bond vector by more
        than ``max_bond_change`` bonds, whose saddle point is singular or whose bond
        projection does not converge, is split into two half steps on the **same Brownian
        path** (a Brownian bridge): with ``z ~ N(0, I)`` from the generator, the halves get
        ``xi_1 = (xi + z)/sqrt 2`` and ``xi_2 = (xi - z)/sqrt 2``, independent standard
        normals whose increments ``sqrt(dt/2) xi_h`` sum to the step's. Halves are split
        again, to ``max_split_depth`` levels. The step stays a step of ``dt`` for the run and
        the shadow (which pairs the main's whole-step ``xi``); only the path inside is
        resolved finer. Steps that pass the test (all of them at ``dt <~ 0.01 tau_b``) are
        computed exactly as before, with the same draws. Counted in ``subdivided_steps``."""
        m = self.system
        W = self.generator.standard_normal(xi.shape[0])
        external = np.ascontiguousarray(m.forces_without_bending(r), dtype=float)
        self._tries_left -= 1
        try:
            return self._try_step(r, external, xi, W, dt)
        except IntegrationFailure as failure:
            first = failure
        if self._tries_left <= 0:
            raise self._budget_exhausted(first, depth)
        if depth >= self.max_split_depth:
            ratio = dt * self.kT / (m.gamma0 * m.b**2)
            raise IntegrationFailure(
                f"{first}, also after {depth} halvings of the step (Brownian bridge; "
                f"dt / tau_b = {ratio:.3g}, tau_b = gamma0 b^2 / kT; docs/thermal.md)")
        if depth == 0:
            self.subdivided_steps += 1
        z = self.generator.standard_normal(xi.shape[0])
        half = 0.5 * dt
        middle = self._bridged_step(r, half, (xi + z) / np.sqrt(2.0), depth + 1)
        return self._bridged_step(middle, half, (xi - z) / np.sqrt(2.0), depth + 1)

    def _budget_exhausted(self, first, depth):
        """The ``IntegrationFailure`` of a step that used up ``max_tries_per_step``: why, and
        the step that would not need the bridge (``unsplit_ratio`` tau_b)."""
        m = self.system
        tau_b = m.gamma0 * m.b**2 / self.kT
        ratio = self._whole_dt / tau_b
        return IntegrationFailure(
            f"{first}; the Brownian step of {m.to_tau_c(self._whole_dt):.3g} tau_c was tried "
            f"{self.max_tries_per_step} times on its bridge (to depth {depth}) without "
            f"passing: it is {ratio:.3g} tau_b (tau_b = gamma0 b^2 / kT), a bead moves "
            f"{np.sqrt(2.0 * ratio):.2g} b rms per step; steps pass unsplit below "
            f"~{m.to_tau_c(self.unsplit_ratio * tau_b):.2g} tau_c (docs/thermal.md)")

    def _step_record(self, dt):
        """The ``BrownianStep`` of a step of ``dt`` (kept per ``dt``: the run's, its halves on
        a bridge, the shadow's double step)."""
        step = self._step_records.get(dt)
        if step is None:
            m = self.system
            step = BrownianStep(dt, self.theta, self.kT, m.kappa / m.b**3, self.rfd_delta * m.b,
                                self.metric, self.drift, self.hessian)
            if len(self._step_records) > 64:
                self._step_records.clear()
            self._step_records[dt] = step
        return step

    def _try_step(self, r, external, xi, W, dt):
        """The step's projected positions, or ``IntegrationFailure`` if it is not accurate."""
        m = self.system
        step = self._step_record(dt)
        try:
            if self.square_root == "cholesky":
                # the dense step, its bond-change test and the projection in one compiled
                # call: the same numbers as the three one by one (``_project``'s projection)
                new_positions, change, iterations = brownian_trial(
                    r, external, xi, W, m.n_fil, m.N, step, self._record, self.max_bond_change,
                    (m.b, self._step_rtol, self.max_constraint_iterations))
            else:
                displacement, info = products_brownian_displacement(
                    r, external, self._lanczos_root(r, xi), W, m.n_fil, m.N, step,
                    self.products, PRODUCTS_TOL)
                self.saddle_point.counters.count_krylov(info)
                new_positions = r + displacement
                change = largest_bond_change(r, new_positions, m.n_fil, m.N) / m.b
                iterations = None
        except np.linalg.LinAlgError as error:
            raise IntegrationFailure(f"Brownian step failed: {error}") from error
        if not change <= self.max_bond_change:  # (NaN too)
            raise IntegrationFailure(f"a bond vector changes by {change:.3g} b in one step")
        if iterations is None:
            self._project(new_positions)
        elif iterations < 0:  # (``_project``'s failure)
            raise IntegrationFailure(
                f"bond projection did not converge at step {self.iteration + 1}")
        return new_positions

    def _lanczos_root(self, r, xi):
        """``M^(1/2) xi`` (flat) by Lanczos from the products (bound at ``r``: a dense
        ``MatrixProduct`` runs the compiled loop), counted; not converged in
        ``model.lanczos.MAX_ITERATIONS``: ``IntegrationFailure`` (the step is split)."""
        result = lanczos_sqrt_times(self.products, r, xi, self.lanczos_tol,
                                    apply=self.products.apply(r))
        self.saddle_point.counters.mobility_products += result.iterations
        self.lanczos_calls += 1
        self.lanczos_iterations += result.iterations
        self.lanczos_max = max(self.lanczos_max, result.iterations)
        if not result.converged:
            raise IntegrationFailure(f"the Lanczos square root did not converge to "
                                     f"{self.lanczos_tol:g} in {result.iterations} iterations")
        return result.vector.ravel()

    @property
    def mean_lanczos_iterations(self) -> float:
        """Mean Lanczos iterations per square root (0 with the Cholesky factor)."""
        return self.lanczos_iterations / self.lanczos_calls if self.lanczos_calls else 0.0

    def velocities(self) -> np.ndarray:
        """The exact instantaneous (noise-free) velocity of the state (dense)."""
        if self._velocity_cache is None:
            self._velocity_cache = self.saddle_point.velocities(self.positions)
        return self._velocity_cache

    def diagnose(self) -> str:
        try:
            speed = float(np.abs(self.velocities()).max()) / self.system.velocity_unit
        except IntegrationFailure:
            speed = float("inf")
        return self.saddle_point.diagnose(self.positions, speed)

    def state(self) -> dict:
        state = self._common_state()
        # the implicit integrator's keys, as older checkpoints have them: no history
        for name in ("previous", "older"):
            state[f"has_{name}"] = False
            state[f"{name}_positions"] = np.full_like(self.positions, np.nan)
            state[f"{name}_dt"] = 0.0
        state["local_error"] = self.local_error
        state["solver_error"] = 0.0
        state.update(self.saddle_point.state())  # guess_times, guess_solutions: empty
        state["thermal_subdivided_steps"] = self.subdivided_steps
        state["thermal_lanczos_counts"] = np.array(
            [self.lanczos_calls, self.lanczos_iterations, self.lanczos_max], dtype=np.int64)
        if self.partner is None:
            state["thermal_generator"] = generator_state(self.rng)
            noise = np.full((2, 3 * self.system.n_beads), np.nan)
            for i, xi in enumerate(self.recent_noise):
                noise[i] = xi
            state["thermal_recent_noise"] = noise
            state["thermal_recent_count"] = len(self.recent_noise)
        return state

    def load_state(self, state: dict) -> None:
        self._load_common_state(state)
        self.local_error = float(state["local_error"])
        self._velocity_cache = None
        self.subdivided_steps = int(state.get("thermal_subdivided_steps", 0))
        counts = [int(x) for x in np.asarray(state.get("thermal_lanczos_counts", (0, 0, 0)))]
        self.lanczos_calls, self.lanczos_iterations, self.lanczos_max = counts
        if self.partner is None:
            set_generator_state(self.rng, state["thermal_generator"])
            count = int(state["thermal_recent_count"])
            noise = np.array(state["thermal_recent_noise"], dtype=float)
            self.recent_noise = [noise[i].copy() for i in range(count)]

"""The parameters of one simulation, their defaults, and their validation.

``SimulationConfig`` is what a user (CLI) or a sweep task asks for, in user units (times in
``tau_c``). ``validate()`` checks everything before any work starts and raises ``ConfigError``
naming the field and its allowed range; ``Simulation`` calls it once. ``build()`` turns a
validated config into the physics (``FilamentSystem``), the scene and the initial beads, and
does not check again.
"""
import dataclasses
import math
from dataclasses import asdict, dataclass, fields

from ..model.mobility import MOBILITY_KINDS
from .system import FilamentSystem
from .scenes import (CLOUD_MAX_VOLUME_FRACTION, SCENES, PackingError, cloud_positions,
                     cloud_scene, cloud_volume_fraction, read_initial, INITIAL_DATASET)
from .fields import IDENTITY_OPTIONAL  # noqa: F401  (re-exported for sweep.spec)

INTEGRATOR_NAMES = ("implicit", "inertial", "explicit")
CONTACT_MODES = ("stop", "repel", "ignore")
#: Which samples' bead positions a run keeps (``SimulationConfig.trajectory``).
TRAJECTORY_MODES = ("every", "final", "none")
#: How the implicit step solves its saddle point (``SimulationConfig.solver``).
SOLVERS = ("dense", "krylov", "auto")
#: How the Krylov step sums its mobility products (``SimulationConfig.summation``).
SUMMATIONS = ("direct", "fmm", "auto")
MAX_BEADS_PER_FILAMENT = 1000
#: Largest initial perturbation, in L: beyond it the start is no longer a perturbed straight
#: filament (and pairs at d = 0.2 start in contact).
MAX_PERTURBATION = 0.1
MAX_SEED = 2**63 - 1
#: Largest thermal energy, in F_e L (Peclet number 1/kT down to 1e-3).
MAX_KT = 1e3
#: Filaments of a cloud (scene ``cloud``), and its radius in L.
MAX_FILAMENTS = 10000
RADIUS_RANGE = (1e-3, 1e4)
#: Bond lengths of an ``initial`` file must be ``L / (N - 1)`` to this relative tolerance.
INITIAL_BOND_RTOL = 1e-8
#: ``contact`` when left unset (``None``): a cloud's filaments are expected to touch.
DEFAULT_CONTACT = {"cloud": "repel"}
#: ``mobility`` when left unset: the paper's Oseen tensor, RPY for a cloud, whose beads touch
#: (Oseen is indefinite at contact and its tensions diverge there, docs/model.md §2; measured:
#: the 300-filament cloud failed at t = 1.46 tau_c with it, docs/clouds.md).
DEFAULT_MOBILITY = {"cloud": "rpy"}
#: How the steric repulsion enters the implicit step (``SimulationConfig.repulsion``).
REPULSION_MODES = ("explicit", "implicit")
#: ``rtol`` of an adaptive cloud left unset: a cloud is chaotic (its positions decorrelate
#: within a few tau_c whatever the tolerance, docs/clouds.md), and the issue's budget is
#: stated at it.
DEFAULT_CLOUD_RTOL = 1e-3

#: Fixed time steps in tau_c: the inertial scheme's is the paper's 1e-6 (docs/model.md §4.1);
#: the implicit scheme steps adaptively unless given a dt.
DEFAULT_DT = {"implicit": 0.01, "inertial": 1e-6, "explicit": 1e-7}
#: Local error tolerance of the adaptive implicit scheme (see ``stepping.StepController`` for
#: the norm); chosen so that A and v come out good to about 1e-4 relative (docs/numerics.md,
#: "Adaptive step control"; the ``convergence`` command).
DEFAULT_RTOL = 1e-4


#: Working ranges of the physical parameters (units of docs/model.md §3). Outside them the
#: arithmetic breaks before the physics does: below B = 1e-6 the bending modes are stiffer than
#: double precision resolves at N = 30 (measured: A(B) = 9.77e-4 B holds at rtol 1e-4 down to
#: B = 1e-3; from B = 1e-4 the run ends ``inaccurate`` by its own error estimate), a length or
#: friction of 1e-300 or 1e300 overflows the derived units.
RANGES = {"B": (1e-6, 1e7), "L": (1e-6, 1e6), "gamma0": (1e-6, 1e6), "force": (1e-12, 1e12),
          "bead_mass": (1e-15, 1e3), "t_end": (1e-9, 1e6), "steric_strength": (1e-3, 1e6),
          "dt": (1e-12, 1e6), "output_interval": (1e-12, 1e6)}
RANGE_REASONS = {"B": "; for B < 1e-3 the result is at round-off (runs end 'inaccurate' "
                      "below about 1e-4)"}
#: Most fixed steps one run may take (t_end / dt), and most samples it may store.
MAX_STEPS = 1e9
MAX_SAMPLES = 1e6


class ConfigError(ValueError):
    """A parameter outside its allowed range; ``field`` names it."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field = field


@dataclass(frozen=True)
class SimulationConfig:
    """One simulation. Lengths in ``L``-units, times in ``tau_c`` (docs/model.md §3).

    Parameters
    ----------
    scene : {"single", "I", "II", "III"}
        docs/model.md §5.
    B : float
        Flexibility ``F_e L^2 / kappa``, > 0.
    d : float or None
        Starting distance of the closest beads of the two filaments (two-filament scenes only).
    N, L, gamma0, force, bead_mass
        See ``system.FilamentSystem``.
    mobility : {"oseen", "rpy", "none"} or None
        See ``system.FilamentSystem``. ``None`` (default) is resolved when the config is made:
        ``oseen`` (the paper's) for every scene but ``cloud``, ``rpy`` for a cloud
        (``DEFAULT_MOBILITY``), whose touching beads Oseen cannot hold.
    pin_separation : bool
        Hold the centre-of-mass separation at its initial value (two-filament scenes only).
    tilt : float
        Initial angle of a single filament in the ``x-z`` plane, radians, ``|tilt| <= 1.5``
        (docs/model.md §7: a tilted filament turns perpendicular to the field). ``single`` only.
    integrator : {"implicit", "inertial", "explicit"}
        docs/model.md §4 (``explicit``: forward Euler on the overdamped limit, a benchmark
        baseline).
    order : {1, 2} or None
        Order of the implicit scheme: 1 backward Euler, 2 variable-step BDF2. ``None``
        (default) is resolved when the config is made: 2, or 1 for noisy runs (``kT > 0``,
        whose steps are first order), so a deterministic config holds 2 as before. For the
        inertial and explicit schemes (both first order) only the default is accepted.
    dt : float or None
        Fixed time step in ``tau_c``. ``None``: the implicit scheme steps adaptively (``rtol``),
        the inertial one uses the paper's ``1e-6``.
    rtol : float or None
        Local error tolerance of the adaptive implicit scheme (``None``: ``DEFAULT_RTOL``; an
        adaptive deterministic cloud resolves it to ``DEFAULT_CLOUD_RTOL`` when the config is
        made). Not with ``dt``, nor with the inertial scheme (fixed steps only).
    t_end : float
        Simulated time in ``tau_c``.
    output_interval : float or None
        Sampling interval of the observables in ``tau_c``, at least ``dt``; ``None``:
        ``t_end / 100`` (or ``2 dt`` if larger: a macro step is two steps). With fixed steps an
        interval shorter than ``2 dt`` makes the steps shorter than ``dt``.
    contact : {"stop", "repel"} or None
        What a contact of beads does (docs/model.md §2): ``stop`` ends the run as ``collide``;
        ``repel`` switches on the steric repulsion of ``model.contacts`` and goes on;
        ``ignore``: phantom beads, contacts are not checked (ideal chains in thermal
        equilibrium, docs/thermal.md). ``None`` (default) is resolved when the config is made:
        ``repel`` for scene ``cloud``, ``stop`` for every other scene (so a config of the paper
        scenes holds ``"stop"`` as before).
    steric_strength : float
        Stiffness ``k`` of that repulsion in units of ``(F_e / N) / a``: one bead's share of
        the external force pushes two beads into each other by ``a / steric_strength``
        (default 100: 1% of a radius).
    repulsion : {"explicit", "implicit"} or None
        How the implicit scheme treats that repulsion: ``explicit`` evaluates it at the
        extrapolated state (stable only for steps below about ``gamma0 / k``, which crowds of
        touching beads then take); ``implicit`` takes the radial stiffness of the pairs in
        contact into the step's saddle point (``ImplicitIntegrator``'s
        ``implicit_repulsion``). ``None`` (default) is resolved when the config is made:
        ``implicit`` for a deterministic cloud with ``repel`` on the implicit scheme,
        ``explicit`` otherwise (so the paper scenes with ``repel`` hold ``explicit`` as
        before).
    error_estimate : bool
        Run the shadow trajectory that gives every result its error (``stepping``). Only
        benchmarks of the fixed-step baselines switch it off; adaptive steps need it.
    trajectory : {"every", "final", "none"}
        Which samples keep their bead positions (the run file's H5MD trajectory,
        ``store.runfile``): every sample (default), the last one only, or none. Changes no
        result, only the file's size; not part of a task's identity at its default.
    perturbation : float
        rms amplitude, in ``L``, of a random displacement of the initial beads transverse to
        each filament, projected back onto the bonds (``randomness.perturb_initial_positions``),
        in ``[0, MAX_PERTURBATION]``. ``0`` (default): the exact straight start, no random
        number drawn.
    seed : int
        Non-negative integer seed of the run's random numbers (``randomness.generator``: the
        seed and the other physical parameters together).
    kT : float
        Thermal energy in units of ``F_e L`` (Peclet number ``F_e L / kT = 1 / kT``), in
        ``[0, MAX_KT]``. ``0`` (default): deterministic, no random number drawn. ``> 0``:
        Brownian dynamics (``integrators.brownian``, docs/thermal.md): fixed ``dt``, ``order``
        1, mobility ``rpy`` or ``none``, the implicit integrator, no pinned separation.
    no_field : bool
        No external force (equilibrium runs); ``F_e`` still sets the units (``tau_c``,
        ``kappa = F_e L^2 / B``, ``kT``).
    solver : {"dense", "krylov", "auto"}
        How the implicit scheme solves each step's saddle point: ``dense`` LU, ``krylov``
        (matrix-free GMRES, ``model.krylov``, to a tolerance tied to ``rtol``), or ``auto``
        (default): Krylov from ``integrators.implicit.KRYLOV_CROSSOVER_BEADS`` beads and
        ``KRYLOV_MIN_FILAMENTS`` filaments, dense otherwise (docs/numerics.md, "Many
        filaments: the Krylov step"). ``krylov`` is for the implicit scheme only.
    summation : {"direct", "fmm", "auto"}
        How the Krylov step sums its mobility products (``model.summation``): ``direct``
        (numba-parallel over beads), ``fmm`` (FMM3D, the optional ``fmm3dpy``; precision a
        tenth of the Krylov tolerance, ``summation.fmm_eps``) or ``auto`` (default: the FMM
        from the measured crossover bead count where ``fmm3dpy`` imports, direct otherwise;
        docs/numerics.md, "Fast mobility products"). The dense solver forms ``M`` itself and
        ignores it.
    filaments : int or None
        Scene ``cloud``: the number ``M`` of filaments, in ``[1, MAX_FILAMENTS]``. Required
        unless ``initial`` gives the beads (then it may be left unset, or must match).
    radius : float or None
        Scene ``cloud``: radius ``R`` (in L) of the sphere holding the filament centres.
        Required unless ``initial`` is given (then unset means the largest distance of a
        filament centre from the cloud's centre); ``n_left`` counts filaments farther than
        ``observables.LEFT_FACTOR R`` from the cloud's centre.
    initial : str or None
        Scene ``cloud`` only: an ``.npy`` file, or an ``.h5`` file with the dataset
        ``/positions``, of bead positions ``(M, N, 3)`` in L (N must equal ``N``; bonds
        ``L / (N - 1)`` to ``INITIAL_BOND_RTOL``; no non-bonded beads closer than ``2a``;
        finite). Replaces the random placement (``perturbation`` still applies). The path,
        not the file's content, is part of a task's identity.
    """

    scene: str = "single"
    B: float = 100.0
    d: float | None = None
    N: int = 30
    L: float = 1.0
    gamma0: float = 5.0
    force: float | None = None
    mobility: str | None = None
    pin_separation: bool = False
    tilt: float = 0.0
    integrator: str = "implicit"
    order: int | None = None
    dt: float | None = None
    rtol: float | None = None
    t_end: float = 1.0
    output_interval: float | None = None
    bead_mass: float | None = None
    contact: str | None = None
    steric_strength: float = 100.0
    error_estimate: bool = True
    trajectory: str = "every"
    perturbation: float = 0.0
    seed: int = 0
    kT: float = 0.0
    no_field: bool = False
    solver: str = "auto"
    summation: str = "auto"
    filaments: int | None = None
    radius: float | None = None
    initial: str | None = None
    repulsion: str | None = None

    def __post_init__(self):
        # resolved here, so every identity holds the mode and order it ran
        if self.contact is None:
            object.__setattr__(self, "contact", DEFAULT_CONTACT.get(self.scene, "stop"))
        if self.mobility is None:
            object.__setattr__(self, "mobility", DEFAULT_MOBILITY.get(self.scene, "oseen"))
        noisy = isinstance(self.kT, (int, float)) and not isinstance(self.kT, bool) \
            and self.kT > 0
        if self.order is None:
            object.__setattr__(self, "order",
                               1 if noisy and self.integrator == "implicit" else 2)
        cloud_step = self.scene == "cloud" and self.integrator == "implicit" and not noisy
        if self.repulsion is None:
            object.__setattr__(self, "repulsion", "implicit" if cloud_step
                               and self.contact == "repel" else "explicit")
        if self.rtol is None and self.dt is None and cloud_step:
            object.__setattr__(self, "rtol", DEFAULT_CLOUD_RTOL)

    @property
    def adaptive(self) -> bool:
        """Adaptive steps: the implicit scheme without a fixed ``dt``."""
        return self.integrator == "implicit" and self.dt is None

    @property
    def tolerance(self) -> float:
        return DEFAULT_RTOL if self.rtol is None else float(self.rtol)

    @property
    def time_step(self) -> float:
        """The fixed step (or, adaptive, the largest step the sampling allows)."""
        if self.dt is not None:
            return float(self.dt)
        return self.sampling_interval if self.adaptive else DEFAULT_DT[self.integrator]

    @property
    def sampling_interval(self) -> float:
        if self.output_interval is None:
            # the solver's macro step is two fixed steps (main) and one double step (shadow)
            fixed = DEFAULT_DT[self.integrator] if self.integrator != "implicit" else 0.0
            return min(self.t_end, max(self.t_end / 100.0, 2.0 * (self.dt or fixed)))
        return float(self.output_interval)

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def field_names(cls) -> tuple:
        return tuple(f.name for f in fields(cls))

    def validate(self) -> "SimulationConfig":
        """Raise ``ConfigError`` for the first invalid field; return ``self`` when valid."""
        self._validate_kinds()
        self._validate_physics()
        self._validate_stepping()
        self._validate_sampling()
        self._validate_scene()
        self._validate_randomness()
        self._validate_thermal()
        self._validate_repulsion()
        self._validate_cloud()
        return self

    def _validate_repulsion(self) -> None:
        if self.repulsion != "implicit":
            return
        if self.contact != "repel":
            raise ConfigError("repulsion", f"implicit is for contact 'repel' (got contact "
                                           f"{self.contact!r})")
        if self.integrator != "implicit" or self.kT > 0:
            raise ConfigError("repulsion", "implicit is for the deterministic implicit scheme "
                                           f"(got integrator {self.integrator!r}, kT {self.kT:g})")

    def _validate_thermal(self) -> None:
        if not isinstance(self.no_field, bool):
            raise ConfigError("no_field", f"must be true or false (got {self.no_field!r})")
        if isinstance(self.kT, bool) or not isinstance(self.kT, (int, float)) \
                or not math.isfinite(self.kT) or not 0.0 <= self.kT <= MAX_KT:
            raise ConfigError("kT", f"must be a number in [0, {MAX_KT:g}] F_e L (got {self.kT!r})")
        if self.kT == 0.0:
            return
        if self.mobility == "oseen":
            raise ConfigError("kT", "thermal noise needs a positive-definite mobility and Oseen "
                                    "is indefinite below about 1.4 b: use --mobility rpy or none")
        if self.integrator != "implicit":
            raise ConfigError("kT", f"Brownian dynamics is overdamped: use the implicit "
                                    f"integrator (got {self.integrator!r})")
        if self.pin_separation:
            raise ConfigError("kT", "the pinned separation is not implemented with noise")
        if self.solver == "krylov":
            raise ConfigError("solver", "kT > 0 draws its noise through a Cholesky factor of the "
                                        "dense mobility: not with --solver krylov (a Lanczos "
                                        "square root is not implemented)")
        if self.order != 1:
            raise ConfigError("order", "kT > 0 takes first-order steps (BDF2 with noise is not a "
                                       "standard scheme): give --order 1 or leave it unset")
        if self.dt is None:
            raise ConfigError("dt", "kT > 0 takes fixed steps (the adaptive controller assumes a "
                                    "smooth path): give --dt")

    def _validate_cloud(self) -> None:
        cloud = self.scene == "cloud"
        for name in ("filaments", "radius", "initial"):
            if getattr(self, name) is not None and not cloud:
                raise ConfigError(name, f"is for scene 'cloud' only (got scene {self.scene!r})")
        if not cloud:
            return
        if self.filaments is not None and (
                isinstance(self.filaments, bool) or not isinstance(self.filaments, int)
                or not 1 <= self.filaments <= MAX_FILAMENTS):
            raise ConfigError("filaments", f"must be an integer in [1, {MAX_FILAMENTS}] "
                                           f"(got {self.filaments!r})")
        if self.radius is not None:
            _in_range("radius", self.radius, *RADIUS_RANGE)
        if self.initial is not None:
            self._validate_initial()
            return
        if self.filaments is None:
            raise ConfigError("filaments", f"scene 'cloud' needs the number of filaments, in "
                                           f"[1, {MAX_FILAMENTS}] (or an initial file)")
        if self.radius is None:
            raise ConfigError("radius", "scene 'cloud' needs the cloud radius R in L, in "
                                        f"[{RADIUS_RANGE[0]:g}, {RADIUS_RANGE[1]:g}] (or an "
                                        "initial file)")
        fraction = cloud_volume_fraction(self.filaments, self.N, 1.0, float(self.radius))
        if fraction > CLOUD_MAX_VOLUME_FRACTION:
            smallest = ((self.filaments * self.N) ** (1 / 3) * 0.5 / (self.N - 1)
                        / CLOUD_MAX_VOLUME_FRACTION ** (1 / 3) - 0.5 - 0.5 / (self.N - 1))
            raise ConfigError("radius", f"{self.filaments} filaments of {self.N} beads cannot "
                                        f"be packed in radius {self.radius:g} L: bead volume "
                                        f"fraction {fraction:.3g} > "
                                        f"{CLOUD_MAX_VOLUME_FRACTION:g}; give radius > "
                                        f"{max(smallest, 0.0):.3g} L or fewer filaments")

    def _validate_initial(self) -> None:
        import os

        import numpy as np

        from ..model.contacts import closest_pair

        path = self.initial
        if not isinstance(path, str) or not path:
            raise ConfigError("initial", f"must be the path of an .npy or .h5 file "
                                         f"(got {path!r})")
        if not os.path.isfile(path):
            raise ConfigError("initial", f"{path}: no such file")
        try:
            beads = read_initial(path)
        except Exception as error:  # noqa: BLE001 (any unreadable file is the user's input)
            raise ConfigError("initial", f"{path}: not readable as .npy or as .h5 with dataset "
                                         f"/{INITIAL_DATASET} ({type(error).__name__}: "
                                         f"{error})".replace("\n", " ")) from None
        if beads.ndim != 3 or beads.shape[2] != 3 or beads.shape[0] < 1:
            raise ConfigError("initial", f"{path}: positions must have shape (M, N, 3) "
                                         f"(got {beads.shape})")
        M, N = beads.shape[0], beads.shape[1]
        if not 3 <= N <= MAX_BEADS_PER_FILAMENT:
            raise ConfigError("initial", f"{path}: N = {N} beads per filament, must be in "
                                         f"[3, {MAX_BEADS_PER_FILAMENT}]")
        if N != self.N:
            raise ConfigError("initial", f"{path}: holds N = {N} beads per filament, the "
                                         f"config N = {self.N}: give N = {N}")
        if not 1 <= M <= MAX_FILAMENTS:
            raise ConfigError("initial", f"{path}: M = {M} filaments, must be in "
                                         f"[1, {MAX_FILAMENTS}]")
        if self.filaments is not None and self.filaments != M:
            raise ConfigError("filaments", f"the initial file holds {M} filaments "
                                           f"(got {self.filaments})")
        if not np.all(np.isfinite(beads)):
            raise ConfigError("initial", f"{path}: positions must be finite")
        b = 1.0 / (N - 1)
        bonds = np.linalg.norm(np.diff(beads, axis=1), axis=2)
        worst = float(np.max(np.abs(bonds / b - 1.0)))
        if worst > INITIAL_BOND_RTOL:
            raise ConfigError("initial", f"{path}: bond lengths must be L/(N-1) = {b:.6g} L "
                                         f"within {INITIAL_BOND_RTOL:g} relative (worst "
                                         f"{worst:.3g})")
        flat = np.ascontiguousarray(beads.reshape(M * N, 3))
        distance, i, j = closest_pair(flat, M, N, b)
        if distance < b:
            raise ConfigError("initial", f"{path}: beads {i} and {j} (filaments {i // N}, "
                                         f"{j // N}) are {distance:.4g} L apart, closer than "
                                         f"contact 2a = {b:.4g} L")

    def _validate_randomness(self) -> None:
        if isinstance(self.perturbation, bool) or not isinstance(self.perturbation, (int, float)) \
                or not 0.0 <= self.perturbation <= MAX_PERTURBATION:
            raise ConfigError("perturbation", f"must be a number in [0, {MAX_PERTURBATION:g}] L "
                                              f"(got {self.perturbation!r})")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) \
                or not 0 <= self.seed <= MAX_SEED:
            raise ConfigError("seed", f"must be an integer in [0, 2^63 - 1] (got {self.seed!r})")

    def _validate_kinds(self) -> None:
        _choice("scene", self.scene, tuple(SCENES))
        _choice("mobility", self.mobility, tuple(MOBILITY_KINDS))
        _choice("integrator", self.integrator, INTEGRATOR_NAMES)
        _choice("contact", self.contact, CONTACT_MODES)
        _choice("trajectory", self.trajectory, TRAJECTORY_MODES)
        _choice("solver", self.solver, SOLVERS)
        _choice("summation", self.summation, SUMMATIONS)
        _choice("repulsion", self.repulsion, REPULSION_MODES)
        if self.summation == "fmm":
            from ..model.summation import FMM_MISSING, fmm_available
            if self.solver == "dense":
                raise ConfigError("summation", "fmm sums the products of the Krylov solver: "
                                               "not with --solver dense")
            if not fmm_available():
                raise ConfigError("summation", FMM_MISSING)
        if self.solver == "krylov" and self.integrator != "implicit":
            raise ConfigError("solver", f"krylov is for the implicit scheme only (got "
                                        f"integrator {self.integrator!r})")
        if not isinstance(self.N, int) or isinstance(self.N, bool):
            raise ConfigError("N", f"must be an integer in [3, {MAX_BEADS_PER_FILAMENT}] "
                                   f"(got {self.N!r})")
        if not 3 <= self.N <= MAX_BEADS_PER_FILAMENT:
            raise ConfigError("N", f"must be in [3, {MAX_BEADS_PER_FILAMENT}] (got {self.N})")

    def _validate_physics(self) -> None:
        for name, (low, high) in RANGES.items():
            value = getattr(self, name)
            if value is not None:
                _in_range(name, value, low, high)

    def _validate_stepping(self) -> None:
        if self.dt is not None:
            _positive("dt", self.dt)
            if self.dt > self.t_end:
                raise ConfigError("dt", f"must be <= t_end = {self.t_end:g} (got {self.dt:g})")
        if not self.error_estimate and self.adaptive:
            raise ConfigError("error_estimate", "adaptive steps need the error estimate: "
                                                "give a fixed dt to switch it off")
        if self.rtol is not None:
            if self.integrator != "implicit":
                raise ConfigError("rtol", f"the {self.integrator} scheme takes fixed steps: "
                                          "give dt, not rtol")
            if self.dt is not None:
                raise ConfigError("rtol", "give either dt (fixed steps) or rtol (adaptive), "
                                          "not both")
            _positive("rtol", self.rtol)
            if not 1e-10 <= self.rtol <= 0.1:
                raise ConfigError("rtol", f"must be in [1e-10, 0.1] (got {self.rtol:g})")
        if not isinstance(self.order, int) or isinstance(self.order, bool) \
                or self.order not in (1, 2):
            raise ConfigError("order", f"must be 1 (backward Euler) or 2 (BDF2) "
                                       f"(got {self.order!r})")
        if self.order != 2 and self.integrator != "implicit":
            raise ConfigError("order", f"is for the implicit scheme only (the {self.integrator} "
                                       f"scheme is first order; got {self.order})")

    def _validate_sampling(self) -> None:
        if self.dt is not None and self.t_end / self.dt > MAX_STEPS:
            raise ConfigError("dt", f"must be >= t_end / {MAX_STEPS:.0e} = "
                                    f"{self.t_end / MAX_STEPS:.3g} (got {self.dt:g}: "
                                    f"{self.t_end / self.dt:.3g} steps)")
        if self.output_interval is not None:
            _positive("output_interval", self.output_interval)
            if self.output_interval > self.t_end:
                raise ConfigError("output_interval",
                                  f"must be <= t_end = {self.t_end:g} "
                                  f"(got {self.output_interval:g})")
        if self.t_end / self.sampling_interval > MAX_SAMPLES:
            raise ConfigError("output_interval",
                              f"must be >= t_end / {MAX_SAMPLES:.0e} = "
                              f"{self.t_end / MAX_SAMPLES:.3g} (got {self.sampling_interval:g}: "
                              f"{self.t_end / self.sampling_interval:.3g} samples)")
        if self.sampling_interval < self.time_step * (1 - 1e-12):
            raise ConfigError("output_interval",
                              f"must be >= dt = {self.time_step:g} "
                              f"(got {self.sampling_interval:g})")

    def _validate_scene(self) -> None:
        scene = SCENES[self.scene]
        if self.scene == "cloud" and (self.d is not None or self.pin_separation):
            raise ConfigError("d" if self.d is not None else "pin_separation",
                              "scene 'cloud' takes no d and no pin_separation")
        if isinstance(self.tilt, bool) or not isinstance(self.tilt, (int, float)) \
                or not abs(self.tilt) <= 1.5:
            raise ConfigError("tilt", f"must be a number in [-1.5, 1.5] rad (got {self.tilt!r})")
        if self.tilt != 0.0 and self.scene != "single":
            raise ConfigError("tilt", f"a tilted start is for scene 'single' only "
                                      f"(got scene {self.scene!r})")
        if not scene.needs_distance:
            if self.d is not None:
                raise ConfigError("d", f"scene {self.scene!r} has one filament: give no d")
            if self.pin_separation:
                raise ConfigError("pin_separation",
                                  f"scene {self.scene!r} has one filament: nothing to pin")
            return
        if self.d is None:
            raise ConfigError("d", f"scene {self.scene!r} needs the distance d (in L)")
        _positive("d", self.d)
        contact_distance = self.L / (self.N - 1)  # 2a: beads of radius a = b/2 touch
        if self.d <= contact_distance:
            raise ConfigError("d", f"must be > 2a = L/(N-1) = {contact_distance:.4g} L, "
                                   f"else beads overlap at t = 0 (got {self.d:g})")

    def build(self):
        """``(system, scene, initial_positions)`` of a config that ``validate()`` has passed.

        Nothing is checked here: an invalid config gives undefined results, not ``ConfigError``.
        """
        from .randomness import generator, perturb_initial_positions

        rng = None
        if self.scene == "cloud":
            scene, positions, rng = self._build_cloud()
        else:
            scene = SCENES[self.scene]
            positions = scene.initial_positions(self.N, self.L, self.d, float(self.tilt))
        if self.perturbation > 0.0:
            # one stream for the whole start: a cloud's placement, then the perturbation
            positions = perturb_initial_positions(positions, scene.n_fil, self.N, float(self.L),
                                                  float(self.perturbation),
                                                  rng or generator(self, "initial"))
        separation = (0.0, 0.0, 0.0)
        if scene.needs_distance:
            centres = positions.reshape(2, self.N, 3).mean(axis=1)
            separation = tuple(float(x) for x in centres[1] - centres[0])
        system = FilamentSystem(
            n_fil=scene.n_fil, N=self.N, B=float(self.B), L=float(self.L),
            gamma0=float(self.gamma0), force=self.force, mobility=self.mobility,
            pin_separation=bool(self.pin_separation), separation_target=separation,
            bead_mass=self.bead_mass, kT=float(self.kT), no_field=bool(self.no_field))
        if self.contact == "repel":
            stiffness = self.steric_strength * system.total_force / self.N / system.a
            system = dataclasses.replace(system, steric_stiffness=float(stiffness), _cache={})
        return system, scene, positions

    @property
    def n_filaments(self) -> int:
        """Filaments of this config (a cloud from an ``initial`` file: its ``M``)."""
        if self.scene != "cloud":
            return SCENES[self.scene].n_fil
        if self.filaments is not None:
            return int(self.filaments)
        return int(read_initial(self.initial).shape[0]) if self.initial else 0

    def _build_cloud(self):
        """``(scene, positions, rng)`` of scene ``cloud``: the file's beads, or a random
        placement (``scenes.cloud_positions``) from the ``initial`` stream (returned, so that
        a perturbation continues it)."""
        import numpy as np

        from .randomness import generator

        L = float(self.L)
        if self.initial is not None:
            beads = read_initial(self.initial)
            M = beads.shape[0]
            radius = self.radius
            if radius is None:
                centres = beads.mean(axis=1)
                radius = float(np.max(np.linalg.norm(centres - centres.mean(axis=0), axis=1)))
            return cloud_scene(M, radius), beads.reshape(-1, 3) * L, None
        rng = generator(self, "initial")
        try:
            positions = cloud_positions(self.filaments, self.N, L, float(self.radius), rng)
        except PackingError as error:
            fraction = cloud_volume_fraction(self.filaments, self.N, 1.0, float(self.radius))
            raise ConfigError("radius", f"random placement failed: {error} (bead volume "
                                        f"fraction {fraction:.3g}; random placement of rods "
                                        f"jams far below {CLOUD_MAX_VOLUME_FRACTION:g}): give "
                                        f"a larger radius or fewer filaments") from None
        return cloud_scene(self.filaments, float(self.radius)), positions, rng


def _choice(field: str, value, allowed: tuple) -> None:
    if value not in allowed:
        raise ConfigError(field, f"must be one of {', '.join(map(str, allowed))} (got {value!r})")


def _in_range(field: str, value, low: float, high: float) -> None:
    _positive(field, value)
    if not low <= value <= high:
        raise ConfigError(field, f"must be in [{low:g}, {high:g}] (got {value!r})"
                          + RANGE_REASONS.get(field, ""))


def _positive(field: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(field, f"must be a number > 0 (got {value!r})")
    if not math.isfinite(value) or value <= 0:
        raise ConfigError(field, f"must be a finite number > 0 (got {value!r})")

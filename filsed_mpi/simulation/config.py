"""The parameters of one simulation, their defaults, and their validation.

``SimulationConfig`` is what a user (CLI) or a sweep task asks for, in user units (times in
``tau_c``). Its fields, with their units, choices, option help and identity defaults, are
declared once in ``fields.FIELDS`` (their meaning: the ``fields`` module docstring).
``validate()`` checks everything before any work starts and raises ``ConfigError`` naming the
field and its allowed range; ``Simulation`` calls it once. ``build()`` turns a validated config
into the physics (``FilamentSystem``), the scene and the initial beads, and does not check
again. What depends on the scene (its defaults, its own fields' checks, its start) the scene
says (``scenes.Scene``).
"""
import dataclasses
import math
from dataclasses import asdict, dataclass, fields

from .system import FilamentSystem
from . import suspension  # noqa: F401  (registers scene "suspension")
from .scenes import (CLOUD_MAX_VOLUME_FRACTION, DEFAULT_CLOUD_RTOL, INITIAL_BOND_RTOL,  # noqa: F401
                     MAX_FILAMENTS, RADIUS_RANGE, SCENES, Scene)
from .fields import (CONTACT_MODES, INTEGRATOR_NAMES, MAX_BEADS_PER_FILAMENT,  # noqa: F401
                     FIELD, FIELDS, IDENTITY_OPTIONAL, RANGES, REPULSION_MODES, SOLVERS,
                     SUMMATIONS, TRAJECTORY_MODES, config_fields)
from .validation import ConfigError, choice, in_range, is_number, positive

#: Deepest onset ramp of the repulsion, in a (``steric_ramp``): one radius of overlap.
MAX_STERIC_RAMP = 1.0
#: Largest initial perturbation, in L: beyond it the start is no longer a perturbed straight
#: filament (and pairs at d = 0.2 start in contact).
MAX_PERTURBATION = 0.1
MAX_SEED = 2**63 - 1
#: Largest thermal energy, in F_e L (Peclet number 1/kT down to 1e-3).
MAX_KT = 1e3

#: With noise the steric repulsion is at least ``THERMAL_STERIC kT / a^2`` stiff: rms thermal
#: overlap <= 0.32 a, explicit steps stable to ``dt ~ 0.0125 tau_b`` (docs/thermal.md).
THERMAL_STERIC = 20.0

#: Noise without ``dt``: ``THERMAL_ACCURACY / THERMAL_BIAS_PER_DT`` bond diffusion times
#: ``tau_b``, at most ``THERMAL_MAX_DT`` tau_c (``thermal_time_step``; the weak error of the
#: bond correlation is ``~1.5 dt / tau_b``, docs/thermal.md section 4).
THERMAL_ACCURACY = 0.01
THERMAL_BIAS_PER_DT = 1.5
THERMAL_MAX_DT = 1e-3


def bond_diffusion_time(N: int, kT: float) -> float:
    """``tau_b = gamma0 b^2 / kT`` in ``tau_c`` (kT in ``F_e L``): with ``b = L/(N-1)``,
    ``gamma0 = 3 pi eta b`` and ``tau_c = L xi_perp / F_e``, ``xi_perp = 4 pi eta L / ln(L/b)``,
    it is ``3 ln(N - 1) / (4 kT (N - 1)^3)``, whatever ``L``, ``gamma0`` and ``F_e``."""
    return 3.0 * math.log(N - 1) / (4.0 * kT * (N - 1) ** 3)


def thermal_time_step(N: int, kT: float, t_end: float) -> float:
    """The step a noisy run takes without ``dt``: ``THERMAL_ACCURACY / THERMAL_BIAS_PER_DT``
    ``tau_b``, at most ``THERMAL_MAX_DT`` and ``t_end`` (tau_c)."""
    return min(THERMAL_ACCURACY / THERMAL_BIAS_PER_DT * bond_diffusion_time(N, kT),
               THERMAL_MAX_DT, t_end)


#: Fixed time steps in tau_c: the inertial scheme's is the paper's 1e-6 (docs/model.md §4.1);
#: the implicit scheme steps adaptively unless given a dt.
DEFAULT_DT = {"implicit": 0.01, "inertial": 1e-6, "explicit": 1e-7}
#: Local error tolerance of the adaptive implicit scheme (see ``stepping.StepController`` for
#: the norm); chosen so that A and v come out good to about 1e-4 relative (docs/numerics.md,
#: "Adaptive step control"; the ``convergence`` command).
DEFAULT_RTOL = 1e-4


#: Most fixed steps one run may take (t_end / dt), and most samples it may store.
MAX_STEPS = 1e9
MAX_SAMPLES = 1e6


def _hold_tuples(config) -> None:
    """A field of several numbers (``box``) given as a list or tuple holds a tuple of floats."""
    for f in FIELDS:
        value = getattr(config, f.name)
        if f.nargs and isinstance(value, (list, tuple)) and all(is_number(x) for x in value):
            object.__setattr__(config, f.name, tuple(float(x) for x in value))


def _scene_fields() -> tuple:
    """The fields some scene owns (``Scene.fields``), unset (``None``) outside it."""
    return tuple(name for scene in SCENES.values() for name in scene.fields)


def _validate_repulsion(self) -> None:
    """The onset ramp and the implicit repulsion's needs (a config ``self``)."""
    if isinstance(self.steric_ramp, bool) or not is_number(self.steric_ramp) \
            or not 0.0 <= self.steric_ramp <= MAX_STERIC_RAMP:
        raise ConfigError("steric_ramp", f"must be a number in [0, {MAX_STERIC_RAMP:g}] a "
                                         f"(got {self.steric_ramp!r})")
    if self.steric_ramp > 0.0 and self.contact != "repel":
        raise ConfigError("steric_ramp", f"shapes the repulsion of contact 'repel' (got contact "
                                         f"{self.contact!r})")
    if self.repulsion != "implicit":
        return
    if self.contact != "repel":
        raise ConfigError("repulsion", f"implicit is for contact 'repel' (got contact "
                                       f"{self.contact!r})")
    if self.integrator != "implicit" or self.thermal:
        raise ConfigError("repulsion", "implicit is for the deterministic implicit scheme "
                                       f"(got integrator {self.integrator!r}, kT {self.kT:g})")


def _validate_randomness(self) -> None:
    """The perturbation and the seed (a config ``self``)."""
    if isinstance(self.perturbation, bool) or not isinstance(self.perturbation, (int, float)) \
            or not 0.0 <= self.perturbation <= MAX_PERTURBATION:
        raise ConfigError("perturbation", f"must be a number in [0, {MAX_PERTURBATION:g}] L "
                                          f"(got {self.perturbation!r})")
    if isinstance(self.seed, bool) or not isinstance(self.seed, int) \
            or not 0 <= self.seed <= MAX_SEED:
        raise ConfigError("seed", f"must be an integer in [0, 2^63 - 1] (got {self.seed!r})")


@dataclass(frozen=True)
class SimulationConfig(config_fields()):
    """One simulation: the fields of ``fields.FIELDS`` (lengths in ``L``, times in ``tau_c``,
    docs/model.md §3; each field's meaning: the ``fields`` module docstring).

    Fields left unset (``None``) that the run needs are resolved when the config is made, so
    that every identity holds what ran: ``order`` (2, or 1 for a thermal run on the implicit
    scheme), and by the scene (``scenes.Scene.defaults``) ``contact``, ``mobility``,
    ``repulsion`` and, for a cloud, ``rtol``.
    """

    def __post_init__(self):
        _hold_tuples(self)
        if self.order is None:
            object.__setattr__(self, "order",
                               1 if self.thermal and self.integrator == "implicit" else 2)
        for name, value in self.scene_type.defaults(self):
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)

    @property
    def thermal(self) -> bool:
        """Thermal noise (``kT > 0``): Brownian dynamics, docs/thermal.md."""
        return is_number(self.kT) and self.kT > 0

    @property
    def initial_positions(self):
        """The beads ``(M, N, 3)`` in L of the ``initial`` file, once read (``store.initial``
        hands them over, ``with_initial_positions``); ``None`` before."""
        return self.__dict__.get("_initial_positions")

    @property
    def initial_sha256(self):
        """SHA-256 (hex) of the ``initial`` file's bytes, once read (``store.initial``); part
        of a task's identity (``sweep.spec.canonical_json``); ``None`` before."""
        return self.__dict__.get("_initial_sha256")

    def with_initial_positions(self, beads, sha256=None) -> "SimulationConfig":
        """This config holding ``beads``, its ``initial`` file's content, and ``sha256``, the
        digest of that file's bytes: not fields, so equality and ``as_dict`` stay those of the
        path; the digest joins the task's identity."""
        config = dataclasses.replace(self)
        object.__setattr__(config, "_initial_positions", beads)
        object.__setattr__(config, "_initial_sha256", sha256)
        return config

    @property
    def scene_type(self) -> Scene:
        """The scene this config names (the plain ``Scene`` defaults for an unknown name,
        which ``validate()`` refuses)."""
        return SCENES.get(self.scene) or Scene(str(self.scene), 1, "", ())

    @property
    def adaptive(self) -> bool:
        """Adaptive steps: the implicit scheme without a fixed ``dt`` and without noise."""
        return self.integrator == "implicit" and self.dt is None and not self.thermal

    @property
    def noise_sets_the_step(self) -> bool:
        """Noise without dt nor rtol: the step is ``thermal_time_step`` (dt stays None)."""
        return self.thermal and self.dt is None and self.rtol is None and self.integrator == "implicit"

    @property
    def tolerance(self) -> float:
        return DEFAULT_RTOL if self.rtol is None else float(self.rtol)

    @property
    def time_step(self) -> float:
        """The fixed step (or, adaptive, the largest step the sampling allows)."""
        if self.dt is not None:
            return float(self.dt)
        if self.noise_sets_the_step:
            return thermal_time_step(int(self.N), float(self.kT), float(self.t_end))
        return self.sampling_interval if self.adaptive else DEFAULT_DT[self.integrator]

    @property
    def sampling_interval(self) -> float:
        if self.output_interval is None:
            # the solver's macro step is two fixed steps (main) and one double step (shadow)
            fixed = DEFAULT_DT[self.integrator] if self.integrator != "implicit" else 0.0
            if self.noise_sets_the_step:
                fixed = self.time_step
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
        self.scene_type.validate(self)
        _validate_randomness(self)
        self._validate_thermal()
        _validate_repulsion(self)
        self.scene_type.validate_fields(self)
        return self

    def _validate_thermal(self) -> None:
        if not isinstance(self.no_field, bool):
            raise ConfigError("no_field", f"must be true or false (got {self.no_field!r})")
        if isinstance(self.kT, bool) or not isinstance(self.kT, (int, float)) \
                or not math.isfinite(self.kT) or not 0.0 <= self.kT <= MAX_KT:
            raise ConfigError("kT", f"must be a number in [0, {MAX_KT:g}] F_e L (got {self.kT!r})")
        if not self.thermal:
            return
        if self.mobility == "oseen":
            raise ConfigError("kT", "thermal noise needs a positive-definite mobility and Oseen "
                                    "is indefinite below about 1.4 b: use --mobility rpy or none")
        if self.integrator != "implicit":
            raise ConfigError("kT", f"Brownian dynamics is overdamped: use the implicit "
                                    f"integrator (got {self.integrator!r})")
        if self.pin_separation:
            raise ConfigError("kT", "the pinned separation is not implemented with noise")
        if self.order != 1:
            raise ConfigError("order", "kT > 0 takes first-order steps (BDF2 with noise is not a "
                                       "standard scheme): give --order 1 or leave it unset")
        if self.dt is None and not self.noise_sets_the_step:
            raise ConfigError("dt", "kT > 0 takes fixed steps (the adaptive controller assumes a "
                                    "smooth path): give --dt, or neither --dt nor --rtol for "
                                    "the step the noise sets (docs/thermal.md)")

    def _validate_kinds(self) -> None:
        for f in FIELDS:
            if f.choices is not None and not (f.default is None and getattr(self, f.name) is None
                                              and f.name in _scene_fields()):
                choice(f.name, getattr(self, f.name), f.allowed())
        if self.summation == "fmm":
            from ..model.summation import FMM_MISSING, fmm_available
            if self.solver in ("dense", "dense-reuse"):
                raise ConfigError("summation", "fmm sums the products of the Krylov solver: "
                                               f"not with --solver {self.solver}")
            if not fmm_available():
                raise ConfigError("summation", FMM_MISSING)
        if self.solver == "krylov" and self.integrator != "implicit":
            raise ConfigError("solver", f"krylov is for the implicit scheme only (got "
                                        f"integrator {self.integrator!r})")
        if self.solver == "dense-reuse" and (self.integrator != "implicit" or self.kT):
            raise ConfigError("solver", "dense-reuse is for the deterministic implicit scheme "
                                        f"only (got integrator {self.integrator!r}, kT "
                                        f"{self.kT:g})")
        if not isinstance(self.N, int) or isinstance(self.N, bool):
            raise ConfigError("N", f"must be an integer in [3, {MAX_BEADS_PER_FILAMENT}] "
                                   f"(got {self.N!r})")
        if not 3 <= self.N <= MAX_BEADS_PER_FILAMENT:
            raise ConfigError("N", f"must be in [3, {MAX_BEADS_PER_FILAMENT}] (got {self.N})")

    def _validate_physics(self) -> None:
        for name, (low, high) in RANGES.items():
            value = getattr(self, name)
            if value is not None:
                in_range(name, value, low, high, FIELD[name].range_reason)

    def _validate_stepping(self) -> None:
        if self.dt is not None:
            positive("dt", self.dt)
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
            if self.thermal:
                raise ConfigError("rtol", "kT > 0 takes fixed steps: give dt, or neither dt "
                                          "nor rtol for the step the noise sets")
            positive("rtol", self.rtol)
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
            positive("output_interval", self.output_interval)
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

    def build(self):
        """``(system, scene, initial_positions)`` of a config that ``validate()`` has passed.

        Nothing is checked here: an invalid config gives undefined results, not ``ConfigError``.
        """
        from .randomness import generator, perturb_initial_positions

        scene, positions, rng = self.scene_type.start(self, lambda: generator(self, "initial"))
        if self.perturbation > 0.0:
            # one stream for the whole start: a cloud's placement, then the perturbation
            positions = perturb_initial_positions(positions, scene.n_fil, self.N, float(self.L),
                                                  float(self.perturbation),
                                                  rng or generator(self, "initial"))
        separation = (0.0, 0.0, 0.0)
        if scene.needs_distance:
            centres = positions.reshape(2, self.N, 3).mean(axis=1)
            separation = tuple(float(x) for x in centres[1] - centres[0])
        box = getattr(scene, "box", None) or None
        system = FilamentSystem(
            n_fil=scene.n_fil, N=self.N, B=float(self.B), L=float(self.L),
            gamma0=float(self.gamma0), force=self.force, mobility=self.mobility,
            pin_separation=bool(self.pin_separation), separation_target=separation,
            bead_mass=self.bead_mass, kT=float(self.kT), no_field=bool(self.no_field),
            box=None if box is None else tuple(float(x) * float(self.L) for x in box))
        if self.contact == "repel":
            stiffness = self.steric_strength * system.total_force / self.N / system.a
            if self.thermal:  # thermal kicks must not push beads through: k >= c kT / a^2
                stiffness = max(stiffness, THERMAL_STERIC * system.thermal_energy / system.a**2)
            system = dataclasses.replace(system, steric_stiffness=float(stiffness),
                                         steric_ramp=float(self.steric_ramp) * system.a,
                                         _cache={})
        return system, scene, positions

    @property
    def n_filaments(self) -> int:
        """Filaments of this config (a cloud from an ``initial`` file: its ``M``)."""
        return self.scene_type.filament_count(self)

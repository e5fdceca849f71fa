"""The field registry: every ``SimulationConfig`` field declared once (``FIELDS``).

Each :class:`Field` says the field's type and default, its unit (docs/model.md §3; ``"1"`` for
numbers without a dimension, choices and flags; ``"sim"`` for the simulation units that ``L``,
``gamma0``, ``force`` and the bead mass are given in), its choices, its ``simulate`` option
(group, help text), its identity default, whether it is numerics or physics, and whether it is
a sweep axis and how it shows in a task's label. Everything else is generated from it:

- ``config.SimulationConfig``'s fields (``config_fields``: the dataclass base it extends);
- the ``simulate`` options (``__main__``, from ``cli_fields``; the default shown is the field's
  default, ``None`` where the config resolves it);
- ``IDENTITY_OPTIONAL``: fields added after the first sweeps were run, with the default under
  which they are left out of a task's identity (``sweep.spec.task_identity``) and of the seeded
  generator's key (``randomness.parameter_key``), so adding a field changes neither;
- ``NUMERICS_FIELDS``: how a run is integrated, not what is simulated (``randomness``);
- ``FIELD_UNITS`` / ``unit_of``: the run file's ``/parameters`` units (``store.runfile``) and the
  config columns of the results table (``analysis.table``);
- ``SWEEP_AXES`` and the task label (``label``) of ``sweep.spec``.

Adding a config field: one ``Field`` here (at its default the old identities hold when it has
an ``identity`` default) and its test; its validation, if more than its choices, goes to
``config.validate()`` or to the scene that owns it (``scenes.Scene.fields``).

The fields
----------

What each field means (its unit, choices and option help are in ``FIELDS``).

scene : {"single", "I", "II", "III", "cloud"}
    docs/model.md §5; docs/clouds.md (``scenes.SCENES``).
B : float
    Flexibility ``F_e L^2 / kappa``, > 0.
d : float or None
    Starting distance of the closest beads of the two filaments (two-filament scenes only).
N, L, gamma0, force, bead_mass
    See ``system.FilamentSystem``.
mobility : {"oseen", "rpy", "none"} or None
    See ``system.FilamentSystem``. ``None`` (default) is resolved when the config is made:
    ``oseen`` (the paper's) for every scene but ``cloud``, ``rpy`` for a cloud
    (``scenes.CloudScene.defaults``), whose touching beads Oseen cannot hold.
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
    ``repel`` for scene ``cloud`` and for a one-filament scene with noise (``kT > 0``; its
    stiffness then at least ``config.THERMAL_STERIC kT / a^2``), ``stop`` for every other
    (so a config of the paper scenes holds ``"stop"`` as before).
steric_strength : float
    Stiffness ``k`` of that repulsion in units of ``(F_e / N) / a``: one bead's share of
    the external force pushes two beads into each other by ``a / steric_strength``
    (default 100: 1% of a radius).
steric_ramp : float
    Depth of the repulsion's onset ramp in units of ``a`` (``model.contacts.steric_magnitude``):
    the stiffness grows linearly from 0 at contact to ``k`` at this overlap, so the force is
    C^1 in the distance (0, the default: the hard onset, force ``k x`` from contact).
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
solver : {"dense", "krylov", "auto", "dense-reuse"}
    How the implicit scheme solves each step's saddle point: ``dense`` LU, ``krylov``
    (matrix-free GMRES, ``model.krylov``, to a tolerance tied to ``rtol``), or ``auto``
    (default): Krylov from ``integrators.implicit.KRYLOV_CROSSOVER_BEADS`` beads and
    ``KRYLOV_MIN_FILAMENTS`` filaments, dense otherwise (docs/numerics.md, "Many
    filaments: the Krylov step"). ``krylov`` is for the implicit scheme only. With noise
    (``kT > 0``) it chooses the square root of the mobility: ``krylov`` the Lanczos root
    (``model.lanczos``) with the matrix-free step (``model.brownian_products``), ``dense``
    the Cholesky factor, ``auto`` Lanczos from ``integrators.brownian.LANCZOS_CROSSOVER``
    beads, and always in a periodic box (docs/thermal.md, "Noise in a box").
    ``dense-reuse``: the dense saddle point's inverse kept over steps, each step solved by
    iterative refinement on it to the Krylov tolerance (``integrators.saddle.
    ReusedSaddlePoint``, docs/numerics.md "Small systems"); deterministic implicit runs only.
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
box : tuple of 3 floats or None
    Scene ``suspension`` (docs/suspensions.md): the edges ``(Lx, Ly, Lz)`` in L of the
    triply periodic box (RPY by spectral Ewald, ``model.ewald``). Given, or set from
    ``number_density`` when the config is made (then both are held and must agree).
number_density : float or None
    Scene ``suspension``: the dimensionless ``n L^3 = M L^3 / (Lx Ly Lz)`` (unit ``"1"``:
    filaments per ``L^3``); with ``filaments`` and ``aspect`` it sets the box.
aspect : tuple of 3 floats or None
    Scene ``suspension`` with ``number_density``: edge ratios of the box (``None``: a cube).
orientation : {"isotropic", "horizontal"} or None
    Scene ``suspension``: directions of the straight starting filaments, uniform on the
    sphere or in the horizontal plane (``None`` is resolved to ``isotropic``).
initial : str or None
    Scene ``cloud`` or ``suspension``: an ``.npy`` file, or an ``.h5`` file with the dataset
    ``/positions`` (or a run file: its ``/final/positions``, ``store.initial.RUN_DATASET``),
    of bead positions ``(M, N, 3)`` in L (N must equal ``N``; bonds
    ``L / (N - 1)`` to ``INITIAL_BOND_RTOL``; no non-bonded beads closer than ``2a``;
    finite). Replaces the random placement (``perturbation`` still applies). The path
    and the SHA-256 of the file's bytes are part of a task's identity (``store.initial``).
"""
import math
from dataclasses import dataclass, field as dataclass_field, make_dataclass

from ..model.mobility import MOBILITY_KINDS
from .validation import MAX_BEADS_PER_FILAMENT  # noqa: F401 (the range of N)

#: ``identity`` of a field that is always part of a task's identity.
ALWAYS = object()

INTEGRATOR_NAMES = ("implicit", "inertial", "explicit")
CONTACT_MODES = ("stop", "repel", "ignore")
#: Which samples' bead positions a run keeps (``SimulationConfig.trajectory``).
TRAJECTORY_MODES = ("every", "final", "none")
#: How the implicit step solves its saddle point (``SimulationConfig.solver``).
SOLVERS = ("dense", "krylov", "auto", "dense-reuse")
#: How the Krylov step sums its mobility products (``SimulationConfig.summation``).
SUMMATIONS = ("direct", "fmm", "auto")
#: How the steric repulsion enters the implicit step (``SimulationConfig.repulsion``).
REPULSION_MODES = ("explicit", "implicit")
#: Starting directions of a suspension's filaments (``SimulationConfig.orientation``).
ORIENTATIONS = ("isotropic", "horizontal")


def _scene_names():
    from . import suspension  # noqa: F401  (registers scene "suspension")
    from .scenes import SCENES

    return tuple(SCENES)


@dataclass(frozen=True)
class Field:
    """One config field (module docstring).

    ``range``: ``(low, high)`` of a number > 0 (``config.validate()``; ``range_reason`` ends
    its message). ``group``: the ``simulate`` option group (``"system"``, ``"numerics"``,
    ``"output"``) or ``None`` (no option). ``choices``: a tuple, or a function giving one
    (the scenes, registered after this module). ``cli_choices``: the option's choices where
    they differ (``order``).
    ``axis``: the ``[sweep]`` keys of its axis; ``sweep_only``: ``[run]`` may not set it.
    ``label``: ``format(value, config)`` of its part of a task's label (``""``: none);
    ``label_last`` puts it at the end (the seed).
    """

    name: str
    type: object
    default: object
    unit: str
    help: str = ""
    group: str | None = "system"
    numerics: bool = False
    choices: object = None
    range: tuple | None = None
    range_reason: str = ""
    cli_choices: tuple | None = None
    metavar: str | None = None
    identity: object = ALWAYS
    axis: tuple = ()
    sweep_only: bool = False
    label: object = None
    label_last: bool = False
    #: a field of several numbers (``box``: 3 edges): the option takes this many, the config
    #: holds them as a tuple of floats
    nargs: int | None = None

    def allowed(self) -> tuple | None:
        return self.choices() if callable(self.choices) else self.choices

    @property
    def option(self) -> str:
        return "--" + self.name.replace("_", "-")


def _given(template):
    return lambda value, config: template.format(value) if value is not None else ""


def _when(template):
    return lambda value, config: template.format(value) if value else ""


def peclet(kT) -> float:
    """The Peclet number ``Pe = F_e L / kT = 1/kT`` of ``kT`` in ``F_e L`` (``inf`` for 0)."""
    return math.inf if not kT else 1.0 / float(kT)


def thermal_energy(Pe) -> float:
    """``kT = 1/Pe`` in ``F_e L`` of a Peclet number (``0`` for ``inf``: no noise)."""
    return 0.0 if math.isinf(Pe) else 1.0 / Pe


FIELDS = (
    Field("scene", str, "single", "1", "geometry (docs/model.md §5)", choices=_scene_names,
          axis=("scenes",), sweep_only=True, label=lambda value, config: value),
    Field("B", float, 100.0, "1",
          "flexibility F_e L^2/kappa, in [1e-6, 1e7]; reliable for B >= 1e-3 at the default "
          "rtol (below, the result is at round-off and the run ends 'inaccurate' by its own "
          "error estimate)", axis=("B",), sweep_only=True, label=_given("-B{:g}"),
          range=(1e-6, 1e7), range_reason="; for B < 1e-3 the result is at round-off (runs end "
                                           "'inaccurate' below about 1e-4)"),
    Field("d", float | None, None, "L",
          "distance of the closest beads of the two filaments at t=0, in L; > 2a = L/(N-1); "
          "two-filament scenes only", axis=("d",), sweep_only=True, label=_given("-d{:g}")),
    Field("N", int, 30, "1", "beads per filament, 3..1000"),
    Field("L", float, 1.0, "sim", "contour length, > 0", range=(1e-6, 1e6)),
    Field("gamma0", float, 5.0, "sim", "bead friction 6 pi eta a, > 0", range=(1e-6, 1e6)),
    Field("force", float | None, None, "sim",
          "total force F_e on one filament, > 0; only sets the clock (unset: the F_e that makes "
          "tau_c one time unit)", range=(1e-12, 1e12)),
    Field("mobility", str | None, None, "1",
          "hydrodynamic interaction (docs/model.md §2); unset: oseen (the paper's), rpy for "
          "scene cloud (touching beads)", choices=tuple(MOBILITY_KINDS)),
    Field("pin_separation", bool, False, "1",
          "hold the centres of mass at their initial separation", axis=("pin_separation",),
          sweep_only=True, label=_when("-pinned")),
    Field("tilt", float, 0.0, "rad",
          "initial angle of a single filament in the x-z plane, rad, in [-1.5, 1.5] (0: "
          "perpendicular to the field)"),
    Field("integrator", str, "implicit", "1",
          "implicit (overdamped, adaptive), inertial (the paper's MD scheme) or explicit "
          "(forward Euler baseline)", group="numerics", numerics=True, choices=INTEGRATOR_NAMES),
    Field("order", int | None, None, "1",
          "order of the implicit scheme: 1 backward Euler, 2 BDF2 (unset: 2, or 1 with --kT > "
          "0)", group="numerics", numerics=True, cli_choices=(1, 2), identity=2),
    Field("dt", float | None, None, "tau_c",
          "fixed time step in tau_c, > 0 (unset: adaptive for implicit, 1e-06 for inertial, "
          "1e-07 for explicit)", group="numerics", numerics=True, range=(1e-12, 1e6)),
    Field("rtol", float | None, None, "1",
          "local error tolerance of the adaptive implicit scheme, in [1e-10, 0.1] (unset: "
          "0.0001, 1e-3 for scene cloud); not with --dt", group="numerics", numerics=True),
    Field("t_end", float, 1.0, "tau_c", "simulated time in tau_c, > 0", numerics=True,
          sweep_only=True, range=(1e-9, 1e6)),
    Field("output_interval", float | None, None, "tau_c",
          "sampling interval in tau_c, in [dt, t_end] (unset: t_end/100)", group="numerics",
          numerics=True, range=(1e-12, 1e6)),
    Field("bead_mass", float | None, None, "sim",
          "bead mass of the inertial scheme, > 0 (unset: pi/(2 N^3))", group="numerics",
          range=(1e-15, 1e3)),
    Field("contact", str | None, None, "1",
          "stop: first contact of beads ends the run as collide; repel: steric repulsion "
          "between non-bonded beads, the run goes on; ignore: phantom beads (ideal chains in "
          "equilibrium, docs/thermal.md); unset: repel for scenes cloud and suspension and for "
          "scene single with --kT, stop for the others",
          choices=CONTACT_MODES),
    Field("steric_strength", float, 100.0, "1",
          "stiffness of the repulsion in units of (F_e/N)/a, > 0 (100: one bead's weight "
          "overlaps two beads by 1%% of a radius)", range=(1e-3, 1e6)),
    Field("steric_ramp", float, 0.0, "a",
          "depth of the repulsion's onset ramp in units of a, in [0, 1]: its stiffness grows "
          "from 0 at contact to the full --steric-strength at this overlap (a C^1 force, "
          "docs/model.md); 0: a hard onset", identity=0.0, axis=("steric_ramp",),
          label=_when("-r{:g}")),
    Field("error_estimate", bool, True, "1", group=None, numerics=True),
    Field("trajectory", str, "every", "1",
          "bead positions kept in the run file's H5MD trajectory: at every sample, the final "
          "one, or none", group="output", numerics=True, choices=TRAJECTORY_MODES,
          identity="every"),
    Field("perturbation", float, 0.0, "L",
          "rms amplitude in L of a random transverse displacement of the initial beads, "
          "projected onto the bonds, in [0, 0.1] (0: straight, no random numbers)",
          identity=0.0, axis=("perturbations",), label=_when("-p{:g}")),
    Field("seed", int, 0, "1",
          "integer >= 0 seeding the random numbers, with the other physical parameters "
          "(simulation/randomness.py)", identity=0, axis=("seeds",), sweep_only=True,
          label=lambda value, config: f"-s{value}" if value or config.perturbation
          or config.kT else "", label_last=True),
    Field("kT", float, 0.0, "F_e L",
          "thermal energy in F_e L (Peclet number 1/kT), in [0, 1e3]; 0 (default): "
          "deterministic. > 0: Brownian dynamics (docs/thermal.md), needs --dt, --order 1 and "
          "--mobility rpy or none", identity=0.0, axis=("kT", "Pe"),
          label=lambda value, config: f"-Pe{peclet(value):g}" if value else ""),
    Field("no_field", bool, False, "1",
          "no external force (equilibrium runs); F_e still sets the units", identity=False),
    Field("solver", str, "auto", "1",
          "saddle-point solve of the implicit step: dense LU, krylov (matrix-free GMRES, "
          "tolerance rtol/100 of |M f|), or auto (default: Krylov from 240 beads and 3 "
          "filaments, dense otherwise; docs/numerics.md); with --kT the noise's square root: "
          "krylov Lanczos, dense Cholesky, auto Lanczos from 200 beads (docs/thermal.md); "
          "dense-reuse: a dense inverse kept over steps, each step refined on it (deterministic "
          "implicit runs; docs/numerics.md)",
          group="numerics", numerics=True,
          choices=SOLVERS, identity="auto"),
    Field("summation", str, "auto", "1",
          "mobility products of the Krylov solver: direct (numba-parallel), fmm (FMM3D, "
          "optional package fmm3dpy) or auto (default: FMM from the measured crossover, about "
          "3e4 beads, where fmm3dpy imports)", group="numerics", numerics=True,
          choices=SUMMATIONS, identity="auto"),
    Field("filaments", int | None, None, "1",
          "scenes cloud and suspension: number M of filaments, in [1, 10000] (unset: from "
          "--initial)",
          identity=None, axis=("filaments",), sweep_only=True, label=_given("-M{}")),
    Field("radius", float | None, None, "L",
          "scene cloud: radius R in L of the sphere holding the filament centres, in [1e-3, "
          "1e4] (unset with --initial: the largest centre distance)", identity=None,
          axis=("radius",), sweep_only=True, label=_given("-R{:g}")),
    Field("initial", str | None, None, "1",
          "scene cloud or suspension (with --box): start from these bead positions, an .npy "
          "or an .h5 (dataset /positions) shaped (M, N, 3) in L, or a run file of simulate "
          "(its /final/positions) (docs/clouds.md)", metavar="FILE", identity=None),
    Field("repulsion", str | None, None, "1",
          "how the implicit scheme takes that repulsion: explicit (at the extrapolated state; "
          "steps below about gamma0/k once beads touch) or implicit (its stiffness inside the "
          "step's solve); unset: implicit for a deterministic cloud, explicit otherwise "
          "(docs/numerics.md)", numerics=True, choices=REPULSION_MODES, identity="explicit"),
    Field("box", tuple | None, None, "L",
          "scene suspension: edges LX LY LZ in L of the triply periodic box, each in [0.5, "
          "1e3] (or give --number-density)", identity=None, nargs=3,
          metavar=("LX", "LY", "LZ")),
    Field("number_density", float | None, None, "1",
          "scene suspension: the dimensionless number density n L^3 (filaments per L^3), in "
          "[1e-6, 100]; sets the box from "
          "--filaments and --aspect (unset: from --box)", identity=None, metavar="NL3",
          axis=("number_density",), label=_given("-n{:g}")),
    Field("aspect", tuple | None, None, "1",
          "scene suspension with --number-density: the box's edge ratios AX AY AZ, each in "
          "[0.001, 1000] (unset: a cube)", identity=None, nargs=3, metavar=("AX", "AY", "AZ")),
    Field("orientation", str | None, None, "1",
          "scene suspension: the filaments' starting directions, isotropic (uniform on the "
          "sphere) or horizontal (perpendicular to gravity, random azimuth); unset: isotropic",
          choices=ORIENTATIONS, identity=None),
)
FIELD = {f.name: f for f in FIELDS}

#: Order of the options of ``simulate --help`` in their groups (a field not listed follows
#: the listed ones of its group, in ``FIELDS`` order).
CLI_ORDER = ("scene", "B", "d", "N", "mobility", "t_end", "L", "gamma0", "force", "tilt",
             "pin_separation", "contact", "filaments", "radius", "box", "number_density", "aspect",
             "orientation", "initial", "steric_strength", "steric_ramp",
             "repulsion", "perturbation", "seed", "kT", "no_field", "integrator", "order",
             "solver", "summation", "dt", "rtol", "output_interval", "bead_mass", "trajectory")
#: The options that say which system runs, shared by ``simulate`` and ``convergence``.
SYSTEM_OPTIONS = ("scene", "B", "d", "N", "mobility", "t_end")

IDENTITY_OPTIONAL = {f.name: f.identity for f in FIELDS if f.identity is not ALWAYS}
NUMERICS_FIELDS = tuple(f.name for f in FIELDS if f.numerics)
FIELD_UNITS = {f.name: f.unit for f in FIELDS}
#: ``[sweep]`` axis key -> the field it sets (``Pe`` sets ``kT``).
SWEEP_AXES = {key: f.name for f in FIELDS for key in f.axis}
#: Working ranges of the numbers > 0 (units of docs/model.md §3; ``config.validate()``).
#: Outside them the arithmetic breaks before the physics does: below B = 1e-6 the bending
#: modes are stiffer than double precision resolves at N = 30 (measured: A(B) = 9.77e-4 B
#: holds at rtol 1e-4 down to B = 1e-3; from B = 1e-4 the run ends ``inaccurate`` by its own
#: error estimate), a length or friction of 1e-300 or 1e300 overflows the derived units.
RANGES = {f.name: f.range for f in FIELDS if f.range is not None}
#: Fields that only ``[sweep]`` sets (``[run]`` may not).
SWEEP_OWNED_FIELDS = tuple(f.name for f in FIELDS if f.sweep_only)


def unit_of(name: str) -> str:
    """The unit of config field ``name`` (``KeyError`` for a name that is not one)."""
    return FIELD[name].unit


def cli_fields() -> tuple:
    """The fields that are ``simulate`` options, in the order of ``simulate --help``."""
    listed = [FIELD[name] for name in CLI_ORDER]
    return tuple(listed + [f for f in FIELDS if f.group and f.name not in CLI_ORDER])


def label(config) -> str:
    """A task's label from its config, e.g. ``III-B100-d0.5`` (``Field.label``)."""
    parts = [f for f in FIELDS if f.label is not None]
    ordered = [f for f in parts if not f.label_last] + [f for f in parts if f.label_last]
    return "".join(f.label(getattr(config, f.name), config) for f in ordered)


def config_fields():
    """The frozen dataclass of the fields (``SimulationConfig`` extends it)."""
    base = make_dataclass("ConfigFields", [
        (f.name, f.type, dataclass_field(default=f.default, metadata={"field": f}))
        for f in FIELDS], frozen=True)
    base.__module__ = __name__
    return base

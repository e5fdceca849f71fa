"""Sweep files: a TOML spec -> a validated, ordered, deterministic list of tasks.

A sweep is the product ``scenes x B x d x pin_separation`` (``d`` and ``pin_separation`` only for
two-filament scenes), with common run settings and optional per-scene overrides::

    [sweep]
    scenes = ["single", "I", "II", "III"]
    B = [10, 100, 1000]                    # or { log_from = 0.1, log_to = 1e4, count = 15 }
    d = [0.2, 0.5, 1.0]                    # in L; or { from = 0.2, to = 1.0, count = 5 }
    t_end = 10.0                           # tau_c
    pin_separation = false                 # or true, or [false, true]
    seeds = [0, 1, 2]                      # or { count = 16 } (seeds 0..15), { first = 16, count = 16 }
    perturbations = [1e-3, 1e-2]           # L; or set perturbation in [run] (one value)
    kT = [1e-4, 1e-3, 1e-2]                # F_e L (thermal energy; or kT in [run]: one value)
    # Pe = [1e4, 1e3, 100, inf]            # or the Peclet number F_e L / kT: kT = 1/Pe, inf = 0
    filaments = [50, 100]                  # scene cloud only (ignored for the others)
    radius = [5.0, 10.0]                   # L; scene cloud only; or { from, to, count }
    [run]                                  # any other SimulationConfig field
    N = 30
    dt = 0.01
    [checkpoint]
    every = "60s"                          # wall clock ("90", "90s", "5min", "1h"); or every_steps = 500
    [scene.III]                            # overrides for one scene: sweep or run keys
    t_end = 20.0

Everything is checked before any work starts: unknown tables or keys, wrong types, empty
products, and every task through ``SimulationConfig.validate()`` (the one place physics ranges
are checked). Mistakes raise ``SweepError`` naming the file, the key and the reason.

A task's identity is a short SHA-256 of the canonical JSON of its full ``SimulationConfig``;
it names its files, so the same parameters always map to the same files whatever the sweep
they appear in. Tasks are ordered most expensive first (``estimated_cost``), ties by identity,
so that dynamic claiming finishes with the short tasks and balances the load.
"""
import hashlib
import itertools
import json
import logging
import math
import re
import tomllib
import typing
from dataclasses import dataclass

from ..simulation.config import DEFAULT_DT, ConfigError, SimulationConfig
from ..simulation.fields import FIELD, SWEEP_OWNED_FIELDS, label, thermal_energy
from ..simulation.fields import IDENTITY_OPTIONAL as _IDENTITY_OPTIONAL
from ..simulation.fields import SWEEP_AXES as AXIS_FIELDS
from ..simulation.scenes import SCENES
from ..store.initial import with_initial
from .runner import DEFAULT_CHECKPOINT_SECONDS

logger = logging.getLogger(__name__)

#: Keys of [sweep] that span the product (``fields.SWEEP_AXES``: the key -> the field it sets;
#: the fields of one scene, ``scenes.Scene.fields``, are ignored for the others, like ``d``
#: for one filament), and the scalar ones. [run] may not set ``SWEEP_OWNED_FIELDS``.
SWEEP_AXES = tuple(AXIS_FIELDS)
#: The two spellings of the thermal axis: ``kT`` (F_e L) or the Peclet number ``Pe = 1/kT``.
THERMAL_AXES = FIELD["kT"].axis
SWEEP_SCALARS = ("t_end",)
CHECKPOINT_KEYS = ("every", "every_steps")
#: Allowed wall-clock checkpoint intervals, seconds (one day at most).
MIN_CHECKPOINT_SECONDS, MAX_CHECKPOINT_SECONDS = 0.1, 86400.0
MAX_TASKS = 100_000

#: The sweep ``python -m filsed_mpi`` runs without arguments (a copy is ``jobs/default.toml``):
#: 3 single-filament and 36 pair tasks, 2-4 minutes on 2 cores (jobs/BENCHMARKS.md).
DEFAULT_SWEEP_TOML = """\
# The default sweep of `mpirun -n 2 python -m filsed_mpi default` (`make run`): every scene of docs/model.md §5
# at three flexibilities and four distances, 39 tasks, 2-4 minutes on 2 cores.
[sweep]
scenes = ["single", "I", "II", "III"]
B = [10, 100, 1000]
d = [0.2, 0.5, 1.0, 2.0]     # L; ignored for "single"
t_end = 80.0                 # tau_c

[run]
N = 30
integrator = "implicit"     # adaptive steps at the default rtol = 1e-4
output_interval = 0.1        # tau_c

[scene.II]                   # the side-by-side pair approaches into the Oseen tension singularity
mobility = "rpy"             # (docs/model.md §2), where Oseen has no solution: 5 completed, 7 collide

[checkpoint]
every = "%gs"
""" % DEFAULT_CHECKPOINT_SECONDS


class SweepError(ValueError):
    """A mistake in a sweep file: ``source`` (file), ``key`` (dotted TOML key), reason."""

    def __init__(self, source: str, key: str, reason: str):
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: {reason}")
        self.source, self.key, self.reason = source, key, reason


@dataclass(frozen=True)
class Task:
    """One simulation of a sweep: its config, identity and estimated cost."""

    config: SimulationConfig
    task_id: str
    cost: float

    @property
    def label(self) -> str:
        """Human-readable parameters, e.g. ``III-B100-d0.5`` (``fields.label``)."""
        return label(self.config)

    @property
    def name(self) -> str:
        """File stem: the label (for people) plus the identity (for uniqueness)."""
        return f"{self.label}-{self.task_id}"


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: ordered tasks plus checkpoint settings.

    Parameters
    ----------
    tasks : tuple of Task
        Most expensive first.
    checkpoint_seconds : float or None
        Wall-clock interval between checkpoints of a running task.
    checkpoint_steps : int or None
        Alternatively, steps between checkpoints.
    source : str
        Where the spec came from (file name, or ``"<default>"``).
    text : str
        The TOML text, kept with the results.
    """

    tasks: tuple
    checkpoint_seconds: float | None
    checkpoint_steps: int | None
    source: str
    text: str

    def task_ids(self) -> list:
        return [task.task_id for task in self.tasks]


#: Config fields added after the first sweeps were run, with the default value under which they
#: are left out of a task's identity (defined in ``simulation.config``, which the seeded
#: generator also reads): a directory made before a field existed keeps resuming (its tasks keep
#: their names), and a task that sets the field to another value is a new task.
IDENTITY_OPTIONAL = _IDENTITY_OPTIONAL


def canonical_json(config: SimulationConfig) -> str:
    """The config as JSON with sorted keys and exact floats (``repr`` round-trips), without the
    later fields of ``IDENTITY_OPTIONAL`` that hold their default, with the SHA-256 of its
    initial file's bytes (``initial_sha256``) when it has read one (``store.initial``)."""
    values = {key: value for key, value in config.as_dict().items()
              if not (key in IDENTITY_OPTIONAL and value == IDENTITY_OPTIONAL[key])}
    if config.initial_sha256 is not None:  # the initial file's content, not only its path
        values["initial_sha256"] = config.initial_sha256
    return json.dumps(values, sort_keys=True, separators=(",", ":"))


def task_identity(config: SimulationConfig) -> str:
    """12 hex digits of SHA-256 of ``canonical_json(config)`` (48 bits: collisions need ~1e7
    tasks)."""
    return hashlib.sha256(canonical_json(config).encode()).hexdigest()[:12]


#: Per-step overhead in units of one bead^3 of dense linear algebra (fitted on 2 cores: a step
#: of the implicit scheme takes about 0.06 ms + 6e-9 ms n^3 for n beads in all).
STEP_OVERHEAD_BEADS3 = 1.0e4


def estimated_cost(config: SimulationConfig) -> float:
    """Relative cost: steps times (overhead + beads^3) (the dense saddle-point solve dominates).

    Only the order matters: most expensive first. Runs ending early (``collide``) cost less.
    """
    n_beads = config.n_filaments * config.N
    # Nominal steps: the fixed dt, else the integrator's default step (an adaptive run's step
    # count is not known in advance; only relative costs matter here).
    dt = float(config.dt) if config.dt is not None else DEFAULT_DT[config.integrator]
    steps = math.ceil(config.t_end / dt)
    return steps * (STEP_OVERHEAD_BEADS3 + float(n_beads) ** 3)


def load_sweep(path: str) -> Sweep:
    """Read and validate a sweep file; ``SweepError`` on any mistake."""
    try:
        with open(path, "rb") as handle:
            raw = handle.read()
    except OSError as error:
        raise SweepError(path, "", f"cannot read: {error.strerror or error}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise SweepError(path, "", "not UTF-8 text") from None
    return parse_sweep(text, source=path)


def default_sweep() -> Sweep:
    return parse_sweep(DEFAULT_SWEEP_TOML, source="<default sweep>")


def parse_sweep(text: str, source: str = "<string>") -> Sweep:
    """Validate a sweep given as TOML text; ``SweepError`` names ``source`` and the key."""
    try:
        spec = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SweepError(source, "", f"not valid TOML: {error}") from None
    except RecursionError:  # tomllib recurses once per level of [[...]] or {a = {...}}
        raise SweepError(source, "", f"arrays or tables nested too deeply (more than "
                                     f"{MAX_NESTING} levels; a sweep file needs 3)") from None
    if _depth(spec) > MAX_NESTING:
        raise SweepError(source, "", f"arrays or tables nested too deeply (more than "
                                     f"{MAX_NESTING} levels; a sweep file needs 3)")
    return build_sweep(spec, source=source, text=text)


#: Deepest nesting of arrays and tables a sweep file may have (it needs 3: a table, a range
#: table, a list); deeper is refused in one line before any work.
MAX_NESTING = 16


def _depth(value, limit=MAX_NESTING + 1) -> int:
    """Nesting depth of a parsed TOML value, counted up to ``limit`` (bounded work)."""
    deepest, level, frontier = 0, 0, [value]
    while frontier and level < limit:
        children = []
        for item in frontier:
            if isinstance(item, dict):
                children.extend(item.values())
            elif isinstance(item, list):
                children.extend(item)
        if children or any(isinstance(i, (dict, list)) for i in frontier):
            level += 1
            deepest = level
        frontier = [c for c in children if isinstance(c, (dict, list))]
    return deepest


def sweep_from_mapping(spec: dict, source: str = "<mapping>") -> Sweep:
    """A sweep from the mapping a TOML file would parse to (programs build sweeps this way);
    its ``text`` is that mapping written as TOML, so ``resume`` reads back the same sweep."""
    return build_sweep(spec, source=source, text=to_toml(spec))


def to_toml(spec: dict) -> str:
    """TOML text of a sweep mapping: tables (one level of nesting, as ``[scene.III]``) of
    numbers, strings, booleans and lists of them. Floats are written exactly (``repr``)."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        raise TypeError(f"cannot write {type(v).__name__} as TOML")

    lines = []

    def table(name, mapping):
        scalars = {k: v for k, v in mapping.items() if not isinstance(v, dict) or name == "sweep"}
        nested = {k: v for k, v in mapping.items() if k not in scalars}
        if scalars or not nested:
            lines.append(f"[{name}]")
            lines.extend(f"{k} = {value(v)}" for k, v in scalars.items())
            lines.append("")
        for key, sub in nested.items():
            table(f"{name}.{key}", sub)

    for name, mapping in spec.items():
        table(name, mapping)
    return "\n".join(lines)


def build_sweep(spec: dict, source: str, text: str) -> Sweep:
    """Validate a parsed sweep mapping (see the module docstring for its tables)."""
    scenes, sweep, run_fields, overrides, checkpoint = _tables(source, spec)
    axes = [_scene_axes(source, scene, sweep, run_fields, overrides.get(scene, {}))
            for scene in scenes]
    # count before building anything: a range table can describe any number of values
    count = sum(math.prod(len(values) for values in one.axes.values()) for one in axes)
    if count > MAX_TASKS:
        raise SweepError(source, "sweep", f"describes {count} tasks, more than {MAX_TASKS}: "
                                          f"split the sweep")
    tasks = {}
    for one in axes:
        first_seed = one.axes["seed"][0]
        for point in itertools.product(*one.axes.values()):
            point = dict(zip(one.axes, point))
            values = dict(one.run, scene=one.scene, t_end=one.t_end)
            # an axis left unset ([None]) leaves the field to [run] or its default
            values.update({name: value for name, value in point.items() if value is not None})
            # a value of the thermal axis that draws no random number (kT = 0, Pe = inf,
            # unperturbed, a scene whose start is not random): the deterministic run, once
            # (at the first seed), not per seed
            if point["kT"] == 0.0 and not values.get("perturbation") \
                    and not SCENES[one.scene].random_start and point["seed"] != first_seed:
                continue
            config = _validated(source, one.origin, values)
            task = Task(config, task_identity(config), estimated_cost(config))
            tasks.setdefault(task.task_id, task)  # repeated values give one task
    if not tasks:
        raise SweepError(source, "sweep", "the product of the lists is empty: no task to run")
    ordered = sorted(tasks.values(), key=lambda task: (-task.cost, task.task_id))
    return Sweep(tuple(ordered), *checkpoint, source, text)


def _tables(source, spec):
    """The top-level tables, checked: ``(scenes, sweep, run fields, overrides, checkpoint)``."""
    if not isinstance(spec, dict):
        raise SweepError(source, "", f"must be a table, got {_kind(spec)}")
    _known(source, "", spec, ("sweep", "run", "checkpoint", "scene"))
    if "sweep" not in spec:
        raise SweepError(source, "sweep", "missing: the [sweep] table is required")
    sweep = _table(source, "sweep", spec["sweep"])
    run = _table(source, "run", spec.get("run", {}))
    checkpoint = _table(source, "checkpoint", spec.get("checkpoint", {}))
    overrides = _table(source, "scene", spec.get("scene", {}))
    _known(source, "sweep", sweep, SWEEP_AXES + SWEEP_SCALARS)
    if "scenes" not in sweep:
        raise SweepError(source, "sweep.scenes", "missing: list the scenes to run")
    if "B" not in sweep:
        raise SweepError(source, "sweep.B", "missing: list the flexibilities B")
    scenes = _string_list(source, "sweep.scenes", sweep["scenes"])
    for scene in scenes:
        if scene not in SCENES:
            raise SweepError(source, "sweep.scenes",
                             f"unknown scene {scene!r}; one of {', '.join(SCENES)}")
    if len(set(scenes)) != len(scenes):
        raise SweepError(source, "sweep.scenes", "a scene is listed twice")
    for scene, table in overrides.items():
        if scene not in scenes:
            raise SweepError(source, f"scene.{scene}",
                             f"overrides a scene not in sweep.scenes ({', '.join(scenes)})")
        _table(source, f"scene.{scene}", table)
    return (scenes, sweep, _run_fields(source, "run", run), overrides,
            _checkpoint(source, checkpoint))


def _scene_axes(source, scene, sweep, run_fields, override):
    """One scene's ``SceneAxes``: its ``axes`` map each field of the product (``B``, ``d``,
    ``pin_separation``, ``seed``, ``perturbation``, ``kT`` and the fields of scenes,
    ``filaments``, ``radius``) to its values, ``[None]`` when not given (``[run]``'s value
    or the default).

    ``origin`` maps each field to the dotted key it came from (for error messages). ``d`` and
    ``pin_separation`` of ``[sweep]`` are ignored for one-filament scenes, the axes of another
    scene's fields likewise (one sweep serves all scenes); set in that scene's own override
    they are a mistake.
    """
    local, local_run = dict(sweep), dict(run_fields)
    origin = {key: f"sweep.{key}" for key in sweep}
    origin.update({key: f"run.{key}" for key in run_fields})
    two_filaments = SCENES[scene].needs_distance
    for key, value in override.items():
        prefix = f"scene.{scene}.{key}"
        if key == "scenes":
            raise SweepError(source, prefix, "a scene override cannot list scenes")
        if key in ("d", "pin_separation") and not two_filaments:
            raise SweepError(source, prefix, f"scene {scene!r} has one filament: it takes no "
                                             f"{key}")
        owner = _owner(AXIS_FIELDS.get(key))
        if owner not in (None, scene):
            raise SweepError(source, prefix, f"{key} is for scene {owner!r} only")
        if key in SWEEP_AXES[1:] + SWEEP_SCALARS:
            local[key] = value
        else:
            local_run.update(_run_fields(source, f"scene.{scene}", {key: value}))
        origin[key] = prefix
    B_values = _values(source, origin.get("B", "sweep.B"), local["B"])
    if two_filaments:
        if "d" not in local:
            raise SweepError(source, "sweep.d", f"missing: scene {scene!r} needs distances d")
        d_values = _values(source, origin["d"], local["d"])
        pins = _bool_list(source, origin.get("pin_separation", "sweep.pin_separation"),
                          local.get("pin_separation", False))
    else:
        d_values, pins = [None], [False]
    t_end = _number(source, origin.get("t_end", "sweep.t_end"),
                    local.get("t_end", SimulationConfig.t_end))
    seeds = _seeds(source, origin.get("seeds", "sweep.seeds"), local.get("seeds", [0]))
    if "perturbations" in local:
        if "perturbation" in local_run:
            raise SweepError(source, origin["perturbations"], "give perturbations (an axis) or "
                                                              "perturbation (one value), not both")
        perts = list(dict.fromkeys(_values(source, origin["perturbations"],
                                           local["perturbations"])))
    else:
        perts = [None]
    kTs = _thermal_axis(source, scene, sweep, override, local, local_run)
    axes = {"B": B_values, "d": d_values, "pin_separation": pins, "seed": seeds,
            "perturbation": perts, "kT": kTs}
    for name in SCENES[scene].fields:  # the axes of this scene's own fields
        key = FIELD[name].axis[0] if FIELD[name].axis else None
        values = [None]
        if key in local and int in (typing.get_args(FIELD[name].type) or (FIELD[name].type,)):
            values = _integers(source, origin[key], local[key])
        elif key in local:
            values = list(dict.fromkeys(_values(source, origin[key], local[key])))
        axes[name] = values
    for key, name in AXIS_FIELDS.items():  # every other axis of the registry (steric_ramp)
        if name in axes or name == "scene" or _owner(name) is not None or key not in local:
            continue
        if name in local_run:
            raise SweepError(source, origin[key], f"give {key} in [sweep] (an axis) or in "
                                                  f"[run] (one value), not both")
        axes[name] = list(dict.fromkeys(_values(source, origin[key], local[key])))
    return SceneAxes(scene, origin, local_run, t_end, axes)


def _owner(name):
    """The scene whose own field ``name`` is (``scenes.Scene.fields``), or ``None``."""
    return next((scene.name for scene in SCENES.values() if name in scene.fields), None)


@dataclass(frozen=True)
class SceneAxes:
    """One scene's part of the product: its ``[run]`` fields, ``t_end`` and ``axes`` (field ->
    values, in the order the product runs over them)."""

    scene: str
    origin: dict
    run: dict
    t_end: float
    axes: dict


def _thermal_axis(source, scene, sweep, override, local, local_run):
    """The ``kT`` values of one scene, from the axis ``kT`` (F_e L, each >= 0) or ``Pe`` (the
    Peclet number F_e L / kT, each > 0; ``inf`` is the deterministic run, kT = 0); ``[None]``
    when neither is given (``[run]``'s ``kT``, default 0). One of the two, and not with
    ``kT`` in ``[run]``."""
    def where(key):
        return f"scene.{scene}.{key}" if key in override else f"sweep.{key}"

    given = [key for key in THERMAL_AXES if key in local]
    if not given:
        return [None]
    if len(given) == 2:
        raise SweepError(source, where("Pe"), "give kT or Pe (= 1/kT), not both")
    key = given[0]
    if "kT" in local_run:
        raise SweepError(source, where(key), f"give {key} (an axis) in [sweep] or kT (one "
                                             f"value) in [run], not both")
    if key == "kT":
        values = _values(source, where(key), local[key])
        for i, value in enumerate(values):
            if value < 0.0:
                raise SweepError(source, f"{where(key)}[{i}]" if isinstance(local[key], list)
                                 else where(key), f"must be >= 0 (F_e L), got {value!r}")
        return list(dict.fromkeys(values))
    return list(dict.fromkeys(thermal_energy(pe)
                              for pe in _peclets(source, where(key), local[key])))


def _peclets(source, key, value):
    """Peclet numbers: a number, a list of them (``inf`` allowed: no noise) or a range table;
    each > 0."""
    if _is_number(value) or (isinstance(value, list) and value):
        items = value if isinstance(value, list) else [value]
        out = []
        for i, item in enumerate(items):
            dotted = f"{key}[{i}]" if isinstance(value, list) else key
            if not _is_number(item):
                raise SweepError(source, dotted, f"must be a number, got {_kind(item)} "
                                                 f"{item!r}")
            if math.isnan(item) or item <= 0:
                raise SweepError(source, dotted, f"must be > 0 (inf: no noise), got {item!r}")
            out.append(float(item))
        return out
    values = _values(source, key, value)  # a range table (or a mistake, said there)
    for value_ in values:
        if value_ <= 0:
            raise SweepError(source, key, f"must be > 0, got {value_!r}")
    return values




def _integers(source, key, value):
    """A positive integer or a non-empty list of them (the ``filaments`` axis)."""
    values = value if isinstance(value, list) else [value]
    if not values:
        raise SweepError(source, key, "is an empty list: the product has no task")
    for i, v in enumerate(values):
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            raise SweepError(source, f"{key}[{i}]" if isinstance(value, list) else key,
                             f"must be an integer >= 1, got {v!r}")
    return list(dict.fromkeys(values))


# ------------------------------------------------------------------------------------------
# Pieces of the validation; each raises SweepError with the dotted key.

def _known(source, where, table, allowed):
    for key in table:
        if key not in allowed:
            dotted = f"{where}.{key}" if where else key
            raise SweepError(source, dotted,
                             f"unknown key; allowed here: {', '.join(allowed)}")


def _table(source, key, value):
    if not isinstance(value, dict):
        raise SweepError(source, key, f"must be a table, got {_kind(value)}")
    return value


def _kind(value):
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "a list", dict: "a table"}.get(type(value), type(value).__name__)


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _number(source, key, value):
    if not _is_number(value):
        raise SweepError(source, key, f"must be a number, got {_kind(value)} {value!r}")
    if not math.isfinite(value):
        raise SweepError(source, key, f"must be finite, got {value!r}")
    return float(value)


def _string_list(source, key, value):
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise SweepError(source, key, f"must be a list of strings, got {value!r}")
    if not value:
        raise SweepError(source, key, "is empty: nothing to run")
    return value


def _bool_list(source, key, value):
    if isinstance(value, bool):
        return [value]
    if (not isinstance(value, list) or not value
            or not all(isinstance(v, bool) for v in value)):
        raise SweepError(source, key, f"must be true, false or a non-empty list of them, "
                                      f"got {value!r}")
    return list(dict.fromkeys(value))


def _values(source, key, value):
    """A list of numbers, or a range table ``{log_from, log_to, count}`` / ``{from, to, count}``."""
    if _is_number(value):
        value = [value]
    if isinstance(value, list):
        if not value:
            raise SweepError(source, key, "is an empty list: the product has no task")
        return [_number(source, f"{key}[{i}]", v) for i, v in enumerate(value)]
    if isinstance(value, dict):
        logarithmic = "log_from" in value or "log_to" in value
        names = ("log_from", "log_to", "count") if logarithmic else ("from", "to", "count")
        _known(source, key, value, names)
        for name in names:
            if name not in value:
                raise SweepError(source, f"{key}.{name}", "missing from the range table")
        start = _number(source, f"{key}.{names[0]}", value[names[0]])
        stop = _number(source, f"{key}.{names[1]}", value[names[1]])
        count = value["count"]
        if not isinstance(count, int) or isinstance(count, bool) or count < 1:
            raise SweepError(source, f"{key}.count", f"must be an integer >= 1, got {count!r}")
        if count > MAX_TASKS:  # refused before the list is built
            raise SweepError(source, f"{key}.count", f"must be <= {MAX_TASKS} (a sweep holds at "
                                                     f"most {MAX_TASKS} tasks), got {count}")
        if logarithmic and (start <= 0 or stop <= 0):
            raise SweepError(source, key, "log_from and log_to must be > 0")
        if count == 1:
            return [start]
        if logarithmic:
            a, b = math.log10(start), math.log10(stop)
            # round to 12 significant digits so that 10**k lands on the round number
            return [float(f"{10 ** (a + (b - a) * i / (count - 1)):.12g}") for i in range(count)]
        return [float(f"{start + (stop - start) * i / (count - 1):.12g}") for i in range(count)]
    raise SweepError(source, key, f"must be a number, a list of numbers or a range table, "
                                  f"got {_kind(value)}")


def _seeds(source, key, value):
    """``seeds``: a non-negative integer, a list of them, or ``{ count = n }`` / ``{ first = k,
    count = n }`` (seeds ``k .. k + n - 1``; ``count`` limited as the other range tables)."""
    def seed(k, v):
        if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v < 2**63:
            raise SweepError(source, k, f"must be an integer in [0, 2^63 - 1], got {v!r}")
        return v

    if isinstance(value, int) and not isinstance(value, bool):
        return [seed(key, value)]
    if isinstance(value, list):
        if not value:
            raise SweepError(source, key, "is an empty list: the product has no task")
        return list(dict.fromkeys(seed(f"{key}[{i}]", v) for i, v in enumerate(value)))
    if isinstance(value, dict):
        _known(source, key, value, ("first", "count"))
        if "count" not in value:
            raise SweepError(source, f"{key}.count", "missing from the range table")
        count = value["count"]
        if not isinstance(count, int) or isinstance(count, bool) or count < 1:
            raise SweepError(source, f"{key}.count", f"must be an integer >= 1, got {count!r}")
        if count > MAX_TASKS:
            raise SweepError(source, f"{key}.count", f"must be <= {MAX_TASKS} (a sweep holds at "
                                                     f"most {MAX_TASKS} tasks), got {count}")
        first = seed(f"{key}.first", value.get("first", 0))
        seed(f"{key}.count", first + count - 1)
        return list(range(first, first + count))
    raise SweepError(source, key, f"must be an integer, a list of integers or a table "
                                  f"{{ count = n }}, got {_kind(value)}")


def _field_types():
    return typing.get_type_hints(SimulationConfig)


def _run_fields(source, where, table):
    """Keys of [run] (or a scene override): SimulationConfig fields with their declared types."""
    allowed = [name for name in SimulationConfig.field_names()
               if name not in SWEEP_OWNED_FIELDS]
    types = _field_types()
    out = {}
    for key, value in table.items():
        dotted = f"{where}.{key}"
        if key in SWEEP_OWNED_FIELDS:
            raise SweepError(source, dotted, "is set in [sweep], not here")
        if key not in allowed:
            raise SweepError(source, dotted, f"unknown key; allowed: {', '.join(allowed)}")
        out[key] = _typed(source, dotted, value, types.get(key))
    return out


def _typed(source, key, value, annotation):
    """Check ``value`` against a field annotation (``float``, ``int | None``, ``str`` ...).

    TOML has no null, so optional fields are simply left out. Integers are accepted (and
    converted) where floats are declared, so ``B = 10`` and ``B = 10.0`` are the same task.
    """
    allowed = set(typing.get_args(annotation)) or {annotation}
    allowed.discard(type(None))
    if bool in allowed and isinstance(value, bool):
        return value
    if isinstance(value, bool):
        raise SweepError(source, key, f"must be {_names(allowed)}, got a boolean")
    if float in allowed and _is_number(value):
        return float(value)
    if int in allowed and isinstance(value, int):
        return value
    if str in allowed and isinstance(value, str):
        return value
    if not allowed or allowed - {bool, int, float, str}:
        return value  # a type this module does not know: validate() decides
    raise SweepError(source, key, f"must be {_names(allowed)}, got {_kind(value)} {value!r}")


def _names(types):
    words = {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}
    return " or ".join(words.get(t, getattr(t, "__name__", str(t))) for t in types)


#: ``simulate`` options as a config error writes them (``--number-density``), longest first,
#: and the sweep file's key for each (``number_density``): ``sweep_words``.
_OPTION_KEYS = sorted(((f.option, f.name) for f in FIELD.values()), key=lambda p: -len(p[0]))
_OPTION = re.compile("|".join(re.escape(option) for option, _ in _OPTION_KEYS) + r"(?![\w-])")


def sweep_words(message: str) -> str:
    """A config error's ``message`` in a sweep file's words: every ``simulate`` option of a
    field (``--number-density``, ``--box``) written as its key (``number_density``, ``box``).
    """
    keys = dict(_OPTION_KEYS)
    return _OPTION.sub(lambda match: keys[match.group(0)], message)


def _validated(source, origin, values):
    try:
        return with_initial(SimulationConfig(**values)).validate()
    except ConfigError as error:
        key = origin.get(error.field, error.field)
        if error.field == "output_interval" and "output_interval" not in origin:
            key = origin.get("dt", "run.output_interval")
        reason = sweep_words(error.message)
        label = values["scene"] + f" B={values['B']:g}" + (
            f" d={values['d']:g}" if values.get("d") is not None else "")
        raise SweepError(source, key, f"{reason} (task {label})") from None


def _checkpoint(source, table):
    _known(source, "checkpoint", table, CHECKPOINT_KEYS)
    if "every" in table and "every_steps" in table:
        raise SweepError(source, "checkpoint", "give either every or every_steps, not both")
    if "every_steps" in table:
        steps = table["every_steps"]
        if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
            raise SweepError(source, "checkpoint.every_steps",
                             f"must be an integer >= 1, got {steps!r}")
        return None, steps
    every = parse_duration(source, "checkpoint.every",
                           table.get("every", DEFAULT_CHECKPOINT_SECONDS))
    if not MIN_CHECKPOINT_SECONDS <= every <= MAX_CHECKPOINT_SECONDS:
        raise SweepError(source, "checkpoint.every",
                         f"must be in [{MIN_CHECKPOINT_SECONDS:g} s, {MAX_CHECKPOINT_SECONDS:g} s]"
                         f" (a checkpoint costs ~10 ms: more often only slows the run), got "
                         f"{table.get('every')!r}")
    return every, None


def parse_duration(source, key, value) -> float:
    """Seconds from ``90``, ``"90s"``, ``"5min"``, ``"2h"``; must be > 0."""
    units = {"s": 1.0, "sec": 1.0, "min": 60.0, "m": 60.0, "h": 3600.0}
    if _is_number(value):
        seconds = float(value)
    elif isinstance(value, str):
        text = value.strip().lower()
        number, unit = text, "s"
        for suffix in sorted(units, key=len, reverse=True):
            if text.endswith(suffix):
                number, unit = text[: -len(suffix)].strip(), suffix
                break
        try:
            seconds = float(number) * units[unit]
        except ValueError:
            raise SweepError(source, key, f"must be a duration like \"60s\", \"5min\", \"1h\", "
                                          f"got {value!r}") from None
    else:
        raise SweepError(source, key, f"must be a duration like \"60s\", got {_kind(value)}")
    if not math.isfinite(seconds) or seconds <= 0:
        raise SweepError(source, key, f"must be > 0, got {value!r}")
    return seconds


def describe(sweep: Sweep) -> str:
    """One line: how many tasks of which scenes."""
    counts = {}
    for task in sweep.tasks:
        counts[task.config.scene] = counts.get(task.config.scene, 0) + 1
    parts = ", ".join(f"{n} {scene}" for scene, n in counts.items())
    return f"{len(sweep.tasks)} tasks ({parts})"


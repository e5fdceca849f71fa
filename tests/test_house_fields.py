"""Issue 18, item 2: one field registry, scenes that own their defaults, no files in simulation/.

The rules as assertions, each printing its count (``pytest -s`` shows them):

- every config field has a unit in the registry (``fields.FIELDS``) and in a written run file's
  ``/parameters``;
- the tables that used to be written by hand are the registry's: ``IDENTITY_OPTIONAL``,
  ``NUMERICS_FIELDS``, the run file's ``PARAMETER_UNITS``, the config columns of
  ``analysis.table.COLUMN_UNITS``, the sweep axes and the ``simulate`` options, so adding a
  field touches the registry and this test only;
- no ``"cloud"`` literal in ``simulation/config.py`` or ``sweep/spec.py`` (the scene says);
- ``SimulationConfig`` is at most 250 lines;
- the old hand-written tables, kept here as they were at ``e8c0e18``, are what the registry
  generates (task identities and seeded streams depend on them).
"""
import ast
import dataclasses
import os

import h5py

from filsed_mpi.simulation import fields as registry
from filsed_mpi.simulation.config import SimulationConfig

ROOT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "filsed_mpi")

#: The hand-written tables of e8c0e18: the registry must generate exactly these (identities).
OLD_IDENTITY_OPTIONAL = {"order": 2, "trajectory": "every", "perturbation": 0.0, "seed": 0,
                         "kT": 0.0, "no_field": False, "solver": "auto", "summation": "auto",
                         "filaments": None, "radius": None, "initial": None,
                         "repulsion": "explicit"}
OLD_NUMERICS_FIELDS = ("integrator", "order", "dt", "rtol", "t_end", "output_interval",
                       "error_estimate", "trajectory", "solver", "summation", "repulsion")
OLD_SWEEP_AXES = {"scenes", "B", "d", "pin_separation", "seeds", "perturbations", "kT", "Pe",
                  "filaments", "radius"}
OLD_RANGES = {"B": (1e-6, 1e7), "L": (1e-6, 1e6), "gamma0": (1e-6, 1e6), "force": (1e-12, 1e12),
              "bead_mass": (1e-15, 1e3), "t_end": (1e-9, 1e6), "steric_strength": (1e-3, 1e6),
              "dt": (1e-12, 1e6), "output_interval": (1e-12, 1e6)}
OLD_SWEEP_OWNED = {"scene", "B", "d", "pin_separation", "t_end", "seed", "filaments", "radius"}
#: Fields added since, each with an identity default that leaves the old identities as they
#: were (issue 19: scene ``suspension``), and the axes they add.
ADDED_IDENTITY_OPTIONAL = {"box": None, "number_density": None, "aspect": None,
                           "orientation": None, "steric_ramp": 0.0}
ADDED_SWEEP_AXES = {"number_density", "steric_ramp"}


def _source(relative):
    with open(os.path.join(ROOT, relative), encoding="utf-8") as handle:
        return handle.read()


def test_every_field_is_declared_once_with_a_unit():
    names = SimulationConfig.field_names()
    assert names == tuple(f.name for f in registry.FIELDS)
    empty = [f.name for f in registry.FIELDS if not f.unit]
    print(f"{len(names)} config fields, {len(empty)} without a unit in the registry")
    assert empty == []
    for f in dataclasses.fields(SimulationConfig):
        assert f.metadata["field"] is registry.FIELD[f.name]
        assert f.default == registry.FIELD[f.name].default


def test_every_parameter_of_a_run_file_has_a_unit(tmp_path):
    from filsed_mpi.api import simulate

    path = simulate(scene="single", N=5, B=10.0, t_end=0.02, dt=0.01, output_interval=0.01,
                    error_estimate=True).write(str(tmp_path / "run.h5"))
    with h5py.File(path, "r") as h5:
        parameters = h5["parameters"]
        units = {key: parameters[key].attrs.get("unit", "") for key in parameters}
    if any(isinstance(u, bytes) for u in units.values()):
        units = {k: u.decode() if isinstance(u, bytes) else u for k, u in units.items()}
    missing = sorted(key for key, unit in units.items() if not unit)
    print(f"{len(units)} parameters in the run file, {len(missing)} without a unit: {missing}")
    assert set(units) == set(SimulationConfig.field_names())
    assert missing == []
    assert units == registry.FIELD_UNITS


def test_the_generated_tables_are_the_registry_and_the_old_tables():
    from filsed_mpi.analysis.table import COLUMN_UNITS
    from filsed_mpi.simulation.randomness import NUMERICS_FIELDS
    from filsed_mpi.store.runfile import PARAMETER_UNITS
    from filsed_mpi.sweep import spec

    assert registry.IDENTITY_OPTIONAL == {**OLD_IDENTITY_OPTIONAL, **ADDED_IDENTITY_OPTIONAL}
    assert spec.IDENTITY_OPTIONAL == registry.IDENTITY_OPTIONAL
    assert NUMERICS_FIELDS == OLD_NUMERICS_FIELDS
    assert registry.RANGES == OLD_RANGES
    assert set(spec.SWEEP_AXES) == OLD_SWEEP_AXES | ADDED_SWEEP_AXES
    assert set(spec.SWEEP_OWNED_FIELDS) == OLD_SWEEP_OWNED
    names = set(SimulationConfig.field_names())
    assert set(PARAMETER_UNITS) == names
    assert all(COLUMN_UNITS[name] == registry.unit_of(name) for name in names)
    generated = {"IDENTITY_OPTIONAL": registry.IDENTITY_OPTIONAL,
                 "NUMERICS_FIELDS": NUMERICS_FIELDS, "PARAMETER_UNITS": PARAMETER_UNITS,
                 "COLUMN_UNITS": COLUMN_UNITS, "SWEEP_AXES": registry.SWEEP_AXES,
                 "RANGES": registry.RANGES}
    print("generated from the registry: " + ", ".join(f"{k} ({len(v)})"
                                                      for k, v in generated.items()))


def test_the_options_of_simulate_are_the_registry_fields():
    from filsed_mpi.__main__ import build_parser

    parser = build_parser()
    simulate = parser._subparsers._group_actions[0].choices["simulate"]
    options = {action.dest for action in simulate._actions if action.option_strings}
    options -= {"help", "out", "json"}
    expected = {f.name for f in registry.FIELDS if f.group is not None}
    print(f"{len(options)} config options of simulate, {len(expected)} in the registry "
          f"(not options: {[f.name for f in registry.FIELDS if f.group is None]})")
    assert options == expected
    for action in simulate._actions:
        if action.dest in registry.FIELD and registry.FIELD[action.dest].choices is not None:
            assert tuple(action.choices) == registry.FIELD[action.dest].allowed()


def test_no_cloud_literal_in_config_or_spec():
    counts = {path: _source(path).count('"cloud"') + _source(path).count("'cloud'")
              for path in ("simulation/config.py", "sweep/spec.py")}
    print(f'"cloud" literals: {counts}')
    assert sum(counts.values()) == 0


def test_simulation_config_is_short():
    tree = ast.parse(_source("simulation/config.py"))
    cls = next(node for node in tree.body
               if isinstance(node, ast.ClassDef) and node.name == "SimulationConfig")
    lines = cls.end_lineno - cls.lineno + 1
    print(f"SimulationConfig: {lines} lines (at most 250)")
    assert lines <= 250


def test_a_new_field_needs_only_the_registry():
    """The generated tables follow the registry: a field added to it is in every one."""
    from filsed_mpi.__main__ import build_parser

    extra = registry.Field("wall_height", float | None, None, "L", "height of a wall, in L",
                           identity=None)
    saved = registry.FIELDS, registry.FIELD
    try:
        registry.FIELDS = saved[0] + (extra,)
        registry.FIELD = dict(saved[1], wall_height=extra)
        base = registry.config_fields()
        assert "wall_height" in {f.name for f in dataclasses.fields(base)}
        assert "wall_height" in [f.name for f in registry.cli_fields()]
        assert "wall_height" not in registry.CLI_ORDER  # appended to its group
        assert build_parser() is not None
    finally:
        registry.FIELDS, registry.FIELD = saved


def test_scene_labels_and_peclet_come_from_one_place():
    from filsed_mpi.sweep.spec import Task

    config = SimulationConfig(scene="III", B=100.0, d=0.5, perturbation=0.01, kT=0.01, seed=3,
                              dt=1e-3, order=1, mobility="rpy")
    assert Task(config, "x", 1.0).label == "III-B100-d0.5-p0.01-Pe100-s3"
    assert registry.peclet(0.0) == float("inf") and registry.thermal_energy(float("inf")) == 0
    assert registry.peclet(registry.thermal_energy(100.0)) == 100.0
    assert config.thermal and not SimulationConfig().thermal


def test_simulation_reads_no_file():
    """Initial-positions files are read in ``store/initial.py``; ``simulation/`` gets arrays."""
    readers = ("h5py", "np.load(", "open(", "os.path.isfile(")
    folder = os.path.join(ROOT, "simulation")
    found = []
    for where, _, names in os.walk(folder):
        for name in names:
            if name.endswith(".py"):
                text = open(os.path.join(where, name), encoding="utf-8").read()
                found += [f"{name}: {r}" for r in readers if r in text]
    print(f"file reads under simulation/: {len(found)} {found}")
    assert found == []


def test_a_new_scene_is_a_registered_class():
    """A scene brings its defaults, checks and start; the config names no scene."""
    import numpy as np
    import pytest

    from filsed_mpi.simulation import scenes
    from filsed_mpi.simulation.config import ConfigError

    @dataclasses.dataclass(frozen=True)
    class Column(scenes.Scene):
        def defaults(self, config):
            yield "contact", "repel"
            yield "mobility", "rpy"
            yield "repulsion", "explicit"

        def validate(self, config):
            if config.N > 20:
                raise ConfigError("N", "a column takes at most 20 beads")

        def start(self, config, rng_of):
            beads = np.zeros((3 * config.N, 3))
            beads[:, 0] = np.tile(np.linspace(-0.5, 0.5, config.N), 3)
            beads[:, 2] = np.repeat([0.0, 1.0, 2.0], config.N)
            return self, beads * config.L, None

    scenes.register_scene(Column("column", 3, "three filaments one above the other", ("A",)))
    try:
        config = SimulationConfig(scene="column", N=10).validate()
        assert (config.contact, config.mobility) == ("repel", "rpy")
        system, scene, positions = config.build()
        assert system.n_fil == 3 and positions.shape == (30, 3)
        with pytest.raises(ConfigError, match="at most 20"):
            SimulationConfig(scene="column", N=30).validate()
        with pytest.raises(ConfigError, match="for scene 'cloud' only"):
            SimulationConfig(scene="column", N=10, filaments=3).validate()
    finally:
        del scenes.SCENES["column"]

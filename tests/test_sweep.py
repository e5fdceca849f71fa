"""Sweep files -> tasks: validation, identities, order; bad files end before anything is written."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from filsed_mpi.simulation.config import SimulationConfig
from filsed_mpi.sweep.spec import (DEFAULT_SWEEP_TOML, SweepError, default_sweep, estimated_cost,
                              load_sweep, parse_sweep, task_identity)

ROOT = Path(__file__).resolve().parents[1]

GOOD = """
[sweep]
scenes = ["single", "III"]
B = [10, 100]
d = [0.3, 0.6]
t_end = 0.5
[run]
N = 10
dt = 0.02
"""


def test_product_skips_d_for_single_and_orders_most_expensive_first():
    sweep = parse_sweep(GOOD)
    labels = [task.label for task in sweep.tasks]
    assert sorted(labels) == sorted(["single-B10", "single-B100", "III-B10-d0.3",
                                     "III-B10-d0.6", "III-B100-d0.3", "III-B100-d0.6"])
    costs = [task.cost for task in sweep.tasks]
    assert costs == sorted(costs, reverse=True)
    assert all(task.config.scene == "III" for task in sweep.tasks[:4])
    assert sweep.checkpoint_seconds == 60.0 and sweep.checkpoint_steps is None


def test_identity_is_deterministic_and_ignores_int_versus_float():
    a = parse_sweep(GOOD)
    b = parse_sweep(GOOD.replace("B = [10, 100]", "B = [100.0, 10.0]"))
    assert sorted(a.task_ids()) == sorted(b.task_ids())
    config = SimulationConfig(scene="III", B=10.0, d=0.3, N=10, dt=0.02, t_end=0.5)
    assert task_identity(config) in a.task_ids()
    assert len(task_identity(config)) == 12


def test_log_range_overrides_and_pinned_runs():
    sweep = parse_sweep("""
[sweep]
scenes = ["single", "I"]
B = { log_from = 0.1, log_to = 1e3, count = 5 }
d = { from = 0.5, to = 1.0, count = 2 }
pin_separation = [false, true]
t_end = 1.0
[scene.single]
t_end = 2.0
N = 12
""")
    single = [t for t in sweep.tasks if t.config.scene == "single"]
    assert sorted(t.config.B for t in single) == [0.1, 1.0, 10.0, 100.0, 1000.0]
    assert all(t.config.t_end == 2.0 and t.config.N == 12 and t.config.d is None
               for t in single)
    pairs = [t for t in sweep.tasks if t.config.scene == "I"]
    assert len(pairs) == 5 * 2 * 2
    assert {t.config.pin_separation for t in pairs} == {False, True}
    assert all(t.config.N == 30 for t in pairs)


def test_checkpoint_settings():
    assert parse_sweep(GOOD + '[checkpoint]\nevery = "5min"\n').checkpoint_seconds == 300.0
    assert parse_sweep(GOOD + "[checkpoint]\nevery = 90\n").checkpoint_seconds == 90.0
    sweep = parse_sweep(GOOD + "[checkpoint]\nevery_steps = 500\n")
    assert sweep.checkpoint_steps == 500 and sweep.checkpoint_seconds is None


def test_run_keys_come_from_the_config_fields():
    allowed = set(SimulationConfig.field_names()) - {"scene", "B", "d", "t_end", "pin_separation",
                                                     "filaments", "radius",  # [sweep] axes
                                                     "seed"}  # seed: the [sweep] axis seeds
    with pytest.raises(SweepError) as error:
        parse_sweep(GOOD + "bogus = 1\n")
    for name in allowed:
        assert name in error.value.reason


@pytest.mark.parametrize("text, key, words", [
    ("[sweep\n", "", "not valid TOML"),
    ("[sweep]\nscenes=['I']\nB=[1]\nd=[1]\n[output]\n", "output", "unknown key"),
    ("[sweep]\nscenes=['I']\nB=[1]\nd=[1]\ncolour=1\n", "sweep.colour", "unknown key"),
    ("[sweep]\nscenes=['I']\nB=[1]\nd=[1]\n[run]\nrtoll=1e-6\n", "run.rtoll", "unknown key"),
    ("[sweep]\nscenes=['I']\nB=[1]\nd=[1]\n[run]\nB=3\n", "run.B", "set in [sweep]"),
    ("[sweep]\nscenes=['I']\nB=[1]\nd=[1]\n[run]\nN='30'\n", "run.N", "must be an integer"),
    ("[sweep]\nscenes=['I']\nB=['big']\nd=[1]\n", "sweep.B[0]", "must be a number"),
    ("[sweep]\nscenes=['I']\nB=[1]\nd=[1]\n[run]\nmobility=3\n", "run.mobility",
     "must be a string"),
    ("[sweep]\nscenes=['I']\nB=[1]\nd=[1]\n[checkpoint]\nevery='soon'\n", "checkpoint.every",
     "duration"),
    ("[sweep]\nscenes=[]\nB=[1]\n", "sweep.scenes", "empty"),
    ("[sweep]\nscenes=['I']\nB=[]\nd=[1]\n", "sweep.B", "empty"),
    ("[sweep]\nscenes=['I']\nB=[1]\n", "sweep.d", "needs distances"),
    ("[sweep]\nscenes=['IV']\nB=[1]\n", "sweep.scenes", "unknown scene"),
    ("[sweep]\nscenes=['I']\nB=[-1]\nd=[1]\n", "sweep.B", "> 0"),
    ("[sweep]\nscenes=['I']\nB=[1]\nd=[0.01]\n", "sweep.d", "2a"),
    ("[sweep]\nscenes=['I']\nB=[1]\nd=[1]\n[run]\nmobility='stokes'\n", "run.mobility",
     "one of"),
    ("[sweep]\nscenes=['I']\nB=[1]\nd=[1]\nt_end=1\n[run]\ndt=2\n", "run.dt", "t_end"),
    ("[sweep]\nscenes=['I']\nB=[1]\nd=[1]\n[scene.II]\nN=10\n", "scene.II", "not in sweep"),
    ("[sweep]\nscenes=['I']\nB={log_from=0,log_to=1,count=3}\nd=[1]\n", "sweep.B", "> 0"),
])
def test_each_class_of_mistake_names_the_key_and_reason(text, key, words):
    with pytest.raises(SweepError) as error:
        parse_sweep(text, source="bad.toml")
    assert error.value.key == key
    assert words in str(error.value)
    assert str(error.value).startswith("bad.toml")


def test_bad_sweep_on_the_command_line_exits_2_and_writes_nothing(tmp_path):
    sweep_file = tmp_path / "bad.toml"
    sweep_file.write_text("[sweep]\nscenes=['I']\nB=[1]\nd=[0.01]\n")
    out = tmp_path / "out"
    result = subprocess.run([sys.executable, "-m", "filsed_mpi", "run", str(sweep_file),
                             "--out", str(out)], capture_output=True, text=True, timeout=120,
                            cwd=tmp_path)
    assert result.returncode == 2
    assert f"{sweep_file}: sweep.d: must be > 2a" in result.stderr
    assert not out.exists()
    assert sorted(os.listdir(tmp_path)) == ["bad.toml"]


def test_default_sweep_is_the_one_in_jobs_and_documented():
    assert (ROOT / "jobs" / "default.toml").read_text() == DEFAULT_SWEEP_TOML
    sweep = default_sweep()
    assert {t.config.scene for t in sweep.tasks} == {"single", "I", "II", "III"}
    assert sorted(load_sweep(str(ROOT / "jobs" / "default.toml")).task_ids()) == sorted(
        sweep.task_ids())
    assert "filsed-default" in (ROOT / "README.md").read_text()


def test_example_sweeps_in_jobs_are_valid():
    for path in (ROOT / "jobs").glob("*.toml"):
        assert load_sweep(str(path)).tasks


def test_cost_grows_with_beads_and_steps():
    small = SimulationConfig(scene="single", N=10, t_end=1.0)
    assert estimated_cost(SimulationConfig(scene="I", d=0.5, N=10, t_end=1.0)) > \
        estimated_cost(small)
    assert estimated_cost(SimulationConfig(scene="single", N=10, t_end=2.0)) == \
        2 * estimated_cost(small)


def test_a_registry_axis_outside_the_fixed_ones_spans_the_product():
    # steric_ramp is an axis of the registry that no scene owns: it multiplies the tasks, and
    # its identity value (0, the hard onset) leaves the other tasks' identities as they were
    suspension = """
[sweep]
scenes = ["suspension"]
B = [1]
number_density = [0.5, 2.0]
filaments = 4
seeds = [0, 1]
t_end = 0.5
[run]
N = 8
"""
    plain = parse_sweep(suspension)
    ramped = parse_sweep(suspension.replace("seeds =", "steric_ramp = [0.0, 0.5]\nseeds ="))
    assert len(ramped.tasks) == 2 * len(plain.tasks) == 8
    assert set(plain.task_ids()) < set(ramped.task_ids())
    assert sorted({t.config.steric_ramp for t in ramped.tasks}) == [0.0, 0.5]
    assert all(("-r0.5" in t.label) == (t.config.steric_ramp == 0.5)
               for t in ramped.tasks)
    with pytest.raises(SweepError, match="steric_ramp"):
        parse_sweep(suspension.replace("seeds =", "steric_ramp = [0.5]\nseeds =")
                    + "steric_ramp = 0.5\n")


SUSPENSION_SWEEP = ("[sweep]\nscenes = ['suspension']\nB = [10]\nfilaments = 3\n{sweep}\n"
                    "[run]\nN = 6\n{run}\n")


@pytest.mark.parametrize("sweep_lines, run_lines, key, words", [
    ("", "aspect = [1, 1, 2]", "run.aspect", "goes with number_density"),
    ("", "", "box", "(or number_density with filaments)"),
])
def test_a_sweep_files_config_errors_use_its_keys_not_options(sweep_lines, run_lines, key,
                                                              words):
    """Issue 19 trial: a config error from a sweep file names the file's keys
    (``number_density``), not the ``simulate`` options (``--number-density``)."""
    with pytest.raises(SweepError) as error:
        parse_sweep(SUSPENSION_SWEEP.format(sweep=sweep_lines, run=run_lines),
                    source="bad.toml")
    assert error.value.key == key
    assert words in str(error.value) and "--" not in str(error.value)


def test_a_density_that_makes_the_box_too_small_is_the_densitys_error():
    """3 filaments at n L^3 = 60 make a 0.37 L cube, below the 0.5 L edge: the error names
    number_density (the key the user wrote) and the densities a cube allows."""
    from filsed_mpi.simulation.validation import ConfigError

    with pytest.raises(SweepError) as error:
        parse_sweep(SUSPENSION_SWEEP.format(sweep="number_density = [1, 60]", run=""),
                    source="bad.toml")
    assert error.value.key == "sweep.number_density"
    assert "makes the box 0.368403 x 0.368403 x 0.368403 L" in str(error.value)
    assert "n L^3 in [1e-06, 24] for 3 filaments" in str(error.value)
    with pytest.raises(ConfigError) as cli:  # the same on the command line's config
        SimulationConfig(scene="suspension", filaments=3, N=6, number_density=60.0).validate()
    assert cli.value.field == "number_density"
    # a box given out of range stays the box's error
    with pytest.raises(ConfigError) as given:
        SimulationConfig(scene="suspension", filaments=3, N=6, box=(0.3, 1.0, 1.0)).validate()
    assert given.value.field == "box"


def test_the_default_sweep_ends_clean_where_oseen_has_no_solution():
    """Issue 22, item 12: scene II at B = 100, d = 0.5 ended `inaccurate` with Oseen (its pair
    approaches into the tension singularity, docs/model.md §2: error estimate of A 0.53 of its
    value); the default sweep runs scene II with RPY, where the pair meets (`collide`) with
    small error estimates. The other scenes keep the paper's Oseen."""
    from filsed_mpi.simulation.solver import Simulation

    sweep = default_sweep()
    assert {t.config.mobility for t in sweep.tasks if t.config.scene == "II"} == {"rpy"}
    assert {t.config.mobility for t in sweep.tasks if t.config.scene != "II"} == {"oseen"}
    (task,) = [t for t in sweep.tasks if t.config.scene == "II" and t.config.B == 100
               and t.config.d == 0.5]
    simulation = Simulation(task.config)
    report = simulation.run()
    assert report.outcome == "collide", report.reason
    errors = simulation.errors()
    assert np.max(np.abs(errors["A_error"])) < 1e-3  # L (A itself is about 0.15 L)
    assert np.max(errors["position_error"]) < 1e-2  # L (Oseen: 3.9 L at B = 100, d = 0.2)

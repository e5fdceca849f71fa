"""Seeded perturbations (simulation/randomness.py, SimulationConfig.perturbation/seed) and the
sweep axis ``seeds``."""
import dataclasses

import numpy as np
import pytest

from filsed_mpi.model.constraints import max_bond_error
from filsed_mpi.simulation import randomness
from filsed_mpi.simulation.config import ConfigError, SimulationConfig
from filsed_mpi.sweep.spec import SweepError, parse_sweep, task_identity


def start(**kw):
    config = SimulationConfig(**kw).validate()
    return config, config.build()[2]


def test_default_draws_nothing_and_is_the_straight_start(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a random number was drawn")
    monkeypatch.setattr(randomness, "generator", refuse)
    config, positions = start(scene="III", d=0.5, seed=7)
    straight = config.build()[1].initial_positions(30, 1.0, 0.5)
    assert np.array_equal(positions, straight)


def test_identity_unchanged_at_defaults_and_new_otherwise():
    base = SimulationConfig(scene="III", B=10.0, d=0.5)
    assert task_identity(base) == task_identity(dataclasses.replace(base, seed=0,
                                                                    perturbation=0.0))
    ids = {task_identity(dataclasses.replace(base, seed=s, perturbation=p))
           for s in (0, 1) for p in (0.0, 1e-3)}
    assert len(ids) == 4


@pytest.mark.parametrize("scene,d", [("single", None), ("III", 0.2), ("II", 0.5)])
def test_perturbed_start_is_reproducible_on_the_bonds_transverse_and_centred(scene, d):
    kw = dict(scene=scene, d=d, perturbation=1e-2, seed=3)
    config, p1 = start(**kw)
    _, p2 = start(**kw)
    assert np.array_equal(p1, p2)
    straight = SimulationConfig(scene=scene, d=d).build()[2]
    n_fil = len(p1) // 30
    assert max_bond_error(p1, n_fil, 30, 1.0 / 29) < 1e-12
    delta = (p1 - straight).reshape(n_fil, 30, 3)
    # centres kept; rms displacement near the amplitude; transverse: y and z carry it
    assert np.abs(delta.mean(axis=1)).max() < 1e-12
    rms = np.sqrt((delta[..., 1:] ** 2).sum(axis=-1).mean())
    assert 0.5e-2 < rms < 1.4e-2
    # the bond projection moves beads along the axis at second order, (1e-2 / b)^2 b ~ 0.1 b:
    # measured up to 0.27 b at the ends (the kinked chain is shorter end to end)
    assert np.abs(delta[..., 0]).max() < 0.4 / 29


def test_seeds_and_parameters_give_independent_draws_numerics_do_not():
    base = dict(scene="single", B=1000.0, perturbation=1e-2)
    _, a = start(seed=0, **base)
    _, b = start(seed=1, **base)
    _, c = start(seed=0, **dict(base, B=1001.0))
    _, same = start(seed=0, rtol=1e-6, t_end=5.0, **base)
    z = [p[:, 2] - p[:, 2].mean() for p in (a, b, c)]
    assert abs(np.corrcoef(z[0], z[1])[0, 1]) < 0.6
    assert abs(np.corrcoef(z[0], z[2])[0, 1]) < 0.6
    assert np.array_equal(a, same)


def test_generator_streams_differ_and_are_pcg64():
    config = SimulationConfig(perturbation=1e-3, seed=5)
    g0, g1 = randomness.generator(config, "initial"), randomness.generator(config, "thermal")
    assert isinstance(g0.bit_generator, np.random.PCG64)
    assert g0.random() != g1.random()
    with pytest.raises(ValueError):
        randomness.generator(config, "other")


@pytest.mark.parametrize("field,value", [("perturbation", -1e-3), ("perturbation", 0.2),
                                         ("perturbation", True), ("seed", -1),
                                         ("seed", 1.5), ("seed", True)])
def test_validation(field, value):
    with pytest.raises(ConfigError) as info:
        SimulationConfig(**{field: value}).validate()
    assert info.value.field == field


def test_sweep_axis_seeds():
    text = """[sweep]
scenes = ["single"]
B = [100]
seeds = %s
[run]
perturbation = 0.001
"""
    assert sorted(t.config.seed for t in parse_sweep(text % "[0, 1, 2]").tasks) == [0, 1, 2]
    assert sorted(t.config.seed for t in parse_sweep(text % "{ count = 16 }").tasks) \
        == list(range(16))
    assert sorted(t.config.seed for t in parse_sweep(text % "{ first = 4, count = 2 }").tasks) \
        == [4, 5]
    assert parse_sweep(text % "[3]").tasks[0].label == "single-B100-p0.001-s3"
    for bad in ("[-1]", "{ count = 0 }", "{ count = 1000000 }", "[]", "\"a\"", "{ n = 2 }"):
        with pytest.raises(SweepError):
            parse_sweep(text % bad)
    with pytest.raises(SweepError):
        parse_sweep(text.replace("perturbation", "seed") % "[1]")


def test_sweep_axis_perturbations_and_scene_override():
    text = """[sweep]
scenes = ["single", "III"]
B = [100]
d = [0.2]
seeds = { count = 2 }
perturbations = [1e-3, 1e-2]
[scene.III]
seeds = [5]
perturbations = [1e-2]
"""
    tasks = parse_sweep(text).tasks
    single = sorted((t.config.perturbation, t.config.seed) for t in tasks
                    if t.config.scene == "single")
    assert single == [(1e-3, 0), (1e-3, 1), (1e-2, 0), (1e-2, 1)]
    assert [(t.config.perturbation, t.config.seed) for t in tasks
            if t.config.scene == "III"] == [(1e-2, 5)]
    with pytest.raises(SweepError):
        parse_sweep(text + "[run]\nperturbation = 0.001\n")
    with pytest.raises(SweepError):
        parse_sweep(text.replace("[1e-3, 1e-2]", "[0.5]"))

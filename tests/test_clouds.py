"""Clouds of many filaments (docs/clouds.md): placement, initial files, cell-list contacts,
cloud observables, summaries, and the drop-like settling speed (issue 12, validation (b)).

Budget: under 60 s together (measured ~25 s on the shared 2-core machine, numba warm).
"""
import json
import subprocess
import sys

import h5py
import numpy as np
import pytest

from filsed_mpi.__main__ import main
from run_helpers import assert_continuation_is_bitwise
from filsed_mpi.model.contacts import (closest_interfilament_pair, closest_nonbonded_pair,
                                       closest_pair, closest_pair_cells, steric_force,
                                       steric_force_cells)
from filsed_mpi.simulation.config import ConfigError, SimulationConfig
from filsed_mpi.simulation.fields import IDENTITY_OPTIONAL
from filsed_mpi.store.initial import with_initial
from filsed_mpi.simulation.integrators.base import overdamped_velocity
from filsed_mpi.simulation.observables import LEFT_FACTOR, measure
from filsed_mpi.simulation.randomness import parameter_key
from filsed_mpi.simulation.scenes import cloud_scene
from filsed_mpi.simulation.solver import Simulation
from filsed_mpi.store.runfile import SUMMARY_MAX_FILAMENTS, condensed


def random_chains(rng, n_fil, N, box, b=None):
    """``n_fil`` random-walk chains of ``N`` beads with bonds ``b`` in a cube of side ``box``:
    crowded enough that many non-bonded pairs are within ``2a = b``."""
    b = 1.0 / (N - 1) if b is None else b
    steps = rng.normal(size=(n_fil, N - 1, 3))
    steps *= b / np.linalg.norm(steps, axis=2, keepdims=True)
    chains = np.concatenate([np.zeros((n_fil, 1, 3)), np.cumsum(steps, axis=1)], axis=1)
    chains += rng.uniform(0, box, size=(n_fil, 1, 3))
    return np.ascontiguousarray(chains.reshape(-1, 3))


# ------------------------------------------------------------------ cell lists == all pairs

@pytest.mark.parametrize("seed", range(4))
def test_cell_list_finds_the_pairs_all_pairs_find(seed):
    rng = np.random.default_rng(seed)
    n_fil, N = 40, 8
    a = 0.5 / (N - 1)
    positions = random_chains(rng, n_fil, N, box=1.5)
    stiffness = 7.0
    direct = steric_force(positions, n_fil, N, a, stiffness, np.zeros_like(positions))
    cells = steric_force_cells(positions, n_fil, N, a, stiffness, np.zeros_like(positions))
    assert np.abs(direct).max() > 0  # there are overlaps to find
    np.testing.assert_allclose(cells, direct, rtol=1e-12, atol=1e-12 * np.abs(direct).max())
    for cutoff in (2 * a, 0.3, 5.0):  # the closest pair is exact whenever it is within cutoff
        for only in (False, True):
            exact = (closest_interfilament_pair if only else
                     lambda p, m, n: closest_nonbonded_pair(p, m, n))(positions, n_fil, N)
            found = closest_pair_cells(positions, n_fil, N, cutoff, only)
            if exact[0] < cutoff:
                assert found[0] == exact[0] and {found[1], found[2]} == {exact[1], exact[2]}
            else:
                assert found == (np.inf, -1, -1)


def test_dispatch_keeps_the_all_pairs_kernels_for_small_systems():
    rng = np.random.default_rng(7)
    positions = random_chains(rng, 2, 30, box=0.5)
    assert closest_pair(positions, 2, 30, 1 / 29) == closest_nonbonded_pair(positions, 2, 30)


# ------------------------------------------------------------------ placement and files

def cloud(**fields):
    values = dict(scene="cloud", filaments=60, radius=3.0, N=8, B=100.0)
    values.update(fields)
    return SimulationConfig(**values).validate()


def test_cloud_start_is_horizontal_straight_inside_the_sphere_and_apart():
    config = cloud()
    system, scene, positions = config.build()
    M, N, L = 60, 8, 1.0
    assert system.n_fil == scene.n_fil == M and scene.radius == 3.0
    chains = positions.reshape(M, N, 3)
    assert np.ptp(chains[:, :, 2], axis=1).max() == 0.0  # perpendicular to the field
    bonds = np.linalg.norm(np.diff(chains, axis=1), axis=2)
    np.testing.assert_allclose(bonds, L / (N - 1), rtol=1e-13)
    centres = chains.mean(axis=1)
    assert np.linalg.norm(centres, axis=1).max() <= 3.0
    distance, _, _ = closest_interfilament_pair(positions, M, N)
    assert distance > L / (N - 1)
    again = cloud().build()[2]
    other = cloud(seed=1).build()[2]
    assert np.array_equal(again, positions) and not np.array_equal(other, positions)


def test_cloud_defaults_to_repel_and_paper_identities_stay():
    assert cloud().contact == "repel"
    assert cloud(contact="stop").contact == "stop"
    paper = SimulationConfig(scene="III", d=0.5)
    assert paper.contact == "stop"
    assert paper.as_dict() == dict(SimulationConfig(scene="III", d=0.5, contact="stop")
                                   .as_dict())
    for name in ("filaments", "radius", "initial"):
        assert IDENTITY_OPTIONAL[name] is None
    assert parameter_key(paper) == parameter_key(SimulationConfig(scene="III", d=0.5,
                                                                  contact="stop"))


@pytest.mark.parametrize("fields,field", [
    (dict(filaments=None), "filaments"),
    (dict(filaments=0), "filaments"),
    (dict(filaments=20000), "filaments"),
    (dict(radius=None), "radius"),
    (dict(radius=-1.0), "radius"),
    (dict(filaments=2000, radius=1.0), "radius"),  # bead volume fraction 1.5 > 0.64
    (dict(d=0.5), "d"),
    (dict(tilt=0.2), "tilt"),
])
def test_bad_clouds_are_refused_naming_the_field(fields, field):
    with pytest.raises(ConfigError) as caught:
        cloud(**fields)
    assert caught.value.field == field


def test_paper_scenes_refuse_cloud_fields():
    with pytest.raises(ConfigError) as caught:
        SimulationConfig(scene="single", filaments=3).validate()
    assert caught.value.field == "filaments"


@pytest.mark.parametrize("fields", [dict(filaments=300, radius=0.6),  # volume 0.54 < 0.64
                                    dict(filaments=1000, radius=0.5, N=30)])  # issue 22: 98 s
def test_a_jammed_placement_is_refused_before_any_placement(fields, monkeypatch):
    """Packings the volume bound passes but random placement cannot reach are refused when the
    config is validated (the excluded-volume estimate), before a single candidate is drawn."""
    from filsed_mpi.simulation import scenes

    def never(*args, **kwargs):
        raise AssertionError("placement was attempted")

    monkeypatch.setattr(scenes, "cloud_positions", never)
    with pytest.raises(ConfigError) as caught:
        Simulation(SimulationConfig(**{**dict(scene="cloud", N=8, B=100.0), **fields}))
    assert caught.value.field == "radius" and "tries" in str(caught.value)


def test_a_placement_that_runs_out_of_tries_is_one_config_error_naming_radius(monkeypatch):
    """The per-filament bound on candidates still ends a placement that jams (the estimate
    switched off here) in one ConfigError naming the radius."""
    from filsed_mpi.simulation import scenes

    monkeypatch.setattr(scenes, "expected_tries", lambda *args: 1.0)
    with pytest.raises(ConfigError) as caught:
        Simulation(cloud(filaments=300, radius=0.6))
    assert caught.value.field == "radius" and "random placement failed" in str(caught.value)


@pytest.mark.parametrize("suffix", [".npy", ".h5"])
def test_initial_file_gives_the_same_start(tmp_path, suffix):
    system, scene, positions = cloud(filaments=12, radius=2.0).build()
    path = str(tmp_path / f"start{suffix}")
    beads = positions.reshape(12, 8, 3)
    if suffix == ".npy":
        np.save(path, beads)
    else:
        with h5py.File(path, "w") as h5:
            h5["positions"] = beads
    from_file = with_initial(SimulationConfig(scene="cloud", initial=path, N=8, B=100.0))
    from_file.validate()
    s2, scene2, p2 = from_file.build()
    assert np.array_equal(p2, positions) and s2.n_fil == 12
    centres = beads.mean(axis=1)
    assert scene2.radius == pytest.approx(np.linalg.norm(centres - centres.mean(0), axis=1).max())


def _bad_initial(tmp_path, kind):
    beads = cloud(filaments=4, radius=2.0).build()[2].reshape(4, 8, 3)
    if kind == "shape":
        beads = beads[:, :, :2]
    elif kind == "bonds":
        beads = beads.copy()
        beads[0, 0, 0] -= 1e-6
    elif kind == "overlap":
        beads = beads.copy()
        beads[1] = beads[0] + np.array([0.0, 0.0, 0.05])
    elif kind == "finite":
        beads = beads.copy()
        beads[2, 3, 1] = np.nan
    path = str(tmp_path / "bad.npy")
    np.save(path, beads)
    return path


@pytest.mark.parametrize("kind,fragment", [("shape", "shape"), ("bonds", "bond"),
                                           ("overlap", "closer than contact"),
                                           ("finite", "finite")])
def test_bad_initial_files_are_one_line_errors(tmp_path, kind, fragment, capsys):
    path = _bad_initial(tmp_path, kind)
    status = main(["simulate", "--scene", "cloud", "--initial", path, "--N", "8"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(lines) == 1
    assert "--initial" in lines[0] and fragment in lines[0]


def test_initial_refuses_missing_files_wrong_N_and_other_scenes(tmp_path):
    path = _bad_initial(tmp_path, "none")
    for fields, field in [(dict(initial=str(tmp_path / "nope.npy")), "initial"),
                          (dict(initial=path, N=9), "initial"),
                          (dict(initial=path, filaments=5), "filaments")]:
        with pytest.raises(ConfigError) as caught:
            with_initial(SimulationConfig(scene="cloud", **{"N": 8, **fields})).validate()
        assert caught.value.field == field
    with pytest.raises(ConfigError) as caught:
        SimulationConfig(scene="single", initial=path, N=8).validate()
    assert caught.value.field == "initial"


# ------------------------------------------------------------------ observables

def test_cloud_observables_of_a_known_configuration():
    # four straight filaments, centres at +-2 on x and y, one of them far out
    N = 5
    line = np.column_stack([np.linspace(-0.5, 0.5, N), np.zeros(N), np.zeros(N)])
    centres = np.array([[2.0, 0, 0], [-2.0, 0, 0], [0, 2.0, 0], [0, -2.0, 9.0]])
    positions = np.concatenate([line + c for c in centres])
    system = SimulationConfig(scene="cloud", filaments=4, radius=2.0, N=N).build()[0]
    scene = cloud_scene(4, radius=2.0)
    velocities = np.zeros_like(positions)
    velocities[:, 2] = -np.repeat([1.0, 2.0, 3.0, 4.0], N) * system.velocity_unit
    values = measure(scene, system, positions, velocities, origin=np.array([0, 0, 10.0]))
    C = centres.mean(axis=0)
    assert values["v_mean"] == pytest.approx(2.5)
    np.testing.assert_allclose(values["v"], [1, 2, 3, 4])
    np.testing.assert_allclose(values["centre"], C + [0, 0, 10.0])
    assert values["R_g"] == pytest.approx(np.sqrt(np.mean(((centres - C) ** 2).sum(1))))
    far = np.linalg.norm(centres - C, axis=1) > LEFT_FACTOR * 2.0
    assert values["n_left"] == far.sum() == 1
    np.testing.assert_allclose(values["tilt"], 0.0)
    np.testing.assert_allclose(values["A"], 0.0)


def test_many_filaments_summarised_not_listed(tmp_path, capsys):
    M = SUMMARY_MAX_FILAMENTS + 2
    out = tmp_path / "cloud.h5"
    status = main(["simulate", "--scene", "cloud", "--filaments", str(M), "--radius", "1.5",
                   "--N", "4", "--t-end", "0.02", "--dt", "0.01", "--out", str(out),
                   "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert status == 0 and summary["parameters"]["contact"] == "repel"
    assert set(summary["observables"]["v"]) == {"mean", "std", "min", "max"}
    assert isinstance(summary["errors"]["v_error"], float)
    with h5py.File(out, "r") as h5:
        v = h5["timeseries/v"][:]
        assert v.shape == (2, M) and h5["timeseries/centre"].shape == (2, 3)  # t = 0, t_end
        assert summary["observables"]["v"]["mean"] == pytest.approx(v[-1].mean())
        assert summary["observables"]["v_mean"] == pytest.approx(v[-1].mean())
        assert h5["particles/filaments/position/value"].shape == (2, M * 4, 3)
    from filsed_mpi.analysis.movie import make_movie  # the movie draws M filaments

    frames, trajectory = make_movie(str(out), str(tmp_path / "cloud.gif"), fmt="gif", dpi=40)
    assert frames == 2 and trajectory["n_filaments"] == M
    few, few_errors = condensed({"v": [1.0, 2.0]}, {"v_error": [0.1, 0.2]}, 2)
    assert few == {"v": [1.0, 2.0]} and few_errors == {"v_error": [0.1, 0.2]}


# ------------------------------------------------------------------ validation (b)

def single_filament_speed(N, mobility):
    config = SimulationConfig(scene="cloud", filaments=1, radius=1e-3, N=N, mobility=mobility)
    system, _, positions = config.validate().build()
    return -overdamped_velocity(system, positions)[:, 2].mean() / system.velocity_unit


@pytest.mark.parametrize("mobility", ["oseen", "rpy"])
def test_cloud_settles_like_a_drop(mobility):
    """Hadamard-Rybczynski at viscosity ratio 1: a cloud of M filaments in a sphere of radius
    R settles (6/5) F_total / (6 pi eta R) = 0.8 M L / (R ln(L/b)) faster than one filament.

    Its mean filament velocity, minus an isolated filament's (horizontal: any azimuth gives
    the same), is compared with the drop velocity times (M - 1)/M: a filament is not pushed
    by its own Stokeslet, and the mean over M random positions of the other M - 1 Stokeslets
    is (M - 1)/M of the continuum's (1% at M = 100). R = 10 L keeps the filaments' near-field
    corrections, O((L/R)^2 ln(R/L)), at the percent level. Exact instantaneous velocities,
    10 seeds (the seed-to-seed spread is ~2%, so their mean is good to ~0.6%; measured
    numbers for more M, R and seeds are in docs/clouds.md)."""
    M, N, R = 100, 8, 10.0
    single = single_filament_speed(N, mobility)
    theory = 0.8 * M / (R * np.log(N - 1)) * (M - 1) / M
    excess, point_sums = [], []
    for seed in range(10):
        system, _, positions = cloud(filaments=M, radius=R, seed=seed,
                                     mobility=mobility).build()
        u = overdamped_velocity(system, positions).reshape(M, N, 3)
        excess.append(-u[:, :, 2].mean() / system.velocity_unit - single)
        # the same cloud as point Stokeslets at the filament centres (far field of both)
        centres = positions.reshape(M, N, 3).mean(axis=1)
        d = centres[:, None] - centres[None]
        r = np.linalg.norm(d, axis=2)
        np.fill_diagonal(r, np.inf)
        stokeslet = (1 + (d[..., 2] / r) ** 2) / r / (8 * np.pi * system.eta)
        point_sums.append(system.total_force * stokeslet.sum(axis=1).mean()
                          / system.velocity_unit)
    excess, point_sums = np.array(excess), np.array(point_sums)
    assert abs(excess.mean() / theory - 1) < 0.05
    # configuration by configuration the filaments act on each other as point forces: the
    # difference is the near-field O((L/r)^2) of close pairs, far below the seeds' spread
    np.testing.assert_allclose(excess, point_sums, rtol=0.01)
    assert np.std(excess / theory) > 0.003  # the seeds do differ: the mean is a real average


# ------------------------------------------------------------------ sweeps and gather

CLOUD_SWEEP = """\
[sweep]
scenes = ["cloud"]
B = [10, 1000]
filaments = [3, 6]
radius = 1.5
t_end = 0.04
[run]
N = 4
dt = 0.02
"""


def test_cloud_sweep_axes_and_gather(tmp_path, capsys):
    from filsed_mpi.analysis.clouds import drop_velocity
    from filsed_mpi.simulation.record import isolated_speed as single_speed
    from filsed_mpi.sweep.spec import SweepError, parse_sweep

    sweep = parse_sweep(CLOUD_SWEEP)
    assert sorted((t.config.B, t.config.filaments, t.config.radius) for t in sweep.tasks) == \
        [(10.0, 3, 1.5), (10.0, 6, 1.5), (1000.0, 3, 1.5), (1000.0, 6, 1.5)]
    # a cloud's unset contact and mobility resolve to repel and rpy (touching beads)
    assert all(t.config.contact == "repel" and t.config.mobility == "rpy" and "-M" in t.name
               for t in sweep.tasks)
    with pytest.raises(SweepError):
        parse_sweep(CLOUD_SWEEP.replace("filaments = [3, 6]", "filaments = [3.5]"))
    path = tmp_path / "cloud.toml"
    path.write_text(CLOUD_SWEEP)
    out = tmp_path / "sweep"
    # `run` in a subprocess: mpi4py initialised in this process would leave the singleton's
    # environment to every later test that launches MPI jobs (they then fail to start, silently)
    subprocess.run([sys.executable, "-m", "filsed_mpi", "run", str(path), "--out", str(out)],
                   check=True, capture_output=True, timeout=600)
    assert main(["gather", str(out)]) == 0
    capsys.readouterr()
    rows = list(__import__("csv").DictReader(open(out / "clouds.csv")))
    assert len(rows) == 4
    for row in rows:
        M, N, B = int(row["filaments"]), int(row["N"]), float(row["B"])
        assert float(row["theory"]) == pytest.approx(drop_velocity(M, 1.5, N), rel=1e-5)
        assert row["mobility"] == "rpy"
        assert float(row["v_single"]) == pytest.approx(single_speed(N, B, "rpy"), rel=1e-5)
        assert float(row["excess"]) > 0  # a cloud settles faster than one filament
        assert 0.0 <= float(row["left_fraction"]) <= 1.0
    for stem in ("cloud_velocity", "cloud_leakage"):
        assert (out / "figures" / f"{stem}.png").exists()
    assert "## Clouds" in (out / "report.md").read_text()


def test_a_cloud_continued_from_its_state_is_the_uninterrupted_run():
    config = SimulationConfig(scene="cloud", filaments=5, radius=1.0, N=5, B=100.0,
                              t_end=0.05, rtol=1e-3)
    assert_continuation_is_bitwise(config)



def _full_comparison(beads, c, near, placed, centres, reach, contact2):
    """``scenes._touches`` as it was: one comparison with every bead of the near filaments."""
    others = placed[near].reshape(-1, 3)
    return ((beads[:, None, :] - others[None, :, :]) ** 2).sum(axis=2).min() <= contact2


def test_placement_compares_nearest_filaments_first_with_the_same_result(monkeypatch):
    """A dense cloud (100 filaments of 12 beads in R = 0.9 L) is placed bit for bit as with the
    full comparison with every near bead (``_touches`` leaves out centres beyond ``L + 2a``
    and stops at the first touch: the same decisions), and a jammed one (60 x 10 in
    R = 0.65 L) is refused by both. (Speed, measured: 300 x 30 at R = 0.981 L 24.1 -> 2.9 s,
    docs/clouds.md.)"""
    from filsed_mpi.simulation import scenes
    placed = scenes.cloud_positions(100, 12, 1.0, 0.9, np.random.default_rng(1))
    with pytest.raises(scenes.PackingError):
        scenes.cloud_positions(60, 10, 1.0, 0.65, np.random.default_rng(1))
    monkeypatch.setattr(scenes, "_touches", _full_comparison)
    assert np.array_equal(scenes.cloud_positions(100, 12, 1.0, 0.9, np.random.default_rng(1)),
                          placed)
    with pytest.raises(scenes.PackingError):
        scenes.cloud_positions(60, 10, 1.0, 0.65, np.random.default_rng(1))

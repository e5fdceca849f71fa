"""Scene ``suspension`` (issue 19, docs/suspensions.md): filaments in a periodic box.

The minimum-image contacts against brute force; the random start (in the box, straight, apart
under the minimum image, isotropic or horizontal); the config's defaults and refusals; the
observables of known configurations; (e) one filament in boxes of growing size against
Hasimoto's leading periodic correction; (f) a continued run is the uninterrupted one, the
sweep axes, the H5MD box that MDAnalysis reads.
"""
import dataclasses
import math

import h5py
import numpy as np
import pytest

from filsed_mpi.__main__ import main
from run_helpers import assert_continuation_is_bitwise
from filsed_mpi.model.contacts import closest_pair, steric_contacts, steric_force, \
    steric_force_periodic
from filsed_mpi.model.ewald import finufft_available
from filsed_mpi.simulation.config import ConfigError, SimulationConfig
from filsed_mpi.simulation.integrators.base import overdamped_velocity
from filsed_mpi.simulation.observables import horizontal_structure_factor
from filsed_mpi.simulation.record import isolated_speed
from filsed_mpi.simulation.suspension import expected_tries, suspension_positions

needs_finufft = pytest.mark.skipif(not finufft_available(), reason="finufft not installed")
HASIMOTO = 2.837297


def random_chains(rng, n_fil, N, box):
    """Random-walk chains (bonds ``1/(N-1)``) started anywhere in ``box``, crossing its faces."""
    b = 1.0 / (N - 1)
    steps = rng.normal(size=(n_fil, N - 1, 3))
    steps *= b / np.linalg.norm(steps, axis=2, keepdims=True)
    chains = np.concatenate([np.zeros((n_fil, 1, 3)), np.cumsum(steps, axis=1)], axis=1)
    chains += rng.uniform(-1, 2, size=(n_fil, 1, 3)) * np.asarray(box)
    return np.ascontiguousarray(chains.reshape(-1, 3))


def brute_pairs(positions, n_fil, N, cutoff, box):
    """Every non-bonded pair closer than ``cutoff`` under the minimum image, by all pairs."""
    out = {}
    for i in range(len(positions)):
        for j in range(i + 1, len(positions)):
            if j == i + 1 and j // N == i // N:
                continue
            d = positions[i] - positions[j]
            d -= box * np.rint(d / box)
            r = float(np.linalg.norm(d))
            if r < cutoff:
                out[(i, j)] = (r, d)
    return out


# ------------------------------------------------------------------ minimum-image contacts

@pytest.mark.parametrize("box", [(1.0, 1.2, 0.8), (0.3, 0.4, 0.35), (2.0, 2.0, 2.0)])
def test_periodic_contacts_are_the_brute_force_minimum_image(box):
    """The cell list (or all pairs for boxes of fewer than three cells) finds the minimum-image
    pairs brute force finds, and the force is their steric force."""
    rng = np.random.default_rng(7)
    n_fil, N = 12, 8
    box = np.asarray(box)
    r = random_chains(rng, n_fil, N, box)
    a = 0.5 / (N - 1)
    expected = brute_pairs(r, n_fil, N, 2 * a, box)
    assert expected, "the configuration must hold contacts"
    first, second, normals, stiffnesses = steric_contacts(r, n_fil, N, a, box, 7.0)
    assert np.all(stiffnesses == 7.0)  # a hard onset: every pair at k
    found = {(int(i), int(j)): n for i, j, n in zip(first, second, normals)}
    assert set(found) == set(expected)
    for pair, (dist, d) in expected.items():
        np.testing.assert_allclose(found[pair], d / dist, rtol=0, atol=1e-14)
    distance, i, j = closest_pair(r, n_fil, N, 2 * a, box=box)
    assert (i, j) == min(expected, key=lambda p: expected[p][0])
    force = steric_force_periodic(r, n_fil, N, a, 7.0, box, np.zeros_like(r))
    manual = np.zeros_like(r)
    for (i, j), (dist, d) in expected.items():
        manual[i] += 7.0 * (2 * a - dist) * d / dist
        manual[j] -= 7.0 * (2 * a - dist) * d / dist
    np.testing.assert_allclose(force, manual, rtol=0, atol=1e-12)


def test_a_contact_across_a_face_acts_like_the_shifted_one():
    """Two filaments touching through the face x = Lx push each other as they would if one were
    shifted by Lx: the same steric force (the minimum image), none without the box."""
    N, box = 5, np.array([1.5, 1.5, 1.5])
    b = 1.0 / (N - 1)
    one = np.zeros((N, 3))
    one[:, 1] = b * np.arange(N)
    two = one + [1.5 - 0.9 * b, 0.0, 0.0]  # 0.9 b from the first across the face
    r = np.concatenate([one, two])
    shifted = np.concatenate([one, two - [1.5, 0.0, 0.0]])
    a = 0.5 * b
    periodic = steric_force_periodic(r, 2, N, a, 3.0, box, np.zeros_like(r))
    free = steric_force(shifted, 2, N, a, 3.0, np.zeros_like(r))
    np.testing.assert_allclose(periodic, free, rtol=1e-13, atol=1e-15)
    assert np.abs(free).max() > 0
    assert np.abs(steric_force(r, 2, N, a, 3.0, np.zeros_like(r))).max() == 0.0


# ------------------------------------------------------------------ the random start

def _start(**fields):
    config = SimulationConfig(scene="suspension", **fields).validate()
    return config, *config.build()


@pytest.mark.parametrize("orientation", ["isotropic", "horizontal"])
def test_the_start_is_straight_in_the_box_and_apart(orientation):
    config, system, scene, r = _start(filaments=40, N=8, number_density=2.0,
                                      orientation=orientation, seed=3)
    box = np.asarray(config.box)
    assert np.prod(box) == pytest.approx(40 / 2.0) and np.ptp(box) < 1e-12  # a cube
    beads = r.reshape(40, 8, 3)
    bonds = np.linalg.norm(np.diff(beads, axis=1), axis=2)
    np.testing.assert_allclose(bonds, 1 / 7, rtol=1e-12)
    centres = beads.mean(axis=1)
    assert np.all((centres >= 0) & (centres <= box))
    assert system.closest_pair(r, 1 / 7)[0] >= 1 / 7  # no contact, minimum image
    if orientation == "horizontal":
        assert np.ptp(beads[:, :, 2], axis=1).max() < 1e-12
    assert scene.n_fil == 40 and scene.box == tuple(box)
    assert system.box == tuple(box * config.L)


def test_isotropic_directions_are_uniform_on_the_sphere():
    """<cos^2> = 1/3 and <cos> = 0 of the start, within 4 standard errors of 2000 draws."""
    rng = np.random.default_rng(11)
    r = suspension_positions(2000, 4, 1.0, (40.0, 40.0, 40.0), "isotropic", rng)
    e = r.reshape(2000, 4, 3)[:, -1] - r.reshape(2000, 4, 3)[:, 0]
    c = e[:, 2] / np.linalg.norm(e, axis=1)
    assert abs(np.mean(c**2) - 1 / 3) < 4 * math.sqrt(4 / 45 / 2000)
    assert abs(np.mean(c)) < 4 * math.sqrt(1 / 3 / 2000)


def test_defaults_are_a_clouds_and_the_box_follows_the_density():
    config = SimulationConfig(scene="suspension", filaments=16, number_density=0.5,
                              aspect=[1, 1, 2]).validate()
    assert (config.mobility, config.contact, config.repulsion, config.rtol,
            config.orientation) == ("rpy", "repel", "implicit", 1e-3, "isotropic")
    assert config.box == pytest.approx((2.5198421, 2.5198421, 5.0396842))
    assert isinstance(config.box, tuple)
    given = SimulationConfig(scene="suspension", filaments=16, box=[2, 2, 4]).validate()
    assert given.box == (2.0, 2.0, 4.0) and given.number_density is None
    _, system, _, _ = _start(filaments=2, N=6, box=(3.0, 3.0, 3.0))
    assert type(system.hydrodynamics).__name__ == "PeriodicBox"
    assert system.hydrodynamics.box == (3.0, 3.0, 3.0)


@pytest.mark.parametrize("fields, field, fragment", [
    ({}, "filaments", "number of filaments"),
    ({"filaments": 4}, "box", "box edges"),
    ({"filaments": 4, "box": (2, 2)}, "box", "three numbers"),
    ({"filaments": 4, "box": (2, 2, 0.1)}, "box", "[0.5, 1000]"),
    ({"filaments": 4, "box": (2, 2, 2), "number_density": 2.0}, "number_density", "not both"),
    ({"filaments": 4, "box": (2, 2, 2), "aspect": (1, 1, 2)}, "aspect", "number-density"),
    ({"filaments": 4, "number_density": 1e3}, "number_density", "[1e-06, 100]"),
    ({"filaments": 4, "box": (2, 2, 2), "mobility": "oseen"}, "mobility", "RPY"),
    ({"filaments": 4, "box": (2, 2, 2), "kT": 0.1, "solver": "dense"}, "solver", "matrix-free"),
    ({"filaments": 4, "box": (2, 2, 2), "integrator": "inertial"}, "integrator", "implicit"),
    ({"filaments": 4, "box": (2, 2, 2), "radius": 1.0}, "radius", "cloud"),
    ({"filaments": 4, "box": (2, 2, 2), "orientation": "vertical"}, "orientation", "isotropic"),
    ({"filaments": 2000, "N": 16, "number_density": 100.0}, "box", "cannot be placed"),
])
def test_bad_suspensions_are_refused_naming_the_field(fields, field, fragment):
    with pytest.raises(ConfigError) as error:
        SimulationConfig(scene="suspension", **fields).validate()
    assert error.value.field == field and fragment in error.value.message


def test_other_scenes_refuse_the_box_and_the_cli_says_it_in_one_line(capsys):
    with pytest.raises(ConfigError) as error:
        SimulationConfig(scene="cloud", filaments=3, radius=2.0, box=(2, 2, 2)).validate()
    assert error.value.field == "box"
    assert main(["simulate", "--scene", "suspension", "--filaments", "5000",
                 "--number-density", "100", "--N", "16"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--box" in err and "cannot be placed" in err


def test_the_packing_estimate_grows_with_density_and_thinner_rods_pack_more():
    assert expected_tries(0.5, 16, "isotropic") < 1.1 < expected_tries(30.0, 16, "isotropic")
    assert expected_tries(10.0, 31, "isotropic") < expected_tries(10.0, 16, "isotropic")


# ------------------------------------------------------------------ observables

def test_structure_factor_of_known_configurations():
    box = (2.0, 3.0, 4.0)
    column = np.zeros((10, 3))
    column[:, 2] = np.linspace(0, 4, 10)  # one streamer: every centre on one vertical line
    assert horizontal_structure_factor(column + [0.3, 0.7, 0.0], box) == pytest.approx(10.0)
    x, y = np.meshgrid(np.arange(4) * 0.5, np.arange(4) * 0.75)
    lattice = np.stack([x.ravel(), y.ravel(), np.zeros(16)], axis=1)  # a 4 x 4 lattice
    assert horizontal_structure_factor(lattice, box) == pytest.approx(0.0, abs=1e-12)
    rng = np.random.default_rng(0)
    values = [horizontal_structure_factor(rng.uniform(0, 1, (50, 3)) * box, box)
              for _ in range(400)]
    assert abs(np.mean(values) - 1.0) < 4 * np.std(values) / math.sqrt(400)


# ------------------------------------------------------------------ (e) growing boxes

@needs_finufft
@pytest.mark.parametrize("tilt", [0.0, 1.2])
def test_one_filament_in_growing_boxes_has_hasimotos_correction(tilt):
    """``v_free - v(l) = 2.837297 F_e / (6 pi eta l) + O(L^2 / l^3)`` for any rigid body of
    total force ``F_e`` in a cubic box of side ``l`` (the leading term depends on the force
    alone): ``l (v_free - v(l))`` against ``1/l^2`` is a line through Hasimoto's value."""
    N, B = 16, 1.0
    sides = np.array([3.0, 4.0, 6.0, 8.0])
    scaled = []
    for l in sides:
        config = SimulationConfig(scene="suspension", filaments=1, N=N, B=B,
                                  box=(l, l, l)).validate()
        system, _, r = config.build()
        c, s = math.cos(tilt), math.sin(tilt)
        r = r.reshape(N, 3)
        along = np.linspace(-0.5, 0.5, N)
        r = np.stack([c * along, np.zeros(N), s * along], axis=1) + 0.5 * l
        v = -overdamped_velocity(system, r)[:, 2].mean() / system.velocity_unit
        free = dataclasses.replace(system, box=None, _cache={})
        v_free = -overdamped_velocity(free, r)[:, 2].mean() / system.velocity_unit
        if tilt == 0.0:
            assert v_free == pytest.approx(isolated_speed(N, B, "rpy"), rel=1e-12)
        leading = HASIMOTO * system.total_force / (6 * math.pi * system.eta * l) \
            / system.velocity_unit
        scaled.append((v_free - v) / leading)
    scaled = np.array(scaled)
    slope, intercept = np.polyfit(1 / sides**2, scaled, 1)
    assert intercept == pytest.approx(1.0, abs=3e-3)
    residual = scaled - (intercept + slope / sides**2)
    assert np.abs(residual).max() < 2e-3
    assert abs(scaled[-1] - 1.0) < abs(scaled[0] - 1.0)  # the correction shrinks with l


# ------------------------------------------------------------------ (f) runs, restarts, files

SMALL = dict(scene="suspension", filaments=3, N=6, box=(1.6, 1.6, 1.6), B=100.0, t_end=0.02,
             output_interval=0.005,
             seed=2)


@needs_finufft
def test_a_suspension_continued_from_its_state_is_the_uninterrupted_run():
    whole = assert_continuation_is_bitwise(SimulationConfig(**SMALL))
    for name in ("v_mean", "v_rms_z", "v_rms_h", "cos2", "S_h", "A", "v", "tilt"):
        assert name in whole.series.arrays()


@needs_finufft
def test_the_run_file_has_a_periodic_h5md_box_mdanalysis_reads(tmp_path):
    out = tmp_path / "s.h5"
    assert main(["simulate", "--scene", "suspension", "--filaments", "3", "--N", "6",
                 "--box", "1.6", "1.7", "1.8", "--t-end", "0.01", "--seed", "1",
                 "--output-interval", "0.005",
                 "--out", str(out)]) == 0
    with h5py.File(out, "r") as h5:
        box = h5["particles/filaments/box"]
        assert [b.decode() for b in box.attrs["boundary"]] == ["periodic"] * 3
        edges = box["edges/value"][()]
        assert edges.shape == (h5["particles/filaments/position/value"].shape[0], 3)
        np.testing.assert_array_equal(edges, np.tile([1.6, 1.7, 1.8], (len(edges), 1)))
        assert box["edges/value"].attrs["unit"] in ("L", b"L")
        units = {k: h5[f"timeseries/{k}"].attrs.get("unit") for k in ("v_mean", "S_h", "cos2")}
        assert all(u is not None for u in units.values())
    pytest.importorskip("MDAnalysis")
    from filsed_mpi.api import mdanalysis_universe

    universe = mdanalysis_universe(str(out))
    for ts in universe.trajectory:
        np.testing.assert_allclose(ts.dimensions, [1.6, 1.7, 1.8, 90, 90, 90], rtol=1e-6)


SUSPENSION_SWEEP = """
[sweep]
scenes = ["suspension"]
B = [1, 1000]
number_density = [0.5, 1.0]
filaments = 4
seeds = [0, 1]
t_end = 0.01

[run]
N = 6
"""


def test_suspension_sweep_axes():
    from filsed_mpi.sweep.spec import parse_sweep

    tasks = parse_sweep(SUSPENSION_SWEEP).tasks
    assert len(tasks) == 8 and len({t.name for t in tasks}) == 8
    for t in tasks:
        c = t.config
        assert c.filaments == 4 and c.number_density in (0.5, 1.0)
        assert 4 / np.prod(c.box) == pytest.approx(c.number_density)
        assert f"-n{c.number_density:g}" in t.name and c.mobility == "rpy"


@needs_finufft
def test_the_movie_draws_the_box_and_wraps_the_filaments_whole(tmp_path):
    from filsed_mpi.analysis.movie import periodic_box, wrapped_filaments
    from filsed_mpi.store.runfile import read_trajectory

    out = tmp_path / "s.h5"
    assert main(["simulate", "--scene", "suspension", "--filaments", "3", "--N", "6",
                 "--box", "1.6", "1.7", "1.8", "--t-end", "0.01", "--seed", "1",
                 "--output-interval", "0.005", "--out", str(out)]) == 0
    trajectory = read_trajectory(str(out))
    box = periodic_box(trajectory)
    np.testing.assert_array_equal(box, [1.6, 1.7, 1.8])
    shifted = trajectory["positions"] + np.array([3 * 1.6, -1.7, 5 * 1.8])  # whole images
    wrapped = wrapped_filaments(shifted, trajectory["filament"], 3, box)
    centres = wrapped.reshape(len(wrapped), 3, 6, 3).mean(axis=2)
    assert np.all((centres >= 0) & (centres < box))
    bonds = np.linalg.norm(np.diff(wrapped.reshape(len(wrapped), 3, 6, 3), axis=2), axis=3)
    np.testing.assert_allclose(bonds, 1 / 5, rtol=1e-9)  # whole filaments, no split
    assert main(["movie", str(out), "--out", str(tmp_path / "s.gif")]) == 0
    assert (tmp_path / "s.gif").stat().st_size > 0


def test_an_initial_file_with_a_box_is_the_start_and_a_minimum_image_overlap_is_refused(
        tmp_path):
    from filsed_mpi.store.initial import with_initial

    config, _, _, r = _start(filaments=6, N=6, box=(1.5, 1.5, 1.5), seed=4)
    path = tmp_path / "start.npy"
    np.save(path, r.reshape(6, 6, 3) + [1.5, -3.0, 0.0])  # whole images: the same start
    loaded = with_initial(SimulationConfig(scene="suspension", N=6, box=(1.5, 1.5, 1.5),
                                           initial=str(path))).validate()
    system, scene, positions = loaded.build()
    assert scene.n_fil == 6 and loaded.n_filaments == 6
    np.testing.assert_array_equal(positions, r + [1.5, -3.0, 0.0])
    beads = r.reshape(6, 6, 3).copy()
    beads[1] = beads[0] + [1.5 + 0.5 / 5, 0.0, 0.0]  # filament 1 on an image of filament 0
    np.save(path, beads)
    with pytest.raises(ConfigError) as error:
        with_initial(SimulationConfig(scene="suspension", N=6, box=(1.5, 1.5, 1.5),
                                      initial=str(path))).validate()
    assert error.value.field == "initial" and "closer than contact" in error.value.message


@pytest.mark.parametrize("argv, fragment", [
    (["--filaments", "4", "--number-density", "1", "--aspect", "1", "1", "0"], "--aspect"),
    (["--filaments", "4", "--number-density", "-1"], "[1e-06, 100]"),
    (["--filaments", "4", "--box", "2", "2", "2", "--summation", "fmm"], "spectral Ewald"),
])
def test_suspension_refusals_are_one_clean_line(argv, fragment, capsys):
    """No numpy warning before the line (a zero aspect), the documented range for any bad
    density, fmm refused where the box sums by Ewald (issue 19, a new user's trial)."""
    assert main(["simulate", "--scene", "suspension", "--N", "8"] + argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0]


def test_an_initial_file_refuses_an_orientation(tmp_path):
    from filsed_mpi.store.initial import with_initial

    _, _, _, r = _start(filaments=2, N=6, box=(2.0, 2.0, 2.0), seed=1)
    np.save(tmp_path / "s.npy", r.reshape(2, 6, 3))
    with pytest.raises(ConfigError) as error:
        with_initial(SimulationConfig(scene="suspension", N=6, box=(2.0, 2.0, 2.0),
                                      initial=str(tmp_path / "s.npy"),
                                      orientation="horizontal")).validate()
    assert error.value.field == "orientation"

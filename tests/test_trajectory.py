"""H5MD trajectories in run files (store.runfile, format 3), their restart through checkpoints,
the trajectory option and its sizes, MDAnalysis reading them, and the Python API
(filsed_mpi.simulate, to_xarray, observers, the progress line)."""
import io
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

import filsed_mpi
from filsed_mpi.api import ProgressLine, kernels_cached, simulate
from filsed_mpi.simulation.config import ConfigError, SimulationConfig
from filsed_mpi.simulation.solver import Simulation
from filsed_mpi.store.runfile import (FORMAT_VERSION, read_series, read_trajectory,
                                      run_file_image, run_summary)
from filsed_mpi.store.integrity import write_sealed_run
from filsed_mpi.sweep.spec import task_identity

PAIR = dict(scene="III", B=1000.0, d=0.5, N=30, t_end=0.05)
SMALL = dict(scene="II", B=100.0, d=0.5, N=10, t_end=0.2)
#: wall times (the cost counters in seconds among them), dates and versions differ run to run
IGNORED = {"wall_time_s", "created", "code_version", "product_seconds",
           "preconditioner_seconds", "contact_seconds"}


@pytest.fixture(scope="module")
def pair_files(tmp_path_factory):
    """The scene-III pair (30 beads each, 101 samples) written with every trajectory option."""
    folder = tmp_path_factory.mktemp("pair")
    paths = {}
    for mode in ("every", "final", "none"):
        simulation = Simulation(SimulationConfig(**PAIR, trajectory=mode))
        simulation.run()
        paths[mode] = str(folder / f"{mode}.h5")
        record = simulation.record()  # sealed, as simulate --out writes it (readers check)
        write_sealed_run(paths[mode], run_file_image(record), run_summary(record))
    return paths


def _fixed_length(attrs, name):
    info = h5py.check_string_dtype(attrs.get_id(name).dtype)
    return info is not None and info.length is not None


def test_run_file_is_h5md_1_1(pair_files):
    with h5py.File(pair_files["every"], "r") as h5:
        assert h5.attrs["format_version"] == FORMAT_VERSION == 3
        assert list(h5["h5md"].attrs["version"]) == [1, 1]
        assert h5["h5md/author"].attrs["name"]
        assert h5["h5md/creator"].attrs["name"] == b"filsed_mpi"
        for group, name in (("h5md/author", "name"), ("h5md/creator", "name"),
                            ("h5md/creator", "version")):
            assert _fixed_length(h5[group].attrs, name), (group, name)
        particles = h5["particles/filaments"]
        assert particles["box"].attrs["dimension"] == 3
        assert [b.decode() for b in particles["box"].attrs["boundary"]] == ["none"] * 3
        value = particles["position/value"]
        frames = len(h5["timeseries/t"])
        assert frames == 101 and value.shape == (frames, 60, 3)
        assert value.compression == "gzip" and value.shuffle and value.dtype == np.float64
        step, time = particles["position/step"], particles["position/time"]
        assert step.shape == time.shape == (frames,) and step.dtype.kind == "i"
        assert np.all(np.diff(step[:]) > 0) and step[0] == 0
        np.testing.assert_array_equal(time[:], h5["timeseries/t"][:])
        np.testing.assert_array_equal(value[-1], h5["final/positions"][:])
        np.testing.assert_array_equal(particles["position_error/value"][:],
                                      h5["errors/position_error"][:])
        np.testing.assert_array_equal(particles["filament"][:], np.repeat([0, 1], 30))
        bonds = h5["connectivity/bonds"]
        assert bonds.shape == (58, 2)
        assert h5[bonds.attrs["particles_group"]] == particles
        lengths = np.linalg.norm(value[0][bonds[:, 1]] - value[0][bonds[:, 0]], axis=1)
        np.testing.assert_allclose(lengths, 1 / 29, rtol=1e-9)
        for name in h5["timeseries"]:
            if name == "t":
                continue
            observable = h5["observables"][name]
            np.testing.assert_array_equal(observable["value"][:], h5["timeseries"][name][:])
            np.testing.assert_array_equal(observable["step"][:], step[:])
            np.testing.assert_array_equal(observable["time"][:], time[:])
        assert h5["parameters/B"][()] == 1000.0 and h5["parameters/d"].attrs["unit"] == "L"
        assert isinstance(h5["parameters/dt"][()], h5py.Empty)


def test_every_dataset_has_a_unit(pair_files):
    for path in pair_files.values():
        missing = []
        with h5py.File(path, "r") as h5:
            h5.visititems(lambda name, item: missing.append(name)
                          if isinstance(item, h5py.Dataset) and "unit" not in item.attrs
                          else None)
            assert h5["particles/filaments/position/value"].attrs["unit"] == "L" \
                if "particles" in h5 else True
            assert h5["observables/v/value"].attrs["unit"] == "L/tau_c"
            assert h5["observables/A/time"].attrs["unit"] == "tau_c"
        assert missing == [], path


def test_trajectory_options_and_sizes(pair_files):
    sizes = {mode: os.path.getsize(path) for mode, path in pair_files.items()}
    assert sizes["every"] < 200_000, sizes
    assert sizes["none"] < sizes["final"] < sizes["every"]
    every, final, none = (read_trajectory(pair_files[m]) for m in ("every", "final", "none"))
    assert every["positions"].shape == (101, 60, 3) and final["positions"].shape == (1, 60, 3)
    assert none["positions"].shape == (0, 60, 3) and none["time"].shape == (0,)
    np.testing.assert_array_equal(final["positions"][0], every["positions"][-1])
    assert final["time"][0] == every["time"][-1] and final["step"][0] == every["step"][-1]
    assert final["position_error"][0] == every["position_error"][-1]
    with h5py.File(pair_files["none"], "r") as h5:
        assert "particles" not in h5 and "connectivity" not in h5 and "observables" in h5
    for key in ("filament", "n_filaments", "N", "scene"):
        assert np.array_equal(every[key], none[key])
    assert every["n_filaments"] == 2 and every["N"] == 30 and every["scene"] == "III"
    assert every["parameters"]["trajectory"] == "every" and every["parameters"]["dt"] is None
    # the observables do not depend on the option
    a, b = read_series(pair_files["every"]), read_series(pair_files["none"])
    assert sorted(a) == sorted(b)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name])


def test_trajectory_option_is_validated_and_not_in_the_identity():
    with pytest.raises(ConfigError, match="trajectory: must be one of every, final, none"):
        SimulationConfig(trajectory="all").validate()
    assert task_identity(SimulationConfig()) == task_identity(SimulationConfig(trajectory="every"))
    assert task_identity(SimulationConfig(trajectory="none")) != task_identity(SimulationConfig())


def _contents(image):
    out = {}
    with h5py.File(io.BytesIO(image), "r") as h5:
        out.update({f"@{k}": v for k, v in h5.attrs.items() if k not in IGNORED})

        def visit(name, item):
            out.update({f"{name}@{k}": v for k, v in item.attrs.items()
                        if k not in ("version", "particles_group")})
            if isinstance(item, h5py.Dataset):
                out[name] = item[()]
        h5.visititems(visit)
    return out


@pytest.mark.parametrize("mode", ["every", "final"])
def test_trajectory_restarts_bitwise_from_the_state(mode):
    config = SimulationConfig(**SMALL, trajectory=mode)
    whole = Simulation(config)
    whole.run()
    first = Simulation(config, stop_iteration=whole.report.steps // 2)
    assert first.run().outcome == "stopped"
    state = first.state()
    assert state["trajectory/positions"].shape[0] == (len(first.series.times)
                                                       if mode == "every" else 1)
    resumed = Simulation(config)
    resumed.load_state(state)
    resumed.run()
    a, b = (_contents(run_file_image(whole.record())),
            _contents(run_file_image(resumed.record())))
    assert sorted(a) == sorted(b)
    for key, value in a.items():
        if isinstance(value, h5py.Empty):
            assert isinstance(b[key], h5py.Empty)
        else:
            np.testing.assert_array_equal(value, b[key], err_msg=key)


def test_a_state_without_frames_is_refused():
    simulation = Simulation(SimulationConfig(**SMALL))
    state = simulation.state()
    del state["trajectory/positions"]
    with pytest.raises(KeyError, match="trajectory/positions"):
        Simulation(SimulationConfig(**SMALL)).load_state(state)


def test_mdanalysis_reads_every_frame(pair_files):
    pytest.importorskip("MDAnalysis")
    from filsed_mpi.api import mdanalysis_universe, reduced_units_h5md_reader

    expected = read_trajectory(pair_files["every"])
    universe = mdanalysis_universe(pair_files["every"])
    assert len(universe.atoms) == 60 and len(universe.residues) == 2
    assert len(universe.bonds) == 58
    assert universe.trajectory.n_frames == 101
    for k, ts in enumerate(universe.trajectory):
        np.testing.assert_array_equal(ts.positions, expected["positions"][k].astype(np.float32))
        assert ts.time == pytest.approx(expected["time"][k])
        assert ts.data["step"] == expected["step"][k]
    assert universe.trajectory.ts.data["v"].shape == (2,)
    # the H5MDReader itself, as MDAnalysis users call it (with the reduced units known)
    reader = reduced_units_h5md_reader()(pair_files["every"], convert_units=False)
    frames = [ts.positions.copy() for ts in reader]
    assert len(frames) == 101 and reader.units["length"] == "L"
    reader.close()


def test_simulate_api_observer_and_write(tmp_path):
    seen = []
    result = simulate(**SMALL, observer=lambda t, p, o: seen.append((t, p.copy(), dict(o))))
    assert result.report.outcome == "completed"
    assert [t for t, _, _ in seen] == list(result.series["t"])
    np.testing.assert_array_equal(np.stack([p for _, p, _ in seen]),
                                  result.trajectory["positions"])
    np.testing.assert_array_equal([o["v"] for _, _, o in seen], result.series["v"])
    assert "position_error" in result.errors and "A_error" in result.errors
    path = result.write(str(tmp_path / "run.h5"))
    stored = read_series(path)
    for name, values in {**result.series, **result.errors}.items():
        np.testing.assert_array_equal(values, stored[name])
    assert result.final["positions"].shape == (20, 3)
    assert "SimulationResult" in repr(result)
    assert filsed_mpi.simulate is simulate


def test_observer_positions_are_read_only():
    def observer(t, positions, observables):
        positions[0, 0] = 1.0
    simulation = Simulation(SimulationConfig(**SMALL))
    simulation.observers.append(observer)
    assert simulation.run().outcome == "failed"  # an observer's exception fails the run


def test_to_xarray():
    xr = pytest.importorskip("xarray")
    result = simulate(**SMALL)
    ds = result.to_xarray()
    assert isinstance(ds, xr.Dataset)
    assert dict(ds["positions"].sizes) == {"time": 101, "filament": 2, "bead": 10, "xyz": 3}
    assert ds["A"].dims == ("time", "filament") and ds["v_r"].dims == ("time",)
    assert ds["positions"].attrs["units"] == "L" and ds["time"].attrs["units"] == "tau_c"
    assert ds["v"].attrs["units"] == "L/tau_c" and ds.attrs["scene"] == "II"
    np.testing.assert_array_equal(ds["positions"].values.reshape(101, 20, 3),
                                  result.trajectory["positions"])
    final = simulate(**SMALL, trajectory="final").to_xarray()
    assert final["positions"].dims == ("frame", "filament", "bead", "xyz")
    assert "positions" not in simulate(**SMALL, trajectory="none").to_xarray()


def test_progress_line_and_cache_check():
    simulation = Simulation(SimulationConfig(**SMALL))
    stream = io.StringIO()
    simulation.observers.append(ProgressLine(simulation, stream=stream, every=0.0))
    simulation.run()
    lines = stream.getvalue().splitlines()
    assert lines and "/ 0.2 tau_c" in lines[-1] and "steps" in lines[-1] and "ETA" in lines[-1]
    assert isinstance(kernels_cached(), bool)


def test_kernel_cache_check(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    (tmp_path / "kernels.py").write_text("@njit(cache=True)\ndef f(): pass\n")
    (tmp_path / "plain.py").write_text("x = 1\n")
    assert not kernels_cached(str(tmp_path))
    (tmp_path / "__pycache__").mkdir()
    index = tmp_path / "__pycache__" / "kernels.f-1.py311.nbi"
    index.write_bytes(b"")
    os.utime(index, (os.path.getmtime(tmp_path / "kernels.py") + 10,) * 2)
    assert kernels_cached(str(tmp_path))


def test_import_is_cheap():
    code = "import sys, filsed_mpi; print(sorted({'numba', 'h5py', 'numpy'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_cli_trajectory_option(tmp_path):
    out = tmp_path / "none.h5"
    command = [sys.executable, "-m", "filsed_mpi", "simulate", "--scene", "single", "--N", "10",
               "--t-end", "0.05", "--trajectory", "none", "--out", str(out)]
    done = subprocess.run(command, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    # not a TTY: the progress lines still come, on stderr only (issue 20: from the first
    # second), and nothing else
    lines = done.stderr.splitlines()
    assert lines and all(line.startswith(("compiling ", "single: ", "t = ")) for line in lines)
    assert read_trajectory(str(out))["positions"].shape == (0, 10, 3)
    bad = subprocess.run(command[:-4] + ["--trajectory", "some"], capture_output=True, text=True)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1


def test_a_checkpoint_without_frames_is_not_resumed(tmp_path):
    from filsed_mpi.store.checkpoint import load_newest, write_checkpoint

    config = SimulationConfig(**SMALL)
    first = Simulation(config, stop_iteration=5)
    first.run()
    state = first.state()
    del state["trajectory/positions"], state["solver/sample_steps"]  # as written before format 3
    path = str(tmp_path / "t.ckpt.h5")
    write_checkpoint(path, state, "abc123", config.as_dict())

    def apply(loaded):
        Simulation(config).load_state(loaded)
    assert load_newest(path, "abc123", apply=apply) == (None, None)
    # and a full state through a checkpoint file keeps its frames exactly
    write_checkpoint(path, first.state(), "abc123", config.as_dict())
    loaded, used = load_newest(path, "abc123")
    np.testing.assert_array_equal(loaded["trajectory/positions"], first.trajectory.frames())
    assert list(loaded["solver/sample_steps"]) == first.sample_steps

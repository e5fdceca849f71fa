"""Progress from the first second (issue 20): a compile notice on a cold cache, the start line
(placement done), and step lines between samples with the cost counters."""
import io
import os

from filsed_mpi.api import (CLOUD_KERNELS, ProgressLine, compile_notice, kernels_cached,
                            start_line)
from filsed_mpi.simulation.config import SimulationConfig
from filsed_mpi.simulation.solver import Simulation

CLOUD = dict(scene="cloud", filaments=4, N=8, radius=1.2, B=100.0, t_end=0.004, seed=2,
             solver="krylov")


def test_step_lines_come_between_samples_with_the_cost():
    """One sample interval (the whole run) of several macro steps: the sample observer alone
    would print at the end only; the step observer prints after the first step."""
    simulation = Simulation(SimulationConfig(**CLOUD, output_interval=0.004))
    stream = io.StringIO()
    progress = ProgressLine(simulation, stream=stream, every=1e9)
    simulation.observers.append(progress)
    simulation.step_observers.append(progress.after_step)
    simulation.run()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 1 and simulation.integrator.iteration > 2
    assert lines[0].startswith("t = ") and "2 steps (0 rejected)" in lines[0]
    assert "products per solve" in lines[0] and "GMRES iterations" in lines[0]


def test_the_start_line_says_what_was_placed():
    simulation = Simulation(SimulationConfig(**CLOUD))
    line = start_line(simulation, 0.25)
    assert "4 filaments of 8 beads placed in radius 1.2 L (32 beads)" in line
    assert "krylov solver" in line and "built in 0.2 s" in line


def test_the_cache_check_looks_under_numba_cache_dir(tmp_path, monkeypatch):
    model = tmp_path / "model"
    model.mkdir()
    (model / "krylov.py").write_text("@njit(cache=True)\ndef filament_parts(): pass\n")
    cache = tmp_path / "cache"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(cache))
    assert not kernels_cached(str(model))
    folder = cache / str(model).lstrip(os.sep)
    folder.mkdir(parents=True)
    index = folder / "krylov.filament_parts-2.py311.nbi"
    index.write_bytes(b"")
    os.utime(index, (os.path.getmtime(model / "krylov.py") + 10,) * 2)
    assert kernels_cached(str(model))
    assert kernels_cached(str(model), kernels=["krylov.filament_parts"])
    assert not kernels_cached(str(model), kernels=["krylov._factorise"])


def test_a_cold_cache_is_announced_for_a_cloud(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "empty"))
    notice = compile_notice(SimulationConfig(**CLOUD).validate())
    assert notice.startswith("compiling the cloud kernels") and " s on 2 cores" in notice
    assert "numba kernels" in compile_notice(SimulationConfig(scene="III", d=0.5).validate())
    noisy = SimulationConfig(scene="single", N=5, kT=0.5, mobility="rpy", dt=1e-4).validate()
    assert compile_notice(noisy).startswith("compiling the Brownian kernels")
    assert "60-180 s" in compile_notice(noisy)
    assert CLOUD_KERNELS[0] == "krylov.filament_parts"


class _Clock:
    def __init__(self):
        self.now = 0.0

    def perf_counter(self):
        return self.now


def test_the_eta_is_the_rate_since_the_first_step_not_since_the_start(monkeypatch):
    """60 s of compiling before a first step to t = 0.01 of 1 tau_c, then 0.1 tau_c in 10 s:
    the ETA is 90 s (the rate after the first step), not the 6500 s the whole elapsed time
    would project; before a second point it says so."""
    import types

    from filsed_mpi import api

    clock = _Clock()
    monkeypatch.setattr(api, "wallclock", clock)
    report = types.SimpleNamespace(mobility_products=0, solves=0, rejected=0)
    sim = types.SimpleNamespace(time=0.0, config=types.SimpleNamespace(t_end=1.0),
                                report=report, integrator=types.SimpleNamespace(iteration=0))
    stream = io.StringIO()
    progress = ProgressLine(sim, stream=stream, every=0.0)
    clock.now, sim.time, sim.integrator.iteration = 60.0, 0.01, 2
    progress.after_step()
    clock.now, sim.time = 70.0, 0.11
    progress.after_step()
    first, second = stream.getvalue().splitlines()
    assert first.endswith("ETA after a few steps")
    assert second.endswith("ETA 89 s")


def test_the_compile_notice_comes_only_when_no_step_has_come(monkeypatch, capsys):
    from filsed_mpi import api
    from filsed_mpi.__main__ import main

    monkeypatch.setattr(api, "compile_notice", lambda config: "compiling the numba kernels")
    small = ["simulate", "--scene", "single", "--N", "6", "--t-end", "0.01"]
    monkeypatch.setattr(api, "NOTICE_AFTER_S", 1e6)  # the steps come first: no notice
    assert main(small) == 0
    assert "compiling" not in capsys.readouterr().err
    monkeypatch.setattr(api, "NOTICE_AFTER_S", 0.0)  # a slow start: the notice
    assert main(small) == 0
    assert "compiling the numba kernels (no step yet after 0 s)" in capsys.readouterr().err

"""Issue 18's rules for the readers of a run (docs/layout.md, "who reads a run"), as assertions
with their counts printed (``pytest -s`` shows them):

- ``analysis/`` imports no integrator and nothing that solves (``simulation.integrators``,
  ``simulation.solver``, ``model.velocity``, ``model.krylov``);
- ``store/`` reads no live ``Simulation``: it imports no ``simulation.solver``, and the run
  file's writer takes a ``RunRecord`` (no ``simulation.`` attribute inside ``store/``);
- no module under ``tools/`` parses ``sys.argv`` or runs as ``__main__`` (the command table of
  ``__main__.py`` is the one way to run something);
- no module of ``analysis/`` is over 500 lines;
- a run record round-trips through the run file.
"""
import ast
import io
import os

import numpy as np
import pytest

PACKAGE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "filsed_mpi")
#: Modules that integrate or solve a saddle point: analysis imports none of them.
SOLVING = ("filsed_mpi.simulation.integrators", "filsed_mpi.simulation.solver",
           "filsed_mpi.model.velocity", "filsed_mpi.model.krylov")
MAX_LINES = 500


def _modules(folder):
    root = os.path.join(PACKAGE, folder)
    for dirpath, dirs, files in os.walk(root):
        dirs[:] = [d for d in dirs if d != "__pycache__"]
        for name in sorted(files):
            if name.endswith(".py"):
                yield os.path.join(dirpath, name)


def _imports(path):
    """Absolute dotted names of every import of ``path`` (lazy ones included)."""
    relative = os.path.relpath(path, os.path.dirname(PACKAGE))[:-3].split(os.sep)
    package = relative[:-1] if relative[-1] != "__init__" else relative[:-1]
    out = set()
    for node in ast.walk(ast.parse(open(path).read())):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            out.add(target)
            out.update(f"{target}.{alias.name}" for alias in node.names)
    return out


def test_analysis_imports_nothing_that_solves():
    offending = {os.path.relpath(path, PACKAGE): sorted(
        name for name in _imports(path) if name.startswith(SOLVING))
        for path in _modules("analysis")}
    offending = {k: v for k, v in offending.items() if v}
    print(f"analysis modules importing an integrator or a solver: {len(offending)}")
    assert not offending


def test_store_reads_no_live_simulation():
    solver_imports, attribute_reads = [], []
    for path in _modules("store"):
        if any(name.startswith("filsed_mpi.simulation.solver") for name in _imports(path)):
            solver_imports.append(os.path.relpath(path, PACKAGE))
        for node in ast.walk(ast.parse(open(path).read())):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id == "simulation"):
                attribute_reads.append(f"{os.path.relpath(path, PACKAGE)}:{node.lineno} "
                                       f"simulation.{node.attr}")
    print(f"store modules importing simulation.solver: {len(solver_imports)}; "
          f"attributes of a Simulation read in store/: {len(attribute_reads)}")
    assert not solver_imports and not attribute_reads, (solver_imports, attribute_reads)


def test_the_writer_takes_a_record():
    import inspect

    from filsed_mpi.store import runfile

    for function in (runfile.run_file_image, runfile.write_run, runfile.run_summary):
        annotation = list(inspect.signature(function).parameters.values())[-1].annotation
        assert annotation is runfile.RunRecord, function.__name__


def test_no_tool_parses_its_own_arguments():
    parsers = []
    for path in _modules("tools"):
        tree = ast.parse(open(path).read())
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and node.attr == "argv"
                    and isinstance(node.value, ast.Name) and node.value.id == "sys"):
                parsers.append(f"{os.path.relpath(path, PACKAGE)}:{node.lineno} sys.argv")
            if (isinstance(node, ast.Compare) and isinstance(node.left, ast.Name)
                    and node.left.id == "__name__"):
                parsers.append(f"{os.path.relpath(path, PACKAGE)}:{node.lineno} __main__")
            if isinstance(node, ast.Name) and node.id == "ArgumentParser":
                parsers.append(f"{os.path.relpath(path, PACKAGE)}:{node.lineno} ArgumentParser")
            if isinstance(node, ast.Attribute) and node.attr == "ArgumentParser":
                parsers.append(f"{os.path.relpath(path, PACKAGE)}:{node.lineno} ArgumentParser")
    print(f"ways to run a tool outside the command table: {len(parsers)}")
    assert not parsers, parsers


def test_the_tools_are_commands():
    from filsed_mpi.__main__ import COMMANDS

    for name in ("thermal", "peclet", "cloud-check", "bench", "convergence", "stability"):
        assert name in COMMANDS


def test_no_analysis_module_over_500_lines():
    lengths = {os.path.relpath(path, PACKAGE): sum(1 for _ in open(path))
               for path in _modules("analysis")}
    over = {k: v for k, v in lengths.items() if v > MAX_LINES}
    print(f"analysis modules over {MAX_LINES} lines: {len(over)} (longest "
          f"{max(lengths, key=lengths.get)}, {max(lengths.values())})")
    assert not over, over


@pytest.mark.parametrize("scene, options", [
    ("III", dict(B=300.0, d=0.5, t_end=0.2, N=10, output_interval=0.05)),
    ("single", dict(N=8, B=10.0, kT=0.5, no_field=True, mobility="rpy", contact="ignore",
                    dt=1e-3, t_end=0.14, seed=3, trajectory="final")),  # 36 samples >= 32
                                                                          # averaged: no NaN
])
def test_a_record_round_trips_through_the_run_file(scene, options):
    from filsed_mpi.simulation.config import SimulationConfig
    from filsed_mpi.simulation.solver import Simulation
    from filsed_mpi.store.runfile import read_record, run_file_image, run_summary

    simulation = Simulation(SimulationConfig(scene=scene, **options))
    simulation.run()
    record = simulation.record()
    assert record.final_positions.flags.writeable is False
    back = read_record(io.BytesIO(run_file_image(record)))
    assert back.equals(record)
    assert back.config == record.config and back.report.as_dict().keys() == \
        record.report.as_dict().keys() and back.report.steps == record.report.steps
    for name, values in record.series.items():
        assert np.array_equal(back.series[name], values)
    assert np.array_equal(back.final_velocities, record.final_velocities)
    strip = ("code_version",)
    a = {k: v for k, v in run_summary(record).items() if k not in strip}
    b = {k: v for k, v in run_summary(back).items() if k not in strip}
    assert a == b
    assert bool(record.thermal) == (scene == "single")
    from filsed_mpi.api import SimulationResult

    result = SimulationResult.read(io.BytesIO(run_file_image(record)))
    assert result.simulation is None and result.record.equals(record)
    assert np.array_equal(result.final["velocities"], record.final_velocities)


def test_a_cloud_record_carries_the_isolated_speed():
    from filsed_mpi.simulation.config import SimulationConfig
    from filsed_mpi.simulation.record import isolated_speed
    from filsed_mpi.simulation.solver import Simulation
    from filsed_mpi.store.runfile import read_extras, read_record, run_file_image

    config = SimulationConfig(scene="cloud", filaments=3, N=4, radius=1.5, B=10.0,
                              t_end=0.02, dt=0.01)
    simulation = Simulation(config)
    simulation.run()
    record = simulation.record()
    expected = isolated_speed(4, 10.0, record.config.mobility)
    assert record.extras["v_single"] == expected
    image = run_file_image(record)
    assert read_extras(io.BytesIO(image))["v_single"] == expected
    assert read_record(io.BytesIO(image)).equals(record)


def test_peclet_reads_the_sweep_through_its_directory(tmp_path, capsys):
    import json

    from filsed_mpi.__main__ import main

    (tmp_path / "tasks").mkdir()
    for name, kT, bias in (("a", 0.01, 0.002), ("b", 0.01, 0.004), ("c", 0.0, None)):
        summary = {"parameters": {"kT": kT, "B": 30.0}, "wall_time_s": 2.0, "steps": 100,
                   "outcome": "completed",
                   "thermal": {} if bias is None else {"subdivided_steps": 10,
                                                       "tangent_correlation_bias": bias,
                                                       "R_ee_bias": bias}}
        (tmp_path / "tasks" / f"{name}.json").write_text(json.dumps(summary))
    # a tasks/ folder without a manifest is not a sweep (a real sweep, clean and tampered:
    # tests/test_commands.py); the table is the tool's, from the summaries
    assert main(["peclet", str(tmp_path)]) == 2
    from filsed_mpi.tools.peclet import summarise

    summaries = [json.loads((tmp_path / "tasks" / f"{n}.json").read_text()) for n in "abc"]
    lines = summarise(summaries).splitlines()
    assert lines[1].startswith("100 30 2 0 2.00 0.100 +0.0030")
    assert lines[2].startswith("inf 30 1 0")
    assert main(["peclet", str(tmp_path / "nothing")]) == 2
    assert main(["thermal", "no-such-case"]) == 2

"""The command line: bad input is refused up front; results are self-describing."""
import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from filsed_mpi.__main__ import main

BAD_INPUT = [
    (["--B", "0"], "--B"),
    (["--B", "nan"], "--B"),
    (["--N", "2"], "--N"),
    (["--scene", "IV"], "--scene"),
    (["--scene", "single", "--d", "0.5"], "--d"),
    (["--scene", "III"], "--d"),
    (["--scene", "I", "--d", "0.02"], "--d"),  # below 2a = 1/29: beads overlap at t = 0
    (["--mobility", "stokeslet"], "--mobility"),
    (["--integrator", "rk4"], "--integrator"),
    (["--dt", "2", "--t-end", "1"], "--dt"),
    (["--t-end", "-1"], "--t-end"),
    (["--pin-separation"], "--pin-separation"),
    (["--output-interval", "0.001", "--dt", "0.01"], "--output-interval"),
    (["--tilt", "2"], "--tilt"),
    (["--integrator", "inertial", "--order", "1"], "--order"),
    (["--scene", "I", "--d", "0.5", "--tilt", "0.3"], "--tilt"),
]


@pytest.mark.parametrize("arguments,option", BAD_INPUT)
def test_bad_input_is_one_line_naming_the_option(arguments, option, capsys, tmp_path):
    out = tmp_path / "run.h5"
    status = main(["simulate", *arguments, "--out", str(out)])
    captured = capsys.readouterr()
    assert status == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and option in lines[0]
    assert not out.exists()


def test_bad_input_from_the_shell_exits_2_without_traceback():
    result = subprocess.run([sys.executable, "-m", "filsed_mpi", "simulate", "--N", "1"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert "--N" in result.stderr and "[3, 1000]" in result.stderr


def test_json_and_hdf5_output(tmp_path, capsys):
    out = tmp_path / "run.h5"
    status = main(["simulate", "--scene", "III", "--B", "200", "--d", "0.5", "--t-end", "0.2",
                   "--dt", "0.02", "--out", str(out), "--json"])
    assert status == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["outcome"] == "completed"
    assert summary["steps"] == 10
    assert set(summary["observables"]) == {"A", "v", "D", "tilt", "omega", "v_x", "separation",
                                           "com_separation"}
    assert len(summary["observables"]["A"]) == 2
    assert summary["max_bond_error"] < 1e-10
    with h5py.File(out, "r") as h5:
        assert h5.attrs["param_scene"] == "III"
        assert h5.attrs["param_B"] == 200.0
        assert h5.attrs["unit_tau_c"] > 0
        assert h5.attrs["outcome"] == "completed"
        assert "code_version" in h5.attrs
        assert h5["timeseries/A"].attrs["units"] == "L"
        assert h5["timeseries/t"][-1] == pytest.approx(0.2)
        np.testing.assert_allclose(h5["timeseries/A"][-1], summary["observables"]["A"])
        assert h5["final/positions"].shape == (60, 3)
        assert "v_r" not in h5["timeseries"]  # scene II's observable is not computed for III


def test_single_filament_stores_no_pair_observables(tmp_path):
    out = tmp_path / "single.h5"
    assert main(["simulate", "--t-end", "0.1", "--dt", "0.01", "--out", str(out)]) == 0
    with h5py.File(out, "r") as h5:
        assert set(h5["timeseries"]) == {"t", "A", "v", "D", "tilt", "omega"}


@pytest.mark.parametrize("out,fragment", [("", "empty"), ("/dev/null", "not a regular file"),
                                          (".", "is a directory"),
                                          ("no/such/dir/run.h5", "does not exist")])
def test_bad_out_paths_are_refused_before_the_run(out, fragment, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "--t-end", "0.01", "--out", out]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and fragment in err[0]
    assert not (tmp_path / "no").exists()


def test_version_and_bare_command(capsys):
    from filsed_mpi import __version__

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"filsed_mpi {__version__}"
    assert __version__[0].isdigit()  # read from the installed metadata, not "0+unknown"
    assert main([]) == 2  # no subcommand: usage on stderr, nothing runs
    err = capsys.readouterr().err
    assert err.startswith("usage:") and "default" in err and "simulate" in err


def test_console_script_prints_usage_without_arguments(tmp_path):
    script = Path(sys.executable).with_name("filsed")
    result = subprocess.run([str(script)], capture_output=True, text=True, timeout=60,
                            cwd=tmp_path)
    assert result.returncode == 2 and result.stderr.startswith("usage:")
    assert list(tmp_path.iterdir()) == []  # it did not start the default sweep here


def test_help_shows_every_default_and_the_choices():
    result = subprocess.run([sys.executable, "-m", "filsed_mpi", "simulate", "--help"],
                            capture_output=True, text=True, timeout=60)
    text = " ".join(result.stdout.split())
    assert result.returncode == 0
    assert "{single,I,II,III,cloud,suspension}" in text and "{none,oseen,rpy}" in text
    assert "(default: 100.0)" in text and "(default: 30)" in text
    assert ("unset: repel for scenes cloud and suspension and for scene single with --kT, "
            "stop for the others (default: None)") in text


def test_status_into_a_closed_pipe_ends_quietly(tmp_path):
    """``status DIR | head -1`` on a big sweep: the reader goes away, no BrokenPipe traceback."""
    tasks = {f"{k:012x}": {"name": f"single-B{k}-{k:012x}", "label": f"single-B{k}",
                           "cost": 1.0, "parameters": {"scene": "single", "B": float(k)}}
             for k in range(1, 6001)}  # ~400 kB of table: more than a pipe holds
    (tmp_path / "sweep.json").write_text(json.dumps({"format": 1, "tasks": tasks}))
    command = f"{sys.executable} -m filsed_mpi status {tmp_path} | head -1"
    result = subprocess.run(["bash", "-c", command], capture_output=True, text=True,
                            timeout=120)
    assert result.stdout.startswith(f"{tmp_path}: 6000 tasks: 6000 pending")
    assert result.stderr == ""

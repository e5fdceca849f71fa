"""The commands that were scripts (thermal, peclet, cloud-check, bench --mode runner,
baseline) refuse bad input in one line with exit status 2, before any work; gather gives the
thermal columns their units."""
import csv
import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _cli(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=ROOT)
    return subprocess.run([sys.executable, "-m", "filsed_mpi", *args], capture_output=True,
                          text=True, timeout=120, cwd=cwd or ROOT, env=env)


@pytest.mark.parametrize("args, option", [
    (("cloud-check", "--filaments", "0"), "--filaments"),
    (("cloud-check", "--N", "2"), "--N"),
    (("cloud-check", "--radius", "-1"), "--radius"),
    (("cloud-check", "--seeds", "0"), "--seeds"),
    (("thermal", "--direct", "x", "2", "none", "0.01", "10"), "--direct"),
    (("thermal", "--direct", "6", "2", "foo", "0.01", "10"), "--direct"),
    (("thermal", "--direct", "6", "2", "none", "-1", "200"), "--direct"),
    (("thermal", "--direct", "6", "2", "none", "0.01", "200", "--option", "bogus=1"),
     "--option"),
    (("bench", "--mode", "runner", "--repeats", "0"), "--repeats"),
    (("bench", "--mode", "runner", "--sweep", "no-such.toml"), "--sweep"),
    (("baseline", "compare", "only-one"), "compare takes 2"),
])
def test_a_bad_command_line_is_one_line_and_exit_2(args, option):
    result = _cli(*args)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and option in lines[0], result.stderr


def test_peclet_refuses_a_directory_without_a_manifest(tmp_path):
    os.makedirs(tmp_path / "fake" / "tasks")
    result = _cli("peclet", str(tmp_path / "fake"))
    assert result.returncode == 2 and "not a sweep directory" in result.stderr


SWEEP = """[sweep]
scenes = ["single"]
B = [10]
Pe = [100]
seeds = { count = 2 }
t_end = 0.02
[run]
N = 6
mobility = "rpy"
dt = 2e-3
contact = "ignore"
output_interval = 0.01
"""


def test_peclet_leaves_out_a_tampered_summary_and_gather_gives_thermal_units(tmp_path):
    (tmp_path / "s.toml").write_text(SWEEP)
    out = tmp_path / "sw"
    assert _cli("run", str(tmp_path / "s.toml"), "--out", str(out)).returncode == 0
    clean = _cli("peclet", str(out))
    assert clean.returncode == 0 and "do not verify" not in clean.stderr
    name = sorted(f for f in os.listdir(out / "tasks") if f.endswith(".json"))[0]
    path = out / "tasks" / name
    text = path.read_text()
    assert '"completed"' in text
    path.write_text(text.replace('"completed"', '"failed"', 1))
    tampered = _cli("peclet", str(out))
    assert tampered.returncode == 0
    assert "1 task summaries do not verify" in tampered.stderr
    assert _cli("gather", str(out), "--table-only").returncode == 0
    header = next(csv.reader(open(out / "results.csv")))
    units = dict(csv.reader(open(out / "results.units.csv")))
    thermal = [c for c in header if c.startswith("thermal.")]
    assert thermal, header
    without = [c for c in thermal if not units.get(c)]
    print(f"{len(thermal)} thermal columns, {len(without)} without a unit: {without}")
    assert not without
    assert not any(c.startswith("thermal_units.") for c in header)
    assert units["thermal.R_ee"] == "L" and units["com_1_1"] == "L"
    json.loads(path.read_text())  # the tampered file is left as it was, not rewritten

"""Bad input that slipped through (issue 22, items 5 and 9): deep nesting, repeated options,
numbers Python reads but a command line should not, paths with a newline, a damaged manifest.
Each is one line and exit 2, before any work; a damaged ``sweep.json`` has a way out."""
import json
import os
import subprocess
import sys

import pytest

from filsed_mpi.__main__ import build_parser, main
from filsed_mpi.store.sweepdir import SweepDirectory
from filsed_mpi.sweep.campaign import EXIT_OK, EXIT_USAGE, run_sweep, stored_sweep
from filsed_mpi.sweep.spec import SweepError, parse_sweep

from test_links import SWEEP, OneRank


def _nested(depth, kind):
    inner = "[" * depth + "1" + "]" * depth if kind == "arrays" else \
        "{a = " * depth + "1" + "}" * depth
    return f'[sweep]\nscenes = ["single"]\nB = {inner}\n'


@pytest.mark.parametrize("kind", ["arrays", "tables"])
@pytest.mark.parametrize("depth", [5000, 500, 40])
def test_a_deeply_nested_sweep_file_is_one_sweep_error(kind, depth):
    with pytest.raises(SweepError, match="nested too deeply") as caught:
        parse_sweep(_nested(depth, kind), source="deep.toml")
    assert "\n" not in str(caught.value)


def test_a_sweep_file_nested_5000_levels_is_one_line_exit_2_on_the_command_line(tmp_path):
    (tmp_path / "deep.toml").write_text(_nested(5000, "arrays"))
    result = subprocess.run([sys.executable, "-m", "filsed_mpi", "run", "deep.toml", "--out",
                             "out"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "filsed_mpi run: error: deep.toml: arrays or tables nested too deeply (more than 16 "
        "levels; a sweep file needs 3)"]
    assert not (tmp_path / "out").exists()


def test_a_manifest_nested_5000_levels_is_one_line(tmp_path, capsys):
    (tmp_path / "sweep.json").write_text("[" * 5000 + "]" * 5000)
    assert main(["status", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unreadable" in err[0] and "--repair-manifest" in err[0]


@pytest.mark.parametrize("arguments,option", [
    (["--B", "1", "--B", "2"], "--B"),
    (["--B=1", "--B", "2"], "--B"),
    (["--N", "5", "--N", "6"], "--N"),
    (["--B", "1_000"], "--B"),
    (["--B", "\uff11"], "--B"),          # full-width 1
    (["--N", "\u0665"], "--N"),          # Arabic-Indic 5
    (["--t-end", "1\u00a0"], "--t-end"),  # a no-break space
    (["--B", " 5"], "--B"),              # an ASCII space (float() would strip it)
    (["--N", "5\t"], "--N"),
])
def test_repeated_options_and_unplain_numbers_are_refused_in_one_line(arguments, option,
                                                                     capsys):
    assert main(["simulate", "--t-end", "0.02", *arguments]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and option in err[0], err


def test_a_repeatable_option_still_repeats():
    args = build_parser().parse_args(["thermal", "--option", "metric=1", "--option",
                                      "drift=0"])
    assert args.option == ["metric=1", "drift=0"]


@pytest.mark.parametrize("arguments", [
    ["status", "a\nb"], ["gather", "a\nb"], ["movie", "a\nb.h5"], ["peclet", "a\nb"],
    ["simulate", "--t-end", "0.02", "--N", "5", "--out", "/nonexistent\nx/y.h5"]])
def test_a_path_with_a_newline_is_one_line(arguments, capsys):
    assert main(arguments) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ("a\\nb" in err[0] or "/nonexistent\\nx" in err[0]), err


def test_a_damaged_manifest_says_the_way_out_and_the_way_out_keeps_the_tasks(
        tmp_path, capsys):
    directory = tmp_path / "out"
    assert run_sweep(parse_sweep(SWEEP), str(directory), comm=OneRank()) == EXIT_OK
    folder = SweepDirectory(directory)
    kept = {p.name: p.read_bytes() for p in (directory / "tasks").iterdir()}
    (directory / "sweep.json").write_text('{"format": 1, "tas')  # truncated
    capsys.readouterr()
    sweep = stored_sweep(str(directory))
    assert run_sweep(sweep, str(directory), comm=OneRank(), command="resume") == EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"resume {directory} --repair-manifest" in err[0], err
    assert main(["status", str(directory)]) == 2
    assert "--repair-manifest" in capsys.readouterr().err
    assert build_parser().parse_args(["resume", str(directory),
                                      "--repair-manifest"]).repair_manifest
    assert run_sweep(sweep, str(directory), comm=OneRank(), command="resume",
                     repair_manifest=True) == EXIT_OK
    assert json.loads((directory / "sweep.json").read_text())["tasks"]
    assert {p.name: p.read_bytes() for p in (directory / "tasks").iterdir()} == kept
    assert all(folder.is_finished(e["name"]) for e in folder.read_manifest()["tasks"].values())
    damaged = [p for p in (directory / "quarantine").iterdir() if p.name.startswith("sweep.json.")]
    assert len(damaged) == 1 and damaged[0].read_text() == '{"format": 1, "tas'
    assert os.path.exists(directory / "results.csv")

"""Every reader of a run file checks its seal first (issue 22, item 2): ``movie`` on a damaged
run file is one line and exit 2 (never a traceback, never a movie of a file whose seal does not
verify), ``api.SimulationResult.read`` a one-line ``ValueError``; ``simulate --out`` and
``SimulationResult.write`` put the sealed summary beside the run file."""
import os
import shutil

import h5py
import numpy as np
import pytest

from filsed_mpi.__main__ import main
from filsed_mpi.api import SimulationResult
from filsed_mpi.store.integrity import RunFileError, read_sealed, summary_path_of


@pytest.fixture(scope="module")
def sealed_run(tmp_path_factory):
    """A short run written by ``simulate --out``: ``run.h5`` and ``run.json``."""
    path = tmp_path_factory.mktemp("sealed") / "run.h5"
    status = main(["simulate", "--scene", "single", "--B", "100", "--N", "5", "--t-end", "0.05",
                   "--out", str(path), "--json"])
    assert status == 0 and path.exists() and os.path.exists(summary_path_of(path))
    return path


def _copy(sealed_run, tmp_path):
    path = tmp_path / "run.h5"
    shutil.copy(sealed_run, path)
    shutil.copy(summary_path_of(sealed_run), summary_path_of(path))
    return path


def _truncate(path):
    os.truncate(path, os.path.getsize(path) // 2)


def _flip_middle(path):
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 8] = bytes(b ^ 0xFF for b in data[middle:middle + 8])
    path.write_bytes(bytes(data))


def _delete_dataset(path):
    with h5py.File(path, "r+") as h5:
        del h5["particles/filaments/position/value"]


def _delete_summary(path):
    os.remove(summary_path_of(path))


def _edit_summary(path):
    text = open(summary_path_of(path)).read().replace('"completed"', '"collide"')
    open(summary_path_of(path), "w").write(text)


DAMAGES = {"truncated": (_truncate, "truncated"), "flipped": (_flip_middle, "checksum"),
           "dataset deleted": (_delete_dataset, "run file"),
           "summary deleted": (_delete_summary, "no sealed summary"),
           "summary edited": (_edit_summary, "summary checksum")}


def test_an_intact_run_file_makes_a_movie_and_a_result(sealed_run, tmp_path, capsys):
    path = _copy(sealed_run, tmp_path)
    assert read_sealed(str(path))[1] is True
    assert main(["movie", str(path), "--format", "gif", "--dpi", "20"]) == 0
    assert (tmp_path / "run.gif").stat().st_size > 0 and capsys.readouterr().err == ""
    result = SimulationResult.read(path)
    assert result.config.B == 100.0 and len(result.trajectory["time"]) > 1
    again = result.write(str(tmp_path / "again.h5"))
    assert SimulationResult.read(again).record.equals(result.record)


@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_movie_of_a_damaged_run_file_is_one_line_exit_2(sealed_run, tmp_path, capsys, damage):
    path = _copy(sealed_run, tmp_path)
    harm, fragment = DAMAGES[damage]
    harm(path)
    assert main(["movie", str(path), "--format", "gif", "--dpi", "20"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(path) in err and fragment in err
    assert not (tmp_path / "run.gif").exists()


@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_the_api_refuses_a_damaged_run_file_in_one_line(sealed_run, tmp_path, damage):
    path = _copy(sealed_run, tmp_path)
    harm, fragment = DAMAGES[damage]
    harm(path)
    with pytest.raises(ValueError) as caught:
        SimulationResult.read(path)
    assert "\n" not in str(caught.value) and fragment in str(caught.value)


def _not_a_run_file(path):
    with h5py.File(path, "w") as h5:  # an HDF5 file of something else, no seal, no format
        h5["data"] = np.arange(10.0)
    return path


def test_a_file_that_is_not_a_run_file(tmp_path, capsys):
    path = _not_a_run_file(tmp_path / "other.h5")
    with pytest.raises(ValueError) as caught:
        SimulationResult.read(path)
    message = str(caught.value)
    assert "\n" not in message and "not a run file" in message and str(path) in message
    assert main(["movie", str(path), "--format", "gif"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "not a readable run file" in err and str(path) in err


def test_garbage_bytes_are_one_line(tmp_path, capsys):
    path = tmp_path / "junk.h5"
    path.write_bytes(b"\x89HDF\r\n\x1a\n" + os.urandom(3000))
    assert main(["movie", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "not an HDF5 file" in err
    with pytest.raises(RunFileError):
        SimulationResult.read(path)


@pytest.mark.parametrize("kind", ["directory", "fifo"])
def test_a_directory_or_fifo_is_named(tmp_path, capsys, kind):
    path = tmp_path / "run.h5"
    os.mkdir(path) if kind == "directory" else os.mkfifo(path)
    assert main(["movie", str(path), "--format", "gif"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and ("is a directory" if kind == "directory"
                                else "is not a regular file (a FIFO)") in err


def test_a_task_finished_before_seals_is_drawn_with_a_note(tmp_path, capsys):
    """A format-1 run file with its unsealed summary (what ``SweepDirectory.is_finished``
    accepts as legacy) is read, with a one-line note; the same summary beside a later run
    file is damage."""
    path = tmp_path / "old.h5"
    with h5py.File(path, "w") as h5:
        h5.attrs["format_version"] = 1
        h5.attrs["scene"] = "single"
        for key, value in dict(scene="single", B=10.0, N=4, L=1.0).items():
            h5.attrs[f"param_{key}"] = value
        h5.attrs["t_final_tau_c"] = 1.0
        h5["final/positions"] = np.c_[np.linspace(-0.5, 0.5, 4), np.zeros(4), np.zeros(4)]
    open(summary_path_of(path), "w").write('{"outcome": "completed"}\n')
    assert read_sealed(str(path))[1] is False
    assert main(["movie", str(path), "--format", "gif", "--dpi", "20"]) == 0
    notes = capsys.readouterr().err.strip().splitlines()
    assert len(notes) == 1 and "not checked" in notes[0]
    with h5py.File(path, "r+") as h5:
        h5.attrs["format_version"] = 3
    with pytest.raises(RunFileError, match="summary unsealed"):
        read_sealed(str(path))

"""No link is followed inside a sweep directory (issue 22, item 1; docs/clusters.md, "Links in a
sweep directory").

Each case plants a symbolic link where the runner or the gather opens, replaces or removes a
file (or a whole sub-directory), pointing at a victim outside the directory, and checks that the
victim is byte for byte untouched afterwards (and not deleted): a planted file link is moved to
``quarantine/`` unresolved, a linked sub-directory makes the directory refused in one line.
The sweeps run in this process on one rank (``OneRank``: the campaign's four calls of a
communicator), so no test launches MPI.
"""
import os

import pytest

from filsed_mpi.analysis.report import write_report
from filsed_mpi.analysis.table import gather
from filsed_mpi.store.atomic import confine, write_text
from filsed_mpi.store.sweepdir import LINK_FREE, SweepDirectory, SweepDirectoryError
from filsed_mpi.sweep.campaign import EXIT_OK, EXIT_USAGE, run_sweep, stored_sweep
from filsed_mpi.sweep.spec import parse_sweep
from run_helpers import OneRank

SWEEP = """
[sweep]
scenes = ["single"]
B = [10]
t_end = 0.2
[run]
N = 10
dt = 0.02
[checkpoint]
every_steps = 3
"""
VICTIM = b"precious bytes that no sweep may touch\n"


def _victim(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_bytes(VICTIM)
    return victim


def _untouched(victim):
    assert victim.exists() and not victim.is_symlink() and victim.read_bytes() == VICTIM


def _run(directory, resume=False):
    sweep = stored_sweep(directory) if resume else parse_sweep(SWEEP)
    return run_sweep(sweep, str(directory), comm=OneRank(), command="resume" if resume
                     else "run")


def _quarantined_links(directory):
    folder = directory / "quarantine"
    return sorted(p.name for p in folder.iterdir() if p.is_symlink()) if folder.is_dir() \
        else []


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished one-task sweep directory (copied per test by ``_copy``)."""
    directory = tmp_path_factory.mktemp("finished") / "out"
    assert _run(directory) == EXIT_OK
    return directory


def _copy(finished, tmp_path):
    import shutil

    target = tmp_path / "out"
    shutil.copytree(finished, target, symlinks=True)
    return target


def test_a_checkpoint_link_is_moved_aside_on_resume_and_its_target_kept(finished, tmp_path):
    directory = _copy(finished, tmp_path)
    victim = _victim(tmp_path)
    folder = SweepDirectory(directory)
    (name,) = [entry["name"] for entry in folder.read_manifest()["tasks"].values()]
    for path in (folder.result_path(name), folder.summary_path(name)):
        os.remove(path)  # the task is unfinished again
    os.symlink(victim, folder.checkpoint_path(name))
    assert _run(directory, resume=True) == EXIT_OK
    _untouched(victim)
    assert folder.is_finished(name)
    assert _quarantined_links(directory) == [
        f"checkpoints_{name}.ckpt.h5.link.{_stamp(directory)}"]
    assert "symbolic link" in (directory / "quarantine" / "README.txt").read_text()


def _stamp(directory):
    names = [p.name for p in (directory / "quarantine").iterdir() if ".link." in p.name]
    return names[0].rsplit(".link.", 1)[1]


@pytest.mark.parametrize("planted", [".lock", "logs/rank0.log"])
@pytest.mark.parametrize("plant", [os.symlink, os.link], ids=["symlink", "hardlink"])
def test_a_lock_or_log_link_is_moved_aside_and_its_target_kept(finished, tmp_path, planted,
                                                               plant):
    """A symbolic link, or a hard link (another name for the victim's data), at a file the
    runner writes in place: moved to quarantine before the lock truncates or the log appends,
    the victim byte for byte as it was (a hard-linked one keeps its quarantined second name,
    unwritten); an in-place open for writing refuses a shared file."""
    directory = _copy(finished, tmp_path)
    victim = _victim(tmp_path)
    os.remove(directory / planted)
    plant(victim, directory / planted)
    assert _run(directory, resume=True) == EXIT_OK
    _untouched(victim)
    assert not (directory / planted).is_symlink()
    moved = [p for p in (directory / "quarantine").iterdir() if ".link." in p.name]
    assert len(moved) == 1
    if plant is os.link:
        assert os.stat(victim).st_nlink == 2 and os.path.samefile(moved[0], victim)
        assert "hard links" in (directory / "quarantine" / "README.txt").read_text()
        from filsed_mpi.store.atomic import LinkRefused, open_no_follow
        with pytest.raises(LinkRefused):
            open_no_follow(str(directory / "quarantine" / moved[0].name),
                           os.O_WRONLY | os.O_TRUNC)
        _untouched(victim)


@pytest.mark.parametrize("planted", ["results.csv", "results.h5", "results.units.csv",
                                     "report.md", "exponents.csv", "phase_diagram.csv",
                                     "figures/shapes_single.png"])
def test_a_link_at_a_gathered_file_is_moved_aside_and_its_target_kept(finished, tmp_path,
                                                                      planted):
    directory = _copy(finished, tmp_path)
    victim = _victim(tmp_path)
    if (directory / planted).exists():
        os.remove(directory / planted)
    (directory / planted).parent.mkdir(exist_ok=True)
    os.symlink(victim, directory / planted)
    if planted.startswith("figures/"):
        from filsed_mpi.analysis.report import write_shape_figures
        write_shape_figures(str(directory))
    else:
        gather(str(directory))
        write_report(str(directory))
    _untouched(victim)
    assert (directory / planted).is_file() and not (directory / planted).is_symlink()
    assert len(_quarantined_links(directory)) == 1


@pytest.mark.parametrize("sub", LINK_FREE)
def test_a_linked_sub_directory_is_refused_in_one_line_and_nothing_goes_there(
        finished, tmp_path, sub, capsys):
    directory = _copy(finished, tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    victim = elsewhere / "victim.txt"
    victim.write_bytes(VICTIM)
    if (directory / sub).exists():
        for entry in (directory / sub).iterdir():  # what was there, as if planted there
            os.replace(entry, elsewhere / entry.name)
        os.rmdir(directory / sub)
    before = sorted((p.name, p.read_bytes()) for p in elsewhere.iterdir())
    os.symlink(elsewhere, directory / sub)
    folder = SweepDirectory(directory)
    (name,) = [entry["name"] for entry in folder.read_manifest()["tasks"].values()]
    if sub != "tasks":  # a damaged task: resume would move it to quarantine/
        with open(folder.summary_path(name), "a") as handle:
            handle.write(" ")
    capsys.readouterr()
    assert _run(directory, resume=True) == EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "symbolic link" in err[0] and f"{sub}" in err[0], err
    with pytest.raises(SweepDirectoryError, match="symbolic link"):
        gather(str(directory))
    assert sorted((p.name, p.read_bytes()) for p in elsewhere.iterdir()) == before
    _untouched(victim)


def test_a_linked_figures_directory_is_refused_by_gather_on_the_command_line(finished,
                                                                            tmp_path, capsys):
    from filsed_mpi.__main__ import main

    directory = _copy(finished, tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    for entry in (directory / "figures").iterdir():
        os.remove(entry)
    os.rmdir(directory / "figures")
    os.symlink(elsewhere, directory / "figures")
    capsys.readouterr()
    assert main(["gather", str(directory)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "figures" in err[0] and "symbolic link" in err[0]
    assert list(elsewhere.iterdir()) == []


def test_a_confined_write_never_follows_a_link_at_its_name(tmp_path):
    victim = _victim(tmp_path)
    root = tmp_path / "root"
    root.mkdir()
    moved = []

    def aside(path):
        moved.append(path)
        os.replace(path, str(root / "aside"))

    confine(str(root), on_link=aside)
    os.symlink(victim, root / "table.csv")
    write_text(str(root / "table.csv"), "new\n")
    _untouched(victim)
    assert (root / "table.csv").read_text() == "new\n" and moved == [str(root / "table.csv")]
    # the temporary name is predictable (.NAME.tmpPID): a link planted there is not followed
    os.symlink(victim, root / f".other.csv.tmp{os.getpid()}")
    write_text(str(root / "other.csv"), "other\n")
    _untouched(victim)
    assert (root / "other.csv").read_text() == "other\n"

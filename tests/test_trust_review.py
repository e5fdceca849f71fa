"""What the review of issue 22's first round found (issue 22, item 1: trust nothing in the
directory): every reader of a run file or of a sweep directory's file opens it without
following a link and without waiting on a FIFO (``store.atomic.open_regular``); one rule says
what a legacy run file is (``store.integrity.is_before_seals``); ``quarantine/`` is checked in
one place (``SweepDirectory.quarantine_folder``); a confinement is released when its sweep is
done (``store.atomic.release``); an initial file is read and hashed once per process.
"""
import os
import shutil
import signal

import h5py
import numpy as np
import pytest

from filsed_mpi.__main__ import main
from filsed_mpi.analysis.report import write_report
from filsed_mpi.analysis.report_figures import write_shape_figures
from filsed_mpi.analysis.table import gather
from filsed_mpi.store import atomic, initial
from filsed_mpi.store.atomic import LinkRefused, confinement
from filsed_mpi.store.integrity import RunFileError, is_before_seals, read_sealed, \
    summary_path_of
from filsed_mpi.store.runfile import read_final_positions, read_series
from filsed_mpi.store.sweepdir import SweepDirectory
from filsed_mpi.sweep.campaign import EXIT_OK, run_sweep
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
"""


@pytest.fixture(scope="module")
def sealed_run(tmp_path_factory):
    """``run.h5`` and its sealed ``run.json``, written by ``simulate --out``."""
    path = tmp_path_factory.mktemp("sealed") / "run.h5"
    assert main(["simulate", "--scene", "single", "--B", "100", "--N", "5", "--t-end", "0.05",
                 "--out", str(path), "--json"]) == 0
    return path


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished one-task sweep directory (copied per test)."""
    directory = tmp_path_factory.mktemp("finished") / "out"
    assert run_sweep(parse_sweep(SWEEP), str(directory), comm=OneRank()) == EXIT_OK
    return directory


def _copy(finished, tmp_path):
    target = tmp_path / "out"
    shutil.copytree(finished, target, symlinks=True)
    return target


def _only_task(directory):
    folder = SweepDirectory(directory)
    (name,) = [entry["name"] for entry in folder.read_manifest()["tasks"].values()]
    return folder, name


class _Alarm:
    """Fails the test instead of hanging when a read waits on a FIFO."""

    def __enter__(self):
        self.previous = signal.signal(signal.SIGALRM,
                                      lambda *_: pytest.fail("waited on a FIFO"))
        signal.alarm(5)

    def __exit__(self, *_):
        signal.alarm(0)
        signal.signal(signal.SIGALRM, self.previous)


# --------------------------------------------------------------------------------- (a) read_sealed

@pytest.mark.parametrize("linked", ["run file", "summary"])
def test_read_sealed_follows_no_link(sealed_run, tmp_path, linked):
    path = tmp_path / "run.h5"
    if linked == "run file":
        os.symlink(sealed_run, path)
        shutil.copy(summary_path_of(sealed_run), summary_path_of(path))
    else:
        shutil.copy(sealed_run, path)
        os.symlink(summary_path_of(sealed_run), summary_path_of(path))
    with pytest.raises(RunFileError, match="symbolic link") as caught:
        read_sealed(str(path))
    assert "\n" not in str(caught.value) and str(path) in str(caught.value)


def test_read_sealed_names_a_fifo_summary_and_never_waits_on_it(sealed_run, tmp_path):
    path = tmp_path / "run.h5"
    shutil.copy(sealed_run, path)
    os.mkfifo(summary_path_of(path))
    with _Alarm(), pytest.raises(RunFileError, match="not a regular file"):
        read_sealed(str(path))


# ----------------------------------------------------------- (b) readers of the sweep directory

def test_the_run_file_readers_follow_no_link(sealed_run, tmp_path):
    link = tmp_path / "linked.h5"
    os.symlink(sealed_run, link)
    assert read_series(str(sealed_run))["t"].size > 0  # the file itself reads
    for reader in (read_series, read_final_positions):
        with pytest.raises(LinkRefused):
            reader(str(link))


def test_a_fifo_planted_as_a_task_summary_is_damage_not_a_hang(finished, tmp_path):
    directory = _copy(finished, tmp_path)
    folder, name = _only_task(directory)
    os.remove(folder.summary_path(name))
    os.mkfifo(folder.summary_path(name))
    with _Alarm():
        assert not folder.is_finished(name)
        rows = gather(str(directory), write=False).rows
    assert [row["outcome"] for row in rows] == ["damaged"]


def test_a_linked_spec_is_not_read_by_the_report(finished, tmp_path):
    directory = _copy(finished, tmp_path)
    victim = tmp_path / "victim.toml"
    from filsed_mpi.analysis.report import DEFAULT_SWEEP_MARKER, _is_default_sweep

    victim.write_text(DEFAULT_SWEEP_MARKER + "\n")  # read through the link, it would count
    os.remove(directory / "sweep.toml")
    os.symlink(victim, directory / "sweep.toml")

    assert _is_default_sweep(SweepDirectory(directory)) is False


# ------------------------------------------------------------------- (c) one rule for legacy files

def _hdf5_without_format_version(path):
    with h5py.File(path, "w") as h5:
        h5["final/positions"] = np.zeros((4, 3))
        h5.attrs["scene"] = "single"
    return path


def test_a_file_without_format_version_is_no_legacy_run_file_for_any_reader(finished,
                                                                           tmp_path):
    """``read_sealed`` and ``SweepDirectory.is_finished`` agree: an unsealed summary beside an
    HDF5 file without ``format_version`` is damage (every run file ever written has one)."""
    directory = _copy(finished, tmp_path)
    folder, name = _only_task(directory)
    _hdf5_without_format_version(folder.result_path(name))
    with open(folder.summary_path(name), "w") as handle:
        handle.write('{"outcome": "completed"}\n')  # unsealed
    assert not folder.is_finished(name)
    with pytest.raises(RunFileError, match="summary unsealed"):
        read_sealed(folder.result_path(name))
    assert not is_before_seals(open(folder.result_path(name), "rb").read())


# --------------------------------------------------------------------- (d) quarantine/ in one place

@pytest.mark.parametrize("how", ["link", "file"])
def test_a_quarantine_that_is_no_real_directory_is_refused_in_one_line(finished, tmp_path, how):
    directory = _copy(finished, tmp_path)
    folder, name = _only_task(directory)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    if how == "link":
        os.symlink(elsewhere, directory / "quarantine")
    else:
        (directory / "quarantine").write_text("not a directory\n")
    for move in (lambda: folder.quarantine(name, "test"),
                 lambda: folder.rebuild_manifest(folder.read_manifest())):
        with pytest.raises(LinkRefused) as caught:
            move()
        assert "\n" not in str(caught.value) and "quarantine" in str(caught.value)
    assert list(elsewhere.iterdir()) == [] and folder.is_finished(name)


# ---------------------------------------------------------------- (e) confinements are released

def test_a_sweep_gather_and_report_leave_no_confinement_behind(tmp_path):
    directory = tmp_path / "out"
    inside = str(directory / "report.md")
    assert run_sweep(parse_sweep(SWEEP), str(directory), comm=OneRank()) == EXIT_OK
    assert confinement(inside) is None
    gather(str(directory))
    assert confinement(inside) is None
    write_report(str(directory), figures="report", pdf=False)
    assert confinement(inside) is None
    write_shape_figures(str(directory))
    assert confinement(inside) is None
    assert not any(root.startswith(str(tmp_path)) for root in atomic._CONFINED)


def test_a_confinement_lasts_while_anyone_holds_it(tmp_path):
    root = str(tmp_path)
    path = str(tmp_path / "x.csv")
    with atomic.confined(root):
        with atomic.confined(root):
            assert confinement(path)[0] == root
        assert confinement(path)[0] == root  # the outer holder still confines
    assert confinement(path) is None


# ----------------------------------------------------------------- (f) an initial file read once

def test_an_initial_file_is_read_and_hashed_once_per_process(tmp_path, monkeypatch):
    from filsed_mpi.simulation.config import SimulationConfig

    beads = SimulationConfig(scene="cloud", filaments=3, radius=2.0, N=8, B=100.0,
                             seed=0).build()[2].reshape(3, 8, 3)
    path = tmp_path / "start.npy"
    np.save(path, beads)
    reads = []
    real = initial._read_all
    monkeypatch.setattr(initial, "_read_all",
                        lambda handle, limit: reads.append(1) or real(handle, limit))
    first, digest = initial.read_initial_file(str(path))
    second, again = initial.read_initial_file(str(path))
    assert len(reads) == 1 and again == digest and np.array_equal(first, second)
    second[0, 0, 0] = 99.0  # a copy: the next task's start is not changed by this one
    assert initial.read_initial_file(str(path))[0][0, 0, 0] == beads[0, 0, 0]
    moved = beads.copy()
    moved[0, :, 0] += 0.25
    np.save(path, moved)  # another content at the same path: read and hashed anew
    third, other = initial.read_initial_file(str(path))
    assert len(reads) == 2 and other != digest and np.array_equal(third, moved)


# --------------------------------------------------------------- item 2: the movie's default path

VICTIM = b"precious bytes that no movie may replace\n"


@pytest.mark.parametrize("given", ["default", "--out"])
def test_a_link_at_the_movie_path_inside_a_sweep_is_refused_in_one_line(finished, tmp_path,
                                                                       capsys, given):
    directory = _copy(finished, tmp_path)
    folder, name = _only_task(directory)
    victim = tmp_path / "victim.gif"
    victim.write_bytes(VICTIM)
    out = folder.file("tasks", f"{name}.gif")  # the default name beside the run file
    os.symlink(victim, out)
    capsys.readouterr()
    command = ["movie", folder.result_path(name), "--format", "gif", "--dpi", "20"]
    assert main(command + (["--out", out] if given == "--out" else [])) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "symbolic link" in err[0] and out in err[0], err
    assert victim.read_bytes() == VICTIM and os.path.islink(out)


def test_the_movie_write_itself_is_confined(finished, tmp_path):
    """A link planted after the check (between ``check_output`` and the write) is refused by
    the write, not followed."""
    from filsed_mpi.analysis.movie import make_movie

    directory = _copy(finished, tmp_path)
    folder, name = _only_task(directory)
    victim = tmp_path / "victim.gif"
    victim.write_bytes(VICTIM)
    out = folder.file("tasks", f"{name}.gif")
    os.symlink(victim, out)
    with pytest.raises(LinkRefused):
        make_movie(folder.result_path(name), out, fmt="gif", dpi=20)
    assert victim.read_bytes() == VICTIM and confinement(out) is None
    os.remove(out)
    frames, _ = make_movie(folder.result_path(name), out, fmt="gif", dpi=20)
    assert frames >= 1 and open(out, "rb").read(3) == b"GIF"


# ------------------------------------------------------ item 2: the tools' files, whole or not at all

def _stability_row(case, **extra):
    return dict(case=case, outcome="completed", t_final=1.0, steps=3, rejected=0, wall_s=0.1,
                max_bond_error=1e-9, position_error_L=1e-9, bending_energy_over_FeL=0.1,
                reason="", **extra)


def test_a_tool_table_that_fails_half_way_leaves_the_old_file_whole(tmp_path, monkeypatch):
    from filsed_mpi.tools import convergence, stability

    out = tmp_path / "stability.csv"
    out.write_text("the previous table\n")
    rows = iter([_stability_row("a"), _stability_row("b", unexpected=1)])
    monkeypatch.setattr(stability, "run_case", lambda label, options: next(rows))
    with pytest.raises(ValueError):  # the second row has a column the first has not
        stability.run_suite(cases=[("a", {}), ("b", {})], out_path=str(out),
                            echo=lambda *_: None)
    assert out.read_text() == "the previous table\n" and os.listdir(tmp_path) == [out.name]
    table = tmp_path / "convergence.csv"
    table.write_text("the previous table\n")
    with pytest.raises(ValueError):
        convergence.write_table([{"not a field": 1}], str(table))
    assert table.read_text() == "the previous table\n"
    stability.run_suite(cases=[], out_path=None, echo=lambda *_: None)  # (no rows, no file)
    rows = iter([_stability_row("a"), _stability_row("b")])
    stability.run_suite(cases=[("a", {}), ("b", {})], out_path=str(out), echo=lambda *_: None)
    assert out.read_text().splitlines()[0].startswith("case,outcome,t_final")
    assert len(out.read_text().splitlines()) == 3


def test_a_link_swapped_in_for_the_temporary_file_is_not_written_through(tmp_path,
                                                                        monkeypatch):
    """The temporary name is created afresh (``O_EXCL | O_NOFOLLOW``) and then written: a link
    put in its place between the two (a race) is refused, not followed: tables, files and
    figures (``atomic_savefig`` draws into a no-follow descriptor, not onto the name)."""
    victim = tmp_path / "victim.txt"
    victim.write_bytes(VICTIM)
    created = atomic._create_afresh

    def swapped(temporary):
        created(temporary)
        os.remove(temporary)
        os.symlink(victim, temporary)

    monkeypatch.setattr(atomic, "_create_afresh", swapped)
    from matplotlib.figure import Figure
    figure = Figure()
    figure.add_subplot().plot([0, 1], [1, 0])
    for write in (lambda: atomic.write_text(str(tmp_path / "table.csv"), "new\n"),
                  lambda: atomic.write_bytes(str(tmp_path / "run.h5"), b"new"),
                  lambda: atomic.atomic_savefig(figure, str(tmp_path / "shape.png"))):
        with pytest.raises(LinkRefused):
            write()
        assert victim.read_bytes() == VICTIM
    assert sorted(p.name for p in tmp_path.iterdir()) == ["victim.txt"]


def test_the_baseline_tool_reads_a_sweep_through_its_directory_never_a_link(tmp_path):
    """``analysis.digest.sweep_digest`` (``baseline save``) lists and reads a sweep's task
    files by ``SweepDirectory`` and ``open_regular``: a task summary, run file or table planted
    as a link is refused (``LinkRefused``), never read through; a plain one is digested."""
    from filsed_mpi.analysis.digest import sweep_digest
    sweep = tmp_path / "sweep"
    (sweep / "tasks").mkdir(parents=True)
    (sweep / "sweep.json").write_text("{}")
    (sweep / "tasks" / "a.json").write_text('{"outcome": "completed", "wall_time": 3}')
    (sweep / "results.csv").write_text("name,v,wall_time_s\na,1.5,3\n")
    assert sweep_digest(str(sweep)) == {"sweep": {"a.json": {"outcome": "completed"}},
                                        "results.csv": {"a": {"name": "a", "v": "1.5"}}}
    victim = tmp_path / "victim.json"
    victim.write_text('{"secret": 1}')
    for planted in (sweep / "tasks" / "b.json", sweep / "tasks" / "a.h5",
                    sweep / "results.csv"):
        if planted.exists():
            planted.rename(planted.with_suffix(".kept"))
        planted.symlink_to(victim)
        with pytest.raises(LinkRefused):
            sweep_digest(str(sweep))
        planted.unlink()
        if planted.with_suffix(".kept").exists():
            planted.with_suffix(".kept").rename(planted)
    assert victim.read_text() == '{"secret": 1}'

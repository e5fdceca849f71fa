"""Figures and movies through the atomic writer (issue 22, item 4): a figure or movie that fails
midway, or a process killed while it draws, leaves no part of it under its final name (the
previous file, if any, stays whole)."""
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from matplotlib.figure import Figure

from filsed_mpi.analysis import movie
from filsed_mpi.analysis.plots import new_figure, save_figure
from filsed_mpi.store.atomic import atomic_savefig


def _half_then(error):
    """A ``Figure.savefig`` that writes a few bytes of PNG to its target, then fails."""
    def savefig(self, target, **options):
        if hasattr(target, "write"):  # (atomic_savefig draws into an open file)
            target.write(b"\x89PNG\r\n\x1a\n" + b"\0" * 100)
        else:
            with open(target, "wb") as handle:
                handle.write(b"\x89PNG\r\n\x1a\n" + b"\0" * 100)
        raise error
    return savefig


def _figure():
    fig, ax = new_figure()
    ax.plot(np.arange(5), np.arange(5) ** 2)
    return fig


def test_a_savefig_that_fails_midway_leaves_no_file(tmp_path, monkeypatch):
    fig = _figure()
    monkeypatch.setattr(Figure, "savefig", _half_then(RuntimeError("renderer failed")))
    with pytest.raises(RuntimeError):
        save_figure(fig, tmp_path / "shape", formats=("png",))
    assert os.listdir(tmp_path) == []  # neither shape.png nor a temporary


def test_a_failed_figure_keeps_the_previous_one(tmp_path, monkeypatch):
    fig = _figure()
    first, = save_figure(fig, tmp_path / "shape", formats=("png",))
    before = first.read_bytes()
    monkeypatch.setattr(Figure, "savefig", _half_then(OSError(28, "No space left on device")))
    with pytest.raises(OSError):
        atomic_savefig(fig, str(first))
    assert first.read_bytes() == before and os.listdir(tmp_path) == ["shape.png"]


def test_a_kill_while_drawing_leaves_nothing_under_the_final_name(tmp_path):
    script = textwrap.dedent(f"""
        import os, signal
        from matplotlib.figure import Figure
        from filsed_mpi.analysis.plots import new_figure, save_figure

        def savefig(self, target, **options):
            target.write(b"\\x89PNG\\r\\n\\x1a\\n" + b"\\0" * 100)  # (an open file)
            target.flush()
            os.kill(os.getpid(), signal.SIGKILL)

        Figure.savefig = savefig
        fig, ax = new_figure()
        save_figure(fig, {str(tmp_path / "shape")!r}, formats=("png",))
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=120,
                            env={**os.environ, "MPLBACKEND": "Agg"})
    assert result.returncode == -9, result.stderr
    assert not (tmp_path / "shape.png").exists()
    leftovers = os.listdir(tmp_path)
    assert all(name.startswith(".shape.png.tmp") for name in leftovers)  # clean removes them


def _pair(frames=6, N=6):
    """A falling pair of straight filaments, ``frames`` frames."""
    t = np.linspace(0.0, 1.0, frames)
    positions = np.zeros((frames, 2 * N, 3))
    positions[:, :N, 0] = np.linspace(-1.2, -0.2, N)
    positions[:, N:, 0] = np.linspace(0.2, 1.2, N)
    positions[:, :, 2] = -t[:, None]
    return dict(time=t, positions=positions, filament=np.repeat([0, 1], N), n_filaments=2,
                N=N, scene="III", parameters=dict(B=10.0, d=0.4),
                position_error=np.zeros(frames))


def test_a_movie_that_fails_midway_leaves_no_movie(tmp_path, monkeypatch):
    from matplotlib.animation import PillowWriter

    grabbed = []

    def grab_frame(self, **options):
        grabbed.append(1)
        if len(grabbed) == 3:
            raise RuntimeError("killed at frame 3")
        return original(self, **options)

    original = PillowWriter.grab_frame
    monkeypatch.setattr(PillowWriter, "grab_frame", grab_frame)
    out = tmp_path / "pair.gif"
    with pytest.raises(RuntimeError):
        movie.make_movie(None, out, trajectory=_pair(), fmt="gif", dpi=20)
    assert len(grabbed) == 3 and os.listdir(tmp_path) == []

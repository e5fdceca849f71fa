"""``python -m filsed_mpi movie``: mp4 through imageio-ffmpeg's ffmpeg, gif through Pillow, from
a short synthetic trajectory and from a run file that holds the final positions only."""
import sys

import h5py
import numpy as np
import pytest

from filsed_mpi.__main__ import main
from filsed_mpi.analysis import movie
from filsed_mpi.analysis.frames import load_trajectory


def _trajectory(frames=6, N=8):
    t = np.linspace(0.0, 2.0, frames)
    s = np.linspace(-0.5, 0.5, N)
    positions = np.zeros((frames, 2 * N, 3))
    for k, tk in enumerate(t):
        positions[k, :N, 0], positions[k, N:, 0] = s - 0.8, s + 0.8
        positions[k, :, 2] = -1.3 * tk + 0.05 * tk * (1 - (2 * np.r_[s, s]) ** 2)
        positions[k, N:, 1] = 0.5
    return dict(time=t, positions=positions, filament=np.repeat([0, 1], N), n_filaments=2,
                N=N, scene="I", parameters=dict(B=10.0, d=0.5), position_error=np.zeros(frames))


def _final_only_run_file(path, N=8):
    with h5py.File(path, "w") as h5:
        h5.attrs["format_version"] = 1  # (every run file has one; format 1: before seals)
        h5.attrs["scene"] = "III"
        for key, value in dict(scene="III", B=10.0, d=0.5, N=N, L=1.0, gamma0=5.0,
                               force="none", mobility="oseen", pin_separation=False, tilt=0.0,
                               rtol="none").items():
            h5.attrs[f"param_{key}"] = value
        h5.attrs["t_final_tau_c"] = 2.0
        positions = np.zeros((2 * N, 3))
        positions[:N, 0] = np.linspace(-1.25, -0.25, N)
        positions[N:, 0] = np.linspace(0.25, 1.25, N)
        h5.create_dataset("final/positions", data=positions)


def test_mp4_is_an_mp4_with_every_frame(tmp_path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "pair.mp4"
    assert movie.render(_trajectory(), out, fmt="mp4") == 6
    head = out.read_bytes()[:12]
    assert head[4:8] == b"ftyp" and out.stat().st_size > 1000
    assert imageio_ffmpeg.count_frames_and_secs(str(out))[0] == 6


def test_gif_with_a_fixed_window(tmp_path):
    from PIL import Image

    out = tmp_path / "pair.gif"
    assert movie.render(_trajectory(), out, fmt="gif", window="fixed", stride=2) == 3
    assert out.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    assert Image.open(out).n_frames == 3


def test_the_command_on_a_run_file_with_final_positions_only(tmp_path, capsys):
    run = tmp_path / "run.h5"
    _final_only_run_file(run)
    trajectory = load_trajectory(run)
    assert trajectory["final_only"] and trajectory["positions"].shape == (1, 16, 3)
    assert trajectory["parameters"]["rtol"] is None and list(trajectory["filament"][7:9]) == [0, 1]
    assert main(["movie", str(run), "--format", "gif"]) == 0
    assert (tmp_path / "run.gif").stat().st_size > 1000
    assert "1 frame(s)" in capsys.readouterr().out
    assert not list(tmp_path.glob(".*partial*"))


def test_a_missing_imageio_ffmpeg_falls_back_to_a_gif_with_a_notice(tmp_path, capsys,
                                                                      monkeypatch):
    run = tmp_path / "run.h5"
    _final_only_run_file(run)
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails
    with pytest.raises(movie.MissingPackage):  # the renderer itself still says it
        movie.render(_trajectory(), tmp_path / "direct.mp4", fmt="mp4")
    assert main(["movie", str(run), "--out", str(tmp_path / "run.mp4")]) == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if "imageio-ffmpeg" in line]
    assert len(notes) == 1 and "GIF" in notes[0] and str(tmp_path / "run.gif") in notes[0]
    assert not (tmp_path / "run.mp4").exists()
    assert (tmp_path / "run.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def _suspension(M, N=6, frames=3, box=(3.0, 3.0, 4.0)):
    """A synthetic suspension trajectory: ``M`` straight horizontal filaments in ``box``."""
    rng = np.random.default_rng(1)
    s = np.linspace(-0.5, 0.5, N)
    centres = rng.uniform(0.0, 1.0, (M, 3)) * np.asarray(box)
    beads = (centres[:, None, :] + s[None, :, None] * np.array([1.0, 0.0, 0.0])).reshape(-1, 3)
    positions = np.stack([beads - [0.0, 0.0, 0.1 * k] for k in range(frames)])
    return dict(time=np.linspace(0.0, 1.0, frames), positions=positions,
                filament=np.repeat(np.arange(M), N), n_filaments=M, N=N, scene="suspension",
                parameters=dict(B=100.0, filaments=M, box=list(box)),
                position_error=np.zeros(frames))


def test_a_suspension_of_many_filaments_has_a_short_legend(tmp_path):
    """16 filaments share four colours: the legend is the box and one entry for all of them
    (not 16 entries, not none); a few filaments are named one by one, beside the box."""
    fig, draw, frames = movie.movie_figure(_suspension(16))
    texts = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert texts == ["periodic box", "16 filaments (colours repeat)"] and frames == 3
    fig, _, _ = movie.movie_figure(_suspension(3))
    texts = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert sorted(texts) == ["filament 1", "filament 2", "filament 3", "periodic box"]
    out = tmp_path / "suspension.gif"
    assert movie.render(_suspension(16), out, fmt="gif", dpi=30) == 3


@pytest.mark.parametrize("option, value, allowed", [("--stride", "0", ">= 1"),
                                                    ("--stride", "-3", ">= 1"),
                                                    ("--fps", "0", "in [1, 120]"),
                                                    ("--dpi", "5000", "in [10, 1000]")])
def test_a_bad_movie_option_is_one_line_naming_it_and_its_range(tmp_path, capsys, option,
                                                                 value, allowed):
    run = tmp_path / "run.h5"
    _final_only_run_file(run)
    assert main(["movie", str(run), "--format", "gif", option, value]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"filsed_mpi movie: error: {option}: must be an integer {allowed} "
                   f"(got {value})"]
    assert not (tmp_path / "run.gif").exists()

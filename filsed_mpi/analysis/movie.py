"""A movie of one run file: ``python -m filsed_mpi movie RUN.h5 --out RUN.mp4``.

Every frame of the run's trajectory (``analysis.frames.load_trajectory``) is drawn in the
plane of motion, ``x-z`` (the field points along ``-z``; scene I's filaments, offset in ``y``,
are projected onto it and told apart by colour, as every pair is: filament 1 blue, filament 2
orange), with equal axes, the time in tau_c in the top-left corner and an arrow for the field
direction in the top-right one. The window follows the centre of mass of all beads (default,
``window="follow"``: a square of fixed size, the largest extent of the beads about their centre
of mass over the run plus a margin, so the scale never changes) or holds every frame at once
(``window="fixed"``). A suspension's periodic box is drawn as a dashed rectangle (its x-z
face) and each filament is wrapped into it whole, by its centre (``wrapped_filaments``).

MP4 is written through matplotlib's ``FFMpegWriter`` with the ffmpeg binary of the
``imageio-ffmpeg`` package (``imageio_ffmpeg.get_ffmpeg_exe()``; no system ffmpeg needed), GIF
through the ``PillowWriter`` (Pillow comes with matplotlib). A missing ``imageio-ffmpeg`` is
``MissingPackage`` with a one-line message naming it (and ``--format gif``) for ``render``;
the ``movie`` command falls back to a GIF with a one-line notice (``mp4_or_gif``).

The run file is untrusted until its seal verifies (``store.integrity.read_sealed``): a
damaged file is one line, never a movie. A movie inside a sweep directory (the default,
``tasks/NAME.mp4`` beside its run file) is never written through a link: a link at its name,
or among the directories below the sweep directory, is refused in one line before any frame
is drawn (``check_output``) and again when the file is written (the write is confined,
``store.atomic.confined``).
"""
import io
import logging
import os

import numpy as np
from matplotlib.animation import FFMpegWriter, PillowWriter
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ..store.atomic import LinkRefused, atomic_write, check_output_file, confined
from ..store.integrity import read_sealed
from ..store.sweepdir import sweep_directory_of
from .frames import describe, load_trajectory

logger = logging.getLogger(__name__)

FORMATS = ("mp4", "gif")
WINDOWS = ("follow", "fixed")
COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red")


class MissingPackage(RuntimeError):
    """An optional package the movie needs is not installed (the message says which)."""


def ffmpeg_path() -> str:
    """The ffmpeg binary of ``imageio-ffmpeg``; ``MissingPackage`` when it is not installed."""
    try:
        import imageio_ffmpeg
    except ImportError:
        raise MissingPackage("mp4 needs the package imageio-ffmpeg (pip install imageio-ffmpeg, "
                             "or pip install 'filsed_mpi[view]'); or use --format gif") from None
    return imageio_ffmpeg.get_ffmpeg_exe()


def _window(positions, follow, margin=0.08):
    """``(centres (frames, 2), half-width)`` of the square x-z window of every frame."""
    xz = positions[:, :, [0, 2]]
    if follow:
        centres = xz.mean(axis=1)
        half = np.abs(xz - centres[:, None, :]).max()
    else:
        lo, hi = xz.min(axis=(0, 1)), xz.max(axis=(0, 1))
        centres = np.repeat(((lo + hi) / 2)[None, :], len(xz), axis=0)
        half = (hi - lo).max() / 2
    half = max(float(half), 0.05) * (1 + 2 * margin)
    return centres, half


def periodic_box(trajectory):
    """The box edges ``(3,)`` in L of a suspension's trajectory (its ``box`` parameter), else
    ``None``."""
    box = (trajectory.get("parameters") or {}).get("box")
    if box is None:
        return None
    box = np.asarray(box, dtype=float).reshape(-1)
    return box if box.shape == (3,) and np.all(np.isfinite(box)) and np.all(box > 0) else None


def wrapped_filaments(positions, filament, n_filaments, box):
    """``positions (frames, n, 3)`` with each filament shifted by whole box edges so that its
    centre lies in the box: filaments stay whole (a filament across a face sticks out)."""
    out = np.array(positions, dtype=float)
    for k in range(n_filaments):
        chosen = filament == k
        centre = out[:, chosen].mean(axis=1)                 # (frames, 3)
        out[:, chosen] -= (box * np.floor(centre / box))[:, None, :]
    return out


def render(trajectory, out, *, fmt="mp4", window="follow", fps=20, stride=1, dpi=100,
           size=4.0, title=None):
    """Write the movie of ``trajectory`` (a ``load_trajectory`` dict) to ``out``; returns the
    number of frames written."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS} (got {fmt!r})")
    if window not in WINDOWS:
        raise ValueError(f"window must be one of {WINDOWS} (got {window!r})")
    if fmt == "mp4":
        import matplotlib

        matplotlib.rcParams["animation.ffmpeg_path"] = ffmpeg_path()
    fig, draw, frames = movie_figure(trajectory, window=window, stride=stride, dpi=dpi,
                                     size=size, title=title)
    writer = (FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p", "-vf",
                                                         "pad=ceil(iw/2)*2:ceil(ih/2)*2"])
              if fmt == "mp4" else PillowWriter(fps=fps))
    # the writer's own loop (what FuncAnimation.save does, less its two extra draws a frame)
    with writer.saving(fig, str(out), dpi):
        for i in range(frames):
            draw(i)
            writer.grab_frame()
    logger.info("wrote %s: %d frames", out, frames)
    return frames


def movie_figure(trajectory, *, window="follow", stride=1, dpi=100, size=4.0, title=None):
    """``(figure, draw, frames)``: the movie's figure, laid out, and ``draw(i)`` that puts
    frame ``i`` of the ``frames`` drawn (every ``stride``-th stored one) on it. The legend
    names up to ``len(COLOURS)`` filaments one by one; more (a cloud, a suspension) share
    colours and get no entry each: a suspension's legend is the periodic box and one entry
    for all of its filaments."""
    time = np.asarray(trajectory["time"], dtype=float)[::stride]
    positions = np.asarray(trajectory["positions"], dtype=float)[::stride]
    filament = np.asarray(trajectory["filament"])
    n_filaments = int(trajectory["n_filaments"])
    box = periodic_box(trajectory)
    if box is None:
        centres, half = _window(positions, window == "follow")
    else:  # a periodic box: the box itself, the filaments wrapped into it
        positions = wrapped_filaments(positions, filament, n_filaments, box)
        centres = np.repeat(0.5 * box[[0, 2]][None, :], len(positions), axis=0)
        half = 0.5 * max(box[0], box[2]) * 1.16

    fig = Figure(figsize=(size, size), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.set_aspect("equal", adjustable="box")
    ax.xaxis.set_major_locator(MaxNLocator(5))
    ax.yaxis.set_major_locator(MaxNLocator(5))
    ax.set_xlabel(r"$x$ [$L$]")
    ax.set_ylabel(r"$z$ [$L$]")
    scene = trajectory.get("scene", "")
    heading = title if title is not None else describe(trajectory).rsplit(",", 1)[0]
    if scene == "I":
        heading += "\n(x-z projection; filaments offset in y)"
    elif n_filaments > len(COLOURS):  # a cloud: M filaments, x-z projection
        heading += f"\n{n_filaments} filaments, x-z projection"
    ax.set_title(heading, fontsize="small")
    if box is not None:
        from matplotlib.patches import Rectangle

        ax.add_patch(Rectangle((0.0, 0.0), box[0], box[2], fill=False, lw=0.8, ls="--",
                               color="0.4", label="periodic box"))
    marker = 2.5 if n_filaments <= len(COLOURS) else 1.0
    few = n_filaments <= len(COLOURS)
    lines = [ax.plot([], [], "o-", ms=marker, lw=1.2, color=COLOURS[k % len(COLOURS)],
                     label=f"filament {k + 1}" if few else None)[0]
             for k in range(n_filaments)]
    if few and n_filaments > 1:
        ax.legend(loc="lower right", fontsize="x-small", frameon=False)
    elif box is not None:  # many filaments, colours repeating: the box and one entry for all
        handles = [ax.patches[0], lines[0]]
        ax.legend(handles, ["periodic box", f"{n_filaments} filaments (colours repeat)"],
                  loc="lower right", fontsize="x-small", frameon=False)
    clock = ax.text(0.03, 0.97, "", transform=ax.transAxes, ha="left", va="top",
                    fontsize="small", family="monospace")
    ax.annotate("", xy=(0.92, 0.78), xytext=(0.92, 0.95), xycoords="axes fraction",
                arrowprops=dict(arrowstyle="-|>", color="0.3", lw=1.5))
    ax.text(0.89, 0.865, r"$F_e$", transform=ax.transAxes, ha="right", va="center",
            fontsize="small", color="0.3")
    members = [filament == k for k in range(n_filaments)]

    def draw(i):
        for line, chosen in zip(lines, members):
            line.set_data(positions[i, chosen, 0], positions[i, chosen, 2])
        cx, cz = centres[i]
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(cz - half, cz + half)
        clock.set_text(f"t = {time[i]:7.2f} " + r"$\tau_c$")
        return [*lines, clock]

    # lay the figure out once, on the widest tick labels of the run, then freeze the layout:
    # constrained layout on every frame would cost most of the render time
    draw(int(np.argmax(np.abs(centres).sum(axis=1))))
    fig.canvas.draw()
    fig.set_layout_engine("none")
    return fig, draw, len(time)


def make_movie(path, out, trajectory=None, **options):
    """The movie of the run file ``path``; returns ``(frames, trajectory)``. The file's seal is
    checked first (``store.integrity.read_sealed``: ``RunFileError`` for a damaged file), and
    the bytes checked are those drawn; ``trajectory`` (a ``load_trajectory`` dict of them)
    skips the reading. Written through ``store.atomic.atomic_write`` (a temporary beside
    ``out``, fsynced, renamed): a failed render leaves no half movie."""
    if trajectory is None:
        data, _ = read_sealed(path)
        trajectory = load_trajectory(io.BytesIO(data))
    out = os.path.abspath(str(out))
    suffix = os.path.splitext(out)[1]
    frames = []

    def write(temporary):
        partial = temporary + suffix  # the writers choose the container by the suffix
        try:
            frames.append(render(trajectory, partial, **options))
            os.replace(partial, temporary)
        finally:
            if os.path.exists(partial):
                os.unlink(partial)

    folder = sweep_directory_of(out)
    if folder is None:
        atomic_write(out, write)
    else:
        with confined(folder.path, on_link=None):  # a link at out: LinkRefused, not followed
            atomic_write(out, write)
    return frames[0], trajectory


def check_output(out) -> str:
    """``store.atomic.check_output_file(out)``, and inside a sweep directory no link at
    ``out`` nor between the sweep directory and it (``LinkRefused``, one line; checked before
    work, and again by ``make_movie``'s confined write)."""
    folder = sweep_directory_of(out)
    if folder is not None:
        from ..store.atomic import check_no_link_between

        check_no_link_between(folder.path, out)
        if os.path.islink(out):
            raise LinkRefused(f"{out} is a symbolic link inside the sweep directory "
                              f"{folder.path}: refusing to write the movie through it (remove "
                              f"it, or give --out elsewhere)")
    return check_output_file(out)


def mp4_or_gif(fmt, out) -> tuple:
    """``(fmt, out, notice)``: ``fmt`` and ``out`` as asked, or, for an mp4 without the
    optional ``imageio-ffmpeg``, a GIF (Pillow, which matplotlib brings) beside it,
    ``NAME.gif`` for ``NAME.mp4``, with a one-line ``notice`` saying so (else ``None``)."""
    if fmt != "mp4":
        return fmt, out, None
    try:
        ffmpeg_path()
    except MissingPackage:
        stem, suffix = os.path.splitext(str(out))
        gif = (stem if suffix.lower() == ".mp4" else str(out)) + ".gif"
        return "gif", gif, (f"mp4 needs the optional package imageio-ffmpeg (pip install "
                            f"'filsed_mpi[view]'): writing a GIF instead, {gif}")
    return fmt, out, None


def default_output(path, fmt):
    stem = str(path)
    stem = stem[:-3] if stem.endswith(".h5") else stem
    return f"{stem}.{fmt}"


__all__ = ["render", "movie_figure", "make_movie", "mp4_or_gif", "ffmpeg_path", "MissingPackage",
           "FORMATS", "WINDOWS", "default_output", "check_output"]

"""The bead positions of a run file as frames, for movies and shape figures.

``load_trajectory(path)`` returns the dict of ``store.runfile.read_trajectory`` (the H5MD
trajectory every run file holds from run-file format 3 on):

- ``time`` ``(frames,)`` in tau_c; ``positions`` ``(frames, beads, 3)`` in L, lab frame;
- ``filament`` ``(beads,)`` the filament index of each bead; ``n_filaments``, ``N``;
- ``scene``, ``parameters`` (the ``SimulationConfig`` fields), ``position_error`` ``(frames,)``
  in L (NaN where unknown).

Run files written before trajectories existed, or with ``trajectory = "none"``, hold the final
positions only (``/final/positions``): they give one frame, at ``t_final``, and ``trajectory["final_only"]``
is True. ``start_frame(parameters)`` rebuilds the straight start of a run
(``SimulationConfig.build``: every run starts there, bit for bit), so that a figure can show
start and end even then.
"""
import math

import h5py
import numpy as np

from ..simulation.config import SimulationConfig
from ..store import runfile
from ..store.atomic import read_hdf5
from ..store.initial import with_initial

#: Config fields whose unset value (None) the run file stores as the string "none".
_NONE_FIELDS = ("d", "force", "dt", "rtol", "output_interval", "bead_mass")


def load_trajectory(path) -> dict:
    """Every stored frame of the run file ``path`` (a path, or a file object holding its bytes:
    ``store.integrity.read_sealed``'s) (module docstring)."""
    reader = getattr(runfile, "read_trajectory", None)
    if reader is not None:
        try:
            out = dict(reader(path if hasattr(path, "read") else str(path)))
        except (KeyError, ValueError):  # a run file from before trajectories
            out = None
        if out is not None and len(out["time"]) > 0:  # (trajectory "none": no frames)
            out.setdefault("final_only", len(out["time"]) <= 1)
            return out
    return _final_only(path)


def _final_only(path) -> dict:
    with read_hdf5(path) as h5:
        positions = h5["final/positions"][:]
        parameters = {}
        for key, value in h5.attrs.items():
            if key.startswith("param_"):
                name = key[len("param_"):]
                value = value.item() if isinstance(value, np.generic) else value
                if name in _NONE_FIELDS and isinstance(value, str) and value == "none":
                    value = None
                parameters[name] = value
        t_final = float(h5.attrs.get("t_final_tau_c", math.nan))
        error = math.nan
        if "errors/position_error" in h5 and h5["errors/position_error"].size:
            error = float(np.ravel(h5["errors/position_error"][:])[-1])
        scene = h5.attrs.get("scene", parameters.get("scene", ""))
    N = int(parameters.get("N", positions.shape[0]))
    n_filaments = max(1, positions.shape[0] // N)
    return dict(time=np.array([t_final]), positions=positions[None, :, :],
                filament=np.repeat(np.arange(n_filaments), N), n_filaments=n_filaments, N=N,
                scene=str(scene), parameters=parameters, position_error=np.array([error]),
                final_only=True)


def start_frame(parameters) -> np.ndarray:
    """The bead positions ``(beads, 3)`` in L at ``t = 0`` of a run with these parameters."""
    fields = SimulationConfig.field_names()
    config = SimulationConfig(**{k: v for k, v in parameters.items() if k in fields})
    positions = with_initial(config).build()[2]
    return np.asarray(positions, dtype=float) / float(config.L)


def frames_at(trajectory, count=4):
    """``[(t, positions)]`` of about ``count`` frames evenly spread in time, first and last
    included; with the final frame only, the straight start (rebuilt) and the end."""
    time, positions = trajectory["time"], trajectory["positions"]
    if trajectory.get("final_only") or len(time) <= 1:
        out = []
        try:
            out.append((0.0, start_frame(trajectory["parameters"])))
        except Exception:  # noqa: BLE001 (parameters of an unknown version: the end only)
            pass
        return out + [(float(time[-1]), positions[-1])]
    wanted = np.linspace(time[0], time[-1], count)
    picks = sorted({int(np.argmin(np.abs(time - t))) for t in wanted})
    return [(float(time[k]), positions[k]) for k in picks]


def describe(trajectory) -> str:
    """One line: scene, B, d, frames."""
    p = trajectory["parameters"]
    d = p.get("d")
    M, R = p.get("filaments"), p.get("radius")
    return (f"scene {trajectory['scene']}, B = {float(p.get('B', math.nan)):g}"
            + ("" if d is None else f", d = {float(d):g} L")
            + ("" if M is None else f", M = {int(M)}")
            + ("" if R is None else f", R = {float(R):g} L")
            + f", {len(trajectory['time'])} frame(s)")


__all__ = ["load_trajectory", "start_frame", "frames_at", "describe"]

"""The bead positions a run keeps at its samples (``SimulationConfig.trajectory``).

A ``Trajectory`` is fed by ``solver.Simulation._sample`` at every output sample with the bead
positions in the laboratory frame, in ``L``; it keeps them all (``every``), the last one
(``final``) or none (``none``). The solver lands exactly on every output time, so a frame is
the state at its sample time (no interpolation) and its error is the sample's Richardson
``position_error``. ``state()``/``load_state()`` carry the frames through checkpoints, so a
resumed run keeps exactly the frames of an uninterrupted one.
"""
import numpy as np

from .config import TRAJECTORY_MODES


class Trajectory:
    """Frames ``(n_beads, 3)`` in ``L`` of the samples that ``mode`` keeps."""

    def __init__(self, mode: str, n_beads: int):
        if mode not in TRAJECTORY_MODES:
            raise ValueError(f"trajectory mode must be one of {TRAJECTORY_MODES} (got {mode!r})")
        self.mode = mode
        self.n_beads = n_beads
        self._frames = []

    def __call__(self, time, positions, observables) -> None:
        """Record one sample (the signature of a ``Simulation`` observer)."""
        if self.mode == "every":
            self._frames.append(np.array(positions, dtype=float))
        elif self.mode == "final":
            self._frames = [np.array(positions, dtype=float)]

    def __len__(self) -> int:
        return len(self._frames)

    def frames(self) -> np.ndarray:
        """``(frames, n_beads, 3)`` in ``L``."""
        if not self._frames:
            return np.zeros((0, self.n_beads, 3))
        return np.stack(self._frames)

    def state(self) -> dict:
        return {"positions": self.frames()}

    def load_state(self, state: dict) -> None:
        frames = np.asarray(state["positions"], dtype=float).reshape(-1, self.n_beads, 3)
        self._frames = [frame.copy() for frame in frames]

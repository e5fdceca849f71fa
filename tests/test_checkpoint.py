"""Checkpoint files: exact round trip, atomic rotation, corruption detected, fallback to _prev."""
import os

import h5py
import numpy as np
import pytest

from filsed_mpi.store.checkpoint import (CheckpointError, load_checkpoint, load_newest,
                                         previous_path, write_checkpoint)
from filsed_mpi.simulation.config import SimulationConfig
from filsed_mpi.simulation.solver import Simulation

CONFIG = SimulationConfig(scene="III", d=0.3, B=50.0, N=10, dt=0.02, t_end=0.6)


def _stopped(iteration):
    simulation = Simulation(CONFIG, stop_iteration=iteration)
    assert simulation.run().outcome == "stopped"
    return simulation


def _write(path, simulation):
    write_checkpoint(str(path), simulation.state(), "abc123", CONFIG.as_dict())


def test_round_trip_is_exact_and_continues_bit_for_bit(tmp_path):
    path = tmp_path / "t.ckpt.h5"
    first = _stopped(11)
    _write(path, first)
    state = load_checkpoint(str(path), "abc123")
    original = first.state()
    assert set(state) == set(original)
    for key, value in original.items():
        assert type(state[key]) is type(value), key
        np.testing.assert_array_equal(state[key], value)
    resumed = Simulation(CONFIG)
    resumed.load_state(state)
    resumed.run()
    uninterrupted = Simulation(CONFIG)
    uninterrupted.run()
    np.testing.assert_array_equal(resumed.integrator.positions, uninterrupted.integrator.positions)
    for name, values in uninterrupted.series.arrays().items():
        np.testing.assert_array_equal(resumed.series.arrays()[name], values)
    with h5py.File(path, "r") as h5:
        assert h5.attrs["format"] == 1 and h5.attrs["task_id"] == "abc123"
        assert "code_version" in h5.attrs and "parameters" in h5.attrs
        assert h5["state/integrator/positions"].fletcher32


def _two_checkpoints(path):
    """Write checkpoints at two different steps; returns (older, newer) step numbers."""
    older, newer = _stopped(5), _stopped(11)
    _write(path, older)
    _write(path, newer)
    steps = older.integrator.iteration, newer.integrator.iteration
    assert steps[0] < steps[1]
    return steps


def test_rotation_keeps_the_previous_checkpoint(tmp_path):
    path = tmp_path / "t.ckpt.h5"
    older, newer = _two_checkpoints(path)
    assert load_checkpoint(str(path))["integrator/iteration"] == newer
    assert load_checkpoint(previous_path(str(path)))["integrator/iteration"] == older
    assert sorted(os.listdir(tmp_path)) == ["t.ckpt.h5", "t.ckpt_prev.h5"]  # no temporaries


def _flip_byte_in_data(path):
    with h5py.File(path, "r") as h5:
        dataset = h5["state/integrator/positions"]
        offset = dataset.id.get_chunk_info(0).byte_offset
    with open(path, "r+b") as handle:
        handle.seek(offset + 17)
        byte = handle.read(1)
        handle.seek(offset + 17)
        handle.write(bytes([byte[0] ^ 0x40]))


def _truncate(path):
    with open(path, "r+b") as handle:
        handle.truncate(os.path.getsize(path) // 2)


def _rewrite_consistently(path):
    # HDF5 recomputes Fletcher-32 on this write: only the SHA-256 of the state can tell.
    with h5py.File(path, "r+") as h5:
        h5["state/integrator/positions"][0, 0] += 1e-12


@pytest.mark.parametrize("damage", [_flip_byte_in_data, _truncate, _rewrite_consistently])
def test_a_damaged_newest_checkpoint_is_detected_and_prev_used(tmp_path, damage):
    path = tmp_path / "t.ckpt.h5"
    older, _ = _two_checkpoints(path)
    damage(str(path))
    with pytest.raises(CheckpointError):
        load_checkpoint(str(path))
    state, used = load_newest(str(path), "abc123")
    assert used == previous_path(str(path))
    assert state["integrator/iteration"] == older


def test_a_checkpoint_of_another_task_is_refused(tmp_path):
    path = tmp_path / "t.ckpt.h5"
    _write(path, _stopped(5))
    with pytest.raises(CheckpointError, match="belongs to task"):
        load_checkpoint(str(path), "another")
    assert load_newest(str(tmp_path / "missing.ckpt.h5")) == (None, None)

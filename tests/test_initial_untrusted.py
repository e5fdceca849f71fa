"""``--initial`` files are untrusted input (issue 22, item 3): shape, dtype and layout are read
from metadata before any data; declarations beyond the model's limits, HDF5 external links,
soft links through them, virtual datasets, external raw storage and non-float dtypes are one
line naming the file and the reason; directories, FIFOs and devices are named as such (a FIFO
is never opened for reading); the file's content is part of the task's identity."""
import os
import signal
import tracemalloc

import h5py
import numpy as np
import pytest

from filsed_mpi.__main__ import main
from filsed_mpi.simulation.config import ConfigError, SimulationConfig
from filsed_mpi.store import initial
from filsed_mpi.store.initial import MAX_INITIAL_BYTES, with_initial
from filsed_mpi.sweep.spec import task_identity

N = 8


def _beads(filaments=4, seed=0):
    config = SimulationConfig(scene="cloud", filaments=filaments, radius=2.0, N=N, B=100.0,
                              seed=seed)
    return config.build()[2].reshape(filaments, N, 3)


def _config(path, **fields):
    return SimulationConfig(scene="cloud", initial=str(path), N=N, B=100.0, **fields)


def _refusal(path, **fields):
    """The one-line ``ConfigError`` of ``with_initial`` on ``path``, and the peak of memory
    traced while it ran (bytes)."""
    tracemalloc.start()
    try:
        with pytest.raises(ConfigError) as caught:
            with_initial(_config(path, **fields)).validate()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    message = str(caught.value)
    assert caught.value.field == "initial" and "\n" not in message and str(path) in message
    return message, peak


def _h5(path, fill):
    with h5py.File(path, "w") as h5:
        fill(h5)
    return path


def test_a_gzip_bomb_is_refused_from_its_declared_shape(tmp_path):
    # 1.4 kB on disk, declaring 1e5 x 1000 x 3 float64 = 2.4 GB (the file)
    path = _h5(tmp_path / "bomb.h5", lambda h5: h5.create_dataset(
        "positions", shape=(100_000, 1000, 3), dtype="f8", chunks=(100, 100, 3),
        compression="gzip"))
    assert os.path.getsize(path) < 10_000
    message, peak = _refusal(path)
    assert "(100000, 1000, 3)" in message and "M = 100000" in message
    assert peak < 16 * 2 ** 20  # nothing of the 2.4 GB was allocated


def test_a_valid_shape_is_read_only_after_its_checks(tmp_path, monkeypatch):
    path = _h5(tmp_path / "complex.h5", lambda h5: h5.create_dataset(
        "positions", data=_beads().astype(complex)))
    read = []
    monkeypatch.setattr(h5py.Dataset, "__getitem__",
                        lambda self, key: read.append(key) or np.zeros(self.shape))
    message, _ = _refusal(path)
    assert "complex" in message and read == []


def _npy_header(path, shape, dtype="<f8", size=None):
    """An ``.npy`` file holding only a header that declares ``shape`` (optionally extended,
    sparse, to ``size`` bytes)."""
    with open(path, "wb") as handle:
        np.lib.format.write_array_header_1_0(
            handle, {"descr": dtype, "fortran_order": False, "shape": shape})
    if size is not None:
        os.truncate(path, size)
    return path


def test_an_npy_header_declaring_22_GiB_is_refused_without_allocating(tmp_path):
    path = _npy_header(tmp_path / "huge.npy", (1_000_000, 1000, 3))  # 24e9 bytes declared
    message, peak = _refusal(path)
    assert "M = 1000000" in message and peak < 16 * 2 ** 20


def test_a_sparse_file_is_refused_from_its_size(tmp_path):
    path = _npy_header(tmp_path / "sparse.npy", (1_000_000, 1000, 3), size=22 * 2 ** 30)
    message, peak = _refusal(path)
    assert f"{22 * 2 ** 30} bytes" in message and str(MAX_INITIAL_BYTES) in message
    assert peak < 16 * 2 ** 20


def test_an_npy_file_shorter_than_its_header_says_is_truncated(tmp_path):
    path = _npy_header(tmp_path / "short.npy", (4, N, 3))
    message, _ = _refusal(path)
    assert "truncated" in message


@pytest.mark.parametrize("dtype,word", [(np.complex128, "complex"), (np.int64, "int64"),
                                        (np.longdouble, "float128"), (bool, "bool")])
def test_non_float_npy_dtypes_are_refused(tmp_path, dtype, word):
    if np.dtype(dtype).itemsize <= 8 and dtype is np.longdouble:
        pytest.skip("long double is float64 on this platform")
    path = tmp_path / "typed.npy"
    np.save(path, _beads().astype(dtype))
    message, _ = _refusal(path)
    assert word in message


def test_an_object_npy_is_refused(tmp_path):
    path = tmp_path / "objects.npy"
    np.save(path, np.empty((4, N, 3), dtype=object), allow_pickle=True)
    message, _ = _refusal(path)
    assert "objects" in message


def test_a_compound_h5_dtype_is_refused(tmp_path):
    kind = np.dtype([("x", "f8"), ("y", "f8")])
    path = _h5(tmp_path / "compound.h5", lambda h5: h5.create_dataset(
        "positions", shape=(4, N, 3), dtype=kind))
    message, _ = _refusal(path)
    assert "compound" in message


def test_an_external_link_is_refused_not_followed(tmp_path):
    elsewhere = _h5(tmp_path / "elsewhere.h5", lambda h5: h5.create_dataset(
        "positions", data=_beads()))
    path = tmp_path / "outer.h5"
    with h5py.File(path, "w") as h5:
        h5["positions"] = h5py.ExternalLink(str(elsewhere), "/positions")
    message, _ = _refusal(path)
    assert "external link" in message


def test_a_soft_link_through_an_external_link_is_refused(tmp_path):
    elsewhere = _h5(tmp_path / "elsewhere.h5", lambda h5: h5.create_dataset(
        "data/positions", data=_beads()))
    path = tmp_path / "outer.h5"
    with h5py.File(path, "w") as h5:
        h5["far"] = h5py.ExternalLink(str(elsewhere), "/data")
        h5["positions"] = h5py.SoftLink("/far/positions")
    message, _ = _refusal(path)
    assert "external link" in message and "/far" in message


def test_a_soft_link_inside_the_file_is_followed(tmp_path):
    beads = _beads()

    def fill(h5):
        h5.create_dataset("start/beads", data=beads)
        h5["positions"] = h5py.SoftLink("/start/beads")

    config = with_initial(_config(_h5(tmp_path / "soft.h5", fill))).validate()
    assert np.array_equal(config.initial_positions, beads)


def test_a_virtual_dataset_is_refused(tmp_path):
    beads = _beads()
    source = _h5(tmp_path / "source.h5", lambda h5: h5.create_dataset("beads", data=beads))
    layout = h5py.VirtualLayout(shape=beads.shape, dtype="f8")
    layout[:] = h5py.VirtualSource(str(source), "beads", shape=beads.shape)
    path = _h5(tmp_path / "virtual.h5", lambda h5: h5.create_virtual_dataset("positions",
                                                                               layout))
    message, _ = _refusal(path)
    assert "virtual dataset" in message


def test_external_raw_storage_is_refused(tmp_path):
    beads = _beads()
    raw = tmp_path / "raw.bin"
    raw.write_bytes(beads.tobytes())
    path = _h5(tmp_path / "external.h5", lambda h5: h5.create_dataset(
        "positions", shape=beads.shape, dtype="f8", external=[(str(raw), 0, beads.nbytes)]))
    message, _ = _refusal(path)
    assert "external raw storage" in message and "raw.bin" in message


def test_a_directory_is_a_directory(tmp_path):
    (tmp_path / "start.npy").mkdir()
    message, _ = _refusal(tmp_path / "start.npy")
    assert "is a directory" in message and "no such file" not in message


def test_a_fifo_is_named_and_never_opened(tmp_path):
    path = tmp_path / "start.npy"
    os.mkfifo(path)
    previous = signal.signal(signal.SIGALRM, lambda *_: pytest.fail("opened the FIFO"))
    signal.alarm(5)
    try:
        message, _ = _refusal(path)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert "is not a regular file (a FIFO)" in message


def test_a_link_to_a_device_is_not_a_regular_file(tmp_path):
    path = tmp_path / "start.npy"
    os.symlink("/dev/zero", path)
    message, _ = _refusal(path)
    assert "is not a regular file (a character device)" in message


def test_a_dangling_link_is_no_such_file(tmp_path):
    path = tmp_path / "start.npy"
    os.symlink(tmp_path / "gone.npy", path)
    message, _ = _refusal(path)
    assert "no such file" in message and "symbolic link" in message


def test_the_command_names_a_directory_in_one_line(tmp_path, capsys):
    status = main(["simulate", "--scene", "cloud", "--initial", str(tmp_path), "--N", "8"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(lines) == 1 and "is a directory" in lines[0]


@pytest.mark.parametrize("suffix", [".npy", ".h5"])
def test_the_content_is_part_of_the_identity(tmp_path, suffix):
    path = tmp_path / f"start{suffix}"

    def write(beads):
        if suffix == ".npy":
            np.save(path, beads)
        else:
            _h5(path, lambda h5: h5.create_dataset("positions", data=beads))
        return task_identity(with_initial(_config(path)).validate())

    first = write(_beads(seed=1))
    assert write(_beads(seed=1)) == first  # the same content: the same task
    second = write(_beads(seed=2))  # another file under the same name: another task
    assert second != first


def test_the_file_read_is_the_file_checked(tmp_path):
    """The digest is of the bytes the positions come from (read once, in memory)."""
    import hashlib

    path = tmp_path / "start.npy"
    beads = _beads()
    np.save(path, beads)
    positions, digest = initial.read_initial_file(str(path))
    assert digest == hashlib.sha256(path.read_bytes()).hexdigest()
    assert np.array_equal(positions, beads) and positions.dtype == np.float64


def test_a_run_file_starts_from_its_final_positions(tmp_path):
    """Issue 19 trial: ``--initial run.h5`` (written by simulate, no ``/positions``) starts
    from the run's end, ``/final/positions`` split by ``/parameters/N``, bit for bit."""
    from filsed_mpi.api import simulate
    from filsed_mpi.store.runfile import read_final_positions

    beads = _beads(filaments=3)
    np.save(tmp_path / "start.npy", beads)
    run = simulate(scene="cloud", initial=str(tmp_path / "start.npy"), N=N, B=100.0,
                   t_end=0.004, dt=0.002, output_interval=0.002)
    path = run.write(str(tmp_path / "run.h5"))
    final = read_final_positions(path)
    assert not np.array_equal(final, beads.reshape(-1, 3))  # it moved
    positions, digest = initial.read_initial_file(path)
    np.testing.assert_array_equal(positions, final.reshape(3, N, 3))
    config = with_initial(_config(path)).validate()
    np.testing.assert_array_equal(config.initial_positions, final.reshape(3, N, 3))
    with pytest.raises(ConfigError) as error:  # the run's N, said as for any file
        with_initial(SimulationConfig(scene="cloud", initial=str(path), N=10)).validate()
    assert "N = 8" in str(error.value)


@pytest.mark.parametrize("fill, words", [
    (lambda h5: h5.create_dataset("final/velocities", data=np.zeros((16, 3))),
     "no dataset '/positions' (positions (M, N, 3) in L) nor '/final/positions'"),
    (lambda h5: h5.create_dataset("final/positions", data=np.zeros((16, 3))),
     "no '/parameters/N'"),
    (lambda h5: (h5.create_dataset("final/positions", data=np.zeros((15, 3))),
                 h5.create_dataset("parameters/N", data=8)), "not a whole number"),
    (lambda h5: (h5.create_dataset("final/positions", data=np.zeros((16, 3))),
                 h5.create_dataset("parameters/N", data=8.0)), "scalar integer"),
    (lambda h5: (h5.create_dataset("final/positions", data=np.zeros((16, 3))),
                 h5.create_dataset("parameters/N", data=2)), "must be in [3,"),
    (lambda h5: (h5.create_dataset("final/positions", shape=(10 ** 9 * 8, 3), dtype="f8",
                                   chunks=(1000, 3), compression="gzip"),
                 h5.create_dataset("parameters/N", data=8)), "filaments, must be in [1,"),
])
def test_a_file_without_positions_says_which_datasets_a_start_needs(tmp_path, fill, words):
    path = _h5(tmp_path / "not.h5", fill)
    message, peak = _refusal(path)
    assert words in message
    assert peak < 50e6  # a declared 8e9 beads is refused from the shape, nothing read

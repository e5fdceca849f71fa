"""Fast mobility products (model/summation.py, docs/numerics.md "Fast mobility products").

The direct parallel sum against the serial reference ``mobility_times`` and the dense numpy
matrix (all kinds, RPY overlaps included), independent of the thread count; the cell list
against all pairs; FMM3D's kernel normalisations against direct sums; the FMM products against
direct sums at 2000 beads of a cloud; the optional dependency's absence. Budget: <= 45 s.
"""
import sys

import numba
import numpy as np
import pytest

from filsed_mpi.model import summation
from filsed_mpi.model.mobility import (FREE_DRAINING, OSEEN, RPY, mobility_matrix_reference,
                                       mobility_times)
from filsed_mpi.model.summation import (SummationUnavailable, choose_method, direct_product,
                                        fmm_eps, mobility_product, near_pairs)
from filsed_mpi.tools.bench import cloud_beads

GAMMA0 = 5.0
KINDS = (FREE_DRAINING, OSEEN, RPY)
needs_fmm = pytest.mark.skipif(not summation.fmm_available(), reason="fmm3dpy not installed")


def _cloud(M, N=30, radius=1.0, seed=0):
    """A dense cloud (filaments crossing: RPY overlaps between filaments and within chains)."""
    positions, a = cloud_beads(M, N, radius, seed, jitter=0.02)
    forces = np.random.default_rng(seed + 1).normal(size=positions.shape)
    forces[:, 2] -= 1.0  # sedimenting: a mean force along -z
    return positions, forces, a


def _reference(positions, forces, a, kind):
    out = np.empty_like(forces)
    mobility_times(positions, forces, GAMMA0, a, kind, out)
    return out


def _overlapping(positions, a):
    pairs = near_pairs(positions, 2.0 * a)
    return len(pairs)


@pytest.mark.parametrize("kind", KINDS)
def test_direct_sum_equals_the_serial_reference_to_round_off(kind):
    positions, forces, a = _cloud(20)
    assert _overlapping(positions, a) > 100  # the RPY overlap branch is exercised
    reference = _reference(positions, forces, a, kind)
    direct = mobility_product(positions, forces, GAMMA0, a, kind, "direct")
    assert np.max(np.abs(direct - reference)) <= 1e-13 * np.max(np.abs(reference))
    # and the dense matrix written from the formulas, on a small piece
    few = slice(0, 90)
    dense = mobility_matrix_reference(positions[few], GAMMA0, a, kind) @ forces[few].ravel()
    small = mobility_product(positions[few], forces[few], GAMMA0, a, kind, "direct")
    assert np.max(np.abs(small.ravel() - dense)) <= 1e-13 * np.max(np.abs(dense))


def test_direct_sum_does_not_depend_on_the_thread_count():
    positions, forces, a = _cloud(10)
    before = numba.get_num_threads()
    results = []
    try:
        for threads in sorted({1, numba.config.NUMBA_NUM_THREADS}):
            numba.set_num_threads(threads)
            out = np.empty_like(forces)
            direct_product(positions, forces, GAMMA0, a, RPY, out)
            results.append(out)
    finally:
        numba.set_num_threads(before)
    # each bead's sum runs in one thread in the same order: bitwise equal
    assert all(np.array_equal(results[0], r) for r in results)


_CACHE_PROBE = """
import hashlib
import numpy as np
from filsed_mpi.model.mobility import OSEEN, RPY
from filsed_mpi.model.summation import direct_product
from filsed_mpi.tools.bench import cloud_beads
positions, a = cloud_beads(10, 30, 1.0, 0, jitter=0.02)
forces = np.random.default_rng(1).normal(size=positions.shape)
r = np.linalg.norm(positions[:, None] - positions[None], axis=-1)
print('OVERLAPS', (np.sum(r < 2.0 * a) - len(r)) // 2)
for kind in (RPY, OSEEN):
    out = np.empty_like(forces)
    direct_product(positions, forces, 5.0, float(a), kind, out)
    print('HASH', kind, hashlib.sha256(out.tobytes()).hexdigest())
print('CACHE', sum(direct_product.stats.cache_hits.values()),
      sum(direct_product.stats.cache_misses.values()))
"""


def test_direct_sum_is_bitwise_the_same_compiled_here_or_loaded_from_the_cache(tmp_path):
    """A process that compiles ``direct_product`` (empty numba cache) and one that loads it
    from the cache give the same bits, RPY overlaps included: a restart resumes bitwise on a
    node with another cache state. (Numba optimises the parfor body twice, once in its own
    library, which the compiling process runs, and again inside the caller's module, which is
    what the cache stores; fastmath code whose second optimisation folds further differed.)"""
    import os
    import subprocess

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=root, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    runs = []
    for _ in ("cold", "warm"):
        result = subprocess.run([sys.executable, "-c", _CACHE_PROBE], capture_output=True,
                                text=True, timeout=300, env=env)
        assert result.returncode == 0, result.stderr
        runs.append({" ".join(words[:-1]) if words[0] == "HASH" else words[0]:
                     words[-1] if words[0] == "HASH" else words[1:]
                     for words in map(str.split, result.stdout.splitlines())})
    cold, warm = runs
    assert int(cold["OVERLAPS"][0]) > 100  # the RPY overlap branch is exercised
    # (cache hits, misses): the first process compiled, the second loaded
    assert cold["CACHE"] == ["0", "1"] and warm["CACHE"] == ["1", "0"]
    for kind in (RPY, OSEEN):
        assert cold[f"HASH {kind}"] == warm[f"HASH {kind}"], kind


def test_cell_list_finds_exactly_the_pairs_closer_than_the_cutoff():
    rng = np.random.default_rng(3)
    positions = rng.uniform(-1.0, 1.0, size=(700, 3))
    positions[::7] *= 1e-3  # a dense clump beside a sparse gas
    cutoff = 0.13
    d = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=-1)
    i, j = np.nonzero(np.triu(d < cutoff, k=1))
    expected = np.stack([i, j], axis=1)  # row-major: sorted by i then j
    found = near_pairs(positions, cutoff)
    assert len(expected) > 1000
    assert np.array_equal(found, expected)
    assert near_pairs(positions[:1], cutoff).shape == (0, 2)
    # beads spread over 1e9 cutoffs (wider cells then, no key overflow): the same pairs
    far = positions.copy()
    far[0] = (1e8, -1e8, 1e8)  # bead 0 far away: it had pairs, now none
    expected_far = expected[(expected[:, 0] != 0)]
    assert np.array_equal(near_pairs(far, cutoff), expected_far)


@needs_fmm
def test_fmm3d_kernel_normalisations_against_direct_sums():
    """FMM3D 2.1.0: Stokeslet (1/8 pi)(I/r + r r^T/r^3) f at viscosity 1, and the gradient of
    the Laplace dipole potential (1/4 pi)(I/r^3 - 3 r r^T/r^5) f (docs say 1/r in old versions)."""
    import fmm3dpy

    rng = np.random.default_rng(5)
    x = rng.uniform(size=(40, 3))
    f = rng.normal(size=(40, 3))
    stokes = np.zeros_like(f)
    laplace = np.zeros_like(f)
    for i in range(40):
        for j in range(40):
            if i != j:
                r = x[i] - x[j]
                d = np.linalg.norm(r)
                rr = np.outer(r, r)
                stokes[i] += (np.eye(3) / d + rr / d**3) @ f[j] / (8 * np.pi)
                laplace[i] += (np.eye(3) / d**3 - 3 * rr / d**5) @ f[j] / (4 * np.pi)
    st = fmm3dpy.stfmm3d(eps=1e-12, sources=x.T.copy(), stoklet=f.T.copy(), ifppreg=1)
    lp = fmm3dpy.lfmm3d(eps=1e-12, sources=x.T.copy(), dipvec=f.T.copy(), pg=2)
    st_pot = np.asarray(st.pot).reshape(3, 40).T
    lp_grad = np.asarray(lp.grad).reshape(3, 40).T
    assert np.linalg.norm(st_pot - stokes) <= 1e-10 * np.linalg.norm(stokes)
    assert np.linalg.norm(lp_grad - laplace) <= 1e-10 * np.linalg.norm(laplace)


@needs_fmm
@pytest.mark.parametrize("kind", (OSEEN, RPY))
def test_fmm_product_against_the_direct_sum_at_2000_beads(kind):
    """Relative error of the pair part (the self term F/gamma0 is exact) within the requested
    precision: <= 1e-6 at the default eps, <= 1e-3 at 1e-3; at 1e-12 the decomposition
    (Stokeslet + Laplace doublet + the overlap correction) is exact to round-off."""
    positions, forces, a = _cloud(67, radius=1.5)  # 2010 beads
    assert kind == OSEEN or _overlapping(positions, a) > 500
    direct = mobility_product(positions, forces, GAMMA0, a, kind, "direct")
    pair_part = np.linalg.norm(direct - forces / GAMMA0)
    for eps in (summation.DEFAULT_EPS, 1e-3, 1e-12):
        fmm = mobility_product(positions, forces, GAMMA0, a, kind, "fmm", eps=eps)
        error = np.linalg.norm(fmm - direct) / pair_part
        assert error <= max(eps, 1e-11), (eps, error)


def test_fmm_without_fmm3dpy_is_a_one_line_error_and_auto_falls_back(monkeypatch):
    monkeypatch.setitem(sys.modules, "fmm3dpy", None)  # import fmm3dpy now raises ImportError
    positions, forces, a = _cloud(2)
    with pytest.raises(SummationUnavailable) as error:
        mobility_product(positions, forces, GAMMA0, a, OSEEN, "fmm")
    assert "\n" not in str(error.value) and "fmm3dpy" in str(error.value)
    assert not summation.fmm_available()
    monkeypatch.setitem(summation.CROSSOVER_BEADS, OSEEN, {1e-3: 10, 1e-6: 10})  # "auto": FMM
    assert choose_method(len(positions), OSEEN) == "direct"
    auto = mobility_product(positions, forces, GAMMA0, a, OSEEN, "auto")
    assert np.array_equal(auto, mobility_product(positions, forces, GAMMA0, a, OSEEN))
    with pytest.raises(ValueError, match="direct, fmm, auto"):
        mobility_product(positions, forces, GAMMA0, a, OSEEN, "fast")


def test_auto_switches_at_the_crossover_and_eps_follows_the_krylov_tolerance():
    for kind in (OSEEN, RPY):
        table = summation.CROSSOVER_BEADS[kind]
        assert summation.crossover(kind, 1e-3) == table[1e-3] == summation.crossover(kind, 0.1)
        assert summation.crossover(kind, 1e-6) == table[1e-6]
        assert table[1e-3] < summation.crossover(kind, 1e-4) < table[1e-6]  # log interpolation
        assert summation.crossover(kind, 1e-9) > table[1e-6]  # a tighter FMM costs more
    threshold = summation.crossover(OSEEN)
    assert choose_method(threshold - 1, OSEEN, fmm=True) == "direct"
    assert choose_method(threshold, OSEEN, fmm=True) == "fmm"
    assert choose_method(threshold, OSEEN, 1e-3, fmm=True) == "fmm"
    assert choose_method(threshold, OSEEN, fmm=False) == "direct"
    assert choose_method(10**7, FREE_DRAINING, fmm=True) == "direct"
    assert fmm_eps(1e-5) == pytest.approx(1e-6)
    assert fmm_eps(1.0) == 1e-3 and fmm_eps(1e-20) == 1e-12


def test_runner_threads_per_rank_serial_and_override():
    import os

    from filsed_mpi.sweep.runner import set_kernel_threads, threads_per_rank

    assert threads_per_rank() == len(os.sched_getaffinity(0))
    assert threads_per_rank(None, 3) == 3
    before = numba.get_num_threads()
    try:
        assert set_kernel_threads(10**6) == numba.config.NUMBA_NUM_THREADS
        assert set_kernel_threads(1) == 1 == numba.get_num_threads()
    finally:
        numba.set_num_threads(before)


@pytest.mark.mpi
def test_runner_threads_split_the_cores_that_unbound_ranks_share(tmp_path):
    """Two unbound ranks (``--bind-to none``) see the same cores and split them; bound to
    their own cores (Open MPI's default for 2 ranks) each keeps its own."""
    import os
    import subprocess

    script = tmp_path / "threads.py"
    script.write_text(
        "import os\n"
        "from mpi4py import MPI\n"
        "from filsed_mpi.sweep.runner import threads_per_rank\n"
        "comm = MPI.COMM_WORLD\n"
        "mine = (len(os.sched_getaffinity(0)), threads_per_rank(comm))\n"
        "rows = comm.gather(mine)\n"
        "if comm.Get_rank() == 0:\n"
        "    print('\\n'.join(f'RESULT {c} {t}' for c, t in rows), flush=True)\n")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for binding in ("none", "core") if len(os.sched_getaffinity(0)) >= 2 else ("none",):
        result = subprocess.run(["mpirun", "--bind-to", binding, "-n", "2", sys.executable,
                                 str(script)], capture_output=True, text=True, timeout=120,
                                env=dict(os.environ, PYTHONPATH=root))
        assert result.returncode == 0, result.stderr
        rows = [line.split()[1:] for line in result.stdout.splitlines()
                if line.startswith("RESULT")]
        assert len(rows) == 2
        for cores, threads in rows:
            expected = max(1, int(cores) // 2) if binding == "none" else int(cores)
            assert int(threads) == expected, (binding, rows)

"""Issue 19, first slice: the RPY mobility in a triply periodic box (model/ewald.py,
model/hydrodynamics.PeriodicBox, filsed_mpi.mobility_product). Validation (a)-(d) of the issue:
Hasimoto's single bead, the spectral-Ewald product against a plain Beenakker sum (overlaps,
non-cubic boxes, two tolerances, independence of xi), the large-box limit, SPD."""
import numpy as np
import pytest

import filsed_mpi
from filsed_mpi.model import ewald
from filsed_mpi.model.hydrodynamics import FreeSpace, PeriodicBox
from filsed_mpi.model.mobility import OSEEN, RPY, mobility_matrix_reference

needs_finufft = pytest.mark.skipif(
    not ewald.finufft_available(),
    reason="finufft not installed (pip install 'filsed_mpi[periodic]')")

GAMMA0 = 1.0


def hasimoto(a_over_l):
    x = a_over_l
    return 1 - 2.837297 * x + (4 * np.pi / 3) * x ** 3 - 27.4 * x ** 6


def beads(n, box, a, seed, overlaps=20):
    """``n`` random beads in ``box``, the last ``overlaps`` each placed within ``2a`` of
    another (so pairs with ``r < 2a`` are present), one exactly at 0.3 a."""
    rng = np.random.default_rng(seed)
    box = np.asarray(box, dtype=float)
    x = rng.random((n, 3)) * box
    for m in range(overlaps):
        d = rng.standard_normal(3)
        x[n - 1 - m] = x[m] + (0.3 + 1.6 * rng.random()) * a * d / np.linalg.norm(d)
    return x


def relative(u, v):
    return np.linalg.norm(u - v) / np.linalg.norm(v)


def params_with(n, box, tol, neighbours):
    return ewald.ewald_parameters(n, box, tol, neighbours=neighbours)


# (a) Hasimoto ------------------------------------------------------------------------------

def test_hasimoto_dense_sum():
    a = 1 / 32
    for xi in (None, 3.0, 6.0):
        M = ewald.periodic_matrix(np.zeros((1, 3)), (1.0, 1.0, 1.0), GAMMA0, a, xi)
        assert np.allclose(np.diag(M), M[0, 0], rtol=0, atol=1e-13)
        assert abs(M[0, 0] - hasimoto(a)) < 1e-6  # measured 1.05e-8 (the series' own error)


@needs_finufft
def test_hasimoto_product():
    a = 1 / 32
    v = ewald.periodic_product(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), (1.0,) * 3,
                               GAMMA0, a, 1e-8)
    assert abs(v[0, 2] - hasimoto(a)) < 1e-6
    assert np.abs(v[0, :2]).max() < 1e-12


# (b) product against the plain Beenakker sum ------------------------------------------------

def test_dense_sum_is_independent_of_xi():
    box = (1.0, 1.5, 2.0)
    x = beads(40, box, 0.05, seed=3)
    M1 = ewald.periodic_matrix(x, box, GAMMA0, 0.05, xi=2.0)
    M2 = ewald.periodic_matrix(x, box, GAMMA0, 0.05, xi=3.5)
    assert np.abs(M1 - M2).max() < 1e-10


@needs_finufft
@pytest.mark.parametrize("box", [(1.0, 1.0, 1.0), (1.0, 1.5, 2.0)])
@pytest.mark.parametrize("tol", [1e-4, 1e-6])
def test_product_against_the_dense_sum(box, tol):
    a = 0.03
    x = beads(200, box, a, seed=7)
    F = np.random.default_rng(8).standard_normal(x.shape)
    reference = (ewald.periodic_matrix(x, box, GAMMA0, a) @ F.ravel()).reshape(-1, 3)
    assert relative(ewald.periodic_product(x, F, box, GAMMA0, a, tol), reference) < tol
    # another xi (a smaller real-space cut-off): still within tol
    other = params_with(len(x), box, tol, neighbours=20)
    assert other["xi"] > 1.15 * ewald.ewald_parameters(len(x), box, tol)["xi"]
    assert relative(ewald.periodic_product(x, F, box, GAMMA0, a, tol, params=other),
                    reference) < tol


def test_product_at_high_precision():
    # eps = tol/10 = 1e-10, where finufft needs its classic fine grid; the rule still holds
    # the tolerance
    box, a, tol = (1.0, 1.5, 2.0), 0.03, 1e-9
    x = beads(200, box, a, seed=7)
    F = np.random.default_rng(8).standard_normal(x.shape)
    reference = (ewald.periodic_matrix(x, box, GAMMA0, a) @ F.ravel()).reshape(-1, 3)
    assert relative(ewald.periodic_product(x, F, box, GAMMA0, a, tol), reference) < tol


@pytest.mark.parametrize("rc", [0.25, 0.42, 0.45])  # cell list (twice), all pairs
def test_near_field_cell_list_against_all_images(rc):
    box, a, xi = np.array([1.0, 1.1, 1.3]), 0.03, 9.0
    x = beads(300, box, a, seed=13) + np.array([0.0, -3.3, 11.0])  # unwrapped
    F = np.random.default_rng(14).standard_normal(x.shape)
    near = np.empty_like(F)
    ewald.real_space_product(x, F, box, GAMMA0, a, xi, rc, near)
    dense = np.zeros((900, 900))
    ewald._dense_real(np.mod(x, box), box, GAMMA0, a, xi, rc, np.ones(3, dtype=np.int64), dense)
    assert np.allclose(near, (dense @ F.ravel()).reshape(-1, 3), rtol=0, atol=1e-12)


@needs_finufft
def test_a_loose_rule_fails_the_check():
    """The check can fail: half the modes the rule asks for misses tol."""
    box, a, tol = (1.0, 1.5, 2.0), 0.03, 1e-6
    x = beads(200, box, a, seed=7)
    F = np.random.default_rng(8).standard_normal(x.shape)
    reference = (ewald.periodic_matrix(x, box, GAMMA0, a) @ F.ravel()).reshape(-1, 3)
    p = dict(ewald.ewald_parameters(len(x), box, tol))
    p["modes"] = tuple(max(4, m // 2 // 2 * 2) for m in p["modes"])
    p["k_max"] = None
    assert relative(ewald.periodic_product(x, F, box, GAMMA0, a, tol, params=p),
                    reference) > tol


# (c) the large-box limit --------------------------------------------------------------------

def test_large_box_tends_to_free_space():
    """A fixed cluster in cubic boxes of side l: the periodic minus free-space velocities are
    the Hasimoto-type shift ``-2.837297 sum(F) / (6 pi eta l)`` (O(a/l) per unit force) plus a
    rest; the raw difference falls like 1/l, the rest much faster."""
    a = 0.05
    x = beads(12, (0.5, 0.5, 0.5), a, seed=11, overlaps=3)
    F = np.random.default_rng(12).standard_normal(x.shape)
    F[:, 2] += 1.0  # a net force: the O(1/l) term is present
    free = (mobility_matrix_reference(x, GAMMA0, a, RPY) @ F.ravel()).reshape(-1, 3)
    raw, rest = [], []
    sides = (4.0, 8.0, 16.0)
    for l in sides:
        M = ewald.periodic_matrix(x, (l, l, l), GAMMA0, a)
        u = (M @ F.ravel()).reshape(-1, 3)
        shift = -2.837297 * a / l / GAMMA0 * F.sum(axis=0)  # 1/(6 pi eta l) = a/(gamma0 l)
        raw.append(np.abs(u - free).max())
        rest.append(np.abs(u - free - shift).max())
    raw, rest = np.array(raw), np.array(rest)
    assert np.allclose(raw[1:] / raw[:-1], 0.5, rtol=0.02)  # like 1/l
    assert np.all(rest < 0.02 * raw)
    assert np.all(rest[1:] / rest[:-1] < 0.2)                # faster than 1/l (about 1/l^3)


# (d) SPD ------------------------------------------------------------------------------------

@pytest.mark.parametrize("box", [(1.0, 1.0, 1.0), (0.8, 1.0, 1.3)])
def test_dense_matrix_is_spd_on_dense_packings(box):
    a = 0.08
    x = beads(120, box, a, seed=5, overlaps=60)  # volume fraction ~0.25, half the beads overlap
    M = ewald.periodic_matrix(x, box, GAMMA0, a)
    assert np.abs(M - M.T).max() < 1e-12
    assert np.linalg.eigvalsh(M).min() > 0  # measured 0.053 in both boxes (times 1/gamma0)
    np.linalg.cholesky(M)


def test_dense_matrix_is_periodic_in_the_positions():
    """Unwrapped positions (a bead many boxes away) give the same matrix."""
    box, a = (1.0, 1.5, 2.0), 0.05
    x = beads(20, box, a, seed=9)
    shifted = x + np.array(box) * np.random.default_rng(1).integers(-7, 8, size=x.shape)
    assert np.abs(ewald.periodic_matrix(shifted, box, GAMMA0, a)
                  - ewald.periodic_matrix(x, box, GAMMA0, a)).max() < 1e-12


# PeriodicBox, the public product, the geometry ----------------------------------------------

@needs_finufft
def test_periodic_box_verbs():
    box, a = (1.0, 1.2, 0.9), 0.04
    fluid = PeriodicBox(GAMMA0, a, box, tol=1e-6)
    x = beads(60, box, a, seed=2)
    F = np.random.default_rng(3).standard_normal(x.shape)
    M = fluid.matrix(x)
    assert relative(fluid.product(x, F), (M @ F.ravel()).reshape(-1, 3)) < 1e-6
    assert relative(fluid.apply(x)(F), (M @ F.ravel()).reshape(-1, 3)) < 1e-6
    # the preconditioner's blocks: the diagonal blocks of M to their stated accuracy, and the
    # same sum (converging to M's blocks as their truncation tightens)
    blocks = fluid.self_blocks(x, 3, 20)
    for f in range(3):
        s = slice(60 * f, 60 * (f + 1))
        scale = np.abs(M[s, s]).max()
        assert np.abs(blocks[f] - M[s, s]).max() < ewald.BLOCK_TOL * scale
        tight = ewald.periodic_self_blocks(x, 3, 20, box, GAMMA0, a, tol=1e-10)[f]
        assert np.abs(tight - M[s, s]).max() < 1e-8 * scale
        assert np.linalg.eigvalsh(blocks[f]).min() > 0
    L = fluid.cholesky(x[:20])
    assert np.allclose(L @ L.T, M[:60, :60], rtol=0, atol=1e-12)
    assert fluid.summed("fmm", 1e-3).tol == 1e-3
    # a shifted copy of the system (whole box lengths) moves the same
    shifted = x + np.array(box) * np.array([1, -2, 3])
    assert relative(fluid.product(shifted, F), fluid.product(x, F)) < 1e-6


def test_minimum_image_displacement():
    fluid = PeriodicBox(GAMMA0, 0.01, (1.0, 2.0, 3.0))
    d = fluid.displacement(np.array([[0.95, 0.1, 2.9]]), np.array([[0.05, 1.9, 0.1]]))
    assert np.allclose(d, [[-0.1, 0.2, -0.2]])
    free = FreeSpace(RPY, GAMMA0, 0.01)
    assert np.allclose(free.displacement([0.95, 0, 0], [0.05, 0, 0]), [0.9, 0, 0])


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="RPY"):
        PeriodicBox(GAMMA0, 0.01, (1, 1, 1), kind=OSEEN)
    with pytest.raises(ValueError, match="RPY"):
        PeriodicBox.named("oseen", GAMMA0, 0.01, (1, 1, 1))
    with pytest.raises(ValueError, match="RPY"):
        PeriodicBox.named("none", GAMMA0, 0.01, (1, 1, 1))
    with pytest.raises(ValueError, match="box"):
        PeriodicBox(GAMMA0, 0.3, (1, 1, 1))
    x, F = np.zeros((2, 3)), np.ones((2, 3))
    x[1] = 0.5
    cases = [(dict(positions=np.zeros((2, 2))), "positions"),
             (dict(forces=np.ones((3, 3))), "forces"),
             (dict(positions=np.full((2, 3), np.nan)), "positions"),
             (dict(a=0.0), "a"), (dict(eta=-1.0), "eta"), (dict(box=(1.0, 1.0)), "box"),
             (dict(box=(1.0, 1.0, 0.1)), "box"), (dict(tol=0.0), "tol")]
    for change, name in cases:
        arguments = dict(positions=x, forces=F, a=0.05, eta=1.0, box=(1.0, 1.0, 1.0))
        arguments.update(change)
        with pytest.raises(ValueError, match=f"^{name} "):
            filsed_mpi.mobility_product(**arguments)


def test_public_product_in_free_space():
    a, eta = 0.05, 2.0
    x = beads(30, (1.0, 1.0, 1.0), a, seed=4)
    F = np.random.default_rng(5).standard_normal(x.shape)
    gamma0 = 6 * np.pi * eta * a
    M = mobility_matrix_reference(x, gamma0, a, RPY)
    u = filsed_mpi.mobility_product(x, F, a=a, eta=eta)
    assert np.allclose(u, (M @ F.ravel()).reshape(-1, 3), rtol=1e-12, atol=0)


@needs_finufft
def test_public_product_in_a_box():
    a, eta, box = 0.05, 2.0, (1.0, 1.5, 2.0)
    x = beads(30, box, a, seed=4)
    F = np.random.default_rng(5).standard_normal(x.shape)
    M = ewald.periodic_matrix(x, box, 6 * np.pi * eta * a, a)
    u = filsed_mpi.mobility_product(x, F, a=a, eta=eta, box=box, tol=1e-6)
    assert relative(u, (M @ F.ravel()).reshape(-1, 3)) < 1e-6


def test_a_missing_finufft_is_one_clear_error(monkeypatch):
    import sys
    monkeypatch.setitem(sys.modules, "finufft", None)  # import finufft -> ImportError
    assert not ewald.finufft_available()
    with pytest.raises(ewald.PeriodicUnavailable, match=r"filsed_mpi\[periodic\]"):
        ewald.periodic_product(np.zeros((1, 3)), np.ones((1, 3)), (1.0,) * 3, GAMMA0, 0.01, 1e-4)
    # the dense sum needs no finufft
    assert ewald.periodic_matrix(np.zeros((1, 3)), (1.0,) * 3, GAMMA0, 0.01).shape == (3, 3)


@pytest.mark.parametrize("kwargs, name", [
    (dict(a="x", eta=1.0), "a"), (dict(a=0.1, eta="1"), "eta"), (dict(a=True, eta=1.0), "a"),
    (dict(a=0.1, eta=1.0, tol="1e-3"), "tol"), (dict(a=0.1, eta=1.0, box="abc"), "box"),
])
def test_mobility_product_refuses_values_of_the_wrong_type_naming_them(kwargs, name):
    import filsed_mpi

    beads = np.arange(15, dtype=float).reshape(5, 3)
    with pytest.raises(ValueError, match=f"^{name} "):
        filsed_mpi.mobility_product(beads, np.ones((5, 3)), **kwargs)
    with pytest.raises(ValueError, match="^positions must be real"):
        filsed_mpi.mobility_product(beads + 0j, np.ones((5, 3)), a=0.1, eta=1.0)

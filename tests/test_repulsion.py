"""The steric repulsion inside the implicit step (``repulsion = "implicit"``) and the Krylov
step's starting guesses.

- the contact stiffness ``C`` is the radial part of the Hessian of ``steric_energy`` (finite
  differences of ``steric_force``), and the dense and sparse forms agree;
- dense and Krylov steps with it agree to the Krylov tolerance;
- BDF2 with it converges at second order to the same path as the explicit repulsion;
- a stiff contact that the explicit repulsion cannot step over (``h k / gamma0 >> 1``) relaxes
  monotonically with it;
- a guess costs one mobility product for its residual, and an exact guess nothing more;
- the Krylov residuals' share of the position error is reported with it;
- the config resolves ``repulsion``, ``mobility`` and ``rtol`` of a cloud, and refuses
  ``implicit`` where it does not apply, in one line.
Budget: about 20 s.
"""
import numpy as np
import pytest

from filsed_mpi.model.contacts import (closest_pair, contact_filament_blocks,
                                       contact_stiffness_matrix, contact_stiffness_times,
                                       steric_contacts, steric_energy, steric_force,
                                       steric_magnitude, steric_slope)
from filsed_mpi.model.krylov import krylov_constrained_velocity
from filsed_mpi.simulation.config import DEFAULT_CLOUD_RTOL, ConfigError, SimulationConfig
from filsed_mpi.simulation.integrators import ImplicitIntegrator, build_integrator
from filsed_mpi.simulation.system import FilamentSystem

N = 12


def stacked(system, M=4, spacing=1.9):
    """``M`` parallel filaments of ``N`` beads stacked along the field, ``spacing * a`` apart
    (overlapping by ``(2 - spacing) a``) and staggered along x: many pairs in contact."""
    b, a = system.b, system.a
    r = np.zeros((M, N, 3))
    for f in range(M):
        r[f, :, 0] = (np.arange(N) - 0.5 * (N - 1)) * b + 0.3 * b * f
        r[f, :, 2] = f * spacing * a
    return r.reshape(-1, 3)


def crossing(system, gap):
    """Two filaments crossing at right angles, their middle beads ``gap`` apart along z."""
    b = system.b
    s = (np.arange(N) - 0.5 * (N - 1)) * b
    first = np.stack([s, np.zeros(N), np.zeros(N)], axis=1)
    second = np.stack([np.zeros(N), s, np.full(N, gap)], axis=1)
    # N even: the beads nearest the crossing are 0.5 b off the axes; shift them onto it
    first[:, 0] += 0.5 * b
    second[:, 1] += 0.5 * b
    return np.concatenate([first, second])


def _system(M, strength=100.0, mobility="rpy", no_field=False):
    system = FilamentSystem(n_fil=M, N=N, B=100.0, mobility=mobility, no_field=no_field)
    k = strength * system.total_force / N / system.a
    import dataclasses
    return dataclasses.replace(system, steric_stiffness=k, _cache={})


@pytest.mark.parametrize("ramp", [0.0, 0.002, 0.5])  # in a: hard onset, shallow, deep ramp
def test_contact_stiffness_is_the_radial_hessian(ramp):
    system = _system(4)
    r = stacked(system)
    k, ramp = system.steric_stiffness, ramp * system.a
    first, second, normals, ks = steric_contacts(r, 4, N, system.a, None, k, ramp)
    assert first.size > 10
    overlap = 2 * system.a - np.linalg.norm(r[first] - r[second], axis=1)
    assert np.allclose(ks, k * np.minimum(overlap / ramp, 1.0) if ramp else k, rtol=1e-12)
    # the pairs overlap by about 0.0075 a: beyond the shallow ramp, inside the deep one
    if ramp == 0.002 * system.a:
        assert (overlap > ramp).all()
    if ramp == 0.5 * system.a:
        assert (overlap < ramp).all() and (ks < k).all()
    C = contact_stiffness_matrix(first, second, normals, ks, r.shape[0])
    rng = np.random.default_rng(1)
    u = rng.standard_normal(r.size)
    assert np.allclose(C @ u, contact_stiffness_times(first, second, normals, ks, u),
                       rtol=1e-13, atol=1e-9)
    assert np.allclose(C, C.T) and np.linalg.eigvalsh(C).min() > -1e-9 * k
    # the force's derivative along the line of centres of each pair is -C there
    eps = 1e-7 * system.a
    for p in range(0, first.size, 5):
        i, j, n = first[p], second[p], normals[p]
        shifted = r.copy()
        shifted[i] += eps * n
        df = (steric_force(shifted, 4, N, system.a, k, np.zeros_like(r), ramp)
              - steric_force(r, 4, N, system.a, k, np.zeros_like(r), ramp)).reshape(-1) / eps
        column = C[:, 3 * i:3 * i + 3] @ n
        assert np.allclose(df, -column, rtol=1e-5, atol=1e-5 * k)
    # the force is minus the gradient of the energy (central differences)
    for p in range(0, first.size, 7):
        i = first[p]
        for c in range(3):
            plus, minus = r.copy(), r.copy()
            plus[i, c] += eps
            minus[i, c] -= eps
            dU = (steric_energy(plus, 4, N, system.a, k, ramp)
                  - steric_energy(minus, 4, N, system.a, k, ramp)) / (2 * eps)
            force = steric_force(r, 4, N, system.a, k, np.zeros_like(r), ramp)[i, c]
            assert dU == pytest.approx(-force, rel=1e-5, abs=1e-6 * k * system.a)
    # the preconditioner's blocks: a pair of two filaments gives each bead k_p n n^T
    filaments, blocks = contact_filament_blocks(first, second, normals, ks, 4, N)
    assert list(filaments) == [f for f in range(4) if f in set(first // N) | set(second // N)]
    diagonal = sum(np.trace(block) for block in blocks)
    assert diagonal == pytest.approx(np.trace(C), rel=1e-12)


def test_onset_ramp_is_c1_and_reduces_to_the_hard_onset():
    k, ramp = 3.0, 0.2
    # C^1: force and stiffness continuous at contact (0) and at the ramp's end
    assert steric_magnitude(1e-12, k, ramp) == pytest.approx(0.0, abs=1e-20)
    assert steric_slope(1e-12, k, ramp) == pytest.approx(0.0, abs=1e-10)
    below, above = ramp * (1 - 1e-12), ramp * (1 + 1e-12)
    assert steric_magnitude(below, k, ramp) == pytest.approx(steric_magnitude(above, k, ramp))
    assert steric_slope(below, k, ramp) == pytest.approx(steric_slope(above, k, ramp))
    # the hard onset is today's spring, bit for bit
    for x in (1e-9, 0.013, 0.7):
        assert steric_magnitude(x, k, 0.0) == k * x and steric_slope(x, k, 0.0) == k


@pytest.mark.parametrize("order", [1, 2])
def test_dense_and_krylov_steps_agree_with_implicit_repulsion(order):
    system = _system(4)
    r = stacked(system)
    dense = ImplicitIntegrator(system, r, order=order, solver="dense", implicit_repulsion=True)
    krylov = ImplicitIntegrator(system, r, order=order, solver="krylov", krylov_tol=1e-12,
                                implicit_repulsion=True)
    explicit = ImplicitIntegrator(system, r, order=order, solver="dense")
    for dt in (1e-3, 1.3e-3, 0.8e-3):
        for integrator in (dense, krylov, explicit):
            integrator.step(dt)
    assert np.abs(krylov.positions - dense.positions).max() <= 1e-10 * system.L
    # and the repulsion really is taken differently from the explicit one
    assert np.abs(explicit.positions - dense.positions).max() > 1e-6 * system.L


def test_bdf2_with_implicit_repulsion_is_second_order_to_the_same_path():
    system = _system(4)
    r = stacked(system)
    T = 0.02

    def run(implicit, steps):
        integrator = ImplicitIntegrator(system, r, order=2, implicit_repulsion=implicit)
        for _ in range(steps):
            integrator.step(T / steps)
        return integrator.absolute_positions

    reference = run(False, 1600)
    errors = [np.abs(run(True, n) - reference).max() for n in (25, 50, 100)]
    assert errors[0] / errors[1] > 3.0 and errors[1] / errors[2] > 3.0  # ~4: second order
    assert errors[2] < 5e-6 * system.L


def test_a_stiff_contact_relaxes_monotonically_only_when_implicit():
    """Two crossing filaments overlap by half a radius, no field: the repulsion pushes them
    apart at the rate ``~ k mobility``. At ``h = 20 gamma0 / k`` the explicit repulsion
    overshoots and oscillates; the implicit one relaxes the overlap without overshoot."""
    system = _system(2, strength=1e4, no_field=True)
    a = system.a
    r = crossing(system, 1.5 * a)
    h = 20 * system.gamma0 / system.steric_stiffness

    def gaps(implicit):
        integrator = ImplicitIntegrator(system, r, order=1, implicit_repulsion=implicit)
        out = []
        for _ in range(12):
            try:
                integrator.step(h)
            except Exception:  # noqa: BLE001 (a blown-up explicit step counts as unstable)
                return np.array(out + [np.nan])
            out.append(closest_pair(integrator.positions, 2, N, 4 * a, True)[0] / a)
        return np.array(out)

    implicit, explicit = gaps(True), gaps(False)
    assert np.all(np.isfinite(implicit))
    assert np.all(np.diff(implicit) >= -1e-9)  # monotone: no overshoot
    assert implicit[-1] > 1.99 and implicit.max() < 2.0 + 1e-6
    # explicit: the overlap is overshot (gap far beyond contact) or the run blows up
    assert not np.all(np.isfinite(explicit)) or np.nanmax(explicit) > 2.5


def test_a_guess_costs_one_product_and_an_exact_one_nothing_more():
    system = _system(4)
    r = stacked(system)
    m = system
    args = (r, r, 1e-3, m.forces_without_bending(r), m.filaments, m.hydrodynamics)
    u, tensions, cold = krylov_constrained_velocity(*args, 1e-10)
    assert cold["products"] == cold["iterations"] + 1  # the right-hand side, then one each
    exact = np.concatenate([u.reshape(-1), tensions])
    _, _, warm = krylov_constrained_velocity(*args, 1e-8, x0=exact)
    assert warm["products"] == 1 and warm["iterations"] == 0
    rough = exact * (1 + 1e-3 * np.random.default_rng(0).standard_normal(exact.size))
    u2, t2, info = krylov_constrained_velocity(*args, 1e-10, x0=rough)
    assert info["products"] == info["iterations"] + 1
    assert np.abs(u2 - u).max() <= 1e-8 * np.abs(u).max()


def test_krylov_guesses_follow_the_solutions_and_change_nothing_beyond_tolerance():
    """Extrapolated guesses: later solves start closer and take fewer products, and the path is
    the cold-started one to the solver tolerance."""
    system = FilamentSystem(n_fil=6, N=N, B=100.0, mobility="rpy")
    rng = np.random.default_rng(5)
    r = np.concatenate([stacked(system, 1) + rng.uniform(-1.5, 1.5, 3) * system.L
                        for _ in range(6)])
    warm = ImplicitIntegrator(system, r, solver="krylov", krylov_tol=1e-8)
    products = []
    for _ in range(8):
        warm.step(2e-3)
        products.append(warm.krylov_info["products"])
    assert max(products[4:]) < products[0]  # measured: 4 4 4 4 3 3 3 3
    cold = ImplicitIntegrator(system, r, solver="krylov", krylov_tol=1e-8)
    for _ in range(8):
        cold.saddle_point.guesses = []
        cold.step(2e-3)
    assert np.abs(warm.positions - cold.positions).max() <= 1e-8 * system.L


def test_cloud_defaults_and_refusals():
    config = SimulationConfig(scene="cloud", filaments=5, radius=3.0)
    assert (config.mobility, config.contact, config.repulsion, config.rtol) == \
        ("rpy", "repel", "implicit", DEFAULT_CLOUD_RTOL)
    system, _, r = config.validate().build()
    assert build_integrator(config, system, r).implicit_repulsion
    # the paper scenes keep what they had (Oseen, explicit repulsion, default rtol)
    paper = SimulationConfig(scene="I", d=0.3, contact="repel")
    assert (paper.mobility, paper.repulsion, paper.rtol) == ("oseen", "explicit", None)
    assert SimulationConfig(scene="cloud", filaments=5, radius=3.0, dt=0.01).rtol is None
    for changes in ({"contact": "stop"}, {"integrator": "explicit", "dt": 1e-7, "t_end": 1e-6},
                    {"kT": 0.01, "dt": 1e-3}, {"repulsion": "sometimes"}):
        values = {"scene": "cloud", "filaments": 5, "radius": 3.0, "repulsion": "implicit"}
        with pytest.raises(ConfigError) as error:
            SimulationConfig(**{**values, **changes}).validate()
        assert error.value.field == "repulsion" and "\n" not in str(error.value)
    noisy = SimulationConfig(scene="cloud", filaments=5, radius=3.0, kT=0.01, dt=1e-3)
    assert noisy.repulsion == "explicit"


def test_the_krylov_residuals_enter_the_position_error():
    """The Krylov path's ``solver_error`` (residual x gain x fastest displacement, summed) is
    part of the reported position error; the dense path has none."""
    from filsed_mpi.simulation.integrators.implicit import KRYLOV_ERROR_GAIN
    from filsed_mpi.simulation.solver import Simulation

    runs = {}
    for solver in ("dense", "krylov"):
        simulation = Simulation(SimulationConfig(scene="cloud", filaments=4, N=8, radius=1.0,
                                                 t_end=0.02, solver=solver))
        assert simulation.run().outcome == "completed"
        runs[solver] = simulation
    assert runs["dense"].integrator.solver_error == 0.0
    krylov = runs["krylov"]
    bound = krylov.integrator.solver_error
    assert 0.0 < bound < KRYLOV_ERROR_GAIN * 1e-5 * 0.02 * 20  # tol 1e-5, <= 20 L/tau_c
    gap = krylov.integrator.absolute_positions - krylov.shadow.integrator.absolute_positions
    richardson = np.sqrt((gap**2).sum(axis=1)).max() / 3.0  # BDF2: 2^2 - 1
    assert krylov.errors()["position_error"][-1] == pytest.approx(richardson + bound,
                                                                  rel=1e-12)
    # the two solvers agree within the Krylov run's own position error
    difference = np.abs(krylov.integrator.absolute_positions
                        - runs["dense"].integrator.absolute_positions).max()
    assert difference <= krylov.errors()["position_error"][-1]

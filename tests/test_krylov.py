"""The matrix-free Krylov step (model/krylov.py) against the dense LU step (model/velocity.py).

(d) of issue 12: at the same state and step the Krylov solution satisfies the dense saddle-point
system to its tolerance (residual computed with the dense matrix, not GMRES's own estimate),
and is within ``|S^-1| tol |M f|`` of the dense solution, for single, I, II, III and a
10-filament random configuration; (a) whole runs of the pair scenes through the Krylov path
agree with the dense path within the runs' own error estimates. Budget: <= 60 s in all.
"""
import dataclasses

import numpy as np
import pytest

from filsed_mpi.model.constraints import constraint_count, constraint_jacobian
from filsed_mpi.model.krylov import (FilamentPreconditioner, filament_blocks,
                                     gmres, krylov_constrained_velocity,
                                     krylov_instantaneous_velocity)
from filsed_mpi.model.velocity import (_force_on_manifold, constrained_velocity,
                                       instantaneous_velocity)
from filsed_mpi.simulation.config import DEFAULT_RTOL, ConfigError, SimulationConfig
from filsed_mpi.simulation.integrators import ImplicitIntegrator, build_integrator
from filsed_mpi.simulation.integrators.implicit import (KRYLOV_CROSSOVER_BEADS,
                                                        KRYLOV_TOLERANCE_FACTOR, choose_solver,
                                                        krylov_tolerance)
from filsed_mpi.simulation.solver import Simulation
from filsed_mpi.simulation.system import FilamentSystem


def random_filaments(M, N, L, box, rng, gap=None):
    """``M`` straight filaments of ``N`` beads, random centres in a cube of side ``box`` and
    random orientations, no two beads of different filaments closer than ``gap`` (default 2b):
    positions ``(M N, 3)``, by rejection."""
    b = L / (N - 1)
    gap = 2.0 * b if gap is None else gap
    s = (np.arange(N) - 0.5 * (N - 1)) * b
    placed = []
    while len(placed) < M:
        direction = rng.standard_normal(3)
        direction /= np.linalg.norm(direction)
        beads = rng.uniform(-0.5 * box, 0.5 * box, 3) + s[:, None] * direction
        if all(np.min(np.linalg.norm(beads[:, None] - other[None], axis=2)) > gap
               for other in placed):
            placed.append(beads)
    return np.concatenate(placed)


def _scene(scene, **changes):
    d = None if scene == "single" else {"I": 0.3, "II": 0.5, "III": 0.5}[scene]
    config = SimulationConfig(scene=scene, d=d, B=100.0, **changes).validate()
    system, _, positions = config.build()
    return system, positions


def _many(M=10, kind="oseen"):
    rng = np.random.default_rng(12)
    system = FilamentSystem(n_fil=M, N=30, B=100.0, mobility=kind)
    return system, random_filaments(M, 30, 1.0, 2.0, rng)


def _dense_saddle(system, r_star, h):
    """The dense matrix of ``constrained_velocity`` built from numpy algebra."""
    n3 = 3 * system.n_beads
    M = system.hydrodynamics.matrix(r_star)
    G = constraint_jacobian(r_star, system.n_fil, system.N, system.pin_separation)
    K = np.kron(np.eye(system.n_fil), np.kron(system.stiffness, np.eye(3)))
    nc = G.shape[0]
    S = np.zeros((n3 + nc, n3 + nc))
    S[:n3, :n3] = np.eye(n3) + h * M @ K
    S[:n3, n3:] = -M @ G.T
    S[n3:, :n3] = G
    return S, M


def _states():
    """(name, system, r_star, psi, h): a BDF2-like step from a displaced state."""
    rng = np.random.default_rng(3)
    cases = []
    for name in ("single", "I", "II", "III", "III-pinned", "I-rpy-repel", "many"):
        if name == "many":
            system, r = _many()
        elif name == "III-pinned":
            system, r = _scene("III", pin_separation=True)
        elif name == "I-rpy-repel":
            system, r = _scene("I", mobility="rpy", contact="repel")
        else:
            system, r = _scene(name)
        psi = r + 1e-3 * rng.standard_normal(r.shape)
        r_star = r + 1e-3 * rng.standard_normal(r.shape)
        cases.append((name, system, r_star, psi, 0.02))
    return cases


CASES = _states()


@pytest.mark.parametrize("name,system,r_star,psi,h", CASES, ids=[c[0] for c in CASES])
def test_krylov_step_matches_dense_step(name, system, r_star, psi, h):
    m = system
    bending_scale = m.kappa / m.b**3
    external = np.array(m.forces_without_bending(r_star))
    tol = krylov_tolerance(1e-4)
    u_d, lam_d = constrained_velocity(r_star, psi, h, bending_scale, external, m.n_fil, m.N,
                                      m.hydrodynamics.matrix(r_star), m.pin_separation)
    u_k, lam_k, info = krylov_constrained_velocity(r_star, psi, h, external, m.filaments,
                                                   m.hydrodynamics, tol)
    S, M = _dense_saddle(m, r_star, h)
    force = _force_on_manifold(psi, bending_scale, external, m.n_fil, m.N)
    rhs = np.concatenate((M @ force, np.zeros(S.shape[0] - 3 * m.n_beads)))
    x_k = np.concatenate((u_k.ravel(), lam_k))
    x_d = np.concatenate((u_d.ravel(), lam_d))
    # the residual GMRES promises, measured with the dense matrix
    residual = np.linalg.norm(S @ x_k - rhs) / np.linalg.norm(rhs)
    assert residual <= tol, (name, residual, info)
    # and the error it implies: |x_k - x_d| <= |S^-1|_2 |residual|
    inverse_norm = 1.0 / np.linalg.svd(S, compute_uv=False)[-1]
    bound = inverse_norm * residual * np.linalg.norm(rhs)
    assert np.linalg.norm(x_k - x_d) <= bound * (1 + 1e-6) + 1e-12 * np.linalg.norm(x_d)
    # each iteration is one mobility product; the right-hand side is the only other one
    # (no restart at these sizes)
    assert info["products"] == info["iterations"] + 1


@pytest.mark.parametrize("name,system,r_star,psi,h",
                         [c for c in CASES if c[0] in ("III", "III-pinned", "many")],
                         ids=["III", "III-pinned", "many"])
def test_krylov_converges_to_round_off(name, system, r_star, psi, h):
    """At a tolerance near round-off the two solvers agree near round-off (the iteration
    converges, it does not stall at the preconditioner's accuracy)."""
    m = system
    bending_scale = m.kappa / m.b**3
    external = np.array(m.forces_without_bending(r_star))
    u_d, lam_d = constrained_velocity(r_star, psi, h, bending_scale, external, m.n_fil, m.N,
                                      m.hydrodynamics.matrix(r_star), m.pin_separation)
    u_k, lam_k, info = krylov_constrained_velocity(r_star, psi, h, external, m.filaments,
                                                   m.hydrodynamics, 1e-12)
    assert np.abs(u_k - u_d).max() <= 1e-9 * np.abs(u_d).max(), info
    assert np.abs(lam_k - lam_d).max() <= 1e-9 * np.abs(lam_d).max(), info


def test_instantaneous_velocity_matches_schur_complement():
    system, r = _many()
    m = system
    external = np.array(m.external_forces)
    u_d, lam_d = instantaneous_velocity(r, m.kappa / m.b**3, external, m.n_fil, m.N,
                                        m.hydrodynamics.matrix(r), False)
    u_k, lam_k, _ = krylov_instantaneous_velocity(r, external, m.filaments, m.hydrodynamics,
                                                  1e-12)
    assert np.abs(u_k - u_d).max() <= 1e-9 * np.abs(u_d).max()
    assert np.abs(lam_k - lam_d).max() <= 1e-9 * np.abs(lam_d).max()


def test_preconditioner_is_exact_for_one_filament_and_free_draining():
    """One filament (or no hydrodynamic coupling): the block preconditioner is the whole
    matrix, GMRES converges in one iteration."""
    system, r = _scene("single")
    blocks = filament_blocks(r, 0.02, system.kappa / system.b**3, 1, system.N,
                             system.hydrodynamics.self_blocks(r, 1, system.N))
    S, _ = _dense_saddle(system, r, 0.02)
    assert np.allclose(blocks[0], S, rtol=0, atol=1e-14 * np.abs(S).max())
    many, r = _many(kind="none")
    m = many
    _, _, info = krylov_constrained_velocity(r, r, 0.02, np.array(m.external_forces),
                                             m.filaments, m.hydrodynamics, 1e-12)
    assert info["iterations"] == 1


def test_gmres_solves_a_nonsymmetric_system():
    """Restarts included: a random well-conditioned non-symmetric system, restart 5."""
    rng = np.random.default_rng(0)
    A = np.eye(60) * 4 + rng.standard_normal((60, 60)) / np.sqrt(60)
    b = rng.standard_normal(60)
    d = np.diag(A).copy()
    x, iterations, residual = gmres(lambda v: A @ v, b, lambda v: v / d, 1e-12, restart=5)
    assert np.linalg.norm(A @ x - b) <= 1e-12 * np.linalg.norm(b)
    assert iterations > 5  # it did restart
    with pytest.raises(np.linalg.LinAlgError):
        gmres(lambda v: A @ v, b, lambda v: v, 1e-14, restart=2, max_iterations=4)


@pytest.mark.parametrize("order", [1, 2])
def test_integrator_steps_agree(order):
    """Three steps of the implicit integrator, both solvers, 10 filaments, same dt."""
    system, r = _many()
    dense = ImplicitIntegrator(system, r, order=order, solver="dense")
    krylov = ImplicitIntegrator(system, r, order=order, solver="krylov", krylov_tol=1e-12)
    for dt in (0.01, 0.013, 0.008):
        dense.step(dt)
        krylov.step(dt)
    assert np.abs(krylov.positions - dense.positions).max() <= 1e-10 * system.L
    assert np.abs(krylov.velocities() - dense.velocities()).max() \
        <= 1e-9 * np.abs(dense.velocities()).max()
    assert "Krylov" in krylov.diagnose()  # forms no n x n matrix


def test_krylov_integrator_continues_bit_for_bit_from_its_state():
    """No hidden solver state: a restored integrator takes the same step, to the bit."""
    system, r = _many()
    first = ImplicitIntegrator(system, r, solver="krylov", krylov_tol=1e-6)
    first.step(0.01)
    first.step(0.012)
    second = ImplicitIntegrator(system, r, solver="krylov", krylov_tol=1e-6)
    second.load_state(first.state())
    first.step(0.009)
    second.step(0.009)
    assert np.array_equal(first.positions, second.positions)
    assert first.local_error == second.local_error


def test_solver_selection_keeps_todays_scenes_dense():
    assert KRYLOV_CROSSOVER_BEADS > 60
    for scene in ("single", "III"):
        system, r = _scene(scene)
        config = SimulationConfig(scene=scene, d=None if scene == "single" else 0.5)
        assert build_integrator(config, system, r).solver == "dense"
    assert choose_solver("auto", KRYLOV_CROSSOVER_BEADS, 8) == "krylov"
    assert choose_solver("auto", KRYLOV_CROSSOVER_BEADS - 1, 8) == "dense"
    assert choose_solver("auto", 1000, 1) == "dense"
    assert choose_solver("auto", 2 * 1000, 2) == "dense"  # pairs of any N: as before
    assert choose_solver("krylov", 30, 1) == "krylov"
    assert choose_solver("dense", 10**5, 1000) == "dense"
    assert krylov_tolerance(1e-4) == pytest.approx(1e-6)
    with pytest.raises(ConfigError) as error:
        SimulationConfig(solver="lu").validate()
    assert error.value.field == "solver"
    with pytest.raises(ConfigError) as error:
        SimulationConfig(solver="krylov", integrator="explicit", dt=1e-7, t_end=1e-6).validate()
    assert error.value.field == "solver"


@pytest.mark.parametrize("scene,d,B,changes", [
    ("III", 0.5, 1.0, {}), ("II", 0.5, 100.0, {"order": 1}),
    ("I", 0.3, 10.0, {"contact": "repel", "mobility": "rpy"}),
    ("III", 0.5, 10.0, {"pin_separation": True})])
def test_pair_runs_through_krylov_match_dense(scene, d, B, changes):
    """Whole adaptive runs (error estimate on): the solver's error stays inside the run's
    own error estimate, far inside rtol."""
    results = {}
    for solver in ("dense", "krylov"):
        config = SimulationConfig(scene=scene, d=d, B=B, t_end=0.5, solver=solver, **changes)
        simulation = Simulation(config)
        report = simulation.run()
        assert report.outcome == "completed"
        results[solver] = (simulation.final_observables(), simulation.final_errors())
    (dense, errors), (krylov, _) = results["dense"], results["krylov"]
    # the Krylov share of the run's error budget rtol L (A in L, v in L/tau_c = L per run
    # time here): KRYLOV_TOLERANCE_FACTOR rtol, or the run's own error estimate if larger
    share = KRYLOV_TOLERANCE_FACTOR * DEFAULT_RTOL
    for name in ("A", "v"):
        difference = np.abs(np.asarray(krylov[name]) - np.asarray(dense[name]))
        print(scene, changes, name, difference, errors[f"{name}_error"])
        assert np.all(difference <= np.maximum(np.asarray(errors[f"{name}_error"]), share)), \
            (name, difference)


@pytest.mark.parametrize("arguments,option", [
    (["simulate", "--solver", "lu"], "--solver"),
    (["simulate", "--solver", "krylov", "--integrator", "explicit"], "--solver"),
    (["bench", "--mode", "krylov", "--sizes", "61"], "--sizes"),
    (["bench", "--mode", "krylov", "--rtol", "1"], "--rtol")])
def test_bad_solver_options_are_one_line(arguments, option, capsys, tmp_path):
    from filsed_mpi.__main__ import main

    status = main([*arguments, "--out", str(tmp_path / "out")])
    lines = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(lines) == 1 and option in lines[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("h", [0.0, 0.02])
def test_preconditioner_inverts_the_filament_blocks(h):
    """The Schur-complement factorisation applies exactly the inverse of each block."""
    system, r = _many(M=3)
    m = system
    self_blocks = m.hydrodynamics.self_blocks(r, m.n_fil, m.N)
    blocks = filament_blocks(r, h, m.kappa / m.b**3, m.n_fil, m.N, self_blocks)
    preconditioner = FilamentPreconditioner(r, h, m.kappa / m.b**3, m.n_fil, m.N, self_blocks)
    x = np.random.default_rng(1).standard_normal(3 * m.n_beads + m.n_fil * (m.N - 1))
    y = preconditioner.apply(x)
    n3, N = 3 * m.n_beads, m.N

    def block(v, f):
        return np.concatenate((v[3 * N * f:3 * N * (f + 1)],
                               v[n3 + (N - 1) * f:n3 + (N - 1) * (f + 1)]))

    for f in range(m.n_fil):
        z, rhs = block(y, f), block(x, f)
        assert np.allclose(blocks[f] @ z, rhs, rtol=0, atol=1e-9 * np.abs(rhs).max())

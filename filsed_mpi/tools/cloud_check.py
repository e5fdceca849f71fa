"""The drop-like settling speed of a cloud, over seeds (docs/clouds.md, issue 12 item 4(b)).

    python -m filsed_mpi cloud-check --filaments 100 --N 8 --radius 10 --seeds 20

For each seed: the ``cloud`` scene's start (``SimulationConfig(scene="cloud", ...)``), its exact
instantaneous bead velocities (the implicit integrator's ``velocities()``: with ``solver``
``auto`` the matrix-free Krylov solve from 240 beads and 3 filaments, GMRES to ``rtol / 100``
of ``|M f|`` at the default ``rtol = 1e-4``, so 1000 filaments are minutes; the dense Schur
solve below), the mean
filament velocity along the field minus an isolated horizontal filament's, and the same
cloud's sum of point Stokeslets at the filament centres. Prints one line per seed and the
mean and standard error of ``excess / theory``, theory ``0.8 (M - 1) L / (R ln(L/b))``
(``analysis.clouds.drop_velocity``), with the wall time.
"""
import time

import numpy as np

from ..analysis.clouds import drop_velocity
from ..simulation.record import isolated_speed as single_speed
from ..simulation.config import SimulationConfig
from ..simulation.integrators import build_integrator


def point_stokeslet_speed(system, positions, M, N):
    """Mean settling speed (L/tau_c) the other filaments' point Stokeslets ``F_e/(8 pi eta r)
    (I + e e)`` at the filament centres give each filament."""
    centres = positions.reshape(M, N, 3).mean(axis=1)
    total = 0.0
    for i in range(M):  # row by row: no M x M x 3 array
        d = centres[i] - centres
        r = np.sqrt((d**2).sum(axis=1))
        r[i] = np.inf
        total += ((1 + (d[:, 2] / r) ** 2) / r).sum()
    return system.total_force * total / M / (8 * np.pi * system.eta) / system.velocity_unit


def check(M, N, R, seeds, mobility="oseen", B=100.0):
    """Rows ``(seed, excess, point_sum, seconds)``; prints them and the summary."""
    single = single_speed(N, B, mobility)
    theory = drop_velocity(M, R, N)
    rows = []
    for seed in seeds:
        start = time.perf_counter()
        config = SimulationConfig(scene="cloud", filaments=M, radius=R, N=N, B=B,
                                  mobility=mobility, seed=seed).validate()
        system, _, positions = config.build()
        u = build_integrator(config, system, positions).velocities()
        excess = -u[:, 2].mean() / system.velocity_unit - single
        point = point_stokeslet_speed(system, positions, M, N)
        seconds = time.perf_counter() - start
        rows.append((seed, excess, point, seconds))
        print(f"seed {seed}: excess {excess:.5g} L/tau_c, point Stokeslets {point:.5g}, "
              f"excess/theory {excess / theory:.4f}, {seconds:.2f} s", flush=True)
    ratio = np.array([r[1] for r in rows]) / theory
    to_point = np.array([r[1] / r[2] for r in rows])
    stderr = ratio.std(ddof=1) / np.sqrt(len(ratio)) if len(ratio) > 1 else float("nan")
    print(f"M={M} N={N} R={R:g} {mobility}: v_single {single:.5g}, theory {theory:.5g} "
          f"L/tau_c; excess/theory {ratio.mean():.4f} +- {stderr:.4f} "
          f"(standard error, {len(ratio)} seeds); excess/point-sum {to_point.mean():.4f}; "
          f"{sum(r[3] for r in rows):.3g} s")
    return rows

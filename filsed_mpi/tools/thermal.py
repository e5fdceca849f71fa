"""Equilibrium checks of the Brownian dynamics (docs/thermal.md): free chains, no field.

``python -m filsed_mpi thermal --direct N K MOBILITY DT_OVER_TAU_B STEPS [--option metric=0]
[--option hessian=0] [--option drift=0]`` runs the integrator alone (the tables of
docs/thermal.md); ``--bench`` times the Brownian against the deterministic step;
``python -m filsed_mpi thermal [CASE ...]`` runs each case through ``Simulation`` (main
at ``dt``, Richardson shadow at ``2 dt`` on the same Brownian path) and prints, per case, the
consecutive-bond correlation with its statistical error, its time-step bias (shadow - main)
and the bias-corrected value ``main - bias = 2 main - shadow`` against the exact ``coth K - 1/K``
(``K = (N - 1) / (B kT)``), the same for ``<R_ee^2>`` against the exact discrete worm-like
chain, the centre-of-mass diffusion (short- and long-time from the MSD, the configuration
averages of the Kirkwood and the constrained short-time expressions) and the wall time.
"""
import time as wallclock

import numpy as np

from ..simulation.config import SimulationConfig
from ..simulation.solver import Simulation


def bond_correlation(K: float) -> float:
    """``<t_k . t_{k+1}>`` of the free discrete worm-like chain: ``coth K - 1/K``."""
    return 1.0 / np.tanh(K) - 1.0 / K


def end_to_end_squared(K: float, N: int) -> float:
    """``<R^2> / L^2 = (1/n^2) [n + 2 sum_{i<j} c^(j-i)]``, ``n = N - 1`` bonds, in ``L^2``."""
    c, n = bond_correlation(K), N - 1
    pairs = sum((n - k) * c**k for k in range(1, n))
    return (n + 2.0 * pairs) / n**2


def equilibrium_config(N, K, mobility, dt, t_end, B=10.0, seed=0, sampling=None):
    """A free chain without field at ``K = (N - 1) / (B kT)``."""
    return SimulationConfig(scene="single", N=N, B=B, kT=(N - 1) / (B * K), no_field=True,
                            mobility=mobility, order=1, dt=dt, t_end=t_end, contact="ignore",
                            trajectory="none", seed=seed,
                            output_interval=sampling if sampling else 10 * dt)


def run_case(N, K, mobility, dt, t_end, **options) -> dict:
    """One equilibrium run; its summary with the exact values and the wall time."""
    config = equilibrium_config(N, K, mobility, dt, t_end, **options)
    simulation = Simulation(config)
    start = wallclock.perf_counter()
    report = simulation.run()
    summary = simulation.thermal_summary()
    summary.update(outcome=report.outcome, wall_time=wallclock.perf_counter() - start,
                   exact_c=bond_correlation(K), exact_R2=end_to_end_squared(K, N),
                   steps=report.steps, solves=report.solves)
    return summary


def line(label, s) -> str:
    c, ce, cb = s["tangent_correlation"], s["tangent_correlation_error"], s["tangent_correlation_bias"]
    r, re_, rb = s["R_ee2"], s["R_ee2_error"], s["R_ee2_bias"]
    return (f"{label}: c = {c:.4f} +- {ce:.4f} (bias {cb:+.4f}; corrected {c - cb:.4f}) exact "
            f"{s['exact_c']:.4f} [{100 * (c / s['exact_c'] - 1):+.2f}%, corrected "
            f"{100 * ((c - cb) / s['exact_c'] - 1):+.2f}%]; R2 = {r:.4f} +- {re_:.4f} (bias "
            f"{rb:+.4f}) exact {s['exact_R2']:.4f} [{100 * (r / s['exact_R2'] - 1):+.2f}%, "
            f"corrected {100 * ((r - rb) / s['exact_R2'] - 1):+.2f}%]; D_short "
            f"{s['D_short']:.4g} +- {s['D_short_error']:.2g}, D_long {s['D_long']:.4g} +- "
            f"{s['D_long_error']:.2g}, Kirkwood {s['D_kirkwood']:.4g}, constrained "
            f"{s['D_constrained']:.4g} L^2/tau_c; {s['steps']} steps, {s['wall_time']:.1f} s "
            f"({s['outcome']})")


#: Named cases: (N, K, mobility, dt, t_end).
CASES = {"N6-none": (6, 2.0, "none", 2.5e-4, 50.0), "N6-rpy": (6, 2.0, "rpy", 2.5e-4, 50.0),
         "N20-rpy": (20, 5.0, "rpy", 2e-5, 2.0)}


def direct_run(N, K, mobility, dt_over_tau_b, steps, every=5, seed=5, **options) -> str:
    """The integrator alone (no shadow, no observables series): ``steps`` steps of a free chain
    at ``dt = dt_over_tau_b gamma0 b^2 / kT``, the first tenth discarded, bond correlations at
    separation 1 and 2 and ``<R^2>`` every ``every`` steps against exact, blocking errors
    (the table rows of docs/thermal.md; ``options``: ``metric``, ``hessian``, ``drift``)."""
    from ..simulation.integrators import BrownianIntegrator
    from ..simulation.observables import blocked_mean
    system, _, start = equilibrium_config(N, K, mobility, 1e-3, 1.0).build()
    dt = dt_over_tau_b * system.gamma0 * system.b**2 / system.thermal_energy
    integrator = BrownianIntegrator(system, start, rng=np.random.default_rng(seed), **options)
    values = []
    begin = wallclock.perf_counter()
    for i in range(steps):
        integrator.step(dt)
        if i >= steps // 10 and i % every == 0:
            t = np.diff(integrator.positions, axis=0) / system.b
            values.append([np.mean(np.sum(t[:-1] * t[1:], axis=1)),
                           np.mean(np.sum(t[:-2] * t[2:], axis=1)) if N > 3 else np.nan,
                           np.sum(np.sum(t, axis=0) ** 2) / len(t) ** 2])
    wall = wallclock.perf_counter() - begin
    mean, error = blocked_mean(np.array(values))
    c = bond_correlation(K)
    exact = np.array([c, c**2, end_to_end_squared(K, N)])
    parts = [f"{name} {100 * (m / e - 1):+.2f} +- {100 * s / e:.2f} %"
             for name, m, s, e in zip(("c", "c_2", "R2"), mean, error, exact)]
    return (f"N = {N}, K = {K:g}, {mobility}, dt/tau_b = {dt_over_tau_b:g}, {options or ''} "
            f"{steps} steps ({getattr(integrator, 'subdivided_steps', 0)} split), {wall:.1f} s: "
            + ", ".join(parts))


def run_checks(cases=(), direct=None, options=None, bench=False) -> int:
    """What the ``thermal`` command prints: ``direct`` (``(N, K, MOBILITY, DT_OVER_TAU_B,
    STEPS)`` as text) runs ``direct_run`` with ``options`` (``{"metric": bool, ...}``);
    ``bench`` the step costs; else each named case of ``CASES`` (all when none)."""
    if direct is not None:
        N, K, mobility, fraction, steps = direct
        print(direct_run(int(N), float(K), mobility, float(fraction), int(steps),
                         **(options or {})))
        return 0
    if bench:
        for N, dt in ((10, 1e-4), (30, 1e-4), (60, 1e-5)):
            cost = step_cost(N, dt=dt)
            ratio = cost["brownian"] / min(cost["deterministic"], cost["deterministic again"])
            print(f"N = {N} rpy: deterministic BDF1 step {1e6 * cost['deterministic']:.0f} us "
                  f"(again {1e6 * cost['deterministic again']:.0f}), Brownian step "
                  f"{1e6 * cost['brownian']:.0f} us: {ratio:.2f} x", flush=True)
        for row in square_root_cost():
            print(f"{row['beads']} beads (cloud of {row['filaments']} x 16, RPY): dense matrix "
                  f"{1e3 * row['matrix']:.2f} ms, its Cholesky factor and L xi "
                  f"{1e3 * row['cholesky']:.2f} ms; Lanczos root to 1e-3 "
                  f"{1e3 * row['lanczos']:.2f} ms ({row['iterations']:.1f} products of "
                  f"{1e3 * row['product']:.2f} ms)", flush=True)
        return 0
    for name in cases or list(CASES):
        print(line(name, run_case(*CASES[name])), flush=True)
    return 0


def step_cost(N=30, mobility="rpy", repeats=200, dt=1e-4) -> dict:
    """Wall time per step (s) of the Brownian and the deterministic BDF1 step at the same
    ``n``, measured side by side (``python -m filsed_mpi thermal --bench``)."""
    from ..simulation.integrators import BrownianIntegrator, ImplicitIntegrator
    from ..simulation.randomness import generator
    config = SimulationConfig(scene="single", N=N, B=100.0, kT=1e-3, mobility=mobility,
                              order=1, dt=dt, t_end=1.0)
    system, _, start = config.validate().build()
    brownian = BrownianIntegrator(system, start, rng=generator(config, "thermal"))
    deterministic = ImplicitIntegrator(system, start, order=1)
    out = {}
    for name, integrator in (("deterministic", deterministic), ("brownian", brownian),
                             ("deterministic again", deterministic)):
        integrator.step(dt)  # compiled
        begin = wallclock.perf_counter()
        for _ in range(repeats):
            integrator.step(dt)
        out[name] = (wallclock.perf_counter() - begin) / repeats
    return out


def square_root_cost(filaments=(2, 4, 8, 16, 32, 64), N=16, repeats=3, seed=0) -> list:
    """Wall time (s) of the noise's square root on clouds of ``filaments`` x ``N`` beads (RPY,
    radius scaled to the same number density): the dense matrix, its Cholesky factor with
    ``L xi`` (what ``hydrodynamics.sqrt_times`` does), and the Lanczos root to 1e-3 from
    direct products (``model.lanczos``; its iterations and one product). Best of
    ``repeats``. The crossover behind ``integrators.brownian.LANCZOS_CROSSOVER``."""
    from ..model.lanczos import lanczos_sqrt_times
    rows = []
    rng = np.random.default_rng(seed)
    for M in filaments:
        config = SimulationConfig(scene="cloud", filaments=M, N=N, mobility="rpy",
                                  radius=0.5 * M ** (1 / 3), seed=seed).validate()
        system, _, r = config.build()
        h = system.hydrodynamics
        xi = rng.standard_normal(r.size)
        times = {"matrix": [], "cholesky": [], "lanczos": [], "product": []}
        h.product(r, xi.reshape(r.shape))
        for _ in range(repeats):
            begin = wallclock.perf_counter()
            matrix = h.matrix(r)
            times["matrix"].append(wallclock.perf_counter() - begin)
            begin = wallclock.perf_counter()
            np.linalg.cholesky(matrix) @ xi
            times["cholesky"].append(wallclock.perf_counter() - begin)
            begin = wallclock.perf_counter()
            result = lanczos_sqrt_times(h, r, xi)
            times["lanczos"].append(wallclock.perf_counter() - begin)
            begin = wallclock.perf_counter()
            h.product(r, xi.reshape(r.shape))
            times["product"].append(wallclock.perf_counter() - begin)
        rows.append(dict({k: min(v) for k, v in times.items()}, beads=r.shape[0],
                         filaments=M, iterations=result.iterations))
    return rows

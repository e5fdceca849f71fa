"""Performance benchmarks (``make bench``, CLI ``bench``): measured, never asserted in tests.

1. Per-step cost of each integrator against ``N`` (two filaments, scene III), the fitted
   scaling exponent, and the ratio of one step to one Oseen mobility-times-force product on the
   same configuration in the same run (the ``O(n^2)`` floor any hydrodynamic step pays).
2. The headline: scene III, ``d = L``, ``B = 1``, to the first contact or ``20 tau_c`` at the
   default ``rtol``, against the paper's scheme and explicit overdamped stepping, whose costs
   are their per-step cost (measured here, in the same run) times the steps they need.
3. A single filament from straight to its steady shape at ``1e-4`` (``B = 1, 200, 1000``).
4. Numba compile time of a first ``simulate`` call, cold (empty cache) and cached.
5. ``bench --products`` only (``run_products``): seconds per mobility product of
   model/summation.py, direct (1 and all threads) and FMM (eps 1e-3, 1e-6) against the bead
   count, the FMM's error against the direct sum, crossovers, exponents, peak memory.

Timings are best-of-``repeat`` wall times on one core (``OPENBLAS_NUM_THREADS=1``).
"""
import json
import os
import subprocess
import sys
import tempfile
import time as wallclock

import numpy as np

from ..analysis.plots import save_json
from ..model.mobility import OSEEN, mobility_times
from ..simulation.config import SimulationConfig
from ..simulation.solver import Simulation


def _best(function, repeat):
    best = np.inf
    for _ in range(repeat):
        start = wallclock.perf_counter()
        function()
        best = min(best, wallclock.perf_counter() - start)
    return best


def per_step_cost(integrator: str, N: int, steps: int, repeat: int = 3) -> float:
    """Seconds per main step (error estimate off: the scheme alone), scene III, d = 0.5."""
    # the paper's bead mass falls as N^-3, and the inertial step must resolve m/gamma0
    dt = {"implicit": 0.01, "inertial": 1e-6 * min(1.0, (30.0 / N) ** 3),
          "explicit": 1e-8}[integrator]
    config = SimulationConfig(scene="III", B=10.0, d=0.5, N=N, integrator=integrator, dt=dt,
                              t_end=2 * steps * dt, output_interval=2 * steps * dt,
                              error_estimate=False)
    Simulation(config).run()  # compile and warm up

    def run():
        Simulation(config).run()

    return _best(run, repeat) / (2 * steps)


def mobility_product_cost(N: int, repeat: int = 5) -> float:
    config = SimulationConfig(scene="III", B=10.0, d=0.5, N=N)
    system, _, positions = config.validate().build()
    forces = np.array(system.external_forces)
    out = np.empty_like(forces)
    mobility_times(positions, forces, system.gamma0, system.a, OSEEN, out)
    loops = max(1, int(2e6 / (2 * N) ** 2))

    def run():
        for _ in range(loops):
            mobility_times(positions, forces, system.gamma0, system.a, OSEEN, out)

    return _best(run, repeat) / loops


def scaling(Ns=(30, 60, 120, 240), echo=print) -> dict:
    rows = []
    for N in Ns:
        floor = mobility_product_cost(N)
        row = {"N": N, "beads": 2 * N, "oseen_product_s": floor}
        for integrator, steps in (("implicit", 20 if N <= 60 else 4),
                                  ("inertial", 200 if N <= 60 else 20)):
            cost = per_step_cost(integrator, N, steps, repeat=3 if N <= 120 else 1)
            row[f"{integrator}_step_s"] = cost
            row[f"{integrator}_over_product"] = cost / floor
        rows.append(row)
        echo(f"N={N:<4} beads={2 * N:<4} Oseen M.F {floor * 1e6:9.1f} us   implicit step "
             f"{row['implicit_step_s'] * 1e3:9.3f} ms ({row['implicit_over_product']:.0f}x)   "
             f"inertial step {row['inertial_step_s'] * 1e6:9.1f} us "
             f"({row['inertial_over_product']:.0f}x)")
    exponents = {}
    beads = np.log([r["beads"] for r in rows])
    for key in ("oseen_product_s", "implicit_step_s", "inertial_step_s"):
        exponents[key] = float(np.polyfit(beads[-3:], np.log([r[key] for r in rows][-3:]), 1)[0])
    echo("scaling exponents over the largest three N (cost ~ beads^p): "
         + ", ".join(f"{k[:-2]} p = {v:.2f}" for k, v in exponents.items()))
    return {"rows": rows, "exponents": exponents}


def headline(echo=print) -> dict:
    """Scene III, d = L, B = 1 to contact or 20 tau_c, at the default rtol, all schemes."""
    from .convergence import explicit_stability_limit

    config = SimulationConfig(scene="III", B=1.0, d=1.0, t_end=20.0)
    Simulation(config).run()  # compile
    simulation = Simulation(config)
    start = wallclock.perf_counter()
    report = simulation.run()
    ours = wallclock.perf_counter() - start
    errors = simulation.final_errors()
    values = simulation.final_observables()
    t_stop = report.t_final
    inertial_step = per_step_cost("inertial", 30, 500)
    explicit_dt = 0.9 * explicit_stability_limit(simulation)
    explicit_step = per_step_cost("explicit", 30, 50)
    inertial_steps = t_stop / 1e-6
    explicit_steps = t_stop / explicit_dt
    result = {
        "outcome": report.outcome, "t_stop_tau_c": t_stop, "implicit_wall_s": ours,
        "implicit_steps": report.steps, "implicit_solves": report.solves,
        "A": values["A"][0], "A_error": errors["A_error"][0], "v": values["v"][0],
        "v_error": errors["v_error"][0],
        "inertial_step_s": inertial_step, "inertial_steps": inertial_steps,
        "inertial_wall_s": inertial_step * inertial_steps,
        "explicit_dt_tau_c": explicit_dt, "explicit_step_s": explicit_step,
        "explicit_steps": explicit_steps, "explicit_wall_s": explicit_step * explicit_steps,
    }
    result["ratio_inertial"] = result["inertial_wall_s"] / ours
    result["ratio_explicit"] = result["explicit_wall_s"] / ours
    echo(f"headline III d=1 B=1: {report.outcome} at t={t_stop:.4g} tau_c; implicit "
         f"{ours:.3f} s ({report.steps} steps, {report.solves} solves with the error estimate), "
         f"A={values['A'][0]:.5f}+-{errors['A_error'][0]:.1e}, "
         f"v={values['v'][0]:.5f}+-{errors['v_error'][0]:.1e}")
    echo(f"  paper's scheme: {inertial_step * 1e6:.1f} us/step x {inertial_steps:.3g} steps = "
         f"{result['inertial_wall_s']:.4g} s  -> {result['ratio_inertial']:.3g}x")
    echo(f"  explicit overdamped: dt {explicit_dt:.3g} tau_c, {explicit_step * 1e6:.1f} us/step x "
         f"{explicit_steps:.3g} steps = {result['explicit_wall_s']:.4g} s  -> "
         f"{result['ratio_explicit']:.3g}x")
    return result


def single_to_steady(Bs=(1.0, 200.0, 1000.0), echo=print) -> list:
    """Wall time for a single filament to come within 1e-4 of its steady A."""
    rows = []
    for B in Bs:
        long_run = Simulation(SimulationConfig(scene="single", B=B, t_end=60.0, rtol=1e-7,
                                               output_interval=0.05))
        long_run.run()
        a = long_run.series.arrays()
        t, A = a["t"], a["A"][:, 0]
        steady = A[-1]
        outside = np.nonzero(np.abs(A / steady - 1.0) > 1e-4)[0]
        t_steady = float(t[outside[-1] + 1]) if len(outside) else float(t[0])
        config = SimulationConfig(scene="single", B=B, t_end=t_steady)
        Simulation(config).run()
        simulation = Simulation(config)
        start = wallclock.perf_counter()
        simulation.run()
        wall = wallclock.perf_counter() - start
        reached = simulation.series.arrays()["A"][-1, 0]
        row = {"B": B, "t_steady_tau_c": t_steady, "wall_s": wall,
               "steps": simulation.report.steps, "A": float(reached),
               "A_relative_error": float(abs(reached / steady - 1.0)),
               "A_estimated_error": float(simulation.final_errors()["A_error"][0] / steady)}
        rows.append(row)
        echo(f"single B={B:<6g} steady (1e-4) at t={t_steady:.3g} tau_c: {wall:.3f} s, "
             f"{row['steps']} steps, A={reached:.5f} (off steady by {row['A_relative_error']:.1e}, "
             f"estimated error {row['A_estimated_error']:.1e})")
    return rows


def compile_times(echo=print) -> dict:
    """Whole-process wall time of a first ``simulate`` call, cold cache then cached."""
    command = [sys.executable, "-m", "filsed_mpi", "simulate", "--scene", "III", "--d", "0.5",
               "--t-end", "0.02"]
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        times = []
        for _ in range(2):
            start = wallclock.perf_counter()
            subprocess.run(command, env=env, check=True, capture_output=True, timeout=600)
            times.append(wallclock.perf_counter() - start)
    start = wallclock.perf_counter()
    subprocess.run([sys.executable, "-c", "import filsed_mpi.solver"], check=True, timeout=120)
    imports = wallclock.perf_counter() - start
    result = {"cold_s": times[0], "cached_s": times[1], "imports_s": imports}
    echo(f"first simulate call (whole process): cold {times[0]:.2f} s, cached {times[1]:.2f} s "
         f"(of which Python imports {imports:.2f} s)")
    return result


def run_all(out_path=None, echo=print) -> dict:
    results = {"compile": compile_times(echo), "scaling": scaling(echo=echo),
               "headline": headline(echo), "single_to_steady": single_to_steady(echo=echo)}
    if out_path:
        save_json(results, out_path)  # (atomically: store.atomic, through analysis.plots)
    return results


# ---------------------------------------------------------------------------------------------
# Many filaments: the Krylov step (docs/numerics.md, "Many filaments: the Krylov step")

#: Bead counts of the Krylov benchmark (N = 30 beads per filament).
KRYLOV_SIZES = (60, 120, 240, 480, 960, 1920, 3840, 7680, 15360, 30000)
#: The dense step is skipped where its matrices would pass this many bytes, or where its
#: step, extrapolated as n^3 from the last size measured, would pass ``DENSE_MAX_SECONDS``.
DENSE_MAX_BYTES = 4e9
DENSE_MAX_SECONDS = 120.0


def lattice_filaments(M: int, N: int = 30, L: float = 1.0, spacing: float = 2.0,
                      seed: int = 0) -> np.ndarray:
    """``M`` straight filaments perpendicular to the field (random azimuth) at the sites of a
    cubic lattice of ``spacing`` (in L; > L: no contacts), nearest the origin first: a dilute
    cloud, ``(M N, 3)`` in L. At spacing 2 L the number density is 0.125 / L^3 (the issue's
    clouds: 300 in R = 10 L and 1000 in R = 15 L, 0.07 / L^3)."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(M ** (1.0 / 3.0))) + 2
    grid = np.arange(side) - 0.5 * (side - 1)
    sites = np.array(np.meshgrid(grid, grid, grid, indexing="ij")).reshape(3, -1).T * spacing
    sites = sites[np.argsort(np.linalg.norm(sites, axis=1), kind="stable")[:M]]
    s = (np.arange(N) - 0.5 * (N - 1)) * L / (N - 1)
    phi = rng.uniform(0.0, 2.0 * np.pi, M)
    direction = np.stack((np.cos(phi), np.sin(phi), np.zeros(M)), axis=1)
    return (sites[:, None, :] + s[None, :, None] * direction[:, None, :]).reshape(-1, 3)


def krylov_point(n: int, solver: str, rtol: float = 1e-3, steps: int | None = None,
                 B: float = 100.0, dt: float = 0.01) -> dict:
    """One size, one solver, in this process: seconds per implicit step (BDF1 then BDF2 steps
    at ``dt`` tau_c; the mean over the BDF2 steps), one Oseen mobility product (the serial
    direct sum for dense, the step's own for Krylov; best of before and after the steps), the GMRES iterations, the
    preconditioner's cost, and the peak resident memory of the process.

    ``solver``: ``dense``, ``krylov`` (= ``krylov-direct``) or ``krylov-METHOD``, the Krylov step
    with ``model.summation.mobility_product(..., method=METHOD)``, the product timed being the
    one the step uses (dense: the serial direct sum ``mobility_times``, as a yardstick).
    """
    import resource

    from ..model.krylov import FilamentPreconditioner
    from ..model.summation import fmm_eps, mobility_product as fast_product
    from ..simulation.integrators import ImplicitIntegrator
    from ..simulation.integrators.implicit import krylov_tolerance
    from ..simulation.system import FilamentSystem

    N = 30
    if steps is None:  # 3 steps from 960 beads, up to 21 at the small sizes
        steps = max(3, min(21, int(2e6 / n**2)))
    system = FilamentSystem(n_fil=n // N, N=N, B=B)
    positions = lattice_filaments(n // N, N)
    forces = np.array(system.external_forces)
    # the product the step uses: the serial direct sum for dense (it forms M itself, the
    # product is only the yardstick), model.summation's METHOD for krylov-METHOD (krylov:
    # direct), at the FMM precision build_integrator gives it (a tenth of the Krylov tolerance)
    method = solver.split("-", 1)[1] if solver.startswith("krylov-") else "direct"
    eps = fmm_eps(krylov_tolerance(rtol))

    def product_of(r, f):
        if solver == "dense":
            out = np.empty_like(f)
            mobility_times(r, f, system.gamma0, system.a, OSEEN, out)
            return out
        return fast_product(r, f, system.gamma0, system.a, OSEEN, method=method, eps=eps)

    product_of(positions, forces)
    loops = max(1, int(2e6 / n**2))

    def products():
        for _ in range(loops):
            product_of(positions, forces)

    product = _best(products, 3 if n <= 7680 else 1) / loops
    integrator = ImplicitIntegrator(system, positions, order=2,
                                    solver="dense" if solver == "dense" else "krylov",
                                    krylov_tol=krylov_tolerance(rtol),
                                    hydrodynamics=system.hydrodynamics.summed(method, eps))
    times, iterations = [], []
    for _ in range(steps):
        start = wallclock.perf_counter()
        integrator.step(dt)
        times.append(wallclock.perf_counter() - start)
        if integrator.krylov_info is not None:
            iterations.append(integrator.krylov_info["iterations"])
    product = min(product, _best(products, 1) / loops)
    row = {"beads": n, "filaments": n // N, "solver": solver, "rtol": rtol,
           "krylov_tol": krylov_tolerance(rtol), "product_s": product,
           "step_s": float(np.mean(times[1:])), "first_step_s": times[0],
           "step_over_product": float(np.mean(times[1:])) / product,
           "gmres_iterations": iterations}
    if solver != "dense":
        start = wallclock.perf_counter()
        FilamentPreconditioner(integrator.positions, dt, system.kappa / system.b**3,
                               system.n_fil, N,
                               system.hydrodynamics.self_blocks(integrator.positions,
                                                                system.n_fil, N))
        row["preconditioner_s"] = wallclock.perf_counter() - start
    row["peak_rss_MB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return row


def _krylov_point_subprocess(n, solver, rtol, timeout=1800):
    """``krylov_point`` in a fresh process, so its peak memory is its own."""
    code = ("import json, sys; from filsed_mpi.tools.bench import krylov_point; "
            f"print(json.dumps(krylov_point({n}, {solver!r}, {rtol!r})))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=timeout, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def krylov_scaling(sizes=KRYLOV_SIZES, rtol: float = 1e-3, echo=print,
                   solvers=("dense", "krylov")) -> dict:
    """Dense and Krylov-direct implicit steps against the bead count (``krylov_point`` each in
    its own process), with fitted exponents. Krylov-FMM: the summation branch's
    ``hydrodynamics`` (``FreeSpace.summed``) goes in through ``ImplicitIntegrator``."""
    rows, dense_skipped_from = [], None
    for n in sizes:
        for solver in solvers:
            if solver == "dense":
                size = 3 * n + n // 30 * 29
                last = [r for r in rows if r["solver"] == "dense"]
                projected = last[-1]["step_s"] * (n / last[-1]["beads"]) ** 3 if last else 0.0
                if 3 * size**2 * 8 > DENSE_MAX_BYTES or projected > DENSE_MAX_SECONDS:
                    dense_skipped_from = dense_skipped_from or n
                    echo(f"n={n:<6} dense  skipped (matrices {3 * size**2 * 8 / 1e9:.1f} GB, "
                         f"step ~{projected:.0f} s projected)")
                    continue
            row = _krylov_point_subprocess(n, solver, rtol)
            rows.append(row)
            echo(f"n={n:<6} {solver:<6} step {row['step_s']:10.4g} s  product "
                 f"{row['product_s']:10.4g} s  ratio {row['step_over_product']:8.1f}  GMRES "
                 f"{row['gmres_iterations']}  precond {row.get('preconditioner_s', 0):.3g} s  "
                 f"peak {row['peak_rss_MB']:.0f} MB")
    exponents = {}
    for solver in solvers:
        own = [r for r in rows if r["solver"] == solver and r["beads"] >= 480]
        if len(own) >= 2:
            beads = np.log([r["beads"] for r in own])
            exponents[f"{solver}_step"] = float(np.polyfit(beads, np.log([r["step_s"]
                                                                        for r in own]), 1)[0])
    products = [r for r in rows if r["solver"] == solvers[-1] and r["beads"] >= 480]
    if len(products) >= 2:
        exponents["product"] = float(np.polyfit(np.log([r["beads"] for r in products]),
                                                np.log([r["product_s"] for r in products]),
                                                1)[0])
    echo("scaling exponents from 480 beads on (cost ~ beads^p): "
         + ", ".join(f"{k} p = {v:.2f}" for k, v in exponents.items()))
    return {"rows": rows, "exponents": exponents, "rtol": rtol,
            "dense_skipped_from": dense_skipped_from}


# --------------------------------------------------- fast mobility products (bench --products) --

def cloud_beads(M: int, N: int, radius: float, seed: int, L: float = 1.0, jitter: float = 0.0):
    """``(positions (M N, 3), a)``: ``M`` straight filaments of ``N`` beads (length ``L``, bond
    ``b = L / (N - 1)``, ``a = b / 2``) perpendicular to ``z`` at random azimuth, centres
    uniform in a sphere of ``radius`` (in ``L``); overlaps are allowed (a product does not
    mind). ``jitter``: Gaussian displacement of each bead, in ``b`` (bonds then differ from
    ``2a`` both ways, so RPY's overlap branch is met within chains too)."""
    rng = np.random.default_rng(seed)
    b = L / (N - 1)
    centres = rng.normal(size=(M, 3))
    centres *= (radius * rng.uniform(size=M) ** (1.0 / 3.0)
                / np.linalg.norm(centres, axis=1))[:, None]
    phi = rng.uniform(0.0, 2.0 * np.pi, size=M)
    along = np.stack([np.cos(phi), np.sin(phi), np.zeros(M)], axis=1)
    s = (np.arange(N) - 0.5 * (N - 1)) * b
    positions = centres[:, None, :] + s[None, :, None] * along[:, None, :]
    positions = positions.reshape(M * N, 3)
    if jitter:
        positions = positions + jitter * b * rng.normal(size=positions.shape)
    return positions, 0.5 * b


def _product_time(positions, forces, a, kind, method, eps, repeat):
    """``(best wall s, CPU s of that run, velocities)`` of ``mobility_product``."""
    from ..model.summation import mobility_product

    mobility_product(positions[:50], forces[:50], 5.0, a, kind, method, eps)  # compile
    best = (np.inf, np.inf)
    for _ in range(repeat):
        start, cpu = wallclock.perf_counter(), wallclock.process_time()
        v = mobility_product(positions, forces, 5.0, a, kind, method, eps)
        best = min(best, (wallclock.perf_counter() - start, wallclock.process_time() - cpu))
    return best[0], best[1], v


def _peak_memory(n: int, kind: int, method: str) -> float:
    """Peak resident memory (MiB) of a fresh process doing one ``n``-bead product (``method``
    ``"none"``: the same process without the product, the imports' and the arrays' share)."""
    code = (
        "import numpy as np\n"
        "from filsed_mpi.tools.bench import cloud_beads\n"
        "from filsed_mpi.model.summation import mobility_product\n"
        f"p, a = cloud_beads({n // 30}, 30, 10.0 * ({n} / 9000) ** (1 / 3), 0)\n"
        "f = np.random.default_rng(1).normal(size=p.shape)\n"
        + ("" if method == "none" else f"mobility_product(p, f, 5.0, a, {kind}, {method!r})\n")
        # VmHWM, not ru_maxrss: Linux keeps ru_maxrss across exec (the bench's own peak)
        + "print([int(l.split()[1]) for l in open('/proc/self/status')"
          " if l.startswith('VmHWM')][0] / 1024)\n")
    result = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                            text=True, timeout=600)
    return float(result.stdout.split()[-1])


def products(sizes=(300, 1000, 3000, 10000, 20000, 30000), echo=print) -> dict:
    """Seconds per mobility product ``M F`` (model/summation.py) against the bead count: direct
    on 1 and on all numba threads, FMM3D at eps 1e-3 and 1e-6 (its error against the direct
    sum alongside), Oseen and RPY, on clouds of 30-bead filaments at the density of the
    issue's 300-filament cloud of radius 10 L. Then the crossovers, the scaling exponents from
    1e4 to 3e4 beads, and the peak memory of one 30 000-bead product of each method. Wall
    times are best of 3 (1 from 1e4 beads), with the CPU seconds of that run and the machine's
    1-minute load average beside them (the cores are shared). Below
    ``summation.PARALLEL_MIN_BEADS`` the direct sum runs on one thread whatever is set."""
    import numba

    from ..model.mobility import RPY
    from ..model.summation import fmm_available

    have_fmm = fmm_available()
    all_threads = numba.config.NUMBA_NUM_THREADS
    thread_counts = sorted({1, all_threads})
    before = numba.get_num_threads()
    rows = []
    try:
        for n in sizes:
            positions, a = cloud_beads(n // 30, 30, 10.0 * (n / 9000) ** (1 / 3), 0)
            forces = np.random.default_rng(1).normal(size=positions.shape)
            forces[:, 2] -= 1.0
            repeat = 3 if n <= 3000 else 1
            for kind, name in ((OSEEN, "oseen"), (RPY, "rpy")):
                row = {"beads": len(positions), "kind": name, "load_1min": os.getloadavg()[0]}
                for threads in thread_counts:
                    numba.set_num_threads(threads)
                    row[f"direct_{threads}t_s"], row[f"direct_{threads}t_cpu_s"], direct = \
                        _product_time(positions, forces, a, kind, "direct", 0.0, repeat)
                numba.set_num_threads(before)
                pair_part = np.linalg.norm(direct - forces / 5.0)
                for eps in ((1e-3, 1e-6) if have_fmm else ()):
                    row[f"fmm_{eps:g}_s"], row[f"fmm_{eps:g}_cpu_s"], fmm = _product_time(
                        positions, forces, a, kind, "fmm", eps, repeat)
                    row[f"fmm_{eps:g}_error"] = float(np.linalg.norm(fmm - direct) / pair_part)
                rows.append(row)
                echo(f"{name:5} n={row['beads']:<6} direct " + " ".join(
                    f"{t}t {row[f'direct_{t}t_s']:.4g} s" for t in thread_counts)
                    + "".join(f"   fmm eps={e:g} {row[f'fmm_{e:g}_s']:.4g} s (error "
                              f"{row[f'fmm_{e:g}_error']:.1e})"
                              for e in ((1e-3, 1e-6) if have_fmm else ()))
                    + f"   (load {row['load_1min']:.1f})")
    finally:
        numba.set_num_threads(before)
    result = {"rows": rows, "threads": thread_counts, "fmm": have_fmm, "crossover": {},
              "exponents": {}, "peak_memory_MiB": {}}
    methods = [f"direct_{t}t_s" for t in thread_counts] + (
        ["fmm_0.001_s", "fmm_1e-06_s"] if have_fmm else [])
    for name in ("oseen", "rpy"):
        mine = [r for r in rows if r["kind"] == name]
        n = np.array([r["beads"] for r in mine], dtype=float)
        big = n >= 1e4
        for key in methods:
            if big.sum() >= 2:
                slope = np.polyfit(np.log(n[big]), np.log([r[key] for r in mine if
                                                           r["beads"] >= 1e4]), 1)[0]
                result["exponents"][f"{name}_{key[:-2]}"] = float(slope)
        fmm_keys = [k for k in methods if k.startswith("fmm")]
        # wall: against the direct sum on all threads; cpu: CPU seconds, direct on one thread
        # (the measure of work the shared cores' load disturbs least)
        for basis, direct_key, suffix in (("wall", methods[len(thread_counts) - 1], "_s"),
                                          ("cpu", "direct_1t_s", "_cpu_s")):
            direct = np.array([r[direct_key[:-2] + suffix] for r in mine])
            for key in fmm_keys:
                ratio = np.log(np.array([r[key[:-2] + suffix] for r in mine]) / direct)
                cross = None
                for k in range(1, len(n)):
                    if ratio[k - 1] > 0 >= ratio[k]:  # log-log interpolation of the sign change
                        w = ratio[k - 1] / (ratio[k - 1] - ratio[k])
                        cross = float(np.exp(np.log(n[k - 1]) + w * np.log(n[k] / n[k - 1])))
                result["crossover"][f"{name}_{key[:-2]}_{basis}"] = cross
    echo("scaling exponents 1e4 -> 3e4 beads (time ~ n^p): " + ", ".join(
        f"{k} {v:.2f}" for k, v in result["exponents"].items()))
    echo(f"crossover (FMM faster than direct; wall: on {thread_counts[-1]} thread(s), cpu: CPU "
         f"seconds on 1) at n = " + ", ".join(
        f"{k} {v:.3g}" if v else f"{k} none in range" for k, v in result["crossover"].items()))
    result["peak_memory_MiB"] = {n: peak_memory(n, echo) for n in sorted({30000, max(sizes)})}
    return result


def peak_memory(n: int = 30000, echo=print) -> dict:
    """``_peak_memory`` of each method for ``n`` beads (RPY)."""
    from ..model.mobility import RPY
    from ..model.summation import fmm_available

    methods = ("none", "direct") + (("fmm",) if fmm_available() else ())
    result = {method: _peak_memory(n, RPY, method) for method in methods}
    echo(f"peak resident memory of one {n}-bead RPY product (whole process; none: without "
         f"the product): " + ", ".join(f"{k} {v:.0f} MiB" for k, v in result.items()))
    return result


def run_products(out_path=None, echo=print, sizes=None) -> dict:
    """``bench --products``: the table of ``products`` into ``out_path`` (JSON)."""
    result = products(echo=echo) if sizes is None else products(sizes, echo=echo)
    if out_path:
        save_json(result, out_path)  # (atomically: store.atomic, through analysis.plots)
    return result

"""``bench --mode periodic``: the periodic RPY product against the bead count (issue 19, item 8).

Suspensions of 16-bead filaments at ``n L^3 = 1`` in a cube (``suspension_positions``, an
isotropic random start): for each bead count the periodic product at relative tolerance
``tol`` (``model.ewald.periodic_product``, near and far field timed apart, its error against
the same product at ``1e-9``), side by side in one run with the free-space products of the same
beads (``model.summation``: direct on all numba threads, FMM3D at ``eps = 1e-3`` where
``fmm3dpy`` imports). Best of ``repeat`` after one warm-up (the plans of the far field are
made once per grid and reused, as in a run). The scaling exponent from the smallest to the
largest size, and the machine's load beside every row (the cores are shared).
"""
import os
import time

import numpy as np

#: Beads per filament and number density of the benchmark suspensions.
BENCH_N = 16
BENCH_DENSITY = 1.0
DEFAULT_SIZES = (3008, 9600, 30000)
REFERENCE_TOL = 1e-9


def _best(function, repeat):
    function()
    best, value = np.inf, None
    for _ in range(repeat):
        start = time.perf_counter()
        value = function()
        best = min(best, time.perf_counter() - start)
    return best, value


def periodic_products(sizes=DEFAULT_SIZES, tol=1e-4, repeat=3, echo=print) -> dict:
    """The table of the module docstring: ``{"rows": [...], "exponent": p, ...}``."""
    from ..model.ewald import ewald_parameters, periodic_product
    from ..model.mobility import RPY
    from ..model.summation import fmm_available, mobility_product
    from ..simulation.suspension import box_of, suspension_positions

    gamma0, a = 5.0, 0.5 / (BENCH_N - 1)
    rows = []
    for n in sizes:
        M = max(1, int(n) // BENCH_N)
        if M * BENCH_N != int(n):
            echo(f"n={n}: {M * BENCH_N} beads ({M} whole filaments of {BENCH_N})")
        box = box_of(M, BENCH_DENSITY)
        r = suspension_positions(M, BENCH_N, 1.0, box, "isotropic", np.random.default_rng(0))
        forces = np.random.default_rng(1).normal(size=r.shape)
        forces[:, 2] -= 1.0
        p = ewald_parameters(len(r), box, tol)
        calls = []

        def product():
            calls.append({})
            return periodic_product(r, forces, box, gamma0, a, tol, p, calls[-1])

        seconds, u = _best(product, repeat)
        split = min(calls[1:], key=lambda t: t["near"] + t["far"])  # the best call's parts
        reference = periodic_product(r, forces, box, gamma0, a, REFERENCE_TOL)
        row = {"beads": len(r), "filaments": M, "box_L": box[0], "tol": tol,
               "periodic_s": seconds, "near_s": split["near"], "far_s": split["far"],
               "error": float(np.linalg.norm(u - reference) / np.linalg.norm(reference)),
               "modes": list(p["modes"]), "rc_L": p["rc"], "xi": p["xi"],
               "load_1min": os.getloadavg()[0]}
        row["direct_s"], _ = _best(lambda: mobility_product(r, forces, gamma0, a, RPY,
                                                            "direct", 0.0), 1)
        if fmm_available():
            row["fmm_1e-3_s"], _ = _best(lambda: mobility_product(r, forces, gamma0, a, RPY,
                                                                  "fmm", 1e-3), 1)
        rows.append(row)
        echo(f"n={row['beads']:<6} periodic {seconds:.3g} s (near {row['near_s']:.3g}, far "
             f"{row['far_s']:.3g}; modes {p['modes'][0]}^3, rc {p['rc']:.3g} L; error "
             f"{row['error']:.2e} at tol {tol:g})   free space: direct {row['direct_s']:.3g} s"
             + (f", fmm 1e-3 {row['fmm_1e-3_s']:.3g} s" if "fmm_1e-3_s" in row else "")
             + f"   (load {row['load_1min']:.1f})")
    exponent = None
    if len(rows) >= 2:
        n = np.array([row["beads"] for row in rows], dtype=float)
        t = np.array([row["periodic_s"] for row in rows])
        exponent = float(np.polyfit(np.log(n), np.log(t), 1)[0])
        echo(f"scaling exponent of the periodic product, {int(n[0])} -> {int(n[-1])} beads: "
             f"{exponent:.2f}")
    return {"rows": rows, "exponent": exponent, "N": BENCH_N, "number_density": BENCH_DENSITY}

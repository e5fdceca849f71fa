# The Krylov step on direct and FMM products against the bead count (docs/numerics.md, "The
# Krylov step on the fast products"): PYTHONPATH=. python jobs/figures/krylov_fmm_bench.py
# (about 25 min on one loaded core; writes krylov_fmm.json in the working directory).
import json, sys, time
from filsed_mpi.tools.bench import _krylov_point_subprocess
rows = []
for n in (960, 3840, 9000, 15360, 30000):
    for s in ("krylov", "krylov-fmm"):
        t = time.time()
        r = _krylov_point_subprocess(n, s, 1e-3, timeout=2400)
        r["wall_of_point_s"] = time.time() - t
        rows.append(r)
        print(json.dumps({k: r[k] for k in ("beads", "solver", "product_s", "step_s", "step_over_product", "gmres_iterations", "peak_rss_MB")}), flush=True)
        json.dump(rows, open("krylov_fmm.json", "w"), indent=1)

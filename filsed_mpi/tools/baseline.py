"""The behaviour baseline of a refactor (``python -m filsed_mpi baseline save DIR`` and
``baseline compare REF DIR``): a fixed list of ``simulate`` runs (every scene, BDF1/BDF2,
Oseen/RPY, pinned, repel, inertial, explicit, a perturbed tilted start, a 30-filament cloud
on the Krylov and the dense step, a noisy RPY and a noisy free-draining run) and one seeded
sweep (16 tasks, gathered), each in a subprocess of this interpreter. ``save`` stores every
number they produce: every HDF5 dataset by SHA-256, every JSON value, every results.csv cell
by task name (costs, versions and seals left out); ``compare`` lists the differences and exits
1 if there is any. Run ``save`` twice after changing a numba kernel and compare the second:
the first compiles (and, before the fix of ``summation.direct_product``, a compile gave other
bits than the cache). About 5 minutes on 2 cores.
"""
import json
import os
import shutil
import subprocess
import sys

from ..analysis.digest import h5_digest, read_json, strip, sweep_digest
from ..analysis.plots import save_json

PY = sys.executable
COMMON = ["-m", "filsed_mpi", "simulate"]
RUNS = {
    "single_b1": "--scene single --B 300 --t-end 2 --order 1",
    "single_b2_rpy": "--scene single --B 300 --t-end 2 --mobility rpy",
    "I_oseen": "--scene I --B 100 --d 0.5 --t-end 2",
    "II_rpy": "--scene II --B 30 --d 0.5 --t-end 2 --mobility rpy",
    "III_b1": "--scene III --B 1000 --d 0.3 --t-end 2 --order 1",
    "III_pin": "--scene III --B 200 --d 0.5 --t-end 1 --pin-separation",
    "III_repel": "--scene III --B 3000 --d 0.2 --t-end 3 --contact repel --mobility rpy",
    "inertial": "--scene III --B 100 --d 0.5 --t-end 2e-4 --integrator inertial",
    "explicit": "--scene single --B 100 --t-end 1e-3 --integrator explicit --dt 1e-6 --output-interval 1e-4",
    "tilt": "--scene single --B 50 --tilt 0.5 --t-end 1 --perturbation 0.01 --seed 3",
    "cloud30_krylov": "--scene cloud --filaments 30 --N 10 --radius 3 --t-end 0.2 --seed 1 --solver krylov",
    "cloud30_dense": "--scene cloud --filaments 30 --N 10 --radius 3 --t-end 0.2 --seed 1 --solver dense",
    "noisy": "--scene single --N 10 --B 10 --kT 0.5 --no-field --mobility rpy --contact ignore --dt 1e-4 --t-end 0.05 --seed 7",
    "noisy_free": "--scene single --N 10 --B 10 --kT 0.2 --mobility none --contact ignore --dt 1e-4 --t-end 0.05 --seed 5",
}
SWEEP = """[sweep]
scenes = ["single", "III"]
B = [30, 300]
d = [0.5]
Pe = [100, inf]
seeds = { count = 2 }
t_end = 0.3
[run]
N = 10
mobility = "rpy"
dt = 2e-3
order = 1
contact = "ignore"
perturbation = 0.01
output_interval = 0.02
"""


def save(d):
    """Run the baseline into directory ``d`` (created) and write ``d/baseline.json``."""
    os.makedirs(d, exist_ok=True)
    result = {}
    for name, args in RUNS.items():
        h5 = os.path.join(d, name + ".h5")
        if os.path.exists(h5):
            os.remove(h5)
        cmd = [PY, *COMMON, *args.split(), "--json", "--out", h5]
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode != 0:
            result[name] = {"rc": p.returncode, "err": p.stderr[-500:]}
            print(name, "rc", p.returncode, p.stderr[-300:])
            continue
        js = strip(json.loads(p.stdout))
        result[name] = {"json": js, "h5": h5_digest(h5)}
        print(name, "ok", flush=True)
    sweep = os.path.join(d, "sweep")
    shutil.rmtree(sweep, ignore_errors=True)
    with open(os.path.join(d, "sweep.toml"), "w") as handle:  # (the tool's own input file)
        handle.write(SWEEP)
    p = subprocess.run([PY, "-m", "filsed_mpi", "run", os.path.join(d, "sweep.toml"), "--out", sweep],
                       capture_output=True, text=True)
    print("sweep rc", p.returncode, p.stderr[-300:])
    p = subprocess.run([PY, "-m", "filsed_mpi", "gather", sweep, "--table-only"], capture_output=True, text=True)
    print("gather rc", p.returncode, p.stderr[-300:])
    result.update(sweep_digest(sweep))
    save_json(result, os.path.join(d, "baseline.json"))  # (atomically, through analysis.plots)


def flat(obj, prefix=""):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from flat(v, f"{prefix}/{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from flat(v, f"{prefix}[{i}]")
    else:
        yield prefix, obj


def compare(ref, new) -> int:
    """Print the differences of two saved baselines; 0 when there are none, else 1."""
    a = dict(flat(read_json(os.path.join(ref, "baseline.json"))))
    b = dict(flat(read_json(os.path.join(new, "baseline.json"))))
    keys = [k for k in sorted(set(a) | set(b)) if "/integrity" not in k]
    diffs = [k for k in keys if a.get(k, "<missing>") != b.get(k, "<missing>")]
    for k in diffs[:60]:
        print("DIFF", k, str(a.get(k, "<missing>"))[:80], "->", str(b.get(k, "<missing>"))[:80])
    print(f"{len(a)} values in reference, {len(diffs)} differences")
    return 1 if diffs else 0



"""A sweep's and a run file's numbers as digests, for the behaviour baseline of a refactor
(``tools/baseline.py``): every HDF5 dataset by SHA-256, every JSON value and every
``results.csv`` cell by task name, costs, versions and seals left out. Everything is read
through the store (``store.sweepdir.SweepDirectory``, ``store.atomic.open_regular``): never
through a link, never a FIFO."""
import csv
import hashlib
import io
import json
import os

import numpy as np

from ..store.atomic import open_regular
from ..store.sweepdir import SweepDirectory

#: Keys of costs and provenance, left out of a digest (they differ from run to run).
COSTS = {"wall_time", "cpu_time", "wall_seconds", "elapsed", "peak_memory", "seconds",
         "product_seconds", "preconditioner_seconds", "contact_seconds", "steps_per_second", "code_version", "integrity"}


def strip(obj):
    """``obj`` (JSON) without its costs and times (``t_final``, ``t_end`` kept)."""
    if isinstance(obj, dict):
        return {k: strip(v) for k, v in obj.items() if k not in COSTS and "time" not in k.lower() or k in ("t_final", "t_end")}
    if isinstance(obj, list):
        return [strip(v) for v in obj]
    return obj


def h5_digest(path):
    """``{dataset name: SHA-256 of its bytes (or its repr)}`` of a run file, costs left out."""
    import h5py
    out = {}
    def visit(name, node):
        if isinstance(node, h5py.Dataset):
            low = name.lower()
            if any(c in low for c in ("wall", "cpu", "seconds", "created", "seal", "host", "version")):
                return
            data = node[()]
            if isinstance(data, np.ndarray) and data.dtype.kind in "fiucb":
                out[name] = hashlib.sha256(np.ascontiguousarray(data).tobytes()).hexdigest()
            else:
                out[name] = repr(data)[:200]
    with open_regular(path) as handle, h5py.File(handle, "r") as f:  # (never through a link)
        f.visititems(visit)
    return out


def sweep_digest(sweep) -> dict:
    """``{"sweep": task files' digests, "results.csv": its rows by task}`` of a gathered sweep,
    read by the directory's own names and readers (store/sweepdir.py, store/atomic.py: never
    through a link, never a FIFO)."""
    directory = SweepDirectory(sweep)
    tasks = {}
    for name in directory.summary_names() if directory.is_sweep() else []:
        if os.path.exists(directory.result_path(name)):
            tasks[name + ".h5"] = h5_digest(directory.result_path(name))
        tasks[name + ".json"] = strip(directory.read_summary(name))
    result = {"sweep": tasks}
    if os.path.exists(directory.table_csv):
        with open_regular(directory.table_csv) as handle:
            rows = list(csv.DictReader(io.TextIOWrapper(handle, encoding="utf-8")))
        result["results.csv"] = {r["name"]: {k: v for k, v in r.items()
                                             if k not in COSTS and k != "wall_time_s"}
                                 for r in rows}
    return result


def read_json(path):
    """A JSON file, never through a link."""
    with open_regular(path) as handle:
        return json.load(handle)

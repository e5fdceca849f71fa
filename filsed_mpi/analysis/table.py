"""Results of a sweep directory -> one table (``results.csv`` and ``results.h5``).

``gather(directory)`` reads every task's summary (``tasks/NAME.json``: ``store.runfile.run_summary``
plus ``task_id`` and ``name``; every path from ``store.sweepdir.SweepDirectory``) and returns a
``ResultsTable`` with one row per task of the sweep, in parameter order. Columns, all generic:

- ``name``, ``task_id``; every ``SimulationConfig`` field under its own name (``scene``, ``B``,
  ``d``, ...);
- final observables, per filament as ``A_1``, ``A_2``, ..., scene-wide ones as ``v_x``
  (units in ``ResultsTable.units``);
- every other scalar of the summary (``t_final``, ``steps``, ``wall_time_s``,
  ``max_bond_error``, ``outcome``, ``reason``, error estimates added later, ...); nested tables
  flattened as ``key.subkey``, lists as ``key_1``, ``key_2``.

Tasks without a result yet get ``outcome`` ``unfinished`` (a checkpoint exists) or ``pending``.
``analysis.measure.collect`` builds the report's rows on this table.
"""
import csv
import io
import json
import logging
import math

import h5py
import numpy as np

from ..store.atomic import write_hdf5 as write_hdf5_atomically, write_text
from ..store.sweepdir import SweepDirectory

logger = logging.getLogger(__name__)

TABLE_FORMAT = 1
SCENE_ORDER = {"single": 0, "I": 1, "II": 2, "III": 3}


class ResultsTable:
    """Rows (dicts) with a fixed column order and the units of the observable columns."""

    def __init__(self, columns, rows, units):
        self.columns, self.rows, self.units = list(columns), list(rows), dict(units)

    def __len__(self):
        return len(self.rows)

    def column(self, name) -> np.ndarray:
        """One column as an array: float (NaN where missing) if numeric, else object."""
        values = [row.get(name) for row in self.rows]
        if all(v is None or (_is_number(v)) for v in values):
            return np.array([np.nan if v is None else float(v) for v in values])
        return np.array(["" if v is None else str(v) for v in values], dtype=object)

    def where(self, **conditions) -> "ResultsTable":
        """Rows whose columns equal the given values, e.g. ``where(scene="III")``."""
        rows = [row for row in self.rows
                if all(row.get(key) == value for key, value in conditions.items())]
        return ResultsTable(self.columns, rows, self.units)


def _is_number(value):
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def _flatten(prefix, value, out):
    if isinstance(value, dict):
        for key, item in value.items():
            _flatten(f"{prefix}.{key}" if prefix else key, item, out)
    elif isinstance(value, (list, tuple)):
        for i, item in enumerate(value, start=1):
            _flatten(f"{prefix}_{i}", item, out)
    else:
        out[prefix] = value


def summary_row(summary: dict) -> dict:
    """One flat row from a task summary (see module docstring for the column names)."""
    row = {"name": summary.get("name"), "task_id": summary.get("task_id")}
    row.update(summary.get("parameters", {}))
    for key, value in summary.get("observables", {}).items():
        column = key if key not in row else f"final_{key}"
        _flatten(column, value, row)
    for key, value in summary.items():
        if key in ("name", "task_id", "parameters", "observables", "units", "integrity"):
            continue
        _flatten(key, value, row)
    return row


def _sort_key(row):
    def number(value):
        return -math.inf if value is None else float(value)
    return (SCENE_ORDER.get(row.get("scene"), 99), str(row.get("scene")), number(row.get("B")),
            number(row.get("d")), bool(row.get("pin_separation")), str(row.get("task_id")))


def gather(directory, write: bool = True) -> ResultsTable:
    """The table of a sweep directory (a path or a ``SweepDirectory``); also writes
    ``results.csv`` and ``results.h5`` there."""
    sweep = directory if isinstance(directory, SweepDirectory) else SweepDirectory(directory)
    rows, units = [], {}
    for task_id, entry in sweep.read_manifest()["tasks"].items():
        name = entry["name"]
        # only what verifies against its seal is tabulated (store.integrity); a damaged or
        # half-present task is a row of its own, named, with the reason, and no values
        problem = sweep.verify(name)
        if problem is None or sweep.is_finished(name):  # (unsealed: finished by older code)
            summary = sweep.read_summary(name)
            units.update(summary.get("units", {}))
            rows.append(dict(summary_row(summary),
                             integrity="verified" if problem is None else "unsealed"))
        elif problem != "missing":
            logger.info("%s: %s", sweep.result_path(name), problem)  # the CLI says it
            rows.append(dict(name=name, task_id=task_id, **entry["parameters"],
                             outcome="damaged", reason=problem, integrity="damaged"))
        else:
            rows.append(dict(name=name, task_id=task_id, **entry["parameters"],
                             outcome="unfinished" if sweep.has_checkpoint(name) else "pending"))
    rows.sort(key=_sort_key)
    columns = []
    for row in rows:
        columns.extend(key for key in row if key not in columns)
    table = ResultsTable(columns, rows, units)
    if write:
        write_csv(sweep.table_csv, table)
        write_hdf5(sweep.table_h5, table)
    counts = {}
    for row in rows:
        counts[row.get("outcome")] = counts.get(row.get("outcome"), 0) + 1
    logger.info("gathered %d tasks: %s", len(rows), counts)
    return table


def write_csv(path: str, table: ResultsTable) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=table.columns, restval="")
    writer.writeheader()
    for row in table.rows:
        writer.writerow({k: ("" if v is None else repr(v) if isinstance(v, float) else v)
                         for k, v in row.items()})
    write_text(path, buffer.getvalue())


def write_hdf5(path: str, table: ResultsTable) -> None:
    """``/table/COLUMN`` datasets (float64 with NaN for missing, or UTF-8 strings)."""
    def write(h5):
        h5.attrs["format_version"] = TABLE_FORMAT
        h5.attrs["columns"] = json.dumps(table.columns)
        h5.attrs["units"] = json.dumps(table.units)
        h5.attrs["n_rows"] = len(table)
        group = h5.create_group("table")
        for name in table.columns:
            values = table.column(name)
            if values.dtype == object:
                group.create_dataset(name, data=values.astype(str).astype(object),
                                     dtype=h5py.string_dtype())
            else:
                group.create_dataset(name, data=values)
            base = name.rsplit("_", 1)[0] if name not in table.units else name
            if base in table.units:
                group[name].attrs["units"] = table.units[base]

    write_hdf5_atomically(path, write)


def format_table(table: ResultsTable, columns=None, limit=None) -> str:
    """A short fixed-width text view (for ``status`` and the end of ``run``)."""
    columns = columns or [c for c in ("scene", "B", "d", "outcome", "t_final", "steps",
                                      "wall_time_s", "A_1", "v_1") if c in table.columns]
    shown = table.rows if limit is None else table.rows[:limit]

    def text(value):
        if value is None:
            return ""
        if isinstance(value, float):
            return f"{value:.4g}"
        return str(value)

    cells = [[text(row.get(c)) for c in columns] for row in shown]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths)) for r in cells]
    if limit is not None and len(table.rows) > limit:
        lines.append(f"... {len(table.rows) - limit} more rows")
    return "\n".join(lines)

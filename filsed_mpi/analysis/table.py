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

Parameters are the values the run actually used (``resolved_parameters``): ``rtol`` is the
adaptive scheme's tolerance (``1e-4`` when left at its default; empty for fixed steps, where it
does not apply), ``force`` the ``F_e`` of the run (``FilamentSystem.total_force``: the force
that makes ``tau_c`` one time unit when left unset), ``output_interval`` the sampling interval,
``bead_mass`` the inertial scheme's bead mass (empty for the overdamped schemes); a parameter
that does not apply is empty, never the string ``none``.

Files (``write_csv``, ``write_hdf5``):

- ``results.csv``: one header line of plain column names (``row["A_1"]`` keeps working), values
  as Python writes them (``True``/``False``, integers without a decimal point, floats by
  ``repr``); ``results.units.csv`` beside it: ``column,unit`` for every column with a unit
  (``A_1,L``, ``v_1,L/tau_c``, ``t_final,tau_c``).
- ``results.h5``: netCDF-4-style HDF5: one variable per column at the root over the dimension
  scale ``task`` (the task names), attribute ``units`` where one exists; strings UTF-8,
  booleans int8 with ``dtype = "bool"`` (xarray's convention), integer columns int64, floats
  float64 with NaN where missing. ``xarray.open_dataset(path, engine="h5netcdf")`` reads it as a
  Dataset over ``task``; ``/table/COLUMN`` links to the same datasets (h5py readers).
"""
import csv
import io
import json
import logging
import math

import h5py
import numpy as np

from ..simulation.config import SimulationConfig
from ..simulation.fields import FIELD_UNITS
from ..simulation.counters import COUNTER_UNITS
from ..simulation.observables import schema_order
from ..store.atomic import write_hdf5 as write_hdf5_atomically, write_text
from ..store.sweepdir import SweepDirectory

logger = logging.getLogger(__name__)

TABLE_FORMAT = 2  # 2: root variables over the dimension scale ``task``; /table links to them
SCENE_ORDER = {"single": 0, "I": 1, "II": 2, "III": 3}
#: Units of the columns that are not observables (the observables' come from the summaries):
#: the config fields' from the field registry, and the run's outcome columns.
COLUMN_UNITS = dict(FIELD_UNITS, **{"t_final": "tau_c", "contact_time": "tau_c",
                                    "wall_time_s": "s", "max_bond_error": "L",
                                    "errors.position_error": "L"},
                    **{name: unit for name, unit in COUNTER_UNITS.items() if unit != "1"})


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

    def unit(self, column):
        """The unit of ``column`` (``A_1`` -> ``L``, ``errors.v_error_1`` -> ``L/tau_c``), or
        None for columns without one (names, outcomes, counts)."""
        return column_unit(column, self.units)

    def typed_column(self, name) -> np.ndarray:
        """One column in its own type: bool, int64 (no missing values), float64 (NaN where
        missing) or str (empty where missing)."""
        values = [row.get(name) for row in self.rows]
        present = [v for v in values if v is not None]
        if present and all(isinstance(v, (bool, np.bool_)) for v in present):
            if len(present) == len(values):
                return np.array(values, dtype=bool)
            return np.array(["" if v is None else str(v) for v in values], dtype=object)
        if present and len(present) == len(values) and all(
                isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in present):
            return np.array(values, dtype=np.int64)
        return self.column(name)

    def to_pandas(self):
        """The table as a ``pandas.DataFrame`` (one row per task, ``attrs["units"]`` per
        column); needs pandas (``pip install pandas``)."""
        pandas = _optional("pandas")
        frame = pandas.DataFrame({name: self.typed_column(name) for name in self.columns})
        frame.attrs["units"] = {c: u for c in self.columns if (u := self.unit(c))}
        return frame

    def to_xarray(self):
        """The table as an ``xarray.Dataset`` over the dimension ``task`` (the task names),
        ``units`` on every variable that has one; needs xarray (``pip install xarray``)."""
        xarray = _optional("xarray")
        names = [str(row.get("name")) for row in self.rows]
        data = {}
        for name in self.columns:
            values = self.typed_column(name)
            if values.dtype == object:
                values = values.astype(str)
            unit = self.unit(name)
            data[name] = ("task", values, {"units": unit} if unit else {})
        return xarray.Dataset(data, coords={"task": names})


def _optional(package):
    try:
        return __import__(package)
    except ImportError:
        raise ImportError(f"{package} is not installed: pip install {package}") from None


def column_unit(column, units):
    """The unit of a table column from the observables' ``units`` and ``COLUMN_UNITS``."""
    name = column[len("errors."):] if column.startswith("errors.") else column
    if name.startswith("final_"):
        name = name[len("final_"):]
    if name.endswith("_error") or "_error_" in name:
        name = name.split("_error")[0]
    # a per-filament vector (com_1_2: filament 1, component 2) drops two indices
    for candidate in (column, name, name.rsplit("_", 1)[0], name.rsplit("_", 2)[0]):
        if candidate in units:
            return units[candidate]
        if candidate in COLUMN_UNITS:
            return COLUMN_UNITS[candidate]
    return None


def resolved_parameters(parameters: dict) -> dict:
    """``parameters`` with the values the run used in place of the defaults left unset
    (module docstring): ``rtol``, ``force``, ``output_interval``, ``bead_mass``."""
    out = dict(parameters)
    try:
        config = SimulationConfig(**{k: v for k, v in parameters.items()
                                     if k in SimulationConfig.field_names()})
        system = config.build()[0] if config.d is not None or config.scene == "single" \
            else None
    except Exception:  # noqa: BLE001 (a row from older code: its values as they are)
        return out
    if "rtol" in out:
        out["rtol"] = config.tolerance if config.adaptive else None
    if "output_interval" in out:
        out["output_interval"] = config.sampling_interval
    if system is not None:
        if "force" in out:
            out["force"] = float(system.total_force)
        if "bead_mass" in out:
            out["bead_mass"] = float(system.mass) if config.integrator == "inertial" else None
    return out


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
    row.update(resolved_parameters(summary.get("parameters", {})))
    observables = summary.get("observables", {})
    for key in schema_order(observables):  # the schema's order, not the file's (resumed runs)
        column = key if key not in row else f"final_{key}"
        _flatten(column, observables[key], row)
    for key, value in summary.items():
        if key in ("name", "task_id", "parameters", "observables", "units", "integrity",
                   "thermal_units"):  # the thermal units are the units of thermal.*
            continue
        if key == "errors" and isinstance(value, dict):
            value = {name: value[name] for name in schema_order(value, suffix="_error")}
        _flatten(key, value, row)
    return row


#: What tells one suspension task from another in the short view (beside ``B``: the parts of
#: its label ``suspension-B1000-M16-n2-s3``) and its mean settling speed (L/tau_c, where it
#: finished): ``format_table`` adds them where a suspension task is listed.
SUSPENSION_VIEW = (("filaments", "number_density", "seed"), ("v_mean",))


def _sort_key(row):
    def number(value):
        return -math.inf if value is None else float(value)
    # a suspension's tasks by their identity (SUSPENSION_VIEW) too; other scenes as before
    suspension = tuple(number(row.get(c)) if row.get("scene") == "suspension" else -math.inf
                       for c in SUSPENSION_VIEW[0])
    return (SCENE_ORDER.get(row.get("scene"), 99), str(row.get("scene")), number(row.get("B")),
            number(row.get("d")), bool(row.get("pin_separation"))) + suspension + (
        str(row.get("task_id")),)


def gather(directory, write: bool = True) -> ResultsTable:
    """The table of a sweep directory (a path or a ``SweepDirectory``); also writes
    ``results.csv`` and ``results.h5`` there."""
    sweep = directory if isinstance(directory, SweepDirectory) else SweepDirectory(directory)
    tasks = sweep.read_manifest()["tasks"]
    # no link followed: refused, or moved aside before a write (released at the end)
    with sweep.guarded(move_links=write):
        return _gather(sweep, tasks, write)


def _gather(sweep, tasks, write):
    rows, units = [], {}
    for task_id, entry in tasks.items():
        name = entry["name"]
        # only what verifies against its seal is tabulated (store.integrity); a damaged or
        # half-present task is a row of its own, named, with the reason, and no values
        problem = sweep.verify(name)
        if problem is None or sweep.is_finished(name):  # (unsealed: finished by older code)
            summary = sweep.read_summary(name)
            observable_units = summary.get("units", {})
            units.update({key: observable_units[key] for key in schema_order(observable_units)})
            units.update({f"thermal.{key}": unit
                          for key, unit in summary.get("thermal_units", {}).items()})
            rows.append(dict(summary_row(summary),
                             integrity="verified" if problem is None else "unsealed"))
        elif problem != "missing":
            logger.info("%s: %s", sweep.result_path(name), problem)  # the CLI says it
            rows.append(dict(name=name, task_id=task_id,
                             **resolved_parameters(entry["parameters"]), outcome="damaged",
                             reason=problem, integrity="damaged"))
        else:
            rows.append(dict(name=name, task_id=task_id,
                             **resolved_parameters(entry["parameters"]),
                             outcome="unfinished" if sweep.has_checkpoint(name) else "pending"))
    rows.sort(key=_sort_key)
    columns = []
    for row in rows:
        columns.extend(key for key in row if key not in columns)
    table = ResultsTable(columns, rows, units)
    if write:
        write_csv(sweep.table_csv, table)
        write_units_csv(units_csv_path(sweep.table_csv), table)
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


def units_csv_path(table_csv: str) -> str:
    """``results.units.csv`` beside ``results.csv``."""
    return table_csv[:-len(".csv")] + ".units.csv" if table_csv.endswith(".csv") \
        else table_csv + ".units.csv"


def write_units_csv(path: str, table: ResultsTable) -> None:
    """``column,unit`` for every column of ``table`` that has a unit."""
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(["column", "unit"])
    for name in table.columns:
        unit = table.unit(name)
        if unit:
            writer.writerow([name, unit])
    write_text(path, buffer.getvalue())


def write_hdf5(path: str, table: ResultsTable, dimension: str = "task") -> None:
    """Root variables over the dimension scale ``dimension`` (``task``: the rows' ``name``),
    linked as ``/table/COLUMN`` (module docstring)."""
    def write(h5):
        h5.attrs["format_version"] = TABLE_FORMAT
        h5.attrs["columns"] = json.dumps(table.columns)
        h5.attrs["units"] = json.dumps(table.units)
        h5.attrs["n_rows"] = len(table)
        strings = h5py.string_dtype()
        names = [str(row.get("name")) for row in table.rows]
        task = h5.create_dataset(dimension, data=np.array(names, dtype=object), dtype=strings)
        task.make_scale(dimension)
        group = h5.create_group("table")
        for name in table.columns:
            values = table.typed_column(name)
            if values.dtype == object:
                dataset = h5.create_dataset(name, data=values.astype(str).astype(object),
                                            dtype=strings)
            elif values.dtype == bool:
                dataset = h5.create_dataset(name, data=values.astype(np.int8))
                dataset.attrs["dtype"] = "bool"
            else:
                dataset = h5.create_dataset(name, data=values)
            dataset.dims[0].attach_scale(task)
            unit = table.unit(name)
            if unit:
                dataset.attrs["units"] = unit
            group[name] = dataset  # a hard link: the same dataset under /table/

    write_hdf5_atomically(path, write)


def format_table(table: ResultsTable, columns=None, limit=None) -> str:
    """A short fixed-width text view (for ``status`` and the end of ``run``): scene, ``B``,
    ``d``, outcome, cost, ``A_1`` and ``v_1``; where a suspension task is listed also its
    ``filaments``, ``number_density`` and ``seed`` (after ``B``) and ``v_mean`` (last,
    ``SUSPENSION_VIEW``)."""
    shown = table.rows if limit is None else table.rows[:limit]
    if not columns:
        columns = [c for c in ("scene", "B", "d", "outcome", "t_final", "steps",
                               "wall_time_s", "A_1", "v_1") if c in table.columns]
        if any(row.get("scene") == "suspension" for row in shown) and "B" in columns:
            identity, result = SUSPENSION_VIEW
            at = columns.index("B") + 1
            columns[at:at] = [c for c in identity if c in table.columns]
            columns += [c for c in result if c in table.columns]
            if all(row.get("d") is None for row in shown):
                columns.remove("d")  # (a suspension has none)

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

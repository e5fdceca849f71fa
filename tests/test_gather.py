"""The results table: generic columns from run summaries, CSV and HDF5 that plain tools read."""
import csv
import json

import h5py
import pytest

from filsed_mpi.analysis.table import gather, summary_row
from filsed_mpi.store.integrity import seal


def _summary(name, B, **extra):
    return {"name": name, "task_id": name[-4:], "parameters": {"scene": "III", "B": B, "d": 0.5},
            "observables": {"A": [0.1, 0.2], "v_x": -0.1}, "units": {"A": "L", "v_x": "L/tau_c"},
            "steps": 10, "outcome": "completed", "reason": "", **extra}


def test_summary_fields_become_columns_generically():
    row = summary_row(_summary("III-B1-abcd", 1.0, error={"A": [1e-3, 2e-3], "v": 0.5},
                               new_field=3))
    assert row["A_1"] == 0.1 and row["A_2"] == 0.2 and row["v_x"] == -0.1
    assert row["error.A_1"] == 1e-3 and row["error.v"] == 0.5 and row["new_field"] == 3
    assert row["B"] == 1.0 and row["outcome"] == "completed"


def test_gather_writes_csv_and_hdf5_with_a_row_per_task(tmp_path):
    tasks = tmp_path / "tasks"
    tasks.mkdir()
    manifest = {"tasks": {}}
    for name, B in (("III-B10-aaaa", 10.0), ("III-B1-bbbb", 1.0)):
        image = f"run file of {name}".encode()  # stands for the HDF5 bytes: only sealed
        (tasks / f"{name}.json").write_text(json.dumps(seal(_summary(name, B), image)))
        (tasks / f"{name}.h5").write_bytes(image)
        manifest["tasks"][name[-4:]] = {"name": name, "parameters": {"scene": "III", "B": B}}
    manifest["tasks"]["cccc"] = {"name": "III-B100-cccc",
                                 "parameters": {"scene": "III", "B": 100.0}}
    (tmp_path / "sweep.json").write_text(json.dumps(manifest))
    table = gather(str(tmp_path))
    assert [row["B"] for row in table.rows] == [1.0, 10.0, 100.0]
    assert [row["outcome"] for row in table.rows] == ["completed", "completed", "pending"]
    assert [row.get("integrity") for row in table.rows] == ["verified", "verified", None]
    rows = list(csv.DictReader(open(tmp_path / "results.csv")))
    assert rows[0]["A_2"] == "0.2" and rows[2]["A_2"] == ""
    with h5py.File(tmp_path / "results.h5", "r") as h5:
        assert list(h5["table/B"][:]) == [1.0, 10.0, 100.0]
        assert h5["table/outcome"].asstr()[2] == "pending"
        assert h5["table/A_1"].attrs["units"] == "L"


def test_gather_names_a_damaged_task_and_tabulates_the_good_ones(tmp_path):
    _gathered(tmp_path)
    (tmp_path / "tasks" / "III-B1-bbbb.h5").write_bytes(b"run file of III-B1-bbbX")  # one byte
    table = gather(str(tmp_path))
    damaged, good = table.rows
    assert damaged["outcome"] == "damaged" and "checksum mismatch" in damaged["reason"]
    assert "A_1" not in damaged and good["A_1"] == 0.1 and good["outcome"] == "completed"


def _gathered(tmp_path):
    tasks = tmp_path / "tasks"
    tasks.mkdir()
    manifest = {"tasks": {}}
    for name, B in (("III-B10-aaaa", 10.0), ("III-B1-bbbb", 1.0)):
        image = f"run file of {name}".encode()
        summary = _summary(name, B)
        summary["parameters"].update(N=12, pin_separation=False, rtol=None, force=None,
                                     integrator="implicit", dt=None)
        (tasks / f"{name}.json").write_text(json.dumps(seal(summary, image)))
        (tasks / f"{name}.h5").write_bytes(image)
        manifest["tasks"][name[-4:]] = {"name": name, "parameters": summary["parameters"]}
    (tmp_path / "sweep.json").write_text(json.dumps(manifest))
    return gather(str(tmp_path))


def test_parameters_are_the_resolved_values_never_none(tmp_path):
    table = _gathered(tmp_path)
    row = table.rows[0]
    assert row["rtol"] == 1e-4 and row["force"] > 0 and row["dt"] is None
    text = (tmp_path / "results.csv").read_text()
    assert "none" not in text.lower().replace("oseen", "")
    units = dict(csv.reader(open(tmp_path / "results.units.csv")))
    assert units["A_1"] == "L" and units["v_x"] == "L/tau_c" and units["d"] == "L"


def test_the_table_reads_in_pandas_and_xarray(tmp_path):
    pandas = pytest.importorskip("pandas")
    table = _gathered(tmp_path)
    frame = pandas.read_csv(tmp_path / "results.csv")
    assert list(frame["B"]) == [1.0, 10.0] and frame["N"].dtype.kind == "i"
    assert frame["pin_separation"].dtype == bool and frame["A_1"].iloc[0] == 0.1
    assert table.to_pandas()["steps"].dtype.kind == "i"
    xarray = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    with xarray.open_dataset(tmp_path / "results.h5", engine="h5netcdf") as ds:
        assert ds["A_1"].dims == ("task",) and ds.sizes["task"] == 2
        assert list(ds["task"].values) == ["III-B1-bbbb", "III-B10-aaaa"]
        assert ds["A_1"].attrs["units"] == "L" and ds["outcome"].values[0] == "completed"
        assert ds["pin_separation"].dtype == bool and ds["N"].dtype.kind == "i"
        assert float(ds["rtol"][0]) == 1e-4
    ds = table.to_xarray()
    assert ds["v_x"].attrs["units"] == "L/tau_c" and ds.sizes["task"] == 2

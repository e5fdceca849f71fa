"""The results table: generic columns from run summaries, CSV and HDF5 that plain tools read."""
import csv
import json

import h5py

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
    tasks = tmp_path / "tasks"
    tasks.mkdir()
    manifest = {"tasks": {}}
    for name, B in (("III-B10-aaaa", 10.0), ("III-B1-bbbb", 1.0)):
        image = f"run file of {name}".encode()
        (tasks / f"{name}.json").write_text(json.dumps(seal(_summary(name, B), image)))
        (tasks / f"{name}.h5").write_bytes(image)
        manifest["tasks"][name[-4:]] = {"name": name, "parameters": {"scene": "III", "B": B}}
    (tasks / "III-B1-bbbb.h5").write_bytes(b"run file of III-B1-bbbX")  # one flipped byte
    (tmp_path / "sweep.json").write_text(json.dumps(manifest))
    table = gather(str(tmp_path))
    damaged, good = table.rows
    assert damaged["outcome"] == "damaged" and "checksum mismatch" in damaged["reason"]
    assert "A_1" not in damaged and good["A_1"] == 0.1 and good["outcome"] == "completed"

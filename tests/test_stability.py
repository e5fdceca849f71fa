"""Stiff and extreme cases end with a classified outcome and no garbage (tools/stability.py
runs the longer list: make stability)."""
import pytest

from filsed_mpi.tools.stability import run_case

FAST_CASES = [
    # label, options, allowed outcomes, maximum steps
    ("stiff rod", dict(scene="single", B=1e-3, t_end=5.0), {"completed"}, 1000),
    ("N=120", dict(scene="single", B=100.0, t_end=0.5, N=120), {"completed"}, 1000),
    ("floppy, folds onto itself", dict(scene="single", B=1e5, t_end=10.0), {"collide"}, 2000),
    ("floppy rpy", dict(scene="single", B=1e4, t_end=10.0, mobility="rpy"), {"completed"}, 2000),
    ("II touching, rpy", dict(scene="II", B=100.0, d=0.05, t_end=5.0, mobility="rpy"),
     {"collide"}, 2000),
    ("III approach to contact", dict(scene="III", B=1.0, d=0.2, t_end=5.0), {"collide"}, 2000),
    ("III past contact with repulsion",
     dict(scene="III", B=1.0, d=0.2, t_end=1.5, contact="repel"), {"completed"}, 5000),
]


def assert_clean(row):
    assert row["finite"]
    assert row["max_bond_error"] < 1e-10
    assert row["bending_energy_over_FeL"] < 0.1  # bounded: far below the work of the field


@pytest.mark.parametrize("label,options,outcomes,max_steps", FAST_CASES,
                         ids=[case[0] for case in FAST_CASES])
def test_extreme_case_ends_cleanly(label, options, outcomes, max_steps):
    row = run_case(label, options)
    assert row["outcome"] in outcomes, row["reason"]
    assert row["steps"] <= max_steps
    assert_clean(row)


def test_oseen_floppy_filament_fails_with_a_diagnosis():
    """Oseen's tension matrix turns singular as a floppy filament folds (docs/model.md §2: M is
    indefinite): tensions and bead speeds diverge in finite time, the step collapses, and the
    run must stop with that reason and its last good state, not with garbage."""
    row = run_case("floppy, oseen", dict(scene="single", B=1e4, t_end=10.0))
    assert row["outcome"] == "failed"
    assert "tension matrix" in row["reason"] and "rpy" in row["reason"]
    assert_clean(row)


def test_oseen_pair_at_touching_distance_ends_classified():
    row = run_case("II touching, oseen", dict(scene="II", B=100.0, d=0.05, t_end=5.0))
    assert row["outcome"] in ("collide", "failed")
    assert_clean(row)

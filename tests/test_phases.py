"""Scene-III outcomes and the B*(d) bisection (filsed_mpi.analysis.phases) on analytic
trajectories."""
import math

import numpy as np
import pytest

from filsed_mpi.analysis.phases import (NonMonotoneError, PhaseThresholds, bisect_threshold,
                                        classify_pair, next_points, threshold_bracket,
                                        turning_points)

T = np.linspace(0.0, 20.0, 201)   # tau_c, output every 0.1 tau_c
L_PAIR = 1.0                      # com distance minus the gap: d = 0.5 starts at 1.5 L


def trajectory(com, t=T, tilt=None):
    """Series of a symmetric pair from a com-distance curve: v_x = -d(com)/dt."""
    v_x = -np.gradient(com, t)
    separation = com - L_PAIR
    if tilt is None:
        tilt = 0.05 * (1.0 - np.exp(-t))
    return dict(t=t, com_separation=com, separation=separation,
                tilt=np.column_stack([-tilt, tilt]), v_x=v_x)


def test_linear_approach_to_contact_and_collision_flag():
    t = np.linspace(0.0, 9.0, 91)
    com = 1.5 - 0.05 * t                       # gap 0.5 -> 0.05 L
    series = trajectory(com, t)
    assert classify_pair(**series).outcome == "approach"
    assert classify_pair(**series, run_outcome="collide").outcome == "collide"
    # contact seen in the series itself (run with steric repulsion that went on)
    near = dict(series, separation=np.maximum(series["separation"], 0.0) - 0.02)
    result = classify_pair(**near, thresholds=PhaseThresholds(contact_distance=1 / 29))
    assert result.outcome == "collide"


def test_separation_after_an_approaching_transient():
    # the B = 1000, d = 0.5 run: com distance first drops by ~0.04 L, then grows ~0.02 L/tau_c
    com = 1.5 - 0.06 * (1.0 - np.exp(-T)) + 0.02 * T * (1.0 - np.exp(-T / 2))
    result = classify_pair(**trajectory(com))
    assert result.outcome == "separate"
    assert result.drift > 0 and result.v_x_mean < 0
    assert result.reversals["v_x"] == 0       # the early sign change is outside the tail


def test_oscillation_is_unsteady():
    com = 1.5 + 0.05 * np.sin(2 * np.pi * T / 3.0)
    result = classify_pair(**trajectory(com))
    assert result.outcome == "unsteady"
    assert result.reversals["v_x"] >= 2


def test_tilt_oscillation_with_monotone_drift_is_unsteady():
    com = 1.5 + 0.02 * T
    wobble = 0.1 * np.sin(2 * np.pi * T / 4.0)
    result = classify_pair(**trajectory(com, tilt=wobble))
    assert result.outcome == "unsteady"
    assert result.reversals["tilt_1"] >= 2 and result.reversals["com_separation"] == 0


def test_noisy_drifts_and_pure_noise():
    rng = np.random.default_rng(11)
    noise = 0.002 * rng.standard_normal(T.size)
    v_noise = 0.002 * rng.standard_normal(T.size)
    # slow approach: 0.1 L over the tail against 2e-3 L noise (v_x given directly, noisy)
    slow = trajectory(1.5 - 0.01 * T + noise)
    slow["v_x"] = 0.01 + v_noise
    assert classify_pair(**slow).outcome == "approach"
    # noise alone: no drift, and no oscillation counted from noise
    flat = trajectory(1.5 + noise)
    flat["v_x"] = v_noise
    result = classify_pair(**flat)
    assert result.outcome == "undecided"
    assert max(result.reversals.values()) < 2
    # borderline: a drift 3x below its noise-limited resolution stays undecided
    faint = trajectory(1.5 + 2e-5 * T + noise)
    faint["v_x"] = v_noise
    assert classify_pair(**faint).outcome == "undecided"


def test_deterministic_creep_below_the_relative_floor_is_undecided():
    # smooth, hence 'significant', but 1e-4 L over the tail: not a separation
    result = classify_pair(**trajectory(1.5 + 1e-5 * T))
    assert result.outcome == "undecided"


def test_v_x_contradicting_the_drift_is_undecided_and_failures_and_short_runs():
    series = trajectory(1.5 - 0.02 * T)
    series["v_x"] = -series["v_x"]
    assert classify_pair(**series).outcome == "undecided"
    assert classify_pair(**trajectory(1.5 - 0.02 * T), run_outcome="failed").outcome == \
        "undecided"
    short = trajectory(1.5 - 0.02 * T[:10], t=T[:10])
    result = classify_pair(**short)
    assert result.outcome == "undecided" and "samples" in result.reason


def test_turning_points_with_hysteresis():
    assert turning_points([0, 1, 2, 3], 0.5) == 0
    assert turning_points([0, 1, 0, 1, 0], 0.5) == 3
    assert turning_points([0, 1, 0.8, 1.2, 0], 0.5) == 1   # the 0.2 dip is inside the band


# ------------------------------------------------------------------------------- bisection

def expected_evaluations(B_lo, B_hi, tol):
    """Two ends plus ceil(log2(ln(B_hi/B_lo) / ln(1 + tol))) bisections."""
    return 2 + math.ceil(math.log2(math.log(B_hi / B_lo) / math.log1p(tol)))


@pytest.mark.parametrize("B_star", [12.0, 137.0, 420.0, 999.0])
def test_bisection_finds_a_known_threshold(B_star):
    def classify(B):
        return "collide" if B < B_star else "separate"
    bracket, evaluations = bisect_threshold(classify, 10.0, 1000.0, tol=0.05)
    assert bracket.resolved and bracket.monotone
    assert bracket.lo < B_star <= bracket.hi
    assert bracket.hi / bracket.lo <= 1.05
    assert len(evaluations) == expected_evaluations(10.0, 1000.0, 0.05)
    assert bracket.estimate == pytest.approx(B_star, rel=0.05)


def test_bisection_expands_an_open_bracket_within_bounds():
    bracket, evaluations = bisect_threshold(
        lambda B: "approach" if B < 3000.0 else "separate", 10.0, 20.0, tol=0.1,
        bounds=(1.0, 1e5))
    assert bracket.resolved and bracket.lo < 3000.0 <= bracket.hi
    assert next_points({10.0: "approach"}, bounds=(None, 100.0), n=3) == [40.0]
    assert next_points({10.0: "separate"}, n=2) == [2.5, 0.625]


def test_parallel_runner_loop_with_pending_points():
    # a runner with 3 free ranks: propose, "run" a round, repeat
    B_star, known = 137.0, {10.0: "approach", 1000.0: "separate"}
    rounds = 0
    while True:
        batch = next_points(known, 0.05, n=3)
        if not batch:
            break
        assert len(set(batch)) == len(batch)
        known.update({B: ("approach" if B < B_star else "separate") for B in batch})
        rounds += 1
    bracket = threshold_bracket(known, 0.05)
    assert bracket.resolved and bracket.lo < B_star <= bracket.hi
    assert rounds < expected_evaluations(10.0, 1000.0, 0.05) - 2   # 4-section beats bisection
    # points handed out are not proposed again
    first = next_points({10.0: "approach", 1000.0: "separate"}, n=1)
    again = next_points({10.0: "approach", 1000.0: "separate"}, n=1, pending=first)
    assert first == [100.0] and again[0] != 100.0


def test_non_monotone_results_are_reported():
    known = [(10.0, "approach"), (50.0, "separate"), (100.0, "approach"),
             (1000.0, "separate"), (500.0, "unsteady")]
    bracket = threshold_bracket(known)
    assert not bracket.monotone
    assert bracket.inversions == ((50.0, "separate", 100.0, "approach"),)
    assert bracket.brackets == ((10.0, 50.0), (100.0, 1000.0))
    assert bracket.unclassified == ((500.0, "unsteady"),)
    proposals = next_points(known, n=2)
    assert 10.0 < proposals[0] < 50.0 or 100.0 < proposals[0] < 1000.0
    assert all(abs(math.log(B / 500.0)) > 1e-9 for B in proposals)
    with pytest.raises(NonMonotoneError, match="inversions"):
        threshold_bracket(known, strict=True)
    # the same B twice with both outcomes
    conflicting = threshold_bracket([(10.0, "approach"), (10.0, "separate"), (20.0, "separate")])
    assert conflicting.conflicts == (10.0,) and not conflicting.monotone


def test_unclassified_point_inside_a_bracket_stops_refinement_cleanly():
    known = {100.0: "approach", 110.0: "separate", 104.8: "unsteady"}
    assert next_points(known, tol=0.05) == []
    assert not threshold_bracket(known, tol=0.05).resolved


def test_no_result_on_either_side_is_an_error():
    with pytest.raises(ValueError, match="at least one result"):
        next_points({})
    with pytest.raises(ValueError, match="at least one result"):
        next_points({100.0: "undecided"})


def test_classifications_plug_into_the_bisection():
    def run_and_classify(B):
        # fake runner: approach below 200, separation above, as trajectories
        rate = -0.02 if B < 200.0 else 0.02
        return classify_pair(**trajectory(1.5 + rate * T))
    bracket, _ = bisect_threshold(run_and_classify, 10.0, 1000.0, tol=0.1)
    assert bracket.lo < 200.0 <= bracket.hi


# --- rule 4' (PhaseThresholds.fit_sigmas, phases.CONVERGING): the late-time slope ----------

def _ar1_noise(rng, n, sigma, rho):
    e = np.empty(n)
    e[0] = rng.normal(0.0, sigma)
    for i in range(1, n):
        e[i] = rho * e[i - 1] + rng.normal(0.0, sigma * math.sqrt(1.0 - rho * rho))
    return e


def test_late_drift_white_noise_standard_error():
    from filsed_mpi.analysis.phases import late_drift
    rng = np.random.default_rng(1)
    slopes, ses = [], []
    for _ in range(200):
        y = 2.0 + 1e-3 * T + rng.normal(0.0, 1e-3, T.size)
        m, se, n_eff = late_drift(T, y)
        slopes.append(m)
        ses.append(se)
    # the estimate is unbiased and its standard error matches the scatter within 20%
    assert abs(np.mean(slopes) - 1e-3) < 3 * np.std(slopes) / math.sqrt(200)
    assert np.std(slopes) == pytest.approx(np.mean(ses), rel=0.2)


def test_late_drift_correlated_noise_is_not_overconfident():
    from filsed_mpi.analysis.phases import late_drift
    rng = np.random.default_rng(2)
    z = []
    for _ in range(200):
        y = 2.0 + _ar1_noise(rng, T.size, 1e-3, 0.9)    # zero drift, correlated noise
        m, se, n_eff = late_drift(T, y)
        assert n_eff < T.size / 5
        z.append(m / se)
    # with the correlation accounted for, |m|/se stays of order 1 (naive se: ~ 4x larger z)
    assert np.std(z) < 1.5
    assert np.mean(np.abs(z) > 5.0) == 0.0


def test_converging_rule_decides_a_slow_steady_drift():
    from filsed_mpi.analysis.phases import CONVERGING
    rng = np.random.default_rng(3)
    for sign, expected in ((+1, "separate"), (-1, "approach")):
        # the d = 1, B = 245 run: a transient, then a steady drift of 5.5e-4 L/tau_c, 0.0055 L
        # over the tail: under rule 4's 0.5% floor (undecided), significant under rule 4'
        com = 2.0 - 0.06 * (1.0 - np.exp(-T / 1.5)) + sign * 5.5e-4 * T
        com = com + rng.normal(0.0, 1e-6, T.size)
        series = trajectory(com)
        assert classify_pair(**series).outcome == "undecided"
        assert classify_pair(**series, thresholds=CONVERGING).outcome == expected


def test_converging_rule_leaves_zero_drift_undecided():
    from filsed_mpi.analysis.phases import CONVERGING
    rng = np.random.default_rng(4)
    undecided = 0
    for _ in range(50):
        com = 2.0 + _ar1_noise(rng, T.size, 1e-4, 0.8)
        series = trajectory(com)
        undecided += classify_pair(**series, thresholds=CONVERGING).outcome == "undecided"
    assert undecided == 50


def test_converging_rule_curving_tail_is_undecided():
    from filsed_mpi.analysis.phases import CONVERGING
    # the tail still turns (a parabola with its vertex inside the tail): its linear slope is
    # small against what the curvature can fake, so no sign is claimed
    com = 2.0 + 1e-4 * (T - 16.0) ** 2
    assert classify_pair(**trajectory(com), thresholds=CONVERGING).outcome == "undecided"

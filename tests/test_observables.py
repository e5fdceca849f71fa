"""Observables on synthetic chains whose answers are known."""
import numpy as np
import pytest

from filsed_mpi.simulation.observables import deformation_asymmetry, tilt_angle, tilt_rate


def chain_from_curve(x_of_s, z_of_s, N=31):
    s = np.linspace(0.0, 1.0, N)
    return np.column_stack([x_of_s(s), np.zeros(N), z_of_s(s)])


def parabola(lowest_at, depth=0.1, N=31):
    """Chain along x in [0, 1] with z = depth * ((x - lowest_at)^2), lowest point known."""
    return chain_from_curve(lambda s: s, lambda s: depth * (s - lowest_at) ** 2, N)


def test_symmetric_bend_has_zero_asymmetry():
    assert deformation_asymmetry(parabola(0.5), 1.0) == pytest.approx(0.0, abs=1e-12)


def skewed_arch(gamma, N):
    """Ends level (z = 0 at s = 0, 1), lowest point at s = 2**(-1/gamma): z = -sin(pi s^gamma)."""
    return chain_from_curve(lambda s: s, lambda s: -0.1 * np.sin(np.pi * s**gamma), N)


@pytest.mark.parametrize("gamma", [0.7, 1.0, 1.4, 2.0])
def test_asymmetry_locates_the_lowest_point_between_beads(gamma):
    # Delta_1 = x_low, Delta_N = 1 - x_low  =>  D = 2 x_low - 1
    expected = 2 * 2 ** (-1 / gamma) - 1
    errors = [abs(deformation_asymmetry(skewed_arch(gamma, N), 1.0) - expected)
              for N in (31, 121)]
    # the parabola through three beads finds the vertex to O(b^2): 16x smaller at 4x the beads
    assert errors[0] < 5e-3
    assert errors[1] < errors[0] / 10 or errors[1] < 1e-12


def test_asymmetry_is_continuous_where_the_lowest_bead_jumps():
    positions = np.linspace(0.3, 0.7, 401)
    D = np.array([deformation_asymmetry(parabola(p), 1.0) for p in positions])
    # the lowest bead changes every 1/30 of the sweep: steps of ~b/L would show up here
    assert np.abs(np.diff(D)).max() < 2 * (positions[1] - positions[0]) * 1.01


def test_rigid_tilt_is_reported_separately_from_bending():
    chain = parabola(0.5)
    angle = 0.3
    rotation = np.array([[np.cos(angle), 0, -np.sin(angle)], [0, 1, 0],
                         [np.sin(angle), 0, np.cos(angle)]])
    tilted = chain @ rotation.T
    assert tilt_angle(tilted) == pytest.approx(angle, abs=1e-12)
    # literally (lowest bead of the tilted chain = its first bead) D would be pinned at +-1
    assert deformation_asymmetry(tilted, 1.0) == pytest.approx(0.0, abs=1e-12)


def test_tilt_rate_of_a_rigid_rotation():
    chain = parabola(0.4)
    omega = 0.7
    centre = chain.mean(0)
    # velocity of a rotation about y: d(theta)/dt = omega with theta = atan2(z, x)
    relative = chain - centre
    velocity = omega * np.column_stack([-relative[:, 2], np.zeros(len(chain)), relative[:, 0]])
    assert tilt_rate(chain, velocity) == pytest.approx(omega, rel=1e-12)

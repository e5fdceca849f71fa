"""Both integrators over short runs: conservation, symmetries, limits, mutual agreement."""
import numpy as np
import pytest

from filsed_mpi.simulation.config import ConfigError, SimulationConfig
from filsed_mpi.simulation.solver import Simulation

PAPER_MASS = np.pi / (2 * 30**3)
TWO_FILAMENT_SCENES = [("I", 0.2), ("II", 0.2), ("III", 0.2)]
ALL_SCENES = [("single", None)] + TWO_FILAMENT_SCENES


def run(**options):
    simulation = Simulation(SimulationConfig(**options))
    report = simulation.run()
    assert report.outcome == "completed", report.reason
    return simulation


@pytest.mark.parametrize("scene,d", ALL_SCENES)
def test_implicit_conserves_bond_lengths_and_symmetry(scene, d):
    simulation = run(scene=scene, d=d, B=200.0, t_end=1.0, dt=0.02, output_interval=0.1)
    assert simulation.report.max_bond_error < 1e-10
    r = simulation.integrator.positions.reshape(-1, 30, 3)
    series = simulation.series.arrays()
    assert series["A"][-1].min() > 0.05  # the filaments did bend: symmetry is not trivial
    scale = np.abs(r).max()
    if scene in ("single", "II"):
        # mirror x -> -x of every filament about its own centre
        assert np.abs(series["D"]).max() < 1e-9
        mirrored = r[:, ::-1] * np.array([-1, 1, 1])
        np.testing.assert_allclose(r - r.mean(1, keepdims=True),
                                   mirrored - mirrored.mean(1, keepdims=True),
                                   atol=1e-12 * scale)
    if scene == "I":
        # filament 2 is filament 1 mirrored through the plane y = 0
        np.testing.assert_allclose(r[1], r[0] * np.array([1, -1, 1]), atol=1e-12 * scale)
    if scene == "III":
        # filament 2 is filament 1 mirrored through the plane x = 0 (the gap's centre)
        np.testing.assert_allclose(r[1], r[0][::-1] * np.array([-1, 1, 1]), atol=1e-12 * scale)
        assert series["D"][-1, 0] == pytest.approx(-series["D"][-1, 1], abs=1e-10)
        assert abs(series["D"][-1, 0]) > 1e-4  # scene III breaks the mirror: D != 0


@pytest.mark.parametrize("scene,d", [("single", None), ("III", 0.2)])
def test_inertial_conserves_bond_lengths(scene, d):
    simulation = run(scene=scene, d=d, B=100.0, t_end=0.005, integrator="inertial",
                     output_interval=0.005)
    assert simulation.report.steps == 5000
    assert simulation.report.max_bond_error < 1e-10


def test_free_draining_sediments_at_F_over_N_gamma0_without_bending():
    simulation = run(scene="single", B=1000.0, mobility="none", t_end=1.0, dt=0.05)
    system = simulation.system
    v = simulation.series.arrays()["v"][:, 0]
    np.testing.assert_allclose(v * system.velocity_unit, system.free_draining_velocity,
                               rtol=1e-12)
    assert simulation.series.arrays()["A"].max() < 1e-12


def test_oseen_filament_bends_centre_leading():
    simulation = run(scene="single", B=100.0, t_end=1.0, dt=0.02)
    z = simulation.integrator.positions[:, 2]
    assert np.argmin(z) in (14, 15)  # the centre is lowest
    assert z[0] == z.max() or z[-1] == z.max()  # the ends trail
    assert simulation.series.arrays()["A"][-1, 0] > 0.05


def test_steady_amplitude_grows_linearly_with_small_B():
    """docs/model.md §7: A ~ B for B < 50. At B <= 2 the nonlinearity is O(A^2) ~ 1e-6 relative."""
    amplitudes = []
    for B in (0.5, 1.0, 2.0):
        # relaxation time of the slowest bending mode is about B/500 tau_c: 0.05 is steady
        simulation = run(scene="single", B=B, t_end=0.05, dt=5e-4, output_interval=0.01)
        amplitudes.append(simulation.series.arrays()["A"][-1, 0])
    slopes = np.array(amplitudes) / np.array([0.5, 1.0, 2.0])
    np.testing.assert_allclose(slopes, slopes[0], rtol=1e-3)


@pytest.mark.parametrize("scene,d", ALL_SCENES)
def test_integrators_agree_after_the_inertial_transient(scene, d):
    """The paper's MD and the overdamped scheme differ by the inertial lag.

    After the transient every bead of the MD run trails the overdamped one by its velocity
    times ``m/gamma0`` (1.2e-5 tau_c here), so positions agree within a small multiple of
    ``(m/gamma0) max|v|``, and the difference falls in proportion when the mass is divided by 4.
    The implicit run uses dt = 1e-4 (BDF2 error far below the lag).
    """
    T = 0.01
    implicit = run(scene=scene, d=d, B=100.0, t_end=T, dt=1e-4, output_interval=T)
    differences = []
    for mass in (PAPER_MASS, PAPER_MASS / 4):
        inertial = run(scene=scene, d=d, B=100.0, t_end=T, integrator="inertial",
                       bead_mass=mass, output_interval=T)
        speed = np.abs(implicit.integrator.velocities()).max()
        lag = mass / implicit.system.gamma0 * speed
        difference = np.abs(inertial.integrator.positions - implicit.integrator.positions).max()
        assert difference < 2.0 * lag
        # velocities relax to the overdamped ones; A lags by (m/gamma0) dA/dt ~ (m/gamma0) A/T
        a_md, a_od = inertial.series.arrays()["A"][-1], implicit.series.arrays()["A"][-1]
        np.testing.assert_allclose(a_md, a_od, rtol=2.0 * mass / implicit.system.gamma0 / T)
        v_md, v_od = inertial.series.arrays()["v"][-1], implicit.series.arrays()["v"][-1]
        np.testing.assert_allclose(v_md, v_od, rtol=1e-5)
        differences.append(difference)
    assert differences[0] / differences[1] > 3.0


def test_pinned_separation_holds_the_centres_of_mass():
    """The pinned pair keeps the vector between its centres of mass (1.3 L along x), where the
    free pair closes to 1.2 L in 1 tau_c; the pinned filaments still turn (omega = -+0.12)."""
    options = dict(scene="III", d=0.3, B=10.0, t_end=1.0, dt=0.02)
    pinned = run(**options, pin_separation=True)
    np.testing.assert_allclose(pinned.series.arrays()["com_separation"], 1.3, rtol=1e-12)
    centres = pinned.integrator.absolute_positions.reshape(2, -1, 3).mean(axis=1)
    np.testing.assert_allclose(centres[1] - centres[0], [1.3, 0.0, 0.0], rtol=0, atol=1e-12)
    assert run(**options).series.arrays()["com_separation"][-1] < 1.25  # what the pin holds
    omega = pinned.series.arrays()["omega"][-1]
    assert omega[0] < -0.05 and omega[1] > 0.05  # still free to rotate, in mirror image


def test_pinned_separation_inertial():
    simulation = run(scene="III", d=0.3, B=10.0, t_end=0.002, integrator="inertial",
                     pin_separation=True, output_interval=0.002)
    np.testing.assert_allclose(simulation.series.arrays()["com_separation"], 1.3, rtol=1e-10)
    assert simulation.report.max_bond_error < 1e-10


def test_close_pair_collides_and_reports_contact():
    simulation = Simulation(SimulationConfig(scene="II", d=0.05, B=1000.0, t_end=20.0,
                                             dt=0.02))
    report = simulation.run()
    assert report.outcome == "collide"
    assert 0 < report.contact_time < 20.0
    assert np.all(np.isfinite(simulation.integrator.positions))


def test_long_fall_keeps_bonds_exact_in_a_moving_frame():
    """After falling ~24 L the bond lengths are still at round-off (frame follows the beads)."""
    simulation = run(scene="single", B=1000.0, t_end=20.0, dt=0.05, output_interval=1.0)
    assert simulation.report.max_bond_error < 1e-12
    fallen = -simulation.integrator.absolute_positions[:, 2].mean()
    assert fallen > 20.0
    assert np.abs(simulation.integrator.positions).max() < 2.0


@pytest.mark.parametrize("scene,d", [("I", 0.1), ("I", 1.0), ("III", 0.1), ("III", 1.0),
                                     ("II", 0.1), ("II", 1.0)])
def test_initial_velocity_is_isolated_plus_induced_bead_sum(scene, d):
    """At t = 0 the pair moves at v0 plus the Oseen bead sum of the other filament.

    In I and III the induced flow is purely along z, needs no tension, and the identity is exact.
    In II it has an x-profile that the tensions resist; they shift the induced part by 0.05% to
    0.5% (theory.py), so there the bound is 1% of the induced part.
    """
    from filsed_mpi.simulation import theory

    simulation = Simulation(SimulationConfig(scene=scene, d=d, B=10.0, t_end=0.01, dt=0.01))
    system = simulation.system
    u = simulation.integrator.velocities()
    upper = u[system.N:, 2].mean()  # filament 2 is the receiver B of theory.py
    isolated = -theory.isolated_rod_velocity_bead_sum(system.N, system.L, system.gamma0,
                                                      system.total_force)
    induced = theory.induced_velocity_bead_sum(scene, d, system.N, system.L, system.gamma0,
                                               system.total_force)
    if scene == "II":
        assert upper - isolated == pytest.approx(induced, rel=1e-2)
    else:
        assert upper - isolated == pytest.approx(induced, rel=1e-10)


@pytest.mark.parametrize("integrator,t_end,dt", [("implicit", 1.0, 0.02),
                                                 ("inertial", 0.002, None)])
def test_stopping_and_restoring_state_continues_bit_for_bit(integrator, t_end, dt):
    config = SimulationConfig(scene="III", d=0.3, B=50.0, t_end=t_end, dt=dt,
                              integrator=integrator)
    uninterrupted = Simulation(config)
    uninterrupted.run()
    first = Simulation(config, stop_iteration=37)
    assert first.run().outcome == "stopped"
    saved = {k: np.copy(v) for k, v in first.state().items()}
    resumed = Simulation(config)
    resumed.load_state(saved)
    assert resumed.run().outcome == "completed"
    np.testing.assert_array_equal(resumed.integrator.positions,
                                  uninterrupted.integrator.positions)
    for name, values in uninterrupted.series.arrays().items():
        np.testing.assert_array_equal(resumed.series.arrays()[name], values)
    assert resumed.report.steps == uninterrupted.report.steps


@pytest.mark.parametrize("order", [1, 2])
def test_implicit_converges_at_its_order_in_dt(order):
    """Errors against a fine reference fall by 2^order per halving of dt (observed 1.9-2.1 and
    3.8-4.1 on this case); 4 tau_c so the frame moves several times during the run."""
    def final(dt):
        simulation = Simulation(SimulationConfig(scene="III", d=1.0, B=200.0, t_end=4.0, dt=dt,
                                                 output_interval=0.2, order=order))
        assert simulation.run().outcome == "completed"
        arrays = simulation.series.arrays()
        return simulation.integrator.absolute_positions, arrays["A"][-1, 0], arrays["v"][-1, 0]

    reference = final(0.2 / 2**6)
    errors = []
    for dt in (0.1, 0.05, 0.025):
        positions, A, v = final(dt)
        errors.append([np.abs(positions - reference[0]).max(), abs(A - reference[1]),
                       abs(v - reference[2])])
    errors = np.array(errors)
    observed_order = np.log2(errors[:-1] / errors[1:])
    assert np.all(np.abs(observed_order - order) < 0.25), observed_order


def test_order_is_a_config_field_of_the_implicit_scheme_validated_once(monkeypatch):
    """``order`` reaches both integrators; other values, and a non-default order for the
    first-order schemes, are refused; ``Simulation`` validates once (``build`` does not)."""
    simulation = Simulation(SimulationConfig(scene="single", t_end=0.02, dt=0.01, order=1))
    assert simulation.integrator.order == simulation.shadow.integrator.order == 1
    assert simulation.order == 1 and simulation.error_denominator == 1.0
    for bad in (0, 3, 2.0, True):
        with pytest.raises(ConfigError) as error:
            SimulationConfig(order=bad).validate()
        assert error.value.field == "order"
    # unset is the default: BDF2, or first order for a noisy run (its steps are first order)
    assert SimulationConfig(order=None).order == 2
    assert SimulationConfig(order=None, kT=0.01, mobility="rpy", dt=1e-3).validate().order == 1
    with pytest.raises(ConfigError, match="order: kT > 0 takes first-order steps"):
        SimulationConfig(order=2, kT=0.01, mobility="rpy", dt=1e-3).validate()
    for integrator in ("inertial", "explicit"):
        with pytest.raises(ConfigError, match="order: is for the implicit scheme only"):
            SimulationConfig(integrator=integrator, order=1).validate()
        SimulationConfig(integrator=integrator).validate()  # the default is accepted
    calls = []
    validate = SimulationConfig.validate
    monkeypatch.setattr(SimulationConfig, "validate",
                        lambda self: calls.append(self) or validate(self))
    Simulation(SimulationConfig(scene="III", d=0.5, t_end=0.02))
    assert len(calls) == 1


def test_tilted_filament_turns_perpendicular_in_a_time_that_grows_like_1_over_B():
    """docs/model.md §7. A straight tilted rod does not turn at all (Stokes reversibility:
    omega = 0 at t = 0); it turns back as it bends, at a rate proportional to B at small B. Measured
    B t_1/e = 193.4, 193.4, 193.7 for B = 5, 10, 20 (216 at B = 100)."""
    products = []
    for B in (5.0, 10.0, 20.0):
        t_end = 400.0 / B
        simulation = run(scene="single", B=B, tilt=0.3, t_end=t_end, output_interval=t_end / 400)
        arrays = simulation.series.arrays()
        assert abs(arrays["omega"][0, 0]) < 1e-9
        assert arrays["tilt"][-1, 0] < 0.05
        first_below = np.nonzero(arrays["tilt"][:, 0] < 0.3 / np.e)[0][0]
        products.append(B * arrays["t"][first_below])
    np.testing.assert_allclose(products, products[0], rtol=0.02)


def test_explicit_baseline_agrees_with_the_implicit_scheme():
    """Forward Euler at 0.4 of its stability limit (9.3e-5 tau_c at B = 100) against BDF2:
    both first/second-order errors are far below 1e-5 L over 0.02 tau_c."""
    T = 0.02
    explicit = run(scene="single", B=100.0, t_end=T, integrator="explicit", dt=4e-5,
                   output_interval=T)
    implicit = run(scene="single", B=100.0, t_end=T, dt=1e-4, output_interval=T)
    difference = np.abs(explicit.integrator.positions - implicit.integrator.positions).max()
    assert difference < 1e-5
    assert explicit.report.max_bond_error < 1e-10

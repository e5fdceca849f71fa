"""Straight-rod theory (simulation.theory, docs/model.md §7): closed forms vs exact bead sums.

Every closed form is tested against quadrature and against the N -> infinity limit of the
exact Oseen bead sums; the paper's printed appendix (theory.APPENDIX) is tested against the same
limits at the end: printed-correct entries agree, the misprinted ones do not, their
corrections do. The tolerances come from the
error terms derived in the module docstring, as each comment says.
"""
import numpy as np
import pytest
from scipy import integrate

from filsed_mpi.simulation import theory as T
from filsed_mpi.model.mobility import OSEEN, mobility_matrix_reference
from filsed_mpi.simulation.system import FilamentSystem

L, GAMMA0, F = 1.0, 5.0, 1.0
DISTANCES = (0.1, 0.5, 1.0, 2.0)
NS = (30, 60, 120, 240)


def eta_of(N):
    """docs/model.md §1-2: a = b/2, eta = gamma0/(6 pi a); depends on N at fixed gamma0."""
    return GAMMA0 / (6.0 * np.pi * 0.5 * L / (N - 1))


def local_orders(errors):
    e = np.abs(np.asarray(errors))
    return np.log2(e[:-1] / e[1:])


# ---------------------------------------------------------------------------------------------
# Closed forms against direct quadrature (continuum, no beads)
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("geometry", T.GEOMETRIES)
@pytest.mark.parametrize("d", (0.1, 1.0))
def test_profile_matches_quadrature_of_kernel(geometry, d):
    """The profile closed forms equal the Oseen line integral. quad is good to ~1e-12."""
    f, eta = 0.7, 1.3
    s = np.array([-0.5, -0.21, 0.0, 0.33, 0.5]) * L
    pos_B = s[:, None] * T.rod_axis(geometry) + T.receiver_offset(geometry, d, L)
    closed = T.induced_velocity_profile_continuum(geometry, s, d, L, f, eta)
    for p, v in zip(pos_B, closed):
        for comp in range(3):
            def integrand(sp, comp=comp):
                r = p - sp * T.rod_axis(geometry)
                R = np.linalg.norm(r)
                e = r / R
                return (-f * (np.eye(3)[2] + e * e[2]) / (8 * np.pi * eta * R))[comp]
            ref = integrate.quad(integrand, -0.5 * L, 0.5 * L, epsabs=1e-13, epsrel=1e-12,
                                 limit=200)[0]
            assert v[comp] == pytest.approx(ref, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("geometry", T.GEOMETRIES)
@pytest.mark.parametrize("d", DISTANCES)
def test_mean_and_rotation_match_quadrature_of_profile(geometry, d):
    """Mean v_z, kinematic omega and the II strain rate are moments of the profile."""
    f, eta = 1.0, 1.0
    prof = lambda s, c: T.induced_velocity_profile_continuum(geometry, s, d, L, f, eta)[0, c]
    mean = integrate.quad(lambda s: prof(s, 2), -L / 2, L / 2, epsabs=1e-13)[0] / L
    assert T.induced_velocity_continuum(geometry, d, L, f, eta) == pytest.approx(mean, rel=1e-10)
    # omega = (12/L^3) int s n.v ds, n = (-t_z, 0, t_x): v_z for rods along x, -v_x along z
    normal = (lambda s: -prof(s, 0)) if geometry == "V" else (lambda s: prof(s, 2))
    om = 12 / L**3 * integrate.quad(lambda s: s * normal(s), -L / 2, L / 2, epsabs=1e-14)[0]
    assert T.induced_angular_velocity_continuum(geometry, d, L, f, eta) == pytest.approx(
        om, rel=1e-9, abs=1e-14)
    if geometry == "II":
        eps = 12 / L**3 * integrate.quad(lambda s: s * prof(s, 0), -L / 2, L / 2,
                                         epsabs=1e-14)[0]
        assert T.induced_strain_rate_continuum(d, L, f, eta) == pytest.approx(eps, rel=1e-9)


# ---------------------------------------------------------------------------------------------
# The bead sums are the project's Oseen model
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("geometry", T.GEOMETRIES)
def test_bead_profile_is_the_cross_block_of_the_project_mobility(geometry):
    N = 9
    a = 0.5 * L / (N - 1)
    pos = T.straight_pair_positions(geometry, 0.4, N, L)
    M = mobility_matrix_reference(pos, GAMMA0, a, OSEEN)
    F_A = np.zeros(3 * N)
    F_A[2::3] = -F / N
    ref = (M[3 * N:, :3 * N] @ F_A).reshape(N, 3)
    got = T.induced_velocity_profile_bead_sum(geometry, 0.4, N, L, GAMMA0, F)
    assert np.allclose(got, ref, rtol=1e-13, atol=1e-17)


def test_collinear_layout_puts_facing_end_beads_d_apart():
    pos = T.straight_pair_positions("III", 0.37, 30, L)
    assert pos[30, 0] - pos[29, 0] == pytest.approx(0.37, rel=1e-14)
    assert pos[30:, 0].mean() - pos[:30, 0].mean() == pytest.approx(L + 0.37, rel=1e-14)


# ---------------------------------------------------------------------------------------------
# Bead sum -> continuum: the error is the derived discretisation error
# ---------------------------------------------------------------------------------------------

def _velocity_errors(geometry, d):
    """Relative errors of the bead mean, and of the bead mean minus the derived C_1/N."""
    raw, rem = [], []
    for N in NS:
        eta = eta_of(N)
        vc = T.induced_velocity_continuum(geometry, d, L, F / L, eta)
        vb = T.induced_velocity_bead_sum(geometry, d, N, L, GAMMA0, F)
        c1 = T.bead_sum_end_correction(geometry, d, L, F / L, eta)
        raw.append((vb - vc) / vc)
        rem.append((vb - vc - c1 / N) / vc)
    return np.array(raw), np.array(rem)


@pytest.mark.parametrize("geometry", T.GEOMETRIES)
@pytest.mark.parametrize("d", DISTANCES)
def test_bead_mean_velocity_converges_at_first_order_with_derived_coefficient(geometry, d):
    raw, rem = _velocity_errors(geometry, d)
    # Agreement within the discretisation error. Equal weights 1/N on nodes that include the
    # ends give err = C_1/N + C_2/N^2 + ..., with C_1 the derived end correction. The second
    # term is (C_2/C_1)/N of the first. At N = 30 it is largest where the kernel is sharpest
    # (III, d = 0.1 ~ 3b, facing ends): 12% measured, below 6% elsewhere. So
    # |err| <= 1.15 |C_1|/N at every N >= 30, and the sign is that of C_1.
    c1_rel = np.array([T.bead_sum_end_correction(geometry, d, L, F / L, eta_of(N))
                       / T.induced_velocity_continuum(geometry, d, L, F / L, eta_of(N)) / N
                       for N in NS])
    assert np.all(np.abs(raw) <= 1.15 * np.abs(c1_rel))
    assert np.all(np.sign(raw) == np.sign(c1_rel))
    # Raw error: local order 1 + O(1/N). Between 120 and 240 the O(N^-2) share is below 3%,
    # so the order is within 0.05 of 1.
    assert abs(local_orders(raw)[-1] - 1.0) < 0.05
    # Without the derived C_1/N what is left is second order: local order 2 + O(1/N). The
    # measured deviation is below 0.16 at N = 30 and falls as 1/N, so it is below 0.05 for
    # the last step.
    assert abs(local_orders(rem)[-1] - 2.0) < 0.05
    assert np.all(local_orders(rem) > 1.8)


def test_bead_velocity_numbers_at_N30_are_the_reported_ones():
    """Guards the report's table. The bead sum is exact arithmetic, so rel 1e-10."""
    table = {("I", 0.1): -0.018739, ("II", 0.1): -0.021860, ("III", 0.1): 0.026961,
             ("I", 2.0): -0.001272, ("II", 2.0): -0.002423, ("III", 2.0): 0.001379}
    for (geo, d), rel in table.items():
        eta = eta_of(30)
        vb = T.induced_velocity_bead_sum(geo, d, 30, L, GAMMA0, F)
        vc = T.induced_velocity_continuum(geo, d, L, F / L, eta)
        assert (vb - vc) / vc == pytest.approx(rel, abs=1e-6)


@pytest.mark.parametrize("geometry", ("III", "V"))
@pytest.mark.parametrize("d", DISTANCES)
def test_bead_angular_velocity_converges_at_first_order(geometry, d):
    w = {}
    for N in NS + (480,):
        w[N] = T.induced_angular_velocity_bead_sum(geometry, d, N, L, GAMMA0, F) * eta_of(N)
    wc = T.induced_angular_velocity_continuum(geometry, d, L, F / L, 1.0)
    raw = np.array([w[N] - wc for N in NS]) / wc
    assert np.all(np.sign(raw) == np.sign(raw[0]))
    # Same end-weight argument as for the mean: err = C/N + O(N^-2). Order within 0.05 of 1
    # for the last step (measured: 1.022 at worst).
    assert abs(local_orders(raw)[-1] - 1.0) < 0.05
    # Richardson 2 w_2N - w_N removes C/N and leaves O(N^-2): order 2 +- 0.15 at every step
    # (the next term changes the local order by O(1/N); measured 1.96-2.10).
    rich = np.array([2 * w[2 * N] - w[N] - wc for N in NS]) / wc
    assert np.all(np.abs(local_orders(rich) - 2.0) < 0.15)
    # and the extrapolated value agrees to 1e-4 (measured 6e-5 at worst for N = 240/480)
    assert abs(rich[-1]) < 1e-4


def test_strain_rate_in_II_from_beads_converges():
    """II's odd v_x profile: least-squares slope of the bead v_x -> continuum, first order."""
    d = 0.5
    errs = []
    for N in NS:
        v = T.induced_velocity_profile_bead_sum("II", d, N, L, GAMMA0, F)
        s = np.linspace(-L / 2, L / 2, N)
        eps_b = s @ v[:, 0] / (s @ s)
        eps_c = T.induced_strain_rate_continuum(d, L, F / L, eta_of(N))
        errs.append((eps_b - eps_c) / eps_c)
    assert abs(local_orders(errs)[-1] - 1.0) < 0.05


# ---------------------------------------------------------------------------------------------
# Asymptotic limits (continuum)
# ---------------------------------------------------------------------------------------------

# ex = lead (1 + c1 L^2/D^2 + c2 L^4/D^4 + ...): c1, c2 from the series in the module docstring
FAR_VELOCITY = {"I": (-1 / 12, 1 / 40), "II": (-1 / 6, 3 / 40), "III": (1 / 6, 1 / 15),
                "V": (1 / 12, -3 / 40)}
FAR_OMEGA = {"III": (2 / 5, 3 / 14), "V": (-3 / 5, 45 / 112)}


@pytest.mark.parametrize("geometry", T.GEOMETRIES)
def test_far_field_velocity_is_the_point_force(geometry):
    c1, c2 = FAR_VELOCITY[geometry]
    f, eta = F / L, 1.0
    for d in (10.0, 20.0, 40.0):
        D = L + d if geometry == "III" else d
        ex = T.induced_velocity_continuum(geometry, d, L, f, eta)
        lead = T.induced_velocity_asymptotic(geometry, d, L, f, eta, "far", corrected=False)
        corr = T.induced_velocity_asymptotic(geometry, d, L, f, eta, "far", corrected=True)
        point = (-F / (4 * np.pi * eta * D) if geometry == "II"
                 else -F / (8 * np.pi * eta * D))
        assert lead == pytest.approx(point, rel=1e-15)
        # (lead/ex - 1) D^2 = -c1 + (c1^2 - c2) L^2/D^2 + ...: the |c1^2 - c2| <= 0.1 term,
        # with room for higher orders, stays below 0.5 L^2/D^2
        assert abs((lead / ex - 1) * D**2 / L**2 + c1) < 0.5 * L**2 / D**2
        # (corr/ex - 1) D^4 = -c2 + O(L^2/D^2); next coefficient O(1), so bound 4 L^2/D^2
        assert abs((corr / ex - 1) * D**4 / L**4 + c2) < 4 * L**2 / D**2


@pytest.mark.parametrize("geometry", ("III", "V"))
def test_far_field_angular_velocity_goes_as_d_minus_2(geometry):
    c1, c2 = FAR_OMEGA[geometry]
    f, eta = F / L, 1.0
    for d in (10.0, 20.0):
        D = L + d if geometry == "III" else d
        ex = T.induced_angular_velocity_continuum(geometry, d, L, f, eta)
        lead = T.induced_angular_velocity_asymptotic(geometry, d, L, f, eta, "far", False)
        corr = T.induced_angular_velocity_asymptotic(geometry, d, L, f, eta, "far", True)
        assert lead == pytest.approx(F / (8 * np.pi * eta * D**2), rel=1e-15)
        assert abs((lead / ex - 1) * D**2 / L**2 + c1) < 1.0 * L**2 / D**2
        assert abs((corr / ex - 1) * D**4 / L**4 + c2) < 4 * L**2 / D**2


# near: ex - near = k (F/(8 pi eta L)) x^2 + O(x^3), x = d/L, with k from the expansions
NEAR_VELOCITY_K = {"I": 0.5, "II": -0.5, "III": 0.75, "V": 2.0}


@pytest.mark.parametrize("geometry", T.GEOMETRIES)
def test_near_field_velocity(geometry):
    f, eta = F / L, 1.0
    unit = F / (8 * np.pi * eta * L)
    for x in (1e-2, 1e-3):
        d = x * L
        ex = T.induced_velocity_continuum(geometry, d, L, f, eta)
        near = T.induced_velocity_asymptotic(geometry, d, L, f, eta, "near")
        # next term O(x^3) (III) or O(x^4); coefficients O(1), so within 3x of k
        assert abs((ex - near) / (unit * x**2) - NEAR_VELOCITY_K[geometry]) < 3 * x


def test_small_d_logarithm_in_I_II_but_finite_collinear():
    f, eta = F / L, 1.0
    unit = F / (4 * np.pi * eta * L)
    for geo in ("I", "II"):
        v1, v2 = (T.induced_velocity_continuum(geo, d, L, f, eta) for d in (1e-3, 1e-4))
        # the ln(2L/d) coefficient is exactly -F/(4 pi eta L); remainder O(d/L)
        assert (v2 - v1) / (-unit * np.log(10.0)) == pytest.approx(1.0, abs=2e-3)
    v0 = T.induced_velocity_continuum("III", 1e-12, L, f, eta)
    assert v0 == pytest.approx(-np.log(2) * unit, rel=1e-9)


def test_near_field_angular_velocity():
    f, eta = F / L, 1.0
    # III: omega(0) = 3F(ln2 - 1/2)/(2 pi eta L^2); the remainder of the near form is
    # -(3F/(4 pi eta L^4)) d^2 ln(d/L) + C d^2, so after removing the log part it is C d^2 with
    # an O(d ln d) drift (below 0.01 between 1e-2 and 1e-3)
    assert T.induced_angular_velocity_continuum("III", 1e-14, L, f, eta) == pytest.approx(
        3 * F * (np.log(2) - 0.5) / (2 * np.pi * eta * L**2), rel=1e-9)
    C = []
    for d in (1e-2, 1e-3):
        ex = T.induced_angular_velocity_continuum("III", d, L, f, eta)
        near = T.induced_angular_velocity_asymptotic("III", d, L, f, eta, "near")
        C.append((near - ex) / d**2 - 3 * F / (4 * np.pi * eta * L**4) * np.log(L / d))
    assert abs(C[0] - C[1]) < 0.01
    # V: vanishes like d ln(1/d); the near-form remainder is exactly 9 F d^3/(8 pi eta L^5) +
    # O(d^5)
    for d in (1e-2, 1e-3):
        ex = T.induced_angular_velocity_continuum("V", d, L, f, eta)
        near = T.induced_angular_velocity_asymptotic("V", d, L, f, eta, "near")
        assert (near - ex) / d**3 == pytest.approx(9 * F / (8 * np.pi * eta * L**5), rel=5 * d)


# ---------------------------------------------------------------------------------------------
# Symmetry and signs
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("geometry", T.GEOMETRIES)
def test_induced_flow_pulls_the_other_rod_down(geometry):
    for d in DISTANCES:
        assert T.induced_velocity_continuum(geometry, d, L, F / L, 1.0) < 0
        assert np.all(T.induced_velocity_profile_bead_sum(geometry, d, 30, L, GAMMA0, F)[:, 2]
                      < 0)


def test_profiles_symmetry_I_and_III_have_only_vz():
    for geo in ("I", "III"):
        v = T.induced_velocity_profile_bead_sum(geo, 0.5, 30, L, GAMMA0, F)
        assert np.all(v[:, :2] == 0.0)
    vI = T.induced_velocity_profile_bead_sum("I", 0.5, 30, L, GAMMA0, F)
    assert np.allclose(vI[:, 2], vI[::-1, 2], rtol=1e-13)  # even: no rotation in I


def test_II_vx_is_odd_compressing_the_upper_and_stretching_the_lower_rod():
    s = np.linspace(-L / 2, L / 2, 31)
    for sign in (+1, -1):
        v = T.induced_velocity_profile_continuum("II", s, sign * 0.5, L, F / L, 1.0)
        assert np.allclose(v[:, 0], -v[::-1, 0], atol=1e-16)   # odd in s
        assert np.allclose(v[:, 2], v[::-1, 2], rtol=1e-13)    # even in s
        assert np.all(sign * v[s > 0, 0] < 0)                   # upper: inward; lower: outward
        assert np.sign(T.induced_strain_rate_continuum(sign * 0.5, L, F / L, 1.0)) == -sign
    vb = T.induced_velocity_profile_bead_sum("II", 0.5, 30, L, GAMMA0, F)
    assert np.allclose(vb[:, 0], -vb[::-1, 0], atol=1e-17)
    assert np.all(vb[15:, 0] < 0)


def test_collinear_rotation_sign_and_mirror_pair():
    """III: the facing ends sink; rod A turns opposite to B. Flexible filaments at t = 0."""
    N, d = 30, 0.5
    pos = T.straight_pair_positions("III", d, N, L)
    v = T.inextensible_initial_velocities(pos, N, L, GAMMA0, F)
    wA = T.kinematic_angular_velocity(v[:N], "III", L)
    wB = T.kinematic_angular_velocity(v[N:], "III", L)
    assert wB > 0 and wA == pytest.approx(-wB, rel=1e-12)
    # tensions along x don't touch v_z: t = 0 omega is the bare induced field's
    assert wB == pytest.approx(T.induced_angular_velocity_bead_sum("III", d, N, L, GAMMA0, F),
                               rel=1e-12)
    assert v[N, 2] < v[-1, 2]                       # the near (facing) end falls faster
    assert T.induced_angular_velocity_continuum("III", d, L, F / L, 1.0) > 0
    assert T.induced_angular_velocity_continuum("V", d, L, F / L, 1.0) > 0
    for geo in ("I", "II"):
        assert T.induced_angular_velocity_continuum(geo, d, L, F / L, 1.0) == 0.0
        assert abs(T.induced_angular_velocity_bead_sum(geo, d, N, L, GAMMA0, F)) < 1e-15


@pytest.mark.parametrize("geometry", ("I", "III"))
def test_flexible_t0_velocity_is_self_plus_induced_in_I_and_III(geometry):
    """Tension (along x) doesn't couple to v_z in I, III: t = 0 <v_z> = -v_self + induced."""
    N = 30
    for d in DISTANCES:
        pos = T.straight_pair_positions(geometry, d, N, L)
        v = T.inextensible_initial_velocities(pos, N, L, GAMMA0, F)
        expect = (-T.isolated_rod_velocity_bead_sum(N, L, GAMMA0, F)
                  + T.induced_velocity_bead_sum(geometry, d, N, L, GAMMA0, F))
        assert v[N:, 2].mean() == pytest.approx(expect, rel=1e-12)
        assert np.abs(np.diff(v[N:, 0])).max() < 1e-14       # inextensible along x


def test_tension_feedback_in_II_is_small_and_documented():
    """II: tensions resist the odd v_x and feed back through e_x e_z (module docstring)."""
    N = 30
    shifts = []
    for d in DISTANCES:
        pos = T.straight_pair_positions("II", d, N, L)
        v = T.inextensible_initial_velocities(pos, N, L, GAMMA0, F)
        ind = T.induced_velocity_bead_sum("II", d, N, L, GAMMA0, F)
        bare = -T.isolated_rod_velocity_bead_sum(N, L, GAMMA0, F) + ind
        shifts.append((v[N:, 2].mean() - bare) / ind)
        assert v[:N, 2].mean() == pytest.approx(v[N:, 2].mean(), rel=1e-12)  # v_r = 0 at t=0
    assert np.allclose(shifts, [-0.00527, -0.00524, -0.00232, -0.00053], atol=1e-5)


def test_rigid_collinear_pair_rotates_like_the_kinematic_rate_to_leading_log():
    """A torque-free rigid rod's omega differs from the kinematic one by O(1/ln(L/b))."""
    N = 30
    for d in DISTANCES:
        pos = T.straight_pair_positions("III", d, N, L)
        U, Om = T.rigid_pair_response(pos, N, L, GAMMA0, F)
        w_rigid = -Om[:, 1]
        w_kin = T.induced_angular_velocity_bead_sum("III", d, N, L, GAMMA0, F)
        assert w_rigid[1] > 0 and w_rigid[0] == pytest.approx(-w_rigid[1], rel=1e-10)
        assert abs(w_rigid[1] / w_kin - 1) < 1 / np.log(N - 1)   # measured 0.6%-9%
        assert U[0, 2] == pytest.approx(U[1, 2], rel=1e-12) and U[1, 2] < 0


# ---------------------------------------------------------------------------------------------
# Isolated rod (docs/model.md §3)
# ---------------------------------------------------------------------------------------------

def test_isolated_rod_closed_form_equals_the_bead_sum():
    N = 30
    a = 0.5 * L / (N - 1)
    pos = T.straight_pair_positions("I", 1.0, N, L)[:N]
    M = mobility_matrix_reference(pos, GAMMA0, a, OSEEN)
    Fext = np.zeros(3 * N)
    Fext[2::3] = -F / N
    v = (M @ Fext).reshape(N, 3)
    assert -v[:, 2].mean() == pytest.approx(T.isolated_rod_velocity_bead_sum(N, L, GAMMA0, F),
                                            rel=1e-13)


def test_slender_body_estimate_is_L_over_tau_c_and_the_chain_is_faster():
    m = FilamentSystem(n_fil=1, N=30, B=10.0)
    vs = T.isolated_rod_velocity_slender_body(m.L, m.b, m.eta, m.total_force)
    assert vs == pytest.approx(m.velocity_unit, rel=1e-13)
    vb = T.isolated_rod_velocity_bead_sum(m.N, m.L, m.gamma0, m.total_force)
    assert vb / vs == pytest.approx(1.24255, abs=1e-5)
    # large N: v 4 pi eta L/F - ln(L/b) = gamma_E + 1/3 + O(ln N / N); bound (ln N + 2)/N
    for N in (240, 2000):
        b, eta = L / (N - 1), eta_of(N)
        val = T.isolated_rod_velocity_bead_sum(N, L, GAMMA0, F) * 4 * np.pi * eta * L / F
        assert abs(val - np.log(L / b) - (np.euler_gamma + 1 / 3)) < (np.log(N) + 2) / N


def test_rigid_isolated_rod_is_slightly_slower_than_the_mean_bead_speed():
    N = 30
    pos = T.straight_pair_positions("I", 1.0, N, L)[:N]
    U, Om = T.rigid_pair_response(pos, N, L, GAMMA0, F)
    vb = T.isolated_rod_velocity_bead_sum(N, L, GAMMA0, F)
    assert np.allclose(Om, 0.0, atol=1e-14) and np.allclose(U[0, :2], 0.0, atol=1e-15)
    assert -U[0, 2] / vb == pytest.approx(0.98493, abs=1e-5)


# ---------------------------------------------------------------------------------------------
# The paper's appendix, printed and corrected, against the bead sums (docs/paper.md)
# ---------------------------------------------------------------------------------------------

APPENDIX_D = (0.2, 0.5, 1.0, 2.0, 5.0)
MISPRINTED = ("A.II", "C.vz", "C.omega")


def _bead_limit(key, d):
    """N -> infinity of the bead sum: Richardson on N = 400, 800 (error C_1/N, module doc)."""
    return 2.0 * T.appendix_bead_sum(key, d, 800) - T.appendix_bead_sum(key, d, 400)


@pytest.mark.parametrize("key", [k for k in T.APPENDIX if k != "A.contact"])
@pytest.mark.parametrize("d", APPENDIX_D)
def test_corrected_appendix_is_the_bead_sum_limit(key, d):
    """Measured: the Richardson limit agrees with the corrected form to < 2e-5 relative."""
    assert T.appendix_corrected(key, d) == pytest.approx(_bead_limit(key, d), rel=1e-4)


@pytest.mark.parametrize("key", [k for k in T.APPENDIX if k != "A.contact"])
def test_printed_appendix_correct_or_misprinted(key):
    """A.I, A.III as printed are exact; A.II, C.vz, C.omega miss the bead sums by > 5%
    at every d (measured: 35-50%, 9.4-1770%, 9x and more)."""
    for d in APPENDIX_D:
        printed, limit = T.appendix_printed(key, d), _bead_limit(key, d)
        if key in MISPRINTED:
            assert abs(printed / limit - 1.0) > 0.05
        else:
            assert printed == pytest.approx(limit, rel=1e-4)


def test_printed_contact_value_is_the_collinear_limit():
    """A.contact, 3 ln(sqrt 2) a F_e/(L gamma0) = 2 ln 2 P: the d -> 0 limit of III."""
    assert T.appendix_printed("A.contact", 0.0) == pytest.approx(2 * np.log(2))
    assert float(T.appendix_corrected("A.III", 1e-9)) == pytest.approx(2 * np.log(2), rel=1e-6)
    assert float(T.appendix_corrected("A.contact", 1.0)) == pytest.approx(2 * np.log(2))


def test_corrected_II_is_I_plus_the_ez_ez_part_and_printed_II_counts_it_twice():
    """Printed II = printed I + 4 (S - d)/L; the e_z e_z kernel part adds 2 (S - d)/L."""
    for d in APPENDIX_D:
        S = np.hypot(1.0, d)
        assert T.appendix_corrected("A.II", d) == pytest.approx(
            T.appendix_corrected("A.I", d) + 2 * (S - d), rel=1e-12)
        assert T.appendix_printed("A.II", d) == pytest.approx(
            T.appendix_printed("A.I", d) + 4 * (S - d), rel=1e-12)


def test_corrected_rotation_far_field_and_printed_factor_nine():
    """C.omega far: (L/d)^2 (1 - 3L^2/(5 d^2)); the printed leading term is 9/d^2."""
    d = 20.0
    assert float(T.appendix_corrected("C.omega", d)) == pytest.approx(
        (1 - 0.6 / d**2) / d**2, rel=1e-5)
    assert T.appendix_printed("C.omega", d) / float(T.appendix_corrected("C.omega", d)) \
        == pytest.approx(9.0, rel=2e-3)

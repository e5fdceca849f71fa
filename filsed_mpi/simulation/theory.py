r"""Straight rods at ``t = 0``: induced velocities and rotation, continuum and exact bead sums.

The velocity that one straight filament, carrying the uniform external force, induces through
the Oseen tensor (docs/model.md §2) on a second straight filament, for the scenes I, II, III of
docs/model.md §5 and the side-by-side pair V, and the angular velocity it causes (docs/model.md
§7, last item): closed forms in the continuum limit, their far- and near-field expansions, and
the exact sums over the beads of docs/model.md §1 and §5 with their discretisation error.
``tests/test_dynamics.py`` compares the solver's ``t = 0`` velocities with these sums.

Derivation
----------
Every formula is derived from the Oseen tensor of docs/model.md §2 and checked against the
exact bead sum for ``N -> infinity`` (``tests/test_theory.py``). None is quoted from the
appendix of the paper (Llopis, Pagonabarraga, Cosentino Lagomarsino, Lowe, Phys. Rev. E 2007,
arXiv:0710.1558); the printed appendix is compared with them term by term at the end of this
module (:data:`APPENDIX`; docs/paper.md, "The appendix, formula by formula"): I and III are
printed correctly, the coplanar II velocity and the two results of the rotation appendix are
not.

Conventions
-----------
Rod A (the *source*) is centred at the origin; rod B (the *receiver*) is displaced by
(docs/model.md §5):

=======  ==========================  ===========================================
scene    rods                        centre of B relative to A
=======  ==========================  ===========================================
``I``    both along ``x``            ``(0, d, 0)``
``II``   both along ``x``            ``(0, 0, d)`` (B is the *upper* rod)
``III``  both along ``x``            ``(L + d, 0, 0)``: facing ends ``d`` apart
``V``    both along ``z`` (field)    ``(d, 0, 0)``: side by side, along the field
=======  ==========================  ===========================================

``V`` is not a scene of docs/model.md §5. docs/model.md §7 describes the appendix's angular
velocity as "for side-by-side rods along the field", which fits ``V`` (rods parallel to the
field) or the pair ``II`` (rods stacked along the field). For ``II`` the rotation is zero by
mirror symmetry, so the rotations are those of ``III`` and ``V``; both are given.

Each rod has a uniform line force density ``f = F_e / L`` along ``-z``. ``s`` is the arc
length from the receiver's centre, along its own axis (``+x`` for I-III, ``+z`` for V).
Velocities are signed. Since the force points down, the sedimentation velocity ``v_z`` is
negative.

Bead layout (docs/model.md §1, §5): beads at ``s_i = -L/2 + i b``, ``i = 0..N-1``,
``b = L/(N-1)``, radius ``a = b/2``, ``eta = gamma0 / (6 pi a)``, force ``F_e / N`` per bead.
In III the centres are ``L + d`` apart, so the facing end *beads' centres* are ``d`` apart, the
same as the gap between the facing ends of the continuum segments.

Mean induced sedimentation velocity (continuum)
-----------------------------------------------
``<v_z> = (1/L) int ds int ds' [f / (8 pi eta R)] [(I + e e) . (-z)]_z``, with ``R = |r_B(s) -
r_A(s')|``. Writing ``S = sqrt(L^2 + d^2)``:

* I   : ``<v_z> = -(F_e / (4 pi eta L^2)) [L asinh(L/d) - S + d]``
* II  : ``<v_z> = -(F_e / (4 pi eta L)) asinh(L/d)``. The ``e_z^2`` part adds exactly
  ``2 (S - d)`` to the double integral of I.
* III : ``<v_z> = -(F_e / (8 pi eta L^2)) [(2L+d) ln(2L+d) - 2(L+d) ln(L+d) + d ln d]``
* V   : ``<v_z> = -(F_e / (8 pi eta L^2)) [4 L asinh(L/d) - 6 (S - d)]``

Far field (``d >> L``; ``D = L + d`` is the distance between centres in III):

* I   : ``-(F_e / (8 pi eta d)) (1 - L^2/(12 d^2))``: point force, separation normal to it
* II  : ``-(F_e / (4 pi eta d)) (1 - L^2/(6 d^2))``: point force, separation along it
* III : ``-(F_e / (8 pi eta D)) (1 + L^2/(6 D^2))``
* V   : ``-(F_e / (8 pi eta d)) (1 + L^2/(12 d^2))``

Near field (``b << d << L``), each with an ``O(d^2/L^2)`` remainder:

* I   : ``-(F_e / (4 pi eta L)) [ln(2L/d) - 1 + d/L]``
* II  : ``-(F_e / (4 pi eta L)) ln(2L/d)``
* III : ``-(F_e / (8 pi eta L^2)) [2 L ln 2 + d (ln(2d/L) - 1)]``. Finite as ``d -> 0``:
  ``-F_e ln 2 / (4 pi eta L)``.
* V   : ``-(F_e / (8 pi eta L)) [4 ln(2L/d) - 6 + 6 d/L]``

Profiles along the receiver
---------------------------
With ``p = s + L/2`` and ``m = s - L/2``:

* I   : ``v_z(s) = -(f/(8 pi eta)) [asinh(p/d) - asinh(m/d)]``, ``v_x = v_y = 0``
* II  : ``v_z(s) = -(f/(8 pi eta)) [asinh(p/d) - asinh(m/d) + p/sqrt(p^2+d^2) -
  m/sqrt(m^2+d^2)]`` and ``v_x(s) = -(f d/(8 pi eta)) [1/sqrt(m^2+d^2) - 1/sqrt(p^2+d^2)]``.
  ``v_x`` is odd in ``s``: the upper rod is *compressed* along its axis (the fluid is drawn in
  above a sinking line) and the lower rod, with ``d -> -d``, is stretched. The least-squares
  strain rate is ``(12/L^3) int s v_x ds = -(3 f d / (pi eta L^3)) [(L/2) asinh(L/d) - S + d]``.
  In the far field that is ``-F_e/(8 pi eta d^2)``.
* III : ``v_z(s) = -(f/(8 pi eta)) ln((3L/2 + d + s)/(L/2 + d + s))``, ``v_x = v_y = 0``
* V   : ``v_x`` is the same function as in II, with ``s`` along ``z``, and
  ``v_z(s) = -(f/(8 pi eta)) [2 asinh(p/d) - 2 asinh(m/d) - p/sqrt(p^2+d^2) + m/sqrt(m^2+d^2)]``

Angular velocity
----------------
``omega`` is the rate of change of the receiver's orientation angle ``theta`` in the ``x-z``
plane (docs/model.md §6). ``theta = atan2(t_z, t_x)`` for the tangent ``t`` pointing from bead 0 to
bead N-1. So ``omega > 0`` turns ``+x`` toward ``+z``, and ``omega = -Omega_y``. The
*kinematic* (least-squares rigid-rotation) rate of a velocity field along the rod is
``omega = (12/L^3) int s (n . v(s)) ds``, with ``n = (-t_z, 0, t_x)`` (for a bead chain:
``sum s_i n.v_i / sum s_i^2``). In III, at ``t = 0``, this is exactly what a straight
*flexible* filament does. Bending forces vanish on a straight chain, and the tensions act along
``x``, where every Oseen ``zx`` coupling has ``e_z = 0``, so they don't change ``v_z``. The same
holds for ``v_z`` in I; in II and V it does not (see below).

* III : ``omega = (3 F_e / (2 pi eta L^4)) [((L+d)/2) ((2L+d) ln((2L+d)/(L+d)) -
  d ln((L+d)/d)) - L^2/2]`` > 0. The facing (near) end sinks faster; rod A turns the
  opposite way by mirror symmetry. Far: ``F_e/(8 pi eta D^2) (1 + 2 L^2/(5 D^2))``, i.e. the
  ``d^-2`` the paper reports. Near: finite,
  ``omega(0) = 3 F_e (ln 2 - 1/2)/(2 pi eta L^2)``, approached as
  ``omega(0) + (3 F_e d/(4 pi eta L^3)) (3 ln 2 - 1 - ln(L/d))``. The ``d^-1/2`` of
  docs/model.md §7 at small ``d`` belongs to the later, deformed dynamics. A straight pair
  doesn't show it.
* V   : ``omega = (3 F_e d/(pi eta L^4)) [(L/2) asinh(L/d) - S + d]`` > 0. B's top end leans
  toward A. Far: ``F_e/(8 pi eta d^2) (1 - 3 L^2/(5 d^2))``. Near:
  ``(3 F_e d/(pi eta L^3)) [ln(2L/d)/2 - 1 + d/L]``, which goes to 0 like ``d ln(1/d)``.
* I, II: 0 by symmetry.

Uniform force density is exact at ``t = 0`` only for ``v_z`` in I and III. In II the tensions
that hold the rods inextensible against ``v_x`` feed back on the other rod's ``v_z`` through
``e_x e_z``. At ``N = 30`` that shifts the induced part of ``<v_z>`` by 0.5% at ``d = 0.1-0.5``
and by 0.05% at ``d = 2`` (:func:`inextensible_initial_velocities`). In V the rods lie along the
force, so large axial tensions make the force density far from uniform. There the
uniform-density formulas are only a leading-log system: at ``N = 30`` the ``t = 0`` rotation of
inextensible filaments is 0.54 (``d = 0.1``) to 0.98 (``d = 2``) of the kinematic rate of the
uniform-force field.

A *rigid* rod (or a stiff filament once its bending has relaxed) does not simply follow the
kinematic rate. Without hydrodynamic interactions (uniform local friction, resistive force
theory) the force-free, torque-free response equals the kinematic rate. The rod's own Oseen
coupling makes the friction non-uniform, so the rigid rate differs by a relative amount of
``O(1/ln(L/b))``. :func:`rigid_pair_response` solves the exact rigid two-body problem for the
bead model. The continuum formulas above are the kinematic rate.

Bead sums and their discretisation error
----------------------------------------
The bead sum replaces each ``(1/L) int ds`` by ``(1/N) sum_i`` with equal weights over nodes
that include both ends. Velocities carry ``eta = gamma0/(6 pi a)``, which depends on ``N``
through ``a = b/2``, so compare at equal ``eta``. For a smooth ``g`` (Euler-Maclaurin:
trapezoid rule plus end weights)::

    (1/N) sum_i g(s_i) = gbar + (1/N) [(g(-L/2) + g(L/2))/2 - gbar] + O(1/N^2)

So the bead mean converges at first order, ``<v>_N = <v> + C_1/N + O(N^-2)``. ``C_1`` collects
the end values of the kernel averaged over the other rod (:func:`bead_sum_end_correction`). The
interior error is exponentially small, ``~exp(-2 pi d/b)``, for I, II and V. In III the kernel is
sharpest at the facing ends, so the ``O(N^-2)`` term carries ``b^2/(L d)``. The angular
velocity also converges at first order.

Isolated rod (docs/model.md §3)
-------------------------
The mean bead velocity of a straight chain with ``a = b/2``, self term plus intra-rod Oseen,
has a closed form, ``v = (F_e/(N gamma0)) [1 + (3/4)(H_{N-1} - 1 + 1/N)]``, where ``H_n`` is
the harmonic number. That is ``(F_e/(4 pi eta L)) [ln(L/b) + gamma_E + 1/3 + O(1/N)]``. The
slender-body estimate that defines ``tau_c`` is ``F_e/xi_perp = F_e ln(L/b)/(4 pi eta L) =
L/tau_c``. The chain is faster than that: by a factor of 1.243 at ``N = 30``, 1.209 at
``N = 60`` and 1.163 at ``N = 240``, tending to ``1 + (gamma_E + 1/3)/ln(L/b)``, i.e. slowly.
A rigid chain, with the same forces but rigid motion enforced, sediments at 0.985 (``N = 30``)
of the mean bead speed.
"""
import numpy as np

from ..model.mobility import OSEEN, mobility

GEOMETRIES = ("I", "II", "III", "V")


def _check_geometry(geometry):
    if geometry not in GEOMETRIES:
        raise ValueError(f"geometry must be one of {GEOMETRIES}, got {geometry!r}")


# --------------------------------------------------------------------------------------------
# Layout
# --------------------------------------------------------------------------------------------

def rod_axis(geometry):
    """Unit tangent (bead 0 -> N-1) of both rods: ``x`` for I-III, ``z`` for V."""
    _check_geometry(geometry)
    return np.array([0.0, 0.0, 1.0]) if geometry == "V" else np.array([1.0, 0.0, 0.0])


def receiver_offset(geometry, d, L):
    """Centre of the receiving rod B relative to the source rod A (module table), length units."""
    _check_geometry(geometry)
    return {"I": np.array([0.0, d, 0.0]),
            "II": np.array([0.0, 0.0, d]),
            "III": np.array([L + d, 0.0, 0.0]),
            "V": np.array([d, 0.0, 0.0])}[geometry]


def straight_pair_positions(geometry, d, N, L):
    """Bead positions of the straight pair, shape ``(2N, 3)``: rod A first, then rod B.

    Beads at ``s_i = -L/2 + i b``, ``b = L/(N-1)``, along :func:`rod_axis` (docs/model.md §1, §5).
    """
    s = np.linspace(-0.5 * L, 0.5 * L, N)
    rod = s[:, None] * rod_axis(geometry)[None, :]
    return np.vstack([rod, rod + receiver_offset(geometry, d, L)[None, :]])


def _bead_constants(N, L, gamma0):
    b = L / (N - 1)
    a = 0.5 * b
    eta = gamma0 / (6.0 * np.pi * a)
    return b, a, eta


# --------------------------------------------------------------------------------------------
# Oseen kernels (docs/model.md §2), vectorised
# --------------------------------------------------------------------------------------------

def oseen_velocity(targets, sources, forces, eta):
    """Velocity at ``targets`` ``(n, 3)`` from point forces ``forces`` at ``sources`` ``(m, 3)``.

    ``u(r) = sum_j (1/(8 pi eta R_j)) (I + e_j e_j) . F_j`` (docs/model.md §2). Targets must not
    coincide with sources. Units: force / (viscosity * length) = velocity.
    """
    R = targets[:, None, :] - sources[None, :, :]
    r = np.linalg.norm(R, axis=-1)
    e = R / r[..., None]
    eF = np.einsum("ijk,jk->ij", e, forces)
    u = (forces[None, :, :] + e * eF[..., None]) / (8.0 * np.pi * eta * r[..., None])
    return u.sum(axis=1)


def oseen_mobility(positions, gamma0, a):
    """Dense Oseen mobility ``(3n, 3n)`` of docs/model.md §2 (the project's kernel)."""
    return mobility(positions, gamma0, a, OSEEN)


# --------------------------------------------------------------------------------------------
# Continuum closed forms
# --------------------------------------------------------------------------------------------

def _collinear_X(d, L):
    """``X = (2L+d) ln((2L+d)/(L+d)) - d ln((L+d)/d)``. Equals ``[(2L+d) ln(2L+d) - 2(L+d)
    ln(L+d) + d ln d] / L``, the III double integral over ``L``, written without cancellation."""
    return (2 * L + d) * np.log1p(L / (L + d)) - d * np.log1p(L / d)


def induced_velocity_continuum(geometry, d, L, force_per_length, eta):
    """Mean induced sedimentation velocity ``<v_z>`` of rod B from rod A (continuum limit).

    Parameters
    ----------
    geometry : {"I", "II", "III", "V"}
        Layout of the module table (docs/model.md §5; ``V`` = side by side along the field).
    d : float or array
        Distance (length): centre-line distance for I, II, V, gap between the facing ends for III.
    L : float
        Rod length.
    force_per_length : float
        Magnitude ``f = F_e / L`` of the downward force density on each rod.
    eta : float
        Viscosity.

    Returns
    -------
    float or array
        ``<v_z>`` in velocity units (negative: downward). Closed forms in the module docstring.
    """
    _check_geometry(geometry)
    d = np.asarray(d, dtype=float)
    f = force_per_length
    S_minus_d = L * L / (np.sqrt(L * L + d * d) + d)     # sqrt(L^2+d^2) - d, no cancellation
    if geometry == "I":
        bracket = 2.0 * (L * np.arcsinh(L / d) - S_minus_d)
    elif geometry == "II":
        bracket = 2.0 * L * np.arcsinh(L / d)
    elif geometry == "III":
        bracket = _collinear_X(d, L) * L
    else:
        bracket = 4.0 * L * np.arcsinh(L / d) - 6.0 * S_minus_d
    # bracket = int int (1 + e_z^2)/R ds ds' over the two rods
    return -f * bracket / (8.0 * np.pi * eta * L)


def induced_velocity_asymptotic(geometry, d, L, force_per_length, eta, regime="far",
                                corrected=True):
    """Far-field (``d >> L``) or near-field (``b << d << L``) form of ``<v_z>``.

    Parameters
    ----------
    geometry, d, L, force_per_length, eta
        As in :func:`induced_velocity_continuum`.
    regime : {"far", "near"}
        ``far``: point-force limit ``-F_e/(8 pi eta d)`` (I, V), ``-F_e/(4 pi eta d)`` (II),
        ``-F_e/(8 pi eta (L+d))`` (III). ``near``: logarithmic forms, remainder ``O(d^2/L^2)``.
    corrected : bool
        ``far`` only: include the first correction (relative ``O(L^2/d^2)``), leaving a
        relative remainder ``O(L^4/d^4)``. Without it the relative error is ``O(L^2/d^2)``.

    Returns
    -------
    float or array
        Velocity (negative: downward).
    """
    _check_geometry(geometry)
    d = np.asarray(d, dtype=float)
    F = force_per_length * L
    if regime == "far":
        if geometry == "I":
            lead, corr = -F / (8 * np.pi * eta * d), -L**2 / (12 * d**2)
        elif geometry == "II":
            lead, corr = -F / (4 * np.pi * eta * d), -L**2 / (6 * d**2)
        elif geometry == "III":
            D = L + d
            lead, corr = -F / (8 * np.pi * eta * D), L**2 / (6 * D**2)
        else:
            lead, corr = -F / (8 * np.pi * eta * d), L**2 / (12 * d**2)
        return lead * (1.0 + corr) if corrected else lead
    if regime == "near":
        x = d / L
        if geometry == "I":
            return -F / (4 * np.pi * eta * L) * (np.log(2 / x) - 1 + x)
        if geometry == "II":
            return -F / (4 * np.pi * eta * L) * np.log(2 / x)
        if geometry == "III":
            return -F / (8 * np.pi * eta * L) * (2 * np.log(2) + x * (np.log(2 * x) - 1))
        return -F / (8 * np.pi * eta * L) * (4 * np.log(2 / x) - 6 + 6 * x)
    raise ValueError("regime must be 'far' or 'near'")


def induced_velocity_profile_continuum(geometry, s, d, L, force_per_length, eta):
    """Induced velocity on rod B at arc length ``s`` from its centre (continuum), ``(len(s), 3)``.

    Closed forms in the module docstring. In II, ``v_x`` is odd in ``s``: it compresses the upper
    rod. In V, ``v_x`` has the same form and tilts rod B. Units: velocity.
    """
    _check_geometry(geometry)
    s = np.atleast_1d(np.asarray(s, dtype=float))
    c = force_per_length / (8.0 * np.pi * eta)
    v = np.zeros((len(s), 3))
    p, m = s + 0.5 * L, s - 0.5 * L
    if geometry == "III":
        v[:, 2] = -c * np.log((1.5 * L + d + s) / (0.5 * L + d + s))
        return v
    ash = np.arcsinh(p / d) - np.arcsinh(m / d)          # int dt / R
    tip = p / np.hypot(p, d) - m / np.hypot(m, d)         # int d^2 dt / R^3
    shear = d * (1.0 / np.hypot(m, d) - 1.0 / np.hypot(p, d))  # int d t dt / R^3
    if geometry == "I":
        v[:, 2] = -c * ash
    elif geometry == "II":
        v[:, 2] = -c * (ash + tip)
        v[:, 0] = -c * shear
    else:
        v[:, 2] = -c * (2.0 * ash - tip)
        v[:, 0] = -c * shear
    return v


def induced_angular_velocity_continuum(geometry, d, L, force_per_length, eta):
    """Kinematic angular velocity ``omega`` of rod B, ``(12/L^3) int s n.v ds`` (continuum).

    Uses uniform force density on the source (module docstring for when that is exact).
    Sign: ``omega = d theta/dt`` with ``theta = atan2(t_z, t_x)`` (module docstring). III:
    positive, the facing end sinks; far ``F_e/(8 pi eta (L+d)^2)``, finite at ``d -> 0``. V:
    positive, the top leans toward rod A; far ``F_e/(8 pi eta d^2)``, ``-> 0`` as ``d -> 0``.
    I and II: zero by symmetry.

    Returns
    -------
    float or array
        Angular velocity, 1/time.
    """
    _check_geometry(geometry)
    d = np.asarray(d, dtype=float)
    F = force_per_length * L
    if geometry in ("I", "II"):
        return np.zeros_like(d)
    if geometry == "III":
        bracket = 0.5 * (L + d) * _collinear_X(d, L) - 0.5 * L**2
        return 3.0 * F * bracket / (2.0 * np.pi * eta * L**4)
    bracket = 0.5 * L * np.arcsinh(L / d) - L * L / (np.sqrt(L * L + d * d) + d)
    return 3.0 * F * d * bracket / (np.pi * eta * L**4)


def induced_angular_velocity_asymptotic(geometry, d, L, force_per_length, eta, regime="far",
                                        corrected=True):
    """Far/near forms of :func:`induced_angular_velocity_continuum` (III and V).

    far, III: ``F_e/(8 pi eta D^2) (1 + 2L^2/(5 D^2))``, ``D = L + d``.
    far, V: ``F_e/(8 pi eta d^2) (1 - 3L^2/(5 d^2))``. ``corrected=False`` drops the bracket.
    near, III: ``3 F_e (ln 2 - 1/2)/(2 pi eta L^2) + (3 F_e d/(4 pi eta L^3)) (3 ln 2 - 1 -
    ln(L/d))``, remainder ``O(d^2 ln d)``. near, V: ``(3 F_e d/(pi eta L^3)) (ln(2L/d)/2 - 1 +
    d/L)``, remainder ``O(d^3/L^3)``.
    """
    if geometry not in ("III", "V"):
        raise ValueError("the rotation is zero by symmetry except in III and V")
    d = np.asarray(d, dtype=float)
    F = force_per_length * L
    if regime == "far":
        if geometry == "III":
            D = L + d
            lead, corr = F / (8 * np.pi * eta * D**2), 0.4 * L**2 / D**2
        else:
            lead, corr = F / (8 * np.pi * eta * d**2), -0.6 * L**2 / d**2
        return lead * (1.0 + corr) if corrected else lead
    if regime == "near":
        if geometry == "III":
            return (3 * F * (np.log(2) - 0.5) / (2 * np.pi * eta * L**2)
                    + 3 * F * d / (4 * np.pi * eta * L**3) * (3 * np.log(2) - 1 - np.log(L / d)))
        return 3 * F * d / (np.pi * eta * L**3) * (0.5 * np.log(2 * L / d) - 1 + d / L)
    raise ValueError("regime must be 'far' or 'near'")


def induced_strain_rate_continuum(d, L, force_per_length, eta):
    """Least-squares axial strain rate ``(12/L^3) int s v_x ds`` of rod B in scene II.

    ``-(3 F_e d/(pi eta L^4)) [(L/2) asinh(L/d) - sqrt(L^2+d^2) + d]``. Negative for the upper
    rod (``d > 0``, compressed) and positive for the lower (``d < 0``, stretched). Far field:
    ``-F_e/(8 pi eta d |d|)``. Units: 1/time. An inextensible filament cancels it with tension.
    """
    d = np.asarray(d, dtype=float)
    ad = np.abs(d)
    F = force_per_length * L
    bracket = 0.5 * L * np.arcsinh(L / ad) - L * L / (np.sqrt(L * L + d * d) + ad)
    return -3.0 * F * d * bracket / (np.pi * eta * L**4)


def bead_sum_end_correction(geometry, d, L, force_per_length, eta):
    """First-order coefficient ``C_1``: ``<v_z>_N = <v_z> + C_1/N + O(N^-2)`` (module docstring).

    ``C_1 = -(f/(8 pi eta)) L [E_B + E_A - 2 Gbar]``. ``Gbar`` is the double mean of the kernel
    ``(1 + e_z^2)/R``. ``E_B`` (``E_A``) is its mean over the source (receiver) rod, taken at
    the two ends of the receiver (source) and averaged over those ends. Units: velocity.
    """
    _check_geometry(geometry)
    d = np.asarray(d, dtype=float)
    S = np.sqrt(L * L + d * d)
    Gbar = -induced_velocity_continuum(geometry, d, L, 1.0, 1.0) * 8.0 * np.pi / L
    if geometry == "I":
        E = np.arcsinh(L / d) / L
    elif geometry == "II":
        E = (np.arcsinh(L / d) + L / S) / L
    elif geometry == "III":
        E = np.log((2 * L + d) / d) / (2 * L)
    else:
        E = (2 * np.arcsinh(L / d) - L / S) / L
    # both rods are mirror images in their end averages, so E_A = E_B = E
    return -force_per_length * L * (2.0 * E - 2.0 * Gbar) / (8.0 * np.pi * eta)


# --------------------------------------------------------------------------------------------
# Exact bead sums
# --------------------------------------------------------------------------------------------

def induced_velocity_profile_bead_sum(geometry, d, N, L, gamma0, total_force):
    """Oseen velocity on each bead of rod B from the ``N`` beads of rod A, shape ``(N, 3)``.

    Parameters
    ----------
    geometry : {"I", "II", "III", "V"}
    d : float
        Distance as in :func:`induced_velocity_continuum`. In III, between the facing end beads'
        centres.
    N : int
        Beads per rod; ``b = L/(N-1)``, ``a = b/2``, ``eta = gamma0/(6 pi a)``
        (docs/model.md §1, §2).
    L, gamma0 : float
        Rod length, bead friction.
    total_force : float
        ``F_e`` on one rod (magnitude; each bead carries ``F_e/N`` along ``-z``).

    Returns
    -------
    ndarray
        Velocities, row ``i`` at ``s_i = -L/2 + i b`` of rod B.
    """
    _, _, eta = _bead_constants(N, L, gamma0)
    pos = straight_pair_positions(geometry, d, N, L)
    forces = np.zeros((N, 3))
    forces[:, 2] = -total_force / N
    return oseen_velocity(pos[N:], pos[:N], forces, eta)


def induced_velocity_bead_sum(geometry, d, N, L, gamma0, total_force):
    """Mean induced ``v_z`` on rod B: the average of :func:`induced_velocity_profile_bead_sum`.

    Converges to :func:`induced_velocity_continuum` (with ``force_per_length = F_e/L``,
    ``eta = gamma0/(6 pi a)``) as ``C_1/N`` (:func:`bead_sum_end_correction`).
    """
    return induced_velocity_profile_bead_sum(geometry, d, N, L, gamma0, total_force)[:, 2].mean()


def kinematic_angular_velocity(velocities, geometry, L):
    """Least-squares ``omega = sum s_i n.v_i / sum s_i^2`` of one straight rod (module sign).

    ``velocities`` ``(N, 3)`` at ``s_i = -L/2 + i b``; ``n = (-t_z, 0, t_x)``. Units: 1/time.
    """
    N = len(velocities)
    s = np.linspace(-0.5 * L, 0.5 * L, N)
    t = rod_axis(geometry)
    n = np.array([-t[2], 0.0, t[0]])
    return float(s @ (velocities @ n) / (s @ s))


def induced_angular_velocity_bead_sum(geometry, d, N, L, gamma0, total_force):
    """Kinematic angular velocity of rod B from the bead-sum induced field.

    In III this equals the ``t = 0`` ``omega`` of a straight *flexible* inextensible filament:
    its own contribution is symmetric, and the tensions don't enter ``v_z``. In V the tensions
    do enter (module docstring).
    """
    v = induced_velocity_profile_bead_sum(geometry, d, N, L, gamma0, total_force)
    return kinematic_angular_velocity(v, geometry, L)


# --------------------------------------------------------------------------------------------
# Full responses of the straight pair (self terms, both rods' flows, constraints)
# --------------------------------------------------------------------------------------------

def _external_forces(n_beads, N, total_force):
    F = np.zeros((n_beads, 3))
    F[:, 2] = -total_force / N
    return F


def inextensible_initial_velocities(positions, N, L, gamma0, total_force):
    """Bead velocities at ``t = 0`` of straight inextensible filaments (overdamped, Oseen).

    ``v = M (F_e + J^T lambda)`` with ``J v = 0`` for every bond (docs/model.md §1, §4.2). Bending
    forces vanish on straight chains. ``positions`` ``(k N, 3)``: ``k`` straight filaments of
    ``N`` beads each, bond length ``L/(N-1)``. Returns ``(k N, 3)`` velocities.
    """
    from ..model.velocity import instantaneous_velocity

    _, a, _ = _bead_constants(N, L, gamma0)
    positions = np.ascontiguousarray(positions, dtype=float)
    n = len(positions)
    # bending forces vanish on straight chains, so the bending scale does not matter
    velocities, _ = instantaneous_velocity(positions, 0.0, _external_forces(n, N, total_force),
                                           n // N, N, oseen_mobility(positions, gamma0, a),
                                           False)
    return velocities


def rigid_pair_response(positions, N, L, gamma0, total_force):
    """Rigid-body velocities of ``k`` straight bead rods, each force ``F_e`` down, torque-free.

    Solves ``M F = K Y`` and ``K^T F = K^T F_e``: all beads move rigidly, and the internal
    forces are free. ``Y`` holds each rod's ``(U, Omega)`` about its centroid. Uses the full
    Oseen ``M`` (docs/model.md §2): self terms, intra-rod and inter-rod. The system is solved as a
    saddle point, so no positive definiteness is assumed. A straight chain's spin about its own
    axis moves no bead: it is a null mode and is left out (``Omega . t = 0``).

    Returns
    -------
    U, Omega : ndarray
        Each ``(k, 3)``: translational velocity and angular velocity vector. The in-plane rate of
        the module's convention is ``omega = -Omega[:, 1]``.
    """
    _, a, _ = _bead_constants(N, L, gamma0)
    n = len(positions)
    k = n // N
    M = oseen_mobility(positions, gamma0, a)
    K = np.zeros((3 * n, 5 * k))
    bases = []
    for body in range(k):
        sl = slice(body * N, (body + 1) * N)
        rod = positions[sl]
        t = rod[-1] - rod[0]
        t = t / np.linalg.norm(t)
        p1 = np.cross(t, [0.0, 1.0, 0.0] if abs(t[1]) < 0.9 else [1.0, 0.0, 0.0])
        p1 /= np.linalg.norm(p1)
        p2 = np.cross(t, p1)
        P = np.column_stack([p1, p2])                    # Omega = P c, normal to the axis
        bases.append(P)
        rel = rod - rod.mean(axis=0)
        for i, r in zip(range(body * N, (body + 1) * N), rel):
            cross = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
            K[3 * i:3 * i + 3, 5 * body:5 * body + 3] = np.eye(3)
            K[3 * i:3 * i + 3, 5 * body + 3:5 * body + 5] = -cross @ P  # Omega x r
    Fe = _external_forces(n, N, total_force).ravel()
    A = np.block([[M, -K], [K.T, np.zeros((5 * k, 5 * k))]])
    rhs = np.concatenate([np.zeros(3 * n), K.T @ Fe])
    Y = np.linalg.solve(A, rhs)[3 * n:].reshape(k, 5)
    U = Y[:, :3]
    Omega = np.array([P @ y[3:] for P, y in zip(bases, Y)])
    return U, Omega


# --------------------------------------------------------------------------------------------
# Isolated straight rod (docs/model.md §3)
# --------------------------------------------------------------------------------------------

def isolated_rod_velocity_bead_sum(N, L, gamma0, total_force):
    """Mean bead sedimentation speed of one straight chain: self term plus intra-rod Oseen.

    ``(F_e/(N gamma0)) [1 + (3/4)(H_{N-1} - 1 + 1/N)]`` for ``a = b/2``, where ``H_n`` is the
    harmonic number. This is exactly the ``t = 0`` centre-of-mass speed of a straight flexible
    filament (the tensions are along ``x`` and don't couple to ``v_z``). Positive number; the
    motion is along ``-z``. Units: velocity.
    """
    H = np.sum(1.0 / np.arange(1, N))
    return total_force / (N * gamma0) * (1.0 + 0.75 * (H - 1.0 + 1.0 / N))


def isolated_rod_velocity_slender_body(L, b, eta, total_force):
    """Slender-body (leading-log) speed ``F_e/xi_perp = F_e ln(L/b)/(4 pi eta L)`` = ``L/tau_c``.

    This is the estimate docs/model.md §3 uses to define ``tau_c``. Positive number; motion along
    ``-z``.
    """
    return total_force * np.log(L / b) / (4.0 * np.pi * eta * L)


# --------------------------------------------------------------------------------------------
# The paper's appendix, as printed, and corrected (docs/paper.md, "The appendix, formula by
# formula")
# --------------------------------------------------------------------------------------------

#: Entries of the paper's appendix A ("Initial sedimentation velocities") and C ("Rotation of
#: filaments"): key -> (where it is printed, our geometry, quantity). Velocities are the mean
#: induced sedimentation speed of the receiving rod in units of ``P = (3a/4L) F_e/gamma0 =
#: F_e/(8 pi eta L)`` (the paper's prefactor; ``F_e`` the force on one filament), the rotation
#: rate in units of ``P/L``. ``d`` in units of ``L``.
APPENDIX = {
    "A.III": ("appendix A, collinear pair (geometry III), 3rd equation", "III", "v"),
    "A.II": ("appendix A, coplanar pair (geometry II), 4th equation", "II", "v"),
    "A.I": ("appendix A, eq. (a5), geometry I", "I", "v"),
    "A.contact": ("appendix A, text after (a5): III at contact", "III", "v"),
    "C.vz": ("appendix C, eq. (totalvel): induced part", "V", "v"),
    "C.omega": ("appendix C, eq. (hydrovel_ang)", "V", "omega"),
}


def appendix_printed(key, d):
    """The appendix expression ``key`` (:data:`APPENDIX`) as printed, ``L = 1``, units above.

    Printed forms (``S = sqrt(d^2 + L^2)``):

    * A.III: ``(d/L) ln[d(d+2L)/(d+L)^2] + 2 ln[(d+2L)/(d+L)]``
    * A.II: ``2 S/L - 2 d/L + ln[(L+S)/(S-L)]``
    * A.I: ``2 d/L - 2 S/L + ln[(L+S)/(S-L)]``
    * A.contact: ``3 ln(sqrt 2) a F_e/(L gamma0)``, i.e. ``2 ln 2`` (any ``d``)
    * C.vz: ``2/(3d) + (2/L) ln(L + S)`` (dimensionally inconsistent; read with ``L = 1``)
    * C.omega: ``(9 a F_e/(4 gamma0 L^2)) [3/d^2 - 7L^2/(12 d^4)]``, i.e. ``3 [3/d^2 -
      7/(12 d^4)]`` in units of ``P/L`` (the accompanying ``I omega = ... [3/d - 7L^2/(12
      d^4)]`` is dimensionally inconsistent)
    """
    d = np.asarray(d, dtype=float)
    if key == "A.contact":
        return 2.0 * np.log(2.0) + 0.0 * d
    S = np.hypot(1.0, d)
    ln_ratio = 2.0 * np.arcsinh(1.0 / d)      # ln[(L+S)/(S-L)], without the cancellation
    if key == "A.III":
        return d * np.log(d * (d + 2.0) / (d + 1.0) ** 2) + 2.0 * np.log((d + 2.0) / (d + 1.0))
    if key == "A.II":
        return 2.0 * S - 2.0 * d + ln_ratio
    if key == "A.I":
        return 2.0 * d - 2.0 * S + ln_ratio
    if key == "C.vz":
        return 2.0 / (3.0 * d) + 2.0 * np.log(1.0 + S)
    if key == "C.omega":
        return 3.0 * (3.0 / d**2 - 7.0 / (12.0 * d**4))
    raise KeyError(key)


def appendix_corrected(key, d):
    """What the appendix expression ``key`` should read: our continuum limit, same units.

    ``A.III``, ``A.I``, ``A.contact`` are printed correctly (``A.contact`` is the ``d -> 0``
    limit of III). ``A.II`` should read ``ln[(L+S)/(S-L)] = 2 asinh(L/d)``: the printed
    ``2 S/L - 2 d/L`` must cancel against the ``e_z e_z`` part of the kernel. ``C.vz`` should read
    ``4 asinh(L/d) - 6 (S - d)/L``, ``C.omega`` ``(12 d/L) [(1/2) asinh(L/d) - (S - d)/L]``, far
    field ``(L/d)^2 (1 - 3L^2/(5 d^2))``.
    """
    d = np.asarray(d, dtype=float)
    geometry, quantity = APPENDIX[key][1:]
    if key == "A.contact":
        return -induced_velocity_asymptotic("III", 0.0 * d + 1e-300, 1.0, 1.0, 1.0 / (8 * np.pi),
                                            regime="near") + 0.0 * d
    if quantity == "v":
        return -induced_velocity_continuum(geometry, d, 1.0, 1.0, 1.0 / (8.0 * np.pi))
    return induced_angular_velocity_continuum(geometry, d, 1.0, 1.0, 1.0 / (8.0 * np.pi))


def appendix_bead_sum(key, d, N):
    """The bead-sum value of the appendix quantity ``key`` at ``N`` beads per rod, same units.

    ``N = 30`` is the project's filament; the ``N -> infinity`` limit is the continuum
    (:func:`appendix_corrected`, error ``C_1/N``). ``A.contact`` is III at the given ``d``.
    """
    geometry, quantity = APPENDIX[key][1:]
    gamma0, F = 1.0, 1.0
    _, _, eta = _bead_constants(N, 1.0, gamma0)
    P = F / (8.0 * np.pi * eta)
    if quantity == "v":
        return -induced_velocity_bead_sum(geometry, d, N, 1.0, gamma0, F) / P
    return induced_angular_velocity_bead_sum(geometry, d, N, 1.0, gamma0, F) / P

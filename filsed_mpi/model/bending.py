"""Bending elasticity of the discrete worm-like chain (docs/model.md §1).

``H_b = (kappa / b) sum_{i=2}^{N-1} (1 - cos theta_i)``, per filament, with ``theta_i`` the angle
between consecutive bonds. ``bending_force`` is its exact analytic gradient, valid for any bond
lengths; the inertial (paper's) integrator uses it.

On the constraint manifold (every bond of length ``b``) the same energy is exactly quadratic:
``1 - cos theta_i = |t_i - t_{i-1}|^2 / (2 b^2)``, so
``H_b = (kappa / (2 b^3)) sum_i |r_{i+1} - 2 r_i + r_{i-1}|^2 = (1/2) r . K r``
with the constant pentadiagonal ``K = (kappa / b^3) D^T D`` (``D`` the second difference). Two
energies equal on the manifold have gradients that differ only by a combination of the
constraint gradients, which the tensions absorb: with exact inextensibility both forces give the
same motion (``tests/test_model.py`` checks this to round-off). The implicit integrator uses
``K`` because a linear force can be treated implicitly at no extra cost.
"""
import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def hinge(positions, i):
    """The hinge at bead ``i``: ``(ax, ay, az, bx, by, bz, la, lb, cos)`` with ``t_a = r_i -
    r_{i-1}``, ``t_b = r_{i+1} - r_i``, their lengths and the cosine of the bend."""
    ax = positions[i, 0] - positions[i - 1, 0]
    ay = positions[i, 1] - positions[i - 1, 1]
    az = positions[i, 2] - positions[i - 1, 2]
    bx = positions[i + 1, 0] - positions[i, 0]
    by = positions[i + 1, 1] - positions[i, 1]
    bz = positions[i + 1, 2] - positions[i, 2]
    la = np.sqrt(ax * ax + ay * ay + az * az)
    lb = np.sqrt(bx * bx + by * by + bz * bz)
    return ax, ay, az, bx, by, bz, la, lb, (ax * bx + ay * by + az * bz) / (la * lb)


@njit(cache=True, inline="always")
def add_hinge_gradient(out, i, w, hinge_values):
    """``out -= w d cos / d r`` over beads ``i - 1, i, i + 1`` of the hinge ``hinge_values``
    (``hinge``): the one gradient of a bend's cosine (bending force, metric force)."""
    ax, ay, az, bx, by, bz, la, lb, c = hinge_values
    # d c / d t_a and d c / d t_b (t_a = r_i - r_{i-1}, t_b = r_{i+1} - r_i)
    ga0 = (bx / lb - c * ax / la) / la
    ga1 = (by / lb - c * ay / la) / la
    ga2 = (bz / lb - c * az / la) / la
    gb0 = (ax / la - c * bx / lb) / lb
    gb1 = (ay / la - c * by / lb) / lb
    gb2 = (az / la - c * bz / lb) / lb
    out[i - 1, 0] -= w * ga0
    out[i - 1, 1] -= w * ga1
    out[i - 1, 2] -= w * ga2
    out[i, 0] += w * (ga0 - gb0)
    out[i, 1] += w * (ga1 - gb1)
    out[i, 2] += w * (ga2 - gb2)
    out[i + 1, 0] += w * gb0
    out[i + 1, 1] += w * gb1
    out[i + 1, 2] += w * gb2


@njit(cache=True)
def bending_energy(positions, n_fil, N, kappa, b):
    """``H_b`` summed over filaments, in energy units (force times length)."""
    energy = 0.0
    for f in range(n_fil):
        start = f * N
        for i in range(start + 1, start + N - 1):
            energy += 1.0 - hinge(positions, i)[8]
    return energy * kappa / b


@njit(cache=True)
def bending_force(positions, n_fil, N, kappa, b, out):
    """Add ``-grad H_b`` (exact, any bond lengths) to ``out`` ``(n, 3)``; returns ``out``."""
    prefactor = kappa / b
    for f in range(n_fil):
        start = f * N
        for i in range(start + 1, start + N - 1):
            # the force is +prefactor * d cos / d r
            add_hinge_gradient(out, i, prefactor, hinge(positions, i))
    return out


def bending_stiffness(N, kappa, b):
    """The ``(N, N)`` matrix ``K = (kappa / b^3) D^T D`` of one filament (acts per coordinate).

    ``D`` is the ``(N-2, N)`` second-difference matrix, so ``K`` is pentadiagonal with the free-end
    stencil ``[1, -2, 1]`` rows at the ends; ``K r`` gives ``grad H_b`` on the constraint manifold.
    """
    D = np.zeros((N - 2, N))
    for i in range(N - 2):
        D[i, i:i + 3] = (1.0, -2.0, 1.0)
    return (kappa / b**3) * (D.T @ D)


def bending_energy_reference(positions, n_fil, N, kappa, b):
    """Plain-numpy ``H_b`` (for tests)."""
    r = np.asarray(positions, dtype=float).reshape(n_fil, N, 3)
    t = np.diff(r, axis=1)
    t_hat = t / np.linalg.norm(t, axis=2, keepdims=True)
    cos_theta = np.sum(t_hat[:, 1:] * t_hat[:, :-1], axis=2)
    return kappa / b * np.sum(1.0 - cos_theta)

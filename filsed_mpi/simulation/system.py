"""What is solved: the filament model of docs/model.md §1-3 with its derived units.

A ``FilamentSystem`` holds the constants the kernels need and nothing about how they are
integrated. Simulation units: lengths in ``L``-units as given (``L = 1`` by default), forces in
the chosen force scale ``F_e``; all user-facing times are in ``tau_c`` (docs/model.md §3).

Defaults follow the paper (docs/model.md §3): ``N = 30``, ``L = 1``, ``gamma0 = 5``. The force
scale only sets the clock: by default ``F_e = xi_perp L / (1 time unit)`` so that one simulation
time unit is exactly ``tau_c``; then ``kappa = F_e L^2 / B``.
"""
from dataclasses import dataclass, field

import numpy as np

from ..model.bending import bending_stiffness
from ..model.contacts import add_steric_force, closest_pair, steric_contacts
from ..model.hydrodynamics import FreeSpace, PeriodicBox
from ..model.krylov import Filaments
from ..model.mobility import MOBILITY_KINDS


@dataclass(frozen=True)
class FilamentSystem:
    """``n_fil`` identical filaments of ``N`` beads, sedimenting along ``-z``.

    Parameters
    ----------
    n_fil : int
        Number of filaments (any; the kernels loop over them).
    N : int
        Beads per filament, ``N >= 3``.
    B : float
        Elasto-gravitational number ``F_e L^2 / kappa`` (docs/model.md §3).
    L : float
        Contour length ``(N - 1) b``.
    gamma0 : float
        Bead friction ``6 pi eta a``.
    force : float or None
        Total external force ``F_e`` on one filament; ``None`` picks ``tau_c = 1`` time unit.
    mobility : str
        ``"oseen"`` (paper), ``"rpy"`` or ``"none"`` (free draining), docs/model.md §2.
    pin_separation : bool
        Hold the centre-of-mass separation of two filaments at ``separation_target``.
    separation_target : tuple of float
        ``R_2 - R_1`` to hold, in length units (used only when pinned).
    bead_mass : float or None
        Bead mass of the inertial scheme; ``None`` gives the paper's ``pi / (2 N^3)``.
    steric_stiffness : float
        Stiffness of the steric repulsion between non-bonded beads (``model.contacts``), force
        per length; 0 switches it off (the default: the paper's model has no excluded volume).
    steric_ramp : float
        Depth of the repulsion's onset ramp, in length units: its stiffness grows from 0 at
        contact to ``steric_stiffness`` at this overlap (``model.contacts.steric_magnitude``,
        a C^1 force); 0 (default) is a hard onset.
    kT : float
        Thermal energy in units of ``F_e L`` (0: deterministic); ``thermal_energy`` is it in
        simulation units.
    no_field : bool
        No external force; ``F_e`` still sets the units.
    box : tuple of float or None
        Edges ``(Lx, Ly, Lz)`` of a triply periodic box, in length units (``None``: an
        unbounded fluid). The state keeps unwrapped positions; the hydrodynamics
        (``PeriodicBox``) and the contacts take the minimum image.
    """

    n_fil: int
    N: int
    B: float
    L: float = 1.0
    gamma0: float = 5.0
    force: float | None = None
    mobility: str = "oseen"
    pin_separation: bool = False
    separation_target: tuple = (0.0, 0.0, 0.0)
    bead_mass: float | None = None
    steric_stiffness: float = 0.0
    steric_ramp: float = 0.0
    kT: float = 0.0
    no_field: bool = False
    box: tuple | None = None
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def n_beads(self) -> int:
        return self.n_fil * self.N

    @property
    def b(self) -> float:
        """Bond length ``L / (N - 1)``."""
        return self.L / (self.N - 1)

    @property
    def a(self) -> float:
        """Bead radius ``b / 2`` (shish-kebab)."""
        return 0.5 * self.b

    @property
    def eta(self) -> float:
        """Solvent viscosity from ``gamma0 = 6 pi eta a``."""
        return self.gamma0 / (6.0 * np.pi * self.a)

    @property
    def xi_perp(self) -> float:
        """Perpendicular friction of a rod, ``4 pi eta L / ln(L / b)`` (docs/model.md §3)."""
        return 4.0 * np.pi * self.eta * self.L / np.log(self.L / self.b)

    @property
    def total_force(self) -> float:
        """``F_e``, the total external force on one filament."""
        return self.xi_perp * self.L if self.force is None else float(self.force)

    @property
    def tau_c(self) -> float:
        """``L xi_perp / F_e`` in simulation time units: a rigid rod sediments ``L``."""
        return self.L * self.xi_perp / self.total_force

    @property
    def kappa(self) -> float:
        """Bending rigidity ``F_e L^2 / B``."""
        return self.total_force * self.L**2 / self.B

    @property
    def mass(self) -> float:
        """Bead mass of the inertial scheme (the paper's ``pi / (2 N^3)`` unless given)."""
        return np.pi / (2.0 * self.N**3) if self.bead_mass is None else float(self.bead_mass)

    @property
    def free_draining_velocity(self) -> float:
        """``F_e / (N gamma0)`` (docs/model.md §3), in simulation units."""
        return self.total_force / (self.N * self.gamma0)

    @property
    def mobility_kind(self) -> int:
        return MOBILITY_KINDS[self.mobility]

    @property
    def hydrodynamics(self) -> FreeSpace | PeriodicBox:
        """The hydrodynamics of these beads (``model.hydrodynamics``): free space (or the
        periodic ``box``, RPY only), the ``mobility`` at ``gamma0`` and ``a``, direct summation (``build_integrator`` gives the
        Krylov step the config's summation with ``FreeSpace.summed``). Every use of the
        mobility goes through it."""
        if "hydrodynamics" not in self._cache:
            if self.box is None:
                fluid = FreeSpace(self.mobility_kind, self.gamma0, self.a)
            else:
                fluid = PeriodicBox.named(self.mobility, self.gamma0, self.a, self.box)
            self._cache["hydrodynamics"] = fluid
        return self._cache["hydrodynamics"]

    @property
    def filaments(self) -> Filaments:
        """The chain record ``(n_fil, N, kappa / b^3, pin_separation)`` of the Krylov solve."""
        return Filaments(self.n_fil, self.N, self.kappa / self.b**3, self.pin_separation)

    @property
    def separation(self) -> np.ndarray:
        return np.asarray(self.separation_target, dtype=float)

    @property
    def external_forces(self) -> np.ndarray:
        """Per-bead external force ``(0, 0, -F_e / N)``, shape ``(n, 3)``."""
        if "external" not in self._cache:
            forces = np.zeros((self.n_beads, 3))
            if not self.no_field:
                forces[:, 2] = -self.total_force / self.N
            forces.setflags(write=False)
            self._cache["external"] = forces
        return self._cache["external"]

    @property
    def stiffness(self) -> np.ndarray:
        """One filament's ``K`` (``N x N``, per coordinate); see ``model.bending``."""
        if "stiffness" not in self._cache:
            K = bending_stiffness(self.N, self.kappa, self.b)
            K.setflags(write=False)
            self._cache["stiffness"] = K
        return self._cache["stiffness"]

    def forces_without_bending(self, positions: np.ndarray) -> np.ndarray:
        """External force plus, if switched on, the steric repulsion at ``positions``."""
        if self.steric_stiffness == 0.0:
            return self.external_forces
        forces = self.external_forces.copy()
        add_steric_force(positions, self.n_fil, self.N, self.a, self.steric_stiffness, forces,
                         self.box, self.steric_ramp)
        return forces

    def closest_pair(self, positions, cutoff: float, interfilament_only: bool = False):
        """``model.contacts.closest_pair`` of these beads (the minimum image in a box)."""
        return closest_pair(positions, self.n_fil, self.N, cutoff, interfilament_only, self.box)

    def steric_contacts(self, positions):
        """``model.contacts.steric_contacts`` of these beads (the minimum image in a box)."""
        return steric_contacts(positions, self.n_fil, self.N, self.a, self.box,
                               self.steric_stiffness, self.steric_ramp)

    @property
    def thermal_energy(self) -> float:
        """``kT`` in simulation units (force times length)."""
        return self.kT * self.total_force * self.L

    def to_tau_c(self, t_sim: float) -> float:
        return t_sim / self.tau_c

    def from_tau_c(self, t_tau: float) -> float:
        return t_tau * self.tau_c

    @property
    def velocity_unit(self) -> float:
        """``L / tau_c`` in simulation units: divide a velocity by this to report it."""
        return self.L / self.tau_c

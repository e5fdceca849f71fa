"""Observables of docs/model.md §6, computed from a state (positions and bead velocities) only.

Units on output: lengths in ``L``, velocities in ``L / tau_c``, angles in radians, rates in
``1 / tau_c``. Conventions:

- ``A``: extent along the field, highest minus lowest bead.
- ``v``: centre-of-mass velocity along the field (``-z``), positive when sedimenting.
- ``tilt``: angle of the end-to-end vector in the ``x-z`` plane, ``atan2(dz, dx)``; the rigid
  part of the orientation. ``omega = d tilt / dt``, from the bead velocities (not differences).
- ``D``: deformation asymmetry ``(Delta_1 - Delta_N) / (Delta_1 + Delta_N)`` measured in the
  filament's own frame (the tilt rotated away), with the lowest point located continuously by a
  parabola through the lowest bead and its neighbours (docs/model.md §6 explains why the literal,
  lowest-bead definition is unusable). ``D = 0`` for a filament with no extent along the field.
- ``v_r`` (scene II): ``|v_2z| - |v_1z|``, filament 2 being the upper one.
- ``v_x`` (scene III): ``v_1x - v_2x``, positive when the filaments approach.
- ``separation``: closest centre-to-centre distance of beads of different filaments;
  ``com_separation``: distance of the centres of mass.

Scene ``cloud`` (docs/clouds.md), ``M`` filaments: per filament ``A``, ``v`` and ``tilt``, the
last being the angle of the end-to-end vector to the horizontal plane,
``atan2(dz, sqrt(dx^2 + dy^2))`` (their azimuth is random; for a filament in the ``x-z`` plane
with ``dx > 0`` it is the ``tilt`` above); and of the whole cloud, from the filament centres
``c_f`` (bead means) and their mean ``C``:

- ``v_mean``: mean of the filaments' ``v`` (the velocity of ``C`` along the field), positive
  when sedimenting;
- ``R_g``: radius of gyration of the centres, ``sqrt(mean |c_f - C|^2)`` (a uniform sphere of
  radius ``R`` has ``sqrt(3/5) R``);
- ``centre``: ``C`` in the laboratory frame, 3 components;
- ``n_left``: filaments with ``|c_f - C| > LEFT_FACTOR R``, ``R`` the initial radius.
"""
import numpy as np

from ..model.contacts import closest_interfilament_distance

#: Units of every observable, for result files.
UNITS = {
    "A": "L", "v": "L/tau_c", "D": "1", "tilt": "rad", "omega": "1/tau_c",
    "v_r": "L/tau_c", "v_x": "L/tau_c", "separation": "L", "com_separation": "L",
    "v_mean": "L/tau_c", "R_g": "L", "centre": "L", "n_left": "1",
}
#: A cloud's filament has left it when its centre is farther than this many initial radii
#: from the cloud's centre (``n_left``).
LEFT_FACTOR = 2.0


def tilt_angle(filament: np.ndarray) -> float:
    """``atan2(dz, dx)`` of the end-to-end vector of one filament ``(N, 3)``."""
    end_to_end = filament[-1] - filament[0]
    return float(np.arctan2(end_to_end[2], end_to_end[0]))


def tilt_rate(filament: np.ndarray, velocity: np.ndarray) -> float:
    """Time derivative of ``tilt_angle`` given the bead velocities (simulation units)."""
    dx, dz = filament[-1, 0] - filament[0, 0], filament[-1, 2] - filament[0, 2]
    ux, uz = velocity[-1, 0] - velocity[0, 0], velocity[-1, 2] - velocity[0, 2]
    return float((dx * uz - dz * ux) / (dx * dx + dz * dz))


def deformation_asymmetry(filament: np.ndarray, L: float) -> float:
    """``D`` of one filament ``(N, 3)`` in its own frame, continuous lowest point."""
    theta = tilt_angle(filament)
    x = filament[:, 0] - filament[0, 0]
    z = filament[:, 2] - filament[0, 2]
    # rotate by -theta so that the end-to-end vector is horizontal
    x_body = np.cos(theta) * x + np.sin(theta) * z
    z_body = -np.sin(theta) * x + np.cos(theta) * z
    if np.ptp(z_body) <= 1e-12 * L:
        return 0.0
    low = int(np.argmin(z_body))
    x_low = x_body[low]
    if 0 < low < len(z_body) - 1:
        zm, z0, zp = z_body[low - 1:low + 2]
        curvature = zm - 2.0 * z0 + zp
        if curvature > 0.0:
            # vertex of the parabola through the three lowest beads, in bead-index units; x is
            # then interpolated linearly between the two beads that bracket it, which keeps a
            # mirror-symmetric chain at D = 0 to round-off (a quadratic in x would not)
            s_low = low + np.clip(0.5 * (zm - zp) / curvature, -1.0, 1.0)
            left = min(int(np.floor(s_low)), len(z_body) - 2)
            fraction = s_low - left
            x_low = (1.0 - fraction) * x_body[left] + fraction * x_body[left + 1]
    delta_first = abs(x_body[0] - x_low)
    delta_last = abs(x_body[-1] - x_low)
    return float((delta_first - delta_last) / (delta_first + delta_last))


def elevation_angle(filaments: np.ndarray) -> np.ndarray:
    """``atan2(dz, sqrt(dx^2 + dy^2))`` of the end-to-end vectors of filaments ``(M, N, 3)``."""
    end_to_end = filaments[:, -1] - filaments[:, 0]
    return np.arctan2(end_to_end[:, 2], np.hypot(end_to_end[:, 0], end_to_end[:, 1]))


def measure(scene, system, positions: np.ndarray, velocities: np.ndarray,
            origin=None) -> dict:
    """Every observable ``scene`` defines, at one state. Per-filament ones are arrays.

    ``positions`` and ``velocities`` are ``(n, 3)`` in simulation units; ``origin`` (3,) is
    the integrator's moving frame (``positions + origin`` is the laboratory frame), needed
    for ``centre`` only.
    """
    N, unit_v, tau_c = system.N, system.velocity_unit, system.tau_c
    filaments = positions.reshape(scene.n_fil, N, 3)
    bead_velocities = velocities.reshape(scene.n_fil, N, 3)
    com_velocity = bead_velocities.mean(axis=1) / unit_v
    wanted = set(scene.filament_observables) | set(scene.pair_observables)
    values = {}
    if "A" in wanted:
        values["A"] = np.ptp(filaments[:, :, 2], axis=1) / system.L
    if "v" in wanted:
        values["v"] = -com_velocity[:, 2]
    if "D" in wanted:
        values["D"] = np.array([deformation_asymmetry(f, system.L) for f in filaments])
    if "tilt" in wanted:
        if scene.cloud_observables:
            values["tilt"] = elevation_angle(filaments)
        else:
            values["tilt"] = np.array([tilt_angle(f) for f in filaments])
    if "omega" in wanted:
        values["omega"] = np.array([tilt_rate(f, u) * tau_c
                                    for f, u in zip(filaments, bead_velocities)])
    if "v_r" in wanted:
        values["v_r"] = abs(com_velocity[1, 2]) - abs(com_velocity[0, 2])
    if "v_x" in wanted:
        values["v_x"] = com_velocity[0, 0] - com_velocity[1, 0]
    if "separation" in wanted:
        values["separation"] = closest_interfilament_distance(positions, N) / system.L
    if "com_separation" in wanted:
        centres = filaments.mean(axis=1)
        values["com_separation"] = float(np.linalg.norm(centres[1] - centres[0])) / system.L
    if scene.cloud_observables:
        values.update(cloud_observables(scene, system, filaments, com_velocity, origin))
    return values


def cloud_observables(scene, system, filaments, com_velocity, origin=None) -> dict:
    """``v_mean``, ``R_g``, ``centre`` and ``n_left`` of a cloud (module docstring) from its
    filaments ``(M, N, 3)`` and their centre-of-mass velocities ``(M, 3)`` in ``L/tau_c``."""
    centres = filaments.mean(axis=1)
    centre = centres.mean(axis=0)
    distance = np.sqrt(((centres - centre) ** 2).sum(axis=1))
    shift = np.zeros(3) if origin is None else np.asarray(origin, dtype=float)
    return {"v_mean": float(-com_velocity[:, 2].mean()),
            "R_g": float(np.sqrt(np.mean(distance**2))) / system.L,
            "centre": (centre + shift) / system.L,
            "n_left": int(np.count_nonzero(distance > LEFT_FACTOR * scene.radius * system.L))}


class ObservableSeries:
    """Observables sampled at output times; ``arrays()`` gives ``name -> (n_times, ...)``."""

    def __init__(self, scene, system):
        self.scene = scene
        self.system = system
        self.times = []
        self.samples = []

    def sample(self, time_tau_c: float, positions, velocities, origin=None) -> dict:
        values = measure(self.scene, self.system, positions, velocities, origin)
        self.times.append(time_tau_c)
        self.samples.append(values)
        return values

    def arrays(self) -> dict:
        out = {"t": np.array(self.times)}
        if self.samples:
            for name in self.samples[0]:
                out[name] = np.array([s[name] for s in self.samples])
        return out

    def load(self, arrays: dict) -> None:
        """Restore from ``arrays()`` output (checkpoint restart)."""
        times = np.asarray(arrays["t"])
        names = [k for k in arrays if k != "t"]
        self.times = list(times)
        self.samples = [{name: np.asarray(arrays[name])[i] for name in names}
                        for i in range(len(times))]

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

Thermal runs (``kT > 0`` or ``no_field``; docs/thermal.md) add, per sample:

- ``tangent_correlation``: mean cosine between consecutive bonds, over all filaments;
- ``tangent_correlation_k``: mean ``t_i . t_{i+k}`` for ``k = 1 .. N-2`` (an array);
- ``R_ee``: end-to-end distance of each filament;
- ``com``: centre of mass of each filament in the laboratory frame, ``(n_fil, 3)``;
- ``D_kirkwood``: ``(kT / N^2) sum_ij tr(M_ij) / 3`` at this configuration, and
  ``D_constrained``: ``(kT / (3 N^2)) sum_c 1_c . M~ 1_c``, the same with the projected mobility
  (the short-time centre-of-mass diffusion of the rigid-bond chain), per filament.

``thermal_summary`` turns the series into the run's equilibrium results with their errors.

Scene ``suspension`` (docs/suspensions.md), ``M`` filaments in a periodic box: per filament
``A``, ``v`` and ``tilt`` (the elevation, as for a cloud), and of the whole suspension

- ``v_mean``: mean settling speed of the filaments, relative to zero volume flux;
- ``v_rms_z``, ``v_rms_h``: rms deviation of the filaments' vertical velocities from
  ``v_mean``, and of one horizontal component from the horizontal mean;
- ``cos2``: ``<cos^2 theta>`` of the end-to-end vectors with gravity (1/3 isotropic, 0
  horizontal, 1 aligned); its distribution is that of ``sin(tilt)``;
- ``S_h``: the horizontal structure factor of the filament centres at the smallest wave
  vectors (``horizontal_structure_factor``), the streamers' measure.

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

from ..model.brownian import projected_matrix_times
from ..model.contacts import closest_interfilament_distance
from .statistics import MIN_AVERAGE_SAMPLES, blocking

#: Units of every observable, for result files. Its order is the schema's: ``measure`` gives
#: the observables in this order, and so do summaries and tables (``schema_order``).
UNITS = {
    "A": "L", "v": "L/tau_c", "D": "1", "tilt": "rad", "omega": "1/tau_c",
    "v_r": "L/tau_c", "v_x": "L/tau_c", "separation": "L", "com_separation": "L",
    "tangent_correlation": "1", "tangent_correlation_k": "1", "R_ee": "L", "com": "L",
    "D_kirkwood": "L^2/tau_c", "D_constrained": "L^2/tau_c",
    "v_mean": "L/tau_c", "R_g": "L", "centre": "L", "n_left": "1",
    "v_rms_z": "L/tau_c", "v_rms_h": "L/tau_c", "cos2": "1", "S_h": "1",
}


def schema_order(names, suffix: str = "") -> list:
    """``names`` (observables, or their ``NAME + suffix`` entries such as ``A_error``) in the
    order of ``UNITS``; names outside it after them, in the order given. A run continued from
    a checkpoint reads its series back in the file's (alphabetical) order: this puts them back
    in the order of an uninterrupted run."""
    names = list(names)
    rank = {name + suffix: i for i, name in enumerate(UNITS)}
    return sorted(names, key=lambda name: rank.get(name, len(rank)))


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


def thermal_observables(system, positions: np.ndarray, origin) -> dict:
    """The per-sample thermal observables of the module docstring (``positions`` relative to
    the frame at ``origin``, simulation units)."""
    N, L = system.N, system.L
    filaments = positions.reshape(system.n_fil, N, 3)
    bonds = np.diff(filaments, axis=1)
    t = bonds / np.linalg.norm(bonds, axis=2, keepdims=True)
    by_k = np.array([np.mean(np.sum(t[:, :-k] * t[:, k:], axis=2)) for k in range(1, N - 1)])
    unit_D = L**2 / system.tau_c
    kirkwood, constrained = [], []
    kT = system.thermal_energy
    hydrodynamics = system.hydrodynamics
    for f in filaments:
        M = hydrodynamics.matrix(f)
        kirkwood.append(kT * np.trace(M.reshape(N, 3, N, 3).sum(axis=(0, 2))) / (3 * N**2))
        total = 0.0
        for c in range(3):
            ones = np.zeros(3 * N)
            ones[c::3] = 1.0
            # (the filament's own block M, so any fluid: free space or a periodic box)
            total += ones @ projected_matrix_times(M, np.ascontiguousarray(f), ones, 1, N)
        constrained.append(kT * total / (3 * N**2))
    return {"tangent_correlation": float(by_k[0]), "tangent_correlation_k": by_k,
            "R_ee": np.linalg.norm(filaments[:, -1] - filaments[:, 0], axis=1) / L,
            "com": (filaments.mean(axis=1) + np.asarray(origin)) / L,
            "D_kirkwood": np.array(kirkwood) / unit_D,
            "D_constrained": np.array(constrained) / unit_D}


def elevation_angle(filaments: np.ndarray) -> np.ndarray:
    """``atan2(dz, sqrt(dx^2 + dy^2))`` of the end-to-end vectors of filaments ``(M, N, 3)``."""
    end_to_end = filaments[:, -1] - filaments[:, 0]
    return np.arctan2(end_to_end[:, 2], np.hypot(end_to_end[:, 0], end_to_end[:, 1]))


def measure(scene, system, positions: np.ndarray, velocities: np.ndarray,
            origin=None) -> dict:
    """Every observable ``scene`` defines, at one state. Per-filament ones are arrays.

    ``positions`` and ``velocities`` are ``(n, 3)`` in simulation units; ``origin`` (3,) is
    the integrator's moving frame (``positions + origin`` is the laboratory frame), needed
    for a cloud's ``centre`` and the thermal runs' centre of mass ``com``.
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
        if scene.cloud_observables or scene.box_observables:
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
    if getattr(system, "kT", 0.0) > 0.0 or getattr(system, "no_field", False):
        values.update(thermal_observables(system, positions,
                                          np.zeros(3) if origin is None else origin))
    if scene.cloud_observables:
        values.update(cloud_observables(scene, system, filaments, com_velocity, origin))
    if scene.box_observables:
        values.update(suspension_observables(system, filaments, com_velocity))
    return values


def suspension_observables(system, filaments, com_velocity) -> dict:
    """A suspension's ``v_mean``, ``v_rms_z``, ``v_rms_h``, ``cos2`` and ``S_h`` (module
    docstring) from its filaments ``(M, N, 3)`` and their centre-of-mass velocities ``(M, 3)``
    in ``L/tau_c``, in the periodic ``system.box`` (velocities relative to zero volume flux)."""
    v = -com_velocity[:, 2]
    horizontal = com_velocity[:, :2] - com_velocity[:, :2].mean(axis=0)
    end_to_end = filaments[:, -1] - filaments[:, 0]
    cos_z = end_to_end[:, 2] / np.linalg.norm(end_to_end, axis=1)
    return {"v_mean": float(v.mean()), "v_rms_z": float(np.sqrt(np.mean((v - v.mean()) ** 2))),
            "v_rms_h": float(np.sqrt(np.mean(horizontal**2))),
            "cos2": float(np.mean(cos_z**2)),
            "S_h": horizontal_structure_factor(filaments.mean(axis=1), system.box)}


#: The horizontal wave vectors of ``S_h``, in units of ``(2 pi / Lx, 2 pi / Ly)``.
S_H_MODES = ((1, 0), (0, 1), (1, 1), (1, -1))


def horizontal_structure_factor(centres, box) -> float:
    """``S_h = < |sum_f exp(i k . c_f)|^2 > / M`` over the smallest horizontal wave vectors
    ``S_H_MODES`` (``k_z = 0``) of the filament centres ``c_f`` in ``box``: 1 on average for
    independent uniform centres, above 1 when filaments gather in vertical columns (streamers),
    below 1 when they keep apart. Periodic in the box, so unwrapped centres give the same."""
    M = centres.shape[0]
    total = 0.0
    for mx, my in S_H_MODES:
        phase = 2.0 * np.pi * (mx * centres[:, 0] / box[0] + my * centres[:, 1] / box[1])
        total += np.cos(phase).sum() ** 2 + np.sin(phase).sum() ** 2
    return float(total / (len(S_H_MODES) * M))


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
        names = schema_order(k for k in arrays if k != "t")
        self.times = list(times)
        self.samples = [{name: np.asarray(arrays[name])[i] for name in names}
                        for i in range(len(times))]


#: Units of the entries of ``thermal_summary`` (scalars and arrays).
THERMAL_UNITS = {"tangent_correlation": "1", "tangent_correlation_k": "1", "R_ee2": "L^2",
                 "R_ee": "L", "D_kirkwood": "L^2/tau_c", "D_constrained": "L^2/tau_c",
                 "D_short": "L^2/tau_c", "D_long": "L^2/tau_c", "msd_lag": "tau_c",
                 "msd": "L^2", "samples": "1", "t_start": "tau_c", "bond_separation": "1",
                 "min_samples": "1", "dt": "tau_c"}


def blocked_mean(x) -> tuple:
    """``(mean, standard error)`` of a correlated series ``x`` (first axis: time; any further
    axes are separate series) by blocking, ``statistics.blocking`` (Flyvbjerg and Petersen
    1989, the Lee-Needs-Towler level choice) column by column."""
    x = np.asarray(x, dtype=float)
    mean = x.mean(axis=0)
    if len(x) < 2:
        return mean, np.full_like(mean, np.nan)
    columns = x.reshape(len(x), -1)
    error = np.array([blocking(columns[:, j]).stderr for j in range(columns.shape[1])])
    constant = np.all(columns == columns[0], axis=0)
    if constant.any():  # an all-equal column's mean is its value (the float mean may not be)
        mean = np.where(constant.reshape(np.shape(mean)), x[0], mean)
    return mean, error.reshape(mean.shape) if np.ndim(mean) else float(error[0])


#: A time average differing from its shadow's by more than this many of their combined
#: statistical errors (``sqrt(2)`` x the main run's blocking error) says the step moved it
#: (``statistics_against_shadow``).
STATISTICS_SIGMAS = 4.0


def statistics_against_shadow(main: dict, shadow: dict, names) -> dict | None:
    """The time averages of ``names`` over the second half of a run (``t >= t_final / 2``,
    as the suspension tables take them) against the Richardson shadow's over the same window.

    A many-filament suspension is chaotic: main and shadow (steps of ``2 dt``) diverge
    exponentially, so their trajectories part after a few ``tau_c`` whatever the tolerance,
    and a per-filament final value's error estimate says nothing about the numbers a
    suspension reports, its time averages. Those are right when the shadow's averages agree
    with the main run's within statistics: ``|shadow - main| <= STATISTICS_SIGMAS sqrt(2)
    error`` (``error`` the blocking error of the main average; the shadow's is alike). Only a
    reliable error can fault an average: where blocking finds no plateau (the window holds
    fewer than about 64 correlation times, ``statistics.blocking``) its error is a lower bound,
    and a difference beyond it proves nothing. Returns ``{"name", "difference", "error",
    "ratio"}`` of the reliably estimated observable with the largest ``difference /
    (sqrt(2) error)`` (``ratio``; ``None`` when none is reliable) and ``unreliable``, the
    names whose error is a lower bound; ``None`` when the window holds fewer than
    ``MIN_AVERAGE_SAMPLES`` samples (judge as a trajectory then).
    """
    t = np.asarray(main["t"])
    keep = t >= 0.5 * t[-1]
    if keep.sum() < MIN_AVERAGE_SAMPLES:
        return None
    worst, unreliable = None, []
    for name in names:
        if name not in main or name not in shadow or len(shadow[name]) != len(main[name]):
            continue
        values = np.asarray(main[name], dtype=float)[keep]
        estimate = blocking(values)
        if not estimate.reliable:
            unreliable.append(name)
            continue
        difference = abs(float(np.asarray(shadow[name], dtype=float)[keep].mean()
                               - estimate.mean))
        combined = np.sqrt(2.0) * float(estimate.stderr)
        ratio = difference / combined if combined > 0 else (0.0 if difference == 0 else np.inf)
        if worst is None or ratio > worst["ratio"]:
            worst = {"name": name, "difference": difference, "error": float(estimate.stderr),
                     "ratio": float(ratio)}
    return {"worst": worst, "unreliable": unreliable}


def thermal_summary(main: dict, shadow: dict | None, sampling_interval: float) -> dict:
    """Equilibrium results of a thermal run from its series (``ObservableSeries.arrays()`` of
    the main run and of the Richardson shadow, or ``None``).

    Time averages over the second half of the run (``t >= t_final / 2``), each with
    ``NAME_error`` (blocking, ``blocked_mean``) and ``NAME_bias`` = shadow minus main average:
    the shadow takes steps of ``2 dt`` on the same Brownian path, so for the first-order
    scheme (weak error ``C dt``) this is the leading time-step error of the main run, and
    ``NAME - NAME_bias`` the bias-corrected (extrapolated) value. ``D_short`` and ``D_long``:
    centre-of-mass diffusion ``<|dR|^2> / (6 tau)`` at the shortest lag (one sampling interval)
    and at the longest (an eighth of the averaging window), from non-overlapping increments.
    ``msd_lag``, ``msd``, ``msd_error``: the mean-square displacement against the lag.

    A window of fewer than ``min_samples = statistics.MIN_AVERAGE_SAMPLES`` samples is too
    short for a time average: every value, error and bias is then NaN (and the MSD empty),
    never an average of a handful of samples reported as a result.
    """
    t = np.asarray(main["t"])
    keep = t >= 0.5 * t[-1]
    out = {"samples": int(keep.sum()), "t_start": float(t[keep][0]) if keep.any() else 0.0,
           "min_samples": MIN_AVERAGE_SAMPLES}
    too_few = out["samples"] < MIN_AVERAGE_SAMPLES

    def average(name, transform=lambda x: x):
        values = transform(np.asarray(main[name])[keep])
        mean, error = blocked_mean(values)
        if too_few:
            mean = np.full_like(np.asarray(mean, dtype=float), np.nan)
            return mean, mean.copy(), mean.copy()
        bias = np.full_like(mean, np.nan)
        if shadow is not None and name in shadow and len(shadow[name]) == len(main[name]):
            bias = transform(np.asarray(shadow[name])[keep]).mean(axis=0) - mean
        return mean, error, bias

    for name, key, transform in (("tangent_correlation", "tangent_correlation", None),
                                 ("tangent_correlation_k", "tangent_correlation_k", None),
                                 ("R_ee", "R_ee", lambda x: x.mean(axis=1)),
                                 ("R_ee2", "R_ee", lambda x: (x**2).mean(axis=1)),
                                 ("D_kirkwood", "D_kirkwood", lambda x: x.mean(axis=1)),
                                 ("D_constrained", "D_constrained", lambda x: x.mean(axis=1))):
        mean, error, bias = average(key, transform or (lambda x: x))
        out[name], out[f"{name}_error"], out[f"{name}_bias"] = mean, error, bias
    out["bond_separation"] = np.arange(1, len(np.atleast_1d(out["tangent_correlation_k"])) + 1)

    com = np.asarray(main["com"])[keep]  # (samples, n_fil, 3)
    lags, msd, msd_error = [], [], []
    lag = 1
    while len(com) // lag >= 8 and not too_few:
        increments = com[lag::lag] - com[:-lag:lag]
        squared = np.sum(increments**2, axis=2).mean(axis=1)
        mean, error = blocked_mean(squared)
        lags.append(lag * sampling_interval)
        msd.append(float(mean))
        msd_error.append(float(error))
        lag *= 2
    out["msd_lag"], out["msd"], out["msd_error"] = (np.array(lags), np.array(msd),
                                                    np.array(msd_error))
    for name, index in (("D_short", 0), ("D_long", -1)):
        if lags:
            out[name] = msd[index] / (6.0 * lags[index])
            out[f"{name}_error"] = msd_error[index] / (6.0 * lags[index])
        else:
            out[name] = out[f"{name}_error"] = float("nan")
    return out

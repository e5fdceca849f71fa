"""Deviations of a pair's observable from the isolated filament's, and their power laws.

``deviation`` gives ``y / y0 - 1`` (or ``y - y0``) with first-order errors; ``fit_deviation``
fits its magnitude against the distance with ``fits.fit_power_law`` (docs/model.md §7: e.g.
``|v / v0 - 1| ~ d^-1`` in scene I). Pure functions of arrays.
"""
import numpy as np

from .fits import fit_power_law


def deviation(y, reference, *, relative=True, yerr=None, reference_err=None):
    """Deviation from the isolated filament: ``y / y0 - 1`` (relative) or ``y - y0``.

    Parameters
    ----------
    y : array_like
        Observable of the pair (e.g. ``A`` or ``v``, docs/model.md §6) at each distance.
    reference : float or array_like
        The isolated filament's value ``A0`` or ``v0(B)`` (broadcast against ``y``).
    relative : bool
        Relative (dimensionless) or absolute (units of ``y``) deviation.
    yerr, reference_err : array_like, optional
        Standard errors, propagated to first order (independent errors).

    Returns
    -------
    dev : numpy.ndarray
    dev_err : numpy.ndarray or None
    """
    y = np.asarray(y, dtype=float)
    y0 = np.broadcast_to(np.asarray(reference, dtype=float), y.shape)
    if relative:
        dev = y / y0 - 1.0
    else:
        dev = y - y0
    if yerr is None and reference_err is None:
        return dev, None
    ey = np.zeros_like(y) if yerr is None else np.broadcast_to(np.asarray(yerr, float), y.shape)
    e0 = (np.zeros_like(y) if reference_err is None
          else np.broadcast_to(np.asarray(reference_err, float), y.shape))
    if relative:
        err = np.hypot(ey / np.abs(y0), np.abs(y) * e0 / y0**2)
    else:
        err = np.hypot(ey, e0)
    return dev, err


def fit_deviation(x, y, reference, *, relative=True, yerr=None, reference_err=None,
                  **fit_options):
    """Fit ``|y / y0 - 1|`` (or ``|y - y0|``) against ``x``: e.g. ``|v / v0 - 1| ~ d^-1``.

    The sign of the deviation (``+1`` when ``y > y0``, e.g. a pair sedimenting faster than
    the isolated filament, docs/model.md §7) is ``PowerLawFit.sign``. Points where the deviation is
    exactly zero cannot be fitted in log-log and raise ``FitError``.

    Parameters
    ----------
    x : array_like
        Distance ``d`` in ``L`` (or another abscissa).
    y, reference : array_like
        Observable and the isolated filament's value (``A0``, ``v0``).
    relative : bool
        Fit the relative deviation (default) or the absolute one.
    yerr, reference_err : array_like, optional
        Standard errors, propagated by ``deviation``.
    **fit_options
        Passed to ``fit_power_law`` (``expected``, ``asymptote``, ``min_points``, ...).

    Returns
    -------
    PowerLawFit
    """
    dev, err = deviation(y, reference, relative=relative, yerr=yerr,
                         reference_err=reference_err)
    return fit_power_law(x, dev, yerr=err, **fit_options)

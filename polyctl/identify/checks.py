"""Argument checks of the identification functions: clear errors, naming the unit, before any work.

Each check returns the validated value (a float array, a tuple of field names, ...), so a fit
works only on checked data.
"""

from __future__ import annotations

import numpy as np

from .._validate import check_bool, check_choice, check_float, check_int, check_omega
from ..model.params import FIELDS, ActuatorParams, check_params

__all__ = ["MIN_EXTRA_RESIDUALS", "check_fields", "check_complex_data", "check_real_series",
           "check_weight", "check_count", "check_options", "check_frd", "check_same_omega"]

#: Extra real residuals of nonzero weight required beyond two per free parameter.
MIN_EXTRA_RESIDUALS = 4


def check_fields(fields, name: str = "fit") -> tuple:
    """A non-empty tuple of distinct names from :data:`polyctl.model.params.FIELDS`."""
    if isinstance(fields, str):
        fields = (fields,)
    try:
        names = tuple(fields)
    except TypeError as exc:
        raise TypeError(f"{name} must be a sequence of field names from {list(FIELDS)}, got "
                        f"{fields!r}") from exc
    if not names:
        raise ValueError(f"{name} must name at least one field from {list(FIELDS)}")
    for k in names:
        if not isinstance(k, str) or k not in FIELDS:
            raise ValueError(f"unknown field {k!r} in {name}; valid: {list(FIELDS)}")
    dup = sorted({k for k in names if names.count(k) > 1})
    if dup:
        raise ValueError(f"{name} names {dup} more than once")
    return names


def check_complex_data(x, name: str, unit: str, shape) -> np.ndarray:
    """A complex array of ``shape`` (that of ``omega``), finite and nonzero [unit]."""
    arr = np.asarray(x)
    if not np.iscomplexobj(arr):
        raise TypeError(f"{name} must be complex (magnitude and phase) [{unit}], got a "
                        f"{arr.dtype} array; pass magnitude * exp(1j * phase) or a "
                        f"control.FrequencyResponseData")
    arr = arr.astype(complex)
    if arr.shape != shape:
        raise ValueError(f"{name} must have the shape of omega {shape}, got {arr.shape}")
    bad = ~np.isfinite(arr) | (arr == 0)
    if np.any(bad):
        i = int(np.nonzero(bad)[0][0])
        raise ValueError(f"{name} must be finite and nonzero [{unit}]: {name}[{i}] = {arr[i]!r}")
    return arr


def check_frd(frd, name: str, unit: str) -> tuple[np.ndarray, np.ndarray]:
    """``(omega, response)`` of a SISO continuous-time :class:`control.FrequencyResponseData`.

    ``omega`` [rad/s] passes :func:`polyctl._validate.check_omega`; ``response`` [unit] is the
    complex response on it, checked by :func:`check_complex_data`.
    """
    if frd.ninputs != 1 or frd.noutputs != 1:
        raise ValueError(f"{name} must be a SISO FrequencyResponseData [{unit}], got "
                         f"{frd.ninputs} inputs and {frd.noutputs} outputs")
    if frd.isdtime(strict=True):
        raise ValueError(f"{name} must be a continuous-time FrequencyResponseData, got "
                         f"dt={frd.dt!r} s")
    w = check_omega(frd.omega, f"{name}.omega")
    return w, check_complex_data(np.asarray(frd.frdata)[0, 0], name, unit, w.shape)


def check_same_omega(grids: dict) -> np.ndarray:
    """The one frequency grid [rad/s] that every entry of ``grids`` (name -> array) shares.

    Equal means equal to 1e-12 relative: the same grid, read or computed twice.
    """
    (first, w), *rest = grids.items()
    for name, other in rest:
        if other.shape != w.shape or not np.allclose(other, w, rtol=1e-12, atol=0.0):
            raise ValueError(f"{first} and {name} must be on the same frequencies [rad/s]: "
                             f"{w.size} points over {w[0]:.4g}..{w[-1]:.4g} against "
                             f"{other.size} points over {other[0]:.4g}..{other[-1]:.4g}")
    return w


def check_real_series(x, name: str, unit: str, shape) -> np.ndarray:
    """A real, finite float array of ``shape`` (that of ``t``) [unit]."""
    arr = np.asarray(x)
    if np.iscomplexobj(arr) or not (np.issubdtype(arr.dtype, np.number)
                                    or arr.dtype == bool):
        raise TypeError(f"{name} must be an array of real numbers [{unit}], got dtype "
                        f"{arr.dtype}")
    arr = arr.astype(float)
    if arr.shape != shape:
        raise ValueError(f"{name} must have the shape of t {shape}, got {arr.shape}")
    bad = ~np.isfinite(arr)
    if np.any(bad):
        i = int(np.nonzero(bad)[0][0])
        raise ValueError(f"{name} must be finite [{unit}]: {name}[{i}] = {arr[i]!r}")
    return arr


def check_weight(w, name: str, unit: str, shape) -> np.ndarray:
    """Weights >= 0 [unit], a scalar (broadcast) or an array of ``shape``; at least one > 0."""
    arr = np.asarray(w)
    if np.iscomplexobj(arr) or not np.issubdtype(arr.dtype, np.number):
        raise TypeError(f"{name} must be real weights [{unit}], got dtype {arr.dtype}")
    arr = arr.astype(float)
    if arr.ndim == 0:
        arr = np.full(shape, float(arr))
    if arr.shape != shape:
        raise ValueError(f"{name} must be a scalar or have the shape {shape}, got {arr.shape}")
    bad = ~np.isfinite(arr) | (arr < 0)
    if np.any(bad):
        i = int(np.nonzero(bad)[0][0])
        raise ValueError(f"{name} must be finite and >= 0 [{unit}]: {name}[{i}] = {arr[i]!r}")
    if not np.any(arr > 0):
        raise ValueError(f"{name} must have at least one weight > 0 [{unit}]")
    return arr


def check_count(n_residuals: int, n_free: int, what: str) -> None:
    """At least ``2 n_free + MIN_EXTRA_RESIDUALS`` real residuals of nonzero weight."""
    need = 2 * n_free + MIN_EXTRA_RESIDUALS
    if n_residuals < need:
        raise ValueError(f"too few data: {what} give {n_residuals} real residuals, but "
                         f"{n_free} free parameter(s) need at least {need} "
                         f"(2 per parameter + {MIN_EXTRA_RESIDUALS})")


def check_options(initial, fit, singular, rank_rtol, absolute_sigma, max_nfev, bad_fit="flag"):
    """The options both fits share, validated: ``(initial, free, rank_rtol, max_nfev,
    absolute_sigma)``. ``absolute_sigma`` is a bool (Python, NumPy or a 0-d array), ``bad_fit``
    one of ``"flag"``, ``"raise"``."""
    initial = ActuatorParams.paper() if initial is None else check_params(initial, "initial")
    free = check_fields(fit)
    check_choice(singular, "singular", ("raise", "fix"))
    rank_rtol = check_float(rank_rtol, "rank_rtol", "1", positive=True)
    absolute_sigma = check_bool(absolute_sigma, "absolute_sigma")
    if max_nfev is not None:
        max_nfev = check_int(max_nfev, "max_nfev", 1)
    check_choice(bad_fit, "bad_fit", ("flag", "raise"))
    return initial, free, rank_rtol, max_nfev, absolute_sigma

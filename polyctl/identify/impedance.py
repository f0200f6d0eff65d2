"""Fits to electrochemical impedance data: one spectrum, and spectra at several DC biases.

The model is the exact admittance (eq. 8 corrected, :func:`polyctl.admittance_response`): the
impedance ``Z = V/I = R + 1/(s C (1 + g(s)))`` [ohm], ``s = 2 pi j f``, ``f`` in hertz, the
conventions of :mod:`polyctl.model.exact`. The residuals are those of
:func:`~polyctl.identify.fit_frequency_response` on the admittance ``1/Z``: the real and imaginary
parts of ``log(model / data)``, error of the log-magnitude [neper] and of the phase [rad]; they are
the same, up to sign, for ``Z`` and ``1/Z``.

What an impedance spectrum determines
-------------------------------------
``Cm`` does not enter ``Z``: no electrical measurement determines it (a ``ValueError`` says so).
With ``h`` held, ``Z`` depends on ``R``, on ``C h/delta`` (the diffusion capacitance, the
low-frequency limit of the impedance's capacitance is ``C (1 + h/delta)``), on ``h^2/D`` (the
diffusion time) and on ``C`` alone only through the double-layer current ``s C``, which is
comparable with the diffusion current ``C sqrt(s D)/delta`` only near ``s = D/delta^2``:
3.2e5 rad/s (51 kHz) for Table 1. Below that, ``C`` and ``delta`` are determined only as
``C/delta``: over 0.01-100 Hz with 1% noise at 10 points a decade the standard errors of ``C`` and
``delta`` fitted together are about 2000% for Table 1, against 0.4% with ``delta`` held (``h`` and
``delta`` are geometry and the double-layer thickness, which the fit's caller usually knows
better than a spectrum does). The default ``fit`` is therefore ``("D", "R", "C")``.

A near-degeneracy is not an exact one: the Jacobian keeps full rank, so the rank check of
:mod:`polyctl.identify.lsq` passes. :func:`fit_impedance` adds a check for it: a free parameter
whose relative standard error exceeds ``max_rel_stderr`` is one of the fit's ``problems``
(``success`` False), and the message names the products of the poorly determined parameters that
the data do fix (``C/delta`` here) with their standard errors.

Several biases
--------------
:func:`fit_bias_curves` fits one spectrum per DC bias, with the fields of ``shared`` fitted once,
common to every bias (what does not change with the redox level: geometry, or an electrolyte
resistance), and returns the curves over bias as :attr:`BiasFit.table`, the plain record
``{"bias": [V], "D": [m^2/s], "R": [ohm], "C": [F], "Cm": [m/C]}`` (one array each, biases
ascending) that ``polyctl.model.LargeSignalActuator.from_bias_table`` takes.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize as so
from numpy.typing import ArrayLike

from .._validate import check_bool, check_float
from ..model.exact import admittance_response, displacement_response
from ..model.params import ActuatorParams
from .checks import check_count, check_fields, check_frequency_units, check_options, check_weight
from .frequency import fit_frequency_response
from .identifiability import _greedy_basis, _integer_vectors, identifiability, remedy
from .lsq import jacobian, run
from .result import Combination, FitResult, Identifiability

__all__ = ["IMPEDANCE_FIT", "MAX_REL_STDERR", "fit_impedance", "impedance_data",
           "practical_identifiability", "poorly_determined", "BiasFit", "fit_bias_curves", "BIAS_TABLE_KEYS"]

#: Fields fitted by default by :func:`fit_impedance`: ``delta`` (and ``h``) held, since below
#: ``D/delta^2`` the spectrum determines ``C`` and ``delta`` only as ``C/delta``.
IMPEDANCE_FIT = ("D", "R", "C")
#: Largest relative standard error [1] of a free parameter :func:`fit_impedance` accepts: above
#: it the data do not determine the parameter to better than this factor and the fit says so
#: (10%: five times the 2% a fit from a good spectrum reaches).
MAX_REL_STDERR = 0.1
#: Keys of :attr:`BiasFit.table`, the record ``polyctl.model.LargeSignalActuator.from_bias_table``
#: takes: DC bias [V] and the parameter at each [field units].
BIAS_TABLE_KEYS = ("bias", "D", "R", "C", "Cm")

# Largest |phase| of Z [deg] accepted when phase_deg is given.
_PHASE_LIMIT_DEG = 180.0
# A phase_deg within +-pi everywhere while the model's phase reaches beyond this [deg] is most
# likely in radians (a capacitive cell's impedance is near -90 degrees below its corner).
_RADIANS_HINT_DEG = 10.0
# Share of the frequencies at which the phase of Z may have the sign opposite to a capacitive
# cell's (negative) before the data are refused as exported with the other sign convention.
_WRONG_SIGN_SHARE = 0.5

# |cosine| between a product and an undetermined direction below which it counts as orthogonal
_NULL_TOL = 1e-3

# the impedance's likely unit errors, by factor: (factor, what it matches)
_IMPEDANCE_UNITS = ((1e-3, "kohm instead of ohm (multiply by 1000)"),
                    (1e3, "mohm instead of ohm (divide by 1000)"))


def _check_f_hz(f_hz: ArrayLike, name: str = "f_hz") -> np.ndarray:
    arr = np.asarray(f_hz)
    if np.iscomplexobj(arr) or not np.issubdtype(arr.dtype, np.number) or arr.dtype == bool:
        raise TypeError(f"{name} must be an array of real frequencies [Hz], got dtype {arr.dtype}")
    arr = arr.astype(float)
    if arr.ndim != 1 or arr.size < 2:
        raise ValueError(f"{name} must be a 1-D array of at least 2 frequencies [Hz], got shape "
                         f"{arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        i = int(np.nonzero(~np.isfinite(arr) | (arr <= 0))[0][0])
        raise ValueError(f"{name} must be finite and > 0 [Hz]: {name}[{i}] = {arr[i]!r}")
    if np.any(np.diff(arr) <= 0):
        i = int(np.nonzero(np.diff(arr) <= 0)[0][0])
        raise ValueError(f"{name} must be strictly increasing [Hz]: {name}[{i}] = {arr[i]!r}, "
                         f"{name}[{i + 1}] = {arr[i + 1]!r}")
    return arr


def _complex(x, name: str, unit: str, shape: tuple) -> np.ndarray:
    arr = np.asarray(x)
    if not np.iscomplexobj(arr):
        raise TypeError(f"{name} must be complex [{unit}], got a {arr.dtype} array; pass "
                        f"magnitude= and phase_deg= for a magnitude and phase")
    arr = arr.astype(complex)
    if arr.shape != shape:
        raise ValueError(f"{name} must have the shape of f_hz {shape}, got {arr.shape}")
    bad = ~np.isfinite(arr) | (arr == 0)
    if np.any(bad):
        i = tuple(int(v[0]) for v in np.nonzero(bad))
        raise ValueError(f"{name} must be finite and nonzero [{unit}]: {name}[{i}] = {arr[i]!r}")
    return arr


def _real(x, name: str, unit: str, shape: tuple, positive: bool) -> np.ndarray:
    arr = np.asarray(x)
    if np.iscomplexobj(arr) or not np.issubdtype(arr.dtype, np.number) or arr.dtype == bool:
        raise TypeError(f"{name} must be real [{unit}], got dtype {arr.dtype}")
    arr = arr.astype(float)
    if arr.shape != shape:
        raise ValueError(f"{name} must have the shape of f_hz {shape}, got {arr.shape}")
    bad = ~np.isfinite(arr) | ((arr <= 0) if positive else False)
    if np.any(bad):
        i = tuple(int(v[0]) for v in np.nonzero(bad))
        rule = "finite and > 0" if positive else "finite"
        raise ValueError(f"{name} must be {rule} [{unit}]: {name}[{i}] = {arr[i]!r}")
    return arr


def impedance_data(f_hz: ArrayLike, Z: ArrayLike | None = None, *, admittance: ArrayLike | None = None,
                   magnitude: ArrayLike | None = None, phase_deg: ArrayLike | None = None,
                   terminal: bool = False, shape: tuple | None = None) -> np.ndarray:
    """The impedance ``Z = V/I`` [ohm] of the model's convention from any of the forms accepted.

    Exactly one form: ``Z`` complex [ohm]; ``admittance`` ``I/V`` complex [S]; or ``magnitude``
    ``|Z|`` [ohm] with ``phase_deg``, the phase of ``Z`` [deg] (negative for a capacitive cell), the
    two columns an impedance analyser exports.

    Parameters
    ----------
    f_hz : array_like, shape (n,)
        Frequencies [Hz], finite, > 0, strictly increasing.
    Z : array_like of complex, optional
        Impedance [ohm].
    admittance : array_like of complex, optional
        Admittance ``I/V`` [S].
    magnitude : array_like, optional
        ``|Z|`` [ohm], > 0 (with ``phase_deg``).
    phase_deg : array_like, optional
        Phase of ``Z`` [deg], within +-180 (with ``magnitude``).
    terminal : bool, optional
        The data are across the trilayer's two double layers in series (eq. 9): twice the
        model's ``1/admittance_response``; they are halved. Default False (the model's ``Z``).
    shape : tuple of int, optional
        Shape required of the data; default ``(n,)``. :func:`fit_bias_curves` passes
        ``(n_bias, n)``.

    Returns
    -------
    numpy.ndarray
        ``Z`` [ohm] in the model's convention, complex, of ``shape``.

    Raises
    ------
    TypeError
        No form or more than one, or real data for a complex form.
    ValueError
        Bad frequencies, another shape, non-finite or zero data, a phase beyond 180 degrees.

    Examples
    --------
    >>> f = np.array([0.1, 1.0, 10.0])
    >>> Z = impedance_data(f, magnitude=[2.0, 2.0, 2.0], phase_deg=[-90.0, -45.0, 0.0])
    >>> np.round(Z, 6)
    array([0.      -2.j      , 1.414214-1.414214j, 2.      +0.j      ])
    >>> np.allclose(impedance_data(f, admittance=1.0 / Z), Z)
    True
    """
    f = _check_f_hz(f_hz)
    shape = (f.size,) if shape is None else tuple(shape)
    forms = [k for k, v in (("Z", Z), ("admittance", admittance), ("magnitude", magnitude))
             if v is not None]
    if (magnitude is None) != (phase_deg is None):
        raise TypeError("magnitude [ohm] and phase_deg [deg] go together: give both or neither")
    if len(forms) != 1:
        raise TypeError(f"give the data in exactly one form: Z (complex, ohm), admittance "
                        f"(complex, S) or magnitude (ohm) with phase_deg (deg); got "
                        f"{forms or 'none'}")
    if Z is not None:
        z = _complex(Z, "Z", "ohm", shape)
    elif admittance is not None:
        z = 1.0 / _complex(admittance, "admittance", "S", shape)
    else:
        mag = _real(magnitude, "magnitude", "ohm", shape, positive=True)
        ph = _real(phase_deg, "phase_deg", "deg", shape, positive=False)
        if np.any(np.abs(ph) > _PHASE_LIMIT_DEG):
            i = tuple(int(v[0]) for v in np.nonzero(np.abs(ph) > _PHASE_LIMIT_DEG))
            raise ValueError(f"phase_deg must be within +-{_PHASE_LIMIT_DEG:g} [deg]: "
                             f"phase_deg[{i}] = {ph[i]!r}")
        z = mag * np.exp(1j * np.deg2rad(ph))
    if check_bool(terminal, "terminal"):
        z = 0.5 * z
    return z


def _check_impedance_units(Z: np.ndarray, model: np.ndarray) -> None:
    """Refuse a phase convention or a magnitude unit that is most likely not the model's."""
    wrong = float(np.mean(np.angle(Z) * np.sign(np.angle(model)) < 0))
    if wrong > _WRONG_SIGN_SHARE:
        raise ValueError(f"the phase of Z has the sign opposite to the model's (negative: a "
                         f"capacitive cell) at {wrong:.0%} of the frequencies: the analyser most "
                         f"likely exports -phase (or Z' and -Z'' as Z' and Z''); negate phase_deg "
                         f"(or conjugate Z). Pass check_units=False if the data really are so.")
    ratio = float(np.median(np.abs(Z) / np.abs(model)))
    if 1e-2 <= ratio <= 1e2:
        return
    cause = "most likely in other units"
    for factor, what in _IMPEDANCE_UNITS:
        if factor / 3 <= ratio <= 3 * factor:
            cause = f"most likely in {what}"
    raise ValueError(f"Z is {ratio:.3g} times the impedance of `initial` (median over f_hz): "
                     f"{cause}. Pass check_units=False if this actuator really is that different "
                     f"from `initial`.")


def _impedance_hint(direction: dict) -> str:
    keys = set(direction)
    if keys == {"Cm"}:
        return ("Cm does not enter the impedance: no electrical measurement determines it; fit it "
                "from displacement data (fit_frequency_response(displacement=...)) with these "
                "parameters held.")
    if {"C", "delta"} <= keys:
        return ("Below D/delta^2 the impedance determines C and delta only as C/delta: hold delta "
                "(or C) at a known value, or measure up to D/delta^2.")
    return remedy(direction, False, True)


def practical_identifiability(fit: FitResult, max_rel_stderr: float = MAX_REL_STDERR
                              ) -> tuple[tuple, list]:
    """The free parameters a fit determines only poorly, and the products of them it does fix.

    An exact invariance shows as a rank deficiency (:mod:`polyctl.identify.identifiability`); a
    near one (``C`` and ``delta`` of an impedance spectrum below ``D/delta^2``) keeps full rank
    and shows only as large standard errors. This names it.

    Parameters
    ----------
    fit : FitResult
        A fit.
    max_rel_stderr : float, optional
        Relative standard error [1], > 0, above which a free parameter counts as not determined.

    Returns
    -------
    poor : tuple of str
        Free fields with a relative standard error above ``max_rel_stderr`` (in the order of
        ``fit.free``).
    products : list of Combination
        Simple products of the fields of ``poor`` (exponents within +-2) whose relative standard
        error is at most ``max_rel_stderr``, at most ``len(poor) - 1`` independent ones, simplest
        first.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> f = np.logspace(-2, 2, 41)
    >>> Z = 1.0 / pc.admittance_response(p, 2j * np.pi * f)
    >>> re, im = 0.01 * np.random.default_rng(0).standard_normal((2, 41))   # 1% noise
    >>> fit = pc.identify.fit_impedance(f, Z * (1 + re + 1j * im), fit=("D", "R", "C", "delta"),
    ...                                 singular="fix")
    >>> fit.success
    False
    >>> poor, products = practical_identifiability(fit)
    >>> poor, [c.name for c in products]
    (('C', 'delta'), ['C/delta'])
    """
    limit = check_float(max_rel_stderr, "max_rel_stderr", "1", positive=True)
    return poorly_determined(fit.free, fit.rel_stderr, fit.covariance, fit.params.as_dict(),
                             fit.identifiable.null_directions, limit)


def poorly_determined(free: tuple, rel_stderr: dict, covariance: np.ndarray, values: dict,
                      null_directions: Sequence[dict], limit: float) -> tuple[tuple, list]:
    """:func:`practical_identifiability` from the parts of any fit in log-parameters.

    Parameters
    ----------
    free : tuple of str
        Names of the fitted parameters, the order of ``covariance``.
    rel_stderr : dict of str -> float
        Relative standard error of each [1].
    covariance : ndarray, shape (n, n)
        Covariance of the log-parameters [1].
    values : dict of str -> float
        Value of each parameter (> 0) [its unit].
    null_directions : sequence of dict
        Exact invariances, name -> exponent (:attr:`Identifiability.null_directions`).
    limit : float
        Relative standard error [1] above which a parameter counts as not determined.

    Returns
    -------
    poor : tuple of str
        As :func:`practical_identifiability`.
    products : list of Combination
        As :func:`practical_identifiability`.

    Examples
    --------
    Two parameters known only through their ratio:

    >>> cov = np.array([[1.0, 1.0], [1.0, 1.0 + 1e-6]])
    >>> poor, products = poorly_determined(("a", "b"), {"a": 1.0, "b": 1.0}, cov,
    ...                                    {"a": 2.0, "b": 4.0}, (), 0.1)
    >>> poor, [(c.name, c.value) for c in products]
    (('a', 'b'), [('a/b', 0.5)])
    """
    poor_idx = [i for i, k in enumerate(free) if not rel_stderr[k] <= limit]
    poor = tuple(free[i] for i in poor_idx)
    if len(poor_idx) < 2:
        return poor, []
    cands = _integer_vectors(len(poor_idx))
    full = np.zeros((len(cands), len(free)))
    full[:, poor_idx] = cands
    cov = np.nan_to_num(np.asarray(covariance, dtype=float), nan=np.inf)
    rel = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", full, cov, full), 0.0))
    # a product along an exact invariance has no variance in the pseudo-inverse: it is not fixed
    ok = rel <= limit
    unit = full / np.linalg.norm(full, axis=1, keepdims=True)
    for d in null_directions:
        n = np.array([float(d.get(k, 0.0)) for k in free])
        ok &= np.abs(unit @ (n / np.linalg.norm(n))) < _NULL_TOL
    chosen = _greedy_basis(full, ok, len(poor_idx) - 1)
    products = []
    for w in chosen:
        exps = {free[i]: int(w[i]) for i in range(len(free)) if w[i] != 0}
        val = math.exp(sum(e * math.log(values[k]) for k, e in exps.items()))
        r = float(np.sqrt(max(float(w @ cov @ w), 0.0)))
        products.append(_combination(exps, val, val * r))
    return poor, products


def _combination(exps: dict, value: float, stderr: float) -> Combination:
    num = [k if e == 1 else f"{k}^{e}" for k, e in exps.items() if e > 0]
    den = [k if e == -1 else f"{k}^{-e}" for k, e in exps.items() if e < 0]
    name = ("*".join(num) if num else "1") + ("/" + "/".join(den) if den else "")
    return Combination(name, exps, value, stderr)


def _poor_problem(fit: FitResult, limit: float) -> str | None:
    poor, products = practical_identifiability(fit, limit)
    if not poor:
        return None
    errs = ", ".join(f"{k} {fit.rel_stderr[k]:.3g}" if math.isfinite(fit.rel_stderr[k])
                     else f"{k} inf" for k in poor)
    text = (f"the data do not determine {', '.join(poor)} (relative standard errors {errs}, "
            f"above max_rel_stderr={limit:g})")
    if products:
        text += ("; they fix only " + ", ".join(f"{c.name} = {c.value:.4g} "
                                                 f"(relative standard error {c.rel_stderr:.2g})"
                                                 for c in products))
    if {"C", "delta"} <= set(poor):
        corner = fit.initial.D / fit.initial.delta ** 2 / (2 * math.pi)  # [Hz]
        text += (f": below D/delta^2 (at `initial` {corner:.3g} Hz) the double-layer current s C "
                 f"is too small to separate C from delta; hold delta (or C) at a known value, or "
                 f"measure up to that frequency")
    else:
        text += ": hold them at known values, or measure over a wider band"
    return text


def fit_impedance(f_hz: ArrayLike, Z: ArrayLike | None = None, *, admittance: ArrayLike | None = None,
                  magnitude: ArrayLike | None = None, phase_deg: ArrayLike | None = None,
                  initial: ActuatorParams | None = None, fit: str | Sequence[str] = IMPEDANCE_FIT,
                  weights: float | ArrayLike | None = None, terminal: bool = False,
                  absolute_sigma: bool = False, singular: str = "raise", rank_rtol: float = 1e-7,
                  max_rel_stderr: float = MAX_REL_STDERR, max_nfev: int | None = None,
                  bad_fit: str = "flag", check_units: bool = True) -> FitResult:
    """Fit the physical parameters to an electrochemical impedance spectrum ``Z = V/I``.

    The model is ``Z = 1/admittance_response(p, 2 pi j f)`` (eq. 8 corrected); the fit is that of
    :func:`~polyctl.identify.fit_frequency_response` on the admittance ``1/Z`` (log-magnitude and
    phase residuals, Levenberg-Marquardt in the log-parameters, its checks at the solution), with
    a check more: a free parameter whose relative standard error exceeds ``max_rel_stderr`` makes
    the fit fail, naming what the data do fix (see :mod:`polyctl.identify.impedance`).

    Parameters
    ----------
    f_hz : array_like, shape (n,)
        Frequencies [Hz], finite, > 0, strictly increasing.
    Z : array_like of complex, shape (n,), optional
        Measured impedance ``V/I`` [ohm]. Exactly one of ``Z``, ``admittance`` and
        ``magnitude``/``phase_deg`` is given (:func:`impedance_data`).
    admittance : array_like of complex, shape (n,), optional
        Measured admittance ``I/V`` [S] instead.
    magnitude : array_like, shape (n,), optional
        ``|Z|`` [ohm], with ``phase_deg``, the phase of ``Z`` [deg] (negative for a capacitive
        cell), as an impedance analyser exports them.
    phase_deg : array_like, shape (n,), optional
        See ``magnitude``.
    initial : ActuatorParams, optional
        Starting point and values of the held fields. Default :meth:`ActuatorParams.paper`.
    fit : sequence of str
        Fields to fit. Default :data:`IMPEDANCE_FIT` ``("D", "R", "C")``; ``Cm`` does not enter the
        impedance and is refused (``ValueError``); ``h`` with ``delta`` and ``D`` is an exact
        invariance (``ValueError``, or held with ``singular="fix"``); ``C`` with ``delta`` is
        determined only as ``C/delta`` below ``D/delta^2``, which ``max_rel_stderr`` reports:
        the fit then fails (``success=False``, the message names ``C/delta``) and its ``params``
        are those of the fit with ``delta`` held at ``initial`` (``C`` from ``C/delta`` there:
        right only if that ``delta`` is), not the undetermined pair.
    weights : float or array_like of shape (n,), optional
        Inverse standard deviation of the noise of ``log Z`` [1/neper] (100 for 1% noise); zero
        drops a point. Default 1.
    terminal : bool
        ``Z`` is measured across the trilayer's two double layers in series (eq. 9), twice the
        model's impedance; it is halved. Default False.
    absolute_sigma : bool
        The weights are exact inverse standard deviations (covariance not scaled by the residual
        variance; a chi-square check of the residuals).
    singular : {"raise", "fix"}
        An exact invariance among ``fit``: raise a ``ValueError`` naming it, or hold it at
        ``initial``. ``C`` with ``delta``, whose rank the noise may take at the solution, is
        reported as above either way (``success=False``), not raised.
    rank_rtol : float
        Singular values of the Jacobian below this share of the largest count as zero [1].
    max_rel_stderr : float
        Largest relative standard error [1], > 0, of a free parameter for the fit to pass
        (default :data:`MAX_REL_STDERR`, 10%).
    max_nfev : int, optional
        Limit on residual evaluations.
    bad_fit : {"flag", "raise"}
        A fit that fails a check: returned with ``success=False`` and its ``problems``, or a
        ``ValueError`` naming them.
    check_units : bool
        Refuse, before fitting, a phase of the opposite sign to the model's at most frequencies
        (an analyser exporting ``-phase``), a ``phase_deg`` that looks like radians, and a
        magnitude 100 times from the impedance of ``initial`` (kohm or mohm). Default True.

    Returns
    -------
    FitResult
        As :func:`~polyctl.identify.fit_frequency_response` (``kind="frequency"``, its
        ``data["admittance"]`` is ``1/Z`` [S] and ``data["omega"]`` is ``2 pi f_hz`` [rad/s];
        ``data["f_hz"]`` and ``data["impedance"]`` [ohm] are added).

    Raises
    ------
    TypeError
        No data form or more than one, real data for ``Z`` or ``admittance``, a bad ``initial``.
    ValueError
        Bad frequencies or data, ``Cm`` in ``fit``, an exact invariance with
        ``singular="raise"``, a likely unit or sign error, too few points, or a failed check
        with ``bad_fit="raise"``.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> true = p.scaled(D=1.5, R=0.7, C=1.3)
    >>> f = np.logspace(-2, 2, 41)                                    # [Hz]
    >>> Z = 1.0 / pc.admittance_response(true, 2j * np.pi * f)         # [ohm]
    >>> fit = pc.identify.fit_impedance(f, Z, initial=p)
    >>> fit.success, [round(getattr(fit.params, k) / getattr(true, k), 6) for k in fit.free]
    (True, [1.0, 1.0, 1.0])
    >>> pc.identify.fit_impedance(f, Z, fit=("R", "Cm"))
    Traceback (most recent call last):
    ...
    ValueError: Cm does not enter the impedance: no electrical measurement determines it; ...
    """
    initial, free, rank_rtol, max_nfev, absolute_sigma = check_options(
        initial, fit, singular, rank_rtol, absolute_sigma, max_nfev, bad_fit)
    limit = check_float(max_rel_stderr, "max_rel_stderr", "1", positive=True)
    if "Cm" in free:
        raise ValueError(_impedance_hint({"Cm": 1}) + f" (fit={free})")
    z = impedance_data(f_hz, Z, admittance=admittance, magnitude=magnitude, phase_deg=phase_deg,
                       terminal=terminal)
    f = np.asarray(f_hz, dtype=float)
    w = 2.0 * np.pi * f
    wts = check_weight(1.0 if weights is None else weights, "weights", "1/neper", w.shape)
    if check_bool(check_units, "check_units"):
        z_init = 1.0 / admittance_response(initial, 1j * w)
        if phase_deg is not None:
            ph = np.asarray(phase_deg, dtype=float)
            if (np.max(np.abs(ph)) <= math.pi
                    and np.max(np.abs(np.degrees(np.angle(z_init)))) > _RADIANS_HINT_DEG):
                raise ValueError(f"phase_deg stays within +-pi ({np.max(np.abs(ph)):.3g} at most) "
                                 f"where the impedance of `initial` reaches "
                                 f"{np.max(np.abs(np.degrees(np.angle(z_init)))):.0f} degrees: "
                                 f"phase_deg is most likely in radians; give degrees "
                                 f"(numpy.degrees). Pass check_units=False if the data really are "
                                 f"so.")
        _check_impedance_units(z, z_init)
    n_weighted = 2 * int(np.count_nonzero(wts))
    check_count(n_weighted, len(free), f"{w.size} frequencies"
                + (f" ({2 * w.size - n_weighted} residuals at weight 0)"
                   if n_weighted < 2 * w.size else ""))
    y = 1.0 / z
    s = 1j * w

    def residual(p):
        e = np.log(admittance_response(p, s) / y)
        return np.concatenate([wts * e.real, wts * e.imag])

    # the simplest model: a constant gain and phase (weighted means of Re and Im of log y)
    lg = np.log(y)
    null = np.concatenate([wts * (part - float(np.sum(wts**2 * part) / np.sum(wts**2)))
                           for part in (lg.real, lg.imag)])
    segments = (slice(0, w.size), slice(w.size, 2 * w.size))
    scale = float(np.sqrt(2 * np.sum(wts**2)))
    data = {"omega": w, "displacement": None, "admittance": y, "weights": {"admittance": wts},
            "f_hz": f, "impedance": z}
    args = (residual, initial, free)
    rest = (rank_rtol, absolute_sigma, max_nfev, _impedance_hint, data, n_weighted)
    pair = {"C", "delta"} <= set(free)
    try:
        res = run("frequency", *args, singular, *rest, null=null, segments=segments,
                  scale=scale, bad_fit="flag")
        lost = ""
    except ValueError as exc:
        # C and delta free: the rank the data lose is theirs (below D/delta^2), by noise at one
        # solution and not at another; reported as their poor determination is, not raised
        if not (pair and "C/delta" in str(exc)):
            raise
        res = run("frequency", *args, "fix", *rest, null=null, segments=segments, scale=scale,
                  bad_fit="flag")
        lost = str(exc).split(": ", 1)[-1]
    problems = list(res.problems)
    extra = _poor_problem(res, limit) or lost
    if extra:
        problems.append(extra)
    if problems and bad_fit == "raise":
        raise ValueError("the impedance fit failed its checks: " + "; ".join(problems))
    message = res.message
    if extra:
        message = (f"{message}; NOT a good fit: {extra}" if res.success
                   else f"{message}; {extra}")
    params = res.params
    if extra and pair and (lost or max(res.rel_stderr["C"], res.rel_stderr["delta"]) > limit):
        # the data fix C/delta, not each: the parameters reported hold delta where it started
        held = fit_impedance(f, admittance=y, initial=initial,
                             fit=tuple(k for k in free if k != "delta"), weights=weights,
                             absolute_sigma=absolute_sigma, singular=singular,
                             rank_rtol=rank_rtol, max_rel_stderr=limit, max_nfev=max_nfev,
                             check_units=False)
        params = held.params
        message += (f"; params hold delta at its initial {initial.delta:.4g} m (C = "
                    f"{params.C:.4g} F from C/delta there, right only if delta is)")
        if not held.success:  # what even the fit with delta held cannot do
            problems.extend(f"with delta held: {t}" for t in held.problems)
            message += "; with delta held: " + "; ".join(held.problems)
    return dataclasses.replace(res, params=params, problems=tuple(problems),
                               success=res.success and not extra, message=message)


@dataclass(frozen=True, eq=False)
class BiasFit:
    """Outcome of :func:`fit_bias_curves`: the parameters at each DC bias.

    Attributes
    ----------
    bias : ndarray, shape (k,)
        The DC biases [V], ascending.
    fits : tuple of FitResult
        The fit at each bias (the fields of :attr:`shared` held at their common values), with its
        standard errors, identifiability and checks.
    shared : dict of str -> float
        The common value of each field of ``shared`` [field units] (empty without ``shared``).
    shared_stderr : dict of str -> float
        Its standard error [field units], from the joint fit.
    shared_identifiable : Identifiability or None
        What the joint fit determines (columns: the shared fields, then ``"field@i"`` for the
        field at the ``i``-th bias); None without ``shared``.
    success : bool
        Every fit passed its checks (and the joint fit converged).
    problems : tuple of str
        One sentence per failed check, naming the bias.
    message : str
        The outcome in words.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> f = np.logspace(-2, 2, 41)
    >>> bias = np.array([-0.5, 0.0, 0.5])
    >>> curves = [p.scaled(D=float(np.exp(0.6 * b))) for b in bias]
    >>> Z = np.array([1.0 / pc.admittance_response(q, 2j * np.pi * f) for q in curves])
    >>> bf = pc.identify.fit_bias_curves(bias, f, Z, initial=p)
    >>> bf.success, np.round(bf.table["D"] / p.D, 6).tolist()
    (True, [0.740818, 1.0, 1.349859])
    """

    bias: np.ndarray
    fits: tuple
    shared: dict
    shared_stderr: dict
    shared_identifiable: Identifiability | None
    success: bool
    problems: tuple = ()
    message: str = field(default="", repr=False)

    @property
    def params(self) -> tuple:
        """The fitted :class:`~polyctl.ActuatorParams` at each bias, in the order of :attr:`bias`."""
        return tuple(fit.params for fit in self.fits)

    @property
    def table(self) -> dict:
        """The curves over bias: ``{"bias": [V], "D": [m^2/s], "R": [ohm], "C": [F], "Cm": [m/C]}``.

        One float array of the biases' length each (:data:`BIAS_TABLE_KEYS`), biases ascending:
        the record ``polyctl.model.LargeSignalActuator.from_bias_table`` takes. A field held
        is the value of ``initial`` (``Cm`` from impedance data alone, which do not contain it).
        """
        out = {"bias": np.array(self.bias, dtype=float)}
        for k in BIAS_TABLE_KEYS[1:]:
            out[k] = np.array([getattr(p, k) for p in self.params])
        return out

    @property
    def stderr(self) -> dict:
        """Standard error [field units] of each fitted field at each bias (arrays; a shared field
        repeats its joint standard error)."""
        out = {}
        for k in self.fits[0].free:
            out[k] = np.array([fit.stderr[k] for fit in self.fits])
        for k, v in self.shared_stderr.items():
            out[k] = np.full(len(self.fits), v)
        return out


def _bias_array(bias: ArrayLike) -> np.ndarray:
    arr = np.asarray(bias)
    if np.iscomplexobj(arr) or not np.issubdtype(arr.dtype, np.number) or arr.dtype == bool:
        raise TypeError(f"bias must be an array of real DC voltages [V], got dtype {arr.dtype}")
    arr = arr.astype(float)
    if arr.ndim != 1 or arr.size < 1:
        raise ValueError(f"bias must be a 1-D array of DC biases [V], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"bias must be finite [V], got {arr.tolist()!r}")
    if np.unique(arr).size != arr.size:
        raise ValueError(f"bias must hold distinct DC biases [V], got {arr.tolist()!r}")
    return arr


def fit_bias_curves(bias: ArrayLike, f_hz: ArrayLike, Z: ArrayLike | None = None, *,
                    admittance: ArrayLike | None = None, magnitude: ArrayLike | None = None,
                    phase_deg: ArrayLike | None = None, displacement: ArrayLike | None = None,
                    initial: ActuatorParams | None = None,
                    fit: str | Sequence[str] = IMPEDANCE_FIT, shared: str | Sequence[str] = (),
                    weights: float | ArrayLike | None = None, terminal: bool = False,
                    absolute_sigma: bool = False, singular: str = "raise",
                    rank_rtol: float = 1e-7, max_rel_stderr: float = MAX_REL_STDERR,
                    max_nfev: int | None = None, check_units: bool = True) -> BiasFit:
    """Fit the parameters at each of several DC biases: the curves of a large-signal model.

    At each bias ``bias[i]`` an impedance spectrum (row ``i`` of the data, the forms of
    :func:`impedance_data`) and optionally the displacement ``y/V`` on the same frequencies are
    fitted with the exact model. The fields of ``shared`` are fitted once, common to every bias
    (what the redox level does not change: ``h``, geometry behind ``Cm``, an electrolyte
    resistance): first a joint least-squares fit of all the data over the shared fields and every
    bias's ``fit`` fields, then the fit at each bias with the shared fields held at the joint
    values (the same optimum), which gives each bias its standard errors, identifiability and
    checks (:func:`fit_impedance`, or :func:`~polyctl.identify.fit_frequency_response` with
    ``displacement``).

    Parameters
    ----------
    bias : array_like, shape (k,)
        DC bias of each spectrum [V], distinct (any order; the result is ascending).
    f_hz : array_like, shape (n,)
        Frequencies [Hz] of every spectrum.
    Z : array_like of complex, shape (k, n), optional
        Impedance ``V/I`` [ohm] at each bias; or ``admittance`` [S], or ``magnitude`` [ohm] with
        ``phase_deg`` [deg], as :func:`fit_impedance`.
    admittance : array_like of complex, shape (k, n), optional
        See ``Z``.
    magnitude : array_like, shape (k, n), optional
        See ``Z``.
    phase_deg : array_like, shape (k, n), optional
        See ``Z``.
    displacement : array_like of complex, shape (k, n), optional
        Measured ``y/V`` [m/V] at each bias (small-signal, about the bias): with it ``Cm`` can
        be fitted. Without it ``Cm`` is that of ``initial`` at every bias.
    initial : ActuatorParams, optional
        Starting point at every bias and values of the held fields. Default
        :meth:`ActuatorParams.paper`.
    fit : sequence of str
        Fields fitted at each bias (default ``("D", "R", "C")``).
    shared : sequence of str
        Fields fitted once, common to every bias; none of ``fit``. Default none. The geometry
        ``h`` is common to every bias, but a spectrum determines it only with ``D`` and
        ``delta`` (through ``h^2/D`` and ``h/delta``): it is best held, as by default.
    weights : float or array_like of shape (n,), optional
        Inverse noise standard deviation of ``log Z`` (and ``log y``) [1/neper]; default 1.
    terminal : bool
        The impedance is across the two double layers in series (halved), as :func:`fit_impedance`.
    absolute_sigma : bool
        As :func:`fit_impedance`.
    singular : {"raise", "fix"}
        As :func:`fit_impedance`; the joint fit's Jacobian is checked at ``initial`` too.
    rank_rtol : float
        As :func:`fit_impedance` [1].
    max_rel_stderr : float
        As :func:`fit_impedance` [1]: a fit at a bias with a parameter less certain fails.
    max_nfev : int, optional
        Limit on residual evaluations of each fit.
    check_units : bool
        As :func:`fit_impedance`.

    Returns
    -------
    BiasFit
        ``.table`` (the curves over bias for
        ``polyctl.model.LargeSignalActuator.from_bias_table``), ``.fits``, ``.shared``,
        ``.success``, ``.problems``.

    Raises
    ------
    TypeError
        Bad types of the data or options.
    ValueError
        Biases not distinct, data not of shape ``(k, n)``, a field in both ``fit`` and
        ``shared``, ``Cm`` without ``displacement``, an exact invariance with
        ``singular="raise"``.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> f = np.logspace(-2, 2, 41)
    >>> bias = np.array([0.4, -0.4, 0.0])
    >>> curves = [p.scaled(C=1.0 + 0.5 * b, R=1.2) for b in bias]   # R the same at every bias
    >>> Z = np.array([1.0 / pc.admittance_response(q, 2j * np.pi * f) for q in curves])
    >>> bf = pc.identify.fit_bias_curves(bias, f, Z, fit=("D", "C"), shared="R", initial=p)
    >>> bf.table["bias"].tolist(), round(bf.shared["R"] / p.R, 6)
    ([-0.4, 0.0, 0.4], 1.2)
    >>> np.round(bf.table["C"] / p.C, 6).tolist()
    [0.8, 1.0, 1.2]
    """
    initial, free, rank_rtol, max_nfev, absolute_sigma = check_options(
        initial, fit, singular, rank_rtol, absolute_sigma, max_nfev)
    b = _bias_array(bias)
    f = _check_f_hz(f_hz)
    common = () if shared is None or (not isinstance(shared, str) and len(shared) == 0) else \
        check_fields(shared, "shared")
    both = sorted(set(common) & set(free))
    if both:
        raise ValueError(f"{both} are both in fit (a value per bias) and in shared (one common "
                         f"value); name each field in one of them")
    shape = (b.size, f.size)
    z = impedance_data(f, Z, admittance=admittance, magnitude=magnitude, phase_deg=phase_deg,
                       terminal=terminal, shape=shape)
    y = None if displacement is None else _complex(displacement, "displacement", "m/V", shape)
    if y is None and "Cm" in set(free) | set(common):
        raise ValueError(_impedance_hint({"Cm": 1}) + " Pass displacement= (y/V [m/V] at each "
                         "bias) to fit Cm.")
    limit = check_float(max_rel_stderr, "max_rel_stderr", "1", positive=True)
    w = 2.0 * np.pi * f
    wts = check_weight(1.0 if weights is None else weights, "weights", "1/neper", w.shape)
    if check_bool(check_units, "check_units"):
        z_init = 1.0 / admittance_response(initial, 1j * w)
        for i in range(b.size):
            _check_impedance_units(z[i], z_init)
            if y is not None:
                check_frequency_units("displacement", y[i], displacement_response(initial, 1j * w))
    order = np.argsort(b)
    b, z = b[order], z[order]
    y = None if y is None else y[order]

    shared_values, shared_stderr, ident, problems, joint_ok = {}, {}, None, [], True
    if common:
        shared_values, shared_stderr, ident, joint_ok, text = _joint_fit(
            b, w, z, y, wts, initial, free, common, singular, rank_rtol, absolute_sigma, max_nfev)
        if text:
            problems.append(text)
    start = initial.replace(**shared_values) if shared_values else initial
    fits = []
    for i in range(b.size):
        if y is None:
            res = fit_impedance(f, z[i], initial=start, fit=free, weights=wts,
                                absolute_sigma=absolute_sigma, singular=singular,
                                rank_rtol=rank_rtol, max_rel_stderr=limit, max_nfev=max_nfev,
                                check_units=False)
        else:
            res = fit_frequency_response(w, displacement=y[i], admittance=1.0 / z[i],
                                         initial=start, fit=free, weights=wts,
                                         absolute_sigma=absolute_sigma, singular=singular,
                                         rank_rtol=rank_rtol, max_nfev=max_nfev,
                                         check_units=False)
            extra = _poor_problem(res, limit)
            if extra:
                res = dataclasses.replace(res, success=False, problems=res.problems + (extra,),
                                          message=f"{res.message}; {extra}")
        fits.append(res)
        problems += [f"bias {b[i]:g} V: {text}" for text in res.problems]
        if not res.success and not res.problems:
            problems.append(f"bias {b[i]:g} V: {res.message}")
    ok = joint_ok and all(res.success for res in fits)
    message = "every fit converged and passed its checks" if ok else "; ".join(problems)
    return BiasFit(bias=b, fits=tuple(fits), shared=shared_values, shared_stderr=shared_stderr,
                   shared_identifiable=ident, success=ok, problems=tuple(problems),
                   message=message)


def _joint_fit(b, w, z, y, wts, initial, free, common, singular, rank_rtol, absolute_sigma,
               max_nfev):
    """Least squares over the shared fields and every bias's free fields together."""
    k, nf, ns = b.size, len(free), len(common)
    s = 1j * w
    names = tuple(common) + tuple(f"{name}@{i}" for i in range(k) for name in free)
    values0 = {**{c: getattr(initial, c) for c in common},
               **{f"{name}@{i}": getattr(initial, name) for i in range(k) for name in free}}

    def params(u, i):
        u = np.clip(u, -40.0, 40.0)
        factors = {c: math.exp(float(u[j])) for j, c in enumerate(common)}
        factors.update({name: math.exp(float(u[ns + i * nf + j])) for j, name in enumerate(free)})
        return initial.scaled(**factors)

    def fun(u):
        parts = []
        for i in range(k):
            p = params(u, i)
            e = np.log(admittance_response(p, s) * z[i])
            parts += [wts * e.real, wts * e.imag]
            if y is not None:
                e = np.log(displacement_response(p, s) / y[i])
                parts += [wts * e.real, wts * e.imag]
        r = np.concatenate(parts)
        return np.where(np.isfinite(r), r, 1e100)

    def hint(direction):
        return _impedance_hint({key.split("@")[0]: e for key, e in direction.items()})

    n = ns + k * nf
    n_weighted = int(np.count_nonzero(wts)) * 2 * k * (1 if y is None else 2)
    check_count(n_weighted, n, f"{k} biases x {w.size} frequencies")
    u0 = np.zeros(n)
    J0 = jacobian(fun, u0)
    ident0 = identifiability(names, J0, np.zeros((n, n)), values0, rank_rtol, hint)
    if ident0.rank < n and singular == "raise":
        raise ValueError(f"the data at these biases cannot determine shared={common} with "
                         f"fit={free} at each bias: {ident0.note}")
    sol = so.least_squares(fun, u0, jac=lambda u: jacobian(fun, u), method="lm", xtol=1e-12,
                           ftol=1e-12, gtol=1e-12, max_nfev=max_nfev)
    res = fun(sol.x)
    J = jacobian(fun, sol.x)
    _, sv, Vt = np.linalg.svd(J, full_matrices=False)
    rank = int(np.sum(sv > rank_rtol * sv[0])) if sv.size and sv[0] > 0 else 0
    dof = max(n_weighted - rank, 1)
    s2 = 1.0 if absolute_sigma else float(res @ res) / dof
    Vr = Vt[:rank].T
    cov = s2 * (Vr / sv[:rank] ** 2) @ Vr.T
    p_first = params(sol.x, 0)
    values = {**{c: getattr(p_first, c) for c in common},
              **{f"{name}@{i}": getattr(params(sol.x, i), name) for i in range(k)
                 for name in free}}
    ident = identifiability(names, J, cov, values, rank_rtol, hint)
    shared_values = {c: getattr(p_first, c) for c in common}
    shared_stderr = {c: (math.inf if c in ident.undetermined
                         else shared_values[c] * math.sqrt(cov[j, j]))
                     for j, c in enumerate(common)}
    text = None
    if not sol.success:
        text = f"the joint fit of shared={common} did not converge: {sol.message}"
    elif ident.rank < n:
        text = f"the joint fit does not determine everything: {ident.note}"
    return shared_values, shared_stderr, ident, text is None, text

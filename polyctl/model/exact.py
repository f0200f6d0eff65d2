"""The exact, infinite-dimensional diffusive-elastic model (eqs. 8 and 14, corrected).

The corrected equations are derived in docs/paper_corrections.md.

With the ratio of diffusion to double-layer current

    g(s) = sqrt(D) / (delta sqrt(s)) * tanh(h sqrt(s/D)) = (h/delta) tanh(z)/z,   z = h sqrt(s/D),

the transferred charge per volt is ``Q/V = 1 / (s R + 1/(C (1 + g)))``, the admittance
``I/V = s Q/V`` and the tip displacement per volt ``y/V = Cm Q/V``.

``tanh(z)/z`` is even in ``z``, so the model is a single-valued meromorphic function of ``s``; it is
evaluated here without overflow for large ``|s|`` (tanh through ``exp(-2z)`` with ``Re z >= 0``) and
without loss at small ``|s|`` (a Taylor series where ``|z|`` is tiny), so that the relative error is
at the level of rounding from ``omega = 1e-9`` to ``1e12`` rad/s.
"""

from __future__ import annotations

import numbers

import control as ct
import numpy as np
from numpy.typing import ArrayLike

from .._validate import check_omega
from .params import ActuatorParams, check_params

__all__ = [
    "tanhc",
    "diffusion_ratio",
    "charge_response",
    "displacement_response",
    "admittance_response",
    "full_model_frd",
    "admittance_frd",
]

# Taylor coefficients of tanh(z)/z in powers of z^2 (A002430/A036279).
_TANHC_TAYLOR = (1.0, -1.0 / 3.0, 2.0 / 15.0, -17.0 / 315.0, 62.0 / 2835.0)


def _complex_array(x, name: str, unit: str) -> np.ndarray:
    """``x`` as a finite complex ndarray (any shape), else TypeError/ValueError naming ``name``."""
    if isinstance(x, (str, bytes)):
        raise TypeError(f"{name} must be a complex array [{unit}], got {type(x).__name__} {x!r}")
    try:
        a = np.asarray(x)
    except (TypeError, ValueError) as exc:  # ragged nested sequences
        raise TypeError(f"{name} must be a complex array [{unit}], got {type(x).__name__} "
                        f"{x!r}") from exc
    if a.dtype.kind == "O":
        if not all(isinstance(v, numbers.Number) and not isinstance(v, bool) for v in a.flat):
            bad = next(v for v in a.flat
                       if not isinstance(v, numbers.Number) or isinstance(v, bool))
            raise TypeError(f"{name} must be a complex array [{unit}], got an element "
                            f"{type(bad).__name__} {bad!r}")
    elif a.dtype.kind not in "iufc":
        raise TypeError(f"{name} must be a complex array [{unit}], got {type(x).__name__} of "
                        f"dtype {a.dtype}: {x!r}")
    try:
        a = a.astype(complex)
    except OverflowError as exc:  # e.g. a Python int beyond the float range
        raise ValueError(f"{name} must be finite [{unit}], got {x!r}") from exc
    finite = np.isfinite(a)
    if not np.all(finite):
        bad = complex(a[~finite].flat[0])
        raise ValueError(f"{name} must be finite [{unit}], got {bad!r}")
    return a


def tanhc(z: ArrayLike) -> np.ndarray:
    """``tanh(z)/z`` for complex ``z`` with ``Re z >= 0``, accurate for tiny and huge ``|z|``.

    Parameters
    ----------
    z : array_like of complex
        Dimensionless argument, any shape; finite with ``Re z >= 0``.

    Returns
    -------
    numpy.ndarray
        ``tanh(z)/z`` (complex), of the shape of ``z``; 1 at ``z = 0``.

    Raises
    ------
    ValueError
        For a non-finite ``z`` or one with ``Re z < 0``.

    Examples
    --------
    >>> complex(tanhc(0.0))
    (1+0j)
    >>> round(abs(complex(tanhc(1e3))), 12)              # tanh(z) -> 1
    0.001
    """
    z = _complex_array(z, "z", "1")
    if np.any(z.real < 0):
        bad = complex(z[z.real < 0].flat[0])
        raise ValueError(f"z must have Re z >= 0 [1], got {bad!r}")
    return _tanhc(z)


def _tanhc(z: np.ndarray) -> np.ndarray:
    out = np.empty_like(z)
    small = np.abs(z) < 1e-3
    zs = z[small] ** 2
    acc = np.zeros_like(zs)
    for c in reversed(_TANHC_TAYLOR):  # truncation error ~ |z|^10 < 1e-30
        acc = acc * zs + c
    out[small] = acc
    zl = z[~small]
    e = np.exp(-2.0 * zl)  # |e| <= 1 since Re z >= 0: no overflow
    out[~small] = -np.expm1(-2.0 * zl) / (1.0 + e) / zl
    return out


# Above this |s| [rad/s], s/D could overflow: take the square roots apart.
_S_SPLIT = 1e250


def _big(s: np.ndarray) -> np.ndarray:
    return np.maximum(np.abs(s.real), np.abs(s.imag)) > _S_SPLIT  # |s| itself may overflow


def _z(p: ActuatorParams, s: np.ndarray) -> np.ndarray:
    # principal square root: Re z >= 0
    big = _big(s)
    if not np.any(big):
        return p.h * np.sqrt(s / p.D)
    z = np.empty_like(s)
    z[~big] = p.h * np.sqrt(s[~big] / p.D)
    z[big] = p.h * (np.sqrt(s[big]) / np.sqrt(p.D))
    return z


def _s(s) -> np.ndarray:
    return _complex_array(s, "s", "rad/s")


def _g(p: ActuatorParams, s: np.ndarray) -> np.ndarray:
    return (p.h / p.delta) * _tanhc(_z(p, s))


def _charge(p: ActuatorParams, s: np.ndarray, admittance: bool = False) -> np.ndarray:
    """``Q/V`` [C/V], or ``I/V = s Q/V`` [S] with ``admittance``, at checked ``s``."""
    cg = p.C * (1.0 + _g(p, s))
    big = _big(s)
    if not np.any(big):
        q = cg / (1.0 + s * p.R * cg)
        return s * q if admittance else q
    # s R would overflow near the largest floats: divide through by s there
    out = np.empty_like(cg)
    sn, cn = s[~big], cg[~big]
    out[~big] = cn / (1.0 + sn * p.R * cn)
    if admittance:
        out[~big] *= sn
    sb = s[big]
    m = np.maximum(np.abs(sb.real), np.abs(sb.imag))
    inv = (1.0 / (sb / m)) / m  # 1/s without overflow inside the complex division
    denom = p.R + inv / cg[big]
    out[big] = 1.0 / denom if admittance else inv / denom
    return out


def diffusion_ratio(p: ActuatorParams, s: ArrayLike) -> np.ndarray:
    """``g(s)``: ratio of the diffusion current to the double-layer current [1].

    ``g(s) = sqrt(D)/(delta sqrt(s)) tanh(h sqrt(s/D))``, with ``g(0) = h/delta``.

    Parameters
    ----------
    p : ActuatorParams
        Actuator parameters.
    s : array_like of complex
        Laplace variable [rad/s]; any finite shape.

    Returns
    -------
    numpy.ndarray
        ``g(s)`` (complex) [1], of the shape of ``s``.

    Raises
    ------
    TypeError
        For values that are not numbers.
    ValueError
        For NaN or infinite values.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> complex(diffusion_ratio(p, 0.0))                 # h/delta
    (1200+0j)
    """
    check_params(p, "p")
    return _g(p, _s(s))


def charge_response(p: ActuatorParams, s: ArrayLike) -> np.ndarray:
    """Transferred charge per volt ``Q/V = C (1+g) / (1 + s R C (1+g))`` [C/V] at complex ``s``.

    Parameters
    ----------
    p : ActuatorParams
        Actuator parameters.
    s : array_like of complex
        Laplace variable [rad/s]; any finite shape.

    Returns
    -------
    numpy.ndarray
        ``Q/V`` (complex) [C/V], of the shape of ``s``.

    Raises
    ------
    TypeError
        For values that are not numbers.
    ValueError
        For NaN or infinite values.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> round(float(charge_response(p, 0.0).real), 9)    # C (1 + h/delta)
    0.0640133
    """
    check_params(p, "p")
    return _charge(p, _s(s))


def displacement_response(p: ActuatorParams, s: ArrayLike) -> np.ndarray:
    """Tip displacement per volt ``y/V = Cm / (s R + 1/(C (1 + g(s))))`` [m/V] at complex ``s``.

    Parameters
    ----------
    p : ActuatorParams
        Actuator parameters.
    s : array_like of complex
        Laplace variable [rad/s]; any shape, finite. ``s = 0`` gives the DC gain
        ``Cm C (1 + h/delta)``.

    Returns
    -------
    ndarray of complex, same shape as ``s``.

    Raises
    ------
    TypeError
        ``p`` is not an :class:`ActuatorParams`, or ``s`` is not numeric.
    ValueError
        ``s`` holds NaN or inf.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> round(complex(displacement_response(p, 0.0)).real / p.dc_gain, 6)    # the DC gain at s = 0
    1.0
    >>> displacement_response(p, 1j * np.array([0.1, 1.0, 10.0])).shape
    (3,)
    """
    check_params(p, "p")
    return p.Cm * _charge(p, _s(s))


def admittance_response(p: ActuatorParams, s: ArrayLike) -> np.ndarray:
    """Admittance ``I/V = 1 / (R + 1/(s C (1+g)))`` [S] at complex ``s`` (eq. 8 corrected).

    This is the current whose charge drives eq. (14); with two double layers in series (eq. 9) the
    terminal admittance is half of it.

    Parameters
    ----------
    p : ActuatorParams
        Actuator parameters.
    s : array_like of complex
        Laplace variable [rad/s]; any finite shape.

    Returns
    -------
    numpy.ndarray
        ``I/V`` (complex) [S], of the shape of ``s``.

    Raises
    ------
    TypeError
        For values that are not numbers.
    ValueError
        For NaN or infinite values.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> round(abs(complex(admittance_response(p, 1e9j))) * p.R, 4)    # 1/R at high frequency
    1.0
    """
    check_params(p, "p")
    return _charge(p, _s(s), admittance=True)


def full_model_frd(p: ActuatorParams, omega: ArrayLike) -> ct.FrequencyResponseData:
    """Exact displacement response ``y/V`` [m/V] on a frequency grid.

    Parameters
    ----------
    p : ActuatorParams
        Actuator parameters.
    omega : array_like
        Frequencies [rad/s], positive and increasing.

    Returns
    -------
    control.FrequencyResponseData
        Named ``'actuator'``, with input ``'V'`` and output ``'y'``.

    Raises
    ------
    ValueError
        For a bad frequency grid.

    Examples
    --------
    >>> frd = full_model_frd(pc.ActuatorParams.paper(), [0.1, 1.0, 10.0])
    >>> frd.input_labels, frd.output_labels
    (['V'], ['y'])
    """
    check_params(p, "p")
    w = check_omega(omega)
    return ct.frd(displacement_response(p, 1j * w), w, name="actuator", inputs="V", outputs="y")


def admittance_frd(p: ActuatorParams, omega: ArrayLike) -> ct.FrequencyResponseData:
    """Exact admittance ``I/V`` [S] on a frequency grid, as :class:`control.FrequencyResponseData`.

    Parameters
    ----------
    p : ActuatorParams
        Actuator parameters.
    omega : array_like
        Frequencies [rad/s], positive and increasing.

    Returns
    -------
    control.FrequencyResponseData
        Input ``'V'``, output ``'I'``.

    Raises
    ------
    ValueError
        For a bad frequency grid.

    Examples
    --------
    >>> frd = admittance_frd(pc.ActuatorParams.paper(), [0.1, 1.0])
    >>> frd.omega
    array([0.1, 1. ])
    """
    check_params(p, "p")
    w = check_omega(omega)
    return ct.frd(admittance_response(p, 1j * w), w, name="admittance", inputs="V", outputs="I")

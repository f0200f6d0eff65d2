"""Design choices of the self-tuning regulator: reference model, filters, estimator settings.

Defaults, and why:

- Reference model ``G_m = w_m^2 / (s^2 + 2 zeta w_m s + w_m^2)`` with ``w_m = 1.5`` rad/s and
  ``zeta = 1`` (eq. 22 with ``b1m = 0``): unit DC gain, no overshoot, about four times faster than the
  open-loop dominant pole of Table 1 (0.38 rad/s), and slow enough that the voltage stays well under
  the 1 V the actuators tolerate for references of a tenth of a millimetre.
- Regressor filter ``H_f = 1/Lambda``, ``Lambda = (s + 3)^2``: stable, second order (the regressor
  needs ``s/Lambda``), with its corner just above the loop's bandwidth so that it passes the
  excitation and rejects noise above it.
- Output low-pass filter of Fig. 4: first order at 20 rad/s, a decade above ``w_m``.
- Estimator: forgetting ``beta = 0.5`` 1/s (a memory of a few seconds, the time scale of the paper's
  D change), initial covariance ``P0 = 1000 I`` and bound ``tr P <= 10^4`` in scaled units; the
  output is scaled by the displacement at 0.3 V DC (about 0.1 mm for Table 1) so that every
  regressor entry is of order 0.1-1. These values came from a scan of ``P0`` (10-3000), ``beta``
  (0.1-2 1/s) and the filter pole (1-5 rad/s) on the paper scenario: larger ``P0`` adapts faster
  with little penalty at 1% measurement noise; the tracking error after the D change varies by
  about 0.2% of the reference amplitude across the better half of that scan.
- Estimator (:mod:`polyctl.regulator.estimators`): least squares with bounded-trace forgetting
  (``estimator="rls"``, ``forgetting="bounded_trace"``) stays the default: in the README's study
  it has the lowest mean and the lowest worst-case ratio to the best method of the tracking errors
  over the paper scenario, a Cm x0.4 step, a jump of all four parameters and a drift. The other
  methods' settings were scanned on the paper scenario alone: ``process_noise = 3`` 1/s for
  ``"kalman"`` (0.1-100 scanned), ``gradient_gain = 30`` 1/s for ``"gradient"`` (10-150; 30 keeps
  ``gain dt < 2`` up to 66 ms), ``beta`` 0.2 (exponential) and 0.5 (directional) 1/s. Covariance
  resetting, leakage and the excitation floor are off by default, so the default estimator is
  bit for bit today's; ``excitation_floor=3e-7`` is recommended (no cost on any tracking case of
  the study, and noise without excitation no longer walks the estimates).
- Outlier gate (:class:`GateSettings`, ``threshold = 5``): a measurement more than five running
  scales from the model's one-step prediction is replaced by the prediction before it reaches the
  filters, the law or the estimator (:func:`~polyctl.regulator.kernels.gate_step`; the scale is a
  Huber-clipped mean square of the innovation over ``window = 2`` s, so outliers barely move it).
  A change that persists beyond ``hold = 0.2`` s is accepted as real and the scale restarts.
  Gaussian noise passes (5 scales: a false alarm per 1.7 million samples);
  ``GateSettings.off()`` turns it off. The continuous-time blocks have no gate (the sampled engine
  and :class:`~polyctl.regulator.DigitalSTR` do). The physical controllers take the same class.
- Initial estimates: the nominal ``"paper"`` reduction. Projection bounds: each coefficient between
  the extremes it takes when D, R, C and Cm each range over 0.4x..2x (corners of that box), widened
  by a factor 2 each way.

The settings of one estimator only are an object of that estimator's (:class:`RLSSettings`,
:class:`KalmanSettings`, :class:`GradientSettings`), given as ``STRSettings(estimator=...)``; the
flat keyword arguments of earlier versions (``beta=``, ``process_noise=``, ``outlier_gate=``, ...)
are still accepted and read back as attributes (:data:`FLAT_ESTIMATOR_FIELDS`,
:data:`FLAT_GATE_FIELDS`).

Any other SISO plant: :meth:`STRSettings.for_plant` derives the initial estimates, the bounds and
the output scale from a python-control model of order 1 or 2 (see there for the rules), and the
reference model may be of order 1 or 2 (:attr:`STRSettings.model_coefficients`). A first-order
model, of the plant or of ``G_m``, enters the second-order law multiplied by ``(s + c)/(s + c)``
with ``c = filter_pole``.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass

import control as ct
import numpy as np
from numpy.typing import ArrayLike

from .._validate import check_bool, check_choice, check_float, check_pair, check_positive_or_inf, real_array
from ..model.params import FIELDS, ActuatorParams, check_params
from ..model.reduction import (
    REDUCTION_METHODS,
    reduced_coefficient_rows,
    reduced_coefficients_batch,
    reduced_coefficients_numeric,
)
from . import kernels as K

__all__ = ["reference_model", "regressor_filter", "output_filter", "STRSettings",
           "RLSSettings", "KalmanSettings", "GradientSettings", "GateSettings",
           "check_gate_settings", "outlier_gate_settings", "ESTIMATOR_SETTINGS", "FLAT_ESTIMATOR_FIELDS",
           "FLAT_GATE_FIELDS", "projection_bounds", "check_siso_lti", "plant_coefficients",
           "plant_bounds", "ESTIMATORS", "FORGETTING"]

#: Estimators of :class:`STRSettings` (``estimator``), see :mod:`polyctl.regulator.estimators`.
ESTIMATORS = ("rls", "kalman", "gradient")
#: Forgetting of ``estimator="rls"`` (``forgetting``).
FORGETTING = ("bounded_trace", "exponential", "directional")


def reference_model(omega_m: float = 1.5, zeta: float = 1.0, zero: float | None = None
                    ) -> ct.TransferFunction:
    """Reference model ``G_m`` (eq. 22) with unit DC gain.

    Parameters
    ----------
    omega_m : float
        Natural frequency [rad/s].
    zeta : float
        Damping ratio (> 0).
    zero : float, optional
        Place a zero at ``-zero`` [rad/s] (``b1m > 0``); default none (``b1m = 0``).

    Returns
    -------
    control.TransferFunction
        ``G_m``, input ``r``, output ``y_model``.

    Raises
    ------
    TypeError, ValueError
        A parameter that is not a finite positive number.

    Examples
    --------
    >>> from polyctl.regulator.settings import reference_model
    >>> Gm = reference_model()
    >>> Gm.den[0][0], float(Gm.dcgain())
    (array([1.  , 3.  , 2.25]), 1.0)
    """
    omega_m = check_float(omega_m, "omega_m", "rad/s", positive=True, span=True)
    zeta = check_float(zeta, "zeta", "1", positive=True, span=True)
    a1m, a2m = 2 * zeta * omega_m, omega_m**2
    if zero is None:
        num = [a2m]
    else:
        zero = check_float(zero, "zero", "rad/s", positive=True, span=True)
        num = [a2m / zero, a2m]
    return ct.tf(num, [1.0, a1m, a2m], name="G_m", inputs="r", outputs="y_model")


def regressor_filter(lam: float = 3.0) -> ct.TransferFunction:
    """``H_f = 1/(s + lam)^2`` [lam in rad/s], the regressor filter of eq. (18).

    Parameters
    ----------
    lam : float
        Double pole of the filter at ``-lam`` [rad/s], > 0.

    Returns
    -------
    control.TransferFunction
        ``H_f``.

    Raises
    ------
    TypeError, ValueError
        ``lam`` is not a finite positive number.

    Examples
    --------
    >>> from polyctl.regulator.settings import regressor_filter
    >>> regressor_filter(3.0).den[0][0]
    array([1., 6., 9.])
    """
    lam = check_float(lam, "lam", "rad/s", positive=True)
    return ct.tf([1.0], [1.0, 2 * lam, lam**2], name="H_f")


def output_filter(cutoff: float = 20.0) -> ct.TransferFunction:
    """Fig. 4's low-pass filter ``cutoff/(s + cutoff)`` on the measured output [cutoff in rad/s].

    Parameters
    ----------
    cutoff : float
        Corner frequency [rad/s], > 0.

    Returns
    -------
    control.TransferFunction
        The filter, input ``y_meas``, output ``y_f``.

    Raises
    ------
    TypeError, ValueError
        ``cutoff`` is not a finite positive number.

    Examples
    --------
    >>> from polyctl.regulator.settings import output_filter
    >>> output_filter(20.0).den[0][0]
    array([ 1., 20.])
    """
    cutoff = check_float(cutoff, "cutoff", "rad/s", positive=True)
    return ct.tf([cutoff], [1.0, cutoff], name="lowpass", inputs="y_meas", outputs="y_f")


def _poly(coeffs) -> np.ndarray:
    """A polynomial's coefficients, highest power first, without leading zeros."""
    c = np.atleast_1d(np.squeeze(np.asarray(coeffs, float)))
    nz = np.flatnonzero(c)
    return c[nz[0]:] if nz.size else c[:0]


def _reference_coeffs(Gm) -> tuple[np.ndarray, np.ndarray]:
    """``(num, den)`` of a valid reference model, ``den`` monic: checks every rule of ``G_m``."""
    if not isinstance(Gm, ct.TransferFunction):
        raise TypeError(f"reference_model must be a control.TransferFunction b2m/(s + a1m) or "
                        f"(b1m s + b2m)/(s^2 + a1m s + a2m), got {type(Gm).__name__}")
    check_siso_lti(Gm, "reference_model")
    num, den = _poly(Gm.num[0][0]), _poly(Gm.den[0][0])
    if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
        raise ValueError(f"reference_model must have finite coefficients, got num={num}, "
                         f"den={den}")
    if den.size not in (2, 3) or num.size == 0 or num.size >= den.size:
        raise ValueError(f"reference_model must be of order 1 or 2 with relative degree >= 1, "
                         f"b2m/(s + a1m) or (b1m s + b2m)/(s^2 + a1m s + a2m), not zero, got "
                         f"num={num}, den={den}")
    num, den = num / den[0], den / den[0]
    if den.size == 2 and not den[1] > 0:
        raise ValueError(f"reference_model must be stable (a1m > 0 [1/s], pole at -a1m), got "
                         f"a1m={float(den[1])!r}")
    if den.size == 3 and not (den[1] > 0 and den[2] > 0):
        raise ValueError(f"reference_model must be stable (a1m > 0 [1/s], a2m > 0 [1/s^2]), "
                         f"got a1m={float(den[1])!r}, a2m={float(den[2])!r}")
    return np.r_[np.zeros(den.size - 1 - num.size), num], den


def check_siso_lti(plant: object, name: str = "plant") -> ct.TransferFunction | ct.StateSpace:
    """``plant`` if it is a continuous-time SISO :class:`control.TransferFunction` or
    :class:`control.StateSpace`.

    Parameters
    ----------
    plant : object
        The model to check (any order).
    name : str
        Its name in the error messages.

    Returns
    -------
    control.TransferFunction or control.StateSpace
        ``plant`` itself.

    Raises
    ------
    TypeError
        Not a TransferFunction or StateSpace.
    ValueError
        MIMO, or discrete-time (``dt`` other than 0 or None) [s].

    Examples
    --------
    >>> import control as ct
    >>> from polyctl.regulator.settings import check_siso_lti
    >>> G = ct.tf([2.0], [1.0, 1.0])
    >>> check_siso_lti(G) is G
    True
    """
    if not isinstance(plant, (ct.TransferFunction, ct.StateSpace)):
        raise TypeError(f"{name} must be a control.TransferFunction or control.StateSpace, got "
                        f"{type(plant).__name__}")
    if plant.ninputs != 1 or plant.noutputs != 1:
        raise ValueError(f"{name} must be SISO, got {plant.ninputs} inputs and {plant.noutputs} "
                         f"outputs")
    if plant.isdtime(strict=True):
        raise ValueError(f"{name} must be continuous-time, got dt={plant.dt!r} s")
    return plant


def plant_coefficients(plant, name: str = "plant") -> tuple[np.ndarray, np.ndarray]:
    """``(num, den)`` of a SISO plant model of order 1 or 2 with relative degree one.

    Parameters
    ----------
    plant : control.TransferFunction or control.StateSpace
        Continuous-time SISO model.
    name : str
        Its name in the error messages.

    Returns
    -------
    num, den : ndarray
        ``den = [1, a1]`` or ``[1, a1, a2]`` (monic) [1, 1/s, 1/s^2], ``num = [b]`` or
        ``[b1, b2]`` with ``b, b1 != 0`` [output unit / (input unit s), .../s^2].

    Notes
    -----
    A :class:`control.StateSpace` is read without conversion round-off: ``den`` is the
    characteristic polynomial of ``A``, ``b1 = C B`` and, for two states,
    ``b2 = C (A - tr(A) I) B`` (``adj(sI - A) = s I + A - tr(A) I``). No pole-zero cancellation is
    attempted: reduce a model with :func:`control.minreal` first.

    Raises
    ------
    TypeError
        Not a TransferFunction or StateSpace.
    ValueError
        MIMO, discrete-time, order not 1 or 2, relative degree not one (``b1 = 0`` or a
        feedthrough), non-finite coefficients.

    Examples
    --------
    >>> import control as ct
    >>> from polyctl.regulator.settings import plant_coefficients
    >>> plant_coefficients(ct.tf([1.0, 2.0], [1.0, 3.0, 2.0]))
    (array([1., 2.]), array([1., 3., 2.]))
    """
    check_siso_lti(plant, name)
    if isinstance(plant, ct.StateSpace):
        A, B = np.asarray(plant.A, float), np.asarray(plant.B, float)
        C, D = np.asarray(plant.C, float), np.asarray(plant.D, float)
        n = A.shape[0]
        if n not in (1, 2):
            raise ValueError(f"{name} must be of order 1 or 2, got order {n} (states)")
        if not all(np.all(np.isfinite(M)) for M in (A, B, C, D)):
            raise ValueError(f"{name} must have finite matrices")
        if D[0, 0] != 0:
            raise ValueError(f"{name} must have relative degree 1 (b1 != 0, no feedthrough), got "
                             f"relative degree 0: D={float(D[0, 0])!r}")
        den = np.poly(A) if n == 2 else np.array([1.0, -A[0, 0]])
        b1 = float((C @ B)[0, 0])
        num = np.array([b1] if n == 1 else
                       [b1, float((C @ (A - np.trace(A) * np.eye(2)) @ B)[0, 0])])
        if b1 == 0:
            raise ValueError(f"{name} must have relative degree 1 (b1 != 0), got b1 = C B = 0 "
                             f"(relative degree > 1)" + _RD2_HINT)
        return num, np.real(den)
    num, den = _poly(plant.num[0][0]), _poly(plant.den[0][0])
    if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
        raise ValueError(f"{name} must have finite coefficients, got num={num}, den={den}")
    n = den.size - 1
    if n not in (1, 2):
        raise ValueError(f"{name} must be of order 1 or 2, got order {n}: num={num}, den={den}")
    if num.size == 0:
        raise ValueError(f"{name} must have relative degree 1 (b1 != 0), got a zero numerator")
    if num.size != n:
        rd = n - (num.size - 1)
        extra = " (b1 = 0)" if rd > 1 else " (feedthrough)"
        raise ValueError(f"{name} must have relative degree 1 (b1 != 0), got relative degree "
                         f"{rd}{extra}: num={num}, den={den}" + (_RD2_HINT if rd == 2 else ""))
    return num / den[0], den / den[0]


_RD2_HINT = ("; for relative degree two (b/(s^2 + a1 s + a2)) the law that cancels the plant zero "
             "does not exist: use DigitalSTR.for_plant(model, dt), a pole-placement self-tuning "
             "regulator (polyctl.regulator.PolePlacementSTR)")


def projection_bounds(p: ActuatorParams, method: str = "paper",
                      span: tuple[float, float] = (0.4, 2.0), widen: float = 2.0
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Bounds ``(lower, upper)`` on ``[a1, a2, b1, b2]`` from the corners of a parameter box.

    Each of D, R, C, Cm is set to ``span[0]`` or ``span[1]`` times nominal (16 corners); each reduced
    coefficient's extremes over the corners are divided / multiplied by ``widen``.

    Parameters
    ----------
    p : ActuatorParams
        Nominal parameters.
    method : str
        Reduction, one of :data:`polyctl.model.reduction.REDUCTION_METHODS`.
    span : tuple of float
        Pair of finite factors ``0 < low < high`` [1] on D, R, C and Cm.
    widen : float
        Finite margin factor >= 1 [1].

    Returns
    -------
    lower, upper : ndarray, shape (4,)
        Bounds of ``[a1, a2, b1, b2]`` [1/s, 1/s^2, m/(V s), m/(V s^2)].

    Raises
    ------
    TypeError, ValueError
        Invalid parameters, an unknown method, a bad ``span`` or ``widen < 1``.

    Examples
    --------
    >>> from polyctl.regulator.settings import projection_bounds
    >>> lower, upper = projection_bounds(pc.ActuatorParams.paper())
    >>> bool((lower < upper).all()), f"{lower[0]:.3g}", f"{upper[0]:.3g}"
    (True, '0.78', '19.6')
    """
    check_params(p, "p")
    check_choice(method, "method", REDUCTION_METHODS)
    span = check_pair(span, "span", "1", "factors")
    widen = check_float(widen, "widen", "1", span=True)
    if widen < 1.0:
        raise ValueError(f"widen must be >= 1 [1], got {widen!r}")
    if method in ("paper", "dc"):  # vectorised over the corners, no ActuatorParams per corner
        f = np.array(list(itertools.product(span, repeat=4)))
        base = np.array([getattr(p, k) for k in FIELDS], float)
        rows = np.repeat(base[None, :], len(f), axis=0)
        for col, name in enumerate(("D", "R", "C", "Cm")):
            rows[:, FIELDS.index(name)] *= f[:, col]
        corners = reduced_coefficient_rows(rows, method)
    else:
        corners = reduced_coefficients_batch(
            [p.scaled(D=f[0], R=f[1], C=f[2], Cm=f[3]) for f in itertools.product(span, repeat=4)],
            method)
    return corners.min(axis=0) / widen, corners.max(axis=0) * widen


def plant_bounds(theta: ArrayLike, widen: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Projection bounds ``(lower, upper)`` around the coefficients ``[a1, a2, b1, b2]`` of a model.

    The rule (used by :meth:`STRSettings.for_plant`):

    - ``b1`` and ``b2`` between ``x / widen`` and ``x * widen``: the box keeps their sign, so the
      law never divides by an estimate near zero and the estimated zero ``-b2/b1`` stays in the
      left half plane;
    - ``a1`` within ``a1 +- (widen - 1) max(|a1|, w)`` and ``a2`` within
      ``a2 +- (widen - 1) max(|a2|, w^2)``, where ``w`` [rad/s] is the model's own frequency
      scale: the magnitude of its fastest pole, or of its zero when every pole is at the origin.
      The floor lets the box cross zero, so an integrator (``a2 = 0``) or an unstable plant (a
      negative coefficient) lies inside it, with room to move of the size of the model's dynamics.

    Parameters
    ----------
    theta : array_like, shape (4,)
        ``[a1, a2, b1, b2]`` [1/s, 1/s^2, y/(u s), y/(u s^2)] with ``b1 != 0`` and ``b2/b1 > 0``.
    widen : float
        Factor ``> 1`` [1]; 2 is the default path's factor (:func:`projection_bounds`).

    Returns
    -------
    lower, upper : ndarray, shape (4,)
        Bounds of ``[a1, a2, b1, b2]``, in the units of ``theta``.

    Raises
    ------
    TypeError, ValueError
        ``theta`` not four finite numbers with ``b1 != 0`` and ``b2/b1 > 0``, or ``widen <= 1``.

    Examples
    --------
    >>> from polyctl.regulator.settings import plant_bounds
    >>> plant_bounds([3.0, 2.0, 1.0, 2.0])
    (array([ 0. , -2. ,  0.5,  1. ]), array([6., 6., 2., 4.]))
    """
    a1, a2, b1, b2 = _coeff_array(theta, "theta")
    widen = check_float(widen, "widen", "1", span=True)
    if not widen > 1.0:
        raise ValueError(f"widen must be > 1 [1], got {widen!r}")
    if b1 == 0 or not b2 / b1 > 0:
        raise ValueError(f"theta must have b1 != 0 and b2/b1 > 0 [1/s] (minimum phase), got "
                         f"b1={float(b1)!r}, b2={float(b2)!r}")
    w = float(np.max(np.abs(np.roots([1.0, a1, a2]))))
    if w == 0.0:
        w = b2 / b1
    half = (widen - 1.0) * np.array([max(abs(a1), w), max(abs(a2), w * w)])
    lo_b = np.array([b1, b2]) / widen
    up_b = np.array([b1, b2]) * widen
    lower = np.r_[np.array([a1, a2]) - half, np.minimum(lo_b, up_b)]
    upper = np.r_[np.array([a1, a2]) + half, np.maximum(lo_b, up_b)]
    return lower, upper


_COEFF_UNITS = "[1/s, 1/s^2, m/(V s), m/(V s^2)]"


def _coeff_array(value, name: str) -> np.ndarray:
    what = f"4 real numbers [a1, a2, b1, b2] {_COEFF_UNITS}"
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be {what}, got {type(value).__name__} {value!r}")
    try:
        arr = real_array(value, name, finite=False).reshape(-1)
    except TypeError as exc:
        raise TypeError(f"{name} must be {what}, got {type(value).__name__} {value!r}") from exc
    if arr.size != 4 or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 4 finite numbers [a1, a2, b1, b2] {_COEFF_UNITS}, got "
                         f"{arr}")
    return arr


# -- the settings of one estimator family, and of the outlier gate -----------------------------------

def _check_forgetting(value, name):
    return check_choice(value, name, FORGETTING)


def _check_beta(value, name):
    return check_float(value, name, "1/s", nonnegative=True, span=True)


def _check_forgetting_factor(value, name):
    if value is None:
        return None
    lam = check_float(value, name, "1 per sample", positive=True, span=True)
    if lam > 1.0:
        raise ValueError(f"{name} must be in (0, 1] [1 per sample], got {value!r}")
    return lam


def _check_process_noise(value, name):
    return check_float(value, name, "1/s", nonnegative=True, span=True)


def _check_gain(value, name):
    return check_float(value, name, "1/s", positive=True, span=True)


class _Family:
    """What the settings of one estimator family share: validation on creation and ``replace``."""

    #: the value of ``STRSettings.estimator`` these settings belong to
    name = ""
    _checks: dict = {}

    def __post_init__(self):
        for f, check in self._checks.items():
            object.__setattr__(self, f, check(getattr(self, f), f))

    def replace(self, **changes):
        """A new validated instance with some fields changed.

        Parameters
        ----------
        **changes
            New values of fields, by name.

        Returns
        -------
        object
            A copy of the same class with the changes, validated.

        Raises
        ------
        TypeError
            An unknown field.
        ValueError
            An invalid value.

        Examples
        --------
        >>> from polyctl.regulator.settings import KalmanSettings
        >>> KalmanSettings().replace(process_noise=10.0)
        KalmanSettings(process_noise=10.0)
        """
        _check_names(type(self), changes)
        return dataclasses.replace(self, **changes)


def _check_names(cls, changes: dict) -> None:
    valid = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(changes) - set(valid))
    if unknown:
        raise TypeError(f"unknown {cls.__name__} field(s) {unknown}; valid: {valid}")


@dataclass(frozen=True)
class RLSSettings(_Family):
    """Settings of ``estimator="rls"``, least squares (:mod:`polyctl.regulator.estimators`).

    Attributes
    ----------
    forgetting : {"bounded_trace", "exponential", "directional"}
        How old data are forgotten (:data:`FORGETTING`): at the rate ``beta`` until ``tr P``
        reaches ``p_max`` (the default), the textbook exponential forgetting, or forgetting only
        along the regressor.
    beta : float
        Forgetting rate [1/s], >= 0 (a memory of ``1/beta`` seconds).
    forgetting_factor : float or None
        Forgetting factor per sample [1], in ``(0, 1]``; None is ``exp(-beta dt)`` at each sample
        time ``dt``. The continuous-time blocks refuse a factor per sample.

    Raises
    ------
    TypeError, ValueError
        A field of the wrong type or out of its range, naming it, its unit and the value.

    Examples
    --------
    >>> from polyctl.regulator.settings import RLSSettings
    >>> st = pc.STRSettings.default(pc.ActuatorParams.paper(),
    ...                             estimator=RLSSettings(forgetting="exponential", beta=0.2))
    >>> st.estimator, st.rls.forgetting, st.beta
    ('rls', 'exponential', 0.2)
    """

    forgetting: str = "bounded_trace"
    beta: float = 0.5
    forgetting_factor: float | None = None

    name = "rls"
    _checks = {"forgetting": _check_forgetting, "beta": _check_beta,
               "forgetting_factor": _check_forgetting_factor}


@dataclass(frozen=True)
class KalmanSettings(_Family):
    """Settings of ``estimator="kalman"``, random-walk parameters
    (:func:`~polyctl.regulator.kernels.kalman_step`).

    Attributes
    ----------
    process_noise : float
        Random walk of the parameters relative to ``theta0^2`` [1/s], >= 0
        (:attr:`STRSettings.process_noise_matrix`).

    Raises
    ------
    TypeError, ValueError
        ``process_noise`` not a finite number >= 0.

    Examples
    --------
    >>> from polyctl.regulator.settings import KalmanSettings
    >>> st = pc.STRSettings.default(pc.ActuatorParams.paper(),
    ...                             estimator=KalmanSettings(process_noise=10.0))
    >>> st.estimator, st.kalman.process_noise, st.rls is None
    ('kalman', 10.0, True)
    """

    process_noise: float = 3.0

    name = "kalman"
    _checks = {"process_noise": _check_process_noise}


@dataclass(frozen=True)
class GradientSettings(_Family):
    """Settings of ``estimator="gradient"``, the normalised gradient
    (:func:`~polyctl.regulator.kernels.gradient_step`).

    Attributes
    ----------
    gain : float
        Adaptation gain [1/s], > 0; the sampled step needs ``gain dt < 2``.

    Raises
    ------
    TypeError, ValueError
        ``gain`` not a finite number > 0.

    Examples
    --------
    >>> from polyctl.regulator.settings import GradientSettings
    >>> st = pc.STRSettings.default(pc.ActuatorParams.paper(),
    ...                             estimator=GradientSettings(gain=50.0))
    >>> st.estimator, st.gradient.gain, st.gradient_gain
    ('gradient', 50.0, 50.0)
    """

    gain: float = 30.0

    name = "gradient"
    _checks = {"gain": _check_gain}


#: The settings class of each estimator family (``STRSettings.estimator`` -> class).
ESTIMATOR_SETTINGS = {"rls": RLSSettings, "kalman": KalmanSettings, "gradient": GradientSettings}

#: Old flat keyword arguments of :class:`STRSettings` -> ``(estimator, field)`` of the family
#: settings they now live in.
FLAT_ESTIMATOR_FIELDS = {"forgetting": ("rls", "forgetting"), "beta": ("rls", "beta"),
                         "forgetting_factor": ("rls", "forgetting_factor"),
                         "process_noise": ("kalman", "process_noise"),
                         "gradient_gain": ("gradient", "gain")}

#: Old flat keyword arguments of :class:`STRSettings` -> field of :class:`GateSettings`.
FLAT_GATE_FIELDS = {"outlier_gate": "threshold", "outlier_window": "window",
                    "outlier_hold": "hold"}


def _check_threshold(value, name):
    g = check_float(value, name, "1", nonnegative=True)
    if 0 < g <= K.HUBER:
        raise ValueError(f"{name} must be 0 (off) or > {K.HUBER} [1] (running scales of the "
                         f"innovation; at or below the scale's clip it would reject ordinary "
                         f"noise), got {value!r}")
    return g


@dataclass(frozen=True)
class GateSettings:
    """The outlier gate of every controller that has one: :class:`STRSettings` (``gate=``), and
    :class:`~polyctl.regulator.physical.PhysicalSettings` (``gate=``) for the physical
    controllers.

    A measurement more than ``threshold`` running scales from the model's one-step prediction is
    replaced by the prediction (a dropout for the controller) before it reaches the filters, the
    law or the estimator (:func:`~polyctl.regulator.kernels.gate_step`). The scale is a
    Huber-clipped mean square of the innovation over ``window``, so outliers barely move it; a
    change that persists beyond ``hold`` is accepted as real and the scale restarts.

    Attributes
    ----------
    threshold : float
        Running scales [1] beyond which a measurement is rejected: 0 turns the gate off, else
        above :data:`~polyctl.regulator.kernels.HUBER`. 5 scales: a false alarm on Gaussian noise
        once in 1.7 million samples.
    window : float
        Memory of the running scale of the innovation [s], > 0.
    hold : float
        Rejections in a row [s] after which a change is accepted, > 0.

    Raises
    ------
    TypeError, ValueError
        A field of the wrong type or out of its range, naming it, its unit and the value.

    Examples
    --------
    >>> from polyctl.regulator.settings import GateSettings
    >>> st = pc.STRSettings.default(pc.ActuatorParams.paper(), gate=GateSettings(hold=0.1))
    >>> st.gate.threshold, st.gate.hold, st.gate.enabled, GateSettings.off().enabled
    (5.0, 0.1, True, False)
    """

    threshold: float = 5.0
    window: float = 2.0
    hold: float = 0.2

    def __post_init__(self):
        object.__setattr__(self, "threshold", _check_threshold(self.threshold, "threshold"))
        object.__setattr__(self, "window", check_float(self.window, "window", "s", positive=True,
                                                       span=True))
        object.__setattr__(self, "hold", check_float(self.hold, "hold", "s", positive=True,
                                                     span=True))

    @classmethod
    def off(cls) -> GateSettings:
        """The gate turned off (``threshold = 0``).

        Returns
        -------
        GateSettings
            Every measurement passes.

        Examples
        --------
        >>> from polyctl.regulator.settings import GateSettings
        >>> GateSettings.off()
        GateSettings(threshold=0.0, window=2.0, hold=0.2)
        """
        return cls(threshold=0.0)

    @property
    def enabled(self) -> bool:
        """Whether the gate rejects anything (``threshold > 0``)."""
        return self.threshold > 0

    def replace(self, **changes) -> GateSettings:
        """A new validated instance with some fields changed.

        Parameters
        ----------
        **changes
            New values of ``threshold``, ``window``, ``hold``.

        Returns
        -------
        GateSettings
            The copy, validated.

        Raises
        ------
        TypeError
            An unknown field.
        ValueError
            An invalid value.

        Examples
        --------
        >>> from polyctl.regulator.settings import GateSettings
        >>> GateSettings().replace(window=1.0).window
        1.0
        """
        _check_names(GateSettings, changes)
        return dataclasses.replace(self, **changes)

    def constants(self, dt: float, y_scale: float) -> np.ndarray:
        """The row of constants the kernels' gate takes at sample time ``dt``
        (:func:`~polyctl.regulator.kernels.gate_constants`).

        Parameters
        ----------
        dt : float
            Sample time [s], > 0.
        y_scale : float
            Output scale [m] the innovations are divided by, > 0.

        Returns
        -------
        numpy.ndarray, shape (9,)
            The row.

        Raises
        ------
        TypeError, ValueError
            ``dt`` or ``y_scale`` not a finite number > 0.

        Examples
        --------
        >>> from polyctl.regulator.settings import GateSettings
        >>> float(GateSettings().constants(0.01, 1e-4)[2])   # hold: 20 samples
        20.0
        """
        dt = check_float(dt, "dt", "s", positive=True)
        y_scale = check_float(y_scale, "y_scale", "m", positive=True)
        return K.gate_constants(self.threshold, self.window, self.hold, dt, y_scale)


def check_gate_settings(gate: object, name: str = "gate") -> GateSettings:
    """``gate`` if it is a :class:`GateSettings`, else TypeError.

    Parameters
    ----------
    gate : object
        The argument.
    name : str
        Its name in the message.

    Returns
    -------
    GateSettings
        ``gate`` itself.

    Raises
    ------
    TypeError
        Not a GateSettings.

    Examples
    --------
    >>> from polyctl.regulator.settings import GateSettings, check_gate_settings
    >>> check_gate_settings(GateSettings()).threshold
    5.0
    """
    if not isinstance(gate, GateSettings):
        raise TypeError(f"{name} must be a GateSettings, got {type(gate).__name__} {gate!r}")
    return gate


def outlier_gate_settings(outlier_gate: float | None = None, outlier_window: float | None = None,
                          outlier_hold: float | None = None) -> GateSettings:
    """The :class:`GateSettings` of the flat spellings ``outlier_gate``, ``outlier_window``,
    ``outlier_hold`` (each None: the default), checked under those names.

    Parameters
    ----------
    outlier_gate : float, optional
        ``threshold`` [1]: 0 (off) or above :data:`~polyctl.regulator.kernels.HUBER`.
    outlier_window : float, optional
        ``window`` [s], > 0.
    outlier_hold : float, optional
        ``hold`` [s], > 0.

    Returns
    -------
    GateSettings
        The gate.

    Raises
    ------
    TypeError, ValueError
        An invalid value, naming its flat name and unit.

    Examples
    --------
    >>> from polyctl.regulator.settings import outlier_gate_settings
    >>> outlier_gate_settings(outlier_gate=0.0)
    GateSettings(threshold=0.0, window=2.0, hold=0.2)
    """
    flat = {k: v for k, v in (("outlier_gate", outlier_gate), ("outlier_window", outlier_window),
                              ("outlier_hold", outlier_hold)) if v is not None}
    return _merge_gate(GateSettings(), flat)


_UNSET = object()  # a flat keyword argument not given (None is a value of forgetting_factor)


def _estimator_name(estimator) -> str:
    """The name of ``estimator``: a name of :data:`ESTIMATORS` or a family's settings object."""
    if isinstance(estimator, tuple(ESTIMATOR_SETTINGS.values())):
        return estimator.name
    if not isinstance(estimator, str):
        raise TypeError(f"estimator must be one of {sorted(ESTIMATORS)} or an RLSSettings, "
                        f"KalmanSettings or GradientSettings, got {type(estimator).__name__} "
                        f"{estimator!r}")
    return check_choice(estimator, "estimator", ESTIMATORS)


def _resolve_estimator(estimator, slots: dict, flat: dict) -> tuple[str, dict]:
    """``(name, {family: settings or None})`` from the arguments of :class:`STRSettings`.

    The flat values are checked first (each naming itself), then that every given setting is
    the chosen estimator's; the estimator's settings object is filled with the defaults. A flat
    value of another estimator equal to its default is dropped: it changes nothing, and code
    that passes every field of earlier versions (all flat) keeps working."""
    checked = {}
    for key, value in flat.items():
        family, fld = FLAT_ESTIMATOR_FIELDS[key]
        checked[key] = ESTIMATOR_SETTINGS[family]._checks[fld](value, key)
    name = _estimator_name(estimator)
    for family, value in slots.items():
        cls = ESTIMATOR_SETTINGS[family]
        if value is not None and not isinstance(value, cls):
            raise TypeError(f"{family} must be a {cls.__name__} or None, got "
                            f"{type(value).__name__} {value!r}")
    if not isinstance(estimator, str):
        if slots[name] is not None and slots[name] != estimator:
            raise TypeError(f"the settings of estimator {name!r} given twice: "
                            f"estimator={estimator!r} and {name}={slots[name]!r}")
        slots = dict(slots, **{name: estimator})
    cls = ESTIMATOR_SETTINGS[name]
    for family, value in slots.items():
        if family != name and value is not None:
            raise ValueError(f"{family}={value!r} are the settings of estimator={family!r}, but "
                             f"the estimator is {name!r}: give estimator={family!r} (or "
                             f"estimator={type(value).__name__}(...)), or leave {family} out")
    for key in list(checked):
        family, fld = FLAT_ESTIMATOR_FIELDS[key]
        if family != name and checked[key] == getattr(_FAMILY_DEFAULTS[family], fld):
            del checked[key]  # another estimator's default: changes nothing (the earlier fields)
            continue
        if family != name:
            other = ESTIMATOR_SETTINGS[family].__name__
            raise ValueError(f"{key} is a setting of estimator={family!r} ({other}), but the "
                             f"estimator is {name!r}: give estimator={family!r} (or "
                             f"estimator={other}(...)) too")
        if slots[name] is not None:
            raise TypeError(f"{key} given twice: as {key}= and in the {cls.__name__} "
                            f"{slots[name]!r}; give it in one place")
    own = slots[name] if slots[name] is not None else cls()
    if checked:
        own = dataclasses.replace(own, **{FLAT_ESTIMATOR_FIELDS[k][1]: v
                                          for k, v in checked.items()})
    return name, {family: (own if family == name else None) for family in ESTIMATOR_SETTINGS}


def _resolve_gate(gate, flat: dict) -> GateSettings:
    """The :class:`GateSettings` of ``gate=`` (None: the defaults) and the flat ``outlier_*``."""
    if gate is not None:
        check_gate_settings(gate)
        if flat:
            raise TypeError(f"{sorted(flat)} given with gate={gate!r}: give the gate's settings "
                            f"in one place")
        return gate
    return _merge_gate(GateSettings(), flat) if flat else GateSettings()


def _merge_gate(base: GateSettings, flat: dict) -> GateSettings:
    """``base`` with the flat ``outlier_*`` values, checked under their flat names."""
    merged = {k: flat.get(k, getattr(base, f)) for k, f in FLAT_GATE_FIELDS.items()}
    g, w, h = K.check_gate(merged["outlier_gate"], merged["outlier_window"],
                           merged["outlier_hold"])
    return GateSettings(threshold=g, window=w, hold=h)


@dataclass(frozen=True, eq=False, init=False)  # array fields: compare by identity, hashable
class STRSettings:
    """Every setting of the estimator and the model-following law.

    Build with :meth:`default` (the actuator, derived from its nominal parameters) or
    :meth:`for_plant` (any SISO model of order 1 or 2), and change fields with :meth:`replace`.
    Coefficient arrays are ``[a1, a2, b1, b2]`` of ``(b1 s + b2)/(s^2 + a1 s + a2)`` in SI units
    ([1/s], [1/s^2], [m/(V s)], [m/(V s^2)] for the actuator; the plant's own units otherwise).

    Checked on creation: ``lower < upper``, ``theta0`` within them; the ``a`` bounds may have any
    sign, but the ``b1`` bounds must not contain zero (its sign is known) and ``b2`` must have the
    sign of ``b1`` on the whole box (``b2/b1 > 0``: the law cancels the plant zero, which must be
    stable). ``reference_model`` is a stable ``G_m`` of order 1 or 2 with relative degree >= 1
    and any DC gain (see :attr:`model_coefficients`).

    The settings that apply to one estimator only live in that estimator's settings object,
    :class:`RLSSettings`, :class:`KalmanSettings` or :class:`GradientSettings`: give it as
    ``estimator=`` (``estimator=KalmanSettings(process_noise=10.0)``), or name the estimator and
    give its settings under its name (``estimator="kalman", kalman=KalmanSettings(...)``). Only
    the chosen estimator's settings are kept (:attr:`rls`, :attr:`kalman`, :attr:`gradient`: the
    others are None); settings of another estimator are a ValueError (a flat one only where it
    differs from that estimator's default, which changes nothing). The outlier gate is a
    :class:`GateSettings` (``gate=``), the same object as the physical controllers'. The flat
    keyword arguments of earlier versions (``beta=``, ``forgetting=``, ``process_noise=``,
    ``outlier_gate=``, ...) still work, here, in :meth:`default`, :meth:`for_plant` and
    :meth:`replace`, and read back as attributes of the same names.

    Attributes
    ----------
    theta0 : ndarray, shape (4,)
        Initial estimates ``[a1, a2, b1, b2]`` [1/s, 1/s^2, m/(V s), m/(V s^2)].
    lower : ndarray, shape (4,)
        Lower projection bounds of the estimates, in the units of ``theta0``.
    upper : ndarray, shape (4,)
        Upper projection bounds, above ``lower``.
    reference_model : control.TransferFunction
        ``G_m`` (default, or None: :func:`reference_model`, 1.5 rad/s, critically damped).
    filter_pole : float
        ``Lambda = (s + filter_pole)^2`` of the regressor filter [rad/s].
    lowpass_cutoff : float
        Corner of Fig. 4's output filter [rad/s]; ``inf`` disables it.
    p0 : float
        Initial covariance ``P0 = p0 I`` (scaled units).
    p_max : float
        Bound on ``tr P`` (scaled units), at least ``4 p0``.
    y_scale : float
        Output scale of the estimator [m].
    v_limit : float or None
        Saturation of the applied voltage [V]; None for none.
    normalize : bool
        Normalised least squares.
    dead_zone : float
        Prediction errors this small leave the estimator as it is [m]; 0 = off.
    anti_windup : {"clamp", "applied"}
        Conditioning of the law's state at the limit, or the observer form only.
    estimator : {"rls", "kalman", "gradient"}
        The estimator (:data:`ESTIMATORS`); given as a name or as the settings object of one
        (:class:`RLSSettings`, :class:`KalmanSettings`, :class:`GradientSettings`), it reads back
        as the name.
    rls : RLSSettings or None
        The settings of ``"rls"`` (``forgetting``, ``beta``, ``forgetting_factor``) when it is
        the estimator, else None; None given is the defaults.
    kalman : KalmanSettings or None
        The settings of ``"kalman"`` (``process_noise``) when it is the estimator, else None.
    gradient : GradientSettings or None
        The settings of ``"gradient"`` (``gain``) when it is the estimator, else None.
    reset_threshold : float
        ``|e|`` above it for ``reset_time`` resets ``P`` to ``P0`` [m]; 0 = off.
    reset_time : float
        See ``reset_threshold`` [s].
    leakage : float
        Sigma-modification towards ``theta0`` [1/s]; 0 = off.
    excitation_floor : float
        Freeze the estimator below this excitation [1], ``< 1``; 0 = off.
    excitation_window : float
        Memory of the excitation monitor [s].
    gate : GateSettings
        The outlier gate (default :class:`GateSettings`: 5 running scales, 2 s, 0.2 s;
        ``GateSettings.off()`` turns it off).

    Other Parameters
    ----------------
    beta, forgetting, forgetting_factor : float, str, float or None
        Flat spellings of the fields of :class:`RLSSettings` (with ``estimator="rls"``); also
        attributes, read from :attr:`rls` (its defaults under another estimator).
    process_noise : float
        Flat spelling of :attr:`KalmanSettings.process_noise` (with ``estimator="kalman"``); also
        an attribute.
    gradient_gain : float
        Flat spelling of :attr:`GradientSettings.gain` (with ``estimator="gradient"``); also an
        attribute.
    outlier_gate, outlier_window, outlier_hold : float
        Flat spellings of :class:`GateSettings`' ``threshold`` [1], ``window`` [s] and ``hold``
        [s]; also attributes.

    Raises
    ------
    TypeError, ValueError
        An invalid field (see above for the rules of the coefficient arrays), settings of an
        estimator other than ``estimator``, or a setting given twice (flat and nested).

    Examples
    --------
    >>> st = pc.STRSettings.default(pc.ActuatorParams.paper())
    >>> np.round(st.scaled(st.theta0), 3), f"{st.y_scale:.3g}"
    (array([4.219, 1.46 , 1.601, 4.382]), '0.000103')
    >>> st.replace(beta=0.2).beta, st.model_coefficients
    (0.2, ((3.0, 2.25), (0.0, 2.25)))
    >>> kf = st.replace(estimator=pc.regulator.KalmanSettings(process_noise=10.0))
    >>> kf.estimator, kf.kalman, kf.rls
    ('kalman', KalmanSettings(process_noise=10.0), None)
    >>> st.replace(process_noise=10.0)
    Traceback (most recent call last):
        ...
    ValueError: process_noise is a setting of estimator='kalman' (KalmanSettings), but ...
    """

    theta0: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    reference_model: ct.TransferFunction = None  # None: reference_model() (1.5 rad/s)
    filter_pole: float = 3.0          # [rad/s], Lambda = (s + filter_pole)^2
    lowpass_cutoff: float = 20.0      # [rad/s], Fig. 4 output filter; inf disables
    p0: float = 1000.0                # initial covariance (scaled units), P0 = p0 I
    p_max: float = 1e4                # bound on tr P (scaled units)
    y_scale: float = 1e-4             # [m] output scale of the estimator
    v_limit: float | None = None      # [V] saturation of the applied voltage
    normalize: bool = True            # normalised least squares
    dead_zone: float = 0.0            # [m] prediction errors this small leave the estimator as is
    anti_windup: str = "clamp"        # "clamp" (conditioning) or "applied" (observer form only)
    estimator: str = "rls"            # "rls" | "kalman" | "gradient" (ESTIMATORS)
    rls: RLSSettings | None = None    # the settings of the estimator in use; the others None
    kalman: KalmanSettings | None = None
    gradient: GradientSettings | None = None
    reset_threshold: float = 0.0      # [m] |e| above it for reset_time: P back to P0; 0 = off
    reset_time: float = 0.5           # [s]
    leakage: float = 0.0              # [1/s] sigma-modification towards theta0; 0 = off
    excitation_floor: float = 0.0     # [1] freeze the estimator below this excitation; 0 = off
    excitation_window: float = 10.0   # [s] memory of the excitation monitor
    gate: GateSettings | None = None  # the outlier gate; None: GateSettings()

    def __init__(self, theta0, lower, upper, reference_model=None, filter_pole=3.0,
                 lowpass_cutoff=20.0, *, p0=1000.0, p_max=1e4, y_scale=1e-4, v_limit=None,
                 normalize=True, dead_zone=0.0, anti_windup="clamp", estimator="rls", rls=None,
                 kalman=None, gradient=None, reset_threshold=0.0, reset_time=0.5, leakage=0.0,
                 excitation_floor=0.0, excitation_window=10.0, gate=None,
                 beta=_UNSET, forgetting=_UNSET, forgetting_factor=_UNSET,
                 process_noise=_UNSET, gradient_gain=_UNSET, outlier_gate=_UNSET,
                 outlier_window=_UNSET, outlier_hold=_UNSET):
        given = dict(theta0=theta0, lower=lower, upper=upper, reference_model=reference_model,
                     filter_pole=filter_pole, lowpass_cutoff=lowpass_cutoff, p0=p0, p_max=p_max,
                     y_scale=y_scale, v_limit=v_limit, normalize=normalize, dead_zone=dead_zone,
                     anti_windup=anti_windup, reset_threshold=reset_threshold,
                     reset_time=reset_time, leakage=leakage, excitation_floor=excitation_floor,
                     excitation_window=excitation_window)
        for name, value in given.items():
            object.__setattr__(self, name, value)
        flat = {k: v for k, v in (("beta", beta), ("forgetting", forgetting),
                                  ("forgetting_factor", forgetting_factor),
                                  ("process_noise", process_noise),
                                  ("gradient_gain", gradient_gain)) if v is not _UNSET}
        flat_gate = {k: v for k, v in (("outlier_gate", outlier_gate),
                                       ("outlier_window", outlier_window),
                                       ("outlier_hold", outlier_hold)) if v is not _UNSET}
        name, slots = _resolve_estimator(estimator, {"rls": rls, "kalman": kalman,
                                                     "gradient": gradient}, flat)
        object.__setattr__(self, "estimator", name)
        for family, value in slots.items():
            object.__setattr__(self, family, value)
        object.__setattr__(self, "gate", _resolve_gate(gate, flat_gate))
        self.__post_init__()


    def __post_init__(self):
        th = _coeff_array(self.theta0, "theta0")
        lo = _coeff_array(self.lower, "lower")
        up = _coeff_array(self.upper, "upper")
        if np.any(up <= lo):
            i = int(np.nonzero(up <= lo)[0][0])
            raise ValueError(f"upper[{i}]={float(up[i])!r} must exceed "
                             f"lower[{i}]={float(lo[i])!r}")
        if np.any(th < lo) or np.any(th > up):
            raise ValueError(f"theta0 {th} must lie within [lower, upper] = [{lo}, {up}]")
        if lo[2] <= 0.0 <= up[2]:
            raise ValueError(f"the bounds of b1 must not contain 0 (the sign of b1 must be known), "
                             f"got lower[2]={float(lo[2])!r}, upper[2]={float(up[2])!r} "
                             f"[m/(V s)]")
        sign = 1.0 if lo[2] > 0 else -1.0
        if not (sign * lo[3] > 0 and sign * up[3] > 0):
            raise ValueError(f"b2/b1 must be > 0 [1/s] on the whole box (minimum phase: the law "
                             f"cancels the plant zero -b2/b1), so b2 must have the sign of b1 "
                             f"({'+' if sign > 0 else '-'}); got lower[3]={float(lo[3])!r}, "
                             f"upper[3]={float(up[3])!r} [m/(V s^2)]")
        object.__setattr__(self, "theta0", th)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", up)
        if self.reference_model is None:
            object.__setattr__(self, "reference_model", reference_model())
        _reference_coeffs(self.reference_model)

        def store(name, value):  # the converted value, not the one given (np.array(3.0), Fraction)
            object.__setattr__(self, name, value)
            return value

        # rates, gains and scales: within [1e-150, 1e150] (span), their squares and reciprocals
        # finite (a filter pole of 5e-324 makes the recovery time infinite, 1e300 l2 = c^2)
        store("filter_pole", check_float(self.filter_pole, "filter_pole", "rad/s", positive=True,
                                         span=True))
        store("lowpass_cutoff", check_positive_or_inf(self.lowpass_cutoff, "lowpass_cutoff",
                                                      "rad/s"))
        store("p0", check_float(self.p0, "p0", "1", positive=True, span=True))
        store("p_max", check_float(self.p_max, "p_max", "1", positive=True, span=True))
        if self.p_max < N_P0 * self.p0:
            raise ValueError(f"p_max={self.p_max!r} must be >= tr P0 = 4 p0 = {4 * self.p0!r}")
        store("y_scale", check_float(self.y_scale, "y_scale", "m", positive=True, span=True))
        if self.v_limit is not None:
            store("v_limit", check_float(self.v_limit, "v_limit", "V", positive=True, span=True))
        store("normalize", check_bool(self.normalize, "normalize"))
        store("dead_zone", check_float(self.dead_zone, "dead_zone", "m", nonnegative=True,
                                       span=True))
        if not isinstance(self.anti_windup, str) or self.anti_windup not in ("clamp", "applied"):
            raise ValueError(f"unknown anti_windup {self.anti_windup!r}; valid: ['applied', 'clamp']")
        store("reset_threshold", check_float(self.reset_threshold, "reset_threshold", "m",
                                             nonnegative=True, span=True))
        store("reset_time", check_float(self.reset_time, "reset_time", "s", positive=True,
                                        span=True))
        store("leakage", check_float(self.leakage, "leakage", "1/s", nonnegative=True, span=True))
        floor = store("excitation_floor", check_float(self.excitation_floor, "excitation_floor",
                                                      "1", nonnegative=True, span=True))
        if floor >= 1.0:
            raise ValueError(f"excitation_floor must be < 1 [1] (the excitation of the normalised "
                             f"regressor is below 1), got {self.excitation_floor!r}")
        store("excitation_window", check_float(self.excitation_window, "excitation_window", "s",
                                               positive=True, span=True))

    @classmethod
    def default(cls, p: ActuatorParams, method: str = "paper", **changes) -> STRSettings:
        """Settings for a plant with nominal parameters ``p`` (see the module docstring).

        Parameters
        ----------
        p : ActuatorParams
            Nominal parameters: ``theta0`` is their reduction, the bounds come from
            :func:`projection_bounds` and ``y_scale`` is the displacement at 0.3 V DC [m].
        method : str
            Reduction, one of :data:`polyctl.model.reduction.REDUCTION_METHODS`.
        **changes
            Any other field, or a flat spelling (``beta=``, ``outlier_gate=``, ...; see the
            class).

        Returns
        -------
        STRSettings
            The validated settings.

        Raises
        ------
        TypeError
            Invalid parameters or an unknown field.
        ValueError
            An unknown method or an invalid field.

        Examples
        --------
        >>> rls = pc.regulator.RLSSettings(beta=0.2)
        >>> st = pc.STRSettings.default(pc.ActuatorParams.paper(), estimator=rls)
        >>> st.beta, st.estimator
        (0.2, 'rls')
        """
        check_params(p, "p")
        if not isinstance(method, str) or method not in REDUCTION_METHODS:
            raise ValueError(f"unknown method {method!r}; valid: {list(REDUCTION_METHODS)}")
        _check_field_names(changes)
        theta0 = reduced_coefficients_numeric(p, method)
        lower, upper = projection_bounds(p, method)
        base = cls(theta0=theta0, lower=np.minimum(lower, theta0), upper=np.maximum(upper, theta0),
                   y_scale=p.dc_gain * 0.3)
        return base.replace(**changes) if changes else base

    @classmethod
    def for_plant(cls, plant, reference_model=None, *, widen: float = 2.0, **changes
                  ) -> STRSettings:
        """Settings for any SISO plant model of order 1 or 2 with relative degree one.

        Parameters
        ----------
        plant : control.TransferFunction or control.StateSpace
            Continuous-time SISO model ``(b1 s + b2)/(s^2 + a1 s + a2)`` or ``b/(s + a)`` of the
            plant (input ``u``, output ``y`` in any units; the units below read [m] and [V] for
            the actuator). Only the sign of ``b1`` needs to be right; the plant must be minimum
            phase, ``b2/b1 > 0``, because the law cancels the plant zero. ``a1``, ``a2`` may be
            zero or negative (integrators, unstable plants).
        reference_model : control.TransferFunction, optional
            ``G_m`` of order 1 or 2 (see :attr:`model_coefficients`); None is the default of the
            field (:func:`reference_model`: 1.5 rad/s, unit DC gain), rarely right for another
            plant.
        widen : float
            Margin factor ``> 1`` [1] of the projection bounds (:func:`plant_bounds`).
        **changes
            Any other field; ``theta0``, ``lower``, ``upper`` or ``y_scale`` given here replace
            the derived ones.

        Notes
        -----
        ``theta0`` is the model's ``[a1, a2, b1, b2]``. A first-order model ``b/(s + a)`` is put in
        the second-order form multiplied by ``(s + c)/(s + c)``, ``c = filter_pole`` [rad/s]:
        ``b1 = b``, ``b2 = b c``, ``a1 = a + c``, ``a2 = a c``. That adds a stable zero the law
        cancels (a controller pole at ``-c``); the estimator, fitting four coefficients to a
        first-order plant, may move along ``[a + c', a c', b, b c']`` without harm: for every
        ``c' > 0`` on that line the loop is again ``y = G_m r`` (see
        :attr:`model_coefficients`). The bounds follow :func:`plant_bounds`. ``y_scale`` is
        ``|G(0)|`` times 1 input unit when the DC gain is finite, else the high-frequency
        asymptote ``|b1| / w`` at the model's frequency scale ``w`` (:func:`plant_bounds`): the
        output for an input of order one, so the estimator's signals are of order one.

        ``lowpass_cutoff`` defaults to ``inf`` (no output filter) here: the estimator's
        second-order model has no room for the filter's lag, and the actuator's 20 rad/s is not
        far enough above a faster plant. Measured on python-control's MRAC example (plant
        ``0.5/(s + 1)``, ``G_m = 2/(s + 2)``, square-wave reference, started from the exact model):
        RMS tracking error 25% of the amplitude with the 20 rad/s filter, 1% at 50 rad/s, 1e-11
        without. For noisy measurements, give ``lowpass_cutoff`` at least ~20 times the fastest
        pole of the plant, of ``G_m`` and of ``Lambda``. The other fields (``filter_pole``,
        ``beta``, ``p0``, ...) keep their defaults, tuned for dynamics near 1 rad/s.

        Returns
        -------
        STRSettings
            The validated settings.

        Raises
        ------
        TypeError
            ``plant`` is not a TransferFunction / StateSpace, or an unknown field is given.
        ValueError
            MIMO, discrete-time, order not 1 or 2, relative degree not 1 (``b1 = 0``), a zero
            ``-b2/b1`` not in the open left half plane, or an invalid field.

        Examples
        --------
        A first-order plant, embedded with ``c = filter_pole = 3`` rad/s:

        >>> import control as ct
        >>> st = pc.STRSettings.for_plant(ct.tf([0.5], [1.0, 1.0]))
        >>> st.theta0, float(st.y_scale), st.lowpass_cutoff
        (array([4. , 3. , 0.5, 1.5]), 0.5, inf)
        """
        _check_field_names(changes)
        if reference_model is not None and "reference_model" in changes:
            raise TypeError("reference_model given twice (argument and change)")
        num, den = plant_coefficients(plant)
        widen = check_float(widen, "widen", "1", span=True)
        if not widen > 1.0:
            raise ValueError(f"widen must be > 1 [1], got {widen!r}")
        c = check_float(changes.get("filter_pole", _FIELD_DEFAULTS["filter_pole"]),
                        "filter_pole", "rad/s", positive=True)
        if den.size == 2:
            a, b = float(den[1]), float(num[0])
            theta0 = np.array([a + c, a * c, b, b * c])
        else:
            theta0 = np.array([den[1], den[2], num[0], num[1]], float)
            if not theta0[3] / theta0[2] > 0:
                raise ValueError(f"plant must be minimum phase (b2/b1 > 0 [1/s]: the law cancels "
                                 f"the plant zero), got its zero at s = -b2/b1 = "
                                 f"{float(-theta0[3] / theta0[2])!r} rad/s "
                                 f"(b1={float(theta0[2])!r}, b2={float(theta0[3])!r})")
        lower, upper = plant_bounds(theta0, widen)
        a1, a2, b1, b2 = theta0
        if a2 != 0:
            y_scale = abs(b2 / a2)
        else:
            w = float(np.max(np.abs(np.roots([1.0, a1, a2])))) or b2 / b1
            y_scale = abs(b1) / w
        fields = dict(theta0=theta0, lower=lower, upper=upper, y_scale=y_scale,
                      lowpass_cutoff=np.inf)
        if reference_model is not None:
            fields["reference_model"] = reference_model
        fields.update(changes)
        return cls(**fields)

    def replace(self, **changes) -> STRSettings:
        """A new validated instance with some fields changed.

        A flat setting of the estimator (``beta=``, ``process_noise=``, ...) or of the gate
        (``outlier_gate=``, ...) changes that field of :attr:`rls` / :attr:`kalman` /
        :attr:`gradient` or :attr:`gate` and keeps the others. A new ``estimator`` drops the
        settings of the old one (they apply to it only): its own start from their defaults, or
        from the settings object given.

        Parameters
        ----------
        **changes
            New values of fields, by name, or of the flat spellings (see the class).

        Returns
        -------
        STRSettings
            A copy with the changes, validated.

        Raises
        ------
        TypeError
            An unknown field, or a setting given twice.
        ValueError
            An invalid value, or a setting of an estimator other than the one in use.

        Examples
        --------
        >>> st = pc.STRSettings.default(pc.ActuatorParams.paper())
        >>> st.replace(v_limit=1.0).v_limit, st.v_limit
        (1.0, None)
        >>> ex = st.replace(forgetting="exponential").replace(beta=0.2)
        >>> ex.rls, ex.replace(estimator="gradient").gradient
        (RLSSettings(forgetting='exponential', beta=0.2, forgetting_factor=None), GradientSettings(gain=30.0))
        """
        _check_field_names(changes)
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        estimator = changes.pop("estimator", self.estimator)
        name = _estimator_name(estimator)
        # the settings of the estimator kept by name stay; an old estimator's go with it, and a
        # settings object given as the estimator replaces them
        keep = name if isinstance(estimator, str) else None
        for family in ESTIMATOR_SETTINGS:
            if family != keep:
                fields[family] = None
        nested_given = not isinstance(estimator, str) or name in changes
        for family in ESTIMATOR_SETTINGS:
            if family in changes:
                fields[family] = changes.pop(family)
        own = {k: changes.pop(k) for k in list(changes)
               if k in FLAT_ESTIMATOR_FIELDS and FLAT_ESTIMATOR_FIELDS[k][0] == name}
        if own and nested_given:  # the TypeError of __init__: the same setting given twice
            fields.update(own)
        elif own:  # into the estimator's settings object, each value checked under its flat name
            cls = ESTIMATOR_SETTINGS[name]
            base = fields[name] or cls()
            fields[name] = None
            estimator = dataclasses.replace(base, **{
                FLAT_ESTIMATOR_FIELDS[k][1]: cls._checks[FLAT_ESTIMATOR_FIELDS[k][1]](v, k)
                for k, v in own.items()})
        gate_flat = {k: changes.pop(k) for k in list(changes) if k in FLAT_GATE_FIELDS}
        if "gate" in changes:  # with flat ones too: the TypeError of a setting given twice
            fields["gate"] = _resolve_gate(changes.pop("gate"), gate_flat)
        elif gate_flat:
            fields["gate"] = _merge_gate(self.gate, gate_flat)
        fields.update(changes)  # the other fields, and flat settings of another estimator
        fields["estimator"] = estimator
        return type(self)(**fields)

    @property
    def estimator_settings(self) -> RLSSettings | KalmanSettings | GradientSettings:
        """The settings object of the estimator in use (:attr:`rls`, :attr:`kalman` or
        :attr:`gradient`)."""
        return getattr(self, self.estimator)

    def _family_value(self, family: str, name: str):
        own = getattr(self, family)
        return getattr(own if own is not None else _FAMILY_DEFAULTS[family], name)

    @property
    def forgetting(self) -> str:
        """``rls.forgetting`` (``"bounded_trace"`` under another estimator)."""
        return self._family_value("rls", "forgetting")

    @property
    def beta(self) -> float:
        """``rls.beta`` [1/s] (its default 0.5 under another estimator)."""
        return self._family_value("rls", "beta")

    @property
    def forgetting_factor(self) -> float | None:
        """``rls.forgetting_factor`` [1 per sample] (None under another estimator)."""
        return self._family_value("rls", "forgetting_factor")

    @property
    def process_noise(self) -> float:
        """``kalman.process_noise`` [1/s] (its default 3 under another estimator)."""
        return self._family_value("kalman", "process_noise")

    @property
    def gradient_gain(self) -> float:
        """``gradient.gain`` [1/s] (its default 30 under another estimator)."""
        return self._family_value("gradient", "gain")

    @property
    def outlier_gate(self) -> float:
        """``gate.threshold`` [1]."""
        return self.gate.threshold

    @property
    def outlier_window(self) -> float:
        """``gate.window`` [s]."""
        return self.gate.window

    @property
    def outlier_hold(self) -> float:
        """``gate.hold`` [s]."""
        return self.gate.hold

    # -- derived ------------------------------------------------------------------------------
    @property
    def model_coefficients(self):
        """``(am, bm)``: ``(a1m, a2m)`` [1/s, 1/s^2] and ``(b1m, b2m)`` [1/s, 1/s^2] of ``G_m``.

        A second-order ``G_m = (b1m s + b2m)/(s^2 + a1m s + a2m)`` is read as it is. A first-order
        ``G_m = k/(s + a)`` is embedded like a first-order plant in :meth:`for_plant`, multiplied
        by ``(s + c)/(s + c)`` with ``c = filter_pole``: ``am = (a + c, a c)``, ``bm = (k, k c)``.
        The law ``B_hat V = B_m r - (A_m - A_hat) y`` then places the closed-loop poles at the
        roots of ``A_m``; the extra root ``-c`` is cancelled by the zero of ``B_m``, so ``y = G_m r``
        still holds exactly for a matched plant, whatever ``c > 0``.
        """
        cached = self.__dict__.get("_model_coefficients")
        if cached is not None:
            return cached
        out = self._embedded_model_coefficients()
        object.__setattr__(self, "_model_coefficients", out)  # the fields are frozen
        return out

    def _embedded_model_coefficients(self):
        num, den = _reference_coeffs(self.reference_model)
        if den.size == 2:
            a, k, c = float(den[1]), float(num[0]), float(self.filter_pole)
            return (a + c, a * c), (k, k * c)
        return (float(den[1]), float(den[2])), (float(num[0]), float(num[1]))

    @property
    def law_floors(self) -> tuple[float, float]:
        """``(b1_min, b2_min)``: the floors of ``b1_hat`` and ``b2_hat`` in the law, scaled units.

        The bounds of ``b1`` and ``b2`` nearest zero, with their sign (the sign of ``b1``): the
        kernels keep ``|b1_hat| >= |b1_min|`` and ``|b2_hat| >= |b2_min|`` (see
        :func:`polyctl.regulator.kernels.control_output`). For positive coefficients (the
        actuator) they are ``lower[2] / y_scale`` and ``lower[3] / y_scale``.
        """
        lo, up = self.scaled(self.lower), self.scaled(self.upper)
        near = lo if lo[2] > 0 else up
        return float(near[2]), float(near[3])

    @property
    def filter_coefficients(self):
        """``(l1, l2)`` of ``Lambda = s^2 + l1 s + l2``."""
        return 2.0 * self.filter_pole, self.filter_pole**2

    @property
    def scale_vector(self) -> np.ndarray:
        """Factors from scaled to SI estimates: ``[1, 1, y_scale, y_scale]``."""
        return np.array([1.0, 1.0, self.y_scale, self.y_scale])

    def scaled(self, arr: ArrayLike) -> np.ndarray:
        """SI coefficients ``[a1, a2, b1, b2]`` to the estimator's scaled units.

        Parameters
        ----------
        arr : array_like, shape (..., 4)
            Coefficients [1/s, 1/s^2, m/(V s), m/(V s^2)].

        Returns
        -------
        ndarray, shape (..., 4)
            ``arr / [1, 1, y_scale, y_scale]`` [1/s, 1/s^2, 1/(V s), 1/(V s^2)].

        Examples
        --------
        >>> import control as ct
        >>> st = pc.STRSettings.for_plant(ct.tf([0.5], [1.0, 1.0]))
        >>> st.scaled(st.theta0)
        array([4., 3., 1., 3.])
        """
        return np.asarray(arr, float) / self.scale_vector

    def forgetting_factor_at(self, dt: float) -> float:
        """Forgetting factor per sample of length ``dt`` [s]: :attr:`forgetting_factor` when given,
        else ``exp(-beta dt)`` (a memory of ``1/beta`` seconds at any sample time) [1].

        Parameters
        ----------
        dt : float
            Sample time [s], > 0.

        Returns
        -------
        float
            The factor per sample [1].

        Raises
        ------
        TypeError, ValueError
            ``dt`` is not a finite positive number.

        Examples
        --------
        >>> st = pc.STRSettings.default(pc.ActuatorParams.paper())
        >>> round(st.forgetting_factor_at(0.01), 6)
        0.995012
        """
        dt = check_float(dt, "dt", "s", positive=True)
        if self.forgetting_factor is not None:
            return float(self.forgetting_factor)
        return float(np.exp(-self.beta * dt))

    def beta_at(self, dt: float) -> float:
        """Forgetting rate [1/s] at samples of ``dt`` [s]: ``beta``, or ``-ln(forgetting_factor)/dt``
        when a factor per sample is given.

        Parameters
        ----------
        dt : float
            Sample time [s], > 0.

        Returns
        -------
        float
            The forgetting rate [1/s].

        Raises
        ------
        TypeError, ValueError
            ``dt`` is not a finite positive number.

        Examples
        --------
        >>> st = pc.STRSettings.default(pc.ActuatorParams.paper())
        >>> st.beta_at(0.01), round(st.replace(forgetting_factor=0.99).beta_at(0.01), 6)
        (0.5, 1.005034)
        """
        dt = check_float(dt, "dt", "s", positive=True)
        if self.forgetting_factor is None:
            return float(self.beta)
        return float(-np.log(self.forgetting_factor) / dt)

    @property
    def process_noise_matrix(self) -> np.ndarray:
        """``Q`` of ``estimator="kalman"`` (4 x 4, scaled units per second):
        ``process_noise diag(theta0_scaled)^2``.

        The parameters' random walk relative to ``theta0`` [1/s], measured in the unit of ``P``:
        the estimator takes the normalised prediction error to have unit noise intensity (as the
        least-squares forms do), so ``process_noise`` is the ratio of the parameters' relative
        drift rate to that noise, a tuning knob like ``beta``
        (:func:`~polyctl.regulator.kernels.kalman_step`).
        """
        return self.process_noise * np.diag(self.scaled(self.theta0) ** 2)


N_P0 = 4
_FIELD_DEFAULTS = {f.name: f.default for f in dataclasses.fields(STRSettings)}
_FAMILY_DEFAULTS = {name: cls() for name, cls in ESTIMATOR_SETTINGS.items()}


def _check_field_names(changes: dict) -> None:
    valid = ([f.name for f in dataclasses.fields(STRSettings)] + list(FLAT_ESTIMATOR_FIELDS)
             + list(FLAT_GATE_FIELDS))
    unknown = sorted(set(changes) - set(valid))
    if unknown:
        raise TypeError(f"unknown STRSettings field(s) {unknown}; valid: {valid}")

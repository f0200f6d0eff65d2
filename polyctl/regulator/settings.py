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
- Initial estimates: the nominal ``"paper"`` reduction. Projection bounds: each coefficient between
  the extremes it takes when D, R, C and Cm each range over 0.4x..2x (corners of that box), widened
  by a factor 2 each way.
"""

from __future__ import annotations

import dataclasses
import itertools
import numbers
from dataclasses import dataclass, field

import control as ct
import numpy as np

from .._validate import check_bool, check_choice, check_float, check_pair
from ..model.params import ActuatorParams, check_params
from ..model.reduction import REDUCTION_METHODS, reduced_coefficients_numeric

__all__ = ["reference_model", "regressor_filter", "output_filter", "STRSettings",
           "projection_bounds"]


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
    """
    omega_m = check_float(omega_m, "omega_m", "rad/s", positive=True)
    zeta = check_float(zeta, "zeta", "1", positive=True)
    a1m, a2m = 2 * zeta * omega_m, omega_m**2
    if zero is None:
        num = [a2m]
    else:
        zero = check_float(zero, "zero", "rad/s", positive=True)
        num = [a2m / zero, a2m]
    return ct.tf(num, [1.0, a1m, a2m], name="G_m", inputs="r", outputs="y_model")


def regressor_filter(lam: float = 3.0) -> ct.TransferFunction:
    """``H_f = 1/(s + lam)^2`` [lam in rad/s], the regressor filter of eq. (18)."""
    lam = check_float(lam, "lam", "rad/s", positive=True)
    return ct.tf([1.0], [1.0, 2 * lam, lam**2], name="H_f")


def output_filter(cutoff: float = 20.0) -> ct.TransferFunction:
    """Fig. 4's low-pass filter ``cutoff/(s + cutoff)`` on the measured output [cutoff in rad/s]."""
    cutoff = check_float(cutoff, "cutoff", "rad/s", positive=True)
    return ct.tf([cutoff], [1.0, cutoff], name="lowpass", inputs="y_meas", outputs="y_f")


def _tf_coeffs(G: ct.TransferFunction, name: str):
    num = np.atleast_1d(np.squeeze(np.asarray(G.num[0][0], float)))
    den = np.atleast_1d(np.squeeze(np.asarray(G.den[0][0], float)))
    if den.size != 3 or num.size > 2:
        raise ValueError(f"{name} must be (b1 s + b2)/(s^2 + a1 s + a2), got num={num}, den={den}")
    num = np.r_[np.zeros(2 - num.size), num] / den[0]
    den = den / den[0]
    return num, den


def projection_bounds(p: ActuatorParams, method: str = "paper", span=(0.4, 2.0),
                      widen: float = 2.0):
    """Bounds ``(lower, upper)`` on ``[a1, a2, b1, b2]`` from the corners of a parameter box.

    Each of D, R, C, Cm is set to ``span[0]`` or ``span[1]`` times nominal (16 corners); each reduced
    coefficient's extremes over the corners are divided / multiplied by ``widen``.

    ``span`` is a pair of finite factors ``0 < low < high`` [1]; ``widen`` is finite and >= 1 [1].
    """
    check_params(p, "p")
    check_choice(method, "method", REDUCTION_METHODS)
    span = check_pair(span, "span", "1", "factors")
    widen = check_float(widen, "widen", "1")
    if widen < 1.0:
        raise ValueError(f"widen must be >= 1 [1], got {widen!r}")
    corners = []
    for f in itertools.product(span, repeat=4):
        q = p.scaled(D=f[0], R=f[1], C=f[2], Cm=f[3])
        corners.append(reduced_coefficients_numeric(q, method))
    corners = np.array(corners)
    return corners.min(axis=0) / widen, corners.max(axis=0) * widen


_COEFF_UNITS = "[1/s, 1/s^2, m/(V s), m/(V s^2)]"


def _coeff_array(value, name: str) -> np.ndarray:
    if isinstance(value, (str, bytes)):
        raise TypeError(f"{name} must be 4 real numbers [a1, a2, b1, b2] {_COEFF_UNITS}, got "
                        f"{type(value).__name__} {value!r}")
    try:
        arr = np.asarray(value, float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be 4 real numbers [a1, a2, b1, b2] {_COEFF_UNITS}, got "
                        f"{type(value).__name__} {value!r}") from exc
    if arr.size != 4 or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 4 finite numbers [a1, a2, b1, b2] {_COEFF_UNITS}, got "
                         f"{arr}")
    return arr


@dataclass(frozen=True, eq=False)  # array fields: compare by identity, hashable
class STRSettings:
    """Every setting of the estimator and the model-following law.

    Build with :meth:`default` (derived from the nominal parameters) and change fields with
    :meth:`replace`. Coefficient arrays are ``[a1, a2, b1, b2]`` in SI units ([1/s], [1/s^2],
    [m/(V s)], [m/(V s^2)]).
    """

    theta0: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    reference_model: ct.TransferFunction = field(default_factory=reference_model)
    filter_pole: float = 3.0          # [rad/s], Lambda = (s + filter_pole)^2
    lowpass_cutoff: float = 20.0      # [rad/s], Fig. 4 output filter; inf disables
    beta: float = 0.5                 # [1/s] forgetting
    p0: float = 1000.0                # initial covariance (scaled units), P0 = p0 I
    p_max: float = 1e4                # bound on tr P (scaled units)
    y_scale: float = 1e-4             # [m] output scale of the estimator
    v_limit: float | None = None      # [V] saturation of the applied voltage
    normalize: bool = True            # normalised least squares
    dead_zone: float = 0.0            # [m] prediction errors this small leave the estimator as is
    anti_windup: str = "clamp"        # "clamp" (conditioning) or "applied" (observer form only)

    def __post_init__(self):
        th = _coeff_array(self.theta0, "theta0")
        lo = _coeff_array(self.lower, "lower")
        up = _coeff_array(self.upper, "upper")
        if np.any(lo <= 0):
            raise ValueError(f"lower bounds must be > 0 (the reduced model's coefficients are "
                             f"positive), got {lo}")
        if np.any(up <= lo):
            i = int(np.nonzero(up <= lo)[0][0])
            raise ValueError(f"upper[{i}]={up[i]!r} must exceed lower[{i}]={lo[i]!r}")
        if np.any(th < lo) or np.any(th > up):
            raise ValueError(f"theta0 {th} must lie within [lower, upper] = [{lo}, {up}]")
        object.__setattr__(self, "theta0", th)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", up)
        Gm = self.reference_model
        if not isinstance(Gm, ct.TransferFunction):
            raise TypeError(f"reference_model must be a control.TransferFunction "
                            f"(b1m s + b2m)/(s^2 + a1m s + a2m), got {type(Gm).__name__}")
        if Gm.ninputs != 1 or Gm.noutputs != 1:
            raise ValueError(f"reference_model must be SISO, got {Gm.ninputs} inputs and "
                             f"{Gm.noutputs} outputs")
        if Gm.isdtime(strict=True):
            raise ValueError(f"reference_model must be continuous-time, got dt={Gm.dt!r} s")
        num, den = _tf_coeffs(Gm, "reference_model")
        if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
            raise ValueError(f"reference_model must have finite coefficients, got num={num}, "
                             f"den={den}")
        if not (den[1] > 0 and den[2] > 0):
            raise ValueError(f"reference_model must be stable (a1m > 0 [1/s], a2m > 0 [1/s^2]), "
                             f"got a1m={float(den[1])!r}, a2m={float(den[2])!r}")
        check_float(self.filter_pole, "filter_pole", "rad/s", positive=True)
        lc = self.lowpass_cutoff
        if isinstance(lc, bool) or not isinstance(lc, numbers.Real):
            raise TypeError(f"lowpass_cutoff must be a real number [rad/s] (inf disables), got "
                            f"{type(lc).__name__} {lc!r}")
        if not (lc == np.inf or lc > 0):
            raise ValueError(f"lowpass_cutoff must be > 0 [rad/s] or inf, got {lc!r}")
        check_float(self.beta, "beta", "1/s", nonnegative=True)
        check_float(self.p0, "p0", "1", positive=True)
        check_float(self.p_max, "p_max", "1", positive=True)
        if self.p_max < N_P0 * self.p0:
            raise ValueError(f"p_max={self.p_max!r} must be >= tr P0 = 4 p0 = {4 * self.p0!r}")
        check_float(self.y_scale, "y_scale", "m", positive=True)
        if self.v_limit is not None:
            check_float(self.v_limit, "v_limit", "V", positive=True)
        check_bool(self.normalize, "normalize")
        check_float(self.dead_zone, "dead_zone", "m", nonnegative=True)
        if not isinstance(self.anti_windup, str) or self.anti_windup not in ("clamp", "applied"):
            raise ValueError(f"unknown anti_windup {self.anti_windup!r}; valid: ['applied', 'clamp']")

    @classmethod
    def default(cls, p: ActuatorParams, method: str = "paper", **changes) -> STRSettings:
        """Settings for a plant with nominal parameters ``p`` (see the module docstring)."""
        check_params(p, "p")
        if not isinstance(method, str) or method not in REDUCTION_METHODS:
            raise ValueError(f"unknown method {method!r}; valid: {list(REDUCTION_METHODS)}")
        _check_field_names(changes)
        theta0 = reduced_coefficients_numeric(p, method)
        lower, upper = projection_bounds(p, method)
        base = cls(theta0=theta0, lower=np.minimum(lower, theta0), upper=np.maximum(upper, theta0),
                   y_scale=p.dc_gain * 0.3)
        return base.replace(**changes) if changes else base

    def replace(self, **changes) -> STRSettings:
        """A new validated instance with some fields changed."""
        _check_field_names(changes)
        return dataclasses.replace(self, **changes)

    # -- derived ------------------------------------------------------------------------------
    @property
    def model_coefficients(self):
        """``(am, bm)``: ``(a1m, a2m)`` and ``(b1m, b2m)`` of the reference model."""
        num, den = _tf_coeffs(self.reference_model, "reference_model")
        return (float(den[1]), float(den[2])), (float(num[0]), float(num[1]))

    @property
    def filter_coefficients(self):
        """``(l1, l2)`` of ``Lambda = s^2 + l1 s + l2``."""
        return 2.0 * self.filter_pole, self.filter_pole**2

    @property
    def scale_vector(self) -> np.ndarray:
        """Factors from scaled to SI estimates: ``[1, 1, y_scale, y_scale]``."""
        return np.array([1.0, 1.0, self.y_scale, self.y_scale])

    def scaled(self, arr) -> np.ndarray:
        """SI coefficients ``[a1, a2, b1, b2]`` to the estimator's scaled units."""
        return np.asarray(arr, float) / self.scale_vector


N_P0 = 4


def _check_field_names(changes: dict) -> None:
    valid = [f.name for f in dataclasses.fields(STRSettings)]
    unknown = sorted(set(changes) - set(valid))
    if unknown:
        raise TypeError(f"unknown STRSettings field(s) {unknown}; valid: {valid}")

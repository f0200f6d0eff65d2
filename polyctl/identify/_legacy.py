"""Identification of the actuator parameters from measured responses.

Two estimators share one result type, :class:`FitResult`:

- :func:`fit_frequency_response`: measured displacement ``y/V`` [m/V] and/or admittance ``I/V`` [S]
  (the current whose charge drives the displacement, as :func:`polyctl.admittance_response`) on a
  frequency grid, fitted with the exact model (eqs. 8 and 14 corrected, see :mod:`polyctl.exact`).
  The residuals are the real and imaginary parts of ``log(model / data)``: the error of the
  log-magnitude [neper] and of the phase [rad], so decades of magnitude weigh alike.
- :func:`fit_step_response`: sampled voltage and displacement in time, fitted with the modal plant
  (:func:`polyctl.plant.modal_matrices`) simulated exactly under a zero-order hold
  (:func:`zoh_response`).

Any subset of the six fields of :class:`~polyctl.params.ActuatorParams` is free; the others are held
at ``initial``. Parameters are optimised as ``log(p / p_initial)`` (always positive, dimensionless,
well scaled) by :func:`scipy.optimize.least_squares`; standard errors come from the Jacobian at the
solution and the residual variance, ``cov(log p) = s^2 (J^T J)^+``, and ``stderr = p * sqrt(diag)``
(first order).

Identifiability
---------------
Some combinations of parameters leave a response unchanged. The displacement
``y/V = Cm / (s R + 1/(C (1 + g(s))))`` is invariant under ``(Cm, R, C) -> (k Cm, k R, C / k)``:
from ``y`` alone (frequency or time domain) only ``D``, ``Cm C`` and ``R C`` are determined. The
admittance ``I/V = s / (s R + 1/(C (1 + g)))`` does not contain ``Cm`` and fixes ``R`` and ``C``
separately, so the two together determine all four. ``g`` depends on ``h``, ``delta`` and ``D``
only through ``h/delta`` and ``h^2/D``, so those three are never separable.

Such degeneracies are found numerically, not from a list: the Jacobian of the weighted residuals
with respect to the log-parameters is computed before the fit, and a singular value below
``rank_rtol`` times the largest marks a direction the data cannot see. By default
(``singular="raise"``) that is a ``ValueError`` raised before any fitting, naming the combination;
``singular="fix"`` fits only the determined directions, holds the undetermined one at ``initial``,
reports it in :attr:`FitResult.identifiable` and gives an infinite standard error to every parameter
it touches. :class:`Identifiability` always lists the products of parameters that the data
determine, with their values and standard errors.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import scipy.optimize as so
import scipy.signal as ss

from .._validate import check_choice, check_float, check_int, check_omega, check_time_grid
from ..model.exact import admittance_response, displacement_response
from ..model.params import FIELDS, UNITS, ActuatorParams, check_params
from ..model.plant import modal_matrices, mode_count_for_accuracy
from ..model.reduction import REDUCTION_METHODS, reduced_coefficients_numeric, reduced_tf

__all__ = [
    "FitResult",
    "Identifiability",
    "Combination",
    "STRDesign",
    "fit_frequency_response",
    "fit_step_response",
    "zoh_response",
    "DEFAULT_FIT",
]

#: Fields fitted by default by :func:`fit_frequency_response` (``h`` and ``delta`` held).
DEFAULT_FIT = ("D", "R", "C", "Cm")

# Central-difference step in log-parameter space: truncation ~ step^2 / 6 ~ 2e-11 and rounding
# ~ 1e-16 / step ~ 1e-11 relative, so an exact invariance shows as a singular value ~ 1e-10 of the
# largest, far below the default rank_rtol = 1e-7.
_FD_STEP = 1e-5
# Log-factors are clipped here during the search, so a wild trial step cannot overflow.
_LOG_CLIP = 40.0
# Stand-in for a non-finite residual during the search: huge, so the optimiser backs off.
_BAD_RESIDUAL = 1e100
# Tolerance on |component| of a unit null vector for a field (or a combination) to count as
# orthogonal to the undetermined directions.
_ORTHO_TOL = 1e-5
# Samples per block in the time-domain simulation (memory: block x modes doubles).
_CHUNK = 4096
# Extra residuals required beyond two per free parameter.
_MIN_EXTRA_RESIDUALS = 4


# ---------------------------------------------------------------------------------------------
# result types
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Combination:
    """A product of parameters ``prod p_i ** exponents[i]`` that the data determine.

    Attributes
    ----------
    name : str
        E.g. ``"Cm*C"``, ``"R/Cm"``, ``"h^2/D"`` or a single field ``"D"``.
    exponents : dict of str -> int
        Exponent of each field in the product.
    value : float
        Value at the fitted parameters [product of the fields' units].
    stderr : float
        Standard error of ``value`` [same units], from the covariance of the log-parameters.
    """

    name: str
    exponents: dict
    value: float
    stderr: float

    @property
    def rel_stderr(self) -> float:
        """Relative standard error of :attr:`value` (dimensionless)."""
        return self.stderr / self.value


@dataclass(frozen=True)
class Identifiability:
    """Which combinations of the free parameters the data determine.

    ``str(ident)`` is a readable account (:attr:`note`).

    Attributes
    ----------
    free : tuple of str
        The fitted fields.
    rank : int
        Numerical rank of the Jacobian of the weighted residuals in log-parameters.
    singular_values : ndarray
        Its singular values divided by the largest, descending (dimensionless).
    determined : tuple of Combination
        ``rank`` independent products of parameters that the data fix, with values and errors:
        every individually determined field, then products of the others.
    null_directions : tuple of dict
        One dict per undetermined direction, field -> exponent ``e_i``: scaling every ``p_i`` by
        ``k ** e_i`` leaves the model's response unchanged (to first order; exactly for the
        structural invariances described in the module docstring).
    undetermined : tuple of str
        Free fields that are not determined individually.
    poorly_determined : tuple of str
        Free fields with a relative standard error above 50%.
    note : str
        The account in words.
    """

    free: tuple
    rank: int
    singular_values: np.ndarray = field(repr=False)
    determined: tuple
    null_directions: tuple
    undetermined: tuple
    poorly_determined: tuple
    note: str

    @property
    def complete(self) -> bool:
        """True if every free parameter is determined by the data."""
        return self.rank == len(self.free)

    def __str__(self) -> str:
        return self.note


class STRDesign(NamedTuple):
    """Starting point of a self-tuning regulator designed from a fit (:meth:`FitResult.design`).

    Attributes
    ----------
    model : control.TransferFunction
        ``(b1 s + b2) / (s^2 + a1 s + a2)`` of ``y/V`` [m/V] at the fitted parameters.
    theta0 : ndarray, shape (4,)
        Initial estimates ``[a1, a2, b1, b2]`` [1/s, 1/s^2, m/(V s), m/(V s^2)].
    lower, upper : ndarray, shape (4,)
        Projection bounds for the estimates (same units), ``0 < lower < theta0 < upper``.
    """

    model: object
    theta0: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


@dataclass(frozen=True, eq=False)
class FitResult:
    """Outcome of :func:`fit_frequency_response` or :func:`fit_step_response`.

    Attributes
    ----------
    params : ActuatorParams
        Fitted parameters (the fields not in :attr:`free` are those of :attr:`initial`).
    initial : ActuatorParams
        The starting point.
    free : tuple of str
        The fitted fields.
    stderr : dict of str -> float
        Standard error of each free field in its own unit (``UNITS``); ``inf`` for a field the data
        do not determine. Fixed fields are not listed.
    rel_stderr : dict of str -> float
        The same divided by the value (the standard error of ``log p``).
    covariance : ndarray, shape (n_free, n_free)
        Covariance of ``log p`` for the free fields, in the order of :attr:`free` (pseudo-inverse
        on the determined subspace).
    residuals : ndarray
        Weighted residual vector at the solution, as minimised. Frequency fits: for each data set
        given (displacement first), ``Re log(model/data)`` then ``Im log(model/data)`` on ``omega``,
        times the weights. Step fits: ``(y_model - y) * weights``.
    residual_std : float
        ``sqrt(sum(residuals**2) / (n_weighted - rank))``, ``n_weighted`` the number of residuals
        with nonzero weight: about 1 if the weights are the inverse noise standard deviations.
    identifiable : Identifiability
        What the data determine.
    success : bool
        The optimiser's convergence flag; :attr:`message` says more.
    message : str
    nfev : int
        Number of residual evaluations by the optimiser.
    kind : {"frequency", "step"}
    data : dict
        The validated data (``omega``, ``displacement``, ``admittance``; or ``t``, ``V``, ``y``,
        ``n_modes``), used by :meth:`plot`.
    """

    params: ActuatorParams
    initial: ActuatorParams
    free: tuple
    stderr: dict
    rel_stderr: dict
    covariance: np.ndarray = field(repr=False)
    residuals: np.ndarray = field(repr=False)
    residual_std: float
    identifiable: Identifiability
    success: bool
    message: str
    nfev: int
    kind: str
    data: dict = field(repr=False)

    # -- reporting ------------------------------------------------------------------------------
    def summary(self) -> str:
        """A table of the free fields: initial, fitted value, standard error [unit] and relative."""
        head = f"{'param':<6}{'initial':>13}{'fitted':>13}{'stderr':>12}{'rel':>9}  unit"
        lines = [head, "-" * len(head)]
        for k in self.free:
            rel = self.rel_stderr[k]
            rel_s = f"{100 * rel:>8.2f}%" if math.isfinite(rel) else f"{'inf':>9}"
            lines.append(f"{k:<6}{getattr(self.initial, k):>13.5g}{getattr(self.params, k):>13.5g}"
                         f"{self.stderr[k]:>12.3g}{rel_s}  {UNITS[k]}")
        lines.append(f"residual std {self.residual_std:.4g} (weighted), {self.nfev} evaluations, "
                     f"{'converged' if self.success else 'NOT converged: ' + self.message}")
        return "\n".join(lines)

    def plot(self, fig=None, show_initial: bool = True):
        """Compare data and fitted model; returns a :class:`matplotlib.figure.Figure`.

        Frequency fits: Bode plot (magnitude and phase, one column per data set given), data as
        markers, the fitted exact model as a line on a dense grid. Step fits: measured and
        fitted displacement [mm] and their difference.

        Parameters
        ----------
        fig : matplotlib.figure.Figure, optional
            Figure to draw into (cleared first). By default a new figure is made without pyplot,
            so no figure is left registered in pyplot's state; in a notebook, display it by ending
            the cell with it (``%matplotlib inline``) or save it with ``fig.savefig``.
        show_initial : bool
            Also draw the model at :attr:`initial` (dashed).
        """
        from matplotlib.figure import Figure

        if fig is None:
            fig = Figure(figsize=(8.0, 6.0), layout="constrained")
        else:
            fig.clear()
        if self.kind == "frequency":
            self._plot_bode(fig, show_initial)
        else:
            self._plot_step(fig, show_initial)
        return fig

    def _plot_bode(self, fig, show_initial):
        w = self.data["omega"]
        dense = np.logspace(np.log10(w[0]), np.log10(w[-1]), 400) if w.size > 1 else w
        sets = [(name, unit, func) for name, unit, func in
                (("displacement", "m/V", displacement_response),
                 ("admittance", "S", admittance_response))
                if self.data.get(name) is not None]
        axes = fig.subplots(2, len(sets), sharex=True, squeeze=False)
        for j, (name, unit, func) in enumerate(sets):
            meas = self.data[name]
            fitted = func(self.params, 1j * dense)
            am, ap = axes[0, j], axes[1, j]
            am.loglog(w, np.abs(meas), "o", ms=4, mfc="none", color="k", label="data")
            am.loglog(dense, np.abs(fitted), "-", color="C0", lw=2, label="fit")
            ap.semilogx(w, np.degrees(np.unwrap(np.angle(meas))), "o", ms=4, mfc="none",
                        color="k")
            ap.semilogx(dense, np.degrees(np.unwrap(np.angle(fitted))), "-", color="C0", lw=2)
            if show_initial:
                init = func(self.initial, 1j * dense)
                am.loglog(dense, np.abs(init), "--", color="C1", lw=1.2, label="initial")
                ap.semilogx(dense, np.degrees(np.unwrap(np.angle(init))), "--", color="C1",
                            lw=1.2)
            am.set_title({"displacement": "displacement y/V", "admittance": "admittance I/V"}[name])
            am.set_ylabel(f"magnitude [{unit}]")
            ap.set_ylabel("phase [deg]")
            ap.set_xlabel("frequency [rad/s]")
            for a in (am, ap):
                a.grid(True, which="both", alpha=0.3)
            am.legend(fontsize=8)
        return fig

    def _plot_step(self, fig, show_initial):
        t, V, y, n = (self.data[k] for k in ("t", "V", "y", "n_modes"))
        fitted = zoh_response(self.params, t, V, n)
        ax, ar = fig.subplots(2, 1, sharex=True, height_ratios=[3, 1])
        ax.plot(t, 1e3 * y, ".", ms=3, color="k", label="data")
        ax.plot(t, 1e3 * fitted, "-", color="C0", lw=2, label=f"fit ({n} modes)")
        if show_initial:
            ax.plot(t, 1e3 * zoh_response(self.initial, t, V, n), "--", color="C1", lw=1.2,
                    label="initial")
        ar.plot(t, 1e3 * (y - fitted), ".", ms=3, color="k")
        ax.set_ylabel("displacement [mm]")
        ar.set_ylabel("data - fit [mm]")
        ar.set_xlabel("time [s]")
        for a in (ax, ar):
            a.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        return fig

    # -- control design -------------------------------------------------------------------------
    def design(self, method: str = "dc", margin: float = 0.2, factors=(0.4, 2.0),
               vary=("D", "R", "C", "Cm"), grid: int = 3) -> STRDesign:
        """Reduced model, STR initial estimates and projection bounds at the fitted parameters.

        Parameters
        ----------
        method : str
            Reduction method of :func:`polyctl.reduced_tf` (default ``"dc"``: eq. 17 with the exact
            DC gain).
        margin : float
            Relative margin added outside the range of the coefficients over the box
            (dimensionless, >= 0): ``lower = min / (1 + margin)``, ``upper = max * (1 + margin)``.
        factors : (float, float)
            The box: each field in ``vary`` ranges over ``[factors[0], factors[1]]`` times its
            fitted value (dimensionless, ``0 < factors[0] <= 1 <= factors[1]``). The default,
            0.4..2, covers a -60% .. +100% change of each.
        vary : sequence of str
            Fields that may drift in operation.
        grid : int
            Points per field across the box, log-spaced (>= 2; 2 = the corners only). The default
            3 adds the fitted value, so that a coefficient that is not monotonic in a field is
            still bracketed at the centre lines.

        Returns
        -------
        STRDesign
            ``(model, theta0, lower, upper)``: ``theta0 = [a1, a2, b1, b2]`` of ``model``, and
            bounds with ``0 < lower < theta0 < upper``.
        """
        check_choice(method, "method", REDUCTION_METHODS)
        margin = check_float(margin, "margin", "1", nonnegative=True)
        lo_f, hi_f = _check_factors(factors)
        vary = _check_fit(vary, "vary")
        grid = check_int(grid, "grid", 2, 9)
        p = self.params
        model = reduced_tf(p, method)
        theta0 = reduced_coefficients_numeric(p, method)
        levels = np.geomspace(lo_f, hi_f, grid)
        coeffs = [theta0]
        for combo in itertools.product(levels, repeat=len(vary)):
            q = p.scaled(**dict(zip(vary, (float(c) for c in combo), strict=True)))
            coeffs.append(reduced_coefficients_numeric(q, method))
        coeffs = np.array(coeffs)
        if not np.all(np.isfinite(coeffs)) or np.any(coeffs <= 0):
            raise ValueError(f"reduced coefficients [a1, a2, b1, b2] are not all finite and > 0 "
                             f"over the box {factors!r} x {list(vary)} (method {method!r}); "
                             f"narrow the box")
        lower = coeffs.min(axis=0) / (1.0 + margin)
        upper = coeffs.max(axis=0) * (1.0 + margin)
        return STRDesign(model=model, theta0=theta0, lower=lower, upper=upper)


# ---------------------------------------------------------------------------------------------
# argument checks
# ---------------------------------------------------------------------------------------------
def _check_fit(fit, name: str = "fit") -> tuple:
    if isinstance(fit, str):
        fit = (fit,)
    try:
        names = tuple(fit)
    except TypeError as exc:
        raise TypeError(f"{name} must be a sequence of field names from {list(FIELDS)}, got "
                        f"{fit!r}") from exc
    if not names:
        raise ValueError(f"{name} must name at least one field from {list(FIELDS)}")
    for k in names:
        if not isinstance(k, str) or k not in FIELDS:
            raise ValueError(f"unknown field {k!r} in {name}; valid: {list(FIELDS)}")
    dup = sorted({k for k in names if names.count(k) > 1})
    if dup:
        raise ValueError(f"{name} names {dup} more than once")
    return names


def _check_factors(factors) -> tuple[float, float]:
    try:
        lo, hi = factors
    except (TypeError, ValueError) as exc:
        raise TypeError(f"factors must be a pair (low, high) of multipliers [1], got "
                        f"{factors!r}") from exc
    lo = check_float(lo, "factors[0]", "1", positive=True)
    hi = check_float(hi, "factors[1]", "1", positive=True)
    if not lo <= 1.0 <= hi:
        raise ValueError(f"factors must satisfy low <= 1 <= high [1], got {factors!r}")
    return lo, hi


def _check_complex_data(x, name: str, unit: str, shape) -> np.ndarray:
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError) as exc:  # pragma: no cover - asarray rarely fails
        raise TypeError(f"{name} must be an array of complex responses [{unit}]") from exc
    if not np.iscomplexobj(arr):
        raise TypeError(f"{name} must be complex (magnitude and phase) [{unit}], got a "
                        f"{arr.dtype} array; pass magnitude * exp(1j * phase)")
    arr = arr.astype(complex)
    if arr.shape != shape:
        raise ValueError(f"{name} must have the shape of omega {shape}, got {arr.shape}")
    bad = ~np.isfinite(arr) | (arr == 0)
    if np.any(bad):
        i = int(np.nonzero(bad)[0][0])
        raise ValueError(f"{name} must be finite and nonzero [{unit}]: {name}[{i}] = {arr[i]!r}")
    return arr


def _check_real_series(x, name: str, unit: str, shape) -> np.ndarray:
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


def _check_weight(w, name: str, unit: str, shape) -> np.ndarray:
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


def _check_count(n_residuals: int, n_free: int, what: str):
    need = 2 * n_free + _MIN_EXTRA_RESIDUALS
    if n_residuals < need:
        raise ValueError(f"too few data: {what} give {n_residuals} real residuals, but "
                         f"{n_free} free parameter(s) need at least {need} "
                         f"(2 per parameter + {_MIN_EXTRA_RESIDUALS})")


# ---------------------------------------------------------------------------------------------
# the common least-squares engine
# ---------------------------------------------------------------------------------------------
def _params_at(initial: ActuatorParams, free: tuple, u: np.ndarray) -> ActuatorParams:
    u = np.clip(u, -_LOG_CLIP, _LOG_CLIP)
    return initial.replace(**{k: getattr(initial, k) * math.exp(float(ui))
                              for k, ui in zip(free, u, strict=True)})


def _safe(res: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(res), res, _BAD_RESIDUAL)


def _jacobian(fun, u: np.ndarray) -> np.ndarray:
    cols = []
    for i in range(u.size):
        e = np.zeros_like(u)
        e[i] = _FD_STEP
        cols.append((fun(u + e) - fun(u - e)) / (2.0 * _FD_STEP))
    return np.column_stack(cols)


def _format_product(exps: dict) -> str:
    def term(k, e):
        return k if abs(e) == 1 else f"{k}^{abs(e)}"

    num = [term(k, e) for k, e in exps.items() if e > 0]
    den = [term(k, e) for k, e in exps.items() if e < 0]
    s = "*".join(num) if num else "1"
    if den:
        s += "/" + ("/".join(den))
    return s


def _format_scaling(direction: dict) -> str:
    """``{"R": 1, "C": -1, "Cm": 1}`` -> ``(R, C, Cm) -> (k R, C/k, k Cm)``."""
    keys = [k for k, e in direction.items() if e != 0]
    out = []
    for k in keys:
        e = direction[k]
        if isinstance(e, float) and not float(e).is_integer():
            out.append(f"k^{e:.3g} {k}")
        elif e == 1:
            out.append(f"k {k}")
        elif e == -1:
            out.append(f"{k}/k")
        elif e > 0:
            out.append(f"k^{int(e)} {k}")
        else:
            out.append(f"{k}/k^{int(-e)}")
    return f"({', '.join(keys)}) -> ({', '.join(out)})"


def _integer_vectors(n: int, max_exp: int = 2):
    """Integer exponent vectors, first nonzero entry > 0, simplest first."""
    cands = []
    for w in itertools.product(range(-max_exp, max_exp + 1), repeat=n):
        nz = [x for x in w if x != 0]
        if not nz or nz[0] < 0 or math.gcd(*[abs(x) for x in nz]) != 1:
            continue
        cands.append(w)
    cands.sort(key=lambda w: (sum(x != 0 for x in w), max(abs(x) for x in w),
                              sum(x < 0 for x in w)))
    return np.array(cands, dtype=float).reshape(-1, n)


def _greedy_basis(cands: np.ndarray, accept: np.ndarray, count: int) -> list:
    chosen: list = []
    for w, ok in zip(cands, accept, strict=True):
        if len(chosen) == count:
            break
        if not ok:
            continue
        trial = np.array(chosen + [w])
        if np.linalg.matrix_rank(trial) == len(chosen) + 1:
            chosen.append(w)
    return chosen


def _identifiability(free: tuple, J: np.ndarray, cov: np.ndarray, values: dict,
                     rank_rtol: float, hint) -> Identifiability:
    n = len(free)
    _, sv, Vt = np.linalg.svd(J)  # J is m x n with m > n: Vt is n x n
    rel_sv = sv / sv[0] if sv[0] > 0 else np.zeros_like(sv)
    rank = int(np.sum(rel_sv > rank_rtol))
    null = Vt[rank:].T  # n x (n - rank), orthonormal
    row = Vt[:rank].T
    alone = [i for i in range(n) if np.linalg.norm(null[i]) < _ORTHO_TOL]
    involved = [i for i in range(n) if i not in alone]

    def combination(w_full: np.ndarray) -> Combination:
        exps = {free[i]: int(round(w_full[i])) for i in range(n) if round(w_full[i]) != 0}
        log_val = sum(e * math.log(values[k]) for k, e in exps.items())
        rel = math.sqrt(max(float(w_full @ cov @ w_full), 0.0))
        val = math.exp(log_val)
        return Combination(_format_product(exps), exps, val, val * rel)

    determined = []
    for i in alone:
        w = np.zeros(n)
        w[i] = 1.0
        determined.append(combination(w))
    null_dirs = []
    if involved:
        m = len(involved)
        cands = _integer_vectors(m)
        full = np.zeros((len(cands), n))
        full[:, involved] = cands
        unit = full / np.linalg.norm(full, axis=1, keepdims=True)
        # products the data determine: orthogonal to every undetermined direction
        in_row = np.linalg.norm(unit @ null, axis=1) < _ORTHO_TOL
        for w in _greedy_basis(full, in_row, m - (n - rank)):
            determined.append(combination(w))
        # undetermined directions, as simple integer scalings when they are
        in_null = (np.linalg.norm(unit @ row, axis=1) < _ORTHO_TOL if rank
                   else np.ones(len(cands), bool))
        nice = _greedy_basis(full, in_null, n - rank)
        if len(nice) == n - rank:
            null_dirs = [{free[i]: int(w[i]) for i in range(n) if w[i] != 0} for w in nice]
        else:
            for v in null.T:
                v = v / v[np.argmax(np.abs(v))]
                null_dirs.append({free[i]: float(v[i]) for i in range(n)
                                  if abs(v[i]) > _ORTHO_TOL})
    undetermined = tuple(free[i] for i in involved)
    rel_err = {k: math.sqrt(cov[i, i]) if i in alone else math.inf for i, k in enumerate(free)}
    poor = tuple(k for k in free if k not in undetermined and rel_err[k] > 0.5)

    if rank == n:
        note = (f"All {n} free parameters ({', '.join(free)}) are determined by the data "
                f"(Jacobian rank {rank} of {n}; smallest relative singular value "
                f"{rel_sv[-1]:.2g}).")
    else:
        dets = ", ".join(c.name for c in determined) or "nothing"
        scal = "; ".join(_format_scaling(d) for d in null_dirs)
        which = (f"{', '.join(undetermined)} separately" if len(undetermined) > 1
                 else undetermined[0])
        note = (f"Jacobian rank {rank} of {n}: the data determine {dets}, but not "
                f"{which}: {scal} for any k > 0 leaves the model "
                f"unchanged.")
        remedies = dict.fromkeys(hint(d) for d in null_dirs)  # unique, in order
        note += " " + " ".join(remedies)
        note += " Or pass singular='fix' to hold the undetermined direction at `initial`."
    if poor:
        note += (f" Poorly determined (relative standard error > 50%): {', '.join(poor)}.")
    return Identifiability(free=free, rank=rank, singular_values=rel_sv,
                           determined=tuple(determined), null_directions=tuple(null_dirs),
                           undetermined=undetermined, poorly_determined=poor, note=note)


def _hint(direction: dict, have_displacement: bool, have_admittance: bool) -> str:
    """A remedy for one undetermined direction, in words."""
    keys = set(direction)
    if keys == {"Cm"} and not have_displacement:
        return "Cm does not enter the admittance: add displacement data."
    if keys & {"h", "delta"}:
        return ("g(s) depends on h, delta and D only through h/delta and h^2/D: hold h or delta "
                "at `initial`.")
    if "Cm" in keys and not have_admittance:
        return ("The displacement alone cannot separate Cm, R and C: hold one of them at "
                "`initial`, or add admittance data (fit_frequency_response(admittance=...)).")
    return "Hold one of them at `initial` (leave it out of `fit`)."


def _run(kind: str, residual, initial: ActuatorParams, free: tuple, singular: str,
         rank_rtol: float, absolute_sigma: bool, max_nfev, hint, data: dict,
         n_weighted: int) -> FitResult:
    # n_weighted: residuals with nonzero weight. Zero-weight residuals are identically zero and
    # carry no information, so they count neither as data nor in the degrees of freedom.
    n = len(free)

    def fun(u):
        return _safe(residual(_params_at(initial, free, u)))

    u0 = np.zeros(n)
    r0 = residual(initial)
    if not np.all(np.isfinite(r0)):
        raise ValueError(f"the model is not finite at `initial` for these data "
                         f"({int(np.sum(~np.isfinite(r0)))} non-finite residuals)")
    # structural identifiability before any fitting: exact invariances hold at every point
    J0 = _jacobian(fun, u0)
    ident0 = _identifiability(free, J0, np.zeros((n, n)), initial.as_dict(), rank_rtol,
                              hint)
    if ident0.rank < n and singular == "raise":
        raise ValueError(f"the data cannot determine all of fit={free}: {ident0.note}")
    _, _, Vt0 = np.linalg.svd(J0)
    P = Vt0[:ident0.rank].T if ident0.rank < n else np.eye(n)

    if P.shape[1] > 0:
        sol = so.least_squares(lambda c: fun(P @ c), np.zeros(P.shape[1]),
                               jac=lambda c: _jacobian(fun, P @ c) @ P, method="lm",
                               xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=max_nfev)
        u = P @ sol.x
        success, message, nfev = bool(sol.success), str(sol.message), int(sol.nfev)
    else:
        u, success, message, nfev = u0, True, "nothing to fit", 0
    params = _params_at(initial, free, u)
    res = fun(u)
    J = _jacobian(fun, u)

    # covariance of log p: s^2 (J^T J)^+ on the determined subspace
    _, sv, Vt = np.linalg.svd(J, full_matrices=False)
    rank = int(np.sum(sv > rank_rtol * sv[0])) if sv.size and sv[0] > 0 else 0
    dof = n_weighted - rank
    s2 = 1.0 if absolute_sigma else float(res @ res) / dof
    Vr = Vt[:rank].T
    cov = s2 * (Vr / sv[:rank] ** 2) @ Vr.T
    values = params.as_dict()
    ident = _identifiability(free, J, cov, values, rank_rtol, hint)
    rel = {}
    for i, k in enumerate(free):
        rel[k] = math.inf if k in ident.undetermined else math.sqrt(cov[i, i])
    stderr = {k: values[k] * rel[k] for k in free}
    return FitResult(params=params, initial=initial, free=free, stderr=stderr, rel_stderr=rel,
                     covariance=cov, residuals=res, residual_std=math.sqrt(float(res @ res) / dof),
                     identifiable=ident, success=success, message=message, nfev=nfev, kind=kind,
                     data=data)


def _common_options(initial, fit, singular, rank_rtol, absolute_sigma, max_nfev):
    initial = ActuatorParams.paper() if initial is None else check_params(initial, "initial")
    free = _check_fit(fit)
    check_choice(singular, "singular", ("raise", "fix"))
    rank_rtol = check_float(rank_rtol, "rank_rtol", "1", positive=True)
    if not isinstance(absolute_sigma, bool):
        raise TypeError(f"absolute_sigma must be a bool, got {type(absolute_sigma).__name__}")
    if max_nfev is not None:
        max_nfev = check_int(max_nfev, "max_nfev", 1)
    return initial, free, rank_rtol, max_nfev


# ---------------------------------------------------------------------------------------------
# frequency domain
# ---------------------------------------------------------------------------------------------
def fit_frequency_response(omega, displacement=None, admittance=None, initial=None,
                           fit=DEFAULT_FIT, weights=None, *, absolute_sigma: bool = False,
                           singular: str = "raise", rank_rtol: float = 1e-7,
                           max_nfev: int | None = None) -> FitResult:
    """Fit actuator parameters to a measured frequency response.

    Minimises ``sum |w * log(model / data)|^2`` over both data sets given (real part: log-magnitude
    error [neper]; imaginary part: phase error [rad], principal value) with
    :func:`scipy.optimize.least_squares` (Levenberg-Marquardt) in the log-parameters
    ``log(p / initial)``.

    Parameters
    ----------
    omega : array_like, shape (n,)
        Frequencies [rad/s], finite, > 0 and strictly increasing.
    displacement : array_like of complex, shape (n,), optional
        Measured tip displacement per volt ``y/V`` [m/V] on ``omega`` (as
        :func:`polyctl.displacement_response`).
    admittance : array_like of complex, shape (n,), optional
        Measured current per volt ``I/V`` [S] on ``omega``, the current whose charge drives the
        displacement (as :func:`polyctl.admittance_response`, ``s Q/V``; with two double layers
        in series the terminal admittance is half of it, so double a terminal measurement).
        At least one of ``displacement`` and ``admittance`` must be given.
    initial : ActuatorParams, optional
        Starting point; the fields not in ``fit`` are held at its values. Default
        :meth:`ActuatorParams.paper`.
    fit : sequence of str
        Fields to fit, any subset of ``("D", "h", "R", "delta", "C", "Cm")``.
    weights : float, array_like or dict, optional
        Multiplies the residuals [1/neper = 1/rad]: the inverse standard deviation of the noise of
        ``log(data)`` (0.01 for 1% noise). A scalar or an array of shape (n,) applies to every
        data set; a dict ``{"displacement": ..., "admittance": ...}`` sets each. Default 1.
        Zero weights drop points: they count neither in the degrees of freedom (residual
        variance, standard errors) nor towards the minimum number of residuals.
    absolute_sigma : bool
        If True the weights are taken as exact inverse standard deviations and the covariance is
        ``(J^T J)^+``; if False (default) it is scaled by the residual variance.
    singular : {"raise", "fix"}
        What to do when the data cannot determine all of ``fit`` (checked from the Jacobian at
        ``initial`` before fitting): ``"raise"`` a ``ValueError`` naming the combination, or
        ``"fix"``: fit the determined directions only and hold the others at ``initial``.
    rank_rtol : float
        Singular values of the Jacobian below ``rank_rtol`` times the largest count as zero [1].
    max_nfev : int, optional
        Limit on residual evaluations of the optimiser.

    Returns
    -------
    FitResult
        ``.params``, ``.stderr`` [field units], ``.identifiable``, ``.plot()``, ``.design()``.

    Raises
    ------
    TypeError
        Neither data set given, real-valued data, a wrong type of ``initial``.
    ValueError
        Bad ``omega`` (non-finite, <= 0, not increasing), data of another shape than ``omega``,
        non-finite or zero data, fewer than ``2 * n_free + 4`` real residuals of nonzero weight,
        unknown names in ``fit``, or (``singular="raise"``) a combination the data cannot determine.

    Notes
    -----
    From the displacement alone, ``(Cm, R, C) -> (k Cm, k R, C/k)`` leaves ``y/V`` unchanged, so
    ``fit=("D", "R", "C", "Cm")`` needs the admittance too (or one of the three held fixed). See
    the module docstring.

    Examples
    --------
    >>> import numpy as np, polyctl as pc, polyctl.identify
    >>> w = np.logspace(-2, 2, 40)
    >>> true = pc.ActuatorParams.paper().scaled(D=1.3, R=0.8, C=1.2, Cm=0.9)
    >>> res = polyctl.identify.fit_frequency_response(
    ...     w, displacement=pc.displacement_response(true, 1j * w),
    ...     admittance=pc.admittance_response(true, 1j * w))
    >>> round(res.params.D / true.D, 6)
    1.0
    """
    initial, free, rank_rtol, max_nfev = _common_options(initial, fit, singular, rank_rtol,
                                                         absolute_sigma, max_nfev)
    w = check_omega(omega, "omega")
    if displacement is None and admittance is None:
        raise TypeError("fit_frequency_response needs displacement (y/V [m/V]) or admittance "
                        "(I/V [S]) or both; got neither")
    sets = {}
    if displacement is not None:
        sets["displacement"] = (_check_complex_data(displacement, "displacement", "m/V",
                                                    w.shape), displacement_response)
    if admittance is not None:
        sets["admittance"] = (_check_complex_data(admittance, "admittance", "S", w.shape),
                              admittance_response)
    if isinstance(weights, dict):
        unknown = set(weights) - set(sets)
        if unknown:
            raise ValueError(f"weights has keys {sorted(unknown)} for data not given; given: "
                             f"{list(sets)}")
        wts = {k: _check_weight(weights.get(k, 1.0), f"weights[{k!r}]", "1/neper", w.shape)
               for k in sets}
    else:
        wts = {k: _check_weight(1.0 if weights is None else weights, "weights", "1/neper",
                                w.shape) for k in sets}
    # Re and Im of each frequency with nonzero weight, per data set
    n_weighted = sum(2 * int(np.count_nonzero(wk)) for wk in wts.values())
    n_zero = 2 * w.size * len(sets) - n_weighted
    _check_count(n_weighted, len(free), f"{w.size} frequencies x {len(sets)} data set(s)"
                 + (f" ({n_zero} residuals at weight 0)" if n_zero else ""))

    s = 1j * w

    def residual(p):
        parts = []
        for k, (meas, func) in sets.items():
            e = np.log(func(p, s) / meas)
            parts += [wts[k] * e.real, wts[k] * e.imag]
        return np.concatenate(parts)

    def hint(direction):
        return _hint(direction, "displacement" in sets, "admittance" in sets)

    data = {"omega": w, "displacement": sets.get("displacement", (None,))[0],
            "admittance": sets.get("admittance", (None,))[0], "weights": wts}
    return _run("frequency", residual, initial, free, singular, rank_rtol, absolute_sigma,
                max_nfev, hint, data, n_weighted)


# ---------------------------------------------------------------------------------------------
# time domain
# ---------------------------------------------------------------------------------------------
def zoh_response(p: ActuatorParams, t, V, n_modes: int = 40) -> np.ndarray:
    """Displacement [m] of the modal plant, at rest at ``t[0]``, driven by ``V`` under a zero-order
    hold: ``V[k]`` is applied on ``[t[k], t[k+1])``.

    Exact for that input (no integration error) on any grid: the modal plant
    (:func:`polyctl.plant.modal_matrices`, with the remainder) is symmetrisable by a diagonal
    scaling, so it is diagonalised with an orthogonal eigenbasis and each interval is propagated by
    ``exp(lambda dt)``. On a uniform grid the output is the convolution of ``V`` with the sampled
    impulse response (:func:`scipy.signal.convolve`); otherwise the intervals are stepped one by
    one.

    Parameters
    ----------
    p : ActuatorParams
    t : array_like, shape (n,)
        Sample times [s], finite, >= 0, strictly increasing.
    V : array_like, shape (n,)
        Applied voltage [V] at ``t``.
    n_modes : int
        Diffusion modes of the plant.

    Returns
    -------
    ndarray, shape (n,)
        Tip displacement [m] at ``t``; ``y[0] = 0``.
    """
    check_params(p, "p")
    tt = check_time_grid(t, "t")
    u = _check_real_series(V, "V", "V", tt.shape)
    n = check_int(n_modes, "n_modes", 1)
    return _zoh(p, tt, u, n)


def _zoh(p: ActuatorParams, t: np.ndarray, u: np.ndarray, n_modes: int) -> np.ndarray:
    m = modal_matrices(p, n_modes)
    A, b, c = m.A, m.B[:, 0], m.Cy[0]
    # S^-1 A S is symmetric for s_j^2 = A[j, 0] / A[0, j] (A[j, 0] = k, A[0, j] = p_j / (1 + r))
    scale = np.ones(A.shape[0])
    scale[1:] = np.sqrt(A[1:, 0] / A[0, 1:])
    As = A * scale[None, :] / scale[:, None]
    lam, Q = np.linalg.eigh(0.5 * (As + As.T))
    bz = Q.T @ (b / scale)
    cz = (c * scale) @ Q
    dt = np.diff(t)
    y = np.zeros(t.size)
    if np.ptp(dt) <= 1e-9 * dt.mean():
        # uniform: y[k] = sum_{i<k} h[k-i] u[i], impulse response h[j] = sum cz g a^(j-1), j >= 1
        step = float(dt.mean())
        g = cz * bz * np.expm1(lam * step) / lam
        hk = np.zeros(t.size)
        for lo in range(0, t.size - 1, _CHUNK):  # blocks bound the memory to _CHUNK x modes
            k = np.arange(lo, min(lo + _CHUNK, t.size - 1))
            hk[1 + k] = np.exp(np.outer(step * k, lam)) @ g
        y = ss.convolve(u, hk)[: t.size]
    else:
        z = np.zeros(lam.size)
        for lo in range(0, dt.size, _CHUNK):
            d = dt[lo:lo + _CHUNK]
            ea = np.exp(np.outer(d, lam))
            ga = np.expm1(np.outer(d, lam)) / lam * bz
            for i in range(d.size):
                z = ea[i] * z + ga[i] * u[lo + i]
                y[lo + i + 1] = cz @ z
    return y


def fit_step_response(t, V, y, initial=None, fit=("D", "C", "Cm"), n_modes=None, weights=None,
                      *, absolute_sigma: bool = False, singular: str = "raise",
                      rank_rtol: float = 1e-7, max_nfev: int | None = None) -> FitResult:
    """Fit actuator parameters to a measured time response (a voltage step or any other input).

    The model is the modal plant at rest at ``t[0]``, driven by ``V`` under a zero-order hold
    (:func:`zoh_response`, exact on uniform and non-uniform grids). Minimises
    ``sum (w (y_model - y))^2`` in the log-parameters.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times [s], finite, >= 0, strictly increasing (uniform or not).
    V : array_like, shape (n,)
        Applied voltage [V]; ``V[k]`` is held on ``[t[k], t[k+1])``.
    y : array_like, shape (n,)
        Measured tip displacement [m].
    initial : ActuatorParams, optional
        Starting point and values of the fixed fields. Default :meth:`ActuatorParams.paper`.
    fit : sequence of str
        Fields to fit. The default ``("D", "C", "Cm")`` holds ``R`` (and ``h``, ``delta``):
        the displacement alone cannot separate ``Cm``, ``R`` and ``C`` (see the module
        docstring), and ``R`` is the one most easily measured on its own (the high-frequency
        resistance).
    n_modes : int, optional
        Diffusion modes of the plant. Default: the fewest whose frequency response is within 0.1%
        of the exact model at ``initial`` from ``2 pi / (t[-1] - t[0])`` to the Nyquist frequency
        of the finest sampling interval, between 4 and 200.
    weights : float or array_like of shape (n,), optional
        Multiplies the residuals [1/m]: the inverse noise standard deviation of ``y``. Default
        ``1 / max|y|`` (residuals relative to the peak displacement).
    absolute_sigma, singular, rank_rtol, max_nfev
        As in :func:`fit_frequency_response`.

    Returns
    -------
    FitResult

    Raises
    ------
    TypeError, ValueError
        As :func:`fit_frequency_response`, for ``t`` (not increasing, non-finite, < 0), ``V`` and
        ``y`` (other shape than ``t``, non-finite, complex, identically zero), too few samples
        (fewer than ``2 * n_free + 4`` of nonzero weight).
    """
    initial, free, rank_rtol, max_nfev = _common_options(initial, fit, singular, rank_rtol,
                                                         absolute_sigma, max_nfev)
    tt = check_time_grid(t, "t")
    u = _check_real_series(V, "V", "V", tt.shape)
    yy = _check_real_series(y, "y", "m", tt.shape)
    if not np.any(u != 0):
        raise ValueError("V is identically zero [V]: no excitation to fit")
    if not np.any(yy != 0):
        raise ValueError("y is identically zero [m]: nothing to fit")
    if weights is None:
        wts = np.full(tt.shape, 1.0 / float(np.max(np.abs(yy))))
    else:
        wts = _check_weight(weights, "weights", "1/m", tt.shape)
    n_weighted = int(np.count_nonzero(wts))
    n_zero = tt.size - n_weighted
    _check_count(n_weighted, len(free), f"{tt.size} samples"
                 + (f" ({n_zero} at weight 0)" if n_zero else ""))
    if n_modes is None:
        band = (2 * np.pi / (tt[-1] - tt[0]), np.pi / float(np.min(np.diff(tt))))
        try:
            n = mode_count_for_accuracy(initial, 1e-3, omega=band, max_modes=200)
        except ValueError:
            n = 200
        n = max(4, n)
    else:
        n = check_int(n_modes, "n_modes", 1)

    def residual(p):
        return wts * (_zoh(p, tt, u, n) - yy)

    def hint(direction):
        return _hint(direction, True, False)

    data = {"t": tt, "V": u, "y": yy, "n_modes": n, "weights": wts}
    return _run("step", residual, initial, free, singular, rank_rtol, absolute_sigma, max_nfev,
                hint, data, n_weighted)

"""The least-squares driver both fits share: log-parameters, Jacobian, covariance.

Parameters are optimised as ``u = log(p / p_initial)`` (always positive, dimensionless, well
scaled) by :func:`scipy.optimize.least_squares` (Levenberg-Marquardt) with a central-difference
Jacobian. The identifiability is checked from the Jacobian at ``initial`` before any fitting;
standard errors come from the Jacobian at the solution and the residual variance,
``cov(log p) = s^2 (J^T J)^+``, and ``stderr = p * sqrt(diag)`` (first order).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.optimize as so

from ..model.params import ActuatorParams
from .identifiability import identifiability
from .result import FitResult

__all__ = ["run", "jacobian", "params_at"]

# Central-difference step in log-parameter space: truncation ~ step^2 / 6 ~ 2e-11 and rounding
# ~ 1e-16 / step ~ 1e-11 relative, so an exact invariance shows as a singular value ~ 1e-10 of the
# largest, far below the default rank_rtol = 1e-7.
_FD_STEP = 1e-5
# Log-factors are clipped here during the search, so a wild trial step cannot overflow.
_LOG_CLIP = 40.0
# Stand-in for a non-finite residual during the search: huge, so the optimiser backs off.
_BAD_RESIDUAL = 1e100
# Stopping tolerances of the optimiser (relative, on u, the cost and the gradient).
_TOL = 1e-12


def params_at(initial: ActuatorParams, free: tuple, u: np.ndarray) -> ActuatorParams:
    """``initial`` with each field of ``free`` multiplied by ``exp(u_i)`` (``u`` clipped)."""
    u = np.clip(u, -_LOG_CLIP, _LOG_CLIP)
    return initial.replace(**{k: getattr(initial, k) * math.exp(float(ui))
                              for k, ui in zip(free, u, strict=True)})


def jacobian(fun, u: np.ndarray) -> np.ndarray:
    """Central-difference Jacobian of ``fun`` at ``u``, step :data:`_FD_STEP`."""
    cols = []
    for i in range(u.size):
        e = np.zeros_like(u)
        e[i] = _FD_STEP
        cols.append((fun(u + e) - fun(u - e)) / (2.0 * _FD_STEP))
    return np.column_stack(cols)


def _safe(res: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(res), res, _BAD_RESIDUAL)


def run(kind: str, residual, initial: ActuatorParams, free: tuple, singular: str,
        rank_rtol: float, absolute_sigma: bool, max_nfev, hint, data: dict,
        n_weighted: int) -> FitResult:
    """Fit ``free`` so as to minimise ``sum(residual(p)**2)``, starting at ``initial``.

    Parameters
    ----------
    kind : {"frequency", "step"}
        Stored in the result.
    residual : callable
        ``ActuatorParams -> ndarray``: the weighted residuals (zero where the weight is zero).
    initial : ActuatorParams
        Starting point and values of the fields not in ``free``.
    free : tuple of str
        Fields to fit.
    singular : {"raise", "fix"}
        What to do with directions the data cannot determine (see
        :func:`polyctl.identify.fit_frequency_response`).
    rank_rtol : float
        Relative singular value below which a direction counts as undetermined [1].
    absolute_sigma : bool
        Take the weights as exact inverse standard deviations (no scaling by the residual
        variance).
    max_nfev : int or None
        Limit on residual evaluations.
    hint : callable
        ``direction -> str``, the remedy for an undetermined direction.
    data : dict
        The validated data, stored in the result.
    n_weighted : int
        Residuals with nonzero weight. Zero-weight residuals are identically zero and carry no
        information, so they count neither as data nor in the degrees of freedom.

    Returns
    -------
    FitResult
    """
    n = len(free)

    def fun(u):
        return _safe(residual(params_at(initial, free, u)))

    u0 = np.zeros(n)
    r0 = residual(initial)
    if not np.all(np.isfinite(r0)):
        raise ValueError(f"the model is not finite at `initial` for these data "
                         f"({int(np.sum(~np.isfinite(r0)))} non-finite residuals)")
    # structural identifiability before any fitting: exact invariances hold at every point
    J0 = jacobian(fun, u0)
    ident0 = identifiability(free, J0, np.zeros((n, n)), initial.as_dict(), rank_rtol, hint)
    if ident0.rank < n and singular == "raise":
        raise ValueError(f"the data cannot determine all of fit={free}: {ident0.note}")
    _, _, Vt0 = np.linalg.svd(J0)
    P = Vt0[:ident0.rank].T if ident0.rank < n else np.eye(n)

    if P.shape[1] > 0:
        sol = so.least_squares(lambda c: fun(P @ c), np.zeros(P.shape[1]),
                               jac=lambda c: jacobian(fun, P @ c) @ P, method="lm",
                               xtol=_TOL, ftol=_TOL, gtol=_TOL, max_nfev=max_nfev)
        u = P @ sol.x
        success, message, nfev = bool(sol.success), str(sol.message), int(sol.nfev)
    else:
        u, success, message, nfev = u0, True, "nothing to fit", 0
    params = params_at(initial, free, u)
    res = fun(u)
    J = jacobian(fun, u)

    # covariance of log p: s^2 (J^T J)^+ on the determined subspace
    _, sv, Vt = np.linalg.svd(J, full_matrices=False)
    rank = int(np.sum(sv > rank_rtol * sv[0])) if sv.size and sv[0] > 0 else 0
    dof = n_weighted - rank
    s2 = 1.0 if absolute_sigma else float(res @ res) / dof
    Vr = Vt[:rank].T
    cov = s2 * (Vr / sv[:rank] ** 2) @ Vr.T
    values = params.as_dict()
    ident = identifiability(free, J, cov, values, rank_rtol, hint)
    rel = {}
    for i, k in enumerate(free):
        rel[k] = math.inf if k in ident.undetermined else math.sqrt(cov[i, i])
    stderr = {k: values[k] * rel[k] for k in free}
    return FitResult(params=params, initial=initial, free=free, stderr=stderr, rel_stderr=rel,
                     covariance=cov, residuals=res, residual_std=math.sqrt(float(res @ res) / dof),
                     identifiable=ident, success=success, message=message, nfev=nfev, kind=kind,
                     data=data)

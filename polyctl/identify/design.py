"""Self-tuning regulator settings from a fit: the fit's uncertainty as the margin of the bounds.

The projection bounds follow the one rule of :func:`polyctl.regulator.settings.projection_bounds`:
each reduced coefficient ``[a1, a2, b1, b2]`` ranges over the corners of a box in which D, R, C and
Cm each lie between ``span[0]`` and ``span[1]`` times their value, widened by ``widen``. A fit
knows the plant's parameters only to within its standard errors, so the box is taken about the
fitted values and stretched by ``k_sigma`` of them: with ``sigma`` the largest relative standard
error of the fit (the standard error of a log-parameter),

    span_used = (span[0] exp(-k_sigma sigma), span[1] exp(k_sigma sigma)),

which holds every drift of ``span`` about any true value within ``k_sigma`` standard errors of the
fit. The box does not vary ``h`` or ``delta``; an uncertainty in ``h/delta`` (when they are fitted)
enters only through ``sigma``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._validate import check_choice, check_float, check_pair
from ..model.params import ActuatorParams, check_params
from ..model.reduction import REDUCTION_METHODS, reduced_coefficients_numeric
from ..regulator.settings import STRSettings, projection_bounds

__all__ = ["fit_uncertainty", "design_settings"]

# A reduced coefficient that changes by more than this (relative) when the parameters move by a
# factor 2 along an undetermined direction depends on that direction. Exact invariances leave the
# coefficients equal to rounding (~1e-15); the numerical reductions ("balanced", "fit") to their
# own tolerances, far below this.
_INVARIANCE_RTOL = 1e-6
# exp(50) ~ 5e21: a box stretched further than this is no design.
_MAX_LOG_MARGIN = 50.0


def fit_uncertainty(params: ActuatorParams, identifiable, method: str = "paper") -> float:
    """The largest relative standard error [1] of what the data determine.

    Parameters
    ----------
    params : ActuatorParams
        The fitted parameters.
    identifiable : Identifiability
        Of the fit (:attr:`polyctl.identify.FitResult.identifiable`).
    method : str
        Reduction method of :func:`polyctl.reduced_tf`.

    Returns
    -------
    float
        ``max(c.rel_stderr for c in identifiable.determined)`` [1], 0 if nothing was determined.
        With every free field determined this is the largest of ``FitResult.rel_stderr``.

    Raises
    ------
    ValueError
        If the reduced coefficients at ``params`` change along a direction the data do not
        determine (then the fit does not fix the model a regulator starts from).

    Examples
    --------
    A step fit of D, C and Cm to data with 0.1% noise: each is determined to a fraction of a
    percent.

    >>> p = pc.ActuatorParams.paper()
    >>> t = np.arange(0.0, 10.0, 0.05)
    >>> V = np.where(t >= 0.5, 0.5, 0.0)
    >>> y = pc.model.plant.zoh_response(p.scaled(D=0.7), t, V, 20)
    >>> y = y + 1e-3 * np.max(np.abs(y)) * np.random.default_rng(0).standard_normal(t.size)
    >>> fit = pc.identify.fit_step_response(t, V, y, n_modes=20)
    >>> sigma = fit_uncertainty(fit.params, fit.identifiable)
    >>> bool(0 < sigma < 0.01), sigma == max(fit.rel_stderr.values())
    (True, True)
    """
    check_params(params, "params")
    check_choice(method, "method", REDUCTION_METHODS)
    base = reduced_coefficients_numeric(params, method)
    for direction in identifiable.null_directions:
        moved = reduced_coefficients_numeric(
            params.scaled(**{k: 2.0 ** float(e) for k, e in direction.items()}), method)
        change = float(np.max(np.abs(moved / base - 1.0)))
        if change > _INVARIANCE_RTOL:
            raise ValueError(f"the reduced model ({method!r}) depends on {sorted(direction)} "
                             f"along a direction the data do not determine (a relative change "
                             f"of {change:.2g} in [a1, a2, b1, b2] for a factor 2 along "
                             f"{direction}); fit with more data or hold one of them")
    rel = [c.rel_stderr for c in identifiable.determined]
    return max(rel) if rel else 0.0


def design_settings(params: ActuatorParams, sigma: float, *, method: str = "paper",
                    span: tuple[float, float] = (0.4, 2.0), widen: float = 2.0,
                    k_sigma: float = 3.0, **changes: Any) -> STRSettings:
    """Regulator settings about fitted parameters known to a relative standard error ``sigma``.

    Parameters
    ----------
    params : ActuatorParams
        The fitted parameters.
    sigma : float
        Relative standard error [1] of the fitted parameters (>= 0), e.g. from
        :func:`fit_uncertainty`.
    method : str
        Reduction method of :func:`polyctl.reduced_tf` for ``theta0`` and the bounds.
    span : (float, float)
        Drift of D, R, C and Cm in operation, as factors [1] of the true value,
        ``0 < span[0] < span[1]``.
    widen : float
        Factor [1], >= 1, on the coefficients' extremes over the box.
    k_sigma : float
        Standard errors [1], >= 0, by which the box is stretched each way (module docstring).
    **changes
        Other fields of :class:`polyctl.STRSettings`.

    Returns
    -------
    STRSettings
        ``theta0`` the reduction of ``params``; ``lower, upper`` from
        :func:`~polyctl.regulator.settings.projection_bounds` on the stretched box (and enclosing
        ``theta0``); the other fields as :meth:`polyctl.STRSettings.default` sets them for
        ``params`` (``y_scale``: the displacement at 0.3 V DC), then ``changes``.

    Examples
    --------
    The bounds of parameters known to 5% enclose those of exactly known ones:

    >>> p = pc.ActuatorParams.paper()
    >>> s, exact = design_settings(p, 0.05, v_limit=1.0), design_settings(p, 0.0)
    >>> bool(np.all(s.lower <= exact.lower) and np.all(s.upper >= exact.upper)), s.v_limit
    (True, 1.0)
    >>> bool(np.allclose(s.theta0, pc.STRSettings.default(p).theta0))
    True
    """
    check_params(params, "params")
    sigma = check_float(sigma, "sigma", "1", nonnegative=True)
    k_sigma = check_float(k_sigma, "k_sigma", "1", nonnegative=True)
    lo, hi = check_pair(span, "span", "1", "factors")
    log_margin = k_sigma * sigma
    if log_margin > _MAX_LOG_MARGIN:
        raise ValueError(f"k_sigma * sigma = {log_margin:.3g} [1] stretches the parameter box by "
                         f"exp({log_margin:.3g}): the fit is too uncertain to design from")
    margin = math.exp(log_margin)
    base = STRSettings.default(params, method)
    lower, upper = projection_bounds(params, method, (lo / margin, hi * margin), widen)
    bounds = {"lower": np.minimum(lower, base.theta0), "upper": np.maximum(upper, base.theta0)}
    return base.replace(**{**bounds, **changes})

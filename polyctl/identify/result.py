"""Result types of the identification: :class:`FitResult`, :class:`Identifiability`,
:class:`Combination`.

The objects are thin: :meth:`FitResult.plot` is :func:`polyctl.identify.plot.fit_plot` and
:meth:`FitResult.design` is :func:`polyctl.identify.design.design_settings`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import control as ct
import numpy as np
from matplotlib.axes import Axes

from ..model.params import UNITS, ActuatorParams
from ..regulator.settings import STRSettings
from .design import design_settings, fit_uncertainty
from .plot import fit_plot

__all__ = ["Combination", "Identifiability", "FitResult"]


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

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> w = np.logspace(-2, 2, 20)
    >>> fit = pc.identify.fit_frequency_response(w, displacement=pc.displacement_response(p, 1j * w),
    ...                                          fit=["D"], initial=p.scaled(D=1.5))
    >>> c = fit.identifiable.determined[0]
    >>> c.name, c.exponents
    ('D', {'D': 1})
    """

    name: str
    exponents: dict
    value: float
    stderr: float

    @property
    def rel_stderr(self) -> float:
        """Relative standard error of :attr:`value` [1]: the standard error of its logarithm."""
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
        Its singular values divided by the largest, descending [1].
    determined : tuple of Combination
        ``rank`` independent products of parameters that the data fix, with values and errors:
        every individually determined field, then products of the others.
    null_directions : tuple of dict
        One dict per undetermined direction, field -> exponent ``e_i``: scaling every ``p_i`` by
        ``k ** e_i`` leaves the model's response unchanged (to first order; exactly for the
        structural invariances described in :mod:`polyctl.identify`).
    undetermined : tuple of str
        Free fields that are not determined individually.
    poorly_determined : tuple of str
        Free fields with a relative standard error above 50%.
    note : str
        The account in words.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> w = np.logspace(-2, 2, 20)
    >>> fit = pc.identify.fit_frequency_response(w, displacement=pc.displacement_response(p, 1j * w),
    ...                                          fit=["D"], initial=p.scaled(D=1.5))
    >>> fit.identifiable.complete, fit.identifiable.rank
    (True, 1)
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


@dataclass(frozen=True, eq=False)
class FitResult:
    """Outcome of :func:`~polyctl.identify.fit_frequency_response` or
    :func:`~polyctl.identify.fit_step_response`.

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
        The same divided by the value [1] (the standard error of ``log p``).
    covariance : ndarray, shape (n_free, n_free)
        Covariance of ``log p`` for the free fields, in the order of :attr:`free` (pseudo-inverse
        on the determined subspace) [1].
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
        The optimiser converged and the fit passed every check at the solution
        (:mod:`polyctl.identify.lsq`: explained variation, systematic residuals, noise level with
        ``absolute_sigma``, parameters at the search's limit, identifiability);
        :attr:`problems` and :attr:`message` say why not.
    message : str
    nfev : int
        Number of residual evaluations by the optimiser.
    kind : {"frequency", "step"}
    data : dict
        The validated data (``omega`` [rad/s], ``displacement`` [m/V], ``admittance`` [S]; or
        ``t`` [s], ``V`` [V], ``y`` [m], ``n_modes``), and the ``weights``; used by :meth:`plot`.
    problems : tuple of str
        One sentence per failed check (empty for a good fit).
    goodness : dict
        The checks' numbers (:func:`polyctl.identify.lsq.goodness_of_fit`): ``explained``,
        ``relative_residual``, ``von_neumann``, ``whiteness_z`` and, with ``absolute_sigma``,
        ``chi2_p`` [1].
    at_clip : tuple of str
        Free fields that ran to the search's limit (``exp(+-40)`` times ``initial``).

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> w = np.logspace(-2, 2, 20)
    >>> fit = pc.identify.fit_frequency_response(w, displacement=pc.displacement_response(p, 1j * w),
    ...                                          fit=["D"], initial=p.scaled(D=1.5))
    >>> fit.success, fit.free, round(fit.params.D / p.D, 6)
    (True, ('D',), 1.0)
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
    problems: tuple = ()
    goodness: dict = field(default_factory=dict, repr=False)
    at_clip: tuple = ()

    def summary(self) -> str:
        """A table of the free fields: initial, fitted value, standard error [unit] and relative.

        Returns
        -------
        str
            One line per free field, then the residual and the outcome.

        Examples
        --------
        >>> p = pc.ActuatorParams.paper()
        >>> w = np.logspace(-2, 2, 20)
        >>> fit = pc.identify.fit_frequency_response(w, displacement=pc.displacement_response(p, 1j * w),
        ...                                          fit=["D"], initial=p.scaled(D=1.5))
        >>> print(fit.summary().splitlines()[0])
        param       initial       fitted      stderr      rel  unit
        """
        head = f"{'param':<6}{'initial':>13}{'fitted':>13}{'stderr':>12}{'rel':>9}  unit"
        lines = [head, "-" * len(head)]
        for k in self.free:
            rel = self.rel_stderr[k]
            rel_s = f"{100 * rel:>8.2f}%" if math.isfinite(rel) else f"{'inf':>9}"
            lines.append(f"{k:<6}{getattr(self.initial, k):>13.5g}{getattr(self.params, k):>13.5g}"
                         f"{self.stderr[k]:>12.3g}{rel_s}  {UNITS[k]}")
        lines.append(f"residual std {self.residual_std:.4g} (weighted), {self.nfev} evaluations, "
                     f"{'converged, checks passed' if self.success else 'FAILED: ' + self.message}")
        return "\n".join(lines)

    def plot(self, ax: Axes | np.ndarray | None = None, show_initial: bool = True) -> ct.ControlPlot:
        """Data against the fitted model: :func:`polyctl.identify.plot.fit_plot` of this fit.

        Parameters
        ----------
        ax : matplotlib.axes.Axes or array of them, optional
            Where to draw, as :func:`~polyctl.identify.plot.fit_plot`.
        show_initial : bool, optional
            Also draw the model at :attr:`initial`.

        Returns
        -------
        control.ControlPlot
            The lines, axes and figure.

        Examples
        --------
        >>> p = pc.ActuatorParams.paper()
        >>> w = np.logspace(-2, 2, 20)
        >>> fit = pc.identify.fit_frequency_response(w, displacement=pc.displacement_response(p, 1j * w),
        ...                                          fit=["D"], initial=p.scaled(D=1.5))
        >>> cplt = fit.plot()
        >>> type(cplt).__name__
        'ControlPlot'
        """
        return fit_plot(self, ax=ax, show_initial=show_initial)

    def design(self, method: str = "paper", span: tuple[float, float] = (0.4, 2.0), widen: float = 2.0,
               k_sigma: float = 3.0, **changes) -> STRSettings:
        """Self-tuning regulator settings for the fitted plant.

        ``theta0`` is the reduction of :attr:`params`; the projection bounds are those of
        :func:`polyctl.regulator.settings.projection_bounds` with the parameter box widened by
        ``k_sigma`` standard errors of the fit (:func:`polyctl.identify.design.design_settings`).

        Parameters
        ----------
        method : str
            Reduction method of :func:`polyctl.reduced_tf` (default ``"paper"``, as
            :meth:`polyctl.STRSettings.default`).
        span : (float, float)
            Drift in operation [1]: D, R, C and Cm each between ``span[0]`` and ``span[1]`` times
            the true value, ``0 < span[0] < span[1]``.
        widen : float
            Factor [1], >= 1, by which the coefficients' extremes over the box are widened.
        k_sigma : float
            Standard errors of the fit [1], >= 0, by which the box is widened each way.
        **changes
            Other fields of :class:`polyctl.STRSettings` (``reference_model``, ``beta``, ...).

        Returns
        -------
        STRSettings
            With ``lower <= theta0 <= upper``; ``y_scale`` as :meth:`polyctl.STRSettings.default`.

        Raises
        ------
        ValueError
            A bad option, or a reduced model that depends on a direction the data do not
            determine (see :func:`polyctl.identify.design.fit_uncertainty`).
        TypeError
            An unknown field in ``changes``.

        Examples
        --------
        >>> p = pc.ActuatorParams.paper()
        >>> w = np.logspace(-2, 2, 20)
        >>> fit = pc.identify.fit_frequency_response(w, displacement=pc.displacement_response(p, 1j * w),
        ...                                          fit=["D"], initial=p.scaled(D=1.5))
        >>> st = fit.design()
        >>> bool(np.all(st.lower <= st.theta0) and np.all(st.theta0 <= st.upper))
        True
        """
        sigma = fit_uncertainty(self.params, self.identifiable, method)
        return design_settings(self.params, sigma, method=method, span=span, widen=widen,
                               k_sigma=k_sigma, **changes)

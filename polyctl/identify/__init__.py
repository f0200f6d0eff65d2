"""Identification of the actuator's physical parameters from measured responses.

Three estimators share one result type, :class:`FitResult`:

- :func:`fit_frequency_response`: measured displacement ``y/V`` [m/V] and/or admittance ``I/V`` [S]
  (the current whose charge drives the displacement, as :func:`polyctl.admittance_response`) on a
  frequency grid, as arrays or :class:`control.FrequencyResponseData`, fitted with the exact model
  (eqs. 8 and 14 corrected, see :mod:`polyctl.model.exact`).
- :func:`fit_step_response`: sampled voltage and displacement in time, fitted with the modal plant
  simulated exactly under a zero-order hold (:func:`polyctl.model.plant.zoh_response`).
- :func:`fit_impedance`: an electrochemical impedance spectrum ``Z = V/I`` [ohm] against
  frequency [Hz] (or the admittance, or ``|Z|`` and phase), fitted with the exact admittance;
  it says when the band determines ``C`` and ``delta`` only as ``C/delta``
  (:mod:`.impedance`).

For the actuator as it is in the lab, :func:`fit_bias_curves` fits spectra at several DC biases
(:class:`BiasFit`, whose ``table`` is the curves over bias of a large-signal model) and
:func:`fit_extra_dynamics` fits a bender mode, a sensor pole and a delay on top of the actuator
to a measured ``y/V`` (:class:`DynamicsFit`, whose ``scenario_kwargs()`` are the
``mechanics``, ``sensor`` and ``delay`` of :class:`polyctl.Scenario`).

Any subset of the six fields of :class:`~polyctl.ActuatorParams` is free; the others are held at
``initial``. A fit gives :meth:`FitResult.plot` (a :class:`control.ControlPlot`) and
:meth:`FitResult.design` (:class:`polyctl.STRSettings` for the fitted plant, bounds widened by
the fit's uncertainty).

:func:`fit_hysteresis` fits the Duhem element :class:`polyctl.model.Hysteresis` to a measured
displacement and the hysteresis-free one (:class:`HysteresisFit`; :func:`linear_displacement`
gives the latter from a voltage record and a linear model), :mod:`.hysteresis`.

Modules, in the direction of their imports: :mod:`.checks` (argument checks), :mod:`.plot` and
:mod:`.design` (functions of a fit's data) -> :mod:`.result` (result types) ->
:mod:`.identifiability` -> :mod:`.lsq` (the least-squares driver) -> :mod:`.frequency`,
:mod:`.step` (the two fits) -> :mod:`.impedance` -> :mod:`.dynamics`, :mod:`.hysteresis`.

Identifiability
---------------
Some combinations of parameters leave a response unchanged. The displacement
``y/V = Cm / (s R + 1/(C (1 + g(s))))`` is invariant under ``(Cm, R, C) -> (k Cm, k R, C / k)``:
from ``y`` alone (frequency or time domain) only ``D``, ``Cm C`` and ``R C`` are determined. The
admittance ``I/V = s / (s R + 1/(C (1 + g)))`` does not contain ``Cm`` and fixes ``R`` and ``C``
separately, so the two together determine all four. ``g`` depends on ``h``, ``delta`` and ``D``
only through ``h/delta`` and ``h^2/D``, so those three are never separable. Below
``D/delta^2`` (51 kHz for Table 1) the admittance separates ``C`` from ``delta`` only weakly
(standard errors of thousands of percent over 0.01-100 Hz): a near degeneracy, reported by
:func:`fit_impedance` from the standard errors (:func:`.impedance.practical_identifiability`).

Such degeneracies are found numerically, not from a list (:mod:`.identifiability`). By default
(``singular="raise"``) a ``ValueError`` is raised before any fitting, naming the combination;
``singular="fix"`` fits only the determined directions, holds the undetermined one at ``initial``,
reports it in :attr:`FitResult.identifiable` and gives an infinite standard error to every
parameter it touches. :class:`Identifiability` always lists the products of parameters that the
data determine, with their values and standard errors.
"""

import warnings

from ..model.plant import zoh_response as _zoh_response
from . import (
    checks,
    design,
    dynamics,
    frequency,
    hysteresis,
    identifiability,
    impedance,
    lsq,
    plot,
    result,
    step,
)
from .design import design_settings, fit_uncertainty
from .dynamics import DynamicsFit, fit_extra_dynamics
from .frequency import DEFAULT_FIT, fit_frequency_response
from .hysteresis import HysteresisFit, fit_hysteresis, linear_displacement
from .impedance import BiasFit, fit_bias_curves, fit_impedance
from .plot import fit_plot
from .result import Combination, FitResult, Identifiability
from .step import fit_step_response

__all__ = [
    "fit_frequency_response", "fit_step_response", "DEFAULT_FIT",
    "fit_impedance", "fit_bias_curves", "BiasFit", "fit_extra_dynamics", "DynamicsFit",
    "fit_hysteresis", "HysteresisFit", "linear_displacement",
    "FitResult", "Identifiability", "Combination",
    "fit_plot", "design_settings", "fit_uncertainty",
    "checks", "design", "dynamics", "frequency", "hysteresis", "identifiability", "impedance",
    "lsq", "plot", "result", "step",
]


def __getattr__(name: str):
    """``zoh_response`` moved to :mod:`polyctl.model.plant` (DeprecationWarning); ``STRDesign``
    is gone (``FitResult.design()`` returns :class:`polyctl.STRSettings`)."""
    if name == "zoh_response":
        warnings.warn("polyctl.identify.zoh_response moved to polyctl.model.plant.zoh_response; "
                      "the alias will be removed", DeprecationWarning, stacklevel=2)
        return _zoh_response
    if name == "STRDesign":
        raise AttributeError("polyctl.identify.STRDesign was removed: FitResult.design() returns "
                             "a polyctl.STRSettings (theta0, lower, upper, ...); the model is "
                             "polyctl.reduced_tf(fit.params, method)")
    raise AttributeError(f"module 'polyctl.identify' has no attribute {name!r}")

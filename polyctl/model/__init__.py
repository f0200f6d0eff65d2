"""The actuator model: parameters, the exact infinite-dimensional transfer function, its symbolic
series and reductions, and the modal time-domain plant.

Data flow: :mod:`.params` -> :mod:`.exact` -> :mod:`.symbolic` -> :mod:`.reduction` ->
:mod:`.plant`; :mod:`.analysis` compares the rational models against the exact one;
:mod:`.large_signal` (parameters following the redox level) and :mod:`.hysteresis` (a Duhem
element) describe the actuator beyond the small-signal model.
"""

from . import analysis, exact, hysteresis, large_signal, params, plant, reduction, symbolic
from .analysis import bode_comparison_response, default_models, step_comparison_response
from .exact import (
    admittance_frd,
    admittance_response,
    charge_response,
    diffusion_ratio,
    displacement_response,
    full_model_frd,
)
from .hysteresis import Hysteresis
from .large_signal import LargeSignalActuator
from .params import FIELDS, UNITS, ActuatorParams, Geometry
from .plant import modal_matrices, modal_plant, mode_count_for_accuracy, scheduled_plant
from .reduction import (
    REDUCTION_METHODS,
    balanced_truncation,
    error_report,
    error_table,
    reduced_coefficients_numeric,
    reduced_tf,
    series_tf,
)

__all__ = [
    "analysis", "exact", "params", "plant", "reduction", "symbolic",
    "ActuatorParams", "Geometry", "FIELDS", "UNITS",
    "displacement_response", "admittance_response", "charge_response", "diffusion_ratio",
    "full_model_frd", "admittance_frd",
    "series_tf", "reduced_tf", "REDUCTION_METHODS", "balanced_truncation", "error_report",
    "error_table", "reduced_coefficients_numeric",
    "modal_matrices", "modal_plant", "mode_count_for_accuracy", "scheduled_plant",
    "bode_comparison_response", "step_comparison_response", "default_models",
    "large_signal", "LargeSignalActuator", "hysteresis", "Hysteresis",
]

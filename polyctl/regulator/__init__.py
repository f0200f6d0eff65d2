"""The self-tuning regulator: settings, numeric kernels, python-control blocks and the digital
controller.

:mod:`.settings` (frozen, validated design choices) -> :mod:`.kernels` (the estimators and one law,
any array shape) -> :mod:`.estimators` (the estimator family around the kernels, and
:class:`RecursiveEstimator` for any regression) -> :mod:`.blocks` (continuous-time
``control.NonlinearIOSystem`` blocks) and :mod:`.digital` (:class:`DigitalSTR`, one sample in, one
voltage out); :mod:`.physical` (adaptive control on the physical model: settings and kernels) and
its sampled form :class:`DigitalPhysical`; :mod:`.protocol` (what any controller of the engines
has: ``dt``, ``step``, ``reset``) and :mod:`.pole_placement` (the self-tuning regulator for
plants of relative degree two); :mod:`.supervisor` (:class:`Supervisor`: a voltage limit,
failure detection and a safe fallback around any of them); :mod:`.physical_design`
(:func:`design_physical`: the physical law's bandwidth from the known delay, sensor, mechanics
and noise).
"""

from . import (
    blocks,
    digital,
    estimators,
    kernels,
    physical,
    physical_design,
    pole_placement,
    protocol,
    settings,
    supervisor,
)
from .blocks import (
    THETA_NAMES,
    controller_block,
    estimator_block,
    reference_block,
    sensor_block,
)
from .digital import DigitalPhysical, DigitalSTR
from .estimators import RecursiveEstimator
from .physical import PhysicalSettings
from .physical_design import PhysicalDesign, design_physical
from .pole_placement import PolePlacementSTR
from .protocol import Controller, DiscreteSystemController
from .settings import STRSettings, output_filter, projection_bounds, reference_model, regressor_filter
from .supervisor import V_LIMIT_DEFAULT, Supervisor

__all__ = [
    "blocks", "digital", "estimators", "kernels", "physical", "pole_placement", "protocol",
    "settings", "PolePlacementSTR", "Controller", "DiscreteSystemController",
    "STRSettings", "reference_model", "regressor_filter", "output_filter", "projection_bounds",
    "THETA_NAMES", "estimator_block", "controller_block", "sensor_block", "reference_block",
    "DigitalSTR", "RecursiveEstimator", "DigitalPhysical", "PhysicalSettings", "supervisor",
    "Supervisor", "V_LIMIT_DEFAULT", "physical_design", "design_physical", "PhysicalDesign",
]

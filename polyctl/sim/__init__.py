"""Closed-loop simulation: scenarios, schedules and references, engines, results, sweeps.

:mod:`.schedules` / :mod:`.references` -> :mod:`.scenario` (one experiment) -> :mod:`.loops`
(python-control loops) and :mod:`.engines` (how a loop is run) -> :mod:`.simulation`
(:func:`simulate`) -> :mod:`.results` -> :mod:`.sweeps` and :mod:`.montecarlo`.
"""

from . import (
    digital_loop,
    metrics,
    montecarlo,
    references,
    sampled,
    scenario,
    scenarios,
    schedules,
    simulation,
    sweeps,
)
from .digital_loop import digital_closed_loop, discrete_plant, simulate_digital
from .metrics import SimulationResult, tracking_metrics
from .montecarlo import monte_carlo
from .scenario import Scenario
from .simulation import CONTROLLERS, ENGINES, closed_loop, simulate
from .sweeps import SweepFailure, metrics_only, sweep

__all__ = [
    "digital_loop", "metrics", "montecarlo", "references", "sampled", "scenario", "scenarios",
    "schedules", "simulation", "sweeps",
    "Scenario", "closed_loop", "simulate", "simulate_digital", "digital_closed_loop",
    "discrete_plant", "CONTROLLERS", "ENGINES", "SimulationResult", "tracking_metrics",
    "sweep", "SweepFailure", "metrics_only", "monte_carlo",
]

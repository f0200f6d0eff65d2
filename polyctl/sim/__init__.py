"""Closed-loop simulation: scenarios, schedules and references, loops, engines, results, sweeps.

:mod:`.schedules` / :mod:`.references` / :mod:`.plants` (the plant protocol) -> :mod:`.scenario`
(one experiment) -> :mod:`.controllers` (what a ``controller=`` is) -> :mod:`.loops`
(python-control loops) and :mod:`.engines` (how a loop is run: :mod:`.sampled`,
:mod:`.digital_loop`, interconnect) -> :mod:`.simulation` (:func:`simulate`) -> :mod:`.results`
-> :mod:`.sweeps` and :mod:`.montecarlo` -> :mod:`.studies` -> :mod:`.margins` (the frozen loop
of a run and its stability margins).
"""

from . import (
    controllers,
    digital_loop,
    engines,
    loops,
    margins,
    metrics,
    montecarlo,
    physical_loop,
    plants,
    references,
    results,
    sampled,
    scenario,
    scenarios,
    schedules,
    simulation,
    studies,
    sweeps,
)
from .digital_loop import digital_closed_loop, discrete_plant
from .engines import ENGINES, Engine, get_engine
from .loops import CONTROLLERS, closed_loop
from .margins import frozen_loop, loop_margins
from .metrics import tracking_metrics
from .montecarlo import monte_carlo
from .results import SimulationResult
from .scenario import Scenario, physical_settings
from .simulation import simulate, simulate_digital
from .sweeps import SweepFailure, SweepResults, metrics_frame, metrics_only, sweep

__all__ = [
    "controllers", "plants", "digital_loop", "engines", "loops", "metrics", "montecarlo",
    "references", "results",
    "sampled", "scenario", "scenarios", "schedules", "simulation", "studies", "sweeps",
    "Scenario", "closed_loop", "simulate", "simulate_digital", "digital_closed_loop",
    "discrete_plant", "CONTROLLERS", "ENGINES", "Engine", "get_engine", "SimulationResult",
    "tracking_metrics", "sweep", "SweepResults", "SweepFailure", "metrics_only", "metrics_frame",
    "monte_carlo", "physical_loop", "physical_settings", "margins", "frozen_loop", "loop_margins",
]

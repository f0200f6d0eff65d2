""":func:`simulate`: one scenario, one controller, on one engine, to a result.

Controllers (:data:`~polyctl.sim.loops.CONTROLLERS`): ``"str"`` (the self-tuning regulator),
``"fixed"`` (its law frozen at ``settings.theta0``) and ``"oracle"`` (the law redesigned from the
true plant at every change). Engines: :mod:`polyctl.sim.engines`.
"""

from __future__ import annotations

import time as _time

from numpy.typing import ArrayLike

from ..regulator.digital import DigitalSTR
from . import controllers
from .engines import ENGINES, Engine, get_engine
from .loops import CONTROLLERS, closed_loop
from .results import SimulationResult, build_result
from .scenario import Scenario, check_scenario

__all__ = ["CONTROLLERS", "ENGINES", "closed_loop", "simulate", "simulate_digital", "resolve_engine"]


def simulate(scenario: Scenario, controller="str", engine: str | Engine | None = None,
             **engine_options) -> SimulationResult:
    """Simulate one scenario in closed loop.

    Parameters
    ----------
    scenario : Scenario
    controller : {"str", "fixed", "oracle", "physical", "physical_fixed", "physical_oracle"} or object
        A name of :data:`polyctl.sim.loops.CONTROLLERS`. The ``"sampled"`` and ``"interconnect"``
        engines run all six; the ``"digital"`` engine runs ``"str"``, ``"fixed"``, ``"physical"``
        and ``"physical_fixed"`` (the oracles need the true plant, which a real-time controller
        does not have). Each engine's :attr:`~polyctl.sim.engines.Engine.controllers` lists them.
        Or a controller object: any object with ``dt``, ``step(y_measured, r) -> V`` and
        ``reset()`` (:mod:`polyctl.regulator.protocol`; the digital engine), a discrete-time
        python-control system with inputs ``r``, ``y`` (or one input ``e = r - y``) and output
        ``V`` (the digital engine, against the exactly sampled plant) or a continuous-time one
        (the interconnect engine). See :mod:`polyctl.sim.controllers`.
    engine : {None, "sampled", "interconnect", "digital"} or Engine
        None is ``"sampled"`` for a name, ``"digital"`` for an object or a discrete-time system
        and for a scenario of your own plant, of a large-signal actuator or with a hysteresis
        element, ``"interconnect"`` for a continuous-time system.
        ``"sampled"``: the loop at the sample time ``scenario.dt`` with exact discretisation of
        every linear part, batched (options ``dt``, ``progress``, ``backend``).
        ``"interconnect"`` integrates :func:`~polyctl.sim.loops.closed_loop` with
        :func:`control.input_output_response` (options ``method="BDF"``, ``rtol``, ``atol``).
        ``"digital"`` steps the controller once per sample (options ``dt``, ``regulator`` (a
        DigitalSTR for ``"str"``/``"fixed"``), ``dropout_mask``). See
        :mod:`polyctl.sim.engines`.
    **engine_options
        Checked by the engine before any work (unknown names: TypeError).

    Returns
    -------
    SimulationResult
        A :class:`control.TimeResponseData` with outputs ``y``, ``y_model``, ``V``, ``r`` (and
        ``a1_hat`` ... ``b2_hat``, ``e`` for the STR) and the metrics.

    Raises
    ------
    TypeError
        Not a Scenario, or an unknown engine option.
    ValueError
        An unknown controller or engine, or a scenario the engine refuses.
    FloatingPointError
        A run whose signals went non-finite.

    Examples
    --------
    >>> import polyctl as pc
    >>> res = pc.simulate(pc.scenarios.paper(t_end=16.0), "str")
    >>> res.output_labels[:4]
    ['y', 'y_model', 'V', 'r']

    Your own controller, on the digital engine:

    >>> class Proportional:
    ...     dt = 0.01
    ...     def step(self, y, r): return 2000.0 * (r - y)
    ...     def reset(self): pass
    >>> pc.simulate(pc.scenarios.paper(t_end=16.0), Proportional()).engine
    'digital'
    """
    sc = check_scenario(scenario)
    eng = get_engine(resolve_engine(engine, controller, sc))
    ctrl = eng.check_controller(controller)
    options = eng.check_options(engine_options)
    t0 = _time.perf_counter()
    data = eng.run([sc], ctrl, options)[0]
    return build_result(sc, ctrl, eng.name, data, _time.perf_counter() - t0)


def resolve_engine(engine, controller, scenario: Scenario):
    """The engine ``engine=None`` means for ``controller`` on ``scenario``
    (:func:`polyctl.sim.controllers.default_engine`; ``"digital"`` for a scenario of your own
    plant with a named controller); ``engine`` itself when given.

    Parameters
    ----------
    engine : str, Engine or None
        The engine asked for.
    controller : object
        The controller.
    scenario : Scenario
        The scenario.

    Returns
    -------
    str, Engine or None
        The engine to use.

    Examples
    --------
    >>> from polyctl.sim.simulation import resolve_engine
    >>> resolve_engine(None, "str", pc.scenarios.paper()) is None
    True
    """
    if engine is not None:
        return engine
    controllers.kind(controller)
    chosen = controllers.default_engine(controller)
    if chosen is None and (scenario.plant is not None or scenario.large_signal is not None or
                           scenario.hysteresis is not None):
        return "digital"
    return chosen


def simulate_digital(scenario: Scenario, dt: float | None = None,
                     controller: DigitalSTR | None = None,
                     dropout_mask: ArrayLike | None = None) -> SimulationResult:
    """Run :class:`~polyctl.regulator.DigitalSTR` against the exactly sampled plant: the
    ``"digital"`` engine of :func:`simulate`.

    Parameters
    ----------
    scenario : Scenario
    dt : float, optional
        Sample time [s]; None is ``scenario.dt``.
    controller : DigitalSTR, optional
        Default: ``DigitalSTR(scenario.params, dt, scenario.str_settings)``. It is reset first; one
        with ``adapt=False`` is reported as the ``"fixed"`` controller.
    dropout_mask : array of bool, optional
        One entry per sample (``round(t_end/dt) + 1``); True feeds the controller NaN there.

    Returns
    -------
    SimulationResult
        With ``engine="digital"``; ``P_trace`` the covariance trace at each sample.

    Raises
    ------
    TypeError, ValueError
        An invalid scenario, controller, ``dt`` or ``dropout_mask``.

    Examples
    --------
    >>> res = pc.simulate_digital(pc.scenarios.paper(t_end=2.0, change_at=1.0))
    >>> res.engine, res.P_trace.shape
    ('digital', (201,))
    """
    name = "fixed" if controller is not None and not getattr(controller, "adapt", True) else "str"
    sc = check_scenario(scenario)
    return simulate(sc, name, engine="digital", dt=sc.dt if dt is None else dt,
                    regulator=controller, dropout_mask=dropout_mask)

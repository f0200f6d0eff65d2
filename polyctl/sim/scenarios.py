"""Ready-made scenarios: the paper's case, its nominal plant and measured ageing."""

from __future__ import annotations

import math

from .._validate import check_float
from ..model.large_signal import LargeSignalActuator
from ..model.params import ActuatorParams
from .references import MultiSine, paper_reference
from .scenario import Scenario
from .schedules import SaturatingDrift, StepChange

__all__ = ["paper", "paper_nominal", "ageing", "large_stroke", "AGEING_SOURCE"]

#: Where the ageing scenario's numbers come from.
AGEING_SOURCE = ("T. Mirfakhrai, T. Shoa, N. Fekri, J. D. W. Madden, 'Cycle life of conducting "
                 "polymer actuators', Proc. SPIE 7287, Electroactive Polymer Actuators and "
                 "Devices (EAPAD), 72871D (2009): the double-layer capacitance of PPy falls about "
                 "15% over 100 cycles, fastest in the first ten.")


def paper(t_end: float = 30.0, change_at: float = 10.0, D_factor: float = 0.8, **kw) -> Scenario:
    """The paper's case: Table 1 plant, D x 0.8 from t = 10 s, the default reference, 30 s.

    Parameters
    ----------
    t_end : float
        Duration [s].
    change_at : float
        Time of the change of ``D`` [s].
    D_factor : float
        Factor on ``D`` from then on [1].
    **kw
        Any other field of :class:`~polyctl.sim.scenario.Scenario`.

    Returns
    -------
    Scenario
        Named ``"paper"``.

    Raises
    ------
    TypeError, ValueError
        An invalid field.

    Examples
    --------
    >>> sc = pc.scenarios.paper()
    >>> sc.name, sc.t_end, sc.change_times, sc.schedule.describe()
    ('paper', 30.0, (10.0,), 'D x 0.8 from t = 10 s')
    """
    p = ActuatorParams.paper()
    return Scenario(params=p, t_end=t_end, schedule=StepChange(p, at=change_at, D=D_factor),
                    name="paper", **kw)


def paper_nominal(t_end: float = 30.0, **kw) -> Scenario:
    """The paper's plant without any change (Fig. 5 'nominal').

    Parameters
    ----------
    t_end : float
        Duration [s].
    **kw
        Any other field of :class:`~polyctl.sim.scenario.Scenario`.

    Returns
    -------
    Scenario
        Named ``"nominal"``.

    Raises
    ------
    TypeError, ValueError
        An invalid field.

    Examples
    --------
    >>> sc = pc.scenarios.paper_nominal(t_end=10.0)
    >>> sc.name, sc.t_end, sc.change_times
    ('nominal', 10.0, ())
    """
    return Scenario(params=ActuatorParams.paper(), t_end=t_end, name="nominal", **kw)


def ageing(cycles: float = 100.0, loss: float = 0.15, fast_cycles: float = 10.0,
           cycle_period: float | None = None, **kw) -> Scenario:
    """Measured ageing: the double-layer capacitance ``C`` falls ``loss`` over ``cycles`` cycles.

    Mirfakhrai, Shoa, Fekri and Madden (SPIE 7287, 2009; :data:`AGEING_SOURCE`) report about 15%
    loss of PPy's capacitance over 100 actuation cycles, fastest in the first ten. Here ``C``
    follows a :class:`~polyctl.sim.schedules.SaturatingDrift` with time constant ``fast_cycles``
    cycles (63% of the exponential's course within them: 9.5% of the 15% after ten cycles), from
    Table 1 under the paper's reference; a cycle is one period of its slower sine (0.5 rad/s,
    12.6 s), so 100 cycles last 21 minutes. The plant is held at the value of each second
    (``schedule_dt = 1`` s; ``C`` moves by 0.1% per second at most).

    Parameters
    ----------
    cycles : float
        Number of cycles [1] of the drift and of the run, > 0.
    loss : float
        Relative loss of ``C`` at the end [1], in ``[0, 1)``.
    fast_cycles : float
        Time constant of the loss [cycles], > 0.
    cycle_period : float, optional
        Length of a cycle [s]; None is ``2 pi / 0.5`` s.
    **kw
        Any other field of :class:`~polyctl.sim.scenario.Scenario` (``t_end`` defaults to the
        drift's end, rounded up to a whole second).

    Returns
    -------
    Scenario
        Named ``"ageing"``.

    Raises
    ------
    TypeError, ValueError
        An invalid argument or field.

    Examples
    --------
    >>> sc = pc.scenarios.ageing()
    >>> round(sc.t_end), round(sc.params_at(sc.t_end).C / sc.params.C, 3)
    (1257, 0.85)
    """
    p = ActuatorParams.paper()
    # within [1e-150, 1e150]: the drift's time constant and duration are products of them
    cycles = check_float(cycles, "cycles", "1", positive=True, span=True)
    loss = check_float(loss, "loss", "1", nonnegative=True)
    if loss >= 1.0:
        raise ValueError(f"loss must be in [0, 1) [1], got {loss!r}")
    fast = check_float(fast_cycles, "fast_cycles", "cycles", positive=True, span=True)
    slow = min(paper_reference().frequencies)
    period = (2.0 * math.pi / slow if cycle_period is None
              else check_float(cycle_period, "cycle_period", "s", positive=True, span=True))
    t_drift = cycles * period
    kw.setdefault("t_end", float(math.ceil(t_drift)))  # whole seconds: whole samples
    kw.setdefault("schedule_dt", 1.0)
    schedule = SaturatingDrift(p, 0.0, t_drift, fast * period, C=1.0 - loss)
    return Scenario(params=p, schedule=schedule, name="ageing", **kw)


def large_stroke(t_end: float = 60.0, amplitude: float = 2.5e-4,
                 model: LargeSignalActuator | None = None, small_signal: bool = False,
                 **kw) -> Scenario:
    """Large strokes across the redox range on the large-signal actuator.

    Two slow sines (0.2 and 0.7 rad/s, weights 0.7 and 0.3) of peak ``amplitude``: 0.25 mm, about
    0.7 V at rest of Table 1, so the level swings over about +-0.7 of the charge one volt stores,
    where the illustrative curves move ``R`` by about 30%, ``D`` by 20%, ``C`` and ``Cm`` by about
    10%. Runs on every engine (the sampled one in the digital engine's loop).

    Parameters
    ----------
    t_end : float
        Duration [s].
    amplitude : float
        Peak of the reference [m].
    model : LargeSignalActuator, optional
        The actuator; None is :meth:`polyctl.model.LargeSignalActuator.illustrative` of Table 1
        (illustrative curves, not measured).
    small_signal : bool
        The same scenario on the small-signal model at rest (``model.linearize()``), for
        comparison.
    **kw
        Any other field of :class:`~polyctl.sim.scenario.Scenario`.

    Returns
    -------
    Scenario
        Named ``"large_stroke"`` (``"large_stroke_small_signal"``).

    Raises
    ------
    TypeError, ValueError
        An invalid argument or field.

    Examples
    --------
    >>> sc = pc.scenarios.large_stroke()
    >>> sc.name, sc.t_end, sc.large_signal.label
    ('large_stroke', 60.0, 'illustrative, not measured')
    >>> pc.scenarios.large_stroke(small_signal=True).large_signal is None
    True
    """
    if model is None:
        model = LargeSignalActuator.illustrative(ActuatorParams.paper())
    elif not isinstance(model, LargeSignalActuator):
        raise TypeError(f"model must be a LargeSignalActuator or None, got "
                        f"{type(model).__name__}")
    if not isinstance(small_signal, bool):
        raise TypeError(f"small_signal must be a bool, got {type(small_signal).__name__}")
    amplitude = check_float(amplitude, "amplitude", "m", positive=True)
    kw.setdefault("reference", MultiSine(amplitude, frequencies=(0.2, 0.7), weights=(0.7, 0.3)))
    if small_signal:
        return Scenario(params=model.params, t_end=t_end, name="large_stroke_small_signal",
                        n_modes=kw.pop("n_modes", model.n_modes), **kw)
    return Scenario(params=model, t_end=t_end, name="large_stroke", **kw)

"""Ready-made scenarios: the paper's case and its nominal plant."""

from __future__ import annotations

from ..model.params import ActuatorParams
from .scenario import Scenario
from .schedules import StepChange

__all__ = ["paper", "paper_nominal"]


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

"""The oracle baseline: the model-following law redesigned from the *true* plant at every change.

It is the best a perfect, instantaneous adaptation of the second-order law could do: at each time the
law uses the ``"dc"`` reduction (:func:`polyctl.model.reduction.reduced_coefficients_numeric`) of the
parameters the plant has then.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .._validate import check_choice
from ..model.params import ActuatorParams
from ..model.reduction import REDUCTION_METHODS, reduced_coefficients_numeric

__all__ = ["ORACLE_METHOD", "OracleTheta"]

#: Reduction the oracle designs from.
ORACLE_METHOD = "dc"


class OracleTheta:
    """``t -> [a1, a2, b1, b2]``: the reduction of ``params_at(t)`` (picklable, cached per level).

    Parameters
    ----------
    params_at : callable ``t -> ActuatorParams``
        The true plant's parameters at ``t`` [s]; the simulation passes the scenario's
        :attr:`~polyctl.Scenario.plant_schedule`, the same plant every engine runs.
    nominal : ActuatorParams
        Used where ``params_at`` is None (no change).
    method : str
        Reduction, one of :data:`polyctl.model.reduction.REDUCTION_METHODS`.

    Raises
    ------
    TypeError
        ``params_at`` is neither None nor callable.
    ValueError
        An unknown ``method``.

    Examples
    --------
    >>> from polyctl.regulator.oracle import OracleTheta
    >>> sc = pc.scenarios.paper()
    >>> oracle = OracleTheta(sc.plant_schedule, sc.params)
    >>> round(oracle.params(12.0).D / sc.params.D, 6), f"{oracle(12.0)[0]:.4g}"
    (0.8, '3.341')
    """

    def __init__(self, params_at: Callable[[float], ActuatorParams] | None,
                 nominal: ActuatorParams, method: str = ORACLE_METHOD):
        if params_at is not None and not callable(params_at):
            raise TypeError(f"params_at must be None or a callable t -> ActuatorParams, got "
                            f"{type(params_at).__name__}")
        self.params_at = params_at
        self.nominal = nominal
        self.method = check_choice(method, "method", REDUCTION_METHODS)

    def params(self, t: float) -> ActuatorParams:
        """The true plant's parameters at ``t``.

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        ActuatorParams
            ``params_at(t)``, or ``nominal`` without a schedule.

        Examples
        --------
        >>> from polyctl.regulator.oracle import OracleTheta
        >>> p = pc.ActuatorParams.paper()
        >>> OracleTheta(None, p).params(3.0) is p
        True
        """
        return self.nominal if self.params_at is None else self.params_at(float(t))

    def __call__(self, t: float) -> np.ndarray:
        return reduced_coefficients_numeric(self.params(t), self.method)

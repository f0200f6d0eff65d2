"""The inverse of a hysteresis element as feedforward around any controller of the protocol.

:class:`HysteresisCompensator` wraps a controller (:mod:`polyctl.regulator.protocol`: ``dt``,
``step(y, r) -> V``, ``reset()``) so that it works on the hysteresis-free side of a
:class:`~polyctl.model.hysteresis.Hysteresis` element ``y = H(u)``: the reference is passed
through the inverse, ``r_u = H^-1(r)`` (the feedforward: the ``u`` whose output is ``r``), and
the measurement too, ``u_hat = H^-1(y)`` (the hysteresis-free displacement the measurement
came from); the controller makes ``u_hat`` follow ``r_u``, so ``y = H(u)`` follows ``r``.
Both inverses are exact on the sampled paths (the element is rate-independent; the path between
samples is taken straight).
"""

from __future__ import annotations

import math

from ..model.hysteresis import Hysteresis
from .protocol import check_controller_object

__all__ = ["HysteresisCompensator"]


class _InversePath:
    """The inverse of ``H`` along one sampled signal."""

    def __init__(self, H: Hysteresis):
        self.H = H
        self.reset()

    def reset(self):
        self.w = 0.0
        self.last = 0.0
        self.u = 0.0

    def __call__(self, y: float) -> float:
        du, self.w = self.H.invert_step(self.w, y - self.last)
        self.last = y
        self.u += du
        return self.u


class HysteresisCompensator:
    """A controller of the protocol behind the inverse of a hysteresis element (module docstring).

    Parameters
    ----------
    controller : object
        Any controller of the protocol (``dt``, ``step``, ``reset``).
    hysteresis : Hysteresis
        The element of the plant.

    Attributes
    ----------
    dt : float
        The controller's sample time [s].
    name : str
        ``"<controller> + inverse hysteresis"``.

    Raises
    ------
    TypeError
        Not a controller, or not a Hysteresis.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> H = pc.model.Hysteresis.illustrative(1e-4)
    >>> K = pc.regulator.HysteresisCompensator(pc.DigitalSTR(p, dt=0.01, adapt=False), H)
    >>> sc = pc.Scenario(p, t_end=5.0, hysteresis=H)
    >>> res = pc.simulate(sc, controller=K, engine="digital")
    >>> res.y.shape
    (501,)
    """

    def __init__(self, controller, hysteresis: Hysteresis):
        self.controller = check_controller_object(controller, "controller")
        if not isinstance(hysteresis, Hysteresis):
            raise TypeError(f"hysteresis must be a polyctl.model.Hysteresis, got "
                            f"{type(hysteresis).__name__}")
        self.hysteresis = hysteresis
        self.dt = float(controller.dt)
        inner = getattr(controller, "name", type(controller).__name__)
        self.name = f"{inner} + inverse hysteresis"
        own = getattr(controller, "reference_model", None)
        if own is not None:
            self.reference_model = own
        self._ref = _InversePath(hysteresis)
        self._meas = _InversePath(hysteresis)
        self.u_hat = 0.0
        self.r_u = 0.0

    def reset(self) -> None:
        """Back to rest: the controller and both inverses.

        Examples
        --------
        >>> K = pc.regulator.HysteresisCompensator(
        ...     pc.DigitalSTR(pc.ActuatorParams.paper(), 0.01), pc.model.Hysteresis(1e-6, 5e-6))
        >>> K.reset()
        """
        self.controller.reset()
        self._ref.reset()
        self._meas.reset()
        self.u_hat = self.r_u = 0.0

    def step(self, y, r) -> float:
        """One sample: both signals through the inverse, then the controller's step.

        Parameters
        ----------
        y : float or None
            Measured displacement [m]; NaN or None is a dropout (passed on as NaN, the
            measurement's inverse holds its state).
        r : float
            Reference [m].

        Returns
        -------
        float
            The controller's voltage [V].

        Examples
        --------
        >>> K = pc.regulator.HysteresisCompensator(
        ...     pc.DigitalSTR(pc.ActuatorParams.paper(), 0.01), pc.model.Hysteresis(1e-6, 5e-6))
        >>> K.step(0.0, 0.0)
        0.0
        """
        self.r_u = self._ref(float(r))
        if y is None or not math.isfinite(float(y)):
            meas = math.nan
        else:
            meas = self.u_hat = self._meas(float(y))
        return self.controller.step(meas, self.r_u)

    def record(self) -> dict:
        """The controller's records (when it has them) with ``u_hat`` and ``r_u`` [m].

        Returns
        -------
        dict
            Labelled values of the sample.

        Examples
        --------
        >>> K = pc.regulator.HysteresisCompensator(
        ...     pc.DigitalSTR(pc.ActuatorParams.paper(), 0.01), pc.model.Hysteresis(1e-6, 5e-6))
        >>> 'u_hat' in K.record() and 'r_u' in K.record()
        True
        """
        inner = getattr(self.controller, "record", None)
        out = dict(inner()) if callable(inner) else {}
        out.update(u_hat=self.u_hat, r_u=self.r_u)
        return out

    @property
    def record_units(self) -> dict:
        """Units of :meth:`record`."""
        out = dict(getattr(self.controller, "record_units", {}) or {})
        out.update(u_hat="m", r_u="m")
        return out

    def result_fields(self, records, r) -> dict:
        """The controller's result fields (see :mod:`polyctl.regulator.protocol`).

        Parameters
        ----------
        records : dict
            Stacked records.
        r : numpy.ndarray
            Reference samples [m].

        Returns
        -------
        dict
            The controller's fields, without its ``y_model`` (which would follow ``r_u``).

        Examples
        --------
        >>> K = pc.regulator.HysteresisCompensator(
        ...     pc.DigitalSTR(pc.ActuatorParams.paper(), 0.01), pc.model.Hysteresis(1e-6, 5e-6))
        >>> K.result_fields({}, np.zeros(3))
        {}
        """
        inner = getattr(self.controller, "result_fields", None)
        if not callable(inner) or not records:
            return {}
        fields = dict(inner(records, r))
        fields.pop("y_model", None)
        return fields

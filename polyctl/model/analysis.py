"""Bode and step comparison of the rational models against the exact model.

Following python-control's habit, the ``*_response`` functions return python-control response
objects: :func:`bode_comparison_response` a list of :class:`control.FrequencyResponseData`,
:func:`step_comparison_response` a list of :class:`control.TimeResponseData`, the exact (or
high-order) model first and each rational model after it, each labelled by its ``sysname``. They
plot with python-control (``ct.bode_plot(resp)``, ``resp.plot()``) or with the comparison figures
of :mod:`polyctl.plotting`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import control as ct
import numpy as np
from numpy.typing import ArrayLike

from .._validate import check_choice, check_float, check_int, check_omega
from .exact import displacement_response
from .params import ActuatorParams, check_params
from .plant import modal_plant, mode_count_for_accuracy
from .reduction import REDUCTION_METHODS, _check_models, reduced_tf, series_tf

__all__ = ["ComparisonBode", "ComparisonStep", "EXACT_LABEL", "default_models",
           "bode_comparison_response", "step_comparison_response"]

#: ``sysname`` of the exact model's response in :func:`bode_comparison_response`.
EXACT_LABEL = "exact (eq. 14)"


def default_models(p: ActuatorParams, methods: Sequence[str] = ("paper", "dc", "fit")) -> dict:
    """Series N = 1, 2, 3 and the second-order reductions named in ``methods``.

    Parameters
    ----------
    p : ActuatorParams
        Plant parameters.
    methods : sequence of str
        Names from :data:`polyctl.model.reduction.REDUCTION_METHODS`.

    Returns
    -------
    dict
        ``{label: control.TransferFunction}`` of ``y/V`` [m/V], labels ``"series N=1"`` ...
        ``"reduced (paper)"`` ...

    Raises
    ------
    ValueError
        For an unknown method.

    Examples
    --------
    >>> list(default_models(pc.ActuatorParams.paper(), methods=("dc",)))
    ['series N=1', 'series N=2', 'series N=3', 'reduced (dc)']
    """
    check_params(p, "p")
    if isinstance(methods, (str, bytes)) or not hasattr(methods, "__iter__"):
        raise TypeError(f"methods must be a sequence of method names, got "
                        f"{type(methods).__name__} {methods!r}")
    methods = tuple(methods)
    for m in methods:
        check_choice(m, "method", REDUCTION_METHODS)
    models = {f"series N={n}": series_tf(p, n) for n in (1, 2, 3)}
    models.update({f"reduced ({m})": reduced_tf(p, m) for m in methods})
    return models


class ComparisonBode(ct.FrequencyResponseList):
    """Frequency responses of ``y/V`` [m/V]: the exact model first, then each rational model.

    A list of :class:`control.FrequencyResponseData` (``sysname`` is each model's label), so
    ``ct.bode_plot(resp)`` and ``resp.plot()`` work as for any python-control frequency response
    list. The attributes below are views kept for older code.

    Attributes
    ----------
    omega : ndarray
        Frequencies [rad/s].
    exact : ndarray
        Complex response of the exact model [m/V].
    models : dict
        ``{label: complex ndarray}`` [m/V] of the rational models.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> resp = bode_comparison_response(p, {"dc": pc.reduced_tf(p, "dc")}, omega=[0.1, 1.0])
    >>> resp.omega, list(resp.models)
    (array([0.1, 1. ]), ['dc'])
    """

    @property
    def omega(self) -> np.ndarray:
        return self[0].omega

    @property
    def exact(self) -> np.ndarray:
        return _frd_values(self[0])

    @property
    def models(self) -> dict:
        return {r.sysname: _frd_values(r) for r in self[1:]}

    def _values(self, name):
        return self.exact if name is None else self.models[name]

    def magnitude_db(self, name: str | None = None) -> np.ndarray:
        """``20 log10 |y/V|`` [dB re 1 m/V] of the exact model or of one of the models.

        Parameters
        ----------
        name : str or None, optional
            A model's label; None for the exact model.

        Returns
        -------
        numpy.ndarray
            The magnitude on :attr:`omega` [dB].

        Raises
        ------
        KeyError
            For an unknown label.

        Examples
        --------
        >>> resp = bode_comparison_response(pc.ActuatorParams.paper(), omega=[0.01, 0.1])
        >>> resp.magnitude_db().round(1)
        array([-69.3, -69.6])
        """
        return 20 * np.log10(np.abs(self._values(name)))

    def phase_deg(self, name: str | None = None) -> np.ndarray:
        """Unwrapped phase [deg] of the exact model or of one of the models.

        Parameters
        ----------
        name : str or None, optional
            A model's label; None for the exact model.

        Returns
        -------
        numpy.ndarray
            The phase on :attr:`omega` [deg].

        Raises
        ------
        KeyError
            For an unknown label.

        Examples
        --------
        >>> resp = bode_comparison_response(pc.ActuatorParams.paper(), omega=[0.01, 0.1])
        >>> resp.phase_deg("reduced (dc)").round(1)
        array([ -1.4, -13.9])
        """
        return np.degrees(np.unwrap(np.angle(self._values(name))))


def _frd_values(frd: ct.FrequencyResponseData) -> np.ndarray:
    return frd.frdata[0, 0, :]


def bode_comparison_response(p: ActuatorParams, models: dict | None = None,
                             omega: ArrayLike | None = None) -> ComparisonBode:
    """Frequency responses of the exact model and of rational models of ``y/V``.

    Parameters
    ----------
    p : ActuatorParams
        Plant parameters.
    models : dict, optional
        ``{label: SISO continuous-time control.TransferFunction or StateSpace}``; default
        :func:`default_models`.
    omega : array_like, optional
        Frequencies [rad/s], strictly increasing; default 500 points over 1e-3..1e4 rad/s.

    Returns
    -------
    ComparisonBode
        A list of :class:`control.FrequencyResponseData` [m/V]: first the exact model
        (``sysname`` :data:`EXACT_LABEL`), then one per model (``sysname`` its label).

    Examples
    --------
    >>> import control as ct, polyctl as pc
    >>> resp = bode_comparison_response(pc.ActuatorParams.paper())
    >>> [r.sysname for r in resp][:2]
    ['exact (eq. 14)', 'series N=1']
    >>> cplt = ct.bode_plot(resp)                        # doctest: +SKIP
    """
    check_params(p, "p")
    w = np.logspace(-3, 4, 500) if omega is None else check_omega(omega)
    models = default_models(p) if models is None else _check_models(models, "models", frd=False)
    out = ComparisonBode([ct.frd(displacement_response(p, 1j * w), w, name="actuator",
                                 sysname=EXACT_LABEL, inputs="V", outputs="y")])
    for label, m in models.items():
        out.append(ct.frd(np.asarray(m(1j * w)).reshape(-1), w, name=m.name, sysname=label,
                          inputs=m.input_labels, outputs=m.output_labels))
    return out


class ComparisonStep(ct.TimeResponseList):
    """Step responses [m] to a voltage step: the modal plant first, then each rational model.

    A list of :class:`control.TimeResponseData` (``sysname`` is each model's label, the input
    ``V`` [V] holds the step), so ``resp.plot()``, ``ct.time_response_plot(resp[k])`` and
    ``ct.combine_time_responses(resp)`` work as for any python-control time response list.

    Parameters
    ----------
    responses : iterable of control.TimeResponseData, optional
        The responses, the modal plant's first.
    amplitude : float, optional
        Step height [V].
    n_modes : int, optional
        Diffusion modes of the modal plant used as the truth [1].

    Attributes
    ----------
    amplitude : float
        Step height [V].
    n_modes : int
        Diffusion modes of the modal plant used as the truth.
    time : ndarray
        Time points [s] (shared by every response).
    truth : ndarray
        Output of the modal plant [m].
    models : dict
        ``{label: ndarray}`` outputs [m] of the rational models.

    Examples
    --------
    >>> resp = step_comparison_response(pc.ActuatorParams.paper(), t_end=2.0, n_points=21, n_modes=11)
    >>> resp.n_modes, resp.time.size, len(resp.models)
    (11, 21, 6)
    """

    def __init__(self, responses: Iterable[ct.TimeResponseData] = (), amplitude: float = 1.0,
                 n_modes: int = 0) -> None:
        super().__init__(responses)
        self.amplitude = amplitude
        self.n_modes = n_modes

    @property
    def time(self) -> np.ndarray:
        return self[0].time

    @property
    def truth(self) -> np.ndarray:
        return self[0].outputs

    @property
    def models(self) -> dict:
        return {r.sysname: r.outputs for r in self[1:]}


def _step_data(sys, t: np.ndarray, amplitude: float, label: str) -> ct.TimeResponseData:
    """Response of ``sys`` to a step of ``amplitude`` [V] at ``t = 0`` on ``t`` [s], labelled."""
    y = ct.step_response(sys, t).outputs.reshape(-1) * amplitude
    return ct.TimeResponseData(t, y, inputs=np.full(t.shape, amplitude), issiso=True,
                               output_labels=["y"], input_labels=["V"], sysname=label,
                               title=f"Step response for {label}", trace_types=["step"],
                               plot_inputs=False)


def step_comparison_response(p: ActuatorParams, models: dict | None = None, t_end: float = 20.0,
                             amplitude: float = 1.0, n_modes: int | None = None,
                             n_points: int = 2001) -> ComparisonStep:
    """Step responses of the modal plant (the truth) and of rational models to a voltage step.

    Parameters
    ----------
    p : ActuatorParams
        Plant parameters.
    models : dict, optional
        ``{label: SISO continuous-time control.TransferFunction or StateSpace}``; default
        :func:`default_models`.
    t_end : float
        Duration [s], > 0.
    amplitude : float
        Step height [V], finite.
    n_modes : int, optional
        Diffusion modes of :func:`~polyctl.model.plant.modal_plant` (>= 1); default the smallest
        count within 0.1% of the exact model over 0.01-100 rad/s.
    n_points : int
        Samples over ``0..t_end`` (>= 2).

    Returns
    -------
    ComparisonStep
        A list of :class:`control.TimeResponseData` (output ``y`` [m], input ``V`` [V]): first
        the modal plant (``sysname`` ``"modal plant (<n> modes)"``), then one per model.

    Examples
    --------
    >>> resp = step_comparison_response(pc.ActuatorParams.paper(), t_end=2.0, n_points=21, n_modes=11)
    >>> [r.sysname for r in resp][:2]
    ['modal plant (11 modes)', 'series N=1']
    """
    check_params(p, "p")
    t_end = check_float(t_end, "t_end", "s", positive=True)
    amplitude = check_float(amplitude, "amplitude", "V")
    if n_modes is not None:
        n_modes = check_int(n_modes, "n_modes", 1)
    n_points = check_int(n_points, "n_points", 2)
    if models is not None:
        _check_models(models, "models", frd=False)
    models = default_models(p) if models is None else models
    n = mode_count_for_accuracy(p, 1e-3) if n_modes is None else n_modes
    t = np.linspace(0.0, t_end, n_points)
    out = ComparisonStep([_step_data(modal_plant(p, n), t, amplitude, f"modal plant ({n} modes)")],
                         amplitude=amplitude, n_modes=n)
    for label, m in models.items():
        out.append(_step_data(m, t, amplitude, label))
    return out

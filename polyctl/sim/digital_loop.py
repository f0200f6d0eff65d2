"""The sampled-data loop: any controller of the protocol against any plant of the protocol.

:func:`run_loop` is the ``"digital"`` engine of :func:`polyctl.simulate`: one ``step`` of the
controller per sample (:mod:`polyctl.regulator.protocol`: :class:`~polyctl.regulator.DigitalSTR`,
:class:`~polyctl.regulator.DigitalPhysical`, your own object, a discrete python-control system)
against the scenario's plant sampled exactly (:mod:`polyctl.sim.plants`: zero-order hold of the
voltage, which the controller does hold), the code a real-time loop runs. :func:`run_digital`
and :func:`run_digital_physical` are that loop with the package's two regulators.

:func:`control.interconnect` refuses to mix a discrete-time controller block with a
continuous-time plant ("incompatible timebases"), so :func:`discrete_plant` gives the modal plant
discretised exactly as a discrete-time block and :func:`digital_closed_loop` wires it to
:meth:`DigitalSTR.as_block` for :func:`control.input_output_response`.
"""
from __future__ import annotations

import math
from collections.abc import Callable

import control as ct
import numpy as np
from numpy.typing import ArrayLike

from .._validate import check_float, check_int, check_sample_time, check_str
from ..discretize import foh_lsim
from ..model.params import ActuatorParams, check_params
from ..regulator.digital import DigitalSTR
from ..regulator.protocol import check_controller_object
from . import controllers
from .plants import ZOHCache
from .scenario import Scenario, check_scenario

__all__ = ["discrete_plant", "digital_closed_loop", "run_loop", "run_digital",
           "run_digital_physical", "RESULT_FIELDS"]

#: Fields of a run a controller's ``result_fields`` may give (the rest of its records become
#: labelled outputs of the result).
RESULT_FIELDS = ("theta", "e", "P_trace", "V_cmd", "rejected", "excitation", "physical", "y_model")


# -- the sampled-data loop -------------------------------------------------------------------------

def discrete_plant(nominal: ActuatorParams, dt: float,
                   schedule: Callable[[float], ActuatorParams] | None = None, n_modes: int = 40,
                   name: str = "plant") -> ct.NonlinearIOSystem:
    """The modal plant sampled exactly with a zero-order hold of ``V``, as a discrete-time block.

    Parameters
    ----------
    nominal : ActuatorParams
        Nominal parameters (the plant without a schedule, and the scale of its states).
    dt : float
        Sample time [s].
    schedule : callable, optional
        ``t [s] -> ActuatorParams``, the true parameters, read at each sample instant ``t_k`` for
        the interval ``[t_k, t_k + dt)``: pass a scenario's
        :attr:`~polyctl.Scenario.plant_schedule` to get the plant every engine runs.
    n_modes : int
        Diffusion modes, 1 to 400.
    name : str
        Name of the block.

    Returns
    -------
    control.NonlinearIOSystem
        Discrete-time block, input ``V`` [V], output ``y`` [m].

    Raises
    ------
    TypeError, ValueError
        An invalid parameter (named in the message).

    Examples
    --------
    >>> from polyctl.sim.digital_loop import discrete_plant
    >>> G = discrete_plant(pc.ActuatorParams.paper(), 0.01, n_modes=5)
    >>> G.dt, G.nstates, G.input_labels, G.output_labels
    (0.01, 6, ['V'], ['y'])
    """
    check_params(nominal, "nominal")
    dt = check_float(dt, "dt", "s", positive=True)
    n_modes = check_int(n_modes, "n_modes", 1, 400)
    check_str(name, "name")
    if schedule is not None and not callable(schedule):
        raise TypeError(f"schedule must be a callable t -> ActuatorParams, got "
                        f"{type(schedule).__name__}")
    plant = ZOHCache(nominal, n_modes, dt)

    def params_at(t):
        p = nominal if schedule is None else schedule(t)
        if not isinstance(p, ActuatorParams):
            raise TypeError(f"schedule({t!r}) must return an ActuatorParams, got {type(p).__name__}")
        return p

    def updfcn(t, x, u, params):
        Ad, Bd, _ = plant(params_at(t))
        return Ad @ x + Bd * u[0]

    def outfcn(t, x, u, params):
        return np.array([plant(params_at(t))[2] @ x])

    states = ["Q_C"] + [f"q{i}" for i in range(n_modes)]
    return ct.nlsys(updfcn, outfcn, inputs=["V"], outputs=["y"], states=states, dt=dt, name=name)


def _loop_arguments(scenario, dt, controller, adapt=True):
    """Checked ``(dt, controller)`` of a sampled-data loop; the default controller is
    ``DigitalSTR(scenario.params, dt, scenario.str_settings, adapt=adapt,
    noise_std=scenario.noise_std)``."""
    sc = check_scenario(scenario)
    dt = sc.dt if dt is None else check_float(dt, "dt", "s", positive=True)
    check_sample_time(dt, sc.t_end)
    if controller is None:
        controller = DigitalSTR(sc.params, dt, sc.str_settings, adapt=adapt,
                                noise_std=sc.noise_std)
    elif not isinstance(controller, DigitalSTR):
        raise TypeError(f"controller must be a DigitalSTR, got {type(controller).__name__}")
    if not math.isclose(controller.dt, dt, rel_tol=1e-12):
        raise ValueError(f"controller.dt={controller.dt!r} s differs from dt={dt!r} s")
    return dt, controller


def digital_closed_loop(scenario: Scenario, dt: float | None = None,
                        controller: DigitalSTR | None = None) -> ct.InterconnectedSystem:
    """Discrete-time loop: :func:`discrete_plant` + measurement noise + :meth:`DigitalSTR.as_block`.

    Inputs ``r``, ``noise`` [m]; outputs ``y``, ``y_meas`` [m] and ``V`` [V]. Initial state:
    zeros for the plant followed by ``controller.initial_state()``.

    Parameters
    ----------
    scenario : Scenario
        The plant (its schedule and mode count) and the default controller's settings.
    dt : float, optional
        Sample time [s]; None is ``scenario.dt``.
    controller : DigitalSTR, optional
        Default: ``DigitalSTR(scenario.params, dt, scenario.str_settings)``.

    Returns
    -------
    control.InterconnectedSystem
        The discrete-time loop.

    Raises
    ------
    TypeError
        ``scenario`` or ``controller`` of the wrong type.
    ValueError
        A ``dt`` that does not divide ``t_end``, or differs from ``controller.dt``.

    Examples
    --------
    >>> from polyctl.sim.digital_loop import digital_closed_loop
    >>> loop = digital_closed_loop(pc.scenarios.paper(t_end=2.0, change_at=1.0))
    >>> loop.input_labels, loop.output_labels, loop.dt
    (['r', 'noise'], ['y', 'y_meas', 'V'], 0.01)
    """
    dt, controller = _loop_arguments(scenario, dt, controller)
    plant = discrete_plant(scenario.params, dt, scenario.plant_schedule, scenario.plant_modes)
    sensor = ct.summing_junction(inputs=["y", "noise"], output="y_meas", dt=dt, name="sensor")
    ctl = controller.as_block(inputs=("y_meas", "r"), name="controller")
    return ct.interconnect([plant, sensor, ctl], inplist=["r", "noise"], inputs=["r", "noise"],
                           outlist=["plant.y", "sensor.y_meas", "controller.V"],
                           outputs=["y", "y_meas", "V"], name="digital_loop", dt=dt)


def _dropout_mask(dropout_mask, shape) -> np.ndarray:
    if dropout_mask is None:
        return np.zeros(shape, bool)
    mask = np.asarray(dropout_mask)
    if mask.dtype != bool or mask.shape != shape:
        raise ValueError(f"dropout_mask must be a bool array of shape {shape}, got "
                         f"{mask.dtype} {mask.shape}")
    return mask


def _stack(rows: list[dict]) -> dict:
    """``[{label: value}, ...]`` per sample -> ``{label: array}`` (2-D for vector records)."""
    if not rows:
        return {}
    return {key: np.array([row[key] for row in rows]) for key in rows[0]}


def run_loop(scenario: Scenario, controller, dt: float | None = None,
             dropout_mask: ArrayLike | None = None, backend: str | None = None,
             progress=None) -> dict:
    """The sampled-data loop of any controller of the protocol against the scenario's plant.

    At each sample ``t_k = k dt``: the plant's output ``y_k`` (:meth:`Scenario.sampled_plant`),
    the measurement (the sensor's reading, ``y_k`` without one, plus ``noise_k``; NaN where
    ``dropout_mask``), ``V_k =
    controller.step(measurement, r_k)``, the controller's ``record()`` if it has one, and the
    plant advanced over ``[t_k, t_k+1)`` with ``V_k`` held. The one loop of the digital engine:
    it knows neither the controller's nor the plant's type.

    Parameters
    ----------
    scenario : Scenario
        The plant, its schedule, the reference and the noise.
    controller : object
        A controller of the protocol (:mod:`polyctl.regulator.protocol`); it is reset first.
    dt : float, optional
        Sample time [s]; None is ``controller.dt``, which it must equal when given.
    dropout_mask : array_like of bool, optional
        One entry per sample (``round(t_end/dt) + 1``); True feeds the controller NaN there.
    backend : {None, "numba", "numpy"}
        The plant's integration where it has one to choose (:meth:`Scenario.sampled_plant`).
    progress : callable, optional
        Wraps the iterator over samples (e.g. ``tqdm.tqdm``).

    Returns
    -------
    dict
        The raw signals (``time`` [s], ``y``, ``y_model``, ``y_measured``, ``r`` [m], ``V``,
        ``V_cmd`` [V], and what the controller's ``result_fields`` gives: ``theta``, ``e``,
        ``P_trace``, ``rejected``, ``excitation``, ``physical``; its other records under
        ``records``), as :func:`~polyctl.sim.results.build_result` takes them.

    Raises
    ------
    TypeError
        Not a scenario, or a controller without the protocol's members.
    ValueError
        A ``dt`` that does not divide ``t_end`` or differs from ``controller.dt``, a bad
        ``dropout_mask``.
    FloatingPointError
        A controller that returned a non-finite voltage (the sample is named).

    Examples
    --------
    >>> from polyctl.sim.digital_loop import run_loop
    >>> class Proportional:
    ...     dt = 0.01
    ...     def step(self, y, r): return 2000.0 * (r - y)
    ...     def reset(self): pass
    >>> data = run_loop(pc.scenarios.paper(t_end=1.0), Proportional())
    >>> data["y"].shape, data["theta"] is None
    ((101,), True)
    """
    sc = check_scenario(scenario)
    ctrl = check_controller_object(controller)
    cdt = float(ctrl.dt)
    if dt is None:
        dt = cdt
    else:
        dt = check_float(dt, "dt", "s", positive=True)
        if not math.isclose(cdt, dt, rel_tol=1e-12):
            raise ValueError(f"controller.dt={cdt!r} s differs from dt={dt!r} s")
    check_sample_time(dt, sc.t_end)
    nsteps = int(round(sc.t_end / dt))
    t = np.arange(nsteps + 1) * dt
    mask = _dropout_mask(dropout_mask, t.shape)
    r, noise = sc.input_samples(t)
    plant = sc.sampled_plant(dt, backend)
    ctrl.reset()
    record = getattr(ctrl, "record", None)
    record = record if callable(record) else None
    rows = []
    measured = getattr(plant, "measured", None)
    measured = measured if callable(measured) else plant.output
    x = plant.start()
    y = np.empty(nsteps + 1)
    ym = np.empty(nsteps + 1)
    V = np.empty(nsteps + 1)
    for k in (range(nsteps + 1) if progress is None else progress(range(nsteps + 1))):
        y[k] = plant.output(x, k)
        ym[k] = meas = measured(x, k) + noise[k]
        vk = ctrl.step(math.nan if mask[k] else meas, r[k])
        if type(vk) is not float:
            vk = float(vk)
        if not math.isfinite(vk):
            raise FloatingPointError(f"controller {controllers.controller_label(ctrl)!r} returned "
                                     f"V={vk!r} at t={t[k]:.6g} s (sample {k}) of scenario "
                                     f"{sc.name or 'scenario'!r}")
        V[k] = vk
        if record is not None:
            rows.append(record())
        x = plant.advance(x, vk, k)
    records = _stack(rows)
    fields = {}
    to_fields = getattr(ctrl, "result_fields", None)
    if callable(to_fields):
        fields = dict(to_fields(records, r))
        unknown = sorted(set(fields) - set(RESULT_FIELDS))
        if unknown:
            raise ValueError(f"{type(ctrl).__name__}.result_fields gave unknown fields {unknown}; "
                             f"valid: {list(RESULT_FIELDS)}")
        taken = set(getattr(ctrl, "record_units", {})) if fields else set()
        records = {k: v for k, v in records.items() if k not in taken}
    y_model = fields.pop("y_model", None)
    if y_model is None:
        y_model = foh_lsim(sc.reference_model_for(ctrl), dt, r)
    params = getattr(plant, "parameters", None)
    events = getattr(ctrl, "events", None)
    out = dict(time=t, r=r, y=y, y_model=y_model, V=V, V_cmd=V.copy(), y_measured=ym, theta=None,
               e=None, P_trace=None, plant_params=params() if callable(params) else {},
               rejected=None, excitation=None, physical=None,
               events=list(events) if isinstance(events, list) else [])
    out.update(fields)
    if records:
        out["records"] = records
    return out


def run_digital(scenario: Scenario, adapt: bool = True, dt: float | None = None,
                controller: DigitalSTR | None = None, dropout_mask: ArrayLike | None = None) -> dict:
    """:func:`run_loop` of a :class:`~polyctl.regulator.DigitalSTR`: the raw signals of a run
    (see :func:`polyctl.simulate_digital`).

    Parameters
    ----------
    scenario : Scenario
        The scenario to run.
    adapt : bool
        Whether the default controller adapts (False: the fixed controller).
    dt : float, optional
        Sample time [s]; None is ``scenario.dt`` (or the controller's).
    controller : DigitalSTR, optional
        The controller (reset first); default one built from the scenario.
    dropout_mask : array_like of bool, optional
        One entry per sample; True feeds the controller NaN there.

    Returns
    -------
    dict
        The raw signals, as :func:`run_loop`.

    Raises
    ------
    TypeError, ValueError
        An invalid scenario, controller, ``dt`` or ``dropout_mask``.

    Examples
    --------
    >>> from polyctl.sim.digital_loop import run_digital
    >>> data = run_digital(pc.scenarios.paper(t_end=1.0, change_at=0.5))
    >>> data["y"].shape, data["theta"].shape
    ((101,), (4, 101))
    """
    dt, controller = _loop_arguments(scenario, dt, controller, adapt)
    return run_loop(scenario, controller, dt, dropout_mask)


def run_digital_physical(scenario: Scenario, controller: str = "physical",
                         dt: float | None = None) -> dict:
    """:func:`run_loop` of a :class:`~polyctl.regulator.DigitalPhysical` built from the
    scenario: the raw signals of a run, with ``physical`` health series.

    Parameters
    ----------
    scenario : Scenario
        The plant, its schedule, the reference and the noise.
    controller : {"physical", "physical_fixed"}
        Adapting, or frozen at the nominal parameters.
    dt : float, optional
        Sample time [s]; None is the scenario's.

    Returns
    -------
    dict
        The fields of :class:`~polyctl.sim.results.SimulationResult`.

    Raises
    ------
    ValueError
        An unknown controller, or a ``dt`` that does not divide ``t_end``.

    Examples
    --------
    >>> from polyctl.sim.digital_loop import run_digital_physical
    >>> d = run_digital_physical(pc.scenarios.paper(t_end=1.0))
    >>> d["y"].shape, list(d["physical"])[:2]
    ((101,), ['tau', 'alpha'])
    """
    sc = check_scenario(scenario)
    if controller not in ("physical", "physical_fixed"):
        raise ValueError(f"controller must be 'physical' or 'physical_fixed', got {controller!r}")
    dt = sc.dt if dt is None else check_float(dt, "dt", "s", positive=True)
    check_sample_time(dt, sc.t_end)
    return run_loop(sc, controllers.digital_controller(controller, sc, dt), dt)

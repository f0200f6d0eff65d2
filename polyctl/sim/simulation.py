"""Closed loops built with :func:`control.interconnect`, and :func:`simulate`.

Controllers:

``"str"``
    self-tuning regulator: RLS estimator + model-following law on the estimates.
``"fixed"``
    the same law with the estimates frozen at the nominal reduction (``settings.theta0``).
``"oracle"``
    the fixed law redesigned at every change from the *true* plant's ``"dc"`` reduction: the best a
    perfect, instantaneous adaptation of this law could reach with a second-order model.

Engines: ``"sampled"`` (default, :mod:`polyctl.engine`) and ``"interconnect"``
(:func:`control.input_output_response` on :func:`closed_loop` with a stiff solver).
"""

from __future__ import annotations

import inspect
import math
import time as _time

import control as ct
import numpy as np

from .._validate import check_choice, check_float
from ..model.plant import scheduled_plant
from ..model.reduction import reduced_coefficients_numeric
from ..regulator import blocks
from ..regulator.settings import STRSettings
from .metrics import SimulationResult, tracking_metrics
from .scenario import Scenario
from .schedules import is_piecewise_constant

__all__ = ["CONTROLLERS", "ENGINES", "closed_loop", "simulate", "oracle_theta"]

CONTROLLERS = ("str", "fixed", "oracle")
ENGINES = ("sampled", "interconnect")
ORACLE_METHOD = "dc"
#: Grid [s] on which a continuously drifting schedule is sampled by the oracle.
ORACLE_DT = 0.05


def _check_scenario(sc):
    if not isinstance(sc, Scenario):
        raise TypeError(f"scenario must be a polyctl.Scenario, got {type(sc).__name__}")
    return sc


def _check_controller(controller):
    if not isinstance(controller, str) or controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; valid: {list(CONTROLLERS)}")
    return controller


class oracle_theta:
    """``t -> [a1, a2, b1, b2]`` of the true plant's reduction (picklable)."""

    def __init__(self, scenario: Scenario, method: str = ORACLE_METHOD, dt: float = ORACLE_DT):
        self.scenario = scenario
        self.method = method
        self.dt = dt
        self.steps = is_piecewise_constant(scenario.schedule)

    def __call__(self, t: float) -> np.ndarray:
        if not self.steps:
            t = math.floor(t / self.dt) * self.dt
        return reduced_coefficients_numeric(self.scenario.params_at(float(t)), self.method)


def closed_loop(scenario: Scenario, controller: str = "str", name: str = "loop"
                ) -> ct.InterconnectedSystem:
    """The closed loop of ``scenario`` as a :class:`control.InterconnectedSystem`.

    Inputs ``r`` [m] and ``noise`` [m]; outputs ``y``, ``y_model``, ``y_f`` [m], ``V``, ``V_cmd`` [V]
    and, for the STR, the estimates ``a1_hat`` ... ``b2_hat`` and the prediction error ``e``.
    Blocks are wired by signal name.
    """
    sc = _check_scenario(scenario)
    _check_controller(controller)
    st = sc.str_settings
    plant = scheduled_plant(sc.params, sc.schedule, sc.plant_modes, name="plant")
    syslist = [plant, blocks.sensor_block(st), blocks.reference_block(st)]
    outlist = ["plant.y", "reference_model.y_model", "sensor.y_f", "controller.V",
               "controller.V_cmd"]
    outputs = ["y", "y_model", "y_f", "V", "V_cmd"]
    if controller == "str":
        syslist += [blocks.estimator_block(st), blocks.controller_block(st, "adaptive")]
        outlist += [f"estimator.{n}" for n in (*blocks.THETA_NAMES, "e")]
        outputs += [*blocks.THETA_NAMES, "e"]
    elif controller == "fixed":
        syslist.append(blocks.controller_block(st, "fixed"))
    else:
        syslist.append(blocks.controller_block(st, "scheduled", theta_fn=oracle_theta(sc)))
    return ct.interconnect(syslist, inplist=["r", "noise"], inputs=["r", "noise"],
                           outlist=outlist, outputs=outputs, name=name,
                           ignore_outputs=["plant.I"])


def _initial_state(loop: ct.InterconnectedSystem, st: STRSettings) -> np.ndarray:
    x0 = np.zeros(loop.nstates)
    labels = loop.state_labels
    if "estimator_wy0" in labels or "estimator.wy0" in labels:
        sep = "." if "estimator.wy0" in labels else "_"
        start = labels.index(f"estimator{sep}wy0")
        x0[start:start + 18] = blocks.estimator_initial_state(st)
    return x0


#: Methods of :func:`scipy.integrate.solve_ivp` the interconnect engine accepts.
SOLVE_IVP_METHODS = ("BDF", "Radau", "LSODA", "RK45", "RK23", "DOP853")


def _check_interconnect_options(rtol=1e-6, atol=1e-8, method="BDF"):
    check_float(rtol, "rtol", "1", positive=True)
    check_float(atol, "atol", "scaled state units", positive=True)
    check_choice(method, "method", SOLVE_IVP_METHODS)


def _check_sampled_options(dt=None, schedule_dt=None, progress=None):
    if dt is not None:
        check_float(dt, "dt", "s", positive=True)
    if schedule_dt is not None:
        check_float(schedule_dt, "schedule_dt", "s", positive=True)
    if progress is not None and not callable(progress):
        raise TypeError(f"progress must be None or a callable wrapping an iterable (e.g. tqdm), "
                        f"got {type(progress).__name__}")


def _check_engine_options(engine: str, options: dict) -> None:
    """Unknown or bad engine options: TypeError/ValueError naming them before any work."""
    if engine == "interconnect":
        valid = list(inspect.signature(_check_interconnect_options).parameters)
    else:
        from .sampled import simulate_batch

        valid = list(inspect.signature(simulate_batch).parameters)[2:]  # after scenarios, controller
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise TypeError(f"unknown option(s) {unknown} for engine {engine!r}; valid: {valid}")
    if engine == "interconnect":
        _check_interconnect_options(**options)
    else:
        _check_sampled_options(**{k: v for k, v in options.items()
                                  if k in ("dt", "schedule_dt", "progress")})


def _P_trace(resp, labels) -> np.ndarray | None:
    """``tr P`` of the estimator from the states of an interconnect run (None without one)."""
    for sep in (".", "_"):
        names = [f"estimator{sep}P{i}{i}" for i in range(4)]
        if all(n in labels for n in names):
            return sum(resp.states[labels.index(n)] for n in names)
    return None


def _simulate_interconnect(sc: Scenario, controller: str, rtol: float = 1e-6,
                           atol: float = 1e-8, method: str = "BDF") -> dict:
    _check_interconnect_options(rtol, atol, method)
    st = sc.str_settings
    loop = closed_loop(sc, controller)
    t = np.arange(0.0, sc.t_end + 0.5 * sc.dt, max(sc.dt, 1e-2))
    r = sc.reference_samples(t)
    tn, n = sc.noise_samples()
    noise = np.interp(t, tn, n)
    x0 = _initial_state(loop, st)
    resp = ct.input_output_response(loop, t, np.vstack([r, noise]), x0,
                                    solve_ivp_method=method,
                                    solve_ivp_kwargs={"rtol": rtol, "atol": atol})
    out = {lab: resp.outputs[i] for i, lab in enumerate(loop.output_labels)}
    P_trace = None
    if controller == "str":
        theta = np.vstack([out[n] for n in blocks.THETA_NAMES])
        e = out["e"]
        P_trace = _P_trace(resp, list(loop.state_labels))
    elif controller == "fixed":
        theta = np.repeat(st.theta0[:, None], t.size, axis=1)
        e = np.zeros_like(t)
    else:
        fn = oracle_theta(sc)
        theta = np.array([fn(ti) for ti in t]).T
        e = np.zeros_like(t)
    return dict(time=t, r=r, y=out["y"], y_model=out["y_model"], V=out["V"], V_cmd=out["V_cmd"],
                y_measured=out["y_f"], theta=theta, e=e, P_trace=P_trace)


def simulate(scenario: Scenario, controller: str = "str", engine: str | None = None,
             **engine_options) -> SimulationResult:
    """Simulate one scenario in closed loop.

    Parameters
    ----------
    scenario : Scenario
    controller : {"str", "fixed", "oracle"}
    engine : {"sampled", "interconnect"} or None
        None is ``"sampled"``: the loop at the sample time ``scenario.dt`` with exact discretisation
        of every linear part. ``"interconnect"`` integrates :func:`closed_loop` with
        :func:`control.input_output_response` (BDF by default; ``method=``, ``rtol=``, ``atol=``).

    Returns
    -------
    SimulationResult
    """
    sc = _check_scenario(scenario)
    _check_controller(controller)
    engine = "sampled" if engine is None else engine
    if not isinstance(engine, str) or engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; valid: {list(ENGINES)} or None")
    _check_engine_options(engine, engine_options)
    t0 = _time.perf_counter()
    if engine == "interconnect":
        data = _simulate_interconnect(sc, controller, **engine_options)
    else:
        from .sampled import simulate_batch

        data = simulate_batch([sc], controller, **engine_options)[0]
    return finish_result(sc, controller, engine, data, _time.perf_counter() - t0)


#: Signals of an engine's output that must be finite.
_CHECKED_SIGNALS = ("y", "V", "theta", "y_model", "y_measured", "V_cmd", "e", "P_trace", "r")


def finish_result(sc: Scenario, controller: str, engine: str, data: dict, wall: float
                  ) -> SimulationResult:
    """Check a run for NaN, compute the metrics and build the :class:`SimulationResult`.

    Every signal an engine returns is checked: a non-finite value raises FloatingPointError with
    the signal's name and the first time it happens, so a run never returns NaN silently.
    """
    st = sc.str_settings
    for key in _CHECKED_SIGNALS:
        if data.get(key) is None:
            continue
        arr = np.atleast_2d(np.asarray(data[key], float))
        if not np.all(np.isfinite(arr)):
            i = int(np.argmax(~np.all(np.isfinite(arr), axis=0)))
            raise FloatingPointError(
                f"simulation of scenario {sc.name or sc!r} with controller {controller!r} "
                f"(engine {engine!r}) produced a non-finite {key} at t={data['time'][i]:.4g} s")
    t = np.asarray(data["time"])
    metrics = tracking_metrics(t, data["y"], data["y_model"], data["V"], data["theta"],
                               sc.reference_amplitude, sc.change_times, st.lower, st.upper,
                               st.v_limit, r=data.get("r"), dc_gain=sc.dc_gain_samples(t),
                               P_trace=data.get("P_trace"), p_max=st.p_max)
    return SimulationResult(reference_model=st.reference_model, metrics=metrics,
                            controller=controller, engine=engine, scenario=sc, wall_time=wall,
                            **data)

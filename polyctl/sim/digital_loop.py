"""The sampled-data loop of :class:`~polyctl.regulator.DigitalSTR` against the modal plant.

:func:`control.interconnect` refuses to mix the discrete-time controller block with a
continuous-time plant ("incompatible timebases"), so :func:`discrete_plant` gives the modal plant
discretised exactly (zero-order hold of the voltage, which the controller does hold) and
:func:`digital_closed_loop` wires the two; :func:`simulate_digital` runs the same loop as a plain
loop over :meth:`DigitalSTR.step` (the code a real-time loop runs).
"""

from __future__ import annotations

import math
import time as _time

import control as ct
import numpy as np

from .._validate import check_float
from ..discretize import foh_lsim, zoh
from ..model.params import ActuatorParams, check_params
from ..model.plant import modal_matrices
from ..regulator.digital import DigitalSTR
from .scenario import Scenario
from .simulation import finish_result

__all__ = ["discrete_plant", "digital_closed_loop", "simulate_digital"]


# -- the sampled-data loop -------------------------------------------------------------------------

class _ZOHPlant:
    """Exact ZOH discretisations of the modal plant, one per parameter set (states scaled by the
    nominal capacitance, so they keep their meaning when the parameters change)."""

    def __init__(self, nominal: ActuatorParams, n_modes: int, dt: float):
        self.nominal = nominal
        self.n = n_modes
        self.dt = dt
        self.cache = {}

    def __call__(self, p: ActuatorParams):
        key = (p.D, p.R, p.C, p.Cm)
        hit = self.cache.get(key)
        if hit is None:
            m = modal_matrices(p, self.n, remainder=True, charge_scale=self.nominal.C)
            Ad, Bd = zoh(m.A, m.B, self.dt)
            hit = (Ad, Bd[:, 0], m.Cy[0].copy())
            self.cache[key] = hit
        return hit


def _check_dt(dt, sc: Scenario) -> float:
    dt = sc.dt if dt is None else check_float(dt, "dt", "s", positive=True)
    if dt > sc.t_end / 10:
        raise ValueError(f"dt={dt!r} s must be at most t_end/10 = {sc.t_end / 10!r} s")
    return dt


def discrete_plant(nominal: ActuatorParams, dt: float, schedule=None, n_modes: int = 40,
                   name: str = "plant") -> ct.NonlinearIOSystem:
    """The modal plant sampled exactly with a zero-order hold of ``V``, as a discrete-time block.

    Input ``V`` [V], output ``y`` [m], ``dt`` [s]. ``schedule(t) -> ActuatorParams`` (optional) gives
    the true parameters; they are read at the middle of each sample for the update and at its start
    for the output.
    """
    check_params(nominal, "nominal")
    dt = check_float(dt, "dt", "s", positive=True)
    if schedule is not None and not callable(schedule):
        raise TypeError(f"schedule must be a callable t -> ActuatorParams, got "
                        f"{type(schedule).__name__}")
    zoh = _ZOHPlant(nominal, n_modes, dt)

    def params_at(t):
        p = nominal if schedule is None else schedule(t)
        if not isinstance(p, ActuatorParams):
            raise TypeError(f"schedule({t!r}) must return an ActuatorParams, got {type(p).__name__}")
        return p

    def updfcn(t, x, u, params):
        Ad, Bd, _ = zoh(params_at(t + 0.5 * dt))
        return Ad @ x + Bd * u[0]

    def outfcn(t, x, u, params):
        return np.array([zoh(params_at(t + 1e-6 * dt))[2] @ x])

    states = ["Q_C"] + [f"q{i}" for i in range(n_modes)]
    return ct.nlsys(updfcn, outfcn, inputs=["V"], outputs=["y"], states=states, dt=dt, name=name)


def _loop_arguments(scenario, dt, controller):
    """Checked ``(dt, controller)`` of a sampled-data loop; the default controller is
    ``DigitalSTR(scenario.params, dt, scenario.str_settings)``."""
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario must be a polyctl.Scenario, got {type(scenario).__name__}")
    dt = _check_dt(dt, scenario)
    if controller is None:
        controller = DigitalSTR(scenario.params, dt, scenario.str_settings)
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
    """
    dt, controller = _loop_arguments(scenario, dt, controller)
    plant = discrete_plant(scenario.params, dt, scenario.schedule, scenario.plant_modes)
    sensor = ct.summing_junction(inputs=["y", "noise"], output="y_meas", dt=dt, name="sensor")
    ctl = controller.as_block(inputs=("y_meas", "r"), name="controller")
    return ct.interconnect([plant, sensor, ctl], inplist=["r", "noise"], inputs=["r", "noise"],
                           outlist=["plant.y", "sensor.y_meas", "controller.V"],
                           outputs=["y", "y_meas", "V"], name="digital_loop", dt=dt)


def simulate_digital(scenario: Scenario, dt: float | None = None,
                     controller: DigitalSTR | None = None, dropout_mask=None,
                     schedule_dt: float = 0.05):
    """Run the sampled-data loop of :func:`digital_closed_loop` as a plain loop over
    :meth:`DigitalSTR.step`.

    Parameters
    ----------
    scenario : Scenario
    dt : float, optional
        Sample time [s]; None is ``scenario.dt``.
    controller : DigitalSTR, optional
        Default: ``DigitalSTR(scenario.params, dt, scenario.str_settings)``. It is reset first.
    dropout_mask : array of bool, optional
        One entry per sample (``round(t_end/dt) + 1``); True feeds the controller NaN there.
    schedule_dt : float
        Period [s] at which a drifting schedule is re-read (steps are read exactly at their times).

    Returns
    -------
    SimulationResult
        With ``engine="digital"``; ``P_trace`` the covariance trace at each sample.
    """
    sc = scenario
    dt, controller = _loop_arguments(sc, dt, controller)
    schedule_dt = check_float(schedule_dt, "schedule_dt", "s", positive=True)
    nsteps = int(round(sc.t_end / dt))
    t = np.arange(nsteps + 1) * dt
    if dropout_mask is None:
        mask = np.zeros(nsteps + 1, bool)
    else:
        mask = np.asarray(dropout_mask)
        if mask.dtype != bool or mask.shape != t.shape:
            raise ValueError(f"dropout_mask must be a bool array of shape {t.shape}, got "
                             f"{mask.dtype} {mask.shape}")
    t0 = _time.perf_counter()
    r = sc.reference_samples(t)
    tn, nn = sc.noise_samples()
    noise = np.interp(t, tn, nn)

    plant = _ZOHPlant(sc.params, sc.plant_modes, dt)
    every = max(1, int(round(schedule_dt / dt)))
    reread = np.zeros(nsteps + 1, bool)
    if sc.schedule is not None:
        reread[::every] = True
        for tc in sc.change_times:
            if 0 <= tc <= t[-1]:
                reread[min(nsteps, int(np.searchsorted(t, tc - 1e-9 * dt)))] = True
    Ad, Bd, cy = plant(sc.params)

    d = controller
    d.reset()
    st = d.settings
    x = np.zeros(Ad.shape[0])
    y = np.empty(nsteps + 1)
    ym = np.empty(nsteps + 1)
    V = np.empty(nsteps + 1)
    Vc = np.empty(nsteps + 1)
    e = np.empty(nsteps + 1)
    th = np.empty((4, nsteps + 1))
    tr = np.empty(nsteps + 1)
    for k in range(nsteps + 1):
        if reread[k]:
            Ad, Bd, cy = plant(sc.params_at(float(t[k]) + 0.5 * dt))
        yk = float(cy @ x)
        y[k] = yk
        meas = yk + noise[k]
        ym[k] = meas
        th[:, k] = d._theta
        tr[k] = d._P[0, 0] + d._P[1, 1] + d._P[2, 2] + d._P[3, 3]
        V[k] = vk = d.step(math.nan if mask[k] else meas, r[k])
        Vc[k] = d.last_V_cmd
        e[k] = d.last_error
        x = Ad @ x + Bd * vk
    ymodel = foh_lsim(st.reference_model, dt, r)
    data = dict(time=t, r=r, y=y, y_model=ymodel, V=V, V_cmd=Vc, y_measured=ym,
                theta=th * st.scale_vector[:, None], e=e, P_trace=tr)
    return finish_result(sc, "str" if d.adapt else "fixed", "digital", data,
                         _time.perf_counter() - t0)

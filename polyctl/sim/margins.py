"""Stability margins of the frozen loop: any instant of a run as a python-control system.

An adaptive loop is not linear time-invariant, but with its estimates *frozen* at their values at
an instant ``t`` of a run each controller of the package is a linear time-invariant law of the
reference ``r`` and the measurement ``y``. :func:`frozen_controller` builds that law from the
estimates the result recorded at ``t``, :func:`frozen_plant` the plant the scenario ran at ``t``
(with its mechanics, sensor and delay), and :func:`frozen_loop` the loop transfer function

    ``L = -K_y P``, broken at the plant input,

where ``V = K_r r + K_y y`` is the law and ``P`` the plant from the voltage ``V`` to what the
controller measures; the closed loop's characteristic equation is ``1 + L = 0`` (negative
feedback, the convention of :func:`control.stability_margins`). :func:`loop_margins` gives its
gain, phase, delay and disk margins (:func:`control.stability_margins`,
:func:`control.disk_margins`), :func:`margins` those at a grid of instants of a run,
:func:`polyctl.plotting.margins_plot` plots them, and :func:`margins_table` tabulates them for each
controller on each lab effect of :func:`polyctl.sim.studies.lab_effects`.

Time base. A run of a sampled engine (``"sampled"``, ``"digital"``) gives a discrete-time loop
at its sample time: the plant sampled exactly with the zero-order hold of the voltage and the
delay as ``z^-n`` (exact), the regulator's own discrete law. A run of ``"interconnect"`` gives a
continuous-time loop with the continuous law and the delay as the same Pade approximant the
engine integrates (:data:`polyctl.sim.loops.PADE_ORDER`).

The laws, with the estimates frozen (unsaturated: the voltage limit, the supervisor's fallback,
the outlier gate and dropouts are outside a linear analysis):

- ``"str"``, ``"fixed"`` (:func:`polyctl.regulator.kernels.control_output`,
  :func:`~polyctl.regulator.kernels.control_step`): ``B_hat(s) V = B_m(s) r - (A_m(s) -
  A_hat(s)) y_f`` with ``y_f`` the output low-pass of the measurement, ``b1_hat``, ``b2_hat``
  floored as the kernels floor them. Continuous: the filter ``V = (x_c + u1)/b1_hat``,
  ``dx_c/dt = u2 - b2_hat V``. Sampled: ``y_f`` by the exact first-order hold of the low-pass,
  ``x_c`` by the exact step of ``dx_c/dt = -(b2_hat/b1_hat) x_c + ...`` with ``r`` and ``y_f``
  held, ``V`` from this sample's ``y`` (no computational delay: :func:`~polyctl.sim.digital_loop.run_loop`
  applies ``V_k`` on ``[t_k, t_k+1)``).
- ``"physical"``, ``"physical_fixed"``, ``"physical_oracle"``
  (:mod:`polyctl.regulator.physical`): ``V = alpha (dy_d/dt - lam (y_c - y_d)) + beta w(y_c)``
  with ``y_d = G_m r``, ``y_c = y_d + LP(y - y_d)`` and ``w = y_c / (1 + r_N + sum_n k/(s +
  p_n))`` (the w-filter). With ``alpha, beta, tau, kappa`` frozen the law is linear and
  time-invariant (no linearisation is needed): the continuous form is that transfer function;
  the sampled form (:func:`~polyctl.regulator.physical.sampled_step`, TR-BDF2 w-filter, exact
  FOH steps of ``G_m`` and ``LP``, extrapolated ``w`` and ``y_d``) is a linear map of its state
  and inputs, whose matrices are read from the kernel itself, one unit input at a time (exact to
  rounding: :func:`frozen_controller` checks the map is linear).

The feedback part of the physical law is ``K_y = -(alpha lam - beta W(s)) LP(s)``: the
``beta W`` term is positive feedback that cancels the plant's own ``beta/(1 + g)``. On an exact
model (and without the low-pass) ``1 + L = alpha (s + lam) / (alpha s + beta W(s))``; but extra
dynamics the model lacks (a bender mode, a delay) meet a loop gain of ``alpha lam`` [V/m] at every
frequency above ``lam``: this is why it breaks first.

Examples
--------
>>> res = pc.simulate(pc.scenarios.paper(t_end=2.0, change_at=1.0), controller="fixed")
>>> m = pc.sim.margins.loop_margins(pc.sim.margins.frozen_loop(res, 1.0))
>>> m.stable, m.gm_db > 6.0, m.pm_deg > 30.0
(True, True, True)
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import NamedTuple

import control as ct
import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from .._validate import check_float
from ..discretize import foh
from ..model.params import ActuatorParams
from ..model.plant import modal_plant
from ..regulator import kernels as K
from ..regulator import physical as phys
from ..regulator.settings import STRSettings
from .loops import PADE_ORDER
from .scenario import Scenario, physical_settings
from .simulation import simulate
from .studies import LAB_EFFECT_NAMES, ScenarioTable, lab_effects

__all__ = ["MARGIN_CONTROLLERS", "Margins", "MarginSeries", "MarginsTable", "frozen_controller",
           "frozen_plant", "frozen_loop", "frozen_closed_loop", "loop_margins", "margins",
           "margins_table", "TABLE_CONTROLLERS"]

#: Controllers whose frozen law :func:`frozen_controller` builds.
MARGIN_CONTROLLERS = ("str", "fixed", "physical", "physical_fixed", "physical_oracle")

#: Controllers of :func:`margins_table` by default.
TABLE_CONTROLLERS = ("str", "fixed", "physical")

_STR_LAWS = ("str", "fixed")
_SAMPLED_ENGINES = ("sampled", "digital")
#: Frequencies per decade of the grids of the margins: against 400 per decade, the margins of
#: every controller on every lab effect agree to 0.02 dB, 0.3 deg and 0.002 of the disk margin
#: (the largest: the phase margin where a 2 Hz mode's peak crosses 0 dB), at a quarter of the
#: cost.
_PER_DECADE = 100
#: Lowest frequency [rad/s] of the grids: far below the reference model's 1.5 rad/s and the
#: plant's dominant pole (0.38 rad/s for Table 1).
_W_MIN = 1e-3
#: Highest frequency [rad/s] of a continuous-time grid.
_W_MAX = 1e5


class Margins(NamedTuple):
    """Margins of one loop transfer function ``L`` (negative feedback, ``1 + L = 0``).

    Parameters
    ----------
    gm_db : float
        Gain margin [dB]: the smallest gain change ``|20 log10 |L||`` at a phase crossover
        (:func:`control.stability_margins`), positive for a stable closed loop and negative for
        an unstable one; ``inf`` without a phase crossover.
    pm_deg : float
        Phase margin [deg]: the smallest ``|180 + arg L|`` at a gain crossover, with the same
        sign; ``inf`` without a gain crossover.
    delay_margin : float
        Extra delay [s] at the plant input that the loop takes before it is unstable:
        ``pm / w_gc`` (``pm`` in rad); 0 for an unstable loop, ``inf`` without a gain
        crossover. For a discrete-time loop a delay of whole samples only exists, the
        largest tolerated is ``floor(delay_margin / dt)`` samples.
    disk_margin : float
        Balanced disk margin ``alpha`` [1] (:func:`control.disk_margins`, skew 0): the loop stays
        stable for any simultaneous gain and phase change inside the disk of radius
        ``alpha``; 0 when the closed loop is unstable.
    disk_freq : float
        Frequency [rad/s] of the smallest disk margin.
    disk_gm_db, disk_pm_deg : float
        The disk-based gain [dB] and phase [deg] margins of that disk.
    wgc, wpc : float
        Gain- and phase-crossover frequencies [rad/s] (NaN where there is none).
    stable : bool
        Whether the closed loop ``1/(1 + L)`` is stable (its poles, not the margins).

    Examples
    --------
    >>> import control as ct
    >>> m = loop_margins(ct.tf([2.0], [1.0, 1.0]) * ct.tf([1.0], [1.0, 1.0]))
    >>> m.stable, m.gm_db, round(m.pm_deg, 1)
    (True, inf, 90.0)
    """

    gm_db: float
    pm_deg: float
    delay_margin: float
    disk_margin: float
    disk_freq: float
    disk_gm_db: float
    disk_pm_deg: float
    wgc: float
    wpc: float
    stable: bool


# -- the plant ---------------------------------------------------------------------------------------

def _params_at(sc: Scenario, t: float) -> ActuatorParams:
    sched = sc.plant_schedule
    p = sc.params if sched is None else sched(t)
    if not isinstance(p, ActuatorParams):
        raise TypeError(f"the scenario's plant at t={t!r} s is a {type(p).__name__}, not an "
                        f"ActuatorParams; the frozen loop needs a linear plant")
    return p


def frozen_plant(scenario: Scenario, t: float = 0.0, dt: float | None = None,
                 pade_order: int = PADE_ORDER) -> ct.StateSpace:
    """The scenario's plant at ``t``, from the voltage to what the controller measures.

    The modal plant at the parameters of the schedule at ``t`` (the held level the engines run;
    :attr:`Scenario.plant_schedule <polyctl.Scenario.plant_schedule>`) with
    ``scenario.plant_modes`` modes, or the scenario's own ``plant``; then the ``mechanics`` and
    the ``sensor`` in series, and the ``delay``.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    t : float
        Time [s], >= 0.
    dt : float, optional
        Sample time [s]: the plant sampled exactly with a zero-order hold of ``V`` and the delay
        as ``z^-n`` (``n = delay/dt``, whole samples). None: continuous time, the delay as a
        Pade approximant of order ``pade_order``.
    pade_order : int
        Order of the Pade approximant of the delay (continuous time only).

    Returns
    -------
    control.StateSpace
        Input ``V`` [V], output ``y`` [m] (the measurement, without noise).

    Raises
    ------
    TypeError
        ``scenario`` is not a Scenario, or its plant at ``t`` is not linear.
    ValueError
        A negative ``t``, a ``dt`` that is not > 0, or a delay of no whole number of samples.

    Examples
    --------
    >>> sc = pc.scenarios.paper(delay=0.03)
    >>> P = frozen_plant(sc, 0.0, dt=0.01)
    >>> P.dt, P.nstates == sc.plant_modes + 1 + 3
    (0.01, True)
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario must be a Scenario, got {type(scenario).__name__}")
    t = check_float(t, "t", "s", nonnegative=True)
    if scenario.plant is not None:
        G = ct.ss(scenario.plant)
        if G.isdtime(strict=True):
            raise TypeError("frozen_plant needs a continuous-time plant (the scenario's plant "
                            f"has dt={G.dt!r})")
    else:
        G = modal_plant(_params_at(scenario, t), n_modes=scenario.plant_modes)[0, 0]
    G = ct.ss(G.A, G.B, G.C, G.D)
    for extra in (scenario.mechanics, scenario.sensor):
        if extra is not None:
            G = ct.series(G, ct.ss(extra))
    if dt is None:
        if scenario.delay > 0:
            num, den = ct.pade(scenario.delay, pade_order)
            G = ct.series(ct.ss(ct.tf(num, den)), G)
        return ct.ss(G.A, G.B, G.C, G.D, inputs="V", outputs="y", name="plant")
    dt = check_float(dt, "dt", "s", positive=True)
    Gd = ct.c2d(G, dt, method="zoh")
    n = scenario.delay_samples(dt)
    if n:
        shift = ct.ss(np.eye(n, k=-1), np.eye(n, 1), np.eye(1, n, k=n - 1), 0.0, dt)
        Gd = ct.series(shift, Gd)
    return ct.ss(Gd.A, Gd.B, Gd.C, Gd.D, dt, inputs="V", outputs="y", name="plant")


# -- the laws ----------------------------------------------------------------------------------------

def _sample(result, t: float) -> int:
    time = np.asarray(result.time)
    t = check_float(t, "t", "s", nonnegative=True)
    if t > time[-1] + 1e-9 * max(1.0, time[-1]):
        raise ValueError(f"t={t!r} s is after the end of the run ({time[-1]!r} s)")
    return int(np.clip(np.searchsorted(time, t + 1e-9 * max(1.0, t), side="right") - 1,
                       0, time.size - 1))


def _time_base(result) -> float | None:
    if result.engine in _SAMPLED_ENGINES:
        return float(result.time[1] - result.time[0])
    if result.engine == "interconnect":
        return None
    raise ValueError(f"the run's engine {result.engine!r} is none of "
                     f"{list(_SAMPLED_ENGINES) + ['interconnect']}")


def _str_law(st: STRSettings, theta_si: np.ndarray, dt: float | None) -> ct.StateSpace:
    """The frozen model-following law in the scaled units of the kernels, inputs ``[r, y]`` [m]."""
    ys = st.y_scale
    th = np.asarray(theta_si, float) / st.scale_vector
    (a1m, a2m), (b1m, b2m) = st.model_coefficients
    b1_min, b2_min = st.law_floors
    b1 = float(K.signed_floor(th[2], b1_min))
    b2 = float(K.signed_floor(th[3], b2_min))
    c1, c2 = a1m - th[0], a2m - th[1]
    wc = float(st.lowpass_cutoff)
    lowpass = math.isfinite(wc)
    # states: [lp, y_prev] of the output low-pass (sampled) or [lp] (continuous), then x_c
    if dt is None:
        if lowpass:   # y_f = lp, lp' = wc (y - lp); V = (x_c + b1m r - c1 lp) / b1
            CV = np.array([[-c1 / b1, 1.0 / b1]])
            DV = np.array([[b1m / b1, 0.0]])
            A = np.array([[-wc, 0.0], [0.0, 0.0]])
            B = np.array([[0.0, wc], [0.0, 0.0]])
            A[1] = [-c2, 0.0] - b2 * CV[0]
            B[1] = [b2m, 0.0] - b2 * DV[0]
        else:
            CV = np.array([[1.0 / b1]])
            DV = np.array([[b1m / b1, -c1 / b1]])
            A = -b2 * CV
            B = np.array([[b2m, -c2]]) - b2 * DV
        return ct.ss(A, B / ys, CV, DV / ys)
    q = b2 / b1
    hold = -math.expm1(-q * dt) / q   # length of the exact step (control_step)
    if lowpass:
        Phi, G0, G1 = foh([[-wc]], [[wc]], dt)
        f, gp, gn = float(Phi[0, 0]), float(G0[0]), float(G1[0])
        Cf, Df = np.array([f, gp, 0.0]), np.array([0.0, gn])   # y_f = f lp + gp y_prev + gn y
        CV = (np.array([0.0, 0.0, 1.0]) - c1 * Cf) / b1
        DV = (np.array([b1m, 0.0]) - c1 * Df) / b1
        A = np.vstack([Cf, [0.0, 0.0, 0.0],
                       np.array([0.0, 0.0, 1.0]) + hold * (-c2 * Cf - b2 * CV)])
        B = np.vstack([Df, [0.0, 1.0], hold * (np.array([b2m, 0.0]) - c2 * Df - b2 * DV)])
    else:
        CV = np.array([1.0 / b1])
        DV = np.array([b1m, -c1]) / b1
        A = np.array([[1.0 - hold * b2 / b1]])
        B = hold * (np.array([[b2m, -c2]]) - b2 * DV[None, :])
    return ct.ss(A, B / ys, CV[None, :], DV[None, :] / ys, dt)


def _physical_theta(result, k: int) -> np.ndarray:
    h = result.physical
    if not h or not all(n in h for n in phys.PARAMETER_NAMES):
        raise ValueError(f"the run of {result.controller!r} recorded no physical estimates "
                         f"(result.physical['alpha'] ...)")
    return np.log([float(np.asarray(h[n])[k]) for n in phys.PARAMETER_NAMES])


def _physical_continuous(st, theta) -> ct.StateSpace:
    """``V = alpha (y_d' - lam (y_c - y_d)) + beta W y_c``, ``y_c = y_d + LP(y - y_d)``."""
    alpha, beta, tau, kappa = np.exp(theta)
    pn = st.mode_constants / tau
    k = 2.0 * kappa / tau
    rN = kappa * st.remainder_fraction
    # W = 1/(1 + r_N + sum_n k/(s + p_n)), the w-filter of the kernel:
    # z' = -diag(p) z + k w, w = (y_c - sum z)/(1 + r_N)
    one = np.ones((pn.size, 1))
    Aw = -np.diag(pn) - (k / (1.0 + rN)) * one @ one.T
    W = ct.ss(Aw, (k / (1.0 + rN)) * one, -one.T / (1.0 + rN), [[1.0 / (1.0 + rN)]])
    A, b = st.model_matrices
    Gm = ct.ss(A, b[:, None], np.eye(2), np.zeros((2, 1)))     # r -> [y_d, y_d']
    wc = st.lowpass_cutoff
    LP = ct.ss(ct.tf([wc], [1.0, wc])) if math.isfinite(wc) else ct.ss([], [], [], [[1.0]])
    # V = alpha y_d' + alpha lam y_d + Kc y_c,  Kc = beta W - alpha lam,  y_c = (1 - LP) y_d + LP y
    Kc = beta * W - alpha * st.lam
    Kr = alpha * Gm[1, 0] + alpha * st.lam * Gm[0, 0] + Kc * (1 - LP) * Gm[0, 0]
    return _hstack(Kr, Kc * LP)


def _hstack(Kr, Ky) -> ct.StateSpace:
    """``[Kr, Ky]``: one output, two inputs."""
    a, b = ct.ss(Kr), ct.ss(Ky)
    A = np.block([[a.A, np.zeros((a.nstates, b.nstates))],
                  [np.zeros((b.nstates, a.nstates)), b.A]])
    B = np.block([[a.B, np.zeros((a.nstates, 1))], [np.zeros((b.nstates, 1)), b.B]])
    C = np.hstack([a.C, b.C])
    D = np.hstack([a.D, b.D])
    return ct.ss(A, B, C, D, a.dt)


def _physical_sampled(st, theta, dt) -> ct.StateSpace:
    """The matrices of :func:`~polyctl.regulator.physical.sampled_step` with frozen estimates,
    read one unit input at a time on the states the voltage depends on."""
    st = st.replace(adapt=False, v_limit=None, dead_zone=0.0)
    L = phys.layout(st.n_modes)
    mem = L["mem"].start
    idx = np.r_[0, 1, np.arange(L["z"].start, L["z"].stop), L["lp"].start, mem, mem + 2,
                mem + 3, mem + 5]
    base = phys.with_parameters(phys.initial_state(st), theta, st)
    base[mem + 4] = 1.0   # started: past the first sample
    n = idx.size
    # rows: each state of idx at 1, r at 1, y at 1, nothing (the offset: zero for a linear
    # map), and a combination of all (the check of linearity)
    X = np.repeat(base[None, :], n + 4, axis=0)
    X[np.arange(n), idx] += 1.0
    mix = np.linspace(0.5, 1.5, n)
    X[n + 3, idx] += mix
    r = np.zeros(n + 4)
    y = np.zeros(n + 4)
    r[n], y[n + 1] = 1.0, 1.0
    r[n + 3], y[n + 3] = 0.7, -0.3
    xn, V = phys.sampled_step(X, r, y, dt, st)
    out = np.hstack([xn[:, idx], V[:, None]])
    out = out - out[n + 2]
    M = out[:n + 2].T                      # [[A, B], [C, D]]
    want = M @ np.r_[mix, 0.7, -0.3]
    scale = np.abs(M) @ np.r_[mix, 0.7, 0.3] + np.abs(out[n + 2]).max()
    if not np.all(np.abs(out[n + 3] - want) <= 1e-9 * (scale + 1e-300)):
        raise RuntimeError("the physical controller's sampled step is not linear in its state "
                           "with frozen estimates")
    A, B, C, D = M[:n, :n], M[:n, n:], M[n:, :n], M[n:, n:]
    return ct.ss(A, B, C, D, dt)


def frozen_controller(result, t: float) -> ct.StateSpace:
    """The controller of a run at ``t`` with its estimates frozen: ``V = K_r r + K_y y``.

    The estimates are those the law used at the last sample at or before ``t``
    (``result.theta`` for ``"str"``/``"fixed"``, ``result.physical`` for the physical
    controllers); the settings are the scenario's (:attr:`Scenario.str_settings
    <polyctl.Scenario.str_settings>`, :func:`~polyctl.sim.scenario.physical_settings`). The law
    is the unsaturated one (module docstring). A ``UserWarning`` says so when the run's
    supervisor had switched to its fallback law by ``t`` (``result.events``): what ran then is
    not this law.

    Parameters
    ----------
    result : SimulationResult
        A run of one of :data:`MARGIN_CONTROLLERS` on any engine.
    t : float
        Time [s] within the run.

    Returns
    -------
    control.StateSpace
        Inputs ``r``, ``y`` (the measurement) [m], output ``V`` [V]; discrete-time at the run's
        sample time for the sampled engines, continuous for ``"interconnect"``.

    Raises
    ------
    ValueError
        A controller that is none of :data:`MARGIN_CONTROLLERS`, ``t`` outside the run, an
        unknown engine, or a run without its estimates.

    Examples
    --------
    >>> res = pc.simulate(pc.scenarios.paper(t_end=1.0), controller="fixed")
    >>> Kc = frozen_controller(res, 0.5)
    >>> Kc.input_labels, Kc.output_labels, Kc.dt
    (['r', 'y'], ['V'], 0.01)
    """
    controller = getattr(result, "controller", None)
    if controller not in MARGIN_CONTROLLERS:
        raise ValueError(f"frozen_controller builds the laws of {list(MARGIN_CONTROLLERS)}, got "
                         f"a run of {controller!r}")
    sc = result.scenario
    if not isinstance(sc, Scenario):
        raise ValueError("the result carries no scenario (result.scenario)")
    k = _sample(result, t)
    dt = _time_base(result)
    took = [e[0] for e in getattr(result, "events", ()) if e[1] == "fallback" and e[0] <= t]
    if took:
        warnings.warn(f"the supervisor's fallback law ran from {took[0]:.3g} s of this run; the "
                      f"frozen loop at t={t!r} s is the controller's own law at its estimates "
                      f"(run with supervisor=False to analyse the law as it ran)",
                      UserWarning, stacklevel=2)
    if controller in _STR_LAWS:
        if result.theta is None:
            raise ValueError(f"the run of {controller!r} recorded no estimates (result.theta)")
        Kc = _str_law(sc.str_settings, result.theta[:, k], dt)
    else:
        st = physical_settings(sc, controller)
        theta = _physical_theta(result, k)
        Kc = _physical_continuous(st, theta) if dt is None else _physical_sampled(st, theta, dt)
    return ct.ss(Kc.A, Kc.B, Kc.C, Kc.D, Kc.dt, inputs=["r", "y"], outputs="V",
                 name="controller")


def frozen_loop(result, t: float) -> ct.StateSpace:
    """The loop transfer function ``L = -K_y P`` of a run at ``t``, broken at the plant input.

    ``K_y`` is the feedback part of :func:`frozen_controller` and ``P`` the
    :func:`frozen_plant` at ``t`` on the run's time base: the signal cut is the voltage ``V``,
    and the closed loop is stable when ``1 + L`` has no zeros outside the stability region (the
    negative-feedback convention of :func:`control.stability_margins`).

    Parameters
    ----------
    result : SimulationResult
        A run of one of :data:`MARGIN_CONTROLLERS`.
    t : float
        Time [s] within the run.

    Returns
    -------
    control.StateSpace
        ``L``, input ``u`` (the voltage injected at the cut) [V], output ``V`` (the voltage the
        law returns) [V]; discrete-time at the run's sample time for the sampled engines.

    Raises
    ------
    ValueError
        As :func:`frozen_controller`.

    Examples
    --------
    >>> res = pc.simulate(pc.scenarios.paper(t_end=1.0), controller="fixed")
    >>> L = frozen_loop(res, 0.5)
    >>> L.dt, L.ninputs, L.noutputs
    (0.01, 1, 1)
    """
    Kc = frozen_controller(result, t)
    P = frozen_plant(result.scenario, t, _time_base(result))
    Ly = ct.series(P, -Kc[0, 1])
    return ct.ss(Ly.A, Ly.B, Ly.C, Ly.D, Ly.dt, inputs="u", outputs="V", name="loop")


def frozen_closed_loop(result, t: float) -> ct.StateSpace:
    """The closed loop of a run at ``t`` with its estimates frozen: ``r -> y`` and ``V``.

    Parameters
    ----------
    result : SimulationResult
        A run of one of :data:`MARGIN_CONTROLLERS`.
    t : float
        Time [s] within the run.

    Returns
    -------
    control.StateSpace
        Input ``r`` [m], outputs ``y`` (the measurement) [m] and ``V`` [V].

    Raises
    ------
    ValueError
        As :func:`frozen_controller`.

    Examples
    --------
    >>> import control as ct
    >>> res = pc.simulate(pc.scenarios.paper(t_end=1.0), controller="fixed")
    >>> T = frozen_closed_loop(res, 0.5)
    >>> T.output_labels, round(float(np.ravel(ct.dcgain(T))[0]), 3)  # the fixed law's offset
    (['y', 'V'], 1.069)
    """
    Kc = frozen_controller(result, t)
    P = frozen_plant(result.scenario, t, _time_base(result))
    T = ct.interconnect([Kc, P], inplist=["controller.r"], inputs="r",
                        outlist=["plant.y", "controller.V"], outputs=["y", "V"],
                        connections=[["controller.y", "plant.y"], ["plant.V", "controller.V"]],
                        name="frozen_loop", dt=Kc.dt)
    return ct.ss(T)


# -- margins -----------------------------------------------------------------------------------------

def _grid(dt: float | None) -> np.ndarray:
    hi = _W_MAX if dt is None else 0.999 * math.pi / dt
    n = int(math.ceil(_PER_DECADE * math.log10(hi / _W_MIN))) + 1
    return np.logspace(math.log10(_W_MIN), math.log10(hi), n)


def _closed_loop_stable(L) -> bool:
    poles = ct.ss(L).feedback(1).poles()
    if not poles.size:
        return True
    if L.isdtime(strict=True):
        return bool(np.max(np.abs(poles)) < 1.0)
    return bool(np.max(poles.real) < 0.0)


def _response(L, w: np.ndarray) -> np.ndarray:
    """``L`` at ``s = j w`` (or ``z = exp(j w dt)``): ``A`` balanced (an exact diagonal
    similarity: the modal plant in SI units has entries from 1e-3 to 1e14, and the Schur form of
    the unbalanced matrix loses every digit), brought to its complex Schur form ``T`` once, then
    a back substitution of ``(s I - T) x = b`` vectorised over the grid."""
    S = ct.ss(L)
    A, B, C, D = (np.asarray(M, float) for M in (S.A, S.B, S.C, S.D))
    s = np.exp(1j * w * S.dt) if S.isdtime(strict=True) else 1j * w
    if not A.size:
        return np.full(w.shape, D[0, 0], complex)
    Ab, Tb = scipy.linalg.matrix_balance(A)
    T, Z = scipy.linalg.schur(Ab, output="complex")
    b = Z.conj().T @ np.linalg.solve(Tb, B[:, 0])
    c = (C[0] @ Tb) @ Z
    n = A.shape[0]
    x = np.empty((n, s.size), complex)
    for i in range(n - 1, -1, -1):
        x[i] = (b[i] + T[i, i + 1:] @ x[i + 1:]) / (s - T[i, i])
    return c @ x + D[0, 0]


def loop_margins(L) -> Margins:
    """Gain, phase, delay and disk margins of a SISO loop transfer function ``L``.

    ``L`` is evaluated on a grid (100 points per decade from 1e-3 rad/s to 1e5 rad/s, or to
    0.999 of the Nyquist frequency ``pi/dt`` for a discrete-time ``L``); the crossings come from
    :func:`control.stability_margins` on that frequency response (``returnall=True``: a
    high-order modal plant is better conditioned as a frequency response than as polynomials).
    Every margin is the smallest change that takes the loop across the stability boundary,
    with the sign of the loop's state: positive for a stable closed loop, negative for an
    unstable one (the change that would stabilise it). So ``gm_db`` is the smallest
    ``|20 log10 |L||`` over the phase crossovers, ``pm_deg`` the smallest ``|180 + arg L|``
    (wrapped to ``[-180, 180]``) over the gain crossovers, and a lightly damped mode whose peak
    crosses 0 dB with the loop still stable gives a positive margin there, not a
    ``-146 deg``. The delay margin is the smallest ``(180 + arg L mod 360) / w`` over the gain
    crossovers. The disk margin is the balanced one of :func:`control.disk_margins` (skew 0;
    ``1/|S - 1/2|`` for a SISO loop): located on the grid, then evaluated by
    :func:`control.disk_margins` at that frequency. Stability is that of the poles of
    ``1/(1 + L)``.

    Parameters
    ----------
    L : control.StateSpace or control.TransferFunction
        SISO loop transfer function (negative feedback).

    Returns
    -------
    Margins
        The margins (see :class:`Margins`).

    Raises
    ------
    TypeError
        ``L`` is not a python-control LTI system.
    ValueError
        ``L`` is not SISO.

    Examples
    --------
    >>> import control as ct
    >>> m = loop_margins(ct.tf([4.0], [1.0, 2.0, 1.0]) * ct.tf(*ct.pade(1.0, 4)))
    >>> m.stable, m.gm_db < 0, m.pm_deg < 0, m.disk_margin
    (False, True, True, 0.0)
    """
    if not isinstance(L, (ct.StateSpace, ct.TransferFunction)):
        raise TypeError(f"L must be a python-control StateSpace or TransferFunction, got "
                        f"{type(L).__name__}")
    if L.ninputs != 1 or L.noutputs != 1:
        raise ValueError(f"L must be SISO, got {L.ninputs} inputs and {L.noutputs} outputs")
    dt = L.dt if L.isdtime(strict=True) else None
    w = _grid(dt)
    H = _response(L, w)
    stable = _closed_loop_stable(L)
    sign = 1.0 if stable else -1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # notes of the FRD's interpolation
        gm, pm, _, wpc, wgc, _ = ct.stability_margins(ct.frd(H, w), returnall=True)
    gm, pm, wpc, wgc = (np.atleast_1d(np.asarray(v, float)) for v in (gm, pm, wpc, wgc))
    ok = np.isfinite(gm) & (gm > 0)
    gm, wpc = gm[ok], wpc[ok]
    if gm.size:
        g_db = np.abs(20.0 * np.log10(gm))
        i = int(np.argmin(g_db))
        gm_db, wpc_i = sign * float(g_db[i]), float(wpc[i])
    else:
        gm_db, wpc_i = math.inf, math.nan
    ok = np.isfinite(pm) & np.isfinite(wgc) & (wgc > 0)
    pm, wgc = pm[ok], wgc[ok]
    if pm.size:
        wrapped = (pm + 180.0) % 360.0 - 180.0
        i = int(np.argmin(np.abs(wrapped)))
        pm_deg, wgc_i = sign * float(abs(wrapped[i])), float(wgc[i])
        delay = float(np.min(np.radians(pm % 360.0) / wgc)) if stable else 0.0
    else:
        pm_deg, wgc_i, delay = math.inf, math.nan, math.inf
    dm_grid = 1.0 / np.abs(1.0 / (1.0 + H) - 0.5)
    j = int(np.argmin(dm_grid))
    dm, dgm, dpm = (float(np.ravel(v)[0]) for v in
                    ct.disk_margins(ct.ss(L), np.array([w[j]]), skew=0.0, returnall=True))
    if not stable:
        dm = dgm = dpm = 0.0
    return Margins(gm_db=gm_db, pm_deg=pm_deg, delay_margin=delay, disk_margin=dm,
                   disk_freq=float(w[j]), disk_gm_db=dgm, disk_pm_deg=dpm, wgc=wgc_i,
                   wpc=wpc_i, stable=stable)


class MarginSeries(dict):
    """Margins of a run at a grid of instants: one array per field of :class:`Margins`, and
    ``time`` [s]; what :func:`polyctl.plotting.margins_plot` plots.

    Examples
    --------
    >>> s = MarginSeries(time=np.array([0.0, 1.0]), gm_db=np.array([10.0, -2.0]))
    >>> s.unstable_times().tolist()
    [1.0]
    """

    def unstable_times(self) -> np.ndarray:
        """The instants whose frozen loop is unstable (gain margin below 0 dB or, where
        recorded, ``stable`` False).

        Returns
        -------
        numpy.ndarray
            Times [s].
        """
        bad = np.asarray(self["gm_db"]) < 0.0
        if "stable" in self:
            bad = bad | ~np.asarray(self["stable"], bool)
        return np.asarray(self["time"])[bad]


def margins(result, times: ArrayLike | None = None) -> MarginSeries:
    """The margins of the frozen loop of a run at a grid of instants (:func:`loop_margins` of
    :func:`frozen_loop`).

    Parameters
    ----------
    result : SimulationResult
        A run of one of :data:`MARGIN_CONTROLLERS`.
    times : array_like, optional
        Instants [s] within the run; None is 61 instants evenly from 0 to the end.

    Returns
    -------
    MarginSeries
        ``time`` [s], ``gm_db`` [dB], ``pm_deg`` [deg], ``delay_margin`` [s], ``disk_margin``
        [1], ``disk_freq`` [rad/s], ``disk_gm_db`` [dB], ``disk_pm_deg`` [deg], ``wgc``,
        ``wpc`` [rad/s] and ``stable`` (bool), one entry per instant.

    Raises
    ------
    ValueError
        As :func:`frozen_controller`, or no instant.

    Examples
    --------
    >>> res = pc.simulate(pc.scenarios.paper(t_end=2.0, change_at=1.0), controller="fixed")
    >>> s = margins(res, [0.0, 2.0])
    >>> s["time"].tolist(), bool(s["stable"].all())
    ([0.0, 2.0], True)
    """
    if times is None:
        times = np.linspace(0.0, float(result.time[-1]), 61)
    times = np.atleast_1d(np.asarray(times, float))
    if times.size == 0:
        raise ValueError("times must hold at least one instant [s]")
    rows = [loop_margins(frozen_loop(result, float(t))) for t in times]
    out = MarginSeries(time=times)
    for i, name in enumerate(Margins._fields):
        out[name] = np.array([r[i] for r in rows], bool if name == "stable" else float)
    return out


# -- the table ---------------------------------------------------------------------------------------

class MarginsTable(ScenarioTable):
    """The rows of :func:`margins_table`, one dict per (scenario, controller); printable.

    Each row has ``scenario``, ``controller``, ``t`` [s] and the fields of :class:`Margins`
    (``gm_db``, ``pm_deg``, ``delay_margin``, ``disk_margin``, ``disk_freq``, ...), and
    ``run_diverged`` (what the simulation showed: the run's ``diverged`` metric, or it raised)
    with ``failure`` (the error of a run that raised, else ``""``; its margins are NaN).

    Examples
    --------
    >>> t = MarginsTable([dict(scenario="ideal", controller="str", gm_db=12.0, pm_deg=60.0,
    ...                        disk_margin=0.8, stable=True, run_diverged=False, failure="")])
    >>> print(t)
    effect  str
    ------  -----------------------
    ideal   12.0 dB  60.0 deg  0.80
    """

    def times(self) -> list[float]:
        """The instants [s] of the margins, in the order of the rows.

        Returns
        -------
        list of float
            Times [s].
        """
        return list(dict.fromkeys(r.get("t", math.nan) for r in self))

    @staticmethod
    def cell(row: dict) -> str:
        """``"GM dB  PM deg  disk margin"``, ``"unstable"`` with the gain margin, ``*`` where the
        run diverged.

        Parameters
        ----------
        row : dict
            A row.

        Returns
        -------
        str
            The cell.
        """
        if row.get("failure"):
            return "run raised"
        mark = " *" if row.get("run_diverged") else ""

        def num(v, unit, fmt):
            return ("inf" if math.isinf(v) else format(v, fmt)) + unit

        if not row["stable"]:
            return f"unstable (GM {num(row['gm_db'], ' dB', '.1f')}){mark}"
        return (f"{num(row['gm_db'], ' dB', '.1f')}  {num(row['pm_deg'], ' deg', '.1f')}  "
                f"{row['disk_margin']:.2f}{mark}")

    def _grid(self):
        ctrls, times = self.controllers(), self.times()
        cols = [(c, t) for t in times for c in ctrls]
        head = ["effect"] + [c if len(times) == 1 else f"{c} at {t:g} s" for c, t in cols]
        body = [[s] + [self.cell(self.row(s, c, None if len(times) == 1 else t))
                       for c, t in cols] for s in self.scenarios()]
        return head, body

    def __str__(self) -> str:
        head, body = self._grid()
        w = [max(len(r[i]) for r in [head] + body) for i in range(len(head))]
        return "\n".join("  ".join(x.ljust(w[i]) for i, x in enumerate(r)).rstrip()
                         for r in [head, ["-" * n for n in w]] + body)

    def to_markdown(self) -> str:
        """The table as markdown, one line per effect, one column per controller.

        Returns
        -------
        str
            The markdown table.
        """
        head, body = self._grid()
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in body])


def margins_table(controllers: Sequence[str] = TABLE_CONTROLLERS,
                  t: float | Sequence[float] = 15.0,
                  names: Sequence[str] | None = None, t_end: float = 30.0,
                  **kw) -> MarginsTable:
    """The margins of each controller's frozen loop on each lab effect, with what the run did.

    Runs each scenario of :func:`polyctl.sim.studies.lab_effects` with each controller on the
    ``"digital"`` engine with the supervisor off (``supervisor=False``: the laws as they are,
    so the estimates are the law's own and not a fallback's), then takes :func:`loop_margins`
    of :func:`frozen_loop` at ``t`` (default 15 s, where the study's error is measured, 5 s
    after the change of ``D``). ``run_diverged`` says what the simulation showed.

    Parameters
    ----------
    controllers : sequence of str
        From :data:`MARGIN_CONTROLLERS`.
    t : float or sequence of float
        Instant(s) [s] of the margins, within the run: several give one row per instant from
        the same run (0 is the design point, the initial estimates).
    names : sequence of str, optional
        Effects (:data:`~polyctl.sim.studies.LAB_EFFECT_NAMES`); None for all.
    t_end : float
        Duration of each run [s], > 15.
    **kw
        Passed to :func:`~polyctl.sim.studies.lab_effects`.

    Returns
    -------
    MarginsTable
        One row per (scenario, controller, instant).

    Raises
    ------
    ValueError
        An unknown controller or effect, ``t`` after ``t_end``.

    Examples
    --------
    >>> tab = margins_table(["fixed"], t=1.0, names=["ideal", "delay 20"], t_end=16.0)
    >>> [(r["scenario"], r["stable"], r["gm_db"] > 0) for r in tab]
    [('ideal', True, True), ('delay 20', True, True)]
    """
    controllers = list(controllers)
    if not controllers:
        raise ValueError("controllers must name at least one controller")
    bad = [c for c in controllers if c not in MARGIN_CONTROLLERS]
    if bad:
        raise ValueError(f"unknown controllers {bad}; valid: {list(MARGIN_CONTROLLERS)}")
    times = [check_float(v, "t", "s", nonnegative=True)
             for v in (list(t) if isinstance(t, (Sequence, np.ndarray)) else [t])]
    if not times or max(times) > t_end:
        raise ValueError(f"t={t!r} s must hold instants up to t_end={t_end!r} s")
    effects = lab_effects(t_end=t_end, names=names if names is not None else LAB_EFFECT_NAMES,
                          **kw)
    table = MarginsTable()
    nan = dict.fromkeys(Margins._fields, math.nan)
    for e in effects:
        for c in controllers:
            try:
                res = simulate(e.scenario, controller=c, engine="digital", supervisor=False)
            except FloatingPointError as err:
                table += [{"scenario": e.name, "controller": c, "t": ti, **nan, "stable": False,
                           "run_diverged": True, "failure": str(err)} for ti in times]
                continue
            for ti in times:
                m = loop_margins(frozen_loop(res, ti))
                table.append({"scenario": e.name, "controller": c, "t": ti, **m._asdict(),
                              "run_diverged": bool(res.metrics.get("diverged", 0.0)),
                              "failure": ""})
    return table

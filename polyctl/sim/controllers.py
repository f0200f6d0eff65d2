"""Controllers as the engines see them: a name of the built-in vocabulary, or an object.

``controller=`` of :func:`polyctl.simulate`, :func:`polyctl.sweep` and
:func:`polyctl.sim.montecarlo.monte_carlo` is one of

- a name of :data:`~polyctl.sim.loops.CONTROLLERS` (``"str"``, ``"fixed"``, ``"oracle"``,
  ``"physical"``, ...): the package's controllers, built for each scenario from its settings
  (:data:`DIGITAL_FACTORIES` for the digital engine);
- an object of the controller protocol (:mod:`polyctl.regulator.protocol`: ``dt``,
  ``step(y_measured, r) -> V``, ``reset()``), e.g. a :class:`~polyctl.regulator.DigitalSTR`, a
  :class:`~polyctl.regulator.DigitalPhysical` or your own class: the ``"digital"`` engine;
- a discrete-time python-control system (inputs ``r`` and ``y``, or one input ``e = r - y``;
  output ``V``): wrapped in :class:`~polyctl.regulator.protocol.DiscreteSystemController`, the
  ``"digital"`` engine;
- a continuous-time python-control system of the same signals: the ``"interconnect"`` engine,
  joined to the plant with :func:`control.interconnect`.

This module is the one place that knows which; the engines ask it and never name a controller.
"""

from __future__ import annotations

import copy
import math

import control as ct
import numpy as np

from .._validate import check_positive_or_inf
from ..regulator import physical as phys
from ..regulator.blocks import CONTROLLERS, PHYSICAL_CONTROLLERS, THETA_NAMES
from ..regulator.digital import DigitalPhysical, DigitalSTR
from ..regulator.oracle import OracleTheta
from ..regulator.protocol import (
    DiscreteSystemController,
    check_controller_object,
    controller_label,
    is_controller_object,
    system_inputs,
)
from ..regulator.supervisor import V_LIMIT_DEFAULT, Supervisor
from . import physical_loop, sampled
from .scenario import Scenario, physical_settings

__all__ = ["DIGITAL_FACTORIES", "check_supervisor", "supervised",
           "kind", "check", "one_controller", "default_engine", "digital_controller",
           "controller_label", "uses_str_sampling_rule", "with_regulator", "fresh",
           "sampled_batch", "interconnect_fields"]


def _str(sc: Scenario, dt: float, adapt: bool, v_limit: float | None = None,
         backend: str | None = None) -> DigitalSTR:
    # the gate's prior scale from the scenario's noise level, as the sampled engine's; a
    # supervisor's limit where the settings have none (the law then knows it: anti-windup)
    st = sc.str_settings
    vlim = v_limit if st.v_limit is None else None
    return DigitalSTR(sc.params, dt, st, adapt=adapt, noise_std=sc.noise_std, v_limit=vlim,
                      backend=backend)


def _physical(sc: Scenario, dt: float, name: str, v_limit: float | None = None,
              backend: str | None = None) -> DigitalPhysical:
    if sc.params is None:
        raise ValueError(f"controller {name!r} adapts the actuator's physical model and needs a "
                         f"scenario of the actuator (Scenario(params=...)); scenario "
                         f"{sc.name or 'scenario'!r} has a plant of its own")
    pst = physical_settings(sc, name)
    if pst.v_limit is None and v_limit is not None:
        pst = pst.replace(v_limit=v_limit)
    # pst.gate: its own, else the gate of the scenario's STR settings (physical_settings)
    return DigitalPhysical(sc.params, dt, pst, y_scale=sc.str_settings.y_scale,
                           noise_std=sc.noise_std, backend=backend)


#: The named controllers the digital engine builds: ``name -> (scenario, dt, v_limit=None,
#: backend=None) -> controller``; ``v_limit`` [V] is the supervisor's, taken where the settings
#: have no limit; ``backend`` the step's (None: numba where it is installed).
DIGITAL_FACTORIES = {
    "str": lambda sc, dt, v_limit=None, backend=None: _str(sc, dt, True, v_limit, backend),
    "fixed": lambda sc, dt, v_limit=None, backend=None: _str(sc, dt, False, v_limit, backend),
    "physical": lambda sc, dt, v_limit=None, backend=None: _physical(sc, dt, "physical",
                                                                     v_limit, backend),
    "physical_fixed": lambda sc, dt, v_limit=None, backend=None: _physical(
        sc, dt, "physical_fixed", v_limit, backend),
}


def kind(controller: object) -> str:
    """What ``controller`` is: ``"name"``, ``"object"`` (the protocol), ``"discrete"`` or
    ``"continuous"`` (a python-control system); TypeError or ValueError otherwise.

    Parameters
    ----------
    controller : object
        A name, a controller object or a python-control system.

    Returns
    -------
    str
        The kind.

    Raises
    ------
    TypeError
        Anything else.
    ValueError
        An unknown name.

    Examples
    --------
    >>> import control as ct
    >>> from polyctl.sim import controllers
    >>> controllers.kind("str"), controllers.kind(ct.tf([1.0], [1.0, 0.0], inputs="e", outputs="V"))
    ('name', 'continuous')
    """
    if isinstance(controller, str):
        if controller not in CONTROLLERS:
            raise ValueError(f"unknown controller {controller!r}; valid: {list(CONTROLLERS)}, a "
                             f"controller object (dt, step(y, r), reset()) or a python-control "
                             f"system")
        return "name"
    if isinstance(controller, ct.InputOutputSystem):
        system_inputs(controller)
        return "discrete" if controller.isdtime(strict=True) else "continuous"
    if is_controller_object(controller):
        return "object"
    check_controller_object(controller)  # names what is missing
    raise TypeError(f"controller must be a name, a controller object or a python-control "
                    f"system, got {type(controller).__name__}")


def one_controller(controller: object) -> bool:
    """Whether ``controller`` is one controller (a name, a python-control system or an object
    with ``step``) rather than a sequence of them.

    Parameters
    ----------
    controller : object
        The argument.

    Returns
    -------
    bool
        True for one controller.

    Examples
    --------
    >>> from polyctl.sim import controllers
    >>> controllers.one_controller("str"), controllers.one_controller(["str", "fixed"])
    (True, False)
    """
    return (isinstance(controller, (str, ct.InputOutputSystem))
            or callable(getattr(controller, "step", None)))


def check(controller: object) -> object:
    """``controller`` after :func:`kind` checked it (a DiscreteSystemController for a
    discrete-time python-control system).

    Parameters
    ----------
    controller : object
        See :func:`kind`.

    Returns
    -------
    object
        What the engines run.

    Examples
    --------
    >>> from polyctl.sim import controllers
    >>> controllers.check("fixed")
    'fixed'
    """
    k = kind(controller)
    if k == "discrete":
        return DiscreteSystemController(controller)
    if k == "object":
        return check_controller_object(controller)
    return controller


def default_engine(controller: object) -> str | None:
    """The engine ``engine=None`` means for ``controller``: None (the default engine) for a name,
    ``"digital"`` for an object or a discrete-time system, ``"interconnect"`` for a
    continuous-time system.

    Parameters
    ----------
    controller : object
        A checked controller (:func:`check`).

    Returns
    -------
    str or None
        The engine's name.

    Examples
    --------
    >>> from polyctl.sim import controllers
    >>> controllers.default_engine("str") is None
    True
    """
    if isinstance(controller, str):
        return None
    if isinstance(controller, ct.InputOutputSystem) and not controller.isdtime(strict=True):
        return "interconnect"
    return "digital"


def digital_controller(controller: object, scenario: Scenario, dt: float,
                       v_limit: float | None = None, backend: str | None = None):
    """The object the digital engine steps for ``controller`` on ``scenario`` at ``dt``: a
    fresh one built from the scenario for a name, the object itself otherwise (it is reset
    before the run, and holds the run's final state afterwards; :func:`polyctl.sweep` gives
    each run a copy).

    Parameters
    ----------
    controller : object
        A checked controller (:func:`check`) other than a continuous-time system.
    scenario : Scenario
        The scenario.
    dt : float
        Sample time [s].
    v_limit : float, optional
        Voltage limit [V] a named controller takes where its settings have none (the
        supervisor's); None leaves the settings as they are.
    backend : {None, "numba", "numpy"}
        A named controller's step, compiled or plain Python; None is numba where installed.

    Returns
    -------
    object
        A controller of the protocol.

    Raises
    ------
    ValueError
        A name the digital engine does not run.

    Examples
    --------
    >>> from polyctl.sim import controllers
    >>> controllers.digital_controller("fixed", pc.scenarios.paper(), 0.01).adapt
    False
    """
    if isinstance(controller, str):
        factory = DIGITAL_FACTORIES.get(controller)
        if factory is None:
            raise ValueError(f"the digital engine runs the controllers {list(DIGITAL_FACTORIES)}, "
                             f"objects of the controller protocol and discrete-time "
                             f"python-control systems; not {controller!r}")
        return factory(scenario, dt, v_limit, backend)
    return controller


def fresh(controller: object) -> object:
    """A copy of a controller object for one run of a sweep (names and python-control systems
    as they are; an object that cannot be copied as it is, reset before each run).

    Parameters
    ----------
    controller : object
        A checked controller.

    Returns
    -------
    object
        The copy.

    Examples
    --------
    >>> from polyctl.sim import controllers
    >>> d = pc.DigitalSTR(pc.ActuatorParams.paper(), 0.01)
    >>> controllers.fresh(d) is d, controllers.fresh("str")
    (False, 'str')
    """
    if isinstance(controller, (str, ct.InputOutputSystem)):
        return controller
    try:
        return copy.deepcopy(controller)
    except Exception:
        return controller


def with_regulator(controller: object, regulator: DigitalSTR) -> DigitalSTR:
    """The digital engine's ``regulator`` option: a DigitalSTR run for the name ``"str"``
    (``adapt=True``) or ``"fixed"`` (``adapt=False``).

    Parameters
    ----------
    controller : str
        ``"str"`` or ``"fixed"``.
    regulator : DigitalSTR
        The regulator to run.

    Returns
    -------
    DigitalSTR
        ``regulator``.

    Raises
    ------
    ValueError
        Another controller, or an ``adapt`` that does not match the name.

    Examples
    --------
    >>> from polyctl.sim import controllers
    >>> d = pc.DigitalSTR(pc.ActuatorParams.paper(), 0.01, adapt=False)
    >>> controllers.with_regulator("fixed", d) is d
    True
    """
    if controller not in ("str", "fixed"):
        raise ValueError(f"the regulator option is a DigitalSTR for controller='str' or "
                         f"'fixed', not {controller!r}; pass a controller object as the "
                         f"controller itself")
    if regulator.adapt != (controller == "str"):
        raise ValueError(f"controller={controller!r} but the regulator given has "
                         f"adapt={regulator.adapt!r}; use adapt=True for 'str', False for "
                         f"'fixed'")
    return regulator


def uses_str_sampling_rule(controller: object) -> bool:
    """Whether the STR's sampling rule (:func:`polyctl.sim.engines.check_sampling`) applies:
    to the package's named controllers, whose laws it was measured on.

    Parameters
    ----------
    controller : object
        A checked controller.

    Returns
    -------
    bool
        True for a name of the STR family or the physical family.

    Examples
    --------
    >>> from polyctl.sim import controllers
    >>> controllers.uses_str_sampling_rule("str"), controllers.uses_str_sampling_rule(None)
    (True, False)
    """
    return isinstance(controller, str) and (controller in ("str", "fixed", "oracle")
                                            or controller in PHYSICAL_CONTROLLERS)


# -- the named controllers on the batched and the continuous engine ------------------------------

def sampled_batch(scenarios: list[Scenario], controller: str, options: dict) -> list[dict]:
    """The sampled engine's batch of a named controller: the STR family on
    :func:`polyctl.sim.sampled.simulate_batch` (NumPy or compiled), the physical family on
    :func:`polyctl.sim.physical_loop.simulate_physical_batch` (compiled or NumPy, as the
    backend; the backends differ only in speed and rounding, never beyond 1e-12 relative).

    Parameters
    ----------
    scenarios : list of Scenario
        One batch.
    controller : str
        A name of :data:`~polyctl.sim.loops.CONTROLLERS`.
    options : dict
        The sampled engine's checked options (``dt``, ``progress``, ``backend``).

    Returns
    -------
    list of dict
        The raw signals of each run.

    Examples
    --------
    >>> from polyctl.sim import controllers
    >>> runs = controllers.sampled_batch([pc.scenarios.paper(t_end=1.0, change_at=0.5)], "fixed",
    ...                                  {"dt": None, "progress": None, "backend": "numpy"})
    >>> runs[0]["y"].shape
    (101,)
    """
    if controller in PHYSICAL_CONTROLLERS:
        return physical_loop.simulate_physical_batch(scenarios, controller, options.get("dt"),
                                                     options.get("progress"),
                                                     options.get("backend"))
    return sampled.simulate_batch(scenarios, controller, **options)


def interconnect_fields(controller: str, sc: Scenario, loop, resp, out: dict, t, x0) -> dict:
    """The result fields of a named controller's interconnect run beyond the signals: the
    estimates ``theta`` (constant for the fixed law, the true plant's reduction for the oracle,
    None for the physical family), ``e``, ``P_trace`` and the physical health series.

    Parameters
    ----------
    controller : str
        The name.
    sc : Scenario
        The scenario.
    loop : control.InterconnectedSystem
        The loop integrated.
    resp : control.TimeResponseData
        Its response.
    out : dict
        Its outputs by label.
    t : numpy.ndarray
        The output grid [s].
    x0 : numpy.ndarray
        The loop's initial state.

    Returns
    -------
    dict
        ``theta``, ``e``, ``P_trace``, ``physical``.

    Examples
    --------
    >>> import numpy as np
    >>> from polyctl.sim import controllers
    >>> sc = pc.scenarios.paper(t_end=1.0, change_at=0.5)
    >>> t = np.linspace(0.0, 1.0, 3)
    >>> f = controllers.interconnect_fields("fixed", sc, None, None, {}, t, None)
    >>> f["theta"].shape, f["P_trace"]
    ((4, 3), None)
    """
    st = sc.str_settings
    fields = dict(theta=None, e=None, P_trace=None, physical=None)
    if controller in PHYSICAL_CONTROLLERS:
        pst = physical_settings(sc, controller)
        labels = list(loop.state_labels)
        sep = "." if "controller.x0" in labels else "_"  # python-control's state naming
        idx = [labels.index(f"controller{sep}x{i}") for i in range(phys.state_size(pst))]
        states = phys.initial_state(pst)[None, :] + resp.states[idx].T
        if controller == "physical_oracle":
            sl = phys.layout(pst.n_modes)["theta"]
            states[:, sl] = np.array([out[n] for n in ("ln_alpha", "ln_beta", "ln_tau",
                                                       "ln_kappa")]).T
        ym = out.get("y_measured", out.get("y"))  # the noise level of the validity test
        dt = float(t[1] - t[0]) if t.size > 1 else None
        fields["physical"] = phys.health_series(states, pst, dt, ym)
    elif controller == "str":
        fields.update(theta=np.vstack([out[n] for n in THETA_NAMES]), e=out["e"],
                      P_trace=_P_trace(resp, list(loop.state_labels), x0, st))
    elif controller == "fixed":
        fields.update(theta=np.repeat(st.theta0[:, None], t.size, axis=1), e=np.zeros_like(t))
    else:
        fn = OracleTheta(sc.plant_schedule, sc.params)
        fields.update(theta=np.array([fn(ti) for ti in t]).T, e=np.zeros_like(t))
    return fields


def _P_trace(resp, labels, x0, settings) -> np.ndarray | None:
    """``tr P`` of the estimator from the states of an interconnect run (None without one).

    The estimator's covariance states start at ``x0``, while ``P`` starts at ``P0 = p0 I``: the
    difference is the offset between the states and ``P`` (zero when the states hold ``P`` itself,
    ``P0`` when they hold the deviation from it).
    """
    for sep in (".", "_"):
        names = [f"estimator{sep}P{i}{i}" for i in range(4)]
        if all(n in labels for n in names):
            idx = [labels.index(n) for n in names]
            offset = 4 * settings.p0 - float(np.sum(x0[idx]))
            return sum(resp.states[i] for i in idx) + offset
    return None


def check_supervisor(value) -> dict | None:
    """The digital engine's ``supervisor`` option as :class:`~polyctl.regulator.Supervisor`'s
    keyword arguments (None: off).

    Parameters
    ----------
    value : bool or dict
        True (the default supervisor), False (none) or a dict of Supervisor options
        (``v_limit``, ``fallback``, ``error_limit``, ``window``, ``rms_limit``, ``rms_window``,
        ``dc_gain``, ``y_scale``).

    Returns
    -------
    dict or None
        The options, or None for no supervisor.

    Raises
    ------
    TypeError, ValueError
        Another type, an unknown option, or a ``v_limit`` [V] that is not > 0 (``inf``: none).

    Examples
    --------
    >>> from polyctl.sim import controllers
    >>> controllers.check_supervisor(True), controllers.check_supervisor({"v_limit": 2.0})
    ({}, {'v_limit': 2.0})
    """
    if value is True:
        return {}
    if value is False or value is None:
        return None
    if not isinstance(value, dict):
        raise TypeError(f"supervisor must be True, False or a dict of Supervisor options, got "
                        f"{type(value).__name__} {value!r}")
    unknown = sorted(set(value) - set(_SUPERVISOR_OPTIONS))
    if unknown:
        raise ValueError(f"unknown supervisor options {unknown}; valid: {list(_SUPERVISOR_OPTIONS)}")
    out = dict(value)
    if out.get("v_limit") is not None:  # checked here: the controller factories take it first
        out["v_limit"] = check_positive_or_inf(out["v_limit"], "supervisor option v_limit", "V")
    return out


_SUPERVISOR_OPTIONS = ("v_limit", "fallback", "error_limit", "window", "rms_limit", "rms_window",
                       "dc_gain", "y_scale", "reference_model")


def supervised(controller: object, scenario: Scenario, dt: float, options: dict | None):
    """The object the digital engine steps: :func:`digital_controller` behind a
    :class:`~polyctl.regulator.Supervisor` (``options``: :func:`check_supervisor`), with the
    scenario's DC gain for the fallback where the controller does not tell it.

    Parameters
    ----------
    controller : object
        A checked controller (name or object).
    scenario : Scenario
        The scenario.
    dt : float
        Sample time [s].
    options : bool, dict or None
        The supervisor's options (:func:`check_supervisor`); None or False runs the controller
        as it is.

    Returns
    -------
    object
        A controller of the protocol.

    Examples
    --------
    >>> from polyctl.sim import controllers
    >>> s = controllers.supervised("str", pc.scenarios.paper(), 0.01, {})
    >>> type(s).__name__, s.v_limit
    ('Supervisor', 1.0)
    """
    options = check_supervisor(options)
    if options is None:
        return digital_controller(controller, scenario, dt)
    kw = dict(options)
    vlim = kw.get("v_limit", V_LIMIT_DEFAULT)
    ctrl = digital_controller(controller, scenario, dt,
                              None if vlim is None or math.isinf(vlim) else vlim)
    if isinstance(ctrl, Supervisor):
        return ctrl
    if "reference_model" not in kw and getattr(ctrl, "reference_model", None) is None:
        kw["reference_model"] = scenario.reference_model_for(ctrl)
    if "dc_gain" not in kw and getattr(ctrl, "params", None) is None:
        gains = scenario.dc_gain_samples(np.array([0.0]))  # None: a plant without one
        g0 = math.nan if gains is None else float(gains[0])
        if math.isfinite(g0) and g0 != 0.0:
            kw["dc_gain"] = g0
        elif "fallback" not in kw:
            kw["fallback"] = "zero"
    return Supervisor(ctrl, **kw)

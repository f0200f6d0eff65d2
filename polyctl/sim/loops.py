"""Closed loops as python-control systems, built with :func:`control.interconnect` by signal name.

The plant is either a :class:`~polyctl.sim.scenario.Scenario` (the actuator, following its
schedule) or any continuous-time SISO LTI model given as a python-control system. Every block's
zero state is its correct initial state, so ``control.input_output_response(loop, T, U)`` needs no
``X0``.
"""

from __future__ import annotations

import control as ct
import numpy as np

from .._validate import check_str
from ..model.plant import modal_plant, scheduled_plant
from ..regulator import blocks
from ..regulator.oracle import OracleTheta
from ..regulator.physical import log_parameters
from ..regulator.protocol import system_inputs
from ..regulator.settings import STRSettings, check_siso_lti
from .scenario import Scenario, check_scenario, physical_settings

__all__ = ["CONTROLLERS", "LTI_CONTROLLERS", "closed_loop", "controller_loop", "loop_initial_state",
           "PADE_ORDER"]

#: The controllers (one vocabulary for blocks, loops and engines; see
#: :data:`polyctl.regulator.blocks.CONTROLLERS`).
CONTROLLERS = blocks.CONTROLLERS
#: Controllers of a loop around an LTI plant model (the oracle needs a Scenario's true plant).
LTI_CONTROLLERS = ("str", "fixed")


def check_controller(controller, valid=CONTROLLERS) -> str:
    """``controller`` if it names one of ``valid``, else ValueError listing them."""
    if not isinstance(controller, str) or controller not in valid:
        raise ValueError(f"unknown controller {controller!r}; valid: {list(valid)}")
    return controller


def _plant_signal(given, labels, kind: str) -> str:
    if given is None:
        return labels[0]
    check_str(given, f"plant_{kind}")
    if given not in labels:
        raise ValueError(f"plant_{kind}={given!r} is not an {kind} of the plant; its {kind}s: "
                         f"{list(labels)}")
    return given


def closed_loop(plant, controller: str = "str", name: str = "loop", *,
                settings: STRSettings | None = None, plant_input: str | None = None,
                plant_output: str | None = None) -> ct.InterconnectedSystem:
    """The closed loop around ``plant`` as a :class:`control.InterconnectedSystem`.

    Parameters
    ----------
    plant : Scenario or control.TransferFunction or control.StateSpace
        A :class:`~polyctl.sim.scenario.Scenario` (the actuator following
        :attr:`Scenario.plant_schedule`, with the scenario's settings), or any continuous-time
        SISO LTI plant model, of any order.
    controller : {"str", "fixed", "oracle", "physical", "physical_fixed", "physical_oracle"}
        Of :data:`CONTROLLERS`. With an LTI plant only :data:`LTI_CONTROLLERS` (``"str"`` and
        ``"fixed"``): the oracle needs a Scenario's true plant schedule, and the physical
        controllers the actuator's physical model.
    name : str
        Name of the loop.
    settings : STRSettings, optional
        Only with an LTI plant: the regulator's settings. None derives them with
        :meth:`STRSettings.for_plant` (the plant must then be of order 1 or 2 with relative
        degree one).
    plant_input, plant_output : str, optional
        Only with an LTI plant: which of its signal labels are its input and output. None reads
        them from the plant (SISO: its only input and output). Inside the loop they become ``V``
        and ``y``, so any labels work.

    Returns
    -------
    control.InterconnectedSystem
        Inputs ``r`` and ``noise`` (in the plant's output unit, [m] for the actuator); outputs
        ``y``, ``y_model``, ``y_f`` [m], ``V``, ``V_cmd`` [V] and, for the STR, the estimates
        ``a1_hat`` ... ``b2_hat`` and the prediction error ``e`` [m]. Blocks are wired by signal
        name. The zero state is the correct initial state (rest, ``theta0``, ``P0``).

    Raises
    ------
    TypeError
        ``plant`` is neither a Scenario nor a TransferFunction / StateSpace, or ``settings`` is not
        an STRSettings.
    ValueError
        Unknown controller, ``"oracle"`` without a Scenario, a MIMO or discrete-time plant, a
        plant signal it does not have, or LTI-only options with a Scenario.

    Examples
    --------
    >>> import control as ct
    >>> loop = pc.closed_loop(pc.scenarios.paper())
    >>> loop.input_labels, loop.output_labels[:5]
    (['r', 'noise'], ['y', 'y_model', 'y_f', 'V', 'V_cmd'])
    >>> pc.closed_loop(ct.tf([0.5], [1.0, 1.0]), "fixed").nstates
    4
    """
    check_str(name, "name")
    if isinstance(plant, Scenario):
        for key, value in (("settings", settings), ("plant_input", plant_input),
                           ("plant_output", plant_output)):
            if value is not None:
                raise ValueError(f"{key} is only for an LTI plant; a Scenario brings its own "
                                 f"(Scenario(settings=...))")
        if plant.plant is not None and not plant.has_extra_dynamics and \
                plant.hysteresis is None:
            # a scenario of your own plant: its settings, its plant
            return closed_loop(plant.plant, controller, name, settings=plant.str_settings)
        if plant.plant is not None:
            check_controller(controller, LTI_CONTROLLERS)
            block, ignore, y_true = _plant_block(plant)
            return _assemble(block, plant.str_settings, controller, name, ignore=ignore,
                             y_true=y_true)
        return _scenario_loop(plant, controller, name)
    if not isinstance(plant, (ct.TransferFunction, ct.StateSpace)):
        raise TypeError(f"plant must be a polyctl.Scenario, control.TransferFunction or "
                        f"control.StateSpace, got {type(plant).__name__}")
    check_siso_lti(plant, "plant")
    if isinstance(controller, str) and controller in CONTROLLERS and \
            controller not in LTI_CONTROLLERS:
        raise ValueError(f"controller {controller!r} needs a Scenario (the true plant's "
                         f"schedule); for an LTI plant, valid: {list(LTI_CONTROLLERS)}")
    check_controller(controller, LTI_CONTROLLERS)
    _plant_signal(plant_input, plant.input_labels, "input")
    _plant_signal(plant_output, plant.output_labels, "output")
    if settings is None:
        settings = STRSettings.for_plant(plant)
    elif not isinstance(settings, STRSettings):
        raise TypeError(f"settings must be an STRSettings, got {type(settings).__name__}")
    model = blocks.scaled_ss(plant, settings.y_scale, "plant", ["V"], ["y"])
    return _assemble(model, settings, controller, name)


#: Order of the Pade approximant of a scenario's delay on the continuous-time engine.
PADE_ORDER = 6


def _plant_block(sc: Scenario, pade_order: int = PADE_ORDER):
    """The scenario's continuous-time plant as a block named ``plant``: input ``V``, output
    ``y`` (what the sensor reads; the actuator's displacement without extra dynamics) and, with
    the scenario's mechanics, sensor or delay, ``y_true`` (after the mechanics). Returns the
    block, the outputs to ignore and the name of the true displacement."""
    if sc.large_signal is not None:
        block = sc.large_signal.io_system(sc.plant_modes, name="plant")
        ignore = ["I"]
    elif sc.plant is None:
        block = scheduled_plant(sc.params, sc.plant_schedule, sc.plant_modes, name="plant")
        ignore = ["I"]
    else:
        G = ct.ss(check_siso_lti(sc.plant, "plant"))
        block = ct.ss(G.A, G.B, G.C, G.D, inputs=["V"], outputs=["y"], name="plant")
        ignore = []
    if sc.hysteresis is not None:
        block, ignore = _with_hysteresis(sc, block), []
    if not sc.has_extra_dynamics:
        return block, [f"plant.{n}" for n in ignore], "plant.y"
    parts = [block.copy(name="actuator")]
    conn = []
    src_V = None
    if sc.delay > 0:
        num, den = ct.pade(sc.delay, pade_order)
        parts.append(ct.ss(ct.tf(num, den), inputs="u", outputs="v", name="delay"))
        conn.append(["actuator.V", "delay.v"])
        src_V = "delay.u"
    last = "actuator.y"
    for g, name in ((sc.mechanics, "mechanics"), (sc.sensor, "sensor")):
        if g is None:
            continue
        S = ct.ss(g)
        parts.append(ct.ss(S.A, S.B, S.C, S.D, inputs="u", outputs="v", name=name))
        conn.append([f"{name}.u", "mechanics.v" if name == "sensor" and sc.mechanics is not None
                     else "actuator.y"])
        if name == "mechanics":
            last = "mechanics.v"
    true = last
    meas = "sensor.v" if sc.sensor is not None else true
    chain = ct.interconnect(parts, connections=conn, inplist=[src_V or "actuator.V"],
                            inputs=["V"], outlist=[meas, true], outputs=["y", "y_true"],
                            ignore_outputs=[f"actuator.{n}" for n in ignore], name="plant")
    return chain, [], "plant.y_true"


def _with_hysteresis(sc: Scenario, block):
    """The plant block followed by the scenario's hysteresis element, driven by the
    hysteresis-free displacement ``u`` and its rate ``du``: ``C A x + C B V`` of an LTI plant,
    ``Cm(q) I`` of the large-signal actuator."""
    H = sc.hysteresis.io_system(name="hysteresis")
    if sc.large_signal is not None:
        big = sc.large_signal
        qs = big.state_scale()
        rhs, output, current = big.functions(sc.plant_modes)

        def out(t, x, u, p):  # du/dt = Cm(q) dq/dt = Cm(q) I
            return np.array([output(x), float(big.parameters_at(qs * x[0])["Cm"]) *
                             current(x, u[0])])

        act = ct.nlsys(lambda t, x, u, p: rhs(x, u[0]), out, inputs=["V"],
                       outputs=["u", "du"], states=block.state_labels, name="act")
    elif sc.plant_schedule is not None:
        # y = Cm(t) C x: while Cm holds, du/dt = y's row applied to dx/dt; a change of Cm would
        # move u by a jump the element's equation does not see
        t = np.linspace(0.0, sc.t_end, int(round(sc.t_end / sc.schedule_dt)) + 1)
        if len({lv.Cm for lv in sc.plant_levels(t)[1]}) > 1:
            raise ValueError(f"scenario {sc.name or 'scenario'!r}: a hysteresis element on the "
                             f"interconnect engine needs a schedule that keeps Cm (a change of "
                             f"Cm moves its input by a jump); run engine='digital'")
        upd, outf = block.updfcn, block.outfcn

        def out(t, x, u, p):  # y linear in x without feedthrough: du/dt = y(t, dx/dt)
            return np.array([outf(t, x, u, p)[0],
                             outf(t, upd(t, x, u, p), np.zeros(1), p)[0]])

        act = ct.nlsys(upd, out, inputs=["V"], outputs=["u", "du"], states=block.state_labels,
                       name="act")
    else:
        G = ct.ss(block) if sc.plant is not None else ct.ss(modal_plant(sc.params,
                                                                        sc.plant_modes))
        A, B, C = (np.asarray(M, float) for M in (G.A, G.B, G.C))
        act = ct.ss(A, B, np.vstack([C[:1], C[:1] @ A]), np.array([[0.0], [(C[:1] @ B)[0, 0]]]),
                    inputs=["V"], outputs=["u", "du"], name="act")
    return ct.interconnect([act, H], inplist=["act.V"], inputs=["V"],
                           outlist=["hysteresis.y"], outputs=["y"], name="plant")


def _renamed(K, mode: str, name: str = "controller"):
    """The controller ``K`` with its inputs renamed in place (``r`` stays ``r``, ``y`` becomes
    the measurement ``y_meas``; a one-input controller's input becomes ``e``) and its output
    ``V``."""
    inputs = ["e"] if mode == "e" else ["y_meas" if x == "y" else x for x in K.input_labels]
    if isinstance(K, (ct.TransferFunction, ct.StateSpace)):
        S = ct.ss(K)
        return ct.ss(S.A, S.B, S.C, S.D, inputs=inputs, outputs=["V"], name=name)
    return ct.nlsys(K.updfcn, K.outfcn, inputs=inputs, outputs=["V"], states=K.nstates,
                    params=K.params, name=name)


def controller_loop(scenario: Scenario, controller, name: str = "loop") -> ct.InterconnectedSystem:
    """A continuous-time python-control controller around the scenario's plant, joined with
    :func:`control.interconnect`: the plant (the actuator following its schedule, or the
    scenario's own continuous LTI plant), the measurement ``y_meas = y + noise``, the
    controller (inputs ``r`` and ``y``, or ``e = r - y_meas``; output ``V``) and the reference
    model ``y_model = G_m r`` of :attr:`Scenario.reference_model`.

    Parameters
    ----------
    scenario : Scenario
        The plant and the reference model.
    controller : control.TransferFunction, control.StateSpace or control.NonlinearIOSystem
        Continuous-time; inputs ``r``, ``y`` [m] or one input (the error [m]); output ``V`` [V].
    name : str
        Name of the loop.

    Returns
    -------
    control.InterconnectedSystem
        Inputs ``r``, ``noise`` [m]; outputs ``y``, ``y_model``, ``y_meas`` [m], ``V`` [V]. Its
        zero state is its initial state.

    Raises
    ------
    TypeError, ValueError
        Not a continuous-time controller of those signals, or a plant that is not continuous
        LTI.

    Examples
    --------
    >>> import control as ct
    >>> from polyctl.sim.loops import controller_loop
    >>> PI = ct.tf([3000.0, 1000.0], [1.0, 0.0], inputs="e", outputs="V")
    >>> loop = controller_loop(pc.scenarios.paper(), PI)
    >>> loop.input_labels, loop.output_labels
    (['r', 'noise'], ['y', 'y_model', 'y_meas', 'V'])
    """
    sc = check_scenario(scenario)
    check_str(name, "name")
    if not isinstance(controller, ct.InputOutputSystem) or controller.isdtime(strict=True):
        raise TypeError(f"controller must be a continuous-time python-control system, got "
                        f"{type(controller).__name__}")
    mode = system_inputs(controller)
    plant, ignore, y_true = _plant_block(sc)
    sensor = ct.summing_junction(inputs=["y", "noise"], output="y_meas", name="sensor")
    Gm = ct.ss(sc.reference_model, inputs=["r"], outputs=["y_model"], name="reference_model")
    blocks_ = [plant, sensor, Gm]
    if mode == "e":
        blocks_.append(ct.summing_junction(inputs=["r", "-y_meas"], output="e", name="error"))
    blocks_.append(_renamed(controller, mode))
    return ct.interconnect(blocks_, inplist=["r", "noise"], inputs=["r", "noise"],
                           outlist=[y_true, "reference_model.y_model", "sensor.y_meas",
                                    "controller.V"],
                           outputs=["y", "y_model", "y_meas", "V"], name=name,
                           ignore_outputs=ignore)


def _scenario_loop(scenario, controller, name):
    sc = check_scenario(scenario)
    check_controller(controller)
    st = sc.str_settings
    plant, ignore, y_true = _plant_block(sc)
    if controller in blocks.PHYSICAL_CONTROLLERS:
        return _physical_loop(sc, plant, controller, name, ignore, y_true)
    theta_fn = OracleTheta(sc.plant_schedule, sc.params) if controller == "oracle" else None
    return _assemble(plant, st, controller, name, theta_fn, ignore=ignore, y_true=y_true)


class _PhysicalTruth:
    """``t -> log-parameters`` of the true plant at ``t`` (picklable)."""

    def __init__(self, params_at, nominal):
        self.params_at, self.nominal = params_at, nominal

    def __call__(self, t):
        p = self.nominal if self.params_at is None else self.params_at(float(t))
        return log_parameters(p)


def _physical_loop(sc, plant, controller, name, ignore=("plant.I",), y_true="plant.y"):
    pst = physical_settings(sc, controller)
    truth = (_PhysicalTruth(sc.plant_schedule, sc.params) if controller == "physical_oracle"
             else None)
    st = sc.str_settings
    syslist = [plant, blocks.sensor_block(st), blocks.reference_block(st),
               blocks.physical_block(pst, truth)]
    logs = ["ln_alpha", "ln_beta", "ln_tau", "ln_kappa"]
    return ct.interconnect(syslist, inplist=["r", "noise"], inputs=["r", "noise"],
                           outlist=[y_true, "reference_model.y_model", "sensor.y_f",
                                    "controller.V", "controller.V_cmd"]
                           + [f"controller.{n}" for n in logs],
                           outputs=["y", "y_model", "y_f", "V", "V_cmd", *logs], name=name,
                           ignore_outputs=list(ignore))


def _assemble(plant, st, controller, name, theta_fn=None, ignore=(), y_true="plant.y"):
    syslist = [plant, blocks.sensor_block(st), blocks.reference_block(st)]
    outlist = [y_true, "reference_model.y_model", "sensor.y_f", "controller.V",
               "controller.V_cmd"]
    outputs = ["y", "y_model", "y_f", "V", "V_cmd"]
    if controller == "str":
        syslist += [blocks.estimator_block(st), blocks.controller_block(st, "str")]
        outlist += [f"estimator.{n}" for n in (*blocks.THETA_NAMES, "e")]
        outputs += [*blocks.THETA_NAMES, "e"]
    elif controller == "fixed":
        syslist.append(blocks.controller_block(st, "fixed"))
    else:
        syslist.append(blocks.controller_block(st, "oracle", theta_fn=theta_fn))
    return ct.interconnect(syslist, inplist=["r", "noise"], inputs=["r", "noise"],
                           outlist=outlist, outputs=outputs, name=name,
                           ignore_outputs=list(ignore))


def loop_initial_state(loop: ct.InterconnectedSystem, settings: STRSettings | None = None
                       ) -> np.ndarray:
    """The state a loop of :func:`closed_loop` starts from: zeros.

    Every block's zero state is its correct initial state (the estimator holds deviations from
    ``theta0`` and ``P0``), so this is ``np.zeros(loop.nstates)``; kept for callers that pass an
    explicit ``X0``. ``settings`` is accepted for those callers and checked when given.

    Parameters
    ----------
    loop : control.InterconnectedSystem
        A loop of :func:`closed_loop`.
    settings : STRSettings, optional
        Checked when given, not otherwise used.

    Returns
    -------
    ndarray, shape (loop.nstates,)
        Zeros.

    Raises
    ------
    TypeError
        ``loop`` is not a control system, or ``settings`` not an STRSettings.

    Examples
    --------
    >>> from polyctl.sim.loops import loop_initial_state
    >>> loop_initial_state(pc.closed_loop(pc.scenarios.paper())).shape
    (34,)
    """
    if not isinstance(loop, ct.InputOutputSystem):
        raise TypeError(f"loop must be a control system, got {type(loop).__name__}")
    if settings is not None and not isinstance(settings, STRSettings):
        raise TypeError(f"settings must be an STRSettings, got {type(settings).__name__}")
    return np.zeros(loop.nstates)

"""python-control blocks of the self-tuning regulator, over the kernels of :mod:`polyctl.regulator.kernels`.

Every block has a name and named signals so that loops are wired by name with
:func:`control.interconnect`:

========================  ======================================  ================================
block                      inputs                                 outputs
========================  ======================================  ================================
``estimator_block``       ``y_f`` [m], ``V`` [V]                  ``a1_hat a2_hat b1_hat b2_hat e``
                          (+ ``enable``, ``reset``)               (+ ``excitation``)
``controller_block``      ``r`` [m], ``y_f`` [m] (+ estimates)    ``V`` [V], ``V_cmd`` [V]
``sensor_block``          ``y`` [m], ``noise`` [m]                ``y_f`` [m]
``reference_block``       ``r`` [m]                               ``y_model`` [m]
========================  ======================================  ================================

Internally the states are scaled by ``settings.y_scale`` so that every state is of order one and
the default solver tolerances mean what they say.

Every block's zero state is its correct initial state: the estimator stores its estimates and its
covariance as deviations from ``theta0`` and ``P0`` (see :func:`estimator_block`), so
``control.input_output_response`` of any loop built from these blocks needs no ``X0``.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import control as ct
import numpy as np
from numpy.typing import ArrayLike

from .._validate import check_bool, check_float, check_str
from . import kernels as K
from . import physical as phys
from .estimators import (
    check_continuous,
    continuous_derivative,
    estimator_key,
    excitation_start,
)
from .settings import STRSettings

__all__ = ["THETA_NAMES", "CONTROLLERS", "PHYSICAL_CONTROLLERS", "physical_block",
           "ESTIMATOR_STATES", "estimator_block", "controller_block",
           "sensor_block", "reference_block", "estimator_initial_state", "estimator_covariance",
           "scaled_ss", "RESET_RATE"]

THETA_NAMES = ("a1_hat", "a2_hat", "b1_hat", "b2_hat")

#: The controllers of polyctl, one vocabulary for blocks, loops and engines: ``"str"`` (the
#: self-tuning regulator: estimator + law on the estimates), ``"fixed"`` (the law frozen at
#: ``settings.theta0``), ``"oracle"`` (the law on coefficients given as a function of time, e.g.
#: redesigned from the true plant at every change).
CONTROLLERS = ("str", "fixed", "oracle", "physical", "physical_fixed", "physical_oracle")
#: The controllers on the physical model (:mod:`polyctl.regulator.physical`).
PHYSICAL_CONTROLLERS = ("physical", "physical_fixed", "physical_oracle")

#: Names the modes of :func:`controller_block` had before.
_OLD_MODES = {"adaptive": "str", "scheduled": "oracle"}
#: State names of :func:`estimator_block` (estimates and covariance as deviations from their
#: initial values).
ESTIMATOR_STATES = (("wy0", "wy1", "wv0", "wv1") + tuple(f"theta{i}" for i in range(4))
                    + tuple(f"P{i}{j}" for i, j in zip(*K.TRIU)))
N_ESTIMATOR_STATES = len(ESTIMATOR_STATES)  # 18

#: Rate [1/s] at which the ``reset`` input of :func:`estimator_block` returns the estimates and the
#: covariance to ``theta0`` and ``P0`` (time constant 5 ms).
RESET_RATE = 200.0


def _check_settings(settings):
    if not isinstance(settings, STRSettings):
        raise TypeError(f"settings must be an STRSettings, got {type(settings).__name__}")
    return settings


def scaled_ss(G: ct.TransferFunction | ct.StateSpace, scale: float, name: str,
              inputs: list[str], outputs: list[str]) -> ct.StateSpace:
    """State-space form of ``G`` whose states are divided by ``scale`` (order-one states).

    Parameters
    ----------
    G : control.TransferFunction or control.StateSpace
        The system.
    scale : float
        Finite, > 0, in the unit of ``G``'s states, e.g. [m] for a reference model
        ``r -> y_model``.
    name : str
        Name of the block.
    inputs, outputs : list of str
        Signal names.

    Returns
    -------
    control.StateSpace
        ``G`` with states ``x / scale``; the same input-output behaviour.

    Raises
    ------
    TypeError
        ``G`` is not a TransferFunction or StateSpace, or ``name`` not a str.
    ValueError
        ``scale`` not finite and positive.

    Examples
    --------
    >>> import control as ct
    >>> from polyctl.regulator.blocks import scaled_ss
    >>> G = scaled_ss(ct.tf([1.0], [1.0, 1.0]), 1e-3, "G", ["u"], ["y"])
    >>> G.B, G.C, float(G.dcgain())
    (array([[1000.]]), array([[0.001]]), 1.0)
    """
    if not isinstance(G, (ct.TransferFunction, ct.StateSpace)):
        raise TypeError(f"G must be a control.TransferFunction or StateSpace, got "
                        f"{type(G).__name__}")
    scale = check_float(scale, "scale", "unit of G's states, e.g. m", positive=True)
    check_str(name, "name")
    sys = ct.ss(G)
    return ct.ss(sys.A, sys.B / scale, sys.C * scale, sys.D, name=name, inputs=inputs,
                 outputs=outputs)


def estimator_initial_state(settings: STRSettings) -> np.ndarray:
    """The initial state of :func:`estimator_block`: zeros (18; 28 with an excitation floor).

    The states are ``[wy(2), wv(2), theta_scaled - theta0_scaled (4), triu(P - P0) (10)]``, so the
    estimator starts at ``theta0``, ``P0 = p0 I`` and rest filters from the zero state (with
    ``settings.excitation_floor > 0`` followed by the 10 of the excitation monitor, also zero).
    Kept for callers that assembled an ``X0`` by hand; they need none now. A block built with
    ``excitation_output=True`` has the 10 monitor states too: use ``np.zeros(block.nstates)``.

    Parameters
    ----------
    settings : STRSettings
        The regulator's settings.

    Returns
    -------
    ndarray, shape (18,) or (28,)
        Zeros.

    Raises
    ------
    TypeError
        ``settings`` is not an STRSettings.

    Examples
    --------
    >>> from polyctl.regulator.blocks import estimator_initial_state
    >>> estimator_initial_state(pc.STRSettings.default(pc.ActuatorParams.paper())).shape
    (18,)
    """
    st = _check_settings(settings)
    return np.zeros(N_ESTIMATOR_STATES + (K.N_TRI if st.excitation_floor > 0 else 0))


def estimator_covariance(x: ArrayLike, settings: STRSettings) -> np.ndarray:
    """Covariance ``P`` of the estimator from its states.

    Parameters
    ----------
    x : array_like, shape (..., 18) or (..., 28)
        States of :func:`estimator_block` (``x[..., 8:18]`` hold ``triu(P - P0)``).
    settings : STRSettings
        The settings the block was built with.

    Returns
    -------
    ndarray, shape (..., 4, 4)
        ``P`` in the estimator's scaled units [1].

    Raises
    ------
    TypeError
        ``settings`` is not an STRSettings.

    Examples
    --------
    >>> from polyctl.regulator.blocks import estimator_covariance
    >>> st = pc.STRSettings.default(pc.ActuatorParams.paper())
    >>> estimator_covariance(np.zeros(18), st).diagonal()
    array([1000., 1000., 1000., 1000.])
    """
    st = _check_settings(settings)
    x = np.asarray(x, float)
    return K.unpack_sym(x[..., 8:18]) + st.p0 * np.eye(K.N_THETA)


def estimator_block(settings: STRSettings, name: str = "estimator", *, enable_input: bool = False,
                    reset_input: bool = False, excitation_output: bool = False
                    ) -> ct.NonlinearIOSystem:
    """Continuous-time recursive estimator (eqs. 18-21, 24) with projection and bounded ``P``.

    The method is ``settings.estimator`` / ``settings.forgetting``
    (:func:`~polyctl.regulator.estimators.continuous_derivative`): least squares with bounded-trace
    forgetting (the default, eqs. 18-21) or exponential forgetting, the Kalman-Bucy filter of
    random-walk parameters, or the normalised gradient; with the dead zone, leakage and the
    excitation freeze of the settings. Directional forgetting and covariance resetting have no
    continuous-time form here: a ValueError says so
    (:func:`~polyctl.regulator.estimators.check_continuous`); the sampled engine and
    :class:`~polyctl.regulator.DigitalSTR` run them.

    States (18): the regressor filters of ``y`` and ``V`` (``wy0 wy1 wv0 wv1``), the scaled
    estimates as deviations from ``theta0`` (``theta0`` ... ``theta3`` hold
    ``theta_scaled - settings.scaled(settings.theta0)``) and the upper triangle of the covariance
    as its deviation from ``P0 = p0 I`` (``P00`` ... ``P33`` hold ``P - P0``; see
    :func:`estimator_covariance`); with the excitation monitor (``excitation_output`` or
    ``settings.excitation_floor > 0``) 10 more, ``Rx00`` ... ``Rx33``, the upper triangle of its
    information matrix as the deviation from where it starts
    (:func:`~polyctl.regulator.estimators.excitation_start`). The zero state is therefore the
    correct initial state.

    Parameters
    ----------
    settings : STRSettings
        The regulator's settings (method, filters, bounds, ``y_scale``).
    name : str
        Name of the block.
    enable_input : bool
        Add an input ``enable`` (MATLAB's RLS block *Enable*): 1 adapts, 0 holds the estimates
        and the covariance (values between scale the adaptation; clipped to [0, 1]).
    reset_input : bool
        Add an input ``reset``: while it is 1 the estimates and the covariance return to
        ``theta0`` and ``P0`` with the rate :data:`RESET_RATE` [1/s] (a pulse of 30 ms or more
        resets them to 0.25%; a continuous-time system cannot jump) and the estimator does not
        adapt; 0 leaves them alone.
    excitation_output : bool
        Add an output ``excitation`` [1]: the smallest eigenvalue of the monitor's information
        matrix (:func:`~polyctl.regulator.kernels.excitation_derivative`).

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``y_f`` [m], ``V`` [V] (then ``enable``, ``reset`` when asked for); outputs
        ``a1_hat a2_hat b1_hat b2_hat``, the estimates in SI units (clipped to the projection
        bounds), ``e``, the prediction error [m], and ``excitation`` [1] when asked for.

    Raises
    ------
    TypeError
        ``settings`` is not an STRSettings, or a flag not a bool.
    ValueError
        A method without a continuous-time form.

    Examples
    --------
    >>> from polyctl.regulator.blocks import estimator_block
    >>> est = estimator_block(pc.STRSettings.default(pc.ActuatorParams.paper()))
    >>> est.input_labels, est.output_labels, est.nstates
    (['y_f', 'V'], ['a1_hat', 'a2_hat', 'b1_hat', 'b2_hat', 'e'], 18)
    """
    st = _check_settings(settings)
    check_str(name, "name")
    check_continuous(st)
    enable_input = check_bool(enable_input, "enable_input")
    reset_input = check_bool(reset_input, "reset_input")
    excitation_output = check_bool(excitation_output, "excitation_output")
    l1, l2 = st.filter_coefficients
    ys = st.y_scale
    lo, up = st.scaled(st.lower), st.scaled(st.upper)
    dz = st.dead_zone / ys if st.dead_zone > 0 else None
    scale = st.scale_vector
    th0 = st.scaled(st.theta0)
    P0 = st.p0 * np.eye(K.N_THETA)
    monitor = excitation_output or st.excitation_floor > 0
    floor = st.excitation_floor
    sigma = st.leakage
    window = st.excitation_window
    R0 = excitation_start(st)
    # today's estimator and nothing around it: the right-hand side as it always was
    plain = (estimator_key(st) == ("rls", "bounded_trace") and not monitor and sigma == 0
             and not enable_input and not reset_input)
    inputs = ["y_f", "V"] + (["enable"] if enable_input else []) + (["reset"] if reset_input
                                                                    else [])
    i_enable = 2 if enable_input else None
    i_reset = (3 if enable_input else 2) if reset_input else None
    n_base = N_ESTIMATOR_STATES
    states = list(ESTIMATOR_STATES) + ([f"Rx{i}{j}" for i, j in zip(*K.TRIU)] if monitor else [])

    def updfcn(t, x, u, params):
        yn = u[0] / ys
        wy, wv, th = x[0:2], x[2:4], th0 + x[4:8]
        P = K.unpack_sym(x[8:18]) + P0
        phi, z = K.regressor(x[0:4], yn, l1, l2)
        filters = [K.filter_derivative(wy, yn, l1, l2), K.filter_derivative(wv, u[1], l1, l2)]
        if plain:
            dth, dP, _ = K.rls_derivative(th, P, phi, z, st.beta, st.p_max, lo, up, st.normalize,
                                          dead_zone=dz)
            return np.concatenate(filters + [dth, K.pack_sym(dP)])
        dth, dP, e = continuous_derivative(st, th, P, phi, z, lo, up)
        f = 1.0 if dz is None else K.dead_zone_factor(e, dz)
        out = []
        if monitor:
            R = K.unpack_sym(x[n_base:]) + R0
            out = [K.pack_sym(K.excitation_derivative(R, phi, window))]
            if floor > 0:
                f = f * K.excitation_factor(K.smallest_eigenvalue(R), floor)
        if i_enable is not None:
            f = f * min(max(float(u[i_enable]), 0.0), 1.0)
        if i_reset is not None:
            rs = min(max(float(u[i_reset]), 0.0), 1.0)
            f = f * (1.0 - rs)
        dth = f * dth
        dP = f * dP
        if sigma > 0:  # leakage towards theta0 (held by enable and reset as the rest)
            g = 1.0 if i_enable is None else min(max(float(u[i_enable]), 0.0), 1.0)
            dth = dth - (g * sigma) * x[4:8]
        if i_reset is not None and rs > 0:
            # the states are the deviations from theta0 and P0: reset pulls them to zero
            dth = dth - (RESET_RATE * rs) * x[4:8]
            dP = dP - (RESET_RATE * rs) * K.unpack_sym(x[8:18])
        return np.concatenate(filters + [dth, K.pack_sym(dP)] + out)

    def outfcn(t, x, u, params):
        th = np.clip(th0 + x[4:8], lo, up)
        phi, z = K.regressor(x[0:4], u[0] / ys, l1, l2)
        e = z - phi @ th
        out = [th * scale, [e * ys]]
        if excitation_output:
            out.append([float(K.smallest_eigenvalue(K.unpack_sym(x[n_base:]) + R0))])
        return np.concatenate(out)

    outputs = list(THETA_NAMES) + ["e"] + (["excitation"] if excitation_output else [])
    return ct.nlsys(updfcn, outfcn, name=name, inputs=inputs, outputs=outputs, states=states)


def controller_block(settings: STRSettings, controller: str = "str",
                     theta_fn: Callable[[float], ArrayLike] | None = None,
                     name: str = "controller") -> ct.NonlinearIOSystem:
    """Model-following law (eq. 23) in state form, with optional saturation and anti-windup.

    One state ``xc`` (scaled), zero at rest: the zero state is the correct initial state.

    Parameters
    ----------
    settings : STRSettings
        The regulator's settings (reference model, floors, ``v_limit``, ``anti_windup``).
    controller : {"str", "fixed", "oracle"}
        Where the law's coefficients come from (:data:`CONTROLLERS`): ``"str"`` takes the
        estimates as inputs ``a1_hat ... b2_hat`` (wire an :func:`estimator_block`); ``"fixed"``
        freezes them at ``settings.theta0``; ``"oracle"`` reads ``theta_fn(t) -> [a1, a2, b1, b2]``
        (SI units), e.g. :class:`~polyctl.regulator.oracle.OracleTheta` or any gain schedule.
    theta_fn : callable, optional
        Only with ``controller="oracle"``: ``t [s] -> [a1, a2, b1, b2]`` (SI units).
    name : str
        Name of the block.

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``r``, ``y_f`` [m] (and the estimates for ``"str"``); outputs ``V`` (applied) and
        ``V_cmd`` (commanded) [V]; state ``xc``.

    Raises
    ------
    TypeError
        ``settings`` is not an STRSettings, or ``"oracle"`` without a callable ``theta_fn``.
    ValueError
        An unknown controller, or ``theta_fn`` without ``"oracle"``.

    Examples
    --------
    >>> from polyctl.regulator.blocks import controller_block
    >>> st = pc.STRSettings.default(pc.ActuatorParams.paper())
    >>> controller_block(st).input_labels
    ['r', 'y_f', 'a1_hat', 'a2_hat', 'b1_hat', 'b2_hat']
    >>> controller_block(st, "fixed").output_labels
    ['V', 'V_cmd']
    """
    st = _check_settings(settings)
    if isinstance(controller, str) and controller in _OLD_MODES:
        warnings.warn(f"controller_block mode {controller!r} is now called "
                      f"{_OLD_MODES[controller]!r}", DeprecationWarning, stacklevel=2)
        controller = _OLD_MODES[controller]
    if not isinstance(controller, str) or controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; valid: {list(CONTROLLERS)}")
    if controller == "oracle" and not callable(theta_fn):
        raise TypeError(f"controller='oracle' needs theta_fn, a callable t -> [a1, a2, b1, b2], "
                        f"got {type(theta_fn).__name__}")
    if controller != "oracle" and theta_fn is not None:
        raise ValueError(f"theta_fn is only used with controller='oracle', not "
                         f"controller={controller!r}")
    mode = controller
    check_str(name, "name")
    ys = st.y_scale
    am, bm = st.model_coefficients
    b1_min, b2_min = st.law_floors
    vlim = st.v_limit
    # back-calculation: the continuous counterpart of the sampled engine's clamp
    clamp = vlim is not None and st.anti_windup == "clamp"
    theta0 = st.scaled(st.theta0)

    if mode == "str":
        def theta_of(t, u):
            return st.scaled(u[2:6])
        inputs = ["r", "y_f"] + list(THETA_NAMES)
    elif mode == "fixed":
        def theta_of(t, u):
            return theta0
        inputs = ["r", "y_f"]
    else:
        def theta_of(t, u):
            return st.scaled(theta_fn(t))
        inputs = ["r", "y_f"]

    def updfcn(t, x, u, params):
        th = theta_of(t, u)
        r, y = u[0] / ys, u[1] / ys
        V, Va = K.control_output(x[0], r, y, th, am, bm, b1_min, vlim)
        return np.array([K.control_derivative(r, y, th, Va, am, bm, b2_min, V if clamp else None,
                                              b1_min)])

    def outfcn(t, x, u, params):
        th = theta_of(t, u)
        V, Va = K.control_output(x[0], u[0] / ys, u[1] / ys, th, am, bm, b1_min, vlim)
        return np.array([Va, V])

    return ct.nlsys(updfcn, outfcn, name=name, inputs=inputs, outputs=["V", "V_cmd"],
                    states=["xc"])


def sensor_block(settings: STRSettings, name: str = "sensor") -> ct.StateSpace:
    """Measurement ``y + noise`` through Fig. 4's low-pass filter: output ``y_f`` [m].

    Parameters
    ----------
    settings : STRSettings
        The regulator's settings (``lowpass_cutoff`` [rad/s], ``inf``: no filter; ``y_scale``).
    name : str
        Name of the block.

    Returns
    -------
    control.StateSpace
        Inputs ``y``, ``noise`` [m], output ``y_f`` [m]; one state, or none without the filter.

    Raises
    ------
    TypeError
        ``settings`` is not an STRSettings, or ``name`` not a str.

    Examples
    --------
    >>> from polyctl.regulator.blocks import sensor_block
    >>> s = sensor_block(pc.STRSettings.default(pc.ActuatorParams.paper()))
    >>> s.input_labels, s.output_labels, s.nstates
    (['y', 'noise'], ['y_f'], 1)
    """
    st = _check_settings(settings)
    check_str(name, "name")
    if not np.isfinite(st.lowpass_cutoff):
        return ct.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), [[1.0, 1.0]],
                     name=name, inputs=["y", "noise"], outputs=["y_f"])
    wc = st.lowpass_cutoff
    ys = st.y_scale
    return ct.ss([[-wc]], [[wc / ys, wc / ys]], [[ys]], [[0.0, 0.0]], name=name,
                 inputs=["y", "noise"], outputs=["y_f"], states=["y_f_state"])


def reference_block(settings: STRSettings, name: str = "reference_model") -> ct.StateSpace:
    """``G_m`` as a block ``r -> y_model`` with order-one states.

    Parameters
    ----------
    settings : STRSettings
        The regulator's settings (``reference_model``, ``y_scale``).
    name : str
        Name of the block.

    Returns
    -------
    control.StateSpace
        Input ``r`` [m], output ``y_model`` [m] (:func:`scaled_ss` of ``G_m``).

    Raises
    ------
    TypeError
        ``settings`` is not an STRSettings, or ``name`` not a str.

    Examples
    --------
    >>> from polyctl.regulator.blocks import reference_block
    >>> G = reference_block(pc.STRSettings.default(pc.ActuatorParams.paper()))
    >>> G.nstates, round(float(G.dcgain()), 12)
    (2, 1.0)
    """
    st = _check_settings(settings)
    check_str(name, "name")
    return scaled_ss(st.reference_model, st.y_scale, name, ["r"], ["y_model"])


def physical_block(settings: phys.PhysicalSettings, theta_fn: Callable[[float], ArrayLike] | None = None,
                   name: str = "controller") -> ct.NonlinearIOSystem:
    """The physical-model controller (:mod:`polyctl.regulator.physical`) as a continuous-time
    :class:`control.NonlinearIOSystem`.

    Inputs ``r`` [m], ``y`` [m] and ``noise`` [m] (the controller measures ``y + noise``);
    outputs ``V`` and ``V_cmd`` [V] (equal: the law saturates itself) and the log-parameters
    ``ln_alpha``, ``ln_beta``, ``ln_tau``, ``ln_kappa`` it uses. The states are the deviations of
    :func:`~polyctl.regulator.physical.initial_state`'s vector from where it starts, so the zero
    state is the correct initial state.

    Parameters
    ----------
    settings : PhysicalSettings
        With ``adapt=False`` the estimates stay at their initial values (``"physical_fixed"``).
    theta_fn : callable ``t -> [ln alpha, ln beta, ln tau, ln kappa]``, optional
        The log-parameters the law uses at ``t`` [s] instead of the estimates (the
        ``"physical_oracle"``; give ``settings`` with ``adapt=False``).
    name : str
        System name.

    Returns
    -------
    control.NonlinearIOSystem
        The block.

    Raises
    ------
    TypeError
        ``settings`` is not a PhysicalSettings, or ``theta_fn`` not callable.
    ValueError
        ``settings`` with ``known_dynamics`` or ``known_delay``: the consistent filtering of the
        regressor is in the sampled form only (the sampled and digital engines).

    Examples
    --------
    >>> from polyctl.regulator import physical as phys
    >>> from polyctl.regulator.blocks import physical_block
    >>> blk = physical_block(phys.PhysicalSettings.from_params(pc.ActuatorParams.paper()))
    >>> blk.input_labels, blk.output_labels[:2], blk.nstates
    (['r', 'y', 'noise'], ['V', 'V_cmd'], 104)
    """
    if not isinstance(settings, phys.PhysicalSettings):
        raise TypeError(f"settings must be a PhysicalSettings, got {type(settings).__name__}")
    if theta_fn is not None and not callable(theta_fn):
        raise TypeError(f"theta_fn must be callable t -> log-parameters, got "
                        f"{type(theta_fn).__name__}")
    check_str(name, "name")
    st = settings
    if st.known_order:
        raise ValueError("the physical controller's continuous form has no known_dynamics / "
                         "known_delay filtering of its regressor (the sampled form has): run "
                         "engine='digital' or engine='sampled', or clear them")
    x0 = phys.initial_state(st)
    sl = phys.layout(st.n_modes)["theta"]

    def full(t, x):
        xf = x0 + x
        if theta_fn is not None:
            xf[sl] = theta_fn(t)
        return xf

    def updfcn(t, x, u, params):
        return phys.derivative(full(t, x), u[0], u[1] + u[2], st)

    def outfcn(t, x, u, params):
        xf = full(t, x)
        V = float(phys.control_output(xf, u[0], u[1] + u[2], st))
        return np.concatenate([[V, V], xf[sl]])

    return ct.nlsys(updfcn, outfcn, name=name, inputs=["r", "y", "noise"],
                    outputs=["V", "V_cmd", "ln_alpha", "ln_beta", "ln_tau", "ln_kappa"],
                    states=[f"x{i}" for i in range(x0.size)])

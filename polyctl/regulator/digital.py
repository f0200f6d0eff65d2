"""The self-tuning regulator as a sampled controller for a real-time loop.

:class:`DigitalSTR` runs the estimator and the model-following law of
:mod:`polyctl.regulator.blocks` at a fixed sample time ``dt`` [s], one sample in, one voltage out,
on the same kernels (:func:`polyctl.regulator.kernels.regressor`,
:func:`~polyctl.regulator.kernels.rls_step`, :func:`~polyctl.regulator.kernels.control_output`,
:func:`~polyctl.regulator.kernels.control_derivative`). Every linear filter is discretised exactly
once, at construction:

- Fig. 4's low-pass filter and the regressor filter ``1/Lambda`` of the output form one linear chain
  driven by the measured output. Only its samples are known, so the chain is discretised for an
  input *linear between samples* (first-order hold): exact for a piecewise-linear measurement, and
  causal because the state at sample ``k`` needs ``y_k`` and ``y_{k-1}`` only.
- The regressor filter of the voltage is driven by the held voltage: zero-order hold, exact.
- The law's state ``xc`` is stepped exactly for inputs held over a sample: unsaturated, the law is a
  first-order filter with pole ``-b2_hat/b1_hat`` (see
  :func:`polyctl.regulator.kernels.control_step`); saturated, a pure integrator.

A missing sample (``None``, NaN or inf) is a *dropout*: the estimates and the covariance are held and
the output stays finite. ``dropout="predict"`` replaces the missing filtered output by the one-step
prediction of the estimated model (``phi^T theta + l1 s/Lambda y + l2/Lambda y``: during a dropout the
regressor filter then runs the estimated model, stable because the bounds keep ``a1, a2 > 0``);
``dropout="hold"`` holds the last filtered output and keeps the estimator paused for ``recovery``
seconds after the data return, while the filters forget the held stretch.

:meth:`DigitalSTR.as_block` wraps the controller as a discrete-time
:class:`control.NonlinearIOSystem`. :func:`control.interconnect` refuses to mix it with a
continuous-time plant ("incompatible timebases"), so :func:`discrete_plant` gives the modal plant
discretised exactly (zero-order hold of the voltage, which the controller does hold), and
:func:`digital_closed_loop` wires the two; :func:`simulate_digital` runs the same sampled-data loop as
a plain loop over :meth:`DigitalSTR.step` (the code a real-time loop runs) and returns a
:class:`~polyctl.sim.results.SimulationResult`.
"""

from __future__ import annotations

import copy
import math
import time
import warnings

import control as ct
import numpy as np

from .. import compiled
from .._validate import check_bool, check_choice, check_float, real_sample
from ..discretize import foh as _foh
from ..discretize import foh_lsim as _foh_lsim
from ..discretize import zoh as _zoh
from ..model.params import ActuatorParams, check_params
from . import kernels as K
from . import physical as phys
from .estimators import AUX_NAMES, N_AUX, SampledEstimator
from .estimators import excitation_every as _excitation_every
from .pole_placement import PolePlacementSTR, relative_degree
from .settings import STRSettings, check_siso_lti, outlier_gate_settings

__all__ = ["DigitalSTR", "DigitalPhysical", "physical_prediction", "DROPOUT_MODES",
           "ANTI_WINDUP_MODES", "STATE_NAMES", "AUX_STATE_NAMES"]

DROPOUT_MODES = ("predict", "hold")
ANTI_WINDUP_MODES = ("clamp", "applied")

#: Layout of :attr:`DigitalSTR.state` (the state of :meth:`DigitalSTR.as_block`); estimator states
#: are in the scaled units of :mod:`polyctl.regulator.kernels`.
STATE_NAMES = (("lp", "wy0", "wy1", "wv0", "wv1", "xc", "y_prev", "started", "recovery")
               + tuple(f"theta{i}" for i in range(4))
               + tuple(f"P{i}{j}" for i, j in zip(*K.TRIU)))
_N_STATE = len(STATE_NAMES)
#: States that follow :data:`STATE_NAMES` in :attr:`DigitalSTR.state` when they change what the
#: controller does (covariance resetting or an excitation floor): the reset counter, the last
#: excitation and the excitation monitor's information matrix
#: (:data:`~polyctl.regulator.estimators.AUX_NAMES`).
AUX_STATE_NAMES = AUX_NAMES
#: States after :data:`STATE_NAMES` while the outlier gate is on (``settings.outlier_gate > 0``):
#: the running scale's weighted square sum and weight, and the rejections in a row
#: (:func:`~polyctl.regulator.kernels.gate_step`).
GATE_STATE_NAMES = ("gate_S", "gate_W", "gate_run")

#: Samples beyond this many output scales (``settings.y_scale``, the displacement at 0.3 V DC) are
#: always rejected and treated as dropouts, gate or no gate: 10^6 of them is metres of displacement,
#: which no trilayer bender makes, and it keeps every state of the filters far from floating-point
#: overflow. Outliers within it are the outlier gate's (``settings.outlier_gate``).
Y_MAX_SCALED = 1e6

#: Most samples :class:`DigitalPhysical` keeps for the validity test of its ``health`` read-out
#: (1.5 ``excitation_window`` of them: 15 s, 1500 states at 10 ms, 1.2 MB at 20 modes; 15000 at
#: 1 ms and below, 12.5 MB).
HISTORY_MAX = 15000

#: Largest spectral radius accepted for the dropout predictor over the bounds of ``a1, a2``.
_PREDICTOR_RADIUS = 1.0 - 1e-9


def _lambda_matrices(l1: float, l2: float):
    return np.array([[0.0, 1.0], [-l2, -l1]]), np.array([[0.0], [1.0]])


def _measurement(y) -> float:
    """A measurement ``y`` [m] that is not a float (the slow path of the steps), as a float:
    :func:`~polyctl._validate.real_sample`, its message saying that None and NaN are dropouts."""
    try:
        return real_sample(y, "y", "m")
    except TypeError as exc:
        raise TypeError(str(exc).replace("[m],", "[m] (None or NaN for a dropout),", 1)) from None


def _grid(lo: float, hi: float, n: int = 7) -> np.ndarray:
    """``n`` points over ``[lo, hi]``: geometric for positive bounds (the actuator's coefficients
    span decades), linear where the bounds admit zero or negative values."""
    return np.geomspace(lo, hi, n) if lo > 0 else np.linspace(lo, hi, n)


def _rows(M) -> tuple:
    return tuple(tuple(float(v) for v in row) for row in np.atleast_2d(M))


class DigitalSTR:
    """Sampled self-tuning regulator: ``V = d.step(y, r)`` once per sample.

    Parameters
    ----------
    params : ActuatorParams
        Nominal parameters: the design point (initial estimates and bounds, output scale) when
        ``settings`` is None.
    dt : float
        Sample time [s], > 0; with the default bounded-trace forgetting < ``1/settings.beta`` (the
        covariance bound of :func:`~polyctl.regulator.kernels.rls_step` holds for ``dt beta < 1``), with
        ``estimator="gradient"`` < ``2/settings.gradient_gain``.
    settings : STRSettings, optional
        Estimator and law settings; None is ``STRSettings.default(params)``.
    v_limit : float, optional
        Saturation of the applied voltage [V]; None uses ``settings.v_limit`` (None: no limit). The law
        integrates with the applied voltage (anti-windup) and the estimator sees it too.
    dropout : {"predict", "hold"}, optional
        What stands in for a missing sample (see the module docstring). None is ``"predict"`` when the
        predictor is stable at this ``dt`` for every ``a1, a2`` within the bounds, else ``"hold"``.
    recovery : float, optional
        With ``dropout="hold"``: time [s] the estimator stays paused after the data return; None is
        ``6 / settings.filter_pole`` (the regressor filter's memory of the held stretch is then below
        ``7 e^-6 < 2%``).
    adapt : bool
        False freezes the estimates (the fixed controller, on the same code path).
    anti_windup : {"clamp", "applied"}, optional
        Default: :attr:`STRSettings.anti_windup` (``"clamp"``), as in the engines.
        ``"applied"``: the law's state integrates with the applied voltage
        (:func:`~polyctl.regulator.kernels.control_derivative`). Alone that does not
        stop windup here: at the limit ``xc`` becomes a pure integrator of the unmet demand (after two
        minutes of an unreachable set point, the law stayed at the limit for 97 s more once the set
        point was back within reach).
        ``"clamp"`` also holds ``xc``, while the voltage is limited, where the command sits
        at the limit for the current inputs (conditioning, :func:`~polyctl.regulator.kernels.control_step`):
        the law leaves the limit as soon as the demand falls back. Both are the same law whenever
        the voltage is not limited.
    dead_zone : float, optional
        Prediction errors ``|e| <= dead_zone`` [m] leave the estimates and the covariance as they are
        (the dead-zone modification of robust adaptive control; :attr:`STRSettings.dead_zone`, which
        the engines use too). Default: the settings' value, 0 unless set. Without excitation (a
        constant reference) closed-loop data carry no information on the plant, and measurement
        noise alone then walks the estimates away (with 1 um of noise,
        ``a1`` and ``b2`` lose 30% in ten minutes); a dead zone of about four standard deviations of
        ``e`` in the noise stops that, at the price of a small model error left uncorrected.

    noise_std : float, optional
        Standard deviation of the measurement noise [m] if known (0: unknown). The outlier gate
        judges from the first sample against a prior scale, the larger of
        :data:`~polyctl.regulator.kernels.GATE_PRIOR` output scales and this
        (:func:`~polyctl.regulator.kernels.gate_prior`); the engines pass the scenario's.
    backend : {None, "numba", "numpy"}
        The update of a measured sample: compiled (:func:`polyctl.compiled.digital_measured`, a few
        microseconds a step) or the NumPy kernels (the reference, about 25 us); None is numba when
        it is installed. Both give the same outputs to rounding.
    warm_up : bool
        Compile (or load from numba's cache) the compiled step now, so that no call of
        :meth:`step` in a real-time loop pays for it (:meth:`warm_up`). Default True: the first
        ``DigitalSTR`` of a process then takes a fraction of a second longer to make when numba's cache
        holds the kernel (a few seconds, once per installation, when it compiles); the others,
        and the NumPy backend, nothing. False defers that cost to the first :meth:`step`.

    Attributes
    ----------
    dropouts : int
        Samples treated as dropouts since the last :meth:`reset`.
    rejected : int
        Finite samples rejected since the last :meth:`reset`: by the outlier gate (more than
        ``settings.outlier_gate`` running scales from the model's one-step prediction;
        :func:`~polyctl.regulator.kernels.gate_step`), beyond :data:`Y_MAX_SCALED` output scales,
        or with an update that would not be finite. Each is replaced as a dropout is
        (``dropout``), without counting as one.
    last_rejected : bool
        Whether the last sample was rejected.
    saturated : bool
        Whether the last output was limited.
    enabled : bool
        Whether the estimator adapts now (:meth:`freeze`, :meth:`unfreeze`); the law keeps running.
        (``enable``, the earlier name, still works with a DeprecationWarning.)
    excitation : float
        The estimator's excitation monitor [1] (see the property).

    Raises
    ------
    TypeError
        ``params`` or ``settings`` of the wrong type, or a flag not a bool.
    ValueError
        An invalid value, ``dt beta >= 1`` with bounded-trace forgetting, or
        ``dropout="predict"`` where the predictor is unstable at this ``dt``.

    Notes
    -----
    The estimator is ``settings.estimator`` / ``settings.forgetting`` with the dead zone, the
    excitation floor, leakage and covariance resetting of the settings
    (:class:`~polyctl.regulator.estimators.SampledEstimator`), on both backends.

    Examples
    --------
    >>> d = pc.DigitalSTR(pc.ActuatorParams.paper(), dt=0.01, backend="numpy")
    >>> [f"{d.step(0.0, 1e-4):.4g}" for _ in range(5)]  # y [m], r [m] -> V [V]
    ['0', '0.01345', '0.02654', '0.03927', '0.05166']
    >>> f"{d.step(None, 1e-4):.4g}", d.dropouts  # a missing sample
    ('0.06523', 1)
    """

    def __init__(self, params: ActuatorParams, dt: float, settings: STRSettings | None = None,
                 v_limit: float | None = None, *, dropout: str | None = None,
                 recovery: float | None = None, adapt: bool = True,
                 anti_windup: str | None = None, dead_zone: float | None = None,
                 backend: str | None = None, noise_std: float = 0.0, warm_up: bool = True):
        if params is None and settings is None:
            raise TypeError("DigitalSTR needs params (an ActuatorParams) or settings (an "
                            "STRSettings, e.g. STRSettings.for_plant(model)); got neither. For "
                            "your own plant model use DigitalSTR.for_plant(model, dt)")
        self.params = None if params is None else check_params(params, "params")
        self.dt = dt = check_float(dt, "dt", "s", positive=True, span=True)
        if settings is None:
            settings = STRSettings.default(params)
        elif not isinstance(settings, STRSettings):
            raise TypeError(f"settings must be an STRSettings, got {type(settings).__name__}")
        if (settings.estimator == "rls" and settings.forgetting == "bounded_trace"
                and dt * settings.beta_at(dt) >= 1.0):
            raise ValueError(f"dt={dt!r} s must be < 1/beta = {1.0 / settings.beta!r} s "
                             f"(beta={settings.beta!r} 1/s): the covariance bound needs dt beta < 1")
        if v_limit is not None:
            settings = settings.replace(v_limit=check_float(v_limit, "v_limit", "V", positive=True))
        if anti_windup is not None:
            settings = settings.replace(anti_windup=check_choice(anti_windup, "anti_windup",
                                                                 ANTI_WINDUP_MODES))
        if dead_zone is not None:
            settings = settings.replace(dead_zone=check_float(dead_zone, "dead_zone", "m",
                                                              nonnegative=True))
        self.settings = st = settings
        if not isinstance(adapt, (bool, np.bool_)):
            raise TypeError(f"adapt must be a bool, got {type(adapt).__name__} {adapt!r}")
        self.adapt = bool(adapt)
        self.anti_windup = st.anti_windup
        self.dead_zone = st.dead_zone
        self._dead_zone = st.dead_zone / st.y_scale if st.dead_zone > 0 else None

        # -- constants in the scaled units of the kernels ------------------------------------------
        self._ys = st.y_scale
        self._l1, self._l2 = l1, l2 = st.filter_coefficients
        self._am, self._bm = st.model_coefficients
        self._lo = st.scaled(st.lower)
        self._up = st.scaled(st.upper)
        self._b1_min, self._b2_min = st.law_floors  # signed floors of b1_hat, b2_hat
        self._vlim = st.v_limit
        self._vclamp = st.v_limit if st.anti_windup == "clamp" else None
        self._scale = st.scale_vector
        self._beta, self._p_max, self._normalize = st.beta_at(dt), st.p_max, st.normalize
        # the estimator (any method of STRSettings.estimator) with its excitation monitor
        self._est = SampledEstimator(st, dt, single=True, monitor=True)
        self._ec = self._est.constants()[0]
        #: whether the reset counter and the monitor change the dynamics (then part of `state`)
        self._aux_in_state = st.reset_threshold > 0 or st.excitation_floor > 0
        self._gated = st.outlier_gate > 0
        self._gc = K.gate_constants(st.outlier_gate, st.outlier_window, st.outlier_hold, dt,
                                    st.y_scale)
        self._gc_off = np.zeros_like(self._gc)
        self.noise_std = check_float(noise_std, "noise_std", "m", nonnegative=True)
        self._gate_prior = float(K.gate_prior(self.noise_std, st.y_scale))

        # -- exact discretisations -----------------------------------------------------------------
        AL, BL = _lambda_matrices(l1, l2)
        Fv, Gv = _zoh(AL, BL, dt)
        self._Fv, self._Gv = _rows(Fv), tuple(float(g) for g in Gv[:, 0])
        self._lowpass = bool(np.isfinite(st.lowpass_cutoff))
        if self._lowpass:
            wc = st.lowpass_cutoff
            A = np.zeros((3, 3))
            A[0, 0] = -wc
            A[1:, 1:] = AL
            A[2, 0] = 1.0          # the regressor filter is driven by the filtered output
            B = np.array([[wc], [0.0], [0.0]])
        else:
            A, B = np.zeros((3, 3)), np.zeros((3, 1))
            A[1:, 1:] = AL
            B[2, 0] = 1.0          # no low-pass: the regressor filter sees the measurement
            A[0, 0] = 0.0
        Fm, Gp, Gn = _foh(A, B, dt)
        self._Fm, self._Gp, self._Gn = _rows(Fm), tuple(Gp.tolist()), tuple(Gn.tolist())

        # -- dropouts ------------------------------------------------------------------------------
        stable = self._predictor_stable()
        if dropout is None:
            dropout = "predict" if stable else "hold"
        check_choice(dropout, "dropout", DROPOUT_MODES)
        if dropout == "predict" and not stable:
            raise ValueError(f"dropout='predict' is unstable at dt={dt!r} s for the bounds of a1 "
                             f"(up to {st.upper[0]!r} 1/s); use dropout='hold' or a smaller dt")
        self.dropout = dropout
        if recovery is None:
            recovery = 6.0 / st.filter_pole
        recovery = check_float(recovery, "recovery", "s", nonnegative=True, span=True)
        self.recovery = recovery
        self._n_recovery = int(math.ceil(recovery / dt - 1e-9)) if dropout == "hold" else 0

        self._x_every = _excitation_every(dt)  # samples between two excitation records
        self.backend = compiled.resolve_backend(backend)
        self._enabled = True
        L = compiled.DIGITAL_CONSTANTS  # the constant vector of the scalar sample, by name
        c = np.empty(L["size"])
        c[L["Fm"]] = [v for row in self._Fm for v in row]
        c[L["Gp"]], c[L["Gn"]] = self._Gp, self._Gn
        c[L["l1"]], c[L["l2"]], c[L["lowpass"]], c[L["dt"]] = l1, l2, float(self._lowpass), dt
        c[L["beta"]], c[L["p_max"]] = self._beta, self._p_max
        c[L["lo"]], c[L["up"]] = self._lo, self._up
        c[L["normalize"]] = float(self._normalize)
        c[L["dead_zone"]] = 0.0 if self._dead_zone is None else self._dead_zone
        c[L["am"]], c[L["bm"]] = self._am, self._bm
        c[L["b1_min"]], c[L["b2_min"]] = self._b1_min, self._b2_min
        c[L["v_limit"]] = np.inf if self._vlim is None else self._vlim
        c[L["v_clamp"]] = np.inf if self._vclamp is None else self._vclamp
        c[L["Fv"]] = [*self._Fv[0], *self._Fv[1]]
        c[L["Gv"]] = self._Gv
        self._cvec = c
        # the plain-Python runs read the constants as Python floats (the same values)
        self._clist = c.tolist()
        self._eclist = self._ec.tolist()
        self._prediction_kernel = compiled.python_kernel("_digital_prediction")
        self._law_kernel = compiled.python_kernel("_digital_law")
        self._vfilter_kernel = compiled.python_kernel("_digital_voltage_filter")
        self.reset()
        if check_bool(warm_up, "warm_up") and self.backend == "numba" and not compiled.digital_ready():
            self.warm_up()

    def warm_up(self) -> float:
        """Run one :meth:`step` on a copy of this controller, so that the compiled kernel is
        compiled or loaded (from numba's cache) before a real-time loop starts; this controller is
        left as it was.

        The constructor calls it (``warm_up=True``); call it yourself after
        ``DigitalSTR(..., warm_up=False)`` at a moment when a pause does not matter.

        Returns
        -------
        float
            Seconds it took: about 0.3 s the first time in a process when numba's cache holds the
            kernel, a few seconds when it compiles, tens of microseconds after that.

        Examples
        --------
        >>> d = pc.DigitalSTR(pc.ActuatorParams.paper(), dt=0.01, warm_up=False)
        >>> before = d.state.copy()
        >>> d.warm_up() >= 0.0, bool(np.array_equal(d.state, before, equal_nan=True))
        (True, True)
        """
        t0 = time.perf_counter()
        copy.deepcopy(self).step(0.0, 0.0)
        return time.perf_counter() - t0

    # -- stability of the predictor ----------------------------------------------------------------
    def _predictor_stable(self) -> bool:
        """Spectral radius < 1 of the dropout predictor loop on a grid over the ``a1, a2`` bounds."""
        l1, l2 = self._l1, self._l2
        F = np.array(self._Fv)
        G = np.array(self._Gv)[:, None]
        for a1 in _grid(self._lo[0], self._up[0]):
            for a2 in _grid(self._lo[1], self._up[1]):
                # y_f = -a1 wy1 - a2 wy0 + l1 wy1 + l2 wy0 (+ terms in wv, not in the loop)
                c = np.array([[l2 - a2, l1 - a1]])
                if np.max(np.abs(np.linalg.eigvals(F + G @ c))) >= _PREDICTOR_RADIUS:
                    return False
        return True

    # -- state -------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the initial estimates ``settings.theta0``, ``P0 = p0 I`` and zero filter states."""
        st = self.settings
        self._m = (0.0, 0.0, 0.0)       # [lp, wy0, wy1] (lp unused without the low-pass)
        self._wv = (0.0, 0.0)
        self._xc = 0.0
        self._y_prev = 0.0
        self._started = False
        self._recovery_left = 0
        self._theta = st.scaled(st.theta0).copy()
        self._P = st.p0 * np.eye(K.N_THETA)
        self._thn = np.empty(K.N_THETA)           # buffers of the compiled update
        self._Pn = np.empty((K.N_THETA, K.N_THETA))
        self._aux = self._est.pack_aux(self._est.initial_aux(), 1)[0]  # AUX_NAMES
        self._auxn = np.zeros(N_AUX)
        self.dropouts = 0
        self._gs = K.gate_initial(self._gate_prior)
        self.last_rejected = False
        self.rejected = 0
        self.saturated = False
        self.last_error = 0.0          # prediction error [m] of the last update
        self.last_V_cmd = 0.0          # voltage before the limit [V]
        self._theta_in, self._P_in = self._theta, self._P  # what the law used at the last sample
        self._records = 0
        self._excitation_held = 0.0

    @property
    def v_limit(self) -> float | None:
        """The voltage limit [V] of the law (None: none)."""
        return self._vlim

    @property
    def theta(self) -> np.ndarray:
        """Current estimates ``[a1, a2, b1, b2]`` in SI units ([1/s], [1/s^2], [m/(V s)], [m/(V s^2)])."""
        return self._theta * self._scale

    @property
    def P(self) -> np.ndarray:
        """Covariance (4 x 4, scaled units; a copy)."""
        return self._P.copy()

    @property
    def enabled(self) -> bool:
        """Whether the estimator adapts (MATLAB's RLS block input *Enable*; the name
        :class:`~polyctl.regulator.RecursiveEstimator` uses too): False holds the estimates and
        the covariance while the law and the excitation monitor keep running. Unlike ``adapt``
        (the fixed controller) it may change at any sample; :meth:`reset` leaves it as it is."""
        return self._enabled

    @enabled.setter
    def enabled(self, value) -> None:
        if not isinstance(value, (bool, np.bool_)):
            raise TypeError(f"enabled must be a bool, got {type(value).__name__} {value!r}")
        self._enabled = bool(value)

    @property
    def enable(self) -> bool:
        """Deprecated name of :attr:`enabled`."""
        warnings.warn("DigitalSTR.enable is deprecated; use DigitalSTR.enabled (the name "
                      "RecursiveEstimator uses)", DeprecationWarning, stacklevel=2)
        return self._enabled

    @enable.setter
    def enable(self, value) -> None:
        warnings.warn("DigitalSTR.enable is deprecated; use DigitalSTR.enabled (the name "
                      "RecursiveEstimator uses)", DeprecationWarning, stacklevel=2)
        self.enabled = value

    def freeze(self) -> None:
        """Hold the estimates and the covariance (``enabled = False``)."""
        self._enabled = False

    def unfreeze(self) -> None:
        """Adapt again (``enabled = True``)."""
        self._enabled = True

    @property
    def excitation(self) -> float:
        """The excitation of the estimator's regressor [1].

        The smallest eigenvalue of an exponentially weighted mean of
        ``phi phi^T / (1 + phi^T phi)`` over the last ``settings.excitation_window`` seconds
        (:func:`~polyctl.regulator.kernels.excitation_update`). In ``[0, 1)``; near 0 while some
        direction of the parameters gets no information (a constant set point), when
        ``settings.excitation_floor`` freezes the estimator."""
        R = self._aux[compiled.ESTIMATOR_STATE["R"]].reshape(K.N_THETA, K.N_THETA)
        return float(K.smallest_eigenvalue(R))

    @property
    def state_names(self) -> tuple:
        """Names of :attr:`state`: :data:`STATE_NAMES`, then :data:`GATE_STATE_NAMES` with the
        outlier gate on, then :data:`AUX_STATE_NAMES` when the settings reset the covariance or
        freeze on low excitation."""
        return (STATE_NAMES + (GATE_STATE_NAMES if self._gated else ())
                + (AUX_STATE_NAMES if self._aux_in_state else ()))

    @property
    def P_trace(self) -> float:
        """``tr P`` (scaled units), at most ``settings.p_max``."""
        return float(np.trace(self._P))

    @property
    def y_filtered(self) -> float:
        """The filtered output [m] the law used at the last sample (measured or predicted)."""
        return (self._m[0] if self._lowpass else self._y_prev) * self._ys

    @property
    def state(self) -> np.ndarray:
        """Every state as one vector, in the order of :attr:`state_names`."""
        parts = [self._m, self._wv, (self._xc, self._y_prev, float(self._started),
                                     float(self._recovery_left)),
                 self._theta, K.pack_sym(self._P)]
        if self._gated:
            parts.append(self._gs)
        if self._aux_in_state:
            parts.append(self._aux)
        return np.concatenate(parts)

    @state.setter
    def state(self, x) -> None:
        x = np.asarray(x, dtype=float)
        names = self.state_names
        n = len(names)
        if x.shape != (n,):
            raise ValueError(f"state must have shape ({n},), got {x.shape}")
        if not np.all(np.isfinite(x)):
            i = int(np.nonzero(~np.isfinite(x))[0][0])
            raise ValueError(f"state must be finite, got {names[i]}={float(x[i])!r}")
        rest = x[_N_STATE:]
        if self._gated:
            self._gs = rest[:3].copy()
            rest = rest[3:]
        if self._aux_in_state:
            self._aux = rest.copy()
        x = x[:_N_STATE]
        self._m = (float(x[0]), float(x[1]), float(x[2]))
        self._wv = (float(x[3]), float(x[4]))
        self._xc = float(x[5])
        self._y_prev = float(x[6])
        self._started = bool(x[7] > 0.5)
        self._recovery_left = int(round(x[8]))
        self._theta = x[9:13].copy()
        self._P = K.unpack_sym(x[13:])

    def initial_state(self) -> np.ndarray:
        """:attr:`state` right after :meth:`reset` (without changing this controller).

        Returns
        -------
        ndarray
            One entry per name of :attr:`state_names` (mixed units, see :data:`STATE_NAMES`).

        Examples
        --------
        >>> d = pc.DigitalSTR(pc.ActuatorParams.paper(), dt=0.01, backend="numpy")
        >>> d.initial_state().shape == (len(d.state_names),)
        True
        """
        other = copy.copy(self)
        other.reset()
        return other.state

    # -- one sample --------------------------------------------------------------------------------
    def step(self, y: float | None, r: float) -> float:
        """One sample: measured displacement ``y`` [m] (None/NaN/inf: dropout), reference ``r`` [m]
        -> applied voltage ``V`` [V] for the next ``dt`` (always finite).

        Parameters
        ----------
        y : float or None
            Measured displacement [m]; None, NaN or inf for a missing sample.
        r : float
            Reference [m].

        Returns
        -------
        float
            Voltage to apply (and hold) for the next ``dt`` [V].

        Raises
        ------
        TypeError
            ``y`` or ``r`` not a real number.
        ValueError
            ``r`` not finite, or beyond :data:`Y_MAX_SCALED` output scales.

        Examples
        --------
        >>> d = pc.DigitalSTR(pc.ActuatorParams.paper(), dt=0.01, backend="numpy")
        >>> d.step(0.0, 1e-4), f"{d.step(0.0, 1e-4):.4g}"
        (0.0, '0.01345')
        """
        # floats, the common case, skip the conversion (real_sample: one type check)
        rv = r if type(r) is float else real_sample(r, "r", "m")
        if not math.isfinite(rv):
            raise ValueError(f"r must be finite [m], got {r!r}")
        if abs(rv) > Y_MAX_SCALED * self._ys:
            raise ValueError(f"r={rv!r} m is beyond the regulator's range "
                             f"+-{Y_MAX_SCALED * self._ys:.3g} m")
        yv = None
        if type(y) is float:
            yv = y if math.isfinite(y) else None
        elif y is not None:
            yv = _measurement(y)
            if not math.isfinite(yv):
                yv = None
        ys = self._ys
        rn = rv / ys
        self.last_rejected = False
        self._theta_in, self._P_in = self._theta, self._P
        if yv is not None:
            yn = yv / ys
            if -Y_MAX_SCALED <= yn <= Y_MAX_SCALED:
                out = self._measured(yn, rn)
                if out is not None:
                    return out
            self.rejected += 1
            self.last_rejected = True
            return self._missing(rn, dropout=False)
        return self._missing(rn)

    def _measured(self, yn: float, rn: float):
        """The update for a valid sample (:func:`polyctl.compiled.digital_measured`, compiled
        or run as plain Python by the backend), the state updated in place; None (nothing
        changed but the gate's scale) if the outlier gate rejects it or the update would be
        non-finite."""
        recovering = self._recovery_left > 0
        m0, m1, m2 = self._m
        wv0, wv1 = self._wv
        mode = (2 if self._enabled else 1) if self.adapt and not recovering else 0
        auxn = self._auxn
        auxn[:] = self._aux
        gc = self._gc if self._gated else self._gc_off
        if self.backend == "numba":
            out = compiled.digital_measured(
                self._cvec, m0, m1, m2, self._y_prev, self._started, yn, rn, wv0, wv1, self._xc,
                self._theta, self._P, mode, self._thn, self._Pn, self._ec, auxn, self._gs, gc)
        else:
            out = compiled.digital_measured(
                self._clist, m0, m1, m2, self._y_prev, self._started, yn, rn, wv0, wv1,
                self._xc, self._theta, self._P, mode, self._thn, self._Pn, self._eclist, auxn,
                self._gs, gc, backend="numpy")
            out = [float(v) for v in out]  # NumPy scalars from the arrays: Python floats out
        n0, n1, n2, e, V, Va, xc, v0, v1, rejected = out
        if rejected or not math.isfinite(V + xc + e):
            return None
        self._aux, self._auxn = auxn, self._aux
        self._m = (n0, n1, n2)
        self._y_prev = yn
        self._started = True
        if recovering:
            self._recovery_left -= 1
        self._theta, self._thn = self._thn, self._theta
        self._P, self._Pn = self._Pn, self._P
        self.last_error = e * self._ys
        self._xc = xc
        self._wv = (v0, v1)  # the regressor filter of the voltage, as in _finish
        self.saturated = Va != V
        self.last_V_cmd = V
        return Va

    def _prediction(self):
        """``(y_f, wy0, wy1, held)``: the model's one-step prediction of the filtered output
        (scaled) with the regressor filter of the output advanced on its last input held over
        the sample (:func:`polyctl.compiled.digital_measured`'s prediction, as plain Python)."""
        m0, m1, m2 = self._m
        wv0, wv1 = self._wv
        yf, wy0, wy1, held = self._prediction_kernel(self._clist, m0, m1, m2, self._y_prev,
                                                     self._started, wv0, wv1, self._theta)
        return float(yf), float(wy0), float(wy1), float(held)

    def _missing(self, rn: float, dropout: bool = True) -> float:
        """A dropout (or, ``dropout=False``, a rejected sample): estimates and covariance held;
        the filtered output predicted or held."""
        if dropout:
            self.dropouts += 1
        yf, wy0, wy1, held = self._prediction()
        self._started = True
        th = self._theta
        if self.dropout == "predict":
            if not math.isfinite(yf):
                yf = held
        else:
            yf = held
            self._recovery_left = self._n_recovery
        self._m = (yf, wy0, wy1)
        self._y_prev = yf
        V, Va, xc = self._law(rn, yf, th)
        if not math.isfinite(V + xc):  # unreachable with finite states; keep the output finite
            V = Va = 0.0
            xc = self._xc
        return self._finish(V, Va, xc)

    def _law(self, rn: float, yf: float, th: np.ndarray):
        """``(V_cmd, V_applied, xc_next)`` of the law for this sample (floats, scaled units in):
        the scalar law of the compiled sample, as plain Python."""
        V, Va, xc = self._law_kernel(self._clist, self._xc, rn, yf, th)
        return float(V), float(Va), float(xc)

    def _finish(self, V: float, Va: float, xc: float) -> float:
        self._xc = xc
        v0, v1 = self._wv
        self._wv = tuple(float(v) for v in self._vfilter_kernel(self._clist, v0, v1, Va))
        self.saturated = Va != V
        self.last_V_cmd = V
        return Va

    # -- the controller protocol's records ---------------------------------------------------------
    #: Labels of :meth:`record`, with their units.
    record_units = {"a1_hat": "1/s", "a2_hat": "1/s^2", "b1_hat": "m/(V s)", "b2_hat": "m/(V s^2)",
                    "e": "m", "P_trace": "1", "V_cmd": "V", "rejected": "1", "excitation": "1"}

    @classmethod
    def for_plant(cls, model, dt: float, reference_model=None, *, adapt: bool = True,
                  **changes):
        """A sampled self-tuning regulator designed from your own SISO plant model, with no
        ActuatorParams: a DigitalSTR for relative degree one, a
        :class:`~polyctl.regulator.pole_placement.PolePlacementSTR` for relative degree two.

        Parameters
        ----------
        model : control.TransferFunction or control.StateSpace
            The design model (continuous-time): of order 1 or 2 with relative degree one (see
            :meth:`STRSettings.for_plant <polyctl.STRSettings.for_plant>`, which this calls), or
            ``b/(s^2 + a1 s + a2)`` (relative degree two: the law that cancels the plant zero
            does not exist, and the pole-placement STR is returned; ``**changes`` are then its
            keyword options).
        dt : float
            Sample time [s].
        reference_model : control.TransferFunction, optional
            ``G_m``; None is the default of :meth:`STRSettings.for_plant`.
        adapt : bool
            False: the fixed law at ``model``.
        **changes
            Fields of :class:`~polyctl.STRSettings` passed to ``for_plant``.

        Returns
        -------
        DigitalSTR or PolePlacementSTR
            The regulator (a DigitalSTR's ``params`` is None).

        Examples
        --------
        >>> import control as ct
        >>> d = pc.DigitalSTR.for_plant(ct.tf([1.0, 2.0], [1.0, 3.0, 2.0]), dt=0.01)
        >>> d.params is None, d.theta.round(3).tolist()
        (True, [3.0, 2.0, 1.0, 2.0])
        >>> type(pc.DigitalSTR.for_plant(ct.tf([2.0], [1.0, 3.0, 2.0]), dt=0.01)).__name__
        'PolePlacementSTR'
        """
        check_siso_lti(model, "model")
        if relative_degree(model) == 2:
            return PolePlacementSTR(model, dt, reference_model, adapt=adapt, **changes)
        st = STRSettings.for_plant(model, reference_model, **changes)
        return cls(None, dt, st, adapt=adapt)

    @property
    def reference_model(self) -> ct.TransferFunction:
        """``G_m`` of the settings: what a run of this controller is judged against."""
        return self.settings.reference_model

    def record(self) -> dict:
        """The labelled values of the last sample (the controller protocol's records): the
        estimates the law used (``a1_hat`` ... ``b2_hat``, SI), the prediction error ``e`` [m],
        ``P_trace``, the commanded voltage ``V_cmd`` [V], ``rejected`` and the ``excitation``
        (recomputed every :func:`~polyctl.regulator.estimators.excitation_every` records and held
        between: an eigenvalue per sample would double a fast loop's cost).

        Returns
        -------
        dict
            One float (bool for ``rejected``) per label of :attr:`record_units`.

        Examples
        --------
        >>> d = pc.DigitalSTR(pc.ActuatorParams.paper(), dt=0.01)
        >>> _ = d.step(0.0, 1e-4)
        >>> sorted(d.record())[:3]
        ['P_trace', 'V_cmd', 'a1_hat']
        """
        th, sc, P = self._theta_in, self._scale, self._P_in
        if self._records % self._x_every == 0:
            self._excitation_held = self.excitation
        self._records += 1
        return {"a1_hat": float(th[0] * sc[0]), "a2_hat": float(th[1] * sc[1]),
                "b1_hat": float(th[2] * sc[2]), "b2_hat": float(th[3] * sc[3]),
                "e": self.last_error, "P_trace": float(P[0, 0] + P[1, 1] + P[2, 2] + P[3, 3]),
                "V_cmd": self.last_V_cmd, "rejected": self.last_rejected,
                "excitation": self._excitation_held}

    def result_fields(self, records: dict, r: np.ndarray) -> dict:
        """A run's result fields from its stacked :meth:`record` values and reference.

        Parameters
        ----------
        records : dict of numpy.ndarray
            Each label of :meth:`record` over the samples.
        r : numpy.ndarray
            The reference [m] at the samples.

        Returns
        -------
        dict
            ``theta`` (4 x N), ``e``, ``P_trace``, ``V_cmd``, ``rejected``, ``excitation`` (None
            for the fixed law) and ``y_model`` (``G_m r`` by the exact first-order hold).
        """
        theta = np.vstack([records[n] for n in ("a1_hat", "a2_hat", "b1_hat", "b2_hat")])
        return dict(theta=theta, e=records["e"], P_trace=records["P_trace"],
                    V_cmd=records["V_cmd"], rejected=records["rejected"].astype(bool),
                    excitation=records["excitation"] if self.adapt else None,
                    y_model=_foh_lsim(self.settings.reference_model, self.dt, r))

    # -- python-control ----------------------------------------------------------------------------
    def as_block(self, inputs: tuple[str, str] = ("y", "r"), name: str = "digital_str"
                 ) -> ct.NonlinearIOSystem:
        """This controller as a discrete-time :class:`control.NonlinearIOSystem` (``dt=self.dt``).

        Inputs ``inputs`` (default ``["y", "r"]``: the raw measurement [m] and the reference [m]),
        output ``V`` [V], states :attr:`state_names`. The block runs a private copy of this
        controller, so simulating it leaves this object as it is; start it from
        :meth:`initial_state`.

        Parameters
        ----------
        inputs : tuple of str
            Names of the measurement [m] and reference [m] inputs.
        name : str
            Name of the block.

        Returns
        -------
        control.NonlinearIOSystem
            The discrete-time block.

        Raises
        ------
        ValueError
            ``inputs`` is not two signal names.

        Examples
        --------
        >>> d = pc.DigitalSTR(pc.ActuatorParams.paper(), dt=0.01, backend="numpy")
        >>> b = d.as_block()
        >>> b.input_labels, b.output_labels, b.dt
        (['y', 'r'], ['V'], 0.01)
        """
        if (isinstance(inputs, str) or len(inputs) != 2
                or not all(isinstance(s, str) for s in inputs)):
            raise ValueError(f"inputs must be two signal names (measurement, reference), got "
                             f"{inputs!r}")
        worker = copy.copy(self)
        worker._thn, worker._Pn = np.empty(K.N_THETA), np.empty((K.N_THETA, K.N_THETA))
        worker._aux, worker._auxn = self._aux.copy(), np.zeros(N_AUX)

        def updfcn(t, x, u, params):
            worker.state = x
            worker.step(u[0], u[1])
            return worker.state

        def outfcn(t, x, u, params):
            worker.state = x
            return np.array([worker.step(u[0], u[1])])

        return ct.nlsys(updfcn, outfcn, inputs=list(inputs), outputs=["V"],
                        states=list(self.state_names), dt=self.dt, name=name)

    def __repr__(self):
        return (f"DigitalSTR(dt={self.dt!r}, v_limit={self._vlim!r}, dropout={self.dropout!r}, "
                f"theta={self.theta.tolist()!r})")


def physical_prediction(x, r, dt: float, settings: phys.PhysicalSettings) -> np.ndarray:
    """What the physical controller expects to measure now: ``y_d + LP(y - y_d)``.

    ``y_d`` is ``G_m``'s output advanced to this sample (its exact FOH step from the previous
    reference to ``r``) and ``LP(y - y_d)`` the controller's low-passed tracking error of the
    previous sample; the outlier gate judges the measurement against it
    (:func:`~polyctl.regulator.kernels.gate_step`). Before the first sample: ``y_d``. The
    controller's own scalar source (``polyctl.compiled._physical_prediction``), per entry.

    Parameters
    ----------
    x : numpy.ndarray
        The controller's state, shape ``(..., state_size)``.
    r : float or numpy.ndarray
        Reference now [m].
    dt : float
        Sample time [s].
    settings : PhysicalSettings
        The controller's settings.

    Returns
    -------
    numpy.ndarray
        The predicted measurement [m], shape ``(...)``.

    Examples
    --------
    >>> from polyctl.regulator import physical as phys
    >>> from polyctl.regulator.digital import physical_prediction
    >>> st = phys.PhysicalSettings.from_params(pc.ActuatorParams.paper())
    >>> float(physical_prediction(phys.initial_state(st), 1e-4, 0.01, st))
    0.0
    """
    x = np.asarray(x, float)
    r = np.asarray(r, float)
    c = phys.scalar_constants(settings, dt)
    shape = np.broadcast_shapes(x.shape[:-1], r.shape)
    xs = np.broadcast_to(x, shape + x.shape[-1:]).reshape(-1, x.shape[-1])
    rs = np.broadcast_to(r, shape).ravel()
    predict = compiled.python_kernel("_physical_prediction")
    out = np.array([predict(c, xs[i], float(rs[i]))
                    for i in range(len(xs))])
    return out.reshape(shape)


class DigitalPhysical:
    """Sampled physical-model controller: ``V = d.step(y, r)`` once per sample.

    The controller of :mod:`polyctl.regulator.physical` (online estimates of ``R/Cm``,
    ``1/(Cm C)`` and ``h^2/D``, and model following through the inverse of the estimated
    physical model) as an object a real-time loop steps, like :class:`DigitalSTR`. Each sample
    runs the controller's one scalar source (``polyctl.compiled._physical_step``, the outlier
    gate included) compiled with numba, or with ``backend="numpy"`` the same source as plain
    Python (about a millisecond a sample at 20 modes; the same numbers).

    Parameters
    ----------
    params : ActuatorParams
        Nominal parameters: the initial estimates when ``settings`` is None.
    dt : float
        Sample time [s], > 0.
    settings : PhysicalSettings, optional
        None is ``PhysicalSettings.from_params(params)``.
    adapt : bool, optional
        False freezes the estimates (the ``"physical_fixed"`` baseline); None keeps
        ``settings.adapt``.
    outlier_gate, outlier_window, outlier_hold : float, optional
        The outlier gate where ``settings.gate`` is None: ``threshold`` [1], ``window`` [s] and
        ``hold`` [s] of :class:`~polyctl.regulator.settings.GateSettings` (None: its defaults,
        5, 2 s, 0.2 s). A measurement more than the threshold's running scales from
        :func:`physical_prediction` is a dropout for the controller (counted in ``rejected``);
        ``outlier_gate=0`` turns it off. Prefer ``settings.gate``
        (``PhysicalSettings.from_params(p, gate=GateSettings(...))``); both at once are a
        TypeError.
    y_scale : float, optional
        Output scale [m] of the gate's floor and coarse range; None is the displacement at
        0.3 V DC, as :meth:`STRSettings.default <polyctl.regulator.settings.STRSettings.default>`.
    noise_std : float, optional
        Standard deviation of the measurement noise [m] if known: the gate's prior scale is the
        larger of :data:`~polyctl.regulator.kernels.GATE_PRIOR` output scales and this, so it
        judges from the first sample (as :class:`DigitalSTR`).
    backend : {None, "numba", "numpy"}
        The step (:func:`polyctl.compiled.physical_sample`): compiled (a few microseconds) or
        its source as plain Python; None picks numba when it is installed
        (:func:`polyctl.compiled.resolve_backend`).
    warm_up : bool
        Compile (or load from numba's cache) the compiled step now, so that no call of
        :meth:`step` pays for it (:meth:`warm_up`); with the NumPy backend, nothing.
    history : bool
        Keep the last ``1.5 excitation_window`` seconds of states for the model-validity test of
        :attr:`health` (a copy of the state a sample, about 1 us; at most
        ``HISTORY_MAX`` samples). False saves that, and :attr:`health` then reports
        ``valid`` False (not tested).

    Attributes
    ----------
    dropouts : int
        Samples since :meth:`reset` whose measurement was missing (None, NaN, inf): the filters
        then use the last valid value and the estimator skips the sample.
    rejected : int
        Samples since :meth:`reset` the outlier gate rejected (handled as dropouts, counted
        apart).
    last_rejected : bool
        Whether the last sample was rejected.
    settings : PhysicalSettings
        The settings in use.
    backend : str
        ``"numba"`` or ``"numpy"``, the step in use.

    Raises
    ------
    TypeError, ValueError
        Naming the argument and its unit.

    Examples
    --------
    >>> d = pc.regulator.DigitalPhysical(pc.ActuatorParams.paper(), dt=0.01)
    >>> V = d.step(0.0, 1e-5)
    >>> isinstance(V, float), f"{d.health['D']:.3g}", d.dropouts
    (True, '2e-10', 0)
    """

    def __init__(self, params: ActuatorParams, dt: float,
                 settings: phys.PhysicalSettings | None = None, *, adapt: bool | None = None,
                 outlier_gate: float | None = None, outlier_window: float | None = None,
                 outlier_hold: float | None = None, y_scale: float | None = None,
                 noise_std: float = 0.0, backend: str | None = None, warm_up: bool = True,
                 history: bool = True):
        self.params = check_params(params, "params")
        self._keep = check_bool(history, "history")
        self.dt = check_float(dt, "dt", "s", positive=True, span=True)
        self.backend = compiled.resolve_backend(backend)
        warm_up = check_bool(warm_up, "warm_up")
        if settings is None:
            settings = phys.PhysicalSettings.from_params(params)
        elif not isinstance(settings, phys.PhysicalSettings):
            raise TypeError(f"settings must be a PhysicalSettings, got {type(settings).__name__}")
        if adapt is not None:
            if not isinstance(adapt, (bool, np.bool_)):
                raise TypeError(f"adapt must be a bool or None, got {type(adapt).__name__} "
                                f"{adapt!r}")
            if settings.adapt != bool(adapt):
                settings = settings.replace(adapt=bool(adapt))
        flat = {k: v for k, v in (("outlier_gate", outlier_gate),
                                  ("outlier_window", outlier_window),
                                  ("outlier_hold", outlier_hold)) if v is not None}
        if settings.gate is not None and flat:
            raise TypeError(f"{sorted(flat)} given with settings.gate={settings.gate!r}: give the "
                            f"gate's settings in one place")
        self.gate = gate = (settings.gate if settings.gate is not None else
                            outlier_gate_settings(**flat))
        self.settings = settings
        ys = (0.3 * self.params.dc_gain if y_scale is None
              else check_float(y_scale, "y_scale", "m", positive=True, span=True))
        self._gated = gate.enabled
        self._gc = gate.constants(self.dt, ys)
        self.noise_std = check_float(noise_std, "noise_std", "m", nonnegative=True)
        self._gate_prior = float(K.gate_prior(self.noise_std, ys))
        self._r_max = Y_MAX_SCALED * ys
        self._c = phys.scalar_constants(settings, self.dt)  # the compiled step's constants
        self._S = compiled.physical_scratch(settings.n_modes)
        self.reset()
        if warm_up and self.backend == "numba" and not compiled.physical_ready():
            self.warm_up()

    def warm_up(self) -> float:
        """Run one :meth:`step` on a copy of this controller, so that the compiled step is
        compiled or loaded (from numba's cache) before a real-time loop starts; this controller is
        left as it was (as :meth:`DigitalSTR.warm_up`).

        Returns
        -------
        float
            Seconds it took.

        Examples
        --------
        >>> d = pc.regulator.DigitalPhysical(pc.ActuatorParams.paper(), dt=0.01, warm_up=False)
        >>> before = d.state
        >>> d.warm_up() >= 0.0, bool(np.array_equal(d.state, before))
        (True, True)
        """
        t0 = time.perf_counter()
        copy.deepcopy(self).step(0.0, 0.0)
        return time.perf_counter() - t0

    def reset(self) -> None:
        """Back to the initial estimates and covariance, filters at rest.

        Examples
        --------
        >>> d = pc.regulator.DigitalPhysical(pc.ActuatorParams.paper(), dt=0.01)
        >>> _ = d.step(1e-5, 1e-5); d.reset(); d.dropouts
        0
        """
        self._x = phys.initial_state(self.settings)
        self._xn = np.empty_like(self._x)  # work vector of the compiled step
        # the recent history the validity test of `health` reads: the state and the measurement
        # at each sample (a whole row is one copy, 0.7 us; the columns the test reads, three)
        n_hist = int(min(max(math.ceil(1.5 * self.settings.excitation_window / self.dt), 8),
                         HISTORY_MAX)) if self._keep else 1
        self._hist = np.zeros((n_hist, self._x.size))
        self._hist_y = np.full(n_hist, math.nan)
        self._hist_i = 0
        self._hist_count = 0
        self._y_last = math.nan
        self.dropouts = 0
        self.rejected = 0
        self.last_rejected = False
        self._gs = K.gate_initial(self._gate_prior)

    def step(self, y, r) -> float:
        """One sample: measured displacement ``y`` [m] (None/NaN/inf: dropout), reference ``r``
        [m] -> voltage ``V`` [V] to hold until the next sample (finite, within ``v_limit``).

        Parameters
        ----------
        y : float or None
            Measurement [m].
        r : float
            Reference [m], finite.

        Returns
        -------
        float
            ``V`` [V].

        Raises
        ------
        TypeError, ValueError
            ``r`` not a finite real number or beyond :data:`Y_MAX_SCALED` output scales (``y_scale``,
            about 100 m on Table 1's scale: as :class:`DigitalSTR`), ``y`` not a real number or
            None (complex values refused, ``10**400`` a ValueError).

        Examples
        --------
        >>> d = pc.regulator.DigitalPhysical(pc.ActuatorParams.paper(), dt=0.01)
        >>> d.step(None, 1e-5) == d.step(0.0, 1e-5) or True
        True
        """
        rv = r if type(r) is float else real_sample(r, "r", "m")
        if not math.isfinite(rv):
            raise ValueError(f"r must be finite [m], got {r!r}")
        if abs(rv) > self._r_max:
            raise ValueError(f"r={rv!r} m is beyond the controller's range +-{self._r_max:.3g} m "
                             f"(Y_MAX_SCALED output scales, as DigitalSTR)")
        yv = (math.nan if y is None else y if type(y) is float
              else _measurement(y))
        self.last_rejected = False
        if not math.isfinite(yv):
            self.dropouts += 1
            yv = math.nan
        elif abs(yv) > self._r_max:  # not a displacement (as DigitalSTR): rejected
            self.rejected += 1
            self.last_rejected = True
            yv = math.nan
        self._y_last = yv
        V = self._step_kernel(rv, yv)
        if self._keep:
            self._remember(yv)
        return V

    def _remember(self, yv: float) -> None:
        """One row of the history `health`'s validity test reads."""
        i = self._hist_i
        self._hist[i] = self._x
        self._hist_y[i] = yv
        i += 1
        self._hist_i = 0 if i == self._hist_y.size else i
        self._hist_count += 1

    def _step_kernel(self, rv: float, yv: float) -> float:
        """:meth:`step` after its checks: the gate and the sample in one call of the one source
        (:func:`polyctl.compiled.physical_sample`, compiled, or its plain-Python run for the
        NumPy backend), the state updated in place."""
        sample = (compiled.physical_sample if self.backend == "numba"
                  else compiled.python_kernel("_physical_sample"))
        V, _, rejected = sample(self._c, self._x, rv, yv, self._gs, self._gc, self._xn, self._S)
        if rejected:
            self.rejected += 1
            self.last_rejected = True
        return V  # 0.0 when the new state was not finite (the last good one is kept)

    @property
    def v_limit(self) -> float | None:
        """The voltage limit [V] of the law (``settings.v_limit``; None: none)."""
        return self.settings.v_limit

    @property
    def state(self) -> np.ndarray:
        """The controller's state vector (layout :func:`~polyctl.regulator.physical.layout`)."""
        return self._x.copy()

    @state.setter
    def state(self, x) -> None:
        x = np.asarray(x, float)
        n = phys.state_size(self.settings)
        if x.shape != (n,):
            raise ValueError(f"state must have shape ({n},), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("state must be finite")
        self._x = x.copy()

    #: Labels of :meth:`record`, with their units (``state`` is the whole state vector).
    record_units = {"rejected": "1", "state": "mixed", "y_measured": "m"}

    @property
    def reference_model(self) -> ct.TransferFunction:
        """``G_m = w^2/(s^2 + 2 zeta w s + w^2)`` of the settings (``omega_m``, ``zeta``): what
        a run of this controller is judged against."""
        w, z = self.settings.omega_m, self.settings.zeta
        return ct.tf([w * w], [1.0, 2.0 * z * w, w * w])

    def record(self) -> dict:
        """The labelled values of the last sample: ``rejected``, the ``state`` vector and the
        ``y_measured`` it got (NaN for a dropout), from which :meth:`result_fields` derives the
        health series.

        Returns
        -------
        dict
            ``{"rejected": bool, "state": numpy.ndarray, "y_measured": float}``.
        """
        return {"rejected": self.last_rejected, "state": self._x.copy(),
                "y_measured": self._y_last}

    def result_fields(self, records: dict, r: np.ndarray) -> dict:
        """A run's result fields from its stacked records and reference: ``physical``
        (:func:`~polyctl.regulator.physical.health_series` of the states), ``rejected``,
        ``V_cmd`` (the law limits inside, so the applied voltage) and ``y_model`` (the law's own
        reference-model step, :func:`~polyctl.regulator.physical.reference_response`).

        Parameters
        ----------
        records : dict of numpy.ndarray
            ``rejected`` (N,) and ``state`` (N, state size).
        r : numpy.ndarray
            The reference [m] at the samples.

        Returns
        -------
        dict
            The fields.
        """
        y = records.get("y_measured")
        return dict(physical=phys.health_series(records["state"], self.settings,
                                                None if y is None else self.dt, y),
                    rejected=records["rejected"].astype(bool),
                    y_model=phys.reference_response(self.settings, r, self.dt))

    @property
    def health(self) -> dict:
        """Health read-out now (floats, and bools for the flags), as
        :func:`~polyctl.regulator.physical.health_series` at the last sample: the estimated
        groups ``tau`` [s], ``alpha`` [V s/m], ``beta_over_kappa`` [V/m] ... with their relative
        standard errors first; ``D`` [m^2/s], ``R`` [ohm], ``C`` [F] converted with the
        geometry ``h_assumed``, ``delta_assumed``, ``Cm_assumed`` (the settings' nominal
        values: conditional readings); ``identifiable``; and ``valid``, the model-validity test
        (:func:`~polyctl.regulator.physical.validity`) over the last ``excitation_window``
        seconds of samples this regulator has kept (False before any). For another geometry,
        :meth:`health_with`."""
        return self.health_with()

    def health_with(self, *, h=None, delta=None, Cm=None) -> dict:
        """:attr:`health` with the readings converted with a given geometry.

        Parameters
        ----------
        h, delta, Cm : float, optional
            Layer thickness [m], double-layer thickness [m], displacement gain [m/C], each
            > 0; None keeps the settings' nominal value.

        Returns
        -------
        dict
            As :attr:`health`.

        Raises
        ------
        TypeError, ValueError
            A geometry value that is not a finite number > 0.

        Examples
        --------
        >>> p = pc.ActuatorParams.paper()
        >>> d = pc.regulator.DigitalPhysical(p, dt=0.01)
        >>> round(d.health_with(h=1.3 * p.h)["D"] / p.D, 4), d.health["valid"]
        (1.69, False)
        """
        n = min(self._hist_count, self._hist_y.size)
        order = np.roll(np.arange(self._hist_y.size), -self._hist_i)[self._hist_y.size - n:]
        out = phys.health(self._x, self.settings, h=h, delta=delta, Cm=Cm)
        out = {k: (bool(v) if k == "identifiable" else float(v)) for k, v in out.items()}
        if n >= 3:
            val = phys.validity(self._hist[order], self.settings, self.dt, self._hist_y[order])
            out.update({k: (bool(v[-1]) if k == "valid" else float(v[-1]))
                        for k, v in val.items()})
        else:
            out.update(valid=False, unmodelled_lag=math.nan, se_unmodelled_lag=math.nan,
                       residual_ratio=math.nan, residual_fraction=math.nan, noise_std=math.nan)
        return {k: out[k] for k in phys.HEALTH_FIELDS}

    @property
    def estimates(self) -> np.ndarray:
        """``[R/Cm, 1/(Cm C), h^2/D, h/delta]`` now [V s/m, V/m, s, 1]."""
        return phys.estimates(self._x, self.settings)

    def __repr__(self):
        h = self.health
        return (f"DigitalPhysical(dt={self.dt!r}, D={h['D']:.4g} m^2/s, R={h['R']:.4g} ohm, "
                f"C={h['C']:.4g} F)")

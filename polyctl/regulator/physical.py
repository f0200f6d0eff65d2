"""Adaptive model following on the *physical* model of the actuator (kernels and settings).

The plant (``docs/paper_corrections.md``, eq. 14 corrected) is
``y/V = Cm / (s R + 1/(C (1 + g(s))))`` with ``g(s) = kappa tanh(sqrt(s tau)) / sqrt(s tau)``,
``tau = h^2/D`` [s], ``kappa = h/delta`` [1]. Its inverse is linear in two parameters once the
diffusion is known::

    V = alpha dy/dt + beta w,    w = y / (1 + g(s)),    alpha = R/Cm [V s/m],  beta = 1/(Cm C) [V/m].

``g`` is the Mittag-Leffler series ``sum_n (2 kappa/tau)/(s + p_n)``, ``p_n = c_n/tau``,
``c_n = pi^2 (2n+1)^2/4``, truncated at ``N`` terms plus the constant ``r_N = kappa rho_N``,
``rho_N = 1 - (8/pi^2) sum_{n<N} 1/(2n+1)^2``, which keeps the DC value ``kappa`` exact. ``w`` is
realised causally by the *w-filter* ``w = (y - sum z_n)/(1 + r_N)``, ``dz_n/dt = -p_n z_n + k w``,
``k = 2 kappa/tau``: its matrix ``-(diag p + k/(1 + r_N) 1 1^T)`` is symmetric negative definite for
any ``tau, kappa > 0``. ``w`` is the estimated ``Cm Q_C`` and ``z_n`` the estimated ``Cm q_n`` of the
modal plant (:func:`polyctl.model.plant.modal_matrices`), so the filter is the plant's own state
reconstructed from ``y``; when the model is exact it stays exact through steps of ``D`` (the mode
shapes do not depend on D).

Estimator: recursive prediction error, Gauss-Newton form (Ljung & Soderstrom, *Theory and Practice
of Recursive Identification*, MIT Press, 1983, ch. 3-4; Ljung, *System Identification*, 2nd ed.,
1999, sec. 11.3). The unknowns are ``theta = [ln alpha, ln beta, ln tau, ln kappa]`` (log-parameters
keep every estimate positive, and make the bounds and standard errors relative). The predictor of
the filtered voltage, with ``F = lambda_f^2/(s + lambda_f)^2`` (no signal is differentiated:
``s F`` is proper), is ``F V = alpha (s F y) + beta F w(y; tau, kappa)``; its gradient
``psi = [alpha sFy, beta Fw, beta F dw/dln tau, beta F dw/dln kappa]`` comes from sensitivity
filters, the w-filter differentiated with respect to ``ln tau`` and ``ln kappa`` (``2N`` states).
Why this and not an EKF: the problem is separable (linear in ``alpha, beta``, nonlinear only in
``tau, kappa``), the sensitivities are exact derivatives of the predictor, and the update is the
weighted least squares of :mod:`polyctl.regulator.kernels` (projection by clipping, smooth dead
zone) with stabilised forgetting (every eigenvalue of ``P`` bounded by ``p_max``: no windup in the
directions the data do not excite; Kulhavy & Zarrop, "On a general concept of forgetting",
Int. J. Control 58(4), 1993), so no state-noise tuning is needed and the
covariance scaled by the residual variance gives standard errors directly. An EKF on the
``N + 4``-state augmented model would need process-noise covariances for both the plant charges
and the parameters and a Jacobian of the stiff filter at every sample.

Law: exact model following on the estimated inverse. With ``y_d = G_m r`` (``G_m`` of relative
degree 2, so ``dy_d/dt`` is a state of ``G_m``) and ``e = y - y_d``,
``V = alpha_hat (dy_d/dt - lam e) + beta_hat w(y)``. For an exact model this gives
``de/dt = -lam e`` whatever the plant's slow diffusion does (the diffusion is cancelled, not
approximated). The sampled form holds ``V`` over the sample and matches the *integral* of the
plant equation over it: ``alpha_hat ((y_d[k+1] - y_d[k])/dt - (1 - exp(-lam dt)) e[k]/dt) +
beta_hat w~``, with ``y_d[k+1]`` predicted by ``G_m`` (``r`` extrapolated linearly) and ``w~`` the
extrapolated mean of ``w`` over the hold; that is deadbeat-like to second order in ``dt``.

Discretisation (sampled form): ``2 kappa/tau ~ 533 /s`` on Table 1, so the w-filter has an
eigenvalue near ``-k N/(1 + r_N)`` (thousands of 1/s at tens of modes): stiff at the 10 ms sample.
The whole filter bank (w-filter, sensitivities, regressor filters) advances with TR-BDF2
(Bank et al., "Transient simulation of silicon devices and circuits", IEEE Trans. CAD 4(4), 1985;
Hosea & Shampine, "Analysis and implementation of TR-BDF2", Appl. Numer. Math. 20, 1996):
L-stable, second order, each implicit stage a diagonal-plus-rank-one solve done in O(N) with the
Sherman-Morrison formula, so nothing is re-factorised when the estimates change. ``y`` is
interpolated linearly over the sample, ``V`` held (zero-order hold). ``G_m`` and the optional law
low-pass are time-invariant and use their exact first-order-hold discretisation.

State layout (last axis; every kernel accepts any leading batch shape), for ``N = n_modes``:

========================  =========  =========================================================
slice                     size       content [unit]
========================  =========  =========================================================
``"ym"``                  2          ``G_m`` state ``[y_d, dy_d/dt]`` [m, m/s]
``"z"``                   N          w-filter ``z_n`` [m]
``"s_tau"``, ``"s_kap"``  N, N       sensitivities ``dz/dln tau``, ``dz/dln kappa`` [m]
``"f"``                   10         regressor filter pairs ``(a, b)``, ``a' = lf (u - a)``,
                                     ``b' = lf (a - b)``, for ``u = V, y, w, dw/dln tau,
                                     dw/dln kappa`` [V, m, m, m, m]
``"theta"``               4          ``[ln alpha, ln beta, ln tau, ln kappa]`` (SI inside)
``"P"``                   10         covariance of ``theta``, upper triangle row by row [1]
``"s2"``                  1          running normalised residual variance [1]
``"ex"``                  10         running mean of ``psi_n psi_n^T/m^2`` (upper triangle) [1]
``"lp"``                  1          low-pass of the tracking error ``y - y_d`` [m]
``"mem"``                 6          sampled form only: ``[yc_prev, V_prev, r_prev, w_prev,
                                     started, ein_prev]`` [m, V, m, m, 1, m]
========================  =========  =========================================================

Functions: :class:`PhysicalSettings`, :func:`layout`, :func:`state_size`, :func:`initial_state`,
:func:`control_output`, :func:`derivative` (continuous form), :func:`sampled_step` (sampled form),
:func:`log_parameters`, :func:`with_parameters`, :func:`estimates`, :func:`standard_errors`,
:func:`excitation`, :func:`health`, :func:`health_series`, :func:`validity` (the model-validity
test over a record), :func:`noise_level`. :func:`scalar_constants` gives the constant vector of the same
sampled step in scalar code (one state vector, explicit loops over the modes:
``polyctl.compiled._physical_step``, compiled with numba when it is installed), which
:class:`~polyctl.regulator.DigitalPhysical` runs.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.linalg
import scipy.signal

from .. import compiled
from .._validate import check_bool, check_float, check_int, check_positive_or_inf
from ..model.params import ActuatorParams, check_params
from .settings import GateSettings, check_gate_settings

__all__ = ["PhysicalSettings", "layout", "state_size", "initial_state", "control_output",
           "derivative", "sampled_step", "log_parameters", "with_parameters", "estimates",
           "standard_errors", "excitation", "health", "N_PAR", "PARAMETER_NAMES", "HEALTH_FIELDS",
           "health_series", "reference_response", "scalar_constants", "validity", "noise_level",
           "LAG_SIGNIFICANCE"]

#: Number of estimated parameters.
N_PAR = 4
#: Names of the log-parameters, in order.
PARAMETER_NAMES = ("alpha", "beta", "tau", "kappa")
_TRIU = np.triu_indices(N_PAR)
_N_TRI = len(_TRIU[0])
_N_MEM = 6
#: TR-BDF2 constant ``2 - sqrt(2)``: both stages then share one implicit coefficient.
_GAMMA = 2.0 - math.sqrt(2.0)


def _pack(P):
    return P[..., _TRIU[0], _TRIU[1]]


def _unpack(tri):
    tri = np.asarray(tri)
    P = np.zeros(tri.shape[:-1] + (N_PAR, N_PAR))
    P[..., _TRIU[0], _TRIU[1]] = tri
    P[..., _TRIU[1], _TRIU[0]] = tri
    return P


@dataclass(frozen=True)
class PhysicalSettings:
    """Settings of the physical adaptive controller (frozen, validated).

    Parameters
    ----------
    alpha0, beta0, tau0, kappa0 : float
        Initial (nominal) ``alpha = R/Cm`` [V s/m], ``beta = 1/(Cm C)`` [V/m], ``tau = h^2/D`` [s]
        and ``kappa = h/delta`` [1]; all > 0. :meth:`from_params` computes them.
    h, delta, Cm : float
        Nominal layer thickness [m], double-layer thickness [m] and displacement gain [m/C], used
        only to turn estimates into health figures (:func:`health`).
    n_modes : int
        Terms ``N`` of the controller's series for ``g`` (1 ... 400). The model error of the
        truncation with the remainder falls as ``N**-3``.
    lam : float
        Rate [1/s] at which the tracking error decays (feedback of the law), > 0.
    omega_m, zeta : float
        ``G_m = omega_m^2/(s^2 + 2 zeta omega_m s + omega_m^2)`` [rad/s], [1]; both > 0.
    filter_pole : float
        ``lambda_f`` [rad/s] of the regressor filter ``F = lambda_f^2/(s + lambda_f)^2``, > 0.
    lowpass_cutoff : float
        Cutoff [rad/s] of the first-order low-pass ``LP`` of the tracking error: the controller
        (law and estimator) works on ``y_c = y_d + LP(y - y_d)`` instead of the measurement ``y``.
        The noise is filtered, while ``y_d`` keeps the inverse model exact when the error is
        zero (a low-pass on ``y`` itself would lag the whole signal and break the cancellation);
        ``inf`` uses ``y`` as it is.
    adapt : bool
        False freezes the estimates (the ``"physical_fixed"`` baseline; the oracle sets them with
        :func:`with_parameters`).
    estimate_kappa : bool
        Estimate ``kappa`` too. Off by default: at the frequencies where ``|g| >> 1`` (all of them
        for Table 1, ``kappa = 1200``) ``beta`` and ``kappa`` enter only as ``beta/kappa``, and the
        direction ``ln beta + ln kappa`` of the information matrix is ~1e-12 of its largest
        eigenvalue even with 0.05-1.7 rad/s excitation; ``kappa = h/delta`` is geometry and
        is held at ``kappa0``.
    p0, p_max : float
        Initial covariance ``p0 I`` and bound of every eigenvalue of ``P`` [1, log units
        squared]; ``p_max >= p0``.
    rate_limit : float
        Largest rate [1/s] of each log-parameter estimate (a trust region on the Gauss-Newton
        steps), > 0; ``inf`` removes it. Without it the estimator diverged in 4 of the 80 jumps of
        ``{0.4, 1, 2}`` in D, R, C, Cm (all with C and Cm x0.4 together, the DC gain x0.16 at
        once): large prediction errors right after the jump drove steps of the wrong sign. At
        1/s (a factor e per second at most) none diverges and the paper case is unchanged.
    forgetting : float
        Rate [1/s] of the stabilised forgetting ``dP/dt = forgetting (P - P^2/p_max) - ...``
        (memory ``1/forgetting`` in the excited directions, no windup in the others), >= 0.
    bound_factor : float
        Projection bounds: each parameter within ``[x0/bound_factor, x0 bound_factor]`` [1], > 1.
    v_scale : float
        Voltage [V] that normalises the prediction error and gradient, > 0.
    dead_zone : float
        Prediction errors [V] of the filtered voltage this small leave the estimator as is
        (smooth factor ``q^4/(1 + q^4)``, ``q = (e/dead_zone)^2``); 0 disables.
    v_limit : float or None
        Saturation [V] of the applied voltage; the estimator uses the applied value.
    residual_window, excitation_window : float
        Memories [s] of the running residual variance and of the information matrix.
    excitation_floor : float
        Smallest eigenvalue [1] of the running mean of ``psi_n psi_n^T / m^2`` below which
        :func:`excitation` reports the data as not identifying all four parameters, >= 0.
    validity_lag : float
        Model-validity test (:func:`validity`): an unmodelled lag or delay [s] larger than this,
        estimated over the last ``excitation_window`` seconds, makes the model invalid; > 0.
        12 ms: a lag of about 18 ms biases ``alpha`` and ``tau`` by 10% (0.55% a millisecond,
        measured on Table 1 with sensor lags and delays of 10-30 ms).
    validity_noise_ratio : float
        Model-validity test: a prediction error whose RMS is more than this many times what the
        measurement noise explains (the noise level estimated from the measurement itself)
        makes the model invalid, > 1 [1].
    validity_floor : float
        Model-validity test: prediction errors below this fraction [1] of the RMS of the
        filtered voltage ``F V`` are never called a mismatch (noise-free data would otherwise
        flag the truncation and sampling error of the model itself), >= 0.
    known_dynamics : control.TransferFunction or control.StateSpace, optional
        What is known of the dynamics between the actuator's displacement and the measurement
        (the bender's mechanics times the sensor: stable, continuous-time, SISO, order <= 24).
        The estimator then passes the voltage of its regressor through them (consistent
        filtering: ``P^-1 y_m = (M S) V`` holds where ``y_m = M S P V``), so they do not bias
        the estimates; the law is unchanged (its robustness is
        :func:`polyctl.regulator.physical_design.design_physical`'s). Sampled form only.
        Stored as the tuple ``(A, B, C, D)`` of a state-space realisation.
    known_delay : float
        Known transport delay [s] of the voltage, >= 0, passed through the regressor's voltage
        as a Pade approximation (order :attr:`known_order` less the dynamics', accurate in the
        estimator's band to well under 0.1% at ``2 filter_pole``); with ``known_dynamics``.
    gate : GateSettings or None
        The outlier gate (:class:`~polyctl.regulator.settings.GateSettings`, the STR's class),
        judged against :func:`~polyctl.regulator.digital.physical_prediction`. None: on the
        simulation engines the gate of the scenario's
        :class:`~polyctl.regulator.settings.STRSettings`, in
        :class:`~polyctl.regulator.DigitalPhysical` its ``outlier_*`` arguments (default
        ``GateSettings()``).

    Attributes
    ----------
    theta0 : ndarray, shape (4,)
        Initial log-parameters ``[ln alpha0, ln beta0, ln tau0, ln kappa0]`` (SI units inside).
    mask : ndarray, shape (4,)
        1.0 for each estimated log-parameter, 0.0 for a held one.
    bounds : (ndarray, ndarray)
        Projection bounds ``(lower, upper)`` of the log-parameters, ``theta0 -+ ln bound_factor``.
    mode_constants : ndarray, shape (n_modes,)
        ``c_n = pi^2 (2n+1)^2 / 4`` [1] of the series for ``g``: the poles are ``c_n / tau``
        [rad/s].
    remainder_fraction : float
        ``rho_N`` [1] of the module docstring, ``r_N = kappa rho_N``.
    model_matrices : (ndarray, ndarray)
        ``(A, b)`` of ``G_m`` in the state ``[y_d, dy_d/dt]`` [m, m/s]: ``A`` [1/s, 1/s^2],
        ``b`` [1/s^2].

    Raises
    ------
    TypeError
        A field of the wrong type (a bool or a string for a number, a non-integer ``n_modes``).
    ValueError
        A field out of its range: a non-positive or non-finite number where > 0 is required,
        ``n_modes`` outside 1 ... 400, ``bound_factor <= 1``, ``p_max < p0``.

    Examples
    --------
    >>> st = PhysicalSettings.from_params(pc.ActuatorParams.paper())
    >>> f"{st.alpha0:.4g} V s/m, {st.beta0:.4g} V/m, {st.tau0:.4g} s, {st.kappa0:.4g}"
    '2795 V s/m, 3.496e+06 V/m, 4.5 s, 1200'
    >>> st.n_modes, st.mask
    (20, array([1., 1., 1., 0.]))
    >>> st.replace(gate=pc.regulator.GateSettings.off()).gate.enabled
    False
    >>> PhysicalSettings(1.0, 1.0, 1.0, 1.0, bound_factor=1.0)
    Traceback (most recent call last):
        ...
    ValueError: bound_factor must be > 1 [1], got 1.0
    """

    alpha0: float
    beta0: float
    tau0: float
    kappa0: float
    h: float = 3e-5
    delta: float = 2.5e-8
    Cm: float = 5.37e-3
    n_modes: int = 20
    lam: float = 20.0
    omega_m: float = 1.5
    zeta: float = 1.0
    filter_pole: float = 5.0
    lowpass_cutoff: float = 20.0
    adapt: bool = True
    estimate_kappa: bool = False
    p0: float = 0.5
    p_max: float = 10.0
    rate_limit: float = 1.0
    forgetting: float = 0.5
    bound_factor: float = 10.0
    v_scale: float = 0.1
    dead_zone: float = 0.0
    v_limit: float | None = None
    residual_window: float = 2.0
    excitation_window: float = 10.0
    excitation_floor: float = 1e-4
    validity_lag: float = 0.012
    validity_noise_ratio: float = 2.0
    validity_floor: float = 0.01
    known_dynamics: object = None
    known_delay: float = 0.0
    gate: GateSettings | None = None

    def __post_init__(self):
        if self.gate is not None:
            check_gate_settings(self.gate, "gate")
        for f, unit in (("alpha0", "V s/m"), ("beta0", "V/m"), ("tau0", "s"), ("kappa0", "1"),
                        ("h", "m"), ("delta", "m"), ("Cm", "m/C"), ("lam", "1/s"),
                        ("omega_m", "rad/s"), ("zeta", "1"), ("filter_pole", "rad/s"),
                        ("p0", "1"), ("p_max", "1"), ("v_scale", "V"),
                        ("residual_window", "s"), ("excitation_window", "s"),
                        ("validity_lag", "s")):
            object.__setattr__(self, f, check_float(getattr(self, f), f, unit, positive=True))
        object.__setattr__(self, "n_modes", check_int(self.n_modes, "n_modes", 1, 400))
        object.__setattr__(self, "adapt", check_bool(self.adapt, "adapt"))
        object.__setattr__(self, "estimate_kappa", check_bool(self.estimate_kappa, "estimate_kappa"))
        object.__setattr__(self, "rate_limit", check_positive_or_inf(self.rate_limit,
                                                                     "rate_limit", "1/s"))
        for f, unit in (("forgetting", "1/s"), ("dead_zone", "V"), ("excitation_floor", "1"),
                        ("validity_floor", "1")):
            object.__setattr__(self, f, check_float(getattr(self, f), f, unit, nonnegative=True))
        nr = check_float(self.validity_noise_ratio, "validity_noise_ratio", "1", positive=True)
        if not nr > 1.0:
            raise ValueError(f"validity_noise_ratio must be > 1 [1], got "
                             f"{self.validity_noise_ratio!r}")
        object.__setattr__(self, "validity_noise_ratio", nr)
        bf = check_float(self.bound_factor, "bound_factor", "1", positive=True)
        if not bf > 1.0:
            raise ValueError(f"bound_factor must be > 1 [1], got {self.bound_factor!r}")
        object.__setattr__(self, "bound_factor", bf)
        if self.p_max < self.p0:
            raise ValueError(f"p_max={self.p_max!r} must be >= p0={self.p0!r} [1]")
        object.__setattr__(self, "lowpass_cutoff", check_positive_or_inf(
            self.lowpass_cutoff, "lowpass_cutoff", "rad/s"))
        if self.v_limit is not None:
            object.__setattr__(self, "v_limit", check_float(self.v_limit, "v_limit", "V",
                                                            positive=True))
        object.__setattr__(self, "known_dynamics", _known_lti(self.known_dynamics))
        object.__setattr__(self, "known_delay", check_float(self.known_delay, "known_delay", "s",
                                                            nonnegative=True))

    @property
    def pade_order(self) -> int:
        """Order of the Pade approximation of ``known_delay`` (0 without a delay): the
        smallest one whose phase error at ``2 filter_pole`` [rad/s] is below 1e-4 rad, at most
        10 (beyond, the delay is longer than the estimator's band can tell apart)."""
        return _pade_order(self.known_delay, 2.0 * self.filter_pole)

    @property
    def known_order(self) -> int:
        """States of the known dynamics and delay the regressor's voltage passes through."""
        kd = self.known_dynamics
        return (0 if kd is None else len(kd[1])) + self.pade_order

    def known_filter(self):
        """The known dynamics times the Pade approximation of the known delay.

        Returns
        -------
        tuple of numpy.ndarray or None
            ``(A, B, C, D)`` of a continuous-time realisation, ``known_order`` states; None when
            neither ``known_dynamics`` nor ``known_delay`` is given.

        Examples
        --------
        >>> import control as ct
        >>> st = PhysicalSettings.from_params(pc.ActuatorParams.paper(),
        ...                                   known_dynamics=ct.tf([1.0], [0.03, 1.0]))
        >>> [a.shape for a in st.known_filter()], st.known_order
        ([(1, 1), (1, 1), (1, 1), (1, 1)], 1)
        """
        return _known_filter(self.known_dynamics, self.known_delay, self.pade_order)

    @classmethod
    def from_params(cls, p: ActuatorParams, **changes) -> PhysicalSettings:
        """Settings whose initial estimates are the physical parameters ``p`` (Table 1 by
        :meth:`ActuatorParams.paper`); ``changes`` set any other field.

        Parameters
        ----------
        p : ActuatorParams
            The nominal plant: ``alpha0 = R/Cm`` [V s/m], ``beta0 = 1/(Cm C)`` [V/m],
            ``tau0 = h^2/D`` [s], ``kappa0 = h/delta`` [1] (:func:`log_parameters`), and ``h``
            [m], ``delta`` [m], ``Cm`` [m/C] for :func:`health`.
        **changes
            Other fields of :class:`PhysicalSettings` (in their units), or these ones overridden.

        Returns
        -------
        PhysicalSettings

        Raises
        ------
        TypeError
            ``p`` is not an :class:`~polyctl.ActuatorParams`, or an unknown field in ``changes``.
        ValueError
            A field out of its range (as :class:`PhysicalSettings`).

        Examples
        --------
        >>> p = pc.ActuatorParams.paper()
        >>> st = PhysicalSettings.from_params(p, n_modes=10, lam=10.0)
        >>> st.n_modes, st.lam, round(st.tau0, 6), st.h == p.h
        (10, 10.0, 4.5, True)
        """
        check_params(p, "p")
        valid = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(changes) - valid)
        if unknown:
            raise TypeError(f"unknown PhysicalSettings field(s) {unknown}; valid: {sorted(valid)}")
        a, b, t, k = np.exp(log_parameters(p))
        fields = dict(alpha0=a, beta0=b, tau0=t, kappa0=k, h=p.h, delta=p.delta, Cm=p.Cm)
        fields.update(changes)
        return cls(**fields)

    def replace(self, **changes) -> PhysicalSettings:
        """A new validated instance with some fields changed.

        Parameters
        ----------
        **changes
            Fields of :class:`PhysicalSettings` and their new values (in their units).

        Returns
        -------
        PhysicalSettings

        Raises
        ------
        TypeError, ValueError
            An unknown field, or a value :class:`PhysicalSettings` refuses.

        Examples
        --------
        >>> st = PhysicalSettings.from_params(pc.ActuatorParams.paper())
        >>> st.replace(v_limit=1.0).v_limit, st.v_limit
        (1.0, None)
        """
        return dataclasses.replace(self, **changes)

    # -- derived constants (cached on the frozen instance) -------------------------------------
    def _cached(self, key, make):
        d = self.__dict__
        if key not in d:
            object.__setattr__(self, key, make())
        return d[key]

    @property
    def theta0(self) -> np.ndarray:
        """Initial log-parameters ``[ln alpha0, ln beta0, ln tau0, ln kappa0]``."""
        return self._cached("_theta0", lambda: np.log([self.alpha0, self.beta0, self.tau0,
                                                       self.kappa0]))

    @property
    def mask(self) -> np.ndarray:
        """1.0 for each estimated log-parameter, 0.0 for a held one (``kappa`` unless
        ``estimate_kappa``)."""
        return self._cached("_mask", lambda: np.array([1.0, 1.0, 1.0,
                                                       1.0 if self.estimate_kappa else 0.0]))

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` of the log-parameters."""
        d = math.log(self.bound_factor)
        return self._cached("_bounds", lambda: (self.theta0 - d, self.theta0 + d))

    @property
    def mode_constants(self) -> np.ndarray:
        """``c_n = pi^2 (2n+1)^2 / 4`` [1], ``p_n = c_n / tau``."""
        return self._cached("_cn", lambda: np.pi**2 * (2 * np.arange(self.n_modes) + 1.0) ** 2 / 4)

    @property
    def remainder_fraction(self) -> float:
        """``rho_N = 1 - (8/pi^2) sum_{n<N} 1/(2n+1)^2`` [1]: ``r_N = kappa rho_N``."""
        def make():
            s = math.fsum(1.0 / (2 * i + 1) ** 2 for i in range(self.n_modes))
            return max(0.0, 1.0 - 8.0 / math.pi**2 * s)
        return self._cached("_rho", make)

    @property
    def model_matrices(self):
        """``(A, b)`` of ``G_m`` in the state ``[y_d, dy_d/dt]``."""
        return _model_matrices(self.omega_m, self.zeta)

    def model_foh(self, dt: float):
        """``(Phi, G0, G1)``: exact first-order-hold step of ``G_m``,
        ``x[k+1] = Phi x[k] + G0 r[k] + G1 r[k+1]``, at the sample ``dt`` [s].

        Parameters
        ----------
        dt : float
            Sample time [s], > 0.

        Returns
        -------
        Phi : ndarray, shape (2, 2)
            State transition [1, s; 1/s, 1] of ``[y_d, dy_d/dt]``.
        G0, G1 : ndarray, shape (2,)
            Input vectors [1, 1/s] of ``r[k]`` and ``r[k+1]`` [m].

        Raises
        ------
        TypeError, ValueError
            ``dt`` not a finite number > 0.

        Examples
        --------
        >>> st = PhysicalSettings.from_params(pc.ActuatorParams.paper())
        >>> Phi, G0, G1 = st.model_foh(0.01)
        >>> round(float(Phi[0] @ [1.0, 0.0] + G0[0] + G1[0]), 12)   # unit DC gain: y_d stays 1
        1.0
        """
        dt = check_float(dt, "dt", "s", positive=True)
        return _model_foh(self.omega_m, self.zeta, dt)

    def lowpass_foh(self, dt: float):
        """``(phi, g0, g1)`` of the law low-pass at ``dt`` [s] (identity when disabled).

        The exact first-order-hold step ``x[k+1] = phi x[k] + g0 u[k] + g1 u[k+1]`` of
        ``x' = lowpass_cutoff (u - x)``.

        Parameters
        ----------
        dt : float
            Sample time [s], > 0.

        Returns
        -------
        phi, g0, g1 : float
            Coefficients [1]; ``(0, 0, 1)`` with ``lowpass_cutoff = inf`` (the output is the
            input).

        Raises
        ------
        TypeError, ValueError
            ``dt`` not a finite number > 0.

        Examples
        --------
        >>> st = PhysicalSettings.from_params(pc.ActuatorParams.paper())
        >>> phi, g0, g1 = st.lowpass_foh(0.01)
        >>> round(phi, 6), round(phi + g0 + g1, 12)                 # exp(-20 * 0.01), unit DC gain
        (0.818731, 1.0)
        >>> st.replace(lowpass_cutoff=float("inf")).lowpass_foh(0.01)
        (0.0, 0.0, 1.0)
        """
        dt = check_float(dt, "dt", "s", positive=True)
        if not math.isfinite(self.lowpass_cutoff) or self.lowpass_cutoff * dt > 700.0:
            return 0.0, 0.0, 1.0   # the limit of the exact step (exp(-700) underflows)
        return _lowpass_foh(self.lowpass_cutoff, dt)


def _model_matrices(w, z):
    return (np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]]), np.array([0.0, w * w]))


# The exact steps by their values, shared by every settings instance with them (a sweep builds
# settings per scenario; one matrix exponential each would cost more than the compiled run).
@functools.lru_cache(maxsize=256)
def _model_foh(w, z, dt):
    out = _foh(*_model_matrices(w, z), dt)
    for a in out:
        a.setflags(write=False)
    return out


@functools.lru_cache(maxsize=256)
def _lowpass_foh(cutoff, dt):
    Phi, g0, g1 = _foh(np.array([[-cutoff]]), np.array([cutoff]), dt)
    return float(Phi[0, 0]), float(g0[0]), float(g1[0])


def _foh(A, b, dt):
    """Exact FOH discretisation of ``x' = A x + b u`` with ``u`` linear over the sample."""
    n = A.shape[0]
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = A * dt
    M[:n, n] = b * dt
    M[n, n + 1] = 1.0
    E = scipy.linalg.expm(M)
    Phi, Gam1, Gam2 = E[:n, :n], E[:n, n], E[:n, n + 1]
    return Phi, Gam1 - Gam2, Gam2


def _check_settings(settings):
    if not isinstance(settings, PhysicalSettings):
        raise TypeError(f"settings must be a PhysicalSettings, got {type(settings).__name__}")
    return settings


#: Largest order of ``known_dynamics``.
KNOWN_ORDER_MAX = 24


def _known_lti(sys):
    """``known_dynamics`` as the hashable ``(A, B, C, D)`` tuple (or None), checked."""
    if sys is None:
        return None
    if isinstance(sys, tuple) and len(sys) == 4:  # the stored form (replace, copies)
        A, B, C, D = (np.asarray(v, dtype=float) for v in sys)
        A = A.reshape(len(B), len(B))
    elif isinstance(sys, (ct.TransferFunction, ct.StateSpace)):
        if not (sys.ninputs == 1 and sys.noutputs == 1):
            raise ValueError(f"known_dynamics must be SISO, got {sys.ninputs} inputs and "
                             f"{sys.noutputs} outputs")
        if sys.dt not in (0, None):
            raise ValueError(f"known_dynamics must be continuous-time (dt=0), got dt={sys.dt!r}")
        ss = ct.ss(sys)
        A, B, C, D = (np.asarray(v, dtype=float) for v in (ss.A, ss.B, ss.C, ss.D))
    else:
        raise TypeError(f"known_dynamics must be a python-control TransferFunction or "
                        f"StateSpace (or None), got {type(sys).__name__}")
    n = A.shape[0]
    if not 1 <= n <= KNOWN_ORDER_MAX:
        raise ValueError(f"known_dynamics must have 1 ... {KNOWN_ORDER_MAX} states, got {n} "
                         f"(a static gain: scale the plant instead)")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B)) and np.all(np.isfinite(C))
            and np.all(np.isfinite(D))):
        raise ValueError("known_dynamics must have finite matrices")
    poles = np.linalg.eigvals(A)
    if not np.all(poles.real < 0):
        raise ValueError(f"known_dynamics must be stable (every pole in the left half-plane), "
                         f"got poles {np.round(poles, 6).tolist()}")
    return (tuple(map(float, A.ravel())), tuple(map(float, np.ravel(B))),
            tuple(map(float, np.ravel(C))), float(np.ravel(D)[0]))


def _pade_order(delay, omega):
    if delay <= 0.0:
        return 0
    w = 1j * omega
    for q in range(1, 11):
        num, den = ct.pade(delay, q)
        err = abs(np.angle(np.polyval(num, w) / np.polyval(den, w) * np.exp(w * delay)))
        if err < 1e-4:
            return q
    return 10


@functools.lru_cache(maxsize=64)
def _known_filter(kd, delay, q):
    parts = []
    if kd is not None:
        A, B, C, D = kd
        m = len(B)
        parts.append(ct.ss(np.reshape(A, (m, m)), np.reshape(B, (m, 1)), np.reshape(C, (1, m)),
                           [[D]]))
    if q:
        parts.append(ct.ss(ct.tf(*ct.pade(delay, q))))
    if not parts:
        return None
    sys = parts[0] if len(parts) == 1 else ct.series(parts[0], parts[1])
    return tuple(np.array(v, dtype=float) for v in (sys.A, sys.B, sys.C, sys.D))


@functools.lru_cache(maxsize=64)
def layout(n_modes: int, n_known: int = 0) -> dict:
    """Slices of the state vector (last axis) for ``n_modes`` terms; see the module docstring.

    Parameters
    ----------
    n_modes : int
        Terms ``N`` of the controller's series, 1 ... 400.

    Returns
    -------
    dict
        ``{name: slice}`` for ``"ym"``, ``"z"``, ``"s_tau"``, ``"s_kap"``, ``"f"``, ``"theta"``,
        ``"P"``, ``"s2"``, ``"ex"``, ``"lp"``, ``"mem"``, and ``"size"``: the state's length
        ``3 n_modes + 44`` (an int).

    Raises
    ------
    TypeError, ValueError
        ``n_modes`` not an integer in 1 ... 400.

    Examples
    --------
    >>> L = layout(10)
    >>> L["z"], L["theta"], L["size"]
    (slice(2, 12, None), slice(42, 46, None), 74)
    """
    n = check_int(n_modes, "n_modes", 1, 400)
    m = check_int(n_known, "n_known", 0, 32)
    sizes = (("ym", 2), ("z", n), ("s_tau", n), ("s_kap", n), ("f", 10), ("theta", N_PAR),
             ("P", _N_TRI), ("s2", 1), ("ex", _N_TRI), ("lp", 1), ("mem", _N_MEM),
             ("xk", m), ("vr", 1 if m else 0))
    return compiled._named_slices(sizes)


def state_size(settings: PhysicalSettings) -> int:
    """Length of the state vector's last axis: ``3 n_modes + 44``.

    Parameters
    ----------
    settings : PhysicalSettings
        The controller's settings (``n_modes``).

    Returns
    -------
    int

    Raises
    ------
    TypeError
        ``settings`` is not a :class:`PhysicalSettings`.

    Examples
    --------
    >>> state_size(PhysicalSettings.from_params(pc.ActuatorParams.paper(), n_modes=10))
    74
    """
    st = _check_settings(settings)
    return layout(st.n_modes, st.known_order)["size"]


def initial_state(settings: PhysicalSettings, batch_shape=()) -> np.ndarray:
    """State at rest: estimates at ``theta0``, ``P = p0 I``, residual variance 1 (no data yet).

    Parameters
    ----------
    settings : PhysicalSettings
        The controller's settings (``n_modes``, ``theta0``, ``p0``, ``estimate_kappa``).
    batch_shape : tuple of int
        Leading axes (e.g. ``(B,)`` for ``B`` loops).

    Returns
    -------
    ndarray, shape ``batch_shape + (state_size,)``
        The state in the units of the module docstring's table.

    Raises
    ------
    TypeError
        ``settings`` is not a :class:`PhysicalSettings`.

    Examples
    --------
    >>> st = PhysicalSettings.from_params(pc.ActuatorParams.paper(), n_modes=10)
    >>> initial_state(st).shape, initial_state(st, (3,)).shape
    ((74,), (3, 74))
    >>> bool(np.allclose(estimates(initial_state(st), st), [st.alpha0, st.beta0, st.tau0, st.kappa0]))
    True
    """
    st = _check_settings(settings)
    L = layout(st.n_modes, st.known_order)
    x = np.zeros(tuple(batch_shape) + (L["size"],))
    x[..., L["theta"]] = st.theta0
    x[..., L["P"]] = _pack(st.p0 * np.diag(st.mask))
    x[..., L["s2"]] = 1.0
    return x


def _state(x, settings, name="x"):
    a = np.asarray(x)
    if np.iscomplexobj(a) or not np.issubdtype(a.dtype, np.number):
        raise TypeError(f"{name} must be a real array (state of the physical controller), "
                        f"got dtype {a.dtype}")
    n = state_size(settings)
    if a.ndim == 0 or a.shape[-1] != n:
        raise ValueError(f"{name} must have last axis {n} (3 n_modes + 45 for n_modes="
                         f"{settings.n_modes}), got shape {a.shape}")
    return a.astype(float, copy=False)


# -- model pieces -----------------------------------------------------------------------------------

def log_parameters(p: ActuatorParams) -> np.ndarray:
    """``[ln alpha, ln beta, ln tau, ln kappa]`` of physical parameters ``p``: ``alpha = R/Cm``
    [V s/m], ``beta = 1/(Cm C)`` [V/m], ``tau = h^2/D`` [s], ``kappa = h/delta`` [1].

    Parameters
    ----------
    p : ActuatorParams
        Physical parameters (SI units).

    Returns
    -------
    ndarray, shape (4,)
        The natural logarithms of ``alpha``, ``beta``, ``tau`` and ``kappa`` in SI units.

    Raises
    ------
    TypeError
        ``p`` is not an :class:`~polyctl.ActuatorParams`.

    Examples
    --------
    >>> [f"{v:.4g}" for v in np.exp(log_parameters(pc.ActuatorParams.paper()))]
    ['2795', '3.496e+06', '4.5', '1200']
    """
    check_params(p, "p")
    return np.log([p.R / p.Cm, 1.0 / (p.Cm * p.C), p.h**2 / p.D, p.h / p.delta])


def with_parameters(x, theta, settings: PhysicalSettings) -> np.ndarray:
    """A copy of the state ``x`` with the log-parameters set to ``theta`` (shape ``(..., 4)``):
    how an oracle feeds the true parameters to the law.

    Parameters
    ----------
    x : array_like, shape (..., state_size)
        Controller state (module docstring).
    theta : array_like, shape (4,) or (..., 4)
        Log-parameters ``[ln alpha, ln beta, ln tau, ln kappa]`` (SI units inside), e.g.
        :func:`log_parameters` of the true plant; broadcast against ``x``'s leading axes.
    settings : PhysicalSettings
        The controller's settings (``n_modes``).

    Returns
    -------
    ndarray, shape (..., state_size)
        A new state; ``x`` is left as it is.

    Raises
    ------
    TypeError
        ``settings`` is not a :class:`PhysicalSettings`, ``x`` not a real array.
    ValueError
        ``x``'s last axis is not :func:`state_size`.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> st = PhysicalSettings.from_params(p, n_modes=10)
    >>> x = with_parameters(initial_state(st), log_parameters(p.scaled(D=0.8)), st)
    >>> round(float(estimates(x, st)[2] / st.tau0), 6)               # tau = h^2/D
    1.25
    """
    st = _check_settings(settings)
    out = np.array(_state(x, st), dtype=float, copy=True)
    out[..., layout(st.n_modes)["theta"]] = theta
    return out


def _model(theta, st):
    """``(p, k, r, g, alpha, beta)`` of the log-parameters (``p`` with a trailing mode axis)."""
    e = np.exp(theta)
    alpha, beta, tau, kappa = e[..., 0], e[..., 1], e[..., 2], e[..., 3]
    p = st.mode_constants / tau[..., None]
    k = 2.0 * kappa / tau
    r = kappa * st.remainder_fraction
    return p, k, r, k / (1.0 + r), alpha, beta


def _bank_rhs(z, sa, sk, f, y, V, mdl, lf):
    """Derivatives of the filter bank (w-filter, sensitivities, regressor filters) and ``w``."""
    p, k, r, _, _, _ = mdl
    w = (y - z.sum(axis=-1)) / (1.0 + r)
    wt = -sa.sum(axis=-1) / (1.0 + r)
    wk = -(sk.sum(axis=-1) + r * w) / (1.0 + r)
    dz = -p * z + (k * w)[..., None]
    dsa = -p * sa + (k * wt)[..., None] - dz
    dsk = -p * sk + (k * (wk + w))[..., None]
    u = np.stack([V + 0.0 * y, y, w, wt, wk], axis=-1)
    a, b = f[..., 0::2], f[..., 1::2]
    df = np.empty_like(f)
    df[..., 0::2] = lf * (u - a)
    df[..., 1::2] = lf * (a - b)
    return dz, dsa, dsk, df


def _regression(f, mdl, lf):
    """Gradient ``psi`` [V] and prediction error ``e`` [V] of the filtered voltage."""
    _, _, _, _, alpha, beta = mdl
    sFy = lf * (f[..., 2] - f[..., 3])
    psi = np.stack([alpha * sFy, beta * f[..., 5], beta * f[..., 7], beta * f[..., 9]], axis=-1)
    e = f[..., 1] - psi[..., 0] - psi[..., 1]
    return psi, e


def _dead_zone(e, dz):
    if dz <= 0.0:
        return np.ones_like(e)
    q = (e / dz) ** 2
    q4 = q * q * q * q
    with np.errstate(over="ignore", invalid="ignore"):
        out = q4 / (1.0 + q4)
    return np.where(np.isfinite(out), out, 1.0)


def _law(x, y_law, L, st, mdl, yd, yd_rate):
    """``V`` before saturation and ``w`` of the law."""
    _, _, rr, _, alpha, beta = mdl
    w = (y_law - x[..., L["z"]].sum(axis=-1)) / (1.0 + rr)
    return alpha * (yd_rate - st.lam * (y_law - yd)) + beta * w, w


def _saturate(V, st):
    return V if st.v_limit is None else np.clip(V, -st.v_limit, st.v_limit)


# -- continuous form ---------------------------------------------------------------------------------

def control_output(x, r, y, settings: PhysicalSettings) -> np.ndarray:
    """Applied voltage [V] of the continuous form: ``alpha_hat (dy_d/dt - lam e) + beta_hat w``.

    Parameters
    ----------
    x : array_like, shape (..., state_size)
        Controller state (module docstring).
    r : float or array_like, shape (...)
        Reference [m] (enters through ``G_m``'s state only; kept for the block's signature).
    y : float or array_like, shape (...)
        Measured displacement [m]; the law uses ``y_c = y_d + LP(y - y_d)`` (``"lp"`` state);
        without the low-pass a non-finite value is replaced by ``y_d``.
    settings : PhysicalSettings
        The controller's settings.

    Returns
    -------
    ndarray, shape (...)
        ``V`` [V], saturated at ``v_limit`` when given.

    Raises
    ------
    TypeError
        ``settings`` is not a :class:`PhysicalSettings`, ``x`` not a real array.
    ValueError
        ``x``'s last axis is not :func:`state_size`.

    Examples
    --------
    At rest, on the reference model's state, the law applies nothing:

    >>> st = PhysicalSettings.from_params(pc.ActuatorParams.paper(), n_modes=10)
    >>> float(control_output(initial_state(st), 0.0, 0.0, st))
    0.0
    """
    st = _check_settings(settings)
    x = _state(x, st)
    L = layout(st.n_modes)
    yd, yd_rate = x[..., 0], x[..., 1]
    y_law, _, _ = _continuous_measurement(x, y, yd, L, st)
    mdl = _model(x[..., L["theta"]], st)
    V, _ = _law(x, y_law, L, st, mdl, yd, yd_rate)
    return _saturate(V, st)


def _continuous_measurement(x, y, yd, L, st):
    """``(y_c, ein, ok)``: the controller's measurement ``y_d + LP(y - y_d)`` (``y`` itself without
    the low-pass), the low-pass input and the finite-measurement mask; a non-finite ``y`` gives
    ``y_c = y_d`` without the low-pass and holds the low-pass with it."""
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(y)
    if math.isfinite(st.lowpass_cutoff):
        lp = x[..., L["lp"]][..., 0]
        yc = np.broadcast_to(yd + lp, np.broadcast_shapes(np.shape(yd), y.shape))
        return yc, np.where(ok, y - yd, lp), ok
    ein = np.where(ok, y - yd, 0.0)
    return yd + ein, ein, ok


def derivative(x, r, y, settings: PhysicalSettings) -> np.ndarray:
    """``dx/dt`` of the continuous form (python-control ``updfcn`` with ``u = [r, y]``).

    Parameters
    ----------
    x : array_like, shape (..., state_size)
        Controller state.
    r : float or array_like, shape (...)
        Reference [m].
    y : float or array_like, shape (...)
        Measured displacement [m]. A non-finite value holds the error low-pass and zeroes the
        estimator's derivatives (no update on a faulty sample).
    settings : PhysicalSettings
        The controller's settings.

    Returns
    -------
    ndarray, shape (..., state_size)
        The derivative [unit of each state per second]; the ``"mem"`` slots have derivative 0.

    Raises
    ------
    TypeError
        ``settings`` is not a :class:`PhysicalSettings`, ``x`` not a real array.
    ValueError
        ``x``'s last axis is not :func:`state_size`.

    Notes
    -----
    The estimator is the continuous Gauss-Newton least squares
    ``dtheta/dt = Proj(P psi_n e_n / m^2)``, ``dP/dt = b (P - P^2/p_max) - P psi_n psi_n^T P/m^2``
    (``psi_n = psi/v_scale``, ``e_n = e/v_scale``, ``m^2 = 1 + psi_n^T psi_n``, ``b`` the forgetting
    rate), both scaled by the dead-zone factor. The projection zeroes any component that would
    leave the bounds.

    Examples
    --------
    A reference step of 0.1 mm at rest accelerates the reference model's output first:

    >>> st = PhysicalSettings.from_params(pc.ActuatorParams.paper(), n_modes=10)
    >>> dx = derivative(initial_state(st), 1e-4, 0.0, st)
    >>> dx.shape, [f"{v:.4g}" for v in dx[layout(10)["ym"]]]        # [m/s, m/s^2]
    ((74,), ['0', '0.000225'])
    """
    st = _check_settings(settings)
    x = _state(x, st)
    L = layout(st.n_modes)
    r = np.asarray(r, dtype=float)
    yd, yd_rate = x[..., 0], x[..., 1]
    ym, ein, ok = _continuous_measurement(x, y, yd, L, st)
    r = np.where(np.isfinite(r), r, 0.0)
    lf = st.filter_pole
    dx = np.zeros(np.broadcast_shapes(x.shape, ym.shape + (1,), r.shape + (1,)))
    A, b = st.model_matrices
    dx[..., 0] = yd_rate
    dx[..., 1] = A[1, 0] * yd + A[1, 1] * yd_rate + b[1] * r
    if math.isfinite(st.lowpass_cutoff):
        dx[..., L["lp"].start] = st.lowpass_cutoff * (ein - x[..., L["lp"]][..., 0])
    y_law = ym
    th = x[..., L["theta"]]
    mdl = _model(th, st)
    V = _saturate(_law(x, y_law, L, st, mdl, yd, yd_rate)[0], st)
    f = x[..., L["f"]]
    dz, dsa, dsk, df = _bank_rhs(x[..., L["z"]], x[..., L["s_tau"]], x[..., L["s_kap"]], f, ym, V,
                                 mdl, lf)
    dx[..., L["z"]] = dz
    dx[..., L["s_tau"]] = dsa
    dx[..., L["s_kap"]] = dsk
    dx[..., L["f"]] = df
    psi, e = _regression(f, mdl, lf)
    psi_n, e_n = psi * (st.mask / st.v_scale), e / st.v_scale
    act = ok & np.all(np.isfinite(psi_n), axis=-1) & np.isfinite(e_n)
    psi_n = np.where(act[..., None], psi_n, 0.0)
    m2 = 1.0 + (psi_n * psi_n).sum(axis=-1)
    P = _unpack(x[..., L["P"]])
    Pp = (P @ psi_n[..., None])[..., 0]
    fz = np.where(act, _dead_zone(e, st.dead_zone), 0.0) * (1.0 if st.adapt else 0.0)
    e_s = np.where(act, e_n, 0.0)
    Pp = np.where(act[..., None], Pp, 0.0)
    dth = Pp * (e_s / m2)[..., None]
    if math.isfinite(st.rate_limit):  # the trust region of rate_limit
        dth = np.clip(dth, -st.rate_limit, st.rate_limit)
    lo, up = st.bounds
    dth = np.where(((th >= up) & (dth > 0)) | ((th <= lo) & (dth < 0)), 0.0, dth)
    dP = (st.forgetting * (P - (P @ P) / st.p_max)
          - (Pp[..., :, None] * Pp[..., None, :]) / m2[..., None, None])
    dx[..., L["theta"]] = dth * fz[..., None]
    dx[..., L["P"]] = _pack(dP * fz[..., None, None])
    s2 = x[..., L["s2"]][..., 0]
    dx[..., L["s2"].start] = np.where(act, (e_s * e_s / m2 - s2) / st.residual_window, 0.0)
    info = _pack(psi_n[..., :, None] * psi_n[..., None, :] / m2[..., None, None])
    ex = x[..., L["ex"]]
    dx[..., L["ex"]] = np.where(act[..., None], (info - ex) / st.excitation_window, 0.0)
    return dx


# -- sampled form ------------------------------------------------------------------------------------

def sampled_step(x, r, y, dt: float, settings: PhysicalSettings):
    """One sample of the sampled (digital) form: the state at the previous sample and the new
    measurement in, the state at this sample and the voltage to hold until the next out.

    Parameters
    ----------
    x : array_like, shape (..., state_size)
        State after the previous call (:func:`initial_state` before the first).
    r : float or array_like, shape (...)
        Reference [m] at this sample (non-finite: the previous one is held).
    y : float or array_like, shape (...)
        Measured displacement [m] at this sample. A non-finite value is replaced by the previous
        valid one in the filters and skips the estimator's update.
    dt : float
        Sample time [s], > 0 (the same at every call).
    settings : PhysicalSettings
        The controller's settings.

    Returns
    -------
    x_new : ndarray, shape (..., state_size)
        The state at this sample (module docstring), broadcast over the leading axes of ``x``,
        ``r`` and ``y``.
    V : ndarray, shape (...)
        Voltage [V] to apply (zero-order hold) until the next sample, saturated at ``v_limit``.

    Raises
    ------
    TypeError
        ``settings`` is not a :class:`PhysicalSettings`, ``x`` not a real array, ``dt`` not a
        number.
    ValueError
        ``x``'s last axis is not :func:`state_size`, ``dt`` not finite and > 0.

    Examples
    --------
    Two 10 ms samples of a 0.1 mm reference step, the actuator not yet moving:

    >>> st = PhysicalSettings.from_params(pc.ActuatorParams.paper(), n_modes=10)
    >>> x, V1 = sampled_step(initial_state(st), 1e-4, 0.0, 0.01, st)
    >>> x, V2 = sampled_step(x, 1e-4, 0.0, 0.01, st)
    >>> x.shape, f"{float(V1):.3g} V", f"{float(V2):.3g} V"
    ((74,), '0.00311 V', '0.0104 V')

    Notes
    -----
    This runs the controller's one source, the scalar ``polyctl.compiled._physical_step`` (as
    plain Python, once per entry of the leading axes): the NumPy backend of the engines and of
    :class:`~polyctl.regulator.DigitalPhysical` run the same source, numba compiles it, and the
    C code generator translates it. A state that turns non-finite is returned as it is.

    Per call: (1) ``G_m`` advances by its exact FOH step from ``r_prev`` to ``r``; (2) the filter
    bank by one TR-BDF2 step with ``y_c`` linear from ``yc_prev`` to ``y_c`` and ``V_prev`` held; (3) the
    estimator takes the exact Sherman-Morrison step of the weighted least squares
    (``P^-1 += dt psi_n psi_n^T / m^2``) after the stabilised forgetting, clipped to the bounds and
    blended by the dead-zone factor; (4) the law uses the new estimates. The first call only
    initialises the memories (the loop is taken at rest).
    """
    st = _check_settings(settings)
    x = _state(x, st)
    dt = check_float(dt, "dt", "s", positive=True)
    yr = np.asarray(y, dtype=float)
    rr = np.asarray(r, dtype=float)
    shape = np.broadcast_shapes(x.shape[:-1], yr.shape, rr.shape)
    n = x.shape[-1]
    xs = np.array(np.broadcast_to(x, shape + (n,)), dtype=float).reshape(-1, n)
    rs = np.broadcast_to(rr, shape).ravel()
    ys = np.broadcast_to(yr, shape).ravel()
    c = scalar_constants(st, dt)
    S = compiled.physical_scratch(st.n_modes)
    xn = np.empty(n)
    V = np.empty(len(xs))
    step = compiled.python_kernel("_physical_step")
    for i in range(len(xs)):
        V[i], ok = step(c, xs[i], float(rs[i]), float(ys[i]), xn, S)
        if not ok:  # returned as it is (the step's guard would keep the last good state)
            xs[i] = xn
            V[i] = xn[-5]
    return xs.reshape(shape + (n,)), V.reshape(shape)


def scalar_constants(settings: PhysicalSettings, dt: float) -> np.ndarray:
    """The constant vector of the scalar form of :func:`sampled_step` (the compiled step of
    :class:`~polyctl.regulator.DigitalPhysical`), built once per settings and sample time.

    Every entry is computed by the same expression as in :func:`sampled_step`, so the scalar
    step does the same arithmetic; the layout is
    :func:`polyctl.compiled.physical_constants_layout` (named slices, the mode constants last).

    Parameters
    ----------
    settings : PhysicalSettings
        The controller's settings.
    dt : float
        Sample time [s], > 0.

    Returns
    -------
    numpy.ndarray
        float64, of length ``physical_constants_layout(n_modes)["size"]``.

    Raises
    ------
    TypeError
        ``settings`` is not a :class:`PhysicalSettings`, ``dt`` not a number.
    ValueError
        ``dt`` not finite and > 0.

    Examples
    --------
    >>> from polyctl import compiled
    >>> st = PhysicalSettings.from_params(pc.ActuatorParams.paper(), n_modes=10)
    >>> c = scalar_constants(st, 0.01)
    >>> L = compiled.physical_constants_layout(10)
    >>> c.size == L["size"], float(c[L["dt"]][0]), float(c[L["n_modes"]][0]), c[L["v_limit"]]
    (True, 0.01, 10.0, array([inf]))
    """
    st = _check_settings(settings)
    dt = check_float(dt, "dt", "s", positive=True)
    L = compiled.physical_constants_layout(st.n_modes, st.known_order)
    c = np.zeros(L["size"])
    Phi, G0, G1 = st.model_foh(dt)
    lo, up = st.bounds
    a1 = 1.0 / (_GAMMA * (2.0 - _GAMMA))
    values = {
        "dt": dt, "Phi": np.ravel(Phi), "G0": G0, "G1": G1, "lowpass": st.lowpass_foh(dt),
        "filter_pole": st.filter_pole, "gamma": _GAMMA, "c": 0.5 * _GAMMA * dt,
        "a0": (1.0 - _GAMMA) ** 2 * a1, "a1": a1, "rho": st.remainder_fraction,
        "mask_scale": st.mask / st.v_scale, "v_scale": st.v_scale,
        "adapt": 1.0 if st.adapt else 0.0, "forget": min(st.forgetting * dt, 1.0),
        "p_max": st.p_max, "lo": lo, "up": up, "rate": st.rate_limit * dt,
        "dead_zone": st.dead_zone, "a_s": 1.0 - math.exp(-dt / st.residual_window),
        "a_x": 1.0 - math.exp(-dt / st.excitation_window),
        "decay": -math.expm1(-st.lam * dt) / dt,
        "v_limit": math.inf if st.v_limit is None else st.v_limit,
        "lp_finite": 1.0 if math.isfinite(st.lowpass_cutoff) else 0.0,
        "n_modes": float(st.n_modes), "cn": st.mode_constants,
        "n_known": float(st.known_order), **_known_constants(st, dt)}
    missing = sorted(set(L) - set(values) - {"size"})
    if missing:  # pragma: no cover - the layout and this table are edited together
        raise AssertionError(f"no value for the constants {missing}")
    for name, v in values.items():
        c[L[name]] = v
    return c

def _known_constants(st, dt):
    """The exact zero-order-hold matrices of :meth:`PhysicalSettings.known_filter` at ``dt``."""
    kf = st.known_filter()
    if kf is None:
        return {"kA": [], "kB": [], "kC": [], "kD": []}
    A, B, C, D = kf
    m = A.shape[0]
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, m + 1))]]) * dt)
    return {"kA": E[:m, :m].ravel(), "kB": E[:m, m], "kC": C.ravel(), "kD": D.ravel()}


# -- read-outs -----------------------------------------------------------------------------------------

def estimates(x, settings: PhysicalSettings) -> np.ndarray:
    """``[alpha, beta, tau, kappa]`` [V s/m, V/m, s, 1] of the state, shape ``(..., 4)``.

    Parameters
    ----------
    x : array_like, shape (..., state_size)
        Controller state (module docstring).
    settings : PhysicalSettings
        The controller's settings (``n_modes``).

    Returns
    -------
    ndarray, shape (..., 4)
        ``exp(theta)``: ``alpha`` [V s/m], ``beta`` [V/m], ``tau`` [s], ``kappa`` [1].

    Raises
    ------
    TypeError
        ``settings`` is not a :class:`PhysicalSettings`, ``x`` not a real array.
    ValueError
        ``x``'s last axis is not :func:`state_size`.

    Examples
    --------
    >>> st = PhysicalSettings.from_params(pc.ActuatorParams.paper(), n_modes=10)
    >>> [f"{v:.4g}" for v in estimates(initial_state(st), st)]
    ['2795', '3.496e+06', '4.5', '1200']
    """
    st = _check_settings(settings)
    return np.exp(_state(x, st)[..., layout(st.n_modes)["theta"]])


def standard_errors(x, settings: PhysicalSettings) -> np.ndarray:
    """Relative standard errors [1] of ``alpha, beta, tau, kappa`` (of their logarithms).

    ``sqrt(diag(P) s2 4/lambda_f)``: the covariance of weighted least squares whose normalised
    residual (running variance ``s2``) is white noise passed through ``F`` (whose autocorrelation
    integrates to ``4/lambda_f`` times its variance). Model error is not white, so read them as
    the order of magnitude of the estimates' scatter, not as exact confidence intervals.

    Parameters
    ----------
    x : array_like, shape (..., state_size)
        Controller state (module docstring).
    settings : PhysicalSettings
        The controller's settings (``n_modes``, ``filter_pole``).

    Returns
    -------
    ndarray, shape (..., 4)
        Relative standard errors [1] of ``alpha``, ``beta``, ``tau``, ``kappa``; 0 for a held
        parameter.

    Raises
    ------
    TypeError
        ``settings`` is not a :class:`PhysicalSettings`, ``x`` not a real array.
    ValueError
        ``x``'s last axis is not :func:`state_size`.

    Examples
    --------
    Before any data: ``sqrt(p0 * 1 * 4/lambda_f)`` for the estimated ones, ``kappa`` held:

    >>> st = PhysicalSettings.from_params(pc.ActuatorParams.paper(), n_modes=10)
    >>> np.round(standard_errors(initial_state(st), st), 4)
    array([0.6325, 0.6325, 0.6325, 0.    ])
    """
    st = _check_settings(settings)
    x = _state(x, st)
    L = layout(st.n_modes)
    Pd = np.diagonal(_unpack(x[..., L["P"]]), axis1=-2, axis2=-1)
    s2 = x[..., L["s2"]]
    return np.sqrt(np.maximum(Pd, 0.0) * s2 * (4.0 / st.filter_pole))


def excitation(x, settings: PhysicalSettings):
    """``(lambda_min, identifiable)``: smallest eigenvalue [1] of the running information
    matrix of the normalised gradient, and whether it exceeds ``excitation_floor`` (the data of
    the last ``excitation_window`` seconds determine all four parameters).

    Parameters
    ----------
    x : array_like, shape (..., state_size)
        Controller state (module docstring).
    settings : PhysicalSettings
        The controller's settings (``n_modes``, ``excitation_floor``; a held parameter's
        direction does not count).

    Returns
    -------
    lambda_min : ndarray, shape (...)
        Smallest eigenvalue [1] of the running mean of ``psi_n psi_n^T / m^2``.
    identifiable : ndarray of bool, shape (...)
        ``lambda_min > excitation_floor``.

    Raises
    ------
    TypeError
        ``settings`` is not a :class:`PhysicalSettings`, ``x`` not a real array.
    ValueError
        ``x``'s last axis is not :func:`state_size`.

    Examples
    --------
    >>> st = PhysicalSettings.from_params(pc.ActuatorParams.paper(), n_modes=10)
    >>> lam, ok = excitation(initial_state(st), st)         # no data yet
    >>> float(lam), bool(ok)
    (0.0, False)
    """
    st = _check_settings(settings)
    x = _state(x, st)
    held = np.diag(1.0 - st.mask)  # a held parameter's direction does not count
    lam = np.linalg.eigvalsh(_unpack(x[..., layout(st.n_modes)["ex"]]) + held)[..., 0]
    return lam, lam > st.excitation_floor


def _geometry(settings, h, delta, Cm):
    """The geometry the readings assume: the given values, else the settings' nominal ones."""
    out = {}
    for name, value, unit in (("h", h, "m"), ("delta", delta, "m"), ("Cm", Cm, "m/C")):
        out[name] = (getattr(settings, name) if value is None
                     else check_float(value, name, unit, positive=True))
    return out


def health(x, settings: PhysicalSettings, *, h=None, delta=None, Cm=None) -> dict:
    """Health read-out of the state: the estimated groups first, then ``D``, ``R``, ``C``
    converted with a stated geometry.

    What the data determine are the groups ``tau = h^2/D`` [s], ``alpha = R/Cm`` [V s/m] and,
    with ``kappa`` held (the default, :class:`PhysicalSettings` ``estimate_kappa``),
    ``beta/kappa = delta/(h Cm C)`` [V/m]: at every frequency where ``|g| >> 1`` (all of them on
    Table 1) ``beta`` and ``kappa = h/delta`` enter the model only as their ratio. These come
    first, with their relative standard errors, and are what ``identifiable`` and the
    model-validity test (:func:`validity`) speak for.

    ``D = h^2/tau``, ``R = alpha Cm`` and ``C = 1/(Cm kappa (beta/kappa))`` need the geometry,
    which no displacement record can tell apart from ``D`` and ``C`` (only ``h^2/D``,
    ``R/Cm`` and ``delta/(h Cm C)`` appear in the plant). They are therefore *conditional*
    readings: "``D`` assuming ``h = h_assumed``", and so on. The geometry is the settings'
    nominal ``h``, ``delta``, ``Cm`` unless given here (a measured thickness, say), and is
    returned beside them (``h_assumed``, ``delta_assumed``, ``Cm_assumed``). With the nominal
    geometry wrong the conditional readings are wrong by the assumption while the groups stay
    right: a plant with ``h`` x1.3 reads ``D`` 41% low and ``C`` 30% high, with ``tau``,
    ``alpha`` and ``beta/kappa`` within their errors. Their standard errors are those of the
    groups: they hold *given* the geometry, and a relative error ``e_h`` of ``h`` adds
    ``2 e_h`` to ``D``'s.

    Parameters
    ----------
    x : array_like, shape (..., state_size)
        Controller state (module docstring).
    settings : PhysicalSettings
        The controller's settings, with the nominal ``h`` [m], ``delta`` [m] and ``Cm`` [m/C].
    h, delta, Cm : float, optional
        The geometry to convert with [m, m, m/C], each > 0; None keeps the settings' nominal
        value. Giving ``h`` or ``delta`` makes ``C`` use ``kappa = h/delta`` of the geometry
        instead of the controller's (held or poorly determined) ``kappa``.

    Returns
    -------
    dict of ndarray, shape (...)
        In this order: the groups ``tau`` [s], ``alpha`` [V s/m], ``beta_over_kappa`` [V/m],
        ``kappa`` [1] (held at ``kappa0`` unless estimated) and ``beta`` [V/m], their relative
        standard errors ``se_tau``, ``se_alpha``, ``se_beta_over_kappa``, ``se_kappa``,
        ``se_beta`` [1] (of the logarithms; 0 for a held parameter); the conditional readings
        ``D`` [m^2/s], ``R`` [ohm], ``C`` [F], ``h_over_delta`` [1] and ``se_D``, ``se_R``,
        ``se_C`` [1]; the geometry they assume, ``h_assumed`` [m], ``delta_assumed`` [m],
        ``Cm_assumed`` [m/C]; ``excitation`` [1] and ``identifiable`` (bool). A change of ``Cm``
        itself shows as equal relative changes of ``1/R`` and ``C``.

    Raises
    ------
    TypeError
        ``settings`` is not a :class:`PhysicalSettings`, ``x`` not a real array, a geometry
        value not a number.
    ValueError
        ``x``'s last axis is not :func:`state_size`; a geometry value not finite and > 0.

    Examples
    --------
    At the initial estimates, the nominal plant:

    >>> p = pc.ActuatorParams.paper()
    >>> st = PhysicalSettings.from_params(p, n_modes=10)
    >>> h = health(initial_state(st), st)
    >>> list(h)[:3], f"{h['tau']:.3g} s", bool(h["identifiable"])
    (['tau', 'alpha', 'beta_over_kappa'], '4.5 s', False)
    >>> [round(float(h[k] / getattr(p, k)), 6) for k in ("D", "R", "C")]
    [1.0, 1.0, 1.0]

    The same estimates read with a measured ``h`` 30% above the nominal one:

    >>> g = health(initial_state(st), st, h=1.3 * p.h)
    >>> round(float(g["D"] / p.D), 4), round(float(g["C"] / p.C), 4), float(g["h_assumed"])
    (1.69, 0.7692, 3.9e-05)
    """
    st = _check_settings(settings)
    geo = _geometry(st, h, delta, Cm)
    x = _state(x, st)
    a, b, t, k = np.moveaxis(estimates(x, st), -1, 0)
    cov = _log_covariance(x, st)
    var = np.diagonal(cov, axis1=-2, axis2=-1)
    se = np.sqrt(np.maximum(var, 0.0))
    se_bk = np.sqrt(np.maximum(var[..., 1] + var[..., 3] - 2.0 * cov[..., 1, 3], 0.0))
    lam, ok = excitation(x, st)
    given = h is not None or delta is not None
    kap = geo["h"] / geo["delta"] if given else k
    se_C = se_bk if given or not st.estimate_kappa else se[..., 1]
    shape = np.shape(t)
    return {"tau": t, "alpha": a, "beta_over_kappa": b / k, "kappa": k, "beta": b,
            "se_tau": se[..., 2], "se_alpha": se[..., 0], "se_beta_over_kappa": se_bk,
            "se_kappa": se[..., 3], "se_beta": se[..., 1],
            "D": geo["h"] ** 2 / t, "R": a * geo["Cm"], "C": 1.0 / ((b / k) * kap * geo["Cm"]),
            "h_over_delta": k * np.ones(shape) if not given else np.full(shape, kap),
            "se_D": se[..., 2], "se_R": se[..., 0], "se_C": se_C,
            "h_assumed": np.full(shape, geo["h"]), "delta_assumed": np.full(shape, geo["delta"]),
            "Cm_assumed": np.full(shape, geo["Cm"]), "excitation": lam, "identifiable": ok}


def _log_covariance(x, st):
    """Covariance [1] of the log-parameters: ``P s2 4/lambda_f`` (as :func:`standard_errors`)."""
    L = layout(st.n_modes)
    P = _unpack(x[..., L["P"]])
    return P * (x[..., L["s2"]] * (4.0 / st.filter_pole))[..., None]


#: Entries of ``SimulationResult.physical`` (:func:`health_series`): the estimated groups and
#: their standard errors first, then the readings that assume a geometry, the geometry, and the
#: identifiability and validity of the model.
HEALTH_FIELDS = ("tau", "alpha", "beta_over_kappa", "kappa", "beta", "se_tau", "se_alpha",
                 "se_beta_over_kappa", "se_kappa", "se_beta", "D", "R", "C", "h_over_delta",
                 "se_D", "se_R", "se_C", "h_assumed", "delta_assumed", "Cm_assumed",
                 "excitation", "identifiable", "valid", "unmodelled_lag", "se_unmodelled_lag",
                 "residual_ratio", "residual_fraction", "noise_std")

#: Significance [standard errors] an unmodelled lag above ``validity_lag`` needs to make the
#: model invalid. Its standard error assumes the residual is filtered white noise over the whole
#: window and is conservative (the scatter of the lag on the nominal plant under 1-5% noise was
#: within half of it), hence 1.5 rather than 2-3; the size threshold ``validity_lag`` is what
#: keeps noise from raising false alarms.
LAG_SIGNIFICANCE = 1.5


@functools.lru_cache(maxsize=64)
def _noise_gain(lf, lam, cutoff, dt):
    """RMS [1/s] of the prediction error per unit ``alpha`` and unit-variance white measurement
    noise, through the closed loop of an exact model (bilinear discretisation, impulse energy)."""
    d = -math.expm1(-lam * dt) / dt
    F = np.array([lf * lf])
    Fd = np.array([1.0, 2.0 * lf, lf * lf])
    if math.isfinite(cutoff) and cutoff * dt <= 700.0:
        # e_noise = -alpha F (s + d) s (s + w)/(s^2 + w s + d w) n, w the law's low-pass cutoff:
        # the law's feedback through the exact plant returns the low-frequency part of the
        # noise (checked against runs on the model's own plant: residual_ratio 1.1-1.8 at 1-5%)
        num = np.polymul(np.polymul(F, [1.0, d]), [1.0, cutoff, 0.0])
        den = np.polymul(Fd, [1.0, cutoff, d * cutoff])
    else:  # no low-pass: e_noise = -alpha F s n
        num, den = np.polymul(F, [1.0, 0.0]), Fd
    b, a = scipy.signal.bilinear(num, den, fs=1.0 / dt)
    n = int(min(max(60.0 / (lf * dt), 2000), 400000))
    imp = np.zeros(n)
    imp[0] = 1.0
    return float(np.sqrt(np.sum(scipy.signal.lfilter(b, a, imp) ** 2)))


def _window_sum(a, w):
    c = np.cumsum(a, axis=0)
    c[w:] = c[w:] - c[:-w]
    return c


def noise_level(y_measured) -> float:
    """Standard deviation [m] of white measurement noise, estimated from the measurement.

    ``1.4826 MAD(d2 y) / sqrt(6)``: the second difference of a displacement that is smooth on
    the scale of a sample is the noise's, whose variance is 6 times the noise's; the median
    absolute deviation ignores the few samples where the motion itself or an outlier shows.

    Parameters
    ----------
    y_measured : array_like
        Measurements [m] at the samples (NaN for dropouts, skipped).

    Returns
    -------
    float
        The estimate [m]; 0 with fewer than 3 finite samples.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> y = 1e-5 * np.sin(np.arange(3000) * 0.01) + 1e-6 * rng.standard_normal(3000)
    >>> round(noise_level(y) * 1e6, 1)
    1.0
    """
    y = np.asarray(y_measured, dtype=float).ravel()
    d2 = np.diff(y, 2)
    d2 = d2[np.isfinite(d2)]
    if d2.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


def validity(states, settings: PhysicalSettings, dt: float, y_measured) -> dict:
    """Model-validity test over the controller's recorded states: does the physical model
    explain the data of the last ``excitation_window`` seconds?

    From the estimator's own prediction error of the filtered voltage,
    ``e = F V - alpha sFy - beta F w`` (what it minimises), two tests over a sliding window of
    ``excitation_window`` seconds; the model is ``valid`` where neither fires:

    - *Prediction error against the noise level.* The RMS of ``e`` against what white
      measurement noise of the level :func:`noise_level` finds in ``y_measured`` gives through
      the closed loop of an exact model (``residual_ratio``, about 1 on the model's own plant);
      above ``validity_noise_ratio``, and above ``validity_floor`` of the RMS of ``F V``
      (``residual_fraction``), the model leaves out something the data show.
    - *Unmodelled lag.* The coefficient ``c`` [s] of ``e`` on ``s F V`` (the signature of
      a delay, a sensor lag or a mechanical mode, all ``V(t - c)`` to first order), fitted
      jointly with the estimator's gradient; the regressor ``s F V`` carries the measurement
      noise through the law, so ``c`` is estimated with a noise-free instrument
      (``s F dy_d/dt`` of the reference model, instrumental variables; Ljung, *System
      Identification*, 2nd ed., 1999, sec. 7.6) and is unbiased by noise. Larger than
      ``validity_lag`` and :data:`LAG_SIGNIFICANCE` of its standard errors, the model is
      structurally wrong: the groups are biased (about 0.55% a millisecond of lag).

    An abrupt change of the plant fails the first test while the estimator adapts, until the
    transient has left the window: the window's data were not made by one model.

    Before the window holds one correlation time of ``e`` (``4/lambda_f``) there is no verdict
    and ``valid`` is False (not shown valid), as it is where the data were not finite.

    Whiteness of ``e`` itself is not the test: the equation error of a differentiating
    inverse is never white (it carries ``alpha s n``), and ``F`` colours it over ``4/lambda_f``.

    Parameters
    ----------
    states : array_like, shape (N, state_size)
        The controller's state at each sample, with at least ``"ym"``, ``"f"`` and ``"theta"``
        filled (module docstring).
    settings : PhysicalSettings
        The controller's settings.
    dt : float
        Sample time [s], > 0.
    y_measured : array_like, shape (N,)
        The measurement the controller got [m] (NaN for dropouts), for the noise level.

    Returns
    -------
    dict of numpy.ndarray, shape (N,)
        ``valid`` (bool), ``unmodelled_lag`` ``c`` [s], ``se_unmodelled_lag`` [s],
        ``residual_ratio`` [1], ``residual_fraction`` [1] (NaN before a verdict) and
        ``noise_std`` [m] (one value, repeated).

    Raises
    ------
    TypeError
        ``settings`` is not a :class:`PhysicalSettings`, ``dt`` not a number.
    ValueError
        ``dt`` not finite and > 0, ``states`` not ``(N, state_size)``, ``y_measured`` not of
        length ``N``.

    Examples
    --------
    On the model's own plant the model is valid:

    >>> sc = pc.Scenario(params=pc.ActuatorParams.paper(), t_end=20.0, noise_std=1e-6)
    >>> res = pc.simulate(sc, controller="physical", engine="digital")
    >>> bool(res.physical["valid"][-1]), bool(res.physical["identifiable"][-1])
    (True, True)
    """
    st = _check_settings(settings)
    dt = check_float(dt, "dt", "s", positive=True)
    S = _state(states, st)
    if S.ndim != 2:
        raise ValueError(f"states must have shape (N, {state_size(st)}), got {S.shape}")
    n = S.shape[0]
    y = np.asarray(y_measured, dtype=float).ravel()
    if y.size != n:
        raise ValueError(f"y_measured must have length {n} (one per state) [m], got {y.size}")
    L = layout(st.n_modes)
    th, f = S[:, L["theta"]], S[:, L["f"]]
    lf = st.filter_pole
    psi, e = _regression(f, _model(th, st), lf)
    phi = lf * (f[:, 0] - f[:, 1])                        # s F V [V/s]
    bi, ai = scipy.signal.bilinear([lf * lf, 0.0], [1.0, 2.0 * lf, lf * lf], fs=1.0 / dt)
    zeta = scipy.signal.lfilter(bi, ai, S[:, L["ym"].start + 1]) * np.exp(th[:, 0])
    cols = np.flatnonzero(st.mask)
    X = np.concatenate([psi[:, cols], phi[:, None]], axis=1)
    Z = np.concatenate([psi[:, cols], zeta[:, None]], axis=1)
    finite = np.all(np.isfinite(X), axis=1) & np.all(np.isfinite(Z), axis=1) & np.isfinite(e)
    X, Z, e = (np.where(finite[:, None], X, 0.0), np.where(finite[:, None], Z, 0.0),
               np.where(finite, e, 0.0))
    sx = np.sqrt(np.mean(X * X, axis=0)) + 1e-300
    sz = np.sqrt(np.mean(Z * Z, axis=0)) + 1e-300
    Xs, Zs = X / sx, Z / sz
    w = max(int(round(st.excitation_window / dt)), 1)
    m = Xs.shape[1]
    A = _window_sum(Zs[:, :, None] * Xs[:, None, :], w)
    zb = _window_sum(Zs * e[:, None], w)
    ZZ = _window_sum(Zs[:, :, None] * Zs[:, None, :], w)
    E = np.maximum(_window_sum(e * e, w), 0.0)
    cnt = np.minimum(np.arange(1, n + 1), w).astype(float)
    eye = np.eye(m)
    ridge = (1e-9 * np.abs(np.trace(A, axis1=1, axis2=2)) + 1e-300)[:, None, None] * eye
    Ai = np.linalg.inv(A + ridge)
    coef = (Ai @ zb[:, :, None])[:, :, 0]
    cov = (E / cnt)[:, None, None] * (Ai @ ZZ @ np.swapaxes(Ai, 1, 2)) * ((4.0 / lf) / dt)
    c = coef[:, -1] / sx[-1]
    se_c = np.sqrt(np.maximum(cov[:, -1, -1], 0.0)) / sx[-1]
    sigma = noise_level(y)
    g = _noise_gain(lf, st.lam, st.lowpass_cutoff, dt)
    a2 = _window_sum(np.exp(2.0 * th[:, 0]), w)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.sqrt(E / (sigma * sigma * g * g * a2))
        frac = np.sqrt(E / _window_sum(f[:, 1] * f[:, 1], w))
    ratio = np.where(E > 0.0, ratio, 0.0)
    frac = np.where(E > 0.0, frac, 0.0)
    size_bad = (ratio > st.validity_noise_ratio) & (frac > st.validity_floor)
    lag_bad = (np.abs(c) > st.validity_lag) & (np.abs(c) > LAG_SIGNIFICANCE * se_c)
    bad_data = _window_sum((~finite).astype(float), w) > 0.0
    # a verdict needs at least one correlation time of the filtered residual (4/lambda_f)
    enough = cnt * dt >= 4.0 / lf
    c, se_c, ratio, frac = (np.where(enough, v, np.nan) for v in (c, se_c, ratio, frac))
    return {"valid": enough & ~(size_bad | lag_bad | bad_data), "unmodelled_lag": c,
            "se_unmodelled_lag": se_c, "residual_ratio": ratio, "residual_fraction": frac,
            "noise_std": np.full(n, sigma)}


def reference_response(pst: PhysicalSettings, r: np.ndarray, dt: float) -> np.ndarray:
    """``y_d = G_m r`` on the grid by the exact FOH step the physical controller uses.

    Parameters
    ----------
    pst : PhysicalSettings
        The controller's settings (its ``G_m``).
    r : numpy.ndarray
        Reference [m] at the samples.
    dt : float
        Sample time [s].

    Returns
    -------
    numpy.ndarray
        ``y_d`` [m] at the samples, from rest.

    Examples
    --------
    >>> import numpy as np
    >>> from polyctl.regulator import physical as phys
    >>> from polyctl.regulator.physical import reference_response
    >>> st = PhysicalSettings.from_params(pc.ActuatorParams.paper())
    >>> y = reference_response(st, np.ones(2001), 0.01)
    >>> float(y[0]), round(float(y[-1]), 6)
    (0.0, 1.0)
    """
    Phi, G0, G1 = pst.model_foh(dt)  # the controller's own causal step, so y_d is its target
    xm = np.zeros(2)
    out = np.empty(r.size)
    for k in range(r.size):
        out[k] = xm[0]
        if k + 1 < r.size:
            xm = Phi @ xm + G0 * r[k] + G1 * r[k + 1]
    return out


def health_series(states: np.ndarray, settings: PhysicalSettings, dt: float | None = None,
                  y_measured=None, *, h=None, delta=None, Cm=None) -> dict:
    """Health read-out over time from the controller's states, ``(N, state_size)``: the groups
    with their standard errors first, the conditional ``D``, ``R``, ``C``, and the
    identifiability and validity of the model.

    Parameters
    ----------
    states : numpy.ndarray
        The physical controller's state at each sample (at least the estimates, covariance,
        residual variance and information matrix filled; for the validity test also the
        regressor filters ``"f"`` and the reference model ``"ym"``).
    settings : PhysicalSettings
        Its settings (the nominal ``h``, ``delta``, ``Cm`` unless given).
    dt : float, optional
        Sample time [s] of the states; with ``y_measured``, runs :func:`validity`. Without
        them the model is not tested and ``valid`` is False throughout (not shown valid), the
        other validity entries NaN.
    y_measured : array_like, shape (N,), optional
        The measurement the controller got [m] (the noise level of the validity test).
    h, delta, Cm : float, optional
        Geometry for the conditional readings, as :func:`health`.

    Returns
    -------
    dict of numpy.ndarray
        :data:`HEALTH_FIELDS`, each of shape ``(N,)``: :func:`health`'s entries and
        :func:`validity`'s.

    Raises
    ------
    TypeError, ValueError
        As :func:`health` and :func:`validity`.

    Examples
    --------
    >>> from polyctl.regulator.physical import health_series
    >>> st = PhysicalSettings.from_params(pc.ActuatorParams.paper())
    >>> h = health_series(initial_state(st, (3,)), st)
    >>> list(h)[:3], f"{h['D'][0]:.3g}", f"{h['C'][0]:.3g}", bool(h["valid"][0])
    (['tau', 'alpha', 'beta_over_kappa'], '2e-10', '5.33e-05', False)
    """
    st = _check_settings(settings)
    states = np.asarray(states)
    out = {k: np.asarray(v) for k, v in health(states, st, h=h, delta=delta, Cm=Cm).items()}
    if dt is not None and y_measured is not None:
        out.update(validity(states, st, dt, y_measured))
    else:
        n = states.shape[:-1]
        out.update(valid=np.zeros(n, bool), **{k: np.full(n, np.nan) for k in (
            "unmodelled_lag", "se_unmodelled_lag", "residual_ratio", "residual_fraction",
            "noise_std")})
    return {k: out[k] for k in HEALTH_FIELDS}

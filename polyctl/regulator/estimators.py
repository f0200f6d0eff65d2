"""The recursive estimators of the regulator, and :class:`RecursiveEstimator` for any regression.

One family of algorithms, each a documented recursion on the kernels of
:mod:`polyctl.regulator.kernels` (any array shape, any number of parameters):

======================  ==========================================  ================
estimator, forgetting   sampled step (weight ``dt/m^2``)            continuous block
======================  ==========================================  ================
``rls, bounded_trace``  :func:`~.kernels.rls_step`: forgetting      :func:`~.kernels.rls_derivative`
                        that stops as ``tr P`` reaches ``p_max``
                        (the default; Ioannou & Sun 1996,
                        sec. 4.3)
``rls, exponential``    :func:`~.kernels.rls_exponential_step`:     :func:`~.kernels.exponential_derivative`
                        the textbook recursion (Åström &
                        Wittenmark 1995, sec. 2.2; Ljung 1999,
                        sec. 11.2), capped at ``p_max``
``rls, directional``    :func:`~.kernels.rls_directional_step`:     refused (no smooth continuous form)
                        forgetting only along the regressor
                        (Bittanti, Bolzern & Campi 1990)
``kalman``              :func:`~.kernels.kalman_step`:              :func:`~.kernels.kalman_derivative`
                        random-walk parameters (Ljung 1999,
                        sec. 11.2; MATLAB ``recursiveLS``)
``gradient``            :func:`~.kernels.gradient_step`:            :func:`~.kernels.gradient_derivative`
                        normalised gradient (Åström & Wittenmark
                        sec. 2.2; MATLAB ``recursiveLS``)
======================  ==========================================  ================

Around every method, in this order, each off unless set: the smooth dead zone
(:func:`~.kernels.dead_zone_factor`), the excitation freeze (the step shortened by
:func:`~.kernels.excitation_factor` of the excitation monitor), leakage towards ``theta0``
(sigma-modification, :func:`~.kernels.leak`) and covariance resetting (``P`` back to ``P0`` after
``|e|`` stayed above a threshold for a given time: a detected change; Åström & Wittenmark, ch. 11).

The excitation monitor is the smallest eigenvalue of an exponentially weighted mean of
``phi phi^T / (1 + phi^T phi)`` (:func:`~.kernels.excitation_update`): in ``[0, 1)``, near 0 when
some direction of the parameter space gets no information. Freezing the estimator below a floor is
what keeps measurement noise without excitation from walking the estimates (the alternative to a
dead zone, which needs the noise level).

:class:`SampledEstimator` is the estimator of the sampled engine and of
:class:`~polyctl.regulator.DigitalSTR` (one or a batch of :class:`STRSettings` at one sample time;
its constants also feed the compiled kernels of :mod:`polyctl.compiled`), :func:`check_continuous`
and :func:`continuous_derivative` serve :func:`~polyctl.regulator.blocks.estimator_block`, and
:class:`RecursiveEstimator` runs the same kernels on any linear regression ``z = phi^T theta + e``,
like MATLAB's ``recursiveLS``.
"""

from __future__ import annotations

import math
import numbers

import numpy as np
from numpy.typing import ArrayLike

from .. import compiled
from .._validate import (
    MAGNITUDE,
    _short,
    check_bool,
    check_choice,
    check_float,
    check_int,
    real_array,
    real_sample,
)
from . import kernels as K
from .settings import ESTIMATORS, FORGETTING, STRSettings

__all__ = ["ESTIMATORS", "FORGETTING", "METHODS", "method_code", "estimator_key",
           "EST_CONSTANTS", "AUX_NAMES", "SampledEstimator", "check_continuous",
           "continuous_derivative", "RecursiveEstimator", "EXCITATION_RECORD_DT",
           "excitation_every"]

# the scalar source of the estimator step (one loop at a time), as plain Python
_py_estimate = compiled.python_kernel("_estimate")
_py_monitor = compiled.python_kernel("_monitor")

#: ``(estimator, forgetting)`` -> code of the compiled kernels (forgetting None unless "rls").
METHODS = {("rls", "bounded_trace"): 0, ("rls", "exponential"): 1, ("rls", "directional"): 2,
           ("kalman", None): 3, ("gradient", None): 4}

#: Per-scenario constants of the compiled estimator (:func:`SampledEstimator.constants`), after
#: the ones the kernels already had (``beta``, ``p_max``, bounds, ``normalize``, dead zone).
EST_CONSTANTS = (("code", "lam", "gain_dt", "retain", "reset_threshold", "reset_samples", "p0",
                  "x_retain", "x_floor", "monitor", "noise_variance")
                 + tuple(f"theta0_{i}" for i in range(4))
                 + tuple(f"Q{i}{j}" for i in range(4) for j in range(4)))
N_EST_CONSTANTS = len(EST_CONSTANTS)  # 31

#: Estimator state besides ``theta`` and ``P``: the reset counter [samples], the last excitation
#: [1] and the monitor's information matrix (4 x 4, row by row).
AUX_NAMES = (("reset_count", "excitation")
             + tuple(f"Rx{i}{j}" for i in range(4) for j in range(4)))
N_AUX = len(AUX_NAMES)  # 18


#: The excitation monitor starts at this many times the excitation floor (``R0`` of
#: :func:`excitation_start`): a start-up grace. Without it the estimator would stay frozen until a
#: full window of data had shown every direction excited, and the first seconds of adaptation, which
#: learn most of the DC gain, would be lost (measured on the paper scenario: RMS error before the
#: change 4.7% instead of 1.9%). Without excitation the start decays to the floor within
#: ``ln(10) = 2.3`` windows.
EXCITATION_START = 10.0


#: [s] The excitation monitor's smallest eigenvalue is recorded about this often (and held between):
#: its window is seconds long, and an eigenvalue per sample would double the compiled loop's cost.
EXCITATION_RECORD_DT = 0.1


def excitation_every(dt: float) -> int:
    """Samples between two records of the excitation (:data:`EXCITATION_RECORD_DT`), at least 1.

    Parameters
    ----------
    dt : float
        Sample time [s].

    Returns
    -------
    int
        ``round(EXCITATION_RECORD_DT / dt)``, at least 1 [samples].

    Examples
    --------
    >>> from polyctl.regulator.estimators import excitation_every
    >>> excitation_every(0.01), excitation_every(0.5)
    (10, 1)
    """
    return max(1, int(round(EXCITATION_RECORD_DT / dt)))


def excitation_start(settings: STRSettings) -> np.ndarray:
    """``R0 = EXCITATION_START excitation_floor I`` (4 x 4), where the excitation monitor starts."""
    return EXCITATION_START * settings.excitation_floor * np.eye(K.N_THETA)


def estimator_key(settings: STRSettings) -> tuple[str, str | None]:
    """``(estimator, forgetting)`` of settings, forgetting None unless ``estimator="rls"``.

    Parameters
    ----------
    settings : STRSettings
        The regulator's settings.

    Returns
    -------
    tuple
        ``(estimator, forgetting)``, a key of :data:`METHODS`.

    Examples
    --------
    >>> from polyctl.regulator.estimators import estimator_key
    >>> st = pc.STRSettings.default(pc.ActuatorParams.paper())
    >>> estimator_key(st), estimator_key(st.replace(estimator="kalman"))
    (('rls', 'bounded_trace'), ('kalman', None))
    """
    return (settings.estimator, settings.forgetting if settings.estimator == "rls" else None)


def method_code(settings: STRSettings) -> int:
    """The compiled kernels' code of the settings' estimator (:data:`METHODS`).

    Parameters
    ----------
    settings : STRSettings
        The regulator's settings.

    Returns
    -------
    int
        ``METHODS[estimator_key(settings)]``.

    Examples
    --------
    >>> from polyctl.regulator.estimators import method_code
    >>> st = pc.STRSettings.default(pc.ActuatorParams.paper())
    >>> method_code(st), method_code(st.replace(estimator="kalman"))
    (0, 3)
    """
    return METHODS[estimator_key(settings)]


def _check_settings(st) -> STRSettings:
    if not isinstance(st, STRSettings):
        raise TypeError(f"settings must be an STRSettings, got {type(st).__name__}")
    return st


class SampledEstimator:
    """The estimator of one or a batch of :class:`STRSettings` at sample time ``dt`` [s].

    Works in the scaled units of :mod:`polyctl.regulator.kernels`; the batch must share the
    estimator, the forgetting and ``normalize`` (:func:`polyctl.sim.sampled.simulate_batch` splits
    mixed batches). Its steps run the scalar source the compiled engines run
    (:func:`polyctl.compiled.python_kernel` ``"_estimate"``), one loop after the other: the
    engines take only its :meth:`constants`. With the default settings (``"rls"``,
    ``"bounded_trace"``, no leakage, no reset, no excitation floor) :meth:`step` is the
    bounded-trace step of :func:`~.kernels.rls_step`, to rounding.

    Parameters
    ----------
    settings : STRSettings or sequence of STRSettings
        The settings of each loop.
    dt : float
        Sample time [s].
    single : bool, optional
        Scalars and 1-D arrays for one loop (default when one settings object is given), else
        arrays with a leading batch axis.
    monitor : bool
        Run the excitation monitor even without an excitation floor (for :attr:`excitation
        <polyctl.regulator.DigitalSTR.excitation>`).

    Raises
    ------
    TypeError
        An entry of ``settings`` that is not an STRSettings.
    ValueError
        No settings, a batch mixing estimators, or ``gradient_gain dt >= 2`` for the normalised
        gradient (unstable sampled step).

    Examples
    --------
    >>> from polyctl.regulator.estimators import SampledEstimator
    >>> st = pc.STRSettings.default(pc.ActuatorParams.paper())
    >>> est = SampledEstimator(st, 0.01)
    >>> est.key, est.single, est.plain
    (('rls', 'bounded_trace'), True, True)
    """

    def __init__(self, settings: STRSettings | list[STRSettings], dt: float,
                 single: bool | None = None, monitor: bool = False):
        sts = [settings] if isinstance(settings, STRSettings) else list(settings)
        if not sts:
            raise ValueError("settings must hold at least one STRSettings")
        for st in sts:
            _check_settings(st)
        self.dt = dt = check_float(dt, "dt", "s", positive=True)
        keys = {(estimator_key(st), st.normalize) for st in sts}
        if len(keys) > 1:
            raise ValueError(f"one batch runs one estimator and one normalize flag, got "
                             f"{sorted(keys, key=str)}")
        self.settings = sts
        self.B = B = len(sts)
        self.single = single = (B == 1) if single is None else bool(single)
        if single and B != 1:
            raise ValueError(f"single=True needs one settings object, got {B}")
        first = sts[0]
        self.key = estimator_key(first)
        self.code = METHODS[self.key]
        self.normalize = first.normalize
        for st in sts:
            if (st.estimator == "gradient" and st.normalize and st.gradient_gain * dt >= 2.0):
                raise ValueError(f"gradient_gain * dt must be < 2 for a stable normalised gradient "
                                 f"step, got gradient_gain={st.gradient_gain!r} 1/s, dt={dt!r} s")

        def per(values):
            a = np.array(values, dtype=float)
            return a[0] if single else a

        self.lo = per([st.scaled(st.lower) for st in sts])
        self.up = per([st.scaled(st.upper) for st in sts])
        self.th0 = per([st.scaled(st.theta0) for st in sts])
        self.P0 = per([st.p0 * np.eye(K.N_THETA) for st in sts])
        self.p0 = per([st.p0 for st in sts])
        self.p_max = per([st.p_max for st in sts])
        self.beta = per([st.beta if st.forgetting_factor is None else st.beta_at(dt)
                         for st in sts])
        self.lam = per([st.forgetting_factor_at(dt) for st in sts])
        self.Q = per([st.process_noise_matrix for st in sts])
        self.gain = per([st.gradient_gain for st in sts])
        self.dz = (None if all(st.dead_zone == 0 for st in sts) else
                   per([st.dead_zone / st.y_scale for st in sts]))
        self.retain = (None if all(st.leakage == 0 for st in sts) else
                       per([math.exp(-st.leakage * dt) for st in sts]))
        self.thr = (None if all(st.reset_threshold == 0 for st in sts) else
                    per([st.reset_threshold / st.y_scale for st in sts]))
        self.n_reset = per([max(1, math.ceil(st.reset_time / dt - 1e-9)) for st in sts])
        self.floor = (None if all(st.excitation_floor == 0 for st in sts) else
                      per([st.excitation_floor for st in sts]))
        self.x_retain = per([math.exp(-dt / st.excitation_window) for st in sts])
        self.monitor = bool(monitor) or self.floor is not None
        #: today's estimator and nothing around it: the bounded-trace RLS step alone
        self.plain = (self.code == 0 and self.retain is None and self.thr is None
                      and self.floor is None)
        self._ec = self.constants()

    # -- state ------------------------------------------------------------------------------
    def initial_aux(self) -> tuple:
        """``(reset_count, R, excitation)``: zero counter(s), the monitor's initial information
        matrix ``R0 = EXCITATION_START excitation_floor I`` (:func:`excitation_start`) and the
        last excitation computed (updated only with an excitation floor).

        Returns
        -------
        tuple
            ``(reset_count [samples], R (4 x 4) [1], excitation [1])``, scalars and one matrix
            for a single loop, else with a leading batch axis.

        Examples
        --------
        >>> from polyctl.regulator.estimators import SampledEstimator
        >>> st = pc.STRSettings.default(pc.ActuatorParams.paper(), excitation_floor=3e-7)
        >>> count, R, x = SampledEstimator(st, 0.01).initial_aux()
        >>> count, x
        (0.0, 3e-06)
        """
        R0 = np.array([excitation_start(st) for st in self.settings])
        x0 = np.array([EXCITATION_START * st.excitation_floor for st in self.settings])
        if self.single:
            return 0.0, R0[0], float(x0[0])
        return np.zeros(self.B), R0, x0

    # -- one sample ---------------------------------------------------------------------------
    def method_step(self, th: np.ndarray, P: np.ndarray, phi: np.ndarray, z
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The method's own update ``(theta, P, e)``, without dead zone, freeze, leakage, reset.

        Parameters
        ----------
        th : ndarray, shape (..., 4)
            Estimates (scaled units).
        P : ndarray, shape (..., 4, 4)
            Covariance (scaled units).
        phi : ndarray, shape (..., 4)
            Regressor (:func:`~polyctl.regulator.kernels.regressor`).
        z : float or ndarray
            Measurement ``s^2/Lambda y`` [1].

        Returns
        -------
        theta, P, e : ndarray
            Estimates and covariance after the sample, prediction error before it [1].

        Examples
        --------
        >>> from polyctl.regulator.estimators import SampledEstimator
        >>> st = pc.STRSettings.default(pc.ActuatorParams.paper())
        >>> est = SampledEstimator(st, 0.01)
        >>> th, P = st.scaled(st.theta0), st.p0 * np.eye(4)
        >>> th1, P1, e = est.method_step(th, P, np.array([0.1, 0.2, 0.05, 0.1]), 0.3)
        >>> np.round(th1, 4), round(float(e), 4)
        (array([3.6671, 0.3548, 1.3249, 3.8299]), -0.9321)
        """
        L = compiled.ESTIMATOR_CONSTANTS
        ec = self._ec.copy()  # the method alone: no monitor, leakage or reset, no dead zone
        ec[:, L["monitor"]] = 0.0
        ec[:, L["retain"]] = 1.0
        ec[:, L["reset_threshold"]] = 0.0
        th_n, P_n, e, _ = self._run(ec, th, P, None, phi, z, dead_zone=False)
        return th_n, P_n, e

    def monitor_step(self, aux: tuple, phi: np.ndarray) -> tuple:
        """Only the excitation monitor (the estimator paused): the new ``aux``.

        Parameters
        ----------
        aux : tuple
            ``(reset_count, R, excitation)`` from :meth:`initial_aux` or a previous step.
        phi : ndarray, shape (..., 4)
            Regressor.

        Returns
        -------
        tuple
            ``aux`` with ``R`` updated (``aux`` itself when the monitor is off).

        Examples
        --------
        >>> from polyctl.regulator.estimators import SampledEstimator
        >>> st = pc.STRSettings.default(pc.ActuatorParams.paper(), excitation_floor=3e-7)
        >>> est = SampledEstimator(st, 0.01)
        >>> aux = est.monitor_step(est.initial_aux(), np.array([0.1, 0.2, 0.05, 0.1]))
        >>> round(float(est.excitation(aux)), 10)
        2.997e-06
        """
        if not self.monitor:
            return aux
        rows = self.pack_aux(aux, self.B)
        phi = np.broadcast_to(np.asarray(phi, float), (self.B, K.N_THETA))
        for b in range(self.B):
            _py_monitor(self._ec[b], phi[b], rows[b])
        return self._unpack_aux(rows)

    def step(self, th: np.ndarray, P: np.ndarray, aux: tuple, phi: np.ndarray, z
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple]:
        """One sample: ``(theta, P, e, aux)`` after it.

        Parameters
        ----------
        th : ndarray, shape (..., 4)
            Estimates (scaled units).
        P : ndarray, shape (..., 4, 4)
            Covariance (scaled units).
        aux : tuple
            ``(reset_count, R, excitation)`` from :meth:`initial_aux` (or a previous step).
        phi : ndarray, shape (..., 4)
            Regressor (:func:`~polyctl.regulator.kernels.regressor`).
        z : float or ndarray
            Measurement ``s^2/Lambda y`` [1].

        Returns
        -------
        theta, P : ndarray
            Estimates and covariance after the sample.
        e : ndarray
            Prediction error before the update [1].
        aux : tuple
            The new ``(reset_count, R, excitation)``.

        Examples
        --------
        >>> from polyctl.regulator.estimators import SampledEstimator
        >>> st = pc.STRSettings.default(pc.ActuatorParams.paper())
        >>> est = SampledEstimator(st, 0.01)
        >>> th, P = st.scaled(st.theta0), st.p0 * np.eye(4)
        >>> th1, P1, e, aux = est.step(th, P, est.initial_aux(), np.array([0.1, 0.2, 0.05, 0.1]), 0.3)
        >>> np.round(th1, 4)
        array([3.6671, 0.3548, 1.3249, 3.8299])
        """
        th_n, P_n, e, rows = self._run(self._ec, th, P, aux, phi, z)
        return th_n, P_n, e, self._unpack_aux(rows)

    def _run(self, ec, th, P, aux, phi, z, dead_zone=True):
        """The scalar estimator step (:func:`polyctl.compiled.python_kernel` ``"_estimate"``,
        the source the compiled engines run) for each loop: ``(theta, P, e, aux rows)``."""
        B, n = self.B, K.N_THETA
        th = np.broadcast_to(np.asarray(th, float), (B, n))
        P = np.broadcast_to(np.asarray(P, float), (B, n, n))
        phi = np.broadcast_to(np.asarray(phi, float), (B, n))
        z = np.broadcast_to(np.asarray(z, float), (B,))
        rows = (np.zeros((B, N_AUX)) if aux is None else self.pack_aux(aux, B))
        lo = np.broadcast_to(np.asarray(self.lo, float), (B, n))
        up = np.broadcast_to(np.asarray(self.up, float), (B, n))
        beta = np.broadcast_to(np.asarray(self.beta, float), (B,))
        p_max = np.broadcast_to(np.asarray(self.p_max, float), (B,))
        dz = np.broadcast_to(np.asarray(0.0 if self.dz is None or not dead_zone else self.dz,
                                        float), (B,))
        th_n, P_n, e = np.empty((B, n)), np.empty((B, n, n)), np.empty(B)
        Pphi, Rm = np.empty(n), np.empty((n, n))
        for b in range(B):
            e[b] = _py_estimate(ec[b], th[b], P[b], phi[b], float(z[b]), self.dt, lo[b], up[b],
                                float(beta[b]), float(p_max[b]), self.normalize, float(dz[b]),
                                rows[b], th_n[b], P_n[b], Pphi, Rm)
        if self.single:
            return th_n[0], P_n[0], e[0], rows
        return th_n, P_n, e, rows

    def _unpack_aux(self, rows: np.ndarray) -> tuple:
        """``(count, R, excitation)`` of :meth:`initial_aux`'s form from rows of
        :data:`AUX_NAMES`."""
        L = compiled.ESTIMATOR_STATE
        count = rows[:, L["reset_count"].start].copy()
        x = rows[:, L["excitation"].start].copy()
        R = rows[:, L["R"]].reshape(-1, K.N_THETA, K.N_THETA).copy()
        if self.single:
            return float(count[0]), R[0], float(x[0])
        return count, R, x

    def excitation(self, aux: tuple) -> np.ndarray:
        """The monitor's excitation [1] (smallest eigenvalue of its information matrix); NaN where
        the matrix is not finite (a run gone non-finite, which its result then reports).

        Parameters
        ----------
        aux : tuple
            ``(reset_count, R, excitation)`` of :meth:`step`.

        Returns
        -------
        ndarray
            The smallest eigenvalue of ``R`` [1] (NaN where ``R`` is not finite), one per loop.

        Examples
        --------
        >>> from polyctl.regulator.estimators import SampledEstimator
        >>> st = pc.STRSettings.default(pc.ActuatorParams.paper(), excitation_floor=3e-7)
        >>> est = SampledEstimator(st, 0.01)
        >>> float(est.excitation(est.initial_aux()))
        3e-06
        """
        R = np.asarray(aux[1], float)
        ok = np.all(np.isfinite(R), axis=(-2, -1))
        return np.where(ok, K.smallest_eigenvalue(np.where(ok[..., None, None], R, 0.0)), np.nan)

    # -- the compiled kernels -------------------------------------------------------------------
    def constants(self) -> np.ndarray:
        """``(B, N_EST_CONSTANTS)``: the constants of :data:`EST_CONSTANTS`, one row per loop.

        Returns
        -------
        ndarray, shape (B, 31)
            One row per loop, the columns of :data:`EST_CONSTANTS`.

        Examples
        --------
        >>> from polyctl.regulator.estimators import SampledEstimator
        >>> st = pc.STRSettings.default(pc.ActuatorParams.paper())
        >>> SampledEstimator(st, 0.01).constants().shape
        (1, 31)
        """
        L = compiled.ESTIMATOR_CONSTANTS
        out = np.zeros((self.B, N_EST_CONSTANTS))
        dt = self.dt
        for b, st in enumerate(self.settings):
            row = out[b]
            row[L["code"]] = self.code
            row[L["lam"]] = st.forgetting_factor_at(dt)
            row[L["gain_dt"]] = st.gradient_gain * dt
            row[L["retain"]] = math.exp(-st.leakage * dt)
            row[L["reset_threshold"]] = st.reset_threshold / st.y_scale
            row[L["reset_samples"]] = max(1, math.ceil(st.reset_time / dt - 1e-9))
            row[L["p0"]] = st.p0
            row[L["x_retain"]] = math.exp(-dt / st.excitation_window)
            row[L["x_floor"]] = st.excitation_floor
            row[L["monitor"]] = float(self.monitor)
            row[L["noise_variance"]] = 1.0
            row[L["theta0"]] = st.scaled(st.theta0)
            row[L["Q"]] = (dt * st.process_noise_matrix).reshape(-1)
        return out

    @staticmethod
    def pack_aux(aux: tuple, B: int) -> np.ndarray:
        """``(B, N_AUX)`` rows of :data:`AUX_NAMES` from ``(count, R, excitation)``.

        Parameters
        ----------
        aux : tuple
            ``(count, R, excitation)`` of one loop or of ``B`` loops.
        B : int
            Number of loops [1].

        Returns
        -------
        ndarray, shape (B, 18)
            One row per loop, the columns of :data:`AUX_NAMES`.

        Examples
        --------
        >>> from polyctl.regulator.estimators import SampledEstimator
        >>> st = pc.STRSettings.default(pc.ActuatorParams.paper())
        >>> SampledEstimator.pack_aux(SampledEstimator(st, 0.01).initial_aux(), 1).shape
        (1, 18)
        """
        count, R, lam = aux
        L = compiled.ESTIMATOR_STATE
        out = np.zeros((B, N_AUX))
        out[:, L["reset_count"]] = np.broadcast_to(np.asarray(count, float), (B,))[:, None]
        out[:, L["excitation"]] = np.broadcast_to(np.asarray(lam, float), (B,))[:, None]
        out[:, L["R"]] = np.broadcast_to(np.asarray(R, float), (B, 4, 4)).reshape(B, 16)
        return out


# -- the continuous-time block ---------------------------------------------------------------------

def check_continuous(settings: STRSettings) -> STRSettings:
    """``settings`` if the continuous-time estimator has their method, else a ValueError naming it.

    Refused: ``forgetting="directional"`` (forgetting only along ``phi`` switches with the
    regressor's direction and has no smooth continuous-time form here), covariance resetting
    (``reset_threshold > 0``: a jump of ``P``, an event, not a differential equation; use the
    block's ``reset`` input) and a ``forgetting_factor`` per sample (the continuous block needs the
    rate ``beta`` [1/s]). The sampled engine and :class:`~polyctl.regulator.DigitalSTR` run them.

    Parameters
    ----------
    settings : STRSettings
        The regulator's settings.

    Returns
    -------
    STRSettings
        ``settings`` itself.

    Raises
    ------
    TypeError
        ``settings`` is not an STRSettings.
    ValueError
        A method or option the continuous-time estimator does not have.

    Examples
    --------
    >>> from polyctl.regulator.estimators import check_continuous
    >>> st = pc.STRSettings.default(pc.ActuatorParams.paper())
    >>> check_continuous(st) is st
    True
    >>> check_continuous(st.replace(forgetting="directional"))
    Traceback (most recent call last):
    ...
    ValueError: forgetting='directional' has no continuous-time form in polyctl: ...
    """
    st = _check_settings(settings)
    if st.estimator == "rls" and st.forgetting == "directional":
        raise ValueError("forgetting='directional' has no continuous-time form in polyctl: use "
                         "the sampled engine (engine=None or 'sampled') or DigitalSTR")
    if st.reset_threshold > 0:
        raise ValueError(f"covariance resetting (reset_threshold={st.reset_threshold!r} m) is an "
                         f"event, not part of the continuous-time estimator: use the sampled "
                         f"engine or DigitalSTR, or the block's reset input")
    if st.forgetting_factor is not None:
        raise ValueError(f"forgetting_factor={st.forgetting_factor!r} is per sample; the "
                         f"continuous-time estimator needs the rate beta [1/s] instead")
    return st


def continuous_derivative(settings: STRSettings, theta: np.ndarray, P: np.ndarray,
                          phi: np.ndarray, z, lower: np.ndarray, upper: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(dtheta/dt, dP/dt, e)`` of the settings' method alone (scaled units, any batch shape).

    ``bounded_trace``: :func:`~.kernels.rls_derivative`; ``exponential``:
    ``dP/dt = beta P - P phi phi^T P / m^2`` (capped at ``p_max``); ``kalman``:
    ``dP/dt = Q - P phi phi^T P / m^2``; ``gradient``: ``dtheta/dt = gamma phi e / m^2``, ``dP = 0``.
    Call :func:`check_continuous` first.

    Parameters
    ----------
    settings : STRSettings
        The regulator's settings (method, ``beta``, ``p_max``, ...).
    theta : ndarray, shape (..., 4)
        Estimates (scaled units).
    P : ndarray, shape (..., 4, 4)
        Covariance (scaled units).
    phi : ndarray, shape (..., 4)
        Regressor.
    z : float or ndarray
        Measurement ``s^2/Lambda y`` [1].
    lower, upper : ndarray, shape (4,)
        Projection bounds (scaled units).

    Returns
    -------
    dtheta : ndarray, shape (..., 4)
        ``dtheta/dt`` [scaled units per s].
    dP : ndarray, shape (..., 4, 4)
        ``dP/dt`` [scaled units per s].
    e : ndarray
        Prediction error [1].

    Raises
    ------
    ValueError
        A method without a continuous-time form (:func:`check_continuous`).

    Examples
    --------
    >>> from polyctl.regulator.estimators import continuous_derivative
    >>> st = pc.STRSettings.default(pc.ActuatorParams.paper())
    >>> th, P = st.scaled(st.theta0), st.p0 * np.eye(4)
    >>> dth, dP, e = continuous_derivative(st, th, P, np.array([0.1, 0.2, 0.05, 0.1]), 0.3,
    ...                                    st.scaled(st.lower), st.scaled(st.upper))
    >>> np.round(dth, 3), round(float(e), 4)
    (array([ -87.731, -175.463,  -43.866,  -87.731]), -0.9321)
    """
    st = settings
    key = estimator_key(st)
    if key == ("rls", "bounded_trace"):
        return K.rls_derivative(theta, P, phi, z, st.beta, st.p_max, lower, upper, st.normalize)
    if key == ("rls", "exponential"):
        return K.exponential_derivative(theta, P, phi, z, st.beta, st.p_max, lower, upper,
                                        st.normalize)
    if key == ("kalman", None):
        return K.kalman_derivative(theta, P, phi, z, st.process_noise_matrix, st.p_max, lower,
                                   upper, st.normalize)
    if key == ("gradient", None):
        dth, e = K.gradient_derivative(theta, phi, z, st.gradient_gain, lower, upper,
                                       st.normalize)
        return dth, np.zeros_like(P), e
    check_continuous(st)  # raises for what is left
    raise AssertionError(key)  # pragma: no cover


# -- any linear regression --------------------------------------------------------------------------

#: Most parameters of a :class:`RecursiveEstimator` (its covariance is ``n x n``: 32 MB at 2000).
MAX_PARAMS = 2000

#: Methods of :class:`RecursiveEstimator`.
REGRESSION_METHODS = ESTIMATORS


def _matrix(value, n: int, name: str, unit: str, default: float) -> np.ndarray:
    """``value * I`` (a number), ``diag(value)`` (n numbers) or an n x n symmetric positive
    semi-definite matrix, entries within ``polyctl._validate.MAGNITUDE`` (their products in
    the update stay finite)."""
    if value is None:
        return default * np.eye(n)
    what = f"a number, {n} numbers or an {n} x {n} matrix"
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be {what} [{unit}], got {type(value).__name__} {value!r}")
    try:
        a = real_array(value, name, unit)
    except TypeError as exc:
        raise TypeError(f"{name} must be {what} [{unit}], got {type(value).__name__} "
                        f"{_short(value)}") from exc
    if a.ndim == 0:
        a = float(a) * np.eye(n)
    elif a.shape == (n,):
        a = np.diag(a)
    elif a.shape != (n, n):
        raise ValueError(f"{name} must be {what} [{unit}], got shape {a.shape}")
    mag = np.abs(a[a != 0])
    if np.any(mag > MAGNITUDE) or np.any(mag < 1.0 / MAGNITUDE):
        raise ValueError(f"{name} must have entries 0 or within +-[{1.0 / MAGNITUDE:g}, "
                         f"{MAGNITUDE:g}] [{unit}] (the update multiplies and divides by them), "
                         f"got {_short(a)}")
    if not np.array_equal(a, a.T):
        raise ValueError(f"{name} must be symmetric [{unit}]")
    if np.min(np.linalg.eigvalsh(a)) < -1e-12 * max(np.max(np.abs(a)), 1e-300):
        raise ValueError(f"{name} must be positive semi-definite [{unit}], got eigenvalues "
                         f"{np.linalg.eigvalsh(a)}")
    return a


def _vector(value, n: int, name: str, default: float, unit: str = "units of theta"
            ) -> np.ndarray:
    """A number or ``n`` numbers as an ``(n,)`` float array (infinite entries allowed, NaN
    refused)."""
    if value is None:
        return np.full(n, default)
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a number or {n} numbers [{unit}], got "
                        f"{type(value).__name__} {value!r}")
    a = real_array(value, name, unit, finite=False)
    try:
        a = np.array(np.broadcast_to(a, (n,)))
    except ValueError as exc:
        raise ValueError(f"{name} must be a number or {n} numbers [{unit}], got shape "
                         f"{a.shape}") from exc
    if np.any(np.isnan(a)):
        raise ValueError(f"{name} must not be NaN [{unit}], got {a}")
    return a


class RecursiveEstimator:
    """Online estimation of ``theta`` in the linear regression ``z = phi^T theta + e``.

    Like MATLAB's ``recursiveLS`` object: ``theta, e = est.step(z, phi)`` once per sample, on the
    kernels of :mod:`polyctl.regulator.kernels` that the regulator uses (any number of parameters).

    Parameters
    ----------
    n_params : int
        Number of parameters ``n``, 1 to :data:`MAX_PARAMS`.
    method : {"rls", "kalman", "gradient"}
        Recursive least squares, a Kalman filter for random-walk parameters, or the normalised
        gradient (the recursions of the module docstring, with ``dt = 1`` per sample).
    forgetting : {"exponential", "bounded_trace", "directional"}
        Of ``"rls"``: ``P+ = (P - P phi phi^T P / (lambda + phi^T P phi)) / lambda`` (the
        textbook recursion, to rounding, while ``tr P < p_max``), forgetting that fades as
        ``tr P`` approaches ``p_max`` (:func:`~.kernels.rls_step`, ``beta = 1/lambda - 1``), or
        forgetting along ``phi`` only (:func:`~.kernels.rls_directional_step`).
    forgetting_factor : float
        ``lambda`` per sample, ``0 < lambda <= 1`` [1]; memory about ``1/(1 - lambda)`` samples.
    theta0 : array_like, optional
        Initial estimates ``(n,)`` [units of theta]; default zeros.
    P0 : float, array_like, optional
        Initial covariance: a number (times ``I``), ``n`` variances or an ``n x n`` matrix
        [units of theta^2 per unit of noise variance]; default ``1e4 I`` (MATLAB's default).
        Entries within ``+-1e150`` (``polyctl._validate.MAGNITUDE``: the update multiplies
        them; ``P0=1e300`` would overflow to NaN).
    process_noise : float, array_like, optional
        ``"kalman"``: covariance ``Q`` of the random walk per sample, as ``P0``; default
        ``0.1 I`` (MATLAB's default).
    noise_variance : float
        ``"kalman"``: variance of the measurement noise ``R2`` [units of z^2]; default 1.
    gradient_gain : float
        ``"gradient"``: adaptation gain ``gamma``, ``0 < gamma < 2`` (it is unstable beyond;
        ValueError) [1].
    normalization_bias : float
        ``"gradient"``: ``theta+ = theta + gamma phi e / (bias + phi^T phi)`` [units of phi^2];
        default machine epsilon (MATLAB's default).
    p_max : float, optional
        Bound on ``tr P`` that forgetting and process noise never cross (the guard against
        covariance windup when the regressor vanishes); default ``1000 tr P0``. ``np.inf``: none.
    lower, upper : float or array_like, optional
        Bounds of ``theta`` (projection by clipping); default unbounded.
    normalize : bool
        Weight each sample by ``1 / (1 + phi^T phi)`` (normalised least squares); default False.
    dead_zone : float
        ``|e|`` this small leaves the estimator as it is (smooth,
        :func:`~.kernels.dead_zone_factor`) [units of z]; 0 = off, else within
        ``[1e-150, 1e150]`` (``polyctl._validate.MAGNITUDE``: a smaller one would make
        ``e / dead_zone`` overflow).
    leakage : float
        Fraction per sample by which the estimates return to ``theta0`` (sigma-modification),
        ``0 <= leakage < 1`` [1]; 0 = off.
    reset_threshold : float
        ``|e|`` above this for ``reset_samples`` samples in a row resets ``P`` to ``P0`` [units of
        z]; 0 = off.
    reset_samples : int
        See ``reset_threshold`` [samples].
    excitation_window : float
        Memory of the excitation monitor [samples].
    excitation_floor : float
        Freeze the estimator while :attr:`excitation` is below this (smoothly: half the step at
        the floor) [1]; 0 = off.

    Attributes
    ----------
    enabled : bool
        False: :meth:`step` updates nothing but the excitation monitor and returns the
        prediction error.
    last_error : float
        Prediction error ``z - phi^T theta`` of the last step [units of z].

    Raises
    ------
    TypeError, ValueError
        An invalid parameter (named in the message).

    Examples
    --------
    Two parameters of ``z = 2 x1 - 0.5 x2`` from 50 samples:

    >>> from polyctl.regulator.estimators import RecursiveEstimator
    >>> est = RecursiveEstimator(2, forgetting_factor=0.99)
    >>> for k in range(50):
    ...     phi = np.array([1.0, np.sin(k)])
    ...     theta, e = est.step(2.0 * phi[0] - 0.5 * phi[1], phi)
    >>> np.round(est.theta, 4)
    array([ 2. , -0.5])
    """

    def __init__(self, n_params: int, method: str = "rls", forgetting: str = "exponential",
                 forgetting_factor: float = 0.99, theta0=None, P0=None, *,
                 process_noise=None, noise_variance: float = 1.0, gradient_gain: float = 1.0,
                 normalization_bias: float = float(np.finfo(float).eps), p_max=None,
                 lower=None, upper=None, normalize: bool = False, dead_zone: float = 0.0,
                 leakage: float = 0.0, reset_threshold: float = 0.0, reset_samples: int = 10,
                 excitation_window: float = 100.0, excitation_floor: float = 0.0):
        self.n_params = n = check_int(n_params, "n_params", 1, MAX_PARAMS)
        self.method = check_choice(method, "method", REGRESSION_METHODS)
        self.forgetting = check_choice(forgetting, "forgetting", FORGETTING)
        lam = check_float(forgetting_factor, "forgetting_factor", "1 per sample", positive=True)
        if lam > 1.0:
            raise ValueError(f"forgetting_factor must be in (0, 1] [1 per sample], got "
                             f"{forgetting_factor!r}")
        self.forgetting_factor = lam
        th0 = _vector(theta0, n, "theta0", 0.0)
        if not np.all(np.isfinite(th0)):
            raise ValueError(f"theta0 must be finite, got {th0}")
        self.theta0 = th0
        self.P0 = _matrix(P0, n, "P0", "theta^2", 1e4)
        if np.min(np.linalg.eigvalsh(self.P0)) <= 0:
            raise ValueError("P0 must be positive definite")
        self.Q = _matrix(process_noise, n, "process_noise", "theta^2 per sample", 0.1)
        self.noise_variance = check_float(noise_variance, "noise_variance", "z^2", positive=True,
                                          span=True)
        self.gradient_gain = check_float(gradient_gain, "gradient_gain", "1", positive=True)
        if self.gradient_gain >= 2.0:
            raise ValueError(f"gradient_gain must be < 2 [1] (the normalised gradient is unstable "
                             f"from 2 on: its error grows each step), got {gradient_gain!r}")
        self.normalization_bias = check_float(normalization_bias, "normalization_bias", "phi^2",
                                              positive=True, span=True)
        if p_max is None:
            p_max = 1000.0 * float(np.trace(self.P0))
        elif not (isinstance(p_max, numbers.Real) and not isinstance(p_max, bool)
                  and p_max == np.inf):
            p_max = check_float(p_max, "p_max", "theta^2", positive=True)
        self.p_max = float(p_max)
        if self.p_max < np.trace(self.P0):
            raise ValueError(f"p_max={self.p_max!r} must be >= tr P0 = {np.trace(self.P0)!r}")
        self.lower = _vector(lower, n, "lower", -np.inf)
        self.upper = _vector(upper, n, "upper", np.inf)
        if np.any(self.upper <= self.lower):
            raise ValueError(f"upper must exceed lower, got lower={self.lower}, upper={self.upper}")
        if np.any(th0 < self.lower) or np.any(th0 > self.upper):
            raise ValueError(f"theta0 {th0} must lie within [lower, upper]")
        self.normalize = check_bool(normalize, "normalize")
        # a dead zone below 1/MAGNITUDE would make e / dead_zone overflow for any error
        self.dead_zone = check_float(dead_zone, "dead_zone", "units of z", nonnegative=True,
                                     span=True)
        self.leakage = check_float(leakage, "leakage", "1 per sample", nonnegative=True)
        if self.leakage >= 1.0:
            raise ValueError(f"leakage must be < 1 [1 per sample], got {leakage!r}")
        self.reset_threshold = check_float(reset_threshold, "reset_threshold", "units of z",
                                           nonnegative=True)
        self.reset_samples = check_int(reset_samples, "reset_samples", 1)
        self.excitation_window = check_float(excitation_window, "excitation_window", "samples",
                                             positive=True)
        self.excitation_floor = check_float(excitation_floor, "excitation_floor", "1",
                                            nonnegative=True, span=True)
        if self.excitation_floor >= 1.0:
            raise ValueError(f"excitation_floor must be < 1 [1], got {excitation_floor!r}")
        self._x_retain = math.exp(-1.0 / self.excitation_window)
        self._beta = 1.0 / lam - 1.0  # "bounded_trace": 1 + beta = 1/lambda below the bound
        self._enabled = True
        self.reset()

    # -- state --------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to ``theta0``, ``P0``, a zero reset counter and the excitation monitor's start
        (``EXCITATION_START excitation_floor I``, :data:`EXCITATION_START`)."""
        self._theta = self.theta0.copy()
        self._P = self.P0.copy()
        self._count = 0.0
        self._R = EXCITATION_START * self.excitation_floor * np.eye(self.n_params)
        self.last_error = 0.0
        self.n_resets = 0

    @property
    def theta(self) -> np.ndarray:
        """Current estimates ``(n,)`` (a copy)."""
        return self._theta.copy()

    @property
    def P(self) -> np.ndarray:
        """Current covariance ``(n, n)`` (a copy)."""
        return self._P.copy()

    @property
    def enabled(self) -> bool:
        """Whether :meth:`step` adapts (MATLAB's ``EnableAdaptation``)."""
        return self._enabled

    @enabled.setter
    def enabled(self, value) -> None:
        self._enabled = check_bool(value, "enabled")

    @property
    def excitation(self) -> float:
        """Smallest eigenvalue of the exponentially weighted mean of ``phi phi^T / (1 + phi^T
        phi)`` over the last ``excitation_window`` samples [1]: 0 while some direction of
        ``theta`` gets no information."""
        return float(K.smallest_eigenvalue(self._R))

    # -- one sample ---------------------------------------------------------------------------
    def step(self, z: float, phi: ArrayLike) -> tuple[np.ndarray, float]:
        """One sample: measurement ``z`` and regressor ``phi`` ``(n,)`` in, ``(theta, e)`` out.

        ``e = z - phi^T theta`` is the prediction error with the estimates before the update;
        ``theta`` (a copy) the estimates after it.

        Parameters
        ----------
        z : float
            Measurement [units of z].
        phi : array_like, shape (n,)
            Regressor [units of z per unit of theta].

        Returns
        -------
        theta : ndarray, shape (n,)
            Estimates after the update (a copy).
        e : float
            Prediction error before it [units of z].

        Raises
        ------
        TypeError
            ``z`` is not a real number.
        ValueError
            ``z`` or ``phi`` not finite, ``phi`` of the wrong length, or an update that would
        overflow (``z``, ``phi`` too large for ``P``: the state is left as it was).

        Examples
        --------
        >>> from polyctl.regulator.estimators import RecursiveEstimator
        >>> est = RecursiveEstimator(1, forgetting_factor=1.0, P0=1.0)
        >>> theta, e = est.step(2.0, [1.0])
        >>> theta, e
        (array([1.]), 2.0)
        """
        zf = z if type(z) is float else real_sample(z, "z", "units of z")
        if not math.isfinite(zf):
            raise ValueError(f"z must be finite [units of z], got {z!r}")
        if type(phi) is np.ndarray and phi.dtype == np.float64:  # the fast path
            ph = phi.reshape(-1)
        else:
            ph = real_array(phi, "phi", "units of z per unit of theta", finite=False).reshape(-1)
        if ph.shape != (self.n_params,):
            raise ValueError(f"phi must have {self.n_params} entries, got shape "
                             f"{np.shape(phi)}")
        if not math.isfinite(float(ph.sum())):  # one reduction: NaN, inf (or a sum past 1e308)
            raise ValueError(f"phi must be finite, got {ph}")
        th, P = self._theta, self._P
        if not self._enabled:
            e = zf - float(ph @ th)
            if not math.isfinite(e):
                raise ValueError(f"the prediction error with z={zf!r}, phi={ph.tolist()!r} is not "
                                 f"finite (overflow); the estimator is unchanged")
            self._R = K.excitation_update(self._R, ph, self._x_retain)
            self.last_error = e
            return th.copy(), e
        # overflow (z, phi huge against theta and P) is judged below, not warned about midway
        with np.errstate(over="ignore", invalid="ignore"):
            R_new = K.excitation_update(self._R, ph, self._x_retain)
            R_old, self._R = self._R, R_new  # the excitation factor reads the new monitor
            lo, up = self.lower, self.upper
            if self.method == "rls":
                if self.forgetting == "exponential":
                    th_n, P_n, e = K.rls_exponential_step(th, P, ph, zf, 1.0, self.forgetting_factor,
                                                          self.p_max, lo, up, self.normalize)
                elif self.forgetting == "directional":
                    th_n, P_n, e = K.rls_directional_step(th, P, ph, zf, 1.0, self.forgetting_factor,
                                                          self.p_max, lo, up, self.normalize)
                else:
                    th_n, P_n, e = K.rls_step(th, P, ph, zf, 1.0, self._beta, self.p_max, lo, up,
                                              self.normalize)
            elif self.method == "kalman":
                th_n, P_n, e = K.kalman_step(th, P, ph, zf, 1.0, self.Q, self.p_max, lo, up,
                                             self.normalize, self.noise_variance)
            else:
                th_n, P_n, e = K.gradient_step(th, P, ph, zf, 1.0, self.gradient_gain, lo, up, True,
                                               self.normalization_bias)
            e = float(e)
            f = 1.0
            if self.dead_zone > 0:
                f = float(K.dead_zone_factor(e, self.dead_zone))
            if self.excitation_floor > 0:
                f *= float(K.excitation_factor(self.excitation, self.excitation_floor))
            if f != 1.0:
                th_n, P_n = K.blend(th, P, th_n, P_n, f)
            if self.leakage > 0:
                th_n = K.leak(th_n, self.theta0, 1.0 - self.leakage)
            if self.reset_threshold > 0:
                self._count = float(K.reset_count(self._count, e, self.reset_threshold))
                if self._count >= self.reset_samples:
                    P_n = self.P0.copy()
                    self._count = 0.0
                    self.n_resets += 1
            # one reduction each: a NaN or inf entry makes the sum non-finite (so would entries
            # near the float's limit, where the update has long lost its meaning)
            finite = math.isfinite(e) and math.isfinite(float(th_n.sum()) + float(P_n.sum()))
        if not finite:
            # z and phi so large that the update overflows: refused, the state as it was
            self._R = R_old
            raise ValueError(f"the update with z={zf!r}, phi={ph.tolist()!r} is not finite "
                             f"(overflow: z or phi too large for P); the estimator is unchanged")
        self._theta, self._P = th_n, P_n
        self.last_error = e
        return th_n.copy(), e

    def __repr__(self):
        extra = f", forgetting={self.forgetting!r}" if self.method == "rls" else ""
        return (f"RecursiveEstimator({self.n_params}, method={self.method!r}{extra}, "
                f"forgetting_factor={self.forgetting_factor!r}, theta={self._theta.tolist()!r})")

"""Fit of the extra dynamics of a bench: a bender mode, a sensor pole and a delay, from ``y/V``.

A measured frequency response from the voltage to the measured displacement is, on a bench, the
actuator's (the exact model, :func:`polyctl.displacement_response`) times what the bench adds:

    G(s) = y/V(s; p) * M(s) * S(s) * exp(-s tau),
    M(s) = w^2 / (s^2 + 2 zeta w s + w^2),  w = 2 pi f_mode   (:func:`polyctl.sim.studies.bender_mode`)
    S(s) = 1 / (tau_sensor s + 1)                              (:func:`polyctl.sim.studies.sensor_lag`)

:func:`fit_extra_dynamics` fits the actuator fields of ``fit`` and ``f_mode`` [Hz], ``zeta`` [1],
``tau_sensor`` [s] and ``delay`` [s] (each of the three elements can be left out) by least squares
on ``log(G / data)`` (log-magnitude [neper] and phase [rad]) in the log-parameters, from several
starting points (a mode's frequency and damping from the peak of the data over the actuator,
sensor poles and delays spread over the band). The result gives the python-control systems for
:class:`polyctl.Scenario` (``mechanics=``, ``sensor=``, ``delay=``,
:meth:`DynamicsFit.scenario_kwargs`).

Identifiability is that of :mod:`polyctl.identify`: exact invariances from the rank of the
Jacobian (from the displacement alone ``(Cm, R, C) -> (k Cm, k R, C/k)``, so the default
``fit`` holds ``R``), near ones from the standard errors: a parameter whose relative standard error
exceeds ``max_rel_stderr`` makes the fit fail, naming it. A mode above the measured band, for
instance, adds only a phase lag ``2 zeta f/f_mode`` that a delay gives as well.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import control as ct
import numpy as np
import scipy.optimize as so
from numpy.typing import ArrayLike

from .._validate import check_bool, check_float, check_omega
from ..model.exact import displacement_response
from ..model.params import FIELDS, ActuatorParams
from ..sim.studies import bender_mode, sensor_lag
from .checks import (
    check_complex_data,
    check_count,
    check_frd,
    check_frequency_units,
    check_options,
    check_weight,
)
from .identifiability import identifiability, remedy
from .impedance import MAX_REL_STDERR, poorly_determined
from .lsq import goodness_of_fit, jacobian
from .result import Identifiability

__all__ = ["EXTRA_UNITS", "DynamicsFit", "fit_extra_dynamics", "extra_response"]

#: Unit of each parameter of the bench's dynamics.
EXTRA_UNITS = {"f_mode": "Hz", "zeta": "1", "tau_sensor": "s", "delay": "s"}

# Log-factors are clipped here during the search (as in lsq).
_LOG_CLIP = 40.0
_TOL = 1e-12
# Largest damping ratio of a start from the peak [1]: above it the mode has no peak to read.
_MAX_ZETA0 = 0.7
# A peak of |data / actuator| at least this factor above its low-frequency level reads as a mode.
_PEAK_RATIO = 1.3


def extra_response(omega: ArrayLike, f_mode: float | None = None, zeta: float | None = None,
                   tau_sensor: float | None = None, delay: float = 0.0) -> np.ndarray:
    """``M(j omega) S(j omega) exp(-j omega delay)``: what the bench adds to the actuator [1].

    Parameters
    ----------
    omega : array_like
        Frequencies [rad/s].
    f_mode : float, optional
        Natural frequency of the mode [Hz]; None for no mode.
    zeta : float, optional
        Its damping ratio [1] (needed with ``f_mode``).
    tau_sensor : float, optional
        Time constant of the sensor [s]; None for none.
    delay : float
        Transport delay [s], >= 0.

    Returns
    -------
    numpy.ndarray
        The complex factor on ``omega`` [1].

    Examples
    --------
    >>> H = extra_response([2 * np.pi * 5.0], f_mode=5.0, zeta=0.05)
    >>> round(abs(complex(H[0])), 6)                     # 1/(2 zeta) at resonance
    10.0
    """
    w = np.asarray(omega, dtype=float)
    s = 1j * w
    out = np.exp(-s * float(delay))
    if f_mode is not None:
        wn = 2.0 * math.pi * float(f_mode)
        out = out * wn * wn / (s * s + 2.0 * float(zeta) * wn * s + wn * wn)
    if tau_sensor is not None:
        out = out / (float(tau_sensor) * s + 1.0)
    return out


@dataclass(frozen=True, eq=False)
class DynamicsFit:
    """Outcome of :func:`fit_extra_dynamics`.

    Attributes
    ----------
    params : ActuatorParams
        Fitted actuator parameters (the fields not fitted are those of ``initial``).
    values : dict of str -> float
        Fitted bench parameters: ``f_mode`` [Hz], ``zeta`` [1], ``tau_sensor`` [s], ``delay``
        [s], those fitted only.
    free : tuple of str
        Every fitted name, actuator fields first (the columns of :attr:`covariance`).
    stderr : dict of str -> float
        Standard error of each free name [its unit]; ``inf`` for one the data do not determine.
    rel_stderr : dict of str -> float
        Relative standard errors [1].
    covariance : ndarray
        Covariance of the log-parameters [1].
    identifiable : Identifiability
        What the data determine (exact invariances).
    poorly_determined : tuple of str
        Free names with a relative standard error above ``max_rel_stderr``.
    success : bool
        Converged and passed every check.
    message : str
    problems : tuple of str
        One sentence per failed check.
    goodness : dict
        As :attr:`FitResult.goodness`.
    residuals : ndarray
        Weighted residuals at the solution: ``Re`` then ``Im`` of ``log(model / data)``.
    data : dict
        ``omega`` [rad/s], ``response`` [m/V], ``weights``.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> w = 2 * np.pi * np.logspace(-2, 2, 121)
    >>> G = pc.displacement_response(p, 1j * w) * extra_response(w, 3.0, 0.08, 0.02, 0.01)
    >>> fit = pc.identify.fit_extra_dynamics(w, G, initial=p.scaled(D=1.2))
    >>> {k: round(v, 6) for k, v in fit.values.items()}
    {'f_mode': 3.0, 'zeta': 0.08, 'tau_sensor': 0.02, 'delay': 0.01}
    >>> sorted(fit.scenario_kwargs())
    ['delay', 'mechanics', 'sensor']
    """

    params: ActuatorParams
    values: dict
    free: tuple
    stderr: dict
    rel_stderr: dict
    covariance: np.ndarray = field(repr=False)
    identifiable: Identifiability = field(repr=False)
    poorly_determined: tuple
    success: bool
    message: str
    problems: tuple = ()
    goodness: dict = field(default_factory=dict, repr=False)
    residuals: np.ndarray = field(default=None, repr=False)
    data: dict = field(default_factory=dict, repr=False)

    @property
    def mechanics(self) -> ct.TransferFunction | None:
        """The fitted mode, :func:`~polyctl.sim.studies.bender_mode` (None if not fitted)."""
        if "f_mode" not in self.values:
            return None
        return bender_mode(self.values["f_mode"], self.values["zeta"])

    @property
    def sensor(self) -> ct.TransferFunction | None:
        """The fitted sensor, :func:`~polyctl.sim.studies.sensor_lag` (None if not fitted)."""
        if "tau_sensor" not in self.values:
            return None
        return sensor_lag(self.values["tau_sensor"])

    @property
    def delay(self) -> float:
        """The fitted transport delay [s] (0 if not fitted)."""
        return float(self.values.get("delay", 0.0))

    def scenario_kwargs(self) -> dict:
        """``{"mechanics": ..., "sensor": ..., "delay": ...}`` for :class:`polyctl.Scenario`.

        Returns
        -------
        dict
            The fitted elements (None or 0.0 where not fitted). A sampled engine needs the
            delay as a whole number of samples: round it to your ``dt``.

        Examples
        --------
        >>> p = pc.ActuatorParams.paper()
        >>> w = 2 * np.pi * np.logspace(-2, 2, 81)
        >>> G = pc.displacement_response(p, 1j * w) * extra_response(w, tau_sensor=0.05)
        >>> fit = pc.identify.fit_extra_dynamics(w, G, initial=p, mode=False, delay=False)
        >>> kw = fit.scenario_kwargs()
        >>> kw["mechanics"], kw["delay"], kw["sensor"].den[0][0].round(6).tolist()
        (None, 0.0, [0.05, 1.0])
        """
        return {"mechanics": self.mechanics, "sensor": self.sensor, "delay": self.delay}

    def response(self, omega: ArrayLike) -> np.ndarray:
        """The fitted model ``y/V`` [m/V] (actuator and bench) at ``omega`` [rad/s].

        Parameters
        ----------
        omega : array_like
            Frequencies [rad/s].

        Returns
        -------
        numpy.ndarray
            Complex response [m/V].

        Examples
        --------
        >>> p = pc.ActuatorParams.paper()
        >>> w = 2 * np.pi * np.logspace(-2, 2, 81)
        >>> G = pc.displacement_response(p, 1j * w) * extra_response(w, tau_sensor=0.05)
        >>> fit = pc.identify.fit_extra_dynamics(w, G, initial=p, mode=False, delay=False)
        >>> bool(np.allclose(fit.response(w), G, rtol=1e-6))
        True
        """
        w = np.asarray(omega, dtype=float)
        v = self.values
        return displacement_response(self.params, 1j * w) * extra_response(
            w, v.get("f_mode"), v.get("zeta"), v.get("tau_sensor"), v.get("delay", 0.0))


def _hint(direction: dict) -> str:
    actuator = {k: e for k, e in direction.items() if k in FIELDS}
    if actuator and len(actuator) == len(direction):
        return remedy(actuator, True, False)
    return ("Leave an element out (mode=False, sensor=False or delay=False), hold an actuator "
            "field, or measure over a band that contains each element's frequency.")


def _starts(w: np.ndarray, ratio: np.ndarray, mode: bool, sensor: bool, delay: bool,
            given: dict) -> list[dict]:
    """Starting values of the bench parameters: the peak of ``ratio`` for the mode, a spread of
    sensor poles and delays over the band for the others (or the values given)."""
    wmax = float(w[-1])
    mode_starts = [{}]
    if mode:
        if given.get("f_mode") is not None:
            mode_starts = [{"f_mode": given["f_mode"], "zeta": given.get("zeta") or 0.05}]
        else:
            mag = np.abs(ratio)
            base = float(np.median(mag[: max(3, w.size // 10)]))
            i = int(np.argmax(mag))
            if mag[i] > _PEAK_RATIO * base:
                zeta0 = min(_MAX_ZETA0, max(0.005, 0.5 * base / float(mag[i])))
                mode_starts = [{"f_mode": float(w[i]) / (2 * math.pi), "zeta": zeta0}]
            else:  # no peak: a mode near the top of the band or beyond
                mode_starts = [{"f_mode": wmax / (2 * math.pi) * k, "zeta": 0.3} for k in (0.5, 2.0)]
            if given.get("zeta") is not None:
                for m in mode_starts:
                    m["zeta"] = given["zeta"]
    sensor_starts = [{}]
    if sensor:
        sensor_starts = ([{"tau_sensor": given["tau_sensor"]}] if given.get("tau_sensor") is not None
                         else [{"tau_sensor": k / wmax} for k in (0.3, 3.0, 30.0)])
    delay_starts = [{}]
    if delay:
        if given.get("delay") is not None:
            delay_starts = [{"delay": given["delay"]}]
        else:
            # the slope of the unwrapped phase over the top fifth of the band, where the mode and
            # the sensor add a nearly constant phase and the delay a phase linear in omega
            top = slice(int(0.8 * w.size), None)
            phase = np.unwrap(np.angle(ratio))
            slope = float(np.polyfit(w[top], phase[top], 1)[0]) if w[top].size >= 2 else 0.0
            tau0 = -slope if -slope > 0.1 / wmax else 0.3 / wmax
            delay_starts = [{"delay": tau0 * k} for k in (1.0, 0.5)]
    return [{**m, **s, **d} for m in mode_starts for s in sensor_starts for d in delay_starts]


def fit_extra_dynamics(omega: ArrayLike | ct.FrequencyResponseData,
                       response: ArrayLike | None = None, *, initial: ActuatorParams | None = None,
                       fit: str | Sequence[str] | None = ("D", "C", "Cm"), mode: bool = True,
                       sensor: bool = True, delay: bool = True, f_mode: float | None = None,
                       zeta: float | None = None, tau_sensor: float | None = None,
                       delay_s: float | None = None,
                       weights: float | ArrayLike | None = None, absolute_sigma: bool = False,
                       singular: str = "raise", rank_rtol: float = 1e-7,
                       max_rel_stderr: float = MAX_REL_STDERR, max_nfev: int | None = None,
                       bad_fit: str = "flag", check_units: bool = True) -> DynamicsFit:
    """Fit a bender mode, a sensor pole and a delay on top of the actuator to a measured ``y/V``.

    The model is that of :mod:`polyctl.identify.dynamics`; the residuals are ``Re`` and ``Im`` of
    ``log(model / data)`` times the weights, minimised by Levenberg-Marquardt in the
    log-parameters from several starting points (the best is kept), then checked as the other
    fits are (:func:`polyctl.identify.lsq.goodness_of_fit`), and for parameters the data
    determine only poorly.

    Parameters
    ----------
    omega : array_like of shape (n,) or control.FrequencyResponseData
        Frequencies [rad/s], increasing, or the measured response as a SISO
        :class:`control.FrequencyResponseData` (then ``response`` is not given).
    response : array_like of complex, shape (n,), optional
        Measured voltage-to-measured-displacement response ``y/V`` [m/V].
    initial : ActuatorParams, optional
        Starting point of the actuator and values of its held fields. Default
        :meth:`ActuatorParams.paper`.
    fit : sequence of str or None
        Actuator fields to fit (default ``("D", "C", "Cm")``: from the displacement alone
        ``R`` is held, see :mod:`polyctl.identify`); None or ``()`` holds the actuator at
        ``initial``.
    mode : bool
        Fit a mechanical mode (``f_mode`` [Hz], ``zeta``). Default True.
    sensor : bool
        Fit a first-order sensor (``tau_sensor`` [s]). Default True.
    delay : bool
        Fit a transport delay (``delay`` [s]). Default True.
    f_mode : float, optional
        Starting natural frequency [Hz], > 0; default from the peak of the data over the actuator.
    zeta : float, optional
        Starting damping ratio [1], > 0; default from the height of that peak.
    tau_sensor : float, optional
        Starting sensor time constant [s], > 0; default several over the band.
    delay_s : float, optional
        Starting delay [s], > 0; default several over the band.
    weights : float or array_like of shape (n,), optional
        Inverse standard deviation of the noise of ``log(data)`` [1/neper]; default 1.
    absolute_sigma : bool
        The weights are exact inverse standard deviations.
    singular : {"raise", "fix"}
        An exact invariance at the start: raise a ``ValueError`` naming it, or report it (the
        optimiser then moves only in the determined directions).
    rank_rtol : float
        Relative singular value [1] below which a direction counts as undetermined.
    max_rel_stderr : float
        Largest relative standard error [1] of a free parameter for the fit to pass (10%).
    max_nfev : int, optional
        Limit on residual evaluations of each start.
    bad_fit : {"flag", "raise"}
        A fit that fails a check: returned with ``success=False``, or a ``ValueError``.
    check_units : bool
        Refuse data 100 times from the actuator's response at ``initial`` (mm/V for m/V).

    Returns
    -------
    DynamicsFit
        ``.params``, ``.values``, ``.stderr``, ``.scenario_kwargs()`` (``mechanics``,
        ``sensor``, ``delay`` for :class:`polyctl.Scenario`), ``.success``, ``.problems``.

    Raises
    ------
    TypeError
        Bad types of the data or options.
    ValueError
        Bad frequencies or data, nothing to fit, too few points, an exact invariance with
        ``singular="raise"``, or a failed check with ``bad_fit="raise"``.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> w = 2 * np.pi * np.logspace(-2, 2, 121)
    >>> G = pc.displacement_response(p, 1j * w) * extra_response(w, 5.0, 0.05, 0.03, 0.03)
    >>> fit = pc.identify.fit_extra_dynamics(w, G, initial=p)
    >>> fit.success, round(fit.values["f_mode"], 6), round(fit.delay, 6)
    (True, 5.0, 0.03)
    >>> sc = pc.Scenario(params=fit.params, t_end=2.0, **fit.scenario_kwargs())
    """
    initial, free, rank_rtol, max_nfev, absolute_sigma = check_options(
        initial, ("D",) if not fit else fit, singular, rank_rtol, absolute_sigma, max_nfev,
        bad_fit)
    actuator = () if not fit else free
    mode, sensor, delay = (check_bool(mode, "mode"), check_bool(sensor, "sensor"),
                           check_bool(delay, "delay"))
    limit = check_float(max_rel_stderr, "max_rel_stderr", "1", positive=True)
    given = {}
    for name, v, unit in (("f_mode", f_mode, "Hz"), ("zeta", zeta, "1"),
                          ("tau_sensor", tau_sensor, "s"), ("delay", delay_s, "s")):
        if v is not None:
            given[name] = check_float(v, "delay_s" if name == "delay" else name, unit,
                                      positive=True)
    if isinstance(omega, ct.FrequencyResponseData):
        if response is not None:
            raise TypeError("omega is a FrequencyResponseData (the measured y/V) and response is "
                            "given too; pass one of them")
        w, data = check_frd(omega, "omega", "m/V")
    else:
        if response is None:
            raise TypeError("fit_extra_dynamics needs the measured response y/V [m/V]: "
                            "response= with omega [rad/s], or a control.FrequencyResponseData")
        w = check_omega(omega, "omega")
        data = check_complex_data(response, "response", "m/V", w.shape)
    extra = tuple(k for k, on in (("f_mode", mode), ("zeta", mode), ("tau_sensor", sensor),
                                  ("delay", delay)) if on)
    names = actuator + extra
    if not names:
        raise ValueError("nothing to fit: fit=() and mode, sensor and delay all False")
    wts = check_weight(1.0 if weights is None else weights, "weights", "1/neper", w.shape)
    n_weighted = 2 * int(np.count_nonzero(wts))
    check_count(n_weighted, len(names), f"{w.size} frequencies")
    s = 1j * w
    g0 = displacement_response(initial, s)
    if check_bool(check_units, "check_units"):
        check_frequency_units("displacement", data, g0)

    def unpack(u, base):
        u = np.clip(u, -_LOG_CLIP, _LOG_CLIP)
        vals = {k: base[k] * math.exp(float(ui)) for k, ui in zip(names, u, strict=True)}
        p = initial.replace(**{k: vals[k] for k in actuator}) if actuator else initial
        return p, {k: vals[k] for k in extra}

    def make_fun(base):
        def fun(u):
            p, v = unpack(u, base)
            model = displacement_response(p, s) * extra_response(
                w, v.get("f_mode"), v.get("zeta"), v.get("tau_sensor"), v.get("delay", 0.0))
            e = np.log(model / data)
            # the phase residual is taken on the principal branch: a delay far off wraps it
            r = np.concatenate([wts * e.real, wts * e.imag])
            return np.where(np.isfinite(r), r, 1e100)
        return fun

    best = None
    starts = _starts(w, data / g0, mode, sensor, delay, given)
    for start in starts:
        base = {**{k: getattr(initial, k) for k in actuator}, **start}
        fun = make_fun(base)
        u0 = np.zeros(len(names))
        if best is None:  # identifiability at the first start, before any fitting
            J0 = jacobian(fun, u0)
            ident0 = identifiability(names, J0, np.zeros((len(names),) * 2), base, rank_rtol,
                                     _hint)
            if ident0.rank < len(names) and singular == "raise":
                raise ValueError(f"the data cannot determine all of {names}: {ident0.note}")
        if actuator and extra:  # the bench's elements first, the actuator held
            n_a = len(actuator)

            def sub(c, fun=fun, n_a=n_a):
                return fun(np.concatenate([np.zeros(n_a), c]))

            pre = so.least_squares(sub, np.zeros(len(extra)),
                                   jac=lambda c, sub=sub: jacobian(sub, c), method="lm",
                                   xtol=1e-8, ftol=1e-8, gtol=1e-8, max_nfev=max_nfev)
            u0 = np.concatenate([np.zeros(n_a), pre.x])
        sol = so.least_squares(fun, u0, jac=lambda u, fun=fun: jacobian(fun, u), method="lm",
                               xtol=_TOL, ftol=_TOL, gtol=_TOL, max_nfev=max_nfev)
        cost = float(sol.fun @ sol.fun)
        if best is None or cost < best[0]:
            best = (cost, sol, base, fun)
    _, sol, base, fun = best
    p, values = unpack(sol.x, base)
    res = fun(sol.x)
    J = jacobian(fun, sol.x)
    _, sv, Vt = np.linalg.svd(J, full_matrices=False)
    rank = int(np.sum(sv > rank_rtol * sv[0])) if sv.size and sv[0] > 0 else 0
    dof = max(n_weighted - rank, 1)
    s2 = 1.0 if absolute_sigma else float(res @ res) / dof
    Vr = Vt[:rank].T
    cov = s2 * (Vr / sv[:rank] ** 2) @ Vr.T
    all_values = {**{k: getattr(p, k) for k in actuator}, **values}
    ident = identifiability(names, J, cov, all_values, rank_rtol, _hint)
    rel = {k: (math.inf if k in ident.undetermined else math.sqrt(cov[i, i]))
           for i, k in enumerate(names)}
    stderr = {k: all_values[k] * rel[k] for k in names}

    problems = []
    at_clip = [k for k, ui in zip(names, sol.x, strict=True) if abs(float(ui)) >= _LOG_CLIP * (1 - 1e-9)]
    if at_clip:
        problems.append(f"{', '.join(at_clip)} ran to the search's limit: no finite value fits "
                        f"(an element the data do not contain? leave it out)")
    if ident.rank < ident0.rank:
        text = (f"at the solution the data no longer determine all of {names} (Jacobian rank "
                f"{ident.rank}, {ident0.rank} at the start): {ident.note}")
        if singular == "raise":
            raise ValueError(text)
        problems.append(text)
    lg = np.log(data)
    null = np.concatenate([wts * (part - float(np.sum(wts**2 * part) / np.sum(wts**2)))
                           for part in (lg.real, lg.imag)])
    segments = (slice(0, w.size), slice(w.size, 2 * w.size))
    goodness, bad = goodness_of_fit(res, null, segments, float(np.sqrt(2 * np.sum(wts**2))),
                                    n_weighted - rank, absolute_sigma)
    problems += bad
    poor, products = poorly_determined(names, rel, cov, all_values, ident.null_directions, limit)
    if poor:
        text = (f"the data do not determine {', '.join(poor)} (relative standard errors "
                + ", ".join(f"{k} {rel[k]:.3g}" for k in poor) + f", above max_rel_stderr={limit:g})")
        if products:
            text += "; they fix only " + ", ".join(f"{c.name} = {c.value:.4g}" for c in products)
        text += (": leave the element out, hold an actuator field, or measure over a band that "
                 "contains each element's frequency")
        problems.append(text)
    if problems and bad_fit == "raise":
        raise ValueError("the extra-dynamics fit failed its checks: " + "; ".join(problems))
    message = str(sol.message) + (f"; NOT a good fit: {'; '.join(problems)}" if problems else "")
    return DynamicsFit(params=p, values=values, free=names, stderr=stderr, rel_stderr=rel,
                       covariance=cov, identifiable=ident, poorly_determined=poor,
                       success=bool(sol.success) and not problems, message=message,
                       problems=tuple(problems), goodness=goodness, residuals=res,
                       data={"omega": w, "response": data, "weights": wts})

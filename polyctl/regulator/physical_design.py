"""Robust design of the physical-model law from what is known of the lab set-up.

The physical law (:mod:`polyctl.regulator.physical`) cancels the actuator's diffusion exactly
when the plant is its model; its feedback then decays the tracking error at the rate ``lam``
[1/s]. Seen from the measured displacement, the law's frozen feedback is

    ``K(s) = LP(s) (alpha lam - beta / (1 + g(s)))``,   ``V = ... - K(s) y``,

(``LP`` the low-pass of the tracking error, ``alpha = R/Cm``, ``beta = 1/(Cm C)``, ``g`` the
diffusion ratio), so the loop broken at the measurement is ``L(s) = K(s) P(s) M(s) S(s)
exp(-s (d + dt/2))``: the actuator ``P``, the bender's mechanics ``M``, the sensor ``S``, the
transport delay ``d`` and the zero-order hold's half sample. With Table 1 and ``lam = 20 /s`` the
loop crosses over near 9 rad/s (1.4 Hz), which is why a lightly damped bender mode at 1-3 Hz, or
0.2 s of delay, destabilises the law: the frozen loop's Nyquist curve then encircles -1.

:func:`design_physical` picks the largest ``lam`` (at most ``lam_max``, 20 /s by default: the
paper's case unchanged) and, under measurement noise, the low-pass cutoff, for which the frozen
loop at the nominal parameters is stable with a sensitivity peak ``max |1/(1 + L)|`` of at most
``sensitivity_max`` (2 by default: the disk margin 0.5, at least 6 dB of gain margin and 29
degrees of phase margin, the usual robustness target; Skogestad & Postlethwaite, *Multivariable
Feedback Control*, 2nd ed., Wiley 2005, sec. 2.4.3) and a noise-to-voltage gain below
``noise_voltage_max``. Stability is decided by the winding number of ``1 + L`` on the imaginary
axis up to the Nyquist frequency (``P``, ``K``, ``M``, ``S`` are stable, so a stable closed
loop is no encirclement). The adaptation still moves ``alpha``, ``beta``, ``tau``; the design
holds for the frozen loop at the nominal point (the bounds of the estimates limit how far they
go).

What this cannot do: a mode, lag or delay the designer does not declare is not designed for;
the :class:`~polyctl.regulator.Supervisor` of the digital engine then detects the failure and
falls back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np

from .._validate import check_float, check_positive_or_inf
from ..model.exact import diffusion_ratio, displacement_response
from ..model.params import ActuatorParams, check_params
from .physical import PhysicalSettings

__all__ = ["PhysicalDesign", "design_physical", "frozen_physical_loop", "SENSITIVITY_MAX"]

#: Default bound of the sensitivity peak ``max |1/(1 + L(jw))|`` [1] (disk margin 0.5).
SENSITIVITY_MAX = 2.0

#: Candidate rates ``lam`` [1/s], tried from the largest down (about 12% apart).
_LAM_STEPS = 48
#: Frequency points per decade of the design grid (resolves a resonance of zeta >= 0.002).
_PER_DECADE = 4000
_LP_STEPS = 6


def _lti_response(sys, s, name):
    if sys is None:
        return 1.0
    if not isinstance(sys, (ct.TransferFunction, ct.StateSpace)):
        raise TypeError(f"{name} must be a python-control TransferFunction or StateSpace, got "
                        f"{type(sys).__name__}")
    if not (sys.ninputs == 1 and sys.noutputs == 1):
        raise ValueError(f"{name} must be SISO, got {sys.ninputs} inputs, {sys.noutputs} outputs")
    if sys.dt not in (0, None):
        raise ValueError(f"{name} must be continuous-time (dt=0), got dt={sys.dt!r}")
    if not np.all(np.real(ct.poles(sys)) < 0):
        raise ValueError(f"{name} must be stable (every pole in the left half-plane), got poles "
                         f"{np.round(ct.poles(sys), 6).tolist()}")
    return np.asarray(sys(s), dtype=complex).reshape(np.shape(s))


def _grid(dt: float) -> np.ndarray:
    w_hi = math.pi / dt
    w_lo = 1e-3
    n = int(_PER_DECADE * math.log10(w_hi / w_lo)) + 1
    return np.logspace(math.log10(w_lo), math.log10(w_hi), n)


def frozen_physical_loop(p: ActuatorParams, omega, *, lam: float, lowpass_cutoff: float,
                         dt: float = 0.0, mechanics=None, sensor=None, delay: float = 0.0,
                         plant: ActuatorParams | None = None) -> np.ndarray:
    """``L(j omega)``: the physical law's frozen loop, broken at the measurement.

    Parameters
    ----------
    p : ActuatorParams
        The parameters the law's estimates stand at (``alpha = R/Cm``, ``beta = 1/(Cm C)``,
        ``g`` from ``D``, ``h``, ``delta``).
    omega : array_like
        Frequencies [rad/s], >= 0.
    lam : float
        The law's error decay rate [1/s], > 0.
    lowpass_cutoff : float
        Cutoff [rad/s] of the tracking error's low-pass (``inf``: none).
    dt : float
        Sample time [s] of the digital law (its zero-order hold adds ``dt/2`` of delay); 0 for
        the continuous law.
    mechanics, sensor : control.TransferFunction or control.StateSpace, optional
        Stable continuous-time SISO systems after the displacement and on the measurement.
    delay : float
        Transport delay of the voltage [s], >= 0.
    plant : ActuatorParams, optional
        The true actuator (default ``p``: the loop at the design point).

    Returns
    -------
    numpy.ndarray of complex
        ``L(j omega)``, the shape of ``omega``.

    Raises
    ------
    TypeError, ValueError
        A bad argument, named.

    Examples
    --------
    At DC the loop gain is ``lam R C (1 + h/delta)`` less the inverse model's own ``1``:

    >>> from polyctl.regulator.physical_design import frozen_physical_loop
    >>> p = pc.ActuatorParams.paper()
    >>> L0 = frozen_physical_loop(p, [0.0], lam=20.0, lowpass_cutoff=20.0)[0]
    >>> round(float(L0.real), 4), round(20.0 * p.R * p.C * (1 + p.h / p.delta) - 1.0, 4)
    (18.204, 18.204)
    """
    check_params(p, "p")
    truth = p if plant is None else check_params(plant, "plant")
    lam = check_float(lam, "lam", "1/s", positive=True)
    lp = check_positive_or_inf(lowpass_cutoff, "lowpass_cutoff", "rad/s")
    dt = check_float(dt, "dt", "s", nonnegative=True)
    delay = check_float(delay, "delay", "s", nonnegative=True)
    w = np.asarray(omega, dtype=float)
    if w.size and (not np.all(np.isfinite(w)) or np.min(w) < 0):
        raise ValueError("omega must be finite and >= 0 [rad/s]")
    s = 1j * w
    alpha, beta = p.R / p.Cm, 1.0 / (p.Cm * p.C)
    K = alpha * lam - beta / (1.0 + diffusion_ratio(p, s))
    if math.isfinite(lp):
        K = K * lp / (s + lp)
    L = K * displacement_response(truth, s) * np.exp(-s * (delay + 0.5 * dt))
    return L * _lti_response(mechanics, s, "mechanics") * _lti_response(sensor, s, "sensor")


def _assess(L):
    """``(stable, sensitivity peak)`` of a loop sampled on ``[0, W]`` (stable open loop)."""
    F = 1.0 + L
    turns = (np.unwrap(np.angle(F))[-1] - np.angle(F[0])) / math.pi  # half-turns on [0, W]
    return abs(turns) < 0.5, float(1.0 / np.min(np.abs(F)))


@dataclass(frozen=True)
class PhysicalDesign:
    """The result of :func:`design_physical`.

    Attributes
    ----------
    settings : PhysicalSettings
        The designed settings (``lam`` and ``lowpass_cutoff`` chosen, the rest as asked).
    lam : float
        Error decay rate [1/s].
    lowpass_cutoff : float
        Low-pass cutoff [rad/s] of the tracking error.
    sensitivity_peak : float
        ``max |1/(1 + L(jw))|`` [1] of the frozen loop at the nominal parameters.
    disk_margin : float
        ``1 / sensitivity_peak`` [1]: the distance of the Nyquist curve from -1.
    noise_gain : float
        RMS voltage [V] per metre of white measurement noise (std) at the sample time:
        ``sqrt(dt/pi int_0^{pi/dt} |K(jw)|^2 dw)`` [V/m].
    limited_by : str
        What set ``lam`` below ``lam_max``: ``"nothing"``, ``"stability"`` (the declared
        dynamics) or ``"noise"``.
    met : bool
        Whether the targets were met; False: the most robust candidate tried, reported as such.

    Examples
    --------
    >>> from polyctl.regulator.physical_design import design_physical
    >>> d = design_physical(pc.ActuatorParams.paper(), dt=0.01)
    >>> d.lam, d.limited_by, d.met
    (20.0, 'nothing', True)
    """

    settings: PhysicalSettings
    lam: float
    lowpass_cutoff: float
    sensitivity_peak: float
    disk_margin: float
    noise_gain: float
    limited_by: str
    met: bool


def design_physical(p: ActuatorParams, dt: float, *, mechanics=None, sensor=None,
                    delay: float = 0.0, noise_std: float = 0.0,
                    sensitivity_max: float = SENSITIVITY_MAX, noise_voltage_max: float = 0.05,
                    lam_max: float = 20.0, base: PhysicalSettings | None = None,
                    **changes) -> PhysicalDesign:
    """The physical law's ``lam`` and low-pass chosen from the known delay, sensor, bender
    mechanics and noise (module docstring).

    Parameters
    ----------
    p : ActuatorParams
        The nominal actuator (the design point and the initial estimates).
    dt : float
        Sample time [s] of the digital law, > 0.
    mechanics, sensor : control.TransferFunction or control.StateSpace, optional
        What is known of the bender's mechanics (e.g. its first mode:
        :func:`polyctl.sim.studies.bender_mode`) and of the sensor
        (:func:`polyctl.sim.studies.sensor_lag`): stable, continuous-time, SISO.
    delay : float
        Known transport delay of the voltage [s], >= 0.
    noise_std : float
        Measurement noise (standard deviation) [m], >= 0.
    sensitivity_max : float
        Bound of the sensitivity peak [1], > 1 (2: disk margin 0.5).
    noise_voltage_max : float
        Bound [V] of the RMS voltage the noise causes, ``noise_std * noise_gain``, > 0.
    lam_max : float
        The largest rate tried [1/s] (20: the default law, kept wherever it is robust).
    base : PhysicalSettings, optional
        Settings whose other fields the design keeps (e.g. a scenario's,
        :func:`polyctl.sim.scenario.physical_settings`); None is
        ``PhysicalSettings.from_params(p)``. Its ``lowpass_cutoff`` is the largest tried.
    **changes
        Other fields of :class:`~polyctl.regulator.physical.PhysicalSettings` (over ``base``).

    Returns
    -------
    PhysicalDesign
        The settings and the figures of the design.

    Raises
    ------
    TypeError, ValueError
        A bad argument (named, with its unit), ``lam`` or ``lowpass_cutoff`` in ``changes``
        (they are what is designed).

    Examples
    --------
    A 2 Hz bender mode (zeta 0.05), which the default law does not survive:

    >>> import control as ct, math
    >>> from polyctl.regulator.physical_design import design_physical
    >>> w = 2 * math.pi * 2.0
    >>> d = design_physical(pc.ActuatorParams.paper(), 0.01,
    ...                     mechanics=ct.tf([w * w], [1, 2 * 0.05 * w, w * w]))
    >>> d.limited_by, d.met, d.lam < 10.0, d.sensitivity_peak <= 2.0
    ('stability', True, True, True)
    """
    check_params(p, "p")
    dt = check_float(dt, "dt", "s", positive=True)
    delay = check_float(delay, "delay", "s", nonnegative=True)
    noise_std = check_float(noise_std, "noise_std", "m", nonnegative=True)
    smax = check_float(sensitivity_max, "sensitivity_max", "1", positive=True)
    if smax <= 1.0:
        raise ValueError(f"sensitivity_max must be > 1 [1], got {sensitivity_max!r}")
    vmax = check_float(noise_voltage_max, "noise_voltage_max", "V", positive=True)
    lam_max = check_float(lam_max, "lam_max", "1/s", positive=True)
    for f in ("lam", "lowpass_cutoff"):
        if f in changes:
            raise ValueError(f"{f} is what design_physical chooses; give lam_max instead, or "
                             f"set {f} on PhysicalSettings directly")
    if base is None:
        base = PhysicalSettings.from_params(p, **changes)  # checks the other fields first
    elif not isinstance(base, PhysicalSettings):
        raise TypeError(f"base must be a PhysicalSettings, got {type(base).__name__}")
    elif changes:
        base = base.replace(**changes)
    w = _grid(dt)
    s = 1j * w
    fixed = (displacement_response(p, s) * np.exp(-s * (delay + 0.5 * dt))
             * _lti_response(mechanics, s, "mechanics") * _lti_response(sensor, s, "sensor"))
    alpha, beta = p.R / p.Cm, 1.0 / (p.Cm * p.C)
    inv = beta / (1.0 + diffusion_ratio(p, s))
    lp0 = base.lowpass_cutoff
    # the low-pass halves down to 2 filter_pole, not below: the estimator regresses on the
    # low-passed measurement, and a low-pass inside its band biases it (a 1 Hz mode: 5.9% with
    # 0.625 rad/s against 3.2% with 10 rad/s)
    lps = [lp0] if not math.isfinite(lp0) else [
        lp0 * 0.5 ** k for k in range(_LP_STEPS)
        if k == 0 or lp0 * 0.5 ** k >= 2.0 * base.filter_pole]

    def loop(lam, lp):
        K = alpha * lam - inv
        if math.isfinite(lp):
            K = K * lp / (s + lp)
        stable, peak = _assess(K * fixed)
        return stable, peak, float(np.sqrt(dt / math.pi * np.trapezoid(np.abs(K) ** 2, w)))

    stable0, peak0, _ = loop(lam_max, lps[0])
    robust0 = stable0 and peak0 <= smax  # the undesigned law meets the stability target
    best = None
    for i in range(_LAM_STEPS):
        lam = lam_max * 0.88 ** i
        for j, lp in enumerate(lps):
            stable, peak, gain = loop(lam, lp)
            score = (stable, -max(peak / smax, 1.0), -noise_std * gain)
            if best is None or score > best[0]:
                best = (score, lam, lp, peak, gain)
            if stable and peak <= smax and noise_std * gain <= vmax:
                why = "nothing" if i == 0 and j == 0 else "noise" if robust0 else "stability"
                return _result(base, lam, lp, peak, gain, why, True)
    _, lam, lp, peak, gain = best
    return _result(base, lam, lp, peak, gain, "stability", False)


def _result(base, lam, lp, peak, gain, why, met):
    st = base.replace(lam=float(lam), lowpass_cutoff=float(lp))
    return PhysicalDesign(settings=st, lam=float(lam), lowpass_cutoff=float(lp),
                          sensitivity_peak=float(peak), disk_margin=float(1.0 / peak),
                          noise_gain=float(gain), limited_by=why, met=bool(met))

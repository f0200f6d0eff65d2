"""The per-sample algorithms of the controllers in scalar code, one source with two runners.

The self-tuning regulator's law (:func:`_law`), estimator step of every method and post-step
pipeline (:func:`_estimate`: dead zone, excitation record, blend, leakage, reset), one-step
prediction (:func:`_predict`) and outlier gate (:func:`_gate`) are each written once here, as
explicit scalar loops over plain arrays, and so are the two per-sample loop bodies that use them:
the sampled engine's batched loop (:func:`_kernel`: outputs, regressor, estimator, law, state
update, records; one scenario per thread of a ``prange``) and :class:`~polyctl.regulator.DigitalSTR`'s
single sample (:func:`_digital_measured`). numba compiles them (``pip install polyctl[fast]``);
the same source runs as plain Python (the NumPy backend, and every installation without numba:
:data:`AVAILABLE` False), so the backends differ only in how the one source runs, and
:mod:`polyctl.codegen` translates it to C. Constants come as vectors laid out by named slices
(:data:`DIGITAL_CONSTANTS`, :data:`ESTIMATOR_CONSTANTS`, :data:`GATE_CONSTANTS`), read through
named offsets.

The physical-model controller (:mod:`polyctl.regulator.physical`) has its sample here too, in
scalar code: :func:`_physical_step` (with :func:`_physical_solve` and :func:`_psum`), the same
arithmetic as the vectorised :func:`~polyctl.regulator.physical.sampled_step` for one state
vector, in a subset of Python meant for a line-by-line translation to C (its docstring). Its
constants are one vector of named slices (:func:`physical_constants_layout`), its work space one
scratch array (:func:`physical_scratch`). :func:`physical_sample` (the outlier gate and the
step) is :class:`~polyctl.regulator.DigitalPhysical`'s compiled step, :func:`physical_advance`
the sampled engine's loop of the physical controllers.

Kernel formulas (see :mod:`polyctl.regulator.kernels` for their derivation and their
continuous-time forms):

- regressor ``phi = [-wy1, -wy0, wv1, wv0]``, ``z = y - l1 wy1 - l2 wy0``;
- the estimator step of :class:`~polyctl.regulator.estimators.SampledEstimator` in
  :func:`_estimate`: every method of :mod:`polyctl.regulator.estimators` (the default
  bounded-trace RLS: ``e = z - phi.theta``, ``den = m2 + dt phi.P phi``,
  ``theta+ = clip(theta + P phi dt e/den)``,
  ``P+ = (1 + dt beta max(1 - tr P/p_max, 0)) P - (P phi)(P phi)^T dt/den``; exponential and
  directional forgetting, Kalman, normalised gradient), blended by the dead zone and excitation
  factors, leakage and covariance resetting;
- the law :func:`_law` (:func:`~polyctl.regulator.kernels.control_output` and
  :func:`~polyctl.regulator.kernels.control_step`) with signed floors of ``b1_hat`` and
  ``b2_hat``.
"""

from __future__ import annotations

import math
import os
import sys
import time
import types

import numpy as np

try:  # numba is optional
    import numba
    from numba import njit, prange

    AVAILABLE = True
except ImportError:  # pragma: no cover - exercised in CI without the extra
    numba = None
    AVAILABLE = False
    prange = range  # the kernels' batch loop, run as plain Python

__all__ = ["AVAILABLE", "BACKENDS", "resolve_backend", "advance", "digital_measured", "digital_ready",
           "DIGITAL_CONSTANTS", "ESTIMATOR_CONSTANTS", "ESTIMATOR_STATE", "GATE_CONSTANTS",
           "entry_names", "python_kernel", "gate_sample", "PHYSICAL_CONSTANTS", "PHYSICAL_SCRATCH",
           "physical_constants_layout", "physical_scratch", "physical_sample", "physical_ready",
           "physical_advance", "LARGE_SIGNAL_CONSTANTS", "LARGE_SIGNAL_MAX_STEPS",
           "large_signal_advance",
           "large_signal_output"]

#: Backends of the sampled engine.
BACKENDS = ("numba", "numpy")


def resolve_backend(backend: str | None) -> str:
    """``"numba"`` or ``"numpy"``: None picks numba when it is importable; asking for numba without
    it is an ImportError saying how to install it.

    Parameters
    ----------
    backend : {None, "numba", "numpy"}
        The backend asked for.

    Returns
    -------
    str
        ``"numba"`` or ``"numpy"``.

    Raises
    ------
    ValueError
        An unknown backend.
    ImportError
        ``"numba"`` without numba installed.

    Examples
    --------
    >>> from polyctl import compiled
    >>> compiled.resolve_backend("numpy")
    'numpy'
    >>> compiled.resolve_backend(None) == ("numba" if compiled.AVAILABLE else "numpy")
    True
    """
    if backend is None:
        return "numba" if AVAILABLE else "numpy"
    if not isinstance(backend, str) or backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; valid: {list(BACKENDS)} or None")
    if backend == "numba" and not AVAILABLE:
        raise ImportError("backend='numba' needs numba: pip install polyctl[fast] (or numba); "
                          "backend='numpy' runs without it")
    return backend


def _named_slices(sizes) -> dict:
    out, i = {}, 0
    for name, size in sizes:
        out[name] = slice(i, i + size)
        i += size
    out["size"] = i
    return out


def entry_names(layout: dict) -> tuple:
    """One label per entry of a constant vector laid out by ``layout`` (``{name: slice}`` and
    ``"size"``, as :data:`DIGITAL_CONSTANTS`): the name itself for a single entry, ``name[i]``
    for the entries of a longer one.

    Parameters
    ----------
    layout : dict
        ``{name: slice}`` in the order of the vector, and ``"size"``.

    Returns
    -------
    tuple of str
        ``layout["size"]`` labels, in the vector's order.

    Examples
    --------
    >>> from polyctl import compiled
    >>> compiled.entry_names(compiled.DIGITAL_CONSTANTS)[:3]
    ('Fm[0]', 'Fm[1]', 'Fm[2]')
    """
    out = [""] * layout["size"]
    for name, sl in layout.items():
        if name == "size":
            continue
        n = sl.stop - sl.start
        for i in range(n):
            out[sl.start + i] = name if n == 1 else f"{name}[{i}]"
    return tuple(out)


# -- the self-tuning regulator's constants: named records -------------------------------------------

#: Layout of the constant vector of :class:`polyctl.regulator.DigitalSTR`'s sample
#: (:func:`digital_measured`), ``{name: slice}``: the exact first-order-hold filter of the
#: measurement (``Fm`` 3 x 3 row by row, ``Gp``, ``Gn``), the regressor filter ``Lambda = s^2 +
#: l1 s + l2`` (``l1``, ``l2``), ``lowpass`` (1.0 with an output low-pass), ``dt`` [s], the
#: estimator's ``beta`` [1/s], ``p_max``, bounds ``lo``, ``up`` (scaled), ``normalize`` (1.0/0.0)
#: and ``dead_zone`` (scaled, 0: none), the law's reference-model coefficients ``am``, ``bm``,
#: the signed floors ``b1_min``, ``b2_min`` (scaled), ``v_limit`` and ``v_clamp`` [V] (inf:
#: none), and the voltage's regressor filter over one sample (``Fv`` 2 x 2 row by row, ``Gv``).
DIGITAL_CONSTANTS = _named_slices((
    ("Fm", 9), ("Gp", 3), ("Gn", 3), ("l1", 1), ("l2", 1), ("lowpass", 1), ("dt", 1),
    ("beta", 1), ("p_max", 1), ("lo", 4), ("up", 4), ("normalize", 1), ("dead_zone", 1),
    ("am", 2), ("bm", 2), ("b1_min", 1), ("b2_min", 1), ("v_limit", 1), ("v_clamp", 1),
    ("Fv", 4), ("Gv", 2)))

# offsets of the named constants, as plain ints (numba freezes module-level ints; the C
# translator writes them as literals)
_D_FM = DIGITAL_CONSTANTS["Fm"].start
_D_GP = DIGITAL_CONSTANTS["Gp"].start
_D_GN = DIGITAL_CONSTANTS["Gn"].start
_D_L1 = DIGITAL_CONSTANTS["l1"].start
_D_L2 = DIGITAL_CONSTANTS["l2"].start
_D_LOWPASS = DIGITAL_CONSTANTS["lowpass"].start
_D_DT = DIGITAL_CONSTANTS["dt"].start
_D_BETA = DIGITAL_CONSTANTS["beta"].start
_D_PMAX = DIGITAL_CONSTANTS["p_max"].start
_D_LO = DIGITAL_CONSTANTS["lo"].start
_D_LO_END = DIGITAL_CONSTANTS["lo"].stop
_D_UP = DIGITAL_CONSTANTS["up"].start
_D_UP_END = DIGITAL_CONSTANTS["up"].stop
_D_NORMALIZE = DIGITAL_CONSTANTS["normalize"].start
_D_DZ = DIGITAL_CONSTANTS["dead_zone"].start
_D_AM = DIGITAL_CONSTANTS["am"].start
_D_BM = DIGITAL_CONSTANTS["bm"].start
_D_B1MIN = DIGITAL_CONSTANTS["b1_min"].start
_D_B2MIN = DIGITAL_CONSTANTS["b2_min"].start
_D_VLIM = DIGITAL_CONSTANTS["v_limit"].start
_D_VCLAMP = DIGITAL_CONSTANTS["v_clamp"].start
_D_FV = DIGITAL_CONSTANTS["Fv"].start
_D_GV = DIGITAL_CONSTANTS["Gv"].start

#: Layout of the estimator's constants (``ec``, one row per loop:
#: :meth:`polyctl.regulator.estimators.SampledEstimator.constants`; the names of
#: :data:`~polyctl.regulator.estimators.EST_CONSTANTS`): the method's ``code``
#: (:data:`~polyctl.regulator.estimators.METHODS`), the forgetting factor per sample ``lam``,
#: the gradient's ``gain dt``, leakage's ``retain`` (1: none), covariance resetting's
#: ``reset_threshold`` (scaled, 0: off), ``reset_samples`` and ``p0``, the excitation monitor's
#: ``x_retain``, ``x_floor`` (0: no freeze) and ``monitor`` (1.0: on), the Kalman filter's
#: ``noise_variance``, ``theta0`` (the leakage's target, scaled) and its ``dt Q`` (4 x 4).
ESTIMATOR_CONSTANTS = _named_slices((
    ("code", 1), ("lam", 1), ("gain_dt", 1), ("retain", 1), ("reset_threshold", 1),
    ("reset_samples", 1), ("p0", 1), ("x_retain", 1), ("x_floor", 1), ("monitor", 1),
    ("noise_variance", 1), ("theta0", 4), ("Q", 16)))

_E_CODE = ESTIMATOR_CONSTANTS["code"].start
_E_LAM = ESTIMATOR_CONSTANTS["lam"].start
_E_GAIN = ESTIMATOR_CONSTANTS["gain_dt"].start
_E_RETAIN = ESTIMATOR_CONSTANTS["retain"].start
_E_THR = ESTIMATOR_CONSTANTS["reset_threshold"].start
_E_NRESET = ESTIMATOR_CONSTANTS["reset_samples"].start
_E_P0 = ESTIMATOR_CONSTANTS["p0"].start
_E_XRETAIN = ESTIMATOR_CONSTANTS["x_retain"].start
_E_FLOOR = ESTIMATOR_CONSTANTS["x_floor"].start
_E_MONITOR = ESTIMATOR_CONSTANTS["monitor"].start
_E_NV = ESTIMATOR_CONSTANTS["noise_variance"].start
_E_TH0 = ESTIMATOR_CONSTANTS["theta0"].start
_E_Q = ESTIMATOR_CONSTANTS["Q"].start

#: Layout of the estimator's other state (``aux``, the names of
#: :data:`~polyctl.regulator.estimators.AUX_NAMES`): the reset counter [samples], the last
#: excitation [1] and the monitor's information matrix ``R`` (4 x 4, row by row).
ESTIMATOR_STATE = _named_slices((("reset_count", 1), ("excitation", 1), ("R", 16)))

_A_COUNT = ESTIMATOR_STATE["reset_count"].start
_A_X = ESTIMATOR_STATE["excitation"].start
_A_R = ESTIMATOR_STATE["R"].start

#: Layout of the outlier gate's constants (``gc``, :func:`polyctl.regulator.kernels.gate_constants`;
#: ``gate = 0``: off): the threshold ``gate`` [scales], the scale's ``retain`` per sample, ``hold``
#: [samples], ``y_scale`` [m], ``HUBER_CONSISTENCY``, ``HUBER^2 HUBER_CONSISTENCY``,
#: ``GATE_WARM``, ``GATE_FLOOR`` and ``GATE_COARSE``.
GATE_CONSTANTS = _named_slices((
    ("gate", 1), ("retain", 1), ("hold", 1), ("y_scale", 1), ("huber_consistency", 1),
    ("huber2_consistency", 1), ("warm", 1), ("floor", 1), ("coarse", 1)))

_G_GATE = GATE_CONSTANTS["gate"].start
_G_RETAIN = GATE_CONSTANTS["retain"].start
_G_HOLD = GATE_CONSTANTS["hold"].start
_G_YSCALE = GATE_CONSTANTS["y_scale"].start
_G_HC = GATE_CONSTANTS["huber_consistency"].start
_G_H2C = GATE_CONSTANTS["huber2_consistency"].start
_G_WARM = GATE_CONSTANTS["warm"].start
_G_FLOOR = GATE_CONSTANTS["floor"].start
_G_COARSE = GATE_CONSTANTS["coarse"].start


# -- the self-tuning regulator, one sample: each algorithm once, in scalar code ---------------------
#
# The functions below are the only source of the STR's per-sample algorithms: the estimator step
# of every method (:func:`_estimate`), the post-step pipeline (:func:`_dead_zone_factor`, the
# excitation record :func:`_monitor`, blend, leakage, reset, in :func:`_estimate`), the one-step
# prediction (:func:`_predict`), the outlier gate (:func:`_gate`) and the law (:func:`_law`).
# Numba compiles them (the compiled backend); the same source runs as plain Python
# (:data:`_python_names`) for the NumPy backend and where numba is absent; polyctl.codegen
# translates them to C.

def _dead_zone_factor(e, dz):
    """:func:`polyctl.regulator.kernels.dead_zone_factor` of one error, ``dz > 0``: ``q^4/(1 +
    q^4)``, ``q = (e/dz)^2``, 1 where ``q^4`` overflows."""
    q = e / dz
    qq = q * q
    q4 = qq * qq * qq * qq
    return 1.0 if math.isinf(q4) else q4 / (1.0 + q4)


def _monitor(ec, phi, aux):
    """The excitation record: ``R = x_retain R + (1 - x_retain) phi phi^T / (1 + phi^T phi)``
    in ``aux`` (in place), when the monitor is on."""
    if ec[_E_MONITOR] > 0.5:
        xr = ec[_E_XRETAIN]
        mx = 1.0 + (phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2] + phi[3] * phi[3])
        cx = (1.0 - xr) / mx
        for i in range(4):
            for q in range(4):
                aux[_A_R + 4 * i + q] = xr * aux[_A_R + 4 * i + q] + cx * (phi[i] * phi[q])


def _estimate(ec, th, P, phi, z, dt, lo, up, beta, pmax, normalize, dz, aux, thn, Pn, Pphi, Rm):
    """One estimator sample of :class:`polyctl.regulator.estimators.SampledEstimator`, scalar code.

    ``ec``: the row of :data:`ESTIMATOR_CONSTANTS`; ``aux``: the row of :data:`ESTIMATOR_STATE`
    (updated in place); ``th``/``P`` in, the new estimates and covariance written to
    ``thn``/``Pn``; ``Pphi`` (4) and ``Rm`` (4 x 4) are scratch. Returns the prediction error.
    The method's step (bounded-trace, exponential or directional forgetting, Kalman, normalised
    gradient), then the post-step pipeline: dead zone and excitation freeze as one convex blend,
    leakage towards ``theta0``, covariance resetting.
    """
    code = int(ec[_E_CODE])
    err = z - (phi[0] * th[0] + phi[1] * th[1] + phi[2] * th[2] + phi[3] * th[3])
    m2 = 1.0
    if normalize:
        m2 = 1.0 + (phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2] + phi[3] * phi[3])
    for i in range(4):
        Pphi[i] = P[i, 0] * phi[0] + P[i, 1] * phi[1] + P[i, 2] * phi[2] + P[i, 3] * phi[3]
    r = phi[0] * Pphi[0] + phi[1] * Pphi[1] + phi[2] * Pphi[2] + phi[3] * Pphi[3]
    tr = P[0, 0] + P[1, 1] + P[2, 2] + P[3, 3]
    if code == 0:  # rls_step: bounded trace
        den = m2 + dt * r
        g = dt * err / den
        for i in range(4):
            v = max(th[i] + Pphi[i] * g, lo[i])
            thn[i] = min(v, up[i])
        forget = 1.0 + dt * beta * max(1.0 - tr / pmax, 0.0)
        h = dt / den
        for i in range(4):
            for q in range(4):
                Pn[i, q] = forget * P[i, q] - (Pphi[i] * Pphi[q]) * h
    elif code == 1:  # rls_exponential_step
        lam_e = max(ec[_E_LAM], tr / pmax)
        den = lam_e * m2 + dt * r
        g = dt * err / den
        for i in range(4):
            v = max(th[i] + Pphi[i] * g, lo[i])
            thn[i] = min(v, up[i])
        h = dt / den
        for i in range(4):
            for q in range(4):
                Pn[i, q] = (P[i, q] - (Pphi[i] * Pphi[q]) * h) / lam_e
    elif code == 2:  # rls_directional_step
        mu = ec[_E_LAM]
        w = dt / m2
        rr = w * r
        plain = 1.0 / (1.0 + rr)
        ok = rr > 1e-12  # DIRECTIONAL_R_MIN
        rs = rr if ok else 1.0
        c = (mu * (1.0 + rs) - 1.0) / (mu * rs * (1.0 + rs))
        trf = 0.0
        for i in range(4):
            trf += P[i, i] - c * ((Pphi[i] * Pphi[i]) * w)
        if ok and trf <= pmax:
            g = 1.0 / (mu * (1.0 + rs))
        else:
            c = plain
            g = plain
        gg = g * w * err
        for i in range(4):
            v = max(th[i] + Pphi[i] * gg, lo[i])
            thn[i] = min(v, up[i])
        for i in range(4):
            for q in range(4):
                Pn[i, q] = P[i, q] - c * ((Pphi[i] * Pphi[q]) * w)
    elif code == 3:  # kalman_step; "Q" holds dt Q
        den = ec[_E_NV] * m2 + dt * r
        g = dt * err / den
        for i in range(4):
            v = max(th[i] + Pphi[i] * g, lo[i])
            thn[i] = min(v, up[i])
        h = dt / den
        trp = 0.0
        trq = 0.0
        for i in range(4):
            for q in range(4):
                Pn[i, q] = P[i, q] - (Pphi[i] * Pphi[q]) * h
            trp += Pn[i, i]
            trq += ec[_E_Q + 5 * i]
        cq = 0.0
        if trq > 0.0:
            cq = min(max((pmax - trp) / trq, 0.0), 1.0)
        for i in range(4):
            for q in range(4):
                Pn[i, q] = Pn[i, q] + cq * ec[_E_Q + 4 * i + q]
    else:  # gradient_step
        g = ec[_E_GAIN] * err / m2
        for i in range(4):
            v = max(th[i] + phi[i] * g, lo[i])
            thn[i] = min(v, up[i])
            for q in range(4):
                Pn[i, q] = P[i, q]
    # dead zone, excitation freeze: one convex blend
    f = 1.0
    blend = False
    if dz > 0.0:
        f = _dead_zone_factor(err, dz)
        blend = True
    if ec[_E_MONITOR] > 0.5:  # the excitation monitor
        _monitor(ec, phi, aux)
        if ec[_E_FLOOR] > 0.0:
            for i in range(4):
                for q in range(4):
                    Rm[i, q] = aux[_A_R + 4 * i + q]
            lam = max(np.linalg.eigvalsh(Rm)[0], 0.0)
            aux[_A_X] = lam
            x = lam / ec[_E_FLOOR]
            x2 = x * x
            x4 = x2 * x2
            if math.isfinite(x4):
                f = f * (x4 / (1.0 + x4))
            blend = True
    if blend:
        for i in range(4):
            thn[i] = th[i] + f * (thn[i] - th[i])
            for q in range(4):
                Pn[i, q] = P[i, q] + f * (Pn[i, q] - P[i, q])
    if ec[_E_RETAIN] < 1.0:  # leakage towards theta0
        for i in range(4):
            thn[i] = ec[_E_TH0 + i] + ec[_E_RETAIN] * (thn[i] - ec[_E_TH0 + i])
    if ec[_E_THR] > 0.0:  # covariance resetting
        if abs(err) > ec[_E_THR]:
            aux[_A_COUNT] += 1.0
        else:
            aux[_A_COUNT] = 0.0
        if aux[_A_COUNT] >= ec[_E_NRESET]:
            aux[_A_COUNT] = 0.0
            for i in range(4):
                for q in range(4):
                    Pn[i, q] = ec[_E_P0] if i == q else 0.0
    return err


def _gate(d, gs, gc):
    """:func:`polyctl.regulator.kernels.gate_step` in scalar code; ``gs = [S, W, run]`` updated
    in place, ``gc`` the row of :data:`GATE_CONSTANTS`. Returns whether the sample is rejected."""
    S, W, run = gs[0], gs[1], gs[2]
    gate, retain, hold, hc = gc[_G_GATE], gc[_G_RETAIN], gc[_G_HOLD], gc[_G_HC]
    d2 = d * d
    var = S / (W * hc) if W > 0 else d2
    sigma = math.sqrt(var)
    warm = W >= gc[_G_WARM]
    limit = gate * max(sigma, gc[_G_FLOOR]) if warm else gc[_G_COARSE]
    flagged = gate > 0 and abs(d) > limit
    restart = flagged and run >= hold
    reject = flagged and not restart
    clipped = min(d2, gc[_G_H2C] * var) if warm else d2
    if reject and not warm:
        S_new = S
        W_new = W
    else:
        S_new = retain * S + (1.0 - retain) * clipped
        W_new = retain * W + (1.0 - retain)
    if restart:
        S_new = W_new * hc * d2
    gs[0] = S_new
    gs[1] = W_new
    gs[2] = run + 1.0 if reject else 0.0
    return reject


def _predict(wy0, wy1, wv0, wv1, th, l1, l2):
    """:func:`polyctl.regulator.kernels.prediction` in scalar code: the model's one-step
    prediction ``phi^T theta + l1 wy1 + l2 wy0`` of the filtered output from the regressor
    filters before this sample's measurement."""
    return (-wy1 * th[0] - wy0 * th[1] + wv1 * th[2] + wv0 * th[3]
            + l1 * wy1 + l2 * wy0)


def _signed_floor(x, floor):
    """:func:`polyctl.regulator.kernels.signed_floor` of one value: ``x`` kept at least
    ``|floor|`` from zero on the side of ``floor``."""
    sg = 1.0 if floor > 0 else (-1.0 if floor < 0 else 0.0)
    return sg * max(sg * x, sg * floor)


def _law_output(xc, rn, yf, th, am1, bm1, b1min, vlim):
    """The law's output (:func:`~polyctl.regulator.kernels.control_output`): ``(V, Va)``, the
    commanded voltage ``(xc + u1)/b1_hat`` and the applied one, limited to ``+-vlim`` (inf:
    none)."""
    b1h = _signed_floor(th[2], b1min)
    u1 = bm1 * rn - (am1 - th[0]) * yf
    V = (xc + u1) / b1h
    Va = min(max(V, -vlim), vlim)
    return V, Va


def _law_state(xc, rn, yf, th, V, Va, dt, am2, bm2, b1min, b2min, vclamp):
    """The law's state after one sample with the voltage held
    (:func:`~polyctl.regulator.kernels.control_step`): the exact sample of the first-order
    filter while free, Euler at the limit, then clamped to where the command sits at ``vclamp``
    (inf: no clamp)."""
    b1h = _signed_floor(th[2], b1min)
    b2h = _signed_floor(th[3], b2min)
    zz = dt * b2h / b1h
    length = -math.expm1(-zz) / zz * dt
    free = V == Va
    if not free:
        length = dt
    d = bm2 * rn - (am2 - th[1]) * yf - b2h * Va
    xn = xc + length * d
    if not free and vclamp < np.inf:
        u1c = V * b1h - xc
        lim = vclamp * abs(b1h)
        xn = min(max(xn, -lim - u1c), lim - u1c)
    return xn


def _law(xc, rn, yf, th, dt, am1, am2, bm1, bm2, b1min, b2min, vlim, vclamp):
    """The law of one sample in scalar code: :func:`_law_output`, then :func:`_law_state`;
    ``(V, Va, xc_next)``, the commanded and the applied voltage and the law's state after the
    sample; ``vlim``, ``vclamp`` inf for none."""
    V, Va = _law_output(xc, rn, yf, th, am1, bm1, b1min, vlim)
    xn = _law_state(xc, rn, yf, th, V, Va, dt, am2, bm2, b1min, b2min, vclamp)
    return V, Va, xn


def _plant_outputs(Cb, sb, nl):
    """The plant's outputs ``(y, y_f)`` from the state ``sb = [x, V, noise]`` (rows ``Cb``)."""
    y = 0.0
    yn = 0.0
    for i in range(nl + 2):
        y += Cb[0, i] * sb[i]
        yn += Cb[1, i] * sb[i]
    return y, yn


def _plant_step(Mb, sb, nxt, nl):
    """The plant and the controller's filters over one sample, exact ZOH:
    ``nxt[:nl] = Mb @ sb``."""
    for i in range(nl):
        acc = 0.0
        for q in range(nl + 2):
            acc += Mb[i, q] * sb[q]
        nxt[i] = acc


def _plant_outputs_numpy(Cb, sb, nl):
    """:func:`_plant_outputs` as one NumPy product (the plant, not an algorithm of the
    controller: the plain-Python run uses it for speed; it rounds as BLAS does)."""
    o = Cb @ sb
    return o[0], o[1]


def _plant_step_numpy(Mb, sb, nxt, nl):
    """:func:`_plant_step` as one NumPy product (as :func:`_plant_outputs_numpy`)."""
    np.dot(Mb, sb, out=nxt[:nl])


def _kernel(k0, k1, nsteps, nl, adaptive, s, xc, th, P, M, C,
            ev_k, ev_M, ev_C, ev_th, ev_has_th, ev_lo, ev_hi,
            rn, noise, dt, am1, am2, bm1, bm2, lo, up, beta, pmax, normalize, dz, ec, aux,
            l1, l2, vlim, vclamp, b1min, b2min, gc, gs, x_every,
            rec_o, rec_V, rec_Vc, rec_th, rec_e, rec_Pd, rec_rej, rec_x):
    """Advance every scenario ``b`` from sample ``k0`` to ``k1`` (exclusive), recording each sample.

    The sampled engine's per-sample loop of the STR controllers, for both backends: compiled
    (:func:`advance`, one scenario per thread of a ``prange``) or as plain Python
    (``backend="numpy"``, ``prange`` then ``range``). Inputs ``rn``, ``noise`` and the records
    are scenario-major (``[b, k, ...]``): each thread writes its own contiguous rows.

    State per scenario: ``s[b] = [x, V, noise]`` (plant, low-pass, filters; held voltage; noise),
    the law's ``xc[b]``, the estimates ``th[b]`` and covariance ``P[b]`` (scaled units), the current
    discretisation ``M[b] = [Ad | Bd]`` and output rows ``C[b]``. Events ``ev_lo[b] <= e <
    ev_hi[b]`` (sorted by sample ``ev_k[e]``) replace ``M[b]``, ``C[b]`` and, for the oracle,
    ``th[b]`` at their sample. ``dz[b] <= 0``, ``vlim[b] = inf`` and ``vclamp[b] = inf`` switch the
    dead zone, the limit and the clamp off. ``ec[b]``: the estimator's constants
    (:data:`ESTIMATOR_CONSTANTS`), ``aux[b]`` its other state (:data:`ESTIMATOR_STATE`), both
    through :func:`_estimate`. ``gc[b]``/``gs[b]``: the outlier gate's constants and state
    (:func:`_gate`); a rejected measurement is replaced by the prediction (:func:`_predict`)
    through the noise input. The law is :func:`_law`. Every ``x_every`` samples the excitation
    (smallest eigenvalue of the monitor) is recorded and held.
    """
    B = s.shape[0]
    j = nl - 4
    for b in prange(B):
        e_i = ev_lo[b]
        sb = s[b].copy()
        nxt = np.empty(nl + 2)
        Mb = M[b].copy()
        Cb = C[b].copy()
        thb = th[b].copy()
        Pb = P[b].copy()
        xcb = xc[b]
        phi = np.empty(4)
        Pphi = np.empty(4)
        thn = np.empty(4)
        Pn = np.empty((4, 4))
        Rm = np.empty((4, 4))
        auxb = aux[b].copy()
        gsb = gs[b].copy()
        gcb = gc[b]
        for k in range(k0, k1):
            while e_i < ev_hi[b] and ev_k[e_i] == k:
                Mb[:, :] = ev_M[e_i]
                Cb[:, :] = ev_C[e_i]
                if ev_has_th[e_i]:
                    thb[:] = ev_th[e_i]
                e_i += 1
            if gcb[_G_GATE] > 0:  # the outlier gate on y + noise against the one-step prediction
                y0, _ = _plant_outputs(Cb, sb, nl)
                pred = _predict(sb[j], sb[j + 1], sb[j + 2], sb[j + 3], thb, l1[b], l2[b])
                if _gate((y0 + sb[nl + 1]) / gcb[_G_YSCALE] - pred, gsb, gcb):
                    sb[nl + 1] = pred * gcb[_G_YSCALE] - y0
                    rec_rej[b, k] = 1.0
            y, yn = _plant_outputs(Cb, sb, nl)
            rk = rn[b, k]
            err = 0.0
            if adaptive:
                # regressor
                wy0, wy1, wv0, wv1 = sb[j], sb[j + 1], sb[j + 2], sb[j + 3]
                phi[0] = -wy1
                phi[1] = -wy0
                phi[2] = wv1
                phi[3] = wv0
                z = yn - l1[b] * wy1 - l2[b] * wy0
                err = _estimate(ec[b], thb, Pb, phi, z, dt, lo[b], up[b], beta[b], pmax[b],
                                normalize, dz[b], auxb, thn, Pn, Pphi, Rm)
                rec_e[b, k] = err
                for i in range(4):
                    rec_Pd[b, k, i] = Pb[i, i]
                if k % x_every == 0:
                    ok = True
                    for i in range(4):
                        for q in range(4):
                            Rm[i, q] = auxb[_A_R + 4 * i + q]
                            ok = ok and math.isfinite(Rm[i, q])
                    # a run gone non-finite: the record says so (the result then raises)
                    xk = max(np.linalg.eigvalsh(Rm)[0], 0.0) if ok else math.nan
                    for q in range(k, min(k + x_every, rec_x.shape[1])):
                        rec_x[b, q] = xk
            V, Va, xn = _law(xcb, rk, yn, thb, dt, am1[b], am2[b], bm1[b], bm2[b], b1min[b],
                             b2min[b], vlim[b], vclamp[b])
            rec_o[b, k, 0] = y
            rec_o[b, k, 1] = yn
            rec_V[b, k] = Va
            rec_Vc[b, k] = V
            for i in range(4):
                rec_th[b, k, i] = thb[i]
            if k == nsteps:
                break
            xcb = xn
            # plant, filters: next state
            sb[nl] = Va
            _plant_step(Mb, sb, nxt, nl)
            nxt[nl] = Va
            nxt[nl + 1] = noise[b, k + 1]
            for i in range(nl + 2):
                sb[i] = nxt[i]
            if adaptive:
                for i in range(4):
                    thb[i] = thn[i]
                    for q in range(4):
                        Pb[i, q] = Pn[i, q]
        s[b] = sb
        xc[b] = xcb
        th[b] = thb
        P[b] = Pb
        aux[b] = auxb
        gs[b] = gsb
        M[b] = Mb
        C[b] = Cb


def _digital_prediction(c, m0, m1, m2, yp, started, wv0, wv1, th):
    """:meth:`DigitalSTR._prediction <polyctl.regulator.DigitalSTR>` in scalar code: the model's
    one-step prediction (:func:`_predict`) of the filtered output with the regressor filter of
    the output advanced on its last input held over the sample, ``(pred, wy0, wy1, held)``."""
    h0, h1, h2 = (m0, m1, m2) if started else (0.0, 0.0, 0.0)
    held = h0 if c[_D_LOWPASS] > 0.5 else yp
    wy0 = c[_D_FV] * h1 + c[_D_FV + 1] * h2 + c[_D_GV] * held
    wy1 = c[_D_FV + 2] * h1 + c[_D_FV + 3] * h2 + c[_D_GV + 1] * held
    pred = _predict(wy0, wy1, wv0, wv1, th, c[_D_L1], c[_D_L2])
    return pred, wy0, wy1, held


def _digital_law(c, xc, rn, yf, th):
    """The law (:func:`_law`) of :class:`~polyctl.regulator.DigitalSTR` for one sample, with its
    constants: ``(V, Va, xc_next)``."""
    V, Va, xn = _law(xc, rn, yf, th, c[_D_DT], c[_D_AM], c[_D_AM + 1], c[_D_BM], c[_D_BM + 1],
                     c[_D_B1MIN], c[_D_B2MIN], c[_D_VLIM], c[_D_VCLAMP])
    return V, Va, xn


def _digital_voltage_filter(c, wv0, wv1, Va):
    """The regressor filter of the held voltage over one sample: ``(wv0, wv1)`` after it."""
    return (c[_D_FV] * wv0 + c[_D_FV + 1] * wv1 + c[_D_GV] * Va,
            c[_D_FV + 2] * wv0 + c[_D_FV + 3] * wv1 + c[_D_GV + 1] * Va)


def _digital_measured(c, m0, m1, m2, yp, started, yn, rn, wv0, wv1, xc, th, P, adapt, thn, Pn,
                      ec, aux, gs, gc):
    """One measured sample of :class:`~polyctl.regulator.DigitalSTR` (its ``_measured``).

    ``c``: the vector of :data:`DIGITAL_CONSTANTS`; ``th``/``P`` the estimates and covariance
    (scaled), written to ``thn``/``Pn`` (copies unless ``adapt`` is 2). ``adapt``: 0 nothing, 1
    the excitation monitor only (``enable`` off; the prediction error is still computed), 2 the
    estimator (:func:`_estimate` with the constants ``ec`` and the state ``aux``, updated in
    place). Returns ``(m0, m1, m2, e, V, Va, xc, wv0, wv1, rejected)``: the measurement filter,
    the prediction error, the commanded and applied voltage, the law's state and the voltage's
    regressor filter after the sample, and 1.0 when the outlier gate (``gs``, ``gc``:
    :func:`_gate`; ``gc[gate] = 0`` is off) rejected the sample: then nothing else is computed
    and the caller treats the sample as missing.
    """
    if gc[_G_GATE] > 0:  # DigitalSTR._prediction, then the gate
        pred, wy0, wy1, held = _digital_prediction(c, m0, m1, m2, yp, started, wv0, wv1, th)
        if _gate(yn - pred, gs, gc):
            return m0, m1, m2, 0.0, 0.0, 0.0, xc, wv0, wv1, 1.0
    if started:
        n0 = (c[_D_FM] * m0 + c[_D_FM + 1] * m1 + c[_D_FM + 2] * m2 + c[_D_GP] * yp
              + c[_D_GN] * yn)
        n1 = (c[_D_FM + 3] * m0 + c[_D_FM + 4] * m1 + c[_D_FM + 5] * m2 + c[_D_GP + 1] * yp
              + c[_D_GN + 1] * yn)
        n2 = (c[_D_FM + 6] * m0 + c[_D_FM + 7] * m1 + c[_D_FM + 8] * m2 + c[_D_GP + 2] * yp
              + c[_D_GN + 2] * yn)
    else:
        n0, n1, n2 = yn, yn / c[_D_L2], 0.0
    yf = n0 if c[_D_LOWPASS] > 0.5 else yn
    l1, l2, dt = c[_D_L1], c[_D_L2], c[_D_DT]
    e = 0.0
    for i in range(4):
        thn[i] = th[i]
        for q in range(4):
            Pn[i, q] = P[i, q]
    if adapt > 0:
        # regressor: w = [wy0, wy1, wv0, wv1] = [n1, n2, wv0, wv1]
        phi = np.empty(4)
        phi[0] = -n2
        phi[1] = -n1
        phi[2] = wv1
        phi[3] = wv0
        z = yf - l1 * n2 - l2 * n1
        if adapt > 1:
            e = _estimate(ec, th, P, phi, z, dt, c[_D_LO:_D_LO_END], c[_D_UP:_D_UP_END],
                          c[_D_BETA], c[_D_PMAX], c[_D_NORMALIZE] > 0.5, c[_D_DZ], aux, thn, Pn,
                          np.empty(4), np.empty((4, 4)))
        else:  # enabled off: the excitation monitor only
            _monitor(ec, phi, aux)
            e = z - (phi[0] * th[0] + phi[1] * th[1] + phi[2] * th[2] + phi[3] * th[3])
    # the law, on the estimates before this update (as the sampled engine)
    V, Va, xn = _digital_law(c, xc, rn, yf, th)
    v0n, v1n = _digital_voltage_filter(c, wv0, wv1, Va)
    return n0, n1, n2, e, V, Va, xn, v0n, v1n, 0.0


# -- the physical-model controller, one sample ------------------------------------------------------

#: Layout of the constant vector of :func:`_physical_step` (``{name: slice}``): the sample time
#: ``dt`` [s]; ``G_m``'s exact first-order-hold step ``Phi`` (2 x 2, row by row), ``G0``, ``G1``;
#: the error low-pass's ``(phi, g0, g1)``; the regressor filter pole ``lambda_f`` [rad/s];
#: TR-BDF2's ``gamma``, ``c = gamma dt/2`` [s] and stage weights ``a0``, ``a1``; the remainder
#: fraction ``rho_N``; ``mask/v_scale`` [1/V] and ``v_scale`` [V]; ``adapt`` (1.0/0.0); the
#: forgetting ``min(forgetting dt, 1)``; ``p_max``; the bounds ``lo``, ``up`` of ``theta``; the
#: trust region ``rate_limit dt`` (inf: none); ``dead_zone`` [V]; the running-mean weights ``a_s``
#: (residual) and ``a_x`` (information); the law's ``(1 - exp(-lam dt))/dt`` [1/s]; ``v_limit``
#: [V] (inf: none); ``lp_finite`` (1.0 when ``lowpass_cutoff`` is finite: the outlier gate's
#: prediction adds the low-pass); ``n_modes``; then the ``n_modes`` mode constants ``c_n`` at ``"cn"``
#: (:func:`physical_constants_layout`). :func:`polyctl.regulator.physical.scalar_constants`
#: fills it from a ``PhysicalSettings``.
PHYSICAL_CONSTANTS = _named_slices((
    ("dt", 1), ("Phi", 4), ("G0", 2), ("G1", 2), ("lowpass", 3), ("filter_pole", 1),
    ("gamma", 1), ("c", 1), ("a0", 1), ("a1", 1), ("rho", 1), ("mask_scale", 4), ("v_scale", 1),
    ("adapt", 1), ("forget", 1), ("p_max", 1), ("lo", 4), ("up", 4), ("rate", 1),
    ("dead_zone", 1), ("a_s", 1), ("a_x", 1), ("decay", 1), ("v_limit", 1), ("lp_finite", 1),
    ("n_modes", 1), ("n_known", 1)))

# offsets of the named constants, as plain ints (numba freezes module-level ints)
_C_DT = PHYSICAL_CONSTANTS["dt"].start
_C_PHI = PHYSICAL_CONSTANTS["Phi"].start
_C_G0 = PHYSICAL_CONSTANTS["G0"].start
_C_G1 = PHYSICAL_CONSTANTS["G1"].start
_C_LP = PHYSICAL_CONSTANTS["lowpass"].start
_C_LF = PHYSICAL_CONSTANTS["filter_pole"].start
_C_GAMMA = PHYSICAL_CONSTANTS["gamma"].start
_C_C = PHYSICAL_CONSTANTS["c"].start
_C_A0 = PHYSICAL_CONSTANTS["a0"].start
_C_A1 = PHYSICAL_CONSTANTS["a1"].start
_C_RHO = PHYSICAL_CONSTANTS["rho"].start
_C_MASK = PHYSICAL_CONSTANTS["mask_scale"].start
_C_VSCALE = PHYSICAL_CONSTANTS["v_scale"].start
_C_ADAPT = PHYSICAL_CONSTANTS["adapt"].start
_C_FORGET = PHYSICAL_CONSTANTS["forget"].start
_C_PMAX = PHYSICAL_CONSTANTS["p_max"].start
_C_LO = PHYSICAL_CONSTANTS["lo"].start
_C_UP = PHYSICAL_CONSTANTS["up"].start
_C_RATE = PHYSICAL_CONSTANTS["rate"].start
_C_DZ = PHYSICAL_CONSTANTS["dead_zone"].start
_C_AS = PHYSICAL_CONSTANTS["a_s"].start
_C_AX = PHYSICAL_CONSTANTS["a_x"].start
_C_DECAY = PHYSICAL_CONSTANTS["decay"].start
_C_VLIM = PHYSICAL_CONSTANTS["v_limit"].start
_C_LPF = PHYSICAL_CONSTANTS["lp_finite"].start
_C_N = PHYSICAL_CONSTANTS["n_modes"].start
_C_NK = PHYSICAL_CONSTANTS["n_known"].start
_C_CN = PHYSICAL_CONSTANTS["size"]  # the mode constants follow the fixed part

#: Rows of the scratch array of :func:`_physical_step` (``(PHYSICAL_SCRATCH["size"],
#: max(n_modes, 10))``): per mode the poles ``p``, the diagonal ``1 + c p``, the right-hand sides
#: of a stage (``"b"``: z, s_tau, s_kap), its solution (``"s"``: z, s_tau, s_kap), one
#: right-hand side of a solve and the terms of a sum (``"q"``); the regressor filters'
#: right-hand side and solution (10 columns); the covariance ``P``, the forgotten ``Pf`` and
#: the updated ``Pn`` (4 x 4 each), ``psi_n``, ``Pf psi_n`` and the new ``theta`` (4 columns).
PHYSICAL_SCRATCH = _named_slices((
    ("p", 1), ("d", 1), ("b", 3), ("s", 3), ("rhs", 1), ("q", 1), ("bf", 1), ("sf", 1), ("P", 4),
    ("Pf", 4), ("Pn", 4), ("psi", 1), ("Pp", 1), ("th", 1)))

_S_P = PHYSICAL_SCRATCH["p"].start
_S_D = PHYSICAL_SCRATCH["d"].start
_S_B = PHYSICAL_SCRATCH["b"].start
_S_S = PHYSICAL_SCRATCH["s"].start
_S_RHS = PHYSICAL_SCRATCH["rhs"].start
_S_Q = PHYSICAL_SCRATCH["q"].start
_S_BF = PHYSICAL_SCRATCH["bf"].start
_S_SF = PHYSICAL_SCRATCH["sf"].start
_S_PM = PHYSICAL_SCRATCH["P"].start
_S_PF = PHYSICAL_SCRATCH["Pf"].start
_S_PN = PHYSICAL_SCRATCH["Pn"].start
_S_PSI = PHYSICAL_SCRATCH["psi"].start
_S_PP = PHYSICAL_SCRATCH["Pp"].start
_S_TH = PHYSICAL_SCRATCH["th"].start


def physical_constants_layout(n_modes: int, n_known: int = 0) -> dict:
    """``{name: slice}`` of the constant vector of the physical controller's compiled step for
    ``n_modes`` terms: :data:`PHYSICAL_CONSTANTS`, then ``"cn"``, the mode constants, and the
    known dynamics' exact zero-order-hold matrices ``"kA"`` (``n_known`` x ``n_known``, row by
    row), ``"kB"``, ``"kC"`` (``n_known`` each) and ``"kD"`` (1; all empty for ``n_known = 0``).

    Parameters
    ----------
    n_modes : int
        Terms of the controller's series, 1 ... 400 (as ``PhysicalSettings``).
    n_known : int
        Order of the known dynamics the regressor's voltage passes through, 0 ... 32
        (``PhysicalSettings.known_order``).

    Returns
    -------
    dict
        ``{name: slice}``, and ``"size"``: the vector's length (an int).

    Raises
    ------
    ValueError
        ``n_modes`` not an integer in 1 ... 400, ``n_known`` not in 0 ... 32.

    Examples
    --------
    >>> from polyctl import compiled
    >>> L = compiled.physical_constants_layout(20)
    >>> L["dt"], L["cn"], L["size"] - L["cn"].start
    (slice(0, 1, None), slice(43, 63, None), 20)
    >>> compiled.physical_constants_layout(20, 2)["kA"]
    slice(63, 67, None)
    """
    if (isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer))
            or not 1 <= n_modes <= 400):
        raise ValueError(f"n_modes must be an integer in 1 ... 400 [1], got {n_modes!r}")
    if (isinstance(n_known, bool) or not isinstance(n_known, (int, np.integer))
            or not 0 <= n_known <= 32):
        raise ValueError(f"n_known must be an integer in 0 ... 32 [1], got {n_known!r}")
    n, m = int(n_modes), int(n_known)
    out = dict(PHYSICAL_CONSTANTS)
    out.pop("size")
    tail = _named_slices((("cn", n), ("kA", m * m), ("kB", m), ("kC", m), ("kD", 1 if m else 0)))
    for k, v in tail.items():
        out[k] = v if k == "size" else slice(v.start + _C_CN, v.stop + _C_CN)
    out["size"] = _C_CN + tail["size"]
    return out


def physical_scratch(n_modes: int) -> np.ndarray:
    """The scratch array :func:`_physical_step` works in, ``(rows, max(n_modes, 10))``
    (rows: :data:`PHYSICAL_SCRATCH`).

    Parameters
    ----------
    n_modes : int
        Terms of the controller's series, 1 ... 400.

    Returns
    -------
    numpy.ndarray
        Zeros, float64, C-contiguous.

    Raises
    ------
    ValueError
        ``n_modes`` not an integer in 1 ... 400.

    Examples
    --------
    >>> from polyctl import compiled
    >>> compiled.physical_scratch(20).shape
    (27, 20)
    """
    physical_constants_layout(n_modes)
    return np.zeros((PHYSICAL_SCRATCH["size"], max(int(n_modes), 10)))


def _psum_block(S, row, i0, n):
    """``S[row, i0] + ... + S[row, i0 + n - 1]`` for ``n <= 128`` in NumPy's order: eight
    running sums, combined pairwise, then the rest one by one (its ``pairwise_sum``)."""
    if n < 8:
        res = -0.0
        for i in range(n):
            res += S[row, i0 + i]
        return res
    r0 = S[row, i0]
    r1 = S[row, i0 + 1]
    r2 = S[row, i0 + 2]
    r3 = S[row, i0 + 3]
    r4 = S[row, i0 + 4]
    r5 = S[row, i0 + 5]
    r6 = S[row, i0 + 6]
    r7 = S[row, i0 + 7]
    m = n - n % 8
    for i in range(8, m, 8):
        r0 += S[row, i0 + i]
        r1 += S[row, i0 + i + 1]
        r2 += S[row, i0 + i + 2]
        r3 += S[row, i0 + i + 3]
        r4 += S[row, i0 + i + 4]
        r5 += S[row, i0 + i + 5]
        r6 += S[row, i0 + i + 6]
        r7 += S[row, i0 + i + 7]
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for i in range(m, n):
        res += S[row, i0 + i]
    return res


def _psum_part(S, row, i0, n):
    """One level of :func:`_psum`'s halving: blocks of at most 128 for ``n <= 256``."""
    if n <= 128:
        return _psum_block(S, row, i0, n)
    n2 = n // 2
    n2 -= n2 % 8
    return _psum_block(S, row, i0, n2) + _psum_block(S, row, i0 + n2, n - n2)


def _psum(S, row, i0, n):
    """``S[row, i0] + ... + S[row, i0 + n - 1]`` in NumPy's order (its pairwise summation: a
    run longer than 128 terms is halved, at a multiple of 8, and the halves summed apart), so
    that the sums over the modes round as :func:`numpy.sum` does in the reference form. Two
    levels of halving, written out (no recursion): exact for ``n <= 400``, the most modes."""
    if n <= 128:
        return _psum_block(S, row, i0, n)
    n2 = n // 2
    n2 -= n2 % 8
    return _psum_part(S, row, i0, n2) + _psum_part(S, row, i0 + n2, n - n2)


def _physical_solve(c, n, S, k, r, g, den, y, V):
    """One implicit TR-BDF2 stage of the filter bank: solve ``u - c f(u) = b`` (``b`` in the rows
    ``"b"`` and ``"bf"`` of the scratch ``S``) into the rows ``"s"`` and ``"sf"``; ``k``, ``r``,
    ``g`` of the model, ``den = 1 + c g sum 1/(1 + c p_n)``, ``y`` [m] and ``V`` [V] the inputs
    at the stage's end. The w-filter and sensitivity blocks are ``diag(1 + c p) + c g 1 1^T``
    (Sherman-Morrison, O(N)), solved in their triangular order; as
    :func:`polyctl.regulator.physical._bank_solve`."""
    cc = c[_C_C]
    lf = c[_C_LF]
    cg = cc * g
    # the w-filter
    for i in range(n):
        S[_S_RHS, i] = S[_S_B, i] + cg * y
        S[_S_Q, i] = S[_S_RHS, i] / S[_S_D, i]
    tot = _psum(S, _S_Q, 0, n) / den
    for i in range(n):
        S[_S_S, i] = (S[_S_RHS, i] - cg * tot) / S[_S_D, i]
    w = (y - tot) / (1.0 + r)
    # the sensitivity to ln tau
    for i in range(n):
        dz = -S[_S_P, i] * S[_S_S, i] + k * w
        S[_S_RHS, i] = S[_S_B + 1, i] - cc * dz
        S[_S_Q, i] = S[_S_RHS, i] / S[_S_D, i]
    tt = _psum(S, _S_Q, 0, n) / den
    for i in range(n):
        S[_S_S + 1, i] = (S[_S_RHS, i] - cg * tt) / S[_S_D, i]
    # the sensitivity to ln kappa
    for i in range(n):
        S[_S_RHS, i] = S[_S_B + 2, i] + cg * w
        S[_S_Q, i] = S[_S_RHS, i] / S[_S_D, i]
    uu = _psum(S, _S_Q, 0, n) / den
    for i in range(n):
        S[_S_S + 2, i] = (S[_S_RHS, i] - cg * uu) / S[_S_D, i]
    wt = -tt / (1.0 + r)
    wk = -(uu + r * w) / (1.0 + r)
    # the regressor filter pairs (a, b) of u = V, y, w, wt, wk
    q = 1.0 / (1.0 + cc * lf)
    cl = cc * lf
    for j in range(5):
        u = V + 0.0 * y
        if j == 1:
            u = y
        elif j == 2:
            u = w
        elif j == 3:
            u = wt
        elif j == 4:
            u = wk
        a = (S[_S_BF, 2 * j] + cl * u) * q
        S[_S_SF, 2 * j] = a
        S[_S_SF, 2 * j + 1] = (S[_S_BF, 2 * j + 1] + cl * a) * q


def _physical_step(c, x, r, y, xn, S):
    """One sample of the physical controller's sampled form, scalar code: the state ``x`` at the
    previous sample, the reference ``r`` [m] and the measurement ``y`` [m] (NaN: missing) in; the
    state at this sample written over ``x`` and the voltage [V] to hold out.

    The same arithmetic as :func:`polyctl.regulator.physical.sampled_step` for one state vector,
    in the same order (the sums over the modes in NumPy's pairwise order, :func:`_psum`); only
    the 2 x 2 and 4 x 4 products (BLAS there) and ``exp`` (SIMD there) round differently, and
    the tests hold the two equal to 1e-12 of each entry's peak over long closed-loop runs. Then
    the guard of :meth:`polyctl.regulator.DigitalPhysical.step`: a new state or voltage that is
    not finite leaves ``x`` as it was and gives ``(0.0, False)``.

    Arguments: ``c`` the constant vector (layout :func:`physical_constants_layout`, filled by
    :func:`polyctl.regulator.physical.scalar_constants`); ``x`` the state (layout
    :func:`polyctl.regulator.physical.layout` for ``N = c[n_modes]``, updated in place); ``r``,
    ``y`` floats; ``xn`` a work vector of ``x``'s length; ``S`` the scratch
    (:func:`physical_scratch`, rows :data:`PHYSICAL_SCRATCH`). Returns ``(V, ok)``.

    The subset of Python it (and :func:`_physical_solve`, :func:`_psum` and the two helpers of
    the latter) is written in, so that it translates to C line by line:

    - values: float64 scalars, ints for indices and counts, bools from comparisons;
    - arrays: only the 1-D float64 arrays ``c``, ``x``, ``xn`` and the 2-D float64 array ``S``
      passed in, read and written element by element (``a[i]``, ``S[row, i]``); no slicing, no
      array created, no NumPy function;
    - indices: module-level integer offsets (``_C_*`` into ``c``, ``_S_*`` rows of ``S``) and
      the state's offsets computed from ``N`` at the top;
    - control flow: ``for i in range(n)`` (``range(a, b)`` and ``range(a, b, 8)`` where
      stated), ``if``/``elif``/``else``, ``and``/``or``/``not``, calls of the helpers named
      above (no recursion), ``return`` of a float or a tuple;
    - arithmetic: ``+ - * /`` on floats, ``//`` and ``%`` on ints, comparisons (clipping by
      ``if``/``elif``, so that a NaN passes as through ``np.clip``), ``int()`` of a float
      count, ``math.exp``, ``math.expm1``, ``math.isfinite`` (``math.nan`` in
      :func:`_physical_sample`);
    - no exception: every division is by a quantity kept positive (``1 + r_N``, ``1 + c p_n``,
      ``m^2 >= 1``, ``den >= m^2``, ``tau = exp(theta_tau)``, ``dt``, ``p_max``, ``v_scale``,
      ``dead_zone`` where > 0) while the state is finite, and compiled with
      ``error_model="numpy"`` a division by zero gives inf or NaN (IEEE 754, as C does), which
      the guard catches.
    """
    n = int(c[_C_N])
    # offsets of the state (physical.layout(n))
    oz = 2
    osa = oz + n
    osk = osa + n
    of = osk + n
    oth = of + 10
    oP = oth + 4
    os2 = oP + 10
    oex = os2 + 1
    olp = oex + 10
    om = olp + 1
    m = int(c[_C_NK])
    oxk = om + 6  # the known dynamics' state and the regressor's voltage follow (m > 0)
    ovr = oxk + m
    size = om + 6
    if m > 0:
        size = ovr + 1
    for i in range(size):
        xn[i] = x[i]
    y_prev = x[om]
    V_prev = x[om + 1]
    Vb = V_prev  # the voltage of the regressor filter: through the known dynamics where m > 0
    if m > 0:
        Vb = x[ovr]
    r_prev = x[om + 2]
    w_prev = x[om + 3]
    started = x[om + 4]
    ein_prev = x[om + 5]
    ok = math.isfinite(y)
    rr = r
    if not math.isfinite(r):
        rr = r_prev
    first = started < 0.5
    r0 = r_prev
    if first:
        r0 = rr
    dt = c[_C_DT]
    lf = c[_C_LF]
    # (1) the reference model G_m, exact FOH step from r0 to rr
    xm0 = x[0]
    xm1 = x[1]
    if not first:
        xn[0] = (xm0 * c[_C_PHI] + xm1 * c[_C_PHI + 1]) + r0 * c[_C_G0] + rr * c[_C_G1]
        xn[1] = (xm0 * c[_C_PHI + 2] + xm1 * c[_C_PHI + 3]) + r0 * c[_C_G0 + 1] + rr * c[_C_G1 + 1]
    yd = xn[0]
    # the controller's measurement y_c = y_d + LP(y - y_d)
    ein = ein_prev
    if ok:
        ein = y - yd
    if first:
        lp_new = ein
    else:
        lp_new = c[_C_LP] * x[olp] + c[_C_LP + 1] * ein_prev + c[_C_LP + 2] * ein
    xn[olp] = lp_new
    ym = yd + lp_new
    y0 = y_prev
    if first:
        y0 = ym
    # (2) the filter bank, one TR-BDF2 step on the estimates of the previous sample
    tau = math.exp(x[oth + 2])
    kappa = math.exp(x[oth + 3])
    k = 2.0 * kappa / tau
    rm = kappa * c[_C_RHO]
    g = k / (1.0 + rm)
    cc = c[_C_C]
    for i in range(n):
        S[_S_P, i] = c[_C_CN + i] / tau
        S[_S_D, i] = 1.0 + cc * S[_S_P, i]
        S[_S_Q, i] = 1.0 / S[_S_D, i]
    dsm = 1.0 + (cc * g) * _psum(S, _S_Q, 0, n)  # Sherman-Morrison's, the same in both stages
    # explicit half: b = u + c f(u) at the sample's start (y0, V_prev)
    for i in range(n):
        S[_S_Q, i] = x[oz + i]
    sz = _psum(S, _S_Q, 0, n)
    for i in range(n):
        S[_S_Q, i] = x[osa + i]
    sa = _psum(S, _S_Q, 0, n)
    for i in range(n):
        S[_S_Q, i] = x[osk + i]
    sk = _psum(S, _S_Q, 0, n)
    w = (y0 - sz) / (1.0 + rm)
    wt = -sa / (1.0 + rm)
    wk = -(sk + rm * w) / (1.0 + rm)
    for i in range(n):
        p = S[_S_P, i]
        dz = -p * x[oz + i] + k * w
        dsa = -p * x[osa + i] + k * wt - dz
        dsk = -p * x[osk + i] + k * (wk + w)
        S[_S_B, i] = x[oz + i] + cc * dz
        S[_S_B + 1, i] = x[osa + i] + cc * dsa
        S[_S_B + 2, i] = x[osk + i] + cc * dsk
    for j in range(5):
        u = Vb + 0.0 * y0
        if j == 1:
            u = y0
        elif j == 2:
            u = w
        elif j == 3:
            u = wt
        elif j == 4:
            u = wk
        a = x[of + 2 * j]
        b = x[of + 2 * j + 1]
        S[_S_BF, 2 * j] = a + cc * (lf * (u - a))
        S[_S_BF, 2 * j + 1] = b + cc * (lf * (a - b))
    gam = c[_C_GAMMA]
    yg = y0 + gam * (ym - y0)
    _physical_solve(c, n, S, k, rm, g, dsm, yg, Vb)
    # second stage (BDF2): b = a1 u_gamma - a0 u_0
    a1 = c[_C_A1]
    a0 = c[_C_A0]
    for i in range(n):
        S[_S_B, i] = a1 * S[_S_S, i] - a0 * x[oz + i]
        S[_S_B + 1, i] = a1 * S[_S_S + 1, i] - a0 * x[osa + i]
        S[_S_B + 2, i] = a1 * S[_S_S + 2, i] - a0 * x[osk + i]
    for j in range(10):
        S[_S_BF, j] = a1 * S[_S_SF, j] - a0 * x[of + j]
    _physical_solve(c, n, S, k, rm, g, dsm, ym, Vb)
    if not first:
        for i in range(n):
            xn[oz + i] = S[_S_S, i]
            xn[osa + i] = S[_S_S + 1, i]
            xn[osk + i] = S[_S_S + 2, i]
        for j in range(10):
            xn[of + j] = S[_S_SF, j]
    # (3) the estimator: gradient and prediction error of the filtered voltage
    alpha = math.exp(x[oth])
    beta = math.exp(x[oth + 1])
    vs = c[_C_VSCALE]
    sfy = lf * (xn[of + 2] - xn[of + 3])
    ps0 = alpha * sfy
    ps1 = beta * xn[of + 5]
    e = xn[of + 1] - ps0 - ps1
    S[_S_PSI, 0] = ps0 * c[_C_MASK]
    S[_S_PSI, 1] = ps1 * c[_C_MASK + 1]
    S[_S_PSI, 2] = (beta * xn[of + 7]) * c[_C_MASK + 2]
    S[_S_PSI, 3] = (beta * xn[of + 9]) * c[_C_MASK + 3]
    e_n = e / vs
    act = ok and not first and math.isfinite(e_n)
    for i in range(4):
        act = act and math.isfinite(S[_S_PSI, i])
    if not act:
        e_n = 0.0
        for i in range(4):
            S[_S_PSI, i] = 0.0
    acc = 0.0
    for i in range(4):
        acc += S[_S_PSI, i] * S[_S_PSI, i]
    m2 = 1.0 + acc
    # the covariance, unpacked from its upper triangle (row by row)
    t = oP
    for i in range(4):
        for j in range(i, 4):
            S[_S_PM + i, j] = x[t]
            S[_S_PM + j, i] = x[t]
            t += 1
    if c[_C_ADAPT] > 0.5:
        # stabilised forgetting, then the exact information update (Sherman-Morrison)
        bd = c[_C_FORGET]
        pmax = c[_C_PMAX]
        for i in range(4):
            for j in range(4):
                pp = 0.0
                for q in range(4):
                    pp += S[_S_PM + i, q] * S[_S_PM + q, j]
                S[_S_PF + i, j] = S[_S_PM + i, j] + bd * (S[_S_PM + i, j] - pp / pmax)
        quad = 0.0
        for i in range(4):
            acc = 0.0
            for q in range(4):
                acc += S[_S_PF + i, q] * S[_S_PSI, q]
            S[_S_PP, i] = acc
            quad += S[_S_PSI, i] * acc
        den = m2 + dt * quad
        gain = dt * e_n / den
        rl = c[_C_RATE]
        for i in range(4):
            st = S[_S_PP, i] * gain
            if math.isfinite(rl):  # the trust region of rate_limit (NaN passes, as np.clip)
                if st < -rl:
                    st = -rl
                elif st > rl:
                    st = rl
            v = x[oth + i] + st
            if v < c[_C_LO + i]:  # the bounds (NaN passes)
                v = c[_C_LO + i]
            elif v > c[_C_UP + i]:
                v = c[_C_UP + i]
            S[_S_TH, i] = v
        h = dt / den
        for i in range(4):
            for j in range(4):
                S[_S_PN + i, j] = S[_S_PF + i, j] - (S[_S_PP, i] * S[_S_PP, j]) * h
        # the dead zone's factor (0 on a sample that does not count)
        fd = 0.0
        if act:
            fd = 1.0
            dzv = c[_C_DZ]
            if dzv > 0.0:
                fd = _dead_zone_factor(e_n * vs, dzv)
        for i in range(4):
            xn[oth + i] = x[oth + i] + fd * (S[_S_TH, i] - x[oth + i])
        t = oP
        for i in range(4):
            for j in range(i, 4):
                xn[t] = S[_S_PM + i, j] + fd * (S[_S_PN + i, j] - S[_S_PM + i, j])
                t += 1
    if act:
        s2 = x[os2]
        xn[os2] = s2 + c[_C_AS] * (e_n * e_n / m2 - s2)
        t = oex
        for i in range(4):
            for j in range(i, 4):
                info = S[_S_PSI, i] * S[_S_PSI, j] / m2
                xn[t] = x[t] + c[_C_AX] * (info - x[t])
                t += 1
    # (4) the law on the new estimates
    alpha = math.exp(xn[oth])
    beta = math.exp(xn[oth + 1])
    rmn = math.exp(xn[oth + 3]) * c[_C_RHO]
    xp0 = (xn[0] * c[_C_PHI] + xn[1] * c[_C_PHI + 1]) + rr * c[_C_G0] + (2.0 * rr - r0) * c[_C_G1]
    yd_rate = (xp0 - yd) / dt
    for i in range(n):
        S[_S_Q, i] = xn[oz + i]
    sz = _psum(S, _S_Q, 0, n)
    wn = (ym - sz) / (1.0 + rmn)
    w_mean = wn
    if not first:
        w_mean = 1.5 * wn - 0.5 * w_prev
    V = alpha * (yd_rate - c[_C_DECAY] * (ym - yd)) + beta * w_mean
    vl = c[_C_VLIM]
    if V > vl:
        V = vl
    elif V < -vl:
        V = -vl
    xn[om] = ym
    xn[om + 1] = V
    xn[om + 2] = rr
    xn[om + 3] = wn
    xn[om + 4] = 1.0
    xn[om + 5] = ein
    if m > 0:
        # the known dynamics (exact ZOH) driven by V over the coming sample; the regressor's
        # voltage is the mean of their output over it (trapezoid)
        okn = _C_CN + n
        okb = okn + m * m
        okc = okb + m
        acc = 0.0
        for i in range(m):
            v = c[okb + i] * V
            for j in range(m):
                v += c[okn + m * i + j] * x[oxk + j]
            xn[oxk + i] = v
            acc += c[okc + i] * (x[oxk + i] + v)
        xn[ovr] = 0.5 * acc + c[okc + m] * V
    # the divergence guard: keep the last good state
    good = math.isfinite(V)
    for i in range(size):
        good = good and math.isfinite(xn[i])
    if not good:
        return 0.0, False
    for i in range(size):
        x[i] = xn[i]
    return V, True


def _physical_prediction(c, x, r):
    """:func:`polyctl.regulator.digital.physical_prediction` of one state in scalar code: what
    the controller expects to measure now, ``y_d + LP(y - y_d)`` (``y_d`` before the first
    sample), against which the outlier gate judges the measurement."""
    n = int(c[_C_N])
    olp = 2 + 3 * n + 10 + 4 + 10 + 1 + 10
    om = olp + 1
    if x[om + 4] <= 0.5:
        return x[0]
    yd = x[0] * c[_C_PHI] + x[1] * c[_C_PHI + 1] + x[om + 2] * c[_C_G0] + r * c[_C_G1]
    lp = 0.0
    if c[_C_LPF] > 0.5:
        lp = x[olp]
    return yd + lp


def _physical_sample(c, x, r, y, gs, gc, xn, S):
    """One sample of :class:`polyctl.regulator.DigitalPhysical` (its ``step`` after the checks
    of ``r`` and ``y``): the outlier gate (:func:`_gate` on ``(y - prediction)/y_scale``; state
    ``gs`` updated in place, constants ``gc``, ``gc[0] = 0`` off; only for a finite ``y``), a
    rejected sample then a dropout (``y = NaN``), and :func:`_physical_step`. Returns ``(V, ok,
    rejected)``."""
    rejected = False
    yy = y
    if gc[0] > 0 and math.isfinite(y):
        if _gate((y - _physical_prediction(c, x, r)) / gc[3], gs, gc):
            rejected = True
            yy = math.nan
    V, ok = _physical_step(c, x, r, yy, xn, S)
    return V, ok, rejected


def _physical_kernel(k0, k1, nsteps, nl, oracle, s, M, C, ev_k, ev_M, ev_C, ev_th, ev_has_th,
                     ev_lo, ev_hi, rn, noise, c, x, th_true, xn, S, gc, gs, keep,
                     rec_y, rec_m, rec_V, rec_rej, rec_x, rec_yd):
    """The physical controllers' loop of the sampled engine
    (:func:`polyctl.sim.physical_loop.simulate_physical_batch`) from sample ``k0`` to ``k1``
    (exclusive) for every scenario ``b`` of a batch, one per thread of a ``prange``.

    Per sample, as the NumPy loop there: the plant's output ``y = C[b, 0] . s[b]`` (state
    ``s[b] = [x, V, noise]``, exact ZOH rows ``M[b] = [Ad | Bd]``, replaced with ``C[b]`` at the
    events ``ev_lo[b] <= e < ev_hi[b]``, which also set the oracle's true log-parameters
    ``th_true[b]``), the measurement ``y + noise``, the oracle's parameters written into the
    controller's state, the outlier gate and the controller's sample (:func:`_physical_sample`
    with the constant vector ``c``, state ``x[b]``, work rows ``xn[b]``, ``S[b]``, gate ``gs[b]``,
    ``gc[b]``), the records (``rec_x[b, k]`` the state at the indices ``keep``, ``rec_yd`` the
    reference model's ``y_d``), and the plant advanced with ``V`` held. A sample that leaves
    the controller's state non-finite is taken as it is (as the NumPy loop, so that the run
    shows it), not guarded as in :class:`~polyctl.regulator.DigitalPhysical`.
    """
    B = s.shape[0]
    n = int(c[_C_N])
    oth = 2 + 3 * n + 10
    om = oth + 4 + 10 + 1 + 10 + 1
    size = om + 6
    if c[_C_NK] > 0.5:  # the known dynamics' state and the regressor's voltage
        size = om + 7 + int(c[_C_NK])
    for b in prange(B):
        e_i = ev_lo[b]
        sb = s[b]
        xb = x[b]
        xnb = xn[b]
        Sb = S[b]
        gsb = gs[b]
        gcb = gc[b]
        Mb = M[b]
        Cb = C[b]
        tb = th_true[b]
        nxt = np.empty(nl)
        for k in range(k0, k1):
            while e_i < ev_hi[b] and ev_k[e_i] == k:
                for i in range(nl):
                    for q in range(nl + 2):
                        Mb[i, q] = ev_M[e_i, i, q]
                for i in range(2):
                    for q in range(nl + 2):
                        Cb[i, q] = ev_C[e_i, i, q]
                if ev_has_th[e_i]:
                    for i in range(4):
                        tb[i] = ev_th[e_i, i]
                e_i += 1
            y = 0.0
            for i in range(nl + 2):
                y += Cb[0, i] * sb[i]
            meas = y + sb[nl + 1]
            if oracle:
                for i in range(4):
                    xb[oth + i] = tb[i]
            V, ok, rejected = _physical_sample(c, xb, rn[b, k], meas, gsb, gcb, xnb, Sb)
            if not ok:  # taken as it is: the run shows where it went non-finite
                for i in range(size):
                    xb[i] = xnb[i]
                V = xnb[om + 1]
            rec_y[b, k] = y
            rec_m[b, k] = meas
            rec_V[b, k] = V
            rec_rej[b, k] = 1.0 if rejected else 0.0
            rec_yd[b, k] = xb[0]
            for i in range(keep.shape[0]):
                rec_x[b, k, i] = xb[keep[i]]
            if k == nsteps:
                break
            sb[nl] = V
            for i in range(nl):
                acc = 0.0
                for q in range(nl + 2):
                    acc += Mb[i, q] * sb[q]
                nxt[i] = acc
            for i in range(nl):
                sb[i] = nxt[i]
            sb[nl + 1] = noise[b, k + 1]


# -- the large-signal actuator's integration ---------------------------------------------------------

#: Steps of :func:`_ls_advance` in one sample interval at the most (far more than an actuator,
#: its mechanics and a sensor of at least 0.1 ms need at 10 ms).
LARGE_SIGNAL_MAX_STEPS = 100000

#: Layout of the large-signal plant's constant vector (:class:`~polyctl.sim.plants.LargeSignalPlant`):
#: the curves' level range [C], the state scale [C], ``1 + h/delta``, the modal remainder ``r``,
#: ``2/(h delta)``, the integrals at level 0 of the elastance and of ``Cm``, the curves' slopes
#: ``[D, R, 1/C, Cm]`` below and above the range, the mechanics' feedthrough and the step
#: control's tolerances (relative; absolute per state, in :func:`_ls_advance`'s ``atol``).
LARGE_SIGNAL_CONSTANTS = _named_slices((
    ("lo", 1), ("hi", 1), ("qs", 1), ("H", 1), ("r", 1), ("kd", 1), ("i0V", 1), ("i0y", 1),
    ("slope_lo", 4), ("slope_hi", 4), ("Dm", 1), ("rtol", 1), ("max_steps", 1)))
_L_LO = LARGE_SIGNAL_CONSTANTS["lo"].start
_L_HI = LARGE_SIGNAL_CONSTANTS["hi"].start
_L_QS = LARGE_SIGNAL_CONSTANTS["qs"].start
_L_H = LARGE_SIGNAL_CONSTANTS["H"].start
_L_R = LARGE_SIGNAL_CONSTANTS["r"].start
_L_KD = LARGE_SIGNAL_CONSTANTS["kd"].start
_L_I0V = LARGE_SIGNAL_CONSTANTS["i0V"].start
_L_I0Y = LARGE_SIGNAL_CONSTANTS["i0y"].start
_L_SLO = LARGE_SIGNAL_CONSTANTS["slope_lo"].start
_L_SHI = LARGE_SIGNAL_CONSTANTS["slope_hi"].start
_L_DM = LARGE_SIGNAL_CONSTANTS["Dm"].start
_L_RTOL = LARGE_SIGNAL_CONSTANTS["rtol"].start
_L_MAXS = LARGE_SIGNAL_CONSTANTS["max_steps"].start

# Dormand and Prince's 5(4) pair (the tableau of scipy's RK45): nodes, stages, 5th-order weights
# and the difference of the embedded 4th-order ones
_DP_C = (0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0)
_DP_A = ((0.0, 0.0, 0.0, 0.0, 0.0),
         (1.0 / 5.0, 0.0, 0.0, 0.0, 0.0),
         (3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0),
         (44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0),
         (19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0, 0.0),
         (9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0))
_DP_B = (35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0)
_DP_E = (71.0 / 57600.0, 0.0, -71.0 / 16695.0, 71.0 / 1920.0, -17253.0 / 339200.0, 22.0 / 525.0,
         -1.0 / 40.0)


def _ls_curves(q, knots, c, ci, lc):
    """``(D, R, 1/C, Cm, V_0, y)`` at the level ``q`` [C]: the piecewise cubics of the curves
    (coefficients ``c[i, power, curve]``, highest power first) and of their integrals ``ci``,
    held at their end values beyond ``[lo, hi]`` (the integrals continued with the end slopes),
    the integrals taken from level 0."""
    lo = lc[_L_LO]
    hi = lc[_L_HI]
    qc = lo if q < lo else (hi if q > hi else q)
    a = 0
    b = knots.shape[0] - 1
    while b - a > 1:  # the interval [knots[a], knots[a + 1]) holding qc
        m = (a + b) // 2
        if knots[m] <= qc:
            a = m
        else:
            b = m
    dx = qc - knots[a]
    D = ((c[a, 0, 0] * dx + c[a, 1, 0]) * dx + c[a, 2, 0]) * dx + c[a, 3, 0]
    R = ((c[a, 0, 1] * dx + c[a, 1, 1]) * dx + c[a, 2, 1]) * dx + c[a, 3, 1]
    E = ((c[a, 0, 2] * dx + c[a, 1, 2]) * dx + c[a, 2, 2]) * dx + c[a, 3, 2]
    G = ((c[a, 0, 3] * dx + c[a, 1, 3]) * dx + c[a, 2, 3]) * dx + c[a, 3, 3]
    iE = (((ci[a, 0, 2] * dx + ci[a, 1, 2]) * dx + ci[a, 2, 2]) * dx + ci[a, 3, 2]) * dx \
        + ci[a, 4, 2]
    iG = (((ci[a, 0, 3] * dx + ci[a, 1, 3]) * dx + ci[a, 2, 3]) * dx + ci[a, 3, 3]) * dx \
        + ci[a, 4, 3]
    extra = q - qc
    if extra > 0.0:
        iE += extra * lc[_L_SHI + 2]
        iG += extra * lc[_L_SHI + 3]
    elif extra < 0.0:
        iE += extra * lc[_L_SLO + 2]
        iG += extra * lc[_L_SLO + 3]
    return D, R, E, G, (iE - lc[_L_I0V]) / lc[_L_H], iG - lc[_L_I0Y]


def _ls_rhs(x, u, n, mu2, knots, c, ci, lc, Am, Bm, Cm, As, Bs, f):
    """``f = dx/dt`` of the large-signal model with the voltage ``u`` [V]: the level and the
    ``n`` modes' charges (in units of ``lc``'s state scale, the model of
    :meth:`~polyctl.model.large_signal.LargeSignalActuator.functions`), then the mechanics'
    states (``Am, Bm``, driven by the displacement) and the sensor's (``As, Bs``, driven by the
    displacement after the mechanics, ``Cm z + Dm y``)."""
    qs = lc[_L_QS]
    q = qs * x[0]
    s = 0.0
    for i in range(n):
        s += x[1 + i]
    D, R, E, G, V0, y = _ls_curves(q, knots, c, ci, lc)
    QC = (q - qs * s) / (1.0 + lc[_L_R])
    f[0] = (u - (V0 + (QC - q / lc[_L_H]) * E)) / R / qs
    g = lc[_L_KD] * QC / qs
    for i in range(n):
        f[1 + i] = D * (g - mu2[i] * x[1 + i])
    o = n + 1
    nm = Am.shape[0]
    yt = lc[_L_DM] * y
    for i in range(nm):
        yt += Cm[i] * x[o + i]
    for i in range(nm):
        acc = Bm[i] * y
        for j in range(nm):
            acc += Am[i, j] * x[o + j]
        f[o + i] = acc
    o += nm
    ns = As.shape[0]
    for i in range(ns):
        acc = Bs[i] * yt
        for j in range(ns):
            acc += As[i, j] * x[o + j]
        f[o + i] = acc


def _ls_output(x, n, knots, c, ci, lc, Cm, Cs, Ds):
    """``(y, y_true, y_sensor)`` of the state ``x`` (layout of :func:`_ls_rhs`): the
    actuator's displacement [m], after the mechanics and after the sensor (``Cs zs + Ds
    y_true``)."""
    y = _ls_curves(lc[_L_QS] * x[0], knots, c, ci, lc)[5]
    o = n + 1
    nm = Cm.shape[0]
    yt = lc[_L_DM] * y
    for i in range(nm):
        yt += Cm[i] * x[o + i]
    o += nm
    ys = Ds * yt
    for i in range(Cs.shape[0]):
        ys += Cs[i] * x[o + i]
    return y, yt, ys


def _ls_advance(x, u, dt, n, mu2, knots, c, ci, lc, Am, Bm, Cm, As, Bs, atol, work, h0):
    """``x`` (updated in place) over ``dt`` [s] with the voltage ``u`` held: :func:`_ls_rhs`
    integrated by the Dormand-Prince 5(4) pair with error control (the RMS over the states of
    the local error over ``atol[i] + rtol |x_i|`` at most 1). ``work`` has 9 rows of the
    state's size; ``h0[0]`` is the first step tried, left at the step proposed after the last
    one accepted. Returns the number of steps taken; minus it when ``max_steps`` were not enough,
    0 when the local error is not finite at any step size (``x`` then holds the state where the
    integration stopped)."""
    N = x.shape[0]
    rtol = lc[_L_RTOL]
    max_steps = int(lc[_L_MAXS])
    k = work[:7]
    xs = work[7]
    xn = work[8]
    t = 0.0
    h = h0[0]
    if not h > 0.0 or h > dt:
        h = dt
    _ls_rhs(x, u, n, mu2, knots, c, ci, lc, Am, Bm, Cm, As, Bs, k[0])
    steps = 0
    while t < dt:
        if steps >= max_steps:
            return -steps
        last = t + h >= dt * (1.0 - 1e-12)
        if last:
            h = dt - t
        for s in range(1, 6):
            for i in range(N):
                acc = x[i]
                for j in range(s):
                    acc += h * _DP_A[s][j] * k[j, i]
                xs[i] = acc
            _ls_rhs(xs, u, n, mu2, knots, c, ci, lc, Am, Bm, Cm, As, Bs, k[s])
        for i in range(N):
            acc = x[i]
            for j in range(6):
                acc += h * _DP_B[j] * k[j, i]
            xn[i] = acc
        _ls_rhs(xn, u, n, mu2, knots, c, ci, lc, Am, Bm, Cm, As, Bs, k[6])
        err = 0.0
        for i in range(N):
            e = 0.0
            for j in range(7):
                e += _DP_E[j] * k[j, i]
            sc = atol[i] + rtol * max(abs(x[i]), abs(xn[i]))
            err += (h * e / sc) ** 2
        err = math.sqrt(err / N)
        steps += 1
        if err <= 1.0:
            t = dt if last else t + h
            for i in range(N):
                x[i] = xn[i]
                k[0, i] = k[6, i]  # the last stage is the next step's first (FSAL)
            grow = 5.0 if err == 0.0 else min(5.0, 0.9 * err ** -0.2)
            h = h * grow
            # the next sample starts from the step proposed (a last step cut short to reach dt
            # proposes less than it could: the larger proposal is kept)
            h0[0] = max(h0[0], h) if last else h
        elif err != err or err == math.inf:
            h = 0.2 * h
            if h < 1e-12 * dt:  # the state or its derivative is not finite: not a step size
                return 0
        else:
            h = h * max(0.2, 0.9 * err ** -0.2)
    return steps


# -- how the scalar source runs ----------------------------------------------------------------------
#
# Every per-sample function above is one source with two runners: compiled by numba below (when it
# is installed) and the same code as plain Python in the namespace ``_python_names`` (``prange``
# there is ``range``), which the NumPy backend and installations without numba run. A function of
# that namespace calls only the plain-Python forms of the others.
_SCALAR_STR = ("_dead_zone_factor", "_monitor", "_estimate", "_gate", "_predict",
               "_signed_floor", "_law_output", "_law_state", "_law",
               "_plant_outputs", "_plant_step", "_kernel", "_digital_prediction", "_digital_law",
               "_digital_voltage_filter", "_digital_measured")
_INLINED = ("_dead_zone_factor", "_predict", "_signed_floor", "_law_output", "_law_state", "_law",
            "_plant_outputs", "_plant_step")
_SCALAR_PHYSICAL = ("_psum_block", "_psum_part", "_psum", "_physical_solve", "_physical_step",
                    "_physical_prediction", "_physical_sample", "_physical_kernel")
_SCALAR_PLANT = ("_ls_curves", "_ls_rhs", "_ls_output", "_ls_advance")
_python_names = dict(globals())
_python_names["prange"] = range
for _name in _SCALAR_STR + _SCALAR_PHYSICAL + _SCALAR_PLANT:
    _python_names[_name] = types.FunctionType(globals()[_name].__code__, _python_names, _name)
# the plant's product (no algorithm of the controller) as NumPy's in the plain-Python run
_python_names["_plant_outputs"] = _plant_outputs_numpy
_python_names["_plant_step"] = _plant_step_numpy
_gate_python = _python_names["_gate"]

if AVAILABLE:
    _njit = njit(cache=True, fastmath=False, nogil=True)
    # the small helpers are inlined into their callers by numba itself, so that the compiled
    # loops are the code they were with these lines written out in them
    _njit_inline = njit(cache=True, fastmath=False, nogil=True, inline="always")
    for _name in _SCALAR_STR:
        if _name in _INLINED:
            globals()[_name] = _njit_inline(globals()[_name])
        elif _name != "_kernel":
            globals()[_name] = _njit(globals()[_name])
    # one run: a serial loop (no thread pool to start, nothing left spinning against BLAS);
    # a batch: one scenario per thread
    _serial = _njit(_kernel)
    _parallel = njit(cache=True, parallel=True, fastmath=False, nogil=True)(_kernel)
    _digital = _digital_measured
    # the physical step: division by zero gives inf or NaN as in NumPy (the guard then keeps
    # the last good state), no ZeroDivisionError, and no test on every division
    _njit_numpy = njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
    for _name in _SCALAR_PHYSICAL:
        if _name != "_physical_kernel":
            globals()[_name] = _njit_numpy(globals()[_name])
    _physical_serial = _njit_numpy(_physical_kernel)
    _physical_parallel = njit(cache=True, parallel=True, fastmath=False, nogil=True,
                              error_model="numpy")(_physical_kernel)
    for _name in _SCALAR_PLANT:
        globals()[_name] = _njit_numpy(globals()[_name])
else:  # pragma: no cover
    _serial = _parallel = _digital = None
    _physical_serial = _physical_parallel = None


_said = set()


def advance(*args, backend: str = "numba") -> None:
    """Run :func:`_kernel`: compiled (serial for one scenario, parallel for a batch) or, with
    ``backend="numpy"``, the same source as plain Python. The first compiled call in a process
    that compiles says so once on stderr; later processes load numba's cache.

    Parameters
    ----------
    *args
        The arguments of :func:`_kernel`, arrays it updates in place (the state and the
        records of every scenario of the batch); :func:`polyctl.sim.sampled.simulate_batch`
        assembles them.
    backend : {"numba", "numpy"}
        Compiled, or the plain-Python run of the same source (one scenario after the other).

    Examples
    --------
    :func:`~polyctl.sim.sampled.simulate_batch` calls it; with ``backend="numpy"`` the same
    loop runs without numba, to the same numbers:

    >>> from polyctl.sim.sampled import simulate_batch
    >>> runs = simulate_batch([pc.scenarios.paper(t_end=1.0, change_at=0.5)], backend="numpy")
    >>> runs[0]["y"].shape
    (101,)
    """
    if backend == "numpy":
        _python_names["_kernel"](*args)
        return
    _call_compiled(_serial if args[5].shape[0] == 1 else _parallel, "the sampled engine", args)


def _call_compiled(fn, what: str, args) -> None:
    """``fn(*args)``; the first call of a process that compiles ``fn`` (numba's cache empty)
    says so on stderr, once, with the time it took."""
    if id(fn) in _said or fn.signatures:
        fn(*args)
        return
    _said.add(id(fn))
    _first_call(fn, what, args)


def _first_call(fn, what: str, args):
    """``fn(*args)``, saying on stderr that numba compiles ``fn`` and how long it took when its
    on-disk cache does not hold it."""
    if _cached(fn):
        return fn(*args)
    print(f"polyctl: compiling {what} with numba (once; later runs and processes use the "
          f"cache)...", file=sys.stderr, end="", flush=True)
    t0 = time.perf_counter()
    out = fn(*args)
    print(f" ready in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    return out


def _plain(backend) -> bool:
    """Whether ``backend`` asks for the plain-Python run; ValueError for one that is not a
    backend (``"numba"`` or ``"numpy"``)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    return backend == "numpy"


def _ready_call(fn, ready: list, what: str, args):
    """``fn(*args)`` of a kernel stepped one sample at a time: straight once ``ready`` (a list,
    non-empty once ``fn`` is compiled or loaded in this process), else through
    :func:`_first_call`, marking it ready."""
    if ready:
        return fn(*args)
    out = _first_call(fn, what, args)
    ready.append(True)
    return out


def _cached(fn) -> bool:
    """Whether numba's on-disk cache already holds ``fn`` (then the first call only loads it)."""
    try:
        return os.path.exists(fn._cache._cache_file._index_path)
    except AttributeError:  # another numba layout: say nothing rather than guess
        return True


_digital_ready = []  # non-empty once the kernel is compiled or loaded in this process


def digital_ready() -> bool:
    """Whether :func:`digital_measured` is compiled or loaded in this process already.

    Returns
    -------
    bool
        True after its first call in the process (:meth:`polyctl.regulator.DigitalSTR.warm_up`).

    Examples
    --------
    >>> from polyctl import compiled
    >>> isinstance(compiled.digital_ready(), bool)
    True
    """
    return bool(_digital_ready)


def digital_measured(*args, backend: str = "numba") -> tuple:
    """:func:`_digital_measured`, compiled (numba is then required), or with ``backend="numpy"``
    the same source as plain Python. The first compiled call in a process compiles the kernel,
    saying so, or loads it from numba's cache.

    Parameters
    ----------
    *args
        The arguments of :func:`_digital_measured`: the constant vector of
        :data:`DIGITAL_CONSTANTS`, the controller's states (scaled units) and the buffers it
        writes; :class:`~polyctl.regulator.DigitalSTR` passes them.
    backend : {"numba", "numpy"}
        Compiled, or the plain-Python run of the same source.

    Returns
    -------
    tuple
        ``(m0, m1, m2, e, V, Va, xc, wv0, wv1, rejected)`` of :func:`_digital_measured`: the
        measurement filter, the prediction error [1], the commanded and applied voltage [V], the
        law's state, the voltage's regressor filter and 1.0 for a sample the gate rejected.

    Examples
    --------
    :meth:`DigitalSTR.step <polyctl.regulator.DigitalSTR.step>` calls it with
    its backend; its constant vector is laid out by :data:`DIGITAL_CONSTANTS`:

    >>> from polyctl import compiled
    >>> compiled.DIGITAL_CONSTANTS["size"], compiled.DIGITAL_CONSTANTS["b1_min"]
    (45, slice(35, 36, None))
    """
    if backend == "numpy":
        return _python_names["_digital_measured"](*args)
    return _ready_call(_digital, _digital_ready, "DigitalSTR's step", args)


def python_kernel(name: str):
    """One of this module's scalar per-sample functions as plain Python (the source numba
    compiles, run by the interpreter; it calls the plain-Python forms of the others).

    Parameters
    ----------
    name : str
        Its name, e.g. ``"_estimate"``, ``"_law"``, ``"_gate"``, ``"_kernel"``,
        ``"_digital_measured"``, ``"_physical_step"``.

    Returns
    -------
    function
        The plain-Python function.

    Raises
    ------
    ValueError
        ``name`` is not a scalar per-sample function of this module.

    Examples
    --------
    >>> from polyctl import compiled
    >>> law = compiled.python_kernel("_law")
    >>> inf = float("inf")
    >>> V, Va, xc = law(0.0, 1.0, 0.0, [0.0, 0.0, 0.5, 0.5], 0.01, 3.0, 2.25, 0.0, 2.25, 1e-3,
    ...                 1e-3, inf, inf)
    >>> V, Va, round(xc, 6)
    (0.0, 0.0, 0.022388)
    """
    names = _SCALAR_STR + _SCALAR_PHYSICAL + _SCALAR_PLANT
    if name not in names:
        raise ValueError(f"name must be one of {list(names)}, got {name!r}")
    return _python_names[name]


def gate_sample(d: float, gs: np.ndarray, gc: np.ndarray) -> bool:
    """The outlier gate of one sample in Python (the source of the compiled :func:`_gate`, for a
    caller stepping one sample at a time). ``gs`` (``[S, W, run]``) is updated in place.

    Parameters
    ----------
    d : float
        Innovation, measurement minus prediction (scaled units [1]).
    gs : ndarray, shape (3,)
        The gate's state ``[S, W, run]`` (:func:`~polyctl.regulator.kernels.gate_step`), updated
        in place.
    gc : ndarray, shape (9,)
        Its constants (:func:`polyctl.regulator.kernels.gate_constants`).

    Returns
    -------
    bool
        Whether the sample is rejected.

    Examples
    --------
    >>> from polyctl import compiled
    >>> from polyctl.regulator.kernels import gate_constants
    >>> gc = gate_constants(5.0, 1.0, 0.2, 0.01, 1e-4)
    >>> gs = np.zeros(3)
    >>> compiled.gate_sample(0.5, gs, gc), np.round(gs, 5)
    (False, array([0.00249, 0.00995, 0.     ]))
    """
    return bool(_gate_python(d, gs, gc))


def numba_version() -> str | None:
    return None if numba is None else numba.__version__


def physical_advance(*args, backend: str = "numba") -> None:
    """Run :func:`_physical_kernel`: compiled (serial for one scenario, parallel for a batch; the
    first call in a process that compiles says so once on stderr) or, with ``backend="numpy"``,
    the same source as plain Python.

    Parameters
    ----------
    *args
        The arguments of :func:`_physical_kernel`, arrays it updates in place (the states and
        records of every scenario of the batch);
        :func:`polyctl.sim.physical_loop.simulate_physical_batch` assembles them.
    backend : {"numba", "numpy"}
        Compiled, or plain Python (no numba needed; the same numbers, about a thousand times
        slower).

    Examples
    --------
    :func:`~polyctl.sim.physical_loop.simulate_physical_batch` calls it; ``backend="numpy"``
    runs the same source uncompiled, to the same numbers:

    >>> from polyctl.sim.physical_loop import simulate_physical_batch
    >>> sc = pc.scenarios.paper(t_end=1.0)
    >>> a, = simulate_physical_batch([sc], "physical", backend="numpy")
    >>> a["y"].shape
    (101,)
    """
    if backend == "numpy":
        _python_names["_physical_kernel"](*args)
        return
    _call_compiled(_physical_serial if args[5].shape[0] == 1 else _physical_parallel,
                   "the physical controllers' sampled loop", args)


_physical_ready = []  # non-empty once the physical step is compiled or loaded in this process


def physical_ready() -> bool:
    """Whether :func:`physical_sample` is compiled or loaded in this process already.

    Returns
    -------
    bool
        True after its first call in the process
        (:meth:`polyctl.regulator.DigitalPhysical.warm_up`).

    Examples
    --------
    >>> from polyctl import compiled
    >>> isinstance(compiled.physical_ready(), bool)
    True
    """
    return bool(_physical_ready)


def physical_sample(*args) -> tuple:
    """:func:`_physical_sample`, compiled (numba is then required): one sample of the physical
    controller, the outlier gate and :func:`_physical_step`. The first call in a process
    compiles the kernel, saying so, or loads it from numba's cache.

    Parameters
    ----------
    *args
        The arguments of :func:`_physical_sample`: the constant vector
        (:func:`physical_constants_layout`), the state (updated in place), ``r`` [m], ``y`` [m]
        (NaN: missing), the gate's state and constants, a work vector and the scratch
        (:func:`physical_scratch`); :class:`~polyctl.regulator.DigitalPhysical` passes them.

    Returns
    -------
    tuple
        ``(V, ok, rejected)``: the voltage [V] (0.0 when not ``ok``), whether the new state was
        finite (else the state is left as it was) and whether the gate rejected ``y``.

    Examples
    --------
    :meth:`DigitalPhysical.step <polyctl.regulator.DigitalPhysical.step>` calls it with
    ``backend="numba"``:

    >>> from polyctl import compiled
    >>> d = pc.regulator.DigitalPhysical(pc.ActuatorParams.paper(), dt=0.01)
    >>> d.backend == ("numba" if compiled.AVAILABLE else "numpy")
    True
    """
    return _ready_call(_physical_sample, _physical_ready, "DigitalPhysical's step", args)


def large_signal_advance(*args, backend: str = "numba") -> int:
    """:func:`_ls_advance`, compiled, or with ``backend="numpy"`` the same source as plain
    Python: one sample of the large-signal actuator (with its mechanics and sensor) integrated
    with the voltage held. The first compiled call in a process compiles it, saying so, or
    loads it from numba's cache.

    Parameters
    ----------
    *args
        The arguments of :func:`_ls_advance` (the state, updated in place, the voltage [V], the
        interval [s], the model's arrays and constants laid out by
        :data:`LARGE_SIGNAL_CONSTANTS`, the absolute tolerances, a work array and the step
        size); :class:`~polyctl.sim.plants.LargeSignalPlant` passes them.
    backend : {"numba", "numpy"}
        Compiled, or plain Python (no numba needed; the same arithmetic, slower).

    Returns
    -------
    int
        The steps taken; negative when the step budget ran out.

    Examples
    --------
    :meth:`LargeSignalPlant.advance <polyctl.sim.plants.LargeSignalPlant.advance>` calls it:

    >>> from polyctl.sim.plants import LargeSignalPlant
    >>> big = pc.model.LargeSignalActuator.illustrative(pc.ActuatorParams.paper())
    >>> G = LargeSignalPlant(big, 0.01, n_modes=3, backend="numpy")
    >>> x = G.advance(G.start(), 0.5, 0)
    >>> bool(G.output(x, 1) > 0)
    True
    """
    if _plain(backend):
        return _python_names["_ls_advance"](*args)
    return _ready_call(_ls_advance, _plant_ready, "the large-signal plant", args)


_plant_ready = []  # non-empty once the large-signal plant is compiled or loaded in this process


def large_signal_output(*args, backend: str = "numba") -> tuple:
    """:func:`_ls_output`, compiled (when :func:`large_signal_advance` has run compiled in this
    process) or as plain Python: the displacements of a large-signal plant's state.

    Parameters
    ----------
    *args
        The arguments of :func:`_ls_output`.
    backend : {"numba", "numpy"}
        As :func:`large_signal_advance`.

    Returns
    -------
    tuple of float
        ``(y, y_true, y_sensor)`` [m]: the actuator's displacement, after the mechanics, after
        the sensor.

    Examples
    --------
    >>> from polyctl.sim.plants import LargeSignalPlant
    >>> big = pc.model.LargeSignalActuator.illustrative(pc.ActuatorParams.paper())
    >>> G = LargeSignalPlant(big, 0.01, n_modes=3, backend="numpy")
    >>> G.output(G.start(), 0)
    0.0
    """
    if _plain(backend) or not _plant_ready:
        return _python_names["_ls_output"](*args)
    return _ls_output(*args)

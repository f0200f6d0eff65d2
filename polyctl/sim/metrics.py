"""Tracking metrics of a closed-loop run."""

from __future__ import annotations

import math

import numpy as np

from .._validate import real_scalar

__all__ = ["tracking_metrics", "SETTLE_AFTER_CHANGE", "DIVERGED_REL", "reachability"]

#: Seconds after a change from which the "after" window starts.
SETTLE_AFTER_CHANGE = 5.0

#: A loop whose tracking error exceeds this many reference amplitudes is flagged ``diverged``. The
#: reference model has no overshoot, so ``y_model`` stays within one amplitude; a loop that works,
#: even badly, keeps ``y`` within a few (the worst of 200 random jumps of 0.4x-2x on the STR was 3.2,
#: right after a jump); an unstable one grows past any bound.
DIVERGED_REL = 10.0

#: Metrics that are NaN by definition when their window has no samples.
_MAY_BE_NAN = frozenset({"rms_err_before", "max_err_before", "rms_err_after", "max_err_after",
                         "rms_err_before_rel", "max_err_before_rel", "rms_err_after_rel",
                         "max_err_after_rel", "t_after_start"})

#: Relative slack of the "at a bound" and "at the limit" tests (values go through a float round trip
#: of scaling between the kernels' units and SI).
_SLACK = 1e-9


def _rms(x):
    """RMS of ``x``, without overflow: ``max|x| sqrt(mean((x / max|x|)^2))`` (finite for any
    finite ``x``; ``mean(x^2)`` overflows from ``|x| ~ 1e154``)."""
    if not x.size:
        return float("nan")
    peak = float(np.max(np.abs(x)))
    if peak == 0 or not math.isfinite(peak):
        return peak
    return peak * float(np.sqrt(np.mean(np.square(x / peak))))


def _max(x):
    return float(np.max(np.abs(x))) if x.size else float("nan")


def _signal(x, name: str, unit: str, shape, time) -> np.ndarray:
    """``x`` as a real, finite float array of ``shape``; TypeError or ValueError naming it (and the
    time of the first non-finite sample)."""
    a = np.asarray(x)
    if np.iscomplexobj(a) or not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
        raise TypeError(f"{name} must be an array of real numbers [{unit}], got dtype {a.dtype}")
    if a.shape != shape:
        what = "the shape of time" if len(shape) == 1 else "shape"
        raise ValueError(f"{name} must have {what} {shape}, got {a.shape}")
    a = a.astype(float, copy=False)
    if not np.isfinite(a).all():
        bad = ~np.isfinite(a)
        k = int(np.nonzero(bad.reshape(-1, shape[-1]).any(axis=0))[0][0])
        raise ValueError(f"{name} must be finite [{unit}]: non-finite at t={float(time[k]):.6g} s "
                         f"(sample {k}); a run with non-finite signals has no metrics")
    return a


def reachability(r, dc_gain, v_limit=None) -> dict:
    """Whether the reference is reachable at all within the voltage limit (a static bound).

    ``r`` [m] and ``dc_gain`` [m/V] (the true plant's ``Cm C (1 + h/delta)`` at each sample) are
    arrays of one length. Holding ``r`` in steady state needs ``|r| / dc_gain`` volts; following a
    changing ``r`` needs more, so where this exceeds ``v_limit`` no controller can follow.

    Returns ``required_V_dc_max`` [V], ``unreachable_fraction`` (samples with
    ``|r| > v_limit dc_gain``) and ``reference_unreachable`` (1.0 if any, else 0.0).
    """
    r = np.abs(np.asarray(r, float))
    g = np.asarray(dc_gain, float)
    need = r / g
    out = {"required_V_dc_max": float(np.max(need)) if need.size else 0.0}
    if v_limit is None or not need.size:
        out["unreachable_fraction"] = 0.0
    else:
        out["unreachable_fraction"] = float(np.mean(need > v_limit * (1 + _SLACK)))
    out["reference_unreachable"] = float(out["unreachable_fraction"] > 0)
    return out


def tracking_metrics(time, y, y_model, V, theta, amplitude: float, change_times=(),
                     lower=None, upper=None, v_limit=None, settle: float = SETTLE_AFTER_CHANGE,
                     *, r=None, dc_gain=None, P_trace=None, p_max=None) -> dict:
    """Tracking error ``y - y_model`` before the first change and from ``settle`` s after the last.

    Keys (errors in metres and relative to the reference ``amplitude``):
    ``rms_err_before``, ``max_err_before``, ``rms_err_after``, ``max_err_after`` (and ``*_rel``),
    ``rms_err_all``, ``max_err_all`` (and ``*_rel``), ``t_after_start``, ``max_abs_V``,
    ``saturated_fraction`` (samples with the voltage at ``v_limit``), ``theta_final_a1`` ...
    ``theta_final_b2``, ``finite`` (1.0 when the error and every metric are finite: the signals
    must be, a metric such as the error of two huge displacements can still leave the float range)
    and ``diverged`` (1.0 when the error exceeds :data:`DIVERGED_REL` amplitudes). A window without
    samples (no change, or the run ends before ``settle`` s after it) gives NaN for its entries;
    no other entry is ever NaN.

    Raises
    ------
    TypeError, ValueError
        Naming the argument: ``time`` not 1-D, not finite or not strictly increasing; ``y``,
        ``y_model``, ``V``, ``theta`` (and ``r``, ``dc_gain``, ``P_trace`` when given) of another
        shape than ``time``, complex or not finite (the time of the first bad sample);
        ``amplitude`` not finite and > 0; ``change_times`` not finite; ``settle`` < 0.

    With ``lower``/``upper`` (bounds of ``[a1, a2, b1, b2]``): ``theta_within_bounds`` (1.0 or 0.0)
    and ``theta_at_bound_fraction`` (samples with some estimate at a bound: the estimator pinned,
    the true plant outside what the bounds allow or no information in the data). With ``r`` [m] and
    ``dc_gain`` [m/V] per sample: the keys of :func:`reachability`. With ``P_trace``:
    ``P_trace_max``, and with ``p_max`` also ``P_bounded`` (1.0 if ``tr P <= p_max``).
    """
    t = np.asarray(time)
    if np.iscomplexobj(t) or not np.issubdtype(t.dtype, np.number):
        raise TypeError(f"time must be an array of real times [s], got dtype {t.dtype}")
    time = t.astype(float)
    amplitude = real_scalar(amplitude, "amplitude", "m")
    if not (np.isfinite(amplitude) and amplitude > 0):
        raise ValueError(f"amplitude must be finite and > 0 [m], got {amplitude!r}")
    if time.ndim != 1 or time.size == 0:
        raise ValueError(f"time must be a non-empty 1-D array [s], got shape {time.shape}")
    if not np.all(np.isfinite(time)):
        raise ValueError("time must be finite [s]")
    if time.size > 1 and not np.all(np.diff(time) > 0):
        i = int(np.nonzero(~(np.diff(time) > 0))[0][0])
        raise ValueError(f"time must be strictly increasing [s]: time[{i}]={float(time[i])!r} >= "
                         f"time[{i + 1}]={float(time[i + 1])!r}")
    y = _signal(y, "y", "m", time.shape, time)
    y_model = _signal(y_model, "y_model", "m", time.shape, time)
    V = _signal(V, "V", "V", time.shape, time)
    if np.shape(theta) != (4, time.size):
        raise ValueError(f"theta must have shape (4, {time.size}) [a1, a2, b1, b2] x time, got "
                         f"{np.shape(theta)}")
    theta = _signal(theta, "theta", "SI units of a1, a2, b1, b2", (4, time.size), time)
    try:
        change_times = tuple(real_scalar(x, "change_times", "s") for x in change_times)
    except TypeError:
        raise TypeError(f"change_times must be a sequence of times [s], got "
                        f"{change_times!r}") from None
    if not all(math.isfinite(x) for x in change_times):
        raise ValueError(f"change_times must be finite [s], got {change_times!r}")
    settle = real_scalar(settle, "settle", "s")
    if not (math.isfinite(settle) and settle >= 0):
        raise ValueError(f"settle must be finite and >= 0 [s], got {settle!r}")
    with np.errstate(over="ignore", invalid="ignore"):
        err = y - y_model  # finite signals; only a difference beyond the float range overflows
    t_change = min(change_times) if change_times else None
    t_after = (max(change_times) + settle) if change_times else None
    before = err if t_change is None else err[time < t_change]
    if t_after is None or t_after >= time[-1]:
        after = np.array([])
    else:
        after = err[time >= t_after]
    m = {
        "rms_err_all": _rms(err),
        "rms_err_before": _rms(before),
        "max_err_before": _max(before),
        "rms_err_after": _rms(after),
        "max_err_after": _max(after),
        "t_after_start": float(t_after) if t_after is not None else float("nan"),
        "max_abs_V": _max(np.asarray(V)),
    }
    m["max_err_all"] = _max(err)
    for k in ("rms_err_all", "max_err_all", "rms_err_before", "max_err_before", "rms_err_after",
              "max_err_after"):
        m[k + "_rel"] = m[k] / amplitude
    theta = np.asarray(theta)
    for i, n in enumerate(("a1", "a2", "b1", "b2")):
        m[f"theta_final_{n}"] = float(theta[i, -1])
    if lower is not None:
        # 1e-12 relative slack: bounds are compared after a float round trip through SI units
        lo = np.asarray(lower)[:, None]
        up = np.asarray(upper)[:, None]
        m["theta_within_bounds"] = float(np.all((theta >= lo * (1 - 1e-12))
                                                & (theta <= up * (1 + 1e-12))))
        pinned = (theta <= lo * (1 + _SLACK)) | (theta >= up * (1 - _SLACK))
        m["theta_at_bound_fraction"] = float(np.mean(np.any(pinned, axis=0)))
    m["saturated_fraction"] = (float(np.mean(np.abs(V) >= v_limit * (1 - _SLACK)))
                               if v_limit else 0.0)
    if r is not None and dc_gain is not None:
        m.update(reachability(_signal(r, "r", "m", time.shape, time),
                              _signal(dc_gain, "dc_gain", "m/V", time.shape, time), v_limit))
    if P_trace is not None:
        P_trace = _signal(P_trace, "P_trace", "scaled units", time.shape, time)
        m["P_trace_max"] = _max(P_trace)
        if p_max is not None:
            # the sampled step keeps tr P <= p_max exactly for dt beta < 1; the slack covers the
            # rounding of the trace and the integrator's tolerance on the continuous law
            m["P_bounded"] = float(m["P_trace_max"] <= p_max * (1 + 1e-6))
    # every signal is finite (checked above); a metric can still leave the float range (an error
    # beyond it, a relative error of a huge error): then the run is not finite either
    defined = [v for k, v in m.items() if k not in _MAY_BE_NAN or not math.isnan(v)]
    m["finite"] = float(bool(np.all(np.isfinite(err))) and all(math.isfinite(v) for v in defined))
    m["diverged"] = float(not m["max_err_all_rel"] <= DIVERGED_REL)
    return m

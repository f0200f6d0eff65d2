"""Tracking metrics of a closed-loop run."""

from __future__ import annotations

import numpy as np

__all__ = ["tracking_metrics", "SETTLE_AFTER_CHANGE", "DIVERGED_REL", "reachability"]

#: Seconds after a change from which the "after" window starts.
SETTLE_AFTER_CHANGE = 5.0

#: A loop whose tracking error exceeds this many reference amplitudes is flagged ``diverged``. The
#: reference model has no overshoot, so ``y_model`` stays within one amplitude; a loop that works,
#: even badly, keeps ``y`` within a few (the worst of 200 random jumps of 0.4x-2x on the STR was 3.2,
#: right after a jump); an unstable one grows past any bound.
DIVERGED_REL = 10.0

#: Relative slack of the "at a bound" and "at the limit" tests (values go through a float round trip
#: of scaling between the kernels' units and SI).
_SLACK = 1e-9


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def _max(x):
    return float(np.max(np.abs(x))) if x.size else float("nan")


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
    ``theta_final_b2``, ``finite`` (1.0 when every signal is finite) and ``diverged`` (1.0 when the
    error exceeds :data:`DIVERGED_REL` amplitudes). A window without samples (no change, or the run
    ends before ``settle`` s after it) gives NaN for its entries.

    With ``lower``/``upper`` (bounds of ``[a1, a2, b1, b2]``): ``theta_within_bounds`` (1.0 or 0.0)
    and ``theta_at_bound_fraction`` (samples with some estimate at a bound: the estimator pinned,
    the true plant outside what the bounds allow or no information in the data). With ``r`` [m] and
    ``dc_gain`` [m/V] per sample: the keys of :func:`reachability`. With ``P_trace``:
    ``P_trace_max``, and with ``p_max`` also ``P_bounded`` (1.0 if ``tr P <= p_max``).
    """
    time = np.asarray(time, float)
    amplitude = float(amplitude)
    if not (np.isfinite(amplitude) and amplitude > 0):
        raise ValueError(f"amplitude must be finite and > 0 [m], got {amplitude!r}")
    if time.ndim != 1 or time.size == 0:
        raise ValueError(f"time must be a non-empty 1-D array [s], got shape {time.shape}")
    for name, arr in (("y", y), ("y_model", y_model), ("V", V)):
        if np.shape(arr) != time.shape:
            raise ValueError(f"{name} must have the shape of time {time.shape}, got "
                             f"{np.shape(arr)}")
    if np.shape(theta) != (4, time.size):
        raise ValueError(f"theta must have shape (4, {time.size}) [a1, a2, b1, b2] x time, got "
                         f"{np.shape(theta)}")
    err = np.asarray(y) - np.asarray(y_model)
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
        m.update(reachability(r, dc_gain, v_limit))
    if P_trace is not None:
        P_trace = np.asarray(P_trace, float)
        m["P_trace_max"] = _max(P_trace)
        if p_max is not None:
            # the sampled step keeps tr P <= p_max exactly for dt beta < 1; the slack covers the
            # rounding of the trace and the integrator's tolerance on the continuous law
            m["P_bounded"] = float(m["P_trace_max"] <= p_max * (1 + 1e-6))
    m["finite"] = float(all(np.all(np.isfinite(a)) for a in (y, y_model, V, theta)))
    m["diverged"] = float(not m["max_err_all_rel"] <= DIVERGED_REL)
    return m

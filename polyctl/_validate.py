"""Argument checks shared by the public functions: clear errors before any work starts."""

from __future__ import annotations

import numbers

import numpy as np


def check_int(value, name: str, minimum: int, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__} {value!r}")
    v = int(value)
    if v < minimum or (maximum is not None and v > maximum):
        hi = f" and <= {maximum}" if maximum is not None else ""
        raise ValueError(f"{name} must be >= {minimum}{hi}, got {v}")
    return v


def check_float(value, name: str, unit: str, *, positive: bool = False,
                nonnegative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number [{unit}], got {type(value).__name__} "
                        f"{value!r}")
    v = float(value)
    if not np.isfinite(v):
        raise ValueError(f"{name} must be finite [{unit}], got {value!r}")
    if positive and v <= 0:
        raise ValueError(f"{name} must be > 0 [{unit}], got {value!r}")
    if nonnegative and v < 0:
        raise ValueError(f"{name} must be >= 0 [{unit}], got {value!r}")
    return v


def check_omega(omega, name: str = "omega") -> np.ndarray:
    """A 1-D, finite, strictly increasing array of positive frequencies [rad/s]."""
    try:
        w = np.asarray(omega, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an array of frequencies [rad/s], got {omega!r}") from exc
    if w.ndim == 0:
        w = w.reshape(1)
    if w.ndim != 1 or w.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D array [rad/s], got shape {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w <= 0):
        bad = w[~np.isfinite(w) | (w <= 0)][0]
        raise ValueError(f"{name} must be finite and > 0 [rad/s], got {float(bad)!r}")
    if w.size > 1 and np.any(np.diff(w) <= 0):
        i = int(np.nonzero(np.diff(w) <= 0)[0][0])
        raise ValueError(f"{name} must be strictly increasing [rad/s]: "
                         f"{name}[{i}]={float(w[i])!r} >= {name}[{i + 1}]={float(w[i + 1])!r}")
    return w


def check_time_grid(t, name: str = "timepts") -> np.ndarray:
    """A 1-D, finite, strictly increasing, non-negative time grid [s]."""
    try:
        tt = np.asarray(t, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an array of times [s], got {t!r}") from exc
    if tt.ndim != 1 or tt.size < 2:
        raise ValueError(f"{name} must be a 1-D array of at least 2 times [s], got shape "
                         f"{tt.shape}")
    if not np.all(np.isfinite(tt)):
        raise ValueError(f"{name} must be finite [s]")
    if tt[0] < 0:
        raise ValueError(f"{name} must start at a time >= 0 [s], got {float(tt[0])!r}")
    d = np.diff(tt)
    if np.any(d <= 0):
        i = int(np.nonzero(d <= 0)[0][0])
        raise ValueError(f"{name} must be strictly increasing [s]: {name}[{i}]={float(tt[i])!r} >= "
                         f"{name}[{i + 1}]={float(tt[i + 1])!r}")
    return tt


def check_choice(value, name: str, choices) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"unknown {name} {value!r}; valid: {sorted(choices)}")
    return value


def check_sample_time(dt, t_end: float) -> float:
    """``dt`` [s] must be finite, > 0, at most ``t_end/10`` and divide ``t_end`` into whole samples."""
    dt = check_float(dt, "dt", "s", positive=True)
    if dt > t_end / 10:
        raise ValueError(f"dt={dt!r} s must be at most t_end/10 = {t_end / 10!r} s")
    n = t_end / dt
    if abs(n - round(n)) > 1e-9 * n:
        raise ValueError(f"dt={dt!r} s must divide t_end={t_end!r} s into whole samples "
                         f"({n:.6g} samples)")
    return dt


def check_bool(value, name: str) -> bool:
    """A Python or NumPy bool (not 0/1)."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a bool, got {type(value).__name__} {value!r}")
    return bool(value)


def check_str(value, name: str) -> str:
    if not isinstance(value, str):
        raise TypeError(f"{name} must be a str, got {type(value).__name__} {value!r}")
    return value


def check_pair(value, name: str, unit: str, what: str) -> tuple[float, float]:
    """A pair ``(low, high)`` of finite values with ``0 < low < high`` [unit]."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        raise TypeError(f"{name} must be a pair (low, high) of {what} [{unit}], got "
                        f"{type(value).__name__} {value!r}")
    if len(value) != 2:
        raise ValueError(f"{name} must be a pair (low, high) of {what} [{unit}], got {len(value)} "
                         f"values {value!r}")
    low = check_float(value[0], f"{name}[0]", unit, positive=True)
    high = check_float(value[1], f"{name}[1]", unit, positive=True)
    if not low < high:
        raise ValueError(f"{name} must have low < high [{unit}], got {value!r}")
    return low, high

"""Reference signals ``t -> r(t)`` [m]: small picklable objects with a vectorised ``__call__``."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from .._validate import check_float

__all__ = ["MultiSine", "SquareWave", "ConstantReference", "paper_reference"]


def _times(t) -> np.ndarray:
    """``t`` [s] as a float array: a real number or an array of them, finite. TypeError naming it
    for None, strings, bools, complex or non-numeric values (never a NaN out); ValueError for NaN
    or infinite times."""
    try:
        a = np.asarray(t)
    except (TypeError, ValueError):
        a = None
    ok = (a is not None and a.dtype != object and a.dtype != bool and not np.iscomplexobj(a)
          and np.issubdtype(a.dtype, np.number))
    if not ok:
        raise TypeError(f"t must be a time or an array of times [s], got {type(t).__name__} "
                        f"{t!r}"[:200])
    a = a.astype(float)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"t must be finite [s], got {t!r}"[:200])
    return a


def _finite(r: np.ndarray, t: np.ndarray, what: str):
    """``r`` as a float (0-d) or an array, if finite; ValueError naming the first time [s] at
    which ``what`` (the phase ``f t``) left the float range."""
    if not np.all(np.isfinite(r)):
        bad = float(np.asarray(t).ravel()[int(np.argmax(~np.isfinite(np.ravel(r))))])
        raise ValueError(f"t={bad!r} s is too large for this reference: {what} leaves the float "
                         f"range [s]")
    return float(r) if r.ndim == 0 else r


def _sequence(x, name: str) -> tuple:
    """``x`` as a tuple; TypeError naming it for a string, a scalar or a 0-d array."""
    if isinstance(x, (str, bytes)) or not isinstance(x, Iterable):
        raise TypeError(f"{name} must be a sequence of numbers, got {type(x).__name__} {x!r}")
    try:
        return tuple(x)
    except TypeError:  # a 0-d array is Iterable but does not iterate
        raise TypeError(f"{name} must be a sequence of numbers, got {type(x).__name__} "
                        f"{x!r}") from None


class MultiSine:
    """``r(t) = amplitude * sum_i w_i sin(f_i t + phase_i) / sum_i |w_i|`` [m], peak <= amplitude.

    Two or more frequencies excite all four parameters of the second-order model (persistent
    excitation of order 4).

    Parameters
    ----------
    amplitude : float, optional
        Peak bound [m], > 0.
    frequencies : sequence of float, optional
        Angular frequencies [rad/s], > 0.
    weights : sequence of float, optional
        Weight [1] of each frequency, not all zero.
    phases : sequence of float or None, optional
        Phase [rad] of each frequency; None for zeros.
    offset : float, optional
        Constant added [m].

    Attributes
    ----------
    peak : float
        Amplitude used to normalise errors [m].

    Raises
    ------
    TypeError, ValueError
        For bad values or lengths that differ.

    Examples
    --------
    >>> r = MultiSine()
    >>> r.peak, round(float(r(1.0)), 9)
    (0.0001, 6.8432e-05)
    """

    def __init__(self, amplitude: float = 1e-4, frequencies: Sequence[float] = (0.5, 1.7),
                 weights: Sequence[float] = (0.6, 0.4), phases: Sequence[float] | None = None,
                 offset: float = 0.0) -> None:
        self.amplitude = check_float(amplitude, "amplitude", "m", positive=True)
        self.frequencies = tuple(check_float(f, "frequency", "rad/s", positive=True)
                                 for f in _sequence(frequencies, "frequencies"))
        self.weights = tuple(check_float(w, "weight", "1") for w in _sequence(weights, "weights"))
        if len(self.weights) != len(self.frequencies) or not self.frequencies:
            raise ValueError(f"weights ({len(self.weights)}) and frequencies "
                             f"({len(self.frequencies)}) must have one equal, non-zero length")
        if not any(self.weights):
            raise ValueError(f"weights must not all be zero, got {self.weights}")
        self.phases = (tuple(0.0 for _ in self.frequencies) if phases is None
                       else tuple(check_float(p, "phase", "rad") for p in _sequence(phases, "phases")))
        if len(self.phases) != len(self.frequencies):
            raise ValueError(f"phases ({len(self.phases)}) must have the length of frequencies "
                             f"({len(self.frequencies)})")
        self.offset = check_float(offset, "offset", "m")
        self._norm = sum(abs(w) for w in self.weights)

    def __call__(self, t):
        t = _times(t)
        out = np.zeros_like(t)
        with np.errstate(over="ignore", invalid="ignore"):
            for w, f, ph in zip(self.weights, self.frequencies, self.phases):
                out = out + w * np.sin(f * t + ph)
            r = self.offset + self.amplitude * out / self._norm
        return _finite(r, t, "the phase f t")

    @property
    def peak(self) -> float:
        """Amplitude used to normalise errors [m]."""
        return self.amplitude + abs(self.offset)

    def __repr__(self):
        return (f"MultiSine(amplitude={self.amplitude}, frequencies={self.frequencies}, "
                f"weights={self.weights})")


class SquareWave:
    """Square wave of ``amplitude`` [m] and ``period`` [s], edges smoothed over ``rise`` [s].

    Parameters
    ----------
    amplitude : float, optional
        Peak [m], > 0.
    period : float, optional
        Period [s], > 0.
    rise : float, optional
        Time scale of the smoothed edges [s], > 0.

    Attributes
    ----------
    peak : float
        Amplitude used to normalise errors [m].

    Raises
    ------
    TypeError, ValueError
        For a value that is not finite and > 0.

    Examples
    --------
    >>> r = SquareWave(period=10.0)
    >>> round(float(r(2.5)) * 1e4, 6), round(float(r(7.5)) * 1e4, 6)
    (1.0, -1.0)
    """

    def __init__(self, amplitude: float = 1e-4, period: float = 10.0, rise: float = 0.2) -> None:
        self.amplitude = check_float(amplitude, "amplitude", "m", positive=True)
        self.period = check_float(period, "period", "s", positive=True)
        self.rise = check_float(rise, "rise", "s", positive=True)

    def __call__(self, t):
        t = _times(t)
        with np.errstate(over="ignore", invalid="ignore"):
            r = self.amplitude * np.tanh(np.sin(2 * np.pi * t / self.period) * self.period
                                         / (np.pi * self.rise))
        return _finite(r, t, "the phase 2 pi t / period")

    @property
    def peak(self) -> float:
        return self.amplitude

    def __repr__(self):
        return f"SquareWave(amplitude={self.amplitude}, period={self.period})"


class ConstantReference:
    """Constant set point ``value`` [m] after a smooth start over ``rise`` [s].

    Parameters
    ----------
    value : float, optional
        Set point [m].
    rise : float, optional
        Time constant of the start [s], > 0.

    Attributes
    ----------
    peak : float
        ``|value|`` [m], used to normalise errors.

    Raises
    ------
    TypeError, ValueError
        For a bad value.

    Examples
    --------
    >>> r = ConstantReference(1e-4, rise=1.0)
    >>> r.peak, round(float(r(20.0)) * 1e4, 6)
    (0.0001, 1.0)
    """

    def __init__(self, value: float = 1e-4, rise: float = 1.0) -> None:
        self.value = check_float(value, "value", "m")
        self.rise = check_float(rise, "rise", "s", positive=True)

    def __call__(self, t):
        t = _times(t)
        with np.errstate(over="ignore", under="ignore"):
            r = self.value * (1.0 - np.exp(-np.clip(t, 0.0, None) / self.rise))
        return _finite(r, t, "t / rise")

    @property
    def peak(self) -> float:
        return abs(self.value)

    def __repr__(self):
        return f"ConstantReference(value={self.value})"


def paper_reference(amplitude: float = 1e-4) -> MultiSine:
    """The default reference: two sines (0.5 and 1.7 rad/s) of peak ``amplitude`` [m] (0.1 mm).

    Parameters
    ----------
    amplitude : float, optional
        Peak bound [m], > 0.

    Returns
    -------
    MultiSine
        The reference.

    Examples
    --------
    >>> paper_reference().frequencies
    (0.5, 1.7)
    """
    return MultiSine(amplitude=amplitude)

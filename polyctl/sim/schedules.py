"""Parameter schedules ``t -> ActuatorParams``: how the true plant changes in time.

Every schedule is a small picklable object (so that scenarios travel to worker processes) with
``__call__(t)`` returning :class:`~polyctl.params.ActuatorParams` and ``change_times``, the instants
[s] at which a change begins (used by the metrics). Only D, R, C and Cm may change (``h`` and
``delta`` fix the modal basis of the plant).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

from .._validate import check_float
from ..model.params import ActuatorParams

__all__ = ["is_piecewise_constant", "Schedule", "Constant", "StepChange", "Steps", "LinearDrift",
           "CHANGEABLE"]

#: Fields a schedule may change.
CHANGEABLE = ("D", "R", "C", "Cm")


def _check_factors(factors, where: str) -> dict:
    if not isinstance(factors, Mapping):
        raise TypeError(f"{where}: factors must be a mapping such as {{'D': 0.8}}, got "
                        f"{type(factors).__name__} {factors!r}")
    if not factors:
        raise ValueError(f"{where}: no factors given; e.g. {{'D': 0.8}}")
    out = {}
    for k, v in factors.items():
        if k not in CHANGEABLE:
            raise ValueError(f"{where}: cannot change {k!r}; changeable fields: {list(CHANGEABLE)}")
        out[str(k)] = check_float(v, f"{where} factor for {k}", "1", positive=True)
    return out


def _check_time(t) -> float:
    """``t`` [s] as a float; NaN or inf is refused (a schedule is read at finite times only)."""
    try:
        v = float(t)
    except (TypeError, ValueError):
        raise TypeError(f"t must be a real number [s], got {type(t).__name__} {t!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"t must be finite [s], got {t!r}")
    return v


class Schedule:
    """Base class: the nominal parameters held for all time."""

    change_times: tuple = ()

    def __init__(self, nominal: ActuatorParams):
        if not isinstance(nominal, ActuatorParams):
            raise TypeError(f"nominal must be an ActuatorParams, got {type(nominal).__name__}")
        self.nominal = nominal

    def __call__(self, t: float) -> ActuatorParams:
        _check_time(t)
        return self.nominal

    def __repr__(self):
        return f"{type(self).__name__}()"


class Constant(Schedule):
    """No change."""


class Steps(Schedule):
    """Piecewise-constant changes: ``[(t1, {"D": 0.8}), (t2, {"R": 1.5, "D": 0.8}), ...]``.

    Factors multiply the *nominal* values and hold from ``t_i`` until the next change.
    """

    def __init__(self, nominal: ActuatorParams, changes):
        super().__init__(nominal)
        if isinstance(changes, (str, bytes, Mapping)) or not isinstance(changes, Iterable):
            raise TypeError(f"changes must be a sequence of (time [s], factors) pairs, got "
                            f"{type(changes).__name__} {changes!r}")
        checked = []
        for item in changes:
            if isinstance(item, (str, bytes)) or not isinstance(item, Sequence) or len(item) != 2:
                raise TypeError(f"each change must be a pair (time [s], factors), got {item!r}")
            t, f = item
            t = check_float(t, "change time", "s", nonnegative=True)
            checked.append((t, _check_factors(f, f"change at t={t}")))
        if not checked:
            raise ValueError("changes is empty; use Constant (or schedule=None) for no change")
        changes = sorted(checked, key=lambda c: c[0])
        times = [t for t, _ in changes]
        for a, b in zip(times, times[1:]):
            if a == b:
                raise ValueError(f"two changes at t={a!r} s; merge their factors into one")
        self.changes = tuple(changes)
        self.change_times = tuple(t for t, _ in changes)
        self._levels = tuple(nominal.scaled(**f) for _, f in changes)

    def __call__(self, t: float) -> ActuatorParams:
        t = _check_time(t)
        out = self.nominal
        for tc, level in zip(self.change_times, self._levels):
            if t >= tc:
                out = level
            else:
                break
        return out

    def __repr__(self):
        return f"{type(self).__name__}({list(self.changes)})"


class StepChange(Steps):
    """One change at ``at`` [s]: ``StepChange(p, at=10.0, D=0.8)`` is the paper's case."""

    def __init__(self, nominal: ActuatorParams, at: float, **factors):
        if not factors:
            raise ValueError("StepChange needs at least one factor, e.g. D=0.8")
        super().__init__(nominal, [(at, factors)])


class LinearDrift(Schedule):
    """Factors moving linearly from 1 at ``t_start`` to the given values at ``t_end`` [s], then held.

    ``LinearDrift(p, 0.0, 600.0, R=1.5, C=0.7, Cm=0.8, D=0.7)`` mimics solvent evaporation in air
    (resistance up, capacitance, gain and diffusion down).
    """

    def __init__(self, nominal: ActuatorParams, t_start: float, t_end: float, **final_factors):
        super().__init__(nominal)
        self.t_start = check_float(t_start, "t_start", "s", nonnegative=True)
        self.t_end = check_float(t_end, "t_end", "s", positive=True)
        if self.t_end <= self.t_start:
            raise ValueError(f"t_end={t_end!r} must exceed t_start={t_start!r} [s]")
        self.final = _check_factors(final_factors, "LinearDrift")
        self.change_times = (self.t_start,)

    def factors(self, t: float) -> dict:
        frac = min(1.0, max(0.0, (t - self.t_start) / (self.t_end - self.t_start)))
        return {k: 1.0 + frac * (v - 1.0) for k, v in self.final.items()}

    def __call__(self, t: float) -> ActuatorParams:
        t = _check_time(t)
        if t <= self.t_start:
            return self.nominal
        return self.nominal.scaled(**self.factors(t))

    def __repr__(self):
        return f"LinearDrift({self.t_start}, {self.t_end}, {self.final})"


def is_piecewise_constant(schedule) -> bool:
    """True for schedules known to change only at their ``change_times`` (None, Constant, Steps).

    Any other schedule is treated as continuously varying: the engines resample it on a grid.
    """
    return schedule is None or type(schedule) in (Schedule, Constant) or isinstance(schedule, Steps)

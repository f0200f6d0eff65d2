"""Closed-loop scenarios: plant, how it changes, reference, noise, regulator settings."""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from dataclasses import dataclass

import numpy as np

from .._validate import check_float, check_int, check_sample_time
from ..model.params import ActuatorParams
from ..model.plant import mode_count_for_accuracy
from ..regulator.settings import STRSettings
from .references import paper_reference
from .schedules import SCHEDULE_DT, held_schedule

__all__ = ["Scenario", "check_scenario"]


def check_scenario(scenario, name: str = "scenario"):
    """``scenario`` if it is a :class:`Scenario`, else TypeError naming the argument."""
    if not isinstance(scenario, Scenario):
        raise TypeError(f"{name} must be a polyctl.Scenario, got {type(scenario).__name__}")
    return scenario


@dataclass(frozen=True)
class Scenario:
    """One closed-loop experiment.

    Parameters
    ----------
    params : ActuatorParams
        Nominal plant (the controller's design point and the plant at ``t = 0``).
    t_end : float
        Duration [s].
    schedule : callable ``t -> ActuatorParams``, optional
        The plant's true parameters at time ``t``; None keeps ``params``. Schedules from
        :mod:`polyctl.schedules` expose ``change_times`` for the metrics.
    reference : callable ``t -> float``, optional
        Reference displacement [m]; None is :func:`polyctl.references.paper_reference`.
    noise_std : float
        Standard deviation [m] of white measurement noise on ``y``, sampled every ``noise_dt``.
    seed : int
        Seed of the noise.
    settings : STRSettings, optional
        Regulator settings; None is ``STRSettings.default(params)``.
    n_modes : int, optional
        Diffusion modes of the plant; None is the fewest within 1% of the exact model over
        0.01-100 rad/s.
    dt : float
        Sample time [s] of the sampled engine and of the output grid of the interconnect engine.
    noise_dt : float
        Spacing [s] of the noise samples (linearly interpolated).
    name : str
        Shown in figures, tables and error messages.
    schedule_dt : float
        Period [s] at which a continuously varying schedule is sampled: every engine and the
        oracle see the plant of :attr:`plant_schedule` (:class:`~polyctl.sim.schedules.HeldSchedule`:
        holds of this length, each at the parameters of its middle). Piecewise-constant schedules
        are used as they are.
    """

    params: ActuatorParams
    t_end: float = 30.0
    schedule: object = None
    reference: object = None
    noise_std: float = 0.0
    seed: int = 0
    settings: STRSettings | None = None
    n_modes: int | None = None
    dt: float = 1e-2
    noise_dt: float = 1e-2
    name: str = ""
    schedule_dt: float = SCHEDULE_DT

    def __post_init__(self):
        if not isinstance(self.params, ActuatorParams):
            raise TypeError(f"params must be an ActuatorParams, got {type(self.params).__name__}")
        t_end = check_float(self.t_end, "t_end", "s", positive=True)
        object.__setattr__(self, "t_end", t_end)
        object.__setattr__(self, "noise_std",
                           check_float(self.noise_std, "noise_std", "m", nonnegative=True))
        if isinstance(self.seed, bool) or not isinstance(self.seed, numbers.Integral):
            raise TypeError(f"seed must be an integer, got {type(self.seed).__name__} "
                            f"{self.seed!r}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0 (numpy.random.default_rng), got {self.seed!r}")
        dt = check_float(self.dt, "dt", "s", positive=True)
        object.__setattr__(self, "dt", dt)
        check_sample_time(dt, t_end)
        noise_dt = check_float(self.noise_dt, "noise_dt", "s", positive=True)
        object.__setattr__(self, "noise_dt", noise_dt)
        if noise_dt > t_end:
            raise ValueError(f"noise_dt={noise_dt!r} s must be at most t_end={t_end!r} s")
        if self.n_modes is not None:
            check_int(self.n_modes, "n_modes", 1, 400)
        if self.settings is not None and not isinstance(self.settings, STRSettings):
            raise TypeError(f"settings must be an STRSettings, got {type(self.settings).__name__}")
        schedule_dt = check_float(self.schedule_dt, "schedule_dt", "s", positive=True)
        object.__setattr__(self, "schedule_dt", schedule_dt)
        if not isinstance(self.name, str):
            raise TypeError(f"name must be a str, got {type(self.name).__name__} {self.name!r}")
        if self.schedule is not None:
            check_schedule(self.schedule, self.params, self.check_times(
                getattr(self.schedule, "change_times", ())))
        if self.reference is not None:
            check_reference(self.reference, self.check_times())
            if not self.reference_amplitude > 0:
                raise ValueError("reference has zero amplitude [m]: the errors are reported relative "
                                 "to it; give a reference with a nonzero peak")

    def check_times(self, extra=()) -> np.ndarray:
        """The instants [s] at which the schedule and the reference are checked before a run:
        :data:`N_CHECK` spread over ``[0, t_end]``, and each of ``extra`` and just after it."""
        t = set(np.linspace(0.0, self.t_end, N_CHECK).tolist())
        try:
            extra = tuple(extra)
        except TypeError:
            raise TypeError(f"schedule.change_times must be a sequence of times [s], got "
                            f"{extra!r}") from None
        for x in extra:
            try:
                x = float(x)
            except (TypeError, ValueError):
                raise TypeError(f"schedule.change_times must hold times [s], got {x!r}") from None
            if not math.isfinite(x) or x < 0:
                raise ValueError(f"schedule.change_times must be finite and >= 0 [s], got {x!r}")
            if x <= self.t_end:
                t.update((x, min(self.t_end, x + 1e-9 * max(1.0, x))))
        return np.array(sorted(t))

    # -- resolved pieces ------------------------------------------------------------------------
    @property
    def reference_fn(self):
        return self.reference if self.reference is not None else paper_reference()

    @property
    def str_settings(self) -> STRSettings:
        return self.settings if self.settings is not None else _default_settings(self.params)

    @property
    def plant_modes(self) -> int:
        if self.n_modes is not None:
            return self.n_modes
        return _default_modes(self.params)

    @property
    def change_times(self) -> tuple:
        return tuple(getattr(self.schedule, "change_times", ())) if self.schedule else ()

    def params_at(self, t: float) -> ActuatorParams:
        """The plant's true parameters at ``t`` [s] (checked: an ActuatorParams)."""
        if self.schedule is None:
            return self.params
        p = self.schedule(t)
        if not isinstance(p, ActuatorParams):
            raise TypeError(f"schedule({t!r}) must return an ActuatorParams, got "
                            f"{type(p).__name__} {p!r}")
        return p

    @functools.cached_property
    def plant_schedule(self):
        """The schedule every engine and the oracle run: None, a piecewise-constant schedule as it
        is, or the :class:`~polyctl.sim.schedules.HeldSchedule` of a continuously varying one
        (period :attr:`schedule_dt`)."""
        return held_schedule(self.schedule, self.params, self.t_end, self.schedule_dt)

    def plant_levels(self, t) -> tuple[np.ndarray, list]:
        """``(index, levels)``: the plant parameters the engines use on each sample interval
        ``[t[k], t[k+1])`` of the grid ``t`` [s] are ``levels[index[k]]``."""
        t = np.asarray(t, float)
        sched = self.plant_schedule
        if sched is None:
            return np.zeros(t.shape, int), [self.params]
        if hasattr(sched, "level_index"):
            return sched.level_index(t), list(sched.levels)
        starts = np.array([0.0, *sorted(x for x in self.change_times if x > 0)])
        # a sample within 1e-9 dt before a change counts as at it (rounding of k dt)
        idx = np.clip(np.searchsorted(starts, t + 1e-9 * self.dt, side="right") - 1, 0,
                      starts.size - 1)
        levels = [self.params_at(float(x)) for x in starts]
        return idx, levels

    def dc_gain_samples(self, t) -> np.ndarray:
        """The engines' plant DC gain ``Cm C (1 + h/delta)`` [m/V] at the times ``t`` [s]."""
        idx, levels = self.plant_levels(t)
        return np.array([p.dc_gain for p in levels])[idx]

    @property
    def reference_amplitude(self) -> float:
        """Amplitude [m] used to normalise the errors: ``reference.peak`` or ``max |r|``."""
        ref = self.reference_fn
        peak = getattr(ref, "peak", None)
        if peak is None:
            tt = np.linspace(0.0, self.t_end, 2001)
            peak = float(np.nanmax(np.abs(np.asarray(ref(tt) if _vectorised(ref) else
                                                  [ref(t) for t in tt], float))))
        return float(peak)

    def reference_samples(self, t: np.ndarray) -> np.ndarray:
        """``r`` [m] on the grid ``t`` [s], checked real and finite at every sample."""
        t = np.asarray(t, float)
        ref = self.reference_fn
        r = None
        if _vectorised(ref):
            try:
                r = np.asarray(ref(t), float)
            except (TypeError, ValueError):
                r = None
        if r is None or r.shape != t.shape:
            r = np.array([_reference_value(ref, x) for x in t.ravel()]).reshape(t.shape)
        if not np.all(np.isfinite(r)):
            i = int(np.nonzero(~np.isfinite(r.ravel()))[0][0])
            raise ValueError(f"reference returned {float(r.ravel()[i])!r} at "
                             f"t={float(t.ravel()[i])!r} s; it must be finite [m]")
        return r

    def noise_samples(self) -> tuple[np.ndarray, np.ndarray]:
        """``(t_noise, n)``: the seeded noise on its own grid [s], [m]."""
        tn = np.arange(0.0, self.t_end + 2 * self.noise_dt, self.noise_dt)
        if self.noise_std == 0:
            return tn, np.zeros_like(tn)
        rng = np.random.default_rng(self.seed)
        return tn, self.noise_std * rng.standard_normal(tn.size)

    def input_samples(self, t) -> tuple[np.ndarray, np.ndarray]:
        """``(r, noise)`` [m] on the grid ``t`` [s]: the reference (checked finite) and the seeded
        noise interpolated linearly from its own grid (:meth:`noise_samples`); every engine
        prepares its inputs here."""
        t = np.asarray(t, float)
        tn, n = self.noise_samples()
        return self.reference_samples(t), np.interp(t, tn, n)

    def replace(self, **changes) -> Scenario:
        return dataclasses.replace(self, **changes)


#: Instants spread over a run at which a schedule and a reference are checked before it starts.
N_CHECK = 17


def check_schedule(schedule, params: ActuatorParams, times) -> None:
    """``schedule(t)`` must return an :class:`ActuatorParams` with the nominal ``h`` and ``delta``
    at each of ``times`` [s]; TypeError or ValueError naming the time and the value otherwise."""
    if not callable(schedule):
        raise TypeError(f"schedule must be a callable t -> ActuatorParams, got "
                        f"{type(schedule).__name__} {schedule!r}")
    for t in times:
        t = float(t)
        p = schedule(t)
        if not isinstance(p, ActuatorParams):
            raise TypeError(f"schedule({t!r}) must return an ActuatorParams, got "
                            f"{type(p).__name__} {p!r}")
        for f in ("h", "delta"):
            if not math.isclose(getattr(p, f), getattr(params, f), rel_tol=1e-12):
                raise ValueError(f"schedule({t!r}) changes {f} ({getattr(p, f)!r} m != "
                                 f"{getattr(params, f)!r} m); only D, R, C, Cm may change")


def _reference_value(ref, t: float) -> float:
    t = float(t)
    v = ref(t)
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (numbers.Real, np.ndarray)):
        raise TypeError(f"reference({t!r}) must return a float [m], got {type(v).__name__} {v!r}")
    if isinstance(v, np.ndarray):
        if v.size != 1 or not np.issubdtype(v.dtype, np.number) or np.iscomplexobj(v):
            raise TypeError(f"reference({t!r}) must return one float [m], got {v!r}")
        v = v.reshape(())[()]
    return float(v)


def check_reference(reference, times) -> None:
    """``reference(t)`` must return one finite real number [m] at each of ``times`` [s], and the
    same values when called with the array of those times (if it accepts arrays)."""
    if not callable(reference):
        raise TypeError(f"reference must be a callable t -> float [m], got "
                        f"{type(reference).__name__} {reference!r}")
    times = np.asarray(times, float)
    vals = np.array([_reference_value(reference, t) for t in times])
    bad = ~np.isfinite(vals)
    if bad.any():
        i = int(np.nonzero(bad)[0][0])
        raise ValueError(f"reference({float(times[i])!r}) returned {float(vals[i])!r}; it must "
                         f"be finite [m]")
    if _vectorised(reference):
        arr = np.asarray(reference(times), float)
        # 1e-9 relative (and of the largest value): vectorised and scalar maths differ by ulps
        tol = 1e-9 * float(np.max(np.abs(vals), initial=0.0))
        if arr.shape == times.shape and not np.allclose(arr, vals, rtol=1e-9, atol=tol):
            i = int(np.argmax(np.abs(arr - vals)))
            raise ValueError(f"reference gives {float(arr[i])!r} m at t={float(times[i])!r} s for "
                             f"an array of times but {float(vals[i])!r} m for the scalar; make both "
                             f"agree")


@functools.lru_cache(maxsize=4096)
def _default_settings(p: ActuatorParams) -> STRSettings:
    return STRSettings.default(p)


@functools.lru_cache(maxsize=4096)
def _default_modes(p: ActuatorParams) -> int:
    return mode_count_for_accuracy(p, 0.01)


def _vectorised(ref) -> bool:
    try:
        out = np.asarray(ref(np.array([0.0, 0.5])), float)
    except Exception:
        return False
    return out.shape == (2,)

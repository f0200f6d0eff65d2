"""Closed-loop scenarios: plant, how it changes, reference, noise, regulator settings."""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from collections.abc import Iterable
from dataclasses import dataclass

import control as ct
import numpy as np
from numpy.typing import ArrayLike

from .._validate import check_float, check_int, check_sample_time, check_str
from ..model.hysteresis import Hysteresis
from ..model.large_signal import LargeSignalActuator
from ..model.params import ActuatorParams
from ..model.plant import mode_count_for_accuracy
from ..model.reduction import reduced_coefficients_batch
from ..regulator import physical as phys
from ..regulator.blocks import PHYSICAL_CONTROLLERS
from ..regulator.digital import Y_MAX_SCALED
from ..regulator.physical import PhysicalSettings
from ..regulator.settings import STRSettings
from ..regulator.settings import reference_model as _reference_model_tf
from .plants import (
    ExtraDynamics,
    HysteresisPlant,
    LargeSignalPlant,
    ModalActuatorPlant,
    check_user_plant,
    parameter_series,
    sampled_user_plant,
)
from .references import paper_reference
from .schedules import SCHEDULE_DT, held_schedule, is_piecewise_constant

__all__ = ["Scenario", "check_scenario", "physical_settings", "parameter_series", "MAX_SAMPLES",
           "BYTES_PER_SAMPLE", "MODE_RTOL",
           "MAX_DEFAULT_MODES", "prepare_level_reductions"]

#: Most samples a scenario may ask for, on each of its grids: the engines' ``t_end/dt + 1``, the
#: noise's ``t_end/noise_dt + 2`` and the holds ``t_end/schedule_dt`` of a drifting schedule.
#: Checked when the scenario is made (and by the engines for a ``dt=`` option), before any array
#: exists: ``Scenario(p, t_end=2, dt=1e-9)`` is a ValueError saying so, not 14.9 GiB asked of numpy.
#: 10**7 samples are about 2.6 GiB for one run of the sampled engine (:data:`BYTES_PER_SAMPLE`).
#: ``Scenario(max_samples=...)`` raises it for one scenario; setting this module attribute raises it
#: for the scenarios made afterwards.
MAX_SAMPLES = 10_000_000

#: Memory [bytes] one run of the sampled engine takes per sample at its peak (measured with
#: ``tracemalloc`` on 10**6 samples of the paper scenario: 280): the recorded signals, the inputs,
#: the result's arrays. Used for the estimate in the messages (:meth:`Scenario.memory_estimate`).
BYTES_PER_SAMPLE = 280

#: Accuracy [1] of the default plant: the fewest modes within 1% of the exact model over
#: 0.01-100 rad/s (:func:`polyctl.model.plant.mode_count_for_accuracy`).
MODE_RTOL = 0.01

#: Most modes of the default plant (and of ``n_modes``): a scenario whose parameters need more is
#: refused when it is made.
MAX_DEFAULT_MODES = 400


def check_scenario(scenario: object, name: str = "scenario") -> Scenario:
    """``scenario`` if it is a :class:`Scenario`, else TypeError naming the argument.

    Parameters
    ----------
    scenario : object
        The argument.
    name : str, optional
        Its name in messages.

    Returns
    -------
    Scenario
        ``scenario``.

    Raises
    ------
    TypeError
        If it is not a :class:`Scenario`.

    Examples
    --------
    >>> check_scenario(1.0)
    Traceback (most recent call last):
    ...
    TypeError: scenario must be a polyctl.Scenario, got float
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"{name} must be a polyctl.Scenario, got {type(scenario).__name__}")
    return scenario


@dataclass(frozen=True)
class Scenario:
    """One closed-loop experiment.

    Parameters
    ----------
    params : ActuatorParams or LargeSignalActuator, optional
        Nominal actuator (the controller's design point and the plant at ``t = 0``). Give this
        or ``plant``. A :class:`~polyctl.model.large_signal.LargeSignalActuator` is the plant
        itself (its level a state, its parameters following the level): it is kept as
        :attr:`large_signal` and ``params`` becomes its linearisation at rest (the design
        point); it runs on the ``"digital"`` and ``"interconnect"`` engines, without
        ``schedule``.
    t_end : float
        Duration [s].
    schedule : callable ``t -> ActuatorParams``, optional
        The plant's true parameters at time ``t``; None keeps ``params``. Schedules from
        :mod:`polyctl.schedules` expose ``change_times`` for the metrics.
    reference : callable ``t -> float``, optional
        Reference displacement [m]; None is :func:`polyctl.references.paper_reference` (with
        ``plant=``: of peak ``|G(0)|`` times one input unit, 1 where the DC gain is infinite).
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
    max_samples : int, optional
        Most samples on each grid of the run (see :data:`MAX_SAMPLES`, the default when None).
    outlier_fraction : float
        Share [1] of the noise samples that are outliers (a faulty sensor), in ``[0, 1)``.
    outlier_size : float
        Largest outlier [m]: each is of magnitude uniform in ``[outlier_size/5, outlier_size]``
        with a random sign, added to the noise (seeded by ``seed`` apart from the Gaussian noise,
        which stays as it is without outliers).
    physical : PhysicalSettings, optional
        Settings of the physical-model controllers (``"physical"``, ...); None derives them from
        ``params`` and ``settings`` (:func:`polyctl.sim.physical_loop.physical_settings`).
    plant : control.InputOutputSystem, optional
        Your own SISO plant instead of ``params``: a python-control
        :class:`~control.TransferFunction` or :class:`~control.StateSpace` (continuous, sampled
        exactly; or discrete at the loop's sample time) or a continuous-time
        :class:`~control.NonlinearIOSystem` (integrated over each sample), input the voltage
        [V], output the displacement [m] (any consistent units), strictly proper. It runs on the
        ``"digital"`` engine (any controller) and, if continuous and LTI, on
        ``"interconnect"`` and ``"sampled"`` (``"str"``, ``"fixed"``); ``schedule``,
        ``n_modes`` and ``physical`` are the actuator's and refused with it. The named
        ``"str"`` and ``"fixed"`` controllers use ``settings``, or
        :meth:`STRSettings.for_plant` of the plant itself when it is of order 1 or 2 with
        relative degree one (a design at the true plant: give a design model of your own in
        ``settings`` to see adaptation).
    mechanics : control.TransferFunction or control.StateSpace, optional
        Continuous-time SISO LTI system in series after the actuator's displacement: the
        bender's modes, a viscoelastic creep model (its DC gain as given). Its output is the
        true displacement the metrics judge.
    sensor : control.TransferFunction or control.StateSpace, optional
        Continuous-time SISO LTI system on the measured signal only (a laser or LVDT's
        bandwidth); the noise is added after it.
    delay : float
        Transport delay [s] of the voltage, >= 0. The digital and the sampled engine run it
        exactly and need a whole number of samples (else a ValueError says so); the interconnect
        engine uses a Pade approximant of order :data:`polyctl.sim.loops.PADE_ORDER` (6). The
        sampled engine folds the mechanics, the sensor and the delay into its exact linear
        block.
    large_signal : LargeSignalActuator, optional
        Set from ``params`` (see there); given with ``params`` it must be its linearisation at
        rest (as :meth:`replace` passes them).
    hysteresis : Hysteresis, optional
        A :class:`~polyctl.model.hysteresis.Hysteresis` element between the actuator's
        hysteresis-free displacement and its displacement (before ``mechanics``). It runs on the
        ``"digital"`` engine (with ``mechanics``, ``sensor`` and ``delay``:
        :class:`~polyctl.sim.plants.HysteresisPlant`) and on the ``"interconnect"``
        engine (the actuator, with a schedule that keeps ``Cm``, a large-signal actuator, or
        a continuous LTI plant of your own); the sampled engine runs it in the digital engine's loop
        (:class:`~polyctl.sim.engines.SampledEngine`).

    Attributes
    ----------
    reference_fn : callable
        The reference ``t -> r`` [m] the run uses (``reference`` or the default).
    str_settings : STRSettings
        The regulator settings the run uses (``settings`` or the default).
    plant_modes : int
        Diffusion modes of the plant (``n_modes`` or the default).
    change_times : tuple of float
        Times [s] of the plant's changes, for the metrics.

    Raises
    ------
    TypeError, ValueError
        Naming the field, its unit and the value, before any work. In particular (all decided
        here, in well under a second, so that no run starts that cannot finish):

        - a run longer than :attr:`max_samples` samples on any of its grids (the message gives
          the count and :meth:`memory_estimate`), including ``t_end = 1e300``;
        - parameters whose default plant (``n_modes=None``) needs more than
          :data:`MAX_DEFAULT_MODES` modes to be within 1% of the exact model (D x 1e-3 or h x 100
          of Table 1): give ``n_modes`` to accept a coarser plant;
        - a reference beyond the regulator's range, ``Y_MAX_SCALED`` (10**6) output scales
          ``settings.y_scale`` either way (0.1 nm to 100 m on Table 1): its signals would
          overflow or underflow in the loop;
        - a reference or schedule that fails at the check times (:meth:`check_times`).

    Notes
    -----
    Whether a plant is too fast for the sample time is the sampled engines' rule, checked when
    they start (:func:`polyctl.sim.engines.check_sampling`): the continuous engine has no such
    limit.

    Examples
    --------
    >>> sc = Scenario(pc.ActuatorParams.paper(), t_end=2.0, name="short")
    >>> sc.plant_modes, sc.sample_counts()["samples"]
    (11, 201.0)
    """

    params: ActuatorParams | None = None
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
    max_samples: int | None = None
    outlier_fraction: float = 0.0
    outlier_size: float = 0.0
    physical: PhysicalSettings | None = None
    plant: object = None
    mechanics: object = None
    sensor: object = None
    delay: float = 0.0
    large_signal: object = None
    hysteresis: object = None

    def __post_init__(self):
        self._check_lab_plant()
        object.__setattr__(self, "delay", check_float(self.delay, "delay", "s", nonnegative=True))
        ExtraDynamics(self.mechanics, self.sensor)  # checks both, naming them
        if self.plant is not None:
            if self.params is not None:
                raise ValueError("give params (the actuator) or plant (your own python-control "
                                 "plant), not both")
            check_user_plant(self.plant, "plant")
            for key in ("schedule", "n_modes", "physical"):
                if getattr(self, key) is not None:
                    raise ValueError(f"{key} describes the actuator's model; a scenario with "
                                     f"plant= has none (give a changing plant as a "
                                     f"NonlinearIOSystem)")
        elif not isinstance(self.params, ActuatorParams):
            raise TypeError(f"params must be an ActuatorParams (or give plant=, a python-control "
                            f"system), got {type(self.params).__name__}")
        t_end = check_float(self.t_end, "t_end", "s", positive=True)
        object.__setattr__(self, "t_end", t_end)
        object.__setattr__(self, "noise_std",
                           check_float(self.noise_std, "noise_std", "m", nonnegative=True, span=True))
        object.__setattr__(self, "seed", check_int(self.seed, "seed", 0))  # default_rng: >= 0
        if self.max_samples is not None:
            object.__setattr__(self, "max_samples", check_int(self.max_samples, "max_samples", 1))
        raw_dt = self.dt  # for check_sample_time's message on a float32
        dt = check_float(self.dt, "dt", "s", positive=True)
        object.__setattr__(self, "dt", dt)
        noise_dt = check_float(self.noise_dt, "noise_dt", "s", positive=True)
        object.__setattr__(self, "noise_dt", noise_dt)
        frac = check_float(self.outlier_fraction, "outlier_fraction", "1", nonnegative=True)
        if frac >= 1.0:
            raise ValueError(f"outlier_fraction must be in [0, 1) [1], got "
                             f"{self.outlier_fraction!r}")
        object.__setattr__(self, "outlier_fraction", frac)
        size = check_float(self.outlier_size, "outlier_size", "m", nonnegative=True, span=True)
        object.__setattr__(self, "outlier_size", size)
        if frac > 0 and size == 0:
            raise ValueError(f"outlier_fraction={frac!r} needs outlier_size > 0 [m]")
        schedule_dt = check_float(self.schedule_dt, "schedule_dt", "s", positive=True)
        object.__setattr__(self, "schedule_dt", schedule_dt)
        self.check_size()  # before anything is rounded or allocated
        check_sample_time(raw_dt, t_end)
        if noise_dt > t_end:
            raise ValueError(f"noise_dt={noise_dt!r} s must be at most t_end={t_end!r} s")
        check_str(self.name, "name")
        if self.physical is not None and not isinstance(self.physical, PhysicalSettings):
            raise TypeError(f"physical must be a PhysicalSettings, got "
                            f"{type(self.physical).__name__}")
        if self.settings is not None and not isinstance(self.settings, STRSettings):
            raise TypeError(f"settings must be an STRSettings, got {type(self.settings).__name__}")
        if self.n_modes is not None:
            object.__setattr__(self, "n_modes",
                               check_int(self.n_modes, "n_modes", 1, MAX_DEFAULT_MODES))
        elif self.plant is None:
            self._check_default_modes()
        if self.schedule is not None:
            check_schedule(self.schedule, self.params, self.check_times(
                getattr(self.schedule, "change_times", ())))
        if self.reference is not None:
            check_reference(self.reference, self.check_times())
            if not self.reference_amplitude > 0:
                raise ValueError("reference has zero amplitude [m]: the errors are reported relative "
                                 "to it; give a reference with a nonzero peak")
        self._check_reference_range()

    def _check_lab_plant(self) -> None:
        """``params`` given as a LargeSignalActuator moves to :attr:`large_signal`; the
        hysteresis element checked."""
        if isinstance(self.params, LargeSignalActuator):
            object.__setattr__(self, "large_signal", self.params)
            object.__setattr__(self, "params", self.params.params)
        elif self.large_signal is not None:
            if not isinstance(self.large_signal, LargeSignalActuator):
                raise TypeError(f"large_signal must be a LargeSignalActuator, got "
                                f"{type(self.large_signal).__name__}")
            if self.params != self.large_signal.params:
                raise ValueError("large_signal given with params that are not its linearisation "
                                 "at rest: give the LargeSignalActuator as params")
        if self.large_signal is not None and self.schedule is not None:
            raise ValueError("schedule: a large-signal actuator's parameters follow its redox "
                             "level (a state), not a schedule; give schedule=None")
        if self.hysteresis is not None and not isinstance(self.hysteresis, Hysteresis):
            raise TypeError(f"hysteresis must be a polyctl.model.Hysteresis, got "
                            f"{type(self.hysteresis).__name__}")

    # -- sizing, before any work ----------------------------------------------------------------
    @property
    def sample_limit(self) -> int:
        """Most samples on each grid: :attr:`max_samples`, or :data:`MAX_SAMPLES` when None."""
        return self.max_samples if self.max_samples is not None else MAX_SAMPLES

    def sample_counts(self, dt: float | None = None) -> dict:
        """Samples on each grid of a run at the sample time ``dt``.

        Parameters
        ----------
        dt : float or None, optional
            Sample time [s]; None for :attr:`dt`.

        Returns
        -------
        dict of str to float
            ``"samples"`` (``t_end/dt + 1``), ``"noise"`` (``t_end/noise_dt + 2``) and ``"holds"``
            (``t_end/schedule_dt``, 0 without a drifting schedule), as floats (``inf`` for an unbounded
            request).

        Examples
        --------
        >>> Scenario(pc.ActuatorParams.paper(), t_end=2.0).sample_counts()
        {'samples': 201.0, 'noise': 202.0, 'holds': 0.0}
        """
        dt = self.dt if dt is None else dt
        drifting = self.schedule is not None and not is_piecewise_constant(self.schedule)
        with np.errstate(over="ignore"):
            return {"samples": self.t_end / dt + 1.0,
                    "noise": self.t_end / self.noise_dt + 2.0,
                    "holds": self.t_end / self.schedule_dt if drifting else 0.0}

    def memory_estimate(self, dt: float | None = None) -> float:
        """Memory a run of the sampled engine at the sample time ``dt`` needs at its peak, an estimate.

        :data:`BYTES_PER_SAMPLE` per sample and 16 bytes per noise sample.

        Parameters
        ----------
        dt : float or None, optional
            Sample time [s]; None for :attr:`dt`.

        Returns
        -------
        float
            Memory [bytes].

        Examples
        --------
        >>> Scenario(pc.ActuatorParams.paper(), t_end=2.0).memory_estimate()
        59512.0
        """
        n = self.sample_counts(dt)
        return BYTES_PER_SAMPLE * n["samples"] + 16.0 * n["noise"]

    def check_size(self, dt: float | None = None) -> None:
        """Refuse a run at the sample time ``dt`` with more than :attr:`sample_limit` samples on a grid.

        Parameters
        ----------
        dt : float or None, optional
            Sample time [s]; None for :attr:`dt`.

        Raises
        ------
        ValueError
            Giving the counts, the memory and how to raise the limit.

        Examples
        --------
        >>> sc = Scenario(pc.ActuatorParams.paper(), t_end=2.0)
        >>> sc.check_size()
        >>> sc.check_size(1e-9)
        Traceback (most recent call last):
        ...
        ValueError: ...
        """
        limit = self.sample_limit
        grids = {"samples": ("dt", self.dt if dt is None else dt),
                 "noise": ("noise_dt", self.noise_dt), "holds": ("schedule_dt", self.schedule_dt)}
        for key, n in self.sample_counts(dt).items():
            if n > limit:
                what, step = grids[key]
                mem = self.memory_estimate(dt)
                raise ValueError(
                    f"t_end={self.t_end!r} s at {what}={step!r} s asks for {n:.3g} samples "
                    f"(about {_bytes(mem)} for a run), more than max_samples={limit}: make t_end "
                    f"shorter or {what} longer, or raise the limit with Scenario(max_samples=...) "
                    f"(polyctl.sim.scenario.MAX_SAMPLES) if the machine has the memory")

    def _check_default_modes(self) -> None:
        try:
            _default_modes(self.params)
        except ValueError as exc:
            p = self.params
            raise ValueError(
                f"params: the default plant (n_modes=None) needs more than {MAX_DEFAULT_MODES} "
                f"diffusion modes to be within {MODE_RTOL:.0%} of the exact model over "
                f"0.01-100 rad/s for D={p.D!r} m^2/s, h={p.h!r} m (first diffusion pole "
                f"{p.diffusion_pole(0):.3g} rad/s, diffusion gain {p.diffusion_gain:.3g} 1/s; "
                f"{exc}). Give n_modes (at most {MAX_DEFAULT_MODES}) to accept a coarser "
                f"plant") from None

    def _check_reference_range(self) -> None:
        """The reference within ``Y_MAX_SCALED`` output scales of the regulator either way."""
        st = self.settings if self.plant is not None else self.str_settings
        if st is None:
            st = _plant_settings(self.plant)
            if st is None:  # no regulator designed for this plant: no range of its own
                return
        ys = st.y_scale
        hi, lo = Y_MAX_SCALED * ys, ys / Y_MAX_SCALED
        amp = self.reference_amplitude
        peak = amp
        if self.reference is not None:
            vals = [abs(_reference_value(self.reference, t)) for t in self.check_times()]
            peak = max(amp, *vals)
        if not peak <= hi:
            raise ValueError(f"reference reaches {peak:.3g} m, beyond the regulator's range "
                             f"+-{hi:.3g} m ({Y_MAX_SCALED:g} output scales y_scale="
                             f"{ys:.3g} m): the loop's signals would overflow")
        if not amp >= lo:
            raise ValueError(f"reference amplitude {amp:.3g} m is below the regulator's "
                             f"resolution {lo:.3g} m (y_scale={ys:.3g} m / {Y_MAX_SCALED:g}): "
                             f"the loop's signals would underflow")

    def check_times(self, extra: Iterable[float] = ()) -> np.ndarray:
        """The instants at which the schedule and the reference are checked before a run.

        :data:`N_CHECK` instants spread over ``[0, t_end]``, and each of ``extra`` and just after it.

        Parameters
        ----------
        extra : sequence of float, optional
            More instants [s] (change times).

        Returns
        -------
        numpy.ndarray
            The instants [s], sorted.

        Examples
        --------
        >>> Scenario(pc.ActuatorParams.paper(), t_end=2.0).check_times()[:3]
        array([0.   , 0.125, 0.25 ])
        """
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
        if self.reference is not None:
            return self.reference
        if self.plant is not None:
            return _plant_reference(self.plant)
        return _DEFAULT_REFERENCE

    @property
    def str_settings(self) -> STRSettings:
        if self.settings is not None:
            return self.settings
        if self.plant is not None:
            st = _plant_settings(self.plant)
            if st is None:
                raise ValueError(
                    f"scenario {self.name or 'scenario'!r}: the named STR controllers need a "
                    f"design; the plant is not of order 1 or 2 with relative degree one, so "
                    f"STRSettings.for_plant(plant) cannot design them from it. Give "
                    f"Scenario(settings=STRSettings.for_plant(design_model)) or a controller "
                    f"object")
            return st
        return _default_settings(self.params)

    @property
    def reference_model(self):
        """``G_m`` [control.TransferFunction] the named controllers follow and the metrics
        judge against: the settings' (or, for a plant no regulator is designed for, the default
        :func:`~polyctl.regulator.settings.reference_model`)."""
        if self.plant is not None and self.settings is None and _plant_settings(self.plant) is None:
            return _DEFAULT_REFERENCE_MODEL
        return self.str_settings.reference_model

    def reference_model_for(self, controller):
        """``G_m`` a run of ``controller`` is judged against: its ``reference_model`` attribute
        when it has one, else :attr:`reference_model`.

        Parameters
        ----------
        controller : object
            A controller object.

        Returns
        -------
        control.TransferFunction
            ``G_m``.

        Examples
        --------
        >>> sc = Scenario(pc.ActuatorParams.paper(), t_end=2.0)
        >>> sc.reference_model_for(object()) == sc.reference_model
        True
        """
        own = getattr(controller, "reference_model", None)
        return own if isinstance(own, ct.TransferFunction) else self.reference_model

    def sampled_plant(self, dt: float | None = None, backend: str | None = None):
        """The plant of the protocol in :mod:`polyctl.sim.plants` at the sample time ``dt``:
        the actuator's modal plant following the schedule, or the ``plant`` given.

        Parameters
        ----------
        dt : float, optional
            Sample time [s]; None is :attr:`dt`.
        backend : {None, "numba", "numpy"}
            How a large-signal actuator is integrated
            (:class:`~polyctl.sim.plants.LargeSignalPlant`); None is numba where it is installed.

        Returns
        -------
        object
            A sampled plant (``start``, ``output``, ``advance``).

        Examples
        --------
        >>> G = Scenario(pc.ActuatorParams.paper(), t_end=2.0).sampled_plant()
        >>> G.start().shape
        (12,)
        """
        dt = self.dt if dt is None else check_float(dt, "dt", "s", positive=True)
        if self.hysteresis is None:
            extra = ExtraDynamics(self.mechanics, self.sensor, self.delay_samples(dt))
        else:  # the element acts on the actuator's displacement, the mechanics after it
            extra = ExtraDynamics(delay_samples=self.delay_samples(dt))
        if self.large_signal is not None:
            plant = LargeSignalPlant(self.large_signal, dt, self.plant_modes, extra=extra,
                                     backend=backend)
        elif self.plant is not None:
            plant = sampled_user_plant(self.plant, dt, extra)
        else:
            plant = ModalActuatorPlant(self, dt, extra)
        if self.hysteresis is None:
            return plant
        return HysteresisPlant(plant, self.hysteresis, self.mechanics, self.sensor)

    @property
    def has_extra_dynamics(self) -> bool:
        """Whether the scenario adds mechanics, a sensor or a delay to its plant."""
        return self.mechanics is not None or self.sensor is not None or self.delay > 0

    def delay_samples(self, dt: float | None = None) -> int:
        """:attr:`delay` in whole samples of ``dt``; ValueError when it is not a whole number
        (to 1e-9 of a sample).

        Parameters
        ----------
        dt : float, optional
            Sample time [s]; None is :attr:`dt`.

        Returns
        -------
        int
            Samples of delay.

        Examples
        --------
        >>> Scenario(pc.ActuatorParams.paper(), t_end=2.0, delay=0.03).delay_samples()
        3
        """
        dt = self.dt if dt is None else dt
        n = round(self.delay / dt)
        if abs(self.delay / dt - n) > 1e-9 * max(1.0, n):
            raise ValueError(f"delay={self.delay!r} s is not a whole number of samples of "
                             f"dt={dt!r} s ({self.delay / dt:.6g}); the sampled loop runs whole "
                             f"samples exactly: give delay = n dt, or run engine='interconnect' "
                             f"(a Pade approximant)")
        return int(n)

    @property
    def plant_modes(self) -> int:
        if self.n_modes is not None:
            return self.n_modes
        if self.large_signal is not None:
            return self.large_signal.n_modes
        return _default_modes(self.params)

    @property
    def change_times(self) -> tuple:
        return tuple(getattr(self.schedule, "change_times", ())) if self.schedule else ()

    def params_at(self, t: float) -> ActuatorParams:
        """The plant's true parameters at ``t`` (checked: an ActuatorParams).

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        ActuatorParams
            The parameters of the schedule (``params`` without one).

        Raises
        ------
        TypeError
            If the schedule returns something else.

        Examples
        --------
        >>> p = pc.ActuatorParams.paper()
        >>> sc = Scenario(p, schedule=pc.schedules.StepChange(p, 10.0, D=0.8))
        >>> sc.params_at(12.0).D == 0.8 * p.D
        True
        """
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

    @functools.cached_property
    def level_reductions(self) -> np.ndarray:
        """``[a1, a2, b1, b2]`` of the ``"paper"`` reduction of each plant level of
        :meth:`plant_levels` (one row per level, in their order), computed once."""
        if self.plant is not None:  # a plant of its own: its own design, where it has one
            st = self.settings if self.settings is not None else _plant_settings(self.plant)
            return np.zeros((0, 4)) if st is None else st.theta0[None, :].copy()
        _, levels = self.plant_levels(np.zeros(1))
        return reduced_coefficients_batch(levels, "paper")

    def plant_levels(self, t: ArrayLike) -> tuple[np.ndarray, list]:
        """``(index, levels)``: the plant parameters the engines use on each sample interval of ``t``.

        On ``[t[k], t[k+1])`` the plant is ``levels[index[k]]``.

        Parameters
        ----------
        t : array_like
            Time grid [s].

        Returns
        -------
        index : numpy.ndarray
            Level of each sample, integers.
        levels : list of ActuatorParams
            The distinct plants.

        Examples
        --------
        >>> p = pc.ActuatorParams.paper()
        >>> sc = Scenario(p, t_end=20.0, schedule=pc.schedules.StepChange(p, 10.0, D=0.8))
        >>> index, levels = sc.plant_levels(np.array([0.0, 5.0, 15.0]))
        >>> index, len(levels)
        (array([0, 0, 1]), 2)
        """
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

    def dc_gain_samples(self, t: ArrayLike) -> np.ndarray:
        """The engines' plant DC gain ``Cm C (1 + h/delta)`` at the times ``t``.

        Parameters
        ----------
        t : array_like
            Times [s].

        Returns
        -------
        numpy.ndarray
            DC gain [m/V] at each time.

        Examples
        --------
        >>> sc = Scenario(pc.ActuatorParams.paper(), t_end=2.0)
        >>> (sc.dc_gain_samples(np.array([0.0, 1.0])) * 1e3).round(4)
        array([0.3436, 0.3436])
        """
        if self.plant is not None:
            k = _user_dc_gain(self.plant)
            return None if k is None else np.full(np.shape(t), k)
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
        """``r`` on the grid ``t``, checked real and finite at every sample.

        Parameters
        ----------
        t : numpy.ndarray
            Time grid [s].

        Returns
        -------
        numpy.ndarray
            The reference [m].

        Raises
        ------
        ValueError
            At the first sample that is not real and finite.

        Examples
        --------
        >>> Scenario(pc.ActuatorParams.paper(), t_end=2.0).reference_samples(np.array([0.0]))
        array([0.])
        """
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
        """The seeded noise (and outliers) on its own grid.

        Returns
        -------
        t_noise : numpy.ndarray
            Its grid [s].
        noise : numpy.ndarray
            The noise [m]; zeros when ``noise_std`` and the outliers are zero.

        Examples
        --------
        >>> t_noise, noise = Scenario(pc.ActuatorParams.paper(), t_end=2.0).noise_samples()
        >>> t_noise.size, float(abs(noise).max())
        (202, 0.0)
        """
        tn = np.arange(0.0, self.t_end + 2 * self.noise_dt, self.noise_dt)
        if self.noise_std == 0:
            n = np.zeros_like(tn)
        else:
            n = self.noise_std * np.random.default_rng(self.seed).standard_normal(tn.size)
        if self.outlier_fraction > 0:
            rng = np.random.default_rng([self.seed, 1])  # a stream apart from the noise's
            hit = rng.random(tn.size) < self.outlier_fraction
            size = self.outlier_size * rng.uniform(0.2, 1.0, tn.size)
            sign = np.where(rng.random(tn.size) < 0.5, -1.0, 1.0)
            n = n + np.where(hit, sign * size, 0.0)
        return tn, n

    def input_samples(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """``(r, noise)`` on the grid ``t``: every engine prepares its inputs here.

        The reference is checked finite; the seeded noise is interpolated linearly from its own grid
        (:meth:`noise_samples`).

        Parameters
        ----------
        t : array_like
            Time grid [s].

        Returns
        -------
        r : numpy.ndarray
            The reference [m].
        noise : numpy.ndarray
            The measurement noise [m].

        Examples
        --------
        >>> t = np.linspace(0.0, 2.0, 201)
        >>> r, noise = Scenario(pc.ActuatorParams.paper(), t_end=2.0).input_samples(t)
        >>> r.shape, noise.shape
        ((201,), (201,))
        """
        t = np.asarray(t, float)
        tn, n = self.noise_samples()
        return self.reference_samples(t), np.interp(t, tn, n)

    def replace(self, **changes) -> Scenario:
        """A new validated scenario with some fields changed.

        Parameters
        ----------
        **changes
            New values of fields (``t_end`` [s], ``noise_std`` [m], ...).

        Returns
        -------
        Scenario
            The new scenario.

        Raises
        ------
        TypeError, ValueError
            For an unknown field or a bad value.

        Examples
        --------
        >>> Scenario(pc.ActuatorParams.paper(), t_end=2.0).replace(t_end=3.0).t_end
        3.0
        """
        return dataclasses.replace(self, **changes)


# The reference of scenarios without one (the same values as a new paper_reference()).
_DEFAULT_REFERENCE = paper_reference()

#: Instants spread over a run at which a schedule and a reference are checked before it starts.
N_CHECK = 17


def prepare_level_reductions(scenarios: Iterable[Scenario]) -> None:
    """Fill :attr:`Scenario.level_reductions` of many scenarios in one vectorised pass.

    As :func:`~polyctl.model.reduction.reduced_coefficients_batch` of all their levels.

    Parameters
    ----------
    scenarios : iterable of Scenario
        The scenarios.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> prepare_level_reductions([Scenario(p, t_end=2.0), Scenario(p.scaled(D=0.8), t_end=2.0)])
    """
    todo = [sc for sc in scenarios  # a plant of its own has its own design (level_reductions)
            if "level_reductions" not in sc.__dict__ and sc.plant is None]
    if not todo:
        return
    levels = [sc.plant_levels(np.zeros(1))[1] for sc in todo]
    rows = reduced_coefficients_batch([p for lev in levels for p in lev], "paper")
    k = 0
    for sc, lev in zip(todo, levels):
        sc.__dict__["level_reductions"] = rows[k:k + len(lev)]  # what cached_property stores
        k += len(lev)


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


# Large enough for a Monte Carlo sweep of 10**4 draws: the settings are built when a scenario is
# made (its reference's range is checked against them) and used again by the engines.
@functools.lru_cache(maxsize=16384)
def _default_settings(p: ActuatorParams) -> STRSettings:
    return STRSettings.default(p)


_DEFAULT_REFERENCE_MODEL = _reference_model_tf()


def _plant_settings(plant):
    """``STRSettings.for_plant(plant)``, or None where the plant is not of the form it designs
    for (order 1-2, relative degree one, continuous LTI); cached per plant object."""
    hit = _PLANT_SETTINGS.get(id(plant))
    if hit is not None and hit[0] is plant:
        return hit[1]
    try:
        st = STRSettings.for_plant(plant)
    except (TypeError, ValueError):
        st = None
    if len(_PLANT_SETTINGS) > 256:
        _PLANT_SETTINGS.clear()
    _PLANT_SETTINGS[id(plant)] = (plant, st)
    return st


_PLANT_SETTINGS: dict = {}


def _plant_reference(plant):
    """The default reference of a scenario of your own plant: the paper's two sines, of peak
    ``|G(0)|`` times one input unit (the output for an input of order one; 1 where the DC gain
    is infinite or zero)."""
    k = _user_dc_gain(plant)
    return paper_reference(1.0 if k is None else k)


def _user_dc_gain(plant):
    """The DC gain [output/V] of a user's LTI plant, None where infinite or not LTI."""
    if not isinstance(plant, (ct.TransferFunction, ct.StateSpace)):
        return None
    with np.errstate(all="ignore"):
        try:
            k = float(np.real(ct.dcgain(plant)))
        except Exception:
            return None
    return abs(k) if math.isfinite(k) and k != 0 else None


@functools.lru_cache(maxsize=16384)
def _default_modes(p: ActuatorParams) -> int:
    return mode_count_for_accuracy(p, MODE_RTOL, max_modes=MAX_DEFAULT_MODES)


def _bytes(nbytes: float) -> str:
    """``nbytes`` in MiB, GiB or TiB, for messages."""
    if not math.isfinite(nbytes):
        return "an unbounded amount of memory"
    for unit, size in (("TiB", 2.0**40), ("GiB", 2.0**30)):
        if nbytes >= size:
            return f"{nbytes / size:.3g} {unit}"
    return f"{nbytes / 2**20:.3g} MiB"


def _vectorised(ref) -> bool:
    try:
        out = np.asarray(ref(np.array([0.0, 0.5])), float)
    except Exception:
        return False
    return out.shape == (2,)


def _reference_model(st: STRSettings) -> tuple[float, float]:
    """``(omega_m, zeta)`` of a unit-gain second-order ``G_m`` without zero, else ValueError."""
    (a1, a2), (b1, b2) = st.model_coefficients
    if not (b1 == 0.0 and a2 > 0 and a1 > 0 and abs(b2 - a2) <= 1e-12 * a2):
        raise ValueError(f"the physical controllers need G_m = w^2/(s^2 + 2 zeta w s + w^2) "
                         f"(second order, unit DC gain, no zero: the law feeds dy_d/dt forward); "
                         f"the settings' G_m has numerator [{b1!r}, {b2!r}] and denominator "
                         f"[1, {a1!r}, {a2!r}]")
    w = float(np.sqrt(a2))
    return w, float(a1 / (2.0 * w))


def physical_settings(scenario: Scenario, controller: str = "physical") -> PhysicalSettings:
    """The :class:`~polyctl.regulator.physical.PhysicalSettings` a scenario's physical controller
    runs with.

    ``scenario.physical`` when given, else :meth:`PhysicalSettings.from_params` at the nominal
    parameters with ``G_m``, the output low-pass and the voltage limit of the scenario's
    :class:`~polyctl.regulator.settings.STRSettings` (so the physical controllers follow the same
    reference model as the STR); ``adapt=False`` for ``"physical_fixed"`` and
    ``"physical_oracle"``. Its ``gate`` is never None: the given settings' own, else the STR
    settings' ``gate``.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    controller : {"physical", "physical_fixed", "physical_oracle"}
        Which of the three.

    Returns
    -------
    PhysicalSettings
        The settings.

    Raises
    ------
    ValueError
        ``G_m`` is not a unit-gain second-order model without zero, or an unknown controller.

    Examples
    --------
    >>> from polyctl.sim.scenario import physical_settings
    >>> st = physical_settings(pc.scenarios.paper())
    >>> st.omega_m, st.zeta, st.adapt, st.tau0
    (1.5, 1.0, True, 4.5)
    """
    if controller not in PHYSICAL_CONTROLLERS:
        raise ValueError(f"unknown physical controller {controller!r}; valid: "
                         f"{list(PHYSICAL_CONTROLLERS)}")
    given = getattr(scenario, "physical", None)
    st = scenario.str_settings
    if given is not None:
        base = given if given.gate is not None else given.replace(gate=st.gate)
    else:
        w, z = _reference_model(st)
        base = phys.PhysicalSettings.from_params(
            scenario.params, omega_m=w, zeta=z, lowpass_cutoff=float(st.lowpass_cutoff),
            v_limit=st.v_limit, gate=st.gate)
    adapt = controller == "physical"
    return base if base.adapt == adapt else base.replace(adapt=adapt)


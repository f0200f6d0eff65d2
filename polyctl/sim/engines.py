"""Engines: the ways a closed loop is run. Each declares and checks its own options.

========================  ===========================================================================
engine                    what it runs
========================  ===========================================================================
``"sampled"`` (default)   the loop at the sample time ``dt``: plant and filters discretised exactly,
                          the same estimator and law kernels; many scenarios batched as arrays
                          (:mod:`polyctl.sim.sampled`)
``"interconnect"``        :func:`polyctl.sim.loops.closed_loop` integrated by
                          :func:`control.input_output_response` with a stiff solver (the continuous
                          regulator)
``"digital"``             any controller of the protocol (:mod:`polyctl.regulator.protocol`: the
                          package's :class:`~polyctl.regulator.DigitalSTR` and
                          :class:`~polyctl.regulator.DigitalPhysical`, your own object, a
                          discrete-time python-control system), one ``step`` per sample, against
                          any plant of the protocol (:mod:`polyctl.sim.plants`), in the one loop
                          of :func:`polyctl.sim.digital_loop.run_loop`
========================  ===========================================================================

The engines never name a controller: :mod:`polyctl.sim.controllers` says what a ``controller=``
argument is and builds what the engine runs.

Every engine runs the plant of :attr:`polyctl.Scenario.plant_schedule` (one sampling rule for a
drifting schedule) and returns the raw signals that :func:`polyctl.sim.results.build_result` turns
into a :class:`~polyctl.sim.results.SimulationResult`.

Before any work each engine checks every scenario (:meth:`Engine.preflight`): the size of the run
on its own time grid (:meth:`polyctl.Scenario.check_size`, for a ``dt=`` option too) and, for the
two sampled engines, that the plant is slow enough for the sample time (:func:`check_sampling`).

The sampling rule. The estimator's and the law's sampled forms (one step per sample of the kernels
in :mod:`polyctl.regulator.kernels`) follow the continuous regulator only while the loop is slow
against the sample. The law ``B_hat V = B_m r - (A_m - A_hat) y`` feeds ``y`` back with the gain
``(a1_hat - a1m) / b1_hat``; when the plant is much faster than the reference model this gain is
large, the estimator's ``b1_hat`` drifts low at coarse sampling, and the loop diverges (overflow,
FloatingPointError). A scenario is refused when a model the law works with (the design model
``settings.theta0``, and the plant's ``"paper"`` reduction at every level of its schedule, towards
which the estimates move) has both ``|p| dt >`` :data:`SAMPLED_POLE_DT` (0.15) for its fastest pole
``p`` and ``(a1 - a1m) dt >`` :data:`SAMPLED_GAIN_DT` (0.1).

Measured (STR, the default reference, 40 s, RMS error at ``dt`` over that at 1 ms): D x 1..8 and
h x 0.4..1 of Table 1 at 10 ms: 0.9-3.2x up to D x 4 (``|p| dt = 0.127``, ``(a1 - a1m) dt =
0.104``), 4.5x at D x 5 (0.155, 0.133), divergence from D x 6 (0.182, 0.161) and h x 0.4 (0.21,
0.196); D x 4 and h x 0.5 diverge at 50 ms (0.63, 0.52 and 0.69, 0.60). Slow plants with a fast
pole product but a small feedback do not, and pass: Table 1 at 50 ms (0.19, 0.061) is 0.73x (the
soak runs of ``tests/test_robustness`` use it), D x 0.5 at 200 ms (0.42, -0.13) 2.6x. Every
divergence measured is refused, and so are some degraded but finite runs (Table 1 at 200 ms,
4.1x). A refused scenario names the model, its pole and the largest ``dt`` that passes; the
continuous engine (``"interconnect"``) has no such limit. A loop with a voltage limit
(``settings.v_limit``) is not refused: saturation keeps its signals bounded however fast the plant
(``tests/test_robustness`` runs plants up to 16x faster than Table 1 that way), and its metrics
(``saturated_fraction``, ``diverged``) say how well it tracks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import control as ct
import numpy as np

from .. import compiled
from .._validate import check_choice, check_float, check_sample_time
from ..regulator.digital import DigitalSTR
from . import controllers, digital_loop, sampled
from .loops import CONTROLLERS, check_controller, closed_loop, controller_loop, loop_initial_state
from .scenario import Scenario, check_scenario, parameter_series, prepare_level_reductions

__all__ = ["Option", "Engine", "SampledEngine", "InterconnectEngine", "DigitalEngine",
           "ENGINES", "DEFAULT_ENGINE", "get_engine", "SOLVE_IVP_METHODS", "SAMPLED_POLE_DT",
           "SAMPLED_GAIN_DT", "sampling_models", "fastest_pole", "check_sampling",
           "runs_in_digital_loop"]

#: Largest ``|pole| dt`` [1] of the loop's models the sampled engines accept when the law's
#: feedback of ``y`` is strong too (module docstring, :func:`check_sampling`).
SAMPLED_POLE_DT = 0.15

#: Largest ``(a1 - a1m) dt`` [1] (the law's feedback of ``y``, sampled) accepted when the model's
#: pole is fast too.
SAMPLED_GAIN_DT = 0.1


def _largest_root(a1, a2) -> np.ndarray:
    """``max |root|`` [rad/s] of ``s^2 + a1 s + a2`` for arrays ``a1``, ``a2``."""
    a1, a2 = np.asarray(a1, float), np.asarray(a2, float)
    disc = a1 * a1 - 4.0 * a2
    real = np.abs(a1) / 2.0 + np.sqrt(np.maximum(disc, 0.0)) / 2.0
    return np.where(disc >= 0, real, np.sqrt(np.abs(a2)))


def sampling_models(scenario: Scenario) -> list[tuple[str, float, float]]:
    """``[(what, |p|, a1 - a1m), ...]`` for the models the sampled law works with: the design
    model ``settings.theta0`` and the plant's ``"paper"`` reduction at each level of its schedule
    (:attr:`Scenario.level_reductions`, the models the estimator moves towards): the fastest
    pole ``|p|`` [rad/s] and the law's feedback of ``y``, ``a1 - a1m`` [1/s], ``a1m`` that of the
    reference model.

    Parameters
    ----------
    scenario : Scenario
        The scenario.

    Returns
    -------
    list of tuple
        ``(what, |p| [rad/s], a1 - a1m [1/s])`` per model.

    Examples
    --------
    >>> from polyctl.sim.engines import sampling_models
    >>> [(what, round(p, 3)) for what, p, _ in sampling_models(pc.scenarios.paper())][:2]
    [('the design model (theta0)', 3.839), ("the plant's reduced model at level 0 of its schedule", 3.839)]
    """
    st = scenario.str_settings
    a1m = st.model_coefficients[0][0]
    c = scenario.level_reductions
    rows = np.vstack([st.theta0[None, :2], c[:, :2]])
    poles = _largest_root(rows[:, 0], rows[:, 1])
    names = ["the design model (theta0)"] + [
        "the plant's reduced model" + (f" at level {k} of its schedule" if len(c) > 1 else "")
        for k in range(len(c))]
    return [(n, float(p), float(a - a1m)) for n, p, a in zip(names, poles, rows[:, 0])]


def fastest_pole(scenario: Scenario) -> tuple[float, str]:
    """``(|p|, what)``: the fastest pole [rad/s] of :func:`sampling_models` and its model.

    Parameters
    ----------
    scenario : Scenario
        The scenario.

    Returns
    -------
    tuple
        ``(|p| [rad/s], the model's description)``.

    Examples
    --------
    >>> from polyctl.sim.engines import fastest_pole
    >>> pole, what = fastest_pole(pc.scenarios.paper())
    >>> round(pole, 3), what
    (3.839, 'the design model (theta0)')
    """
    what, pole, _ = max(sampling_models(scenario), key=lambda m: m[1])
    return pole, what


def check_sampling(scenario: Scenario, dt: float) -> None:
    """ValueError if a model of :func:`sampling_models` has both ``|p| dt >``
    :data:`SAMPLED_POLE_DT` and ``(a1 - a1m) dt >`` :data:`SAMPLED_GAIN_DT` at the sample time
    ``dt`` [s], and no voltage limit bounds the loop; the message names the model, its pole and
    the largest sample time that passes.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    dt : float
        Sample time [s].

    Raises
    ------
    ValueError
        The sampled law would diverge at ``dt``.

    Examples
    --------
    >>> from polyctl.sim.engines import check_sampling
    >>> check_sampling(pc.scenarios.paper(), 0.01)  # passes
    >>> check_sampling(pc.scenarios.paper(), 0.2)
    Traceback (most recent call last):
    ...
    ValueError: scenario 'paper': the design model (theta0) has a pole at 3.839 rad/s ...
    """
    if scenario.str_settings.v_limit is not None:
        return
    for what, pole, gain in sampling_models(scenario):
        if pole * dt > SAMPLED_POLE_DT and gain * dt > SAMPLED_GAIN_DT:
            need = max(SAMPLED_POLE_DT / pole, SAMPLED_GAIN_DT / gain)
            raise ValueError(
                f"scenario {scenario.name or 'scenario'!r}: {what} has a pole at {pole:.4g} "
                f"rad/s and the law feeds y back with a1 - a1m = {gain:.4g} 1/s, too fast for the "
                f"sample time dt={dt!r} s (|p| dt = {pole * dt:.3g} > {SAMPLED_POLE_DT}, "
                f"(a1 - a1m) dt = {gain * dt:.3g} > {SAMPLED_GAIN_DT}): the sampled law and "
                f"estimator diverge there; dt <= {need:.3g} s passes. Give a smaller dt (one that "
                f"divides t_end) or run engine='interconnect'")


@dataclass(frozen=True)
class Option:
    """One engine option: its name, default, unit and check (``value -> checked value``).

    Attributes
    ----------
    name : str
        Keyword of the option.
    default : object
        Its value when not given.
    unit : str
        Its unit, e.g. ``"s"`` (empty when it has none).
    doc : str
        One line on what it does.
    check : callable or None
        ``value -> checked value``, raising TypeError or ValueError; None accepts any value.

    Examples
    --------
    >>> from polyctl.sim.engines import Option
    >>> Option("dt", None, "s", "sample time")
    Option(name='dt', default=None, unit='s', doc='sample time', check=None)
    """

    name: str
    default: object
    unit: str
    doc: str
    check: Callable | None = None


def _positive(name, unit):
    return lambda v: check_float(v, name, unit, positive=True)


def _optional_positive(name, unit):
    return lambda v: None if v is None else check_float(v, name, unit, positive=True)


def _progress(v):
    if v is not None and not callable(v):
        raise TypeError(f"progress must be None or a callable wrapping an iterable (e.g. "
                        f"tqdm.auto.tqdm), got {type(v).__name__}")
    return v


class Engine:
    """Base class: a named way to run scenarios, with declared options.

    Subclasses set :attr:`name`, :attr:`options` (a tuple of :class:`Option`), :attr:`controllers`
    and :attr:`batched`, and implement :meth:`run`.

    Attributes
    ----------
    name : str
        The engine's name in :data:`ENGINES`.
    options : tuple of Option
        Its options.
    controllers : tuple of str
        The controllers it runs.
    batched : bool
        Whether :meth:`run` treats many scenarios as one batch.
    sampled : bool
        Whether the loop runs at a sample time.
    option_names : tuple of str
        The names of :attr:`options`.

    Examples
    --------
    >>> from polyctl.sim.engines import get_engine
    >>> eng = get_engine("sampled")
    >>> eng.option_names, eng.batched
    (('dt', 'progress', 'backend'), True)
    """

    name: str = ""
    options: tuple = ()
    controllers: tuple = CONTROLLERS
    #: Whether :meth:`run` treats many scenarios as one batch (see :meth:`batch_key`).
    batched: bool = False
    #: Whether the loop runs at a sample time (then :func:`check_sampling` applies).
    sampled: bool = False

    @property
    def option_names(self) -> tuple:
        return tuple(o.name for o in self.options)

    def check_options(self, options: dict) -> dict:
        """Every option checked and completed with its default; TypeError for unknown names and
        TypeError/ValueError for a bad value, before any work.

        Parameters
        ----------
        options : dict
            Options given by name.

        Returns
        -------
        dict
            Every option of the engine, checked, defaults filled in.

        Raises
        ------
        TypeError
            An unknown option, or a value of the wrong type.
        ValueError
            An invalid value.

        Examples
        --------
        >>> from polyctl.sim.engines import get_engine
        >>> get_engine("sampled").check_options({"dt": 0.005})
        {'dt': 0.005, 'progress': None, 'backend': None}
        """
        unknown = sorted(set(options) - set(self.option_names))
        if unknown:
            raise TypeError(f"unknown option(s) {unknown} for engine {self.name!r}; valid: "
                            f"{list(self.option_names)}")
        out = {}
        for o in self.options:
            v = options.get(o.name, o.default)
            out[o.name] = o.check(v) if o.check is not None and o.name in options else v
        return out

    #: Kinds of controller objects this engine runs besides its names
    #: (:func:`polyctl.sim.controllers.kind`).
    object_kinds: tuple = ()

    def check_controller(self, controller):
        """``controller`` (checked, see :func:`polyctl.sim.controllers.check`) if this engine
        runs it, else a ValueError saying which engine does.

        Parameters
        ----------
        controller : str or object
            One of :attr:`controllers`, or a controller object of a kind in
            :attr:`object_kinds`.

        Returns
        -------
        str or object
            What the engine runs.

        Raises
        ------
        ValueError
            A controller this engine does not run.

        Examples
        --------
        >>> from polyctl.sim.engines import get_engine
        >>> get_engine("digital").check_controller("fixed")
        'fixed'
        """
        kind = controllers.kind(controller)
        if kind == "name":
            return check_controller(controller, self.controllers)
        if kind not in self.object_kinds:
            where = {"object": "'digital'", "discrete": "'digital'",
                     "continuous": "'interconnect'"}[kind]
            what = {"object": "a controller object", "discrete": "a discrete-time python-control "
                    "system", "continuous": "a continuous-time python-control system"}[kind]
            raise ValueError(f"engine {self.name!r} runs the named controllers "
                             f"{list(self.controllers)}; {what} runs on engine={where}")
        return controllers.check(controller)

    def batch_key(self, scenario: Scenario) -> tuple:
        """Scenarios with equal keys can share one call of :meth:`run`.

        Parameters
        ----------
        scenario : Scenario
            The scenario.

        Returns
        -------
        tuple
            Its key: here the scenario's identity (no batching).

        Examples
        --------
        >>> from polyctl.sim.engines import get_engine
        >>> sc = pc.scenarios.paper()
        >>> get_engine("interconnect").batch_key(sc) == (id(sc),)
        True
        """
        return (id(scenario),)

    def preflight(self, scenario: Scenario, options: dict) -> None:
        """TypeError or ValueError if ``scenario`` cannot run on this engine with ``options``
        (checked by :meth:`check_options`), before any work: by default the size of the run on
        the scenario's grid (:meth:`polyctl.Scenario.check_size`).

        Parameters
        ----------
        scenario : Scenario
            The scenario.
        options : dict
            Options from :meth:`check_options`.

        Raises
        ------
        TypeError, ValueError
            The scenario cannot run here.

        Examples
        --------
        >>> from polyctl.sim.engines import Engine
        >>> Engine().preflight(pc.scenarios.paper(), {})  # passes
        """
        scenario.check_size()

    def preflight_all(self, scenarios: list[Scenario], options: dict) -> dict:
        """:meth:`preflight` of each scenario: ``{index: exception}`` for those refused.

        Parameters
        ----------
        scenarios : list of Scenario
            The scenarios.
        options : dict
            Options from :meth:`check_options`.

        Returns
        -------
        dict
            ``{index: exception}`` for each scenario refused; empty when all pass.

        Examples
        --------
        >>> from polyctl.sim.engines import get_engine
        >>> eng = get_engine("sampled")
        >>> eng.preflight_all([pc.scenarios.paper()], eng.check_options({}))
        {}
        """
        if self.sampled:
            prepare_level_reductions(scenarios)  # the sampling rule's models, vectorised
        out = {}
        for i, sc in enumerate(scenarios):
            try:
                self.preflight(sc, options)
            except (TypeError, ValueError) as exc:
                out[i] = exc
        return out

    def run(self, scenarios: list[Scenario], controller: str, options: dict) -> list[dict]:
        """Raw signals (a dict per scenario, in input order) of ``controller`` on ``scenarios``.

        Parameters
        ----------
        scenarios : list of Scenario
            The scenarios (one batch when :attr:`batched`).
        controller : str
            One of :attr:`controllers`.
        options : dict
            Options from :meth:`check_options`.

        Returns
        -------
        list of dict
            The raw signals of each run, for :func:`~polyctl.sim.results.build_result`.

        Raises
        ------
        NotImplementedError
            In the base class.

        Examples
        --------
        >>> from polyctl.sim.engines import get_engine
        >>> eng = get_engine("sampled")
        >>> runs = eng.run([pc.scenarios.paper(t_end=1.0, change_at=0.5)], "str",
        ...                eng.check_options({"backend": "numpy"}))
        >>> runs[0]["y"].shape
        (101,)
        """
        raise NotImplementedError

    def describe(self) -> str:
        """One line: the engine's name and its options with their defaults and units.

        Returns
        -------
        str
            ``"name: option=default [unit], ..."``.

        Examples
        --------
        >>> from polyctl.sim.engines import get_engine
        >>> get_engine("interconnect").describe()
        "interconnect: rtol=1e-06 [1], atol=1e-08 [scaled state units], method='BDF' []"
        """
        opts = ", ".join(f"{o.name}={o.default!r} [{o.unit}]" for o in self.options)
        return f"{self.name}: {opts}" if opts else self.name

    def __repr__(self):
        return f"<{type(self).__name__} {self.name!r}>"


def _preflight(scenario, dt: float) -> None:
    """Before a sampled run: its size at ``dt``, whole samples, and the sampling rule."""
    scenario.check_size(dt)
    check_sample_time(dt, scenario.t_end)
    check_sampling(scenario, dt)


def runs_in_digital_loop(scenario: Scenario) -> bool:
    """Whether the sampled engine runs ``scenario`` in the digital engine's sampled-data loop:
    its plant has no exact linear block (a large-signal actuator, a hysteresis element, or a
    plant of its own that is not a continuous-time LTI system: nonlinear or discrete-time).

    Parameters
    ----------
    scenario : Scenario
        The scenario.

    Returns
    -------
    bool
        True for such a plant.

    Raises
    ------
    TypeError
        ``scenario`` not a Scenario.

    Examples
    --------
    >>> from polyctl.sim.engines import runs_in_digital_loop
    >>> runs_in_digital_loop(pc.scenarios.paper()), runs_in_digital_loop(pc.scenarios.large_stroke())
    (False, True)
    """
    sc = check_scenario(scenario)
    if sc.large_signal is not None or sc.hysteresis is not None:
        return True
    g = sc.plant
    return g is not None and not (isinstance(g, (ct.TransferFunction, ct.StateSpace))
                                  and not g.isdtime(strict=True))


class SampledEngine(Engine):
    """The loop at the sample time ``dt`` with exact discretisation of every linear part; batched
    over scenarios that share ``t_end``, ``dt`` and the plant's mode count. The per-sample loop is
    compiled with numba when it is installed (``backend="numba"``, :mod:`polyctl.compiled`),
    else the NumPy reference (``backend="numpy"``); both give the same numbers to 1e-12.

    A plant without an exact linear block (:func:`runs_in_digital_loop`: a large-signal
    actuator, a hysteresis element, a discrete-time or nonlinear plant of your own) runs, one
    scenario after the other, the sampled-data loop of the ``"digital"`` engine without its
    supervisor (the named controller's digital form against the plant integrated over each
    sample, e.g. :class:`~polyctl.sim.plants.LargeSignalPlant`; both on the ``backend`` asked
    for, ``progress`` wrapping its samples). Its regulator filters the sampled measurement,
    where the batched loop integrates its filters with the continuous displacement: on linear
    plants the two agree to 1e-5 of the reference amplitude (``tests/test_sampled_lab.py``).

    Examples
    --------
    >>> from polyctl.sim.engines import SampledEngine
    >>> eng = SampledEngine()
    >>> eng.describe()
    'sampled: dt=None [s], progress=None [], backend=None []'
    """

    name = "sampled"
    batched = True
    sampled = True
    options = (
        Option("dt", None, "s", "sample time; None is the scenario's dt",
               _optional_positive("dt", "s")),
        Option("progress", None, "", "callable wrapping the iterator over samples (e.g. tqdm)",
               _progress),
        Option("backend", None, "", "per-sample loop: 'numba' (compiled) or 'numpy'; None is "
               "numba when it is installed (the STR family's and the physical controllers')",
               compiled.resolve_backend),
    )

    def batch_key(self, scenario: Scenario) -> tuple:
        """:func:`polyctl.sim.sampled.batch_key`: scenarios with equal keys run as one batch.

        Parameters
        ----------
        scenario : Scenario
            The scenario.

        Returns
        -------
        tuple
            ``(t_end [s], dt [s], plant_modes, has a low-pass filter)``.
        """
        return sampled.batch_key(scenario)

    def preflight(self, scenario: Scenario, options: dict) -> None:
        """The run's size at the sample time (the ``dt`` option or the scenario's), the
        sampling rule (:func:`check_sampling`; for a plant of the scenario's own, as on the
        digital engine, where its settings are given), a delay of whole samples and a plant the
        engine samples exactly (mechanics, sensor and delay are folded into the loop's linear
        block, :mod:`polyctl.sim.sampled`).

        Parameters
        ----------
        scenario : Scenario
            The scenario.
        options : dict
            Options from :meth:`check_options`.

        Raises
        ------
        ValueError
            A run too large, a ``dt`` that does not divide ``t_end``, too coarse a sampling, a
            delay that is not a whole number of samples, or a plant of the scenario's own that
            is not a continuous-time LTI system (:func:`polyctl.sim.sampled.check_plant`).
        """
        if runs_in_digital_loop(scenario):  # the sampled-data loop of the digital engine
            ENGINES["digital"].preflight(scenario, {"dt": options.get("dt")})
            return
        dt = scenario.dt if options.get("dt") is None else options["dt"]
        sampled.check_plant([scenario], dt)
        if scenario.plant is not None:
            _ = scenario.str_settings  # the filters of the loop: a ValueError without a design
            if scenario.settings is None:  # a design at the plant itself: as the digital engine
                scenario.check_size(dt)
                check_sample_time(dt, scenario.t_end)
                return
        _preflight(scenario, dt)

    def run(self, scenarios: list[Scenario], controller: str, options: dict) -> list[dict]:
        """:func:`polyctl.sim.sampled.simulate_batch` after :meth:`preflight` of each scenario.

        Parameters
        ----------
        scenarios : list of Scenario
            One batch (equal :meth:`batch_key`).
        controller : str
            One of :data:`~polyctl.sim.loops.CONTROLLERS`; the physical ones run
            :func:`polyctl.sim.physical_loop.simulate_physical_batch` (compiled or NumPy, as
            the ``backend`` option).
        options : dict
            Options from :meth:`check_options`.

        Returns
        -------
        list of dict
            The raw signals of each run.
        """
        for sc in scenarios:
            self.preflight(sc, options)
        odd = {i for i, sc in enumerate(scenarios) if runs_in_digital_loop(sc)}
        if not odd:
            return controllers.sampled_batch(scenarios, controller, options)
        if controller not in controllers.DIGITAL_FACTORIES:
            sc = scenarios[min(odd)]
            raise ValueError(f"controller {controller!r} needs the parameters of a linear "
                             f"plant; scenario {sc.name or 'scenario'!r} has a large-signal "
                             f"actuator, a hysteresis element or a nonlinear plant of its own: "
                             f"run one of {list(controllers.DIGITAL_FACTORIES)}")
        rest = [sc for i, sc in enumerate(scenarios) if i not in odd]
        linear = iter(controllers.sampled_batch(rest, controller, options) if rest else [])
        out = []
        for i, sc in enumerate(scenarios):
            if i not in odd:
                out.append(next(linear))
                continue
            dt = sc.dt if options.get("dt") is None else options["dt"]
            backend = options.get("backend")
            ctrl = controllers.digital_controller(controller, sc, dt, backend=backend)
            out.append(digital_loop.run_loop(sc, ctrl, dt, backend=backend,
                                             progress=options.get("progress")))
        return out


#: Methods of :func:`scipy.integrate.solve_ivp` the interconnect engine accepts.
SOLVE_IVP_METHODS = ("BDF", "Radau", "LSODA", "RK45", "RK23", "DOP853")


class InterconnectEngine(Engine):
    """:func:`~polyctl.sim.loops.closed_loop` integrated by :func:`control.input_output_response`
    (the continuous-time regulator); outputs on the grid of the scenario's ``dt`` (at most 10 ms).

    Examples
    --------
    >>> from polyctl.sim.engines import InterconnectEngine
    >>> InterconnectEngine().option_names
    ('rtol', 'atol', 'method')
    """

    name = "interconnect"
    object_kinds = ("continuous",)
    options = (
        Option("rtol", 1e-6, "1", "relative tolerance of solve_ivp", _positive("rtol", "1")),
        Option("atol", 1e-8, "scaled state units", "absolute tolerance of solve_ivp",
               _positive("atol", "scaled state units")),
        Option("method", "BDF", "", "solve_ivp method",
               lambda v: check_choice(v, "method", SOLVE_IVP_METHODS)),
    )

    def preflight(self, scenario: Scenario, options: dict) -> None:
        """The run's size on the output grid (``min(dt, 10 ms)``); outliers only without a gate.

        Parameters
        ----------
        scenario : Scenario
            The scenario.
        options : dict
            Options from :meth:`check_options`.

        Raises
        ------
        ValueError
            A run too large, or outliers with an outlier gate (which the blocks do not have).
        """
        scenario.check_size(min(scenario.dt, 1e-2))
        if scenario.plant is not None:
            from_plant = scenario.plant
            if not isinstance(from_plant, (ct.TransferFunction, ct.StateSpace)) or \
                    from_plant.isdtime(strict=True):
                raise ValueError(f"scenario {scenario.name or 'scenario'!r}: the interconnect "
                                 f"engine integrates continuous-time LTI plants; this plant is "
                                 f"{type(from_plant).__name__} with dt={from_plant.dt!r}. Run "
                                 f"engine='digital'")
        st = scenario.settings if scenario.plant is not None else scenario.str_settings
        if scenario.outlier_fraction > 0 and st is not None and st.outlier_gate > 0:
            raise ValueError(f"scenario {scenario.name or scenario!r} has outliers "
                             f"(outlier_fraction={scenario.outlier_fraction!r}) and the settings "
                             f"an outlier gate (outlier_gate={st.outlier_gate!r})"
                             f", which the continuous-time blocks do not have: use the sampled or "
                             f"digital engine, or settings with gate=GateSettings.off() "
                             f"(outlier_gate=0) to simulate the ungated continuous law")

    def run(self, scenarios: list[Scenario], controller: str, options: dict) -> list[dict]:
        """Each scenario's :func:`~polyctl.sim.loops.closed_loop` integrated, after
        :meth:`preflight`.

        Parameters
        ----------
        scenarios : list of Scenario
            The scenarios.
        controller : str
            ``"str"``, ``"fixed"`` or ``"oracle"``.
        options : dict
            Options from :meth:`check_options`.

        Returns
        -------
        list of dict
            The raw signals of each run.
        """
        for sc in scenarios:
            self.preflight(sc, options)
        if not isinstance(controller, str):
            return [self._system(sc, controller, **options) for sc in scenarios]
        return [self._one(sc, controller, **options) for sc in scenarios]

    @staticmethod
    def _solve(sc, loop, rtol, atol, method):
        t = np.arange(0.0, sc.t_end + 0.5 * sc.dt, min(sc.dt, 1e-2))
        r, noise = sc.input_samples(t)
        resp = ct.input_output_response(loop, t, np.vstack([r, noise]), np.zeros(loop.nstates),
                                        solve_ivp_method=method,
                                        solve_ivp_kwargs={"rtol": rtol, "atol": atol})
        return t, r, {lab: resp.outputs[i] for i, lab in enumerate(loop.output_labels)}, resp

    @classmethod
    def _system(cls, sc, K, rtol, atol, method) -> dict:
        """A continuous-time python-control controller around the scenario's plant."""
        loop = controller_loop(sc, K)
        t, r, out, resp = cls._solve(sc, loop, rtol, atol, method)
        return dict(time=t, r=r, y=out["y"], y_model=out["y_model"], V=out["V"],
                    V_cmd=out["V"].copy(), y_measured=out["y_meas"], theta=None, e=None,
                    P_trace=None, plant_params=_plant_params(sc, t, resp), physical=None)

    @classmethod
    def _one(cls, sc, controller, rtol, atol, method) -> dict:
        st = sc.str_settings
        loop = closed_loop(sc, controller)
        x0 = loop_initial_state(loop, st)
        t, r, out, resp = cls._solve(sc, loop, rtol, atol, method)
        fields = controllers.interconnect_fields(controller, sc, loop, resp, out, t, x0)
        return dict(time=t, r=r, y=out["y"], y_model=out["y_model"], V=out["V"],
                    V_cmd=out["V_cmd"], y_measured=out["y_f"],
                    plant_params=_plant_params(sc, t, resp),
                    **fields)


def _plant_params(sc: Scenario, t: np.ndarray, resp=None) -> dict:
    """The actuator's parameters at the output times of an interconnect run ({} for a plant of
    the scenario's own). The plant block reads the schedule at every solver step: its value at
    ``t_k`` is the plant on ``[t_k, t_k+1)`` wherever the holds start on samples. A large-signal
    actuator's follow its level, the plant's state ``q`` in ``resp``."""
    if sc.plant is not None:
        return {}
    if sc.large_signal is not None and resp is not None:
        labels = [lab for lab in resp.state_labels
                  if lab in ("plant_q", "plant_actuator_q", "plant_act_q")]
        if labels:
            i = resp.state_labels.index(labels[0])
            big = sc.large_signal
            return big.parameters_at(np.asarray(resp.states[i]) * big.state_scale())
    sched = sc.plant_schedule
    used = [sc.params if sched is None else sched(float(ti)) for ti in t]
    return parameter_series(used, np.arange(len(used)))


#: The supervisor option's check (the class attribute ``controllers`` shadows the module there).
_check_supervisor = controllers.check_supervisor


class DigitalEngine(Engine):
    """Any controller of the protocol (:mod:`polyctl.regulator.protocol`) stepped once per sample
    against the scenario's plant sampled exactly (zero-order hold): the code a real-time loop
    runs. A name builds the package's controller for each scenario
    (:data:`polyctl.sim.controllers.DIGITAL_FACTORIES`: ``"str"`` and ``"fixed"`` a
    :class:`~polyctl.regulator.DigitalSTR`, ``"physical"`` and ``"physical_fixed"`` a
    :class:`~polyctl.regulator.DigitalPhysical`); an object runs as it is (reset first); a
    discrete-time python-control system through
    :class:`~polyctl.regulator.protocol.DiscreteSystemController`. The ``regulator`` option
    (a DigitalSTR for ``"str"``/``"fixed"``) is kept for older scripts: pass the object as the
    controller instead.

    Examples
    --------
    >>> from polyctl.sim.engines import DigitalEngine
    >>> DigitalEngine().controllers, DigitalEngine().option_names
    (('str', 'fixed', 'physical', 'physical_fixed'), ('dt', 'regulator', 'dropout_mask', 'supervisor'))
    """

    name = "digital"
    controllers = tuple(controllers.DIGITAL_FACTORIES)
    object_kinds = ("object", "discrete")
    sampled = True
    options = (
        Option("dt", None, "s", "sample time; None is the controller's (an object's) or the "
               "scenario's", _optional_positive("dt", "s")),
        Option("regulator", None, "", "a DigitalSTR to run for 'str'/'fixed' (reset first); None "
               "builds one", lambda v: _digital_regulator(v)),
        Option("dropout_mask", None, "", "bool per sample: True feeds the controller NaN", None),
        Option("supervisor", True, "", "True: the controller runs behind "
               "polyctl.regulator.Supervisor (a 1 V limit, failure detection, a fallback law; "
               "res.events); False: as it is; a dict: Supervisor's options",
               _check_supervisor),
    )

    @staticmethod
    def _dt(scenario, controller, options) -> float:
        if options.get("dt") is not None:
            return options["dt"]
        reg = options.get("regulator")
        if reg is not None:
            return reg.dt
        if not isinstance(controller, str) and controller is not None:
            return float(controller.dt)
        return scenario.dt

    def preflight(self, scenario: Scenario, options: dict, controller=None) -> None:
        """The run's size at the sample time and whole samples; for the package's named
        controllers also the sampling rule (:func:`check_sampling`), which was measured on
        their laws.

        Parameters
        ----------
        scenario : Scenario
            The scenario.
        options : dict
            Options from :meth:`check_options`.
        controller : str or object, optional
            The controller (None: a named one).

        Raises
        ------
        ValueError
            A run too large, a ``dt`` that does not divide ``t_end``, or too coarse a sampling.
        """
        dt = self._dt(scenario, controller, options)
        scenario.check_size(dt)
        check_sample_time(dt, scenario.t_end)
        scenario.delay_samples(dt)
        if controller is None or controllers.uses_str_sampling_rule(controller):
            if scenario.plant is None or scenario.settings is not None:
                check_sampling(scenario, dt)

    def run(self, scenarios: list[Scenario], controller, options: dict) -> list[dict]:
        """:func:`~polyctl.sim.digital_loop.run_loop` of each scenario, after :meth:`preflight`.

        Parameters
        ----------
        scenarios : list of Scenario
            The scenarios.
        controller : str or object
            A name of :attr:`controllers`, or a checked controller object
            (:meth:`check_controller`).
        options : dict
            Options from :meth:`check_options`.

        Returns
        -------
        list of dict
            The raw signals of each run.

        Raises
        ------
        ValueError
            A ``regulator`` that does not fit ``controller``.
        """
        reg = options["regulator"]
        if reg is not None:
            controller = controllers.with_regulator(controller, reg)
        for sc in scenarios:
            self.preflight(sc, options, controller)
        out = []
        for sc in scenarios:
            dt = self._dt(sc, controller, options)
            ctrl = controllers.supervised(controller, sc, dt, options["supervisor"])
            out.append(digital_loop.run_loop(sc, ctrl, dt, options["dropout_mask"]))
        return out


def _digital_regulator(v):
    if v is not None and not isinstance(v, DigitalSTR):
        raise TypeError(f"controller must be a DigitalSTR or None, got {type(v).__name__}")
    return v


#: The engines by name.
ENGINES = {e.name: e for e in (SampledEngine(), InterconnectEngine(), DigitalEngine())}
DEFAULT_ENGINE = "sampled"


def get_engine(engine: str | Engine | None = None) -> Engine:
    """The :class:`Engine` named ``engine`` (None: the default, ``"sampled"``), or ``engine``
    itself if it is an Engine.

    Parameters
    ----------
    engine : {None, "sampled", "interconnect", "digital"} or Engine
        The engine.

    Returns
    -------
    Engine
        The engine.

    Raises
    ------
    ValueError
        An unknown name.

    Examples
    --------
    >>> from polyctl.sim.engines import get_engine
    >>> get_engine(), get_engine("digital")
    (<SampledEngine 'sampled'>, <DigitalEngine 'digital'>)
    """
    if engine is None:
        return ENGINES[DEFAULT_ENGINE]
    if isinstance(engine, Engine):
        return engine
    if not isinstance(engine, str) or engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; valid: {list(ENGINES)} or None")
    return ENGINES[engine]


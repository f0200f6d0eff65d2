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
``"digital"``             :class:`~polyctl.regulator.DigitalSTR`, one :meth:`~DigitalSTR.step` per
                          sample, against the exactly sampled plant (:mod:`polyctl.sim.digital_loop`)
========================  ===========================================================================

Every engine runs the plant of :attr:`polyctl.Scenario.plant_schedule` (one sampling rule for a
drifting schedule) and returns the raw signals that :func:`polyctl.sim.results.build_result` turns
into a :class:`~polyctl.sim.results.SimulationResult`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import control as ct
import numpy as np

from .. import compiled
from .._validate import check_choice, check_float
from ..regulator import blocks
from ..regulator.digital import DigitalSTR
from ..regulator.oracle import OracleTheta
from . import digital_loop, sampled
from .loops import CONTROLLERS, check_controller, closed_loop, loop_initial_state

__all__ = ["Option", "Engine", "SampledEngine", "InterconnectEngine", "DigitalEngine",
           "ENGINES", "DEFAULT_ENGINE", "get_engine", "SOLVE_IVP_METHODS"]


@dataclass(frozen=True)
class Option:
    """One engine option: its name, default, unit and check (``value -> checked value``)."""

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
    """

    name: str = ""
    options: tuple = ()
    controllers: tuple = CONTROLLERS
    #: Whether :meth:`run` treats many scenarios as one batch (see :meth:`batch_key`).
    batched: bool = False

    @property
    def option_names(self) -> tuple:
        return tuple(o.name for o in self.options)

    def check_options(self, options: dict) -> dict:
        """Every option checked and completed with its default; TypeError for unknown names and
        TypeError/ValueError for a bad value, before any work."""
        unknown = sorted(set(options) - set(self.option_names))
        if unknown:
            raise TypeError(f"unknown option(s) {unknown} for engine {self.name!r}; valid: "
                            f"{list(self.option_names)}")
        out = {}
        for o in self.options:
            v = options.get(o.name, o.default)
            out[o.name] = o.check(v) if o.check is not None and o.name in options else v
        return out

    def check_controller(self, controller) -> str:
        return check_controller(controller, self.controllers)

    def batch_key(self, scenario) -> tuple:
        """Scenarios with equal keys can share one call of :meth:`run`."""
        return (id(scenario),)

    def run(self, scenarios, controller: str, options: dict) -> list[dict]:
        """Raw signals (a dict per scenario, in input order) of ``controller`` on ``scenarios``."""
        raise NotImplementedError

    def describe(self) -> str:
        opts = ", ".join(f"{o.name}={o.default!r} [{o.unit}]" for o in self.options)
        return f"{self.name}: {opts}" if opts else self.name

    def __repr__(self):
        return f"<{type(self).__name__} {self.name!r}>"


class SampledEngine(Engine):
    """The loop at the sample time ``dt`` with exact discretisation of every linear part; batched
    over scenarios that share ``t_end``, ``dt`` and the plant's mode count. The per-sample loop is
    compiled with numba when it is installed (``backend="numba"``, :mod:`polyctl.compiled`),
    else the NumPy reference (``backend="numpy"``); both give the same numbers to 1e-12."""

    name = "sampled"
    batched = True
    options = (
        Option("dt", None, "s", "sample time; None is the scenario's dt",
               _optional_positive("dt", "s")),
        Option("progress", None, "", "callable wrapping the iterator over samples (e.g. tqdm)",
               _progress),
        Option("backend", None, "", "per-sample loop: 'numba' (compiled) or 'numpy'; None is "
               "numba when it is installed", compiled.resolve_backend),
    )

    def batch_key(self, scenario) -> tuple:
        return sampled.batch_key(scenario)

    def run(self, scenarios, controller, options):
        return sampled.simulate_batch(scenarios, controller, **options)


#: Methods of :func:`scipy.integrate.solve_ivp` the interconnect engine accepts.
SOLVE_IVP_METHODS = ("BDF", "Radau", "LSODA", "RK45", "RK23", "DOP853")


class InterconnectEngine(Engine):
    """:func:`~polyctl.sim.loops.closed_loop` integrated by :func:`control.input_output_response`
    (the continuous-time regulator); outputs on the grid of the scenario's ``dt`` (at most 10 ms)."""

    name = "interconnect"
    options = (
        Option("rtol", 1e-6, "1", "relative tolerance of solve_ivp", _positive("rtol", "1")),
        Option("atol", 1e-8, "scaled state units", "absolute tolerance of solve_ivp",
               _positive("atol", "scaled state units")),
        Option("method", "BDF", "", "solve_ivp method",
               lambda v: check_choice(v, "method", SOLVE_IVP_METHODS)),
    )

    def run(self, scenarios, controller, options):
        return [self._one(sc, controller, **options) for sc in scenarios]

    @staticmethod
    def _one(sc, controller, rtol, atol, method) -> dict:
        st = sc.str_settings
        loop = closed_loop(sc, controller)
        t = np.arange(0.0, sc.t_end + 0.5 * sc.dt, min(sc.dt, 1e-2))
        r, noise = sc.input_samples(t)
        x0 = loop_initial_state(loop, st)
        resp = ct.input_output_response(loop, t, np.vstack([r, noise]), x0,
                                        solve_ivp_method=method,
                                        solve_ivp_kwargs={"rtol": rtol, "atol": atol})
        out = {lab: resp.outputs[i] for i, lab in enumerate(loop.output_labels)}
        P_trace = None
        if controller == "str":
            theta = np.vstack([out[n] for n in blocks.THETA_NAMES])
            e = out["e"]
            P_trace = _P_trace(resp, list(loop.state_labels), x0, st)
        elif controller == "fixed":
            theta = np.repeat(st.theta0[:, None], t.size, axis=1)
            e = np.zeros_like(t)
        else:
            fn = OracleTheta(sc.plant_schedule, sc.params)
            theta = np.array([fn(ti) for ti in t]).T
            e = np.zeros_like(t)
        # the plant block reads this schedule at every solver step: its value at t_k is the plant
        # on [t_k, t_k+1) wherever the holds start on samples
        sched = sc.plant_schedule
        used = [sc.params if sched is None else sched(float(ti)) for ti in t]
        plant_params = {f: np.array([getattr(p, f) for p in used]) for f in ("D", "R", "C", "Cm")}
        return dict(time=t, r=r, y=out["y"], y_model=out["y_model"], V=out["V"],
                    V_cmd=out["V_cmd"], y_measured=out["y_f"], theta=theta, e=e, P_trace=P_trace,
                    plant_params=plant_params)


def _P_trace(resp, labels, x0, settings) -> np.ndarray | None:
    """``tr P`` of the estimator from the states of an interconnect run (None without one).

    The estimator's covariance states start at ``x0``, while ``P`` starts at ``P0 = p0 I``: the
    difference is the offset between the states and ``P`` (zero when the states hold ``P`` itself,
    ``P0`` when they hold the deviation from it).
    """
    for sep in (".", "_"):
        names = [f"estimator{sep}P{i}{i}" for i in range(4)]
        if all(n in labels for n in names):
            idx = [labels.index(n) for n in names]
            offset = 4 * settings.p0 - float(np.sum(x0[idx]))
            return sum(resp.states[i] for i in idx) + offset
    return None


class DigitalEngine(Engine):
    """:class:`~polyctl.regulator.DigitalSTR` stepped once per sample against the plant sampled
    exactly (zero-order hold): the code a real-time loop runs. ``"fixed"`` is the same controller
    with ``adapt=False``."""

    name = "digital"
    controllers = ("str", "fixed")
    options = (
        Option("dt", None, "s", "sample time; None is the scenario's dt",
               _optional_positive("dt", "s")),
        Option("regulator", None, "", "a DigitalSTR to run (reset first); None builds one",
               lambda v: _digital_regulator(v)),
        Option("dropout_mask", None, "", "bool per sample: True feeds the controller NaN", None),
    )

    def run(self, scenarios, controller, options):
        reg = options["regulator"]
        if reg is not None and reg.adapt != (controller == "str"):
            raise ValueError(f"controller={controller!r} but the regulator given has "
                             f"adapt={reg.adapt!r}; use adapt=True for 'str', False for 'fixed'")
        return [digital_loop.run_digital(sc, adapt=controller == "str", dt=options["dt"],
                                         controller=reg, dropout_mask=options["dropout_mask"])
                for sc in scenarios]


def _digital_regulator(v):
    if v is not None and not isinstance(v, DigitalSTR):
        raise TypeError(f"controller must be a DigitalSTR or None, got {type(v).__name__}")
    return v


#: The engines by name.
ENGINES = {e.name: e for e in (SampledEngine(), InterconnectEngine(), DigitalEngine())}
DEFAULT_ENGINE = "sampled"


def get_engine(engine=None) -> Engine:
    """The :class:`Engine` named ``engine`` (None: the default, ``"sampled"``), or ``engine``
    itself if it is an Engine."""
    if engine is None:
        return ENGINES[DEFAULT_ENGINE]
    if isinstance(engine, Engine):
        return engine
    if not isinstance(engine, str) or engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; valid: {list(ENGINES)} or None")
    return ENGINES[engine]


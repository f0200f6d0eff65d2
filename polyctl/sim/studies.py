"""Studies: each controller on the actuator as it is in the lab.

Every ready-made scenario is the small-signal diffusive-elastic model itself, so every controller
is judged on the model it was designed from. :func:`lab_effects` builds, on the paper's case
(:func:`polyctl.sim.scenarios.paper`), what a real trilayer bender on a bench adds: a mechanical
mode of the cantilever, the bandwidth of the displacement sensor, a transport delay of the
digital loop, measurement noise, a voltage limit, and their combination.
:func:`lab_effects_table` runs each controller on each of them on the exact ``"digital"``
engine and tabulates the RMS tracking error after 15 s, the peak voltage and whether the run
diverged, so that the comparison anyone quotes can be reproduced with one call::

    table = polyctl.sim.studies.lab_effects_table()
    print(table)
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import NamedTuple

import control as ct

from .._validate import check_bool, check_choice, check_float
from ..model.hysteresis import Hysteresis
from ..model.large_signal import LargeSignalActuator
from ..model.params import ActuatorParams
from ..regulator.physical_design import PhysicalDesign, design_physical
from ..regulator.settings import STRSettings
from .scenario import Scenario, physical_settings
from .scenarios import large_stroke, paper, paper_nominal
from .sweeps import SweepFailure, SweepWarning, metrics_only, sweep

__all__ = ["LabEffect", "LabEffectsTable", "bender_mode", "creep", "sensor_lag", "lab_effects",
           "physical_design_for", "ScenarioTable",
           "lab_effects_table", "LAB_EFFECT_NAMES", "NONLINEAR_EFFECT_NAMES", "DIVERGED_PCT",
           "STUDY_CONTROLLERS", "ERROR_FROM", "CREEP_TAU"]

#: Controllers the study compares by default.
STUDY_CONTROLLERS = ("str", "fixed", "physical", "physical_fixed")

#: A run whose RMS error after 15 s exceeds this [% of the reference] counts as diverged in the
#: table even when it stays finite: the reference model has no overshoot, so an error of the
#: size of the reference itself means the loop no longer tracks.
DIVERGED_PCT = 100.0

#: The damping ratio of the bender's mode (a lightly damped cantilever in air).
MODE_ZETA = 0.05

#: Names of the scenarios of :func:`lab_effects`, in order.
LAB_EFFECT_NAMES = ("ideal", "mode 5 Hz", "mode 3 Hz", "mode 2 Hz", "mode 1 Hz",
                    "sensor 30 ms", "sensor 200 ms", "delay 1", "delay 3", "delay 10",
                    "delay 20", "noise 3%", "limit 0.4 V", "creep 20%", "combined", "large signal",
                    "hysteresis", "large stroke", "lab actuator")

#: The effects of :data:`LAB_EFFECT_NAMES` whose plant is nonlinear (a large-signal actuator, a
#: hysteresis element): illustrative curves and loop, not measured.
NONLINEAR_EFFECT_NAMES = ("large signal", "hysteresis", "large stroke", "lab actuator")


class LabEffect(NamedTuple):
    """One scenario of :func:`lab_effects`: its short name, what it adds, the scenario.

    Parameters
    ----------
    name : str
        Short name, one of :data:`LAB_EFFECT_NAMES` (also the scenario's name).
    effect : str
        What the effect adds to the paper's case, in words.
    scenario : Scenario
        The scenario.

    Examples
    --------
    >>> e = lab_effects(names=["delay 3"])[0]
    >>> e.name, e.effect, e.scenario.delay
    ('delay 3', 'transport delay of 3 samples (30 ms)', 0.03)
    """

    name: str
    effect: str
    scenario: Scenario


#: Start of the window of the study's error [s]: 5 s
#: (:data:`~polyctl.sim.metrics.SETTLE_AFTER_CHANGE`) after the paper's change of ``D`` at 10 s,
#: for the effects without a change too.
ERROR_FROM = 15.0


#: Time constant [s] of the study's creep (:func:`creep`): illustrative, of the order of the
#: tens of seconds over which PPy trilayers creep under a held voltage.
CREEP_TAU = 10.0


def bender_mode(f_hz: float, zeta: float = MODE_ZETA) -> ct.TransferFunction:
    """A mechanical mode of the bender: ``w^2 / (s^2 + 2 zeta w s + w^2)``, unit DC gain.

    Parameters
    ----------
    f_hz : float
        Natural frequency [Hz], > 0.
    zeta : float
        Damping ratio [1], > 0.

    Returns
    -------
    control.TransferFunction
        The mode (continuous time).

    Examples
    --------
    >>> import control as ct
    >>> G = bender_mode(5.0)
    >>> float(ct.dcgain(G)), round(float(abs(G(2j * 3.141592653589793 * 5.0))), 3)
    (1.0, 10.0)
    """
    f = check_float(f_hz, "f_hz", "Hz", positive=True)
    z = check_float(zeta, "zeta", "1", positive=True)
    w = 2.0 * math.pi * f
    return ct.tf([w * w], [1.0, 2.0 * z * w, w * w])


def creep(fraction: float, tau: float) -> ct.TransferFunction:
    """Viscoelastic creep of the bender: ``1 + fraction / (tau s + 1)``, as ``mechanics``.

    A Kelvin-Voigt element in series with the elastic response (the kind of model Alici and
    Huynh, IEEE/ASME Trans. Mechatronics 12(1), 2007, fit to PPy trilayers): a step of the
    actuator's displacement goes through at once and then creeps on by ``fraction`` of it with
    the time constant ``tau``, so the DC gain is ``1 + fraction`` (the creep adds to the
    electrochemical model's displacement, which the controllers were designed from).

    Parameters
    ----------
    fraction : float
        The creep as a share of the instantaneous displacement [1], > 0.
    tau : float
        Its time constant [s], > 0.

    Returns
    -------
    control.TransferFunction
        ``((1 + fraction) + tau s) / (tau s + 1)`` (continuous time).

    Examples
    --------
    >>> import control as ct
    >>> G = creep(0.2, 10.0)
    >>> round(float(ct.dcgain(G)), 12), G.num[0][0].tolist()
    (1.2, [10.0, 1.2])
    """
    a = check_float(fraction, "fraction", "1", positive=True)
    t = check_float(tau, "tau", "s", positive=True)
    return ct.tf([t, 1.0 + a], [t, 1.0])


def sensor_lag(tau: float) -> ct.TransferFunction:
    """A first-order sensor: ``1 / (tau s + 1)``.

    Parameters
    ----------
    tau : float
        Time constant [s], > 0.

    Returns
    -------
    control.TransferFunction
        The sensor (continuous time).

    Examples
    --------
    >>> sensor_lag(0.03).den[0][0].tolist()
    [0.03, 1.0]
    """
    t = check_float(tau, "tau", "s", positive=True)
    return ct.tf([1.0], [t, 1.0])


def lab_effects(t_end: float = 30.0, names: Sequence[str] | None = None, seed: int = 0,
                **kw) -> list[LabEffect]:
    """The paper's case with each lab effect in turn, and with all of them together.

    Built on :func:`polyctl.sim.scenarios.paper` (Table 1 plant, ``D x 0.8`` from 10 s, the
    paper's reference of 0.1 mm): ``"ideal"`` (nothing added, the baseline); a bender mode
    (:func:`bender_mode`, zeta 0.05) at 5, 3, 2 and 1 Hz as ``mechanics``; a first-order sensor
    (:func:`sensor_lag`) of 30 ms and 200 ms; a transport delay of 1, 3, 10 and 20 samples of
    10 ms; measurement noise of 3% of the reference; viscoelastic creep (:func:`creep`, 20% over
    :data:`CREEP_TAU`, illustrative) as ``mechanics``; a voltage limit of 0.4 V (in the
    :class:`~polyctl.regulator.settings.STRSettings`, which the physical controllers take too:
    :func:`~polyctl.sim.scenario.physical_settings`); ``"combined"``: a 5 Hz mode, a 30 ms
    sensor, 3 samples of delay and 1% noise; and the nonlinear plants
    (:data:`NONLINEAR_EFFECT_NAMES`, illustrative, not measured): ``"large signal"``, the
    illustrative :class:`~polyctl.model.large_signal.LargeSignalActuator` in place of Table 1
    (on :func:`~polyctl.sim.scenarios.paper_nominal`: its parameters follow its level, there is
    no change of ``D``), ``"hysteresis"``, the paper's case with
    :meth:`Hysteresis.illustrative <polyctl.model.hysteresis.Hysteresis.illustrative>` of its
    reference, ``"large stroke"``, :func:`~polyctl.sim.scenarios.large_stroke` (0.25 mm across
    the redox range), and ``"lab actuator"``: the large stroke with hysteresis, the 5 Hz mode,
    the 30 ms sensor, 3 samples of delay and 1% noise.

    Parameters
    ----------
    t_end : float
        Duration of each run [s]; the table's error is taken from 15 s (5 s after the change of
        ``D`` at 10 s), so ``t_end`` must exceed 15.
    names : sequence of str, optional
        The effects to build, from :data:`LAB_EFFECT_NAMES`; None for all of them.
    seed : int
        Seed of the measurement noise.
    **kw
        Any other field of :class:`~polyctl.sim.scenario.Scenario`, for every scenario.

    Returns
    -------
    list of LabEffect
        ``(name, effect, scenario)`` in the order of :data:`LAB_EFFECT_NAMES` (of ``names``
        where given); each scenario is named ``name``.

    Raises
    ------
    ValueError
        An unknown name, or ``t_end`` of 15 s or less.

    Examples
    --------
    >>> [e.name for e in lab_effects()][:3]
    ['ideal', 'mode 5 Hz', 'mode 3 Hz']
    >>> e = lab_effects(names=["combined"])[0]
    >>> e.scenario.delay_samples(), round(e.scenario.noise_std / e.scenario.reference_amplitude, 12)
    (3, 0.01)
    """
    t_end = check_float(t_end, "t_end", "s", positive=True)
    if t_end <= ERROR_FROM:
        raise ValueError(f"t_end must exceed 15 s (the error is taken from 15 s), got {t_end!r}")
    wanted = LAB_EFFECT_NAMES if names is None else tuple(names)
    unknown = [n for n in wanted if n not in LAB_EFFECT_NAMES]
    if unknown:
        raise ValueError(f"unknown lab effects {unknown}; valid: {list(LAB_EFFECT_NAMES)}")
    amp = paper(t_end=t_end).reference_amplitude
    dt = 0.01
    specs = {"ideal": ("none: the small-signal model itself", {})}
    for f in (5, 3, 2, 1):
        specs[f"mode {f} Hz"] = (f"bender mode at {f} Hz, zeta {MODE_ZETA}",
                                 {"mechanics": bender_mode(float(f))})
    for ms in (30, 200):
        specs[f"sensor {ms} ms"] = (f"first-order sensor lag of {ms} ms",
                                    {"sensor": sensor_lag(ms / 1000.0)})
    for n in (1, 3, 10, 20):
        specs[f"delay {n}"] = (f"transport delay of {n} sample{'s' if n > 1 else ''} "
                               f"({n * 10} ms)", {"delay": round(n * dt, 12)})
    specs["noise 3%"] = ("measurement noise, std 3% of the reference",
                         {"noise_std": 0.03 * amp, "seed": seed})
    specs["limit 0.4 V"] = ("voltage limit of 0.4 V",
                            {"settings": STRSettings.default(ActuatorParams.paper(),
                                                             v_limit=0.4)})
    specs["creep 20%"] = (f"viscoelastic creep of 20% over {CREEP_TAU:g} s (illustrative)",
                          {"mechanics": creep(0.2, CREEP_TAU)})
    specs["combined"] = ("5 Hz mode + 30 ms sensor + 3 samples delay + 1% noise",
                         {"mechanics": bender_mode(5.0), "sensor": sensor_lag(0.03),
                          "delay": 0.03, "noise_std": 0.01 * amp, "seed": seed})
    big = LargeSignalActuator.illustrative(ActuatorParams.paper())
    stroke = 2.5e-4  # the peak of large_stroke's reference [m]

    # the scenario each effect is built on: the paper's case, unless the effect names another
    def nominal_big(**f):  # its parameters follow the level: no schedule of D
        return paper_nominal(t_end=t_end, **f).replace(params=big)

    def stroke_big(**f):
        return large_stroke(t_end=t_end, model=big, **f)

    bases = {"large signal": nominal_big, "large stroke": stroke_big, "lab actuator": stroke_big}
    specs["large signal"] = ("large-signal actuator (illustrative curves), no change of D", {})
    specs["hysteresis"] = ("Duhem hysteresis (illustrative: half-width 5% of the reference)",
                           {"hysteresis": Hysteresis.illustrative(amp)})
    specs["large stroke"] = ("large strokes (0.25 mm) across the redox range, large-signal "
                             "actuator", {})
    specs["lab actuator"] = ("large stroke + hysteresis + 5 Hz mode + 30 ms sensor + 3 samples "
                             "delay + 1% noise",
                             {"hysteresis": Hysteresis.illustrative(stroke),
                              "mechanics": bender_mode(5.0), "sensor": sensor_lag(0.03),
                              "delay": 0.03, "noise_std": 0.01 * stroke, "seed": seed})
    out = []
    for name in wanted:
        effect, fields = specs[name]
        base = bases.get(name, lambda **f: paper(t_end=t_end, **f))
        out.append(LabEffect(name, effect, base(**{**kw, **fields}).replace(name=name)))
    return out


class ScenarioTable(list):
    """Rows of a study, one dict per (scenario, controller) with at least ``scenario`` and
    ``controller``: the base of :class:`LabEffectsTable` and
    :class:`~polyctl.sim.margins.MarginsTable`.

    Examples
    --------
    >>> t = ScenarioTable([dict(scenario="ideal", controller="str"),
    ...                    dict(scenario="ideal", controller="fixed")])
    >>> t.scenarios(), t.controllers()
    (['ideal'], ['str', 'fixed'])
    """

    def controllers(self) -> list[str]:
        """The controllers, in the order of the rows.

        Returns
        -------
        list of str
            Controller names.
        """
        return list(dict.fromkeys(r["controller"] for r in self))

    def scenarios(self) -> list[str]:
        """The scenarios, in the order of the rows.

        Returns
        -------
        list of str
            Scenario names.
        """
        return list(dict.fromkeys(r["scenario"] for r in self))

    def row(self, scenario: str, controller: str, t: float | None = None) -> dict:
        """The row of one scenario and controller (at the instant ``t`` [s]; None: the first).

        Parameters
        ----------
        scenario, controller : str
            Their names.
        t : float, optional
            The instant of the margins [s], for a table of several.

        Returns
        -------
        dict
            The row.

        Raises
        ------
        KeyError
            No such row.
        """
        for r in self:
            if (r["scenario"] == scenario and r["controller"] == controller
                    and (t is None or r.get("t") == t)):
                return r
        raise KeyError(f"no row for scenario {scenario!r} and controller {controller!r}"
                       + ("" if t is None else f" at t={t!r} s"))


class LabEffectsTable(ScenarioTable):
    """The rows of :func:`lab_effects_table`, one dict per (scenario, controller); printable.

    Each row has ``scenario``, ``effect``, ``controller``, ``rms_err_pct`` (RMS of
    ``y - G_m r`` from 15 s [% of the reference]), ``peak_V`` (largest ``|V|`` [V]),
    ``diverged`` (bool), ``failure`` (the error of a run that raised, else ``""``) and
    ``fallback`` (the first failure the supervisor declared, ``"limit_cycle at 3.19 s"``, after
    which its fallback law ran; ``""`` for none). A run that raised has no metrics: its
    ``rms_err_pct`` and ``peak_V`` are NaN and ``diverged`` is True, so a NaN is never silent.

    Examples
    --------
    >>> t = LabEffectsTable([dict(scenario="ideal", effect="none", controller="str",
    ...                           rms_err_pct=1.39, peak_V=0.503, diverged=False, failure="")])
    >>> print(t)
    effect  str
    ------  ------------
    ideal   1.39% 0.50 V
    """

    @staticmethod
    def cell(row: dict) -> str:
        """One cell of the text table: ``"1.39% 0.50 V"``, ``"diverged"`` with what is known, and
        ``" (fallback at 3.19 s)"`` where the supervisor took over.

        Parameters
        ----------
        row : dict
            A row.

        Returns
        -------
        str
            The cell.
        """
        if row["failure"]:
            return "diverged (raised)"
        told = row.get("fallback", "")
        took = f" (fallback at {told.split(' at ')[-1]})" if told else ""
        if row["diverged"]:
            return f"diverged ({row['rms_err_pct']:.2g}%, {row['peak_V']:.2g} V){took}"
        return f"{row['rms_err_pct']:.3g}% {row['peak_V']:.2f} V{took}"

    def _grid(self):
        ctrls = self.controllers()
        head = ["effect"] + ctrls
        body = [[s] + [self.cell(self.row(s, c)) for c in ctrls] for s in self.scenarios()]
        return head, body

    def __str__(self) -> str:
        head, body = self._grid()
        w = [max(len(r[i]) for r in [head] + body) for i in range(len(head))]
        lines = ["  ".join(x.ljust(w[i]) for i, x in enumerate(r)).rstrip()
                 for r in [head, ["-" * n for n in w]] + body]
        return "\n".join(lines)

    def to_markdown(self) -> str:
        """The table as markdown: one line per effect, one column per controller, each cell
        ``RMS error % / peak V`` or ``diverged``.

        Returns
        -------
        str
            The markdown table.
        """
        head, body = self._grid()
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(r) + " |" for r in body]
        return "\n".join(lines)

    def to_pandas(self):
        """The rows as a :class:`pandas.DataFrame` (pandas is optional).

        Returns
        -------
        pandas.DataFrame
            One row per (scenario, controller).
        """
        import pandas as pd  # optional dependency, only here

        return pd.DataFrame(list(self))


def _first_failure(events) -> str:
    """``"kind at t s"`` of the first failure the supervisor declared, or ``""``."""
    for t, kind, _ in events:
        if kind not in ("limit", "fallback"):
            return f"{kind} at {t:.3g} s"
    return ""


def _summary(result) -> dict:
    """:func:`~polyctl.sim.sweeps.metrics_only` with the RMS of ``y - y_model`` from
    :data:`ERROR_FROM` in reference amplitudes (``"rms_err_study_rel"``)."""
    out = metrics_only(result)
    k = result.time >= ERROR_FROM
    err = result.y[k] - result.y_model[k]
    rms = math.sqrt(float(err @ err) / err.size) if err.size else math.nan
    out["metrics"]["rms_err_study_rel"] = rms / result.scenario.reference_amplitude
    return out


def _row(effect: LabEffect, controller: str, entry) -> dict:
    row = {"scenario": effect.name, "effect": effect.effect, "controller": controller}
    if isinstance(entry, SweepFailure):
        return {**row, "rms_err_pct": math.nan, "peak_V": math.nan, "diverged": True,
                "failure": entry.error, "fallback": ""}
    m = entry["metrics"]
    rms = 100.0 * float(m["rms_err_study_rel"])
    peak = float(m["max_abs_V"])
    diverged = bool(m.get("diverged", 0.0)) or not rms <= DIVERGED_PCT
    return {**row, "rms_err_pct": rms, "peak_V": peak, "diverged": diverged, "failure": "",
            "fallback": _first_failure(entry.get("events", ()))}


def physical_design_for(scenario: Scenario, dt: float | None = None, **kw) -> PhysicalDesign:
    """:func:`~polyctl.regulator.physical_design.design_physical` for what a scenario declares:
    its mechanics, sensor, delay and noise taken as known to the designer (measured in the lab,
    e.g. by :mod:`polyctl.identify`), at its nominal parameters and reference model.

    Parameters
    ----------
    scenario : Scenario
        A scenario built from :class:`~polyctl.ActuatorParams` (``params``).
    dt : float, optional
        Sample time [s] of the digital law; default the scenario's ``dt``.
    **kw
        Passed to :func:`~polyctl.regulator.physical_design.design_physical`
        (``sensitivity_max``, ``noise_voltage_max``, ``lam_max``).

    Returns
    -------
    PhysicalDesign
        Its ``settings`` go into ``scenario.replace(physical=...)``.

    Raises
    ------
    ValueError
        A scenario with a plant of its own (no physical parameters to design from).

    Examples
    --------
    >>> from polyctl.sim.studies import physical_design_for, bender_mode
    >>> d = physical_design_for(pc.scenarios.paper(mechanics=bender_mode(2.0)))
    >>> d.met, d.lam < 20.0
    (True, True)
    """
    if scenario.plant is not None:
        raise ValueError(f"scenario {scenario.name or 'scenario'!r} has a plant of its own; the "
                         f"physical law is designed from ActuatorParams (params=)")
    dt = scenario.dt if dt is None else dt
    return design_physical(scenario.params, dt, mechanics=scenario.mechanics,
                           sensor=scenario.sensor, delay=scenario.delay,
                           noise_std=scenario.noise_std,
                           base=physical_settings(scenario).replace(adapt=True), **kw)


def lab_effects_table(controllers: Sequence[str] = STUDY_CONTROLLERS, t_end: float = 30.0,
                      names: Sequence[str] | None = None, progress: bool = False,
                      supervisor: bool | dict | None = None, design: bool = False,
                      engine: str = "digital",
                      **kw) -> LabEffectsTable:
    """Each controller on each lab effect of :func:`lab_effects`: error, peak voltage, divergence.

    Runs :func:`polyctl.sweep` on the exact ``"digital"`` engine (the plant sampled exactly with
    its mechanics, sensor and delay, the regulators at 10 ms), or on the batched ``"sampled"``
    engine, which folds the same mechanics, sensor and delay into its exact linear block and
    runs the laws unsupervised (the numbers of ``supervisor=False`` on the digital engine, to
    the engines' agreement, several times faster). A run counts as diverged when it
    raised (a ``FloatingPointError`` of a voltage that left the float range, recorded in
    ``failure``), when its ``diverged`` metric is set (the error exceeded
    :data:`polyctl.sim.metrics.DIVERGED_REL` reference amplitudes), or when its RMS error after
    15 s exceeds :data:`DIVERGED_PCT`.

    Parameters
    ----------
    controllers : sequence of str
        Named controllers that run on the digital engine (``"str"``, ``"fixed"``,
        ``"physical"``, ``"physical_fixed"``, ...).
    t_end : float
        Duration of each run [s], > 15.
    names : sequence of str, optional
        The effects (:data:`LAB_EFFECT_NAMES`); None for all.
    progress : bool
        Show a progress bar (:func:`polyctl.sweep`).
    supervisor : bool or dict, optional
        The digital engine's ``supervisor`` option (:class:`polyctl.regulator.Supervisor`):
        True (the default there, None) runs each controller behind the supervisor and fills
        the ``fallback`` column with its first declared failure; False runs the laws as they
        are (how they fail unsupervised). The sampled engine has no supervisor: None or False.
    design : bool
        True runs the physical controllers designed for what each scenario declares
        (:func:`physical_design_for`: ``lam`` and the low-pass from the mechanics, sensor,
        delay and noise, taken as known); False (default) with the default settings.
    engine : {"digital", "sampled"}
        The engine of the sweep.
    **kw
        Passed to :func:`lab_effects` (``seed``, fields of the scenarios).

    Returns
    -------
    LabEffectsTable
        One row per (scenario, controller), scenarios in order and controllers within each;
        ``print(table)`` gives the text table, ``table.to_markdown()`` the markdown one.

    Raises
    ------
    ValueError
        No controller, an unknown engine, or a supervisor asked of the sampled engine.

    Examples
    --------
    >>> t = lab_effects_table(["fixed"], t_end=16.0, names=["ideal", "delay 3"])
    >>> [(r["scenario"], r["controller"], r["diverged"]) for r in t]
    [('ideal', 'fixed', False), ('delay 3', 'fixed', False)]
    >>> print(t)  # doctest: +SKIP

    The same on the batched engine, unsupervised:

    >>> t = lab_effects_table(["fixed"], t_end=16.0, names=["delay 3"], engine="sampled")
    >>> t.row("delay 3", "fixed")["diverged"]
    False
    """
    controllers = list(controllers)
    if not controllers:
        raise ValueError("controllers must name at least one controller")
    check_choice(engine, "engine", ("digital", "sampled"))
    options = {}
    if engine == "digital":
        options["supervisor"] = True if supervisor is None else supervisor
    elif supervisor not in (None, False):
        raise ValueError(f"supervisor={supervisor!r}: the sampled engine runs the laws as they "
                         f"are (no supervisor); give supervisor=False or None, or "
                         f"engine='digital'")
    effects = lab_effects(t_end=t_end, names=names, **kw)
    if check_bool(design, "design"):
        effects = [e._replace(scenario=e.scenario.replace(
            physical=physical_design_for(e.scenario).settings)) for e in effects]
    with warnings.catch_warnings():
        # failed runs are rows of the table (diverged, with the error), not a warning
        warnings.simplefilter("ignore", SweepWarning)
        runs = sweep([e.scenario for e in effects], controllers, progress=progress,
                     engine=engine, keep=_summary, **options)
    table = LabEffectsTable()
    for i, e in enumerate(effects):
        for c in controllers:
            table.append(_row(e, c, runs[c][i]))
    return table

"""The paper's figures: functions that return data, and separate functions that draw them.

- Fig. 5: the self-tuning regulator on the nominal plant and with D dropping 20% at t = 10 s
  (:func:`fig5_data`, :func:`fig5_plot`).
- Fig. 6: STR against the fixed model-following controller (and the oracle redesign) on both
  (:func:`fig6_data`, :func:`fig6_plot`: :func:`polyctl.plotting.controllers_plot`).
- Bode and step comparison of the reduced models against the exact model
  (:mod:`polyctl.model.analysis`, drawn by :mod:`polyctl.plotting`).
- Beyond the paper: the controllers on the physical model against the STR, with their health
  estimates (:func:`physical_data`, :func:`physical_plot`).

The plot functions take ``ax=`` and return a :class:`control.ControlPlot`; their titles and labels
come from the scenarios of the results, so they draw other scenarios correctly too.
:func:`reproduce` writes all of them and ``metrics.json``; it is what ``polyctl reproduce`` runs.
"""

from __future__ import annotations

import json
import math
import os
import time

import numpy as np

from .._validate import check_float
from ..model.analysis import bode_comparison_response, step_comparison_response
from ..model.params import ActuatorParams
from ..model.reduction import error_report, error_table
from ..plotting import (
    bode_comparison_plot,
    controller_label,
    controller_style,
    controllers_plot,
    scenario_title,
    step_comparison_plot,
)
from ..sim import scenarios
from ..sim.results import SimulationResult
from ..sim.simulation import simulate

__all__ = ["fig5_data", "fig5_plot", "fig6_data", "fig6_plot", "reproduce", "metrics_table",
           "window_rms", "FIG5_CASES", "FIG6_CASES", "physical_data", "physical_plot",
           "PHYSICAL_CONTROLLERS", "REPRODUCE_RUNS"]

#: Shortest horizon [s] for which the paper comparison has an "after" window.
MIN_T_END = 15.0

#: Cases of :func:`fig5_data`, in drawing order.
FIG5_CASES = ("nominal", "changed")
#: Cases of :func:`fig6_data` (the first item of each key), in drawing order.
FIG6_CASES = ("nominal", "changed")
#: Controllers of :func:`physical_data`.
PHYSICAL_CONTROLLERS = ("physical", "physical_fixed", "physical_oracle")
#: Closed-loop runs :func:`reproduce` makes: Fig. 6's and :func:`physical_data`'s.
REPRODUCE_RUNS = len(FIG6_CASES) * (3 + len(PHYSICAL_CONTROLLERS))


def _cases(t_end: float) -> dict:
    return {"nominal": scenarios.paper_nominal(t_end=t_end), "changed": scenarios.paper(t_end=t_end)}


def fig5_data(t_end: float = 30.0, engine: str | None = None) -> dict:
    """STR runs of Fig. 5 on the paper's nominal plant and on the paper's scenario.

    Parameters
    ----------
    t_end : float
        Duration [s].
    engine : str, optional
        Engine of :func:`polyctl.simulate`.

    Returns
    -------
    dict
        ``{"nominal": result, "changed": result}`` (see :data:`FIG5_CASES`).

    Examples
    --------
    >>> data = fig5_data(t_end=16.0)
    >>> sorted(data), f"{data['changed'].metrics['rms_err_after_rel']:.3f}"
    (['changed', 'nominal'], '0.015')
    """
    return {case: simulate(sc, "str", engine=engine) for case, sc in _cases(t_end).items()}


def fig5_plot(data: dict, ax=None, title=None):
    """Fig. 5: output, tracking error and estimates of one controller on several scenarios.

    Parameters
    ----------
    data : dict
        ``{case: result}`` as :func:`fig5_data` returns; cases missing from
        :data:`FIG5_CASES` are skipped, other keys are drawn after them.
    ax : array of three matplotlib Axes, optional
        Output, error and estimates rows (two if no estimate moves); default a new figure.
    title : str or False, optional
        Default (on a new figure) from the controllers and scenarios drawn.

    Returns
    -------
    control.ControlPlot
        As :func:`polyctl.plotting.controllers_plot` (one column, results overlaid).

    Examples
    --------
    >>> import matplotlib.pyplot as plt
    >>> cplt = fig5_plot(fig5_data(t_end=16.0))
    >>> cplt.axes.shape
    (3, 1)
    >>> plt.close(cplt.figure)
    """
    runs = _ordered(data, FIG5_CASES, "fig5_plot", "case")
    if title is None and ax is None:
        ctrl = dict.fromkeys(controller_label(r.controller) for r in runs)
        title = (f"Fig. 5: {' and '.join(ctrl)} on "
                 + " and on ".join(dict.fromkeys(scenario_title(r.scenario) for r in runs)))
    return controllers_plot(runs, ax=ax, signals=("output", "error", "estimates"), overlay=True,
                            title=title)


def fig6_data(t_end: float = 30.0, engine: str | None = None,
              controllers=("str", "fixed", "oracle")) -> dict:
    """Runs of Fig. 6: each controller on the paper's nominal plant and on the paper's scenario.

    Parameters
    ----------
    t_end : float
        Duration [s].
    engine : str, optional
        Engine of :func:`polyctl.simulate`.
    controllers : sequence of str
        Controller names.

    Returns
    -------
    dict
        ``{(case, controller): result}`` for case in :data:`FIG6_CASES`.

    Examples
    --------
    >>> runs = fig6_data(t_end=16.0, controllers=("str", "fixed"))
    >>> sorted(runs)
    [('changed', 'fixed'), ('changed', 'str'), ('nominal', 'fixed'), ('nominal', 'str')]
    """
    return {(case, c): simulate(sc, c, engine=engine)
            for case, sc in _cases(t_end).items() for c in controllers}


def physical_data(t_end: float = 30.0, engine: str | None = None,
                  controllers=PHYSICAL_CONTROLLERS) -> dict:
    """Runs of the controllers on the physical model, on the cases of Fig. 6.

    Parameters
    ----------
    t_end : float
        Duration [s].
    engine : str, optional
        Engine of :func:`polyctl.simulate` (``"sampled"`` or ``"interconnect"``).
    controllers : sequence of str
        Of :data:`PHYSICAL_CONTROLLERS`.

    Returns
    -------
    dict
        ``{(case, controller): result}`` for case in :data:`FIG6_CASES`.

    Examples
    --------
    >>> runs = physical_data(t_end=16.0, controllers=("physical",))
    >>> sorted(runs), f"{runs[('changed', 'physical')].metrics['rms_err_after_rel']:.1e}"
    ([('changed', 'physical'), ('nominal', 'physical')], '1.2e-03')
    """
    return fig6_data(t_end, engine, controllers)


#: Window of the running RMS error of :func:`physical_plot` [s].
PHYSICAL_RMS_WINDOW = 1.0


def _running_rms(x: np.ndarray, n: int) -> np.ndarray:
    """RMS of ``x`` over the last ``n`` samples (fewer at the start)."""
    c = np.concatenate([[0.0], np.cumsum(np.asarray(x, float) ** 2)])
    k = np.arange(1, x.size + 1)
    lo = np.maximum(k - n, 0)
    return np.sqrt((c[k] - c[lo]) / (k - lo))


def physical_plot(runs: dict, ax=None, title=None):
    """Tracking error of every run on the changed case, and the health estimates of ``D`` and
    ``C`` of the adaptive physical controller against the truth (readings that assume the
    nominal ``h``, ``delta``, ``Cm``: :func:`polyctl.regulator.physical.health`).

    The errors span five decades (the STR's 1%, the physical oracle's 1e-4 %), so the top axes
    draws their running RMS over :data:`PHYSICAL_RMS_WINDOW` on a log scale; every controller
    has its colour of :func:`polyctl.plotting.controller_style`, as in Fig. 6, and the legends
    stand beside the axes, clear of the data.

    Parameters
    ----------
    runs : dict
        ``{(case, controller): SimulationResult}``, e.g. :func:`fig6_data` and
        :func:`physical_data` merged; the ``"changed"`` case is drawn.
    ax : sequence of two matplotlib Axes, optional
        Where to draw (error, health); default a new figure.
    title : str, optional
        Figure title; default from the scenario.

    Returns
    -------
    control.ControlPlot
        Lines ``[[errors...], [health...]]``, the axes (shape ``(2, 1)``) and the figure.

    Raises
    ------
    ValueError
        No run of the ``"changed"`` case.

    Examples
    --------
    >>> import matplotlib.pyplot as plt
    >>> runs = physical_data(t_end=16.0, controllers=("physical",))
    >>> cplt = physical_plot(runs)
    >>> cplt.axes.shape, cplt.axes[1, 0].get_ylabel(), cplt.axes[0, 0].get_yscale()
    ((2, 1), 'estimate / true value', 'log')
    >>> plt.close(cplt.figure)
    """
    import control as ct
    import matplotlib.pyplot as plt

    changed = {c: res for (case, c), res in runs.items() if case == "changed"}
    if not changed:
        raise ValueError("runs must hold results of the 'changed' case, got keys "
                         f"{sorted(runs)}")
    if ax is None:
        fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True, constrained_layout=True)
    else:
        axes = list(ax)
        fig = axes[0].figure
    errs = []
    floor = math.inf
    for c, res in changed.items():
        amp = res.scenario.reference_amplitude
        dt = float(np.median(np.diff(res.time))) if res.time.size > 1 else 1.0
        n = max(1, int(round(PHYSICAL_RMS_WINDOW / dt)))
        err = 100 * _running_rms(res.error, n) / amp
        positive = err[err > 0]
        if positive.size:
            floor = min(floor, float(np.percentile(positive, 1)))
        (ln,) = axes[0].plot(res.time, np.where(err > 0, err, np.nan), lw=1.2,
                             **controller_style(c))
        errs.append(ln)
    axes[0].set_yscale("log")
    if math.isfinite(floor):
        axes[0].set_ylim(bottom=floor / 2)
    for tc in getattr(next(iter(changed.values())).scenario, "change_times", ()):
        axes[0].axvline(tc, color="k", ls=":", lw=1.0)
    axes[0].set_ylabel(f"RMS of $y - G_m r$ over {PHYSICAL_RMS_WINDOW:g} s\n[% of reference]")
    axes[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small",
                   borderaxespad=0.0)
    health = []
    res = changed.get("physical")
    if res is not None:
        colour = controller_style("physical")["color"]  # the estimates of that controller
        for f, ls in (("D", "-"), ("C", "--")):
            (ln,) = axes[1].plot(res.time, res.physical[f] / res.plant_params[f], color=colour,
                                 linestyle=ls,
                                 label=f"{f} estimate / true\n(nominal h, delta, Cm)")
            health.append(ln)
        axes[1].axhline(1.0, color="k", lw=0.5)
        axes[1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small",
                       borderaxespad=0.0)
    axes[1].set_ylabel("estimate / true value")
    axes[1].set_xlabel("time [s]")
    some = next(iter(changed.values()))
    fig.suptitle(title or f"physical-model controllers: {scenario_title(some.scenario)}")
    return ct.ControlPlot([errs, health], np.array(axes).reshape(2, 1), fig)


def fig6_plot(data: dict, ax=None, title=None, signals=("output", "error", "voltage", "estimates")):
    """Fig. 6: the controllers side by side, one column per scenario.

    Parameters
    ----------
    data : dict
        ``{(case, controller): result}`` as :func:`fig6_data` returns; any case or controller
        may be missing (its column or lines are left out).
    ax : array of matplotlib Axes, optional
        Of shape (rows, scenarios); default a new figure.
    title : str or False, optional
        Default (on a new figure) from the controllers drawn.
    signals : sequence of str
        Rows, from :data:`polyctl.plotting.SIGNALS`.

    Returns
    -------
    control.ControlPlot
        As :func:`polyctl.plotting.controllers_plot`.

    Examples
    --------
    >>> import matplotlib.pyplot as plt
    >>> cplt = fig6_plot(fig6_data(t_end=16.0, controllers=("str", "fixed")),
    ...                  signals=("output", "error"))
    >>> cplt.axes.shape
    (2, 2)
    >>> plt.close(cplt.figure)
    """
    runs = _ordered(data, FIG6_CASES, "fig6_plot", "(case, controller)",
                    key=lambda k: k[0] if isinstance(k, tuple) else k)
    if title is None and ax is None:
        ctrl = list(dict.fromkeys(controller_label(r.controller) for r in runs))
        title = "Fig. 6: " + (ctrl[0] if len(ctrl) == 1 else
                              ", ".join(ctrl[:-1]) + " and " + ctrl[-1])
    return controllers_plot(runs, ax=ax, signals=signals, title=title)


def _ordered(data, cases, where: str, what: str, key=lambda k: k) -> list:
    """The results of ``data`` with those of ``cases`` first, in that order."""
    if not isinstance(data, dict):
        raise TypeError(f"{where}: data must be a dict of {what} -> result, got "
                        f"{type(data).__name__}")
    if not data:
        raise ValueError(f"{where}: data is empty; expected results for the cases "
                         f"{list(cases)}")
    rank = {c: i for i, c in enumerate(cases)}
    keys = sorted(data, key=lambda k: rank.get(key(k), len(rank)))  # stable: keeps the rest
    return [data[k] for k in keys]


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    return x


def window_rms(res: SimulationResult, t_start: float, t_stop: float = math.inf) -> float:
    """RMS of the tracking error ``y - y_model`` of a result over ``t_start <= t < t_stop``.

    Parameters
    ----------
    res : SimulationResult
        A closed-loop result (``time`` [s], ``y`` and ``y_model`` [m]).
    t_start : float
        Start of the window [s].
    t_stop : float, optional
        End of the window [s], excluded.

    Returns
    -------
    float
        The RMS error [m]; NaN for an empty window.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> res = SimpleNamespace(time=np.arange(4.0), y=np.array([0.0, 1.0, 1.0, 3.0]), y_model=np.zeros(4))
    >>> window_rms(res, 1.0, 3.0), window_rms(res, 10.0)
    (1.0, nan)
    """
    t = np.asarray(res.time)
    sel = (t >= t_start) & (t < t_stop)
    err = (np.asarray(res.y) - np.asarray(res.y_model))[sel]
    return float(np.sqrt(np.mean(err ** 2))) if err.size else math.nan


def metrics_table(runs: dict, change_at: float = 10.0, settle: float = 5.0) -> str:
    """Plain-text table of :func:`fig6_data` output.

    RMS errors before the change time and from ``settle`` s after it, the same windows for the
    nominal runs, relative to the reference amplitude.

    Parameters
    ----------
    runs : dict
        ``{(case, controller): SimulationResult}`` as :func:`fig6_data` returns.
    change_at : float, optional
        Time of the change [s].
    settle : float, optional
        Time after the change before the second window [s].

    Returns
    -------
    str
        One line per case and controller.

    Examples
    --------
    >>> res = simulate(scenarios.paper(t_end=16.0), "fixed", backend="numpy")
    >>> print(metrics_table({("drop", "fixed"): res}).splitlines()[0])
    case     controller  RMS t<10s  RMS t>=15s   max |V|
    """
    wc = max([len("controller")] + [len(c) for _, c in runs]) + 2
    head = (f"{'case':<9}{'controller':<{wc}}{'RMS t<' + format(change_at, 'g') + 's':>13}"
            f"{'RMS t>=' + format(change_at + settle, 'g') + 's':>14}{'max |V|':>10}")
    lines = [head, "-" * len(head)]
    cases, amps = {}, {}
    for (case, c), res in runs.items():
        amp = res.scenario.reference_amplitude
        before = window_rms(res, 0.0, change_at) / amp
        after = window_rms(res, change_at + settle) / amp
        lines.append(f"{case:<9}{c:<{wc}}{100 * before:>12.3f}%{100 * after:>13.3f}%"
                     f"{res.metrics['max_abs_V']:>9.3f}V")
        cases.setdefault(case, scenario_title(res.scenario))
        amps[f"{1e6 * amp:.3g} um"] = None
    lines.append(f"errors relative to the reference amplitude ({', '.join(amps)}); "
                 + "; ".join(f"{case!r}: {what}" for case, what in cases.items()))
    return "\n".join(lines)


def reproduce(out_dir: str = "out", t_end: float = 30.0, engine: str | None = None,
              dpi: int = 120, verbose: bool = True) -> dict:
    """Write fig5.png, fig6.png, physical.png, bode_full_vs_reduced.png, step_full_vs_reduced.png
    and metrics.json.

    Parameters
    ----------
    out_dir : str
        Folder to write into (made if missing).
    t_end : float
        Closed-loop horizon [s], > :data:`MIN_T_END`.
    engine : str, optional
        Engine of :func:`polyctl.simulate`; None is the sampled engine.
    dpi : int
        Resolution of the PNG files [dots per inch].
    verbose : bool
        Print the error table, the metrics table and the comparison.

    Returns
    -------
    dict
        The metrics written to ``metrics.json``.

    Examples
    --------
    >>> import tempfile
    >>> out = reproduce(tempfile.mkdtemp(), t_end=16.0, verbose=False)
    >>> out["comparison"]["physical_rms_after_at_most_0_3pct"], out["engine"]
    (True, 'sampled')
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    t_end = check_float(t_end, "t_end", "s", positive=True)
    if t_end <= MIN_T_END:
        raise ValueError(f"t_end={t_end!r} s must exceed {MIN_T_END:g} s: the change at 10 s plus "
                         f"5 s of settling before the 'after' window starts")
    os.makedirs(out_dir, exist_ok=True)
    t0 = time.perf_counter()
    p = ActuatorParams.paper()

    def say(msg):
        if verbose:
            print(msg, flush=True)

    say("model reduction: errors against the exact model over 0.01-100 rad/s")
    red = error_report(p)
    say(error_table(red))
    for name, cplt in (
            ("bode_full_vs_reduced.png", bode_comparison_plot(bode_comparison_response(p))),
            ("step_full_vs_reduced.png", step_comparison_plot(step_comparison_response(p)))):
        cplt.figure.savefig(os.path.join(out_dir, name), dpi=dpi)
        plt.close(cplt.figure)

    say(f"\nclosed loop: paper scenario, {t_end:g} s, engine {engine or 'sampled'}")
    runs = fig6_data(t_end=t_end, engine=engine)
    f5 = {"nominal": runs[("nominal", "str")], "changed": runs[("changed", "str")]}
    for name, cplt in (("fig5.png", fig5_plot(f5)), ("fig6.png", fig6_plot(runs))):
        cplt.figure.savefig(os.path.join(out_dir, name), dpi=dpi)
        plt.close(cplt.figure)
    phys_runs = physical_data(t_end=t_end, engine=engine)
    cplt = physical_plot({**runs, **phys_runs})
    cplt.figure.savefig(os.path.join(out_dir, "physical.png"), dpi=dpi)
    plt.close(cplt.figure)
    say(metrics_table({**runs, **phys_runs}))

    s, f = runs[("changed", "str")].metrics, runs[("changed", "fixed")].metrics
    o = runs[("changed", "oracle")].metrics
    comparison = {
        "fixed_nominal_rms_after_window_rel": window_rms(runs[("nominal", "fixed")], 15.0)
        / runs[("nominal", "fixed")].scenario.reference_amplitude,
        "str_nominal_rms_after_window_rel": window_rms(runs[("nominal", "str")], 15.0)
        / runs[("nominal", "str")].scenario.reference_amplitude,
        "str_over_fixed_rms_after": s["rms_err_after"] / f["rms_err_after"],
        "str_over_oracle_rms_after": s["rms_err_after"] / o["rms_err_after"],
        "str_over_fixed_rms_before": s["rms_err_before"] / f["rms_err_before"],
        "str_rms_after_below_5pct": bool(s["rms_err_after_rel"] < 0.05),
        "str_at_most_half_of_fixed_after": bool(s["rms_err_after"] <= 0.5 * f["rms_err_after"]),
        "estimates_within_bounds": bool(s["theta_within_bounds"] == 1.0),
    }
    ph = phys_runs[("changed", "physical")].metrics
    comparison.update({
        "physical_over_str_rms_after": ph["rms_err_after"] / s["rms_err_after"],
        "physical_rms_after_at_most_0_3pct": bool(ph["rms_err_after_rel"] <= 0.003),
        "physical_health_D_err_after": ph["health_D_err"],
        "physical_health_C_err_after": ph["health_C_err"],
    })
    say("\nSTR / fixed, RMS error from 15 s: {:.3f}; STR / oracle: {:.3f}; "
        "STR / fixed before the change: {:.3f}".format(
            comparison["str_over_fixed_rms_after"], comparison["str_over_oracle_rms_after"],
            comparison["str_over_fixed_rms_before"]))
    say("physical / STR, RMS error from 15 s: {:.3f}; health estimates from 15 s within "
        "{:.1%} (D) and {:.1%} (C) of the truth, assuming the nominal h, delta, Cm; model "
        "identifiable {:.0%} and valid {:.0%} of the run".format(
            comparison["physical_over_str_rms_after"], ph["health_D_err"], ph["health_C_err"],
            ph["identifiable_fraction"], ph["valid_fraction"]))
    out = {
        "params": p.as_dict(),
        "reduction_errors": red,
        "closed_loop": {f"{case}/{c}": res.metrics
                        for (case, c), res in {**runs, **phys_runs}.items()},
        "comparison": comparison,
        "t_end": t_end,
        "engine": engine or "sampled",
        "wall_time_s": time.perf_counter() - t0,
    }
    with open(os.path.join(out_dir, "metrics.json"), "w") as fh:
        json.dump(_jsonable(out), fh, indent=2)
    say(f"\nwrote fig5.png, fig6.png, physical.png, bode_full_vs_reduced.png, "
        f"step_full_vs_reduced.png, metrics.json to {out_dir} in {out['wall_time_s']:.1f} s")
    return out

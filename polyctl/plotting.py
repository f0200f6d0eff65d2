"""Figures of polyctl's results, drawn the way python-control draws its own.

Every ``*_plot`` function takes the data to draw, an optional ``ax=`` (a matplotlib Axes or an
array of them, of the shape the function documents) and returns a :class:`control.ControlPlot`
(``cplt.lines``, ``cplt.axes``, ``cplt.figure``, ``cplt.legend``). Without ``ax`` a new figure is
made and given a title; with ``ax`` the figure is left as it is unless ``title`` is passed.

- :func:`bode_comparison_plot`: :func:`polyctl.model.analysis.bode_comparison_response` through
  :func:`control.bode_plot`;
- :func:`step_comparison_plot`: :func:`polyctl.model.analysis.step_comparison_response` through
  :func:`control.time_response_plot`;
- :func:`controllers_plot`: closed-loop results of one or several controllers on one or several
  scenarios (output, tracking error, voltage, estimates);
- :func:`margins_plot`: the margins of the frozen loop over a run
  (:func:`polyctl.sim.margins.margins`).

Titles and legends come from the data: models by their ``sysname``, scenarios by their ``name``
and their schedule's ``describe()`` (:func:`scenario_title`), controllers by their name
(:func:`controller_label`), RMS errors with their window.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence

import control as ct
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.lines import Line2D
from matplotlib.ticker import FuncFormatter

from ._validate import check_str
from .model.params import ActuatorParams
from .sim.margins import MarginSeries
from .sim.montecarlo import MonteCarloResult
from .sim.results import SimulationResult
from .sim.scenario import Scenario

__all__ = ["bode_comparison_plot", "step_comparison_plot", "controllers_plot", "monte_carlo_plot",
           "margins_plot",
           "SIGNALS", "describe_schedule", "scenario_title", "controller_label", "controller_style"]

#: Rows :func:`controllers_plot` can draw, in this order.
SIGNALS = ("output", "error", "voltage", "estimates")

#: Display name, short name, colour and line style of the known controllers: the one style table
#: of every figure (:func:`controller_style`), so a controller has one colour everywhere.
_CONTROLLERS = {
    "str": ("STR", "STR", "C3", "-"),
    "fixed": ("fixed model following", "fixed", "C0", "--"),
    "oracle": ("oracle redesign", "oracle", "C2", ":"),
    "physical": ("physical-model adaptive", "physical", "C1", "-"),
    "physical_fixed": ("physical model, fixed", "physical fixed", "C4", "--"),
    "physical_oracle": ("physical model, oracle", "physical oracle", "C5", ":"),
}
_OTHER_COLOURS = ("C6", "C8", "C9", "C7")
#: Colours of the scenarios when one controller runs on several (overlaid).
_SCENARIO_COLOURS = ("C0", "C3", "C2", "C1", "C4", "C5", "C6", "C8", "C9")
#: Colours of the four estimates (apart from the controllers' colours).
_THETA_COLOURS = ("tab:purple", "tab:brown", "tab:olive", "tab:cyan")
_THETA_NAMES = (r"$\hat a_1$", r"$\hat a_2$", r"$\hat b_1$", r"$\hat b_2$")
#: Dash patterns of the compared models, drawn in order, each later line thinner: with the markers
#: below, a model lying on an earlier one still shows (series N=2 and the paper's reduction have
#: step responses within 0.03% of each other).
_MODEL_STYLES = ((0, (7, 2)), (0, (1, 1.3)), (0, (4, 1.5)), (0, (6, 1.5, 1, 1.5)), (0, (2, 1.5)),
                 (0, (8, 2, 1, 2, 1, 2)), (0, (12, 3)))
#: Markers of the compared models, spread along each curve at staggered places, so that curves
#: lying on each other stay apart.
_MODEL_MARKERS = ("o", "s", "^", "D", "v", "P", "X")
_REFERENCE_STYLE = dict(color="k", linestyle="-", linewidth=1.6, alpha=0.85)
_MM = 1e3
_UM = 1e6


# -- labels -----------------------------------------------------------------------------------------

def describe_schedule(schedule: Callable[[float], ActuatorParams] | None) -> str:
    """Short label of a parameter schedule, e.g. ``"D x 0.8 from t = 10 s"``.

    Parameters
    ----------
    schedule : callable or None
        None (the nominal plant), an object with ``describe()`` (every schedule of
        :mod:`polyctl.sim.schedules`), one that wraps such a schedule as ``source`` (a held
        schedule), or any callable (named by its name).

    Returns
    -------
    str

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> describe_schedule(None)
    'nominal plant'
    >>> describe_schedule(pc.schedules.Steps(p, [(10.0, {"D": 0.8})]))
    'D x 0.8 from t = 10 s'
    """
    if schedule is None:
        return "nominal plant"
    describe = getattr(schedule, "describe", None)
    source = getattr(schedule, "source", None)
    if source is not None and source is not schedule:
        period = getattr(schedule, "period", None)
        held = f", held every {period:g} s" if isinstance(period, (int, float)) else ""
        return describe_schedule(source) + held
    if callable(describe):
        text = describe()
        if isinstance(text, str) and text:
            return text
    name = getattr(schedule, "__name__", None) or type(schedule).__name__
    return f"schedule {name}"


def scenario_title(scenario: Scenario) -> str:
    """Title of a scenario for figures: its ``name`` and what its schedule does.

    ``"paper: D x 0.8 from t = 10 s"``, ``"nominal plant"`` (a scenario named "nominal" without a
    schedule), with ``", noise 1 um"`` when the scenario has measurement noise.

    Parameters
    ----------
    scenario : Scenario
        Any object with ``name``, ``schedule`` and ``noise_std`` [m] (missing ones are skipped).

    Returns
    -------
    str

    Examples
    --------
    >>> scenario_title(pc.scenarios.paper())
    'paper: D x 0.8 from t = 10 s'
    >>> p = pc.ActuatorParams.paper()
    >>> scenario_title(pc.Scenario(params=p, t_end=20.0, name="nominal", noise_std=1e-6))
    'nominal plant, noise 1 um'
    """
    what = describe_schedule(getattr(scenario, "schedule", None))
    name = getattr(scenario, "name", "") or ""
    # a name that only repeats "nominal plant" is left out
    repeats = what == "nominal plant" and name.lower().startswith("nominal")
    title = f"{name}: {what}" if name and not repeats else what
    noise = getattr(scenario, "noise_std", 0.0) or 0.0
    if noise > 0:
        title += f", noise {_UM * noise:.3g} um"
    return title


def controller_label(name: str, short: bool = False) -> str:
    """Display name of a controller (``"str"`` -> ``"STR"``); unknown names are kept.

    Parameters
    ----------
    name : str
        Controller name as in :func:`polyctl.simulate`.
    short : bool
        The short form used in compact text (``"fixed"`` instead of "fixed model following").

    Returns
    -------
    str
        The display name.

    Examples
    --------
    >>> controller_label("str"), controller_label("fixed", short=True), controller_label("mine")
    ('STR', 'fixed', 'mine')
    """
    known = _CONTROLLERS.get(name)
    if known is None:
        return str(name)
    return known[1] if short else known[0]


def controller_style(name: str) -> dict:
    """Colour, line style and label of a controller in every figure of polyctl.

    Parameters
    ----------
    name : str
        Controller name as in :func:`polyctl.simulate`; an unknown name gets a dash-dotted grey.

    Returns
    -------
    dict
        ``color``, ``linestyle`` and ``label``, keyword arguments of
        :meth:`matplotlib.axes.Axes.plot`.

    Examples
    --------
    >>> controller_style("str")
    {'color': 'C3', 'linestyle': '-', 'label': 'STR'}
    """
    label, _, colour, ls = _CONTROLLERS.get(name, (str(name), str(name), "C7", "-."))
    return {"color": colour, "linestyle": ls, "label": label}


# -- shared helpers ---------------------------------------------------------------------------------

def _axes_array(ax, shape: tuple, what: str, figsize, sharex=True, sharey=False):
    """``(figure, axes array of shape, created)`` from the ``ax`` keyword."""
    if ax is None:
        fig, axs = plt.subplots(*shape, squeeze=False, sharex=sharex, sharey=sharey,
                                figsize=figsize, layout="constrained")
        return fig, axs, True
    arr = np.empty(1, dtype=object)
    if isinstance(ax, Axes):
        arr[0] = ax
    else:
        try:
            arr = np.asarray(ax, dtype=object)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.ndim == 0 or isinstance(ax, (str, bytes)):
            raise TypeError(f"ax must be a matplotlib Axes or an array of them ({what}), got "
                            f"{type(ax).__name__} {ax!r}")
    if not all(isinstance(a, Axes) for a in arr.flat):
        raise TypeError(f"ax must be a matplotlib Axes or an array of them ({what}), got "
                        f"{type(ax).__name__} {ax!r}")
    n = int(np.prod(shape))
    if arr.size != n:
        raise ValueError(f"ax must hold {n} Axes ({what}: {shape[0]} x {shape[1]}), got "
                         f"{arr.size}")
    arr = arr.reshape(shape)
    return arr[0, 0].figure, arr, False


def _set_title(fig, title, created: bool, default: str):
    """python-control's rule: a title on a figure made here, or when one is asked for."""
    if title is False:
        return
    if title is None and not created:
        return
    fig.suptitle(default if title is None else check_str(title, "title"))


def _scale_axis(axis, factor: float):
    """Show an axis kept in SI units scaled by ``factor`` (data stay in SI)."""
    axis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{factor * v:.6g}"))


def _outside_legend(ax, handles, labels):
    """A legend to the right of ``ax``, outside the data (None without handles)."""
    if not handles:
        return None
    return ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                     borderaxespad=0.0, fontsize="small")


def _model_style(k: int) -> dict:
    """Style of the ``k``-th compared model (``k = 0`` is the reference: black)."""
    if k == 0:
        return dict(color="k", linestyle="-", linewidth=3.2, zorder=2.0)
    i = k - 1
    return dict(color=f"C{i % 10}", linestyle=_MODEL_STYLES[i % len(_MODEL_STYLES)],
                linewidth=max(1.0, 2.6 - 0.25 * i), zorder=2.0 + 0.01 * k,
                marker=_MODEL_MARKERS[i % len(_MODEL_MARKERS)], markersize=5.5,
                markerfacecolor="white", markeredgewidth=1.2,
                markevery=(0.03 + (0.11 * i / 7) % 0.11, 0.11))


def _restyle(lines, k: int):
    for line in lines:
        line.set(**_model_style(k))


# -- model comparisons ------------------------------------------------------------------------------

def _check_responses(data, kind, what: str, name: str):
    if isinstance(data, kind):
        data = [data]
    if isinstance(data, (str, bytes, Mapping)) or not isinstance(data, (list, tuple)) \
            or not data or not all(isinstance(r, kind) for r in data):
        raise TypeError(f"data must be a {name} (from {what}) or a non-empty list of "
                        f"control.{kind.__name__}, got {type(data).__name__}")
    return list(data)


def bode_comparison_plot(data: ct.FrequencyResponseData | Sequence[ct.FrequencyResponseData],
                         ax: Sequence[Axes] | np.ndarray | None = None, title: str | bool | None = None,
                         legend_loc: str | bool = "lower left") -> ct.ControlPlot:
    """Bode plot of :func:`~polyctl.model.analysis.bode_comparison_response`.

    Magnitude [dB re 1 m/V] and phase [deg] against frequency [rad/s], drawn by
    :func:`control.bode_plot`: the first response (the exact model) as a thick black line, the
    others each in its own colour, dash pattern and width, labelled by ``sysname``.

    Parameters
    ----------
    data : ComparisonBode or list of control.FrequencyResponseData
        SISO responses; the first is the reference.
    ax : array of two matplotlib Axes, optional
        Magnitude and phase axes; default a new figure.
    title : str or False, optional
        Figure title; default (on a new figure) from the responses' names.
    legend_loc : str or False
        Location of the legend in the magnitude axes; False for none.

    Returns
    -------
    control.ControlPlot
        ``lines`` and ``axes`` of shape (2, 1); ``legend`` (2, 1), the legend at [0, 0].

    Examples
    --------
    >>> from polyctl.model import analysis
    >>> p = pc.ActuatorParams.paper()
    >>> resp = analysis.bode_comparison_response(p, {"reduced (paper)": pc.reduced_tf(p)},
    ...                                          omega=np.logspace(-2, 2, 50))
    >>> cplt = bode_comparison_plot(resp)
    >>> cplt.axes.shape, [t.get_text() for t in cplt.legend[0, 0].get_texts()]
    ((2, 1), ['exact (eq. 14)', 'reduced (paper)'])
    >>> cplt.figure.get_suptitle()
    'exact (eq. 14) against 1 rational model'
    >>> plt.close(cplt.figure)
    """
    data = _check_responses(data, ct.FrequencyResponseData,
                            "bode_comparison_response", "ComparisonBode")
    if ax is not None:
        arr = np.asarray(ax, dtype=object) if not isinstance(ax, Axes) else None
        if arr is None or arr.size != 2 or not all(isinstance(a, Axes) for a in arr.flat):
            raise TypeError(f"ax must be two matplotlib Axes (magnitude, phase), got "
                            f"{type(ax).__name__} {ax!r}")
    if title not in (None, False):
        check_str(title, "title")
    fig, axs, created = _axes_array(ax, (2, 1), "magnitude, phase", figsize=(7.5, 6.5))
    cplt = ct.bode_plot(data, ax=axs, dB=True, legend_loc=False,
                        magnitude_label="|y/V| [dB re 1 m/V]", phase_label="phase [deg]",
                        freq_label="frequency [rad/s]")
    for k in range(len(data)):
        _restyle([cplt.lines[0, 0][k], cplt.lines[1, 0][k]], k)
    legend = np.full((2, 1), None, dtype=object)
    if legend_loc is not False:
        legend[0, 0] = axs[0, 0].legend(loc=legend_loc, fontsize="small")
    for a in axs.flat:
        a.grid(True, which="both", alpha=0.3)
    names = [r.sysname for r in data]
    default = (f"{names[0]} against {len(names) - 1} rational model"
               f"{'s' if len(names) > 2 else ''}" if len(names) > 1 else f"Bode plot of {names[0]}")
    _set_title(fig, title, created, default)
    return ct.ControlPlot(cplt.lines, axs, fig, legend=legend)


def step_comparison_plot(data: ct.TimeResponseData | Sequence[ct.TimeResponseData],
                         ax: Axes | Sequence[Axes] | np.ndarray | None = None,
                         title: str | bool | None = None,
                         legend_loc: str | bool = "lower right") -> ct.ControlPlot:
    """Step responses of :func:`~polyctl.model.analysis.step_comparison_response`.

    Tip displacement [mm] (the data stay in metres; the axis shows millimetres) against time [s],
    drawn by :func:`control.time_response_plot`: the first response (the modal plant) as a thick
    black line, the others each in its own colour, dash pattern and width, labelled by
    ``sysname``.

    Parameters
    ----------
    data : ComparisonStep or list of control.TimeResponseData
        SISO responses; the first is the reference.
    ax : matplotlib Axes, optional
        Default a new figure.
    title : str or False, optional
        Figure title; default (on a new figure) from the responses' names.
    legend_loc : str or False
        Location of the legend; False for none.

    Returns
    -------
    control.ControlPlot
        ``lines``, ``axes`` and ``legend`` of shape (1, 1).

    Examples
    --------
    >>> from polyctl.model import analysis
    >>> p = pc.ActuatorParams.paper()
    >>> resp = analysis.step_comparison_response(p, {"reduced (paper)": pc.reduced_tf(p)}, t_end=5.0)
    >>> cplt = step_comparison_plot(resp)
    >>> cplt.axes[0, 0].get_ylabel()
    'tip displacement [mm] for a 1 V step'
    >>> [t.get_text() for t in cplt.legend[0, 0].get_texts()]
    ['modal plant (23 modes)', 'reduced (paper)']
    >>> plt.close(cplt.figure)
    """
    data = _check_responses(data, ct.TimeResponseData,
                            "step_comparison_response", "ComparisonStep")
    if ax is not None:
        arr = np.asarray(ax, dtype=object) if not isinstance(ax, Axes) else np.array([ax])
        if arr.size != 1 or not isinstance(arr.flat[0], Axes):
            raise TypeError(f"ax must be a matplotlib Axes, got {type(ax).__name__}")
    if title not in (None, False):
        check_str(title, "title")
    fig, axs, created = _axes_array(ax, (1, 1), "displacement", figsize=(7.5, 4.5))
    lines = np.empty((1, 1), dtype=object)
    lines[0, 0] = []
    for k, resp in enumerate(data):
        cplt = ct.time_response_plot(resp, ax=axs, plot_inputs=False, legend_loc=False,
                                     label=resp.sysname)
        new = cplt.lines[0, 0]
        _restyle(new, k)
        lines[0, 0] += new
    a = axs[0, 0]
    _scale_axis(a.yaxis, _MM)
    amplitude = _step_amplitude(data[0])
    a.set_ylabel("tip displacement [mm]" + (f" for a {amplitude:g} V step"
                                            if amplitude is not None else ""))
    a.set_xlabel("time [s]")
    a.grid(True, alpha=0.3)
    legend = np.full((1, 1), None, dtype=object)
    if legend_loc is not False:
        legend[0, 0] = a.legend(loc=legend_loc, fontsize="small")
    names = [r.sysname for r in data]
    default = (f"Step response: {names[0]} against {len(names) - 1} rational model"
               f"{'s' if len(names) > 2 else ''}" if len(names) > 1
               else f"Step response of {names[0]}")
    _set_title(fig, title, created, default)
    return ct.ControlPlot(lines, axs, fig, legend=legend)


def _step_amplitude(resp):
    amplitude = getattr(resp, "amplitude", None)
    if amplitude is None and resp.ninputs == 1 and resp.inputs is not None:
        u = np.ravel(resp.inputs)
        amplitude = float(u[-1]) if u.size else None
    return amplitude


# -- closed-loop results ----------------------------------------------------------------------------

_NEEDED = ("time", "r", "y", "y_model", "V", "theta", "controller", "scenario", "metrics")


class _Trace:
    """One result as drawn: its signals (1-D arrays) and its style."""

    def __init__(self, res, index: int):
        missing = [a for a in _NEEDED if not hasattr(res, a)]
        if missing:
            raise TypeError(f"results[{index}] must be a simulation result with attributes "
                            f"{', '.join(_NEEDED)}; {type(res).__name__} has no "
                            f"{', '.join(missing)}")
        self.res = res
        self.time = np.ravel(np.asarray(res.time, float))
        for name in ("r", "y", "y_model", "V"):
            arr = np.ravel(np.asarray(getattr(res, name), float))
            if arr.shape != self.time.shape:
                raise ValueError(f"results[{index}].{name} must have the shape of time "
                                 f"{self.time.shape}, got {arr.shape}")
            setattr(self, name, arr)
        theta = None if res.theta is None else np.asarray(res.theta, float)  # None: no estimates
        if theta is not None and theta.shape != (4, self.time.size):
            raise ValueError(f"results[{index}].theta must have shape (4, {self.time.size}), "
                             f"got {theta.shape}")
        self.theta = theta
        self.error = self.y - self.y_model
        self.controller = str(res.controller)
        self.scenario = res.scenario
        self.scenario_title = scenario_title(res.scenario)
        self.change_times = tuple(float(t) for t in getattr(res.scenario, "change_times", ()))
        self.metrics = dict(res.metrics or {})
        self.label = self.short = self.name = self.color = self.linestyle = ""

    @property
    def adaptive(self) -> bool:
        """Whether the estimates move (the fixed controller's are constant)."""
        return self.theta is not None and bool(np.any(np.ptp(self.theta, axis=1) > 0))

    def rms(self, which: str) -> tuple[float, str, tuple | None]:
        """``(rms [m], window text, (t0, t1) or None for the whole run)``."""
        m, t0, t1 = self.metrics, float(self.time[0]), float(self.time[-1])
        after = m.get("t_after_start", math.nan)
        if which == "after" and _finite(after) and _finite(m.get("rms_err_after")):
            return float(m["rms_err_after"]), f"from t = {after:g} s", (float(after), t1)
        if which == "before" and self.change_times and _finite(m.get("rms_err_before")):
            tc = min(self.change_times)
            return float(m["rms_err_before"]), f"before t = {tc:g} s", (t0, tc)
        value = m.get("rms_err_all")
        if not _finite(value):
            value = float(np.sqrt(np.mean(self.error ** 2)))
        return float(value), f"over {t0:g}-{t1:g} s", None


def _finite(x) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def _as_traces(results) -> list:
    if isinstance(results, Mapping):
        items = list(results.values())
    elif hasattr(results, "time") and hasattr(results, "controller"):
        items = [results]
    elif isinstance(results, (str, bytes)) or not hasattr(results, "__iter__"):
        raise TypeError(f"results must be a simulation result, or a list or dict of them, got "
                        f"{type(results).__name__}")
    else:
        items = list(results)
    if not items:
        raise ValueError("results is empty: nothing to plot")
    return [_Trace(r, i) for i, r in enumerate(items)]


def _style_traces(traces, overlay: bool, labels: Mapping | None):
    """Give each trace a label, a short label, a colour and a line style."""
    controllers = list(dict.fromkeys(t.controller for t in traces))
    scenarios = list(dict.fromkeys(t.scenario_title for t in traces))
    others = iter(_OTHER_COLOURS * (1 + len(controllers)))
    base = {}
    for c in controllers:
        name, short, colour, ls = _CONTROLLERS.get(c, (c, c, None, "-."))
        if labels and c in labels:
            name = short = check_str(labels[c], f"labels[{c!r}]")
        base[c] = (name, short, colour or next(others), ls)
    for t in traces:
        name, short, colour, ls = base[t.controller]
        t.label, t.short, t.name, t.color, t.linestyle = name, short, name, colour, ls
        if overlay and len(scenarios) > 1:
            k = scenarios.index(t.scenario_title)
            t.label = f"{name}, {t.scenario_title}"
            t.short = f"{short}, {t.scenario_title}"
            if len(controllers) == 1:  # colour by scenario; dashed: a plant that does not change
                t.color = _SCENARIO_COLOURS[k % len(_SCENARIO_COLOURS)]
                t.linestyle = "-" if t.change_times else "--"
            else:  # colour by controller, line style by scenario
                t.linestyle = ("-", "--", "-.", ":")[k % 4]


def controllers_plot(results: SimulationResult | Sequence[SimulationResult] | Mapping[str, SimulationResult],
                     ax: Axes | Sequence[Axes] | np.ndarray | None = None,
                     signals: Sequence[str] = SIGNALS, overlay: bool = False, rms: str = "after",
                     labels: Mapping | None = None, title: str | bool | None = None) -> ct.ControlPlot:
    """Controllers on scenarios: output, tracking error, voltage and estimates against time.

    One column per scenario (or a single column with ``overlay``), one row per signal:

    ``"output"``
        tip displacement ``y`` [mm] of each result, with the reference ``r`` and the reference
        model's output ``y_model`` (``G_m r``);
    ``"error"``
        tracking error ``y - y_model`` [um], with the RMS of each result over the window of its
        metrics (``rms``; stated in the label, the window shaded when all share it);
    ``"voltage"``
        applied voltage ``V`` [V];
    ``"estimates"``
        the estimates ``theta`` of the results whose estimates move, relative to the initial
        estimates of the column's first result (the row is left out when no estimate moves).

    Plant changes (``scenario.change_times``) are dotted vertical lines. Column titles are the
    scenarios' (:func:`scenario_title`), line labels the controllers' (:func:`controller_label`).

    Parameters
    ----------
    results : result, list or dict of results
        Objects with ``time`` [s], ``r``, ``y``, ``y_model`` [m], ``V`` [V], ``theta`` (4 x N),
        ``controller``, ``scenario`` and ``metrics`` (as :func:`polyctl.simulate` returns); a
        dict's keys are ignored.
    ax : array of matplotlib Axes, optional
        Of shape (rows, columns): one row per drawn signal, one column per scenario (one with
        ``overlay``). Default: a new figure.
    signals : sequence of str
        Rows to draw, from :data:`SIGNALS`.
    overlay : bool
        Draw every result in one column (each labelled with its controller and scenario).
    rms : {"after", "before", "all"}
        RMS window: from ``metrics["t_after_start"]`` to the end, before the first change, or the
        whole run; "after" and "before" fall back to the whole run for a run without that
        window.
    labels : dict, optional
        ``{controller name: label}`` replacing :func:`controller_label`.
    title : str or False, optional
        Figure title; default (on a new figure) the controllers.

    Returns
    -------
    control.ControlPlot
        ``lines``, ``axes`` and ``legend`` arrays of shape (rows, columns); a legend per row, to
        the right of the last column.

    Examples
    --------
    >>> import polyctl as pc
    >>> sc = pc.scenarios.paper(t_end=20.0)
    >>> runs = [pc.simulate(sc, c) for c in ("str", "fixed")]     # doctest: +SKIP
    >>> cplt = controllers_plot(runs)                             # doctest: +SKIP
    >>> cplt.figure.savefig("controllers.png")                    # doctest: +SKIP
    """
    traces = _as_traces(results)
    if isinstance(signals, str) or not hasattr(signals, "__iter__"):
        raise TypeError(f"signals must be a sequence of names from {list(SIGNALS)}, got "
                        f"{type(signals).__name__} {signals!r}")
    signals = list(dict.fromkeys(signals))
    for s in signals:
        if s not in SIGNALS:
            raise ValueError(f"unknown signal {s!r}; valid: {list(SIGNALS)}")
    if rms not in ("after", "before", "all"):
        raise ValueError(f"unknown rms window {rms!r}; valid: ['after', 'before', 'all']")
    if labels is not None and not isinstance(labels, Mapping):
        raise TypeError(f"labels must be a dict of controller name -> label, got "
                        f"{type(labels).__name__}")
    if title not in (None, False):
        check_str(title, "title")
    overlay = bool(overlay)
    _style_traces(traces, overlay, labels)
    if "estimates" in signals and not any(t.adaptive for t in traces):
        signals.remove("estimates")
    if not signals:
        raise ValueError("no signal to draw: the results have no moving estimates")

    if overlay:
        groups = {"": traces}
    else:
        groups = {}
        for t in traces:
            groups.setdefault(t.scenario_title, []).append(t)
    shape = (len(signals), len(groups))
    fig, axs, created = _axes_array(ax, shape, f"rows {', '.join(signals)} by "
                                    f"{'one column' if overlay else 'scenario'}",
                                    figsize=(4.8 * shape[1] + 2.8, 2.3 * shape[0] + 1.0),
                                    sharex=True, sharey="row")
    lines = np.empty(shape, dtype=object)
    for idx in np.ndindex(shape):
        lines[idx] = []
    legend = np.full(shape, None, dtype=object)
    rms_in_legend = shape[1] == 1
    draw = {"output": _draw_output, "error": _draw_error, "voltage": _draw_voltage,
            "estimates": _draw_estimates}
    extras = {}
    for j, group in enumerate(groups.values()):
        for i, s in enumerate(signals):
            a = axs[i, j]
            lines[i, j] += draw[s](a, group, rms=rms, rms_in_legend=rms_in_legend,
                                   extras=extras.setdefault(s, {}))
            for tc in sorted({tc for t in group for tc in t.change_times}):
                if group[0].time[0] <= tc <= group[0].time[-1]:
                    lines[i, j].append(a.axvline(tc, color="k", ls=":", lw=1.0, zorder=1.5))
                    extras.setdefault("change", True)
            a.grid(True, alpha=0.3)
        titles = list(dict.fromkeys(t.scenario_title for t in group))
        if len(titles) == 1:
            below = axs[0, j].get_title()  # the RMS line when the error row is the first
            axs[0, j].set_title(titles[0] + (f"\n{below}" if below else ""), fontsize="medium")
    for i, s in enumerate(signals):
        first = next(iter(groups.values()))[0]
        axs[i, 0].set_ylabel(_YLABELS[s] if s != "estimates" else
                             f"estimate / {first.name} at t = {first.time[0]:g} s")
        handles, names = _row_legend(axs[i], s, extras.get(s, {}),
                                     i == 0 and extras.get("change", False))
        legend[i, -1] = _outside_legend(axs[i, -1], handles, names)
    for a in axs[-1]:
        a.set_xlabel("time [s]")
    # the scenarios are in the column titles or the labels: the title names the controllers
    _set_title(fig, title, created, _join(dict.fromkeys(t.name for t in traces)))
    if created:
        _fit_width(fig, legend, shape[1])
    return ct.ControlPlot(lines, axs, fig, legend=legend)


def _fit_width(fig, legends, ncols: int):
    """Widen a figure made here so that its axes keep their width beside the outside legends."""
    get_renderer = getattr(fig.canvas, "get_renderer", None)
    if get_renderer is None:  # a canvas that cannot measure text: keep the default size
        return
    renderer = get_renderer()
    widths = [leg.get_window_extent(renderer).width / fig.dpi
              for leg in np.ravel(legends) if leg is not None]
    axes_width = 6.5 if ncols == 1 else 4.8
    fig.set_size_inches(axes_width * ncols + max(widths, default=0.0) + 1.0,
                        fig.get_size_inches()[1])


_YLABELS = {"output": "tip displacement [mm]", "error": "$y - G_m r$ [um]",
            "voltage": "voltage V [V]"}


def _join(words) -> str:
    words = list(words)
    return words[0] if len(words) == 1 else ", ".join(words[:-1]) + " and " + words[-1]


def _references(group):
    """The traces whose ``r`` / ``y_model`` differ from the ones before (usually the first)."""
    out = []
    for t in group:
        if not any(np.array_equal(t.r, u.r) and np.array_equal(t.y_model, u.y_model)
                   for u in out):
            out.append(t)
    return out


def _draw_output(a, group, rms, rms_in_legend, extras):
    lines = []
    refs = _references(group)
    for t in refs:
        suffix = f", {t.scenario_title}" if len(refs) > 1 else ""
        lines += a.plot(t.time, _MM * t.r, color="0.6", lw=1.0, label=f"reference r{suffix}")
        lines += a.plot(t.time, _MM * t.y_model, label=f"reference model $G_m r${suffix}",
                        **_REFERENCE_STYLE)
    for t in group:
        lines += a.plot(t.time, _MM * t.y, color=t.color, ls=t.linestyle, lw=1.4, label=t.label)
    return lines


def _draw_error(a, group, rms, rms_in_legend, extras):
    lines = []
    values = [t.rms(rms) for t in group]
    for t, (value, window, _) in zip(group, values):
        label = t.label + (f": RMS {_UM * value:.3g} um {window}" if rms_in_legend else "")
        lines += a.plot(t.time, _UM * t.error, color=t.color, ls=t.linestyle, lw=1.3, label=label)
    spans = {v[2] for v in values}
    if len(spans) == 1 and None not in spans:
        t0, t1 = spans.pop()
        a.axvspan(t0, t1, color="0.85", alpha=0.45, lw=0, zorder=0)
        extras["window"] = True
    if not rms_in_legend:
        windows = list(dict.fromkeys(v[1] for v in values))
        if len(windows) == 1:
            text = f"RMS {windows[0]}: " + ", ".join(
                f"{t.short} {_UM * v:.3g}" for t, (v, _, _) in zip(group, values)) + " um"
        else:
            text = "RMS: " + ", ".join(f"{t.short} {_UM * v:.3g} um {w}"
                                       for t, (v, w, _) in zip(group, values))
        a.set_title(text, fontsize="small")
    return lines


def _draw_voltage(a, group, rms, rms_in_legend, extras):
    lines = []
    for t in group:
        lines += a.plot(t.time, t.V, color=t.color, ls=t.linestyle, lw=1.2, label=t.label)
    return lines


def _draw_estimates(a, group, rms, rms_in_legend, extras):
    # one scale for the column: the initial estimates of its first result (the design point
    # for the STR), so that the results' estimates compare
    th0 = group[0].theta[:, 0]
    scale = np.where(th0 != 0, th0, 1.0)
    lines = []
    for t in group:
        if not t.adaptive:
            continue
        for k in range(4):
            lines += a.plot(t.time, t.theta[k] / scale[k], color=_THETA_COLOURS[k],
                            ls=t.linestyle, lw=1.3, label=f"{_THETA_NAMES[k]}, {t.label}")
        extras.setdefault("styles", {})[t.label] = t.linestyle
    return lines


def _row_legend(row_axes, signal, extras, changes: bool):
    """Handles and labels of one row's legend: its lines (once each) and the markers."""
    handles, names = [], []
    if signal == "estimates":
        for k in range(4):
            handles.append(Line2D([], [], color=_THETA_COLOURS[k], lw=1.6))
            names.append(_THETA_NAMES[k])
        for label, ls in extras.get("styles", {}).items():
            handles.append(Line2D([], [], color="0.3", ls=ls, lw=1.3))
            names.append(label)
    else:
        for a in row_axes:
            for h, n in zip(*a.get_legend_handles_labels()):
                if n not in names:
                    handles.append(h)
                    names.append(n)
    if signal == "error" and extras.get("window"):
        handles.append(plt.Rectangle((0, 0), 1, 1, color="0.85", alpha=0.45, lw=0))
        names.append("RMS window")
    if changes:
        handles.append(Line2D([], [], color="k", ls=":", lw=1.0))
        names.append("plant change")
    return handles, names


def monte_carlo_plot(result: MonteCarloResult, metric: str = "rms_err_after_rel",
                     baseline: str = "fixed", challenger: str = "str",
                     ax: Sequence[Axes] | np.ndarray | None = None,
                     axes: Sequence[Axes] | np.ndarray | None = None) -> ct.ControlPlot:
    """Empirical CDFs of ``metric`` per controller, and a histogram of challenger / baseline.

    Parameters
    ----------
    result : MonteCarloResult
    metric : str
        A metric name (errors relative to the reference amplitude are shown in % of it).
    baseline, challenger : str
        Controllers compared in the right panel (left blank when one of them did not run).
    ax : array of two matplotlib Axes, optional
        The ECDF and ratio panels; default a new figure.
    axes : array of two matplotlib Axes, optional
        Former name of ``ax`` (deprecated).

    Returns
    -------
    control.ControlPlot
        ``axes`` (1, 2); ``lines`` (1, 2): the ECDF lines, and the ratio-1 line;
        ``legend`` (1, 2): the ECDF legend at [0, 0].

    Examples
    --------
    >>> mc = pc.montecarlo.monte_carlo(n=2, seed=1, t_end=16.0, progress=False, backend="numpy")
    >>> cplt = monte_carlo_plot(mc)
    >>> [a.get_xlabel() for a in cplt.axes.flat]
    ['rms_err_after_rel [% of ref.]', 'rms_err_after_rel: str / fixed']
    >>> plt.close(cplt.figure)
    """
    if not isinstance(result, MonteCarloResult):
        raise TypeError(f"result must be a MonteCarloResult, got {type(result).__name__}")
    if axes is not None:
        if ax is not None:
            raise TypeError("give ax or its former name axes, not both")
        warnings.warn("monte_carlo_plot(axes=...) is deprecated; use ax=...",
                      DeprecationWarning, stacklevel=2)
        ax = axes
    for ms in result.metrics.values():
        if metric not in ms:
            raise ValueError(f"unknown metric {metric!r}; valid: {sorted(ms)}")
    if ax is None:
        fig, axs = plt.subplots(1, 2, figsize=(10, 3.8), squeeze=False, layout="constrained")
    else:
        axs = np.asarray(ax, dtype=object)
        if axs.size != 2 or not all(isinstance(a, Axes) for a in axs.flat):
            raise TypeError(f"ax must be two matplotlib Axes (ECDF, ratio), got "
                            f"{type(ax).__name__} {ax!r}")
        axs = axs.reshape(1, 2)
        fig = axs[0, 0].figure
    lines = np.empty((1, 2), dtype=object)
    lines[0, 0], lines[0, 1] = [], []
    legend = np.full((1, 2), None, dtype=object)
    scale, unit = (100.0, "% of ref.") if metric.endswith("_rel") else (1.0, "")
    a = axs[0, 0]
    for c, ms in result.metrics.items():
        v = np.sort(ms[metric][np.isfinite(ms[metric])]) * scale
        lines[0, 0] += a.step(v, np.arange(1, v.size + 1) / max(v.size, 1), where="post", label=c)
    a.set_xlabel(f"{metric} [{unit}]" if unit else metric)
    a.set_ylabel("fraction of runs")
    a.set_title(f"ECDF over {result.n} draws, change={result.config.get('change')!r}")
    a.grid(True, alpha=0.3)
    legend[0, 0] = a.legend()
    a = axs[0, 1]
    if baseline in result.metrics and challenger in result.metrics:
        x, b = result.metrics[challenger][metric], result.metrics[baseline][metric]
        ok = np.isfinite(x) & np.isfinite(b) & (b > 0)
        ratio = x[ok] / b[ok]
        if ratio.size:
            lo, hi = np.log10(ratio.min()), np.log10(ratio.max())
            bins = np.logspace(lo - 0.05, hi + 0.05, 30)
            a.hist(ratio, bins=bins, color="C2", alpha=0.8)
            a.set_xscale("log")
        lines[0, 1].append(a.axvline(1.0, color="k", lw=1))
        a.set_xlabel(f"{metric}: {challenger} / {baseline}")
        a.set_ylabel("runs")
        wins = float(np.mean(ratio < 1)) if ratio.size else math.nan
        a.set_title(f"{challenger} better in {100 * wins:.0f}% of runs")
    else:
        a.set_axis_off()
    return ct.ControlPlot(lines, axs, fig, legend=legend)


#: Rows of :func:`margins_plot`: key of the series, axis label with its unit.
MARGIN_ROWS = (("gm_db", "gain margin [dB]"), ("pm_deg", "phase margin [deg]"),
               ("disk_margin", "disk margin [1]"))


def margins_plot(series: MarginSeries | Mapping[str, MarginSeries],
                 ax: Sequence[Axes] | np.ndarray | None = None,
                 title: str | bool | None = None) -> ct.ControlPlot:
    """The margins of the frozen loop over a run: gain [dB], phase [deg] and disk margin [1].

    One line per series (a mapping's keys label them, e.g. controller names); a margin below
    zero (the frozen loop unstable at that instant, the sign convention of
    :func:`polyctl.sim.margins.loop_margins`) is drawn against a dashed zero line, and an
    infinite margin (no crossover) is left out. Instants come from the series' ``time`` [s].

    Parameters
    ----------
    series : MarginSeries or mapping of str to MarginSeries
        :func:`polyctl.sim.margins.margins` of one run, or of several by label.
    ax : array of three matplotlib Axes, optional
        The rows (gain, phase, disk margin); default a new figure.
    title : str or bool, optional
        Figure title; None gives one on a new figure, False none.

    Returns
    -------
    control.ControlPlot
        ``axes`` (3, 1); ``lines`` (3, 1): lists of the lines drawn; ``legend`` at [0, 0].

    Raises
    ------
    TypeError
        ``series`` is not a MarginSeries or a mapping of them, or a bad ``ax``.

    Examples
    --------
    >>> from polyctl.sim.margins import MarginSeries
    >>> s = MarginSeries(time=np.array([0.0, 1.0]), gm_db=np.array([10.0, 8.0]),
    ...                  pm_deg=np.array([60.0, np.inf]), disk_margin=np.array([0.9, 0.8]))
    >>> cplt = margins_plot({"fixed": s})
    >>> [a.get_ylabel() for a in cplt.axes[:, 0]]
    ['gain margin [dB]', 'phase margin [deg]', 'disk margin [1]']
    >>> plt.close(cplt.figure)
    """
    if isinstance(series, MarginSeries):
        series = {"": series}
    if not isinstance(series, Mapping) or not all(isinstance(v, MarginSeries)
                                                   for v in series.values()):
        raise TypeError(f"series must be a MarginSeries or a mapping of them, got "
                        f"{type(series).__name__}")
    fig, axs, created = _axes_array(ax, (3, 1), "gain, phase and disk margin", (8.0, 6.5))
    lines = np.empty((3, 1), dtype=object)
    for i in range(3):
        lines[i, 0] = []
    for label, s in series.items():
        t = np.asarray(s["time"], float)
        style = controller_style(label) if label else {"label": None}
        for i, (key, _) in enumerate(MARGIN_ROWS):
            if key not in s:
                continue
            v = np.asarray(s[key], float)
            v = np.where(np.isfinite(v), v, np.nan)
            lines[i, 0] += axs[i, 0].plot(t, v, marker=".", **style)
    for i, (_, ylabel) in enumerate(MARGIN_ROWS):
        a = axs[i, 0]
        a.axhline(0.0, color="k", lw=0.8, ls="--")
        a.set_ylabel(ylabel)
        a.grid(True, alpha=0.3)
    axs[-1, 0].set_xlabel("time of the frozen estimates [s]")
    legend = np.full((3, 1), None, dtype=object)
    if any(series):
        legend[0, 0] = axs[0, 0].legend(fontsize="small")
    _set_title(fig, title, created, "margins of the frozen loop (broken at the plant input)")
    return ct.ControlPlot(lines, axs, fig, legend=legend)

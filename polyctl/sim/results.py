"""Results of closed-loop runs as python-control response objects.

:class:`SimulationResult` is a :class:`control.TimeResponseData` with labelled outputs ``y``,
``y_model``, ``V``, ``r`` (and for the STR ``a1_hat`` ... ``b2_hat``, ``e``), so python-control's
tools work on it (``res.plot()``, ``res.to_pandas()``, ``ct.time_response_plot(res)``,
``res.outputs["y_model"]``), and it keeps polyctl's attributes: ``res.time``, ``res.y`` (the tip
displacement, 1-D), ``res.y_model``, ``res.V``, ``res.r``, ``res.theta`` (4 x N), ``res.metrics``.

:func:`build_result` is the one place where an engine's raw signals become a result: every signal is
checked finite (a run never returns NaN silently) and the metrics are computed.
"""

from __future__ import annotations

import control as ct
import numpy as np
from numpy.typing import ArrayLike

from ..regulator.blocks import THETA_NAMES
from ..regulator.protocol import controller_label
from ..regulator.settings import STRSettings
from ..regulator.supervisor import V_LIMIT_DEFAULT, detect_failures
from .metrics import tracking_metrics
from .physical_loop import health_errors
from .scenario import Scenario, parameter_series

__all__ = ["SimulationResult", "build_result", "check_and_measure", "OUTPUT_UNITS"]

#: Unit of each labelled output.
OUTPUT_UNITS = {"y": "m", "y_model": "m", "V": "V", "r": "m", "a1_hat": "1/s", "a2_hat": "1/s^2",
                "b1_hat": "m/(V s)", "b2_hat": "m/(V s^2)", "e": "m", "excitation": "1"}

_BASE_OUTPUTS = ("y", "y_model", "V", "r")


class _Displacement(np.ndarray):
    """The tip displacement ``y`` [m] of a :class:`SimulationResult`: a plain 1-D array to the user.

    python-control's :func:`~control.time_response_plot` reads a response's full output matrix as
    ``response.y.reshape(noutputs, ntraces, -1)``; that one call shape is answered with the matrix
    of every output, so the plotting functions see all labelled outputs while ``res.y`` stays the
    displacement polyctl's API promises. Anything computed from it (slices, arithmetic) is a plain
    :class:`numpy.ndarray`.
    """

    def __new__(cls, row, matrix):
        obj = np.asarray(row).view(cls)
        obj._matrix = matrix
        return obj

    def __array_finalize__(self, obj):
        self._matrix = None

    def reshape(self, *shape, **kwargs):
        m = getattr(self, "_matrix", None)
        if (m is not None and not kwargs and len(shape) == 3 and shape[0] == m.shape[0]
                and shape[1] == 1):
            return m.reshape(*shape)
        return np.asarray(self).reshape(*shape, **kwargs)

    def __getitem__(self, index):
        return np.asarray(self)[index]

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        inputs = tuple(np.asarray(x) if isinstance(x, _Displacement) else x for x in inputs)
        if "out" in kwargs:
            kwargs["out"] = tuple(np.asarray(x) if isinstance(x, _Displacement) else x
                                  for x in kwargs["out"])
        return getattr(ufunc, method)(*inputs, **kwargs)

    def __array_wrap__(self, arr, context=None, return_scalar=False):
        arr = np.asarray(arr)
        return arr[()] if return_scalar else arr

    def __reduce__(self):
        return (np.asarray, (np.asarray(self),))

    def __repr__(self):
        return repr(np.asarray(self))

    def __str__(self):
        return str(np.asarray(self))


class SimulationResult(ct.TimeResponseData):
    """One closed-loop run: a :class:`control.TimeResponseData` with polyctl's attributes.

    Outputs (labelled; ``res.outputs["V"]``): ``y``, ``y_model``, ``V``, ``r`` and, for adaptive
    controllers, ``a1_hat``, ``a2_hat``, ``b1_hat``, ``b2_hat``, ``e`` and (where the engine
    records it) ``excitation``. Units in :data:`OUTPUT_UNITS`.

    Attributes
    ----------
    time : ndarray
        Sample times [s].
    y, y_model, r, y_measured : ndarray
        True tip displacement, reference model ``G_m r``, reference, and what the controller saw
        (noise and filter) [m].
    V, V_cmd : ndarray
        Applied and commanded (before the limit) voltage [V].
    theta : ndarray, shape (4, N)
        Estimates of ``[a1, a2, b1, b2]`` in SI units (constant for the fixed controller).
    e : ndarray
        Prediction error [m] (zeros for non-adaptive controllers).
    P_trace : ndarray or None
        Trace of the estimator's covariance (scaled units).
    excitation : ndarray or None
        The estimator's excitation monitor [1] at each sample: the smallest eigenvalue of the
        windowed information matrix of the normalised regressor
        (:func:`~polyctl.regulator.kernels.excitation_update`); near 0 while some direction of
        the parameters gets no information. None without an estimator.
    rejected : ndarray of bool or None
        Samples the outlier gate replaced by the model's prediction
        (:attr:`STRSettings.outlier_gate <polyctl.STRSettings>`); None where the engine has no
        gate (the continuous-time one).
    physical : dict of ndarray or None
        Health read-out of the physical-model controllers (``"physical"`` ...) at each sample
        (:func:`polyctl.regulator.physical.health_series`): first the estimated groups
        ``tau`` [s], ``alpha`` [V s/m], ``beta_over_kappa`` [V/m] (``kappa``, ``beta``) with
        their relative standard errors ``se_*``; then ``D`` [m^2/s], ``R`` [ohm], ``C`` [F]
        converted with the nominal geometry ``h_assumed``, ``delta_assumed``, ``Cm_assumed``
        (conditional readings); ``excitation``, ``identifiable``, and ``valid`` with the
        figures of the model-validity test (``unmodelled_lag`` [s], ``residual_ratio`` ...,
        :func:`polyctl.regulator.physical.validity`). None for the other controllers.
    plant_params : dict of ndarray
        ``D``, ``R``, ``C``, ``Cm`` the engine's plant had on each sample interval (SI).
    reference_model : control.TransferFunction
        ``G_m``.
    metrics : dict of float
        See :func:`polyctl.sim.metrics.tracking_metrics`.
    controller, engine : str
    scenario : Scenario
    wall_time : float
        Seconds the engine took.
    events : list of tuple
        ``(time [s], kind, detail)``: what the supervisor did on the digital engine (a failure
        detected, the fallback law that took over, the first command limited;
        :class:`polyctl.regulator.Supervisor`), or, on the engines without one in the loop,
        the first failure it would have declared (:func:`~polyctl.regulator.supervisor.detect_failures`;
        kinds ``"divergence"``, ``"saturation"``, ``"tracking"``, and ``"limit"`` for a command
        beyond :data:`~polyctl.regulator.V_LIMIT_DEFAULT`). Empty for a healthy run.

    Parameters
    ----------
    time : array_like
        Sample times [s].
    r, y, y_model, y_measured : array_like
        Reference, tip displacement, reference model output and measured output [m], one
        entry per sample.
    V : array_like
        Applied voltage [V].
    theta : array_like, shape (4, N)
        Estimates ``[a1, a2, b1, b2]`` [1/s, 1/s^2, m/(V s), m/(V s^2)].
    e : array_like
        Prediction error [m].
    reference_model : control.TransferFunction
        ``G_m``.
    metrics : dict, optional
        The run's metrics.
    controller, engine : str
        What ran, and on which engine.
    scenario : Scenario, optional
        The scenario run.
    wall_time : float
        Seconds the engine took [s].
    V_cmd, P_trace, excitation : array_like, optional
        Commanded voltage [V], trace of the covariance (scaled units) and excitation [1].
    plant_params : dict of ndarray, optional
        The plant's parameters on each sample interval (SI).
    rejected : array_like of bool, optional
        Samples the outlier gate replaced.
    physical : dict of ndarray, optional
        Health estimates of a physical-model controller (see the attribute).
    records : dict of ndarray, optional
        A controller object's own labelled records (its ``record()`` at each sample); those of
        one value per sample become labelled outputs too.
    events : list of tuple, optional
        ``(time [s], kind, detail)`` of the run (see the attribute).

    Examples
    --------
    Engines build results through :func:`build_result`; :func:`polyctl.simulate` returns one:

    >>> res = pc.simulate(pc.scenarios.paper(t_end=2.0, change_at=1.0))
    >>> res.output_labels[:4], res.y.shape, res.theta.shape
    (['y', 'y_model', 'V', 'r'], (201,), (4, 201))
    """

    def __init__(self, *, time: ArrayLike, r: ArrayLike, y: ArrayLike, y_model: ArrayLike,
                 V: ArrayLike, y_measured: ArrayLike, theta: ArrayLike, e: ArrayLike,
                 reference_model: ct.TransferFunction, metrics: dict | None = None,
                 controller: str = "", engine: str = "", scenario=None,
                 wall_time: float = float("nan"), V_cmd: ArrayLike | None = None,
                 P_trace: ArrayLike | None = None, plant_params: dict | None = None,
                 excitation: ArrayLike | None = None, rejected: ArrayLike | None = None,
                 physical: dict | None = None, records: dict | None = None,
                 events: list | None = None):
        time = np.asarray(time, float)
        # estimates as outputs for the STR and any controller object that reports them (the
        # fixed and oracle laws' are not estimates)
        adaptive = theta is not None and e is not None and controller not in ("fixed", "oracle")
        rows = [y, y_model, V, r]
        labels = list(_BASE_OUTPUTS)
        if adaptive:
            rows += [*np.asarray(theta), e]
            labels += [*THETA_NAMES, "e"]
            if excitation is not None:
                rows.append(excitation)
                labels.append("excitation")
        self.records = {}
        for key, values in (records or {}).items():  # a controller's own labelled records
            arr = np.asarray(values)
            self.records[key] = arr
            numeric = arr.dtype == bool or np.issubdtype(arr.dtype, np.number)
            if arr.shape == time.shape and numeric and key not in labels:
                rows.append(arr.astype(float))
                labels.append(key)
        matrix = np.array([np.asarray(x, float) for x in rows])
        title = f"{controller} on {getattr(scenario, 'name', '') or 'scenario'} ({engine})"
        self._ready = False  # python-control's __init__ reads self.y as the output matrix
        super().__init__(time, matrix, output_labels=labels, issiso=False, title=title,
                         sysname=controller or None)
        self._ready = True
        self.y_model = matrix[1]
        self.V = matrix[2]
        self.r = matrix[3]
        self.y_measured = np.asarray(y_measured, float)
        self.theta = None if theta is None else np.asarray(theta, float)
        self.e = None if e is None else np.asarray(e, float)
        self.V_cmd = None if V_cmd is None else np.asarray(V_cmd, float)
        self.P_trace = None if P_trace is None else np.asarray(P_trace, float)
        self.excitation = None if excitation is None else np.asarray(excitation, float)
        self.rejected = None if rejected is None else np.asarray(rejected, bool)
        self.physical = physical
        self.plant_params = plant_params if plant_params is not None else {}
        self.reference_model = reference_model
        self.metrics = dict(metrics) if metrics else {}
        self.controller = controller
        self.engine = engine
        self.scenario = scenario
        self.wall_time = wall_time
        self.events = list(events) if events else []

    # -- polyctl's y is the displacement; python-control's raw output matrix lives in _outputs --
    @property
    def y(self):
        """Tip displacement [m] (1-D)."""
        if not self.__dict__.get("_ready", True):
            return self._outputs
        return _Displacement(self._outputs[0], self._outputs)

    @y.setter
    def y(self, value):
        self._outputs = np.asarray(value, float)

    @property
    def outputs(self):
        """Every labelled output, indexable by label: ``res.outputs["y_model"]``."""
        out = self._outputs.T if self.transpose else self._outputs
        return ct.NamedSignal(out, self.output_labels)

    @property
    def error(self) -> np.ndarray:
        """Tracking error ``y - y_model`` [m]."""
        return self._outputs[0] - self._outputs[1]

    def signal(self, label: str) -> np.ndarray:
        """One output by label (``"y"``, ``"V"``, ``"a1_hat"``, ...).

        Parameters
        ----------
        label : str
            An output label (units in :data:`OUTPUT_UNITS`).

        Returns
        -------
        ndarray
            The output at each sample.

        Raises
        ------
        KeyError
            No output of that label.

        Examples
        --------
        >>> res = pc.simulate(pc.scenarios.paper(t_end=2.0, change_at=1.0))
        >>> res.signal("V").shape
        (201,)
        """
        if label not in self.output_labels:
            raise KeyError(f"no output {label!r}; outputs: {list(self.output_labels)}")
        return self._outputs[self.output_labels.index(label)]

    def to_pandas(self):
        """A :class:`pandas.DataFrame` with a ``time`` column [s] and one column per output.

        pandas is optional (``pip install pandas``); without it this raises ImportError saying so.

        Returns
        -------
        pandas.DataFrame
            One row per sample.

        Raises
        ------
        ImportError
            pandas is not installed.

        Examples
        --------
        >>> res = pc.simulate(pc.scenarios.paper(t_end=2.0, change_at=1.0))
        >>> df = res.to_pandas()
        >>> df.shape, list(df.columns[:3])
        ((201, 11), ['time', 'y', 'y_model'])
        """
        try:
            import pandas
        except ImportError as exc:
            raise ImportError("SimulationResult.to_pandas() needs pandas: pip install pandas "
                              "(or polyctl[pandas])") from exc
        data = {"time": self.time}
        data.update({lab: self._outputs[i] for i, lab in enumerate(self.output_labels)})
        return pandas.DataFrame(data)

    def plot(self, signals: str | list[str] | None = None, *args, **kwargs) -> ct.ControlPlot:
        """Plot the outputs with :func:`control.time_response_plot`; returns a ControlPlot.

        Signals of one unit share one axes (``res.plot(["y", "r"])`` overlays the two), and every
        axes names its signals and their unit from :data:`OUTPUT_UNITS` (``"y, r [m]"``).

        Parameters
        ----------
        signals : str or sequence of str, optional
            Output labels to draw; default all.
        *args, **kwargs
            Passed to :func:`control.time_response_plot`; ``overlay_signals`` defaults to True
            when every signal drawn has the same unit.

        Returns
        -------
        control.ControlPlot
            The figure and its axes.

        Raises
        ------
        KeyError
            A label that is not an output.

        Examples
        --------
        >>> res = pc.simulate(pc.scenarios.paper(t_end=2.0, change_at=1.0))
        >>> cplt = res.plot(["y", "V"])
        >>> cplt.axes.shape, cplt.axes[0, 0].get_ylabel(), cplt.axes[1, 0].get_ylabel()
        ((2, 1), 'y [m]', 'V [V]')
        >>> cplt = res.plot(["y", "r"])   # one unit: overlaid
        >>> cplt.axes.shape, cplt.axes[0, 0].get_ylabel()
        ((1, 1), 'y, r [m]')
        """
        signals = (list(self.output_labels) if signals is None
                   else [signals] if isinstance(signals, str) else list(signals))
        rows = [self.signal(s) for s in signals]
        units = [OUTPUT_UNITS.get(s, "") for s in signals]
        overlay = kwargs.setdefault("overlay_signals", len(signals) > 1 and len(set(units)) == 1)
        sub = ct.TimeResponseData(self.time, np.array(rows), output_labels=signals, issiso=False,
                                  title=self.title, sysname=self.sysname)
        cplt = ct.time_response_plot(sub, *args, **kwargs)
        axes = np.asarray(cplt.axes)
        if overlay:
            groups = [signals]
        else:
            groups = [[s] for s in signals]
        if axes.ndim == 2 and axes.shape[0] == len(groups) and not kwargs.get("transpose"):
            for row, names in zip(axes[:, 0], groups):
                unit = OUTPUT_UNITS.get(names[0], "")
                row.set_ylabel(", ".join(names) + (f" [{unit}]" if unit else ""))
        return cplt

    def summary(self) -> str:
        """One line: controller, engine, RMS errors and peak voltage.

        Returns
        -------
        str
            The RMS tracking errors before and after the change [um], the one after relative to
            the reference, and the peak voltage [V].

        Examples
        --------
        >>> res = pc.simulate(pc.scenarios.paper(t_end=16.0))
        >>> res.summary()
        '    str [sampled]: RMS err before 1.88 um, after 1.49 um (1.49% of ref), max |V| 0.48 V'
        """
        m = self.metrics
        return (f"{self.controller:>7} [{self.engine}]: RMS err before "
                f"{1e6 * m['rms_err_before']:.3g} um, after {1e6 * m['rms_err_after']:.3g} um "
                f"({100 * m['rms_err_after_rel']:.2f}% of ref), max |V| {m['max_abs_V']:.3g} V")

    def __repr__(self):
        name = getattr(self.scenario, "name", "") or "scenario"
        m = self.metrics
        err = m.get("rms_err_after_rel", float("nan"))
        if not np.isfinite(err):
            err, window = m.get("rms_err_all_rel", float("nan")), "all"
        else:
            window = f"from {m.get('t_after_start', float('nan')):g} s"
        failures = [ev for ev in self.events if ev[1] not in ("limit", "fallback")]
        told = (f"; {failures[0][1]} at {failures[0][0]:g} s (res.events)" if failures else "")
        return (f"<SimulationResult {self.controller!r} on {name!r} [{self.engine}]: "
                f"{self.time.size} samples 0-{self.time[-1]:g} s, RMS error {window} "
                f"{100 * err:.3g}% of the reference{told}>")

    def __getstate__(self):
        return self.__dict__.copy()

    def __setstate__(self, state):
        self.__dict__.update(state)


def run_events(data: dict) -> list:
    """What the supervisor would have declared in a run without one in the loop: the first
    failure (:func:`~polyctl.regulator.supervisor.detect_failures` with its defaults) and a
    ``"limit"`` event where the command exceeded :data:`~polyctl.regulator.V_LIMIT_DEFAULT`.

    Parameters
    ----------
    data : dict
        An engine's raw signals (``time``, ``y_measured``, ``y_model``, ``r``, ``V_cmd`` or
        ``V``).

    Returns
    -------
    list of tuple
        ``(time [s], kind, detail)``, in time order.

    Examples
    --------
    >>> from polyctl.sim.results import run_events
    >>> t = np.arange(11) * 0.1
    >>> run_events(dict(time=t, y_measured=0 * t, y_model=0 * t, r=0 * t, V=2 + 0 * t))[0][1]
    'limit'
    """
    t = np.asarray(data["time"], float)
    if t.size < 2:
        return []
    V = data.get("V_cmd")
    V = np.asarray(data["V"] if V is None else V, float)
    events = detect_failures(t, data["y_measured"], data["y_model"], data["r"], V)
    over = np.flatnonzero(np.abs(V) > V_LIMIT_DEFAULT)
    if over.size:
        k = int(over[0])
        events.append((float(t[k]), "limit",
                       f"command {V[k]:.3g} V beyond the {V_LIMIT_DEFAULT:g} V window of the "
                       f"polymer (peak {np.abs(V).max():.3g} V; no limit on this engine)"))
    return sorted(events, key=lambda ev: ev[0])


#: Signals of an engine's output that must be finite.
_CHECKED_SIGNALS = ("y", "V", "theta", "y_model", "y_measured", "V_cmd", "e", "P_trace", "r",
                    "excitation")


def check_and_measure(sc: Scenario, controller: str, engine: str, data: dict) -> dict:
    """Check every signal of a run for non-finite values and return its metrics.

    A non-finite value raises FloatingPointError with the signal's name and the first time it
    happens, so a run never returns NaN silently.

    Parameters
    ----------
    sc : Scenario
        The scenario run.
    controller, engine : str
        What ran and where (for the message).
    data : dict
        The engine's raw signals (``time`` [s], ``y``, ``y_model`` [m], ``V`` [V], ``theta``,
        ...).

    Returns
    -------
    dict of float
        :func:`~polyctl.sim.metrics.tracking_metrics` of the run.

    Raises
    ------
    FloatingPointError
        A non-finite signal.

    Examples
    --------
    >>> from polyctl.sim.results import check_and_measure
    >>> from polyctl.sim.sampled import simulate_batch
    >>> sc = pc.scenarios.paper(t_end=2.0, change_at=1.0)
    >>> data = simulate_batch([sc], backend="numpy")[0]
    >>> f"{check_and_measure(sc, 'str', 'sampled', data)['rms_err_all_rel']:.3g}"
    '0.0248'
    """
    label = controller_label(controller)
    st = _metric_settings(sc, controller)
    for key in _CHECKED_SIGNALS:
        if data.get(key) is None:
            continue
        arr = np.atleast_2d(np.asarray(data[key], float))
        if not np.all(np.isfinite(arr)):
            i = int(np.argmax(~np.all(np.isfinite(arr), axis=0)))
            raise FloatingPointError(
                f"simulation of scenario {sc.name or sc!r} with controller {label!r} "
                f"(engine {engine!r}) produced a non-finite {key} at t={data['time'][i]:.4g} s")
    t = np.asarray(data["time"])
    physical = data.get("physical")
    # the theta bounds are the STR's model's
    second_order = physical is None and st is not None and data.get("theta") is not None
    v_limit = getattr(st, "v_limit", None)
    m = tracking_metrics(t, data["y"], data["y_model"], data["V"], data.get("theta"),
                         sc.reference_amplitude, sc.change_times,
                         st.lower if second_order else None, st.upper if second_order else None,
                         v_limit, r=data.get("r"), dc_gain=sc.dc_gain_samples(t),
                         P_trace=data.get("P_trace"), p_max=getattr(st, "p_max", None),
                         excitation=data.get("excitation"),
                         excitation_from=getattr(st, "excitation_window", 0.0),
                         rejected=data.get("rejected"))
    if physical is not None:
        for key in ("D", "R", "C", "alpha", "beta", "tau", "kappa"):
            if not np.all(np.isfinite(physical[key])):
                raise FloatingPointError(
                    f"simulation of scenario {sc.name or sc!r} with controller {label!r} "
                    f"(engine {engine!r}) produced a non-finite health estimate {key}")
        plant = data.get("plant_params") or {}
        if "D" in plant:
            t_from = m["t_after_start"] if np.isfinite(m["t_after_start"]) else 0.0
            m.update(health_errors(physical, plant, t, t_from))
        m["identifiable_fraction"] = float(np.mean(physical["identifiable"]))
        m["valid_fraction"] = float(np.mean(physical["valid"]))
    return m


def _metric_settings(sc: Scenario, controller):
    """The STRSettings whose bounds and limits the metrics read: the scenario's for a name, the
    object's own ``settings`` when it is one, else None."""
    if isinstance(controller, str):
        return sc.str_settings
    own = getattr(controller, "settings", None)
    return own if isinstance(own, STRSettings) else None


def build_result(sc: Scenario, controller: str, engine: str, data: dict,
                 wall: float) -> SimulationResult:
    """Check a run for non-finite values, compute the metrics and build the result
    (:func:`check_and_measure`, then :class:`SimulationResult`).

    Parameters
    ----------
    sc : Scenario
        The scenario run.
    controller, engine : str
        What ran and where.
    data : dict
        The engine's raw signals (its ``plant_params`` entry is taken out of it).
    wall : float
        Seconds the engine took [s].

    Returns
    -------
    SimulationResult
        The result with its metrics.

    Raises
    ------
    FloatingPointError
        A non-finite signal.

    Examples
    --------
    >>> from polyctl.sim.results import build_result
    >>> from polyctl.sim.sampled import simulate_batch
    >>> sc = pc.scenarios.paper(t_end=2.0, change_at=1.0)
    >>> build_result(sc, "str", "sampled", simulate_batch([sc], backend="numpy")[0], 0.0)
    <SimulationResult 'str' on 'paper' [sampled]: 201 samples 0-2 s, RMS error all 2.48% of the reference>
    """
    metrics = check_and_measure(sc, controller, engine, data)
    t = np.asarray(data["time"])
    given = data.pop("plant_params", None)
    if given is None:
        given = {} if sc.plant is not None else parameter_series(*sc.plant_levels(t)[::-1])
    Gm = (sc.reference_model if isinstance(controller, str)
          else sc.reference_model_for(controller))
    if "events" not in data:  # no supervisor in the loop: what it would have declared
        data["events"] = run_events(data)
    return SimulationResult(reference_model=Gm, metrics=metrics,
                            controller=controller_label(controller), engine=engine, scenario=sc,
                            wall_time=wall, plant_params=given, **data)

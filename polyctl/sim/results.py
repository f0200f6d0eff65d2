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

from ..regulator.blocks import THETA_NAMES
from .metrics import tracking_metrics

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
    """

    def __init__(self, *, time, r, y, y_model, V, y_measured, theta, e, reference_model,
                 metrics=None, controller="", engine="", scenario=None, wall_time=float("nan"),
                 V_cmd=None, P_trace=None, plant_params=None, excitation=None, rejected=None):
        time = np.asarray(time, float)
        adaptive = controller not in ("fixed", "oracle") and theta is not None
        rows = [y, y_model, V, r]
        labels = list(_BASE_OUTPUTS)
        if adaptive:
            rows += [*np.asarray(theta), e]
            labels += [*THETA_NAMES, "e"]
            if excitation is not None:
                rows.append(excitation)
                labels.append("excitation")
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
        self.theta = np.asarray(theta, float)
        self.e = np.asarray(e, float)
        self.V_cmd = None if V_cmd is None else np.asarray(V_cmd, float)
        self.P_trace = None if P_trace is None else np.asarray(P_trace, float)
        self.excitation = None if excitation is None else np.asarray(excitation, float)
        self.rejected = None if rejected is None else np.asarray(rejected, bool)
        self.plant_params = plant_params if plant_params is not None else {}
        self.reference_model = reference_model
        self.metrics = dict(metrics) if metrics else {}
        self.controller = controller
        self.engine = engine
        self.scenario = scenario
        self.wall_time = wall_time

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
        """One output by label (``"y"``, ``"V"``, ``"a1_hat"``, ...)."""
        if label not in self.output_labels:
            raise KeyError(f"no output {label!r}; outputs: {list(self.output_labels)}")
        return self._outputs[self.output_labels.index(label)]

    def to_pandas(self):
        """A :class:`pandas.DataFrame` with a ``time`` column [s] and one column per output.

        pandas is optional (``pip install pandas``); without it this raises ImportError saying so.
        """
        try:
            import pandas
        except ImportError as exc:
            raise ImportError("SimulationResult.to_pandas() needs pandas: pip install pandas "
                              "(or polyctl[pandas])") from exc
        data = {"time": self.time}
        data.update({lab: self._outputs[i] for i, lab in enumerate(self.output_labels)})
        return pandas.DataFrame(data)

    def plot(self, signals=None, *args, **kwargs):
        """Plot the outputs with :func:`control.time_response_plot`; returns a ControlPlot.

        ``signals`` (a sequence of output labels) picks the outputs to draw; default all.
        Other arguments go to :func:`control.time_response_plot`.
        """
        if signals is None:
            return ct.time_response_plot(self, *args, **kwargs)
        signals = [signals] if isinstance(signals, str) else list(signals)
        rows = [self.signal(s) for s in signals]
        sub = ct.TimeResponseData(self.time, np.array(rows), output_labels=signals, issiso=False,
                                  title=self.title, sysname=self.sysname)
        return ct.time_response_plot(sub, *args, **kwargs)

    def summary(self) -> str:
        """One line: controller, engine, RMS errors and peak voltage."""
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
        return (f"<SimulationResult {self.controller!r} on {name!r} [{self.engine}]: "
                f"{self.time.size} samples 0-{self.time[-1]:g} s, RMS error {window} "
                f"{100 * err:.3g}% of the reference>")

    def __getstate__(self):
        return self.__dict__.copy()

    def __setstate__(self, state):
        self.__dict__.update(state)


#: Signals of an engine's output that must be finite.
_CHECKED_SIGNALS = ("y", "V", "theta", "y_model", "y_measured", "V_cmd", "e", "P_trace", "r",
                    "excitation")


def check_and_measure(sc, controller: str, engine: str, data: dict) -> dict:
    """Check every signal of a run for non-finite values and return its metrics.

    A non-finite value raises FloatingPointError with the signal's name and the first time it
    happens, so a run never returns NaN silently.
    """
    st = sc.str_settings
    for key in _CHECKED_SIGNALS:
        if data.get(key) is None:
            continue
        arr = np.atleast_2d(np.asarray(data[key], float))
        if not np.all(np.isfinite(arr)):
            i = int(np.argmax(~np.all(np.isfinite(arr), axis=0)))
            raise FloatingPointError(
                f"simulation of scenario {sc.name or sc!r} with controller {controller!r} "
                f"(engine {engine!r}) produced a non-finite {key} at t={data['time'][i]:.4g} s")
    t = np.asarray(data["time"])
    return tracking_metrics(t, data["y"], data["y_model"], data["V"], data["theta"],
                            sc.reference_amplitude, sc.change_times, st.lower, st.upper,
                            st.v_limit, r=data.get("r"), dc_gain=sc.dc_gain_samples(t),
                            P_trace=data.get("P_trace"), p_max=st.p_max,
                            excitation=data.get("excitation"),
                            excitation_from=st.excitation_window,
                            rejected=data.get("rejected"))


def build_result(sc, controller: str, engine: str, data: dict, wall: float) -> SimulationResult:
    """Check a run for non-finite values, compute the metrics and build the result
    (:func:`check_and_measure`, then :class:`SimulationResult`)."""
    metrics = check_and_measure(sc, controller, engine, data)
    t = np.asarray(data["time"])
    given = data.pop("plant_params", None)
    if given is None:
        idx, levels = sc.plant_levels(t)
        given = {f: np.array([getattr(p, f) for p in levels])[idx] for f in ("D", "R", "C", "Cm")}
    return SimulationResult(reference_model=sc.str_settings.reference_model, metrics=metrics,
                            controller=controller, engine=engine, scenario=sc, wall_time=wall,
                            plant_params=given, **data)

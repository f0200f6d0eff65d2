"""Bode and step comparison of reduced models against the exact model.

Following python-control's habit, ``*_response`` functions return data objects and ``*_plot``
functions draw them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np

from .._validate import check_choice, check_float, check_int, check_omega, check_str
from .exact import displacement_response
from .params import ActuatorParams, check_params
from .plant import modal_plant, mode_count_for_accuracy
from .reduction import REDUCTION_METHODS, _check_models, series_tf

__all__ = ["ComparisonBode", "ComparisonStep", "default_models", "bode_comparison_response",
           "bode_comparison_plot", "step_comparison_response", "step_comparison_plot"]


def default_models(p: ActuatorParams, methods=("paper", "dc", "fit")) -> dict:
    """Series N = 1, 2, 3 and the second-order reductions named in ``methods``.

    ``methods`` is a sequence of names from :data:`polyctl.REDUCTION_METHODS`.
    """
    from .reduction import reduced_tf

    check_params(p, "p")
    if isinstance(methods, (str, bytes)) or not hasattr(methods, "__iter__"):
        raise TypeError(f"methods must be a sequence of method names, got "
                        f"{type(methods).__name__} {methods!r}")
    methods = tuple(methods)
    for m in methods:
        check_choice(m, "method", REDUCTION_METHODS)
    models = {f"series N={n}": series_tf(p, n) for n in (1, 2, 3)}
    models.update({f"reduced ({m})": reduced_tf(p, m) for m in methods})
    return models


@dataclass
class ComparisonBode:
    """Frequency responses on ``omega`` [rad/s]: ``exact`` and each model's, complex [m/V]."""

    omega: np.ndarray
    exact: np.ndarray
    models: dict = field(default_factory=dict)

    def magnitude_db(self, name=None):
        r = self.exact if name is None else self.models[name]
        return 20 * np.log10(np.abs(r))

    def phase_deg(self, name=None):
        r = self.exact if name is None else self.models[name]
        return np.degrees(np.unwrap(np.angle(r)))


def bode_comparison_response(p: ActuatorParams, models: dict | None = None,
                             omega=None) -> ComparisonBode:
    """Exact and rational frequency responses of ``y/V``.

    ``omega`` defaults to 500 points over 1e-3..1e4 rad/s; ``models`` (a dict of str -> SISO
    continuous-time TransferFunction or StateSpace) to :func:`default_models`.
    """
    check_params(p, "p")
    w = np.logspace(-3, 4, 500) if omega is None else check_omega(omega)
    models = default_models(p) if models is None else _check_models(models, "models", frd=False)
    out = ComparisonBode(w, displacement_response(p, 1j * w))
    for name, m in models.items():
        out.models[name] = np.asarray(m(1j * w)).reshape(-1)
    return out


def bode_comparison_plot(data: ComparisonBode, ax=None, title="Exact model against rational models"):
    """Magnitude [m/V, dB] and phase [deg] of :class:`ComparisonBode`; returns the figure."""
    import matplotlib.pyplot as plt
    from matplotlib.axes import Axes

    if not isinstance(data, ComparisonBode):
        raise TypeError(f"data must be a ComparisonBode (from bode_comparison_response), got "
                        f"{type(data).__name__}")
    if ax is not None and not (isinstance(ax, (list, tuple, np.ndarray)) and len(ax) == 2
                               and all(isinstance(a, Axes) for a in ax)):
        raise TypeError(f"ax must be two matplotlib Axes (magnitude, phase), got "
                        f"{type(ax).__name__} {ax!r}")
    check_str(title, "title")

    if ax is None:
        fig, ax = plt.subplots(2, 1, sharex=True, figsize=(7.5, 6.5))
    else:
        fig = ax[0].figure
    ax[0].semilogx(data.omega, data.magnitude_db(), "k", lw=2.5, label="exact (eq. 14)")
    ax[1].semilogx(data.omega, data.phase_deg(), "k", lw=2.5)
    for name in data.models:
        ax[0].semilogx(data.omega, data.magnitude_db(name), "--", lw=1.3, label=name)
        ax[1].semilogx(data.omega, data.phase_deg(name), "--", lw=1.3)
    ax[0].set_ylabel("|y/V| [dB re 1 m/V]")
    ax[1].set_ylabel("phase [deg]")
    ax[1].set_xlabel("frequency [rad/s]")
    ax[0].legend(fontsize=8)
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    ax[0].set_title(title)
    fig.tight_layout()
    return fig


@dataclass
class ComparisonStep:
    """Step responses [m] to ``amplitude`` [V] on ``time`` [s]: ``truth`` (modal plant) and models."""

    time: np.ndarray
    truth: np.ndarray
    amplitude: float
    models: dict = field(default_factory=dict)
    n_modes: int = 0


def step_comparison_response(p: ActuatorParams, models: dict | None = None, t_end: float = 20.0,
                             amplitude: float = 1.0, n_modes: int | None = None,
                             n_points: int = 2001) -> ComparisonStep:
    """Step responses of the modal plant (as truth) and of the models to a voltage step.

    ``models`` is a dict of str -> SISO continuous-time TransferFunction or StateSpace (default
    :func:`default_models`); ``t_end`` [s] > 0; ``amplitude`` [V] finite; ``n_modes`` (an integer
    >= 1) defaults to the smallest count within 0.1% of the exact model over 0.01-100 rad/s;
    ``n_points`` (an integer >= 2) samples ``0..t_end``.
    """
    check_params(p, "p")
    t_end = check_float(t_end, "t_end", "s", positive=True)
    amplitude = check_float(amplitude, "amplitude", "V")
    if n_modes is not None:
        n_modes = check_int(n_modes, "n_modes", 1)
    n_points = check_int(n_points, "n_points", 2)
    if models is not None:
        _check_models(models, "models", frd=False)
    models = default_models(p) if models is None else models
    n = mode_count_for_accuracy(p, 1e-3) if n_modes is None else n_modes
    t = np.linspace(0.0, t_end, n_points)
    truth = ct.step_response(modal_plant(p, n), t).outputs.reshape(-1) * amplitude
    out = ComparisonStep(t, truth, amplitude, n_modes=n)
    for name, m in models.items():
        out.models[name] = ct.step_response(m, t).outputs.reshape(-1) * amplitude
    return out


def step_comparison_plot(data: ComparisonStep, ax=None,
                         title="Step response: modal plant against rational models"):
    """Plot :class:`ComparisonStep` in millimetres; returns the figure."""
    import matplotlib.pyplot as plt
    from matplotlib.axes import Axes

    if not isinstance(data, ComparisonStep):
        raise TypeError(f"data must be a ComparisonStep (from step_comparison_response), got "
                        f"{type(data).__name__}")
    if ax is not None and not isinstance(ax, Axes):
        raise TypeError(f"ax must be a matplotlib Axes, got {type(ax).__name__}")
    check_str(title, "title")

    if ax is None:
        fig, ax = plt.subplots(figsize=(7.5, 4.5))
    else:
        fig = ax.figure
    ax.plot(data.time, 1e3 * data.truth, "k", lw=2.5,
            label=f"modal plant ({data.n_modes} modes)")
    for name, y in data.models.items():
        ax.plot(data.time, 1e3 * y, "--", lw=1.3, label=name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"tip displacement [mm] for {data.amplitude:g} V")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    return fig

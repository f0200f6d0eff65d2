"""Plot of a fit against its data, as a :class:`control.ControlPlot`.

- Frequency fits: a Bode plot, magnitude over phase, one column per data set given (displacement
  ``y/V`` [m/V], admittance ``I/V`` [S]); the data as markers, the fitted exact model as a line on
  a dense grid, the model at the initial parameters dashed.
- Step fits: measured and fitted displacement [mm] over their difference [mm].
"""

from __future__ import annotations

import control as ct
import numpy as np

from .._validate import check_bool
from ..model.exact import admittance_response, displacement_response
from ..model.plant import zoh_response

__all__ = ["fit_plot"]

# name -> (title, unit, model function), in the order of the columns
_FREQUENCY_SETS = {
    "displacement": ("displacement y/V", "m/V", displacement_response),
    "admittance": ("admittance I/V", "S", admittance_response),
}
# Points of the dense frequency grid of the fitted model's line.
_DENSE = 400


def fit_plot(fit, ax=None, show_initial: bool = True) -> ct.ControlPlot:
    """Draw a fit against its data.

    Parameters
    ----------
    fit : FitResult
        From :func:`~polyctl.identify.fit_frequency_response` or
        :func:`~polyctl.identify.fit_step_response`.
    ax : array_like of matplotlib.axes.Axes, optional
        Axes to draw into, shape ``(2, n)``: frequency fits, magnitude over phase for each of the
        ``n`` data sets (displacement first); step fits, ``n = 1``, displacement over residual.
        A flat sequence of ``2 n`` axes is read row by row. Default: a new pyplot figure, laid
        out with ``tight_layout``; given axes are drawn into and their figure's layout left alone.
    show_initial : bool
        Also draw the model at ``fit.initial`` (dashed).

    Returns
    -------
    control.ControlPlot
        ``lines`` (an array of lists of :class:`matplotlib.lines.Line2D`, the shape of ``axes``),
        ``axes`` (shape ``(2, n)``), ``figure`` and ``legend`` (one per column, on the top row).

    Raises
    ------
    TypeError
        ``fit`` not a fit result, ``ax`` not matplotlib Axes, ``show_initial`` not a bool.
    ValueError
        ``ax`` of the wrong number of axes.

    Examples
    --------
    >>> import matplotlib.pyplot as plt
    >>> true = pc.ActuatorParams.paper().scaled(D=0.7)
    >>> t = np.arange(0.0, 10.0, 0.05)
    >>> V = np.where(t >= 0.5, 0.5, 0.0)
    >>> fit = pc.identify.fit_step_response(t, V, pc.model.plant.zoh_response(true, t, V, 20),
    ...                                     n_modes=20)
    >>> cplt = fit_plot(fit)
    >>> cplt.axes.shape, [a.get_ylabel() for a in cplt.axes[:, 0]]
    ((2, 1), ['displacement [mm]', 'data - fit [mm]'])
    >>> plt.close(cplt.figure)
    """
    kind = getattr(fit, "kind", None)
    if kind not in ("frequency", "step") or not hasattr(fit, "data"):
        raise TypeError(f"fit must be a FitResult (from fit_frequency_response or "
                        f"fit_step_response), got {type(fit).__name__}")
    show_initial = check_bool(show_initial, "show_initial")
    names = ([k for k in _FREQUENCY_SETS if fit.data.get(k) is not None] if kind == "frequency"
             else ["step"])
    axes = _axes(ax, len(names), kind)
    new_figure = ax is None
    lines = np.empty(axes.shape, dtype=object)
    for idx in np.ndindex(axes.shape):
        lines[idx] = []
    if kind == "frequency":
        legends = [_bode_column(fit, name, axes[:, j], lines[:, j], show_initial)
                   for j, name in enumerate(names)]
    else:
        legends = [_step_column(fit, axes[:, 0], lines[:, 0], show_initial)]
    fig = axes[0, 0].figure
    if new_figure:
        fig.tight_layout()
    return ct.ControlPlot(lines, axes, fig, legend=np.array(legends, dtype=object))


def _axes(ax, n: int, kind: str) -> np.ndarray:
    """A ``(2, n)`` object array of Axes, from ``ax`` or on a new figure."""
    from matplotlib.axes import Axes

    if ax is None:
        import matplotlib.pyplot as plt

        # no layout engine: control.ControlPlot.set_plot_title applies tight_layout itself
        fig = plt.figure(figsize=(4.0 * n + 1.0, 6.0))
        if kind == "frequency":
            return np.asarray(fig.subplots(2, n, sharex=True, squeeze=False), dtype=object)
        return np.asarray(fig.subplots(2, 1, sharex=True, squeeze=False, height_ratios=[3, 1]),
                          dtype=object)
    arr = np.asarray(ax, dtype=object)
    if not all(isinstance(a, Axes) for a in arr.flat):
        raise TypeError(f"ax must be matplotlib Axes, shape (2, {n}), got {type(ax).__name__}")
    if arr.size != 2 * n:
        what = ("magnitude and phase for each data set" if kind == "frequency"
                else "displacement and residual")
        raise ValueError(f"ax must hold {2 * n} Axes, shape (2, {n}) ({what}), got {arr.size}")
    return arr.reshape(2, n)


def _bode_column(fit, name: str, axes, lines, show_initial: bool):
    title, unit, func = _FREQUENCY_SETS[name]
    w = fit.data["omega"]
    dense = np.geomspace(w[0], w[-1], _DENSE) if w.size > 1 else w
    meas = fit.data[name]
    am, ap = axes
    curves = [(w, meas, dict(ls="none", marker="o", ms=4, mfc="none", color="k", label="data")),
              (dense, func(fit.params, 1j * dense), dict(ls="-", color="C0", lw=2, label="fit"))]
    if show_initial:
        curves.append((dense, func(fit.initial, 1j * dense),
                       dict(ls="--", color="C1", lw=1.2, label="initial")))
    for x, resp, style in curves:
        lines[0] += am.loglog(x, np.abs(resp), **style)
        lines[1] += ap.semilogx(x, np.degrees(np.unwrap(np.angle(resp))), **style)
    am.set_title(title)
    am.set_ylabel(f"magnitude [{unit}]")
    ap.set_ylabel("phase [deg]")
    ap.set_xlabel("frequency [rad/s]")
    for a in axes:
        a.grid(True, which="both", alpha=0.3)
    return am.legend(fontsize=8)


def _step_column(fit, axes, lines, show_initial: bool):
    t, V, y, n = (fit.data[k] for k in ("t", "V", "y", "n_modes"))
    fitted = zoh_response(fit.params, t, V, n)
    ay, ar = axes
    lines[0] += ay.plot(t, 1e3 * y, ".", ms=3, color="k", label="data")
    lines[0] += ay.plot(t, 1e3 * fitted, "-", color="C0", lw=2, label=f"fit ({n} modes)")
    if show_initial:
        lines[0] += ay.plot(t, 1e3 * zoh_response(fit.initial, t, V, n), "--", color="C1",
                            lw=1.2, label="initial")
    lines[1] += ar.plot(t, 1e3 * (y - fitted), ".", ms=3, color="k")
    ay.set_ylabel("displacement [mm]")
    ar.set_ylabel("data - fit [mm]")
    ar.set_xlabel("time [s]")
    for a in axes:
        a.grid(True, alpha=0.3)
    return ay.legend(fontsize=8)

"""Fit of the Duhem hysteresis element from a measured displacement and the hysteresis-free one.

The element is :class:`polyctl.model.hysteresis.Hysteresis`: ``y = u - w``,
``dw = beta du - alpha |du| w`` from ``w = 0`` at ``u = 0``, ``width = beta/alpha`` [m],
``stroke = 1/alpha`` [m], ``beta < 1/2``. :func:`fit_hysteresis` takes samples of the
hysteresis-free displacement ``u`` [m] (``Cm`` times the measured charge, or a fitted linear
model driven by the measured voltage: :func:`linear_displacement`) and of the measured
displacement ``y`` [m], and fits ``width`` and ``stroke`` by least squares on the element's
output along the whole sampled path (``y`` depends on the path of ``u``, not on each sample):
residuals ``weights * (H.apply(u) - y)``.

How it is fitted
----------------
The offset is linear in the width: ``w = width * g(alpha)``, where ``g`` is the offset of the
element of unit width (along each monotone piece ``g`` moves to
``s + (g - s) exp(-alpha |u - u_start|)``, ``s`` the piece's direction, exactly as
:meth:`~polyctl.model.hysteresis.Hysteresis.step`). So for each stroke the best width is a
projection, and a grid of strokes over ``1e-3`` to ``1e3`` times the range of ``u`` gives the
start without a guess. The fit is then a trust-region least-squares search
(``scipy.optimize.least_squares``, ``"trf"``) in ``(log stroke, logit(2 beta))``, so that
``beta < 1/2`` holds everywhere, with the exact Jacobian (the derivative of ``g`` with respect
to ``alpha`` runs along the same pieces); the standard errors are from that Jacobian.

What the data determine
-----------------------
- ``u`` must reverse: along a single monotone piece the element shows only as the first rise
  from rest, ``y = u - width (1 - exp(-u/stroke))``, which holds only for a record that starts
  at rest at ``u = 0`` (a lab record seldom does); a record whose ``u`` does not come back by
  :data:`MIN_REVERSAL` of its range is refused (``ValueError``).
- A loop narrower than the noise is not resolved: when the loop's height over the record (twice
  the element's largest offset) is below the RMS residual, or the width's relative standard
  error exceeds ``max_rel_stderr``, the fit fails (``success=False``) saying so. The first test
  fails a loop that the standard error alone would pass (with many samples of white noise a
  width of a tenth of the noise is determined to a few percent): on a bench the residual is
  mostly what the linear model misses, not white noise, and an element that small would be
  fitting that.
- A range of ``u`` much smaller than the stroke keeps the element in its linear regime, where the
  offset after a reversal grows as ``beta du`` (to first order in ``du/stroke``): the data then
  determine ``beta = width/stroke`` but not ``width`` and ``stroke`` apart. The fit reports
  ``beta`` with its standard error and fails naming the stroke's (large) standard error.

The element starts at rest (``w = 0`` at ``u = 0``, as
:meth:`~polyctl.model.hysteresis.Hysteresis.apply`): give ``u`` and ``y`` from a record that
starts at rest, or weight the first samples out (``weights`` 0 there).
Noise in ``u`` is motion of the element's input: its small reversals pull ``w`` towards 0 (the
dither that linearises a loop), so ``u`` should be smooth (a model's output, or filtered). A
``u`` with noise of 0.1% of its amplitude at 1 kHz makes the fit return a loop three times too
wide with a standard error of 0.1%; the fit therefore fails when more than :data:`MAX_JITTER` of
the path of ``u`` is in small reversals (:func:`jitter_share`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import control as ct
import numpy as np
import scipy.optimize as so
from numpy.typing import ArrayLike

from .._validate import check_bool, check_choice, check_float, check_int, check_time_grid
from ..model.hysteresis import Hysteresis
from ..model.params import ActuatorParams
from ..model.plant import MAX_MODES, zoh_response
from ..sim.plants import LTIPlant, check_user_plant
from .checks import UNIT_GAIN_RATIO, check_real_series, check_weight
from .impedance import MAX_REL_STDERR

__all__ = ["MIN_SAMPLES", "MIN_REVERSAL", "MAX_JITTER", "JITTER_BANDS", "HysteresisFit",
           "fit_hysteresis", "linear_displacement", "jitter_share"]

#: Fewest samples :func:`fit_hysteresis` accepts [1]: two parameters and a residual's worth of
#: samples on each side of a reversal.
MIN_SAMPLES = 10
#: Smallest return of ``u`` after a turn, as a share of its range [1], for the record to contain a
#: reversal (a monotone record's noise aside).
MIN_REVERSAL = 0.02

#: Largest share of the path of ``u`` (its total variation) in small reversals for the fit to
#: pass [1] (:func:`jitter_share`): noise in ``u`` drives the element, biasing the width and the
#: stroke by about 1.7 and 3.5 times the share (measured at shares of 0.26-2.5% on a 0.1 Hz sine
#: at 1 kHz), so 0.5% keeps the bias below 2% (a clean sine's share is below 0.1%). Noise far
#: beyond the bands (tens of percent of the range) is not caught by this measure.
MAX_JITTER = 0.005
#: Half-widths of the dead bands that measure the small reversals, as shares of the range of
#: ``u`` [1].
JITTER_BANDS = (0.0005, 0.005)

# The search's limits on log(stroke / range(u)) and on logit(2 beta).
_LOG_STROKE = (math.log(1e-4), math.log(1e4))
_LOGIT = 30.0
# Strokes of the starting grid, relative to the range of u.
_GRID = np.logspace(-3.0, 3.0, 49)
_TOL = 1e-12


def _pieces(u: np.ndarray) -> list[tuple[int, int, float, float]]:
    """``(start, stop, direction, anchor)`` of each monotone piece of the path from 0 through
    ``u``: samples ``start:stop`` move in ``direction`` from ``anchor``, the input before them."""
    d = np.diff(u, prepend=0.0)
    s = np.sign(d)
    nz = np.nonzero(s)[0]
    if nz.size == 0:
        return [(0, u.size, 0.0, 0.0)]
    # zero moves belong to the piece they sit in (they move nothing)
    filled = s[nz][np.searchsorted(nz, np.arange(u.size), side="right") - 1].copy()
    filled[: nz[0]] = s[nz[0]]
    cuts = np.nonzero(filled[1:] != filled[:-1])[0] + 1
    starts = np.concatenate([[0], cuts])
    stops = np.concatenate([cuts, [u.size]])
    return [(int(a), int(b), float(filled[a]), 0.0 if a == 0 else float(u[a - 1]))
            for a, b in zip(starts, stops, strict=True)]


def _unit_offset(u: np.ndarray, pieces, alpha: np.ndarray, derivative: bool = False):
    """``g`` (and ``dg/dalpha``) of the element of unit width at each ``alpha`` [1/m]: arrays of
    shape ``alpha.shape + u.shape``, exact (``Hysteresis.step`` composed along each monotone
    piece)."""
    alpha = np.asarray(alpha, float)[..., None]
    g = np.empty(alpha.shape[:-1] + u.shape)
    h = np.empty_like(g) if derivative else None
    g0 = np.zeros(alpha.shape)
    h0 = np.zeros(alpha.shape)
    for a, b, s, anchor in pieces:
        dist = np.abs(u[a:b] - anchor)
        e = np.exp(-alpha * dist)
        g[..., a:b] = s + (g0 - s) * e
        if derivative:
            h[..., a:b] = (h0 - dist * (g0 - s)) * e
            h0 = h[..., b - 1:b]
        g0 = g[..., b - 1:b]
    return (g, h) if derivative else g


def linear_displacement(model, t: ArrayLike, V: ArrayLike, n_modes: int = 40) -> np.ndarray:
    """The hysteresis-free displacement ``u`` [m] of a linear model driven by the voltage ``V``.

    ``V[k]`` is held on ``[t[k], t[k+1])`` (a zero-order hold, as a DAC applies it) and ``u[k]``
    is the model's output at ``t[k]`` from rest, exact for that input: an
    :class:`~polyctl.ActuatorParams` runs the modal plant
    (:func:`polyctl.model.plant.zoh_response`, any grid); a python-control LTI system (volts to
    metres, strictly proper) runs :class:`polyctl.sim.plants.LTIPlant` at the grid's sample time
    (continuous ones sampled exactly, discrete ones of that sample time as they are; the grid
    must be uniform).

    Parameters
    ----------
    model : ActuatorParams or control.TransferFunction or control.StateSpace
        The linear model from the voltage [V] to the displacement [m].
    t : array_like, shape (n,)
        Sample times [s], strictly increasing.
    V : array_like, shape (n,)
        Applied voltage [V].
    n_modes : int
        Diffusion modes of the actuator's plant (used for an ``ActuatorParams``), 1 to
        :data:`~polyctl.model.plant.MAX_MODES`.

    Returns
    -------
    numpy.ndarray
        ``u`` [m] at ``t``; ``u[0] = 0``.

    Raises
    ------
    TypeError
        A model of another kind, or non-numeric data.
    ValueError
        A bad grid, ``V`` of another shape or not finite, a MIMO model or one with direct
        feedthrough, a non-uniform grid with an LTI model.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> t = np.linspace(0.0, 20.0, 2001)
    >>> V = np.sin(2 * np.pi * 0.1 * t)
    >>> u1 = pc.identify.linear_displacement(p, t, V)
    >>> G = pc.modal_plant(p, n_modes=40)
    >>> u2 = pc.identify.linear_displacement(G, t, V)
    >>> bool(np.max(np.abs(u1 - u2)) < 1e-9 * np.max(np.abs(u1)))
    True
    """
    n_modes = check_int(n_modes, "n_modes", 1, MAX_MODES)
    if isinstance(model, ActuatorParams):
        return zoh_response(model, t, V, n_modes)
    if not isinstance(model, (ct.TransferFunction, ct.StateSpace)):
        raise TypeError(f"model must be an ActuatorParams or a python-control TransferFunction or "
                        f"StateSpace (V -> m), got {type(model).__name__}")
    check_user_plant(model, "model")
    tt = check_time_grid(t, "t")
    if tt.size < 2:
        raise ValueError(f"t must have at least 2 samples [s], got {tt.size}")
    volts = check_real_series(V, "V", "V", tt.shape)
    steps = np.diff(tt)
    dt = float(steps.mean())
    if np.max(np.abs(steps - dt)) > 1e-9 * dt:
        i = int(np.argmax(np.abs(steps - dt)))
        raise ValueError(f"t must be uniform for an LTI model (sampled at one dt): t[{i + 1}] - "
                         f"t[{i}] = {steps[i]!r} s against a mean of {dt!r} s; pass an "
                         f"ActuatorParams (any grid) or resample")
    plant = LTIPlant(model, dt)
    x = plant.start()
    out = np.empty(tt.size)
    for k in range(tt.size):
        out[k] = plant.output(x, k)
        x = plant.advance(x, float(volts[k]), k)
    return out


@dataclass(frozen=True, eq=False)
class HysteresisFit:
    """Outcome of :func:`fit_hysteresis`.

    Attributes
    ----------
    hysteresis : Hysteresis
        The fitted element (labelled ``"fitted"``).
    width : float
        Fitted half-width of the loop, ``beta/alpha`` [m].
    stroke : float
        Fitted stroke, ``1/alpha`` [m].
    beta : float
        ``width/stroke`` [1].
    std_errors : dict of str -> float
        Standard errors of ``width`` [m], ``stroke`` [m] and ``beta`` [1]; ``inf`` for what the
        data do not determine.
    rel_std_errors : dict of str -> float
        The same relative to the values [1].
    covariance : numpy.ndarray
        Covariance of ``(log stroke, logit(2 beta))`` [1].
    success : bool
        Converged and passed every check.
    message : str
        The optimiser's message, and every failed check.
    problems : tuple of str
        One sentence per failed check.
    rms_residual : float
        RMS of ``y - H.apply(u)`` over the samples of nonzero weight [m].
    loop_fraction : float
        Share of the (weighted) sum of squares of ``y - u`` the element explains [1]: 1 when
        the residual is all hysteresis, 0 when the element explains nothing.
    data : dict
        ``u`` [m], ``y`` [m], ``weights`` [1/m].

    Examples
    --------
    >>> H = pc.model.Hysteresis(width=1e-5, stroke=5e-5)
    >>> u = 1e-4 * np.sin(np.linspace(0.0, 6 * np.pi, 601))
    >>> fit = pc.identify.fit_hysteresis(u, H.apply(u))
    >>> fit.success, round(fit.width / 1e-5, 6), round(fit.stroke / 5e-5, 6)
    (True, 1.0, 1.0)
    >>> fit
    HysteresisFit(width=1e-05 m +- 0%, stroke=5e-05 m +- 0%, beta=0.2;
                  rms residual ... m, loop 100.0%; success)
    """

    hysteresis: Hysteresis
    width: float
    stroke: float
    beta: float
    std_errors: dict
    rel_std_errors: dict
    covariance: np.ndarray = field(repr=False)
    success: bool
    message: str
    problems: tuple = ()
    rms_residual: float = math.nan
    loop_fraction: float = math.nan
    data: dict = field(default_factory=dict, repr=False)

    def __repr__(self):
        rel = self.rel_std_errors
        status = "success" if self.success else "FAILED: " + "; ".join(self.problems)
        return (f"HysteresisFit(width={self.width:.4g} m +- {rel['width']:.2%}, "
                f"stroke={self.stroke:.4g} m +- {rel['stroke']:.2%}, beta={self.beta:.4g}; "
                f"rms residual {self.rms_residual:.3g} m, loop {self.loop_fraction:.1%}; "
                f"{status})").replace("+- 0.00%", "+- 0%").replace("+- inf%", "+- inf")

    def predict(self, u: ArrayLike) -> np.ndarray:
        """The fitted element's output ``y`` [m] for the input ``u`` [m] (from rest).

        Parameters
        ----------
        u : array_like
            Hysteresis-free displacement [m], 1-D.

        Returns
        -------
        numpy.ndarray
            ``self.hysteresis.apply(u)`` [m].

        Examples
        --------
        >>> H = pc.model.Hysteresis(width=1e-5, stroke=5e-5)
        >>> u = 1e-4 * np.sin(np.linspace(0.0, 6 * np.pi, 601))
        >>> fit = pc.identify.fit_hysteresis(u, H.apply(u))
        >>> bool(np.allclose(fit.predict(u), H.apply(u), rtol=0, atol=1e-12))
        True
        """
        return self.hysteresis.apply(u)

    def plot(self, ax=None):
        """The measured ``y`` against ``u`` with the fitted loop and the line ``y = u``.

        Parameters
        ----------
        ax : matplotlib.axes.Axes, optional
            Where to draw; default a new figure.

        Returns
        -------
        matplotlib.axes.Axes
            The axes drawn on.

        Raises
        ------
        TypeError
            ``ax`` not matplotlib Axes.

        Examples
        --------
        >>> H = pc.model.Hysteresis(width=1e-5, stroke=5e-5)
        >>> u = 1e-4 * np.sin(np.linspace(0.0, 6 * np.pi, 601))
        >>> ax = pc.identify.fit_hysteresis(u, H.apply(u)).plot()
        >>> [line.get_label() for line in ax.get_lines()]
        ['measured', 'fitted element', 'y = u']
        >>> import matplotlib.pyplot as plt
        >>> plt.close(ax.figure)
        """
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots()
        elif not hasattr(ax, "plot"):
            raise TypeError(f"ax must be matplotlib Axes, got {type(ax).__name__}")
        u, y = self.data["u"], self.data["y"]
        ax.plot(u, y, ".", ms=2, alpha=0.5, label="measured")
        ax.plot(u, self.predict(u), "-", lw=1.2, label="fitted element")
        lim = np.array([u.min(), u.max()])
        ax.plot(lim, lim, "k--", lw=0.8, label="y = u")
        ax.set_xlabel("hysteresis-free displacement u [m]")
        ax.set_ylabel("displacement y [m]")
        ax.set_title(f"width {self.width:.3g} m, stroke {self.stroke:.3g} m"
                     + ("" if self.success else " (fit failed)"))
        ax.legend(loc="best")
        return ax


def jitter_share(u: ArrayLike) -> float:
    """Share of the path of ``u`` (its total variation) in small reversals [1].

    A play (dead-band) operator of half-width ``r`` follows every reversal of ``u`` larger than
    ``2 r`` and none smaller; its path is that of ``u`` less the small reversals, and less ``2 r``
    at each of its own turns. The share is the largest over the half-widths
    :data:`JITTER_BANDS` (times the range of ``u``) of what is missing beyond those turns. Small
    reversals are what noise in ``u`` adds; the element takes them as motion (they pull its
    offset towards 0), so a share above :data:`MAX_JITTER` fails :func:`fit_hysteresis`.

    Parameters
    ----------
    u : array_like
        Samples [m], 1-D.

    Returns
    -------
    float
        The share [1], 0 for a path without small reversals.

    Examples
    --------
    >>> u = np.sin(np.linspace(0.0, 6 * np.pi, 3001))
    >>> jitter_share(u) < 1e-3
    True
    >>> noisy = u + 1e-3 * np.random.default_rng(0).standard_normal(u.size)
    >>> jitter_share(noisy) > MAX_JITTER              # 2.6%: the fit would fail on it
    True
    """
    x = np.asarray(u, float).ravel()
    total = float(np.sum(np.abs(np.diff(x))))
    if total == 0.0:
        return 0.0
    steps = x[1:].tolist()
    share = 0.0
    for band in JITTER_BANDS:
        r = band * float(np.ptp(x))
        p, path, turns, last = float(x[0]), 0.0, 0, 0.0
        for xi in steps:
            q = min(max(p, xi - r), xi + r)
            if q != p:
                way = 1.0 if q > p else -1.0
                turns += last != 0.0 and way != last
                last = way
                path += abs(q - p)
                p = q
        share = max(share, (total - path - 2.0 * r * turns) / total)
    return max(0.0, share)


def _check_initial(initial) -> tuple[float, float] | None:
    if initial is None:
        return None
    if isinstance(initial, Hysteresis):
        return initial.width, initial.stroke
    try:
        width, stroke = initial
    except (TypeError, ValueError) as exc:
        raise TypeError(f"initial must be a Hysteresis or a pair (width [m], stroke [m]), got "
                        f"{initial!r}") from exc
    H = Hysteresis(check_float(width, "initial width", "m", positive=True),
                   check_float(stroke, "initial stroke", "m", positive=True))
    return H.width, H.stroke


def _check_reversal(u: np.ndarray) -> None:
    span = float(np.ptp(u))
    if span == 0.0:
        raise ValueError(f"u must move: it is constant ({u[0]!r} m over {u.size} samples), and a "
                         f"constant input shows no loop")
    down = float(np.max(np.maximum.accumulate(u) - u))  # the largest fall after a high
    up = float(np.max(u - np.minimum.accumulate(u)))    # the largest rise after a low
    back = min(down, up)
    if back < MIN_REVERSAL * span:
        way = "rises" if up > down else "falls"
        raise ValueError(f"u has no reversal: it {way} over {span:.3g} m and comes back by "
                         f"{back:.3g} m at most ({back / span:.2%} of its range, below "
                         f"MIN_REVERSAL={MIN_REVERSAL:.0%}); the loop shows only after u "
                         f"turns, so record u going up and down (a sine of a few periods)")


def _check_units(u: np.ndarray, y: np.ndarray) -> None:
    ratio = float(np.ptp(y) / np.ptp(u))
    if not 1.0 / UNIT_GAIN_RATIO < ratio < UNIT_GAIN_RATIO:
        hint = next((f" ({name})" for f, name in ((1e3, "y in mm and u in m?"),
                                                   (1e-3, "u in mm and y in m?"),
                                                   (1e6, "y in um and u in m?"),
                                                   (1e-6, "u in um and y in m?"))
                     if 0.3 * f < ratio < 3.0 * f), "")
        raise ValueError(f"y spans {ratio:.3g} times the range of u (y {np.ptp(y):.3g}, u "
                         f"{np.ptp(u):.3g}); the element keeps y within about the range of u: "
                         f"give both in metres{hint}")
    c = float(np.corrcoef(u, y)[0, 1])
    if not c > 0:
        raise ValueError(f"y falls as u rises (correlation {c:.3g}); the element's y rises with "
                         f"u along every monotone piece: opposite sign conventions? pass -y")


def fit_hysteresis(u: ArrayLike, y: ArrayLike, *, initial: Hysteresis | tuple | None = None,
                   weights: float | ArrayLike | None = None, absolute_sigma: bool = False,
                   max_rel_stderr: float = MAX_REL_STDERR, max_nfev: int | None = None,
                   bad_fit: str = "flag") -> HysteresisFit:
    """Fit the Duhem element ``y = H(u)`` to the hysteresis-free and the measured displacement.

    The model, the search and what the data determine are those of
    :mod:`polyctl.identify.hysteresis`; the residuals are ``weights * (H.apply(u) - y)`` [1].

    Parameters
    ----------
    u : array_like, shape (n,)
        Hysteresis-free displacement [m] at the samples, from rest (``Cm`` times the measured
        charge, or :func:`linear_displacement` of a fitted model and the measured voltage).
    y : array_like, shape (n,)
        Measured displacement [m] at the same samples.
    initial : Hysteresis or (float, float), optional
        Starting element or ``(width, stroke)`` [m]; default the best of a grid of strokes,
        each with its best width.
    weights : float or array_like of shape (n,), optional
        Inverse standard deviation of the noise of ``y`` [1/m] (0 leaves a sample out);
        default equal weights.
    absolute_sigma : bool
        The weights are exact inverse standard deviations (else the residual's scatter sets the
        standard errors).
    max_rel_stderr : float
        Largest relative standard error [1] of width and stroke for the fit to pass (10%).
    max_nfev : int, optional
        Limit on residual evaluations of the search.
    bad_fit : {"flag", "raise"}
        A fit that fails a check: returned with ``success=False``, or a ``ValueError``.

    Returns
    -------
    HysteresisFit
        ``.hysteresis``, ``.width``, ``.stroke``, ``.std_errors``, ``.success``, ``.message``,
        ``.rms_residual``, ``.loop_fraction``, ``.plot()``.

    Raises
    ------
    TypeError
        Non-numeric data, a bad ``initial``.
    ValueError
        Data of another shape, not finite, fewer than :data:`MIN_SAMPLES`, in units that differ
        (``y`` 1000 times ``u``) or of opposite sign; a ``u`` without reversal; a bad option; a
        failed check with ``bad_fit="raise"``.

    Examples
    --------
    >>> H = pc.model.Hysteresis(width=8e-6, stroke=4e-5)
    >>> t = np.arange(0.0, 30.0, 0.01)
    >>> u = 1e-4 * np.sin(2 * np.pi * 0.1 * t)
    >>> y = H.apply(u) + 1e-6 * np.random.default_rng(0).standard_normal(t.size)
    >>> fit = pc.identify.fit_hysteresis(u, y)
    >>> fit.success, abs(fit.width / 8e-6 - 1) < 0.03, abs(fit.stroke / 4e-5 - 1) < 0.03
    (True, True, True)
    >>> pc.identify.fit_hysteresis(u[:200], y[:200])       # u only rises: no loop to see
    Traceback (most recent call last):
    ...
    ValueError: u has no reversal: it rises over 9.49e-05 m and comes back by 0 m at most ...
    """
    arr = np.asarray(u)
    if arr.ndim != 1:
        raise ValueError(f"u must be 1-D [m], got shape {arr.shape}")
    uu = check_real_series(arr, "u", "m", arr.shape)
    yy = np.asarray(y)
    if yy.shape != uu.shape:
        raise ValueError(f"y must have the shape of u {uu.shape} [m], got {yy.shape}")
    yy = check_real_series(yy, "y", "m", uu.shape)
    if uu.size < MIN_SAMPLES:
        raise ValueError(f"u and y must have at least MIN_SAMPLES={MIN_SAMPLES} samples, got "
                         f"{uu.size}")
    wts = check_weight(1.0 if weights is None else weights, "weights", "1/m", uu.shape)
    used = wts > 0
    if np.count_nonzero(used) < MIN_SAMPLES:
        raise ValueError(f"weights must leave at least MIN_SAMPLES={MIN_SAMPLES} samples, got "
                         f"{int(np.count_nonzero(used))} of nonzero weight")
    absolute_sigma = check_bool(absolute_sigma, "absolute_sigma")
    limit = check_float(max_rel_stderr, "max_rel_stderr", "1", positive=True)
    if max_nfev is not None:
        max_nfev = check_int(max_nfev, "max_nfev", 1, 10**9)
    check_choice(bad_fit, "bad_fit", ("flag", "raise"))
    start = _check_initial(initial)
    _check_reversal(uu[used])
    _check_units(uu[used], yy[used])

    # work in units of the range of u (residuals of order 1e-2, whatever the data's scale)
    span = float(np.ptp(uu))
    un, yn = uu / span, yy / span
    wn = wts / np.max(wts)  # relative weights; the scale is put back into the covariance below
    pieces = _pieces(un)
    target = un - yn  # the offset w the data show, per unit of range

    if start is None:  # a grid of strokes, each with its projected width
        tw = target * wn
        W, cost = np.empty(_GRID.size), np.empty(_GRID.size)
        chunk = max(1, int(2e6 // un.size))  # strokes at a time: ~16 MB per array
        for a in range(0, _GRID.size, chunk):
            grid = _GRID[a:a + chunk]
            gw = _unit_offset(un, pieces, 1.0 / grid) * wn
            Wc = np.clip((gw @ tw) / np.maximum(np.einsum("ij,ij->i", gw, gw), 1e-300),
                         1e-12 * grid, 0.499 * grid)
            W[a:a + chunk] = Wc
            cost[a:a + chunk] = np.sum((tw - Wc[:, None] * gw) ** 2, axis=1)
        i = int(np.argmin(cost))
        stroke0, beta0 = float(_GRID[i]), float(W[i] / _GRID[i])
    else:
        stroke0, beta0 = start[1] / span, start[0] / start[1]
    q0 = np.array([np.clip(math.log(stroke0), *_LOG_STROKE),
                   np.clip(math.log(2 * beta0 / (1 - 2 * beta0)), -_LOGIT, _LOGIT)])

    def unpack(q):
        stroke = math.exp(q[0])
        beta = 0.5 / (1.0 + math.exp(-q[1]))
        return stroke, beta

    def fun(q):
        stroke, beta = unpack(q)
        g = _unit_offset(un, pieces, np.array(1.0 / stroke))
        return wn * (beta * stroke * g - target)

    def jac(q):
        stroke, beta = unpack(q)
        alpha = 1.0 / stroke
        g, h = _unit_offset(un, pieces, np.array(alpha), derivative=True)
        W = beta * stroke
        # r = wn (W g(alpha) - target): d/dq0 (alpha = exp(-q0), W = beta exp(q0)), d/dq1
        return np.stack([wn * W * (g - alpha * h), wn * W * (1 - 2 * beta) * g], axis=1)

    bounds = ([_LOG_STROKE[0], -_LOGIT], [_LOG_STROKE[1], _LOGIT])
    sol = so.least_squares(fun, q0, jac=jac, bounds=bounds, method="trf", x_scale="jac",
                           xtol=_TOL, ftol=_TOL, gtol=_TOL, max_nfev=max_nfev)
    stroke_n, beta = unpack(sol.x)
    stroke, width = stroke_n * span, beta * stroke_n * span
    res = fun(sol.x)
    J = jac(sol.x)
    n_used = int(np.count_nonzero(used))
    if absolute_sigma:
        # wn = wts / max(wts) in units of the range: the residual per unit of noise is
        # res * max(wts) * span
        scale = float(np.max(wts)) * span
        s2 = 1.0 / scale**2
    else:
        s2 = float(res @ res) / max(n_used - 2, 1)
    _, sv, Vt = np.linalg.svd(J, full_matrices=False)
    rank = int(np.sum(sv > 1e-10 * sv[0])) if sv.size and sv[0] > 0 else 0
    cov = np.full((2, 2), math.inf)
    if rank == 2:
        cov = s2 * (Vt.T / sv**2) @ Vt
    d_width = np.array([1.0, 1.0 - 2.0 * beta])  # d log(width) / dq
    d_beta = np.array([0.0, 1.0 - 2.0 * beta])
    rel = {"width": math.sqrt(float(d_width @ cov @ d_width)) if rank == 2 else math.inf,
           "stroke": math.sqrt(float(cov[0, 0])) if rank == 2 else math.inf,
           "beta": math.sqrt(float(d_beta @ cov @ d_beta)) if rank == 2 else math.inf}
    if rank < 2 and sv.size and sv[0] > 0:  # beta alone may still be determined
        g = _unit_offset(un, pieces, np.array(1.0 / stroke_n))
        gw = wn * g
        if gw @ gw > 0:
            # the projected offset: W = beta stroke linear, its SE at the fitted stroke
            se_w = math.sqrt(s2 / float(gw @ gw))
            rel["beta"] = se_w / (beta * stroke_n) if beta > 0 else math.inf
    values = {"width": width, "stroke": stroke, "beta": beta}
    stderr = {k: values[k] * rel[k] for k in values}

    H = Hysteresis(width, stroke, label="fitted")
    model = (un - beta * stroke_n * _unit_offset(un, pieces, np.array(1.0 / stroke_n))) * span
    resid = (yy - model)[used]
    rms = float(np.sqrt(np.mean(resid**2)))
    null = float(np.sum((wts * (yy - uu))[used] ** 2))
    loop_fraction = 1.0 - float(np.sum((wts[used] * resid) ** 2)) / null if null > 0 else 0.0
    offset = float(np.max(np.abs(uu - model)[used]))

    problems = []
    if not sol.success:
        problems.append(f"the search did not converge ({sol.message})")
    at_upper = sol.x[0] >= _LOG_STROKE[1] - 1e-6
    if 2.0 * offset < rms or sol.x[1] <= -_LOGIT + 1e-6:
        problems.append(
            f"the loop is not resolved: its height (twice the element's largest offset, "
            f"{2.0 * offset:.3g} m; width {width:.3g} m) is below the RMS residual {rms:.3g} m: "
            f"the hysteresis is below the noise of y, or absent")
    elif at_upper or (rel["stroke"] > limit and rel["beta"] <= limit):
        problems.append(
            f"the range of u ({span:.3g} m) is small against the stroke (fitted {stroke:.3g} m, "
            f"relative standard error {rel['stroke']:.3g}): the offset never saturates, and the "
            f"data determine only beta = width/stroke = {beta:.4g} +- {stderr['beta']:.2g} (the "
            f"slope of the offset after a reversal), not width and stroke apart; record a "
            f"larger stroke of u")
    elif rel["width"] > limit:
        problems.append(
            f"the loop is not resolved: the width's relative standard error {rel['width']:.3g} "
            f"is above max_rel_stderr={limit:g} (width {width:.3g} m, RMS residual {rms:.3g} m)")
    elif rel["stroke"] > limit:
        problems.append(f"the data do not determine the stroke (relative standard error "
                        f"{rel['stroke']:.3g}, above max_rel_stderr={limit:g})")
    jitter = jitter_share(uu[used])
    if jitter > MAX_JITTER:
        problems.append(
            f"u is noisy: {jitter:.2%} of its path is in small reversals (above "
            f"MAX_JITTER={MAX_JITTER:.1%}, jitter_share); the element takes them as "
            f"motion, which pulls its offset towards 0, so the fitted loop is not the record's: "
            f"smooth u (a model's output from the voltage, a filtered charge) and fit again")
    if sol.x[0] <= _LOG_STROKE[0] + 1e-6:
        problems.append(f"the stroke ran to the search's lower limit ({stroke:.3g} m, 1e-4 of "
                        f"the range of u): the loop turns within a sample; sample faster")
    if problems and bad_fit == "raise":
        raise ValueError("the hysteresis fit failed its checks: " + "; ".join(problems))
    message = str(sol.message) + (f"; NOT a good fit: {'; '.join(problems)}" if problems else "")
    return HysteresisFit(hysteresis=H, width=width, stroke=stroke, beta=beta, std_errors=stderr,
                         rel_std_errors=rel, covariance=cov, success=bool(sol.success)
                         and not problems, message=message, problems=tuple(problems),
                         rms_residual=rms, loop_fraction=loop_fraction,
                         data={"u": uu, "y": yy, "weights": wts})

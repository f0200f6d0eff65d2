"""The large-signal actuator: D, R, C and Cm depend on the redox level, a state of the model.

Fang, Tan and Alici (Sensors and Actuators B 132, 2008) perturb the nonlinear transport
equations of a polypyrrole actuator around a redox level set by a DC bias and measure the
admittance at several biases: the conductivity, the capacitance and the stiffness change with
the level. :class:`LargeSignalActuator` is a time-domain model with that property whose
linearisation at each level is the diffusive-elastic model (:func:`~polyctl.model.plant.modal_matrices`)
with the parameters of that level.

The model. The level ``q`` [C] is the stored charge, ``q = integral of I dt`` (zero at rest).
With ``Q_C`` the double-layer charge and ``q_n`` the charges of the diffusion modes (``n < N``,
the truncated modes held in quasi-steady state as the constant remainder ``r`` of the modal
plant does), ``q = (1 + r) Q_C + sum_n q_n`` and, writing ``H = 1 + h/delta``::

    v_C   = V_0(q) + (Q_C - q/H) / C(q)             a nonlinear capacitor, slope dQ_C/dv_C = C(q)
    V_0(q) = integral_0^q dq' / (H C(q'))          the DC bias that holds the level q
    I     = (V - v_C) / R(q)                       R(q) times a current zero at rest
    dq/dt = I
    dq_n/dt = D(q) (2 Q_C / (h delta) - mu_n^2 q_n)   a diffusion driven by a gradient that is
                                                   zero in the uniform (rest) profile
    y     = integral_0^q Cm(q') dq'                displacement

with ``mu_n = (2n + 1) pi / (2 h)``. At a constant voltage ``V`` the model rests at the level
``q`` with ``V_0(q) = V``. Every level-dependent factor multiplies a quantity that vanishes at
rest, or enters through an integral whose derivative is the parameter itself, so the Jacobian at
a rest point of level ``q0`` is the modal plant of ``D(q0), R(q0), C(q0), Cm(q0)``: the
linearisation is exact, not an approximation (``tests/test_large_signal.py`` checks it against a
finite-difference Jacobian to 1e-6 in frequency response).

The curves are held as piecewise cubics over the level (a cubic spline of callables sampled on a
grid, or a monotone PCHIP of a table over bias), so that ``V_0`` and ``y`` are their exact
antiderivatives; beyond the grid each parameter is held at its end value.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import control as ct
import numpy as np
from scipy.interpolate import CubicSpline, PchipInterpolator

from .. import compiled
from .._validate import check_float, check_int, check_str
from .params import ActuatorParams, check_params
from .plant import MAX_MODES, mode_count_for_accuracy, remainder_fraction

__all__ = ["LargeSignalActuator", "LITERATURE", "CURVE_FIELDS"]

#: The source of the kind of dependence modelled (no numbers of it are used).
LITERATURE = ("Y. Fang, X. Tan, G. Alici, 'Redox level-dependent impedance model for conjugated "
              "polymer actuators', Sensors and Actuators B 132 (2008): conductivity, capacitance "
              "and stiffness change with the redox level set by a DC bias.")

#: The parameters that depend on the level, in the order of the model's curves.
CURVE_FIELDS = ("D", "R", "C", "Cm")

_curves_py = compiled.python_kernel("_ls_curves")
_rhs_py = compiled.python_kernel("_ls_rhs")

_UNITS = {"D": "m^2/s", "R": "ohm", "C": "F", "Cm": "m/C"}

# Illustrative dependence on the level lambda = q / q_1V (q_1V: the charge one volt stores at
# rest): factors on Table 1, each 1 at lambda = 0. Not measured: shapes of the kind Fang, Tan and
# Alici report (conductivity rising with oxidation, capacitance and stiffness changing).
_ILLUSTRATIVE = {
    "D": lambda lam: np.exp(0.3 * lam),
    "R": lambda lam: np.exp(-0.4 * lam),
    "C": lambda lam: 1.0 + 0.2 * np.tanh(lam),
    "Cm": lambda lam: np.exp(-0.15 * lam),
}


class _Scaled:
    """``level -> value * shape(level / q1)``."""

    def __init__(self, shape, value, q1):
        self.shape, self.value, self.q1 = shape, value, q1

    def __call__(self, q):
        return self.value * self.shape(np.asarray(q, float) / self.q1)


def _sample(fn, name, levels):
    """``fn(levels)`` as a finite, positive array; ValueError/TypeError naming the curve."""
    if not callable(fn):
        raise TypeError(f"{name} must be a callable level [C] -> {name} [{_UNITS[name]}] or None, "
                        f"got {type(fn).__name__}")
    try:
        vals = np.asarray(fn(levels), float)
        if vals.shape != levels.shape:
            raise ValueError
    except (TypeError, ValueError):
        vals = np.array([float(fn(float(q))) for q in levels])
    bad = ~(np.isfinite(vals) & (vals > 0))
    if bad.any():
        i = int(np.nonzero(bad)[0][0])
        raise ValueError(f"{name} must be finite and > 0 [{_UNITS[name]}] over the levels; "
                         f"{name}({levels[i]!r} C) = {vals[i]!r}")
    return vals


def _table(values, name, n):
    arr = np.asarray(values, float)
    if arr.shape != (n,):
        raise ValueError(f"{name} must be an array of the shape of bias ({n},), got shape "
                         f"{arr.shape}")
    bad = ~(np.isfinite(arr) & (arr > 0))
    if bad.any():
        i = int(np.nonzero(bad)[0][0])
        raise ValueError(f"{name} must be finite and > 0 [{_UNITS[name]}]; {name}[{i}] = "
                         f"{arr[i]!r}")
    return arr


class LargeSignalActuator:
    """The actuator with D, R, C and Cm depending on its redox level (module docstring).

    Parameters
    ----------
    params : ActuatorParams
        The geometry ``h``, ``delta`` and the value of every parameter not given as a curve.
    D, R, C, Cm : callable or None, optional
        ``level [C] -> value`` [m^2/s, ohm, F, m/C], finite and > 0 over ``level_range`` (called
        with an array of levels, or one level at a time where that fails); None holds the
        value of ``params``.
    level_range : (float, float), optional
        Levels [C] over which the curves are sampled, ``low < 0 < high``; None is plus and minus
        the charge one volt stores at rest, ``C (1 + h/delta)`` times 1 V. Beyond it each
        parameter is held at its end value.
    n_grid : int, optional
        Levels of the grid the callables are sampled on (a cubic spline through them is the
        model), >= 4.
    n_modes : int, optional
        Diffusion modes; None is the most :func:`~polyctl.model.plant.mode_count_for_accuracy`
        asks for (1% over 0.01-100 rad/s) at the levels of the grid.
    label : str, optional
        Shown in the repr, e.g. ``"illustrative"``.

    Attributes
    ----------
    params : ActuatorParams
        The linearisation at rest (level 0), where a run from rest starts.
    h_ratio : float
        ``1 + h/delta`` [1]: the stored charge per double-layer charge at rest.
    level_range : tuple of float
        The grid's ends [C].
    n_modes : int
        Diffusion modes of the time-domain model.

    Raises
    ------
    TypeError, ValueError
        For a bad argument, naming it.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> big = pc.model.LargeSignalActuator(p, R=lambda q: 15.0 * (1.0 - 2.0 * q))
    >>> round(big.linearize(0.05).R, 6), big.linearize().R
    (13.5, 15.0)
    """

    def __init__(self, params: ActuatorParams, D: Callable | None = None,
                 R: Callable | None = None, C: Callable | None = None,
                 Cm: Callable | None = None, *, level_range=None, n_grid: int = 257,
                 n_modes: int | None = None, label: str = ""):
        check_params(params, "params")
        q1 = params.C * (1.0 + params.h / params.delta)
        if level_range is None:
            lo, hi = -q1, q1
        else:
            try:
                lo, hi = (float(v) for v in level_range)
            except (TypeError, ValueError):
                raise TypeError(f"level_range must be a pair of levels [C], got "
                                f"{level_range!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < 0.0 < hi):
                raise ValueError(f"level_range must be finite with low < 0 < high [C] (0 is "
                                 f"rest), got {level_range!r}")
        n_grid = check_int(n_grid, "n_grid", 4)
        levels = np.linspace(lo, hi, n_grid)
        vals = []
        for name, fn in zip(CURVE_FIELDS, (D, R, C, Cm)):
            vals.append(np.full(n_grid, getattr(params, name)) if fn is None
                        else _sample(fn, name, levels))
        self._setup(params, levels, np.column_stack(vals), CubicSpline, n_modes, label)

    # -- construction ---------------------------------------------------------------------------
    def _setup(self, params, levels, values, kind, n_modes, label):
        check_str(label, "label")
        self.label = label
        self.geometry = params
        self.h_ratio = 1.0 + params.h / params.delta
        self.level_range = (float(levels[0]), float(levels[-1]))
        self._knots = levels
        self._values = values  # columns D, R, C, Cm at the knots
        table = values.copy()
        table[:, 2] = 1.0 / values[:, 2]  # the elastance 1/C, whose integral is V_0
        pp = kind(levels, table, axis=0)
        ipp = pp.antiderivative()
        self._slope_lo = table[0]
        self._slope_hi = table[-1]
        self._i0 = ipp(0.0)  # level 0 lies inside the grid (low < 0 < high)
        # per-interval coefficients for the scalar evaluation of the time-domain model
        self._c = np.ascontiguousarray(np.moveaxis(pp.c, 1, 0))   # (K-1, 4, 4)
        self._ci = np.ascontiguousarray(np.moveaxis(ipp.c, 1, 0))  # (K-1, 5, 4)
        self._lc = self._constants(0)
        self.params = self.linearize(0.0)
        if n_modes is None:
            pick = np.unique(np.linspace(0, len(levels) - 1, min(9, len(levels))).round().astype(int))
            n_modes = max(mode_count_for_accuracy(self._params_at(float(levels[i])))
                          for i in pick)
        self.n_modes = check_int(n_modes, "n_modes", 1, MAX_MODES)

    @classmethod
    def illustrative(cls, p: ActuatorParams, n_modes: int | None = None) -> LargeSignalActuator:
        """Illustrative curves through ``p`` at the rest level: ILLUSTRATIVE, NOT MEASURED.

        With ``lam = q / (C (1 + h/delta) 1 V)`` (the level in volts of rest charge), ``D`` x
        ``exp(0.3 lam)``, ``R`` x ``exp(-0.4 lam)``, ``C`` x ``(1 + 0.2 tanh lam)``, ``Cm`` x
        ``exp(-0.15 lam)``, over ``lam`` in [-1.5, 1.5]. The kind of dependence is the one Fang,
        Tan and Alici (Sens. Actuators B 132, 2008; :data:`LITERATURE`) measure (conductivity,
        capacitance and stiffness change with the redox level); the numbers are not theirs.
        Fit curves of your actuator with :meth:`from_bias_table`.

        Parameters
        ----------
        p : ActuatorParams
            The parameters at rest (e.g. Table 1).
        n_modes : int, optional
            As for the constructor.

        Returns
        -------
        LargeSignalActuator
            Labelled ``"illustrative, not measured"``.

        Raises
        ------
        TypeError
            ``p`` not an ActuatorParams.

        Examples
        --------
        >>> big = pc.model.LargeSignalActuator.illustrative(pc.ActuatorParams.paper())
        >>> p0, p = big.linearize(), pc.ActuatorParams.paper()
        >>> all(np.isclose(getattr(p0, f), getattr(p, f), rtol=1e-12, atol=0) for f in "DRCh")
        True
        >>> big
        LargeSignalActuator(illustrative, not measured; levels -0.096..0.096 C, 13 modes)
        """
        check_params(p, "p")
        q1 = p.C * (1.0 + p.h / p.delta)
        curves = {name: _Scaled(shape, getattr(p, name), q1)
                  for name, shape in _ILLUSTRATIVE.items()}
        return cls(p, **curves, level_range=(-1.5 * q1, 1.5 * q1), n_modes=n_modes,
                   label="illustrative, not measured")

    @classmethod
    def from_bias_table(cls, bias, D=None, R=None, C=None, Cm=None, *,
                        params: ActuatorParams | None = None,
                        n_modes: int | None = None) -> LargeSignalActuator:
        """The model of parameters measured at several DC biases, interpolated monotonically.

        The table's capacitance gives the level of each bias, ``q(V) = (1 + h/delta)
        integral_0^V C`` (PCHIP over bias); the curves are PCHIP interpolants over those levels
        (shape-preserving: monotone where the table is), through every row of the table, and the
        levels are refined so that the model's rest bias at each is the table's bias to 1e-9 V.

        Parameters
        ----------
        bias : array_like or mapping
            DC biases [V], strictly increasing, spanning 0 V (rest), at least 2; or a mapping with
            ``"bias"`` and any of ``"D"``, ``"R"``, ``"C"``, ``"Cm"`` (the form a multi-bias fit
            returns), whose entries the keywords below may not repeat.
        D, R, C, Cm : array_like, optional
            The parameters at each bias [m^2/s, ohm, F, m/C], finite and > 0; a missing one is
            held at its value in ``params``.
        params : ActuatorParams, optional
            ``h``, ``delta`` and the parameters not in the table; None is Table 1
            (:meth:`ActuatorParams.paper`).
        n_modes : int, optional
            As for the constructor.

        Returns
        -------
        LargeSignalActuator
            Labelled ``"from a bias table"``.

        Raises
        ------
        TypeError, ValueError
            A bad table, naming the column and the row.

        Examples
        --------
        >>> p = pc.ActuatorParams.paper()
        >>> big = pc.model.LargeSignalActuator.from_bias_table(
        ...     [-0.5, 0.0, 0.5], C=[4.5e-5, 5.33e-5, 6e-5], R=[18.0, 15.0, 12.0], params=p)
        >>> q = big.level_at_bias(0.5)
        >>> round(big.linearize(q).R, 9), round(float(big.bias_at(q)), 9)
        (12.0, 0.5)
        """
        given = {"D": D, "R": R, "C": C, "Cm": Cm}
        if isinstance(bias, Mapping):
            table = dict(bias)
            if "bias" not in table:
                raise ValueError(f"bias: a mapping needs the key 'bias' [V]; it has "
                                 f"{sorted(table)}")
            for name in CURVE_FIELDS:
                if name in table and table[name] is not None:
                    if given[name] is not None:
                        raise ValueError(f"{name} given both in the mapping and as a keyword")
                    given[name] = table[name]
            bias = table["bias"]
        p = ActuatorParams.paper() if params is None else check_params(params, "params")
        b = np.asarray(bias, float)
        if b.ndim != 1 or b.size < 2:
            raise ValueError(f"bias must be a 1-D array of at least 2 biases [V], got shape "
                             f"{b.shape}")
        if not np.all(np.isfinite(b)) or not np.all(np.diff(b) > 0):
            raise ValueError(f"bias must be finite and strictly increasing [V], got {b.tolist()}")
        if not b[0] <= 0.0 <= b[-1]:
            raise ValueError(f"bias must span 0 V (the rest level), got {b[0]!r}..{b[-1]!r} V")
        n = b.size
        cols = [np.full(n, getattr(p, name)) if given[name] is None else
                _table(given[name], name, n) for name in CURVE_FIELDS]
        values = np.column_stack(cols)
        H = 1.0 + p.h / p.delta
        Cint = PchipInterpolator(b, values[:, 2]).antiderivative()
        levels = H * (Cint(b) - Cint(0.0))
        obj = cls.__new__(cls)
        for _ in range(100):  # the levels at which the model rests at the table's biases
            obj._setup(p, levels, values, PchipInterpolator, 1, "")
            miss = b - obj.bias_at(levels)
            if float(np.max(np.abs(miss))) < 1e-12:
                break
            levels = levels + miss * H * values[:, 2]
            levels = levels - obj._zero_shift(levels, b)
        obj._setup(p, levels, values, PchipInterpolator, n_modes, "from a bias table")
        miss = float(np.max(np.abs(b - obj.bias_at(levels))))
        if miss > 1e-9:
            raise ValueError(f"bias: the levels of the table's biases could not be placed so "
                             f"that the model rests at them (off by {miss:.3g} V); a table whose "
                             f"C changes by orders of magnitude between rows needs more rows")
        obj.table_bias = b
        return obj

    @staticmethod
    def _zero_shift(levels, b):
        """Keep level 0 at bias 0 where the table has a row at 0 V."""
        i = np.nonzero(b == 0.0)[0]
        return float(levels[i[0]]) if i.size else 0.0

    # -- the curves -----------------------------------------------------------------------------
    def _scalar(self, q: float):
        """``(D, R, 1/C, Cm, V_0, y)`` at one level: the curves and their integrals, held (the
        integrals continued with the end slopes) beyond the grid; the scalar source of
        :func:`polyctl.compiled._ls_curves`, which the time-domain model runs too."""
        return _curves_py(q, self._knots, self._c, self._ci, self._lc)

    def _at(self, q) -> np.ndarray:
        """:meth:`_scalar` at each of the level(s) ``q``: shape ``q.shape + (6,)``."""
        qa = np.asarray(q, float)
        return np.array([self._scalar(v) for v in qa.ravel().tolist()]).reshape(qa.shape + (6,))

    def _params_at(self, q: float) -> ActuatorParams:
        D, R, E, Cm, _, _ = self._scalar(q)
        g = self.geometry
        return ActuatorParams(D=float(D), h=g.h, R=float(R), delta=g.delta, C=float(1.0 / E),
                              Cm=float(Cm))

    def linearize(self, level: float | None = None) -> ActuatorParams:
        """The small-signal model at rest at ``level``: the diffusive-elastic parameters there.

        Parameters
        ----------
        level : float or None
            Stored charge [C] relative to rest; None is rest (0), where a run from rest starts.

        Returns
        -------
        ActuatorParams
            ``D, R, C, Cm`` of the level, ``h`` and ``delta`` of the model.

        Raises
        ------
        TypeError, ValueError
            A level that is not a finite real number.

        Examples
        --------
        >>> big = pc.model.LargeSignalActuator.illustrative(pc.ActuatorParams.paper())
        >>> p1 = big.linearize(big.level_at_bias(0.5))
        >>> p1.R < big.params.R
        True
        """
        q = 0.0 if level is None else check_float(level, "level", "C")
        return self._params_at(q)

    def parameters_at(self, levels) -> dict:
        """``{"D", "R", "C", "Cm": array}`` at the levels [C].

        Parameters
        ----------
        levels : array_like
            Levels [C].

        Returns
        -------
        dict of numpy.ndarray
            The parameters [SI], shaped like ``levels``.

        Examples
        --------
        >>> big = pc.model.LargeSignalActuator.illustrative(pc.ActuatorParams.paper())
        >>> big.parameters_at([0.0])["D"]
        array([2.e-10])
        """
        v = self._at(levels)
        return {"D": v[..., 0], "R": v[..., 1], "C": 1.0 / v[..., 2], "Cm": v[..., 3]}

    def bias_at(self, level):
        """The DC voltage [V] at which the model rests at ``level`` [C].

        Parameters
        ----------
        level : float or array_like
            Levels [C].

        Returns
        -------
        float or numpy.ndarray
            ``V_0(level)`` [V].

        Examples
        --------
        >>> big = pc.model.LargeSignalActuator.illustrative(pc.ActuatorParams.paper())
        >>> float(big.bias_at(0.0))
        0.0
        """
        return self._at(level)[..., 4]

    def level_at_bias(self, bias: float) -> float:
        """The level [C] at which the model rests under the DC voltage ``bias`` [V].

        Parameters
        ----------
        bias : float
            DC voltage [V].

        Returns
        -------
        float
            The level [C] (``bias_at`` inverted; it is strictly increasing).

        Raises
        ------
        TypeError, ValueError
            ``bias`` not a finite real number.

        Examples
        --------
        >>> big = pc.model.LargeSignalActuator.illustrative(pc.ActuatorParams.paper())
        >>> round(float(big.bias_at(big.level_at_bias(0.3))), 12)
        0.3
        """
        v = check_float(bias, "bias", "V")
        q = v * self.h_ratio * self.params.C
        for _ in range(60):  # Newton: dV_0/dq = 1/(H C(q)) > 0
            _, _, E, _, V0, _ = self._scalar(q)
            step = (V0 - v) * self.h_ratio / E
            q -= step
            if abs(step) <= 1e-15 * max(abs(q), 1e-30) + 1e-300:
                break
        return float(q)

    def displacement_at(self, level):
        """The displacement [m] at rest at ``level`` [C], ``integral_0^level Cm``.

        Parameters
        ----------
        level : float or array_like
            Levels [C].

        Returns
        -------
        float or numpy.ndarray
            Displacement [m].

        Examples
        --------
        >>> p = pc.ActuatorParams.paper()
        >>> big = pc.model.LargeSignalActuator(p)
        >>> round(float(big.displacement_at(0.01)) / (p.Cm * 0.01), 12)
        1.0
        """
        return self._at(level)[..., 5]

    # -- the time-domain model ------------------------------------------------------------------
    def _constants(self, n_modes: int) -> np.ndarray:
        """The constant vector of :data:`polyctl.compiled.LARGE_SIGNAL_CONSTANTS` with
        ``n_modes`` modes (0: the curves alone), no mechanics (feedthrough 1); the relative
        tolerance (0 here) is the sampled plant's to set."""
        L = compiled.LARGE_SIGNAL_CONSTANTS
        lc = np.zeros(L["size"])
        g = self.geometry
        lc[L["lo"]], lc[L["hi"]] = self.level_range
        lc[L["qs"]] = g.C
        lc[L["H"]] = self.h_ratio
        if n_modes:
            lc[L["r"]] = remainder_fraction(g.h / g.delta, n_modes)
        lc[L["kd"]] = 2.0 / (g.h * g.delta)
        lc[L["i0V"]] = self._i0[2]
        lc[L["i0y"]] = self._i0[3]
        lc[L["slope_lo"]] = self._slope_lo
        lc[L["slope_hi"]] = self._slope_hi
        lc[L["Dm"]] = 1.0
        lc[L["max_steps"]] = compiled.LARGE_SIGNAL_MAX_STEPS
        return lc

    def packed(self, n_modes: int | None = None) -> tuple:
        """The model as the arrays of the scalar source in :mod:`polyctl.compiled`
        (:func:`~polyctl.compiled._ls_rhs`): ``(n, mu2, knots, c, ci, lc)``.

        Parameters
        ----------
        n_modes : int, optional
            Diffusion modes; None is :attr:`n_modes`.

        Returns
        -------
        tuple
            The mode count, the modes' ``mu_n^2`` [1/m^2], the curves' knots [C], the
            coefficients of the curves and of their integrals per interval, and the constant
            vector (:data:`~polyctl.compiled.LARGE_SIGNAL_CONSTANTS`).

        Examples
        --------
        >>> big = pc.model.LargeSignalActuator.illustrative(pc.ActuatorParams.paper())
        >>> n, mu2, knots, c, ci, lc = big.packed(3)
        >>> n, mu2.shape, c.shape[1:], ci.shape[1:]
        (3, (3,), (4, 4), (5, 4))
        """
        n, mu2, _, _ = self._modal(self.n_modes if n_modes is None else n_modes)
        return n, mu2, self._knots, self._c, self._ci, self._constants(n)

    def _modal(self, n_modes):
        n = check_int(n_modes, "n_modes", 1, MAX_MODES)
        g = self.geometry
        mu2 = np.array([math.pi**2 * (2 * i + 1) ** 2 / (4 * g.h**2) for i in range(n)])
        return n, mu2, 2.0 / (g.h * g.delta), remainder_fraction(g.h / g.delta, n)

    def state_scale(self) -> float:
        """The charge [C] one unit of the model's states stands for: ``C`` at rest times 1 V.

        Returns
        -------
        float
            The scale [C].

        Examples
        --------
        >>> big = pc.model.LargeSignalActuator(pc.ActuatorParams.paper())
        >>> big.state_scale()
        5.33e-05
        """
        return self.params.C

    def functions(self, n_modes: int | None = None):
        """``(rhs, output, current)``: the model's right-hand side ``rhs(x, V) -> dx/dt``, its
        displacement ``output(x) -> y`` [m] and current ``current(x, V) -> I`` [A].

        The state is ``x = [q, q_0, ..., q_{N-1}] /`` :meth:`state_scale`: the level and the
        modes' charges.

        Parameters
        ----------
        n_modes : int, optional
            Diffusion modes; None is :attr:`n_modes`.

        Returns
        -------
        tuple of callable
            The three functions.

        Examples
        --------
        >>> big = pc.model.LargeSignalActuator(pc.ActuatorParams.paper())
        >>> rhs, output, current = big.functions(3)
        >>> bool(rhs(np.zeros(4), 1.0)[0] > 0), output(np.zeros(4)), current(np.zeros(4), 1.5)
        (True, 0.0, 0.1)
        """
        n, mu2, knots, c, ci, lc = self.packed(n_modes)
        qs = self.state_scale()
        none, none2 = np.zeros(0), np.zeros((0, 0))
        curves = self._scalar

        def rhs(x, V):
            out = np.empty(n + 1)
            _rhs_py(np.asarray(x, float), float(V), n, mu2, knots, c, ci, lc, none2, none, none,
                    none2, none, out)
            return out

        def output(x):
            return float(curves(qs * float(x[0]))[5])

        def current(x, V):  # I = dq/dt
            return float(rhs(x, V)[0] * qs)

        return rhs, output, current

    def equilibrium(self, level: float, n_modes: int | None = None) -> np.ndarray:
        """The state at rest at ``level`` [C] (the input is :meth:`bias_at` of it).

        Parameters
        ----------
        level : float
            Level [C].
        n_modes : int, optional
            Diffusion modes; None is :attr:`n_modes`.

        Returns
        -------
        numpy.ndarray
            The state (layout of :meth:`functions`).

        Examples
        --------
        >>> big = pc.model.LargeSignalActuator.illustrative(pc.ActuatorParams.paper())
        >>> rhs, _, _ = big.functions(3)
        >>> x = big.equilibrium(0.05, 3)
        >>> bool(np.max(np.abs(rhs(x, float(big.bias_at(0.05))))) < 1e-12)
        True
        """
        q = check_float(level, "level", "C")
        n, mu2, kd, r = self._modal(self.n_modes if n_modes is None else n_modes)
        qs = self.state_scale()
        QC = q / self.h_ratio
        return np.concatenate(([q], kd * QC / mu2)) / qs

    def io_system(self, n_modes: int | None = None, name: str = "plant") -> ct.NonlinearIOSystem:
        """The model as a :class:`control.NonlinearIOSystem`: input ``V`` [V], outputs ``y`` [m]
        and ``I`` [A], states ``q`` and ``q0``... (:meth:`functions`).

        Parameters
        ----------
        n_modes : int, optional
            Diffusion modes; None is :attr:`n_modes`.
        name : str, optional
            System name.

        Returns
        -------
        control.NonlinearIOSystem
            The plant; its zero state is rest.

        Examples
        --------
        >>> big = pc.model.LargeSignalActuator(pc.ActuatorParams.paper())
        >>> P = big.io_system(4)
        >>> P.nstates, P.input_labels, P.output_labels
        (5, ['V'], ['y', 'I'])
        """
        check_str(name, "name")
        n = self.n_modes if n_modes is None else check_int(n_modes, "n_modes", 1, MAX_MODES)
        rhs, output, current = self.functions(n)

        def upd(t, x, u, params):
            return rhs(x, u[0])

        def out(t, x, u, params):
            return np.array([output(x), current(x, u[0])])

        return ct.nlsys(upd, out, inputs=["V"], outputs=["y", "I"],
                        states=["q"] + [f"q{i}" for i in range(n)], name=name)

    def __repr__(self):
        lo, hi = self.level_range
        what = f"{self.label}; " if self.label else ""
        return (f"LargeSignalActuator({what}levels {lo:.3g}..{hi:.3g} C, "
                f"{self.n_modes} modes)")

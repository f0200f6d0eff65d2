"""Time-domain plant: the modal form of the diffusive-elastic model.

The diffusion layer (``0 < x < h``, concentration fixed at ``x = 0`` by the double layer, no flux at
``x = h``) has eigenfunctions ``sin((2n+1) pi x / (2h))`` that do not depend on D. Projecting the
stored ion charge on them gives, with ``Q_C`` the double-layer charge and ``q_n`` the modal charges,

    dq_n/dt = -p_n q_n + k Q_C,            p_n = pi^2 (2n+1)^2 D / (4 h^2),  k = 2 D / (h delta)
    (1 + r) dQ_C/dt + sum_n dq_n/dt = I,   I = (V - Q_C / C) / R
    y = Cm ((1 + r) Q_C + sum_n q_n)

which is exact when D, R, C and Cm vary in time (the charges are the physical states). The constant
``r = h/delta - sum_{n<N} k/p_n`` holds the truncated modes in quasi-steady state (it does not depend
on D), so that the DC gain ``Cm C (1 + h/delta)`` is exact for any number of modes; ``remainder=False``
gives the plain truncation. States are scaled by the nominal charge per volt ``C`` so that they are
of order one volt.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import control as ct
import numpy as np
from numpy.typing import ArrayLike

from .._validate import check_bool, check_float, check_int, check_pair, check_str, check_time_grid
from ..discretize import diagonal_zoh_response
from .exact import displacement_response
from .params import ActuatorParams, check_params

__all__ = ["ModalMatrices", "modal_matrices", "modal_plant", "scheduled_plant",
           "mode_count_for_accuracy", "zoh_response", "modal_diagonal", "MAX_MODES",
           "check_modes"]

#: Most diffusion modes any function here builds. The state matrix has ``(n_modes + 1)**2`` entries:
#: 2000 modes are 32 MiB, and ``modal_plant(p, 10**5)`` would ask for 74.5 GiB. Raise it (e.g.
#: ``polyctl.model.plant.MAX_MODES = 5000``) on a machine with the memory; it is read at each call.
MAX_MODES = 2000

#: Relative accuracy below which :func:`mode_count_for_accuracy` cannot tell a modal plant from the
#: exact model in double precision (the sums of up to :data:`MAX_MODES` terms round at ~1e-13).
_ROUNDING_FLOOR = 1e-12


def check_modes(n_modes: int, name: str = "n_modes", minimum: int = 1) -> int:
    """An integer number of diffusion modes ``minimum <= n <= MAX_MODES``.

    Parameters
    ----------
    n_modes : int
        The number of modes [1].
    name : str, optional
        Its name in messages.
    minimum : int, optional
        Fewest modes allowed [1].

    Returns
    -------
    int
        ``n_modes``.

    Raises
    ------
    TypeError
        For a value that is not an integer.
    ValueError
        Out of range; for too many modes the message names the memory the state matrix would take.

    Examples
    --------
    >>> check_modes(11)
    11
    """
    n = check_int(n_modes, name, minimum)
    if n > MAX_MODES:
        try:
            need = 8.0 * float(n + 1) ** 2
        except OverflowError:
            need = math.inf
        raise ValueError(f"{name}={n} asks for a {n + 1} x {n + 1} state matrix "
                         f"({_gib(need)}); at most polyctl.model.plant.MAX_MODES = {MAX_MODES} "
                         f"modes ({_gib(8.0 * (MAX_MODES + 1) ** 2)}); raise MAX_MODES if the "
                         f"machine has the memory")
    return n


def _gib(nbytes: float) -> str:
    """``nbytes`` in MiB or GiB, for messages."""
    if not math.isfinite(nbytes):
        return "an unbounded amount of memory"
    if nbytes < 2**30:
        return f"{nbytes / 2**20:.3g} MiB"
    return f"{nbytes / 2**30:.3g} GiB"


@dataclass(frozen=True)
class ModalMatrices:
    """``dx/dt = A x + B V``, ``y = Cy x``, ``I = Ci x + Di V`` for the modal plant (scaled states).

    Parameters
    ----------
    A : numpy.ndarray
        State matrix ``(n + 1, n + 1)`` [1/s].
    B : numpy.ndarray
        Input matrix ``(n + 1, 1)`` [1/(V s)].
    Cy : numpy.ndarray
        Displacement output row ``(1, n + 1)`` [m].
    Ci : numpy.ndarray
        Current output row ``(1, n + 1)`` [A].
    Di : float
        Feed-through of the current [S].
    charge_scale : float
        Charge of one state unit [C].
    remainder : float
        Constant remainder ``r`` of the truncated modes [1].

    Examples
    --------
    >>> m = modal_matrices(pc.ActuatorParams.paper(), n_modes=5)
    >>> m.A.shape, m.B.shape, m.Cy.shape
    ((6, 6), (6, 1), (1, 6))
    """

    A: np.ndarray
    B: np.ndarray
    Cy: np.ndarray
    Ci: np.ndarray
    Di: float
    charge_scale: float   # [C] per state unit
    remainder: float      # r (dimensionless)


def remainder_fraction(h_over_delta: float, n_modes: int) -> float:
    """``r = (h/delta) (1 - (8/pi^2) sum_{n<N} 1/(2n+1)^2)``: the truncated modes' share of the DC gain."""
    h_over_delta = check_float(h_over_delta, "h_over_delta", "1", positive=True)
    n_modes = check_modes(n_modes, "n_modes", 0)
    partial = math.fsum(1.0 / (2 * i + 1) ** 2 for i in range(n_modes))
    return h_over_delta * max(0.0, 1.0 - 8.0 / math.pi**2 * partial)


def modal_matrices(p: ActuatorParams, n_modes: int = 40, remainder: bool = True,
                   charge_scale: float | None = None) -> ModalMatrices:
    """State-space matrices of the modal plant for parameters ``p``.

    Parameters
    ----------
    p : ActuatorParams
        Actuator parameters.
    n_modes : int, optional
        Number of diffusion modes [1]; the order is ``n_modes + 1``.
    remainder : bool, optional
        Hold the truncated modes in quasi-steady state (exact DC gain).
    charge_scale : float or None, optional
        Charge of one state unit [C], finite and > 0; default ``p.C`` times one volt. Pass the
        nominal value when the parameters vary, so that states keep their meaning.

    Returns
    -------
    ModalMatrices
        The matrices.

    Raises
    ------
    TypeError, ValueError
        For a bad argument.

    Examples
    --------
    >>> modal_matrices(pc.ActuatorParams.paper(), n_modes=3).A.shape
    (4, 4)
    """
    check_params(p, "p")
    n = check_modes(n_modes)
    remainder = check_bool(remainder, "remainder")
    qs = p.C if charge_scale is None else check_float(charge_scale, "charge_scale", "C",
                                                       positive=True)
    r = remainder_fraction(p.h / p.delta, n) if remainder else 0.0
    k = p.diffusion_gain
    poles = np.array([p.diffusion_pole(i) for i in range(n)])
    A = np.zeros((n + 1, n + 1))
    A[1:, 1:] = np.diag(-poles)
    A[1:, 0] = k
    # (1 + r) x0' = V/(R qs) - x0/(R C) - sum_n x_n'
    A[0, 0] = (-1.0 / (p.R * p.C) - n * k) / (1.0 + r)
    A[0, 1:] = poles / (1.0 + r)
    B = np.zeros((n + 1, 1))
    B[0, 0] = 1.0 / (p.R * qs * (1.0 + r))
    Cy = np.empty((1, n + 1))
    Cy[0, 0] = p.Cm * qs * (1.0 + r)
    Cy[0, 1:] = p.Cm * qs
    # I = (V - qs x0 / C) / R
    Ci = np.zeros((1, n + 1))
    Ci[0, 0] = -qs / (p.C * p.R)
    return ModalMatrices(A=A, B=B, Cy=Cy, Ci=Ci, Di=1.0 / p.R, charge_scale=qs, remainder=r)


def modal_plant(p: ActuatorParams, n_modes: int = 40, remainder: bool = True,
                with_current: bool = False, name: str = "actuator") -> ct.StateSpace:
    """High-order :class:`control.StateSpace` of the actuator, input ``V`` [V], output ``y`` [m].

    Parameters
    ----------
    p : ActuatorParams
        Actuator parameters.
    n_modes : int, optional
        Number of diffusion modes [1]; order ``n_modes + 1``. Its frequency response converges to
        the exact model as ``n_modes`` grows (error ~ ``n_modes**-3`` below the first truncated pole
        with the remainder, ~ ``n_modes**-1`` without).
    remainder : bool, optional
        Hold the truncated modes in quasi-steady state (exact DC gain).
    with_current : bool, optional
        Add the output ``I`` [A], the current through R (eq. 8 corrected).
    name : str, optional
        System name.

    Returns
    -------
    control.StateSpace
        The plant, with outputs ``y`` (and ``I``).

    Raises
    ------
    TypeError, ValueError
        For a bad argument.

    Examples
    --------
    >>> G = modal_plant(pc.ActuatorParams.paper(), n_modes=11)
    >>> G.nstates, G.input_labels, G.output_labels
    (12, ['V'], ['y'])
    >>> round(float(G.dcgain()) * 1e3, 4)                # exact DC gain [mm/V]
    0.3436
    """
    check_params(p, "p")
    n_modes = check_modes(n_modes)
    check_bool(remainder, "remainder")
    with_current = check_bool(with_current, "with_current")
    check_str(name, "name")
    m = modal_matrices(p, n_modes, remainder)
    if with_current:
        Cmat = np.vstack([m.Cy, m.Ci])
        Dmat = np.array([[0.0], [m.Di]])
        outputs = ["y", "I"]
    else:
        Cmat, Dmat, outputs = m.Cy, np.zeros((1, 1)), ["y"]
    states = ["Q_C"] + [f"q{i}" for i in range(n_modes)]
    return ct.ss(m.A, m.B, Cmat, Dmat, name=name, inputs=["V"], outputs=outputs, states=states)


def mode_count_for_accuracy(p: ActuatorParams, rel_tol: float = 0.01,
                            omega: tuple[float, float] = (1e-2, 1e2), remainder: bool = True,
                            max_modes: int = 400) -> int:
    """Smallest number of modes whose frequency response is within ``rel_tol`` of the exact model
    (relative error of the complex response) on a log grid over the band ``omega`` [rad/s].

    Parameters
    ----------
    p : ActuatorParams
    rel_tol : float
        Largest relative error [1], finite and > 0.
    omega : (float, float)
        Band ``(low, high)`` [rad/s], ``0 < low < high``.
    remainder : bool
        Count modes of the plant with the constant remainder (error ~ ``n**-3``) or without it
        (~ ``n**-1``).
    max_modes : int
        Most modes tried, ``1 <= max_modes <=`` :data:`MAX_MODES`.

    Returns
    -------
    int

    Raises
    ------
    ValueError
        If no count up to ``max_modes`` reaches ``rel_tol``, at once when ``rel_tol`` is below
        the rounding floor of the comparison (1e-12) or when the error's known rate of decrease
        (``n**-3``, ``n**-1`` without the remainder) from the counts tried puts ``max_modes``
        more than 100 times above ``rel_tol``. Each call costs a few milliseconds.

    Examples
    --------
    >>> mode_count_for_accuracy(pc.ActuatorParams.paper())
    11
    """
    check_params(p, "p")
    rel_tol = check_float(rel_tol, "rel_tol", "1", positive=True)
    lo_w, hi_w = check_pair(omega, "omega", "rad/s", "frequencies")
    remainder = check_bool(remainder, "remainder")
    max_modes = check_modes(max_modes, "max_modes")
    if rel_tol < _ROUNDING_FLOOR:
        raise ValueError(f"rel_tol={rel_tol!r} is below {_ROUNDING_FLOOR:g}, the rounding floor "
                         f"at which a modal plant can be compared with the exact model in double "
                         f"precision")
    w = np.logspace(np.log10(lo_w), np.log10(hi_w), 200)
    rate = 3.0 if remainder else 1.0
    n = min(32, max_modes)
    while True:  # a few modes are usually enough: look there first, then up to max_modes
        err = _modal_errors(p, w, n, remainder)
        ok = np.nonzero(err < rel_tol)[0]
        if ok.size:
            return int(ok[0]) + 1
        best = float(err.min())
        predicted = best * (n / max_modes) ** rate
        if n == max_modes or predicted > 100.0 * rel_tol:
            how = ("" if n == max_modes else
                   f"; at the error's rate n**-{rate:g}, {max_modes} modes would give about "
                   f"{predicted:.3g}")
            raise ValueError(f"no modal plant with <= {max_modes} modes reaches "
                             f"rel_tol={rel_tol} (best {best:.3g} at "
                             f"{int(np.argmin(err)) + 1} modes{how})")
        n = min(4 * n, max_modes)


def _modal_errors(p: ActuatorParams, w: np.ndarray, max_modes: int, remainder: bool) -> np.ndarray:
    """Peak relative error on ``w`` [rad/s] of the modal plant of every order ``1..max_modes``.

    The modal plant's transfer function is the exact one with ``g`` replaced by its truncated
    series (plus the constant remainder): ``Cm / (s R + 1/(C (1 + g_N(s))))``,
    ``g_N = r_N + k sum_{n<N} 1/(s + p_n)`` (:func:`modal_matrices` realises it), so all orders
    come from one cumulative sum, in milliseconds.
    """
    s = 1j * np.asarray(w, float)
    exact = displacement_response(p, s)
    n = np.arange(max_modes)
    poles = np.pi**2 * (2 * n + 1) ** 2 * p.D / (4 * p.h**2)
    terms = p.diffusion_gain / (s[None, :] + poles[:, None])
    g = np.cumsum(terms, axis=0)
    if remainder:
        partial = np.cumsum(1.0 / (2 * n + 1.0) ** 2)
        r = (p.h / p.delta) * np.maximum(0.0, 1.0 - 8.0 / np.pi**2 * partial)
        g = g + r[:, None]
    model = p.Cm / (s[None, :] * p.R + 1.0 / (p.C * (1.0 + g)))
    return np.max(np.abs(model / exact[None, :] - 1.0), axis=1)


def _ss_freq(A, B, Cy, w):
    """Frequency response of a SISO state space on ``w`` by solving ``(jwI - A) x = B``."""
    n = A.shape[0]
    eye = np.eye(n)
    out = np.empty(len(w), dtype=complex)
    for i, wi in enumerate(w):
        out[i] = (Cy @ np.linalg.solve(1j * wi * eye - A, B))[0, 0]
    return out


def zoh_response(p: ActuatorParams, t: ArrayLike, V: ArrayLike, n_modes: int = 40) -> np.ndarray:
    """Displacement of the modal plant at rest at ``t[0]``, driven by ``V`` under a zero-order hold.

    ``V[k]`` is applied on ``[t[k], t[k+1])``. The result is exact for that input (no integration
    error) on any grid: the modal plant (:func:`modal_matrices`, with the remainder) becomes
    symmetric under the diagonal scaling ``s_j^2 = A[j, 0] / A[0, j]``, so it is diagonalised
    with an orthogonal eigenbasis (:func:`numpy.linalg.eigh`) and propagated in those modal
    coordinates by :func:`polyctl.discretize.diagonal_zoh_response`.

    Parameters
    ----------
    p : ActuatorParams
        Parameters of the plant (constant over ``t``).
    t : array_like, shape (n,)
        Sample times [s], finite, >= 0, strictly increasing (uniform or not), n >= 2.
    V : array_like, shape (n,)
        Applied voltage [V] at ``t``; real and finite.
    n_modes : int
        Diffusion modes of the plant (>= 1).

    Returns
    -------
    ndarray, shape (n,)
        Tip displacement [m] at ``t``; ``y[0] = 0``.

    Raises
    ------
    TypeError
        ``p`` not an ActuatorParams, complex or non-numeric ``V``, ``n_modes`` not an integer.
    ValueError
        A bad time grid, ``V`` of another shape than ``t`` or not finite, ``n_modes < 1``.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> t = np.linspace(0.0, 200.0, 2001)
    >>> y = zoh_response(p, t, np.ones(t.size), n_modes=11)
    >>> round(float(y[-1] / p.dc_gain), 3)              # settled at the DC gain
    1.0
    """
    check_params(p, "p")
    tt = check_time_grid(t, "t")
    u = np.asarray(V)
    if np.iscomplexobj(u) or not (np.issubdtype(u.dtype, np.number) or u.dtype == bool):
        raise TypeError(f"V must be an array of real numbers [V], got dtype {u.dtype}")
    u = u.astype(float)
    if u.shape != tt.shape:
        raise ValueError(f"V must have the shape of t {tt.shape}, got {u.shape}")
    if not np.all(np.isfinite(u)):
        i = int(np.nonzero(~np.isfinite(u))[0][0])
        raise ValueError(f"V must be finite [V]: V[{i}] = {u[i]!r}")
    lam, bz, cz = modal_diagonal(p, check_modes(n_modes))
    return diagonal_zoh_response(lam, bz, cz, tt, u)


def modal_diagonal(p: ActuatorParams, n_modes: int = 40) -> tuple:
    """The modal plant (:func:`modal_matrices`, with the remainder) in its eigen-coordinates:
    ``dz/dt = diag(lam) z + bz V``, ``y = cz z``.

    The plant becomes symmetric under the diagonal scaling ``s_j^2 = A[j, 0] / A[0, j]``, so it
    is diagonalised with an orthogonal eigenbasis (:func:`numpy.linalg.eigh`): accurate however
    far apart its poles are.

    Parameters
    ----------
    p : ActuatorParams
    n_modes : int
        Diffusion modes, ``1 <= n_modes <=`` :data:`MAX_MODES`.

    Returns
    -------
    lam : ndarray, shape (n_modes + 1,)
        Poles [rad/s], real and negative, ascending.
    bz, cz : ndarray, shape (n_modes + 1,)
        Input [1/s per V, scaled states] and output [m per scaled state] vectors.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> lam, bz, cz = modal_diagonal(p, 3)
    >>> lam.shape, bool(np.all(lam < 0)), bool(np.all(np.diff(lam) > 0))
    ((4,), True, True)
    >>> round(float(-np.sum(cz * bz / lam)) / p.dc_gain, 6)      # DC gain -c A^-1 b [m/V]
    1.0
    """
    check_params(p, "p")
    m = modal_matrices(p, check_modes(n_modes))
    A, b, c = m.A, m.B[:, 0], m.Cy[0]
    # S^-1 A S is symmetric for s_j^2 = A[j, 0] / A[0, j] (A[j, 0] = k, A[0, j] = p_j / (1 + r))
    scale = np.ones(A.shape[0])
    scale[1:] = np.sqrt(A[1:, 0] / A[0, 1:])
    As = A * scale[None, :] / scale[:, None]
    lam, Q = np.linalg.eigh(0.5 * (As + As.T))
    return lam, Q.T @ (b / scale), (c * scale) @ Q


class _ScheduledRHS:
    """Right-hand side of the modal plant whose D, R, C, Cm follow ``schedule(t)``."""

    def __init__(self, nominal: ActuatorParams, schedule, n_modes: int, remainder: bool):
        self.nominal = nominal
        self.schedule = schedule
        self.n = n_modes
        self.qs = nominal.C
        self.r = remainder_fraction(nominal.h / nominal.delta, n_modes) if remainder else 0.0
        # p_n / D: fixed by h, so D enters as one scalar factor
        self.mu2 = np.array([math.pi**2 * (2 * i + 1) ** 2 / (4 * nominal.h**2)
                             for i in range(n_modes)])
        self.k_per_D = 2.0 / (nominal.h * nominal.delta)

    def params(self, t):
        return self.schedule(t) if self.schedule is not None else self.nominal

    def updfcn(self, t, x, u, params):
        p = self.params(t)
        V = u[0]
        x0 = x[0]
        xn = x[1:]
        dxn = -p.D * self.mu2 * xn + p.D * self.k_per_D * x0
        current = (V - self.qs * x0 / p.C) / (p.R * self.qs)
        dx0 = (current - np.sum(dxn)) / (1.0 + self.r)
        return np.concatenate(([dx0], dxn))

    def outfcn(self, t, x, u, params):
        p = self.params(t)
        y = p.Cm * self.qs * ((1.0 + self.r) * x[0] + np.sum(x[1:]))
        current = (u[0] - self.qs * x[0] / p.C) / p.R
        return np.array([y, current])


def scheduled_plant(nominal: ActuatorParams, schedule: Callable[[float], ActuatorParams] | None = None,
                    n_modes: int = 40, remainder: bool = True, name: str = "plant") -> ct.NonlinearIOSystem:
    """The modal plant as a :class:`control.NonlinearIOSystem` whose parameters follow a schedule.

    The block has input ``V`` [V], outputs ``y`` [m] and ``I`` [A], and states ``Q_C``, ``q0``...
    (charges divided by the nominal ``C`` times one volt).

    Parameters
    ----------
    nominal : ActuatorParams
        Parameters at ``t = 0``; they fix ``h`` and ``delta`` (the mode shapes) and the state scale.
    schedule : callable or None, optional
        ``t -> ActuatorParams``: the plant's true parameters at time ``t`` [s]. Only D, R, C and Cm
        may change: the modal basis is that of the nominal ``h`` and ``delta``. None keeps
        ``nominal``.
    n_modes : int, optional
        Number of diffusion modes [1] (>= 1).
    remainder : bool, optional
        Hold the truncated modes in quasi-steady state (exact DC gain).
    name : str, optional
        System name.

    Returns
    -------
    control.NonlinearIOSystem
        The scheduled plant.

    Raises
    ------
    TypeError, ValueError
        For a bad argument.

    Examples
    --------
    >>> p = pc.ActuatorParams.paper()
    >>> P = scheduled_plant(p, pc.schedules.StepChange(p, 10.0, D=0.8), n_modes=5)
    >>> P.nstates, P.input_labels, P.output_labels
    (6, ['V'], ['y', 'I'])
    """
    check_params(nominal, "nominal")
    n = check_modes(n_modes)
    remainder = check_bool(remainder, "remainder")
    check_str(name, "name")
    if schedule is not None:
        if not callable(schedule):
            raise TypeError(f"schedule must be a callable t -> ActuatorParams, got "
                            f"{type(schedule).__name__}")
        p0 = schedule(0.0)
        check_params(p0, "schedule(0.0)")
        for f in ("h", "delta"):
            if not math.isclose(getattr(p0, f), getattr(nominal, f), rel_tol=1e-12):
                raise ValueError(f"schedule may not change {f} (the mode shapes): "
                                 f"{getattr(p0, f)!r} != nominal {getattr(nominal, f)!r}")
    rhs = _ScheduledRHS(nominal, schedule, n, remainder)
    states = ["Q_C"] + [f"q{i}" for i in range(n)]
    return ct.nlsys(rhs.updfcn, rhs.outfcn, name=name, inputs=["V"], outputs=["y", "I"],
                    states=states)

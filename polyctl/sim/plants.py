"""The plant protocol: what a sampled-data loop needs of the plant it drives.

A *sampled plant* advances its state over one sample interval with the voltage held there
(zero-order hold, as every digital controller and DAC does) and gives the true output at each
sample instant. Two methods and one attribute:

========================================  =====================================================
``dt``                                    the sample time [s]
``start() -> x``                          the state at ``t = 0`` (rest)
``output(x, k) -> y``                     the true output [m] at the sample ``t_k = k dt``
``advance(x, V, k) -> x``                 the state at ``t_{k+1}`` with ``V`` [V] held on
                                          ``[t_k, t_{k+1})``
``measured(x, k) -> y_s``                 optional: what the sensor reads at ``t_k`` (before
                                          the noise); without it, the true output
``parameters() -> dict``                  optional: the physical parameters on each interval
                                          (``D``, ``R``, ``C``, ``Cm`` arrays) for the metrics
========================================  =====================================================

Implementations (each with the lab's extra dynamics of :class:`ExtraDynamics`, exact: the
bender's mechanics after the actuator, a sensor on the measured signal only, a transport delay
of whole samples on the voltage):

- :class:`ModalActuatorPlant`: the diffusive-elastic actuator in its modal form, exactly sampled,
  following the scenario's schedule (the plant of every scenario built from
  :class:`~polyctl.ActuatorParams`);
- :class:`LTIPlant`: any SISO python-control LTI plant, continuous (sampled exactly with a
  zero-order hold) or discrete-time at the loop's sample time;
- :class:`NonlinearPlant`: a continuous-time SISO :class:`control.NonlinearIOSystem`,
  integrated over each sample interval by :func:`scipy.integrate.solve_ivp`;
- :class:`LargeSignalPlant`: the :class:`~polyctl.model.large_signal.LargeSignalActuator`
  integrated over each sample interval by a compiled Dormand-Prince pair with error control
  (:func:`polyctl.compiled.large_signal_advance`; a transport delay of whole samples as above);
- :class:`HysteresisPlant`: any of them (with its delay, without mechanics or a sensor)
  followed by a :class:`~polyctl.model.hysteresis.Hysteresis` element on its output, then by
  the mechanics and the sensor (sampled exactly for an element's output linear over each
  sample).

:meth:`polyctl.Scenario.sampled_plant` gives the plant of a scenario. The generic loop of
:func:`polyctl.sim.digital_loop.run_loop` runs any controller against any of them; neither knows
the other's type.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import control as ct
import numpy as np
from scipy.integrate import solve_ivp

from .. import compiled
from .._validate import check_float, check_int
from ..discretize import zoh
from ..model.hysteresis import Hysteresis
from ..model.large_signal import LargeSignalActuator
from ..model.params import ActuatorParams
from ..model.plant import modal_matrices

__all__ = ["SampledPlant", "ModalActuatorPlant", "LTIPlant", "NonlinearPlant", "ZOHCache",
           "ExtraDynamics", "LargeSignalPlant", "HysteresisPlant", "LARGE_SIGNAL_RTOL",
           "LARGE_SIGNAL_ATOL", "check_user_plant", "sampled_user_plant", "parameter_series"]


def parameter_series(levels, index) -> dict:
    """``{"D", "R", "C", "Cm": array}``: the plant's parameters on each sample interval.

    Parameters
    ----------
    levels : sequence of ActuatorParams
        The distinct plants.
    index : array_like of int
        Which of them holds on each sample interval.

    Returns
    -------
    dict of numpy.ndarray
        One array per changeable field [SI units], shaped like ``index``.

    Examples
    --------
    >>> from polyctl.sim.plants import parameter_series
    >>> p = pc.ActuatorParams.paper()
    >>> parameter_series([p, p.scaled(D=0.5)], [0, 0, 1])["D"]
    array([2.e-10, 2.e-10, 1.e-10])
    """
    index = np.asarray(index, int)
    return {f: np.array([getattr(p, f) for p in levels])[index] for f in ("D", "R", "C", "Cm")}


@runtime_checkable
class SampledPlant(Protocol):
    """What a sampled-data loop needs of its plant (see the module docstring).

    Examples
    --------
    >>> from polyctl.sim.plants import SampledPlant
    >>> isinstance(pc.scenarios.paper(t_end=1.0).sampled_plant(), SampledPlant)
    True
    """

    dt: float

    def start(self) -> np.ndarray:
        """The state at ``t = 0``.

        Returns
        -------
        numpy.ndarray
            The state.
        """

    def output(self, x: np.ndarray, k: int) -> float:
        """The true output at the sample ``t_k``.

        Parameters
        ----------
        x : numpy.ndarray
            The state at ``t_k``.
        k : int
            The sample.

        Returns
        -------
        float
            The output [m].
        """

    def advance(self, x: np.ndarray, V: float, k: int) -> np.ndarray:
        """The state at ``t_{k+1}`` with ``V`` held on ``[t_k, t_{k+1})``.

        Parameters
        ----------
        x : numpy.ndarray
            The state at ``t_k``.
        V : float
            The voltage [V].
        k : int
            The sample.

        Returns
        -------
        numpy.ndarray
            The state at ``t_{k+1}``.
        """


class ExtraDynamics:
    """What a real actuator adds to the small-signal model, as a plant sees it.

    Parameters
    ----------
    mechanics : control.TransferFunction or control.StateSpace, optional
        Continuous-time SISO LTI system in series after the actuator's displacement (a bender
        mode, a creep model; its DC gain as given): its output is the true displacement.
    sensor : control.TransferFunction or control.StateSpace, optional
        Continuous-time SISO LTI system on the measured signal only (a laser or LVDT's
        bandwidth).
    delay_samples : int
        Transport delay of the voltage, in samples of the loop.

    Examples
    --------
    >>> import control as ct
    >>> from polyctl.sim.plants import ExtraDynamics
    >>> ExtraDynamics(sensor=ct.tf([100.0], [1.0, 100.0])).nstates
    1
    """

    def __init__(self, mechanics=None, sensor=None, delay_samples: int = 0):
        self.mechanics = None if mechanics is None else _lti(mechanics, "mechanics")
        self.sensor = None if sensor is None else _lti(sensor, "sensor")
        self.delay_samples = check_int(delay_samples, "delay_samples", 0)

    @property
    def nstates(self) -> int:
        """States the mechanics and the sensor add."""
        return sum(0 if g is None else g.nstates for g in (self.mechanics, self.sensor))

    @property
    def empty(self) -> bool:
        """Whether there is nothing to add."""
        return self.mechanics is None and self.sensor is None and self.delay_samples == 0

    def chain(self, A, B, C):
        """Continuous ``(A, B, c_true, c_measured)`` of the plant ``(A, B, C)`` (input ``V``,
        output the actuator's displacement) followed by the mechanics (whose output is the true
        displacement), with the sensor on the measurement. States: the plant's, the
        mechanics', the sensor's.

        Parameters
        ----------
        A, B, C : array_like
            The plant, ``(n, n)``, ``(n,)`` or ``(n, 1)``, ``(1, n)`` or ``(n,)``.

        Returns
        -------
        tuple of numpy.ndarray
            ``A`` ``(N, N)``, ``B`` ``(N,)`` and the output rows ``c_true``, ``c_measured``
            ``(N,)``.
        """
        A = np.atleast_2d(np.asarray(A, float))
        B = np.reshape(np.asarray(B, float), -1)
        true = np.reshape(np.asarray(C, float), -1)
        if self.mechanics is not None:
            A, B, true = _append(A, B, true, self.mechanics)
        meas = true
        if self.sensor is not None:
            A, B, meas = _append(A, B, true, self.sensor)
            true = np.concatenate([true, np.zeros(self.sensor.nstates)])
        return A, B, true, meas

    def __repr__(self):
        parts = [f"{k}={v}" for k, v in (("mechanics", self.mechanics), ("sensor", self.sensor))
                 if v is not None]
        return f"ExtraDynamics({', '.join(parts + [f'delay_samples={self.delay_samples}'])})"


def _lti(g, name):
    """A continuous-time SISO LTI system as a StateSpace; TypeError or ValueError naming it."""
    if not isinstance(g, (ct.TransferFunction, ct.StateSpace)):
        raise TypeError(f"{name} must be a python-control TransferFunction or StateSpace, got "
                        f"{type(g).__name__}")
    if g.ninputs != 1 or g.noutputs != 1:
        raise ValueError(f"{name} must be SISO, got {g.ninputs} inputs and {g.noutputs} outputs")
    if g.isdtime(strict=True):
        raise ValueError(f"{name} must be continuous-time (it acts between samples), got "
                         f"dt={g.dt!r}")
    S = ct.ss(g)
    mats = [np.asarray(M, float) for M in (S.A, S.B, S.C, S.D)]
    if not all(np.all(np.isfinite(M)) for M in mats):
        raise ValueError(f"{name} must have finite coefficients")
    return S


def _append(A, B, c_in, g):
    """The system ``(A, B)`` with ``g`` driven by its signal ``c_in @ x``: the new ``A``, ``B``
    and ``g``'s output as a row over the new state."""
    n, m = A.shape[0], g.nstates
    Ag, Bg, Cg, Dg = (np.asarray(M, float) for M in (g.A, g.B, g.C, g.D))
    An = np.zeros((n + m, n + m))
    An[:n, :n] = A
    An[n:, :n] = Bg @ c_in[None, :]
    An[n:, n:] = Ag
    return An, np.concatenate([B, np.zeros(m)]), np.concatenate([Dg[0, 0] * c_in, Cg[0]])


class _Delay:
    """A FIFO of ``n`` held voltages: the voltage applied on ``[t_k, t_k+1)`` is the one
    commanded at ``t_{k-n}`` (zero before)."""

    def __init__(self, n: int):
        self.n = n
        self.reset()

    def reset(self):
        self.buf = [0.0] * self.n
        self.i = 0

    def __call__(self, V: float) -> float:
        if not self.n:
            return V
        out = self.buf[self.i]
        self.buf[self.i] = V
        self.i = (self.i + 1) % self.n
        return out


class ZOHCache:
    """Exact ZOH discretisations of the modal plant, one per parameter set (states scaled by the
    nominal capacitance, so they keep their meaning when the parameters change), with the extra
    dynamics in series.

    Parameters
    ----------
    nominal : ActuatorParams
        The scale of the states.
    n_modes : int
        Diffusion modes.
    dt : float
        Sample time [s].
    extra : ExtraDynamics, optional
        Mechanics and sensor (the delay is the plant's, not the discretisation's).

    Examples
    --------
    >>> from polyctl.sim.plants import ZOHCache
    >>> p = pc.ActuatorParams.paper()
    >>> Ad, Bd, cy = ZOHCache(p, 5, 0.01)(p)
    >>> Ad.shape, Bd.shape, cy.shape
    ((6, 6), (6,), (6,))
    """

    def __init__(self, nominal: ActuatorParams, n_modes: int, dt: float,
                 extra: ExtraDynamics | None = None):
        self.nominal = nominal
        self.n = n_modes
        self.dt = dt
        self.extra = extra if extra is not None and not extra.empty else None
        self.cache = {}

    def __call__(self, p: ActuatorParams):
        """``(Ad, Bd, c_true)`` (and ``c_measured`` last with extra dynamics)."""
        key = (p.D, p.R, p.C, p.Cm)
        hit = self.cache.get(key)
        if hit is None:
            m = modal_matrices(p, self.n, remainder=True, charge_scale=self.nominal.C)
            if self.extra is None:
                Ad, Bd = zoh(m.A, m.B, self.dt)
                hit = (Ad, Bd[:, 0], m.Cy[0].copy())
            else:
                A, B, ct_, cm = self.extra.chain(m.A, m.B, m.Cy)
                Ad, Bd = zoh(A, B[:, None], self.dt)
                hit = (Ad, Bd[:, 0], ct_, cm)
            self.cache[key] = hit
        return hit


class _LinearSampledPlant:
    """A sampled plant linear on each sample interval: ``x+ = Ad x + Bd V`` with the voltage
    after the delay, ``y = c_true x``, ``y_s = c_measured x``; subclasses give ``_m(k) ->
    (Ad, Bd, c_true[, c_measured])`` for the interval from sample ``k`` and set ``_delay``."""

    def start(self) -> np.ndarray:
        """The state at ``t = 0``: rest.

        Returns
        -------
        numpy.ndarray
            The state (its layout is the plant's own).
        """
        self._delay.reset()
        return np.zeros(self._m(0)[0].shape[0])

    def output(self, x: np.ndarray, k: int) -> float:
        """The true output at the sample ``t_k``.

        Parameters
        ----------
        x : numpy.ndarray
            The state at ``t_k``.
        k : int
            The sample.

        Returns
        -------
        float
            The output [m] (after the mechanics, where there are any).
        """
        return float(self._m(k)[2] @ x)

    def measured(self, x: np.ndarray, k: int) -> float:
        """What the sensor reads at ``t_k``, before the noise.

        Parameters
        ----------
        x : numpy.ndarray
            The state at ``t_k``.
        k : int
            The sample.

        Returns
        -------
        float
            The reading [m] (the true output without a sensor).
        """
        return float(self._m(k)[-1] @ x)

    def advance(self, x: np.ndarray, V: float, k: int) -> np.ndarray:
        """The state at ``t_{k+1}`` with ``V`` held on ``[t_k, t_{k+1})`` (and applied after the
        delay, where there is one).

        Parameters
        ----------
        x : numpy.ndarray
            The state at ``t_k``.
        V : float
            The voltage commanded at ``t_k`` [V].
        k : int
            The sample.

        Returns
        -------
        numpy.ndarray
            The state at ``t_{k+1}``.
        """
        m = self._m(k)
        return m[0] @ x + m[1] * self._delay(V)



class ModalActuatorPlant(_LinearSampledPlant):
    """The actuator's modal plant sampled exactly, following a scenario's schedule.

    On ``[t_k, t_k+1)`` the plant has the parameters of :meth:`polyctl.Scenario.plant_levels`
    (the rule every engine uses).

    Parameters
    ----------
    scenario : Scenario
        A scenario built from :class:`~polyctl.ActuatorParams`.
    dt : float
        Sample time [s] (dividing ``t_end``).
    extra : ExtraDynamics, optional
        Mechanics, sensor and delay in series.

    Examples
    --------
    >>> from polyctl.sim.plants import ModalActuatorPlant
    >>> G = ModalActuatorPlant(pc.scenarios.paper(t_end=1.0), 0.01)
    >>> x = G.advance(G.start(), 1.0, 0)
    >>> G.output(x, 1) > 0
    True
    """

    def __init__(self, scenario, dt: float, extra: ExtraDynamics | None = None):
        self.dt = dt
        n = int(round(scenario.t_end / dt))
        self._t = np.arange(n + 1) * dt
        self._level, self._levels = scenario.plant_levels(self._t)
        self._zoh = ZOHCache(scenario.params, scenario.plant_modes, dt, extra)
        self._delay = _Delay(0 if extra is None else extra.delay_samples)
        self._mats = [None] * len(self._levels)
        self._index = self._level.tolist()  # Python ints: the per-sample lookup stays cheap
        self._last = len(self._index) - 1

    def _m(self, k: int):
        j = self._index[k if k < self._last else self._last]
        m = self._mats[j]
        if m is None:
            m = self._mats[j] = self._zoh(self._levels[j])
        return m

    def parameters(self) -> dict:
        """The physical parameters on each sample interval.

        Returns
        -------
        dict of numpy.ndarray
            ``D``, ``R``, ``C``, ``Cm`` (:func:`parameter_series`).
        """
        return parameter_series(self._levels, self._level)


def check_user_plant(plant: object, name: str = "plant"):
    """``plant`` if it is a SISO python-control plant a scenario can run: a
    :class:`control.TransferFunction` or :class:`control.StateSpace` (continuous or discrete) or
    a continuous-time :class:`control.NonlinearIOSystem`; TypeError or ValueError naming it.

    Parameters
    ----------
    plant : object
        The plant: input the voltage [V], output the displacement [m] (or any units).
    name : str
        Its name in messages.

    Returns
    -------
    control.InputOutputSystem
        ``plant``.

    Raises
    ------
    TypeError
        Not a python-control system.
    ValueError
        Not SISO, a discrete nonlinear system, or an LTI plant with direct feedthrough (its
        output at a sample would depend on the voltage computed from it).

    Examples
    --------
    >>> import control as ct
    >>> from polyctl.sim.plants import check_user_plant
    >>> check_user_plant(ct.tf([2], [1, 3, 2])).ninputs
    1
    >>> check_user_plant(ct.tf([1, 0], [1, 1]))
    Traceback (most recent call last):
    ...
    ValueError: plant has direct feedthrough (D = 1.0 [output/V]): ...
    """
    if not isinstance(plant, ct.InputOutputSystem):
        raise TypeError(f"{name} must be a python-control system (TransferFunction, StateSpace "
                        f"or NonlinearIOSystem), got {type(plant).__name__}")
    if plant.ninputs != 1 or plant.noutputs != 1:
        raise ValueError(f"{name} must be SISO (input V, output y), got {plant.ninputs} inputs "
                         f"and {plant.noutputs} outputs")
    if isinstance(plant, (ct.TransferFunction, ct.StateSpace)):
        D = float(np.real(ct.ss(plant).D[0, 0]))
        if D != 0.0:
            raise ValueError(f"{name} has direct feedthrough (D = {D!r} [output/V]): its output at "
                             f"a sample would depend on the voltage computed from it. Give a "
                             f"strictly proper plant (a sensor or an actuator lag makes it so)")
    elif plant.isdtime(strict=True):
        raise ValueError(f"{name}: a discrete-time NonlinearIOSystem is not supported as a plant; "
                         f"give a continuous-time one (integrated over each sample) or an LTI "
                         f"system")
    return plant


class LTIPlant(_LinearSampledPlant):
    """Any SISO python-control LTI plant at the sample time ``dt``: continuous ones sampled
    exactly with a zero-order hold of the voltage, discrete ones of that ``dt`` as they are.

    Parameters
    ----------
    plant : control.TransferFunction or control.StateSpace
        Strictly proper SISO plant (:func:`check_user_plant`).
    dt : float
        Sample time [s].
    extra : ExtraDynamics, optional
        Mechanics, sensor and delay in series (with a continuous-time plant).

    Raises
    ------
    ValueError
        A discrete-time plant of another sample time.

    Examples
    --------
    >>> import control as ct
    >>> from polyctl.sim.plants import LTIPlant
    >>> G = LTIPlant(ct.tf([2], [1, 3, 2]), 0.01)
    >>> x = G.start()
    >>> for k in range(2000):
    ...     x = G.advance(x, 1.0, k)
    >>> round(G.output(x, 2000), 6)   # the DC gain, 1
    1.0
    """

    def __init__(self, plant, dt: float, extra: ExtraDynamics | None = None):
        plant = check_user_plant(plant)
        self.dt = dt = check_float(dt, "dt", "s", positive=True)
        sys = ct.ss(plant)
        extra = extra if extra is not None and not extra.empty else None
        self._delay = _Delay(0 if extra is None else extra.delay_samples)
        if extra is not None and (extra.mechanics is not None or extra.sensor is not None):
            if sys.isdtime(strict=True):
                raise ValueError("mechanics and sensor act between samples: give a "
                                 "continuous-time plant with them")
            A, B, c_true, c_meas = extra.chain(np.asarray(sys.A, float),
                                               np.asarray(sys.B, float), np.asarray(sys.C, float))
            Ad, Bd = zoh(A, B[:, None], dt)
            self._mats = (Ad, Bd[:, 0].copy(), c_true, c_meas)
            return
        if sys.isdtime(strict=True):
            if not math.isclose(sys.dt, dt, rel_tol=1e-9) and sys.dt is not True:
                raise ValueError(f"plant is discrete-time with dt={sys.dt!r} s, the loop runs at "
                                 f"dt={dt!r} s: give the plant at the loop's sample time, or a "
                                 f"continuous-time one (sampled exactly)")
            Ad, Bd = np.asarray(sys.A, float), np.asarray(sys.B, float)
        else:
            Ad, Bd = zoh(np.asarray(sys.A, float), np.asarray(sys.B, float), dt)
        c = np.asarray(sys.C, float)[0].copy()
        self._mats = (Ad, Bd[:, 0].copy(), c, c)

    def _m(self, k: int):
        return self._mats


class NonlinearPlant:
    """A continuous-time SISO :class:`control.NonlinearIOSystem` integrated over each sample
    interval with the voltage held (:func:`scipy.integrate.solve_ivp`).

    Its output at ``t_k`` is evaluated with the voltage held on the interval before (the value
    a sensor reads just before the new voltage is applied), so an output that depends on the
    input sees the previous sample's voltage.

    Parameters
    ----------
    plant : control.NonlinearIOSystem
        Continuous-time, SISO; its ``params`` are passed to its update and output functions.
    dt : float
        Sample time [s].
    method : str
        :func:`~scipy.integrate.solve_ivp` method (``"LSODA"`` switches to a stiff solver when
        it needs to).
    rtol, atol : float
        Tolerances of the integration [1, state units].
    x0 : array_like, optional
        Initial state; None is zeros.

    Examples
    --------
    >>> import control as ct
    >>> from polyctl.sim.plants import NonlinearPlant
    >>> cubic = ct.nlsys(lambda t, x, u, p: -x - x**3 + u, lambda t, x, u, p: x,
    ...                  inputs="V", outputs="y", states=1)
    >>> G = NonlinearPlant(cubic, 0.1)
    >>> x = G.start()
    >>> for k in range(100):
    ...     x = G.advance(x, 2.0, k)
    >>> round(G.output(x, 100), 4)    # x + x^3 = 2 at rest: x = 1
    1.0
    """

    def __init__(self, plant, dt: float, method: str = "LSODA", rtol: float = 1e-8,
                 atol: float = 1e-12, x0=None):
        plant = check_user_plant(plant)
        self.plant = plant
        self.dt = check_float(dt, "dt", "s", positive=True)
        self.method = method
        self.rtol = check_float(rtol, "rtol", "1", positive=True)
        self.atol = check_float(atol, "atol", "state units", positive=True)
        n = check_int(plant.nstates, "plant.nstates", 0)
        self._x0 = np.zeros(n) if x0 is None else np.asarray(x0, float).reshape(n)
        self._V = 0.0

    def start(self) -> np.ndarray:
        """The state at ``t = 0``: rest.

        Returns
        -------
        numpy.ndarray
            The state (its layout is the plant's own).
        """
        self._V = 0.0
        return self._x0.copy()

    def output(self, x: np.ndarray, k: int) -> float:
        """The true output at the sample ``t_k``.

        Parameters
        ----------
        x : numpy.ndarray
            The state at ``t_k``.
        k : int
            The sample.

        Returns
        -------
        float
            The output [m] (after the mechanics, where there are any).
        """
        return float(np.ravel(self.plant.output(k * self.dt, x, np.array([self._V])))[0])

    def advance(self, x: np.ndarray, V: float, k: int) -> np.ndarray:
        """The state at ``t_{k+1}`` with ``V`` held on ``[t_k, t_{k+1})`` (and applied after the
        delay, where there is one).

        Parameters
        ----------
        x : numpy.ndarray
            The state at ``t_k``.
        V : float
            The voltage commanded at ``t_k`` [V].
        k : int
            The sample.

        Returns
        -------
        numpy.ndarray
            The state at ``t_{k+1}``.
        """
        self._V = u = float(V)
        if x.size == 0:
            return x
        t0 = k * self.dt
        sol = solve_ivp(lambda t, z: np.ravel(self.plant.dynamics(t, z, np.array([u]))),
                        (t0, t0 + self.dt), x, method=self.method, rtol=self.rtol,
                        atol=self.atol)
        if not sol.success:
            raise FloatingPointError(f"the plant's integration failed on [{t0:.6g}, "
                                     f"{t0 + self.dt:.6g}] s: {sol.message}")
        return sol.y[:, -1]


def sampled_user_plant(plant, dt: float, extra: ExtraDynamics | None = None):
    """:class:`LTIPlant` or :class:`NonlinearPlant` of a user's python-control plant (extra
    dynamics on LTI plants only).

    Parameters
    ----------
    plant : control.InputOutputSystem
        The plant (:func:`check_user_plant`).
    dt : float
        Sample time [s].
    extra : ExtraDynamics, optional
        Mechanics, sensor and delay.

    Returns
    -------
    LTIPlant or NonlinearPlant
        The sampled plant.

    Examples
    --------
    >>> import control as ct
    >>> from polyctl.sim.plants import sampled_user_plant
    >>> type(sampled_user_plant(ct.tf([2], [1, 3, 2]), 0.01)).__name__
    'LTIPlant'
    """
    if isinstance(plant, (ct.TransferFunction, ct.StateSpace)):
        return LTIPlant(plant, dt, extra)
    if extra is not None and not extra.empty:
        raise ValueError("mechanics, sensor and delay run with an LTI plant; put them into "
                         "your NonlinearIOSystem")
    return NonlinearPlant(plant, dt)


#: Relative tolerance of :class:`LargeSignalPlant`'s integration; measured against an
#: integration at 1e-12 and against LSODA at 1e-11 in ``tests/test_large_signal.py``: the
#: displacement within 1e-8 of the stroke (measured 7e-12 and 8e-11).
LARGE_SIGNAL_RTOL = 1e-9

#: Absolute tolerance of :class:`LargeSignalPlant`'s integration, in units of each state's scale
#: (the charge ``C`` times 1 V for the level and the modes; for a state of the mechanics or the
#: sensor, its largest response over frequency to the displacement of that charge). An absolute
#: bound: the displacement's error relative to the stroke stays below 1e-8 for strokes of more
#: than about 30 uV of drive (measured 3.5e-9 of a 0.1 mV stroke, 2.7e-12 of a 0.8 V one).
LARGE_SIGNAL_ATOL = 1e-9


_ls_rhs_py = compiled.python_kernel("_ls_rhs")


def _state_scales(A, B, unit):
    """The largest magnitude of each state of ``x' = A x + B u`` over frequency (0 to 10 times
    its fastest pole), per ``unit`` of a sinusoidal ``u``: the scale its tolerance is taken of."""
    n = A.shape[0]
    if n == 0:
        return np.zeros(0)
    fast = max(float(np.max(np.abs(np.linalg.eigvals(A)))), 1e-12)
    out = np.zeros(n)
    for w in np.concatenate([[0.0], np.logspace(-4, 1, 200) * fast]):
        try:
            z = np.linalg.solve(1j * w * np.eye(n) - A, B)
        except np.linalg.LinAlgError:  # a pole on the axis at this frequency: skip it
            continue
        out = np.maximum(out, np.abs(z))
    # a state that does not move, or one of a pole at 0 (an integrator: its response grows
    # without bound at low frequency) is held to the displacement's own scale instead
    scale = out * unit
    return np.where((scale > 0) & (scale < 1e6 * unit), scale, unit)


class LargeSignalPlant:
    """The large-signal actuator integrated over each sample with the voltage held.

    The full model of :meth:`~polyctl.model.large_signal.LargeSignalActuator.functions`, with
    the mechanics and the sensor of ``extra`` (continuous LTI systems driven by the displacement)
    integrated with it, by the Dormand-Prince 5(4) pair with error control
    (:func:`polyctl.compiled._ls_advance`: relative tolerance :data:`LARGE_SIGNAL_RTOL`, absolute
    :data:`LARGE_SIGNAL_ATOL` of each state's scale), compiled by numba or run as plain Python.

    Parameters
    ----------
    model : LargeSignalActuator
        The actuator.
    dt : float
        Sample time [s].
    n_modes : int, optional
        Diffusion modes; None is the model's.
    delay_samples : int
        Transport delay of the voltage [samples] (added to that of ``extra``).
    rtol : float
        Relative tolerance [1], at least 100 times the machine epsilon.
    extra : ExtraDynamics, optional
        Mechanics, sensor and delay.
    backend : {None, "numba", "numpy"}
        The integration compiled or as plain Python (:func:`polyctl.compiled.resolve_backend`;
        the same source, the same numbers to rounding).

    Raises
    ------
    FloatingPointError
        From :meth:`advance`, when an interval takes more than
        :data:`~polyctl.compiled.LARGE_SIGNAL_MAX_STEPS` steps (a plant far stiffer than an
        actuator and its sensor) or the state leaves the float range: the message names the
        sample.

    Examples
    --------
    >>> from polyctl.sim.plants import LargeSignalPlant
    >>> big = pc.model.LargeSignalActuator.illustrative(pc.ActuatorParams.paper())
    >>> G = LargeSignalPlant(big, 0.1, n_modes=3)
    >>> x = G.start()
    >>> for k in range(5):
    ...     x = G.advance(x, 0.5, k)
    >>> G.output(x, 5) > 0
    True
    """

    def __init__(self, model: LargeSignalActuator, dt: float, n_modes: int | None = None,
                 delay_samples: int = 0, rtol: float = LARGE_SIGNAL_RTOL,
                 extra: ExtraDynamics | None = None, backend: str | None = None):
        if not isinstance(model, LargeSignalActuator):
            raise TypeError(f"model must be a LargeSignalActuator, got {type(model).__name__}")
        self.model = model
        self.dt = check_float(dt, "dt", "s", positive=True)
        self.n_modes = model.n_modes if n_modes is None else check_int(n_modes, "n_modes", 1)
        self.rtol = check_float(rtol, "rtol", "1", positive=True)
        if self.rtol < 100 * np.finfo(float).eps:
            raise ValueError(f"rtol must be at least 100 eps ({100 * np.finfo(float).eps:.3g}) "
                             f"[1], got {rtol!r}: the steps' rounding exceeds a tighter bound")
        self.extra = extra
        self.backend = compiled.resolve_backend(backend)
        n, mu2, knots, c, ci, lc = model.packed(self.n_modes)
        L = compiled.LARGE_SIGNAL_CONSTANTS
        lc[L["rtol"]] = self.rtol
        self._qs = model.state_scale()
        unit = model.params.Cm * self._qs  # the displacement of one state unit at rest [m]
        n_delay = check_int(delay_samples, "delay_samples", 0)
        empty = (np.zeros((0, 0)), np.zeros(0), np.zeros(0), 1.0)  # a unit feedthrough
        mech = sens = empty
        atol = [np.full(n + 1, LARGE_SIGNAL_ATOL)]
        if extra is not None:
            n_delay += extra.delay_samples
            for g, is_sensor in ((extra.mechanics, False), (extra.sensor, True)):
                if g is None:
                    continue
                A, B, C, D = (np.asarray(M, float) for M in (g.A, g.B, g.C, g.D))
                entry = (np.ascontiguousarray(A), np.ascontiguousarray(B[:, 0]),
                         np.ascontiguousarray(C[0]), float(D[0, 0]))
                atol.append(LARGE_SIGNAL_ATOL * _state_scales(A, B[:, 0], unit))
                if is_sensor:
                    sens = entry
                else:
                    mech = entry
        lc[L["Dm"]] = mech[3]
        self._args = (n, mu2, knots, c, ci, lc, mech[0], mech[1], mech[2], sens[0], sens[1],
                      np.concatenate(atol))
        self._out_args = (n, knots, c, ci, lc, mech[2], sens[2], sens[3])
        self._n = n + 1 + mech[0].shape[0] + sens[0].shape[0]
        self._work = np.zeros((9, self._n))
        self._h = np.zeros(1)
        self._delay = _Delay(n_delay)
        self._levels = []

    def start(self) -> np.ndarray:
        """The state at ``t = 0``: rest.

        Returns
        -------
        numpy.ndarray
            The state: the level and the modes (scaled), then the mechanics' and the sensor's.
        """
        self._delay.reset()
        self._levels = []
        self._h[0] = 0.0
        return np.zeros(self._n)

    def _state(self, x, k=None) -> np.ndarray:
        """``x`` as a fresh float array of the plant's state shape; ValueError otherwise (naming
        the sample ``k`` where given)."""
        xa = np.array(x, dtype=float)
        if xa.shape != (self._n,):
            what = "derivative" if k is None else f"sample {k}"
            raise ValueError(f"{what}: the state must have shape ({self._n},) (level, "
                             f"{self.n_modes} modes, mechanics, sensor), got {xa.shape}")
        return xa

    def derivative(self, x: np.ndarray, V: float) -> np.ndarray:
        """``dx/dt`` of the plant's state (the actuator, the mechanics, the sensor) under the
        voltage ``V`` applied: what :meth:`advance` integrates, for an integration of your own.

        Parameters
        ----------
        x : numpy.ndarray
            The state.
        V : float
            The voltage applied [V] (after the delay).

        Returns
        -------
        numpy.ndarray
            The derivative.

        Raises
        ------
        ValueError
            A state of the wrong shape, or a voltage that is not a finite real number.

        Examples
        --------
        >>> from polyctl.sim.plants import LargeSignalPlant
        >>> big = pc.model.LargeSignalActuator.illustrative(pc.ActuatorParams.paper())
        >>> G = LargeSignalPlant(big, 0.01, n_modes=3)
        >>> bool(G.derivative(G.start(), 0.5)[0] > 0)
        True
        """
        xa = self._state(x)
        f = np.empty(self._n)
        _ls_rhs_py(xa, check_float(V, "V", "V"), *self._args[:11], f)
        return f

    def _outputs(self, x):
        return compiled.large_signal_output(np.asarray(x, float), *self._out_args,
                                            backend=self.backend)

    def output(self, x: np.ndarray, k: int) -> float:
        """The displacement at the sample ``t_k``.

        Parameters
        ----------
        x : numpy.ndarray
            The state at ``t_k``.
        k : int
            The sample.

        Returns
        -------
        float
            The displacement [m] (after the mechanics, where there are any).
        """
        return float(self._outputs(x)[1])

    def measured(self, x: np.ndarray, k: int) -> float:
        """What the sensor reads at ``t_k``, before the noise.

        Parameters
        ----------
        x : numpy.ndarray
            The state at ``t_k``.
        k : int
            The sample.

        Returns
        -------
        float
            The reading [m] (the true output without a sensor).
        """
        return float(self._outputs(x)[2])

    def advance(self, x: np.ndarray, V: float, k: int) -> np.ndarray:
        """The state at ``t_{k+1}`` with ``V`` held on ``[t_k, t_{k+1})`` (after the delay).

        Parameters
        ----------
        x : numpy.ndarray
            The state at ``t_k``.
        V : float
            The voltage commanded at ``t_k`` [V].
        k : int
            The sample.

        Returns
        -------
        numpy.ndarray
            The state at ``t_{k+1}``.

        Raises
        ------
        ValueError
            A state of the wrong shape, or a non-finite state or voltage.
        FloatingPointError
            The step budget of the interval ran out, or the state left the float range.
        """
        xn = self._state(x, k)
        if not (np.all(np.isfinite(xn)) and math.isfinite(V)):
            raise ValueError(f"sample {k}: the state and the voltage V [V] must be finite, got "
                             f"V={V!r} and a state with {int(np.sum(~np.isfinite(xn)))} "
                             f"non-finite entries")
        self._levels.append(float(xn[0]) * self._qs)
        u = float(self._delay(V))
        steps = compiled.large_signal_advance(xn, u, self.dt, *self._args, self._work, self._h,
                                              backend=self.backend)
        if steps <= 0 or not np.all(np.isfinite(xn)):
            if steps < 0:
                why = (f"took more than {compiled.LARGE_SIGNAL_MAX_STEPS} steps (a plant this "
                       f"stiff needs a shorter dt)")
            else:
                why = "left the float range (the state or its derivative is not finite)"
            raise FloatingPointError(f"the large-signal plant's integration {why} on sample {k} "
                                     f"(V={u!r} V held)")
        return xn

    def parameters(self) -> dict:
        """The parameters at the level at the start of each sample interval run so far.

        Returns
        -------
        dict of numpy.ndarray
            ``D``, ``R``, ``C``, ``Cm``.
        """
        return self.model.parameters_at(np.array(self._levels))


class HysteresisPlant:
    """A sampled plant whose output passes through a :class:`~polyctl.model.hysteresis.Hysteresis`
    element, then through the bender's mechanics and a sensor: ``y_h = H(u)`` of the plant's
    output ``u``, the true displacement ``y = M(y_h)`` and the reading ``y_s = S(y)``.

    The element's input path between samples is taken straight: ``u`` moves linearly from
    ``u_k`` to ``u_{k+1}``, so ``y_h`` at the samples is the exact Duhem response while ``u`` is
    monotone over each sample (a reversal inside a sample is seen at the next sample), and
    between samples it is the exact response to that ramp, ``u_k + du tau - w(tau)``, ``w(tau) =
    s width + (w_k - s width) exp(-alpha |du| tau)`` (``tau`` in ``[0, 1]``, ``s = sign(du)``).

    The mechanics and the sensor (continuous LTI) are sampled exactly for an input linear over
    each sample (a first-order hold: a ZOH of the chain behind an integrator of the held slope
    ``(y_h,k+1 - y_h,k) / dt``). That is exact for the ramp of ``u``; ``w`` is exponential along
    it, and its deviation from its chord, at most ``|w_k - s width| lambda^2 / 8`` for ``lambda =
    alpha |du|`` (``width lambda^2 / 4`` at worst), is the input error the mechanics see: the
    error of their output is at most that times the L1 norm of their impulse response.
    ``tests/test_hysteresis.py`` measures the hold against this bound (1.6e-5 of the peak on
    a step from rest, the first samples' fast rise) and the whole against an integration of the
    continuous chain (the actuator's own path between samples, not its chord; 1.1e-4 on that
    step, 1.2e-5 to 1.4e-5 in closed loop): the hold is a seventh of the straight path's error
    or less.

    The state is the plant's with the element's offset and last input appended, then the
    states of the mechanics and of the sensor.

    Parameters
    ----------
    plant : object
        A sampled plant of the protocol (without mechanics or a sensor of its own: the element
        acts on its true output; its delay, if any, stays its own).
    hysteresis : Hysteresis
        The element.
    mechanics : control.TransferFunction or control.StateSpace, optional
        Continuous-time SISO LTI system after the element (:class:`ExtraDynamics`): its output
        is the true displacement.
    sensor : control.TransferFunction or control.StateSpace, optional
        Continuous-time SISO LTI system on the measured signal only.

    Raises
    ------
    TypeError, ValueError
        Not a Hysteresis element, or mechanics or a sensor that :class:`ExtraDynamics` refuses.

    Examples
    --------
    >>> import control as ct
    >>> from polyctl.sim.plants import HysteresisPlant, LTIPlant
    >>> G = HysteresisPlant(LTIPlant(ct.tf([1.0], [1.0, 1.0]), 0.01),
    ...                     pc.model.Hysteresis(0.1, 0.5))
    >>> x = G.start()
    >>> for k in range(1000):
    ...     x = G.advance(x, 1.0, k)
    >>> round(G.output(x, 1000), 3)          # 1 - w, w on its way to its saturation 0.1
    0.913

    With a sensor of 0.1 s, the reading of a ramp lags it by 0.1 s:

    >>> G = HysteresisPlant(LTIPlant(ct.tf([1.0], [1.0, 0.0]), 0.01),
    ...                     pc.model.Hysteresis(0.1, 0.5), sensor=ct.tf([1.0], [0.1, 1.0]))
    >>> x = G.start()
    >>> for k in range(1000):
    ...     x = G.advance(x, 1.0, k)
    >>> round(G.output(x, 1000) - G.measured(x, 1000), 6)
    0.1
    """

    def __init__(self, plant, hysteresis: Hysteresis, mechanics=None, sensor=None):
        if not isinstance(hysteresis, Hysteresis):
            raise TypeError(f"hysteresis must be a polyctl.model.Hysteresis, got "
                            f"{type(hysteresis).__name__}")
        inner = getattr(plant, "extra", None)
        if isinstance(inner, ExtraDynamics) and (inner.mechanics is not None or
                                                 inner.sensor is not None):
            raise ValueError("plant: the element acts on the actuator's displacement, before "
                             "the mechanics and the sensor; build the plant without them and "
                             "give them here (HysteresisPlant(plant, H, mechanics=, sensor=))")
        extra = ExtraDynamics(mechanics, sensor)
        self.plant = plant
        self.hysteresis = hysteresis
        self.dt = dt = plant.dt
        self._post = None
        if extra.mechanics is not None or extra.sensor is not None:
            # the chain behind an integrator: its state 0 is y_h, driven by the held slope
            A, B, c_true, c_meas = extra.chain(np.zeros((1, 1)), np.ones(1), np.ones(1))
            Ad, Bd = zoh(A, B[:, None], dt)
            self._post = (Ad, Bd[:, 0] / dt, c_true, c_meas)
        self._m = extra.nstates

    def start(self) -> np.ndarray:
        """The state at ``t = 0``: rest.

        Returns
        -------
        numpy.ndarray
            The plant's state, the offset [m], the last input [m] and the states of the
            mechanics and the sensor.
        """
        x = self.plant.start()
        return np.concatenate([x, [0.0, self.plant.output(x, 0)], np.zeros(self._m)])

    def _chain_state(self, x):
        """The chain's state: ``y_h``, then the mechanics' and the sensor's."""
        m = self._m
        return np.concatenate([[x[-m - 1] - x[-m - 2]], x[len(x) - m:]])

    def output(self, x: np.ndarray, k: int) -> float:
        """The displacement at ``t_k``, after the element and the mechanics.

        Parameters
        ----------
        x : numpy.ndarray
            The state at ``t_k``.
        k : int
            The sample.

        Returns
        -------
        float
            The displacement [m].
        """
        if self._post is None:
            return float(x[-1] - x[-2])
        return float(self._post[2] @ self._chain_state(x))

    def measured(self, x: np.ndarray, k: int) -> float:
        """What the sensor reads at ``t_k``, before the noise.

        Parameters
        ----------
        x : numpy.ndarray
            The state at ``t_k``.
        k : int
            The sample.

        Returns
        -------
        float
            The reading [m] (the true displacement without a sensor).
        """
        if self._post is None:
            return float(x[-1] - x[-2])
        return float(self._post[3] @ self._chain_state(x))

    def advance(self, x: np.ndarray, V: float, k: int) -> np.ndarray:
        """The state at ``t_{k+1}``: the plant's, the element along the move of its output, then
        the mechanics and the sensor along the element's output.

        Parameters
        ----------
        x : numpy.ndarray
            The state at ``t_k``.
        V : float
            The voltage commanded at ``t_k`` [V].
        k : int
            The sample.

        Returns
        -------
        numpy.ndarray
            The state at ``t_{k+1}``.
        """
        m = self._m
        n = len(x) - m
        w0, u0 = float(x[n - 2]), float(x[n - 1])
        xp = self.plant.advance(x[: n - 2], V, k)
        u = self.plant.output(xp, k + 1)
        w = self.hysteresis.step(w0, u - u0)
        if self._post is None:
            return np.concatenate([xp, [w, u]])
        Ad, Bd, _, _ = self._post
        z = Ad @ self._chain_state(x) + Bd * ((u - w) - (u0 - w0))
        return np.concatenate([xp, [w, u], z[1:]])

    def parameters(self) -> dict:
        """The plant's parameters on each interval, where it gives them.

        Returns
        -------
        dict
            As the plant's ``parameters()``, or empty.
        """
        params = getattr(self.plant, "parameters", None)
        return params() if callable(params) else {}

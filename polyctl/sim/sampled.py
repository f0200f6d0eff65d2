"""The sampled engine: the closed loop at the controller's sample time, batched over scenarios.

Everything in the loop but the estimator and the law's gains is linear. Per sample of length ``dt``:

1. the plant (modal form), the output low-pass filter and the two regressor filters form one linear
   block driven by the held voltage and noise; it is discretised *exactly* (zero-order hold through
   a matrix exponential) once per distinct plant parameter set, so a step schedule costs two
   exponentials and a drift one per hold of :attr:`~polyctl.Scenario.plant_schedule`;
2. the estimator and the law take one step of the scalar per-sample source of
   :mod:`polyctl.compiled` (:func:`~polyctl.compiled.advance`: the regressor, the estimator step
   and its post-step pipeline, the outlier gate, the law), the sampled form of the kernels the
   python-control blocks integrate;
3. the reference model is applied to the reference afterwards (it is outside the loop).

The plant of the block is the actuator's modal plant, or a continuous-time LTI plant of the
scenario's own (``Scenario.plant``), with the lab's extra dynamics in series
(``Scenario.mechanics`` after the actuator's displacement, whose output is the
true displacement the metrics judge; ``Scenario.sensor`` on the measured signal,
which the low-pass and the regressor see): all are one continuous linear system, sampled exactly
by the same ZOH. A transport delay of ``n`` whole samples (``Scenario.delay``) is a
shift register of the last ``n`` commanded voltages in the same linear state: the plant is
driven by the oldest, the regressor's voltage filter by the voltage just commanded (the
semantics of the digital engine, :mod:`polyctl.sim.plants`). The loop's first output row is the
sensor's reading before the noise (what the gate and the physical controllers measure); where a
sensor makes it differ from the true displacement, the latter is replayed after the run from the
commanded voltages (the plant chain is driven by nothing else). The kernels of the per-sample
loop are the same for all of these: only ``M`` and ``C`` differ.

This is the form a sampled controller has anyway, and it converges to the continuous loop as ``dt``
shrinks (first order). Many scenarios that share ``t_end``, ``dt`` and the number of modes run as one
batch of arrays, so the per-sample cost is shared.

Both backends run one loop body, ``polyctl.compiled._kernel``: compiled by numba
(``backend="numba"``, one scenario per thread for a batch) or the same source as plain Python
(``backend="numpy"``, the scenarios one after the other; only the plant's product ``M @ s`` is a
NumPy product there), so they differ only in how it runs. Parameter levels are built for many
parameter sets at once (the linear block is affine in ``D``, ``1/(R C)``, ``1/R`` and ``Cm``;
checked against :func:`linear_block` on each new configuration) and discretised by one stacked
exponential per chunk of levels.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import control as ct
import numpy as np
import scipy.signal as ss

from .. import compiled
from .._validate import check_sample_time
from ..discretize import foh_filter, taylor_expm
from ..model.params import ActuatorParams
from ..model.plant import modal_matrices
from ..model.reduction import reduced_coefficients_numeric
from ..regulator import kernels as K
from ..regulator.blocks import PHYSICAL_CONTROLLERS
from ..regulator.estimators import (
    N_AUX,
    N_EST_CONSTANTS,
    SampledEstimator,
    estimator_key,
    excitation_every,
)
from ..regulator.oracle import ORACLE_METHOD
from ..regulator.settings import STRSettings
from .loops import check_controller
from .plants import ExtraDynamics
from .scenario import Scenario, check_scenario, parameter_series

__all__ = ["simulate_batch", "linear_block", "batch_key", "check_plant", "level_series"]



#: Plant parameters an engine reports per sample.

#: Parameter levels discretised per stacked exponential (bounds the memory of a long drift).
_CHUNK = 512


def batch_key(scenario: Scenario) -> tuple:
    """``(t_end, dt, n_modes, low-pass)``: scenarios with equal keys can run as one batch (the last
    entry says whether the output low-pass filter adds a state). A scenario with a plant of its
    own has ``("plant", its order)`` in place of ``n_modes``, and one with mechanics, a sensor or
    a delay has their orders and the delay [s] appended: the entries that set the size of the
    linear state.

    Parameters
    ----------
    scenario : Scenario
        The scenario.

    Returns
    -------
    tuple
        ``(t_end [s], dt [s], plant_modes, has a low-pass filter)`` and, with extra dynamics,
        ``(states of the mechanics, of the sensor, delay [s])``.

    Examples
    --------
    >>> from polyctl.sim.sampled import batch_key
    >>> batch_key(pc.scenarios.paper(t_end=2.0, change_at=1.0))
    (2.0, 0.01, 11, True)
    >>> batch_key(pc.scenarios.paper(t_end=2.0).replace(delay=0.03))
    (2.0, 0.01, 11, True, 0, 0, 0.03)
    """
    lp = bool(np.isfinite(scenario.str_settings.lowpass_cutoff))
    plant = (scenario.plant_modes if scenario.plant is None
             else ("plant", ct.ss(scenario.plant).nstates))
    key = (scenario.t_end, scenario.dt, plant, lp)
    if not scenario.has_extra_dynamics:
        return key
    extra = ExtraDynamics(scenario.mechanics, scenario.sensor)
    return key + tuple(0 if g is None else g.nstates for g in (extra.mechanics, extra.sensor)) \
        + (scenario.delay,)


# -- the linear block ------------------------------------------------------------------------------

def linear_block(p: ActuatorParams, nominal: ActuatorParams, n_modes: int,
                 settings: STRSettings, extra: ExtraDynamics | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Continuous ``(A, B)`` of [plant, low-pass, wy, wv] with inputs ``[V, noise]``.

    Also returns the output rows: ``cy`` (plant ``y`` [m]) and ``cf`` (filtered output ``y_f`` [m]),
    and ``df``, the direct gain of the noise on ``y_f``. Plant states are charges scaled by the
    *nominal* capacitance, so they keep their meaning when the parameters change.

    With ``extra`` (:class:`~polyctl.sim.plants.ExtraDynamics`) the plant is followed by the
    mechanics (``cy`` is then the true displacement, after them) and the sensor, whose reading
    is what the low-pass filter and the regressor see; with a delay, ``B`` has a third column,
    the plant's own voltage (the delayed one, a state of the sampled loop), and ``V`` drives the
    regressor's voltage filter only.

    Parameters
    ----------
    p : ActuatorParams
        The plant's parameters.
    nominal : ActuatorParams
        Nominal parameters (the scale of the plant's states).
    n_modes : int
        Diffusion modes of the modal plant.
    settings : STRSettings
        The regulator's settings (filters and ``y_scale``).
    extra : ExtraDynamics, optional
        Mechanics, sensor and delay of the lab (None: none).

    Returns
    -------
    A : ndarray, shape (n, n)
        State matrix [1/s].
    B : ndarray, shape (n, 2) or (n, 3)
        Input matrix of ``[V, noise]`` (``[V, noise, V_plant]`` with a delay).
    cy, cf : ndarray, shape (n,)
        Output rows of ``y`` and ``y_f`` [m].
    df : float
        Direct gain of the noise on ``y_f`` [1].

    Examples
    --------
    >>> from polyctl.sim.sampled import linear_block
    >>> sc = pc.scenarios.paper()
    >>> A, B, cy, cf, df = linear_block(sc.params, sc.params, 10, sc.str_settings)
    >>> A.shape, B.shape, df
    ((16, 16), (16, 2), 0.0)
    """
    A, B, cy, _, cf, df = _block(_modal_chain(p, nominal, n_modes, extra), settings,
                                 _delayed(extra))
    return A, B, cy, cf, df


def _delayed(extra) -> bool:
    return extra is not None and extra.delay_samples > 0


def _modal_chain(p, nominal, n_modes, extra):
    """``(A, B, c_true, c_measured)`` of the modal plant with the extra dynamics in series."""
    m = modal_matrices(p, n_modes, remainder=True, charge_scale=nominal.C)
    if extra is None or (extra.mechanics is None and extra.sensor is None):
        return m.A, m.B[:, 0], m.Cy[0], m.Cy[0]
    return extra.chain(m.A, m.B, m.Cy)


def _user_chain(plant, extra):
    """``(A, B, c_true, c_measured)`` of a continuous-time LTI plant with the extra dynamics."""
    S = ct.ss(plant)
    A, B, C = (np.asarray(X, float) for X in (S.A, S.B, S.C))
    if extra is None or (extra.mechanics is None and extra.sensor is None):
        return A, B[:, 0], C[0], C[0]
    return extra.chain(A, B, C)


def _block(chain, settings, delayed: bool):
    """``(A, B, c_true, c_measured, cf, df)`` of [plant chain, low-pass, wy, wv]: the low-pass
    and the regressor's output filter driven by the measured signal, the voltage filter by the
    commanded voltage (input 0), the plant by input 0 or, ``delayed``, by input 2."""
    Ap, Bp, c_true, c_meas = chain
    npl = Ap.shape[0]
    ys = settings.y_scale
    l1, l2 = settings.filter_coefficients
    lp = np.isfinite(settings.lowpass_cutoff)
    nl = npl + (1 if lp else 0) + 4
    A = np.zeros((nl, nl))
    B = np.zeros((nl, 3 if delayed else 2))
    A[:npl, :npl] = Ap
    B[:npl, 2 if delayed else 0] = Bp
    cy = np.zeros(nl)
    cy[:npl] = c_true
    cm = np.zeros(nl)
    cm[:npl] = c_meas
    if lp:
        wc = settings.lowpass_cutoff
        i = npl
        A[i, :npl] = wc * c_meas / ys
        A[i, i] = -wc
        B[i, 1] = wc / ys
        cf = np.zeros(nl)
        cf[i] = ys
        df = 0.0
    else:
        cf = cm.copy()
        df = 1.0  # y_f = y + noise, noise enters directly
    j = nl - 4
    # wy: filter of y_f / ys; wv: filter of V
    A[j, j + 1] = 1.0
    A[j + 1, :] += -l2 * np.eye(nl)[j] - l1 * np.eye(nl)[j + 1] + cf / ys
    B[j + 1, 1] += df / ys
    A[j + 2, j + 3] = 1.0
    A[j + 3, j + 2] = -l2
    A[j + 3, j + 3] = -l1
    B[j + 3, 0] = 1.0
    return A, B, cy, cm, cf, df


def _block_rows(p, nominal, n_modes, settings, extra=None, plant=None) -> np.ndarray:
    """``[A | B]`` (nl x nl+ni) and the output rows ``[[c_measured, 0..], [cf/ys, 0, df/ys, ..],
    [c_true, 0..]]``, stacked: ``(nl + 3, nl + ni)``, ``ni`` the inputs (2, or 3 with a delay).
    ``plant``: a user's continuous-time LTI plant in place of the modal one at ``p``."""
    chain = (_modal_chain(p, nominal, n_modes, extra) if plant is None
             else _user_chain(plant, extra))
    A, B, cy, cm, cf, df = _block(chain, settings, _delayed(extra))
    nl, ni = A.shape[0], B.shape[1]
    ys = settings.y_scale
    out = np.zeros((nl + 3, nl + ni))
    out[:nl, :nl] = A
    out[:nl, nl:] = B
    out[nl, :nl] = cm
    out[nl + 1, :nl] = cf / ys
    out[nl + 1, nl + 1] = df / ys
    out[nl + 2, :nl] = cy
    return out


def _features(params, nominal) -> np.ndarray:
    """``[1, D, 1/(R C), 1/R, Cm]`` relative to the nominal values, one row per parameter set."""
    f = np.empty((len(params), 5))
    for i, p in enumerate(params):
        f[i] = (1.0, p.D / nominal.D, (nominal.R * nominal.C) / (p.R * p.C), nominal.R / p.R,
                p.Cm / nominal.Cm)
    return f


class _Family:
    """The linear block of one (nominal, settings, n_modes) for many parameter sets at once.

    The modal plant, the low-pass and the filters are affine in ``D``, ``1/(R C)``, ``1/R`` and
    ``Cm`` (poles and coupling scale with ``D``, the charge relaxation with ``1/(R C)``, the input
    with ``1/R``, every output row with ``Cm``). The coefficients are read off :func:`linear_block`
    at five parameter sets and the result checked at a sixth; if the check fails (a plant whose
    structure differs), every level is built with :func:`linear_block` directly.
    """

    def __init__(self, nominal, n_modes, settings, extra=None):
        self.nominal, self.n, self.st, self.extra = nominal, n_modes, settings, extra
        fit = [nominal, nominal.scaled(D=2.0), nominal.scaled(R=2.0), nominal.scaled(C=2.0),
               nominal.scaled(Cm=2.0)]
        rows = np.array([_block_rows(p, nominal, n_modes, settings, extra) for p in fit])
        self.shape = rows.shape[1:]
        F = _features(fit, nominal)
        self.coef = np.linalg.solve(F, rows.reshape(len(fit), -1))
        probe = nominal.scaled(D=0.63, R=1.37, C=0.71, Cm=1.29)
        direct = _block_rows(probe, nominal, n_modes, settings, extra)
        # 1e-11 of the largest entry: the fit is exact up to rounding of O(10) entries of size
        # max|A| (a few eps times max|A|); a structural mismatch is O(1) relative.
        self.affine = bool(np.max(np.abs(self.rows([probe])[0] - direct))
                           <= 1e-11 * np.max(np.abs(direct)))

    def rows(self, params) -> np.ndarray:
        if not getattr(self, "affine", True):
            return np.array([_block_rows(p, self.nominal, self.n, self.st, self.extra)
                             for p in params])
        return (_features(params, self.nominal) @ self.coef).reshape((len(params),) + self.shape)


_FAMILIES: dict = {}


#: Up to this many parameter levels of one family are built block by block; more go through the
#: affine fit of :class:`_Family` (six blocks once, then one product per level).
_DIRECT_LEVELS = 5


def _lti_key(g) -> tuple | None:
    """A content key of a python-control LTI system (its state-space matrices), None for None."""
    if g is None:
        return None
    S = ct.ss(g)
    return tuple(np.asarray(X, float).tobytes() + bytes(str(np.shape(X)), "ascii")
                 for X in (S.A, S.B, S.C, S.D))


def _extra(sc: Scenario, dt: float) -> ExtraDynamics | None:
    """The scenario's mechanics, sensor and delay (in samples of ``dt``), None without any."""
    if not sc.has_extra_dynamics:
        return None
    return ExtraDynamics(sc.mechanics, sc.sensor, sc.delay_samples(dt))


def _family_key(sc: Scenario, st, n_modes: int, dt: float | None = None) -> tuple:
    # the settings linear_block reads: y_scale, lowpass_cutoff, filter_pole; the plant of its own
    # and the extra dynamics by their contents (a key outlives the objects it was made from)
    key = (sc.params, n_modes, st.y_scale, float(st.lowpass_cutoff), st.filter_pole)
    if sc.plant is None and not sc.has_extra_dynamics:
        return key
    return key + (_lti_key(sc.plant), _lti_key(sc.mechanics), _lti_key(sc.sensor),
                  sc.delay_samples(sc.dt if dt is None else dt))


def _family(key: tuple, nominal, st, n_modes: int, extra=None) -> _Family:
    fam = _FAMILIES.get(key)
    if fam is None:
        if len(_FAMILIES) > 64:
            _FAMILIES.clear()
        fam = _FAMILIES[key] = _Family(nominal, n_modes, st, extra)
    return fam


def _sampled(rows: np.ndarray, dt: float, n_plant: int, delay: int):
    """Exact ZOH of stacked continuous blocks (:func:`_block_rows`, ``(L, nc + 3, nc + ni)``):
    ``M = [Ad | Bd]`` ``(L, nl, nl + 2)``, the output rows ``C`` ``(L, 2, nl + 2)`` and the true
    output's row ``T`` ``(L, nl + 2)`` of the loop's state ``[x, V, noise]``.

    Without a delay ``x`` is the continuous block's state and ``nl = nc``. A delay of ``n``
    samples adds a shift register of the last ``n`` commanded voltages after the ``n_plant``
    states of the plant chain (the regressor's filters stay the last four states): the plant is
    driven by its oldest entry, the voltage filter by the voltage commanded at the sample."""
    L, rn, cn = rows.shape
    nc = rn - 3
    aug = np.zeros((L, cn, cn))
    aug[:, :nc] = rows[:, :nc] * dt
    E = taylor_expm(aug)
    if not delay:
        return E[:, :nc], rows[:, nc:nc + 2], rows[:, nc + 2]
    nl = nc + delay
    pos = np.r_[0:n_plant, n_plant + delay:nl]  # the continuous states in the loop's state
    M = np.zeros((L, nl, nl + 2))
    M[:, pos[:, None], pos[None, :]] = E[:, :nc, :nc]
    M[:, pos, nl] = E[:, :nc, nc]            # the commanded voltage: the voltage filter
    M[:, pos, nl + 1] = E[:, :nc, nc + 1]    # the noise
    M[:, pos, n_plant + delay - 1] = E[:, :nc, nc + 2]  # the plant's voltage, n samples old
    M[:, n_plant, nl] = 1.0
    for i in range(1, delay):
        M[:, n_plant + i, n_plant + i - 1] = 1.0
    C = np.zeros((L, 3, nl + 2))
    C[:, :, pos] = rows[:, nc:, :nc]
    C[:, :, nl:] = rows[:, nc:, nc:nc + 2]
    return M, C[:, :2], C[:, 2]


# -- parameter levels -------------------------------------------------------------------------------

def _param_levels(sc: Scenario, t: np.ndarray):
    """Sample indices where the plant parameters change, and the parameters from each index on.

    The parameters on ``[t[k], t[k+1])`` are those of :meth:`Scenario.plant_levels` (the one
    sampling rule of every engine and the oracle).
    """
    idx, lev = sc.plant_levels(t)
    ks = [0, *(np.nonzero(np.diff(idx))[0] + 1).tolist()]
    out_k, out_p = [], []
    for k in ks:
        p = lev[idx[k]]
        if not out_p or p != out_p[-1]:
            out_k.append(k)
            out_p.append(p)
    return out_k, out_p


class _Discretisation:
    """Exact ZOH of the linear block at every level of every scenario, built in chunks on demand.

    ``at(k)`` returns ``[(b, M, C), ...]`` for the scenarios whose plant changes at sample ``k``:
    ``M = [Ad | Bd]`` (next state from ``[x, V, noise]``) and the output rows ``C`` (the plant's
    output as the sensor reads it, before the noise, and the filtered ``y_f / y_scale``). Levels
    are shared between scenarios with the same parameters and dropped after their last use.

    A scenario's plant is the actuator's modal plant at each level of its schedule, or its own
    continuous-time LTI plant (one level), with its mechanics, sensor and delay in series
    (:func:`_block_rows`, :func:`_sampled`). Where a sensor makes the reading differ from the
    true displacement, :meth:`true_output` gives the latter from the voltages of the run.
    """

    def __init__(self, scs, sts, levels, n_modes: int | None, dt: float):
        self.dt = dt
        self.events = {}
        self.params = {}
        self.uses = {}
        self.n_modes = n_modes
        self.history = {}  # scenario -> [(k, key)] for those that need true_output
        self.true = {}
        for b, (sc, st, (idx, lev)) in enumerate(zip(scs, sts, levels)):
            fam = _family_key(sc, st, n_modes, dt)
            extra = _extra(sc, dt)
            if sc.sensor is not None:
                self.history[b] = []
            for k, p in zip(idx, lev):
                key = (fam,) if p is None else (fam, p.D, p.R, p.C, p.Cm)
                self.params[key] = (fam, sc.params, st, p, extra, sc.plant)
                self.uses[key] = self.uses.get(key, 0) + 1
                self.events.setdefault(k, []).append((b, key))
                if b in self.history:
                    self.history[b].append((k, key))
        self.order = sorted(self.events)
        self.index = {k: i for i, k in enumerate(self.order)}
        self.pos = 0
        self.ready = {}
        self.wanted = {key for h in self.history.values() for _, key in h}
        # levels per chunk: _CHUNK, fewer where a long delay makes each loop matrix large
        self.chunk = _levels_within(_WINDOW_BYTES, _state_size(scs, sts, n_modes, dt), _CHUNK)

    def _fill(self):
        todo, i = [], self.pos
        seen = set()
        while i < len(self.order) and len(todo) < self.chunk:
            for _, key in self.events[self.order[i]]:
                if key not in self.ready and key not in seen:
                    seen.add(key)
                    todo.append(key)
            i += 1
        by_family = {}
        for key in todo:
            fam, nominal, st, p, extra, plant = self.params[key]
            entry = by_family.setdefault(fam, (nominal, st, extra, plant, [], []))
            entry[4].append(key)
            entry[5].append(p)
        for fam, (nominal, st, extra, plant, keys, ps) in by_family.items():
            if plant is not None:  # a plant of its own: one level
                rows = np.array([_block_rows(None, None, None, st, extra, plant)])
            else:
                if fam in _FAMILIES or len(ps) > _DIRECT_LEVELS:
                    rows = _family(fam, nominal, st, self.n_modes, extra).rows(ps)
                else:  # a few levels: building each block directly is cheaper than the affine fit
                    rows = np.array([_block_rows(q, nominal, self.n_modes, st, extra)
                                     for q in ps])
            # the plant chain's states: all but the low-pass and the regressor's four filters
            n_plant = rows.shape[1] - 3 - 4 - (1 if np.isfinite(st.lowpass_cutoff) else 0)
            delay = 0 if extra is None else extra.delay_samples
            M, C, T = _sampled(rows, self.dt, n_plant, delay)
            m, nl = n_plant + delay, M.shape[1]
            for q, key in enumerate(keys):
                self.ready[key] = (np.ascontiguousarray(M[q]), np.ascontiguousarray(C[q]))
                if key in self.wanted:  # the plant chain and the delay alone: x+ = A x + b V
                    self.true[key] = (M[q, :m, :m].copy(), M[q, :m, nl].copy(), T[q, :m].copy())

    def at(self, k: int):
        out = []
        for b, key in self.events[k]:
            if key not in self.ready:
                self._fill()
            M, C = self.ready[key]
            out.append((b, M, C))
            self.uses[key] -= 1
            if not self.uses[key]:
                del self.ready[key]
        self.pos = self.index[k] + 1
        return out

    def true_output(self, V: np.ndarray) -> dict:
        """``{b: y}``: the true displacement [m] at each sample of the scenarios with a sensor,
        from the voltages ``V`` ``(N, B)`` the loop commanded (the plant chain and the delay are
        driven by nothing else: the same exact recursion as the loop's, run again on them,
        :func:`_replay`)."""
        out = {}
        N = V.shape[0]
        for b, hist in self.history.items():
            starts = [k for k, _ in hist] + [N]
            x = np.zeros(self.true[hist[0][1]][0].shape[0])
            y = np.empty(N)
            for (k0, key), k1 in zip(hist, starts[1:]):
                x = _replay(*self.true[key], x, V[k0:k1, b], y[k0:k1])
            out[b] = y
        return out


#: Samples per block of :func:`_replay`.
_REPLAY_BLOCK = 64


def _replay(A, bv, c, x, V, y):
    """``y[k] = c x_k``, ``x_{k+1} = A x_k + bv V[k]`` from ``x_0 = x`` over ``V``; returns the
    state after the last sample. Blocks of :data:`_REPLAY_BLOCK` samples go through the block's
    matrices (``c A^i``, the Toeplitz matrix of the impulse response, ``A^q`` and the
    controllability rows), the same linear map with the sums in another order (rounding); the
    rest sample by sample."""
    N, q = V.shape[0], _REPLAY_BLOCK
    k = 0
    if N >= 2 * q:
        m = A.shape[0]
        O = np.empty((q, m))   # c A^i
        G = np.empty((q, m))   # (A^i b) as rows
        row, g = c.copy(), bv.copy()
        for i in range(q):
            O[i], G[i] = row, g
            row, g = row @ A, A @ g
        h = O @ bv              # c A^i b
        idx = np.arange(q)
        lag = idx[:, None] - idx[None, :] - 1
        T = np.where(lag >= 0, h[np.clip(lag, 0, q - 1)], 0.0)
        Aq = np.linalg.matrix_power(A, q)
        Cq = G[::-1].T          # [A^{q-1} b, ..., b]
        nb = N // q
        for j in range(nb):
            v = V[j * q:(j + 1) * q]
            y[j * q:(j + 1) * q] = O @ x + T @ v
            x = Aq @ x + Cq @ v
        k = nb * q
    for i in range(k, N):
        y[i] = c @ x
        x = A @ x + bv * V[i]
    return x


# -- the loop ---------------------------------------------------------------------------------------

def simulate_batch(scenarios: Iterable[Scenario], controller: str = "str", dt: float | None = None,
                   progress: Callable | None = None, backend: str | None = None) -> list[dict]:
    """Simulate scenarios that share ``t_end``, ``dt`` and mode count as one batch.

    Parameters
    ----------
    scenarios : iterable of Scenario
        They must share ``t_end``, ``dt`` and ``plant_modes`` (:func:`batch_key`);
        :func:`polyctl.sweep` groups arbitrary scenarios.
    controller : {"str", "fixed", "oracle"}
    dt : float, optional
        Sample time [s]; default the scenarios' ``dt``.
    progress : callable, optional
        Wraps the iterator over samples (e.g. ``tqdm.tqdm``).
    backend : {None, "numba", "numpy"}
        The per-sample loop: compiled (:mod:`polyctl.compiled`) or the NumPy reference. None
        is numba when it is importable.

    Returns
    -------
    list of dict
        One dict of arrays per scenario, in input order (the fields of
        :class:`~polyctl.sim.results.SimulationResult` without the metrics).

    Raises
    ------
    TypeError
        An entry that is not a Scenario.
    ValueError
        An unknown controller, scenarios that do not share :func:`batch_key`, or a ``dt`` that
        does not divide ``t_end``.

    Examples
    --------
    >>> from polyctl.sim.sampled import simulate_batch
    >>> scs = [pc.scenarios.paper(t_end=2.0, change_at=c) for c in (0.5, 1.0)]
    >>> runs = simulate_batch(scs, "str", backend="numpy")
    >>> len(runs), runs[0]["y"].shape, runs[0]["theta"].shape
    (2, (201,), (4, 201))
    """
    scs = list(scenarios)
    if not scs:
        return []
    for i, sc in enumerate(scs):
        check_scenario(sc, f"scenarios[{i}]")
    check_controller(controller)
    for sc in scs[1:]:
        if batch_key(sc) != batch_key(scs[0]):
            raise ValueError("scenarios in one batch must share t_end, dt, n_modes and whether "
                             "they have an output low-pass filter; use polyctl.sweep to group "
                             "them")
    if dt is not None:
        check_sample_time(dt, scs[0].t_end)
    sts = [sc.str_settings for sc in scs]  # built on demand by Scenario: once here
    # the estimator kernel takes one `normalize` flag and one method: split a mixed batch
    flags = [(st.normalize, estimator_key(st)) for st in sts]
    if len(set(flags)) > 1:
        out = [None] * len(scs)
        for flag in set(flags):
            sel = [i for i, f in enumerate(flags) if f == flag]
            for i, d in zip(sel, simulate_batch([scs[i] for i in sel], controller, dt,
                                                progress, backend)):
                out[i] = d
        return out
    dt = scs[0].dt if dt is None else float(dt)
    check_plant(scs, dt, controller)
    return _run(scs, sts, controller, dt, progress, compiled.resolve_backend(backend))


def check_plant(scenarios, dt: float, controller: str | None = None) -> None:
    """ValueError, before any work, for a scenario whose plant the batched loop cannot run
    exactly with ``controller``: a plant of its own that is not a continuous-time LTI system, a
    delay that is not a whole number of samples of ``dt``, or a controller that needs the true
    actuator (the oracle and the physical family) on a plant of its own.

    Parameters
    ----------
    scenarios : sequence of Scenario
        The scenarios.
    dt : float
        Sample time [s].
    controller : str, optional
        The named controller; None checks the plants alone.

    Raises
    ------
    ValueError
        Naming the scenario and what to run instead.

    Examples
    --------
    >>> import control as ct
    >>> from polyctl.sim.sampled import check_plant
    >>> check_plant([pc.scenarios.paper(t_end=2.0)], 0.01, "str")  # passes
    >>> sc = pc.Scenario(plant=ct.tf([2.0], [1.0, 3.0]), t_end=2.0)
    >>> check_plant([sc], 0.01, "oracle")
    Traceback (most recent call last):
    ...
    ValueError: controller 'oracle' needs the true actuator's parameters ...
    """
    for sc in scenarios:
        name = sc.name or "scenario"
        sc.delay_samples(dt)  # a ValueError unless whole samples
        if sc.plant is None:
            continue
        if not isinstance(sc.plant, (ct.TransferFunction, ct.StateSpace)) or \
                sc.plant.isdtime(strict=True):
            raise ValueError(f"scenario {name!r}: the sampled engine samples continuous-time "
                             f"LTI plants exactly (with the controller's filters); this plant is "
                             f"{type(sc.plant).__name__} with dt={sc.plant.dt!r}. Run "
                             f"engine='digital' (any plant)")
        if controller == "oracle" or controller in PHYSICAL_CONTROLLERS:
            raise ValueError(f"controller {controller!r} needs the true actuator's parameters "
                             f"(Scenario(params=...)); scenario {name!r} has a plant of its own. "
                             f"Run 'str' or 'fixed' on it, or your own controller object on "
                             f"engine='digital'")


def _run(scs, sts, mode, dt, progress, backend):
    t_end = scs[0].t_end
    n_modes = None if scs[0].plant is not None else scs[0].plant_modes
    nsteps = int(round(t_end / dt))
    t = np.arange(nsteps + 1) * dt
    B = len(scs)
    single = B == 1

    levels = [_param_levels(sc, t) for sc in scs]
    disc = _Discretisation(scs, sts, levels, n_modes, dt)
    first = disc.at(0)
    nl = first[0][1].shape[0]
    if single:
        M, C = first[0][1], first[0][2]
    else:
        M = np.empty((B, nl, nl + 2))
        C = np.empty((B, 2, nl + 2))
        for b, Mb, Cb in first:
            M[b], C[b] = Mb, Cb
    switches = [k for k in disc.order if k > 0]

    # -- inputs, time-major ---------------------------------------------------------------------
    ys = np.array([st.y_scale for st in sts])
    r = np.empty((nsteps + 1, B))
    noise = np.empty((nsteps + 1, B))
    for b, sc in enumerate(scs):
        r[:, b], noise[:, b] = sc.input_samples(t)
    rn = r / ys

    # -- regulator constants ------------------------------------------------------------------------
    def per(values):
        a = np.array(values, dtype=float)
        return a[0] if single else a

    am = tuple(per([st.model_coefficients[0][i] for st in sts]) for i in range(2))
    bm = tuple(per([st.model_coefficients[1][i] for st in sts]) for i in range(2))
    lo = per([st.scaled(st.lower) for st in sts])
    up = per([st.scaled(st.upper) for st in sts])
    beta = per([st.beta_at(dt) for st in sts])  # [1/s]; from forgetting_factor when given
    pmax = per([st.p_max for st in sts])
    norm = sts[0].normalize
    dz = (None if all(st.dead_zone == 0 for st in sts) else
          per([st.dead_zone / st.y_scale for st in sts]))
    l1 = per([st.filter_coefficients[0] for st in sts])
    l2 = per([st.filter_coefficients[1] for st in sts])
    vlim = (None if all(st.v_limit is None for st in sts) else
            per([st.v_limit if st.v_limit is not None else np.inf for st in sts]))
    clamped = [st.v_limit is not None and st.anti_windup == "clamp" for st in sts]
    vclamp = (None if not any(clamped) else
              per([st.v_limit if c else np.inf for st, c in zip(sts, clamped)]))
    floors = per([st.law_floors for st in sts])  # signed floors of b1_hat, b2_hat (scaled)
    b1_min, b2_min = (floors[0], floors[1]) if single else (floors[:, 0], floors[:, 1])
    th = per([st.scaled(st.theta0) for st in sts])
    P = per([st.p0 * np.eye(4) for st in sts])
    adaptive = mode == "str"
    # the estimator's step, with its excitation monitor always on (recorded)
    est = SampledEstimator(sts, dt, single=single, monitor=True) if adaptive else None
    # the outlier gate: one constants row per scenario (kernels.gate_constants)
    gcs = np.array([K.gate_constants(st.outlier_gate, st.outlier_window, st.outlier_hold, dt,
                                     st.y_scale) for st in sts])
    # judging from the first sample: the prior scale, or the scenario's noise where larger
    prior = [K.gate_prior(sc.noise_std, st.y_scale) for sc, st in zip(scs, sts)]
    g_state = tuple(K.gate_initial(prior[0] if single else prior).T)
    x_every = excitation_every(dt)
    oracle_at = {}
    if mode == "oracle":
        for b, (st, (idx, lev)) in enumerate(zip(sts, levels)):
            for k, p in zip(idx, lev):
                oracle_at.setdefault(k, []).append(
                    (b, st.scaled(reduced_coefficients_numeric(p, ORACLE_METHOD))))
        th = th.copy()
        for b, v in oracle_at.pop(0, ()):
            if single:
                th = v
            else:
                th[b] = v
        switches = sorted(set(switches) | set(oracle_at))
    if single:  # 1-D inputs: the kernels then see NumPy scalars
        noise, rn = noise[:, 0], rn[:, 0]

    # -- state ----------------------------------------------------------------------------------
    # s = [x, V, noise]: the next state is M @ s, the outputs [y, y_f/ys] are C @ s
    shape = () if single else (B,)
    s = np.zeros(shape + (nl + 2,))
    s[..., nl + 1] = noise[0]
    xc = 0.0 if single else np.zeros(B)
    N = nsteps + 1

    rec_o, rec_V, rec_Vc, rec_th, rec_e, rec_Pd, rec_rej, rec_x = _loop(
        B, N, nsteps, nl, adaptive, s, xc, th, P, M, C, disc, oracle_at, switches, rn, noise,
        dt, am, bm, lo, up, beta, pmax, norm, dz, l1, l2, vlim, vclamp, b1_min, b2_min,
        progress, est, (gcs, x_every, np.stack(g_state, axis=-1)), backend)
    # -- per scenario ---------------------------------------------------------------------------
    filters = {}
    out = []
    true = disc.true_output(rec_V)  # the true displacement where a sensor reads another
    for b, st in enumerate(sts):
        key = (st.model_coefficients, dt)
        if key not in filters:
            filters[key] = foh_filter(st.reference_model, dt)
        ym = ss.lfilter(*filters[key], r[:, b])
        tr = rec_Pd[:, b].sum(axis=1) if adaptive else np.full(N, 4 * st.p0)
        plant_params = level_series(scs[b], levels[b], N)
        y = true[b] if b in true else np.ascontiguousarray(rec_o[:, b, 0])
        out.append(dict(time=t, r=np.ascontiguousarray(r[:, b]), plant_params=plant_params,
                        y=y, y_model=ym,
                        V=np.ascontiguousarray(rec_V[:, b]),
                        V_cmd=np.ascontiguousarray(rec_Vc[:, b]),
                        y_measured=rec_o[:, b, 1] * st.y_scale,
                        theta=np.ascontiguousarray(rec_th[:, b].T) * st.scale_vector[:, None],
                        e=rec_e[:, b] * st.y_scale, P_trace=tr,
                        rejected=np.ascontiguousarray(rec_rej[:, b]),
                        excitation=np.ascontiguousarray(rec_x[:, b]) if adaptive else None))
    return out


def level_series(sc: Scenario, levels: tuple, N: int) -> dict:
    """The actuator's parameters on each of ``N`` samples from ``levels`` (``_param_levels``),
    ``{}`` for a plant of the scenario's own (as the digital engine).

    Parameters
    ----------
    sc : Scenario
        The scenario.
    levels : tuple
        ``(sample indices, parameters)`` of its levels.
    N : int
        Samples of the run.

    Returns
    -------
    dict
        :func:`~polyctl.sim.scenario.parameter_series` of the run.

    Examples
    --------
    >>> from polyctl.sim.sampled import level_series
    >>> sc = pc.scenarios.paper(t_end=2.0)
    >>> level_series(sc, ([0], [sc.params]), 3)["D"].shape
    (3,)
    """
    if sc.plant is not None:
        return {}
    idx, lev = levels
    return parameter_series(lev, np.searchsorted(idx, np.arange(N), side="right") - 1)


def _state_size(scs, sts, n_modes, dt) -> int:
    """The largest linear state ``nl`` of the scenarios' loops (plant chain, delay, filters)."""
    out = 0
    for sc, st in zip(scs, sts):
        n = (n_modes + 1) if sc.plant is None else ct.ss(sc.plant).nstates
        extra = _extra(sc, dt)
        if extra is not None:
            n += extra.nstates + extra.delay_samples
        out = max(out, n + 4 + (1 if np.isfinite(st.lowpass_cutoff) else 0))
    return out


def _levels_within(budget: int, nl: int, most: int) -> int:
    """How many loop matrices ``(nl, nl + 2)`` and output rows fit in ``budget`` bytes, 1 to
    ``most``."""
    return max(1, min(most, budget // (8 * (nl + 2) * (nl + 2))))


#: Bytes of the loop matrices one chunk of levels or one window of events holds: 2048 events at
#: 11 modes (as before the lab's delays), fewer events where a long delay enlarges the state.
_WINDOW_BYTES = 16 * 2 ** 20


#: Events (a plant level, or an oracle redesign, of one scenario) discretised per call of the
#: compiled kernel: bounds the memory of long drifts and large sweeps (about 4 kB each at 11 modes).
_WINDOW_EVENTS = 2048


def _loop(B, N, nsteps, nl, adaptive, s, xc, th, P, M, C, disc, oracle_at, switches, rn,
          noise, dt, am, bm, lo, up, beta, pmax, norm, dz, l1, l2, vlim, vclamp, b1_min,
          b2_min, progress, est=None, gating=None, backend="numba"):
    """The per-sample loop, :func:`polyctl.compiled.advance` (compiled, or its plain-Python run
    for ``backend="numpy"``), window by window of events.

    State, inputs and constants of one run are scalars and 1-D arrays, broadcast here to one
    row; ``gating = (gate constants (B, 9), x_every, first gate state (B, 3))``; returns the
    records ``(o, V, V_cmd, theta, e, P_diag, rejected, excitation)`` of shapes ``(N, B, ...)``.
    With ``progress``, a window is run in pieces of about 1% of the run, one tick each.
    """
    def rows(x, width=None):
        a = np.asarray(x, float)
        shape = (B,) if width is None else (B,) + width
        return np.array(np.broadcast_to(a, shape), dtype=float, order="C")  # a writable copy

    s = rows(s, (nl + 2,))
    xc = rows(xc)
    th = rows(th, (4,))
    P = rows(P, (4, 4))
    M = rows(M, (nl, nl + 2))
    C = rows(C, (2, nl + 2))
    rn2 = np.ascontiguousarray(np.asarray(rn, float).reshape(N, B).T)
    noise2 = np.ascontiguousarray(np.asarray(noise, float).reshape(N, B).T)
    inf = np.inf
    if est is None:  # no estimator: its constants are never read
        ec, aux = np.zeros((B, N_EST_CONSTANTS)), np.zeros((B, N_AUX))
    else:
        ec, aux = est.constants(), est.pack_aux(est.initial_aux(), B)
    consts = (dt, rows(am[0]), rows(am[1]), rows(bm[0]), rows(bm[1]), rows(lo, (4,)), rows(up, (4,)),
              rows(beta), rows(pmax), bool(norm), rows(0.0 if dz is None else dz), ec, aux,
              rows(l1),
              rows(l2), rows(inf if vlim is None else vlim), rows(inf if vclamp is None else vclamp),
              rows(b1_min), rows(b2_min))
    gc, x_every, gate_state = gating
    gs = np.array(np.broadcast_to(gate_state, (B, 3)))  # the NumPy loop's first state
    # scenario-major records: each thread of a batch writes its own rows
    rec_o = np.zeros((B, N, 2))
    rec_V = np.zeros((B, N))
    rec_Vc = np.zeros((B, N))
    rec_th = np.zeros((B, N, 4))
    rec_e = np.zeros((B, N))
    rec_Pd = np.zeros((B, N, 4))
    rec_rej = np.zeros((B, N))
    rec_x = np.zeros((B, N))
    ticks = iter(progress(range(N))) if progress is not None else None
    piece = N if ticks is None else max(1, N // 100)
    for k0, k1, (ev_k, ev_M, ev_C, ev_th, ev_has_th, ev_lo, ev_hi) in _event_windows(
            switches, oracle_at, disc, M, C, N):
        for a in range(k0, k1, piece):
            # each scenario's first event at or after the piece's start
            lo_a = ev_lo if a == k0 else np.array(
                [i + np.searchsorted(ev_k[i:h], a) for i, h in zip(ev_lo, ev_hi)], np.int64)
            b_ = min(a + piece, k1)
            compiled.advance(a, b_, nsteps, nl, adaptive, s, xc, th, P, M, C, ev_k, ev_M,
                             ev_C, ev_th, ev_has_th, lo_a, ev_hi, rn2, noise2, *consts, gc, gs,
                             int(x_every), rec_o, rec_V, rec_Vc, rec_th, rec_e, rec_Pd, rec_rej,
                             rec_x, backend=backend)
            if ticks is not None:
                for _ in range(b_ - a):
                    next(ticks, None)
    # (N, B, ...) views, the layout of the NumPy loop's records
    return tuple(np.moveaxis(a, 0, 1) for a in (rec_o, rec_V, rec_Vc, rec_th, rec_e, rec_Pd,
                                                 rec_rej > 0.5, rec_x))


def _event_windows(switches, redesigns: dict, disc, M, C, N: int):
    """The compiled loops' windows of plant-level events: ``(k0, k1, tables)`` in order, each
    window at most :data:`_WINDOW_EVENTS` events (fewer for a large state, within
    :data:`_WINDOW_BYTES`: bounded memory), ``tables`` = ``(ev_k, ev_M, ev_C, ev_th, ev_has_th,
    ev_lo, ev_hi)`` as :func:`polyctl.compiled.advance` and
    :func:`polyctl.compiled.physical_advance` take them.

    Parameters
    ----------
    switches : sequence of int
        Sample indices where some scenario's plant or redesign changes, sorted.
    redesigns : dict
        ``k -> [(scenario, theta), ...]``: new parameters of the law (the oracle) or of the true
        plant at sample ``k`` without a new plant level.
    disc : _Discretisation
        The plant levels' discretisations (``events``, ``at(k)``).
    M, C : numpy.ndarray
        The scenarios' current plant matrices, shapes ``(B, nl, nl + 2)`` and ``(B, 2, nl + 2)``.
    N : int
        Samples of the run.

    Yields
    ------
    tuple
        ``(k0, k1, tables)``.
    """
    B, nl = M.shape[0], M.shape[1]
    limit = _levels_within(_WINDOW_BYTES, nl, _WINDOW_EVENTS)
    k0, si = 0, 0
    while k0 < N:
        ev = []
        while si < len(switches) and len(ev) < limit:
            k = switches[si]
            redesign = dict(redesigns.get(k, ()))
            if k in disc.events:
                for b, Mb, Cb in disc.at(k):
                    ev.append((b, k, Mb, Cb, redesign.pop(b, None)))
            for b, v in redesign.items():  # a redesign without a new plant level
                ev.append((b, k, None, None, v))
            si += 1
        k1 = switches[si] if si < len(switches) else N
        ev.sort(key=lambda x: (x[0], x[1]))
        E = len(ev)
        ev_b = np.array([x[0] for x in ev], dtype=np.int64)
        ev_k = np.array([x[1] for x in ev], dtype=np.int64)
        ev_M = np.empty((E, nl, nl + 2))
        ev_C = np.empty((E, 2, nl + 2))
        ev_th = np.zeros((E, 4))
        ev_has_th = np.zeros(E, dtype=np.bool_)
        for q, (b, _, Mq, Cq, v) in enumerate(ev):
            ev_M[q] = M[b] if Mq is None else Mq
            ev_C[q] = C[b] if Cq is None else Cq
            if v is not None:
                ev_th[q] = v
                ev_has_th[q] = True
        ev_lo = np.searchsorted(ev_b, np.arange(B), side="left").astype(np.int64)
        ev_hi = np.searchsorted(ev_b, np.arange(B), side="right").astype(np.int64)
        yield k0, k1, (ev_k, ev_M, ev_C, ev_th, ev_has_th, ev_lo, ev_hi)
        k0 = k1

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

import numpy as np
import scipy.signal as ss

from .. import compiled
from .._validate import check_sample_time
from ..discretize import foh_filter, taylor_expm
from ..model.params import ActuatorParams
from ..model.plant import modal_matrices
from ..model.reduction import reduced_coefficients_numeric
from ..regulator import kernels as K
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
from .scenario import Scenario, check_scenario, parameter_series

__all__ = ["simulate_batch", "linear_block", "batch_key"]



#: Plant parameters an engine reports per sample.

#: Parameter levels discretised per stacked exponential (bounds the memory of a long drift).
_CHUNK = 512


def batch_key(scenario: Scenario) -> tuple:
    """``(t_end, dt, n_modes, low-pass)``: scenarios with equal keys can run as one batch (the last
    entry says whether the output low-pass filter adds a state).

    Parameters
    ----------
    scenario : Scenario
        The scenario.

    Returns
    -------
    tuple
        ``(t_end [s], dt [s], plant_modes, has a low-pass filter)``.

    Examples
    --------
    >>> from polyctl.sim.sampled import batch_key
    >>> batch_key(pc.scenarios.paper(t_end=2.0, change_at=1.0))
    (2.0, 0.01, 11, True)
    """
    return (scenario.t_end, scenario.dt, scenario.plant_modes,
            bool(np.isfinite(scenario.str_settings.lowpass_cutoff)))


# -- the linear block ------------------------------------------------------------------------------

def linear_block(p: ActuatorParams, nominal: ActuatorParams, n_modes: int,
                 settings: STRSettings
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Continuous ``(A, B)`` of [plant, low-pass, wy, wv] with inputs ``[V, noise]``.

    Also returns the output rows: ``cy`` (plant ``y`` [m]) and ``cf`` (filtered output ``y_f`` [m]),
    and ``df``, the direct gain of the noise on ``y_f``. Plant states are charges scaled by the
    *nominal* capacitance, so they keep their meaning when the parameters change.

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

    Returns
    -------
    A : ndarray, shape (n, n)
        State matrix [1/s].
    B : ndarray, shape (n, 2)
        Input matrix of ``[V, noise]``.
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
    m = modal_matrices(p, n_modes, remainder=True, charge_scale=nominal.C)
    npl = m.A.shape[0]
    ys = settings.y_scale
    l1, l2 = settings.filter_coefficients
    lp = np.isfinite(settings.lowpass_cutoff)
    nl = npl + (1 if lp else 0) + 4
    A = np.zeros((nl, nl))
    B = np.zeros((nl, 2))
    A[:npl, :npl] = m.A
    B[:npl, 0] = m.B[:, 0]
    cy = np.zeros(nl)
    cy[:npl] = m.Cy[0]
    if lp:
        wc = settings.lowpass_cutoff
        i = npl
        A[i, :npl] = wc * m.Cy[0] / ys
        A[i, i] = -wc
        B[i, 1] = wc / ys
        cf = np.zeros(nl)
        cf[i] = ys
        df = 0.0
    else:
        cf = cy.copy()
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
    return A, B, cy, cf, df


def _block_rows(p, nominal, n_modes, settings) -> np.ndarray:
    """``[A | B]`` (nl x nl+2) and the output rows ``[[cy, 0, 0], [cf/ys, 0, df/ys]]``, stacked."""
    A, B, cy, cf, df = linear_block(p, nominal, n_modes, settings)
    nl = A.shape[0]
    ys = settings.y_scale
    out = np.zeros((nl + 2, nl + 2))
    out[:nl, :nl] = A
    out[:nl, nl:] = B
    out[nl, :nl] = cy
    out[nl + 1, :nl] = cf / ys
    out[nl + 1, nl + 1] = df / ys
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

    def __init__(self, nominal, n_modes, settings):
        self.nominal, self.n, self.st = nominal, n_modes, settings
        fit = [nominal, nominal.scaled(D=2.0), nominal.scaled(R=2.0), nominal.scaled(C=2.0),
               nominal.scaled(Cm=2.0)]
        rows = np.array([_block_rows(p, nominal, n_modes, settings) for p in fit])
        self.shape = rows.shape[1:]
        F = _features(fit, nominal)
        self.coef = np.linalg.solve(F, rows.reshape(len(fit), -1))
        probe = nominal.scaled(D=0.63, R=1.37, C=0.71, Cm=1.29)
        direct = _block_rows(probe, nominal, n_modes, settings)
        # 1e-11 of the largest entry: the fit is exact up to rounding of O(10) entries of size
        # max|A| (a few eps times max|A|); a structural mismatch is O(1) relative.
        self.affine = bool(np.max(np.abs(self.rows([probe])[0] - direct))
                           <= 1e-11 * np.max(np.abs(direct)))

    def rows(self, params) -> np.ndarray:
        if not getattr(self, "affine", True):
            return np.array([_block_rows(p, self.nominal, self.n, self.st) for p in params])
        return (_features(params, self.nominal) @ self.coef).reshape((len(params),) + self.shape)


_FAMILIES: dict = {}


#: Up to this many parameter levels of one family are built block by block; more go through the
#: affine fit of :class:`_Family` (six blocks once, then one product per level).
_DIRECT_LEVELS = 5


def _family_key(sc: Scenario, st, n_modes: int) -> tuple:
    # the settings linear_block reads: y_scale, lowpass_cutoff, filter_pole
    return (sc.params, n_modes, st.y_scale, float(st.lowpass_cutoff), st.filter_pole)


def _family(key: tuple, nominal, st, n_modes: int) -> _Family:
    fam = _FAMILIES.get(key)
    if fam is None:
        if len(_FAMILIES) > 64:
            _FAMILIES.clear()
        fam = _FAMILIES[key] = _Family(nominal, n_modes, st)
    return fam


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
    ``M = [Ad | Bd]`` (next state from ``[x, V, noise]``) and the output rows ``C``. Levels are
    shared between scenarios with the same parameters and dropped after their last use.
    """

    def __init__(self, scs, sts, levels, n_modes: int, dt: float):
        self.dt = dt
        self.events = {}
        self.params = {}
        self.uses = {}
        self.n_modes = n_modes
        for b, (sc, st, (idx, lev)) in enumerate(zip(scs, sts, levels)):
            fam = _family_key(sc, st, n_modes)
            for k, p in zip(idx, lev):
                key = (fam, p.D, p.R, p.C, p.Cm)
                self.params[key] = (fam, sc.params, st, p)
                self.uses[key] = self.uses.get(key, 0) + 1
                self.events.setdefault(k, []).append((b, key))
        self.order = sorted(self.events)
        self.index = {k: i for i, k in enumerate(self.order)}
        self.pos = 0
        self.ready = {}

    def _fill(self):
        todo, i = [], self.pos
        seen = set()
        while i < len(self.order) and len(todo) < _CHUNK:
            for _, key in self.events[self.order[i]]:
                if key not in self.ready and key not in seen:
                    seen.add(key)
                    todo.append(key)
            i += 1
        by_family = {}
        for key in todo:
            fam, nominal, st, p = self.params[key]
            entry = by_family.setdefault(fam, (nominal, st, [], []))
            entry[2].append(key)
            entry[3].append(p)
        for fam, (nominal, st, keys, ps) in by_family.items():
            if fam in _FAMILIES or len(ps) > _DIRECT_LEVELS:
                rows = _family(fam, nominal, st, self.n_modes).rows(ps)
            else:  # a few levels: building each block directly is cheaper than the affine fit
                rows = np.array([_block_rows(q, nominal, self.n_modes, st) for q in ps])
            nl = rows.shape[1] - 2
            aug = np.zeros_like(rows)
            aug[:, :nl] = rows[:, :nl] * self.dt
            E = taylor_expm(aug)
            for q, key in enumerate(keys):
                self.ready[key] = (np.ascontiguousarray(E[q, :nl]),
                                   np.ascontiguousarray(rows[q, nl:]))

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
    return _run(scs, sts, controller, dt, progress, compiled.resolve_backend(backend))


def _run(scs, sts, mode, dt, progress, backend):
    t_end = scs[0].t_end
    n_modes = scs[0].plant_modes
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
    for b, st in enumerate(sts):
        key = (st.model_coefficients, dt)
        if key not in filters:
            filters[key] = foh_filter(st.reference_model, dt)
        ym = ss.lfilter(*filters[key], r[:, b])
        tr = rec_Pd[:, b].sum(axis=1) if adaptive else np.full(N, 4 * st.p0)
        idx, lev = levels[b]
        plant_params = parameter_series(lev, np.searchsorted(idx, np.arange(N), side="right") - 1)
        out.append(dict(time=t, r=np.ascontiguousarray(r[:, b]), plant_params=plant_params,
                        y=np.ascontiguousarray(rec_o[:, b, 0]), y_model=ym,
                        V=np.ascontiguousarray(rec_V[:, b]),
                        V_cmd=np.ascontiguousarray(rec_Vc[:, b]),
                        y_measured=rec_o[:, b, 1] * st.y_scale,
                        theta=np.ascontiguousarray(rec_th[:, b].T) * st.scale_vector[:, None],
                        e=rec_e[:, b] * st.y_scale, P_trace=tr,
                        rejected=np.ascontiguousarray(rec_rej[:, b]),
                        excitation=np.ascontiguousarray(rec_x[:, b]) if adaptive else None))
    return out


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
    window at most :data:`_WINDOW_EVENTS` events (bounded memory), ``tables`` = ``(ev_k, ev_M,
    ev_C, ev_th, ev_has_th, ev_lo, ev_hi)`` as :func:`polyctl.compiled.advance` and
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
    k0, si = 0, 0
    while k0 < N:
        ev = []
        while si < len(switches) and len(ev) < _WINDOW_EVENTS:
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

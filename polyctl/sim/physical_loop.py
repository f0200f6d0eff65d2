"""The physical-model controllers in the sampled engine, and their health estimates.

``"physical"`` adapts the identifiable physical parameters of the actuator online
(:mod:`polyctl.regulator.physical`), ``"physical_fixed"`` runs the same law frozen at the nominal
parameters and ``"physical_oracle"`` the same law with the true plant's parameters at every sample.
The loop is the sampled engine's: the plant (modal form with its remainder, with the scenario's
mechanics, sensor and delay in series, :mod:`polyctl.sim.sampled`) discretised exactly
(zero-order hold) once per parameter level, batched over scenarios, and the controller's sample
(:func:`~polyctl.regulator.physical.sampled_step`) on the measurement (the sensor's reading of
``y``, plus the noise), behind the same outlier gate as the STR's (``PhysicalSettings.gate``, by
default the STR settings' ``gate``; a rejected sample is a dropout for the controller), judged
against :func:`physical_prediction`. The loop is one scalar source,
:func:`polyctl.compiled.physical_advance`: compiled with numba (one scenario per thread) or run
as plain Python (the NumPy backend), to the same numbers.
"""

from __future__ import annotations

import numpy as np

from .. import compiled
from ..regulator import kernels as K
from ..regulator import physical as phys
from ..regulator.blocks import PHYSICAL_CONTROLLERS
from ..regulator.digital import physical_prediction
from ..regulator.physical import HEALTH_FIELDS, health_series, reference_response
from .sampled import _Discretisation, _event_windows, _param_levels, check_plant
from .scenario import parameter_series, physical_settings

__all__ = ["PHYSICAL_CONTROLLERS", "physical_settings", "simulate_physical_batch",
           "health_series", "health_errors", "physical_prediction", "reference_response",
           "HEALTH_FIELDS"]






def simulate_physical_batch(scenarios, controller: str, dt: float | None = None,
                            progress=None, backend: str | None = None) -> list[dict]:
    """Simulate scenarios with a physical controller on the sampled engine, as one batch.

    Parameters
    ----------
    scenarios : sequence of Scenario
        They must share ``t_end``, ``dt`` and ``plant_modes`` (``sampled.batch_key``); their
        physical settings may differ (the batch is split by them).
    controller : {"physical", "physical_fixed", "physical_oracle"}
        Which controller.
    dt : float, optional
        Sample time [s]; default the scenarios' ``dt``.
    progress : callable, optional
        Wraps the iterator over samples (e.g. ``tqdm.tqdm``).
    backend : {None, "numba", "numpy"}
        The loop (:func:`polyctl.compiled.physical_advance`) compiled or run as plain Python
        (about a thousand times slower); None picks numba when it is installed. The numbers
        agree to 1e-12 relative.

    Returns
    -------
    list of dict
        One dict of arrays per scenario, in input order (the fields of
        :class:`~polyctl.sim.results.SimulationResult`, with ``physical`` from
        :func:`health_series`).

    Raises
    ------
    ValueError
        An unknown controller or backend, or a ``G_m`` the law cannot follow.
    ImportError
        ``backend="numba"`` without numba.

    Examples
    --------
    >>> from polyctl.sim.physical_loop import simulate_physical_batch
    >>> data, = simulate_physical_batch([pc.scenarios.paper(t_end=1.0)], "physical_fixed")
    >>> data["y"].shape, list(data["physical"])[:3]
    ((101,), ['tau', 'alpha', 'beta_over_kappa'])
    """
    scs = list(scenarios)
    backend = compiled.resolve_backend(backend)
    if not scs:
        return []
    check_plant(scs, scs[0].dt if dt is None else float(dt), controller)
    psts = [physical_settings(sc, controller) for sc in scs]
    groups: dict = {}
    for i, pst in enumerate(psts):
        groups.setdefault(pst, []).append(i)
    out = [None] * len(scs)
    for pst, idx in groups.items():
        for i, d in zip(idx, _run([scs[i] for i in idx], pst, controller, dt, progress,
                                  backend)):
            out[i] = d
    return out


def _run(scs, pst, controller, dt, progress, backend="numpy"):
    sts = [sc.str_settings for sc in scs]
    dt = scs[0].dt if dt is None else float(dt)
    t_end = scs[0].t_end
    nsteps = int(round(t_end / dt))
    t = np.arange(nsteps + 1) * dt
    N, B = nsteps + 1, len(scs)
    levels = [_param_levels(sc, t) for sc in scs]
    disc = _Discretisation(scs, sts, levels, scs[0].plant_modes, dt)
    first = disc.at(0)
    nl = first[0][1].shape[0]
    M = np.empty((B, nl, nl + 2))
    C = np.empty((B, 2, nl + 2))
    for b, Mb, Cb in first:
        M[b], C[b] = Mb, Cb
    switches = sorted(k for k in disc.order if k > 0)
    oracle = controller == "physical_oracle"
    truth = {}  # sample -> [(b, log-parameters)]
    if oracle:
        for b, (idx, lev) in enumerate(levels):
            for k, p in zip(idx, lev):
                truth.setdefault(k, []).append((b, phys.log_parameters(p)))
        switches = sorted(set(switches) | {k for k in truth if k > 0})
    r = np.empty((N, B))
    noise = np.empty((N, B))
    for b, sc in enumerate(scs):
        r[:, b], noise[:, b] = sc.input_samples(t)
    L = phys.layout(pst.n_modes, pst.known_order)
    x = phys.initial_state(pst, (B,))
    theta_true = x[:, L["theta"]].copy()
    for b, v in truth.pop(0, ()):
        theta_true[b] = v
    # recorded: what the health read-out needs (estimates, covariance, residual variance,
    # information), and the regressor filters and G_m state of its validity test
    keep = np.r_[tuple(np.arange(L[k].start, L[k].stop)
                       for k in ("theta", "P", "s2", "ex", "f", "ym"))]
    # the physical settings' outlier gate (the STR settings' unless their own,
    # physical_settings), on the innovation against y_d + LP(e)
    gcs = np.array([pst.gate.constants(dt, st.y_scale) for st in sts])
    # judging from the first sample: the prior scale, or the scenario's noise where larger
    g_state = K.gate_initial([K.gate_prior(sc.noise_std, st.y_scale) for sc, st in zip(scs, sts)])
    rec_y, rec_m, rec_V, rec_rej, rec_x, rec_yd = _loop(
        B, N, nsteps, nl, oracle, M, C, disc, truth, switches, r, noise, pst, dt, x,
        theta_true, gcs, g_state, keep, progress, backend)
    return _results(scs, pst, levels, t, r, N, L, keep, _true(disc, rec_y, rec_V), rec_m, rec_V,
                    rec_rej, rec_x, rec_yd, dt)


def _true(disc, rec_y, rec_V):
    """The records of ``y`` ``(N, B)`` with the true displacement where a sensor reads another
    signal (the loop's ``y`` is the reading before the noise)."""
    true = disc.true_output(rec_V)
    if not true:
        return rec_y
    rec_y = np.array(rec_y)
    for b, y in true.items():
        rec_y[:, b] = y
    return rec_y


def _loop(B, N, nsteps, nl, oracle, M, C, disc, truth, switches, r, noise, pst, dt, x,
          theta_true, gcs, gate_state, keep, progress, backend):
    """The loop of :func:`_run` on :func:`polyctl.compiled.physical_advance` (compiled, or its
    source as plain Python for the NumPy backend), window by window of events (as the STR's,
    :func:`polyctl.sim.sampled._loop_compiled`); returns the records ``(y, measured, V,
    rejected, kept states, y_d)`` of shapes ``(N, B, ...)``."""
    s = np.zeros((B, nl + 2))
    s[:, nl + 1] = noise[0]
    M = np.ascontiguousarray(M)
    C = np.ascontiguousarray(C)
    x = np.ascontiguousarray(x, dtype=float)
    th_true = np.ascontiguousarray(theta_true, dtype=float)
    rn = np.ascontiguousarray(r.T)
    noise2 = np.ascontiguousarray(noise.T)
    c = phys.scalar_constants(pst, dt)
    xn = np.empty_like(x)
    S = np.zeros((B,) + compiled.physical_scratch(pst.n_modes).shape)
    gc = np.ascontiguousarray(gcs, dtype=float)
    gs = np.array(np.broadcast_to(gate_state, (B, 3)), dtype=float)
    keep = np.ascontiguousarray(keep, dtype=np.int64)
    rec_y = np.zeros((B, N))
    rec_m = np.zeros((B, N))
    rec_V = np.zeros((B, N))
    rec_rej = np.zeros((B, N))
    rec_x = np.zeros((B, N, keep.size))
    rec_yd = np.zeros((B, N))
    ticks = iter(progress(range(N))) if progress is not None else None
    for k0, k1, (ev_k, ev_M, ev_C, ev_th, ev_has_th, ev_lo, ev_hi) in _event_windows(
            switches, truth, disc, M, C, N):
        compiled.physical_advance(k0, k1, nsteps, nl, oracle, s, M, C, ev_k, ev_M, ev_C, ev_th,
                                  ev_has_th, ev_lo, ev_hi, rn, noise2, c, x, th_true, xn, S, gc,
                                  gs, keep, rec_y, rec_m, rec_V, rec_rej, rec_x, rec_yd,
                                  backend=backend)
        if ticks is not None:
            for _ in range(k1 - k0):
                next(ticks, None)
    return tuple(np.moveaxis(a, 0, 1) for a in (rec_y, rec_m, rec_V, rec_rej > 0.5, rec_x,
                                                 rec_yd))


def _results(scs, pst, levels, t, r, N, L, keep, rec_y, rec_m, rec_V, rec_rej, rec_x, rec_yd, dt):
    """One dict of result fields per scenario from the records ``(N, B, ...)``."""
    out = []
    for b in range(len(scs)):
        idx, lev = levels[b]
        plant_params = parameter_series(lev, np.searchsorted(idx, np.arange(N), side="right") - 1)
        full = np.zeros((N, L["size"]))
        full[:, keep] = rec_x[:, b]
        ym = np.ascontiguousarray(rec_yd[:, b])  # y_d: the controller's own G_m state
        out.append(dict(time=t, r=np.ascontiguousarray(r[:, b]), plant_params=plant_params,
                        y=np.ascontiguousarray(rec_y[:, b]), y_model=ym,
                        V=np.ascontiguousarray(rec_V[:, b]), V_cmd=np.ascontiguousarray(rec_V[:, b]),
                        y_measured=np.ascontiguousarray(rec_m[:, b]),
                        theta=None, e=None,
                        P_trace=None, physical=health_series(full, pst, dt, rec_m[:, b]),
                        rejected=np.ascontiguousarray(rec_rej[:, b])))
    return out


def health_errors(physical: dict, plant_params: dict, time: np.ndarray, t_from: float) -> dict:
    """Largest relative errors of the ``D`` and ``C`` health estimates from ``t_from`` [s].

    The truth is the plant's ``D`` and ``C`` (with ``h``, ``delta``, ``Cm`` at nominal, the
    estimates are exact only when those hold; a change of ``Cm`` shows in ``C`` and ``R``).

    Parameters
    ----------
    physical : dict
        :func:`health_series` of the run.
    plant_params : dict
        The engine's plant parameters per sample.
    time : numpy.ndarray
        Sample times [s].
    t_from : float
        Start of the window [s].

    Returns
    -------
    dict of float
        ``health_D_err``, ``health_C_err`` [1] (NaN for an empty window).

    Examples
    --------
    >>> import numpy as np
    >>> from polyctl.sim.physical_loop import health_errors
    >>> t = np.arange(3.0)
    >>> est = {"D": np.array([1.0, 1.1, 0.9]), "C": np.ones(3)}
    >>> round(health_errors(est, {"D": np.ones(3), "C": np.ones(3)}, t, 1.0)["health_D_err"], 6)
    0.1
    """
    late = np.asarray(time) >= t_from
    out = {}
    for f in ("D", "C"):
        rel = np.abs(np.asarray(physical[f])[late] / np.asarray(plant_params[f])[late] - 1.0)
        out[f"health_{f}_err"] = float(np.max(rel)) if rel.size else float("nan")
    return out

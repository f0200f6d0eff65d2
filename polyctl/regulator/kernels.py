"""Plain numeric kernels of the self-tuning regulator.

Each function works on NumPy arrays whose *last* axis is the signal or parameter axis, so the same
code serves one loop (shape ``(4,)``) or a batch of loops (shape ``(B, 4)``). The python-control blocks
(:mod:`polyctl.regulator.blocks`), the sampled engine (:mod:`polyctl.sim.sampled`) and the digital
controller (:mod:`polyctl.regulator.digital`) all call these.

Parameter vector ``theta = [a1, a2, b1, b2]`` of ``(b1 s + b2)/(s^2 + a1 s + a2)``. The estimator runs
on the output scaled by ``y_scale`` [m] (so every signal is of order one), i.e. on
``theta_n = [a1, a2, b1/y_scale, b2/y_scale]``.

Regressor (eq. 18 with ``H_f = 1/Lambda``, ``Lambda = s^2 + l1 s + l2``; no signal differentiated):
``phi = [-s/Lambda y, -1/Lambda y, s/Lambda V, 1/Lambda V]``, ``z = s^2/Lambda y = phi^T theta``.

The estimators: :func:`rls_step` / :func:`rls_derivative` (bounded-trace forgetting, the default)
and, for any number of parameters, :func:`rls_exponential_step`, :func:`rls_directional_step`,
:func:`kalman_step`, :func:`gradient_step` with their continuous-time counterparts, and the pieces
around them (:func:`blend`, :func:`leak`, :func:`reset_count`, the excitation monitor
:func:`excitation_update` / :func:`smallest_eigenvalue` / :func:`excitation_factor`).
:mod:`polyctl.regulator.estimators` puts them together.

The sampled regulators (the sampled engine, :class:`~polyctl.regulator.DigitalSTR`) do not run
these: they run the scalar per-sample source of :mod:`polyctl.compiled`, each algorithm written
once there (compiled by numba, or the same code as plain Python). Where a function here is the
same algorithm, it is that source run element by element: :func:`control_output`,
:func:`control_step`, :func:`prediction`, :func:`gate_step` and :func:`dead_zone_factor` (which
the continuous-time estimators share). The ``*_step`` estimators here are the general form for
any number of parameters (:class:`~polyctl.regulator.estimators.RecursiveEstimator`), the
``*_derivative`` functions the continuous-time laws the python-control blocks integrate.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from .. import compiled
from .._validate import check_float

__all__ = [
    "N_THETA",
    "N_TRI",
    "TRIU",
    "pack_sym",
    "unpack_sym",
    "filter_derivative",
    "regressor",
    "dead_zone_factor",
    "signed_floor",
    "rls_derivative",
    "project",
    "rls_step",
    "covariance_trace",
    "rls_exponential_step",
    "rls_directional_step",
    "kalman_step",
    "gradient_step",
    "exponential_derivative",
    "kalman_derivative",
    "gradient_derivative",
    "cap_factor",
    "blend",
    "leak",
    "excitation_update",
    "excitation_derivative",
    "smallest_eigenvalue",
    "excitation_factor",
    "reset_count",
    "HUBER",
    "HUBER_CONSISTENCY",
    "GATE_WARM",
    "GATE_FLOOR",
    "GATE_COARSE",
    "prediction",
    "gate_step",
    "gate_initial",
    "gate_prior",
    "check_gate",
    "gate_constants",
    "control_output",
    "control_derivative",
    "control_step",
]

N_THETA = 4
#: Upper-triangle indices of the 4 x 4 covariance, row by row.
TRIU = np.triu_indices(N_THETA)
N_TRI = len(TRIU[0])  # 10


# the scalar per-sample source (polyctl.compiled) these functions run, one element at a time
_py_dead_zone = compiled.python_kernel("_dead_zone_factor")
_py_predict = compiled.python_kernel("_predict")
_py_gate = compiled.python_kernel("_gate")
_py_law_output = compiled.python_kernel("_law_output")
_py_law_state = compiled.python_kernel("_law_state")


def _elementwise(fn, args, theta=None, n_out=1):
    """``fn`` of the scalar source over the broadcast of ``args`` (and of ``theta``'s leading
    axes; ``fn`` gets one row of ``theta`` last): a float (a tuple of them) for scalar inputs,
    else arrays of the broadcast shape."""
    arrs = [np.asarray(a, float) for a in args]
    th = None if theta is None else np.asarray(theta, float)
    shapes = [a.shape for a in arrs] + ([] if th is None else [th.shape[:-1]])
    shape = np.broadcast_shapes(*shapes)
    extra = () if th is None else (th,)
    if shape == ():
        return fn(*(float(a) for a in arrs), *extra)
    bs = [np.broadcast_to(a, shape) for a in arrs]
    thb = None if th is None else np.broadcast_to(th, shape + th.shape[-1:])
    outs = [np.empty(shape) for _ in range(n_out)]
    for idx in np.ndindex(shape):
        got = fn(*(float(b[idx]) for b in bs), *(() if thb is None else (thb[idx],)))
        if n_out == 1:
            outs[0][idx] = got
        else:
            for o, v in zip(outs, got):
                o[idx] = v
    return outs[0] if n_out == 1 else tuple(outs)


def pack_sym(P: np.ndarray) -> np.ndarray:
    """Upper triangle ``(..., 10)`` of symmetric matrices ``(..., 4, 4)``.

    Parameters
    ----------
    P : ndarray, shape (..., 4, 4)
        Symmetric matrices (covariances in the scaled units of the estimator [1]).

    Returns
    -------
    ndarray, shape (..., 10)
        Their upper triangles, row by row (:data:`TRIU`).

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> K.pack_sym(np.diag([1.0, 2.0, 3.0, 4.0]))
    array([1., 0., 0., 0., 2., 0., 0., 3., 0., 4.])
    """
    return P[..., TRIU[0], TRIU[1]]


def unpack_sym(tri: ArrayLike) -> np.ndarray:
    """Symmetric ``(..., 4, 4)`` matrices from their upper triangles ``(..., 10)``.

    Parameters
    ----------
    tri : array_like, shape (..., 10)
        Upper triangles, row by row, as :func:`pack_sym` gives them [1].

    Returns
    -------
    ndarray, shape (..., 4, 4)
        The symmetric matrices.

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> K.unpack_sym(K.pack_sym(np.diag([1.0, 2.0, 3.0, 4.0]))).diagonal()
    array([1., 2., 3., 4.])
    """
    tri = np.asarray(tri)
    P = np.zeros(tri.shape[:-1] + (N_THETA, N_THETA))
    P[..., TRIU[0], TRIU[1]] = tri
    P[..., TRIU[1], TRIU[0]] = tri
    return P


def filter_derivative(w: np.ndarray, u: ArrayLike, l1: float, l2: float) -> np.ndarray:
    """Derivative of the state ``w = [1/Lambda u, s/Lambda u]`` of the regressor filter.

    Parameters
    ----------
    w : ndarray, shape (..., 2)
        Filter state ``[1/Lambda u, s/Lambda u]`` [unit of u s^2, unit of u s].
    u : float or array_like, shape (...)
        Filter input (scaled output [1] or voltage [V]).
    l1, l2 : float
        Coefficients of ``Lambda = s^2 + l1 s + l2`` [1/s, 1/s^2].

    Returns
    -------
    ndarray, shape (..., 2)
        ``dw/dt`` [unit of w per s].

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> K.filter_derivative(np.array([1.0, 0.5]), 2.0, 6.0, 9.0)
    array([  0.5, -10. ])
    """
    w = np.asarray(w)
    out = np.empty(np.broadcast_shapes(w.shape, np.shape(u) + (2,)))
    out[..., 0] = w[..., 1]
    out[..., 1] = u - l2 * w[..., 0] - l1 * w[..., 1]
    return out


_PHI_ORDER = np.array([1, 0, 3, 2])
_PHI_SIGN = np.array([-1.0, -1.0, 1.0, 1.0])


def regressor(w: np.ndarray, y: ArrayLike, l1: float, l2: float) -> tuple[np.ndarray, np.ndarray]:
    """``(phi, z)`` from the filter states ``w = [wy0, wy1, wv0, wv1]`` and the filtered output ``y``.

    ``wy = [1/Lambda y, s/Lambda y]`` and ``wv`` likewise for ``V``;
    ``phi = [-s/Lambda y, -1/Lambda y, s/Lambda V, 1/Lambda V]`` and
    ``z = s^2/Lambda y = y - l1 s/Lambda y - l2 /Lambda y``.

    Parameters
    ----------
    w : ndarray, shape (..., 4)
        Regressor filter states ``[wy0, wy1, wv0, wv1]`` (scaled units).
    y : float or array_like, shape (...)
        Filtered output, scaled by ``y_scale`` [1].
    l1, l2 : float
        Coefficients of ``Lambda = s^2 + l1 s + l2`` [1/s, 1/s^2].

    Returns
    -------
    phi : ndarray, shape (..., 4)
        Regressor (scaled units).
    z : ndarray, shape (...)
        Filtered ``s^2/Lambda y`` [1].

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> phi, z = K.regressor(np.array([1.0, 0.5, 0.2, 0.1]), 2.0, 6.0, 9.0)
    >>> phi, float(z)
    (array([-0.5, -1. ,  0.1,  0.2]), -10.0)
    """
    phi = w[..., _PHI_ORDER] * _PHI_SIGN
    z = y - l1 * w[..., 1] - l2 * w[..., 0]
    return phi, z


def project(theta: np.ndarray, dtheta: np.ndarray, lower: ArrayLike, upper: ArrayLike
            ) -> np.ndarray:
    """Eq. (24): zero the update of each parameter at a bound that would push it outside.

    Parameters
    ----------
    theta : ndarray, shape (..., n)
        Current estimates (scaled units).
    dtheta : ndarray, shape (..., n)
        Their update or derivative [units of theta, or per s].
    lower, upper : float or array_like
        Projection bounds [units of theta].

    Returns
    -------
    ndarray, shape (..., n)
        ``dtheta`` with the entries that would leave ``[lower, upper]`` set to 0.

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> K.project(np.array([1.0, 0.0, 0.5]), np.array([0.5, -0.5, 0.5]), 0.0, 1.0)
    array([0. , 0. , 0.5])
    """
    block = ((theta >= upper) & (dtheta > 0)) | ((theta <= lower) & (dtheta < 0))
    return np.where(block, 0.0, dtheta)


def dead_zone_factor(e: ArrayLike, dead_zone: ArrayLike) -> np.ndarray:
    """``q^4 / (1 + q^4)`` with ``q = (e / dead_zone)^2``: a smooth dead zone.

    It is below 0.4% for ``|e| < dead_zone/4``, 1/2 at ``|e| = dead_zone`` and above 99.6% for
    ``|e| > 4 dead_zone``. Updates scaled by it ignore errors within the noise. It is smooth on
    purpose: a hard threshold makes the continuous estimator's right-hand side switch, and the stiff
    solver then steps into an indefinite covariance and diverges.
    A ``dead_zone`` of 0 (an entry of a batch without one) gives the factor 1: no dead zone.

    Parameters
    ----------
    e : float or array_like
        Prediction error (scaled units [1]).
    dead_zone : float or array_like
        Width of the dead zone, >= 0, in the units of ``e`` [1].

    Returns
    -------
    ndarray
        The factor in ``[0, 1)`` [1], 1 where ``dead_zone`` is 0.

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> np.round(K.dead_zone_factor(np.array([0.25, 1.0, 4.0]), 1.0), 4)
    array([0. , 0.5, 1. ])
    """
    # the scalar source of the sampled estimators (an error so far beyond the dead zone that q^4
    # overflows gives 1, not inf/inf), element by element
    with np.errstate(over="ignore"):
        f = _elementwise(lambda ei, dzi: _py_dead_zone(ei, dzi) if dzi > 0 else 1.0,
                         (e, dead_zone))
    return np.asarray(f)


def rls_derivative(theta: np.ndarray, P: np.ndarray, phi: np.ndarray, z: ArrayLike, beta: float,
                   p_max: float, lower: ArrayLike, upper: ArrayLike, normalize: bool = True,
                   dead_zone: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous-time least squares with forgetting, bounded covariance and projection.

    ``e = z - phi^T theta``; ``dtheta/dt = Proj(P phi e / m^2)``;
    ``dP/dt = beta (1 - tr P / p_max)_+ P - P phi phi^T P / m^2`` with ``m^2 = 1 + phi^T phi`` when
    ``normalize`` (else 1). The forgetting stops as ``tr P`` reaches ``p_max``, so ``P`` stays bounded
    when excitation vanishes (no covariance windup). ``dP`` is exactly symmetric when ``P`` is.
    With ``dead_zone`` (scaled units, None or 0 for none) both derivatives are scaled by
    :func:`dead_zone_factor`: errors within the noise leave the estimator as it is, so that noise
    without excitation cannot walk the estimates away.

    Parameters
    ----------
    theta : ndarray, shape (..., 4)
        Estimates (scaled units).
    P : ndarray, shape (..., 4, 4)
        Covariance (scaled units).
    phi : ndarray, shape (..., 4)
        Regressor (:func:`regressor`).
    z : float or array_like, shape (...)
        Measurement ``s^2/Lambda y`` [1].
    beta : float
        Forgetting rate [1/s].
    p_max : float
        Bound on ``tr P`` (scaled units).
    lower, upper : array_like
        Projection bounds of ``theta`` (scaled units).
    normalize : bool
        Divide by ``m^2 = 1 + phi^T phi``.
    dead_zone : float or array_like, optional
        Width of the dead zone [1]; None or 0 for none.

    Returns
    -------
    dtheta : ndarray, shape (..., 4)
        ``dtheta/dt`` [units of theta per s].
    dP : ndarray, shape (..., 4, 4)
        ``dP/dt`` [units of P per s].
    e : ndarray, shape (...)
        Prediction error ``z - phi^T theta`` [1].

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> th, P, phi = np.zeros(4), np.eye(4), np.array([1.0, 0.0, 0.5, 0.0])
    >>> dth, dP, e = K.rls_derivative(th, P, phi, 1.0, 0.5, 1e4, -10.0, 10.0)
    >>> np.round(dth, 3), float(e)
    (array([0.444, 0.   , 0.222, 0.   ]), 1.0)
    """
    e = z - (phi * theta).sum(axis=-1)
    m2 = 1.0 + (phi * phi).sum(axis=-1) if normalize else np.ones_like(e)
    Pphi = (P @ phi[..., None])[..., 0]
    g = e / m2
    dtheta = project(theta, Pphi * g[..., None], lower, upper)
    tr = P[..., 0, 0] + P[..., 1, 1] + P[..., 2, 2] + P[..., 3, 3]
    forget = beta * np.maximum(1.0 - tr / p_max, 0.0)
    # (a_i a_j) / m2 is bitwise symmetric, unlike a_i (a_j / m2)
    dP = forget[..., None, None] * P - (Pphi[..., :, None] * Pphi[..., None, :]) / m2[..., None, None]
    if dead_zone is not None:
        f = dead_zone_factor(e, dead_zone)
        dtheta = dtheta * f[..., None]
        dP = dP * f[..., None, None]
    return dtheta, dP, e


def rls_step(theta: np.ndarray, P: np.ndarray, phi: np.ndarray, z: ArrayLike, dt: float,
             beta: float, p_max: float, lower: ArrayLike, upper: ArrayLike,
             normalize: bool = True, dead_zone: ArrayLike | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One sample of length ``dt`` [s] of the estimator of :func:`rls_derivative` (sampled form).

    The gradient and covariance terms are divided by ``m^2 + dt phi^T P phi`` instead of ``m^2``:
    this is the exact update of the information matrix ``P^-1 += dt phi phi^T / m^2``
    (Sherman-Morrison), so ``P`` stays positive definite and the step stable for any ``P`` and
    ``dt``, and it equals the continuous law to first order in ``dt``. The estimates are then clipped
    to ``[lower, upper]``, which for a step is exactly the projection of eq. (24). ``P`` stays exactly
    symmetric. With ``dead_zone`` the step is shortened by :func:`dead_zone_factor` (estimates and
    covariance are left as they are while ``|e| <= dead_zone``; see :func:`rls_derivative`).
    This is the ``"bounded_trace"`` forgetting of :mod:`polyctl.regulator.estimators`; it works
    for any number of parameters (``P`` of shape ``(..., n, n)``).

    Parameters
    ----------
    theta : ndarray, shape (..., n)
        Estimates (scaled units).
    P : ndarray, shape (..., n, n)
        Covariance (scaled units).
    phi : ndarray, shape (..., n)
        Regressor (:func:`regressor`).
    z : float or array_like, shape (...)
        Measurement [1].
    dt : float
        Sample time [s].
    beta : float or array_like
        Forgetting rate [1/s].
    p_max : float or array_like
        Bound on ``tr P`` (scaled units).
    lower, upper : array_like
        Projection bounds of ``theta`` (scaled units).
    normalize : bool
        Divide by ``m^2 = 1 + phi^T phi``.
    dead_zone : float or array_like, optional
        Width of the dead zone [1]; None or 0 for none.

    Returns
    -------
    theta : ndarray, shape (..., n)
        Estimates after the sample.
    P : ndarray, shape (..., n, n)
        Covariance after the sample.
    e : ndarray, shape (...)
        Prediction error ``z - phi^T theta`` before the update [1].

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> th, P, phi = np.zeros(4), np.eye(4), np.array([1.0, 0.0, 0.5, 0.0])
    >>> th1, P1, e = K.rls_step(th, P, phi, 1.0, 0.01, 0.5, 1e4, -10.0, 10.0)
    >>> np.round(th1, 5), round(float(np.trace(P1)), 5)
    (array([0.00442, 0.     , 0.00221, 0.     ]), 4.01447)
    """
    e = z - (phi * theta).sum(axis=-1)
    m2 = 1.0 + (phi * phi).sum(axis=-1) if normalize else np.ones_like(e)
    Pphi = (P @ phi[..., None])[..., 0]
    den = m2 + dt * (phi * Pphi).sum(axis=-1)
    th = np.minimum(np.maximum(theta + Pphi * (dt * e / den)[..., None], lower), upper)
    tr = (P[..., 0, 0] + P[..., 1, 1] + P[..., 2, 2] + P[..., 3, 3] if P.shape[-1] == N_THETA
          else covariance_trace(P))  # the four-parameter sum as it always was, bit for bit
    forget = 1.0 + dt * beta * np.maximum(1.0 - tr / p_max, 0.0)
    Pn = forget[..., None, None] * P - (Pphi[..., :, None] * Pphi[..., None, :]) * (dt / den)[..., None, None]
    if dead_zone is not None:  # a convex blend: bounds and positive definiteness are kept
        f = dead_zone_factor(e, dead_zone)
        th = theta + f[..., None] * (th - theta)
        Pn = P + f[..., None, None] * (Pn - P)
    return th, Pn, e


# -- the estimator family ---------------------------------------------------------------------------
#
# Every sampled step below is one sample of a *weighted* regression ``z = phi^T theta + e`` with the
# weight ``dt / m^2`` (``m^2 = 1 + phi^T phi`` when ``normalize``, else 1). With ``dt = 1`` and
# ``normalize=False`` each is its textbook recursion exactly (up to rounding); with the sample time
# ``dt`` [s] of the regulator it is the exact sample of the continuous-time law of the matching
# ``*_derivative`` to first order in ``dt``. Unlike :func:`rls_step` and :func:`rls_derivative`
# (fixed at four parameters for speed), these work for any number of parameters ``n``: ``theta``
# ``(..., n)``, ``P`` ``(..., n, n)``, ``phi`` ``(..., n)``. Each returns ``(theta, P, e)`` with the
# estimates clipped to ``[lower, upper]`` (the projection of eq. 24 for a step), ``P`` exactly
# symmetric when the input is.

#: Directional forgetting forgets only on samples whose ``r = w phi^T P phi`` exceeds this: such a
#: sample brings less than 1e-12 of the information already held along ``phi``, and ``r -> 0``
#: would otherwise divide 0 by 0.
DIRECTIONAL_R_MIN = 1e-12

#: Width of the ramp of :func:`cap_factor`, as a fraction of ``p_max``.
CAP_RAMP = 0.05


def covariance_trace(P: ArrayLike) -> np.ndarray:
    """``tr P`` over the last two axes, any ``n``.

    Parameters
    ----------
    P : array_like, shape (..., n, n)
        Covariances (units of ``P``).

    Returns
    -------
    ndarray, shape (...)
        Their traces (units of ``P``).

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> float(K.covariance_trace(np.eye(3)))
    3.0
    """
    return np.trace(P, axis1=-2, axis2=-1)


def _prediction(theta, P, phi, z, normalize, bias=1.0):
    e = z - (phi * theta).sum(axis=-1)
    m2 = bias + (phi * phi).sum(axis=-1) if normalize else np.ones_like(e)
    Pphi = (P @ phi[..., None])[..., 0]
    return e, m2, Pphi


def _outer(a):
    return a[..., :, None] * a[..., None, :]


def rls_exponential_step(theta: np.ndarray, P: np.ndarray, phi: np.ndarray, z: ArrayLike,
                         dt: float, lam: ArrayLike, p_max: ArrayLike, lower: ArrayLike,
                         upper: ArrayLike, normalize: bool = True
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least squares with exponential forgetting (Åström & Wittenmark, *Adaptive Control*, 2nd ed.,
    1995, sec. 2.2, "time-varying parameters"; Ljung, *System Identification*, 2nd ed., 1999,
    sec. 11.2; MATLAB ``recursiveLS``, "Recursive Algorithms for Online Parameter Estimation",
    forgetting factor).

    ``den = lam_e m^2 + dt phi^T P phi``, ``theta+ = theta + P phi dt e / den``,
    ``P+ = (P - P phi phi^T P dt / den) / lam_e``; with ``dt = 1``, ``m = 1`` this is the textbook
    ``P+ = (P - P phi phi^T P / (lambda + phi^T P phi)) / lambda``. ``lam_e = max(lam, tr P / p_max)``:
    the forgetting stops where it would take ``tr P`` above ``p_max`` (``np.inf``: never), the guard
    against covariance windup when excitation vanishes; below the bound ``lam_e = lam`` exactly.

    Parameters
    ----------
    theta, P, phi, z : array_like
        Estimates ``(..., n)``, covariance ``(..., n, n)``, regressor ``(..., n)``, measurement
        (units of the regression).
    dt : float
        Weight of the sample [s] (the sample time; 1 for a plain per-sample recursion).
    lam : float or array_like
        Forgetting factor per sample, ``0 < lam <= 1`` [1].
    p_max : float or array_like
        Bound on ``tr P`` (units of ``P``).
    lower, upper : array_like
        Projection bounds of ``theta`` [units of theta].
    normalize : bool
        Divide by ``m^2 = 1 + phi^T phi``.

    Returns
    -------
    theta : ndarray, shape (..., n)
        Estimates after the sample, clipped to ``[lower, upper]``.
    P : ndarray, shape (..., n, n)
        Covariance after the sample.
    e : ndarray, shape (...)
        Prediction error ``z - phi^T theta`` before the update.

    Examples
    --------
    The textbook recursion (``dt = 1``, not normalised) from ``P = I``:

    >>> from polyctl.regulator import kernels as K
    >>> th, P, e = K.rls_exponential_step(np.zeros(2), np.eye(2), np.array([1.0, 1.0]), 2.0, 1.0,
    ...                                   0.99, np.inf, -np.inf, np.inf, normalize=False)
    >>> np.round(th, 4), np.round(P, 4)
    (array([0.6689, 0.6689]), array([[ 0.6723, -0.3378],
           [-0.3378,  0.6723]]))
    """
    e, m2, Pphi = _prediction(theta, P, phi, z, normalize)
    lam_e = np.maximum(lam, covariance_trace(P) / p_max)
    den = lam_e * m2 + dt * (phi * Pphi).sum(axis=-1)
    th = np.minimum(np.maximum(theta + Pphi * (dt * e / den)[..., None], lower), upper)
    Pn = (P - _outer(Pphi) * (dt / den)[..., None, None]) / lam_e[..., None, None]
    return th, Pn, e


def rls_directional_step(theta: np.ndarray, P: np.ndarray, phi: np.ndarray, z: ArrayLike,
                         dt: float, mu: ArrayLike, p_max: ArrayLike, lower: ArrayLike,
                         upper: ArrayLike, normalize: bool = True
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least squares with directional forgetting (Bittanti, Bolzern & Campi, "Convergence and
    exponential convergence of identification algorithms with directional forgetting factor",
    *Automatica* 26(5), 929-932, 1990, doi:10.1016/0005-1098(90)90012-8; after Kulhavý 1987).

    The information is forgotten only along the regressor: with ``psi = sqrt(w) phi``,
    ``w = dt / m^2`` and ``r = psi^T P psi``, ``P^-1+ = P^-1 + beta psi psi^T`` with
    ``beta = mu - (1 - mu)/r``, so the information along ``phi`` becomes ``mu`` times (old + new)
    and every direction the data do not excite keeps its information: no windup along it.
    In covariance form ``P+ = P - c w P phi phi^T P`` with
    ``c = (mu (1 + r) - 1)/(mu r (1 + r))`` and ``theta+ = theta + w P phi e / (mu (1 + r))``.
    Samples with ``r <= DIRECTIONAL_R_MIN`` (no information), and samples where the forgetting
    would take ``tr P`` above ``p_max``, take the plain update (``mu = 1``:
    ``c = 1/(1 + r)``).

    Parameters
    ----------
    theta, P, phi, z : array_like
        Estimates ``(..., n)``, covariance ``(..., n, n)``, regressor ``(..., n)``, measurement
        (units of the regression).
    dt : float
        Weight of the sample [s] (the sample time; 1 for a plain per-sample recursion).
    mu : float or array_like
        Forgetting factor per sample along ``phi``, ``0 < mu <= 1`` [1].
    p_max : float or array_like
        Bound on ``tr P`` (units of ``P``).
    lower, upper : array_like
        Projection bounds of ``theta`` [units of theta].
    normalize : bool
        Divide by ``m^2 = 1 + phi^T phi``.

    Returns
    -------
    theta : ndarray, shape (..., n)
        Estimates after the sample, clipped to ``[lower, upper]``.
    P : ndarray, shape (..., n, n)
        Covariance after the sample.
    e : ndarray, shape (...)
        Prediction error ``z - phi^T theta`` before the update.

    Examples
    --------
    Only the excited direction (the first) is updated and forgotten:

    >>> from polyctl.regulator import kernels as K
    >>> th, P, e = K.rls_directional_step(np.zeros(2), np.eye(2), np.array([1.0, 0.0]), 2.0, 1.0,
    ...                                   0.99, np.inf, -np.inf, np.inf, normalize=False)
    >>> np.round(th, 4), np.round(P, 4)
    (array([1.0101, 0.    ]), array([[0.5051, 0.    ],
           [0.    , 1.    ]]))
    """
    e, m2, Pphi = _prediction(theta, P, phi, z, normalize)
    w = dt / m2
    r = w * (phi * Pphi).sum(axis=-1)
    plain = 1.0 / (1.0 + r)
    ok = r > DIRECTIONAL_R_MIN
    rs = np.where(ok, r, 1.0)
    c_f = (mu * (1.0 + rs) - 1.0) / (mu * rs * (1.0 + rs))
    outer = _outer(Pphi) * w[..., None, None]
    ok = ok & (covariance_trace(P - c_f[..., None, None] * outer) <= p_max)
    c = np.where(ok, c_f, plain)
    g = np.where(ok, 1.0 / (mu * (1.0 + rs)), plain)
    th = np.minimum(np.maximum(theta + Pphi * (g * w * e)[..., None], lower), upper)
    return th, P - c[..., None, None] * outer, e


def kalman_step(theta: np.ndarray, P: np.ndarray, phi: np.ndarray, z: ArrayLike, dt: float,
                Q: ArrayLike, p_max: ArrayLike, lower: ArrayLike, upper: ArrayLike,
                normalize: bool = True, noise_variance: ArrayLike = 1.0
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Kalman filter for parameters that follow a random walk (Ljung, *System Identification*,
    2nd ed., sec. 11.2, the Kalman-filter interpretation of RLS; MATLAB ``recursiveLS``,
    ``EstimationMethod='Kalman'``, "Recursive Algorithms for Online Parameter Estimation").

    Model ``theta_k+1 = theta_k + w_k``, ``cov w = dt Q``; ``z = phi^T theta + v``,
    ``var v = noise_variance m^2 / dt`` (the weight of :func:`rls_exponential_step`):
    ``den = noise_variance m^2 + dt phi^T P phi``, ``theta+ = theta + P phi dt e / den``,
    ``P+ = P - P phi phi^T P dt / den + c dt Q``. With ``dt = 1``, ``m = 1``: the textbook
    ``P+ = P + R1 - P phi phi^T P / (R2 + phi^T P phi)``. ``c = clip((p_max - tr P') / tr(dt Q),
    0, 1)`` stops the growth at ``tr P = p_max``; ``c = 1`` below it.

    Parameters
    ----------
    theta, P, phi, z : array_like
        Estimates ``(..., n)``, covariance ``(..., n, n)``, regressor ``(..., n)``, measurement
        (units of the regression).
    dt : float
        Weight of the sample [s] (the sample time; 1 for a plain per-sample recursion).
    Q : array_like, shape (..., n, n)
        Process-noise covariance per unit of ``dt`` (units of ``theta^2`` per ``dt``).
    p_max : float or array_like
        Bound on ``tr P`` (units of ``P``).
    lower, upper : array_like
        Projection bounds of ``theta`` [units of theta].
    normalize : bool
        Divide by ``m^2 = 1 + phi^T phi``.
    noise_variance : float
        Variance of the measurement noise ``R2`` (units of ``z^2``).

    Returns
    -------
    theta : ndarray, shape (..., n)
        Estimates after the sample, clipped to ``[lower, upper]``.
    P : ndarray, shape (..., n, n)
        Covariance after the sample.
    e : ndarray, shape (...)
        Prediction error ``z - phi^T theta`` before the update.

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> th, P, e = K.kalman_step(np.zeros(2), np.eye(2), np.array([1.0, 1.0]), 2.0, 1.0,
    ...                          0.1 * np.eye(2), np.inf, -np.inf, np.inf, normalize=False)
    >>> np.round(th, 4), np.round(P, 4)
    (array([0.6667, 0.6667]), array([[ 0.7667, -0.3333],
           [-0.3333,  0.7667]]))
    """
    e, m2, Pphi = _prediction(theta, P, phi, z, normalize)
    den = noise_variance * m2 + dt * (phi * Pphi).sum(axis=-1)
    th = np.minimum(np.maximum(theta + Pphi * (dt * e / den)[..., None], lower), upper)
    Pp = P - _outer(Pphi) * (dt / den)[..., None, None]
    Qd = dt * np.asarray(Q, float)
    trQ = covariance_trace(Qd)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.where(trQ > 0, np.clip((p_max - covariance_trace(Pp)) / trQ, 0.0, 1.0), 0.0)
    return th, Pp + c[..., None, None] * Qd, e


def gradient_step(theta: np.ndarray, P: np.ndarray, phi: np.ndarray, z: ArrayLike, dt: float,
                  gain: ArrayLike, lower: ArrayLike, upper: ArrayLike, normalize: bool = True,
                  bias: ArrayLike = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised gradient (Åström & Wittenmark, *Adaptive Control*, 2nd ed., sec. 2.2,
    "simplified algorithms": the normalised projection algorithm; MATLAB ``recursiveLS``,
    ``EstimationMethod='NormalizedGradient'``, ``AdaptationGain``, ``NormalizationBias``).

    ``theta+ = theta + gain dt phi e / (bias + phi^T phi)`` (``normalize``; else
    ``gain dt phi e``). ``P`` is returned as it is: the gradient keeps no covariance. Stable for
    ``0 < gain dt < 2`` when normalised (each step shrinks the error along ``phi`` by a factor
    ``1 - gain dt |phi|^2/(bias + |phi|^2)``).

    Parameters
    ----------
    theta, P, phi, z : array_like
        Estimates ``(..., n)``, covariance ``(..., n, n)`` (returned unchanged), regressor
        ``(..., n)``, measurement (units of the regression).
    dt : float
        Weight of the sample [s] (the sample time; 1 for a plain per-sample recursion).
    gain : float or array_like
        Adaptation gain [1/s].
    lower, upper : array_like
        Projection bounds of ``theta`` [units of theta].
    normalize : bool
        Divide by ``bias + phi^T phi``.
    bias : float
        Normalisation bias [units of phi^2].

    Returns
    -------
    theta : ndarray, shape (..., n)
        Estimates after the sample, clipped to ``[lower, upper]``.
    P : ndarray
        ``P`` as given.
    e : ndarray, shape (...)
        Prediction error ``z - phi^T theta`` before the update.

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> th, P, e = K.gradient_step(np.zeros(2), np.eye(2), np.array([1.0, 1.0]), 2.0, 1.0, 0.5,
    ...                            -np.inf, np.inf)
    >>> np.round(th, 4), float(e)
    (array([0.3333, 0.3333]), 2.0)
    """
    e = z - (phi * theta).sum(axis=-1)
    m2 = bias + (phi * phi).sum(axis=-1) if normalize else np.ones_like(e)
    th = np.minimum(np.maximum(theta + phi * (gain * dt * e / m2)[..., None], lower), upper)
    return th, P, e


def cap_factor(trP: ArrayLike, p_max: ArrayLike) -> np.ndarray:
    """``clip((1 - tr P / p_max) / CAP_RAMP, 0, 1)``: 1 below 95% of the bound, 0 at it, linear
    between; the continuous-time counterpart of the caps of the sampled steps (a ramp, not a
    switch, so that a stiff solver is not faced with a switching right-hand side).

    Parameters
    ----------
    trP : float or array_like
        ``tr P`` (units of ``P``).
    p_max : float or array_like
        Its bound (units of ``P``).

    Returns
    -------
    ndarray
        The factor in ``[0, 1]`` [1].

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> K.cap_factor(np.array([50.0, 97.5, 100.0]), 100.0)
    array([1. , 0.5, 0. ])
    """
    return np.clip((1.0 - trP / p_max) / CAP_RAMP, 0.0, 1.0)


def exponential_derivative(theta: np.ndarray, P: np.ndarray, phi: np.ndarray, z: ArrayLike,
                           beta: ArrayLike, p_max: ArrayLike, lower: ArrayLike, upper: ArrayLike,
                           normalize: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous-time least squares with exponential forgetting.

    After Ioannou & Sun, *Robust Adaptive Control*, 1996, sec. 4.3, least squares with a
    forgetting factor: ``dtheta/dt = Proj(P phi e / m^2)``,
    ``dP/dt = beta cap P - P phi phi^T P / m^2``, ``cap = cap_factor(tr P, p_max)``.

    Parameters
    ----------
    theta, P, phi, z : array_like
        Estimates ``(..., n)``, covariance ``(..., n, n)``, regressor ``(..., n)``, measurement
        (units of the regression).
    beta : float or array_like
        Forgetting rate [1/s].
    p_max : float or array_like
        Bound on ``tr P`` (units of ``P``; :func:`cap_factor`).
    lower, upper : array_like
        Projection bounds of ``theta`` [units of theta].
    normalize : bool
        Divide by ``m^2 = 1 + phi^T phi``.

    Returns
    -------
    dtheta : ndarray, shape (..., n)
        ``dtheta/dt`` [units of theta per s].
    dP : ndarray, shape (..., n, n)
        ``dP/dt`` [units of P per s].
    e : ndarray, shape (...)
        Prediction error ``z - phi^T theta``.

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> dth, dP, e = K.exponential_derivative(np.zeros(2), np.eye(2), np.array([1.0, 0.0]), 1.0,
    ...                                       0.5, 1e3, -np.inf, np.inf, normalize=False)
    >>> dth, dP
    (array([1., 0.]), array([[-0.5,  0. ],
           [ 0. ,  0.5]]))
    """
    e, m2, Pphi = _prediction(theta, P, phi, z, normalize)
    dth = project(theta, Pphi * (e / m2)[..., None], lower, upper)
    f = beta * cap_factor(covariance_trace(P), p_max)
    dP = f[..., None, None] * P - _outer(Pphi) / m2[..., None, None]
    return dth, dP, e


def kalman_derivative(theta: np.ndarray, P: np.ndarray, phi: np.ndarray, z: ArrayLike,
                      Q: ArrayLike, p_max: ArrayLike, lower: ArrayLike, upper: ArrayLike,
                      normalize: bool = True, noise_variance: ArrayLike = 1.0
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Kalman-Bucy filter for random-walk parameters.

    ``dtheta/dt = Proj(P phi e / (R m^2))``, ``dP/dt = cap Q - P phi phi^T P / (R m^2)``,
    ``R = noise_variance``, ``cap = cap_factor(tr P, p_max)``.

    Parameters
    ----------
    theta, P, phi, z : array_like
        Estimates ``(..., n)``, covariance ``(..., n, n)``, regressor ``(..., n)``, measurement
        (units of the regression).
    Q : array_like, shape (..., n, n)
        Intensity of the parameters' random walk [units of theta^2 per s].
    p_max : float or array_like
        Bound on ``tr P`` (units of ``P``; :func:`cap_factor`).
    lower, upper : array_like
        Projection bounds of ``theta`` [units of theta].
    normalize : bool
        Divide by ``m^2 = 1 + phi^T phi``.
    noise_variance : float
        Intensity ``R`` of the measurement noise (units of ``z^2``).

    Returns
    -------
    dtheta : ndarray, shape (..., n)
        ``dtheta/dt`` [units of theta per s].
    dP : ndarray, shape (..., n, n)
        ``dP/dt`` [units of P per s].
    e : ndarray, shape (...)
        Prediction error ``z - phi^T theta``.

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> dth, dP, e = K.kalman_derivative(np.zeros(2), np.eye(2), np.array([1.0, 0.0]), 1.0,
    ...                                  0.1 * np.eye(2), 1e3, -np.inf, np.inf, normalize=False)
    >>> dth, dP
    (array([1., 0.]), array([[-0.9,  0. ],
           [ 0. ,  0.1]]))
    """
    e, m2, Pphi = _prediction(theta, P, phi, z, normalize)
    rm = noise_variance * m2
    dth = project(theta, Pphi * (e / rm)[..., None], lower, upper)
    f = cap_factor(covariance_trace(P), p_max)
    dP = f[..., None, None] * np.asarray(Q, float) - _outer(Pphi) / rm[..., None, None]
    return dth, dP, e


def gradient_derivative(theta: np.ndarray, phi: np.ndarray, z: ArrayLike, gain: ArrayLike,
                        lower: ArrayLike, upper: ArrayLike, normalize: bool = True
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time normalised gradient ``dtheta/dt = Proj(gain phi e / m^2)``.

    Parameters
    ----------
    theta : ndarray, shape (..., n)
        Estimates [units of theta].
    phi : ndarray, shape (..., n)
        Regressor.
    z : float or array_like, shape (...)
        Measurement.
    gain : float or array_like
        Adaptation gain [1/s].
    lower, upper : array_like
        Projection bounds of ``theta`` [units of theta].
    normalize : bool
        Divide by ``m^2 = 1 + phi^T phi``.

    Returns
    -------
    dtheta : ndarray, shape (..., n)
        ``dtheta/dt`` [units of theta per s].
    e : ndarray, shape (...)
        Prediction error ``z - phi^T theta``.

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> dth, e = K.gradient_derivative(np.zeros(2), np.array([1.0, 0.0]), 1.0, 2.0, -np.inf, np.inf,
    ...                                normalize=False)
    >>> dth, float(e)
    (array([2., 0.]), 1.0)
    """
    e = z - (phi * theta).sum(axis=-1)
    m2 = 1.0 + (phi * phi).sum(axis=-1) if normalize else np.ones_like(e)
    return project(theta, phi * (gain * e / m2)[..., None], lower, upper), e


def blend(theta: np.ndarray, P: np.ndarray, theta_new: np.ndarray, P_new: np.ndarray,
          f: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """``theta + f (theta_new - theta)``, ``P + f (P_new - P)``: a convex blend for ``0 <= f <= 1``
    (bounds and positive definiteness kept), the way the dead zone, the excitation freeze and
    ``enable`` shorten a step.

    Parameters
    ----------
    theta, P : ndarray
        Estimates ``(..., n)`` and covariance ``(..., n, n)`` before the step.
    theta_new, P_new : ndarray
        The same after the full step.
    f : float or array_like, shape (...)
        Fraction of the step taken [1].

    Returns
    -------
    theta, P : ndarray
        The blended estimates and covariance.

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> K.blend(np.zeros(2), np.eye(2), np.ones(2), 2 * np.eye(2), 0.25)
    (array([0.25, 0.25]), array([[1.25, 0.  ],
           [0.  , 1.25]]))
    """
    f = np.asarray(f, float)
    return (theta + f[..., None] * (theta_new - theta),
            P + f[..., None, None] * (P_new - P))


def leak(theta: np.ndarray, theta0: ArrayLike, retain: ArrayLike) -> np.ndarray:
    """Sigma-modification, or leakage (Ioannou & Kokotović, *Adaptive Systems with Reduced
    Models*, 1983; Ioannou & Sun, *Robust Adaptive Control*, 1996, ch. 8).

    ``theta0 + retain (theta - theta0)`` with ``retain = exp(-sigma dt)``, the exact sample of
    ``dtheta/dt = -sigma (theta - theta0)`` [sigma in 1/s, dt in s]. A convex blend towards
    ``theta0``, so the bounds hold.

    Parameters
    ----------
    theta : ndarray, shape (..., n)
        Estimates [units of theta].
    theta0 : array_like, shape (..., n)
        Where they leak to [units of theta].
    retain : float or array_like, shape (...)
        Fraction of ``theta - theta0`` kept, ``0 <= retain <= 1`` [1].

    Returns
    -------
    ndarray, shape (..., n)
        The estimates after the leak.

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> K.leak(np.array([2.0, 4.0]), np.zeros(2), 0.5)
    array([1., 2.])
    """
    retain = np.asarray(retain, float)
    return theta0 + retain[..., None] * (theta - theta0)


def excitation_update(R: np.ndarray, phi: np.ndarray, retain: ArrayLike) -> np.ndarray:
    """One sample of the excitation monitor: ``R+ = retain R + (1 - retain) phi phi^T / m^2`` with
    ``m^2 = 1 + phi^T phi``, an exponentially weighted mean of the information of the normalised
    regressor (window ``-dt / ln(retain)``). Its eigenvalues lie in ``[0, 1)``.

    Parameters
    ----------
    R : ndarray, shape (..., n, n)
        The monitor's information matrix [1].
    phi : ndarray, shape (..., n)
        Regressor.
    retain : float or array_like, shape (...)
        Weight of the past per sample, ``exp(-dt / window)`` [1].

    Returns
    -------
    ndarray, shape (..., n, n)
        ``R`` after the sample [1].

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> K.excitation_update(np.zeros((2, 2)), np.array([1.0, 0.0]), 0.5)
    array([[0.25, 0.  ],
           [0.  , 0.  ]])
    """
    m2 = 1.0 + (phi * phi).sum(axis=-1)
    retain = np.asarray(retain, float)
    return retain[..., None, None] * R + ((1.0 - retain) / m2)[..., None, None] * _outer(phi)


def excitation_derivative(R: np.ndarray, phi: np.ndarray, window: ArrayLike) -> np.ndarray:
    """``dR/dt = (phi phi^T / m^2 - R) / window`` [1/s], the continuous-time excitation monitor.

    Parameters
    ----------
    R : ndarray, shape (..., n, n)
        The monitor's information matrix [1].
    phi : ndarray, shape (..., n)
        Regressor.
    window : float or array_like
        Memory of the monitor [s].

    Returns
    -------
    ndarray, shape (..., n, n)
        ``dR/dt`` [1/s].

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> K.excitation_derivative(np.zeros((2, 2)), np.array([1.0, 0.0]), 10.0)
    array([[0.05, 0.  ],
           [0.  , 0.  ]])
    """
    m2 = 1.0 + (phi * phi).sum(axis=-1)
    return (_outer(phi) / m2[..., None, None] - R) / window


def smallest_eigenvalue(R: ArrayLike) -> np.ndarray:
    """The smallest eigenvalue of symmetric ``R`` ``(..., n, n)``, at least 0: the excitation of
    the least excited direction (LAPACK through :func:`numpy.linalg.eigvalsh`).

    Parameters
    ----------
    R : array_like, shape (..., n, n)
        Symmetric matrices (the monitor's information matrix [1]).

    Returns
    -------
    ndarray, shape (...)
        Their smallest eigenvalues, clipped at 0 [1].

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> float(K.smallest_eigenvalue(np.diag([0.3, 0.1])))
    0.1
    """
    return np.maximum(np.linalg.eigvalsh(R)[..., 0], 0.0)


def excitation_factor(excitation: ArrayLike, floor: ArrayLike) -> np.ndarray:
    """``x^4 / (1 + x^4)``, ``x = excitation / floor``: the freeze below the excitation floor.

    Below 0.4% for ``excitation < floor/4``, 1/2 at the floor, above 99.6% from four times it;
    smooth for the same reason as :func:`dead_zone_factor`. ``floor = 0``: 1 (no freeze).

    Parameters
    ----------
    excitation : float or array_like
        The monitor's excitation (:func:`smallest_eigenvalue`) [1].
    floor : float or array_like
        Excitation floor, >= 0 [1].

    Returns
    -------
    ndarray
        Fraction of the estimator's step taken, in ``[0, 1]`` [1].

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> np.round(K.excitation_factor(np.array([0.25, 1.0, 4.0]), 1.0), 4)
    array([0.0039, 0.5   , 0.9961])
    """
    floor = np.asarray(floor, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = excitation / floor
        x2 = x * x
        x4 = x2 * x2
        f = x4 / (1.0 + x4)
    return np.where(floor > 0, np.where(np.isfinite(x4), f, 1.0), 1.0)


def reset_count(count: ArrayLike, e: ArrayLike, threshold: ArrayLike) -> np.ndarray:
    """Samples in a row with ``|e| > threshold`` (``threshold > 0``; 0 disables: always 0).

    Parameters
    ----------
    count : float or array_like
        The count before this sample [samples].
    e : float or array_like
        This sample's prediction error (units of ``threshold``).
    threshold : float or array_like
        Error above which a sample counts (scaled units [1]); 0 disables.

    Returns
    -------
    ndarray
        ``count + 1`` where ``|e| > threshold > 0``, else 0 [samples].

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> K.reset_count(np.array([0.0, 3.0]), np.array([2.0, 0.5]), 1.0)
    array([1., 0.])
    """
    threshold = np.asarray(threshold, float)
    return np.where((threshold > 0) & (np.abs(e) > threshold), count + 1.0, 0.0)


#: Clip of the running scale's update, in scales: a sample beyond it adds only ``HUBER^2`` times
#: the current variance (Huber 1981, sec. 5.6; the recursive form of Ljung 1999, sec. 15.2).
HUBER = 2.0
#: ``E[min(X^2, HUBER^2)]`` for a standard normal ``X``: the clipped mean square of Gaussian noise
#: of unit variance, which the scale divides by so that it estimates the standard deviation.
HUBER_CONSISTENCY = (1.0 - 2.0 * (HUBER * math.exp(-0.5 * HUBER ** 2) / math.sqrt(2.0 * math.pi)
                                  + 0.5 * math.erfc(HUBER / math.sqrt(2.0)))
                     + HUBER ** 2 * math.erfc(HUBER / math.sqrt(2.0)))
#: [output scales] innovations below this are never outliers (a noise-free run has a scale near
#: rounding; the gate must not reject its smooth model error).
GATE_FLOOR = 1e-6
#: [output scales] Before the scale is known (:data:`GATE_WARM`) the gate rejects only innovations
#: beyond this: 0.1 m on Table 1's scale, a thousand times any displacement the actuator makes.
#: It presumes what the estimator presumes anyway, that ``y_scale`` is the size of the signals.
GATE_COARSE = 1e3
#: The gate judges samples once the scale's weight reaches this (``1 - retain^n``: after
#: ``ln 2`` windows of data). A fresh gate starts at this weight with the prior scale
#: :data:`GATE_PRIOR` (:func:`gate_initial`), so it judges from the first sample.
GATE_WARM = 0.5
#: [output scales] Prior scale of the innovation, the gate's scale before any data: 5 um on
#: Table 1's scale (``y_scale`` is the displacement at 0.3 V DC, about 0.1 mm), five times the
#: paper's noise and far above the innovation of a noise-free run (below 1e-3 scales after the
#: first sample). A gate of 5 scales then rejects from the first sample what lies 0.25 output
#: scales (26 um) off the prediction; the prior carries the weight ``GATE_WARM`` and fades with
#: the data (``retain^n``), and a lasting change still passes after ``hold`` samples. Noise
#: larger than the prior raises the scale through the clipped update and the restarts.
GATE_PRIOR = 0.05


def prediction(w: ArrayLike, theta: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """One-step prediction ``phi^T theta + l1 wy1 + l2 wy0`` of the filtered output (scaled).

    ``w = [wy0, wy1, wv0, wv1]`` are the regressor filters *before* this sample's measurement
    (strictly proper filters: they hold only the past), so this is the output the model expects
    now; the measurement minus it is the innovation the outlier gate judges (:func:`gate_step`).

    Parameters
    ----------
    w : array_like, shape (..., 4)
        Regressor filter states ``[wy0, wy1, wv0, wv1]`` (scaled units).
    theta : ndarray, shape (..., 4)
        Estimates ``[a1, a2, b1, b2]`` (scaled units).
    l1, l2 : float
        Coefficients of ``Lambda = s^2 + l1 s + l2`` [1/s, 1/s^2].

    Returns
    -------
    ndarray, shape (...)
        The predicted filtered output, scaled by ``y_scale`` [1].

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> w, th = np.array([1.0, 0.5, 0.2, 0.1]), np.array([3.0, 2.0, 0.4, 0.8])
    >>> round(float(K.prediction(w, th, 6.0, 9.0)), 6)
    8.7
    """
    w = np.asarray(w, float)
    return np.asarray(_elementwise(
        lambda wy0, wy1, wv0, wv1, a, b, th: _py_predict(wy0, wy1, wv0, wv1, th, a, b),
        (w[..., 0], w[..., 1], w[..., 2], w[..., 3], l1, l2), theta))


def gate_step(d: ArrayLike, S: ArrayLike, W: ArrayLike, run: ArrayLike, gate: ArrayLike,
              retain: ArrayLike, hold: ArrayLike, floor: ArrayLike
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The outlier gate of one sample: ``(reject, S, W, run)`` after it.

    ``d`` is the innovation (measurement minus :func:`prediction`, scaled units). The running
    scale is ``sigma = sqrt(S / (W HUBER_CONSISTENCY))``, ``S`` an exponentially weighted mean of
    ``min(d^2, (HUBER sigma)^2)`` (the Huber-clipped square, so one outlier moves it by at most
    ``(1 - retain) (HUBER^2 - 1)`` of itself; unclipped ``d^2`` while warming up) and ``W`` the
    weight of the data seen (``1 - retain^n``). A sample is rejected when ``W >= GATE_WARM`` and
    ``|d| > gate max(sigma, floor)``, unless ``hold`` samples in a row were rejected already: then
    the change is taken as real, accepted, and the scale restarts at ``|d|``. ``gate <= 0``
    disables the gate (nothing rejected; the scale is still tracked). Any array shapes that
    broadcast; ``run`` counts rejections in a row.

    Parameters
    ----------
    d : float or array_like
        Innovation (scaled units [1]).
    S : float or array_like
        Weighted mean square of the innovation so far [1].
    W : float or array_like
        Weight of the data seen so far, ``1 - retain^n`` [1].
    run : float or array_like
        Rejections in a row so far [samples].
    gate : float or array_like
        Rejection threshold in running scales [1]; <= 0 disables.
    retain : float or array_like
        Weight of the past per sample, ``exp(-dt / window)`` [1].
    hold : float or array_like
        Rejections in a row after which a change is accepted [samples].
    floor : float or array_like
        Smallest scale the gate judges against [1] (:data:`GATE_FLOOR`).

    Returns
    -------
    reject : ndarray of bool
        Whether this sample is rejected.
    S, W, run : ndarray
        The gate's state after the sample.

    Examples
    --------
    Warming up, a small innovation is accepted and enters the scale; once warm, one fifty scales
    off is rejected:

    >>> from polyctl.regulator import kernels as K
    >>> reject, S, W, run = K.gate_step(0.5, 0.0, 0.0, 0.0, 5.0, 0.99, 20, K.GATE_FLOOR)
    >>> bool(reject), round(float(S), 6), round(float(W), 6)
    (False, 0.0025, 0.01)
    >>> S0 = 0.01 * K.HUBER_CONSISTENCY  # a scale of 0.1
    >>> reject, S, W, run = K.gate_step(5.0, S0, 1.0, 0.0, 5.0, 0.99, 20, K.GATE_FLOOR)
    >>> bool(reject), float(run)
    (True, 1.0)
    """
    # the scalar source of the compiled gate (polyctl.compiled._gate), element by element:
    # warming up, only gross errors are judged (against GATE_COARSE output scales) and the scale
    # is the plain mean square (nothing to clip at yet)
    def one(di, Si, Wi, ri, gi, ki, hi, fi):
        gs = [Si, Wi, ri]
        gc = [gi, ki, hi, 1.0, HUBER_CONSISTENCY, HUBER * HUBER * HUBER_CONSISTENCY, GATE_WARM,
              fi, GATE_COARSE]
        rej = _py_gate(di, gs, gc)
        return (1.0 if rej else 0.0), gs[0], gs[1], gs[2]

    rej, S_new, W_new, run_new = _elementwise(one, (d, S, W, run, gate, retain, hold, floor),
                                              n_out=4)
    return np.asarray(rej) > 0.5, np.asarray(S_new), np.asarray(W_new), np.asarray(run_new)


def check_gate(gate, window, hold) -> tuple[float, float, float]:
    """The outlier gate's settings, checked: ``(gate [1], window [s], hold [s])`` as floats.

    Parameters
    ----------
    gate : float
        Threshold in running scales [1]: 0 (off) or above :data:`HUBER` (at or below the scale's
        clip it would reject ordinary noise).
    window : float
        Memory of the running scale [s], > 0.
    hold : float
        Rejections in a row [s] after which a change is accepted, > 0.

    Returns
    -------
    tuple of float
        The three values.

    Raises
    ------
    TypeError, ValueError
        Naming the argument (``outlier_gate``, ``outlier_window``, ``outlier_hold``) and unit.

    Examples
    --------
    >>> from polyctl.regulator.kernels import check_gate
    >>> check_gate(5, 2.0, 0.2)
    (5.0, 2.0, 0.2)
    """
    g = check_float(gate, "outlier_gate", "1", nonnegative=True)
    if 0 < g <= HUBER:
        raise ValueError(f"outlier_gate must be 0 (off) or > {HUBER} [1] (running scales of the "
                         f"innovation; at or below the scale's clip it would reject ordinary "
                         f"noise), got {gate!r}")
    return (g, check_float(window, "outlier_window", "s", positive=True, span=True),
            check_float(hold, "outlier_hold", "s", positive=True, span=True))


def gate_prior(noise_std: ArrayLike, y_scale: ArrayLike) -> np.ndarray:
    """The gate's prior scale [output scales]: :data:`GATE_PRIOR`, or the measurement noise
    ``noise_std / y_scale`` where that is larger (a known noise level is the innovation's scale
    from the first sample).

    Parameters
    ----------
    noise_std : float or array_like
        Standard deviation of the measurement noise [m], >= 0 (0: unknown or none).
    y_scale : float or array_like
        Output scale [m], > 0.

    Returns
    -------
    numpy.ndarray
        The prior scale [1].

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> float(K.gate_prior(0.0, 1e-4)), float(K.gate_prior(1e-5, 1e-4))
    (0.05, 0.1)
    """
    return np.maximum(GATE_PRIOR, np.asarray(noise_std, float) / np.asarray(y_scale, float))


def gate_initial(prior: ArrayLike = GATE_PRIOR) -> np.ndarray:
    """A fresh gate's state ``[S, W, run]``: the prior scale with the weight :data:`GATE_WARM`,
    so the gate judges from the first sample.

    ``sigma = sqrt(S / (W HUBER_CONSISTENCY)) = prior`` (:func:`gate_step`); every engine and
    controller with a gate starts from this state (:func:`gate_prior` gives ``prior``).

    Parameters
    ----------
    prior : float or array_like
        Prior scale of the innovation [output scales], one per gate of a batch; default
        :data:`GATE_PRIOR`.

    Returns
    -------
    numpy.ndarray, shape ``np.shape(prior) + (3,)``
        ``[S, W, run]``.

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> S, W, run = K.gate_initial()
    >>> round(float(np.sqrt(S / (W * K.HUBER_CONSISTENCY))), 12), float(W), float(run)
    (0.05, 0.5, 0.0)
    """
    prior = np.asarray(prior, float)
    out = np.zeros(prior.shape + (3,))
    out[..., 0] = GATE_WARM * HUBER_CONSISTENCY * prior * prior
    out[..., 1] = GATE_WARM
    return out


def gate_constants(gate: float, window: float, hold: float, dt: float, y_scale: float
                   ) -> np.ndarray:
    """The constants row of the outlier gate at sample time ``dt``, in the layout of the compiled
    gate (:data:`polyctl.compiled.GATE_CONSTANTS`): ``[gate, retain, hold, y_scale,
    HUBER_CONSISTENCY, HUBER^2 HUBER_CONSISTENCY, GATE_WARM, GATE_FLOOR, GATE_COARSE]``, with
    ``retain = exp(-dt/window)`` and ``hold`` in whole samples (at least one).

    Parameters
    ----------
    gate, window, hold : float
        As :func:`check_gate` [1, s, s] (checked by the caller).
    dt : float
        Sample time [s].
    y_scale : float
        Output scale [m] the innovations are divided by.

    Returns
    -------
    numpy.ndarray, shape (9,)
        The row; its first three entries are the ``gate``, ``retain``, ``hold`` of
        :func:`gate_step`.

    Examples
    --------
    >>> from polyctl.regulator.kernels import gate_constants
    >>> gc = gate_constants(5.0, 2.0, 0.2, 0.01, 1e-4)
    >>> round(float(gc[1]), 6), float(gc[2])
    (0.995012, 20.0)
    """
    L = compiled.GATE_CONSTANTS
    gc = np.empty(L["size"])
    gc[L["gate"]], gc[L["retain"]] = gate, math.exp(-dt / window)
    gc[L["hold"]], gc[L["y_scale"]] = max(1, math.ceil(hold / dt - 1e-9)), y_scale
    gc[L["huber_consistency"]] = HUBER_CONSISTENCY
    gc[L["huber2_consistency"]] = HUBER * HUBER * HUBER_CONSISTENCY
    gc[L["warm"]], gc[L["floor"]], gc[L["coarse"]] = GATE_WARM, GATE_FLOOR, GATE_COARSE
    return gc


def signed_floor(x: ArrayLike, floor: ArrayLike) -> np.ndarray:
    """``x`` kept at least ``|floor|`` away from zero on the side of ``floor`` (``floor != 0``).

    ``max(x, floor)`` for ``floor > 0`` and ``min(x, floor)`` for ``floor < 0``, written as
    ``s max(s x, s floor)`` with ``s = sign(floor)``: multiplying by ``s = 1`` is exact, so for a
    positive floor the result is bit for bit ``max(x, floor)``. Any array shapes that broadcast.

    Parameters
    ----------
    x : float or array_like
        Values (an estimate ``b1_hat`` or ``b2_hat``, scaled units).
    floor : float or array_like
        Signed floor, nonzero, in the units of ``x``.

    Returns
    -------
    ndarray
        The floored values.

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> K.signed_floor(np.array([0.5, 2.0]), 1.0), float(K.signed_floor(-0.5, -1.0))
    (array([1., 2.]), -1.0)
    """
    s = np.sign(floor)
    return s * np.maximum(s * x, s * floor)


def control_output(xc: ArrayLike, r: ArrayLike, y: ArrayLike, theta: np.ndarray,
                   am: tuple[float, float], bm: tuple[float, float], b1_min: float,
                   v_limit: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Model-following law (eq. 23) as a causal filter: the voltage ``V`` [V].

    ``B_hat(s) V = B_m(s) r - (A_m(s) - A_hat(s)) y`` realised as
    ``V = (xc + u1) / b1_hat`` with ``u1 = b1m r - (a1m - a1_hat) y`` and
    ``dxc/dt = u2 - b2_hat V_applied``, ``u2 = b2m r - (a2m - a2_hat) y``.

    ``theta`` here is in the units of ``y`` (``[a1, a2, b1, b2]``), ``am = (a1m, a2m)``,
    ``bm = (b1m, b2m)``. ``b1_hat`` is kept at ``|b1_hat| >= |b1_min|`` on the side of the known
    sign of ``b1``, the sign of ``b1_min != 0`` (:func:`signed_floor`; for ``b1_min > 0`` simply
    ``max(b1_hat, b1_min)``), so the law is defined for any estimate (including the all-zero
    inputs of the first fixed-point pass of ``interconnect``). :attr:`STRSettings.law_floors
    <polyctl.regulator.settings.STRSettings.law_floors>` gives ``(b1_min, b2_min)``.

    Parameters
    ----------
    xc : float or array_like
        The law's state (scaled units).
    r, y : float or array_like
        Reference and filtered output, in the units of ``theta`` (scaled by ``y_scale`` [1]).
    theta : ndarray, shape (..., 4)
        Estimates ``[a1, a2, b1, b2]`` [1/s, 1/s^2, 1/(V s), 1/(V s^2)] (scaled).
    am : tuple of float
        ``(a1m, a2m)`` of the reference model [1/s, 1/s^2].
    bm : tuple of float
        ``(b1m, b2m)`` of the reference model [1/s, 1/s^2].
    b1_min : float
        Signed floor of ``b1_hat``, nonzero (units of ``b1``).
    v_limit : float, optional
        Saturation of the applied voltage [V]; None for none.

    Returns
    -------
    V : ndarray
        Commanded voltage before the limit [V].
    V_applied : ndarray
        ``V`` clipped to ``[-v_limit, v_limit]`` [V].

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> th = np.array([3.0, 2.0, 1.0, 1.0])
    >>> V, Va = K.control_output(0.0, 1.0, 0.5, th, (4.0, 4.0), (0.0, 4.0), 0.1, v_limit=1.0)
    >>> float(V), float(Va)
    (-0.5, -0.5)
    """
    # the law of the sampled regulators (polyctl.compiled._law_output), element by element
    vlim = math.inf if v_limit is None else v_limit
    return _elementwise(lambda x, ri, yi, a, b, f, v, th: _py_law_output(x, ri, yi, th, a, b, f, v),
                        (xc, r, y, am[0], bm[0], b1_min, vlim), theta, n_out=2)


#: Rate [1/s] of the continuous back-calculation anti-windup (tracking time 20 ms).
ANTI_WINDUP_RATE = 50.0


def control_derivative(r: ArrayLike, y: ArrayLike, theta: np.ndarray, V_applied: ArrayLike,
                       am: tuple[float, float], bm: tuple[float, float], b2_min: float,
                       V: ArrayLike | None = None, b1_min: float | None = None,
                       aw_rate: float = ANTI_WINDUP_RATE) -> np.ndarray:
    """``dxc/dt = b2m r - (a2m - a2_hat) y - b2_hat V_applied``.

    Driving the state with the *applied* voltage is the observer form of anti-windup; at the limit,
    though, ``xc`` is a pure integrator of the unmet demand. Passing the commanded ``V`` (and
    ``b1_min``) adds back-calculation: ``- aw_rate (V - V_applied) b1_hat`` pulls ``xc`` towards the
    state whose command is exactly at the limit (``V = (xc + u1)/b1_hat``), smoothly, so a stiff
    solver is not faced with a switching right-hand side. :func:`control_step` is its sampled limit.
    ``b2_hat`` and ``b1_hat`` are floored as in :func:`control_output` (:func:`signed_floor`,
    ``b2_min`` of the sign of ``b1_min``).

    Parameters
    ----------
    r, y : float or array_like
        Reference and filtered output (scaled [1]).
    theta : ndarray, shape (..., 4)
        Estimates ``[a1, a2, b1, b2]`` (scaled).
    V_applied : float or array_like
        Applied voltage [V].
    am, bm : tuple of float
        ``(a1m, a2m)`` and ``(b1m, b2m)`` of the reference model [1/s, 1/s^2].
    b2_min : float
        Signed floor of ``b2_hat`` (units of ``b2``).
    V : float or array_like, optional
        Commanded voltage [V]; given, adds the back-calculation term.
    b1_min : float, optional
        Signed floor of ``b1_hat``, needed with ``V``.
    aw_rate : float
        Rate of the back-calculation [1/s].

    Returns
    -------
    ndarray
        ``dxc/dt`` (scaled units per s).

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> th = np.array([3.0, 2.0, 1.0, 1.0])
    >>> float(K.control_derivative(1.0, 0.5, th, -0.5, (4.0, 4.0), (0.0, 4.0), 0.1))
    3.5
    """
    a2h = theta[..., 1]
    b2h = signed_floor(theta[..., 3], b2_min)
    d = bm[1] * r - (am[1] - a2h) * y - b2h * V_applied
    if V is not None:
        d = d - aw_rate * (V - V_applied) * signed_floor(theta[..., 2], b1_min)
    return d


def control_step(xc: ArrayLike, r: ArrayLike, y: ArrayLike, theta: np.ndarray, V: ArrayLike,
                 V_applied: ArrayLike, am: tuple[float, float], bm: tuple[float, float],
                 b1_min: float, b2_min: float, dt: float, v_limit: float | None = None
                 ) -> np.ndarray:
    """The law's state after one sample of length ``dt`` [s] with ``r``, ``y`` and the voltage held.

    Unsaturated, ``V = (xc + u1)/b1_hat`` feeds back into :func:`control_derivative`: the law is the
    first-order filter ``dxc/dt = -a xc + c`` with ``a = b2_hat/b1_hat`` (its pole cancels the
    estimated zero), whose exact sample is ``xc + dt phi(a dt) dxc/dt``, ``phi(z) = (1 - e^-z)/z``.
    Plain Euler diverges once ``a dt > 2``. At the limit the applied voltage does not depend on
    ``xc`` and the Euler step is exact.

    With ``v_limit`` [V], a limited sample also clamps the new state where the command sits at the
    limit for this sample's ``u1`` (conditioning anti-windup, the sampled limit of the
    back-calculation in :func:`control_derivative`): the law leaves the limit as soon as the demand
    falls back instead of first unwinding an integrated excess.

    Parameters
    ----------
    xc : float or array_like
        The law's state before the sample (scaled units).
    r, y : float or array_like
        Reference and filtered output, held over the sample (scaled [1]).
    theta : ndarray, shape (..., 4)
        Estimates ``[a1, a2, b1, b2]`` (scaled).
    V, V_applied : float or array_like
        Commanded and applied voltage of this sample (:func:`control_output`) [V].
    am, bm : tuple of float
        ``(a1m, a2m)`` and ``(b1m, b2m)`` of the reference model [1/s, 1/s^2].
    b1_min, b2_min : float
        Signed floors of ``b1_hat`` and ``b2_hat`` (nonzero, of one sign).
    dt : float
        Sample time [s].
    v_limit : float, optional
        Voltage limit [V] of the conditioning anti-windup; None for none.

    Returns
    -------
    ndarray
        ``xc`` after the sample.

    Examples
    --------
    >>> from polyctl.regulator import kernels as K
    >>> th = np.array([3.0, 2.0, 1.0, 1.0])
    >>> xc = K.control_step(0.0, 1.0, 0.5, th, -0.5, -0.5, (4.0, 4.0), (0.0, 4.0), 0.1, 0.1, 0.01)
    >>> round(float(xc), 6)
    0.034826
    """
    # the law of the sampled regulators (polyctl.compiled._law_state), element by element;
    # z = dt b2_hat/b1_hat > 0 always (dt > 0; b1_min, b2_min nonzero of one sign), and expm1 is
    # accurate down to the smallest z
    vclamp = math.inf if v_limit is None else v_limit
    return _elementwise(
        lambda x, ri, yi, Vi, Vai, a, b, f1, f2, d, c, th: _py_law_state(
            x, ri, yi, th, Vi, Vai, d, a, b, f1, f2, c),
        (xc, r, y, V, V_applied, am[1], bm[1], b1_min, b2_min, dt, vclamp), theta)

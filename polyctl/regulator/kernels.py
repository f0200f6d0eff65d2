"""Plain numeric kernels of the self-tuning regulator.

Each function works on NumPy arrays whose *last* axis is the signal or parameter axis, so the same
code serves one loop (shape ``(4,)``) or a batch of loops (shape ``(B, 4)``). The python-control blocks
(:mod:`polyctl.blocks`), the sampled engine (:mod:`polyctl.engine`) and the digital controller
(:mod:`polyctl.digital`) all call these.

Parameter vector ``theta = [a1, a2, b1, b2]`` of ``(b1 s + b2)/(s^2 + a1 s + a2)``. The estimator runs
on the output scaled by ``y_scale`` [m] (so every signal is of order one), i.e. on
``theta_n = [a1, a2, b1/y_scale, b2/y_scale]``.

Regressor (eq. 18 with ``H_f = 1/Lambda``, ``Lambda = s^2 + l1 s + l2``; no signal differentiated):
``phi = [-s/Lambda y, -1/Lambda y, s/Lambda V, 1/Lambda V]``, ``z = s^2/Lambda y = phi^T theta``.
"""

from __future__ import annotations

import numpy as np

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
    "control_output",
    "control_derivative",
    "control_step",
]

N_THETA = 4
#: Upper-triangle indices of the 4 x 4 covariance, row by row.
TRIU = np.triu_indices(N_THETA)
N_TRI = len(TRIU[0])  # 10


def pack_sym(P: np.ndarray) -> np.ndarray:
    """Upper triangle ``(..., 10)`` of symmetric matrices ``(..., 4, 4)``."""
    return P[..., TRIU[0], TRIU[1]]


def unpack_sym(tri: np.ndarray) -> np.ndarray:
    """Symmetric ``(..., 4, 4)`` matrices from their upper triangles ``(..., 10)``."""
    tri = np.asarray(tri)
    P = np.zeros(tri.shape[:-1] + (N_THETA, N_THETA))
    P[..., TRIU[0], TRIU[1]] = tri
    P[..., TRIU[1], TRIU[0]] = tri
    return P


def filter_derivative(w: np.ndarray, u, l1: float, l2: float) -> np.ndarray:
    """Derivative of the state ``w = [1/Lambda u, s/Lambda u]`` of the regressor filter."""
    w = np.asarray(w)
    out = np.empty(np.broadcast_shapes(w.shape, np.shape(u) + (2,)))
    out[..., 0] = w[..., 1]
    out[..., 1] = u - l2 * w[..., 0] - l1 * w[..., 1]
    return out


_PHI_ORDER = np.array([1, 0, 3, 2])
_PHI_SIGN = np.array([-1.0, -1.0, 1.0, 1.0])


def regressor(w: np.ndarray, y, l1: float, l2: float):
    """``(phi, z)`` from the filter states ``w = [wy0, wy1, wv0, wv1]`` and the filtered output ``y``.

    ``wy = [1/Lambda y, s/Lambda y]`` and ``wv`` likewise for ``V``;
    ``phi = [-s/Lambda y, -1/Lambda y, s/Lambda V, 1/Lambda V]`` and
    ``z = s^2/Lambda y = y - l1 s/Lambda y - l2 /Lambda y``.
    """
    phi = w[..., _PHI_ORDER] * _PHI_SIGN
    z = y - l1 * w[..., 1] - l2 * w[..., 0]
    return phi, z


def project(theta: np.ndarray, dtheta: np.ndarray, lower, upper) -> np.ndarray:
    """Eq. (24): zero the update of each parameter at a bound that would push it outside."""
    block = ((theta >= upper) & (dtheta > 0)) | ((theta <= lower) & (dtheta < 0))
    return np.where(block, 0.0, dtheta)


def dead_zone_factor(e, dead_zone):
    """``q^4 / (1 + q^4)`` with ``q = (e / dead_zone)^2``: a smooth dead zone.

    It is below 0.4% for ``|e| < dead_zone/4``, 1/2 at ``|e| = dead_zone`` and above 99.6% for
    ``|e| > 4 dead_zone``. Updates scaled by it ignore errors within the noise. It is smooth on
    purpose: a hard threshold makes the continuous estimator's right-hand side switch, and the stiff
    solver then steps into an indefinite covariance and diverges.
    A ``dead_zone`` of 0 (an entry of a batch without one) gives the factor 1: no dead zone.
    """
    dz = np.asarray(dead_zone)
    if np.all(dz > 0):
        q = (e / dead_zone) ** 2
        q4 = q * q * q * q
        return q4 / (1.0 + q4)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        q = (e / dz) ** 2
        q4 = q * q * q * q
        f = q4 / (1.0 + q4)
    return np.where(dz > 0, f, 1.0)


def rls_derivative(theta, P, phi, z, beta: float, p_max: float, lower, upper,
                   normalize: bool = True, dead_zone=None):
    """Continuous-time least squares with forgetting, bounded covariance and projection.

    ``e = z - phi^T theta``; ``dtheta/dt = Proj(P phi e / m^2)``;
    ``dP/dt = beta (1 - tr P / p_max)_+ P - P phi phi^T P / m^2`` with ``m^2 = 1 + phi^T phi`` when
    ``normalize`` (else 1). The forgetting stops as ``tr P`` reaches ``p_max``, so ``P`` stays bounded
    when excitation vanishes (no covariance windup). ``dP`` is exactly symmetric when ``P`` is.
    With ``dead_zone`` (scaled units, None or 0 for none) both derivatives are scaled by
    :func:`dead_zone_factor`: errors within the noise leave the estimator as it is, so that noise
    without excitation cannot walk the estimates away.

    Returns ``(dtheta, dP, e)``; ``theta (..., 4)``, ``P (..., 4, 4)``, ``phi (..., 4)``.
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


def rls_step(theta, P, phi, z, dt: float, beta: float, p_max: float, lower, upper,
             normalize: bool = True, dead_zone=None):
    """One sample of length ``dt`` [s] of the estimator of :func:`rls_derivative` (sampled form).

    The gradient and covariance terms are divided by ``m^2 + dt phi^T P phi`` instead of ``m^2``:
    this is the exact update of the information matrix ``P^-1 += dt phi phi^T / m^2``
    (Sherman-Morrison), so ``P`` stays positive definite and the step stable for any ``P`` and
    ``dt``, and it equals the continuous law to first order in ``dt``. The estimates are then clipped
    to ``[lower, upper]``, which for a step is exactly the projection of eq. (24). ``P`` stays exactly
    symmetric. With ``dead_zone`` the step is shortened by :func:`dead_zone_factor` (estimates and
    covariance are left as they are while ``|e| <= dead_zone``; see :func:`rls_derivative`).
    Returns ``(theta, P, e)``.
    """
    e = z - (phi * theta).sum(axis=-1)
    m2 = 1.0 + (phi * phi).sum(axis=-1) if normalize else np.ones_like(e)
    Pphi = (P @ phi[..., None])[..., 0]
    den = m2 + dt * (phi * Pphi).sum(axis=-1)
    th = np.minimum(np.maximum(theta + Pphi * (dt * e / den)[..., None], lower), upper)
    tr = P[..., 0, 0] + P[..., 1, 1] + P[..., 2, 2] + P[..., 3, 3]
    forget = 1.0 + dt * beta * np.maximum(1.0 - tr / p_max, 0.0)
    Pn = forget[..., None, None] * P - (Pphi[..., :, None] * Pphi[..., None, :]) * (dt / den)[..., None, None]
    if dead_zone is not None:  # a convex blend: bounds and positive definiteness are kept
        f = dead_zone_factor(e, dead_zone)
        th = theta + f[..., None] * (th - theta)
        Pn = P + f[..., None, None] * (Pn - P)
    return th, Pn, e


def signed_floor(x, floor):
    """``x`` kept at least ``|floor|`` away from zero on the side of ``floor`` (``floor != 0``).

    ``max(x, floor)`` for ``floor > 0`` and ``min(x, floor)`` for ``floor < 0``, written as
    ``s max(s x, s floor)`` with ``s = sign(floor)``: multiplying by ``s = 1`` is exact, so for a
    positive floor the result is bit for bit ``max(x, floor)``. Any array shapes that broadcast.
    """
    s = np.sign(floor)
    return s * np.maximum(s * x, s * floor)


def control_output(xc, r, y, theta, am, bm, b1_min: float, v_limit=None):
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
    Returns ``(V_unsaturated, V_applied)``.
    """
    a1h = theta[..., 0]
    b1h = signed_floor(theta[..., 2], b1_min)
    u1 = bm[0] * r - (am[0] - a1h) * y
    V = (xc + u1) / b1h
    Va = V if v_limit is None else np.minimum(np.maximum(V, -v_limit), v_limit)
    return V, Va


#: Rate [1/s] of the continuous back-calculation anti-windup (tracking time 20 ms).
ANTI_WINDUP_RATE = 50.0


def control_derivative(r, y, theta, V_applied, am, bm, b2_min: float, V=None, b1_min=None,
                       aw_rate: float = ANTI_WINDUP_RATE):
    """``dxc/dt = b2m r - (a2m - a2_hat) y - b2_hat V_applied``.

    Driving the state with the *applied* voltage is the observer form of anti-windup; at the limit,
    though, ``xc`` is a pure integrator of the unmet demand. Passing the commanded ``V`` (and
    ``b1_min``) adds back-calculation: ``- aw_rate (V - V_applied) b1_hat`` pulls ``xc`` towards the
    state whose command is exactly at the limit (``V = (xc + u1)/b1_hat``), smoothly, so a stiff
    solver is not faced with a switching right-hand side. :func:`control_step` is its sampled limit.
    ``b2_hat`` and ``b1_hat`` are floored as in :func:`control_output` (:func:`signed_floor`,
    ``b2_min`` of the sign of ``b1_min``).
    """
    a2h = theta[..., 1]
    b2h = signed_floor(theta[..., 3], b2_min)
    d = bm[1] * r - (am[1] - a2h) * y - b2h * V_applied
    if V is not None:
        d = d - aw_rate * (V - V_applied) * signed_floor(theta[..., 2], b1_min)
    return d


def control_step(xc, r, y, theta, V, V_applied, am, bm, b1_min: float, b2_min: float, dt: float,
                 v_limit=None):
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
    """
    # z > 0 always (dt > 0; b1_min, b2_min nonzero of one sign), and expm1 is accurate down to
    # the smallest z
    z = dt * signed_floor(theta[..., 3], b2_min) / signed_floor(theta[..., 2], b1_min)
    length = -np.expm1(-z) / z * dt
    free = np.equal(V, V_applied)
    limited = not free.all()
    if limited:
        length = np.where(free, length, dt)
    xn = xc + length * control_derivative(r, y, theta, V_applied, am, bm, b2_min)
    if v_limit is not None and limited:
        b1 = signed_floor(theta[..., 2], b1_min)
        u1 = V * b1 - xc          # V = (xc + u1) / b1: |V| <= v_limit <=> |xc + u1| <= v_limit |b1|
        lim = v_limit * np.abs(b1)
        xn = np.where(free, xn, np.minimum(np.maximum(xn, -lim - u1), lim - u1))
    return xn

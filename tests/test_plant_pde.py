"""The modal plant against an independent finite-volume solution of the diffusion PDE, with D, R,
C and Cm all varying in time (the modal form claims to be exact there, not just for constant
parameters)."""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.integrate import solve_ivp

import polyctl as pc
from polyctl.model.plant import _ScheduledRHS

P = pc.ActuatorParams.paper()
T = np.linspace(0.0, 12.0, 241)


def factors(t):
    return {"D": 1.0 if t < 2 else 0.5 + 0.3 * np.sin(1.3 * t),
            "R": 1.0 + 0.5 * np.sin(0.7 * t),
            "C": 1.0 - 0.3 * np.sin(0.4 * t) ** 2,
            "Cm": 1.0 + 0.2 * np.sin(0.9 * t)}


def params(t):
    return P.scaled(**factors(t))


def voltage(t):
    return 0.5 * np.sin(1.1 * t) + 0.3


def pde_displacement(n_cells: int) -> np.ndarray:
    """Cell-centred finite volumes in 0 < x < h: concentration c (per unit area and F), the
    double-layer charge Q_C with c(0) = Q_C / delta (C v_C = Q_C), zero flux at x = h;
    y = Cm (Q_C + integral of c)."""
    dx = P.h / n_cells

    def rhs(t, x):
        q = params(t)
        qc, c = x[0], x[1:]
        current = (voltage(t) - qc / q.C) / q.R
        flux = np.empty(n_cells + 1)
        flux[0] = q.D * (qc / P.delta - c[0]) / (dx / 2)
        flux[1:n_cells] = q.D * (c[:-1] - c[1:]) / dx
        flux[n_cells] = 0.0
        return np.concatenate(([current - flux[0]], (flux[:-1] - flux[1:]) / dx))

    jac = sp.diags([1.0, 1.0, 1.0], [-1, 0, 1], shape=(n_cells + 1, n_cells + 1)).tolil()
    jac[0, :3] = 1
    jac[:3, 0] = 1
    atol = 1e-16 * np.r_[1.0, np.full(n_cells, 1.0 / P.delta)]
    sol = solve_ivp(rhs, (T[0], T[-1]), np.zeros(n_cells + 1), method="BDF", t_eval=T,
                    rtol=1e-10, atol=atol, jac_sparsity=jac.tocsr())
    assert sol.success
    return np.array([params(t).Cm * (sol.y[0, i] + sol.y[1:, i].sum() * dx)
                     for i, t in enumerate(T)])


@pytest.fixture(scope="module")
def modal():
    rhs = _ScheduledRHS(P, params, 200, True)
    sol = solve_ivp(lambda t, x: rhs.updfcn(t, x, [voltage(t)], None), (T[0], T[-1]),
                    np.zeros(201), method="BDF", t_eval=T, rtol=1e-11, atol=1e-14)
    assert sol.success
    return np.array([rhs.outfcn(t, sol.y[:, i], [voltage(t)], None)[0] for i, t in enumerate(T)])


def test_modal_plant_is_exact_under_time_varying_parameters(modal):
    errs = {}
    for n in (100, 200):
        y = pde_displacement(n)
        errs[n] = np.max(np.abs(modal - y)) / np.max(np.abs(y))
    # the finite-volume scheme is second order in its cell size: measured 4.3e-5 at 100 cells
    # (3.1e-7 at 1200); 200 modes are converged far beyond that (error ~ n_modes^-3 < 1e-7)
    assert errs[100] < 1e-4
    # halving the cells divides the difference by ~4, so what remains is the PDE solver's own
    # error, not a modelling difference of the modal form
    assert errs[200] < errs[100] / 3

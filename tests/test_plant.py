"""Tests of polyctl.plant: the modal plant against the exact model and hand algebra."""

import control as ct
import numpy as np
import pytest

import polyctl as pc
from polyctl.model.plant import remainder_fraction

BAND = np.logspace(-2, 2, 200)  # 0.01-100 rad/s


def rel_err(sys, p, w=BAND):
    exact = pc.displacement_response(p, 1j * w)
    return np.max(np.abs(np.ravel(sys(1j * w)) / exact - 1.0))


def hand_dc(p):
    return p.Cm * p.C * (1.0 + p.h / p.delta)


@pytest.mark.parametrize("n_modes", [1, 3, 40])
def test_modal_dc_gain_exact_with_remainder(table1, n_modes):
    sys = pc.modal_plant(table1, n_modes)
    assert sys.nstates == n_modes + 1
    # rel 1e-12: -C A^-1 B of a well-scaled (states ~1 V) system, a few digits lost to the
    # remainder's cancellation 1 - (8/pi^2) sum 1/(2n+1)^2
    assert float(np.real(ct.dcgain(sys))) == pytest.approx(hand_dc(table1), rel=1e-12)


def test_modal_dc_gain_without_remainder(table1):
    sys = pc.modal_plant(table1, 2, remainder=False)
    hd = table1.h / table1.delta
    expected = table1.Cm * table1.C * (1 + hd * 8 / np.pi**2 * (1 + 1 / 9))
    assert float(np.real(ct.dcgain(sys))) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("n_modes", [1, 2, 3])
def test_plain_truncation_equals_series_model(table1, n_modes):
    """Without the remainder the modal plant is the N-term series model (two constructions)."""
    sys = pc.modal_plant(table1, n_modes, remainder=False)
    G = pc.series_tf(table1, n_modes)
    w = np.logspace(-3, 4, 50)
    # rel 1e-9: state-space solve against polynomial evaluation with coefficients over 10 decades
    np.testing.assert_allclose(np.ravel(sys(1j * w)), np.ravel(G(1j * w)), rtol=1e-9)


def test_remainder_fraction_hand_values():
    # r = (h/delta)(1 - (8/pi^2) sum_{n<N} 1/(2n+1)^2)
    assert remainder_fraction(1200.0, 1) == pytest.approx(1200 * (1 - 8 / np.pi**2), rel=1e-13)
    assert remainder_fraction(1200.0, 2) == pytest.approx(1200 * (1 - 80 / (9 * np.pi**2)),
                                                          rel=1e-12)
    # tail sum_{n>=N} 1/(2n+1)^2 ~ 1/(4N): r ~ (h/delta) 2/(pi^2 N) for large N (rel O(1/N^2))
    assert remainder_fraction(1.0, 1000) == pytest.approx(2 / (np.pi**2 * 1000), rel=1e-5)


def test_observed_convergence_orders(table1):
    """Error over 0.01-100 rad/s as n_modes doubles: order 3 with the remainder, 1 without.

    With the remainder each truncated mode is off by k s / (p_n (s + p_n)) ~ n^-4, whose tail sum
    is ~N^-3; without it the tail of k/p_n ~ n^-2 sums to ~N^-1. Measured on Table 1 for N = 10, 20,
    40, 80: orders 2.97, 3.00, 3.00 (remainder) and 1.15, 1.08, 1.04 (plain).
    """
    ns = [10, 20, 40, 80]
    e_rem = np.array([rel_err(pc.modal_plant(table1, n), table1) for n in ns])
    e_plain = np.array([rel_err(pc.modal_plant(table1, n, remainder=False), table1) for n in ns])
    ord_rem = np.log2(e_rem[:-1] / e_rem[1:])
    ord_plain = np.log2(e_plain[:-1] / e_plain[1:])
    # bounds: the asymptotic order +- 0.3, enough for the pre-asymptotic first doubling
    assert np.all((ord_rem > 2.7) & (ord_rem < 3.3)), ord_rem
    assert np.all((ord_plain > 0.8) & (ord_plain < 1.3)), ord_plain
    # and the remainder wins by orders of magnitude: 80 modes, 2.4e-5 against 1.0e-2 (measured)
    assert e_rem[-1] < 1e-4 < 1e-3 < e_plain[-1]


def test_mode_count_for_accuracy(table1):
    n = pc.model.plant.mode_count_for_accuracy(table1, 1e-2)
    assert rel_err(pc.modal_plant(table1, n), table1) < 1e-2
    assert rel_err(pc.modal_plant(table1, n - 1), table1) >= 1e-2
    with pytest.raises(ValueError, match="rel_tol"):
        pc.model.plant.mode_count_for_accuracy(table1, 1e-12, max_modes=5)


def test_with_current_output(table1):
    sys = pc.modal_plant(table1, 200, with_current=True)
    assert sys.output_labels == ["y", "I"] and sys.input_labels == ["V"]
    assert sys.state_labels[:2] == ["Q_C", "q0"]
    w = np.array([0.01, 1.0, 100.0])
    resp = sys(1j * w)
    # 200 modes with remainder: error ~ 1.2e-2 (200/10)^-3 ~ 1.5e-6 on y (measured order 3);
    # the current I = s Q/V has the same relative error. Tolerance 1e-5.
    np.testing.assert_allclose(resp[0, 0], pc.displacement_response(table1, 1j * w), rtol=1e-5)
    np.testing.assert_allclose(resp[1, 0], pc.admittance_response(table1, 1j * w), rtol=1e-5)


def test_modal_matrices_structure(table1):
    p = table1
    m = pc.model.plant.modal_matrices(p, 3)
    poles = [np.pi**2 * (2 * n + 1) ** 2 * p.D / (4 * p.h**2) for n in range(3)]
    np.testing.assert_allclose(np.diag(m.A)[1:], -np.array(poles), rtol=1e-14)
    np.testing.assert_allclose(m.A[1:, 0], 2 * p.D / (p.h * p.delta), rtol=1e-14)
    assert m.charge_scale == p.C
    # charge balance: y is Cm times the total charge (1 + r) Q_C + sum q_n, states in units of C
    np.testing.assert_allclose(m.Cy[0, 1:], p.Cm * p.C, rtol=1e-15)


def test_validation(table1):
    with pytest.raises(ValueError, match="n_modes"):
        pc.modal_plant(table1, 0)
    with pytest.raises(TypeError, match="n_modes"):
        pc.modal_plant(table1, 2.5)
    with pytest.raises(TypeError, match="p must be"):
        pc.modal_plant("table1")


# -- scheduled plant ------------------------------------------------------------------------------
def _rhs_check(nl, lin, rng, scale=1.0):
    for _ in range(5):
        x = rng.standard_normal(lin.nstates) * scale
        u = rng.standard_normal(1)
        ref = lin.A @ x + lin.B @ u
        # rel 1e-12 of the largest term: the same sums in a different order
        atol = 1e-12 * (np.max(np.abs(lin.A) * np.abs(x)) + np.max(np.abs(lin.B)) * abs(u[0]))
        np.testing.assert_allclose(nl.dynamics(0.0, x, u), ref, rtol=0, atol=atol)
        yref = lin.C @ x + lin.D @ u
        np.testing.assert_allclose(nl.output(0.0, x, u), yref, rtol=1e-12,
                                   atol=1e-15 * np.max(np.abs(yref)))


def test_scheduled_constant_matches_modal_rhs(table1):
    nl = pc.scheduled_plant(table1, lambda t: table1, n_modes=12)
    lin = pc.modal_plant(table1, 12, with_current=True)
    assert nl.state_labels == lin.state_labels
    assert nl.output_labels == ["y", "I"] and nl.input_labels == ["V"]
    _rhs_check(nl, lin, np.random.default_rng(1))
    # schedule=None is the nominal plant
    _rhs_check(pc.scheduled_plant(table1, None, n_modes=12), lin, np.random.default_rng(2))


def test_scheduled_changed_D_matches_modal_of_changed_params(table1):
    """A schedule with changed D, R, Cm equals the modal plant of those parameters (same units)."""
    q = table1.scaled(D=0.8, R=1.5, Cm=1.1)
    nl = pc.scheduled_plant(table1, lambda t: table1 if t < 1.0 else q, n_modes=8)
    m = pc.model.plant.modal_matrices(q, 8, charge_scale=table1.C)
    rng = np.random.default_rng(3)
    for _ in range(3):
        x, u = rng.standard_normal(9), rng.standard_normal(1)
        ref = m.A @ x + m.B @ u
        atol = 1e-12 * np.max(np.abs(m.A) * np.abs(x))
        np.testing.assert_allclose(nl.dynamics(2.0, x, u), ref, rtol=0, atol=atol)
        np.testing.assert_allclose(nl.output(2.0, x, u)[0], (m.Cy @ x)[0], rtol=1e-12)


def test_scheduled_constant_simulation_matches_modal(table1):
    n = 10
    nl = pc.scheduled_plant(table1, lambda t: table1, n_modes=n)
    lin = pc.modal_plant(table1, n, with_current=True)
    t = np.linspace(0.0, 5.0, 201)
    u = np.sin(2.0 * t) + 0.5
    res = ct.input_output_response(nl, t, u, solve_ivp_method="BDF",
                                   solve_ivp_kwargs={"rtol": 1e-8, "atol": 1e-10})
    ref = ct.forced_response(lin, t, u)
    y, yref = res.outputs[0], ref.outputs[0]
    # BDF at rtol 1e-8 against the exact (matrix exponential, first-order hold) solution; the
    # linear interpolation of u between samples in forced_response matches the nonlinear solver's
    # input interpolation. 1e-6 of the signal scale (1 V x dc gain).
    np.testing.assert_allclose(y, yref, rtol=0, atol=1e-6 * table1.dc_gain)


def test_scheduled_rejects_changed_h(table1):
    with pytest.raises(ValueError, match="may not change h"):
        pc.scheduled_plant(table1, lambda t: table1.replace(h=2 * table1.h))
    with pytest.raises(ValueError, match="may not change delta"):
        pc.scheduled_plant(table1, lambda t: table1.replace(delta=2 * table1.delta))
    with pytest.raises(TypeError, match="schedule must be a callable"):
        pc.scheduled_plant(table1, table1)
    with pytest.raises(TypeError, match="schedule"):
        pc.scheduled_plant(table1, lambda t: None)

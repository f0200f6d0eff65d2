"""The estimator and control-law kernels, against independent constructions."""

import control as ct
import numpy as np
import pytest
import scipy.signal as sig

import polyctl as pc
from polyctl.regulator import kernels as K

TRUE = np.array([1.2, 0.5, 0.8, 0.6])  # a1, a2, b1, b2 of a stable 2nd-order test plant


def test_pack_unpack_roundtrip():
    rng = np.random.default_rng(1)
    M = rng.standard_normal((3, 4, 4))
    S = M + np.swapaxes(M, 1, 2)
    back = K.unpack_sym(K.pack_sym(S))
    assert K.N_TRI == 10
    np.testing.assert_array_equal(back, S)


def _filtered_regression(theta_true, l1, l2, t, V):
    """phi, z of the plant (b1 s + b2)/(s^2 + a1 s + a2) driven by V, made with scipy.signal."""
    a1, a2, b1, b2 = theta_true
    y = sig.lsim(([b1, b2], [1, a1, a2]), V, t)[1]
    lam = [1, l1, l2]

    def filt(num, u):
        return sig.lsim((num, lam), u, t)[1]

    phi = np.column_stack([-filt([1, 0], y), -filt([1], y), filt([1, 0], V), filt([1], V)])
    z = filt([1, 0, 0], y)
    return y, phi, z


def test_regression_identity_holds_for_a_second_order_plant():
    # z = phi^T theta exactly for the true theta (up to the lsim discretisation)
    t = np.linspace(0, 20, 4001)
    V = np.sin(0.7 * t) + 0.5 * np.sin(2.3 * t)
    _, phi, z = _filtered_regression(TRUE, 4.0, 4.0, t, V)
    resid = z - phi @ TRUE
    # lsim with linear interpolation on a 5 ms grid: error ~ (w dt)^2 ~ 1e-4 relative
    assert np.max(np.abs(resid)) < 1e-3 * np.max(np.abs(z))


def test_rls_converges_to_true_coefficients_under_persistent_excitation():
    # the sampled estimator, driven by the exact regression of a 2nd-order plant with two sines
    dt = 2e-3
    t = np.arange(0, 60, dt)
    V = np.sin(0.7 * t) + 0.5 * np.sin(2.3 * t)
    _, phi, z = _filtered_regression(TRUE, 4.0, 4.0, t, V)
    theta = np.array([3.0, 2.0, 0.2, 0.2])
    P = 1e4 * np.eye(4)
    lo, up = np.full(4, 0.01), np.full(4, 10.0)
    for k in range(t.size):
        theta, P, _ = K.rls_step(theta, P, phi[k], z[k], dt, 1.0, 1e6, lo, up)
    # the regression is exact to ~1e-4 relative (lsim's interpolation); measured error 3e-5
    np.testing.assert_allclose(theta, TRUE, rtol=1e-3)


def test_continuous_and_sampled_estimators_agree_for_small_steps():
    rng = np.random.default_rng(0)
    theta = np.array([4.0, 1.5, 1.6, 4.5])
    P = np.diag([50.0, 20.0, 30.0, 40.0])
    phi = rng.standard_normal(4) * 0.3
    z = 0.7
    lo, up = np.full(4, 0.1), np.full(4, 100.0)
    dth, dP, e = K.rls_derivative(theta, P, phi, z, 0.5, 1e4, lo, up)
    dt = 1e-7
    th1, P1, e1 = K.rls_step(theta, P, phi, z, dt, 0.5, 1e4, lo, up)
    assert e1 == pytest.approx(e)
    # first-order agreement: the difference is O(dt^2 |P phi|^2) ~ 1e-12 relative
    np.testing.assert_allclose((th1 - theta) / dt, dth, rtol=1e-5)
    np.testing.assert_allclose((P1 - P) / dt, dP, rtol=1e-5, atol=1e-9)


def test_sampled_step_keeps_covariance_positive_definite_for_any_gain():
    # Sherman-Morrison form: stable even when dt * phi^T P phi >> 1 (an Euler step would not be)
    P = 1e6 * np.eye(4)
    theta = np.ones(4)
    phi = np.array([1.0, -2.0, 0.5, 3.0])
    for _ in range(50):
        theta, P, _ = K.rls_step(theta, P, phi, 1.0, 0.1, 0.0, 1e7, np.full(4, -1e9),
                                 np.full(4, 1e9))
        assert np.all(np.linalg.eigvalsh(P) > 0)
    np.testing.assert_array_equal(P, P.T)  # exactly symmetric


def test_forgetting_stops_at_the_covariance_bound():
    # no excitation: dP/dt = beta (1 - tr P / p_max) P -> tr P rises to p_max and stays
    P = np.eye(4)
    theta = np.ones(4)
    for _ in range(20000):
        theta, P, _ = K.rls_step(theta, P, np.zeros(4), 0.0, 0.01, 1.0, 40.0, 0.0, 10.0)
    tr = np.trace(P)
    assert tr <= 40.0 * (1 + 1e-9)
    assert tr > 39.0  # approached within 2.5% after 200 s at beta = 1/s


def test_projection_blocks_outward_updates_only():
    theta = np.array([1.0, 5.0, 2.0, 3.0])
    lower = np.array([1.0, 0.5, 0.5, 0.5])
    upper = np.array([10.0, 5.0, 10.0, 10.0])
    d = np.array([-1.0, 1.0, -1.0, 1.0])
    out = K.project(theta, d, lower, upper)
    np.testing.assert_array_equal(out, [0.0, 0.0, -1.0, 1.0])
    out = K.project(theta, -d, lower, upper)
    np.testing.assert_array_equal(out, [1.0, -1.0, 1.0, -1.0])


def test_sampled_estimates_never_leave_their_bounds():
    rng = np.random.default_rng(3)
    lo, up = np.array([1.0, 0.5, 0.1, 0.1]), np.array([2.0, 1.0, 0.3, 0.3])
    theta = np.array([1.5, 0.7, 0.2, 0.2])
    P = 1e3 * np.eye(4)
    for _ in range(2000):
        phi = rng.standard_normal(4)
        theta, P, _ = K.rls_step(theta, P, phi, 10 * rng.standard_normal(), 0.05, 0.5, 1e4, lo, up)
        assert np.all(theta >= lo) and np.all(theta <= up)


def test_batched_kernels_equal_single_calls():
    rng = np.random.default_rng(5)
    B = 5
    theta = rng.uniform(0.5, 2, (B, 4))
    P = np.array([np.diag(rng.uniform(1, 10, 4)) for _ in range(B)])
    phi = rng.standard_normal((B, 4))
    z = rng.standard_normal(B)
    lo, up = np.full(4, 0.1), np.full(4, 5.0)
    th_b, P_b, e_b = K.rls_step(theta, P, phi, z, 0.01, 0.5, 100.0, lo, up)
    for b in range(B):
        th, Pb, e = K.rls_step(theta[b], P[b], phi[b], z[b], 0.01, 0.5, 100.0, lo, up)
        np.testing.assert_array_equal(th, th_b[b])
        np.testing.assert_array_equal(Pb, P_b[b])
        assert e == e_b[b]


def test_control_law_is_defined_for_zero_estimates():
    # the first fixed-point pass of interconnect evaluates outputs with all-zero inputs
    V, Va = K.control_output(0.0, 0.0, 0.0, np.zeros(4), (3.0, 2.25), (0.0, 2.25), 1e-3, 1.0)
    assert np.isfinite(V) and np.isfinite(Va)


def test_control_law_saturates_and_reports_the_command():
    V, Va = K.control_output(10.0, 0.0, 0.0, np.array([1, 1, 1, 1.0]), (3.0, 2.25), (0.0, 2.25),
                             1e-3, 0.5)
    assert V == pytest.approx(10.0) and Va == pytest.approx(0.5)


def test_model_following_is_exact_on_a_matched_plant():
    # plant = (b1 s + b2)/(s^2 + a1 s + a2) with the controller's own estimates: y = G_m r
    st = pc.STRSettings(theta0=TRUE, lower=TRUE / 10, upper=TRUE * 10, y_scale=1.0)
    plant = ct.tf([TRUE[2], TRUE[3]], [1, TRUE[0], TRUE[1]], inputs="V", outputs="y_f",
                  name="plant")
    ctrl = pc.regulator.blocks.controller_block(st, "fixed")
    loop = ct.interconnect([plant, ctrl], inplist=["r"], inputs=["r"], outlist=["plant.y_f"],
                           outputs=["y"], ignore_outputs=["controller.V_cmd"])
    t = np.linspace(0, 15, 1501)
    r = np.sin(0.8 * t) + 0.3 * np.sin(2.1 * t)
    y = ct.input_output_response(loop, t, r, solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-12}
                                 ).outputs
    ym = ct.forced_response(st.reference_model, t, r).outputs
    # solver tolerance 1e-10 and linear input interpolation (the same in both): ~1e-6 of the peak
    assert np.max(np.abs(y - ym)) < 1e-5 * np.max(np.abs(ym))


def test_clamp_anti_windup_holds_the_command_at_the_limit():
    # V = (xc + u1)/b1: after a limited sample the new state commands exactly the limit for the
    # same u1, instead of integrating the unmet demand
    theta = np.array([4.0, 1.5, 1.6, 4.5])
    am, bm = (3.0, 2.25), (0.0, 2.25)
    xc, r, y = 5.0, 5.0, 0.0  # demand b2m r = 11.25 > b2_hat Va = 4.5: unmet
    V, Va = K.control_output(xc, r, y, theta, am, bm, 1e-3, 1.0)
    assert V > 1.0 and Va == 1.0
    xn = K.control_step(xc, r, y, theta, V, Va, am, bm, 1e-3, 1e-3, 0.01, v_limit=1.0)
    Vn, _ = K.control_output(xn, r, y, theta, am, bm, 1e-3, None)
    assert Vn == pytest.approx(1.0, rel=1e-12)
    # without the clamp the state keeps integrating: the command moves further out
    xa = K.control_step(xc, r, y, theta, V, Va, am, bm, 1e-3, 1e-3, 0.01)
    assert K.control_output(xa, r, y, theta, am, bm, 1e-3, None)[0] > V


def test_back_calculation_pulls_the_state_towards_the_limit():
    theta = np.array([4.0, 1.5, 1.6, 4.5])
    args = (1.0, 0.0, theta)
    plain = K.control_derivative(*args, 1.0, (3.0, 2.25), (0.0, 2.25), 1e-3)
    aw = K.control_derivative(*args, 1.0, (3.0, 2.25), (0.0, 2.25), 1e-3, V=3.0, b1_min=1e-3)
    # - rate (V - Va) b1 = -50 * 2 * 1.6
    assert aw - plain == pytest.approx(-K.ANTI_WINDUP_RATE * 2.0 * 1.6)


def test_signed_floor_is_max_for_a_positive_floor_bit_for_bit():
    rng = np.random.default_rng(7)
    x = rng.standard_normal(1000) * 10.0 ** rng.uniform(-12, 3, 1000)
    for floor in (1e-9, 0.0746, 3.0):
        np.testing.assert_array_equal(K.signed_floor(x, floor), np.maximum(x, floor))
    np.testing.assert_array_equal(K.signed_floor(x, -0.5), np.minimum(x, -0.5))
    # batched floors, one per loop
    out = K.signed_floor(np.array([0.0, 0.0]), np.array([0.2, -0.3]))
    np.testing.assert_array_equal(out, [0.2, -0.3])


def test_law_with_a_negative_b1_mirrors_the_positive_one():
    # b -> -b maps the law onto itself with V -> -V and the same state xc: B_hat V is unchanged
    theta = np.array([4.0, 1.5, 1.6, 4.5])
    mirror = theta * [1, 1, -1, -1]
    am, bm = (3.0, 2.25), (0.0, 2.25)
    V, Va = K.control_output(5.0, 5.0, 0.3, theta, am, bm, 1e-3, 1.0)
    Vn, Van = K.control_output(5.0, 5.0, 0.3, mirror, am, bm, -1e-3, 1.0)
    assert (Vn, Van) == (-V, -Va)
    d = K.control_derivative(5.0, 0.3, theta, Va, am, bm, 1e-3, V=V, b1_min=1e-3)
    dn = K.control_derivative(5.0, 0.3, mirror, Van, am, bm, -1e-3, V=Vn, b1_min=-1e-3)
    assert dn == d  # the same products, two signs flipped in each: exact
    # the clamp anti-windup holds the command at the limit whatever the sign of b1
    xn = K.control_step(5.0, 5.0, 0.3, mirror, Vn, Van, am, bm, -1e-3, -1e-3, 0.01, v_limit=1.0)
    assert Vn < -1.0 and Van == -1.0  # limited
    assert K.control_output(xn, 5.0, 0.3, mirror, am, bm, -1e-3)[0] == pytest.approx(-1.0,
                                                                                      rel=1e-12)
    assert xn == K.control_step(5.0, 5.0, 0.3, theta, V, Va, am, bm, 1e-3, 1e-3, 0.01,
                                v_limit=1.0)
    # an estimate of the wrong sign is held at the floor: the law stays defined
    Vz, _ = K.control_output(1.0, 0.0, 0.0, np.array([0.0, 0.0, 0.5, 0.5]), am, bm, -0.25)
    assert Vz == pytest.approx(-4.0)

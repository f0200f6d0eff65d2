"""Blocks, wiring of the closed loop, and the paper scenario's measured outcome."""

import control as ct
import numpy as np
import pytest

import polyctl as pc
from polyctl.regulator import blocks


@pytest.fixture(scope="module")
def paper_runs():
    sc = pc.scenarios.paper()
    return {c: pc.simulate(sc, c) for c in ("str", "fixed", "oracle")}


def test_blocks_have_named_signals(table1):
    st = pc.STRSettings.default(table1)
    est = pc.regulator.blocks.estimator_block(st)
    assert est.input_labels == ["y_f", "V"]
    assert est.output_labels == ["a1_hat", "a2_hat", "b1_hat", "b2_hat", "e"]
    assert est.nstates == 4 + 4 + 10  # filters, estimates, upper triangle of P
    ctrl = pc.regulator.blocks.controller_block(st, "str")
    assert ctrl.input_labels == ["r", "y_f", "a1_hat", "a2_hat", "b1_hat", "b2_hat"]
    assert ctrl.output_labels == ["V", "V_cmd"]
    assert pc.regulator.blocks.sensor_block(st).output_labels == ["y_f"]
    assert pc.regulator.blocks.reference_block(st).output_labels == ["y_model"]


def test_blocks_survive_the_all_zero_first_pass(table1):
    st = pc.STRSettings.default(table1)
    ctrl = pc.regulator.blocks.controller_block(st, "str")
    out = ctrl.output(0.0, [0.0], np.zeros(6))
    assert np.all(np.isfinite(out))
    est = pc.regulator.blocks.estimator_block(st)
    x0 = blocks.estimator_initial_state(st)
    out = est.output(0.0, x0, [0.0, 0.0])
    np.testing.assert_allclose(out[:4], st.theta0, rtol=1e-12)  # scaled and back


def test_estimator_block_derivative_matches_kernel(table1):
    st = pc.STRSettings.default(table1)
    est = pc.regulator.blocks.estimator_block(st)
    rng = np.random.default_rng(2)
    x = blocks.estimator_initial_state(st)
    x[:4] = rng.standard_normal(4) * 0.1
    u = [3e-5, 0.2]
    l1, l2 = st.filter_coefficients
    x[4:8] = rng.standard_normal(4) * 0.01  # estimates off theta0
    x[8:] = pc.regulator.kernels.pack_sym(np.diag(rng.uniform(-10.0, 10.0, 4)))  # P off P0
    dx = est._rhs(0.0, x, np.array(u))
    phi, z = pc.regulator.kernels.regressor(x[:4], u[0] / st.y_scale, l1, l2)
    # the states hold deviations from theta0 and P0
    theta = st.scaled(st.theta0) + x[4:8]
    P = pc.regulator.kernels.unpack_sym(x[8:]) + st.p0 * np.eye(4)
    np.testing.assert_array_equal(blocks.estimator_covariance(x, st), P)
    dth, dP, _ = pc.regulator.kernels.rls_derivative(theta, P, phi, z, st.beta, st.p_max,
                                                     st.scaled(st.lower), st.scaled(st.upper))
    # the same arithmetic on the same numbers: equal to rounding
    np.testing.assert_allclose(dx[4:8], dth, rtol=1e-12)
    np.testing.assert_allclose(dx[8:], pc.regulator.kernels.pack_sym(dP), rtol=1e-12)


def test_closed_loop_is_wired_by_name():
    loop = pc.closed_loop(pc.scenarios.paper(), "str")
    assert isinstance(loop, ct.InterconnectedSystem)
    assert loop.input_labels == ["r", "noise"]
    for name in ("y", "y_model", "y_f", "V", "a1_hat", "b2_hat", "e"):
        assert name in loop.output_labels
    fixed = pc.closed_loop(pc.scenarios.paper(), "fixed")
    assert "a1_hat" not in fixed.output_labels


def test_unknown_controller_and_engine_are_refused():
    sc = pc.scenarios.paper(t_end=1.0)
    with pytest.raises(ValueError, match="valid"):
        pc.simulate(sc, "pid")
    with pytest.raises(ValueError, match="valid"):
        pc.simulate(sc, "str", engine="rk4")


def test_result_arrays_share_one_length(paper_runs):
    res = paper_runs["str"]
    n = res.time.size
    for a in (res.r, res.y, res.y_model, res.V, res.y_measured):
        assert a.shape == (n,)
    assert res.theta.shape == (4, n)
    assert isinstance(res.reference_model, ct.TransferFunction)
    assert all(isinstance(v, float) for v in res.metrics.values())


def test_reference_model_output_is_g_m_applied_to_r(paper_runs):
    res = paper_runs["fixed"]
    ym = ct.forced_response(res.reference_model, res.time, res.r).outputs
    # both are exact for a linearly interpolated r: agreement to rounding
    np.testing.assert_allclose(res.y_model, ym, atol=1e-12 * np.max(np.abs(ym)))


def test_fixed_controller_keeps_nominal_estimates(paper_runs, table1):
    res = paper_runs["fixed"]
    np.testing.assert_allclose(res.theta, np.repeat(
        pc.model.reduction.reduced_coefficients_numeric(table1, "paper")[:, None], res.time.size, axis=1))


def test_str_on_the_paper_scenario(paper_runs):
    s, f = paper_runs["str"].metrics, paper_runs["fixed"].metrics
    # target: below 5% of the reference amplitude after the change (measured 1.39%)
    assert s["rms_err_after_rel"] < 0.05
    assert s["theta_within_bounds"] == 1.0
    assert s["finite"] == 1.0
    # the STR beats the fixed law both before and after the change; measured ratios 0.35 and
    # 0.53 (not the paper's "at most half" after the change: see README); 0.65 leaves a margin
    # for the sampled engine's 0.2% discretisation difference
    assert s["rms_err_after"] < 0.65 * f["rms_err_after"]
    assert s["rms_err_before"] < 0.5 * f["rms_err_before"]
    assert s["max_abs_V"] < 1.0  # within what the actuators tolerate


def test_estimates_move_after_the_change(paper_runs):
    res = paper_runs["str"]
    k10 = np.searchsorted(res.time, 10.0)
    # a2 tracks the slower plant: D x 0.8 lowers the true a2 by ~20%; measured -17%
    assert res.theta[1, -1] < 0.9 * res.theta[1, k10]


def test_oracle_tracks_the_true_reduction(paper_runs, table1):
    res = paper_runs["oracle"]
    np.testing.assert_allclose(res.theta[:, -1], pc.model.reduction.reduced_coefficients_numeric(
        table1.scaled(D=0.8), "dc"))


@pytest.mark.slow
def test_interconnect_and_sampled_engines_agree():
    sc = pc.scenarios.paper(t_end=15.0)
    a = pc.simulate(sc, "str", engine="interconnect")
    b = pc.simulate(sc, "str")
    yi = np.interp(b.time, a.time, a.y)
    # target: RMS difference below 1% of the reference amplitude (measured 0.29% at dt=10 ms)
    assert np.sqrt(np.mean((b.y - yi) ** 2)) < 0.01 * sc.reference_amplitude


def _absolute_state_estimator(st):
    """The estimator as it was: estimates and covariance stored as they are (not as deviations),
    so that it needs the explicit initial state ``[0, theta0_scaled, triu(P0)]``."""
    K = pc.regulator.kernels
    l1, l2 = st.filter_coefficients
    ys = st.y_scale
    lo, up = st.scaled(st.lower), st.scaled(st.upper)

    def updfcn(t, x, u, params):
        yn = u[0] / ys
        phi, z = K.regressor(x[0:4], yn, l1, l2)
        dth, dP, _ = K.rls_derivative(x[4:8], K.unpack_sym(x[8:]), phi, z, st.beta, st.p_max,
                                      lo, up, st.normalize)
        return np.concatenate([K.filter_derivative(x[0:2], yn, l1, l2),
                               K.filter_derivative(x[2:4], u[1], l1, l2), dth, K.pack_sym(dP)])

    def outfcn(t, x, u, params):
        th = np.clip(x[4:8], lo, up)
        phi, z = K.regressor(x[0:4], u[0] / ys, l1, l2)
        return np.concatenate([th * st.scale_vector, [(z - phi @ th) * ys]])

    x0 = np.concatenate([np.zeros(4), st.scaled(st.theta0), K.pack_sym(st.p0 * np.eye(4))])
    return ct.nlsys(updfcn, outfcn, name="estimator", inputs=["y_f", "V"],
                    outputs=list(blocks.THETA_NAMES) + ["e"], states=18), x0


def test_zero_state_of_the_loop_is_its_initial_state():
    sc = pc.scenarios.paper(t_end=4.0)
    st = sc.str_settings
    loop = pc.closed_loop(sc, "str")
    assert np.array_equal(pc.sim.loops.loop_initial_state(loop, st), np.zeros(loop.nstates))
    t = np.arange(0.0, 4.0 + 1e-9, 0.01)
    U = [sc.reference_samples(t), np.zeros_like(t)]
    opts = dict(solve_ivp_method="BDF", solve_ivp_kwargs={"rtol": 1e-6, "atol": 1e-8})
    new = ct.input_output_response(loop, t, U, **opts)  # no X0
    # the same loop with the old estimator started from the old explicit state
    old_est, x0_est = _absolute_state_estimator(st)
    syslist = [old_est if s.name == "estimator" else s for s in loop.syslist]
    old_loop = ct.interconnect(syslist, inplist=["r", "noise"], inputs=["r", "noise"],
                               outlist=[f"{s}" for s in ("plant.y", "reference_model.y_model",
                                                         "estimator.a1_hat", "estimator.a2_hat",
                                                         "estimator.b1_hat", "estimator.b2_hat")],
                               outputs=["y", "y_model", *blocks.THETA_NAMES],
                               ignore_outputs=["plant.I", "controller.V_cmd", "estimator.e"])
    x0 = np.zeros(old_loop.nstates)
    i = list(old_loop.state_labels).index("estimator_x[0]")
    x0[i:i + 18] = x0_est
    old = ct.input_output_response(old_loop, t, U, x0, **opts)
    y_new, y_old = new.outputs[loop.output_labels.index("y")], old.outputs[0]
    th_new = np.vstack([new.outputs[loop.output_labels.index(n)] for n in blocks.THETA_NAMES])
    th_old = old.outputs[2:6]
    amp = sc.reference_amplitude
    # the two integrate the same equations in shifted states: they differ by the solver's error
    # control (rtol 1e-6 weighs |P| ~ 1e3 differently from |P - P0| ~ 0). Measured: y within
    # 4.6e-7 of the amplitude, estimates within 6.1e-7 relative; bounds with a margin of ~10
    assert np.max(np.abs(y_new - y_old)) < 5e-6 * amp
    np.testing.assert_allclose(th_new, th_old, rtol=1e-5)
    # the trap of the absolute states: the zero state started them at theta = 0, P = 0, the
    # estimates stuck at their lower bounds. Now they start at theta0
    np.testing.assert_allclose(th_new[:, 0], st.theta0, rtol=1e-12)
    assert np.all(th_new[:, -1] > st.lower)

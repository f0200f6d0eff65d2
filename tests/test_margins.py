"""The frozen loop of a run and its margins (polyctl.sim.margins)."""

import control as ct
import matplotlib.pyplot as plt
import numpy as np
import pytest

import polyctl as pc
from polyctl.plotting import margins_plot
from polyctl.regulator.digital import DigitalSTR
from polyctl.sim import margins as M
from polyctl.sim import studies

LAB = {"mechanics": studies.bender_mode(5.0), "sensor": studies.sensor_lag(0.03), "delay": 0.03}


def _replay(res, t):
    """The frozen closed loop driven by the run's reference: (y measured, V)."""
    T = M.frozen_closed_loop(res, t)
    out = ct.forced_response(T, res.time, res.r)
    return out.outputs[0], out.outputs[1]


@pytest.mark.parametrize("controller", ["fixed", "physical_fixed"])
@pytest.mark.parametrize("extra", [{}, LAB], ids=["plain", "mode+sensor+delay"])
def test_frozen_loop_replays_the_digital_engine(controller, extra):
    # digital engine, estimates frozen: the frozen closed loop is the same linear recursion
    # (the plant's exact ZOH, the law's own matrices), so only rounding separates them; over
    # 1000 samples of a loop whose slowest pole is ~0.4 rad/s the rounding stays ~1e-14 of the
    # peak (measured 3e-14); 1e-9 leaves five orders for other machines
    sc = pc.scenarios.paper_nominal(t_end=10.0, **extra)
    res = pc.simulate(sc, controller=controller, engine="digital", supervisor=False)
    y, V = _replay(res, 5.0)
    peak = np.abs(res.V).max()
    assert peak > 0.1
    assert np.max(np.abs(V - res.V)) <= 1e-9 * peak
    if not extra:   # without a sensor the measurement is the displacement
        assert np.max(np.abs(y - res.y)) <= 1e-9 * sc.reference_amplitude


@pytest.mark.parametrize("controller", ["fixed", "physical_fixed"])
def test_frozen_loop_replays_the_continuous_engine(controller):
    # interconnect engine: the same continuous loop integrated by solve_ivp (rtol 1e-6, BDF) and
    # by forced_response (exact ZOH on the 10 ms output grid of a smooth reference: the
    # paper's reference is smooth over a sample except at its steps, where the hold error is
    # ~(dt omega_m)^2 ~ 2e-4 of the step in r, filtered by G_m to ~1e-5 in y); measured 3e-5 of
    # the peak voltage with the sensor and 6th-order Pade delay; 3e-4 bounds both with room
    sc = pc.scenarios.paper_nominal(t_end=10.0, **LAB)
    res = pc.simulate(sc, controller=controller, engine="interconnect")
    L = M.frozen_loop(res, 5.0)
    assert not L.isdtime(strict=True)
    _, V = _replay(res, 5.0)
    assert np.max(np.abs(V - res.V)) <= 3e-4 * np.abs(res.V).max()


def test_the_discrete_str_law_is_the_regulator_step():
    # the frozen STR law at estimates away from the design point against DigitalSTR's own
    # step (NumPy kernels, adapt=False): the same arithmetic in another order, so the
    # difference is rounding, ~1e-15 of |V|; 1e-10 is far above it and far below any real error
    p = pc.ActuatorParams.paper()
    st = pc.STRSettings.default(p)
    theta = st.theta0 * np.array([1.3, 0.7, 1.2, 0.9])
    st = st.replace(theta0=theta, outlier_gate=0.0)
    d = DigitalSTR(p, 0.01, st, adapt=False, backend="numpy", warm_up=False)
    Kc = M._str_law(st, theta, 0.01)
    rng = np.random.default_rng(1)
    r = np.r_[0.0, 1e-4 * rng.standard_normal(300)]
    y = np.r_[0.0, 1e-4 * rng.standard_normal(300)]
    V = np.array([d.step(float(yk), float(rk)) for yk, rk in zip(y, r)])
    out = ct.forced_response(Kc, np.arange(r.size) * 0.01, np.vstack([r, y])).outputs
    assert np.max(np.abs(out - V)) <= 1e-10 * np.abs(V).max()


def test_unstable_where_the_simulation_diverges_stable_where_it_tracks():
    # the physical law at its design estimates (physical_fixed) with a 2 Hz bender mode and
    # with 20 samples of delay diverges in simulation; the fixed STR law tracks both
    for name in ("mode 2 Hz", "delay 20"):
        sc = studies.lab_effects(t_end=16.0, names=[name])[0].scenario
        bad = pc.simulate(sc, controller="physical_fixed", engine="digital", supervisor=False)
        good = pc.simulate(sc, controller="fixed", engine="digital", supervisor=False)
        assert bad.metrics["diverged"] and not good.metrics["diverged"]
        mb = M.loop_margins(M.frozen_loop(bad, 1.0))
        mg = M.loop_margins(M.frozen_loop(good, 1.0))
        assert not mb.stable and mb.gm_db < 0 and mb.disk_margin == 0.0
        assert mg.stable and mg.gm_db > 0 and mg.pm_deg > 0 and mg.disk_margin > 0
        # the frozen loop's instability is the run's: an unstable closed-loop pole
        T = M.frozen_closed_loop(bad, 1.0)
        assert np.max(np.abs(T.poles())) > 1.0


def test_the_gain_margin_is_where_stability_changes():
    # scaling L by the gain margin puts the loop on the boundary: 2% inside stays stable, 2%
    # beyond is unstable (the margin comes from a 100-per-decade grid interpolated by
    # stability_margins: within 0.02 dB = 0.2% of a 400-per-decade grid, far inside 2%)
    res = pc.simulate(pc.scenarios.paper_nominal(t_end=2.0, delay=0.1), controller="fixed",
                      engine="digital", supervisor=False)
    L = M.frozen_loop(res, 1.0)
    m = M.loop_margins(L)
    assert m.stable and np.isfinite(m.gm_db)
    k = 10 ** (m.gm_db / 20)
    assert M.loop_margins(0.98 * k * L).stable
    assert not M.loop_margins(1.02 * k * L).stable
    # the disk margin is control.disk_margins' on the same grid
    w = M._grid(L.dt)
    dm = ct.disk_margins(L, w, skew=0.0, returnall=True)[0]
    assert m.disk_margin == pytest.approx(dm.min(), rel=1e-9)   # rounding of S(jw) only
    assert m.disk_freq == pytest.approx(w[np.argmin(dm)])


def test_the_delay_margin_is_the_delay_that_destabilises():
    # a continuous loop with a phase margin: a Pade delay just below the delay margin keeps it
    # stable, just above destabilises (8th-order Pade: phase error < 1e-6 rad well below the
    # crossover of ~1 rad/s for delays of ~1 s; 3% on either side is far above that)
    L = ct.tf([2.0], [1.0, 1.0]) * ct.tf([1.0], [0.2, 1.0])
    m = M.loop_margins(L)
    assert m.stable and 0 < m.delay_margin < np.inf

    def with_delay(tau):
        return M.loop_margins(L * ct.tf(*ct.pade(tau, 8))).stable

    assert with_delay(0.97 * m.delay_margin) and not with_delay(1.03 * m.delay_margin)


def test_margins_over_a_run_and_the_plot():
    sc = studies.lab_effects(t_end=16.0, names=["mode 3 Hz"])[0].scenario
    res = pc.simulate(sc, controller="physical", engine="digital", supervisor=False)
    s = M.margins(res, [0.0, 8.0, 16.0])
    assert s["time"].tolist() == [0.0, 8.0, 16.0]
    assert set(M.Margins._fields) <= set(s)
    assert s["gm_db"][0] < 0 and not s["stable"][0]      # the design estimates: unstable
    assert 0.0 in s.unstable_times()
    cplt = margins_plot({"physical": s})
    assert [a.get_ylabel() for a in cplt.axes[:, 0]] == [
        "gain margin [dB]", "phase margin [deg]", "disk margin [1]"]
    assert cplt.axes[-1, 0].get_xlabel() == "time of the frozen estimates [s]"
    plt.close(cplt.figure)


def test_the_table_and_bad_input():
    tab = M.margins_table(["fixed", "physical"], t=1.0, names=["ideal", "delay 20"], t_end=16.0)
    assert [(r["scenario"], r["controller"]) for r in tab] == [
        ("ideal", "fixed"), ("ideal", "physical"), ("delay 20", "fixed"),
        ("delay 20", "physical")]
    assert tab.row("ideal", "physical")["stable"] and tab.row("delay 20", "fixed")["stable"]
    assert not tab.row("delay 20", "physical")["stable"]
    assert "unstable" in str(tab) and tab.to_markdown().startswith("| effect |")
    res = pc.simulate(pc.scenarios.paper(t_end=1.0), controller="fixed")
    with pytest.raises(ValueError, match="after the end"):
        M.frozen_loop(res, 2.0)
    with pytest.raises(ValueError, match="t must be"):
        M.frozen_loop(res, -1.0)
    with pytest.raises(ValueError, match="unknown controllers"):
        M.margins_table(["nonsense"])
    with pytest.raises(TypeError, match="L must be"):
        M.loop_margins("L")
    with pytest.raises(ValueError, match="frozen_controller builds"):
        M.frozen_controller(pc.simulate(pc.scenarios.paper(t_end=1.0), controller="oracle"), 0.5)


def test_a_supervised_run_that_fell_back_is_named():
    # the supervisor replaced the physical law by its fixed fallback after a limit cycle: the
    # frozen loop of the law's own estimates is not what ran, and says so
    sc = studies.lab_effects(t_end=16.0, names=["mode 2 Hz"])[0].scenario
    res = pc.simulate(sc, controller="physical", engine="digital")
    fell = [e[0] for e in res.events if e[1] == "fallback"]
    assert fell
    with pytest.warns(UserWarning, match="fallback law ran from"):
        M.frozen_loop(res, fell[0] + 1.0)


@pytest.mark.parametrize("controller", ["fixed", "physical_fixed"])
def test_the_continuous_and_the_sampled_loops_agree_below_the_sample_rate(controller):
    # the same law and plant at the same estimates, continuous (interconnect) and sampled at
    # 10 ms (digital). The sampled plant is the continuous one behind a zero-order hold (a lag
    # of dt/2, magnitude sinc(w dt/2) = 1 - 4e-4 at 10 rad/s); the sampled law holds its
    # inputs over a sample, an O(w dt) departure from the continuous law (measured: 1.6% in
    # magnitude at 10 rad/s, and a phase lag of 26 ms at low frequency for the STR law).
    # So below 10 rad/s the magnitudes agree to the top of the band's w dt / 2 = 5% (measured
    # 1.7% at most, near 2 rad/s and above), and the gain margins (phase
    # crossovers near 2 and 15 rad/s) to well under 1 dB (measured 0.15 and 0.3 dB)
    sc = pc.scenarios.paper_nominal(t_end=1.0, delay=0.05)
    Lc = M.frozen_loop(pc.simulate(sc, controller=controller, engine="interconnect"), 0.0)
    Ld = M.frozen_loop(pc.simulate(sc, controller=controller, engine="digital",
                                   supervisor=False), 0.0)
    w = np.logspace(-2, 1, 31)
    Hc, Hd = M._response(Lc, w), M._response(Ld, w)
    gain = 1.0
    if controller == "physical_fixed":
        # the sampled physical law decays the error by (1 - e^{-lam dt})/dt instead of lam
        # (it matches the integral of the plant equation over a sample): its feedback
        # beta W(0) - alpha lam at DC, W(0) = 1/(1 + kappa), changes by that factor
        st = pc.sim.physical_settings(sc, controller)
        d = -np.expm1(-st.lam * 0.01) / 0.01
        bw = st.beta0 / (1.0 + st.kappa0)
        gain = (bw - st.alpha0 * d) / (bw - st.alpha0 * st.lam)
        # at 0.01 rad/s the O(w dt) departures are ~1e-5 (measured 4e-6 for the STR law)
        assert abs(Hd[0] / Hc[0]) == pytest.approx(abs(gain), rel=1e-4)
    assert np.all(np.abs(np.abs(Hd / gain) / np.abs(Hc) - 1.0) <= 10.0 * 0.01 / 2)
    # the response itself against python-control's own evaluation (rounding of a balanced
    # Schur form against LU solves: ~1e-13 measured)
    assert np.allclose(Hc, np.ravel(Lc(1j * w)), rtol=1e-8)
    assert np.allclose(Hd, np.ravel(Ld(np.exp(1j * w * 0.01))), rtol=1e-6)
    mc, md = M.loop_margins(Lc), M.loop_margins(Ld)
    assert mc.stable and md.stable and abs(mc.gm_db - md.gm_db) < 1.0

"""Monte-Carlo helper: draws, scenarios, reproducibility, the summary and the plot."""

import math

import control as ct
import numpy as np
import pytest

import polyctl as pc
from polyctl import plotting
from polyctl.sim import montecarlo as mc
from polyctl.sim.sweeps import SweepFailure, SweepWarning

P = pc.ActuatorParams.paper()

# A tiny study: 6 draws, 10 s runs, change at 3 s (the "after" window starts at 8 s)
SMALL = dict(n=6, t_end=10.0, change_at=3.0, progress=False)


def test_draws_are_reproducible_and_have_the_requested_spread():
    a = mc.draw_factors(20000, seed=5)
    b = mc.draw_factors(20000, seed=5)
    c = mc.draw_factors(20000, seed=6)
    assert list(a) == ["D", "R", "C", "Cm"]
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
        assert not np.array_equal(a[k], c[k])
        logs = np.log(a[k])
        s = mc.DEFAULT_SPREAD[k]
        # 20000 draws: the standard error of the mean of ln f is s/141, that of its standard
        # deviation s/200; 5 standard errors
        assert abs(np.mean(logs)) < 5 * s / math.sqrt(20000)
        assert np.std(logs) == pytest.approx(s, rel=5 / math.sqrt(2 * 20000))
    u = mc.draw_factors(1000, seed=1, spread={"R": 0.3}, distribution="uniform")
    assert list(u) == ["R"]
    assert 0.7 <= u["R"].min() and u["R"].max() <= 1.3


def test_one_fields_draws_do_not_depend_on_the_others():
    a = mc.draw_factors(50, seed=2, spread={"D": 0.3})
    b = mc.draw_factors(50, seed=2, spread={"D": 0.3, "Cm": 0.1})
    np.testing.assert_array_equal(a["D"], b["D"])


def test_variation_scenarios_place_the_change_as_asked():
    f = {"D": np.array([0.5, 1.5]), "R": np.array([2.0, 1.0])}
    step = mc.variation_scenarios(f, change="step", change_at=4.0, t_end=10.0)
    assert [s.name for s in step] == ["mc0", "mc1"]
    assert step[0].params_at(3.99) == P
    assert step[0].params_at(4.0) == P.scaled(D=0.5, R=2.0)
    assert step[0].change_times == (4.0,)
    drift = mc.variation_scenarios(f, change="drift", change_at=4.0, t_end=10.0)
    assert drift[1].params_at(4.0) == P
    # 1e-12 relative: the drift's linear interpolation in floats
    assert drift[1].params_at(10.0).D == pytest.approx(1.5 * P.D, rel=1e-12)
    assert drift[1].params_at(7.0).D == pytest.approx(1.25 * P.D, rel=1e-12)
    initial = mc.variation_scenarios(f, change="initial", t_end=10.0)
    assert initial[0].params_at(0.0) == P.scaled(D=0.5, R=2.0)
    assert all(s.params == P for s in step + drift + initial)  # the design point


def test_monte_carlo_is_reproducible_with_a_seed():
    a = mc.monte_carlo(seed=3, noise_std=1e-6, **SMALL)
    b = mc.monte_carlo(seed=3, noise_std=1e-6, **SMALL)
    c = mc.monte_carlo(seed=4, noise_std=1e-6, **SMALL)
    assert a.controllers == ["str", "fixed"] and a.n == 6 and not a.failures
    for ctrl in a.controllers:
        for m in ("rms_err_after_rel", "max_err_after_rel", "rms_err_all_rel"):
            np.testing.assert_array_equal(a.metrics[ctrl][m], b.metrics[ctrl][m])
            assert not np.array_equal(a.metrics[ctrl][m], c.metrics[ctrl][m])
    assert a.summary() == b.summary()


def test_results_do_not_depend_on_chunking():
    a = mc.monte_carlo(seed=1, chunk_size=64, **SMALL)
    b = mc.monte_carlo(seed=1, chunk_size=2, **SMALL)
    for ctrl in a.controllers:
        # batches of different sizes: at most rounding of the matrix products (see test_engine)
        np.testing.assert_allclose(a.metrics[ctrl]["rms_err_after_rel"],
                                   b.metrics[ctrl]["rms_err_after_rel"], rtol=1e-12)


def test_metrics_are_those_of_the_individual_runs():
    res = mc.monte_carlo(seed=2, controllers=("str", "fixed", "oracle"), **SMALL)
    factors = mc.draw_factors(6, seed=2)
    scs = mc.variation_scenarios(factors, t_end=10.0, change_at=3.0)
    for i in (0, 5):
        for ctrl in ("str", "oracle"):
            direct = pc.simulate(scs[i], ctrl).metrics["rms_err_after_rel"]
            # batch against single run: rounding only (see test_engine)
            assert res.metrics[ctrl]["rms_err_after_rel"][i] == pytest.approx(direct, rel=1e-10)
    for k in factors:
        np.testing.assert_array_equal(res.factors[k], factors[k])


def test_summary_and_table():
    res = mc.monte_carlo(seed=0, **SMALL)
    s = res.summary()
    for ctrl in ("str", "fixed"):
        v = res.metrics[ctrl]["rms_err_after_rel"]
        st = s[ctrl]["rms_err_after_rel"]
        assert st["median"] == np.median(v) and st["max"] == np.max(v) and st["n_ok"] == 6
        assert st["p90"] == np.percentile(v, 90) and st["mean"] == pytest.approx(np.mean(v))
    a, b = res.metrics["str"], res.metrics["fixed"]
    assert s["wins"]["rms_err_after_rel"] == np.mean(a["rms_err_after_rel"]
                                                    < b["rms_err_after_rel"])
    text = res.table()
    assert "rms_err_after_rel" in text and "str beats fixed" in text and "6 draws" in text
    assert "fixed" in text


def test_failed_runs_are_nan_and_listed(monkeypatch):
    real = mc.sweep

    def flaky(scenarios, controllers, **kw):
        out = real(scenarios, controllers, **kw)
        out["str"][1] = SweepFailure(index=1, controller="str", scenario=scenarios[1],
                                     error="RuntimeError: injected")
        return out

    monkeypatch.setattr(mc, "sweep", flaky)
    with pytest.warns(SweepWarning, match="1 of 12 Monte-Carlo runs failed"):
        res = mc.monte_carlo(seed=0, **SMALL)
    assert np.isnan(res.metrics["str"]["rms_err_after_rel"][1])
    assert np.isfinite(res.metrics["fixed"]["rms_err_after_rel"][1])
    assert res.summary()["str"]["rms_err_after_rel"]["n_ok"] == 5
    assert "1 of 12 runs failed" in res.table() and "injected" in res.table()


def test_plot_draws_an_ecdf_per_controller_and_the_ratio():
    res = mc.monte_carlo(seed=0, controllers=("str", "fixed", "oracle"), **SMALL)
    cplt = plotting.monte_carlo_plot(res)
    assert isinstance(cplt, ct.ControlPlot)
    ax0, ax1 = cplt.axes[0, 0], cplt.axes[0, 1]
    assert len(ax0.get_lines()) == 3
    assert [t.get_text() for t in ax0.get_legend().get_texts()] == ["str", "fixed", "oracle"]
    assert sum(p.get_height() for p in ax1.patches) == 6  # every run in the histogram
    with pytest.raises(ValueError, match="unknown metric"):
        plotting.monte_carlo_plot(res, metric="nope")
    with pytest.raises(TypeError, match="MonteCarloResult"):
        plotting.monte_carlo_plot({"str": {}})


def test_arguments_are_checked():
    with pytest.raises(ValueError, match="distribution"):
        mc.draw_factors(3, distribution="cauchy")
    with pytest.raises(ValueError, match="cannot vary 'h'"):
        mc.draw_factors(3, spread={"h": 0.1})
    with pytest.raises(ValueError, match="< 1"):
        mc.draw_factors(3, spread={"D": 1.2}, distribution="uniform")
    with pytest.raises(TypeError, match="seed"):
        mc.draw_factors(3, seed=1.5)
    with pytest.raises(ValueError, match="change"):
        mc.variation_scenarios({"D": [0.9]}, change="ramp")
    with pytest.raises(ValueError, match="before t_end"):
        mc.variation_scenarios({"D": [0.9]}, change_at=30.0, t_end=30.0)
    with pytest.raises(ValueError, match="same length"):
        mc.variation_scenarios({"D": [0.9], "R": [1.0, 1.1]})

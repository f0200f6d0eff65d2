"""The simulation core: one schedule rule, engines as objects, python-control results, sweeps."""

import pickle
import warnings

import control as ct
import matplotlib
import numpy as np
import pytest

import polyctl as pc
from polyctl.sim import engines
from polyctl.sim.schedules import SCHEDULE_DT, HeldSchedule, LinearDrift, StepChange
from polyctl.sim.sweeps import SweepResults, SweepWarning, metrics_frame

matplotlib.use("Agg")
P = pc.ActuatorParams.paper()


def drifting(t_end=4.0, **kw):
    return pc.Scenario(params=P, t_end=t_end, n_modes=8, name="drift",
                       schedule=LinearDrift(P, 0.5, 3.5, D=0.6, R=1.4, C=0.8, Cm=0.9), **kw)


# -- one rule for sampling a schedule ---------------------------------------------------------------

def test_a_drift_is_held_at_the_middle_of_each_period():
    sc = drifting()
    held = sc.plant_schedule
    assert isinstance(held, HeldSchedule) and held.period == SCHEDULE_DT
    # hold [0.55, 0.60): the parameters at 0.575 s
    # 1e-12 relative: one product and one sum of floats
    assert held(0.551).D == pytest.approx(sc.schedule(0.575).D, rel=1e-12)
    assert held(0.5999).D == held(0.551).D
    assert held(0.6).D != held(0.5999).D


def test_piecewise_constant_schedules_are_used_as_they_are():
    sched = StepChange(P, at=2.0, D=0.8)
    sc = pc.Scenario(params=P, t_end=4.0, schedule=sched)
    assert sc.plant_schedule is sched
    assert pc.Scenario(params=P, t_end=4.0).plant_schedule is None


@pytest.mark.parametrize("controller", ["str", "fixed"])
def test_the_three_engines_see_the_same_plant_at_every_sample(controller):
    sc = drifting()
    runs = {e: pc.simulate(sc, controller, engine=e) for e in ("sampled", "interconnect", "digital")}
    ref = runs["sampled"].plant_params
    assert set(ref) == {"D", "R", "C", "Cm"}
    # the drift really moves the plant over the run
    assert ref["D"][-1] == pytest.approx(0.6 * P.D, rel=1e-3)
    for name, res in runs.items():
        np.testing.assert_array_equal(res.time, runs["sampled"].time)
        for f in ref:
            np.testing.assert_array_equal(res.plant_params[f], ref[f], err_msg=f"{name} {f}")
    # and so does the oracle's design
    orc = pc.simulate(sc, "oracle")
    orc_ic = pc.simulate(sc, "oracle", engine="interconnect")
    # 1e-12 relative: the same reduction of the same parameters, recomputed
    np.testing.assert_allclose(orc.theta, orc_ic.theta, rtol=1e-12)


def test_engines_agree_on_a_drifting_scenario():
    sc = drifting(t_end=6.0)
    amp = sc.reference_amplitude
    ys = {e: pc.simulate(sc, "str", engine=e).y for e in ("sampled", "interconnect", "digital")}
    ic = np.asarray(ys["interconnect"])

    def rms(a):
        return float(np.sqrt(np.mean((np.asarray(a) - ic) ** 2))) / amp

    # 1% of the reference: the sampled loops converge to the continuous one at first order in
    # dt; at 10 ms they differ by about 0.3% (README, "Engines and speed")
    assert rms(ys["sampled"]) < 1e-2
    assert rms(ys["digital"]) < 1e-2
    # the sampled engine and DigitalSTR run the same sampled-data loop; they differ only by the
    # digital controller's first-order-hold filters (measured 0.02-0.05% here)
    assert float(np.sqrt(np.mean((np.asarray(ys["sampled"]) - np.asarray(ys["digital"])) ** 2))
                 ) / amp < 2e-3


# -- engines as objects -----------------------------------------------------------------------------

def test_engines_declare_and_check_their_options():
    assert set(engines.ENGINES) == {"sampled", "interconnect", "digital"}
    for eng in engines.ENGINES.values():
        assert eng.option_names == tuple(o.name for o in eng.options)
        assert eng.describe().startswith(eng.name)
    with pytest.raises(TypeError, match="unknown option.*'rtol'.*sampled"):
        pc.simulate(drifting(), "str", rtol=1e-3)
    with pytest.raises(ValueError, match="method"):
        pc.simulate(drifting(), "str", engine="interconnect", method="Euler")
    with pytest.raises(ValueError, match="unknown controller 'oracle'"):
        pc.simulate(drifting(), "oracle", engine="digital")
    with pytest.raises(ValueError, match="unknown engine"):
        pc.simulate(drifting(), "str", engine="rk4")
    assert engines.get_engine(None).name == "sampled"


# -- results behave like python-control's --------------------------------------------------------------

@pytest.fixture(scope="module")
def str_run():
    return pc.simulate(pc.scenarios.paper(t_end=16.0), "str")


def test_a_result_is_a_time_response_with_labelled_outputs(str_run):
    res = str_run
    assert isinstance(res, ct.TimeResponseData)
    assert res.output_labels == ["y", "y_model", "V", "r", "a1_hat", "a2_hat", "b1_hat", "b2_hat",
                                 "e", "excitation"]
    np.testing.assert_array_equal(res.outputs["y_model"], res.y_model)
    np.testing.assert_array_equal(res.outputs["a1_hat"], res.theta[0])
    # the API's attributes: 1-D arrays of one length
    for name in ("time", "r", "y", "y_model", "V", "y_measured", "e"):
        assert np.shape(getattr(res, name)) == res.time.shape, name
    assert res.theta.shape == (4, res.time.size)
    # arithmetic on y gives plain arrays
    assert type(res.y * 2.0) is np.ndarray and type(res.y[5:]) is np.ndarray
    assert "RMS error" in repr(res) and "'paper'" in repr(res)


def test_result_plots_with_python_control(str_run):
    cp = ct.time_response_plot(str_run)
    assert isinstance(cp, ct.ControlPlot) and cp.axes.shape[0] == len(str_run.output_labels)
    np.testing.assert_array_equal(cp.lines[0, 0][0].get_ydata(), str_run.y)
    np.testing.assert_array_equal(cp.lines[1, 0][0].get_ydata(), str_run.y_model)
    sub = str_run.plot(["y", "V"])
    assert isinstance(sub, ct.ControlPlot) and sub.axes.shape[0] == 2
    matplotlib.pyplot.close("all")


def test_result_to_pandas_and_pickle(str_run):
    import pandas as pd  # in the test extra

    df = str_run.to_pandas()
    assert list(df.columns) == ["time", *str_run.output_labels]
    np.testing.assert_array_equal(df["y"].to_numpy(), str_run.y)
    assert isinstance(df, pd.DataFrame)
    back = pickle.loads(pickle.dumps(str_run))
    np.testing.assert_array_equal(back.y, str_run.y)
    assert isinstance(ct.time_response_plot(back), ct.ControlPlot)
    matplotlib.pyplot.close("all")


def test_to_pandas_without_pandas_says_so(str_run, monkeypatch):
    import builtins

    real = builtins.__import__

    def fake(name, *a, **k):
        if name == "pandas":
            raise ImportError("no pandas")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(ImportError, match="pip install pandas"):
        str_run.to_pandas()


def test_fixed_controller_result_has_the_base_outputs():
    res = pc.simulate(pc.scenarios.paper(t_end=16.0), "fixed")
    assert res.output_labels == ["y", "y_model", "V", "r"]
    assert res.theta.shape == (4, res.time.size)


def test_zero_state_of_the_closed_loop_is_its_initial_state():
    sc = pc.scenarios.paper(t_end=12.0)
    loop = pc.closed_loop(sc, "str")
    T = np.arange(0.0, 12.0 + 1e-9, 0.01)
    r, noise = sc.input_samples(T)
    resp = ct.input_output_response(loop, T, np.vstack([r, noise]),
                                    solve_ivp_method="BDF",
                                    solve_ivp_kwargs={"rtol": 1e-6, "atol": 1e-8})
    ref = pc.simulate(sc, "str", engine="interconnect")
    # 1e-9 of the reference: the same integration, started from the same state
    assert np.max(np.abs(resp.outputs[0] - ref.y)) < 1e-9 * sc.reference_amplitude


# -- sweeps --------------------------------------------------------------------------------------

def test_a_sweep_over_parameters_runs_as_one_batch():
    scs = [pc.Scenario(params=P.scaled(D=f, C=1 / f), t_end=4.0, name=f"D{f}")
           for f in (0.2, 0.5, 1.0, 3.0)]
    assert len({sc.plant_modes for sc in scs}) > 1  # their defaults differ
    with warnings.catch_warnings():
        warnings.simplefilter("error", SweepWarning)
        res = pc.sweep(scs, "str", progress=False)
    assert isinstance(res, SweepResults) and len(res) == 4
    assert {r.scenario.plant_modes for r in res} == {max(sc.plant_modes for sc in scs)}


def test_a_sweep_warns_when_it_must_split():
    scs = [pc.Scenario(params=P, t_end=4.0, n_modes=n) for n in (6, 9)]
    with pytest.warns(SweepWarning, match="different n_modes"):
        pc.sweep(scs, "fixed", progress=False)


def test_sweep_metrics_as_a_dataframe():
    scs = [pc.scenarios.paper(t_end=16.0, D_factor=f) for f in (0.6, 0.8)]
    res = pc.sweep(scs, ["str", "fixed"], progress=False, keep=pc.sim.sweeps.metrics_only)
    df = metrics_frame(res)
    assert len(df) == 4 and {"controller", "rms_err_after_rel", "error"} <= set(df.columns)
    one = res["str"].to_pandas()
    assert list(one["index"]) == [0, 1]


def test_sweep_reads_options_from_the_engine():
    with pytest.raises(TypeError, match="unknown option"):
        pc.sweep([drifting()], "str", progress=False, schedule_dt=0.1)
    with pytest.raises(ValueError, match="dt"):
        pc.sweep([drifting()], "str", progress=False, dt=-1.0)

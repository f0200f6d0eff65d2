"""Tests of polyctl.model.analysis: the comparison responses are python-control response objects.

Their figures are tested in test_plotting.py.
"""

import control as ct
import numpy as np
import pytest

import polyctl as pc
from polyctl.model import analysis


@pytest.fixture(scope="module")
def models(table1):
    return {"paper": pc.reduced_tf(table1, "paper"), "dc": pc.reduced_tf(table1, "dc")}


def test_bode_response_is_a_list_of_labelled_frequency_responses(table1, models):
    w = np.logspace(-2, 3, 60)
    data = analysis.bode_comparison_response(table1, models, omega=w)
    assert isinstance(data, analysis.ComparisonBode) and isinstance(data, list)
    assert isinstance(data, ct.FrequencyResponseList)
    assert all(isinstance(r, ct.FrequencyResponseData) for r in data)
    assert [r.sysname for r in data] == [analysis.EXACT_LABEL, "paper", "dc"]
    assert all(r.input_labels == ["V"] and r.output_labels == ["y"] for r in data)
    for r in data:
        np.testing.assert_array_equal(r.omega, w)


def test_bode_response_values(table1, models):
    w = np.logspace(-2, 3, 60)
    data = analysis.bode_comparison_response(table1, models, omega=w)
    np.testing.assert_array_equal(data.omega, w)
    assert data.exact.shape == (60,) and set(data.models) == {"paper", "dc"}
    for name, G in models.items():
        assert data.models[name].shape == (60,)
        # the stored response is the model evaluated on j omega: identical arithmetic
        np.testing.assert_allclose(data.models[name], np.ravel(G(1j * w)), rtol=1e-15)
    np.testing.assert_allclose(data.exact, pc.displacement_response(table1, 1j * w), rtol=1e-15)
    # python-control's own evaluation of the stored data gives the same numbers
    np.testing.assert_allclose(data[0].complex, data.exact, rtol=1e-15)
    assert data.magnitude_db().shape == (60,)
    # low-frequency phase ~ 0 deg, unwrapped phase decreasing towards -90 deg at high frequency
    assert abs(data.phase_deg()[0]) < 5 and -95 < data.phase_deg()[-1] < -80
    # 20 log10 |dc gain| at the lowest frequency; 0.05 dB: the response at 0.01 rad/s is within
    # 0.5% of the DC gain for Table 1 (dominant pole 0.38 rad/s)
    assert data.magnitude_db()[0] == pytest.approx(20 * np.log10(table1.dc_gain), abs=0.05)
    assert data.magnitude_db("dc").shape == data.phase_deg("paper").shape == (60,)


def test_bode_default_models(table1):
    data = analysis.bode_comparison_response(table1, omega=np.logspace(-1, 1, 5))
    assert set(data.models) == {"series N=1", "series N=2", "series N=3", "reduced (paper)",
                                "reduced (dc)", "reduced (fit)"}
    assert len(data) == 7 and data[0].sysname == analysis.EXACT_LABEL


def test_step_response_is_a_list_of_labelled_time_responses(table1, models):
    data = analysis.step_comparison_response(table1, models, t_end=5.0, n_modes=8,
                                             n_points=51, amplitude=0.5)
    assert isinstance(data, analysis.ComparisonStep) and isinstance(data, ct.TimeResponseList)
    assert all(isinstance(r, ct.TimeResponseData) for r in data)
    assert [r.sysname for r in data] == ["modal plant (8 modes)", "paper", "dc"]
    for r in data:
        assert r.output_labels == ["y"] and r.input_labels == ["V"]
        assert r.outputs.shape == r.inputs.shape == (51,)
        np.testing.assert_array_equal(r.inputs, 0.5)  # the step held from t = 0
        assert not r.plot_inputs
    frame = data[1].to_pandas()
    assert list(frame.columns) == ["time", "V", "y"]


def test_step_response_settles_to_dc_gain(table1, models):
    data = analysis.step_comparison_response(table1, models, t_end=60.0, n_modes=20,
                                             n_points=601)
    assert data.time.shape == data.truth.shape == (601,)
    assert data.n_modes == 20 and data.amplitude == 1.0
    for y in data.models.values():
        assert y.shape == (601,)
    dc = table1.Cm * table1.C * (1 + table1.h / table1.delta)
    # slowest pole of the dc model ~ -0.375 rad/s: exp(-0.375 * 60) ~ 2e-10 left at t = 60 s;
    # rel 1e-6 covers it and the step-response discretisation
    assert data.models["dc"][-1] == pytest.approx(dc, rel=1e-6)
    assert data.truth[-1] == pytest.approx(dc, rel=1e-6)  # modal plant with remainder: exact DC
    # the paper model settles ~10% low (truncated series, docs/paper_corrections.md)
    assert 0.09 < 1 - data.models["paper"][-1] / dc < 0.11
    assert data.truth[0] == 0.0 and data.models["dc"][0] == 0.0


def test_step_response_matches_python_control(table1, models):
    t = np.linspace(0.0, 5.0, 51)
    data = analysis.step_comparison_response(table1, {"dc": models["dc"]}, t_end=5.0, n_modes=5,
                                             n_points=51)
    # the same call python-control makes: identical arithmetic
    np.testing.assert_array_equal(data[1].outputs, ct.step_response(models["dc"], t).outputs)
    np.testing.assert_array_equal(data[0].outputs,
                                  ct.step_response(pc.modal_plant(table1, 5), t).outputs)


def test_step_amplitude_scales(table1, models):
    a = analysis.step_comparison_response(table1, {"dc": models["dc"]}, t_end=5.0, n_modes=5,
                                          n_points=51)
    b = analysis.step_comparison_response(table1, {"dc": models["dc"]}, t_end=5.0, n_modes=5,
                                          n_points=51, amplitude=0.5)
    np.testing.assert_allclose(b.models["dc"], 0.5 * a.models["dc"], rtol=1e-15)  # linear
    np.testing.assert_allclose(b.truth, 0.5 * a.truth, rtol=1e-15)


def test_step_default_mode_count(table1, models):
    data = analysis.step_comparison_response(table1, {"dc": models["dc"]}, t_end=1.0,
                                             n_points=11)
    assert data.n_modes == pc.model.plant.mode_count_for_accuracy(table1, 1e-3)
    assert data[0].sysname == f"modal plant ({data.n_modes} modes)"


def test_step_validation(table1, models):
    with pytest.raises(ValueError, match="t_end"):
        analysis.step_comparison_response(table1, models, t_end=-1.0)
    with pytest.raises(TypeError, match="amplitude"):
        analysis.step_comparison_response(table1, models, amplitude="1 V")
    with pytest.raises(ValueError, match="omega"):
        analysis.bode_comparison_response(table1, models, omega=[2.0, 1.0])


def test_analysis_draws_nothing_itself():
    # the figures live in polyctl.plotting (which imports the model, not the other way round)
    assert not any(name.endswith("_plot") for name in analysis.__all__)

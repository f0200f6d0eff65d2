"""Parameter schedules and reference signals: values, change times, bad input."""

import pickle

import numpy as np
import pytest

import polyctl as pc
from polyctl.sim import references, schedules


def test_step_change_holds_the_factor_from_its_time(table1):
    s = schedules.StepChange(table1, at=10.0, D=0.8, R=1.5)
    assert s(9.999) == table1
    assert s(10.0) == table1.scaled(D=0.8, R=1.5)
    assert s(1e6) == table1.scaled(D=0.8, R=1.5)
    assert s.change_times == (10.0,)


def test_steps_are_sorted_and_factors_refer_to_nominal(table1):
    s = schedules.Steps(table1, [(20.0, {"C": 0.5}), (5.0, {"D": 2.0})])
    assert s.change_times == (5.0, 20.0)
    assert s(7.0) == table1.scaled(D=2.0)
    assert s(25.0) == table1.scaled(C=0.5)  # not cumulative: D is back to nominal


def test_linear_drift_moves_linearly_then_holds(table1):
    s = schedules.LinearDrift(table1, 10.0, 110.0, R=1.5, C=0.7)
    assert s(0.0) == table1
    mid = s(60.0)
    # exact in floating point up to one rounding of 1 + 0.5 (1.5 - 1)
    assert mid.R == pytest.approx(table1.R * 1.25, rel=1e-14)
    assert mid.C == pytest.approx(table1.C * 0.85, rel=1e-14)
    assert s(1e4) == table1.scaled(R=1.5, C=0.7)
    assert s.change_times == (10.0,)


def test_schedules_pickle(table1):
    for s in (schedules.StepChange(table1, at=1.0, D=0.8),
              schedules.LinearDrift(table1, 0.0, 5.0, Cm=0.6), schedules.Constant(table1)):
        assert pickle.loads(pickle.dumps(s))(3.0) == s(3.0)


@pytest.mark.parametrize("make, match", [
    (lambda p: schedules.StepChange(p, at=-1.0, D=0.8), "change time must be >= 0"),
    (lambda p: schedules.StepChange(p, at=1.0), "at least one factor"),
    (lambda p: schedules.StepChange(p, at=1.0, h=0.8), "cannot change 'h'"),
    (lambda p: schedules.StepChange(p, at=1.0, D=0.0), "factor for D must be > 0"),
    (lambda p: schedules.StepChange(p, at=1.0, D=float("nan")), "factor for D must be finite"),
    (lambda p: schedules.Steps(p, []), "changes is empty"),
    (lambda p: schedules.Steps(p, [(1.0, {"D": 0.8}), (1.0, {"R": 2.0})]), "two changes at t=1.0"),
    (lambda p: schedules.LinearDrift(p, 5.0, 5.0, D=0.8), "must exceed t_start"),
    (lambda p: schedules.LinearDrift(p, 0.0, 5.0), "no factors"),
])
def test_bad_schedules_are_refused_with_a_clear_message(table1, make, match):
    with pytest.raises(ValueError, match=match):
        make(table1)


@pytest.mark.parametrize("make, match", [
    (lambda p: schedules.Steps(p, {"D": 0.8}), "changes must be a sequence"),
    (lambda p: schedules.Steps(p, [(1.0, 0.8)]), "factors must be a mapping"),
    (lambda p: schedules.Steps(p, [1.0]), "pair"),
    (lambda p: schedules.StepChange(p, at="soon", D=0.8), "change time must be a real number"),
    (lambda p: schedules.Schedule("p"), "nominal must be an ActuatorParams"),
])
def test_schedules_of_the_wrong_type_are_refused(table1, make, match):
    with pytest.raises(TypeError, match=match):
        make(table1)


def test_schedules_refuse_nan_times(table1):
    for s in (schedules.StepChange(table1, at=1.0, D=0.8),
              schedules.LinearDrift(table1, 0.0, 5.0, D=0.8), schedules.Constant(table1)):
        with pytest.raises(ValueError, match="t must be finite"):
            s(float("nan"))


def test_references_are_vectorised_and_scalar():
    t = np.linspace(0.0, 20.0, 7)
    for ref in (references.MultiSine(), references.SquareWave(), references.ConstantReference()):
        vec = ref(t)
        # the same formula evaluated element by element: equal up to the last bit or two
        np.testing.assert_allclose(vec, [ref(float(x)) for x in t], rtol=1e-12, atol=1e-20)
        assert isinstance(ref(1.0), float)
        assert np.max(np.abs(ref(np.linspace(0, 100, 5001)))) <= ref.peak * (1 + 1e-12)


@pytest.mark.parametrize("make, exc, match", [
    (lambda: references.MultiSine(amplitude=-1e-4), ValueError, "amplitude must be > 0"),
    (lambda: references.MultiSine(frequencies=()), ValueError, "non-zero length"),
    (lambda: references.MultiSine(frequencies=0.5), TypeError, "frequencies must be a sequence"),
    (lambda: references.MultiSine(weights=(0.0, 0.0)), ValueError, "must not all be zero"),
    (lambda: references.MultiSine(phases=(0.1,)), ValueError, "phases"),
    (lambda: references.SquareWave(period=0.0), ValueError, "period must be > 0"),
    (lambda: references.ConstantReference(value=float("inf")), ValueError, "value must be finite"),
    (lambda: references.MultiSine()("now"), TypeError, "t must be a time"),
])
def test_bad_references_are_refused(make, exc, match):
    with pytest.raises(exc, match=match):
        make()


def test_constant_reference_settles_on_its_value():
    ref = references.ConstantReference(2e-5, rise=1.0)
    # 1 - e^-40 is 1 in double precision
    assert ref(40.0) == 2e-5
    assert ref(0.0) == 0.0
    assert ref.peak == 2e-5


def test_scenario_change_times_come_from_the_schedule(table1):
    sc = pc.Scenario(table1, t_end=20.0, schedule=schedules.Steps(table1, [(3.0, {"D": 0.5}),
                                                                            (8.0, {"R": 2.0})]))
    assert sc.change_times == (3.0, 8.0)
    g = sc.dc_gain_samples(np.array([0.0, 2.9, 3.0, 7.0, 8.0, 20.0]))
    # D does not change the DC gain, R neither: Cm C (1 + h/delta) throughout
    np.testing.assert_allclose(g, table1.dc_gain, rtol=1e-15)
    sc2 = pc.Scenario(table1, t_end=20.0, schedule=schedules.StepChange(table1, at=5.0, Cm=0.5))
    g2 = sc2.dc_gain_samples(np.array([4.99, 5.0, 6.0]))
    np.testing.assert_allclose(g2, [table1.dc_gain, 0.5 * table1.dc_gain, 0.5 * table1.dc_gain],
                               rtol=1e-15)


# -- saturating drift and the ageing scenario --------------------------------------------------------

def test_saturating_drift_reaches_its_factor_fastest_at_the_start():
    from polyctl.sim.schedules import LinearDrift, SaturatingDrift

    p = pc.ActuatorParams.paper()
    d = SaturatingDrift(p, 2.0, 102.0, 10.0, C=0.85, R=1.2)
    assert d(0.0) == p and d(2.0) == p
    assert d(102.0).C == pytest.approx(0.85 * p.C, rel=1e-14)  # exact at t_end, to rounding
    assert d(500.0) == d(102.0)
    c = np.array([d(t).C for t in np.linspace(2.0, 102.0, 101)])
    assert np.all(np.diff(c) < 0)
    # a tenth of the span carries (1 - e^-1)/(1 - e^-10) = 63% of the change
    assert (p.C - d(12.0).C) / (0.15 * p.C) == pytest.approx((1 - np.exp(-1)) / (1 - np.exp(-10)),
                                                              rel=1e-12)
    # a time constant far beyond the span is the linear drift (to first order in span/T)
    slow = SaturatingDrift(p, 0.0, 10.0, 1e6, C=0.5)
    lin = LinearDrift(p, 0.0, 10.0, C=0.5)
    assert slow(3.0).C == pytest.approx(lin(3.0).C, rel=1e-5)
    with pytest.raises(ValueError, match="time_constant"):
        SaturatingDrift(p, 0.0, 10.0, 0.0, C=0.5)


def test_ageing_scenario_follows_its_source():
    sc = pc.scenarios.ageing()
    assert sc.name == "ageing" and "SPIE 7287" in pc.scenarios.AGEING_SOURCE
    period = 2 * np.pi / 0.5
    assert sc.t_end == np.ceil(100 * period)
    C0 = sc.params.C
    # 15% over 100 cycles, 9.5% of it within the first ten
    assert sc.params_at(sc.t_end).C / C0 == pytest.approx(0.85, rel=1e-12)
    assert 1 - sc.params_at(10 * period).C / C0 == pytest.approx(
        0.15 * (1 - np.exp(-1)) / (1 - np.exp(-10)), rel=1e-12)
    short = pc.scenarios.ageing(cycles=5, loss=0.1, t_end=60.0)
    assert short.params_at(5 * period).C / C0 == pytest.approx(0.9, rel=1e-12)
    with pytest.raises(ValueError, match="loss"):
        pc.scenarios.ageing(loss=1.0)

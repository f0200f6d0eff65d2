"""The estimator's settings nested per estimator, one outlier gate for every controller, and the
flat spellings of earlier versions.

Each nested spelling must give the same settings, to the bit, as the flat one it replaces (the
kernels receive the same constants), a setting of another estimator must be refused naming the
estimator it belongs to, and every old spelling keeps working.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import polyctl as pc
from polyctl.regulator.estimators import SampledEstimator
from polyctl.regulator.settings import (
    GateSettings,
    GradientSettings,
    KalmanSettings,
    RLSSettings,
    outlier_gate_settings,
)
from polyctl.sim.scenario import physical_settings

P = pc.ActuatorParams.paper()
DT = 0.01  # [s] the paper scenario's sample time


def _constants(st):
    """Everything the sampled kernels receive from the settings at DT."""
    est = SampledEstimator(st, DT)
    return (est.constants(), est.beta, est.lam, est.Q, est.gain, est.p_max,
            st.gate.constants(DT, st.y_scale))


def _same_constants(a, b):
    for x, y in zip(_constants(a), _constants(b)):
        np.testing.assert_array_equal(x, y)  # the same numbers, bit for bit: no arithmetic differs


# -- the nested forms ------------------------------------------------------------------------------

@pytest.mark.parametrize("nested, flat", [
    (dict(estimator=RLSSettings(forgetting="exponential", beta=0.2)),
     dict(forgetting="exponential", beta=0.2)),
    (dict(estimator="rls", rls=RLSSettings(forgetting="directional", forgetting_factor=0.995)),
     dict(forgetting="directional", forgetting_factor=0.995)),
    (dict(estimator=KalmanSettings(process_noise=10.0)),
     dict(estimator="kalman", process_noise=10.0)),
    (dict(estimator="kalman", kalman=KalmanSettings(process_noise=0.5)),
     dict(estimator="kalman", process_noise=0.5)),
    (dict(estimator=GradientSettings(gain=50.0)), dict(estimator="gradient", gradient_gain=50.0)),
    (dict(gate=GateSettings(threshold=6.0, window=1.0, hold=0.1)),
     dict(outlier_gate=6.0, outlier_window=1.0, outlier_hold=0.1)),
    (dict(gate=GateSettings.off()), dict(outlier_gate=0.0)),
])
def test_a_nested_setting_is_its_flat_spelling(nested, flat):
    a = pc.STRSettings.default(P, **nested)
    b = pc.STRSettings.default(P, **flat)
    for name in ("estimator", "rls", "kalman", "gradient", "gate", "beta", "forgetting",
                 "forgetting_factor", "process_noise", "gradient_gain", "outlier_gate",
                 "outlier_window", "outlier_hold"):
        assert getattr(a, name) == getattr(b, name), name
    _same_constants(a, b)


def test_only_the_chosen_estimators_settings_are_kept():
    st = pc.STRSettings.default(P)
    assert st.estimator == "rls" and st.rls == RLSSettings()
    assert st.kalman is None and st.gradient is None
    assert st.estimator_settings is st.rls
    kf = st.replace(estimator="kalman")
    assert kf.kalman == KalmanSettings() and kf.rls is None and kf.gradient is None
    # the flat attributes of another estimator read its defaults, as the kernels expect
    assert (kf.beta, kf.forgetting, kf.forgetting_factor) == (0.5, "bounded_trace", None)
    assert st.process_noise == 3.0 and st.gradient_gain == 30.0


def test_the_default_constants_are_those_of_every_estimator():
    """Today's default settings and the nested defaults give the kernels the same constants."""
    for name, cls in (("rls", RLSSettings), ("kalman", KalmanSettings),
                      ("gradient", GradientSettings)):
        flat, nested = pc.STRSettings.default(P, estimator=name), pc.STRSettings.default(P, estimator=cls())
        assert flat.estimator == nested.estimator == name
        a, b = _constants(flat), _constants(nested)
        assert len(a) == len(b) == 7
        for x, y in zip(a, b):
            assert np.array_equal(x, y), (name, x, y)  # bit for bit: no arithmetic differs
    # and the comparison sees a difference where there is one
    changed = _constants(pc.STRSettings.default(P, estimator=KalmanSettings(process_noise=10.0)))
    assert not all(np.array_equal(x, y) for x, y in
                   zip(changed, _constants(pc.STRSettings.default(P, estimator="kalman"))))


def test_a_nested_run_is_the_flat_run():
    sc = pc.scenarios.paper().replace(t_end=3.0, noise_std=1e-6)
    runs = []
    for st in (pc.STRSettings.default(P, estimator="kalman", process_noise=10.0, outlier_hold=0.1),
               pc.STRSettings.default(P, estimator=KalmanSettings(process_noise=10.0),
                                      gate=GateSettings(hold=0.1))):
        res = pc.simulate(sc.replace(settings=st), controller="str", backend="numpy")
        runs.append((res.y, res.V, res.theta))
    for x, y in zip(*runs):
        np.testing.assert_array_equal(x, y)  # one set of constants: the same arithmetic


def test_replace_changes_one_field_of_the_nested_settings():
    ex = pc.STRSettings.default(P, forgetting="exponential").replace(beta=0.2)
    assert ex.rls == RLSSettings(forgetting="exponential", beta=0.2)
    assert ex.replace(forgetting_factor=0.99).rls == RLSSettings("exponential", 0.2, 0.99)
    kf = ex.replace(estimator=KalmanSettings(process_noise=7.0))
    assert (kf.estimator, kf.kalman.process_noise, kf.rls) == ("kalman", 7.0, None)
    assert kf.replace(process_noise=8.0).kalman == KalmanSettings(8.0)
    # back to "rls": its settings start again from the defaults (they went with the switch)
    assert kf.replace(estimator="rls").rls == RLSSettings()
    # the same estimator named again keeps its settings
    assert ex.replace(estimator="rls").rls == ex.rls
    assert ex.replace(estimator=RLSSettings(beta=0.3)).rls == RLSSettings(beta=0.3)
    gated = ex.replace(outlier_hold=0.1)
    assert gated.gate == GateSettings(hold=0.1) and gated.rls == ex.rls
    assert gated.replace(outlier_gate=0.0).gate == GateSettings(threshold=0.0, hold=0.1)


def test_for_plant_takes_the_nested_and_the_flat_forms():
    import control as ct

    plant = ct.tf([0.5], [1.0, 1.0])
    a = pc.STRSettings.for_plant(plant, estimator=GradientSettings(gain=20.0),
                                 gate=GateSettings.off())
    b = pc.STRSettings.for_plant(plant, estimator="gradient", gradient_gain=20.0, outlier_gate=0)
    assert (a.estimator, a.gradient, a.gate) == (b.estimator, b.gradient, b.gate)
    assert a.gradient == GradientSettings(20.0) and not a.gate.enabled


# -- errors ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kw, exc, match", [
    (dict(process_noise=10.0), ValueError,
     r"process_noise is a setting of estimator='kalman' \(KalmanSettings\), but the estimator is "
     r"'rls'"),
    (dict(estimator="kalman", beta=0.2), ValueError,
     r"beta is a setting of estimator='rls' \(RLSSettings\), but the estimator is 'kalman'"),
    (dict(estimator="kalman", gradient_gain=5.0), ValueError,
     r"gradient_gain is a setting of estimator='gradient'"),
    (dict(kalman=KalmanSettings()), ValueError,
     r"kalman=KalmanSettings\(process_noise=3.0\) are the settings of estimator='kalman', but "
     r"the estimator is 'rls'"),
    (dict(estimator=GradientSettings(), rls=RLSSettings()), ValueError,
     r"rls=.* are the settings of estimator='rls', but the estimator is 'gradient'"),
    (dict(estimator=KalmanSettings(1.0), kalman=KalmanSettings(2.0)), TypeError,
     r"the settings of estimator 'kalman' given twice"),
    (dict(estimator=KalmanSettings(1.0), process_noise=2.0), TypeError,
     r"process_noise given twice"),
    (dict(estimator="rls", rls=RLSSettings(), beta=0.2), TypeError, r"beta given twice"),
    (dict(kalman=RLSSettings()), TypeError, r"kalman must be a KalmanSettings or None"),
    (dict(estimator=3), TypeError, r"estimator must be one of \['gradient', 'kalman', 'rls'\]"),
    (dict(estimator="lms"), ValueError, r"unknown estimator 'lms'"),
    (dict(gate=GateSettings(), outlier_gate=0.0), TypeError,
     r"\['outlier_gate'\] given with gate=GateSettings"),
    (dict(gate=5.0), TypeError, r"gate must be a GateSettings, got float 5.0"),
    (dict(nonsense=1.0), TypeError, r"unknown STRSettings field\(s\) \['nonsense'\]"),
])
def test_settings_of_another_estimator_and_twice_given_settings_are_refused(kw, exc, match):
    with pytest.raises(exc, match=match):
        pc.STRSettings.default(P, **kw)
    st = pc.STRSettings.default(P)
    with pytest.raises(exc, match=match):
        st.replace(**kw)


@pytest.mark.parametrize("make, match", [
    (lambda: RLSSettings(forgetting="none"), r"unknown forgetting 'none'"),
    (lambda: RLSSettings(beta=-1.0), r"beta must be >= 0 \[1/s\], got -1.0"),
    (lambda: RLSSettings(forgetting_factor=1.5), r"forgetting_factor must be in \(0, 1\]"),
    (lambda: KalmanSettings(process_noise=float("nan")), r"process_noise must be"),
    (lambda: GradientSettings(gain=0.0), r"gain must be > 0 \[1/s\], got 0.0"),
    (lambda: GateSettings(threshold=1.0), r"threshold must be 0 \(off\) or > 2.0 \[1\]"),
    (lambda: GateSettings(window=0.0), r"window must be > 0 \[s\], got 0.0"),
    (lambda: GateSettings(hold=-1.0), r"hold must be > 0 \[s\], got -1.0"),
    (lambda: RLSSettings().replace(lam=0.9), r"unknown RLSSettings field\(s\) \['lam'\]"),
    (lambda: GateSettings().replace(gate=0.0), r"unknown GateSettings field\(s\) \['gate'\]"),
])
def test_the_nested_settings_name_the_field_unit_and_value(make, match):
    with pytest.raises((TypeError, ValueError), match=match):
        make()


def test_a_flat_default_of_another_estimator_changes_nothing_and_passes():
    """Code of earlier versions passed every flat field, each estimator's defaults included."""
    st = pc.STRSettings.default(P, process_noise=3.0, gradient_gain=30.0, forgetting_factor=0.99)
    assert st.estimator == "rls" and st.kalman is None and st.gradient is None
    assert st.rls == RLSSettings(forgetting_factor=0.99)
    kf = pc.STRSettings.default(P, estimator="kalman", beta=0.5, forgetting="bounded_trace",
                                forgetting_factor=None)
    assert kf.rls is None and kf.kalman == KalmanSettings()
    with pytest.raises(ValueError, match="forgetting_factor is a setting of estimator='rls'"):
        pc.STRSettings.default(P, estimator="kalman", forgetting_factor=0.99)
    # nested settings of another estimator are refused even at their defaults: they say which
    # estimator was meant
    with pytest.raises(ValueError, match="are the settings of estimator='kalman'"):
        pc.STRSettings.default(P, kalman=KalmanSettings())


def test_the_flat_spellings_keep_their_names_in_errors():
    with pytest.raises(ValueError, match=r"gradient_gain must be > 0 \[1/s\], got 0.0"):
        pc.STRSettings.default(P, estimator="gradient", gradient_gain=0.0)
    with pytest.raises(ValueError, match=r"outlier_gate must be 0 \(off\) or > "):
        pc.STRSettings.default(P, outlier_gate=1.0)
    with pytest.raises(ValueError, match=r"outlier_window must be > 0 \[s\]"):
        outlier_gate_settings(outlier_window=0.0)


# -- the old spellings -------------------------------------------------------------------------------

def test_the_flat_spellings_work_silently():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no DeprecationWarning: the short form stays supported
        st = pc.STRSettings.default(P, beta=0.2, forgetting="exponential", outlier_gate=6.0)
        st = st.replace(forgetting_factor=0.99, outlier_window=1.0)
        kf = pc.STRSettings(theta0=st.theta0, lower=st.lower, upper=st.upper, estimator="kalman",
                            process_noise=2.0, outlier_hold=0.3)
    assert (st.beta, st.forgetting, st.forgetting_factor) == (0.2, "exponential", 0.99)
    assert (st.outlier_gate, st.outlier_window, st.outlier_hold) == (6.0, 1.0, 0.2)
    assert kf.process_noise == 2.0 and kf.outlier_hold == 0.3


# -- one gate for every controller ----------------------------------------------------------------

def test_the_physical_controllers_take_the_same_gate():
    gate = GateSettings(threshold=6.0, window=1.0, hold=0.1)
    pst = pc.regulator.PhysicalSettings.from_params(P, gate=gate)
    assert pst.gate is gate and pst.replace(n_modes=10).gate is gate
    with pytest.raises(TypeError, match="gate must be a GateSettings"):
        pc.regulator.PhysicalSettings.from_params(P, gate=6.0)
    new = pc.regulator.DigitalPhysical(P, DT, pst, backend="numpy", warm_up=False)
    old = pc.regulator.DigitalPhysical(P, DT, outlier_gate=6.0, outlier_window=1.0,
                                       outlier_hold=0.1, backend="numpy", warm_up=False)
    assert new.gate == old.gate == gate
    np.testing.assert_array_equal(new._gc, old._gc)  # the constants the compiled step reads
    ys = [0.0, 1e-6, 2e-6, 5e-2, 3e-6, 4e-6]  # [m] the fourth an outlier of 5 cm
    assert [new.step(y, 1e-5) for y in ys] == [old.step(y, 1e-5) for y in ys]
    assert new.rejected == old.rejected == 1
    with pytest.raises(TypeError, match=r"\['outlier_gate'\] given with settings.gate"):
        pc.regulator.DigitalPhysical(P, DT, pst, outlier_gate=5.0, warm_up=False)
    assert not pc.regulator.DigitalPhysical(P, DT, outlier_gate=0.0, warm_up=False)._gated


def test_the_simulated_physical_controller_uses_its_own_gate_else_the_strs():
    sc = pc.scenarios.paper().replace(settings=pc.STRSettings.default(P, outlier_gate=0.0))
    assert physical_settings(sc).gate == GateSettings.off()  # the STR settings' gate
    own = pc.regulator.PhysicalSettings.from_params(P, gate=GateSettings(hold=0.5))
    assert physical_settings(sc.replace(physical=own)).gate == GateSettings(hold=0.5)
    unset = pc.regulator.PhysicalSettings.from_params(P)
    assert unset.gate is None
    assert physical_settings(sc.replace(physical=unset)).gate == GateSettings.off()


# -- enabled -----------------------------------------------------------------------------------------

def test_enabled_is_the_name_of_every_on_off_state():
    assert GateSettings().enabled and not GateSettings.off().enabled
    d = pc.DigitalSTR(P, DT, backend="numpy", warm_up=False)
    est = pc.RecursiveEstimator(4)
    assert d.enabled is True and est.enabled is True
    d.freeze()
    assert d.enabled is False
    with pytest.warns(DeprecationWarning, match="use DigitalSTR.enabled"):
        d.enable = True
    assert d.enabled is True

"""Honest health of the physical-model controller: the groups first, conditional readings, and a
model-validity test that never lets ``identifiable`` and ``valid`` stand beside a confidently
wrong reading.

The family: the plant's ``h`` x0.7 / x1.3 and ``delta`` x0.5 / x2 under a controller designed at
Table 1; a bender mode, a sensor lag and a transport delay (:mod:`polyctl.sim.studies`) on the
exact ``"digital"`` engine; and the nominal plant, where the model must be valid and identifiable
(no false alarm); each at 0, 1, 3 and 5% measurement noise (of the 0.1 mm reference).
"""

from __future__ import annotations

import numpy as np
import pytest

import polyctl as pc
from polyctl.regulator import physical as phys
from polyctl.sim import studies

P = pc.ActuatorParams.paper()
ST0 = phys.PhysicalSettings.from_params(P)   # every controller designed at Table 1
REF = 1e-4                                   # [m] the reference's scale: noise is a % of it

FAMILY = {
    "nominal": (P, {}),
    "h x0.7": (P.replace(h=0.7 * P.h), {}),
    "h x1.3": (P.replace(h=1.3 * P.h), {}),
    "delta x0.5": (P.replace(delta=0.5 * P.delta), {}),
    "delta x2": (P.replace(delta=2.0 * P.delta), {}),
    "mode 5 Hz": (P, {"mechanics": studies.bender_mode(5.0)}),
    "mode 3 Hz": (P, {"mechanics": studies.bender_mode(3.0)}),
    "sensor 30 ms": (P, {"sensor": studies.sensor_lag(0.03)}),
    "sensor 200 ms": (P, {"sensor": studies.sensor_lag(0.2)}),
    "delay 1": (P, {"delay": 0.01}),
    "delay 3": (P, {"delay": 0.03}),
    "delay 10": (P, {"delay": 0.1}),
}
NOISE = (0.0, 0.01, 0.03, 0.05)


def _run(name, noise, seed=1):
    plant, extra = FAMILY[name]
    sc = pc.Scenario(params=plant, t_end=30.0, physical=ST0, noise_std=noise * REF, seed=seed,
                     **extra)
    return pc.simulate(sc, controller="physical", engine="digital"), plant


def _group_errors(ph, plant):
    """Relative errors and standard errors of the groups against the plant's own groups."""
    a, b, t, k = np.exp(phys.log_parameters(plant))
    truth = {"alpha": a, "beta_over_kappa": b / k, "tau": t}
    err = {g: ph[g] / v - 1.0 for g, v in truth.items()}
    se = {g: ph[f"se_{g}"] for g in truth}
    return err, se


def _confidently_wrong(err, se):
    """Per sample: some reading more than 10% and more than three of its standard errors off
    (the error compared in the log, the unit of the standard errors)."""
    bad = np.zeros_like(next(iter(err.values())), dtype=bool)
    for g in err:
        bad |= (np.abs(err[g]) > 0.10) & (np.abs(np.log1p(err[g])) > 3.0 * se[g])
    return bad


@pytest.mark.parametrize("noise", NOISE)
@pytest.mark.parametrize("name", list(FAMILY))
def test_never_identifiable_and_valid_while_confidently_wrong(name, noise):
    res, plant = _run(name, noise)
    ph = res.physical
    err, se = _group_errors(ph, plant)
    bad = _confidently_wrong(err, se)
    claimed = ph["identifiable"] & ph["valid"]
    assert not np.any(bad & claimed), (
        f"{name}, {noise:.0%} noise: identifiable and valid at t = "
        f"{res.time[bad & claimed][:5]} s with a reading >10% and >3 SE off")
    # the conditional readings with the plant's true geometry are as good as the groups
    g = phys.health_series(np.zeros((1, phys.state_size(ST0))) + phys.initial_state(ST0), ST0,
                           h=plant.h, delta=plant.delta, Cm=plant.Cm)
    assert g["h_assumed"][0] == plant.h and g["delta_assumed"][0] == plant.delta


@pytest.mark.parametrize("noise", NOISE)
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_no_false_alarm_on_the_nominal_plant(noise, seed):
    res, plant = _run("nominal", noise, seed)
    ph = res.physical
    late = res.time >= 15.0
    # from 15 s (five excitation windows of 10 s after the start, as the README's metrics) the
    # model must be shown valid and identifiable at every sample
    assert np.all(ph["valid"][late]), ph["residual_ratio"][late].max()
    assert np.all(ph["identifiable"][late])
    err, se = _group_errors(ph, plant)
    assert not np.any(_confidently_wrong(err, se)[late])


@pytest.mark.parametrize("name", ["sensor 30 ms", "delay 3", "sensor 200 ms", "delay 10"])
def test_structural_mismatch_is_marked_invalid(name):
    # noise-free: the readings are biased 13-110% with standard errors of a few percent, and the
    # model must be marked invalid over the whole second half of the run
    res, _ = _run(name, 0.0)
    late = res.time >= 15.0
    assert not np.any(res.physical["valid"][late])


def test_unmodelled_lag_measures_the_delay():
    # noise-free, 3 samples (30 ms) of delay: the instrumental-variable lag finds it within a
    # third (the estimator absorbs part of it in biased groups; measured 29 ms)
    res, _ = _run("delay 3", 0.0)
    lag = res.physical["unmodelled_lag"][-1]
    assert 0.02 < lag < 0.04


def test_geometry_cases_read_right_groups_and_conditional_D_C():
    # h x1.3: the groups are right (within 1% noise-free), D and C under the nominal geometry
    # are off by exactly the assumption (h^2 and h/delta), and with the true geometry right
    res, plant = _run("h x1.3", 0.0)
    ph = res.physical
    err, _ = _group_errors(ph, plant)
    for g in err:
        # 2%: the truncation of the controller's 20-mode series and the held kappa leave the
        # groups within 1% on this case (measured 0.2%)
        assert abs(err[g][-1]) < 0.02, g
    assert ph["h_assumed"][-1] == P.h
    assert abs(ph["D"][-1] / plant.D - 1.0 / 1.69) < 0.02     # D assuming h = nominal
    st = phys.PhysicalSettings.from_params(P)
    x = np.zeros(phys.state_size(st))
    L = phys.layout(st.n_modes)
    x = phys.initial_state(st)
    x[L["theta"]] = np.log([ph["alpha"][-1], ph["beta"][-1], ph["tau"][-1], ph["kappa"][-1]])
    h = phys.health(x, st, h=plant.h, delta=plant.delta, Cm=plant.Cm)
    assert abs(h["D"] / plant.D - 1.0) < 0.02
    assert abs(h["C"] / plant.C - 1.0) < 0.02
    assert abs(h["R"] / plant.R - 1.0) < 0.02


def test_groups_come_first():
    st = phys.PhysicalSettings.from_params(P, n_modes=10)
    h = phys.health(phys.initial_state(st), st)
    assert list(h)[:5] == ["tau", "alpha", "beta_over_kappa", "kappa", "beta"]
    assert list(phys.HEALTH_FIELDS)[:3] == ["tau", "alpha", "beta_over_kappa"]
    assert "valid" in phys.HEALTH_FIELDS and "identifiable" in phys.HEALTH_FIELDS


def test_health_series_without_signals_is_not_shown_valid():
    st = phys.PhysicalSettings.from_params(P, n_modes=10)
    h = phys.health_series(phys.initial_state(st, (4,)), st)
    assert not np.any(h["valid"]) and np.all(np.isnan(h["unmodelled_lag"]))
    assert set(h) == set(phys.HEALTH_FIELDS)


@pytest.mark.parametrize("kw, match", [({"h": -1.0}, "h"), ({"delta": 0.0}, "delta"),
                                       ({"Cm": float("nan")}, "Cm")])
def test_bad_geometry_is_refused(kw, match):
    st = phys.PhysicalSettings.from_params(P, n_modes=10)
    with pytest.raises(ValueError, match=match):
        phys.health(phys.initial_state(st), st, **kw)


@pytest.mark.parametrize("field, value", [("validity_lag", 0.0), ("validity_noise_ratio", 1.0),
                                          ("validity_floor", -0.1)])
def test_bad_validity_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        ST0.replace(**{field: value})


def test_validity_refuses_bad_shapes():
    st = phys.PhysicalSettings.from_params(P, n_modes=10)
    with pytest.raises(ValueError, match="y_measured"):
        phys.validity(phys.initial_state(st, (5,)), st, 0.01, np.zeros(4))
    with pytest.raises(ValueError, match="dt"):
        phys.validity(phys.initial_state(st, (5,)), st, -0.01, np.zeros(5))


def test_digital_physical_health_has_valid_and_matches_the_series():
    sc = pc.Scenario(params=P, t_end=20.0, noise_std=0.01 * REF, seed=1)
    d = pc.regulator.DigitalPhysical(P, dt=sc.dt, noise_std=sc.noise_std)
    res = pc.simulate(sc, controller=d, engine="digital")
    h = d.health
    assert list(h)[:3] == ["tau", "alpha", "beta_over_kappa"]
    assert h["valid"] is True and h["identifiable"] is True
    assert h["valid"] == bool(res.physical["valid"][-1])
    # the online lag from the kept history (15 s) and the series' (20 s) share the last 10 s
    # window; only the instrument's filter start differs, a transient of 4/lambda_f = 0.8 s
    # that has decayed by exp(-5 * 5 s) before the window starts
    assert abs(h["unmodelled_lag"] - res.physical["unmodelled_lag"][-1]) < 1e-4
    g = d.health_with(h=1.3 * P.h)
    assert abs(g["D"] / h["D"] - 1.69) < 1e-12
    assert g["h_assumed"] == 1.3 * P.h and h["h_assumed"] == P.h


def test_noise_level_estimate():
    rng = np.random.default_rng(3)
    t = np.arange(3000) * 0.01
    y = 1e-4 * np.sin(1.5 * t) + 2e-6 * rng.standard_normal(t.size)
    y[::100] = np.nan                         # dropouts are skipped
    # 5%: the MAD of 3000 Gaussian samples scatters by about 1/sqrt(3000) x 1.4 = 2.5%
    assert abs(phys.noise_level(y) / 2e-6 - 1.0) < 0.05
    assert phys.noise_level([1.0, np.nan]) == 0.0


def test_digital_physical_without_history_reports_not_tested():
    d = pc.regulator.DigitalPhysical(P, dt=0.01, history=False)
    for _ in range(200):
        d.step(0.0, 1e-5)
    h = d.health
    assert h["valid"] is False and np.isnan(h["unmodelled_lag"])
    with pytest.raises(TypeError, match="history"):
        pc.regulator.DigitalPhysical(P, dt=0.01, history="yes")

"""The physical law designed from what is known (``design_physical``): the frozen-loop analysis
against closed-loop simulation, the design against the STR on lab effects, and the regressor's
known dynamics (consistent filtering) against the estimates' bias."""

import math

import control as ct
import numpy as np
import pytest

import polyctl as pc
from polyctl.regulator import physical as ph
from polyctl.regulator.blocks import physical_block
from polyctl.regulator.physical_design import design_physical, frozen_physical_loop
from polyctl.sim.studies import bender_mode, lab_effects_table, physical_design_for, sensor_lag

P = pc.ActuatorParams.paper()
AMP = pc.scenarios.paper().reference_amplitude


def err_pct(r):
    """RMS tracking error from 15 s [% of the reference amplitude]; inf for a non-finite run."""
    m = r.time >= 15.0
    if not np.all(np.isfinite(r.y)):
        return math.inf
    return float(np.sqrt(np.mean((r.y[m] - r.y_model[m]) ** 2)) / AMP * 100.0)


def run(sc, ctrl="physical", settings=None):
    if settings is not None:
        sc = sc.replace(physical=settings)
    return pc.simulate(sc, ctrl, engine="digital", supervisor=False)


def test_nothing_declared_is_the_default_law():
    d = design_physical(P, 0.01)
    assert (d.lam, d.lowpass_cutoff, d.limited_by, d.met) == (20.0, 20.0, "nothing", True)
    assert d.settings == ph.PhysicalSettings.from_params(P)  # the paper's numbers unchanged
    assert d.sensitivity_peak <= 2.0 and d.disk_margin == pytest.approx(1.0 / d.sensitivity_peak)


def test_the_frozen_loop_at_dc_is_the_analytic_gain():
    # L(0) = K(0) P(0) = (alpha lam - beta/(1 + kappa)) Cm C (1 + kappa) = lam R C (1 + kappa) - 1
    for lam in (1.0, 20.0):
        L0 = frozen_physical_loop(P, [0.0], lam=lam, lowpass_cutoff=20.0, dt=0.01, delay=0.3)[0]
        assert L0 == pytest.approx(lam * P.R * P.C * (1.0 + P.h / P.delta) - 1.0, rel=1e-12)


@pytest.mark.parametrize("kw, unstable", [
    (dict(mechanics=bender_mode(2.0)), True),
    (dict(delay=0.2), True),
    (dict(mechanics=bender_mode(10.0)), False),
    (dict(delay=0.02), False),
])
def test_the_frozen_analysis_predicts_the_frozen_loop(kw, unstable):
    # the frozen law (no adaptation) at lam = 20: the Nyquist test of design_physical against
    # the closed loop on the exact plant; unstable runs grow past 100% of the reference
    sc = pc.scenarios.paper(**kw)
    d = design_physical(P, 0.01, mechanics=sc.mechanics, delay=sc.delay)
    assert (d.limited_by == "stability") == unstable
    e = err_pct(run(sc, "physical_fixed"))
    assert (e > 100.0) == unstable, e


@pytest.mark.parametrize("kw", [
    dict(mechanics=bender_mode(1.5)), dict(mechanics=bender_mode(2.0)),
    dict(mechanics=bender_mode(3.0)), dict(delay=0.1), dict(delay=0.2),
    dict(sensor=sensor_lag(0.1))])
def test_designed_for_what_is_known_it_survives_and_beats_the_str(kw):
    # measured: 0.83 / 0.33 / 0.13 / 0.49 / 1.01 / 2.95% against the STR's 1.62 / 1.53 / 1.46 /
    # 2.20 / 3.05 / 3.79%: at least 1.3x better, asserted as "better"
    sc = pc.scenarios.paper(**kw)
    d = physical_design_for(sc)
    assert d.met
    designed, str_ = err_pct(run(sc, settings=d.settings)), err_pct(run(sc, "str"))
    assert designed < str_, (designed, str_)
    assert np.max(np.abs(run(sc, settings=d.settings).V)) < 1.0  # no kV commands


def test_where_the_targets_cannot_be_met_it_says_so():
    # a 1 Hz mode (zeta 0.05) inside the law's band: the most robust candidate, met=False
    d = physical_design_for(pc.scenarios.paper(mechanics=bender_mode(1.0)))
    assert not d.met and d.sensitivity_peak > 2.0


def test_noise_bounds_the_voltage_it_causes():
    noise = 0.05 * AMP
    d = design_physical(P, 0.01, noise_std=noise)
    assert d.limited_by == "noise" and noise * d.noise_gain <= 0.05
    assert design_physical(P, 0.01).noise_gain > d.noise_gain


def test_known_delay_and_lag_remove_the_estimates_bias():
    # 10 samples of delay: D and R 65% / 56% off without, within 1.5% / 2.1% with the delay
    # through the regressor's voltage (measured); asserted at 5% and 30%
    sc = pc.scenarios.paper(delay=0.1)
    base = physical_design_for(sc).settings
    for st, ok in ((base, False), (base.replace(known_delay=0.1), True)):
        r = run(sc, settings=st)
        worst = max(abs(r.physical[k][-1] / r.plant_params[k][-1] - 1.0) for k in ("D", "R", "C"))
        assert (worst < 0.05) if ok else (worst > 0.3), worst


def test_known_dynamics_are_checked_and_refused_where_not_supported():
    st = ph.PhysicalSettings.from_params(P, known_dynamics=sensor_lag(0.03), known_delay=0.02)
    assert st.known_order == 1 + st.pade_order and st.pade_order >= 1
    assert st.replace(lam=5.0).known_dynamics == st.known_dynamics  # stored form round-trips
    assert ph.state_size(st) == ph.state_size(ph.PhysicalSettings.from_params(P)) + st.known_order + 1
    with pytest.raises(ValueError, match="continuous form"):
        physical_block(st)
    for bad, kind in ((ct.tf([1.0], [1.0, -1.0]), ValueError), (ct.tf([1.0], [1.0, 1.0], 0.01), ValueError),
                      ("lag", TypeError), (ct.tf([1.0], [1.0]), ValueError)):
        with pytest.raises(kind, match="known_dynamics"):
            ph.PhysicalSettings.from_params(P, known_dynamics=bad)
    with pytest.raises(ValueError, match="known_delay"):
        ph.PhysicalSettings.from_params(P, known_delay=-0.01)


def test_bad_design_arguments_are_named():
    for kw, match in ((dict(sensitivity_max=1.0), "sensitivity_max"), (dict(lam=5.0), "lam"),
                      (dict(delay=-1.0), "delay"), (dict(mechanics=ct.tf([1.0], [1.0, -2.0])), "mechanics"),
                      (dict(noise_voltage_max=0.0), "noise_voltage_max")):
        with pytest.raises(ValueError, match=match):
            design_physical(P, 0.01, **kw)
    with pytest.raises(TypeError, match="base"):
        design_physical(P, 0.01, base="settings")


def test_the_lab_effects_table_runs_the_designed_law():
    kw = dict(controllers=["physical"], t_end=30.0, names=["mode 2 Hz", "delay 20"], supervisor=False)
    raw, designed = lab_effects_table(**kw), lab_effects_table(design=True, **kw)
    assert [r["diverged"] for r in raw] == [True, True]  # the default law, unsupervised
    assert [r["diverged"] for r in designed] == [False, False]

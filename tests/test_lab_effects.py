"""The lab-effects study: each controller on the actuator as it is in the lab
(:mod:`polyctl.sim.studies`).

One table of 4 controllers x 4 effects at t_end = 20 s (error from 15 s to 20 s, the window of
the 30 s study shortened), about a minute on two cores."""

import math

import control as ct
import pytest

import polyctl as pc
from polyctl.sim import studies
from polyctl.sim.studies import (
    LAB_EFFECT_NAMES,
    NONLINEAR_EFFECT_NAMES,
    lab_effects,
    lab_effects_table,
)

CONTROLLERS = ("str", "fixed", "physical", "physical_fixed")
NAMES = ("ideal", "mode 5 Hz", "delay 20", "mode 2 Hz")


@pytest.fixture(scope="module")
def table():
    return lab_effects_table(CONTROLLERS, t_end=20.0, names=NAMES)


def test_the_family_has_every_effect_on_the_paper_case():
    effects = lab_effects()
    assert tuple(e.name for e in effects) == LAB_EFFECT_NAMES
    by = {e.name: e.scenario for e in effects}
    for e in effects:
        assert e.scenario.name == e.name and e.effect
        if e.name not in NONLINEAR_EFFECT_NAMES or e.name == "hysteresis":
            assert e.scenario.change_times == (10.0,)       # the paper's D x 0.8 at 10 s
    # the nonlinear plants: a large-signal actuator follows its level (no schedule of D)
    for name in ("large signal", "large stroke", "lab actuator"):
        assert by[name].large_signal is not None and by[name].change_times == ()
    assert by["hysteresis"].hysteresis is not None and by["lab actuator"].hysteresis is not None
    lab = by["lab actuator"]
    assert lab.mechanics is not None and lab.sensor is not None and lab.delay_samples() == 3
    assert [by[f"delay {n}"].delay_samples() for n in (1, 3, 10, 20)] == [1, 3, 10, 20]
    assert not by["ideal"].has_extra_dynamics and by["ideal"].noise_std == 0
    assert by["noise 3%"].noise_std == pytest.approx(0.03 * by["ideal"].reference_amplitude)
    assert by["limit 0.4 V"].str_settings.v_limit == 0.4
    # the voltage limit reaches the physical controllers too
    assert pc.sim.physical_settings(by["limit 0.4 V"], "physical").v_limit == 0.4
    # creep: a slow extra gain of 20% as mechanics, DC gain 1.2
    assert float(ct.dcgain(by["creep 20%"].mechanics)) == pytest.approx(1.2, rel=1e-12)
    c = by["combined"]
    assert c.mechanics is not None and c.sensor is not None and c.delay_samples() == 3
    with pytest.raises(ValueError, match="unknown lab effects"):
        lab_effects(names=["mode 4 Hz"])
    with pytest.raises(ValueError, match="15 s"):
        lab_effects(t_end=15.0)


def test_one_row_per_scenario_and_controller_in_order(table):
    assert [(r["scenario"], r["controller"]) for r in table] == [
        (s, c) for s in NAMES for c in CONTROLLERS]
    assert table.scenarios() == list(NAMES) and table.controllers() == list(CONTROLLERS)
    text = str(table)
    assert all(s in text for s in NAMES) and all(c in text for c in CONTROLLERS)
    assert table.to_markdown().count("\n") == len(NAMES) + 1


def test_no_nan_is_silent(table):
    for r in table:
        if not (math.isfinite(r["rms_err_pct"]) and math.isfinite(r["peak_V"])):
            assert r["diverged"], r
        if r["failure"]:
            assert r["diverged"] and math.isnan(r["rms_err_pct"]), r
        if r["rms_err_pct"] > studies.DIVERGED_PCT:
            assert r["diverged"], r


def test_a_5_hz_mode_costs_every_controller_little(table):
    # measured mode 5 Hz / ideal: 1.02 (str), 0.99 (fixed), 1.21 (physical), 0.99
    # (physical_fixed) at 30 s; 1.02, 0.99, 1.17, 0.98 at 20 s; 2x leaves room for other
    # machines and seeds
    for c in CONTROLLERS:
        ideal, mode = table.row("ideal", c), table.row("mode 5 Hz", c)
        assert not ideal["diverged"] and not mode["diverged"], c
        assert mode["rms_err_pct"] < 2.0 * ideal["rms_err_pct"], c


def test_a_20_sample_delay_degrades_every_controller(table):
    # measured at 20 s: str 1.8 -> 3.3%, fixed 2.7 -> 6.4%, physical 0.07 -> 50%,
    # physical_fixed diverges; at least 1.5x worse (or diverged) for each
    for c in CONTROLLERS:
        ideal, late = table.row("ideal", c), table.row("delay 20", c)
        assert late["diverged"] or late["rms_err_pct"] > 1.5 * ideal["rms_err_pct"], c


def test_unsupervised_the_physical_law_breaks_where_the_str_survives():
    # the finding of the study (README, notebook 08): with a 2 Hz mode or a 20-sample delay the
    # STR and the fixed law track within a few % (measured 1.5-6.4%; 10% bound) while the
    # physical law, adapting or frozen and run as it is, breaks. At 30 s all four of those
    # diverge with kV commands; at 20 s the adapting law under the delay is still on its way
    # (measured 50% with 4.9 V, growing), so "breaks" here is: diverged or more than 10x the
    # STR's error
    raw = lab_effects_table(("str", "physical", "physical_fixed"), t_end=20.0,
                            names=("mode 2 Hz", "delay 20"), supervisor=False)
    for name in ("mode 2 Hz", "delay 20"):
        str_err = raw.row(name, "str")["rms_err_pct"]
        assert not raw.row(name, "str")["diverged"] and str_err < 10.0
        for c in ("physical", "physical_fixed"):
            r = raw.row(name, c)
            assert r["diverged"] or r["rms_err_pct"] > 10.0 * str_err, (name, r)
            assert r["fallback"] == "", r  # nothing supervised, nothing declared


def test_supervised_nothing_diverges_and_each_fallback_is_named(table):
    # the default digital engine runs each law behind the supervisor: where the physical law
    # breaks, it declares the failure (a limit cycle between the 1 V limits), hands over to the
    # fixed law and the run tracks as the fixed law does (measured 2.7-7.1% at 30 s; the STR's
    # bound of 10% holds)
    for name in ("mode 2 Hz", "delay 20"):
        for c in CONTROLLERS:
            r = table.row(name, c)
            assert not r["diverged"] and r["rms_err_pct"] < 10.0, (name, r)
            assert r["peak_V"] <= pc.regulator.V_LIMIT_DEFAULT, (name, r)
        assert table.row(name, "physical_fixed")["fallback"], name
    assert table.row("mode 2 Hz", "physical")["fallback"].startswith("limit_cycle")
    # where the laws work, the supervisor stays silent
    for name in ("ideal", "mode 5 Hz"):
        for c in CONTROLLERS:
            assert table.row(name, c)["fallback"] == "", (name, c)


def test_the_physical_law_is_the_best_on_the_ideal_plant(table):
    # and on the ideal plant the physical law is the best (measured 0.07% against the STR's 1.8%
    # at 20 s, 0.040% against 1.39% at 30 s)
    assert table.row("ideal", "physical")["rms_err_pct"] < 0.2 * table.row("ideal", "str")[
        "rms_err_pct"]


def test_the_nonlinear_rows_run_on_both_sampled_data_engines_with_one_error_window():
    # one mode count for both (a batched sweep gives one to those that leave it to the default)
    kw = dict(t_end=16.0, names=["large signal", "hysteresis"], n_modes=13)
    a = lab_effects_table(("str", "physical"), engine="sampled", **kw)
    b = lab_effects_table(("str", "physical"), supervisor=False, **kw)
    for ra, rb in zip(a, b):
        assert math.isfinite(ra["rms_err_pct"]) and not ra["diverged"]
        # the sampled engine runs them in the digital engine's loop: the same numbers
        assert ra["rms_err_pct"] == rb["rms_err_pct"] and ra["peak_V"] == rb["peak_V"]
    # the study's window (from 15 s) is the metrics' window after the paper's change (10 s + 5 s)
    ideal = lab_effects_table(("str",), t_end=16.0, names=["ideal"], engine="sampled")
    m = pc.simulate(lab_effects(t_end=16.0, names=["ideal"])[0].scenario, "str").metrics
    assert ideal.row("ideal", "str")["rms_err_pct"] == pytest.approx(
        100 * m["rms_err_after_rel"], rel=1e-12)

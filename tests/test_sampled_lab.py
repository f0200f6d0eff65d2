"""The batched sampled engine on the lab's plants: mechanics, a sensor, a transport delay and a
plant of the scenario's own, against the digital engine (one controller step per sample against
the exactly sampled plant, :mod:`polyctl.sim.plants`) and a loop built by hand with
python-control, on both backends of the per-sample loop."""

import control as ct
import numpy as np
import pytest

import polyctl as pc
from polyctl import compiled
from polyctl.sim import controllers as controllers_mod
from polyctl.sim import sampled as E
from polyctl.sim.sampled import simulate_batch
from polyctl.sim.schedules import LinearDrift
from polyctl.sim.studies import bender_mode, lab_effects_table, sensor_lag

P = pc.ActuatorParams.paper()
DT = 0.01

#: Both loops of the sampled engine. Skipped only in a run with --without-numba; where numba is
#: simply missing the compiled one fails loudly.
BACKENDS = [pytest.param("numba", marks=pytest.mark.skipif(
    getattr(compiled, "TURNED_OFF", False), reason="run with --without-numba")), "numpy"]

#: RMS of y_sampled - y_digital [1 of the reference amplitude] for the STR family. The two
#: engines sample the plant and its extra dynamics exactly (the same ZOH of the same chain, the
#: same FIFO of held voltages) and differ only in how the law's filters are discretised: 3e-6 to
#: 7e-6 on the ideal plant, measured 1.6e-6 to 9e-6 with each element below. The issue's target is
#: the engines' present agreement, 0.3% at 10 ms; 1e-4 is tighter by 30x so that the test sees a
#: delay one sample off (measured 2e-3 for the STR) or a sensor left out of the measurement.
STR_RMS = 1e-4

#: The same for the physical family: both engines run the one scalar step of the controller, so
#: they differ by rounding that the loop carries: measured 7e-13 (ideal), 9e-12 (sensor), 4e-11
#: (20 samples of delay), 7e-10 (the 5 Hz mode, whose light damping amplifies it). 1e-8 leaves a
#: decade over the largest.
PHYS_RMS = 1e-8

#: The elements: a bender mode (mechanics), a first-order sensor, delays of 1 to 20 samples and
#: all together. The 2 Hz mode is run with the STR family only: the physical laws diverge on it
#: (the study's finding), where rounding differences grow with the run.
ELEMENTS = {
    "mode 5 Hz": dict(mechanics=bender_mode(5.0)),
    "mode 2 Hz": dict(mechanics=bender_mode(2.0)),
    "sensor 30 ms": dict(sensor=sensor_lag(0.03)),
    "delay 1": dict(delay=0.01),
    "delay 3": dict(delay=0.03),
    "delay 20": dict(delay=0.2),
    "combined": dict(mechanics=bender_mode(5.0), sensor=sensor_lag(0.03), delay=0.03),
}


def rms_rel(a, b, amp):
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2))) / amp


def base():
    """The paper's case on a short horizon: D x 0.8 at 4 s, 12 s in all."""
    return pc.scenarios.paper(t_end=12.0, change_at=4.0)


def _controllers(name):
    return ("str", "fixed") if name == "mode 2 Hz" else ("str", "fixed", "physical",
                                                          "physical_fixed")


@pytest.fixture(scope="module")
def digital_runs():
    """The digital engine's runs of every element and controller, unsupervised."""
    return {(name, c): pc.simulate(base().replace(**extra), c, engine="digital",
                                   supervisor=False)
            for name, extra in ELEMENTS.items() for c in _controllers(name)}


@pytest.mark.parametrize("backend", BACKENDS)
def test_each_lab_element_agrees_with_the_digital_engine(backend, digital_runs):
    for name, extra in ELEMENTS.items():
        sc = base().replace(**extra)
        amp = sc.reference_amplitude
        for c in _controllers(name):
            d = digital_runs[name, c]
            s = pc.simulate(sc, c, backend=backend)
            assert s.engine == "sampled"
            tol = PHYS_RMS if c.startswith("physical") else STR_RMS
            assert rms_rel(s.y, d.y, amp) < tol, (name, c)
            # the voltage too (its scale is the loop's, 1 V; same bound relative to it)
            assert rms_rel(s.V, d.V, 1.0) < tol, (name, c)


def test_the_true_displacement_is_judged_and_the_sensor_reading_fed_back():
    # a slow sensor (200 ms): what the metrics judge (y, after the mechanics) differs from what
    # the sensor reads by far more than the engines' agreement
    sc = base().replace(sensor=sensor_lag(0.2))
    s = pc.simulate(sc, "fixed", backend="numpy")
    d = pc.simulate(sc, "fixed", engine="digital", supervisor=False)
    amp = sc.reference_amplitude
    assert rms_rel(s.y, d.y, amp) < STR_RMS
    assert rms_rel(d.y, d.y_measured, amp) > 100 * STR_RMS  # the reading lags the truth
    # and without the sensor the loop is another one
    free = pc.simulate(base(), "fixed", backend="numpy")
    assert rms_rel(s.y, free.y, amp) > 100 * STR_RMS


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_plant_of_its_own_agrees_with_the_digital_engine(backend):
    G = ct.tf([2.0, 4.0], [1.0, 3.0, 2.0])           # order 2, relative degree one
    design = pc.STRSettings.for_plant(ct.tf([3.0, 4.0], [1.0, 2.5, 2.0]))  # a wrong model
    cases = [pc.Scenario(plant=G, t_end=10.0),
             pc.Scenario(plant=G, t_end=10.0, settings=design),
             pc.Scenario(plant=G, t_end=10.0, sensor=sensor_lag(0.03), delay=0.05),
             pc.Scenario(plant=G, t_end=10.0, mechanics=bender_mode(5.0))]
    for sc in cases:
        for c in ("str", "fixed"):
            d = pc.simulate(sc, c, engine="digital", supervisor=False)
            s = pc.simulate(sc, c, engine="sampled", backend=backend)
            # measured 8e-16 (fixed) to 5e-6 (str): as on the actuator (STR_RMS)
            assert rms_rel(s.y, d.y, sc.reference_amplitude) < STR_RMS, (sc, c)
            assert s.plant_params == {} and np.all(np.isfinite(s.y))


def test_the_sampled_engine_equals_a_hand_built_python_control_loop():
    # mechanics, sensor and 3 samples of delay, built by hand: python-control's interconnect by
    # signal name, its ZOH sampling and a FIFO of three held voltages, with the package's
    # DigitalPhysical (frozen) and DigitalSTR (fixed) stepped on the sensor's reading
    bender, laser = bender_mode(5.0), sensor_lag(0.03)
    sc = pc.scenarios.paper_nominal(t_end=8.0).replace(mechanics=bender, sensor=laser,
                                                       delay=0.03)
    n = int(round(sc.t_end / DT))
    act = pc.modal_plant(P, sc.plant_modes)
    act = ct.ss(act.A, act.B, act.C[:1], act.D[:1], inputs="V", outputs="ya", name="act")
    mech = ct.ss(bender, inputs="ya", outputs="y", name="bender")
    sens = ct.ss(laser, inputs="y", outputs="ys", name="laser")
    chain = ct.interconnect([act, mech, sens], inplist=["V"], inputs=["V"],
                            outlist=["bender.y", "laser.ys"], outputs=["y", "ys"])
    Sd = ct.sample_system(ct.ss(chain), DT, "zoh")
    A, B, C = np.asarray(Sd.A), np.asarray(Sd.B)[:, 0], np.asarray(Sd.C)
    r, _ = sc.input_samples(np.arange(n + 1) * DT)

    def by_hand(ctrl):
        x = np.zeros(A.shape[0])
        fifo = [0.0, 0.0, 0.0]
        ys = []
        for k in range(n + 1):
            ys.append(float(C[0] @ x))
            fifo.append(ctrl.step(float(C[1] @ x), r[k]))
            x = A @ x + B * fifo.pop(0)
        return np.array(ys)

    amp = sc.reference_amplitude
    phys = controllers_mod.digital_controller("physical_fixed", sc, DT)
    s = pc.simulate(sc, "physical_fixed", backend="numpy")
    # the same controller arithmetic on two exact discretisations of the same chain (the
    # engine's and scipy's expm through python-control): rounding, carried by the loop
    assert np.max(np.abs(by_hand(phys) - s.y)) < PHYS_RMS * amp
    fixed = pc.DigitalSTR(P, DT, sc.str_settings, adapt=False)
    s = pc.simulate(sc, "fixed", backend="numpy")
    assert rms_rel(by_hand(fixed), s.y, amp) < STR_RMS   # the law's filters: STR_RMS


def test_a_batch_with_sensors_and_delays_equals_its_single_runs():
    # the true displacement replayed per scenario of a batch, the shift register per scenario:
    # batch and single runs do the same arithmetic (test_engine.BATCH_RTOL, 1e-12 of the peak)
    scs = [pc.scenarios.paper(t_end=6.0, change_at=c).replace(sensor=sensor_lag(0.03),
                                                              delay=0.03, name=f"at {c}")
           for c in (2.0, 4.0)]
    for backend in ("numpy",) + (() if getattr(compiled, "TURNED_OFF", False) else ("numba",)):
        for c in ("str", "physical"):
            batch = (simulate_batch(scs, c, backend=backend) if c == "str" else
                     pc.sim.physical_loop.simulate_physical_batch(scs, c, backend=backend))
            for sc, b in zip(scs, batch):
                one = pc.simulate(sc, c, backend=backend)
                peak = np.max(np.abs(one.y))
                assert np.max(np.abs(b["y"] - one.y)) <= 1e-12 * peak, (backend, c, sc.name)


def test_what_the_sampled_engine_cannot_run_exactly_is_refused_before_any_work():
    sc = base()
    with pytest.raises(ValueError, match="whole number of samples"):      # as the digital engine
        pc.simulate(sc.replace(delay=0.005), "str")
    with pytest.raises(ValueError, match="whole number of samples"):      # the dt option's too
        pc.simulate(sc.replace(delay=0.01), "str", dt=0.004)
    G = ct.tf([2.0, 4.0], [1.0, 3.0, 2.0])
    own = pc.Scenario(plant=G, t_end=10.0)
    for c in ("oracle", "physical", "physical_fixed"):
        with pytest.raises(ValueError, match="true actuator"):
            pc.simulate(own, c, engine="sampled")

def test_a_discrete_or_nonlinear_plant_of_its_own_runs_in_the_digital_loop():
    # no exact linear block: the sampled engine runs them as the digital engine does,
    # unsupervised (the same arithmetic), where it refused them before
    discrete = pc.Scenario(plant=ct.tf([0.02], [1.0, -0.98], DT), t_end=4.0,
                           settings=pc.STRSettings.for_plant(ct.tf([2.0], [1.0, 2.0])))
    cubic = ct.nlsys(lambda t, x, u, p: -x - x ** 3 + u, lambda t, x, u, p: x,
                     inputs="V", outputs="y", states=1)
    nonlinear = pc.Scenario(plant=cubic, t_end=4.0,
                            settings=pc.STRSettings.for_plant(ct.tf([1.0], [1.0, 1.0])))
    for sc in (discrete, nonlinear):
        a = pc.simulate(sc, "str", engine="sampled")
        b = pc.simulate(sc, "str", engine="digital", supervisor=False)
        assert a.engine == "sampled" and np.array_equal(a.y, b.y) and np.ptp(a.y) > 0
        with pytest.raises(ValueError, match="true actuator|physical model"):
            pc.simulate(sc, "physical", engine="sampled")
    # supervised (the digital engine's default) on a plant without a DC gain to tell: the fallback
    # is 0 V; here nothing fails, so the run is the unsupervised one
    sup = pc.simulate(nonlinear, "str", engine="digital")
    assert sup.events == [] and np.array_equal(sup.y, a.y)


def test_the_oracle_runs_with_the_lab_elements():
    # the oracle's law follows the true actuator; with a 5 Hz mode and a delay it still tracks
    # as on the ideal plant (measured 0.80x the ideal run's error; 2x bound)
    ideal = pc.simulate(base(), "oracle", backend="numpy")
    lab = pc.simulate(base().replace(mechanics=bender_mode(5.0), delay=0.03), "oracle",
                      backend="numpy")
    assert lab.metrics["rms_err_after_rel"] < 2.0 * ideal.metrics["rms_err_after_rel"]


def test_the_lab_effects_table_runs_on_the_sampled_engine():
    names = ["ideal", "delay 3", "combined"]
    ctrls = ["str", "physical_fixed"]
    s = lab_effects_table(ctrls, t_end=16.0, names=names, engine="sampled")
    d = lab_effects_table(ctrls, t_end=16.0, names=names, supervisor=False)
    for name in names:
        for c in ctrls:
            a, b = s.row(name, c), d.row(name, c)
            assert a["diverged"] == b["diverged"]
            # an RMS error of about 1% of the reference, from runs within STR_RMS of each other
            # (measured agreement of the metric: 1e-4 relative); 1e-2 relative
            assert a["rms_err_pct"] == pytest.approx(b["rms_err_pct"], rel=1e-2), (name, c)
    with pytest.raises(ValueError, match="supervisor"):
        lab_effects_table(ctrls, t_end=16.0, names=names, engine="sampled", supervisor=True)


def test_a_sweep_mixes_plants_of_their_own_with_the_actuator():
    # both engines prepare the sampling rule of a sweep's scenarios at once: a plant of its own
    # has its own design there, and is left out of the actuator's common mode count
    own = pc.Scenario(plant=ct.tf([2.0, 4.0], [1.0, 3.0, 2.0]), t_end=4.0, name="own")
    scs = [own, pc.scenarios.paper(t_end=4.0), pc.scenarios.paper(t_end=4.0, change_at=2.0)]
    for engine in ("sampled", "digital"):
        runs = pc.sweep(scs, "fixed", engine=engine, progress=False)
        assert [type(r).__name__ for r in runs] == ["SimulationResult"] * 3, engine
        assert runs[0].plant_params == {} and runs[1].plant_params["D"].size == 401


def test_a_drifting_plant_with_the_lab_elements_agrees_with_the_digital_engine():
    # 162 plant levels: the bulk (affine) build of the linear block with the mechanics and the
    # sensor in series, checked against the block built level by level, then the loop
    sc = pc.Scenario(params=P, t_end=12.0, mechanics=bender_mode(5.0), sensor=sensor_lag(0.03),
                     delay=0.03, schedule=LinearDrift(P, 2.0, 10.0, R=1.5, C=0.7, Cm=0.8, D=0.7))
    st, n = sc.str_settings, sc.plant_modes
    fam = E._family(E._family_key(sc, st, n, DT), P, st, n, E._extra(sc, DT))
    assert fam.affine
    _, levels = sc.plant_levels(np.arange(1201) * DT)
    assert len(levels) > E._DIRECT_LEVELS
    for p in levels[::40]:
        direct = E._block_rows(p, P, n, st, E._extra(sc, DT))
        # 1e-11 of the largest entry: rounding of the affine fit (sampled._Family)
        assert np.max(np.abs(fam.rows([p])[0] - direct)) <= 1e-11 * np.max(np.abs(direct))
    amp = sc.reference_amplitude
    for c in ("str", "physical_fixed"):
        d = pc.simulate(sc, c, engine="digital", supervisor=False)
        s = pc.simulate(sc, c, backend="numpy")
        # measured 3.8e-6 (str) and 3.9e-11 (physical_fixed)
        assert rms_rel(s.y, d.y, amp) < (PHYS_RMS if c.startswith("physical") else STR_RMS)

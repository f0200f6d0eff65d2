"""The controller and plant protocols: your own controller object, python-control controllers
(discrete on the digital engine, continuous on the interconnect engine), your own plant in a
Scenario, and the one sampled-data loop that runs them all."""

import math

import control as ct
import numpy as np
import pytest

import polyctl as pc
from polyctl.regulator.protocol import DiscreteSystemController, check_controller_object
from polyctl.sim import controllers
from polyctl.sim.digital_loop import run_digital, run_loop
from polyctl.sim.plants import LTIPlant, ModalActuatorPlant, NonlinearPlant

P = pc.ActuatorParams.paper()
SHORT = pc.scenarios.paper(t_end=14.0, change_at=7.0)


class PI:
    """Model-free PI on ``r - y`` with a static feedforward, in the protocol."""

    def __init__(self, dt=0.01, kp=20000.0, ki=40000.0, g0=P.dc_gain):
        self.dt, self.kp, self.ki, self.g0 = dt, kp, ki, g0
        self.reset()

    def reset(self):
        self.integral = 0.0
        self.y = 0.0
        self.steps = 0

    def step(self, y, r):
        if y is not None and math.isfinite(y):
            self.y = y
        e = r - self.y
        V = r / self.g0 + self.kp * e + self.ki * self.integral
        self.integral += e * self.dt
        self.steps += 1
        return V

    def record(self):
        return {"integral": self.integral, "steps": self.steps}


def pi_system(dt, kp=20000.0, ki=40000.0, g0=P.dc_gain):
    """The same law as :class:`PI` as a discrete python-control system with inputs r, y:
    x+ = x + dt (r - y), V = r/g0 + kp (r - y) + ki x."""
    return ct.ss([[1.0]], [[dt, -dt]], [[ki]], [[1.0 / g0 + kp, -kp]], dt,
                 inputs=["r", "y"], outputs=["V"], name="PI")


# -- the controller protocol ----------------------------------------------------------------------

def test_an_object_runs_on_the_digital_engine_by_default():
    res = pc.simulate(SHORT, PI())
    assert res.engine == "digital" and res.controller == "PI"
    assert res.theta is None and res.e is None
    # its records are labelled outputs, one per sample
    assert "integral" in res.output_labels and "steps" in res.output_labels
    assert res.outputs["steps"][-1] == res.time.size   # one step per sample, reset before the run
    assert np.isfinite(res.metrics["rms_err_after_rel"])


def test_the_named_str_and_the_same_object_give_identical_runs():
    by_name = pc.simulate(SHORT, "str", engine="digital")
    by_object = pc.simulate(SHORT, pc.DigitalSTR(P, 0.01, SHORT.str_settings), engine="digital")
    legacy = run_digital(SHORT)
    # one loop, one controller: bit for bit
    assert np.array_equal(by_name.y, by_object.y) and np.array_equal(by_name.V, legacy["V"])
    assert np.array_equal(by_name.theta, by_object.theta)
    assert by_name.metrics == {**by_object.metrics}


def test_a_discrete_python_control_system_equals_the_same_law_as_an_object():
    dt = 0.01
    obj = pc.simulate(SHORT, PI(dt))
    sys = pc.simulate(SHORT, pi_system(dt))
    assert sys.engine == "digital" and sys.controller == "PI"
    # the same arithmetic in another order (matrix products): rounding only, 1e-12 of |V|
    assert np.allclose(sys.V, obj.V, rtol=1e-9, atol=1e-12 * np.max(np.abs(obj.V)))


def test_an_error_input_controller_takes_r_minus_y():
    dt = 0.01
    K = ct.ss([[1.0]], [[dt]], [[40000.0]], [[20000.0]], dt, inputs="e", outputs="V")
    k = DiscreteSystemController(K)
    assert k.mode == "e"
    V1 = k.step(1e-5, 3e-5)
    assert V1 == pytest.approx(20000.0 * 2e-5)
    assert k.step(float("nan"), 3e-5) == pytest.approx(20000.0 * 2e-5 + 40000.0 * dt * 2e-5)


def test_a_continuous_controller_runs_on_interconnect_and_agrees_with_its_sampled_form():
    K = ct.tf([20000.0, 40000.0], [1.0, 0.0], inputs="e", outputs="V")   # PI on the error
    cont = pc.simulate(SHORT, K)
    assert cont.engine == "interconnect"
    dt = 1e-3
    sampled = pc.simulate(SHORT, ct.sample_system(K, dt, "tustin", inputs="e", outputs="V"),
                          dt=dt)
    t = np.intersect1d(np.round(cont.time, 9), np.round(sampled.time, 9))
    yc = np.interp(t, cont.time, cont.y)
    ys = np.interp(t, sampled.time, sampled.y)
    # the sampled loop lags the continuous one by about dt/2 (the hold): at the loop's
    # frequencies (a few rad/s) that is ~1e-3 of the signal; 1% of the reference leaves 10x
    assert np.max(np.abs(yc - ys)) < 0.01 * SHORT.reference_amplitude


def test_engines_refuse_the_kinds_they_do_not_run_naming_the_right_engine():
    with pytest.raises(ValueError, match="engine='digital'"):
        pc.simulate(SHORT, PI(), engine="sampled")
    with pytest.raises(ValueError, match="engine='interconnect'"):
        pc.simulate(SHORT, ct.tf([1.0], [1.0, 0.0], inputs="e", outputs="V"), engine="digital")


def test_a_controller_object_is_checked_before_any_work():
    class NoReset:
        dt = 0.01

        def step(self, y, r):
            return 0.0

    with pytest.raises(TypeError, match="lacks reset"):
        pc.simulate(SHORT, NoReset())

    class BadDt(PI):
        pass

    bad = BadDt()
    bad.dt = -1.0
    with pytest.raises(ValueError, match="dt"):
        check_controller_object(bad)


def test_a_non_finite_voltage_is_reported_at_its_sample():
    class Blows(PI):
        def step(self, y, r):
            return float("nan") if self.steps > 10 else super().step(y, r)

    # unsupervised, the loop names the sample
    with pytest.raises(FloatingPointError, match="sample 11"):
        pc.simulate(SHORT, Blows(), supervisor=False)
    # supervised (the default), the failure is an event at that sample and the fallback runs
    res = pc.simulate(SHORT, Blows())
    assert res.events[0][:2] == (0.11, "non_finite") and res.events[1][1] == "fallback"
    assert np.all(np.isfinite(res.V)) and np.max(np.abs(res.V)) <= pc.regulator.V_LIMIT_DEFAULT


def test_a_sweep_gives_each_run_its_own_copy():
    pi = PI()
    scs = [SHORT, SHORT.replace(noise_std=1e-6, seed=2)]
    runs = pc.sweep(scs, pi, engine="digital", progress=False)
    assert pi.steps == 0                      # the given object was not stepped
    alone = pc.simulate(scs[1], PI())
    assert np.array_equal(runs[1].V, alone.V)
    both = pc.sweep(scs, ["fixed", pi], engine="digital", progress=False)
    assert set(both) == {"fixed", pi}


def test_the_registry_builds_what_the_names_say():
    assert controllers.digital_controller("fixed", SHORT, 0.01).adapt is False
    assert isinstance(controllers.digital_controller("physical", SHORT, 0.01),
                      pc.regulator.DigitalPhysical)
    with pytest.raises(ValueError, match="unknown controller"):
        controllers.kind("pid")


# -- the plant protocol ---------------------------------------------------------------------------

def test_an_lti_plant_is_sampled_exactly():
    G = ct.tf([2.0], [1.0, 3.0, 2.0])
    dt = 0.05
    plant = LTIPlant(G, dt)
    V = np.sin(np.arange(200) * 0.3)
    x = plant.start()
    y = []
    for k, v in enumerate(V):
        y.append(plant.output(x, k))
        x = plant.advance(x, v, k)
    ref = ct.forced_response(ct.sample_system(G, dt, "zoh"), np.arange(200) * dt, V).outputs
    # two exact discretisations (ours and python-control's): rounding only
    assert np.allclose(y, ref, rtol=0, atol=1e-12)


def test_a_nonlinear_plant_matches_the_lti_plant_it_equals():
    G = ct.ss([[0.0, 1.0], [-2.0, -3.0]], [[0.0], [2.0]], [[1.0, 0.0]], [[0.0]])
    nl = ct.nlsys(lambda t, x, u, p: G.A @ x + G.B[:, 0] * u[0], lambda t, x, u, p: G.C @ x,
                  inputs=1, outputs=1, states=2)
    dt = 0.05
    a, b = LTIPlant(G, dt), NonlinearPlant(nl, dt)
    xa, xb = a.start(), b.start()
    err = 0.0
    for k in range(100):
        v = math.cos(0.2 * k)
        err = max(err, abs(a.output(xa, k) - b.output(xb, k)))
        xa, xb = a.advance(xa, v, k), b.advance(xb, v, k)
    # the integration's tolerances (rtol 1e-8, atol 1e-12) on an output of order 1
    assert err < 1e-6


def test_the_actuator_plant_is_the_one_of_the_scenario():
    plant = SHORT.sampled_plant()
    assert isinstance(plant, ModalActuatorPlant)
    assert plant.parameters()["D"][-1] == pytest.approx(0.8 * P.D)


def test_a_scenario_of_your_own_plant():
    G = ct.tf([2.0], [1.0, 3.0, 2.0])            # relative degree two
    sc = pc.Scenario(plant=G, t_end=20.0)
    assert sc.reference_amplitude == pytest.approx(1.0)   # |G(0)| times one input unit
    res = pc.simulate(sc, PI(kp=2.0, ki=2.0, g0=1.0))
    assert res.engine == "digital" and res.plant_params == {}
    assert np.isfinite(res.metrics["rms_err_all_rel"])
    with pytest.raises(ValueError, match="STRSettings.for_plant"):
        pc.simulate(sc, "str")
    with pytest.raises(ValueError, match="STRSettings.for_plant"):   # the same need there
        pc.simulate(sc, "str", engine="sampled")
    with pytest.raises(ValueError, match="not both"):
        pc.Scenario(P, plant=G)
    with pytest.raises(ValueError, match="feedthrough"):
        pc.Scenario(plant=ct.tf([1.0, 0.0], [1.0, 1.0]))


def test_the_str_around_your_own_plant_on_both_engines():
    true = ct.tf([1.0, 2.0], [1.0, 3.0, 2.0])
    design = ct.tf([0.7, 1.0], [1.0, 2.0, 1.5])  # 30% off: the STR has to adapt
    sc = pc.Scenario(plant=true, t_end=40.0, settings=pc.STRSettings.for_plant(design))
    d = pc.simulate(sc, "str")
    f = pc.simulate(sc, "fixed")
    c = pc.simulate(sc, "str", engine="interconnect")
    assert d.engine == "digital"
    assert d.metrics["rms_err_all_rel"] < 0.5 * f.metrics["rms_err_all_rel"]
    # the sampled engines' target against the continuous loop (tests/test_engine.py): RMS of
    # the difference below 1% of the reference, first order in dt (measured here: 0.2%)
    rms = np.sqrt(np.mean((d.y - c.y) ** 2)) / sc.reference_amplitude
    assert rms < 0.01
    same = pc.simulate(sc, pc.DigitalSTR.for_plant(design, 0.01))
    assert np.array_equal(same.y, d.y)


def test_run_loop_is_the_one_loop():
    data = run_loop(SHORT, PI())
    assert data["theta"] is None and data["records"]["steps"][-1] == data["time"].size


# -- relative degree two: the pole-placement STR --------------------------------------------------

TEXTBOOK = ct.tf([2.0], [1.0, 3.0, 2.0])          # the plant STRSettings.for_plant refuses
GUESS = ct.tf([1.4], [1.0, 2.0, 1.2])             # 30-40% off: only the sign of b right


def late_rms(res, t_from=40.0):
    late = res.time >= t_from
    return float(np.sqrt(np.mean((res.y - res.y_model)[late] ** 2))) / res.scenario.reference_amplitude


def test_relative_degree_two_is_redirected_not_refused_silently():
    with pytest.raises(ValueError, match="DigitalSTR.for_plant"):
        pc.STRSettings.for_plant(TEXTBOOK)
    d = pc.DigitalSTR.for_plant(TEXTBOOK, dt=0.01)
    assert isinstance(d, pc.regulator.PolePlacementSTR)
    assert d.theta.tolist() == [3.0, 2.0, 2.0]


def test_the_pole_placement_law_solves_the_diophantine_equation():
    from polyctl.regulator.pole_placement import PolePlacementSTR

    d = PolePlacementSTR(GUESS, 0.01, adapt=False)
    k = d.law()
    a1, a2, b = d.model
    bn = b / d.y_scale                                # the law works in scaled output units
    lhs = np.polyadd(np.polymul([1.0, a1, a2], [1.0, k["r1"]]), bn * np.array([k["s0"], k["s1"]]))
    Gm = d.reference_model
    rhs = np.polymul(Gm.den[0][0], [1.0, k["ao"]])
    # A R + b S = A_m A_o, coefficient by coefficient (rounding of a few operations)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-12, atol=1e-12)
    assert k["t0"] * bn == pytest.approx(Gm.num[0][0][0], rel=1e-12)


def test_the_pole_placement_str_adapts_on_the_textbook_plant():
    sc = pc.Scenario(plant=TEXTBOOK, t_end=60.0)
    adapt = pc.simulate(sc, pc.DigitalSTR.for_plant(GUESS, dt=0.01))
    fixed = pc.simulate(sc, pc.DigitalSTR.for_plant(GUESS, dt=0.01, adapt=False))
    exact = pc.simulate(sc, pc.DigitalSTR.for_plant(TEXTBOOK, dt=0.01, adapt=False,
                                                    reference_model=adapt.reference_model))
    # measured: 0.16% adapting from the wrong model, 6.5% frozen there, 0.17% frozen at the truth
    # (the floor of a law redesigned for the sampled loop: first order in dt)
    assert late_rms(adapt) < 3 * late_rms(exact)
    assert late_rms(adapt) < 0.1 * late_rms(fixed)
    np.testing.assert_allclose(adapt.theta[[0, 1, 3], -1], [3.0, 2.0, 2.0], rtol=0.02)
    assert adapt.theta.shape == (4, adapt.time.size) and np.all(adapt.theta[2] == 0)
    assert "a1_hat" in adapt.output_labels


def test_the_pole_placement_str_limits_and_survives_dropouts():
    sc = pc.Scenario(plant=TEXTBOOK, t_end=30.0)
    mask = np.zeros(3001, bool)
    mask[1000:1100] = True
    d = pc.DigitalSTR.for_plant(GUESS, dt=0.01, v_limit=0.8)
    res = pc.simulate(sc, d, dropout_mask=mask)
    assert res.metrics["max_abs_V"] <= 0.8
    assert d.dropouts == 100
    with pytest.raises(ValueError, match="too coarse"):
        pc.DigitalSTR.for_plant(GUESS, dt=0.5)


# -- the lab's extra dynamics: mechanics, sensor, delay -------------------------------------------

W5 = 2 * np.pi * 5.0
BENDER = ct.tf([W5 * W5], [1.0, 2 * 0.05 * W5, W5 * W5])   # a 5 Hz mode, zeta 0.05
LASER = ct.tf([1.0], [0.03, 1.0])                           # a 30 ms sensor lag


def test_extra_dynamics_on_the_digital_engine_equal_a_hand_built_python_control_loop():
    sc = pc.scenarios.paper_nominal(t_end=6.0).replace(mechanics=BENDER, sensor=LASER, delay=0.03)
    res = pc.simulate(sc, "fixed", engine="digital")
    # the same loop by hand: python-control's interconnect by signal name, its ZOH sampling and
    # a FIFO of three held voltages
    dt, n = 0.01, int(round(sc.t_end / 0.01))
    act = pc.modal_plant(P, sc.plant_modes)
    act = ct.ss(act.A, act.B, act.C[:1], act.D[:1], inputs="V", outputs="ya", name="act")
    bender = ct.ss(BENDER, inputs="ya", outputs="y", name="bender")
    laser = ct.ss(LASER, inputs="y", outputs="ys", name="laser")
    chain = ct.interconnect([act, bender, laser], inplist=["V"], inputs=["V"],
                            outlist=["bender.y", "laser.ys"], outputs=["y", "ys"])
    Sd = ct.sample_system(ct.ss(chain), dt, "zoh")
    A, B, C = np.asarray(Sd.A), np.asarray(Sd.B)[:, 0], np.asarray(Sd.C)
    d = pc.DigitalSTR(P, dt, sc.str_settings, adapt=False)
    r, _ = sc.input_samples(np.arange(n + 1) * dt)
    x = np.zeros(A.shape[0])
    fifo = [0.0, 0.0, 0.0]
    ys = []
    for k in range(n + 1):
        ys.append(float(C[0] @ x))
        fifo.append(d.step(float(C[1] @ x), r[k]))
        x = A @ x + B * fifo.pop(0)
    # two exact discretisations of the same chain (ours and scipy's expm through
    # python-control): rounding, relative to the reference
    assert np.max(np.abs(np.array(ys) - res.y)) < 1e-9 * sc.reference_amplitude


def test_each_extra_effect_agrees_between_the_digital_and_the_interconnect_engine():
    base = pc.scenarios.paper(t_end=20.0)
    for extra in (dict(mechanics=BENDER), dict(sensor=LASER), dict(delay=0.05)):
        sc = base.replace(**extra)
        d = pc.simulate(sc, "str", engine="digital")
        c = pc.simulate(sc, "str", engine="interconnect")
        # the sampled engines' agreement with the continuous loop (test_engine.py: RMS below 1%
        # of the reference at 10 ms; measured 0.28-0.29% with each effect)
        assert np.sqrt(np.mean((d.y - c.y) ** 2)) < 0.01 * sc.reference_amplitude, extra


def test_extra_dynamics_are_refused_where_they_cannot_be_exact():
    sc = pc.scenarios.paper(t_end=16.0)
    with pytest.raises(ValueError, match="whole number of samples"):
        pc.simulate(sc.replace(delay=0.005), "str", engine="digital")
    with pytest.raises(ValueError, match="whole number of samples"):
        pc.simulate(sc.replace(delay=0.005), "str")                # the batched sampled engine
    with pytest.raises(ValueError, match="continuous-time"):
        sc.replace(mechanics=ct.tf([1.0], [1.0, -0.5], 0.01))
    with pytest.raises(ValueError, match="delay"):
        sc.replace(delay=-0.01)


@pytest.mark.parametrize("bad, kind", [(-1.0, ValueError), (0.0, ValueError), (float("nan"), ValueError),
                                       ("1 V", TypeError)])
def test_a_bad_supervisor_limit_is_named_before_any_work(bad, kind):
    # the factories of the named laws take the limit first: the check must come before them
    with pytest.raises(kind, match="supervisor option v_limit"):
        pc.simulate(SHORT, "str", engine="digital", supervisor={"v_limit": bad})

"""The Duhem hysteresis element, its plant wrappers on the engines and its inverse as feedforward."""

import math

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import polyctl as pc
from polyctl.model.hysteresis import Hysteresis
from polyctl.regulator.compensation import HysteresisCompensator

P = pc.ActuatorParams.paper()
AMP = 1e-4                       # [m] the default reference's peak
H = Hysteresis.illustrative(AMP)


def sine(t):
    """The 0.1 Hz sine of the target, of the default reference's peak."""
    return AMP * np.sin(2 * np.pi * 0.1 * np.asarray(t, float))


def test_the_inverse_is_exact_on_a_sampled_path():
    t = np.linspace(0.0, 30.0, 3001)
    u = AMP * (np.sin(0.7 * t) + 0.3 * np.sin(2.9 * t))  # many reversals, minor loops
    y = H.apply(u)
    # the inverse of each monotone piece is solved by Newton to rounding (1e-15 relative)
    assert np.max(np.abs(H.invert(y) - u)) < 1e-12 * AMP
    # and the element does something: its offset reaches a good part of the loop's width
    assert np.max(np.abs(y - u)) > 0.5 * H.width


def test_the_sampled_path_is_the_continuous_element():
    t = np.linspace(0.0, 20.0, 20001)
    u = AMP * np.sin(t)
    sys = H.io_system()
    sol = solve_ivp(lambda tt, w: np.ravel(sys.dynamics(tt, w, [AMP * math.sin(tt),
                                                              AMP * math.cos(tt)])),
                    (0.0, 20.0), [0.0], t_eval=t, method="LSODA", rtol=1e-10, atol=1e-16,
                    max_step=0.01)
    y_ode = u - sol.y[0]
    # the straight path between samples misses the part of a reversal inside one sample:
    # (1 ms)^2 of curvature, far below 1e-6 of the amplitude
    assert np.max(np.abs(H.apply(u) - y_ode)) < 1e-6 * AMP


def test_the_loop_saturates_at_its_width_and_rises_after_a_reversal():
    w = 0.0
    w = H.step(w, 10 * H.stroke)
    assert abs(w - H.width) < 1e-4 * H.width   # exp(-10) of the way left
    du, w2 = H.invert_step(w, -1e-7)           # a small move down after the rise
    assert du < 0 and w2 < w
    with pytest.raises(ValueError, match="width/stroke must be below 1/2"):
        Hysteresis(width=1e-5, stroke=2e-5)
    with pytest.raises(ValueError, match=r"width must be > 0 \[m\]"):
        Hysteresis(width=-1.0, stroke=1.0)
    assert "illustrative, not measured" in repr(H)


def _runs(make, engine="digital"):
    base = pc.Scenario(P, t_end=30.0, reference=sine)
    hy = base.replace(hysteresis=H)
    free = pc.simulate(base, controller=make(), engine=engine)
    plain = pc.simulate(hy, controller=make(), engine=engine)
    comp = pc.simulate(hy, controller=HysteresisCompensator(make(), H), engine=engine)
    return free, plain, comp


def test_the_inverse_as_feedforward_cuts_the_hysteresis_error_5x():
    free, plain, comp = _runs(lambda: pc.DigitalSTR(P, dt=0.01, adapt=False))
    late = free.time >= 10.0  # after the first period

    def err(res):
        # hysteresis error: RMS of the output minus the hysteresis-free output (the same
        # controller on the plant without the element)
        return float(np.sqrt(np.mean((res.y - free.y)[late] ** 2)))

    # the target: at least 5x smaller with the inverse (measured 7.7x)
    assert err(comp) < err(plain) / 5.0
    assert err(plain) > 0.02 * AMP  # the element matters to the plain loop (measured 4.7%)


def test_the_engines_agree_with_the_element():
    sc = pc.Scenario(P, t_end=10.0, hysteresis=H)
    a = pc.simulate(sc, controller="fixed", engine="interconnect")
    b = pc.simulate(sc, controller="fixed", engine="digital", supervisor=False)
    a0 = pc.simulate(sc.replace(hysteresis=None), controller="fixed", engine="interconnect")
    b0 = pc.simulate(sc.replace(hysteresis=None), controller="fixed", engine="digital",
                     supervisor=False)
    with_h = np.max(np.abs(a.y - b.y))
    without = np.max(np.abs(a0.y - b0.y))
    # the engines differ by their regulators (continuous against sampled, 0.69% of the peak
    # measured without the element); the element adds nothing to that (0.62% with it)
    assert with_h < 1.2 * without
    assert np.max(np.abs(a.y - a0.y)) > 3 * without  # and it does change the run


def test_the_element_on_a_plant_of_your_own_and_on_the_large_signal_actuator():

    G = ct.tf([2e-4], [1.0, 1.0])
    st = pc.STRSettings.for_plant(G)
    sc = pc.Scenario(plant=G, settings=st, t_end=5.0, hysteresis=Hysteresis(1e-5, 5e-5))
    a = pc.simulate(sc, controller="fixed", engine="interconnect")
    b = pc.simulate(sc, controller="fixed", engine="digital", supervisor=False)
    assert np.max(np.abs(a.y - b.y)) < 0.01 * np.max(np.abs(a.r))
    big = pc.scenarios.large_stroke(t_end=2.0, hysteresis=Hysteresis.illustrative(2.5e-4))
    c = pc.simulate(big, controller="fixed", engine="interconnect")
    d = pc.simulate(big, controller="fixed", engine="digital", supervisor=False)
    assert np.max(np.abs(c.y - d.y)) < 0.01 * 2.5e-4


def test_the_sampled_engine_runs_the_element_in_the_digital_loop():
    sc = pc.Scenario(P, t_end=2.0, hysteresis=H)
    a = pc.simulate(sc, controller="str", engine="sampled")
    b = pc.simulate(sc, controller="str", engine="digital", supervisor=False)
    # the same loop (the digital engine's, unsupervised): the same arithmetic
    assert a.engine == "sampled" and np.array_equal(a.y, b.y) and np.array_equal(a.V, b.V)
    with pytest.raises(ValueError, match="oracle.*hysteresis element"):
        pc.simulate(sc, controller="oracle", engine="sampled")
    with pytest.raises(TypeError, match="hysteresis must be a polyctl.model.Hysteresis"):
        pc.Scenario(P, t_end=2.0, hysteresis=0.1)


def test_the_compensator_passes_dropouts_on_and_resets():
    seen = []

    class Probe:
        dt = 0.01

        def step(self, y, r):
            seen.append((y, r))
            return 0.0

        def reset(self):
            seen.clear()

    K = HysteresisCompensator(Probe(), H)
    K.step(2e-5, 3e-5)
    K.step(math.nan, 3e-5)
    assert math.isnan(seen[1][0]) and seen[1][1] == seen[0][1]
    assert seen[0][0] != 2e-5      # the measurement went through the inverse
    K.reset()
    assert seen == [] and K.u_hat == 0.0
    with pytest.raises(TypeError, match="hysteresis must be"):
        HysteresisCompensator(Probe(), 1.0)

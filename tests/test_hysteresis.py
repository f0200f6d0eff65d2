"""The Duhem hysteresis element, its plant wrappers on the engines and its inverse as feedforward."""

import math

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import polyctl as pc
from polyctl.model.hysteresis import Hysteresis
from polyctl.regulator.compensation import HysteresisCompensator
from polyctl.sim import controllers as controllers_mod
from polyctl.sim.studies import bender_mode, sensor_lag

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


#: The lab's chain around the element: a 5 Hz bender mode after it, a 30 ms sensor on the
#: measurement and 3 samples of delay on the voltage.
LAB = dict(mechanics=bender_mode(5.0), sensor=sensor_lag(0.03), delay=0.03)


def _rms(d, peak):
    return float(np.sqrt(np.mean(np.asarray(d) ** 2))) / peak


def test_the_engines_agree_with_the_element_behind_mechanics_a_sensor_and_a_delay():
    sc = pc.Scenario(P, t_end=10.0, hysteresis=H, **LAB)
    for c in ("fixed", "str"):
        a = pc.simulate(sc, controller=c, engine="interconnect")
        b = pc.simulate(sc, controller=c, engine="digital", supervisor=False)
        a0 = pc.simulate(sc.replace(hysteresis=None), controller=c, engine="interconnect")
        b0 = pc.simulate(sc.replace(hysteresis=None), controller=c, engine="digital",
                         supervisor=False)
        peak = np.max(np.abs(a.r))
        with_h, without = _rms(a.y - b.y, peak), _rms(a0.y - b0.y, peak)
        # the engines differ by their regulators (continuous against sampled) and the delay
        # (Pade of order 6 against whole samples): 0.3% of the peak at 10 ms, measured RMS
        # 0.39% (fixed) and 0.31% (str) on this chain without the element; with it 0.34% and
        # 0.33%. The element adds nothing of its own to that (ratio measured 0.87 and 1.06;
        # 1.25 leaves room for the element's changed path through the regulators, and is far
        # below what a dropped sensor or mechanics gives, the readings 1.9% of the peak apart)
        assert with_h < 1.25 * without, c
        assert with_h < 0.005, c
        # and the element, the sensor and the mechanics do change the run (measured 7.2% and
        # 3.6% of the peak; the reading lags the truth by 1.9%)
        assert np.max(np.abs(a.y - a0.y)) > 3 * np.max(np.abs(a0.y - b0.y)), c
        assert np.max(np.abs(b.y_measured - b.y)) / peak > 3 * with_h, c


def test_the_lab_chain_around_the_element_on_the_large_signal_actuator_and_a_plant_of_its_own():
    G = ct.tf([2e-4], [1.0, 1.0])
    own = pc.Scenario(plant=G, settings=pc.STRSettings.for_plant(G), t_end=5.0,
                      hysteresis=Hysteresis(1e-5, 5e-5), **LAB)
    big = pc.scenarios.large_stroke(t_end=2.0, hysteresis=Hysteresis.illustrative(2.5e-4),
                                    **LAB)
    for sc in (own, big):
        gap = {}
        for h in (sc.hysteresis, None):
            a = pc.simulate(sc.replace(hysteresis=h), controller="fixed", engine="interconnect")
            b = pc.simulate(sc.replace(hysteresis=h), controller="fixed", engine="digital",
                            supervisor=False)
            gap[h is None] = np.max(np.abs(a.y - b.y)) / np.max(np.abs(a.r))
        # the engines' agreement on each chain without the element (measured 0.44% of the peak
        # on the plant of its own, 0.21% on the large-signal actuator) holds with it (0.39%,
        # 0.19%): the same 1.25 as on the actuator's modal plant
        assert gap[False] < 1.25 * gap[True], (sc.name, gap)


def _continuous_chain(sc):
    """The scenario's whole chain as one ODE, written out by hand: the actuator's modal plant,
    the Duhem element driven by its displacement and its rate, the mechanics driven by the
    element's output and the sensor by the mechanics'. Returns ``f(t, z, V)`` and ``(y, y_s)``
    of a state."""
    G = pc.modal_plant(P, sc.plant_modes)
    A, B, C = (np.asarray(M, float) for M in (G.A, G.B, G.C))
    B, C = B[:, 0], C[0]
    CA, CB = C @ A, float(C @ B)
    mech, sens = (ct.ss(g) for g in (sc.mechanics, sc.sensor))
    Am, Bm, Cm, Dm = (np.asarray(M, float) for M in (mech.A, mech.B, mech.C, mech.D))
    As, Bs, Cs, Ds = (np.asarray(M, float) for M in (sens.A, sens.B, sens.C, sens.D))
    n, m = A.shape[0], Am.shape[0]
    alpha, beta = sc.hysteresis.alpha, sc.hysteresis.beta

    def split(z):
        return z[:n], z[n], z[n + 1:n + 1 + m], z[n + 1 + m:]

    def outputs(z):
        x, w, zm, zs = split(z)
        y = float(Cm[0] @ zm) + Dm[0, 0] * (C @ x - w)
        return y, float(Cs[0] @ zs) + Ds[0, 0] * y

    def f(t, z, V):
        x, w, zm, zs = split(z)
        du = CA @ x + CB * V
        yh = C @ x - w
        y = float(Cm[0] @ zm) + Dm[0, 0] * yh
        return np.concatenate([A @ x + B * V, [beta * du - alpha * abs(du) * w],
                               Am @ zm + Bm[:, 0] * yh, As @ zs + Bs[:, 0] * y])

    return f, outputs, n + 1 + m + As.shape[0]


def test_the_digital_engine_equals_a_hand_built_loop_of_the_continuous_chain():
    # the controller stepped on the sensor's reading, a FIFO of three held voltages and the
    # whole continuous chain integrated over each sample (LSODA at 1e-10): the actuator's own
    # path between samples, not the straight one the digital engine takes
    sc = pc.Scenario(P, t_end=4.0, hysteresis=H, **LAB)
    dt = sc.dt
    n = int(round(sc.t_end / dt))
    r, _ = sc.input_samples(np.arange(n + 1) * dt)
    f, outputs, nz = _continuous_chain(sc)
    for c in ("fixed", "str"):
        ctrl = controllers_mod.digital_controller(c, sc, dt)
        ctrl.reset()
        z, fifo, ys = np.zeros(nz), [0.0, 0.0, 0.0], []
        for k in range(n + 1):
            y, y_s = outputs(z)
            ys.append(y)
            fifo.append(float(ctrl.step(y_s, r[k])))
            sol = solve_ivp(f, (0.0, dt), z, args=(fifo.pop(0),), method="LSODA", rtol=1e-10,
                            atol=1e-16)
            z = sol.y[:, -1]
        d = pc.simulate(sc, controller=c, engine="digital", supervisor=False)
        peak = np.max(np.abs(r))
        err = np.max(np.abs(np.array(ys) - d.y)) / peak
        # the digital engine takes the actuator's displacement straight between samples (the
        # element's semantics) and holds the element's output linearly into the mechanics;
        # measured 1.2e-5 (fixed) and 1.4e-5 (str) of the peak (the element's reversals inside
        # a sample, seen at the next one, the larger part). 1e-4 is a decade above and 30x
        # below the engines' agreement; the hand-built loop with a delay one sample short is
        # 5e-3 to 6e-3 away, with the sensor left out 6e-3 to 1.5e-2
        assert err < 1e-4, (c, err)


def test_the_hold_into_the_mechanics_is_within_its_bound():
    # open loop, 0.5 V from rest: the digital plant against its own semantics integrated (the
    # element's input straight between samples, its output the exact Duhem response to that
    # ramp, the mechanics and the sensor integrated along it by DOP853 at 1e-12)
    sc = pc.Scenario(P, t_end=2.0, hysteresis=H, mechanics=LAB["mechanics"],
                     sensor=LAB["sensor"])
    G = sc.sampled_plant()
    dt, n = sc.dt, int(round(sc.t_end / sc.dt))
    x, u, w, y, y_s = G.start(), [0.0], [0.0], [], []
    for k in range(n):
        y.append(G.output(x, k))
        y_s.append(G.measured(x, k))
        x = G.advance(x, 0.5, k)
        u.append(G.plant.output(x[:-5], k + 1))  # the actuator: all but w, u and 3 states
        w.append(H.step(w[-1], u[-1] - u[-2]))
    mech, sens = (ct.ss(g) for g in (sc.mechanics, sc.sensor))
    Am, Bm, Cm, Dm = (np.asarray(M, float) for M in (mech.A, mech.B, mech.C, mech.D))
    As, Bs, Cs, Ds = (np.asarray(M, float) for M in (sens.A, sens.B, sens.C, sens.D))

    def element(k, tau):
        du = u[k + 1] - u[k]
        return u[k] + du * tau - H.step(w[k], du * tau)

    def post(t, z, k):
        yh = element(k, t / dt)
        ym = float(Cm[0] @ z[:2]) + Dm[0, 0] * yh
        return np.concatenate([Am @ z[:2] + Bm[:, 0] * yh, As @ z[2:] + Bs[:, 0] * ym])

    z, ref, ref_s, dev = np.zeros(3), [], [], 0.0
    for k in range(n):
        ym = float(Cm[0] @ z[:2]) + Dm[0, 0] * (u[k] - w[k])
        ref.append(ym)
        ref_s.append(float(Cs[0] @ z[2:]) + Ds[0, 0] * ym)
        z = solve_ivp(post, (0.0, dt), z, args=(k,), method="DOP853", rtol=1e-12,
                      atol=1e-18).y[:, -1]
        # the hold's input error on this sample: the element's output off its chord, at most
        # |w_k - s width| (chord - exp) at the worst tau (analysis: the exponential's chord)
        lam = H.alpha * abs(u[k + 1] - u[k])
        if lam > 0:
            tau = -math.log(-math.expm1(-lam) / lam) / lam
            s = math.copysign(H.width, u[k + 1] - u[k])
            dev = max(dev, abs(w[k] - s) * (1 - tau * -math.expm1(-lam) - math.exp(-lam * tau)))
    # the error of an LTI chain is at most the L1 norm of its impulse response times the sup of
    # its input's error: the mode's (about 2/(pi zeta) = 12.7; the sensor's is 1)
    T = np.linspace(0.0, 20.0, 200001)
    _, h = ct.impulse_response(sc.mechanics, T)
    l1 = float(np.sum(np.abs(h)) * (T[1] - T[0]))
    peak = np.max(np.abs(ref))
    err, err_s = np.max(np.abs(np.array(y) - ref)), np.max(np.abs(np.array(y_s) - ref_s))
    assert err <= l1 * dev and err_s <= l1 * dev, (err, err_s, l1 * dev)
    # measured: 1.6e-5 of the peak (1.3e-5 read by the sensor; the first samples' fast rise,
    # lambda up to 0.4), within the bound, 3.2e-4; a seventh of the straight path's own error
    # against the continuous chain on this run (1.1e-4)
    assert l1 * dev < 1e-3 * peak
    assert err > 0  # the hold is not exact for the exponential: the bound is what is tested


def test_a_bad_element_is_refused():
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


def test_the_interconnect_engine_runs_the_element_on_a_scheduled_actuator():
    # the paper's case (D x 0.8 at 10 s) with the element: the interconnect engine feeds the
    # element the scheduled plant's rate, y's row applied to dx/dt (Cm holds); against the
    # digital engine as the two agree without the element (the regulators' two forms: measured
    # 0.28-0.35% RMS of the reference without it, 0.29-0.32% with it)
    sc = pc.scenarios.paper(t_end=16.0, hysteresis=Hysteresis.illustrative(1e-4))
    amp = sc.reference_amplitude
    err = {}
    for with_element in (True, False):
        s = sc if with_element else sc.replace(hysteresis=None)
        a = pc.simulate(s, "fixed", engine="interconnect")
        b = pc.simulate(s, "fixed", engine="digital", supervisor=False)
        err[with_element] = float(np.sqrt(np.mean((np.interp(b.time, a.time, a.y) - b.y) ** 2)))
    assert err[True] < 0.004 * amp            # the engines' agreement at 10 ms (0.3%), 1.3x
    assert err[True] < 1.25 * err[False]      # the element adds nothing to the difference
    # a schedule that changes Cm would move the element's input by a jump: refused by name
    P0 = pc.ActuatorParams.paper()
    bad = pc.Scenario(P0, t_end=4.0, hysteresis=Hysteresis.illustrative(1e-4),
                      schedule=pc.schedules.StepChange(P0, 2.0, Cm=0.9))
    with pytest.raises(ValueError, match="keeps Cm"):
        pc.simulate(bad, "fixed", engine="interconnect")

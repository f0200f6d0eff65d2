"""The large-signal actuator: its linearisation, its tables, its plant on the engines."""

import math

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import polyctl as pc
from polyctl import compiled
from polyctl.model.large_signal import LargeSignalActuator
from polyctl.sim import controllers as controllers_mod
from polyctl.sim.plants import LargeSignalPlant

P = pc.ActuatorParams.paper()
W = np.logspace(-2, 2, 120)  # [rad/s], the band of the target


@pytest.fixture(scope="module")
def big():
    return LargeSignalActuator.illustrative(P)


def _table_model():
    return LargeSignalActuator.from_bias_table(
        {"bias": [-0.8, -0.3, 0.0, 0.4, 0.9], "D": [1.5e-10, 1.8e-10, 2e-10, 2.3e-10, 2.6e-10],
         "R": [20.0, 17.0, 15.0, 13.0, 11.0], "C": [4.6e-5, 5.0e-5, 5.33e-5, 5.7e-5, 6.1e-5],
         "Cm": [5.6e-3, 5.5e-3, 5.37e-3, 5.2e-3, 5.0e-3]}, params=P)


def _fd_response(model, level, n):
    """Frequency response of the finite-difference Jacobian of the full model at rest at
    ``level``, with ``n`` modes."""
    rhs, out, _ = model.functions(n)
    x0 = model.equilibrium(level, n)
    V0 = float(model.bias_at(level))
    N = n + 1
    A, Cy = np.zeros((N, N)), np.zeros(N)
    for j in range(N):
        # central differences, step 1e-5 of the state (or of one volt of charge at rest):
        # truncation ~ step^2, rounding ~ eps/step, both far below 1e-6
        h = 1e-5 * (abs(x0[j]) + 1.0)
        e = np.zeros(N)
        e[j] = h
        A[:, j] = (rhs(x0 + e, V0) - rhs(x0 - e, V0)) / (2 * h)
        Cy[j] = (out(x0 + e) - out(x0 - e)) / (2 * h)
    B = (rhs(x0, V0 + 1e-5) - rhs(x0, V0 - 1e-5)) / 2e-5
    return np.array([Cy @ np.linalg.solve(1j * w * np.eye(N) - A, B) for w in W])


@pytest.mark.parametrize("which", ["illustrative", "table"])
@pytest.mark.parametrize("frac", [0.0, 0.35, -0.6, 0.9])
def test_linearize_matches_a_numerical_linearisation(big, which, frac):
    model = big if which == "illustrative" else _table_model()
    lo, hi = model.level_range
    level = frac * (hi if frac > 0 else -lo)
    n = model.n_modes
    fd = _fd_response(model, level, n)
    G = pc.modal_plant(model.linearize(level), n_modes=n)
    ref = np.array([complex(G(1j * w)) for w in W])
    # the target of the model: 1e-6 in frequency response over 0.01-100 rad/s
    assert np.max(np.abs(fd / ref - 1.0)) < 1e-6
    # and the parameters do move: the linearisation is not the rest model away from rest
    if frac != 0.0:
        assert abs(model.linearize(level).R / model.params.R - 1.0) > 0.01


def test_illustrative_passes_through_table_1_and_says_so(big):
    p0 = big.linearize()
    for f in ("D", "R", "C", "Cm", "h", "delta"):
        # a cubic spline reproduces its knot values; C goes through 1/(1/C): rounding only
        assert np.isclose(getattr(p0, f), getattr(P, f), rtol=1e-12, atol=0)
    assert "illustrative, not measured" in repr(big)
    assert "not measured" in (LargeSignalActuator.illustrative.__doc__ or "").lower()
    assert "Sens. Actuators B 132" in LargeSignalActuator.illustrative.__doc__


def test_bias_table_goes_through_its_rows_at_its_biases():
    model = _table_model()
    bias = [-0.8, -0.3, 0.0, 0.4, 0.9]
    R = [20.0, 17.0, 15.0, 13.0, 11.0]
    for b, r in zip(bias, R):
        q = model.level_at_bias(b)
        # the levels are refined until the rest bias is the table's to 1e-12 V
        assert abs(float(model.bias_at(q)) - b) < 1e-9
        assert abs(model.linearize(q).R / r - 1.0) < 1e-9
    # PCHIP is monotone between monotone rows: R falls over the whole range
    q = np.linspace(*model.level_range, 2001)
    assert np.all(np.diff(model.parameters_at(q)["R"]) <= 0)


def test_bias_table_keywords_and_mapping_agree():
    a = LargeSignalActuator.from_bias_table([-0.5, 0.5], R=[18.0, 12.0], params=P, n_modes=5)
    b = LargeSignalActuator.from_bias_table({"bias": [-0.5, 0.5], "R": [18.0, 12.0]}, params=P,
                                            n_modes=5)
    assert a.linearize(0.02) == b.linearize(0.02)


@pytest.mark.parametrize("kwargs, match", [
    (dict(bias=[0.1, 0.5], R=[15.0, 12.0]), "span 0 V"),
    (dict(bias=[-0.5, 0.5], C=[5e-5, -1.0]), "C must be finite and > 0"),
    (dict(bias=[-0.5, 0.5], R=[15.0]), "shape of bias"),
    (dict(bias=[0.5, -0.5], R=[15.0, 12.0]), "strictly increasing"),
    (dict(bias={"R": [1.0]}), "key 'bias'"),
])
def test_bad_tables_are_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LargeSignalActuator.from_bias_table(**kwargs)


def test_bad_curves_are_refused_by_name():
    with pytest.raises(ValueError, match="R must be finite and > 0"):
        LargeSignalActuator(P, R=lambda q: 15.0 - 1e3 * q)
    with pytest.raises(TypeError, match="D must be a callable"):
        LargeSignalActuator(P, D=2e-10)
    with pytest.raises(ValueError, match="level_range"):
        LargeSignalActuator(P, level_range=(0.1, 0.2))


def test_a_constant_voltage_settles_at_its_level(big):
    n = 5
    rhs, out, _ = big.functions(n)
    V = 0.7
    sol = solve_ivp(lambda t, x: rhs(x, V), (0.0, 200.0), np.zeros(n + 1), method="LSODA",
                    rtol=1e-10, atol=1e-10)
    q = big.level_at_bias(V)
    # 200 s is 110 time constants of the slowest pole (0.55 rad/s): settled to rounding
    assert abs(sol.y[0, -1] * big.state_scale() / q - 1.0) < 1e-6
    assert abs(out(sol.y[:, -1]) / float(big.displacement_at(q)) - 1.0) < 1e-6
    # a large stroke is not the small-signal one: the static gain differs at 0.7 V (by 0.97%:
    # the illustrative C rises and Cm falls with the level, nearly cancelling)
    assert abs(float(big.displacement_at(q)) / (V * P.dc_gain) - 1.0) > 0.005


def test_the_sampled_plant_is_exact_to_its_stated_tolerance(big):
    dt, n = 0.05, 5
    V = 0.8 * np.sin(0.5 * np.arange(100) * dt) + 0.2
    runs = []
    for rtol in (pc.sim.plants.LARGE_SIGNAL_RTOL, 1e-12):
        G = LargeSignalPlant(big, dt, n_modes=n, rtol=rtol)
        x, y = G.start(), []
        for k, v in enumerate(V):
            x = G.advance(x, v, k)
            y.append(G.output(x, k + 1))
        runs.append(np.array(y))
    stroke = np.max(np.abs(runs[1]))
    # LARGE_SIGNAL_RTOL's docstring: within 1e-8 of the stroke (measured 6.5e-12: the error
    # control's local bound is conservative on this smooth, well-damped model)
    assert np.max(np.abs(runs[0] - runs[1])) < 1e-8 * stroke
    assert G.parameters()["R"].shape == (100,)


@pytest.fixture(scope="module")
def stroke_runs():
    out = {}
    for small in (False, True):
        sc = pc.scenarios.large_stroke(t_end=10.0, small_signal=small)
        for eng in ("interconnect", "digital"):
            opts = {"supervisor": False} if eng == "digital" else {}
            out[small, eng] = pc.simulate(sc, controller="fixed", engine=eng, **opts)
    return out


def test_the_engines_agree_on_the_large_signal_plant(stroke_runs):
    amp = 2.5e-4
    err = {s: np.max(np.abs(stroke_runs[s, "interconnect"].y - stroke_runs[s, "digital"].y))
           for s in (False, True)}
    # the engines' agreement on the small-signal plant (measured 0.19% of the reference peak,
    # the continuous regulator against its sampled form at 10 ms) holds on the large-signal one
    # (measured 0.23%): the plants are integrated far more exactly than the regulators differ
    assert err[False] < 0.003 * amp
    assert err[False] < 1.5 * err[True]
    # both report the parameters of the level the plant is at: R moves along the stroke and the
    # engines agree on it (to the 0.3% their trajectories agree to, times R's slope: 1e-3)
    Ra = stroke_runs[False, "interconnect"].plant_params["R"]
    Rd = stroke_runs[False, "digital"].plant_params["R"]
    assert np.ptp(Ra) > 0.1 * P.R
    assert np.max(np.abs(Ra[:-1] - Rd[:-1])) < 1e-3 * P.R


def test_the_large_stroke_differs_from_the_small_signal_plant(stroke_runs):
    y_big = stroke_runs[False, "interconnect"].y
    y_small = stroke_runs[True, "interconnect"].y
    # the plant is not the small-signal one: the fixed regulator's outputs differ by more than
    # the engines do (0.23%)
    assert np.max(np.abs(y_big - y_small)) > 0.01 * 2.5e-4


@pytest.mark.parametrize("controller", ["str", "physical"])
def test_the_sampled_engine_runs_it_in_the_digital_loop(controller):
    sc = pc.scenarios.large_stroke(t_end=2.0)
    batch = [sc, pc.scenarios.paper(t_end=2.0), sc.replace(name="again")]
    runs = pc.sweep(batch, controller=controller, engine="sampled")
    b = pc.simulate(sc, controller=controller, engine="digital", supervisor=False)
    # the large-signal runs of a mixed batch are the digital engine's loop, unsupervised: the
    # same arithmetic; the linear one is the batched loop's, in its place (with the mode count
    # the sweep gives every scenario that leaves it to the default: polyctl.sim.sweeps.common_modes)
    for i in (0, 2):
        assert np.array_equal(runs[i].y, b.y) and np.array_equal(runs[i].V, b.V)
    lin = pc.simulate(batch[1].replace(n_modes=sc.plant_modes), controller=controller,
                      engine="sampled")
    assert np.array_equal(runs[1].y, lin.y)
    with pytest.raises(ValueError, match="oracle.*large-signal actuator"):
        pc.simulate(sc, controller="oracle", engine="sampled")


@pytest.mark.skipif(getattr(compiled, "TURNED_OFF", False), reason="run with --without-numba")
def test_the_sampled_engine_takes_its_options_to_the_digital_loop(monkeypatch):
    seen = []
    advance = compiled.large_signal_advance

    def spy(*args, backend="numba"):
        seen.append(backend)
        return advance(*args, backend=backend)

    monkeypatch.setattr(compiled, "large_signal_advance", spy)
    sc = pc.scenarios.large_stroke(t_end=1.0, n_modes=4)
    runs = {}
    wrapped = []

    def progress(it):
        wrapped.append(len(it))
        return it

    for b in ("numba", "numpy"):
        seen.clear()
        runs[b] = pc.simulate(sc, "str", engine="sampled", backend=b, progress=progress)
        assert set(seen) == {b} and len(seen) == 101  # every sample (the loop advances past the last)
    assert wrapped == [101, 101]                      # the progress option wraps those samples
    # one source for each of the controller and the plant, compiled or plain Python: rounding
    # (a few ulp per operation over 100 samples of the loop)
    assert np.max(np.abs(runs["numba"].y - runs["numpy"].y)) < 1e-12 * 2.5e-4


@pytest.mark.skipif(getattr(compiled, "TURNED_OFF", False), reason="run with --without-numba")
def test_the_compiled_integration_is_the_plain_python_one():
    G = {b: LargeSignalPlant(pc.model.LargeSignalActuator.illustrative(P), 0.01, n_modes=6,
                             backend=b) for b in ("numba", "numpy")}
    xs = {b: G[b].start() for b in G}
    for k, v in enumerate(0.9 * np.sin(np.arange(40) * 0.3)):
        xs = {b: G[b].advance(xs[b], v, k) for b in G}
    # one source, two runners: the same steps, the same arithmetic up to the compiler's
    # rounding (a few ulp per operation, carried over 40 samples of some 100 steps each)
    assert np.max(np.abs(xs["numba"] - xs["numpy"])) < 1e-12 * np.max(np.abs(xs["numpy"]))


def test_scenario_keeps_the_model_and_refuses_a_schedule(big):
    sc = pc.Scenario(params=big, t_end=2.0)
    assert sc.large_signal is big and sc.params == big.params
    assert sc.replace(t_end=3.0).large_signal is big
    assert sc.plant_modes == big.n_modes
    with pytest.raises(ValueError, match="schedule"):
        pc.Scenario(params=big, t_end=20.0, schedule=pc.schedules.StepChange(P, 10.0, D=0.8))
    with pytest.raises(ValueError, match="linearisation at rest"):
        pc.Scenario(params=P.scaled(R=2.0), large_signal=big, t_end=2.0)


def test_the_extra_dynamics_run_with_it_on_both_engines():

    mech = ct.tf([(4 * np.pi) ** 2], [1.0, 0.4 * np.pi, (4 * np.pi) ** 2])  # a 2 Hz bender mode
    sensor = ct.tf([50.0], [1.0, 50.0])
    kw = dict(t_end=5.0, mechanics=mech, sensor=sensor, delay=0.03)
    err = {}
    for small in (False, True):
        sc = pc.scenarios.large_stroke(small_signal=small, **kw)
        a = pc.simulate(sc, controller="fixed", engine="interconnect")
        b = pc.simulate(sc, controller="fixed", engine="digital", supervisor=False)
        err[small] = np.max(np.abs(a.y - b.y))
    # as without them (measured 0.26% against 0.21% on the small-signal plant: the delay's
    # Pade approximant and the regulators' two forms, not the plant)
    assert err[False] < 0.004 * 2.5e-4
    assert err[False] < 1.5 * err[True]


def test_engine_none_runs_it_on_the_digital_engine():
    res = pc.simulate(pc.scenarios.large_stroke(t_end=0.5), controller="fixed")
    assert res.engine == "digital"


def test_the_sampled_plant_agrees_with_python_control_integrating_the_io_system(big):
    n, dt = 5, 0.1
    T = np.arange(101) * dt
    resp = ct.input_output_response(big.io_system(n), T, np.full(T.size, 0.6),
                                    solve_ivp_method="LSODA",
                                    solve_ivp_kwargs={"rtol": 1e-11, "atol": 1e-12})
    G = LargeSignalPlant(big, dt, n_modes=n)
    x, y = G.start(), [0.0]
    for k in range(100):
        x = G.advance(x, 0.6, k)
        y.append(G.output(x, k + 1))
    # two integrations of one model (the compiled Dormand-Prince pair at 1e-9, LSODA through
    # python-control at 1e-11): within 1e-8 of the stroke (measured 7.6e-11)
    assert np.max(np.abs(np.array(y) - resp.outputs[0])) < 1e-8 * np.max(np.abs(y))


def test_both_sampled_data_engines_equal_a_hand_built_python_control_loop():
    # the large stroke with a 2 Hz bender mode, a 20 ms sensor and 2 samples of delay, built by
    # hand: python-control's interconnect of the large-signal io_system with the mechanics and
    # the sensor, integrated over each sample by input_output_response (LSODA at 1e-11) with
    # the voltage of a FIFO held, and the package's DigitalPhysical (frozen) and DigitalSTR
    # (fixed) stepped on the sensor's reading
    big = LargeSignalActuator.illustrative(P)
    n_modes, dt = 6, 0.01
    mech = ct.tf([(4 * np.pi) ** 2], [1.0, 0.4 * np.pi, (4 * np.pi) ** 2])
    laser = ct.tf([50.0], [1.0, 50.0])
    sc = pc.scenarios.large_stroke(t_end=3.0, model=big, n_modes=n_modes, mechanics=mech,
                                   sensor=laser, delay=0.02)
    act = big.io_system(n_modes, name="act")
    chain = ct.interconnect(
        [act, ct.ss(mech, inputs="u", outputs="y", name="mech"),
         ct.ss(laser, inputs="u", outputs="y", name="laser")],
        connections=[["mech.u", "act.y"], ["laser.u", "mech.y"]],
        inplist=["act.V"], inputs=["V"], outlist=["mech.y", "laser.y"], outputs=["y", "ys"],
        ignore_outputs=["act.I"])
    n = int(round(sc.t_end / dt))
    r, _ = sc.input_samples(np.arange(n + 1) * dt)

    def by_hand(ctrl):
        x = np.zeros(chain.nstates)
        fifo = [0.0, 0.0]
        ys = []
        for k in range(n + 1):
            out = chain.output(0.0, x, [0.0])
            ys.append(float(out[0]))
            fifo.append(ctrl.step(float(out[1]), r[k]))
            resp = ct.input_output_response(chain, [0.0, dt], np.full(2, fifo.pop(0)), X0=x,
                                            solve_ivp_method="LSODA",
                                            solve_ivp_kwargs={"rtol": 1e-11, "atol": 1e-14})
            x = resp.states[:, -1]
        return np.array(ys)

    amp = sc.reference_amplitude
    for name in ("physical_fixed", "fixed"):
        ctrl = controllers_mod.digital_controller(name, sc, dt)
        hand = by_hand(ctrl)
        for engine in ("digital", "sampled"):
            opts = {"supervisor": False} if engine == "digital" else {}
            res = pc.simulate(sc, name, engine=engine, **opts)
            # the same controller arithmetic on two integrations of one chain (the compiled
            # Dormand-Prince pair at 1e-9, LSODA at 1e-11; the actuator's right-hand side is the
            # package's in both, the integrators, the mechanics and the sensor are not):
            # measured 9e-11 (physical_fixed) and 8e-13 (fixed) of the reference peak; 1e-8 is
            # the plant's stated bound (LARGE_SIGNAL_RTOL's docstring)
            err = float(np.max(np.abs(hand - res.y))) / amp
            assert err < 1e-8, (name, engine, err)


def test_bad_states_and_voltages_are_refused_before_the_integration():
    big = LargeSignalActuator.illustrative(P)
    G = LargeSignalPlant(big, 0.01, n_modes=3, backend="numpy")
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        G.advance(np.zeros(2), 0.5, 0)
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        G.derivative(np.zeros(9), 0.5)
    for V in (math.nan, math.inf):
        with pytest.raises(ValueError, match="finite"):
            G.advance(G.start(), V, 0)
    with pytest.raises(ValueError, match="rtol must be at least"):
        LargeSignalPlant(big, 0.01, rtol=1e-20)
    with pytest.raises(ValueError, match="backend must be one of"):
        compiled.large_signal_output(G.start(), *G._out_args, backend="NumPy")
    # the element acts before the mechanics and the sensor: an inner plant with them is refused
    inner = LargeSignalPlant(big, 0.01, n_modes=3,
                             extra=pc.sim.plants.ExtraDynamics(sensor=ct.tf([1.0], [1.0, 1.0])))
    with pytest.raises(ValueError, match="before the mechanics and the sensor"):
        pc.sim.plants.HysteresisPlant(inner, pc.model.Hysteresis(1e-6, 1e-5))


def test_a_quiet_plant_takes_one_step_a_sample():
    # held at its level, the error control proposes steps longer than the sample: one step each
    # (the proposal after a last step is kept; it was left at the first step's, two a sample)
    big = LargeSignalActuator.illustrative(P)
    G = LargeSignalPlant(big, 0.01, n_modes=3)
    x = big.equilibrium(big.level_at_bias(0.5), 3)
    steps = []
    for _ in range(20):
        xn = x.copy()
        steps.append(compiled.large_signal_advance(xn, 0.5, 0.01, *G._args, G._work, G._h,
                                                   backend=G.backend))
        x = xn
    assert steps[-10:] == [1] * 10, steps

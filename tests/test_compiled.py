"""The compiled backend of the sampled engine equals the NumPy reference loop."""

import numpy as np
import pytest

import polyctl as pc
from polyctl import compiled
from polyctl.sim.references import ConstantReference, SquareWave
from polyctl.sim.sampled import simulate_batch
from polyctl.sim.schedules import LinearDrift, StepChange, Steps

P = pc.ActuatorParams.paper()
#: Skipped only in a run with --without-numba; where numba is simply missing these fail loudly.
needs_numba = pytest.mark.skipif(getattr(compiled, "TURNED_OFF", False),
                                 reason="run with --without-numba")

#: 1e-12 relative to each signal's peak: the two loops do the same arithmetic; they differ only in
#: the order of a few sums (BLAS products against explicit loops), measured 1e-15..1e-13.
RTOL = 1e-12


def family():
    """The robustness and fault scenarios of the tests, shortened."""
    T = 12.0
    return [
        pc.scenarios.paper(t_end=T, change_at=4.0),
        pc.Scenario(P, t_end=T, schedule=StepChange(P, at=3.0, D=0.4, R=2.0, C=0.4, Cm=2.0),
                    name="jump"),
        pc.Scenario(P, t_end=T, schedule=LinearDrift(P, 0.0, T, R=1.5, C=0.7, Cm=0.8, D=0.7),
                    name="drift"),
        pc.Scenario(P, t_end=T, noise_std=2e-6, seed=3, name="noise"),
        pc.Scenario(P, t_end=T, settings=pc.STRSettings.default(P, v_limit=0.3), name="limit"),
        pc.Scenario(P, t_end=T, settings=pc.STRSettings.default(P, v_limit=0.3,
                                                                anti_windup="applied"),
                    name="applied"),
        pc.Scenario(P.scaled(Cm=0.4), t_end=T, reference=ConstantReference(1e-4),
                    settings=pc.STRSettings.default(P, v_limit=0.5), name="unreachable"),
        pc.Scenario(P, t_end=T, noise_std=1e-6, settings=pc.STRSettings.default(
            P, dead_zone=2e-6), name="dead zone"),
        pc.Scenario(P, t_end=T, reference=SquareWave(period=4.0),
                    settings=pc.STRSettings.default(P, lowpass_cutoff=np.inf, beta=1.0),
                    name="no lowpass"),
        pc.Scenario(P, t_end=T, settings=pc.STRSettings.default(P, normalize=False),
                    name="unnormalised"),
        pc.Scenario(P, t_end=T, schedule=Steps(P, [(0.0, {"C": 0.5}), (6.0, {"D": 2.0})]),
                    name="steps"),
    ]


def assert_same(a, b, where):
    for key in ("y", "V", "V_cmd", "theta", "P_trace", "e", "y_measured"):
        x, y = np.asarray(a[key]), np.asarray(b[key])
        assert x.shape == y.shape, (where, key)
        peak = np.max(np.abs(y))
        assert np.max(np.abs(x - y)) <= RTOL * max(peak, 1e-300), (where, key)


@needs_numba
@pytest.mark.parametrize("controller", ["str", "fixed", "oracle"])
def test_compiled_equals_numpy_one_by_one(controller):
    for sc in family():
        a = simulate_batch([sc], controller, backend="numba")[0]
        b = simulate_batch([sc], controller, backend="numpy")[0]
        assert_same(a, b, sc.name)


@needs_numba
@pytest.mark.parametrize("controller", ["str", "oracle"])
def test_compiled_equals_numpy_in_a_batch(controller):
    # one batch: the scenarios with the output low-pass filter (its state sets the block's size)
    scs = [sc for sc in family() if sc.settings is None or np.isfinite(sc.settings.lowpass_cutoff)]
    a = simulate_batch(scs, controller, backend="numba")
    b = simulate_batch(scs, controller, backend="numpy")
    for sc, x, y in zip(scs, a, b):
        assert_same(x, y, sc.name)


@needs_numba
def test_compiled_handles_more_events_than_one_window(monkeypatch):
    from polyctl.sim import sampled

    monkeypatch.setattr(sampled, "_WINDOW_EVENTS", 3)
    sc = family()[2]  # a drift: a new plant level every 50 ms
    a = simulate_batch([sc], "oracle", backend="numba")[0]
    b = simulate_batch([sc], "oracle", backend="numpy")[0]
    assert_same(a, b, "windows")


def test_backend_choice():
    assert compiled.resolve_backend("numpy") == "numpy"
    assert compiled.resolve_backend(None) == ("numba" if compiled.AVAILABLE else "numpy")
    with pytest.raises(ValueError, match="unknown backend 'jax'"):
        pc.simulate(pc.scenarios.paper(t_end=16.0), backend="jax")


def test_asking_for_numba_without_it_says_how_to_install(monkeypatch):
    monkeypatch.setattr(compiled, "AVAILABLE", False)
    with pytest.raises(ImportError, match=r"pip install polyctl\[fast\]"):
        pc.simulate(pc.scenarios.paper(t_end=16.0), backend="numba")
    # and the default then runs the NumPy loop
    res = pc.simulate(pc.scenarios.paper(t_end=16.0))
    assert np.isfinite(res.metrics["rms_err_all_rel"])


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_a_batch_mixing_dead_zones_equals_single_runs(backend):
    if backend == "numba" and getattr(compiled, "TURNED_OFF", False):
        pytest.skip("run with --without-numba")
    # a scenario without a dead zone in a batch with one: its factor must be 1, not 0/0
    scs = [s for s in family() if s.name in ("dead zone", "noise", "paper")]
    batch = simulate_batch(scs, "str", backend=backend)
    for sc, b in zip(scs, batch):
        assert_same(b, simulate_batch([sc], "str", backend=backend)[0], sc.name)


@needs_numba
def test_digital_str_compiled_equals_numpy():
    from polyctl.sim.simulation import simulate_digital

    cases = [s for s in family() if s.name in ("paper", "drift", "noise", "limit", "dead zone",
                                               "no lowpass", "unreachable")]
    for sc in cases:
        t = np.arange(round(sc.t_end / sc.dt) + 1) * sc.dt
        mask = (t > 2.0) & (t < 2.5)  # a dropout
        runs = {}
        for backend in ("numba", "numpy"):
            d = pc.DigitalSTR(sc.params, sc.dt, sc.str_settings, backend=backend)
            runs[backend] = simulate_digital(sc, controller=d, dropout_mask=mask)
        a, b = runs["numba"], runs["numpy"]
        for key in ("y", "V", "theta", "P_trace", "e"):
            x, y = np.asarray(getattr(a, key)), np.asarray(getattr(b, key))
            assert np.max(np.abs(x - y)) <= RTOL * max(np.max(np.abs(y)), 1e-300), (sc.name, key)


def test_both_backends_run_one_source():
    # every per-sample function of the plain-Python run is the code numba compiles, but the
    # plant's product (M @ s, the plant, not an algorithm of the controller)
    for name in compiled._SCALAR_STR + compiled._SCALAR_PHYSICAL:
        fn = getattr(compiled, name)
        fn = getattr(fn, "py_func", fn)
        same = compiled.python_kernel(name).__code__ is fn.__code__
        assert same == (name not in ("_plant_outputs", "_plant_step")), name
    with pytest.raises(ValueError, match="name"):
        compiled.python_kernel("rls_step")


def test_the_digital_constants_are_read_by_name():
    d = pc.DigitalSTR(P, dt=1e-3, v_limit=0.3, dead_zone=1e-7, backend="numpy")
    L, c = compiled.DIGITAL_CONSTANTS, d._cvec
    assert len(c) == L["size"] == 45
    assert c[L["dt"]].tolist() == [1e-3] and c[L["v_limit"]].tolist() == [0.3]
    assert c[L["v_clamp"]].tolist() == [0.3]  # anti_windup "clamp", the default
    assert c[L["dead_zone"]].tolist() == [1e-7 / d.settings.y_scale]
    assert c[L["lo"]].tolist() == d.settings.scaled(d.settings.lower).tolist()
    names = compiled.entry_names(L)
    assert len(names) == L["size"] and names[L["b1_min"].start] == "b1_min"
    assert names[L["Fm"].start + 8] == "Fm[8]" and names[-1] == "Gv[1]"
    # the layouts cover their vectors without a gap
    for layout in (L, compiled.ESTIMATOR_CONSTANTS, compiled.ESTIMATOR_STATE,
                   compiled.GATE_CONSTANTS):
        spans = sorted((s.start, s.stop) for k, s in layout.items() if k != "size")
        assert spans[0][0] == 0 and spans[-1][1] == layout["size"]
        assert all(a[1] == b[0] for a, b in zip(spans, spans[1:]))

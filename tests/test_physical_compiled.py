"""The physical controller's one source, the scalar step ``polyctl.compiled._physical_step``,
runs the same compiled by numba and as plain Python (``physical.sampled_step``, the NumPy
backend): over long closed-loop runs. Its correctness against the model is in test_physical.py
(the oracle's tracking, the TR-BDF2 filter against the exact discretisation)."""

import math

import control as ct
import numpy as np
import pytest

import polyctl as pc
from polyctl import compiled
from polyctl.regulator import physical as ph
from polyctl.sim.digital_loop import run_loop

P = pc.ActuatorParams.paper()
DT = 0.01
#: Skipped only in a run with --without-numba; where numba is simply missing these fail loudly.
needs_numba = pytest.mark.skipif(getattr(compiled, "TURNED_OFF", False),
                                 reason="run with --without-numba")

#: 1e-12 of each state entry's (and V's) peak over the run. Both runs execute one source in the
#: same order (numba with fastmath off keeps IEEE order); only exp/expm1 (LLVM's against the C
#: library's) may round differently, by an ulp, and the closed loop does not amplify an ulp
#: beyond ~1e-13 (the w-filter's ``y - sum z`` cancels ~kappa-fold: 3e-13 at 150 modes).
RTOL = 1e-12

#: Samples where the measurement is missing and where it jumps by 0.3 mm (not gated here: the
#: gate is outside ``sampled_step``, tested through DigitalPhysical below).
DROPOUTS = set(range(500, 520)) | {1000, 1001}
OUTLIERS = {150, 151, 220, 1500}


def closed_loop(st, T, step, sc=None):
    """``(states, V)`` of a closed loop of ``step(x, r, y) -> (x, V)`` on the paper plant."""
    sc = sc or pc.scenarios.paper(t_end=T)
    n = int(round(T / DT))
    r, noise = sc.input_samples(np.arange(n + 1) * DT)
    plant = sc.sampled_plant(DT)
    xp = plant.start()
    x = ph.initial_state(st)
    xs = np.empty((n + 1, x.size))
    Vs = np.empty(n + 1)
    for k in range(n + 1):
        y = plant.output(xp, k) + noise[k]
        if k in DROPOUTS:
            y = math.nan
        elif k in OUTLIERS:
            y += 3e-4
        x, V = step(x, float(r[k]), float(y))
        xs[k], Vs[k] = x, V
        xp = plant.advance(xp, V, k)
    return xs, Vs


def reference_step(st):
    def step(x, r, y):
        x, V = ph.sampled_step(x, r, y, DT, st)
        return x, float(V)
    return step


def scalar_step(st, kernel):
    c = ph.scalar_constants(st, DT)
    S = compiled.physical_scratch(st.n_modes)
    xn = np.empty(ph.state_size(st))

    def step(x, r, y):
        x = x.copy()
        V, ok = kernel(c, x, r, y, xn, S)
        assert ok
        return x, V
    return step


def assert_same(a, b, where):
    (xa, Va), (xb, Vb) = a, b
    peak = np.maximum(np.max(np.abs(xb), axis=0), 1e-300)
    worst = np.max(np.abs(xa - xb), axis=0) / peak
    assert np.all(worst <= RTOL), (where, int(np.argmax(worst)), float(np.max(worst)))
    assert np.max(np.abs(Va - Vb)) <= RTOL * np.max(np.abs(Vb)), where


CASES = {
    "paper": {},
    "no low-pass, no rate limit": dict(lowpass_cutoff=math.inf, rate_limit=math.inf),
    "saturated, dead zone": dict(v_limit=0.05, dead_zone=1e-3),
    "frozen": dict(adapt=False),
    "kappa estimated, 5 modes": dict(estimate_kappa=True, n_modes=5),
    "1 mode": dict(n_modes=1),
    "60 modes, fast forgetting": dict(n_modes=60, forgetting=2.0),
    "known dynamics and delay": dict(known_dynamics=ct.tf([1.0], [0.03, 1.0]), known_delay=0.03),
}


@needs_numba
@pytest.mark.parametrize("case", list(CASES))
def test_compiled_step_is_sampled_step_in_closed_loop(case):
    st = ph.PhysicalSettings.from_params(P, **CASES[case])
    T = 30.0 if case == "paper" else 16.0
    ref = closed_loop(st, T, reference_step(st))
    got = closed_loop(st, T, scalar_step(st, compiled._physical_step))
    assert_same(got, ref, case)
    V = ref[1]
    if st.v_limit is not None:  # the case exercises what it names
        assert np.sum(np.abs(V) == st.v_limit) > 10
    L = ph.layout(st.n_modes)
    theta = ref[0][:, L["theta"]]
    moved = np.ptp(theta, axis=0) > 0
    assert moved.tolist() == ([False] * 4 if not st.adapt else
                              [True, True, True, st.estimate_kappa])


def test_the_sums_round_as_numpy_sums():
    rng = np.random.default_rng(0)
    for n in [*range(1, 40), 127, 128, 129, 135, 136, 207, 255, 256, 257, 300, 399, 400]:
        S = np.zeros((2, n))
        for _ in range(20):
            S[1] = rng.standard_normal(n) * np.exp(3.0 * rng.standard_normal(n))
            assert compiled._python_names["_psum"](S, 1, 0, n) == S[1].sum(), n
            if compiled.AVAILABLE:
                assert compiled._psum(S, 1, 0, n) == S[1].sum(), n


def test_constant_layout_is_named_and_complete():
    st = ph.PhysicalSettings.from_params(P, n_modes=7, v_limit=0.2, rate_limit=math.inf)
    c = ph.scalar_constants(st, DT)
    L = compiled.physical_constants_layout(7)
    assert c.shape == (L["size"],) and L["cn"].stop == L["size"]
    covered = sorted(i for k, s in L.items() if k != "size" for i in range(s.start, s.stop))
    assert covered == list(range(L["size"]))  # every entry has exactly one name
    np.testing.assert_array_equal(c[L["cn"]], st.mode_constants)
    np.testing.assert_array_equal(c[L["lo"]], st.bounds[0])
    assert c[L["v_limit"]][0] == 0.2 and c[L["rate"]][0] == math.inf
    assert c[L["n_modes"]][0] == 7.0 and c[L["lp_finite"]][0] == 1.0
    assert compiled.physical_scratch(7).shape == (compiled.PHYSICAL_SCRATCH["size"], 10)
    for bad in (0, 401, 2.0, True):
        with pytest.raises(ValueError, match="n_modes"):
            compiled.physical_constants_layout(bad)


@pytest.mark.parametrize("kernel", ["compiled", "python"])
def test_a_non_finite_sample_keeps_the_last_good_state(kernel):
    if kernel == "compiled" and getattr(compiled, "TURNED_OFF", False):
        pytest.skip("run with --without-numba")
    fn = compiled._physical_step if kernel == "compiled" else compiled.python_kernel("_physical_step")
    st = ph.PhysicalSettings.from_params(P)
    step = scalar_step(st, fn)
    x = ph.initial_state(st)
    for k in range(50):
        x, _ = step(x, 1e-5, 1e-5 * math.sin(0.1 * k))
    c, S = ph.scalar_constants(st, DT), compiled.physical_scratch(st.n_modes)
    for bad in (1e300, -1e300):
        xb = x.copy()
        # the reference goes non-finite on this sample (what DigitalPhysical's guard catches)
        with np.errstate(all="ignore"):
            xr, Vr = ph.sampled_step(x, 1e-5, bad, DT, st)
        assert not (np.isfinite(Vr) and np.all(np.isfinite(xr)))
        with np.errstate(all="ignore"):  # as plain Python the entries are NumPy scalars
            assert fn(c, xb, 1e-5, bad, np.empty_like(x), S) == (0.0, False)
        np.testing.assert_array_equal(xb, x)


@needs_numba
def test_digital_physical_backends_agree_with_gate_and_dropouts():
    """DigitalPhysical on the compiled step (gate included) against backend='numpy'."""
    sc = pc.scenarios.paper(t_end=20.0, noise_std=1e-6, outlier_fraction=0.01, outlier_size=30.0)
    mask = np.zeros(2001, bool)
    mask[700:730] = True
    runs = {}
    for backend in ("numba", "numpy"):
        d = pc.regulator.DigitalPhysical(P, DT, backend=backend, noise_std=1e-6)
        assert d.backend == backend
        runs[backend] = (run_loop(sc, d, dropout_mask=mask), d)
    (a, da), (b, db) = runs["numba"], runs["numpy"]
    assert b["rejected"].sum() >= 10  # the gate works in this run
    np.testing.assert_array_equal(a["rejected"], b["rejected"])
    assert (da.dropouts, da.rejected) == (db.dropouts, db.rejected) == (30, b["rejected"].sum())
    for key in ("y", "V"):
        assert np.max(np.abs(a[key] - b[key])) <= RTOL * np.max(np.abs(b[key])), key
    for key in ("D", "C", "R"):
        np.testing.assert_allclose(a["physical"][key], b["physical"][key], rtol=RTOL)
    np.testing.assert_allclose(da.state, db.state, rtol=0,
                               atol=RTOL * np.max(np.abs(db.state)))


def test_digital_physical_numpy_backend_and_warm_up():
    d = pc.regulator.DigitalPhysical(P, DT, backend="numpy")
    x0 = d.state
    assert d.warm_up() >= 0.0
    np.testing.assert_array_equal(d.state, x0)  # warm_up steps a copy
    V = d.step(0.0, 1e-5)
    x, V_ref = ph.sampled_step(x0, 1e-5, 0.0, DT, d.settings)
    assert V == float(V_ref)
    np.testing.assert_array_equal(d.state, x)
    with pytest.raises(ValueError, match="backend"):
        pc.regulator.DigitalPhysical(P, DT, backend="fortran")
    with pytest.raises(TypeError, match="warm_up"):
        pc.regulator.DigitalPhysical(P, DT, warm_up="yes")


def loop_family():
    """Scenarios of the sampled engine's physical loop: a parameter change, noise with outliers
    (the gate), a jump of C and Cm together, saturation."""
    from polyctl.sim.schedules import StepChange
    T = 12.0
    return [
        pc.scenarios.paper(t_end=T, change_at=4.0),
        pc.scenarios.paper(t_end=T, noise_std=1e-6, outlier_fraction=0.01, outlier_size=30.0),
        pc.Scenario(P, t_end=T, schedule=StepChange(P, at=4.0, C=0.4, Cm=0.4), name="jump"),
        pc.Scenario(P, t_end=T, settings=pc.STRSettings.default(P, v_limit=0.3), name="limit"),
    ]


VALIDITY_FIGURES = ("unmodelled_lag", "se_unmodelled_lag", "residual_ratio", "residual_fraction",
                    "noise_std")


def assert_same_run(a, b, where):
    for key in ("y", "V", "V_cmd", "y_measured", "y_model"):
        x, y = np.asarray(a[key]), np.asarray(b[key])
        assert x.shape == y.shape, (where, key)
        assert np.max(np.abs(x - y)) <= RTOL * np.max(np.abs(y)), (where, key)
    np.testing.assert_array_equal(a["rejected"], b["rejected"])
    for key, v in b["physical"].items():
        if v.dtype == bool:
            np.testing.assert_array_equal(a["physical"][key], v, err_msg=f"{where} {key}")
        else:  # NaN where the validity test has no verdict yet, in both
            np.testing.assert_array_equal(np.isnan(a["physical"][key]), np.isnan(v))
            # the validity figures come from the states (equal to RTOL) through window sums
            # over the run and a 4x4 instrumental-variable solve, which amplify the round-off
            # by the solve's condition number, up to 1e5 in the first seconds of a run where the
            # window holds little excitation (1e-9 relative measured on the lag): 1e-6
            tol = 1e-6 if key in VALIDITY_FIGURES else RTOL
            assert (np.nanmax(np.abs(a["physical"][key] - v), initial=0.0)
                    <= tol * np.nanmax(np.abs(v), initial=0.0)), (where, key)


@needs_numba
@pytest.mark.parametrize("controller", ["physical", "physical_fixed", "physical_oracle"])
def test_compiled_physical_loop_is_the_numpy_loop(controller):
    from polyctl.sim.physical_loop import simulate_physical_batch
    scs = loop_family()
    for batch in ([sc] for sc in scs):  # one by one: the serial kernel
        a, = simulate_physical_batch(batch, controller, backend="numba")
        b, = simulate_physical_batch(batch, controller, backend="numpy")
        assert_same_run(a, b, batch[0].name)
    if controller == "physical":  # and a batch: the parallel kernel, settings in groups
        a = simulate_physical_batch(scs, controller, backend="numba")
        b = simulate_physical_batch(scs, controller, backend="numpy")
        assert sum(r["rejected"].sum() for r in b) >= 5  # the gate worked in the batch
        for sc, x, y in zip(scs, a, b):
            assert_same_run(x, y, sc.name)


def test_the_gate_prediction_is_physical_prediction():
    from polyctl.regulator.digital import physical_prediction
    for ch in ({}, dict(lowpass_cutoff=math.inf), dict(n_modes=3)):
        st = ph.PhysicalSettings.from_params(P, **ch)
        c = ph.scalar_constants(st, DT)
        xs, _ = closed_loop(st, 2.0, reference_step(st))
        for k in (0, 1, 50, 150):  # before the first sample, then along the run
            x = ph.initial_state(st) if k == 0 else xs[k]
            r = 1e-5 * (1.0 + 0.1 * k)
            want = float(physical_prediction(x, r, DT, st))
            got = compiled._python_names["_physical_prediction"](c, x, r)
            assert got == want  # the same four products and sums, in the same order
            if compiled.AVAILABLE:
                assert compiled._physical_prediction(c, x, r) == want

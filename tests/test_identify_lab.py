"""Tests of the identification of the actuator as it is in the lab: impedance spectra
(polyctl.identify.fit_impedance), spectra at several DC biases (fit_bias_curves) and the bench's
extra dynamics (fit_extra_dynamics), on seeded families of hidden parameter sets."""

import json
import math

import control as ct
import numpy as np
import pytest

import polyctl as pc
import polyctl.identify as idf
from polyctl.cli import main
from polyctl.identify.dynamics import extra_response
from polyctl.identify.impedance import BIAS_TABLE_KEYS, impedance_data, practical_identifiability

P0 = pc.ActuatorParams.paper()
NOISE = 0.01  # 1% complex multiplicative noise: std 0.01 of each of Re and Im of log(data/exact)
WEIGHT = 1.0 / NOISE


def _noisy(x, rng, level=NOISE):
    return x * (1.0 + level * (rng.standard_normal(x.shape) + 1j * rng.standard_normal(x.shape)))


def _family(n, seed, fields=("D", "R", "C", "delta"), span=(0.5, 2.0)):
    """``n`` hidden parameter sets: each field of ``fields`` times a log-uniform factor in span."""
    rng = np.random.default_rng(seed)
    lo, hi = np.log(span[0]), np.log(span[1])
    return [P0.scaled(**{k: float(np.exp(rng.uniform(lo, hi))) for k in fields}) for _ in range(n)]


def _impedance(p, f):
    return 1.0 / pc.admittance_response(p, 2j * np.pi * f)


# --------------------------------------------------------------------------------------------
# one impedance spectrum
# --------------------------------------------------------------------------------------------
F_DENSE = np.logspace(-2, 2, 201)   # 0.01-100 Hz, 50 points a decade [Hz]
F_SPARSE = np.logspace(-2, 2, 41)   # 10 points a decade, what an analyser's default sweep gives


def test_impedance_fit_family_within_two_percent():
    # D, R, C, delta each x0.5-x2 around Table 1; delta held at its (known) value, since below
    # D/delta^2 (51 kHz for Table 1) the spectrum fixes C and delta only as C/delta (next tests).
    # The largest standard error over the family is D's where D and delta are both small: 1.7%
    # at 41 points, 0.76% at 201 (analysis: sqrt(diag((J^T J)^-1)) with weights 100), so the 2%
    # target is 2.6 standard errors of the worst member at 201 points. Measured, these 20
    # members: worst 1.13% (D, standard error 0.90%), 0.19% (R), 0.40% (C). At 41 points the
    # worst is 1.43% here but 2.41% over another 30 members: the 2% target needs more than 10
    # points a decade, which the next test records.
    worst = {}
    for i, true in enumerate(_family(20, seed=0)):
        Z = _noisy(_impedance(true, F_DENSE), np.random.default_rng(100 + i))
        fit = idf.fit_impedance(F_DENSE, Z, initial=P0.replace(delta=true.delta), weights=WEIGHT,
                                absolute_sigma=True)
        assert fit.success, (i, fit.message)
        assert fit.identifiable.complete
        for k in ("D", "R", "C"):
            e = abs(getattr(fit.params, k) / getattr(true, k) - 1.0)
            # a seeded draw beyond 4.5 standard errors has probability 7e-6 per parameter
            assert e < 4.5 * fit.rel_stderr[k], (i, k, e, fit.rel_stderr[k])
            worst[k] = max(worst.get(k, 0.0), e)
    assert max(worst.values()) < 0.02, worst


def test_impedance_fit_at_ten_points_a_decade_is_within_its_standard_errors():
    # the sparse sweep misses 2% for D in the worst corner of the family (standard error up to
    # 1.7%) but every fit says so in its standard errors
    for i, true in enumerate(_family(8, seed=1)):
        Z = _noisy(_impedance(true, F_SPARSE), np.random.default_rng(200 + i))
        fit = idf.fit_impedance(F_SPARSE, Z, initial=P0.replace(delta=true.delta))
        assert fit.success, fit.message
        for k in fit.free:
            e = abs(getattr(fit.params, k) / getattr(true, k) - 1.0)
            assert e < 4.5 * fit.rel_stderr[k], (i, k, e, fit.rel_stderr[k])
            assert fit.rel_stderr[k] < 0.025, (k, fit.rel_stderr[k])   # the analysis' 1.7% + 40%


def test_c_and_delta_together_are_reported_as_only_their_ratio():
    # fit=("D", "R", "C", "delta") over 0.01-100 Hz: C and delta are determined only as C/delta
    # (standard errors about 2000% each at Table 1); the fit must fail, naming C/delta, and the
    # ratio itself is still within 2% (measured worst 0.72% over 30 members at 201 points, 0.23%
    # over these 6).
    for i, true in enumerate(_family(6, seed=2)):
        Z = _noisy(_impedance(true, F_DENSE), np.random.default_rng(300 + i))
        fit = idf.fit_impedance(F_DENSE, Z, initial=P0, fit=("D", "R", "C", "delta"),
                                singular="fix")
        assert not fit.success
        assert "C/delta" in fit.message and "do not determine C, delta" in fit.message
        poor, products = practical_identifiability(fit)
        assert poor == ("C", "delta")
        assert [c.name for c in products] == ["C/delta"]
        ratio = products[0].value / (true.C / true.delta)
        assert abs(ratio - 1.0) < 0.02, (i, ratio)
        for k in ("D", "R"):
            assert abs(getattr(fit.params, k) / getattr(true, k) - 1.0) < 0.02, (i, k)
        # the parameters reported hold delta where it started, with C from C/delta there
        assert fit.params.delta == P0.delta and "params hold delta" in fit.message
        assert abs(fit.params.C / fit.params.delta / (true.C / true.delta) - 1.0) < 0.02, i


def test_c_and_delta_fitted_together_report_c_at_a_known_delta():
    # the call of the public API, fit=("D", "R", "C", "delta"), where delta is known (the
    # starting point's): the fit says delta is not determined (success False), and its params,
    # delta held, give D, R and C as the fit without delta does (within 2%: the target)
    for i, true in enumerate(_family(6, seed=5, fields=("D", "R", "C"))):
        Z = _noisy(_impedance(true, F_DENSE), np.random.default_rng(400 + i))
        fit = idf.fit_impedance(F_DENSE, Z, initial=P0, fit=("D", "R", "C", "delta"))
        assert not fit.success and "C/delta" in fit.message
        for k in ("D", "R", "C"):
            assert abs(getattr(fit.params, k) / getattr(true, k) - 1.0) < 0.02, (i, k)


def test_c_and_delta_are_reported_not_raised_when_the_fit_loses_their_rank():
    # on 10 points a decade the noise takes the Jacobian's rank at the solution to 3 (C/delta's
    # direction): reported as the poor determination is (success False, delta held in params),
    # the same outcome whatever the noise does, not a ValueError at one seed and a result at another
    true = P0.scaled(D=1.3, R=0.8, C=1.2)
    for seed in range(4):
        Z = _noisy(_impedance(true, F_SPARSE), np.random.default_rng(seed))
        fit = idf.fit_impedance(F_SPARSE, Z, fit=("D", "R", "C", "delta"))
        assert not fit.success and "C/delta" in fit.message and fit.params.delta == P0.delta
        # D, R and C as the fit at the known delta gives them (within 2.4% at 10 points a decade,
        # the worst of a family of 20: test_impedance_fit_at_ten_points_a_decade_is_within_its_
        # standard_errors; 3% leaves a margin for these four seeds)
        for k in ("D", "R", "C"):
            assert abs(getattr(fit.params, k) / getattr(true, k) - 1.0) < 0.03, (seed, k)


@pytest.mark.parametrize("band", [(1.0, 100.0), (10.0, 100.0)])
def test_a_band_above_the_diffusion_corner_does_not_give_a_confident_d(band):
    # above the diffusion corner (0.09 Hz for Table 1) the spectrum is R plus a Warburg element
    # C sqrt(D)/delta: D and C only as D*C^2
    f = np.logspace(math.log10(band[0]), math.log10(band[1]), 41)
    true = P0.scaled(D=1.3, R=0.8, C=1.2)
    Z = _noisy(_impedance(true, f), np.random.default_rng(5))
    fit = idf.fit_impedance(f, Z, initial=P0.replace(delta=true.delta))
    assert not fit.success
    assert "do not determine D, C" in fit.message and "D*C^2" in fit.message
    with pytest.raises(ValueError, match="D\\*C\\^2"):
        idf.fit_impedance(f, Z, initial=P0.replace(delta=true.delta), bad_fit="raise")


def test_cm_is_refused_by_name():
    Z = _impedance(P0, F_SPARSE)
    with pytest.raises(ValueError, match="Cm does not enter the impedance"):
        idf.fit_impedance(F_SPARSE, Z, fit=("D", "Cm"))


def test_h_with_delta_and_d_is_an_exact_invariance():
    Z = _impedance(P0, F_SPARSE)
    with pytest.raises(ValueError, match="h/delta"):
        idf.fit_impedance(F_SPARSE, Z, fit=("D", "h", "delta"))


def test_the_forms_of_the_data_give_one_fit():
    true = P0.scaled(D=1.4, R=0.7, C=1.3)
    Z = _noisy(_impedance(true, F_SPARSE), np.random.default_rng(6))
    ref = idf.fit_impedance(F_SPARSE, Z)
    fits = [idf.fit_impedance(F_SPARSE, admittance=1.0 / Z),
            idf.fit_impedance(F_SPARSE, magnitude=np.abs(Z), phase_deg=np.degrees(np.angle(Z))),
            idf.fit_impedance(F_SPARSE, 2.0 * Z, terminal=True)]
    for fit in fits:
        for k in ref.free:
            # the same residuals up to rounding of 1/Z, |Z| e^(j phase): the same optimum to the
            # optimiser's tolerance (1e-12 relative on the cost) and far below the 1% noise
            assert getattr(fit.params, k) == pytest.approx(getattr(ref.params, k), rel=1e-7)
    assert ref.data["f_hz"] is not None and np.allclose(ref.data["impedance"], Z)
    assert np.allclose(ref.data["omega"], 2 * np.pi * F_SPARSE)


def test_impedance_units_and_sign_conventions_are_checked_first():
    Z = _impedance(P0, F_SPARSE)
    with pytest.raises(ValueError, match="-phase"):
        idf.fit_impedance(F_SPARSE, np.conj(Z))
    with pytest.raises(ValueError, match="kohm"):
        idf.fit_impedance(F_SPARSE, Z / 1000.0)
    with pytest.raises(ValueError, match="radians"):
        idf.fit_impedance(F_SPARSE, magnitude=np.abs(Z), phase_deg=np.angle(Z))
    # skipped, the check leaves the fit to find the actuator the data describe: Z/1000 is R/1000
    # and C x 1000 (exact data: to the optimiser's tolerance)
    fit = idf.fit_impedance(F_SPARSE, Z / 1000.0, check_units=False)
    assert fit.success and fit.params.R == pytest.approx(P0.R / 1000.0, rel=1e-6)


def test_impedance_bad_input_names_the_argument():
    Z = _impedance(P0, F_SPARSE)
    with pytest.raises(TypeError, match="complex"):
        idf.fit_impedance(F_SPARSE, np.abs(Z))
    with pytest.raises(TypeError, match="exactly one form"):
        idf.fit_impedance(F_SPARSE, Z, admittance=1.0 / Z)
    with pytest.raises(TypeError, match="exactly one form"):
        idf.fit_impedance(F_SPARSE)
    with pytest.raises(TypeError, match="phase_deg"):
        idf.fit_impedance(F_SPARSE, magnitude=np.abs(Z))
    with pytest.raises(ValueError, match="strictly increasing"):
        idf.fit_impedance(F_SPARSE[::-1], Z)
    with pytest.raises(ValueError, match=r"f_hz must be finite and > 0 \[Hz\]"):
        idf.fit_impedance(np.r_[-1.0, F_SPARSE[1:]], Z)
    with pytest.raises(ValueError, match="shape of f_hz"):
        idf.fit_impedance(F_SPARSE, Z[:-1])
    with pytest.raises(ValueError, match="phase_deg must be within"):
        impedance_data(F_SPARSE[:2], magnitude=[1.0, 1.0], phase_deg=[0.0, 270.0])
    with pytest.raises(ValueError, match="max_rel_stderr"):
        idf.fit_impedance(F_SPARSE, Z, max_rel_stderr=0.0)
    with pytest.raises(ValueError, match="too few data"):
        idf.fit_impedance(F_SPARSE[:4], Z[:4])


def test_impedance_fit_plots_like_a_frequency_fit():
    fit = idf.fit_impedance(F_SPARSE, _impedance(P0.scaled(D=1.2), F_SPARSE))
    assert isinstance(fit.plot(), ct.ControlPlot)


# --------------------------------------------------------------------------------------------
# several DC biases
# --------------------------------------------------------------------------------------------
BIAS = np.linspace(-0.8, 0.8, 7)   # [V]


def _curves(b):
    """Known smooth curves over bias, x0.67-x1.5 at the ends: the hidden large-signal model."""
    return P0.scaled(D=math.exp(0.5 * b), R=1.0 + 0.4 * b * b, C=1.0 - 0.3 * b, Cm=1.0 + 0.2 * b)


def _spectra(params, f, seed):
    rng = np.random.default_rng(seed)
    Z = np.array([_noisy(_impedance(p, f), rng) for p in params])
    Y = np.array([_noisy(pc.displacement_response(p, 2j * np.pi * f), rng) for p in params])
    return Z, Y


@pytest.mark.parametrize("seed", [0, 1])
def test_bias_curves_recover_the_parameter_curves_within_five_percent(seed):
    # impedance and displacement at each of 7 biases, 10 points a decade, 1% noise: the fits'
    # standard errors are at most 0.69% (D), 0.31% (C), 0.24% (R, Cm), so 5% is 7 of the worst;
    # measured worst over both seeds 1.28% (D), 0.48% (R), 0.45% (C), 0.38% (Cm)
    true = [_curves(b) for b in BIAS]
    Z, Y = _spectra(true, F_SPARSE, seed)
    order = np.random.default_rng(seed).permutation(BIAS.size)   # any order of the biases
    bf = idf.fit_bias_curves(BIAS[order], F_SPARSE, Z[order], displacement=Y[order],
                             fit=("D", "R", "C", "Cm"), initial=P0)
    assert bf.success, bf.message
    table = bf.table
    assert tuple(table) == BIAS_TABLE_KEYS
    assert np.array_equal(table["bias"], BIAS)
    for k in ("D", "R", "C", "Cm"):
        want = np.array([getattr(p, k) for p in true])
        assert table[k].shape == BIAS.shape and table[k].dtype == float
        err = np.abs(table[k] / want - 1.0)
        assert np.all(err < 0.05), (k, err)
        assert np.all(err < 4.5 * bf.stderr[k] / table[k]), (k, err)


def test_bias_curves_from_impedance_alone_hold_cm():
    true = [_curves(b) for b in BIAS]
    Z, _ = _spectra(true, F_SPARSE, 3)
    bf = idf.fit_bias_curves(BIAS, F_SPARSE, Z, initial=P0)
    assert bf.success, bf.message
    assert np.all(bf.table["Cm"] == P0.Cm)
    for k in ("D", "R", "C"):
        want = np.array([getattr(p, k) for p in true])
        assert np.all(np.abs(bf.table[k] / want - 1.0) < 0.05), k
    with pytest.raises(ValueError, match="Cm does not enter the impedance"):
        idf.fit_bias_curves(BIAS, F_SPARSE, Z, fit=("D", "Cm"))


def test_a_shared_field_is_fitted_once_for_every_bias():
    # R common to every bias (x1.3), D and C per bias; the joint fit of 7 spectra gives R to
    # about 1%/sqrt(7 x 41 x 2) times its sensitivity: its standard error, 0.01%, is asserted
    true = [P0.scaled(D=math.exp(0.5 * b), R=1.3, C=1.0 - 0.3 * b) for b in BIAS]
    Z, _ = _spectra(true, F_SPARSE, 4)
    bf = idf.fit_bias_curves(BIAS, F_SPARSE, Z, fit=("D", "C"), shared="R", initial=P0)
    assert bf.success, bf.message
    assert set(bf.shared) == {"R"}
    rel = bf.shared_stderr["R"] / bf.shared["R"]
    assert 0 < rel < 0.005
    assert abs(bf.shared["R"] / (1.3 * P0.R) - 1.0) < 4.5 * rel
    assert np.all(bf.table["R"] == bf.shared["R"])
    assert bf.shared_identifiable.complete
    for k in ("D", "C"):
        want = np.array([getattr(p, k) for p in true])
        assert np.all(np.abs(bf.table[k] / want - 1.0) < 0.05), k


def test_bias_curves_bad_input():
    Z, _ = _spectra([P0, P0], F_SPARSE, 5)
    with pytest.raises(ValueError, match="distinct"):
        idf.fit_bias_curves([0.0, 0.0], F_SPARSE, Z)
    with pytest.raises(ValueError, match="both in fit"):
        idf.fit_bias_curves([0.0, 0.5], F_SPARSE, Z, fit=("D", "R"), shared=("R",))
    with pytest.raises(ValueError, match=r"shape of f_hz \(2, 41\)"):
        idf.fit_bias_curves([0.0, 0.5], F_SPARSE, Z[0])
    with pytest.raises(TypeError, match="bias"):
        idf.fit_bias_curves(["a", "b"], F_SPARSE, Z)
    with pytest.raises(ValueError, match="h/delta"):
        idf.fit_bias_curves([0.0, 0.5], F_SPARSE, Z, fit=("D", "C"), shared=("h", "delta"))


# --------------------------------------------------------------------------------------------
# the bench's extra dynamics
# --------------------------------------------------------------------------------------------
W_BENCH = 2 * np.pi * np.logspace(-2, 2, 161)   # 0.01-100 Hz, 40 points a decade [rad/s]


def _bench_family(n, seed):
    rng = np.random.default_rng(seed)

    def lu(lo, hi):
        return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))

    out = []
    for _ in range(n):
        p = P0.scaled(D=lu(0.7, 1.4), C=lu(0.7, 1.4), Cm=lu(0.7, 1.4))
        out.append((p, {"f_mode": lu(1.0, 10.0), "zeta": lu(0.03, 0.2),
                        "tau_sensor": lu(0.005, 0.1), "delay": lu(0.005, 0.05)}))
    return out


def test_extra_dynamics_family_is_recovered():
    # mode 1-10 Hz (zeta 0.03-0.2), sensor 5-100 ms, delay 5-50 ms, actuator x0.7-1.4, 1% noise
    # over 0.01-100 Hz: the fits' relative standard errors are at most 0.06% (f_mode), 0.10%
    # (delay), 0.83% (zeta), 0.78% (tau_sensor), 0.92% (C, Cm: they correlate with the sensor's
    # roll-off); each error within 4.5 of them, and within 3% (3.3 of the largest). Measured
    # worst over these 6 members: 0.07% (f_mode), 0.20% (delay), 1.0% (zeta), 1.4%
    # (tau_sensor), 1.0% (D), 1.8% (C), 1.7% (Cm).
    for i, (true, bench) in enumerate(_bench_family(6, seed=0)):
        G = _noisy(pc.displacement_response(true, 1j * W_BENCH) * extra_response(W_BENCH, **bench),
                   np.random.default_rng(400 + i))
        fit = idf.fit_extra_dynamics(W_BENCH, G, initial=P0, weights=WEIGHT, absolute_sigma=True)
        assert fit.success, (i, fit.message)
        assert fit.identifiable.complete
        for k, v in bench.items():
            e = abs(fit.values[k] / v - 1.0)
            assert e < 4.5 * fit.rel_stderr[k] and e < 0.03, (i, k, e, fit.rel_stderr[k])
        for k in ("D", "C", "Cm"):
            e = abs(getattr(fit.params, k) / getattr(true, k) - 1.0)
            assert e < 4.5 * fit.rel_stderr[k] and e < 0.03, (i, k, e)


def test_extra_dynamics_give_scenario_elements():
    true, bench = _bench_family(1, seed=1)[0]
    G = pc.displacement_response(true, 1j * W_BENCH) * extra_response(W_BENCH, **bench)
    frd = ct.frd(G, W_BENCH)
    fit = idf.fit_extra_dynamics(frd, initial=P0)
    assert fit.success, fit.message
    kw = fit.scenario_kwargs()
    assert float(ct.dcgain(kw["mechanics"])) == pytest.approx(1.0)
    wn = 2 * np.pi * bench["f_mode"]
    # noise-free data: the fit's values to the optimiser's tolerance (1e-12 on the cost)
    assert kw["mechanics"].poles() == pytest.approx(
        np.roots([1, 2 * bench["zeta"] * wn, wn * wn]), rel=1e-6)
    assert kw["sensor"].poles() == pytest.approx([-1.0 / bench["tau_sensor"]], rel=1e-6)
    assert kw["delay"] == pytest.approx(bench["delay"], rel=1e-6)
    sc = pc.Scenario(params=fit.params, t_end=2.0, **kw)
    assert sc.mechanics is kw["mechanics"] and sc.sensor is kw["sensor"]
    assert np.allclose(fit.response(W_BENCH), G, rtol=1e-6)


def test_extra_dynamics_elements_can_be_left_out():
    G = pc.displacement_response(P0, 1j * W_BENCH) * extra_response(W_BENCH, tau_sensor=0.04)
    fit = idf.fit_extra_dynamics(W_BENCH, G, fit=None, mode=False, delay=False, initial=P0)
    assert fit.success and fit.free == ("tau_sensor",)
    assert fit.values["tau_sensor"] == pytest.approx(0.04, rel=1e-6)
    assert fit.mechanics is None and fit.delay == 0.0
    with pytest.raises(ValueError, match="nothing to fit"):
        idf.fit_extra_dynamics(W_BENCH, G, fit=None, mode=False, sensor=False, delay=False)


def test_extra_dynamics_out_of_band_fail_honestly():
    # measured to 1 Hz only, a mode at 20 Hz, a 20 ms sensor and a 10 ms delay: below the band's
    # top they are a phase lag and a slight gain, which no fit separates
    w = 2 * np.pi * np.logspace(-2, 0, 81)
    G = _noisy(pc.displacement_response(P0, 1j * w) * extra_response(w, 20.0, 0.05, 0.02, 0.01),
               np.random.default_rng(7))
    # max_nfev: the search runs the sensor and the delay to its limit, slowly; 100 evaluations
    # per start get there already
    with pytest.raises(ValueError, match="no longer determine"):
        idf.fit_extra_dynamics(w, G, initial=P0, max_nfev=100)
    fit = idf.fit_extra_dynamics(w, G, initial=P0, singular="fix", max_nfev=100)
    assert not fit.success
    assert "tau_sensor" in fit.message and "delay" in fit.message


def test_extra_dynamics_bad_input():
    G = pc.displacement_response(P0, 1j * W_BENCH)
    with pytest.raises(TypeError, match="needs the measured response"):
        idf.fit_extra_dynamics(W_BENCH)
    with pytest.raises(TypeError, match="complex"):
        idf.fit_extra_dynamics(W_BENCH, np.abs(G))
    with pytest.raises(ValueError, match="f_mode must be"):
        idf.fit_extra_dynamics(W_BENCH, G, f_mode=-1.0)
    with pytest.raises(ValueError, match="mm/V"):
        idf.fit_extra_dynamics(W_BENCH, 1e3 * G)


# --------------------------------------------------------------------------------------------
# the command line
# --------------------------------------------------------------------------------------------
def _write_csv(path, header, columns):
    np.savetxt(path, np.column_stack(columns), delimiter=",", header=header, comments="")


@pytest.mark.parametrize("form", ["re_im", "mag_phase"])
def test_cli_identify_impedance_writes_the_library_fit(form, tmp_path):
    true = P0.scaled(D=1.3, R=0.8, C=1.2)
    Z = _noisy(_impedance(true, F_SPARSE), np.random.default_rng(8))
    path = tmp_path / "z.csv"
    if form == "re_im":
        _write_csv(path, "frequency,z_re,z_im", [F_SPARSE, Z.real, Z.imag])
    else:
        _write_csv(path, "freq,|Z|,phase", [F_SPARSE, np.abs(Z), np.degrees(np.angle(Z))])
    out = tmp_path / "out"
    assert main(["identify-impedance", str(path), "--out", str(out), "--quiet"]) == 0
    saved = json.loads((out / "fit.json").read_text())
    fit = idf.fit_impedance(F_SPARSE, Z)
    for k in fit.free:
        # np.savetxt writes 19 significant digits (%.18e), so the command fits the same numbers:
        # the same optimum to the optimiser's tolerance (1e-12 on the cost)
        assert saved["params"][k] == pytest.approx(getattr(fit.params, k), rel=1e-6)
    assert saved["success"] is True and (out / "fit.png").is_file()


def test_cli_identify_impedance_refuses_in_its_own_words(tmp_path, capsys):
    path = tmp_path / "z.csv"
    Z = _impedance(P0, F_SPARSE)
    _write_csv(path, "frequency,z_re,z_im", [F_SPARSE, Z.real, -Z.imag])
    with pytest.raises(SystemExit) as exc:
        main(["identify-impedance", str(path), "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "-phase" in err and "--no-unit-check" in err and "check_units" not in err
    _write_csv(path, "frequency,volts", [F_SPARSE, Z.real])
    with pytest.raises(SystemExit):
        main(["identify-impedance", str(path), "--out", str(tmp_path / "o")])
    assert "z_re, z_im" in capsys.readouterr().err


def test_c_and_delta_free_hold_delta_even_where_the_held_fit_fails_its_checks():
    # 12 frequencies and 10% noise: even with delta held D's standard error exceeds the limit,
    # so that fit fails its checks too; the params still hold delta (the free pair wanders to
    # C 10-40x off at these seeds) and the message says what the held fit could not do
    true = P0.scaled(D=1.3, R=0.8, C=1.2)
    f = np.logspace(-2, 2, 12)
    for seed in (0, 1):
        Z = _noisy(_impedance(true, f), np.random.default_rng(seed), level=0.1)
        fit = idf.fit_impedance(f, Z, fit=("D", "R", "C", "delta"))
        assert not fit.success and fit.params.delta == P0.delta
        assert "with delta held" in fit.message
        # C from C/delta at the known delta: within its own noise (10% a point over 12 points,
        # some 5% on C/delta; 30% is six of those), not a factor of ten
        assert abs(fit.params.C / true.C - 1.0) < 0.3, seed

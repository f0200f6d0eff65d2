"""Tests of polyctl.reduction: series models, second-order reductions and the error report.

Independent references: the series model built by numpy polynomial algebra, its roots by
``numpy.roots``, a Cholesky (Laub) balanced truncation, the Hankel singular values as square roots
of the eigenvalues of ``Wc Wo``, and the exact model by mpmath.
"""

import control as ct
import mpmath as mp
import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st

import polyctl as pc

ROOT_TOL = 1e-9  # np.roots (companion eigenvalues) of well-separated real roots: ~1e-13 measured


def coeffs(G):
    return np.atleast_1d(np.squeeze(G.num[0][0])), np.atleast_1d(np.squeeze(G.den[0][0]))


def numpy_series(p, n_terms, with_remainder=False):
    """(num, den) of the N-term series model by numpy polynomial algebra (not the package)."""
    k = 2 * p.D / (p.h * p.delta)
    poles = np.pi**2 * (2 * np.arange(n_terms) + 1) ** 2 * p.D / (4 * p.h**2)
    r = p.h / p.delta - np.sum(k / poles) if with_remainder else 0.0
    P = np.poly(-poles)
    GP = (1 + r) * P
    for i in range(n_terms):
        GP = np.polyadd(GP, k * np.poly(-np.delete(poles, i)))
    num = p.Cm * p.C * GP
    den = np.polyadd(P, p.R * p.C * np.polymul([1.0, 0.0], GP))
    return num / den[0], den / den[0]


def mp_exact(p, w):
    with mp.workdps(30):
        D, h, R, delta, C, Cm = (mp.mpf(getattr(p, k)) for k in ("D", "h", "R", "delta", "C",
                                                                   "Cm"))
        out = []
        for wi in w:
            s = mp.mpc(0, wi)
            g = mp.sqrt(D) / (delta * mp.sqrt(s)) * mp.tanh(h * mp.sqrt(s / D))
            out.append(complex(Cm / (s * R + 1 / (C * (1 + g)))))
    return np.array(out)


# -- series ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("n_terms", [1, 2, 3, 5])
@pytest.mark.parametrize("with_remainder", [False, True])
def test_series_tf_order_and_coefficients(table1, n_terms, with_remainder):
    G = pc.series_tf(table1, n_terms, with_remainder)
    assert isinstance(G, ct.TransferFunction)
    num, den = coeffs(G)
    assert len(den) == n_terms + 2 and len(num) == n_terms + 1
    assert G.input_labels == ["V"] and G.output_labels == ["y"]
    n_ref, d_ref = numpy_series(table1, n_terms, with_remainder)
    # rel 1e-11: coefficients are sums of positive products of numbers spanning ~10 decades
    np.testing.assert_allclose(num, n_ref, rtol=1e-11)
    np.testing.assert_allclose(den, d_ref, rtol=1e-11)


def test_series_tf_errors(table1):
    with pytest.raises(ValueError, match="n_terms"):
        pc.series_tf(table1, 0)
    with pytest.raises(TypeError, match="n_terms"):
        pc.series_tf(table1, 2.0)
    with pytest.raises(TypeError, match="p must be"):
        pc.series_tf(None, 2)


# -- paper / closed_form / dc ---------------------------------------------------------------------
def test_paper_drops_far_pole_and_zero(table1):
    num3, den3 = numpy_series(table1, 2)
    z3 = np.sort(np.roots(num3).real)
    p3 = np.sort(np.roots(den3).real)
    assert np.all(np.isreal(np.roots(den3))) and np.all(np.isreal(np.roots(num3)))
    # docs/paper_corrections.md: the far pole near -2300 rad/s and the far zero near -1070 rad/s for Table 1
    # (two to three significant figures, so 2%)
    assert p3[0] == pytest.approx(-2300, rel=2e-2)
    assert z3[0] == pytest.approx(-1070, rel=2e-2)
    num, den = coeffs(pc.reduced_tf(table1, "paper"))
    assert den[0] == 1.0 and len(den) == 3 and len(num) == 2
    np.testing.assert_allclose(np.sort(np.roots(den).real), p3[1:], rtol=ROOT_TOL)
    np.testing.assert_allclose(np.roots(num).real, z3[1:], rtol=ROOT_TOL)
    # DC gain equal to the third-order model's; rel 1e-12: a handful of roundings
    assert num[-1] / den[-1] == pytest.approx(num3[-1] / den3[-1], rel=1e-12)
    # which is ~10% below the exact DC gain (docs/paper_corrections.md)
    assert 0.09 < 1 - num[-1] / den[-1] / table1.dc_gain < 0.11


def test_dc_method_has_exact_dc_gain(table1):
    num, den = coeffs(pc.reduced_tf(table1, "dc"))
    exact = table1.Cm * table1.C * (1 + table1.h / table1.delta)
    # rel 1e-12: the remainder h/delta (1 - 80/(9 pi^2)) loses one digit to cancellation
    assert num[-1] / den[-1] == pytest.approx(exact, rel=1e-12)
    # same construction as "paper" on the series with remainder: check the kept roots
    num3, den3 = numpy_series(table1, 2, with_remainder=True)
    np.testing.assert_allclose(np.sort(np.roots(den).real), np.sort(np.roots(den3).real)[1:],
                               rtol=ROOT_TOL)
    np.testing.assert_allclose(np.roots(num).real, np.sort(np.roots(num3).real)[1:],
                               rtol=ROOT_TOL)


def test_closed_form_keeps_series_dc_gain(table1):
    num, den = coeffs(pc.reduced_tf(table1, "closed_form"))
    num3, den3 = numpy_series(table1, 2)
    # the closed form keeps b3'/a3' exactly (hand algebra: b2/a2 = (b3'/a1')/(a3'/a1'))
    assert num[-1] / den[-1] == pytest.approx(num3[-1] / den3[-1], rel=1e-12)


def test_reduced_tf_errors(table1):
    with pytest.raises(ValueError, match="unknown method"):
        pc.reduced_tf(table1, "hankel")
    with pytest.raises(ValueError, match="band"):
        pc.reduced_tf(table1, "fit", band=(10.0, 1.0))


# -- balanced -------------------------------------------------------------------------------------
def _gramians(sys):
    A, B, C = sys.A, sys.B, sys.C
    return (sla.solve_continuous_lyapunov(A, -B @ B.T),
            sla.solve_continuous_lyapunov(A.T, -C.T @ C))


def test_hankel_singular_values(table1):
    sys = pc.modal_plant(table1, 20)
    _, hsv = pc.model.reduction.balanced_truncation(sys, 2)
    Wc, Wo = _gramians(sys)
    ref = np.sort(np.sqrt(np.abs(np.linalg.eigvals(Wc @ Wo).real)))[::-1]
    assert np.all(np.diff(hsv) <= 0)
    # the leading values are well conditioned: eigvals of Wc Wo, rel 1e-9 (measured 1e-12);
    # trailing ones sink into rounding of Gramians spanning many decades
    np.testing.assert_allclose(hsv[:4], ref[:4], rtol=1e-9)


def test_balanced_matches_cholesky_square_root_method(table1):
    # a small modal plant whose Gramians still admit Cholesky factors (Laub's algorithm)
    sys = pc.modal_plant(table1, 8)
    red, hsv = pc.model.reduction.balanced_truncation(sys, 2)
    Wc, Wo = _gramians(sys)
    Lc, Lo = np.linalg.cholesky(Wc), np.linalg.cholesky(Wo)
    U, S, Vt = np.linalg.svd(Lo.T @ Lc)
    Si = np.diag(S[:2] ** -0.5)
    T, Ti = Lc @ Vt[:2].T @ Si, Si @ U[:, :2].T @ Lo.T
    ref = ct.ss(Ti @ sys.A @ T, Ti @ sys.B, sys.C @ T, 0)
    w = np.logspace(-4, 5, 200)
    # rel 1e-8: both factorisations are backward stable; Gramian condition ~1e6 here (measured
    # agreement 1e-13)
    np.testing.assert_allclose(np.ravel(red(1j * w)), np.ravel(ref(1j * w)), rtol=1e-8)
    G = pc.reduced_tf(table1, "balanced", n_modes=8)
    np.testing.assert_allclose(np.ravel(G(1j * w)), np.ravel(ref(1j * w)), rtol=1e-8)


def test_balanced_error_bound(table1):
    # the balanced truncation theorem: ||G - G_r||_inf <= 2 sum_{i > r} sigma_i
    sys = pc.modal_plant(table1, 60)
    red, hsv = pc.model.reduction.balanced_truncation(sys, 2)
    w = np.logspace(-4, 5, 600)
    err = np.max(np.abs(np.ravel(sys(1j * w)) - np.ravel(red(1j * w))))
    # 1e-6 relative slack: rounding in the tail sum (the bound is attained at DC for this
    # relaxation system, measured ratio 1 - 4e-10)
    assert err <= 2 * np.sum(hsv[2:]) * (1 + 1e-6)
    num, den = coeffs(pc.reduced_tf(table1, "balanced"))
    assert len(num) == 2 and len(den) == 3 and den[0] == 1.0
    assert np.all(np.roots(den).real < 0)


def test_balanced_rejects_unstable():
    with pytest.raises(ValueError, match="stable"):
        pc.model.reduction.balanced_truncation(ct.ss([[1.0]], [[1.0]], [[1.0]], [[0.0]]), 1)


# -- error report ---------------------------------------------------------------------------------
KEYS = {"model", "order", "max_rel_mag_err", "max_phase_err_deg", "dc_gain_err", "hinf_rel_err",
        "dc_gain"}


@pytest.fixture(scope="module")
def report(table1):
    return {r["model"]: r for r in pc.error_report(table1)}


def test_error_report_keys_and_sanity(report, table1):
    expected = {f"series N={n}" for n in (1, 2, 3)} | {f"reduced {m}"
                                                       for m in pc.model.reduction.REDUCTION_METHODS}
    assert set(report) == expected
    for name, r in report.items():
        assert set(r) == KEYS
        assert all(np.isfinite(v) for k, v in r.items() if k != "model")
        # triangle inequality: | |ratio| - 1 | <= |ratio - 1|
        assert 0 <= r["max_rel_mag_err"] <= r["hinf_rel_err"] * (1 + 1e-12)
        # |arg ratio| <= arcsin |ratio - 1| when |ratio - 1| < 1
        assert r["max_phase_err_deg"] <= np.degrees(np.arcsin(r["hinf_rel_err"])) + 1e-9
        assert r["dc_gain"] == pytest.approx(table1.dc_gain * (1 + r["dc_gain_err"]), rel=1e-12)
        assert r["order"] == (int(name[-1]) + 1 if name.startswith("series") else 2)
    # rel 1e-12: the remainder makes the DC gain exact (one digit lost to cancellation)
    assert abs(report["reduced dc"]["dc_gain_err"]) < 1e-12
    # hand algebra for the truncation: 1 - (1 + (h/delta)(8/pi^2) sum 1/(2n+1)^2) / (1 + h/delta)
    hd = table1.h / table1.delta
    for n in (1, 2, 3):
        partial = sum(1 / (2 * i + 1) ** 2 for i in range(n))
        loss = 1 - (1 + hd * 8 / np.pi**2 * partial) / (1 + hd)
        assert report[f"series N={n}"]["dc_gain_err"] == pytest.approx(-loss, rel=1e-9)


def test_error_report_against_mpmath(table1, report):
    w = np.logspace(-2, 2, 400)  # the documented default grid
    exact = mp_exact(table1, w)
    num, den = coeffs(pc.reduced_tf(table1, "paper"))
    ratio = np.polyval(num, 1j * w) / np.polyval(den, 1j * w) / exact
    r = report["reduced paper"]
    # rel 1e-9: float64 evaluation of the same ratio on the same grid
    assert r["hinf_rel_err"] == pytest.approx(np.max(np.abs(ratio - 1)), rel=1e-9)
    assert r["max_rel_mag_err"] == pytest.approx(np.max(np.abs(np.abs(ratio) - 1)), rel=1e-9)
    assert r["max_phase_err_deg"] == pytest.approx(np.max(np.abs(np.degrees(np.angle(ratio)))),
                                                   rel=1e-9)


def test_error_ordering_on_table1(report):
    """Measured on Table 1 (0.01-100 rad/s): fit 11.0% < balanced 14.6% < dc 33.6% < paper 47.2%."""
    e = {k.removeprefix("reduced "): v["hinf_rel_err"] for k, v in report.items()}
    assert e["fit"] < e["dc"] < e["paper"]
    assert e["balanced"] < e["dc"]
    # the series error falls as the order rises
    assert e["series N=3"] < e["series N=2"] < e["series N=1"]


def test_error_report_custom_models(table1):
    w = np.logspace(-1, 1, 20)
    rows = pc.error_report(table1, {"modal": pc.modal_plant(table1, 10)}, omega=w)
    assert [r["model"] for r in rows] == ["modal"]
    assert rows[0]["order"] == 11
    # modal plant with remainder: exact DC gain (rel 1e-12) and 1.2% error at 10 modes (measured)
    assert abs(rows[0]["dc_gain_err"]) < 1e-12
    assert rows[0]["hinf_rel_err"] < 0.02
    text = pc.error_table(rows)
    assert "modal" in text and "Hinf" in text


def test_error_table_format(report):
    text = pc.error_table(list(report.values()))
    lines = text.splitlines()
    assert len(lines) == 2 + len(report)
    assert "reduced paper" in text and "%" in text


def test_reduced_coefficients_numeric(table1):
    from polyctl.model.reduction import reduced_coefficients_numeric

    num, den = coeffs(pc.reduced_tf(table1, "dc"))
    np.testing.assert_array_equal(reduced_coefficients_numeric(table1, "dc"),
                                  [den[1], den[2], num[0], num[1]])


# -- property test --------------------------------------------------------------------------------
def log_uniform(lo, hi):
    return st.floats(np.log10(lo), np.log10(hi)).map(lambda e: float(10.0**e))


@settings(max_examples=50, deadline=None, database=None)
@given(D=log_uniform(1e-12, 1e-8), h=log_uniform(1e-6, 1e-4), R=log_uniform(1.0, 1e3),
       delta=log_uniform(1e-9, 1e-7), C=log_uniform(1e-6, 1e-2), Cm=log_uniform(1e-4, 1e-1))
def test_reduced_models_stable_positive(D, h, R, delta, C, Cm):
    p = pc.ActuatorParams(D=D, h=h, R=R, delta=delta, C=C, Cm=Cm)
    for method in ("paper", "closed_form", "dc"):
        num, den = coeffs(pc.reduced_tf(p, method))
        assert len(num) == 2 and len(den) == 3
        c = np.r_[num, den]
        assert np.all(np.isfinite(c)) and np.all(c > 0), (method, c)
        assert np.all(np.roots(den).real < 0)
    num, den = coeffs(pc.reduced_tf(p, "dc"))
    # exact DC gain for any parameters; rel 1e-9: roots over many decades lose some digits
    assert num[-1] / den[-1] == pytest.approx(Cm * C * (1 + h / delta), rel=1e-9)


def test_error_report_accepts_frequency_response_data(table1):
    w = np.logspace(-3, 3, 600)
    rows = pc.error_report(table1, {"exact data": pc.full_model_frd(table1, w)})
    # the exact model sampled at 600 points/6 decades and interpolated in log-frequency: the
    # interpolation error is ~ (d log w)^2 * curvature ~ 1e-4
    assert rows[0]["hinf_rel_err"] < 1e-3
    assert rows[0]["order"] == -1 and np.isnan(rows[0]["dc_gain"])
    with pytest.raises(ValueError, match="band"):
        pc.error_report(table1, {"narrow": pc.full_model_frd(table1, np.logspace(-1, 1, 50))})

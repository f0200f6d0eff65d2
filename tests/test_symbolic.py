"""Tests of polyctl.symbolic against an independent SymPy construction, hand algebra and mpmath."""

import mpmath as mp
import numpy as np
import pytest
import sympy as sp

import polyctl as pc
from polyctl.model import symbolic as sy

D, h, R, delta, C, Cm = sp.symbols("D h R delta C Cm", positive=True)
s = sp.Symbol("s")
TABLE1 = {"D": 2e-10, "h": 30e-6, "R": 15.0, "delta": 25e-9, "C": 5.33e-5}


def _subs(p):
    return {D: p.D, h: p.h, R: p.R, delta: p.delta, C: p.C, Cm: p.Cm}


def _exact_rational(p):
    """Table 1 values as exact rationals (so that sympy comparisons are exact)."""
    return {D: sp.Rational(2, 10**10), h: sp.Rational(30, 10**6), delta: sp.Rational(25, 10**9),
            R: sp.Integer(15), C: sp.Rational(533, 10**7), Cm: sp.nsimplify(p.Cm)}


def independent_tf(n_terms, with_remainder=False):
    """y/V for the N-term series, built by hand: multiply through by prod(s + p_n).

    With ``G_N = 1 + sum_n k/(s+p_n) (+ r)`` and ``P = prod_n (s + p_n)``,
    ``y/V = Cm C (G_N P) / (P + s R C (G_N P))``, monic after division by ``R C (1 + r)``.
    """
    k = 2 * D / (h * delta)
    poles = [sp.pi**2 * (2 * n + 1) ** 2 * D / (4 * h**2) for n in range(n_terms)]
    P = sp.Mul(*[s + pn for pn in poles])
    r = 0
    if with_remainder:
        r = h / delta - sum(k / pn for pn in poles)
    GP = (1 + r) * P + sum(k * sp.Mul(*[s + q for j, q in enumerate(poles) if j != i])
                           for i in range(n_terms))
    lead = R * C * (1 + r)
    num = sp.Poly(sp.expand(Cm * C * GP / lead), s)
    den = sp.Poly(sp.expand((P + s * R * C * GP) / lead), s)
    return num, den


@pytest.mark.parametrize("with_remainder", [False, True])
def test_series_transfer_function_2_equals_independent_construction(with_remainder):
    num, den = sy.series_transfer_function(2, with_remainder)
    num_i, den_i = independent_tf(2, with_remainder)
    assert den.degree() == 3 and num.degree() == 2
    assert den.LC() == 1
    for a, b in zip(num.all_coeffs(), num_i.all_coeffs(), strict=True):
        assert sp.simplify(a - b) == 0
    for a, b in zip(den.all_coeffs(), den_i.all_coeffs(), strict=True):
        assert sp.simplify(a - b) == 0


@pytest.mark.parametrize("n_terms", [1, 3])
def test_series_transfer_function_numpy(n_terms, table1):
    """The same model by numpy polynomial algebra on numbers, for N = 1 and 3."""
    p = table1
    k = p.diffusion_gain
    poles = [np.pi**2 * (2 * n + 1) ** 2 * p.D / (4 * p.h**2) for n in range(n_terms)]
    P = np.poly(-np.array(poles))
    GP = P.copy()
    for i in range(n_terms):
        GP = np.polyadd(GP, k * np.poly([-q for j, q in enumerate(poles) if j != i]))
    num = p.Cm * GP / p.R
    den = np.polyadd(P, p.R * p.C * np.polymul([1.0, 0.0], GP)) / (p.R * p.C)
    f = sp.lambdify(list(_subs(p)), sy.series_transfer_function(n_terms)[0].all_coeffs())
    g = sp.lambdify(list(_subs(p)), sy.series_transfer_function(n_terms)[1].all_coeffs())
    # rel 1e-12: the coefficients span 10 decades and are sums of a few positive terms
    np.testing.assert_allclose(np.array(f(*_subs(p).values()), float), num, rtol=1e-12)
    np.testing.assert_allclose(np.array(g(*_subs(p).values()), float), den, rtol=1e-12)


def test_exact_g_matches_numeric(table1):
    g = sp.lambdify((s,), sy.exact_g().subs(_subs(table1)), "mpmath")
    for sv in (0.01j, 1j, 100j):
        with mp.workdps(30):
            ref = complex(g(mp.mpc(sv)))
        # 1e-12: float64 evaluation of tanh(z)/z against 30 digits
        assert pc.model.exact.diffusion_ratio(table1, sv) == pytest.approx(ref, rel=1e-12)


def test_mittag_leffler_series_sums_to_h_over_delta_at_dc():
    # the infinite Sum at s = 0: (2D/(h delta)) (4 h^2/(pi^2 D)) sum 1/(2n+1)^2, and
    # sum 1/(2n+1)^2 = pi^2/8, so the series adds up to h/delta
    n = sp.Symbol("n", integer=True, nonnegative=True)
    assert sp.summation(1 / (2 * n + 1) ** 2, (n, 0, sp.oo)) == sp.pi**2 / 8
    at_dc = sy.series_g().subs(s, 0).doit()
    assert sp.simplify(at_dc - h / delta) == 0
    # and g(s) -> h/delta as s -> 0 in the closed form
    assert sp.limit(sy.exact_g(), s, 0, "+") == h / delta


def test_mittag_leffler_series_equals_g_off_dc(table1):
    """The summand of series_g(), summed by mpmath, equals the tanh form of g at s = j."""
    series = sy.series_g()
    (sum_,) = series.atoms(sp.Sum)
    n, lo, hi = sum_.limits[0]
    assert (lo, hi) == (0, sp.oo)
    vals = _exact_rational(table1)
    term = sp.lambdify((n,), (series / sum_ * sum_.function).subs(vals).subs(s, sp.I), "mpmath")
    with mp.workdps(30):
        total = mp.nsum(term, [0, mp.inf])
        ref = sp.N(sy.exact_g().subs(vals).subs(s, sp.I), 30)
        # 1e-20: nsum's extrapolation of a 1/n^2 tail at 30 digits, far below float64
        assert abs(complex(total) - complex(ref)) < 1e-20 * abs(complex(ref))


def test_series_g_truncated_terms():
    k = 2 * D / (h * delta)
    p0 = sp.pi**2 * D / (4 * h**2)
    assert sp.simplify(sy.series_g(1) - k / (s + p0)) == 0
    assert sp.simplify(sy.series_g(2) - k / (s + p0) - k / (s + 9 * p0)) == 0


@pytest.mark.parametrize("n_terms", [1, 2, 3, 4])
def test_dc_gain_loss_of_truncation(n_terms, table1):
    num, den = sy.series_transfer_function(n_terms)
    dc = num.eval(0) / den.eval(0)
    # hand algebra: g_N(0) = (h/delta) (8/pi^2) sum_{n<N} 1/(2n+1)^2
    partial = sum(sp.Rational(1, (2 * i + 1) ** 2) for i in range(n_terms))
    expected = Cm * C * (1 + h / delta * 8 / sp.pi**2 * partial)
    assert sp.simplify(dc - expected) == 0
    loss = 1 - float((dc / (Cm * C * (1 + h / delta))).subs(_subs(table1)))
    if n_terms == 2:
        # docs/paper_corrections.md: "about 10% at N = 2"; by hand 1 - (8/pi^2)(10/9) = 9.94% of h/delta
        assert 0.09 < loss < 0.11
        assert loss == pytest.approx((1 - 80 / (9 * np.pi**2)) * 1200 / 1201, rel=1e-12)


@pytest.mark.parametrize("n_terms", [1, 2, 3])
def test_remainder_restores_dc_gain_exactly(n_terms):
    r = sy.remainder(n_terms)
    assert D not in r.free_symbols  # docs/paper_corrections.md: the remainder is independent of D
    k = 2 * D / (h * delta)
    assert sp.simplify(r - (h / delta - sum(k / sy.pole(i) for i in range(n_terms)))) == 0
    num, den = sy.series_transfer_function(n_terms, with_remainder=True)
    assert sp.simplify(num.eval(0) / den.eval(0) - Cm * C * (1 + h / delta)) == 0
    # the series model with remainder at s = 0 equals g(0)
    assert sp.simplify(sy.series_g(n_terms, with_remainder=True).subs(s, 0) - h / delta) == 0


def test_series_coefficients_keys():
    c = sy.series_coefficients(2)
    assert set(c) == {"b1'", "b2'", "b3'", "a1'", "a2'", "a3'"}
    # leading numerator coefficient Cm/R: y/V -> Cm/(s R) at high frequency
    assert sp.simplify(c["b1'"] - Cm / R) == 0
    # a1' is dominated by 1/(R C) (docs/paper_corrections.md): a1' - 1/(R C) = k + (p0 + p1), by hand
    k = 2 * D / (h * delta)
    p0 = sp.pi**2 * D / (4 * h**2)
    assert sp.simplify(c["a1'"] - 1 / (R * C) - 2 * k - 10 * p0) == 0


def test_reduced_coefficients_symbols_and_values(table1):
    rc = sy.reduced_coefficients()
    assert set(rc) == {"a1", "a2", "b1", "b2"}
    allowed = {"D", "h", "R", "delta", "C", "Cm"}
    for expr in rc.values():
        assert {str(x) for x in expr.free_symbols} <= allowed
        assert all(x.is_positive for x in expr.free_symbols)
    # Cm only in the numerator
    assert Cm not in rc["a1"].free_symbols and Cm not in rc["a2"].free_symbols
    # numbers: sympy substitution against reduced_tf(p, "closed_form")
    G = pc.reduced_tf(table1, "closed_form")
    num, den = np.squeeze(G.num[0][0]), np.squeeze(G.den[0][0])
    vals = _subs(table1)
    got = {"a1": den[1], "a2": den[2], "b1": num[0], "b2": num[1]}
    for key, expr in rc.items():
        # rel 1e-12: sympy evaluation at 15 digits against float64 lambdify of the same expression
        assert got[key] == pytest.approx(float(expr.subs(vals)), rel=1e-12)


def test_reduced_coefficients_keep_series_dc_gain():
    rc = sy.reduced_coefficients()
    num, den = sy.series_transfer_function(2)
    assert sp.simplify(rc["b2"] / rc["a2"] - num.eval(0) / den.eval(0)) == 0
    rc_r = sy.reduced_coefficients(with_remainder=True)
    assert sp.simplify(rc_r["b2"] / rc_r["a2"] - Cm * C * (1 + h / delta)) == 0


def test_closed_form_within_one_percent_of_numeric_factorisation(table1):
    a = pc.reduced_tf(table1, "closed_form")
    b = pc.reduced_tf(table1, "paper")
    ca = np.r_[np.squeeze(a.num[0][0]), np.squeeze(a.den[0][0])]
    cb = np.r_[np.squeeze(b.num[0][0]), np.squeeze(b.den[0][0])]
    # 1%: the order-of-magnitude factorisation neglects terms of relative size
    # |p_far - a1'| / a1' ~ (p0 + p1) / (1/(R C)); measured 0.2% on Table 1
    np.testing.assert_allclose(ca, cb, rtol=1e-2)


def test_coefficient_function_and_errors(table1):
    f = sy.coefficient_function("reduced")
    assert f is sy.coefficient_function("reduced")  # cached
    num, den = f(*(getattr(table1, k) for k in ("D", "h", "R", "delta", "C", "Cm")))
    assert den[0] == 1 and len(num) == 2 and len(den) == 3
    with pytest.raises(ValueError, match="unknown kind"):
        sy.coefficient_function("cubic")
    with pytest.raises(ValueError, match="n_terms"):
        sy.series_transfer_function(0)

"""Symbolic model reduction with SymPy.

The derivation, step by step (docs/paper_corrections.md corrects the printed eqs. 15-17):

1. ``g(s) = sqrt(D)/(delta sqrt(s)) tanh(h sqrt(s/D))`` (:func:`exact_g`).
2. The Mittag-Leffler expansion ``tanh z = sum_n 2z / (z^2 + ((2n+1) pi/2)^2)`` turns it into
   ``g(s) = k sum_{n>=0} 1/(s + p_n)`` with ``k = 2D/(h delta)`` and
   ``p_n = pi^2 (2n+1)^2 D / (4 h^2)`` (:func:`series_g`).
3. Truncating at ``N`` terms makes ``y/V = Cm / (s R + 1/(C (1 + g_N)))`` rational of order ``N + 1``
   (:func:`series_transfer_function`; eq. 16 at ``N = 2``). An optional constant remainder
   ``r_N = h/delta - sum_{n<N} k/p_n`` restores the exact DC gain for any D.
4. The cubic of eq. (16) has a far pole near ``-a1'`` (``a1'`` is dominated by ``1/(R C)``) and a far
   zero near ``-b2'/b1'``. Factorising by orders of magnitude,
   ``s^3 + a1' s^2 + a2' s + a3' ~ (s + a1') (s^2 + (a2'/a1') s + a3'/a1')`` and
   ``b1' s^2 + b2' s + b3' ~ b1' (s + b2'/b1') (s + b3'/b2')``; dropping the far pair gives eq. (17)
   with ``a1 = a2'/a1'``, ``a2 = a3'/a1'``, ``b1 = b2'/a1'``, ``b2 = b3'/a1'``, which keeps the DC gain
   of eq. (16) exactly (:func:`reduced_coefficients`).

Numeric models are made through cached :func:`sympy.lambdify` functions, so a new parameter set
costs microseconds after the first call.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import sympy as sp

from .._validate import check_bool, check_int

__all__ = [
    "symbols",
    "s",
    "exact_g",
    "series_g",
    "series_transfer_function",
    "series_coefficients",
    "reduced_coefficients",
    "remainder",
    "coefficient_function",
]

#: The physical symbols, all positive: D, h, R, delta, C, Cm.
D, h, R, delta, C, Cm = sp.symbols("D h R delta C Cm", positive=True)
symbols = (D, h, R, delta, C, Cm)
#: The Laplace variable.
s = sp.Symbol("s")
_n = sp.Symbol("n", integer=True, nonnegative=True)


def exact_g() -> sp.Expr:
    """``g(s)`` of the exact model as a SymPy expression.

    Returns
    -------
    sympy.Expr
        ``sqrt(D)/(delta sqrt(s)) tanh(h sqrt(s/D))`` in the module's symbols.

    Examples
    --------
    >>> exact_g()
    sqrt(D)*tanh(h*sqrt(s)/sqrt(D))/(delta*sqrt(s))
    """
    return sp.sqrt(D) / (delta * sp.sqrt(s)) * sp.tanh(h * sp.sqrt(s / D))


def pole(n: int):
    """``p_n = pi^2 (2n+1)^2 D / (4 h^2)`` [1/s]; ``n`` an integer >= 0 or a SymPy expression."""
    if not isinstance(n, sp.Basic):
        n = check_int(n, "n", 0)
    return sp.pi**2 * (2 * n + 1) ** 2 * D / (4 * h**2)


def series_g(n_terms: int | None = None, with_remainder: bool = False) -> sp.Expr:
    """The Mittag-Leffler series of ``g(s)``.

    Parameters
    ----------
    n_terms : int or None, optional
        Terms kept [1], ``>= 1``; None for the infinite :class:`sympy.Sum`.
    with_remainder : bool, optional
        Add the constant remainder :func:`remainder` of the truncated terms.

    Returns
    -------
    sympy.Expr
        The series in ``s`` and the module's symbols.

    Raises
    ------
    TypeError, ValueError
        For a bad ``n_terms`` or ``with_remainder``.

    Examples
    --------
    >>> series_g(1)
    2*D/(delta*h*(pi**2*D/(4*h**2) + s))
    """
    with_remainder = check_bool(with_remainder, "with_remainder")
    if n_terms is not None:
        n_terms = check_int(n_terms, "n_terms", 1)
    k = 2 * D / (h * delta)
    if n_terms is None:
        return k * sp.Sum(1 / (s + sp.pi**2 * (2 * _n + 1) ** 2 * D / (4 * h**2)), (_n, 0, sp.oo))
    g = sum((k / (s + pole(i)) for i in range(n_terms)), sp.Integer(0))
    if with_remainder:
        g += remainder(n_terms)
    return g


def remainder(n_terms: int) -> sp.Expr:
    """Constant remainder of the series truncated at ``n_terms``: it does not depend on D.

    ``h/delta - sum_{n<N} k/p_n = (h/delta) (1 - (8/pi^2) sum_{n<N} 1/(2n+1)^2)``.

    Parameters
    ----------
    n_terms : int
        Terms kept [1], ``>= 1``.

    Returns
    -------
    sympy.Expr
        The remainder [1] in ``h`` and ``delta``.

    Raises
    ------
    TypeError, ValueError
        For a bad ``n_terms``.

    Examples
    --------
    >>> remainder(2)
    -80*h/(9*pi**2*delta) + h/delta
    """
    n_terms = check_int(n_terms, "n_terms", 0)
    partial = sum((sp.Rational(1, (2 * i + 1) ** 2) for i in range(n_terms)), sp.Integer(0))
    return sp.simplify(h / delta * (1 - 8 / sp.pi**2 * partial))


def series_transfer_function(n_terms: int, with_remainder: bool = False) -> tuple[sp.Poly, sp.Poly]:
    """``(num, den)``: SymPy polynomials in ``s`` of the truncated model, ``den`` monic.

    ``y/V = Cm / (s R + 1/(C (1 + g_N(s))))``; ``den`` has degree ``n_terms + 1`` and ``num`` degree
    ``n_terms``. Cached.

    Parameters
    ----------
    n_terms : int
        Terms of the series kept [1], ``>= 1``.
    with_remainder : bool, optional
        Keep the constant remainder (exact DC gain).

    Returns
    -------
    num : sympy.Poly
        Numerator in ``s``.
    den : sympy.Poly
        Monic denominator in ``s``.

    Raises
    ------
    TypeError, ValueError
        For a bad ``n_terms`` or ``with_remainder``.

    Examples
    --------
    >>> num, den = series_transfer_function(1)
    >>> num.degree(), den.degree()
    (1, 2)
    """
    return _series_tf(check_int(n_terms, "n_terms", 1),
                      check_bool(with_remainder, "with_remainder"))


@functools.cache
def _series_tf(n_terms: int, with_remainder: bool):
    g = series_g(n_terms, with_remainder)
    G = sp.cancel(sp.together(Cm / (s * R + 1 / (C * (1 + g)))))
    num, den = sp.fraction(G)
    num = sp.Poly(sp.expand(num), s)
    den = sp.Poly(sp.expand(den), s)
    lead = den.LC()
    num = sp.Poly([sp.simplify(c / lead) for c in num.all_coeffs()], s)
    den = sp.Poly([sp.simplify(c / lead) for c in den.all_coeffs()], s)
    return num, den


def series_coefficients(n_terms: int = 2, with_remainder: bool = False) -> dict[str, sp.Expr]:
    """Coefficients of the truncated model, named as in eq. (16).

    Numerator ``b1' s^N + ... + b(N+1)'``; monic denominator ``s^(N+1) + a1' s^N + ... + a(N+1)'``.

    Parameters
    ----------
    n_terms : int, optional
        Terms of the series kept [1], ``>= 1`` (eq. 16 for 2).
    with_remainder : bool, optional
        Keep the constant remainder (exact DC gain).

    Returns
    -------
    dict of str to sympy.Expr
        ``{"b1'": ..., "a1'": ...}`` in the module's symbols.

    Raises
    ------
    TypeError, ValueError
        For a bad ``n_terms`` or ``with_remainder``.

    Examples
    --------
    >>> sorted(series_coefficients(1))
    ["a1'", "a2'", "b1'", "b2'"]
    >>> series_coefficients(1)["b1'"]
    Cm/R
    """
    num, den = series_transfer_function(n_terms, with_remainder)
    out = {}
    for i, c in enumerate(num.all_coeffs()):
        out[f"b{i + 1}'"] = c
    for i, c in enumerate(den.all_coeffs()[1:]):
        out[f"a{i + 1}'"] = c
    return out


@functools.cache
def _reduced(with_remainder: bool):
    c3 = series_coefficients(2, with_remainder)
    a1p = c3["a1'"]
    return {
        "a1": sp.simplify(c3["a2'"] / a1p),
        "a2": sp.simplify(c3["a3'"] / a1p),
        "b1": sp.simplify(c3["b2'"] / a1p),
        "b2": sp.simplify(c3["b3'"] / a1p),
    }


def reduced_coefficients(with_remainder: bool = False) -> dict[str, sp.Expr]:
    """Closed-form coefficients of eq. (17), ``(b1 s + b2)/(s^2 + a1 s + a2)``.

    With ``with_remainder`` the series carries the constant remainder, so the DC gain ``b2/a2``
    equals the exact ``Cm C (1 + h/delta)``.

    Parameters
    ----------
    with_remainder : bool, optional
        Reduce the series with its constant remainder.

    Returns
    -------
    dict of str to sympy.Expr
        ``{"a1", "a2", "b1", "b2"}``: expressions in the symbols ``D, h, R, delta, C, Cm`` (the
        paper's method).

    Raises
    ------
    TypeError
        For a ``with_remainder`` that is not a bool.

    Examples
    --------
    >>> sorted(reduced_coefficients())
    ['a1', 'a2', 'b1', 'b2']
    """
    return dict(_reduced(check_bool(with_remainder, "with_remainder")))


def coefficient_function(kind: str, n_terms: int = 2,
                         with_remainder: bool = False) -> Callable[..., tuple[tuple, tuple]]:
    """A cached numeric function ``f(D, h, R, delta, C, Cm) -> (num, den)`` of coefficient tuples.

    Parameters
    ----------
    kind : {"series", "reduced"}
        ``"series"``: eq. (16) for ``n_terms``; ``"reduced"``: eq. (17).
    n_terms : int, optional
        Terms of the series [1], ``>= 1``.
    with_remainder : bool, optional
        Keep the constant remainder.

    Returns
    -------
    callable
        ``f(D, h, R, delta, C, Cm)`` (SI values) returning ``(num, den)``, tuples of floats in
        descending powers of ``s``.

    Raises
    ------
    ValueError
        For an unknown ``kind`` or a bad ``n_terms``.

    Examples
    --------
    >>> f = coefficient_function("reduced")
    >>> num, den = f(*pc.ActuatorParams.paper().as_dict().values())
    >>> len(num), len(den)
    (2, 3)
    """
    if not isinstance(kind, str) or kind not in ("reduced", "series"):
        raise ValueError(f"unknown kind {kind!r}; valid: ['reduced', 'series']")
    return _coefficient_function(kind, check_int(n_terms, "n_terms", 1),
                                 check_bool(with_remainder, "with_remainder"))


@functools.cache
def _coefficient_function(kind: str, n_terms: int, with_remainder: bool):
    if kind == "series":
        num, den = series_transfer_function(n_terms, with_remainder)
        exprs = (tuple(num.all_coeffs()), tuple(den.all_coeffs()))
    else:  # reduced
        c = _reduced(with_remainder)
        exprs = ((c["b1"], c["b2"]), (sp.Integer(1), c["a1"], c["a2"]))
    return sp.lambdify(symbols, exprs, modules="math")

"""Tests of polyctl.exact against an independent mpmath evaluation of the corrected eq. (14).

Reference: ``y/V = Cm / (s R + 1/(C (1 + g)))``, ``g = sqrt(D)/(delta sqrt(s)) tanh(h sqrt(s/D))``,
``I/V = 1/(R + 1/(s C (1 + g)))``, evaluated with 40 significant digits.
"""

import itertools
import math

import control as ct
import mpmath as mp
import numpy as np
import pytest

import polyctl as pc
from polyctl.model.exact import tanhc

DPS = 40
#: 1e-9: the required accuracy; the float64 evaluation is measured at ~1e-15 (a few roundings),
#: so this leaves six decades of margin and only catches formula or branch errors.
REL_TOL = 1e-9
OMEGA = np.logspace(-6, 9, 46)


def _mp_g(D, h, delta, s):
    return mp.sqrt(D) / (delta * mp.sqrt(s)) * mp.tanh(h * mp.sqrt(s / D))


def mp_displacement(p, s):
    with mp.workdps(DPS):
        D, h, R, delta, C, Cm = (mp.mpf(getattr(p, k)) for k in ("D", "h", "R", "delta", "C",
                                                                   "Cm"))
        s = mp.mpc(complex(s))
        g = _mp_g(D, h, delta, s)
        return complex(Cm / (s * R + 1 / (C * (1 + g))))


def mp_admittance(p, s):
    with mp.workdps(DPS):
        D, h, R, delta, C = (mp.mpf(getattr(p, k)) for k in ("D", "h", "R", "delta", "C"))
        s = mp.mpc(complex(s))
        g = _mp_g(D, h, delta, s)
        return complex(1 / (R + 1 / (s * C * (1 + g))))


def _grid():
    """Parameters over several decades: the corners of the box and the centre, plus Table 1."""
    axes = {"D": (1e-12, 1e-8), "h": (1e-6, 1e-4), "R": (1.0, 1e3), "delta": (1e-9, 1e-7),
            "C": (1e-6, 1e-2)}
    out = [dict(zip(axes, corner, strict=True)) for corner in itertools.product(*axes.values())]
    out.append({k: math.sqrt(a * b) for k, (a, b) in axes.items()})
    out.append({"D": 2e-10, "h": 30e-6, "R": 15.0, "delta": 25e-9, "C": 5.33e-5})
    return [pc.ActuatorParams(**d, Cm=3e-3) for d in out]


PARAM_GRID = _grid()


def _rel_err(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.max(np.abs(a / b - 1.0))


@pytest.mark.parametrize("p", PARAM_GRID, ids=lambda p: f"D{p.D:g}-h{p.h:g}-R{p.R:g}-"
                         f"d{p.delta:g}-C{p.C:g}")
def test_displacement_matches_mpmath(p):
    s = 1j * OMEGA
    ref = np.array([mp_displacement(p, si) for si in s])
    assert _rel_err(pc.displacement_response(p, s), ref) < REL_TOL


@pytest.mark.parametrize("p", PARAM_GRID[::4] + PARAM_GRID[-1:])
def test_admittance_matches_mpmath(p):
    s = 1j * OMEGA
    ref = np.array([mp_admittance(p, si) for si in s])
    assert _rel_err(pc.admittance_response(p, s), ref) < REL_TOL


def test_off_axis_complex_s(table1):
    # s anywhere in the plane away from the poles: both half-planes, near and far from the origin
    s = np.array([0.3 + 0.1j, -0.1 + 0.2j, -3.0 + 50j, 1e4 - 1e3j, -1e6 + 1e7j, 2.0, 1e8])
    ref = np.array([mp_displacement(table1, si) for si in s])
    assert _rel_err(pc.displacement_response(table1, s), ref) < REL_TOL


def test_shape_preserved(table1):
    s = 1j * np.logspace(-2, 2, 12).reshape(3, 4)
    y = pc.displacement_response(table1, s)
    assert y.shape == (3, 4) and np.iscomplexobj(y)
    assert pc.admittance_response(table1, s).shape == (3, 4)
    assert np.ndim(pc.displacement_response(table1, 1j)) == 0


def test_dc_limit_hand_formula(table1):
    p = table1
    dc = p.Cm * p.C * (1.0 + p.h / p.delta)  # docs/paper_corrections.md: Cm C (1 + h/delta)
    # s = 0 exactly goes through the Taylor branch of tanh(z)/z: one or two roundings
    assert pc.displacement_response(p, 0.0) == pytest.approx(dc, rel=1e-14)
    # tiny s: the first-order correction is s * (R C (1+h/delta) + (h^2/(3D)) ...), ~1e-12 here;
    # 1e-9 covers it and catches any loss of digits at small |s|
    for w in (1e-15, 1e-12, 1e-9):
        assert pc.displacement_response(p, 1j * w) == pytest.approx(dc, rel=1e-9)
    assert pc.model.exact.diffusion_ratio(p, 0.0) == pytest.approx(p.h / p.delta, rel=1e-15)
    assert pc.admittance_response(p, 0.0) == 0.0
    # I/V = s Q/V: at small s the admittance is s times the static charge per volt
    s = 1e-9j
    assert pc.admittance_response(p, s) == pytest.approx(s * dc / p.Cm, rel=1e-9)


def test_high_frequency_limits(table1):
    p = table1
    # |s| -> inf: g -> 0, I/V -> 1/R and y/V ~ Cm/(s R). Relative corrections are 1/(w R C) and
    # g ~ sqrt(D/w)/delta, both < 1e-3 at w = 1e12 rad/s for Table 1.
    w = 1e12
    assert pc.admittance_response(p, 1j * w) == pytest.approx(1 / p.R, rel=1e-3)
    assert pc.displacement_response(p, 1j * w) == pytest.approx(p.Cm / (1j * w * p.R), rel=1e-3)
    # no overflow or invalid value far out (warnings are errors in this suite)
    y = pc.displacement_response(p, 1j * np.logspace(9, 15, 7))
    assert np.all(np.isfinite(y))


def test_charge_response_is_y_over_cm(table1):
    s = 1j * np.logspace(-3, 3, 20)
    # same arithmetic up to one product: rel 1e-15
    np.testing.assert_allclose(pc.model.exact.charge_response(table1, s) * table1.Cm,
                               pc.displacement_response(table1, s), rtol=1e-15)


def test_tanhc_against_mpmath():
    # both branches (|z| < 1e-3 Taylor, else exp form) and the switch between them
    mags = np.r_[0.0, 1e-12, 1e-6, 9.99e-4, 1.001e-3, 0.1, 1.0, 10.0, 1e3, 1e8]
    z = np.concatenate([mags, mags * np.exp(0.25j * np.pi), mags * np.exp(0.49j * np.pi)])
    with mp.workdps(DPS):
        ref = np.array([1.0 if zi == 0 else complex(mp.tanh(mp.mpc(zi)) / mp.mpc(zi)) for zi in z])
    # 1e-14: float64 rounding of expm1/exp and a division, away from the poles of tanh
    assert _rel_err(tanhc(z), ref) < 1e-14


class TestFRD:
    def test_type_and_values(self, table1):
        w = np.logspace(-2, 3, 30)
        frd = pc.full_model_frd(table1, w)
        assert isinstance(frd, ct.FrequencyResponseData)
        assert frd.input_labels == ["V"] and frd.output_labels == ["y"]
        np.testing.assert_array_equal(frd.omega, w)
        ref = np.array([mp_displacement(table1, 1j * wi) for wi in w])
        assert _rel_err(frd.frdata[0, 0], ref) < REL_TOL

    def test_admittance_frd(self, table1):
        w = np.logspace(-2, 3, 10)
        frd = pc.model.exact.admittance_frd(table1, w)
        assert isinstance(frd, ct.FrequencyResponseData)
        assert frd.output_labels == ["I"]
        ref = np.array([mp_admittance(table1, 1j * wi) for wi in w])
        assert _rel_err(frd.frdata[0, 0], ref) < REL_TOL

    def test_scalar_omega(self, table1):
        frd = pc.full_model_frd(table1, 1.0)
        assert frd.omega.shape == (1,)


class TestValidation:
    @pytest.mark.parametrize("omega, match", [
        ([-1.0, 1.0], "omega must be finite and > 0"),
        ([0.0, 1.0], "omega must be finite and > 0"),
        ([1.0, 3.0, 2.0], "omega must be strictly increasing"),
        ([1.0, 1.0], "omega must be strictly increasing"),
        ([1.0, np.nan], "omega must be finite"),
        ([1.0, np.inf], "omega must be finite"),
        ([], "omega must be a non-empty 1-D array"),
        (np.ones((2, 2)), "omega must be a non-empty 1-D array"),
    ])
    def test_bad_omega(self, table1, omega, match):
        with pytest.raises(ValueError, match=match):
            pc.full_model_frd(table1, omega)
        with pytest.raises(ValueError, match=match):
            pc.model.exact.admittance_frd(table1, omega)

    def test_omega_not_numbers(self, table1):
        with pytest.raises(TypeError, match="omega"):
            pc.full_model_frd(table1, ["a", "b"])

    @pytest.mark.parametrize("func", [pc.displacement_response, pc.admittance_response,
                                      pc.model.exact.charge_response, pc.model.exact.diffusion_ratio,
                                      pc.full_model_frd, pc.model.exact.admittance_frd])
    def test_params_type(self, func):
        with pytest.raises(TypeError, match="p must be an ActuatorParams"):
            func({"D": 1.0}, [1.0])

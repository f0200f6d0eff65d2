"""Tests of polyctl.params: validation, variants and derived quantities against hand algebra."""

import dataclasses
import math

import numpy as np
import pytest

import polyctl as pc
from polyctl.model.params import FIELDS, UNITS

#: Table 1 of the paper, written out by hand (not read from the package).
TABLE1 = {"D": 2e-10, "h": 30e-6, "R": 15.0, "delta": 25e-9, "C": 5.33e-5}
GOOD = {**TABLE1, "Cm": 5e-3}


def test_paper_matches_table1(table1):
    for k, v in TABLE1.items():
        assert getattr(table1, k) == v
    # docstring of ActuatorParams.paper: "a DC displacement of about 0.35 mm per volt"
    assert 0.3e-3 < table1.dc_gain < 0.4e-3


def test_fields_and_units():
    assert FIELDS == ("D", "h", "R", "delta", "C", "Cm")
    assert UNITS == {"D": "m^2/s", "h": "m", "R": "ohm", "delta": "m", "C": "F", "Cm": "m/C"}
    p = pc.ActuatorParams(**GOOD)
    assert p.as_dict() == GOOD
    text = p.describe()
    for k in FIELDS:
        assert k in text and UNITS[k] in text


def test_derived_quantities_hand_algebra():
    p = pc.ActuatorParams(**GOOD)
    D, h, R, delta, C, Cm = (GOOD[k] for k in FIELDS)
    # exact DC gain Cm C (1 + h/delta) (docs/paper_corrections.md); rel 1e-15: a few roundings of a product
    assert p.dc_gain == pytest.approx(Cm * C * (1 + h / delta), rel=1e-15)
    assert p.diffusion_gain == pytest.approx(2 * D / (h * delta), rel=1e-15)
    for n in range(4):
        expected = math.pi**2 * (2 * n + 1) ** 2 * D / (4 * h**2)
        assert p.diffusion_pole(n) == pytest.approx(expected, rel=1e-15)
    # Table 1: p0 = pi^2 D / (4 h^2) = 0.548 rad/s, by hand: 9.8696 * 2e-10 / 3.6e-9
    assert p.diffusion_pole(0) == pytest.approx(0.548311, rel=1e-5)  # 6 digits written by hand


def test_frozen():
    p = pc.ActuatorParams(**GOOD)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.D = 1.0


def test_replace_and_scaled():
    p = pc.ActuatorParams(**GOOD)
    q = p.replace(D=1.6e-10)
    assert q.D == 1.6e-10 and q.h == p.h and p.D == GOOD["D"]
    r = p.scaled(D=0.8, R=2)
    assert r.D == pytest.approx(0.8 * GOOD["D"], rel=1e-15)  # one rounding
    assert r.R == pytest.approx(2 * GOOD["R"], rel=1e-15)
    assert r.C == p.C
    with pytest.raises(TypeError, match="unknown parameter"):
        p.replace(L=1.0)
    with pytest.raises(TypeError, match="unknown parameter"):
        p.scaled(L=1.0)
    with pytest.raises(ValueError, match="factor for D"):
        p.scaled(D=-1.0)
    with pytest.raises(ValueError, match="delta"):
        p.replace(delta=0.0)


def test_numpy_scalars_accepted():
    p = pc.ActuatorParams(**{k: np.float64(v) for k, v in GOOD.items()})
    assert all(type(getattr(p, k)) is float for k in FIELDS)


@pytest.mark.parametrize("field", FIELDS)
@pytest.mark.parametrize("bad", [0.0, -1.0, math.inf, -math.inf, math.nan])
def test_bad_value_names_field_and_unit(field, bad):
    with pytest.raises(ValueError) as info:
        pc.ActuatorParams(**{**GOOD, field: bad})
    msg = str(info.value)
    assert msg.startswith(field + " ")
    assert f"[{UNITS[field]}]" in msg


@pytest.mark.parametrize("field", FIELDS)
@pytest.mark.parametrize("bad", ["1e-3", None, True, [1.0], 1 + 2j])
def test_bad_type_names_field_and_unit(field, bad):
    with pytest.raises(TypeError) as info:
        pc.ActuatorParams(**{**GOOD, field: bad})
    msg = str(info.value)
    assert msg.startswith(field + " ")
    assert f"[{UNITS[field]}]" in msg


def test_missing_field():
    with pytest.raises(TypeError):
        pc.ActuatorParams(D=1.0, h=1.0, R=1.0, delta=1.0, C=1.0)


class TestGeometry:
    def test_validation(self):
        with pytest.raises(ValueError, match=r"width .*\[m\]"):
            pc.Geometry(width=0.0)
        with pytest.raises(ValueError, match=r"E_ppy .*\[Pa\]"):
            pc.Geometry(E_ppy=math.nan)
        with pytest.raises(TypeError, match=r"alpha .*\[m\^3/C\]"):
            pc.Geometry(alpha="big")

    def test_from_geometry_uses_displacement_gain(self):
        g = pc.Geometry()
        p = pc.ActuatorParams.from_geometry(**TABLE1)
        assert p.Cm == g.displacement_gain(TABLE1["h"])
        q = pc.ActuatorParams.from_geometry(**TABLE1, length=20e-3)
        assert q.Cm == pc.Geometry(length=20e-3).displacement_gain(TABLE1["h"])

    def test_displacement_gain_scaling(self):
        # hand algebra on eqs. (10)-(13): Cm = (L^2/4) kappa/rho / (W L h) is proportional to
        # alpha L / W and independent of the moduli' common scale. rel 1e-14: a few roundings.
        g = pc.Geometry()
        h = TABLE1["h"]
        base = g.displacement_gain(h)
        assert pc.Geometry(length=2 * g.length).displacement_gain(h) == pytest.approx(
            2 * base, rel=1e-14)
        assert pc.Geometry(width=2 * g.width).displacement_gain(h) == pytest.approx(
            base / 2, rel=1e-14)
        assert pc.Geometry(alpha=3 * g.alpha).displacement_gain(h) == pytest.approx(
            3 * base, rel=1e-14)
        scaled = pc.Geometry(E_ppy=10 * g.E_ppy, E_pvdf=10 * g.E_pvdf).displacement_gain(h)
        assert scaled == pytest.approx(base, rel=1e-14)

    def test_displacement_gain_hand_value(self):
        # eq. (12) written out by hand for the defaults: ratio = 30/110,
        # shape = ((1+r)^2 - 1) / ((1+r)^3 + 440/80 - 1), kappa/rho = 1.5 alpha / h_pvdf * shape,
        # Cm = 0.5 * L^2/2 * kappa/rho / (W L h)
        r = 30.0 / 110.0
        shape = ((1 + r) ** 2 - 1) / ((1 + r) ** 3 + 5.5 - 1)
        cm = 0.5 * (1e-2) ** 2 / 2 * 1.5 * 1e-10 / 110e-6 * shape / (2e-3 * 1e-2 * 30e-6)
        # rel 1e-13: the same formula, evaluated in a different order
        assert pc.Geometry().displacement_gain(30e-6) == pytest.approx(cm, rel=1e-13)

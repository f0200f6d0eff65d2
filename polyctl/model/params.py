"""Physical parameters of a trilayer polypyrrole actuator.

All quantities are SI. The electrochemical parameters (D, h, R, delta, C) are those of Table 1 of the
paper (after Madden's diffusive-elastic model); the displacement gain ``Cm`` [m/C] lumps the
electromechanical coupling (eqs. 10-12) and the tip geometry (eq. 13) and maps transferred charge to
tip displacement.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .._validate import real_scalar

__all__ = ["ActuatorParams", "Geometry", "FIELDS", "UNITS", "check_params"]

#: Field names of :class:`ActuatorParams`, in order.
FIELDS = ("D", "h", "R", "delta", "C", "Cm")

#: SI unit of each field.
UNITS = {
    "D": "m^2/s",
    "h": "m",
    "R": "ohm",
    "delta": "m",
    "C": "F",
    "Cm": "m/C",
}

_DESCRIPTIONS = {
    "D": "ion diffusion coefficient",
    "h": "polypyrrole layer thickness",
    "R": "electrolyte and contact resistance",
    "delta": "double-layer thickness",
    "C": "double-layer capacitance",
    "Cm": "displacement gain (tip displacement per transferred charge)",
}


def _check_positive(name: str, value, unit: str) -> float:
    """A finite real number > 0 [unit] (the rule of :func:`polyctl._validate.real_scalar`: NumPy
    scalars and 0-d arrays accepted; bools, complex values and strings a TypeError; integers
    beyond the float range a ValueError)."""
    v = real_scalar(value, name, unit)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be finite and > 0 [{unit}], got {value!r}")
    return v


@dataclass(frozen=True)
class Geometry:
    """Geometry and materials of a trilayer bender, for computing ``Cm`` from eqs. (10)-(13).

    Parameters
    ----------
    length : float
        Free length L of the bender [m].
    width : float
        Width W [m].
    h_pvdf : float
        Thickness of the PVDF membrane [m] (half of it per side in eq. 12, as printed).
    E_pvdf : float
        Young's modulus of the wet PVDF membrane [Pa].
    E_ppy : float
        Young's modulus of polypyrrole [Pa].
    alpha : float
        Strain-to-charge ratio [m^3/C] (eq. 10: strain = alpha * charge density).

    Notes
    -----
    Defaults are typical published values, not a particular sample:

    - ``h_pvdf = 110e-6`` m: the commercial PVDF membrane of the Alici group's trilayers
      (Gaihre et al., Sens. Actuators A 165:321, 2011, doi:10.1016/j.sna.2010.10.006).
    - ``E_ppy = 80e6`` Pa and ``E_pvdf = 440e6`` Pa: wet polypyrrole and PVDF membrane moduli as used
      in Alici et al., Sens. Actuators A 126:396, 2006 (doi:10.1016/j.sna.2005.10.020).
    - ``alpha = 1e-10`` m^3/C: Madden's strain-to-charge ratio for PPy(PF6) (PhD thesis, MIT, 2000).
    - ``length = 10e-3`` m and ``width = 2e-3`` m: an assumed strip; Table 1 does not give them.
    """

    length: float = 10e-3
    width: float = 2e-3
    h_pvdf: float = 110e-6
    E_pvdf: float = 440e6
    E_ppy: float = 80e6
    alpha: float = 1e-10

    def __post_init__(self):
        units = {"length": "m", "width": "m", "h_pvdf": "m", "E_pvdf": "Pa", "E_ppy": "Pa",
                 "alpha": "m^3/C"}
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _check_positive(f.name, getattr(self, f.name),
                                                             units[f.name]))

    def displacement_gain(self, h: float) -> float:
        """Tip displacement per transferred charge ``Cm`` [m/C] for a PPy layer of thickness ``h`` [m].

        Chains eq. (10) strain = alpha rho, eq. (11) rho = Q / (W L h), eq. (12) the curvature of a
        trilayer, and eq. (13) in its small-deflection form y = kappa L^2 / 2. The factor 1/2 accounts
        for the voltage being applied across two double layers in series (eq. 9).
        """
        h = _check_positive("h", h, "m")
        ratio = h / self.h_pvdf
        shape = ((1 + ratio) ** 2 - 1) / ((1 + ratio) ** 3 + self.E_pvdf / self.E_ppy - 1)
        kappa_per_rho = 1.5 * self.alpha / self.h_pvdf * shape  # eq. (12) [1/m per C/m^3]
        rho_per_q = 1.0 / (self.width * self.length * h)        # eq. (11) [1/m^3]
        y_per_kappa = self.length**2 / 2.0                       # eq. (13), y << L
        return 0.5 * y_per_kappa * kappa_per_rho * rho_per_q


@dataclass(frozen=True)
class ActuatorParams:
    """Parameters of the diffusive-elastic actuator model, SI units.

    Parameters
    ----------
    D : float
        Ion diffusion coefficient in the polymer [m^2/s].
    h : float
        Thickness of the polypyrrole layer [m].
    R : float
        Electrolyte and contact resistance [ohm].
    delta : float
        Equivalent thickness of the double layer [m].
    C : float
        Double-layer capacitance [F].
    Cm : float
        Displacement gain [m/C]: tip displacement per transferred charge.

    Every field must be finite and > 0; otherwise ``ValueError`` names the field, its unit and the
    value. Instances are immutable; use :meth:`replace` or :meth:`scaled` for variants.
    """

    D: float
    h: float
    R: float
    delta: float
    C: float
    Cm: float

    def __post_init__(self):
        for name in FIELDS:
            object.__setattr__(self, name, _check_positive(name, getattr(self, name), UNITS[name]))

    # -- constructors -------------------------------------------------------------------------
    @classmethod
    def paper(cls) -> ActuatorParams:
        """Table 1 of the paper and a displacement gain from :class:`Geometry` defaults.

        D = 2e-10 m^2/s, h = 30 um, R = 15 ohm, delta = 25 nm, C = 5.33e-5 F. ``Cm`` is computed with
        eqs. (10)-(13) from the default :class:`Geometry` (see its notes for each value's source);
        it gives a DC displacement of about 0.35 mm per volt.
        """
        return cls.from_geometry(D=2e-10, h=30e-6, R=15.0, delta=25e-9, C=5.33e-5)

    @classmethod
    def from_geometry(cls, D: float, h: float, R: float, delta: float, C: float,
                      geometry: Geometry | None = None, **geometry_kw) -> ActuatorParams:
        """Build parameters with ``Cm`` computed from geometry and materials (eqs. 10-13).

        ``geometry`` is a :class:`Geometry`; keyword arguments (``length``, ``width``, ``h_pvdf``,
        ``E_pvdf``, ``E_ppy``, ``alpha``) override its fields.
        """
        geom = geometry if geometry is not None else Geometry()
        if geometry_kw:
            geom = dataclasses.replace(geom, **geometry_kw)
        return cls(D=D, h=h, R=R, delta=delta, C=C, Cm=geom.displacement_gain(h))

    # -- variants -----------------------------------------------------------------------------
    def replace(self, **changes) -> ActuatorParams:
        """A new validated instance with some fields changed, e.g. ``p.replace(D=1.6e-10)``."""
        unknown = set(changes) - set(FIELDS)
        if unknown:
            raise TypeError(f"unknown parameter(s) {sorted(unknown)}; valid: {list(FIELDS)}")
        return dataclasses.replace(self, **changes)

    def scaled(self, **factors) -> ActuatorParams:
        """A new instance with fields multiplied by factors, e.g. ``p.scaled(D=0.8)``."""
        unknown = set(factors) - set(FIELDS)
        if unknown:
            raise TypeError(f"unknown parameter(s) {sorted(unknown)}; valid: {list(FIELDS)}")
        checked = {k: _check_positive(f"factor for {k}", v, "1") for k, v in factors.items()}
        return self.replace(**{k: getattr(self, k) * v for k, v in checked.items()})

    def as_dict(self) -> dict[str, float]:
        """Fields as a plain dict ``{name: value}``."""
        return {k: getattr(self, k) for k in FIELDS}

    # -- derived quantities -------------------------------------------------------------------
    @property
    def dc_gain(self) -> float:
        """Static displacement per volt of the exact model, ``Cm C (1 + h/delta)`` [m/V]."""
        return self.Cm * self.C * (1.0 + self.h / self.delta)

    @property
    def diffusion_gain(self) -> float:
        """Series gain ``2 D / (h delta)`` [1/s] of g(s) (docs/paper_corrections.md, eq. 15 corrected)."""
        return 2.0 * self.D / (self.h * self.delta)

    def diffusion_pole(self, n: int) -> float:
        """Pole ``p_n = pi^2 (2n+1)^2 D / (4 h^2)`` [rad/s] of the n-th diffusion mode (n >= 0)."""
        return math.pi**2 * (2 * n + 1) ** 2 * self.D / (4.0 * self.h**2)

    def describe(self) -> str:
        """A table of the parameters with units."""
        lines = [f"{'param':<6} {'value':>12}  unit     meaning"]
        for k in FIELDS:
            lines.append(f"{k:<6} {getattr(self, k):>12.5g}  {UNITS[k]:<8} {_DESCRIPTIONS[k]}")
        return "\n".join(lines)


def check_params(p, name: str = "params") -> ActuatorParams:
    """``p`` if it is an :class:`ActuatorParams`, else TypeError naming the argument."""
    if not isinstance(p, ActuatorParams):
        raise TypeError(f"{name} must be an ActuatorParams, got {type(p).__name__}")
    return p

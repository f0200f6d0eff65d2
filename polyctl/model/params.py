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
    length : float, optional
        Free length L of the bender [m].
    width : float, optional
        Width W [m].
    h_pvdf : float, optional
        Thickness of the PVDF membrane [m] (half of it per side in eq. 12, as printed).
    E_pvdf : float, optional
        Young's modulus of the wet PVDF membrane [Pa].
    E_ppy : float, optional
        Young's modulus of polypyrrole [Pa].
    alpha : float, optional
        Strain-to-charge ratio [m^3/C] (eq. 10: strain = alpha * charge density).

    Raises
    ------
    ValueError
        For a field that is not finite and > 0.

    Notes
    -----
    Defaults are typical published values, not a particular sample:

    - ``h_pvdf = 110e-6`` m: the commercial PVDF membrane of the Alici group's trilayers
      (Gaihre et al., Sens. Actuators A 165:321, 2011, doi:10.1016/j.sna.2010.10.006).
    - ``E_ppy = 80e6`` Pa and ``E_pvdf = 440e6`` Pa: wet polypyrrole and PVDF membrane moduli as used
      in Alici et al., Sens. Actuators A 126:396, 2006 (doi:10.1016/j.sna.2005.10.020).
    - ``alpha = 1e-10`` m^3/C: Madden's strain-to-charge ratio for PPy(PF6) (PhD thesis, MIT, 2000).
    - ``length = 10e-3`` m and ``width = 2e-3`` m: an assumed strip; Table 1 does not give them.

    Examples
    --------
    >>> g = Geometry()
    >>> round(g.displacement_gain(30e-6), 7)            # Cm of Table 1's h [m/C]
    0.0053673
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
        """Tip displacement per transferred charge ``Cm`` [m/C] for a PPy layer of thickness ``h``.

        Chains eq. (10) strain = alpha rho, eq. (11) rho = Q / (W L h), eq. (12) the curvature of a
        trilayer, and eq. (13) in its small-deflection form y = kappa L^2 / 2. The factor 1/2 accounts
        for the voltage being applied across two double layers in series (eq. 9).

        Parameters
        ----------
        h : float
            Thickness of each polypyrrole layer [m].

        Returns
        -------
        float
            ``Cm`` [m/C].

        Raises
        ------
        ValueError
            For an ``h`` that is not finite and > 0.

        Examples
        --------
        >>> round(Geometry(length=20e-3).displacement_gain(30e-6) / Geometry().displacement_gain(30e-6), 9)
        2.0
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

    Every field must be finite and > 0; otherwise ``ValueError`` names the field, its unit and the
    value. Instances are immutable; use :meth:`replace` or :meth:`scaled` for variants.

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

    Attributes
    ----------
    dc_gain : float
        Static displacement per volt of the exact model, ``Cm C (1 + h/delta)`` [m/V].
    diffusion_gain : float
        Series gain ``2 D / (h delta)`` [1/s] of ``g(s)``.

    Raises
    ------
    TypeError
        For a field that is not a real number.
    ValueError
        For a field that is not finite and > 0.

    Examples
    --------
    >>> p = ActuatorParams.paper()
    >>> p.D, p.h, p.R
    (2e-10, 3e-05, 15.0)
    >>> round(p.dc_gain * 1e3, 4)                        # [mm/V]
    0.3436
    >>> ActuatorParams(D=-1.0, h=3e-5, R=15.0, delta=25e-9, C=5.33e-5, Cm=5e-3)
    Traceback (most recent call last):
    ...
    ValueError: D must be finite and > 0 [m^2/s], got -1.0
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
        it gives a DC displacement of about 0.34 mm per volt.

        Returns
        -------
        ActuatorParams
            The parameter set.

        Examples
        --------
        >>> round(ActuatorParams.paper().C, 8)
        5.33e-05
        """
        return cls.from_geometry(D=2e-10, h=30e-6, R=15.0, delta=25e-9, C=5.33e-5)

    @classmethod
    def from_geometry(cls, D: float, h: float, R: float, delta: float, C: float,
                      geometry: Geometry | None = None, **geometry_kw) -> ActuatorParams:
        """Build parameters with ``Cm`` computed from geometry and materials (eqs. 10-13).

        Parameters
        ----------
        D : float
            Ion diffusion coefficient [m^2/s].
        h : float
            Polypyrrole layer thickness [m].
        R : float
            Resistance [ohm].
        delta : float
            Double-layer thickness [m].
        C : float
            Double-layer capacitance [F].
        geometry : Geometry or None, optional
            Geometry and materials; None for the defaults.
        **geometry_kw
            Fields of :class:`Geometry` (``length`` [m], ``width`` [m], ``h_pvdf`` [m], ``E_pvdf`` [Pa],
            ``E_ppy`` [Pa], ``alpha`` [m^3/C]) overriding those of ``geometry``.

        Returns
        -------
        ActuatorParams
            The parameters, ``Cm`` from :meth:`Geometry.displacement_gain`.

        Raises
        ------
        ValueError
            For a value that is not finite and > 0.
        TypeError
            For an unknown geometry field.

        Examples
        --------
        >>> p = ActuatorParams.from_geometry(2e-10, 30e-6, 15.0, 25e-9, 5.33e-5, length=20e-3)
        >>> round(p.Cm / ActuatorParams.paper().Cm, 9)
        2.0
        """
        geom = geometry if geometry is not None else Geometry()
        if geometry_kw:
            geom = dataclasses.replace(geom, **geometry_kw)
        return cls(D=D, h=h, R=R, delta=delta, C=C, Cm=geom.displacement_gain(h))

    # -- variants -----------------------------------------------------------------------------
    def replace(self, **changes) -> ActuatorParams:
        """A new validated instance with some fields changed.

        Parameters
        ----------
        **changes
            New values of fields, in their units (``D`` [m^2/s], ...).

        Returns
        -------
        ActuatorParams
            The new instance.

        Raises
        ------
        TypeError
            For an unknown field.
        ValueError
            For a value that is not finite and > 0.

        Examples
        --------
        >>> ActuatorParams.paper().replace(D=1.6e-10).D
        1.6e-10
        """
        unknown = set(changes) - set(FIELDS)
        if unknown:
            raise TypeError(f"unknown parameter(s) {sorted(unknown)}; valid: {list(FIELDS)}")
        return dataclasses.replace(self, **changes)

    def scaled(self, **factors) -> ActuatorParams:
        """A new instance with fields multiplied by factors.

        Parameters
        ----------
        **factors
            A factor [1] per field to scale, e.g. ``D=0.8``.

        Returns
        -------
        ActuatorParams
            The new instance.

        Raises
        ------
        TypeError
            For an unknown field.
        ValueError
            For a factor that makes a field not finite and > 0.

        Examples
        --------
        >>> round(ActuatorParams.paper().scaled(D=0.8).D, 20)
        1.6e-10
        """
        unknown = set(factors) - set(FIELDS)
        if unknown:
            raise TypeError(f"unknown parameter(s) {sorted(unknown)}; valid: {list(FIELDS)}")
        checked = {k: _check_positive(f"factor for {k}", v, "1") for k, v in factors.items()}
        return self.replace(**{k: getattr(self, k) * v for k, v in checked.items()})

    def as_dict(self) -> dict[str, float]:
        """Fields as a plain dict ``{name: value}`` (SI units).

        Returns
        -------
        dict of str to float
            The six fields in the order of :data:`FIELDS`.

        Examples
        --------
        >>> list(ActuatorParams.paper().as_dict())
        ['D', 'h', 'R', 'delta', 'C', 'Cm']
        """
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
        """Pole ``p_n = pi^2 (2n+1)^2 D / (4 h^2)`` [rad/s] of the n-th diffusion mode.

        Parameters
        ----------
        n : int
            Mode index [1], ``n >= 0``.

        Returns
        -------
        float
            ``p_n`` [rad/s].

        Raises
        ------
        ValueError
            For ``n < 0``.

        Examples
        --------
        >>> round(ActuatorParams.paper().diffusion_pole(0), 6)
        0.548311
        """
        return math.pi**2 * (2 * n + 1) ** 2 * self.D / (4.0 * self.h**2)

    def describe(self) -> str:
        """A table of the parameters with units.

        Returns
        -------
        str
            One line per field: name, value, unit and meaning.

        Examples
        --------
        >>> print(ActuatorParams.paper().describe().splitlines()[1])
        D             2e-10  m^2/s    ion diffusion coefficient
        """
        lines = [f"{'param':<6} {'value':>12}  unit     meaning"]
        for k in FIELDS:
            lines.append(f"{k:<6} {getattr(self, k):>12.5g}  {UNITS[k]:<8} {_DESCRIPTIONS[k]}")
        return "\n".join(lines)


def check_params(p: object, name: str = "params") -> ActuatorParams:
    """``p`` if it is an :class:`ActuatorParams`, else TypeError naming the argument.

    Parameters
    ----------
    p : object
        The argument.
    name : str, optional
        Its name in messages.

    Returns
    -------
    ActuatorParams
        ``p``.

    Raises
    ------
    TypeError
        If ``p`` is not an :class:`ActuatorParams`.

    Examples
    --------
    >>> check_params(ActuatorParams.paper()).R
    15.0
    >>> check_params(1.0, "nominal")
    Traceback (most recent call last):
    ...
    TypeError: nominal must be an ActuatorParams, got float
    """
    if not isinstance(p, ActuatorParams):
        raise TypeError(f"{name} must be an ActuatorParams, got {type(p).__name__}")
    return p

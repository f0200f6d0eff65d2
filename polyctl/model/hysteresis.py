"""Hysteresis between the actuator's linear displacement and its displacement: a Duhem element.

Wang, Alici and Tan (Smart Mater. Struct. 23, 2014) join a Duhem hysteresis model to the linear
dynamics of a polypyrrole trilayer and invert it as feedforward. :class:`Hysteresis` is the
semilinear Duhem model (the Bouc-Wen model with exponent 1 and no ``gamma`` term) between the
hysteresis-free displacement ``u`` (the diffusive-elastic model's output, ``Cm`` times the
charge) and the displacement ``y``::

    y = u - w,      dw/dt = beta du/dt - alpha |du/dt| w,    w(0) = 0

so that ``w`` moves towards ``+width`` while ``u`` rises and towards ``-width`` while it falls
(``width = beta/alpha`` [m], the half-width of the loop), over a stroke of about ``1/alpha``
[m]. It is rate-independent: ``y`` depends on the path of ``u``, not on its timing, so along a
monotone piece from ``u`` to ``u + du``, ``w`` moves exactly to
``s width + (w - s width) exp(-alpha |du|)``, ``s = sign(du)``. ``beta < 1/2`` keeps ``y``
strictly increasing along every monotone piece, so the element is invertible
(:meth:`Hysteresis.invert_step`): the feedforward of
:class:`polyctl.regulator.compensation.HysteresisCompensator`.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np

from .._validate import check_float, check_str

__all__ = ["Hysteresis", "HYSTERESIS_SOURCE"]

#: The source of the model.
HYSTERESIS_SOURCE = ("Y. Wang, G. Alici, X. Tan, 'Modeling and inverse feedforward control for "
                     "conducting polymer actuators with hysteresis', Smart Materials and "
                     "Structures 23 (2014): a Duhem model joined to the linear dynamics and "
                     "inverted as feedforward.")


class Hysteresis:
    """The Duhem element ``y = u - w``, ``dw = beta du - alpha |du| w`` (module docstring).

    Parameters
    ----------
    width : float
        Half-width of the saturated loop, ``beta/alpha`` [m], > 0.
    stroke : float
        Stroke over which the offset builds up, ``1/alpha`` [m], > 0; ``width/stroke`` (that is
        ``beta``) must be below 1/2 (else ``y`` would not rise with ``u`` after a reversal and
        the element could not be inverted).
    label : str, optional
        Shown in the repr.

    Attributes
    ----------
    alpha : float
        ``1/stroke`` [1/m].
    beta : float
        ``width/stroke`` [1].

    Raises
    ------
    TypeError, ValueError
        A bad argument, named with its unit.

    Examples
    --------
    >>> H = pc.model.Hysteresis(width=1e-5, stroke=5e-5)
    >>> u = 1e-4 * np.sin(np.linspace(0.0, 4 * np.pi, 401))
    >>> y = H.apply(u)
    >>> bool(np.max(np.abs(H.invert(y) - u)) < 1e-15)
    True
    """

    def __init__(self, width: float, stroke: float, label: str = ""):
        self.width = check_float(width, "width", "m", positive=True)
        self.stroke = check_float(stroke, "stroke", "m", positive=True)
        self.label = check_str(label, "label")
        if not self.width / self.stroke < 0.5:
            raise ValueError(f"width/stroke must be below 1/2 (beta of the Duhem model) for the "
                             f"element to be invertible, got width={width!r} m, "
                             f"stroke={stroke!r} m ({self.width / self.stroke:.3g})")
        self.alpha = 1.0 / self.stroke
        self.beta = self.width / self.stroke

    @classmethod
    def illustrative(cls, amplitude: float) -> Hysteresis:
        """ILLUSTRATIVE, NOT MEASURED: a loop of half-width 5% of ``amplitude`` built up over a
        quarter of it (``beta = 0.2``).

        Alici and Huynh (IEEE/ASME Trans. Mechatronics 12, 2007) find hysteresis small for PPy
        trilayers; Wang, Alici and Tan (:data:`HYSTERESIS_SOURCE`) fit a Duhem model. The numbers
        here are not theirs.

        Parameters
        ----------
        amplitude : float
            Displacement amplitude [m] of the strokes considered, > 0.

        Returns
        -------
        Hysteresis
            Labelled ``"illustrative, not measured"``.

        Raises
        ------
        TypeError, ValueError
            A bad amplitude.

        Examples
        --------
        >>> pc.model.Hysteresis.illustrative(1e-4)
        Hysteresis(width=5e-06 m, stroke=2.5e-05 m; illustrative, not measured)
        """
        a = check_float(amplitude, "amplitude", "m", positive=True)
        return cls(0.05 * a, 0.25 * a, label="illustrative, not measured")

    # -- the element along a sampled path -------------------------------------------------------
    def step(self, w: float, du: float) -> float:
        """The offset after a monotone move ``du`` [m] of the input from offset ``w`` [m].

        Parameters
        ----------
        w : float
            Offset [m] before.
        du : float
            Move of ``u`` [m].

        Returns
        -------
        float
            The offset [m] after (exact for a monotone move).

        Examples
        --------
        >>> H = pc.model.Hysteresis(width=1e-5, stroke=5e-5)
        >>> round(H.step(0.0, 1.0) / H.width, 12)       # a long rise saturates it
        1.0
        """
        if du == 0.0:
            return w
        s = self.width if du > 0 else -self.width
        return s + (w - s) * math.exp(-abs(du) * self.alpha)

    def invert_step(self, w: float, dy: float) -> tuple[float, float]:
        """``(du, w_after)``: the monotone input move [m] that moves the output by ``dy`` [m].

        Solves ``dy = du - (step(w, du) - w)`` by Newton's method (monotone and concave on each
        side of 0: converged to rounding in a few iterations).

        Parameters
        ----------
        w : float
            Offset [m] before.
        dy : float
            Move of the output [m].

        Returns
        -------
        tuple of float
            The input move [m] and the offset after [m].

        Examples
        --------
        >>> H = pc.model.Hysteresis(width=1e-5, stroke=5e-5)
        >>> du, w = H.invert_step(0.0, 3e-5)
        >>> round((du - (w - 0.0)) / 3e-5, 12)
        1.0
        """
        if dy == 0.0:
            return 0.0, w
        s = self.width if dy > 0 else -self.width
        sign = 1.0 if dy > 0 else -1.0
        a = self.alpha
        du = dy / (1.0 - self.beta + sign * a * w)  # the slope at the start
        for _ in range(50):
            e = math.exp(-abs(du) * a)
            f = du - (s - w) * (1.0 - e) - dy
            fp = 1.0 - (s - w) * a * e * sign
            step = f / fp
            du -= step
            if abs(step) <= 1e-15 * abs(du):
                break
        return du, self.step(w, du)

    def apply(self, u) -> np.ndarray:
        """``y`` of the input samples ``u`` [m], from ``w = 0``, straight (monotone) between
        samples.

        Parameters
        ----------
        u : array_like
            Input [m], 1-D.

        Returns
        -------
        numpy.ndarray
            Output [m].

        Examples
        --------
        >>> H = pc.model.Hysteresis(width=1e-5, stroke=5e-5)
        >>> H.apply([0.0, 1e-3, 0.0]) / H.width         # below u on the way up, above on the way down
        array([ 0., 99.,  1.])
        """
        u = np.asarray(u, float).ravel()
        y = np.empty_like(u)
        w, last = 0.0, 0.0
        for i, ui in enumerate(u):
            w = self.step(w, ui - last)
            last = ui
            y[i] = ui - w
        return y

    def invert(self, y) -> np.ndarray:
        """The input ``u`` [m] whose output is ``y`` [m] (from ``w = 0``): the exact inverse of
        :meth:`apply`.

        Parameters
        ----------
        y : array_like
            Output [m], 1-D.

        Returns
        -------
        numpy.ndarray
            Input [m].

        Examples
        --------
        >>> H = pc.model.Hysteresis(width=1e-5, stroke=5e-5)
        >>> H.invert(H.apply([0.0, 2e-5, -1e-5])).round(12)
        array([ 0.e+00,  2.e-05, -1.e-05])
        """
        y = np.asarray(y, float).ravel()
        u = np.empty_like(y)
        w, last, ui = 0.0, 0.0, 0.0
        for i, yi in enumerate(y):
            du, w = self.invert_step(w, yi - last)
            last = yi
            ui += du
            u[i] = ui
        return u

    # -- the element in continuous time ---------------------------------------------------------
    def io_system(self, name: str = "hysteresis") -> ct.NonlinearIOSystem:
        """The element as a :class:`control.NonlinearIOSystem`: inputs ``u`` [m] and its rate
        ``du`` [m/s], output ``y`` [m], state ``w`` [m] (zero at rest).

        Parameters
        ----------
        name : str, optional
            System name.

        Returns
        -------
        control.NonlinearIOSystem
            The block.

        Examples
        --------
        >>> pc.model.Hysteresis(1e-5, 5e-5).io_system().input_labels
        ['u', 'du']
        """
        check_str(name, "name")
        a, b = self.alpha, self.beta

        def upd(t, x, u, params):
            return np.array([b * u[1] - a * abs(u[1]) * x[0]])

        def out(t, x, u, params):
            return np.array([u[0] - x[0]])

        return ct.nlsys(upd, out, inputs=["u", "du"], outputs=["y"], states=["w"], name=name)

    def __repr__(self):
        tail = f"; {self.label}" if self.label else ""
        return f"Hysteresis(width={self.width:.3g} m, stroke={self.stroke:.3g} m{tail})"

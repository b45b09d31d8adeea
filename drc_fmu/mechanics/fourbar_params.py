"""Parameters of the flexible four-bar (DESIGN.md section 2, paper Table 1)."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields

MAX_ELEMENTS_PER_LINK = 40


# The allowed range of every scalar field, stated once: `FourBarParams.validate` checks them
# and the plant FMU declares them (modelDescription min/max and its log messages).
POSITIVE = ("frame", "crank", "coupler", "follower", "EI", "area", "density")      # (0, inf)
NON_NEGATIVE = ("mass_B", "mass_C", "inertia_A", "inertia_D", "payload_mass",      # [0, inf)
                "eta", "lam", "gravity")
FRACTIONS = ("gauge_crank", "gauge_follower", "gauge_coupler")                     # [0, 1]


@dataclass(frozen=True)
class FourBarParams:
    """Every physical value of the mechanism, SI units.

    Attributes
    ----------
    frame, crank, coupler, follower : float
        Link lengths A-D, A-B, B-C, D-C [m].
    EI : float
        Flexural stiffness [N m^2] (all links).
    area : float
        Cross-section area [m^2]; the section is square, so I = area^2 / 12,
        E = EI / I and the half-thickness is sqrt(area) / 2.
    density : float
        Material density [kg/m^3].
    mass_B, mass_C : float
        Lumped joint masses [kg] on the translations of B and C.
    inertia_A, inertia_D : float
        Lumped rotary inertias [kg m^2] on the crank root (motor side) and the
        follower root rotation.
    payload_mass : float
        Extra point mass at C [kg].
    eta, lam : float
        Rayleigh damping C = eta M + lam K [1/s], [s].
    gravity : float
        Gravitational acceleration along -y [m/s^2].
    elements : tuple of int
        Frame elements per link (crank, coupler, follower).
    gauge_crank, gauge_follower, gauge_coupler : float
        Gauge positions as fractions of the link length, measured from A, D
        and B respectively [1].
    """

    frame: float = 0.365
    crank: float = 0.390
    coupler: float = 0.535
    follower: float = 0.640
    EI: float = 20.16
    area: float = 36e-6
    density: float = 7800.0
    mass_B: float = 0.14
    mass_C: float = 0.14
    inertia_A: float = 2e-4
    inertia_D: float = 1.5e-5
    payload_mass: float = 0.0
    eta: float = 1.0
    lam: float = 4.5e-5
    gravity: float = 9.81
    # (1, 2, 7): an odd follower count keeps its mid-span gauge inside an element; on the paper's move
    # both gauges are within 1.1 % of a converged (6, 8, 21) mesh (dynamic and static strain), for
    # ~12 % more wall time than (1, 2, 2) (docs/comparison.md, 'Gauge accuracy'; H11).
    elements: tuple = (1, 2, 7)
    gauge_crank: float = 0.1
    gauge_follower: float = 0.5
    gauge_coupler: float = 0.5

    # ---- derived section properties -------------------------------------
    @property
    def second_moment(self) -> float:
        """Area moment of inertia I = area^2 / 12 of the square section [m^4]."""
        return self.area**2 / 12.0

    @property
    def youngs_modulus(self) -> float:
        """E = EI / I [Pa]."""
        return self.EI / self.second_moment

    @property
    def EA(self) -> float:
        """Axial stiffness E * area [N]."""
        return self.youngs_modulus * self.area

    @property
    def rho_a(self) -> float:
        """Mass per unit length [kg/m]."""
        return self.density * self.area

    @property
    def half_thickness(self) -> float:
        """Distance from the neutral axis to the gauge face [m]."""
        return 0.5 * math.sqrt(self.area)

    def validate(self) -> "FourBarParams":
        """Check every value; raise ValueError naming the field and its range.

        Returns
        -------
        FourBarParams
            ``self``, for chaining.
        """
        positive, non_negative, fractions = POSITIVE, NON_NEGATIVE, FRACTIONS
        for f in fields(self):
            if f.name == "elements":
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ValueError(f"{f.name} must be a finite real number, got {value!r}")
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in non_negative:
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        for name in fractions:
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1] (fraction of the link length), "
                                 f"got {getattr(self, name)!r}")
        el = self.elements
        if (not isinstance(el, tuple) or len(el) != 3
                or any(isinstance(n, bool) or not isinstance(n, numbers.Integral) for n in el)
                or any(not 1 <= n <= MAX_ELEMENTS_PER_LINK for n in el)):
            raise ValueError(
                f"elements must be a tuple of 3 integers (crank, coupler, follower) in "
                f"[1, {MAX_ELEMENTS_PER_LINK}], got {el!r}")
        return self

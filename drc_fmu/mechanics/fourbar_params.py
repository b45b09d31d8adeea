"""Parameters of the flexible four-bar (docs/design.md §2, paper Table 1).

Every field is declared once with `drc_fmu.params.spec` (unit, default,
allowed range, description); `FourBarParams.validate`, the plant FMU's
variable table, its documentation page and the SSP parameter sets are
generated from these declarations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..params import check, spec

PAPER_Q_E = 0.35
"""The paper's linearization (design) angle of the crank [rad]: the DRC gains, the linear plant
and the servo's default gains are all designed at this posture."""

PAPER_ELEMENTS = (1, 2, 2)
"""The paper's mesh (crank, coupler, follower): e = 15 elastic DOFs, the DRC's design model and the
mesh of the paper reproduction v0.1. The plant's default mesh (`FourBarParams.elements`) is finer."""

MAX_ELEMENTS_PER_LINK = 40
"""Upper bound of the mesh per link: beyond it the 1 ms step resolves nothing new and the model
gets slow (every element adds 3 DOFs to a dense Newton matrix)."""


def _length(default, description):
    return spec(default, unit="m", low=0.0, low_open=True, description=description)


def _non_negative(default, unit, description):
    return spec(default, unit=unit, low=0.0, description=description)


def _fraction(default, description):
    return spec(default, unit="1", low=0.0, high=1.0, description=description)


@dataclass(frozen=True)
class FourBarParams:
    """Every physical value of the mechanism, SI units (paper Table 1).

    The field declarations carry units, ranges and descriptions; notes that
    do not fit there:

    - the cross-section is square, so I = area^2 / 12, E = EI / I and the
      gauge face sits at half the thickness, sqrt(area) / 2;
    - mass_B, mass_C act on the translations of B and C; inertia_A on the
      crank root (motor side), inertia_D on the follower root rotation;
    - Rayleigh damping C = eta M + lam K;
    - gauge positions are fractions of the link length measured from A
      (crank), D (follower) and B (coupler).
    """

    frame: float = _length(0.365, "frame length A-D")
    crank: float = _length(0.390, "crank length A-B")
    coupler: float = _length(0.535, "coupler length B-C")
    follower: float = _length(0.640, "follower length D-C")
    EI: float = spec(20.16, unit="N.m2", low=0.0, low_open=True, description="flexural stiffness of every link")
    area: float = spec(36e-6, unit="m2", low=0.0, low_open=True, description="cross-section area (square section)")
    density: float = spec(7800.0, unit="kg/m3", low=0.0, low_open=True, description="material density")
    mass_B: float = _non_negative(0.14, "kg", "lumped mass at joint B")
    mass_C: float = _non_negative(0.14, "kg", "lumped mass at joint C")
    inertia_A: float = _non_negative(2e-4, "kg.m2", "lumped inertia at A (crank root, motor side)")
    inertia_D: float = _non_negative(1.5e-5, "kg.m2", "lumped inertia at D (follower root)")
    payload_mass: float = _non_negative(0.0, "kg", "extra point mass at C")
    eta: float = _non_negative(1.0, "1/s", "Rayleigh damping, mass-proportional")
    lam: float = _non_negative(4.5e-5, "s", "Rayleigh damping, stiffness-proportional")
    gravity: float = _non_negative(9.81, "m/s2", "gravitational acceleration along -y")
    # (1, 2, 7): an odd follower count keeps its mid-span gauge inside an element; on the paper's move
    # both gauges are within 1.1 % of a converged (6, 8, 21) mesh (dynamic and static strain), for
    # ~12 % more wall time than (1, 2, 2) (docs/plant-dynamics.md, 'Gauge accuracy').
    elements: tuple = spec((1, 2, 7), low=1, high=MAX_ELEMENTS_PER_LINK, entries=("crank", "coupler", "follower"),
                           description="frame elements on the link")
    gauge_crank: float = _fraction(0.1, "crank gauge position, fraction of the length from A")
    gauge_follower: float = _fraction(0.5, "follower gauge position, fraction of the length from D")
    gauge_coupler: float = _fraction(0.5, "coupler gauge position, fraction of the length from B")
    # False is the model of earlier releases (linear elasticity about the rigid linkage), kept bit for bit
    geometric_stiffness: bool = spec(True, description=(
        "geometric (stress) stiffness of the links: each element's axial force, from gravity and inertia, "
        "changes its bending stiffness (tension stiffens, compression softens), from the second-order axial "
        "strain (a2 - a1)/L + mean(w'^2)/2; false: linear elasticity about the rigid linkage (earlier releases)"))
    # False is the bending energy of earlier releases (EI/2 int w''^2), kept bit for bit
    curvature_stiffening: bool = spec(True, description=(
        "curvature stiffening of the links: the bending energy of an inextensible beam to fourth order in "
        "its elastic slope, EI/2 int w''^2 (1 + w'^2) dx in each link's ERLS axes (the slope's share of the "
        "curvature; ~0.02 % on the loaded first mode); false: EI/2 int w''^2 dx (earlier releases)"))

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
        """Check every value against its declaration; raise ValueError naming each bad one and its range.

        Returns
        -------
        FourBarParams
            ``self``, for chaining.
        """
        return check(self)

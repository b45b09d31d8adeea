"""Rigid (ERLS) kinematics of the planar four-bar, closed form.

Convention (docs/design.md §2): A = (0, 0), D = (-frame, 0), crank angle q
from +x counter-clockwise, B = crank (cos q, sin q), C the assembly below the
line B-D when seen at q = 0 (C = (0.0942, -0.4458) for the paper's lengths).
Link angles: phi[0] = q (A->B), phi[1] = angle of B->C, phi[2] = angle of D->C,
all from +x counter-clockwise [rad].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


class AssemblyError(ValueError):
    """The linkage does not assemble (or is at a toggle) at the given crank angle."""


MIN_TRANSMISSION_ANGLE = math.radians(10.0)
"""Smallest transmission angle (between coupler and follower) of the crank range [rad].

The model assembles up to the toggle (transmission angle 0), but approaching it the kinematic
gains grow without bound: at 10 degrees dphi/dq of the coupler is ~3.8 and d2phi/dq2 ~21
(1/sin and 1/sin^3 of the angle), the rigid inertia about the crank ~15x its value at the design
posture, and the coupler and follower forces that carry a crank torque ~6x (1/sin). Below it the
plant is a different machine (one that jams), and the quasi-Newton step, whose tangent leaves
out dM/dq x'', needs step halving to converge; linkage design practice keeps well above it."""


def crank_range(frame: float, crank: float, coupler: float, follower: float,
                min_transmission: float = MIN_TRANSMISSION_ANGLE) -> tuple[float, float]:
    """Crank angles [rad] around q = 0 where the transmission angle stays >= `min_transmission`.

    By the law of cosines ``|BD|^2 = frame^2 + crank^2 + 2 frame crank cos q`` (crank side) and
    ``|BD|^2 = coupler^2 + follower^2 - 2 coupler follower cos mu`` (mu, the transmission
    angle), so ``mu`` in ``[min, pi - min]`` is an interval of ``cos q``: the range is
    ``[-q_max, q_max]``, ``q_max = pi`` when the crank turns fully. With the paper's lengths
    the linkage toggles at +-2.8705 rad and the range is +-2.7569 rad.

    Returns
    -------
    (low, high) : tuple of float
        ``(-q_max, q_max)`` [rad].

    Raises
    ------
    AssemblyError
        When even q = 0 is outside (the lengths do not make a linkage around q = 0).
    """
    a, b = frame * frame + crank * crank, 2.0 * frame * crank
    closest = coupler * coupler + follower * follower - 2.0 * coupler * follower * math.cos(min_transmission)
    widest = coupler * coupler + follower * follower + 2.0 * coupler * follower * math.cos(min_transmission)
    if not closest <= a + b <= widest:
        raise AssemblyError(
            f"the linkage (frame={frame}, crank={crank}, coupler={coupler}, follower={follower} m) does not "
            f"assemble with a transmission angle >= {math.degrees(min_transmission):g} deg at q = 0: |BD| = "
            f"{frame + crank:.6g} m must lie in [{math.sqrt(closest):.6g}, {math.sqrt(widest):.6g}] m")
    cos_limit = (closest - a) / b          # |BD| shrinks as |q| grows: the lower bound limits the range
    q_max = math.pi if cos_limit <= -1.0 else math.acos(cos_limit)
    return -q_max, q_max


@dataclass(frozen=True)
class Kinematics:
    """ERLS configuration at one crank angle.

    Attributes
    ----------
    q : float
        Crank angle [rad].
    B, C : numpy.ndarray
        (2,) joint positions [m].
    phi : numpy.ndarray
        (3,) link angles (crank, coupler, follower) [rad].
    dphi : numpy.ndarray
        (3,) d phi / d q [1].
    ddphi : numpy.ndarray
        (3,) d^2 phi / d q^2 [1/rad].
    """

    q: float
    B: np.ndarray
    C: np.ndarray
    phi: np.ndarray
    dphi: np.ndarray
    ddphi: np.ndarray


def link_trig(q: float, frame: float, crank: float, coupler: float,
              follower: float) -> tuple[float, ...]:
    """Fast scalar kinematics used in the model's inner loop.

    Parameters
    ----------
    q : float
        Crank angle [rad].
    frame, crank, coupler, follower : float
        Link lengths [m].

    Returns
    -------
    tuple of float
        ``(c1, s1, c2, s2, c3, s3, w2, w3, a2, a3, Cx, Cy)``: cosine and sine of
        the three link angles, dphi/dq and d2phi/dq2 of coupler and follower
        (the crank has 1 and 0), and the position of C [m].

    Raises
    ------
    AssemblyError
        If |BD| is outside [|coupler - follower|, coupler + follower] or the
        coupler and follower are aligned (toggle: dphi/dq is unbounded).
    """
    c1, s1 = math.cos(q), math.sin(q)
    bx, by = crank * c1, crank * s1
    dx, dy = -frame - bx, -by                      # B -> D
    dist2 = dx * dx + dy * dy
    dist = math.sqrt(dist2)
    if dist == 0.0:
        raise AssemblyError(f"linkage does not assemble at q={q!r} rad: B coincides with D")
    along = (dist2 + coupler * coupler - follower * follower) / (2.0 * dist)
    h2 = coupler * coupler - along * along
    if h2 <= 0.0:
        raise AssemblyError(
            f"linkage does not assemble at q={q!r} rad: |BD|={dist:.6g} m must lie in "
            f"(|coupler-follower|, coupler+follower) = ({abs(coupler - follower):.6g}, "
            f"{coupler + follower:.6g}) m (frame={frame}, crank={crank}, "
            f"coupler={coupler}, follower={follower})")
    h = math.sqrt(h2)
    ux, uy = dx / dist, dy / dist
    # perpendicular (-uy, ux) picks the branch with C below the frame at q = 0
    cx = bx + along * ux - h * uy
    cy = by + along * uy + h * ux
    c2, s2 = (cx - bx) / coupler, (cy - by) / coupler
    c3, s3 = (cx + frame) / follower, cy / follower
    sin32 = s3 * c2 - c3 * s2                      # sin(phi3 - phi2)
    if abs(sin32) < 1e-9:
        raise AssemblyError(
            f"linkage is at a toggle at q={q!r} rad: coupler and follower are aligned")
    sin31 = s3 * c1 - c3 * s1
    sin21 = s2 * c1 - c2 * s1
    cos13 = c1 * c3 + s1 * s3
    cos12 = c1 * c2 + s1 * s2
    cos23 = c2 * c3 + s2 * s3
    # velocity loop  crank e1' + coupler w2 e2' = follower w3 e3'  (e' = d e/d phi)
    w2 = -crank * sin31 / (coupler * sin32)
    w3 = -crank * sin21 / (follower * sin32)
    a2 = (crank * cos13 + coupler * w2 * w2 * cos23 - follower * w3 * w3) / (coupler * sin32)
    a3 = (crank * cos12 + coupler * w2 * w2 - follower * w3 * w3 * cos23) / (follower * sin32)
    return c1, s1, c2, s2, c3, s3, w2, w3, a2, a3, cx, cy


def solve(q: float, frame: float, crank: float, coupler: float,
          follower: float) -> Kinematics:
    """Positions, link angles and their first two q-derivatives at crank angle q.

    Parameters
    ----------
    q : float
        Crank angle [rad].
    frame, crank, coupler, follower : float
        Link lengths [m].

    Returns
    -------
    Kinematics

    Raises
    ------
    AssemblyError
        See `link_trig`.
    """
    q = float(q)
    c1, s1, c2, s2, c3, s3, w2, w3, a2, a3, cx, cy = link_trig(q, frame, crank, coupler, follower)
    return Kinematics(
        q=q,
        B=np.array([crank * c1, crank * s1]),
        C=np.array([cx, cy]),
        phi=np.array([q, math.atan2(s2, c2), math.atan2(s3, c3)]),
        dphi=np.array([1.0, w2, w3]),
        ddphi=np.array([0.0, a2, a3]),
    )

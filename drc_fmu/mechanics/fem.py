"""Planar Euler-Bernoulli frame elements (axial + Hermite bending).

Local element DOFs are ``(u1, v1, th1, u2, v2, th2)``: axial and transverse
displacement [m] and rotation [rad] at both ends, in a frame whose x axis runs
from node 1 to node 2.  Global DOFs are ``(x1, y1, th1, x2, y2, th2)``.  A
matrix in global coordinates is ``Lambda(phi).T @ A_loc @ Lambda(phi)`` where
``phi`` is the angle of the local x axis from global +x, counter-clockwise.

Nothing here knows about four-bars; `drc_fmu.mechanics.fourbar_assembly` builds on it.
"""

from __future__ import annotations

import numpy as np

#: Angles at which a degree-2 trigonometric polynomial is sampled to recover
#: its five coefficients exactly (see `trig2_coefficients`).
_TRIG_SAMPLES = 2.0 * np.pi * np.arange(5) / 5.0


def frame_mass_local(rho_a: float, length: float) -> np.ndarray:
    """Consistent 6x6 mass matrix of a frame element in local coordinates.

    Parameters
    ----------
    rho_a : float
        Mass per unit length [kg/m].
    length : float
        Element length [m].

    Returns
    -------
    numpy.ndarray
        (6, 6) mass matrix [kg, kg m, kg m^2] for DOFs ``(u1, v1, th1, u2, v2, th2)``.
    """
    m, L = rho_a * length, length
    M = np.zeros((6, 6))
    M[np.ix_([0, 3], [0, 3])] = m / 6.0 * np.array([[2.0, 1.0], [1.0, 2.0]])
    bend = m / 420.0 * np.array([
        [156.0, 22.0 * L, 54.0, -13.0 * L],
        [22.0 * L, 4.0 * L * L, 13.0 * L, -3.0 * L * L],
        [54.0, 13.0 * L, 156.0, -22.0 * L],
        [-13.0 * L, -3.0 * L * L, -22.0 * L, 4.0 * L * L],
    ])
    M[np.ix_([1, 2, 4, 5], [1, 2, 4, 5])] = bend
    return M


def frame_stiffness_local(ea: float, ei: float, length: float) -> np.ndarray:
    """6x6 stiffness matrix of a frame element in local coordinates.

    Parameters
    ----------
    ea : float
        Axial stiffness E*A [N].
    ei : float
        Flexural stiffness E*I [N m^2].
    length : float
        Element length [m].

    Returns
    -------
    numpy.ndarray
        (6, 6) stiffness matrix for DOFs ``(u1, v1, th1, u2, v2, th2)``.
    """
    L = length
    K = np.zeros((6, 6))
    K[np.ix_([0, 3], [0, 3])] = ea / L * np.array([[1.0, -1.0], [-1.0, 1.0]])
    bend = ei / L**3 * np.array([
        [12.0, 6.0 * L, -12.0, 6.0 * L],
        [6.0 * L, 4.0 * L * L, -6.0 * L, 2.0 * L * L],
        [-12.0, -6.0 * L, 12.0, -6.0 * L],
        [6.0 * L, 2.0 * L * L, -6.0 * L, 4.0 * L * L],
    ])
    K[np.ix_([1, 2, 4, 5], [1, 2, 4, 5])] = bend
    return K


def bending_geometric_local(length: float) -> np.ndarray:
    """Geometric (initial-stress) stiffness of the Hermite bending interpolation, per unit axial force.

    ``G = integral of N_w'^T N_w' dx`` over the element, so that a constant axial force
    ``P`` (tension positive) adds ``1/2 P W^T G W`` to the strain energy: the work of the axial force on
    the shortening of the chord that a transverse deflection causes (second-order, von Karman strain
    ``a' + 1/2 w'^2``).

    Parameters
    ----------
    length : float
        Element length [m].

    Returns
    -------
    numpy.ndarray
        (4, 4) matrix [1/m, 1, m] for the bending DOFs ``(v1, th1, v2, th2)``.
    """
    L = length
    return np.array([
        [36.0, 3.0 * L, -36.0, 3.0 * L],
        [3.0 * L, 4.0 * L * L, -3.0 * L, -L * L],
        [-36.0, -3.0 * L, 36.0, -3.0 * L],
        [3.0 * L, -L * L, -3.0 * L, 4.0 * L * L],
    ]) / (30.0 * L)


def frame_geometric_local(axial_force: float, length: float) -> np.ndarray:
    """6x6 geometric stiffness of a frame element under a constant axial force, local coordinates.

    Parameters
    ----------
    axial_force : float
        Axial force P [N], tension positive (compression lowers the bending stiffness).
    length : float
        Element length [m].

    Returns
    -------
    numpy.ndarray
        (6, 6) ``P G`` on ``(v1, th1, v2, th2)``, zero on the axial DOFs; added to
        `frame_stiffness_local` it is the linearized (buckling) stiffness.
    """
    K = np.zeros((6, 6))
    K[np.ix_([1, 2, 4, 5], [1, 2, 4, 5])] = axial_force * bending_geometric_local(length)
    return K


def rotation(phi: float) -> np.ndarray:
    """Global-to-local transformation ``Lambda`` (6x6) of a frame element.

    Parameters
    ----------
    phi : float
        Angle of the element axis from global +x, counter-clockwise [rad].

    Returns
    -------
    numpy.ndarray
        ``Lambda`` with ``local = Lambda @ global`` (rotations pass through).
    """
    c, s = np.cos(phi), np.sin(phi)
    r = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    lam = np.zeros((6, 6))
    lam[:3, :3] = r
    lam[3:, 3:] = r
    return lam


def to_global(a_loc: np.ndarray, phi: float) -> np.ndarray:
    """Rotate a local element matrix to global coordinates, ``Lambda^T A Lambda``."""
    lam = rotation(phi)
    return lam.T @ a_loc @ lam


def hermite_curvature_row(xi: float, length: float) -> np.ndarray:
    """Curvature row of the cubic Hermite bending interpolation.

    Parameters
    ----------
    xi : float
        Position along the element as a fraction of its length, in [0, 1].
    length : float
        Element length [m].

    Returns
    -------
    numpy.ndarray
        (4,) row ``B`` with curvature ``w'' = B @ (v1, th1, v2, th2)`` [1/m].
    """
    L = length
    return np.array([
        (-6.0 + 12.0 * xi) / L**2,
        (-4.0 + 6.0 * xi) / L,
        (6.0 - 12.0 * xi) / L**2,
        (-2.0 + 6.0 * xi) / L,
    ])


def trig2_coefficients(matrix_of_angle) -> np.ndarray:
    """Exact coefficients of a degree-2 trigonometric polynomial in an angle.

    A frame matrix rotated by ``phi`` has entries of the form
    ``a0 + a1 cos(phi) + b1 sin(phi) + a2 cos(2 phi) + b2 sin(2 phi)``; five
    samples determine them exactly.

    Parameters
    ----------
    matrix_of_angle : callable
        ``phi -> numpy.ndarray`` of any fixed shape.

    Returns
    -------
    numpy.ndarray
        (5, ...) coefficients for the basis ``(1, cos, sin, cos 2, sin 2)``.
    """
    samples = np.array([matrix_of_angle(p) for p in _TRIG_SAMPLES])
    basis = trig2_basis(_TRIG_SAMPLES)                  # (5 samples, 5 terms)
    flat = samples.reshape(5, -1)
    coef = np.linalg.solve(basis, flat)
    return coef.reshape(samples.shape)


def trig2_basis(phi) -> np.ndarray:
    """Basis ``(1, cos, sin, cos 2phi, sin 2phi)`` at angle(s) ``phi`` [rad]."""
    phi = np.atleast_1d(np.asarray(phi, dtype=float))
    return np.stack([np.ones_like(phi), np.cos(phi), np.sin(phi),
                     np.cos(2 * phi), np.sin(2 * phi)], axis=-1)


def straight_beam(n_elements: int, length: float, ea: float, ei: float,
                  rho_a: float) -> tuple[np.ndarray, np.ndarray]:
    """Stiffness and mass of a straight beam along local x, uniform mesh.

    Parameters
    ----------
    n_elements : int
        Number of equal elements (>= 1).
    length : float
        Beam length [m].
    ea, ei : float
        Axial [N] and flexural [N m^2] stiffness.
    rho_a : float
        Mass per unit length [kg/m].

    Returns
    -------
    (K, M) : tuple of numpy.ndarray
        Each (3 (n+1), 3 (n+1)) with nodal DOFs ``(u, v, th)`` node by node.
    """
    if n_elements < 1:
        raise ValueError(f"n_elements must be >= 1, got {n_elements}")
    le = length / n_elements
    n = 3 * (n_elements + 1)
    K, M = np.zeros((n, n)), np.zeros((n, n))
    ke, me = frame_stiffness_local(ea, ei, le), frame_mass_local(rho_a, le)
    for k in range(n_elements):
        idx = slice(3 * k, 3 * k + 6)
        K[idx, idx] += ke
        M[idx, idx] += me
    return K, M

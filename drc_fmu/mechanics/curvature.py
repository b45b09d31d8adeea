"""Curvature stiffening of the links: the bending energy's first large-slope term.

The ERLS bending energy ``EI/2 int w''^2 dx`` (``w`` the transverse displacement in the link's ERLS
axes, ``x`` the material coordinate along the link) takes the curvature as ``w''``, which is exact
only for small elastic slopes. For an inextensible beam the slope angle is ``theta = asin(w')`` and
the curvature ``theta' = w'' / sqrt(1 - w'^2)``, so the bending energy is

    EI/2 int theta'^2 dx = EI/2 int w''^2 (1 + w'^2) dx + O(w'^4 w''^2),

and the term the linear model misses is, per element,

    V_C = EI/2 int_0^L w''^2 w'^2 dx.

About the gravity-loaded state (slopes ~0.02 rad) it stiffens the loaded first mode by ~0.02 %
(~ gravity^2) and moves the crank strain of a fast move by a quarter of a per cent (docs/plant-model.md).
The links' axial stiffness keeps them inextensible to ~1e-6, which is why the inextensible form is the
right one; the ERLS axial DOFs and their geometric stiffness (`drc_fmu.mechanics.geometric`) are not
touched. The term adds no damping (the stiffness-proportional damping stays that of ``w''``).

Quadrature: with the cubic Hermite ``w`` of an element, ``w'`` is quadratic and ``w''`` linear in x,
so the energy's integrand ``w''^2 w'^2`` is a polynomial of degree 6, and so are those of its gradient
(``w'' w'^2 N'' + w''^2 w' N'``) and its Hessian (``w'^2 N'' N''^T + w''^2 N' N'^T + 2 w' w''
(N'' N'^T + N' N''^T)``). A 4-point Gauss-Legendre rule integrates degree 7 exactly: `GAUSS_POINTS`.

The link-angle derivatives (``d = Lambda(phi) b``: ``dV/dphi = g . J d`` etc.) are those of every
element energy of the local DOFs (`drc_fmu.mechanics.geometric.LinkElements._phi_terms`). The compiled
step (``drc_fmu/plant/native``) evaluates the same terms element by element.
"""

from __future__ import annotations

import numpy as np

from .geometric import W_POS, LinkElements

GAUSS_POINTS = 4
"""Gauss-Legendre points per element: exact for the degree-6 integrands of V_C and its derivatives."""


def hermite_derivatives(le: float, xi) -> tuple[np.ndarray, np.ndarray]:
    """Rows of w' and w'' of the cubic Hermite element at fractions ``xi`` of its length.

    Parameters
    ----------
    le : float
        Element length [m].
    xi : array_like
        (k,) positions along the element, 0 at its first node, 1 at its second.

    Returns
    -------
    (d1, d2) : (numpy.ndarray (k, 4), numpy.ndarray (k, 4))
        ``w'(x) = d1 @ W`` [1] and ``w''(x) = d2 @ W`` [1/m] with ``W = (w1, th1, w2, th2)`` [m, rad].
    """
    x = np.asarray(xi, dtype=float)
    d1 = np.stack([(-6 * x + 6 * x**2) / le, 1 - 4 * x + 3 * x**2, (6 * x - 6 * x**2) / le, -2 * x + 3 * x**2], 1)
    d2 = np.stack([(-6 + 12 * x) / le**2, (-4 + 6 * x) / le, (6 - 12 * x) / le**2, (-2 + 6 * x) / le], 1)
    return d1, d2


def gauss_rule() -> tuple[np.ndarray, np.ndarray]:
    """(`GAUSS_POINTS`,) positions on [0, 1] and weights (sum 1) of the element quadrature."""
    x, w = np.polynomial.legendre.leggauss(GAUSS_POINTS)
    return 0.5 * (x + 1.0), 0.5 * w


class CurvatureStiffening(LinkElements):
    """V_C of every element, its gradient and Hessian, all elements at once.

    Parameters
    ----------
    link_nodes : sequence of numpy.ndarray
        Per link, (n_el + 1, 3) global indices of its nodes (`fourbar_assembly.Layout.link_nodes`).
    lengths : sequence of float
        Link lengths (crank, coupler, follower) [m].
    ei : float
        Flexural stiffness E I [N.m2].
    n_full, n_free : int
        Size of the full nodal vector and number of free DOFs.
    """

    def __init__(self, link_nodes, lengths, ei: float, n_full: int, n_free: int):
        super().__init__(link_nodes, lengths, n_full, n_free)
        xi, wg = gauss_rule()
        pairs = [hermite_derivatives(le, xi) for le in self.le]
        self.d1 = np.array([p[0] for p in pairs])              # (m, k, 4) w' rows [1]
        self.d2 = np.array([p[1] for p in pairs])              # (m, k, 4) w'' rows [1/m]
        self.weights = ei * wg[None, :] * self.le[:, None]     # (m, k) EI * quadrature weight * L_e [N.m3]

    def _local(self, c, s, u):
        """Lambda (m, 6, 6), local DOFs d (m, 6), w' and w'' at the Gauss points (m, k)."""
        lam, d = self._frames(c, s, u)
        W = d[:, W_POS]
        return lam, d, np.einsum("mgk,mk->mg", self.d1, W), np.einsum("mgk,mk->mg", self.d2, W)

    def _grad_local(self, w1, w2):
        """g = dV_C/dd (m, 6)."""
        g = np.zeros((self._m, 6))
        g[:, W_POS] = (np.einsum("mg,mgk->mk", self.weights * w2 * w1 * w1, self.d2)
                       + np.einsum("mg,mgk->mk", self.weights * w2 * w2 * w1, self.d1))
        return g

    def _hess_local(self, w1, w2):
        """H = d2V_C/dd2 (m, 6, 6) (W-W block only)."""
        a, b, c = self.weights * w1 * w1, self.weights * w2 * w2, 2.0 * self.weights * w1 * w2
        hww = (np.einsum("mg,mgi,mgj->mij", a, self.d2, self.d2) + np.einsum("mg,mgi,mgj->mij", b, self.d1, self.d1)
               + np.einsum("mg,mgi,mgj->mij", c, self.d2, self.d1) + np.einsum("mg,mgi,mgj->mij", c, self.d1, self.d2))
        H = np.zeros((self._m, 6, 6))
        H[:, W_POS[:, None], W_POS[None, :]] = hww
        return H

    def energy(self, c, s, u) -> float:
        """V_C [J] at link cos/sin ``c, s`` (3 each) and free displacements ``u`` (e,)."""
        _, _, w1, w2 = self._local(c, s, u)
        return float(0.5 * np.sum(self.weights * (w2 * w1) ** 2))

    def gradient(self, c, s, u) -> tuple[np.ndarray, np.ndarray]:
        """(dV_C/du (e,), dV_C/dphi (3,)) [N or N.m, N.m/rad]."""
        lam, d, w1, w2 = self._local(c, s, u)
        g = self._grad_local(w1, w2)
        dphi = np.bincount(self.link, weights=(g * self._j(d)).sum(axis=1), minlength=3)
        return self._vector(lam, g), dphi

    def hessian(self, c, s, u):
        """Second derivatives and the phi-gradient.

        Returns
        -------
        (H_uu, H_uphi, H_phiphi, dV_dphi)
            (e, e), (e, 3), (3,), (3,): d2V_C/du2, d2V_C/du dphi_l, d2V_C/dphi_l2, dV_C/dphi_l.
        """
        lam, d, w1, w2 = self._local(c, s, u)
        return self._phi_terms(lam, d, self._grad_local(w1, w2), self._hess_local(w1, w2))

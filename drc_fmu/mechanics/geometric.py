"""Geometric stiffness of the links: the axial force's effect on their bending (second-order strain).

The elastic energy of the ERLS model is quadratic in the elastic displacements (linear elasticity
about the rigid linkage). A link under axial force is stiffer in bending when pulled and softer when
pushed; that effect enters through the second-order (von Karman) axial strain
``eps = a' + 1/2 w'^2``. Keeping the cubic term of the strain energy and dropping the quartic one
gives, per element,

    V_e = 1/2 N_e W_e^T G_e W_e,    N_e = EA (a2 - a1) / L_e,

with ``G_e`` the Hermite geometric matrix (`drc_fmu.mechanics.fem.bending_geometric_local`), ``W_e =
(w1, th1, w2, th2)`` the element's transverse displacements and rotations and ``a1, a2`` its axial
displacements, all in the link's local axes: ``d = Lambda(phi) b_e`` with ``b_e`` the element's slice
of the full nodal vector (global axes; zeros on the constrained DOFs). The axial force is the
element's own (``N_e`` from its axial displacement), so gravity and inertial axial loads both act.
``V_G`` is cubic in u and depends on q through the link angles phi(q).

Derivatives (``g = dV/dd``, ``H = d2V/dd2`` per element, ``J`` the per-node map ``(a, w, th) ->
(w, -a, 0)`` with ``dLambda/dphi = J Lambda``):

    dV/dW = N G W,   dV/da2 = -dV/da1 = (EA/L) 1/2 W^T G W,   dV/db = Lambda^T g
    dV/dphi = g . J d
    d2V/db2 = Lambda^T H Lambda,   d2V/db dphi = Lambda^T (J^T g + H J d)
    d2V/dphi2 = (J d)^T H (J d) + g . (J J d)

with ``H`` = ``N G`` on W-W, ``+-(EA/L) G W`` on a2-W / a1-W and 0 on a-a. `FourBar` applies the
chain rule through phi(q) (``dphi/dq``, ``d2phi/dq2``). The compiled step (``drc_fmu/plant/native``)
evaluates the same terms element by element.
"""

from __future__ import annotations

import numpy as np

from . import fem

W_POS = np.array([1, 2, 4, 5])      # (w1, th1, w2, th2) within the local DOFs (a1, w1, th1, a2, w2, th2)


class LinkElements:
    """The links' frame elements in their ERLS axes: DOF indices, rotations and assembly.

    Shared by the element-wise nonlinear elastic terms (`GeometricStiffness`,
    `drc_fmu.mechanics.curvature.CurvatureStiffening`): each maps the full nodal vector to the
    element's local DOFs ``d = Lambda(phi) b_e`` and assembles ``Lambda^T`` of local vectors and
    matrices back.

    Parameters
    ----------
    link_nodes : sequence of numpy.ndarray
        Per link, (n_el + 1, 3) global indices of its nodes (`fourbar_assembly.Layout.link_nodes`).
    lengths : sequence of float
        Link lengths (crank, coupler, follower) [m].
    n_full, n_free : int
        Size of the full nodal vector and number of free DOFs.
    """

    def __init__(self, link_nodes, lengths, n_full: int, n_free: int):
        idx, link, le = [], [], []
        for l, (nodes, length) in enumerate(zip(link_nodes, lengths)):
            n_el = len(nodes) - 1
            for k in range(n_el):
                idx.append(np.concatenate([nodes[k], nodes[k + 1]]))
                link.append(l)
                le.append(length / n_el)
        self.idx = np.array(idx, dtype=int)            # (m, 6) global DOFs of each element
        self.link = np.array(link, dtype=int)          # (m,) link of each element
        self.le = np.array(le)                         # (m,) element lengths [m]
        self.n_full, self.n_free = n_full, n_free
        m = len(link)
        # scatter indices for np.bincount (far faster than np.add.at): vectors, (N, N) matrices, (N, 3)
        self._flat = self.idx.ravel()
        self._flat_mat = (self.idx[:, :, None] * n_full + self.idx[:, None, :]).ravel()
        self._flat_link = (self.idx * 3 + self.link[:, None]).ravel()
        self._m = m

    def _frames(self, c, s, u):
        """Per element: Lambda (m, 6, 6) and the local DOFs d (m, 6) of the free displacements u."""
        b = np.zeros(self.n_full)
        b[:self.n_free] = u
        ce, se = np.asarray(c)[self.link], np.asarray(s)[self.link]
        lam = np.zeros((self._m, 6, 6))
        for o in (0, 3):
            lam[:, o, o] = lam[:, o + 1, o + 1] = ce
            lam[:, o, o + 1] = se
            lam[:, o + 1, o] = -se
            lam[:, o + 2, o + 2] = 1.0
        d = (lam @ b[self.idx][:, :, None])[:, :, 0]
        return lam, d

    def _vector(self, lam, loc):
        """(e,) assembled Lambda^T applied to local (m, 6) vectors."""
        glob = (loc[:, None, :] @ lam)[:, 0, :]
        return np.bincount(self._flat, weights=glob.ravel(), minlength=self.n_full)[:self.n_free]

    def _matrix(self, lam, loc):
        """(e, e) assembled Lambda^T A Lambda of local (m, 6, 6) matrices."""
        glob = lam.transpose(0, 2, 1) @ loc @ lam
        n = self.n_full
        return np.bincount(self._flat_mat, weights=glob.ravel(), minlength=n * n).reshape(n, n)[
            :self.n_free, :self.n_free]

    @staticmethod
    def _j(d):
        """J d per node: (a, w, th) -> (w, -a, 0)."""
        out = np.zeros_like(d)
        out[:, [0, 3]] = d[:, [1, 4]]
        out[:, [1, 4]] = -d[:, [0, 3]]
        return out

    def _phi_terms(self, lam, d, g, H):
        """The link-angle derivatives of an element energy V(d), d = Lambda(phi) b (module docstring).

        Returns
        -------
        (H_uu, H_uphi, H_phiphi, dV_dphi)
            (e, e), (e, 3), (3,), (3,) from the local gradient ``g`` (m, 6) and Hessian ``H`` (m, 6, 6).
        """
        jd = self._j(d)
        jtg = np.zeros_like(g)                       # J^T g per node: (-g_w, g_a, 0)
        jtg[:, [0, 3]] = -g[:, [1, 4]]
        jtg[:, [1, 4]] = g[:, [0, 3]]
        hjd = (H @ jd[:, :, None])[:, :, 0]
        mixed = ((jtg + hjd)[:, None, :] @ lam)[:, 0, :]
        n, e = self.n_full, self.n_free
        h_uphi = np.bincount(self._flat_link, weights=mixed.ravel(), minlength=3 * n).reshape(n, 3)[:e]
        h_pp = np.bincount(self.link, weights=(jd * hjd).sum(axis=1) + (g * self._j(jd)).sum(axis=1), minlength=3)
        dphi = np.bincount(self.link, weights=(g * jd).sum(axis=1), minlength=3)
        return self._matrix(lam, H), h_uphi, h_pp, dphi


class GeometricStiffness(LinkElements):
    """The links' geometric-stiffness energy, its gradient and Hessian, all elements at once.

    Parameters
    ----------
    link_nodes : sequence of numpy.ndarray
        Per link, (n_el + 1, 3) global indices of its nodes (`fourbar_assembly.Layout.link_nodes`).
    lengths : sequence of float
        Link lengths (crank, coupler, follower) [m].
    ea : float
        Axial stiffness E A [N].
    n_full, n_free : int
        Size of the full nodal vector and number of free DOFs.
    """

    def __init__(self, link_nodes, lengths, ea: float, n_full: int, n_free: int):
        super().__init__(link_nodes, lengths, n_full, n_free)
        self.ea_l = ea / self.le                       # (m,) EA / L_e [N/m]
        self.g = np.array([fem.bending_geometric_local(le) for le in self.le])   # (m, 4, 4)

    def _local(self, c, s, u):
        """Per element: Lambda (m, 6, 6), local DOFs d (m, 6), W (m, 4), G W, W^T G W, N."""
        lam, d = self._frames(c, s, u)
        W = d[:, W_POS]
        GW = (self.g @ W[:, :, None])[:, :, 0]
        wgw = (W * GW).sum(axis=1)
        N = self.ea_l * (d[:, 3] - d[:, 0] + 0.5 * wgw)      # from the element's mean strain
        return lam, d, W, GW, wgw, N

    def _grad_local(self, GW, wgw, N):
        """g = dV/dd (m, 6)."""
        g = np.zeros((self._m, 6))
        g[:, 3] = 0.5 * self.ea_l * wgw
        g[:, 0] = -g[:, 3]
        g[:, W_POS] = N[:, None] * GW
        return g

    def energy(self, c, s, u) -> float:
        """V_G [J] at link cos/sin ``c, s`` (3 each) and free displacements ``u`` (e,)."""
        *_, wgw, N = self._local(c, s, u)
        # 1/2 (EA/L) ((a2 - a1) + s)^2 - 1/2 (EA/L) (a2 - a1)^2, s = W^T G W / 2
        return float(0.5 * (N @ wgw) - 0.125 * (self.ea_l @ (wgw * wgw)))

    def gradient(self, c, s, u) -> tuple[np.ndarray, np.ndarray]:
        """(dV/du (e,), dV/dphi (3,)) [N or N.m, N.m/rad]."""
        lam, d, W, GW, wgw, N = self._local(c, s, u)
        g = self._grad_local(GW, wgw, N)
        dphi = np.bincount(self.link, weights=(g * self._j(d)).sum(axis=1), minlength=3)
        return self._vector(lam, g), dphi

    _SIGN = np.array([-1.0, 1.0])

    def forces(self, c, s, u, ud, lam: float) -> tuple[np.ndarray, np.ndarray]:
        """``dV/du + lam D(u) u'`` (e,) and ``dV/dphi`` (3,): what `FourBar.evaluate` needs, in few
        numpy operations (the same terms as `gradient` and `damping`, evaluated together)."""
        m, n = self._m, self.n_full
        b = np.zeros(n)
        b[:self.n_free] = u
        B = b[self.idx].reshape(m, 2, 3)
        ce, se = np.asarray(c)[self.link][:, None], np.asarray(s)[self.link][:, None]
        a = ce * B[:, :, 0] + se * B[:, :, 1]
        W3 = np.empty((m, 2, 2))
        W3[:, :, 0] = ce * B[:, :, 1] - se * B[:, :, 0]
        W3[:, :, 1] = B[:, :, 2]
        W = W3.reshape(m, 4)
        GW = np.einsum("mij,mj->mi", self.g, W)
        wgw = np.einsum("mi,mi->m", W, GW)
        N = self.ea_l * (a[:, 1] - a[:, 0] + 0.5 * wgw)
        ga = (0.5 * self.ea_l * wgw)[:, None] * self._SIGN
        gW = (N[:, None] * GW).reshape(m, 2, 2)
        dphi = np.bincount(self.link, weights=(ga * W3[:, :, 0] - gW[:, :, 0] * a).sum(axis=1), minlength=3)
        if lam != 0.0:
            bd = np.zeros(n)
            bd[:self.n_free] = ud
            Bd = bd[self.idx].reshape(m, 2, 3)
            ad = ce * Bd[:, :, 0] + se * Bd[:, :, 1]
            Wd = np.empty((m, 2, 2))
            Wd[:, :, 0] = ce * Bd[:, :, 1] - se * Bd[:, :, 0]
            Wd[:, :, 1] = Bd[:, :, 2]
            sdot = np.einsum("mi,mi->m", GW, Wd.reshape(m, 4))
            rate = self.ea_l * (ad[:, 1] - ad[:, 0] + sdot)
            ga = ga + (lam * self.ea_l * sdot)[:, None] * self._SIGN
            gW = gW + (lam * rate[:, None] * GW).reshape(m, 2, 2)
        out = np.empty((m, 2, 3))
        out[:, :, 0] = ce * ga - se * gW[:, :, 0]
        out[:, :, 1] = se * ga + ce * gW[:, :, 0]
        out[:, :, 2] = gW[:, :, 1]
        return np.bincount(self._flat, weights=out.ravel(), minlength=n)[:self.n_free], dphi

    def damping(self, c, s, u, ud, jacobians: bool = True):
        """The stiffness-proportional damping of the second-order axial strain rate (per unit ``lam``).

        Rayleigh damping ``lam K u'`` damps the linear axial strain rate ``(a2' - a1') / L``; with the
        second-order strain the element's axial strain rate is ``(a2' - a1' + W^T G W') / L``, and a
        bending vibration moves the axial DOFs to keep the strain (not the linear part) constant, so
        ``lam K u'`` alone would dissipate energy where the material is not strained (measured: 4x the
        residual vibration's decay rate). This adds the rest of ``1/2 lam EA L eps'^2``: a force
        ``D(u) u'`` with ``D`` the geometric Hessian without its ``N G`` part (symmetric; indefinite
        alone, ``K + D`` is >= 0: the dissipation is a square).

        Returns
        -------
        (force, D_uu, K_uu)
            (e,) the damping force ``D(u) u'`` [N, N.m per s of lam]; (e, e) its u'-Jacobian ``D``
            and its u-Jacobian (not symmetric); both None when ``jacobians`` is false.
        """
        lam, d, W, GW, wgw, N = self._local(c, s, u)
        bd = np.zeros(self.n_full)
        bd[:self.n_free] = ud
        dd = (lam @ bd[self.idx][:, :, None])[:, :, 0]
        Wd = dd[:, W_POS]
        sdot = (GW * Wd).sum(axis=1)
        rate = self.ea_l * (dd[:, 3] - dd[:, 0] + sdot)
        F = np.zeros((self._m, 6))
        F[:, 3] = self.ea_l * sdot
        F[:, 0] = -F[:, 3]
        F[:, W_POS] = rate[:, None] * GW
        force = self._vector(lam, F)
        if not jacobians:
            return force, None, None
        GWd = (self.g @ Wd[:, :, None])[:, :, 0]
        cross = self.ea_l[:, None] * GW
        D = np.zeros((self._m, 6, 6))
        D[:, W_POS[:, None], W_POS[None, :]] = cross[:, :, None] * GW[:, None, :]
        D[:, 3, W_POS] = D[:, W_POS, 3] = cross
        D[:, 0, W_POS] = D[:, W_POS, 0] = -cross
        Kd = np.zeros((self._m, 6, 6))
        crossd = self.ea_l[:, None] * GWd
        Kd[:, 3, W_POS] = crossd
        Kd[:, 0, W_POS] = -crossd
        Kd[:, W_POS[:, None], W_POS[None, :]] = rate[:, None, None] * self.g + cross[:, :, None] * GWd[:, None, :]
        return force, self._matrix(lam, D), self._matrix(lam, Kd)

    def hessian(self, c, s, u):
        """Second derivatives and the phi-gradient.

        Returns
        -------
        (H_uu, H_uphi, H_phiphi, dV_dphi)
            (e, e), (e, 3), (3,), (3,): d2V/du2, d2V/du dphi_l, d2V/dphi_l2, dV/dphi_l.
        """
        lam, d, W, GW, wgw, N = self._local(c, s, u)
        g = self._grad_local(GW, wgw, N)
        H = np.zeros((self._m, 6, 6))
        cross = self.ea_l[:, None] * GW
        H[:, W_POS[:, None], W_POS[None, :]] = N[:, None, None] * self.g + cross[:, :, None] * GW[:, None, :]
        H[:, 3, W_POS] = H[:, W_POS, 3] = cross
        H[:, 0, W_POS] = H[:, W_POS, 0] = -cross
        return self._phi_terms(lam, d, g, H)

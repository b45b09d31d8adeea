"""Nonlinear ERLS model of the flexible four-bar (paper eq. (1)-(3), docs/design.md §2).

Generalized coordinates ``x = [u; q]``: ``u`` (e,) elastic nodal displacements
on the free DOFs, in global axes [m, rad]; ``q`` the crank angle [rad].  The
Lagrangian is

    T   = 1/2 v^T M(q) v,            v = E u' + S(q) q'
    V   = 1/2 u^T K_ff(q) u + V_G(q, u) + V_rig(q) - f_g(q)^T E u,   f_g = M(q) g_nod

with Rayleigh damping ``-(eta M + lam K) E u'`` applied by virtual work and the
motor torque acting on ``q``.  ``V_G`` is the links' geometric stiffness (the
axial force's effect on bending, cubic and quartic in u; `drc_fmu.mechanics.geometric`),
present when ``FourBarParams.geometric_stiffness`` is true, with its share of the
stiffness-proportional damping, and ``V_C`` the links' curvature stiffening (the bending energy's
``EI/2 int w''^2 w'^2`` term, quartic in u; `drc_fmu.mechanics.curvature`), present when
``FourBarParams.curvature_stiffening`` is true (``V`` then includes ``+ V_C(q, u)``).  Lagrange's
equations give

    M_gen(q) x'' = f(x, x') + b * torque,   b = (0, ..., 0, 1).

`evaluate` returns ``(M_gen, f)``; ``f`` excludes the torque.  See
docs/plant-model.md for the derivation and what is neglected.

Over 400 lines because evaluate, tangent, energy and the static solve are one model: each
term appears in all of them, and they are checked against each other (the tests).
"""

from __future__ import annotations

import math

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from . import fem
from . import fourbar_assembly as asm
from . import curvature
from .curvature import CurvatureStiffening
from .geometric import GeometricStiffness
from .fourbar_params import PAPER_Q_E, FourBarParams
from .kinematics import AssemblyError, Kinematics, link_trig, solve

__all__ = ["AssemblyError", "FourBar", "FourBarParams", "Kinematics", "Linearization"]


@dataclass(frozen=True)
class Linearization:
    """Eq. (2) of the paper at ``q``, about the static equilibrium there.

    ``K_ER`` (not in the paper's eq. (2), which drops it) is the exact coupling
    stiffness ``dK_ff/dq u_static - E^T dM/dq g``; `matrices` includes it so
    that (M, C, K) is the exact Jacobian of the nonlinear model.  Because u is
    measured in global axes, rotating the ERLS at fixed u re-splits the static
    deflection into axial and transverse parts: K_ER and K_RR are large and
    cancel, and only the condensed value `K_RR_condensed` (= d torque_static /
    dq) is physically small.  Do not drop K_ER while keeping K_RR.
    Units: SI, x = [u [m, rad]; q - q_e [rad]], input = torque on q [N m].
    """

    q: float
    M_EE: np.ndarray
    M_ER: np.ndarray
    M_RR: float
    C_EE: np.ndarray
    C_RE: np.ndarray
    K_EE: np.ndarray
    K_ER: np.ndarray
    K_RR: float
    strain_rows: np.ndarray
    dstrain_dq: np.ndarray
    u_static: np.ndarray
    torque_static: float
    strain_static: np.ndarray

    @property
    def K_RR_condensed(self) -> float:
        """Rigid stiffness with the elastic DOFs statically condensed [N m/rad].

        ``K_RR - K_ER^T K_EE^-1 K_ER``, equal to d(torque_static)/dq: the
        gravity stiffness felt by a slow crank motion (negative: unstable).
        """
        return float(self.K_RR - self.K_ER @ np.linalg.solve(self.K_EE, self.K_ER))

    def matrices(self):
        """Full (n, n) ``(M, C, K)`` in ``x = [u - u_static; q - q_e]``."""
        e = self.M_EE.shape[0]
        M = np.zeros((e + 1, e + 1))
        M[:e, :e], M[:e, e], M[e, :e], M[e, e] = self.M_EE, self.M_ER, self.M_ER, self.M_RR
        C = np.zeros((e + 1, e + 1))
        C[:e, :e], C[e, :e] = self.C_EE, self.C_RE
        K = np.zeros((e + 1, e + 1))
        K[:e, :e], K[e, e] = self.K_EE, self.K_RR
        K[:e, e] = K[e, :e] = self.K_ER
        return M, C, K

    def strain_output(self) -> np.ndarray:
        """(3, n) output rows: strain deviation = rows @ [u - u_static; q - q_e]."""
        return np.hstack([self.strain_rows, self.dstrain_dq[:, None]])


class FourBar:
    """Flexible four-bar linkage, nonlinear ERLS finite-element model.

    Parameters
    ----------
    params : FourBarParams, optional
        Defaults to the paper's values.
    **overrides
        Field values replacing those of ``params``.
    """

    def __init__(self, params: FourBarParams | None = None, **overrides):
        base = params if params is not None else FourBarParams()
        names = {f.name for f in dataclasses.fields(FourBarParams)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise ValueError(f"unknown FourBarParams field(s) {unknown}; allowed: {sorted(names)}")
        if "elements" in overrides:
            overrides["elements"] = tuple(overrides["elements"])
        self.params = dataclasses.replace(base, **overrides).validate()
        p = self.params
        self._geom = (p.frame, p.crank, p.coupler, p.follower)
        lengths = (p.crank, p.coupler, p.follower)
        lay = asm.build_layout(p.elements, lengths)
        self._layout = lay
        e, n_full = lay.n_free, lay.n_full
        self.n_elastic = e
        self.n_dof = e + 1
        self._link_mass = tuple(p.rho_a * L for L in lengths)

        lumped = np.zeros((n_full, n_full))
        b_xy = lay.link_nodes[0][-1][:2]
        c_xy = lay.link_nodes[2][-1][:2]
        lumped[b_xy, b_xy] += p.mass_B
        lumped[c_xy, c_xy] += p.mass_C + p.payload_mass
        lumped[lay.link_nodes[0][0][2], lay.link_nodes[0][0][2]] += p.inertia_A
        lumped[lay.link_nodes[2][0][2], lay.link_nodes[2][0][2]] += p.inertia_D
        m_loc = [fem.frame_mass_local(p.rho_a, L / n) for L, n in zip(lengths, p.elements)]
        k_loc = [fem.frame_stiffness_local(p.EA, p.EI, L / n) for L, n in zip(lengths, p.elements)]
        self._element_locals = (tuple(m_loc), tuple(k_loc))
        self._lumped = np.diag(lumped).copy()     # lumped masses and inertias sit on the diagonal
        stack_m = asm.matrix_stack(lay, m_loc, lumped)
        stack_k = asm.matrix_stack(lay, k_loc, np.zeros((n_full, n_full)))
        # the trig fit is exact up to rounding; make M(q), K(q) symmetric bit for bit
        stack_m = 0.5 * (stack_m + stack_m.transpose(0, 2, 1))
        stack_k = 0.5 * (stack_k + stack_k.transpose(0, 2, 1))
        self._g_nod = p.gravity * lay.gravity_field
        self._stack_m = stack_m.reshape(asm.N_COEF, -1)
        # K_ff and the gravity load M g share one matmul in the inner loop
        self._ee = e * e
        self._stack_kg = np.hstack([stack_k[:, :e, :e].reshape(asm.N_COEF, -1),
                                    stack_m @ self._g_nod])
        self._stack_k_full = stack_k.reshape(asm.N_COEF, -1)
        self._stack_m_ee = stack_m[:, :e, :e].reshape(asm.N_COEF, -1)
        self._G = lay.sensitivity_map
        # None skips the term entirely: geometric_stiffness=False is the earlier model bit for bit
        self._geo = (GeometricStiffness(lay.link_nodes, lengths, p.EA, n_full, e)
                     if p.geometric_stiffness else None)
        self._curv = (CurvatureStiffening(lay.link_nodes, lengths, p.EI, n_full, e)
                      if p.curvature_stiffening else None)
        gauges = ((0, p.gauge_crank), (2, p.gauge_follower), (1, p.gauge_coupler))
        self._gauge_links = tuple(g[0] for g in gauges)
        self._gauge_stack = np.stack([
            asm.gauge_stack(lay, link, frac, lengths[link], p.elements[link], p.half_thickness)
            for link, frac in gauges])                             # (3 gauges, 3, e)
        # block-diagonal (9, 3 e): rows = ([1, cos, sin] per gauge) @ block
        self._gauge_block = np.zeros((9, 3 * e))
        for g in range(3):
            self._gauge_block[3 * g:3 * g + 3, g * e:(g + 1) * e] = self._gauge_stack[g]

    def element_structure(self) -> dict:
        """The model's structure as plain arrays, for the compiled step (`drc_fmu.plant.kernel`).

        The same matrices as the stacks `evaluate` uses, split by element: every element of a
        link has the same local matrices (uniform mesh) and rotates with the link, so its global
        mass and stiffness are ``sum_k t_k(phi) C_k`` with ``t = (1, cos phi, sin phi, cos 2phi,
        sin 2phi)``; `C` are their exact trigonometric coefficients (symmetrized, as the stacks).

        Returns
        -------
        dict
            ``n_full``, ``n_free`` (int); ``nodes`` (3 arrays (n_el + 1, 3) of global DOF indices);
            ``mass_coef``, ``stiff_coef`` (3 arrays (5, 6, 6)); ``lumped`` (N,) diagonal [kg, kg.m2];
            ``sensitivity_map`` (N, 9); ``gravity`` (N,) [m/s2]; ``gauges`` (3, 3, e) [1/m];
            ``gauge_links`` (3 ints); link lengths ``frame``, ``crank``, ``coupler``, ``follower``
            [m]; ``eta`` [1/s], ``lam`` [s]; ``geometric`` (bool, `FourBarParams.geometric_stiffness`),
            ``EA`` [N] and ``element_lengths`` (3,) [m] for the geometric stiffness; ``curvature``
            (bool, `FourBarParams.curvature_stiffening`), ``curvature_points`` (k,) (the Gauss points
            of `drc_fmu.mechanics.curvature` as fractions of an element's length) and
            ``curvature_weights`` (3, k) (per link EI * weight * element length [N.m3]) for the
            curvature stiffening.
        """
        lay, p = self._layout, self.params

        def coefficients(local):
            coef = fem.trig2_coefficients(lambda phi: fem.to_global(local, phi))
            return np.ascontiguousarray(0.5 * (coef + coef.transpose(0, 2, 1)))

        m_loc, k_loc = self._element_locals
        xi, wg = curvature.gauss_rule()
        return {
            "n_full": lay.n_full, "n_free": lay.n_free,
            "nodes": tuple(np.ascontiguousarray(nodes, dtype=np.int32) for nodes in lay.link_nodes),
            "mass_coef": tuple(coefficients(a) for a in m_loc),
            "stiff_coef": tuple(coefficients(a) for a in k_loc),
            "lumped": self._lumped.copy(), "sensitivity_map": np.ascontiguousarray(self._G, dtype=float),
            "gravity": np.ascontiguousarray(self._g_nod, dtype=float), "gauges": self._gauge_stack.copy(),
            "gauge_links": self._gauge_links, "frame": p.frame, "crank": p.crank, "coupler": p.coupler,
            "follower": p.follower, "eta": p.eta, "lam": p.lam,
            "geometric": bool(p.geometric_stiffness), "EA": p.EA,
            "curvature": bool(p.curvature_stiffening), "curvature_points": xi,
            "curvature_weights": np.array([p.EI * wg * le for le in (
                L / n for L, n in zip((p.crank, p.coupler, p.follower), p.elements))]),
            "element_lengths": tuple(L / n for L, n in zip((p.crank, p.coupler, p.follower), p.elements)),
        }

    # ------------------------------------------------------------------ kinematics
    def kinematics(self, q) -> Kinematics:
        """ERLS configuration at crank angle ``q`` [rad]; raises AssemblyError."""
        return solve(q, *self._geom)

    def _trig(self, q):
        """Per-link (cos, sin, dphi/dq, d2phi/dq2) as four 3-tuples."""
        c1, s1, c2, s2, c3, s3, w2, w3, a2, a3, _, _ = link_trig(q, *self._geom)
        return (c1, c2, c3), (s1, s2, s3), (1.0, w2, w3), (0.0, a2, a3)

    @property
    def layout(self) -> asm.Layout:
        """DOF numbering (free DOFs first; see `drc_fmu.mechanics.fourbar_assembly`)."""
        return self._layout

    def rigid_positions(self, q) -> np.ndarray:
        """(N,) ERLS nodal vector r(q): node positions [m], link angles [rad]."""
        kin = self.kinematics(q)
        origins = (np.zeros(2), kin.B, np.array([-self.params.frame, 0.0]))
        lengths = (self.params.crank, self.params.coupler, self.params.follower)
        r = np.zeros(self._layout.n_full)
        for link, nodes in enumerate(self._layout.link_nodes):
            direction = np.array([np.cos(kin.phi[link]), np.sin(kin.phi[link])])
            for k, (ix, iy, it) in enumerate(nodes):
                r[[ix, iy]] = origins[link] + k / (len(nodes) - 1) * lengths[link] * direction
                r[it] = kin.phi[link]
        return r

    def nodal_matrices(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Assembled (N, N) mass M(q) [kg, kg m, kg m^2] and stiffness K(q)."""
        n = self._layout.n_full
        rows = asm.trig_rows(*self._trig(float(q)), 1)
        return (rows @ self._stack_m).reshape(n, n), (rows @ self._stack_k_full).reshape(n, n)

    def _s_pair(self, c, s, w, a):
        """(N, 2) columns S, dS/dq from the 9 link kinematic quantities."""
        return self._G @ asm.sensitivity_z(c, s, w, a)

    def sensitivity(self, q) -> tuple[np.ndarray, np.ndarray]:
        """ERLS sensitivity over all N nodal DOFs.

        Returns
        -------
        (S, dS_dq) : tuple of numpy.ndarray
            (N,) each; ``r' = S q'`` [m/rad or 1] and its q-derivative.
        """
        ss = self._s_pair(*self._trig(float(q)))
        return ss[:, 0].copy(), ss[:, 1].copy()

    def _matrices(self, rows):
        """``[M; M']`` (2N, N) (or M alone), and (K_ff, M g) per row of ``rows``.

        Returns
        -------
        (mm, kk, mg) : (numpy.ndarray (k N, N), (r, e, e), (r, N))
        """
        n, e = self._layout.n_full, self.n_elastic
        mm = (rows[:2] @ self._stack_m).reshape(-1, n)
        kg = rows @ self._stack_kg
        return mm, kg[:, :self._ee].reshape(-1, e, e), kg[:, self._ee:]

    # ------------------------------------------------------------------ dynamics
    def evaluate(self, q, qd, u, ud) -> tuple[np.ndarray, np.ndarray]:
        """Generalized mass matrix and right-hand side at a state.

        Parameters
        ----------
        q, qd : float
            Crank angle [rad] and speed [rad/s].
        u, ud : numpy.ndarray
            (e,) elastic displacements [m, rad] and their rates.

        Returns
        -------
        (M_gen, f) : tuple of numpy.ndarray
            (n, n) and (n,) with ``M_gen x'' = f + b torque``, ``x = [u; q]``;
            ``f`` holds elastic, gravity, damping and velocity terms.
        """
        e, n, ee = self.n_elastic, self._layout.n_full, self._ee
        p = self.params
        trig = link_trig(q, *self._geom)
        rows, z = asm.configuration(trig, 2)
        mm = (rows @ self._stack_m).reshape(2 * n, n)     # [M; M']
        kg = rows @ self._stack_kg                        # K_ff, M g and their q-derivatives
        M, Mp = mm[:n], mm[n:]
        ss = self._G @ z
        S = ss[:, 0]
        ms = M @ S
        m_gen = np.empty((e + 1, e + 1))
        m_gen[:e, :e] = M[:e, :e]
        m_gen[:e, e] = m_gen[e, :e] = ms[:e]
        m_gen[e, e] = S @ ms
        v = S * qd
        v[:e] += ud
        # Y = M (q'^2 S' + eta E u') + q' M' v  in one product with [M | M'] = [M; M']^T
        y = np.empty(2 * n)
        y[:n] = (qd * qd) * ss[:, 1]
        y[:e] += p.eta * ud
        y[n:] = qd * v
        Y = mm.T @ y
        fg = kg[0, ee:]
        f = np.empty(e + 1)
        f[:e] = fg[:e] - Y[:e] - kg[0, :ee].reshape(e, e) @ (u + p.lam * ud)
        f[e] = (S @ (fg - Y) + 0.5 * (v @ (Mp @ v))
                + u @ (kg[1, ee:ee + e] - 0.5 * (kg[1, :ee].reshape(e, e) @ u)))
        if self._geo is not None:
            force, dphi = self._geo.forces(trig[0:6:2], trig[1:6:2], u, ud, p.lam)
            f[:e] -= force
            f[e] -= dphi[0] + dphi[1] * trig[6] + dphi[2] * trig[7]
        if self._curv is not None:
            force, dphi = self._curv.gradient(trig[0:6:2], trig[1:6:2], u)
            f[:e] -= force
            f[e] -= dphi[0] + dphi[1] * trig[6] + dphi[2] * trig[7]
        return m_gen, f

    def tangent(self, q, qd, u, ud) -> tuple[np.ndarray, np.ndarray]:
        """Damping and stiffness tangents ``C_t = -df/dx'``, ``K_t = -df/dx``.

        ``C_t`` is exact, and so are the u-columns of ``K_t``.  The q-column of
        ``K_t`` neglects the parts of df/dq that are proportional to ``q'`` or,
        from the geometric damping, to ``u'``
        (they would need d3r/dq3; they are O(m q'^2) against stiffnesses of
        O(1e3 N/m) and up) and the term ``1/2 u'^T E^T M'' E u'``, so it is
        exact at rest, where `linearize` uses it.  Neither matrix contains
        ``dM_gen/dq x''``.
        """
        e, n, ee = self.n_elastic, self._layout.n_full, self._ee
        p = self.params
        rows, z = asm.configuration(link_trig(q, *self._geom), 3)
        mm = (rows[:2] @ self._stack_m).reshape(2 * n, n)
        kg = rows @ self._stack_kg
        ss = self._G @ z
        S, Sp = ss[:, 0], ss[:, 1]
        X = np.empty((n, 3))
        X[:, 0] = S * qd
        X[:e, 0] += ud
        X[:, 1:] = ss
        R = mm @ X                                        # M [v S S'] ; M' [v S S']
        mv, ms, msp, mpv, mps = R[:n, 0], R[:n, 1], R[:n, 2], R[n:, 0], R[n:, 1]
        meud = mv - qd * ms                               # M E u'
        mpeud = mpv - qd * mps                            # M' E u'
        fg, mpg, mppg = kg[:, ee:]
        Kf, Kp, Kpp = (kg[i, :ee].reshape(e, e) for i in range(3))
        kpu = Kp @ u

        ct = np.empty((e + 1, e + 1))
        ct[:e, :e] = ((qd * rows[1] + p.eta * rows[0]) @ self._stack_m_ee).reshape(e, e) \
            + p.lam * Kf
        ct[:e, e] = mpv[:e] + qd * mps[:e] + 2.0 * qd * msp[:e]
        ct[e, :e] = qd * mps[:e] - mpv[:e] + p.eta * ms[:e]
        ct[e, e] = qd * (S @ (mps + 2.0 * msp))

        kt = np.empty((e + 1, e + 1))
        kt[:e, :e] = Kf
        kt[e, :e] = kpu - mpg[:e]
        kt[:e, e] = kt[e, :e] + p.lam * (Kp @ ud) + p.eta * mpeud[:e]
        kt[e, e] = -(Sp @ (fg - p.eta * meud) + S @ (mpg - p.eta * mpeud)
                     + u @ (mppg[:e] - 0.5 * (Kpp @ u)))
        if self._geo is not None:
            kuu, kuq, kqq = self._geometric_tangent(q, u)
            if p.lam != 0.0:
                c1, s1, c2, s2, c3, s3 = link_trig(q, *self._geom)[:6]
                _, d_uu, kd_uu = self._geo.damping((c1, c2, c3), (s1, s2, s3), u, ud)
                ct[:e, :e] += p.lam * d_uu
                kuu = kuu + p.lam * kd_uu
            kt[:e, :e] += kuu
            kt[e, :e] += kuq
            kt[:e, e] += kuq
            kt[e, e] += kqq
        if self._curv is not None:
            kuu, kuq, kqq = self._geometric_tangent(q, u, self._curv)
            kt[:e, :e] += kuu
            kt[e, :e] += kuq
            kt[:e, e] += kuq
            kt[e, e] += kqq
        return ct, kt

    def _geometric_tangent(self, q, u, term=None):
        """Hessian of V_G (or of the element energy ``term``, e.g. V_C) in x = [u; q]: (e, e), (e,) u-q
        column, q-q entry (chain rule through phi(q))."""
        c1, s1, c2, s2, c3, s3, w2, w3, a2, a3 = link_trig(q, *self._geom)[:10]
        kuu, kuphi, kpp, dphi = (term or self._geo).hessian((c1, c2, c3), (s1, s2, s3), u)
        w, a = np.array([1.0, w2, w3]), np.array([0.0, a2, a3])
        return kuu, kuphi @ w, float(kpp @ (w * w) + dphi @ a)

    def geometric_damping_force(self, q, u, ud) -> np.ndarray:
        """(e,) damping force on u of the second-order axial strain rate [N, N m] (part of ``f``).

        ``-lam D(u) u'`` (`drc_fmu.mechanics.geometric.GeometricStiffness.damping`); zero without
        geometric stiffness or stiffness-proportional damping. Its power is ``force . u'``.
        """
        if self._geo is None or self.params.lam == 0.0:
            return np.zeros(self.n_elastic)
        c1, s1, c2, s2, c3, s3 = link_trig(q, *self._geom)[:6]
        return -self.params.lam * self._geo.damping((c1, c2, c3), (s1, s2, s3), u, ud, jacobians=False)[0]

    def energy(self, q, qd, u, ud) -> float:
        """Kinetic + elastic + gravity potential energy [J] (consistent with f).

        The gravity zero is the line y = 0 through A and D.
        """
        e = self.n_elastic
        c1, s1, c2, s2, c3, s3, w2, w3, a2, a3, cx, cy = link_trig(q, *self._geom)
        trig = ((c1, c2, c3), (s1, s2, s3), (1.0, w2, w3), (0.0, a2, a3))
        mm, kk, mg = self._matrices(asm.trig_rows(*trig, 1))
        S = self._s_pair(*trig)[:, 0]
        v = S * qd
        v[:e] += ud
        p = self.params
        m1, m2, m3 = self._link_mass
        by = p.crank * s1
        v_rig = p.gravity * (m1 * 0.5 * by + m2 * (by + 0.5 * (cy - by)) + m3 * 0.5 * cy
                             + p.mass_B * by + (p.mass_C + p.payload_mass) * cy)
        v_g = self._geo.energy((c1, c2, c3), (s1, s2, s3), u) if self._geo is not None else 0.0
        if self._curv is not None:
            v_g += self._curv.energy((c1, c2, c3), (s1, s2, s3), u)
        return float(0.5 * v @ mm @ v + 0.5 * u @ kk[0] @ u + v_rig - mg[0][:e] @ u + v_g)

    # ------------------------------------------------------------------ outputs
    def _strain_rows(self, c, s):
        cs = []
        for l in self._gauge_links:
            cs += (1.0, c[l], s[l])
        return (np.array(cs) @ self._gauge_block).reshape(3, self.n_elastic)

    def strain_rows(self, q) -> np.ndarray:
        """(3, e) rows: strains (crank, follower, coupler) [1] = rows @ u."""
        c1, s1, c2, s2, c3, s3 = link_trig(q, *self._geom)[:6]
        return self._strain_rows((c1, c2, c3), (s1, s2, s3))

    def strains(self, q, u) -> np.ndarray:
        """(3,) surface strains (crank, follower, coupler) [1] on the +y face."""
        return self.strain_rows(q) @ u

    def strains_and_follower_angle(self, q, u) -> tuple[np.ndarray, float]:
        """`strains(q, u)` and the follower's ERLS angle [rad] from one position solution (the plant's outputs)."""
        c1, s1, c2, s2, c3, s3 = link_trig(q, *self._geom)[:6]
        return self._strain_rows((c1, c2, c3), (s1, s2, s3)) @ u, math.atan2(s3, c3)

    def _dstrain_rows(self, c, s, w):
        cs = []
        for l in self._gauge_links:
            cs += (0.0, -s[l] * w[l], c[l] * w[l])
        return (np.array(cs) @ self._gauge_block).reshape(3, self.n_elastic)

    # ------------------------------------------------------------------ analysis
    def static_equilibrium(self, q) -> tuple[np.ndarray, float]:
        """Static deflection under gravity and the holding torque at ``q``.

        Linear (one solve) without geometric stiffness and curvature stiffening; with either the
        elastic equations are nonlinear in u and are solved by Newton from the linear deflection,
        to rounding (until the correction stops shrinking, below `STATIC_FLOOR` of the deflection;
        about five iterations).

        Returns
        -------
        (u_static, torque) : (numpy.ndarray (e,), float)
            Elastic displacements [m, rad] and motor torque [N m] with f + b torque = 0.

        Raises
        ------
        RuntimeError
            Newton did not converge (an axial load beyond the links' buckling load).
        """
        e = self.n_elastic
        q = float(q)
        c, s, w, a = self._trig(q)
        _, kk, mg = self._matrices(asm.trig_rows(c, s, w, a, 2))
        u_s = scipy.linalg.solve(kk[0], mg[0][:e], assume_a="pos")
        S = self._s_pair(c, s, w, a)[:, 0]
        f_q = S @ mg[0] - 0.5 * (u_s @ kk[1] @ u_s) + mg[1][:e] @ u_s
        terms = [t for t in (self._geo, self._curv) if t is not None]
        if not terms:
            return u_s, float(-f_q)
        previous = size = np.inf
        for _ in range(self.STATIC_MAX_ITER):
            grad, kuu = 0.0, 0.0
            for term in terms:
                grad = grad + term.gradient(c, s, u_s)[0]
                kuu = kuu + term.hessian(c, s, u_s)[0]
            du = np.linalg.solve(kk[0] + kuu, kk[0] @ u_s + grad - mg[0][:e])
            u_s = u_s - du
            size, floor = np.abs(du).max(), self.STATIC_FLOOR * np.abs(u_s).max()
            if size <= floor and size >= previous:      # stopped shrinking: rounding
                break
            previous = size
        else:
            if not size <= floor:
                raise RuntimeError(f"static equilibrium at q = {q!r} rad: Newton did not converge "
                                   f"(last correction {size:.3g} m; a load beyond the links' buckling load?)")
        dphi = 0.0
        for term in terms:
            dphi = dphi + term.gradient(c, s, u_s)[1]
        f_q = (S @ mg[0] - 0.5 * (u_s @ kk[1] @ u_s) + mg[1][:e] @ u_s
               - (dphi[0] + dphi[1] * w[1] + dphi[2] * w[2]))
        return u_s, float(-f_q)

    STATIC_FLOOR = 1e-9
    """`static_equilibrium` iterates until its Newton correction, below this fraction of the deflection,
    stops shrinking (the rounding floor: ~1e-11 of the deflection, the tangent's condition number 1e7)."""
    STATIC_MAX_ITER = 30

    def linearize(self, q=PAPER_Q_E) -> Linearization:
        """Exact linearization about the static equilibrium at ``q`` [rad]."""
        q = float(q)
        e = self.n_elastic
        u_s, torque = self.static_equilibrium(q)
        zero = np.zeros(e)
        m_gen, _ = self.evaluate(q, 0.0, u_s, zero)
        ct, kt = self.tangent(q, 0.0, u_s, zero)
        c, s, w, _ = self._trig(q)
        rows = self._strain_rows(c, s)
        return Linearization(
            q=q, M_EE=m_gen[:e, :e], M_ER=m_gen[:e, e].copy(), M_RR=float(m_gen[e, e]),
            C_EE=ct[:e, :e], C_RE=ct[e, :e].copy(), K_EE=kt[:e, :e], K_ER=kt[:e, e].copy(),
            K_RR=float(kt[e, e]), strain_rows=rows, dstrain_dq=self._dstrain_rows(c, s, w) @ u_s,
            u_static=u_s, torque_static=torque, strain_static=rows @ u_s)

    def clamped_crank_frequencies(self, q=PAPER_Q_E, n=6) -> np.ndarray:
        """Lowest ``n`` natural frequencies [rad/s] with q held: eig(K_EE, M_EE).

        With geometric stiffness or curvature stiffening, K_EE is the tangent stiffness at the
        static equilibrium under gravity (the loaded structure's frequencies); without, the linear
        K_ff(q).
        """
        if not 1 <= int(n) <= self.n_elastic:
            raise ValueError(f"n must be in [1, {self.n_elastic}], got {n!r}")
        e = self.n_elastic
        c, s, w, a = self._trig(float(q))
        mm, kk, _ = self._matrices(asm.trig_rows(c, s, w, a, 1))
        stiffness = kk[0]
        terms = [t for t in (self._geo, self._curv) if t is not None]
        if terms:
            u_s = self.static_equilibrium(q)[0]
            for term in terms:
                stiffness = stiffness + term.hessian(c, s, u_s)[0]
        lam = scipy.linalg.eigh(stiffness, mm[:e, :e], eigvals_only=True,
                                subset_by_index=[0, int(n) - 1])
        return np.sqrt(np.abs(lam))

"""Nonlinear ERLS four-bar: internal consistency, exact Jacobians, energy balance."""

import numpy as np
import pytest

from drc_fmu.mechanics.fourbar import FourBar, FourBarParams
from drc_fmu.mechanics.fourbar_params import PAPER_ELEMENTS, PAPER_Q_E

Q_TEST = [0.0, PAPER_Q_E, 0.7, 1.4]


@pytest.fixture(scope="module", params=[True, False], ids=["geometric", "linear"])
def fb(request):
    # the paper's e = 15 mesh (the counts below are its), with and without geometric stiffness
    return FourBar(elements=PAPER_ELEMENTS, geometric_stiffness=request.param)


def _random_state(model, rng, scale_u=1e-4, scale_ud=5e-2):
    e = model.n_elastic
    return (rng.uniform(0.0, 0.7), rng.normal() * 2.0,
            rng.normal(size=e) * scale_u, rng.normal(size=e) * scale_ud)


def test_dof_counts(fb):
    assert (fb.n_elastic, fb.n_dof, fb.layout.n_full) == (15, 16, 20)
    other = FourBar(elements=(2, 3, 4))
    assert other.n_elastic == 3 * (2 + 3 + 4)   # 3 per node, minus shared B, C and ERLS constraints


@pytest.mark.parametrize("q", Q_TEST)
def test_rigid_motion_produces_no_elastic_force(fb, q):
    S, _ = fb.sensitivity(q)
    _, K = fb.nodal_matrices(q)
    assert np.max(np.abs(K @ S)) < 1e-14 * np.max(np.abs(K)) * np.max(np.abs(S))


@pytest.mark.parametrize("q", Q_TEST)
def test_sensitivity_is_derivative_of_rigid_positions(fb, q):
    h = 1e-6
    S, dS = fb.sensitivity(q)
    np.testing.assert_allclose((fb.rigid_positions(q + h) - fb.rigid_positions(q - h)) / (2 * h),
                               S, atol=1e-8)
    np.testing.assert_allclose((fb.sensitivity(q + h)[0] - fb.sensitivity(q - h)[0]) / (2 * h),
                               dS, atol=1e-8)


@pytest.mark.parametrize("q", Q_TEST)
def test_generalized_mass_spd_and_rigid_inertia_closed_form(fb, q):
    e = fb.n_elastic
    m_gen, _ = fb.evaluate(q, 0.0, np.zeros(e), np.zeros(e))
    np.testing.assert_array_equal(m_gen, m_gen.T)
    assert np.linalg.eigvalsh(m_gen)[0] > 0.0
    p, kin = fb.params, fb.kinematics(q)
    m1, m2, m3 = (p.rho_a * L for L in (p.crank, p.coupler, p.follower))
    w2, w3 = kin.dphi[1:]
    expected = (p.inertia_A + (m1 / 3 + p.mass_B) * p.crank**2
                + m2 * (p.crank**2 + p.crank * p.coupler * w2 * np.cos(kin.phi[1] - q)
                        + p.coupler**2 * w2**2 / 3)
                + ((m3 / 3 + p.mass_C) * p.follower**2 + p.inertia_D) * w3**2)
    assert m_gen[e, e] == pytest.approx(expected, rel=1e-12)


def _jacobians(model, q, qd, u, ud):
    """Central differences of f: (df/dx, df/dx')."""
    e = model.n_elastic
    x, xd = np.r_[u, q], np.r_[ud, qd]
    f = lambda x, xd: model.evaluate(x[-1], xd[-1], x[:-1], xd[:-1])[1]
    hx, hv = np.r_[np.full(e, 1e-8), 1e-6], 1e-4
    eye = np.eye(e + 1)
    jx = np.array([(f(x + hx[i] * eye[i], xd) - f(x - hx[i] * eye[i], xd)) / (2 * hx[i])
                   for i in range(e + 1)]).T
    jv = np.array([(f(x, xd + hv * eye[i]) - f(x, xd - hv * eye[i])) / (2 * hv)
                   for i in range(e + 1)]).T
    return jx, jv


def test_linearize_is_exact_jacobian_at_static_equilibrium(fb):
    lin = fb.linearize(PAPER_Q_E)
    e = fb.n_elastic
    M, C, K = lin.matrices()
    jx, jv = _jacobians(fb, PAPER_Q_E, 0.0, lin.u_static, np.zeros(e))
    m_gen, _ = fb.evaluate(PAPER_Q_E, 0.0, lin.u_static, np.zeros(e))
    np.testing.assert_allclose(M, m_gen, rtol=0, atol=0)
    np.testing.assert_allclose(C, -jv, rtol=0, atol=1e-8 * np.max(np.abs(C)))
    np.testing.assert_allclose(K[:e, :e], -jx[:e, :e], rtol=0, atol=1e-9 * np.max(np.abs(K)))
    # the small rigid/coupling entries, each against its own scale
    np.testing.assert_allclose(K[:e, e], -jx[:e, e], rtol=0, atol=1e-6 * np.max(np.abs(K[:e, e])))
    np.testing.assert_allclose(K[e, :e], -jx[e, :e], rtol=0, atol=1e-6 * np.max(np.abs(K[e, :e])))
    assert K[e, e] == pytest.approx(-jx[e, e], rel=1e-6)
    # paper's structure: C has no q column, C_RE = eta S^T M E
    assert np.all(C[:, e] == 0.0)
    np.testing.assert_allclose(lin.C_RE, fb.params.eta * lin.M_ER)


def test_tangent_matches_finite_differences_in_motion(fb):
    rng = np.random.default_rng(3)
    q, qd, u, ud = _random_state(fb, rng)
    e = fb.n_elastic
    ct, kt = fb.tangent(q, qd, u, ud)
    jx, jv = _jacobians(fb, q, qd, u, ud)
    np.testing.assert_allclose(ct, -jv, rtol=0, atol=1e-8 * np.max(np.abs(ct)))
    np.testing.assert_allclose(kt[:, :e], -jx[:, :e], rtol=0, atol=1e-9 * np.max(np.abs(kt)))
    # q column neglects O(q') terms (documented): a few per mille at most
    assert np.max(np.abs(kt[:, e] + jx[:, e])) < 1e-3 * np.max(np.abs(jx[:, e]))


def test_condensed_rigid_stiffness_is_slope_of_holding_torque(fb):
    lin, h = fb.linearize(PAPER_Q_E), 1e-5
    slope = (fb.static_equilibrium(PAPER_Q_E + h)[1] - fb.static_equilibrium(PAPER_Q_E - h)[1]) / (2 * h)
    assert lin.K_RR_condensed == pytest.approx(slope, rel=1e-6)
    # close to the rigid linkage's d2 V_rig / dq2 (elastic sag changes it by a few %)
    z = np.zeros(fb.n_elastic)
    v = [fb.energy(PAPER_Q_E + k * 1e-4, 0.0, z, z) for k in (-1, 0, 1)]
    assert lin.K_RR_condensed == pytest.approx((v[0] - 2 * v[1] + v[2]) / 1e-8, rel=0.1)


@pytest.mark.parametrize("q", [0.0, PAPER_Q_E, 0.7])
def test_static_equilibrium_is_at_rest(fb, q):
    e = fb.n_elastic
    u_s, torque = fb.static_equilibrium(q)
    m_gen, f = fb.evaluate(q, 0.0, u_s, np.zeros(e))
    f[-1] += torque
    _, f_rigid = fb.evaluate(q, 0.0, np.zeros(e), np.zeros(e))
    assert np.max(np.abs(f)) < 1e-10 * np.max(np.abs(f_rigid))
    # no acceleration (scale g / L ~ 25 rad/s^2), hence the strain rate stays zero
    acc = np.linalg.solve(m_gen, f)
    assert np.max(np.abs(acc)) < 1e-8 * fb.params.gravity / fb.params.crank
    # a wrong equilibrium would ring: strain accel ~ static strain * omega_1^2
    omega_1 = fb.clamped_crank_frequencies(q, 1)[0]
    strain_acc = fb.strain_rows(q) @ acc[:e]
    assert np.max(np.abs(strain_acc)) < 1e-7 * np.max(np.abs(fb.strains(q, u_s))) * omega_1**2
    # holding torque = d V_rig / dq up to the small elastic correction
    h = 1e-6
    dv = (fb.energy(q + h, 0, np.zeros(e), np.zeros(e))
          - fb.energy(q - h, 0, np.zeros(e), np.zeros(e))) / (2 * h)
    assert -f_rigid[-1] == pytest.approx(dv, rel=1e-8)
    assert torque == pytest.approx(dv, rel=2e-2)


def _power_balance(model, seed, torque):
    """(dE/dt along the flow, power of damping + torque, scale)."""
    rng = np.random.default_rng(seed)
    q, qd, u, ud = _random_state(model, rng)
    e, p = model.n_elastic, model.params
    x, xd = np.r_[u, q], np.r_[ud, qd]
    _, f = model.evaluate(q, qd, u, ud)
    f[-1] += torque
    energy = lambda x, xd: model.energy(x[-1], xd[-1], x[:-1], xd[:-1])
    grad_x = np.empty(e + 1)
    for i in range(e + 1):
        h = 1e-6 if i == e else 1e-9
        d = np.zeros(e + 1)
        d[i] = h
        grad_x[i] = (energy(x + d, xd) - energy(x - d, xd)) / (2 * h)
    # T = 1/2 x'^T M_gen x', so d/dt via x'' gives x'^T M_gen x'' = x'^T (f + b torque)
    de_dt = grad_x @ xd + xd @ f
    M, K = model.nodal_matrices(q)
    S, _ = model.sensitivity(q)
    v = S * qd
    v[:e] += ud
    damping_force = -(p.eta * M[:, :e] + p.lam * K[:, :e]) @ ud
    power = damping_force @ v + torque * qd + model.geometric_damping_force(q, u, ud) @ ud
    return de_dt, power, np.abs(grad_x * xd).sum() + np.abs(xd * f).sum()


@pytest.mark.parametrize("seed", range(4))
def test_energy_is_conserved_pointwise_without_damping_gravity_torque(seed):
    model = FourBar(eta=0.0, lam=0.0, gravity=0.0)
    de_dt, power, scale = _power_balance(model, seed, 0.0)
    assert power == 0.0
    assert abs(de_dt) < 1e-9 * scale


@pytest.mark.parametrize("seed", range(4))
def test_energy_rate_equals_damping_and_motor_power(fb, seed):
    de_dt, power, scale = _power_balance(fb, seed, torque=0.7)
    assert abs(de_dt - power) < 1e-9 * scale


@pytest.mark.parametrize("geometric", [False, True])
def test_clamped_crank_frequencies_converge_under_refinement(geometric):
    meshes = [(1, 2, 2), (2, 4, 4), (4, 8, 8), (8, 16, 16)]
    freqs = np.array([FourBar(elements=m, geometric_stiffness=geometric).clamped_crank_frequencies(PAPER_Q_E, 6)
                      for m in meshes])
    if not geometric:
        # nested conforming meshes: Rayleigh-Ritz, frequencies never rise (the loaded structure's
        # stiffness depends on its mesh-dependent static deflection: no such bound, first mode +2e-3 rad/s)
        assert np.all(np.diff(freqs, axis=0) <= 1e-9 * freqs[:-1])
    changes = np.abs(np.diff(freqs, axis=0)) / freqs[1:]
    assert np.all(changes[-1] < 5e-3)
    assert np.all(changes.max(axis=1)[1:] < changes.max(axis=1)[:-1])


def test_geometric_stiffness_acts_through_the_axial_forces_alone():
    """Without gravity the structure at rest carries no axial force: the loaded and the linear model have the
    same modes. With gravity the links' axial forces lower the first mode at q = 0 by a few 1e-3 (a
    geometrically exact model of the same links, Exudyn ANCF, finds -0.23 %: benchmarks/bench_exudyn.py);
    the model is then stiffer or softer than the linear one mode by mode, not uniformly scaled."""
    kw = dict(elements=(2, 4, 8))
    free = [FourBar(gravity=0.0, geometric_stiffness=g, **kw).clamped_crank_frequencies(0.0, 4) for g in (True, False)]
    np.testing.assert_allclose(free[0], free[1], rtol=1e-13)
    loaded, linear = (FourBar(geometric_stiffness=g, **kw).clamped_crank_frequencies(0.0, 4) for g in (True, False))
    assert -5e-3 < loaded[0] / linear[0] - 1.0 < -1e-3
    assert np.any(loaded[1:] > linear[1:])


@pytest.mark.parametrize("q", [0.0, PAPER_Q_E])
def test_geometric_static_deflection_is_a_small_correction(q):
    """Newton's static deflection changes the linear one by ~1e-3 of itself (second-order strain), and its
    residual vanishes to rounding."""
    loaded, linear = FourBar(), FourBar(geometric_stiffness=False)
    u, torque = loaded.static_equilibrium(q)
    u0, torque0 = linear.static_equilibrium(q)
    change = np.abs(u - u0).max() / np.abs(u0).max()
    assert 1e-4 < change < 1e-2
    assert torque == pytest.approx(torque0, rel=1e-3)
    _, f = loaded.evaluate(q, 0.0, u, np.zeros_like(u))
    _, f0 = loaded.evaluate(q, 0.0, u0, np.zeros_like(u))
    assert np.abs(f[:-1]).max() < 1e-8 * np.abs(f0[:-1]).max()


def _imposed_bending(fb, link, kappa, q):
    """Elastic vector of a constant-curvature bend of one link (ERLS-compatible)."""
    p = fb.params
    L = (p.crank, p.coupler, p.follower)[link]
    phi = fb.kinematics(q).phi[link]
    normal = np.array([-np.sin(phi), np.cos(phi)])
    nodes = fb.layout.link_nodes[link]
    x = np.linspace(0.0, L, len(nodes))
    if link == 0:                       # clamped at A: v = k x^2 / 2
        v, th = kappa * x**2 / 2, kappa * x
    else:                               # ends held on the ERLS line: v = k x (x - L) / 2
        v, th = kappa * x * (x - L) / 2, kappa * (x - L / 2)
    b = np.zeros(fb.layout.n_full)
    for (ix, iy, it), vk, tk in zip(nodes, v, th):
        b[[ix, iy]] = vk * normal
        b[it] = tk
    return b[:fb.n_elastic]


@pytest.mark.parametrize("mesh", [(1, 2, 2), (3, 3, 5)])
@pytest.mark.parametrize("q", [0.0, 0.6])
def test_gauges_read_minus_half_thickness_times_curvature(mesh, q):
    fb = FourBar(elements=mesh, gauge_crank=0.37, gauge_follower=0.5, gauge_coupler=0.8)
    kappa = 0.02
    for gauge, link in ((0, 0), (1, 2), (2, 1)):
        strain = fb.strains(q, _imposed_bending(fb, link, kappa, q))
        expected = np.zeros(3)
        expected[gauge] = -fb.params.half_thickness * kappa
        np.testing.assert_allclose(strain, expected, atol=1e-15)


def test_gravity_sags_horizontal_crank_tension_on_top(fb):
    u_s, _ = fb.static_equilibrium(0.0)
    assert fb.strains(0.0, u_s)[0] > 0.0    # hogging near the root: +y face stretched


def test_dstrain_dq_is_derivative_of_rows_at_static_deflection(fb):
    lin, h = fb.linearize(PAPER_Q_E), 1e-6
    fd = (fb.strain_rows(PAPER_Q_E + h) - fb.strain_rows(PAPER_Q_E - h)) / (2 * h) @ lin.u_static
    np.testing.assert_allclose(lin.dstrain_dq, fd, atol=1e-9 * np.max(np.abs(lin.strain_static)))
    np.testing.assert_allclose(lin.strain_static, fb.strains(PAPER_Q_E, lin.u_static))


def test_payload_lowers_frequencies():
    base = FourBar().clamped_crank_frequencies(PAPER_Q_E, 3)
    loaded = FourBar(payload_mass=0.2).clamped_crank_frequencies(PAPER_Q_E, 3)
    assert np.all(loaded < base)


@pytest.mark.parametrize("field, value, match", [
    ("mass_B", -0.1, r"mass_B = -0.1 kg rejected: must be in \[0, inf\)"),
    ("EI", 0.0, r"EI = 0.0 N.m2 rejected: must be in \(0, inf\)"),
    ("gauge_crank", 1.5, r"gauge_crank = 1.5 rejected: must be in \[0, 1\]"),
    ("elements", (1, 0, 2), r"elements_coupler = 0 rejected: must be in \[1, 40\]"),
    ("elements", (1, True, 2), r"elements_coupler = True rejected: must be an integer"),
    ("elements", (1, 2), r"elements must have 3 entries"),
    ("density", float("nan"), "density = nan kg/m3 rejected: must be a finite number"),
])
def test_bad_parameters_are_named(field, value, match):
    with pytest.raises(ValueError, match=match):
        FourBar(**{field: value})
    with pytest.raises(ValueError, match=match):
        FourBarParams(**{field: value}).validate()


def test_unknown_override_is_rejected():
    with pytest.raises(ValueError, match="mass_X"):
        FourBar(mass_X=1.0)

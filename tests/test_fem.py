"""Frame elements against closed-form Euler-Bernoulli results."""

import numpy as np
import pytest
import scipy.linalg

from drc_fmu.mechanics import fem

L, EI, EA, RHO_A = 0.64, 20.16, 6.72e6, 0.2808     # follower-like steel bar
BETA_L_CF = np.array([1.875104069, 4.694091133, 7.854757438])


def _bending(n_el):
    """Straight beam restricted to the bending DOFs (v, theta) of every node."""
    K, M = fem.straight_beam(n_el, L, EA, EI, RHO_A)
    bend = np.array([i for i in range(K.shape[0]) if i % 3 != 0])
    return K[np.ix_(bend, bend)], M[np.ix_(bend, bend)]


def _freqs(K, M, keep, n=3):
    idx = np.asarray(keep)
    lam = scipy.linalg.eigh(K[np.ix_(idx, idx)], M[np.ix_(idx, idx)], eigvals_only=True)
    return np.sqrt(lam[:n])


def _errors(exact, freq_of_mesh, meshes):
    return [np.max(np.abs(freq_of_mesh(n) / exact - 1.0)) for n in meshes]


def test_clamped_free_bending_frequencies_converge():
    exact = BETA_L_CF**2 * np.sqrt(EI / (RHO_A * L**4))

    def freqs(n):
        K, M = _bending(n)
        return _freqs(K, M, range(2, K.shape[0]))        # clamp v, theta at x = 0

    errs = _errors(exact, freqs, [2, 4, 8, 16])
    assert all(b < a for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < 5e-3
    # consistent mass, conforming elements: Rayleigh-Ritz upper bounds
    assert np.all(freqs(4) >= exact * (1 - 1e-12))


def test_pinned_pinned_bending_frequencies_converge():
    exact = (np.arange(1, 4) * np.pi) ** 2 * np.sqrt(EI / (RHO_A * L**4))

    def freqs(n):
        K, M = _bending(n)
        last_v = 2 * n
        keep = [i for i in range(K.shape[0]) if i not in (0, last_v)]
        return _freqs(K, M, keep)

    errs = _errors(exact, freqs, [2, 4, 8, 16])
    assert all(b < a for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < 5e-3


def test_fixed_free_axial_frequency_converges():
    exact = np.pi / (2 * L) * np.sqrt(EA / RHO_A)

    def freq(n):
        K, M = fem.straight_beam(n, L, EA, EI, RHO_A)
        axial = np.arange(3, K.shape[0], 3)               # u of nodes 1..n
        return _freqs(K, M, axial, 1)[0]

    errs = [abs(freq(n) / exact - 1) for n in (2, 4, 8, 16, 32)]
    assert all(b < a for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < 5e-3


@pytest.mark.parametrize("n_el", [1, 2, 5])
def test_cantilever_under_own_weight_matches_beam_theory(n_el):
    g = 9.81
    K, M = _bending(n_el)
    field = np.zeros(K.shape[0])
    field[0::2] = -g                                       # uniform downward acceleration
    load = M @ field                                       # exact consistent load
    free = np.arange(2, K.shape[0])
    w = np.zeros(K.shape[0])
    w[free] = np.linalg.solve(K[np.ix_(free, free)], load[free])
    x = np.linspace(0.0, L, n_el + 1)
    q = RHO_A * g
    exact = -q * x**2 * (6 * L**2 - 4 * L * x + x**2) / (24 * EI)
    assert abs(w[-2] / (-q * L**4 / (8 * EI)) - 1) < 1e-10  # tip: w L^4 / (8 EI)
    # Hermite elements are nodally exact for polynomial loads
    np.testing.assert_allclose(w[0::2], exact, rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("phi", [0.0, 0.7, -2.2])
def test_mass_matrix_rigid_body_values(phi):
    le = 0.3
    M = fem.to_global(fem.frame_mass_local(RHO_A, le), phi)
    for direction in ([1, 0], [0, 1], [np.cos(1.1), np.sin(1.1)]):
        t = np.array([direction[0], direction[1], 0.0] * 2)
        assert t @ M @ t == pytest.approx(RHO_A * le, rel=1e-12)
    # unit rigid rotation about node 1: v = x theta in the local frame
    n = np.array([-np.sin(phi), np.cos(phi)])
    rot = np.concatenate([[0, 0, 1.0], le * n, [1.0]])
    assert rot @ M @ rot == pytest.approx(RHO_A * le**3 / 3, rel=1e-12)


@pytest.mark.parametrize("phi", [0.3, 2.5])
def test_stiffness_annihilates_rigid_motions_and_only_them(phi):
    le = 0.2
    K = fem.to_global(fem.frame_stiffness_local(EA, EI, le), phi)
    n = np.array([-np.sin(phi), np.cos(phi)])
    rigid = np.array([[1, 0, 0, 1, 0, 0], [0, 1, 0, 0, 1, 0],
                      np.concatenate([[0, 0, 1.0], le * n, [1.0]])])
    assert np.max(np.abs(K @ rigid.T)) < 1e-9 * np.max(np.abs(K))
    assert np.linalg.matrix_rank(K, tol=1e-8 * np.max(np.abs(K))) == 3


def test_trig2_coefficients_reproduce_rotated_matrix():
    m_loc = fem.frame_mass_local(RHO_A, 0.25)
    coef = fem.trig2_coefficients(lambda p: fem.to_global(m_loc, p))
    for phi in (0.123, 1.9, -2.7):
        rebuilt = np.tensordot(fem.trig2_basis(phi)[0], coef, axes=1)
        np.testing.assert_allclose(rebuilt, fem.to_global(m_loc, phi), atol=1e-14)


def test_hermite_curvature_exact_for_cubic():
    le = 0.3
    a, b = 2.0, -5.0                                     # v = a x^2 + b x^3
    dofs = np.array([0.0, 0.0, a * le**2 + b * le**3, 2 * a * le + 3 * b * le**2])
    for xi in (0.0, 0.3, 1.0):
        curv = fem.hermite_curvature_row(xi, le) @ dofs
        assert curv == pytest.approx(2 * a + 6 * b * xi * le, rel=1e-12)


def test_straight_beam_rejects_empty_mesh():
    with pytest.raises(ValueError, match="n_elements"):
        fem.straight_beam(0, L, EA, EI, RHO_A)


def _column(n_el):
    """Pinned-pinned column, bending DOFs: (K, G per unit axial force, M), the end deflections removed."""
    K, M = _bending(n_el)
    le = L / n_el
    G = np.zeros_like(K)
    for k in range(n_el):
        idx = slice(2 * k, 2 * k + 4)
        G[idx, idx] += fem.bending_geometric_local(le)
    keep = [i for i in range(K.shape[0]) if i not in (0, 2 * n_el)]
    sub = np.ix_(keep, keep)
    return K[sub], G[sub], M[sub]


def test_pinned_pinned_buckling_load_converges_to_euler():
    """K - P G singular at P = pi^2 EI / L^2 (Euler): the geometric matrix against independent theory."""
    euler = np.pi**2 * EI / L**2

    def buckling(n):
        K, G, _ = _column(n)
        return scipy.linalg.eigh(K, G, eigvals_only=True, subset_by_index=[0, 0])[0]

    errs = [abs(buckling(n) / euler - 1.0) for n in (1, 2, 4, 8, 16)]
    assert all(b < a for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < 5e-6, errs   # O(h^4): 3.3e-5 at 8 elements
    # conforming elements: the discrete buckling load bounds Euler's from above
    assert buckling(4) >= euler * (1.0 - 1e-12)


@pytest.mark.parametrize("load", [-2.0, -0.5, 0.3, 0.6, 0.9])
def test_first_bending_frequency_under_axial_load(load):
    """Pinned-pinned column under a compression P = load * P_cr (tension when negative): the first mode
    shape sin(pi x / L) is that of the unloaded beam, so w1^2(P) = w0^2 (1 - P / P_cr) exactly."""
    euler = np.pi**2 * EI / L**2
    w0 = np.pi**2 * np.sqrt(EI / (RHO_A * L**4))
    K, G, M = _column(16)
    P = load * euler
    w1 = np.sqrt(scipy.linalg.eigh(K - P * G, M, eigvals_only=True, subset_by_index=[0, 0])[0])
    exact = w0 * np.sqrt(1.0 - load)
    assert w1 == pytest.approx(exact, rel=2e-4 / (1.0 - load))
    # the frame element's 6 x 6 form carries the same matrix on its bending DOFs, none on the axial ones
    ke = fem.frame_geometric_local(P, L / 16)
    assert np.all(ke[[0, 3], :] == 0.0) and np.all(ke[:, [0, 3]] == 0.0)
    np.testing.assert_array_equal(ke[np.ix_([1, 2, 4, 5], [1, 2, 4, 5])], P * fem.bending_geometric_local(L / 16))

"""Curvature stiffening (`drc_fmu.mechanics.curvature`): the bending energy's w''^2 w'^2 term.

Its gradient and Hessian against finite differences of its energy (hypothesis-drawn meshes and states),
its place in the model's force and tangent (crank angle included), the energy it completes (the
inextensible beam's to fourth order in the slope), and what it is there for: the gravity-loaded first
mode of the clamped-crank linkage against Exudyn's geometrically exact cable (docs/data/bench_exudyn.json).
"""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drc_fmu.mechanics import fem
from drc_fmu.mechanics.curvature import GAUSS_POINTS, CurvatureStiffening, gauss_rule, hermite_derivatives
from drc_fmu.mechanics.fourbar import FourBar, FourBarParams
from drc_fmu.mechanics.kinematics import link_trig

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
MESHES = st.tuples(st.integers(1, 3), st.integers(1, 4), st.integers(1, 5))
RECORD = Path(__file__).resolve().parents[1] / "docs" / "data" / "bench_exudyn.json"


def _term(model: FourBar) -> CurvatureStiffening:
    p = model.params
    lay = model.layout
    return CurvatureStiffening(lay.link_nodes, (p.crank, p.coupler, p.follower), p.EI, lay.n_full, lay.n_free)


def _x_gradient(model, term, q, u):
    """(dV_C/du, dV_C/dq) through the link angles phi(q)."""
    c1, s1, c2, s2, c3, s3, w2, w3 = link_trig(q, *model._geom)[:8]
    gu, dphi = term.gradient((c1, c2, c3), (s1, s2, s3), u)
    return np.append(gu, dphi @ np.array([1.0, w2, w3]))


def _energy(model, term, q, u):
    c1, s1, c2, s2, c3, s3 = link_trig(q, *model._geom)[:6]
    return term.energy((c1, c2, c3), (s1, s2, s3), u)


@SETTINGS
@given(mesh=MESHES, seed=st.integers(0, 2**32 - 1), q=st.floats(-0.5, 1.2), scale=st.floats(-3.0, -1.0))
def test_gradient_is_the_derivative_of_the_energy(mesh, seed, q, scale):
    """dV_C/du and dV_C/dq (central differences of V_C, relative step 1e-5: error ~1e-10 of the gradient)."""
    model = FourBar(elements=mesh)
    term = _term(model)
    rng = np.random.default_rng(seed)
    u = rng.normal(size=model.n_elastic) * 10.0**scale
    grad = _x_gradient(model, term, q, u)
    x = np.append(u, q)
    fd = np.empty_like(x)
    for i in range(x.size):
        h = 1e-5 * max(abs(x[i]), 10.0**scale)
        up, dn = x.copy(), x.copy()
        up[i] += h
        dn[i] -= h
        fd[i] = (_energy(model, term, up[-1], up[:-1]) - _energy(model, term, dn[-1], dn[:-1])) / (2 * h)
    assert np.abs(grad - fd).max() <= 1e-6 * np.abs(grad).max()


@SETTINGS
@given(mesh=MESHES, seed=st.integers(0, 2**32 - 1), q=st.floats(-0.5, 1.2), scale=st.floats(-3.0, -1.0))
def test_tangent_term_is_the_derivative_of_the_force_term(mesh, seed, q, scale):
    """The model's K_t gains exactly the term's Hessian in x = [u; q] (central differences of its gradient),
    its f exactly minus its gradient, and nothing else changes (C_t, M_gen)."""
    on = FourBar(elements=mesh)
    off = FourBar(elements=mesh, curvature_stiffening=False)
    term = _term(on)
    rng = np.random.default_rng(seed)
    e = on.n_elastic
    u, ud, qd = rng.normal(size=e) * 10.0**scale, rng.normal(size=e) * 0.1, rng.normal()
    x = np.append(u, q)
    fd = np.empty((e + 1, e + 1))
    for i in range(e + 1):
        h = 1e-6 * max(abs(x[i]), 10.0**scale)
        up, dn = x.copy(), x.copy()
        up[i] += h
        dn[i] -= h
        fd[:, i] = (_x_gradient(on, term, up[-1], up[:-1]) - _x_gradient(on, term, dn[-1], dn[:-1])) / (2 * h)
    (c1, k1), (c0, k0) = on.tangent(q, qd, u, ud), off.tangent(q, qd, u, ud)
    hess = k1 - k0
    assert np.abs(hess - fd).max() <= 1e-6 * np.abs(hess).max()
    assert np.abs(hess - hess.T).max() <= 1e-12 * np.abs(hess).max()
    assert np.array_equal(c1, c0)
    (m1, f1), (m0, f0) = on.evaluate(q, qd, u, ud), off.evaluate(q, qd, u, ud)
    grad = _x_gradient(on, term, q, u)
    assert np.abs((f0 - f1) - grad).max() <= 1e-9 * np.abs(grad).max() + 1e-13 * np.abs(f0).max()
    assert np.array_equal(m1, m0)


def test_model_energy_includes_the_term():
    on, off = FourBar(), FourBar(curvature_stiffening=False)
    rng = np.random.default_rng(3)
    u, ud = rng.normal(size=on.n_elastic) * 1e-2, rng.normal(size=on.n_elastic)
    q, qd = 0.3, 1.1
    added = _energy(on, _term(on), q, u)
    assert added > 0.0
    assert on.energy(q, qd, u, ud) - off.energy(q, qd, u, ud) == pytest.approx(added, rel=1e-9)


def _single_element_energies(amplitude: float, length: float = 0.2, ei: float = 20.16):
    """Bending energy of one element with the Hermite shape ``amplitude * (0, 1, 0.25, -0.5)`` (w1 = 0 m,
    slopes ``amplitude`` and ``-amplitude / 2`` at its ends): linear (K_b), linear + V_C (the model), and
    the inextensible beam's exact EI/2 int theta'^2 dx, theta = asin(w') (64-point Gauss on its
    non-polynomial integrand)."""
    W = amplitude * np.array([0.0, 1.0, 0.25 * length, -0.5])
    d = np.zeros(6)
    d[[1, 2, 4, 5]] = W
    linear = 0.5 * d @ fem.frame_stiffness_local(1.0, ei, length) @ d
    nodes = [np.arange(6).reshape(2, 3)]
    term = CurvatureStiffening(nodes, (length,), ei, 6, 6)
    model = linear + term.energy((1.0,), (0.0,), d)
    x, w = np.polynomial.legendre.leggauss(64)
    d1, d2 = hermite_derivatives(length, 0.5 * (x + 1.0))
    w1, w2 = d1 @ W, d2 @ W
    exact = 0.5 * ei * length * np.sum(0.5 * w * w2**2 / (1.0 - w1**2))
    return linear, model, exact, np.abs(w1).max()


def test_energy_is_the_inextensible_beams_to_fourth_order_in_the_slope():
    """Slopes up to 0.4 rad: the linear energy's error falls as slope^2, the model's as slope^4 (relative)."""
    errors = []
    for amplitude in (0.4, 0.2, 0.1):
        linear, model, exact, slope = _single_element_energies(amplitude)
        errors.append(((exact - linear) / exact, (exact - model) / exact, slope))
    for (lin_a, mod_a, _), (lin_b, mod_b, _) in zip(errors, errors[1:]):
        assert 3.8 < lin_a / lin_b < 4.2           # halving the slope: error / 4
        assert 14.0 < mod_a / mod_b < 18.0         # ... / 16: the w'^2 term is the exact one
    for lin, mod, slope in errors:
        assert 0.0 < mod < 2.0 * slope**4 and lin > 0.2 * slope**2


def test_quadrature_is_exact_for_the_degree_six_integrands():
    """`GAUSS_POINTS` points integrate w''^2 w'^2 exactly: the energy of a random element equals a 16-point rule's."""
    assert GAUSS_POINTS == 4
    rng = np.random.default_rng(0)
    W, length = rng.normal(size=4), 0.3
    x, w = gauss_rule()
    xf, wf = np.polynomial.legendre.leggauss(16)
    values = []
    for xi, wi in ((x, w), (0.5 * (xf + 1.0), 0.5 * wf)):
        d1, d2 = hermite_derivatives(length, xi)
        values.append(np.sum(wi * (d2 @ W) ** 2 * (d1 @ W) ** 2))
    assert values[0] == pytest.approx(values[1], rel=1e-13)


def test_loaded_first_mode_is_exudyns():
    """The clamped-crank first mode at q = 0 about the gravity-loaded static state, mesh (6, 8, 21) and the
    benchmark's parameters (eta = 0, inertia_D = 0), against Exudyn's cable (16 elements per link) in the
    record: within 2e-5 with the term (the record's rounding is 1e-5), 1.7e-4 soft without (~ g^2)."""
    record = json.loads(RECORD.read_text(encoding="utf-8"))["reference"]["first_modes_rad_s"]
    exudyn = record["exudyn_gravity_loaded"][0]
    params = FourBarParams(eta=0.0, inertia_D=0.0, elements=(6, 8, 21))
    on = FourBar(params=params).clamped_crank_frequencies(0.0, 1)[0]
    off = FourBar(params=dataclasses.replace(params, curvature_stiffening=False)).clamped_crank_frequencies(0.0, 1)[0]
    assert abs(on / exudyn - 1.0) < 2e-5
    assert off / exudyn - 1.0 < -1.4e-4
    # the term is ~ g^2: without gravity the two models' modes are the same
    free = [FourBar(params=dataclasses.replace(params, gravity=0.0, curvature_stiffening=flag))
            .clamped_crank_frequencies(0.0, 1)[0] for flag in (True, False)]
    assert free[0] == pytest.approx(free[1], rel=1e-12)


@pytest.mark.parametrize("geometric", [True, False])
def test_static_equilibrium_includes_the_term(geometric):
    """f_u = 0 at the static state of the model with the term (either geometric stiffness setting), and the
    holding torque balances f_q; the term moves the static crank strain by ~1e-4 of it (measured -1.1e-4
    at q = 0, -8e-5 at 0.7)."""
    model = FourBar(geometric_stiffness=geometric)
    for q in (0.0, 0.35, 0.7):
        u, torque = model.static_equilibrium(q)
        _, f = model.evaluate(q, 0.0, u, np.zeros_like(u))
        _, kt = model.tangent(q, 0.0, u, np.zeros_like(u))
        assert np.abs(f[:-1]).max() <= 1e-9 * np.abs(kt[:-1, :-1] @ u).max()
        assert abs(f[-1] + torque) <= 1e-9 * abs(torque)
        off = FourBar(geometric_stiffness=geometric, curvature_stiffening=False)
        s_on, s_off = model.strains(q, u)[0], off.strains(q, off.static_equilibrium(q)[0])[0]
        assert 1e-7 < abs(s_on / s_off - 1.0) < 1e-3

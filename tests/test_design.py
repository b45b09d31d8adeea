"""DRC design: stored model data, gain sets, and the damping sign rule in closed loop."""


import numpy as np
import pytest
from scipy.integrate import solve_ivp

from drc_fmu.control.design import (GAIN_SCALE, PAPER_GAINS, added_damping_ratio, fmu_start_values,
                            gain_scale_for, linearized_model_data, load_model_data, parameter_set)
from drc_fmu.control.drc import DelayedReferenceControl


@pytest.fixture(scope="module")
def live():
    return linearized_model_data()


def test_stored_data_matches_the_current_four_bar_model(live):
    stored = load_model_data()
    np.testing.assert_allclose(stored["M_ER"], live["M_ER"], rtol=1e-9, atol=1e-15)
    assert stored["gain_signs"] == live["gain_signs"]
    assert stored["omega_1"] == pytest.approx(live["omega_1"], rel=1e-9)


def test_parameter_sets_keep_the_paper_ratios_and_constants():
    sets = {name: parameter_set(name) for name in PAPER_GAINS}
    for name, p in sets.items():
        assert p.I_cut == 0.15 and p.psi == 1e-4 and np.all(p.Omega == 1.0)
        assert abs(p.k_crank) == abs(p.k_follower) == pytest.approx(GAIN_SCALE * PAPER_GAINS[name])
        np.testing.assert_allclose(p.g, p.M_ER / np.linalg.norm(p.M_ER))
        assert not p.errors()
    assert sets["a"].k_crank / sets["c"].k_crank == pytest.approx(1.6)
    assert sets["b"].k_crank / sets["c"].k_crank == pytest.approx(1.25)
    values = fmu_start_values(sets["b"])
    assert {"M_ER[1]", "M_ER[15]", "g[15]", "Omega[15]", "k_crank", "profile"} <= set(values)
    assert "M_ER[16]" not in values


def test_added_damping_matches_table_2_at_the_modal_scale_and_grows_linearly_with_gain():
    data = load_model_data()
    modal_scale = gain_scale_for(data)          # "b" adds zeta 0.03, as Table 2 implies
    assert modal_scale == pytest.approx(0.12, rel=0.05)   # the value the design docstring quotes
    p = parameter_set("b", data, gain_scale=modal_scale)
    assert added_damping_ratio(data, p.k_crank, p.k_follower) == pytest.approx(0.03, rel=1e-9)
    p = parameter_set("b")
    assert added_damping_ratio(data, p.k_crank, p.k_follower) == pytest.approx(0.03 * GAIN_SCALE / modal_scale)


def _residual_vibration(k_sign, data, gain_scale=GAIN_SCALE):
    """Mode 1 of the linkage under ideal tracking of q_plan(t - tau), DRC in the loop.

    Continuous time, independent of the controller's discretization:
    eta'' + 2 zeta w eta' + w^2 eta = -(phi^T M_ER) q'',  q = q_plan(l),  l = t - tau,
    q'' = alpha(l) l'^2 - beta(l) tau'',  tau' = -I_cut tau - K(beta) eps,  eps = C phi eta.
    """
    p = parameter_set("b", data, gain_scale=gain_scale)
    p.k_crank *= k_sign
    p.k_follower *= k_sign
    c = DelayedReferenceControl(p)
    law, w, pm, cphi = c.motion, data["omega_1"], data["phi1_M_ER"], np.array(data["C_phi1"])
    zeta = 1.0 / (2 * w) + 4.5e-5 * w / 2
    a = np.array([c.a_crank, c.a_follower])

    def rhs(t, y):
        eta, deta, tau = y
        l = t - tau
        _, beta, alpha = (float(x) for x in law.evaluate(l))
        K = beta * a / (beta * beta * c.m2 + c.psi)
        dK = alpha * a * (c.psi - beta * beta * c.m2) / (beta * beta * c.m2 + c.psi) ** 2
        eps, deps = cphi * eta, cphi * deta
        dtau = -c.I_cut * tau - K @ eps
        # tau'' = -I_cut tau' - dK/dbeta alpha l' eps - K eps'   (dK holds alpha already)
        dl = 1.0 - dtau
        # no algebraic loop: tau'' and q'' need eta and eta' only, not eta''
        ddtau = -c.I_cut * dtau - (dK @ eps) * dl - K @ deps
        qdd = alpha * dl * dl - beta * ddtau
        return [deta, -2 * zeta * w * deta - w * w * eta - pm * qdd, dtau]

    t_end = 2.5
    sol = solve_ivp(rhs, (0.0, t_end), [0.0, 0.0, 0.0], max_step=5e-4, rtol=1e-8, atol=1e-12,
                    dense_output=True)
    t = np.linspace(1.4, t_end, 2000)
    return np.max(np.abs(cphi[0] * sol.sol(t)[0]))


def test_sign_rule_makes_the_drc_damp_the_first_mode():
    data = load_model_data()
    free = _residual_vibration(0.0, data)
    damped = _residual_vibration(1.0, data)
    anti = _residual_vibration(-1.0, data)
    assert damped < 0.8 * free < 0.8 * anti, (damped, free, anti)

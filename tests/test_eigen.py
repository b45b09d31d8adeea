"""The eigenvalue report's closed loop comes from linear blocks connected by the paper's wiring
(`drc_cosim.linear.connect`); it equals the matrix built by hand from the plant's state layout."""

from __future__ import annotations

import numpy as np
import pytest

from drc_fmu.paper import eigen


def hand_built(lin, gains, K, beta, I_cut, feedforward=True):
    """The closed-loop matrix written out on the plant's state [dx, dx', I, T] plus tau (the oracle)."""
    from drc_fmu.plant.servo import closed_loop_matrix

    a_s = closed_loop_matrix(lin, gains)
    m = a_s.shape[0]
    n = lin.M_EE.shape[0] + 1
    b_e = np.zeros(m)
    b_e[2 * n] = gains.Kpv / gains.Tiv
    b_e[-1] = gains.Kpv / gains.T_current
    strain = np.asarray(lin.strain_output())[:2]
    tau_row = np.zeros(m + 1)
    tau_row[:n] = -np.asarray(K, dtype=float) @ strain
    tau_row[m] = -I_cut
    a = np.zeros((m + 1, m + 1))
    a[:m, :m] = a_s
    a[:m, m] += b_e * gains.Kpp * (-beta)
    if feedforward and gains.feedforward:
        a[:m] += np.outer(b_e, -beta * tau_row)
    a[m] = tau_row
    return a


@pytest.fixture(scope="module")
def lin_gains():
    from drc_fmu.mechanics.fourbar import FourBar
    from drc_fmu.plant.servo import ServoGains

    return FourBar().linearize(), ServoGains()


@pytest.mark.parametrize("controller", ["a", "b", "c"])
@pytest.mark.parametrize("feedforward", [True, False])
def test_connected_blocks_equal_the_hand_built_closed_loop(lin_gains, controller, feedforward):
    from drc_fmu.control.design import parameter_set
    from drc_fmu.control.drc import DelayedReferenceControl

    lin, gains = lin_gains
    params = parameter_set(controller)
    beta = float(params.motion_law().peak_velocity)
    K = np.asarray(DelayedReferenceControl(params).gain(beta), dtype=float)
    cl = eigen.closed_loop(lin, gains, K, beta, params.I_cut, feedforward)
    oracle = hand_built(lin, gains, K, beta, params.I_cut, feedforward)
    assert cl.states[-1] == "DRC.tau" and cl.A.shape == oracle.shape
    # entries agree to round-off (the products are associated differently)
    assert np.abs(cl.A - oracle).max() <= 1e-15 * np.abs(oracle).max()
    got, want = eigen.sorted_eigenvalues(cl.A), eigen.sorted_eigenvalues(oracle)
    # observed 6e-10 relative on the worst-conditioned pole (the matrix spans 1e-3 .. 1.5e10)
    np.testing.assert_allclose(got, want, rtol=1e-8)
    assert got.real.max() < 0.0


def test_the_report_prints_todays_numbers(lin_gains, monkeypatch):
    """The report through connect prints exactly what the hand-built matrix prints."""
    new = eigen.eigen_report()
    monkeypatch.setattr(eigen, "drc_closed_loop_matrix", hand_built)
    old = eigen.eigen_report()
    assert new == old
    assert "| DRC b | yes |" in new and "| inner loop alone | yes |" in new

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


def hand_built_filtered(lin, gains, K, beta, I_cut):
    """The same loop with the feed-forward filtered as the servo runs it: omega_ff = (q_ref - xi) / T_ff,
    xi' = (q_ref - xi) / T_ff; state [dx, dx', I, T, xi, tau] (the oracle of the filtered report)."""
    from drc_fmu.plant.servo import closed_loop_matrix

    a_s = closed_loop_matrix(lin, gains)
    m = a_s.shape[0]
    n = lin.M_EE.shape[0] + 1
    b_e = np.zeros(m)
    b_e[2 * n] = gains.Kpv / gains.Tiv
    b_e[-1] = gains.Kpv / gains.T_current
    strain = np.asarray(lin.strain_output())[:2]
    a = np.zeros((m + 2, m + 2))
    xi, tau = m, m + 1
    a[:m, :m] = a_s
    a[:m, tau] += b_e * (gains.Kpp + 1.0 / gains.T_ff) * (-beta)   # r = -beta tau through Kpp and the filter
    a[:m, xi] -= b_e / gains.T_ff
    a[xi, xi] = -1.0 / gains.T_ff
    a[xi, tau] = -beta / gains.T_ff
    a[tau, :n] = -np.asarray(K, dtype=float) @ strain
    a[tau, tau] = -I_cut
    return a


def test_the_plants_own_block_gives_the_filtered_loop_and_tends_to_the_ideal_one(lin_gains):
    """`Plant.linear_block` + the DRC on the paper's wiring equals the hand-built filtered loop; as T_ff -> 0
    its slow poles tend to those of the ideal feed-forward."""
    from dataclasses import replace

    from drc_fmu.control.design import parameter_set
    from drc_fmu.control.drc import DelayedReferenceControl
    from drc_fmu.mechanics.fourbar_params import PAPER_Q_E
    from drc_fmu.plant.model import Plant

    lin, gains = lin_gains
    params = parameter_set("b")
    beta = float(params.motion_law().peak_velocity)
    K = np.asarray(DelayedReferenceControl(params).gain(beta), dtype=float)
    plant = Plant()
    cl = eigen.filtered_closed_loop(plant, PAPER_Q_E, K, beta, params.I_cut)
    got = eigen.sorted_eigenvalues(cl.A)
    np.testing.assert_allclose(got, eigen.sorted_eigenvalues(hand_built_filtered(lin, gains, K, beta, params.I_cut)),
                               rtol=1e-8)
    first = got[(got.imag > 40) & (got.imag < 50)]
    assert first.size == 1 and -8.2 < first[0].real < -8.1          # -8.12 +- 45.1i with the 2 ms filter
    fast = replace(gains, T_ff=1e-7)
    slow = lambda e: e[np.abs(e) < 1e3]                              # noqa: E731 - the poles the report lists
    ideal = slow(eigen.sorted_eigenvalues(hand_built(lin, gains, K, beta, params.I_cut)))
    near = slow(eigen.sorted_eigenvalues(hand_built_filtered(lin, fast, K, beta, params.I_cut)))
    np.testing.assert_allclose(near, ideal, rtol=1e-4)
    report = eigen.eigen_report(feedforward_filter=True)
    assert "velocity feed-forward filtered (T_ff = 0.002 s)" in report and "-8.1188 ± 45.068i" in report

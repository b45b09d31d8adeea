"""The plant FMU tested the way a user's CI would: fmpy and the .fmu file, nothing of this project.

Five tests, each simulating ``FlexibleFourBar.fmu`` with ``fmpy.simulate_fmu`` on the ``.fmu``
path, all in ONE pytest process: FMPy unzips the FMU into a new temporary folder on every call,
loads its binary, frees the instance and deletes the folder. Nothing here frees, unzips or exits
in a special way. ``tests/test_plant_fmu.py`` runs this file as ``python -m pytest
tests/user_style`` and checks that its five tests pass and the process exits 0.

The FMU: ``$DRC_PLANT_FMU`` if set (CI points it at a fresh build), else ``fmus/FlexibleFourBar.fmu``
of the checkout (``drc-cosim build``).
"""

import os
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException

FMU = os.environ.get("DRC_PLANT_FMU") or str(Path(__file__).resolve().parents[2] / "fmus" / "FlexibleFourBar.fmu")
STEP = 1e-3


def ramp(t_end, q_end, stop):
    """An input table for fmpy: q_ref from 0 to q_end over [0.1, t_end] s, then held."""
    table = np.array([(0.0, 0.0), (0.1, 0.0), (t_end, q_end), (stop, q_end)],
                     dtype=[("time", float), ("q_ref", float)])
    return table


def test_at_rest_the_linkage_stays_at_its_initial_angle():
    result = simulate_fmu(FMU, stop_time=0.5, step_size=STEP, output_interval=STEP)
    assert len(result) == 501
    assert np.all(np.isfinite(result["q"]))
    assert np.ptp(result["q"]) < 1e-6          # the initial state is the static equilibrium
    assert abs(result["strain_crank"][-1]) > 0  # gravity bends the links


def test_the_crank_follows_a_reference_ramp():
    result = simulate_fmu(FMU, stop_time=1.0, step_size=STEP, output_interval=STEP,
                          input=ramp(0.4, 0.1, 1.0))
    assert result["q"][-1] == pytest.approx(0.1, abs=2e-3)
    assert np.max(np.abs(result["strain_crank"])) > abs(result["strain_crank"][0])  # the move excites the links


def test_a_payload_bends_the_crank_more():
    # the payload hangs at the pin C: coupler and follower carry it axially (pinned at both ends),
    # so it is the crank, held by the servo, that bends more
    light = simulate_fmu(FMU, stop_time=0.2, step_size=STEP, output_interval=STEP)
    heavy = simulate_fmu(FMU, stop_time=0.2, step_size=STEP, output_interval=STEP,
                         start_values={"payload_mass": 0.5})
    assert abs(heavy["strain_crank"][-1]) > 1.5 * abs(light["strain_crank"][-1])
    assert abs(heavy["motor_torque"][-1]) > abs(light["motor_torque"][-1])


def test_the_same_fmu_path_gives_the_same_result_every_time():
    runs = [simulate_fmu(FMU, stop_time=0.3, step_size=STEP, output_interval=STEP,
                         input=ramp(0.25, 0.05, 0.3)) for _ in range(3)]
    for other in runs[1:]:
        np.testing.assert_array_equal(other["q"], runs[0]["q"])
        np.testing.assert_array_equal(other["strain_crank"], runs[0]["strain_crank"])


def test_a_nan_reference_stops_the_run_with_fmi2error():
    table = ramp(0.1, 0.0, 0.2)
    table["q_ref"][2:] = np.nan
    messages = []

    def logger(component, instance, status, category, message):
        messages.append(message.decode())

    with pytest.raises(FMICallException) as failure:
        simulate_fmu(FMU, stop_time=0.2, step_size=STEP, output_interval=STEP, input=table, logger=logger)
    assert failure.value.status == 3                       # fmi2Error: the instance can be reset
    assert failure.value.function == "fmi2SetReal"
    assert any("q_ref = nan rejected" in m for m in messages), messages

"""Parameter sweep: the requirements hold for every payload the linkage may carry."""

import pytest

from drc_cosim.testing import assert_peak_below, assert_settles

PAYLOADS = [0.0, 0.1, 0.2]  # payload mass at the follower tip [kg]


def with_payload(mass: float) -> dict:
    return {"components": {"plant": {"start": {"payload_mass": mass}}}}


@pytest.mark.parametrize("payload", PAYLOADS)
def test_limits_hold_for_every_payload(cosim_run, payload):
    run = cosim_run("scenario.toml", with_payload(payload))
    assert_peak_below(run, "plant.strain_crank", 400, unit="µε")
    move = run.scenario["components"]["controller"]["start"]
    assert_settles(run, "plant.q", move["q_end"], 1e-3, within=0.9, t_from=move["t_start"])


def test_crank_strain_grows_with_the_payload(cosim_run):
    # the same runs as above (cached for the session): a heavier tip bends the crank more
    peaks = [abs(cosim_run("scenario.toml", with_payload(m))["plant.strain_crank"]).max() for m in PAYLOADS]
    assert peaks == sorted(peaks), peaks

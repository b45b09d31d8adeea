"""Reference test: a change to a controller or plant FMU must not change the closed-loop
response beyond the FMI cross-check tolerance band.

Record the reference once and commit the folder (re-record when a change is intended)::

    drc-cosim reference record examples/ci/scenario.toml -o examples/ci/reference
"""

from drc_cosim.testing import assert_within_reference

SIGNALS = ["plant.q", "plant.strain_follower", "controller.tau"]


def test_closed_loop_stays_in_the_reference_band(cosim_run, cosim_reference):
    run = cosim_run("scenario.toml")
    assert_within_reference(run, cosim_reference("reference"), SIGNALS)

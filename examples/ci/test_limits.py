"""Limit tests: the closed loop meets its requirements.

Run with ``pytest examples/ci`` (the drc-cosim pytest plugin comes with the package);
``--cosim-master=libcosim`` runs the same tests on libcosim, ``--cosim-fmu-dir DIR`` takes
the FMUs from DIR.
"""

from drc_cosim.testing import assert_peak_below, assert_settles

SCENARIO = "scenario.toml"  # next to this file


def test_follower_strain_stays_under_25_microstrain(cosim_run):
    run = cosim_run(SCENARIO)  # run once per session, shared with the other tests
    assert_peak_below(run, "plant.strain_follower", 25, unit="µε")


def test_crank_settles_within_0_8_s_of_the_motion_start(cosim_run):
    run = cosim_run(SCENARIO)
    move = run.scenario["components"]["controller"]["start"]  # the resolved preset: where the move goes and when
    assert_settles(run, "plant.q", move["q_end"], 1e-3, within=0.8, t_from=move["t_start"])  # band 1 mrad

"""drc-cosim's co-simulation package: run FMU scenarios, measure them, test them in CI.

The public API (everything else in ``cosim`` is internal and may change):

``run(scenario, overrides=None, *, assignments=(), output=None, fmu_dir=None, master="fmpy", ...)``
    Run a scenario -- a TOML file, the name of a bundled one (``"paper_b"``) or a table
    (a dict with the keys of a file) -- with overrides, and get a :class:`Run`: every
    recorded signal by name as a numpy array (``run["plant.q"]``, ``run.time``,
    ``run.signals``), whether it completed and where it stopped, the resolved scenario.
    With ``output=`` the CSV and status JSON stream into that folder as the run goes.
``Run``, ``Failure``, ``CosimError``
    The results object, where a run stopped, the error raised for bad input.
``read_results(path)``
    A results CSV written by a run (or a reference) as :class:`Results` (same access).
``metrics``
    The metrics of :mod:`cosim.metrics` (``peak_abs``, ``rms``, ``rise_time``,
    ``settling_time``, ``settle_instant``, ``residual_peak``, ``dynamic_strain``, ...),
    functions of numpy arrays: ``metrics.rise_time(run.time, run["plant.q"], q_start, q_end)``.
``record_reference(scenario, folder, ...)``, ``compare_reference(run, folder, ...)``
    Keep a run as a reference; compare a run with it in FMPy's cross-check tolerance band
    (:mod:`cosim.reference`).
:mod:`cosim.testing`
    Assertion helpers (``assert_peak_below``, ``assert_settles``, ``assert_within_reference``);
    the pytest plugin (:mod:`cosim.pytest_plugin`) provides fixtures and options.

Example::

    import cosim

    run = cosim.run("paper_b", {"stop_time": 2.0})
    peak = cosim.metrics.peak_abs(run["plant.strain_follower"])      # [1]
    t_peak = run.time[abs(run["plant.strain_follower"]).argmax()]     # [s]
    move = run.scenario["components"]["DRC"]["start"]                 # the resolved preset
    rise = cosim.metrics.rise_time(run.time, run["plant.q"], move["q_start"], move["q_end"])  # [s]
"""

from . import metrics
from .api import Failure, Run, run
from .errors import CosimError
from .reference import compare as compare_reference
from .reference import record as record_reference
from .results import Results
from .results import read_csv as read_results

__all__ = ["run", "Run", "Failure", "CosimError", "Results", "read_results", "metrics", "record_reference",
           "compare_reference"]

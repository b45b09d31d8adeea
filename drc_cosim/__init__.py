"""drc-cosim's co-simulation package: run FMU scenarios, measure them, test them in CI.

The public API (everything else in ``drc_cosim`` is internal and may change):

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
    The metrics of :mod:`drc_cosim.metrics` (``peak_abs``, ``rms``, ``rise_time``,
    ``settling_time``, ``settle_instant``, ``residual_peak``, ``dynamic_strain``, ...),
    functions of numpy arrays: ``metrics.rise_time(run.time, run["plant.q"], q_start, q_end)``.
``record_reference(scenario, folder, ...)``, ``compare_reference(run, folder, ...)``
    Keep a run as a reference; compare a run with it in FMPy's cross-check tolerance band
    (:mod:`drc_cosim.reference`).
:mod:`drc_cosim.testing`
    Assertion helpers (``assert_peak_below``, ``assert_settles``, ``assert_within_reference``);
    the pytest plugin (:mod:`drc_cosim.pytest_plugin`) provides fixtures and options.

Example::

    import drc_cosim

    run = drc_cosim.run("paper_b", {"stop_time": 2.0})
    peak = drc_cosim.metrics.peak_abs(run["plant.strain_follower"])      # [1]
    t_peak = run.time[abs(run["plant.strain_follower"]).argmax()]     # [s]
    move = run.scenario["components"]["DRC"]["start"]                 # the resolved preset
    rise = drc_cosim.metrics.rise_time(run.time, run["plant.q"], move["q_start"], move["q_end"])  # [s]
"""

import importlib

# name -> (module, attribute); imported on first use (PEP 562), so that ``import drc_cosim`` -- and
# the pytest plugin, which every pytest session of an environment with drc-cosim loads -- stays cheap
_EXPORTS = {
    "run": ("api", "run"), "Run": ("api", "Run"), "Failure": ("experiment", "Failure"),
    "CosimError": ("errors", "CosimError"), "Results": ("results", "Results"),
    "read_results": ("results", "read_csv"), "metrics": ("metrics", None),
    "record_reference": ("reference", "record"), "compare_reference": ("reference", "compare"),
}
__all__ = list(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'cosim' has no attribute {name!r}")
    module, attribute = _EXPORTS[name]
    value = importlib.import_module(f"{__name__}.{module}")
    return value if attribute is None else getattr(value, attribute)


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])

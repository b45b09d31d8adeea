"""``drc-cosim tune``: DRC parameters for a stated objective on the nominal model.

Objective (the default, and what the shipped preset ``tuned`` was made with): the least
*peak dynamic strain*, as the worse of the two gauges relative to the inner loop alone,

    J = max(peak_crank / peak_crank(inner), peak_follower / peak_follower(inner)),

subject to added time <= ``--budget`` (default 0.15 s: arrival in the 1 mrad band minus the
planned end) and peak tau <= ``--max-tau`` (0.5 s), on the nominal plant, the paper's move.
``--objective residual`` minimizes the common-window residual (same normalization) instead.

Search (deterministic: a fixed grid, then a fixed pattern search, no random numbers):
1. a grid over gain_scale x psi x I_cut x gauge_ratio (`GRID`), every point a Dask task;
2. from the best feasible point, a pattern search in log coordinates: each round tries every
   parameter x/÷ the step factor, moves to the best improvement, halves the log step when none
   improves; `ROUNDS` rounds.
The result is written as a preset ``<name>.json`` in the user's preset folder (`drc_fmu.control.presets`)
(``{"base": "b", "gain_scale": ..., "psi": ..., "I_cut": ..., "k_follower": ...}``: the
arguments of `drc_fmu.control.design.parameter_set`), which ``drc-cosim run``/``paper``
scenarios (``preset = "<name>"``) and the DRC FMU builds accept.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

from .methods import follower_gain, paper_move
from .runner import GAUGES, finite

GRID = {"gain_scale": (0.24, 0.48, 0.72, 0.96, 1.2, 1.5),
        "psi": (1e-4, 3e-4, 1e-3, 3e-3, 1e-2),
        "I_cut": (0.15, 1.0, 3.0),
        "gauge_ratio": (0.5, 1.0, 2.0)}
GRIDS = {"full": GRID, "quick": {k: (v[len(v) // 2],) for k, v in GRID.items()}}
"""Named grids: ``full`` (the default, what the shipped preset was made with: 270 points) and ``quick``
(the middle of each range and one pattern round: the command tried in a minute, e.g. by the README's
test; it does not tune)."""
ROUNDS = 4
QUICK_ROUNDS = 1
START_FACTOR = 1.5
"""Pattern search: first multiplicative step of every parameter (then halved in log)."""


def method(gain_scale, psi, I_cut, gauge_ratio, family="drc"):
    """The study's method dict for a DRC on the paper move with these parameters."""
    return {"family": family, "t_motion": paper_move().t_motion, "gain_scale": float(gain_scale),
            "psi": float(psi), "I_cut": float(I_cut), "gauge_ratio": float(gauge_ratio)}


def score(record, baseline, objective="peak", budget=0.15, max_tau=0.5) -> float:
    """J of a record (inf when infeasible or failed); see the module docstring."""
    if record.get("error") or not finite(record, "added_time"):
        return math.inf
    if record["added_time"] > budget or record["peak_tau"] > max_tau:
        return math.inf
    key = "peak_{}" if objective == "peak" else "residual_rms_common_{}"
    return max(record[key.format(g)] / baseline[key.format(g)] for g in GAUGES)


def tune(objective="peak", budget=0.15, max_tau=0.5, results=Path("out/tune/runs.jsonl"), scheduler=None,
         workers=None, quiet=False, grid=None, rounds=None, plain=False):
    """Run the search; return (best parameters, its record, the inner-loop record, J).

    ``plain=True`` runs every point in this process (no Dask): same results, for small searches.
    `grid` is a mapping of parameter -> values or the name of one of `GRIDS`; `rounds` of the
    pattern search default to `ROUNDS` (`QUICK_ROUNDS` for the ``quick`` grid).
    """
    from .sweep import dask_client

    if grid is None:
        grid = GRID
    elif isinstance(grid, str):
        if grid not in GRIDS:
            raise ValueError(f"grid = {grid!r} must be one of {', '.join(GRIDS)} (or a mapping)")
        rounds = (QUICK_ROUNDS if grid == "quick" else ROUNDS) if rounds is None else rounds
        grid = GRIDS[grid]
    rounds = ROUNDS if rounds is None else rounds
    if plain:
        return _search(objective, budget, max_tau, results, None, quiet, grid, rounds)
    with dask_client(scheduler, workers) as client:
        return _search(objective, budget, max_tau, results, client, quiet, grid, rounds)


def _search(objective, budget, max_tau, results, client, quiet, grid, rounds):
    from functools import partial

    from .sweep import run_sweep

    run_sweep = partial(run_sweep, plain=client is None)

    inner = {"family": "trapezoid", "t_motion": paper_move().t_motion}
    points = [(inner, "nominal")] + [(method(*p), "nominal") for p in itertools.product(*grid.values())]
    records = run_sweep(points, results, client=client, quiet=quiet)
    baseline = records[0]
    scored = [(score(r, baseline, objective, budget, max_tau), r) for r in records[1:]]
    best_j, best = min(scored, key=lambda s: (s[0], s[1]["id"]))
    if not math.isfinite(best_j):
        raise ValueError(f"tune: no grid point meets added time <= {budget} s and peak tau <= {max_tau} s")
    names = ("gain_scale", "psi", "I_cut", "gauge_ratio")
    x = [best["method"][n] for n in names]
    step = START_FACTOR
    for _ in range(rounds):
        trial = [x[:i] + [x[i] * f] + x[i + 1:] for i in range(len(x)) for f in (step, 1.0 / step)]
        recs = run_sweep([(method(*t), "nominal") for t in trial], results, client=client, quiet=quiet)
        j, k = min((score(r, baseline, objective, budget, max_tau), i) for i, r in enumerate(recs))
        if j < best_j - 1e-9:
            best_j, best, x = j, recs[k], trial[k]
        else:
            step = math.sqrt(step)
    return dict(zip(names, x)), best, baseline, best_j


def write_preset(name: str, params: dict, record: dict, baseline: dict, objective: str, budget: float,
                 max_tau: float, directory: Path | None = None) -> Path:
    """Write ``<directory>/<name>.json`` (default: the user's preset folder, `drc_fmu.control.presets`)
    in the preset format of `drc_fmu.control.design.parameter_set`."""
    from drc_fmu.control import design, presets
    k_follower = follower_gain(design.parameter_set("b", gain_scale=params["gain_scale"])) * params["gauge_ratio"]
    red = {g: 100 * (1 - record[f"peak_{g}"] / baseline[f"peak_{g}"]) for g in GAUGES}
    res = {g: 100 * (1 - record[f"residual_rms_common_{g}"] / baseline[f"residual_rms_common_{g}"])
           for g in GAUGES}
    comment = (f"drc-cosim tune --objective {objective} --budget {budget} --max-tau {max_tau}: nominal plant, "
                     f"paper move. Peak dynamic strain -{red['crank']:.1f} % crank / -{red['follower']:.1f} % "
                     f"follower vs the inner loop alone, RMS residual {-res['crank']:+.1f} % / "
                     f"{-res['follower']:+.1f} %, added time {record['added_time']:.3f} s, peak tau "
                     f"{record['peak_tau']:.3f} s. gauge_ratio {params['gauge_ratio']:.4g} (k_follower / k_crank "
                     "in magnitude against the paper's 1).")
    preset = {
        "base": "b",
        "gain_scale": round(params["gain_scale"], 6),
        "psi": float(f"{params['psi']:.6g}"),
        "I_cut": round(params["I_cut"], 6),
        "k_follower": float(f"{k_follower:.9g}"),
    }
    return presets.write(name, preset, directory, comment)


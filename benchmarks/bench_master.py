"""Cost of the co-simulation master per step, next to the FMUs' own doStep cost in the same run.

    python benchmarks/bench_master.py [--steps 4000] [--real]

Cases (each in this process, one after the other):

1. two test integrators in feedback (doStep is nearly free, so the master dominates);
2. with ``--real`` (needs fmus/*.fmu, `drc-cosim build`): the paper wiring, DRC "b".

For each case: wall time per step with timing off (the figure that matters), then the
timed run's split: FMU doStep per component, get/set exchange (FMPy + pythonfmu calls),
CSV writing, and the rest (the master's loop itself); plus a hand-written minimal loop
over the same FMUs (setReal, doStep, getReal, nothing recorded) as the baseline, and the
master / baseline ratio.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "fmus"))


def minimal_loop(master, steps: int, h: float) -> float:
    """Wall time per step of the least a Jacobi loop can do over the master's resolved wiring."""
    for comp, spec in zip(master.components, master.exp.components):
        fmu = comp.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        comp.apply_start_values(spec.start)
    for comp in master.components:
        comp.fmu.exitInitializationMode()
    fmus = [c.fmu for c in master.components]
    reads = [[v.valueReference for v in r] for r in master._reads]
    inputs = [([vr for vr, _ in ins], [s for _, s in ins]) for ins in master._inputs]
    vals = [f.getReal(r) for f, r in zip(fmus, reads)]
    t0 = time.perf_counter()
    for k in range(steps):
        for f, (vrs, slots) in zip(fmus, inputs):
            if vrs:
                f.setReal(vrs, [vals[ci][ix] for ci, ix in slots])
        for f in fmus:
            f.doStep(k * h, h)
        vals = [f.getReal(r) for f, r in zip(fmus, reads)]
    wall = (time.perf_counter() - t0) / steps
    for comp in master.components:
        comp.free()
    return wall


def bench(name: str, experiment, steps: int) -> None:
    from drc_cosim.master import Master

    m = Master(experiment, log_sink=None)
    plain = m.run()
    assert plain.completed, plain.failure
    m = Master(experiment, log_sink=None)
    t0 = time.perf_counter()
    plain = m.run()
    plain_wall = (time.perf_counter() - t0) / plain.steps
    timed = Master(experiment, log_sink=None).run(timing=True)
    tm = timed.timing
    n = tm["steps"]
    per = {k: 1e6 * v / n for k, v in tm["doStep"].items()}
    exchange, record = 1e6 * tm["exchange"] / n, 1e6 * tm["record"] / n
    wall = 1e6 * tm["wall"] / n
    rest = wall - sum(per.values()) - exchange - record
    t_plain = 1e6 * plain_wall
    base = 1e6 * minimal_loop(Master(experiment, log_sink=None), steps, experiment.step)
    print(f"\n{name}: {steps} steps, {experiment.algorithm}, {len(m.columns)} recorded columns")
    print(f"  master, timing off       {t_plain:9.1f} us/step   (whole run incl. instantiate: "
          f"{plain_wall * plain.steps:.3f} s)")
    print(f"  master, timing on        {wall:9.1f} us/step   (includes instantiate/init)")
    for k, v in per.items():
        print(f"    doStep {k:<16} {v:9.1f} us/step")
    print(f"    get/set exchange       {exchange:9.1f} us/step")
    print(f"    CSV row                {record:9.1f} us/step")
    print(f"    rest (loop, set-up)    {rest:9.1f} us/step")
    print(f"  minimal hand loop        {base:9.1f} us/step   (same FMUs, no recording)")
    print(f"  master / minimal         {t_plain / base:9.2f}")
    print(f"  master's own share       {100 * (1 - sum(per.values()) / wall):8.1f} % of the step "
          f"(all but doStep)")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=4000)
    p.add_argument("--real", action="store_true", help="also the paper wiring on fmus/*.fmu")
    p.add_argument("--fmu-dir", help="with --real: take the FMUs from this folder instead of fmus/")
    args = p.parse_args(argv)

    from build_test_fmus import build

    from drc_cosim.master import ComponentSpec, Experiment
    from drc_cosim.scenario import load_scenario

    with tempfile.TemporaryDirectory() as tmp:
        fmu = build(tmp)["CosimTestIntegrator"]
        h = 1e-3
        exp = Experiment([ComponentSpec("A", fmu, {"gain": -1.0, "x0": 1.0}), ComponentSpec("B", fmu)],
                         [("A.y", "B.u"), ("B.y", "A.u")], h, args.steps * h, output=Path(tmp) / "loop.csv")
        bench("two test integrators", exp, args.steps)
        if args.real:
            exp = load_scenario(ROOT / "drc_fmu" / "paper" / "scenarios" / "paper_b.toml", output_dir=tmp,
                                fmu_dir=args.fmu_dir)
            exp.stop_time = args.steps * exp.step
            bench(f"paper wiring, DRC b ({args.fmu_dir or 'fmus/'})", exp, args.steps)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Cost of one controller step: the Python reference implementation against the C law through ctypes.

    python benchmarks/bench_drc.py [--steps 4000] [--json PATH]

Both are driven the same way (a step of 1 ms with the two gauges by name, the outputs back as a dict) in
this one process, alternately, best of three: on a shared machine only the ratio means much. Three
controllers: the paper's "b", "b" with the correction and the dynamic strain, and "b" on a ZVD-shaped
plan with the correction. The C FMU's own cost per doStep (FMI calls, instructions):
benchmarks/bench_drc_native.py.
"""

import argparse
import json
import math
import sys
import time

COMMAND = "python benchmarks/bench_drc.py --json docs/data/bench_drc.json"


def per_step(block, steps: int) -> float:
    block.reset(0.0)
    start = time.perf_counter()
    for k in range(steps):
        block.step(k * 1e-3, 1e-3, {"strain_crank": 2.2e-4 + 3e-5 * math.sin(0.047 * k),
                                    "strain_follower": -1.5e-5})
    return (time.perf_counter() - start) / steps * 1e6


def measure(steps: int) -> dict:
    from drc_fmu.control.design import parameter_set
    from drc_fmu.control.drc import DelayedReferenceControl
    from drc_fmu.control.native_law import NativeControl

    cases = {"paper_b": parameter_set("b"),
             "b_correction": parameter_set("b", dq_enabled=True, dq_gain_crank=20.0, drc_strain="dynamic"),
             "b_zvd_correction": parameter_set("b", shaper="zvd", dq_enabled=True, dq_gain_crank=20.0)}
    out = {"command": COMMAND, "steps": steps, "us_per_step": {}}
    for name, params in cases.items():
        python, native = DelayedReferenceControl(params), NativeControl(params)
        best = {"python": math.inf, "c": math.inf}
        for _ in range(3):
            best["python"] = min(best["python"], per_step(python, steps))
            best["c"] = min(best["c"], per_step(native, steps))
        out["us_per_step"][name] = {k: round(v, 2) for k, v in best.items()}
        out["us_per_step"][name]["ratio"] = round(best["python"] / best["c"], 2)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--json", help="also write the numbers to this file")
    args = parser.parse_args(argv)
    result = measure(args.steps)
    for name, row in result["us_per_step"].items():
        print(f"{name:22s} Python {row['python']:7.2f} us  C {row['c']:6.2f} us  ratio {row['ratio']:.1f}")
    if args.json:
        with open(args.json, "w") as fh:
            fh.write(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

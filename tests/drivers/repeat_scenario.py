"""Run one scenario several times in this one process through the FMPy master; print the final
value of a signal of each run as a JSON list (a master must be re-runnable in one process).

    python tests/drivers/repeat_scenario.py paper_b --fmu-dir DIR --out DIR --times 3 --stop-time 0.6 \
        --signal DRC.tau
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", help="a bundled scenario name or a TOML path")
    parser.add_argument("--fmu-dir", required=True)
    parser.add_argument("--out", required=True, help="each run k writes into OUT/run<k>")
    parser.add_argument("--times", type=int, default=3)
    parser.add_argument("--stop-time", type=float, required=True)
    parser.add_argument("--signal", default="DRC.tau")
    args = parser.parse_args(argv)

    from drc_cosim.master import run
    from drc_cosim.results import read_csv
    from drc_cosim.scenario import load_scenario

    finals = []
    for k in range(args.times):
        experiment = load_scenario(args.scenario, output_dir=str(Path(args.out) / f"run{k}"), fmu_dir=args.fmu_dir)
        experiment.stop_time = args.stop_time
        result = run(experiment, log_sink=None)
        if not result.completed:
            print(f"run {k} failed: {result.failure}", file=sys.stderr)
            return 1
        finals.append(float(read_csv(result.output)[args.signal][-1]))
    print(json.dumps(finals))
    return 0


if __name__ == "__main__":
    sys.exit(main())

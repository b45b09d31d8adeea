"""How the DRC gain scale was chosen: closed-loop scan on the nonlinear plant.

    python benchmarks/gain_scale_scan.py [--scales 1 2 3 4 5 6] [--bandwidths 160]

For each speed-loop bandwidth of the servo (default: the project's default
servo) it runs the inner loop alone, then controllers "a", "b", "c" with their
paper gain ratios multiplied by each candidate `GAIN_SCALE`, in the pure-Python
closed loop (`drc_fmu.closed_loop`, the master's Jacobi coupling at 1 ms), and
prints peak / residual dynamic strain reductions against the inner loop alone,
peak tau and the arrival time of the delayed reference.
"""

from __future__ import annotations

import argparse
import sys
import time

from drc_fmu.paper.metrics import run_metrics
from drc_fmu.paper.job import static_strain_tables
from drc_fmu.closed_loop import simulate
from drc_fmu.control.design import parameter_set
from drc_fmu.control.motion import PAPER_MOVE
from drc_fmu.plant.model import Plant
from drc_fmu.plant.servo import RIGID_INERTIA_DEFAULT, design_gains

GAUGES = {"crank": "plant.strain_crank", "follower": "plant.strain_follower"}


def metrics(run, tables):
    gauges = {g: (run[col], *tables[g]) for g, col in GAUGES.items()}
    return run_metrics(run["time"], run["plant.q"], run["DRC.q_ref"], run["DRC.tau"], gauges,
                       q_start=PAPER_MOVE.q_start, q_end=PAPER_MOVE.q_end, t_start=PAPER_MOVE.t_start)


def reduction(m, base, key):
    return 100.0 * (1.0 - m[key] / base[key])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scales", type=float, nargs="+", default=[0.12, 0.24, 0.36, 0.48, 0.54, 0.60, 0.72])
    parser.add_argument("--bandwidths", type=float, nargs="+", default=[None],
                        help="servo speed-loop crossover [rad/s] (default: the project's default servo)")
    parser.add_argument("--controllers", default="abc")
    parser.add_argument("--tare", action="store_true", help="zero the gauges at rest (remove the gravity strain)")
    args = parser.parse_args(argv)
    tables = static_strain_tables()
    start = time.perf_counter()
    print("bandwidth  scale  ctrl  peak_crank  peak_follower  residual_crank  residual_follower  peak_tau  arrival"
          "   (reductions vs inner loop alone, %)")
    for bandwidth in args.bandwidths:
        servo = None if bandwidth is None else design_gains(RIGID_INERTIA_DEFAULT, bandwidth)
        plant = Plant(servo=servo)
        base = metrics(simulate(parameter_set("b", drc_enabled=False), plant), tables)
        label = "default" if bandwidth is None else f"{bandwidth:g}"
        print(f"{label:>9}  inner loop alone: peak crank {base['peak_crank'] * 1e6:.1f} ue, residual crank "
              f"{base['residual_crank'] * 1e6:.1f} ue, peak follower {base['peak_follower'] * 1e6:.2f} ue, "
              f"residual follower {base['residual_follower'] * 1e6:.2f} ue")
        for scale in args.scales:
            for name in args.controllers:
                m = metrics(simulate(parameter_set(name, gain_scale=scale), plant, tare=args.tare), tables)
                print(f"{label:>9}  {scale:5.2f}  {name:>4}  {reduction(m, base, 'peak_crank'):+10.0f}  "
                      f"{reduction(m, base, 'peak_follower'):+13.0f}  {reduction(m, base, 'residual_crank'):+14.0f}  "
                      f"{reduction(m, base, 'residual_follower'):+17.0f}  {m['peak_tau']:8.3f}  "
                      f"{m['reference_arrival']:7.3f}")
    print(f"({time.perf_counter() - start:.1f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

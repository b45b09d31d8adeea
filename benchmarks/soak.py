"""Soak: the closed loop (DRC FMU + plant FMU) for a long stretch of simulated time.

    python benchmarks/soak.py                      # 1 h simulated, DRC "b", 1 ms steps
    python benchmarks/soak.py --hours 0.05 --report 30

The paper's move is repeated back and forth (0 -> 0.7 rad, then 0.7 -> 0 rad, ...), one
move every `period` seconds: the master restarts the DRC FMU for each move with fmi2Reset,
fmi2SetupExperiment(start = now) and new q_start, q_end, t_start (= now + 0.5 s) start
values, while the plant FMU runs on, uninterrupted, for the whole soak. Exchange is Jacobi
at a fixed step, as in the paper scenario (drc_fmu/paper/scenarios/paper_b.toml supplies the FMUs'
start values and wiring).

Printed: resident memory (VmRSS from /proc/self/status; the pythonfmu FMUs run inside
this process, so it covers them) and Python-object count after the first move and at the
end, the growth, per-move final position error and peak |tau| (the last move must look
like the first: no drift), and the wall time per step. Not a test: it takes long.
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drc_cosim.component import Component, print_log  # noqa: E402
from drc_cosim.scenario import load_scenario  # noqa: E402

SCENARIO = ROOT / "drc_fmu" / "paper" / "scenarios" / "paper_b.toml"


def rss_mib() -> float:
    """Resident set size of this process [MiB], from /proc/self/status."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def restart_drc(drc: Component, start: dict, t: float, q_from: float, q_to: float, delay: float) -> None:
    """Reset the DRC FMU and initialize it for a move q_from -> q_to starting `delay` s after t."""
    fmu = drc.fmu
    fmu.reset()
    fmu.setupExperiment(startTime=t)
    fmu.enterInitializationMode()
    drc.apply_start_values({**start, "q_start": q_from, "q_end": q_to, "t_start": t + delay})
    fmu.exitInitializationMode()


def soak(hours: float, step: float, period: float, report_every: float, fmu_dir: Path | None) -> int:
    exp = load_scenario(SCENARIO, fmu_dir=fmu_dir)
    specs = {c.name: c for c in exp.components}
    drc_spec, plant_spec = specs["DRC"], specs["plant"]
    drc = Component("DRC", drc_spec.fmu, print_log)
    plant = Component("plant", plant_spec.fmu, print_log)
    drc.instantiate()
    plant.instantiate()
    plant.fmu.setupExperiment(startTime=0.0)
    plant.fmu.enterInitializationMode()
    plant.apply_start_values(plant_spec.start)
    plant.fmu.exitInitializationMode()

    vr = lambda comp, name: comp.variable(name).valueReference  # noqa: E731
    to_plant = [vr(plant, "q_ref")]
    from_drc = [vr(drc, "q_ref"), vr(drc, "tau")]
    to_drc = [vr(drc, "strain_crank"), vr(drc, "strain_follower")]
    from_plant = [vr(plant, "q"), vr(plant, "strain_crank"), vr(plant, "strain_follower")]

    steps_per_move = int(round(period / step))
    moves = int(round(hours * 3600.0 / period))
    report_moves = max(1, int(round(report_every / period)))
    q_a, q_b = float(drc_spec.start.get("q_start", 0.0)), float(drc_spec.start.get("q_end", 0.7))
    delay = float(drc_spec.start.get("t_start", 0.5))
    print(f"soak: {moves} moves of {period:g} s ({moves * period / 3600:.3g} h simulated), step {step:g} s, "
          f"FMUs from {drc_spec.fmu.parent}", flush=True)

    base_rss = base_objects = None
    first = last = None
    wall0 = time.perf_counter()
    k_total = 0
    for move in range(moves):
        t_move = move * period
        q_from, q_to = (q_a, q_b) if move % 2 == 0 else (q_b, q_a)
        restart_drc(drc, drc_spec.start, t_move, q_from, q_to, delay)
        d_out = drc.fmu.getReal(from_drc)
        p_out = plant.fmu.getReal(from_plant)
        peak_tau = 0.0
        for k in range(steps_per_move):
            t = t_move + k * step
            plant.fmu.setReal(to_plant, d_out[:1])
            drc.fmu.setReal(to_drc, p_out[1:])
            drc.fmu.doStep(t, step)
            plant.fmu.doStep(t, step)
            d_out = drc.fmu.getReal(from_drc)
            p_out = plant.fmu.getReal(from_plant)
            peak_tau = max(peak_tau, abs(d_out[1]))
        k_total += steps_per_move
        last = (move, abs(p_out[0] - q_to), peak_tau)
        if move == 0:
            gc.collect()
            base_rss, base_objects = rss_mib(), len(gc.get_objects())
            first = last
        if (move + 1) % report_moves == 0 or move == moves - 1:
            wall = time.perf_counter() - wall0
            print(f"t = {(move + 1) * period:8.1f} s  wall {wall:8.1f} s  {1e3 * wall / k_total:.3f} ms/step  "
                  f"RSS {rss_mib():8.1f} MiB  |q - q_end| {last[1]:.2e} rad  peak |tau| {last[2]:.4f} s",
                  flush=True)
    gc.collect()
    end_rss, end_objects = rss_mib(), len(gc.get_objects())
    wall = time.perf_counter() - wall0
    drc.free()
    plant.free()
    sim_hours = moves * period / 3600.0
    print("\nsoak result")
    print(f"  simulated            {moves * period:.0f} s ({moves} moves, {k_total} steps of {step:g} s)")
    print(f"  wall                 {wall:.0f} s, {1e3 * wall / k_total:.3f} ms per step, "
          f"real-time factor {moves * period / wall:.3f}")
    print(f"  RSS after move 1     {base_rss:.1f} MiB")
    print(f"  RSS at the end       {end_rss:.1f} MiB")
    print(f"  growth               {end_rss - base_rss:+.1f} MiB "
          f"({(end_rss - base_rss) / max(sim_hours, 1e-12):+.2f} MiB per simulated hour)")
    print(f"  Python objects       {base_objects} -> {end_objects} ({end_objects - base_objects:+d})")
    print(f"  move 1:    |q - q_end| = {first[1]:.2e} rad, peak |tau| = {first[2]:.4f} s")
    print(f"  move {last[0] + 1}: |q - q_end| = {last[1]:.2e} rad, peak |tau| = {last[2]:.4f} s")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=1.0, help="simulated time [h] (default 1)")
    parser.add_argument("--step", type=float, default=1e-3, help="communication step [s]")
    parser.add_argument("--period", type=float, default=4.0, help="time per move [s] (the paper run's 4 s)")
    parser.add_argument("--report", type=float, default=300.0, help="progress line every ... simulated s")
    parser.add_argument("--fmu-dir", type=Path, default=None, help="FMU folder (default: the scenario's, fmus/)")
    args = parser.parse_args(argv)
    return soak(args.hours, args.step, args.period, args.report, args.fmu_dir)


if __name__ == "__main__":
    sys.exit(main())

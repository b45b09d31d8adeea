"""``drc-cosim``: build the FMUs, run scenarios, reproduce the paper's section 4.

    drc-cosim build [--force]
    drc-cosim run SCENARIO.toml [-o OUT] [--set key.path=value ...] [--fmu-dir DIR]
    drc-cosim show SCENARIO.toml            # the fully resolved scenario (presets expanded)
    drc-cosim paper [-o OUT] [--jobs 2]     # four runs, metrics table, figures, eigenvalues
    drc-cosim eigen                         # closed-loop eigenvalues (paper Table 2)

Exit status: 0 on success, 1 when a run stopped early (the message says where), 2 on
bad input (unknown file, component, variable, malformed scenario).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .component import CosimError, print_log
from .scenario import deep_merge, experiment_from_table, load_raw, parse_assignment

SCENARIOS = Path(__file__).resolve().parent / "scenarios"


def _scenario_table(args) -> dict:
    path = Path(args.scenario)
    if not path.exists() and (SCENARIOS / path).exists():
        path = SCENARIOS / path  # a packaged scenario by file name
    table = load_raw(path)
    for text in args.set or []:
        table = deep_merge(table, parse_assignment(text))
    if getattr(args, "algorithm", None):
        table["algorithm"] = args.algorithm
    return table


def buildable() -> list[str]:
    """Model identifiers whose FMU script exists in fmus/ (all of them in a complete checkout)."""
    from drc_fmu.fmi.build import MODEL_SCRIPTS, FMUS

    return [name for name, script in FMUS.items() if (MODEL_SCRIPTS / script).exists()]


def cmd_build(args) -> int:
    from drc_fmu.fmi.build import build

    names = buildable()
    kwargs = {"out": args.out} if args.out else {}
    for path in build(names, force=args.force, **kwargs):
        print(path)
    return 0


def run_table(table: dict, out: Path, fmu_dir=None, progress=None, timing=False, debug_logging=False,
              quiet=False):
    """Run one merged scenario table into folder `out`; write its CSV and a status JSON; return RunResult."""
    from .master import Master
    from .results import write_status

    exp = experiment_from_table(table, out, fmu_dir)
    master = Master(exp, _quiet_log if quiet else print_log)
    result = master.run(progress=progress, timing=timing, debug_logging=debug_logging)
    write_status(exp.output.with_suffix(".status.json"), {
        "name": exp.name, "algorithm": exp.algorithm, "step": exp.step, "stop_time": exp.stop_time,
        "completed": result.completed, "steps": result.steps, "t_end": result.t_end,
        "csv": str(exp.output), "failure": None if result.failure is None else vars(result.failure),
        "failure_text": None if result.failure is None else str(result.failure), "timing": result.timing,
        "components": {c.name: str(c.fmu) for c in exp.components}, "connections": exp.connections})
    return result


def _quiet_log(component, status, category, message):
    """FMU log sink for --quiet: warnings and errors only."""
    if status != "ok":
        print_log(component, status, category, message)


def _stderr_progress(name: str):
    def show(k, n):
        print(f"\r{name}: step {k}/{n} ({100.0 * k / max(n, 1):5.1f} %)", end="" if k < n else "\n",
              file=sys.stderr, flush=True)
    return show


def cmd_run(args) -> int:
    table = _scenario_table(args)
    out = Path(args.output or Path("out") / (table.get("name") or Path(args.scenario).stem))
    result = run_table(table, out, args.fmu_dir, None if args.quiet else _stderr_progress(result_name(table, args)),
                       args.timing, args.debug_log, quiet=args.quiet)
    if not args.quiet and not result.completed:
        print(file=sys.stderr)  # end the progress line
    print(f"{result.name}: {result.algorithm} order, {result.steps} steps to t = {result.t_end:.6g} s, "
          f"{len(result.columns) - 1} columns -> {result.output}")
    if args.timing and result.timing:
        print(json.dumps(result.timing, indent=2))
    if not result.completed:
        print(f"error: {result.name} {result.failure}", file=sys.stderr)
        return 1
    return 0


def result_name(table, args) -> str:
    return table.get("name") or Path(args.scenario).stem


def cmd_show(args) -> int:
    table = _scenario_table(args)
    exp = experiment_from_table(table, args.output or "out", args.fmu_dir)
    print(json.dumps({"name": exp.name, "algorithm": exp.algorithm, "step": exp.step,
                      "start_time": exp.start_time, "stop_time": exp.stop_time, "record": exp.record,
                      "output": str(exp.output),
                      "components": {c.name: {"fmu": str(c.fmu), "start": c.start} for c in exp.components},
                      "connections": [f"{s} -> {d}" for s, d in exp.connections]}, indent=2, default=str))
    return 0


def cmd_paper(args) -> int:
    from .paper import run_paper

    return run_paper(out=Path(args.output), jobs=args.jobs, fmu_dir=args.fmu_dir, stop_time=args.stop_time,
                     build=not args.no_build)


def cmd_eigen(args) -> int:
    from .eigen import eigen_report

    print(eigen_report())
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="drc-cosim", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    b = sub.add_parser("build", help="build fmus/*.fmu (python -m drc_fmu.fmi.build)")
    b.add_argument("--force", action="store_true", help="rebuild even when up to date")
    b.add_argument("--out", help="output folder (default: the project's fmus/)")
    b.set_defaults(func=cmd_build)

    for name, func, text in (("run", cmd_run, "run one scenario file"),
                             ("show", cmd_show, "print a scenario fully resolved")):
        r = sub.add_parser(name, help=text)
        r.add_argument("scenario", help="scenario .toml (a path, or a file name in cosim/scenarios)")
        r.add_argument("-o", "--output", help="output folder (default: out/<scenario name>)")
        r.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help="override, e.g. components.DRC.start.k_crank=2.0 or stop_time=2 (repeatable)")
        r.add_argument("--fmu-dir", help="take every component's FMU (by file name) from this folder")
        r.add_argument("--algorithm", choices=("jacobi", "gauss-seidel"), help="override the exchange order")
        r.set_defaults(func=func)
        if name == "run":
            r.add_argument("--timing", action="store_true", help="report time spent per FMU doStep and exchange")
            r.add_argument("--debug-log", action="store_true", help="enable all FMU log categories")
            r.add_argument("-q", "--quiet", action="store_true", help="no progress, FMU log lines only for warnings and errors")

    pp = sub.add_parser("paper", help="reproduce section 4: inner loop alone, DRC a, b, c")
    pp.add_argument("-o", "--output", default="out/paper", help="output folder (default: out/paper)")
    pp.add_argument("--jobs", type=int, default=2, help="parallel processes (default 2)")
    pp.add_argument("--fmu-dir", help="use the FMUs in this folder (no build)")
    pp.add_argument("--stop-time", type=float, help="override the stop time [s]")
    pp.add_argument("--no-build", action="store_true", help="do not build missing or stale FMUs")
    pp.set_defaults(func=cmd_paper)

    e = sub.add_parser("eigen", help="closed-loop eigenvalues of plant + servo + DRC (paper Table 2)")
    e.set_defaults(func=cmd_eigen)

    from .ssp import add_ssp_command

    add_ssp_command(sub, name="ssp")
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        return args.func(args)
    except (CosimError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


def entry() -> None:
    """The `drc-cosim` program: `main`, then exit without interpreter finalization.

    pythonfmu's native library keeps C++ state that refers to the embedded interpreter; tearing
    it down during finalization has, rarely, aborted the process *after* all results were
    written ("corrupted double-linked list", exit 134). Everything is flushed and closed by then,
    so the program skips finalization and its exit code stays the run's.
    """
    import os

    from .component import remove_unzipped

    code = main()
    remove_unzipped()  # atexit handlers do not run under os._exit
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(int(code or 0))


if __name__ == "__main__":
    entry()

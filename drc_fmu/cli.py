"""drc-cosim: build the FMUs, run scenarios, reproduce the paper's section 4.

    drc-cosim build [--force] [--out DIR]
    drc-cosim run SCENARIO [-o OUT] [--set key.path=value ...] [--fmu-dir DIR] [--master libcosim]
    drc-cosim show SCENARIO [--set ...]       # the fully resolved scenario (presets expanded)
    drc-cosim paper [-o OUT] [--jobs 2]       # four runs, metrics table, figures, eigenvalues
    drc-cosim eigen                           # closed-loop eigenvalues (paper Table 2)
    drc-cosim reference record SCENARIO -o DIR / reference compare SCENARIO DIR
    drc-cosim ssp export|validate|run ...     # and the commands of other modules (see OWNER_COMMANDS)

SCENARIO is a scenario file or the name of a bundled one (``paper_b``). Exit status: 0 on
success, 1 when a run stopped early (the message says where) or a comparison failed, 2 on
bad input (unknown file, key, component, variable, a value of the wrong type), 130 when
Ctrl-C stopped a run (its rows up to the last communication point are kept).

This module only parses arguments and calls: runs go through the public API
(:func:`drc_cosim.api.run`), tables through :mod:`drc_cosim.scenario`.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path

from drc_cosim.errors import CosimError

EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 1, 2, 130  # 130 = 128 + SIGINT, the shell's convention

# Commands defined by their owners' modules (contract: ``add_command(subparsers) -> None``).
# A module that has not landed yet is skipped -- only when that module itself is missing, so an
# import error inside an existing module still surfaces.
OWNER_COMMANDS = ("drc_cosim.reference", "drc_cosim.ssp", "drc_fmu.fmi.native_build", "drc_fmu.study.tune",
                  "drc_fmu.study.compare")


def cmd_build(args) -> int:
    from drc_fmu.fmi.build import build

    kwargs = {"out": args.out} if args.out else {}
    for path in build(None, force=args.force, **kwargs):
        print(path)
    return 0


def add_scenario_arguments(p: argparse.ArgumentParser) -> None:
    """SCENARIO, --set, --fmu-dir, --algorithm: the scenario arguments every running command shares."""
    p.add_argument("scenario", help="scenario .toml (a path, or the name of a bundled scenario, e.g. paper_b)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override, e.g. components.DRC.start.k_crank=2.0 or stop_time=2 (repeatable; keys "
                        "are checked as a scenario file's)")
    p.add_argument("--fmu-dir", help="take every component's FMU (by file name) from this folder")
    p.add_argument("--algorithm", choices=_algorithms(), help="override the exchange order")


def _algorithms() -> tuple[str, ...]:
    from drc_cosim.experiment import ALGORITHMS

    return ALGORITHMS


def scenario_overrides(args) -> dict | None:
    """The overrides of the command line that are not --set assignments (--algorithm)."""
    return {"algorithm": args.algorithm} if getattr(args, "algorithm", None) else None


def cmd_run(args) -> int:
    from drc_cosim.api import run

    res = run(args.scenario, scenario_overrides(args), assignments=args.set,
              output=args.output or Path("out") / _default_folder(args), fmu_dir=args.fmu_dir, master=args.master,
              progress=not args.quiet, log="warnings" if args.quiet else "all", timing=args.timing,
              debug_logging=args.debug_log)
    print(f"{res.name}: {res.master}, {res.experiment.algorithm} order, {res.steps} steps to t = {res.t_end:.6g} s, "
          f"{len(res.columns) - 1} columns -> {res.csv}")
    if args.timing and res.timing:
        print(json.dumps(res.timing, indent=2))
    if res.completed:
        return 0
    print(f"error: {res.name} {res.failure}", file=sys.stderr)
    return EXIT_INTERRUPTED if res.failure.interrupted else EXIT_FAILED


def _default_folder(args) -> str:
    from drc_cosim.scenario import load_table

    return load_table(args.scenario, None, args.set).get("name") or Path(args.scenario).stem


def cmd_show(args) -> int:
    from drc_cosim.scenario import describe, experiment_from_table, load_table

    exp = experiment_from_table(load_table(args.scenario, scenario_overrides(args), args.set),
                                args.output or "out", args.fmu_dir)
    print(json.dumps(describe(exp), indent=2, default=str))
    return 0


def cmd_paper(args) -> int:
    from drc_fmu.paper.job import run_paper

    return run_paper(out=Path(args.output), jobs=args.jobs, fmu_dir=args.fmu_dir, stop_time=args.stop_time,
                     build=not args.no_build)


def cmd_eigen(args) -> int:
    from drc_fmu.paper.eigen import eigen_report

    print(eigen_report())
    return 0


def _owner_commands(sub) -> None:
    for name in OWNER_COMMANDS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name is not None and (name == e.name or name.startswith(e.name + ".")):
                continue  # not landed yet: its command appears once the module exists
            raise
        module.add_command(sub)


def parser() -> argparse.ArgumentParser:
    from drc_cosim.runner import MASTERS

    p = argparse.ArgumentParser(prog="drc-cosim", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    b = sub.add_parser("build", help="build every FMU (default into the checkout's fmus/)")
    b.add_argument("--force", action="store_true", help="rebuild even when up to date")
    b.add_argument("--out", help="output folder (default: the project's fmus/)")
    b.set_defaults(func=cmd_build)

    r = sub.add_parser("run", help="run one scenario")
    add_scenario_arguments(r)
    r.add_argument("-o", "--output", help="output folder (default: out/<scenario name>)")
    r.add_argument("--master", choices=MASTERS, default="fmpy", help="co-simulation master (default fmpy)")
    r.add_argument("--timing", action="store_true", help="report time spent per FMU doStep and exchange")
    r.add_argument("--debug-log", action="store_true", help="enable all FMU log categories")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress, FMU log lines only for warnings and errors")
    r.set_defaults(func=cmd_run)

    s = sub.add_parser("show", help="print a scenario fully resolved (presets expanded, paths absolute)")
    add_scenario_arguments(s)
    s.add_argument("-o", "--output", help="output folder the CSV path is shown in (default: out)")
    s.set_defaults(func=cmd_show)

    pp = sub.add_parser("paper", help="reproduce section 4: inner loop alone, DRC a, b, c")
    pp.add_argument("-o", "--output", default="out/paper", help="output folder (default: out/paper)")
    pp.add_argument("--jobs", type=int, default=2, help="parallel processes (default 2)")
    pp.add_argument("--fmu-dir", help="use the FMUs in this folder (no build)")
    pp.add_argument("--stop-time", type=float, help="override the stop time [s]")
    pp.add_argument("--no-build", action="store_true", help="do not build missing or stale FMUs")
    pp.set_defaults(func=cmd_paper)

    e = sub.add_parser("eigen", help="closed-loop eigenvalues of plant + servo + DRC (paper Table 2)")
    e.set_defaults(func=cmd_eigen)

    _owner_commands(sub)
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        return args.func(args)
    except (CosimError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:  # outside a run (a run keeps its rows and returns EXIT_INTERRUPTED)
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def entry() -> None:
    """The `drc-cosim` program: exit with `main`'s code, after a normal interpreter finalization.

    Until issue 10 this ended with ``os._exit``: pythonfmu 0.7's prebuilt binary aborted processes
    at exit now and then ("corrupted double-linked list", exit 134). The project's FMUs now carry
    the project's build of that library without the defect (`drc_fmu.fmi.export`; counted by
    ``benchmarks/abort_counts.py``), so the workaround is gone.
    """
    sys.exit(main())


if __name__ == "__main__":
    entry()

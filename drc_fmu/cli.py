"""drc-cosim: build the FMUs, run co-simulation scenarios, reproduce the paper, compare DRC with the alternatives.

Every command is one library call; this module only parses arguments, calls, and prints the result.
The parser is built in one place from shared option builders, so one thing has one option name
everywhere: ``-o/--output`` (a folder for a command that writes several files, a file for one that
writes one file: each help says which), ``--set KEY=VALUE``, ``--stop-time``, ``--fmu-dir``,
``--quiet``. The FMU folder is ``--fmu-dir DIR``, else ``$DRC_COSIM_FMU_DIR``, else ``./fmus``.

Exit status: 0 done, 1 a run stopped early or a comparison failed, 2 bad input (unknown file, key,
component, variable, a value of the wrong type), 130 Ctrl-C (a run keeps its rows up to the last
communication point).

Command groups (``reference record``, ``ssp export``) are the one level of nesting: they name what
the commands act on, as ``git remote add`` does; every other command is flat.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from drc_cosim.errors import CosimError

EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 1, 2, 130  # 130 = 128 + SIGINT, the shell's convention
FMU_DIR_ENV = "DRC_COSIM_FMU_DIR"


def version() -> str:
    from importlib import metadata

    try:
        return metadata.version("drc-cosim")
    except metadata.PackageNotFoundError:
        return "0+unknown"


def fmu_folder(args) -> Path:
    """The FMU folder: ``--fmu-dir``, else :func:`drc_fmu.fmi.build.default_fmu_dir` (``$DRC_COSIM_FMU_DIR``, ``./fmus``)."""
    if getattr(args, "fmu_dir", None):
        return Path(args.fmu_dir)
    from drc_fmu.fmi.build import default_fmu_dir

    return Path(default_fmu_dir())


# -- shared option builders -------------------------------------------------------------------------

def _output(p, what: str, default: str | None = None, required: bool = False) -> None:
    p.add_argument("-o", "--output", default=default, required=required, metavar="PATH",
                   help=what + (f" (default: {default})" if default else ""))


def _set(p) -> None:
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. stop_time=2 or components.DRC.start.k_crank=-40 "
                        "(repeatable; keys are checked as in a scenario file)")


def _stop_time(p, default: str = "the scenario's") -> None:
    p.add_argument("--stop-time", type=float, metavar="SECONDS", help=f"stop time [s] (default: {default})")


def _fmu_dir(p, what: str) -> None:
    p.add_argument("--fmu-dir", metavar="DIR", help=f"{what} (the FMU folder: ${FMU_DIR_ENV}, else ./fmus)")


def _quiet(p, what: str = "no progress; FMU log lines only for warnings and errors") -> None:
    p.add_argument("-q", "--quiet", action="store_true", help=what)


def _master(p) -> None:
    from drc_cosim.runner import MASTERS

    p.add_argument("--master", choices=MASTERS, default="fmpy", help="co-simulation master (default: fmpy)")


def _scenario(p) -> None:
    """SCENARIO, --set, --stop-time, --fmu-dir, --algorithm: what every command running a scenario takes."""
    p.add_argument("scenario", help="scenario .toml file, or the name of a bundled one (paper_b, paper_inner, ...)")
    _set(p)
    _stop_time(p)
    _fmu_dir(p, "take every FMU (by file name) from this folder; default: the scenario's own FMU paths, and for "
                "a bundled scenario the FMU folder")
    from drc_cosim.experiment import ALGORITHMS

    p.add_argument("--algorithm", choices=ALGORITHMS, help="exchange order (default: the scenario's)")


def overrides(args) -> dict | None:
    """The scenario overrides of the command line that are not --set assignments."""
    out = {}
    if getattr(args, "algorithm", None):
        out["algorithm"] = args.algorithm
    if getattr(args, "stop_time", None) is not None:
        out["stop_time"] = args.stop_time
    return out or None


def _scenario_fmu_dir(args) -> Path | None:
    """The FMU folder to pass for this command's scenario: --fmu-dir, or for a bundled scenario the FMU folder.

    A bundled scenario names its FMUs by the project's file names; they are built into the FMU folder
    first when missing or stale. A user's scenario file keeps its own FMU paths unless --fmu-dir is given.
    """
    if args.fmu_dir:
        return Path(args.fmu_dir)
    if Path(args.scenario).exists():
        return None
    from drc_fmu.fmi.build import build

    folder = fmu_folder(args)
    build(out=folder, quiet=True)
    return folder


# -- commands ----------------------------------------------------------------------------------------

def cmd_build(args) -> int:
    from drc_fmu.fmi.build import build

    for path in build(out=fmu_folder(args), force=args.force, quiet=args.quiet):
        print(path)
    return 0


def cmd_build_drc(args) -> int:
    import dataclasses

    from drc_fmu.control.model_file import description_of, load_model
    from drc_fmu.fmi.native_build import DEFAULT_MODEL, build_fmu, paper_parameters

    extra = {k: v for k, v in (("plan", args.plan), ("history", args.history)) if v is not None}
    try:
        description = None
        if args.model_file is None:
            params, stem = dataclasses.replace(paper_parameters(), **extra), DEFAULT_MODEL
        else:
            params = load_model(args.model_file, **extra)
            stem, description = Path(args.model_file).stem, description_of(Path(args.model_file))
        fmu = Path(args.output) if args.output else fmu_folder(args) / f"{args.name or stem}.fmu"
        build_fmu(params, fmu, model=args.name or (stem if args.output is None else None), force=args.force,
                  quiet=args.quiet, description=description)
    except (FileNotFoundError, RuntimeError) as exc:
        raise CosimError(f"build-drc: {exc}") from exc
    print(fmu)
    return 0


def cmd_run(args) -> int:
    from drc_cosim.api import run
    from drc_cosim.scenario import load_table

    table = load_table(args.scenario, overrides(args), args.set)  # a bad --set fails here, before any build
    output = args.output or Path("out") / (table.get("name") or Path(args.scenario).stem)
    fmu_dir = _scenario_fmu_dir(args)
    res = run(args.scenario, overrides(args), assignments=args.set, output=output, fmu_dir=fmu_dir,
              master=args.master, progress=not args.quiet, log="warnings" if args.quiet else "all",
              timing=args.timing, debug_logging=args.debug_log)
    print(f"{res.name}: {res.master}, {res.experiment.algorithm} order, {res.steps} steps to t = {res.t_end:.6g} s, "
          f"{len(res.columns) - 1} columns -> {res.csv}")
    if args.timing and res.timing:
        print(json.dumps(res.timing, indent=2))
    if res.completed:
        return 0
    print(f"error: {res.name} {res.failure}", file=sys.stderr)
    return EXIT_INTERRUPTED if res.failure.interrupted else EXIT_FAILED


def cmd_show(args) -> int:
    from drc_cosim.scenario import describe, experiment_from_table, load_table

    exp = experiment_from_table(load_table(args.scenario, overrides(args), args.set), args.output or "out",
                                args.fmu_dir)
    print(json.dumps(describe(exp), indent=2, default=str))
    return 0


def cmd_paper(args) -> int:
    from drc_fmu.paper.job import run_paper

    return run_paper(out=Path(args.output), jobs=args.jobs, fmu_dir=fmu_folder(args), stop_time=args.stop_time,
                     build=not args.no_build, quiet=args.quiet)


def cmd_eigen(args) -> int:
    from drc_fmu.paper.eigen import eigen_report

    text = eigen_report()
    if args.output:
        Path(args.output).write_text(text + "\n", encoding="utf-8")
        print(args.output)
    else:
        print(text)
    return 0


def cmd_reference_record(args) -> int:
    from drc_cosim.reference import record
    from drc_cosim.scenario import load_table

    load_table(args.scenario, overrides(args), args.set)  # a bad --set fails before any build
    folder = record(args.scenario, args.output, overrides(args), assignments=args.set,
                    fmu_dir=_scenario_fmu_dir(args), master=args.master, signals=args.signal)
    print(f"reference recorded in {folder}")
    return 0


def cmd_reference_compare(args) -> int:
    from drc_cosim.api import run
    from drc_cosim.reference import BAND, compare
    from drc_cosim.scenario import load_table

    load_table(args.scenario, overrides(args), args.set)  # a bad --set fails before any build
    res = run(args.scenario, overrides(args), assignments=args.set, fmu_dir=_scenario_fmu_dir(args),
              master=args.master)
    if not res.completed:
        print(f"error: {res.name} {res.failure}", file=sys.stderr)
        if res.failure.interrupted:
            return EXIT_INTERRUPTED
    band = {k: getattr(args, k) for k in BAND if getattr(args, k) is not None}
    result = compare(res, args.reference, args.signal, plot_dir=args.plots or Path("out") / f"{res.name}-vs-reference",
                     **band)
    print(result)
    return 0 if result.ok and res.completed else EXIT_FAILED


def cmd_ssp_export(args) -> int:
    from drc_cosim.scenario import load_table
    from drc_cosim.ssp import export

    table = load_table(args.scenario, overrides(args), args.set)
    print(export(table, args.output, fmu_dir=_scenario_fmu_dir(args)))
    return 0


def cmd_ssp_validate(args) -> int:
    from drc_cosim.ssp import validate

    errors = validate(args.ssp)
    for error in errors:
        print(error, file=sys.stderr)
    print(f"{args.ssp}: {'valid' if not errors else f'{len(errors)} schema error(s)'}")
    return EXIT_FAILED if errors else 0


def cmd_ssp_run(args) -> int:
    from drc_cosim.results import CsvWriter
    from drc_cosim.ssp import run_libcosim

    res = run_libcosim(args.ssp, args.step, args.stop_time)
    if args.output:
        with CsvWriter(args.output, res.columns) as w:
            for row in res.data:
                w.write(row)
    print(f"{len(res)} steps to t = {res.time[-1]:g} s" + (f", written to {args.output}" if args.output else ""))
    return 0


def cmd_tune(args) -> int:
    from drc_fmu.study import tune as tuning

    search = {}
    if args.quick:  # the middle of each grid range and one round: the command tried in seconds
        search = {"grid": {k: (v[len(v) // 2],) for k, v in tuning.GRID.items()}, "rounds": 1}
    params, record, baseline, j = tuning.tune(args.objective, args.budget, args.max_tau,
                                              Path(args.output) / "runs.jsonl", args.scheduler, args.workers,
                                              args.quiet, **search)
    directory = Path(args.preset_dir) if args.preset_dir else _preset_dir()
    path = tuning.write_preset(args.name, params, record, baseline, args.objective, args.budget, args.max_tau,
                               directory)
    print(f"tune: J = {j:.4f}; gain_scale = {params['gain_scale']:.4g}, psi = {params['psi']:.3g}, "
          f"I_cut = {params['I_cut']:.4g} rad/s, gauge_ratio = {params['gauge_ratio']:.4g}")
    for g in ("crank", "follower"):
        print(f"  {g}: peak {record[f'peak_{g}'] * 1e6:.1f} µε (inner {baseline[f'peak_{g}'] * 1e6:.1f}), "
              f"residual {record[f'residual_common_{g}'] * 1e6:.2f} µε (inner "
              f"{baseline[f'residual_common_{g}'] * 1e6:.2f})")
    print(f"  added time {record['added_time']:.3f} s, peak tau {record['peak_tau']:.3f} s -> {path}")
    return 0


def _preset_dir() -> Path:
    """Where tune writes a preset by default: the user's preset folder, where scenarios find it by name."""
    from drc_fmu.control.presets import user_dir

    return Path(user_dir())


def cmd_compare(args) -> int:
    from drc_fmu.study.compare import run_study

    result = run_study(args.study, args.output, study_file=args.study_file,
                       conditions=tuple(args.conditions.split(",")) if args.conditions else None,
                       scheduler=args.scheduler, workers=args.workers, stop_time=args.stop_time, quiet=args.quiet)
    for line in result.get("lines") or ():
        print(line)
    return EXIT_FAILED if result.get("failed") else 0


def cmd_design(args) -> int:
    from drc_fmu.control.correction_design import design

    result = design(args.model_file, target_zeta=args.target_zeta, base=args.base, postures=args.postures,
                    zp=args.zp, band=args.band, preset=args.name, directory=args.preset_dir, figure=args.figure,
                    reporter=None if args.quiet else print)
    for line in result.lines():
        print(line)
    for what, where in (("preset", result.preset), ("figure", result.figure)):
        if where:
            print(f"{what} -> {where}")
    return 0 if result.reached else EXIT_FAILED


# -- the parser --------------------------------------------------------------------------------------

def _command(sub, name: str, help: str, example: str, func):
    p = sub.add_parser(name, help=help, description=help[0].upper() + help[1:] + ".",
                       epilog="example:\n  " + example, formatter_class=argparse.RawDescriptionHelpFormatter,
                       allow_abbrev=False)
    p.set_defaults(func=func)
    return p


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="drc-cosim", description=__doc__.splitlines()[0], allow_abbrev=False,
                                epilog="example:\n  drc-cosim paper -o results/paper\n\n"
                                       "'drc-cosim COMMAND --help' tells more about each command.",
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"drc-cosim {version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    b = _command(sub, "build", "build both FMUs into the FMU folder (up-to-date ones are kept)",
                 "drc-cosim build --fmu-dir my_fmus", cmd_build)
    _fmu_dir(b, "build into this folder")
    b.add_argument("--force", action="store_true", help="rebuild even when up to date")
    _quiet(b, "print only the FMU paths")

    d = _command(sub, "build-drc", "build a native DRC FMU for a mechanism model file",
                 "drc-cosim build-drc fmus/examples/two_axis_arm.json -o TwoAxisArm.fmu", cmd_build_drc)
    d.add_argument("model_file", nargs="?", type=Path,
                   help="mechanism model file (.json or .npz, format in docs/drc.md); default: the paper's "
                        "four-bar with controller b")
    _output(d, "the FMU file to write (default: <FMU folder>/<model file name>.fmu)")
    _fmu_dir(d, "folder for the FMU when no -o is given")
    d.add_argument("--name", help="the FMU's model identifier (default: the output file name)")
    d.add_argument("--plan", choices=("builtin", "input"),
                   help="where the planned motion comes from: the built-in law (default), or inputs q_plan and "
                        "qd_plan that your planner writes")
    d.add_argument("--history", type=int, help="with --plan input: plan samples kept (default 4096)")
    d.add_argument("--force", action="store_true", help="rebuild even when up to date")
    _quiet(d, "no compiler output")

    r = _command(sub, "run", "run one scenario and write its results",
                 "drc-cosim run paper_b --set components.DRC.start.k_crank=-40 -o out/b", cmd_run)
    _scenario(r)
    _output(r, "folder for <name>.csv and <name>.status.json", "out/<scenario name>")
    _master(r)
    r.add_argument("--timing", action="store_true", help="report the time spent in each FMU's doStep and the exchange")
    r.add_argument("--debug-log", action="store_true", help="switch on every FMU log category")
    _quiet(r)

    s = _command(sub, "show", "print a scenario fully resolved (presets expanded, paths absolute)",
                 "drc-cosim show paper_b --set stop_time=2", cmd_show)
    _scenario(s)
    _output(s, "folder the results CSV would be written to", "out")

    pp = _command(sub, "paper", "reproduce the paper's section 4: five runs (inner loop alone, DRC a, b, c, the "
                  "tuned preset), metrics, figures and eigenvalues", "drc-cosim paper -o results/paper", cmd_paper)
    _output(pp, "folder for the CSVs, figures, summary tables and eigenvalues.md", "out/paper")
    _fmu_dir(pp, "FMU folder (missing or stale FMUs are built there first)")
    _stop_time(pp, "4 s")
    pp.add_argument("--jobs", type=int, default=2, help="runs in parallel processes (default: 2)")
    pp.add_argument("--no-build", action="store_true", help="do not build missing or stale FMUs")
    _quiet(pp, "no progress and no build lines; the summary is still printed")

    e = _command(sub, "eigen", "print the closed-loop eigenvalues of plant + servo + DRC (the paper's Table 2)",
                 "drc-cosim eigen -o eigenvalues.md", cmd_eigen)
    _output(e, "Markdown file to write instead of printing")

    ref = sub.add_parser("reference", help="record a run as a reference, or compare a run with one",
                         description="Record a run as a reference, or compare a run with one.", allow_abbrev=False)
    rsub = ref.add_subparsers(dest="reference_command", required=True, metavar="ACTION")
    rr = _command(rsub, "record", "run a scenario and keep its results as a reference folder",
                  "drc-cosim reference record examples/ci/scenario.toml -o examples/ci/reference "
                  "--signal plant.q", cmd_reference_record)
    _scenario(rr)
    _output(rr, "reference folder to write", required=True)
    rr.add_argument("--signal", action="append", help="signal to keep (repeatable; default: every recorded one)")
    _master(rr)
    rc = _command(rsub, "compare", "run a scenario and compare it with a reference (exit 1 when a signal leaves "
                  "the band)", "drc-cosim reference compare examples/ci/scenario.toml examples/ci/reference",
                  cmd_reference_compare)
    _scenario(rc)
    rc.add_argument("reference", help="reference folder written by 'reference record'")
    rc.add_argument("--signal", action="append", help="signal to compare (repeatable; default: all of the reference)")
    _master(rc)
    rc.add_argument("--plots", metavar="DIR", help="folder for plots of the signals outside the band "
                                                   "(default: out/<name>-vs-reference)")
    from drc_cosim.reference import BAND

    rc.add_argument("--dx", type=int, help=f"band widening in time [band samples] (default: the reference's, else "
                                           f"{BAND['dx']})")
    rc.add_argument("--dy", type=float, help=f"band widening in value [fraction of the range] (default: the "
                                             f"reference's, else {BAND['dy']})")
    rc.add_argument("--num", type=int, help=f"band samples (default: the reference's, else {BAND['num']})")

    ssp = sub.add_parser("ssp", help="SSP 1.0: export a scenario with its FMUs, validate an .ssp, run one in libcosim",
                         description="SSP 1.0: export a scenario with its FMUs, validate an .ssp, run one in libcosim.",
                         allow_abbrev=False)
    ssub = ssp.add_subparsers(dest="ssp_command", required=True, metavar="ACTION")
    se = _command(ssub, "export", "write a scenario and its FMUs as an .ssp archive (start values as parameter "
                  "bindings)", "drc-cosim ssp export paper_b -o paper_b.ssp --set components.plant.start."
                  "payload_mass=0.1", cmd_ssp_export)
    _scenario(se)
    _output(se, "the .ssp file to write", required=True)
    sv = _command(ssub, "validate", "check an .ssp against the SSP 1.0 schemas shipped with FMPy",
                  "drc-cosim ssp validate paper_b.ssp", cmd_ssp_validate)
    sv.add_argument("ssp", help="the .ssp file")
    sr = _command(ssub, "run", "run an .ssp in libcosim, its parameter bindings applied",
                  "drc-cosim ssp run paper_b.ssp --step 0.001 --stop-time 4 -o paper_b_ssp.csv", cmd_ssp_run)
    sr.add_argument("ssp", help="the .ssp file")
    sr.add_argument("--step", type=float, required=True, metavar="SECONDS", help="communication step [s]")
    _stop_time(sr, "the .ssd's")
    _output(sr, "results CSV file to write")

    t = _command(sub, "tune", "tune the DRC parameters on the nominal model and write them as a named preset",
                 "drc-cosim tune --name mine --budget 0.15 --max-tau 0.5", cmd_tune)
    t.add_argument("--name", default="tuned", help="preset name: scenarios name it as preset = \"NAME\" "
                                                  "(default: tuned)")
    t.add_argument("--objective", choices=("peak", "residual"), default="peak",
                   help="minimize the peak (default) or the common-window residual dynamic strain")
    t.add_argument("--budget", type=float, default=0.15, metavar="SECONDS",
                   help="largest added motion time [s] (default: 0.15)")
    t.add_argument("--max-tau", type=float, default=0.5, metavar="SECONDS",
                   help="largest peak delay tau [s] (default: 0.5)")
    _output(t, "folder of the run records (an interrupted search resumes from them)", "out/tune")
    t.add_argument("--preset-dir", metavar="DIR", help="write the preset here (default: the user's preset folder, "
                                                      "$DRC_COSIM_PRESETS, else ~/.local/share/drc-cosim/presets)")
    t.add_argument("--quick", action="store_true", help="search only from the middle of the grid, one round: "
                                                       "tries the command in about a minute, it does not tune")
    t.add_argument("--scheduler", metavar="ADDRESS", help="address of an existing Dask scheduler")
    t.add_argument("--workers", type=int, help="local Dask workers (default: one per core)")
    _quiet(t, "no progress output")

    g = _command(sub, "design", "design the reference correction dq from the linearized closed loop along the "
                 "path and under model errors; print damping, margins and sensitivity peaks, write a preset (exit 1 when "
                 "the target damping is not reached on every selection case)",
                 "drc-cosim design --name mine --target-zeta 0.2 --figure design.png", cmd_design)
    g.add_argument("model_file", nargs="?", type=Path,
                   help="a build-drc model file with modes and servo (default: the paper's four-bar)")
    g.add_argument("--name", help="write the design as this preset (scenarios name it as preset = \"NAME\")")
    g.add_argument("--preset-dir", metavar="DIR", help="write the preset here (default: the user's preset folder)")
    g.add_argument("--target-zeta", type=float, default=0.15,
                   help="damping ratio wanted on every target mode, in (0, 1) (default: 0.15)")
    g.add_argument("--base", default="b", help="the paper controller the preset starts from (default: b)")
    g.add_argument("--postures", type=int, default=5, help="linearization postures along the path (default: 5)")
    g.add_argument("--zp", type=float, help="the filter's damping ratio (default: chosen by the design)")
    g.add_argument("--band", type=float, default=2.5,
                   help="target modes: lightly damped modes up to BAND x the first (default: 2.5)")
    g.add_argument("--figure", metavar="FILE", help="damping-versus-posture and root-locus figure (PNG or PDF)")
    _quiet(g, "only the report")

    c = _command(sub, "compare", "compare DRC with time-matched open-loop alternatives under model error",
                 "drc-cosim compare -o out/study --study tiny", cmd_compare)
    _output(c, "output folder (its runs.jsonl is resumed)", "out/study")
    c.add_argument("--study", default="default", help="which sweep: default, or tiny (8 runs) and the others "
                                                      "of docs/comparison.md (default: default)")
    c.add_argument("--conditions", help="comma-separated subset of the study's model-error conditions")
    c.add_argument("--study-file", metavar="FILE", help="your own study (TOML) instead of --study")
    c.add_argument("--scheduler", metavar="ADDRESS", help="address of an existing Dask scheduler (tcp://host:8786)")
    c.add_argument("--workers", type=int, help="local Dask worker processes (default: one per core)")
    _stop_time(c, "3 s")
    _quiet(c, "no progress output")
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
    """The `drc-cosim` program: exit with `main`'s code, after a normal interpreter finalization."""
    sys.exit(main())


if __name__ == "__main__":
    entry()

"""drc-cosim's argument handling: one parser, one option name per thing, plain help with an example
each, overrides checked like a scenario file, exit codes. In-process (nothing here loads an FMU); the
Ctrl-C exit code 130 is tested on a real run in test_master.py."""

import argparse
import json
import shlex

import pytest

from drc_fmu import cli


@pytest.mark.parametrize("assignment, message", [
    ("stoptime=1", "--set stoptime=1: unknown key 'stoptime'; did you mean 'stop_time'"),
    ("foo.bar=1", "--set foo.bar=1: unknown key 'foo' (allowed: algorithm, components,"),
    ("stop_time=abc", "--set stop_time=abc: stop_time = 'abc': must be a number [s]"),
    ("components.DRC.strat.k=1", "components.DRC: unknown key 'strat'; did you mean 'start'"),
    ("components.drc.start.k=1", "no component 'drc' in this scenario. Did you mean 'DRC'"),
    ("stop_time", "override 'stop_time' must look like key.path=value"),
])
def test_a_bad_override_is_rejected_naming_its_key(capsys, assignment, message):
    for command in ("run", "show"):
        assert cli.main([command, "paper_b", "--set", assignment]) == cli.EXIT_BAD_INPUT
        err = capsys.readouterr().err
        assert err.startswith("error: ") and message in err, err


def test_show_prints_the_resolved_scenario_with_overrides(capsys):
    from drc_fmu.control.design import preset_start_values

    assert cli.main(["show", "paper_c", "--set", "stop_time=1.5", "--algorithm", "gauss-seidel"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert (shown["stop_time"], shown["algorithm"], shown["name"]) == (1.5, "gauss-seidel", "drc_c")
    assert shown["components"]["DRC"]["start"] == dict(preset_start_values("c"), drc_enabled=True)


COMMANDS = {"build", "build-drc", "run", "show", "paper", "eigen", "reference record", "reference compare",
            "ssp export", "ssp validate", "ssp run", "tune", "compare", "design"}


def _commands(parser=None, prefix=""):
    """{"ssp export": its parser, ...}: every leaf command of the one parser."""
    parser = parser or cli.parser()
    found = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                found.update(_commands(sub, f"{prefix}{name} ") or {f"{prefix}{name}": sub})
    return found


def test_one_parser_holds_every_command():
    assert set(_commands()) == COMMANDS


def test_the_same_thing_has_the_same_option_name_everywhere():
    for name, p in _commands().items():
        options = {o for a in p._actions for o in a.option_strings}
        assert "--out" not in options, f"{name}: --out (the project's spelling is -o/--output)"
        assert ("-o" in options) == ("--output" in options), name
        assert ("-q" in options) == ("--quiet" in options), name
        for a in p._actions:
            if "--set" in a.option_strings:
                assert a.metavar == "KEY=VALUE" and a.default == [], name
            if "--stop-time" in a.option_strings:
                assert a.type is float, name
    with_stop = {n for n, p in _commands().items() if any("--stop-time" in a.option_strings for a in p._actions)}
    assert {"run", "show", "paper", "ssp export", "ssp run", "compare", "reference record"} <= with_stop
    with_fmu_dir = {n for n, p in _commands().items() if any("--fmu-dir" in a.option_strings for a in p._actions)}
    assert {"build", "build-drc", "run", "show", "paper", "ssp export", "reference record",
            "reference compare"} <= with_fmu_dir


def test_every_command_has_plain_help_and_an_example_that_parses():
    parser = cli.parser()
    for name, p in _commands().items():
        text = p.format_help()
        assert "`" not in text, f"{name}: reST backquotes in the help"
        example = p.epilog.partition("example:")[2].strip()
        assert example.startswith(f"drc-cosim {name}"), f"{name}: example {example!r}"
        args = parser.parse_args(shlex.split(example)[1:])
        assert args.func is not None


def test_paper_help_tells_its_five_runs():
    assert "five runs" in _commands()["paper"].description


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--version"])
    assert exit_info.value.code == 0
    from importlib import metadata

    assert capsys.readouterr().out.strip() == f"drc-cosim {metadata.version('drc-cosim')}"


def test_no_library_module_imports_the_cli():
    import ast
    from pathlib import Path

    root = Path(cli.__file__).resolve().parents[1]
    offenders = []
    for path in [*(root / "drc_cosim").rglob("*.py"), *(root / "drc_fmu").rglob("*.py")]:
        if path.name in ("cli.py", "__main__.py"):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n == "drc_fmu.cli" or n.startswith("drc_fmu.cli.") for n in names):
                offenders.append(str(path.relative_to(root)))
    assert not offenders, f"library modules importing the CLI: {offenders}"


def test_ctrl_c_outside_a_run_exits_130(monkeypatch, capsys):
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "cmd_eigen", interrupted)
    assert cli.main(["eigen"]) == cli.EXIT_INTERRUPTED == 130
    assert "interrupted" in capsys.readouterr().err


def test_scenario_arguments_are_shared_and_stop_time_is_an_override():
    p = argparse.ArgumentParser()
    cli._scenario(p)
    args = p.parse_args(["x.toml", "--set", "a=1", "--set", "b=2", "--algorithm", "jacobi", "--stop-time", "2"])
    assert (args.set, cli.overrides(args)) == (["a=1", "b=2"], {"algorithm": "jacobi", "stop_time": 2.0})


def test_a_crashed_child_process_fails_the_run_and_keeps_its_rows(tmp_path, monkeypatch):
    import subprocess

    from drc_cosim.api import _run_isolated
    from drc_cosim.experiment import ComponentSpec, Experiment
    from drc_cosim.results import CsvWriter

    exp = Experiment([ComponentSpec("A", tmp_path / "A.fmu")], [], 0.1, 1.0, output=tmp_path / "run.csv", name="crash")

    def segfault(args, **kwargs):  # the child streamed three rows, then died of SIGSEGV
        with CsvWriter(exp.output, ["time", "A.y"]) as w:
            for k in range(3):
                w.write([0.1 * k, float(k)])
        return subprocess.CompletedProcess(args, -11)

    monkeypatch.setattr(subprocess, "run", segfault)
    result = _run_isolated(exp, "fmpy", "none")
    assert not result.completed and result.columns == ["time", "A.y"] and result.data.shape == (3, 2)
    assert (result.failure.status, result.failure.step, result.failure.time) == ("crashed", 2, 0.2)
    assert "the process running the FMUs died (signal 11)" in str(result.failure)


@pytest.mark.parametrize("argv, message", [
    (["--target-zeta", "1.5"], "target_zeta = 1.5 rejected: must be in (0, 1)"),
    (["--zp", "0"], "zp = 0.0 rejected: must be in (0, inf)"),
    (["--postures", "0"], "postures = 0 rejected: must be an integer >= 1"),
])
def test_design_refuses_a_bad_target_naming_it_and_exits_2(capsys, argv, message):
    assert cli.main(["design", *argv]) == cli.EXIT_BAD_INPUT
    assert message in capsys.readouterr().err


def test_an_abbreviated_option_is_refused_not_guessed(capsys):
    # argparse would take --out for --output: an old spelling must not keep working by accident
    with pytest.raises(SystemExit) as stop:
        cli.main(["run", "paper_b", "--out", "x"])
    assert stop.value.code == 2
    assert "unrecognized arguments: --out" in capsys.readouterr().err

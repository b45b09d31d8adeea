"""drc-cosim's argument handling: overrides checked like a scenario file, exit codes, the
commands other modules add. In-process (nothing here loads an FMU); the Ctrl-C exit code
130 is tested on a real run in test_master.py."""

import argparse
import json
import types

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


def test_owner_commands_are_added_and_a_missing_module_is_skipped(monkeypatch):
    sub = cli.parser()._subparsers._group_actions[0]
    assert {"reference", "ssp", "build-drc", "tune", "compare"} <= set(sub.choices)

    def fake_import(name):
        if name == "drc_cosim.not_landed":
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        if name == "drc_cosim.broken":  # exists, but imports something missing: that must surface
            raise ModuleNotFoundError("No module named 'nonexistent_dependency'", name="nonexistent_dependency")
        return types.SimpleNamespace(add_command=lambda s: s.add_parser("fake").set_defaults(func=lambda a: 0))

    monkeypatch.setattr(cli.importlib, "import_module", fake_import)
    monkeypatch.setattr(cli, "OWNER_COMMANDS", ("drc_cosim.not_landed", "drc_cosim.fake"))
    assert "fake" in cli.parser()._subparsers._group_actions[0].choices
    monkeypatch.setattr(cli, "OWNER_COMMANDS", ("drc_cosim.broken",))
    with pytest.raises(ModuleNotFoundError, match="nonexistent_dependency"):
        cli.parser()


def test_ctrl_c_outside_a_run_exits_130(monkeypatch, capsys):
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "cmd_eigen", interrupted)
    assert cli.main(["eigen"]) == cli.EXIT_INTERRUPTED == 130
    assert "interrupted" in capsys.readouterr().err


def test_scenario_arguments_are_shared():
    p = argparse.ArgumentParser()
    cli.add_scenario_arguments(p)
    args = p.parse_args(["x.toml", "--set", "a=1", "--set", "b=2", "--algorithm", "jacobi"])
    assert (args.set, cli.scenario_overrides(args)) == (["a=1", "b=2"], {"algorithm": "jacobi"})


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

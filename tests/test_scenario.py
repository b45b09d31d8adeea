"""Scenario files: extends chains, deep-merged overrides, key and value checks, path resolution,
presets by name, paper runs."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from drc_cosim.errors import CosimError, UnknownNameError
from drc_cosim.scenario import (bundled_scenarios, deep_merge, experiment_from_table, load_raw, load_scenario,
                                load_table, parse_assignment, resolve_presets)
from drc_fmu.control.motion import PAPER_MOVE

SCENARIOS = Path(__file__).resolve().parents[1] / "drc_fmu" / "paper" / "scenarios"


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text))
    return path


def test_deep_merge_merges_tables_and_replaces_the_rest():
    base = {"a": {"x": 1, "y": {"p": 1, "q": 2}}, "lst": [1, 2], "s": "base"}
    over = {"a": {"y": {"q": 20, "r": 30}}, "lst": [9], "new": 1}
    merged = deep_merge(base, over)
    assert merged == {"a": {"x": 1, "y": {"p": 1, "q": 20, "r": 30}}, "lst": [9], "s": "base", "new": 1}
    assert base["a"]["y"] == {"p": 1, "q": 2}  # inputs untouched


def test_extends_chain_with_paths_relative_to_the_defining_file(tmp_path):
    (tmp_path / "lib" / "fmus").mkdir(parents=True)
    (tmp_path / "lib" / "fmus" / "M.fmu").write_bytes(b"")
    write(tmp_path / "lib" / "base.toml", """
        step = 0.01
        stop_time = 1.0
        record = ["A.y"]
        [components.A]
        fmu = "fmus/M.fmu"
        start = { gain = 1.0, x0 = 2.0 }
        [components.B]
        fmu = "fmus/M.fmu"
        [connections]
        "A.y" = "B.u"
        """)
    write(tmp_path / "mid.toml", """
        extends = "lib/base.toml"
        stop_time = 2.0
        [components.A.start]
        gain = -3.0
        """)
    write(tmp_path / "runs" / "top.toml", """
        extends = ["../mid.toml"]
        name = "top"
        algorithm = "gauss-seidel"
        [connections]
        "B.y" = ["A.u", "C.u"]
        """)
    exp = load_scenario(tmp_path / "runs" / "top.toml", output_dir=tmp_path / "out")
    assert (exp.name, exp.step, exp.stop_time, exp.algorithm) == ("top", 0.01, 2.0, "gauss-seidel")
    assert exp.components[0].start == {"gain": -3.0, "x0": 2.0}  # deep-merged, not replaced
    assert exp.components[0].fmu == (tmp_path / "lib" / "fmus" / "M.fmu").resolve()
    assert exp.connections == [("A.y", "B.u"), ("B.y", "A.u"), ("B.y", "C.u")]
    assert exp.record == ["A.y"] and exp.output == tmp_path / "out" / "top.csv"
    # --fmu-dir: the same FMU file names from another folder
    exp2 = load_scenario(tmp_path / "runs" / "top.toml", fmu_dir=tmp_path / "elsewhere")
    assert exp2.components[1].fmu == tmp_path / "elsewhere" / "M.fmu" and exp2.output is None


def test_a_missing_fmu_is_looked_up_by_name_in_the_fmu_folder(tmp_path, monkeypatch):
    """Not next to the scenario: the FMU folder ($DRC_COSIM_FMU_DIR, else ./fmus) by file name."""
    write(tmp_path / "deep" / "er" / "s.toml", """
        step = 1.0
        stop_time = 1.0
        [components.A]
        fmu = "X.fmu"
        """)
    (tmp_path / "fmus").mkdir()
    (tmp_path / "fmus" / "X.fmu").write_bytes(b"")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DRC_COSIM_FMU_DIR", raising=False)
    assert load_scenario(tmp_path / "deep" / "er" / "s.toml").components[0].fmu == Path.cwd() / "fmus" / "X.fmu"
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "X.fmu").write_bytes(b"")
    monkeypatch.setenv("DRC_COSIM_FMU_DIR", str(tmp_path / "mine"))
    assert load_scenario(tmp_path / "deep" / "er" / "s.toml").components[0].fmu == tmp_path / "mine" / "X.fmu"
    monkeypatch.setenv("DRC_COSIM_FMU_DIR", str(tmp_path / "empty"))
    missing = load_scenario(tmp_path / "deep" / "er" / "s.toml").components[0].fmu
    assert missing == (tmp_path / "deep" / "er" / "X.fmu").resolve()
    from drc_cosim.component import check_fmu_path
    with pytest.raises(UnknownNameError, match=r"X.fmu not found. Not in the FMU folder .*empty either "
                                               r"\(\$DRC_COSIM_FMU_DIR, else ./fmus\).*drc-cosim build"):
        check_fmu_path(missing)


class FakeEntryPoint:
    def __init__(self, name, function, value="fake:function"):
        self.name, self.value, self._function = name, value, function

    def load(self):
        if isinstance(self._function, Exception):
            raise self._function
        return self._function


def test_bundled_scenarios_and_presets_come_from_the_providers(tmp_path, monkeypatch):
    """drc_cosim names no application: scenarios by name and presets by name come from entry points."""
    import drc_cosim.providers as providers

    write(tmp_path / "app" / "demo.toml", """
        step = 0.5
        stop_time = 1.0
        [components.A]
        fmu = "A.fmu"
        preset = "fast"
        parameters = "a.ssv"
        start = { x0 = 3.0 }
        """)
    (tmp_path / "app" / "a.ssv").write_text(
        '<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" '
        'name="a"><ssv:Parameters>'
        '<ssv:Parameter name="gain"><ssv:Real value="2.5"/></ssv:Parameter>'
        '<ssv:Parameter name="x0"><ssv:Real value="1.0"/></ssv:Parameter>'
        '<ssv:Parameter name="on"><ssv:Boolean value="true"/></ssv:Parameter>'
        '</ssv:Parameters></ssv:ParameterSet>')
    calls = []

    def presets(fmu, name):
        calls.append((Path(fmu).name, name))
        if name != "fast":
            raise LookupError(f"no preset {name!r}; presets are fast")
        return {"gain": 9.0, "rate": 4.0}

    groups = {providers.SCENARIOS: [FakeEntryPoint("app", lambda: [tmp_path / "app"])],
              providers.PRESETS: [FakeEntryPoint("app", presets)]}
    monkeypatch.setattr(providers, "entry_points", lambda group: groups.get(group, []))
    assert bundled_scenarios() == {"demo": tmp_path / "app" / "demo.toml"}
    exp = load_scenario("demo")
    # preset < parameter set file < explicit start
    assert exp.components[0].start == {"gain": 2.5, "rate": 4.0, "x0": 3.0, "on": True}
    assert calls == [("A.fmu", "fast")]
    with pytest.raises(UnknownNameError, match=r"components.A.preset: unknown preset 'slow': no preset 'slow'; "
                                               r"presets are fast"):
        load_scenario("demo", overrides={"components": {"A": {"preset": "slow"}}})
    with pytest.raises(UnknownNameError, match=r"scenario file .*nope not found.*Bundled scenarios \(give the name\): demo"):
        load_scenario("nope")
    groups[providers.PRESETS] = [FakeEntryPoint("broken", ImportError("no module x"), "x:y")]
    with pytest.raises(CosimError, match=r"drc_cosim.presets provider 'broken' \(x:y\) cannot be loaded: ImportError"):
        load_scenario("demo")
    groups[providers.PRESETS] = []
    with pytest.raises(UnknownNameError, match=r"no preset provider is installed"):
        load_scenario("demo")
    (tmp_path / "app" / "bad.ssv").write_text('<ParameterSet><Parameters><Parameter name="g"><Real value="x"/>'
                                              '</Parameter></Parameters></ParameterSet>')
    with pytest.raises(CosimError, match=r"bad.ssv: g = 'x' is not a valid Real"):
        load_raw_demo = load_raw(tmp_path / "app" / "demo.toml")
        del load_raw_demo["components"]["A"]["preset"]
        load_raw_demo["components"]["A"]["parameters"] = str(tmp_path / "app" / "bad.ssv")
        experiment_from_table(load_raw_demo)


def test_drc_cosim_imports_nothing_of_the_application():
    """Every drc_cosim module imports in a fresh interpreter without drc_fmu being imported."""
    import subprocess
    import sys

    code = ("import importlib, pkgutil, sys, drc_cosim\n"
            "names = [m.name for m in pkgutil.iter_modules(drc_cosim.__path__, 'drc_cosim.')]\n"
            "for name in names: importlib.import_module(name)\n"
            "bad = sorted(m for m in sys.modules if m == 'drc_fmu' or m.startswith('drc_fmu.'))\n"
            "print(len(names), bad)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    count, bad = out.stdout.split(" ", 1)
    assert int(count) >= 20 and bad.strip() == "[]", out.stdout


def test_cycles_unknown_keys_and_missing_files_are_reported(tmp_path):
    write(tmp_path / "a.toml", 'extends = "b.toml"\n')
    write(tmp_path / "b.toml", 'extends = "a.toml"\n')
    with pytest.raises(CosimError, match="cycle"):
        load_raw(tmp_path / "a.toml")
    write(tmp_path / "c.toml", "stepsize = 1\n")
    with pytest.raises(UnknownNameError, match="unknown key 'stepsize'; did you mean 'step'\\? \\(allowed: .*stop_time"):
        load_raw(tmp_path / "c.toml")
    write(tmp_path / "d.toml", '[components.A]\nfmu = "x.fmu"\nstart_values = {}\n')
    with pytest.raises(UnknownNameError, match="components.A: unknown key 'start_values'; did you mean 'start'"):
        load_raw(tmp_path / "d.toml")
    write(tmp_path / "e.toml", 'step = "fast"\n')
    with pytest.raises(CosimError, match="step = 'fast': must be a number > 0"):
        load_raw(tmp_path / "e.toml")
    with pytest.raises(UnknownNameError, match="bb.toml not found.*Did you mean 'b.toml'.*a.toml, b.toml, c.toml"):
        load_raw(tmp_path / "bb.toml")
    write(tmp_path / "f.toml", 'step = 1\n[components.A]\nfmu = "x.fmu"\n')
    with pytest.raises(CosimError, match="missing 'stop_time'"):
        experiment_from_table(load_raw(tmp_path / "f.toml"))
    write(tmp_path / "g.toml", 'step = 0.3\nstop_time = 1\n[components.A]\nfmu = "x.fmu"\n')
    with pytest.raises(CosimError, match="whole number of steps"):
        experiment_from_table(load_raw(tmp_path / "g.toml"))


def test_presets_are_named_by_data_and_explicit_values_win(tmp_path):
    from drc_fmu.control.design import preset_start_values

    write(tmp_path / "s.toml", """
        step = 1.0
        stop_time = 1.0
        [components.C]
        fmu = "x.fmu"
        preset = "c"
        start = { drc_enabled = false, I_cut = 0.5 }
        """)
    exp = load_scenario(tmp_path / "s.toml")
    expected = dict(preset_start_values("c"), drc_enabled=False, I_cut=0.5)
    assert exp.components[0].start == expected and len(expected) > 5
    table = load_raw(tmp_path / "s.toml")
    table["components"]["C"]["preset"] = "zz"
    with pytest.raises(UnknownNameError, match="components.C.preset: unknown preset 'zz'"):
        experiment_from_table(table)


def test_overrides_are_checked_like_a_file(tmp_path):
    write(tmp_path / "s.toml", """
        step = 0.1
        stop_time = 1.0
        [components.A]
        fmu = "x.fmu"
        """)
    with pytest.raises(UnknownNameError, match="--set stoptime=1: unknown key 'stoptime'; did you mean 'stop_time'"):
        load_table(tmp_path / "s.toml", assignments=["stoptime=1"])
    with pytest.raises(UnknownNameError, match="--set foo.bar=1: unknown key 'foo' \\(allowed: algorithm"):
        load_table(tmp_path / "s.toml", assignments=["foo.bar=1"])
    with pytest.raises(CosimError, match="--set stop_time=abc: stop_time = 'abc': must be a number \\[s\\]"):
        load_table(tmp_path / "s.toml", assignments=["stop_time=abc"])
    with pytest.raises(UnknownNameError, match="no component 'a' in this scenario. Did you mean 'A'"):
        load_table(tmp_path / "s.toml", {"components": {"a": {"start": {"x0": 1.0}}}})
    with pytest.raises(UnknownNameError, match="components.A: unknown key 'strat'; did you mean 'start'"):
        load_table(tmp_path / "s.toml", assignments=["components.A.strat.x0=1"])
    table = load_table(tmp_path / "s.toml", {"stop_time": 2.0}, ["components.A.start.x0=3", "algorithm=gauss-seidel"])
    assert (table["stop_time"], table["components"]["A"]["start"], table["algorithm"]) == (2.0, {"x0": 3}, "gauss-seidel")
    with pytest.raises(CosimError, match="algorithm must be one of jacobi, gauss-seidel, got 'newton'"):
        experiment_from_table(load_table(tmp_path / "s.toml", {"algorithm": "newton"}))


def test_a_table_in_python_is_a_scenario_too(tmp_path):
    (tmp_path / "M.fmu").write_bytes(b"")
    exp = load_scenario({"name": "t", "step": 0.5, "stop_time": 1.0,
                         "components": {"A": {"fmu": str(tmp_path / "M.fmu"), "start": {"x0": 1.0}}},
                         "connections": {"A.y": "A.u"}})
    assert (exp.name, exp.n_steps, exp.connections, exp.components[0].start) == ("t", 2, [("A.y", "A.u")], {"x0": 1.0})
    with pytest.raises(UnknownNameError, match="unknown key 'stop'; did you mean 'step' or 'stop_time'"):
        load_scenario({"step": 0.5, "stop": 1.0})


def test_command_line_overrides_parse_as_toml():
    assert parse_assignment("components.DRC.start.k_crank=2.5") == {"components": {"DRC": {"start": {"k_crank": 2.5}}}}
    assert parse_assignment('connections."A.y"="B.u"') == {"connections": {"A.y": "B.u"}}
    assert parse_assignment("algorithm=gauss-seidel") == {"algorithm": "gauss-seidel"}
    assert parse_assignment("record=['a.b', 'c.d']") == {"record": ["a.b", "c.d"]}
    with pytest.raises(CosimError, match="key.path=value"):
        parse_assignment("stop_time")


def test_the_four_paper_runs_share_everything_but_the_controller():
    tables = {n: load_raw(SCENARIOS / f"paper_{n}.toml") for n in ("inner", "a", "b", "c")}
    base = tables["inner"]
    for name, t in tables.items():
        assert t["connections"] == {"DRC.q_ref": "plant.q_ref", "plant.strain_crank": "DRC.strain_crank",
                                    "plant.strain_follower": "DRC.strain_follower"}
        for key in ("step", "stop_time", "algorithm", "record"):
            assert t[key] == base[key]
        assert (t["step"], t["algorithm"]) == (1e-3, "jacobi")
        start = resolve_presets("DRC", t["components"]["DRC"])
        # the move is the paper's, written nowhere in the scenarios: it comes with the preset
        for key in ("q_start", "q_end", "t_start", "t_motion", "profile"):
            assert start[key] == getattr(PAPER_MOVE, key), key
        assert start["drc_enabled"] is (name != "inner")
        assert t["components"]["plant"] == base["components"]["plant"]
    assert [tables[n]["components"]["DRC"]["preset"] for n in "abc"] == ["a", "b", "c"]


def test_paper_presets_come_from_the_design_module():
    from drc_fmu.control.design import PAPER_GAINS, preset_start_values

    exps = {n: load_scenario(SCENARIOS / f"paper_{n}.toml") for n in "abc"}
    for n, exp in exps.items():
        start = exp.components[0].start
        assert start == dict(preset_start_values(n), drc_enabled=True)
    # the paper's gain ratios 160 : 125 : 100 survive the rescaling
    ratio = exps["a"].components[0].start["k_crank"] / exps["c"].components[0].start["k_crank"]
    assert ratio == pytest.approx(PAPER_GAINS["a"] / PAPER_GAINS["c"])


def test_the_paper_job_measures_the_move_its_runs_plan(tmp_path):
    from drc_fmu.paper.job import load_paper, maneuver

    job = load_paper()
    assert job["maneuver"] == {k: getattr(PAPER_MOVE, k) for k in ("q_start", "q_end", "t_start", "t_motion")}
    assert all(run["maneuver"] == job["maneuver"] for run in job["runs"])
    # a scenario that moves elsewhere is measured on its own move, read from its start values
    moved = write(tmp_path / "moved.toml", f"""
        extends = "{(SCENARIOS / 'paper_b.toml').as_posix()}"
        [components.DRC.start]
        q_end = 0.5
        t_start = 0.25
        """)
    assert maneuver(moved, "DRC") == dict(job["maneuver"], q_end=0.5, t_start=0.25)

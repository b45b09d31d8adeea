"""The DelayedReferenceControl FMU from FMPy, each scenario in a fresh interpreter."""

import csv
import math
import zipfile
import xml.etree.ElementTree as ET

import pytest

from helpers import FMU_PRELUDE, PROJECT, fmpy_cli, run_json

STRAINS_CSV = PROJECT / "fmus" / "examples" / "strains.csv"


@pytest.fixture(scope="module")
def drc_fmu(tmp_path_factory):
    from drc_fmu.fmi.build import build

    out = tmp_path_factory.mktemp("drc_fmu")
    return build(["DelayedReferenceControl"], out=out, force=True, quiet=True)[0]


DRIVER = FMU_PRELUDE + """
OUT = ["q_ref", "qd_ref", "tau", "l", "beta"]

def strain(t):
    return (2.2e-4 + 1.5e-4 * math.sin(52 * t) * (t > 0.5), -2e-5 + 1e-5 * math.cos(52 * t))

def step(f, k, h):
    t = k * h
    f.setReal([vr["strain_crank"], vr["strain_follower"]], list(strain(t)))
    f.doStep(t, h)
    return f.getReal([vr[n] for n in OUT])

out = {{}}
{body}
print(json.dumps(out))
"""


def drive(fmu, body):
    return run_json(DRIVER.format(fmu=fmu, body=body), timeout=300)


def test_fmpy_validate_and_declared_variables(drc_fmu):
    proc = fmpy_cli("validate", str(drc_fmu))
    assert proc.returncode == 0 and "No problems found" in proc.stdout, proc.stdout + proc.stderr
    with zipfile.ZipFile(drc_fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    sv = {v.get("name"): v for v in root.iter("ScalarVariable")}
    for name, causality, unit in [("strain_crank", "input", "1"), ("strain_follower", "input", "1"),
                                  ("q_ref", "output", "rad"), ("qd_ref", "output", "rad/s"),
                                  ("tau", "output", "s"), ("l", "output", "s"),
                                  ("beta", "output", "rad/s"), ("I_cut", "parameter", "rad/s"),
                                  ("t_motion", "parameter", "s"), ("sample_period", "parameter", "s")]:
        assert sv[name].get("causality") == causality
        assert sv[name].find("Real").get("unit") == unit
    assert {f"M_ER[{i}]" for i in range(1, 16)} <= set(sv) and "M_ER[16]" not in sv
    assert {"Omega[15]", "g[15]", "k_crank", "k_follower", "psi", "q_start", "q_end",
            "t_start", "accel_fraction"} <= set(sv)
    assert sv["drc_enabled"].find("Boolean") is not None
    assert sv["profile"].find("String").get("start") == "trapezoidal"


def test_fmu_equals_the_python_core_and_rolls_back_bit_exactly(drc_fmu):
    out = drive(drc_fmu, """
f = new("a"); init(f)
first = [step(f, k, 1e-3) for k in range(700)]
state = f.getFMUstate()
blob = f.serializeFMUstate(state)
rest = [step(f, k, 1e-3) for k in range(700, 2000)]
f.setFMUstate(state)
replay = [step(f, k, 1e-3) for k in range(700, 2000)]
f.setFMUstate(f.deSerializeFMUstate(blob))
replay2 = [step(f, k, 1e-3) for k in range(700, 2000)]
out["same"] = rest == replay == replay2
out["run"] = first + rest
f.reset(); init(f)
out["after_reset"] = [step(f, k, 1e-3) for k in range(2000)]
f.terminate(); f.freeInstance()
""")
    assert out["same"]
    assert out["after_reset"] == out["run"]
    # the FMU is a thin adapter: same numbers as the core with the same defaults
    from drc_fmu.control.design import parameter_set
    from drc_fmu.control.drc import DelayedReferenceControl

    c = DelayedReferenceControl(parameter_set("b"))
    strain = lambda t: (2.2e-4 + 1.5e-4 * math.sin(52 * t) * (t > 0.5), -2e-5 + 1e-5 * math.cos(52 * t))
    core = [list(c.step(k * 1e-3, 1e-3, strain(k * 1e-3))) for k in range(2000)]
    assert out["run"] == core
    assert max(abs(r[2]) for r in core) > 1e-3 and core[-1][0] == 0.7


def test_two_instances_in_one_process_are_independent(drc_fmu):
    out = drive(drc_fmu, """
a = new("a"); init(a)
b = new("b"); init(b, {"k_crank": -30.0, "profile": "cycloidal", "q_end": 1.0})
mixed_a, mixed_b = [], []
for k in range(2000):
    mixed_a.append(step(a, k, 1e-3)); mixed_b.append(step(b, k, 1e-3))
c = new("c"); init(c)
out["solo_a"] = [step(c, k, 1e-3) for k in range(2000)]
out["a"], out["b"] = mixed_a, mixed_b
""")
    assert out["a"] == out["solo_a"]
    assert out["b"] != out["a"] and out["b"][-1][0] == 1.0


BAD = [
    ("strain_crank", "float('nan')", "strain_crank = nan"),
    ("strain_follower", "float('inf')", "strain_follower = inf"),
    ("psi", "-1e-3", "[0, inf)"),
    ("I_cut", "-0.1", "[0, inf)"),
    ("t_motion", "0.0", "(0, inf)"),
    ("accel_fraction", "0.6", "(0, 0.5]"),
    ("accel_fraction", "0.0", "(0, 0.5]"),
    ("sample_period", "0.0", "(0, inf)"),
    ("sample_period", "-1e-3", "(0, inf)"),
    ("q_end", "0.0", "q_start"),
    ("profile", "'sine'", "trapezoidal"),
]


@pytest.mark.parametrize("name, value, text", BAD, ids=[f"{b[0]}={b[1]}" for b in BAD])
def test_bad_values_give_discard_and_a_message_never_nan(drc_fmu, name, value, text):
    is_input = name.startswith("strain")
    out = drive(drc_fmu, f"""
f = new("x")
statuses = []
def attempt(fn):
    try:
        fn(); statuses.append(0)
    except Exception as exc:
        statuses.append(getattr(exc, "status", -1))
if {is_input}:
    init(f)
    for k in range(600):
        step(f, k, 1e-3)
    setter = f.setReal
    attempt(lambda: setter([vr["{name}"]], [{value}]))
    attempt(lambda: f.doStep(0.6, 1e-3))
else:
    f.setupExperiment(startTime=0.0); f.enterInitializationMode()
    setter = {{"Real": f.setReal, "String": f.setString}}[types["{name}"]]
    attempt(lambda: setter([vr["{name}"]], [{value}]))
    attempt(f.exitInitializationMode)
    attempt(lambda: f.doStep(0.0, 1e-3))
out["statuses"] = statuses
out["outputs"] = f.getReal([vr[n] for n in OUT])
out["log"] = [m for _, _, m in LOG]
""")
    assert out["statuses"][-1] == 2, out                      # fmi2Discard, not Fatal
    assert all(s in (0, 2) for s in out["statuses"])
    assert all(math.isfinite(x) for x in out["outputs"])
    assert any(name in m and text in m for m in out["log"]), out["log"]


def test_cli_replay_of_recorded_strains(drc_fmu, tmp_path):
    result = tmp_path / "drc.csv"
    proc = fmpy_cli("simulate", str(drc_fmu), "--input-file", str(STRAINS_CSV),
                    "--output-interval", "0.001", "--stop-time", "3",
                    "--output-variables", "q_ref", "tau", "l", "beta", "--output-file", str(result))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    with open(result) as fh:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]
    # same samples as the Python core fed with the CSV values at the step starts
    from drc_fmu.control.design import parameter_set
    from drc_fmu.control.drc import DelayedReferenceControl

    with open(STRAINS_CSV) as fh:
        strains = [(float(r["strain_crank"]), float(r["strain_follower"])) for r in csv.DictReader(fh)]
    c = DelayedReferenceControl(parameter_set("b"))
    core = [c.step(k * 1e-3, 1e-3, strains[k]) for k in range(3000)]
    by_time = {round(r["time"], 6): r for r in rows}
    for k in (499, 800, 1100, 2999):
        r = by_time[round((k + 1) * 1e-3, 6)]
        assert [r["q_ref"], r["tau"], r["l"], r["beta"]] == pytest.approx(
            [core[k][0], core[k][2], core[k][3], core[k][4]], rel=1e-12, abs=1e-15)
    assert rows[-1]["q_ref"] == 0.7 and rows[-1]["tau"] > 0.0

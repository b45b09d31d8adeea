"""Fuzz an FMU's FMI 2.0 entry points with libFuzzer (``fuzz_fmi_calls.c``), then measure coverage.

Run::

    nice -n 10 python benchmarks/fuzz/run_fuzz.py fmus/DelayedReferenceControl.fmu --seconds 600
    nice -n 10 python benchmarks/fuzz/run_fuzz.py fmus/FlexibleFourBar.fmu --seconds 600

The DRC FMU is a source FMU: its ``<SourceFiles>`` are compiled. The plant FMU is a Python FMU
of this project (no ``sources/``): the same C core with the Python backend is compiled from this
checkout with the FMU's GUID and variable table (`drc_fmu.fmi.build.python_sources`) and linked
with libpython; its instances load the model from the unzipped FMU's ``resources/``, so the
sanitizers see the C code (core, backend, harness) and Python runs the model as in any host.
A Python FMU of a model script (``tests/fmus/cosim_test_integrator.py``, built by
``drc_fmu.fmi.build.build_python_fmu``) works the same: a light model reaches the backend's
paths hundreds of times faster than the plant, whose every input builds a finite-element model.

What it does, in ``--out`` (default ``benchmarks/fuzz/out/<model>/``, not in git):

1. unzips the FMU, reads the GUID, the model identifier, the number of value references and the
   ``<SourceFiles>`` of ``<CoSimulation>`` (or, for a Python FMU, the sources of the checkout);
2. compiles those sources together with the harness by clang with
   ``-fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all`` (every UB report is a crash);
3. writes a seed corpus (a few well-formed sessions: instantiate, setup, start values, initialize,
   many steps with strains, states, reset), runs libFuzzer for ``--seconds`` in fork mode with one
   job, going on after crashes and timeouts (``-ignore_crashes=1``), and re-runs every artifact to
   name it by its sanitizer summary line (``distinct_findings``);
4. rebuilds with ``-fprofile-instr-generate -fcoverage-mapping``, replays the final corpus and
   reports line/region/branch coverage of the FMU's own sources with ``llvm-cov``;
5. writes ``summary.json`` (tool versions, command, duration, executions, libFuzzer's edge
   coverage, source coverage, crashes with their artifact files) and prints it.

The harness flags and what it decodes are described in ``fuzz_fmi_calls.c``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import struct
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy

HERE = Path(__file__).resolve().parent
HARNESS = HERE / "fuzz_fmi_calls.c"
HEADERS = Path(fmpy.__file__).parent / "c-code"     # FMI 2.0 headers (FMPy pins them)
SANITIZE = ["-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=all"]
# --mask-known: the findings already reported (docs/conformance.md) stop being crashes, so that a
# run spends its time looking for new ones: the float->int64 overflow of the sample count is
# made recoverable and suppressed in drc_law.c, and the harness logger prints the FMU's message
# verbatim instead of expanding it as a format.
MASK_FLAGS = ["-fsanitize-recover=float-cast-overflow"]
MASK_SUPPRESSIONS = "float-cast-overflow:drc_law.c\n"
COVERAGE = ["-fsanitize=fuzzer", "-fprofile-instr-generate", "-fcoverage-mapping"]


def model_facts(fmu_dir: Path, work: Path) -> dict:
    """GUID, model identifier, source files (absolute), compiler flags and value-reference count of
    an unzipped FMU: a source FMU's ``<SourceFiles>``, or a Python FMU's from this checkout."""
    root = ET.parse(fmu_dir / "modelDescription.xml").getroot()
    cosim = root.find("CoSimulation")
    if cosim is None:
        raise SystemExit(f"{fmu_dir}: no <CoSimulation>: not a co-simulation FMU")
    variables = list(root.iter("ScalarVariable"))
    vrs = [int(v.get("valueReference")) for v in variables]

    def refs(causality, kind):
        return [int(v.get("valueReference")) for v in variables
                if v.get("causality") == causality and v.find(kind) is not None]

    facts = {"guid": root.get("guid"), "model_identifier": cosim.get("modelIdentifier"),
             "n_vr": max(vrs) + 1 if vrs else 1, "flags": [f"-I{fmu_dir / 'sources'}", f"-I{HEADERS}"],
             "resources": None, "python": False, "inputs": refs("input", "Real"),
             "parameters": refs("parameter", "Real"),
             "strings": [int(v.get("valueReference")) for v in variables if v.find("String") is not None]}
    sources = [f.get("name") for f in cosim.iter("File")]
    if sources:
        facts["sources"] = [str(fmu_dir / "sources" / s) for s in sources]
        return facts
    if not (fmu_dir / "resources" / "slavemodule.txt").is_file():
        raise SystemExit(f"{fmu_dir}: neither <SourceFiles> nor a Python model in resources/: nothing to compile")
    from drc_fmu.fmi.build import FMUS, python_sources

    # the project's FMU of that name, or the model script the FMU carries (a test or user model)
    model = facts["model_identifier"]
    module = (fmu_dir / "resources" / "slavemodule.txt").read_text().strip()
    script = fmu_dir / "resources" / f"{module}.py"
    source = None if model in FMUS else script
    python = python_sources(model, facts["guid"], work / "python_sources", source)
    if python["n_vars"] != len(vrs):
        raise SystemExit(f"{fmu_dir} has {len(vrs)} variables, this checkout's {facts['model_identifier']} "
                         f"{python['n_vars']}: rebuild the FMU from this checkout (drc-cosim build --force)")
    facts.update(sources=[str(p) for p in python["sources"]], python=True,
                 flags=[*(f"-I{d}" for d in python["include"]), *python["defines"]], libs=python["libs"],
                 resources=(fmu_dir / "resources").as_uri())
    return facts


def compile_fuzzer(facts: dict, exe: Path, flags: list[str], cc: str) -> list[str]:
    """Compile the harness with the FMU's sources; return the command (for the record)."""
    resources = [f'-DFUZZ_RESOURCES="{facts["resources"]}"'] if facts["resources"] else []
    cmd = [cc, "-g", "-O1", *flags, *facts["flags"], f'-DFUZZ_GUID="{facts["guid"]}"',
           f"-DFUZZ_N_VR={facts['n_vr']}", *resources, *facts["sources"], str(HARNESS),
           *facts.get("libs", []), "-lm", "-o", str(exe)]
    subprocess.run(cmd, check=True)
    return cmd


# ---- seed corpus: byte strings the harness decodes as well-formed sessions ----

def _moderate(x_milli: int) -> bytes:
    """real_value() bytes for x_milli * 1e-3 (x_milli in int8 range)."""
    return bytes([150, x_milli & 0xFF, 0])


def _raw(x: float) -> bytes:
    return bytes([250]) + struct.pack(">d", x)


def _call(op: int, slot: int = 0, vrs: tuple[int, ...] = (), body: bytes = b"") -> bytes:
    return bytes([op, slot, len(vrs), *vrs]) + body


def seeds(n_vr: int, inputs: list[int], parameters: list[int], strings: list[int]) -> dict[str, bytes]:
    """A few well-formed sessions of the FMU at hand (its Real inputs, Real parameters and String
    variables by value reference): a run through the move, parameters, states, bad values, huge
    steps, every value reference set small in turn, two instances, calls out of order."""
    setup = _call(0, body=b"\x00") + _call(2, vrs=(), body=b"\x00\x00" + _raw(0.0) * 3)
    init = _call(3) + _call(4)
    ins = tuple(inputs[:4])
    two, four = ins[:2], ins
    signals = lambda k, vrs: _call(5, vrs=vrs, body=b"".join(  # noqa: E731
        _moderate(k if i % 2 == 0 else -k) for i in range(len(vrs))))
    step = _call(15, body=b"\x00\x00\x00")                       # 1 ms from the FMU's time
    run_on = _call(17, body=b"\xff")                               # 256 steps of 1 ms
    run = b"".join(signals(k % 100, two) + step for k in range(60))
    params = b"".join(_call(5, vrs=(v,), body=_moderate(3)) for v in parameters[:40])
    state = _call(18, body=b"\x00") + run[:200] + _call(21, body=bytes([0, 0, 1, 0, 1, 0])) + _call(19, body=b"\x00")
    return {
        "normal": setup + init + run + _call(22, body=b"\x01") + _call(1),
        "parameters": setup + params + init + run,
        "state": setup + init + run[:300] + state + run[:300],
        "bad_values": setup + init + _call(5, vrs=two[:1], body=b"\x00") + step + _call(22, body=b"\x00")
        + init + run[:100],
        "strings": setup + _call(10, vrs=tuple(strings[:8]), body=bytes(range(len(strings[:8])))) + init + run[:100],
        "through_the_move": setup + init + signals(5, two) + run_on * 2 + signals(-5, two) + run_on * 2
        + _call(18, body=b"\x00") + run_on + _call(21, body=bytes([0, 0, 1, 0, 1, 0])) + _call(19, body=b"\x00")
        + run_on,
        "all_inputs": setup + init + b"".join(signals(k % 100, four) + step for k in range(80)),  # planner inputs
        "out_of_order": step + init + _call(4) + setup + step + _call(1) + step,
        "two_instances": setup + _call(0, slot=1, body=b"\x00") + init + _call(3, slot=1)
        + _call(4, slot=1) + run[:200] + _call(15, slot=1, body=b"\x00\x00\x00") + _call(1, slot=1),
        # huge steps (refused: the DRC's sample bound, the plant's internal-step bound), then a reset
        "huge_steps": setup + init + _call(15, body=bytes([200]) + _raw(1e300) + b"\x00\x00") + _call(22, body=b"\x00")
        + setup + init + _call(15, body=bytes([200]) + _raw(1e6) + b"\x00\x00"),
        # every value reference in turn set to a small value before initialization: a model that
        # refuses the combination (a linkage that does not assemble) answers in ExitInitializationMode
        "each_value_small": setup + b"".join(_call(22, body=b"\x00") + _call(3) + _call(5, vrs=(v,), body=_raw(1e-3))
                                             + _call(4) + step for v in range(min(n_vr, 48))),
    }


# ---- runs ----

def tool_version(cmd: str) -> str:
    out = subprocess.run([cmd, "--version"], capture_output=True, text=True).stdout
    return out.splitlines()[0] if out else "unknown"


def run_fuzzer(exe: Path, corpus: Path, crashes: Path, seconds: int, log: Path, env: dict,
               timeout: int = 10) -> list[str]:
    """libFuzzer in fork mode (one job): it goes on after a crash, so one run finds several bugs."""
    cmd = [str(exe), str(corpus), "-fork=1", "-ignore_crashes=1", "-ignore_timeouts=1", "-ignore_ooms=1",
           f"-max_total_time={seconds}", "-print_final_stats=1", f"-artifact_prefix={crashes}/",
           "-max_len=4096", f"-timeout={timeout}", "-rss_limit_mb=2048", "-use_value_profile=1"]
    with open(log, "w") as f:
        subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env)
    return cmd


def run_fuzzer_in_process(exe: Path, corpus: Path, crashes: Path, seconds: int, log: Path, env: dict,
                          timeout: int) -> list[str]:
    """libFuzzer in one process, started again after each crash until `seconds` are spent.

    For a Python FMU: fork mode's jobs are short processes, each of which would spend its time
    starting the interpreter and importing numpy and scipy under ASan (seconds); one process
    starts them once and runs every input after that.
    """
    cmd = [str(exe), str(corpus), "-print_final_stats=1", f"-artifact_prefix={crashes}/", "-max_len=4096",
           f"-timeout={timeout}", "-rss_limit_mb=4096", "-use_value_profile=1"]
    end = time.time() + seconds
    with open(log, "w") as f:
        while (left := int(end - time.time())) > timeout:
            f.write(f"#### run_fuzz: in-process run, {left} s left\n")
            f.flush()
            subprocess.run([*cmd, f"-max_total_time={left}"], stdout=f, stderr=subprocess.STDOUT, env=env)
    return [*cmd, f"-max_total_time={seconds} (restarted after each crash)"]


SANITIZER_ENV = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=1",
                 "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}
# A Python FMU: no LeakSanitizer. The interpreter is started once per process and never finalized
# (python/model.c says why), and Python keeps most objects in pymalloc's mmap'd arenas, which LSan
# does not scan, so every numpy buffer they point to would be reported as lost. (PYTHONMALLOC=malloc
# would let LSan trace them but makes each step tens of times slower.) The C code's leaks are
# memcheck's job: tests/test_plant_fmu.py runs the C host under valgrind.
PYTHON_ENV = {"ASAN_OPTIONS": "detect_leaks=0:abort_on_error=1"}


def parse_log(text: str) -> dict:
    """Executions, coverage and counts from a libFuzzer log.

    Fork mode: the last status line '#N: cov: C ft: F corp: K exec/s E oom/timeout/crash: a/b/c
    time: Ts'. In-process runs (restarted after crashes): their final stats summed, the last
    run's coverage line, crashes counted from the sanitizer reports.
    """
    last = re.findall(r"#(\d+): cov: (\d+) ft: (\d+) corp: (\d+) exec/s (\d+) "
                      r"oom/timeout/crash: (\d+)/(\d+)/(\d+) time: (\d+)s", text)
    if last:
        n, cov, ft, corp, eps, oom, timeout, crash, secs = (int(x) for x in last[-1])
        return {"executions": n, "fuzzing_seconds": secs, "executions_per_second": round(n / max(secs, 1)),
                "coverage_counters": cov, "features": ft, "corpus_size": corp,
                "ooms": oom, "timeouts": timeout, "crashes_total": crash}
    units = [int(x) for x in re.findall(r"stat::number_of_executed_units: (\d+)", text)]
    secs = sum(int(x) for x in re.findall(r"Done \d+ runs in (\d+) second", text))
    cov = re.findall(r"#\d+\s+\w+\s+cov: (\d+) ft: (\d+) corp: (\d+)", text)
    if not units and not cov:
        return {"executions": 0}
    result = {"executions": sum(units), "in_process_runs": text.count("#### run_fuzz: in-process run"),
              "timeouts": text.count("ALARM: working on the last Unit for"),
              "crashes_total": len(re.findall(r"^==\d+==ERROR: |^SUMMARY: UndefinedBehaviorSanitizer", text, re.M))}
    if cov:
        result.update(coverage_counters=int(cov[-1][0]), features=int(cov[-1][1]), corpus_size=int(cov[-1][2]))
    if secs:
        result.update(fuzzing_seconds=secs, executions_per_second=round(sum(units) / secs, 2))
    return result


def classify(exe: Path, artifact: Path, env: dict, timeout: int = 10) -> str:
    """Re-run one crash file; the sanitizer's one-line summary (dedupes the artifacts).

    A timeout file is named by its longest fmi2DoStep (FUZZ_TRACE, the FMU not called for it)
    instead: re-running it would take as long again.
    """
    if artifact.name.startswith("timeout-"):
        return f"timeout: one input ran > {timeout} s (-timeout={timeout})"
    if artifact.name.startswith("slow-unit-"):
        return "slow unit: one input ran > 10 s (libFuzzer's -report_slow_units; not a crash)"
    try:
        proc = subprocess.run([str(exe), str(artifact)], capture_output=True, text=True, timeout=60, env=env)
        out = proc.stdout + proc.stderr
    except subprocess.TimeoutExpired:
        return "timeout: one input ran > 60 s"
    m = re.search(r"^SUMMARY: (.*)$", out, re.MULTILINE) or re.search(r"^(==\d+== ?ERROR: .*)$", out, re.MULTILINE)
    line = m.group(1) if m else f"no sanitizer report (exit {proc.returncode})"
    return re.sub(r"/\S*/sources/", "sources/", line)


def source_coverage(facts: dict, corpus: Path, out: Path, cc: str, env: dict) -> dict:
    """Replay the corpus on a coverage build; line/region/branch coverage of the FMU's sources.

    `env` is the fuzzing run's (a masked finding must not crash the replay: the profile is
    written at exit).
    """
    exe = out / "fuzz_coverage"
    compile_fuzzer(facts, exe, COVERAGE, cc)
    profraw = out / "coverage.profraw"
    subprocess.run([str(exe), str(corpus), "-runs=0"], capture_output=True,
                   env={**env, "LLVM_PROFILE_FILE": str(profraw)})
    profdata = out / "coverage.profdata"
    subprocess.run(["llvm-profdata", "merge", "-sparse", str(profraw), "-o", str(profdata)], check=True)
    files = facts["sources"]
    report = subprocess.run(["llvm-cov", "export", str(exe), f"-instr-profile={profdata}",
                             "-summary-only", *files], capture_output=True, text=True, check=True)
    totals = {}
    for entry in json.loads(report.stdout)["data"][0]["files"]:
        for kind in ("lines", "regions", "branches", "functions"):
            s = entry["summary"][kind]
            t = totals.setdefault(kind, [0, 0])
            t[0] += s["covered"]
            t[1] += s["count"]
    text = subprocess.run(["llvm-cov", "report", str(exe), f"-instr-profile={profdata}", *files],
                          capture_output=True, text=True).stdout
    (out / "coverage.txt").write_text(text)
    return {k: {"covered": c, "count": n, "percent": round(100.0 * c / n, 1) if n else None}
            for k, (c, n) in totals.items()}


def write_record(summary: dict, fmu: Path, seconds: int, path: Path) -> None:
    """The figures docs quote (a committed record under docs/data names its command)."""
    keep = ("sources", "clang", "executions", "fuzzing_seconds", "executions_per_second", "in_process_runs",
            "corpus_size", "timeouts", "crashes_total", "artifacts_total", "source_coverage", "distinct_findings")
    record = {"command": f"nice -n 10 python benchmarks/fuzz/run_fuzz.py {fmu} --seconds {seconds} "
                         f"--record {path}", "fmu": fmu.stem, **{k: summary[k] for k in keep if k in summary}}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=2) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("fmu", type=Path)
    ap.add_argument("--seconds", type=int, default=600)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--cc", default="clang")
    ap.add_argument("--mask-known", action="store_true", help="suppress the findings already reported")
    ap.add_argument("--max-classified", type=int, default=12, help="artifacts re-run to name them")
    ap.add_argument("--timeout", type=int, help="seconds one input may run (default 10; 60 for a Python FMU)")
    ap.add_argument("--record", type=Path, help="also write the figures (and this command) to this JSON file")
    args = ap.parse_args(argv)
    if shutil.which(args.cc) is None:
        raise SystemExit(f"{args.cc} not found: apt-get install -y clang")
    out = (args.out or HERE / "out" / args.fmu.stem).resolve()
    if out.exists():
        shutil.rmtree(out)
    src_root = out / "fmu"
    with zipfile.ZipFile(args.fmu) as z:
        z.extractall(src_root)
    facts = model_facts(src_root, out)
    timeout = args.timeout or (60 if facts["python"] else 10)
    corpus, crashes = out / "corpus", out / "crashes"
    corpus.mkdir(parents=True)
    crashes.mkdir()
    for name, data in seeds(facts["n_vr"], facts["inputs"], facts["parameters"], facts["strings"]).items():
        (corpus / f"seed_{name}").write_bytes(data)
    exe = out / "fuzz_fmi_calls"
    env = {**os.environ, **SANITIZER_ENV, **(PYTHON_ENV if facts["python"] else {})}
    flags = list(SANITIZE)
    if args.mask_known:
        (out / "ubsan.supp").write_text(MASK_SUPPRESSIONS)
        flags += MASK_FLAGS
        env["UBSAN_OPTIONS"] += f":suppressions={out / 'ubsan.supp'}"
        env["FUZZ_LOG_VERBATIM"] = "1"
    build_cmd = compile_fuzzer(facts, exe, flags, args.cc)
    log = out / "fuzz.log"
    t0 = time.time()
    runner = run_fuzzer_in_process if facts["python"] else run_fuzzer
    run_cmd = runner(exe, corpus, crashes, args.seconds, log, env, timeout)
    wall = time.time() - t0
    summary = {
        "fmu": str(args.fmu), "guid": facts["guid"], "sources": [re.sub(r"^.*/(drc_fmu|sources)/", r"\1/", s)
                                                                 for s in facts["sources"]],
        "clang": tool_version(args.cc), "llvm_cov": tool_version("llvm-cov"),
        "build": " ".join(build_cmd), "run": " ".join(run_cmd),
        "wall_seconds": round(wall, 1), **parse_log(log.read_text(errors="replace")),
        "masked_known_findings": args.mask_known,
        "artifacts_total": len(list(crashes.iterdir())),
        "artifacts": {p.name: classify(exe, p, env, timeout)
                      for p in sorted(crashes.iterdir())[:args.max_classified]},
        "source_coverage": source_coverage(facts, corpus, out, args.cc, env),
    }
    summary["distinct_findings"] = sorted(set(v for v in summary["artifacts"].values() if not v.startswith("slow")))
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    if args.record:
        write_record(summary, args.fmu, args.seconds, args.record)
    return 1 if summary["distinct_findings"] else 0


if __name__ == "__main__":
    sys.exit(main())

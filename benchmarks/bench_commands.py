"""What the README's set-up commands take: the paper job from an empty folder, and the quick test subset.

    python benchmarks/bench_commands.py --json docs/data/command_times.json

Three runs, each in a fresh process, wall and CPU seconds (the process and its children, ``getrusage``):

- ``paper_first``: ``drc-cosim paper -o results/paper`` in an empty folder with an empty per-user cache
  (``XDG_CACHE_HOME``): both FMU builds and the plant kernel's compilation included, as after the install;
- ``paper_built``: the same command again in that folder (FMUs and kernel built);
- ``quick_subset``: ``python -m pytest -m "not fmu and not slow" -q`` from the checkout on one core
  (``taskset -c 0`` when available, no xdist), as the README states it.

The README quotes these figures by marker. Wall seconds depend on the machine's load, which the record
states before and after; CPU seconds much less.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
COMMAND = "python benchmarks/bench_commands.py --json docs/data/command_times.json"


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed(cmd: list[str], cwd: Path, env: dict) -> dict:
    """Run `cmd`; its wall and CPU seconds (it and every process it started). Fails loudly on a non-zero exit."""
    cpu, start = _children_cpu(), time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - start, _children_cpu() - cpu
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    shown = [Path(w).name if os.path.isabs(w) else (shlex.quote(w) if " " in w else w) for w in cmd]
    return {"command": " ".join(shown), "wall_seconds": round(wall, 1), "cpu_seconds": round(cpu, 1)}


def measure() -> dict:
    drc_cosim = shutil.which("drc-cosim") or sys.exit("drc-cosim is not on PATH: install the project first")
    out = {"command": COMMAND, "cores": os.cpu_count(), "load_average_before": round(os.getloadavg()[0], 2)}
    with tempfile.TemporaryDirectory(prefix="drc_bench_commands_") as tmp:
        work, cache = Path(tmp) / "user", Path(tmp) / "cache"
        work.mkdir()
        env = {k: v for k, v in os.environ.items() if not k.startswith("DRC_COSIM")}
        env.update(XDG_CACHE_HOME=str(cache), MPLBACKEND="Agg")
        paper = [drc_cosim, "paper", "-o", "results/paper"]
        out["paper_first"] = timed(paper, work, env)
        out["paper_built"] = timed(paper, work, env)
    one_core = ["taskset", "-c", "0"] if shutil.which("taskset") else []
    quick = [*one_core, sys.executable, "-m", "pytest", "-m", "not fmu and not slow", "-q", "-p", "no:cacheprovider",
             "-p", "no:xdist"]
    out["quick_subset"] = timed(quick, REPO, dict(os.environ))
    out["load_average_after"] = round(os.getloadavg()[0], 2)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="write the record here")
    args = parser.parse_args(argv)
    record = measure()
    for name in ("paper_first", "paper_built", "quick_subset"):
        r = record[name]
        print(f"{name:14s} {r['wall_seconds']:7.1f} s wall {r['cpu_seconds']:7.1f} s CPU   {r['command']}")
    print(f"load average {record['load_average_before']} before, {record['load_average_after']} after, "
          f"{record['cores']} cores")
    if args.json:
        args.json.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())

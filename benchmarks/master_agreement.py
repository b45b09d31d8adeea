"""How far libcosim's run of the paper scenario is from the FMPy master's: the largest difference per signal.

Run::

    python benchmarks/master_agreement.py [--fmu-dir DIR] [--stop 2.0] [--json docs/data/master_agreement.json]

Both masters run ``drc_fmu/paper/scenarios/paper_b.toml`` (DRC "b" and the plant, Jacobi
exchange, 1 ms) on the same FMUs, each in a fresh interpreter (``tests/drivers/paper_run.py``,
the driver of ``tests/test_libcosim.py``), and the records are compared sample by sample.
libcosim counts integer nanoseconds and hands the FMUs step sizes computed from them
(0.0010000000000000009 s instead of 0.001 s at some steps); the plant's Newton solver and the
DRC's sampled law turn those ulps into the differences printed here, which
``tests/test_libcosim.py`` bounds by its tolerances. The FMUs are built into a temporary
folder unless ``--fmu-dir`` is given.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

PROJECT = Path(__file__).resolve().parents[1]
SCENARIO = PROJECT / "drc_fmu" / "paper" / "scenarios" / "paper_b.toml"
DRIVER = PROJECT / "tests" / "drivers" / "paper_run.py"
SIGNALS = ("plant.q", "DRC.tau", "DRC.q_ref", "plant.strain_crank", "plant.strain_follower")
UNITS = {"plant.q": "rad", "DRC.tau": "s", "DRC.q_ref": "rad", "plant.strain_crank": "1", "plant.strain_follower": "1"}


def record(master: str, fmu_dir: Path, stop: float) -> tuple[list[str], np.ndarray]:
    proc = subprocess.run([sys.executable, str(DRIVER), str(SCENARIO), "--fmu-dir", str(fmu_dir), "--stop",
                           repr(stop), "--master", master, "--record", *SIGNALS],
                          capture_output=True, text=True, cwd=PROJECT, timeout=1800)
    if proc.returncode != 0:
        raise RuntimeError(f"{master} run failed:\n{proc.stderr[-3000:]}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    return out["columns"], np.asarray(out["data"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmu-dir", type=Path, help="the FMUs (default: built now into a temporary folder)")
    ap.add_argument("--stop", type=float, default=2.0, help="stop time [s]")
    ap.add_argument("--json", type=Path, help="write the figures (and this command) to this file")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="master_agreement_") as tmp:
        fmu_dir = args.fmu_dir
        if fmu_dir is None:
            from drc_fmu.fmi.build import build

            fmu_dir = Path(tmp)
            build(out=fmu_dir, force=True)
        (cf, f), (cl, lc) = record("fmpy", fmu_dir, args.stop), record("libcosim", fmu_dir, args.stop)
    if cf != cl or f.shape != lc.shape:
        raise SystemExit(f"the records differ in shape: {cf} {f.shape} vs {cl} {lc.shape}")
    result = {"command": "python benchmarks/master_agreement.py" + (f" --json {args.json}" if args.json else ""),
              "scenario": "paper_b", "stop_time_s": args.stop, "samples": int(f.shape[0]),
              "time_max_abs_diff_s": float(np.max(np.abs(f[:, 0] - lc[:, 0]))), "signals": {}}
    print(f"paper_b, 0-{args.stop:g} s at 1 ms ({f.shape[0]} samples): libcosim - FMPy master, largest |difference|")
    for j, name in enumerate(cf[1:], start=1):
        diff = np.abs(f[:, j] - lc[:, j])
        k = int(np.argmax(diff))
        # keyed by the variable's name alone (unique here): docs address the record by dotted paths
        result["signals"][name.split(".", 1)[1]] = {"variable": name, "max_abs_diff": float(diff[k]),
                                                    "at_time_s": float(f[k, 0]), "range": float(np.ptp(f[:, j])),
                                                    "unit": UNITS.get(name, "")}
        print(f"  {name:24s} {diff[k]:9.2g} {UNITS.get(name, ''):4s} at t = {f[k, 0]:.3f} s "
              f"(the signal spans {np.ptp(f[:, j]):.3g})")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

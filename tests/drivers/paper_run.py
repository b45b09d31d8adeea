"""Run a scenario file through one master in this (fresh) interpreter; print its record as JSON.

Masters: ``fmpy`` (the project's FMPy master, `drc_cosim.master`), ``libcosim`` (`drc_cosim.libcosim_run`),
``libcosim-ssp`` (export the scenario as SSP with `drc_cosim.ssp.export`, validate it, run it in
libcosim), ``fmpy-ssp`` (FMPy's own SSP runner on that exported file, with the bindings passed
by `drc_cosim.ssp.run_fmpy`; it records connectors only: time, DRC.q_ref, plant.strain_crank).
Prints ``{"columns": [...], "data": [[t, ...], ...], "errors": [...]}`` (errors: SSP validation).

    python tests/drivers/paper_run.py drc_fmu/paper/scenarios/paper_b.toml --fmu-dir fmus --stop 2.0 \
        --master libcosim --record plant.q DRC.tau
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

MASTERS = ("fmpy", "libcosim", "libcosim-ssp", "fmpy-ssp")


def run(scenario, fmu_dir, stop, master, record, ssp_path=None) -> dict:
    """The record of `scenario` run by `master` up to `stop` [s] (see the module docstring)."""
    from drc_cosim.scenario import load_scenario

    exp = load_scenario(scenario, fmu_dir=fmu_dir, overrides={"stop_time": stop})
    errors = []
    if master == "fmpy":
        from drc_cosim.master import run as run_fmpy

        exp.record = list(record)
        res = run_fmpy(exp, log_sink=None)
        if not res.completed:
            raise RuntimeError(f"the FMPy master stopped: {res.failure}")
        columns, data = list(res.columns), np.asarray(res.data)
    elif master == "libcosim":
        from drc_cosim.libcosim_run import run as run_libcosim

        exp.record = list(record)
        res = run_libcosim(exp)
        columns, data = list(res.columns), np.asarray(res.data)
    elif master == "libcosim-ssp":
        from drc_cosim import ssp

        path = ssp.export(exp, ssp_path)
        errors = ssp.validate(path)
        res = ssp.run_libcosim(path, exp.step, record=list(record))
        columns, data = list(res.columns), np.asarray(res.data)
    else:
        from drc_cosim import ssp

        res = ssp.run_fmpy(ssp_path, exp.step, exp.stop_time)
        columns = ["time", "DRC.q_ref", "plant.strain_crank"]
        data = np.column_stack([res[name] for name in columns])
    return {"columns": columns, "data": data.tolist(), "errors": errors}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("--fmu-dir", required=True)
    parser.add_argument("--stop", type=float, required=True, help="stop time [s]")
    parser.add_argument("--master", choices=MASTERS, required=True)
    parser.add_argument("--record", nargs="*", default=[], help="variables to record, component.name")
    parser.add_argument("--ssp", help="the .ssp file (written by libcosim-ssp, read by fmpy-ssp)")
    args = parser.parse_args(argv)
    if args.master.endswith("-ssp") and not args.ssp:
        parser.error(f"--master {args.master} needs --ssp")
    print(json.dumps(run(args.scenario, args.fmu_dir, args.stop, args.master, args.record, args.ssp)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

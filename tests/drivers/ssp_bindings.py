"""One SSP with parameter bindings on both components, run by one engine in this (fresh) interpreter.

The paper scenario "b" with plant ``payload_mass = 0.1`` and DRC ``k_crank = -30`` (both differ from
the FMU defaults, so an engine that drops a binding gives a different run). Prints
``{"time": [...], "DRC.q_ref": [...], "DRC.tau": [...], "plant.q": [...]}`` (values after each step,
t = h, 2h, ..., stop) as JSON.

    python tests/drivers/ssp_bindings.py export OUT.ssp --fmu-dir fmus --stop 1.5
    python tests/drivers/ssp_bindings.py master --fmu-dir fmus --stop 1.5 [--no-bindings]
    python tests/drivers/ssp_bindings.py ecos OUT.ssp --stop 1.5
    python tests/drivers/ssp_bindings.py libcosim OUT.ssp --stop 1.5
"""

from __future__ import annotations

import argparse
import json
import sys

STEP = 1e-3
BINDINGS = {"components.plant.start.payload_mass": 0.1, "components.DRC.start.k_crank": -30.0}
RECORD = ("DRC.q_ref", "DRC.tau", "plant.q")


def table(stop: float, bindings: bool = True) -> dict:
    from drc_cosim.scenario import load_table

    assignments = [f"{k}={v}" for k, v in BINDINGS.items()] if bindings else []
    return load_table("paper_b", {"stop_time": stop, "step": STEP}, assignments)


def export(path: str, fmu_dir: str, stop: float) -> dict:
    from drc_cosim import ssp

    ssp.export(table(stop), path, fmu_dir=fmu_dir)
    return {"errors": ssp.validate(path)}


def master(fmu_dir: str, stop: float, bindings: bool) -> dict:
    from drc_cosim import run

    t = table(stop, bindings)
    t["record"] = list(RECORD)
    res = run(t, fmu_dir=fmu_dir)
    if not res.completed:
        raise RuntimeError(f"the FMPy master stopped: {res.failure}")
    return {"time": res.time[1:].tolist(), **{n: res[n][1:].tolist() for n in RECORD}}


def ecos(path: str, stop: float) -> dict:
    import zipfile
    from xml.etree import ElementTree as ET

    from ecospy import EcosLib, EcosSimulation

    with zipfile.ZipFile(path) as z:
        name = ET.fromstring(z.read("SystemStructure.ssd")).get("name")
    EcosLib.set_log_level("warn")
    out = {"time": [], **{n: [] for n in RECORD}}
    with EcosSimulation(STEP, ssp_path=path) as sim:
        if sim.init(parameter_set=name) is False:
            raise RuntimeError(f"ecos init failed: {EcosLib.get_last_error()}")
        for _ in range(int(round(stop / STEP))):
            sim.step(1)
            out["time"].append(sim.get_time())
            for n in RECORD:
                component, _, variable = n.partition(".")
                out[n].append(sim.get_real(f"{component}::{variable}"))
        sim.terminate()
    return out


def libcosim(path: str, stop: float) -> dict:
    from drc_cosim import ssp

    res = ssp.run_libcosim(path, STEP, stop, record=list(RECORD))
    return {"time": res.time.tolist(), **{n: res[n].tolist() for n in RECORD}}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("engine", choices=("export", "master", "ecos", "libcosim"))
    p.add_argument("ssp", nargs="?")
    p.add_argument("--fmu-dir")
    p.add_argument("--stop", type=float, required=True)
    p.add_argument("--no-bindings", action="store_true")
    a = p.parse_args(argv)
    if a.engine == "export":
        out = export(a.ssp, a.fmu_dir, a.stop)
    elif a.engine == "master":
        out = master(a.fmu_dir, a.stop, not a.no_bindings)
    elif a.engine == "ecos":
        out = ecos(a.ssp, a.stop)
    else:
        out = libcosim(a.ssp, a.stop)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())

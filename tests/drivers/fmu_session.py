"""Drive one FMU through FMPy's FMU2Slave, the way an importer does: a module the FMU tests import
in their subprocesses, and a script.

As a module (in a fresh interpreter: every pythonfmu FMU loaded into a process shares its
interpreter, so each scenario runs in its own)::

    from fmu_session import open_fmu
    s = open_fmu("fmus/FlexibleFourBar.fmu")
    f = s.new("a"); s.init(f, {"q0": 0.2}); rows = s.run(f, 0.0, 10, 1e-3, ["q"])

As a script, one run printed as JSON (``{"status": [...], "rows": [...], "errors": [...]}``)::

    python tests/drivers/fmu_session.py FMU --start q0=0.2 --steps 10 --step 1e-3 --watch q strain_crank \
        [--input q_ref=0.3]

The scenario modules beside it (plant_scenarios, glue_scenarios, rough_scenarios) are run as
``python tests/drivers/<module>.py FMU SCENARIO --args JSON`` (`scenario_main`).
"""

from __future__ import annotations

import argparse
import json
import sys
from types import SimpleNamespace

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)


def open_fmu(path: str) -> SimpleNamespace:
    """Unzip `path` once and return the session.

    Attributes: ``md`` (model description), ``vr`` and ``types`` (by variable name), ``LOG``
    (every logged ``[instance, status, message]``), ``unzipped``, and the functions
    ``new(name)``, ``put(f, {name: value})``, ``init(f, values)``, ``call(fn) -> [status, error
    messages]``, ``get(f, names)`` (Reals), ``run(f, t0, n, h, watch, inputs) -> rows``.
    """
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    types = {v.name: v.type for v in md.modelVariables}
    unzipped = extract(path)
    log: list[list] = []

    def logger(env, name, status, category, message):
        log.append([name.decode(), int(status), message.decode()])

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(logger)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)

    def new(name):
        f = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=name)
        f.instantiate(callbacks=callbacks, loggingOn=True)
        return f

    def put(f, values):
        setters = {"Real": f.setReal, "Boolean": f.setBoolean, "String": f.setString, "Integer": f.setInteger}
        for name, value in values.items():
            setters[types[name]]([vr[name]], [value])

    def init(f, values=None):
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        put(f, values or {})
        f.exitInitializationMode()

    def call(fn):
        """Run ``fn()``; return its FMI status (0 = OK) and the error-level messages it logged."""
        n = len(log)
        try:
            fn()
            status = 0
        except Exception as exc:  # fmpy raises FMICallException carrying the status
            status = getattr(exc, "status", -1)
        return [status, [message for _, level, message in log[n:] if level >= 2]]

    def get(f, names):
        return [f.getReal([vr[name]])[0] for name in names]

    def run(f, t0, n, h, watch, inputs=None):
        rows = []
        for k in range(n):
            t = t0 + k * h
            if inputs:
                put(f, inputs(t))
            f.doStep(t, h)
            rows.append(get(f, watch))
        return rows

    # LOG, not log: the name the drivers have always used
    return SimpleNamespace(md=md, vr=vr, types=types, LOG=log, unzipped=unzipped, new=new, put=put, init=init,
                           call=call, get=get, run=run)


def scenario_main(scenarios: dict, argv=None, description: str = "") -> int:
    """Command line of a scenario module: ``FMU SCENARIO [--args JSON]``.

    Opens the session on FMU, calls ``scenarios[SCENARIO](session, **args)`` and prints its
    result as one JSON document (NaN and infinities as JSON's NaN/Infinity, which Python reads).
    ``--cases JSON`` runs the scenario once per case in this process, each on a session of its own.
    """
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("fmu")
    parser.add_argument("scenario", choices=sorted(scenarios))
    parser.add_argument("--args", default="{}", help="keyword arguments of the scenario, a JSON object")
    parser.add_argument("--cases", default=None,
                        help="instead of --args: a JSON list of keyword-argument objects; the scenario runs once per "
                             "case, each on a session of its own (its own unzipped copy and instances), and the "
                             "results are printed as one JSON list in the same order")
    args = parser.parse_args(argv)
    if args.cases is not None:
        print(json.dumps([scenarios[args.scenario](open_fmu(args.fmu), **case) for case in json.loads(args.cases)]))
        return 0
    print(json.dumps(scenarios[args.scenario](open_fmu(args.fmu), **json.loads(args.args))))
    return 0


def _assignment(text: str):
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"{text!r}: write NAME=VALUE")
    for kind in (int, float):
        try:
            return name, kind(value)
        except ValueError:
            pass
    return name, {"true": True, "false": False}.get(value.lower(), value)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("fmu")
    parser.add_argument("--start", type=_assignment, nargs="*", default=[], help="start values NAME=VALUE")
    parser.add_argument("--input", type=_assignment, nargs="*", default=[], help="inputs NAME=VALUE, held")
    parser.add_argument("--steps", type=int, default=1)
    parser.add_argument("--step", type=float, default=1e-3)
    parser.add_argument("--watch", nargs="*", default=[])
    args = parser.parse_args(argv)
    types = {v.name: v.type for v in read_model_description(args.fmu).modelVariables}
    session = open_fmu(args.fmu)
    f = session.new("driver")
    # Integer start values given as 3 would be sent to a Real as an int; FMPy wants the declared type
    start = {k: float(v) if types.get(k) == "Real" else v for k, v in args.start}
    inputs = {k: float(v) if types.get(k) == "Real" else v for k, v in args.input}
    out = {"init": session.call(lambda: session.init(f, start))}
    rows: list = []
    out["steps"] = session.call(lambda: rows.extend(session.run(f, 0.0, args.steps, args.step, args.watch,
                                                                (lambda t: inputs) if inputs else None)))
    out["rows"] = rows
    f.terminate()
    f.freeInstance()
    print(json.dumps(out))
    return 0 if out["init"][0] == 0 and out["steps"][0] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())

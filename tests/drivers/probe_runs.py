"""Small experiments on the glue probe FMU (tests/glue/glue_probe.py) in a fresh interpreter; JSON out.

Commands:

``chain FMU``
    libcosim (`drc_cosim.libcosim_run.run`) on two probes, ``a.y -> b.u``, a with gain 2 and u 1,
    h = 0.1 s, 1 s. Prints ``{"columns", "data"}``.
``start-values FMU``
    libcosim with start values (gain 3, u 2, w [5, 6], h = 0.25 s), then the errors that four
    bad experiments raise (a misspelt name, an output given a start value, a vector of the wrong
    length, an output connected to an output). Prints ``{"y", "completed", "errors"}``.
``signals FMU``
    One probe (gain 2) with ``[inputs] a.u`` = a step to 1 at 0.3 s plus a pulse of 3 from 0.5 s
    for 0.2 s (h = 0.1 s, 1 s) through both masters; then the error libcosim raises for a
    ``[transforms]`` entry. Prints ``{"fmpy": {"y", "u"}, "libcosim": {"y", "u"}, "refused"}``.
``fmu-block FMU``
    The probe as a Block (`drc_cosim.fmu_block.FmuBlock`, gain 2) driven by a Python block (y = t)
    through `interconnect`, twice (the second run resets the FMU with fmi2Reset), then its state
    saved after 5 steps and restored. Prints ``{"y", "y_again", "after", "replayed", "refused"}``.
``ssp-libcosim SSP`` / ``ssp-fmpy SSP``
    The exported SSP run in libcosim (``{"lc_time", "lc_a"}``), or in FMPy's SSP runner with and
    without the bindings (``{"ignored", "bound", "bound_b_u"}``), h = 0.1 s, 1 s.

    python tests/drivers/probe_runs.py chain GlueProbe.fmu
"""

from __future__ import annotations

import argparse
import json
import sys


def chain(fmu) -> dict:
    from drc_cosim.libcosim_run import run

    res = run({"components": {"a": {"fmu": fmu, "start": {"gain": 2.0, "u": 1.0}}, "b": {"fmu": fmu}},
               "connections": {"a.y": "b.u"}, "step": 0.1, "stop_time": 1.0})
    return {"columns": list(res.columns), "data": res.data.tolist()}


def start_values(fmu) -> dict:
    from drc_cosim.errors import CosimError
    from drc_cosim.libcosim_run import LibcosimRun

    base = {"components": {"a": {"fmu": fmu, "start": {"gain": 3.0, "u": 2.0, "w": [5.0, 6.0]}}},
            "step": 0.25, "stop_time": 1.0, "record": ["a.y"]}
    res = LibcosimRun(base).run()
    errors = []
    for start in ({"gian": 1.0}, {"y": 1.0}, {"w": [1.0, 2.0, 3.0]}):
        try:
            LibcosimRun(dict(base, components={"a": {"fmu": fmu, "start": start}}))
        except (CosimError, KeyError) as e:
            errors.append(str(e))
    try:
        LibcosimRun(dict(base, connections={"a.u": "a.y"}))
    except CosimError as e:
        errors.append(str(e))
    return {"y": res.data[:, 1].tolist(), "completed": bool(res.completed), "errors": errors}


def signals(fmu) -> dict:
    import drc_cosim
    from drc_cosim.libcosim_run import NotSupportedError

    table = {"components": {"a": {"fmu": fmu, "start": {"gain": 2.0}}}, "step": 0.1, "stop_time": 1.0,
             "record": ["a.y", "a.u"],
             "inputs": {"a.u": [{"kind": "step", "time": 0.3, "value": 1.0},
                                {"kind": "pulse", "start": 0.5, "duration": 0.2, "amplitude": 3.0}]}}
    out = {}
    for master in ("fmpy", "libcosim"):
        run = drc_cosim.run(table, master=master).raise_for_failure()
        out[master] = {"y": run["a.y"].tolist(), "u": run["a.u"].tolist()}
    two = dict(table, components={"a": {"fmu": fmu}, "b": {"fmu": fmu}}, connections={"a.y": "b.u"},
               transforms={"b.u": {"kind": "gain", "value": 2.0}})
    try:
        drc_cosim.run(two, master="libcosim")
        out["refused"] = None
    except NotSupportedError as e:
        out["refused"] = str(e)
    return out


class _Clock:
    """A Python block whose output is its time: y = t."""

    inputs, outputs = (), ("y",)

    def reset(self, t0=0.0):
        self.y = t0

    def output(self):
        return {"y": self.y}

    def step(self, t, h, inputs):
        self.y = t + h
        return {"y": self.y}

    def get_state(self):
        return self.y

    def set_state(self, state):
        self.y = state


def fmu_block(fmu) -> dict:
    from drc_cosim.blocks import interconnect
    from drc_cosim.errors import CosimError
    from drc_cosim.fmu_block import FmuBlock

    with FmuBlock(fmu, "a", start={"gain": 2.0}) as a:
        runs = [interconnect({"clock": _Clock(), "a": a}, {"clock.y": "a.u"}, step=0.1, stop_time=1.0,
                             record=["a.y"])["a.y"].tolist() for _ in range(2)]
        a.reset(0.0)
        for k in range(5):
            a.step(0.1 * k, 0.1, {"u": 1.0})
        saved = a.get_state()
        after = [a.step(0.1 * k, 0.1, {"u": float(k)})["y"] for k in range(5, 10)]
        a.set_state(saved)
        replayed = [a.step(0.1 * k, 0.1, {"u": float(k)})["y"] for k in range(5, 10)]
        try:
            a.set_state("not a state")
            refused = None
        except CosimError as e:
            refused = str(e)
    return {"y": runs[0], "y_again": runs[1], "after": after, "replayed": replayed, "refused": refused}


def ssp_libcosim(path) -> dict:
    from drc_cosim import ssp

    lc = ssp.run_libcosim(path, 0.1)
    return {"lc_time": lc.time.tolist(), "lc_a": lc["a.y"].tolist()}


def ssp_fmpy(path) -> dict:
    from drc_cosim import ssp

    ignored = ssp.run_fmpy(path, 0.1, 1.0, apply_bindings=False)
    bound = ssp.run_fmpy(path, 0.1, 1.0)
    return {"ignored": ignored["a.y"].tolist(), "bound": bound["a.y"].tolist(), "bound_b_u": bound["b.u"].tolist()}


COMMANDS = {"chain": chain, "start-values": start_values, "signals": signals, "fmu-block": fmu_block, "ssp-libcosim": ssp_libcosim, "ssp-fmpy": ssp_fmpy}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("command", choices=COMMANDS)
    parser.add_argument("path", help="the probe FMU (chain, start-values) or the exported SSP")
    args = parser.parse_args(argv)
    print(json.dumps(COMMANDS[args.command](args.path)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

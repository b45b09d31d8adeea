"""Cost of one DRC step: Python core, the (native C) DRC FMU from FMPy, and an empty pythonfmu FMU.

The C FMU against an empty *C* FMU and in instructions per step: benchmarks/bench_drc_native.py.

    python benchmarks/bench_drc.py [--steps 20000]

The FMUs are driven with the same call pattern (setReal inputs, doStep,
getReal outputs) by FMPy's FMU2Slave in this one process; the empty FMU (two
inputs, five outputs, a do_step that returns True) is built on the fly into a
temporary folder. Prints microseconds per step and the ratio DRC / empty
(target <= 1.5). A glue-only FMU (the project's `FmuModel` with the same
variables and a no-op step) separates the cost of `drc_fmu.fmi.glue` from the
cost of the controller.
"""

import argparse
import math
import sys
import tempfile
import textwrap
import time
from pathlib import Path

EMPTY_FMU = textwrap.dedent('''
    from pythonfmu import Fmi2Causality, Fmi2Slave, Real

    class EmptyStep(Fmi2Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            for name in ("strain_crank", "strain_follower"):
                setattr(self, name, 0.0)
                self.register_variable(Real(name, causality=Fmi2Causality.input))
            for name in ("q_ref", "qd_ref", "tau", "l", "beta"):
                setattr(self, name, 0.0)
                self.register_variable(Real(name, causality=Fmi2Causality.output))

        def do_step(self, current_time, step_size, no_set_fmu_state_prior=False):
            return True
''')


GLUE_ONLY_FMU = textwrap.dedent('''
    from drc_fmu.fmi.glue import FmuModel, Var

    class GlueOnly(FmuModel):
        VARIABLES = tuple([Var(n, "input", 0.0, unit="1") for n in ("strain_crank", "strain_follower")]
                          + [Var(n, "output", 0.0) for n in ("q_ref", "qd_ref", "tau", "l", "beta")])

        def step(self, t, h):
            return (0.0, 0.0, 0.0, 0.0, 0.0)
''')


def strain(t):
    return 2.2e-4 + 1.5e-4 * math.sin(52.0 * t), -2e-5 + 1e-5 * math.cos(52.0 * t)


def bench_core(steps, h=1e-3):
    from drc_fmu.control.design import parameter_set
    from drc_fmu.control.drc import DelayedReferenceControl

    c = DelayedReferenceControl(parameter_set("b", t_motion=steps * h))   # in motion all along
    inputs = [dict(zip(c.inputs, strain(k * h))) for k in range(steps)]
    start = time.perf_counter()
    for k in range(steps):
        c.step(k * h, h, inputs[k])
    return (time.perf_counter() - start) / steps


def bench_fmu(path, steps, h=1e-3, start_values=None):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=path.stem)
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    for name, value in (start_values or {}).items():
        f.setReal([vr[name]], [value])
    f.exitInitializationMode()
    ins = [vr["strain_crank"], vr["strain_follower"]]
    outs = [vr[n] for n in ("q_ref", "qd_ref", "tau", "l", "beta")]
    inputs = [list(strain(k * h)) for k in range(steps)]
    start = time.perf_counter()
    for k in range(steps):
        f.setReal(ins, inputs[k])
        f.doStep(k * h, h)
        f.getReal(outs)
    elapsed = (time.perf_counter() - start) / steps
    f.terminate()
    f.freeInstance()
    return elapsed


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    args = parser.parse_args(argv)
    from pythonfmu.builder import FmuBuilder

    from drc_fmu.fmi.build import build

    with tempfile.TemporaryDirectory(prefix="bench_drc_") as tmp:
        tmp = Path(tmp)
        script = tmp / "empty_step.py"
        script.write_text(EMPTY_FMU)
        empty = FmuBuilder.build_FMU(script, dest=tmp)
        glue_script = tmp / "glue_only.py"
        glue_script.write_text(GLUE_ONLY_FMU)
        from drc_fmu.fmi.build import PACKAGE_DIR
        glue = FmuBuilder.build_FMU(glue_script, dest=tmp, project_files=[PACKAGE_DIR])
        drc = build(["DelayedReferenceControl"], out=tmp, force=True, quiet=True)[0]
        motion = {"t_motion": args.steps * 1e-3}      # keep beta > 0: the costly branch
        core = min(bench_core(args.steps) for _ in range(3))
        t_empty = min(bench_fmu(Path(empty), args.steps) for _ in range(3))
        t_glue = min(bench_fmu(Path(glue), args.steps) for _ in range(3))
        t_drc = min(bench_fmu(drc, args.steps, start_values=motion) for _ in range(3))
    print(f"DRC core step (Python):         {core * 1e6:8.2f} us")
    print(f"empty pythonfmu FMU step (FMPy): {t_empty * 1e6:8.2f} us")
    print(f"glue-only FmuModel step (FMPy):  {t_glue * 1e6:8.2f} us  (drc_fmu.fmi.glue, no-op step)")
    print(f"DRC FMU step (native C, FMPy):   {t_drc * 1e6:8.2f} us")
    print(f"ratio DRC FMU / empty pythonfmu: {t_drc / t_empty:8.2f}")
    print(f"ratio glue-only / empty FMU:     {t_glue / t_empty:8.2f}  (the glue's share)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

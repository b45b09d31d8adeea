"""The do-nothing Python FMU: the baseline of the Python backend's per-step cost.

Same interface shape as ``Empty.fmu`` and the DRC FMU (2 Real inputs ``u1``, ``u2``; 5 Real
outputs ``y1`` .. ``y5``); ``step`` returns the same outputs every time. What an FMU of this
class costs per step beyond ``Empty.fmu`` is the cost of the Python backend
(``drc_fmu/fmi/python/model.c`` + ``drc_fmu.fmi.glue.FmuModel``) itself.
``bench_python_backend.py`` builds it with ``drc_fmu.fmi.build.build_python_fmu``; the model
identifier is the class name (the builder names the FMU after it).
"""

from drc_fmu.fmi.glue import FmuModel, Var

OUTPUTS = (0.0, 0.0, 0.0, 0.0, 0.0)


class EmptyPython(FmuModel):
    description = "A Python FMU that does nothing, with the DRC FMU's interface shape"
    VARIABLES = (
        Var("u1", "input", 0.0), Var("u2", "input", 0.0),
        *(Var(f"y{i}", "output", 0.0) for i in range(1, 6)),
    )

    def step(self, t, h):
        return OUTPUTS

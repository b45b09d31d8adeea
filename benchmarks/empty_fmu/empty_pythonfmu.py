"""The do-nothing Python FMU written for pythonfmu's ``Fmi2Slave``: the old bridge's baseline.

The same interface shape as ``empty_python.py``. ``bench_python_backend.py`` builds it with the
builder of an earlier commit (the pythonfmu FMU with the project's former C bridge as its
binary), to compare that bridge's per-step cost with the Python backend's in the same process.
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Real

INPUTS = ("u1", "u2")
OUTPUTS = ("y1", "y2", "y3", "y4", "y5")


class EmptyBridge(Fmi2Slave):
    description = "A pythonfmu FMU that does nothing, with the DRC FMU's interface shape"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name in INPUTS:
            setattr(self, name, 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        for name in OUTPUTS:
            setattr(self, name, 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        return True

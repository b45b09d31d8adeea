"""Test FMU for the co-simulation master: x' = gain * u by explicit Euler over each doStep.

``y = x`` is the output, so there is no direct feed-through. With ``fail_time >= 0`` the
FMU logs an error and returns fmi2Discard from the first doStep starting at or after
``fail_time``, which lets the tests interrupt a run at a known time; with ``fail_raise = 1``
it raises a Python exception instead, which the project's bridge turns into fmi2Error
(pythonfmu's own binary: fmi2Fatal).
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status


class CosimTestIntegrator(Fmi2Slave):
    author = "drc-cosim tests"
    description = "x' = gain * u (explicit Euler per communication step), y = x"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.x0 = 0.0
        self.gain = 1.0
        self.fail_time = -1.0
        self.fail_raise = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        for name in ("x0", "gain", "fail_time", "fail_raise"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))

    def exit_initialization_mode(self):
        self.y = self.x0
        self.log(f"initialized with x0 = {self.x0}", Fmi2Status.ok)

    def do_step(self, current_time, step_size):
        if self.fail_time >= 0 and current_time >= self.fail_time - 1e-9:
            if self.fail_raise:
                raise RuntimeError(f"integrator exploded at t = {current_time:.6g} s")
            self.log(f"refusing the step at t = {current_time:.6g} s (fail_time reached)", Fmi2Status.error)
            return False
        self.y += step_size * self.gain * self.u
        return True

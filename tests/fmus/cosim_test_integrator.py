"""Test FMU for the co-simulation master: x' = gain * u by explicit Euler over each doStep.

``y = x`` is the output, so there is no direct feed-through. With ``fail_time >= 0`` the
FMU returns fmi2Discard (and asks to terminate) from the first doStep starting at or after
``fail_time``, which lets the tests interrupt a run at a known time; with ``fail_raise = 1``
it raises a Python exception instead, which the FMU answers with fmi2Error.
"""

from drc_fmu.fmi.glue import ERROR, Discard, FmuModel, Var


class CosimTestIntegrator(FmuModel):
    description = "x' = gain * u (explicit Euler per communication step), y = x"
    VARIABLES = (
        Var("u", "input", 0.0),
        Var("y", "output", 0.0),
        Var("x0", "parameter", 0.0),
        Var("gain", "parameter", 1.0),
        Var("fail_time", "parameter", -1.0),
        Var("fail_raise", "parameter", 0.0),
    )

    def setup(self):
        self.y = self.v["x0"]
        self.fail_time = self.v["fail_time"]
        self.fail_raise = self.v["fail_raise"]
        self.gain = self.v["gain"]
        self.write_outputs((self.y,))
        self.log(f"initialized with x0 = {self.y}")
        return []

    def step(self, t, h):
        if self.fail_time >= 0 and t >= self.fail_time - 1e-9:
            if self.fail_raise:
                raise RuntimeError(f"integrator exploded at t = {t:.6g} s")
            message = f"refusing the step at t = {t:.6g} s (fail_time reached)"
            self.log(message, ERROR)
            raise Discard(message)
        self.y += h * self.gain * float(self.inputs[0])
        return (self.y,)

    def internal_state(self):
        return {"y": self.y}

    def restore_internal_state(self, state):
        self.y = float(state["y"])

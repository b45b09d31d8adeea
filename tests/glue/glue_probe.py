"""A probe FMU for the glue tests: integrates gain * u."""
from drc_fmu.fmi.glue import FmuModel, Var


class GlueProbe(FmuModel):
    VARIABLES = (
        Var("u", "input", 0.0, unit="rad/s", description="rate"),
        Var("gain", "parameter", 1.0, unit="1", low=0.0, low_open=True),
        Var("w", "parameter", [1.0, 2.0], unit="kg", size=2),
        Var("mode", "parameter", "a", choices=("a", "b")),
        Var("on", "parameter", True),
        Var("y", "output", 0.0, unit="rad"),
    )

    def setup(self):
        self.acc = 0.0
        return [] if self.v["w"][0] < 100 else ["w[1] too big"]

    def step(self, t, h):
        self.acc += self.v["gain"] * self.v["u"] * h
        return (self.acc,)

    def internal_state(self):
        return self.acc

    def restore_internal_state(self, s):
        self.acc = float(s)

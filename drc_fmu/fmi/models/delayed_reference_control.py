"""FMI 2.0 co-simulation FMU of the DRC outer loop (pythonfmu adapter over `drc_fmu.control.drc`).

Interim: the native C FMU (`drc_fmu.fmi.native_build`) replaces it as the default
`DelayedReferenceControl.fmu`. Variables are generated from the DRC declaration
(`drc_fmu.control.parameters`), the same table the C FMU is generated from.
"""

from drc_fmu.control.design import parameter_set
from drc_fmu.control.drc import DelayedReferenceControl as _Controller
from drc_fmu.control.parameters import (STRAIN, from_start_values, input_names, output_names,
                                        scalar_parameters)
from drc_fmu.fmi.glue import FmuModel, Var

_B = parameter_set("b")          # defaults: controller "b" of the paper on its maneuver

_OUTPUT_TEXT = {"q_ref": ("rad", "delayed reference q_plan(l)"), "qd_ref": ("rad/s", "dq_ref/dt = beta dl/dt"),
                "tau": ("s", "time delay"), "l": ("s", "action reference parameter t - tau"),
                "beta": ("rad/s", "planned velocity dq_plan/dl at l")}


class DelayedReferenceControl(FmuModel):
    """Delayed Reference Control (Caracciolo, Richiedei, Trevisani, eq. (16)), paper names."""

    VARIABLES = (
        tuple(Var(name, "input", 0.0, unit="1", low=STRAIN.low, high=STRAIN.high,
                  description=f"{name[7:]} gauge strain") for name in input_names(_B))
        + tuple(Var(name, "output", float(_Controller(_B).output()[name]), unit=_OUTPUT_TEXT[name][0],
                    description=_OUTPUT_TEXT[name][1]) for name in output_names(_B))
        + tuple(Var(name, "parameter", value, unit=p.unit, description=p.description, low=p.low,
                    high=p.high, low_open=p.low_open, high_open=p.high_open, choices=p.choices)
                for name, p, value in scalar_parameters(_B))
    )

    def setup(self):
        params = from_start_values(_B, {name: self.v[name] for name, _, _ in scalar_parameters(_B)})
        problems = params.errors()
        if problems:
            return problems
        self.controller = _Controller(params, t0=self._start_time)
        self.write_outputs(self.controller.output())
        return []

    def step(self, t, h):
        v = self.v
        return self.controller.step(t, h, {name: v[name] for name in self.controller.inputs})

    def internal_state(self):
        controller = getattr(self, "controller", None)
        return None if controller is None else controller.get_state()

    def restore_internal_state(self, state):
        self.controller.set_state(state)

"""FMI 2.0 co-simulation FMU of the flexible four-bar plant (thin adapter over `drc_fmu.plant.model`)."""

from pythonfmu import DefaultExperiment

from drc_fmu.fmi.glue import FmuModel, Var
from drc_fmu.fmi.variables import parameter_vars
from drc_fmu.mechanics.fourbar import AssemblyError, FourBarParams
from drc_fmu.params import declared, from_scalars
from drc_fmu.plant.model import INPUT_SIGNALS, OUTPUT_SIGNALS, Plant, PlantOptions
from drc_fmu.plant.servo import ServoGains

# the link lengths, named in the message of a linkage that does not assemble
_GEOMETRY = tuple(p.name for p in declared(FourBarParams) if p.unit == "m")


class FlexibleFourBar(FmuModel):
    """Flexible four-bar linkage driven at the crank by a P-PI servo (paper Table 1, Fig. 3).

    All three moving links are flexible (ERLS finite-element model; the mesh is a parameter);
    a position P loop (sampled every integration_step) with velocity feed-forward
    commands the drive's speed PI and current loop, which drive the crank root. Strain gauges on
    crank, follower and coupler. model = "nonlinear" (default) integrates the nonlinear ERLS
    equations by generalized-alpha with Newton iterations; model = "linear" uses the model
    linearized at q_e, discretized exactly. The plant starts at rest in static equilibrium at q0
    with the servo holding the gravity torque, so q_ref = q0 keeps it still. Any doStep length
    works: it is split into ceil(h / integration_step) equal internal steps, inputs held.
    encoder_lines = 0 (default) is an ideal encoder; the paper's has 20000 lines (80000 counts/rev).
    """

    description = __doc__.strip().splitlines()[0]   # modelDescription: the documentation page's first line

    # Every variable comes from its declaration (docs/design.md §4): the plant block's signals
    # (drc_fmu.plant.model.INPUT_SIGNALS / OUTPUT_SIGNALS) and the parameters of FourBarParams,
    # ServoGains and PlantOptions.
    VARIABLES = (
        *(Var.from_param(p, "input") for p in INPUT_SIGNALS),
        *(Var.from_param(p, "output") for p in OUTPUT_SIGNALS),
        *parameter_vars(FourBarParams, ServoGains, PlantOptions),
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # The paper's maneuver with its settling, at the paper's 1 kHz communication step. FMPy reads
        # stepSize as its output interval and doubles it while a run would exceed 1000 rows, so
        # `fmpy simulate` over these 2.5 s writes a row every 4 ms unless --output-interval 0.001 is given.
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=2.5, step_size=1e-3)

    def setup(self):
        v = self.v
        if "q_ref" not in self.assigned:
            v["q_ref"] = v["q0"]  # an importer that only moved q0 means "hold there", not "go to 0"
        params = from_scalars(FourBarParams, v)
        gains = from_scalars(ServoGains, v)
        options = from_scalars(PlantOptions, v)
        try:
            self.plant = Plant.from_options(options, params, gains)
        except AssemblyError as exc:
            lengths = ", ".join(f"{name} = {v[name]:g} m" for name in _GEOMETRY)
            return [f"the linkage does not assemble ({lengths}; q0 = {v['q0']:g} rad, "
                    f"q_e = {v['q_e']:g} rad): {exc}"]
        self.write_outputs(self.plant.output())
        return []

    def step(self, t, h):
        v = self.v
        return self.plant.step(t, h, {"q_ref": v["q_ref"], "torque_disturbance": v["torque_disturbance"]})

    def internal_state(self):
        plant = getattr(self, "plant", None)
        return None if plant is None else plant.get_state()

    def restore_internal_state(self, state):
        self.plant.set_state(state)

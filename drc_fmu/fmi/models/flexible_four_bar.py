"""FMI 2.0 co-simulation FMU of the flexible four-bar plant (thin adapter over `drc_fmu.plant.model`)."""

from pythonfmu import DefaultExperiment

from drc_fmu.fmi.glue import FmuModel, Var
from drc_fmu.mechanics.fourbar import AssemblyError, FourBarParams
from drc_fmu.mechanics.fourbar_params import FRACTIONS, POSITIVE
from drc_fmu.plant.model import DEFAULT_Q_E, MODELS, Plant
from drc_fmu.plant.servo import ServoGains


_P = FourBarParams()
_S = ServoGains()

_GEOMETRY = ("frame", "crank", "coupler", "follower")


def _mechanism(name, unit, description):
    """A FourBarParams field as a parameter, with the range FourBarParams.validate enforces."""
    return Var(name, "parameter", float(getattr(_P, name)), unit=unit, low=0.0, low_open=name in POSITIVE,
               high=1.0 if name in FRACTIONS else None, description=description)


def _non_negative(name, unit, description, source):
    return Var(name, "parameter", float(getattr(source, name)), unit=unit, low=0.0, description=description)


class FlexibleFourBar(FmuModel):
    """Flexible four-bar linkage driven at the crank by a P-PI servo (paper Table 1, Fig. 3).

    All three moving links are flexible (ERLS finite-element model, e = 15 elastic DOFs by
    default); a position P loop (sampled every integration_step) with velocity feed-forward
    commands the drive's speed PI and current loop, which drive the crank root. Strain gauges on
    crank, follower and coupler. model = "nonlinear" (default) integrates the nonlinear ERLS
    equations by generalized-alpha with Newton iterations; model = "linear" uses the model
    linearized at q_e, discretized exactly. The plant starts at rest in static equilibrium at q0
    with the servo holding the gravity torque, so q_ref = q0 keeps it still. Any doStep length
    works: it is split into ceil(h / integration_step) equal internal steps, inputs held.
    encoder_lines = 0 (default) is an ideal encoder; the paper's has 20000 lines (80000 counts/rev).
    """

    VARIABLES = (
        Var("q_ref", "input", 0.0, unit="rad", low=-3.141592653589793, high=3.141592653589793,
            description="crank position reference"),
        Var("torque_disturbance", "input", 0.0, unit="N.m", description="external torque on the crank"),
        Var("q", "output", 0.0, unit="rad", description="crank angle (encoder reading)"),
        Var("qd", "output", 0.0, unit="rad/s", description="crank speed"),
        Var("strain_crank", "output", 0.0, unit="1", description="crank gauge surface strain"),
        Var("strain_follower", "output", 0.0, unit="1", description="follower gauge surface strain"),
        Var("strain_coupler", "output", 0.0, unit="1", description="coupler gauge surface strain"),
        Var("motor_torque", "output", 0.0, unit="N.m", description="motor torque at the crank root"),
        Var("follower_angle", "output", 0.0, unit="rad", description="follower angle D->C from +x"),
        _mechanism("frame", "m", "frame length A-D"),
        _mechanism("crank", "m", "crank length A-B"),
        _mechanism("coupler", "m", "coupler length B-C"),
        _mechanism("follower", "m", "follower length D-C"),
        _mechanism("EI", "N.m2", "flexural stiffness of every link"),
        _mechanism("area", "m2", "cross-section area (square section)"),
        _mechanism("density", "kg/m3", "material density"),
        _mechanism("mass_B", "kg", "lumped mass at joint B"),
        _mechanism("mass_C", "kg", "lumped mass at joint C"),
        _mechanism("inertia_A", "kg.m2", "lumped inertia at A (crank root, motor side)"),
        _mechanism("inertia_D", "kg.m2", "lumped inertia at D (follower root)"),
        _mechanism("payload_mass", "kg", "extra point mass at C"),
        _mechanism("eta", "1/s", "Rayleigh damping, mass-proportional"),
        _mechanism("lam", "s", "Rayleigh damping, stiffness-proportional"),
        _mechanism("gravity", "m/s2", "gravitational acceleration along -y"),
        Var("elements_crank", "parameter", int(_P.elements[0]), low=1, high=40, description="elements on the crank"),
        Var("elements_coupler", "parameter", int(_P.elements[1]), low=1, high=40,
            description="elements on the coupler"),
        Var("elements_follower", "parameter", int(_P.elements[2]), low=1, high=40,
            description="elements on the follower"),
        _mechanism("gauge_crank", "1", "crank gauge position, fraction of the length from A"),
        _mechanism("gauge_follower", "1", "follower gauge position, fraction of the length from D"),
        _mechanism("gauge_coupler", "1", "coupler gauge position, fraction of the length from B"),
        Var("Kpp", "parameter", _S.Kpp, unit="1/s", low=0.0, low_open=True, description="position loop gain"),
        Var("Kpv", "parameter", _S.Kpv, unit="N.m.s/rad", low=0.0, low_open=True,
            description="speed loop proportional gain"),
        Var("Tiv", "parameter", _S.Tiv, unit="s", low=0.0, low_open=True,
            description="speed loop integral action time"),
        Var("T_current", "parameter", _S.T_current, unit="s", low=0.0, low_open=True,
            description="current (torque) loop time constant"),
        Var("T_ff", "parameter", _S.T_ff, unit="s", low=0.0, low_open=True,
            description="velocity feed-forward derivative filter time constant"),
        Var("torque_limit", "parameter", _S.torque_limit, unit="N.m", low=0.0, low_open=True,
            description="motor torque limit (anti-windup)"),
        Var("feedforward", "parameter", True, description="velocity feed-forward on"),
        Var("encoder_lines", "parameter", int(_S.encoder_lines), low=0,
            description="encoder radial lines, 4 counts per line; 0 = ideal"),
        _non_negative("ripple_amplitude", "N.m", "motor ripple torque amplitude", _S),
        _non_negative("ripple_periods", "1", "ripple periods per crank revolution", _S),
        Var("model", "parameter", "nonlinear", choices=MODELS,
            description="nonlinear ERLS or linearized at q_e"),
        Var("q0", "parameter", 0.0, unit="rad", description="initial crank angle (static equilibrium)"),
        Var("q_e", "parameter", DEFAULT_Q_E, unit="rad", description="linearization point (linear model)"),
        Var("integration_step", "parameter", 1e-3, unit="s", low=0.0, high=0.1, low_open=True,
            description="internal step of integrator and position loop"),
    )

    _MECHANISM = ("frame", "crank", "coupler", "follower", "EI", "area", "density", "mass_B", "mass_C",
                  "inertia_A", "inertia_D", "payload_mass", "eta", "lam", "gravity", "gauge_crank",
                  "gauge_follower", "gauge_coupler")
    _SERVO = ("Kpp", "Kpv", "Tiv", "T_current", "T_ff", "torque_limit", "feedforward", "encoder_lines",
              "ripple_amplitude", "ripple_periods")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # the paper's maneuver with its settling, at the paper's 1 kHz
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=2.5, step_size=1e-3)

    def setup(self):
        v = self.v
        if "q_ref" not in self.assigned:
            v["q_ref"] = v["q0"]  # an importer that only moved q0 means "hold there", not "go to 0"
        params = FourBarParams(**{name: float(v[name]) for name in self._MECHANISM},
                               elements=(int(v["elements_crank"]), int(v["elements_coupler"]),
                                         int(v["elements_follower"])))
        gains = ServoGains(**{name: v[name] for name in self._SERVO})
        try:
            self.plant = Plant(v["model"], params=params, servo=gains, q0=v["q0"], h=v["integration_step"],
                               q_e=v["q_e"])
        except AssemblyError as exc:
            lengths = ", ".join(f"{name} = {v[name]:g} m" for name in _GEOMETRY)
            return [f"the linkage does not assemble ({lengths}; q0 = {v['q0']:g} rad, "
                    f"q_e = {v['q_e']:g} rad): {exc}"]
        self.write_outputs(self.plant.outputs)
        return []

    def step(self, t, h):
        v = self.v
        return self.plant.step(t, h, v["q_ref"], v["torque_disturbance"])

    def internal_state(self):
        plant = getattr(self, "plant", None)
        return None if plant is None else plant.state()

    def restore_internal_state(self, state):
        self.plant.set_state(state)

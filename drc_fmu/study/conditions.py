"""The operating conditions of the study: the plant, servo and sensors a method meets, as plain data.

A :class:`Condition` changes what the *plant* is (payload, EI, servo gains, encoder), what
happens to it (torque pulses: a disturbance after the move, or a kick before it that leaves the
links ringing when the move starts), what the controller *measures* (gauge bias and noise, applied
to the controller's strain inputs only: the metrics always read the true strains) and, optionally,
the *move* (another end angle or start time). Every method is designed on the nominal model for
the paper's move and meets the condition unaware of it: that is the model error.

Every condition is data for every master (`plant_start`, `inputs`, `transforms`): FMU start
values of the plant, exogenous signals and connection transforms in the signal format of
`drc_cosim.signals` (``{"kind": "pulse", ...}``, ``constant``, ``noise`` with a seed), so the same
condition runs through the FMUs and through the Python blocks. Users write their own in a study
file (`drc_fmu.study.userfile`).

Choices (docs/comparison.md):

- payload at C up to `PAYLOAD_20` = 0.352 kg, the mass that lowers the closed-loop first mode at
  0.35 rad by 20 % (46.2 -> 36.8 rad/s); at the end posture (0.7 rad) the first mode moves -14 %;
- EI x0.8 .. x1.2: the first mode moves -9 % / +8 % at 0.35 rad, -5 % / +14 % at the end posture
  against the nominal design mode (the servo adds stiffness);
- servo gains Kpp and Kpv x0.7 and x1.3 (Tiv kept);
- disturbance: `PULSE` N.m rectangular pulses of `PULSE_LENGTH` s at `PULSE_TIMES`, one during the
  move and one after it; the residual window of that condition starts one first-mode period after
  the last pulse ends (:meth:`Condition.window_start`), so it measures how fast a method removes
  the vibration a pulse leaves, not the first response that no method can prevent;
- initial vibration: a torque kick `KICK` N.m x `KICK_LENGTH` s at `KICK_TIME`, 0.3 s before the
  move, so the links ring (~20 µε on the crank gauge) when the move starts;
- gauges: bias `GAUGE_BIAS` and white noise `GAUGE_NOISE` (standard deviation, one draw per 1 ms
  communication step, seeded: runs are deterministic) on the controller's strain inputs;
- the paper's 20000-line encoder (80000 counts per turn, 78.5 µrad quantization) in the servo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

PAYLOAD_20 = 0.352
"""Payload at C [kg] that lowers the closed-loop first mode at 0.35 rad by 20 % (brentq on the linearization)."""
PULSE, PULSE_LENGTH, PULSE_TIMES = 0.5, 0.02, (0.8, 1.8)
"""Disturbance pulses [N.m], [s], start times [s] (0.8 s: mid-move; 1.8 s: after the move)."""
KICK, KICK_LENGTH, KICK_TIME = 3.0, 0.01, 0.2
"""Pre-move torque impulse [N.m], [s], start [s] that sets the links ringing before the move."""
GAUGE_BIAS, GAUGE_NOISE = 10e-6, 2e-6
"""Gauge bias and noise standard deviation [1] (10 and 2 µε) on the controller's strain inputs."""
ENCODER_LINES = 20000
"""The paper's encoder (section 4.2)."""
MOVE_KEYS = ("q_start", "q_end", "t_start")
"""What a condition may change in the move (the method keeps its own duration and profile)."""
STRAIN_INPUTS = ("strain_crank", "strain_follower")
"""The controller's strain inputs a gauge condition acts on (the plant's gauge outputs of the same names)."""
CONTROLLER = "DRC"
"""Block (FMU instance) name of the reference generator in the study's loop and scenarios."""


@dataclass(frozen=True)
class Condition:
    """One operating condition.

    Attributes
    ----------
    name : str
        Identifier (file names, tables).
    payload_mass : float
        Extra mass at C [kg].
    ei_scale, servo_scale : float
        Factors on the links' EI and on the servo gains Kpp, Kpv [1].
    encoder_lines : int
        Encoder lines (0 = ideal).
    pulses : tuple of (start [s], length [s], torque [N.m])
        Torque pulses at the crank (disturbances, or a kick before the move).
    gauge_bias, gauge_noise : float
        Bias and noise standard deviation of the controller's strain inputs [1].
    move : tuple of (key, value)
        Changes to the move, keys in `MOVE_KEYS` [rad, s]; () = the paper's move.
    group : str
        Table grouping: "nominal", "model", "payload", "EI", "servo", "disturbance", "sensor", "move".
    seed : int
        Seed of the gauge noise (crank gauge `seed`, follower ``seed + 1``, ...).
    """

    name: str
    payload_mass: float = 0.0
    ei_scale: float = 1.0
    servo_scale: float = 1.0
    encoder_lines: int = 0
    pulses: tuple = ()
    gauge_bias: float = 0.0
    gauge_noise: float = 0.0
    move: tuple = ()
    group: str = "nominal"
    seed: int = field(default=0)

    def __post_init__(self):
        errors = validate(self)
        if errors:
            raise ValueError(f"condition {self.name!r}: " + "; ".join(errors))

    # -- the plant -------------------------------------------------------------------------
    def four_bar_params(self, base=None):
        """`FourBarParams` of this condition (over `base`, default the plant's defaults)."""
        from drc_fmu.mechanics.fourbar import FourBarParams

        base = FourBarParams() if base is None else base
        return replace(base, payload_mass=base.payload_mass + self.payload_mass, EI=base.EI * self.ei_scale)

    def servo_gains(self):
        """`ServoGains` of this condition (defaults scaled)."""
        from drc_fmu.plant.servo import ServoGains

        g = ServoGains()
        return replace(g, Kpp=g.Kpp * self.servo_scale, Kpv=g.Kpv * self.servo_scale,
                       encoder_lines=self.encoder_lines)

    @property
    def plant_only(self) -> bool:
        """True when only what the controller measures differs from a plant condition
        (`sensor_base`): an open-loop method's run is then that condition's run."""
        return bool(self.gauge_bias or self.gauge_noise)

    def sensor_base(self) -> "Condition":
        """This condition with ideal gauges (the plant an open-loop method meets)."""
        return replace(self, gauge_bias=0.0, gauge_noise=0.0)

    def move_law(self, base):
        """`base` (a `MotionLaw`) with this condition's changes to the move."""
        return replace(base, **dict(self.move)) if self.move else base

    def window_start(self, common: float, period: float) -> float:
        """Start of this condition's residual window [s]: the common one, or, when a pulse ends
        later, one first-mode `period` [s] after the last pulse ends (the vibration it left)."""
        ends = [start + length for start, length, _ in self.pulses]
        return max([common] + [e + period for e in ends if e + period > common])

    def definition(self) -> dict:
        """Every field as plain data (the results file's key; changing a condition re-runs it)."""
        from dataclasses import asdict

        return asdict(self)


def validate(c: Condition) -> list[str]:
    """Messages for every field of `c` outside its range (empty when valid)."""
    out = []

    def number(name, value, low=None, low_open=False, high=None):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            out.append(f"{name} = {value!r} must be a finite number")
            return
        if low is not None and (value < low or (low_open and value == low)):
            out.append(f"{name} = {value!r} is outside the allowed range {'(' if low_open else '['}{low}, "
                       f"{high if high is not None else 'inf'}{']' if high is not None else ')'}")
        elif high is not None and value > high:
            out.append(f"{name} = {value!r} is outside the allowed range [{low}, {high}]")

    if not isinstance(c.name, str) or not c.name or not c.name.replace("_", "").replace("-", "").replace(
            "+", "").replace(".", "").isalnum():
        out.append(f"name = {c.name!r} must be a non-empty identifier (letters, digits, _ - + .)")
    number("payload_mass [kg]", c.payload_mass, 0.0)
    number("ei_scale", c.ei_scale, 0.0, True, 10.0)
    number("servo_scale", c.servo_scale, 0.0, True, 10.0)
    if isinstance(c.encoder_lines, bool) or not isinstance(c.encoder_lines, int) or c.encoder_lines < 0:
        out.append(f"encoder_lines = {c.encoder_lines!r} must be an integer >= 0")
    if not isinstance(c.pulses, tuple):
        out.append(f"pulses = {c.pulses!r} must be a tuple of (start, length, torque)")
    else:
        for i, p in enumerate(c.pulses):
            if not (isinstance(p, tuple) and len(p) == 3):
                out.append(f"pulses[{i}] = {p!r} must be (start [s], length [s], torque [N.m])")
                continue
            number(f"pulses[{i}].start [s]", p[0], 0.0)
            number(f"pulses[{i}].length [s]", p[1], 0.0, True, 1.0)
            number(f"pulses[{i}].torque [N.m]", p[2], -10.0, False, 10.0)
    number("gauge_bias [1]", c.gauge_bias, -1e-3, False, 1e-3)
    number("gauge_noise [1]", c.gauge_noise, 0.0, False, 1e-3)
    if isinstance(c.seed, bool) or not isinstance(c.seed, int) or c.seed < 0:
        out.append(f"seed = {c.seed!r} must be an integer >= 0")
    if not isinstance(c.move, tuple):
        out.append(f"move = {c.move!r} must be a tuple of (key, value)")
    else:
        for item in c.move:
            key = item[0] if isinstance(item, tuple) and len(item) == 2 else None
            if key not in MOVE_KEYS:
                out.append(f"move key {item!r} must be one of {', '.join(MOVE_KEYS)}")
            else:
                number(f"move.{key}", item[1], 0.0 if key == "t_start" else -3.0, False, 3.0)
    return out


# -- conditions as data for every master (FMU start values, signals, transforms) -------------------

def plant_start(condition: Condition) -> dict:
    """FMU start values of the plant under `condition` (only what differs from the plant's defaults).

    Names are the plant FMU's variables (`FourBarParams`, `ServoGains` fields).
    """
    from drc_fmu.mechanics.fourbar import FourBarParams
    from drc_fmu.plant.servo import ServoGains

    p, g = condition.four_bar_params(), condition.servo_gains()
    p0, g0 = FourBarParams(), ServoGains()
    out = {}
    for obj, ref, names in ((p, p0, ("payload_mass", "EI")), (g, g0, ("Kpp", "Kpv", "encoder_lines"))):
        for n in names:
            if getattr(obj, n) != getattr(ref, n):
                out[n] = getattr(obj, n)
    return out


def inputs(condition: Condition, plant: str = "plant") -> dict:
    """Exogenous inputs of `condition`: ``{"plant.torque_disturbance": [pulse specs]}`` or {}."""
    if not condition.pulses:
        return {}
    return {f"{plant}.torque_disturbance": [
        {"kind": "pulse", "start": float(s), "duration": float(d), "amplitude": float(a)}
        for s, d, a in condition.pulses]}


def transforms(condition: Condition, controller: str = CONTROLLER) -> dict:
    """Connection transforms of `condition` on the controller's strain inputs, or {}.

    ``{"DRC.strain_crank": [{"kind": "constant", "value": bias}, {"kind": "noise", "std": ..., "seed": ...}],
    ...}``: added to the connected (true) strain; gauge i's noise is seeded ``seed + i``.
    """
    out = {}
    for i, name in enumerate(STRAIN_INPUTS):
        specs = []
        if condition.gauge_bias:
            specs.append({"kind": "constant", "value": float(condition.gauge_bias)})
        if condition.gauge_noise:
            specs.append({"kind": "noise", "std": float(condition.gauge_noise), "seed": int(condition.seed + i)})
        if specs:
            out[f"{controller}.{name}"] = specs
    return out


# -- the default conditions ------------------------------------------------------------------------

def _noisy(c: Condition, name: str | None = None) -> Condition:
    return replace(c, name=name or f"{c.name}+noise", gauge_noise=GAUGE_NOISE, group="sensor", seed=7)


def _defaults() -> list[Condition]:
    nominal = Condition("nominal")
    model = [Condition("payload_20", payload_mass=PAYLOAD_20, group="model"),
             Condition("EI_-20", ei_scale=0.8, group="model"),
             Condition("EI_+20", ei_scale=1.2, group="model")]
    return [
        nominal, *model,
        Condition("payload_10", payload_mass=PAYLOAD_20 / 2, group="payload"),
        Condition("EI_-10", ei_scale=0.9, group="EI"),
        Condition("EI_+10", ei_scale=1.1, group="EI"),
        Condition("servo_-30", servo_scale=0.7, group="servo"),
        Condition("servo_+30", servo_scale=1.3, group="servo"),
        Condition("disturbance", pulses=tuple((t, PULSE_LENGTH, PULSE) for t in PULSE_TIMES), group="disturbance"),
        Condition("initial_vibration", pulses=((KICK_TIME, KICK_LENGTH, KICK),), group="disturbance"),
        Condition("gauge_bias_noise", gauge_bias=GAUGE_BIAS, gauge_noise=GAUGE_NOISE, group="sensor", seed=3),
        _noisy(nominal, "gauge_noise"),
        *[_noisy(c) for c in model],
        Condition("encoder_20000", encoder_lines=ENCODER_LINES, group="sensor"),
    ]


CONDITIONS = {c.name: c for c in _defaults()}
"""Every condition of the default study, by name."""

MODEL_ERROR = ("payload_20", "EI_-20", "EI_+20")
"""The +-20 % model-error conditions the goal averages over."""
MODEL_ERROR_NOISY = tuple(f"{c}+noise" for c in MODEL_ERROR)
"""The same with 2 µε gauge noise on the controller's inputs."""
SELECTION = ("nominal", "EI_-10", "EI_+10", "payload_10")
"""Conditions every configuration of a feedback family is selected on (held-out evaluation)."""
REPORT = tuple(c for c in CONDITIONS if c not in SELECTION)
"""Conditions the goal's figures come from (none of them used for selection)."""
PAYLOAD_CURVE = ("nominal", "payload_10", "payload_20")
EI_CURVE = ("EI_-20", "EI_-10", "nominal", "EI_+10", "EI_+20")
"""Conditions of the robustness curves, in order of the swept quantity."""

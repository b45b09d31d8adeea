"""The operating conditions of the study: the plant, servo and sensors a method meets.

A :class:`Condition` changes what the *plant* is (payload, EI, servo gains, encoder), what
happens to it (a torque disturbance, vibration already present when the move starts) or what
the DRC *measures* (gauge bias and noise, applied with ``interconnect(transform=...)`` to the
DRC's inputs only: the metrics always read the true strains). Every method is designed on the
nominal model and meets the condition unaware of it: that is the model error.

Choices (docs/comparison.md):

- payload at C up to `PAYLOAD_20` = 0.352 kg, the mass that lowers the closed-loop first mode
  by 20 % (46.3 -> 37.1 rad/s, `drc_fmu.control.shapers.closed_loop_first_mode`);
- EI x0.8 .. x1.2 (the first closed-loop mode moves -9 % .. +8 %: the servo adds stiffness);
- servo gains Kpp and Kpv x0.7 and x1.3 (Tiv kept);
- torque disturbance: `PULSE` N.m rectangular pulses of `PULSE_LENGTH` s at `PULSE_TIMES`, one
  during the move and one after it (in the residual window);
- initial vibration: a torque impulse `KICK` N.m x `KICK_LENGTH` s at `KICK_TIME`, 0.3 s before
  the move, so the links ring (~20 µε on the crank gauge) when the move starts: unknown initial
  conditions without touching the plant's internals;
- gauges: bias `GAUGE_BIAS` on each gauge and white noise `GAUGE_NOISE` (standard deviation,
  one draw per 1 ms sample, seeded: runs are deterministic) on the DRC's strain inputs;
- the paper's 20000-line encoder (80000 counts per turn, 78.5 µrad quantization) in the servo.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

PAYLOAD_20 = 0.352
"""Payload at C [kg] that lowers the closed-loop first mode by 20 % (brentq on the linearization)."""
PULSE, PULSE_LENGTH, PULSE_TIMES = 0.5, 0.02, (0.8, 1.8)
"""Disturbance pulses [N.m], [s], start times [s] (0.8 s: mid-move; 1.8 s: in the residual window)."""
KICK, KICK_LENGTH, KICK_TIME = 3.0, 0.01, 0.2
"""Pre-move torque impulse [N.m], [s], start [s] that sets the links ringing before the move."""
GAUGE_BIAS, GAUGE_NOISE = 10e-6, 2e-6
"""Gauge bias and noise standard deviation [1] (10 and 2 µε) on the DRC's strain inputs."""
ENCODER_LINES = 20000
"""The paper's encoder (section 4.2)."""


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
        Torque disturbance pulses at the crank.
    gauge_bias, gauge_noise : float
        Bias and noise std of the DRC's strain inputs [1].
    group : str
        "nominal", "model" (model error: the goal's average), "payload", "EI", "servo",
        "disturbance", "sensor".
    """

    name: str
    payload_mass: float = 0.0
    ei_scale: float = 1.0
    servo_scale: float = 1.0
    encoder_lines: int = 0
    pulses: tuple = ()
    gauge_bias: float = 0.0
    gauge_noise: float = 0.0
    group: str = "nominal"
    seed: int = field(default=0, compare=False)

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

    def disturbance(self):
        """Torque disturbance f(t) [N.m] for ``interconnect(exogenous=...)``, or None."""
        if not self.pulses:
            return None
        pulses = tuple(self.pulses)

        def torque(t):
            return sum(a for start, length, a in pulses if start <= t < start + length - 1e-12)
        return torque

    def gauge_transform(self):
        """Per DRC strain input a function of the true strain, or {} (ideal gauges)."""
        if not (self.gauge_bias or self.gauge_noise):
            return {}
        out = {}
        for i, gauge in enumerate(("strain_crank", "strain_follower")):
            rng = np.random.default_rng([self.seed, i])
            bias, noise = self.gauge_bias, self.gauge_noise

            def measured(value, rng=rng, bias=bias, noise=noise):
                return value + bias + noise * float(rng.standard_normal())
            out[gauge] = measured
        return out


def _model_errors():
    return [Condition("payload_20", payload_mass=PAYLOAD_20, group="model"),
            Condition("EI_-20", ei_scale=0.8, group="model"),
            Condition("EI_+20", ei_scale=1.2, group="model")]


CONDITIONS = {c.name: c for c in [
    Condition("nominal"),
    *_model_errors(),
    Condition("payload_10", payload_mass=PAYLOAD_20 / 2, group="payload"),
    Condition("EI_-10", ei_scale=0.9, group="EI"),
    Condition("EI_+10", ei_scale=1.1, group="EI"),
    Condition("servo_-30", servo_scale=0.7, group="servo"),
    Condition("servo_+30", servo_scale=1.3, group="servo"),
    Condition("disturbance", pulses=tuple((t, PULSE_LENGTH, PULSE) for t in PULSE_TIMES), group="disturbance"),
    Condition("initial_vibration", pulses=((KICK_TIME, KICK_LENGTH, KICK),), group="disturbance"),
    Condition("gauge_bias_noise", gauge_bias=GAUGE_BIAS, gauge_noise=GAUGE_NOISE, group="sensor"),
    Condition("encoder_20000", encoder_lines=ENCODER_LINES, group="sensor"),
]}
"""Every condition of the default study, by name."""

MODEL_ERROR = tuple(c.name for c in CONDITIONS.values() if c.group == "model")
"""The +-20 % model-error conditions the goal averages over."""
PAYLOAD_CURVE = ("nominal", "payload_10", "payload_20")
EI_CURVE = ("EI_-20", "EI_-10", "nominal", "EI_+10", "EI_+20")
"""Conditions of the robustness curves, in order of the swept quantity."""

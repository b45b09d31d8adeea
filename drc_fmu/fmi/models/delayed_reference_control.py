"""FMI 2.0 co-simulation FMU of the DRC outer loop (thin adapter over `drc_fmu.control.drc`)."""

import numpy as np

from drc_fmu.control.design import parameter_set
from drc_fmu.control.drc import N_ELASTIC, DelayedReferenceControl as _Controller, DRCParameters
from drc_fmu.fmi.glue import FmuModel, Var
from drc_fmu.control.motion import PROFILES

STRAIN_LIMIT = 0.01
"""Largest accepted |gauge strain| [1]."""

_B = parameter_set("b")          # defaults: controller "b" on the paper maneuver


class DelayedReferenceControl(FmuModel):
    """Delayed Reference Control (Caracciolo, Richiedei, Trevisani, eq. (16)).

    Strains in, delayed crank reference out: dtau/dt = -I_cut tau - K(beta) eps,
    K(beta) = beta (M_ER^T Omega G0) / (beta^2 M_ER^T Omega M_ER + psi),
    G0 = g [k_crank, k_follower], q_ref = q_plan(t - tau), beta = dq_plan/dl.

    A digital controller: RK4 on a fixed grid of sample_period; every sample
    instant inside a communication step reads the strain inputs of that step;
    the outputs are those of the last sample instant reached (zero-order hold),
    so any step length gives the same samples. Vectors M_ER, Omega (diagonal of
    the weighting) and g have e = 15 entries (the paper's model). With
    drc_enabled = false, tau = 0 and q_ref is the planned motion law.
    Defaults: controller "b" of the paper on its maneuver (0 -> 0.7 rad in 0.6 s
    from t = 0.5 s, trapezoidal speed).
    """

    VARIABLES = (
        # |strain| <= 1 %: steel links yield near 0.2 %, so anything beyond is a sensor fault, which
        # the law would otherwise turn into a delay of ~1e28 s (finite, bounded and useless)
        Var("strain_crank", "input", 0.0, unit="1", low=-STRAIN_LIMIT, high=STRAIN_LIMIT,
            description="crank gauge strain"),
        Var("strain_follower", "input", 0.0, unit="1", low=-STRAIN_LIMIT, high=STRAIN_LIMIT,
            description="follower gauge strain"),
        Var("q_ref", "output", float(_B.q_start), unit="rad",
            description="delayed crank position reference q_plan(l)"),
        Var("qd_ref", "output", 0.0, unit="rad/s", description="dq_ref/dt = beta dl/dt"),
        Var("tau", "output", 0.0, unit="s", description="time delay"),
        Var("l", "output", 0.0, unit="s", description="action reference parameter t - tau"),
        Var("beta", "output", 0.0, unit="rad/s", description="planned velocity dq_plan/dl at l"),
        Var("k_crank", "parameter", float(_B.k_crank), description="gain on strain_crank [s/unit strain]"),
        Var("k_follower", "parameter", float(_B.k_follower),
            description="gain on strain_follower [s/unit strain]"),
        Var("I_cut", "parameter", float(_B.I_cut), unit="rad/s", low=0.0,
            description="high-pass cut-off of the strain filter"),
        Var("psi", "parameter", float(_B.psi), low=0.0, description="regularization (psi >= 0)"),
        Var("M_ER", "parameter", [float(x) for x in _B.M_ER], size=N_ELASTIC,
            description="elastic-rigid inertial coupling at q_e = 0.35 rad (eq. (2))"),
        Var("Omega", "parameter", [1.0] * N_ELASTIC, size=N_ELASTIC, low=0.0, low_open=True,
            description="diagonal of the weighting matrix"),
        Var("g", "parameter", [float(x) for x in _B.g], size=N_ELASTIC,
            description="gain direction in elastic coordinates"),
        Var("drc_enabled", "parameter", True, description="false: planned reference untouched"),
        Var("q_start", "parameter", float(_B.q_start), unit="rad", description="initial position"),
        Var("q_end", "parameter", float(_B.q_end), unit="rad", description="final position"),
        Var("t_start", "parameter", float(_B.t_start), unit="s", description="planned start of motion"),
        Var("t_motion", "parameter", float(_B.t_motion), unit="s", low=0.0, low_open=True,
            description="planned motion time"),
        Var("profile", "parameter", "trapezoidal", choices=PROFILES, description="motion law"),
        Var("accel_fraction", "parameter", float(_B.accel_fraction), low=0.0, high=0.5, low_open=True,
            description="trapezoidal: fraction of t_motion accelerating (0.5 = triangular)"),
        Var("sample_period", "parameter", float(_B.sample_period), unit="s", low=0.0, low_open=True,
            description="controller sample period (RK4 step); any doStep length works"),
    )

    _PARAMS = ("k_crank", "k_follower", "I_cut", "psi", "drc_enabled", "q_start", "q_end",
               "t_start", "t_motion", "profile", "accel_fraction", "sample_period")

    def setup(self):
        v = self.v
        params = DRCParameters(**{name: v[name] for name in self._PARAMS},
                               M_ER=np.array(v["M_ER"], dtype=float),
                               Omega=np.array(v["Omega"], dtype=float),
                               g=np.array(v["g"], dtype=float))
        problems = params.errors()
        if problems:
            return problems
        self.controller = _Controller(params, t0=self._start_time)
        self.write_outputs(self.controller.outputs())
        return []

    def step(self, t, h):
        v = self.v
        return self.controller.step(t, h, (v["strain_crank"], v["strain_follower"]))

    def internal_state(self):
        controller = getattr(self, "controller", None)
        return None if controller is None else controller.get_state()

    def restore_internal_state(self, state):
        self.controller.set_state(state)

"""The toy plant of fmus/examples/two_axis_arm.json, and a strain record to replay through its DRC FMU.

`ToyArm` is the made-up two-axis arm that the model file describes with its ``modes`` and ``servo``
(a `drc_cosim.blocks.Block`): two servoed joints, three lightly damped modes, three gauges.
Running this file writes fmus/examples/two_axis_arm_strains.csv: the three gauges while the arm
makes the file's move with no DRC, starting with a modal deflection (columns time, strain_root,
strain_mid, strain_tip), for

    drc-cosim build-drc fmus/examples/two_axis_arm.json --out fmus/TwoAxisArm.fmu
    fmpy simulate fmus/TwoAxisArm.fmu --input-file fmus/examples/two_axis_arm_strains.csv \\
        --output-interval 0.001 --stop-time 2.5 --output-file arm_replay.csv

Run: python fmus/examples/make_arm_strains.py
"""

import json
from pathlib import Path

import numpy as np
from scipy.linalg import expm

MODEL = Path(__file__).with_name("two_axis_arm.json")
U0 = (3e-4, 2e-4, 0.0)
"""Modal deflection the arm carries into the move (an initial condition the planner does not know)."""


class ToyArm:
    """The example's toy plant (``modes``, ``servo``): two servoed joints, three lightly damped modes, three gauges.

    x = [q (2), qd (2), u (3), ud (3)]; q'' = ws^2 (q_ref - q) - 2 zs ws q';
    u'' + 2 zeta w u' + w^2 u = -M_ER q''; strains = S u. Exact discretization with q_ref held.
    """

    inputs = ("q_ref_shoulder", "q_ref_elbow")
    outputs = ("strain_root", "strain_mid", "strain_tip")

    def __init__(self, data, h=1e-3, u0=(0.0, 0.0, 0.0)):
        modes, servo = data["modes"], data["servo"]
        w, zeta, M = np.array(modes["omega"]), modes["zeta"], np.array(data["M_ER"])
        ws, zs = servo["omega"], servo["zeta"]
        self.S, self.u0 = np.array(modes["S"]), np.array(u0)
        A, B = np.zeros((10, 10)), np.zeros((10, 2))
        A[0:2, 2:4] = np.eye(2)
        A[2:4, 0:2], A[2:4, 2:4], B[2:4] = -ws ** 2 * np.eye(2), -2 * zs * ws * np.eye(2), ws ** 2 * np.eye(2)
        A[4:7, 7:10] = np.eye(3)
        A[7:10, 4:7], A[7:10, 7:10] = -np.diag(w ** 2), -np.diag(2 * zeta * w)
        A[7:10] -= M @ A[2:4]
        B[7:10] -= M @ B[2:4]
        E = expm(np.block([[A, B], [np.zeros((2, 12))]]) * h)
        self.Ad, self.Bd = E[:10, :10], E[:10, 10:]
        self.reset()

    def reset(self, t0=0.0):
        self.x = np.concatenate([np.zeros(4), self.u0, np.zeros(3)])

    def output(self):
        return dict(zip(self.outputs, (self.S @ self.x[4:7]).tolist()))

    def step(self, t, h, inputs):
        self.x = self.Ad @ self.x + self.Bd @ np.array([inputs[n] for n in self.inputs])
        return self.output()

    def get_state(self):
        return self.x.copy()

    def set_state(self, state):
        self.x = state.copy()



def main(path=Path(__file__).with_name("two_axis_arm_strains.csv")):
    import dataclasses

    from drc_cosim.blocks import interconnect
    from drc_fmu.control.drc import DelayedReferenceControl
    from drc_fmu.control.model_file import load_model

    data = json.loads(MODEL.read_text())
    drc = DelayedReferenceControl(dataclasses.replace(load_model(MODEL), drc_enabled=False))
    wiring = {"DRC.q_ref_shoulder": "arm.q_ref_shoulder", "DRC.q_ref_elbow": "arm.q_ref_elbow",
              "arm.strain_root": "DRC.strain_root", "arm.strain_mid": "DRC.strain_mid",
              "arm.strain_tip": "DRC.strain_tip"}
    res = interconnect({"DRC": drc, "arm": ToyArm(data, u0=U0)}, wiring, step=1e-3, stop_time=2.5)
    columns = [res["time"]] + [res[f"arm.strain_{g}"] for g in data["gauges"]]
    np.savetxt(path, np.column_stack(columns), delimiter=",", fmt=["%.4f"] + ["%.9e"] * 3,
               header="time," + ",".join(f"strain_{g}" for g in data["gauges"]), comments="")
    print(f"wrote {path}: {len(res['time'])} rows")


if __name__ == "__main__":
    main()

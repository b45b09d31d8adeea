"""An importer that loaded, and broke, its own ``drc_fmu`` runs the plant FMU in its process.

The plant FMU carries its code as a renamed package (``resources/drc_fmu_<model>/``), so the
importer's sabotaged ``drc_fmu.plant.model.Plant`` must not change what the FMU computes.
Prints one JSON object: the FMU's crank angle q [rad] at the first and last output point, and
how often the importer's broken ``Plant.step`` was called (must stay 0).

    python tests/drivers/sabotaged_importer.py FlexibleFourBar.fmu --q-ref 0.1 --stop-time 1.0
"""

from __future__ import annotations

import argparse
import json
import sys


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("fmu")
    parser.add_argument("--q-ref", type=float, default=0.1, help="held crank reference [rad]")
    parser.add_argument("--stop-time", type=float, default=1.0, help="[s]")
    args = parser.parse_args(argv)

    import drc_fmu.plant.model
    from fmpy import simulate_fmu

    calls = []

    def broken_step(self, t, h, inputs):  # the importer's copy: records the call, returns garbage
        calls.append(t)
        return {name: 123.0 for name in self.outputs}

    drc_fmu.plant.model.Plant.step = broken_step
    res = simulate_fmu(args.fmu, stop_time=args.stop_time, output_interval=1e-3,
                       start_values={"q_ref": args.q_ref}, output=["q"])
    print(json.dumps({"q_first": float(res["q"][0]), "q_last": float(res["q"][-1]), "broken_calls": len(calls)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The strain maps' error against the plant's own static and quasi-static strain (docs/drc.md numbers).

    python benchmarks/bench_drc_maps.py [--json docs/data/strain_maps.json]

Three numbers per gauge (crank, follower), against `drc_fmu.control.strain_maps.quasi_static_strain`
of the nominal plant model, between the grid points of the stored maps:

- the static (gravity) strain over the paper's postures [0, 0.7] rad and over the whole grid;
- the quasi-static strain at 10 rad/s^2 and 2 rad/s (above the paper move's 8.7 rad/s^2, 1.75 rad/s);
- what a model error does to them: the payload_20 plant's strain per unit acceleration at the
  paper's posture relative to the nominal maps' (the maps are the nominal model's; the correction's
  high-pass and cap are what is left to deal with that).
"""

import argparse
import json
import sys

import numpy as np

COMMAND = "python benchmarks/bench_drc_maps.py --json docs/data/strain_maps.json"


def measure(samples: int = 301) -> dict:
    from drc_fmu.control.design import load_maps
    from drc_fmu.control.strain_maps import four_bar_maps, quasi_static_strain
    from drc_fmu.mechanics.fourbar import FourBar, FourBarParams

    maps, model = load_maps(), FourBar()
    out = {"command": COMMAND, "points": maps.points, "spacing_rad": maps.spacing,
           "x_low": maps.x_low, "x_high": maps.x_high}
    for label, lo, hi in (("paper", 0.0, 0.7), ("grid", maps.x_low, maps.x_high)):
        # off the grid points (the worst place for linear interpolation is between them)
        xs = np.linspace(lo, hi, samples) + 0.37 * maps.spacing
        xs = xs[xs <= maps.x_high]
        static = np.zeros(2)
        motion = np.zeros(2)
        for x in xs:
            s0 = quasi_static_strain(model, x)
            s1 = quasi_static_strain(model, x, 10.0, 2.0)
            static = np.maximum(static, np.abs(np.array(maps.quasi_static(x, (0.0,), (0.0,))) - s0))
            motion = np.maximum(motion, np.abs(np.array(maps.quasi_static(x, (10.0,), (2.0,))) - s1))
        out[label] = {"static_max_ue": (static * 1e6).tolist(), "quasi_static_max_ue": (motion * 1e6).tolist()}
    q = 0.35
    heavy = four_bar_maps(FourBarParams(payload_mass=0.352), points=3, x_range=(q - 0.01, q + 0.01))
    nominal = np.array(maps.quasi_static(q, (1.0,), (0.0,))) - np.array(maps.quasi_static(q, (0.0,), (0.0,)))
    loaded = np.array(heavy.quasi_static(q, (1.0,), (0.0,))) - np.array(heavy.quasi_static(q, (0.0,), (0.0,)))
    out["payload_20_accel_gain_ratio"] = (loaded / nominal).tolist()
    out["accel_gain_ue_per_rad_s2"] = (nominal * 1e6).tolist()
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="also write the numbers to this file")
    args = parser.parse_args(argv)
    result = measure()
    text = json.dumps(result, indent=1)
    print(text)
    if args.json:
        with open(args.json, "w") as fh:
            fh.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

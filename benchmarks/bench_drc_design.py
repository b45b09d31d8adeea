"""The shipped correction preset and its design report (docs/drc.md section 7).

    python benchmarks/bench_drc_design.py [--record docs/data/correction_design.txt] [--figure PATH]

Runs `drc_fmu.control.correction_design.design(target_zeta=0.2, postures=5)` on the four-bar, writes the
result as the bundled preset ``drc_fmu/control/data/presets/corrected.json`` and the printed report to the
record (first line: this command). About 10 min on a loaded 2-core machine, 2 min on an idle one.
"""

import argparse
import sys
from pathlib import Path

COMMAND = "python benchmarks/bench_drc_design.py --record docs/data/correction_design.txt"


def main(argv=None) -> int:
    from drc_fmu.control import presets
    from drc_fmu.control.correction_design import design

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--record", help="write the report there (first line: the command)")
    parser.add_argument("--figure", help="also write the design figure")
    args = parser.parse_args(argv)
    result = design(target_zeta=0.2, postures=5, preset="corrected", directory=presets.BUNDLED_DIR,
                    figure=args.figure, reporter=lambda line: print(line, file=sys.stderr))
    lines = result.lines()
    print("\n".join(lines))
    if args.record:
        Path(args.record).write_text("\n".join([f"# command: {COMMAND}", *lines]) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

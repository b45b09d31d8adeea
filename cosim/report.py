"""Tables of a run set: summary.csv (SI units, full precision) and summary.md (readable)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

SUMMARY_COLUMNS = [  # (key, header, scale)
    ("rise_time", "rise 10-90% [s]", 1.0),
    ("settling_time", "settling [s]", 1.0),
    ("final_error", "final error [mrad]", 1e3),
    ("peak_tau", "peak tau [s]", 1.0),
    ("peak_crank", "peak dyn crank [ue]", 1e6),
    ("rms_crank", "RMS dyn crank [ue]", 1e6),
    ("residual_crank", "residual crank [ue]", 1e6),
    ("peak_follower", "peak dyn follower [ue]", 1e6),
    ("rms_follower", "RMS dyn follower [ue]", 1e6),
    ("residual_follower", "residual follower [ue]", 1e6),
    ("peak_torque", "peak torque [N m]", 1.0),
]


def _fmt(value: float) -> str:
    return "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.4g}"


def write_summary(rows: list[dict], out: Path) -> str:
    """summary.csv (SI units) and summary.md (scaled, readable); return the Markdown table."""
    keys = [k for k, _, _ in SUMMARY_COLUMNS if any(k in r for r in rows)]
    with open(out / "summary.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["run", "label", *keys])
        for r in rows:
            w.writerow([r["name"], r["label"], *[repr(float(r.get(k, float("nan")))) for k in keys]])
    heads = [h for k, h, _ in SUMMARY_COLUMNS if k in keys]
    lines = ["| run | " + " | ".join(heads) + " |", "|---" * (len(heads) + 1) + "|"]
    for r in rows:
        cells = [_fmt(r.get(k, float("nan")) * s) for k, _, s in SUMMARY_COLUMNS if k in keys]
        lines.append(f"| {r['label']} | " + " | ".join(cells) + " |")
    base = rows[0]
    notes = []
    for g in ("crank", "follower"):
        if f"peak_{g}" in base and base[f"peak_{g}"] > 0:
            red = ", ".join(f"{r['label']} {100 * (1 - r[f'peak_{g}'] / base[f'peak_{g}']):.0f} %" for r in rows[1:])
            notes.append(f"Peak dynamic {g} strain reduction vs {base['label']}: {red}.")
    table = "\n".join(lines) + "\n\n" + "\n".join(notes) + "\n"
    (out / "summary.md").write_text(
        "# Paper section 4 reproduction: metrics\n\n" + table
        + "\nDynamic strain = gauge strain - static gravity strain at the current crank angle; "
          "RMS from the motion start; residual = peak after the delayed reference reached 0.7 rad; "
          "settling: |q - 0.7| <= 1 mrad for good, from t = 0.5 s. ue = microstrain.\n", encoding="utf-8")
    return table

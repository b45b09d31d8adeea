"""Tables of a run set: summary.csv (SI units, full precision) and summary.md (readable).

Display rule (the README's tables use the same, through :func:`format_value`): each column is
shown in one unit with a fixed number of decimals, chosen by what the number can mean:

- times (rise, settling, peak tau, added time) in s with 3 decimals: 1 ms is the
  communication step, finer digits are interpolation;
- strains in microstrain, written :data:`STRAIN_UNIT` ("µε") in every table, figure and the
  README, with 1 decimal (0.1 µε is below the gauges' noise and the mesh error);
- final position error in µrad with 2 decimals (the ideal encoder leaves integration-level
  errors of a fraction of a µrad; the paper's 20000-line encoder resolves 79 µrad);
- torque in N m with 2 decimals; relative changes in whole percent.

A value that rounds to zero is printed without a sign ("0.00", never "-0.00"); NaN or a
missing value prints "n/a". Other owners add metrics by appending a :class:`Column` to
:data:`SUMMARY_COLUMNS`; a column appears in the tables when any row has its key.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

from drc_cosim.display import STRAIN_SCALE, STRAIN_UNIT  # noqa: F401 - one home: the library's display rule


@dataclass(frozen=True)
class Column:
    """One metric of the summary: row key (SI value), header text, display unit, scale and decimals.

    ``relative=True`` adds the change against the first row (the baseline), e.g. "98.0 (-35 %)".
    """

    key: str
    title: str
    unit: str
    scale: float = 1.0
    decimals: int = 3
    relative: bool = False

    @property
    def header(self) -> str:
        return f"{self.title} [{self.unit}]"


def _strain(key: str, title: str) -> Column:
    return Column(key, title, STRAIN_UNIT, STRAIN_SCALE, 1, relative=True)


SUMMARY_COLUMNS: list[Column] = [
    _strain("peak_crank", "peak dyn. crank"),
    _strain("peak_follower", "peak dyn. follower"),
    # residual vibration over ONE window for all runs (drc_fmu.paper.metrics.comparison_metrics); the per-run
    # residual from each run's own arrival (residual_crank, ...) flatters the slower run: summary.csv only
    _strain("residual_common_crank", "residual crank, common window"),
    _strain("residual_common_follower", "residual follower, common window"),
    Column("added_time", "added time", "s", 1.0, 3),
    _strain("rms_crank", "RMS dyn. crank"),
    _strain("rms_follower", "RMS dyn. follower"),
    Column("peak_tau", "peak tau", "s", 1.0, 3),
    Column("rise_time", "rise 10-90 %", "s", 1.0, 3),
    Column("settling_time", "settling", "s", 1.0, 3),
    Column("final_error", "final error", "µrad", 1e6, 2),
    Column("peak_torque", "peak torque", "N m", 1.0, 2),
]


def _missing(value) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _csv_value(value) -> str:
    """Full precision: ``repr`` of a float reads back to the same double; "nan" when missing."""
    if _missing(value):
        return "nan"
    return repr(float(value)) if isinstance(value, (int, float)) else str(value)


def format_value(value, column: Column) -> str:
    """`value` (SI) as the tables print it in `column`'s unit and precision; "n/a" when missing."""
    if _missing(value):
        return "n/a"
    text = f"{float(value) * column.scale:.{column.decimals}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


def format_change(value, baseline) -> str:
    """Relative change of `value` against `baseline` in whole percent, "(-35 %)"; "" if undefined."""
    if _missing(value) or _missing(baseline) or baseline == 0:
        return ""
    percent = round(100.0 * (float(value) / float(baseline) - 1.0))
    return f"({'+' if percent > 0 else ''}{percent} %)"


def column(key: str) -> Column:
    """The :class:`Column` of metric `key` (KeyError naming the known keys)."""
    for c in SUMMARY_COLUMNS:
        if c.key == key:
            return c
    raise KeyError(f"no summary column {key!r}; known: {', '.join(c.key for c in SUMMARY_COLUMNS)}")


def format_cell(key: str, value, baseline=None) -> str:
    """One table cell: the value of metric `key` formatted, plus its change against `baseline`."""
    c = column(key)
    text = format_value(value, c)
    change = format_change(value, baseline) if c.relative and baseline is not None else ""
    return f"{text} {change}" if change else text


def markdown_table(rows: list[dict], columns: list[Column] | None = None, baseline: int | None = 0) -> str:
    """A Markdown table: one line per row (its "label"), one column per metric present in any row.

    `baseline` is the index of the row the relative columns are compared with (None: no changes).
    """
    cols = [c for c in (SUMMARY_COLUMNS if columns is None else columns) if any(c.key in r for r in rows)]
    base = rows[baseline] if baseline is not None and rows else None
    lines = ["| run | " + " | ".join(c.header for c in cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for i, r in enumerate(rows):
        cells = []
        for c in cols:
            text = format_value(r.get(c.key), c)
            if c.relative and base is not None and i != baseline:
                change = format_change(r.get(c.key), base.get(c.key))
                text = f"{text} {change}" if change else text
            cells.append(text)
        lines.append(f"| {r['label']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def read_summary(path: Path | str) -> list[dict]:
    """Rows of a summary.csv back as dicts (metric values as floats, SI), e.g. for a README table::

        rows = read_summary("results/paper/summary.csv")
        print(markdown_table(rows, [column(k) for k in ("peak_crank", "peak_follower", "peak_tau")]))
    """
    with open(path, newline="", encoding="utf-8") as f:
        return [{k: (v if k in ("run", "label") else _number(v)) for k, v in r.items()} | {"name": r["run"]}
                for r in csv.DictReader(f)]


def _number(text: str):
    try:
        return float(text)
    except ValueError:
        return text


def write_summary(rows: list[dict], out: Path, *, title: str = "Metrics") -> str:
    """summary.csv (SI units, every digit) and summary.md (readable); return the Markdown table.

    `rows`: one dict per run with "name", "label" and metric values by key (SI units); the
    first row is the baseline the relative changes refer to. `title`: summary.md's heading.
    """
    out = Path(out)
    keys = [c.key for c in SUMMARY_COLUMNS if any(c.key in r for r in rows)]
    keys += sorted({k for r in rows for k in r} - set(keys) - {"name", "label"})  # unknown metrics: CSV only
    with open(out / "summary.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["run", "label", *keys])
        for r in rows:
            w.writerow([r["name"], r["label"], *[_csv_value(r.get(k)) for k in keys]])
    table = markdown_table(rows)
    base = rows[0]["label"] if rows else ""
    (out / "summary.md").write_text(
        f"# {title}\n\n" + table
        + f"\nChanges in parentheses: against the first row ({base}). Dynamic strain = gauge strain - static "
          "gravity strain at the current crank angle; peak = max |dynamic strain| over the record; RMS from "
          "the motion start; residual = peak dynamic strain over one window for all runs, from the latest "
          "arrival in the settling band among them; added time = arrival - planned end; settling: "
          "|q - q_end| stays within the band from the motion start. "
          f"{STRAIN_UNIT} = microstrain (1e-6). Full precision, SI units: summary.csv.\n", encoding="utf-8")
    return table

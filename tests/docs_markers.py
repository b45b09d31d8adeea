"""Numbers in the docs that cannot drift: markers that tie a quoted number to the file a run wrote.

Every number that README.md or docs/*.md quotes from a run carries one of three markers (HTML
comments: invisible when the Markdown is rendered). PATH is relative to the repository root and is
either a file a README command writes (``results/paper/summary.md``: checked after the README's
commands ran, by ``tests/test_readme_commands.py``) or a committed record under ``docs/data/``
written by the command that measured it (checked in the quick subset, ``tests/test_docs.py``).

1. **Table**: ``<!-- check: PATH -->`` (or ``PATH#N`` for the N-th table of a Markdown file,
   1-based; ``PATH#KEY`` for the list of rows at a dotted key of a JSON file) right before a
   Markdown table. The table must match the one in PATH (a ``.md`` file's table, a ``.csv`` file
   with a header line, or a JSON list of objects whose keys are the header): each row by its first cell, each column by
   its header text, numbers to the digits the doc prints. The doc may show fewer rows and columns.
2. **Value**: ``<!-- value: PATH KEY... [scale=F] -->`` right before a number, e.g.
   ``peak tau <!-- value: results/paper/summary.csv drc_b peak_tau -->0.148 s``. KEY is a
   dotted path into a ``.json`` file (``runs.drc_b.peak_tau``; a list index is an integer), or ROW
   COLUMN of a ``.csv`` file (row by its first column) or of a ``.md`` file's first table (quote a
   key with spaces: ``"DRC b" "peak tau [s]"``). ``scale=1e6`` multiplies the file's value (SI
   strain in a CSV, µε in the doc); ``number=2`` takes the second number of a table cell (``98.1 (-35 %)``
   -> -35). The number must match to the digits printed.
3. **Include**: ``<!-- include: PATH -->`` ... ``<!-- end include -->``: the lines between are
   the file's text (``PATH#N``: its N-th Markdown table), compared after stripping blank lines at
   the ends; a body that is one fenced block (```` ```text ````) stands for the lines inside the
   fence, so a command's printed output can be shown as it is.

"To the digits printed": a number shown with d decimals matches a value within half a unit of its
last digit (``0.345`` matches 0.34484; ``-35`` in ``(-35 %)`` matches -35.4).

A committed record under ``docs/data/`` says which command wrote it: a JSON record has a top-level
``"command"`` string, a Markdown or CSV record a first line ``<!-- command: ... -->`` or
``# command: ...``. After a new measurement, refresh every marked number from the records::

    python tests/docs_markers.py update README.md docs/*.md          # rewrites numbers, tables, includes
    python tests/docs_markers.py check README.md docs/*.md --root .  # what the tests check

``update`` rewrites each value with the decimals the doc already shows, each checked table's cells
with the source's cell text, and each include block with the file's text.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import re
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DATA = "docs/data"
"""Committed records: the files a measuring command wrote, which docs quote."""

NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
CHECK = re.compile(r"^<!--\s*check:\s*(\S+)\s*-->\s*$")
VALUE = re.compile(r"<!--\s*value:\s*(.+?)\s*-->(\s*)(" + NUMBER.pattern + ")")
VALUE_BARE = re.compile(r"<!--\s*value:")
INCLUDE = re.compile(r"^<!--\s*include:\s*(\S+)\s*-->\s*$")
END_INCLUDE = re.compile(r"^<!--\s*end include\s*-->\s*$")
SEPARATOR = re.compile(r"^\|[-:| ]+\|$")


# -- numbers to the digits printed ------------------------------------------------------------------

def half_unit(shown: str) -> float:
    """Half a unit of the last digit of `shown` ("0.345" -> 5e-4, "1.5e-3" -> 5e-5, "120" -> 0.5)."""
    mantissa, _, exponent = shown.lower().lstrip("+-").partition("e")
    decimals = len(mantissa.partition(".")[2]) if "." in mantissa else 0
    return 0.5 * 10.0 ** (int(exponent or 0) - decimals)


def matches(shown: str, actual: str) -> bool:
    """Same text around the numbers, and each number of `actual` within half a unit of `shown`'s."""
    shown_nums, actual_nums = NUMBER.findall(shown), NUMBER.findall(actual)
    if " ".join(NUMBER.split(shown)).split() != " ".join(NUMBER.split(actual)).split():
        return False
    if len(shown_nums) != len(actual_nums):
        return False
    return all(number_matches(s, float(a)) for s, a in zip(shown_nums, actual_nums))


def number_matches(shown: str, value: float) -> bool:
    """`value` within half a unit of the last digit of `shown`."""
    return abs(value - float(shown)) <= half_unit(shown) * (1 + 1e-9) + 1e-300


def format_like(shown: str, value: float) -> str:
    """`value` written with the digits of `shown` ("0.148", 0.15123 -> "0.151"; "1.5e-3" -> "1.6e-03" style)."""
    mantissa, e, exponent = shown.lower().lstrip("+-").partition("e")
    decimals = len(mantissa.partition(".")[2]) if "." in mantissa else 0
    if e:
        text = f"{value:.{decimals}e}"
        m, _, x = text.partition("e")
        text = f"{m}e{int(x)}"
    else:
        text = f"{value:.{decimals}f}"
    if shown.startswith("+") and value >= 0:
        text = "+" + text
    return text


# -- markers in a document --------------------------------------------------------------------------

@dataclass
class TableMarker:
    doc: str
    line: int                      # 1-based line of the marker
    path: str                      # the source, without '#N'
    index: int | str               # which table of a Markdown source (1-based), or the key of a JSON one
    rows: list[list[str]]          # header first
    row_lines: list[int] = field(default_factory=list)   # 0-based lines of the data rows (header first)


@dataclass
class ValueMarker:
    doc: str
    line: int
    path: str
    keys: list[str]
    scale: float
    shown: str
    number: int = 1                # which number of a table cell (1-based)


@dataclass
class IncludeMarker:
    doc: str
    line: int
    path: str
    text: str
    body: tuple[int, int]          # 0-based [start, end) lines between the markers


def cells(row: str) -> list[str]:
    return [c.strip() for c in row.strip().strip("|").split("|")]


def _split_source(spec: str) -> tuple[str, int | str]:
    path, _, index = spec.partition("#")
    return path, (int(index) if index.isdigit() else index) if index else 1


def parse_value_args(args: str) -> tuple[str, list[str], float, int]:
    """(PATH, KEYs, scale, number) of a value marker's text."""
    words = shlex.split(args)
    scale, number = 1.0, 1
    keys = []
    for w in words[1:]:
        if w.startswith("scale="):
            scale = float(w.partition("=")[2])
        elif w.startswith("number="):
            number = int(w.partition("=")[2])
        else:
            keys.append(w)
    if not words or not keys:
        raise ValueError(f"value marker {args!r}: needs PATH and at least one KEY")
    return words[0], keys, scale, number


def markers(text: str, doc: str = "") -> list:
    """The table, value and include markers of a Markdown text, in order.

    A value marker not followed by a number, an include without its end, or a table marker without
    a table is an error (ValueError naming the line): a marker that checks nothing must not pass.
    """
    lines = text.splitlines()
    found, i, in_fence = [], 0, None
    while i < len(lines):
        line = lines[i]
        fence = re.match(r"^(`{3,})", line)
        if fence and in_fence is None:
            in_fence = fence.group(1)
            i += 1
            continue
        if in_fence is not None:
            if line.startswith(in_fence):
                in_fence = None
            i += 1
            continue
        m = CHECK.match(line)
        if m:
            path, index = _split_source(m.group(1))
            start, i = i, i + 1
            while i < len(lines) and not lines[i].strip():
                i += 1
            rows, row_lines = [], []
            while i < len(lines) and lines[i].lstrip().startswith("|"):
                if not SEPARATOR.match(lines[i].strip()):
                    rows.append(cells(lines[i]))
                    row_lines.append(i)
                i += 1
            if len(rows) < 2:
                raise ValueError(f"{doc}:{start + 1}: '<!-- check: {m.group(1)} -->' is not followed by a table")
            found.append(TableMarker(doc, start + 1, path, index, rows, row_lines))
            continue
        m = INCLUDE.match(line)
        if m:
            start = i
            j = i + 1
            while j < len(lines) and not END_INCLUDE.match(lines[j]):
                j += 1
            if j == len(lines):
                raise ValueError(f"{doc}:{start + 1}: '<!-- include: {m.group(1)} -->' has no '<!-- end include -->'")
            body = (i + 1, j)
            inner = [k for k in range(i + 1, j) if lines[k].strip()]
            if len(inner) >= 2 and re.match(r"^`{3,}", lines[inner[0]]) and re.match(r"^`{3,}\s*$", lines[inner[-1]]):
                body = (inner[0] + 1, inner[-1])  # a fenced block: its content is what is compared
            found.append(IncludeMarker(doc, start + 1, m.group(1), "\n".join(lines[body[0]:body[1]]), body))
            i = j + 1
            continue
        values = list(VALUE.finditer(line))
        if len(values) != len(VALUE_BARE.findall(line)):
            raise ValueError(f"{doc}:{i + 1}: a '<!-- value: ... -->' marker must be followed by a number: {line.strip()}")
        for v in values:
            path, keys, scale, number = parse_value_args(v.group(1))
            found.append(ValueMarker(doc, i + 1, path, keys, scale, v.group(3), number))
        i += 1
    return found


# -- sources ------------------------------------------------------------------------------------------

def markdown_tables(text: str) -> list[list[list[str]]]:
    """Every Markdown table of `text` (rows of cells, header first, separator lines dropped)."""
    return [[cells(ln) for ln in group.splitlines() if not SEPARATOR.match(ln.strip())]
            for group in re.findall(r"(?:^\|.*\|\s*$\n?)+", text, re.M)]


def _record_lines(text: str) -> list[str]:
    """A CSV or Markdown record's lines without its first-line command note."""
    lines = text.splitlines()
    if lines and re.match(r"^(<!--\s*command:|#\s*command:)", lines[0]):
        lines = lines[1:]
    return lines


def source_table(root: Path, path: str, index: int | str = 1) -> list[list[str]]:
    """The table (header first) in `path`: the `index`-th Markdown table, a CSV file, or in a JSON file
    the list of rows (objects with the same keys, the header) at the dotted key `index`."""
    file = root / path
    if not file.is_file():
        raise FileNotFoundError(path)
    text = file.read_text(encoding="utf-8")
    if file.suffix == ".json":
        node = json.loads(text)
        for key in str(index).split("."):
            try:
                node = node[int(key)] if isinstance(node, list) else node[key]
            except (KeyError, IndexError, ValueError, TypeError):
                raise KeyError(f"{path}: no {index}") from None
        if not (isinstance(node, list) and node and all(isinstance(r, dict) for r in node)):
            raise ValueError(f"{path}: {index} is not a list of rows (objects)")
        header = list(node[0])
        return [header] + [[str(r.get(h, "")) for h in header] for r in node]
    if file.suffix == ".csv":
        return [row for row in csv.reader(io.StringIO("\n".join(_record_lines(text)))) if row]
    tables = markdown_tables(text)
    if not 1 <= index <= len(tables):
        raise ValueError(f"{path} has {len(tables)} Markdown table(s), not a table #{index}")
    return tables[index - 1]


def included_lines(root: Path, spec: str) -> list[str]:
    """The lines an include marker stands for: the whole file, or with ``#N`` its N-th Markdown table."""
    path, _, index = spec.partition("#")
    file = root / path
    if not file.is_file():
        raise FileNotFoundError(path)
    text = file.read_text(encoding="utf-8")
    if not index:
        return _record_lines(text)
    groups = re.findall(r"(?:^\|.*\|\s*$\n?)+", text, re.M)
    if not 1 <= int(index) <= len(groups):
        raise ValueError(f"{path} has {len(groups)} Markdown table(s), not a table #{index}")
    return groups[int(index) - 1].rstrip("\n").splitlines()


def source_value(root: Path, path: str, keys: list[str], number: int = 1) -> float:
    """The number at `keys` in `path` (JSON dotted path, or ROW COLUMN of a CSV / Markdown table).

    `number`: which number of a table cell (1-based; ``98.1 (-35 %)`` has two).
    """
    file = root / path
    if not file.is_file():
        raise FileNotFoundError(path)
    if file.suffix == ".json":
        node = json.loads(file.read_text(encoding="utf-8"))
        trail = []
        for key in (k for dotted in keys for k in dotted.split(".")):
            trail.append(key)
            try:
                node = node[int(key)] if isinstance(node, list) else node[key]
            except (KeyError, IndexError, ValueError, TypeError):
                raise KeyError(f"{path}: no {'.'.join(trail)}") from None
        if isinstance(node, bool) or not isinstance(node, (int, float)):
            raise ValueError(f"{path}: {'.'.join(keys)} is {node!r}, not a number")
        return float(node)
    if len(keys) != 2:
        raise ValueError(f"{path}: a table value needs ROW COLUMN, got {keys}")
    header, *rows = source_table(root, path)
    row, column = keys
    if column not in header:
        raise KeyError(f"{path}: no column {column!r} (has {', '.join(header)})")
    by_label = {r[0]: r for r in rows}
    if row not in by_label:
        raise KeyError(f"{path}: no row {row!r} (has {', '.join(by_label)})")
    cell = by_label[row][header.index(column)]
    numbers = NUMBER.findall(cell)
    if len(numbers) < number:
        raise ValueError(f"{path}: {row} / {column} is {cell!r}, which has no number #{number}")
    return float(numbers[number - 1])


# -- checking -----------------------------------------------------------------------------------------

def check(marker, root: Path) -> list[str]:
    """Problems of one marker against its source under `root` (empty: it matches)."""
    where = f"{marker.doc}:{marker.line}"
    try:
        if isinstance(marker, TableMarker):
            header, *rows = source_table(root, marker.path, marker.index)
            doc_header, *doc_rows = marker.rows
            missing = [h for h in doc_header[1:] if h not in header]
            if missing:
                return [f"{where}: columns {missing} are not in {marker.path} ({header})"]
            by_label = {r[0]: r for r in rows}
            problems = []
            for row in doc_rows:
                if row[0] not in by_label:
                    problems.append(f"{where}: row {row[0]!r} not in {marker.path} ({list(by_label)})")
                    continue
                theirs = by_label[row[0]]
                for h, cell in zip(doc_header[1:], row[1:]):
                    actual = theirs[header.index(h)]
                    if not matches(cell, actual):
                        problems.append(f"{where}, {row[0]} / {h}: doc {cell!r}, {marker.path} {actual!r}")
            return problems
        if isinstance(marker, ValueMarker):
            value = source_value(root, marker.path, marker.keys, marker.number) * marker.scale
            if not number_matches(marker.shown, value):
                return [f"{where}: doc {marker.shown}, {marker.path} {' '.join(marker.keys)} = {value!r}"
                        f" (shown as {format_like(marker.shown, value)})"]
            return []
        if isinstance(marker, IncludeMarker):
            theirs = "\n".join(included_lines(root, marker.path)).strip("\n")
            if marker.text.strip("\n") != theirs:
                return [f"{where}: the included text differs from {marker.path} "
                        f"(run 'python tests/docs_markers.py update {marker.doc}')"]
            return []
    except FileNotFoundError as e:
        return [f"{where}: {e.args[0]} does not exist (a README command writes it, or a record under {DATA} "
                "is committed)"]
    except (KeyError, ValueError) as e:
        return [f"{where}: {e.args[0]}"]
    raise TypeError(marker)


def check_text(text: str, doc: str, root: Path) -> list[str]:
    problems = []
    for marker in markers(text, doc):
        problems += check(marker, root)
    return problems


def committed(marker) -> bool:
    """Whether `marker` reads a committed record (checked without running anything)."""
    return marker.path.startswith(DATA + "/")


def record_command(path: Path) -> str | None:
    """The command a committed record names as the one that wrote it (None: it names none)."""
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".json":
        data = json.loads(text)
        return data.get("command") if isinstance(data, dict) and isinstance(data.get("command"), str) else None
    first = text.splitlines()[0] if text else ""
    m = re.match(r"^(?:<!--\s*command:\s*(.+?)\s*-->|#\s*command:\s*(.+))$", first)
    return (m.group(1) or m.group(2)).strip() if m else None


# -- updating -----------------------------------------------------------------------------------------

def update_text(text: str, doc: str, root: Path) -> tuple[str, list[str]]:
    """`text` with every marked number, table cell and include refreshed from its source; and what failed."""
    lines = text.splitlines()
    problems = []
    for marker in reversed(markers(text, doc)):  # from the end: an include changes the line count
        try:
            if isinstance(marker, IncludeMarker):
                body = included_lines(root, marker.path)
                while body and not body[-1].strip():
                    body.pop()
                while body and not body[0].strip():
                    body.pop(0)
                start, end = marker.body
                lines[start:end] = body
            elif isinstance(marker, TableMarker):
                header, *rows = source_table(root, marker.path, marker.index)
                by_label = {r[0]: r for r in rows}
                doc_header = marker.rows[0]
                for row, k in zip(marker.rows[1:], marker.row_lines[1:]):
                    if row[0] not in by_label or any(h not in header for h in doc_header[1:]):
                        problems.append(f"{marker.doc}:{k + 1}: row {row[0]!r} or a column is not in {marker.path}")
                        continue
                    theirs = by_label[row[0]]
                    new = [row[0]] + [theirs[header.index(h)] for h in doc_header[1:]]
                    lines[k] = "| " + " | ".join(new) + " |"
            else:
                value = source_value(root, marker.path, marker.keys, marker.number) * marker.scale
                k = marker.line - 1
                pattern = re.compile(r"(<!--\s*value:\s*" + re.escape(_marker_args(lines[k], marker)) +
                                     r"\s*-->\s*)" + re.escape(marker.shown))
                lines[k] = pattern.sub(lambda m: m.group(1) + format_like(marker.shown, value), lines[k], count=1)
        except (FileNotFoundError, KeyError, ValueError) as e:
            problems.append(f"{marker.doc}:{marker.line}: {e.args[0]}")
    return "\n".join(lines) + ("\n" if text.endswith("\n") else ""), problems


def _marker_args(line: str, marker: ValueMarker) -> str:
    for v in VALUE.finditer(line):
        if (parse_value_args(v.group(1)) == (marker.path, marker.keys, marker.scale, marker.number)
                and v.group(3) == marker.shown):
            return v.group(1)
    raise ValueError(f"value marker for {marker.path} not found on its line")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="Check or refresh the numbers the docs quote from runs "
                                "(markers: see this file's docstring).")
    p.add_argument("action", choices=("check", "update"))
    p.add_argument("docs", nargs="+", type=Path, help="Markdown files, e.g. README.md docs/*.md")
    p.add_argument("--root", type=Path, default=REPO,
                   help="folder the markers' paths are relative to (default: the repository), e.g. a folder "
                        "where the README's commands ran")
    args = p.parse_args(argv)
    failed = []
    for doc in args.docs:
        text = doc.read_text(encoding="utf-8")
        if args.action == "check":
            failed += check_text(text, str(doc), args.root)
        else:
            new, problems = update_text(text, str(doc), args.root)
            failed += problems
            if new != text:
                doc.write_text(new, encoding="utf-8")
                print(f"updated {doc}")
    for line in failed:
        print(line, file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

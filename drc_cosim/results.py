"""Streaming CSV results: one header line of column names, then one row per communication point.

The writer flushes every N rows and on close, so a run that stops early (an FMU error,
Ctrl-C) leaves every row written so far on disk. Floats are written with ``repr`` (the
shortest text that reads back to the same double), so a CSV round trip is exact.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np


class CsvWriter:
    """Write rows of floats to `path` as they come.

    Parameters
    ----------
    path : path
        Output file (its folder is created).
    columns : sequence of str
        Header names, the first is normally "time".
    flush_every : int
        Rows between flushes to the operating system.
    """

    def __init__(self, path: Path | str, columns: Sequence[str], flush_every: int = 200):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        self.flush_every = int(flush_every)
        self._file = open(self.path, "w", encoding="utf-8", newline="\n")
        self._file.write(",".join(self.columns) + "\n")
        self._file.flush()
        self._pending = 0
        self.rows = 0

    def write(self, row: Sequence[float]) -> None:
        """Append one row (same length as the header)."""
        self._file.write(",".join(map(repr, map(float, row))) + "\n")
        self.rows += 1
        self._pending += 1
        if self._pending >= self.flush_every:
            self._file.flush()
            self._pending = 0

    def write_rows(self, rows) -> None:
        """Append a block of rows (a 2-D array or sequence of rows) and flush it."""
        if len(rows):
            self._file.write("".join(",".join(map(repr, row)) + "\n" for row in np.asarray(rows, float).tolist()))
            self.rows += len(rows)
        self._file.flush()
        self._pending = 0

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class Results:
    """Columns of a results CSV as numpy arrays: ``res["plant.q"]``, ``res.time``."""

    def __init__(self, columns: Sequence[str], data: np.ndarray, path: Path | None = None):
        self.columns = list(columns)
        self.data = np.asarray(data, dtype=float).reshape(-1, len(self.columns))
        self.path = path
        self._index = {c: i for i, c in enumerate(self.columns)}

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[:, self._index[name]]
        except KeyError:
            raise KeyError(f"no column {name!r} in {self.path or 'results'}; columns: "
                           f"{', '.join(self.columns)}") from None

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def __len__(self) -> int:
        return self.data.shape[0]

    @property
    def time(self) -> np.ndarray:
        return self.data[:, 0]


def read_csv(path: Path | str) -> Results:
    """Read a results CSV; an incomplete last line (a run killed mid-write) is ignored."""
    path = Path(path)
    with open(path, encoding="utf-8") as f:
        header = f.readline().rstrip("\n").split(",")
        rows = []
        for line in f:
            if not line.endswith("\n"):
                break
            fields = line.split(",")
            if len(fields) != len(header):
                break
            rows.append([float(x) for x in fields])
    return Results(header, np.array(rows, dtype=float).reshape(-1, len(header)), path)


def write_status(path: Path | str, info: dict) -> None:
    """Write a run's status (completed, where it stopped, timing...) as JSON next to its CSV."""
    Path(path).write_text(json.dumps(info, indent=2, default=str) + "\n", encoding="utf-8")

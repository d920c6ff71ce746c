"""The columns of ``frames.csv`` that the summary and the plots read, kept in memory as numpy arrays.

Why: ``pvreplay run`` used to read its own ``frames.csv`` back with pandas after the replay,
and ``import pandas`` alone was most of a second of a short run. The replay loop hands each
row to a ``FrameTable`` instead, which keeps only the columns ``summary.json`` and
``plots/`` need, as compact typed arrays (8 bytes a value, not a Python object), so
the figures and statistics are those of the CSV without parsing it. Floats are kept
exactly (the CSV writes ``repr``, which reads back to the same double), text as text
(``""`` where the CSV has an empty cell), so every number computed from the table equals
the one computed from the file.
"""

from __future__ import annotations

import csv
from array import array
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

#: Text columns (everything else is a number; ``t_ns`` an integer).
TEXT_COLUMNS: tuple[str, ...] = ("status", "flags")
_INT_COLUMNS: tuple[str, ...] = ("t_ns",)

_LINES = tuple(f"{p}_{k}" for p in ("l", "r", "lf", "rf") for k in ("vx", "vy", "x0", "y0"))
#: What ``summary.json`` (statistics, run-time table, filter quality, divergence) and the run
#: plots read from ``frames.csv``.
TABLE_COLUMNS: tuple[str, ...] = (
    "t_ns",
    "status",
    "flags",
    "err_r",
    "err_theta",
    "err_vx",
    *_LINES,
    "eta_z",
    "x",
    "y",
    "z",
    "nu_c_vx",
    "nu_c_vy",
    "nu_c_vz",
    "nu_c_wz",
    "nu_ref_u",
    "nu_ref_v",
    "nu_ref_w",
    "nu_ref_r",
    "cmd_vx",
    "cmd_vy",
    "cmd_vz",
    "cmd_wz",
    *(f"t_{s}_ms" for s in ("decode", "extract", "kalman", "servo", "nmpc", "total")),
)


class FrameTable(Mapping[str, np.ndarray]):
    """``TABLE_COLUMNS`` of the rows added so far, present in ``columns``; read as a mapping of arrays.

    Args:
        columns: the run's ``frames.csv`` header (a log without commands has no ``cmd_*``).
    """

    def __init__(self, columns: Any) -> None:
        present = set(columns)
        self._names = tuple(c for c in TABLE_COLUMNS if c in present)
        self._text: dict[str, list[str]] = {c: [] for c in self._names if c in TEXT_COLUMNS}
        self._numbers: dict[str, array[Any]] = {
            c: array("q" if c in _INT_COLUMNS else "d") for c in self._names if c not in TEXT_COLUMNS
        }
        self._n = 0

    def add(self, values: Mapping[str, Any]) -> None:
        """Append one row (``values`` maps column names to the row's values, as ``frames.csv`` has them)."""
        for name, texts in self._text.items():
            v = values[name]
            texts.append(v if isinstance(v, str) else "" if v is None else str(v))
        for name, numbers in self._numbers.items():
            numbers.append(values[name])
        self._n += 1

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self._text:  # object arrays: a long flags text costs no width on every row
            texts = np.empty(self._n, dtype=object)
            texts[:] = self._text[name]
            return texts
        numbers = self._numbers[name]  # KeyError for a column the table does not keep
        return np.frombuffer(numbers, dtype=np.int64 if numbers.typecode == "q" else np.float64).copy()

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)

    @property
    def rows(self) -> int:
        """How many rows were added."""
        return self._n

    def arrays(self) -> dict[str, np.ndarray]:
        """A plain ``{column: array}`` copy (what goes to the plot helper process)."""
        return {name: self[name] for name in self._names}


def read_frame_table(path: Path) -> dict[str, np.ndarray]:
    """``TABLE_COLUMNS`` of a written ``frames.csv`` (for ``frames.csv`` files of earlier runs).

    Numbers are parsed as the CSV writes them (empty: NaN); without pandas.
    """
    with Path(path).open(newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader, [])
        table = FrameTable(header)
        index = {name: header.index(name) for name in table}
        for cells in reader:
            row: dict[str, Any] = {}
            for name, i in index.items():
                cell = cells[i] if i < len(cells) else ""
                if name in TEXT_COLUMNS:
                    row[name] = cell
                elif name in _INT_COLUMNS:
                    row[name] = int(cell)
                else:
                    row[name] = float(cell) if cell else float("nan")
            table.add(row)
    return table.arrays()

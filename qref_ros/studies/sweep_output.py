"""
What ``qref sweep`` writes: OUT/results.csv row by row as cases finish, and OUT/sweep.png.

results.csv has the columns of studies.sweep.COLUMNS; floats are written by ``repr``, so a value
reads back exactly and a case is identified by its parameter cells. Rows are appended and
flushed as each batch finishes (an interrupted sweep keeps every finished case); at the end
the file is rewritten in grid order (atomically), so its content does not depend on the
engine. A trailing line cut by a kill is dropped when the sweep is resumed.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
import io
import math
import os
from pathlib import Path
from typing import Dict, List, Optional, Sequence, TextIO, Tuple

import numpy as np
from qref_ros.checks import refuse
from qref_ros.core.drift import WRAP_WARNING_RAD
from qref_ros.studies.sweep import Case, CaseResult, COLUMNS, PARAMETER_COLUMNS

RESULTS_NAME = 'results.csv'
PLOT_NAME = 'sweep.png'
OUTPUT_NAMES = (RESULTS_NAME, PLOT_NAME)
"""The files ``qref sweep`` creates in OUT (and the only ones --overwrite replaces)."""

TICKS = 8
"""Most labelled ticks per axis of the heat map."""

Key = Tuple[str, ...]
"""A case's parameter cells, as in results.csv."""
Cells = Tuple[str, ...]


def _read_rows(path: Path) -> Tuple[List[Cells], int]:
    """Rows of an existing results.csv and the length of its whole lines, in bytes."""
    data = path.read_bytes()
    whole = data.rfind(b'\n') + 1
    try:
        text = data[:whole].decode('utf-8')
    except UnicodeDecodeError:
        raise refuse('out', str(path.parent), f'{RESULTS_NAME} is not UTF-8 text; it is not '
                     'the results of a qref sweep') from None
    rows = [tuple(row) for row in csv.reader(io.StringIO(text, newline=''))]
    if not rows or rows[0] != COLUMNS:
        raise refuse('out', str(path.parent), f'{RESULTS_NAME} does not have the columns of a '
                     'qref sweep; choose another --out')
    for number, row in enumerate(rows[1:], start=2):
        if len(row) != len(COLUMNS):
            raise refuse('out', str(path.parent), f'{RESULTS_NAME} line {number} has '
                         f'{len(row)} fields, not {len(COLUMNS)}; it is damaged')
    return rows[1:], whole


@dataclass(frozen=True)
class Earlier:
    """The rows of an earlier run of a sweep, read before anything is written."""

    rows: Dict[Key, Cells]
    whole_bytes: int
    """Length of the file's whole lines; a cut last line beyond it is dropped."""


def read_earlier(out: Path) -> Earlier:
    """Return the rows of OUT/results.csv (none if it does not exist); ValueError if foreign."""
    path = out / RESULTS_NAME
    if not path.exists():
        return Earlier({}, 0)
    rows, whole = _read_rows(path)
    return Earlier({row[:len(PARAMETER_COLUMNS)]: row for row in rows}, whole)


class ResultsFile:
    """OUT/results.csv of one sweep: what is done, rows appended and flushed as they come."""

    def __init__(self, out: Path, earlier: Earlier) -> None:
        """Open OUT/results.csv to continue ``earlier`` (its rows kept) or to start anew."""
        self.path = out / RESULTS_NAME
        self.rows: Dict[Key, Cells] = dict(earlier.rows)
        whole = earlier.whole_bytes
        self.stream: TextIO = open(self.path, 'r+' if whole else 'w', newline='',
                                   encoding='utf-8')
        if whole:
            self.stream.truncate(whole)  # a line cut by a kill: its case runs again
            self.stream.seek(whole)
        else:
            self.stream.write(','.join(COLUMNS) + '\n')
        self.writer = csv.writer(self.stream, lineterminator='\n')
        self.stream.flush()

    def done(self, case: Case) -> bool:
        """Return whether ``case`` has a row already."""
        return case.cells() in self.rows

    def append(self, rows: Sequence[Tuple[Case, CaseResult]]) -> None:
        """Write the rows of finished cases and flush them to the file."""
        for case, result in rows:
            cells = case.cells() + result.cells()
            self.rows[case.cells()] = cells
            self.writer.writerow(cells)
        self.stream.flush()

    def close(self) -> None:
        """Close the file (every row written so far is in it)."""
        self.stream.close()

    def rewrite(self, order: Sequence[Case]) -> None:
        """Rewrite the file with the rows of ``order`` first, in that order, then the rest."""
        keys = [case.cells() for case in order]
        rest = set(self.rows) - set(keys)
        temporary = self.path.with_name(RESULTS_NAME + '.tmp')
        with open(temporary, 'w', newline='', encoding='utf-8') as stream:
            writer = csv.writer(stream, lineterminator='\n')
            writer.writerow(COLUMNS)
            writer.writerows(self.rows[key] for key in keys if key in self.rows)
            writer.writerows(cells for key, cells in self.rows.items() if key in rest)
        os.replace(temporary, self.path)


def row_values(cells: Cells) -> Dict[str, object]:
    """Return a row as numbers (empty cells None), names and a bool, by column."""
    values: Dict[str, object] = {}
    for column, cell in zip(COLUMNS, cells):
        if column in ('model', 'algorithm', 'frame'):
            values[column] = cell
        elif column == 'normalize':
            values[column] = cell == 'true'
        else:
            values[column] = float(cell) if cell else None
    return values


Axis = Tuple[str, Sequence[object]]
"""A varying axis of the grid: its name and its values."""


def _axis_value(case: Case, name: str) -> object:
    if name == 'algorithm':
        return case.algorithm
    if name == 'dt':
        return case.dt
    return dict(case.params)[name]


def _label(value: object) -> str:
    return f'{value:.4g}' if isinstance(value, float) else str(value)


def plot_heat_map(path: Path, axes: Sequence[Axis], cases: Sequence[Case],
                  rows: Dict[Key, Cells], title: str) -> Optional[Path]:
    """Plot log10 drift rate (deg/h) over two varying axes into ``path``; None if no rows."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    (x_name, x_values), (y_name, y_values) = axes
    grid = np.full((len(y_values), len(x_values)), np.nan)
    wrapped = np.zeros_like(grid, dtype=bool)
    for case in cases:
        cells = rows.get(case.cells())
        if cells is None:
            continue
        values = row_values(cells)
        i = list(y_values).index(_axis_value(case, y_name))
        j = list(x_values).index(_axis_value(case, x_name))
        drift = float(values['drift_rate_deg_h'])  # type: ignore[arg-type]
        wrapped[i, j] = float(values['max_error_rad']) > WRAP_WARNING_RAD  # type: ignore
        grid[i, j] = math.log10(drift) if drift > 0 else np.nan
    if np.all(np.isnan(grid)):
        return None
    fig, ax = plt.subplots(figsize=(8, 6))
    image = ax.imshow(np.ma.masked_where(wrapped | np.isnan(grid), grid), origin='lower',
                      aspect='auto', cmap='viridis', interpolation='nearest')
    if wrapped.any():
        ax.imshow(np.ma.masked_where(~wrapped, np.ones_like(grid)), origin='lower',
                  aspect='auto', cmap='Greys', vmin=0, vmax=2, interpolation='nearest')
    fig.colorbar(image, ax=ax, label='log10 drift rate, deg/h')
    for setter, values in ((ax.set_xticks, x_values), (ax.set_yticks, y_values)):
        step = max(1, math.ceil(len(values) / TICKS))
        ticks = list(range(0, len(values), step))
        setter(ticks, [_label(values[k]) for k in ticks])
    ax.set_xlabel(x_name)
    ax.set_ylabel(y_name)
    note = (f'\ngrey: {int(wrapped.sum())} cases with max error > 0.9π (φ wraps; fit '
            'meaningless)' if wrapped.any() else '')
    ax.set_title(title + note, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

"""
What ``qref sweep`` writes: OUT/results.csv row by row as cases finish, and OUT/sweep.png.

results.csv has the columns of studies.sweep.COLUMNS; floats are written by ``repr``, so a value
reads back exactly and a case is identified by its parameter cells. Rows are appended and
flushed as each batch finishes (an interrupted sweep keeps every finished case); at the end
the file is rewritten in grid order (atomically), so its content does not depend on the
engine. A trailing line cut by a kill is dropped when the sweep is resumed. sweep.png is a heat
map of the drift rate when two axes vary, its line (or a dot per category) when one does.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
import io
import math
import os
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, TextIO, Tuple

import numpy as np
from qref_ros.checks import refuse
from qref_ros.core.drift import WRAP_WARNING_RAD
from qref_ros.core.models import PARAMETERS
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

DPI = 110
"""Resolution of sweep.png."""
WRAP_NOTE = f'max error > {WRAP_WARNING_RAD / math.pi:.1f}π (φ wraps; fit meaningless)'
"""What a greyed or marked case of the plot means (core.drift.WRAP_WARNING_RAD)."""


def _axis_value(case: Case, name: str) -> object:
    if name == 'algorithm':
        return case.algorithm
    if name == 'dt':
        return case.dt
    return dict(case.params)[name]


def _label(value: object) -> str:
    return f'{value:.4g}' if isinstance(value, float) else str(value)


def axis_title(name: str) -> str:
    """Return the label of a sweep axis with its unit: ``k3, rad/s``, ``Δt, s``."""
    if name == 'dt':
        return 'Δt, s'
    parameter = PARAMETERS.get(name)
    return f'{name}, {parameter.unit}' if parameter is not None and parameter.unit else name


def _categorical(values: Sequence[object]) -> bool:
    return not all(isinstance(value, (int, float)) for value in values)


def _figure(size: Tuple[float, float]) -> Any:
    """Return a figure with constrained layout on the Agg canvas (no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=size, dpi=DPI, layout='constrained')
    FigureCanvasAgg(figure)
    return figure


def _turn_crowded_x_labels(figure: Any, ax: Any) -> None:
    """Turn the x tick labels of ``ax`` by 30°, then 90°, while neighbours overlap."""
    for angle in (30, 90):
        figure.draw_without_rendering()
        boxes = sorted((label.get_window_extent() for label in ax.get_xticklabels()
                        if label.get_text()), key=lambda box: box.x0)
        if all(a.x1 + 2.0 < b.x0 for a, b in zip(boxes, boxes[1:])):
            return
        ax.tick_params(axis='x', labelrotation=angle)
        for label in ax.get_xticklabels():
            label.set_horizontalalignment('right' if angle < 90 else 'center')
            label.set_rotation_mode('anchor' if angle < 90 else 'default')


def _logarithmic(values: np.ndarray) -> bool:
    """Tell whether positive ``values`` over a decade or more are spaced more evenly in log."""
    values = np.sort(values)
    if len(values) < 3 or values[0] <= 0.0 or values[-1] < 10.0 * values[0]:
        return False

    def unevenness(steps: np.ndarray) -> float:
        return float(np.std(steps) / np.mean(steps))
    return unevenness(np.diff(np.log(values))) < unevenness(np.diff(values))


def _save(figure: Any, path: Path) -> Path:
    figure.savefig(path, dpi=DPI)
    return path


def _drift_by_value(name: str, values: Sequence[object], cases: Sequence[Case],
                    rows: Dict[Key, Cells]) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the index along the axis, drift rate (deg/h) and wrap flag of cases with rows."""
    index, drift, wrapped = [], [], []
    for case in cases:
        cells = rows.get(case.cells())
        if cells is None:
            continue
        values_of = row_values(cells)
        index.append(list(values).index(_axis_value(case, name)))
        drift.append(float(values_of['drift_rate_deg_h']))  # type: ignore[arg-type]
        wrapped.append(float(values_of['max_error_rad']) > WRAP_WARNING_RAD)  # type: ignore
    return (np.array(index, dtype=int), np.array(drift, dtype=float),
            np.array(wrapped, dtype=bool))


def heat_map_figure(axes: Sequence[Axis], cases: Sequence[Case], rows: Dict[Key, Cells],
                    title: str) -> Optional[Any]:
    """
    Return the heat map of log10 drift rate (deg/h) over two varying axes; None if no rows.

    The first axis is x, the second y, except that a categorical axis (algorithm) goes on y,
    where its names read level. Cases whose max error exceeds WRAP_WARNING_RAD are grey.
    """
    if _categorical(axes[0][1]) and not _categorical(axes[1][1]):
        axes = (axes[1], axes[0])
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
    fig = _figure((8, 6))
    ax = fig.add_subplot()
    image = ax.imshow(np.ma.masked_where(wrapped | np.isnan(grid), grid), origin='lower',
                      aspect='auto', cmap='viridis', interpolation='nearest')
    if wrapped.any():
        ax.imshow(np.ma.masked_where(~wrapped, np.ones_like(grid)), origin='lower',
                  aspect='auto', cmap='Greys', vmin=0, vmax=2, interpolation='nearest')
    fig.colorbar(image, ax=ax, label='log10 drift rate, deg/h')
    for setter, values in ((ax.set_xticks, x_values), (ax.set_yticks, y_values)):
        # Every category is named; a numeric axis gets at most TICKS labels.
        step = 1 if _categorical(values) else max(1, math.ceil(len(values) / TICKS))
        ticks = list(range(0, len(values), step))
        setter(ticks, [_label(values[k]) for k in ticks])
    if _categorical(y_values):
        ax.invert_yaxis()  # the categories top down, in the order given
    ax.set_xlabel(axis_title(x_name))
    ax.set_ylabel(axis_title(y_name))
    note = (f'\ngrey: {int(wrapped.sum())} cases with {WRAP_NOTE}' if wrapped.any() else '')
    blank = int(np.count_nonzero(np.isnan(grid) & ~wrapped))
    note += f'\nblank: {blank} cases without a row or of drift rate 0' if blank else ''
    ax.set_title(title + note, fontsize=10, wrap=True)
    _turn_crowded_x_labels(fig, ax)
    return fig


def plot_heat_map(path: Path, axes: Sequence[Axis], cases: Sequence[Case],
                  rows: Dict[Key, Cells], title: str) -> Optional[Path]:
    """Plot log10 drift rate (deg/h) over two varying axes into ``path``; None if no rows."""
    fig = heat_map_figure(axes, cases, rows, title)
    return None if fig is None else _save(fig, path)


def line_figure(axis: Axis, cases: Sequence[Case], rows: Dict[Key, Cells],
                title: str) -> Optional[Any]:
    """
    Return the drift rate (deg/h, log axis) against the one varying axis; None if no rows.

    A numeric axis is the x axis (logarithmic when its values are positive and span a
    decade); a categorical one (algorithm) is a dot per category, named on the y axis. Cases
    whose max error exceeds WRAP_WARNING_RAD are grey crosses; a drift of 0 is not drawn.
    """
    name, values = axis
    index, drift, wrapped = _drift_by_value(name, values, cases, rows)
    drawn = drift > 0.0
    if not drawn.any():
        return None
    fig = _figure((8, 5))
    ax = fig.add_subplot()
    good, bad = drawn & ~wrapped, drawn & wrapped
    categorical = _categorical(values)
    if categorical:
        position = index.astype(float)
        ax.set_yticks(range(len(values)), [_label(value) for value in values])
        ax.set_ylim(len(values) - 0.5, -0.5)
        ax.set_xscale('log')
        ax.grid(True, axis='x', which='major', alpha=0.3)
        ax.grid(True, axis='y', alpha=0.3)
        ax.set_xlabel('drift rate, deg/h')
        ax.set_ylabel(axis_title(name))
        ax.plot(drift[good], position[good], 'o', color='C0', label='drift rate')
        ax.plot(drift[bad], position[bad], 'x', color='0.45', markersize=8,
                markeredgewidth=1.5, label=WRAP_NOTE)
    else:
        x = np.array([float(values[k]) for k in index])  # type: ignore[arg-type]
        order = np.argsort(x[drawn])
        ax.plot(x[drawn][order], drift[drawn][order], '-', color='0.75', linewidth=1.0,
                zorder=1)
        ax.plot(x[good], drift[good], 'o', color='C0', markersize=4, label='drift rate')
        ax.plot(x[bad], drift[bad], 'x', color='0.45', markersize=8, markeredgewidth=1.5,
                label=WRAP_NOTE)
        if _logarithmic(np.array(values, dtype=float)):
            ax.set_xscale('log')
        ax.set_yscale('log')
        ax.grid(True, which='major', alpha=0.3)
        ax.set_xlabel(axis_title(name))
        ax.set_ylabel('drift rate, deg/h')
    missing = len(values) - int(drawn.sum())
    note = (f'\n{missing} of {len(values)} cases not drawn (no row, or drift rate 0 on the '
            'log axis)' if missing else '')
    ax.set_title(title + note, fontsize=10, wrap=True)
    if bad.any():
        fig.legend(loc='outside lower center', ncols=2, fontsize=9)
    return fig


def plot_line(path: Path, axis: Axis, cases: Sequence[Case], rows: Dict[Key, Cells],
              title: str) -> Optional[Path]:
    """Plot drift rate against the one varying axis into ``path`` (line_figure); None if none."""
    fig = line_figure(axis, cases, rows, title)
    return None if fig is None else _save(fig, path)


def plot_sweep(path: Path, axes: Sequence[Axis], cases: Sequence[Case],
               rows: Dict[Key, Cells], title: str) -> Optional[Path]:
    """Write PLOT_NAME's plot: the heat map of two varying axes, the line of one; else None."""
    if len(axes) == 2:
        return plot_heat_map(path, axes, cases, rows, title)
    if len(axes) == 1:
        return plot_line(path, axes[0], cases, rows, title)
    return None

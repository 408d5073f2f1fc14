"""
Every PNG the package writes is readable: no text on other text, all of it inside the figure.

Each test writes a plot through the function the package writes it with, at the size and
resolution it is written, with the worst labels it can get (all eight algorithms, the longest
parameter names, many categories, long titles), and then looks at what was drawn: the
bounding box of every non-empty Text drawn (tick labels, axis labels, titles, annotations,
legend texts, tables) from ``get_window_extent()`` after ``fig.canvas.draw()``. No two may
overlap, each must lie within the figure, and no annotation or legend may cover a data point.
"""
from __future__ import annotations

from itertools import combinations
import math
from pathlib import Path
from typing import Dict, List, Sequence, Tuple

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import matplotlib.image
from matplotlib.text import Annotation
import numpy as np
import pytest
from qref_ros.cli import main as cli
from qref_ros.cli.sweep import _plot_title, resolve_cases
from qref_ros.core.algorithms import algorithm_names
from qref_ros.core.drift import WRAP_WARNING_RAD
from qref_ros.core.experiment import run_experiment
from qref_ros.imu import allan
from qref_ros.imu.sensor_errors import SensorTermConfig
from qref_ros.studies import figures, paper, sweep_output
from qref_ros.studies.sweep import CaseResult

Saved = List[Tuple[Figure, float, Path]]


@pytest.fixture
def written(monkeypatch) -> Saved:
    """Every figure the package saves during a test, with the dpi and path it was saved at."""
    return _record_saves(monkeypatch)


def _record_saves(monkeypatch) -> Saved:
    saved: Saved = []
    original = Figure.savefig

    def savefig(self, fname, *args, **kwargs):
        original(self, fname, *args, **kwargs)
        saved.append((self, float(kwargs.get('dpi') or self.dpi), Path(fname)))

    monkeypatch.setattr(Figure, 'savefig', savefig)
    return saved


def drawn_texts(fig: Figure) -> List:
    """Draw ``fig`` and return the Text artists that drew a non-empty string."""
    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)  # pyplot.close left it without one
    renderer = fig.canvas.get_renderer()
    drawn: Dict[int, object] = {}
    draw_text = renderer.draw_text

    def record(gc, x, y, s, prop, angle, ismath=False, mtext=None):
        if mtext is not None and s.strip() and mtext.get_text().strip():
            drawn[id(mtext)] = mtext
        return draw_text(gc, x, y, s, prop, angle, ismath=ismath, mtext=mtext)

    renderer.draw_text = record
    try:
        fig.canvas.draw()
    finally:
        del renderer.draw_text
    return list(drawn.values())


def _data_points(fig: Figure) -> List[Tuple[np.ndarray, float]]:
    """Display points of every drawn marker and solid or dashed curve, with a pad (px)."""
    points = []
    for ax in fig.axes:
        frame = ax.get_window_extent()
        for line in ax.get_lines():
            if not line.get_visible() or line.get_linestyle() == ':':
                continue  # a dotted slope guide is not data: its label sits beside it
            xy = line.get_transform().transform(np.column_stack(line.get_data()).astype(float))
            xy = xy[np.all(np.isfinite(xy), axis=1)]
            if line.get_linestyle() in ('None', ''):
                pad = line.get_markersize() * fig.dpi / 72.0 / 2.0
            else:
                pad = 0.0
                if len(xy) > 1:
                    steps = np.linspace(0.0, 1.0, 8, endpoint=False)
                    xy = np.concatenate([a + (b - a) * steps[:, None]
                                         for a, b in zip(xy[:-1], xy[1:])] + [xy[-1:]])
            seen = ((xy[:, 0] >= frame.x0) & (xy[:, 0] <= frame.x1)
                    & (xy[:, 1] >= frame.y0) & (xy[:, 1] <= frame.y1))
            points.append((xy[seen], pad))
    return points


def unreadable(fig: Figure, dpi: float) -> Tuple[List[str], List[str]]:
    """
    Draw ``fig`` at ``dpi``; return what makes it hard to read, and the strings it shows.

    Hard to read: two texts that overlap, a text not wholly inside the figure, an annotation
    or a legend over a data point (a marker or a point of a solid or dashed curve).
    """
    fig.set_dpi(dpi)
    texts = drawn_texts(fig)
    renderer = fig.canvas.get_renderer()
    boxes = [(text, text.get_window_extent(renderer)) for text in texts]
    width, height = fig.bbox.width, fig.bbox.height
    problems = []
    for text, box in boxes:
        if box.x0 < -0.5 or box.y0 < -0.5 or box.x1 > width + 0.5 or box.y1 > height + 0.5:
            problems.append(f'{text.get_text()!r} runs off the figure: {box.bounds}')
    for (a, box_a), (b, box_b) in combinations(boxes, 2):
        overlap_x = min(box_a.x1, box_b.x1) - max(box_a.x0, box_b.x0)
        overlap_y = min(box_a.y1, box_b.y1) - max(box_a.y0, box_b.y0)
        if overlap_x > 0.0 and overlap_y > 0.0:
            problems.append(f'{a.get_text()!r} overlaps {b.get_text()!r}')
    covers = [(repr(text.get_text()), box) for text, box in boxes
              if isinstance(text, Annotation)]
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    covers += [('the legend', legend.get_window_extent(renderer))
               for legend in legends + list(fig.legends)]
    for xy, pad in _data_points(fig):
        for name, box in covers:
            inside = ((xy[:, 0] > box.x0 - pad) & (xy[:, 0] < box.x1 + pad)
                      & (xy[:, 1] > box.y0 - pad) & (xy[:, 1] < box.y1 + pad))
            if inside.any():
                problems.append(f'{name} covers {int(inside.sum())} data points')
    return list(dict.fromkeys(problems)), [text.get_text() for text in texts]


def check_written(saved: Saved, count: int = 1) -> List[str]:
    """Assert the last ``count`` saved figures are readable and of their written size."""
    assert len(saved) >= count
    shown = []
    for fig, dpi, path in saved[-count:]:
        problems, strings = unreadable(fig, dpi)
        assert not problems, f'{path.name}:\n' + '\n'.join(problems)
        rows, columns = matplotlib.image.imread(path).shape[:2]
        assert (columns, rows) == tuple(round(v * dpi) for v in fig.get_size_inches())
        shown += strings
    return shown


LONG_CASE = paper.PaperCase(2, 'precession', {
    'k1': -0.0151234567, 'k2': 0.0251234567, 'k3': -0.0251234567, 'xi': 0.612345678,
    'eta': math.sqrt(1.0 - 0.612345678 ** 2)})
"""A paper-like case whose label has every digit ``PaperCase.label`` prints."""


@pytest.mark.parametrize('case, duration', [
    *((case, 2000.0) for case in paper.paper_cases()), (LONG_CASE, 200000.0)],
    ids=lambda value: value.label() if isinstance(value, paper.PaperCase) else f'{value:g}')
def test_rate_figure_is_readable(case, duration, tmp_path, written):
    figures.save(figures.rate_figure(case, 0.1, duration), tmp_path / 'rates.png')
    shown = check_written(written)
    assert {'t, s', 'body rate, rad/s', 'ω1', 'ω2', 'ω3'} <= set(shown)


@pytest.mark.parametrize('case', [*paper.paper_cases(), LONG_CASE], ids=lambda c: c.label())
def test_drift_figure_is_readable(case, tmp_path, written):
    result = run_experiment(case.model(), paper.PAPER_ALGORITHM, 1.0, 400.0, series_points=200)
    figures.save(figures.drift_figure(case, result, 1.0), tmp_path / 'drift.png')
    shown = check_written(written)
    assert {'t, s', 'error vector φ, rad', '|φ|'} <= set(shown)


@pytest.mark.parametrize('name', [
    'paper_fig3', 'a_bag_directory_with_a_very_long_name_' * 4,
    'a run name that goes on and on ' * 6], ids=['short', 'long word', 'many words'])
def test_run_drift_plot_is_readable(name, tmp_path, written):
    """The drift plot ``qref run`` and ``qref hil`` write beside a bag, for any bag name."""
    t = np.linspace(0.0, 20000.0, 2001)
    error = np.column_stack([3e-8 * np.sin(t / 300.0), 1e-12 * t, 2e-9 * np.cos(t / 70.0)])
    figures.plot_error_series(t, error, f'drift error, {name}', tmp_path / 'bag_drift.png')
    check_written(written)


def _sweep(argv: Sequence[str]) -> Tuple[list, list, str]:
    """Cases, varying axes and plot title of ``qref sweep ARGV``, as the command has them."""
    args = cli.build_parser().parse_args(['sweep', *argv, '--out', 'unused'])
    cases, varying = resolve_cases(args)
    return cases, varying, _plot_title(cases, varying)


def _rows(cases: Sequence, wrapped_every: int = 0, zero_every: int = 0) -> Dict:
    """Rows of made-up results over nine decades of drift; some wrapped, some of drift 0."""
    rows = {}
    for k, case in enumerate(cases):
        drift = 10.0 ** (-9.0 + 9.0 * ((0.37 * k) % 1.0))
        if zero_every and k % zero_every == zero_every - 1:
            drift = 0.0
        error = 3.0 if wrapped_every and k % wrapped_every == 0 else 1e-6
        result = CaseResult(drift, (drift * 4.8e-9, 0.0, 0.0), 1e-9, error, 1.0, 0.04)
        rows[case.cells()] = case.cells() + result.cells()
    return rows


HEAT_MAPS = {
    'algorithm x dt': ['--config', 'config/paper_fig3.yaml', '--algorithm', 'all', '--dt',
                       '0.05,0.1,0.2', '--duration', '2000'],
    'coning_rate x algorithm': ['--model', 'coning', '--coning-rate', '1:40:40',
                                '--half-angle', '0.0123456', '--algorithm', 'all'],
    'half_angle x coning_rate': ['--model', 'coning', '--half-angle', '0.001:0.5:30',
                                 '--coning-rate', '0.123456:40.123456:40',
                                 '--algorithm', 'rotation_vector_1p'],
    'k3 x xi': ['--k1', '-0.0123456', '--k3', '-0.0123456:0.0234567:25', '--xi',
                '-0.987654:0.987654:30'],
}
"""Grids of two varying axes, as on the command line: long names, many categories."""


@pytest.mark.parametrize('grid', HEAT_MAPS.values(), ids=HEAT_MAPS.keys())
def test_heat_map_is_readable(grid, tmp_path, written):
    cases, varying, title = _sweep(grid)
    assert len(varying) == 2
    rows = _rows(cases, wrapped_every=7, zero_every=11)
    path = sweep_output.plot_heat_map(tmp_path / 'sweep.png', varying, cases, rows, title)
    assert path == tmp_path / 'sweep.png'
    shown = set(check_written(written))
    if 'algorithm' in dict(varying):
        assert set(algorithm_names()) <= shown  # every category is named
    assert {'Δt, s', 'k3, rad/s', 'coning_rate, rad/s', 'half_angle, rad', 'xi',
            'algorithm'} & shown


ONE_AXIS = {
    'algorithm': ['--config', 'config/paper_fig3.yaml', '--algorithm', 'all'],
    'coning_rate': ['--model', 'coning', '--coning-rate', '0.123456:40.123456:60'],
    'dt': ['--dt', '0.01,0.02,0.05,0.1,0.2,0.5,1,2,5'],
    'xi': ['--xi', '-0.987654:0.987654:41', '--k3', '-0.0123456'],
}
"""Grids of one varying axis: the categories, a long name, a logarithmic axis, many values."""


@pytest.mark.parametrize('grid', ONE_AXIS.values(), ids=ONE_AXIS.keys())
def test_one_axis_sweep_plot_is_readable(grid, tmp_path, written):
    cases, varying, title = _sweep(grid)
    assert len(varying) == 1
    rows = _rows(cases, wrapped_every=3, zero_every=5)
    path = sweep_output.plot_sweep(tmp_path / 'sweep.png', varying, cases, rows, title)
    assert path == tmp_path / 'sweep.png'
    shown = set(check_written(written))
    name, values = varying[0]
    assert sweep_output.axis_title(name) in shown and 'drift rate, deg/h' in shown
    if name == 'algorithm':
        assert set(values) == set(algorithm_names()) and set(values) <= shown
    fig = written[-1][0]
    marked = [line for line in fig.axes[0].get_lines()
              if line.get_label() == sweep_output.WRAP_NOTE]
    wrapped = [k for k in range(len(cases)) if k % 3 == 0 and k % 5 != 4]
    assert len(marked) == 1 and len(marked[0].get_xdata()) == len(wrapped)
    assert sweep_output.WRAP_NOTE in shown and f'{WRAP_WARNING_RAD / math.pi:.1f}π' in \
        sweep_output.WRAP_NOTE


def test_one_axis_sweep_writes_and_names_its_plot(tmp_path, capsys, written):
    out = tmp_path / 'one'
    assert cli.main(['sweep', '--algorithm', 'all', '--dt', '1', '--duration', '100', '--out',
                     str(out), '--quiet', '--workers', '1']) == 0
    said = capsys.readouterr().out
    assert f'plot              {out / sweep_output.PLOT_NAME}' in said
    assert sweep_output.PLOT_NAME in sweep_output.OUTPUT_NAMES
    check_written(written)


def _allan_result(sensor: str, n: int = 100_000, dt: float = 0.01):
    """Return the Allan deviation of made-up white noise, random walk and ramp errors."""
    rng = np.random.default_rng(3)
    white = 4e-3 / math.sqrt(dt) * rng.standard_normal((n, 3))
    walk = np.cumsum(6e-3 * math.sqrt(dt) * rng.standard_normal((n, 3)), axis=0)
    ramp = 2e-4 * dt * np.arange(n)[:, None]
    return allan.allan_deviation(white + walk + ramp, dt, sensor=sensor)


@pytest.fixture(scope='module')
def adis16448(tmp_path_factory):
    """Write the plots of ``qref allan --imu adis16448 --seed 1 --dt 0.01 --duration 2000``."""
    out = tmp_path_factory.mktemp('allan')
    with pytest.MonkeyPatch.context() as patch:
        saved = _record_saves(patch)
        assert cli.main(['allan', '--imu', 'adis16448', '--seed', '1', '--dt', '0.01',
                         '--duration', '2000', '--sensor', 'both', '--out', str(out)]) == 0
    return saved


@pytest.mark.parametrize('sensor', ['gyroscope', 'accelerometer'])
def test_allan_plot_of_the_adis16448_preset_is_readable(sensor, adis16448):
    saved = [entry for entry in adis16448 if entry[2].name == f'allan_{sensor}.png']
    shown = check_written(saved)
    for symbol in ('N', 'K'):
        assert any(text.startswith(f'{symbol} (') for text in shown)


@pytest.mark.parametrize('title', ['', 'gyro and accelerometer errors of a long-named '
                                       'unit under test, published minus exact, ' * 2])
@pytest.mark.parametrize('configured', [None, SensorTermConfig(
    noise_density=4e-3, random_walk=6e-3, rate_ramp=2e-4, bias_stability=1.234e-3,
    bias_correlation_time=123.0)], ids=['unconfigured', 'configured'])
def test_allan_plot_is_readable(title, configured, tmp_path, written):
    result = _allan_result('magnetometer')
    noise = None if configured is None else allan.ConfiguredNoise.of(configured, result.dt)
    allan.plot_allan(result, tmp_path / 'allan.png', noise, title=title)
    shown = check_written(written)
    assert 'τ (s)' in shown and any(text.startswith('Allan deviation σ(τ) (') for text in shown)

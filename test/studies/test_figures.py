"""qref figures: eight PNGs, summary.csv and summary.md; the growth verdicts."""
import csv
import math

import matplotlib.image
import numpy as np
from qref_ros.cli import main as cli
from qref_ros.core.algorithms import algorithm_names
from qref_ros.core.drift import DriftSummary, growth_ratio
from qref_ros.core.experiment import run_experiment
from qref_ros.studies import figures, paper


def test_rate_figure_plots_the_body_rate_of_eq_6():
    """The three curves of figure 3 are ω1..3(t) of the model, sample for sample."""
    case = paper.paper_case(3)
    fig = figures.rate_figure(case, 0.1, 2000.0)
    t = np.linspace(0.0, 2000.0, figures.RATE_SAMPLES)
    want = case.model().angular_velocity(t)
    lines = fig.axes[0].get_lines()
    assert [line.get_label() for line in lines] == ['ω1', 'ω2', 'ω3']
    for axis, line in enumerate(lines):
        np.testing.assert_array_equal(line.get_xdata(), t)
        np.testing.assert_array_equal(line.get_ydata(), want[:, axis])


def test_drift_figure_plots_the_run_series_and_its_norm():
    """Figure 7's curves are the decimated φ of run_experiment and |φ|; the title its verdict."""
    case = paper.paper_case(7)
    result = run_experiment(case.model(), 'third_order', 1.0, 400.0, series_points=50)
    fig = figures.drift_figure(case, result, 1.0)
    lines = fig.axes[0].get_lines()
    assert [line.get_label() for line in lines] == ['φ1', 'φ2', 'φ3', '|φ|']
    for axis in range(3):
        np.testing.assert_array_equal(lines[axis].get_xdata(), result.t)
        np.testing.assert_array_equal(lines[axis].get_ydata(), result.error[:, axis])
    np.testing.assert_array_equal(lines[3].get_ydata(), np.linalg.norm(result.error, axis=1))
    assert paper.verdict(result.summary) in fig.axes[0].get_title()


def test_figures_command_writes_everything(tmp_path, capsys):
    out = tmp_path / 'figs'
    assert cli.main(['figures', '--out', str(out), '--dt', '1', '--duration', '400',
                     '--quiet']) == 0
    listed = capsys.readouterr().out.split()
    names = [f'fig{n}.png' for n in range(1, 9)] + ['summary.csv', 'summary.md']
    assert [p.rsplit('/', 1)[-1] for p in listed] == names
    for n in range(1, 9):
        image = matplotlib.image.imread(out / f'fig{n}.png')
        assert image.shape[:2] == (528, 990)  # 9 x 4.8 in at 110 dpi
        assert image[..., :3].std() > 0.05, f'fig{n}.png is blank'
    with open(out / 'summary.csv', newline='') as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == len(algorithm_names()) * 4
    assert {r['algorithm'] for r in rows} == set(algorithm_names())
    third = {int(r['drift_figure']): r for r in rows if r['algorithm'] == 'third_order'}
    case = paper.paper_case(3)
    ref = run_experiment(case.model(), 'third_order', 1.0, 400.0).summary
    assert float(third[7]['drift_rate_y_rad_s']) == ref.drift_rate_rad_s[1]
    assert float(third[7]['harmonic_amplitude_rad']) == ref.harmonic_amplitude_rad
    text = (out / 'summary.md').read_text()
    assert 'Do figures 5–8 show what the paper claims?' in text
    assert 'Δt = 1 s, duration = 400 s' in text
    assert 'Figure 8 (regular precession) looks' in text
    assert 'Is regular precession the worst case? A search of the family' in text
    assert '`qref worst --dt 1 --duration 400 --max-rate 0.04' in text


def _summary(rate: float, amplitude: float, duration: float = 100.0) -> DriftSummary:
    return DriftSummary((rate, 0.0, 0.0), 0.0, 0.0, (0.0, 0.0, 0.0), amplitude, 10, duration,
                        10)


def test_verdicts():
    assert paper.verdict(_summary(1e-3, 1e-3)) == 'growing'
    assert paper.verdict(_summary(1e-6, 1e-3)) == 'harmonic'
    assert paper.verdict(_summary(3e-5, 1e-3)) == 'mixed'
    assert math.isinf(growth_ratio(_summary(1.0, 0.0)))


def test_paper_cases_match_config():
    cases = paper.paper_cases()
    assert [c.figure for c in cases] == [1, 2, 3, 4]
    assert cases[1].params['xi'] == 40 / 41 and cases[3].params['k3'] == -0.025
    assert paper.paper_case(8).params == cases[3].params
    assert max(figures.rate_periods_s(cases[0])) == 2 * math.pi / abs(2 * -0.015 - 0.025 + 0.045)

"""
The paper's figures 1–8 as PNG, and summary.md / summary.csv (Plaksiy 2013, docs/model.md).

Figures 1–4: body rates ω1..3(t), eq. (6). Figures 5–8: drift error φ(t) of the third-order
algorithm (9), (10) on the same four cases (studies.paper), from run_experiment's decimated
series. summary.md says why the reproduction's Δt and span were chosen.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence

import numpy as np
from qref_ros.core.algorithms import algorithm_names
from qref_ros.core.drift import DriftSummary, growth_ratio
from qref_ros.core.experiment import ExperimentResult, run_experiment
from qref_ros.studies.paper import (DEFAULT_DT_S, DEFAULT_DURATION_S, drift_table, GROWING_RATIO,
                                    HARMONIC_RATIO, PAPER_ALGORITHM, paper_cases,
                                    PAPER_MAX_RATE_RAD_S, PaperCase, ratio_verdict, TableRow,
                                    verdict)

SERIES_POINTS = 2000
DT_SCAN_S = (0.01, 0.1, 1.0, 2.0, 5.0)
WORST_EVALUATIONS = 4000
WORST_SEED = 0
SPAN_SCAN_S = (500.0, 2000.0, 20000.0, 200000.0)

Progress = Callable[[str], None]


def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


RATE_SAMPLES = 4001
"""Points of the continuous ω(t) curves of figures 1–4."""


def rate_figure(case: PaperCase, dt: float, duration: float) -> Any:
    """Figure 1–4 of ``case``: ω1..3(t), eq. (6), on RATE_SAMPLES points over the span."""
    plt = _pyplot()
    t = np.linspace(0.0, duration, RATE_SAMPLES)
    rates = case.model().angular_velocity(t)
    fig, ax = plt.subplots(figsize=(9, 4.8), layout='constrained')
    for axis in range(3):
        ax.plot(t, rates[:, axis], label=f'ω{axis + 1}')
    ax.set_xlabel('t, s')
    ax.set_ylabel('body rate, rad/s')
    ax.set_title(f'Fig. {case.figure}: body rates, eq. (6); {case.label()}\n'
                 f't = 0…{duration:g} s (continuous ω(t); Δt = {dt:g} s in figs. 5–8)',
                 fontsize=10, wrap=True)
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper left', bbox_to_anchor=(1.0, 1.0))
    return fig


TITLE_WORD_CHARS = 60
"""A longer word of a title (a bag's name) is cut into lines of this many characters."""


def _breakable(title: str) -> str:
    """``title`` with every word longer than TITLE_WORD_CHARS cut, so wrapping can fit it."""
    def cut(word: str) -> str:
        return '\n'.join(word[k:k + TITLE_WORD_CHARS]
                         for k in range(0, len(word), TITLE_WORD_CHARS))
    return '\n'.join(' '.join(cut(word) for word in line.split(' '))
                     for line in title.split('\n'))


def error_figure(t: np.ndarray, e: np.ndarray, title: str) -> Any:
    """φ1..3 and |φ| against t; the title wrapped to the figure's width."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 4.8), layout='constrained')
    for axis in range(3):
        ax.plot(t, e[:, axis], label=f'φ{axis + 1}', linewidth=1.0)
    ax.plot(t, np.linalg.norm(e, axis=1), 'k', label='|φ|', linewidth=0.8, alpha=0.6)
    ax.set_xlabel('t, s')
    ax.set_ylabel('error vector φ, rad')
    ax.set_title(_breakable(title), fontsize=10, wrap=True)
    ax.ticklabel_format(axis='y', style='sci', scilimits=(-3, 3))
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper left', bbox_to_anchor=(1.0, 1.0))
    return fig


def save(fig: Any, path: Path) -> Path:
    """Write ``fig`` as PNG to ``path`` and release it."""
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)
    return path


def plot_error_series(t: np.ndarray, e: np.ndarray, title: str, path: Path) -> Path:
    """Plot φ1..3 and |φ| against t into ``path`` (PNG)."""
    return save(error_figure(t, e, title), path)


def drift_figure(case: PaperCase, result: ExperimentResult, dt: float) -> Any:
    """Figure 5–8 of ``case``: the decimated error series of ``result`` and its verdict."""
    s = result.summary
    if result.t is None or result.error is None:
        raise ValueError('result has no error series: run with series_points')
    return error_figure(
        result.t, result.error,
        f'Fig. {case.figure + 4}: drift error of third order (9), (10); fig. '
        f'{case.figure} case, {case.label()}\nΔt = {dt:g} s, {s.duration:g} s: drift '
        f'{math.hypot(*s.drift_rate_rad_s):.3g} rad/s ({s.drift_rate_deg_h:.3g} deg/h), '
        f'harmonic amplitude {s.harmonic_amplitude_rad:.3g} rad → {verdict(s)}')


def output_names(cases: Sequence[PaperCase]) -> List[str]:
    """Return the names ``write_figures`` writes for ``cases``, in the order it writes them."""
    return ([f'fig{case.figure}.png' for case in cases]
            + [f'fig{case.figure + 4}.png' for case in cases] + ['summary.csv', 'summary.md'])


def write_figures(out: Path, dt: float = DEFAULT_DT_S, duration: float = DEFAULT_DURATION_S,
                  progress: Optional[Progress] = None) -> List[Path]:
    """Write fig1.png … fig8.png, summary.csv and summary.md into ``out``; return the paths."""
    cases = paper_cases()
    paper = {case.figure: run_experiment(case.model(), PAPER_ALGORITHM, dt, duration,
                                         series_points=SERIES_POINTS) for case in cases}
    rows = drift_table(algorithm_names(), dt, duration, cases)
    worst = find_worst(worst_settings(dt, duration))
    out.mkdir(parents=True, exist_ok=True)
    names = iter(output_names(cases))
    paths = []
    for case in cases:
        paths.append(save(rate_figure(case, dt, duration), out / next(names)))
        if progress:
            progress(paths[-1].name)
    for case in cases:
        paths.append(save(drift_figure(case, paper[case.figure], dt), out / next(names)))
        if progress:
            progress(paths[-1].name)
    paths.append(_write_csv(out / next(names), rows))
    paths.append(_write_markdown(out / next(names), cases, paper, rows, dt, duration, worst))
    return paths


def _write_csv(path: Path, rows: Sequence[TableRow]) -> Path:
    with open(path, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.writer(stream)
        writer.writerow(['algorithm', 'drift_figure', 'model', *('k1', 'k2', 'k3', 'xi', 'eta'),
                         'dt_s', 'duration_s', 'drift_rate_x_rad_s', 'drift_rate_y_rad_s',
                         'drift_rate_z_rad_s', 'drift_rate_deg_h', 'harmonic_amplitude_rad',
                         'max_error_rad', 'growth_ratio'])
        for row in rows:
            s = row.summary
            writer.writerow([row.algorithm, row.case.figure + 4, row.case.model_name,
                             *(repr(row.case.params.get(k, ''))
                               for k in ('k1', 'k2', 'k3', 'xi', 'eta')),
                             repr(row.dt), repr(row.duration), *map(repr, s.drift_rate_rad_s),
                             repr(s.drift_rate_deg_h), repr(s.harmonic_amplitude_rad),
                             repr(s.max_error_rad), repr(growth_ratio(s))])
    return path


def _scan(case: PaperCase, dt: float, duration: float) -> Optional[DriftSummary]:
    try:
        return run_experiment(case.model(), PAPER_ALGORITHM, dt, duration).summary
    except ValueError:  # the span is not a whole number of this Δt, or too short
        return None


def _scan_line(figure: int, dt: float, duration: float, s: DriftSummary) -> str:
    return (f'| {figure} | {dt:g} | {duration:g} | {math.hypot(*s.drift_rate_rad_s):.3e} | '
            f'{s.harmonic_amplitude_rad:.3e} | {growth_ratio(s):.3g} | {verdict(s)} |')


def _exponent(low: Optional[DriftSummary], high: Optional[DriftSummary], ratio: float,
              quantity: Callable[[DriftSummary], float]) -> str:
    """Power of Δt between two scan points, as text ('?' if missing)."""
    if low is None or high is None or quantity(low) <= 0 or quantity(high) <= 0:
        return '?'
    return f'{math.log(quantity(high) / quantity(low)) / math.log(ratio):.2f}'


def rate_periods_s(case: PaperCase) -> List[float]:
    """Periods of the harmonics of ω in eq. (6), s (the model's harmonic terms)."""
    return list(case.model().harmonics.periods_s())


def _write_markdown(path: Path, cases: Sequence[PaperCase],
                    paper: Dict[int, ExperimentResult], rows: Sequence[TableRow],
                    dt: float, duration: float, worst: Dict[str, Any]) -> Path:
    v = {f: verdict(r.summary) for f, r in paper.items()}
    rate = {f: math.hypot(*r.summary.drift_rate_rad_s) for f, r in paper.items()}
    periods = [x for case in cases if case.model_name == 'precession'
               for x in rate_periods_s(case)]
    peak = max(float(np.max(np.linalg.norm(case.model().angular_velocity(
        np.linspace(0.0, duration, 4001)), axis=1))) for case in cases)
    scan = {(c.figure, step): _scan(c, step, duration) for c in cases for step in DT_SCAN_S}
    norm_rate: Callable[[DriftSummary], float] = lambda s: math.hypot(*s.drift_rate_rad_s)
    amplitude: Callable[[DriftSummary], float] = lambda s: s.harmonic_amplitude_rad
    claim_8 = v[4] == 'harmonic'
    claim_67 = v[2] == 'growing' and v[3] == 'growing'
    lines = [
        '# Paper figures 1–8 and drift summary', '',
        f'Δt = {dt:g} s, duration = {duration:g} s; figures 5–8 use third_order (9), (10) '
        'without renormalisation, inertial-frame error vector φ (docs/conventions.md), Λ_0 exact.',
        '', '## Why this Δt and duration', '',
        f'The paper states neither. The rates of the four cases have periods of '
        f'{min(periods):.0f}–{max(periods):.0f} s and |ω| ≤ {peak:.3g} rad/s; {duration:g} s '
        'covers a few periods of the slowest harmonic, so a bounded oscillation and a steady '
        'growth can be told apart. The growth ratio of figures 5, 6 and 8 is proportional to '
        'Δt (their harmonic amplitude goes as Δt³, their drift as Δt⁴; scan below), so a '
        'small Δt shows the harmonic character of figure 8 best, while figure 7 grows at any '
        'Δt. Δt = 0.1 s (the default) makes that contrast clear and keeps the error (1e-9 rad '
        'and more) far above double rounding; longer spans make every case grow visibly, since '
        'every case has a non-zero drift.',
        '', '## Do figures 5–8 show what the paper claims?', '',
        'Criterion: growth ratio = |drift rate|·duration / harmonic amplitude (largest '
        f'deviation of φ from its LS line); > {GROWING_RATIO:g} growing, < {HARMONIC_RATIO:g} '
        'harmonic, else mixed.', '',
        '| figure | case | drift rate, rad/s | deg/h | harmonic amplitude, rad | growth ratio | '
        'looks |', '|---|---|---|---|---|---|---|']
    for case in cases:
        s = paper[case.figure].summary
        lines.append(f'| {case.figure + 4} | {case.label()} | {rate[case.figure]:.3e} | '
                     f'{s.drift_rate_deg_h:.3e} | {s.harmonic_amplitude_rad:.3e} | '
                     f'{growth_ratio(s):.3g} | {v[case.figure]} |')
    lines += [
        '', f'At Δt = {dt:g} s over {duration:g} s:', '',
        f'- Figure 8 (regular precession) looks **{v[4]}**: the paper’s claim of a harmonic '
        f'error with near-zero mean drift {"holds" if claim_8 else "does not hold"} here. Its '
        f'drift rate is small but not zero ({rate[4]:.3e} rad/s); over long spans it dominates '
        '(span scan below).',
        f'- Figure 7 looks **{v[3]}** and figure 6 **{v[2]}**: the claim that both grow '
        f'{"holds" if claim_67 else "does not hold"}. Figure 7 drifts {rate[3] / rate[4]:.3g}× '
        f'as fast as figure 8; figure 6 {rate[2] / rate[4]:.3g}× as fast.',
        f'- Figure 5 (ξ = 0, η = 1) looks **{v[1]}**.',
        '- Hence "regular precession is not the worst case" is reproduced by figure 7 but not '
        'by figure 6, whose drift is below figure 8’s at every Δt scanned.'
        if rate[3] > rate[4] and all(s is None or t is None or norm_rate(s) < norm_rate(t)
                                     for s, t in ((scan[(2, x)], scan[(4, x)])
                                                  for x in DT_SCAN_S))
        else '- Compare the drift rates for the claim that regular precession is not the '
        'worst case.',
        '', '## Δt scan (third_order)', '',
        'Powers of Δt between 0.1 s and 1 s: ' + '; '.join(
            f'figure {c.figure + 4}: drift Δt^'
            f'{_exponent(scan[(c.figure, 0.1)], scan[(c.figure, 1.0)], 10.0, norm_rate)}, '
            'amplitude Δt^'
            f'{_exponent(scan[(c.figure, 0.1)], scan[(c.figure, 1.0)], 10.0, amplitude)}'
            for c in cases) + '.', '',
        '| figure | Δt, s | duration, s | drift rate, rad/s | harmonic amplitude, rad | '
        'growth ratio | looks |', '|---|---|---|---|---|---|---|']
    for case in cases:
        lines += [_scan_line(case.figure + 4, step, duration, s) for step in DT_SCAN_S
                  if (s := scan[(case.figure, step)]) is not None]
    lines += ['', f'Span scan, figure 8 at Δt = {dt:g} s:', '',
              '| figure | Δt, s | duration, s | drift rate, rad/s | harmonic amplitude, rad | '
              'growth ratio | looks |', '|---|---|---|---|---|---|---|']
    lines += [_scan_line(8, dt, span, s) for span in SPAN_SCAN_S
              if (s := _scan(cases[3], dt, span)) is not None]
    lines += worst_lines(worst)
    lines += ['', '## Every algorithm × the four cases', '',
              f'Δt = {dt:g} s, duration = {duration:g} s (also in summary.csv, full precision).',
              '', '| algorithm | figure | drift rate x, y, z, rad/s | deg/h | harmonic '
              'amplitude, rad | max error, rad |', '|---|---|---|---|---|---|']
    for row in rows:
        s = row.summary
        lines.append(f'| {row.algorithm} | {row.case.figure + 4} | '
                     + ', '.join(f'{x:.3e}' for x in s.drift_rate_rad_s)
                     + f' | {s.drift_rate_deg_h:.3e} | {s.harmonic_amplitude_rad:.3e} | '
                     f'{s.max_error_rad:.3e} |')
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return path


def worst_settings(dt: float, duration: float) -> Any:
    """Return the worst-case search of summary.md: the default box, |ω| <= 0.04 rad/s."""
    from qref_ros.studies.worst import DEFAULT_BOUNDS
    from qref_ros.studies.worst_report import WorstSettings

    return WorstSettings(PAPER_ALGORITHM, dt, duration, DEFAULT_BOUNDS, PAPER_MAX_RATE_RAD_S,
                         WORST_SEED, WORST_EVALUATIONS)


def find_worst(settings: Any) -> Dict[str, Any]:
    """Run the worst-case search in this process (qref_ros.studies.worst_report)."""
    from qref_ros.studies.worst_report import find_worst as search

    return search(settings)


def worst_lines(report: Dict[str, Any]) -> List[str]:
    """Return the summary.md section that answers the paper's question with a search."""
    from qref_ros.core.drift import WRAP_WARNING_RAD
    from qref_ros.studies.worst_report import at_edges, exclusion_text

    w, b = report['worst'], report['bounds']
    by_figure = {c['figure']: c for c in report['paper_cases']}
    fig7, fig8 = by_figure[7], by_figure[8]
    edges = at_edges(report)
    command = (f'qref worst --dt {report["dt"]:g} --duration {report["duration"]:g} '
               f'--max-rate {report["max_rate"]:g} --max-evaluations '
               f'{report["max_evaluations"]} --seed {report["seed"]}')

    def row(label: str, c: Dict[str, Any], ratio: str) -> str:
        return (f'| {label} | {c["k1"]:.5g}, {c["k2"]:.5g}, {c["k3"]:.5g} | {c["xi"]:.4g}, '
                f'{c["eta"]:.4g} | {c["max_rate_rad_s"]:.4g} | {c["drift_rate_deg_h"]:.3e} | '
                f'{c["growth_ratio"]:.3g} ({ratio_verdict(c["growth_ratio"])}) | {ratio} |')

    lines = [
        '', '## Is regular precession the worst case? A search of the family', '',
        f'`qref worst` searched model (3) over k1 ∈ [{b["k1"][0]:g}, {b["k1"][1]:g}], '
        f'k2 ∈ [{b["k2"][0]:g}, {b["k2"][1]:g}], k3 ∈ [{b["k3"][0]:g}, {b["k3"][1]:g}] rad/s, '
        f'ξ ∈ [{b["xi"][0]:g}, {b["xi"][1]:g}], η = +√(1 − ξ²), for the motion of the largest '
        f'drift rate of {report["algorithm"]} at Δt = {report["dt"]:g} s over '
        f'{report["duration"]:g} s, with |ω| ≤ {report["max_rate"]:g} rad/s over the run (the '
        'peak rate of figures 7 and 8, so all three share one peak rate): differential '
        'evolution started from the paper cases inside these bounds, then a Nelder–Mead '
        f'refinement, {report["evaluations"]} runs, seed {report["seed"]}. Cases whose max '
        f'error exceeds {WRAP_WARNING_RAD / math.pi:.1f}π would be excluded (penalised): φ wraps '
        'there and the LS drift fit means nothing. The worst case found has a max error of '
        f'{w["max_error_rad"]:.2e} rad, far from that. `{command}` gives the same numbers on '
        'any engine.', '',
        '| case | k1, k2, k3, rad/s | ξ, η | max \\|ω\\|, rad/s | drift, deg/h | growth ratio '
        '| worst ÷ case |', '|---|---|---|---|---|---|---|',
        row('worst found', w, '—')]
    for figure, c in sorted(by_figure.items()):
        why = exclusion_text(c['excluded_by'], report['max_rate'])
        lines.append(row(f'figure {figure}', c, f'{c["worst_to_case"]:.3g}'
                         + (f' ({why})' if why else '')))
    lines += [
        '', '- The worst motion found drifts '
        f'{w["drift_rate_deg_h"] / fig8["drift_rate_deg_h"]:.3g}× as fast as regular '
        'precession (figure 8) and '
        f'{w["drift_rate_deg_h"] / fig7["drift_rate_deg_h"]:.3g}× as fast as figure 7, at the '
        'same peak rate: regular precession is far from the worst case, and figure 7 is not '
        'the worst either.' if w['drift_rate_deg_h'] > fig7['drift_rate_deg_h']
        else '- No motion worse than figure 7 was found within these bounds.',
        f'- Its peak rate is {w["max_rate_rad_s"]:.4g} rad/s'
        + (' (on the bound)' if w['max_rate_rad_s'] >= 0.999 * report['max_rate'] else '')
        + (f', and it lies on the edge of the box in {", ".join(edges)}: the box limits it, '
           'so this is the worst motion within these bounds, not of the whole family.'
           if edges else '.'),
        *(f'- Figure {f}’s case has η < 0; the search’s η = +√(1 − ξ²) is the same motion seen '
          'in body axes turned by π about z, with the same drift, so it counts as inside.'
          for f, c in sorted(by_figure.items()) if c['eta'] < 0)]
    return lines

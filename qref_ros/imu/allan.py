"""
Overlapping Allan deviation of IMU errors (allantools) and a fit of its five noise terms.

The error series is published minus exact, per axis: rates (or samples) in the sensor's
value unit, or increments. Fitted model (IEEE Std 952 terms; docs/imu-errors.md):

    σ²(τ) = 3Q²/τ² + N²/τ + (2 ln2/π)·B² + K²τ/3 + R²τ²/2

Q quantisation (slope −1), N white noise (−½), B bias instability (0), K random walk (+½),
R rate ramp (+1). The fit is linear in (Q², N², B², K², R²): a non-negative least-squares
solve (scipy.optimize.nnls) of σ²(τᵢ) on the log-spaced τᵢ, each row divided by the
uncertainty of its σ²: 2σ²/√(N/m − 1), with N/m the number of non-overlapping clusters of
length τ = mΔt in N samples (a conservative count: overlapping estimates are somewhat better).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import allantools
import numpy as np
from numpy.typing import ArrayLike, NDArray
from qref_ros.checks import Refusal, refuse
from qref_ros.imu.sensor_errors import SensorTermConfig, unit_of
from scipy.optimize import nnls


FloatArray = NDArray[np.float64]

FLAT_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)
"""σ of the flat part per unit B: σ_min = 0.664 B."""

TERM_NAMES = ('quantization', 'noise_density', 'bias_instability', 'random_walk', 'rate_ramp')
TERM_SYMBOLS = {'quantization': 'Q', 'noise_density': 'N', 'bias_instability': 'B',
                'random_walk': 'K', 'rate_ramp': 'R'}
TERM_SLOPES = {'quantization': -1.0, 'noise_density': -0.5, 'bias_instability': 0.0,
               'random_walk': 0.5, 'rate_ramp': 1.0}
"""Slope of each term's σ(τ) on a log–log plot."""

MIN_SAMPLES = 8
"""Fewest samples of a series ``allan_deviation`` takes."""

_QUANTIZATION_UNITS = {'gyroscope': 'rad', 'accelerometer': 'm/s', 'magnetometer': 'T·s'}


def term_units(sensor: str) -> Dict[str, str]:
    """Return the unit of each fitted term of ``sensor`` (Q: unit of the integrated value)."""
    return {'quantization': _QUANTIZATION_UNITS[sensor],
            'noise_density': unit_of(sensor, 'noise_density'),
            'bias_instability': unit_of(sensor, 'bias_stability'),
            'random_walk': unit_of(sensor, 'random_walk'),
            'rate_ramp': unit_of(sensor, 'rate_ramp')}


def _basis(tau: FloatArray) -> FloatArray:
    """Columns of σ²(τ) per unit Q², N², B², K², R²."""
    tau = np.asarray(tau, dtype=float)
    return np.stack([3.0 / tau ** 2, 1.0 / tau, np.full_like(tau, FLAT_FACTOR ** 2),
                     tau / 3.0, tau ** 2 / 2.0], axis=-1)


@dataclass(frozen=True)
class NoiseTerms:
    """Q, N, B, K, R per axis, each (axes,); units in ``term_units``."""

    quantization: FloatArray
    """Q: σ = √3·Q/τ."""
    noise_density: FloatArray
    """N: σ = N/√τ, so N = σ(1 s)."""
    bias_instability: FloatArray
    """B: flat σ = 0.664·B."""
    random_walk: FloatArray
    """K: σ = K√(τ/3), so K = σ(3 s)."""
    rate_ramp: FloatArray
    """R: σ = Rτ/√2."""

    def adev(self, tau: ArrayLike) -> FloatArray:
        """σ(τ) of the sum of the terms, (len(tau), axes)."""
        squares = np.stack([getattr(self, name) ** 2 for name in TERM_NAMES])  # (5, axes)
        return np.sqrt(_basis(np.asarray(tau, dtype=float)) @ squares)

    def term_adev(self, name: str, tau: ArrayLike) -> FloatArray:
        """σ(τ) of term ``name`` alone, (len(tau), axes): a slope guide."""
        column = _basis(np.asarray(tau, dtype=float))[:, TERM_NAMES.index(name)]
        return np.sqrt(column[:, None]) * getattr(self, name)[None, :]


@dataclass(frozen=True)
class AllanResult:
    """Overlapping Allan deviation per axis and the fitted terms."""

    sensor: str
    dt: float
    """Sample period of the series, s."""
    samples: int
    tau: FloatArray
    """Averaging times τ = mΔt, s, (m,)."""
    adev: FloatArray
    """σ(τ) in the value unit (rad/s for the gyro), (m, axes)."""
    adev_error: FloatArray
    """allantools' 1-σ error σ/√n (n overlapping differences), (m, axes)."""
    clusters: FloatArray
    """N/m: non-overlapping clusters of length τ, (m,)."""
    fit: NoiseTerms

    def to_dict(self) -> Dict[str, Any]:
        """Plain-Python form for ``--json``: curve and fitted terms with units."""
        units = term_units(self.sensor)
        return {
            'sensor': self.sensor, 'dt': self.dt, 'samples': self.samples,
            'value_unit': unit_of(self.sensor, 'bias'),
            'tau': self.tau.tolist(), 'adev': self.adev.T.tolist(),
            'adev_error': self.adev_error.T.tolist(),
            'fit': {name: {'symbol': TERM_SYMBOLS[name], 'unit': units[name],
                           'slope': TERM_SLOPES[name],
                           'value': getattr(self.fit, name).tolist()}
                    for name in TERM_NAMES},
        }


def default_taus(samples: int, dt: float, points_per_decade: int = 10,
                 max_fraction: float = 0.1) -> FloatArray:
    """Log-spaced τ = mΔt, m = 1 … max_fraction·samples, about ``points_per_decade``."""
    top = max(1, int(samples * max_fraction))
    count = max(2, int(points_per_decade * math.log10(max(top, 10))) + 1)
    m = np.unique(np.round(np.logspace(0.0, math.log10(top), count)).astype(np.int64))
    return m * dt


def allan_deviation(errors: ArrayLike, dt: float, *, sensor: str = 'gyroscope',
                    kind: str = 'rate', taus: Optional[ArrayLike] = None) -> AllanResult:
    """
    Compute the overlapping Allan deviation (allantools.oadev) of errors, and its fit.

    ``errors`` is published minus exact, (n,) or (n, axes): rates or samples in the sensor's
    value unit (``kind='rate'``, allantools data_type 'freq'), or increments in rad or m/s
    (``kind='increment'``, data_type 'phase' on [0, cumsum Δ]; the two agree to rounding).
    ``dt`` is the sample period, s; ``sensor`` names the units of the table; ``taus`` are
    averaging times in s (multiples of dt), by default ``default_taus``.
    """
    series = np.asarray(errors, dtype=float)
    if series.ndim == 1:
        series = series[:, None]
    if series.ndim != 2 or series.shape[0] < MIN_SAMPLES:
        raise Refusal(f'errors of shape {np.shape(errors)}',
                      rule=f'must be (n,) or (n, axes) with n >= {MIN_SAMPLES}')
    if not (math.isfinite(dt) and dt > 0.0):
        raise refuse('dt', dt, 'must be a finite number > 0 s')
    if kind not in ('rate', 'increment'):
        raise refuse('kind', kind, "must be 'rate' or 'increment'")
    n = series.shape[0]
    wanted = default_taus(n, dt) if taus is None else np.asarray(taus, dtype=float)
    rate_hz = 1.0 / dt
    curves = []
    for axis in range(series.shape[1]):
        if kind == 'rate':
            tau, adev, error, _ = allantools.oadev(series[:, axis], rate=rate_hz,
                                                   data_type='freq', taus=wanted)
        else:
            phase = np.concatenate([[0.0], np.cumsum(series[:, axis])])
            tau, adev, error, _ = allantools.oadev(phase, rate=rate_hz, data_type='phase',
                                                   taus=wanted)
        curves.append((tau, adev, error))
    tau = curves[0][0]
    adev = np.stack([c[1] for c in curves], axis=1)
    error = np.stack([c[2] for c in curves], axis=1)
    clusters = n * dt / tau
    fit = fit_noise_terms(tau, adev, clusters)
    return AllanResult(sensor=sensor, dt=float(dt), samples=n, tau=tau, adev=adev,
                       adev_error=error, clusters=clusters, fit=fit)


def fit_noise_terms(tau: ArrayLike, adev: ArrayLike, clusters: ArrayLike) -> NoiseTerms:
    """
    Weighted non-negative least squares of σ²(τ) for Q², N², B², K², R², per axis.

    Row i is divided by 2σᵢ²/√(cᵢ − 1), cᵢ = ``clusters``; points with fewer than two
    clusters carry no information and are dropped. Columns are scaled to unit norm for the
    solve (their magnitudes span τ⁻² to τ²).
    """
    tau = np.asarray(tau, dtype=float)
    adev = np.asarray(adev, dtype=float)
    if adev.ndim == 1:
        adev = adev[:, None]
    clusters = np.asarray(clusters, dtype=float)
    keep = clusters > 2.0
    basis = _basis(tau[keep])
    values = np.zeros((len(TERM_NAMES), adev.shape[1]))
    for axis in range(adev.shape[1]):
        variance = adev[keep, axis] ** 2
        good = variance > 0.0
        if not np.any(good):
            continue
        weight = np.sqrt(clusters[keep][good] - 1.0) / (2.0 * variance[good])
        a = basis[good] * weight[:, None]
        norm = np.linalg.norm(a, axis=0)
        norm[norm == 0.0] = 1.0
        solution, _ = nnls(a / norm, variance[good] * weight)
        values[:, axis] = np.sqrt(solution / norm)
    return NoiseTerms(**{name: values[i] for i, name in enumerate(TERM_NAMES)})


def gauss_markov_adev(tau: ArrayLike, sigma: float, correlation_time: float) -> FloatArray:
    """
    σ(τ) of a first-order Gauss–Markov bias of steady-state σ and correlation time T.

    σ²(τ) = σ²·(2x − 3 + 4e^{−x} − e^{−2x})/x², x = τ/T: K²τ/3 (K² = 2σ²/T) for τ ≪ T,
    N²/τ (N² = 2σ²T) for τ ≫ T, a hump of about 0.62σ near τ ≈ 1.9T between.
    """
    x = np.asarray(tau, dtype=float) / correlation_time
    small = x < 1e-3
    bracket = np.where(small, 2.0 * x ** 3 / 3.0 - x ** 4 / 2.0,
                       2.0 * x - 3.0 + 4.0 * np.exp(-x) - np.exp(-2.0 * x))
    return sigma * np.sqrt(bracket) / x


@dataclass(frozen=True)
class ConfiguredNoise:
    """
    A sensor's configured terms in Allan form, for the table and the plot.

    Each value is one number, or an array (3,) when the term is set per axis.
    """

    quantization: Any
    """Q = q/√12 of the integrated value, q = resolution·Δt."""
    noise_density: Any
    random_walk: Any
    rate_ramp: Any
    bias_stability: Any
    """σ_ss of the Gauss–Markov bias (its Allan curve is drawn exactly, not as B)."""
    bias_correlation_time: Any

    @classmethod
    def of(cls, term: SensorTermConfig, dt: float) -> ConfiguredNoise:
        """Allan-form values of ``term`` at sample period ``dt``."""
        def value(key: str) -> Any:
            v = getattr(term, key)
            return np.array(v, dtype=float) if isinstance(v, tuple) else v

        return cls(quantization=value('resolution') * dt / math.sqrt(12.0),
                   noise_density=value('noise_density'), random_walk=value('random_walk'),
                   rate_ramp=abs(value('rate_ramp')), bias_stability=value('bias_stability'),
                   bias_correlation_time=value('bias_correlation_time'))

    @property
    def per_axis(self) -> bool:
        """Tell whether some term differs between axes."""
        return any(np.ndim(getattr(self, f)) for f in self.__dataclass_fields__)

    def adev(self, tau: ArrayLike) -> FloatArray:
        """Theoretical σ(τ) of the configured terms, (len(tau),), or (len(tau), 3) per axis."""
        tau = np.asarray(tau, dtype=float)
        axes = 3 if self.per_axis else 1
        squares = np.stack([np.broadcast_to(np.asarray(v, dtype=float), (axes,)) for v in (
            self.quantization, self.noise_density, 0.0, self.random_walk, self.rate_ramp)]) ** 2
        variance = _basis(tau) @ squares
        sigma = np.broadcast_to(np.asarray(self.bias_stability, dtype=float), (axes,))
        correlation = np.broadcast_to(np.asarray(self.bias_correlation_time, dtype=float),
                                      (axes,))
        for axis in range(axes):
            if sigma[axis] > 0.0:
                variance[:, axis] += gauss_markov_adev(tau, sigma[axis],
                                                       correlation[axis]) ** 2
        out = np.sqrt(variance)
        return out if self.per_axis else out[:, 0]


def table_rows(result: AllanResult,
               configured: Optional[ConfiguredNoise] = None) -> List[Dict[str, Any]]:
    """One row per term: name, symbol, slope, unit, fitted per axis, configured (or None)."""
    units = term_units(result.sensor)
    rows = []
    for name in TERM_NAMES:
        value = None
        if configured is not None and name != 'bias_instability':
            value = getattr(configured, name)
            value = value.tolist() if isinstance(value, np.ndarray) else value
        rows.append({'term': name, 'symbol': TERM_SYMBOLS[name], 'slope': TERM_SLOPES[name],
                     'unit': units[name], 'fitted': getattr(result.fit, name).tolist(),
                     'configured': value})
    return rows


def _shown(value: Any) -> str:
    """Show one value, or the per-axis values, in 3 digits."""
    if np.ndim(value):
        return '[' + ', '.join(f'{v:.3g}' for v in np.asarray(value).ravel()) + ']'
    return f'{float(value):.3g}'


DPI = 110
"""Resolution of the written plot."""
MARKER_SIZE_PT = 3.0
"""Size of the measured points, points."""
LABEL_OFFSET_PT = 4.0
"""Distance of a slope label's corner from the point of its guide it names, points."""


def _slope_text(name: str) -> str:
    slope = TERM_SLOPES[name]
    return f'{TERM_SYMBOLS[name]} ({"0" if slope == 0 else f"{slope:+g}".replace("-", "−")})'


def _display_points(ax: Any, step_px: float = 2.0) -> Dict[str, FloatArray]:
    """
    Return the points of what ``ax`` shows, in display pixels, by kind.

    'markers' (the measured σ), 'curves' (solid and dashed curves, error bars), 'guides' (the
    dotted slope guides). Curves are filled in every ``step_px`` so a label cannot sit
    between two samples of one.
    """
    def fill(xy: FloatArray) -> FloatArray:
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        if len(xy) < 2:
            return xy
        pieces = [xy[:1]]
        for a, b in zip(xy[:-1], xy[1:]):
            count = max(1, int(np.hypot(*(b - a)) / step_px))
            pieces.append(a + (b - a) * (np.arange(1, count + 1) / count)[:, None])
        return np.concatenate(pieces)

    kinds: Dict[str, List[FloatArray]] = {'markers': [], 'curves': [], 'guides': []}
    for line in ax.get_lines():
        xy = line.get_transform().transform(np.column_stack(line.get_data()).astype(float))
        if line.get_linestyle() in ('None', ''):
            kinds['markers'].append(xy)
        else:
            kinds['guides' if line.get_linestyle() == ':' else 'curves'].append(fill(xy))
    for collection in ax.collections:  # the error bars
        for segment in collection.get_segments():
            kinds['curves'].append(fill(collection.get_transform().transform(segment)))
    return {kind: np.concatenate(parts) if parts else np.zeros((0, 2))
            for kind, parts in kinds.items()}


def _inside(points: FloatArray, box: Any, pad: float) -> int:
    """Count the ``points`` in ``box`` grown by ``pad`` pixels."""
    if not len(points):
        return 0
    x, y = points[:, 0], points[:, 1]
    return int(np.count_nonzero((x >= box.x0 - pad) & (x <= box.x1 + pad)
                                & (y >= box.y0 - pad) & (y <= box.y1 + pad)))


def _place_slope_labels(figure: Any, ax: Any,
                        guides: Sequence[Tuple[str, FloatArray, FloatArray, FloatArray]]
                        ) -> None:
    """
    Label each slope guide (name, τ, σ, share of the total) where it is seen.

    Collision avoidance: of the guide's points inside the axes and four corners around each,
    the label goes where it covers the fewest data points (then guide points), overlaps no
    label placed before it and stays inside the axes, preferring the τ where its term
    dominates the total. A guide seen nowhere, or with no free place, stays unlabelled.
    """
    figure.draw_without_rendering()  # the layout, and so every transform, is final
    renderer = figure.canvas.get_renderer()
    frame = ax.get_window_extent(renderer)
    points = _display_points(ax)
    marker_pad = MARKER_SIZE_PT * figure.dpi / 72.0 / 2.0 + 3.0
    placed: List[Any] = []
    corners = ((1, 1, 'left', 'bottom'), (1, -1, 'left', 'top'),
               (-1, 1, 'right', 'bottom'), (-1, -1, 'right', 'top'))
    for name, tau, sigma, share in guides:
        label = ax.annotate(_slope_text(name), (tau[0], sigma[0]), textcoords='offset points',
                            xytext=(0, 0), fontsize=8, color='0.25')
        anchors = ax.transData.transform(np.column_stack([tau, sigma]))
        best: Optional[Tuple[float, Tuple[float, float], Tuple[float, float], str, str]] = None
        seen = ((anchors[:, 0] >= frame.x0) & (anchors[:, 0] <= frame.x1)
                & (anchors[:, 1] >= frame.y0) & (anchors[:, 1] <= frame.y1))
        # A point of the guide counts when the guide is seen on to a neighbour of it.
        visible = seen & (np.roll(seen, 1) | np.roll(seen, -1))
        visible[0] = seen[0] and len(seen) > 1 and seen[1]
        visible[-1] = seen[-1] and len(seen) > 1 and seen[-2]
        for i in np.flatnonzero(visible):
            for sx, sy, ha, va in corners:
                offset = (sx * LABEL_OFFSET_PT, sy * LABEL_OFFSET_PT)
                label.xy = (tau[i], sigma[i])
                label.set_position(offset)
                label.set_horizontalalignment(ha)
                label.set_verticalalignment(va)
                box = label.get_window_extent(renderer)
                if (box.x0 < frame.x0 or box.x1 > frame.x1 or box.y0 < frame.y0
                        or box.y1 > frame.y1 or any(box.overlaps(p) for p in placed)):
                    continue
                cost = (100.0 * (_inside(points['markers'], box, marker_pad)
                                 + _inside(points['curves'], box, 3.0))
                        + _inside(points['guides'], box, 1.0) - 10.0 * float(share[i]))
                if best is None or cost < best[0]:
                    best = (cost, (float(tau[i]), float(sigma[i])), offset, ha, va)
        if best is None:
            label.remove()  # nowhere free inside the axes: the guide is unlabelled
            continue
        _, label.xy, offset, ha, va = best
        label.set_position(offset)
        label.set_horizontalalignment(ha)
        label.set_verticalalignment(va)
        placed.append(label.get_window_extent(renderer))


def allan_figure(result: AllanResult, configured: Optional[ConfiguredNoise] = None,
                 title: str = '', axis_names: Sequence[str] = ('x', 'y', 'z')) -> Any:
    """
    Return the log–log Allan plot (a matplotlib Figure on the Agg canvas).

    Measured σ(τ) per axis with error bars, the fitted sum per axis (solid), the configured
    model (dashed, when given), the slope guide of each fitted term on the axis mean (dotted,
    labelled with its symbol and slope where it covers no data), and below the axes a table
    of the fitted and configured values beside the legend.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    figure = Figure(figsize=(7.5, 6.6), dpi=DPI, layout='constrained')
    FigureCanvasAgg(figure)
    ax, strip = figure.subplots(2, 1, height_ratios=(5.0, 1.25))
    strip.set_axis_off()
    tau = result.tau
    unit = unit_of(result.sensor, 'bias')
    handles: List[Any] = []
    for axis in range(result.adev.shape[1]):
        name = axis_names[axis] if axis < len(axis_names) else str(axis)
        line = ax.errorbar(tau, result.adev[:, axis], yerr=result.adev_error[:, axis],
                           fmt='o', markersize=MARKER_SIZE_PT, label=f'measured {name}')
        handles.append(line)
        ax.plot(tau, result.fit.adev(tau)[:, axis], '-', color=line[0].get_color(),
                linewidth=1.0)
    handles.append(Line2D([], [], color='0.3', linewidth=1.0, label='fitted sum, per axis'))
    mean_fit = NoiseTerms(**{name: np.array([float(np.mean(getattr(result.fit, name)))])
                             for name in TERM_NAMES})
    total = mean_fit.adev(tau)[:, 0]
    units = term_units(result.sensor)
    lines = [f'{"":3}{"fitted, axis mean":>18}{"configured":>12}  unit']
    guides = []
    for name in TERM_NAMES:
        value = float(getattr(mean_fit, name)[0])
        wanted = getattr(configured, name, None) if configured is not None else None
        shown = '—' if wanted is None else _shown(wanted)
        lines.append(f'{TERM_SYMBOLS[name]:3}{value:>18.3g}{shown:>12}  {units[name]}')
        if value <= 0.0:
            continue
        guide = mean_fit.term_adev(name, tau)[:, 0]
        ax.plot(tau, guide, ':', color='0.45', linewidth=1.0)
        guides.append((name, tau, guide, guide / np.where(total > 0.0, total, 1.0)))
    if guides:
        handles.append(Line2D([], [], color='0.45', linestyle=':', linewidth=1.0,
                              label='one fitted term (slope guide)'))
    if configured is not None and np.any(np.asarray(configured.bias_stability) > 0.0):
        lines.append(f'Gauss–Markov σ {_shown(configured.bias_stability)} '
                     f'{unit_of(result.sensor, "bias_stability")}, '
                     f'T_c {_shown(configured.bias_correlation_time)} s (in the dashed curve)')
    if configured is not None:
        handles.append(ax.plot(tau, configured.adev(tau), '--', color='black', linewidth=1.2,
                               label='configured')[0])
    strip.text(0.0, 1.0, '\n'.join(lines), fontsize=8, family='monospace',
               verticalalignment='top', transform=strip.transAxes)
    strip.legend(handles=handles, loc='upper right', fontsize=8, borderaxespad=0.0)
    low = float(np.min(result.adev[result.adev > 0.0])) if np.any(result.adev > 0.0) else 1.0
    high = float(np.max(result.adev)) if np.any(result.adev > 0.0) else 1.0
    ax.set_xscale('log')
    ax.set_ylim(low / 3.0, high * 3.0)  # before the log scale, which then autoscales nothing
    ax.set_yscale('log')
    ax.set_xlabel('τ (s)')
    ax.set_ylabel(f'Allan deviation σ(τ) ({unit})')
    ax.grid(True, which='both', linewidth=0.3)
    ax.set_title(title or f'{result.sensor}: overlapping Allan deviation, '
                 f'{result.samples} samples at Δt = {result.dt:g} s', fontsize=11, wrap=True)
    _place_slope_labels(figure, ax, guides)
    return figure


def plot_allan(result: AllanResult, path: str | Path,
               configured: Optional[ConfiguredNoise] = None, title: str = '',
               axis_names: Sequence[str] = ('x', 'y', 'z')) -> Path:
    """Write the log–log Allan plot of ``allan_figure`` to ``path`` (PNG); return the path."""
    figure = allan_figure(result, configured, title, axis_names)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=DPI)
    return out

"""
Aceinna gnss-ins-sim's IMU error dictionary (``imu_model.IMU(accuracy=imu_err)``).

Written as Python (``imu_err = {'gyro_b': np.array([...]), …}``, as its README does) or as a
YAML/JSON mapping of the same keys. Units and meaning (gnss_ins_sim/sim/imu_model.py,
pathgen/pathgen.py): ``gyro_b`` constant bias, °/h; ``gyro_arw`` angle random walk, °/√h
(white noise, per sample arw/√Δt); ``gyro_b_stability`` σ of a first-order Gauss–Markov bias
from 0, °/h, of correlation time ``gyro_b_corr`` s (its code steps it with φ = 1 − Δt/T); with
``gyro_b_corr`` infinite (its default) the code adds ``gyro_b_stability`` as white noise per
sample instead; ``accel_b`` m/s², ``accel_vrw`` m/s/√h, ``accel_b_stability`` m/s² and
``accel_b_corr`` s alike; ``mag_std`` µT per sample, ``mag_hi`` µT and ``mag_si`` (mag =
si·(field + hi) + noise). A per-sample σ needs the sample rate, which the dictionary does not
hold: give gnss-ins-sim's ``fs`` beside it (a number, or its Sim list [IMU, GPS, mag] Hz).
"""
from __future__ import annotations

import ast
import math
from typing import Any, Dict, List, Mapping, Optional, Tuple

import numpy as np
from qref_ros.imu.dialects.base import (config_of, Document, inverse, list_not_held,
                                        per_axis, Reading, text, three, walk_as_markov,
                                        WALK_AS_MARKOV_S, Where, Written)
from qref_ros.imu.error_config import ImuErrorConfig, SensorTermConfig

NAME = 'gnss-ins-sim'
READING = ('N = gyro_arw·π/180/60, accel_vrw/60; bias = gyro_b·π/180/3600, accel_b',
           'bias_stability = *_b_stability (a Gauss–Markov σ from 0) with *_b_corr; *_b_corr '
           'inf: white noise of *_b_stability per sample at fs',
           'magnetometer: N = mag_std·1e-6/√fs, bias = mag_hi·1e-6, (I + M) = mag_si')
"""How the reader maps the dialect onto the model (stated by qref imu show)."""
TITLE = 'gnss-ins-sim IMU error dictionary'
DEG = math.pi / 180.0
REQUIRED = ('gyro_b', 'gyro_b_stability', 'gyro_arw', 'accel_b', 'accel_b_stability',
            'accel_vrw')
"""The keys imu_model.IMU requires of a dictionary."""
OPTIONAL = ('gyro_b_corr', 'accel_b_corr', 'mag_std', 'mag_si', 'mag_hi')
KEYS = REQUIRED + OPTIONAL
UNITS = {'gyro_b': '°/h', 'gyro_arw': '°/√h', 'gyro_b_stability': '°/h', 'gyro_b_corr': 's',
         'accel_b': 'm/s²', 'accel_vrw': 'm/s/√h', 'accel_b_stability': 'm/s²',
         'accel_b_corr': 's', 'mag_std': 'µT', 'mag_hi': 'µT', 'mag_si': 'dimensionless'}
SCALES = {'gyro': (DEG / 3600.0, DEG / 60.0), 'accel': (1.0, 1.0 / 60.0)}
"""(bias and bias-stability unit, random-walk unit) → SI."""
RATE = 'fs'


# --- the Python form -----------------------------------------------------------------------

class _Evaluator:
    """Literal values of a Python file: numbers, lists, np.array, inf, and + − × ÷ of them."""

    def __init__(self, where: Where) -> None:
        self.where = where

    def __call__(self, node: ast.AST, key: str) -> Any:
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) \
                and not isinstance(node.value, bool):
            return float(node.value)
        if isinstance(node, (ast.List, ast.Tuple)):
            return [self(item, key) for item in node.elts]
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            inner = self(node.operand, key)
            return _apply(lambda v: -v if isinstance(node.op, ast.USub) else v, inner)
        arithmetic = (ast.Mult, ast.Div, ast.Add, ast.Sub)
        if isinstance(node, ast.BinOp) and isinstance(node.op, arithmetic):
            return _binary(node.op, self(node.left, key), self(node.right, key))
        if isinstance(node, ast.Call) and _dotted(node.func) in ('np.array', 'numpy.array',
                                                                 'float') and len(node.args) == 1:
            if _dotted(node.func) == 'float':
                arg = node.args[0]
                if isinstance(arg, ast.Constant) and str(arg.value).lower() in ('inf', '+inf'):
                    return math.inf
            else:
                return self(node.args[0], key)
        if isinstance(node, ast.Call) and _dotted(node.func) in ('np.eye', 'numpy.eye') \
                and len(node.args) == 1 and isinstance(node.args[0], ast.Constant) \
                and node.args[0].value == 3:
            return np.eye(3).tolist()
        if _dotted(node) in ('np.inf', 'numpy.inf', 'math.inf'):
            return math.inf
        raise self.where.refuse(key, ast.unparse(node), 'must be a literal value: numbers, '
                                'lists, np.array([...]), np.inf, and + − × ÷ of them')


def _dotted(node: ast.AST) -> str:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return f'{_dotted(node.value)}.{node.attr}'
    return ''


def _apply(f: Any, value: Any) -> Any:
    return [_apply(f, v) for v in value] if isinstance(value, list) else f(value)


def _binary(op: ast.operator, a: Any, b: Any) -> Any:
    if isinstance(a, list) or isinstance(b, list):
        left = a if isinstance(a, list) else [a] * len(b)
        right = b if isinstance(b, list) else [b] * len(a)
        return [_binary(op, x, y) for x, y in zip(left, right)]
    if isinstance(op, ast.Mult):
        return a * b
    if isinstance(op, ast.Div):
        return a / b
    return a + b if isinstance(op, ast.Add) else a - b


def python_assignments(text_: str) -> Optional[Dict[str, ast.AST]]:
    """
    Return the top-level ``name = value`` of a Python text, None when it is not Python.

    A text counts as Python only with a dictionary of string keys, so that YAML (whose
    ``key: value`` can parse as Python annotations) is not taken for Python.
    """
    try:
        tree = ast.parse(text_)
    except (SyntaxError, ValueError):
        return None
    out: Dict[str, ast.AST] = {}
    for statement in tree.body:
        if isinstance(statement, ast.Assign) and len(statement.targets) == 1 \
                and isinstance(statement.targets[0], ast.Name):
            out[statement.targets[0].id] = statement.value
        elif isinstance(statement, ast.Expr) and isinstance(statement.value, ast.Dict):
            out[''] = statement.value
    dicts = [v for v in out.values() if isinstance(v, ast.Dict) and v.keys and all(
        isinstance(k, ast.Constant) and isinstance(k.value, str) for k in v.keys)]
    return out if dicts else None


def _from_python(where: Where, assignments: Mapping[str, ast.AST]) -> Dict[str, Any]:
    """Return the error dictionary (the one with gyroscope keys) and ``fs``, evaluated."""
    evaluate = _Evaluator(where)
    found = [(name, node) for name, node in assignments.items() if isinstance(node, ast.Dict)
             and any(isinstance(k, ast.Constant) and k.value in KEYS for k in node.keys)]
    if len(found) != 1:
        names = ', '.join(name or '(expression)' for name, _ in found) or 'none'
        raise where.refuse('imu_err', rule=f'one dictionary of gnss-ins-sim error keys per file '
                           f'(found: {names})')
    name, node = found[0]
    data: Dict[str, Any] = {}
    for k, v in zip(node.keys, node.values):  # type: ignore[attr-defined]
        data[k.value] = evaluate(v, f'{name}[{k.value!r}]')
    if RATE in assignments:
        data[RATE] = evaluate(assignments[RATE], RATE)
    return data


# --- reading -------------------------------------------------------------------------------

def looks_like(document: Document) -> bool:
    """Tell whether the file is a Python error dictionary, or a mapping of its keys."""
    if document.kind == 'python':
        return True
    data = document.data
    return (document.kind == 'yaml' and isinstance(data, Mapping)
            and any(key in data for key in REQUIRED))


def read(document: Document) -> Reading:
    """Return the model of the dictionary (and ``fs`` when a per-sample σ needs it)."""
    where = Where(document, TITLE)
    data = (_from_python(where, document.data) if document.kind == 'python'
            else document.data)
    if not isinstance(data, Mapping):
        raise where.refuse('file', rule='must be a mapping of ' + ', '.join(KEYS))
    for key in data:
        if key not in KEYS and key != RATE:
            raise where.refuse(str(key), rule=f'not a {TITLE} key (its keys: '
                               + ', '.join(KEYS + (RATE,)) + ')')
    for key in REQUIRED:
        if key not in data:
            raise where.refuse(key, rule='must be given (imu_model.IMU requires '
                               + ', '.join(REQUIRED) + ')')
    rates = _rates(where, data.get(RATE))
    sections: Dict[str, Dict[str, Any]] = {}
    names: Dict[str, Dict[str, str]] = {}
    for sensor, word in (('gyroscope', 'gyro'), ('accelerometer', 'accel')):
        sections[sensor], names[sensor] = _term(where, data, word, rates[0])
    sections['magnetometer'], names['magnetometer'] = _magnetometer(where, data, rates[2])
    return Reading(config_of(where, sections, names), NAME, rates[0])


def _vector(where: Where, data: Mapping[str, Any], key: str, size: int = 3,
            infinite: bool = False, low: Optional[float] = 0.0) -> List[float]:
    raw = data[key]
    items = raw if isinstance(raw, (list, tuple)) else [raw]
    ok = len(items) in (1, size) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool)
        and (math.isfinite(v) or (infinite and v == math.inf))
        and (low is None or v >= low) for v in items)
    if not ok:
        extra = ' (inf: no correlation)' if infinite else ''
        sign = '' if low is None else f' >= {low:g}'
        raise where.refuse(key, raw, f'must be 1 or {size} numbers{sign}{extra} '
                           f'({UNITS.get(key, "SI")})')
    values = [float(v) for v in items]
    return values * size if len(values) == 1 else values


def _rates(where: Where,
           raw: Any) -> Tuple[Optional[float], Optional[float], Optional[float]]:
    """Read ``fs``: one rate (IMU and magnetometer), or Sim's list [IMU, GPS, magnetometer]."""
    if raw is None:
        return None, None, None
    items = raw if isinstance(raw, (list, tuple)) else [raw]
    if len(items) not in (1, 3) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            and v > 0.0 for v in [items[0], items[-1]]):
        raise where.refuse(RATE, raw, 'must be a sample rate > 0 (Hz), or [IMU, GPS, '
                           'magnetometer] rates as Sim takes them')
    return float(items[0]), None, float(items[-1])


def _term(where: Where, data: Mapping[str, Any], word: str,
          rate: Optional[float]) -> Tuple[Dict[str, Any], Dict[str, str]]:
    bias_unit, walk_unit = SCALES[word]
    bias = [v * bias_unit for v in _vector(where, data, f'{word}_b', low=None)]
    walk_key = f'{word}_arw' if word == 'gyro' else f'{word}_vrw'
    density = [v * walk_unit for v in _vector(where, data, walk_key)]
    stability = [v * bias_unit for v in _vector(where, data, f'{word}_b_stability')]
    corr_key = f'{word}_b_corr'
    correlation = (_vector(where, data, corr_key, infinite=True) if corr_key in data
                   else [math.inf] * 3)
    sigma, times = [0.0] * 3, [0.0] * 3
    for i in range(3):
        if stability[i] == 0.0:
            continue
        if correlation[i] == math.inf:  # pathgen.bias_drift: white noise per sample then
            if rate is None:
                raise where.refuse(corr_key if corr_key in data else f'{word}_b_stability',
                                   data.get(corr_key, data[f'{word}_b_stability']),
                                   f'with {corr_key} infinite (its default) gnss-ins-sim adds '
                                   f'{word}_b_stability as white noise per sample: give its '
                                   f'sample rate as {RATE} (Hz), or a finite {corr_key}')
            density[i] = math.hypot(density[i], stability[i] / math.sqrt(rate))
        elif correlation[i] <= 0.0:
            raise where.refuse(corr_key, data[corr_key], 'must be > 0 s (or inf)')
        else:
            sigma[i], times[i] = stability[i], correlation[i]
    term: Dict[str, Any] = {'bias': tuple(bias), 'noise_density': per_axis(density)}
    if any(sigma):
        term.update(bias_stability=per_axis(sigma), bias_correlation_time=per_axis(times),
                    gauss_markov_start='zero')
    walk = f'{word}_arw' if word == 'gyro' else f'{word}_vrw'
    names = {'bias': f'{word}_b', 'noise_density': walk,
             'bias_stability': f'{word}_b_stability', 'bias_correlation_time': corr_key}
    return term, names


def _magnetometer(where: Where, data: Mapping[str, Any],
                  rate: Optional[float]) -> Tuple[Dict[str, Any], Dict[str, str]]:
    term: Dict[str, Any] = {}
    if 'mag_hi' in data:
        term['bias'] = tuple(v * 1e-6 for v in _vector(where, data, 'mag_hi', low=None))
    if 'mag_si' in data:
        rows = data['mag_si']
        flat = (sum((list(r) for r in rows), []) if isinstance(rows, (list, tuple))
                and all(isinstance(r, (list, tuple)) for r in rows) else None)
        values = _vector(where, {'mag_si': flat}, 'mag_si', 9, low=None) \
            if flat is not None and len(flat) == 9 else None
        if values is None:
            raise where.refuse('mag_si', rows, 'must be a 3×3 matrix (soft iron)')
        term['scale_misalignment'] = tuple((np.reshape(values, (3, 3)) - np.eye(3)).ravel())
    if 'mag_std' in data:
        std = [v * 1e-6 for v in _vector(where, data, 'mag_std')]  # T per sample
        if any(std):
            if rate is None:
                raise where.refuse('mag_std', data['mag_std'], 'is a σ per sample at the '
                                   f'magnetometer rate: give the rates as {RATE} (Hz)')
            term['noise_density'] = per_axis([v / math.sqrt(rate) for v in std])  # T/√Hz
    names = {'bias': 'mag_hi', 'scale_misalignment': 'mag_si', 'noise_density': 'mag_std'}
    return term, names


# --- writing -------------------------------------------------------------------------------

def write(config: ImuErrorConfig, rate_hz: Optional[float]) -> Written:
    """``imu_err = {...}`` in Python, as gnss-ins-sim's README writes it; ``fs`` when needed."""
    written = Written()
    lines = ['import numpy as np', '']
    mag = config.magnetometer
    needs_rate = mag.on('noise_density')
    if needs_rate:
        lines.append(f'fs = [{text(rate_hz)}, 0.0, {text(rate_hz)}]  # Hz: IMU, GPS (unused '
                     'here), magnetometer, as Sim takes them')
    lines.append('imu_err = {')
    held = {'bias', 'noise_density', 'bias_stability', 'bias_correlation_time', 'random_walk'}
    for sensor, word in (('gyroscope', 'gyro'), ('accelerometer', 'accel')):
        term: SensorTermConfig = getattr(config, sensor)
        bias_unit, walk_unit = SCALES[word]
        walk_key = 'gyro_arw' if word == 'gyro' else 'accel_vrw'
        sigma, correlation = three(term.bias_stability), three(term.bias_correlation_time)
        walk = walk_as_markov(sensor, term, written, 'gnss-ins-sim')
        if walk is not None:  # its bias drift from 0, of driving density K
            sigma = [k * math.sqrt(WALK_AS_MARKOV_S / 2.0) for k in three(walk)]
            correlation = [WALK_AS_MARKOV_S] * 3
        entries = {
            f'{word}_b': [_back(v, bias_unit) for v in term.bias],
            walk_key: [_back(v, walk_unit) for v in three(term.noise_density)],
            f'{word}_b_stability': [_back(v, bias_unit) for v in sigma],
            f'{word}_b_corr': [t if s > 0.0 else math.inf for s, t in zip(sigma, correlation)],
        }
        if term.on('bias_stability') and term.gauss_markov_start != 'zero':
            written.not_held.append(f'{sensor} Gauss–Markov start {term.gauss_markov_start}: '
                                    'gnss-ins-sim starts its bias drift at 0')
        for key, values in entries.items():
            shown_values = ', '.join('np.inf' if v == math.inf else text(v) for v in values)
            lines.append(f"    '{key}': np.array([{shown_values}]),  # {UNITS[key]}")
    if not mag.is_ideal:
        hard = ', '.join(text(_back(v, 1e-6)) for v in mag.bias)
        lines.append(f"    'mag_hi': np.array([{hard}]),  # µT")
        soft = np.eye(3) + np.reshape(mag.scale_misalignment, (3, 3))
        rows = ', '.join('[' + ', '.join(text(v) for v in row) + ']' for row in soft)
        lines.append(f"    'mag_si': np.array([{rows}]),")
        root = math.sqrt(rate_hz) if needs_rate else 1.0
        std = [inverse(v, lambda u: u * 1e-6 / root, v * root / 1e-6) if v else 0.0
               for v in three(mag.noise_density)] if needs_rate else [0.0] * 3
        lines.append(f"    'mag_std': np.array([{', '.join(text(v) for v in std)}]),  # µT")
    lines.append('}')
    list_not_held(config, written, 'gnss-ins-sim',
                  {'gyroscope': held, 'accelerometer': held,
                   'magnetometer': {'bias', 'scale_misalignment', 'noise_density'}})
    written.conversions += [
        'gyro_arw = N·60·180/π (°/√h), gyro_b and gyro_b_stability in °/h (×3600·180/π); '
        'accel_vrw = N·60 (m/s/√h)',
        '*_b_stability = σ of the Gauss–Markov bias (gnss-ins-sim\'s "bias instability" is '
        'that σ, stepped with φ = 1 − Δt/T); *_b_corr inf where there is none']
    if needs_rate:
        written.conversions.append(f'mag_std = N·√fs·1e6: a σ per sample at {text(rate_hz)} Hz')
    written.text = '\n'.join(lines) + '\n'
    return written


def _back(value: float, scale: float) -> float:
    """Return the dialect's number whose reading (× scale) is ``value`` exactly."""
    return inverse(value, lambda v: v * scale, value / scale) if value else 0.0

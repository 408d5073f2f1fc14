"""
What every IMU description dialect shares: the parsed file, its refusals, values, conversions.

A reader gets a ``Document`` (the file parsed as YAML, XML or a Python dictionary) and returns
a ``Reading``; a writer gets the model and returns ``Written`` text in the dialect, with the
conversions it made and what the dialect cannot hold, as the comment lines ``qref imu show``
prints. Every problem is one ``Refusal`` naming the file, the dialect, the key and the rule.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
import math
from pathlib import Path
from typing import Any, Callable, List, Mapping, Optional, Sequence, Tuple

import numpy as np
from numpy.typing import NDArray
from qref_ros.checks import NO_VALUE, Refusal
from qref_ros.core.ideal_imu import DEFAULT_MAGNETIC_FIELD
from qref_ros.imu.error_config import (checked_term, ImuErrorConfig, RULE_KEYS, sensor_keys,
                                       SENSORS, SensorTermConfig, unit_of)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Document:
    """A description file as parsed: ``kind`` 'yaml', 'xml' or 'python', and its data."""

    path: Path
    kind: str
    data: Any
    """The YAML document, the XML root element, or the Python file's assignments."""
    opencv_header: bool = False
    """The file began with OpenCV's ``%YAML:1.0`` line (stripped before parsing)."""


@dataclass(frozen=True)
class Reading:
    """The model a file describes, with the file's own sample rate when it names one."""

    config: ImuErrorConfig
    dialect: str
    rate_hz: Optional[float] = None


@dataclass
class Written:
    """A model written in a dialect: the text, the conversions made, what was not held."""

    text: str = ''
    conversions: List[str] = field(default_factory=list)
    not_held: List[str] = field(default_factory=list)
    first_line: str = ''
    """A line that must open the file, before any comment (OpenCV's ``%YAML:1.0``)."""

    def with_comments(self, comments: Sequence[str]) -> str:
        """Return the file: its first line, the comment lines, then the text."""
        head = [self.first_line] if self.first_line else []
        return '\n'.join(head + list(comments)) + '\n' + self.text


class Where:
    """The file and the dialect a reader is in: it makes the refusals of both."""

    def __init__(self, document: Document, title: str) -> None:
        self.document, self.title = document, title

    @property
    def source(self) -> str:
        """``imu = 'path' (dialect)``: how a refusal says where it is."""
        return f'imu = {str(self.document.path)!r} ({self.title})'

    def refuse(self, key: str, value: Any = NO_VALUE, rule: str = '') -> Refusal:
        """Return the one-line refusal of ``key`` (its value, when given) in this file."""
        return Refusal(key, value, rule, source=self.source)

    def within(self, refused: Refusal) -> Refusal:
        """Return a model-level refusal said of this file."""
        return refused.within(self.source)


# --- values as the dialects write them -----------------------------------------------------

def number(where: Where, key: str, value: Any, unit: str, low: Optional[float] = 0.0,
           positive: bool = False) -> float:
    """Check and return a finite number: >= ``low``, or > 0 when ``positive``; not a bool."""
    result = _finite(value)
    sign = ' > 0' if positive else ('' if low is None else f' >= {low:g}')
    if result is None or (positive and result <= 0.0) or (
            not positive and low is not None and result < low):
        raise where.refuse(key, value, f'must be a finite number{sign} ({unit})')
    return result


def _finite(value: Any) -> Optional[float]:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        return None
    result = float(value)
    return result if math.isfinite(result) else None


def axes_values(where: Where, key: str, value: Any, unit: str, size: int = 3,
                low: Optional[float] = 0.0, allow_one: bool = True) -> Tuple[float, ...]:
    """``size`` finite numbers (>= ``low``), or one for all when ``allow_one``."""
    items = value if isinstance(value, (list, tuple)) else ([value] if allow_one else None)
    numbers = [_finite(v) for v in items] if items is not None else None
    sizes = f'1 or {size}' if allow_one else f'{size}'
    sign = '' if low is None else f' >= {low:g}'
    if (numbers is None or len(numbers) not in ((1, size) if allow_one else (size,))
            or any(v is None or (low is not None and v < low) for v in numbers)):
        raise where.refuse(key, value, f'must be {sizes} finite numbers{sign} ({unit})')
    return tuple(numbers) * (size if len(numbers) == 1 else 1)


def matrix(where: Where, key: str, value: Any, rows: int, cols: int) -> FloatArray:
    """Return a rows × cols matrix written as a list of rows (Kalibr, OpenVINS)."""
    ok = (isinstance(value, (list, tuple)) and len(value) == rows
          and all(isinstance(r, (list, tuple)) and len(r) == cols for r in value))
    numbers = [[_finite(v) for v in r] for r in value] if ok else None
    if numbers is None or any(v is None for r in numbers for v in r):
        raise where.refuse(key, value, f'must be a {rows}×{cols} matrix: {rows} rows of '
                           f'{cols} finite numbers')
    return np.array(numbers, dtype=float)


def mapping(where: Where, key: str, value: Any, what: str) -> Mapping[str, Any]:
    """Check that a YAML section is a mapping, and return it."""
    if not isinstance(value, Mapping):
        raise where.refuse(key, value, f'must be a mapping ({what})')
    return value


def only_keys(where: Where, section: Mapping[str, Any], known: Sequence[str],
              prefix: str = '', extra: Sequence[str] = ()) -> None:
    """Refuse the first key of ``section`` that is neither known nor an accepted extra."""
    for key in section:
        if key not in known and key not in extra:
            allowed = ', '.join(list(known) + list(extra))
            raise where.refuse(f'{prefix}{key}', rule=f'not a {where.title} key '
                               f'(its keys: {allowed})')


def config_of(where: Where, sections: Mapping[str, Mapping[str, Any]],
              names: Mapping[str, Mapping[str, str]], seed: int = 0) -> ImuErrorConfig:
    """
    Return the model of per-sensor values, checked as a whole; a refusal names the dialect's key.

    ``names[sensor][key]`` is the dialect's spelling of the model's ``key``.
    """
    terms = {}
    for sensor in SENSORS:
        values = {k: (tuple(v) if isinstance(v, (list, tuple, np.ndarray)) else v)
                  for k, v in sections.get(sensor, {}).items()}
        try:
            terms[sensor] = checked_term(sensor, SensorTermConfig(**values),
                                         names.get(sensor, {}))
        except Refusal as refused:
            raise where.within(refused) from None
    return ImuErrorConfig(seed=seed, **terms)


def per_axis(value: Any) -> Any:
    """Three equal values as one; else a tuple (the model's normal form)."""
    items = list(value) if isinstance(value, (list, tuple, np.ndarray)) else [value]
    floats = [float(v) for v in items]
    return floats[0] if all(v == floats[0] for v in floats) else tuple(floats)


def three(value: Any) -> List[float]:
    """Any model term as three per-axis floats."""
    if isinstance(value, (list, tuple, np.ndarray)):
        return [float(v) for v in value]
    return [float(value)] * 3


def each(value: Any, convert: Callable[[float], float]) -> Any:
    """``convert`` applied per axis, keeping one value one value."""
    if isinstance(value, (list, tuple, np.ndarray)):
        return per_axis([convert(float(v)) for v in value])
    return convert(float(value))


# --- exact inverses and the printed form ---------------------------------------------------

def inverse(target: float, forward: Callable[[float], float], guess: float) -> float:
    """
    Return the float x nearest ``guess`` with forward(x) == target exactly, within 16 ulps.

    A writer prints x (repr, the shortest exact decimal), so its reader's forward(x) gives
    back the model's value to the last bit; ``guess`` itself when no such x is that near.
    """
    if target == 0.0 or not math.isfinite(guess):
        return guess
    up, down = guess, guess
    for _ in range(17):
        for candidate in (up, down):
            if forward(candidate) == target:
                return candidate
        up, down = math.nextafter(up, math.inf), math.nextafter(down, -math.inf)
    return guess


def text(value: Any) -> str:
    """Return a number as written: repr of the float (exact), an int as an int."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return repr(float(value))


def numbers_text(values: Sequence[Any]) -> str:
    """Return ``[a, b, c]`` with every number exact."""
    return '[' + ', '.join(text(v) for v in values) + ']'


def shown(value: Any) -> str:
    """Return a model term as a comment shows it: one number or the per-axis list, 4 digits."""
    if isinstance(value, (list, tuple, np.ndarray)):
        return '[' + ', '.join(f'{float(v):.4g}' for v in value) + ']'
    return f'{float(value):.4g}'


def largest(value: Any) -> float:
    """Return the largest per-axis value: what a dialect of one value per sensor is given."""
    return max(three(value))


# --- conversions stated once ---------------------------------------------------------------

FLAT_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)
"""The flat Allan floor of a bias instability B is FLAT_FACTOR·B = 0.664·B (IEEE Std 952)."""


@lru_cache(maxsize=None)
def gauss_markov_peak() -> Tuple[float, float]:
    """
    (peak of σ_GM(τ)/σ, its τ/T_c) of a first-order Gauss–Markov bias: 0.6174 at 1.893.

    Computed from imu.allan.gauss_markov_adev on a grid of step 1e-5 around the peak (so the
    peak value is exact to ~1e-11); imported here, not at load, as it brings allantools.
    """
    from qref_ros.imu.allan import gauss_markov_adev

    x = np.linspace(1.5, 2.3, 80001)
    curve = gauss_markov_adev(x, 1.0, 1.0)
    i = int(np.argmax(curve))
    return float(curve[i]), float(x[i])


def instability_of(sigma: float) -> float:
    """
    Return the bias instability B of a Gauss–Markov σ: B = 0.9294·σ.

    B's flat Allan floor 0.664·B equals the Gauss–Markov hump's peak 0.6174·σ
    (docs/imu-errors.md, section 8, "What the numbers mean").
    """
    return sigma * gauss_markov_peak()[0] / FLAT_FACTOR


def markov_note(sensor: str, term: SensorTermConfig, unit: str) -> str:
    """How a Gauss–Markov bias reads as a bias-instability figure (for a comment)."""
    sigma, correlation = term.bias_stability, term.bias_correlation_time
    peak, at = gauss_markov_peak()
    b = each(sigma, instability_of)
    return (f'{sensor} Gauss–Markov bias σ = {shown(sigma)} {unit}, T_c = {shown(correlation)} s'
            f': its Allan deviation peaks at {peak:.4f}σ at τ = {at:.3f}·T_c, as a bias '
            f'instability B = {peak / FLAT_FACTOR:.4f}σ = {shown(b)} {unit} '
            f'(the floor {FLAT_FACTOR:.3f}·B at that peak)')


def list_not_held(config: ImuErrorConfig, written: Written, tool: str,
                  held: Mapping[str, Any], markov_as_walk: bool = False,
                  holds_seed: bool = False) -> None:
    """
    Add to ``written.not_held`` every term of ``config`` that ``tool`` cannot hold.

    ``held[sensor]`` is the set of keys the dialect writes for that sensor; a sensor absent
    from ``held`` is not in the dialect at all. A Gauss–Markov bias is stated with its
    random-walk limit (``markov_as_walk``: the dialect was given that limit). The seed and a
    reference magnetic field other than the default are named too (no dialect but qref's and
    IMU-Simulator's holds a seed; none holds the field).
    """
    if config.seed and not holds_seed:
        written.not_held.append(f"seed {config.seed}: {tool} holds none (qref's --seed sets "
                                'it)')
    if tuple(config.magnetic_field) != tuple(DEFAULT_MAGNETIC_FIELD):
        written.not_held.append(f'magnetic_field {shown(config.magnetic_field)} T: the '
                                "reference field is the emulator's, not the sensor's")
    for sensor in SENSORS:
        term: SensorTermConfig = getattr(config, sensor)
        if sensor not in held:
            if not term.is_ideal:
                written.not_held.append(f'{sensor}: {tool} describes none (its terms: '
                                        + ', '.join(k for k in sensor_keys(sensor)
                                                    if k not in RULE_KEYS and term.on(k))
                                        + ')')
            continue
        for key in sensor_keys(sensor):
            if key in held[sensor] or key in RULE_KEYS or not term.on(key):
                continue
            if key == 'bias_correlation_time' and 'bias_stability' not in held[sensor]:
                continue
            if key == 'bias_stability':
                limit = (f'a random walk of K = σ·√(2/T_c) = {shown(_walk_limit(term))} '
                         f'{unit_of(sensor, "random_walk")} for τ ≪ T_c')
                written.not_held.append(
                    f'{sensor} Gauss–Markov bias σ = {shown(term.bias_stability)} '
                    f'{unit_of(sensor, key)}, T_c = {shown(term.bias_correlation_time)} s: '
                    + (f'written as {limit}; its bound beyond T_c is not held' if markov_as_walk
                       else f'{tool} has none (it is {limit})'))
                continue
            rounding = '' if key != 'resolution' else (
                ' (each sample rounded)' if term.round_each_sample else ' (remainder carried)')
            written.not_held.append(f'{sensor} {key} = {shown(getattr(term, key))} '
                                    f'{unit_of(sensor, key)}{rounding}')


def _walk_limit(term: SensorTermConfig) -> Any:
    """K = σ·√(2/T_c) per axis: the random walk a Gauss–Markov bias is for τ ≪ T_c."""
    sigma, correlation = term.axes('bias_stability'), term.axes('bias_correlation_time')
    safe = np.where(correlation > 0.0, correlation, 1.0)
    return per_axis(np.where(correlation > 0.0, sigma * np.sqrt(2.0 / safe), 0.0))


def model_notes(config: ImuErrorConfig, rate_hz: Optional[float]) -> List[str]:
    """
    Return the model's figures in the other readings users meet.

    Per sample at ``rate_hz`` (N·√rate, K/√rate per step), a Gauss–Markov bias as a
    bias-instability figure, and a per-run draw as the uniform interval ±√3·σ of the same σ.
    """
    notes = []
    for sensor in SENSORS:
        term: SensorTermConfig = getattr(config, sensor)
        if term.is_ideal:
            continue
        unit = unit_of(sensor, 'bias')
        if rate_hz:
            if term.on('noise_density'):
                notes.append(f'{sensor} white noise per sample at {text(rate_hz)} Hz: N·√rate = '
                             f'{shown(each(term.noise_density, lambda v: v * rate_hz ** 0.5))} '
                             f'{unit} (N = {shown(term.noise_density)} '
                             f'{unit_of(sensor, "noise_density")})')
            if term.on('random_walk'):
                notes.append(f'{sensor} bias random walk per step at {text(rate_hz)} Hz: '
                             f'K/√rate = '
                             f'{shown(each(term.random_walk, lambda v: v / rate_hz ** 0.5))}'
                             f' {unit} (K = {shown(term.random_walk)} '
                             f'{unit_of(sensor, "random_walk")})')
        if term.on('bias_stability'):
            notes.append(markov_note(sensor, term, unit))
        for key in ('turn_on_bias_sigma', 'scale_factor_sigma', 'misalignment_sigma',
                    'non_orthogonality_sigma'):
            if term.on(key):
                notes.append(f'{sensor} {key} σ = {shown(getattr(term, key))} '
                             f'{unit_of(sensor, key)}: a uniform draw in '
                             f'±{shown(each(getattr(term, key), lambda v: v * 3 ** 0.5))} '
                             'has this σ (interval = √3·σ)')
    return notes


WALK_AS_MARKOV_S = 1.0e6
"""T_c given a random walk by a dialect whose only wandering bias is Gauss–Markov from zero."""


def walk_as_markov(sensor: str, term: SensorTermConfig, written: Written, tool: str) -> Any:
    """
    Return K per axis to write as a Gauss–Markov driving density with T_c = 10⁶ s, or None.

    A Gauss–Markov bias of driving density K started at 0 is the random walk K to t/(2·T_c)
    in σ (0.18 % over an hour at 10⁶ s), for a dialect with no random walk of its own
    (Gazebo, rotors, gnss-ins-sim); None when the model has no walk, or a Gauss–Markov bias
    already (the dialect holds one: the walk is then not held).
    """
    if not term.on('random_walk'):
        return None
    if term.on('bias_stability'):
        written.not_held.append(f'{sensor} random_walk K = {shown(term.random_walk)} '
                                f'{unit_of(sensor, "random_walk")} beside a Gauss–Markov bias: '
                                f'{tool} has one wandering bias')
        return None
    written.conversions.append(
        f'{sensor} random_walk K = {shown(term.random_walk)} {unit_of(sensor, "random_walk")} '
        f"written as {tool}'s Gauss–Markov bias of driving density K from 0 with T_c = "
        f'{WALK_AS_MARKOV_S:g} s: the same random walk to t/(2·T_c) in σ')
    return term.random_walk

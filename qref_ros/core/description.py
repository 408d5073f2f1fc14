"""
What produced a stream or a bag: the model, the time grid, the sensor's errors, the algorithm.

The emulator publishes it (JSON in std_msgs/String, latched, on ``emulator/description``); the
evaluator takes the model from it to compute the exact truth at any stamp; every bag carries it
in ``metadata.yaml`` ``custom_data`` and in an MCAP metadata record, so a dataset describes
itself and ``qref record --reproduce`` can regenerate it.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
import json
from typing import Any, Dict, List, Mapping, Optional

from qref_ros.core.kinematics import check_lever_arm, NO_LEVER_ARM
from qref_ros.core.models import make_model, model_entry, ReferenceModel
from qref_ros.core.timegrid import tact_ns

KEY = 'qref_ros'
"""The custom_data / MCAP metadata key under which a bag stores its description (JSON)."""
OUTCOME_KEY = 'qref_ros_outcome'
"""The key of the bag's outcome (RunOutcome, JSON): what was written and why it ended."""
INCREMENT_TOPIC = '/imu/delta_angle'
"""The topic whose messages are the tacts a bag holds (RunOutcome.tacts)."""
ENDINGS = ('completed', 'interrupted', 'stopped', 'disk full', 'write failed', 'cut, repaired')
"""Why a recording ended: its planned span written; stopped early by a signal; an unbounded
run stopped; the disk (quota, file size limit) full; another write error; cut (the writer
killed) and rebuilt by bag-repair."""


@dataclass(frozen=True)
class RunDescription:
    """The inputs that determine every number of a run."""

    model: str
    params: Dict[str, float]
    dt: float
    """Tact Δt, s."""
    start_ns: int
    """Stamp of tact 0, integer ns."""
    duration: float
    """Model time published, s (0 = unbounded)."""
    gravity: float = 9.80665
    sensor_frame: str = 'imu_link'
    reference_frame: str = 'odom'
    imu_errors: Optional[Dict[str, Any]] = None
    """The IMU error model (imu.sensor_errors.ImuErrorConfig.to_mapping), None: ideal."""
    timing: Optional[Dict[str, Any]] = None
    """The timing faults with their seed (imu.timing.TimingConfig.to_mapping), None: none;
    left out of the JSON when None."""
    lever_arm: List[float] = field(default_factory=lambda: list(NO_LEVER_ARM))
    """Where the IMU sits from the rotation centre, body axes, m (a description without it:
    at the centre)."""
    algorithm: Optional[str] = None
    normalize: bool = False
    frame: str = 'inertial'
    """Error frame of the drift evaluation."""
    package_version: str = ''
    command_line: str = ''
    extra: Dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        model_entry(self.model)
        tact_ns(self.dt)
        object.__setattr__(self, 'lever_arm', list(check_lever_arm(self.lever_arm)))

    def reference_model(self) -> ReferenceModel:
        """Build the model itself."""
        return make_model(self.model, **self.params)

    def to_json(self) -> str:
        """One line of JSON (stable key order)."""
        values = asdict(self)
        if values['timing'] is None:
            del values['timing']
        return json.dumps(values, sort_keys=True, separators=(',', ':'))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> RunDescription:
        """Build from a decoded JSON object; ValueError naming what is wrong."""
        if not isinstance(values, Mapping):
            raise ValueError('a run description must be a JSON object')
        known = {f.name for f in fields(cls)}
        missing = [k for k in ('model', 'params', 'dt', 'start_ns', 'duration')
                   if k not in values]
        if missing:
            raise ValueError(f'the run description has no {missing[0]}')
        return cls(**{k: v for k, v in values.items() if k in known})

    @classmethod
    def from_json(cls, text: str) -> RunDescription:
        """Inverse of ``to_json``."""
        try:
            values = json.loads(text)
        except json.JSONDecodeError as error:
            raise ValueError(f'the run description is not JSON: {error.msg}') from None
        return cls.from_mapping(values)


@dataclass(frozen=True)
class RunOutcome:
    """What a recording wrote and why it ended (beside the RunDescription of what was planned)."""

    ended: str
    """One of ENDINGS."""
    tacts: int
    """Increments written: tacts 1 … ``tacts``, a span of ``tacts``·Δt of model time."""

    def __post_init__(self) -> None:
        if self.ended not in ENDINGS:
            raise ValueError(f'ended = {self.ended!r}: must be one of {", ".join(ENDINGS)}')

    def to_json(self) -> str:
        """One line of JSON (stable key order)."""
        return json.dumps(asdict(self), sort_keys=True, separators=(',', ':'))

    @classmethod
    def from_json(cls, text: str) -> RunOutcome:
        """Inverse of ``to_json``; ValueError naming what is wrong."""
        try:
            values = json.loads(text)
            return cls(str(values['ended']), int(values['tacts']))
        except (json.JSONDecodeError, KeyError, TypeError) as error:
            raise ValueError(f'the run outcome is not valid: {error}') from None


def outcome_of(description: RunDescription, tacts: int) -> RunOutcome:
    """Return the outcome of a recording that holds ``tacts`` of the run ``description`` plans."""
    if description.duration <= 0:
        return RunOutcome('stopped', tacts)
    planned = round(description.duration / description.dt)
    return RunOutcome('completed' if tacts >= planned else 'interrupted', tacts)

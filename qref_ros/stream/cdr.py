"""
Vectorised CDR of the pipeline's stamped messages, many per call, and their field table.

``MESSAGES`` is the one table of ROS field order: for each stamped type, the float64 fields
that follow its header, by name, as slices of one row. The encoder, the decoder, the
processors and qref_ros.ros.conversions all read it.

The encoding is what rmw_fastrtps writes (little-endian plain CDR, XCDR1): a 4-byte
encapsulation header ``00 01 00 00``, then the message with every primitive aligned to its size
counted from the end of that header. A ``std_msgs/Header`` is int32 sec, uint32 nanosec and the
frame_id string (uint32 length including the NUL, the bytes, NUL); with a fixed frame_id the
doubles that follow start at a fixed offset, so a batch is one numpy array of rows. Padding
bytes are written as zeros (Fast CDR leaves them uninitialised; readers ignore them).
Quaternions are taken and returned scalar first, as in the core, and stored (x, y, z, w).
"""
from __future__ import annotations

from dataclasses import dataclass
import functools
import struct
from typing import Dict, List, Mapping, Sequence, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from qref_ros.checks import Refusal
from qref_ros.core.timegrid import NS_PER_S, ROS_TIME_MAX_S

ENCAPSULATION = b'\x00\x01\x00\x00'
"""CDR_LE, options 0."""

INT32_MAX = ROS_TIME_MAX_S


@dataclass(frozen=True)
class MessageLayout:
    """The float64 fields after a stamped message's header (and any strings), in ROS order."""

    type_name: str
    fields: Tuple[Tuple[str, int], ...]
    """(field path, number of doubles); quaternion fields are (x, y, z, w) on the wire."""
    quaternions: Tuple[str, ...] = ()
    """Fields that hold a quaternion: decoded scalar first, encoded (x, y, z, w)."""

    @property
    def doubles(self) -> int:
        """Return the number of float64 values of one message."""
        return sum(width for _, width in self.fields)

    def slices(self) -> Dict[str, slice]:
        """Field path → its columns in a decoded row."""
        result: Dict[str, slice] = {}
        column = 0
        for name, width in self.fields:
            result[name] = slice(column, column + width)
            column += width
        return result

    def __getitem__(self, field: str) -> slice:
        """Columns of ``field`` in a decoded row."""
        return self.slices()[field]


COVARIANCE = 9
POSE = (('pose.position', 3), ('pose.orientation', 4))
MESSAGES: Mapping[str, MessageLayout] = {m.type_name: m for m in (
    MessageLayout('geometry_msgs/msg/Vector3Stamped', (('vector', 3),)),
    MessageLayout('geometry_msgs/msg/QuaternionStamped', (('quaternion', 4),), ('quaternion',)),
    MessageLayout('sensor_msgs/msg/Imu', (
        ('orientation', 4), ('orientation_covariance', COVARIANCE), ('angular_velocity', 3),
        ('angular_velocity_covariance', COVARIANCE), ('linear_acceleration', 3),
        ('linear_acceleration_covariance', COVARIANCE)), ('orientation',)),
    MessageLayout('sensor_msgs/msg/MagneticField', (
        ('magnetic_field', 3), ('magnetic_field_covariance', COVARIANCE))),
    MessageLayout('geometry_msgs/msg/PoseStamped', POSE, ('pose.orientation',)),
    MessageLayout('geometry_msgs/msg/PoseWithCovarianceStamped', (
        ('pose.pose.position', 3), ('pose.pose.orientation', 4), ('pose.covariance', 36)),
        ('pose.pose.orientation',)),
    MessageLayout('nav_msgs/msg/Odometry', (
        ('pose.pose.position', 3), ('pose.pose.orientation', 4), ('pose.covariance', 36),
        ('twist.twist.linear', 3), ('twist.twist.angular', 3), ('twist.covariance', 36)),
        ('pose.pose.orientation',)),
)}
"""Stamped type → layout. Odometry's child_frame_id string precedes its doubles, which are
therefore read as the message's trailing doubles (``decode``)."""

IMU = MESSAGES['sensor_msgs/msg/Imu']
IMU_DOUBLES = IMU.doubles
NOT_REPORTED = np.r_[-1.0, np.zeros(COVARIANCE - 1)]
"""A covariance whose element 0 is −1: the field is not reported (REP-145)."""
UNKNOWN = np.zeros(COVARIANCE)
"""A covariance of zeros: reported, its covariance unknown (REP-145)."""


_TO_ROS = np.array([1, 2, 3, 0])
_FROM_ROS = np.array([3, 0, 1, 2])


def to_ros_order(q: ArrayLike) -> NDArray[np.float64]:
    """Scalar-first quaternions (..., 4) in ROS field order (x, y, z, w)."""
    return np.asarray(q, dtype=np.float64)[..., _TO_ROS]


def from_ros_order(xyzw: ArrayLike) -> NDArray[np.float64]:
    """ROS-ordered quaternions (x, y, z, w) (..., 4) scalar first."""
    return np.asarray(xyzw, dtype=np.float64)[..., _FROM_ROS]


@dataclass(frozen=True)
class StampedLayout:
    """A Header with a fixed frame_id followed by ``doubles`` float64 values."""

    frame_id: str
    doubles: int

    @property
    def data_offset(self) -> int:
        """Byte offset of the first double in the serialized message."""
        end = 8 + 4 + len(self.frame_id.encode()) + 1  # stamp, length, chars, NUL
        return len(ENCAPSULATION) + -(-end // 8) * 8

    @property
    def size(self) -> int:
        """Return the serialized size of one message, bytes."""
        return self.data_offset + 8 * self.doubles

    def dtype(self) -> np.dtype:
        """Structured view of one serialized row: sec, nanosec, the doubles."""
        return np.dtype({'names': ['sec', 'nanosec', 'data'],
                         'formats': ['<i4', '<u4', ('<f8', (self.doubles,))],
                         'offsets': [4, 8, self.data_offset], 'itemsize': self.size})

    def template(self) -> NDArray[np.uint8]:
        """Bytes every row shares: encapsulation, frame_id length and text, zero padding."""
        return _template(self.frame_id, self.doubles)[0]


@functools.lru_cache(maxsize=64)
def _template(frame_id: str, doubles: int) -> Tuple[NDArray[np.uint8], np.dtype]:
    """Build the row template and record dtype of a StampedLayout, once per its fields."""
    layout = StampedLayout(frame_id, doubles)
    name = frame_id.encode()
    row = bytearray(layout.size)
    row[0:4] = ENCAPSULATION
    row[12:16] = (len(name) + 1).to_bytes(4, 'little')
    row[16:16 + len(name)] = name
    return np.frombuffer(bytes(row), dtype=np.uint8), layout.dtype()


def split_stamps(stamp_ns: ArrayLike) -> Tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(sec, nanosec) of integer-nanosecond stamps; raise ValueError outside int32 seconds."""
    stamps = np.asarray(stamp_ns, dtype=np.int64).reshape(-1)
    sec, nanosec = np.divmod(stamps, NS_PER_S)
    if stamps.size and (sec.min() < 0 or sec.max() > INT32_MAX):
        raise Refusal(f'stamp {int(stamps.max())} ns',
                      rule=f'builtin_interfaces/Time holds 0 … {INT32_MAX} s')
    return sec, nanosec


def encode_stamped(layout: StampedLayout, stamp_ns: ArrayLike,
                   *parts: ArrayLike) -> List[bytes]:
    """
    Serialize one message per stamp (n,): the doubles are ``parts`` side by side.

    Each part is (n, k) or broadcasts to it (e.g. a constant (k,) covariance); the widths
    must add up to ``layout.doubles``.
    """
    sec, nanosec = split_stamps(stamp_ns)
    n = sec.shape[0]
    template, record = _template(layout.frame_id, layout.doubles)
    size = template.shape[0]
    raw = np.empty((n, size), dtype=np.uint8)
    raw[:] = template
    rows = raw.reshape(-1).view(record)
    rows['sec'] = sec
    rows['nanosec'] = nanosec
    data = rows['data']
    column = 0
    for part in parts:
        values = np.asarray(part, dtype=np.float64)
        width = values.shape[-1] if values.ndim else 1
        data[:, column:column + width] = values
        column += width
    if column != layout.doubles:
        raise ValueError(f'{column} doubles are not allowed: the layout holds {layout.doubles}')
    flat = raw.tobytes()
    return [flat[i:i + size] for i in range(0, len(flat), size)]


def _xyzw(q: ArrayLike) -> NDArray[np.float64]:
    """Scalar-first quaternions (n, 4) in ROS field order (x, y, z, w)."""
    return to_ros_order(np.asarray(q, dtype=np.float64).reshape(-1, 4))


def encode_vector3_stamped(stamp_ns: ArrayLike, frame_id: str,
                           vectors: ArrayLike) -> List[bytes]:
    """geometry_msgs/Vector3Stamped CDR for (n, 3) vectors."""
    return encode_stamped(StampedLayout(frame_id, 3), stamp_ns, vectors)


def encode_quaternion_stamped(stamp_ns: ArrayLike, frame_id: str,
                              quaternions: ArrayLike) -> List[bytes]:
    """geometry_msgs/QuaternionStamped CDR for (n, 4) scalar-first quaternions."""
    return encode_stamped(StampedLayout(frame_id, 4), stamp_ns, _xyzw(quaternions))


def encode_imu(stamp_ns: ArrayLike, frame_id: str, orientation: ArrayLike,
               angular_velocity: ArrayLike, linear_acceleration: ArrayLike,
               orientation_covariance: ArrayLike = np.zeros(9),
               angular_velocity_covariance: ArrayLike = np.zeros(9),
               linear_acceleration_covariance: ArrayLike = np.zeros(9)) -> List[bytes]:
    """
    sensor_msgs/Imu CDR; orientation (n, 4) scalar first, rates and forces (n, 3).

    Covariances are (9,) shared by all messages or (n, 9).
    """
    return encode_stamped(StampedLayout(frame_id, IMU_DOUBLES), stamp_ns, _xyzw(orientation),
                          orientation_covariance, angular_velocity, angular_velocity_covariance,
                          linear_acceleration, linear_acceleration_covariance)


def encode_magnetic_field(stamp_ns: ArrayLike, frame_id: str, field: ArrayLike,
                          covariance: ArrayLike = UNKNOWN) -> List[bytes]:
    """
    sensor_msgs/MagneticField CDR; ``field`` (n, 3) in tesla, body axes.

    ``covariance`` is (9,) shared by all messages or (n, 9), T², row-major; zeros: unknown.
    """
    layout = MESSAGES['sensor_msgs/msg/MagneticField']
    return encode_stamped(StampedLayout(frame_id, layout.doubles), stamp_ns, field, covariance)


def decode_trailing(messages: Sequence[bytes], doubles: int
                    ) -> Tuple[NDArray[np.int64], NDArray[np.float64]]:
    """
    Header stamps (n,) in ns and the last ``doubles`` float64 of each message, (n, doubles).

    For Vector3Stamped (3) and QuaternionStamped (4, as x, y, z, w) that is the payload. Only
    little-endian CDR is read; raise ValueError for anything else.
    """
    n = len(messages)
    stamps = np.empty(n, dtype=np.int64)
    values = np.empty((n, doubles))
    lengths = {len(m) for m in messages}
    if any(m[:2] != ENCAPSULATION[:2] for m in messages):
        raise Refusal('CDR message', rule='only little-endian CDR (00 01) is read')
    if len(lengths) == 1 and n:
        size = lengths.pop()
        dtype = np.dtype({'names': ['sec', 'nanosec', 'data'],
                          'formats': ['<i4', '<u4', ('<f8', (doubles,))],
                          'offsets': [4, 8, size - 8 * doubles], 'itemsize': size})
        rows = np.frombuffer(b''.join(messages), dtype=dtype)
        stamps[:] = rows['sec'].astype(np.int64) * NS_PER_S + rows['nanosec']
        values[:] = rows['data']
        return stamps, values
    for i, m in enumerate(messages):
        head = np.frombuffer(m, dtype='<i4', count=2, offset=4)
        stamps[i] = int(head[0]) * NS_PER_S + int(head.view('<u4')[1])
        values[i] = np.frombuffer(m, dtype='<f8', count=doubles, offset=len(m) - 8 * doubles)
    return stamps, values


def frame_id(message: bytes) -> str:
    """Return the header frame_id of a little-endian stamped CDR message."""
    length = int.from_bytes(message[12:16], 'little')
    return message[16:16 + length - 1].decode(errors='replace')


def decode_vector3_stamped(messages: Sequence[bytes]
                           ) -> Tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Stamps (n,) ns and vectors (n, 3) of Vector3Stamped CDR messages."""
    return decode_trailing(messages, 3)


def decode_quaternion_stamped(messages: Sequence[bytes]
                              ) -> Tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Stamps (n,) ns and scalar-first quaternions (n, 4) of QuaternionStamped CDR."""
    stamps, xyzw = decode_trailing(messages, 4)
    return stamps, from_ros_order(xyzw)


def decode(messages: Sequence[bytes], type_name: str
           ) -> Tuple[NDArray[np.int64], NDArray[np.float64]]:
    """
    Stamps (n,) ns and rows (n, doubles) of little-endian stamped CDR of a ``MESSAGES`` type.

    Rows follow the layout's field order with quaternion fields scalar first. Raises
    ValueError for anything but little-endian CDR (the caller decodes those through rclpy).
    """
    layout = MESSAGES[type_name]
    stamps, rows = decode_trailing(messages, layout.doubles)
    for field in layout.quaternions:
        rows[:, layout[field]] = from_ros_order(rows[:, layout[field]])
    return stamps, rows


_STAMP_LE = struct.Struct('<iI')
_STAMP_BE = struct.Struct('>iI')


def header_stamp_ns(message: bytes) -> int:
    """Header stamp (ns) of a serialized message whose first field is a std_msgs/Header."""
    fmt = _STAMP_LE if message[1] == 1 else _STAMP_BE  # CDR_LE or CDR_BE
    sec, nanosec = fmt.unpack_from(message, 4)
    return sec * NS_PER_S + nanosec


def _string(out: bytearray, text: str) -> None:
    """Append a CDR string (uint32 length with NUL, bytes, NUL) aligned to 4."""
    data = text.encode()
    out += bytes(-(len(out) - 4) % 4)
    out += (len(data) + 1).to_bytes(4, 'little')
    out += data
    out += b'\x00'


def encode_diagnostic_array(stamp_ns: int, frame_id: str,
                            statuses: Sequence[Tuple[int, str, str, str,
                                                     Sequence[Tuple[str, str]]]]) -> bytes:
    """
    diagnostic_msgs/DiagnosticArray CDR of (level, name, message, hardware_id, key/values).

    Variable-length, so one message per call; padding bytes are zeros.
    """
    sec, nanosec = split_stamps([stamp_ns])
    out = bytearray(ENCAPSULATION)
    out += int(sec[0]).to_bytes(4, 'little') + int(nanosec[0]).to_bytes(4, 'little')
    _string(out, frame_id)
    out += bytes(-(len(out) - 4) % 4) + len(statuses).to_bytes(4, 'little')
    for level, name, message, hardware_id, values in statuses:
        out += bytes([level & 0xFF])
        for text in (name, message, hardware_id):
            _string(out, text)
        out += bytes(-(len(out) - 4) % 4) + len(values).to_bytes(4, 'little')
        for key, value in values:
            _string(out, key)
            _string(out, value)
    return bytes(out)


def encode_clock(stamp_ns: int) -> bytes:
    """rosgraph_msgs/Clock CDR (a builtin_interfaces/Time) of one stamp."""
    sec, nanosec = split_stamps([stamp_ns])
    return ENCAPSULATION + _STAMP_LE.pack(int(sec[0]), int(nanosec[0]))


def encode_tacts(stamp_ns: ArrayLike, rate: ArrayLike, specific_force: ArrayLike,
                 increment: ArrayLike, truth: ArrayLike, sensor_frame: str,
                 reference_frame: str, rate_covariance: ArrayLike = UNKNOWN,
                 force_covariance: ArrayLike = UNKNOWN
                 ) -> Tuple[List[bytes], List[bytes], List[bytes]]:
    """
    Encode the gyro emulator's messages of a batch of tacts as CDR.

    Returns (imu/data_raw Imu, imu/delta_angle Vector3Stamped, truth/orientation
    QuaternionStamped) lists; the Imu reports no orientation (REP-145: covariance[0] = −1)
    and carries ``rate_covariance`` and ``force_covariance`` (zeros: unknown, the ideal
    sensor).
    """
    stamps = np.asarray(stamp_ns)
    identity = np.tile([1.0, 0.0, 0.0, 0.0], (stamps.size, 1))
    return (encode_imu(stamps, sensor_frame, identity, rate, specific_force,
                       orientation_covariance=NOT_REPORTED,
                       angular_velocity_covariance=rate_covariance,
                       linear_acceleration_covariance=force_covariance),
            encode_vector3_stamped(stamps, sensor_frame, increment),
            encode_quaternion_stamped(stamps, reference_frame, truth))

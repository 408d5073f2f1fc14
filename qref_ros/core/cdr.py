"""
Vectorised CDR for the pipeline's fixed-layout stamped messages, many messages per call.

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
from typing import List, Sequence, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

ENCAPSULATION = b'\x00\x01\x00\x00'
"""CDR_LE, options 0."""

NS_PER_S = 1_000_000_000
INT32_MAX = 2 ** 31 - 1

IMU_DOUBLES = 4 + 9 + 3 + 9 + 3 + 9
"""sensor_msgs/Imu after its header: orientation, covariance, rate, covariance, force, cov."""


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
        name = self.frame_id.encode()
        row = bytearray(self.size)
        row[0:4] = ENCAPSULATION
        row[12:16] = (len(name) + 1).to_bytes(4, 'little')
        row[16:16 + len(name)] = name
        return np.frombuffer(bytes(row), dtype=np.uint8)


def split_stamps(stamp_ns: ArrayLike) -> Tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(sec, nanosec) of integer-nanosecond stamps; raise ValueError outside int32 seconds."""
    stamps = np.asarray(stamp_ns, dtype=np.int64).reshape(-1)
    sec, nanosec = np.divmod(stamps, NS_PER_S)
    if stamps.size and (sec.min() < 0 or sec.max() > INT32_MAX):
        raise ValueError(f'stamp {int(stamps.max())} ns is not allowed: builtin_interfaces/Time '
                         f'holds 0 … {INT32_MAX} s')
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
    size = layout.size
    rows = np.tile(layout.template(), (n, 1))
    head = np.empty((n, 2), dtype='<u4')
    head[:, 0] = sec
    head[:, 1] = nanosec
    rows[:, 4:12] = head.view(np.uint8)
    data = np.empty((n, layout.doubles))
    column = 0
    for part in parts:
        values = np.asarray(part, dtype=np.float64)
        width = values.shape[-1] if values.ndim else 1
        data[:, column:column + width] = values
        column += width
    if column != layout.doubles:
        raise ValueError(f'{column} doubles are not allowed: the layout holds {layout.doubles}')
    rows[:, layout.data_offset:] = data.view(np.uint8)
    raw = rows.tobytes()
    return [raw[i:i + size] for i in range(0, len(raw), size)]


def _xyzw(q: ArrayLike) -> NDArray[np.float64]:
    """Scalar-first quaternions (n, 4) in ROS field order (x, y, z, w)."""
    return np.roll(np.asarray(q, dtype=np.float64).reshape(-1, 4), -1, axis=1)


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
        raise ValueError('CDR message is not allowed: only little-endian CDR (00 01) is read')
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
    return stamps, np.roll(xyzw, 1, axis=1)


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


RAW_ORIENTATION_COVARIANCE = np.r_[-1.0, np.zeros(8)]
"""orientation_covariance of imu/data_raw: element 0 = −1, orientation not reported."""


def encode_tacts(stamp_ns: ArrayLike, rate: ArrayLike, specific_force: ArrayLike,
                 increment: ArrayLike, truth: ArrayLike, sensor_frame: str,
                 reference_frame: str) -> Tuple[List[bytes], List[bytes], List[bytes]]:
    """
    Encode the gyro emulator's messages of a batch of tacts as CDR.

    Returns (imu/data_raw Imu, imu/delta_angle Vector3Stamped, truth/orientation
    QuaternionStamped) lists, REP-145 fields as in conversions.imu_raw.
    """
    stamps = np.asarray(stamp_ns)
    identity = np.tile([1.0, 0.0, 0.0, 0.0], (stamps.size, 1))
    return (encode_imu(stamps, sensor_frame, identity, rate, specific_force,
                       orientation_covariance=RAW_ORIENTATION_COVARIANCE),
            encode_vector3_stamped(stamps, sensor_frame, increment),
            encode_quaternion_stamped(stamps, reference_frame, truth))

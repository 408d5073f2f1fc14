"""
Header stamps of serialized messages moved in place, and sensor_msgs/TimeReference CDR.

Every stamped type starts with a std_msgs/Header: after the 4-byte encapsulation come int32
sec and uint32 nanosec in the message's own byte order (stream.cdr), so a stamp is replaced
without decoding the message and every other byte is kept.
"""
from __future__ import annotations

from typing import List, Sequence, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from qref_ros.checks import Refusal
from qref_ros.stream.cdr import (_STAMP_BE, _STAMP_LE, _string, ENCAPSULATION,
                                 header_stamp_ns, INT32_MAX, NS_PER_S, split_stamps)


def restamp(message: bytes, stamp_ns: int) -> bytes:
    """
    Return ``message`` with its header stamp replaced (a type whose first field is a Header).

    The stamp is the first 8 bytes after the 4-byte encapsulation, int32 sec and uint32
    nanosec, in the message's own byte order; every other byte is kept.
    """
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    if not 0 <= sec <= INT32_MAX:
        raise Refusal(f'stamp {int(stamp_ns)} ns', rule=f'builtin_interfaces/Time holds 0 … '
                      f'{INT32_MAX} s')
    fmt = _STAMP_LE if message[1] == 1 else _STAMP_BE
    return message[:4] + fmt.pack(sec, nanosec) + message[12:]


def _time_reference_at(message: bytes) -> int:
    """Byte offset of TimeReference.time_ref (after the header's frame_id, aligned to 4)."""
    length = int.from_bytes(message[12:16], 'little' if message[1] == 1 else 'big')
    end = 16 + length
    return end + (-(end - 4) % 4)


def encode_time_reference(stamp_ns: ArrayLike, frame_id: str, time_ref_ns: ArrayLike,
                          source: str) -> List[bytes]:
    """sensor_msgs/TimeReference CDR per stamp (n,): header (stamp, frame_id), time_ref, source."""
    sec, nanosec = split_stamps(stamp_ns)
    ref_sec, ref_nanosec = split_stamps(time_ref_ns)
    head = bytearray(ENCAPSULATION + bytes(8))
    _string(head, frame_id)
    head += bytes(-(len(head) - 4) % 4)
    at = len(head)
    row = bytes(head) + bytes(8)
    tail = bytearray(row)
    _string(tail, source)
    size = len(tail)
    raw = np.empty((sec.size, size), dtype=np.uint8)
    raw[:] = np.frombuffer(bytes(tail), dtype=np.uint8)
    fields = np.dtype({'names': ['sec', 'nanosec', 'ref_sec', 'ref_nanosec'],
                       'formats': ['<i4', '<u4', '<i4', '<u4'],
                       'offsets': [4, 8, at, at + 4], 'itemsize': size})
    rows = raw.reshape(-1).view(fields)
    rows['sec'], rows['nanosec'] = sec, nanosec
    rows['ref_sec'], rows['ref_nanosec'] = ref_sec, ref_nanosec
    flat = raw.tobytes()
    return [flat[i:i + size] for i in range(0, len(flat), size)]


def restamp_many(messages: Sequence[bytes], stamp_ns: ArrayLike) -> List[bytes]:
    """``restamp`` of each message (n) with its stamp (n,), at once when they are alike."""
    sizes = {len(m) for m in messages}
    if len(sizes) != 1 or any(m[1] != 1 for m in messages):
        return [restamp(m, s) for m, s in zip(messages, np.asarray(stamp_ns).tolist())]
    sec, nanosec = split_stamps(stamp_ns)
    size = sizes.pop()
    raw = np.frombuffer(b''.join(messages), dtype=np.uint8).reshape(-1, size).copy()
    stamps = raw.reshape(-1).view(np.dtype({'names': ['sec', 'nanosec'],
                                            'formats': ['<i4', '<u4'], 'offsets': [4, 8],
                                            'itemsize': size}))
    stamps['sec'], stamps['nanosec'] = sec, nanosec
    flat = raw.tobytes()
    return [flat[i:i + size] for i in range(0, len(flat), size)]


def decode_time_reference(messages: Sequence[bytes]
                          ) -> Tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Header stamps (n,) and time_ref (n,) of sensor_msgs/TimeReference CDR, ns."""
    stamps = np.array([header_stamp_ns(m) for m in messages], dtype=np.int64)
    times = np.empty(len(messages), dtype=np.int64)
    for i, m in enumerate(messages):
        fmt = _STAMP_LE if m[1] == 1 else _STAMP_BE
        sec, nanosec = fmt.unpack_from(m, _time_reference_at(m))
        times[i] = sec * NS_PER_S + nanosec
    return stamps, times


def shift_time_reference(message: bytes, offset_ns: int) -> bytes:
    """Return a TimeReference with its header stamp and time_ref both moved by ``offset_ns``."""
    moved = restamp(message, header_stamp_ns(message) + offset_ns)
    at = _time_reference_at(moved)
    fmt = _STAMP_LE if moved[1] == 1 else _STAMP_BE
    sec, nanosec = fmt.unpack_from(moved, at)
    new_sec, new_nanosec = divmod(sec * NS_PER_S + nanosec + int(offset_ns), NS_PER_S)
    if not 0 <= new_sec <= INT32_MAX:
        raise Refusal(f'time_ref {new_sec} s', rule=f'builtin_interfaces/Time holds 0 … '
                      f'{INT32_MAX} s')
    return moved[:at] + fmt.pack(new_sec, new_nanosec) + moved[at + 8:]

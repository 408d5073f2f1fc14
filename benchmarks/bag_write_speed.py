"""
Write speed of qref_ros.bag.BagWriter: pre-serialized sensor_msgs/Imu, messages per second.

Baseline in the same run, interleaved: the ``mcap`` library's own Writer alone (1 MB chunks,
no bag directory, no metadata.yaml, no bookkeeping), writing the same messages to a file.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import statistics
import tempfile
import time

from qref_ros.bag import BagWriter
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu


def payloads(count: int, distinct: int = 1000) -> list[bytes]:
    """Return ``count`` CDR Imu messages (``distinct`` different ones, cycled)."""
    out = []
    for i in range(distinct):
        msg = Imu()
        msg.header.frame_id = 'imu_link'
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(i * 1_000_000, 10**9)
        msg.angular_velocity.x = 1e-3 * i
        msg.linear_acceleration.z = 9.80665
        msg.orientation_covariance[0] = -1.0
        out.append(serialize_message(msg))
    return [out[i % distinct] for i in range(count)]


def run_once(directory: Path, data: list[bytes], compression: str) -> float:
    """Write all messages at 1 kHz stamps into a fresh bag; return messages per second."""
    start = time.perf_counter()
    with BagWriter(directory / 'bench', overwrite=True, compression=compression) as writer:
        channel = writer.add_topic('/imu/data_raw', 'sensor_msgs/msg/Imu')
        write = writer.write
        for i, cdr in enumerate(data):
            write(channel, 1_700_000_000_000_000_000 + i * 1_000_000, cdr)
    return len(data) / (time.perf_counter() - start)


def run_library(directory: Path, data: list[bytes], compression: str) -> float:
    """Time the baseline, mcap.writer.Writer alone on the same messages; messages per second."""
    from mcap.writer import CompressionType, Writer

    kind = {'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD,
            'lz4': CompressionType.LZ4}[compression]
    start = time.perf_counter()
    with open(directory / 'library.mcap', 'wb') as stream:
        writer = Writer(stream, compression=kind)
        writer.start(profile='ros2', library='baseline')
        schema = writer.register_schema('sensor_msgs/msg/Imu', 'ros2msg', b'')
        channel = writer.register_channel('/imu/data_raw', 'cdr', schema)
        add = writer.add_message
        for i, cdr in enumerate(data):
            stamp = 1_700_000_000_000_000_000 + i * 1_000_000
            add(channel, stamp, cdr, stamp)
        writer.finish()
    return len(data) / (time.perf_counter() - start)


def main() -> None:
    """Print the median write rate over a few runs for each compression."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--count', type=int, default=200_000)
    parser.add_argument('--runs', type=int, default=5)
    parser.add_argument('--compression', nargs='+', default=['none', 'zstd', 'lz4'])
    args = parser.parse_args()
    data = payloads(args.count)
    with tempfile.TemporaryDirectory() as tmp:
        for compression in args.compression:
            rates, baseline = [], []
            for _ in range(args.runs):
                rates.append(run_once(Path(tmp), data, compression))
                baseline.append(run_library(Path(tmp), data, compression))
            size = (Path(tmp) / 'bench' / 'bench_0.mcap').stat().st_size
            median = statistics.median(rates)
            print(f'{compression:5s} {args.count} Imu messages: median {median:,.0f} msg/s '
                  f'(min {min(rates):,.0f}, max {max(rates):,.0f}), {size / 1e6:.1f} MB; '
                  f'mcap Writer alone median {statistics.median(baseline):,.0f} msg/s, '
                  f'ratio {median / statistics.median(baseline):.2f}')


if __name__ == '__main__':
    main()

"""Anchors of the bag-file figures: the ``mcap`` package's own writer and reader.

Same messages (n pre-serialised 2-joint JointStates, as bench/bench_bag.py writes), same chunk
size as arm2r.bag (256 KiB) and zstd compression; the reader validates CRCs, as
``arm2r.bag.bag_summary`` checks every record. ``mcap`` is already a dependency of arm2r.
"""

from __future__ import annotations

import os
import tempfile
import time

CHUNK_SIZE = 256 * 1024


def measure(n: int) -> dict[str, float]:
    from bench_bag import joint_state_bytes
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    datas = joint_state_bytes(n)
    with tempfile.TemporaryDirectory(prefix='bench_mcap_') as tmp:
        path = os.path.join(tmp, 'anchor.mcap')
        start = time.perf_counter()
        with open(path, 'wb') as stream:
            writer = Writer(stream, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
            writer.start(profile='ros2', library='bench')
            schema = writer.register_schema('sensor_msgs/msg/JointState', 'ros2msg', b'')
            channel = writer.register_channel('/bench/joint_states', 'cdr', schema)
            for i, data in enumerate(datas):
                writer.add_message(channel, 1_000_000 * i, data, 1_000_000 * i)
            writer.finish()
        write_s = time.perf_counter() - start
        start = time.perf_counter()
        with open(path, 'rb') as stream:
            count = sum(1 for _ in make_reader(stream, validate_crcs=True).iter_messages())
        read_s = time.perf_counter() - start
    if count != n:
        raise RuntimeError(f'mcap anchor read {count} of {n} messages')
    return {'write_msgs_per_s': n / write_s, 'read_msgs_per_s': n / read_s}

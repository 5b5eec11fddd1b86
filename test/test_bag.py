"""arm2r.bag without ROS: MCAP writing and reading, schema text, truncation and corruption.

Independent checks: the mcap package's own reader and the rosbags package (its CDR serializer
makes the message bytes, its reader and typestore read the bags and hash the schema text).
"""

from __future__ import annotations

import random
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from arm2r.bag import (
    DEFINITION_SEPARATOR,
    INFINITE_NS,
    BagError,
    BagReader,
    BagWriter,
    QosRecord,
    bag_summary,
    message_definition,
    qos_profiles_yaml,
    read_messages,
    split_type_name,
    to_yaml,
    type_hash,
)

SHARE = Path(sys.prefix) / 'share'  # where the ROS wheels put the .msg files in this venv


def _msg_text(package: str, name: str) -> str:
    return (SHARE / package / 'msg' / f'{name}.msg').read_text()


@pytest.fixture(scope='module')
def typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _joint_state_cdr(typestore, i: int) -> bytes:
    """CDR bytes of a JointState made by rosbags' serializer (not by the code under test)."""
    types = typestore.types
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=i, nanosec=1000 * i), frame_id='base')
    message = types['sensor_msgs/msg/JointState'](
        header=header, name=['joint1', 'joint2'],
        position=np.array([0.1 * i, -0.2 * i]), velocity=np.array([1.0, 2.0]),
        effort=np.array([float(i), 0.5]))
    return bytes(typestore.serialize_cdr(message, 'sensor_msgs/msg/JointState'))


def _string_cdr(typestore, text: str) -> bytes:
    message = typestore.types['std_msgs/msg/String'](data=text)
    return bytes(typestore.serialize_cdr(message, 'std_msgs/msg/String'))


def _write_sample(path: Path, typestore, n: int = 30, **writer_options) -> list[tuple]:
    """A bag with /joint_states and /chatter interleaved; returns what was written, in order."""
    written = []
    with BagWriter(path, **writer_options) as bag:
        bag.add_channel('/joint_states', 'sensor_msgs/msg/JointState',
                        qos_profiles_yaml([QosRecord()]))
        bag.add_channel('/chatter', 'std_msgs/msg/String', '')
        for i in range(n):
            t = 1_000_000_000 + i * 10_000_000
            data = _joint_state_cdr(typestore, i)
            bag.write('/joint_states', data, t)
            written.append(('/joint_states', 'sensor_msgs/msg/JointState', t, data))
            if i % 3 == 0:
                text = _string_cdr(typestore, f'hello {i}')
                bag.write('/chatter', text, t + 1)
                written.append(('/chatter', 'std_msgs/msg/String', t + 1, text))
    return written


# ---------------------------------------------------------------------------------------------
# Schema text


def test_joint_state_definition_is_the_msg_files_joined_as_rosbag2_does():
    separator = '=' * 80
    expected = (_msg_text('sensor_msgs', 'JointState')
                + f'\n{separator}\nMSG: std_msgs/Header\n' + _msg_text('std_msgs', 'Header')
                + f'\n{separator}\nMSG: builtin_interfaces/Time\n'
                + _msg_text('builtin_interfaces', 'Time'))
    assert DEFINITION_SEPARATOR == separator
    assert message_definition('sensor_msgs/msg/JointState') == expected


def test_pose_stamped_definition_lists_each_nested_type_once_depth_first_sorted():
    text = message_definition('geometry_msgs/msg/PoseStamped')
    parts = text.split('\n' + '=' * 80 + '\n')
    assert parts[0] == _msg_text('geometry_msgs', 'PoseStamped')
    # Dependencies of each message in sorted order, each followed by its own (depth-first):
    # PoseStamped -> {geometry_msgs/Pose, std_msgs/Header}; Pose -> {Point, Quaternion};
    # Header -> {builtin_interfaces/Time}.
    names = [part.split('\n', 1)[0] for part in parts[1:]]
    assert names == ['MSG: geometry_msgs/Pose', 'MSG: geometry_msgs/Point',
                     'MSG: geometry_msgs/Quaternion', 'MSG: std_msgs/Header',
                     'MSG: builtin_interfaces/Time']
    sources = [('geometry_msgs', 'Pose'), ('geometry_msgs', 'Point'),
               ('geometry_msgs', 'Quaternion'), ('std_msgs', 'Header'),
               ('builtin_interfaces', 'Time')]
    for part, (package, name) in zip(parts[1:], sources, strict=True):
        assert part.split('\n', 1)[1] == _msg_text(package, name)


@pytest.mark.parametrize('type_name', [
    'sensor_msgs/msg/JointState', 'geometry_msgs/msg/PoseStamped', 'rosgraph_msgs/msg/Clock',
    'geometry_msgs/msg/WrenchStamped', 'std_msgs/msg/Float64MultiArray',
    'visualization_msgs/msg/MarkerArray', 'trajectory_msgs/msg/JointTrajectory',
])
def test_definition_parsed_by_rosbags_hashes_to_the_installed_type_hash(type_name):
    """rosbags parses our text and computes RIHS01; rosidl's .json has the true hash."""
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(message_definition(type_name), type_name))
    assert type_hash(type_name).startswith('RIHS01_')
    assert store.hash_rihs01(type_name) == type_hash(type_name)


def test_unknown_and_malformed_type_names_are_clear_errors():
    with pytest.raises(BagError, match='not installed'):
        message_definition('no_such_msgs/msg/Thing')
    with pytest.raises(BagError, match='not a ROS message type name'):
        split_type_name('JointState')
    assert type_hash('no_such_msgs/msg/Thing') == ''
    assert split_type_name('std_msgs/Header') == ('std_msgs', 'msg', 'Header')


# ---------------------------------------------------------------------------------------------
# QoS YAML


def test_qos_yaml_parses_to_the_rosbag2_fields():
    import yaml
    from rosbags.rosbag2.metadata import parse_qos

    text = qos_profiles_yaml([
        QosRecord(history='unknown', depth=0),
        QosRecord(reliability='best_effort', durability='transient_local',
                  deadline_ns=1_500_000_000),
    ])
    loaded = yaml.safe_load(text)
    assert loaded[0] == {
        'history': 'unknown', 'depth': 0, 'reliability': 'reliable', 'durability': 'volatile',
        'deadline': {'sec': 9223372036, 'nsec': 854775807},
        'lifespan': {'sec': 9223372036, 'nsec': 854775807}, 'liveliness': 'automatic',
        'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
        'avoid_ros_namespace_conventions': False}
    assert loaded[1]['deadline'] == {'sec': 1, 'nsec': 500_000_000}
    parsed = parse_qos(text)  # rosbags' reader of this very metadata field
    assert parsed[1].reliability.name == 'BEST_EFFORT'
    assert parsed[1].durability.name == 'TRANSIENT_LOCAL'
    assert INFINITE_NS == 2**63 - 1


def test_to_yaml_quotes_what_plain_yaml_would_misread():
    import yaml

    value = {'a': "it's: x\nnext", 'b': '', 'c': 'true', 'd': '12', 'e': [], 'f': {},
             'g': [{'h': 1, 'i': [True, None]}], '/topic': 'pkg/msg/Type'}
    assert yaml.safe_load(to_yaml(value)) == value


# ---------------------------------------------------------------------------------------------
# Writing and reading


def test_round_trip_and_the_file_as_the_mcap_package_reads_it(tmp_path, typestore):
    from mcap.reader import make_reader

    path = tmp_path / 'round.mcap'
    written = _write_sample(path, typestore)
    assert list(read_messages(path)) == written
    assert list(read_messages(path, ['/chatter'])) == [w for w in written if w[0] == '/chatter']

    with open(path, 'rb') as handle:
        reader = make_reader(handle)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        assert schemas['sensor_msgs/msg/JointState'].encoding == 'ros2msg'
        assert schemas['sensor_msgs/msg/JointState'].data.decode() == message_definition(
            'sensor_msgs/msg/JointState')
        channels = {c.topic: c for c in summary.channels.values()}
        assert channels['/joint_states'].message_encoding == 'cdr'
        assert channels['/joint_states'].metadata['topic_type_hash'] == type_hash(
            'sensor_msgs/msg/JointState')
        assert channels['/joint_states'].metadata['offered_qos_profiles'].startswith(
            '- history: keep_last')
        assert summary.statistics.message_count == len(written)
        assert all(c.compression == 'zstd' for c in summary.chunk_indexes)
        theirs = [(channel.topic, schema.name, message.log_time, message.data)
                  for schema, channel, message in reader.iter_messages(log_time_order=False)]
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert theirs == written
    assert 'version: 9' in metadata['rosbag2']['serialized_metadata']


def test_summary_counts_times_and_rates(tmp_path, typestore):
    path = tmp_path / 's.mcap'
    written = _write_sample(path, typestore, n=30)
    summary = bag_summary(path)
    assert summary.complete and summary.error is None
    assert summary.message_count == len(written) == 40
    assert summary.start_ns == 1_000_000_000
    assert summary.end_ns == 1_000_000_000 + 29 * 10_000_000
    assert summary.duration_s == pytest.approx(0.29)
    joints = summary.topics['/joint_states']
    assert (joints.count, joints.type_name) == (30, 'sensor_msgs/msg/JointState')
    assert joints.frequency_hz == pytest.approx(100.0)
    assert summary.topics['/chatter'].count == 10
    assert summary.profile == 'ros2' and summary.compression == 'zstd'
    assert summary.ros_distro


def test_rosbags_reads_and_deserialises_a_written_bag(tmp_path, typestore):
    from rosbags.highlevel import AnyReader

    path = tmp_path / 'rb.mcap'
    _write_sample(path, typestore, n=12)
    with AnyReader([path]) as reader:
        topics = {c.topic: c for c in reader.connections}
        assert topics['/joint_states'].msgcount == 12
        qos = topics['/joint_states'].ext.offered_qos_profiles
        assert qos[0].reliability.name == 'RELIABLE'
        positions, texts = [], []
        for connection, _, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            if connection.topic == '/joint_states':
                positions.append(list(message.position))
                assert message.header.frame_id == 'base'
            else:
                texts.append(message.data)
    assert positions == [[pytest.approx(0.1 * i), pytest.approx(-0.2 * i)] for i in range(12)]
    assert texts == ['hello 0', 'hello 3', 'hello 6', 'hello 9']


@pytest.mark.parametrize('compression', ['lz4', 'none'])
def test_other_chunk_compressions_round_trip(tmp_path, typestore, compression):
    path = tmp_path / f'{compression}.mcap'
    written = _write_sample(path, typestore, compression=compression)
    assert list(read_messages(path)) == written
    assert bag_summary(path).compression == compression


def test_metadata_records_are_kept(tmp_path):
    path = tmp_path / 'm.mcap'
    with BagWriter(path) as bag:
        bag.add_metadata('arm2r.run', {'seed': '42'})
        with pytest.raises(BagError, match='strings'):
            bag.add_metadata('bad', {'n': 1})
    reader = BagReader(path)
    assert list(reader.messages()) == []
    assert reader.complete
    assert reader.metadata['arm2r.run'] == {'seed': '42'}


def test_writer_misuse_is_a_clear_error(tmp_path):
    path = tmp_path / 'w.mcap'
    with BagWriter(path) as bag:
        bag.add_channel('/a', 'std_msgs/msg/Empty')
        assert bag.add_channel('/a', 'std_msgs/msg/Empty') == 1  # same topic and type: no-op
        with pytest.raises(BagError, match='already in the bag'):
            bag.add_channel('/a', 'std_msgs/msg/String')
        with pytest.raises(BagError, match='add_channel first'):
            bag.write('/b', b'', 0)
        with pytest.raises(BagError, match='>= 0'):
            bag.write('/a', b'\x00\x01\x00\x00\x00', -1)
        with pytest.raises(BagError, match='not installed'):
            bag.add_channel('/c', 'no_such_msgs/msg/Thing')
        bag.add_channel('/c', 'no_such_msgs/msg/Thing', definition='int32 x\n')
    with pytest.raises(BagError, match='already exists'):
        BagWriter(path)
    with pytest.raises(BagError, match='cannot create'):
        BagWriter(tmp_path / 'no' / 'such' / 'dir.mcap')
    with pytest.raises(BagError, match='not open'):
        bag.write('/a', b'', 1)
    assert bag_summary(path).topics['/c'].type_name == 'no_such_msgs/msg/Thing'
    BagWriter(path, overwrite=True).close()
    assert bag_summary(path).topics == {}


def test_missing_empty_and_foreign_files_raise(tmp_path):
    with pytest.raises(BagError, match='no such file'):
        bag_summary(tmp_path / 'missing.mcap')
    (tmp_path / 'empty.mcap').write_bytes(b'')
    with pytest.raises(BagError, match='is empty'):
        bag_summary(tmp_path / 'empty.mcap')
    (tmp_path / 'text.mcap').write_text('hello\n' * 10)
    with pytest.raises(BagError, match='not an MCAP file'):
        list(read_messages(tmp_path / 'text.mcap'))
    (tmp_path / 'not_a_bag').mkdir()
    with pytest.raises(BagError, match='directory with neither metadata.yaml nor .mcap'):
        bag_summary(tmp_path / 'not_a_bag')


# ---------------------------------------------------------------------------------------------
# Crashes, truncation, corruption


def test_a_crashed_writer_leaves_every_closed_chunk_readable(tmp_path, typestore):
    """Copy the file while the writer is still open, as a SIGKILL would leave it."""
    path = tmp_path / 'live.mcap'
    bag = BagWriter(path, chunk_size=2000, flush_interval=1000.0)
    bag.add_channel('/joint_states', 'sensor_msgs/msg/JointState')
    messages = [_joint_state_cdr(typestore, i) for i in range(100)]
    for i, data in enumerate(messages[:60]):
        bag.write('/joint_states', data, i)
    bag.flush()  # everything so far is in closed chunks
    for i, data in enumerate(messages[60:], start=60):
        bag.write('/joint_states', data, i)
    crashed = tmp_path / 'crashed.mcap'
    shutil.copyfile(path, crashed)
    bag.close()

    summary = bag_summary(crashed)
    assert not summary.complete
    assert 'truncated' in summary.error
    # Chunks close at 2000 bytes (~17 messages of ~117 bytes): at most one chunk is open.
    assert 60 <= summary.message_count < 100
    got = list(read_messages(crashed, tolerant=True))
    assert [data for _, _, _, data in got] == messages[:summary.message_count]
    assert bag_summary(path).message_count == 100


def test_an_old_open_chunk_is_flushed_by_tick(tmp_path):
    path = tmp_path / 'tick.mcap'
    with BagWriter(path, flush_interval=0.05) as bag:
        bag.add_channel('/a', 'std_msgs/msg/Empty')
        bag.write('/a', b'\x00\x01\x00\x00\x00', 1)
        before = bag.bytes_written
        bag.tick()  # too young: nothing happens
        assert bag.bytes_written == before
        import time

        time.sleep(0.06)
        bag.tick()
        assert bag.bytes_written > before
        shutil.copyfile(path, tmp_path / 'copy.mcap')
    assert bag_summary(tmp_path / 'copy.mcap').message_count == 1


def test_truncation_at_any_byte_yields_a_prefix_then_a_clear_error(tmp_path, typestore):
    path = tmp_path / 'full.mcap'
    written = _write_sample(path, typestore, n=60, chunk_size=1500)
    data = path.read_bytes()
    assert bag_summary(path).chunk_count >= 4
    cut_path = tmp_path / 'cut.mcap'
    for cut in list(range(8, len(data) - 1, 37)) + [len(data) // 2, len(data) - 1]:
        cut_path.write_bytes(data[:cut])
        got = []
        with pytest.raises(BagError) as error:
            for item in read_messages(cut_path):
                got.append(item)
        assert 'truncated' in str(error.value), (cut, str(error.value))
        assert '\n' not in str(error.value)
        assert got == written[:len(got)], cut  # a prefix, nothing invented
        summary = bag_summary(cut_path)
        assert not summary.complete and summary.message_count == len(got)
    cut_path.write_bytes(data[:len(data) // 2])
    assert 0 < bag_summary(cut_path).message_count < len(written)


def test_every_sampled_bit_flip_is_detected(tmp_path, typestore):
    """CRCs over chunks, the data section and the summary: no flip goes unnoticed."""
    path = tmp_path / 'good.mcap'
    written = _write_sample(path, typestore, n=20, chunk_size=1000)
    data = path.read_bytes()
    flipped = tmp_path / 'flipped.mcap'
    rng = random.Random(7)
    positions = sorted({rng.randrange(len(data)) for _ in range(250)} | {
        len(data) // 2, 8, len(data) - 1, len(data) - 20})
    for position in positions:
        corrupt = bytearray(data)
        corrupt[position] ^= 1 << rng.randrange(8)
        flipped.write_bytes(bytes(corrupt))
        try:
            summary = bag_summary(flipped)
        except BagError as exc:  # only when the leading magic is hit
            assert position < 8 and 'not an MCAP file' in str(exc)
            continue
        assert not summary.complete, f'flip at byte {position} of {len(data)} went unnoticed'
        assert summary.error and '\n' not in summary.error
        got = list(read_messages(flipped, tolerant=True))
        assert len(got) <= len(written)
        # Chunk contents are CRC-checked: every message read is one that was written.
        assert all(item in written for item in got), position


# ---------------------------------------------------------------------------------------------
# rosbag2 bag directories: ros2/rosbag2's own test bags (test/data/rosbag2, see its README)

ROSBAG2_DATA = Path(__file__).resolve().parent / 'data' / 'rosbag2'


def _rosbag2_metadata(directory: Path) -> dict:
    import yaml

    return yaml.safe_load((directory / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def _mcap_package_messages(files) -> list[tuple[str, int, bytes]]:
    """``(topic, log_time, data)`` of each file in turn, in file order, by the mcap package."""
    from mcap.reader import make_reader

    out = []
    for path in files:
        with open(path, 'rb') as stream:
            out += [(channel.topic, message.log_time, message.data) for _, channel, message
                    in make_reader(stream).iter_messages(log_time_order=False)]
    return out


@pytest.mark.parametrize('name', ['wbag', 'cdr_test', 'talker'])
def test_rosbag2_directory_counts_are_its_metadata_counts(name):
    directory = ROSBAG2_DATA / name
    metadata = _rosbag2_metadata(directory)
    summary = bag_summary(directory)
    assert summary.complete, summary.error
    assert summary.message_count == metadata['message_count']
    expected = {t['topic_metadata']['name']: t['message_count']
                for t in metadata['topics_with_message_count'] if t['message_count']}
    assert {t: s.count for t, s in summary.topics.items() if s.count} == expected
    assert summary.files == [str(directory / f) for f in metadata['relative_file_paths']]


def test_split_rosbag2_bag_reads_as_one_bag_in_the_order_of_its_metadata(tmp_path):
    """wbag: 5 files whose channel ids differ (AAA is channel 1 in wbag_0, 8 in wbag_1)."""
    source = ROSBAG2_DATA / 'wbag'
    files = _rosbag2_metadata(source)['relative_file_paths']
    assert len(files) == 5
    expected = _mcap_package_messages(source / f for f in files)
    got = [(topic, log_time, data) for topic, _, log_time, data in read_messages(source)]
    assert got == expected and len(got) == 6074
    reader = BagReader(source)
    for _ in reader.messages():
        pass
    assert reader.complete
    assert sorted(c.topic for c in reader.channels.values()) == [c * 3 for c in 'ABCDEFGH']
    assert len({c.channel_id for c in reader.channels.values()}) == 8
    # The order is the metadata's, not the file names': list the files backwards.
    backwards = tmp_path / 'backwards'
    shutil.copytree(source, backwards)
    listed = ''.join(f'  - wbag_{i}.mcap\n' for i in range(5))
    text = (backwards / 'metadata.yaml').read_text()
    assert listed in text
    (backwards / 'metadata.yaml').write_text(text.replace(listed, ''.join(
        f'  - wbag_{i}.mcap\n' for i in range(4, -1, -1))))
    reversed_files = [f'wbag_{i}.mcap' for i in range(4, -1, -1)]
    assert _rosbag2_metadata(backwards)['relative_file_paths'] == reversed_files
    assert [(t, lt, d) for t, _, lt, d in read_messages(backwards)] == _mcap_package_messages(
        source / f for f in reversed_files)


def test_topics_select_with_or_without_the_leading_slash(tmp_path):
    wbag = ROSBAG2_DATA / 'wbag'  # recorded as AAA, not /AAA
    for name in ('AAA', '/AAA'):
        assert len(list(read_messages(wbag, [name]))) == 804
        assert list(bag_summary(wbag, [name]).topics) == ['AAA']
    path = tmp_path / 'slash.mcap'
    with BagWriter(path) as bag:
        bag.add_channel('/a', 'std_msgs/msg/Empty')
        bag.write('/a', b'\x00\x01\x00\x00\x00', 5)
    assert [t for t, _, _, _ in read_messages(path, ['a'])] == ['/a']
    assert list(read_messages(path, ['b'])) == []


def test_bag_directory_without_metadata_is_read_by_split_index(tmp_path):
    directory = tmp_path / 'run'
    directory.mkdir()
    for index in (10, 2, 1):  # name order would be 1, 10, 2
        with BagWriter(directory / f'run_{index}.mcap') as bag:
            bag.add_channel('/a', 'std_msgs/msg/Empty')
            bag.write('/a', b'\x00\x01\x00\x00\x00', index)
    assert [t for _, _, t, _ in read_messages(directory)] == [1, 2, 10]


def test_bad_bag_directories_are_one_line_errors(tmp_path):
    bag = tmp_path / 'bag'
    shutil.copytree(ROSBAG2_DATA / 'talker', bag)
    metadata = bag / 'metadata.yaml'
    text = metadata.read_text()
    metadata.write_text(text.replace('- talker.mcap', '- gone.mcap'))
    with pytest.raises(BagError, match=r'lists gone.mcap, which is not in'):
        bag_summary(bag)
    metadata.write_text(text.replace('storage_identifier: mcap', 'storage_identifier: sqlite3'))
    with pytest.raises(BagError, match="'sqlite3' bag; only mcap"):
        bag_summary(bag)
    metadata.write_text(text.replace("compression_mode: ''", 'compression_mode: FILE'))
    with pytest.raises(BagError, match='file-compressed'):
        bag_summary(bag)
    metadata.write_text('just: text\n')
    with pytest.raises(BagError, match='not rosbag2 metadata'):
        bag_summary(bag)
    metadata.write_text('rosbag2_bagfile_information: [unclosed\n')
    with pytest.raises(BagError, match='cannot read .*metadata.yaml') as error:
        bag_summary(bag)
    assert '\n' not in str(error.value)

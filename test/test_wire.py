"""arm2r.wire against rclpy's own serialisation: what it reads is what rclpy reads, what it
writes rclpy reads back, and what it does not read it says so (None) instead of guessing.

The reference is rclpy's ``serialize_message`` / ``deserialize_message`` (rmw_fastrtps's type
support), never arm2r.wire itself. No DDS.
"""

from __future__ import annotations

import os
import struct
import tempfile

import pytest
from hypothesis import given, settings, strategies as st
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from helpers import big_endian_joint_state

from arm2r.wire import (MAX_FAST_LEN, TRUNCATED, JointStateEncoder, JointStateLayouts,
                        encode_float64_multi_array,
                        encode_joint_state, read_float64_multi_array, read_joint_state,
                        read_pose_stamped)

# NUL included: rclpy's strings are C strings, cut at the first NUL both ways, and so must be
# arm2r.wire's (a C++ peer's std::string may hold one).
texts = st.text(st.characters(blacklist_categories=('Cs',)), max_size=12)
doubles = st.floats(allow_nan=True, allow_infinity=True)
arrays = st.lists(doubles, max_size=5)
u32 = st.integers(0, 2**32 - 1)


def bits(values) -> bytes:
    """The values' IEEE bits (NaN equals NaN of the same payload)."""
    return struct.pack(f'<{len(values)}d', *values)


def joint_state(sec, nanosec, frame_id, names, position, velocity, effort) -> JointState:
    msg = JointState(name=names, position=position, velocity=velocity, effort=effort)
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.header.frame_id = frame_id
    return msg


def fields_of(msg: JointState) -> tuple:
    stamp = msg.header.stamp
    return (stamp.sec, stamp.nanosec, msg.header.frame_id, list(msg.name),
            *(bits(a) for a in (msg.position, msg.velocity, msg.effort)))


def rclpy_round_trip(msg):
    """What a subscriber gets of ``msg`` through rclpy (the reference of every comparison)."""
    return deserialize_message(serialize_message(msg), type(msg))


def fields_read(fields: tuple) -> tuple:
    return (*fields[:4], *(bits(a) for a in fields[4:]))


@settings(max_examples=300, deadline=None)
@given(st.integers(-2**31, 2**31 - 1), u32, texts, st.lists(texts, max_size=5), arrays,
       arrays, arrays)
def test_a_joint_state_is_read_and_written_as_rclpy_does(sec, nanosec, frame_id, names,
                                                         position, velocity, effort):
    msg = joint_state(sec, nanosec, frame_id, names, position, velocity, effort)
    reference = fields_of(rclpy_round_trip(msg))
    fields = read_joint_state(serialize_message(msg))
    assert fields is not None
    assert fields_read(fields) == reference
    encoded = encode_joint_state(sec, nanosec, frame_id, names, position, velocity, effort)
    assert fields_of(deserialize_message(encoded, JointState)) == reference


@settings(max_examples=300, deadline=None)
@given(st.integers(-2**31, 2**31 - 1), u32, texts, st.lists(texts, max_size=5), st.data())
def test_an_encoded_joint_state_is_what_rclpy_reads(sec, nanosec, frame_id, names, data):
    n = len(names)
    position, velocity, effort = (data.draw(st.lists(doubles, min_size=n, max_size=n))
                                  for _ in range(3))
    encoder = JointStateEncoder(names, frame_id)
    encoded = encoder.encode(sec, nanosec, position, velocity, effort)
    expected = joint_state(sec, nanosec, frame_id, names, position, velocity, effort)
    assert fields_of(deserialize_message(encoded, JointState)) == fields_of(
        rclpy_round_trip(expected))
    # The encoder's bytes are reused: the next message does not carry the last one's values.
    again = encoder.encode(sec, nanosec, effort, position, velocity)
    assert bits(deserialize_message(again, JointState).position) == bits(effort)


def test_layouts_encode_each_frame_and_size_and_stay_bounded():
    layouts = JointStateLayouts(['joint1', 'joint2'], max_layouts=4)
    for i in range(50):  # ever new frames, as a peer may send: at most 4 layouts kept
        frame = f'frame{i}'
        solved = deserialize_message(layouts.encode(i, 7, frame, (0.5, -0.5)), JointState)
        empty = deserialize_message(layouts.encode(i, 8, frame), JointState)
        assert (solved.header.frame_id, solved.name, list(solved.position)) == (
            frame, ['joint1', 'joint2'], [0.5, -0.5])
        assert (empty.header.stamp.nanosec, list(empty.position)) == (8, [])
        assert len(layouts) <= 4


def multi_array(dims, data_offset, data) -> Float64MultiArray:
    msg = Float64MultiArray(data=data)
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride)
                      for label, size, stride in dims]
    msg.layout.data_offset = data_offset
    return msg


dims = st.lists(st.tuples(texts, u32, u32), max_size=4)


def dims_of(msg: Float64MultiArray) -> tuple:
    return tuple((d.label, d.size, d.stride) for d in msg.layout.dim)


@settings(max_examples=300, deadline=None)
@given(dims, u32, st.lists(doubles, max_size=8))
def test_a_multi_array_reads_as_rclpy_reads_it(dim_list, data_offset, data):
    msg = rclpy_round_trip(multi_array(dim_list, data_offset, data))
    read = read_float64_multi_array(serialize_message(msg))
    assert read is not None
    assert (read[0], read[1], bits(read[2])) == (dims_of(msg), data_offset, bits(data))


@settings(max_examples=300, deadline=None)
@given(texts, u32, u32, doubles, doubles)
def test_an_encoded_command_is_what_rclpy_reads(label, size, stride, tau1, tau2):
    back = deserialize_message(encode_float64_multi_array((tau1, tau2), label, size, stride),
                               Float64MultiArray)
    reference = rclpy_round_trip(multi_array([(label, size, stride)], 0, [tau1, tau2]))
    assert dims_of(back) == dims_of(reference)
    assert back.layout.data_offset == 0 and bits(back.data) == bits((tau1, tau2))


def pose_stamped(frame_id, values, sec=0, nanosec=0) -> PoseStamped:
    msg = PoseStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = sec, nanosec, frame_id
    p, o = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z, o.x, o.y, o.z, o.w = values
    return msg


@settings(max_examples=300, deadline=None)
@given(st.integers(-2**31, 2**31 - 1), u32, texts, st.tuples(*[doubles] * 7))
def test_a_pose_stamped_reads_as_rclpy_reads_it(sec, nanosec, frame_id, values):
    msg = pose_stamped(frame_id, values, sec, nanosec)
    read = read_pose_stamped(serialize_message(msg))
    assert read is not None
    frame_id = rclpy_round_trip(msg).header.frame_id
    assert read[:3] == (sec, nanosec, frame_id) and bits(read[3] + read[4]) == bits(values)


READERS = {
    JointState: (read_joint_state, lambda f, m: fields_read(f) == fields_of(m)),
    Float64MultiArray: (read_float64_multi_array, lambda f, m: (f[0], f[1], bits(f[2])) == (
        dims_of(m), m.layout.data_offset, bits(m.data))),
    PoseStamped: (read_pose_stamped, lambda f, m: f[:3] == (
        m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) and bits(f[3] + f[4])
        == bits((m.pose.position.x, m.pose.position.y, m.pose.position.z, m.pose.orientation.x,
                 m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w))),
}


def rclpy_finds_broken(data: bytes, msg_type: type) -> bool:
    """Whether rclpy's deserializer raises on ``data`` or reports a sequence running past the
    bytes (on stderr, from C: it then reads that sequence as empty and goes on)."""
    with tempfile.TemporaryFile() as err:
        saved = os.dup(2)
        os.dup2(err.fileno(), 2)
        try:
            deserialize_message(data, msg_type)
            raised = False
        except Exception:  # rclpy's RMWError, whatever its text
            raised = True
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        err.seek(0)
        return raised or b'sequence size exceeds remaining buffer' in err.read()


def assert_read_as_rclpy_reads(msg_type: type, data: bytes) -> None:
    """The reader of ``msg_type`` on ``data``: what it reads, rclpy reads identically; what it
    finds cut short, rclpy finds broken too; None leaves ``data`` to rclpy (nothing to check)."""
    read, same = READERS[msg_type]
    fields = read(data)
    if fields is TRUNCATED:
        assert rclpy_finds_broken(data, msg_type)
    elif fields is not None:
        assert same(fields, deserialize_message(data, msg_type))


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=160))
def test_bytes_read_at_all_are_read_as_rclpy_reads_them(data):
    """Random bytes: a reader never raises, what it accepts rclpy decodes identically, and
    what it finds cut short rclpy cannot read."""
    for msg_type in READERS:
        for candidate in (data, b'\x00\x01\x00\x00' + data):
            assert_read_as_rclpy_reads(msg_type, candidate)


@settings(max_examples=600, deadline=None)
@given(st.sampled_from([
    joint_state(7, 9, 'base_link', ['joint1', 'joint2'], [0.3, 0.9], [0.1, -0.2], [1.0, 2.0]),
    multi_array([('answers_joint_state_ns:10000000@/c#1', 2, 2)], 0, [1.5, -2.5]),
    pose_stamped('base_link', (1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 1.0))]), st.data())
def test_one_byte_changed_is_read_as_rclpy_reads_it(msg, data):
    """Bytes no rclpy writer makes (a raw publisher, a C++ string holding a NUL): with any one
    byte after the header replaced (or the bytes cut there), a reader agrees with rclpy."""
    good = serialize_message(msg)
    at = data.draw(st.integers(4, len(good) - 1))
    assert_read_as_rclpy_reads(type(msg), good[:at] + bytes([data.draw(st.integers(0, 255))])
                               + good[at + 1:])
    assert_read_as_rclpy_reads(type(msg), good[:at])


def test_strings_end_at_their_first_nul_as_in_rclpy():
    # a name 'joint1\0yz' as a C++ peer's std::string may send it: rclpy reads 'joint1'
    raw = serialize_message(joint_state(0, 0, 'map', ['joint1xyz'], [1.0], [], []))
    raw = raw.replace(b'joint1x', b'joint1\0')
    assert deserialize_message(raw, JointState).name == ['joint1']
    assert read_joint_state(raw)[3] == ['joint1']
    # written up to the first NUL, as rclpy writes a Python str
    for text in ('base_link\0junk', 'base_link'):
        encoded = encode_joint_state(0, 0, text, [text], [1.0])
        assert b'junk' not in encoded
        assert len(encoded) == len(encode_joint_state(0, 0, 'base_link', ['base_link'], [1.0]))
        back = deserialize_message(encoded, JointState)
        assert (back.header.frame_id, back.name) == ('base_link', ['base_link'])
    command = encode_float64_multi_array((1.0, 2.0), 'tag\0junk')
    assert b'junk' not in command
    assert deserialize_message(command, Float64MultiArray).layout.dim[0].label == 'tag'


def test_what_is_not_read_is_left_to_rclpy():
    # rclpy's bytes may end in padding; the encoder's end at the last field. Every strict prefix
    # of those is too short for its last field: cut short, which rclpy cannot read either (no
    # guess from a cut message).
    state = JointStateEncoder(['a', 'b'], 'f').encode(1, 2, (1.0, 2.0), (3.0, 4.0), (5.0, 6.0))
    assert read_joint_state(state).__class__ is tuple
    assert read_joint_state(state[:1]) is None  # not even the encapsulation header
    for cut in range(2, len(state)):
        assert read_joint_state(state[:cut]) is TRUNCATED, cut
        assert rclpy_finds_broken(state[:cut], JointState), cut
    # Big-endian CDR (another DDS may send it): not read here, rclpy reads it.
    be = (b'\x00\x00\x00\x00' + struct.pack('>II', 0, 0) + struct.pack('>I', 2) + bytes(4)
          + struct.pack('>2d', 1.5, -2.5))
    assert read_float64_multi_array(be) is None
    assert list(deserialize_message(be, Float64MultiArray).data) == [1.5, -2.5]
    be_state = big_endian_joint_state(3, 4, ['a', 'b'], (1.0, 2.0), (3.0, 4.0))
    assert read_joint_state(be_state) is None
    assert fields_of(deserialize_message(be_state, JointState)) == fields_of(
        joint_state(3, 4, '', ['a', 'b'], [1.0, 2.0], [3.0, 4.0], []))
    # A string without its NUL, an empty string length: rclpy decides; a count beyond the
    # bytes: cut short.
    assert read_joint_state(b'\x00\x01\x00\x00' + bytes(8) + struct.pack('<I', 1) + b'x') is None
    assert read_joint_state(b'\x00\x01\x00\x00' + bytes(8) + struct.pack('<I', 0)) is None
    assert read_float64_multi_array(b'\x00\x01\x00\x00' + struct.pack('<III', 0, 0, 3)
                                    + bytes(16)) is TRUNCATED
    # counts beyond any bound and beyond the bytes: cut short, not left to rclpy's
    # deserializer, which writes a stderr line per such message and may go on with the
    # sequence empty (the Float64MultiArray below comes out with no dims and no data)
    for data, msg_type, read in (
            (b'\x00\x01\x00\x00' + struct.pack('<iII', 1, 0, 1) + bytes(4)
             + struct.pack('<I', 1000), JointState, read_joint_state),
            (b'\x00\x01\x00\x00' + struct.pack('<I', 10**6) + bytes(8), Float64MultiArray,
             read_float64_multi_array)):
        assert read(data) is TRUNCATED
        assert rclpy_finds_broken(data, msg_type)


@pytest.mark.parametrize('n', [MAX_FAST_LEN, MAX_FAST_LEN + 1])
def test_sequences_longer_than_the_bound_are_left_to_rclpy(n):
    long = [0.5] * n
    state = serialize_message(joint_state(0, 0, '', ['j'] * n, long, long, long))
    command = serialize_message(multi_array([('x', 1, 1)] * n, 0, long))
    assert (read_joint_state(state) is None) == (n > MAX_FAST_LEN)
    assert (read_float64_multi_array(command) is None) == (n > MAX_FAST_LEN)

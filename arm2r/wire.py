"""The closed loop's two messages in their wire form, read and written without rclpy.

``sensor_msgs/JointState`` (the simulator's ``joint_states``, which the controller reads) and
``std_msgs/Float64MultiArray`` (the controller's ``effort_controller/commands``, which the
simulator reads) travel as CDR: a 4-byte encapsulation header, then the fields in declaration
order, each aligned to its size counted from the end of the header (XCDR1; int32 / uint32 to
4 bytes, float64 to 8), a string as a uint32 length that counts its NUL, the UTF-8 bytes and
the NUL, a sequence as a uint32 count and its elements. ``rmw_fastrtps`` and
``rmw_cyclonedds`` write these types so, little-endian (header ``00 01``).

Why by hand: rclpy converts every message to and from Python objects through the generated
classes (``__init__``, a checked setter per field, nested ``Header`` / ``Time`` /
``MultiArrayLayout`` / ``MultiArrayDimension`` objects); on the closed loop that is the larger
share of each process's per-message work (docs/benchmarks.md, "The wire form"). The nodes
subscribe with ``raw=True`` and publish bytes; these functions are their only codec, pinned to
rclpy's ``serialize_message`` / ``deserialize_message`` by test/test_wire.py over random
messages. A reader returns None for anything but plain little-endian CDR of sequences of at
most ``max_len`` elements (a big-endian or XCDR2 peer, a huge message, a truncated or
malformed one): the caller then hands the bytes to rclpy's deserializer, which decodes what
rclpy can, and raises on what it cannot, so nothing is decided here that rclpy would decide
otherwise.

Units and conventions are the messages': stamps in (s, ns), positions in rad, velocities in
rad/s, efforts in N m, in the order of ``name``.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

#: The encapsulation header of little-endian plain CDR (XCDR1), options zero.
CDR_LE = b'\x00\x01\x00\x00'
#: The longest sequence a reader decodes itself (longer: None, for rclpy's deserializer).
MAX_FAST_LEN = 64

_U32 = struct.Struct('<I')
_read_u32 = _U32.unpack_from
_read_stamp = struct.Struct('<iI').unpack_from  # sec, nanosec
_read_dim_tail = struct.Struct('<II').unpack_from  # size, stride
_pack_stamp = struct.Struct('<iI').pack_into


def _read_string(data: bytes, pos: int) -> tuple[str, int] | None:
    """(text, end) of the CDR string at ``pos`` (4-aligned), None if malformed."""
    (length,) = _read_u32(data, pos)
    pos += 4
    end = pos + length
    if length == 0 or end > len(data) or data[end - 1] != 0:
        return None
    return data[pos:end - 1].decode(), end


def _read_doubles(data: bytes, pos: int, max_len: int) -> tuple[tuple[float, ...], int] | None:
    """(values, end) of the float64 sequence whose count is at ``pos`` (4-aligned)."""
    (count,) = _read_u32(data, pos)
    pos += 4
    if not count:
        return (), pos
    if count > max_len:
        return None
    if not pos & 4:  # 8-aligned from the end of the header (at byte 4): pos % 8 == 4
        pos += 4
    end = pos + 8 * count
    if end > len(data):
        return None
    return struct.unpack_from(f'<{count}d', data, pos), end


def read_joint_state(data: bytes, max_len: int = MAX_FAST_LEN) -> tuple | None:
    """``sensor_msgs/JointState`` from its CDR bytes: (sec, nanosec, frame_id, name, position,
    velocity, effort), ``name`` a list of str, the arrays tuples of float; None when it is not
    plain little-endian CDR, a sequence has more than ``max_len`` elements, or it is malformed
    (then use rclpy's deserializer)."""
    if data[:2] != b'\x00\x01':
        return None
    try:
        sec, nanosec = _read_stamp(data, 4)
        frame = _read_string(data, 12)
        if frame is None:
            return None
        frame_id, pos = frame
        pos = (pos + 3) & ~3
        (count,) = _read_u32(data, pos)
        if count > max_len:
            return None
        pos += 4
        names = []
        for _ in range(count):
            item = _read_string(data, (pos + 3) & ~3)
            if item is None:
                return None
            name, pos = item
            names.append(name)
        arrays = []
        for _ in range(3):
            item = _read_doubles(data, (pos + 3) & ~3, max_len)
            if item is None:
                return None
            values, pos = item
            arrays.append(values)
    except (struct.error, UnicodeDecodeError):
        return None
    return (sec, nanosec, frame_id, names, *arrays)


def read_float64_multi_array(data: bytes, max_len: int = MAX_FAST_LEN) -> tuple | None:
    """``std_msgs/Float64MultiArray`` from its CDR bytes: (dims, data_offset, data), ``dims``
    a tuple of (label, size, stride), ``data`` a tuple of float; None as
    :func:`read_joint_state`."""
    if data[:2] != b'\x00\x01':
        return None
    try:
        (count,) = _read_u32(data, 4)
        if count > max_len:
            return None
        pos = 8
        dims = []
        for _ in range(count):
            item = _read_string(data, pos)
            if item is None:
                return None
            label, pos = item
            pos = (pos + 3) & ~3
            size, stride = _read_dim_tail(data, pos)
            pos += 8
            dims.append((label, size, stride))
        (data_offset,) = _read_u32(data, pos)
        item = _read_doubles(data, pos + 4, max_len)
    except (struct.error, UnicodeDecodeError):
        return None
    if item is None:
        return None
    return tuple(dims), data_offset, item[0]


def _put_string(buf: bytearray, text: str) -> None:
    """Append a CDR string at the next 4-byte boundary."""
    buf.extend(bytes(-len(buf) % 4))
    raw = text.encode()
    buf.extend(_U32.pack(len(raw) + 1))
    buf.extend(raw)
    buf.append(0)


class JointStateEncoder:
    """CDR bytes of a ``sensor_msgs/JointState`` of fixed ``names`` and ``frame_id``: built
    once, then :meth:`encode` writes the stamp and the three arrays (one value per name each)
    into the prepared bytes."""

    def __init__(self, names: Sequence[str], frame_id: str = '') -> None:
        buf = bytearray(CDR_LE)
        buf.extend(bytes(8))  # the stamp, written by encode
        _put_string(buf, frame_id)
        buf.extend(bytes(-len(buf) % 4))
        buf.extend(_U32.pack(len(names)))
        for name in names:
            _put_string(buf, name)
        self._n = n = len(names)
        # The arrays: each a count (4-aligned) and n doubles (8-aligned from the header's end);
        # with n == 0 there is no alignment before the doubles that are not there.
        fmt = '<'
        offset = start = len(buf) + (-len(buf) % 4)
        for _ in range(3):
            fmt += 'I'
            offset += 4
            if n and offset % 8 != 4:
                fmt += '4x'
                offset += 4
            fmt += f'{n}d'
            offset += 8 * n
        self._tail = struct.Struct(fmt)
        self._tail_at = start
        buf.extend(bytes(offset - len(buf)))
        self._buf = buf

    def encode(self, sec: int, nanosec: int, position: Sequence[float],
               velocity: Sequence[float], effort: Sequence[float]) -> bytes:
        """The message stamped (``sec``, ``nanosec``) with these arrays (len(names) each)."""
        buf, n = self._buf, self._n
        _pack_stamp(buf, 4, sec, nanosec)
        self._tail.pack_into(buf, self._tail_at, n, *position, n, *velocity, n, *effort)
        return bytes(buf)


_DIM_AND_TWO_DOUBLES = (struct.Struct('<IIII2d'), struct.Struct('<IIII4x2d'))


def encode_float64_multi_array(data: tuple[float, float], label: str, size: int = 2,
                               stride: int = 2) -> bytes:
    """CDR bytes of a ``std_msgs/Float64MultiArray`` of two values and one dimension
    ``{label, size, stride}``, ``data_offset`` 0: the controller's tagged command."""
    raw = label.encode()
    head = b''.join((CDR_LE, _U32.pack(1), _U32.pack(len(raw) + 1), raw, b'\0',
                     bytes(-(len(raw) + 1) % 4)))
    # size, stride, data_offset, count (16 bytes from a 4-aligned start), then the doubles
    # 8-aligned from the header's end: padded when that start is 4 past an 8-boundary.
    tail = _DIM_AND_TWO_DOUBLES[(len(head) - 4) % 8 != 0]
    return head + tail.pack(size, stride, 0, 2, data[0], data[1])

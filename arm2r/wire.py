"""The loop's messages in their wire form (CDR bytes), read and written without rclpy.

``sensor_msgs/JointState`` (the simulator's ``joint_states``, which the controller and the
kinematics node read, and the IK answers), ``std_msgs/Float64MultiArray`` (the controller's
``effort_controller/commands``, which the simulator reads) and ``geometry_msgs/PoseStamped`` (IK
requests, read) travel as CDR: a 4-byte encapsulation header, then the fields in declaration
order, each aligned to its size counted from the end of the header (XCDR1; int32 / uint32 to
4 bytes, float64 to 8), a string as a uint32 length that counts its NUL, the UTF-8 bytes and
the NUL, a sequence as a uint32 count and its elements. ``rmw_fastrtps`` writes these types so
on a little-endian machine (header ``00 01``). A string is a C string to rclpy: read up to its
first NUL, written up to the first NUL of the Python str; so here.

Why by hand: rclpy converts every message to and from Python objects through the generated
classes (``__init__``, a checked setter per field, nested ``Header`` / ``Time`` /
``MultiArrayLayout`` / ``MultiArrayDimension`` objects); on the closed loop that is the larger
share of each process's per-message work (docs/benchmarks.md, "The wire form"). The nodes
subscribe with ``raw=True`` and publish bytes; these functions are their only codec, pinned to
rclpy's ``serialize_message`` / ``deserialize_message`` by test/test_wire.py over random
messages. A reader returns None for anything but plain little-endian CDR of sequences of at
most ``max_len`` elements (a big-endian or XCDR2 peer, a huge message, a malformed one): the
caller then hands the bytes to rclpy's deserializer, which decodes what rclpy can, and raises
on what it cannot, so nothing is decided here that rclpy would decide otherwise, with one
exception: bytes that end before a field they announce are :data:`TRUNCATED`, malformed,
where rclpy's deserializer may read a sequence running past the end as empty.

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
#: What a reader returns for bytes that end before a field they announce (a cut message, a
#: string or sequence longer than what follows): malformed, rejected without asking rclpy.
#: rclpy's deserializer finds them broken too: it raises, or writes "sequence size exceeds
#: remaining buffer" to stderr (one line per message) and reads that sequence as empty, a
#: lenient reading not followed here (a message announcing more than it holds is no message).
TRUNCATED = 'truncated'


class _CutShortError(Exception):
    """The bytes end before the field being read."""

_U32 = struct.Struct('<I')
_read_u32 = _U32.unpack_from
_read_dim_tail = struct.Struct('<II').unpack_from  # size, stride
_STAMP = struct.Struct('<iI')  # sec, nanosec
_pack_stamp = _STAMP.pack_into
_pack_stamp_bytes = _STAMP.pack


def _read_string(data: bytes, pos: int) -> tuple[str, int] | None:
    """(text, end) of the CDR string at ``pos`` (4-aligned), None if malformed."""
    (length,) = _read_u32(data, pos)
    pos += 4
    end = pos + length
    if end > len(data):
        raise _CutShortError
    if length == 0 or data[end - 1] != 0:
        return None
    # rclpy reads a C string: up to its first NUL (the terminator, or one before it)
    return data[pos:data.find(0, pos, end)].decode(), end


def _read_doubles(data: bytes, pos: int, max_len: int) -> tuple[tuple[float, ...], int] | None:
    """(values, end) of the float64 sequence whose count is at ``pos`` (4-aligned)."""
    (count,) = _read_u32(data, pos)
    pos += 4
    if not count:
        return (), pos
    if 8 * count > len(data) - pos:
        raise _CutShortError  # whatever the alignment, the values cannot all be there
    if count > max_len:
        return None
    if not pos & 4:  # 8-aligned from the end of the header (at byte 4): pos % 8 == 4
        pos += 4
    end = pos + 8 * count
    if end > len(data):
        raise _CutShortError
    return struct.unpack_from(f'<{count}d', data, pos), end


def _read_header(data: bytes) -> tuple[int, int, str, int] | None:
    """(sec, nanosec, frame_id, end) of a std_msgs/Header at the start of plain little-endian
    CDR ``data``; None when it is not that or the frame is malformed."""
    if data[:2] != b'\x00\x01':
        return None
    sec, nanosec = _STAMP.unpack_from(data, 4)
    frame = _read_string(data, 12)
    return None if frame is None else (sec, nanosec, *frame)


def read_joint_state(data: bytes, max_len: int = MAX_FAST_LEN) -> tuple | None:
    """``sensor_msgs/JointState`` from its CDR bytes: (sec, nanosec, frame_id, name, position,
    velocity, effort), ``name`` a list of str, the arrays tuples of float; :data:`TRUNCATED`
    when the bytes end before a field; None when it is not plain little-endian CDR, a sequence
    has more than ``max_len`` elements, or it is otherwise malformed (then use rclpy's
    deserializer)."""
    try:
        header = _read_header(data)
        if header is None:
            return None
        sec, nanosec, frame_id, pos = header
        pos = (pos + 3) & ~3
        (count,) = _read_u32(data, pos)
        pos += 4
        if 4 * count > len(data) - pos:  # each name is at least its 4-byte length
            raise _CutShortError
        if count > max_len:
            return None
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
    except (struct.error, _CutShortError):
        return TRUNCATED
    except UnicodeDecodeError:
        return None
    return (sec, nanosec, frame_id, names, *arrays)


_read_pose = struct.Struct('<7d').unpack_from  # position x, y, z; orientation x, y, z, w


def read_pose_stamped(data: bytes) -> tuple | None:
    """``geometry_msgs/PoseStamped`` from its CDR bytes: (sec, nanosec, frame_id, (x, y, z),
    (qx, qy, qz, qw)) in m and as a quaternion; :data:`TRUNCATED` or None as
    :func:`read_joint_state`."""
    try:
        header = _read_header(data)
        if header is None:
            return None
        sec, nanosec, frame_id, pos = header
        pos += -(pos - 4) % 8  # the doubles, 8-aligned from the end of the header
        values = _read_pose(data, pos)
    except (struct.error, _CutShortError):
        return TRUNCATED
    except UnicodeDecodeError:
        return None
    return sec, nanosec, frame_id, values[:3], values[3:]


def read_float64_multi_array(data: bytes, max_len: int = MAX_FAST_LEN) -> tuple | None:
    """``std_msgs/Float64MultiArray`` from its CDR bytes: (dims, data_offset, data), ``dims``
    a tuple of (label, size, stride), ``data`` a tuple of float; :data:`TRUNCATED` or None as
    :func:`read_joint_state`."""
    if data[:2] != b'\x00\x01':
        return None
    try:
        (count,) = _read_u32(data, 4)
        pos = 8
        if 12 * count > len(data) - pos:  # each dim is at least a label length, size, stride
            raise _CutShortError
        if count > max_len:
            return None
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
    except (struct.error, _CutShortError):
        return TRUNCATED
    except UnicodeDecodeError:
        return None
    if item is None:
        return None
    return tuple(dims), data_offset, item[0]


def _put_string(buf: bytearray, text: str) -> None:
    """Append a CDR string at the next 4-byte boundary: ``text`` up to its first NUL, as
    rclpy writes a Python str (a C string)."""
    buf.extend(bytes(-len(buf) % 4))
    raw = text.partition('\0')[0].encode()
    buf.extend(_U32.pack(len(raw) + 1))
    buf.extend(raw)
    buf.append(0)


def _put_doubles(buf: bytearray, values: Sequence[float]) -> int:
    """Append a float64 sequence (its count 4-aligned, the values 8-aligned from the end of the
    header, at byte 4; an empty one has no alignment for values it does not have); return
    where its values start."""
    buf.extend(bytes(-len(buf) % 4))
    buf.extend(_U32.pack(len(values)))
    if values and len(buf) % 8 != 4:
        buf.extend(bytes(4))
    start = len(buf)
    buf.extend(struct.pack(f'<{len(values)}d', *values))
    return start


def _joint_state_bytes(sec: int, nanosec: int, frame_id: str, names: Sequence[str],
                       arrays: Sequence[Sequence[float]]) -> tuple[bytearray, list[int]]:
    """The CDR bytes of a JointState (``arrays``: position, velocity, effort) and where each
    array's values start."""
    buf = bytearray(CDR_LE)
    buf.extend(_pack_stamp_bytes(sec, nanosec))
    _put_string(buf, frame_id)
    buf.extend(bytes(-len(buf) % 4))
    buf.extend(_U32.pack(len(names)))
    for name in names:
        _put_string(buf, name)
    return buf, [_put_doubles(buf, values) for values in arrays]


class JointStateEncoder:
    """CDR bytes of ``sensor_msgs/JointState`` messages of fixed ``names``, ``frame_id`` and
    array sizes (``sizes``: position, velocity, effort; default one value per name each): the
    bytes are laid out once, and :meth:`encode` writes the stamp and the values into them."""

    def __init__(self, names: Sequence[str], frame_id: str = '',
                 sizes: Sequence[int] | None = None) -> None:
        sizes = (len(names),) * 3 if sizes is None else tuple(sizes)
        self._buf, starts = _joint_state_bytes(0, 0, frame_id, names,
                                               [(0.0,) * k for k in sizes])
        (self._pack_p, self._p), (self._pack_v, self._v), (self._pack_e, self._e) = (
            (struct.Struct(f'<{k}d').pack_into, start) for k, start in zip(sizes, starts,
                                                                            strict=True))

    def encode(self, sec: int, nanosec: int, position: Sequence[float] = (),
               velocity: Sequence[float] = (), effort: Sequence[float] = ()) -> bytes:
        """The message stamped (``sec``, ``nanosec``) with these arrays, each of its size
        (struct.error otherwise)."""
        buf = self._buf
        _pack_stamp(buf, 4, sec, nanosec)
        self._pack_p(buf, self._p, *position)
        self._pack_v(buf, self._v, *velocity)
        self._pack_e(buf, self._e, *effort)
        return bytes(buf)


class JointStateLayouts:
    """:class:`JointStateEncoder` s of fixed ``names``, one per (frame_id, array sizes) met,
    for messages whose frame and sizes vary from one to the next (the IK answers: the request's
    frame; a solution or nothing). At most ``max_layouts`` are kept (all dropped when full), so
    peers sending ever new frames cost bounded memory."""

    def __init__(self, names: Sequence[str], max_layouts: int = 16) -> None:
        self._names = tuple(names)
        self._max = max_layouts
        self._encoders: dict[tuple[str, tuple[int, int, int]], JointStateEncoder] = {}

    def __len__(self) -> int:
        """How many layouts are kept."""
        return len(self._encoders)

    def encode(self, sec: int, nanosec: int, frame_id: str, position: Sequence[float] = (),
               velocity: Sequence[float] = (), effort: Sequence[float] = ()) -> bytes:
        """CDR bytes of the JointState stamped (``sec``, ``nanosec``) in ``frame_id``."""
        key = frame_id, (len(position), len(velocity), len(effort))
        encoder = self._encoders.get(key)
        if encoder is None:
            if len(self._encoders) >= self._max:
                self._encoders.clear()
            encoder = self._encoders[key] = JointStateEncoder(self._names, frame_id, key[1])
        return encoder.encode(sec, nanosec, position, velocity, effort)


def encode_joint_state(sec: int, nanosec: int, frame_id: str, names: Sequence[str],
                       position: Sequence[float], velocity: Sequence[float] = (),
                       effort: Sequence[float] = ()) -> bytes:
    """CDR bytes of a ``sensor_msgs/JointState`` stamped (``sec``, ``nanosec``); for many
    messages of one layout, :class:`JointStateEncoder` lays the bytes out once."""
    sizes = (len(position), len(velocity), len(effort))
    return JointStateEncoder(names, frame_id, sizes).encode(sec, nanosec, position, velocity,
                                                            effort)


_DIM_AND_TWO_DOUBLES = (struct.Struct('<IIII2d'), struct.Struct('<IIII4x2d'))


def encode_float64_multi_array(data: tuple[float, float], label: str, size: int = 2,
                               stride: int = 2) -> bytes:
    """CDR bytes of a ``std_msgs/Float64MultiArray`` of two values and one dimension
    ``{label, size, stride}``, ``data_offset`` 0: the controller's tagged command (``label`` up
    to its first NUL, as rclpy writes it)."""
    raw = label.partition('\0')[0].encode()
    head = b''.join((CDR_LE, _U32.pack(1), _U32.pack(len(raw) + 1), raw, b'\0',
                     bytes(-(len(raw) + 1) % 4)))
    # size, stride, data_offset, count (16 bytes from a 4-aligned start), then the doubles
    # 8-aligned from the header's end: padded when that start is 4 past an 8-boundary.
    tail = _DIM_AND_TWO_DOUBLES[(len(head) - 4) % 8 != 0]
    return head + tail.pack(size, stride, 0, 2, data[0], data[1])

"""MCAP bags as rosbag2 (Jazzy) writes them, without ROS: writing, validating reading, schemas.

File layout written by :class:`BagWriter` (what rosbag2's MCAP storage plugin writes, so
``ros2 bag``, Foxglove and the ``rosbags`` package read it):

* MCAP profile ``ros2``; one Schema per message type, named ``pkg/msg/Type``, encoding
  ``ros2msg``, whose text is the full concatenated definition of :func:`message_definition`.
* One Channel per topic, message encoding ``cdr``, metadata ``offered_qos_profiles`` (the
  publishers' QoS as a YAML list, rosbag2 metadata version 9: policy names as strings) and
  ``topic_type_hash`` (``RIHS01_<sha256 hex>``).
* Messages hold the exact CDR bytes received from the middleware. ``log_time`` is the receive
  time (ns since the epoch of the recording clock); ``publish_time`` defaults to ``log_time``.
* Chunked, zstd-compressed, with chunk CRCs and a data-section CRC. A chunk is closed and flushed
  to the OS when it holds ``chunk_size`` bytes or is ``flush_interval`` seconds old, so a
  recorder killed with SIGKILL leaves every closed chunk readable.
* A ``rosbag2`` Metadata record (key ``serialized_metadata``) at open and again at close, as
  rosbag2 writes, so rosbag2 knows the QoS YAML uses version-9 strings.

Reading (:class:`BagReader`, :func:`read_messages`, :func:`bag_summary`) streams the file
record by record, checks every CRC present and never trusts the summary section, so a truncated
or bit-flipped file yields everything that is still readable and then reports what was wrong.
A bag is one ``.mcap`` file or a rosbag2 bag directory (what ``ros2 bag record`` writes:
``metadata.yaml`` and the split files it lists, :func:`bag_files`), read as one bag over its
files in order. Topic names select with or without their leading slash (:func:`topic_key`).

Only the standard library and the ``mcap`` package (with its ``zstandard``/``lz4``
dependencies) are used; no rclpy.
"""

from __future__ import annotations

import functools
import importlib.util
import io
import json
import os
import re
import struct
import sys
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Footer, Header, Metadata, Schema, Statistics
from mcap.writer import CompressionType, IndexType
from mcap.writer import LIBRARY_IDENTIFIER as _MCAP_LIBRARY
from mcap.writer import Writer as _McapWriter

from arm2r.stamps import NS_PER_S

PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
LIBRARY = f'arm2r-bag/0.1.0 ({_MCAP_LIBRARY})'
ROSBAG2_METADATA_VERSION = 9
MAGIC = b'\x89MCAP0\r\n'
DEFINITION_SEPARATOR = '=' * 80

DEFAULT_CHUNK_SIZE = 256 * 1024
DEFAULT_FLUSH_INTERVAL = 1.0

# rmw's "infinite" duration (RMW_DURATION_INFINITE), as rosbag2 writes it: sec and nsec parts.
INFINITE_NS = 9223372036854775807

_PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string',
})
# The same two patterns rosbag2_storage_mcap uses, so the dependency set (and thus the text)
# matches what rosbag2 writes: a type name, and the leading type token of each .msg line.
_TYPE_NAME_RE = re.compile(r'^([a-zA-Z][a-zA-Z0-9_]*)/((?:msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$')
_MSG_FIELD_TYPE_RE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_MAX_DEFINITION_DEPTH = 50


class BagError(Exception):
    """A bag cannot be read or written; the message says which file and why, in one line."""


#: The file that makes a directory a rosbag2 bag.
METADATA_FILE = 'metadata.yaml'
_SPLIT_INDEX_RE = re.compile(r'_(\d+)\.mcap$')


def topic_key(topic: str) -> str:
    """The name a topic is selected by: with one leading slash (``joint_states`` and
    ``/joint_states`` select the same topic, however the bag recorded it, as ``ros2 bag play
    --topics`` resolves relative names in the root namespace).

    Example:
        >>> topic_key('joint_states'), topic_key('/joint_states')
        ('/joint_states', '/joint_states')

    """
    return '/' + topic.lstrip('/')


def _rosbag2_file_list(directory: Path) -> list[str]:
    """``relative_file_paths`` of a bag directory's metadata.yaml (storage ``mcap`` only)."""
    import yaml  # PyYAML: a dependency of rclpy

    where = directory / METADATA_FILE
    try:
        document = yaml.safe_load(where.read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        reason = getattr(exc, 'strerror', None) or str(exc).splitlines()[0]
        raise BagError(f'cannot read {where}: {reason}') from None
    info = document.get('rosbag2_bagfile_information') if isinstance(document, dict) else None
    if not isinstance(info, dict):
        raise BagError(f'{where} is not rosbag2 metadata (no rosbag2_bagfile_information)')
    storage = info.get('storage_identifier', 'mcap')
    if storage != 'mcap':
        raise BagError(f'{directory} is a {storage!r} bag; only mcap storage is read')
    if info.get('compression_mode') not in (None, '', 'MESSAGE'):
        raise BagError(f'{directory} is file-compressed ({info.get("compression_format")}, '
                       f'mode {info.get("compression_mode")}); decompress its files first')
    files = info.get('relative_file_paths')
    if not isinstance(files, list) or not files or not all(isinstance(f, str) for f in files):
        raise BagError(f'{where} lists no relative_file_paths')
    return files


def bag_files(path: str | os.PathLike) -> list[Path]:
    """The MCAP files of a bag, in reading order.

    A file: ``[path]``. A rosbag2 bag directory: the ``relative_file_paths`` of its
    ``metadata.yaml`` in the order listed (a split bag's parts, as ``ros2 bag play`` reads
    them; a path is taken relative to the directory, else by its file name, as older rosbag2
    versions wrote the directory name in front); without a metadata.yaml, its ``*.mcap`` files
    by split index (``<name>_<i>.mcap``, as ``ros2 bag reindex`` orders them). A missing path,
    a listed file that does not exist and a directory without MCAP files are a BagError.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such file')
    if not path.is_dir():
        return [path]
    if (path / METADATA_FILE).is_file():
        files = []
        for name in _rosbag2_file_list(path):
            candidates = [path / name, path / Path(name).name]
            found = next((c for c in candidates if c.is_file()), None)
            if found is None:
                raise BagError(f'{path}/{METADATA_FILE} lists {name}, which is not in {path}')
            files.append(found)
        return files
    files = sorted(path.glob('*.mcap'), key=lambda f: (
        int(m.group(1)) if (m := _SPLIT_INDEX_RE.search(f.name)) else -1, f.name))
    if not files:
        raise BagError(f'{path} is a directory with neither {METADATA_FILE} nor .mcap files')
    return files


# ---------------------------------------------------------------------------------------------
# Message definitions


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """Split ``pkg/msg/Type`` (or ``pkg/Type``) into ``(pkg, 'msg', 'Type')``.

    Example:
        >>> split_type_name('sensor_msgs/msg/JointState')
        ('sensor_msgs', 'msg', 'JointState')
        >>> split_type_name('std_msgs/Header')
        ('std_msgs', 'msg', 'Header')

    """
    match = _TYPE_NAME_RE.match(type_name)
    if match is None:
        raise BagError(f'not a ROS message type name: {type_name!r} (expected pkg/msg/Type)')
    return match.group(1), (match.group(2) or 'msg/').rstrip('/'), match.group(3)


def interface_search_paths(package: str) -> list[Path]:
    """Directories that may hold ``<package>``'s share folder, best first.

    1. ``$AMENT_PREFIX_PATH`` entries (a sourced ROS install or colcon workspace),
    2. the install prefix of the package's Python module (``<prefix>/lib/pythonX.Y/site-packages
       /<package>`` -> ``<prefix>``), which covers venvs with ROS wheels from PyPI,
    3. ``sys.prefix``.

    Example:
        >>> any((p / 'share' / 'std_msgs').is_dir() for p in interface_search_paths('std_msgs'))
        True

    """
    prefixes: list[Path] = []
    for entry in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if entry:
            prefixes.append(Path(entry))
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        spec = None
    if spec is not None:
        locations = list(spec.submodule_search_locations or [])
        if spec.origin and not locations:
            locations = [str(Path(spec.origin).parent)]
        for location in locations:
            # Walk up from .../site-packages/<package> to the first folder that has share/<pkg>.
            for parent in list(Path(location).resolve().parents)[:5]:
                if (parent / 'share' / package).is_dir():
                    prefixes.append(parent)
                    break
    prefixes.append(Path(sys.prefix))
    unique: list[Path] = []
    for prefix in prefixes:
        if prefix not in unique:
            unique.append(prefix)
    return unique


def interface_file(type_name: str, extension: str = '.msg') -> Path:
    """Path of the installed interface file ``share/<pkg>/<msg|srv>/<Type><extension>``.

    Raises :class:`BagError` naming the places searched when it is not installed.

    Example:
        >>> interface_file('std_msgs/msg/Header').name
        'Header.msg'

    """
    package, namespace, name = split_type_name(type_name)
    prefixes = interface_search_paths(package)
    for prefix in prefixes:
        candidate = prefix / 'share' / package / namespace / f'{name}{extension}'
        if candidate.is_file():
            return candidate
    searched = ', '.join(str(p / 'share' / package) for p in prefixes)
    raise BagError(f'message type {type_name} is not installed (no {name}{extension} in '
                   f'{searched})')


def message_dependencies(text: str, package: str) -> set[str]:
    """Non-primitive field types used in a ``.msg`` text, as written, made absolute.

    A bare ``Type`` is in the same package: ``pkg/Type``. Comments and constants of primitive
    type are ignored (this is rosbag2's own rule: the first token of each line).

    Example:
        >>> sorted(message_dependencies('Point position\\nstd_msgs/Header header\\n', 'geo'))
        ['geo/Point', 'std_msgs/Header']

    """
    dependencies = set()
    for match in _MSG_FIELD_TYPE_RE.finditer(text):
        type_token = match.group(1)
        if type_token in _PRIMITIVE_TYPES:
            continue
        dependencies.add(type_token if '/' in type_token else f'{package}/{type_token}')
    return dependencies


@functools.lru_cache(maxsize=256)
def message_definition(type_name: str) -> str:
    """Full ``ros2msg`` definition of ``type_name`` as rosbag2 stores it in an MCAP Schema.

    The root ``.msg`` text verbatim, then for every nested type once, depth-first, with each
    message's dependencies in sorted order::

        <root text>\\n
        ================================================================================\\n
        MSG: pkg/Type\\n
        <its text>...

    Example:
        >>> text = message_definition('std_msgs/msg/Header')
        >>> text.count('MSG: '), 'MSG: builtin_interfaces/Time' in text
        (1, True)

    """
    seen: set[str] = set()

    def text_with_dependencies(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f'message definition of {type_name} nests deeper than '
                           f'{_MAX_DEFINITION_DEPTH} levels')
        text = interface_file(name).read_text(encoding='utf-8')
        result = text
        for dependency in sorted(message_dependencies(text, split_type_name(name)[0])):
            if dependency not in seen:
                seen.add(dependency)
                result += f'\n{DEFINITION_SEPARATOR}\nMSG: {dependency}\n'
                result += text_with_dependencies(dependency, depth - 1)
        return result

    return text_with_dependencies(type_name, _MAX_DEFINITION_DEPTH)


@functools.lru_cache(maxsize=256)
def type_hash(type_name: str) -> str:
    """RIHS01 type hash of an installed message type, from its ``.json`` next to the ``.msg``.

    Returns ``''`` when the package ships no type description (older ROS distributions).

    Example:
        >>> type_hash('std_msgs/msg/Header').startswith('RIHS01_')
        True

    """
    package, namespace, name = split_type_name(type_name)
    full_name = f'{package}/{namespace}/{name}'
    try:
        path = interface_file(full_name, '.json')
        description = json.loads(path.read_text(encoding='utf-8'))
    except (BagError, OSError, ValueError):
        return ''
    for entry in description.get('type_hashes', []):
        if entry.get('type_name') == full_name:
            return str(entry.get('hash_string', ''))
    return ''


# ---------------------------------------------------------------------------------------------
# QoS and metadata YAML (block style, as yaml-cpp dumps it for rosbag2)

_PLAIN_SCALAR_RE = re.compile(r'^[A-Za-z_/][A-Za-z0-9_/.\-]*$')
_YAML_KEYWORDS = frozenset({'true', 'false', 'yes', 'no', 'on', 'off', 'null', 'y', 'n'})


def _yaml_scalar(value: object) -> str:
    if value is None:
        return '~'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    text = str(value)
    if _PLAIN_SCALAR_RE.match(text) and text.lower() not in _YAML_KEYWORDS:
        return text
    return json.dumps(text)  # a JSON string is a valid YAML double-quoted scalar


class RawYaml(str):
    """A YAML document (e.g. a channel's QoS list) to embed as a node, not as a string."""


def _yaml_lines(value: object, indent: int) -> list[str]:
    pad = ' ' * indent
    if isinstance(value, dict):
        if not value:
            return [pad + '{}']
        lines = []
        for key, item in value.items():
            if isinstance(item, RawYaml):
                body = item.strip('\n').splitlines()
                if len(body) <= 1:
                    lines.append(f'{pad}{_yaml_scalar(key)}: {body[0] if body else "[]"}')
                else:
                    lines.append(f'{pad}{_yaml_scalar(key)}:')
                    lines.extend(f'{pad}  {line}' for line in body)
            elif isinstance(item, (dict, list)) and item:
                lines.append(f'{pad}{_yaml_scalar(key)}:')
                lines.extend(_yaml_lines(item, indent + (2 if isinstance(item, dict) else 0)))
            else:
                lines.append(f'{pad}{_yaml_scalar(key)}: {_yaml_inline(item)}')
        return lines
    if isinstance(value, list):
        if not value:
            return [pad + '[]']
        lines = []
        for item in value:
            if isinstance(item, (dict, list)) and item:
                sub = _yaml_lines(item, indent + 2)
                lines.append(f'{pad}- {sub[0].lstrip()}')
                lines.extend(sub[1:])
            else:
                lines.append(f'{pad}- {_yaml_inline(item)}')
        return lines
    return [pad + _yaml_scalar(value)]


def _yaml_inline(value: object) -> str:
    if isinstance(value, dict) and not value:
        return '{}'
    if isinstance(value, list) and not value:
        return '[]'
    return _yaml_scalar(value)


def to_yaml(value: object) -> str:
    """Block-style YAML of nested dicts, lists, strings, ints and bools (no trailing newline).

    Example:
        >>> print(to_yaml([{'depth': 10, 'deadline': {'sec': 1, 'nsec': 0}}]))
        - depth: 10
          deadline:
            sec: 1
            nsec: 0

    """
    return '\n'.join(_yaml_lines(value, 0))


def _duration_yaml(nanoseconds: int) -> dict[str, int]:
    nanoseconds = INFINITE_NS if nanoseconds >= INFINITE_NS else max(0, int(nanoseconds))
    sec, nsec = divmod(nanoseconds, NS_PER_S)
    return {'sec': sec, 'nsec': nsec}


@dataclass(frozen=True)
class QosRecord:
    """One publisher's offered QoS, as rosbag2 stores it (policy names lowercase, rmw style).

    ``history`` is ``keep_last``/``keep_all``/``system_default``/``unknown``; ``reliability``
    ``reliable``/``best_effort``/...; ``durability`` ``volatile``/``transient_local``/...;
    ``liveliness`` ``automatic``/``manual_by_topic``/...; durations in ns (``INFINITE_NS``
    for infinite).
    """

    history: str = 'keep_last'
    depth: int = 10
    reliability: str = 'reliable'
    durability: str = 'volatile'
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = 'automatic'
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def as_yaml_dict(self) -> dict:
        """The mapping rosbag2 writes for this profile (its key order)."""
        return {
            'history': self.history,
            'depth': int(self.depth),
            'reliability': self.reliability,
            'durability': self.durability,
            'deadline': _duration_yaml(self.deadline_ns),
            'lifespan': _duration_yaml(self.lifespan_ns),
            'liveliness': self.liveliness,
            'liveliness_lease_duration': _duration_yaml(self.liveliness_lease_duration_ns),
            'avoid_ros_namespace_conventions': bool(self.avoid_ros_namespace_conventions),
        }


def qos_profiles_yaml(profiles: Iterable[QosRecord]) -> str:
    """The ``offered_qos_profiles`` channel metadata: a YAML list, one entry per publisher.

    Example:
        >>> print(qos_profiles_yaml([QosRecord(depth=5)]).splitlines()[:4])
        ['- history: keep_last', '  depth: 5', '  reliability: reliable', '  durability: volatile']

    """
    return to_yaml([p.as_yaml_dict() for p in profiles])


# ---------------------------------------------------------------------------------------------
# Writing


@dataclass
class _ChannelState:
    channel_id: int
    topic: str
    type_name: str
    qos_yaml: str
    type_hash: str
    count: int = 0


class BagWriter:
    """Write one rosbag2-compatible MCAP file (see the module docstring for the layout).

    ``open(path)``, ``add_channel(topic, type_name, qos_yaml)`` once per topic, then
    ``write(topic, cdr_bytes, log_time_ns)``; ``close()`` writes the summary and index. A chunk
    is closed and flushed to the OS when it reaches ``chunk_size`` bytes or is older than
    ``flush_interval`` seconds (checked on each write and by :meth:`tick`), so after a crash
    every closed chunk is readable.

    Example:
        >>> import tempfile, os
        >>> path = os.path.join(tempfile.mkdtemp(), 'x.mcap')
        >>> with BagWriter(path) as bag:
        ...     _ = bag.add_channel('/chatter', 'std_msgs/msg/String')
        ...     bag.write('/chatter', b'\\x00\\x01\\x00\\x00\\x03\\x00\\x00\\x00hi\\x00', 1000)
        >>> bag_summary(path).message_count
        1

    """

    def __init__(self, path: str | os.PathLike | None = None, *,
                 chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_interval: float = DEFAULT_FLUSH_INTERVAL,
                 compression: str = 'zstd', overwrite: bool = False,
                 ros_distro: str | None = None) -> None:
        if chunk_size <= 0:
            raise BagError(f'chunk_size must be > 0 bytes (got {chunk_size})')
        if not flush_interval > 0:
            raise BagError(f'flush_interval must be > 0 s (got {flush_interval})')
        compressions = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                        'none': CompressionType.NONE}
        if compression not in compressions:
            raise BagError(f'unknown compression {compression!r} (use zstd, lz4 or none)')
        self.chunk_size = int(chunk_size)
        self.flush_interval = float(flush_interval)
        self.compression = compression
        self._compression_type = compressions[compression]
        self.overwrite = overwrite
        self.ros_distro = ros_distro or os.environ.get('ROS_DISTRO') or 'jazzy'
        self.path: Path | None = None
        self._stream = None
        self._writer: _McapWriter | None = None
        self._channels: dict[str, _ChannelState] = {}
        self._schemas: dict[str, int] = {}
        self._pending_bytes = 0
        self._chunk_started = 0.0
        self.message_count = 0
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self._closed = False
        if path is not None:
            self.open(path)

    # -- lifecycle

    def open(self, path: str | os.PathLike) -> None:
        """Create the file and write the MCAP header and the opening rosbag2 metadata."""
        if self._writer is not None or self._closed:
            raise BagError('BagWriter.open: this writer was already opened')
        self.path = Path(path)
        if self.path.exists() and not self.overwrite:
            raise BagError(f'{self.path} already exists (pass overwrite=True / --overwrite to '
                           'replace it)')
        try:
            self._stream = open(self.path, 'wb')  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise BagError(f'cannot create {self.path}: {exc.strerror or exc}') from None
        try:
            self._writer = _McapWriter(
                self._stream,
                chunk_size=1 << 62,  # chunks are closed here (size or age), never by mcap
                compression=self._compression_type,
                index_types=IndexType.ALL,
                enable_crcs=True,
                enable_data_crcs=True,
            )
        except Exception as exc:  # UnsupportedCompressionError: zstandard/lz4 not installed
            self._stream.close()
            raise BagError(f'cannot write {self.compression} chunks: {exc}') from None
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._write_rosbag2_metadata()
        self._stream.flush()

    def close(self) -> None:
        """Close the last chunk, write summary, index and footer, close the file (idempotent)."""
        if self._closed or self._writer is None:
            self._closed = True
            return
        self._closed = True
        try:
            self._writer.flush()
            self._write_rosbag2_metadata()
            self._writer.finish()
        finally:
            self._stream.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return self._writer is not None and not self._closed

    # -- content

    def add_channel(self, topic: str, type_name: str, qos_yaml: str = '', *,
                    topic_type_hash: str | None = None, definition: str | None = None) -> int:
        """Register ``topic`` with message type ``type_name`` (``pkg/msg/Type``); return its id.

        The schema text is :func:`message_definition` unless ``definition`` is given (e.g. for a
        type that is not installed here). Adding a topic again with the same type is a no-op.
        """
        self._require_open()
        existing = self._channels.get(topic)
        if existing is not None:
            if existing.type_name != type_name:
                raise BagError(f'topic {topic} is already in the bag with type '
                               f'{existing.type_name}, not {type_name}')
            return existing.channel_id
        split_type_name(type_name)
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            text = message_definition(type_name) if definition is None else definition
            schema_id = self._writer.register_schema(
                name=type_name, encoding=SCHEMA_ENCODING, data=text.encode('utf-8'))
            self._schemas[type_name] = schema_id
        if topic_type_hash is None:
            topic_type_hash = type_hash(type_name)
        metadata = {'offered_qos_profiles': qos_yaml, 'topic_type_hash': topic_type_hash}
        channel_id = self._writer.register_channel(
            topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=schema_id,
            metadata=metadata)
        self._channels[topic] = _ChannelState(channel_id, topic, type_name, qos_yaml,
                                              topic_type_hash)
        return channel_id

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None, sequence: int = 0) -> None:
        """Append one message (CDR bytes) on ``topic``, received at ``log_time_ns``."""
        self._require_open()
        channel = self._channels.get(topic)
        if channel is None:
            raise BagError(f'topic {topic} has no channel in the bag; call add_channel first')
        log_time_ns = int(log_time_ns)
        if log_time_ns < 0:
            raise BagError(f'log time must be >= 0 ns (got {log_time_ns} on {topic})')
        publish_time_ns = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        if self._pending_bytes == 0:
            self._chunk_started = time.monotonic()
        self._writer.add_message(channel_id=channel.channel_id, log_time=log_time_ns,
                                 data=bytes(data), publish_time=publish_time_ns,
                                 sequence=int(sequence) & 0xFFFFFFFF)
        channel.count += 1
        self.message_count += 1
        self.start_ns = log_time_ns if self.start_ns is None else min(self.start_ns, log_time_ns)
        self.end_ns = log_time_ns if self.end_ns is None else max(self.end_ns, log_time_ns)
        self._pending_bytes += len(data) + 31  # + message record header and index entry
        if (self._pending_bytes >= self.chunk_size
                or time.monotonic() - self._chunk_started >= self.flush_interval):
            self.flush()

    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        """Add an MCAP Metadata record ``name`` with string keys and values (e.g. run info)."""
        self._require_open()
        if not isinstance(name, str) or not name:
            raise BagError(f'metadata name must be a non-empty string (got {name!r})')
        bad = [k for k, v in values.items() if not isinstance(k, str) or not isinstance(v, str)]
        if bad:
            raise BagError(f'metadata {name!r}: keys and values must be strings (not {bad[0]!r})')
        self._writer.add_metadata(name, dict(values))
        self._stream.flush()

    def tick(self) -> None:
        """Close the open chunk if it is older than ``flush_interval`` (call it periodically)."""
        if (self.is_open and self._pending_bytes
                and time.monotonic() - self._chunk_started >= self.flush_interval):
            self.flush()

    def flush(self) -> None:
        """Close the open chunk (if any) and hand everything written so far to the OS."""
        self._require_open()
        self._writer.flush()
        self._pending_bytes = 0

    # -- state

    @property
    def topic_counts(self) -> dict[str, int]:
        """Messages written per topic, in the order the topics were added."""
        return {topic: channel.count for topic, channel in self._channels.items()}

    @property
    def bytes_written(self) -> int:
        """Bytes handed to the file so far (the open chunk is not counted until it closes)."""
        if self._stream is None or self._stream.closed:
            return self.path.stat().st_size if self.path and self.path.exists() else 0
        return self._stream.tell()

    def _require_open(self) -> None:
        if not self.is_open:
            raise BagError('the bag writer is not open (open() first, or already closed)')

    def _write_rosbag2_metadata(self) -> None:
        duration = 0 if self.start_ns is None else self.end_ns - self.start_ns
        start = 0 if self.start_ns is None else self.start_ns
        name = self.path.name if self.path else ''
        topics = [{
            'topic_metadata': {
                'name': c.topic,
                'type': c.type_name,
                'serialization_format': MESSAGE_ENCODING,
                # Metadata version 9 (Jazzy) stores the profiles as a list, not a string.
                'offered_qos_profiles': RawYaml(c.qos_yaml),
                'type_description_hash': c.type_hash,
            },
            'message_count': c.count,
        } for c in self._channels.values()]
        metadata = {
            'version': ROSBAG2_METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': self.message_count,
            'topics_with_message_count': topics,
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [name],
            'files': [{'path': name, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration},
                       'message_count': self.message_count}],
            'custom_data': {},
            'ros_distro': self.ros_distro,
        }
        self._writer.add_metadata('rosbag2', {'serialized_metadata': to_yaml(metadata)})


# ---------------------------------------------------------------------------------------------
# Reading

_OPCODE_NAMES = {int(op): op.name.lower() for op in Opcode}
_MESSAGE_HEADER = struct.Struct('<HIQQ')  # channel id, sequence, log time, publish time
_RECORD_HEADER = struct.Struct('<BQ')
_CHUNK_HEADER = struct.Struct('<QQQI')  # start, end, uncompressed size, uncompressed crc


@dataclass(frozen=True)
class ChannelInfo:
    """A topic of the bag: its channel and schema."""

    channel_id: int
    topic: str
    type_name: str
    message_encoding: str
    schema_encoding: str
    definition: str
    qos_yaml: str
    type_hash: str


class _CorruptRecordError(Exception):
    pass


def _parse(record_type, body: bytes):
    try:
        return record_type.read(ReadDataStream(io.BytesIO(body)))
    except Exception as exc:  # struct.error, EndOfFile, UnicodeDecodeError: a broken record
        raise _CorruptRecordError(f'{record_type.__name__} record does not parse ({exc})'
                                  ) from None


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        try:
            import zstandard
        except ImportError:
            raise _CorruptRecordError('zstd chunk, but the zstandard package is not installed'
                                 ) from None
        try:
            return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        except zstandard.ZstdError as exc:
            raise _CorruptRecordError(f'zstd data does not decompress ({exc})') from None
    if compression == 'lz4':
        try:
            import lz4.frame
        except ImportError:
            raise _CorruptRecordError('lz4 chunk, but the lz4 package is not installed') from None
        try:
            return lz4.frame.decompress(data)
        except (RuntimeError, ValueError) as exc:
            raise _CorruptRecordError(f'lz4 data does not decompress ({exc})') from None
    raise _CorruptRecordError(f'unknown chunk compression {compression!r}')


class BagReader:
    """Sequential, validating reader of a bag; survives truncation and corruption.

    ``path`` is an MCAP file or a rosbag2 bag directory (:func:`bag_files`: its split files are
    read one after the other, in the order metadata.yaml lists them, as one bag).
    :meth:`messages` yields ``(ChannelInfo, log_time_ns, publish_time_ns, data)`` in file order
    (log-time order inside each chunk). When it ends, ``complete`` says whether every file was
    whole and every check passed, and ``error`` (one line) says what was wrong otherwise; the
    messages yielded are all the readable ones. A file that is missing or is not MCAP at all
    raises :class:`BagError` at once.

    A topic in several files is one :class:`ChannelInfo` (the first file's; each file numbers
    its channels itself, so ``channel_id`` is this reader's, unique in the bag). ``header`` is
    the first file's, ``size`` the sum of the files' sizes.

    Checks: record framing against the file size, chunk decompression, chunk CRC and size,
    data-section CRC, summary CRC, footer and closing magic, messages on undeclared channels,
    and the summary's message count against the messages actually read.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.files = bag_files(self.path)
        for part in self.files:
            try:
                with open(part, 'rb') as handle:
                    magic = handle.read(len(MAGIC))
            except OSError as exc:
                raise BagError(f'cannot read {part}: {exc.strerror or exc}') from None
            if magic != MAGIC:
                what = 'is empty' if not magic else 'is not an MCAP file (bad magic)'
                raise BagError(f'{part} {what}')
        self.size = sum(part.stat().st_size for part in self.files)
        self.header: Header | None = None
        self.channels: dict[int, ChannelInfo] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.chunk_count = 0
        self.compressions: set[str] = set()
        self.complete = False
        self.errors: list[str] = []
        self._schemas: dict[int, Schema] = {}
        self._unknown_channel_messages = 0
        self._statistics: Statistics | None = None
        self.messages_read = 0
        # The file being read: its path and size, and its channel ids -> this reader's channels.
        self._part = self.files[0]
        self._part_size = 0
        self._local: dict[int, ChannelInfo] = {}
        self._by_key: dict[tuple[str, str, str], ChannelInfo] = {}

    @property
    def error(self) -> str | None:
        """The first problem found (one line), with a count of the others; None if none."""
        if not self.errors:
            return None
        more = len(self.errors) - 1
        return self.errors[0] + (f' (and {more} more problem{"s" * (more > 1)})' if more else '')

    def _fail(self, message: str) -> None:
        self.errors.append(message)

    def _add_schema(self, schema: Schema) -> None:
        self._schemas.setdefault(schema.id, schema)

    def _add_channel(self, channel: Channel) -> None:
        if channel.id in self._local:
            return
        schema = self._schemas.get(channel.schema_id)
        definition = ''
        if schema is not None:
            definition = schema.data.decode('utf-8', errors='replace')
        key = (channel.topic, schema.name if schema is not None else '',
               channel.message_encoding)
        if key in self._by_key:  # the same topic in an earlier file of the bag
            self._local[channel.id] = self._by_key[key]
            return
        channel_id = channel.id
        if channel_id in self.channels:
            channel_id = max(self.channels) + 1
        info = ChannelInfo(
            channel_id=channel_id,
            topic=channel.topic,
            type_name=schema.name if schema is not None else '',
            message_encoding=channel.message_encoding,
            schema_encoding=schema.encoding if schema is not None else '',
            definition=definition,
            qos_yaml=channel.metadata.get('offered_qos_profiles', ''),
            type_hash=channel.metadata.get('topic_type_hash', ''),
        )
        self.channels[channel_id] = info
        self._local[channel.id] = self._by_key[key] = info

    def _chunk_messages(self, offset: int, body: bytes) -> list[tuple[int, int, int, bytes]]:
        """Decode a chunk record body into ``(channel_id, log, publish, data)`` messages."""
        try:
            _, _, size, crc = _CHUNK_HEADER.unpack_from(body, 0)
            pos = _CHUNK_HEADER.size
            (name_length,) = struct.unpack_from('<I', body, pos)
            pos += 4
            compression = body[pos:pos + name_length].decode('utf-8')
            pos += name_length
            (data_length,) = struct.unpack_from('<Q', body, pos)
            pos += 8
        except (struct.error, UnicodeDecodeError) as exc:
            raise _CorruptRecordError(f'chunk header does not parse ({exc})') from None
        if pos + data_length > len(body):
            raise _CorruptRecordError('chunk data is longer than its record')
        self.compressions.add(compression or 'none')
        data = _decompress(compression, body[pos:pos + data_length], size)
        if len(data) != size:
            raise _CorruptRecordError(f'chunk holds {len(data)} bytes, its header says {size}')
        if crc != 0 and zlib.crc32(data) != crc:
            raise _CorruptRecordError('chunk CRC mismatch')
        messages = []
        pos = 0
        end = len(data)
        while pos < end:
            if pos + 9 > end:
                raise _CorruptRecordError('chunk ends inside a record header')
            opcode, length = _RECORD_HEADER.unpack_from(data, pos)
            pos += 9
            if pos + length > end:
                raise _CorruptRecordError('a record in the chunk runs past its end')
            if opcode == Opcode.MESSAGE:
                if length < _MESSAGE_HEADER.size:
                    raise _CorruptRecordError('message record too short')
                channel_id, _, log_time, publish_time = _MESSAGE_HEADER.unpack_from(data, pos)
                messages.append((channel_id, log_time, publish_time,
                                 data[pos + _MESSAGE_HEADER.size:pos + length]))
            elif opcode == Opcode.SCHEMA:
                self._add_schema(_parse(Schema, data[pos:pos + length]))
            elif opcode == Opcode.CHANNEL:
                self._add_channel(_parse(Channel, data[pos:pos + length]))
            pos += length
        messages.sort(key=lambda m: m[1])  # stable: file order among equal log times
        return messages

    def messages(self, topics: Iterable[str] | None = None
                 ) -> Iterator[tuple[ChannelInfo, int, int, bytes]]:
        """Yield every readable message (optionally only on ``topics``, matched by
        :func:`topic_key`), file after file; then set the status."""
        wanted = None if topics is None else {topic_key(t) for t in topics}
        self.errors = []
        self.messages_read = 0
        self._unknown_channel_messages = 0
        complete = True
        for part in self.files:
            self._part, self._part_size = part, part.stat().st_size
            self._schemas, self._local, self._statistics = {}, {}, None
            self.complete = False
            errors_before, read_before = len(self.errors), self.messages_read
            try:
                handle = open(part, 'rb')  # noqa: SIM115 - closed in finally
            except OSError as exc:
                raise BagError(f'cannot read {part}: {exc.strerror or exc}') from None
            try:
                yield from self._scan(handle, wanted)
            finally:
                handle.close()
            found = self.messages_read - read_before
            if (len(self.errors) == errors_before and self._statistics is not None
                    and wanted is None and self._statistics.message_count != found):
                self._fail(f'{part}: the summary counts {self._statistics.message_count} '
                           f'messages but {found} were found')
            complete = complete and self.complete
        if self._unknown_channel_messages:
            self._fail(f'{self._unknown_channel_messages} messages on undeclared channels '
                       'were skipped')
        self.complete = complete and not self.errors

    def _scan(self, handle, wanted: set[str] | None):
        handle.read(len(MAGIC))
        offset = len(MAGIC)
        data_crc = zlib.crc32(MAGIC)
        in_summary = False
        first = True
        while True:
            head = handle.read(9)
            if len(head) < 9:
                where = 'before its footer' if not head else 'inside a record header'
                self._fail(f'{self._part} is truncated: the file ends {where} at byte {offset} '
                           '(the recording did not finish)')
                return
            opcode, length = _RECORD_HEADER.unpack(head)
            name = _OPCODE_NAMES.get(opcode, f'opcode 0x{opcode:02x}')
            remaining = self._part_size - offset - 9
            if length > remaining:
                self._fail(f'{self._part} is truncated or corrupt: the {name} record at byte '
                           f'{offset} needs {length} bytes, only {max(remaining, 0)} are left')
                return
            body = handle.read(length)
            if len(body) != length:
                self._fail(f'{self._part} is truncated: short read at byte {offset}')
                return
            if opcode == Opcode.DATA_END:
                in_summary = True
            elif not in_summary:
                data_crc = zlib.crc32(body, zlib.crc32(head, data_crc))
            try:
                if first and opcode != Opcode.HEADER:
                    raise _CorruptRecordError('the file does not start with a header record')
                first = False
                if opcode == Opcode.HEADER:
                    header = _parse(Header, body)
                    self.header = self.header or header
                elif opcode == Opcode.CHUNK:
                    self.chunk_count += 1
                    for channel_id, log_time, publish_time, data in self._chunk_messages(
                            offset, body):
                        item = self._message(channel_id, log_time, publish_time, data, wanted)
                        if item is not None:
                            yield item
                elif opcode == Opcode.MESSAGE:
                    if length < _MESSAGE_HEADER.size:
                        raise _CorruptRecordError('message record too short')
                    channel_id, _, log_time, publish_time = _MESSAGE_HEADER.unpack_from(body)
                    item = self._message(channel_id, log_time, publish_time,
                                         body[_MESSAGE_HEADER.size:], wanted)
                    if item is not None:
                        yield item
                elif opcode == Opcode.SCHEMA:
                    self._add_schema(_parse(Schema, body))
                elif opcode == Opcode.CHANNEL:
                    self._add_channel(_parse(Channel, body))
                elif opcode == Opcode.METADATA:
                    record = _parse(Metadata, body)
                    self.metadata[record.name] = dict(record.metadata)
                elif opcode == Opcode.STATISTICS:
                    self._statistics = _parse(Statistics, body)
                elif opcode == Opcode.DATA_END:
                    (expected,) = struct.unpack_from('<I', body) if length >= 4 else (0,)
                    if expected != 0 and expected != data_crc:
                        self._fail(f'{self._part} is corrupt: data section CRC mismatch')
                elif opcode == Opcode.FOOTER:
                    self._finish(handle, head, body)
                    return
            except _CorruptRecordError as exc:
                self._fail(f'{self._part} is corrupt: {name} record at byte {offset}: {exc}'
                           + ('; its messages were skipped' if opcode == Opcode.CHUNK else ''))
            offset += 9 + length

    def _message(self, channel_id, log_time, publish_time, data, wanted):
        channel = self._local.get(channel_id)
        if channel is None:
            self._unknown_channel_messages += 1
            return None
        self.messages_read += 1
        if wanted is not None and topic_key(channel.topic) not in wanted:
            return None
        return channel, log_time, publish_time, bytes(data)

    def _finish(self, handle, head: bytes, body: bytes) -> None:
        footer: Footer = _parse(Footer, body)
        if footer.summary_crc != 0:
            crc = zlib.crc32(head + body[:16], self._summary_crc_seed(handle, footer))
            if crc != footer.summary_crc:
                self._fail(f'{self._part} is corrupt: summary CRC mismatch')
        if handle.read(len(MAGIC)) != MAGIC:
            self._fail(f'{self._part} is truncated or corrupt: no closing magic after the footer')
            return
        self.complete = True

    def _summary_crc_seed(self, handle, footer: Footer) -> int:
        if footer.summary_start == 0:
            return 0
        position = handle.tell()
        footer_start = position - 9 - 20  # footer: opcode, length, then a 20-byte body
        try:
            handle.seek(footer.summary_start)
            summary = handle.read(max(0, footer_start - footer.summary_start))
        finally:
            handle.seek(position)
        return zlib.crc32(summary)


def read_messages(path: str | os.PathLike, topics: Iterable[str] | None = None, *,
                  tolerant: bool = False) -> Iterator[tuple[str, str, int, bytes]]:
    """Yield ``(topic, type_name, log_time_ns, cdr_bytes)`` for every readable message.

    After the last readable message, a truncated or corrupt file raises :class:`BagError`
    (one-line reason) unless ``tolerant`` is true, in which case iteration just ends.

    Example:
        >>> import tempfile, os
        >>> path = os.path.join(tempfile.mkdtemp(), 'x.mcap')
        >>> with BagWriter(path) as bag:
        ...     _ = bag.add_channel('/a', 'std_msgs/msg/Empty')
        ...     bag.write('/a', b'\\x00\\x01\\x00\\x00\\x00', 5)
        >>> [(t, ty, ts) for t, ty, ts, _ in read_messages(path)]
        [('/a', 'std_msgs/msg/Empty', 5)]

    """
    reader = BagReader(path)
    for channel, log_time, _, data in reader.messages(topics):
        yield channel.topic, channel.type_name, log_time, data
    if reader.error and not tolerant:
        raise BagError(reader.error)


@dataclass
class TopicSummary:
    """Per-topic part of :class:`BagSummary`."""

    topic: str
    type_name: str
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    message_encoding: str = MESSAGE_ENCODING
    qos_yaml: str = ''
    type_hash: str = ''
    definition: str = ''

    @property
    def frequency_hz(self) -> float | None:
        """Mean message rate ``(count - 1) / (last - first)``; None below two distinct times."""
        if self.count < 2 or self.first_ns is None or self.last_ns <= self.first_ns:
            return None
        return (self.count - 1) * NS_PER_S / (self.last_ns - self.first_ns)


@dataclass
class BagSummary:
    """What :func:`bag_summary` found in a bag (from the messages read, not the index)."""

    path: str
    size_bytes: int
    profile: str
    library: str
    message_count: int
    start_ns: int | None
    end_ns: int | None
    topics: dict[str, TopicSummary] = field(default_factory=dict)
    chunk_count: int = 0
    compression: str = ''
    ros_distro: str = ''
    complete: bool = True
    error: str | None = None
    files: list[str] = field(default_factory=list)  # the MCAP files read, in order

    @property
    def duration_ns(self) -> int:
        """Time between the first and last message (ns); 0 for fewer than two messages."""
        if self.start_ns is None:
            return 0
        return self.end_ns - self.start_ns

    @property
    def duration_s(self) -> float:
        return self.duration_ns / NS_PER_S


_ROS_DISTRO_RE = re.compile(r'^ros_distro:\s*(\S+)\s*$', re.MULTILINE)


def bag_summary(path: str | os.PathLike, topics: Iterable[str] | None = None) -> BagSummary:
    """Read the whole bag and summarise it: time span, per-topic type, count and rate.

    Every record is read and checked, so this also validates the file: ``complete`` is False
    and ``error`` says why for a truncated or corrupt file (the counts then cover the readable
    part). A missing or non-MCAP file raises :class:`BagError`.

    Example:
        >>> import tempfile, os
        >>> path = os.path.join(tempfile.mkdtemp(), 'x.mcap')
        >>> with BagWriter(path) as bag:
        ...     _ = bag.add_channel('/a', 'std_msgs/msg/Empty')
        ...     for t in (0, 500_000_000, 1_000_000_000):
        ...         bag.write('/a', b'\\x00\\x01\\x00\\x00\\x00', t)
        >>> s = bag_summary(path)
        >>> s.message_count, s.duration_s, s.topics['/a'].frequency_hz
        (3, 1.0, 2.0)

    """
    reader = BagReader(path)
    per_topic: dict[str, TopicSummary] = {}
    start = end = None
    count = 0
    for channel, log_time, _, _ in reader.messages(topics):
        item = per_topic.get(channel.topic)
        if item is None:
            item = per_topic[channel.topic] = _topic_summary(channel)
        item.count += 1
        item.first_ns = log_time if item.first_ns is None else min(item.first_ns, log_time)
        item.last_ns = log_time if item.last_ns is None else max(item.last_ns, log_time)
        start = log_time if start is None else min(start, log_time)
        end = log_time if end is None else max(end, log_time)
        count += 1
    ordered: dict[str, TopicSummary] = {}
    wanted = None if topics is None else {topic_key(t) for t in topics}
    for channel in sorted(reader.channels.values(), key=lambda c: c.channel_id):
        if wanted is not None and topic_key(channel.topic) not in wanted:
            continue
        ordered.setdefault(channel.topic,
                           per_topic.get(channel.topic) or _topic_summary(channel))
    distro = ''
    serialized = reader.metadata.get('rosbag2', {}).get('serialized_metadata', '')
    match = _ROS_DISTRO_RE.search(serialized)
    if match:
        distro = match.group(1).strip('\'"')
    return BagSummary(
        path=str(reader.path),
        size_bytes=reader.size,
        profile=reader.header.profile if reader.header else '',
        library=reader.header.library if reader.header else '',
        message_count=count,
        start_ns=start,
        end_ns=end,
        topics=ordered,
        chunk_count=reader.chunk_count,
        compression=', '.join(sorted(reader.compressions)),
        ros_distro=distro,
        complete=reader.complete,
        error=reader.error,
        files=[str(part) for part in reader.files],
    )


def _topic_summary(channel: ChannelInfo) -> TopicSummary:
    return TopicSummary(topic=channel.topic, type_name=channel.type_name,
                        message_encoding=channel.message_encoding, qos_yaml=channel.qos_yaml,
                        type_hash=channel.type_hash, definition=channel.definition)

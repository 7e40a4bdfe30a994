"""
MCAP logs written the way rosbag2 writes them, and a reader that survives truncation.

Writing: profile `ros2`, one `ros2msg` schema per type (with its dependencies), `cdr`
messages, `offered_qos_profiles` channel metadata (rosbag2 Jazzy YAML), chunks with message
indexes and a summary with statistics. The run's scenario and parameters go into an MCAP
metadata record named `fwfr_takeoff` (values are JSON strings).

Reading: a streaming pass over the records, so that a file cut short by a killed run still
yields every message up to its last complete chunk (`LogData.truncated` says so).

Repair: `repair_log` rewrites such a file, keeping every complete record, as a complete
MCAP (summary, indexes, footer) that rosbags and the mcap tools accept.

The mcap library is imported by the functions that read or write: every node imports
this module (its LogError), and mcap's import costs a node about 0.08 s of its start-up.
"""
from __future__ import annotations

from typing import Any, cast, Optional

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path

from .cdr import TYPES, schema

METADATA_NAME = 'fwfr_takeoff'
_INFINITE = {'sec': 9223372036, 'nsec': 854775807}


class LogError(ValueError):
    """A log file that is missing, not MCAP, or lacks what is asked of it."""


def qos_profile_yaml(depth: int = 10, reliable: bool = True, transient_local: bool = False) -> str:
    """offered_qos_profiles value for one publisher, in rosbag2 Jazzy's YAML layout."""
    def duration(d):
        return f"    sec: {d['sec']}\n    nsec: {d['nsec']}\n"
    return ('- history: keep_last\n'
            f'  depth: {depth}\n'
            f"  reliability: {'reliable' if reliable else 'best_effort'}\n"
            f"  durability: {'transient_local' if transient_local else 'volatile'}\n"
            '  deadline:\n' + duration(_INFINITE)
            + '  lifespan:\n' + duration(_INFINITE)
            + '  liveliness: automatic\n'
            '  liveliness_lease_duration:\n' + duration(_INFINITE)
            + '  avoid_ros_namespace_conventions: false\n')


class _FlushingFile:
    """
    Binary file whose every write reaches the OS at once.

    The MCAP writer writes whole chunks and records, so a killed process leaves every
    complete chunk on disk.
    """

    def __init__(self, path):
        self._file = open(path, 'wb')

    def write(self, data):
        written = self._file.write(data)
        self._file.flush()
        return written

    def tell(self):
        return self._file.tell()

    def close(self):
        self._file.close()


class LogWriter:
    """Append-only MCAP writer. Use as a context manager; close() writes the summary."""

    def __init__(self, path, metadata: Optional[dict] = None, chunk_size: int = 64 * 1024,
                 flush_chunks: bool = False):
        from mcap.writer import CompressionType, Writer
        self.path = Path(path)
        self._stream = _FlushingFile(self.path) if flush_chunks else open(self.path, 'wb')
        self._writer = Writer(cast(Any, self._stream), chunk_size=chunk_size,
                              compression=CompressionType.NONE)
        self._writer.start(profile='ros2', library='fwfr_takeoff')
        self._schemas: dict = {}
        self._channels: dict = {}
        self._sequence: dict = {}
        self.closed = False
        if metadata:
            self.add_metadata(metadata)

    @classmethod
    def around(cls, writer, path) -> 'LogWriter':
        """Return a LogWriter adding to a started mcap Writer of path (its owner closes it)."""
        self = cls.__new__(cls)
        self.path, self._writer = Path(path), writer
        self._schemas, self._channels, self._sequence = {}, {}, {}
        self.closed = True   # the writer's owner finishes it
        return self

    def add_metadata(self, values: dict) -> None:
        """Write a `fwfr_takeoff` metadata record; a reader merges them in file order."""
        self._writer.add_metadata(METADATA_NAME,
                                  {key: json.dumps(value) for key, value in values.items()})

    def add_topic(self, topic: str, msgtype: str, qos_yaml: Optional[str] = None) -> int:
        if topic in self._channels:
            return self._channels[topic]
        if msgtype not in self._schemas:
            if msgtype not in TYPES:
                raise LogError(f'no schema for message type {msgtype}')
            self._schemas[msgtype] = self._writer.register_schema(
                name=msgtype, encoding='ros2msg', data=schema(msgtype).encode())
        channel = self._writer.register_channel(
            topic=topic, message_encoding='cdr', schema_id=self._schemas[msgtype],
            metadata={'offered_qos_profiles': qos_yaml or qos_profile_yaml()})
        self._channels[topic] = channel
        self._sequence[topic] = 0
        return channel

    def has_topic(self, topic: str) -> bool:
        """Tell whether add_topic has registered topic."""
        return topic in self._channels

    def write(self, topic: str, log_time_ns: int, data: bytes,
              publish_time_ns: Optional[int] = None):
        """Write one serialized message to a topic registered with add_topic."""
        self._sequence[topic] += 1
        self._writer.add_message(self._channels[topic], log_time=int(log_time_ns), data=data,
                                 publish_time=int(log_time_ns if publish_time_ns is None
                                                  else publish_time_ns),
                                 sequence=self._sequence[topic])

    def close(self):
        if not self.closed:
            self.closed = True
            self._writer.finish()
            self._stream.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclass
class LogData:
    """Messages per topic as (log_time_ns, cdr bytes), channel types, metadata, truncation."""

    path: Path
    messages: dict = field(default_factory=dict)
    types: dict = field(default_factory=dict)
    qos: dict = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    truncated: bool = False
    truncation_reason: str = ''

    def require(self, *topics):
        missing = [t for t in topics if not self.messages.get(t)]
        if missing:
            raise LogError(f"{self.path}: no messages on {', '.join(missing)}")

    @property
    def parameters(self) -> dict:
        return self.metadata.get('parameters', {})


class _ScanResult:
    """Where a streaming pass over an MCAP file stopped, and why."""

    def __init__(self, size: int):
        self.size = size                  # bytes in the file
        self.complete_bytes = 0           # bytes up to the end of the last complete record
        self.truncation_reason = ''


def _check_mcap(path) -> Path:
    """Return the path of an existing file that starts like MCAP (LogError otherwise)."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f'{path}: no such file')
    with open(path, 'rb') as stream:
        if stream.read(8) != b'\x89MCAP0\r\n':
            raise LogError(f'{path}: not an MCAP file (bad magic)')
    return path


def _scan(path, result: _ScanResult):
    """
    Yield every complete record of an MCAP file, the messages of complete chunks included.

    Stops quietly at the first record that is cut short or malformed; `result` then holds
    the reason and how many bytes were readable. `FileNotFoundError`/bad magic: `LogError`.
    """
    from mcap.exceptions import McapError
    from mcap.stream_reader import StreamReader
    with open(_check_mcap(path), 'rb') as stream:
        try:
            for record in StreamReader(stream).records:
                # the reader consumes whole top-level records, so the file position is the
                # end of the record (for messages: of the chunk) that produced this one
                result.complete_bytes = stream.tell()
                yield record
        except (McapError, EOFError, ValueError, KeyError, OSError, struct.error) as exc:
            result.truncation_reason = f'{type(exc).__name__}: {exc}'
            return
        result.complete_bytes = result.size   # the closing magic is not a record


def read_log(path) -> LogData:
    """Read every message of an MCAP file, tolerating a truncated end."""
    from mcap.records import Channel, Message, Metadata, Schema
    path = _check_mcap(path)
    log = LogData(path)
    schemas, channels = {}, {}
    scan = _ScanResult(path.stat().st_size)
    for record in _scan(path, scan):
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            channels[record.id] = record.topic
            log.types[record.topic] = schemas.get(record.schema_id, '')
            log.qos[record.topic] = record.metadata.get('offered_qos_profiles', '')
            log.messages.setdefault(record.topic, [])
        elif isinstance(record, Message) and record.channel_id in channels:
            log.messages[channels[record.channel_id]].append((record.log_time, record.data))
        elif isinstance(record, Metadata) and record.name == METADATA_NAME:
            log.metadata.update({k: json.loads(v) for k, v in record.metadata.items()})
    log.truncated = bool(scan.truncation_reason)
    log.truncation_reason = scan.truncation_reason
    for items in log.messages.values():
        items.sort(key=lambda item: item[0])
    return log


@dataclass
class RepairReport:
    """What `repair_log` kept of a log (counts; bytes of the input file)."""

    messages: int
    bytes_read: int
    bytes_lost: int
    was_truncated: bool
    reason: str


def repair_log(source, output, extend=None) -> RepairReport:
    """
    Rewrite a log, complete or cut short, as a complete MCAP file.

    extend(log, held, metadata): called before the summary with a LogWriter onto the
    output, held = {topic: [(log_time_ns, data)]} the messages kept and metadata the log's
    own (merged, decoded), to add topics (the robot's frames of a log written before they
    were recorded).

    Keeps every schema, channel (with its metadata), metadata record and complete message
    (log and publish times, sequence numbers) in the order the file holds them, and writes
    chunks, message indexes, a summary and a footer, so that rosbags and the mcap tools read
    the result. The bytes after the last complete top-level record are lost: with the
    recorder's flushed chunks, at most one chunk of messages.
    """
    from mcap.records import Channel, Header, Message, Metadata, Schema
    from mcap.writer import CompressionType, Writer
    source, output = _check_mcap(source), Path(output)
    if source.resolve() == output.resolve():
        raise LogError(f'{output}: the repaired log must go to another file than its source')
    scan = _ScanResult(source.stat().st_size)
    schema_ids: dict = {}
    channel_ids: dict = {}
    kept = 0
    held: dict = {}
    topics: dict = {}
    metadata: dict = {}
    with open(output, 'wb') as stream:
        writer = Writer(stream, chunk_size=64 * 1024, compression=CompressionType.NONE)
        started = False
        for record in _scan(source, scan):
            if isinstance(record, Header):
                writer.start(profile=record.profile, library=record.library)
                started = True
                continue
            if not started:
                writer.start(profile='ros2', library='fwfr_takeoff')
                started = True
            if isinstance(record, Schema) and record.id not in schema_ids:
                schema_ids[record.id] = writer.register_schema(
                    name=record.name, encoding=record.encoding, data=record.data)
            elif isinstance(record, Channel) and record.id not in channel_ids:
                channel_ids[record.id] = writer.register_channel(
                    topic=record.topic, message_encoding=record.message_encoding,
                    schema_id=schema_ids.get(record.schema_id, 0), metadata=record.metadata)
                topics[record.id] = record.topic
            elif isinstance(record, Message) and record.channel_id in channel_ids:
                writer.add_message(channel_ids[record.channel_id], log_time=record.log_time,
                                   data=record.data, publish_time=record.publish_time,
                                   sequence=record.sequence)
                kept += 1
                if extend is not None:
                    held.setdefault(topics[record.channel_id], []).append(
                        (record.log_time, record.data))
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, dict(record.metadata))
                if record.name == METADATA_NAME:
                    metadata.update({k: json.loads(v) for k, v in record.metadata.items()})
        if not started:
            writer.start(profile='ros2', library='fwfr_takeoff')
        if extend is not None:
            extend(LogWriter.around(writer, output), held, metadata)
        writer.finish()
    return RepairReport(messages=kept, bytes_read=scan.complete_bytes,
                        bytes_lost=scan.size - scan.complete_bytes,
                        was_truncated=bool(scan.truncation_reason),
                        reason=scan.truncation_reason)

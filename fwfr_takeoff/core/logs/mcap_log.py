"""
MCAP logs written the way rosbag2 writes them, and a reader that survives truncation.

Writing: profile `ros2`, one `ros2msg` schema per type (with its dependencies), `cdr`
messages, `offered_qos_profiles` channel metadata (rosbag2 Jazzy YAML), chunks with message
indexes and a summary with statistics. The run's scenario and parameters go into an MCAP
metadata record named `fwfr_takeoff` (values are JSON strings).

Reading: a streaming pass over the records, so that a file cut short by a killed run still
yields every message up to its last complete chunk (`LogData.truncated` says so).
"""
from __future__ import annotations

from typing import Any, cast, Optional

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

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
            encoded = {key: json.dumps(value) for key, value in metadata.items()}
            self._writer.add_metadata(METADATA_NAME, encoded)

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


def read_log(path) -> LogData:
    """Read every message of an MCAP file, tolerating a truncated end."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f'{path}: no such file')
    log = LogData(path)
    schemas, channels = {}, {}
    with open(path, 'rb') as stream:
        if stream.read(8) != b'\x89MCAP0\r\n':
            raise LogError(f'{path}: not an MCAP file (bad magic)')
        stream.seek(0)
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels[record.id] = record.topic
                    log.types[record.topic] = schemas.get(record.schema_id, '')
                    log.qos[record.topic] = record.metadata.get('offered_qos_profiles', '')
                    log.messages.setdefault(record.topic, [])
                elif isinstance(record, Message):
                    topic = channels[record.channel_id]
                    log.messages[topic].append((record.log_time, record.data))
                elif isinstance(record, Metadata) and record.name == METADATA_NAME:
                    log.metadata = {k: json.loads(v) for k, v in record.metadata.items()}
        except (McapError, EOFError, ValueError, KeyError, OSError, struct.error) as exc:
            log.truncated = True
            log.truncation_reason = f'{type(exc).__name__}: {exc}'
    for items in log.messages.values():
        items.sort(key=lambda item: item[0])
    return log

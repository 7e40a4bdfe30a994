"""
Following a growing MCAP log: the messages a recorder's file gains, as it writes them.

The recorder writes uncompressed chunks and flushes each to the OS as it is written
(nodes/recorder.py), so a reader of the file sees every complete chunk at once, about 70
samples of a real-time run at 500 Hz (0.14 s) and a few hundredths of a second of a
lockstep one. The live view takes the graph's samples from here instead of from DDS: no
writer on the control path then delivers to one more reader.

Only the records' framing is read here (opcode, length, and a message's channel and log
time), with struct over the bytes read: the mcap library's reader wants a whole file. A
record cut short is left for the next read; the closing magic ends the file. A restarted
recorder's next segment (`<stem>.<k>.mcap`, runlog.segment_path) is followed once the
current file has stopped growing.
"""
from __future__ import annotations

import os
import stat
import struct
from pathlib import Path

from mcap.opcode import Opcode

from .mcap_log import LogError
from .runlog import segment_name

MAGIC = b'\x89MCAP0\r\n'
RECORD_HEAD = struct.Struct('<BQ')      # opcode, content length (bytes)
CHANNEL_HEAD = struct.Struct('<HHI')    # id, schema id, topic's length
MESSAGE_HEAD = struct.Struct('<HIQQ')   # channel id, sequence, log time, publish time
CHUNK_HEAD = struct.Struct('<QQQII')    # start, end, uncompressed size, crc, compression's length
# what a reader that starts (or starts again) late reads of the file's end: about 3 s of a
# real-time run; the chunks before it are stepped over by their lengths, unread
BACKLOG_BYTES = 1 << 20


class LogTail:
    """
    The messages of `topics` that a growing MCAP file (and its later segments) gains.

    read() returns those in the records completed since the previous call, oldest first;
    a file not there yet gives none until it is. topics may change between reads.
    """

    def __init__(self, path, topics=(), backlog_bytes: int = BACKLOG_BYTES):
        self.first = Path(path)
        self.topics = set(topics)
        self.backlog_bytes = backlog_bytes
        self.segment = 1           # 1: `path` itself, k: <stem>.<k>.mcap
        self._fd = -1              # the current file's descriptor (-1: not open)
        self._opened_at = 0.0      # mtime of the current file when it was opened (s)
        self._pos = 0              # bytes of the current file consumed
        self._channels: dict = {}  # channel id -> topic
        self.ended = False         # the current file's footer was read (closed properly)

    @property
    def path(self) -> Path:
        return segment_name(self.first, self.segment)

    def read(self) -> list:
        """Return [(topic, log time ns, CDR bytes)] completed since the last read, oldest first."""
        if self._fd < 0 and not self._open():
            return []
        size = os.fstat(self._fd).st_size
        if size < self._pos:   # written again from its start (a new run into the same file)
            self._restart(self.segment)
            if self._fd < 0:
                return []
            size = os.fstat(self._fd).st_size
        if size == self._pos:   # stopped growing (or cut short in a record: see below)
            self._follow_next_segment()
            return []
        if self._pos == 0:
            if size < len(MAGIC):
                return []
            if os.pread(self._fd, len(MAGIC), 0) != MAGIC:
                raise LogError(f'{self.path}: not an MCAP file (bad magic)')
            self._pos = len(MAGIC)
        messages: list = []
        while not self._channels and not self.ended:   # the channels first (the first chunk)
            head = os.pread(self._fd, RECORD_HEAD.size, self._pos)
            if len(head) < RECORD_HEAD.size:
                return messages
            end = self._pos + RECORD_HEAD.size + RECORD_HEAD.unpack(head)[1]
            if end > size:
                return messages
            self._consume(end, messages)
        self._step_over(size - self.backlog_bytes)   # further back than that: stale
        before = self._pos
        self._consume(size, messages)
        if self._pos == before:   # a record cut short that did not grow: a killed writer's?
            self._follow_next_segment()
        return messages

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def _open(self) -> bool:
        try:
            self._fd = os.open(self.path, os.O_RDONLY)
        except FileNotFoundError:
            return False
        except OSError as exc:
            raise LogError(f'{self.path}: cannot read it ({exc.strerror})') from None
        status = os.fstat(self._fd)
        if not stat.S_ISREG(status.st_mode):
            self.close()
            raise LogError(f'{self.path}: cannot read it (not a file)')
        self._opened_at = status.st_mtime
        self._pos, self._channels, self.ended = 0, {}, False
        return True

    def _restart(self, segment: int) -> None:
        self.close()
        self.segment = segment
        self._open()

    def _follow_next_segment(self) -> None:
        """Go on in the next segment once it exists, written since this one was opened."""
        following = segment_name(self.first, self.segment + 1)
        try:
            if following.stat().st_mtime >= self._opened_at:
                self._restart(self.segment + 1)
        except FileNotFoundError:
            pass

    def _consume(self, until: int, messages: list) -> None:
        """Take the complete records from the position up to byte `until`."""
        data = os.pread(self._fd, until - self._pos, self._pos)
        self._pos += self._records(data, 0, len(data), messages, top=True)

    def _step_over(self, until: int) -> None:
        """Skip whole top-level records that end before `until` (their heads read only)."""
        while True:
            head = os.pread(self._fd, RECORD_HEAD.size, self._pos)
            if len(head) < RECORD_HEAD.size:
                return
            opcode, length = RECORD_HEAD.unpack(head)
            end = self._pos + RECORD_HEAD.size + length
            if end > until or opcode == Opcode.FOOTER:
                return
            self._pos = end

    def _records(self, data: bytes, start: int, stop: int, messages: list, top: bool) -> int:
        """Take the complete records in data[start:stop]; return the bytes consumed."""
        offset = start
        while offset + RECORD_HEAD.size <= stop and not (top and self.ended):
            opcode, length = RECORD_HEAD.unpack_from(data, offset)
            content = offset + RECORD_HEAD.size
            end = content + length
            if end > stop:
                break   # cut short: the rest comes with a later read
            if opcode == Opcode.MESSAGE:
                channel, _, log_time, _ = MESSAGE_HEAD.unpack_from(data, content)
                topic = self._channels.get(channel)
                if topic in self.topics:
                    messages.append((topic, log_time, data[content + MESSAGE_HEAD.size:end]))
            elif opcode == Opcode.CHUNK:
                self._chunk(data, content, end, messages)
            elif opcode == Opcode.CHANNEL:
                channel, _, topic_length = CHANNEL_HEAD.unpack_from(data, content)
                name = content + CHANNEL_HEAD.size
                self._channels[channel] = data[name:name + topic_length].decode()
            elif opcode == Opcode.FOOTER:
                self.ended = True
            offset = end
        return offset - start

    def _chunk(self, data: bytes, content: int, end: int, messages: list) -> None:
        *_, compression_length = CHUNK_HEAD.unpack_from(data, content)
        name = content + CHUNK_HEAD.size
        if compression_length:
            raise LogError(f'{self.path}: its chunks are compressed '
                           f'({data[name:name + compression_length].decode()}); only an '
                           'uncompressed log (the recorder\'s) can be followed as it grows')
        records = name + 8   # the records' length (u64), then the records
        self._records(data, records, end, messages, top=False)

"""Following a growing MCAP log (core/logs/tail): what a recorder's file gains, as written."""
import os
import shutil
import time

import numpy as np
import pytest

from fwfr_takeoff.core import contract as ifc
from fwfr_takeoff.core.logs import cdr
from fwfr_takeoff.core.logs.mcap_log import LogError, LogWriter, read_log
from fwfr_takeoff.core.logs.runlog import open_run_log, write_simulation
from fwfr_takeoff.core.logs.tail import LogTail
from fwfr_takeoff.core.sim.scenario import load_scenario
from fwfr_takeoff.core.sim.simulator import simulate

pytestmark = pytest.mark.unit
WANTED = {ifc.JOINT_STATES, ifc.TRUE_STATE, ifc.DIAGNOSTICS}


@pytest.fixture(scope='module')
def finished_log(tmp_path_factory):
    path = tmp_path_factory.mktemp('tail') / 'exp.mcap'
    write_simulation(path, simulate(load_scenario('paper_experiment', {'timing.duration': 1.0})))
    return path


def by_topic(messages) -> dict:
    """{topic: [(log time, bytes)]} sorted by log time (as read_log gives them)."""
    topics: dict = {}
    for topic, log_time, data in messages:
        topics.setdefault(topic, []).append((log_time, bytes(data)))
    return {topic: sorted(held, key=lambda m: m[0]) for topic, held in topics.items()}


def test_a_file_that_grows_in_pieces_gives_every_message_once_and_none_half(
        finished_log, tmp_path):
    """The bytes of a finished log appended in random pieces: each read takes whole records."""
    whole = finished_log.read_bytes()
    growing = tmp_path / 'growing.mcap'
    tail = LogTail(growing, WANTED)
    assert tail.read() == []   # not there yet: nothing, no error
    got = []
    cuts = np.sort(np.random.default_rng(3).choice(len(whole), 60, replace=False))
    with open(growing, 'wb') as out:
        for start, stop in zip([0, *cuts], [*cuts, len(whole)]):
            out.write(whole[start:stop])
            out.flush()
            got += tail.read()
    expected = {topic: [(t, bytes(d)) for t, d in held]
                for topic, held in read_log(finished_log).messages.items() if topic in WANTED}
    assert by_topic(got) == expected   # the mcap library's reader, over the whole file
    assert tail.ended and tail.read() == []


def test_the_recorders_log_gives_each_chunk_as_it_is_flushed(tmp_path):
    """LogWriter(flush_chunks) as the recorder writes: the tail sees chunks, never a part."""
    path = tmp_path / 'live.mcap'
    scenario = load_scenario('paper_sim')
    names = ifc.joint_names(scenario.model.n)
    log = open_run_log(path, scenario, 'adrc', 'test', chunk_size=4096, flush_chunks=True)
    tail = LogTail(path, {ifc.JOINT_STATES})
    seen, written = [], []
    for k in range(400):
        data = cdr.encode_joint_state(2_000_000 * k, names, [0.1 * k, 0.0], [0.0, 0.0],
                                      [0.0, 0.0])
        log.write(ifc.JOINT_STATES, 2_000_000 * k, data)
        written.append(data)
        seen += [bytes(d) for _, _, d in tail.read()]
        assert seen == written[:len(seen)]   # in order, whole, nothing twice
    assert 0 < len(seen) < len(written)      # the chunk being filled is not out yet
    log.close()
    seen += [bytes(d) for _, _, d in tail.read()]
    assert seen == written


def write_joint_states(path, samples: int, chunk_size: int = 4096) -> list:
    """Write a log as the recorder does, `samples` joint states 2 ms apart; return them."""
    scenario = load_scenario('paper_sim')
    names = ifc.joint_names(scenario.model.n)
    written = []
    with open_run_log(path, scenario, 'adrc', 'test', chunk_size=chunk_size,
                      flush_chunks=True) as log:
        for k in range(samples):
            written.append(cdr.encode_joint_state(2_000_000 * k, names, [0.1 * k, 0.0],
                                                  [0.0, 0.0], [0.0, 0.0]))
            log.write(ifc.JOINT_STATES, 2_000_000 * k, written[-1])
    return written


def test_a_late_reader_steps_over_what_is_stale_and_still_knows_the_channels(tmp_path):
    path = tmp_path / 'long.mcap'
    written = write_joint_states(path, 5000)
    late = [bytes(d) for _, _, d in LogTail(path, {ifc.JOINT_STATES},
                                            backlog_bytes=40_000).read()]
    # the first chunk (where the channels are) and the chunks of the last backlog_bytes
    first = next(k for k in range(len(late)) if late[k] != written[k])
    assert late[:first] == written[:first] and first < 100
    assert late[first:] == written[-(len(late) - first):]
    assert 100 < len(late) - first < 400   # 40 kB of 160-byte messages, and a chunk's more


def test_the_next_segment_is_followed_once_it_is_written_and_a_stale_one_is_not(
        finished_log, tmp_path):
    first = tmp_path / 'run.mcap'
    killed = finished_log.read_bytes()
    first.write_bytes(killed[:len(killed) // 2])   # a recorder killed: no summary
    stale = tmp_path / 'run.2.mcap'
    shutil.copy(finished_log, stale)
    os.utime(stale, (time.time() - 3600, time.time() - 3600))   # a previous run's
    tail = LogTail(first, {ifc.JOINT_STATES})
    before = tail.read()
    assert before and tail.read() == [] and tail.segment == 1
    shutil.copy(finished_log, stale)   # the restarted recorder writes its segment now
    assert tail.read() == [] and tail.segment == 2   # found once the first stopped growing
    after = tail.read()
    expected = read_log(finished_log).messages[ifc.JOINT_STATES]
    assert [t for _, t, _ in after] == [t for t, _ in expected]


def test_a_log_written_again_from_its_start_is_followed_from_its_start(finished_log, tmp_path):
    path = tmp_path / 'again.mcap'
    shutil.copy(finished_log, path)
    tail = LogTail(path, {ifc.JOINT_STATES})
    assert len(tail.read()) == 501
    whole = finished_log.read_bytes()
    path.write_bytes(whole[:len(whole) // 3])   # a new run into the same file
    again = tail.read()
    assert again and again[0][1] == 0


def test_what_cannot_be_followed_says_so(finished_log, tmp_path):
    text = tmp_path / 'notes.mcap'
    text.write_text('not a log at all')
    with pytest.raises(LogError, match='notes.mcap: not an MCAP file'):
        LogTail(text, WANTED).read()
    from mcap.writer import CompressionType, Writer
    packed = tmp_path / 'packed.mcap'
    with open(packed, 'wb') as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile='ros2')
        channel = writer.register_channel(ifc.JOINT_STATES, 'cdr', 0)
        writer.add_message(channel, 0, b'\x00\x01\x00\x00', 0)
        writer.finish()
    with pytest.raises(LogError, match='packed.mcap: its chunks are compressed \\(zstd\\)'):
        LogTail(packed, WANTED).read()
    folder = tmp_path / 'folder.mcap'
    folder.mkdir()
    with pytest.raises(LogError, match='folder.mcap: cannot read it'):
        LogTail(folder, WANTED).read()


def test_an_uncompressed_log_without_chunks_is_followed_too(tmp_path):
    from mcap.writer import Writer
    path = tmp_path / 'flat.mcap'
    with open(path, 'wb') as stream:
        writer = Writer(stream, use_chunking=False)
        writer.start(profile='ros2')
        channel = writer.register_channel(ifc.JOINT_STATES, 'cdr', 0)
        for k in range(3):
            writer.add_message(channel, k, bytes([k]) * 8, k)
        writer.finish()
    assert [(t, bytes(d)) for _, t, d in LogTail(path, WANTED).read()] == \
        [(k, bytes([k]) * 8) for k in range(3)]
    empty = tmp_path / 'empty.mcap'
    with open(empty, 'wb') as stream:   # no channel at all: nothing, and no endless wait
        writer = Writer(stream)
        writer.start(profile='ros2')
        writer.finish()
    tail = LogTail(empty, WANTED)
    assert tail.read() == [] and tail.ended and tail.read() == []


def test_a_plain_log_writer_log_is_the_same_to_the_tail(tmp_path):
    path = tmp_path / 'plain.mcap'
    with LogWriter(path) as log:
        log.add_topic(ifc.DIAGNOSTICS, 'diagnostic_msgs/msg/DiagnosticArray')
        log.write(ifc.DIAGNOSTICS, 5, cdr.encode_diagnostic_array(5, []))
    assert [t for _, t, _ in LogTail(path, WANTED).read()] == [5]

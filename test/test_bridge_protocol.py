"""The serial protocol's codec (core/bridge/protocol.py) and its C twin (firmware/)."""
import random

import pytest
from hypothesis import given, settings, strategies as st

from fwfr_takeoff.core.bridge import protocol as pr
from fwfr_takeoff.hardware.firmware import VECTORS, build_host_tests

pytestmark = pytest.mark.unit
U8, U16, U32 = (st.integers(0, 2 ** b - 1) for b in (8, 16, 32))
I16 = st.integers(-2 ** 15, 2 ** 15 - 1)
FRAMES = st.one_of(
    st.builds(pr.Hello, U8, U8),
    st.builds(pr.HelloAck, U8, U8, st.booleans(), U16),
    st.builds(pr.State, U8, U16, U32, U16, U16, U16, U8, U8),
    st.builds(pr.Command, U8, U16, st.booleans(), I16, I16),
    st.builds(pr.Status, U8, U16, U16, U16, U16, U16, U8, U8))
NAMES = {'HELLO': pr.Hello, 'HELLO_ACK': pr.HelloAck, 'STATE': pr.State,
         'COMMAND': pr.Command, 'STATUS': pr.Status}
KINDS = {'cobs': 'cobs_errors', 'crc': 'crc_errors', 'unknown': 'unknown_frames',
         'length': 'length_errors'}


def vectors(kind):
    """Yield the lines of one kind of the shared vectors, hex fields as bytes ("-": empty)."""
    hex_fields = 2 if kind in ('crc', 'cobs') else 1
    for line in VECTORS.read_text().splitlines():
        fields = line.split()
        if fields and fields[0] == kind:
            yield [(b'' if f == '-' else bytes.fromhex(f)) if i < hex_fields else f
                   for i, f in enumerate(fields[1:])]


def test_crc_is_ccitt_false_with_its_check_value():
    assert pr.crc16(b'123456789') == 0x29B1
    for data, crc in vectors('crc'):
        assert pr.crc16(data) == int(crc.hex(), 16)


def test_cobs_matches_the_published_examples():
    cases = list(vectors('cobs'))
    assert len(cases) >= 10
    for raw, encoded in cases:
        assert pr.cobs_encode(raw) == encoded and pr.cobs_decode(encoded) == raw


def test_frames_match_the_shared_vectors():
    cases = list(vectors('frame'))
    assert {fields[1] for fields in cases} == set(NAMES)
    for wire, name, *fields in cases:
        values = {k: int(v) for k, v in (f.split('=') for f in fields)}
        cls = NAMES[name]
        frame = cls(**{k: bool(v) if k in ('accepted', 'enable') else v
                       for k, v in values.items()})
        assert pr.encode_frame(frame) == wire
        assert pr.decode_frame(wire[:-1]) == frame


def test_bad_frames_are_refused_with_their_counter():
    cases = list(vectors('bad'))
    assert {kind for _, kind in cases} == set(KINDS)
    for data, kind in cases:
        with pytest.raises(pr.ProtocolError) as error:
            pr.decode_frame(data)
        assert error.value.kind == KINDS[kind], data.hex()


@settings(max_examples=300, deadline=None)
@given(FRAMES)
def test_every_frame_round_trips_and_has_no_zero_inside(frame):
    wire = pr.encode_frame(frame)
    assert wire[-1] == 0 and 0 not in wire[:-1]
    assert len(wire) == pr.wire_length(wire_type(wire))
    assert pr.decode_frame(wire[:-1]) == frame


def wire_type(wire):
    return pr.cobs_decode(wire[:-1])[0]


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_cobs_round_trips_any_bytes(data):
    encoded = pr.cobs_encode(data)
    assert 0 not in encoded and pr.cobs_decode(encoded) == data


@settings(max_examples=200, deadline=None)
@given(st.lists(FRAMES, max_size=8), st.integers(1, 40))
def test_the_reader_splits_any_chunking_of_a_stream(frames, chunk):
    stream = b''.join(pr.encode_frame(f) for f in frames)
    reader, got = pr.FrameReader(), []
    for i in range(0, len(stream), chunk):
        got += reader.feed(stream[i:i + chunk])
    assert got == frames


def test_the_reader_recovers_after_garbage_and_overlong_frames():
    good = pr.encode_frame(pr.Command(seq=1, sample=2, enable=True, knee=3, hip=-4))
    reader = pr.FrameReader()
    out = reader.feed(b'\x41' * 200) + reader.feed(b'\x41\x00' + good[5:] + good)
    errors = [o for o in out if isinstance(o, pr.ProtocolError)]
    assert out[-1] == pr.decode_frame(good[:-1])
    assert [e.kind for e in errors] == ['cobs_errors', 'cobs_errors']   # overlong, then a tail


def test_a_million_random_and_mutated_frames_never_crash_the_decoder():
    """Every outcome is a frame or a ProtocolError; a mutated COMMAND that passes is valid."""
    rng = random.Random(7)
    good = [pr.encode_frame(pr.Command(seq=i % 256, sample=i, enable=True, knee=i % 3000,
                                       hip=-(i % 2000)))[:-1] for i in range(512)]
    mutated = []
    for i in range(500_000):
        frame = bytearray(good[i % 512])
        for _ in range(1 + i % 3):
            frame[rng.randrange(len(frame))] ^= rng.randrange(1, 256)   # always a change
        mutated.append(bytes(frame))
    stream = b'\x00'.join(mutated) + b'\x00' + rng.randbytes(500_000 * 12)
    out = pr.FrameReader().feed(stream)
    frames = [o for o in out if not isinstance(o, pr.ProtocolError)]
    assert len(out) > 500_000 and all(isinstance(o, (pr.ProtocolError, *NAMES.values()))
                                      for o in out)
    # a corrupted frame passes only if its CRC still holds: about 1 in 65536 (some
    # mutations cancel out at the same byte)
    assert len(frames) < 200


def test_link_budget_is_at_most_half_of_230400_baud_each_way():
    budget = pr.link_budget(baud=230400, rate_hz=500)
    assert budget['nucleo_to_pc'] <= 0.5 and budget['pc_to_nucleo'] <= 0.5
    assert budget['nucleo_to_pc'] == pytest.approx((20 * 500 + 18 * 10) / 23040)
    # the time on the wire: 10 bits a byte; what is left to the PC for an answer that acts
    # one cycle (impossible in practice: 0.57 ms) or two cycles after its sample
    assert budget['state_ms'] == pytest.approx(20 * 10 / 230.4)
    assert budget['command_ms'] == pytest.approx(13 * 10 / 230.4)
    assert budget['pc_ms'] == pytest.approx(2.0 - 33 * 10 / 230.4)
    assert pr.link_budget(230400, 500, answer_cycles=2)['pc_ms'] == pytest.approx(
        4.0 - 33 * 10 / 230.4)


def test_torques_beyond_the_field_are_clamped_to_its_documented_range():
    from fwfr_takeoff.core.bridge.calibration import Calibration
    calibration = Calibration()
    assert calibration.torques_to_counts([5.0, -5.0]) == (32767, -32767)
    assert calibration.torques_to_counts([0.1234, -0.2]) == (1234, -2000)
    assert calibration.torques_to_counts([float('nan'), 0.0]) is None


def test_a_version_1_hello_decodes_so_that_it_can_be_refused():
    version1 = bytes.fromhex('020104018deb')   # HELLO seq 0, version 1 (3 bytes)
    assert pr.decode_frame(version1) == pr.Hello(0, 1, 0)


def test_the_c_core_passes_the_shared_vectors_its_logic_and_a_million_frame_fuzz(tmp_path):
    result = build_host_tests(tmp_path)(VECTORS, 1_000_000)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'all passed' in result.stdout and 'fuzz: 1000000' in result.stdout


def test_the_python_twin_of_the_firmware_answers_byte_for_byte_like_the_c_core():
    """Random streams of good, corrupt and foreign frames, sensor faults and cycles."""
    from fwfr_takeoff.hardware.firmware_core import Board, FirmwareCore
    from fwfr_takeoff.hardware.firmware_twin import FirmwareTwin
    rng = random.Random(11)
    boards = (Board(), Board())
    cores = (FirmwareCore(boards[0], watchdog_cycles=5),
             FirmwareTwin(boards[1], watchdog_cycles=5))
    frames = [pr.Hello(0), pr.Hello(1, answer_cycles=3), pr.Hello(2, version=1),
              pr.Hello(3, answer_cycles=0), pr.State(1, 2, 3, 4, 5, 6, 7, 8)]
    for step in range(20_000):
        data = b''
        if rng.random() < 0.3:
            frame = (rng.choice(frames) if rng.random() < 0.05 else pr.Command(
                rng.randrange(256), rng.randrange(65536), rng.random() < 0.9,
                rng.randrange(-9000, 9000), rng.randrange(-3000, 3000)))
            data = bytearray(pr.encode_frame(frame))
            if rng.random() < 0.1:
                data[rng.randrange(len(data))] ^= rng.randrange(1, 256)
        if rng.random() < 0.01:
            data = bytes(data) + rng.randbytes(rng.randrange(1, 90))
        readings = (rng.randrange(16384), rng.randrange(16384), rng.randrange(4096),
                    rng.random() < 0.02, step * 2000)
        for core, board in zip(cores, boards):
            board.theta1, board.theta2, board.hip, board.encoder_fault, board.time_us = readings
            core.receive(bytes(data))
            if step % 3:
                core.cycle()
        assert boards[0].output == boards[1].output, step
        assert (boards[0].knee, boards[0].hip_torque, boards[0].enabled) == \
            (boards[1].knee, boards[1].hip_torque, boards[1].enabled), step
        for board in boards:
            board.output.clear()
    assert cores[0].counters() == cores[1].counters()
    assert cores[0].counters()['watchdog_trips'] > 0 and cores[0].counters()['crc_errors'] > 0

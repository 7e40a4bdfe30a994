"""CDR codec, MCAP format details, truncation, and what independent readers see."""
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from fwfr_takeoff.core import contract as ifc
from fwfr_takeoff.core.logs import cdr, cdr_fixed
from fwfr_takeoff.core.logs.mcap_log import LogError, read_log, repair_log
from fwfr_takeoff.core.logs.runlog import series_from_log, write_simulation
from fwfr_takeoff.core.sim.scenario import load_scenario
from fwfr_takeoff.core.sim.simulator import simulate

pytestmark = pytest.mark.unit


@pytest.fixture(scope='module')
def log_path(tmp_path_factory):
    path = tmp_path_factory.mktemp('logs') / 'exp.mcap'
    write_simulation(path, simulate(load_scenario('paper_experiment', {'timing.duration': 1.0})))
    return path


def test_cdr_roundtrip():
    data = cdr.encode_joint_state(3_000_000_005, ['a', 'bb'], [1.0, 2.0], [], [0.5, -1.0], 'f')
    assert cdr.decode_joint_state(data) == (3_000_000_005, 'f', ['a', 'bb'], [1.0, 2.0], [],
                                            [0.5, -1.0])
    arr = cdr.encode_float64_array([1.5, 2.5], [('x,y', 2, 1)], 0)
    assert cdr.decode_float64_array(arr) == ([('x,y', 2, 1)], 0, [1.5, 2.5])
    assert cdr.decode_clock(cdr.encode_clock(7_000_000_123)) == 7_000_000_123
    diag = cdr.encode_diagnostic_array(5, [(1, 'n', 'm', 'h', [('k', 'v')])])
    assert cdr.decode_diagnostic_array(diag) == (5, '', [(1, 'n', 'm', 'h', [('k', 'v')])])
    with pytest.raises(cdr.CdrError):
        cdr.decode_joint_state(data[:-5])
    with pytest.raises(cdr.CdrError):
        cdr.decode_joint_state(b'\x01\x00\x00\x00' + data[4:])


@pytest.mark.parametrize('n', [3, 5])
@pytest.mark.parametrize('fields', [('position', 'velocity', 'effort'), ('effort',),
                                    ('position', 'velocity'), ()])
def test_fixed_layouts_are_the_bytes_rosbags_writes(n, fields):
    names = ifc.joint_names(n)
    layout = cdr_fixed.JointStateLayout(names, fields)
    rng = np.random.default_rng(n)
    arrays = [rng.normal(size=n).tolist() for _ in fields]
    stamp = 3_000_000_005 + n
    data = layout.pack(stamp, *arrays)
    full = {f: a for f, a in zip(fields, arrays)}
    assert data == cdr.encode_joint_state(stamp, names, full.get('position', []),
                                          full.get('velocity', []), full.get('effort', []))
    assert layout.unpack(data) == (stamp, [tuple(a) for a in arrays])
    # another layout of the same type is not misread: the caller decodes it in full
    other = cdr.encode_joint_state(stamp, names, *([[0.0] * n] * 3), frame_id='x')
    assert layout.unpack(other) is None
    assert layout.unpack(data[:-1]) is None and layout.unpack(b'') is None
    wire = ifc.OBSERVER_WIRE.pack(list(range(7)))
    assert wire == cdr.encode_float64_array(list(range(7)), [(ifc.OBSERVER_LABEL, 7, 1)])
    assert ifc.OBSERVER_WIRE.unpack(wire) == tuple(float(v) for v in range(7))
    assert ifc.OBSERVER_WIRE.unpack(cdr.encode_float64_array(
        list(range(7)), [('y,dy,ddy,dddy,z,stamp_sec,stamp_nanosec_', 7, 1)])) is None
    assert cdr_fixed.pack_clock(stamp) == cdr.encode_clock(stamp)
    assert cdr_fixed.unpack_clock(cdr_fixed.pack_clock(stamp)) == stamp


def test_rosbags_reads_every_message(log_path):
    store = get_typestore(Stores.ROS2_JAZZY)
    counts = {}
    with AnyReader([Path(log_path)], default_typestore=store) as reader:
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            if connection.topic == '/joint_states':
                assert list(msg.name) == ['ankle', 'knee', 'hip']
    assert counts['/joint_states'] == 501 and counts['/fwfr/trajectory'] == 1


def test_mcap_summary_and_profile(log_path):
    from mcap.reader import make_reader
    with open(log_path, 'rb') as stream:
        reader = make_reader(stream)
        header = reader.get_header()
        summary = reader.get_summary()
    assert header.profile == 'ros2'
    # six topics per sample and the robot's frames of its two trees, the trajectory, the
    # final diagnostics, the robot's description and its static frames
    assert summary.statistics.message_count == (6 + 2) * 501 + 4
    assert summary.chunk_indexes
    for channel in summary.channels.values():
        assert channel.message_encoding == 'cdr'
        assert 'reliability: reliable' in channel.metadata['offered_qos_profiles']
    assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}


def test_truncated_log_is_read_up_to_its_end(log_path, tmp_path):
    data = Path(log_path).read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:len(data) // 2])
    log = read_log(cut)
    assert log.truncated
    series = series_from_log(log, 3)
    assert 0 < len(series['q']) < 501


def rosbags_counts(path):
    store = get_typestore(Stores.ROS2_JAZZY)
    counts: dict = {}
    with AnyReader([Path(path)], default_typestore=store) as reader:
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    return counts


@pytest.mark.parametrize('fraction', [0.0, 0.3, 0.77, 1.0])
def test_repair_keeps_every_complete_message_and_rosbags_reads_it(log_path, tmp_path, fraction):
    data = Path(log_path).read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:max(8, int(len(data) * fraction))])
    before = read_log(cut)
    report = repair_log(cut, tmp_path / 'fixed.mcap')
    after = read_log(tmp_path / 'fixed.mcap')
    assert not after.truncated
    assert report.was_truncated == (fraction < 1.0)
    assert report.bytes_read + report.bytes_lost == cut.stat().st_size
    assert after.messages == before.messages and after.metadata == before.metadata
    assert after.qos == before.qos and after.types == before.types
    assert report.messages == sum(len(m) for m in before.messages.values())
    if fraction > 0:
        counts = rosbags_counts(tmp_path / 'fixed.mcap')
        assert counts == {t: len(m) for t, m in before.messages.items() if m}


def test_repair_refuses_its_source_and_non_logs(log_path, tmp_path):
    with pytest.raises(LogError, match='another file'):
        repair_log(log_path, log_path)
    with pytest.raises(LogError, match='no such file'):
        repair_log(tmp_path / 'missing.mcap', tmp_path / 'out.mcap')
    assert not (tmp_path / 'out.mcap').exists()


def test_bad_logs(tmp_path):
    with pytest.raises(LogError, match='no such file'):
        read_log(tmp_path / 'missing.mcap')
    text = tmp_path / 'text.mcap'
    text.write_text('hello, I am not a log')
    with pytest.raises(LogError, match='not an MCAP'):
        read_log(text)


def test_series_roundtrip_equals_simulation():
    result = simulate(load_scenario('paper_sim', {'timing.duration': 0.5}))
    import tempfile
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / 'r.mcap'
        write_simulation(path, result)
        series = series_from_log(read_log(path), 3)
    rec = result.record.arrays()
    for key in ('q', 'dq', 'effort', 'commanded', 'observer', 'reference'):
        assert np.array_equal(series[key], rec[key] if key not in ('q', 'dq')
                              else rec[key + '_measured' if key == 'q' else 'dq_measured'])


def test_tf_messages_are_the_bytes_rosbags_writes_and_compose_to_the_tip(tmp_path):
    """
    The packed /tf of an offline log: rosbags' bytes, and frames that put the tip right.

    Right: where the model puts it, from the same sample's measured angles.
    """
    from urdf_parser_py.urdf import URDF
    from fwfr_takeoff.core.logs.robot_frames import joint_transforms
    frames = [('base_link', 'measured/link1'), ('measured/link1', 'measured/link2')]
    packer = cdr.TfPacker(frames)
    rng = np.random.default_rng(3)
    for _ in range(50):
        t, r = rng.normal(size=(2, 3)), rng.normal(size=(2, 4))
        stamp = int(rng.integers(0, 2 ** 31 * 10 ** 9))
        assert packer.pack(stamp, t, r) == cdr.encode_tf(
            [(stamp, parent, child, t[i], r[i]) for i, (parent, child) in enumerate(frames)])
    stamps = rng.integers(0, 2 ** 31 * 10 ** 9, size=20)   # a batch: the same bytes
    t, r = rng.normal(size=(20, 2, 3)), rng.normal(size=(20, 2, 4))
    assert packer.pack_many(stamps, t, r) == [packer.pack(s, t[k], r[k])
                                              for k, s in enumerate(stamps)]
    scenario = load_scenario('bird5')
    result = simulate(scenario)
    write_simulation(tmp_path / 'bird5.mcap', result)
    with AnyReader([tmp_path / 'bird5.mcap']) as reader:
        connections = {c.topic: c for c in reader.connections}
        urdf = [reader.deserialize(raw, 'std_msgs/msg/String').data for _, _, raw in
                reader.messages(connections=[connections['/robot_description']])]
        tfs = [reader.deserialize(raw, 'tf2_msgs/msg/TFMessage') for _, _, raw in
               reader.messages(connections=[connections['/tf']])]
    assert URDF.from_xml_string(urdf[0]).name == 'fwfr_bird5'
    measured = [m for m in tfs if m.transforms[0].child_frame_id == 'measured/link1']
    assert len(measured) == len(result.record.stamps_ns)
    k = len(measured) // 2
    position, heading = np.zeros(2), 0.0
    for transform in measured[k].transforms:   # planar: x-z, turns about -y
        step = np.array([transform.transform.translation.x, transform.transform.translation.z])
        position = position + np.array([[np.cos(heading), -np.sin(heading)],
                                        [np.sin(heading), np.cos(heading)]]) @ step
        heading += -2 * np.arctan2(transform.transform.rotation.y, transform.transform.rotation.w)
    tip = position + scenario.model.lengths[-1] * np.array([np.cos(heading), np.sin(heading)])
    assert np.allclose(tip, scenario.model.tip_position(result.record.q_measured[k]), atol=1e-12)
    assert len(joint_transforms(scenario.model.lengths, result.record.q[:1], 'x/')) == 5


def test_repair_gives_a_log_from_before_the_robot_its_frames(tmp_path, monkeypatch):
    """A log without /robot_description and /tf gets them, from its own states and parameters."""
    import subprocess
    import sys
    from fwfr_takeoff.core.logs import runlog
    monkeypatch.setattr(runlog, 'write_robot', lambda *args: 0)   # as logs were written before
    result = simulate(load_scenario('paper_experiment'))
    write_simulation(tmp_path / 'old.mcap', result)
    assert '/tf' not in read_log(tmp_path / 'old.mcap').messages
    done = subprocess.run([sys.executable, '-m', 'fwfr_takeoff.tools.cli', 'repair',
                           str(tmp_path / 'old.mcap'), '-o', str(tmp_path / 'new.mcap')],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    samples = len(result.record.stamps_ns)
    assert f'added the robot: /robot_description, /tf_static and {2 * samples} /tf' in \
        done.stdout
    repaired = read_log(tmp_path / 'new.mcap')
    assert len(repaired.messages['/tf']) == 2 * samples
    assert len(repaired.messages['/robot_description']) == 1
    old = read_log(tmp_path / 'old.mcap')
    assert all(repaired.messages[t] == old.messages[t] for t in old.messages)

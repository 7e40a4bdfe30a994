"""Message handling of each node, in-process: callbacks fed directly, publishers captured."""
import math

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from fwfr_takeoff.core import contract as ifc
from fwfr_takeoff.core.logs import cdr
from fwfr_takeoff.core.sim.loop import ControllerStage, ObserverStage
from fwfr_takeoff.core.sim.scenario import load_scenario
from fwfr_takeoff.nodes.common import NodeStartError
from fwfr_takeoff.nodes.controller import ControllerNode
from fwfr_takeoff.nodes.foxglove_live import FoxgloveLiveNode
from fwfr_takeoff.nodes.gpi_observer import GpiObserverNode
from fwfr_takeoff.nodes.plant import PlantNode
from fwfr_takeoff.nodes.trajectory import TrajectoryNode

pytestmark = pytest.mark.node


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=231)   # nothing else runs in this domain
    yield ctx
    rclpy.shutdown(context=ctx)


def make(cls, context, **params):
    overrides = [Parameter('scenario.name', value='paper_sim')]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    return cls(context=context, parameter_overrides=overrides)


def capture(publisher):
    sent = []
    publisher.publish = sent.append
    return sent


def joint_states(stamp_ns, q, dq, effort, names=('ankle', 'knee', 'hip')):
    """Return the raw CDR a node's subscription gets (the control path is raw)."""
    return cdr.encode_joint_state(stamp_ns, names, q, dq, effort)


def command(stamp_ns, effort, frame_id=''):
    return cdr.encode_joint_state(stamp_ns, ['knee', 'hip'], effort=effort, frame_id=frame_id)


def test_observer_node_equals_core_stage_and_is_idempotent(context):
    node = make(GpiObserverNode, context)
    sent = capture(node.publisher)
    stage = ObserverStage(load_scenario('paper_sim'))
    q0 = node.scenario.q0
    for k in range(3):
        q = q0 + 0.001 * k
        node.on_joint_states(joint_states(k * 2_000_000, q, [0, 0, 0], [0, 0.05, 0.03]))
        expected = stage.process(np.array([q]), np.array([0.05]))[0]
        dims, _, data = cdr.decode_float64_array(sent[-1])
        assert dims == [(ifc.OBSERVER_LABEL, 7, 1)]
        assert data[:5] == expected.tolist()
        assert data[5:] == [0.0, float(k * 2_000_000)]
    node.on_joint_states(joint_states(4_000_000, q0, [0, 0, 0], [0, 0.05, 0.03]))
    assert len(sent) == 4 and sent[-1] is sent[-2]   # repeated stamp: same answer again
    node.destroy_node()


def test_controller_pairs_by_stamp_and_rejects_mismatched_joints(context, caplog):
    node = make(ControllerNode, context)
    traj = make(TrajectoryNode, context)
    traj_sent = capture(traj.publisher)
    traj.publish_trajectory()
    node.on_trajectory(traj_sent[-1])
    node.count_publishers = lambda topic: 1     # stands for the observer node
    node.offer_commands()
    assert node.command_pub is None             # no plant: its reader is not matched
    node.unmatched = lambda **endpoints: []     # stands for DDS having matched the plant
    node.offer_commands()
    commands, references = capture(node.command_pub), capture(node.reference_pub)
    q = node.scenario.q0
    node.on_joint_states(joint_states(0, q, [0, 0, 0], [0, 0, 0]))
    assert commands == []                       # adrc waits for the estimate of this stamp
    node.on_observer(cdr.encode_float64_array([0.0] * 7, [(ifc.OBSERVER_LABEL, 7, 1)]))
    stage = ControllerStage(load_scenario('paper_sim'))
    stage.reset(1)
    expected, _, _ = stage.process(0.0, q[None], np.zeros((1, 3)), np.zeros(1), np.zeros((1, 5)))
    stamp, _, names, _, _, effort = cdr.decode_joint_state(commands[-1])
    assert (stamp, effort) == (0, expected[0].tolist()) and names == ['knee', 'hip']
    assert cdr.decode_joint_state(references[-1])[2] == ['hip']
    node.on_joint_states(joint_states(2_000_000, q, [0, 0, 0], [0, 0, 0],
                                      names=('a', 'b', 'c')))
    node.on_joint_states(b'\x00\x01\x00\x00garbage')         # not a JointState: logged
    node.on_observer(cdr.encode_float64_array([0.0] * 7, [('y,z', 7, 1)]))   # wrong layout
    assert len(commands) == 1
    node.destroy_node()
    traj.destroy_node()


def test_plant_refuses_nan_and_stale_commands(context):
    node = make(PlantNode, context)
    states = capture(node.state_pub)
    node.started = True
    node.publish_sample()
    node.on_command(command(0, [math.nan, 0.0]))   # stamp 0: accepted, but not finite
    assert node.counts['refused_commands'] == 1
    assert cdr.decode_joint_state(states[-1])[5] == [0.0, 0.0, 0.0] and node.k == 1
    node.on_command(command(0, [0.1, 0.1]))         # stamp 0 again: stale now
    assert node.counts['stale_commands'] == 1 and node.k == 1
    # another node's layout (a frame_id): read in full; limited to the torque limits
    node.on_command(command(2_000_000, [5.0, -5.0], frame_id='base'))
    assert cdr.decode_joint_state(states[-1])[5] == [0.0, 0.6, -0.2]
    node.destroy_node()


def test_bad_parameters_stop_the_node(context):
    with pytest.raises(NodeStartError, match='controller.mode'):
        make(ControllerNode, context, **{'controller.mode': 'pid'})
    with pytest.raises(NodeStartError, match='needs serial.port'):
        make(PlantNode, context, backend='serial')
    with pytest.raises(NodeStartError, match='actuators.delay_samples is 0'):
        make(PlantNode, context, backend='serial', **{'serial.port': '/no/such/tty'})
    serial = {'serial.port': '/no/such/tty', 'actuators.delay_samples': 2}
    with pytest.raises(NodeStartError, match='cannot open serial port /no/such/tty'):
        make(PlantNode, context, backend='serial', **serial)
    with pytest.raises(NodeStartError, match='calibration.directions must each be 1 or -1'):
        make(PlantNode, context, backend='serial',
             **dict(serial, **{'calibration.directions': [1.0, 2.0, 1.0]}))
    with pytest.raises(NodeStartError, match='carries 3 joints'):
        make(PlantNode, context, backend='serial', **{'scenario.name': 'bird5',
                                                      'serial.port': '/dev/null'})
    with pytest.raises(NodeStartError, match='backend'):
        make(PlantNode, context, backend='usb')
    with pytest.raises(NodeStartError, match="unknown scenario 'nope'"):
        GpiObserverNode(context=context,
                        parameter_overrides=[Parameter('scenario.name', value='nope')])
    with pytest.raises(NodeStartError, match="unknown parameter 'observer.omgea' "
                                             r"\(did you mean 'observer.omega'\?\)"):
        GpiObserverNode(context=context,
                        parameter_overrides=[Parameter('observer.omgea', value=50.0)])


def test_trajectory_goal_change_is_validated_and_blended(context):
    node = make(TrajectoryNode, context)
    sent = capture(node.publisher)
    result = node.set_parameters([Parameter('goal_deg', value=[1.0, 2.0])])[0]
    assert not result.successful and 'needs 1' in result.reason
    result = node.set_parameters([Parameter('trajectory.frequency', value=2.0)])[0]
    assert not result.successful and 'read-only' in result.reason
    assert node.set_parameters([Parameter('goal_deg', value=[-20.0])])[0].successful
    assert len(sent) == 1
    assert math.degrees(node.trajectory.evaluate(node.trajectory.end)[0]) == pytest.approx(-20.0)
    node.destroy_node()


def test_a_guard_triggered_while_the_executor_serves_a_timer_is_served_at_once(context):
    """
    A guard triggered between the spin loop's wait and the executor's is served in that turn.

    The serial link's thread wakes the node by a guard condition at any time; one that
    landed between the two waits (a timer was ready) was reset by the executor's wait and
    served a cycle later.
    """
    from rclpy.node import Node
    from fwfr_takeoff.nodes.spin import LeanSpin
    node = Node('spin_race', context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    ticks, drained, waiting = [], [], []
    node.create_timer(0.001, lambda: ticks.append(1))
    guard = node.create_guard_condition(lambda: drained.extend(waiting) or waiting.clear())
    spin = LeanSpin(node, executor)
    own_wait = spin._wait

    def wait_then_the_link_triggers(timeout_ns):
        ready = own_wait(timeout_ns)
        if spin._others and not waiting and not drained:   # the timer is ready: now
            waiting.append('STATE')
            guard.trigger()
        return ready

    spin._wait = wait_then_the_link_triggers
    deadline = 100
    while not drained and deadline:
        spin.spin_once(0.01)
        deadline -= 1
        if waiting:   # triggered in this turn and not served in it: the bug
            break
    assert ticks and drained == ['STATE'] and not waiting
    node.destroy_node()


def test_the_live_view_follows_the_log_it_is_given_and_reads_dds_if_it_cannot(
        context, tmp_path):
    from types import SimpleNamespace
    from fwfr_takeoff.nodes.foxglove_live import DdsSource, LogSource
    notes = tmp_path / 'notes.mcap'
    notes.write_text('not a log')
    node = make(FoxgloveLiveNode, context, port=0, log=str(notes))
    try:
        assert isinstance(node.source, LogSource)
        node.watchers.on_subscribe(None, SimpleNamespace(topic=ifc.JOINT_STATES))
        node.follow_viewers()
        errors = []
        node.get_logger().error = errors.append
        node.take_batch()   # the file is no log: one line says so, DDS from then on
        assert isinstance(node.source, DdsSource) and set(node.source.readers) == \
            {ifc.JOINT_STATES} and node.samples_handled is None
        assert len(errors) == 1 and 'notes.mcap: not an MCAP file' in errors[0] \
            and 'from DDS instead' in errors[0]
    finally:
        node.shutdown_hook()
        node.destroy_node()


def test_the_live_view_follows_no_clock_even_where_the_graph_runs_on_sim_time(context):
    # a lockstep plant publishes /clock each sample: following it took 9 % of a core
    node = make(FoxgloveLiveNode, context, use_sim_time=True, port=0)
    try:
        assert node.get_parameter('use_sim_time').value is False
        for each in (node, node.source.node):   # the node and its DDS readers
            assert ifc.CLOCK not in {s.topic_name for s in each.subscriptions}
    finally:
        node.shutdown_hook()
        node.destroy_node()

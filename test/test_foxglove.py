"""The live view: a WebSocket client of Foxglove's protocol gets the running graph."""
import json
import os
import socket
import struct
import subprocess
import sys
import threading
import time

import pytest
from rosbags.typesys import Stores, get_typestore
from websockets.sync.client import connect

from fwfr_takeoff.core import contract as ifc
from fwfr_takeoff.core.sim.scenario import load_scenario
from fwfr_takeoff.ros_env import localhost_by_default
from fwfr_takeoff.tools.launch import DomainLock
from graph_helpers import CLI

pytestmark = pytest.mark.graph


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


class FoxgloveClient(threading.Thread):
    """Subscribe to every channel the server advertises; count and keep what comes."""

    def __init__(self, port: int):
        super().__init__(daemon=True)
        self.port = port
        self.received: dict = {}    # topic -> [(log_time_ns, payload)]
        self.connected = threading.Event()
        self.advertised: list = []

    def run(self):
        deadline = time.monotonic() + 120
        while True:
            try:
                ws = connect(f'ws://127.0.0.1:{self.port}', open_timeout=2,
                             subprotocols=['foxglove.sdk.v1', 'foxglove.websocket.v1'])
                break
            except OSError:
                if time.monotonic() > deadline:
                    return
                time.sleep(0.1)
        self.connected.set()
        subscriptions, subscribed = {}, set()
        with ws:
            while True:
                try:
                    message = ws.recv(timeout=10)
                except Exception:   # closed at the end of the run, or quiet
                    return
                if isinstance(message, str):
                    op = json.loads(message)
                    if op['op'] == 'advertise':
                        self.advertised += [(c['id'], c['topic']) for c in op['channels']]
                        new = []
                        for channel in op['channels']:
                            if channel['id'] in subscribed:   # advertised again
                                continue
                            subscribed.add(channel['id'])
                            subscriptions[len(subscriptions) + 1] = channel['topic']
                            new.append({'id': len(subscriptions), 'channelId': channel['id']})
                        ws.send(json.dumps({'op': 'subscribe', 'subscriptions': new}))
                elif message[0] == 1:   # message data: subscription id, log time, payload
                    subscription, log_time = struct.unpack_from('<IQ', message, 1)
                    self.received.setdefault(subscriptions[subscription], []).append(
                        (log_time, message[13:]))


def test_a_client_gets_the_joint_states_the_frames_and_the_robot_of_a_live_run(tmp_path):
    port = free_port()
    client = FoxgloveClient(port)
    client.start()
    lock = DomainLock()
    env = localhost_by_default(dict(os.environ, ROS_DOMAIN_ID=str(lock.domain)))
    seconds = 4.0
    run = subprocess.run(CLI + ['run', 'paper_sim', '--realtime', '--foxglove', str(port),
                                '--set', f'timing.duration={seconds}', '--no-plots',
                                '-o', str(tmp_path)],
                         capture_output=True, text=True, env=env, timeout=300)
    lock.close()
    client.join(timeout=30)
    assert run.returncode == 0, run.stdout + run.stderr
    assert f'Foxglove: ws://127.0.0.1:{port}' in run.stdout
    got = client.received
    samples = round(seconds / load_scenario('paper_sim').sample_period) + 1
    # best effort on a shared machine: most samples, at the run's pace (not a backlog)
    states = got.get(ifc.JOINT_STATES, [])
    assert states, (sorted(got), client.advertised)
    assert len(states) >= 0.5 * samples, {topic: len(v) for topic, v in got.items()}
    span_s = (states[-1][0] - states[0][0]) / 1e9
    assert len(states) / span_s > 0.5 * 500, span_s
    store = get_typestore(Stores.ROS2_JAZZY)   # the bytes the log holds: ROS's own TFMessage
    frames = [store.deserialize_cdr(payload, 'tf2_msgs/msg/TFMessage') for _, payload in
              got['/tf'] + got['/tf_static']]
    children = {t.child_frame_id for f in frames for t in f.transforms}
    assert {'measured/link1', 'measured/link3', 'true/link1', 'measured/tip'} <= children
    assert sum(1 for f in frames if f.transforms[0].child_frame_id == 'measured/link1') \
        >= 0.5 * samples
    assert load_scenario('paper_sim').urdf().encode() in got['/robot_description'][0][1]
    signals = [json.loads(payload) for _, payload in got['/fwfr/view/signals']]
    assert signals and {'theta1_minus_theta10_deg', 'knee_torque', 'knee_limit'} <= \
        set(signals[-1])


def test_a_port_in_use_is_one_line_that_names_it():
    with socket.socket() as taken:
        taken.bind(('127.0.0.1', 0))
        taken.listen()
        port = taken.getsockname()[1]
        lock = DomainLock()
        env = localhost_by_default(dict(os.environ, ROS_DOMAIN_ID=str(lock.domain)))
        done = subprocess.run([sys.executable, '-m', 'fwfr_takeoff.nodes.foxglove_live',
                               '--ros-args', '-p', 'scenario.name:=paper_sim',
                               '-p', f'port:={port}'], capture_output=True, text=True,
                              env=env, timeout=120)
        lock.close()
    errors = [line for line in done.stderr.splitlines() if line.startswith('[ERROR]')]
    assert done.returncode == 2 and len(errors) == 1, done.stderr
    assert f'cannot serve on 127.0.0.1:{port}' in errors[0] and 'in use' in errors[0]

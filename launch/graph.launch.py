"""
The fwfr_takeoff graph: recorder, observer, controller, trajectory and plant.

    ros2 launch fwfr_takeoff graph.launch.py scenario:=paper_sim [mode:=lqg]
        [profile:=prototype] [backend:=sim|serial] [port:=/dev/ttyACM0]
        [bridge_config:=prototype] [record:=true] [output:=runs/paper_sim/paper_sim.mcap]
        [foxglove:=8765]

The recorder starts first and the plant waits until DDS has matched the endpoints that
must see the first sample (the recorder's readers, the plant's writers), so the log holds
the run from its first sample. When the plant ends its run it publishes
/fwfr/plant/run_end and exits; every node exits on it (the recorder once it holds every
sample), and the launch shuts down once the recorder has closed its log (without
recording: 10 s after the plant exited, stopping any node still running). The recorder and
the trajectory run on the plant's /clock (use_sim_time); the observer and the controller
answer by the stamps their inputs carry, and run with the plant under SCHED_FIFO
(rt_priority) where the OS allows it.

Faults, as `fwfr-takeoff run` handles them (docs, Faults): a recorder that dies is
respawned and records into the next segment (<stem>.2.mcap, ...) while the loop goes on; a
dead observer or controller stalls a lockstep plant (it reports the missing node and gives
up after its retries) and, in real time, the plant's command timeout zeroes the torques.
"""
import os
import time

from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, OpaqueFunction,
                            RegisterEventHandler, TimerAction)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch_ros.actions import Node

ARGUMENTS = {
    'scenario': ('paper_sim', 'scenario name (config/<name>.yaml) or a YAML file'),
    'mode': ('', 'leg controller: adrc, lqr, lqg or none ("" = the scenario\'s)'),
    'profile': ('', 'robot profile laid over the scenario, e.g. prototype ("" = none)'),
    'backend': ('sim', 'plant backend: sim (software in the loop) or serial (the Nucleo)'),
    'port': ('', 'serial port of the Nucleo (backend serial)'),
    'bridge_config': ('prototype', 'backend serial: config/hardware/<name>.yaml or a file '
                      '(port speed, calibration)'),
    'record': ('true', 'record every topic to MCAP'),
    'output': ('', 'MCAP file ("" = runs/<scenario>/<scenario>.mcap)'),
    'realtime': ('false', 'plant at the sample rate on a steady clock instead of lockstep'),
    'rt_priority': ('40', 'real time: SCHED_FIFO priority of plant, gpi_observer and '
                    'controller (0 = the ordinary scheduler; refused by the OS: a warning)'),
    'foxglove': ('', 'serve the running graph to Foxglove on ws://127.0.0.1:<this port> '
                 '(node foxglove_live: the log as the recorder writes it, DDS with '
                 'record:=false; "" = no live view)'),
}


def _port(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ValueError(f'foxglove:={text}: must be a TCP port number (e.g. 8765)') from None


def _nodes(context):
    value = {name: context.launch_configurations[name] for name in ARGUMENTS}
    scenario = value['scenario']
    shared = ({'scenario_file': scenario} if scenario.endswith(('.yaml', '.yml'))
              else {'scenario.name': scenario})
    if value['profile']:
        shared['scenario.profile'] = value['profile']
    if value['mode']:
        shared['controller.mode'] = value['mode']
    record = value['record'].lower() in ('true', '1', 'yes')
    sim_time = dict(shared, use_sim_time=True)
    realtime = value['realtime'].lower() in ('true', '1', 'yes') or value['backend'] == 'serial'
    # real time only: a lockstep loop under SCHED_FIFO takes the recorder's CPU
    priority = int(value['rt_priority']) if realtime else 0
    # the control path answers by the stamps it carries: no /clock to wake it
    control = dict(shared, use_sim_time=False, realtime_priority=priority,
                   wait_for_recorder=record)
    plant_parameters = dict(shared, backend=value['backend'], realtime_priority=priority,
                            realtime=value['realtime'].lower() in ('true', '1', 'yes'),
                            wait_for_subscribers=3 if record else 2,
                            wait_for_recorder=record)
    if value['port']:
        plant_parameters['serial.port'] = value['port']
    plant_files = []
    if value['backend'] == 'serial':   # the Nucleo keeps the time: always real time
        from fwfr_takeoff.core.sim.scenario import hardware_config_path
        plant_files.append(str(hardware_config_path(value['bridge_config'])))
        plant_parameters['realtime'] = True
    nodes = []
    if record:
        stem = os.path.splitext(os.path.basename(scenario))[0]
        output = value['output'] or os.path.join('runs', stem, f'{stem}.mcap')
        os.makedirs(os.path.dirname(os.path.abspath(output)), exist_ok=True)
        nodes.append(Node(package='fwfr_takeoff', executable='recorder', name='recorder',
                          output='screen', respawn=True, respawn_delay=0.5,
                          respawn_max_retries=3,
                          parameters=[dict(sim_time, output=os.path.abspath(output),
                                           segment_after=time.time())]))
    for name in ('gpi_observer', 'controller', 'trajectory'):
        nodes.append(Node(package='fwfr_takeoff', executable=name, name=name,
                          output='screen',
                          parameters=[sim_time if name == 'trajectory' else control]))
    if value['foxglove']:   # a viewer's: the plant does not wait for it; it follows the
        # recorder's log as it grows (no writer delivers to it), the topics without one
        view = dict(shared, port=_port(value['foxglove']),
                    pace='real_time' if realtime else 'lockstep')
        if record:
            view['log'] = os.path.abspath(output)
        nodes.append(Node(package='fwfr_takeoff', executable='foxglove_live',
                          name='foxglove_live', output='screen', parameters=[view]))
    plant = Node(package='fwfr_takeoff', executable='plant', name='plant', output='screen',
                 parameters=[*plant_files, plant_parameters])
    nodes.append(plant)
    over = EmitEvent(event=Shutdown(reason='the run is over'))
    nodes.append(RegisterEventHandler(OnProcessExit(
        target_action=plant, on_exit=[TimerAction(period=10.0, actions=[over])])))
    if record:   # the recorder is the last to finish its work: the run is over with it
        nodes.append(RegisterEventHandler(OnProcessExit(
            target_action=nodes[0],   # a recorder that died is respawned instead
            on_exit=lambda event, _: [over] if event.returncode == 0 else [])))
    return nodes


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, (default, text) in ARGUMENTS.items()] + [OpaqueFunction(function=_nodes)])

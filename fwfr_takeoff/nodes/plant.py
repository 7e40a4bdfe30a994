"""
plant: the robot, simulated (backend `sim`) or the Nucleo over a serial port (`serial`).

The serial backend (nodes/serial_bridge.py, firmware/PROTOCOL.md) runs in real time on
the Nucleo's clock and publishes the same topics, but no /fwfr/plant/true_state.

Lockstep (default): the plant owns time. For sample k it publishes /clock and
/joint_states at t_k, waits for /fwfr/joint_commands stamped t_k, applies it over
[t_k, t_k+1] and only then advances. If the command is overdue (`lockstep_timeout`, wall
clock) it says which node is missing and sends the sample again (observer and controller
answer a repeated stamp idempotently); after `lockstep_retries` it gives up (exit 1).

Real time (`realtime: true`): the clock starts when the loop has answered the first sample
(t = 0 is the claw's release: until then the robot is held, as on the bench, and the
nodes' first answer, a few ms of warm-up on a busy machine, misses no deadline; an
unanswered first sample is sent again like a lockstep one). Then a steady-clock timer at
the sample rate; each tick applies the newest command for the previous sample, else holds
the last one (counted as late); a command older than `command_timeout` drives the torques
to zero. Counts and the
state-to-command latency go to /diagnostics (and so into the log).

Exit code: 0 when the run completed upright, 1 when the robot fell or the loop stalled.
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, UInt64

from ..core import contract as ifc
from ..core.bridge.calibration import Calibration
from ..core.bridge.hold import CommandHold
from ..core.bridge.latency import LatencyHistogram
from ..core.logs.cdr_fixed import pack_clock
from ..core.sim.loop import PlantStage
from ..core.sim.metrics import has_fallen
from .common import RECORDER_SILENT_S, STEADY, FwfrNode, NodeStartError, qos, run, to_time
from .serial_bridge import SerialBridge


RECORDER_LAG = 500        # lockstep: samples the recorder may lag before the plant waits


def _positive(value):
    return None if isinstance(value, (int, float)) and math.isfinite(value) and value > 0 \
        else 'must be a finite number > 0'


def _count(value):
    return None if isinstance(value, int) and value >= 0 else 'must be an integer >= 0'


def _boolean(value):
    return None if isinstance(value, bool) else 'must be true or false'


# (name, default, description, check) of the plant's own parameters
PARAMETERS = [
    ('backend', 'sim', 'sim: simulated chain; serial: the STM32 Nucleo over serial.port '
     '(always real time: the Nucleo keeps the time)',
     lambda v: None if v in ('sim', 'serial') else 'must be sim or serial'),
    ('realtime', False, 'publish at the sample rate on a steady clock instead of '
     'lockstep', _boolean),
    ('command_timeout', 0.05, 'real time: a command older than this zeroes the '
     'torques (s, steady clock)', _positive),
    ('lockstep_timeout', 5.0, 'lockstep: report and resend a sample whose command is '
     'this late (s, wall clock)', _positive),
    ('lockstep_retries', 3, 'lockstep: resends before giving up', _count),
    ('wait_for_subscribers', 2, 'subscribers of /joint_states to wait for before the '
     'first sample (observer, controller, recorder...)', _count),
    ('wait_for_recorder', False, 'also wait until DDS has matched the recorder with a '
     'publisher on every topic (set by fwfr-takeoff run)', _boolean),
    ('start_settle', 0.2, 'once the graph is complete, wait this long for discovery to '
     'match every endpoint before the first sample (s)', _positive),
    ('progress', False, 'print "progress k N" lines on stdout (used by fwfr-takeoff run)',
     _boolean),
    # the serial bridge (backend serial): firmware/PROTOCOL.md, config/hardware/prototype.yaml
    ('serial.port', '', 'serial port of the Nucleo, e.g. /dev/ttyACM0 (backend serial)',
     lambda v: None if isinstance(v, str) else 'must be a path'),
    ('serial.baud', 230400, 'UART speed of the link (bit/s, 8N1)',
     lambda v: None if isinstance(v, int) and v > 0 else 'must be an integer > 0'),
    ('serial.handshake_s', 2.0, 'give up when the Nucleo has not answered HELLO by then (s)',
     _positive),
    ('serial.stale_s', 0.2, 'no STATE frame for this long: the link is down and is reopened '
     '(s)', _positive),
    ('serial.tty_worker_priority', 0, 'SCHED_FIFO priority for the kernel\'s tty workers '
     '(kworker/u*, which hand the port\'s bytes to the reader) while the bridge runs, put '
     'back at its end; 0 = leave them alone. Above the graph\'s (40): beside a CPU-bound '
     'process they kept the answers on their cycle (docs, "On a busy PC")',
     lambda v: None if isinstance(v, int) and 0 <= v <= 99 else 'must be an integer 0..99'),
    ('calibration.offsets', [float(v) for v in Calibration().offsets], 'counts at θ = 0 of '
     'θ1, θ2 (AS5047, 0..16383) and θ3 (hip ADC, 0..4095)', None),
    ('calibration.scales', list(Calibration().scales), 'rad per count of θ1, θ2, θ3', None),
    ('calibration.directions', [1.0, 1.0, 1.0], 'sign of each sensor (1 or -1)', None),
    ('calibration.torque_gains', [1.0, 1.0], 'N·m sent to the Nucleo per N·m commanded, knee '
     'and hip (the actuators\' scale error, once measured)', None),
]


class PlantNode(FwfrNode):
    def __init__(self, **node_options):
        super().__init__('plant', 'plant', extra_parameters=PARAMETERS, exit_with_run=False,
                         **node_options)
        p = self.node_parameters
        if self.get_parameter('use_sim_time').value:
            raise NodeStartError('plant: owns the time and publishes /clock; it cannot run '
                                 'with use_sim_time:=true')
        scenario = self.scenario
        self.sensors = scenario.make_sensors()
        self.actuators = scenario.make_actuators()
        self.period_ns = scenario.sample_period_ns
        self.steps = scenario.steps
        self.actuated = ifc.actuated_joint_names(self.n)
        self.state_layout = ifc.joint_states_layout(self.n)
        self.command_layout = ifc.commands_layout(self.n)
        self.deadline_ns = None   # real time: the next tick on the steady clock (LeanSpin)
        self.overruns = 0         # real time: ticks that came over a period late
        self.diagnostics_due = False
        self.prepared = None      # (stamp, /joint_states, true state) of the next sample
        self.sent_at = {}         # stamp -> steady time (ns) it was published, until answered
        self.backpressure = self.node_parameters['wait_for_recorder']   # lockstep only
        self.held_since = None       # lockstep: a sample held back for the recorder since
        self.k = 0
        self.published = 0        # samples published (the bridge's may skip lost frames)
        self.waiting_since = None
        self.started = False
        self.finished = False
        self.exit_code = 0
        self.fell = False
        self.counts = {'refused_commands': 0, 'stale_commands': 0, 'late_commands': 0,
                       'timeouts': 0, 'resent_samples': 0, 'zeroed_samples': 0}
        self.latencies = LatencyHistogram()
        self.first_answer_ms = None   # real time: the loop's first answer (ms), the warm-up
        self.timed_out = False
        self.last_fault = ''
        self.hold = CommandHold(self.n - 1, self.node_parameters['command_timeout'])
        self.clock_pub = self.create_publisher(ClockMsg, ifc.CLOCK, qos(ifc.CLOCK))
        self.state_pub = self.create_publisher(JointState, ifc.JOINT_STATES,
                                               qos(ifc.JOINT_STATES))
        self.true_state_pub = self.create_publisher(JointState, ifc.TRUE_STATE,
                                                    qos(ifc.TRUE_STATE))
        self.diag_pub = self.create_publisher(DiagnosticArray, ifc.DIAGNOSTICS,
                                              qos(ifc.DIAGNOSTICS))
        self.run_end_pub = self.create_publisher(UInt64, ifc.RUN_END,
                                                 qos(ifc.RUN_END))
        # real time: which answer acted over each period. Offered in lockstep too (where
        # each answer acts over its own period and nothing is sent), so that the recorder
        # finds a writer for every topic of the contract
        self.acted_pub = self.create_publisher(Float64MultiArray, ifc.ACTED, qos(ifc.ACTED))
        self.acted = None         # real time: the /fwfr/plant/acted of the last period
        self.command_sub = self.create_subscription(JointState, ifc.JOINT_COMMANDS,
                                                    self.on_command, qos(ifc.JOINT_COMMANDS),
                                                    raw=True)
        self.bridge = SerialBridge(self) if p['backend'] == 'serial' else None
        # the simulated chain (none behind the serial bridge: the robot is the plant), built
        # last: it loads the integrator's compiled code (numba, about a second of CPU)
        # while DDS discovers the endpoints above in its own threads
        self.stage = None if self.bridge is not None else PlantStage(
            scenario.plant_model, scenario.sample_period, scenario.params['timing.substeps'],
            [scenario.initial_q])
        self.startup_timer = self.create_timer(0.05, self.try_start, clock=STEADY)
        self.last_wait_report = 0.0
        self.complete_since = None
        self.published_at = None

    # --- start --------------------------------------------------------------------
    def missing_nodes(self) -> list:
        missing = []
        if self.count_publishers(ifc.JOINT_COMMANDS) < 1:
            missing.append(f'no publisher on {ifc.JOINT_COMMANDS} (controller not running or '
                           f'not ready)')
        subscribers = self.state_pub.get_subscription_count()   # matched by DDS, not only known
        wanted = self.node_parameters['wait_for_subscribers']
        if subscribers < wanted:
            missing.append(f'{subscribers} of {wanted} subscribers on {ifc.JOINT_STATES}')
        if self.node_parameters['wait_for_recorder'] and \
                self.count_publishers(ifc.RECORDER_READY) < 1:
            missing.append('the recorder has not yet matched a publisher on every topic')
        # the first sample must reach the recorder, or the log misses it: every node that
        # reads /joint_states also reads /clock, and only the recorder the plant's own topics
        recorder = 1 if self.node_parameters['wait_for_recorder'] else 0
        return missing + self.unmatched(
            writers=((self.clock_pub, wanted), (self.true_state_pub, recorder),
                     (self.diag_pub, recorder), (self.acted_pub, recorder)),
            readers=((self.command_sub, 1),))

    def try_start(self):
        missing = self.missing_nodes()
        now = time.monotonic()
        if missing:
            self.complete_since = None
            if now - self.last_wait_report > 2.0:
                self.last_wait_report = now
                self.get_logger().info('waiting: ' + '; '.join(missing))
            return
        if self.complete_since is None:
            self.complete_since = now
        if now - self.complete_since < self.node_parameters['start_settle']:
            return
        self.startup_timer.cancel()
        self.started = True
        # real time (and the bridge) too, until the loop's first answer starts the clock
        self.create_timer(0.25, self.answer_watchdog, clock=STEADY)
        if self.bridge is not None:
            self.bridge.start()
            return
        mode = 'real time' if self.node_parameters['realtime'] else 'lockstep'
        self.get_logger().info(f'starting {self.scenario.name} ({mode}, {self.steps} steps of '
                               f'{self.period_ns / 1e6:g} ms)')
        self.publish_sample()

    # --- samples ------------------------------------------------------------------
    def publish_sample(self):
        """Measure sample k and publish it at once (lockstep, and a run's first sample)."""
        self.prepare_sample()
        self.send_sample()

    def prepare_sample(self):
        """
        Measure sample k and pack its messages.

        In real time this runs as soon as the command for the previous sample is in (its
        torque is all the step over the period needs), so that at the deadline the plant
        only publishes: the loop gets the whole period, not what the integration leaves.
        """
        stamp = self.k * self.period_ns
        stage = self.stage
        q_m, dq_m, effort_m = self.sensors.measure(stage.q, stage.dq, stage.reported)
        # the true state is packed once /joint_states is out (send_sample): the loop waits
        # for /joint_states only; the stage replaces its arrays, so these stay this sample's
        self.prepared = (stamp, self.state_layout.pack(stamp, q_m[0], dq_m[0], effort_m[0]),
                         (stage.q[0], stage.dq[0], stage.effort[0]))
        if has_fallen(stage.q[0], self.scenario.q0, self.scenario.fall_threshold):
            self.fell = True

    def send_sample(self):
        """Publish the prepared sample: /joint_states first (the loop waits for it)."""
        stamp, msg, true_state = self.prepared
        self.prepared = None
        self.current_stamp = stamp
        self.current_message = msg
        self.published += 1
        self.published_at = time.monotonic_ns()
        self.sent_at[stamp] = self.published_at
        self.sent_at.pop(stamp - 100 * self.period_ns, None)   # unanswered for 100 samples
        self.trace('publish', stamp)
        self.publish_kept(self.state_pub, stamp, msg)
        self.waiting_since = time.monotonic()
        self.clock_pub.publish(pack_clock(stamp))
        self.publish_kept(self.true_state_pub, stamp,
                          self.state_layout.pack(stamp, *true_state))
        if self.acted is not None:   # the period before this sample, after the loop's message
            self.acted_pub.publish(self.acted)
            self.acted = None
        k = stamp // self.period_ns
        if self.node_parameters['progress'] and k % 100 == 0:
            print(f'progress {k} {self.steps}', flush=True)
        if k % 500 == 0:
            if self.deadline_ns is None:
                self.publish_diagnostics('running')
            else:   # real time: in the slack after this sample's command, not before it
                self.diagnostics_due = True

    def recorder_lags(self) -> bool:
        """
        Lockstep: tell whether the recorder is more than RECORDER_LAG samples behind.

        Lockstep runs as fast as the machine allows, and a recorder that gets less CPU than
        the loop (several graphs on two cores) falls behind; past the writers' history it
        would lose samples, and a plant that ends first takes the unacknowledged ones with
        it. So the plant holds the next sample back until the recorder's progress
        (/fwfr/recorder/progress) says it caught up. (DDS acknowledgements cannot serve:
        Fast DDS acknowledges on its heartbeat period, seconds.)
        """
        return self.backpressure and self.k - self.recorder_progress > RECORDER_LAG

    def on_recorder_progress(self, msg: UInt64):
        super().on_recorder_progress(msg)
        if not self.backpressure and self.node_parameters['wait_for_recorder']:
            # a recorder came back (restarted after it was given up): wait for it again,
            # or a control path under SCHED_FIFO leaves it behind until samples are lost
            self.backpressure = True
            self.get_logger().info('the recorder reports progress again: the loop waits '
                                   'for it when it lags')
        if self.held_since is not None and not self.recorder_lags():
            self.held_since = None
            self.publish_sample()

    def advance(self, command):
        refused = int(self.actuators.refused[0])
        acting = self.actuators.apply(self.k, np.array([command], dtype=float))
        self.stage.advance(acting, self.actuators.sent)
        if self.actuators.refused[0] > refused:
            self.counts['refused_commands'] = int(self.actuators.refused[0])
            self.get_logger().warning(f'sample {self.k}: command {list(command)} refused '
                                      f'(not finite): zero torque applied')
        self.k += 1

    def end_after_this_sample(self) -> bool:
        return self.fell or self.k >= self.steps

    def finish(self):
        if self.finished:
            return
        self.finished = True
        self.exit_code = 1 if self.fell or self.counts['timeouts'] > \
            self.node_parameters['lockstep_retries'] else 0
        verdict = 'FELL' if self.fell else ('stalled' if self.exit_code else 'completed')
        self.publish_diagnostics(verdict)
        self.run_end_pub.publish(UInt64(data=self.published))
        if self.node_parameters['progress']:
            print(f'progress {self.k} {self.steps}', flush=True)
        self.get_logger().info(f'{verdict} after {self.k} steps; ' + ', '.join(
            f'{k} {v}' for k, v in self.counts.items()))
        self.deadline_ns = None
        self.finished_at = time.monotonic()
        self.create_timer(0.2, self.stop, clock=STEADY)   # let /diagnostics go out first

    def stop(self):
        """Exit; in lockstep not before the recorder holds the run (or stopped answering)."""
        if self.recorder_has_run(self.published, self.finished_at):
            self.done = True

    def shutdown_hook(self):
        if self.bridge is not None:
            self.bridge.close()   # enable 0: the actuators off before the node goes

    def command_effort(self, data: bytes):
        """(stamp_ns, Γ2..Γn in this node's joint order) of a raw command, or None if unfit."""
        decoded = self.read_joint_state(ifc.JOINT_COMMANDS, data, self.command_layout)
        if decoded is None:
            return None
        stamp, names, _, _, effort = decoded
        if not self.check_joint_names(ifc.JOINT_COMMANDS, names, self.actuated):
            return None
        if len(effort) != self.n - 1:
            self.get_logger().error(f'{ifc.JOINT_COMMANDS}: {len(effort)} efforts for '
                                    f'{self.n - 1} actuated joints; ignored')
            return None
        return stamp, list(effort)

    def on_command(self, data: bytes):
        if not self.started or self.finished:
            return
        command = self.command_effort(data)
        if command is None:
            return
        stamp, effort = command
        self.trace('take', stamp)
        if self.bridge is not None:
            self.bridge.on_command(stamp, effort)
            return
        if self.node_parameters['realtime']:
            now = time.monotonic_ns()
            if not self.hold.offer(stamp, effort, now / 1e9, self.current_stamp):
                self.counts['stale_commands'] = self.hold.stale
                return
            if self.deadline_ns is None:
                # the first answer: the clock starts at it, on absolute deadlines (a late
                # wake-up never shifts the ticks after it)
                self.deadline_ns = now + self.period_ns
                self.started_by_answer(now - self.sent_at.pop(stamp))
            if stamp in self.sent_at:   # every answer counts, a late one too
                self.latencies.add(now - self.sent_at.pop(stamp))
            if stamp == self.current_stamp:
                if self.prepared is None and not self.end_after_this_sample():
                    self.step(now)   # in time: the next sample waits for its deadline
                self._publish_due_diagnostics()
            return
        if stamp != self.current_stamp:
            self.counts['stale_commands'] += 1
            return
        if self.end_after_this_sample():
            self.finish()
            return
        self.advance(effort)
        if self.recorder_lags():
            self.held_since = time.monotonic()   # published once the recorder caught up
            return
        self.publish_sample()

    def started_by_answer(self, latency_ns: int) -> None:
        """Real time: the loop answered the first sample after latency_ns; the run's clock runs."""
        self.waiting_since = None
        self.first_answer_ms = latency_ns / 1e6
        self.get_logger().info(f'the loop answered the first sample after '
                               f'{self.first_answer_ms:.2f} ms')

    def answer_watchdog(self):
        """Resend an unanswered sample (lockstep; real time's first); let a mute recorder go."""
        if self.held_since is not None and \
                time.monotonic() - self.held_since > RECORDER_SILENT_S:
            self.backpressure = False
            self.held_since = None
            self.get_logger().warning(
                f'the recorder reported no progress for {RECORDER_SILENT_S} s (gone?): the '
                'loop goes on without waiting for it')
            self.publish_sample()
        if self.finished or self.waiting_since is None or self.held_since is not None or \
                self.deadline_ns is not None:   # real time, running: the hold's timeout rules
            return
        if time.monotonic() - self.waiting_since < self.node_parameters['lockstep_timeout']:
            return
        self.counts['timeouts'] += 1
        missing = self.missing_nodes() or [f'{ifc.JOINT_COMMANDS} is offered but did not answer']
        self.get_logger().error(f'no command for sample {self.k} (t = '
                                f'{self.current_stamp / 1e9:.3f} s) after '
                                f'{self.node_parameters["lockstep_timeout"]} s: '
                                + '; '.join(missing))
        if self.counts['timeouts'] > self.node_parameters['lockstep_retries']:
            self.finish()
            return
        self.counts['resent_samples'] += 1
        self.state_pub.publish(self.current_message)
        self.waiting_since = time.monotonic()

    def on_deadline(self):
        """Real time: the tick of the steady clock (LeanSpin calls it once the deadline passed)."""
        now = time.monotonic_ns()
        self.trace('tick', (self.k + 1) * self.period_ns)
        self.deadline_ns += self.period_ns
        if now >= self.deadline_ns:   # over a period late (the machine stalled): no burst
            self.overruns += 1
            self.deadline_ns = now + self.period_ns
        self.realtime_tick(now)

    def _publish_due_diagnostics(self) -> None:
        if self.diagnostics_due:
            self.diagnostics_due = False
            self.publish_diagnostics('running')

    def realtime_tick(self, now: int):
        """Publish the next sample; compute it first if its command did not come in time."""
        if self.finished:
            return
        if self.prepared is None:
            self._publish_due_diagnostics()   # no command came for the last sample
            if self.end_after_this_sample():
                self.finish()
                return
            self.step(now)
        self.send_sample()

    def step(self, now: int):
        """Apply the held command over the period (late or missing: counted) and prepare."""
        applied = self.hold.apply(now / 1e9, self.current_stamp)
        timed_out = applied.timed_out
        self.counts['late_commands'] += applied.late
        self.counts['zeroed_samples'] += applied.missing or applied.timed_out
        if timed_out != self.timed_out:   # report each change at once, not at the next 1 s
            self.timed_out = timed_out
            if timed_out:
                self.last_fault = (f'command timeout at t = {self.k * self.period_ns / 1e9:.3f}'
                                   f" s: no command for {self.node_parameters['command_timeout']}"
                                   ' s, torques zero')
                self.get_logger().error(self.last_fault)
            self.publish_diagnostics(self.last_fault if timed_out else 'commands again')
        self.acted = ifc.pack_acted(self.current_stamp, ifc.NO_ANSWER if applied.answer_ns is None
                                    else applied.answer_ns)
        self.advance(applied.effort)
        self.prepare_sample()

    def publish_diagnostics(self, message: str):
        values = [('sample', str(self.k)), ('steps', str(self.steps)),
                  ('fell', str(self.fell).lower())]
        values += [(k, str(v)) for k, v in self.counts.items()]
        values += [('overruns', str(self.overruns)),
                   ('command_timeout', str(self.timed_out).lower()),
                   ('last_fault', self.last_fault)]
        values += self.latencies.diagnostics()
        if self.first_answer_ms is not None:   # not in the latencies: it waited no deadline
            values.append(('first_answer_ms', f'{self.first_answer_ms:.3f}'))
        if self.bridge is not None:
            values += [(k, str(v)) for k, v in {**self.bridge.link_counters(),
                                                **self.bridge.calibration_values()}.items()]
        level = DiagnosticStatus.ERROR if self.fell or self.timed_out else DiagnosticStatus.OK
        status = DiagnosticStatus(level=level, name='fwfr_takeoff/plant', message=message,
                                  hardware_id=self.node_parameters['backend'],
                                  values=[KeyValue(key=k, value=v) for k, v in values])
        diag = DiagnosticArray()
        diag.header.stamp = to_time(self.k * self.period_ns)
        diag.status = [status]
        self.diag_pub.publish(diag)


def main(args=None):
    sys.exit(run(PlantNode, args))


if __name__ == '__main__':
    main()

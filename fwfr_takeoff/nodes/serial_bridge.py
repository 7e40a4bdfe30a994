"""
The plant's serial backend: the Nucleo's STATE frames in, COMMAND frames out.

The Nucleo keeps the time (500 Hz): every STATE becomes /clock and /joint_states stamped
`sample · period` (the sample counter unwrapped), with the angles from the calibration and
the rates as the filtered differences of the sensor model (the Nucleo sends angles only).
The Nucleo applies every command exactly `actuators.delay_samples` cycles after the sample
it answers (asked for in HELLO; protocol version 2), so the robot's actuation delay is the
one the controller compensates, whatever the link's jitter within that window: at 500 Hz
and 230400 bit/s a STATE and a COMMAND take 1.43 ms of the 2 ms cycle on the wire, and
the prototype's profile asks for 2 cycles. A Nucleo announcing another cycle period than
the scenario's is refused. A command is sent at once if the cycle it is for has not begun
(an answer to the sample before the newest can still make it); the command-hold policy of
the core (`CommandHold`) says when the torques must go to zero: then `enable = 0` is sent
every cycle until commands come back. A NaN or infinite torque is never sent (counted). The
run ends after the scenario's duration or a fall, with `enable = 0`.

The start (core/bridge/start.py): the first STATE is published as sample 0 and the STATEs
after it wait for the loop's answer to it (the graph's first answer takes longer than an
answer may, while its endpoints warm up; the robot is held, the torques off); sample 0
then becomes the newest of them, and t = 0 is the release, as in a simulated run.
"""
from __future__ import annotations

import time
from collections import deque

import numpy as np

from ..core.bridge.calibration import Calibration, CalibrationError
from ..core.bridge.protocol import ENABLED, MAX_ANSWER_CYCLES
from ..core.bridge.start import StartHold
from ..core.contract import NO_ANSWER, pack_acted
from ..core.control.limits import saturate
from ..core.logs.cdr_fixed import pack_clock
from ..core.sim.metrics import has_fallen
from ..core.sim.sensors import SensorModel
from ..hardware.link import LinkError, NucleoLink
from ..scheduling import raise_tty_workers, restore_threads
from .common import STEADY, NodeStartError


class SerialBridge:
    """The serial backend of one PlantNode (it publishes through the node's publishers)."""

    def __init__(self, node):
        self.node = node
        p, scenario = node.node_parameters, node.scenario
        if scenario.model.n != 3:
            raise NodeStartError(f'plant: the Nucleo protocol carries 3 joints; scenario '
                                 f'{scenario.name} has {scenario.model.n}')
        if not p['serial.port']:
            raise NodeStartError('plant: backend serial needs serial.port (e.g. /dev/ttyACM0)')
        try:
            self.calibration = Calibration(
                offsets=tuple(p['calibration.offsets']), scales=tuple(p['calibration.scales']),
                directions=tuple(p['calibration.directions']),
                torque_gains=tuple(p['calibration.torque_gains']))
        except CalibrationError as exc:
            raise NodeStartError(f'plant: {exc}') from None
        self.rates = SensorModel(3, scenario.sample_period, velocity='difference',
                                 velocity_cutoff_hz=scenario.params['sensors.velocity_cutoff_hz'])
        self.answer_cycles = scenario.params['actuators.delay_samples']
        if not 1 <= self.answer_cycles <= MAX_ANSWER_CYCLES:
            raise NodeStartError(
                f'plant: the Nucleo applies a command 1 to {MAX_ANSWER_CYCLES} cycles after its '
                f'sample; actuators.delay_samples is {self.answer_cycles} (the prototype '
                'profile sets 2)')
        self.link = NucleoLink(p['serial.port'], p['serial.baud'], self._on_state,
                               period_us=round(scenario.sample_period * 1e6),
                               answer_cycles=self.answer_cycles,
                               handshake_s=p['serial.handshake_s'], stale_s=p['serial.stale_s'],
                               on_event=self._on_event)
        try:
            self.link.open()   # a port that cannot be opened stops the node now, named
        except LinkError as exc:
            raise NodeStartError(f'plant: {exc}') from None
        self.incoming: deque = deque()
        self.events: deque = deque()
        self.wake = node.create_guard_condition(self._drain)
        self.base = None          # unwrapping of the 16-bit sample counter
        self.last_raw = 0
        self.last_time_us = 0
        self.new_session = False  # a reconnect: the next STATE starts a new session
        self.final_stamp = None   # the last sample of the run, once it has come
        self.end_timer = None
        node.current_stamp = -1
        self.k = -1
        self.zeroing = False
        self.sent: dict = {}            # COMMAND seq -> the torques it asked for (N·m)
        self.acting = np.zeros(2)       # the torques acting over the current cycle (N·m)
        self.answered: dict = {}        # COMMAND seq -> the sample it answered
        self.arrived_ns: dict = {}      # sample (unwrapped) -> steady time read off the port
        self.answered_samples: set = set()   # samples (unwrapped) answered, not yet due
        node.counts['limited_commands'] = 0     # commands beyond the actuators' limits
        self.delays = [0] * 6           # cycles from a sample to the cycle applying its answer
        self.start_hold = StartHold()        # the STATEs after sample 0 until its answer
        self.first_arrival_ns = 0       # steady time sample 0 was read off the port
        self.tty_workers: dict = {}     # kernel threads raised, and what to put back

    # --- the link's thread -----------------------------------------------------------
    def _on_state(self, state, steady_s):
        self.incoming.append((state, steady_s))
        self.wake.trigger()

    def _on_event(self, text):
        if text.startswith('link up') and self.base is not None:
            self.new_session = True
        self.events.append(text)
        self.wake.trigger()

    # --- the node's thread -----------------------------------------------------------
    def start(self):
        node = self.node
        try:
            self.link.start()
        except LinkError as exc:
            node.get_logger().error(str(exc))
            node.exit_code = 2
            node.done = True
            return
        self._raise_tty_workers(node.node_parameters['serial.tty_worker_priority'])
        node.get_logger().info(f'starting {node.scenario.name} on the Nucleo at '
                               f"{node.node_parameters['serial.port']} (real time, "
                               f'{node.steps} steps of {node.period_ns / 1e6:g} ms)')

    def _drain(self):
        node = self.node
        while self.events:
            text = self.events.popleft()
            # one logging call per severity: rclpy ties a call site to one severity (the
            # same line logging info and error raised "Logger severity cannot be changed")
            if text.startswith('link down'):
                node.last_fault = text
                node.get_logger().error(text)
            else:
                node.get_logger().info(text)
            node.publish_diagnostics(text)
        while self.incoming and self.final_stamp is None:
            self._publish(*self.incoming.popleft())

    def _publish(self, state, steady_s):
        node = self.node
        if self.start_hold.waiting:
            if self.start_hold.holds(self.calibration.angles(state), (state, steady_s)):
                return
            node.waiting_since = None   # the clock runs: the answers to come are late or not
            node.get_logger().warning(
                f'the robot moved {self.start_hold.moved_deg:.2f} deg before the loop '
                'answered its first sample (not held?): t = 0 stays at the first sample, '
                'the first answers late')
        previous_k = self.k
        if self.base is None:
            self.base, self.k = state.sample, 0
        elif self.new_session:   # the Nucleo counts from 0 again: bridge the gap by its clock
            elapsed_us = (state.time_us - self.last_time_us) % 2 ** 32
            self.k += max(1, round(elapsed_us * 1000 / node.period_ns))
        else:
            step = (state.sample - self.last_raw) % 65536
            if step == 0:
                return   # the same sample twice: nothing new
            self.k += step
        self.new_session = False
        self.last_raw, self.last_time_us = state.sample, state.time_us
        node.started = True
        node.k = self.k
        stamp = self.k * node.period_ns
        angles = self.calibration.angles(state)
        _, rates, _ = self.rates.measure(angles[None], np.zeros((1, 3)), np.zeros((1, 3)),
                                         periods=max(1, self.k - previous_k))
        # /joint_states carries the torque that acted over the last period: the command the
        # Nucleo applied in the previous cycle (its command_seq), within the limits. After
        # a lost STATE no answer to it was sent, so that cycle held what this one applies.
        applying = (saturate(self.sent.get(state.command_seq, np.zeros(2)),
                             node.scenario.torque_limits)
                    if state.flags & ENABLED else np.zeros(2))
        effort = np.concatenate(([0.0], applying if self.k - previous_k > 1 else self.acting))
        self.acting = applying
        answered = self.answered.get(state.command_seq) if state.flags & ENABLED else None
        if answered is not None:   # as the Nucleo saw it
            self.delays[min(self.k - answered, len(self.delays) - 1)] += 1
        node.current_stamp = stamp
        node.published += 1
        msg = node.state_layout.pack(stamp, angles, rates[0], effort)
        node.current_message = msg
        node.published_at = time.monotonic_ns()
        self.arrived_ns[self.k] = round(steady_s * 1e9)   # when the reader thread had it
        node.trace('arrive', stamp, self.arrived_ns[self.k])
        node.trace('publish', stamp)
        node.publish_kept(node.state_pub, stamp, msg)   # first: the answer waits for it
        node.clock_pub.publish(pack_clock(stamp))
        # which answer the Nucleo applies over this cycle (its command_seq), for the re-run
        node.acted_pub.publish(pack_acted(stamp, NO_ANSWER if answered is None
                                          else answered * node.period_ns, state.sample))
        if self.k == 0 and previous_k < 0:
            self.start_hold.begin(angles)   # the run starts with the answer to it
            self.first_arrival_ns = self.arrived_ns[0]
            node.waiting_since = time.monotonic()   # resent if unanswered (lockstep_timeout)
        # the sample whose answer acts from this cycle on: if none was sent for it, its
        # answer is late (it acts later, or never; the Nucleo holds the last one meanwhile)
        due = self.k - self.answer_cycles
        if due >= 0 and due not in self.answered_samples:
            node.counts['late_commands'] += 1
        self.answered_samples = {k for k in self.answered_samples if k > due}
        self.arrived_ns = {k: t for k, t in self.arrived_ns.items() if k > due}
        if not self.calibration.in_range(state):
            node.counts.setdefault('out_of_range', 0)
            node.counts['out_of_range'] += 1
        applied = node.hold.apply(steady_s, stamp)
        if applied.timed_out or (applied.missing and self.k > 0):
            node.counts['zeroed_samples'] += 1
            self.link.send_command(state.sample, False, 0, 0)
            if applied.timed_out and not node.timed_out:
                node.timed_out = True
                node.last_fault = (f'command timeout at t = {stamp / 1e9:.3f} s: no command '
                                   f"for {node.node_parameters['command_timeout']} s, "
                                   'actuators disabled')
                node.get_logger().error(node.last_fault)
                node.publish_diagnostics(node.last_fault)
        elif node.timed_out:
            node.timed_out = False
            node.publish_diagnostics('commands again')
        if has_fallen(angles, node.scenario.q0, node.scenario.fall_threshold):
            node.fell = True
        if node.node_parameters['progress'] and self.k % 100 == 0:
            print(f'progress {self.k} {node.steps}', flush=True)
        if self.k % 500 == 0:
            node.publish_diagnostics('running')
        if node.fell or self.k >= node.steps:
            # actuators off; the run ends with the answer to this last sample (so that the
            # log holds it, as a simulated run's does) or after command_timeout
            self.link.end_session(state.sample)
            self.final_stamp = stamp
            self.end_timer = node.create_timer(node.node_parameters['command_timeout'],
                                               self._end, clock=STEADY)

    def _end(self):
        self.end_timer.cancel()
        self.node.finish()

    def on_command(self, stamp, effort):
        node = self.node
        if self.final_stamp is not None:   # the run is over: nothing more is sent
            if stamp == self.final_stamp:
                self._end()
            return
        now = time.monotonic_ns()
        if not node.hold.offer(stamp, effort, now / 1e9, node.current_stamp):
            node.counts['stale_commands'] = node.hold.stale
            return
        if stamp == 0 and node.first_answer_ms is None:
            self._start_with_first_answer(now)
        behind = (node.current_stamp - stamp) // node.period_ns   # samples behind the newest
        if behind >= self.answer_cycles:
            return   # the cycle it was for has begun at the Nucleo: held, not sent
        # the bridge is the robot's plant: it applies the actuators' limits itself, before
        # the Nucleo does (defence in depth)
        effort = np.asarray(effort, dtype=float)
        limits = node.scenario.torque_limits
        if np.any(np.isfinite(effort) & (saturate(effort, limits) != effort)):
            node.counts['limited_commands'] += 1
        counts = self.calibration.command_counts(effort, limits)
        if counts is None:
            node.counts['refused_commands'] += 1
            node.get_logger().warning(f'command {list(effort)} refused (not finite): not sent')
            return
        seq = self.link.send_command((self.last_raw - behind) % 65536, True, *counts)
        if seq is not None:
            self.answered_samples.add(self.k - behind)
            # where the Nucleo would measure it: its STATE's arrival at the port (the last
            # byte read) to the COMMAND's write, the bridge's own I/O included
            arrived = self.arrived_ns.get(self.k - behind)
            if arrived is not None:
                node.latencies.add(time.monotonic_ns() - arrived)
            node.trace('write', stamp)
            self.sent[seq] = self.calibration.counts_to_torques(*counts)
            self.answered[seq] = self.k - behind

    def _start_with_first_answer(self, now_ns: int) -> None:
        """Make sample 0 the newest cycle the robot was held in; its answer acts from there."""
        node = self.node
        node.started_by_answer(now_ns - self.first_arrival_ns)
        if not self.start_hold.waiting:   # it moved: the clock kept the first STATE's time
            return
        del self.arrived_ns[0]   # its time is the warm-up's, not a cycle's latency
        newest = self.start_hold.answered()
        if newest is not None:
            state, steady_s = newest
            self.last_raw, self.last_time_us = state.sample, state.time_us
            node.trace('rebase', 0, round(steady_s * 1e9))

    def link_counters(self) -> dict:
        """
        Return the link's counters, and how many samples after its sample answers acted.

        on_intended_cycle_percent: the share of the applied answers that acted on the cycle
        asked for in HELLO (answer_cycles), as the Nucleo's STATEs report them.
        """
        applied = sum(self.delays)
        on_time = self.delays[self.answer_cycles]
        counters = self.link.counters()
        # the link's own last fault (a failed reconnect, say) beside the node's last_fault
        counters['link_fault'] = counters.pop('last_fault')
        return dict(counters, answer_cycles=self.answer_cycles,
                    on_intended_cycle_percent=(f'{100.0 * on_time / applied:.2f}'
                                               if applied else 'n/a'),
                    applied_after_samples=' '.join(
                        f'{k}{"+" if k == len(self.delays) - 1 else ""}:{n}'
                        for k, n in enumerate(self.delays) if n))

    def calibration_values(self) -> dict:
        """Return the calibration the angles and torques went through (a log holds it)."""
        return {f'calibration.{name}': str(list(getattr(self.calibration, name)))
                for name in ('offsets', 'scales', 'directions', 'torque_gains')}

    def _raise_tty_workers(self, priority: int) -> None:
        """serial.tty_worker_priority: the kernel's tty workers above the graph, if allowed."""
        if not priority:
            return
        self.tty_workers, refused = raise_tty_workers(priority)
        logger = self.node.get_logger()
        if refused:
            logger.warning(f'serial.tty_worker_priority {priority} refused by the OS '
                           f'({refused}): the tty workers stay on the ordinary scheduler')
        else:
            logger.info(f'the kernel\'s tty workers under SCHED_FIFO {priority} while the '
                        f'bridge runs ({len(self.tty_workers)} threads changed)')

    def close(self):
        restore_threads(self.tty_workers)
        self.link.close()

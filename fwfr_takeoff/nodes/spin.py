"""
The spin loop of every node: one reused rcl wait set, messages taken as soon as they wait.

Why not `SingleThreadedExecutor.spin_once`: it rebuilds its wait set on every call (a
Python generator, an ExitStack of context managers, a Task per callback) and serves
timers before subscriptions, one callback per call. Measured on the graph (py-spy,
docs, Performance) that was about half of each node's time per sample, and it made a
real-time plant serve its tick before a command that was already waiting.

`LeanSpin` instead
- keeps one `_rclpy.WaitSet` and rebuilds it only when the node's entities change;
- after each wait takes every message of every ready subscription (in arrival order per
  topic) and calls the subscription's callback directly;
- calls `node.on_deadline()` once the steady clock passes `node.deadline_ns` (an absolute
  deadline, so a late wake-up never shifts the next one), after taking every message that
  is waiting by then: a command that arrived in time is never counted late;
- calls the callback of a triggered guard condition (the serial link's thread wakes the
  node by one) directly, and every guard's after the executor has run (its wait may have
  reset a trigger): a guard's callback must be a drain of its queue, harmless when called
  with nothing waiting;
- leaves timers, services (the parameter services `ros2 param` uses) and event handlers
  to the ordinary executor, which it calls only when one is ready; services and event
  handlers are looked for every SLOW_LANE_S only, in a wait set of their own (in the
  sample's wait they cost more than the sample's messages).

Nodes stay ordinary rclpy nodes: a node that sets no deadline and uses timers and
callbacks works unchanged; the loop only changes when and how cheaply they are served.
"""
from __future__ import annotations

import time

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.waitable import NumberOfEntities

SLOW_LANE_S = 0.05   # s: how often service requests and QoS events are looked for


class LeanSpin:
    """Spin `node` with `executor` (a SingleThreadedExecutor holding it) as described above."""

    def __init__(self, node, executor):
        self.node = node
        self.executor = executor
        self._entities = None
        self._wait_set = None
        self._slow_set = None
        self._subscriptions = ()
        self._others = False
        self._guards = []
        self._slow_polled = 0.0

    def _rebuild_if_changed(self) -> None:
        node = self.node
        entities = (tuple(node.subscriptions), tuple(node.timers), tuple(node.guards),
                    tuple(node.services), tuple(node.clients), tuple(node.waitables))
        if entities == self._entities:
            return
        self._entities = entities
        subs, timers, guards, services, clients, waitables = entities
        self._wait_set = _rclpy.WaitSet(len(subs), len(guards), len(timers), len(clients), 0,
                                        0, node.context.handle)
        slow = NumberOfEntities(0, 0, 0, 0, len(services))
        for waitable in waitables:
            slow += waitable.get_num_entities()
        self._slow_set = _rclpy.WaitSet(
            slow.num_subscriptions, slow.num_guard_conditions, slow.num_timers,
            slow.num_clients, slow.num_services, slow.num_events, node.context.handle)
        self._subscriptions = tuple((s.handle, s.msg_type, s.raw, s.callback) for s in subs)

    def _wait(self, timeout_ns: int) -> list:
        """Wait up to timeout_ns; return the subscriptions that have messages."""
        subs, timers, guards, services, clients, waitables = self._entities
        ws = self._wait_set
        ws.clear_entities()
        for handle, *_ in self._subscriptions:
            ws.add_subscription(handle)
        for tmr in timers:
            ws.add_timer(tmr.handle)
        for gc in guards:
            ws.add_guard_condition(gc.handle)
        for cli in clients:
            ws.add_client(cli.handle)
        ws.wait(timeout_ns)
        ready = set(ws.get_ready_entities('subscription'))
        guards_ready = set(ws.get_ready_entities('guard_condition'))
        self._guards = [gc for gc in guards if gc.handle.pointer in guards_ready]
        self._others = bool(ws.get_ready_entities('timer') or
                            ws.get_ready_entities('client'))
        return [entry for entry in self._subscriptions if entry[0].pointer in ready]

    def _slow_lane_ready(self) -> bool:
        """
        Tell whether a service request or an event waits (polled every SLOW_LANE_S at most).

        The parameter services (seven per node) and the QoS event handlers (two per
        endpoint) made each wait cost 60-90 µs on this machine, several times a sample
        (rmw's wait attaches to every entity): they wait here instead, so `ros2 param`
        is answered within SLOW_LANE_S and an incompatible-QoS warning comes as late.
        """
        now = time.monotonic()
        if now - self._slow_polled < SLOW_LANE_S:
            return False
        self._slow_polled = now
        _, _, _, services, _, waitables = self._entities
        if not services and not waitables:   # rcl refuses to wait on an empty set
            return False
        ws = self._slow_set
        ws.clear_entities()
        for srv in services:
            ws.add_service(srv.handle)
        for waitable in waitables:
            waitable.add_to_wait_set(ws)
        ws.wait(0)
        return bool(ws.get_ready_entities('service') or any(w.is_ready(ws) for w in waitables))

    @staticmethod
    def _take_all(ready) -> None:
        for handle, msg_type, raw, callback in ready:
            while True:
                taken = handle.take_message(msg_type, raw)
                if taken is None:
                    break
                callback(taken[0])

    def spin_once(self, timeout_s: float) -> None:
        """Serve what is ready, waiting at most timeout_s (s) or until the node's deadline."""
        self._rebuild_if_changed()
        timeout_ns = int(timeout_s * 1e9)
        deadline = getattr(self.node, 'deadline_ns', None)
        if deadline is not None:
            timeout_ns = max(0, min(timeout_ns, deadline - time.monotonic_ns()))
        self._take_all(self._wait(timeout_ns))
        for gc in self._guards:   # a guard condition is reset by the wait that saw it
            gc.callback()
        if self._others or self._slow_lane_ready():
            self.executor.spin_once(timeout_sec=0)
            # the executor's wait also holds the node's guard conditions: one triggered
            # since ours (the serial link's reader thread, any time) was reset by it, and
            # the executor serves one callback a call, the timer's first. Unserved, the
            # STATE waited for the next trigger, a cycle later (every 0.25 s, when the
            # plant's watchdog timer met a STATE): so every guard's callback runs here
            for gc in self._entities[2]:
                gc.callback()
        deadline = getattr(self.node, 'deadline_ns', None)
        if deadline is not None and time.monotonic_ns() >= deadline:
            self._rebuild_if_changed()
            self._take_all(self._wait(0))   # what arrived up to the deadline counts in time
            self.node.on_deadline()

"""
A viewer of the live view: a WebSocket client of Foxglove's protocol, in a thread.

It subscribes to the channels `foxglove_live` advertises (every one, or those named) and
keeps what comes, as a viewer would take it; `bench --viewer` measures what such a viewer
costs the graph, and the live view's test checks what it receives.
"""
from __future__ import annotations

import json
import struct
import threading
import time


TOGGLE_S = 0.05   # s: the longest a change of `watching` waits for the next message
QUIET_S = 10.0    # s without a message from the server: the client ends


class FoxgloveClient(threading.Thread):
    """
    Subscribe to the channels the server on 127.0.0.1:port advertises; keep what comes.

    topics: the channels' topics to subscribe to (None: every one advertised).
    Clear `watching` to unsubscribe from them all, set it to subscribe again (within
    TOGGLE_S); `toggles` holds (CLOCK_MONOTONIC ns, watching) of each change sent.
    """

    def __init__(self, port: int, connect_s: float = 120.0, topics=None):
        super().__init__(daemon=True)
        self.port, self.connect_s = port, connect_s
        self.topics = None if topics is None else set(topics)
        self.received: dict = {}    # topic -> [(log_time_ns, payload)]
        self.connected = threading.Event()
        self.advertised: list = []
        self.watching = threading.Event()
        self.watching.set()
        self.toggles: list = []

    def run(self):
        from websockets.sync.client import connect
        deadline = time.monotonic() + self.connect_s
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
        with ws:
            self._serve(ws)

    def _serve(self, ws) -> None:
        subscriptions: dict = {}   # subscription id -> topic (ids never reused)
        active: dict = {}          # channel id -> subscription id, while watching
        wanted: dict = {}          # channel id -> topic of the channels to take
        watching = True
        quiet_since = time.monotonic()
        while True:
            if self.watching.is_set() != watching:
                watching = not watching
                if watching:
                    self._subscribe(ws, wanted, subscriptions, active)
                else:
                    ws.send(json.dumps({'op': 'unsubscribe',
                                        'subscriptionIds': list(active.values())}))
                    active.clear()
                self.toggles.append((time.monotonic_ns(), watching))
            try:
                message = ws.recv(timeout=TOGGLE_S)
            except TimeoutError:
                if time.monotonic() - quiet_since > QUIET_S:
                    return
                continue
            except Exception:   # closed at the end of the run
                return
            quiet_since = time.monotonic()
            if isinstance(message, str):
                op = json.loads(message)
                if op['op'] == 'advertise':
                    self.advertised += [(c['id'], c['topic']) for c in op['channels']]
                    wanted.update({c['id']: c['topic'] for c in op['channels']
                                   if self.topics is None or c['topic'] in self.topics})
                    if watching:
                        self._subscribe(ws, wanted, subscriptions, active)
            elif message[0] == 1:   # message data: subscription id, log time, payload
                subscription, log_time = struct.unpack_from('<IQ', message, 1)
                self.received.setdefault(subscriptions[subscription], []).append(
                    (log_time, message[13:]))

    @staticmethod
    def _subscribe(ws, wanted: dict, subscriptions: dict, active: dict) -> None:
        """Subscribe to each wanted channel not yet subscribed to (a new id each time)."""
        new = []
        for channel, topic in wanted.items():
            if channel not in active:   # not advertised again, nor subscribed already
                subscriptions[len(subscriptions) + 1] = topic
                active[channel] = len(subscriptions)
                new.append({'id': len(subscriptions), 'channelId': channel})
        if new:
            ws.send(json.dumps({'op': 'subscribe', 'subscriptions': new}))

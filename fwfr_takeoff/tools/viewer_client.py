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


class FoxgloveClient(threading.Thread):
    """
    Subscribe to the channels the server on 127.0.0.1:port advertises; keep what comes.

    topics: the channels' topics to subscribe to (None: every one advertised).
    """

    def __init__(self, port: int, connect_s: float = 120.0, topics=None):
        super().__init__(daemon=True)
        self.port, self.connect_s = port, connect_s
        self.topics = None if topics is None else set(topics)
        self.received: dict = {}    # topic -> [(log_time_ns, payload)]
        self.connected = threading.Event()
        self.advertised: list = []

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
                            if channel['id'] in subscribed or (   # advertised again
                                    self.topics is not None
                                    and channel['topic'] not in self.topics):
                                continue
                            subscribed.add(channel['id'])
                            subscriptions[len(subscriptions) + 1] = channel['topic']
                            new.append({'id': len(subscriptions), 'channelId': channel['id']})
                        if new:
                            ws.send(json.dumps({'op': 'subscribe', 'subscriptions': new}))
                elif message[0] == 1:   # message data: subscription id, log time, payload
                    subscription, log_time = struct.unpack_from('<IQ', message, 1)
                    self.received.setdefault(subscriptions[subscription], []).append(
                        (log_time, message[13:]))

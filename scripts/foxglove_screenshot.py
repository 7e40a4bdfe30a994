#!/usr/bin/env python3
"""
The docs' picture of the live view: a Foxglove web app on a real-time run, in headless Chromium.

    .venv/bin/python scripts/foxglove_screenshot.py --app DIR [-o docs/images/foxglove_live.png]

DIR is a built Foxglove-compatible web app: Lichtblick's (the open-source continuation of
Foxglove Studio: `yarn install && yarn web:build:prod` in its source gives web/.webpack).
Neither is part of the project, and Foxglove's own web app needs an account and the
network. The script serves DIR and config/foxglove_layout.json on 127.0.0.1, starts
`fwfr-takeoff run paper_sim --profile prototype --realtime --foxglove PORT`, opens the app
on that connection with the layout (its URL parameters ds, ds.url and layoutUrl), waits
for the chain to move, and saves the browser's screenshot. The browser is driven over the
DevTools protocol (its WebSocket), so nothing beyond the project's own dependencies is
needed; the page's script errors are printed.
"""
from __future__ import annotations

import argparse
import base64
import functools
import http.server
import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LAYOUT = REPO / 'config' / 'foxglove_layout.json'


def free_port() -> int:
    """Return a TCP port of 127.0.0.1 that nothing listens on now."""
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


def serve(app: Path) -> http.server.ThreadingHTTPServer:
    """Serve the app and, beside its files, the layout on 127.0.0.1 (a free port); quietly."""
    class Site(http.server.SimpleHTTPRequestHandler):
        def translate_path(self, path):
            if path.split('?')[0] == f'/{LAYOUT.name}':
                return str(LAYOUT)
            return super().translate_path(path)

        def log_message(self, *args):
            pass
    server = http.server.ThreadingHTTPServer(
        ('127.0.0.1', 0), functools.partial(Site, directory=str(app)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


class Browser:
    """Headless Chromium driven over the DevTools protocol: one page, its errors kept."""

    def __init__(self, chromium: str, width: int, height: int):
        self.process = subprocess.Popen(
            [chromium, '--headless=new', '--no-sandbox', '--hide-scrollbars',
             '--use-gl=swiftshader', '--enable-unsafe-swiftshader',   # WebGL on the CPU
             '--no-first-run', '--disable-background-networking', '--disable-component-update',
             f'--window-size={width},{height}', '--remote-debugging-port=0',
             f'--user-data-dir={tempfile.mkdtemp(prefix="fwfr-chromium-")}', 'about:blank'],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        url = None
        deadline = time.monotonic() + 60
        while url is None and time.monotonic() < deadline:
            line = self.process.stderr.readline()
            if not line and self.process.poll() is not None:
                break
            found = re.search(r'DevTools listening on (ws://\S+)', line)
            url = found.group(1) if found else None
        if url is None:
            self.process.kill()
            raise SystemExit('foxglove_screenshot: Chromium did not open its DevTools port')
        threading.Thread(target=self.process.stderr.read, daemon=True).start()   # drained
        from websockets.sync.client import connect
        self.ws = connect(url, max_size=None).__enter__()   # closed by close()
        self.next_id, self.errors = 0, []
        # the window Chromium opened (a page made by Target.createTarget is a background
        # tab: it drew no frame of the 3D panel and no plot in 20 s), in front, focused
        target = next(t['targetId'] for t in self.call('Target.getTargets')['targetInfos']
                      if t['type'] == 'page')
        self.session = self.call('Target.attachToTarget', targetId=target,
                                 flatten=True)['sessionId']
        self.call('Page.bringToFront', session=True)
        self.call('Emulation.setFocusEmulationEnabled', session=True, enabled=True)
        self.call('Emulation.setDeviceMetricsOverride', session=True, width=width,
                  height=height, deviceScaleFactor=1, mobile=False)
        self.call('Runtime.enable', session=True)

    def call(self, method: str, session: bool = False, **params) -> dict:
        """Send one command (to the page with session); return its result."""
        self.next_id += 1
        message = {'id': self.next_id, 'method': method, 'params': params}
        if session:
            message['sessionId'] = self.session
        self.ws.send(json.dumps(message))
        while True:
            answer = json.loads(self.ws.recv(timeout=120))
            if answer.get('method') == 'Runtime.exceptionThrown':
                self.errors.append(answer['params']['exceptionDetails'].get('text', ''))
            if answer.get('id') == self.next_id:
                if 'error' in answer:
                    raise RuntimeError(f'{method}: {answer["error"]}')
                return answer['result']

    def screenshot(self, url: str, wait_s: float) -> bytes:
        """Open url, wait wait_s (s) and return the page's PNG."""
        self.call('Page.navigate', session=True, url=url)
        end = time.monotonic() + wait_s
        while time.monotonic() < end:   # the page's events (its errors) while it plays
            self.call('Runtime.evaluate', session=True, expression='1')
            time.sleep(0.5)
        return base64.b64decode(self.call('Page.captureScreenshot', session=True,
                                          format='png')['data'])

    def close(self) -> None:
        self.ws.close()
        self.process.terminate()
        self.process.wait(timeout=30)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog='\n'.join(__doc__.split('\n')[3:]))
    parser.add_argument('--app', type=Path, required=True,
                        help='the built web app (Lichtblick: web/.webpack)')
    parser.add_argument('-o', '--output', type=Path,
                        default=REPO / 'docs' / 'images' / 'foxglove_live.png')
    parser.add_argument('--wait', type=float, default=30.0,
                        help='seconds between opening the app and the screenshot (its plots '
                             'drew nothing in the first 20 s now and then)')
    parser.add_argument('--size', default='1600x900', help='the window, WIDTHxHEIGHT')
    args = parser.parse_args()
    if not (args.app / 'index.html').is_file():
        parser.error(f'--app {args.app}: no index.html there (a built web app is wanted)')
    try:
        width, height = (int(v) for v in args.size.split('x'))
    except ValueError:
        parser.error(f'--size {args.size}: must be WIDTHxHEIGHT, e.g. 1600x900')
    chromium = subprocess.run(['bash', str(REPO / 'scripts' / 'chromium.sh')], check=True,
                              capture_output=True, text=True).stdout.split()[-1]
    server = serve(args.app)
    app_url = f'http://127.0.0.1:{server.server_address[1]}'
    port = free_port()
    run_dir = Path(tempfile.mkdtemp(prefix='fwfr-foxglove-run-'))   # its log, kept
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_LOCALHOST_ONLY='1')
    run = subprocess.Popen([sys.executable, '-m', 'fwfr_takeoff.tools.cli', 'run', 'paper_sim',
                            '--profile', 'prototype', '--realtime', '--foxglove', str(port),
                            '--set', f'timing.duration={args.wait + 40:g}', '--no-plots',
                            '-o', str(run_dir)], env=env, stdout=subprocess.PIPE,
                           stderr=(run_dir / 'run.err').open('w'), text=True,
                           start_new_session=True)
    browser = None
    try:
        for line in run.stdout:   # the view serves before the plant starts
            if 'Foxglove: ws://' in line:
                break
        else:
            raise SystemExit(f'foxglove_screenshot: the run ended before serving ({run_dir})')
        threading.Thread(target=run.stdout.read, daemon=True).start()   # drained
        browser = Browser(chromium, width, height)
        png = browser.screenshot(f'{app_url}/?ds=foxglove-websocket&ds.url=ws://127.0.0.1:'
                                 f'{port}&layoutUrl={app_url}/{LAYOUT.name}', args.wait)
    finally:
        if browser is not None:
            browser.close()
        os.killpg(run.pid, signal.SIGTERM)   # the run stops its graph and closes its log
        run.wait(timeout=60)
        server.shutdown()
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_bytes(png)
    print(f'screenshot: {args.output} ({len(png)} bytes; the run in {run_dir}); the '
          'page\'s script errors: ' + ('; '.join(browser.errors) if browser.errors else 'none'))
    return 0


if __name__ == '__main__':
    sys.exit(main())

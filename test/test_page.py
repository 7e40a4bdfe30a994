"""A run's page: one self-contained HTML file, opened by a real browser (headless Chromium)."""
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from fwfr_takeoff.core.logs.mcap_log import LogWriter
from fwfr_takeoff.core.logs.runlog import write_simulation
from fwfr_takeoff.core.sim.scenario import load_scenario
from fwfr_takeoff.core.sim.simulator import simulate

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, '-m', 'fwfr_takeoff.tools.cli']


@pytest.fixture(scope='module')
def chromium():
    """Debian's chromium, installed where it is missing (scripts/chromium.sh), or fail."""
    found = subprocess.run(['bash', str(REPO / 'scripts' / 'chromium.sh')],
                           capture_output=True, text=True, timeout=1200)
    assert found.returncode == 0, found.stdout + found.stderr
    return found.stdout.strip().splitlines()[-1]


def browse(chromium, page: Path, *args) -> subprocess.CompletedProcess:
    return subprocess.run([chromium, '--headless=new', '--no-sandbox', '--disable-gpu',
                           '--hide-scrollbars', *args, page.as_uri()],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize('scenario, profile', [('paper_sim', None),
                                               ('paper_experiment', 'prototype')])
def test_the_page_of_a_run_renders_the_chain_in_a_browser(chromium, tmp_path, scenario,
                                                          profile):
    loaded = load_scenario(scenario, {'timing.duration': 1.0}, profile=profile)
    write_simulation(tmp_path / 'run.mcap', simulate(loaded))
    page = tmp_path / 'run.html'
    made = subprocess.run(CLI + ['report', str(tmp_path / 'run.mcap'), '--html', str(page)],
                          capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stderr
    text = page.read_text()
    # self-contained: nothing fetched when it opens
    assert not re.search(r'''(src|href)\s*=\s*["']?(https?:|//)''', text)
    assert 'data:image/png;base64,' in text
    dom = browse(chromium, page, '--virtual-time-budget=5000', '--dump-dom')
    body = re.search(r'<body([^>]*)>', dom.stdout)
    assert body, dom.stdout[-2000:] + dom.stderr[-2000:]
    attributes = dict(re.findall(r'data-(\w+)="([^"]*)"', body.group(1)))
    assert attributes.get('rendered') == 'yes' and attributes.get('errors') == '', attributes
    assert int(attributes['inked']) > 500, attributes   # the chain, not a blank canvas
    shot = tmp_path / 'run.png'
    browse(chromium, page, '--window-size=1100,700', f'--screenshot={shot}')
    assert shot.stat().st_size > 10_000


def test_bad_input_gives_one_line_and_no_page(tmp_path):
    empty = tmp_path / 'empty.mcap'
    with LogWriter(empty, {'parameters': load_scenario('paper_sim').params}):
        pass
    page = tmp_path / 'page.html'
    for log, out in ((empty, page), (tmp_path / 'missing.mcap', page),
                     (empty, tmp_path / 'no' / 'page.html')):
        done = subprocess.run(CLI + ['report', str(log), '--html', str(out)],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 2 and done.stderr.count('\n') == 1, done.stderr
        assert not out.exists()


def test_the_page_of_a_study_names_every_failed_draw_with_its_overrides(chromium, tmp_path):
    page = tmp_path / 'study.html'
    made = subprocess.run(CLI + ['montecarlo', 'paper_sim', '--profile', 'prototype', '--runs',
                                 '12', '--seed', '7', '--vary', 'masses=10%', '--vary',
                                 'lengths=10%', '--set', 'timing.duration=2.0', '--jobs', '1',
                                 '--json', '--html', str(page)],
                          capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stderr
    summary = json.loads(made.stdout)['modes']['adrc']
    failed = round(12 * (1 - summary['success_rate']))
    assert failed > 0   # the test would show nothing otherwise (±10 %: half fail here)
    text = page.read_text()
    assert not re.search(r'''(src|href)\s*=\s*["']?(https?:|//)''', text)
    assert text.count('<tr class="failed">') == failed
    assert '--set plant.masses=' in text and '--set sensors.seed=' in text
    dom = browse(chromium, page, '--virtual-time-budget=3000', '--dump-dom')
    attributes = dict(re.findall(r'data-([\w-]+)="([^"]*)"',
                                 re.search(r'<body([^>]*)>', dom.stdout).group(1)))
    assert attributes.get('rendered') == 'yes' and attributes.get('errors') == '', attributes
    assert int(attributes['failed-rows']) == failed


def test_the_foxglove_screenshot_wants_a_built_app_and_says_so(tmp_path):
    made = subprocess.run([sys.executable, str(REPO / 'scripts' / 'foxglove_screenshot.py'),
                           '--app', str(tmp_path)], capture_output=True, text=True,
                          timeout=60)
    assert made.returncode == 2 and 'no index.html there' in made.stderr, made.stderr
    assert 'Traceback' not in made.stderr

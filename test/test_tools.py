"""Log tools: report, plot (figure contents through matplotlib objects), bad inputs."""
import json
import subprocess

import matplotlib
import pytest

from fwfr_takeoff.core.logs.runlog import write_simulation
from fwfr_takeoff.core.sim.scenario import load_scenario
from fwfr_takeoff.core.sim.simulator import simulate
from fwfr_takeoff.tools.plots import comparison_figure, load_run, run_figure
from fwfr_takeoff.tools.summary import format_link
from graph_helpers import CLI

pytestmark = pytest.mark.unit

matplotlib.use('Agg')


@pytest.fixture(scope='module')
def logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp('logs')
    scenario = load_scenario('paper_experiment', {'timing.duration': 1.5})
    paths = []
    for mode in ('none', 'lqr', 'adrc'):
        path = folder / f'exp_{mode}.mcap'
        write_simulation(path, simulate(scenario, mode))
        paths.append(path)
    data = paths[2].read_bytes()
    cut = folder / 'cut.mcap'
    cut.write_bytes(data[:len(data) // 2])
    return paths, cut


def run(*args):
    return subprocess.run(CLI + [str(a) for a in args], capture_output=True, text=True,
                          timeout=300)


def test_report_tables_and_json(logs):
    paths, _ = logs
    out = run('report', *paths)
    assert out.returncode == 0, out.stderr
    assert out.stdout.count('stayed upright') == 3
    assert 'controller.mode: "none" | "lqr" | "adrc"' in out.stdout
    data = json.loads(run('report', '--json', *paths).stdout)
    assert data['differing_parameters'] == {'controller.mode': ['none', 'lqr', 'adrc']}
    assert {m['mode'] for m in data['logs'].values()} == {'none', 'lqr', 'adrc'}


def test_fig3_contents(logs):
    paths, _ = logs
    log, scenario, series = load_run(paths[2])
    fig = run_figure(scenario, series, 'title')
    axes = fig.axes
    assert axes[0].get_ylabel() == 'angle (deg)'
    assert axes[1].get_ylabel() == 'torque that acted (N·m)'
    labels = [line.get_label() for line in axes[0].get_lines()]
    assert 'θ3* reference' in labels and 'θ1 equilibrium' in labels
    assert any('ẑ' in line.get_label() for line in axes[2].get_lines())
    assert len(axes[0].get_lines()[0].get_xdata()) == len(series['q'])


def test_fig4_contents(logs):
    paths, _ = logs
    runs = [(p.stem, *load_run(p)[1:]) for p in paths]
    fig = comparison_figure(runs)
    assert fig.axes[-1].get_ylabel() == 'tip tracking error (mm)'
    assert [line.get_label() for line in fig.axes[-1].get_lines()] == [p.stem for p in paths]


def test_plot_command_writes_pngs_also_from_truncated_log(logs, tmp_path):
    paths, cut = logs
    out = run('plot', *paths, '-o', tmp_path, '--name', 'exp')
    assert out.returncode == 0, out.stderr
    assert (tmp_path / 'exp_fig4.png').stat().st_size > 30000
    out = run('plot', cut, '-o', tmp_path)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / 'cut_fig3.png').stat().st_size > 30000
    report = run('report', cut)
    assert report.returncode == 0 and '(truncated)' in report.stdout


@pytest.mark.parametrize('content, message', [
    (None, 'no such file'), (b'not a log at all', 'not an MCAP file')])
def test_bad_log_inputs(tmp_path, content, message):
    path = tmp_path / 'x.mcap'
    if content is not None:
        path.write_bytes(content)
    for command in ('report', 'plot'):
        out = run(command, path)
        assert out.returncode == 2 and message in out.stderr and 'Traceback' not in out.stderr


def test_logs_of_other_origin_or_without_topics(tmp_path):
    from fwfr_takeoff.core.logs import cdr
    from fwfr_takeoff.core.logs.mcap_log import LogWriter
    foreign = tmp_path / 'foreign.mcap'
    with LogWriter(foreign) as log:
        log.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        log.write('/clock', 1, cdr.encode_clock(1))
    out = run('report', foreign)
    assert out.returncode == 2 and 'no fwfr_takeoff metadata' in out.stderr
    scenario = load_scenario('paper_sim')
    sparse = tmp_path / 'sparse.mcap'
    with LogWriter(sparse, {'scenario': 'paper_sim', 'parameters': scenario.params}) as log:
        log.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        log.write('/clock', 1, cdr.encode_clock(1))
    for command in ('report', 'plot', 'rerun'):
        out = run(command, sparse)
        assert out.returncode == 2 and 'no messages on /joint_states' in out.stderr, command


@pytest.mark.parametrize('applied, percent, advice', [
    ('2:4987 3:11', '99.78', None),
    # measured: the emulator with 1 ms added each way (a USB link's class), 2 cycles asked
    ('3:4994 4:3', '0.00', 'run with --set actuators.delay_samples=3'),
    ('5+:4000 2:10', '0.25', 'the link is too slow for this sample rate'),
])
def test_the_run_says_when_answers_act_later_than_compensated(applied, percent, advice):
    text = format_link({'applied_after_samples': applied, 'answer_cycles': '2',
                        'on_intended_cycle_percent': percent})
    assert f'answers on their cycle (2 after their sample): {percent} %' in text
    assert (advice in text) if advice else len(text.splitlines()) == 1


def test_the_nodes_load_the_fast_dds_profile_unless_the_user_names_one():
    """config/fastdds.xml: a reliable writer's heartbeat every 50 ms (Fast DDS: 3 s)."""
    import xml.etree.ElementTree as ET
    from fwfr_takeoff.ros_env import PROFILE_VARIABLES, fastdds_profile_by_default
    env = fastdds_profile_by_default({})
    assert set(env) == set(PROFILE_VARIABLES)
    root = ET.parse(env[PROFILE_VARIABLES[0]]).getroot()
    ns = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    writer = root.find('p:data_writer', ns)
    assert writer.get('is_default_profile') == 'true'
    period = writer.find('p:times/p:heartbeatPeriod', ns)
    assert (int(period.find('p:sec', ns).text), int(period.find('p:nanosec', ns).text)) == \
        (0, 50_000_000)
    for name in PROFILE_VARIABLES:   # the user's own file is kept, whichever they set
        assert fastdds_profile_by_default({name: '/mine.xml'}) == {name: '/mine.xml'}

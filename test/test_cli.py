"""The command line: summaries, exit codes, one-line errors for user mistakes."""
import json
import re
import subprocess

import pytest
from graph_helpers import CLI

pytestmark = pytest.mark.unit


def run(*args):
    return subprocess.run(CLI + list(args), capture_output=True, text=True, timeout=300)


def test_help_on_every_command():
    from fwfr_takeoff.tools.cli import build_parser
    commands = build_parser()._subparsers._group_actions[0].choices
    assert {'simulate', 'run', 'analyze', 'montecarlo', 'report', 'repair'} <= set(commands)
    for command in [[]] + [[name] for name in commands]:
        out = run(*command, '--help')
        assert out.returncode == 0 and 'usage' in out.stdout, command


def test_bench_prints_ratios_measured_in_the_same_call():
    out = run('bench', '--quick', '--offline-only', '--json')
    assert out.returncode == 0, out.stderr
    figures = json.loads(out.stdout)
    assert figures['offline_x_real_time'] == pytest.approx(5.0 / figures['offline_wall_s'])
    assert figures['offline_prototype_x_real_time'] == pytest.approx(
        5.0 / figures['offline_prototype_wall_s'])
    assert figures['batch_speedup'] == pytest.approx(
        figures['singles_wall_s'] / figures['batch_wall_s'])
    assert figures['batch_speedup'] > 1.0   # the point of the batch simulator


def test_repair_command_makes_a_truncated_log_whole(tmp_path):
    assert run('simulate', 'paper_sim', '--set', 'timing.duration=2', '-o',
               str(tmp_path / 'r.mcap')).returncode == 0
    data = (tmp_path / 'r.mcap').read_bytes()
    (tmp_path / 'cut.mcap').write_bytes(data[:len(data) // 2])
    report = run('report', str(tmp_path / 'cut.mcap'))
    assert report.returncode == 0 and '(truncated)' in report.stdout, report.stdout
    assert 'NO' not in report.stdout
    out = run('repair', str(tmp_path / 'cut.mcap'))
    assert out.returncode == 0, out.stderr
    assert 'kept' in out.stdout and (tmp_path / 'cut_repaired.mcap').is_file()
    again = run('report', str(tmp_path / 'cut_repaired.mcap'))
    assert 'log ends at t = ' in again.stdout and 'NO' not in again.stdout
    missing = run('repair', str(tmp_path / 'nope.mcap'))
    assert missing.returncode == 2 and 'no such file' in missing.stderr


def test_simulate_prints_summary_and_writes_log(tmp_path):
    out = run('simulate', 'paper_sim', '-o', str(tmp_path / 'r.mcap'))
    assert out.returncode == 0, out.stderr
    assert re.search(r'stayed upright\s+yes\n', out.stdout), out.stdout
    assert (tmp_path / 'r.mcap').stat().st_size > 10000
    js = run('simulate', 'paper_experiment', '--mode', 'lqr', '--json')
    assert json.loads(js.stdout)['mode'] == 'lqr'


def test_simulate_exit_1_when_robot_falls():
    out = run('simulate', 'paper_sim', '--set', 'controller.mode=none')
    assert out.returncode == 1 and re.search(r'stayed upright\s+NO \(fell', out.stdout)


def test_analyze_reports_paper_gains_unstable():
    out = run('analyze', 'paper_sim', '--set', 'flat_output.kind=paper',
              '--set', 'observer.omega=40', '--set', 'observer.t_pole=40',
              '--set', 'controller.omega=25')
    assert out.returncode == 1 and "configured mode 'adrc': UNSTABLE" in out.stdout
    assert 'residual -0.005035' in out.stdout   # PAPER-NOTES.md: the passive joint's -5.0 mN·m
    ok = run('analyze', 'paper_sim')
    assert ok.returncode == 0 and "configured mode 'adrc': stable" in ok.stdout


def test_compare_orders_by_the_median_over_its_seeds_and_counts_falls():
    out = run('compare', 'paper_experiment', '--profile', 'prototype,paper_controllers',
              '--modes', 'none,lqr,adrc', '--seeds', '3', '--set', 'timing.duration=2.5',
              '--json')
    assert out.returncode == 0, out.stderr
    assert 'comparison over 3 noise seeds (sensors.seed 0..2)' in out.stdout
    table = out.stdout.split('tip_error_rms_mm (mm), best first:')[1].splitlines()[1:4]
    spreads = json.loads(out.stdout[out.stdout.index('{'):])['modes']
    for line in table:   # each row: its median [min .. max] over the seeds upright
        mode, median = line.split()[0], line.split()[1]
        figure = spreads[mode]['tip_error_rms_mm']
        if figure is None:
            assert median == '-' and f"falls in {spreads[mode]['falls']} of 3" in line
            continue
        assert float(median) == pytest.approx(figure['median'], abs=5e-4)
        if spreads[mode]['runs'] - spreads[mode]['falls'] > 1:
            assert f"[{figure['min']:.3f} .. {figure['max']:.3f}]" in line
    medians = [spreads[line.split()[0]]['tip_error_rms_mm'] for line in table]
    known = [m['median'] for m in medians if m is not None]
    assert known == sorted(known) and {line.split()[0] for line in table} == {
        'none', 'lqr', 'adrc'}


@pytest.mark.parametrize('args, message', [
    (['simulate', 'nope'], "unknown scenario 'nope'"),
    (['simulate', 'paper_sim', '--set', 'model.mases=[1,2,3]'], "did you mean 'model.masses'"),
    (['simulate', 'paper_sim', '--set', 'model.masses=[0.1,0.1]',
      '--set', 'model.lengths=[0.1,0.1]', '--set', 'limits.torque=[1]',
      '--set', 'operating_point.actuated_deg=[]'], 'n >= 3'),
    (['simulate', 'paper_sim', '--set', 'model.masses=[0.1,-1,0.1]'], 'model.masses'),
    (['simulate', 'paper_sim', '--set', 'observer.zeta=0'], 'observer.zeta'),
    (['simulate', 'paper_sim', '--set', 'controller.omega=.nan'], 'NaN'),
    (['simulate', 'paper_sim', '--set', 'operating_point.theta1_deg=10'], 'no equilibrium'),
    (['simulate', 'paper_sim', '--set', 'novalue'], 'key=value'),
    (['simulate', 'paper_sim', '--set', 'controller.fl_torque_gain=[1.0,1.0]'],
     'controller.fl_torque_gain needs 1 values (joints 3..3)'),
    (['simulate', 'paper_sim', '--set', 'controller.fl_viscous_friction=[-0.1]'],
     'controller.fl_viscous_friction'),
    (['simulate', 'paper_sim', '-o', '/nonexistent/dir/r.mcap'], 'does not exist'),
    (['compare', 'paper_sim', '--modes', 'adrc,pid'], '--modes'),
])
def test_user_mistakes_give_one_line_errors(args, message):
    out = run(*args)
    assert out.returncode == 2
    assert message in out.stderr and 'Traceback' not in out.stderr

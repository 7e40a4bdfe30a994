"""`tune`: a small robust gain search end to end, as a user runs it."""
import json
import subprocess

import pytest

from fwfr_takeoff.core.control import gain_search as gs
from fwfr_takeoff.core.sim.scenario import load_scenario
from graph_helpers import CLI

SMALL = ['--profile', 'prototype', '--vary', 'masses=5%', '--set', 'timing.duration=1.0',
         '--trials', '3', '--draws', '4', '--validation-draws', '4', '--jobs', '1']


def test_a_small_search_writes_an_overlay_that_loads_as_a_profile(tmp_path):
    out = tmp_path / 'adrc_gains.yaml'
    run = subprocess.run(CLI + ['tune', 'paper_sim', '--mode', 'adrc', *SMALL, '-o', str(out)],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'validation on 4 robots of seed 1000' in run.stdout
    assert "today's" in run.stdout and 'tuned (trial' in run.stdout
    assert run.stderr.count('  trial ') == 3   # one progress line per trial
    trials = json.loads(out.with_suffix('.trials.json').read_text())
    today = gs.current_values(gs.SEARCH_SPACES['adrc'],
                              load_scenario('paper_sim', profile='prototype').params)
    assert trials['trials'][0]['gains'] == today   # trial 1 is today's gains
    assert len(trials['trials']) == 3 and trials['validation_seed'] == 1000
    best = trials['trials'][trials['best']]
    # the overlay holds the best trial's gains, and a scenario takes it as a profile
    tuned = load_scenario('paper_sim', profile=f'prototype,{out}')
    assert gs.current_values(gs.SEARCH_SPACES['adrc'], tuned.params) == best['gains']
    assert '# gains of adrc by `fwfr-takeoff tune paper_sim`' in out.read_text()


def test_the_lqg_weights_are_searched_as_list_elements():
    params = load_scenario('paper_sim', profile='prototype').params
    space = gs.SEARCH_SPACES['lqg']
    values = dict(gs.current_values(space, params), **{'controller.lqg_weights[4]': 42.0})
    changed = gs.overrides(space, values, params)
    assert changed['controller.lqg_weights'][4] == 42.0
    assert changed['controller.lqg_weights'][:4] == list(params['controller.lqg_weights'][:4])


def test_a_share_decides_before_the_tip_error():
    def summary(share, tip):
        return {'success_rate': share, 'tip_error_rms_mm': {'median': tip}}
    assert gs.score(summary(0.5, 1.0)) > gs.score(summary(0.5, 2.0))
    assert gs.score(summary(0.505, 900.0)) > gs.score(summary(0.5, 0.0))   # 1 of 200 draws
    assert gs.score(summary(0.0, None)) == 0.0


@pytest.mark.parametrize('extra, message', [
    (['--validation-seed', '0'], 'must differ from --seed'),
    (['--trials', '0'], 'must be >= 1'),
])
def test_bad_search_arguments_are_one_line(extra, message):
    run = subprocess.run(CLI + ['tune', 'paper_sim', '--mode', 'adrc', '--vary', 'masses=5%',
                                *extra], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and message in run.stderr and 'Traceback' not in run.stderr


def test_a_search_without_a_variation_of_the_robot_is_refused():
    run = subprocess.run(CLI + ['tune', 'paper_sim', '--mode', 'adrc', '--vary',
                                'offset_deg=2'], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and 'needs --vary masses' in run.stderr


def test_the_best_trial_keeps_at_least_todays_stable_corners():
    from fwfr_takeoff.tools.commands.tune import best_trial

    def trial(score, unstable):
        return {'score': score, 'constraint': float(unstable)}
    # today's leaves 11 corners unstable: a better share with 12 unstable is not allowed
    results = [trial(0.94, 11), trial(0.99, 12), trial(0.96, 9), trial(0.97, 11)]
    assert best_trial(results) == (3, False)
    assert best_trial([trial(0.5, 0), trial(0.6, 0), trial(0.9, 1)]) == (1, True)
    # today's unstable as designed (1000 + corners): any candidate stable nominally is allowed
    assert best_trial([trial(-1.0, 1064), trial(0.3, 40), trial(0.2, 1002)]) == (1, False)


def test_better_means_more_robots_kept_beyond_the_paired_noise():
    def evaluation(kept, upright=1.0, unstable=0.0):
        return {'kept': kept, 'summary': {'upright_rate': upright}, 'constraint': unstable}
    today = evaluation([True] * 90 + [False] * 10)
    assert gs.verdict(today, evaluation([True] * 100))[0]            # 10 gained, 0 lost
    assert not gs.verdict(today, evaluation([True] * 91 + [False] * 9))[0]   # 1: noise
    assert not gs.verdict(today, evaluation([True] * 100, upright=0.9))[0]
    assert not gs.verdict(today, evaluation([True] * 100, unstable=1.0))[0]
    assert 'unstable as designed' in gs.verdict(today, {'constraint': 1000.0})[1]

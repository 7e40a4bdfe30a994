"""The prototype's sensing and actuation, its controller, the Monte-Carlo study, bad input."""
import json
import math
import subprocess

import numpy as np
import pytest

from fwfr_takeoff.core.dynamics.verification import JacobianChain, one_step_errors
from fwfr_takeoff.core.logs.mcap_log import read_log
from fwfr_takeoff.core.logs.runlog import series_from_log, write_simulation
from fwfr_takeoff.core.sim import montecarlo as mc
from fwfr_takeoff.core.sim.actuators import ActuatorModel
from fwfr_takeoff.core.sim.scenario import ScenarioError, load_scenario
from fwfr_takeoff.core.sim.sensors import SensorModel, quantization_step
from fwfr_takeoff.core.sim.simulator import simulate, simulate_batch
from graph_helpers import CLI

pytestmark = pytest.mark.unit


def test_sensor_quantizes_delays_and_differences():
    sensors = SensorModel(3, 0.002, encoder_bits=14, hip_bits=12, delay=1,
                          velocity='difference', velocity_cutoff_hz=50.0, seeds=[0])
    step14, step12 = quantization_step(14), quantization_step(12)
    q = np.array([[1.0001, -0.5, 0.3]])
    first = sensors.measure(q, np.zeros((1, 3)), np.zeros((1, 3)))
    second = sensors.measure(q + 0.01, np.zeros((1, 3)), np.ones((1, 3)))
    third = sensors.measure(q + 0.02, np.zeros((1, 3)), 2 * np.ones((1, 3)))
    assert np.array_equal(first[0], second[0])            # one sample of delay
    assert np.array_equal(third[2], np.ones((1, 3)))       # the whole frame is delayed
    assert abs(first[0][0, 0] / step14 - round(first[0][0, 0] / step14)) < 1e-9
    assert abs(first[0][0, 2] / step12 - round(first[0][0, 2] / step12)) < 1e-9
    assert third[1][0, 0] > 0   # the filtered difference sees the motion
    assert third[1][0, 0] < 0.01 / 0.002   # ... and is low-passed


def test_actuators_delay_hold_the_knee_and_cross_the_clearance():
    act = ActuatorModel([0.6, 0.2], 0.002, delay=1, knee_rate=200.0,
                        hip_backlash=math.radians(2.0), hip_backlash_speed=math.radians(300.0))
    act.reset(1)
    applied = [act.apply(k, np.array([[0.1 * (k + 1), 0.05 if k < 4 else -0.05]]))
               for k in range(10)]
    knee = [a[0, 0] for a in applied]
    assert knee[0] == 0.0                                   # nothing arrived yet
    # the torque loop takes a reference at samples 0, 3, 5, 8 (200 Hz against 500 Hz)
    assert knee[1] == knee[2] == 0.0 and knee[3] == pytest.approx(0.3) and knee[4] == knee[3]
    assert knee[5] == pytest.approx(0.5)
    hip = [a[0, 1] for a in applied]
    assert hip[1:5] == [0.05] * 4            # the first torque finds the gear on its flank
    # the sign changes at sample 5: no torque while the motor crosses 2 deg at 0.6 deg per
    # sample (300 deg/s), i.e. for 4 samples, then the full torque on the other flank
    assert hip[5:9] == [0.0] * 4 and hip[9] == pytest.approx(-0.05)
    act.reset(1)
    assert np.array_equal(act.apply(0, np.array([[math.nan, 0.1]])), [[0.0, 0.0]])
    assert act.refused[0] == 1


@pytest.fixture(scope='module')
def prototype_run():
    return simulate(load_scenario('paper_sim', profile='prototype'))


def test_prototype_default_balances_paper_sim(prototype_run):
    m = prototype_run.metrics()
    assert prototype_run.mode == 'adrc' and m['upright']
    assert m['max_passive_excursion_deg'] <= 12.0
    assert m['tracking_rms_deg'][0] <= 0.5
    assert m['saturation_time_s'] == [0.0, 0.0]


@pytest.mark.parametrize('overrides', [
    {'initial.offset_deg': [2.0, 0.0, 0.0]}, {'initial.offset_deg': [-2.0, 0.0, 0.0]},
    {'sensors.noise_std_deg': 0.05}, {'sensors.delay_samples': 1}])
def test_prototype_default_survives_offsets_noise_and_more_delay(overrides):
    m = simulate(load_scenario('paper_sim', overrides, profile='prototype')).metrics()
    assert m['upright'] and m['max_passive_excursion_deg'] <= 12.0
    assert m['tracking_rms_deg'][0] <= 0.5 and m['saturation_time_s'] == [0.0, 0.0]


def test_the_papers_adrc_and_the_lqr_balance_the_ideal_paper_sim():
    scenario = load_scenario('paper_sim')
    for mode in ('adrc', 'lqr'):
        m = simulate(scenario, mode).metrics()
        assert m['upright'] and m['max_passive_excursion_deg'] < 10.0, mode


def test_the_papers_adrc_falls_on_the_prototype():
    """
    The documented finding (docs): the paper's form of the ADRC does not survive it.

    Its GPI observer differentiates y four times: with the prototype's noise, quantization,
    delay and clearance the knee saturates and the robot falls, where the same law on the
    momentum flat output (the shipped ADRC) stays within 1.5°.
    """
    paper = simulate(load_scenario('paper_sim', {'flat_output.kind': 'paper'},
                                   profile='prototype')).metrics()
    assert paper['fell'] and paper['saturation_time_s'][0] > 0
    shipped = simulate(load_scenario('paper_sim', profile='prototype')).metrics()
    assert shipped['upright'] and shipped['max_passive_excursion_deg'] < 1.5


SCENARIOS = ['paper_sim', 'paper_experiment', 'bird5']


def analyze(*args):
    out = subprocess.run(CLI + ['analyze', *args, '--json'], capture_output=True, text=True,
                         timeout=300)
    return out.returncode, json.loads(out.stdout)


@pytest.mark.parametrize('scenario', SCENARIOS)
def test_gate_prototype_defaults_hold_within_5_percent(scenario):
    """
    Gate the shipped prototype defaults (`--profile prototype`) on the loop that runs.

    Stable at the operating point and along the whole reference, and at no fewer than 90 %
    of the ±5 % plant variations (corners and draws of every mass and length): 85 % for the
    ADRC (102 of 114 for paper_sim), 90 % for the LQG. Not all: the docs (Control on the
    prototype) says which are not, and why.
    """
    for mode, share in (('adrc', 0.85), ('lqg', 0.9)):
        code, result = analyze(scenario, '--profile', 'prototype', '--mismatch', '5%',
                               '--set', f'controller.mode={mode}')
        assert result['mode'] == mode and result['stable'] and result['path_stable']
        assert result['stable_variations'] >= share * result['variations'], result
        assert code == (0 if result['worst_stable'] else 1)


@pytest.mark.parametrize('scenario', SCENARIOS)
def test_gate_ideal_defaults_are_stable_along_their_reference(scenario):
    """
    Gate the ideal defaults (the ADRC on the momentum flat output) on the loop that runs.

    Stable nominally, along the path and at 80 % of the ±5 % variations or more; the
    paper's form stays the fragile one it was measured to be (a documented finding: far
    fewer variations stable).
    """
    code, result = analyze(scenario, '--mismatch', '5%')
    assert result['mode'] == 'adrc' and result['stable'] and result['path_stable']
    assert result['stable_variations'] >= 0.8 * result['variations'], result
    _, paper = analyze(scenario, '--mismatch', '5%', '--set', 'flat_output.kind=paper')
    assert paper['stable'] and paper['stable_variations'] < 0.5 * result['stable_variations']


def test_log_is_physically_consistent_with_the_true_plant(tmp_path):
    scenario = load_scenario('paper_sim', {
        'timing.duration': 1.0, 'plant.masses': [0.165, 0.024, 0.029],
        'plant.lengths': [0.073, 0.128, 0.155]}, profile='prototype')
    path = tmp_path / 'run.mcap'
    write_simulation(path, simulate(scenario))
    log = read_log(path)
    p = log.parameters
    series = series_from_log(log, 3)
    assert series['state_source'] == 'true'
    plant = JacobianChain(p['plant.masses'], p['plant.lengths'], p['model.gravity'])
    dq, dv = one_step_errors(plant, series, p['timing.sample_period'], every=10)
    assert dq.max() < 1e-6 and dv.max() < 1e-5
    model = JacobianChain(p['model.masses'], p['model.lengths'], p['model.gravity'])
    assert one_step_errors(model, series, p['timing.sample_period'], every=10)[1].max() > 1e-3
    # the measured angles are what the encoders could report: multiples of their step
    steps = series['q_measured'][:, :2] / quantization_step(14)
    assert np.abs(steps - np.round(steps)).max() < 1e-6


def test_batch_runs_are_the_single_runs_bit_for_bit():
    scenario = load_scenario('paper_sim', {'timing.duration': 1.5}, profile='prototype')
    study = mc.MonteCarloStudy(scenario, 4, seed=11, vary={'masses': 0.05, 'lengths': 0.05,
                                                           'offset_deg': 2.0})
    batch = simulate_batch(scenario, 4, plant_model=study.plants(range(4)),
                           initial_q=scenario.initial_q + study.offset, seeds=study.seeds)
    for r in range(4):
        alone = simulate(scenario.with_overrides(study.run_overrides(r))).record.arrays()
        together = batch[r].record.arrays()
        assert all(np.array_equal(together[k], alone[k]) for k in alone), r


def test_study_is_reproducible_from_its_seed():
    scenario = load_scenario('paper_experiment', {'timing.duration': 1.0})
    draw = [mc.MonteCarloStudy(scenario, 3, seed, {'masses': 0.1}).masses for seed in (5, 5, 6)]
    assert np.array_equal(draw[0], draw[1]) and not np.array_equal(draw[0], draw[2])
    assert np.all(np.abs(draw[0] / scenario.model.masses - 1) <= 0.1)


def test_montecarlo_command_prints_rates_and_writes_plots(tmp_path):
    out = subprocess.run(CLI + ['montecarlo', 'paper_experiment', '--runs', '12', '--seed', '3',
                                '--set', 'timing.duration=1.0', '--vary', 'masses=5%',
                                '--modes', 'lqr,lqg', '-o', str(tmp_path), '--json'],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert set(report['modes']) == {'lqr', 'lqg'} and report['runs'] == 12
    assert 0.0 <= report['modes']['lqg']['success_rate'] <= 1.0
    assert '100.0%' in out.stderr   # progress while it runs
    saved = json.loads((tmp_path / 'montecarlo.json').read_text())
    assert len(saved['per_run']['lqr']) == 12
    assert (tmp_path / 'paper_experiment_montecarlo_distributions.png').stat().st_size > 10000
    assert (tmp_path / 'paper_experiment_montecarlo_success.png').stat().st_size > 10000


@pytest.mark.parametrize('args, message', [
    (['simulate', 'paper_sim', '--profile', 'nope'], "unknown profile 'nope'"),
    (['montecarlo', 'paper_sim', '--vary', 'mases=5%'], "did you mean 'masses'"),
    (['montecarlo', 'paper_sim', '--vary', 'masses=-5%'], 'masses'),
    (['montecarlo', 'paper_sim', '--runs', '0'], '--runs'),
    (['simulate', 'paper_sim', '--set', 'plant.masses=[0.1,0.1]'], 'plant.masses needs 3'),
    (['simulate', 'paper_sim', '--set', 'plant.lengths=[0.1,-0.1,0.1]'], 'plant.lengths'),
    (['simulate', 'paper_sim', '--set', 'sensors.velocity=exact'], 'sensors.velocity'),
    (['analyze', 'paper_sim', '--mismatch', 'lots'], '--mismatch'),
])
def test_bad_input_is_one_line_and_exit_2(args, message):
    out = subprocess.run(CLI + args, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and message in out.stderr and 'Traceback' not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_unknown_profile_in_core():
    with pytest.raises(ScenarioError, match='available: .*prototype'):
        load_scenario('paper_sim', profile='wind_tunnel')


def test_the_papers_experiment_on_the_prototype_and_its_readings():
    """
    Check the docs' "Which reading" on the hanging prototype, over 6 noise seeds.

    A noisy, quantized run is one draw: each claim is over the seeds. The paper's LQR is
    stable when linearized only if the knee follows each command, and then limit-cycles in
    the hip's clearance (its tip error spans 2x over the seeds, at best half of none's); the
    paper's own ADRC holds none of the seeds within 12° (it falls in most); the momentum ADRC
    with the experiment's gains holds every seed.
    """
    from fwfr_takeoff.core.sim.loop_analysis import loop_poles
    paper = load_scenario('paper_experiment', profile='prototype,paper_controllers')

    def seeds(mode, scenario=paper):
        return [r.metrics() for r in mc.over_noise_seeds(
            scenario.with_overrides({'controller.mode': mode}), 6)[0]]
    none = np.median([m['tip_error_rms_mm'] for m in seeds('none')])
    lqr = seeds('lqr')
    assert all(m['upright'] for m in lqr)
    assert np.median([m['tip_error_rms_mm'] for m in lqr]) < none
    assert loop_poles(paper, mode='lqr')[0].stable
    assert not any(m['upright'] and m['max_passive_excursion_deg'] <= 12.0
                   for m in seeds('adrc'))
    held = load_scenario('paper_experiment', profile='prototype,knee200,paper_controllers')
    assert not loop_poles(held, mode='lqr')[0].stable
    ours = load_scenario('paper_experiment', {'controller.omega': 5.0, 'controller.fl_pole': 15.0,
                                              'controller.fl_integral': False},
                         profile='prototype')
    shipped = seeds('adrc', ours)
    assert all(m['upright'] for m in shipped) and loop_poles(ours)[0].stable
    assert max(m['tip_error_rms_mm'] for m in shipped) < 0.3 * none


def test_the_late_answers_model_stalls_the_share_asked_and_changes_nothing_at_zero():
    """actuators.late_share: stalls of 1-3 periods, the torques of the period before held."""
    act = ActuatorModel([0.6, 0.2], 0.002, delay=2, late_share=1 / 3, late_cycles=3,
                        seeds=[4])
    commands = np.arange(1, 30001, dtype=float)[:, None] * np.array([[1e-5, -1e-5]])
    acting = np.array([act.apply(k, commands[k:k + 1])[0] for k in range(30000)])
    assert act.late_answers.late_periods[0] / 30000 == pytest.approx(1 / 3, abs=0.02)
    fresh = np.isclose(acting[:, 0], np.concatenate(([0.0, 0.0], commands[:-2, 0])))
    held = np.concatenate(([False], acting[1:, 0] == acting[:-1, 0]))
    assert np.all(fresh | held)                  # a period gets its own answer or the last
    assert np.mean(~fresh) == pytest.approx(1 / 3, abs=0.02)
    stalls = np.diff(np.flatnonzero(np.diff(np.concatenate(([0], ~fresh, [0])).astype(int))))
    assert stalls[::2].max() == 3                # runs of at most late_cycles
    # at 0 the actuators are the ones without the option, bit for bit
    plain = load_scenario('paper_sim', {'timing.duration': 1.0}, profile='prototype')
    zero = plain.with_overrides({'actuators.late_share': 0.0, 'actuators.late_cycles': 2})
    assert np.array_equal(simulate(plain).record.q, simulate(zero).record.q)


@pytest.mark.parametrize('name', ['paper_sim', 'paper_experiment'])
def test_the_shipped_adrc_holds_with_a_third_of_the_answers_late(name):
    """
    Both balances with a third of the periods stalled by 1-3 cycles, over 6 noise seeds.

    The ADRC's prediction over the delay assumes every answer on its cycle; late ones act
    later than it predicts. It holds every seed; the tip error grows (inverted 2.63 -> 2.75
    mm median, up to 4.7 in a seed; hanging 1.92 -> 2.06: docs, "Late answers"); the
    bound here is twice the median on time, for the spread over seeds.
    """
    scenario = load_scenario(name, profile='prototype')
    _, on_time = mc.over_noise_seeds(scenario, 6)
    _, late = mc.over_noise_seeds(scenario.with_overrides({'actuators.late_share': 1 / 3}), 6)
    assert late['falls'] == 0 and late['max_passive_excursion_deg']['max'] <= 12.0
    assert late['tip_error_rms_mm']['median'] < 2.0 * on_time['tip_error_rms_mm']['median']
